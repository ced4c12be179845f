"""Connectivity and differential quantities of a closed, oriented triangle mesh.

Everything the later stages need in constant time per element, as flat numpy arrays:
edges, face-edge and edge-face incidence, corner angles, the cyclic fan of faces around each
vertex, and area-weighted vertex normals. Lengths are in the mesh's units (metres).

Structure derived from these on demand (edge lengths, the edge index, the vertex adjacency, the
face grid, the vertices by x) is a :class:`derived` property of the Surface, computed once; what
an upper layer derives (the solid's H1 basis) is kept through :meth:`Surface.cached`.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Callable, Generic, TypeVar, overload

import numpy as np
from numba import njit

from ..model import libm
from ..model.errors import MeshError
from .grid import FaceGrid, face_grid

T = TypeVar("T")


class derived(Generic[T]):
    """A read-only property computed on first use and kept in the instance's ``__dict__`` (so it
    works on frozen dataclasses). Unlike ``functools.cached_property`` before Python 3.12 it takes
    no lock shared by all instances: plans in concurrent threads never wait on each other's
    surfaces; two threads may compute the same value at once and one result is kept."""

    def __init__(self, fn: Callable[[Any], T]) -> None:
        self.fn = fn
        self.name = fn.__name__
        self.__doc__ = fn.__doc__

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    @overload
    def __get__(self, obj: None, cls: type) -> derived[T]: ...
    @overload
    def __get__(self, obj: object, cls: type) -> T: ...

    def __get__(self, obj, cls=None):
        if obj is None:
            return self
        d = obj.__dict__
        if self.name not in d:
            d.setdefault(self.name, self.fn(obj))
        return d[self.name]


@dataclass(frozen=True)
class Surface:
    vertices: np.ndarray  # (V, 3) float64
    faces: np.ndarray  # (F, 3) int64, counter-clockwise seen from outside
    edges: np.ndarray  # (E, 2) int64, edges[e, 0] < edges[e, 1]
    face_edges: np.ndarray  # (F, 3): face_edges[f, k] joins faces[f, k] and faces[f, (k+1)%3]
    edge_faces: np.ndarray  # (E, 2) the two faces on each edge
    corner_angles: np.ndarray  # (F, 3) interior angle at faces[f, k] [rad]
    face_normals: np.ndarray  # (F, 3) outward unit normals
    face_areas: np.ndarray  # (F,)
    vertex_normals: np.ndarray  # (V, 3) outward, area weighted, unit
    fan_ptr: np.ndarray  # (V+1,) CSR offsets into fan_faces
    fan_faces: np.ndarray  # faces around each vertex in counter-clockwise order
    angle_sum: np.ndarray  # (V,) total surface angle at each vertex [rad]
    mean_edge_length: float

    @property
    def n_vertices(self) -> int:
        return len(self.vertices)

    @property
    def euler(self) -> int:
        return len(self.vertices) - len(self.edges) + len(self.faces)

    @property
    def genus(self) -> int:
        return (2 - self.euler) // 2

    def neighbours_csr(self) -> tuple[np.ndarray, np.ndarray]:
        """(ptr, idx): each vertex's neighbours, as a CSR adjacency."""
        ptr, idx, _ = self.adjacency
        return ptr, idx

    @derived
    def adjacency(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ptr, idx, eid) int64: vertex v's neighbours ``idx[ptr[v]:ptr[v+1]]`` and the edges
        to them ``eid[ptr[v]:ptr[v+1]]``, as a CSR adjacency."""
        e = self.edges
        src = np.concatenate([e[:, 0], e[:, 1]])
        dst = np.concatenate([e[:, 1], e[:, 0]])
        eid = np.concatenate([np.arange(len(e)), np.arange(len(e))])
        order = np.argsort(src, kind="stable")
        ptr = np.zeros(self.n_vertices + 1, dtype=np.int64)
        np.add.at(ptr, src + 1, 1)
        return np.cumsum(ptr), dst[order].astype(np.int64), eid[order].astype(np.int64)

    @derived
    def edge_lengths(self) -> np.ndarray:
        """(E,) length of each edge [m]."""
        d = self.vertices[self.edges[:, 1]] - self.vertices[self.edges[:, 0]]
        return np.sqrt(np.einsum("ij,ij->i", d, d))

    @derived
    def _edge_keys(self) -> tuple[np.ndarray, np.ndarray]:
        """(sorted keys lo * V + hi, edge id of each sorted key)."""
        keys = self.edges[:, 0] * self.n_vertices + self.edges[:, 1]
        # build_surface sorts edges by lo * V + hi; do not rely on it
        order = np.arange(len(keys)) if np.all(keys[1:] > keys[:-1]) else np.argsort(keys)
        return keys[order], order

    @derived
    def face_grid(self) -> FaceGrid:
        """A uniform grid over the faces (segment-surface queries)."""
        return face_grid(self.vertices, self.faces, self.mean_edge_length)

    @derived
    def x_order(self) -> tuple[np.ndarray, np.ndarray]:
        """(order, xs): the vertex ids sorted by x (stable) and their x [m] (box queries)."""
        order = np.argsort(self.vertices[:, 0], kind="stable")
        return order, self.vertices[order, 0]

    def cached(self, key: str, make: Callable[[Surface], T]) -> T:
        """``make(self)``, computed once per surface and key: structure an upper layer derives
        from the surface (the solid's H1 basis of cage/linking.py) kept with it, without the mesh
        layer importing that layer."""
        store = self.__dict__.setdefault("_cached", {})
        if key not in store:
            store.setdefault(key, make(self))
        return store[key]

    def edge_ids(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Edge ids of the vertex pairs (a[i], b[i]), either order (ValueError if one is no edge)."""
        keys, order = self._edge_keys
        k = np.minimum(a, b) * self.n_vertices + np.maximum(a, b)
        i = np.minimum(np.searchsorted(keys, k), len(keys) - 1)
        if np.any(keys[i] != k):
            raise ValueError("vertex pairs that are not edges")
        return order[i]


def build_surface(vertices: np.ndarray, faces: np.ndarray, fast: bool = True) -> Surface:
    """Build the connectivity of a closed 2-manifold; raise MeshError if it is not one.

    ``fast`` (prepare passes ``stretch.FAST``): by three kernels in linear time (edges bucketed by
    their lower vertex, fans walked through each edge's other face) doing the reference numpy
    code's arithmetic in its order, so every array is the same to the last bit (test_speedups);
    False runs the numpy reference."""
    V = np.ascontiguousarray(vertices, dtype=np.float64)
    F = np.ascontiguousarray(faces, dtype=np.int64)
    if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3:
        raise MeshError(f"vertices must be (n, 3) and faces (m, 3), not {V.shape} and {F.shape}")
    if F.size and (F.min() < 0 or F.max() >= len(V)):
        raise MeshError(f"face vertex indices outside 0..{len(V) - 1}")
    # a face that repeats a vertex (never closed and manifold) is left to the reference's checks
    repeats = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 2] == F[:, 0])
    if not fast or not len(F) or repeats.any():
        return _build_reference(V, F)
    nv = len(V)
    edges, face_edges, edge_faces, boundary, non_manifold, misoriented = _edge_kernel(F, nv)
    if boundary or non_manifold:
        raise MeshError(f"not a closed 2-manifold: {boundary} boundary edges, {non_manifold} "
                        "non-manifold edges")
    if misoriented:
        raise MeshError("faces are not consistently oriented")
    cross, dbl, corner, angle_sum, vn = _geometry_kernel(V, F)
    face_normals = _face_normals(cross, dbl, face_edges, edge_faces)
    ln = np.linalg.norm(vn, axis=1)
    ln[ln == 0] = 1.0
    vn /= ln[:, None]
    fan_ptr, fan_faces, several = _fan_kernel(F, nv, face_edges, edge_faces)
    if several:
        raise MeshError(f"{several} non-manifold vertices (their faces form several fans)")
    mean_edge = float(np.linalg.norm(V[edges[:, 0]] - V[edges[:, 1]], axis=1).mean())
    return Surface(V, F, edges, face_edges, edge_faces, corner, face_normals, dbl / 2.0, vn,
                   fan_ptr, fan_faces, angle_sum, mean_edge)


