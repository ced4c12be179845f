"""Homology of the surface: short closed edge loops whose classes form a basis of H1(surface),
and seeds from them that reach every handle whatever the object's pose (DESIGN §6).

The isocurves of the field from the ground miss a handle whose meridian is no isocurve (a torus
lying flat). Every handle, however, carries loops of the surface's first homology, and the rope
engine stretches any closed edge path; so a homology basis gives seeds for all handles.

Method (after Erickson & Whittlesey, "Greedy optimal homotopy and homology generators", SODA 2005):

- one tree-cotree decomposition (a BFS spanning tree T0 of the vertices, a spanning tree C0 of the
  dual graph across the edges outside T0) leaves 2g edges; each closes a dual loop D_i, and the
  parities of a cycle's crossings with D_1..D_2g are its class in H1(surface; Z2) (the
  intersection form is non-degenerate, so the parities determine the class);
- from a few roots x (farthest-point samples), the shortest-path tree T_x gives one candidate per
  edge uv outside it, the loop x ~> u -> v ~> x of length d(u) + w(uv) + d(v), whose class is a
  prefix XOR along T_x; the shortest candidates independent over Z2 are taken greedily (a matroid:
  greedy is optimal among the candidates; with every vertex as a root it is the shortest basis);
- each chosen loop is returned as its simple cycle (the common tail to the root dropped: the same
  free homotopy class), a list of vertex ids.

Z2-independent classes are independent over Q too, so 2g of them span H1(surface; Q), and their
images span H1(solid; Q) and H1(complement; Q); that is all linking numbers need (both groups are
free for a solid in R^3).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numba import njit
from scipy.sparse.csgraph import dijkstra

from .rings import Sleeve, sleeve_from_vertex_loop
from .surface import Surface


@dataclass(frozen=True)
class HomologyLoop:
    """A closed edge path on the surface: ``vertices`` in order (first not repeated), its length
    [m] and its class in H1(surface; Z2) as bits packed into uint64 words."""

    vertices: np.ndarray
    length: float
    z2: np.ndarray


@njit(cache=True)
def _bfs_tree(ptr, idx, eid, nv):
    """Edges of a BFS spanning tree of the vertex graph from vertex 0 (tree[e] = True)."""
    ne = 0
    for k in range(len(eid)):
        if eid[k] + 1 > ne:
            ne = eid[k] + 1
    tree = np.zeros(ne, dtype=np.bool_)
    seen = np.zeros(nv, dtype=np.bool_)
    q = np.empty(nv, dtype=np.int64)
    q[0] = 0
    seen[0] = True
    h, t = 0, 1
    while h < t:
        v = q[h]
        h += 1
        for k in range(ptr[v], ptr[v + 1]):
            u = idx[k]
            if not seen[u]:
                seen[u] = True
                tree[eid[k]] = True
                q[t] = u
                t += 1
    return tree


@njit(cache=True)
def _dual_tree(face_edges, edge_faces, blocked):
    """BFS spanning tree of the dual graph across edges not ``blocked``: per face its parent face,
    the edge crossed to reach it, and its depth; cotree[e] = True for the crossed edges."""
    nf = len(face_edges)
    parent = np.full(nf, -1, dtype=np.int64)
    via = np.full(nf, -1, dtype=np.int64)
    depth = np.full(nf, -1, dtype=np.int64)
    cotree = np.zeros(len(edge_faces), dtype=np.bool_)
    q = np.empty(nf, dtype=np.int64)
    q[0] = 0
    depth[0] = 0
    h, t = 0, 1
    while h < t:
        f = q[h]
        h += 1
        for j in range(3):
            e = face_edges[f, j]
            if blocked[e]:
                continue
            g = edge_faces[e, 0] if edge_faces[e, 1] == f else edge_faces[e, 1]
            if depth[g] < 0:
                depth[g] = depth[f] + 1
                parent[g] = f
                via[g] = e
                cotree[e] = True
                q[t] = g
                t += 1
    return parent, via, depth, cotree


@njit(cache=True)
def _cocycle_codes(leftover, edge_faces, parent, via, depth, ne, words):
    """code[e] = bits i for which edge e lies on the dual loop D_i of leftover edge i."""
    code = np.zeros((ne, words), dtype=np.uint64)
    for i in range(len(leftover)):
        w = i // 64
        bit = np.uint64(1) << np.uint64(i % 64)
        e0 = leftover[i]
        code[e0, w] ^= bit
        a = edge_faces[e0, 0]
        b = edge_faces[e0, 1]
        while a != b:
            if depth[a] >= depth[b]:
                code[via[a], w] ^= bit
                a = parent[a]
            else:
                code[via[b], w] ^= bit
                b = parent[b]
    return code


@njit(cache=True)
def _prefix_codes(order, pred, pred_edge, code):
    """XOR of the codes along the tree path from the root to every vertex (parents first)."""
    nv, words = len(pred), code.shape[1]
    P = np.zeros((nv, words), dtype=np.uint64)
    for k in range(len(order)):
        v = order[k]
        p = pred[v]
        if p < 0:
            continue
        e = pred_edge[v]
        for w in range(words):
            P[v, w] = P[p, w] ^ code[e, w]
    return P


def _edge_ids(surface: Surface, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Edge ids of vertex pairs (edges are sorted by lo * V + hi, see surface.build_surface)."""
    nv = surface.n_vertices
    keys = surface.edges[:, 0] * nv + surface.edges[:, 1]
    k = np.minimum(a, b) * nv + np.maximum(a, b)
    i = np.searchsorted(keys, k)
    if np.any(i >= len(keys)) or np.any(keys[np.minimum(i, len(keys) - 1)] != k):
        raise ValueError("vertex pairs that are not edges")
    return i


