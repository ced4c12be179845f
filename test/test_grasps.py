"""Grasps from rings (Algorithm 1 / DESIGN.md §2) on meshes and rings built here.

The formulas and the hand model are re-derived in this file from their documented definitions,
and collision freedom is verified independently of rope_caging.collision: dense samples of the
object's surface must stay out of the palm box and finger capsules (analytic tests), and the
hand's key points must be outside the solid (a brute-force winding number)."""
from __future__ import annotations

import time

import numpy as np
import pytest
import trimesh

from rope_caging import shapes
from rope_caging.grasps import GraspResult, grasp_candidates, plan_grasps, ring_frames, sample_ring
from rope_caging.gripper import GripperGeometry
from rope_caging.params import Params
from rope_caging.results import Ring

# --------------------------------------------------------------------------------------------
# meshes and rings built in code


def neck_bottle(sections: int = 64, body: float = 0.03, neck: float = 0.0125,
                step: float | None = None) -> trimesh.Trimesh:
    """Revolved bottle [m]: body radius ``body``, a narrow neck (radius ``neck``) at z = 0.15.

    ``step`` splits the profile's segments to about that length (well-shaped triangles)."""
    corners = np.array([[0, 0], [body, 0], [body, 0.08], [neck, 0.15], [0.016, 0.175],
                        [0.016, 0.2], [0, 0.2]], float)
    profile = [corners[:1]]
    for a, b in zip(corners[:-1], corners[1:]):
        k = 1 if step is None else max(1, int(np.ceil(np.linalg.norm(b - a) / step)))
        profile.append(a + (b - a) * np.linspace(0, 1, k + 1)[1:, None])
    return trimesh.creation.revolve(np.vstack(profile), sections=sections)


def vertex_ring(mesh: trimesh.Trimesh, select: np.ndarray, centre: np.ndarray, axis: np.ndarray,
                rid: int = 0, score: float = 1.0) -> Ring:
    """A ring through the selected mesh vertices, ordered by angle about ``axis`` through
    ``centre``, with inward normals pointing from each point towards ``centre`` (exact for the
    circular cross-sections used here)."""
    idx = np.flatnonzero(select)
    p = mesh.vertices[idx]
    axis = axis / np.linalg.norm(axis)
    u = np.cross(axis, [1.0, 0, 0] if abs(axis[0]) < 0.9 else [0, 1.0, 0])
    u /= np.linalg.norm(u)
    w = np.cross(axis, u)
    d = p - centre
    order = np.argsort(np.arctan2(d @ w, d @ u))
    idx, p = idx[order], p[order]
    n = centre - p
    n -= np.outer(n @ axis, axis)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    length = float(np.linalg.norm(np.roll(p, -1, axis=0) - p, axis=1).sum())
    return Ring(id=rid, points=p, normals=n, edge_a=idx, edge_b=-np.ones(len(idx), int),
                edge_t=np.zeros(len(idx)), length=length, initial_length=length, score=score)


def neck_ring(mesh: trimesh.Trimesh, z: float = 0.15, rid: int = 0, score: float = 1.0) -> Ring:
    sel = np.abs(mesh.vertices[:, 2] - z) < 1e-9
    return vertex_ring(mesh, sel, np.array([0, 0, z]), np.array([0, 0, 1.0]), rid, score)


def circle_ring(centre, radius: float, n: int = 40, rid: int = 0, score: float = 1.0) -> Ring:
    """A horizontal circle (not on any mesh) with normals towards its centre."""
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    p = np.asarray(centre, float) + radius * np.column_stack([np.cos(t), np.sin(t), 0 * t])
    nrm = -(p - centre) / radius
    return Ring(id=rid, points=p, normals=nrm, edge_a=np.zeros(n, int), edge_b=-np.ones(n, int),
                edge_t=np.zeros(n), length=2 * np.pi * radius, initial_length=0.0, score=score)


def torus_and_ring(minor: float = 0.01) -> tuple[trimesh.Trimesh, Ring]:
    """A flat torus (major radius 5 cm) and the ring around its tube in the plane y = 0."""
    t = trimesh.creation.torus(0.05, minor, major_sections=48, minor_sections=24)
    sel = (np.abs(t.vertices[:, 1]) < 1e-12) & (t.vertices[:, 0] > 0)
    return t, vertex_ring(t, sel, np.array([0.05, 0, 0]), np.array([0, 1.0, 0]))


