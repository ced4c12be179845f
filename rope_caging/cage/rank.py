"""Stage 'rank': from stretched sleeves to certified, merged Ring results, and their order.

Each stretched ring is checked against the geodesic certificate (equal-angle condition at edge
points, both surface angles >= pi at vertex points) and rings that converged onto the same loop
are merged (``support`` counts them); ``moved`` records how far each moved from its initial
isocurve (symmetric Hausdorff distance, metres: the paper's ranking score). After the cage stage
(rope_caging/cage/classify.py) :func:`rank_rings` orders them: topological cages first, then geometric ones
by margin relative to length, then support, then ``moved``.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit
from scipy.spatial import cKDTree

from ..model.params import Params
from ..model.results import Ring
from ..mesh.rings import Sleeve
from ..mesh import stretch
from ..mesh.stretch import certificate, polyline_length, sleeve_polyline
from ..mesh.surface import Surface
from ..model.tolerances import CERTIFICATE_TOL
from .routes import block_boxes, box_gap_sq



def inward_normals(surface: Surface, a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Inward unit normals at ring points: vertex normals interpolated along edges."""
    N = surface.vertex_normals
    if stretch.FAST and len(a):
        # contiguous arguments always: one compiled specialisation, whatever the caller slices
        return _inward_kernel(np.ascontiguousarray(N, dtype=np.float64),
                              np.ascontiguousarray(a, np.int64), np.ascontiguousarray(b, np.int64),
                              np.ascontiguousarray(t, np.float64))
    n = np.where((b < 0)[:, None], N[a], (1 - t)[:, None] * N[a] + t[:, None] * N[np.maximum(b, 0)])
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    ln[ln == 0] = 1.0
    return -n / ln


@njit(cache=True)
def _inward_kernel(N, a, b, t):
    """``inward_normals`` in one pass, with its arithmetic (row norms add the squares in order)."""
    out = np.empty((len(a), 3))
    for i in range(len(a)):
        if b[i] < 0:
            n0, n1, n2 = N[a[i], 0], N[a[i], 1], N[a[i], 2]
        else:
            s, u = 1 - t[i], t[i]
            n0 = s * N[a[i], 0] + u * N[b[i], 0]
            n1 = s * N[a[i], 1] + u * N[b[i], 1]
            n2 = s * N[a[i], 2] + u * N[b[i], 2]
        ln = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
        if ln == 0:
            ln = 1.0
        out[i, 0], out[i, 1], out[i, 2] = -n0 / ln, -n1 / ln, -n2 / ln
    return out


def is_sphere(surface: Surface) -> bool:
    """Whether the surface is one closed genus-0 component (Euler characteristic 2, connected)."""
    if surface.euler != 2:
        return False
    ptr, idx, _ = surface.adjacency
    return _reach_all(ptr, idx)


@njit(cache=True)
def _reach_all(ptr, idx):
    nv = len(ptr) - 1
    seen = np.zeros(nv, dtype=np.bool_)
    queue = np.empty(nv, dtype=np.int64)
    seen[0] = True
    queue[0] = 0
    head, tail = 0, 1
    while head < tail:
        v = queue[head]
        head += 1
        for p in range(ptr[v], ptr[v + 1]):
            u = idx[p]
            if not seen[u]:
                seen[u] = True
                queue[tail] = u
                tail += 1
    return tail == nv


def separating(surface: Surface, sleeve: Sleeve, sphere: bool | None = None) -> bool:
    """Whether cutting the surface along the ring disconnects it.

    The rope, pushed infinitesimally into its sleeve, crosses exactly the sleeve's edges; it
    separates the surface exactly when the two ends of a crossed edge cannot be joined through
    edges it does not cross (an odd number of times). ``sphere`` (:func:`is_sphere`, with
    stretch.FAST): on a connected genus-0 surface every closed curve is null-homologous mod 2,
    so the edges it crosses an odd number of times are the boundary of a set of vertices and
    the search would find the ends of any of them apart: the answer is whether there is one."""
    if sphere and stretch.FAST:  # (the edge counts of the sleeve alone, not of every edge)
        return bool(np.any(np.unique(sleeve.edges, return_counts=True)[1] % 2 == 1))
    ptr, idx, eid = surface.adjacency
    odd = np.bincount(sleeve.edges, minlength=len(surface.edges)) % 2 == 1
    if not odd.any():
        return False
    a, b = surface.edges[np.flatnonzero(odd)[0]]
    return not _joined(ptr, idx, eid, odd, int(a), int(b))


