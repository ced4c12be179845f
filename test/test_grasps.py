"""Grasps from rings (Algorithm 1 / DESIGN.md §2) on meshes and rings built here.

The formulas and the hand model are re-derived in this file from their documented definitions,
and every property is verified independently of rope_caging.grasp.grasps / gripper / collision:
- enclosure: the ring's points, in the hand plane, inside the closing loop palm face -> finger 0
  -> gap -> finger 1 (matplotlib's point-in-polygon) and clear of the fingers by their radius;
- tips past the far side: the tips' depth along x beyond the ring's deepest point;
- collision: dense samples of the object's surface outside the palm box and finger capsules, and
  outside the swept open hand (the palm box lengthened back by the approach distance, straight
  finger capsules from the pre-grasp roots to the open tips); the hand's key points outside the
  solid (a brute-force winding number);
- the table: every hand and approach point above the support plane by the clearance."""
from __future__ import annotations

import time

import numpy as np
import pytest
import trimesh

from matplotlib.path import Path as MplPath

from checks import winding_number as winding
from rope_caging.objects import shapes
from rope_caging.grasp.grasps import (GraspResult, Support, grasp_candidates, plan_grasps, ring_frames,
                                sample_ring)
from rope_caging.grasp.gripper import GripperGeometry
from rope_caging.model.params import Params as _Params
from rope_caging.model.results import Cage, Plan, Ring

RIGID = {"gripper.model": "rigid"}


def Params(values=None) -> _Params:  # noqa: N802 - stands in for the class
    """The rigid hand's parameters: this file checks the rigid model (``gripper.model: rigid``,
    the hook-shaped straight fingers); the soft hand, the default, is in test_soft_hand.py."""
    return _Params({**RIGID, **dict(values or {})})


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
# independent checkers of the properties (enclosure, sweep, table)


def section_ring(mesh: trimesh.Trimesh, z: float, rid: int = 0, score: float = 1.0) -> Ring:
    """The ring through the mesh vertices at height z (a horizontal vertex section, ordered by
    angle about its centroid) with inward normals from the mesh (horizontal part)."""
    idx = np.flatnonzero(np.abs(mesh.vertices[:, 2] - z) < 1e-9)
    p = mesh.vertices[idx]
    c = p.mean(axis=0)
    order = np.argsort(np.arctan2(p[:, 1] - c[1], p[:, 0] - c[0]))
    idx, p = idx[order], p[order]
    n = -np.asarray(mesh.vertex_normals)[idx].copy()
    n[:, 2] = 0.0
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    length = float(np.linalg.norm(np.roll(p, -1, axis=0) - p, axis=1).sum())
    return Ring(id=rid, points=p, normals=n, edge_a=idx, edge_b=-np.ones(len(idx), int),
                edge_t=np.zeros(len(idx)), length=length, initial_length=length, score=score)


def _plane_coords(g, pts: np.ndarray) -> np.ndarray:
    """Points in the hand plane: (a, b) = ((p - p_g)·x, (p - p_g)·y)."""
    return (np.asarray(pts) - g.position) @ g.rotation[:, :2]


def enclosure_violations(g, ring_points: np.ndarray, p: Params) -> list[str]:
    """The ring's cross-section must lie inside the loop palm face -> finger 0 -> gap -> finger 1
    and stay a finger radius away from the fingers' centre-lines; the tips must pass its far
    side by more than their radius."""
    h = hand_model(g, p)
    out = []
    poly = _plane_coords(g, [h["roots"][1], h["roots"][0], h["knuckles"][0], h["tips"][0],
                             h["tips"][1], h["knuckles"][1]])
    q = _plane_coords(g, ring_points)
    if not MplPath(np.vstack([poly, poly[:1]]), closed=True).contains_points(q).all():
        out.append("ring outside the closing loop")
    q3 = np.column_stack([q, np.zeros(len(q))])
    p3 = np.column_stack([poly, np.zeros(len(poly))])
    r = p["gripper.finger_radius"]
    for a, b in ((1, 2), (2, 3), (4, 5), (5, 0)):
        if np.any(seg_dist(q3, p3[a], p3[b]) < r - 1e-12):
            out.append("ring within a finger's radius")
    x = g.rotation[:, 0]
    far = ((ring_points - g.sample) @ x).max()
    if np.any((g.fingertips - g.sample) @ x <= far + r):
        out.append("tips short of the ring's far side")
    return out


