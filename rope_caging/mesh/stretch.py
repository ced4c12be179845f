"""Stage 'stretch' (paper §III-C): shorten each initial ring to a locally shortest loop.

A rope is held as a *sleeve*: the cyclic list of edges it crosses (``se``, with the crossing
parameter ``st`` in [0, 1] along ``edges[e, 0] -> edges[e, 1]``) and of the faces between
consecutive crossings (``sf[i]`` holds crossings i and i+1). Every segment therefore lies in one
triangle, so the rope never leaves the surface.

For a fixed sleeve the rope length is a convex function of the crossing parameters (a sum of norms
of affine maps), and the paper's *edge operator* (equal-angle condition after unfolding) is exact
coordinate descent on it. We minimise it exactly with a projected Newton method whose Hessian is
cyclic tridiagonal (O(n) per step), which reaches the equal-angle condition at every free crossing
to machine precision. Where crossings are clamped to a vertex v the rope passes through v; the
*node operator* then compares the surface angles on both sides of the rope at v: if the side the
sleeve runs on is smaller than pi the rope is released inside that fan, if the other side is smaller
than pi the sleeve is re-routed around v through the other fan (both strictly shorten the rope).
A sleeve that enters and leaves a face through the same edge is cut back. The loop ends when every
vertex the rope touches has both surface angles >= pi (up to ``ANGLE_EPS``) and Newton has converged:
this is the geodesic certificate of DESIGN.md.

The hot loops are compiled with numba (``cache=True``); with NUMBA_DISABLE_JIT=1 the same code runs
as plain Python, which is how bench/ measures what compiling buys.
"""
from __future__ import annotations

import math
import threading
import time
from enum import IntEnum

import numpy as np

import numba
from numba import njit, prange

from ..model.tolerances import (ACTIVE, ANGLE_EPS, CAPPED, CERTIFICATE_TOL, NEWTON_ROUND,  # noqa: E402
                                 SNAP, STALL, TOL, VTOL)  # (the one tolerance table)

class Status(IntEnum):
    """What stretching a ring ended in (the kernels return the plain ints below)."""

    CONVERGED = 0  # a locally shortest loop that passes the certificate
    COLLAPSED = 1  # shrank onto a vertex, into one triangle or back along itself: no cage
    MAX_ROUNDS = 2  # did not converge (stopped short of its certificate, or Newton stalled)
    OVERFLOW = 3  # stretch_many only: the result did not fit its slot


# the codes as plain ints for the numba kernels (an IntEnum member compares equal to its int)
CONVERGED = int(Status.CONVERGED)
COLLAPSED = int(Status.COLLAPSED)
MAX_ROUNDS = int(Status.MAX_ROUNDS)
OVERFLOW = int(Status.OVERFLOW)


@njit(cache=True)
def _vangle(ax, ay, az, bx, by, bz):
    cx = ay * bz - az * by
    cy = az * bx - ax * bz
    cz = ax * by - ay * bx
    return math.atan2(math.sqrt(cx * cx + cy * cy + cz * cz), ax * bx + ay * by + az * bz)


@njit(cache=True)
def _corner(faces, corner, f, v):
    for k in range(3):
        if faces[f, k] == v:
            return corner[f, k]
    return -1.0


@njit(cache=True)
def _shared_edge(face_edges, f, g):
    for i in range(3):
        for j in range(3):
            if face_edges[f, i] == face_edges[g, j]:
                return face_edges[f, i]
    return -1


@njit(cache=True)
def _point(V, edges, e, t, out):
    a = edges[e, 0]
    b = edges[e, 1]
    for k in range(3):
        out[k] = (1.0 - t) * V[a, k] + t * V[b, k]


@njit(cache=True)
def _length(V, edges, se, st, n):
    """Rope length of a sleeve (no allocation: called in every line-search step)."""
    a = edges[se[n - 1], 0]
    b = edges[se[n - 1], 1]
    t = st[n - 1]
    px = (1.0 - t) * V[a, 0] + t * V[b, 0]
    py = (1.0 - t) * V[a, 1] + t * V[b, 1]
    pz = (1.0 - t) * V[a, 2] + t * V[b, 2]
    L = 0.0
    for i in range(n):
        a = edges[se[i], 0]
        b = edges[se[i], 1]
        t = st[i]
        x = (1.0 - t) * V[a, 0] + t * V[b, 0]
        y = (1.0 - t) * V[a, 1] + t * V[b, 1]
        z = (1.0 - t) * V[a, 2] + t * V[b, 2]
        L += math.sqrt((x - px) ** 2 + (y - py) ** 2 + (z - pz) ** 2)
        px, py, pz = x, y, z
    return L


@njit(cache=True)
def _solve_cyclic(a, b, rhs, n):
    """Solve the symmetric cyclic tridiagonal system diag a, off-diagonal b[i] = H[i, i+1 mod n]."""
    x = np.empty(n)
    _solve_cyclic_into(a, b, rhs, n, x, np.empty(n), np.empty(n), np.empty(n), np.empty(n))
    return x


@njit(cache=True)
def _solve_cyclic_into(a, b, rhs, n, x, d, u, cp, y):
    """:func:`_solve_cyclic` into x, with caller-owned work buffers d, u, cp, y (each at least n
    long, any content; ``a``, ``b``, ``rhs`` are not changed). Sherman-Morrison on the Thomas
    algorithm: the cyclic corner moved into a rank-one update u."""
    if n == 1:
        x[0] = rhs[0] / a[0]
        return
    if n == 2:
        h01 = b[0] + b[1]
        det = a[0] * a[1] - h01 * h01
        x[0] = (a[1] * rhs[0] - h01 * rhs[1]) / det
        x[1] = (a[0] * rhs[1] - h01 * rhs[0]) / det
        return
    c = b[n - 1]
    gamma = -a[0]
    for i in range(n):
        d[i] = a[i]
        y[i] = rhs[i]
        u[i] = 0.0
    d[0] -= gamma
    d[n - 1] -= c * c / gamma
    u[0] = gamma
    u[n - 1] = c
    z = u  # Thomas algorithm on two right-hand sides at once
    cp[0] = b[0] / d[0]
    y[0] = y[0] / d[0]
    z[0] = z[0] / d[0]
    for i in range(1, n):
        off = b[i - 1]
        m = d[i] - off * cp[i - 1]
        cp[i] = b[i] / m if i < n - 1 else 0.0
        y[i] = (y[i] - off * y[i - 1]) / m
        z[i] = (z[i] - off * z[i - 1]) / m
    for i in range(n - 2, -1, -1):
        y[i] -= cp[i] * y[i + 1]
        z[i] -= cp[i] * z[i + 1]
    fac = (y[0] + c * y[n - 1] / gamma) / (1.0 + z[0] + c * z[n - 1] / gamma)
    for i in range(n):
        x[i] = y[i] - fac * z[i]


