"""Escape routes that follow the object (DESIGN §6): sweeps of one side of a ring by the level
sets of the geodesic distance from the ring, over every branch of that field's Reeb graph.

On a bent spout or a coiled neck the levels of the distance from the ring along the surface are the
tube's cross-sections, wherever the tube goes; plane sweeps cut such a tube obliquely and find only
long loops (DESIGN §6 and issue 16: a 62.8 mm way off a bent spout reported as 96.4 mm).

The field f is the graph distance (Dijkstra over the side's edges) from the ring, started at the
side's vertices next to the ring with their distance to the ring's nearest point. At level t the
superlevel set {f >= t} of the side falls into components (found for all levels in one sweep of a
union-find, from the top down); a component C of level t+1 lies in one component of level t, so the
components form a tree: the side's Reeb graph sampled at the levels. Each root-to-leaf path is a
way off (a leaf is a maximum of f: a tip the rope slides over). The rope at level t on a branch must
surround C's boundary section K (the crossing points of the level curve on the edges into C).

The bound used for that rope, and why it is sound: for a unit vector n, let K_n be K projected
along n onto a plane. Any closed curve whose projection along n winds around K_n is at least as long
as the perimeter of conv(K_n): projection along n does not lengthen a curve, and a closed planar
curve that encloses a set is at least as long as the perimeter of that set's convex hull. (The
perimeter of the hull of K in a plane fitted to K without projecting, or of the 3-D hull, is no
such bound: a loop can pass inside those hulls' outlines where K is not planar.) The rope is taken
as the smaller of two such bounds, with n = the normal of K's best-fitting plane and n = the mean
direction in which f grows across K (on a tube both are its axis; where a level is tilted across a
bend, the second is). A perimeter is the support-value lower bound of cage.py (within 0.07 %), a
width the lower bound ``cage.width_low``; levels are discrete samples of the route, so a route's
barrier (its largest rope) and width are never over-estimated. A branch's cost is its largest
rope; the side's geodesic barrier is the smallest over its branches (each branch taken alone:
passing one branch may need the rope to clear the others too, so this is a lower bound of what
these routes need, never more).

Young branches (persistence simplification, ``_young_branches``). On a scanned, bumpy surface the
fields have spurious local maxima: a patch of a few vertices whose superlevel set splits off a
tube's section and ends a level or two higher. Taken alone, such a branch is a way off at the
cost of the section where it splits (a scanned bottle's neck had margin 0). At every split the
child whose subtree reaches the highest level (the elder) is kept; another child that ends less
than ``PRUNE_EDGES`` median edge lengths above the split's level (its top counted up to the next
level above it, so never short) is merged into the split: it is no way off of its own. Why that
loses no way off shorter than one the tree keeps: a rope that slid off the young part alone would
still have the elder part around it, which goes on beyond the young part's top, so it must get
past the elder part too - at least what the elder's branch needs, and that branch's bound is kept
unchanged (not enlarged by the young part's sections, so still below what passing both needs);
and the route along the elder's branch passes the young part on its way, since the young part
ends within the levels that branch sweeps from the split. The elder is never merged, so every
subtree keeps a way off (a flat end cap split by noise into two tips keeps the higher one). Long
young branches (a real Y or T) keep the relaxation above: each taken alone, a lower bound. The
scale is the mesh's resolution: a branch that short is a few vertices across and high, below
what the levels (at most ``LEVEL_STEP_EDGES`` edges apart) can resolve as a tube.
"""
from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp
from numba import njit
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import ConvexHull, QhullError, cKDTree

from ..mesh.topology import find_root

FAST = True  # the speed-ups of the cage stage (False: the reference code; the same results)
LEVELS = (64, 192)  # uniform levels of a field on a side: at most 3 edge lengths apart, within these
LEVEL_STEP_EDGES = 2.0
WIDTH_EXACT = 3  # levels per tree whose width is computed exactly
MAX_JUMPS = 6  # plane sweeps from levels per tree
JUMP_BELOW_TIP = (0.5, 1.0, 1.5, 3.0)  # plane sweeps start this many section radii below each tip
SKELETON_SKIP = 1.5  # no skeleton field when the geodesic one gave this much more than the best
PRUNE_EDGES = 2.0  # young Reeb branches shorter than this many edge lengths are merged (_young_branches)
SKELETON_PASSES = 2  # fields from the previous tree's skeleton (each one's centroids lie nearer
# the tube's centre line, so its sections are nearer right angles to the tube)


# Hull perimeters from support values h_k in K directions: for a convex set with support point x_k
# in direction k, h(theta) >= x_k . u(theta), and integrating over each direction's arc (the
# perimeter is the integral of h, Cauchy) gives perimeter >= 2 sin(pi/K) sum_k h_k: a lower bound,
# within (pi/K)^2 / 6 of the truth (0.07 % for K = 48), so hull rounding never overclaims.
K_DIRS = 48
DIRS = np.ascontiguousarray(np.vstack([np.cos(2 * np.pi * np.arange(K_DIRS) / K_DIRS),
                                        np.sin(2 * np.pi * np.arange(K_DIRS) / K_DIRS)]))
PERIM_LOW = 2.0 * math.sin(math.pi / K_DIRS)