def edge_table(F: np.ndarray, nv: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, int, int]:
    """The edges of triangles F (m, 3) over vertices 0..nv-1 in linear time: (edges (E, 2) in
    np.unique's order of lo * nv + hi, face_edges (m, 3), edge_faces (E, 2; -1 where an edge has
    one face), boundary, non_manifold, misoriented: the numbers of edges used once, more than
    twice, and not once in each direction)."""
    return _edge_kernel(np.ascontiguousarray(F, dtype=np.int64), int(nv))


def _face_normals(cross: np.ndarray, dbl: np.ndarray, face_edges: np.ndarray,
                  edge_faces: np.ndarray) -> np.ndarray:
    """Outward unit normals from the faces' cross products and their norms (``dbl``)."""
    flat = dbl <= 0
    face_normals = cross / np.where(flat, 1.0, dbl)[:, None]
    if flat.any():
        # a face with three collinear corners has no normal of its own: borrow its neighbours'
        nb = edge_faces[face_edges[flat]]  # (k, 3, 2)
        s = face_normals[nb.reshape(len(nb), -1)].sum(axis=1)
        ln = np.linalg.norm(s, axis=1, keepdims=True)
        face_normals[flat] = np.where(ln > 0, s / np.where(ln > 0, ln, 1.0), [0.0, 0.0, 1.0])
    return face_normals