@njit(cache=True)
def _trial_length(ax, ay, az, bx, by, bz, st, step, active, alpha, tnew, px, py, pz, seg, n, L):
    """One line-search trial: tnew = clamp(st + alpha step) on the active crossings (st
    elsewhere); the length of the rope through tnew if it is shorter than L, else -1.

    The reference's arithmetic (_length on tnew: the same point formula on the same edge end
    points, here held as coordinate columns ax..bz; the same segment expressions, summed in the
    same order), so the same decision and, for a shorter trial, _length(tnew) to the last bit.
    The points and segment lengths come in loops without a carried dependency (the compiler
    vectorises them); only the ordered sum is sequential, and only taken where a quicker sum
    cannot decide. The reference stops summing once the running sum reaches L; a sum of
    non-negative terms never decreases in floating point, so the full sum reaching L is the same
    test."""
    for i in range(n):
        v = st[i] + alpha * step[i] if active[i] else st[i]
        t = 0.0 if v < 0.0 else (1.0 if v > 1.0 else v)
        tnew[i] = t
        px[i] = (1.0 - t) * ax[i] + t * bx[i]
        py[i] = (1.0 - t) * ay[i] + t * by[i]
        pz[i] = (1.0 - t) * az[i] + t * bz[i]
    seg[0] = math.sqrt((px[0] - px[n - 1]) ** 2 + (py[0] - py[n - 1]) ** 2 + (pz[0] - pz[n - 1]) ** 2)
    for i in range(1, n):
        seg[i] = math.sqrt((px[i] - px[i - 1]) ** 2 + (py[i] - py[i - 1]) ** 2
                           + (pz[i] - pz[i - 1]) ** 2)
    # most trials are clearly longer: four partial sums (no carried dependency on one add)
    # decide those. Both that sum and the ordered one are within n u S of the exact sum S of
    # the same terms (u = 2^-53), so a sum more than 8 n u above L is an ordered sum >= L too
    s0 = s1 = s2 = s3 = 0.0
    q = n - n % 4
    for i in range(0, q, 4):
        s0 += seg[i]
        s1 += seg[i + 1]
        s2 += seg[i + 2]
        s3 += seg[i + 3]
    s4 = (s0 + s1) + (s2 + s3)
    for i in range(q, n):
        s4 += seg[i]
    if s4 - 8.0 * n * 1.1102230246251565e-16 * s4 >= L:  # (NaN, inf: the ordered sum decides)
        return -1.0
    acc = 0.0
    for i in range(n):
        acc += seg[i]
    return acc if acc < L else -1.0


@njit(cache=True)
def _classify(t, gi):
    """Newton's active set at a crossing with parameter t and gradient gi: (push, free), push
    -1 or +1 for a crossing sent straight onto a vertex, free for one Newton may move (scalars:
    called per crossing, no array arguments to count references of)."""
    # epsilon-active set (Bertsekas): a crossing next to a vertex that the gradient pushes
    # onto it goes straight to the vertex (Newton alone crawls there: its Hessian ~ 1/l)
    if (0.0 < t < SNAP and gi > 0.0) or (1.0 - SNAP < t < 1.0 and gi < 0.0):
        return (-1.0 if gi > 0.0 else 1.0), False
    return 0.0, (0.0 < t < 1.0) or (t <= 0.0 and gi < 0.0) or (t >= 1.0 and gi > 0.0)


@njit(cache=True)
def _damp_and_fix(diag, off, free, g, rhs, n):
    """Newton's system: a tiny damping on the free crossings' diagonal, the others fixed (unit
    row, no coupling, no right-hand side)."""
    dmean = 0.0
    for i in range(n):
        dmean += diag[i]
    lam = 1e-10 * dmean / n + 1e-300
    for i in range(n):
        if free[i]:
            diag[i] += lam
            rhs[i] = -g[i]
        else:
            diag[i] = 1.0
            rhs[i] = 0.0
            off[i] = 0.0
            off[i - 1 if i > 0 else n - 1] = 0.0


@njit(cache=True)
def _descent(g, step, rhs, diag, push, n):
    """Newton's step (in place): the gradient's where Newton's is no descent direction, and a
    full step onto the vertex at the pushed crossings."""
    slope = 0.0
    for i in range(n):
        slope += g[i] * step[i]
    if slope >= 0.0:  # not a descent direction (ill-conditioned): fall back to gradient
        for i in range(n):
            step[i] = rhs[i] / diag[i]
    for i in range(n):
        if push[i] != 0.0:
            step[i] = push[i]


@njit(cache=True)
def newton_sleeve(V, edges, se, st, n, gtol, max_iter, fast=True):
    """Minimise the rope length over the crossing parameters of a fixed sleeve (in place).

    Returns (length, converged). Crossings whose neighbouring segment has zero length (several
    crossings clamped at one vertex) are held fixed: the node operator decides about them.
    ``fast``: run :func:`_newton_fast` (the same decisions and bits, fewer operations); False
    runs the reference code below (bench/ and the tests compare the two)."""
    if fast:
        return _newton_fast(V, edges, se, st, n, gtol, max_iter, _workspace(n))
    A = np.empty((n, 3))
    D = np.empty((n, 3))
    for i in range(n):
        a = edges[se[i], 0]
        b = edges[se[i], 1]
        for k in range(3):
            A[i, k] = V[a, k]
            D[i, k] = V[b, k] - V[a, k]
    X = np.empty((n, 3))
    U = np.empty((n, 3))
    ln = np.empty(n)
    g = np.empty(n)
    diag = np.empty(n)
    off = np.empty(n)
    free = np.zeros(n, dtype=np.bool_)
    push = np.zeros(n)
    tnew = np.empty(n)
    tiny = 1e-14
    L = 0.0
    converged = False
    iters = 0
    for it in range(max_iter):
        iters += 1
        for i in range(n):
            for k in range(3):
                X[i, k] = A[i, k] + st[i] * D[i, k]
        L = 0.0
        for i in range(n):
            j = i + 1 if i + 1 < n else 0  # (i + 1) % n without an integer division
            s = 0.0
            for k in range(3):
                U[i, k] = X[j, k] - X[i, k]
                s += U[i, k] * U[i, k]
            s = math.sqrt(s)
            ln[i] = s
            L += s
            if s > 0:
                for k in range(3):
                    U[i, k] /= s
        scale = L / n + tiny
        gmax = 0.0
        for i in range(n):
            p = i - 1 if i > 0 else n - 1
            free[i] = False
            g[i] = 0.0
            push[i] = 0.0
            if ln[p] <= tiny * scale or ln[i] <= tiny * scale:
                continue
            gi = 0.0
            for k in range(3):
                gi += (U[p, k] - U[i, k]) * D[i, k]
            g[i] = gi
            push[i], free[i] = _classify(st[i], gi)
            if (free[i] or push[i] != 0.0) and abs(gi) > gmax:
                gmax = abs(gi)
        if gmax <= gtol:
            converged = True
            break
        # Hessian: segment i couples crossings i and i+1 through P_i = (I - u u^T) / l_i
        for i in range(n):
            diag[i] = 0.0
            off[i] = 0.0
        for i in range(n):
            j = i + 1 if i + 1 < n else 0
            if ln[i] <= tiny * scale:
                continue
            inv = 1.0 / ln[i]
            ud_i = U[i, 0] * D[i, 0] + U[i, 1] * D[i, 1] + U[i, 2] * D[i, 2]
            ud_j = U[i, 0] * D[j, 0] + U[i, 1] * D[j, 1] + U[i, 2] * D[j, 2]
            dd_ii = D[i, 0] * D[i, 0] + D[i, 1] * D[i, 1] + D[i, 2] * D[i, 2]
            dd_jj = D[j, 0] * D[j, 0] + D[j, 1] * D[j, 1] + D[j, 2] * D[j, 2]
            dd_ij = D[i, 0] * D[j, 0] + D[i, 1] * D[j, 1] + D[i, 2] * D[j, 2]
            diag[i] += (dd_ii - ud_i * ud_i) * inv
            diag[j] += (dd_jj - ud_j * ud_j) * inv
            off[i] = -(dd_ij - ud_i * ud_j) * inv
        rhs = np.empty(n)
        _damp_and_fix(diag, off, free, g, rhs, n)
        step = _solve_cyclic(diag, off, rhs, n)
        _descent(g, step, rhs, diag, push, n)
        alpha = 1.0
        accepted = False
        Lnew = -1.0
        for ls in range(40):
            for i in range(n):
                v = st[i] + alpha * step[i] if (free[i] or push[i] != 0.0) else st[i]
                tnew[i] = 0.0 if v < 0.0 else (1.0 if v > 1.0 else v)
            Lnew = _length(V, edges, se, tnew, n)
            if Lnew < L:
                accepted = True
                break
            alpha *= 0.5
        if not accepted:
            converged = True  # no decrease possible at working precision
            break
        for i in range(n):
            st[i] = tnew[i]
    return _length(V, edges, se, st, n), converged, iters


