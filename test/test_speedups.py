"""The speed-ups change no result: plans with ``stretch.FAST`` on and off (the reference code)
give the same rings and the same grasps, and the stretch kernel the same sleeves."""
import math

import numpy as np
import pytest

from rope_caging.cage.rank import dense
from rope_caging.mesh import stretch
from rope_caging.mesh.field import compute_field
from rope_caging.mesh.prepare import prepare_mesh
from rope_caging.mesh.rings import initial_rings
from rope_caging.mesh.topology import critical_points
from rope_caging.model.params import Params
from rope_caging.objects import shapes
from rope_caging.pipeline import plan_mesh


def _switched_off(module):
    """A runner of a function with ``module.FAST`` off (the reference code), whatever happens."""
    def run(fn, *args, **kw):
        module.FAST = False
        try:
            return fn(*args, **kw)
        finally:
            module.FAST = True
    return run


@pytest.fixture
def reference():
    """Run the body with the reference code, whatever happens."""
    return _switched_off(stretch)


def _meshes():
    return [("bottle", shapes.bottle(faces_hint=1500)), ("mug", shapes.mug(faces_hint=2000)),
            ("genus2", shapes.genus2(faces_hint=2000)), ("torus", shapes.torus(faces_hint=1200))]


@pytest.mark.parametrize("name,mesh", _meshes(), ids=lambda x: x if isinstance(x, str) else "")
def test_plans_equal_with_and_without_speedups(name, mesh, reference):
    params = Params()
    fast = plan_mesh(mesh.vertices, mesh.faces, params)
    ref = reference(plan_mesh, mesh.vertices, mesh.faces, params)
    assert stretch.FAST
    assert fast.rings, f"{name}: no ring to compare"
    assert len(fast.rings) == len(ref.rings)
    for a, b in zip(fast.rings, ref.rings):
        assert abs(a.length - b.length) <= 1e-6 * b.length
        assert a.support == b.support and a.moved == pytest.approx(b.moved, rel=1e-9, abs=1e-15)
        assert (a.cage is None) == (b.cage is None)
        if a.cage is not None:
            assert a.cage.kind == b.cage.kind and a.cage.reason == b.cage.reason
    assert len(fast.grasps) == len(ref.grasps)
    for g, h in zip(fast.grasps, ref.grasps):
        assert g.ring_id == h.ring_id
        np.testing.assert_allclose(g.position, h.position, rtol=0, atol=1e-9)
        np.testing.assert_allclose(g.fingertips, h.fingertips, rtol=0, atol=1e-9)
        assert g.score == pytest.approx(h.score, rel=1e-9, abs=1e-12)
    assert fast.stats["rounds"] == ref.stats["rounds"]
    assert fast.stats["newton_iterations"] == ref.stats["newton_iterations"]


def test_stretch_kernel_gives_the_same_sleeves(reference):
    """Every initial ring of a small bottle, one by one: the same status, crossings and
    parameters to the last bit (the fast line search takes the same decisions)."""
    m = shapes.bottle(faces_hint=1500)
    params = Params()
    surface, _ = prepare_mesh(m.vertices, m.faces, params)
    field = compute_field(surface, np.array([0.0, 0.0, 1.0]), params["ground_tolerance"])
    sleeves = initial_rings(surface, field.values, critical_points(surface, field),
                            params["num_isovalues"])
    assert len(sleeves) > 10
    moved = 0
    for s in sleeves:
        st_f, a = stretch.stretch(surface, s)
        st_r, b = reference(stretch.stretch, surface, s)
        assert st_f == st_r
        assert np.array_equal(a.edges, b.edges) and np.array_equal(a.faces, b.faces)
        assert np.array_equal(a.t, b.t)
        moved += len(a.edges) != len(s.edges) or not np.array_equal(a.edges, s.edges)
    assert moved > 0  # the rings did get stretched


def test_dense_kernel_matches_numpy(reference):
    rng = np.random.default_rng(3)
    for n, spacing in ((3, 0.05), (40, 0.3), (200, 2.0)):
        pts = rng.normal(size=(n, 3))
        a = dense(pts, spacing)
        b = reference(dense, pts, spacing)
        assert a.shape == b.shape and np.array_equal(a, b)
        # and it is what dense promises: consecutive points (cyclically) at most spacing apart
        gaps = np.linalg.norm(np.roll(a, -1, axis=0) - a, axis=1)
        assert gaps.max() <= spacing * (1 + 1e-12)


def test_compile_command_leaves_a_fresh_kernel_cache(capsys):
    from rope_caging.cli import main

    assert main(["compile"]) == 0
    out = capsys.readouterr().out
    assert "numba kernels" in out and "cache:" in out
    assert stretch.kernels_cached() is True
    assert stretch.kernel_cache_dir()


def test_capped_reeb_tree_is_dropped_only_when_every_branch_exceeds_the_cap():
    """routes._reeb with a cap returns None exactly when the uncapped tree's barrier (its
    cheapest branch's largest rope) is above the cap, and the uncapped tree otherwise."""
    from rope_caging.cage import routes

    surface, _ = prepare_mesh(shapes.bottle(faces_hint=3000).vertices,
                              shapes.bottle(faces_hint=3000).faces, Params())
    V, E = surface.vertices, surface.edges
    seen = set()
    for axis in range(3):
        for sign in (1.0, -1.0):
            h = sign * V[:, axis]
            inside = h > h.min() + 0.1 * (h.max() - h.min())  # a side beyond a cut near one end
            e = E[inside[E[:, 0]] & inside[E[:, 1]]]
            local = np.cumsum(inside) - 1
            VS, ES = V[inside], local[e]
            cut = E[inside[E[:, 0]] != inside[E[:, 1]]]
            boundary = local[np.unique(np.where(inside[cut[:, 0]], cut[:, 0], cut[:, 1]))]
            ring = V[np.unique(np.where(inside[cut[:, 0]], cut[:, 1], cut[:, 0]))]
            f = routes.side_field(VS, ES, ring, boundary)
            full = routes._reeb(VS, ES, f)
            assert full is not None
            # the barrier by the tree's own definition: per tip, the largest rope on its path
            par, val = full["parent"], full["val"]
            barrier = full["cost"][par < 0].min()
            for cap in barrier * np.array([0.5, 0.9, 0.999999, 1.000001, 1.1, 2.0]):
                capped = routes._reeb(VS, ES, f, cap=float(cap))
                if barrier > cap:
                    assert capped is None, (axis, sign, cap, barrier)
                    seen.add("dropped")
                else:
                    assert capped is not None, (axis, sign, cap, barrier)
                    for k, v in full.items():
                        assert np.array_equal(np.asarray(v), np.asarray(capped[k])), k
                    seen.add("kept")
            # the barrier is a largest rope on some root-to-tip path (checked here by walking up)
            tips = np.setdiff1d(np.arange(len(par)), par[par >= 0])
            path_max = []
            for tip in tips:
                j, m = tip, 0.0
                while j >= 0:
                    m, j = max(m, val[j]), par[j]
                path_max.append(m)
            assert min(path_max) <= barrier + 1e-12
    assert seen == {"dropped", "kept"}


def _cage_records(plan) -> list[dict]:
    return [r.cage.to_dict() for r in plan.rings]


def _assert_same_records(a, b, where=""):
    """Equal JSON-like values, floats to 1e-12 relative (exactly equal in practice)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), where
        for k in a:
            _assert_same_records(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, (list, tuple)):
        assert isinstance(b, (list, tuple)) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_same_records(x, y, f"{where}[{i}]")
    elif isinstance(a, float) and isinstance(b, float):
        assert a == b or abs(a - b) <= 1e-12 * max(abs(a), abs(b)), (where, a, b)
    else:
        assert a == b, (where, a, b)


@pytest.mark.parametrize("name,make,swept", [
    ("bottle", lambda: shapes.bottle(faces_hint=1500), True),
    ("mug", lambda: shapes.mug(faces_hint=2000), True),
    ("genus2", lambda: shapes.genus2(faces_hint=2000), False),  # linked rings: no routes
    ("spout", lambda: shapes.bent_spout(faces_hint=5000), True),
    ("plate", lambda: shapes.tilted_plate(faces_hint=5000), True),
], ids=lambda x: x if isinstance(x, str) else "")
def test_cage_records_equal_with_and_without_cage_speedups(name, make, swept):
    """routes.FAST (chunked plane sweeps, sides' graphs cut from the surface's) changes no cage
    record: every ring's kind, escape length, margin, width, route, linking and reason, with
    cage.keep_all so that the rings that are no cage are compared too."""
    from rope_caging.cage import routes

    mesh = make()
    params = Params({"cage.keep_all": True})
    fast = plan_mesh(mesh.vertices, mesh.faces, params, grasps=False)
    routes.FAST = False
    try:
        ref = plan_mesh(mesh.vertices, mesh.faces, params, grasps=False)
    finally:
        routes.FAST = True
    assert len(fast.rings) == len(ref.rings) and fast.rings, name
    assert fast.cage_stats == ref.cage_stats
    if swept:  # the sweeps ran: some representative had its escape routes swept
        assert fast.cage_stats["routes"] > 0
        assert any(r.cage.escape_length is not None for r in fast.rings)
    for i, (a, b) in enumerate(zip(_cage_records(fast), _cage_records(ref))):
        _assert_same_records(a, b, f"{name} ring {i}")


def _barriers_of_three_bottle_sides(calls: list) -> None:
    """Escape barriers of a bottle's sides above three cuts (a patched kernel records into
    ``calls`` the size of each input it checked): each finite, the kernel called at least six
    times, never on an empty input."""
    from rope_caging.cage import routes

    for fraction in (0.2, 0.5, 0.7):
        _, _, _, VS, ES, boundary, ring = _bottle_side(fraction=fraction)
        assert np.isfinite(routes.geodesic_barrier(VS, ES, ring, boundary)[0])
    assert len(calls) >= 6 and min(calls) > 0


def _bottle_side(faces_hint: int = 3000, fraction: float = 0.7):
    """A bottle's surface and the side above a horizontal cut (inside mask, local vertices and
    edges, boundary vertices, the ring's points on the cut edges)."""
    surface, _ = prepare_mesh(shapes.bottle(faces_hint=faces_hint).vertices,
                              shapes.bottle(faces_hint=faces_hint).faces, Params())
    V, E = surface.vertices, surface.edges
    z = V[:, 2]
    inside = z > z.min() + fraction * (z.max() - z.min())
    both = inside[E[:, 0]] & inside[E[:, 1]]
    local = np.cumsum(inside) - 1
    cut = E[inside[E[:, 0]] != inside[E[:, 1]]]
    boundary = local[np.unique(np.where(inside[cut[:, 0]], cut[:, 0], cut[:, 1]))]
    a, b = cut[:, 0], cut[:, 1]
    t = (z.min() + fraction * (z.max() - z.min()) - z[a]) / (z[b] - z[a])
    ring = V[a] + t[:, None] * (V[b] - V[a])
    c = ring.mean(axis=0)
    ring = ring[np.argsort(np.arctan2(ring[:, 1] - c[1], ring[:, 0] - c[0]))]
    return surface, inside, both, V[inside], local[E[both]], boundary, ring


