"""perception.implicit: the grid Poisson solve, the marching-cubes table and the surfaces it makes,
checked with code of the tests' own (a Laplacian by padding, fan cycles, analytic shapes)."""
from __future__ import annotations

import numpy as np
import pytest

from rope_caging.mesh.prepare import face_components, largest_component
from rope_caging.model.errors import InputError
from rope_caging.perception import implicit as I


def largest(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return largest_component(v, f, face_components(f, len(v))[1])


def neg_laplacian(x: np.ndarray) -> np.ndarray:
    """-laplace x with 7 points and mirrored ghost nodes (zero flux through the box)."""
    p = np.pad(x, 1, mode="edge")
    out = 6.0 * x
    for axis in range(3):
        for shift in (-1, 1):
            out -= np.roll(p, shift, axis=axis)[1:-1, 1:-1, 1:-1]
    return out


def edge_and_vertex_manifold(faces: np.ndarray) -> tuple[bool, bool]:
    """(every edge in exactly two faces, once each way; every vertex's faces one fan cycle)."""
    he = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    keys = {tuple(e) for e in he.tolist()}
    closed = len(keys) == len(he) and all((b, a) in keys for a, b in keys)
    nxt: dict[int, dict[int, int]] = {}
    for a, b, c in faces.tolist():
        for v, p, q in ((a, b, c), (b, c, a), (c, a, b)):
            nxt.setdefault(v, {})[p] = q
    fans = True
    for v, ring in nxt.items():
        start = next(iter(ring))
        e, n = start, 0
        while True:
            e = ring.get(e)
            n += 1
            if e is None or e == start or n > len(ring):
                break
        fans &= e == start and n == len(ring)
    return closed, fans


def volume(v: np.ndarray, f: np.ndarray) -> float:
    t = v[f]
    return float(np.einsum("ij,ij->", t[:, 0], np.cross(t[:, 1], t[:, 2]))) / 6.0


def euler(v: np.ndarray, f: np.ndarray) -> int:
    edges = np.unique(np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), 1),
                      axis=0)
    return len(np.unique(f)) - len(edges) + len(f)


def test_the_neumann_solve_satisfies_the_discrete_equation():
    rng = np.random.default_rng(3)
    rhs = rng.normal(size=(7, 9, 6))
    rhs -= rhs.mean()
    x = I.solve_neumann(rhs)
    assert np.allclose(neg_laplacian(x), rhs, atol=1e-10)
    assert abs(x.mean()) < 1e-12


@pytest.mark.parametrize("case", range(256))
def test_every_cube_case_gives_a_closed_consistently_wound_surface(case):
    # the cube's corners at the centre of a 4^3 grid of outside nodes, inside corners enclosed;
    # magnitudes drawn at random, so that ambiguous faces' saddles fall on either side
    rng = np.random.default_rng(case)
    for _ in range(6):
        values = np.ones((4, 4, 4))
        for c in range(8):
            m = rng.uniform(0.1, 1.0)
            values[1 + (c & 1), 1 + (c >> 1 & 1), 1 + (c >> 2 & 1)] = -m if case >> c & 1 else m
        v, f = I.level_surface(values, np.zeros(3), 1.0, 0.0)
        if case == 0:
            assert len(f) == 0
            return
        closed, fans = edge_and_vertex_manifold(f)
        assert closed and fans
        assert volume(v, f) > 0  # wound with normals towards larger values: the inside enclosed
        # each vertex on a grid edge (two coordinates whole numbers) where the values change sign
        whole = np.isclose(v, np.round(v))
        assert np.all(whole.sum(axis=1) >= 2)
        ijk = np.floor(v + 1e-12).astype(int)
        axis = np.argmin(whole, axis=1)
        lo = values[ijk[:, 0], ijk[:, 1], ijk[:, 2]]
        hi_idx = ijk.copy()
        hi_idx[np.arange(len(v)), axis] += 1
        hi = values[hi_idx[:, 0], hi_idx[:, 1], hi_idx[:, 2]]
        assert np.all(lo * hi < 0)