@njit(cache=True)
def _workspace(n):
    """Buffers of :func:`_newton_fast` for sleeves of up to n crossings."""
    return np.empty((29, n)), np.empty((2, n), dtype=np.bool_)


@njit(cache=True)
def _room(W, n):
    """W if it holds sleeves of n crossings, else a workspace twice as large."""
    return W if W[0].shape[1] >= n else _workspace(2 * n)


@njit(cache=True)
def _newton_fast(V, edges, se, st, n, gtol, max_iter, W):
    """:func:`newton_sleeve`'s reference code with the same arithmetic in fewer operations, so
    the same iterates to the last bit: coordinates held as columns (loops without a carried
    dependency vectorise; only the sums over the ring stay sequential, in the reference's order),
    the sleeve's constant dot products D_i.D_i and D_i.D_(i+1) computed once, the linear solve
    in the buffers, and the length of the last accepted trial returned (it is _length(st): the
    same sum of the same numbers). ``W``: a :func:`_workspace` of at least n (reused across a
    ring's rounds: fresh arrays every round cost more than the loops, in cold cache lines)."""
    fw, bw = W
    ax = fw[0, :n]
    ay = fw[1, :n]
    az = fw[2, :n]
    bx = fw[3, :n]
    by = fw[4, :n]
    bz = fw[5, :n]
    dx = fw[6, :n]
    dy = fw[7, :n]
    dz = fw[8, :n]
    for i in range(n):
        a = edges[se[i], 0]
        b = edges[se[i], 1]
        ax[i], ay[i], az[i] = V[a, 0], V[a, 1], V[a, 2]
        bx[i], by[i], bz[i] = V[b, 0], V[b, 1], V[b, 2]
        dx[i] = V[b, 0] - V[a, 0]
        dy[i] = V[b, 1] - V[a, 1]
        dz[i] = V[b, 2] - V[a, 2]
    ddn = fw[9, :n]  # D_i.D_i
    ddc = fw[10, :n]  # D_i.D_(i+1)
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        ddn[i] = dx[i] * dx[i] + dy[i] * dy[i] + dz[i] * dz[i]
        ddc[i] = dx[i] * dx[j] + dy[i] * dy[j] + dz[i] * dz[j]
    xx = fw[11, :n]
    xy = fw[12, :n]
    xz = fw[13, :n]
    ux = fw[14, :n]
    uy = fw[15, :n]
    uz = fw[16, :n]
    ln = fw[17, :n]
    g = fw[18, :n]
    diag = fw[19, :n]
    off = fw[20, :n]
    rhs = fw[21, :n]
    free = bw[0, :n]
    push = fw[22, :n]
    active = bw[1, :n]
    tnew = fw[23, :n]
    step = fw[24, :n]
    w1 = fw[25, :n]
    w2 = fw[26, :n]
    w3 = fw[27, :n]
    w4 = fw[28, :n]
    tiny = 1e-14
    L = 0.0
    L_st = -1.0  # _length(st) once a trial was accepted (its sum, the same numbers)
    converged = False
    iters = 0
    for it in range(max_iter):
        iters += 1
        for i in range(n):
            xx[i] = ax[i] + st[i] * dx[i]
            xy[i] = ay[i] + st[i] * dy[i]
            xz[i] = az[i] + st[i] * dz[i]
        for i in range(n):
            j = i + 1 if i + 1 < n else 0
            ex = xx[j] - xx[i]
            ey = xy[j] - xy[i]
            ez = xz[j] - xz[i]
            s = math.sqrt(0.0 + ex * ex + ey * ey + ez * ez)
            ln[i] = s
            if s > 0:
                ex /= s
                ey /= s
                ez /= s
            ux[i], uy[i], uz[i] = ex, ey, ez
        L = 0.0
        for i in range(n):
            L += ln[i]
        scale = L / n + tiny
        gmax = 0.0
        for i in range(n):
            p = i - 1 if i > 0 else n - 1
            free[i] = False
            g[i] = 0.0
            push[i] = 0.0
            if ln[p] <= tiny * scale or ln[i] <= tiny * scale:
                continue
            gi = 0.0 + (ux[p] - ux[i]) * dx[i] + (uy[p] - uy[i]) * dy[i] + (uz[p] - uz[i]) * dz[i]
            g[i] = gi
            push[i], free[i] = _classify(st[i], gi)
            if (free[i] or push[i] != 0.0) and abs(gi) > gmax:
                gmax = abs(gi)
        if gmax <= gtol:
            converged = True
            break
        for i in range(n):
            diag[i] = 0.0
            off[i] = 0.0
        for i in range(n):
            j = i + 1 if i + 1 < n else 0
            if ln[i] <= tiny * scale:
                continue
            inv = 1.0 / ln[i]
            ud_i = ux[i] * dx[i] + uy[i] * dy[i] + uz[i] * dz[i]
            ud_j = ux[i] * dx[j] + uy[i] * dy[j] + uz[i] * dz[j]
            diag[i] += (ddn[i] - ud_i * ud_i) * inv
            diag[j] += (ddn[j] - ud_j * ud_j) * inv
            off[i] = -(ddc[i] - ud_i * ud_j) * inv
        _damp_and_fix(diag, off, free, g, rhs, n)
        _solve_cyclic_into(diag, off, rhs, n, step, w1, w2, w3, w4)
        _descent(g, step, rhs, diag, push, n)
        for i in range(n):
            active[i] = free[i] or push[i] != 0.0
        alpha = 1.0
        accepted = False
        Lnew = -1.0
        for ls in range(40):
            Lnew = _trial_length(ax, ay, az, bx, by, bz, st, step, active, alpha, tnew,
                                 xx, xy, xz, w1, n, L)
            if Lnew >= 0.0:
                accepted = True
                break
            alpha *= 0.5
        if not accepted:
            converged = True  # no decrease possible at working precision
            break
        for i in range(n):
            st[i] = tnew[i]
        L_st = Lnew
    if L_st < 0.0:
        L_st = _length(V, edges, se, st, n)
    return L_st, converged, iters


@njit(cache=True)
def _clamped_vertex(edges, se, st, i):
    if st[i] <= 0.0:
        return edges[se[i], 0]
    if st[i] >= 1.0:
        return edges[se[i], 1]
    return -1


@njit(cache=True)
def _fan_pos(fan_ptr, fan_faces, v, f):
    for i in range(fan_ptr[v], fan_ptr[v + 1]):
        if fan_faces[i] == f:
            return i - fan_ptr[v]
    return -1


@njit(cache=True)
def _wedge(V, edges, faces, corner, v, p, q, wfaces, spokes, m, theta):
    """Unfolded angles of a fan wedge at v from direction p to direction q.

    wfaces[0..m] are the faces, spokes[0..m-1] the edges between consecutive faces (from v).
    Fills theta[:m] with the angle of each spoke and returns the total angle at q."""
    px, py, pz = p[0] - V[v, 0], p[1] - V[v, 1], p[2] - V[v, 2]
    qx, qy, qz = q[0] - V[v, 0], q[1] - V[v, 1], q[2] - V[v, 2]
    if m == 0:
        return _vangle(px, py, pz, qx, qy, qz)
    acc = 0.0
    for i in range(m):
        e = spokes[i]
        w = edges[e, 1] if edges[e, 0] == v else edges[e, 0]
        sx, sy, sz = V[w, 0] - V[v, 0], V[w, 1] - V[v, 1], V[w, 2] - V[v, 2]
        if i == 0:
            acc = _vangle(px, py, pz, sx, sy, sz)
        else:
            acc += _corner(faces, corner, wfaces[i], v)
        theta[i] = acc
    e = spokes[m - 1]
    w = edges[e, 1] if edges[e, 0] == v else edges[e, 0]
    sx, sy, sz = V[w, 0] - V[v, 0], V[w, 1] - V[v, 1], V[w, 2] - V[v, 2]
    return acc + _vangle(sx, sy, sz, qx, qy, qz)