@njit(cache=True)
def _joined(ptr, idx, eid, blocked, a, b):
    """Breadth-first search from a and b at once over unblocked edges: True when they meet.
    Stops as soon as either side is exhausted, so a small separated cap costs only its size."""
    nv = len(ptr) - 1
    side = np.zeros(nv, dtype=np.int8)
    qa = np.empty(nv, dtype=np.int64)
    qb = np.empty(nv, dtype=np.int64)
    side[a] = 1
    side[b] = 2
    qa[0] = a
    qb[0] = b
    ha, ta, hb, tb = 0, 1, 0, 1
    while ha < ta and hb < tb:
        # expand one vertex of each side
        for which in range(2):
            if which == 0:
                v = qa[ha]
                ha += 1
                mine, theirs = 1, 2
            else:
                v = qb[hb]
                hb += 1
                mine, theirs = 2, 1
            for p in range(ptr[v], ptr[v + 1]):
                if blocked[eid[p]]:
                    continue
                u = idx[p]
                if side[u] == theirs:
                    return True
                if side[u] == 0:
                    side[u] = mine
                    if which == 0:
                        qa[ta] = u
                        ta += 1
                    else:
                        qb[tb] = u
                        tb += 1
            if ha >= ta or hb >= tb:
                break
    return False


def dense(points: np.ndarray, spacing: float) -> np.ndarray:
    """Points along the closed polyline at most ``spacing`` apart."""
    if stretch.FAST:
        return _dense_kernel(np.ascontiguousarray(points, dtype=np.float64), float(spacing))
    q = np.roll(points, -1, axis=0)
    seg = np.linalg.norm(q - points, axis=1)
    k = np.maximum(1, np.ceil(seg / spacing).astype(np.int64))
    idx = np.repeat(np.arange(len(points)), k)
    start = np.repeat(np.cumsum(k) - k, k)
    frac = (np.arange(len(idx)) - start) / k[idx]
    return points[idx] + frac[:, None] * (q - points)[idx]


@njit(cache=True)
def _dense_kernel(points, spacing):
    """:func:`dense` in one pass, with numpy's arithmetic operation for operation (the same
    points to the last bit; no temporaries)."""
    n = len(points)
    k = np.empty(n, dtype=np.int64)
    total = 0
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        dx = points[j, 0] - points[i, 0]
        dy = points[j, 1] - points[i, 1]
        dz = points[j, 2] - points[i, 2]
        c = math.ceil(math.sqrt(dx * dx + dy * dy + dz * dz) / spacing)
        k[i] = max(1, int(c))
        total += k[i]
    out = np.empty((total, 3))
    r = 0
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        for s in range(k[i]):
            f = s / k[i]
            for c in range(3):
                out[r, c] = points[i, c] + f * (points[j, c] - points[i, c])
            r += 1
    return out


