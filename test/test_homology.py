"""Every handle gets its cage whatever the pose (DESIGN §6): homology seeds, stretched and certified.

Linked-ness is judged by the checker (exact Gauss linking with the shapes' analytic core loops),
not by the planner's linking module; the planner's verdict must agree with it on every ring."""
import functools
import math

import numpy as np
import pytest
import trimesh

from checks import certificate_error, core_loops, gauss_linking
from helpers import mesh_of, planned
from rope_caging.cage.homology import homology_loops
from rope_caging.cage.linking import homology_seeds, is_linked, ring_linking, solid_basis
from rope_caging.pipeline import plan_mesh
from rope_caging.mesh.prepare import prepare_mesh
from rope_caging.mesh.stretch import CONVERGED, sleeve_polyline, stretch
from rope_caging.mesh.surface import build_surface

UPS = ([0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.3, -0.5, 0.8])
SOLIDS = [("torus", ()), ("torus", (("upright", True),)), ("genus2", ()),
          ("genus2", (("upright", False),)), ("genus3", ()), ("genus3", (("upright", False),)),
          ("mug", ()), ("chair", ())]


def shape(name, kw=()):
    return mesh_of(name, 3000, **dict(kw))


def homology_plan(name, kw=(), up=(0.0, 0.0, 1.0), seeds=True, keep_all=True):
    """Every certified ring (``cage.keep_all``: these tests are about the seeds and the linking,
    not about which rings the cage stage returns); planned once per session (helpers.planned)."""
    params = (("homology_seeds", seeds), ("cage.keep_all", keep_all))
    return planned(name, 3000, params=params, up=tuple(up), **dict(kw))[1]