@njit(cache=True)
def _run_start(cv):
    """Index where a run of crossings at one vertex begins (cv: vertex per crossing, -1 inside an
    edge), so that scanning from it no run wraps around the end."""
    n = len(cv)
    for i in range(n):
        if cv[i] != cv[i - 1 if i > 0 else n - 1]:
            return i
    return 0


@njit(cache=True)
def _run_end(cv, start, i):
    """One past the last scan position of the run that starts at scan position i."""
    n = len(cv)
    v = cv[(start + i) % n]
    j = i
    while j < n and cv[(start + j) % n] == v:
        j += 1
    return j


@njit(cache=True)
def _run_wedge(V, edges, faces, corner, se, st, sf, r0, m, v, pa, pb, wf, spk, theta):
    """The wedge at vertex v of the run of m crossings starting at r0: neighbours p, q of the run
    into pa, pb, its faces and spokes into wf, spk, spoke angles into theta; returns its angle."""
    n = len(se)
    ip = (r0 - 1) % n
    iq = (r0 + m) % n
    _point(V, edges, se[ip], st[ip], pa)
    _point(V, edges, se[iq], st[iq], pb)
    wf[0] = sf[ip]
    for r in range(m):
        spk[r] = se[(r0 + r) % n]
        wf[r + 1] = sf[(r0 + r) % n]
    return _wedge(V, edges, faces, corner, v, pa, pb, wf, spk, m, theta)


@njit(cache=True)
def _straight_in_wedge(V, edges, faces, v, p, q, wfaces, spokes, theta, total, m, out_t):
    """Pull the rope off vertex v inside a wedge whose unfolded angle ``total`` is below pi.

    The corner p' - v - q' (p', q' on the rope's segments at distance rho from v) is replaced by
    the straight segment p'-q' of the unfolding; rho stays inside every wedge face, so the new
    crossings lie strictly inside their spokes and the rope gets strictly shorter."""
    rp = math.sqrt((p[0] - V[v, 0]) ** 2 + (p[1] - V[v, 1]) ** 2 + (p[2] - V[v, 2]) ** 2)
    rq = math.sqrt((q[0] - V[v, 0]) ** 2 + (q[1] - V[v, 1]) ** 2 + (q[2] - V[v, 2]) ** 2)
    rho = min(rp, rq)
    for i in range(m + 1):
        f = wfaces[i]
        a = -1
        b = -1
        for k in range(3):
            if faces[f, k] != v:
                if a < 0:
                    a = faces[f, k]
                else:
                    b = faces[f, k]
        ex, ey, ez = V[b, 0] - V[a, 0], V[b, 1] - V[a, 1], V[b, 2] - V[a, 2]
        wx, wy, wz = V[v, 0] - V[a, 0], V[v, 1] - V[a, 1], V[v, 2] - V[a, 2]
        cx, cy, cz = ey * wz - ez * wy, ez * wx - ex * wz, ex * wy - ey * wx
        height = math.sqrt(cx * cx + cy * cy + cz * cz) / math.sqrt(ex * ex + ey * ey + ez * ez)
        if height < rho:
            rho = height
    rho *= 0.5
    Px, Py = rho, 0.0
    Qx, Qy = rho * math.cos(total), rho * math.sin(total)
    dx, dy = Qx - Px, Qy - Py
    for i in range(m):
        wx2, wy2 = math.cos(theta[i]), math.sin(theta[i])
        den = wx2 * dy - wy2 * dx
        num = Px * dy - Py * dx
        r = num / den if den != 0.0 else 0.0
        e = spokes[i]
        a = edges[e, 0]
        b = edges[e, 1]
        elen = math.sqrt((V[b, 0] - V[a, 0]) ** 2 + (V[b, 1] - V[a, 1]) ** 2 + (V[b, 2] - V[a, 2]) ** 2)
        s_ = r / elen
        if s_ < 1e-12:
            s_ = 1e-12
        if s_ > 1.0 - 1e-12:
            s_ = 1.0 - 1e-12
        out_t[i] = s_ if a == v else 1.0 - s_


@njit(cache=True)
def _cut_backtracks(se, st, sf):
    """Remove pairs of consecutive crossings of the same edge (the rope entered a face and left it
    through that edge again). Returns the shortened sleeve."""
    n = len(se)
    while n >= 2:
        hit = -1
        for i in range(n):
            if se[i] == se[i + 1 if i + 1 < n else 0]:
                hit = i
                break
        if hit < 0:
            break
        i = hit
        j = (i + 1) % n
        keep_face = sf[(i - 1) % n]  # other face of the edge: now holds crossings i-1 and j+1
        m = n - 2
        nse = np.empty(m, dtype=np.int64)
        nst = np.empty(m)
        nsf = np.empty(m, dtype=np.int64)
        for r in range(m):
            idx = (j + 1 + r) % n
            nse[r] = se[idx]
            nst[r] = st[idx]
            nsf[r] = sf[idx]
        if m > 0:
            nsf[m - 1] = keep_face
        se, st, sf, n = nse, nst, nsf, m
    return se, st, sf


@njit(cache=True)
def _fan_walk(fan_ptr, fan_faces, face_edges, v, fx, fy, direction, wf, spokes):
    """Walk around v from face fx to face fy in ``direction`` (+1 counter-clockwise): fills
    wf[0..m] with the faces (wf[0] = fx) and spokes[0..m-1] with the edges crossed; returns m."""
    deg = fan_ptr[v + 1] - fan_ptr[v]
    cur = _fan_pos(fan_ptr, fan_faces, v, fx)
    end = _fan_pos(fan_ptr, fan_faces, v, fy)
    wf[0] = fx
    m = 0
    while cur != end:
        nx = (cur + direction) % deg
        spokes[m] = _shared_edge(face_edges, fan_faces[fan_ptr[v] + cur], fan_faces[fan_ptr[v] + nx])
        wf[m + 1] = fan_faces[fan_ptr[v] + nx]
        cur = nx
        m += 1
    return m


@njit(cache=True)
def _fan_path(fan_ptr, fan_faces, face_edges, v, fx, fy):
    """Spokes and faces (after each spoke) around v from face fx to face fy, the shorter way."""
    deg = fan_ptr[v + 1] - fan_ptr[v]
    fwd = (_fan_pos(fan_ptr, fan_faces, v, fy) - _fan_pos(fan_ptr, fan_faces, v, fx)) % deg
    wf = np.empty(deg + 1, dtype=np.int64)
    spokes = np.empty(deg, dtype=np.int64)
    m = _fan_walk(fan_ptr, fan_faces, face_edges, v, fx, fy, 1 if fwd <= deg - fwd else -1, wf, spokes)
    return spokes[:m].copy(), wf[1:m + 1].copy()