def test_chunked_plane_sweep_matches_the_reference_kernel():
    """classify._route_barrier with routes.FAST (crossings made chunk by chunk) returns the same
    (barrier, width) bits as the reference kernel, for stops that end the sweep at its first
    level, later, or never, with and without widths and thin levels."""
    from rope_caging.cage import classify, routes

    surface, _, _, VS, ES, _, ring = _bottle_side()
    rng = np.random.default_rng(7)
    h = surface.mean_edge_length
    full = []
    for k in range(40):
        d = rng.normal(size=3)
        d[2] = abs(d[2]) + 0.3 * k / 40  # into the side
        d /= np.linalg.norm(d)
        full.append(classify._route_barrier(VS, ES, ring, d, h, np.inf, k % 3 == 0, np.inf))
        for stop, stop_w, thin in ((np.inf, -1.0, k % 3 == 0), (0.0, 0.0, False),
                                   (0.9 * full[-1][0], -1.0, False),
                                   (0.9 * full[-1][0], 0.95 * full[-1][1], k % 2 == 0),
                                   (1.1 * full[-1][0], 0.5 * full[-1][1], True)):
            fast = classify._route_barrier(VS, ES, ring, d, h, stop, thin, stop_w)
            routes.FAST = False
            try:
                ref = classify._route_barrier(VS, ES, ring, d, h, stop, thin, stop_w)
            finally:
                routes.FAST = True
            assert fast == ref, (k, stop, stop_w, thin, fast, ref)
    assert all(np.isfinite(b) and b > 0 for b, _ in full)


def test_side_graph_is_the_sides_own_adjacency():
    """routes.side_graph (cut from the surface's adjacency) gives the arrays _adjacency and
    side_field build from the side's own edges, and geodesic_barrier the same result with it."""
    from rope_caging.cage import routes

    surface, inside, both, VS, ES, boundary, ring = _bottle_side()
    lengths = routes.edge_norms(surface.vertices, surface.edges)
    ptr, idx, weights, w = routes.side_graph(surface.adjacency, inside, lengths, both)
    rptr, ridx, order = routes._adjacency(len(VS), ES)
    rw = np.linalg.norm(VS[ES[:, 0]] - VS[ES[:, 1]], axis=1)
    assert np.array_equal(ptr, rptr) and np.array_equal(idx, ridx)
    assert np.array_equal(w, rw) and np.array_equal(weights, np.concatenate([rw, rw])[order])
    f = routes.side_field(VS, ES, ring, boundary, (ptr, idx), weights=weights)
    assert np.array_equal(f, routes.side_field(VS, ES, ring, boundary))
    a = routes.geodesic_barrier(VS, ES, ring, boundary, graph=(ptr, idx, weights, w))
    b = routes.geodesic_barrier(VS, ES, ring, boundary)
    assert np.isfinite(a[0]) and a == b


def test_heap_dijkstra_gives_scipys_distances():
    """routes.side_field with routes.FAST (its own Dijkstra) against the reference (scipy's on
    a sparse matrix with a virtual source), bit for bit: on a bottle's sides, and on random
    graphs with zero-length edges, lengths of very different sizes (rounding at every sum),
    equal-length paths and vertices that no source reaches."""
    from rope_caging.cage import routes

    def both(*args, **kw):
        fast = routes.side_field(*args, **kw)
        routes.FAST = False
        try:
            ref = routes.side_field(*args, **kw)
        finally:
            routes.FAST = True
        assert np.array_equal(fast, ref)
        return fast

    for fraction in (0.2, 0.6):
        _, _, _, VS, ES, boundary, ring = _bottle_side(fraction=fraction)
        assert np.isfinite(both(VS, ES, ring, boundary)).all()
    rng = np.random.default_rng(8)
    unreached = 0
    for k in range(60):
        n = int(rng.integers(2, 300))
        VS = rng.normal(size=(n, 3)) * 10.0 ** rng.uniform(-3, 1, (n, 1))
        if k % 3 == 0:
            VS = np.round(VS, 1)  # coincident vertices: zero-length edges, equal sums
        E = np.unique(np.sort(rng.integers(0, n, (int(rng.integers(1, 3 * n)), 2)), axis=1), axis=0)
        ES = E[E[:, 0] != E[:, 1]]
        if not len(ES):
            continue
        boundary = np.unique(rng.integers(0, n, int(rng.integers(1, 6))))
        ring = rng.normal(size=(int(rng.integers(3, 20)), 3))
        f = both(VS, ES, ring, boundary)
        unreached += int(np.isinf(f).sum())
    assert unreached > 0


def test_blocked_hausdorff_is_the_k_d_trees():
    """rank.hausdorff with stretch.FAST (_directed_sq: boxes of consecutive points and the early
    break) against the reference (cKDTree queries both ways), bit for bit: on loops offset and tilted by very different amounts, loops on a
    grid (equal distances), a loop against itself and against a few points, and a loop with a
    block of points moved far away."""
    from scipy.spatial import cKDTree
    from rope_caging.cage import rank

    rng = np.random.default_rng(4)
    for k in range(150):
        n, m = int(rng.integers(1, 500)), int(rng.integers(1, 500))
        t = np.sort(rng.uniform(0, 2 * np.pi, n))
        u = np.sort(rng.uniform(0, 2 * np.pi, m))
        A = np.column_stack([np.cos(t), np.sin(t), 0.1 * np.sin(2 * t)])
        B = np.column_stack([np.cos(u), np.sin(u), 0.05 * np.sin(3 * u)]) * rng.uniform(0.8, 1.2)
        B = B + rng.normal(size=3) * 10.0 ** rng.uniform(-5, 0.5)
        if k % 4 == 0:
            A, B = np.round(A, 1), np.round(B, 1)
        if k % 10 == 1:
            B = A.copy()
        ref = max(cKDTree(B).query(A)[0].max(), cKDTree(A).query(B)[0].max())
        assert rank.hausdorff(A, B) == ref, k
        stretch.FAST = False
        try:
            assert rank.hausdorff(A, B) == ref
        finally:
            stretch.FAST = True
        for x, y in ((A, B), (B, A)):
            assert math.sqrt(rank._directed_sq(x, y)) == cKDTree(y).query(x)[0].max(), k
    t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    A = np.column_stack([np.cos(t), np.sin(t), 0 * t])
    B = A * 1.01
    B[200:216] += 50.0
    assert rank.hausdorff(A, B) == max(cKDTree(B).query(A)[0].max(), cKDTree(A).query(B)[0].max())


