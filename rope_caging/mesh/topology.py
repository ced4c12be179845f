"""Stage 'topology' (paper §III-A): critical points of the field's Reeb graph.

Flooding from the ground G in the total order (value, vertex index) adds one vertex at a time with
its lower star. Classifying each vertex by its lower link is exact and equivalent to the paper's
face flooding: with ``arcs`` the number of lower arcs of the cyclic link, a vertex is regular for 1
arc, a saddle of multiplicity arcs-1 for 2 or more, and a tail (local maximum, T-critical) when its
whole link is lower. Each step changes the Euler characteristic of the flooded region by
1 - arcs (tails +1), which makes chi(G) - saddles + tails = 2 - 2g hold by construction.

Whether a saddle splits or merges the flooded region's boundary loops is decided by counting the
distinct components of the region below (k_lower) and above (k_upper) that the saddle's arcs touch.
When k_lower + k_upper = multiplicity + 2 this fixes splits = k_upper - 1 and merges = k_lower - 1.
Otherwise (a saddle that opens or closes a loop of the Reeb graph, at most 2g of them) we count the
boundary loops the saddle touches just below and just above its value on the actual isocurves.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ..model.results import CriticalPoint, Field
from .rings import crossing_labels
from .surface import Surface


def link_classes(surface: Surface, order: np.ndarray, is_source: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(lower arcs per vertex, whether every neighbour is lower)."""
    F = surface.faces
    v = F.reshape(-1)
    u = F[:, [1, 2, 0]].reshape(-1)
    w = F[:, [2, 0, 1]].reshape(-1)
    lu = order[u] < order[v]
    lw = order[w] < order[v]
    nv = surface.n_vertices
    arcs = np.bincount(v, weights=(lu & ~lw), minlength=nv).astype(np.int64)
    nlow = np.bincount(v, weights=lu, minlength=nv).astype(np.int64)
    deg = np.bincount(v, minlength=nv)
    arcs[is_source] = 1
    top = (nlow == deg) & ~is_source
    return arcs, top


@njit(cache=True)
def find_root(parent, x):
    """Root of x, halving the path on the way."""
    while parent[x] != x:
        parent[x] = parent[parent[x]]
        x = parent[x]
    return x


@njit(cache=True)
def _sweep(sorted_vertices, rank, nbr_ptr, nbr_idx, query):
    """Union-find sweep in increasing rank; for query vertices count the distinct components of
    the already-swept region among their earlier neighbours."""
    nv = len(rank)
    parent = np.arange(nv)
    out = np.zeros(nv, dtype=np.int64)
    roots = np.empty(nv if nv < 64 else 64, dtype=np.int64)
    for v in sorted_vertices:
        nr = 0
        for p in range(nbr_ptr[v], nbr_ptr[v + 1]):
            u = nbr_idx[p]
            if rank[u] >= rank[v]:
                continue
            ru = find_root(parent, u)
            if query[v]:
                new = True
                for q in range(nr):
                    if roots[q] == ru:
                        new = False
                        break
                if new:
                    if nr == len(roots):
                        bigger = np.empty(2 * nr, dtype=np.int64)
                        bigger[:nr] = roots
                        roots = bigger
                    roots[nr] = ru
                    nr += 1
        if query[v]:
            out[v] = nr
        for p in range(nbr_ptr[v], nbr_ptr[v + 1]):
            u = nbr_idx[p]
            if rank[u] < rank[v]:
                ru = find_root(parent, u)
                rv = find_root(parent, v)
                if ru != rv:
                    parent[ru] = rv
    return out


def _loops_touched(surface: Surface, below: np.ndarray, v: int) -> int:
    """Number of distinct isocurve loops (of the level set bounding ``below``) crossing v's edges."""
    crossed, labels = crossing_labels(surface, below)
    e = surface.edges
    inc = np.flatnonzero(((e[:, 0] == v) | (e[:, 1] == v)) & crossed)
    return len(np.unique(labels[inc]))


def critical_points(surface: Surface, field: Field) -> list[CriticalPoint]:
    """Split, merge and tail points with multiplicity, in increasing (value, index) order."""
    order = field.order
    nv = surface.n_vertices
    is_source = np.zeros(nv, dtype=bool)
    is_source[field.sources] = True
    arcs, top = link_classes(surface, order, is_source)
    if np.any((arcs == 0) & ~is_source & ~top):
        bad = int(np.flatnonzero((arcs == 0) & ~is_source & ~top)[0])
        raise RuntimeError(f"field has a local minimum outside the ground at vertex {bad}")
    saddle = (arcs >= 2) & ~is_source
    out: list[CriticalPoint] = []
    vals = field.values
    if saddle.any():
        ptr, idx = surface.neighbours_csr()
        up_sorted = np.argsort(order)
        k_low = _sweep(up_sorted, order, ptr, idx, saddle)
        rev = nv - 1 - order
        k_up = _sweep(up_sorted[::-1].copy(), rev, ptr, idx, saddle)
        for v in np.flatnonzero(saddle):
            m = int(arcs[v] - 1)
            kl, ku = int(k_low[v]), int(k_up[v])
            if kl + ku == m + 2:
                splits, merges = ku - 1, kl - 1
            else:
                d_below = _loops_touched(surface, order < order[v], int(v))
                d_above = _loops_touched(surface, order <= order[v], int(v))
                delta = d_above - d_below
                splits, merges = (m + delta) // 2, (m - delta) // 2
            if splits:
                out.append(CriticalPoint(int(v), float(vals[v]), "split", splits))
            if merges:
                out.append(CriticalPoint(int(v), float(vals[v]), "merge", merges))
    for v in np.flatnonzero(top):
        out.append(CriticalPoint(int(v), float(vals[v]), "tail", 1))
    out.sort(key=lambda c: (order[c.vertex], c.kind))
    return out