@njit(cache=True)
def _resolve_pinch(edges, face_edges, fan_ptr, fan_faces, se, st, sf, cv):
    """If the rope passes through one vertex twice (a spike or a figure eight), keep the larger
    of its two loops, closed through that vertex. Returns (changed, se, st, sf)."""
    n = len(se)
    # fast exit: no vertex starts two runs
    starts = np.empty(n, dtype=np.int64)
    ns = 0
    for i in range(n):
        if cv[i] >= 0 and cv[i] != cv[i - 1 if i > 0 else n - 1]:
            starts[ns] = cv[i]
            ns += 1
    if ns < 2:
        return False, se, st, sf
    srt = np.sort(starts[:ns])
    dup = False
    for i in range(1, ns):
        if srt[i] == srt[i - 1]:
            dup = True
            break
    if not dup:
        return False, se, st, sf
    for i in range(n):
        v = cv[i]
        if v < 0 or cv[(i + 1) % n] == v:
            continue
        # i ends a run at v; look for the next run at v after a gap
        j = (i + 1) % n
        gap = 0
        while cv[j] != v and gap < n:
            j = (j + 1) % n
            gap += 1
        a0 = i
        while cv[(a0 - 1) % n] == v and (a0 - 1) % n != i:
            a0 = (a0 - 1) % n
        if gap == 0 or j == a0:  # came back to the same run: v is visited once
            continue
        # loop 1: crossings i+1 .. j-1 (gap of them); loop 2: the rest minus the runs
        k = j
        while cv[(k + 1) % n] == v and (k + 1) % n != i:
            k = (k + 1) % n
        rest = n - gap - ((k - i) % n + 1)
        if gap >= rest:
            first, count, fx, fy = (i + 1) % n, gap, sf[(j - 1) % n], sf[i]
        else:
            first, count, fx, fy = (k + 1) % n, rest, sf[(i - 1) % n], sf[k]
            # loop 2 runs from after the second visit to before the first
            j2 = i
            while cv[(j2 - 1) % n] == v:
                j2 = (j2 - 1) % n
            fx = sf[(j2 - 1) % n]
            count = (j2 - first) % n
        if count < 2:
            return True, se[:0].copy(), st[:0].copy(), sf[:0].copy()
        spokes, wf = _fan_path(fan_ptr, fan_faces, face_edges, v, fx, fy)
        m = len(spokes)
        nse = np.empty(count + m, dtype=np.int64)
        nst = np.empty(count + m)
        nsf = np.empty(count + m, dtype=np.int64)
        for r in range(count):
            idx = (first + r) % n
            nse[r] = se[idx]
            nst[r] = st[idx]
            nsf[r] = sf[idx]
        nsf[count - 1] = fx
        for r in range(m):
            e = spokes[r]
            nse[count + r] = e
            nst[count + r] = 0.0 if edges[e, 0] == v else 1.0
            nsf[count + r] = wf[r]
        return True, nse, nst, nsf
    return False, se, st, sf


@njit(cache=True)
def _common_vertex(faces, sf, n):
    for k in range(3):
        v = faces[sf[0], k]
        common = True
        for i in range(1, n):
            f = sf[i]
            if faces[f, 0] != v and faces[f, 1] != v and faces[f, 2] != v:
                common = False
                break
        if common:
            return v
    return -1


@njit(cache=True)
def _clamp_to_vertices(edges, fan_ptr, se, st):
    """Pass 1 of a round: crossings within VTOL of a vertex are put at the vertex (run analysis
    needs a clean picture of where the rope touches vertices; moving it changes length by <= VTOL*l).
    Returns the vertex of each crossing (-1 inside an edge) and a bound on the re-routed length."""
    n = len(se)
    cv = np.empty(n, dtype=np.int64)
    bound = n
    for i in range(n):
        if st[i] < VTOL:
            st[i] = 0.0
        elif st[i] > 1.0 - VTOL:
            st[i] = 1.0
        cv[i] = _clamped_vertex(edges, se, st, i)
        if cv[i] >= 0:
            bound += fan_ptr[cv[i] + 1] - fan_ptr[cv[i]]
    return cv, bound


@njit(cache=True)
def _on_one_vertex(cv):
    if cv[0] < 0:
        return False
    for i in range(len(cv)):
        if cv[i] != cv[0]:
            return False
    return True


@njit(cache=True)
def _node_operator(V, edges, faces, face_edges, corner, angle_sum, fan_ptr, fan_faces,
                   se, st, sf, cv, bound, pa, pb):
    """Pass 3 of a round: at every run of crossings clamped at one vertex v, compare the surface
    angles on both sides of the rope; release it inside its own fan, or re-route the sleeve
    through the other fan, where that side is below pi. Returns (changed, new se, st, sf)."""
    n = len(se)
    scratch = _scratch_size(fan_ptr, cv, n)
    nse = np.empty(bound, dtype=np.int64)
    nst = np.empty(bound)
    nsf = np.empty(bound, dtype=np.int64)
    ibuf = np.empty((4, scratch), dtype=np.int64)
    fbuf = np.empty((2, scratch))
    changed, k = _node_operator_into(V, edges, faces, face_edges, corner, angle_sum, fan_ptr,
                                     fan_faces, se, st, sf, cv, pa, pb, nse, nst, nsf, ibuf, fbuf)
    return changed, nse[:k].copy(), nst[:k].copy(), nsf[:k].copy()


@njit(cache=True)
def _scratch_size(fan_ptr, cv, n):
    """Length of the node operator's scratch rows: n plus the largest fan at the rope, plus 2."""
    scratch = n + 2 + int(fan_ptr[1] - fan_ptr[0])
    for i in range(n):
        if cv[i] >= 0:
            d = fan_ptr[cv[i] + 1] - fan_ptr[cv[i]] + 2
            if n + d > scratch:
                scratch = n + d
    return scratch


@njit(cache=True)
def _node_operator_into(V, edges, faces, face_edges, corner, angle_sum, fan_ptr, fan_faces,
                        se, st, sf, cv, pa, pb, nse, nst, nsf, ibuf, fbuf):
    """:func:`_node_operator` into caller-owned arrays: the new sleeve into nse, nst, nsf (room
    for ``bound``), scratch rows ibuf (4, scratch) and fbuf (2, scratch) (:func:`_scratch_size`).
    Returns (changed, length of the new sleeve)."""
    n = len(se)
    start = _run_start(cv)
    wf_buf = ibuf[0]
    spk_buf = ibuf[1]
    owf_buf = ibuf[2]
    osp_buf = ibuf[3]
    th_buf = fbuf[0]
    tt_buf = fbuf[1]
    k = 0
    changed = False
    i = 0
    while i < n:
        idx = (start + i) % n
        v = cv[idx]
        if v < 0:
            nse[k] = se[idx]
            nst[k] = st[idx]
            nsf[k] = sf[idx]
            k += 1
            i += 1
            continue
        j = _run_end(cv, start, i)
        m = j - i
        r0 = (start + i) % n
        wf = wf_buf[: m + 1]
        spk = spk_buf[:m]
        side = _run_wedge(V, edges, faces, corner, se, st, sf, r0, m, v, pa, pb, wf, spk, th_buf)
        other = angle_sum[v] - side
        if side < math.pi - ANGLE_EPS:
            # the rope can leave v inside its own fan: straight segment in the unfolding
            done = True
            mm = m
            owf, osp = wf, spk
        elif other < math.pi - ANGLE_EPS:
            # node operator: route the sleeve around v through the other fan
            done = True
            direction = -1 if fan_faces[fan_ptr[v] + (_fan_pos(fan_ptr, fan_faces, v, wf[0]) + 1)
                                        % (fan_ptr[v + 1] - fan_ptr[v])] == wf[1] else 1
            mm = _fan_walk(fan_ptr, fan_faces, face_edges, v, wf[0], wf[m], direction,
                           owf_buf, osp_buf)
            owf, osp = owf_buf[: mm + 1], osp_buf[:mm]
            if mm > 0:
                side = _wedge(V, edges, faces, corner, v, pa, pb, owf, osp, mm, th_buf)
        else:
            done = False
            mm = m
            owf, osp = wf, spk
        tt = tt_buf[:mm]
        if done:
            if mm > 0:
                _straight_in_wedge(V, edges, faces, v, pa, pb, owf, osp, th_buf, side, mm, tt)
        else:
            for r in range(m):
                tt[r] = st[(r0 + r) % n]
        for r in range(mm):
            nse[k] = osp[r]
            nst[k] = tt[r]
            nsf[k] = owf[r + 1]
            k += 1
        changed = changed or done
        i = j
    return changed, k


