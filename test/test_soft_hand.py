"""The default soft hand on the paper's kind of objects (containers with a waist or a handle).

Every accepted grasp is checked here with geometry of this file's own, from the documented model
(rope_caging/soft_hand.py docstring and config/params.yaml), never with the planner's functions:
- the fingers are rebuilt from the grasp's pose and its cable strokes (curvature =
  stroke / (cable_offset * finger_length)), each sampled at 400 points;
- the closing loop (finger 0, the gap, finger 1) encloses the ring's section in the hand plane
  (matplotlib's point-in-polygon), a finger radius clear of the centre-lines;
- its free hole (the centre-lines moved a radius inwards, by discrete normals) has a convex hull
  shorter than the cage's escape length, or narrower than its escape width;
- the closing motion, sampled at 120 strokes from open to cage, the palm and the open hand's
  approach stay clear of dense samples of the object's surface (a k-d tree) and outside the
  solid, and above the table together with the wrapped fingers."""
from __future__ import annotations

import math
import sys

import numpy as np
import pytest
import trimesh
from matplotlib.path import Path as MplPath
from scipy.spatial import ConvexHull, cKDTree

from rope_caging.objects import shapes
from rope_caging.model.params import Params
from rope_caging.pipeline import plan_mesh
from checks import winding_number as winding

P = Params()


# --------------------------------------------------------------------------------------------
# objects built here


def _ease(z0: float, z1: float, r0: float, r1: float, n: int = 40) -> np.ndarray:
    z = np.linspace(z0, z1, n)
    u = 0.5 - 0.5 * np.cos(np.pi * (z - z0) / (z1 - z0))
    return np.column_stack([r0 + (r1 - r0) * u, z])


def _capped_neck(body_r: float, z: tuple[float, float, float, float, float], neck_r: float,
                 waist_r: float, head_r: float, top: float, name: str) -> trimesh.Trimesh:
    """A body of radius body_r up to z[0], easing into a neck of radius neck_r at z[1], a waist
    waist_r at z[2], neck_r again at z[3], and out to a head of radius head_r from z[4] to top [m]."""
    pieces = [np.array([[0, 0], [body_r, 0]]), np.array([[body_r, 0], [body_r, z[0]]]),
              _ease(z[0], z[1], body_r, neck_r), _ease(z[1], z[2], neck_r, waist_r),
              _ease(z[2], z[3], waist_r, neck_r), _ease(z[3], z[4], neck_r, head_r),
              np.array([[head_r, z[4]], [head_r, top]]), np.array([[head_r, top], [0, top]])]
    return shapes.revolved(pieces, 6000, name=name)


def spray_bottle() -> trimesh.Trimesh:
    """A trigger-sprayer-like bottle: body r 3 cm, a 2.5 cm tall neck narrowing to r 1.3 cm in its
    middle, a wide head (r 2.6 cm) above it."""
    return _capped_neck(0.03, (0.12, 0.15, 0.1625, 0.175, 0.19), 0.014, 0.013, 0.026, 0.23,
                        "spray")


def thick_jar() -> trimesh.Trimesh:
    """A jar with a 6 cm neck (body r 6 cm, neck r 3 cm, lid r 5.5 cm): beyond the default
    fingers, within config/soft_long_fingers.yaml's."""
    return _capped_neck(0.06, (0.14, 0.18, 0.195, 0.21, 0.235), 0.032, 0.03, 0.055, 0.28, "jar")


def cup_without_handle() -> trimesh.Trimesh:
    pieces = [np.array([[0, 0], [0.04, 0]]), np.array([[0.04, 0], [0.04, 0.095]]),
              np.array([[0.04, 0.095], [0.035, 0.095]]), np.array([[0.035, 0.095], [0.035, 0.008]]),
              np.array([[0.035, 0.008], [0, 0.008]])]
    return shapes.revolved(pieces, 6000, name="cup")


GRASPED = {
    "waisted bottle": lambda: shapes.bottle(),
    "flat bottle": lambda: shapes.flat_bottle(),
    "spray bottle": spray_bottle,
    "cup with a handle": lambda: shapes.mug(radius=0.045, height=0.1),
    "mug 3k": lambda: shapes.mug(faces_hint=3000),
    "mug 6k": lambda: shapes.mug(faces_hint=6000),
    "mug 12k": lambda: shapes.mug(faces_hint=12000),
}
NOT_GRASPED = {
    "cylinder": lambda: trimesh.creation.cylinder(radius=0.03, height=0.15, sections=64),
    "ellipsoid": lambda: shapes.ellipsoid(),
    "cup without a handle": cup_without_handle,
}