def hausdorff(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric Hausdorff distance of two point sets [m]."""
    if stretch.FAST:
        a = np.ascontiguousarray(a, dtype=np.float64)
        b = np.ascontiguousarray(b, dtype=np.float64)
        return float(math.sqrt(max(_directed_sq(a, b), _directed_sq(b, a))))
    da, _ = cKDTree(b).query(a)
    db, _ = cKDTree(a).query(b)
    return float(max(da.max(), db.max()))


HAUSDORFF_BLOCK = 16  # _directed_sq: points of b per bounding box


@njit(cache=True)
def _directed_sq(a, b):
    """max over a of the squared distance to the nearest point of b, exactly (each point's
    nearest squared distance by the sums the k-d tree adds, wherever it can raise the maximum),
    over blocks of HAUSDORFF_BLOCK consecutive points of b with their bounding boxes: a block
    whose box is farther than the nearest point found so far is skipped (with a relative margin
    far above round-off), and the scan for a point stops at the first b closer than the largest
    distance so far (Taha & Hanbury 2015: that point cannot raise the maximum). Blocks are
    visited outward from the previous point's nearest one (a and b are points along polylines:
    the break comes after a few blocks)."""
    nb = len(b)
    B = HAUSDORFF_BLOCK
    nk = (nb + B - 1) // B
    lo, hi = block_boxes(b, B)
    best = 0.0
    k0 = 0
    for i in range(len(a)):
        ax, ay, az = a[i, 0], a[i, 1], a[i, 2]
        dmin = np.inf
        kmin = k0
        stop = False
        for r in range(nk):
            k = k0 + (r + 1) // 2 if r % 2 == 1 else k0 - r // 2  # k0, k0+1, k0-1, k0+2, ...
            k = k % nk
            if box_gap_sq(lo, hi, k, ax, ay, az) * (1.0 - 1e-9) > dmin:
                continue  # every point of the block is farther than the nearest so far
            for j in range(k * B, min(nb, k * B + B)):
                dx = ax - b[j, 0]
                dy = ay - b[j, 1]
                dz = az - b[j, 2]
                d = dx * dx + dy * dy + dz * dz
                if d < dmin:
                    dmin = d
                    kmin = k
                    if d < best:
                        stop = True
                        break
            if stop:
                break
        k0 = kmin
        if dmin > best:
            best = dmin
    return best


def _within(a: np.ndarray, tree_a: cKDTree, b: np.ndarray, tree_b: cKDTree, tol: float) -> bool:
    """hausdorff(a, b) <= tol from prebuilt trees; the queries stop looking beyond tol (the
    distances up to tol are the same numbers the full query gives)."""
    bound = tol * (1.0 + 1e-9) + 1e-300
    da, _ = tree_b.query(a, distance_upper_bound=bound)
    if not np.all(da <= tol):
        return False
    db, _ = tree_a.query(b, distance_upper_bound=bound)
    return bool(np.all(db <= tol))


def finish_rings(surface: Surface, stretched: list[tuple[Sleeve, Sleeve]], params: Params
                 ) -> tuple[list[Ring], int, list[Sleeve]]:
    """Certify, merge and measure converged rings (``moved``: symmetric Hausdorff distance to the
    initial isocurve [m]). Returns (rings, number failing the certificate, their sleeves), unranked:
    the cage stage classifies them and :func:`rank_rings` orders them."""
    h = surface.mean_edge_length
    spacing = h / 4
    tol = params["merge_tolerance"] * h
    groups: list[dict] = []
    by_key: dict = {}
    dropped = 0
    for init, final in stretched:
        pts, a, b, t = sleeve_polyline(surface, final)
        if len(pts) < 3 or certificate(surface, final) > CERTIFICATE_TOL:
            dropped += 1
            continue
        length = polyline_length(pts)
        init_pts = init.points(surface)
        score = hausdorff(dense(init_pts, 2 * spacing), dense(pts, 2 * spacing))
        key = (frozenset(a[b < 0].tolist()), frozenset((a[b >= 0] * surface.n_vertices + b[b >= 0]).tolist()))
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        match = by_key.get(key)
        d_final = None
        if match is None:
            d_final = dense(pts, spacing)
            tree = None
            for g in groups:  # same loop up to the tolerance: cheap bounds first
                if not (abs(g["length"] - length) <= 0.01 * length + 2 * tol
                        and np.all(np.abs(g["lo"] - lo) <= tol) and np.all(np.abs(g["hi"] - hi) <= tol)):
                    continue
                if stretch.FAST:  # each tree built once, not once per comparison
                    tree = tree if tree is not None else cKDTree(d_final)
                    if g.get("tree") is None:
                        g["tree"] = cKDTree(g["dense"])
                    same = _within(g["dense"], g["tree"], d_final, tree, tol)
                else:
                    same = hausdorff(g["dense"], d_final) <= tol
                if same:
                    match = g
                    break
        if match is not None:
            match["support"] += 1
            if score > match["score"]:
                match.update(score=score, init=init_pts, initial_length=polyline_length(init_pts))
            continue
        g = dict(pts=pts, a=a, b=b, t=t, length=length, dense=d_final, tree=tree, score=score, lo=lo, hi=hi,
                 support=1, init=init_pts, initial_length=polyline_length(init_pts), sleeve=final,
                 source=getattr(init, "source", "isocurve"))
        groups.append(g)
        by_key[key] = g
    rings, sleeves = [], []
    sphere = is_sphere(surface) if groups and stretch.FAST else None
    for i, g in enumerate(groups):
        rings.append(Ring(
            id=i, points=g["pts"], normals=inward_normals(surface, g["a"], g["b"], g["t"]),
            edge_a=g["a"], edge_b=g["b"], edge_t=g["t"], length=g["length"],
            initial_length=g["initial_length"], support=g["support"], moved=g["score"],
            separating=separating(surface, g["sleeve"], sphere), isovalue=g["sleeve"].isovalue,
            initial_points=g["init"], source=g["source"]))
        sleeves.append(g["sleeve"])
    return rings, dropped, sleeves


def cage_score(ring: Ring) -> float:
    """Ranking score in [0, 1]: 1 for a topological cage, 1 - length / escape_length for a
    geometric one (0 = no margin; monotone in margin / length), 0 for a ring that is no cage."""
    c = ring.cage
    if c is None or c.kind == "none":
        return 0.0
    if c.kind == "topological":
        return 1.0
    return float(max(0.0, 1.0 - ring.length / c.escape_length)) if c.escape_length else 0.0


def rank_rings(rings: list[Ring], max_rings: int = 0) -> list[Ring]:
    """Order rings: cages before the rest, topological first, then margin relative to length, then
    support, then how far the ring moved while stretching (the paper's score, ``moved``).
    Sets ``score`` (:func:`cage_score`) and renumbers ``id`` in rank order."""
    for r in rings:
        r.score = cage_score(r)
    rings = sorted(rings, key=lambda r: (r.cage is not None and r.cage.kind == "none", -r.score,
                                          -r.support, -r.moved, r.length))
    if max_rings:
        rings = rings[:max_rings]
    for i, r in enumerate(rings):
        r.id = i
    return rings
