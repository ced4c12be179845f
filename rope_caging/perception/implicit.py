"""Oriented points -> closed surface on a regular grid: Poisson's indicator and its level set.

The indicator chi solves laplace(chi) = div(V) on the nodes of a grid of cubic cells (Kazhdan,
Bolitho and Hoppe's Poisson reconstruction, on a regular grid rather than an octree). V is the
points' normals, each weighted by the area its point stands for, splatted trilinearly onto the
cell faces between nodes: on that staggered grid the divergence and the 7-point Laplacian fit
each other. With zero flux through the grid's box, the 7-point Laplacian is diagonal in the
type-II cosine transform, so the solve is two transforms and a division, exact to rounding.

The surface is where chi equals the mean of chi over the points near by (a Gaussian of
``LEVEL_SIGMA`` cells): with one global level, as the octree method takes, noisy scans lose thin
parts (the scanned cup its handle, at 1 and 2 mm noise); a level that follows the points keeps
them, as the screened method's pull towards the points does, at the cost of one blur. It is
extracted by marching cubes with a case table built from its rule (:func:`_cube_table`), a
closed 2-manifold where it stays inside the grid. Lengths are in metres, grid quantities in
cells.
"""
from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from ..mesh.prepare import unique_inverse
from ..model.errors import InputError

PAD = 8  # grid cells beyond the points' box on every side
AREA_RADIUS = 1.5  # [cells] the reach of the density that sets a point's area
AREA_NEIGHBOURS = 128  # pairs a point at most, beyond that a weighted random subset
LEVEL_SIGMA = 3.0  # [cells] the reach of the points' mean that sets the level
MAX_NODES = 2 ** 23  # grid nodes at most, by default (67 MB a value array; 203^3)


def fitting_cell(points: np.ndarray, cell: float, pad: int = PAD,
                 max_nodes: int = MAX_NODES) -> float:
    """``cell`` [m], or the smallest coarser cell whose grid has at most ``max_nodes`` nodes."""
    ext = np.ptp(np.asarray(points, np.float64), axis=0)
    while np.prod(np.array(grid_shape(points, cell, pad)[1], np.float64)) > max_nodes:
        # the cube root of the excess, a little more: one or two rounds
        nodes = np.prod(ext / cell + 2 * pad + 2)
        cell *= max(1.01, 1.01 * (nodes / max_nodes) ** (1.0 / 3.0))
    return float(cell)


def grid_shape(points: np.ndarray, cell: float, pad: int = PAD
               ) -> tuple[np.ndarray, tuple[int, int, int]]:
    """(origin [m], node counts) of the grid of ``cell`` [m] reaching ``pad`` cells beyond the
    points' box, each count raised to the next with no prime factor above 5 (a few more cells
    of padding on the high side): the cosine transforms of solve_neumann on 103 nodes took 2.5 x
    as long as on 108."""
    from scipy.fft import next_fast_len  # noqa: PLC0415

    lo = points.min(axis=0) - pad * cell
    n = np.ceil((points.max(axis=0) + pad * cell - lo) / cell).astype(np.int64) + 1
    return lo, tuple(int(next_fast_len(int(k), real=True)) for k in n)


def interpolation(points: np.ndarray, origin: np.ndarray, cell: float,
                  shape: tuple[int, int, int]) -> Any:
    """The sparse (points, nodes) matrix of trilinear interpolation on the grid's nodes
    ``origin + cell * (i, j, k)`` (flattened in C order); its transpose splats. Points outside
    the grid take the nearest cell's weights, extrapolated."""
    from scipy.sparse import csr_matrix  # noqa: PLC0415

    g = (np.asarray(points, np.float64) - origin) / cell
    i0 = np.minimum(np.maximum(np.floor(g).astype(np.int64), 0), np.array(shape) - 2)
    f = g - i0
    sy, sz = shape[1] * shape[2], shape[2]
    base = i0[:, 0] * sy + i0[:, 1] * sz + i0[:, 2]
    cols, vals = np.empty((len(g), 8), np.int64), np.empty((len(g), 8))
    for c in range(8):
        cx, cy, cz = c & 1, c >> 1 & 1, c >> 2 & 1
        cols[:, c] = base + cx * sy + cy * sz + cz
        vals[:, c] = ((f[:, 0] if cx else 1.0 - f[:, 0]) * (f[:, 1] if cy else 1.0 - f[:, 1])
                      * (f[:, 2] if cz else 1.0 - f[:, 2]))
    return csr_matrix((vals.ravel(), cols.ravel(), np.arange(0, 8 * len(g) + 1, 8)),
                      shape=(len(g), int(np.prod(shape))))