# --------------------------------------------------------------------------------------------
# the documented hand, rebuilt


def finger_lines(stroke: np.ndarray, t_points: int = 400) -> np.ndarray:
    """(2, T, 2) centre-lines of both fingers in the hand plane for per-finger strokes [m]."""
    L, d = P["gripper.soft.finger_length"], P["gripper.soft.cable_offset"]
    a, s, ad = P["gripper.soft.root_depth"], P["gripper.soft.root_spacing"], P["gripper.soft.root_angle"]
    t = np.linspace(0.0, L, t_points)
    out = []
    for side, st in zip((1.0, -1.0), stroke):
        k = st / (d * L)
        e = np.array([math.cos(ad), side * math.sin(ad)])
        n = np.array([math.sin(ad), -side * math.cos(ad)])
        heading = k * t  # the tangent turns from e towards n at rate k
        tan = np.outer(np.cos(heading), e) + np.outer(np.sin(heading), n)
        seg = np.diff(t)[:, None] * 0.5 * (tan[1:] + tan[:-1])
        pts = np.vstack([[0.0, 0.0], np.cumsum(seg, axis=0)]) + [a, side * s / 2]
        out.append(pts)
    return np.array(out)


def to_world(g, pts2: np.ndarray) -> np.ndarray:
    return g.position + pts2[..., 0, None] * g.rotation[:, 0] + pts2[..., 1, None] * g.rotation[:, 1]


def in_plane(g, pts: np.ndarray) -> np.ndarray:
    return (np.asarray(pts) - g.position) @ g.rotation[:, :2]


def seg_dist2(q: np.ndarray, line: np.ndarray) -> np.ndarray:
    """Distances of 2-D points q (m, 2) to a polyline (k, 2)."""
    a, b = line[:-1], line[1:]
    d = b - a
    t = np.clip(np.einsum("mkj,kj->mk", q[:, None] - a, d) / np.maximum((d * d).sum(1), 1e-300), 0, 1)
    return np.linalg.norm(q[:, None] - (a + t[..., None] * d), axis=2).min(axis=1)


def hole_points(lines: np.ndarray) -> np.ndarray:
    """The centre-lines moved a finger radius towards the loop's inside (discrete normals)."""
    r = P["gripper.finger_radius"]
    loop = np.vstack([lines[0], lines[1][::-1]])
    centre = loop.mean(axis=0)
    out = []
    for line in lines:
        tan = np.gradient(line, axis=0)
        nrm = np.column_stack([-tan[:, 1], tan[:, 0]]) / np.linalg.norm(tan, axis=1)[:, None]
        nrm *= np.sign(((centre - line) * nrm).sum(axis=1))[:, None]  # towards the inside
        out.append(line + r * nrm)
    return np.vstack(out)


def hull_width(pts: np.ndarray) -> float:
    hv = pts[ConvexHull(pts).vertices]
    e = np.roll(hv, -1, axis=0) - hv
    n = np.column_stack([-e[:, 1], e[:, 0]]) / np.linalg.norm(e, axis=1)[:, None]
    return float(np.abs(np.einsum("ik,jk->ij", n, hv) - np.einsum("ik,ik->i", n, hv)[:, None]).max(axis=1).min())