@njit(cache=True)
def stretch_sleeve(V, edges, faces, face_edges, corner, angle_sum, fan_ptr, fan_faces,
                   se, st, sf, max_rounds, gtol, fast=True):
    """Stretch one ring to a locally shortest loop: rounds of (cut back-tracks, collapse checks,
    Newton on the crossing parameters, clamp to vertices, resolve pinches, node operator) until
    the rope stops getting shorter (MAX_ROUNDS after ``max_rounds``, or once Newton has used
    its whole budget on an unchanged sleeve more than CAPPED rounds in a row).

    Returns (status, se, st, sf, rounds, Newton iterations, Newton work = sum of iterations * n)."""
    se = se.copy()
    st = st.copy()
    sf = sf.copy()
    pa = np.empty(3)
    pb = np.empty(3)
    status = MAX_ROUNDS
    rounds = 0
    prev_L = -1.0
    iters = 0
    work = 0
    rerouting = False
    capped = 0  # rounds in a row whose Newton used its whole budget on a sleeve left unchanged
    best_L = np.inf
    stall = 0
    retries = 0
    # fast: buffers reused by every round (fresh arrays per round cost more than the loops
    # over them, in cold cache lines): Newton's, and the node operator's output and scratch
    # (the reference allocates per round: only placeholders here)
    W = _workspace(2 * len(se) + 64 if fast else 1)
    cap0 = 4 * len(se) + 64 if fast else 1
    OE = np.empty((2, cap0), dtype=np.int64)
    OT = np.empty((2, cap0))
    OF = np.empty((2, cap0), dtype=np.int64)
    side = 0
    ibuf = np.empty((4, cap0), dtype=np.int64)
    fbuf = np.empty((2, cap0))
    for rnd in range(max_rounds):
        rounds = rnd + 1
        se, st, sf = _cut_backtracks(se, st, sf)
        n = len(se)
        if n < 3:
            status = COLLAPSED
            break
        if _common_vertex(faces, sf, n) >= 0:  # the rope only encircles one vertex: shrinks onto it
            status = COLLAPSED
            break
        # while the node operator is still re-routing, a few Newton steps per round suffice;
        # convergence is only demanded once the sleeve has settled
        was_rerouting = rerouting
        if fast:
            W = _room(W, n)
            L, conv, it = _newton_fast(V, edges, se, st, n, gtol, 2 if rerouting else NEWTON_ROUND,
                                       W)
        else:
            L, conv, it = newton_sleeve(V, edges, se, st, n, gtol,
                                        2 if rerouting else NEWTON_ROUND, False)
        iters += it
        work += it * n
        if not was_rerouting and not conv and it >= NEWTON_ROUND:
            capped += 1
            if capped > CAPPED:  # Newton stalls on this sleeve: it will not converge
                status = MAX_ROUNDS
                break
        else:
            capped = 0
        # the node operator only acts where it shortens the rope; if nothing got shorter for
        # STALL rounds the changes are below round-off: the rope is as short as it can be made
        if L < best_L - 1e-13 * L:
            best_L = L
            stall = 0
        else:
            stall += 1
            if stall > STALL:
                if _certified(V, edges, faces, corner, angle_sum, se, st, sf, L / n):
                    status = CONVERGED
                    break
                if retries < 3:
                    retries += 1
                    stall = 0
                    continue
                status = MAX_ROUNDS
                break
        cv, bound = _clamp_to_vertices(edges, fan_ptr, se, st)
        if _on_one_vertex(cv):  # the rope shrank onto one vertex
            status = COLLAPSED
            break
        pinched, se, st, sf = _resolve_pinch(edges, face_edges, fan_ptr, fan_faces, se, st, sf, cv)
        if pinched:
            rerouting = True
            capped = 0
            continue
        if bound == n:  # no crossing at a vertex: the node operator has nothing to do
            changed = False
        elif fast:
            # into the buffer the sleeve is not in (it is in OE[side] etc., or in fresh arrays)
            if bound > OE.shape[1]:
                OE = np.empty((2, 2 * bound), dtype=np.int64)
                OT = np.empty((2, 2 * bound))
                OF = np.empty((2, 2 * bound), dtype=np.int64)
            sc = _scratch_size(fan_ptr, cv, n)
            if sc > ibuf.shape[1]:
                ibuf = np.empty((4, 2 * sc), dtype=np.int64)
                fbuf = np.empty((2, 2 * sc))
            out = 1 - side
            changed, k = _node_operator_into(V, edges, faces, face_edges, corner, angle_sum,
                                             fan_ptr, fan_faces, se, st, sf, cv, pa, pb,
                                             OE[out], OT[out], OF[out], ibuf, fbuf)
            nse, nst, nsf = OE[out, :k], OT[out, :k], OF[out, :k]
            if changed:
                side = out  # the sleeve's buffer from now on
        else:
            changed, nse, nst, nsf = _node_operator(V, edges, faces, face_edges, corner,
                                                    angle_sum, fan_ptr, fan_faces, se, st, sf,
                                                    cv, bound, pa, pb)
        rerouting = changed
        if changed:
            capped = 0
            if len(nse) < 3:
                status = COLLAPSED
                break
            se, st, sf = nse, nst, nsf
            continue
        if conv or (not was_rerouting and abs(prev_L - L) <= 1e-14 * L):  # or no progress at all
            if _certified(V, edges, faces, corner, angle_sum, se, st, sf, L / n):
                status = CONVERGED
                break
            if retries < 3:
                retries += 1
                prev_L = -1.0
                continue
            status = MAX_ROUNDS  # stuck short of the certificate: not a locally shortest loop
            break
        prev_L = L
    if fast:  # not views into the buffers
        se, st, sf = se.copy(), st.copy(), sf.copy()
    return status, se, st, sf, rounds, iters, work


@njit(cache=True)
def _certified(V, edges, faces, corner, angle_sum, se, st, sf, seg):
    """Whether a rope that stopped shortening passes the certificate. If not, crossings within
    ACTIVE x the mean segment length ``seg`` of a vertex are put on it (in place): Newton stops
    short of a vertex that the rope runs through, its Hessian ~ 1/l on segments of a nanometre;
    on the vertex the node operator decides, in the next round."""
    if sleeve_certificate(V, edges, faces, corner, angle_sum, se, st, sf) <= CERTIFICATE_TOL:
        return True
    tol = ACTIVE * seg
    for i in range(len(se)):
        a = edges[se[i], 0]
        b = edges[se[i], 1]
        d = math.sqrt((V[b, 0] - V[a, 0]) ** 2 + (V[b, 1] - V[a, 1]) ** 2 + (V[b, 2] - V[a, 2]) ** 2)
        if st[i] * d < tol:
            st[i] = 0.0
        elif (1.0 - st[i]) * d < tol:
            st[i] = 1.0
    return False