def test_an_ambiguous_face_follows_its_saddle():
    # two inside corners across a face's diagonal: joined when the bilinear saddle is inside
    for join in (False, True):
        values = np.ones((4, 4, 3))
        a = 0.2 if join else 1.0  # outside corners: small when the insides should join
        values[1, 1, 1], values[2, 2, 1] = -1.0, -1.0
        values[1, 2, 1], values[2, 1, 1] = a, a
        v, f = I.level_surface(values, np.zeros(3), 1.0, 0.0)
        pieces = face_components(f, len(v))[0]
        assert pieces == (1 if join else 2)  # one piece when joined, two otherwise


def test_random_fields_give_closed_manifold_level_sets():
    rng = np.random.default_rng(11)
    for _ in range(10):
        x = rng.normal(size=(9, 8, 10))
        x[[0, -1]] = x[:, [0, -1]] = x[:, :, [0, -1]] = 1.0
        v, f = I.level_surface(x, np.zeros(3), 1.0, 0.0)
        closed, fans = edge_and_vertex_manifold(f)
        assert closed and fans and volume(v, f) > 0
        t = v[f]
        assert np.all(t.max(axis=1) - t.min(axis=1) <= 1.0 + 1e-12)  # each inside one cube


def test_a_distance_field_gives_its_sphere():
    g = np.mgrid[0:41, 0:41, 0:41].transpose(1, 2, 3, 0) * 0.05 - 1.0
    r = np.linalg.norm(g, axis=-1)
    v, f = I.level_surface(r, np.array([-1.0, -1.0, -1.0]), 0.05, 0.7)
    assert euler(v, f) == 2
    assert np.allclose(np.linalg.norm(v, axis=1), 0.7, atol=0.05 ** 2)
    assert volume(v, f) == pytest.approx(4 / 3 * np.pi * 0.7 ** 3, rel=0.01)


def sphere_points(n: int, radius: float, centre=(0.0, 0.0, 0.0), seed: int = 0):
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    return np.asarray(centre) + radius * d, d


def torus_points(n: int, big: float, small: float, seed: int = 0):
    rng = np.random.default_rng(seed)
    u, w = rng.uniform(0, 2 * np.pi, (2, n))
    c = np.stack([np.cos(u), np.sin(u), np.zeros(n)], 1)
    nrm = np.cos(w)[:, None] * c + np.sin(w)[:, None] * np.array([0.0, 0.0, 1.0])
    return big * c + small * nrm, nrm


def test_oriented_sphere_points_give_the_sphere():
    p, n = sphere_points(6000, 0.05, (0.3, -0.2, 0.1))
    cell = 0.004
    values, origin = I.indicator(p, n, cell)
    # negative inside, positive outside (checked at the centre and well outside)
    centre = np.round((np.array([0.3, -0.2, 0.1]) - origin) / cell).astype(int)
    assert values[tuple(centre)] < 0 and values[0, 0, 0] > 0
    v, f = largest(*I.level_surface(values, origin, cell, 0.0))
    assert euler(v, f) == 2 and all(edge_and_vertex_manifold(f))
    radius = np.linalg.norm(v - [0.3, -0.2, 0.1], axis=1)
    assert abs(np.median(radius) - 0.05) < 0.15 * cell  # the level follows the points
    assert np.max(np.abs(radius - 0.05)) < 0.5 * cell


def test_a_thin_tube_keeps_its_radius_and_the_torus_its_hole():
    # a tube of 1.5 cells' radius: one global level would shrink it (the sides' jumps overlap)
    cell = 0.002
    p, n = torus_points(20000, 0.03, 1.5 * cell)
    values, origin = I.indicator(p, n, cell)
    v, f = largest(*I.level_surface(values, origin, cell, 0.0))
    assert euler(v, f) == 0 and all(edge_and_vertex_manifold(f))
    ring = np.linalg.norm(v[:, :2], axis=1)
    tube = np.hypot(ring - 0.03, v[:, 2])
    assert abs(np.median(tube) - 1.5 * cell) < 0.25 * cell


