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
width the lower bound ``cage._width_low``; levels are discrete samples of the route, so a route's
barrier (its largest rope) and width are never over-estimated. A branch's cost is its largest
rope; the side's geodesic barrier is the smallest over its branches (each branch taken alone:
passing one branch may need the rope to clear the others too, so this is a lower bound of what
these routes need, never more).
"""
from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp
from numba import njit
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

LEVELS = 64  # uniform levels of the distance field on a side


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
def _find(parent, v):
    while parent[v] != v:
        parent[v] = parent[parent[v]]
        v = parent[v]
    return v


@njit(cache=True)
def _superlevel_tree(ptr, idx, f, order, n_levels, levels, lev_ptr, upper):
    """Union-find over the vertices in decreasing f. For each crossing (sorted by level, CSR
    ``lev_ptr``; ``upper`` = its endpoint with f >= level) the root of its superlevel component;
    for each (level k+1, root r) seen, the root at level k that contains it."""
    nv = len(f)
    parent = np.arange(nv)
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
                    ru, rv = _find(parent, u), _find(parent, v)
                    if ru != rv:
                        parent[ru] = rv
            pos += 1
        if k + 1 < n_levels:  # where the previous level's components went
            for j in range(lev_ptr[k + 1], lev_ptr[k + 2]):
                r = root[j]
                if mark[r] != k + 1:
                    mark[r] = k + 1
                    c_level[m] = k + 1
                    c_root[m] = r
                    p_root[m] = _find(parent, r)
                    m += 1
        for j in range(lev_ptr[k], lev_ptr[k + 1]):
            root[j] = _find(parent, upper[j])
    return root, c_level[:m], c_root[:m], p_root[:m]


def _support(P: np.ndarray, g: np.ndarray, n_groups: int, N: np.ndarray, dirs: np.ndarray
             ) -> np.ndarray:
    """Support values (G, K) of each group's points projected along its unit vector N[g] onto a
    plane, in the K in-plane directions ``dirs`` (2, K). P is sorted by group g."""
    a = np.where(np.abs(N[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    u = np.cross(N, a)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    w = np.cross(N, u)
    x = np.einsum("ij,ij->i", P, u[g])
    y = np.einsum("ij,ij->i", P, w[g])
    proj = x[:, None] * dirs[0][None, :] + y[:, None] * dirs[1][None, :]
    starts = np.flatnonzero(np.r_[True, g[1:] != g[:-1]])
    out = np.full((n_groups, dirs.shape[1]), -np.inf)
    out[g[starts]] = np.maximum.reduceat(proj, starts, axis=0)
    return out


def side_field(VS: np.ndarray, ES: np.ndarray, ring: np.ndarray, boundary: np.ndarray) -> np.ndarray:
    """Graph distance [m] over the side's edges from the ring: sources are the ``boundary``
    vertices (local ids) at their distance to the ring's nearest point."""
    n = len(VS)
    w = np.linalg.norm(VS[ES[:, 0]] - VS[ES[:, 1]], axis=1)
    d0, _ = cKDTree(ring).query(VS[boundary])
    # one virtual source joined to every boundary vertex by its distance to the ring
    rows = np.concatenate([ES[:, 0], ES[:, 1], np.full(len(boundary), n)])
    cols = np.concatenate([ES[:, 1], ES[:, 0], boundary])
    vals = np.concatenate([w, w, np.maximum(d0, 1e-300)])
    g = sp.csr_matrix((vals, (rows, cols)), shape=(n + 1, n + 1))
    f = dijkstra(g, directed=True, indices=n)[:n]
    return f