def cross3(a, b) -> np.ndarray:
    """np.cross of two 3-vectors by the same products and differences in the same order (the
    same bits), without numpy's overhead for small arrays."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


_PAIRS: dict[int, np.ndarray] = {}


def closed_pairs(n: int) -> np.ndarray:
    """(n, 2) int64 segments (i, i+1 mod n) of a closed polyline of n points (read-only, shared)."""
    p = _PAIRS.get(n)
    if p is None:
        p = np.column_stack([np.arange(n), (np.arange(n) + 1) % n])
        p.setflags(write=False)
        if len(_PAIRS) < 4096:
            _PAIRS[n] = p
    return p


def hull_min_width(points: np.ndarray) -> float:
    """Smallest width [m] of the convex hull of 2-D points (over all directions: the width is
    smallest across some hull edge), 0 for degenerate sets."""
    pts = np.asarray(points, float)
    if FAST:  # np.unique's rows (sorted by x, then y) by one lexsort
        pts = _unique_rows(pts, np.lexsort((pts[:, 1], pts[:, 0]))) if len(pts) else pts.reshape(0, 2)
    else:
        pts = np.unique(pts, axis=0)
    if len(pts) < 3:
        return 0.0
    hv = None
    if FAST:  # Qhull's vertices where no point is within round-off of the hull's boundary
        order = _clear_hull(pts, HULL_CLEAR)
        if len(order):
            hv = pts[order]
    if hv is None:
        try:
            hull = ConvexHull(pts)
        except QhullError:  # collinear: no area, no width
            return 0.0
        hv = pts[hull.vertices]
    if FAST:  # the same normals, products (numpy's matmul) and extremes without the temporaries
        n, off = _edge_lines(hv)
        return _smallest_extent(n @ hv.T, off)
    e = np.roll(hv, -1, axis=0) - hv
    n = np.column_stack([-e[:, 1], e[:, 0]]) / np.maximum(np.linalg.norm(e, axis=1), 1e-300)[:, None]
    dist = n @ hv.T - np.einsum("ij,ij->i", n, hv)[:, None]  # edge i's line to vertex j
    return float(np.abs(dist).max(axis=1).min())


HULL_CLEAR = 1e-9  # _clear_hull: relative margin (of the points' extent) from the hull's boundary


@njit(cache=True)
def _turn(pts, a, b, c):
    """Twice the signed area of the triangle a, b, c (positive: counterclockwise)."""
    return (pts[b, 0] - pts[a, 0]) * (pts[c, 1] - pts[a, 1]) - (pts[b, 1] - pts[a, 1]) * (pts[c, 0] - pts[a, 0])


@njit(cache=True)
def _clear_hull(pts, clear):
    """The convex hull's vertices of the distinct 2-D points ``pts`` (sorted by x, then y),
    counterclockwise (Andrew's monotone chain), where the hull is unambiguous: every turn at a
    vertex and every other point's distance inside every edge's line exceed ``clear`` times
    the points' extent - far above any round-off, so that Qhull finds the same vertices in the
    same cyclic order. Empty where that does not hold (the caller asks Qhull)."""
    n = len(pts)
    empty = np.empty(0, dtype=np.int64)
    H = np.empty(2 * n + 1, dtype=np.int64)
    k = 0
    for i in range(n):  # the lower chain, left to right
        while k >= 2 and _turn(pts, H[k - 2], H[k - 1], i) <= 0.0:
            k -= 1
        H[k] = i
        k += 1
    t = k + 1
    for i in range(n - 2, -1, -1):  # the upper chain, right to left
        while k >= t and _turn(pts, H[k - 2], H[k - 1], i) <= 0.0:
            k -= 1
        H[k] = i
        k += 1
    m = k - 1  # the last point repeats the first
    if m < 3:
        return empty
    ext = max(pts[n - 1, 0] - pts[0, 0], 0.0)
    for i in range(n):
        ext = max(ext, abs(pts[i, 1] - pts[0, 1]))
    tol = clear * ext
    if not tol > 0.0:
        return empty
    for j in range(m):  # each vertex a clear turn: its distance beyond its neighbours' chord
        a, b, c = H[j - 1 if j > 0 else m - 1], H[j], H[j + 1 if j + 1 < m else 0]
        ex, ey = pts[c, 0] - pts[a, 0], pts[c, 1] - pts[a, 1]
        ln = np.sqrt(ex * ex + ey * ey)
        if not ln > 0.0:
            return empty
        if (ex * (pts[b, 1] - pts[a, 1]) - ey * (pts[b, 0] - pts[a, 0])) / ln > -tol:
            return empty  # b is not clearly to the right of a->c (counterclockwise: on the outside)
    for j in range(m):  # every other point clearly inside every edge's line
        a, b = H[j], H[j + 1 if j + 1 < m else 0]
        ex, ey = pts[b, 0] - pts[a, 0], pts[b, 1] - pts[a, 1]
        ln = np.sqrt(ex * ex + ey * ey)
        for i in range(n):
            if i == a or i == b:
                continue
            if (ex * (pts[i, 1] - pts[a, 1]) - ey * (pts[i, 0] - pts[a, 0])) / ln < tol:
                return empty  # left of a->b is inside; this point is not clearly so
    return H[:m].copy()


@njit(cache=True)
def _unique_rows(pts, order):
    """The rows of the (n, 2) ``pts`` in the lexicographic ``order``, equal rows once (the rows
    ``np.unique(pts, axis=0)`` returns)."""
    out = np.empty((len(order), 2))
    m = 0
    for i in order:
        x, y = pts[i, 0], pts[i, 1]
        if m == 0 or x != out[m - 1, 0] or y != out[m - 1, 1]:
            out[m, 0], out[m, 1] = x, y
            m += 1
    return out[:m]


@njit(cache=True)
def _edge_lines(hv):
    """Per edge (i, i+1) of the closed polygon hv: its unit normal (-e_y, e_x) / |e| and that
    normal's product with vertex i (``hull_min_width``'s arithmetic, in its order)."""
    m = len(hv)
    n = np.empty((m, 2))
    off = np.empty(m)
    for i in range(m):
        j = i + 1 if i + 1 < m else 0
        e0, e1 = hv[j, 0] - hv[i, 0], hv[j, 1] - hv[i, 1]
        nrm = max(np.sqrt(e0 * e0 + e1 * e1), 1e-300)
        n[i, 0], n[i, 1] = -e1 / nrm, e0 / nrm
        off[i] = n[i, 0] * hv[i, 0] + n[i, 1] * hv[i, 1]
    return n, off


@njit(cache=True)
def _smallest_extent(prod, off):
    """min over rows i of max over j of |prod[i, j] - off[i]|."""
    best = np.inf
    for i in range(prod.shape[0]):
        far = 0.0
        for j in range(prod.shape[1]):
            far = max(far, abs(prod[i, j] - off[i]))
        best = min(best, far)
    return best


def width_low(sup: np.ndarray) -> np.ndarray:
    """Lower bounds [m] of the smallest width of convex sets from their support values
    ``sup`` (K, m) in the K directions of DIRS. The widths w_k = h_k + h_(k+K/2) are sampled
    every 2*delta (delta = pi/K); between samples the support function drops by at most
    |x| sin(delta) for a support point x at distance |x| <= diameter from a point of the set, so
    w(theta) >= w_k cos(delta) - 2 diameter sin(delta), and diameter <= max_k w_k / cos(delta)."""
    half = K_DIRS // 2
    w = sup[:half] + sup[half:]
    delta = math.pi / K_DIRS
    low = w.min(axis=0) * math.cos(delta) - 2.0 * math.tan(delta) * w.max(axis=0)
    return np.maximum(low, 0.0)


def crossing_pairs(h: np.ndarray, levels: np.ndarray, pairs: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For the segments ``pairs`` (indices into h) and the sorted ``levels``: (segment index,
    level index, parameter t along the segment) of every crossing of a level strictly inside a
    segment."""
    ha, hb = h[pairs[:, 0]], h[pairs[:, 1]]
    lo, hi = np.minimum(ha, hb), np.maximum(ha, hb)
    i0 = np.searchsorted(levels, lo, side="right")
    k = np.maximum(np.searchsorted(levels, hi, side="left") - i0, 0)
    sel = np.flatnonzero(k)
    k = k[sel]
    idx = np.repeat(sel, k)
    lev = np.repeat(i0[sel], k) + (np.arange(len(idx)) - np.repeat(np.cumsum(k) - k, k))
    a, b = pairs[idx, 0], pairs[idx, 1]
    t = (levels[lev] - h[a]) / (h[b] - h[a])  # h[a] != h[b]: a level lies strictly between
    return idx, lev, t


@njit(cache=True)
def _level_crossings(h, levels, pairs, guess=False):
    """``crossing_pairs`` sorted by level (then by segment): (segment index, level index,
    parameter t, CSR pointer of the levels into them). ``guess`` (routes.FAST): each edge's
    level range by ``_count_below`` (the same counts) instead of np.searchsorted."""
    L, m = len(levels), len(pairs)
    i0 = np.empty(m, dtype=np.int64)
    i1 = np.empty(m, dtype=np.int64)
    ptr = np.zeros(L + 1, dtype=np.int64)
    # levels are evenly spaced from 0 (fmax (k + 0.5) / L): a guess of each search's answer from
    # the value, corrected by comparisons with the levels themselves (np.searchsorted's counts)
    scale = L / levels[-1] * (1.0 - 0.5 / L) if L and levels[-1] > 0.0 else 0.0
    for e in range(m):
        ha, hb = h[pairs[e, 0]], h[pairs[e, 1]]
        if guess:
            i0[e] = _count_below(levels, min(ha, hb), scale, True)
            i1[e] = _count_below(levels, max(ha, hb), scale, False)
        else:
            i0[e] = np.searchsorted(levels, min(ha, hb), side="right")
            i1[e] = np.searchsorted(levels, max(ha, hb), side="left")
        for k in range(i0[e], i1[e]):
            ptr[k + 1] += 1
    ptr = np.cumsum(ptr)
    fill = ptr[:-1].copy()
    n = ptr[-1]
    idx = np.empty(n, dtype=np.int64)
    lev = np.empty(n, dtype=np.int64)
    t = np.empty(n)
    for e in range(m):
        a, b = pairs[e, 0], pairs[e, 1]
        for k in range(i0[e], i1[e]):
            q = fill[k]
            idx[q], lev[q] = e, k
            t[q] = (levels[k] - h[a]) / (h[b] - h[a])
            fill[k] += 1
    return idx, lev, t, ptr


@njit(cache=True)
def _count_below(levels, x, scale, inclusive):
    """np.searchsorted(levels, x, side="right" if inclusive else "left") for increasing levels
    near scale^-1 (k + 0.5): started at the guess x scale - 0.5, then stepped to the exact count."""
    L = len(levels)
    if x != x:
        return L  # numpy orders NaN after every number
    g = x * scale - 0.5
    k = 0 if not g > 0.0 else (L if g >= L else int(g))
    if inclusive:
        while k > 0 and not levels[k - 1] <= x:
            k -= 1
        while k < L and levels[k] <= x:
            k += 1
    else:
        while k > 0 and not levels[k - 1] < x:
            k -= 1
        while k < L and levels[k] < x:
            k += 1
    return k


