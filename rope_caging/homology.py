"""Homology of the surface: short closed edge loops whose classes form a basis of H1(surface),
and seeds from them that reach every handle whatever the object's pose (DESIGN §6).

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


def _edge_ids(surface: Surface, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Edge ids of vertex pairs (ValueError if one is no edge)."""
    nv = surface.n_vertices
    cached = getattr(surface, "_edge_key_index", None)
    if cached is None:
        keys = surface.edges[:, 0] * nv + surface.edges[:, 1]
        # build_surface sorts edges by lo * V + hi; do not rely on it
        order = np.arange(len(keys)) if np.all(keys[1:] > keys[:-1]) else np.argsort(keys)
        cached = (keys[order], order)
        object.__setattr__(surface, "_edge_key_index", cached)
    keys, order = cached
    k = np.minimum(a, b) * nv + np.maximum(a, b)
    i = np.minimum(np.searchsorted(keys, k), len(keys) - 1)
    if np.any(keys[i] != k):
        raise ValueError("vertex pairs that are not edges")
    return order[i]


def _lengths(surface: Surface) -> np.ndarray:
    """Edge lengths [m] (cached on the surface)."""
    w = getattr(surface, "_edge_lengths", None)
    if w is None:
        V, E = surface.vertices, surface.edges
        d = V[E[:, 1]] - V[E[:, 0]]
        w = np.sqrt(np.einsum("ij,ij->i", d, d))
        object.__setattr__(surface, "_edge_lengths", w)
    return w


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
    w = _lengths(surface)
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
    nv = surface.n_vertices
    g2 = 2 * surface.genus
    words = max(1, -(-g2 // 64))
    w = _weights(surface, avoid)
    graph = sp.csr_matrix((w, (E[:, 0], E[:, 1])), shape=(nv, nv))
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
    has = pred >= 0
    tree = np.zeros(len(E), dtype=bool)
    tree[_edge_ids(surface, np.flatnonzero(has), pred[has])] = True
    parent, via, depth, cotree = _dual_tree(surface.face_edges, surface.edge_faces, tree)
    leftover = np.flatnonzero(~tree & ~cotree)
    if len(leftover) != g2 or np.any(depth < 0):
        raise ValueError(f"tree-cotree left {len(leftover)} edges, expected 2g = {g2}")
    code = _cocycle_codes(leftover.astype(np.int64), surface.edge_faces, parent, via, depth,
                          len(E), words)
    return TreeCotree(int(root), d, pred, code, leftover)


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
    w = _lengths(surface)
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
        length = float(w[_edge_ids(surface, cyc, np.roll(cyc, -1))].sum())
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


def homology_seeds(surface: Surface, basis=None) -> list[Sleeve]:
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
        basis = solid_basis(surface)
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


def handle_coverage(genus: int, verified: bool, seeds: dict[str, int] | None, rings: list
                    ) -> str | None:
    """A plan message when the topological cages go around fewer than ``genus`` handles, saying
    why; None when every handle has its cage.

    ``verified``: whether the solid's basis passed its rank check; ``seeds``: how many homology
    seeds did not become rings, by why (collapsed, unconverged, failed_certificate,
    not_stretched; None: seeding is off);
    ``rings``: every classified ring (with ``cage``). The handles caged are the rank of the
    topological cages' linking vectors: H1 of the complement has rank g, and rings around
    different handles have independent linking numbers."""
    if genus <= 0:
        return None
    lks = [r.cage.linking for r in rings if r.cage is not None and r.cage.kind == "topological"]
    caged = int(np.linalg.matrix_rank(np.array(lks, dtype=float))) if lks else 0
    if caged >= genus:
        return None
    head = f"genus {genus}: topological cages around {caged} of {genus} handles"
    if not verified:
        return (head + ": no verified homology basis of the solid (no push of its loops passed "
                "the linking check: the mesh is too coarse or too degenerate around the handles "
                "for a certificate), so no homology seeds and no ring certified as linked")
    if seeds is None:
        why = ["homology_seeds is off"]
    else:
        how = {"collapsed": "collapsed", "unconverged": "did not converge",
               "failed_certificate": "failed the geodesic certificate",
               "not_stretched": "were not stretched before the deadline"}
        why = [f"{n} homology seeds {how[k]}" for k, n in seeds.items() if n]
    rejected: dict[str, int] = {}
    for r in rings:
        c = r.cage
        if c is not None and c.kind == "none" and any(c.linking):
            rejected[c.reason] = rejected.get(c.reason, 0) + 1
    why += [f"{n} linked rings rejected as {k}" for k, n in sorted(rejected.items())]
    return head + (": " + ", ".join(why) if why else "")