def cuts_apart(mesh, loop):
    """Whether cutting the mesh along the closed edge path ``loop`` disconnects its faces."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    cut = {(min(a, b), max(a, b)) for a, b in zip(loop, loop[1:] + loop[:1])}
    adj = mesh.face_adjacency
    shared = np.sort(mesh.face_adjacency_edges, axis=1)
    keep = np.array([tuple(e) not in cut for e in shared.tolist()])
    a = adj[keep]
    n = len(mesh.faces)
    g = coo_matrix((np.ones(len(a)), (a[:, 0], a[:, 1])), shape=(n, n))
    return connected_components(g, directed=False)[0] > 1


def checker_linking(plan, cores):
    """(rings, cores) integer matrix of exact Gauss linking numbers."""
    M = np.array([[gauss_linking(r.points, c) for c in cores] for r in plan.rings]).reshape(
        len(plan.rings), len(cores))
    assert np.allclose(M, np.round(M), atol=1e-6)
    return np.round(M).astype(int)


@pytest.mark.parametrize("name,kw", SOLIDS)
def test_homology_loops_are_closed_simple_non_separating_edge_paths(name, kw):
    m = shape(name, kw)
    surf, _ = prepare_mesh(m.vertices, m.faces)
    g = m.metadata["genus"]
    loops = homology_loops(surf)
    assert len(loops) == 2 * g
    mesh = trimesh.Trimesh(surf.vertices, surf.faces, process=False)
    edges = {tuple(e) for e in mesh.edges_unique.tolist()}
    assert cuts_apart(mesh, surf.faces[0].tolist())  # the checker sees a separating loop
    for h in loops:
        v = h.vertices.tolist()
        assert len(set(v)) == len(v) >= 3
        for a, b in zip(v, v[1:] + v[:1]):
            assert (min(a, b), max(a, b)) in edges
        # a non-trivial class in H1(surface; Z2) of a simple loop: cutting the surface along
        # its edges leaves the faces connected
        assert not cuts_apart(mesh, v)
    if g == 0:
        assert homology_seeds(surf) == []


@pytest.mark.parametrize("up", UPS)
@pytest.mark.parametrize("name,kw", SOLIDS)
def test_every_handle_gets_a_linked_ring_in_any_pose(name, kw, up):
    m = shape(name, kw)
    g = m.metadata["genus"]
    plan = homology_plan(name, kw, tuple(up))
    cores = core_loops(m.metadata)
    M = checker_linking(plan, cores) if g else np.zeros((len(plan.rings), 0), dtype=int)
    linked = np.any(M != 0, axis=1)
    # at least g linked rings, and together they go around every handle (rank g)
    assert linked.sum() >= g
    if g:
        assert np.linalg.matrix_rank(M[linked].astype(float)) == g
    # the planner's certificate agrees with the analytic truth on every ring
    surf = build_surface(plan.vertices, plan.faces)
    basis = solid_basis(surf)
    assert basis.verified
    for r, want in zip(plan.rings, linked):
        assert is_linked(ring_linking(surf, r.points, r.normals, basis)) == bool(want)
    # the rings first found by a homology seed are certified locally shortest loops
    mesh = trimesh.Trimesh(plan.vertices, plan.faces, process=False)
    for r in plan.rings:
        if r.source == "homology":
            assert certificate_error(mesh, r.where()) <= 1e-4


def test_flat_torus_gets_its_meridian_and_the_inner_equator_is_not_linked():
    m = shape("torus")
    R, r = m.metadata["R"], m.metadata["r"]
    core = core_loops(m.metadata)
    without = homology_plan("torus", seeds=False)
    # the gap the seeds close: from the ground, no isocurve runs around the tube
    assert not np.any(checker_linking(without, core))
    plan = homology_plan("torus")
    M = checker_linking(plan, core)[:, 0]
    lengths = np.array([x.length for x in plan.rings])
    meridian = np.abs(lengths - 2 * math.pi * r) < 0.03 * 2 * math.pi * r
    inner = np.abs(lengths - 2 * math.pi * (R - r)) < 0.03 * 2 * math.pi * (R - r)
    assert np.any(meridian & (np.abs(M) == 1))
    assert np.any(inner) and np.all(M[inner] == 0)
    surf = build_surface(plan.vertices, plan.faces)
    basis = solid_basis(surf)
    for x, mer, inn in zip(plan.rings, meridian, inner):
        lk = ring_linking(surf, x.points, x.normals, basis)
        if mer:
            assert is_linked(lk)
        if inn:
            assert not is_linked(lk)
    # what reaches the robot: the meridian as a topological cage, never the inner equator
    cages = homology_plan("torus", keep_all=False).rings
    assert any(x.cage.kind == "topological" and abs(x.length - 2 * math.pi * r) < 0.03 * 2 * math.pi * r
               for x in cages)
    assert not any(abs(x.length - 2 * math.pi * (R - r)) < 0.03 * 2 * math.pi * (R - r) for x in cages)


@pytest.mark.parametrize("up", [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
def test_mug_on_its_side_gets_a_ring_around_the_handle(up):
    m = shape("mug")
    plan = homology_plan("mug", (), tuple(up))
    M = checker_linking(plan, core_loops(m.metadata))[:, 0]
    lengths = np.array([x.length for x in plan.rings])
    tube = 2 * math.pi * m.metadata["handle_tube"]
    around_handle = (M != 0) & (np.abs(lengths - tube) < 0.1 * tube)
    assert around_handle.any()


@pytest.mark.parametrize("name,kw", [("torus", ()), ("genus2", (("upright", False),)), ("genus3", ())])
def test_homology_seeds_survive_merging(name, kw):
    """Each seed, stretched alone, is one of the returned rings (merged or not)."""
    m = shape(name, kw)
    plan = homology_plan(name, kw)
    surf = build_surface(plan.vertices, plan.faces)
    seeds = homology_seeds(surf)
    assert len(seeds) == m.metadata["genus"] == plan.stats["homology_seeds"]
    tol = plan.params.get("merge_tolerance", 0.25) * surf.mean_edge_length
    for s in seeds:
        status, out = stretch(surf, s)
        assert status == CONVERGED
        pts = sleeve_polyline(surf, out)[0]
        best = min(max(np.min(np.linalg.norm(pts[:, None] - x.points[None], axis=2), axis=1).max(),
                       np.min(np.linalg.norm(x.points[:, None] - pts[None], axis=2), axis=1).max())
                   for x in plan.rings)
        assert best <= tol + 1e-9


@functools.lru_cache(maxsize=None)
def four_tori():
    """Four tori in a row, fused where their tubes overlap (genus 4, like Fertility), and their
    core circles."""
    from rope_caging.objects.shapes import _from_manifold, _to_manifold, _torus_mesh

    R, r = 0.04, 0.012
    d = 2 * R + 0.5 * r
    solid, cores = None, []
    a = np.linspace(0, 2 * math.pi, 160, endpoint=False)
    for k in range(4):
        t = _torus_mesh(R, r, 2500)
        t.apply_translation([k * d, 0.0, 0.0])
        solid = _to_manifold(t) if solid is None else solid + _to_manifold(t)
        cores.append(np.column_stack([k * d + R * np.cos(a), R * np.sin(a), np.zeros_like(a)]))
    return _from_manifold(solid), cores


@pytest.mark.parametrize("up", [[0.0, 0.0, 1.0], [0.3, -0.5, 0.8]])
def test_genus4_gets_a_ring_around_each_of_its_four_handles(up):
    (V, F), cores = four_tori()
    plan = plan_mesh(V, F, up=up, grasps=False)
    assert plan.mesh.genus == 4
    M = checker_linking(plan, cores)
    linked = np.any(M != 0, axis=1)
    assert np.linalg.matrix_rank(M[linked].astype(float)) == 4
    surf = build_surface(plan.vertices, plan.faces)
    basis = solid_basis(surf)
    for r, want in zip(plan.rings, linked):
        assert is_linked(ring_linking(surf, r.points, r.normals, basis)) == bool(want)


def test_lasso_classes_from_one_decomposition_match_each_roots_own():
    """homology.lasso_codes: a lasso's class from one tree-cotree decomposition's dual loops is
    zero exactly where the lasso's class from the root's own decomposition is (the two bases
    differ, the trivial classes do not), and it is that decomposition's code for its own root.
    A lasso that cuts the surface (a zero class) must separate it: checked by removing the
    lasso's edges from the dual graph and counting the face components."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    from rope_caging.cage.homology import lasso_codes, simple_cycle, tree_cotree
    from rope_caging.objects.shapes import genus2

    m = genus2(3000)
    surface, _ = prepare_mesh(m.vertices, m.faces)
    base = tree_cotree(surface, 0)
    assert np.array_equal(lasso_codes(surface, base, 0, base.pred), base.code)
    E, ef = surface.edges, surface.edge_faces
    rng = np.random.default_rng(2)
    for root in rng.choice(surface.n_vertices, 4, replace=False):
        own = tree_cotree(surface, int(root))
        shared = lasso_codes(surface, base, int(root), own.pred)
        assert np.array_equal(shared.any(axis=1), own.code.any(axis=1))
        for e in rng.choice(len(E), 6, replace=False):  # independent check of a few lassos
            cyc = simple_cycle(own.pred, int(E[e, 0]), int(E[e, 1]))
            if len(cyc) < 3:
                continue
            cut = set(surface.edge_ids(np.array(cyc), np.roll(np.array(cyc), -1)).tolist())
            keep = np.array([k for k in range(len(E)) if k not in cut])
            g = coo_matrix((np.ones(len(keep)), (ef[keep, 0], ef[keep, 1])),
                           shape=(len(surface.faces),) * 2)
            separates = connected_components(g, directed=False)[0] > 1
            assert separates == (not shared[e].any()), (root, e)
