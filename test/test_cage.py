"""The cage certificate (DESIGN §6) against checkers of its own: analytic radii of bodies of
revolution, this file's own slicing (exact convex hulls of plane sections, scipy), and the Gauss
linking integral of test/checks.py."""
import json
import math

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from rope_caging.objects import shapes
from rope_caging.pipeline import plan_mesh
from rope_caging.objects.shapes import revolved

R_F, T_F, NECK_F = 0.03, 0.002, 0.008  # thin flange on a neck


def _ease(z0, z1, r0, r1, n=60):
    z = np.linspace(z0, z1, n)
    u = 0.5 - 0.5 * np.cos(np.pi * (z - z0) / (z1 - z0))
    return np.column_stack([r0 + (r1 - r0) * u, z])


def flanged(faces=20000):
    """Body, shoulder, a neck with a strict waist NECK_F at z = 0.108, a flange R_F x T_F on top of
    the neck at z = 0.115, a short stub above it."""
    R = 0.035
    top = 0.115
    return revolved([np.array([[0, 0], [R, 0]]), np.array([[R, 0], [R, 0.08]]),
                     _ease(0.08, 0.10, R, 0.012), _ease(0.10, 0.108, 0.012, NECK_F),
                     _ease(0.108, top, NECK_F, 0.010),
                     np.array([[0.010, top], [R_F, top]]), np.array([[R_F, top], [R_F, top + T_F]]),
                     np.array([[R_F, top + T_F], [0.010, top + T_F]]),
                     np.array([[0.010, top + T_F], [0.010, 0.125]]),
                     np.array([[0.010, 0.125], [0, 0.125]])], faces, name="flange",
                    neck_z=0.108, neck_radius=NECK_F)


def cylinder(faces=5000, r=0.03, h=0.1):
    return revolved([np.array([[0, 0], [r, 0]]), np.array([[r, 0], [r, h]]),
                     np.array([[r, h], [0, h]])], faces, name="cylinder")


def plan(mesh, up=None, **params):
    return plan_mesh(mesh.vertices, mesh.faces, {k.replace("__", "."): v for k, v in params.items()},
                     up=up, grasps=False)


def _section_segments(V, F, d):
    """Segments where the plane d = 0 cuts the triangles F, d being the signed distance of each
    vertex from it (numpy, no planner code)."""
    dF = d[F]
    mixed = (dF.min(axis=1) < 0) & (dF.max(axis=1) > 0)
    pts = []
    for k in range(3):
        a, b = F[mixed, k], F[mixed, (k + 1) % 3]
        da, db = d[a], d[b]
        cut = (da < 0) != (db < 0)
        t = np.where(cut, da / np.where(cut, da - db, 1.0), np.nan)
        pts.append(V[a] + t[:, None] * (V[b] - V[a]))
    P = np.stack(pts, axis=1)  # (m, 3 edges, 3): two of the three edges are cut
    ok = ~np.isnan(P[:, :, 0])
    return P[ok].reshape(-1, 2, 3)


