"""Homology of the surface: short closed edge loops whose classes form a basis of H1(surface);
the seeds built from them (:func:`rope_caging.cage.linking.homology_seeds`) reach every handle
whatever the object's pose (DESIGN §6).

The isocurves of the field from the ground miss a handle whose meridian is no isocurve (a torus
lying flat). Every handle, however, carries loops of the surface's first homology, and the rope
engine stretches any closed edge path; so a homology basis gives seeds for all handles.

Method (after Erickson & Whittlesey, "Greedy optimal homotopy and homology generators", SODA 2005):

- a tree-cotree decomposition whose tree T is a shortest-path tree from one root x (and whose
  cotree C is a spanning tree of the dual graph across the edges outside T) leaves 2g edges; each
  closes a dual loop D_i through C, and the parities of a cycle's crossings with D_1..D_2g are
  its class in H1(surface; Z2) (the intersection form is non-degenerate, so they determine it);
- every edge uv outside T closes the loop x ~> u -> v ~> x of length d(u) + |uv| + d(v); tree
  edges cross no D_i, so its class is just uv's crossing bits. The shortest candidates
  independent over Z2 are taken greedily (a matroid: greedy gives the shortest basis among the
  loops through x, Erickson & Whittlesey's greedy system for the base point x);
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

from ..mesh.surface import Surface


@dataclass(frozen=True)
class HomologyLoop:
    """A closed edge path on the surface: ``vertices`` in order (first not repeated), its length
    [m] and its class in H1(surface; Z2) as bits packed into uint64 words."""

    vertices: np.ndarray
    length: float
    z2: np.ndarray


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


@dataclass(frozen=True)
class TreeCotree:
    """A tree-cotree decomposition whose tree is a shortest-path tree from ``root``.

    ``dist`` [m] and ``pred`` (-1 at the root) describe the tree; ``code`` (E, words) uint64 has
    bit i set on the edges crossing the dual loop D_i of the i-th leftover edge. Tree edges cross
    no dual loop, so the loop root ~> u -> v ~> root of a non-tree edge uv has class code[uv]."""

    root: int
    dist: np.ndarray
    pred: np.ndarray
    code: np.ndarray
    leftover: np.ndarray


def _weights(surface: Surface, avoid: np.ndarray | None) -> np.ndarray:
    """Edge lengths [m], plus the total length of all edges on each edge at an ``avoid`` vertex:
    a path through such a vertex is longer than every simple path around it, so shortest paths
    (and the loops made of them) pass there only where the surface leaves no other way."""
    w = surface.edge_lengths
    if avoid is None or not np.any(avoid):
        return w
    E = surface.edges
    return w + float(w.sum()) * (avoid[E[:, 0]] | avoid[E[:, 1]])


def tree_cotree(surface: Surface, root: int | None = None, avoid: np.ndarray | None = None
                ) -> TreeCotree:
    """Shortest-path tree (edge lengths; see _weights for the ``avoid`` vertex mask) from
    ``root`` (default: the vertex farthest from the centroid, not avoided), BFS spanning tree of
    the dual across the other edges, and the dual loops' codes."""
    E = surface.edges
    g2 = 2 * surface.genus
    words = max(1, -(-g2 // 64))
    graph = edge_graph(surface, _weights(surface, avoid))
    if root is None:
        c = surface.vertices.mean(axis=0)
        far = np.linalg.norm(surface.vertices - c, axis=1)
        if avoid is not None and not np.all(avoid):
            far[avoid] = -1.0
        root = int(np.argmax(far))
    d, pred = dijkstra(graph, directed=False, indices=root, return_predecessors=True)
    if not np.isfinite(d).all():
        raise ValueError("surface is not connected")
    pred = pred.astype(np.int64)
    pred[pred < 0] = -1
    up = parent_edges(surface, pred)
    tree = np.zeros(len(E), dtype=bool)
    tree[up[up >= 0]] = True
    parent, via, depth, cotree = _dual_tree(surface.face_edges, surface.edge_faces, tree)
    leftover = np.flatnonzero(~tree & ~cotree)
    if len(leftover) != g2 or np.any(depth < 0):
        raise ValueError(f"tree-cotree left {len(leftover)} edges, expected 2g = {g2}")
    code = _cocycle_codes(leftover.astype(np.int64), surface.edge_faces, parent, via, depth,
                          len(E), words)
    return TreeCotree(int(root), d, pred, code, leftover)


def edge_graph(surface: Surface, weights: np.ndarray | None = None) -> sp.csr_matrix:
    """The surface's edge graph for scipy's shortest paths, weighted by ``weights`` (default:
    the edge lengths [m])."""
    E, nv = surface.edges, surface.n_vertices
    w = surface.edge_lengths if weights is None else weights
    return sp.csr_matrix((w, (E[:, 0], E[:, 1])), shape=(nv, nv))


def parent_edges(surface: Surface, pred: np.ndarray) -> np.ndarray:
    """Per vertex the id of the edge to its parent in the shortest-path tree ``pred`` (-1 at
    the root)."""
    out = np.full(len(pred), -1, np.int64)
    has = np.flatnonzero(pred >= 0)
    out[has] = surface.edge_ids(has, pred[has])
    return out


def lasso_codes(surface: Surface, tc: TreeCotree, root: int, pred: np.ndarray) -> np.ndarray:
    """(E, words) class in H1(surface; Z2) of each edge uv's lasso root ~> u -> v ~> root in the
    shortest-path tree ``pred`` from ``root``, as crossing parities with ``tc``'s dual loops:
    the codes along the two tree paths and of uv, XORed (zero on the tree's own edges). For
    ``tc``'s own root and tree this is ``tc.code``."""
    up = _tree_codes(pred, parent_edges(surface, pred), tc.code, int(root))
    E = surface.edges
    return up[E[:, 0]] ^ up[E[:, 1]] ^ tc.code


@njit(cache=True)
def _tree_codes(pred, parent_edge, code, root):
    """Per vertex the XOR of ``code`` over the tree path from ``root`` to it (``pred``: parents,
    -1 at the root; ``parent_edge``: the edge to the parent)."""
    nv, words = len(pred), code.shape[1]
    out = np.zeros((nv, words), np.uint64)
    done = np.zeros(nv, np.bool_)
    done[root] = True
    stack = np.empty(nv, np.int64)
    for v in range(nv):
        m = 0
        u = v
        while not done[u]:
            stack[m] = u
            m += 1
            u = pred[u]
        for s in range(m - 1, -1, -1):
            x = stack[s]
            for j in range(words):
                out[x, j] = out[pred[x], j] ^ code[parent_edge[x], j]
            done[x] = True
    return out


MAX_REFUSED = 6  # candidates of one class tried when ``accept`` refuses them


def homology_loops(surface: Surface, accept=None, avoid: np.ndarray | None = None
                   ) -> list[HomologyLoop]:
    """Loops in greedy order (shortest first), each independent over Z2 of the ones before it:
    2g loops for genus g (none for a sphere), fewer if ``accept`` refuses too many.

    Candidates: for every edge uv outside the shortest-path tree of tree_cotree, the loop
    root ~> u -> v ~> root (lasso length d(u) + |uv| + d(v)); the shortest of each class is the
    one greedy takes (the next few when ``accept`` refuses it), and Z2 elimination decides. ``accept(vertices) -> bool``: an extra condition
    on a loop (when it returns False the loop is skipped and its class left to later ones).
    ``avoid``: a vertex mask the loops keep away from wherever they can (see _weights)."""
    if surface.genus <= 0:
        return []
    g2 = 2 * surface.genus
    tc = tree_cotree(surface, avoid=avoid)
    E = surface.edges
    w = surface.edge_lengths
    wt = _weights(surface, avoid)
    cand = np.flatnonzero(tc.code.any(axis=1))  # only edges on some dual loop have a class
    lasso = tc.dist[E[cand, 0]] + tc.dist[E[cand, 1]] + wt[cand]
    srt = np.argsort(lasso, kind="stable")
    cand, lasso = cand[srt], lasso[srt]
    done: set[bytes] = set()  # classes taken or dependent on the taken ones
    refused: dict[bytes, int] = {}
    pivots: dict[int, int] = {}  # leading bit -> reduced vector (Z2 elimination on python ints)
    out: list[HomologyLoop] = []
    for e, ln in zip(cand.tolist(), lasso.tolist()):
        cls = tc.code[e].tobytes()
        if cls in done:
            continue
        x = int.from_bytes(cls, "little")
        while x:
            top = x.bit_length() - 1
            if top not in pivots:
                break
            x ^= pivots[top]
        if not x:
            done.add(cls)
            continue
        cyc = np.array(simple_cycle(tc.pred, int(E[e, 0]), int(E[e, 1])), dtype=np.int64)
        if accept is not None and not accept(cyc):
            # the next candidates of the class run elsewhere: try a few of them
            refused[cls] = refused.get(cls, 0) + 1
            if refused[cls] >= MAX_REFUSED:
                done.add(cls)
            continue
        done.add(cls)
        pivots[x.bit_length() - 1] = x
        length = float(w[surface.edge_ids(cyc, np.roll(cyc, -1))].sum())
        out.append(HomologyLoop(cyc, length, tc.code[e].copy()))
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