@njit(cache=True)
def _superlevel_tree(ptr, idx, f, order, n_levels, levels, lev_ptr, upper, ranked):
    """Union-find over the vertices in decreasing f. For each crossing (sorted by level, CSR
    ``lev_ptr``; ``upper`` = its endpoint with f >= level) the root of its superlevel component;
    for each (level k+1, root r) seen, the root at level k that contains it. A union makes the
    root of the newly added vertex's side the root. ``ranked`` (routes.FAST): union by size with
    full path compression (no long chains), each set labelled with the root the plain unions
    give it, and that label reported - the same numbers; otherwise plain unions, path halving."""
    nv = len(f)
    parent = np.arange(nv)
    size = np.ones(nv, dtype=np.int64)
    label = np.arange(nv)  # stays the identity without ``ranked``
    added = np.zeros(nv, dtype=np.bool_)
    mark = np.full(nv, -1, dtype=np.int64)
    root = np.empty(len(upper), dtype=np.int64)
    n_out = len(upper)
    c_level = np.empty(n_out, dtype=np.int64)
    c_root = np.empty(n_out, dtype=np.int64)
    p_root = np.empty(n_out, dtype=np.int64)
    m = 0
    pos = 0
    for k in range(n_levels - 1, -1, -1):
        t = levels[k]
        while pos < nv and f[order[pos]] >= t:
            v = order[pos]
            added[v] = True
            for p in range(ptr[v], ptr[v + 1]):
                u = idx[p]
                if added[u]:
                    ru, rv = _find(parent, u, ranked), _find(parent, v, ranked)
                    if ru != rv:
                        keep = label[rv]
                        if ranked and size[ru] > size[rv]:
                            ru, rv = rv, ru
                        parent[ru] = rv
                        size[rv] += size[ru]
                        label[rv] = keep
            pos += 1
        if k + 1 < n_levels:  # where the previous level's components went
            for j in range(lev_ptr[k + 1], lev_ptr[k + 2]):
                r = root[j]
                if mark[r] != k + 1:
                    mark[r] = k + 1
                    c_level[m] = k + 1
                    c_root[m] = r
                    p_root[m] = label[_find(parent, r, ranked)]
                    m += 1
        for j in range(lev_ptr[k], lev_ptr[k + 1]):
            root[j] = label[_find(parent, upper[j], ranked)]
    return root, c_level[:m], c_root[:m], p_root[:m]


@njit(cache=True)
def _find(parent, x, compress):
    return _find_compress(parent, x) if compress else find_root(parent, x)


@njit(cache=True)
def _find_compress(parent, x):
    """Root of x, every node on the way pointed at it."""
    r = x
    while parent[r] != r:
        r = parent[r]
    while parent[x] != r:
        parent[x], x = r, parent[x]
    return r





def _support(P: np.ndarray, g: np.ndarray, n_groups: int, normals: tuple, dirs: np.ndarray
             ) -> list[np.ndarray]:
    """Per unit-vector array N of ``normals`` (two of them): support values (G, K) of each
    group's points projected along N[g] onto a plane, in the K in-plane directions ``dirs``
    (2, K); -inf for a group without points."""
    if FAST:  # the in-plane frames, projections and support values of both in one pass
        out = group_support_kernel(P, g, n_groups, normals[0], normals[1], dirs[0], dirs[1])
        return [out[0], out[1]]
    res = []
    for N in normals:
        a = np.where(np.abs(N[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]),
                     np.array([[0.0, 1.0, 0.0]]))
        u = np.cross(N, a)
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        w = np.cross(N, u)
        x = np.einsum("ij,ij->i", P, u[g])
        y = np.einsum("ij,ij->i", P, w[g])
        res.append(support_kernel(x, y, g, n_groups, dirs[0], dirs[1]))
    return res


@njit(cache=True)
def support_kernel(x, y, g, n_groups, cs, sn):
    K = len(cs)
    out = np.full((n_groups, K), -np.inf)
    for i in range(len(x)):
        row = g[i]
        for k in range(K):
            v = x[i] * cs[k] + y[i] * sn[k]
            if v > out[row, k]:
                out[row, k] = v
    return out


@njit(cache=True)
def _frames(N):
    """The in-plane frame (u, w) of each unit vector N by np.cross and a row norm (squares
    added in order), as ``_support``'s reference makes it."""
    G = len(N)
    U = np.empty((G, 3))
    W = np.empty((G, 3))
    for r in range(G):
        n0, n1, n2 = N[r, 0], N[r, 1], N[r, 2]
        if abs(n0) < 0.9:
            a0, a1, a2 = 1.0, 0.0, 0.0
        else:
            a0, a1, a2 = 0.0, 1.0, 0.0
        u0, u1, u2 = n1 * a2 - n2 * a1, n2 * a0 - n0 * a2, n0 * a1 - n1 * a0
        nrm = np.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
        u0, u1, u2 = u0 / nrm, u1 / nrm, u2 / nrm
        U[r, 0], U[r, 1], U[r, 2] = u0, u1, u2
        W[r, 0], W[r, 1], W[r, 2] = n1 * u2 - n2 * u1, n2 * u0 - n0 * u2, n0 * u1 - n1 * u0
    return U, W


@njit(cache=True)
def group_support_kernel(P, g, n_groups, N1, N2, cs, sn):
    """``_support`` of two normal arrays operation for operation: the frames (``_frames``), the
    in-plane coordinates by einsum's order for three terms ((x0 u0 + x2 u2) + x1 u1, numpy's
    pairing of a length-3 product sum), then ``support_kernel``'s maxima (a select: the same
    values), kept in two rows of K while consecutive points share a group."""
    K = len(cs)
    U1, W1 = _frames(N1)
    U2, W2 = _frames(N2)
    out = np.full((2, n_groups, K), -np.inf)
    s1 = np.empty(K)
    s2 = np.empty(K)
    n = len(g)
    i = 0
    while i < n:
        r = g[i]
        j = i
        while j < n and g[j] == r:
            j += 1
        for k in range(K):
            s1[k], s2[k] = out[0, r, k], out[1, r, k]
        u10, u11, u12 = U1[r, 0], U1[r, 1], U1[r, 2]
        w10, w11, w12 = W1[r, 0], W1[r, 1], W1[r, 2]
        u20, u21, u22 = U2[r, 0], U2[r, 1], U2[r, 2]
        w20, w21, w22 = W2[r, 0], W2[r, 1], W2[r, 2]
        for q in range(i, j):
            p0, p1, p2 = P[q, 0], P[q, 1], P[q, 2]
            x1 = (p0 * u10 + p2 * u12) + p1 * u11
            y1 = (p0 * w10 + p2 * w12) + p1 * w11
            x2 = (p0 * u20 + p2 * u22) + p1 * u21
            y2 = (p0 * w20 + p2 * w22) + p1 * w21
            for k in range(K):
                v = x1 * cs[k] + y1 * sn[k]
                s1[k] = v if v > s1[k] else s1[k]
            for k in range(K):
                v = x2 * cs[k] + y2 * sn[k]
                s2[k] = v if v > s2[k] else s2[k]
        for k in range(K):
            out[0, r, k], out[1, r, k] = s1[k], s2[k]
        i = j
    return out


def side_field(VS: np.ndarray, ES: np.ndarray, ring: np.ndarray, boundary: np.ndarray,
               adjacency: tuple[np.ndarray, ...] | None = None,
               w: np.ndarray | None = None, weights: np.ndarray | None = None) -> np.ndarray:
    """Graph distance [m] over the side's edges from the ring: sources are the ``boundary``
    vertices (local ids) at their distance to the ring's nearest point. ``adjacency``
    (``_adjacency`` of the side) and ``w`` (its edge lengths [m]): given by a caller that has them;
    or ``adjacency`` = (ptr, idx) of ``side_graph`` and ``weights`` its lengths per CSR entry."""
    n = len(VS)
    boundary = np.asarray(boundary)
    if boundary.dtype.kind not in "iu":  # the kernel reads them as indices, unchecked
        if boundary.size:
            raise TypeError(f"side_field: boundary must be vertex indices, not {boundary.dtype}")
        boundary = boundary.astype(np.int64)
    if weights is not None:  # the caller's side graph (side_graph): its CSR and edge lengths
        ptr, idx = adjacency[0], adjacency[1]
    else:
        if w is None:
            w = np.linalg.norm(VS[ES[:, 0]] - VS[ES[:, 1]], axis=1)
        ptr, idx, order = adjacency if adjacency is not None else _adjacency(n, ES)
        weights = np.concatenate([w, w])[order]
    d0 = nearest(ring, VS[boundary])[1] if FAST else cKDTree(ring).query(VS[boundary])[0]
    if FAST:  # the same distances without the sparse matrix (see _dijkstra_kernel)
        return _dijkstra_kernel(np.ascontiguousarray(ptr, np.int64),
                                np.ascontiguousarray(idx, np.int64),
                                np.ascontiguousarray(weights, float),
                                np.ascontiguousarray(boundary, np.int64), np.maximum(d0, 1e-300))
    # one virtual source (row n) joined to every boundary vertex by its distance to the ring
    indptr = np.concatenate([ptr, [ptr[-1] + len(boundary)]])
    indices = np.concatenate([idx, boundary])
    data = np.concatenate([weights, np.maximum(d0, 1e-300)])
    g = sp.csr_matrix((data, indices, indptr), shape=(n + 1, n + 1))
    f = dijkstra(g, directed=True, indices=n)[:n]
    return f


