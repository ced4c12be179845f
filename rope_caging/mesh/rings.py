"""Stage 'initial rings' (paper §III-B): isocurves of the field, linked into closed loops.

An isocurve at value c crosses every edge whose end values lie on both sides of c (linear
interpolation gives the crossing); inside each such face it is one segment between the face's two
crossed edges, so linking crossed edges through their faces gives closed loops. Each loop is a
sleeve (crossed edges in order, crossing parameters, faces between them) ready for stretching.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numba import njit
from scipy.sparse.csgraph import connected_components

from ..model.results import CriticalPoint
from .surface import Surface


@dataclass
class Sleeve:
    """A closed rope as crossings of edges: edge ids, parameters along edges[e,0]->edges[e,1],
    and sf[i] = the face holding crossings i and i+1."""

    edges: np.ndarray
    t: np.ndarray
    faces: np.ndarray
    isovalue: float = 0.0
    source: str = "isocurve"  # where the seed came from: "isocurve" | "homology"

    def points(self, surface: Surface) -> np.ndarray:
        a = surface.vertices[surface.edges[self.edges, 0]]
        b = surface.vertices[surface.edges[self.edges, 1]]
        return a + self.t[:, None] * (b - a)


def crossing_labels(surface: Surface, below: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Loops of the level set separating ``below`` vertices from the others.

    Returns (crossed edge mask (E,), loop label per edge (E,), meaningful where crossed)."""
    E = surface.edges
    crossed = below[E[:, 0]] != below[E[:, 1]]
    fb = below[surface.faces].sum(axis=1)
    mixed = (fb == 1) | (fb == 2)
    fe = surface.face_edges[mixed]
    c = crossed[fe]  # exactly two crossed edges per mixed face
    pairs = fe[c].reshape(-1, 2)
    ne = len(E)
    g = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(ne, ne))
    _, labels = connected_components(g, directed=False)
    return crossed, labels


@njit(cache=True)
def _walk_loop(e0, crossed, seen, edge_faces, face_edges, out_e, out_f, k):
    """Walk the loop of crossed edges from edge e0 through its faces into out_e, out_f from
    position k (marking its edges seen); returns the position after it."""
    e = e0
    f = edge_faces[e0, 0]
    while True:
        seen[e] = True
        # the other crossed edge of face f
        nxt = -1
        for j in range(3):
            c = face_edges[f, j]
            if c != e and crossed[c]:
                nxt = c
        out_e[k] = e
        out_f[k] = f
        k += 1
        if nxt == e0 or nxt < 0:
            return k
        e = nxt
        f = edge_faces[e, 1] if edge_faces[e, 0] == f else edge_faces[e, 0]


@njit(cache=True)
def link_loops(crossed, edge_faces, face_edges):
    """Walk the crossed edges through their faces into ordered loops (CSR)."""
    ne = len(crossed)
    seen = np.zeros(ne, dtype=np.bool_)
    total = 0
    for e in range(ne):
        if crossed[e]:
            total += 1
    out_e = np.empty(total, dtype=np.int64)
    out_f = np.empty(total, dtype=np.int64)
    ptr = np.zeros(total + 1, dtype=np.int64)
    nloops = 0
    k = 0
    for e0 in range(ne):
        if not crossed[e0] or seen[e0]:
            continue
        k = _walk_loop(e0, crossed, seen, edge_faces, face_edges, out_e, out_f, k)
        nloops += 1
        ptr[nloops] = k
    return out_e, out_f, ptr[: nloops + 1]


def _off_vertex_values(values: np.ndarray, c: float, eps: float, sorted_values: bool = False
                       ) -> float:
    """Nudge c off the vertex values (by 3.1 eps, at most 8 times), so that every crossing of
    the isocurve lies strictly inside its edge. With ``sorted_values`` (``values`` sorted) only
    the values near c are looked at (``|values - c| < eps`` is monotone in each value)."""
    for _ in range(8):
        near = values
        if sorted_values:
            a, b = np.searchsorted(values, [c - 2 * eps, c + 2 * eps])
            near = values[max(a - 1, 0):b + 1]
        if not np.any(np.abs(near - c) < eps):
            break
        c += 3.1 * eps
    return c