def sweep_model(g, p: Params) -> dict[str, np.ndarray]:
    """The open hand's approach from the documented model: palm box lengthened back by the
    approach distance; straight fingers from the pre-grasp roots to the open tips."""
    h = hand_model(g, p)
    d = p["approach_distance"]
    x = g.rotation[:, 0]
    reach = (np.linalg.norm(h["knuckles"] - h["roots"], axis=1)
             + np.linalg.norm(h["tips"] - h["knuckles"], axis=1))
    return {"centre": h["centre"] - 0.5 * d * x, "size": h["size"] + np.array([d, 0.0, 0.0]),
            "a": h["roots"] - d * x, "b": h["roots"] + reach[:, None] * x}


def approach_violations(surface: np.ndarray, g, p: Params) -> list[str]:
    s = sweep_model(g, p)
    out = []
    loc = (surface - s["centre"]) @ g.rotation
    if np.any(np.all(np.abs(loc) < s["size"] / 2, axis=1)):
        out.append("object inside the swept palm")
    for f in range(2):
        if np.any(seg_dist(surface, s["a"][f], s["b"][f]) < p["gripper.finger_radius"]):
            out.append("object inside a swept finger")
    if not np.allclose(g.pre_grasp_position, g.position - p["approach_distance"] * g.rotation[:, 0]):
        out.append("pre-grasp pose not approach_distance back along -x")
    return out


def table_violations(g, p: Params, height: float, up=(0.0, 0.0, 1.0)) -> list[str]:
    up = np.asarray(up, float)
    h, s = hand_model(g, p), sweep_model(g, p)
    corners = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)]) * s["size"] / 2
    box = s["centre"] + corners @ g.rotation.T
    r = p["gripper.finger_radius"]
    fingers = np.vstack([h["roots"], h["knuckles"], h["tips"], s["a"], s["b"]])
    low = min((box @ up).min(), (fingers @ up).min() - r)
    return [] if low >= height + p["table_clearance"] - 1e-12 else [f"hand {height - low:.4f} m low"]


def all_violations(mesh, surface, ring_points, g, p, height=None) -> list[str]:
    out = enclosure_violations(g, ring_points, p) + hand_violations(mesh, surface, g, p)
    out += approach_violations(surface, g, p)
    if height is not None:
        out += table_violations(g, p, height)
    return out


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
        depth = ((ring.points - pr) @ x).max()  # the neck's diameter along x
        assert 2 * 0.0125 * np.cos(np.pi / 64) - 1e-9 <= depth <= 2 * 0.0125 + 1e-9
        t0, t1 = proj.max() - p["tau_tip"], proj.min() + p["tau_tip"]
        d = depth + p["tau_f"]  # past the far side by the clearance tau_f
        assert np.allclose(g.fingertips[0], pr + d * x + t0 * y, atol=1e-12)
        assert np.allclose(g.fingertips[1], pr + d * x + t1 * y, atol=1e-12)
        assert np.isclose(g.width, proj.max() - proj.min())
        assert 0 <= np.linalg.norm(g.fingertips[0] - g.fingertips[1]) < g.width
        assert np.isclose(g.closing_width, np.linalg.norm(g.fingertips[0] - g.fingertips[1]))
        h = hand_model(g, p)
        assert np.isclose(g.open_width, h["opening"]) and g.open_width > g.closing_width
        assert g.ring_id == ring.id
        assert all_violations(mesh, surface, ring.points, g, p, height=0.0) == []
        assert h["opening"] <= p["gripper.max_opening"]
        reach = (np.linalg.norm(h["knuckles"] - h["roots"], axis=1)
                 + np.linalg.norm(h["tips"] - h["knuckles"], axis=1))
        assert np.all(reach <= p["gripper.finger_length"] + 1e-12)
        assert np.allclose(g.retreat, [0, 0, 1]) and np.allclose(g.approach, x)
        assert g.approach_distance == p["approach_distance"]