def route_barrier(mesh, ring_points, side_up: bool, normal, n=300):
    """This test's own explicit escape route over the side beyond the ring's plane: the convex
    hulls of that side's sections by planes of the given normal, swept from the ring's centre
    outward; the barrier is the longest hull perimeter (exact hulls, fine levels)."""
    V, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    c = ring_points.mean(axis=0)
    axis = np.array([0.0, 0.0, 1.0 if side_up else -1.0])
    normal = np.asarray(normal, float) / np.linalg.norm(normal)
    u = np.cross(normal, [1.0, 0, 0] if abs(normal[0]) < 0.9 else [0, 1.0, 0])
    u /= np.linalg.norm(u)
    w = np.cross(normal, u)
    h = (V - c) @ axis
    keep = h > 0
    s0, s1 = float(c @ normal), float((V[keep] @ normal).max())
    # only triangles reaching beyond the ring's plane give section points there (the margin
    # covers the rounding of points interpolated on an edge); each level looks only at the
    # triangles whose extent along the normal holds it
    F = F[h[F].max(axis=1) > -1e-9 * (1.0 + np.abs(V).max())]
    p = V @ normal
    lo, hi = p[F].min(axis=1), p[F].max(axis=1)
    best = 0.0
    for s in np.linspace(s0, s1, n)[1:-1]:
        seg = _section_segments(V, F[(lo < s) & (hi > s)], p - s)
        ha, hb = (seg[:, 0] - c) @ axis, (seg[:, 1] - c) @ axis
        inside = (ha > 0) | (hb > 0)
        seg, ha, hb = seg[inside], ha[inside], hb[inside]
        # clip each segment to the side beyond the ring's plane
        t = np.clip(np.where(ha != hb, ha / np.where(ha != hb, ha - hb, 1.0), 0.0), 0.0, 1.0)
        cut = seg[:, 0] + t[:, None] * (seg[:, 1] - seg[:, 0])
        a = np.where((ha > 0)[:, None], seg[:, 0], cut)
        b = np.where((hb > 0)[:, None], seg[:, 1], cut)
        pts = np.vstack([a, b])
        if len(pts) >= 3:
            best = max(best, ConvexHull(np.column_stack([pts @ u, pts @ w])).area)
    return best


@pytest.fixture(scope="module")
def bottle_with_lip():
    m = shapes.bottle(6000)  # the cap (radius 1.6 cm) is a lip above the neck (1.25 cm)
    return m, plan(m, cage__keep_all=True)


def test_lipped_bottle_neck_is_a_geometric_cage_with_the_analytic_margin(bottle_with_lip):
    mesh, p = bottle_with_lip
    cages = [r for r in p.rings if r.cage.kind != "none"]
    assert len(cages) == 1, [(r.cage.kind, r.cage.reason) for r in p.rings]
    neck = cages[0]
    md = mesh.metadata
    r_n, r_l = md["neck_radius"], 0.016
    assert neck.cage.kind == "geometric" and neck.cage.stable
    assert abs(neck.points[:, 2].mean() - md["neck_z"]) < 0.03 * md["neck_z"]
    assert neck.cage.escape_length == pytest.approx(2 * math.pi * r_l, rel=0.03)
    assert neck.cage.margin == pytest.approx(2 * math.pi * (r_l - r_n), rel=0.03)
    # never deeper than this test's own explicit routes over the cap (upright and tilted)
    for normal in ([0, 0, 1], [0.5, 0, 0.866]):
        assert neck.cage.escape_length <= route_barrier(mesh, neck.points, True, normal) * 1.001
    # the default returns the neck only: no body circle, no cap circle
    default = plan(mesh)
    assert len(default.rings) == 1
    assert default.rings[0].length == pytest.approx(neck.length, rel=1e-9)
    assert default.rings[0].score == pytest.approx(1 - neck.length / neck.cage.escape_length)


def test_body_circles_are_one_neutral_family(bottle_with_lip):
    mesh, p = bottle_with_lip
    body = [r for r in p.rings if abs(r.length - 2 * math.pi * mesh.metadata["radius"]) < 0.01 * r.length]
    assert len(body) > 10
    reasons = [r.cage.reason for r in body]
    assert reasons.count("neutral") + reasons.count("unstable") == 1, reasons
    assert set(reasons) <= {"neutral", "unstable", "duplicate_family"}
    rep = next(r for r in body if r.cage.reason != "duplicate_family")
    assert rep.cage.family_extent > 0.5 * 0.58 * mesh.metadata["height"]
    # counted by reason
    stats = p.cage_stats
    assert stats["duplicate_family"] == sum(r.cage.reason == "duplicate_family" for r in p.rings)
    assert stats["rings"] == len(p.rings)


def test_thin_flange_is_passed_edgewise():
    mesh = flanged()
    p = plan(mesh)
    assert len(p.rings) == 1, p.messages
    neck = p.rings[0]
    assert abs(neck.points[:, 2].mean() - 0.108) < 0.003
    esc = neck.cage.escape_length
    # no loop shorter than 4 R passes a disk; a tilted loop passes it shorter than its rim
    assert 4 * R_F <= esc <= 0.9 * 2 * math.pi * R_F
    # and never more than this test's own explicit routes: upright, tilted and edgewise sweeps
    for tilt in (0, 60, 80, 85, 88):
        t = math.radians(tilt)
        assert esc <= route_barrier(mesh, neck.points, True, [math.sin(t), 0, math.cos(t)]) * 1.001


