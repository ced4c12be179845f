"""Planar sections of a handle's tube (cage/slide.py) and the soft hand's grasps round them.

Checked with this file's own geometry, not the planner's: distances to the mesh (trimesh's
closest points), Gauss linking integrals with the handle's analytic core loop (checks.py), the
sampled hand of test_soft_hand.violations (curled fingers, closing motion, palm, approach and
table against dense surface samples)."""
from __future__ import annotations

import copy

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from checks import core_loops, gauss_linking
from rope_caging.cage.slide import handle_sections
from rope_caging.grasp import grasps as G
from rope_caging.mesh.surface import build_surface
from rope_caging.model.params import Params
from rope_caging.objects import shapes
from rope_caging.pipeline import plan_mesh
from test_soft_hand import surface_tree, violations


@pytest.fixture(scope="module")
def mug():
    m = shapes.mug()
    plan = plan_mesh(m.vertices, m.faces, grasps=False)
    # the handle's meridian: the shortest topological ring (the other goes round the body)
    ring = min((r for r in plan.rings if r.cage.kind == "topological"), key=lambda r: r.length)
    mesh = trimesh.Trimesh(plan.vertices, plan.faces, process=False)
    surface = build_surface(plan.vertices, plan.faces)
    return m, mesh, surface, ring


def _seg_dist(q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(np.einsum("...k,...k->...", q - a, ab) / np.maximum(
        np.einsum("...k,...k->...", ab, ab), 1e-300), 0.0, 1.0)
    return np.linalg.norm(q - (a + t[..., None] * ab), axis=-1)


def point_mesh_distance(mesh: trimesh.Trimesh, q: np.ndarray, k: int = 24) -> np.ndarray:
    """(n,) distance [m] of each point from the mesh, over the k faces with the nearest
    centroids: the plane distance where the foot falls inside the triangle, else the nearest
    edge's."""
    V, F = mesh.vertices, mesh.faces
    _, idx = cKDTree(V[F].mean(axis=1)).query(q, k=k)
    a, b, c = V[F[idx, 0]], V[F[idx, 1]], V[F[idx, 2]]  # (n, k, 3)
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    p = q[:, None, :]
    h = np.einsum("nkj,nkj->nk", p - a, n)
    foot = p - h[..., None] * n
    inside = np.ones(h.shape, bool)
    for u, v in ((a, b), (b, c), (c, a)):
        inside &= np.einsum("nkj,nkj->nk", np.cross(v - u, foot - u), n) >= 0.0
    edge = np.minimum(np.minimum(_seg_dist(p, a, b), _seg_dist(p, b, c)), _seg_dist(p, c, a))
    return np.where(inside, np.abs(h), edge).min(axis=1)


def on_surface(mesh: trimesh.Trimesh, pts: np.ndarray) -> float:
    """Largest distance [m] of the points and of their closed polyline's segment midpoints from
    the mesh (a segment on the surface lies in a face: its midpoint too)."""
    mid = 0.5 * (pts + np.roll(pts, -1, axis=0))
    return float(point_mesh_distance(mesh, np.vstack([pts, mid])).max())


def core_distance(meta: dict, p: np.ndarray) -> float:
    """Distance [m] of p from the handle's core circle (the torus's centre line)."""
    c = np.asarray(meta["handle_center"])
    d = p - c
    radial = np.array([d[0], 0.0, d[2]])
    return float(np.linalg.norm(d - meta["handle_radius"] * radial / np.linalg.norm(radial)))


def test_handle_sections_are_closed_planar_loops_on_the_surface_round_the_handle(mug):
    m, mesh, surface, ring = mug
    meta = m.metadata
    (core,) = core_loops(meta)
    assert round(gauss_linking(ring.points, core)) in (1, -1)
    secs = handle_sections(surface, ring.points, np.asarray(ring.cage.linking))
    assert len(secs) >= 8
    assert min(s.offset for s in secs) < 0 < max(s.offset for s in secs)
    edge = float(mesh.edges_unique_length.max())
    for s in secs:
        pts = s.points
        assert len(pts) >= 3 and np.linalg.norm(pts[0] - pts[-1]) > 0  # first not repeated
        assert on_surface(mesh, pts) < 1e-7
        seg = np.linalg.norm(np.roll(pts, -1, axis=0) - pts, axis=1)
        assert seg.max() <= 2 * edge  # one segment per face crossed
        h = pts @ s.axis
        assert np.ptp(h) < 1e-9  # planar
        lk = gauss_linking(pts, core)
        assert abs(lk - round(lk)) < 1e-6 and round(lk) in (1, -1), lk
        # a meridian of the tube: centred within the tube on its core circle, about its girth
        assert core_distance(meta, pts.mean(axis=0)) < meta["handle_tube"]
        assert 0.8 * 2 * np.pi * meta["handle_tube"] < s.length < 1.6 * 2 * np.pi * meta["handle_tube"]
        assert np.all(np.einsum("ij,ij->i", s.normals, s.normals) == pytest.approx(1.0))


def test_a_handle_ring_without_family_is_grasped_round_a_section(mug):
    """With no family to fall back on, the reported meridian's own candidates all fail (palm,
    table, collisions); the grasps come from sections of the handle, each a cage by itself."""
    m, mesh, surface, ring = mug
    (core,) = core_loops(m.metadata)
    res = G.plan_grasps(surface.vertices, surface.faces, [ring], Params(), families={},
                        surface=surface)
    assert res.grasps, res.rejections
    tree = surface_tree(mesh)
    table = float(mesh.vertices[:, 2].min())
    for g in res.grasps:
        assert g.section_offset is not None and g.ring_points is not None
        assert g.ring_linking is not None and any(g.ring_linking)
        assert on_surface(mesh, g.ring_points) < 1e-7
        assert round(gauss_linking(g.ring_points, core)) in (1, -1)
        assert violations(mesh, tree, g, g.ring_points, ring.cage, table) == []
        d = g.to_dict()
        assert d["section_offset"] == pytest.approx(g.section_offset)
        assert d["linking"] == g.ring_linking


def test_rings_that_get_grasps_are_not_slid(mug, monkeypatch):
    """The mug's meridian family gives grasps: no section is tried, the plan is as before."""
    m, *_ = mug

    def refuse(*a, **k):
        raise AssertionError("handle_sections called")

    monkeypatch.setattr(G, "handle_sections", refuse)
    plan = plan_mesh(m.vertices, m.faces)
    assert plan.grasps
    assert all(g.section_offset is None and g.ring_linking is None for g in plan.grasps)


def test_a_waist_never_moves_off_its_ring(monkeypatch):
    """A geometric cage (the bottle's neck) whose candidates all fail on the table is not slid:
    only its locally shortest position is certified."""
    calls = []
    monkeypatch.setattr(G, "handle_sections", lambda *a, **k: calls.append(1) or [])
    b = shapes.bottle(faces_hint=4000)
    plan = plan_mesh(b.vertices, b.faces, grasps=False)
    waists = [r for r in plan.rings if r.cage.kind == "geometric"]
    assert waists
    high = G.Support(normal=np.array([0.0, 0.0, 1.0]), height=float(b.vertices[:, 2].max()) - 0.01,
                     source="table")
    res = G.plan_grasps(plan.vertices, plan.faces, waists, Params(), table=high)
    assert res.grasps == [] and res.rejections.get("table", 0) > 0
    assert calls == []


def test_a_section_that_cannot_fit_the_hand_is_not_slid(mug, monkeypatch):
    """Fingers too short for the handle's section: every candidate fails on its shape, and the
    longer sections along the tube would too; no section is tried."""
    m, mesh, surface, ring = mug
    calls = []
    monkeypatch.setattr(G, "handle_sections", lambda *a, **k: calls.append(1) or [])
    p = Params().replace(**{"gripper.soft.finger_length": 0.012})
    res = G.plan_grasps(surface.vertices, surface.faces, [ring], p, families={}, surface=surface)
    assert res.grasps == []
    assert set(res.rejections) <= {"not_enclosing", "tip_gap", "degenerate_frame"}, res.rejections
    assert calls == []


def test_restart_keeps_the_closed_curve():
    rng = np.random.default_rng(3)
    a = np.linspace(0.0, 2 * np.pi, 37, endpoint=False)
    pts = np.column_stack([np.cos(a), np.sin(a), 0.1 * rng.standard_normal(37)])
    nrm = -pts / np.linalg.norm(pts, axis=1, keepdims=True)
    q, n = G._restart(pts, nrm, 0.3)
    assert len(q) == len(pts) + 1
    length = lambda x: float(np.linalg.norm(np.roll(x, -1, axis=0) - x, axis=1).sum())  # noqa: E731
    assert length(q) == pytest.approx(length(pts), rel=1e-12)
    # the new start is 0.3 of the length along, the others are the old points in order
    seg = np.linalg.norm(np.roll(pts, -1, axis=0) - pts, axis=1)
    k = int(np.searchsorted(np.cumsum(seg), 0.3 * seg.sum()))
    assert np.allclose(q[1:], np.roll(pts, -(k + 1), axis=0))
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0)