@njit(cache=True)
def _dijkstra_kernel(ptr, idx, weights, sources, d0):
    """``side_field``'s scipy Dijkstra from a virtual source joined to ``sources`` by d0 (>= 0),
    over the CSR graph (ptr, idx) with a length (>= 0) per entry: the same distances, by a binary
    heap. Float addition is monotone and never decreases a distance by a length >= 0, so every
    Dijkstra settles each vertex at the same value, min over its neighbours u of d(u) + w (the
    sums along the shortest paths, added from the source on)."""
    n = len(ptr) - 1
    dist = np.full(n, np.inf)
    done = np.zeros(n, dtype=np.bool_)
    cap = len(sources) + len(idx) + 1
    hk = np.empty(cap)
    hv = np.empty(cap, dtype=np.int64)
    size = 0
    for i in range(len(sources)):
        v = sources[i]
        d = 0.0 + d0[i]  # the virtual source's distance 0 plus its edge, as scipy adds it
        if d < dist[v]:
            dist[v] = d
            size = _heap_push(hk, hv, size, d, v)
    while size > 0:
        d, v = hk[0], hv[0]
        size -= 1
        if size > 0:  # sift the last entry down from the root
            kd, kv = hk[size], hv[size]
            j = 0
            while True:
                c = 2 * j + 1
                if c >= size:
                    break
                if c + 1 < size and hk[c + 1] < hk[c]:
                    c += 1
                if hk[c] >= kd:
                    break
                hk[j], hv[j] = hk[c], hv[c]
                j = c
            hk[j], hv[j] = kd, kv
        if done[v] or d > dist[v]:
            continue
        done[v] = True
        for q in range(ptr[v], ptr[v + 1]):
            u = idx[q]
            nd = d + weights[q]
            if nd < dist[u] and not done[u]:
                dist[u] = nd
                size = _heap_push(hk, hv, size, nd, u)
    return dist


@njit(cache=True)
def _heap_push(hk, hv, size, d, v):
    """Push (d, v) on the binary min-heap of the first ``size`` entries of (hk, hv); the new
    size."""
    j = size
    while j > 0:
        p = (j - 1) >> 1
        if hk[p] <= d:
            break
        hk[j], hv[j] = hk[p], hv[p]
        j = p
    hk[j], hv[j] = d, v
    return size + 1