# --------------------------------------------------------------------------------------------
# independent geometry


def seg_dist(q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of points q (m, 3) to the segment a-b."""
    d = b - a
    t = np.clip(((q - a) @ d) / max(d @ d, 1e-300), 0.0, 1.0)
    return np.linalg.norm(q - (a + t[:, None] * d), axis=1)


def polyline_dist(q: np.ndarray, pts: np.ndarray) -> float:
    """Distance from one point to the closed polyline ``pts``."""
    return min(float(seg_dist(q[None], a, b)[0]) for a, b in zip(pts, np.roll(pts, -1, axis=0)))


def winding(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    tri = vertices[faces]
    a, b, c = (tri[None, :, k] - points[:, None] for k in range(3))
    la, lb, lc = (np.linalg.norm(x, axis=2) for x in (a, b, c))
    dot = lambda u, v: np.einsum("ijk,ijk->ij", u, v)  # noqa: E731
    det = dot(a, np.cross(b, c))
    den = la * lb * lc + dot(a, b) * lc + dot(b, c) * la + dot(c, a) * lb
    return np.arctan2(det, den).sum(axis=1) / (2 * np.pi)


def quat_matrix(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def hand_model(g, p: Params) -> dict[str, np.ndarray]:
    """The documented hand model (gripper.py docstring), derived from a grasp's pose and tips."""
    R, pg = g.rotation, g.position
    x, y = R[:, 0], R[:, 1]
    size, off = np.array(p["gripper.palm_size"]), np.array(p["gripper.palm_offset"])
    front = off[0] + size[0] / 2
    loc = (g.fingertips - pg) @ R  # tips in hand coordinates
    half = (max(loc[0, 1], -loc[1, 1]) + 2 * p["tau_tip"] + p["gripper.finger_radius"]
            + p["collision_margin"])
    roots = np.array([pg + front * x + half * y, pg + front * x - half * y])
    knuckles = roots + (loc[:, 0] - front)[:, None] * x
    return {"R": R, "centre": pg + R @ off, "size": size, "roots": roots, "knuckles": knuckles,
            "tips": g.fingertips, "opening": 2 * half}


def hand_violations(mesh: trimesh.Trimesh, surface: np.ndarray, g, p: Params) -> list[str]:
    """What is wrong with a grasp's hand against the object, found without rope_caging code."""
    h = hand_model(g, p)
    out = []
    loc = (surface - h["centre"]) @ h["R"]
    if np.any(np.all(np.abs(loc) < h["size"] / 2, axis=1)):
        out.append("object inside palm")
    rad = p["gripper.finger_radius"]
    for f in range(2):
        for a, b in ((h["roots"][f], h["knuckles"][f]), (h["knuckles"][f], h["tips"][f])):
            if np.any(seg_dist(surface, a, b) < rad):
                out.append("object inside finger")
    corners = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)]) * h["size"] / 2
    key = np.vstack([h["centre"], h["centre"] + corners @ h["R"].T, h["roots"], h["knuckles"],
                     h["tips"]])
    if np.any(winding(mesh.vertices, mesh.faces, key) > 0.5):
        out.append("hand inside object")
    return out


def surface_samples(mesh: trimesh.Trimesh, count: int = 40000) -> np.ndarray:
    pts, _ = trimesh.sample.sample_surface(mesh, count, seed=7)
    return np.vstack([pts, mesh.vertices])


# --------------------------------------------------------------------------------------------
# sampling and frames


def test_sample_ring_is_even_by_arc_length_on_the_polyline() -> None:
    # an irregular closed polyline: a rectangle with uneven point spacing
    pts = np.array([[0, 0, 0], [0.01, 0, 0], [0.04, 0, 0], [0.04, 0.02, 0], [0.0, 0.02, 0]], float)
    nrm = np.tile([0, 0, 1.0], (5, 1))
    s, n = sample_ring(pts, nrm, 12)
    assert s.shape == (12, 3) and n.shape == (12, 3)
    assert np.allclose(s[0], pts[0])
    gaps = np.linalg.norm(np.roll(s, -1, axis=0) - s, axis=1)
    # samples 0.01 m apart along a 0.12 m perimeter; chords across corners are shorter
    straight = [g for i, g in enumerate(gaps) if i not in (3, 5, 9, 11)]
    assert np.allclose(straight, 0.01)
    assert all(polyline_dist(q, pts) < 1e-12 for q in s)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0)