def test_flood_within_is_the_connected_component():
    """routes._flood_within from a vertex of a superlevel set reaches exactly the vertices of
    its connected component (scipy's labelling of the set's edges), on a bottle's side, also
    where a slab taken out of the set splits it."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components
    from rope_caging.cage import routes

    _, _, _, VS, ES, boundary, ring = _bottle_side(fraction=0.3)
    f = routes.side_field(VS, ES, ring, boundary)
    ptr, idx = routes._csr(len(VS), ES)
    parts = 0
    x = VS[:, 0] - np.median(VS[:, 0])
    for q, slab in ((0.2, 0.0), (0.5, 0.0), (0.5, 0.004), (0.8, 0.002), (0.95, 0.001)):
        keep = (f >= q * f.max()) & (np.abs(x) >= slab)
        sub = ES[keep[ES[:, 0]] & keep[ES[:, 1]]]
        _, lab = connected_components(sp.coo_matrix((np.ones(len(sub)), (sub[:, 0], sub[:, 1])),
                                                    shape=(len(VS),) * 2), directed=False)
        for start in np.flatnonzero(keep)[::97]:
            comp = routes._flood_within(ptr, idx, keep, int(start))
            assert np.array_equal(comp, keep & (lab == lab[start]))
        parts += len(np.unique(lab[keep]))
    assert parts > 4  # some level's superlevel set has more than one component


def test_all_isocurves_in_one_pass_give_the_same_sleeves():
    """rings.all_isocurve_sleeves against isocurve_sleeves level by level, bit for bit: the
    paper's levels, levels exactly at vertex values (nudged off them), equal levels, unsorted
    levels, a level below and one above every value."""
    from rope_caging.mesh.rings import all_isocurve_sleeves, isocurve_sleeves, isovalues

    for mesh in (shapes.mug(faces_hint=2000), shapes.genus2(faces_hint=2000)):
        surface, _ = prepare_mesh(mesh.vertices, mesh.faces, Params())
        values = compute_field(surface, np.array([0.0, 0.0, 1.0]), 0.002).values
        crit = np.array([c.value for c in critical_points(surface, compute_field(
            surface, np.array([0.0, 0.0, 1.0]), 0.002))])
        rng = np.random.default_rng(5)
        at_vertices = values[rng.choice(len(values), 12, replace=False)]
        levels = np.concatenate([isovalues(float(values.max()), crit, 50), at_vertices,
                                 at_vertices[:3], [values.max() * 0.37] * 2,
                                 [values.min() - 1.0, values.max() + 1.0]])
        levels = levels[rng.permutation(len(levels))]
        fast = all_isocurve_sleeves(surface, values, levels)
        ref = [s for c in levels for s in isocurve_sleeves(surface, values, float(c))]
        assert len(fast) == len(ref) > 60
        for a, b in zip(fast, ref):
            assert np.array_equal(a.edges, b.edges) and np.array_equal(a.faces, b.faces)
            assert np.array_equal(a.t, b.t) and a.isovalue == b.isovalue
            assert 0.0 < a.t.min() and a.t.max() < 1.0  # strictly inside the edges
        # and the pipeline's entry point picks it with the speed-ups on
        cps = critical_points(surface, compute_field(surface, np.array([0.0, 0.0, 1.0]), 0.002))
        on = initial_rings(surface, values, cps, 50)
        off = initial_rings(surface, values, cps, 50, fast=False)
        assert [len(s.edges) for s in on] == [len(s.edges) for s in off]


def test_separating_on_a_sphere_without_the_search(reference):
    """rank.separating's genus-0 shortcut against the breadth-first search: on a bottle (genus
    0) every ring with an odd crossing separates, on a mug and a genus-2 solid the search runs;
    sleeves from every initial ring and its stretched loop, plus a sleeve crossing one edge twice."""
    from rope_caging.cage.rank import is_sphere, separating

    seen = set()
    for mesh, sphere in ((shapes.bottle(faces_hint=1500), True), (shapes.mug(faces_hint=2000), False),
                         (shapes.genus2(faces_hint=2000), False)):
        surface, _ = prepare_mesh(mesh.vertices, mesh.faces, Params())
        assert is_sphere(surface) is sphere
        field = compute_field(surface, np.array([0.0, 0.0, 1.0]), 0.002)
        sleeves = initial_rings(surface, field.values, critical_points(surface, field), 20)
        sleeves += [stretch.stretch(surface, s)[1] for s in sleeves[::3]]
        twice = type(sleeves[0])(np.array([sleeves[0].edges[0]] * 2), np.array([0.3, 0.6]),
                                 np.array([sleeves[0].faces[0]] * 2))
        for s in sleeves + [twice]:
            if len(s.edges) == 0:
                continue
            fast = separating(surface, s, is_sphere(surface))
            ref = reference(separating, surface, s, is_sphere(surface))
            assert fast == ref
            seen.add((sphere, ref))
    assert {(True, True), (True, False), (False, True), (False, False)} <= seen


@pytest.fixture
def cage_reference():
    """Run the body with routes.FAST off (the cage stage's reference code), whatever happens."""
    from rope_caging.cage import routes
    return _switched_off(routes)


def _point_sets(rng, count: int):
    """2-D point sets: noisy ellipses at scales 1 mm - 1 m, and degenerate ones (rounded to a
    grid, half of them one point, all on a line, integer grids, points on a square's edges,
    nearly collinear)."""
    for k in range(count):
        n = int(rng.integers(3, 300))
        th = rng.uniform(0, 2 * np.pi, n)
        P = np.column_stack([np.cos(th), rng.uniform(0.01, 1) * np.sin(th)]) * 10.0 ** rng.uniform(-3, 0)
        P += rng.normal(size=P.shape) * 10.0 ** rng.uniform(-9, -2)
        if k % 5 == 0:
            P = np.round(P, 3)
        if k % 7 == 0:
            P[: n // 2] = P[0]
        if k % 11 == 0:
            P[:, 1] = 0.0
        if k % 13 == 0:
            P = rng.integers(0, 4, size=(n, 2)).astype(float)
        if k % 17 == 0:
            P = np.column_stack([th, 2 * th + 1e-14 * rng.normal(size=n)])
        if k % 19 == 0:
            c = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
            e = rng.integers(0, 4, n)
            P = c[e] + rng.uniform(0, 1, n)[:, None] * (c[(e + 1) % 4] - c[e])
        yield P


def test_hull_width_kernels_give_the_reference_bits(cage_reference):
    """hull_min_width with routes.FAST (lexsort for the unique rows, the monotone chain where
    the hull is unambiguous, kernels for the normals and extents) returns the reference's value
    to the last bit, on ordinary and degenerate point sets; where the chain answers, its
    vertices are Qhull's in Qhull's cyclic order, and it answers on most ordinary sections."""
    from scipy.spatial import ConvexHull
    from rope_caging.cage import routes

    rng = np.random.default_rng(11)
    chained = ordinary = 0
    for k, P in enumerate(_point_sets(rng, 600)):
        assert routes.hull_min_width(P) == cage_reference(routes.hull_min_width, P), k
        u = np.unique(P, axis=0)
        assert np.array_equal(u, routes._unique_rows(P, np.lexsort((P[:, 1], P[:, 0]))))
        if len(u) < 3:
            continue
        order = routes._clear_hull(u, routes.HULL_CLEAR)
        ordinary += all(k % m for m in (5, 7, 11, 13, 17, 19))
        if len(order):
            hv = ConvexHull(u).vertices
            assert len(hv) == len(order) and order[0] in hv, k
            assert np.array_equal(np.roll(hv, -list(hv).index(order[0])), order), k
            chained += all(k % m for m in (5, 7, 11, 13, 17, 19))
    assert chained > 0.9 * ordinary


def test_nearest_and_bounded_distances_match_the_kd_tree():
    """routes.nearest and classify._within against cKDTree: the same distances to the last bit
    (nearest: also the same point wherever no two are equally near), for points along curves
    and off them, at scales 1 mm - 10 m, with points on the data and on a grid."""
    from scipy.spatial import cKDTree
    from rope_caging.cage import classify, routes

    rng = np.random.default_rng(3)
    bounded = 0
    for k in range(150):
        n, m = int(rng.integers(1, 500)), int(rng.integers(1, 2000))
        s = 10.0 ** rng.uniform(-3, 1)
        t = np.sort(rng.uniform(0, 2 * np.pi, n))
        D = np.column_stack([np.cos(t), np.sin(t), 0.1 * np.sin(3 * t)]) * s
        D += rng.normal(size=(n, 3)) * 0.01 * s
        X = rng.uniform(-1.3, 1.3, size=(m, 3)) * s
        if k % 4 == 0:
            X[: m // 3] = D[rng.integers(0, n, m // 3)]
        if k % 5 == 0:
            X, D = np.round(X, 2), np.round(D, 2)
        d, j = cKDTree(D).query(X)
        jf, df = routes.nearest(D, X)
        assert np.array_equal(df, d), k
        if k % 5:  # no grid: no two points equally near
            assert np.array_equal(jf, j), k
        rho = s * 10.0 ** rng.uniform(-2, 0)
        w = classify._within(D, X, rho)
        if w is not None:
            assert np.array_equal(w, cKDTree(D).query(X, distance_upper_bound=rho)[0]), k
            bounded += int(np.isfinite(w).any() and not np.isfinite(w).all())
    assert bounded > 20  # points inside and outside the bound were compared


def test_support_boxes_and_norms_kernels_give_the_reference_bits(cage_reference):
    """routes._support (one kernel for two normals: frames, projections, maxima; groups sorted,
    interleaved and empty), thickness.triangle_boxes and
    routes.edge_norms with routes.FAST against the reference code, bit for bit."""
    from rope_caging.cage import routes, thickness

    rng = np.random.default_rng(1)
    for k in range(60):
        G = int(rng.integers(1, 200))
        g = np.sort(np.concatenate([np.arange(G), rng.integers(0, G, int(rng.integers(0, 3000)))]))
        P = rng.normal(size=(len(g), 3)) * 10.0 ** rng.uniform(-3, 1)
        N = rng.normal(size=(G, 3))
        N /= np.linalg.norm(N, axis=1, keepdims=True)
        if k % 3 == 0:
            N[: G // 2] = [rng.choice([-1.0, 1.0]), 0.0, 0.0]  # the frame's other branch
        N2 = rng.normal(size=(G, 3))
        N2 /= np.linalg.norm(N2, axis=1, keepdims=True)
        if k % 4 == 1:
            g = rng.permutation(g)  # groups interleaved: the kernel keeps a group's run only
        if k % 5 == 2:
            g = g[g != G // 2]  # a group without points
            P = P[: len(g)]
        fast = routes._support(P, g, G, (N, N2), routes.DIRS)
        ref = cage_reference(routes._support, P, g, G, (N, N2), routes.DIRS)
        assert len(fast) == len(ref) == 2
        assert all(np.array_equal(a, b) for a, b in zip(fast, ref)), k
    m = shapes.mug(faces_hint=3000)
    surface, _ = prepare_mesh(m.vertices, m.faces, Params())
    for a, b in zip(thickness.triangle_boxes(surface.vertices, surface.faces),
                    cage_reference(thickness.triangle_boxes, surface.vertices, surface.faces)):
        assert np.array_equal(a, b)
    assert np.array_equal(routes.edge_norms(surface.vertices, surface.edges),
                          cage_reference(routes.edge_norms, surface.vertices, surface.edges))


def test_sleeve_polyline_kernel_gives_the_reference_bits(reference):
    """stretch.sleeve_polyline with stretch.FAST (one kernel) against the numpy reference: the
    same points, ends and parameters, for initial and stretched rings of a bottle and for
    sleeves with crossings clamped onto vertices (runs of them, a sleeve wholly on vertices)."""
    from rope_caging.mesh.rings import Sleeve

    m = shapes.bottle(faces_hint=1500)
    surface, _ = prepare_mesh(m.vertices, m.faces, Params())
    field = compute_field(surface, np.array([0.0, 0.0, 1.0]), 0.002)
    sleeves = initial_rings(surface, field.values, critical_points(surface, field), 12)
    sleeves += [stretch.stretch(surface, s)[1] for s in sleeves]
    rng = np.random.default_rng(0)
    for s in list(sleeves[:8]):
        t = s.t.copy()
        t[rng.integers(0, len(t), len(t) // 3)] = rng.choice([0.0, 1.0])
        sleeves += [Sleeve(s.edges, t, s.faces), Sleeve(s.edges[:3], np.zeros(3), s.faces[:3])]
    merged = 0
    for s in sleeves:
        fast = stretch.sleeve_polyline(surface, s)
        ref = reference(stretch.sleeve_polyline, surface, s)
        for x, y in zip(fast, ref):
            assert x.dtype == y.dtype and np.array_equal(x, y)
        merged += len(fast[0]) < len(s.edges)
    assert merged > 0  # some clamped runs were merged into one vertex point


def test_polyline_length_and_inward_normals_kernels_give_the_reference_bits(reference):
    """stretch.polyline_length (numpy's pairwise sum replayed, also past 128 and 1024 points)
    and rank.inward_normals with stretch.FAST against the numpy code, bit for bit."""
    from rope_caging.cage.rank import inward_normals

    rng = np.random.default_rng(0)
    for n in list(range(1, 300, 7)) + [1000, 1023, 1024, 4097, 10000]:
        P = rng.normal(size=(n, 3)) * 10.0 ** rng.uniform(-4, 1)
        assert stretch.polyline_length(P) == reference(stretch.polyline_length, P), n
    m = shapes.mug(faces_hint=2000)
    surface, _ = prepare_mesh(m.vertices, m.faces, Params())
    E = surface.edges
    for k in range(40):
        e = rng.integers(0, len(E), int(rng.integers(1, 300)))
        a, b, t = E[e, 0].copy(), E[e, 1].copy(), rng.uniform(0, 1, len(e))
        b[rng.uniform(size=len(e)) < 0.3] = -1  # vertex points
        t[b < 0] = 0.0
        assert np.array_equal(inward_normals(surface, a, b, t),
                              reference(inward_normals, surface, a, b, t)), k


def test_offset_sleeves_equal_with_and_without_cage_speedups(cage_reference):
    """classify.offset_sleeves with routes.FAST (grid distances, binormals and crossed edges in
    kernels, the loops' nearest dense points by routes.nearest, the tree asked about near-tied
    ring points only where its pick could change a side) gives the reference's sleeves, on a
    mug's and a torus's rings at the three perturbation scales stability uses."""
    from rope_caging.cage import routes
    from rope_caging.cage.classify import offset_sleeves

    found = tied = 0
    for mesh in (shapes.mug(faces_hint=2000), shapes.torus(faces_hint=1200)):
        params = Params({"cage.keep_all": True})
        surface, _ = prepare_mesh(mesh.vertices, mesh.faces, params)
        plan = plan_mesh(mesh.vertices, mesh.faces, params, grasps=False)
        assert plan.rings
        for ring in plan.rings:
            for scale in (1.0, 0.25, 0.0625):
                delta = scale * params["cage.perturbation"] * surface.mean_edge_length
                fast = offset_sleeves(surface, ring, delta)
                ref = cage_reference(offset_sleeves, surface, ring, delta)
                D = dense(ring.points, delta / 4)
                tied += int(routes._nearest_kernel(ring.points, D, routes.TIE_REL)[2].any())
                for x, y in zip(fast, ref):
                    assert (x is None) == (y is None)
                    if x is not None:
                        found += 1
                        assert np.array_equal(x.edges, y.edges) and np.array_equal(x.t, y.t)
                        assert np.array_equal(x.faces, y.faces) and x.isovalue == y.isovalue
    assert found > 4 and tied > 4  # near-tied ring points met: the tree's pick, or no matter


def test_ranked_union_find_reports_the_same_roots(monkeypatch):
    """routes._superlevel_tree ranked (routes.FAST: union by size, full compression, each set
    labelled with the root the plain unions give it) returns the plain version's arrays exactly,
    for every tree geodesic_barrier builds over a bottle's sides (geodesic and skeleton fields,
    several cuts)."""
    from rope_caging.cage import routes

    kernel, calls = routes._superlevel_tree, []

    def both(*args):
        copies = [x.copy() if isinstance(x, np.ndarray) else x for x in args[:-1]]
        fast = kernel(*copies, True)
        ref = kernel(*args[:-1], False)
        assert all(np.array_equal(x, y) for x, y in zip(fast, ref))
        calls.append(len(fast[1]))
        return fast

    monkeypatch.setattr(routes, "_superlevel_tree", both)
    _barriers_of_three_bottle_sides(calls)


def test_nearest_as_tree_picks_the_k_d_trees_point():
    """routes.nearest_as_tree against cKDTree(P).query(D)[1]: the same index for every query,
    near-ties included (densified polylines put points half-way between two ring points, and
    points rounded to a grid make exact ties), and near-ties are found (so the tree is asked)."""
    from scipy.spatial import cKDTree
    from rope_caging.cage import routes

    rng = np.random.default_rng(11)
    ties = 0
    for k in range(120):
        n = int(rng.integers(3, 400))
        s = 10.0 ** rng.uniform(-3, 1)
        t = np.sort(rng.uniform(0, 2 * np.pi, n))
        P = np.column_stack([np.cos(t), np.sin(t), 0.1 * np.sin(3 * t)]) * s
        if k % 3 == 0:
            P = np.round(P, 2)
        D = dense(P, s * 10.0 ** rng.uniform(-3, -1))
        if k % 2:
            D = np.vstack([D, rng.uniform(-1.3, 1.3, (300, 3)) * s])
        assert np.array_equal(routes.nearest_as_tree(P, D), cKDTree(P).query(D)[1]), k
        j, d = routes.nearest_and_distance_as_tree(P, D)
        assert np.array_equal(j, cKDTree(P).query(D)[1]), k
        assert np.array_equal(d, routes.nearest(P, D)[1]), k
        ties += int(routes._nearest_kernel(P, D, routes.TIE_REL)[2].sum())
    assert ties > 100


def test_nearest_value_as_tree_gives_the_k_d_trees_value():
    """routes.nearest_value_as_tree against vals[cKDTree(P).query(X)[1]]: the same values for
    every query, on skeletons as _skeleton_field makes them (each segment's start repeats its
    parent's centroid with the same value) and on points with near-ties of different values
    (where the tree must be asked); both kinds of ties occur."""
    from scipy.spatial import cKDTree
    from rope_caging.cage import routes

    rng = np.random.default_rng(3)
    same = differ = 0
    for k in range(80):
        n = int(rng.integers(2, 60))
        c = np.cumsum(rng.normal(size=(n, 3)), axis=0) * 10.0 ** rng.uniform(-3, 0)
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(c, axis=0), axis=1))])
        m = rng.integers(1, 5, n - 1)
        seg = np.repeat(np.arange(n - 1), m)
        u = (np.arange(m.sum()) - np.repeat(np.cumsum(m) - m, m)) / np.repeat(m, m)
        P = np.vstack([c[seg] + u[:, None] * (c[seg + 1] - c[seg]), c])
        vals = np.concatenate([s[seg] + u * (s[seg + 1] - s[seg]), s])
        X = c[rng.integers(0, n, 400)] + rng.normal(size=(400, 3)) * 10.0 ** rng.uniform(-4, -1)
        if k % 2:  # grid-rounded points and queries: exact ties between distinct values
            P, X = np.round(P, 1), np.round(X, 1)
        j, sq, tie = routes._nearest_kernel(P, X, routes.TIE_REL)
        rows = np.flatnonzero(tie)
        real = routes._tie_partners(P, X, rows, j, sq, routes.TIE_REL, vals, True)[1] > 0
        same += int((~real).sum())
        differ += int(real.sum())
        ref = vals[cKDTree(P).query(X)[1]]
        assert np.array_equal(routes.nearest_value_as_tree(P, vals, X), ref), k
    assert same > 100 and differ > 10


def test_tie_partner_lists_the_other_tied_points():
    """routes._tie_partners against a brute-force scan: per tied row, the first point other than
    the nearest within the tie range (the kernel's squared distances), and how many there are;
    on densified loops (midpoints tie two ring points) and grid-rounded ones (ties of more)."""
    from rope_caging.cage import routes

    rng = np.random.default_rng(12)
    pairs = more = 0
    for k in range(60):
        n = int(rng.integers(3, 300))
        t = np.sort(rng.uniform(0, 2 * np.pi, n))
        scale = 10.0 ** rng.uniform(-3, 0)
        P = np.column_stack([np.cos(t), np.sin(t), 0.1 * np.sin(3 * t)]) * scale
        if k % 3 == 0:
            P = np.round(P / scale, 1) * scale
        D = dense(P, scale * 10.0 ** rng.uniform(-2.5, -1))
        j, sq, tie = routes._nearest_kernel(P, D, routes.TIE_REL)
        rows = np.flatnonzero(tie)
        other, count = routes._tie_partners(P, D, rows, j, sq, routes.TIE_REL, sq, False)
        for r, q in enumerate(rows):
            d = D[q] - P
            s2 = (d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]) + d[:, 2] * d[:, 2]
            within = np.flatnonzero(s2 <= sq[q] * (1.0 + routes.TIE_REL) + 1e-300)
            within = within[within != j[q]]
            assert count[r] == len(within) and other[r] == within[0], (k, q)
        pairs += int((count == 1).sum())
        more += int((count > 1).sum())
        nn, tied, partner = routes.nearest_tie_pairs(P, D)
        assert np.array_equal(nn, j) and np.array_equal(tied, rows)
        assert (partner is None) == bool((count > 1).any())
        if partner is not None:
            assert np.array_equal(partner, other)
    assert pairs > 50 and more > 0


def test_a_tie_matters_where_a_side_changes_sign():
    """classify._tie_matters: True exactly where a judged loop's point changes sides (>0, 0, <0)
    between the two binormals; binormals of one sign, a changed row no point uses and a loop
    farther than 2 delta (not judged) do not matter."""
    from rope_caging.cage.classify import _tie_matters

    rng = np.random.default_rng(6)
    D = rng.normal(size=(50, 3))
    B = rng.normal(size=(50, 3))
    q = rng.normal(size=(30, 3))
    j = rng.integers(0, 40, 30)  # rows 40-49 are used by no point
    near = [(j, np.full(30, 0.5))]
    assert not _tie_matters([q], near, D, B, 2.0 * B, 1.0)
    far = B.copy()
    far[40:] *= -1.0
    assert not _tie_matters([q], near, D, B, far, 1.0)
    flip = B.copy()
    flip[j[3]] *= -1.0
    assert _tie_matters([q], near, D, B, flip, 1.0)
    assert not _tie_matters([q], [(j, np.full(30, 2.5))], D, B, flip, 1.0)
    assert _tie_matters([q, q], [(j, np.full(30, 2.5)), near[0]], D, B, flip, 1.0)
    on = B.copy()
    on[j[5]] = 0.0  # the points nearest that row lie in its plane: side 0, not > 0 or < 0
    assert _tie_matters([q], near, D, B, on, 1.0)
    assert not _tie_matters([q], near, D, on, on.copy(), 1.0)
    one = [(np.array([0]), np.array([0.5]))]  # a point below its binormal's plane, then in it
    assert _tie_matters([np.array([[1.0, 0.0, 0.0]])], one, np.zeros((1, 3)),
                        np.array([[-1.0, 0.0, 0.0]]), np.zeros((1, 3)), 1.0)


def test_sweep_directions_one_at_a_time():
    """classify._directions yields the ring's axis, the two tilt grids and the edgewise
    directions in that order, the same with the side's axes given or as a function, which is
    called only once the edgewise directions are reached (a caller stopping in the grids pays
    for no principal axes); every direction a unit vector into the side."""
    import itertools

    from rope_caging.cage import classify

    rng = np.random.default_rng(9)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    u = np.cross(axis, [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    w = np.cross(axis, u)
    axes = np.linalg.qr(rng.normal(size=(3, 3)))[0].T
    calls = []

    def later():
        calls.append(1)
        return axes

    given = list(classify._directions(axis, u, w, axes))
    lazy = classify._directions(axis, u, w, later)
    grid = 1 + len(classify.TILTS_DEG) * classify.AZIMUTHS + \
        len(classify.MORE_TILTS_DEG) * classify.MORE_AZIMUTHS
    head = list(itertools.islice(lazy, grid))
    assert not calls and len(given) > grid
    rest = list(lazy)
    assert calls == [1]
    for (t1, a1, d1), (t2, a2, d2) in zip(given, head + rest, strict=True):
        assert t1 == t2 and (a1 == a2 or (math.isnan(a1) and math.isnan(a2)))
        assert np.array_equal(d1, d2)
    assert np.array_equal(given[0][2], axis) and given[0][:2] == (0.0, 0.0)
    for tilt, az, d in given:
        assert abs(np.linalg.norm(d) - 1.0) < 1e-12 and d @ axis > 0.0
        assert abs(math.degrees(math.acos(min(1.0, d @ axis))) - abs(tilt)) < 1e-6 or math.isnan(az)


def test_radix_order_is_the_stable_argsort():
    """routes._order_down (routes.FAST) against np.argsort(-f, kind="stable"), the same indices
    and dtype: distinct values over 11 decades, few distinct values (ties in index order), zeros
    (-0.0 after the negation), negative values, the largest and the smallest floats, empty."""
    from rope_caging.cage import routes

    rng = np.random.default_rng(10)
    for k in range(200):
        n = int(rng.integers(0, 2000))
        f = rng.uniform(0, 1, n) * 10.0 ** rng.uniform(-8, 3)
        if k % 3 == 0:
            f = np.round(f, 2)
        if k % 5 == 0 and n:
            f[rng.integers(0, n, n // 3)] = 0.0
        if k % 7 == 0:
            f = f - f.mean()
        if k % 11 == 0 and n:
            f[0], f[-1], f[n // 2] = -0.0, 1e308, 5e-324
        ref = np.argsort(-f, kind="stable")
        fast = routes._order_down(f)
        assert np.array_equal(fast, ref) and fast.dtype == ref.dtype, k


def test_level_counts_by_guess_are_searchsorteds():
    """routes._level_crossings with ``guess`` (routes.FAST) returns the searchsorted version's
    arrays exactly, on evenly spaced levels as _reeb makes them, values on levels and infinite
    ones included; _count_below is np.searchsorted also for NaN, -inf, 0 and negatives."""
    from rope_caging.cage import routes

    rng = np.random.default_rng(5)
    for k in range(150):
        n, L = int(rng.integers(1, 1500)), int(rng.integers(1, 100))
        fmax = 10.0 ** rng.uniform(-4, 2)
        levels = fmax * (np.arange(L) + 0.5) / L
        h = rng.uniform(0, fmax, n)
        if k % 3 == 0:
            h[: n // 2] = levels[rng.integers(0, L, n // 2)]
        if k % 7 == 0:
            h[0] = np.inf
        pairs = rng.integers(0, n, (3 * n, 2))
        ref = routes._level_crossings(h, levels, pairs, False)
        fast = routes._level_crossings(h, levels, pairs, True)
        assert all(np.array_equal(x, y, equal_nan=True) for x, y in zip(ref, fast)), k
        scale = L / levels[-1] * (1.0 - 0.5 / L)
        for v in np.concatenate([h[:50], levels, [np.nan, -np.inf, -1.0, 0.0, 2 * fmax]]):
            assert routes._count_below(levels, v, scale, True) == np.searchsorted(levels, v, "right")
            assert routes._count_below(levels, v, scale, False) == np.searchsorted(levels, v, "left")


def test_level_groups_are_uniques_keys_and_inverse(monkeypatch):
    """routes._level_groups (routes.FAST) against np.unique(level * nv + root,
    return_inverse=True) and the stable argsort of the inverse: the same arrays and dtypes, on
    random levels and roots and on every tree geodesic_barrier builds over a bottle's sides."""
    from rope_caging.cage import routes

    kernel = routes._level_groups

    def check(lev_ptr, root, nv):
        lev = np.repeat(np.arange(len(lev_ptr) - 1), np.diff(lev_ptr))
        u, g = np.unique(lev.astype(np.int64) * nv + root, return_inverse=True)
        fast = kernel(lev_ptr, root, nv)
        for x, y in zip(fast, (u, g, np.argsort(g, kind="stable"))):
            assert np.array_equal(x, y) and x.dtype == y.dtype
        return fast

    rng = np.random.default_rng(2)
    for k in range(200):
        L, nv = int(rng.integers(1, 40)), int(rng.integers(1, 500))
        cnt = rng.integers(0, 30, L)
        cnt[rng.random(L) < 0.2] = 0
        lev_ptr = np.concatenate([[0], np.cumsum(cnt)]).astype(np.int64)
        top = nv if k % 2 else max(1, min(nv, int(rng.integers(1, 20))))
        check(lev_ptr, rng.integers(0, top, lev_ptr[-1]).astype(np.int64), nv)
    calls = []

    def both(lev_ptr, root, nv):
        calls.append(len(root))
        return check(lev_ptr, root, nv)

    monkeypatch.setattr(routes, "_level_groups", both)
    _barriers_of_three_bottle_sides(calls)


def test_side_field_takes_vertex_indices_only():
    """The fast Dijkstra reads ``boundary`` as indices without bounds checks: a boolean mask
    (which numpy would index by) is refused by name on either path, not read as indices; an
    empty boundary of any dtype reaches nothing."""
    from rope_caging.cage import routes

    _, _, _, VS, ES, boundary, ring = _bottle_side()
    mask = np.zeros(len(VS), dtype=bool)
    mask[boundary] = True
    for fast in (True, False):
        routes.FAST = fast
        try:
            with pytest.raises(TypeError, match="boundary must be vertex indices"):
                routes.side_field(VS, ES, ring, mask)
            assert np.isinf(routes.side_field(VS, ES, ring, np.array([]))).all()
        finally:
            routes.FAST = True


def _ring_sleeves(mesh):
    """The surface of ``mesh`` and its initial rings (the stretch stage's input)."""
    params = Params()
    surface, _ = prepare_mesh(mesh.vertices, mesh.faces, params)
    field = compute_field(surface, np.array([0.0, 0.0, 1.0]), params["ground_tolerance"])
    sleeves = initial_rings(surface, field.values, critical_points(surface, field),
                            params["num_isovalues"])
    return surface, sleeves


def test_line_search_trial_takes_the_reference_decision():
    """stretch._trial_length against the reference trial (clamp, then _length on the new
    parameters, shorter than L or not), bit for bit: random ropes, steps and step sizes, with L
    far above and below the trial's length and one ulp either side of it (where a quicker sum
    than the ordered one would decide wrongly)."""
    rng = np.random.default_rng(11)
    quick_side = 0
    for n in (3, 4, 7, 64, 389, 1001):
        V = rng.normal(size=(2 * n, 3)) * rng.uniform(1e-3, 10.0)
        edges = np.arange(2 * n, dtype=np.int64).reshape(n, 2)
        se = rng.permutation(n).astype(np.int64)
        cols = [V[edges[se, k], c].copy() for k in (0, 1) for c in range(3)]
        for _ in range(30):
            st = rng.uniform(0.0, 1.0, n)
            st[rng.random(n) < 0.1] = 0.0
            step = rng.normal(size=n) * 10.0 ** rng.uniform(-12, 0)
            active = rng.random(n) < 0.8
            alpha = 0.5 ** rng.integers(0, 40)
            v = np.where(active, st + alpha * step, st)
            t_ref = np.where(v < 0.0, 0.0, np.where(v > 1.0, 1.0, v))
            exact = stretch._length(V, edges, se, t_ref, n)
            for L in (exact * 2.0, exact * 0.5, exact, np.nextafter(exact, np.inf),
                      np.nextafter(exact, -np.inf)):
                tnew = np.full(n, np.nan)
                bufs = [np.full(n, np.nan) for _ in range(4)]
                got = stretch._trial_length(*cols, st, step, active, alpha, tnew, *bufs, n, L)
                want = exact if exact < L else -1.0
                assert np.array_equal(tnew, t_ref)
                assert got == want, (n, L, exact, got)
                quick_side += got < 0 and L < exact * 0.9
    assert quick_side > 0


def test_cyclic_solve_into_buffers_solves_the_system_whatever_they_held():
    """_solve_cyclic_into with work buffers full of garbage from an earlier use: the same bits as
    with zeroed ones, inputs untouched, and the solution of the cyclic tridiagonal system (checked
    against the dense matrix)."""
    rng = np.random.default_rng(2)
    for n in (1, 2, 3, 5, 50, 400):
        a = rng.uniform(1.0, 3.0, n) * 10.0 ** rng.uniform(-1, 1, n)
        b = rng.normal(size=n) * 0.2 * a.min()
        rhs = rng.normal(size=n)
        a0, b0, r0 = a.copy(), b.copy(), rhs.copy()
        clean = [np.zeros(n) for _ in range(5)]
        dirty = [rng.normal(size=n + 7) * 1e30 for _ in range(5)]
        stretch._solve_cyclic_into(a, b, rhs, n, *clean)
        stretch._solve_cyclic_into(a, b, rhs, n, *dirty)
        assert np.array_equal(dirty[0][:n], clean[0])
        assert np.array_equal(stretch._solve_cyclic(a, b, rhs, n), clean[0])
        assert np.array_equal(a, a0) and np.array_equal(b, b0) and np.array_equal(rhs, r0)
        H = np.diag(a)
        if n == 2:
            H[0, 1] = H[1, 0] = b[0] + b[1]
        elif n > 2:
            for i in range(n):
                H[i, (i + 1) % n] = H[(i + 1) % n, i] = b[i]
        np.testing.assert_allclose(H @ clean[0], rhs, rtol=0, atol=1e-9 * np.abs(rhs).max())


def test_fast_newton_gives_the_reference_iterates():
    """_newton_fast against newton_sleeve's reference code on every initial ring of a genus-2
    solid, one call at a time with 2 and with 100 iterations, reusing one workspace that a
    longer sleeve used before: the same parameters to the last bit, the same length, verdict
    and iteration count."""
    surface, sleeves = _ring_sleeves(shapes.genus2(faces_hint=1500))
    V, E = surface.vertices, surface.edges
    gtol = stretch.TOL["newton_gradient"] * surface.mean_edge_length
    W = stretch._workspace(max(len(s.edges) for s in sleeves) + 5)
    W[0][:] = np.nan
    W[1][:] = True
    for s in sleeves:
        se = s.edges.astype(np.int64)
        for max_iter in (2, 100):
            a, b = s.t.astype(float).copy(), s.t.astype(float).copy()
            ra = stretch._newton_fast(V, E, se, a, len(se), gtol, max_iter, W)
            rb = stretch.newton_sleeve(V, E, se, b, len(se), gtol, max_iter, False)
            assert np.array_equal(a, b)
            assert ra == rb
    assert stretch._room(W, 10 ** 4)[0].shape[1] >= 10 ** 4


def test_stretch_with_reused_buffers_gives_the_reference_sleeves(reference):
    """Every initial ring of a genus-2 solid (rings that re-route for many rounds, so the node
    operator's output buffers change hands many times) through stretch_many: the same status,
    sleeves and round and iteration counts as the reference kernel."""
    surface, sleeves = _ring_sleeves(shapes.genus2(faces_hint=3000))
    fast, wf = stretch.stretch_all(surface, sleeves)
    ref, wr = reference(stretch.stretch_all, surface, sleeves)
    assert np.array_equal(wf, wr) and wf[0] > 5 * len(sleeves)  # rounds: the rings did travel
    for (sa, a), (sb, b) in zip(fast, ref):
        assert sa == sb
        assert np.array_equal(a.edges, b.edges) and np.array_equal(a.faces, b.faces)
        assert np.array_equal(a.t, b.t)


# --- the grasp stage (stretch.FAST) ----------------------------------------------------------

def _soft_geometry():
    from rope_caging.grasp import soft_hand as soft
    return soft, soft.SoftGeometry.from_params(Params())


def _sections(rng, geom, n: int, m: int) -> np.ndarray:
    """n random ring sections of m points [hand plane] between and round the fingers, from
    a few millimetres (the fingers close fully) to wider than the hand (blocked at once)."""
    centre = np.array([geom.tau_g + rng.uniform(-0.01, 0.04), rng.uniform(-0.015, 0.015)])
    return centre + rng.normal(size=(n, m, 2)) * rng.uniform(0.001, 0.03)


def test_curl_search_cut_gives_the_plain_scans_curvatures(reference):
    """closing_curls with stretch.FAST (section distances stopped below the clearance, points
    skipped by the arcs' Lipschitz bound, no bisection at the grid's end) returns the plain
    scan's curvatures bit for bit, for one clearance and for two, on random sections round the
    fingers: blocked at once, partly closed and fully closed ones."""
    soft, geom = _soft_geometry()
    rng = np.random.default_rng(3)
    kinds = set()
    for _ in range(150):
        q = _sections(rng, geom, int(rng.integers(1, 6)), int(rng.integers(1, 60)))
        for side in (1.0, -1.0):
            for clear in ((geom.body + geom.cage_clearance,), (geom.finger_radius,),
                          (geom.body + geom.cage_clearance, geom.finger_radius)):
                fast = soft.closing_curls(geom, side, q, clear)
                ref = reference(soft.closing_curls, geom, side, q, clear)
                assert all(np.array_equal(a, b) for a, b in zip(fast, ref))
                for k in ref[0]:
                    kinds.add("open" if k == 0 else "closed" if k == geom.k_max else "between")
    assert kinds == {"open", "closed", "between"}


def test_staged_configurations_are_configures(reference):
    """configure_cage, then configure_loops and configure_grasp on any subset of its
    candidates (stretch.FAST: each stage only where a check still needs it) give configure's
    curvatures, tips, loops and holes bit for bit on that subset; the other candidates keep
    the open tips and no grasp curl, loop or hole."""
    soft, geom = _soft_geometry()
    rng = np.random.default_rng(8)
    for _ in range(40):
        q = _sections(rng, geom, int(rng.integers(1, 12)), int(rng.integers(3, 60)))
        todo = rng.uniform(size=len(q)) < 0.7
        ref = reference(soft.configure, geom, q, todo)
        conf = soft.configure_cage(geom, q, todo)
        assert np.array_equal(conf.k_cage, ref.k_cage) and np.array_equal(conf.tips, ref.tips)
        later = np.flatnonzero(todo & (rng.uniform(size=len(q)) < 0.6))
        soft.configure_loops(geom, conf, later)
        soft.configure_grasp(geom, conf, q, later)
        for i in range(len(q)):
            if i in later:
                assert np.array_equal(conf.k_grasp[i], ref.k_grasp[i])
                assert np.array_equal(conf.loop[i], ref.loop[i])
                assert np.array_equal(conf.hole[i], ref.hole[i])
            else:
                assert not conf.k_grasp[i].any() and len(conf.loop[i]) == len(conf.hole[i]) == 0


def _clustered_triangles(rng, geom, h: float, k: np.ndarray, mode: int):
    """Triangles with their corners on a sphere of 0.2-4 mm round a centre near a cage finger,
    the closing region's inside, a tip's closing path or the mount's side, and their sample
    grid steps (1-6). ``mode`` 0: the centres a little more than the sphere beyond the
    verdict's distance (h + radius + margin), so that some points come within it; 1: farther
    (no collision, several runs at about the same distance); 2: on the tips' paths, within
    the path's sampling slack of the distance at which a ball's centre clears the verdict; 3:
    as 1, with 4-12 triangles on each sphere (their nearest points a fraction of the radius
    apart: a face bound that understated its ball would skip a nearer face)."""
    from rope_caging.grasp.soft_hand import TIP_PATH_POINTS

    verdict = h + geom.body
    L = geom.finger_length
    runs, pts = [], []
    for _ in range(int(rng.integers(1, 5) if mode not in (1, 3) else rng.integers(2, 9))):
        side = (1.0, -1.0)[int(rng.integers(2))]
        kf = k[0] if side > 0 else k[1]
        e, n = geom.frame(side)
        kind = 2 if mode == 2 else int(rng.integers(4))
        t = L if kind == 2 else rng.uniform(0.0, L)
        curl = kf if kind == 0 else rng.uniform(0.0, kf)
        s, c = (np.sin(curl * t) / curl, (1.0 - np.cos(curl * t)) / curl) if curl > 1e-9 else (t, 0.0)
        at = geom.root(side) + s * e + c * n
        if kind == 3:
            at = np.array([rng.uniform(geom.palm_front, geom.root_depth),
                           side * 0.5 * geom.root_spacing])
        radius = rng.uniform(0.0002, 0.004)
        if mode == 2:  # the path's sampling slack, as the kernel allows for it
            slack = 0.25 * L * L * kf / (TIP_PATH_POINTS - 1)
            reach = verdict + radius + rng.uniform(0.0, 1.5) * slack
        else:
            reach = verdict * rng.uniform(*((0.9, 1.3) if mode == 0 else (1.05, 1.6))) + radius
        away = rng.normal(size=3) * np.array([1.0, 1.0, 0.3])
        centre = np.r_[at, 0.0] + reach * away / np.linalg.norm(away)
        for _ in range(int(rng.integers(4, 13)) if mode == 3 else 1):
            u = rng.normal(size=(3, 3))
            runs.append(int(rng.integers(1, 7)))
            pts.append(centre + radius * u / np.linalg.norm(u, axis=1)[:, None])
    return np.array(pts), np.array(runs)


def test_triangle_samples_cover_each_triangle_within_h():
    """soft.triangle_samples at soft.sample_steps: every point of each triangle (random
    barycentric points, and its edges' midpoints) lies within h of one of that triangle's own
    samples, the corners among them."""
    from rope_caging.grasp import soft_hand as soft

    rng = np.random.default_rng(5)
    h = 0.001
    tri = rng.normal(size=(40, 3, 3)) * rng.uniform(0.0002, 0.006, size=(40, 1, 1))
    steps = soft.sample_steps(tri, h)
    pts = soft.triangle_samples(tri, steps)
    count = np.where(steps > 1, 3 + (steps + 1) * (steps + 2) // 2, 3)
    start = np.concatenate([[0], np.cumsum(count)])
    assert len(pts) == start[-1] and steps.max() > 3 and steps.min() == 1
    for f in range(len(tri)):
        own = pts[start[f]:start[f + 1]]
        np.testing.assert_array_equal(own[:3], tri[f])
        w = rng.dirichlet(np.ones(3), size=200)
        probe = np.vstack([w @ tri[f], 0.5 * (tri[f] + np.roll(tri[f], 1, axis=0))])
        gap = np.linalg.norm(probe[:, None] - own[None], axis=2).min(axis=1)
        assert gap.max() <= h * (1 + 1e-9)


def test_face_kernel_gives_the_per_point_scans_clearance_and_verdicts():
    """soft.face_clearance (stretch.FAST: each triangle bounded by the ball round its corners,
    its samples made in the kernel only where that does not settle it, the tip's path screened
    by squared distances) returns the per-point scan of soft.triangle_samples' points: its cage
    clearance and sweep verdict bit for bit (the full scan), and with ``early`` its collision
    verdict, and otherwise its numbers, on triangles round the closing fingers."""
    soft, geom = _soft_geometry()
    rng = np.random.default_rng(21)
    h = soft.SAMPLE_SPACING
    seen = set()
    for trial in range(1500):
        k = rng.uniform(0.0, geom.k_max, size=2)
        tri, steps = _clustered_triangles(rng, geom, h, k, trial % 4)
        local = soft.triangle_samples(tri, steps)
        plain = soft.finger_clearance(geom, k, local, h)
        assert soft.face_clearance(geom, k, tri, steps, h) == plain
        assert soft.finger_clearance(geom, k, local, h, prune=False) == plain
        early = soft.face_clearance(geom, k, tri, steps, h, early=True)
        collides = (plain[0] - h) - geom.body < 0.0
        assert ((early[0] - h) - geom.body < 0.0) == collides
        if not collides:
            assert early == plain
        seen.add((collides, plain[1]))
    assert seen == {(True, True), (False, True), (False, False)}


def _grasp_fields(res):
    """What the grasp stage gives, to compare bit for bit. Rejections: each shape reason's
    count, and the sum of the others (``TILT_FIXABLE``: under stretch.FAST the closing fingers'
    table test runs after the collision tests, so a candidate failing both is counted under
    the collision; which reasons fail is unchanged, and so are the tilts and sections tried)."""
    from rope_caging.grasp.grasps import TILT_FIXABLE

    shape = sorted((k, v) for k, v in res.rejections.items() if k not in TILT_FIXABLE)
    fixable = sum(v for k, v in res.rejections.items() if k in TILT_FIXABLE)
    out = [shape, fixable, res.rejected]
    for g in res.grasps:
        out.append((g.ring_id, g.score, g.position.tobytes(), g.fingertips.tobytes(),
                    g.rotation.tobytes(), g.orientation.tobytes(), sorted(g.margins.items()),
                    g.stroke, g.tilt, g.family_member, g.section_offset, g.ring_linking))
    return out


@pytest.mark.parametrize("make,changes", [
    (lambda: shapes.genus2(faces_hint=2000), {}),
    (lambda: shapes.mug(faces_hint=2000), {}),
    # no grasp: the handles' families, the tilts and the handle sections are all tried
    (lambda: shapes.torus(faces_hint=1200), {}),
    (lambda: shapes.genus2(faces_hint=2000), {"gripper.soft.finger_length": 0.04}),
    # no support: the deferred stage computes the grasp curls and no table margin
    (lambda: shapes.mug(faces_hint=2000), {"support_plane": "none"}),
], ids=["genus2", "mug", "torus", "genus2-short-fingers", "mug-no-support"])
def test_grasp_stage_gives_the_same_grasps_bit_for_bit(make, changes, reference, monkeypatch):
    """The grasp stage of a plan (what the pipeline hands it: rings, families, surface) with
    stretch.FAST on and off: the same grasps (every pose, tip, margin, stroke and score, bit for
    bit), in the same order, and the same rejection counts (``_grasp_fields``)."""
    from rope_caging.grasp import grasps as G

    calls = []
    real = G.plan_grasps

    def record(*args, **kw):
        calls.append((args, kw))
        return real(*args, **kw)

    monkeypatch.setattr(G, "plan_grasps", record)
    mesh = make()
    plan_mesh(mesh.vertices, mesh.faces, Params().replace(**changes) if changes else Params())
    monkeypatch.setattr(G, "plan_grasps", real)
    assert len(calls) == 1
    args, kw = calls[0]
    fast = real(*args, **kw)
    ref = reference(real, *args, **kw)
    assert _grasp_fields(fast) == _grasp_fields(ref)
    assert fast.rejected


def _surface_equal(a, b) -> list[str]:
    """The fields of two Surfaces that are not the same to the last bit."""
    from dataclasses import fields
    return [f.name for f in fields(a) if not np.array_equal(getattr(a, f.name), getattr(b, f.name))]


def _outcome(fn, *args):
    """(surface or None, the MeshError's message or None)."""
    from rope_caging.model.errors import MeshError
    try:
        return fn(*args), None
    except MeshError as e:
        return None, str(e)


def test_build_surface_kernels_are_the_reference_bit_for_bit():
    """build_surface's kernels (edges, fans, geometry; prepare runs them under stretch.FAST)
    return every array of the numpy reference to the last bit, on closed meshes of genus 0-3 in
    shuffled vertex and face orders and with a flat (collinear) face, and refuse defective meshes
    with the reference's message."""
    from rope_caging.mesh.surface import build_surface

    def reference(fn, V, F):
        return fn(V, F, False)
    rng = np.random.default_rng(7)
    meshes = [shapes.bottle(faces_hint=1500), shapes.mug(faces_hint=2000),
              shapes.genus2(faces_hint=2000), shapes.genus3(faces_hint=2500), shapes.sphere(faces_hint=320)]
    for m in meshes:
        V = np.asarray(m.vertices, float) * rng.uniform(0.5, 2.0)
        F = np.asarray(m.faces, np.int64)
        perm = rng.permutation(len(V))  # vertex ids and face order shuffled, corners rotated
        F = np.argsort(perm)[F][rng.permutation(len(F))]
        F = np.roll(F, 1, axis=1)
        V = V[perm]
        a, b = build_surface(V, F), reference(build_surface, V, F)
        assert not _surface_equal(a, b)
        assert len(a.edges) == len(F) * 3 // 2
    # a flat face: one vertex moved onto the segment of two others of its face
    m = shapes.sphere(faces_hint=320)
    V = np.asarray(m.vertices, float).copy()
    F = np.asarray(m.faces, np.int64)
    V[F[0, 2]] = 0.5 * (V[F[0, 0]] + V[F[0, 1]])
    a, b = build_surface(V, F), reference(build_surface, V, F)
    assert a.face_areas[0] == 0.0 and not _surface_equal(a, b)

    F = np.asarray(m.faces, np.int64)
    V = np.asarray(m.vertices, float)
    flipped = F.copy()
    flipped[3] = flipped[3, ::-1]
    n = len(V)
    # two spheres sharing one vertex: each edge twice, once each way, but a vertex of two fans
    pinched_V = np.vstack([V, V + 2 * (V[0] - V.mean(axis=0))])
    G = F + n
    G[G == n] = 0  # the second sphere's vertex 0 is the first's (its own copy left unused)
    cases = {
        "open": (V, F[1:]),
        "non-manifold edge": (np.vstack([V, [[9.0, 9.0, 9.0]]]),
                              np.vstack([F, [[F[0, 0], F[0, 1], n]]])),
        "misoriented": (V, flipped),
        "several fans": (pinched_V, np.vstack([F, G])),
    }
    for name, (V_, F_) in cases.items():
        got, want = _outcome(build_surface, V_, F_), _outcome(reference, build_surface, V_, F_)
        assert got[0] is None and want[0] is None, name
        assert got[1] == want[1], name
    assert "several fans" in _outcome(build_surface, *cases["several fans"])[1]
    assert "1 non-manifold edges" in _outcome(build_surface, *cases["non-manifold edge"])[1]
    assert "not consistently oriented" in _outcome(build_surface, *cases["misoriented"])[1]


def _prepared(V, F, params):
    """(surface fields, MeshInfo) of prepare_mesh, or the MeshError's message."""
    from dataclasses import astuple, fields

    from rope_caging.model.errors import MeshError
    try:
        surf, info = prepare_mesh(V, F, params)
    except MeshError as e:
        return str(e)
    return [getattr(surf, f.name) for f in fields(surf)], astuple(info)


def _same(a, b) -> bool:
    if isinstance(a, str) or isinstance(b, str):
        return a == b
    return all(np.array_equal(x, y) for x, y in zip(a[0], b[0])) and a[1] == b[1]


def test_prepare_edge_table_paths_are_the_reference(reference):
    """prepare_mesh with stretch.FAST (the edge table's checks, the fans counted by walking their
    cycles, the components by union-find) gives the same surface and report, or the same error,
    as the sorting reference: on meshes with welded seams, flipped faces, holes, doubled
    faces, a non-manifold edge, several components and a pinch, with and without a budget."""
    rng = np.random.default_rng(3)
    s = shapes.sphere(faces_hint=1280)
    V, F = np.asarray(s.vertices, float), np.asarray(s.faces, np.int64)
    n = len(V)
    far = V * 0.5 + [0.3, 0.0, 0.0]
    top, bottom = int(np.argmax(V[:, 2])), int(np.argmin(V[:, 2]))
    touching = V * 0.5 + (V[top] - 0.5 * V[bottom])  # a half-size sphere on the top vertex
    G = F + n
    G[G == bottom + n] = top  # sharing that vertex: a pinch
    perm = rng.permutation(2 * n)
    seam = np.vstack([V, V[:50]])  # vertices split at a "texture seam"
    F_seam = F.copy()
    F_seam[F_seam < 50] += n * (rng.random(np.sum(F_seam < 50)) < 0.5)
    cases = {
        "sphere": (V, F, {}),
        "seam": (seam, F_seam, {}),
        "flipped": (V, np.vstack([F[300:], F[:300, ::-1]]), {}),
        "holes, filled": (V, F[rng.permutation(len(F))[:-3]], {"fill_holes": True}),
        "holes, no filling": (V, F[3:], {"fill_holes": False}),
        "doubled": (V, np.vstack([F, F[:10]]), {}),
        "non-manifold edge": (np.vstack([V, [[0.3, 0.3, 0.3]]]), np.vstack([F, [[F[0, 0], F[0, 1], n]]]), {}),
        "two components": (np.vstack([V, far]), np.vstack([F, F + n]), {}),
        "two components, shuffled": (np.vstack([V, far])[perm], np.argsort(perm)[np.vstack([F, F + n])], {}),
        "two components, refused": (np.vstack([V, far]), np.vstack([F, F + n]), {"component": "error"}),
        "pinched": (np.vstack([V, touching]), np.vstack([F, G]), {}),
        "pinched, refused": (np.vstack([V, touching]), np.vstack([F, G]), {"component": "error"}),
        "torus": (np.asarray(shapes.torus(faces_hint=1500).vertices), np.asarray(shapes.torus(faces_hint=1500).faces), {}),
    }
    for name, (V_, F_, extra) in cases.items():
        for budget in (0, 600):
            params = Params({"max_faces": budget, **extra})
            fast = _prepared(V_, F_, params)
            ref = reference(_prepared, V_, F_, params)
            assert _same(fast, ref), (name, budget, fast if isinstance(fast, str) else "", ref if isinstance(ref, str) else "")
    # the cases reach the paths they are named after
    assert "shared by more than two" in _prepared(*cases["non-manifold edge"][:2], Params())
    assert "touching at single vertices" in _prepared(*cases["pinched, refused"][:2], Params({"component": "error"}))
    assert "connected components" in _prepared(*cases["two components, refused"][:2], Params({"component": "error"}))
    assert _prepared(*cases["pinched"][:2], Params())[1][-1].get("split_vertices") == 1
    def report(name):
        return _prepared(cases[name][0], cases[name][1], Params(cases[name][2]))[1][-1]
    assert report("seam")["welded_vertices"] == 50
    assert report("flipped")["reoriented_faces"] == 300
    assert report("holes, filled")["filled_faces"] > 0
    assert "boundary edges" in _prepared(*cases["holes, no filling"][:2], Params())
    assert report("doubled")["duplicate_faces"] == 10
    assert report("two components")["dropped_components"] == 1
    assert report("pinched")["split_vertices"] == 1
    # and the helpers themselves, on the raw faces
    from rope_caging.mesh import prepare as pm
    for name in ("sphere", "two components", "two components, shuffled", "pinched", "torus",
                 "doubled"):
        V_, F_ = cases[name][0], np.asarray(cases[name][1], np.int64)
        nv = len(V_)
        for fn in (pm.face_components, pm._euler):
            a, b = fn(F_, nv), reference(fn, F_, nv)
            assert all(np.array_equal(x, y) for x, y in zip(a, b)) if isinstance(a, tuple) else a == b
        if name != "doubled":  # (closed and wound consistently: _fan_count's precondition)
            assert pm._fan_count(F_, nv) == reference(pm._fan_count, F_, nv)
    pinched = np.vstack([F, G])
    assert pm._fan_count(pinched, 2 * n) == np.count_nonzero(np.bincount(pinched.ravel())) + 1


def test_compiled_polygon_test_is_the_crossing_number_test():
    """soft.all_inside (stretch.FAST) against soft.inside_polygon(...).all(): the same verdict
    on random and star-shaped polygons, with horizontal edges and points level with vertices,
    and the expected one inside and outside a square."""
    from rope_caging.grasp import soft_hand as soft

    rng = np.random.default_rng(17)
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    assert soft.all_inside(np.array([[0.5, 0.5], [0.1, 0.9]]), square)
    assert not soft.all_inside(np.array([[0.5, 0.5], [1.5, 0.5]]), square)
    seen = set()
    for trial in range(3000):
        k = int(rng.integers(3, 40))
        if trial % 2:
            ang = np.sort(rng.uniform(0, 2 * np.pi, k))
            poly = rng.uniform(0.3, 1.0, (k, 1)) * np.column_stack([np.cos(ang), np.sin(ang)])
        else:
            poly = rng.normal(size=(k, 2))
        poly = np.round(poly, int(rng.integers(1, 4)))  # level edges and shared y values
        q = rng.normal(scale=0.4, size=(int(rng.integers(1, 12)), 2))
        if trial % 3 == 0:
            q = np.vstack([q, poly[rng.integers(k, size=2)] + [0.01, 0.0]])
        if trial % 5 == 0:
            q = q[:1] * 0.05
        want = bool(soft.inside_polygon(q, poly).all())
        assert soft.all_inside(q, poly) == want, trial
        seen.add(want)
    assert seen == {True, False}