@pytest.mark.parametrize("make", [cylinder, lambda: shapes.ellipsoid(faces_hint=3000)])
def test_cylinder_and_ellipsoid_are_not_caged(make):
    mesh = make()
    assert plan(mesh).rings == []
    for r in plan(mesh, cage__keep_all=True).rings:
        assert r.cage.kind == "none"
        if r.cage.margin is not None:
            assert r.cage.margin < 1e-3 * r.length


def test_cylinder_rings_have_no_margin():
    mesh = cylinder()
    rings = plan(mesh, cage__keep_all=True).rings
    assert rings
    for r in rings:
        if r.cage.reason != "duplicate_family":
            assert r.cage.margin == pytest.approx(0.0, abs=1e-6)


def test_min_margin_decides_and_keep_all_returns_the_rest(bottle_with_lip):
    mesh, _ = bottle_with_lip
    margin = 2 * math.pi * (0.016 - mesh.metadata["neck_radius"])
    assert len(plan(mesh, cage__min_margin=0.9 * margin).rings) == 1
    deep = plan(mesh, cage__min_margin=1.1 * margin)
    assert deep.rings == [] and deep.cage_stats["no_margin"] == 1


def _supported_part(mesh, unsupported):
    """The mesh's faces whose three vertices are supported (this test's own mask)."""
    V, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    keep = ~unsupported(V)
    return type("Part", (), {"vertices": V, "faces": F[keep[F].all(axis=1)]})


def test_unsupported_geometry_holds_no_rope(bottle_with_lip):
    """Vertices a scan's cloud does not support (``plan_mesh(unsupported=...)``, the cloud
    path's guesses such as the bottom it closed against the table) hold no rope: with the lip
    above the neck unsupported, the neck is no cage, and this test's own sweep over the
    supported part above the neck finds no barrier beyond the ring's length plus the margin;
    with only the bottom unsupported (a bottle on a table) the neck keeps its cage and escape
    length, which the lip decides."""
    mesh, full = bottle_with_lip
    z_neck = mesh.metadata["neck_z"]
    neck = [r for r in full.rings if r.cage.kind == "geometric"][0]
    lip = lambda q: np.asarray(q)[:, 2] > z_neck + 0.002  # noqa: E731
    masked = plan_mesh(mesh.vertices, mesh.faces, {}, grasps=False, unsupported=lip)
    near = [r for r in masked.rings if abs(r.points[:, 2].mean() - z_neck) < 0.01]
    assert not near, [(r.cage.kind, r.length) for r in near]
    own = route_barrier(_supported_part(mesh, lip), neck.points, True, [0, 0, 1])
    assert own < neck.length + 0.006  # cage.min_margin: the supported part holds nothing
    # a side the input does not support at all (a scan's closed bottom inside a small ring):
    # nothing holds the rope there, however wide the other side is
    low = neck.points[:, 2].min() - 1e-4
    above = lambda q: np.asarray(q)[:, 2] > low  # noqa: E731
    bare = plan_mesh(mesh.vertices, mesh.faces, {}, grasps=False, unsupported=above)
    assert not [r for r in bare.rings if abs(r.points[:, 2].mean() - z_neck) < 0.01]
    from rope_caging.model.errors import InputError
    with pytest.raises(InputError, match="one bool per point"):
        plan_mesh(mesh.vertices, mesh.faces, {}, grasps=False, unsupported=lambda q: [True])
    bottom = lambda q: np.asarray(q)[:, 2] < 0.01  # noqa: E731
    table = plan_mesh(mesh.vertices, mesh.faces, {}, grasps=False, unsupported=bottom)
    kept = [r for r in table.rings if r.cage.kind == "geometric"]
    assert len(kept) == 1 and kept[0].length == pytest.approx(neck.length, rel=1e-9)
    assert kept[0].cage.escape_length == pytest.approx(neck.cage.escape_length, rel=1e-6)