def test_sample_ring_interpolates_and_renormalises_normals() -> None:
    pts = np.array([[0, 0, 0], [1.0, 0, 0], [1.0, 1.0, 0], [0, 1.0, 0]])
    nrm = np.array([[0, 1.0, 0], [-1.0, 0, 0], [0, -1.0, 0], [1.0, 0, 0]])
    s, n = sample_ring(pts, nrm, 8)
    assert np.allclose(s[1], [0.5, 0, 0])
    assert np.allclose(n[1], np.array([-1, 1, 0]) / np.sqrt(2))
    assert np.allclose(n[0], nrm[0]) and np.allclose(n[2], nrm[1])


def test_ring_frames_are_right_handed_and_follow_normal_and_tangent() -> None:
    rng = np.random.default_rng(1)
    nrm = rng.normal(size=(50, 3))
    tan = rng.normal(size=(50, 3))
    R, ok = ring_frames(nrm, tan)
    assert ok.all()
    assert np.allclose(np.einsum("nji,njk->nik", R, R), np.eye(3))
    assert np.allclose(np.linalg.det(R), 1.0)
    assert np.allclose(R[:, :, 0], nrm / np.linalg.norm(nrm, axis=1, keepdims=True))
    assert np.all(np.einsum("ij,ij->i", R[:, :, 1], tan) > 0)
    _, bad = ring_frames(np.array([[1.0, 0, 0]]), np.array([[2.0, 0, 0]]))
    assert not bad[0]


# --------------------------------------------------------------------------------------------
# grasps on a bottle neck


@pytest.fixture(scope="module")
def bottle():
    mesh = neck_bottle()
    ring = neck_ring(mesh)
    return mesh, ring, surface_samples(mesh)


def test_bottle_neck_grasps_satisfy_algorithm_1(bottle) -> None:
    mesh, ring, surface = bottle
    p = Params()
    res = plan_grasps(mesh.vertices, mesh.faces, [ring], p)
    assert isinstance(res, GraspResult)
    n = p["samples_per_ring"]
    assert len(res.grasps) >= n // 2, res.rejections
    assert res.rejected == sum(res.rejections.values()) == n - len(res.grasps)
    for g in res.grasps:
        R = g.rotation
        x, y = R[:, 0], R[:, 1]
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(R), 1.0)
        assert np.isclose(np.linalg.norm(g.orientation), 1.0)
        assert np.allclose(quat_matrix(g.orientation), R, atol=1e-9)  # identity tool correction
        pr = g.position + p["tau_g"] * x
        assert polyline_dist(pr, ring.points) < 1e-9
        assert np.allclose(pr, g.sample)
        # x is the inward normal: at the neck it points horizontally at the axis
        assert np.allclose(x, -np.array([pr[0], pr[1], 0]) / np.hypot(pr[0], pr[1]), atol=1e-9)
        assert abs(y[2]) < 1e-9  # the neck ring is horizontal
        proj = (ring.points - pr) @ y
        t0, t1 = proj.max() - p["tau_tip"], proj.min() + p["tau_tip"]
        assert np.allclose(g.fingertips[0], pr + p["tau_f"] * x + t0 * y, atol=1e-12)
        assert np.allclose(g.fingertips[1], pr + p["tau_f"] * x + t1 * y, atol=1e-12)
        assert np.isclose(g.width, proj.max() - proj.min())
        assert 0 <= np.linalg.norm(g.fingertips[0] - g.fingertips[1]) < g.width
        assert g.ring_id == ring.id and g.score == ring.score
        assert hand_violations(mesh, surface, g, p) == []
        h = hand_model(g, p)
        assert h["opening"] <= p["gripper.max_opening"]
        reach = (np.linalg.norm(h["knuckles"] - h["roots"], axis=1)
                 + np.linalg.norm(h["tips"] - h["knuckles"], axis=1))
        assert np.all(reach <= p["gripper.finger_length"] + 1e-12)