def geodesic_barrier(VS: np.ndarray, ES: np.ndarray, ring: np.ndarray, boundary: np.ndarray,
                     perim_low: float, dirs: np.ndarray, width_low) -> tuple[float, float, dict]:
    """(barrier [m], width [m], route) of the side (vertices VS, local edges ES) by the Reeb
    branches of the distance from the ring (module docstring). ``perim_low`` and ``dirs`` are the
    support-value perimeter factor and directions, ``width_low`` the width bound, of cage.py."""
    if not len(ES) or not len(boundary):
        return math.inf, math.inf, {}
    f = side_field(VS, ES, ring, boundary)
    finite = np.isfinite(f)
    fmax = float(f[finite].max()) if finite.any() else 0.0
    if fmax <= 0.0:
        return math.inf, math.inf, {}
    f = np.where(finite, f, fmax)
    levels = fmax * (np.arange(LEVELS) + 0.5) / LEVELS
    eidx, lev, t = crossing_pairs(f, levels, ES)
    if not len(eidx):
        return math.inf, math.inf, {}
    order_c = np.argsort(lev, kind="stable")
    eidx, lev, t = eidx[order_c], lev[order_c], t[order_c]
    a, b = ES[eidx, 0], ES[eidx, 1]
    up = np.where(f[b] >= levels[lev], b, a)
    lev_ptr = np.searchsorted(lev, np.arange(LEVELS + 1))
    ptr, idx = _csr(len(VS), ES)
    order_v = np.argsort(-f, kind="stable")
    root, c_lev, c_root, p_root = _superlevel_tree(ptr, idx, f, order_v, LEVELS, levels,
                                                   lev_ptr.astype(np.int64), up.astype(np.int64))
    nv = len(VS)
    key = lev.astype(np.int64) * nv + root
    ukey, g = np.unique(key, return_inverse=True)
    G = len(ukey)
    P = VS[a] + t[:, None] * (VS[b] - VS[a])
    D = VS[up] - VS[np.where(up == a, b, a)]
    D /= np.maximum(np.linalg.norm(D, axis=1, keepdims=True), 1e-300)
    order_g = np.argsort(g, kind="stable")
    g, P, D = g[order_g], P[order_g], D[order_g]
    cnt = np.bincount(g, minlength=G).astype(float)
    c = np.column_stack([np.bincount(g, P[:, i], G) for i in range(3)]) / cnt[:, None]
    Q = P - c[g]
    cov = np.zeros((G, 3, 3))
    for i in range(3):
        for j in range(i, 3):
            cov[:, i, j] = cov[:, j, i] = np.bincount(g, Q[:, i] * Q[:, j], G)
    n_fit = np.linalg.eigh(cov)[1][:, :, 0]
    grad = np.column_stack([np.bincount(g, D[:, i], G) for i in range(3)])
    gn = np.linalg.norm(grad, axis=1, keepdims=True)
    n_grad = np.where(gn > 1e-12, grad / np.maximum(gn, 1e-300), n_fit)
    val = np.full(G, math.inf)
    wid = np.full(G, math.inf)
    for N in (n_fit, n_grad):
        sup = _support(Q, g, G, N, dirs)
        val = np.minimum(val, perim_low * sup.sum(axis=1))
        wid = np.minimum(wid, width_low(sup.T))
    # the tree: each group's parent group at the level below
    glev = ukey // nv
    par = np.full(G, -1, dtype=np.int64)
    ck = c_lev * nv + c_root
    pk = (c_lev - 1) * nv + p_root
    ci = np.searchsorted(ukey, ck)
    pi = np.searchsorted(ukey, pk)
    ok = (ci < G) & (pi < G)
    ok[ok] &= (ukey[ci[ok]] == ck[ok]) & (ukey[pi[ok]] == pk[ok])
    par[ci[ok]] = pi[ok]
    cost, cost_w = val.copy(), wid.copy()
    child, child_w = np.full(G, math.inf), np.full(G, math.inf)
    leaves = 0
    for k in range(LEVELS - 1, -1, -1):  # from the tips down: cost = max(own, best child)
        sel = np.flatnonzero(glev == k)
        if not len(sel):
            continue
        leaf = ~np.isfinite(child[sel])
        leaves += int(leaf.sum())
        cost[sel] = np.where(leaf, val[sel], np.maximum(val[sel], child[sel]))
        cost_w[sel] = np.where(~np.isfinite(child_w[sel]), wid[sel], np.maximum(wid[sel], child_w[sel]))
        p = par[sel]
        has = p >= 0
        np.minimum.at(child, p[has], cost[sel][has])
        np.minimum.at(child_w, p[has], cost_w[sel][has])
    roots = par < 0
    best = float(cost[roots].min())
    best_w = float(cost_w[roots].min())
    return best, best_w, {"how": "geodesic_sweep", "side_vertices": int(len(VS)),
                          "levels": LEVELS, "branches": leaves, "field_max": fmax}


def _csr(n: int, E: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    src = np.concatenate([E[:, 0], E[:, 1]])
    dst = np.concatenate([E[:, 1], E[:, 0]])
    order = np.argsort(src, kind="stable")
    ptr = np.zeros(n + 1, dtype=np.int64)
    np.add.at(ptr, src + 1, 1)
    return np.cumsum(ptr), dst[order].astype(np.int64)