@njit(cache=True)
def sleeve_certificate(V, edges, faces, corner, angle_sum, se, st, sf):
    """Largest violation [rad] of the locally-shortest conditions on a stretched sleeve: the
    equal-angle condition at every crossing strictly inside its edge, and both surface angles
    >= pi wherever the rope runs through a vertex."""
    n = len(se)
    pa = np.empty(3)
    pb = np.empty(3)
    x = np.empty(3)
    err = 0.0
    cv = np.empty(n, dtype=np.int64)
    for i in range(n):
        cv[i] = _clamped_vertex(edges, se, st, i)
    start = _run_start(cv)
    i = 0
    while i < n:
        idx = (start + i) % n
        v = cv[idx]
        if v < 0:
            _point(V, edges, se[(idx - 1) % n], st[(idx - 1) % n], pa)
            _point(V, edges, se[(idx + 1) % n], st[(idx + 1) % n], pb)
            _point(V, edges, se[idx], st[idx], x)
            a = edges[se[idx], 0]
            b = edges[se[idx], 1]
            dx, dy, dz = V[b, 0] - V[a, 0], V[b, 1] - V[a, 1], V[b, 2] - V[a, 2]
            s1 = _vangle(pa[0] - x[0], pa[1] - x[1], pa[2] - x[2], dx, dy, dz)
            s2 = _vangle(pb[0] - x[0], pb[1] - x[1], pb[2] - x[2], dx, dy, dz)
            e = abs(s1 + s2 - math.pi)
            if e > err:
                err = e
            i += 1
            continue
        j = _run_end(cv, start, i)
        m = j - i
        side = _run_wedge(V, edges, faces, corner, se, st, sf, (start + i) % n, m, v, pa, pb,
                          np.empty(m + 1, dtype=np.int64), np.empty(m, dtype=np.int64), np.empty(m))
        worst = min(side, angle_sum[v] - side)
        if math.pi - worst > err:
            err = math.pi - worst
        i = j
    return err


@njit(cache=True, parallel=True)
def stretch_many(V, edges, faces, face_edges, corner, angle_sum, fan_ptr, fan_faces,
                 ptr, se_all, st_all, sf_all, max_rounds, gtol, fast=True):
    """stretch_sleeve for many rings at once, in parallel threads (rings are independent).

    Ring i comes as se_all[ptr[i]:ptr[i+1]] etc. Results go to arrays with room for 4 n + 64
    crossings per ring; a ring needing more is marked OVERFLOW and stretched again alone."""
    m = len(ptr) - 1
    cap = np.empty(m + 1, dtype=np.int64)
    cap[0] = 0
    for i in range(m):
        cap[i + 1] = cap[i] + 4 * (ptr[i + 1] - ptr[i]) + 64
    out_e = np.empty(cap[m], dtype=np.int64)
    out_t = np.empty(cap[m])
    out_f = np.empty(cap[m], dtype=np.int64)
    out_n = np.zeros(m, dtype=np.int64)
    status = np.empty(m, dtype=np.int64)
    stats = np.zeros((m, 3), dtype=np.int64)
    for i in prange(m):
        a, b = ptr[i], ptr[i + 1]
        st_, e, t, f, rounds, iters, work = stretch_sleeve(
            V, edges, faces, face_edges, corner, angle_sum, fan_ptr, fan_faces,
            se_all[a:b], st_all[a:b], sf_all[a:b], max_rounds, gtol, fast)
        stats[i, 0] = rounds
        stats[i, 1] = iters
        stats[i, 2] = work
        if len(e) > cap[i + 1] - cap[i]:
            status[i] = OVERFLOW
            continue
        status[i] = st_
        out_n[i] = len(e)
        out_e[cap[i]:cap[i] + len(e)] = e
        out_t[cap[i]:cap[i] + len(e)] = t
        out_f[cap[i]:cap[i] + len(e)] = f
    return status, cap, out_n, out_e, out_t, out_f, stats


# ---------------------------------------------------------------------------------------------
# Python layer: sleeves in, Ring objects out

# numba's workqueue threading layer aborts the process ("Concurrent access has been detected")
# when two threads enter a parallel kernel at once (a service plan beside a topic plan); the
# parallel kernel is entered by one thread at a time. Kept under the threadsafe omp / tbb layers
# too: two kernels at once would only oversubscribe the cores. stretch_many is the project's
# only parallel=True kernel (besides _layer_probe); fcl and open3d objects are built per plan.
_PARALLEL_LOCK = threading.Lock()

# The speed-ups that keep every result (bench/bench_plan.py --reference, test_speedups.py):
# False runs the reference line search and the reference helpers in rank.py.
FAST = True


def _numba_surface_args(surface):
    return (surface.vertices, surface.edges, surface.faces, surface.face_edges,
            surface.corner_angles, surface.angle_sum, surface.fan_ptr, surface.fan_faces)


def certificate(surface, sleeve) -> float:
    """Geodesic certificate error [rad] of a stretched Sleeve (0 for an exact locally shortest loop)."""
    return float(sleeve_certificate(surface.vertices, surface.edges, surface.faces,
                                    surface.corner_angles, surface.angle_sum,
                                    sleeve.edges, sleeve.t, sleeve.faces))


def stretch(surface, sleeve, max_rounds: int = 2000):
    """Stretch one Sleeve; returns (status, Sleeve) with status CONVERGED, COLLAPSED or MAX_ROUNDS."""
    from .rings import Sleeve

    gtol = TOL["newton_gradient"] * surface.mean_edge_length
    status, se, st, sf, _, _, _ = stretch_sleeve(*_numba_surface_args(surface), sleeve.edges.astype(np.int64),
                                           sleeve.t.astype(np.float64), sleeve.faces.astype(np.int64),
                                           int(max_rounds), gtol, FAST)
    return Status(int(status)), Sleeve(se, st, sf, sleeve.isovalue)


def _stretch_batch(surface, sleeves, max_rounds: int, gtol: float):
    """One call of the parallel kernel on ``sleeves`` (the caller holds _PARALLEL_LOCK)."""
    from .rings import Sleeve

    # neighbouring rings cost alike (a limb's rings all travel far); prange hands each thread a
    # contiguous block, so deal the rings out cyclically to balance the threads
    threads = numba.get_num_threads()
    order = np.argsort(np.arange(len(sleeves)) % threads, kind="stable")
    todo = [sleeves[i] for i in order]
    lens = np.array([len(s.edges) for s in todo], dtype=np.int64)
    ptr = np.concatenate([[0], np.cumsum(lens)]).astype(np.int64)
    se = np.concatenate([s.edges for s in todo]).astype(np.int64)
    st = np.concatenate([s.t for s in todo]).astype(np.float64)
    sf = np.concatenate([s.faces for s in todo]).astype(np.int64)
    status, cap, out_n, oe, ot, of, stats = stretch_many(
        *_numba_surface_args(surface), ptr, se, st, sf, int(max_rounds), gtol, FAST)
    out: list = [None] * len(sleeves)
    for j, i in enumerate(order):
        s = sleeves[i]
        if status[j] == OVERFLOW:
            out[i] = stretch(surface, s, max_rounds)
            continue
        a = cap[j]
        b = a + out_n[j]
        out[i] = (Status(int(status[j])), Sleeve(oe[a:b].copy(), ot[a:b].copy(), of[a:b].copy(),
                                                 s.isovalue))
    return out, stats.sum(axis=0)


def coarse_to_fine(n: int) -> np.ndarray:
    """A permutation of range(n) that visits the range evenly at every prefix (bit-reversed
    order: 0, n/2, n/4, 3n/4, ...), so that rings stretched before a deadline span the object."""
    if n <= 1:
        return np.arange(n)
    bits = int(n - 1).bit_length()
    idx = np.arange(1 << bits)
    rev = np.zeros_like(idx)
    for b in range(bits):
        rev |= ((idx >> b) & 1) << (bits - 1 - b)
    return rev[rev < n]