def _build_reference(V: np.ndarray, F: np.ndarray) -> Surface:
    """build_surface in numpy (the reference of its kernels)."""
    nv, nf = len(V), len(F)
    # half-edges (F*3): from faces[f,k] to faces[f,k+1]
    hs = F.reshape(-1)
    ht = F[:, [1, 2, 0]].reshape(-1)
    lo = np.minimum(hs, ht)
    hi = np.maximum(hs, ht)
    key = lo * nv + hi
    uniq, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
    if np.any(counts != 2):
        bad = int(np.sum(counts == 1)), int(np.sum(counts > 2))
        raise MeshError(f"not a closed 2-manifold: {bad[0]} boundary edges, {bad[1]} non-manifold edges")
    edges = np.stack([uniq // nv, uniq % nv], axis=1)
    face_edges = inv.reshape(nf, 3)
    # orientation: each edge must be used once in each direction
    fwd = hs < ht
    n_fwd = np.bincount(inv, weights=fwd, minlength=len(uniq))
    if np.any(n_fwd != 1):
        raise MeshError("faces are not consistently oriented")
    order = np.argsort(inv, kind="stable")
    edge_faces = (order // 3).reshape(-1, 2)

    p0, p1, p2 = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    cross = np.cross(p1 - p0, p2 - p0)
    dbl = np.linalg.norm(cross, axis=1)
    face_normals = _face_normals(cross, dbl, face_edges, edge_faces)
    corner = np.empty((nf, 3))
    for k in range(3):
        a = V[F[:, (k + 1) % 3]] - V[F[:, k]]
        b = V[F[:, (k + 2) % 3]] - V[F[:, k]]
        corner[:, k] = libm.atan2(np.linalg.norm(np.cross(a, b), axis=1), np.einsum("ij,ij->i", a, b))
    vn = np.zeros((nv, 3))
    for k in range(3):
        np.add.at(vn, F[:, k], cross)  # area weighted (|cross| = 2 area)
    ln = np.linalg.norm(vn, axis=1)
    ln[ln == 0] = 1.0
    vn /= ln[:, None]
    angle_sum = np.bincount(F.reshape(-1), weights=corner.reshape(-1), minlength=nv)

    fan_ptr, fan_faces = _fans(F, nv)
    mean_edge = float(np.linalg.norm(V[edges[:, 0]] - V[edges[:, 1]], axis=1).mean())
    return Surface(V, F, edges, face_edges, edge_faces, corner, face_normals, dbl / 2.0, vn,
                   fan_ptr, fan_faces, angle_sum, mean_edge)


def _fans(F: np.ndarray, nv: int) -> tuple[np.ndarray, np.ndarray]:
    """Faces around each vertex in counter-clockwise order (CSR), for a closed oriented mesh.

    At corner (f, k) with vertex v, the face turns v's link from faces[f,k+1] to faces[f,k+2];
    the next face counter-clockwise is the one whose link starts at faces[f,k+2]."""
    nf = len(F)
    v = F.reshape(-1)
    u = F[:, [1, 2, 0]].reshape(-1)  # link start
    w = F[:, [2, 0, 1]].reshape(-1)  # link end
    corner_face = np.repeat(np.arange(nf), 3)
    # map (v, link start) -> corner id
    key_start = v * nv + u
    order = np.argsort(key_start)
    sorted_keys = key_start[order]
    nxt_key = v * nv + w
    pos = np.searchsorted(sorted_keys, nxt_key)
    if np.any(pos >= len(sorted_keys)) or np.any(sorted_keys[np.minimum(pos, len(pos) - 1)] != nxt_key):
        raise MeshError("a vertex is not manifold (its faces do not form one fan)")
    nxt = order[pos]  # corner -> next corner around the same vertex
    deg = np.bincount(v, minlength=nv)
    ptr = np.zeros(nv + 1, dtype=np.int64)
    ptr[1:] = np.cumsum(deg)
    # walk each vertex's cycle; vectorised over vertices, deg steps at most
    first = np.full(nv, -1, dtype=np.int64)
    first[v[::-1]] = np.arange(len(v))[::-1]  # the lowest corner id of each vertex
    out = np.empty(len(v), dtype=np.int64)
    cur = first.copy()
    maxdeg = int(deg.max())
    alive = np.arange(nv)
    visits = np.zeros(len(v), dtype=np.int64)
    for step in range(maxdeg):
        alive = alive[deg[alive] > step]
        visits[cur[alive]] += 1
        out[ptr[alive] + step] = corner_face[cur[alive]]
        cur[alive] = nxt[cur[alive]]
    # one walk of deg steps must visit every corner of the vertex once: one fan per vertex
    if np.any(visits != 1):
        bad = len(np.unique(v[visits != 1]))
        raise MeshError(f"{bad} non-manifold vertices (their faces form several fans)")
    return ptr, out


@njit(cache=True)
def _edge_kernel(F, nv):
    """The edges of a triangle mesh, numbered in (lo, hi) order as np.unique numbers the keys
    lo * nv + hi, with each face's edges and each edge's two faces (in half-edge order).

    Returns (edges, face_edges, edge_faces, boundary, non_manifold, misoriented): the counts of
    edges used once, more than twice, and not once in each direction; an edge's faces are its
    first two half-edges' (-1 for an edge used once)."""
    nf = F.shape[0]
    n = 3 * nf
    start = np.zeros(nv + 1, dtype=np.int64)
    for f in range(nf):
        for k in range(3):
            a = F[f, k]
            b = F[f, (k + 1) % 3]
            start[min(a, b) + 1] += 1
    for v in range(nv):
        start[v + 1] += start[v]
    fill = start[:-1].copy()
    half = np.empty(n, dtype=np.int64)  # half-edge ids by lo, ascending within a lo
    other = np.empty(n, dtype=np.int64)  # their hi
    up = np.empty(n, dtype=np.bool_)  # whether they run from lo to hi
    for h in range(n):
        a = F[h // 3, h % 3]
        b = F[h // 3, (h % 3 + 1) % 3]
        lo = min(a, b)
        half[fill[lo]] = h
        other[fill[lo]] = max(a, b)
        up[fill[lo]] = a < b
        fill[lo] += 1
    # within a lo, a stable sort by hi: insertion sort for the few edges of most vertices
    for v in range(nv):
        a0, a1 = start[v], start[v + 1]
        if a1 - a0 > 32:
            o = np.argsort(other[a0:a1], kind="mergesort")
            half[a0:a1] = half[a0:a1][o]
            other[a0:a1] = other[a0:a1][o]
            up[a0:a1] = up[a0:a1][o]
            continue
        for i in range(a0 + 1, a1):
            h, w, u = half[i], other[i], up[i]
            j = i - 1
            while j >= a0 and other[j] > w:
                half[j + 1] = half[j]
                other[j + 1] = other[j]
                up[j + 1] = up[j]
                j -= 1
            half[j + 1] = h
            other[j + 1] = w
            up[j + 1] = u
    first = np.zeros(n + 1, dtype=np.bool_)  # where a run of equal (lo, hi) starts
    n_edges = 0
    for v in range(nv):
        if start[v] < start[v + 1]:
            first[start[v]] = True
    for i in range(n):
        if i > 0 and other[i] != other[i - 1]:
            first[i] = True
        n_edges += first[i]
    first[n] = True
    face_edges = np.empty((nf, 3), dtype=np.int64)
    edges = np.empty((n_edges, 2), dtype=np.int64)
    edge_faces = np.full((n_edges, 2), -1, dtype=np.int64)
    boundary = 0
    non_manifold = 0
    misoriented = 0
    e = 0
    v = 0
    i = 0
    while i < n:
        while start[v + 1] <= i:
            v += 1
        j = i + 1
        while not first[j]:
            j += 1
        if j - i == 1:
            boundary += 1
        elif j - i > 2:
            non_manifold += 1
        edges[e, 0] = v
        edges[e, 1] = other[i]
        fwd = 0
        for r in range(i, j):
            h = half[r]
            face_edges[h // 3, h % 3] = e
            fwd += up[r]
        if fwd != 1:
            misoriented += 1
        edge_faces[e, 0] = half[i] // 3
        if j - i > 1:
            edge_faces[e, 1] = half[i + 1] // 3
        e += 1
        i = j
    return edges, face_edges, edge_faces, boundary, non_manifold, misoriented


@njit(cache=True)
def _fan_kernel(F, nv, face_edges, edge_faces):
    """Faces round each vertex counter-clockwise (CSR), each fan from the vertex's lowest corner,
    as _fans walks it; returns (ptr, fan_faces, vertices whose faces form several fans)."""
    nf = F.shape[0]
    n = 3 * nf
    deg = np.zeros(nv, dtype=np.int64)
    first = np.full(nv, -1, dtype=np.int64)
    for c in range(n):
        v = F[c // 3, c % 3]
        deg[v] += 1
        if first[v] < 0:
            first[v] = c
    ptr = np.zeros(nv + 1, dtype=np.int64)
    for v in range(nv):
        ptr[v + 1] = ptr[v] + deg[v]
    out = np.empty(n, dtype=np.int64)
    seen = np.zeros(n, dtype=np.bool_)
    bad = 0
    for v in range(nv):
        c = first[v]
        ok = True
        for step in range(deg[v]):
            if seen[c]:
                ok = False
            seen[c] = True
            f = c // 3
            k = c % 3
            out[ptr[v] + step] = f
            # the next corner round v is the twin of the face's half-edge into v
            e = face_edges[f, (k + 2) % 3]
            g = edge_faces[e, 0] if edge_faces[e, 1] == f else edge_faces[e, 1]
            for kk in range(3):
                if F[g, kk] == v:
                    c = 3 * g + kk
                    break
        if not ok:
            bad += 1
    return ptr, out, bad


@njit(cache=True)
def _geometry_kernel(V, F):
    """(cross, |cross|, corner angles, angle sums, unnormalised vertex normals) of build_surface,
    operation for operation as its numpy code computes them."""
    nf = F.shape[0]
    nv = V.shape[0]
    cross = np.empty((nf, 3))
    dbl = np.empty(nf)
    corner = np.empty((nf, 3))
    for f in range(nf):
        for k in range(3):
            p = F[f, k]
            q = F[f, (k + 1) % 3]
            r = F[f, (k + 2) % 3]
            a0 = V[q, 0] - V[p, 0]
            a1 = V[q, 1] - V[p, 1]
            a2 = V[q, 2] - V[p, 2]
            b0 = V[r, 0] - V[p, 0]
            b1 = V[r, 1] - V[p, 1]
            b2 = V[r, 2] - V[p, 2]
            c0 = a1 * b2 - a2 * b1
            c1 = a2 * b0 - a0 * b2
            c2 = a0 * b1 - a1 * b0
            s = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
            corner[f, k] = math.atan2(s, (a0 * b0 + a2 * b2) + a1 * b1)
            if k == 0:
                cross[f, 0] = c0
                cross[f, 1] = c1
                cross[f, 2] = c2
                dbl[f] = s
    vn = np.zeros((nv, 3))
    for k in range(3):
        for f in range(nf):
            v = F[f, k]
            for d in range(3):
                vn[v, d] += cross[f, d]
    angle_sum = np.zeros(nv)
    for f in range(nf):
        for k in range(3):
            angle_sum[F[f, k]] += corner[f, k]
    return cross, dbl, corner, angle_sum, vn