def _reeb(VS: np.ndarray, ES: np.ndarray, f: np.ndarray, sweep=None, stop: float = math.inf,
          stop_w: float = math.inf, exact_widths: bool = False, h: float | None = None,
          csr: tuple[np.ndarray, np.ndarray] | None = None, cap: float = math.inf) -> dict | None:
    """The sampled Reeb tree of field f over the side: per group (a component of a level's
    superlevel set) its level, parent group (-1 at the bottom), centroid, rope and width bounds,
    and the cost and width of the best branch above it (max along it, min over branches).

    With ``sweep`` (cage's plane sweep: (vertices, edges, ring, direction, stop, stop_width) ->
    (barrier, width)), the groups ``JUMP_BELOW_TIP`` section radii below each tip also get a way off by planes: the
    plane of the group's section, swept along its direction over the superlevel component beyond
    it (a tube's end cap, where the field's levels bend over the rim, is passed straight).
    ``h`` (the side's median edge length [m]) and ``csr`` (its vertex adjacency, ``_csr``): given
    by a caller that builds several trees over one side, computed here otherwise.
    None also where every branch's largest rope exceeds ``cap`` [m] (``_all_above``; no sweeps)."""
    finite = np.isfinite(f)
    if not finite.any():
        return None
    fmax = float(f[finite].max())
    if fmax <= 0.0:
        return None
    f = np.where(finite, f, fmax)
    if h is None:
        h = float(np.median(np.linalg.norm(VS[ES[:, 0]] - VS[ES[:, 1]], axis=1)))
    n_lev = int(np.clip(math.ceil(fmax / (LEVEL_STEP_EDGES * h)), *LEVELS))
    levels = fmax * (np.arange(n_lev) + 0.5) / n_lev
    eidx, lev, t, lev_ptr = _level_crossings(f, levels, np.ascontiguousarray(ES, dtype=np.int64),
                                                 FAST)
    if not len(eidx):
        return None
    a, b = ES[eidx, 0], ES[eidx, 1]
    up = np.where(f[b] >= levels[lev], b, a)
    ptr, idx = csr if csr is not None else _csr(len(VS), ES)
    order = _order_down(f) if FAST else np.argsort(-f, kind="stable")
    root, c_lev, c_root, p_root = _superlevel_tree(ptr, idx, f, order, n_lev, levels, lev_ptr,
                                                   up.astype(np.int64), FAST)
    nv = len(VS)
    if FAST:  # np.unique's keys and inverse, and the stable order by group, per level
        ukey, g, order_g = _level_groups(lev_ptr, root, nv)
    else:
        ukey, g = np.unique(lev.astype(np.int64) * nv + root, return_inverse=True)
        order_g = np.argsort(g, kind="stable")
    G = len(ukey)
    # the tree: each group's parent group at the level below
    glev = ukey // nv
    par = np.full(G, -1, dtype=np.int64)
    ck = c_lev * nv + c_root
    pk = (c_lev - 1) * nv + p_root
    ci = np.minimum(np.searchsorted(ukey, ck), G - 1)
    pi = np.minimum(np.searchsorted(ukey, pk), G - 1)
    ok = (ukey[ci] == ck) & (ukey[pi] == pk)
    par[ci[ok]] = pi[ok]
    spacing = levels[1] - levels[0]
    young = _young_branches(par, glev, spacing, PRUNE_EDGES * h)
    g = g[order_g]
    a, b, t, up = a[order_g], b[order_g], t[order_g], up[order_g]
    if math.isfinite(cap) and _all_above(VS, a, b, t, up, g, glev, par, young, lev_ptr, cap):
        return None
    P, D = _section_points(VS, a, b, t, up)
    c, Q, n_fit, n_grad, val_n, wid_n = _group_bounds(P, D, g, G)
    val, wid = np.minimum(*val_n), np.minimum(*wid_n)
    N_best = np.where((val_n[0] <= val_n[1])[:, None], n_fit, n_grad)
    starts = np.flatnonzero(np.r_[True, g[1:] != g[:-1]])
    ends = np.r_[starts[1:], len(g)]
    for j in np.argsort(-wid)[:WIDTH_EXACT if exact_widths else 0]:
        # the exact smallest width of the widest levels (the support-value bound is 13 % low on a
        # circle): still each level's true width in a projection, so still a lower bound
        ex = math.inf
        for N in (n_fit[j], n_grad[j]):
            a3 = np.array([1.0, 0.0, 0.0]) if abs(N[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
            u = cross3(N, a3) if FAST else np.cross(N, a3)
            u /= np.linalg.norm(u)
            w = cross3(N, u) if FAST else np.cross(N, u)
            ex = min(ex, hull_min_width(Q[starts[j]:ends[j]] @ np.column_stack([u, w])))
        wid[j] = max(wid[j], ex)
    cost, cost_w = val.copy(), wid.copy()  # own values, then max(own, best child) (_branch_costs)
    child, child_w = np.full(G, math.inf), np.full(G, math.inf)
    if sweep is not None:
        rep = up[starts]
        N = N_best.copy()
        N *= np.where(np.einsum("ij,ij->i", N, n_grad) < 0, -1.0, 1.0)[:, None]
        # from a few levels below each tip (a leaf: no group above it)
        is_leaf = ~young
        is_leaf[par[par >= 0]] = False
        jumps = set()
        for leaf in np.flatnonzero(is_leaf):
            j, want = leaf, list(JUMP_BELOW_TIP)
            while par[j] >= 0 and want:
                j = par[j]
                if (glev[leaf] - glev[j]) * spacing >= want[0] * val[j] / (2 * math.pi):
                    jumps.add(int(j))
                    want.pop(0)
        # a jump only helps where the tip above it holds the branch's largest rope: find, per
        # candidate, the largest rope below it (root to it) and above it (to its tip)
        below, above = _path_maxima(par, val)
        # the most promising first (the lowest rope below them), at most MAX_JUMPS
        jumps = sorted((j for j in jumps if above[j] > below[j] * (1 + 1e-3)), key=lambda j: below[j])
        jumps = set(jumps[:MAX_JUMPS])
        ES64 = np.ascontiguousarray(ES, dtype=np.int64) if FAST else ES
        for k in sorted({int(glev[j]) for j in jumps}):
            sel = [j for j in jumps if glev[j] == k]
            keep = f >= levels[k]
            if not FAST:
                sub = ES[keep[ES[:, 0]] & keep[ES[:, 1]]]
                _, lab = connected_components(sp.coo_matrix(
                    (np.ones(len(sub)), (sub[:, 0], sub[:, 1])), shape=(nv, nv)), directed=False)
            for j in sel:
                # the superlevel component holding the group: a flood within ``keep`` over the
                # side's adjacency reaches the same vertices as the labelling of ``sub``
                if FAST:
                    comp, es = _component_edges(ptr, idx, keep, int(rep[j]), ES64)
                else:
                    comp = keep & (lab == lab[rep[j]])
                    loc = np.cumsum(comp) - 1
                    es = loc[sub[comp[sub[:, 0]]]]
                K = P[starts[j]:ends[j]]
                # worth it only below the tip's largest rope (and the best route so far)
                b, w = sweep(VS[comp], es, _by_angle(K, N[j]), N[j], min(stop, above[j]), stop_w)
                child[j], child_w[j] = min(child[j], b), min(child_w[j], w)
    leaves = _branch_costs(par, young, cost, cost_w, child, child_w)
    return {"level": glev, "parent": par, "centre": c, "cost": cost, "width": cost_w, "val": val,
            "levels": n_lev,
            "leaves": leaves, "field_max": fmax}


@njit(cache=True)
def _order_down(f):
    """``np.argsort(-f, kind="stable")`` for f without NaN, by a radix sort (stable, a byte at a
    time) of keys whose unsigned order is the order of -f, -0.0 and 0.0 one key (equal for the
    comparison sort too)."""
    n = len(f)
    neg = np.empty(n)
    for i in range(n):
        x = -f[i]
        neg[i] = 0.0 if x == 0.0 else x
    bits = neg.view(np.uint64)
    top = np.uint64(1) << np.uint64(63)
    key = np.empty(n, dtype=np.uint64)
    for i in range(n):
        b = bits[i]
        key[i] = ~b if b & top else b | top
    order = np.arange(n)
    tmp = np.empty(n, dtype=np.int64)
    count = np.empty(257, dtype=np.int64)
    for shift in range(0, 64, 8):
        sh = np.uint64(shift)
        count[:] = 0
        for i in range(n):
            count[((key[i] >> sh) & np.uint64(255)) + 1] += 1
        if count.max() == n:
            continue  # one byte value everywhere: the pass keeps the order
        for c in range(256):
            count[c + 1] += count[c]
        for i in range(n):
            j = order[i]
            d = (key[j] >> sh) & np.uint64(255)
            tmp[count[d]] = j
            count[d] += 1
        order, tmp = tmp, order
    return order


@njit(cache=True)
def _level_groups(lev_ptr, root, nv):
    """For crossings sorted by level (CSR ``lev_ptr``) with superlevel roots ``root`` < nv:
    ``np.unique(level * nv + root, return_inverse=True)`` and ``np.argsort`` (stable) of that
    inverse. The keys of one level are its distinct roots in increasing order, after every key
    of the levels below; so each level's groups are sorted on their own."""
    n, L = len(root), len(lev_ptr) - 1
    seen = np.full(nv, -1, dtype=np.int64)
    keys = np.empty(n, dtype=np.int64)
    g = np.empty(n, dtype=np.int64)
    count = np.zeros(n + 1, dtype=np.int64)
    G = 0
    for k in range(L):
        a, b = lev_ptr[k], lev_ptr[k + 1]
        m = 0
        for j in range(a, b):
            r = root[j]
            if seen[r] != k:
                seen[r] = k
                keys[G + m] = r
                m += 1
        keys[G:G + m] = np.sort(keys[G:G + m])
        for i in range(m):
            seen[keys[G + i]] = G + i  # the group id, now that the level's roots are ranked
        for j in range(a, b):
            gi = seen[root[j]]
            g[j] = gi
            count[gi + 1] += 1
        for i in range(m):
            seen[keys[G + i]] = k  # ids are >= 0: put back the level mark for the next level
            keys[G + i] += k * nv
        G += m
    for i in range(G):
        count[i + 1] += count[i]
    order = np.empty(n, dtype=np.int64)
    for j in range(n):
        order[count[g[j]]] = j
        count[g[j]] += 1
    return keys[:G].copy(), g, order


@njit(cache=True)
def _component_edges(ptr, idx, allowed, start, E):
    """(mask, edges in its local ids): ``_flood_within``'s component, and the edges of E with
    both ends in it in their order (the ids ``np.cumsum(mask) - 1``), as _reeb's reference
    takes them from the edges within ``allowed``: an edge within allowed with one end in the
    component has the other end in it too."""
    comp = _flood_within(ptr, idx, allowed, start)
    loc = np.empty(len(comp), dtype=np.int64)
    c = 0
    for v in range(len(comp)):
        loc[v] = c
        if comp[v]:
            c += 1
    n = 0
    for e in range(len(E)):
        if comp[E[e, 0]] and allowed[E[e, 1]]:
            n += 1
    out = np.empty((n, 2), dtype=np.int64)
    n = 0
    for e in range(len(E)):
        a, b = E[e, 0], E[e, 1]
        if comp[a] and allowed[b]:
            out[n, 0], out[n, 1] = loc[a], loc[b]
            n += 1
    return comp, out


@njit(cache=True)
def _flood_within(ptr, idx, allowed, start):
    """The vertices reachable from ``start`` (allowed) through allowed vertices only (CSR
    adjacency ptr, idx), as a mask."""
    seen = np.zeros(len(allowed), dtype=np.bool_)
    stack = np.empty(len(allowed), dtype=np.int64)
    seen[start] = True
    stack[0] = start
    top = 1
    while top:
        top -= 1
        v = stack[top]
        for p in range(ptr[v], ptr[v + 1]):
            u = idx[p]
            if allowed[u] and not seen[u]:
                seen[u] = True
                stack[top] = u
                top += 1
    return seen


def _section_points(VS: np.ndarray, a: np.ndarray, b: np.ndarray, t: np.ndarray, up: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The crossing points on the edges (a, b) at parameters t, and the unit directions in which
    the field grows along them (towards ``up``)."""
    if FAST:
        return _section_kernel(VS, a, b, t, up)
    P = VS[a] + t[:, None] * (VS[b] - VS[a])
    D = VS[up] - VS[np.where(up == a, b, a)]
    D /= np.maximum(np.linalg.norm(D, axis=1, keepdims=True), 1e-300)
    return P, D


@njit(cache=True)
def _section_kernel(VS, a, b, t, up):
    """``_section_points`` in one pass, operation for operation (numpy's row norm of an (n, 3)
    array adds the squares in order)."""
    n = len(a)
    P = np.empty((n, 3))
    D = np.empty((n, 3))
    for i in range(n):
        ai, bi, ui = a[i], b[i], up[i]
        oi = bi if ui == ai else ai
        for k in range(3):
            P[i, k] = VS[ai, k] + t[i] * (VS[bi, k] - VS[ai, k])
        d0, d1, d2 = VS[ui, 0] - VS[oi, 0], VS[ui, 1] - VS[oi, 1], VS[ui, 2] - VS[oi, 2]
        nrm = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        if nrm < 1e-300:  # np.maximum(nrm, 1e-300)
            nrm = 1e-300
        D[i, 0], D[i, 1], D[i, 2] = d0 / nrm, d1 / nrm, d2 / nrm
    return P, D


def _group_bounds(P: np.ndarray, D: np.ndarray, g: np.ndarray, G: int) -> tuple:
    """Per group of crossing points (``g`` sorted, 0..G-1): centroid, the points about it, the
    normals of the best-fitting plane and of the field's mean growth, and per normal the rope
    (hull perimeter) and width bounds. Each group's values depend on its own points only."""
    if FAST:
        c, Q, cov, grad = _group_moments(P, D, g, G)
    else:
        cnt = np.bincount(g, minlength=G).astype(float)
        c = np.column_stack([np.bincount(g, P[:, i], G) for i in range(3)]) / cnt[:, None]
        Q = P - c[g]
        cov = np.zeros((G, 3, 3))
        for i in range(3):
            for j in range(i, 3):
                cov[:, i, j] = cov[:, j, i] = np.bincount(g, Q[:, i] * Q[:, j], G)
        grad = np.column_stack([np.bincount(g, D[:, i], G) for i in range(3)])
    n_fit = np.linalg.eigh(cov)[1][:, :, 0]
    gn = np.linalg.norm(grad, axis=1, keepdims=True)
    n_grad = np.where(gn > 1e-12, grad / np.maximum(gn, 1e-300), n_fit)
    val_n, wid_n = [], []
    for sup in _support(Q, g, G, (n_fit, n_grad), DIRS):
        val_n.append(PERIM_LOW * sup.sum(axis=1))
        wid_n.append(width_low(sup.T))
    return c, Q, n_fit, n_grad, val_n, wid_n


@njit(cache=True)
def _group_moments(P, D, g, G):
    """Per group: centroid, the points about it, the scatter matrix and the sum of D - the
    bincount sums of ``_group_bounds`` (each a sum in the points' order) in two passes."""
    cnt = np.zeros(G)
    c = np.zeros((G, 3))
    grad = np.zeros((G, 3))
    for i in range(len(g)):
        r = g[i]
        cnt[r] += 1.0
        for k in range(3):
            c[r, k] += P[i, k]
            grad[r, k] += D[i, k]
    for r in range(G):
        for k in range(3):
            c[r, k] = c[r, k] / cnt[r]
    Q = np.empty_like(P)
    cov = np.zeros((G, 3, 3))
    for i in range(len(g)):
        r = g[i]
        for k in range(3):
            Q[i, k] = P[i, k] - c[r, k]
        for a in range(3):
            for b in range(a, 3):
                cov[r, a, b] += Q[i, a] * Q[i, b]
    for r in range(G):
        for a in range(3):
            for b in range(a + 1, 3):
                cov[r, b, a] = cov[r, a, b]
    return c, Q, cov, grad


CAP_STEP = 12  # levels whose ropes _all_above computes at a time


def _all_above(VS: np.ndarray, a: np.ndarray, b: np.ndarray, t: np.ndarray, up: np.ndarray,
               g: np.ndarray, glev: np.ndarray, par: np.ndarray, young: np.ndarray,
               lev_ptr: np.ndarray, cap: float) -> bool:
    """True when every branch of the tree (root to a tip, through groups that are not young)
    has a group whose rope exceeds ``cap`` [m], i.e. the tree's barrier is above cap. The ropes
    are computed from the bottom up, ``CAP_STEP`` levels at a time (each group's from its own
    points, so the values of the full tree), and only as far as a branch within cap reaches:
    a branch within cap ends at a tip, so the answer is False once a tip is reached within cap,
    True once no group within cap (its path from the root included) has children left above the
    levels computed. Crossings sorted by group, groups by level."""
    G = len(glev)
    n_lev = len(lev_ptr) - 1
    has_child = np.zeros(G, dtype=bool)
    has_child[par[(par >= 0) & ~young]] = True
    val = np.empty(0)
    g0 = n0 = 0
    for k in range(CAP_STEP, n_lev + CAP_STEP, CAP_STEP):
        k = min(k, n_lev)
        g1 = int(np.searchsorted(glev, k))  # the groups below level k, and their crossings
        n1 = int(lev_ptr[k])
        if g1 > g0:
            P, D = _section_points(VS, a[n0:n1], b[n0:n1], t[n0:n1], up[n0:n1])
            val_n = _group_bounds(P, D, g[n0:n1] - g0, g1 - g0)[4]
            val = np.concatenate([val, np.minimum(*val_n)])
        below = _path_maxima(par[:g1], val)[0]
        reach = ~young[:g1] & (below <= cap)
        if (reach & ~has_child[:g1]).any():
            return False  # a tip within cap
        if not (reach & (glev[:g1] == k - 1)).any():
            return True  # every branch within cap so far stops below level k
        if k == n_lev:
            return False
        g0, n0 = g1, n1
    return False


@njit(cache=True)
def _path_maxima(par, val):
    """Per group (sorted by level, each one's parent one level below, -1 at the bottom): the
    largest ``val`` on the path from the bottom to it (itself included) and in its subtree."""
    G = len(val)
    below = val.copy()
    for j in range(G):  # parents come first
        p = par[j]
        if p >= 0 and below[p] > below[j]:
            below[j] = below[p]
    above = val.copy()
    for j in range(G - 1, -1, -1):  # children come last
        p = par[j]
        if p >= 0 and above[j] > above[p]:
            above[p] = above[j]
    return below, above


@njit(cache=True)
def _branch_costs(par, young, cost, cost_w, child, child_w):
    """From the tips down (groups sorted by level, parents one level below): a group's cost and
    width become max(own, best child's) where a child reached it (``child``, ``child_w``: inf
    where none did; plane sweeps may have set some), then go to its parent unless the group is
    young (no way off of its own). In place; returns the number of tips (groups no child reached
    that are not young)."""
    leaves = 0
    for j in range(len(par) - 1, -1, -1):
        if math.isfinite(child[j]):
            cost[j] = max(cost[j], child[j])
        elif not young[j]:
            leaves += 1
        if math.isfinite(child_w[j]):
            cost_w[j] = max(cost_w[j], child_w[j])
        p = par[j]
        if p >= 0 and not young[j]:
            child[p] = min(child[p], cost[j])
            child_w[p] = min(child_w[p], cost_w[j])
    return leaves


def _young_branches(par: np.ndarray, glev: np.ndarray, spacing: float, delta: float) -> np.ndarray:
    """Per group: True where it lies in a young branch shorter than ``delta`` [m] (persistence
    simplification of the sampled Reeb tree, elder rule): at a split, every child but the one
    whose subtree reaches the highest level (the first such child) is young, and a young child
    whose subtree ends less than ``delta`` above the split's level (measured up to the next level
    above its top, so never under-estimated) is merged into the split; its descendants with it.
    Groups are sorted by level, each one's parent (``par``, -1 at the bottom) one level below."""
    return _young_kernel(par.astype(np.int64), glev.astype(np.int64), float(spacing), float(delta))


@njit(cache=True)
def _young_kernel(par, glev, spacing, delta):
    G = len(par)
    top = glev.copy()
    for c in range(G - 1, -1, -1):  # children come after their parents: the highest level above
        p = par[c]
        if p >= 0 and top[c] > top[p]:
            top[p] = top[c]
    elder = np.full(G, -1, dtype=np.int64)
    for c in range(G):
        p = par[c]
        if p >= 0 and (elder[p] < 0 or top[c] > top[elder[p]]):
            elder[p] = c
    young = np.zeros(G, dtype=np.bool_)
    for c in range(G):
        p = par[c]
        if p >= 0:
            if young[p] or (elder[p] != c and (top[c] + 1 - glev[p]) * spacing < delta):
                young[c] = True
    return young


def _by_angle(K: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Points ordered by their angle about their centroid in the plane at right angles to n (a
    level section as a closed polygon, to close plane sections across the level)."""
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = cross3(n, a) if FAST else np.cross(n, a)
    u /= np.linalg.norm(u)
    w = cross3(n, u) if FAST else np.cross(n, u)
    Q = K - K.mean(axis=0)
    return K[np.argsort(np.arctan2(Q @ w, Q @ u))]


def _skeleton_field(VS: np.ndarray, tree: dict, spacing: float) -> np.ndarray:
    """Arc length [m] along the Reeb tree's embedding (group centroids joined to their parents)
    of each vertex's nearest skeleton point: on a tube the levels of this field are the tube's
    cross-sections at right angles to its centre line, also where a bend tilts the geodesic
    levels."""
    c, par = tree["centre"], tree["parent"]
    s = np.zeros(len(c))
    child = np.flatnonzero(par >= 0)
    seg_len = np.linalg.norm(c[child] - c[par[child]], axis=1)
    for j, length in zip(child.tolist(), seg_len.tolist()):  # groups sorted by level: parents first
        s[j] = s[par[j]] + length
    a, b = c[par[child]], c[child]
    n = np.maximum(np.ceil(np.linalg.norm(b - a, axis=1) / spacing).astype(np.int64), 1)
    seg = np.repeat(np.arange(len(child)), n)
    u = (np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n, n)
    pts = np.vstack([a[seg] + u[:, None] * (b[seg] - a[seg]), c])
    sv = np.concatenate([s[par[child]][seg] + u * (s[child] - s[par[child]])[seg], s])
    if FAST:  # the tree's pick on ties where the tied points' arc lengths differ
        return nearest_value_as_tree(pts, sv, VS)
    return sv[cKDTree(pts).query(VS)[1]]


NEAREST_BLOCK = 16  # nearest: points per bounding box


def nearest(pts: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(index, distance [m]) of the nearest of the points ``pts`` to each row of X:
    ``cKDTree(pts).query(X)`` (the same squared distances, added in the same order, so the same
    distances; of points at exactly equal distance the first, where the tree may pick
    another) by a kernel that scans blocks of consecutive points (points along a polyline or a
    skeleton: each block is small) and skips a block whose box is farther than the best so far."""
    j, sq, _ = _nearest_kernel(np.ascontiguousarray(pts, float), np.ascontiguousarray(X, float),
                               0.0)
    return j, np.sqrt(sq)


@njit(cache=True)
def block_boxes(pts, B):
    """Bounding boxes (lo, hi) of the blocks of B consecutive points (n, 3)."""
    nb = (len(pts) + B - 1) // B
    lo = np.full((nb, 3), np.inf)
    hi = np.full((nb, 3), -np.inf)
    for i in range(len(pts)):
        k = i // B
        for d in range(3):
            lo[k, d] = min(lo[k, d], pts[i, d])
            hi[k, d] = max(hi[k, d], pts[i, d])
    return lo, hi


@njit(cache=True)
def box_gap_sq(lo, hi, k, x0, x1, x2):
    """Squared distance from the point (x0, x1, x2) to the box (lo[k], hi[k]); 0 inside."""
    g0 = max(lo[k, 0] - x0, 0.0, x0 - hi[k, 0])
    g1 = max(lo[k, 1] - x1, 0.0, x1 - hi[k, 1])
    g2 = max(lo[k, 2] - x2, 0.0, x2 - hi[k, 2])
    return g0 * g0 + g1 * g1 + g2 * g2


TIE_REL = 1e-9  # nearest_as_tree: a second point this close (relative, squared) is a tie


def nearest_as_tree(pts: np.ndarray, X: np.ndarray) -> np.ndarray:
    """The index of the nearest of the points ``pts`` to each row of X that
    ``cKDTree(pts).query(X)[1]`` gives: :func:`nearest`'s scan, which also keeps the second
    nearest; the rows where that one is within ``TIE_REL`` of the nearest (near-ties, where the
    tree's choice depends on its traversal) are asked of the tree itself."""
    return nearest_and_distance_as_tree(pts, X)[0]


def nearest_and_distance_as_tree(pts: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(:func:`nearest_as_tree`'s index, :func:`nearest`'s distance [m]) from one scan: the
    nearest squared distance is the same whichever of the tied points the tree picks."""
    pts = np.ascontiguousarray(pts, float)
    X = np.ascontiguousarray(X, float)
    j, sq, tie = _nearest_kernel(pts, X, TIE_REL)
    if tie.any():
        j[tie] = cKDTree(pts).query(X[tie])[1]
    return j, np.sqrt(sq)


def nearest_tie_pairs(pts: np.ndarray, X: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(index, tied rows, partners): :func:`nearest_as_tree`'s scan without the tree - the
    nearest point's index per row of X (the first of equals), the rows with a near-tie, and per
    tied row the other point within the tie range where every tied row has exactly one (None
    where some row has more)."""
    pts = np.ascontiguousarray(pts, float)
    X = np.ascontiguousarray(X, float)
    j, sq, tie = _nearest_kernel(pts, X, TIE_REL)
    rows = np.flatnonzero(tie)
    if not len(rows):
        return j, rows, rows
    other, count = _tie_partners(pts, X, rows, j, sq, TIE_REL, sq, False)
    return j, rows, other if np.all(count == 1) else None


def nearest_value_as_tree(pts: np.ndarray, vals: np.ndarray, X: np.ndarray) -> np.ndarray:
    """``vals[cKDTree(pts).query(X)[1]]``: :func:`nearest_as_tree`'s scan over the distinct
    (point, value) rows, whose tree (over all of ``pts``) is asked only for the near-ties where a
    tied point's value differs from the nearest one's (where the tree's pick matters; a
    skeleton's repeated points, a segment's start and its parent's centroid, carry one value)."""
    pts = np.ascontiguousarray(pts, float)
    X = np.ascontiguousarray(X, float)
    vals = np.ascontiguousarray(vals, float)
    # the scan over the distinct (point, value) rows in their order: repeats change neither the
    # nearest distance nor the values within its tie range
    key = np.column_stack([pts, vals])
    order = np.lexsort(key.T[::-1])  # stable: a run of equal rows starts at its first one
    new = np.ones(len(key), dtype=bool)
    new[1:] = np.any(key[order[1:]] != key[order[:-1]], axis=1)
    keep = np.sort(order[new])
    P, W = np.ascontiguousarray(pts[keep]), np.ascontiguousarray(vals[keep])
    j, sq, tie = _nearest_kernel(P, X, TIE_REL)
    out = W[j]
    rows = np.flatnonzero(tie)
    if len(rows):
        rows = rows[_tie_partners(P, X, rows, j, sq, TIE_REL, W, True)[1] > 0]
    if len(rows):
        out[rows] = vals[cKDTree(pts).query(X[rows])[1]]
    return out


@njit(cache=True)
def _tie_partners(pts, X, rows, idx, best, rel, vals, by_value):
    """Per row q of ``rows``: the first point other than idx[q] within ``_nearest_kernel``'s tie
    range of best[q] (its squared distance, the same sums), and how many such points there are;
    with ``by_value`` only the points whose value (``vals``) differs from vals[idx[q]]."""
    M, B = len(pts), NEAREST_BLOCK
    nb = (M + B - 1) // B
    lo, hi = block_boxes(pts, B)
    other = np.full(len(rows), -1, dtype=np.int64)
    count = np.zeros(len(rows), dtype=np.int64)
    for r in range(len(rows)):
        q = rows[r]
        x0, x1, x2 = X[q, 0], X[q, 1], X[q, 2]
        bj, lim = idx[q], best[q] * (1.0 + rel) + 1e-300
        for k in range(nb):
            if box_gap_sq(lo, hi, k, x0, x1, x2) * (1.0 - 1e-9) > best[q] * (1.0 + 2.0 * rel) + 1e-300:
                continue
            for i in range(k * B, min(M, k * B + B)):
                if i == bj or (by_value and vals[i] == vals[bj]):
                    continue
                d0, d1, d2 = x0 - pts[i, 0], x1 - pts[i, 1], x2 - pts[i, 2]
                if d0 * d0 + d1 * d1 + d2 * d2 <= lim:
                    if count[r] == 0:
                        other[r] = i
                    count[r] += 1
    return other, count


@njit(cache=True)
def _nearest_kernel(pts, X, rel):
    """Per row of X: the index of its nearest point (the first of equals), its squared distance,
    and whether another point's squared distance is within ``rel`` (relative; 0: equal) of it.
    The scan starts at the block of the previous row's nearest point; blocks of NEAREST_BLOCK
    consecutive points are skipped only where their box is farther than that tie range (exact)."""
    M, B = len(pts), NEAREST_BLOCK
    nb = (M + B - 1) // B
    lo, hi = block_boxes(pts, B)
    idx = np.empty(len(X), dtype=np.int64)
    out = np.empty(len(X))
    tie = np.zeros(len(X), dtype=np.bool_)
    start = 0
    for q in range(len(X)):
        x0, x1, x2 = X[q, 0], X[q, 1], X[q, 2]
        best, second, bj = np.inf, np.inf, -1
        for r in range(nb):
            k = (start + r) % nb
            if box_gap_sq(lo, hi, k, x0, x1, x2) * (1.0 - 1e-9) > best * (1.0 + 2.0 * rel) + 1e-300:
                continue  # every point of the block is beyond the tie range of the best so far
            for i in range(k * B, min(M, k * B + B)):
                d0, d1, d2 = x0 - pts[i, 0], x1 - pts[i, 1], x2 - pts[i, 2]
                sq = d0 * d0 + d1 * d1 + d2 * d2
                if sq < best or (sq == best and i < bj):
                    second, best, bj = best, sq, i
                elif sq < second:
                    second = sq
        idx[q], out[q] = bj, best
        tie[q] = second <= best * (1.0 + rel) + 1e-300
        start = bj // B if bj >= 0 else 0
    return idx, out, tie


def geodesic_barrier(VS: np.ndarray, ES: np.ndarray, ring: np.ndarray, boundary: np.ndarray,
                     sweep=None, stop: float = math.inf, stop_w: float = math.inf,
                     enough: float = 0.0, graph: tuple | None = None) -> tuple[float, float, dict]:
    """(barrier [m], width [m], route) of the side (vertices VS, local edges ES) by the Reeb
    branches of the distance from the ring, and of the arc length along that tree's skeleton
    (``SKELETON_PASSES`` times, each from the previous tree), the last one also with plane sweeps
    from its levels (``_reeb``'s ``sweep``, stopped above ``stop`` / ``stop_w``): the smallest of
    the values. Stops after a field whose barrier is at most ``enough``. A side whose first
    field's branches all need more than ``SKELETON_SKIP`` * ``stop`` is given up at once: (inf,
    inf, {}) (no field is tried after such a one, and the caller's best route, ``stop``, stays
    the best; values above ``stop`` are bounds, never exact figures, as in the plane sweeps).
    ``graph``: the side's ``side_graph``, from a caller that cuts several sides from one surface."""
    if not len(ES) or not len(boundary):
        return math.inf, math.inf, {}
    best, best_w, route = math.inf, math.inf, {}
    if graph is not None:  # the side's graph cut from the surface's (side_graph): the same arrays
        ptr, idx, weights, w = graph
        h = float(np.median(w))
        csr = (ptr, idx)
        f = side_field(VS, ES, ring, boundary, csr, weights=weights)
    else:
        w = np.linalg.norm(VS[ES[:, 0]] - VS[ES[:, 1]], axis=1)
        h = float(np.median(w))
        adjacency = _adjacency(len(VS), ES)  # one adjacency and edge length for every tree over this side
        f = side_field(VS, ES, ring, boundary, adjacency, w)
        csr = adjacency[:2]
    fields = ("geodesic",) + ("skeleton",) * SKELETON_PASSES
    for i, field in enumerate(fields):
        last = i == len(fields) - 1
        # the first tree is dropped as soon as all its branches need more than the skip below
        cap = SKELETON_SKIP * stop if i == 0 else math.inf
        tree = _reeb(VS, ES, f, sweep if last else None, min(stop, best), stop_w, last, h, csr, cap)
        if tree is None:
            break
        roots = tree["parent"] < 0
        b = float(tree["cost"][roots].min())
        if last:  # the width of the last field's routes (the nearest to cross-sections) only
            best_w = float(tree["width"][roots].min())
        if b < best:
            best = b
            route = {"how": f"{field}_sweep", "side_vertices": int(len(VS)), "levels": int(tree["levels"]),
                     "branches": int(tree["leaves"])}
        if not last:
            if best <= enough:
                break  # already no cage: the caller gives up below this
            if b > SKELETON_SKIP * min(stop, best):
                break  # bends make geodesic levels at most this much longer than sections
            f = _skeleton_field(VS, tree, 0.5 * h)
    return best, best_w, route


def _adjacency(n: int, E: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CSR vertex adjacency (ptr, neighbours) of the edges E over n vertices, and for each entry
    its index into the edges' two directions (E then E reversed), to order per-edge values alike."""
    src = np.concatenate([E[:, 0], E[:, 1]])
    dst = np.concatenate([E[:, 1], E[:, 0]])
    order = np.argsort(src, kind="stable")
    ptr = np.zeros(n + 1, dtype=np.int64)
    ptr[1:] = np.bincount(src, minlength=n)
    return np.cumsum(ptr), dst[order].astype(np.int64), order


def _csr(n: int, E: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return _adjacency(n, E)[:2]


def edge_norms(V: np.ndarray, E: np.ndarray) -> np.ndarray:
    """Length [m] of each edge, by the expression geodesic_barrier uses on a side's edges (so a
    side's lengths cut from these are the same numbers)."""
    if FAST:
        return _norms_kernel(np.ascontiguousarray(V, float), np.ascontiguousarray(E, np.int64))
    return np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)


@njit(cache=True)
def _norms_kernel(V, E):
    """``edge_norms`` in one pass (numpy's row norm adds the three squares in order)."""
    out = np.empty(len(E))
    for i in range(len(E)):
        a, b = E[i, 0], E[i, 1]
        d0, d1, d2 = V[a, 0] - V[b, 0], V[a, 1] - V[b, 1], V[a, 2] - V[b, 2]
        out[i] = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    return out


def side_graph(adjacency: tuple[np.ndarray, np.ndarray, np.ndarray], inside: np.ndarray,
               lengths: np.ndarray, side_edges: np.ndarray) -> tuple[np.ndarray, ...]:
    """The graph of one side cut from the surface's CSR ``adjacency`` (ptr, idx, eid; the order of
    Surface.adjacency, which is ``_adjacency``'s) and its edge ``lengths`` [m]: (ptr, idx in local
    ids, length per CSR entry, length per side edge), for the vertices ``inside`` (bool) and the
    side's edges ``side_edges`` (bool over the surface's edges). The same arrays as ``_adjacency``
    and ``side_field`` build from the side's own vertices and edges (the local ids keep the
    global order, and each vertex's neighbours keep theirs)."""
    ptr, idx, eid = adjacency
    local = np.cumsum(inside) - 1
    sptr, sidx, sw = _side_csr(ptr, idx, eid, inside, local, lengths)
    return sptr, sidx, sw, lengths[side_edges]


@njit(cache=True)
def _side_csr(ptr, idx, eid, inside, local, lengths):
    nv = len(inside)
    n = 0
    for v in range(nv):
        if inside[v]:
            n += 1
    sptr = np.zeros(n + 1, dtype=np.int64)
    for v in range(nv):
        if inside[v]:
            c = 0
            for p in range(ptr[v], ptr[v + 1]):
                if inside[idx[p]]:
                    c += 1
            sptr[local[v] + 1] = c
    for i in range(n):
        sptr[i + 1] += sptr[i]
    sidx = np.empty(sptr[n], dtype=np.int64)
    sw = np.empty(sptr[n])
    for v in range(nv):
        if inside[v]:
            q = sptr[local[v]]
            for p in range(ptr[v], ptr[v + 1]):
                u = idx[p]
                if inside[u]:
                    sidx[q] = local[u]
                    sw[q] = lengths[eid[p]]
                    q += 1
    return sptr, sidx, sw


@njit(cache=True)
def local_edges(E, keep, local):
    """``local[E[keep]]`` (the kept edges in local vertex ids) in one pass."""
    n = 0
    for i in range(len(keep)):
        if keep[i]:
            n += 1
    out = np.empty((n, 2), dtype=np.int64)
    j = 0
    for i in range(len(keep)):
        if keep[i]:
            out[j, 0], out[j, 1] = local[E[i, 0]], local[E[i, 1]]
            j += 1
    return out