def stretch_all(surface, sleeves, max_rounds: int = 2000, deadline: float | None = None,
                batch: int | None = None):
    """Stretch many Sleeves in parallel; returns [(status, Sleeve)] in the same order, and the
    summed (rounds, Newton iterations, Newton work).

    ``deadline`` (a ``time.monotonic()`` value) makes it anytime: the rings are stretched in
    batches of ``batch`` (default 2 per thread; doubled while the time left is more than 16
    batches of the last one's duration), in :func:`coarse_to_fine` order of their
    position in ``sleeves``; no batch starts after the deadline, nor when less time is left than
    the previous batch took (waiting for another plan's batch counts as time spent); the entries
    of rings not stretched are None."""
    if not sleeves:
        return [], np.zeros(3, dtype=np.int64)
    gtol = TOL["newton_gradient"] * surface.mean_edge_length
    if deadline is None:
        with _PARALLEL_LOCK:
            return _stretch_batch(surface, sleeves, max_rounds, gtol)
    size = max(int(batch or 2 * numba.get_num_threads()), 1)
    order = coarse_to_fine(len(sleeves))
    out: list = [None] * len(sleeves)
    work = np.zeros(3, dtype=np.int64)
    last = 0.0
    k = 0
    while k < len(order):
        left = deadline - time.monotonic()
        if left <= last or not _PARALLEL_LOCK.acquire(timeout=left):
            break
        try:
            t0 = time.monotonic()
            idx = order[k:k + size]
            res, w = _stretch_batch(surface, [sleeves[i] for i in idx], max_rounds, gtol)
            last = time.monotonic() - t0
        finally:
            _PARALLEL_LOCK.release()
        for i, r in zip(idx, res):
            out[i] = r
        work += w
        k += len(idx)
        # small batches leave threads idle behind their slowest ring: grow them while the
        # time left is many batches long, so a far deadline costs about what one call does
        if deadline - time.monotonic() > 8.0 * last * 2:
            size *= 2
    return out, work


@njit(cache=True, parallel=True)
def _layer_probe(n):
    s = 0
    for i in prange(n):
        s += i
    return s


def kernels_cached() -> bool | None:
    """Whether numba's on-disk cache holds a fresh compiled ring-stretching kernel (False: the
    next plan compiles the kernels first, tens of seconds; None: the cache cannot be read)."""
    try:
        return bool(stretch_many._cache._cache_file._load_index())
    except Exception:  # noqa: BLE001 - numba internals: report 'unknown' rather than fail
        return None


def kernel_cache_dir() -> str | None:
    """The directory numba caches the compiled kernels in (None: unknown)."""
    try:
        return str(stretch_many._cache._cache_path)
    except Exception:  # noqa: BLE001 - numba internals
        return None


def threading_layer() -> tuple[str, bool, int]:
    """numba's threading layer (started here if no parallel kernel ran yet), whether it is safe
    to enter from several threads at once, and the number of threads of the parallel kernel."""
    with _PARALLEL_LOCK:  # a parallel kernel like any other: one thread at a time
        _layer_probe(2)
    name = str(numba.threading_layer())
    return name, name in ("tbb", "omp"), int(numba.get_num_threads())


def sleeve_polyline(surface, sleeve):
    """Points of a stretched sleeve with crossings clamped at one vertex merged into a vertex point.

    Returns (points (n,3), a (n,), b (n,) with -1 for vertex points, t (n,))."""
    E = surface.edges
    e, t = sleeve.edges, sleeve.t
    if FAST and len(e):
        return _polyline_kernel(surface.vertices, E, np.asarray(e, np.int64), np.asarray(t, float))
    cv = np.where(t <= 0.0, E[e, 0], np.where(t >= 1.0, E[e, 1], -1))
    n = len(e)
    keep = np.ones(n, dtype=bool)
    prev = np.roll(cv, 1)
    keep &= ~((cv >= 0) & (cv == prev))
    if not keep.any():  # all on one vertex
        keep[0] = True
    a = np.where(cv >= 0, cv, E[e, 0])[keep]
    b = np.where(cv >= 0, -1, E[e, 1])[keep]
    tt = np.where(cv >= 0, 0.0, t)[keep]
    V = surface.vertices
    pts = np.where((b < 0)[:, None], V[a], V[a] * (1 - tt)[:, None] + V[np.maximum(b, 0)] * tt[:, None])
    return pts, a, b, tt


@njit(cache=True)
def _polyline_kernel(V, E, e, t):
    """``sleeve_polyline`` in two passes, with its arithmetic (the same points to the last bit)."""
    n = len(e)
    cv = np.empty(n, dtype=np.int64)
    for i in range(n):
        cv[i] = E[e[i], 0] if t[i] <= 0.0 else (E[e[i], 1] if t[i] >= 1.0 else -1)
    keep = np.empty(n, dtype=np.bool_)
    m = 0
    for i in range(n):
        keep[i] = not (cv[i] >= 0 and cv[i] == cv[i - 1 if i > 0 else n - 1])
        m += keep[i]
    if m == 0:  # all on one vertex
        keep[0] = True
        m = 1
    pts = np.empty((m, 3))
    a = np.empty(m, dtype=np.int64)
    b = np.empty(m, dtype=np.int64)
    tt = np.empty(m)
    j = 0
    for i in range(n):
        if not keep[i]:
            continue
        if cv[i] >= 0:
            a[j], b[j], tt[j] = cv[i], -1, 0.0
            for k in range(3):
                pts[j, k] = V[cv[i], k]
        else:
            a[j], b[j], tt[j] = E[e[i], 0], E[e[i], 1], t[i]
            for k in range(3):
                pts[j, k] = V[a[j], k] * (1 - t[i]) + V[b[j], k] * t[i]
        j += 1
    return pts, a, b, tt


def polyline_length(points: np.ndarray) -> float:
    """Length [m] of the closed polyline."""
    if FAST and len(points):
        return float(_closed_length(np.ascontiguousarray(points, dtype=np.float64)))
    return float(np.linalg.norm(np.roll(points, -1, axis=0) - points, axis=1).sum())


@njit(cache=True)
def _closed_length(P):
    """``polyline_length``'s numpy arithmetic: each segment's row norm (squares added in order),
    then numpy's pairwise sum of them (``_pairwise``)."""
    n = len(P)
    seg = np.empty(n)
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        d0, d1, d2 = P[j, 0] - P[i, 0], P[j, 1] - P[i, 1], P[j, 2] - P[i, 2]
        seg[i] = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    return 0.0 + _pairwise(seg, 0, n)


@njit(cache=True)
def _pairwise_block(a, lo, n):
    """numpy's pairwise summation of a block of at most 128 terms: eight partial sums."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - (n % 8):
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@njit(cache=True)
def _pairwise(a, lo, n):
    """numpy's pairwise summation of a[lo:lo+n] (blocks of at most 128 terms, the halves of
    larger ranges summed first, each half's length a multiple of 8), so that the sum has
    numpy's bits; the halving without recursion (an explicit stack)."""
    if n <= 128:
        return _pairwise_block(a, lo, n)
    slo = np.empty(64, dtype=np.int64)
    sn = np.empty(64, dtype=np.int64)
    state = np.zeros(64, dtype=np.int64)  # 0: new, 1: waiting for its left half, 2: its right
    left = np.empty(64)
    top = 0
    slo[0], sn[0], state[0] = lo, n, 0
    ret, have = 0.0, False
    while True:
        if have:  # a finished range's sum goes to the range it is a half of
            if top < 0:
                return ret
            if state[top] == 1:
                left[top], state[top], have = ret, 2, False
                n2 = sn[top] // 2
                n2 -= n2 % 8
                top += 1
                slo[top], sn[top], state[top] = slo[top - 1] + n2, sn[top - 1] - n2, 0
            else:
                ret = left[top] + ret
                top -= 1
            continue
        if sn[top] <= 128:
            ret, have = _pairwise_block(a, slo[top], sn[top]), True
            top -= 1
            continue
        state[top] = 1
        n2 = sn[top] // 2
        n2 -= n2 % 8
        top += 1
        slo[top], sn[top], state[top] = slo[top - 1], n2, 0