def test_rejected_collisions_are_real(bottle) -> None:
    """Candidates dropped for collision do intersect the object (so the check above can fail)."""
    mesh, ring, surface = bottle
    p = Params({"tau_f": 0.02})  # tips too shallow: they end inside the neck's cross-section
    res = plan_grasps(mesh.vertices, mesh.faces, [ring], p)
    assert res.rejections.get("finger_collision", 0) > 0
    kept = {tuple(np.round(g.sample, 12)) for g in res.grasps}
    dropped = [c.grasp for c in grasp_candidates(ring, p)
               if c.reason is None and tuple(np.round(c.grasp.sample, 12)) not in kept]
    assert dropped
    assert all(hand_violations(mesh, surface, g, p) for g in dropped)


def test_bottle_body_is_too_thick_to_cage(bottle) -> None:
    mesh, _, _ = bottle
    ring = neck_ring(mesh, z=0.08)  # the body's top rim: radius 3 cm, the tips end inside
    res = plan_grasps(mesh.vertices, mesh.faces, [ring], Params())
    assert res.grasps == []
    assert set(res.rejections) <= {"finger_collision", "palm_collision"}


def test_library_bottle_gets_neck_grasps() -> None:
    mesh = shapes.bottle(faces_hint=4000)
    z = mesh.metadata["neck_z"]
    ring = neck_ring(mesh, z=z)
    assert len(ring.points) >= 16
    res = plan_grasps(mesh.vertices, mesh.faces, [ring], Params())
    assert len(res.grasps) >= 8, res.rejections
    surface = surface_samples(mesh, 30000)
    for g in res.grasps[::3]:
        assert hand_violations(mesh, surface, g, Params()) == []


# --------------------------------------------------------------------------------------------
# handles, holes, hands that do not fit


def test_torus_ring_gets_grasps_that_are_free() -> None:
    mesh, ring = torus_and_ring(minor=0.01)
    p = Params()
    res = plan_grasps(mesh.vertices, mesh.faces, [ring], p)
    assert len(res.grasps) >= 4, res.rejections
    assert res.rejections.get("palm_collision", 0) > 0  # hands in the hole hit the far side
    surface = surface_samples(mesh, 30000)
    for g in res.grasps:
        assert hand_violations(mesh, surface, g, p) == []
        # the fingers pass around the tube: tips beyond its centre along the approach
        assert np.all((g.fingertips - np.array([0.05, 0, 0])) @ g.rotation[:, 0] > 0)


@pytest.mark.parametrize("override, reason", [
    ({"gripper.max_opening": 0.02}, "opening"),
    ({"gripper.finger_length": 0.05}, "reach"),
    ({"tau_tip": 0.0}, "tip_gap"),
    ({"tau_tip": 0.02}, "tips_cross"),
])
def test_hand_that_cannot_cage_gets_no_grasps_and_says_why(bottle, override, reason) -> None:
    mesh, ring, _ = bottle
    p = Params(override)
    res = plan_grasps(mesh.vertices, mesh.faces, [ring], p)
    assert res.grasps == []
    assert res.rejections == {reason: p["samples_per_ring"]}
    assert res.rejected == p["samples_per_ring"]


def test_fingers_thicker_than_the_hole_get_no_grasps() -> None:
    mesh, ring = torus_and_ring(minor=0.01)  # hole radius 4 cm
    p = Params({"gripper.finger_radius": 0.045, "gripper.finger_length": 0.3,
                "gripper.max_opening": 0.5})
    res = plan_grasps(mesh.vertices, mesh.faces, [ring], p)
    assert res.grasps == []
    assert set(res.rejections) <= {"finger_collision", "palm_collision"}
    assert res.rejected == p["samples_per_ring"]


def test_hand_buried_in_the_object_is_rejected_as_inside() -> None:
    big = trimesh.creation.icosphere(3, 0.5)
    ring = circle_ring([0, 0, 0], 0.01)
    res = plan_grasps(big.vertices, big.faces, [ring], Params())
    assert res.grasps == [] and res.rejections == {"inside": Params()["samples_per_ring"]}


# --------------------------------------------------------------------------------------------
# ranking, limits, tool frame


