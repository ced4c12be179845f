"""A rope that has a thickness (DESIGN §6, issue 16): does a rope of radius rho fit along a ring?

Approach: each ring is checked against the rope, rather than planning on the solid dilated by rho.
Dilating means building the Minkowski sum of the mesh with a ball (a new mesh, remeshed, whose
topology changes where holes close - every later stage would have to be re-run on it, and a
dilated point-cloud reconstruction is a second approximation of the first); a check per ring costs
only distance queries near the rings that reach the cage stage, and leaves the zero-thickness rings
(what the rope engine certifies) as they are.

The check: at each ring point p with inward normal n, the rope's centre line is sought along the
outward normal, q(t) = p - t n, t = rho/4, 2 rho/4, ... up to ``MAX_PUSH`` + rho. The first q(t)
with t >= rho whose distance to the surface is at least rho (1 - ``FIT_SLACK``) is where a ball of
the rope's radius sits clear of the solid; while marching, a sample closer than rho/8 to the
surface means the normal runs into the solid (across a hole narrower than the rope) and the point
is blocked. Distances are exact point-triangle distances (a grid over the triangles near the ring).

What it gives: ``fits`` - every point has a clear ball (a 1 mm pinhole or a groove deeper than the
rope's radius + ``MAX_PUSH`` and narrower than its diameter does not); the centre-line loop q and its
length. For a geometric cage the thick rope's margin is (Steiner: a loop whose centre line keeps rho
from a convex plane section is at least that section's hull perimeter + 2 pi rho long)
escape_length + 2 pi rho - length(q); ``excess`` = length(q) - length - 2 pi rho (>= 0, clamped) is
what the rope loses by not reaching the ring's bottom (a groove narrower than the rope: its depth
times 2 pi). A linked ring that fits is kept linked: every centre-line point is at least rho from the
surface and within MAX_PUSH + rho of the ring, so it goes around the same handle (not re-checked
with the linking integral).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import routes

MAX_PUSH = 2.0  # x rho: the rope's centre line is sought this far beyond one radius off the ring
FIT_SLACK = 0.02  # relative: mesh round-off on a convex surface


@njit(cache=True)
def _tri_dist2(p, a, b, c):
    """Squared distance from point p to triangle abc (Ericson, Real-Time Collision Detection 5.1.5)."""
    ab0, ab1, ab2 = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    ac0, ac1, ac2 = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    ap0, ap1, ap2 = p[0] - a[0], p[1] - a[1], p[2] - a[2]
    d1 = ab0 * ap0 + ab1 * ap1 + ab2 * ap2
    d2 = ac0 * ap0 + ac1 * ap1 + ac2 * ap2
    if d1 <= 0.0 and d2 <= 0.0:
        return ap0 * ap0 + ap1 * ap1 + ap2 * ap2
    bp0, bp1, bp2 = p[0] - b[0], p[1] - b[1], p[2] - b[2]
    d3 = ab0 * bp0 + ab1 * bp1 + ab2 * bp2
    d4 = ac0 * bp0 + ac1 * bp1 + ac2 * bp2
    if d3 >= 0.0 and d4 <= d3:
        return bp0 * bp0 + bp1 * bp1 + bp2 * bp2
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        x0, x1, x2 = ap0 - v * ab0, ap1 - v * ab1, ap2 - v * ab2
        return x0 * x0 + x1 * x1 + x2 * x2
    cp0, cp1, cp2 = p[0] - c[0], p[1] - c[1], p[2] - c[2]
    d5 = ab0 * cp0 + ab1 * cp1 + ab2 * cp2
    d6 = ac0 * cp0 + ac1 * cp1 + ac2 * cp2
    if d6 >= 0.0 and d5 <= d6:
        return cp0 * cp0 + cp1 * cp1 + cp2 * cp2
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        x0, x1, x2 = ap0 - w * ac0, ap1 - w * ac1, ap2 - w * ac2
        return x0 * x0 + x1 * x1 + x2 * x2
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        x0 = bp0 - w * (c[0] - b[0])
        x1 = bp1 - w * (c[1] - b[1])
        x2 = bp2 - w * (c[2] - b[2])
        return x0 * x0 + x1 * x1 + x2 * x2
    denom = 1.0 / (va + vb + vc)
    v = vb * denom
    w = vc * denom
    x0, x1, x2 = ap0 - ab0 * v - ac0 * w, ap1 - ab1 * v - ac1 * w, ap2 - ab2 * v - ac2 * w
    return x0 * x0 + x1 * x1 + x2 * x2


@njit(cache=True)
def _cells(lo, cell, dims, tlo, thi, t):
    nx, ny, nz = dims[0], dims[1], dims[2]
    return (max(int((tlo[t, 0] - lo[0]) / cell), 0), min(int((thi[t, 0] - lo[0]) / cell), nx - 1),
            max(int((tlo[t, 1] - lo[1]) / cell), 0), min(int((thi[t, 1] - lo[1]) / cell), ny - 1),
            max(int((tlo[t, 2] - lo[2]) / cell), 0), min(int((thi[t, 2] - lo[2]) / cell), nz - 1))


@njit(cache=True)
def _grid(lo, cell, dims, tlo, thi):
    """CSR of triangle ids per cell of a uniform grid (triangles by their bounding boxes)."""
    ny, nz = dims[1], dims[2]
    count = np.zeros(dims[0] * ny * nz + 1, dtype=np.int64)
    for t in range(len(tlo)):
        i0, i1, j0, j1, k0, k1 = _cells(lo, cell, dims, tlo, thi, t)
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                for k in range(k0, k1 + 1):
                    count[(i * ny + j) * nz + k + 1] += 1
    for c in range(len(count) - 1):
        count[c + 1] += count[c]
    ids = np.empty(count[-1], dtype=np.int64)
    fill = count.copy()
    for t in range(len(tlo)):
        i0, i1, j0, j1, k0, k1 = _cells(lo, cell, dims, tlo, thi, t)
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                for k in range(k0, k1 + 1):
                    c = (i * ny + j) * nz + k
                    ids[fill[c]] = t
                    fill[c] += 1
    return count, ids


@njit(cache=True)
def _march(P, N, V, F, lo, cell, dims, ptr, ids, rho, step, n_steps, slack):
    """Per ring point: the push t at which a ball of radius rho first fits (or -1 if blocked or
    none within n_steps)."""
    nx, ny, nz = dims[0], dims[1], dims[2]
    out = np.full(len(P), -1.0)
    q = np.empty(3)
    first = int(round(rho / step))
    for i in range(len(P)):
        for s in range(0, n_steps + 1):
            # one radius off first: a clear ball there also clears the segment to the surface
            # (it lies inside the ball), so the march below it is only for the points that fail
            if s == first:
                continue
            t = (first if s == 0 else s) * step
            for d in range(3):
                q[d] = P[i, d] - t * N[i, d]
            r = rho
            best = r * r
            i0 = max(int((q[0] - r - lo[0]) / cell), 0)
            j0 = max(int((q[1] - r - lo[1]) / cell), 0)
            k0 = max(int((q[2] - r - lo[2]) / cell), 0)
            i1 = min(int((q[0] + r - lo[0]) / cell), nx - 1)
            j1 = min(int((q[1] + r - lo[1]) / cell), ny - 1)
            k1 = min(int((q[2] + r - lo[2]) / cell), nz - 1)
            for a in range(i0, i1 + 1):
                for b in range(j0, j1 + 1):
                    for c in range(k0, k1 + 1):
                        cc = (a * ny + b) * nz + c
                        for p in range(ptr[cc], ptr[cc + 1]):
                            f = ids[p]
                            d2 = _tri_dist2(q, V[F[f, 0]], V[F[f, 1]], V[F[f, 2]])
                            if d2 < best:
                                best = d2
            dist = math.sqrt(best)
            if s == 0:
                if dist >= rho * (1.0 - slack):
                    out[i] = t
                    break
                continue
            if dist < 0.5 * step:  # the normal runs into the solid: blocked
                break
            if t >= rho * (1.0 - 1e-9) and dist >= rho * (1.0 - slack):
                out[i] = t
                break
    return out


@njit(cache=True)
def _overlaps(tlo, thi, lo, hi):
    """Per box [tlo, thi]: whether it meets the box [lo, hi] (np.all((thi >= lo) & (tlo <= hi),
    axis=1) in one pass)."""
    out = np.empty(len(tlo), dtype=np.bool_)
    for t in range(len(tlo)):
        out[t] = (thi[t, 0] >= lo[0] and thi[t, 1] >= lo[1] and thi[t, 2] >= lo[2]
                  and tlo[t, 0] <= hi[0] and tlo[t, 1] <= hi[1] and tlo[t, 2] <= hi[2])
    return out


@njit(cache=True)
def _boxes_kernel(V, F):
    lo = np.empty((len(F), 3))
    hi = np.empty((len(F), 3))
    for t in range(len(F)):
        for k in range(3):
            a, b, c = V[F[t, 0], k], V[F[t, 1], k], V[F[t, 2], k]
            lo[t, k] = min(a, b, c)
            hi[t, k] = max(a, b, c)
    return lo, hi


def triangle_boxes(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per triangle its bounding box (lower, upper corners), for ``rope_fit``'s ``boxes``."""
    if routes.FAST:  # one pass, without the (n, 3, 3) corners
        return _boxes_kernel(np.ascontiguousarray(vertices, float), np.ascontiguousarray(faces, np.int64))
    T = vertices[faces]
    return T.min(axis=1), T.max(axis=1)