def _adjacency(surface: Surface) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    e = surface.edges
    src = np.concatenate([e[:, 0], e[:, 1]])
    dst = np.concatenate([e[:, 1], e[:, 0]])
    eid = np.concatenate([np.arange(len(e)), np.arange(len(e))])
    order = np.argsort(src, kind="stable")
    ptr = np.zeros(surface.n_vertices + 1, dtype=np.int64)
    np.add.at(ptr, src + 1, 1)
    return np.cumsum(ptr), dst[order].astype(np.int64), eid[order].astype(np.int64)


def cocycle_codes(surface: Surface) -> np.ndarray:
    """(E, words) uint64: bit i of edge e is set when e crosses the dual loop D_i of a tree-cotree
    decomposition; the XOR over a cycle's edges is its class in H1(surface; Z2)."""
    g2 = 2 * surface.genus
    words = max(1, -(-g2 // 64))
    ptr, idx, eid = _adjacency(surface)
    tree = _bfs_tree(ptr, idx, eid, surface.n_vertices)
    parent, via, depth, cotree = _dual_tree(surface.face_edges, surface.edge_faces, tree)
    leftover = np.flatnonzero(~tree & ~cotree)
    if len(leftover) != g2 or np.any(depth < 0):
        raise ValueError(f"tree-cotree left {len(leftover)} edges, expected 2g = {g2}")
    return _cocycle_codes(leftover.astype(np.int64), surface.edge_faces, parent, via, depth,
                          len(surface.edges), words)


def _lengths(surface: Surface) -> np.ndarray:
    V, E = surface.vertices, surface.edges
    return np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1)


def _candidates(surface: Surface, code: np.ndarray, roots: int):
    """Per root: the shortest candidate loop of every Z2 class met. Yields, over all roots,
    (lasso length, class bytes, root index, edge id), and the per-root predecessor arrays."""
    E = surface.edges
    nv = surface.n_vertices
    w = _lengths(surface)
    graph = sp.csr_matrix((np.concatenate([w, w]), (np.concatenate([E[:, 0], E[:, 1]]),
                                                     np.concatenate([E[:, 1], E[:, 0]]))),
                          shape=(nv, nv))
    c = surface.vertices.mean(axis=0)
    root = int(np.argmax(np.linalg.norm(surface.vertices - c, axis=1)))
    nearest = np.full(nv, np.inf)
    preds, found = [], []
    for r in range(roots):
        d, pred = dijkstra(graph, directed=False, indices=root, return_predecessors=True)
        pred = pred.astype(np.int64)
        pred[pred < 0] = -1
        order = np.argsort(d, kind="stable")
        has = pred >= 0
        pred_edge = np.full(nv, -1, dtype=np.int64)
        pred_edge[has] = _edge_ids(surface, np.flatnonzero(has), pred[has])
        P = _prefix_codes(order.astype(np.int64), pred, pred_edge, code)
        intree = np.zeros(len(E), dtype=bool)
        intree[pred_edge[has]] = True
        cand = np.flatnonzero(~intree)
        cls = P[E[cand, 0]] ^ P[E[cand, 1]] ^ code[cand]
        nz = cls.any(axis=1)
        cand, cls = cand[nz], cls[nz]
        lasso = d[E[cand, 0]] + d[E[cand, 1]] + w[cand]
        srt = np.argsort(lasso, kind="stable")
        cand, cls, lasso = cand[srt], cls[srt], lasso[srt]
        # the first (shortest) candidate of each class is the only one greedy can take
        view = np.ascontiguousarray(cls).view(np.dtype((np.void, cls.dtype.itemsize * cls.shape[1])))
        _, first = np.unique(view.ravel(), return_index=True)
        for i in np.sort(first):
            found.append((float(lasso[i]), cls[i].tobytes(), r, int(cand[i])))
        preds.append(pred)
        nearest = np.minimum(nearest, d)
        if not np.isfinite(nearest).all():
            raise ValueError("surface is not connected")
        root = int(np.argmax(nearest))
    found.sort(key=lambda x: (x[0], x[2], x[3]))
    return found, preds


def homology_loops(surface: Surface, roots: int = 2, accept=None) -> list[HomologyLoop]:
    """Candidate loops in greedy order (shortest first), each independent over Z2 of the ones
    before it; 2g loops for genus g (none for a sphere), fewer if ``accept`` refuses too many.

    ``roots``: how many farthest-point roots feed the candidates (more: shorter loops, one
    Dijkstra each). ``accept(vertices) -> bool``: an extra condition on a loop (it is skipped,
    and its class left open for a later candidate, when it returns False)."""
    if surface.genus <= 0:
        return []
    g2 = 2 * surface.genus
    code = cocycle_codes(surface)
    found, preds = _candidates(surface, code, max(1, int(roots)))
    pivots: dict[int, int] = {}  # leading bit -> reduced vector, Z2 elimination on python ints
    out: list[HomologyLoop] = []
    w = _lengths(surface)
    for lasso, cls, r, e in found:
        x = int.from_bytes(cls, "little")
        while x:
            top = x.bit_length() - 1
            if top not in pivots:
                break
            x ^= pivots[top]
        if not x:
            continue
        u, v = int(surface.edges[e, 0]), int(surface.edges[e, 1])
        cyc = np.array(simple_cycle(preds[r], u, v), dtype=np.int64)
        if accept is not None and not accept(cyc):
            continue
        pivots[x.bit_length() - 1] = x
        length = float(w[_edge_ids(surface, cyc, np.roll(cyc, -1))].sum())
        out.append(HomologyLoop(cyc, length, np.frombuffer(cls, dtype=np.uint64).copy()))
        if len(out) == g2:
            break
    return out


def simple_cycle(pred: np.ndarray, u: int, v: int) -> list[int]:
    """Vertices of the cycle lca ~> u -> v ~> lca in the tree ``pred`` (lca not repeated)."""
    up_u = [u]
    while pred[up_u[-1]] >= 0:
        up_u.append(int(pred[up_u[-1]]))
    pos = {x: i for i, x in enumerate(up_u)}
    up_v = [v]
    while up_v[-1] not in pos:
        up_v.append(int(pred[up_v[-1]]))
    lca = up_v[-1]
    # lca ... u, then v ... (child of lca on v's side)
    return up_u[: pos[lca] + 1][::-1] + up_v[:-1]


def homology_seeds(surface: Surface, basis=None, roots: int = 2) -> list[Sleeve]:
    """Seeds for stretch.stretch_all: g homology loops linked with the solid, one per handle.

    Of the solid basis's surface loops (shortest first), a loop is taken when its linking numbers
    with the basis (its image in H1(complement; Q)) are independent of those taken before. The
    images of a basis of H1(surface) span H1(complement), of rank g, so g loops are taken; a
    stretch is a homotopy on the surface and keeps the class, so every taken loop stretches into
    a linked ring (a collapse is impossible) and the g rings span: a ring around every handle.
    Tunnel loops (a torus's inner equator: zero linking) are never topological cages and are not
    seeded. An unverified basis (see linking.solid_basis) gives no seeds."""
    from .linking import ring_linking, solid_basis

    if surface.genus <= 0:
        return []
    if basis is None:
        basis = solid_basis(surface, roots=roots)
    taken: list[np.ndarray] = []
    out: list[Sleeve] = []
    for vl in basis.vertex_loops:
        lk = ring_linking(surface, surface.vertices[vl], -surface.vertex_normals[vl], basis)
        if not np.any(lk != 0):
            continue
        trial = np.array(taken + [lk], dtype=float)
        if np.linalg.matrix_rank(trial) <= len(taken):
            continue
        taken.append(lk)
        s = sleeve_from_vertex_loop(surface, [int(x) for x in vl])
        s.source = "homology"
        out.append(s)
        if len(taken) == surface.genus:
            break
    return out