def test_two_sides_of_a_thin_wall_do_not_count_each_other():
    # two parallel sheets 1.5 cells apart, facing away from each other, one five times denser
    rng = np.random.default_rng(5)
    cell = 1.0
    dense = np.column_stack([rng.uniform(0, 20, (5000, 2)), np.zeros(5000)])
    sparse = np.column_stack([rng.uniform(0, 20, (1000, 2)), np.full(1000, 1.5)])
    p = np.vstack([dense, sparse])
    n = np.vstack([np.tile([0.0, 0.0, -1.0], (5000, 1)), np.tile([0.0, 0.0, 1.0], (1000, 1))])
    area = I.point_area(p, n, 1.5 * cell)
    inner = (p[:, 0] > 3) & (p[:, 0] < 17) & (p[:, 1] > 3) & (p[:, 1] < 17)
    a_dense = np.median(area[:5000][inner[:5000]])
    a_sparse = np.median(area[5000:][inner[5000:]])
    assert a_sparse / a_dense == pytest.approx(5.0, rel=0.2)  # area per point: 1 / density


def test_the_interpolation_matrix_interpolates_linear_functions_exactly():
    rng = np.random.default_rng(2)
    origin, cell, shape = np.array([0.1, -0.3, 0.2]), 0.05, (6, 7, 5)
    ijk = np.stack(np.meshgrid(*[np.arange(m) for m in shape], indexing="ij"), -1)
    nodes = origin + cell * ijk.reshape(-1, 3)
    coef = np.array([0.7, -1.3, 2.1])
    q = origin + cell * rng.uniform(0, np.array(shape) - 1, (200, 3))
    S = I.interpolation(q, origin, cell, shape)
    assert np.allclose(S @ (nodes @ coef + 0.4), q @ coef + 0.4)
    assert np.allclose(np.asarray(S.sum(axis=1)).ravel(), 1.0)


def test_a_grid_too_large_is_coarsened_or_refused():
    p, n = sphere_points(500, 0.5)
    cell = I.fitting_cell(p, 0.001, max_nodes=100 ** 3)
    assert np.prod(I.grid_shape(p, cell)[1]) <= 100 ** 3
    assert np.prod(I.grid_shape(p, cell / 1.02)[1]) > 100 ** 3 * 0.9  # not needlessly coarse
    with pytest.raises(InputError, match="perception.resolution"):
        I.indicator(p, n, 0.001)


def test_a_radius_holding_many_points_gives_the_same_areas_from_a_subset(monkeypatch):
    rng = np.random.default_rng(8)
    p = np.column_stack([rng.uniform(0, 1, (6000, 2)), np.zeros(6000)])
    n = np.tile([0.0, 0.0, 1.0], (6000, 1))
    inner = np.all((p[:, :2] > 0.15) & (p[:, :2] < 0.85), axis=1)
    # the exact density by brute force (code of the test's own), about 600 points in the radius
    r = 0.18
    d2 = ((p[inner][:, None, :2] - p[None, :, :2]) ** 2).sum(-1)
    exact = np.pi * r ** 2 / 3.0 / (np.where(d2 < r * r, (1 - d2 / r ** 2) ** 2, 0.0).sum(1))
    sub = I.point_area(p, n, r)[inner]  # a weighted random subset: about 128 pairs a point
    assert abs(np.median(sub / exact) - 1) < 0.05  # no bias
    assert np.median(np.abs(sub / exact - 1)) < 0.15  # the subset's sampling noise
    assert np.median(exact) == pytest.approx(1.0 / 6000, rel=0.05)  # area per point
    monkeypatch.setattr(I, "AREA_NEIGHBOURS", 10 ** 6)  # every pair
    assert np.allclose(I.point_area(p, n, r)[inner], exact, rtol=1e-9)


def test_the_points_areas_are_their_numpy_definition():
    """point_area's compiled pair sums against the gathered numpy formula (rounding apart)."""
    from scipy.spatial import cKDTree

    p, n = torus_points(6000, 0.05, 0.012, seed=3)
    r = 0.004
    pairs = cKDTree(p).query_pairs(r, output_type="ndarray")
    i, j = np.concatenate([pairs[:, 0], pairs[:, 1]]), np.concatenate([pairs[:, 1], pairs[:, 0]])
    d2 = np.sum((p[i] - p[j]) ** 2, axis=1)
    k = (1.0 - d2 / r ** 2) ** 2 * np.maximum(np.sum(n[i] * n[j], axis=1), 0.0) ** 2
    want = np.pi * r ** 2 / 3.0 / (1.0 + np.bincount(i, k, len(p)))
    assert np.allclose(I.point_area(p, n, r), want, rtol=1e-13, atol=0)