def isocurve_sleeves(surface: Surface, values: np.ndarray, c: float) -> list[Sleeve]:
    """Closed loops of the isocurve ``values == c`` as sleeves (crossings strictly inside edges)."""
    span = float(values.max() - values.min()) or 1.0
    c = _off_vertex_values(values, c, 1e-9 * span)
    below = values < c
    E = surface.edges
    crossed = below[E[:, 0]] != below[E[:, 1]]
    if not crossed.any():
        return []
    out_e, out_f, ptr = link_loops(crossed, surface.edge_faces, surface.face_edges)
    fa, fb = values[E[out_e, 0]], values[E[out_e, 1]]
    t = (c - fa) / (fb - fa)
    sleeves = []
    for i in range(len(ptr) - 1):
        s = slice(ptr[i], ptr[i + 1])
        sleeves.append(Sleeve(out_e[s].copy(), t[s].copy(), out_f[s].copy(), float(c)))
    return sleeves


@njit(cache=True)
def _link_all(lo, hi, cs, edge_faces, face_edges):
    """link_loops for every isovalue cs[k] at once (cs sorted ascending): edge e is crossed by
    cs[k] when lo[e] < cs[k] <= hi[e] (lo, hi = the smaller and larger end value), exactly the
    edges whose ends lie on both sides of ``values < cs[k]``. Per isovalue only its crossed
    edges are visited, in increasing order, as link_loops visits them.

    Returns (edges, faces, loop offsets, first loop of each isovalue (len(cs) + 1))."""
    ne = len(lo)
    nc = len(cs)
    first = np.empty(ne, dtype=np.int64)
    last = np.empty(ne, dtype=np.int64)
    count = np.zeros(nc + 1, dtype=np.int64)
    for e in range(ne):
        first[e] = np.searchsorted(cs, lo[e], side="right")  # cs[k] > lo
        last[e] = np.searchsorted(cs, hi[e], side="right")  # cs[k] <= hi
        for k in range(first[e], last[e]):
            count[k + 1] += 1
    for k in range(nc):
        count[k + 1] += count[k]
    bucket = np.empty(count[nc], dtype=np.int64)
    fill = count[:nc].copy()
    for e in range(ne):  # edges in increasing order within each isovalue
        for k in range(first[e], last[e]):
            bucket[fill[k]] = e
            fill[k] += 1
    crossed = np.zeros(ne, dtype=np.bool_)
    seen = np.zeros(ne, dtype=np.bool_)
    out_e = np.empty(count[nc], dtype=np.int64)
    out_f = np.empty(count[nc], dtype=np.int64)
    ptr = np.zeros(count[nc] + 1, dtype=np.int64)
    loops_of = np.zeros(nc + 1, dtype=np.int64)
    nloops = 0
    k_out = 0
    for k in range(nc):
        for r in range(count[k], count[k + 1]):
            crossed[bucket[r]] = True
        for r in range(count[k], count[k + 1]):
            e0 = bucket[r]
            if seen[e0]:
                continue
            k_out = _walk_loop(e0, crossed, seen, edge_faces, face_edges, out_e, out_f, k_out)
            nloops += 1
            ptr[nloops] = k_out
        for r in range(count[k], count[k + 1]):
            crossed[bucket[r]] = False
            seen[bucket[r]] = False
        loops_of[k + 1] = nloops
    return out_e[:k_out], out_f[:k_out], ptr[: nloops + 1], loops_of


def all_isocurve_sleeves(surface: Surface, values: np.ndarray, levels: np.ndarray
                         ) -> list[Sleeve]:
    """``isocurve_sleeves`` for every level in order, concatenated: the same sleeves (same
    arrays, bit for bit), with one pass over the edges instead of one per level. Levels are
    nudged off vertex values as there (searching the sorted values near each level)."""
    span = float(values.max() - values.min()) or 1.0
    eps = 1e-9 * span
    sv = np.sort(values)
    cs = np.array([_off_vertex_values(sv, float(c), eps, sorted_values=True) for c in levels],
                  dtype=float)
    order = np.argsort(cs, kind="stable")
    E = surface.edges
    va, vb = values[E[:, 0]], values[E[:, 1]]
    out_e, out_f, ptr, loops_of = _link_all(np.minimum(va, vb), np.maximum(va, vb), cs[order],
                                            surface.edge_faces, surface.face_edges)
    per = {}
    for r, i in enumerate(order):
        per[i] = range(loops_of[r], loops_of[r + 1])
    sleeves = []
    for i, c in enumerate(cs):
        loops = per[i]
        if not len(loops):
            continue
        a, b = ptr[loops[0]], ptr[loops[-1] + 1]
        fa, fb = values[E[out_e[a:b], 0]], values[E[out_e[a:b], 1]]
        t = (c - fa) / (fb - fa)
        for L in loops:
            s = slice(ptr[L] - a, ptr[L + 1] - a)
            sleeves.append(Sleeve(out_e[a:b][s].copy(), t[s].copy(), out_f[a:b][s].copy(),
                                  float(c)))
    return sleeves


