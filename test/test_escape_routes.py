"""Escape routes that follow the object (issue 16): bent spouts, coiled necks and tilted plates
with known ways off, computed here from the objects' own construction - the tube's cross-sections
along the way (each checked to hold no other part of the solid), and this file's own plane
sweeps - never with the planner's functions."""
import math

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from rope_caging.objects import shapes
from rope_caging.pipeline import plan_mesh

from test_cage import route_barrier

REL = 1.05  # no claimed escape length above an explicit route by more than 5 %


def plan(mesh, **params):
    return plan_mesh(mesh.vertices, mesh.faces, {"cage.keep_all": True, **params}, grasps=False)


def _sections(mesh):
    sec = mesh.metadata["sections"]
    return np.array(sec["centres"]), np.array(sec["tangents"]), np.array(sec["radii"])


def _loop_lengths(mesh):
    """Per section: the perimeter and smallest width of the convex hull of its polygon (the mesh's
    own vertices nearest to it, projected into its plane): the loop that surrounds the tube there.
    Also checks that no other part of the solid comes inside that loop's disk."""
    C, T, r = _sections(mesh)
    V = np.asarray(mesh.vertices)
    step = float(np.median(np.linalg.norm(np.diff(C, axis=0), axis=1)))
    per, wid = np.empty(len(C)), np.empty(len(C))
    for i in range(len(C)):
        a = np.array([1.0, 0, 0]) if abs(T[i, 0]) < 0.9 else np.array([0, 1.0, 0])
        u = np.cross(T[i], a)
        u /= np.linalg.norm(u)
        w = np.cross(T[i], u)
        q = V - C[i]
        along = q @ T[i]
        flat = np.column_stack([q @ u, q @ w])
        rad = np.linalg.norm(flat, axis=1)
        own = (np.abs(along) < 0.25 * step) & (rad > 0.9 * r[i]) & (rad < 1.1 * r[i])
        hull = ConvexHull(flat[own])
        per[i] = hull.area
        hv = flat[own][hull.vertices]
        e = np.roll(hv, -1, axis=0) - hv
        n = np.column_stack([-e[:, 1], e[:, 0]]) / np.linalg.norm(e, axis=1)[:, None]
        wid[i] = np.abs(n @ hv.T - np.einsum("ij,ij->i", n, hv)[:, None]).max(axis=1).min()
        if 0 < i < len(C) - 1:  # the end caps lie in the end sections' own planes
            inside = (np.abs(along) < 0.5 * step) & (rad < 0.8 * r[i])
            assert not inside.any(), f"section {i}: another part of the solid inside the loop"
    return per, wid


def _explicit(mesh, ring, per, wid):
    """(barrier, width) of this file's route off the tube from the section the ring surrounds:
    along the tube to whichever end needs the shorter largest loop."""
    C, _, r = _sections(mesh)
    c = ring.points.mean(axis=0)
    i = int(np.argmin(np.linalg.norm(C - c, axis=1)))
    assert np.linalg.norm(C[i] - c) < 0.3 * r[i], "the ring does not surround the tube"
    up, down = per[i:].max(), per[:i + 1].max()
    return min(up, down), (wid[i:].max() if up <= down else wid[:i + 1].max()), i


def _claims(p, min_margin=0.006):
    """The rings whose escape length is a claim: the cages, and the others whose margin passed
    (below that the search stops as soon as the ring is shown to be no cage, with an upper bound:
    cage.escape_length's documented early exit)."""
    return [x for x in p.rings if x.cage.escape_length is not None and x.cage.reason != "duplicate_family"
            and (x.cage.kind != "none" or x.cage.margin >= min_margin)]


TUBES = {
    "spout-10": lambda: shapes.bent_spout(spout_radius=0.010),
    "spout-13": lambda: shapes.bent_spout(spout_radius=0.013),
    "coil-11": lambda: shapes.coiled_neck(tube_radius=0.011),
    "coil-9.5": lambda: shapes.coiled_neck(tube_radius=0.0095),
}