def test_rejected_collisions_are_real(bottle) -> None:
    """Candidates dropped for collision do intersect the object (so the checks can fail)."""
    mesh, ring, surface = bottle
    p = Params({"tau_g": 0.005, "gripper.palm_size": [0.03, 0.09, 0.12]})  # a tall palm: shoulder
    res = plan_grasps(mesh.vertices, mesh.faces, [ring], p)
    assert res.grasps == [] and res.rejections == {"palm_collision": p["samples_per_ring"]}
    for c in grasp_candidates(ring, p):
        assert "object inside palm" in hand_violations(mesh, surface, c.grasp, p)


def test_tips_short_of_the_far_side_fail_the_independent_check(bottle) -> None:
    """The paper's fixed tau_f tips (3 cm from p_r on a 2.5 cm neck: not past the far side by a
    finger radius) are flagged by the checker, and a tip clearance below the finger radius is
    rejected by the planner as not enclosing."""
    mesh, ring, _ = bottle
    p = Params()
    g = plan_grasps(mesh.vertices, mesh.faces, [ring], p).grasps[0]
    x = g.rotation[:, 0]
    short = Grasp_with_tips(g, g.fingertips - ((g.fingertips - g.sample) @ x)[:, None] * x
                            + 0.03 * x)
    assert "tips short of the ring's far side" in enclosure_violations(short, ring.points, p)
    # tips reaching 5 mm across with a 3 mm clearance: the curled finger ends touch the far side
    thin = Params({"tau_f": 0.003, "tau_tip": 0.005})
    res = plan_grasps(mesh.vertices, mesh.faces, [ring], thin)
    assert res.grasps == [] and res.rejections == {"not_enclosing": p["samples_per_ring"]}


def Grasp_with_tips(g, tips):
    import copy

    h = copy.copy(g)
    h.fingertips = np.asarray(tips, float)
    return h


@pytest.mark.parametrize("override, reason", [
    ({"gripper.max_opening": 0.02}, "opening"),
    ({"gripper.finger_length": 0.05}, "reach"),
    ({"tau_tip": 0.0}, "tip_gap"),
    ({"tau_tip": 0.02}, "tips_cross"),
    ({"tau_f": 0.0}, "not_enclosing"),
])
def test_hand_that_cannot_cage_gets_no_grasps_and_says_why(bottle, override, reason) -> None:
    mesh, ring, _ = bottle
    p = Params(override)
    res = plan_grasps(mesh.vertices, mesh.faces, [ring], p)
    assert res.grasps == []
    assert res.rejections == {reason: p["samples_per_ring"]}
    assert res.rejected == p["samples_per_ring"]


# --------------------------------------------------------------------------------------------
# the rhombus bar: tips must pass the far side