def isovalues(g_max: float, critical_values: np.ndarray, k: int) -> np.ndarray:
    """Paper eq. (1) and (2): k uniform isovalues plus the midpoint of every pair of consecutive
    critical values that no uniform isovalue separates.

    The paper tests floor(tau c_i) == floor(tau c_i+1); we test for a uniform isovalue strictly
    between them, which is the same except above k/(k+1) g_max, where the paper's test misses the
    arc below the last tail. Critical values closer than 1e-9 g_max are one level (no value lies
    between them)."""
    uniform = np.arange(1, k + 1) / (k + 1) * g_max
    if g_max <= 0:
        return uniform
    C = np.unique(np.concatenate([[0.0], np.asarray(critical_values, dtype=float)]))
    C = C[np.concatenate([[True], np.diff(C) > 1e-9 * g_max])]
    lo, hi = C[:-1], C[1:]
    between = np.searchsorted(uniform, hi, side="left") - np.searchsorted(uniform, lo, side="right")
    mids = 0.5 * (lo[between == 0] + hi[between == 0])
    return np.sort(np.concatenate([uniform, mids]))


def initial_rings(surface: Surface, values: np.ndarray, critical: list[CriticalPoint], k: int,
                  fast: bool = True) -> list[Sleeve]:
    """All loops of all isocurves of eq. (1)-(2). ``fast``: all levels in one pass
    (:func:`all_isocurve_sleeves`, the same sleeves); False: one level at a time (the pipeline
    passes stretch.FAST)."""
    cv = np.array([c.value for c in critical], dtype=float)
    levels = isovalues(float(values.max()), cv, k)
    if fast:
        return all_isocurve_sleeves(surface, values, levels)
    out: list[Sleeve] = []
    for c in levels:
        out.extend(isocurve_sleeves(surface, values, float(c)))
    return out


def sleeve_from_vertex_loop(surface: Surface, loop: list[int]) -> Sleeve:
    """A sleeve for a closed edge path v0 -> v1 -> ... (consecutive vertices adjacent): the rope
    on the path, pushed infinitesimally to one side, crosses the spokes swept counter-clockwise at
    each vertex from the incoming to the outgoing edge; those crossings sit at the vertex."""
    F, E = surface.faces, surface.edges
    nv = surface.n_vertices
    key = E[:, 0] * nv + E[:, 1]
    order = np.argsort(key)
    sorted_key = key[order]  # once, not per lookup: loops of hundreds of vertices on big meshes

    def edge_id(a: int, b: int) -> int:
        k = min(a, b) * nv + max(a, b)
        i = order[np.searchsorted(sorted_key, k)]
        if key[i] != k:
            raise ValueError(f"vertices {a} and {b} are not adjacent")
        return int(i)

    es: list[int] = []
    ts: list[float] = []
    fs: list[int] = []
    m = len(loop)
    for i in range(m):
        u, v, x = loop[i - 1], loop[i], loop[(i + 1) % m]
        edge_id(u, v)
        nxt, face_of = {}, {}
        for f in surface.fan_faces[surface.fan_ptr[v]:surface.fan_ptr[v + 1]]:
            k = int(np.flatnonzero(F[f] == v)[0])
            a = int(F[f, (k + 1) % 3])
            nxt[a] = int(F[f, (k + 2) % 3])
            face_of[a] = int(f)
        s = nxt[u]  # first spoke after u, counter-clockwise
        while s != x:
            e = edge_id(v, s)
            es.append(e)
            ts.append(0.0 if E[e, 0] == v else 1.0)
            fs.append(face_of[s])  # the face after this crossing
            s = nxt[s]
    return Sleeve(np.array(es, dtype=np.int64), np.array(ts), np.array(fs, dtype=np.int64))