@pytest.fixture(scope="module", params=sorted(TUBES))
def tube(request):
    mesh = TUBES[request.param]()
    per, wid = _loop_lengths(mesh)
    return request.param, mesh, plan(mesh), per, wid


def test_no_escape_length_exceeds_the_tubes_own_route(tube):
    name, mesh, p, per, wid = tube
    claims = _claims(p)
    every = [x for x in p.rings if x.cage.escape_length is not None]
    assert every, p.messages
    for ring in claims:
        explicit, _, _ = _explicit(mesh, ring, per, wid)
        assert ring.cage.escape_length <= REL * explicit, (name, ring.length, explicit)


def test_no_ring_on_the_constant_radius_tube_is_a_cage(tube):
    name, mesh, p, per, wid = tube
    C, _, r = _sections(mesh)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(C, axis=0), axis=1))])
    on_tube = 0
    for ring in p.rings:
        i = int(np.argmin(np.linalg.norm(C - ring.points.mean(axis=0), axis=1)))
        if s[i] >= mesh.metadata["constant_from_s"] + r[i]:
            on_tube += 1
            assert ring.cage.kind == "none", (name, ring.length, ring.cage.escape_length)
    assert on_tube, "no ring on the tube: nothing was checked"


def test_the_neck_is_a_cage_where_the_tube_is_wider_than_its_margin(tube):
    name, mesh, p, per, wid = tube
    cages = [x for x in p.rings if x.cage.kind == "geometric"]
    neck = 2 * math.pi * mesh.metadata["neck_radius"]
    wide = 2 * math.pi * mesh.metadata.get("spout_radius", mesh.metadata.get("tube_radius"))
    if wide - neck > 1.5 * 0.006:  # the default cage.min_margin, with room for the bounds
        assert len(cages) == 1 and cages[0].length == pytest.approx(neck, rel=0.02)
    elif wide - neck < 0.006:
        assert not cages


def test_escape_width_is_no_wider_than_the_tube_along_the_way(tube):
    name, mesh, p, per, wid = tube
    for ring in _claims(p):
        _, width, _ = _explicit(mesh, ring, per, wid)
        assert ring.cage.escape_width is not None
        assert ring.cage.escape_width <= width * 1.001, (name, ring.length, width)