def point_area(points: np.ndarray, normals: np.ndarray, radius: float) -> np.ndarray:
    """Surface area [m^2] each point stands for: the inverse of the density of the points within
    ``radius`` [m] that face its way, sum_j K(|p_i - p_j|) max(0, n_i . n_j)^2 with
    K(d) = (1 - d^2 / r^2)^2 over the kernel's integral on a plane (pi r^2 / 3). Counting only
    points that face the same way keeps the two sides of a wall thinner than the radius apart
    (the sparser side, an inner wall seen at a grazing angle, would get too small an area and
    too small a jump of chi); a kernel of the distances, not of grid positions, gives the same
    area wherever the surface lies between the grid's nodes."""
    from scipy.spatial import cKDTree  # noqa: PLC0415

    p = np.asarray(points, np.float64)
    n = len(p)
    tree = cKDTree(p)
    # where the radius holds many points (a coarse cell over a dense cloud), the others are a
    # random subset weighted up: an unbiased density with about AREA_NEIGHBOURS pairs a point
    probe = p[np.random.default_rng(0).choice(n, min(n, 200), replace=False)]
    held = float(np.mean(tree.query_ball_point(probe, radius, return_length=True)))
    if held <= 2 * AREA_NEIGHBOURS:
        pairs = tree.query_pairs(radius, output_type="ndarray")
        i, j = np.concatenate([pairs[:, 0], pairs[:, 1]]), np.concatenate([pairs[:, 1],
                                                                             pairs[:, 0]])
        scale = 1.0
    else:
        m = max(1, int(n * AREA_NEIGHBOURS / held))
        ref = np.sort(np.random.default_rng(1).choice(n, m, replace=False))
        near = tree.sparse_distance_matrix(cKDTree(p[ref]), radius, output_type="ndarray")
        i, j = near["i"], ref[near["j"]]
        keep = i != j
        i, j = i[keep], j[keep]
        scale = (n - 1) / m
    dens = 1.0 + scale * _pair_density(np.ascontiguousarray(p),
                                       np.ascontiguousarray(normals, np.float64),
                                       i.astype(np.int64), j.astype(np.int64), radius ** 2)
    return np.pi * radius ** 2 / 3.0 / dens


@njit(cache=True)
def _pair_density(p: np.ndarray, normals: np.ndarray, i: np.ndarray, j: np.ndarray,
                  r2: float) -> np.ndarray:
    """sum over the pairs t of K(|p_i - p_j|) max(0, n_i . n_j)^2 into i[t] (point_area's
    density without its 1 +), in the pairs' order as np.bincount sums, without the four
    gathered (pairs, 3) copies of the numpy formula. The dot products add the coordinates in
    order; numpy's einsum (SIMD) added x0 y0 + x2 y2 first: the two differ by rounding."""
    out = np.zeros(len(p))
    for t in range(len(i)):
        a, b = i[t], j[t]
        d0, d1, d2 = p[a, 0] - p[b, 0], p[a, 1] - p[b, 1], p[a, 2] - p[b, 2]
        dd = d0 * d0 + d1 * d1 + d2 * d2
        c = normals[a, 0] * normals[b, 0] + normals[a, 1] * normals[b, 1] \
            + normals[a, 2] * normals[b, 2]
        c = max(c, 0.0)
        q = 1.0 - dd / r2
        out[a] += q * q * (c * c)
    return out