def test_rhombus_bar_gets_no_grasp_with_tips_short_of_its_far_side() -> None:
    bar = shapes.rhombus_bar()
    zs = np.unique(bar.vertices[:, 2])
    ring = section_ring(bar, zs[len(zs) // 2])
    surface = surface_samples(bar, 30000)
    # the default hand cannot open around 20 cm nor reach past 20 cm: nothing, not a bad grasp
    res = plan_grasps(bar.vertices, bar.faces, [ring], Params())
    assert res.grasps == [] and set(res.rejections) <= {"opening", "reach"}
    # a big hand can: every grasp's tips pass the far side (10 cm deep from the acute corners)
    big = Params({"gripper.finger_length": 0.5, "gripper.max_opening": 0.4,
                  "gripper.palm_size": [0.03, 0.3, 0.04], "samples_per_ring": 24})
    res = plan_grasps(bar.vertices, bar.faces, [ring], big)
    assert len(res.grasps) >= 8, res.rejections
    deepest = 0.0
    for g in res.grasps:
        assert all_violations(bar, surface, ring.points, g, big, height=0.0) == []
        deepest = max(deepest, float(((ring.points - g.sample) @ g.rotation[:, 0]).max()))
    assert deepest > 0.05  # samples near the obtuse or acute corners: the ring is deep there


# --------------------------------------------------------------------------------------------
# household objects with the default hand; the whole pipeline on a bottle and a mug


@pytest.mark.parametrize("make", ["neck_bottle", "bottle", "flat_bottle"])
def test_default_hand_encloses_the_necks_of_household_bottles(make) -> None:
    mesh = {"neck_bottle": neck_bottle, "bottle": lambda: shapes.bottle(faces_hint=4000),
            "flat_bottle": lambda: shapes.flat_bottle(faces_hint=5000)}[make]()
    z = mesh.metadata.get("neck_z", 0.15)
    ring = section_ring(mesh, z)
    assert len(ring.points) >= 16
    p = Params()
    res = plan_grasps(mesh.vertices, mesh.faces, [ring], p)
    assert len(res.grasps) >= 8, res.rejections
    surface = surface_samples(mesh, 30000)
    for g in res.grasps:
        assert all_violations(mesh, surface, ring.points, g, p, height=0.0) == [], make


def test_flat_bottle_body_scores_differ_and_are_sorted() -> None:
    """On the elliptic (10 x 4 cm) body, samples differ in depth, width and clearances: the
    scores differ within the ring, the best comes first, and it is the maximum."""
    mesh = shapes.flat_bottle(faces_hint=5000)
    zs = np.unique(mesh.vertices[:, 2])
    ring = section_ring(mesh, zs[np.argmin(np.abs(zs - 0.06))])
    p = Params({"samples_per_ring": 32})
    res = plan_grasps(mesh.vertices, mesh.faces, [ring], p)
    assert len(res.grasps) >= 4, res.rejections
    scores = [g.score for g in res.grasps]
    assert scores == sorted(scores, reverse=True) and scores[0] == max(scores)
    assert len(set(np.round(scores, 9))) > 1
    surface = surface_samples(mesh, 30000)
    for g in res.grasps:
        assert all_violations(mesh, surface, ring.points, g, p, height=0.0) == []


@pytest.fixture(scope="module")
def pipeline_plans():
    from rope_caging.pipeline import plan_mesh

    out = {}
    for name, mesh in (("bottle", shapes.bottle(faces_hint=3000)), ("mug", shapes.mug(faces_hint=4000))):
        out[name] = (mesh, plan_mesh(mesh.vertices, mesh.faces, Params()))
    return out


@pytest.mark.parametrize("name", ["bottle", "mug"])
def test_pipeline_grasps_enclose_stay_above_the_table_and_approach_freely(pipeline_plans, name) -> None:
    mesh, plan = pipeline_plans[name]
    p = Params()
    assert plan.grasps, plan.rejections
    assert all(r.cage is not None and r.cage.kind != "none" for r in plan.rings)  # cages only
    rings = {r.id: r for r in plan.rings}
    surface = surface_samples(trimesh.Trimesh(plan.vertices, plan.faces), 30000)
    pm = trimesh.Trimesh(plan.vertices, plan.faces, process=False)
    for g in plan.grasps:
        assert all_violations(pm, surface, rings[g.ring_id].points, g, p, height=0.0) == []
        cage = rings[g.ring_id].cage
        assert g.margins["cage_kind"] == cage.kind
        if cage.kind == "geometric":  # the closed hand holds what the rope would: a loop or hole check
            assert g.margins["cage"] == pytest.approx(cage.margin) and g.margins["loop"] > 0.0
            assert (g.margins["loop_length"] < cage.escape_length
                    or g.margins["hole_width"] < cage.escape_width)
        else:
            assert g.margins["cage"] is None and g.margins["loop"] is None
    scores = [g.score for g in plan.grasps]
    assert scores == sorted(scores, reverse=True)
    d = plan.to_dict()
    assert d["grasps"][0]["margins"]["clearance"] == plan.grasps[0].margins["clearance"]
    assert set(d["grasps"][0]) >= {"pre_grasp", "approach", "retreat", "open_width",
                                   "closing_width", "margins"}
    assert d["support_plane"]["height"] == pytest.approx(0.0, abs=1e-12)


# --------------------------------------------------------------------------------------------
# cage records: loop_too_long and the cage margin


def test_geometric_cage_rejects_a_closing_loop_longer_than_the_escape(bottle) -> None:
    mesh, ring, _ = bottle
    p = Params()
    free = plan_grasps(mesh.vertices, mesh.faces, [ring], p)
    loop = max(g.margins["loop_length"] for g in free.grasps)
    # the lip (radius 1.6 cm) lets a loop of about 10 cm off: the hand's loop is longer
    ring.cage = Cage("geometric", ring.length, escape_length=2 * np.pi * 0.016,
                     margin=2 * np.pi * 0.016 - ring.length)
    try:
        res = plan_grasps(mesh.vertices, mesh.faces, [ring], p)
        assert res.grasps == [] and res.rejections == {"loop_too_long": p["samples_per_ring"]}
        ring.cage = Cage("geometric", ring.length, escape_length=loop + 0.05, margin=loop + 0.05 - ring.length)
        res = plan_grasps(mesh.vertices, mesh.faces, [ring], p)
        assert len(res.grasps) == len(free.grasps)
        for g in res.grasps:
            assert g.margins["cage_kind"] == "geometric"
            assert g.margins["cage"] == pytest.approx(loop + 0.05 - ring.length)
            assert g.margins["loop"] == pytest.approx(loop + 0.05 - g.margins["loop_length"])
            assert g.margins["loop"] > 0
            # the loop the closed hand forms (centre-lines): palm face, fingers, gap
            h = hand_model(g, p)
            want = (np.linalg.norm(h["roots"][0] - h["roots"][1])
                    + np.linalg.norm(h["tips"][0] - h["tips"][1])
                    + sum(np.linalg.norm(h["knuckles"][f] - h["roots"][f])
                          + np.linalg.norm(h["tips"][f] - h["knuckles"][f]) for f in range(2)))
            assert g.margins["loop_length"] == pytest.approx(want)
        ring.cage = Cage("topological", ring.length)
        res = plan_grasps(mesh.vertices, mesh.faces, [ring], p)
        assert len(res.grasps) == len(free.grasps)
        assert all(g.margins["cage_kind"] == "topological" and g.margins["cage"] is None
                   for g in res.grasps)
    finally:
        ring.cage = None


def test_cage_margin_enters_the_score(bottle) -> None:
    mesh, ring, _ = bottle
    a = neck_ring(mesh, rid=1)
    b = neck_ring(mesh, rid=2)
    a.cage = Cage("geometric", a.length, escape_length=1.0, margin=0.001)  # a thin waist
    b.cage = Cage("geometric", b.length, escape_length=1.0, margin=0.5)
    res = plan_grasps(mesh.vertices, mesh.faces, [a, b], Params())
    ids = [g.ring_id for g in res.grasps]
    assert ids == sorted(ids, reverse=True)  # every grasp on the wide-margin ring comes first
    assert max(g.score for g in res.grasps if g.ring_id == 1) < min(
        g.score for g in res.grasps if g.ring_id == 2)


# --------------------------------------------------------------------------------------------
# the support plane and the approach


def test_table_is_an_obstacle_and_can_be_turned_off() -> None:
    mesh, ring = torus_and_ring(minor=0.01)  # lying flat: the ring is vertical, 1 cm above ground
    ground = float(mesh.vertices[:, 2].min())
    p = Params()
    res = plan_grasps(mesh.vertices, mesh.faces, [ring], p)
    assert res.rejections.get("table", 0) > 0  # hands approaching from below the torus
    assert res.support is not None and res.support.height == pytest.approx(ground)
    surface = surface_samples(mesh, 30000)
    # (on its table a flat torus may keep no grasp at all: the fingers pass under the tube)
    for g in res.grasps:
        assert all_violations(mesh, surface, ring.points, g, p, height=ground) == []
    off = plan_grasps(mesh.vertices, mesh.faces, [ring], p.replace(support_plane="none"))
    assert off.support is None and "table" not in off.rejections
    assert len(off.grasps) > len(res.grasps)
    assert any(table_violations(g, p, ground) for g in off.grasps)  # the check can fail
    # a table plane given by perception (here 5 cm up) replaces the lowest point
    high = plan_grasps(mesh.vertices, mesh.faces, [ring], p,
                       table=Support(np.array([0, 0, 1.0]), ground + 0.05, "table"))
    assert high.grasps == [] and high.support.source == "table"


def test_a_thin_plate_in_the_approach_path_is_not_skipped(bottle) -> None:
    """A 5 mm plate 6 cm in front of the neck (on the +x side, inside the 10 cm approach but
    clear of the hand at the grasp pose): grasps approaching through it are rejected."""
    mesh, ring, _ = bottle
    p = Params()
    free = plan_grasps(mesh.vertices, mesh.faces, [ring], p)
    plate = trimesh.creation.box([0.005, 0.2, 0.2])
    plate.apply_translation([0.0125 + 0.06, 0.0, 0.15])
    both = trimesh.util.concatenate([mesh, plate])
    res = plan_grasps(both.vertices, both.faces, [ring], p)
    assert res.rejections.get("approach_collision", 0) > 0
    surface = surface_samples(plate, 20000)
    kept = {tuple(np.round(g.sample, 9)) for g in res.grasps}
    assert free.grasps and res.grasps  # some approaches cross the plate, some do not
    for g in free.grasps:
        hit = approach_violations(surface, g, p) != []
        assert hit == (tuple(np.round(g.sample, 9)) not in kept)
    for g in res.grasps:
        assert g.margins["approach"] > 0.0


# --------------------------------------------------------------------------------------------
# handles, holes, hands that do not fit


def test_torus_ring_gets_grasps_that_are_free() -> None:
    mesh, ring = torus_and_ring(minor=0.01)
    p = Params({"support_plane": "none"})
    res = plan_grasps(mesh.vertices, mesh.faces, [ring], p)
    assert len(res.grasps) >= 4, res.rejections
    # hands in the hole hit the far side, at the grasp or on the way in
    assert res.rejections.get("palm_collision", 0) + res.rejections.get("approach_collision", 0) > 0
    surface = surface_samples(mesh, 30000)
    for g in res.grasps:
        assert all_violations(mesh, surface, ring.points, g, p) == []


def test_fingers_thicker_than_the_hole_get_no_grasps() -> None:
    mesh, ring = torus_and_ring(minor=0.01)  # hole radius 4 cm
    p = Params({"gripper.finger_radius": 0.045, "gripper.finger_length": 0.3,
                "gripper.max_opening": 0.5, "tau_f": 0.05, "support_plane": "none"})
    res = plan_grasps(mesh.vertices, mesh.faces, [ring], p)
    assert res.grasps == []
    assert set(res.rejections) <= {"finger_collision", "palm_collision", "approach_collision"}
    assert res.rejected == p["samples_per_ring"]


def test_hand_buried_in_the_object_is_rejected_as_inside() -> None:
    big = trimesh.creation.icosphere(3, 0.5)
    ring = circle_ring([0, 0, 0], 0.01)
    res = plan_grasps(big.vertices, big.faces, [ring], Params())
    assert res.grasps == [] and res.rejections == {"inside": Params()["samples_per_ring"]}


# --------------------------------------------------------------------------------------------
# ranking, limits, tool frame


def test_grasps_are_sorted_best_first_across_rings_and_capped(bottle) -> None:
    mesh, ring, _ = bottle
    a = neck_ring(mesh, rid=7, score=0.9)
    b = neck_ring(mesh, rid=3, score=0.4)
    b.points = np.roll(b.points, 2, axis=0)[::-1]  # other start and direction: other samples
    b.normals = np.roll(b.normals, 2, axis=0)[::-1]
    p = Params({"samples_per_ring": 8})
    res = plan_grasps(mesh.vertices, mesh.faces, [a, b], p)
    assert {g.ring_id for g in res.grasps} == {3, 7}
    scores = [g.score for g in res.grasps]
    assert scores == sorted(scores, reverse=True)
    for g in res.grasps:  # the documented score, recomputed from the margins
        m = g.margins
        terms = [min(v, 0.02) for v in (m["clearance"], m["approach"], m["enclosure"],
                                        m["tip_depth"], m["opening"] / 2, m["reach"], m["table"])]
        assert g.score == pytest.approx(min(terms) + 0.1 * np.mean(terms))
    capped = plan_grasps(mesh.vertices, mesh.faces, [a, b], p.replace(max_grasps=3))
    assert [g.score for g in capped.grasps] == scores[:3]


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
    """The rigid-finger alternative: segments root -> tip cut through the neck's section."""
    mesh, ring, _ = bottle
    geom = GripperGeometry.from_params(Params(), finger_shape="straight")
    res = plan_grasps(mesh.vertices, mesh.faces, [ring], Params(), geom=geom)
    assert res.grasps == [] and set(res.rejections) <= {"finger_collision", "not_enclosing"}


# --------------------------------------------------------------------------------------------
# scale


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


def test_the_cloud_paths_table_plane_becomes_the_support(bottle) -> None:
    """perception's Plane n·x + d = 0 (normal up) is handed to the grasps as the support."""
    from rope_caging.perception.cloud import Plane, _table_support
    from rope_caging.pipeline import plan_mesh

    mesh, _, _ = bottle
    s = _table_support(Plane(normal=np.array([0.0, 0.0, 1.0]), offset=-0.01, inliers=100))
    assert s.height == pytest.approx(0.01) and s.source == "table"
    assert _table_support(None) is None
    plan = plan_mesh(mesh.vertices, mesh.faces, Params({"num_isovalues": 20}), support=s)
    assert plan.support == {"normal": [0.0, 0.0, 1.0], "height": 0.01, "source": "table"}
    assert plan.to_dict()["support_plane"]["source"] == "table"


def test_no_tilts_at_max_tilt_zero():
    """``gripper.soft.max_tilt: 0`` ("no tilts") plans without the tilted approaches: a flat torus,
    whose every candidate meets the table (so the tilts and the handle sections are reached),
    plans to the same grasps as with tilts allowed minus those on a tilted approach, and
    crashed before on the empty list of tilts."""
    from rope_caging.pipeline import plan_mesh

    mesh = shapes.torus(faces_hint=3000)
    plan0 = plan_mesh(mesh.vertices, mesh.faces, {"gripper": {"soft": {"max_tilt": 0.0}}})
    plan = plan_mesh(mesh.vertices, mesh.faces)
    assert all(g.tilt == 0.0 for g in plan0.grasps)
    assert len(plan0.grasps) == sum(g.tilt == 0.0 for g in plan.grasps)
    assert sum(plan0.rejections.values()) > 0  # candidates were tried and refused, not skipped