@pytest.mark.parametrize("tilt", [45.0, 30.0])
def test_tilted_plate_no_longer_than_its_own_edgewise_sweeps(tilt):
    mesh = shapes.tilted_plate(plate_radius=0.017, tilt_deg=tilt)
    p = plan(mesh)
    neck = [x for x in p.rings if abs(x.points[:, 2].mean() - mesh.metadata["neck_z"]) < 0.004]
    assert neck and neck[0].cage.escape_length is not None
    ring = neck[0]
    # planes at right angles to the plate, turned about its normal, and tilted from it
    n = np.array(mesh.metadata["plate_normal"])
    e1 = np.cross(n, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    best = math.inf
    for phi in np.radians(np.arange(0, 180, 30)):
        for lean in np.radians([0.0, 20.0]):
            d = math.cos(lean) * (math.cos(phi) * e1 + math.sin(phi) * e2) + math.sin(lean) * n
            if d[2] < 0:
                d = -d
            if d[2] > 0.05:
                best = min(best, route_barrier(mesh, ring.points, True, d, n=150))
    assert ring.cage.escape_length <= REL * best, (ring.cage.escape_length, best)


def _t_head(bar=0.06, side=0.008, faces=12000):
    """A neck (waist 8 mm at z = 0.10, 10 mm at its top z = 0.12) under a bar ``bar`` long with a
    square section ``side`` across, built here with manifold3d: a T-shaped head."""
    import manifold3d as mf
    import trimesh

    from rope_caging.objects.shapes import revolved
    from test_cage import _ease

    top = 0.12
    body = revolved([np.array([[0, 0], [0.03, 0]]), np.array([[0.03, 0], [0.03, 0.07]]),
                     _ease(0.07, 0.10, 0.03, 0.008), _ease(0.10, top, 0.008, 0.010),
                     np.array([[0.010, top], [0, top]])], 4000)
    solid = mf.Manifold(mf.Mesh64(vert_properties=np.ascontiguousarray(body.vertices, dtype=np.float64),
                                  tri_verts=np.ascontiguousarray(body.faces, dtype=np.uint64)))
    solid = solid + mf.Manifold.cube([bar, side, side], True).translate([0.0, 0.0, top + side / 2 - 0.001])
    solid = solid.refine_to_length(math.sqrt(4 * solid.surface_area() / (math.sqrt(3) * faces)))
    out = solid.to_mesh64()
    mesh = trimesh.Trimesh(np.asarray(out.vert_properties[:, :3]), np.asarray(out.tri_verts, dtype=np.int64))
    assert mesh.is_watertight
    return mesh


def test_t_shaped_head_no_longer_than_its_own_plane_routes():
    """The Reeb tree of a T-shaped head splits at the bar into two long arms: both stay ways off
    (neither is a young branch to merge), and the claim stays below this file's plane routes."""
    mesh = _t_head()
    p = plan(mesh)
    neck = [x for x in p.rings if abs(x.points[:, 2].mean() - 0.10) < 0.004
            and x.cage.reason != "duplicate_family"]
    assert len(neck) == 1 and neck[0].cage.escape_length is not None
    ring = neck[0]
    assert ring.length == pytest.approx(2 * math.pi * 0.008, rel=0.02)
    best = math.inf
    for tilt in range(0, 90, 15):
        for az in (0.0, 45.0, 90.0):
            t, a = math.radians(tilt), math.radians(az)
            d = [math.sin(t) * math.cos(a), math.sin(t) * math.sin(a), math.cos(t)]
            best = min(best, route_barrier(mesh, ring.points, True, d, n=150))
    assert ring.cage.escape_length <= REL * best, (ring.cage.escape_length, best)


def test_young_branches_are_the_short_non_elder_ones():
    """The persistence simplification of a sampled Reeb tree (routes' young-branch merge), on a
    tree built here: a trunk of 12 levels; at level 1 a side branch that ends one level higher
    (young: merged), with a child of its own (young with it); at level 4 a side branch that goes on
    6 levels (a real arm: kept); at the trunk's top a split into two one-level tips, the higher
    (the elder) kept and the other merged. The merge only ever takes non-elder children ending
    within delta of their split."""
    from rope_caging.cage.routes import _young_branches

    par, glev = [-1], [0]

    def add(parent: int) -> int:
        par.append(parent)
        glev.append(glev[parent] + 1)
        return len(par) - 1

    trunk = [0]
    for _ in range(11):
        trunk.append(add(trunk[-1]))
    bump = add(trunk[1])  # level 2, splits off at level 1
    bump_tip = add(bump)  # level 3
    arm = [add(trunk[4])]
    for _ in range(5):
        arm.append(add(arm[-1]))  # levels 5..10
    low_tip = add(trunk[11])  # level 12
    high_tip = add(trunk[11])
    high_top = add(high_tip)  # level 13: this tip reaches higher
    order = np.argsort(glev, kind="stable")  # groups sorted by level, parents first
    rank = np.empty(len(order), dtype=np.int64)
    rank[order] = np.arange(len(order))
    p = np.array([rank[q] if q >= 0 else -1 for q in np.asarray(par)[order]])
    g = np.asarray(glev)[order]
    spacing = 1e-3
    young = _young_branches(p, g, spacing, delta=3.5 * spacing)[rank]
    assert young[[bump, bump_tip, low_tip]].all()
    assert not young[trunk].any() and not young[arm].any()
    assert not young[[high_tip, high_top]].any()
    # nothing is merged where every side branch is longer than delta
    assert not _young_branches(p, g, spacing, delta=0.5 * spacing).any()
