"""Stage 'rank': from stretched sleeves to certified, merged Ring results, and their order.

Each stretched ring is checked against the geodesic certificate (equal-angle condition at edge
points, both surface angles >= pi at vertex points) and rings that converged onto the same loop
are merged (``support`` counts them); ``moved`` records how far each moved from its initial
isocurve (symmetric Hausdorff distance, metres: the paper's ranking score). After the cage stage
(rope_caging/cage/classify.py) :func:`rank_rings` orders them: topological cages first, then geometric ones
by margin relative to length, then support, then ``moved``.
"""
from __future__ import annotations

import numpy as np
from numba import njit
from scipy.spatial import cKDTree

from ..model.params import Params
from ..model.results import Ring
from ..mesh.rings import Sleeve
from ..mesh.stretch import certificate, polyline_length, sleeve_polyline
from ..mesh.surface import Surface
from ..model.tolerances import CERTIFICATE_TOL



def inward_normals(surface: Surface, a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Inward unit normals at ring points: vertex normals interpolated along edges."""
    N = surface.vertex_normals
    n = np.where((b < 0)[:, None], N[a], (1 - t)[:, None] * N[a] + t[:, None] * N[np.maximum(b, 0)])
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    ln[ln == 0] = 1.0
    return -n / ln


def separating(surface: Surface, sleeve: Sleeve) -> bool:
    """Whether cutting the surface along the ring disconnects it.

    The rope, pushed infinitesimally into its sleeve, crosses exactly the sleeve's edges; it
    separates the surface exactly when the two ends of a crossed edge cannot be joined through
    edges it does not cross (an odd number of times)."""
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
    q = np.roll(points, -1, axis=0)
    seg = np.linalg.norm(q - points, axis=1)
    k = np.maximum(1, np.ceil(seg / spacing).astype(np.int64))
    idx = np.repeat(np.arange(len(points)), k)
    start = np.repeat(np.cumsum(k) - k, k)
    frac = (np.arange(len(idx)) - start) / k[idx]
    return points[idx] + frac[:, None] * (q - points)[idx]


def hausdorff(a: np.ndarray, b: np.ndarray) -> float:
    da, _ = cKDTree(b).query(a)
    db, _ = cKDTree(a).query(b)
    return float(max(da.max(), db.max()))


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
            for g in groups:  # same loop up to the tolerance: cheap bounds first
                if (abs(g["length"] - length) <= 0.01 * length + 2 * tol
                        and np.all(np.abs(g["lo"] - lo) <= tol) and np.all(np.abs(g["hi"] - hi) <= tol)
                        and hausdorff(g["dense"], d_final) <= tol):
                    match = g
                    break
        if match is not None:
            match["support"] += 1
            if score > match["score"]:
                match.update(score=score, init=init_pts, initial_length=polyline_length(init_pts))
            continue
        g = dict(pts=pts, a=a, b=b, t=t, length=length, dense=d_final, score=score, lo=lo, hi=hi,
                 support=1, init=init_pts, initial_length=polyline_length(init_pts), sleeve=final,
                 source=getattr(init, "source", "isocurve"))
        groups.append(g)
        by_key[key] = g
    rings, sleeves = [], []
    for i, g in enumerate(groups):
        rings.append(Ring(
            id=i, points=g["pts"], normals=inward_normals(surface, g["a"], g["b"], g["t"]),
            edge_a=g["a"], edge_b=g["b"], edge_t=g["t"], length=g["length"],
            initial_length=g["initial_length"], support=g["support"], moved=g["score"],
            separating=separating(surface, g["sleeve"]), isovalue=g["sleeve"].isovalue,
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
