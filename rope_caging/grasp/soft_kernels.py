"""Compiled loop of the soft hand's collision test (``soft_hand.clearance_minima``): kept apart so
that numba's cache survives edits of soft_hand.py. Lengths in metres."""
from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _arc_d(ue: float, un: float, k: float, L: float, tx: float, ty: float) -> float:
    """Distance of the point (ue, un) [root frame: e, n] to the arc of curvature k, length L,
    whose tip is (tx, ty) in the same frame (see ``arc_distance``)."""
    if k < 1e-9:
        a = min(max(ue, 0.0), L)
        return math.hypot(a - ue, un)
    rho = 1.0 / k
    wx, wy = ue, un - rho
    phi = math.atan2(wx, -wy)
    if phi < 0.0:
        phi += 2.0 * math.pi
    if phi <= k * L:
        return abs(math.hypot(wx, wy) - rho)
    return min(math.hypot(ue, un), math.hypot(ue - tx, un - ty))


@njit(cache=True)
def _tip(k: float, L: float) -> tuple[float, float]:
    kt = k * L
    if abs(kt) < 1e-6:
        return L - k * L ** 3 / 6.0, k * L * L / 2.0
    return math.sin(kt) / k, (1.0 - math.cos(kt)) / k


@njit(cache=True)
def clearance_kernel(local: np.ndarray, roots: np.ndarray, es: np.ndarray, ns: np.ndarray,
                      kc: np.ndarray, L: float, mount: np.ndarray, path_points: int
                      ) -> tuple[float, float]:
    """min over the points of the distance to the cage fingers + mount, and to the closing
    region (``centre_line_distance``, reduced to its two minima)."""
    best_cage = np.inf
    best_sweep = np.inf
    paths = np.empty((2, path_points, 2))
    slack = np.empty(2)
    tips = np.empty((2, 2))
    for f in range(2):
        tips[f, 0], tips[f, 1] = _tip(kc[f], L)
        for j in range(path_points):
            paths[f, j, 0], paths[f, j, 1] = _tip(kc[f] * j / (path_points - 1), L)
        slack[f] = 0.25 * L * L * kc[f] / (path_points - 1)
    for i in range(local.shape[0]):
        a, b, c = local[i, 0], local[i, 1], local[i, 2]
        c2 = c * c
        aa = min(max(a, mount[0]), mount[1])
        bb = max(abs(b) - mount[2], 0.0)
        d_cage = math.sqrt((aa - a) ** 2 + bb * bb + c2)
        d_sweep = d_cage
        for f in range(2):
            ux, uy = a - roots[f, 0], b - roots[f, 1]
            ue = ux * es[f, 0] + uy * es[f, 1]
            un = ux * ns[f, 0] + uy * ns[f, 1]
            dc = _arc_d(ue, un, kc[f], L, tips[f, 0], tips[f, 1])
            d_cage = min(d_cage, math.sqrt(dc * dc + c2))
            uu = ue * ue + un * un
            kq = 2.0 * un / max(uu, 1e-300)
            inside = False
            if kq > 1e-9:
                inside = kq <= kc[f] and 2.0 * math.atan2(un, ue) / kq <= L
            if inside:
                d2 = 0.0
            else:
                d2 = min(dc, _arc_d(ue, un, 0.0, L, L, 0.0))
                if c2 < best_sweep * best_sweep:  # else the tip's path cannot beat the minimum
                    dp = np.inf
                    for j in range(path_points):
                        dp = min(dp, math.hypot(ue - paths[f, j, 0], un - paths[f, j, 1]))
                    d2 = min(d2, max(dp - slack[f], 0.0))
            d_sweep = min(d_sweep, math.sqrt(d2 * d2 + c2))
        d_sweep = min(d_sweep, d_cage)
        best_cage = min(best_cage, d_cage)
        best_sweep = min(best_sweep, d_sweep)
    return best_cage, best_sweep