def rope_fit(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, normals: np.ndarray,
             rho: float, boxes: tuple[np.ndarray, np.ndarray] | None = None
             ) -> tuple[bool, np.ndarray, np.ndarray]:
    """(fits, centre line (n, 3), push per point [m], -1 where blocked) of a rope of radius rho
    [m] laid along the ring ``points`` with inward unit ``normals`` (module docstring); ``boxes``
    from ``triangle_boxes`` when several rings are checked on one mesh."""
    P = np.ascontiguousarray(points, float)
    N = np.ascontiguousarray(normals, float)
    reach = (MAX_PUSH + 1.0) * rho + rho
    lo, hi = P.min(axis=0) - reach, P.max(axis=0) + reach
    tlo, thi = boxes if boxes is not None else triangle_boxes(vertices, faces)
    near = _overlaps(tlo, thi, lo, hi)
    F = np.ascontiguousarray(faces[near], dtype=np.int64)
    tlo, thi = np.ascontiguousarray(tlo[near]), np.ascontiguousarray(thi[near])
    cell = max(rho, float(np.median(thi - tlo)) if len(F) else rho)
    dims = np.maximum(np.ceil((hi - lo) / cell).astype(np.int64), 1)
    if dims.prod() > 4_000_000:  # a huge ring with a thin rope: coarser cells
        cell *= float((dims.prod() / 4_000_000) ** (1 / 3))
        dims = np.maximum(np.ceil((hi - lo) / cell).astype(np.int64), 1)
    ptr, ids = _grid(lo, cell, dims, tlo, thi)
    step = 0.25 * rho
    n_steps = int(math.ceil((MAX_PUSH + 1.0) / 0.25))
    push = _march(P, N, np.ascontiguousarray(vertices, float), F, lo, cell, dims, ptr, ids,
                  rho, step, n_steps, FIT_SLACK)
    fits = bool(np.all(push > 0))
    q = P - np.where(push > 0, push, rho)[:, None] * N
    return fits, q, push
