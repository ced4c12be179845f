"""Compiled loop of the soft hand's collision test (``soft_hand.finger_clearance``): kept apart so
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


_BLOCK = 8
"""Tip-path points per bounding disc in ``_path_min``."""


@njit(cache=True)
def _disc(pts: np.ndarray, a: int, b: int) -> tuple[float, float, float]:
    """Centre (e, n) and radius of a disc holding the points pts[a:b] (their box's centre; the
    radius grown so that rounding cannot put a point outside)."""
    cx = 0.5 * (pts[a:b, 0].min() + pts[a:b, 0].max())
    cy = 0.5 * (pts[a:b, 1].min() + pts[a:b, 1].max())
    rad = 0.0
    for j in range(a, b):
        rad = max(rad, math.hypot(pts[j, 0] - cx, pts[j, 1] - cy))
    return cx, cy, rad * (1.0 + 1e-9) + 1e-15


@njit(cache=True)
def _path_min(ue: float, un: float, path: np.ndarray, blocks: np.ndarray, lbs: np.ndarray,
              n: int, cut: float) -> float:
    """min over the path points of their distance to (ue, un) where that minimum is at most
    ``cut``: the same number as the plain scan. Otherwise some number above ``cut`` (inf when
    every run's disc is beyond ``cut``), which gives the same verdict. Runs of points whose disc
    is no nearer than the minimum so far, or beyond ``cut``, are skipped (each disc's distance
    is a lower bound on its points'), the run with the nearest disc scanned first."""
    nb = blocks.shape[0]
    first = 0
    for q in range(nb):
        lbs[q] = math.hypot(ue - blocks[q, 0], un - blocks[q, 1]) - blocks[q, 2]
        if lbs[q] < lbs[first]:
            first = q
    dp = np.inf
    for r in range(nb):
        q = (first + r) % nb
        if lbs[q] >= dp or lbs[q] > cut:
            continue
        for j in range(q * _BLOCK, min((q + 1) * _BLOCK, n)):
            dp = min(dp, math.hypot(ue - path[j, 0], un - path[j, 1]))
    return dp


@njit(cache=True)
def _path_beyond(ue: float, un: float, path: np.ndarray, blocks: np.ndarray, n: int,
                 cut: float) -> bool:
    """Whether every path point is farther than ``cut`` from (ue, un), shown by squared
    distances with a round-off allowance (False: not shown; ``_path_min`` then measures)."""
    for q in range(blocks.shape[0]):
        dx, dy = ue - blocks[q, 0], un - blocks[q, 1]
        reach = cut + blocks[q, 2]
        if dx * dx + dy * dy > reach * reach * (1.0 + 1e-12):
            continue  # the run's disc is beyond cut
        cut2 = cut * cut * (1.0 + 1e-12)
        for j in range(q * _BLOCK, min((q + 1) * _BLOCK, n)):
            dx, dy = ue - path[j, 0], un - path[j, 1]
            if not dx * dx + dy * dy > cut2:
                return False
    return True


@njit(cache=True)
def _point(a: float, b: float, c: float, hit: bool, h: float, body: float, safe2: float,
           roots: np.ndarray, es: np.ndarray, ns: np.ndarray, kc: np.ndarray, L: float,
           mount: np.ndarray, tips: np.ndarray, paths: np.ndarray, blocks: np.ndarray,
           lbs: np.ndarray, slack: np.ndarray, disc: np.ndarray, path_points: int,
           prune: bool, screen: bool) -> tuple[float, float]:
    """``clearance_kernel``'s distances of one point (a, b, c) [hand coordinates]: (to the cage
    fingers and the mount, to the closing region as far as the verdict on h + body needs it;
    the second not measured once ``hit`` and ``prune``). ``screen``: the tip's path is first
    screened by ``_path_beyond``."""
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
        if hit and prune:
            continue  # the verdict is in: only the cage distance is still needed
        uu = ue * ue + un * un
        kq = 2.0 * un / max(uu, 1e-300)
        inside = False
        if kq > 1e-9:
            inside = kq <= kc[f] and 2.0 * math.atan2(un, ue) / kq <= L
        if inside:
            d2 = 0.0
        else:
            d2 = min(dc, _arc_d(ue, un, 0.0, L, L, 0.0))
            within = (math.sqrt(d2 * d2 + c2) - h) - body < 0.0
            if not prune or (c2 < safe2 and not within):
                # else the point is already within, or out of the path's reach
                far = math.hypot(ue - disc[f, 0], un - disc[f, 1]) - disc[f, 2] - slack[f]
                if not prune or far <= 0.0 or far * far + c2 < safe2:
                    if prune:
                        # path points farther than this cannot bring the point within
                        cut = (math.sqrt(max(safe2 - c2, 0.0)) * (1.0 + 1e-9) + slack[f]
                               + 1e-15)
                        if screen and _path_beyond(ue, un, paths[f], blocks[f], path_points,
                                                   cut):
                            dp = np.inf  # above cut, as _path_min's number would be
                        else:
                            dp = _path_min(ue, un, paths[f], blocks[f], lbs, path_points, cut)
                    else:
                        dp = np.inf
                        for j in range(path_points):
                            dp = min(dp, math.hypot(ue - paths[f, j, 0], un - paths[f, j, 1]))
                    d2 = min(d2, max(dp - slack[f], 0.0))
        d_sweep = min(d_sweep, math.sqrt(d2 * d2 + c2))
    return d_cage, d_sweep


@njit(cache=True)
def _run_bound(pts: np.ndarray, h: float, body: float, grow: float,
               roots: np.ndarray, es: np.ndarray, ns: np.ndarray, kc: np.ndarray, L: float,
               mount: np.ndarray, tips: np.ndarray, paths: np.ndarray, blocks: np.ndarray,
               lbs: np.ndarray, slack: np.ndarray, disc: np.ndarray, path_points: int
               ) -> tuple[bool, float]:
    """Points bounded as a whole by the ball round the points ``pts`` (M, 3: the points, or
    corners whose hull holds them; its centre their box's): (whether none of the points the
    ball holds can be within h + body of the closing region, a lower bound [m] of their cage
    distances). The centre is tested as a point with h grown by the ball's radius and the
    path's slack ``grow`` (both distances are 1-Lipschitz)."""
    lo0, lo1, lo2 = pts[:, 0].min(), pts[:, 1].min(), pts[:, 2].min()
    o0 = 0.5 * (lo0 + pts[:, 0].max())
    o1 = 0.5 * (lo1 + pts[:, 1].max())
    o2 = 0.5 * (lo2 + pts[:, 2].max())
    r = 0.0
    for i in range(pts.shape[0]):
        r = max(r, math.sqrt((pts[i, 0] - o0) ** 2 + (pts[i, 1] - o1) ** 2
                             + (pts[i, 2] - o2) ** 2))
    r = r * (1.0 + 1e-9) + 1e-12
    hg = (h + r + grow) * (1.0 + 1e-9) + 1e-12
    sg = (hg + body) * (1.0 + 1e-9) + 1e-12
    dco, dso = _point(o0, o1, o2, False, hg, body, sg * sg, roots, es, ns, kc, L, mount,
                      tips, paths, blocks, lbs, slack, disc, path_points, True, True)
    return not ((min(dso, dco) - hg) - body < 0.0), dco * (1.0 - 1e-9) - r - 1e-12


@njit(cache=True)
def _path_tables(kc: np.ndarray, L: float, path_points: int):
    """The tip paths of both cage fingers (curvatures kc), as the point tests need them:
    (paths (2, P, 2), their sampling slack (2,), tips (2, 2), the disc holding each path
    (2, 3: centre e, n and radius), the same disc for each run of ``_BLOCK`` consecutive path
    points (2, nb, 3), scratch for the runs' bounds (nb,))."""
    paths = np.empty((2, path_points, 2))
    slack = np.empty(2)
    tips = np.empty((2, 2))
    disc = np.empty((2, 3))
    nb = (path_points + _BLOCK - 1) // _BLOCK
    blocks = np.empty((2, nb, 3))
    for f in range(2):
        tips[f, 0], tips[f, 1] = _tip(kc[f], L)
        for j in range(path_points):
            paths[f, j, 0], paths[f, j, 1] = _tip(kc[f] * j / (path_points - 1), L)
        slack[f] = 0.25 * L * L * kc[f] / (path_points - 1)
        disc[f, 0], disc[f, 1], disc[f, 2] = _disc(paths[f], 0, path_points)
        for q in range(nb):
            blocks[f, q, 0], blocks[f, q, 1], blocks[f, q, 2] = _disc(
                paths[f], q * _BLOCK, min((q + 1) * _BLOCK, path_points))
    return paths, slack, tips, disc, blocks, np.empty(nb)


@njit(cache=True)
def clearance_kernel(local: np.ndarray, roots: np.ndarray, es: np.ndarray, ns: np.ndarray,
                      kc: np.ndarray, L: float, mount: np.ndarray, path_points: int, h: float,
                      body: float, prune: bool, early: bool) -> tuple[float, bool]:
    """(min over the points of the distance to the cage fingers + mount, whether some point's
    distance d to the closing region has (d - h) - body < 0) (``centre_line_distance``'s two
    columns: the first as its minimum, the second as that verdict, which is the same verdict
    as on the column's minimum).

    The tip's path (the costly part) is measured only for points it could still bring within
    h + body: not once a point is within, not when the point's distance out of the hand plane
    or from the disc that holds the path (less the path's slack) is already farther
    (``prune`` False: every point against the whole path, for the tests).

    ``early``: return as soon as the cage distance so far has (d - h) - body < 0 (the fingers
    collide, whatever the other points and the sweep say); the distance returned is then that
    witness, not the minimum, and the sweep verdict covers only the points seen."""
    best_cage = np.inf
    hit = False
    safe = (h + body) * (1.0 + 1e-9) + 1e-12  # a bound this far out cannot change the verdict
    safe2 = safe * safe
    paths, slack, tips, disc, blocks, lbs = _path_tables(kc, L, path_points)
    for i in range(local.shape[0]):
        d_cage, d_sweep = _point(local[i, 0], local[i, 1], local[i, 2], hit, h, body, safe2,
                                 roots, es, ns, kc, L, mount, tips, paths, blocks, lbs, slack,
                                 disc, path_points, prune, False)
        if not hit:
            hit = (min(d_sweep, d_cage) - h) - body < 0.0
        best_cage = min(best_cage, d_cage)
        if early and (best_cage - h) - body < 0.0:
            return best_cage, hit
    return best_cage, hit


@njit(cache=True)
def _visit(x: float, y: float, z: float, settled: bool, hit: bool, best_cage: float, h: float,
           body: float, safe2: float, roots: np.ndarray, es: np.ndarray, ns: np.ndarray,
           kc: np.ndarray, L: float, mount: np.ndarray, tips: np.ndarray, paths: np.ndarray,
           blocks: np.ndarray, lbs: np.ndarray, slack: np.ndarray, disc: np.ndarray,
           path_points: int) -> tuple[bool, float]:
    """One sample (x, y, z) of ``face_clearance_kernel``: (the sweep verdict so far, the cage
    minimum so far) after it. ``settled``: its ball showed that no sample of its triangle or
    block is within h + body of the closing region, so only its cage distance is measured."""
    d_cage, d_sweep = _point(x, y, z, hit or settled, h, body, safe2, roots, es, ns, kc, L,
                             mount, tips, paths, blocks, lbs, slack, disc, path_points, True,
                             True)
    if not hit:
        d_sweep = d_cage if settled else min(d_sweep, d_cage)
        hit = (d_sweep - h) - body < 0.0
    return hit, min(best_cage, d_cage)


@njit(cache=True)
def _grid_point(tri: np.ndarray, g: int, m: int, i: int, j: int, pt: np.ndarray) -> None:
    """Point (i / m, j / m) of triangle g's barycentric grid, as ``soft_hand.triangle_samples``
    computes it (the same operations), into pt."""
    wi, wj = i / m, j / m
    w0 = 1.0 - (wi + wj)
    for a in range(3):
        pt[a] = w0 * tri[g, 0, a] + wi * tri[g, 1, a] + wj * tri[g, 2, a]


_BLOCK_STEPS = 2
"""Grid steps per block side in ``face_clearance_kernel``: triangles of more steps are bounded
block by block after the whole (blocks of up to (_BLOCK_STEPS + 1)^2 samples)."""


@njit(cache=True)
def face_clearance_kernel(tri: np.ndarray, steps: np.ndarray, roots: np.ndarray, es: np.ndarray,
                          ns: np.ndarray, kc: np.ndarray, L: float, mount: np.ndarray,
                          path_points: int, h: float, body: float, early: bool
                          ) -> tuple[float, bool]:
    """``clearance_kernel`` (pruned) on the surface samples of the triangles ``tri`` (F, 3, 3)
    [hand coordinates], made here instead of read: per triangle its three corners, then, where
    ``steps`` (F,) m > 1, its barycentric grid (i / m, j / m) for i + j <= m
    (``soft_hand.triangle_samples``' points, the same operations: the same numbers).

    Branch and bound on the cage distance: where there are several triangles, each with more
    than its corners (m > 1) is first bounded by the ball round its corners (``_run_bound``: a
    lower bound of its samples' cage distances, and whether none of them can be within
    h + body of the closing region), and the triangles are visited nearest bound first; a
    triangle whose bound is no nearer than the minimum so far is skipped when its sweep verdict
    is settled (its ball clears the closing region, or some point already collides); a
    triangle of more than ``_BLOCK_STEPS`` steps is then bounded block by block of
    its grid (the ball round a block's four corner grid points holds the block) in the same
    way. The tip's path is screened by squared distances before it is measured
    (``_path_beyond``). The same minimum and verdicts as the per-point scan of the samples (with
    ``early``, another witness may end the scan)."""
    best_cage = np.inf
    hit = False
    safe = (h + body) * (1.0 + 1e-9) + 1e-12
    safe2 = safe * safe
    paths, slack, tips, disc, blocks, lbs = _path_tables(kc, L, path_points)
    grow = max(slack[0], slack[1])
    pt = np.empty(3)
    corners = np.empty((4, 3))
    nf = tri.shape[0]
    lower = np.full(nf, -np.inf)
    clear = np.zeros(nf, dtype=np.bool_)
    for g in range(nf):
        if nf > 1 and steps[g] > 1:  # three corners alone cost less tested than bounded
            clear[g], lower[g] = _run_bound(tri[g], h, body, grow, roots, es, ns, kc, L, mount,
                                            tips, paths, blocks, lbs, slack, disc, path_points)
    for g in np.argsort(lower):
        if (clear[g] or hit) and lower[g] >= best_cage:
            continue
        m = steps[g]
        for s in range(3):
            hit, best_cage = _visit(tri[g, s, 0], tri[g, s, 1], tri[g, s, 2], clear[g], hit,
                                    best_cage, h, body, safe2, roots, es, ns, kc, L, mount,
                                    tips, paths, blocks, lbs, slack, disc, path_points)
            if early and (best_cage - h) - body < 0.0:
                return best_cage, hit
        if m <= 1:
            continue
        side = _BLOCK_STEPS + 1 if m > _BLOCK_STEPS else m + 1
        for i0 in range(0, m + 1, side):
            i1 = min(i0 + side - 1, m)
            for j0 in range(0, m - i0 + 1, side):
                j1 = min(j0 + side - 1, m - i0)
                cl = clear[g]
                if m > _BLOCK_STEPS:
                    _grid_point(tri, g, m, i0, j0, corners[0])
                    _grid_point(tri, g, m, i0, j1, corners[1])
                    _grid_point(tri, g, m, i1, j0, corners[2])
                    _grid_point(tri, g, m, i1, j1, corners[3])
                    cb, lb = _run_bound(corners, h, body, grow, roots, es, ns, kc, L, mount,
                                        tips, paths, blocks, lbs, slack, disc, path_points)
                    cl = cl or cb
                    if (cl or hit) and lb >= best_cage:
                        continue
                for i in range(i0, i1 + 1):
                    for j in range(j0, min(j1, m - i) + 1):
                        _grid_point(tri, g, m, i, j, pt)
                        hit, best_cage = _visit(pt[0], pt[1], pt[2], cl, hit, best_cage, h, body,
                                                safe2, roots, es, ns, kc, L, mount, tips, paths,
                                                blocks, lbs, slack, disc, path_points)
                        if early and (best_cage - h) - body < 0.0:
                            return best_cage, hit
    return best_cage, hit


@njit(cache=True)
def _arc_xy(rx: float, ry: float, ex: float, ey: float, nx: float, ny: float, k: float,
            t: float) -> tuple[float, float]:
    """Centre-line point at arc length t of curvature k (``soft_hand.arc_points``, one point)."""
    kt = k * t
    if abs(kt) < 1e-6:
        s = t - k * t ** 3 / 6.0
        c = k * t ** 2 / 2.0
    else:
        s = math.sin(kt) / k
        c = (1.0 - math.cos(kt)) / k
    return rx + s * ex + c * nx, ry + s * ey + c * ny


@njit(cache=True)
def arc_points_kernel(root: np.ndarray, e: np.ndarray, n: np.ndarray, k: np.ndarray,
                      t: np.ndarray, t2: np.ndarray, t3: np.ndarray) -> np.ndarray:
    """``soft_hand.arc_points`` of the curvatures k (N,) at arc lengths t (T,) (t2, t3: numpy's
    t ** 2 and t ** 3, which the series of a nearly straight finger uses): (N, T, 2), each
    number by the same operations in the same order."""
    N, T = k.shape[0], t.shape[0]
    out = np.empty((N, T, 2))
    for i in range(N):
        ki = k[i]
        for j in range(T):
            kt = ki * t[j]
            if abs(kt) < 1e-6:
                s = t[j] - ki * t3[j] / 6.0
                c = ki * t2[j] / 2.0
            else:
                s = math.sin(kt) / ki
                c = (1.0 - math.cos(kt)) / ki
            out[i, j, 0] = root[0] + s * e[0] + c * n[0]
            out[i, j, 1] = root[1] + s * e[1] + c * n[1]
    return out


@njit(cache=True)
def _section_distance(q: np.ndarray, rx: float, ry: float, ex: float, ey: float, nx: float,
                      ny: float, k: float, L: float, cut: float, lip: float, far: float,
                      known: np.ndarray, at: np.ndarray) -> float:
    """min over the points q (M, 2) of their distance to the centre-line of curvature k
    (``soft_hand.arc_distance``, reduced to its minimum).

    The fast path (``curls_kernel``'s ``cut``): it stops at the first point nearer than
    ``cut`` (a number below ``cut``, as the minimum is), and skips the points whose distance
    at another curvature (``known``, at ``at``; both updated) shows them beyond ``far`` at k
    (arcs move at most ``lip`` per unit curvature): then the minimum over the other points,
    which is the minimum itself wherever that is below ``far``. ``cut`` -inf and ``far`` inf:
    the plain minimum."""
    tx, ty = _arc_xy(rx, ry, ex, ey, nx, ny, k, L)
    best = np.inf
    for m in range(q.shape[0]):
        if known[m] - lip * abs(k - at[m]) >= far:
            continue
        ux, uy = q[m, 0] - rx, q[m, 1] - ry
        ue = ux * ex + uy * ey
        un = ux * nx + uy * ny
        if k < 1e-9:
            d = math.hypot(min(max(ue, 0.0), L) - ue, un)
        else:
            rho = 1.0 / k
            wy = un - rho
            phi = math.atan2(ue, -wy)
            if phi < 0.0:
                phi += 2.0 * math.pi
            if phi <= k * L:
                d = abs(math.hypot(ue, wy) - rho)
            else:
                dx, dy = q[m, 0] - tx, q[m, 1] - ty
                d = min(math.hypot(ue, un), math.sqrt(dx * dx + dy * dy))
        known[m], at[m] = d, k
        best = min(best, d)
        if best < cut:
            break
    return best


@njit(cache=True)
def curls_kernel(q: np.ndarray, root: np.ndarray, e: np.ndarray, n: np.ndarray, L: float,
                 ks: np.ndarray, clearances: np.ndarray, steps: int, cut: bool = False) -> np.ndarray:
    """(C, N) ``soft_hand.closing_curls`` of the sections q (N, M, 2): per clearance the last
    curvature of the leading run of the grid ks whose section distance is at least the
    clearance, refined by ``steps`` bisections (0 when the open finger is already too close).

    ``cut`` (stretch.FAST): a section distance only as far as its verdicts need it (see
    ``_section_distance``: it stops below the clearance it is compared with, and skips the
    points an earlier curvature showed beyond every clearance), and a curl at the grid's last
    curvature skips its bisection (its interval is one point: every midpoint is that point)."""
    rx, ry, ex, ey, nx, ny = root[0], root[1], e[0], e[1], n[0], n[1]
    K = ks.shape[0]
    out = np.zeros((clearances.shape[0], q.shape[0]))
    dist = np.empty(K)
    cmin = clearances.min()
    # the arcs of curvatures k and k' are within L^2 / 2 |k - k'| of each other: a point that
    # much (and a round-off allowance) beyond every clearance at k' is beyond them at k
    lip = 0.5 * L * L if cut else 0.0
    far = clearances.max() + 1e-12 if cut else np.inf
    known = np.empty(q.shape[1])
    at = np.zeros(q.shape[1])
    for i in range(q.shape[0]):
        qi = q[i]
        known[:] = -np.inf
        dist[:] = -np.inf  # beyond the first grid curvature blocked for every clearance
        for j in range(K):
            dist[j] = _section_distance(qi, rx, ry, ex, ey, nx, ny, ks[j], L,
                                        cmin if cut else -np.inf, lip, far, known, at)
            if not dist[j] >= cmin:
                break
        for c in range(clearances.shape[0]):
            cl = clearances[c]
            j = -1
            while j + 1 < K and dist[j + 1] >= cl:
                j += 1
            if j < 0:
                continue
            lo = ks[j]
            hi = ks[j + 1] if j + 1 < K else lo
            if cut and hi == lo:
                out[c, i] = lo
                continue
            for _ in range(steps):
                mid = 0.5 * (lo + hi)
                if _section_distance(qi, rx, ry, ex, ey, nx, ny, mid, L, cl if cut else -np.inf,
                                     lip, far, known, at) >= cl:
                    lo = mid
                else:
                    hi = mid
            out[c, i] = lo
    return out


@njit(cache=True)
def _gap_below(k0: float, k1: float, roots: np.ndarray, es: np.ndarray, ns: np.ndarray,
               t: np.ndarray, skip: np.ndarray, gap: float) -> bool:
    """Whether ``soft_hand.finger_gap`` of one candidate (curvatures k0, k1) is below ``gap``.

    The same verdict as comparing the minimum distance with ``gap``: sqrt is correctly rounded
    and monotone, so the minimum of the square roots is the square root of the smallest sum of
    squares, which is taken once at the end; a pair whose sum of squares is below (gap (1 -
    1e-12))^2 has a distance below gap whatever the rounding, and ends the scan."""
    T = t.shape[0]
    p0 = np.empty((T, 2))
    sure = (gap * (1.0 - 1e-12)) ** 2 if gap > 0.0 else -1.0
    best = np.inf
    for a in range(T):
        p0[a, 0], p0[a, 1] = _arc_xy(roots[0, 0], roots[0, 1], es[0, 0], es[0, 1], ns[0, 0],
                                     ns[0, 1], k0, t[a])
    for b in range(T):
        x1, y1 = _arc_xy(roots[1, 0], roots[1, 1], es[1, 0], es[1, 1], ns[1, 0], ns[1, 1], k1, t[b])
        for a in range(T):
            if not skip[a, b]:
                dx, dy = p0[a, 0] - x1, p0[a, 1] - y1
                s = dx * dx + dy * dy
                if s < best:
                    best = s
                    if s < sure:
                        return True
    return not math.sqrt(best) >= gap


@njit(cache=True)
def separate_kernel(k: np.ndarray, roots: np.ndarray, es: np.ndarray, ns: np.ndarray,
                    t: np.ndarray, skip: np.ndarray, gap: float, steps: int) -> np.ndarray:
    """``soft_hand.separate``: curvatures (N, 2) scaled back together by bisection on the
    factor in [0, 1] until the fingers keep ``gap`` (skip: (T, T) pairs near the mount)."""
    out = k.copy()
    for i in range(k.shape[0]):
        if not _gap_below(k[i, 0], k[i, 1], roots, es, ns, t, skip, gap):
            continue
        lo, hi = 0.0, 1.0
        for _ in range(steps):
            mid = 0.5 * (lo + hi)
            if not _gap_below(k[i, 0] * mid, k[i, 1] * mid, roots, es, ns, t, skip, gap):
                lo = mid
            else:
                hi = mid
        out[i, 0] = k[i, 0] * lo
        out[i, 1] = k[i, 1] * lo
    return out


@njit(cache=True)
def all_inside_kernel(q: np.ndarray, poly: np.ndarray) -> bool:
    """Whether every 2-D point q (M, 2) lies in the closed polygon poly (k, 2) by
    ``soft_hand.inside_polygon``'s crossing-number test (the same arithmetic, point by point),
    stopping at the first point outside."""
    k = poly.shape[0]
    for m in range(q.shape[0]):
        qx, qy = q[m, 0], q[m, 1]
        crossings = 0
        for e in range(k):
            ax, ay = poly[e, 0], poly[e, 1]
            f = e + 1 if e + 1 < k else 0
            bx, by = poly[f, 0], poly[f, 1]
            if (ay > qy) != (by > qy):
                dy = by - ay if by != ay else 1.0
                if qx < ax + (qy - ay) * (bx - ax) / dy:
                    crossings += 1
        if crossings % 2 == 0:
            return False
    return True


@njit(cache=True)
def slab_faces_kernel(tri: np.ndarray, centre: np.ndarray, reach: np.ndarray, near: np.ndarray,
                      pg: np.ndarray, R: np.ndarray, c: np.ndarray, half: float,
                      slo: np.ndarray, shi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The faces of ``near`` (indices into the world triangles ``tri`` (F, 3, 3)) whose box in
    the hand frame (origin ``pg``, axes the columns of ``R``) meets the slab [slo, shi], in the
    order of ``near``: (their triangles in hand coordinates (H, 3, 3), their indices (H,)).
    A face whose ball (``centre``, ``reach``: its box lies within it in any frame) is more than
    ``half`` from ``c`` (the slab's centre in the world) is skipped unseen."""
    out = np.empty((near.shape[0], 3, 3))
    ids = np.empty(near.shape[0], dtype=np.int64)
    h = 0
    loc = np.empty((3, 3))
    for m in range(near.shape[0]):
        f = near[m]
        dx, dy, dz = centre[f, 0] - c[0], centre[f, 1] - c[1], centre[f, 2] - c[2]
        if not math.sqrt(dx * dx + dy * dy + dz * dz) <= reach[f] + half:
            continue
        meets = True
        for a in range(3):
            lo, hi = np.inf, -np.inf
            for k in range(3):
                x = ((tri[f, k, 0] - pg[0]) * R[0, a] + (tri[f, k, 1] - pg[1]) * R[1, a]
                     + (tri[f, k, 2] - pg[2]) * R[2, a])
                loc[k, a] = x
                lo = min(lo, x)
                hi = max(hi, x)
            if lo > shi[a] or hi < slo[a]:
                meets = False
                break
        if meets:
            out[h] = loc
            ids[h] = f
            h += 1
    return out[:h], ids[:h]