def test_ranking_order_scores_and_max_grasps(bottle) -> None:
    mesh, ring, _ = bottle
    a = neck_ring(mesh, rid=7, score=0.9)
    b = neck_ring(mesh, rid=3, score=0.4)
    b.points = np.roll(b.points, 2, axis=0)[::-1]  # other start and direction: other samples
    b.normals = np.roll(b.normals, 2, axis=0)[::-1]
    p = Params({"samples_per_ring": 8})
    res = plan_grasps(mesh.vertices, mesh.faces, [a, b], p)
    ids = [g.ring_id for g in res.grasps]
    assert ids == sorted(ids, key=lambda i: 0 if i == 7 else 1) and set(ids) == {3, 7}
    assert [g.score for g in res.grasps] == [0.9 if i == 7 else 0.4 for i in ids]
    # within a ring, sample order: consecutive samples one arc-length step apart
    first = [g.sample for g in res.grasps if g.ring_id == 7]
    assert polyline_dist(first[0], a.points) < 1e-9
    capped = plan_grasps(mesh.vertices, mesh.faces, [a, b], p.replace(max_grasps=3))
    assert len(capped.grasps) == 3
    assert [np.allclose(g.position, h.position) for g, h in zip(capped.grasps, res.grasps)] == [True] * 3


def test_tool_frame_correction_is_applied_to_the_orientation(bottle) -> None:
    mesh, ring, _ = bottle
    q = np.array([0, 0, np.sin(np.pi / 4), np.cos(np.pi / 4)])  # +90 deg about the tool z
    p = Params({"tool_frame_rotation": list(2.0 * q)})  # not unit: normalised
    res = plan_grasps(mesh.vertices, mesh.faces, [ring], p)
    assert res.grasps
    for g in res.grasps:
        assert np.isclose(np.linalg.norm(g.orientation), 1.0)
        assert np.allclose(quat_matrix(g.orientation), g.rotation @ quat_matrix(q), atol=1e-9)


def test_grasp_candidates_report_every_sample(bottle) -> None:
    _, ring, _ = bottle
    cands = grasp_candidates(ring, Params({"samples_per_ring": 10}))
    assert len(cands) == 10
    assert all(c.reason is None for c in cands)
    geom = GripperGeometry.from_params(Params())
    for c in cands:
        assert np.all(c.reach <= geom.finger_length) and c.opening <= geom.max_opening
        # roots on the palm's front face, which holds the hand position with the defaults
        assert np.allclose((c.roots - c.grasp.position) @ c.grasp.rotation[:, 0], geom.palm_front)


def test_straight_fingers_cannot_wrap_the_neck(bottle) -> None:
    """The rigid-finger alternative: segments root -> tip cut through a convex neck."""
    mesh, ring, _ = bottle
    geom = GripperGeometry.from_params(Params(), finger_shape="straight")
    res = plan_grasps(mesh.vertices, mesh.faces, [ring], Params(), geom=geom)
    assert res.grasps == [] and set(res.rejections) == {"finger_collision"}


# --------------------------------------------------------------------------------------------
# timing


def test_20_rings_16_samples_on_20k_faces() -> None:
    """Every candidate is either returned or counted as rejected (time: see bench/)."""
    mesh = neck_bottle(sections=88, step=2 * np.pi * 0.03 / 88)
    assert len(mesh.faces) >= 20000
    rings = []
    for k in range(20):
        r = neck_ring(mesh, rid=k, score=1.0 - 0.01 * k)
        r.points = np.roll(r.points, 7 * k, axis=0)  # other sample positions
        r.normals = np.roll(r.normals, 7 * k, axis=0)
        rings.append(r)
    t0 = time.perf_counter()
    res = plan_grasps(mesh.vertices, mesh.faces, rings, Params())
    wall = time.perf_counter() - t0
    print(f"\nplan_grasps: {len(rings)} rings x 16 samples on {len(mesh.faces)} faces: "
          f"{wall * 1e3:.0f} ms ({len(res.grasps)} grasps, rejections {res.rejections})")
    assert len(res.grasps) + res.rejected == 320
    assert len(res.grasps) > 100
    assert res.seconds <= wall


def test_degenerate_ring_is_rejected_not_crashing(bottle) -> None:
    mesh, _, _ = bottle
    point = circle_ring([0, 0, 0.15], 0.0125, n=1)  # one point: zero length, no tangent
    res = plan_grasps(mesh.vertices, mesh.faces, [point], Params({"samples_per_ring": 4}))
    assert res.grasps == [] and res.rejections == {"degenerate_frame": 4}