def neumann_eigenvalues(shape: tuple[int, int, int]) -> np.ndarray:
    """The eigenvalues of minus the 7-point Laplacian (cell 1) with zero flux through the box,
    indexed like the type-II cosine transform's coefficients."""
    lam = np.zeros(shape)
    for axis, m in enumerate(shape):
        e = 2.0 - 2.0 * np.cos(np.pi * np.arange(m) / m)
        lam = lam + e.reshape([m if a == axis else 1 for a in range(3)])
    return lam


def solve_neumann(rhs: np.ndarray) -> np.ndarray:
    """x with -laplace(x) = rhs (7 points, cell 1, zero flux through the box) and mean 0;
    ``rhs`` must sum to zero (the constant is the Laplacian's null space)."""
    from scipy import fft  # noqa: PLC0415

    r = fft.dctn(rhs, type=2, workers=1)
    lam = neumann_eigenvalues(rhs.shape)
    lam[0, 0, 0] = 1.0
    r /= lam
    r[0, 0, 0] = 0.0
    return fft.idctn(r, type=2, workers=1)


def indicator(points: np.ndarray, normals: np.ndarray, cell: float, pad: int = PAD,
              sigma: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Poisson's indicator of the solid bounded by oriented ``points`` [m] (unit normals
    pointing out) on the grid of ``cell`` [m] reaching ``pad`` cells beyond them, minus its
    level: (values, origin) with the nodes at ``origin + cell * (i, j, k)``, negative inside.
    The level is the area-weighted mean of chi at the points within a Gaussian of ``sigma``
    cells (default LEVEL_SIGMA; tending to the global mean where no point is near). InputError
    if the grid would exceed ``MAX_NODES`` (:func:`fitting_cell` finds a cell that fits)."""
    from scipy.ndimage import gaussian_filter  # noqa: PLC0415

    p = np.asarray(points, np.float64)
    n = np.asarray(normals, np.float64)
    origin, shape = grid_shape(p, cell, pad)
    if np.prod(np.array(shape, np.float64)) > MAX_NODES:
        raise InputError(f"the reconstruction grid would have {shape[0]} x {shape[1]} x "
                         f"{shape[2]} nodes (cells of {1000 * cell:.2f} mm over an object of "
                         f"{np.round(1000 * np.ptp(p, axis=0)).astype(int).tolist()} mm), more "
                         f"than {MAX_NODES}: set a larger perception.resolution")
    S = interpolation(p, origin, cell, shape)
    area = point_area(p, n, AREA_RADIUS * cell) / cell ** 2  # [cells^2]
    div = np.zeros(shape)
    for axis in range(3):
        # V's axis component on the faces between nodes i and i + 1 along the axis
        half = np.zeros(3)
        half[axis] = 0.5 * cell
        fshape = tuple(m - 1 if a == axis else m for a, m in enumerate(shape))
        flux = (interpolation(p, origin + half, cell, fshape).T @ (area * n[:, axis])
                ).reshape(fshape)
        lead = tuple(slice(1, None) if a == axis else slice(None) for a in range(3))
        trail = tuple(slice(None, -1) if a == axis else slice(None) for a in range(3))
        div[trail] += flux  # node i: what leaves through face i + 1/2
        div[lead] -= flux  # node i + 1: what enters through it
    chi = solve_neumann(-div)  # laplace(chi) = div(V): -laplace(chi) = -div
    at = S @ chi.reshape(-1)
    sigma = LEVEL_SIGMA if sigma is None else sigma
    num = gaussian_filter((S.T @ (area * at)).reshape(shape), sigma)
    den = gaussian_filter((S.T @ area).reshape(shape), sigma)
    glob = float(np.average(at, weights=area))
    # far from every point (den -> 0) the level blends continuously into the global mean
    eps = 1e-3 * float(den.max())
    level = (num + eps * glob) / (den + eps)
    return chi - level, origin


# a unit cube's corners (bit 0: x, bit 1: y, bit 2: z), its 12 edges (corner pairs, lower corner
# first: the edge runs along the axis of the bit they differ in) and its 6 faces (corners in a
# cycle, outward normal)
_EDGES = [(c, c | 1 << a) for a in range(3) for c in range(8) if not c >> a & 1]
_FACES = []
for _a in range(3):
    _b, _c = (_a + 1) % 3, (_a + 2) % 3
    for _side in (0, 1):
        _base = _side << _a
        _cyc = [_base, _base | 1 << _b, _base | 1 << _b | 1 << _c, _base | 1 << _c]
        _FACES.append((_cyc, tuple((1.0 if _side else -1.0) * (k == _a) for k in range(3))))


_XYZ = [(c & 1, c >> 1 & 1, c >> 2 & 1) for c in range(8)]
_MID = [tuple(0.5 * (_XYZ[p][k] + _XYZ[q][k]) for k in range(3)) for p, q in _EDGES]


def _cube_loops(case: int, joined: int, edge_id: dict[tuple[int, int], int]) -> list[tuple]:
    """Triangles (cube edges) of one pattern: ``case`` bit k = corner k inside, ``joined`` bit
    f = on face f, if its inside corners are diagonal, the level joins them."""
    ins = [bool(case >> c & 1) for c in range(8)]

    def edge(p: int, q: int) -> int:
        return edge_id[(min(p, q), max(p, q))]

    nxt: dict[int, int] = {}
    for f, (cyc, normal) in enumerate(_FACES):
        segs = []
        crossing = [i for i in range(4) if ins[cyc[i]] != ins[cyc[(i + 1) % 4]]]
        if len(crossing) == 2:
            segs.append((edge(cyc[crossing[0]], cyc[(crossing[0] + 1) % 4]),
                         edge(cyc[crossing[1]], cyc[(crossing[1] + 1) % 4])))
        elif len(crossing) == 4:  # cut off each corner on the side the saddle is not on
            cut = (lambda c: not ins[c]) if joined >> f & 1 else (lambda c: ins[c])
            for i in range(4):
                if cut(cyc[i]):
                    segs.append((edge(cyc[i - 1], cyc[i]), edge(cyc[i], cyc[(i + 1) % 4])))
        for a, b in segs:
            pa, pb = _MID[a], _MID[b]
            # an inside corner on the segment's edges: the segment runs with it on the right
            # (seen from outside the cube), so the loops' fans face the outside
            corner = _XYZ[next(c for c in _EDGES[a] + _EDGES[b] if ins[c])]
            d = [pb[k] - pa[k] for k in range(3)]
            side = sum((normal[(k + 1) % 3] * d[(k + 2) % 3] - normal[(k + 2) % 3]
                        * d[(k + 1) % 3]) * (corner[k] - pa[k]) for k in range(3))
            a, b = (b, a) if side > 0 else (a, b)
            nxt[a] = b
    tris = []
    while nxt:
        start, loop = next(iter(nxt)), []
        e = start
        while True:
            loop.append(e)
            e = nxt.pop(e)
            if e == start:
                break
        tris += [(loop[0], loop[i], loop[i + 1]) for i in range(1, len(loop) - 1)]
    return tris


def _ambiguous_faces(case: int) -> int:
    """Bit f set where face f of pattern ``case`` has its inside corners on a diagonal."""
    bits = 0
    for f, (cyc, _) in enumerate(_FACES):
        s = [case >> c & 1 for c in cyc]
        bits |= (s[0] == s[2] != s[1] == s[3]) << f
    return bits


def _cube_table() -> tuple[np.ndarray, np.ndarray]:
    """Marching cubes' triangles for the 256 inside/outside patterns of a cube's corners (bit k:
    corner k inside) and, on faces whose inside corners are diagonal, whether the level joins
    them: row 64 case + joined bits, as cube edges, (16384, T, 3) and counts (16384,). Built,
    not tabulated: on each face the level crosses the edges whose corners disagree; on an
    ambiguous face it cuts off the two corners on the side the bilinear saddle is not on (the
    asymptotic decider: neighbouring cubes see the same face values, so they agree). Each
    segment runs with the inside on one fixed hand, the segments chain into closed loops on the
    cube's boundary, and each loop becomes a fan."""
    edge_id = {e: k for k, e in enumerate(_EDGES)}
    rows = []
    for case in range(256):
        amb = _ambiguous_faces(case)
        # only the ambiguous faces' bits matter: each distinct pattern is built once
        built = {j: _cube_loops(case, j, edge_id) for j in range(64) if not j & ~amb}
        rows += [built[joined & amb] for joined in range(64)]
    table = np.zeros((len(rows), max(len(r) for r in rows), 3), np.int64)
    count = np.array([len(r) for r in rows], np.int64)
    for k, tris in enumerate(rows):
        if tris:
            table[k, :len(tris)] = tris
    return table, count