def box_points(g, lo, hi, steps: int = 9) -> np.ndarray:
    axes = [np.linspace(lo[i], hi[i], steps) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return g.position + grid @ g.rotation.T


def violations(mesh: trimesh.Trimesh, tree: cKDTree, g, ring_points: np.ndarray, cage,
               table: float) -> list[str]:
    """What is wrong with one grasp, from this file's own geometry."""
    out = []
    r = P["gripper.finger_radius"]
    s = {k: np.asarray(v, float) for k, v in g.stroke.items()}
    if not (np.all(s["open"] == 0) and np.all(s["cage"] > 0) and np.all(s["cage"] <= s["grasp"])):
        out.append(f"strokes not open 0 < cage <= grasp: {g.stroke}")
    cage_lines = finger_lines(s["cage"])
    if not np.allclose(to_world(g, cage_lines[:, -1]), g.fingertips, atol=1e-4):
        out.append("tips are not where the curled fingers end")
    # enclosure: the section inside the loop finger 0 -> gap -> finger 1, clear of the fingers
    q = in_plane(g, ring_points)
    loop = np.vstack([cage_lines[0], cage_lines[1][::-1]])
    if not MplPath(loop, closed=False).contains_points(q).all():
        out.append("ring section outside the closing loop")
    if min(seg_dist2(q, line).min() for line in cage_lines) < r:
        out.append("ring section within a finger's radius")
    gap = np.linalg.norm(cage_lines[0, -1] - cage_lines[1, -1]) - 2 * r
    if gap > 0 and gap >= hull_width(q):
        out.append("the section could slip out between the tips")
    # the cage certificate of the hole
    hole = hole_points(cage_lines)
    hull = ConvexHull(hole)
    if cage.kind == "geometric":
        short = hull.area < cage.escape_length  # 2-D: 'area' is the perimeter
        narrow = cage.escape_width is not None and hull_width(hole) < cage.escape_width
        if not (short or narrow):
            out.append(f"hole {hull.area:.4f} m around, escape {cage.escape_length:.4f} m")
    # the closing motion, sampled densely, and the cage fingers: clear of the object
    pts = []
    for f in np.linspace(0.0, 1.0, 120):
        pts.append(to_world(g, finger_lines(f * s["cage"], 160)).reshape(-1, 3))
    pts = np.vstack(pts)
    if closer_than(tree, pts, r):
        out.append("closing fingers touch the object")
    if np.any(winding(mesh.vertices, mesh.faces, to_world(g, cage_lines[:, ::20]).reshape(-1, 3)) > 0.5):
        out.append("fingers inside the object")
    size, off = np.asarray(P["gripper.palm_size"]), np.asarray(P["gripper.palm_offset"])
    palm = box_points(g, off - size / 2, off + size / 2)
    d = P["approach_distance"]
    sweep = box_points(g, off - size / 2 - [d, 0, 0], off + size / 2, steps=15)
    local = (tree.data - g.position) @ g.rotation  # surface samples in hand coordinates
    # the open fingers stand along their unbent direction; swept back along -x by d
    L, ad = P["gripper.soft.finger_length"], P["gripper.soft.root_angle"]
    open_pts = []
    for side in (1.0, -1.0):
        line = finger_lines(np.zeros(2))[0 if side > 0 else 1]
        for back in np.linspace(0.0, d, 60):
            open_pts.append(to_world(g, line[::8] - [back, 0.0]))
    open_pts = np.vstack(open_pts)
    if np.all(np.abs(local - off) < size / 2, axis=1).any() or np.any(
            winding(mesh.vertices, mesh.faces, palm[::50]) > 0.5):
        out.append("object in the palm")
    swept = np.all(np.abs(local - off + [d / 2, 0, 0]) < (size + [d, 0, 0]) / 2, axis=1)
    if swept.any() or closer_than(tree, open_pts, r):
        out.append("the open hand's approach touches the object")
    # the table: everything above it, the wrapped fingers too
    wrap = np.vstack([to_world(g, finger_lines(f * s["grasp"], 80)).reshape(-1, 3)
                      for f in np.linspace(0.0, 1.0, 40)])
    low = min(palm[:, 2].min(), sweep[:, 2].min(), open_pts[:, 2].min() - r, wrap[:, 2].min() - r)
    if low < table + P["table_clearance"] - 1e-9:
        out.append(f"hand {table + P['table_clearance'] - low:.4f} m too low")
    return out


def closer_than(tree: cKDTree, pts: np.ndarray, r: float) -> bool:
    """Whether some surface sample of ``tree`` lies closer than ``r`` to some point of ``pts``:
    the surface samples are looked up in a tree of the points, bounded by ``r`` (the same pairs as
    querying every point against the surface, an order of magnitude faster for dense sweeps)."""
    near = np.all((tree.data >= pts.min(axis=0) - r) & (tree.data <= pts.max(axis=0) + r), axis=1)
    if not near.any():  # a sample outside the points' box grown by r is farther than r from all
        return False
    d = cKDTree(pts).query(tree.data[near], distance_upper_bound=r)[0]
    return bool((d < r).any())


def surface_tree(mesh: trimesh.Trimesh) -> cKDTree:
    pts, _ = trimesh.sample.sample_surface_even(mesh, 200000, seed=3)
    return cKDTree(np.vstack([pts, mesh.vertices]))


@pytest.fixture(scope="module")
def planned():
    out = {}
    for name, make in {**GRASPED, **NOT_GRASPED}.items():
        m = make()
        out[name] = (m, plan_mesh(m.vertices, m.faces, P))
    return out


@pytest.mark.parametrize("name", list(GRASPED))
def test_the_soft_hand_grasps_waists_and_handles(planned, name):
    mesh, plan = planned[name]
    assert plan.grasps, (plan.rejections, plan.messages[-1])
    rings = {r.id: r for r in plan.rings}
    tree = surface_tree(mesh)
    table = float(mesh.vertices[:, 2].min())
    good = 0
    for g in plan.grasps:
        assert g.model == "soft" and g.stroke is not None
        ring = rings[g.ring_id]
        points = g.ring_points if g.ring_points is not None else ring.points
        bad = violations(mesh, tree, g, points, ring.cage, table)
        assert bad == [], (name, g.family_member, g.tilt, bad)
        good += 1
    assert good >= 1


@pytest.mark.parametrize("name", list(NOT_GRASPED))
def test_no_cage_no_grasp_and_the_reason_says_so(planned, name):
    mesh, plan = planned[name]
    assert plan.grasps == []
    assert "no caging ring" in plan.messages[-1]


def test_the_handle_by_the_table_is_grasped_along_the_handle(planned):
    """The mug's reported handle ring is low, by the table: the grasp comes from other members
    of its family (linked rings around the same handle), each a cage on its own."""
    mesh, plan = planned["mug 6k"]
    g = plan.grasps[0]
    ring = {r.id: r for r in plan.rings}[g.ring_id]
    assert ring.cage.kind == "topological"
    if g.family_member:
        assert g.ring_points is not None and not np.allclose(g.ring_points.mean(0), ring.points.mean(0))
    assert g.position[2] > float(mesh.vertices[:, 2].min()) + P["table_clearance"]


def test_strokes_and_model_are_in_the_json(planned):
    _, plan = planned["waisted bottle"]
    d = plan.to_dict()["grasps"][0]
    assert d["model"] == "soft" and set(d["stroke"]) == {"open", "cage", "grasp"}
    assert all(len(v) == 2 for v in d["stroke"].values())
    # cable strokes are the fingers' bending angles times the cable offset: at most the
    # tightest curl, finger_length / min_bend_radius radians
    top = P["gripper.soft.cable_offset"] * P["gripper.soft.finger_length"] / P["gripper.soft.min_bend_radius"]
    assert 0 < max(d["stroke"]["grasp"]) <= top + 1e-12


def test_the_rigid_hand_stays_available(planned):
    mesh, _ = planned["waisted bottle"]
    plan = plan_mesh(mesh.vertices, mesh.faces, P.replace(**{"gripper.model": "rigid"}))
    assert all(g.model == "rigid" and g.stroke is None for g in plan.grasps)


def test_no_grasp_says_which_hand_parameter_would_change_it(planned):
    """Fingers too short to close round the neck: the plan's last message names the rejection
    and the parameter (gripper.soft.finger_length); an object without a cage says so."""
    from rope_caging.grasp.grasps import no_grasp_reason, plan_grasps

    _, plan = planned["waisted bottle"]
    short = P.replace(**{"gripper.soft.finger_length": 0.025})
    res = plan_grasps(plan.vertices, plan.faces, plan.rings, short)
    assert res.grasps == [] and res.rejections
    why = no_grasp_reason(res.rejections)
    assert max(res.rejections, key=res.rejections.get) in why and "gripper.soft.finger_length" in why
    _, flat = planned["cylinder"]
    assert "no caging ring" in flat.messages[-1]


# --------------------------------------------------------------------------------------------
# the fast paths decide as the definitions do


def _random_sections(rng, geom, n: int, m: int) -> np.ndarray:
    centre = np.array([geom.tau_g + rng.uniform(0.0, 0.03), rng.uniform(-0.01, 0.01)])
    return centre + rng.normal(size=(n, m, 2)) * rng.uniform(0.002, 0.02)


def test_compiled_curls_and_separation_equal_the_vectorised_definitions():
    """The compiled curl search and separation (the default) return exactly the curvatures of
    the vectorised definitions (compiled=False) on random sections near the fingers."""
    from rope_caging.grasp import soft_hand as soft

    geom = soft.SoftGeometry.from_params(P)
    rng = np.random.default_rng(7)
    clear = (geom.body + geom.cage_clearance, geom.finger_radius)
    for _ in range(60):
        q = _random_sections(rng, geom, int(rng.integers(1, 5)), int(rng.integers(3, 40)))
        for side in (1.0, -1.0):
            fast = soft.closing_curls(geom, side, q, clear)
            slow = soft.closing_curls(geom, side, q, clear, compiled=False)
            assert all(np.array_equal(a, b) for a, b in zip(fast, slow))
        k = rng.uniform(0.0, geom.k_max, size=(len(q), 2))
        assert np.array_equal(soft.separate(geom, k, 2.0 * geom.body),
                              soft.separate(geom, k, 2.0 * geom.body, compiled=False))


def test_compiled_arc_points_equal_the_vectorised_definition():
    """The compiled centre-line points (the default) are the vectorised definition's, to the
    bit, for curvatures of any shape: straight fingers, nearly straight ones (the series
    branch), curled ones up to k_max, on both sides and at any number of arc lengths."""
    from rope_caging.grasp import soft_hand as soft

    geom = soft.SoftGeometry.from_params(P)
    rng = np.random.default_rng(19)
    for shape in [(0,), (1,), (5,), (3, 4), (2, 3, 2)]:
        for scale in (1.0, 1e-7, 0.0):
            k = rng.uniform(0.0, geom.k_max, size=shape) * scale
            for T in (1, 8, 48):
                t = np.linspace(0.0, geom.finger_length, T)
                for side in (1.0, -1.0):
                    fast = soft.arc_points(geom, side, k, t)
                    slow = soft.arc_points(geom, side, k, t, compiled=False)
                    assert fast.shape == slow.shape == shape + (T, 2)
                    assert np.array_equal(fast, slow)
    # the series branch really is taken (|k t| < 1e-6) and still a point of the arc's circle
    k = np.array([1e-7])
    p = soft.arc_points(geom, 1.0, k, np.array([geom.finger_length]))[0, 0]
    centre = geom.root(1.0) + geom.frame(1.0)[1] / k[0]
    assert abs(np.linalg.norm(p - centre) - 1.0 / k[0]) < 1e-6 / k[0]


def test_width_bounds_bracket_the_hull_width():
    """The bounds that spare the exact hull width and perimeter in the tip_gap, escape-length
    and escape-width tests hold on random point sets, thin ones too (the hull's width across
    each of its edges, its perimeter from its edges)."""
    from rope_caging.grasp.grasps import _perimeter_low, _width_bounds

    rng = np.random.default_rng(11)
    for _ in range(200):
        pts = rng.normal(size=(1, int(rng.integers(3, 30)), 2)) * rng.uniform(0.001, 0.05, size=2)
        a = rng.uniform(0.0, math.pi)
        pts = pts @ np.array([[math.cos(a), math.sin(a)], [-math.sin(a), math.cos(a)]])
        hv = pts[0][ConvexHull(pts[0]).vertices]
        e = np.roll(hv, -1, axis=0) - hv
        nrm = np.column_stack([-e[:, 1], e[:, 0]]) / np.linalg.norm(e, axis=1)[:, None]
        width = np.ptp(nrm @ hv.T, axis=1).min()  # a convex polygon is narrowest across an edge
        lo, hi = _width_bounds(pts)
        assert lo[0] <= width <= hi[0]
        assert _perimeter_low(pts)[0] <= np.linalg.norm(np.roll(hv, -1, axis=0) - hv, axis=1).sum()


def test_pruned_sweep_test_gives_the_verdict_of_the_whole_path():
    """The collision test that skips the tip's path where it cannot matter gives the verdict
    (and the cage clearance) of the test that measures every point against the whole path, on
    random points scattered round the closing fingers, many of them near the verdict's edge."""
    from rope_caging.grasp import soft_hand as soft

    geom = soft.SoftGeometry.from_params(P)
    rng = np.random.default_rng(5)
    hits = 0
    for _ in range(300):
        k = rng.uniform(0.0, geom.k_max, size=2)
        # a few points in the box of every curl: some within the verdict's distance
        # (h + radius + margin) of the closing region, some not
        lo, hi = soft.finger_slab(geom, soft.SAMPLE_SPACING)
        local = rng.uniform(lo, hi, size=(int(rng.integers(1, 4)), 3))
        fast = soft.finger_clearance(geom, k, local, soft.SAMPLE_SPACING)
        full = soft.finger_clearance(geom, k, local, soft.SAMPLE_SPACING, prune=False)
        assert fast == full
        hits += full[1]
    assert 30 < hits < 270  # both verdicts are exercised


def test_pruned_sweep_test_near_the_tip_paths():
    """Points crowded round the tips' closing paths, where the pruned test skips runs of path
    points by their bounding discs: the same clearance and verdict as the whole-path test, one
    point or two at a time (so that some stay clear of the sweep to the end)."""
    from rope_caging.grasp import soft_hand as soft

    geom = soft.SoftGeometry.from_params(P)
    rng = np.random.default_rng(11)
    h = soft.SAMPLE_SPACING
    verdict = (h + geom.body) * 1.05  # the distance at which the verdict turns, and a bit more
    hits = 0
    for _ in range(300):
        k = rng.uniform(0.0, geom.k_max, size=2)
        side = (1.0, -1.0)[int(rng.integers(2))]
        f = 0 if side > 0 else 1
        # the tip's path, rebuilt from the finger model: the tip at every curl from 0 to k
        curls = np.linspace(0.0, k[f], 50)[:, None]
        e, n = geom.frame(side)
        L = geom.finger_length
        s = np.where(curls > 1e-9, np.sin(curls * L) / np.maximum(curls, 1e-12), L)
        c = np.where(curls > 1e-9, (1.0 - np.cos(curls * L)) / np.maximum(curls, 1e-12), 0.0)
        path = geom.root(side) + s * e + c * n
        m = int(rng.integers(1, 3))
        at = path[rng.integers(len(path), size=m)]
        r = rng.uniform(0.8, 2.0, size=(m, 1)) * verdict
        ang = rng.uniform(0.0, 2.0 * math.pi, size=(m, 1))
        local = np.column_stack([at + r * np.column_stack([np.cos(ang), np.sin(ang)]),
                                 rng.uniform(-0.5, 0.5, size=m) * verdict])
        fast = soft.finger_clearance(geom, k, local, h)
        full = soft.finger_clearance(geom, k, local, h, prune=False)
        assert fast == full
        hits += full[1]
    assert 30 < hits < 270  # both verdicts are exercised


def _points_round_the_fingers(seed: int, trials: int, most: int):
    """(geom, h, curls k, points): ``trials`` random curls, each with 1 to ``most`` - 1 random
    points in the box of every curl (``finger_slab``)."""
    from rope_caging.grasp import soft_hand as soft

    geom = soft.SoftGeometry.from_params(P)
    rng = np.random.default_rng(seed)
    h = soft.SAMPLE_SPACING
    lo, hi = soft.finger_slab(geom, h)
    for _ in range(trials):
        k = rng.uniform(0.0, geom.k_max, size=2)
        yield geom, h, k, rng.uniform(lo, hi, size=(int(rng.integers(1, most)), 3))


def test_early_stop_gives_the_collision_verdict_of_the_full_scan():
    """Stopping at the first point that puts the fingers in collision gives the verdict of the
    scan over every point: a collision exactly when the full minimum is in collision, and
    otherwise the same distance and sweep verdict, on random points round the closing fingers."""
    from rope_caging.grasp import soft_hand as soft

    stops = 0
    for geom, h, k, local in _points_round_the_fingers(11, 300, 40):
        full = soft.finger_clearance(geom, k, local, h)
        early = soft.finger_clearance(geom, k, local, h, early=True)
        collides = (full[0] - h) - geom.body < 0.0
        assert ((early[0] - h) - geom.body < 0.0) == collides
        if collides:
            # the witness is a point's own distance: no nearer than the minimum
            assert early[0] >= full[0]
            stops += early[0] > full[0]
        else:
            assert early == full
    assert stops > 10  # some scans stopped before their nearest point


def test_compiled_clearance_is_the_vectorised_centre_line_distance():
    """The compiled clearance test measures what ``centre_line_distance`` defines with numpy:
    its cage clearance is that function's column-0 minimum and its verdict the column-1
    minimum's ``(d - h) - body < 0``, on random points round the closing fingers."""
    from rope_caging.grasp import soft_hand as soft

    hits = 0
    for geom, h, k, local in _points_round_the_fingers(9, 200, 6):
        d = soft.centre_line_distance(geom, k, local)
        near = (d[:, 1].min() - h) - geom.body
        if abs(near) < 1e-9:
            continue  # a verdict on its edge may go either way in rounding
        clearance, hit = soft.finger_clearance(geom, k, local, h, prune=False)
        assert math.isclose(clearance, d[:, 0].min(), rel_tol=1e-9, abs_tol=1e-12)
        assert hit == (near < 0)
        hits += hit
    assert 20 < hits < 180  # both verdicts are exercised


def test_longer_fingers_from_config_grasp_a_thick_neck(monkeypatch):
    """A 6 cm neck is too thick for the default 5 cm fingers (the message names
    gripper.soft.finger_length); the documented long-finger configuration grasps it, and every
    grasp passes this file's own check of that hand."""
    from pathlib import Path

    mesh = thick_jar()
    plan = plan_mesh(mesh.vertices, mesh.faces, P)
    assert plan.grasps == [] and "gripper.soft.finger_length" in plan.messages[-1]
    long = Params.from_yaml(Path(__file__).resolve().parents[1] / "config" / "soft_long_fingers.yaml")
    assert long["gripper.soft.finger_length"] > P["gripper.soft.finger_length"]
    plan = plan_mesh(mesh.vertices, mesh.faces, long)
    assert plan.grasps, plan.messages[-1]
    monkeypatch.setattr(sys.modules[__name__], "P", long)  # the checks rebuild this hand
    rings = {r.id: r for r in plan.rings}
    tree = surface_tree(mesh)
    for g in plan.grasps:
        ring = rings[g.ring_id]
        points = g.ring_points if g.ring_points is not None else ring.points
        assert violations(mesh, tree, g, points, ring.cage, float(mesh.vertices[:, 2].min())) == []


def test_slab_faces_kernel_keeps_exactly_the_faces_whose_hand_box_meets_the_slab() -> None:
    """soft_kernels.slab_faces_kernel against its definition in numpy, for random hand frames
    round a mug: the faces (in the order given) whose ball can reach the slab's centre and whose
    corners' box in the hand frame meets the slab, with their corners in hand coordinates; and
    the ball test never drops a face whose box meets the slab."""
    from rope_caging.grasp.soft_kernels import slab_faces_kernel

    mesh = shapes.mug(faces_hint=3000)
    tri = np.ascontiguousarray(np.asarray(mesh.vertices, float)[np.asarray(mesh.faces)])
    centre = tri.mean(axis=1)
    reach = math.sqrt(3.0) * np.linalg.norm(tri - centre[:, None], axis=2).max(axis=1)
    rng = np.random.default_rng(3)
    slo, shi = np.array([-0.01, -0.06, -0.008]), np.array([0.07, 0.06, 0.008])
    mid = 0.5 * (slo + shi)
    half = 0.5 * float(np.linalg.norm(shi - slo))
    kept = 0
    for _ in range(40):
        R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        pg = centre[rng.integers(len(tri))] + rng.normal(0.0, 0.03, 3)
        near = np.sort(rng.choice(len(tri), len(tri) // 2, replace=False)).astype(np.int64)
        got, ids = slab_faces_kernel(tri, centre, reach, near, pg, R, pg + R @ mid, half, slo, shi)
        loc = np.einsum("fkj,ja->fka", tri[near] - pg, R)
        meets = np.all((loc.min(axis=1) <= shi) & (loc.max(axis=1) >= slo), axis=1)
        ball = np.linalg.norm(centre[near] - (pg + R @ mid), axis=1) <= reach[near] + half
        assert not np.any(meets & ~ball)  # the ball test is only a shortcut
        assert np.array_equal(ids, near[meets & ball])
        assert np.allclose(got, loc[meets & ball], rtol=0.0, atol=1e-15)
        kept += len(ids)
    assert kept > 0