def test_a_waist_without_stability_evidence_is_no_cage(bottle_with_lip, monkeypatch):
    """No perturbation came back (no offset loop, nothing converged): the neck is not certified."""
    import rope_caging.cage.classify as cage

    mesh, _ = bottle_with_lip
    monkeypatch.setattr(cage, "stability",
                        lambda surface, rings, *a: [("unknown", []) for _ in rings])
    p = plan(mesh, cage__keep_all=True)
    assert p.rings and all(r.cage.kind == "none" for r in p.rings)
    assert p.cage_stats["unverified"] >= 1 and p.cage_stats["geometric"] == 0
    assert plan(mesh).rings == []


def test_flat_torus_meridian_is_topological_and_not_its_inner_equator():
    from checks import gauss_linking

    R, r = 0.05, 0.015
    mesh = shapes.torus(R=R, r=r, faces_hint=3000)
    p = plan(mesh)
    kinds = [x.cage.kind for x in p.rings]
    assert kinds and set(kinds) == {"topological"}
    core = np.column_stack([R * np.cos(np.linspace(0, 2 * np.pi, 200, endpoint=False)),
                            R * np.sin(np.linspace(0, 2 * np.pi, 200, endpoint=False)),
                            np.full(200, mesh.bounds[:, 2].mean())])
    for ring in p.rings:
        outside = ring.points - 1e-3 * ring.normals
        assert abs(round(gauss_linking(outside, core))) == 1
        assert ring.length == pytest.approx(2 * math.pi * r, rel=0.05)
    everything = plan(mesh, cage__keep_all=True)
    equator = [x for x in everything.rings if abs(x.length - 2 * math.pi * (R - r)) < 0.03 * x.length]
    assert equator and all(x.cage.kind == "none" for x in equator)


def test_upright_torus_returns_a_handful_of_rings():
    p = plan(shapes.torus(faces_hint=4000, upright=True))
    assert 1 <= len(p.rings) <= 3
    assert all(r.cage.kind == "topological" for r in p.rings)


@pytest.mark.parametrize("shape,genus", [("torus", 1), ("mug", 1), ("genus2", 2), ("genus3", 3)])
@pytest.mark.parametrize("up", [[0, 0, 1], [1, 0, 0], [0, 0.6, 0.8]])
def test_genus_g_gets_g_topological_cages_in_any_pose(shape, genus, up):
    mesh = shapes.SHAPES[shape](faces_hint=4000)
    p = plan(mesh, up=up)
    topo = [r for r in p.rings if r.cage.kind == "topological"]
    assert len(topo) >= genus, p.messages
    assert all(not r.separating for r in topo)


def test_chair_is_classified_and_its_rings_counted():
    mesh = shapes.chair(faces_hint=4000)
    p = plan(mesh, cage__keep_all=True)
    assert p.rings and all(r.cage is not None for r in p.rings)
    counted = {k: v for k, v in p.cage_stats.items()
               if k in ("topological", "geometric", "unstable", "neutral", "no_margin",
                        "duplicate_family", "unclassified")}
    assert sum(counted.values()) == len(p.rings)
    # every unstable ring really re-stretched shorter or collapsed on one side
    for r in p.rings:
        if r.cage.reason == "unstable":
            assert set(r.cage.escape_route["perturbed"]) & {"shorter", "collapse"}


def test_json_carries_the_cage_and_the_counts(bottle_with_lip):
    _, p = bottle_with_lip
    d = json.loads(json.dumps(p.to_dict()))
    ring = d["rings"][0]
    assert set(ring["cage"]) >= {"kind", "length", "escape_length", "margin", "escape_route",
                                 "stable", "linking", "family_extent", "reason"}
    assert "moved" in ring and 0.0 <= ring["score"] <= 1.0
    assert d["cage"]["geometric"] == 1 and d["cage"]["rings"] == len(d["rings"])