_TABLE: list[tuple[np.ndarray, np.ndarray]] = []  # built on first use


def cube_table() -> tuple[np.ndarray, np.ndarray]:
    """:func:`_cube_table`, built once per process."""
    if not _TABLE:
        _TABLE.append(_cube_table())
    return _TABLE[0]


def level_surface(chi: np.ndarray, origin: np.ndarray, cell: float, level: float
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The level set chi = level as a triangle mesh (vertices [m] on the grid's edges, faces
    wound with normals towards larger chi) by marching cubes (:func:`_cube_table`; a face's
    ambiguity decided by its bilinear interpolant's saddle)."""
    values = np.array(chi, np.float64) - level
    # no vertex exactly on a node (two edges' vertices would coincide)
    values[values == 0.0] = 1e-9 * max(float(np.max(np.abs(values))), 1e-300)
    shape = values.shape
    ins = values < 0.0
    sy, sz = shape[1] * shape[2], shape[2]
    case = np.zeros((shape[0] - 1, shape[1] - 1, shape[2] - 1), np.int64)
    for c in range(8):
        case |= ins[c & 1:shape[0] - 1 + (c & 1), c >> 1 & 1:shape[1] - 1 + (c >> 1 & 1),
                    c >> 2 & 1:shape[2] - 1 + (c >> 2 & 1)].astype(np.int64) << c
    ci, cj, ck = np.nonzero((case > 0) & (case < 255))
    case = case[ci, cj, ck]
    base = ci * sy + cj * sz + ck
    offset = np.array([(c & 1) * sy + (c >> 1 & 1) * sz + (c >> 2 & 1) for c in range(8)])
    flat = values.reshape(-1)
    row = 64 * case
    for f, (cyc, _) in enumerate(_FACES):
        q = [flat[base + offset[c]] for c in cyc]
        diag = ((q[0] < 0) == (q[2] < 0)) & ((q[1] < 0) == (q[3] < 0)) & \
               ((q[0] < 0) != (q[1] < 0))
        den = np.where(diag, q[0] + q[2] - q[1] - q[3], 1.0)
        # the bilinear interpolant's saddle value; on the inside: the level joins the insides
        saddle = (q[0] * q[2] - q[1] * q[3]) / den
        row |= (diag & (saddle < 0.0)).astype(np.int64) << f
    # a grid edge is (its lower node, its axis): key 3 node + axis
    edge_key = np.array([3 * offset[lo] + (hi ^ lo).bit_length() - 1 for lo, hi in _EDGES])
    table, count = cube_table()
    keys = []
    for t in range(table.shape[1]):
        sel = np.nonzero(count[row] > t)[0]
        if len(sel):
            keys.append(3 * base[sel, None] + edge_key[table[row[sel], t]])
    if not keys:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64)
    uniq, faces = unique_inverse(np.concatenate(keys))
    faces = faces.reshape(-1, 3)
    node, axis = uniq // 3, uniq % 3
    step = np.array([sy, sz, 1])[axis]
    t = -flat[node] / (flat[node + step] - flat[node])
    ijk = np.stack([node // sy, node // sz % shape[1], node % sz], axis=1).astype(np.float64)
    ijk[np.arange(len(node)), axis] += t
    return origin + cell * ijk, faces