def test_two_rings_round_one_handle_sweep_its_tube_once(mug, monkeypatch):
    """Every candidate fails on a table above the handle's bottom (a rejection an approach could
    change, so the handle is swept); a second ring of the same handle (here the same ring again)
    tries its own samples and tilts but none of the sections already tried for the first."""
    m, mesh, surface, ring = mug
    calls = []  # one per candidate set tried (a ring or section at one tilt)
    real = G._soft_batches
    monkeypatch.setattr(G, "_soft_batches",
                        lambda *a, **k: calls.extend([1] * len(a[9])) or real(*a, **k))
    high = G.Support(normal=np.array([0.0, 0.0, 1.0]), height=float(ring.points[:, 2].max()),
                     source="table")
    twin = copy.copy(ring)
    twin.id = ring.id + 1
    p = Params()
    once = G.plan_grasps(surface.vertices, surface.faces, [ring], p, table=high, families={},
                         surface=surface)
    n1 = len(calls)
    twice = G.plan_grasps(surface.vertices, surface.faces, [ring, twin], p, table=high,
                          families={}, surface=surface)
    assert once.grasps == [] and twice.grasps == []
    sections = handle_sections(surface, ring.points, np.asarray(ring.cage.linking))
    assert n1 >= 1 + len(sections)  # the first ring's sweep ran
    tilts = len(G._tilts(G.soft.SoftGeometry.from_params(p)))
    assert len(calls) - 2 * n1 == 1 + tilts
