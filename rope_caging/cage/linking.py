"""Topological cages (DESIGN §6): linking numbers of rings with a basis of H1 of the solid.

A ring on the surface is linked with the solid (no rope length lets it off) exactly when it is not
null-homologous in the complement R^3 minus the solid. By Alexander duality H1(complement) is
free and dual to H1(solid) through the linking number, so the ring is linked iff its linking
number with some loop of a (rational) basis of H1(solid) is non-zero.

The basis: the surface's homology loops (homology.homology_loops, 2g short edge loops), pushed
into the solid. Per loop edge, a point inside the edge's left face is moved along the inward face
normal by at most a fraction of the face's shortest edge and 0.4 of the free distance along that
ray (the next surface hit, found with a uniform grid over the faces): such a point is provably
inside a closed oriented manifold, and on a thin plate it never reaches the far side. Between two
edge points a point under the shared vertex (along its inward normal) is added: at a concave
crease the chord between the two face points would cut through the air. Every segment of the
pushed polygon is checked not to cross any face (a crossing halves the depths at its ends), so
the whole polygon lies in the open solid, within a small fraction of the local edge length and
thickness of its surface loop, which keeps it in that loop's class. As a global check, the matrix
lk(surface loop i, pushed loop j) must have rank g (H1(surface) = H1(solid) + H1(complement) and
linking pairs the two perfectly); a basis failing it is not used (no ring is then called linked:
the conservative answer).

Soundness of "linked" needs only the loops inside the open solid: a ring on the surface that is
null-homologous in the closed complement bounds a 2-chain there, which no loop meets, so all its
linking numbers vanish. Completeness (every linked ring is seen) needs the loops to span
H1(solid; Q), and the rank check proves it: the surface loops are a basis of H1(surface; Q)
(Z2-independent), so their images A (2g x g) span H1(complement; Q), and with the pushed loops'
classes B (2g x g) in H1(solid; Q) the check's matrix is A P B^T with P the perfect linking
pairing; its rank is rank B. Neither property relies on the push staying in its loop's class.

Linking numbers of two closed polygons are computed exactly by counting signed crossings in a
generic projection (a crossing of the ring over the loop counts its sign); a projection in which a
crossing lands within round-off of a segment end or of equal heights is replaced by another one.
Two loops whose bounding boxes are disjoint are separated by a plane, hence unlinked.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..mesh.rings import Sleeve, sleeve_from_vertex_loop
from ..mesh.surface import Surface, derived
from .homology import homology_loops


@dataclass(frozen=True)
class SolidBasis:
    """Closed polylines strictly inside the solid whose classes generate H1 of the solid (may be redundant).

    ``loops`` (m_i, 3) [m], first point not repeated. ``vertex_loops``: the surface edge loops
    (vertex ids) they were pushed from, same order; ``depth``: the smallest push depth [m];
    ``verified``: the rank check passed (an unverified basis has no loops)."""

    loops: tuple[np.ndarray, ...]
    vertex_loops: tuple[np.ndarray, ...] = ()
    depth: float = 0.0
    verified: bool = True

    @derived
    def packed(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The loops as the linking kernel reads them (see :func:`linking_numbers`)."""
        return _packed(self.loops)


@njit(cache=True)
def _seg_tri(p, q, a, b, c):
    """Parameter t in [0, 1] where segment p->q meets triangle abc, or -1. A segment lying in the
    triangle's plane within round-off counts as meeting it at t = 0 (conservative)."""
    dx, dy, dz = q[0] - p[0], q[1] - p[1], q[2] - p[2]
    e1x, e1y, e1z = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    e2x, e2y, e2z = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    hx = dy * e2z - dz * e2y
    hy = dz * e2x - dx * e2z
    hz = dx * e2y - dy * e2x
    det = e1x * hx + e1y * hy + e1z * hz
    nx = e1y * e2z - e1z * e2y
    ny = e1z * e2x - e1x * e2z
    nz = e1x * e2y - e1y * e2x
    nn = math.sqrt(nx * nx + ny * ny + nz * nz)
    dd = math.sqrt(dx * dx + dy * dy + dz * dz)
    if nn == 0.0 or dd == 0.0:
        return -1.0
    sx, sy, sz = p[0] - a[0], p[1] - a[1], p[2] - a[2]
    if abs(det) <= 1e-12 * nn * dd:
        # parallel: only a segment in the plane itself can touch the triangle
        dist = abs(sx * nx + sy * ny + sz * nz) / nn
        if dist <= 1e-9 * dd:
            return 0.0
        return -1.0
    inv = 1.0 / det
    u = (sx * hx + sy * hy + sz * hz) * inv
    if u < -1e-12 or u > 1.0 + 1e-12:
        return -1.0
    qx = sy * e1z - sz * e1y
    qy = sz * e1x - sx * e1z
    qz = sx * e1y - sy * e1x
    v = (dx * qx + dy * qy + dz * qz) * inv
    if v < -1e-12 or u + v > 1.0 + 1e-12:
        return -1.0
    t = (e2x * qx + e2y * qy + e2z * qz) * inv
    if t < 0.0 or t > 1.0:
        return -1.0
    return t


@njit(cache=True)
def _first_hit(V, F, origin, cell, dims, ptr, ids, p, q, skip):
    """Smallest t in [0, 1] where segment p->q meets a face other than ``skip``, or 2.0."""
    best = 2.0
    lo0 = min(p[0], q[0])
    lo1 = min(p[1], q[1])
    lo2 = min(p[2], q[2])
    hi0 = max(p[0], q[0])
    hi1 = max(p[1], q[1])
    hi2 = max(p[2], q[2])
    a0 = max(int((lo0 - origin[0]) / cell), 0)
    a1 = min(int((hi0 - origin[0]) / cell), dims[0] - 1)
    b0 = max(int((lo1 - origin[1]) / cell), 0)
    b1 = min(int((hi1 - origin[1]) / cell), dims[1] - 1)
    c0 = max(int((lo2 - origin[2]) / cell), 0)
    c1 = min(int((hi2 - origin[2]) / cell), dims[2] - 1)
    for a in range(a0, a1 + 1):
        for b in range(b0, b1 + 1):
            for c in range(c0, c1 + 1):
                key = (a * dims[1] + b) * dims[2] + c
                for k in range(ptr[key], ptr[key + 1]):
                    f = ids[k]
                    if f == skip:
                        continue
                    t = _seg_tri(p, q, V[F[f, 0]], V[F[f, 1]], V[F[f, 2]])
                    if t >= 0.0 and t < best:
                        best = t
    return best


@njit(cache=True)
def _push_polyline(V, F, origin, cell, dims, ptr, ids, base, direc, cap, face, rounds):
    """Depths for the closed polyline base[i] - d[i] * direc[i] to lie in the open solid.

    Points with face[i] >= 0 sit inside that face and move along its inward normal: at most
    cap[i] and 0.4 of the free distance along the ray, so each is inside. The others (under
    edges, along the inward bisector of their two faces) start as deep as their shallowest
    neighbour. Every segment must cross no face; a crossing halves the depths at both its ends.
    Crossing-free segments joined to points that are inside keep the whole polyline inside.
    Returns (points, depths, ok)."""
    k = len(base)
    d = np.empty(k)
    P = np.empty((k, 3))
    p = np.empty(3)
    q = np.empty(3)
    for i in range(k):
        d[i] = cap[i]
        if face[i] < 0:
            continue
        reach = 2.5 * cap[i]
        for j in range(3):
            p[j] = base[i, j]
            q[j] = base[i, j] - reach * direc[i, j]
        t = _first_hit(V, F, origin, cell, dims, ptr, ids, p, q, face[i])
        d[i] = min(cap[i], 0.4 * t * reach)
        if d[i] <= 0.0:
            return P, d, False
    for i in range(k):
        if face[i] < 0:
            d[i] = min(d[i], d[(i - 1) % k], d[(i + 1) % k])
    bad = np.zeros(k, dtype=np.bool_)
    # a segment found crossing-free keeps its verdict while neither end moves: only segments
    # with a halved end are tested again (the same verdicts as testing every segment each round)
    clear = np.zeros(k, dtype=np.bool_)
    moved = np.ones(k, dtype=np.bool_)
    for _ in range(rounds):
        for i in range(k):
            for j in range(3):
                P[i, j] = base[i, j] - d[i] * direc[i, j]
        nbad = 0
        for i in range(k):
            bad[i] = False
        for i in range(k):
            j = (i + 1) % k
            if clear[i] and not moved[i] and not moved[j]:
                continue
            clear[i] = _first_hit(V, F, origin, cell, dims, ptr, ids, P[i], P[j], -1) > 1.0
            if not clear[i]:
                bad[i] = True
                bad[j] = True
                nbad += 1
        if nbad == 0:
            return P, d, True
        for i in range(k):
            moved[i] = bad[i]
            if bad[i]:
                d[i] *= 0.5
    return P, d, False


@njit(cache=True)
def _left_face(F, edge_faces, e, a, b):
    """The face holding the half-edge a -> b (counter-clockwise seen from outside), -1 if
    neither of edge e's faces does."""
    for s in range(2):
        f = edge_faces[e, s]
        for c in range(3):
            if F[f, c] == a and F[f, (c + 1) % 3] == b:
                return f
    return -1


@njit(cache=True)
def _route_kernel(F, edge_faces, face_edges, loop, eid, fan_ptr):
    """``_route``'s walk: (face ids, edge ids) of the route's points, and whether it worked (a
    half-edge of the loop in neither of its edge's faces, or a fan walk that does not reach the
    outgoing face within the vertex's fan (``fan_ptr``: each vertex's fan size), does not)."""
    k = len(loop)
    cap = 0
    for i in range(k):
        v = loop[(i + 1) % k]
        cap += 2 * (fan_ptr[v + 1] - fan_ptr[v]) + 1
    face = np.empty(cap, np.int64)
    edges = np.empty(cap, np.int64)
    m = 0
    for i in range(k):
        u, v, x = loop[i], loop[(i + 1) % k], loop[(i + 2) % k]
        e_in, e_out = eid[i], eid[(i + 1) % k]
        face[m], edges[m] = -1, e_in
        m += 1
        f = _left_face(F, edge_faces, e_in, u, v)
        f_out = _left_face(F, edge_faces, e_out, v, x)
        if f < 0 or f_out < 0:
            return face[:0], edges[:0], False
        reached = False
        for _ in range(fan_ptr[v + 1] - fan_ptr[v]):
            face[m], edges[m] = f, -1
            m += 1
            if f == f_out:
                reached = True
                break
            # across the spoke we did not come in through: f is (v, w, w') counter-clockwise,
            # entered across (v, w') (the left face of u -> v is (v, y, u): entered across u)
            kv = 0
            while kv < 3 and F[f, kv] != v:
                kv += 1
            if kv == 3:
                return face[:0], edges[:0], False
            e = face_edges[f, kv]  # joins F[f, kv] = v and F[f, kv + 1] = w
            face[m], edges[m] = -1, e
            m += 1
            f = edge_faces[e, 0] if edge_faces[e, 1] == f else edge_faces[e, 1]
        if not reached:  # (on a closed manifold the fan always leads round to it)
            return face[:0], edges[:0], False
    return face[:m], edges[:m], True


def _route(surface: Surface, loop: np.ndarray):
    """Base points, inward directions, face ids (-1 for edge points) and edge ids (-1 for face
    points) of the route under the loop: per loop vertex v (entered from u, left to x), the point
    under edge uv, then the faces on the loop's left side around v from uv to vx, each followed
    by the spoke edge to the next one (a concave crease or saddle at v is walked around, not cut
    through). ValueError where the loop's edges do not lie in their faces that way."""

    F, V = surface.faces, surface.vertices
    fn, ef, fe = surface.face_normals, surface.edge_faces, surface.face_edges
    a = np.ascontiguousarray(loop, dtype=np.int64)
    eid = np.ascontiguousarray(surface.edge_ids(a, np.roll(a, -1)), dtype=np.int64)
    face_a, edge_a, ok = _route_kernel(F, ef, fe, a, eid, surface.fan_ptr)
    if not ok:
        raise ValueError("edge not in its faces")
    isf = face_a >= 0
    fi, ei = face_a[isf], edge_a[~isf]
    base = np.empty((len(face_a), 3))
    direc = np.empty((len(face_a), 3))
    base[isf] = V[F[fi]].mean(axis=1)
    direc[isf] = fn[fi]
    E = surface.edges
    base[~isf] = 0.5 * (V[E[ei, 0]] + V[E[ei, 1]])
    bis = fn[ef[ei, 0]] + fn[ef[ei, 1]]
    ln = np.linalg.norm(bis, axis=1, keepdims=True)
    direc[~isf] = np.where(ln > 1e-12, bis / np.where(ln > 1e-12, ln, 1.0), fn[ef[ei, 0]])
    return base, direc, face_a, edge_a


def flat_faces(surface: Surface) -> np.ndarray:
    """Faces (bool mask) without a normal of their own: twice the area at most 1e-8 of the
    longest edge squared. A point inside a face is inside the solid once pushed along the face
    normal; these faces have no reliable normal, so no push starts in one."""
    return surface.cached("flat_faces", _flat_faces)


def _flat_faces(surface: Surface) -> np.ndarray:
    tri = surface.vertices[surface.faces]
    longest = np.linalg.norm(tri - np.roll(tri, -1, axis=1), axis=2).max(axis=1)
    return 2.0 * surface.face_areas <= 1e-8 * longest ** 2


def push_inward(surface: Surface, loop: np.ndarray, fraction: float = 0.25
                ) -> tuple[np.ndarray, float] | None:
    """The closed edge path ``loop`` (vertex ids) pushed strictly into the solid, along the route
    of _route: face points along the inward face normal by at most ``fraction`` of the face's
    shortest edge and 0.4 of the free distance along the normal, edge points along the inward
    bisector. Returns (points (m, 3) [m], smallest depth [m]) or None if no valid push was found."""
    V, F = surface.vertices, surface.faces
    try:
        base, direc, face, edges = _route(surface, loop)
    except ValueError:
        return None
    ef = surface.edge_faces[np.maximum(edges, 0)]
    used, inv = np.unique(np.concatenate([np.maximum(face, 0), ef[:, 0], ef[:, 1]]),
                          return_inverse=True)
    if np.any(flat_faces(surface)[used]):
        return None
    tri = V[F[used]]
    fmin = np.linalg.norm(tri - np.roll(tri, -1, axis=1), axis=2).min(axis=1)
    k = len(face)
    i_face, i_a, i_b = inv[:k], inv[k:2 * k], inv[2 * k:]
    cap = np.where(face >= 0, fraction * fmin[i_face], fraction * np.minimum(fmin[i_a], fmin[i_b]))
    g = surface.face_grid
    P, d, ok = _push_polyline(V, F, g.origin, g.cell, g.dims, g.ptr, g.ids,
                              np.ascontiguousarray(base), np.ascontiguousarray(direc),
                              np.ascontiguousarray(cap), face, 14)
    if not ok:
        return None
    return P, float(d.min())


# ---------------------------------------------------------------------------------------------
# linking numbers of closed polygons


@njit(cache=True)
def _crossings(A, B):
    """Signed crossings of closed polygon A over closed polygon B seen along +z (A, B already
    rotated into the projection frame). Returns (linking number, degenerate flag).

    B's segments sorted by their smallest x: an A segment only meets B segments whose smallest x
    lies within [its smallest x - B's widest segment, its largest x] (binary search)."""
    n, m = len(A), len(B)
    bx = np.empty(m)
    for j in range(m):
        bx[j] = min(B[j, 0], B[(j + 1) % m, 0])
    order = np.argsort(bx)
    xs = bx[order]
    wide = 0.0
    for j in range(m):
        wide = max(wide, abs(B[(j + 1) % m, 0] - B[j, 0]))
    lk = 0
    for i in range(n):
        i2 = (i + 1) % n
        px, py, pz = A[i, 0], A[i, 1], A[i, 2]
        rx, ry, rz = A[i2, 0] - px, A[i2, 1] - py, A[i2, 2] - pz
        alo0, ahi0 = min(px, px + rx), max(px, px + rx)
        alo1, ahi1 = min(py, py + ry), max(py, py + ry)
        rl = math.sqrt(rx * rx + ry * ry)
        k0 = np.searchsorted(xs, alo0 - wide)
        k1 = np.searchsorted(xs, ahi0, side="right")
        for k in range(k0, k1):
            j = order[k]
            j2 = (j + 1) % m
            qx, qy, qz = B[j, 0], B[j, 1], B[j, 2]
            sx, sy, sz = B[j2, 0] - qx, B[j2, 1] - qy, B[j2, 2] - qz
            if max(qx, qx + sx) < alo0 or min(qy, qy + sy) > ahi1 or max(qy, qy + sy) < alo1:
                continue
            den = rx * sy - ry * sx
            sl = math.sqrt(sx * sx + sy * sy)
            wx, wy = qx - px, qy - py
            if abs(den) <= 1e-9 * rl * sl:
                # parallel in projection: degenerate only if they overlap on one line
                if abs(wx * ry - wy * rx) <= 1e-9 * (rl + sl) * (rl + sl) + 1e-300:
                    return 0, True
                continue
            t = (wx * sy - wy * sx) / den
            u = (wx * ry - wy * rx) / den
            if t < -1e-9 or t > 1.0 + 1e-9 or u < -1e-9 or u > 1.0 + 1e-9:
                continue
            if t < 1e-9 or t > 1.0 - 1e-9 or u < 1e-9 or u > 1.0 - 1e-9:
                return 0, True
            za = pz + t * rz
            zb = qz + u * sz
            scale = abs(rz) + abs(sz) + rl + sl
            if abs(za - zb) <= 1e-12 * scale:
                return 0, True
            if za > zb:
                lk += 1 if den > 0 else -1
    return lk, False


@njit(cache=True)
def _rotate(P, R, c):
    out = np.empty((len(P), 3))
    for i in range(len(P)):
        x, y, z = P[i, 0] - c[0], P[i, 1] - c[1], P[i, 2] - c[2]
        for k in range(3):
            out[i, k] = R[k, 0] * x + R[k, 1] * y + R[k, 2] * z
    return out


@njit(cache=True)
def _link_all(A, Bcat, ptr, blo, bhi, R):
    """Linking numbers of closed polygon A with each loop Bcat[ptr[j]:ptr[j+1]] in the projection
    frame R; a loop whose bounding box is disjoint from A's is separated by a plane (0)."""
    nb = len(ptr) - 1
    lk = np.zeros(nb, dtype=np.int64)
    bad = np.zeros(nb, dtype=np.bool_)
    lo = np.empty(3)
    hi = np.empty(3)
    for k in range(3):
        lo[k] = A[0, k]
        hi[k] = A[0, k]
    for i in range(len(A)):
        for k in range(3):
            lo[k] = min(lo[k], A[i, k])
            hi[k] = max(hi[k], A[i, k])
    c = 0.5 * (lo + hi)
    Ar = _rotate(A, R, c)
    for j in range(nb):
        apart = False
        for k in range(3):
            if hi[k] < blo[j, k] or bhi[j, k] < lo[k]:
                apart = True
        if apart:
            continue
        lk[j], bad[j] = _crossings(Ar, _rotate(Bcat[ptr[j]:ptr[j + 1]], R, c))
    return lk, bad


def _rotations() -> list[np.ndarray]:
    """Fixed, generic projection frames (deterministic)."""
    rng = np.random.default_rng(20161)
    out = []
    for _ in range(8):
        qm, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        if np.linalg.det(qm) < 0:
            qm[:, 0] = -qm[:, 0]
        out.append(np.ascontiguousarray(qm.T))
    return out


_ROTATIONS = _rotations()


def _packed(loops: tuple[np.ndarray, ...]):
    B = [np.asarray(b, dtype=np.float64).reshape(-1, 3) for b in loops]
    ptr = np.concatenate([[0], np.cumsum([len(b) for b in B])]).astype(np.int64)
    cat = np.ascontiguousarray(np.vstack(B)) if B else np.zeros((0, 3))
    lo = np.array([b.min(axis=0) for b in B]).reshape(-1, 3)
    hi = np.array([b.max(axis=0) for b in B]).reshape(-1, 3)
    return cat, ptr, lo, hi


def linking_numbers(a: np.ndarray, loops: tuple[np.ndarray, ...], packed=None) -> np.ndarray:
    """Linking numbers (int) of the closed polygon ``a`` (n, 3) with each closed polygon of
    ``loops``, all disjoint, first points not repeated. Sign: the Gauss integral's,
    (1/4pi) oint oint (r_a - r_b) . (dr_a x dr_b) / |r_a - r_b|^3."""
    a = np.ascontiguousarray(a, dtype=np.float64)
    if not loops:
        return np.zeros(0, dtype=np.int64)
    cat, ptr, lo, hi = packed if packed is not None else _packed(loops)
    if len(a) < 2:
        return np.zeros(len(ptr) - 1, dtype=np.int64)
    out = None
    todo = None
    for R in _ROTATIONS:
        lk, bad = _link_all(a, cat, ptr, lo, hi, R)
        if out is None:
            out, todo = lk, bad
        else:
            out = np.where(todo & ~bad, lk, out)
            todo = todo & bad
        if not todo.any():
            return out
    # every projection degenerate (not met in practice): the Gauss integral, summed exactly
    for j in np.flatnonzero(todo):
        out[j] = int(round(_gauss(a, cat[ptr[j]:ptr[j + 1]])))
    return out


def _gauss(a: np.ndarray, b: np.ndarray) -> float:
    """(1/4pi) times the sum of the signed solid angles of all segment pairs (the Gauss linking
    integral of two closed polygons, evaluated exactly)."""
    p1, p2 = a[:, None, :], np.roll(a, -1, axis=0)[:, None, :]
    p3, p4 = b[None, :, :], np.roll(b, -1, axis=0)[None, :, :]
    r13, r14, r23, r24 = p3 - p1, p4 - p1, p3 - p2, p4 - p2

    def unit_cross(u, v):
        c = np.cross(u, v)
        n = np.linalg.norm(c, axis=-1, keepdims=True)
        return c / np.where(n > 0, n, 1.0)

    n1, n2, n3, n4 = (unit_cross(r13, r14), unit_cross(r14, r24), unit_cross(r24, r23),
                      unit_cross(r23, r13))
    om = sum(np.arcsin(np.clip(np.sum(x * y, axis=-1), -1.0, 1.0))
             for x, y in ((n1, n2), (n2, n3), (n3, n4), (n4, n1)))
    return float(np.sum(om * np.sign(np.sum(np.cross(p4 - p3, p2 - p1) * r13, axis=-1))) / (4 * math.pi))


def linking_number(a: np.ndarray, b: np.ndarray) -> int:
    """Linking number of two disjoint closed polygons (n, 3) and (m, 3), first point not repeated."""
    b = np.asarray(b, dtype=np.float64)
    if len(b) < 2:
        return 0
    return int(linking_numbers(a, (b,))[0])


# ---------------------------------------------------------------------------------------------
# the public API


def solid_basis(surface: Surface) -> SolidBasis:
    """Loops inside the solid spanning H1(solid; Q): the pushed homology loops (genus 0: none).
    Computed once per surface. If no push passes the rank check the basis is empty and unverified
    (then no ring is called linked: the conservative answer)."""
    return surface.cached("solid_basis", _solid_basis)


def _solid_basis(surface: Surface) -> SolidBasis:
    g = surface.genus
    basis = SolidBasis((), (), 0.0, True)
    if g > 0:
        basis = SolidBasis((), (), 0.0, False)
        try:
            for fraction in (0.25, 0.08):  # a second, shallower try if the rank check fails
                cand = _pushed_basis(surface, fraction)
                if cand is not None and _rank_check(surface, cand, g):
                    basis = cand
                    break
        except ValueError:  # no tree-cotree of the expected size: not a closed oriented surface
            pass
    return basis


def _pushed_basis(surface: Surface, fraction: float) -> SolidBasis | None:
    """The greedy homology loops whose push into the solid succeeds (2g of them, or None)."""
    pushed: list[tuple[np.ndarray, np.ndarray, float]] = []

    def accept(cyc: np.ndarray) -> bool:
        p = push_inward(surface, cyc, fraction)
        if p is not None:
            pushed.append((cyc, p[0], p[1]))
        return p is not None

    # loops at vertices of flat faces cannot be pushed: keep the loops away from them
    avoid = np.zeros(surface.n_vertices, dtype=bool)
    avoid[surface.faces[flat_faces(surface)].ravel()] = True
    homology_loops(surface, accept=accept, avoid=avoid)
    if len(pushed) != 2 * surface.genus:
        return None
    return SolidBasis(tuple(p[1] for p in pushed), tuple(p[0] for p in pushed),
                      float(min(p[2] for p in pushed)), True)


def _rank_check(surface: Surface, basis: SolidBasis, g: int) -> bool:
    """lk(surface loop i, pushed loop j) has rank g: H1(surface) = H1(solid) + H1(complement)
    (Mayer-Vietoris in R^3) and linking pairs the two perfectly (Alexander duality)."""
    L = np.array([ring_linking(surface, surface.vertices[v], -surface.vertex_normals[v], basis)
                  for v in basis.vertex_loops], dtype=float)
    return int(np.linalg.matrix_rank(L)) == g


def ring_linking(surface: Surface, points: np.ndarray, normals: np.ndarray, basis: SolidBasis
                 ) -> np.ndarray:
    """Linking numbers (int, one per basis loop) of a ring on the surface, pushed outward, with the
    basis loops. ``points`` (n, 3) [m] and ``normals`` (n, 3) inward unit normals.

    Soundness needs only that the basis loops lie in the open solid: a ring on the surface that
    bounds in the closed complement bounds a 2-chain no basis loop meets, so all its numbers are
    0; a non-zero number therefore proves the ring linked. The ring on the surface and the loops
    inside are disjoint, so the unpushed ring's numbers are already defined and equal those of
    any outward push that does not reach the loops. The push used is a hundredth of the basis's
    smallest push depth (at most 1e-3 of the mean edge length): outward, away from loops that
    sit about their depth inside, and only there to keep ring and loops apart by more than
    round-off."""
    pts = np.asarray(points, dtype=np.float64)
    if not basis.loops:
        return np.zeros(0, dtype=np.int64)
    eps = min(0.01 * basis.depth, 1e-3 * surface.mean_edge_length)
    ring = pts - eps * np.asarray(normals, dtype=np.float64)
    return linking_numbers(ring, basis.loops, basis.packed)


def is_linked(linking: np.ndarray) -> bool:
    """Whether a ring is a topological cage: some linking number is non-zero."""
    return bool(np.any(np.asarray(linking) != 0))


def homology_seeds(surface: Surface, basis: SolidBasis | None = None) -> list[Sleeve]:
    """Seeds for stretch.stretch_all: g homology loops linked with the solid, one per handle.

    Of the solid basis's surface loops (shortest first), a loop is taken when its linking numbers
    with the basis (its image in H1(complement; Q)) are independent of those taken before. The
    images of a basis of H1(surface) span H1(complement), of rank g, so g loops are taken; a
    stretch is a homotopy on the surface and keeps the class, so every taken loop stretches into
    a linked ring (a collapse is impossible) and the g rings span: a ring around every handle.
    Tunnel loops (a torus's inner equator: zero linking) are never topological cages and are not
    seeded. An unverified basis (see :func:`solid_basis`) gives no seeds."""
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
    not_stretched; None: seeding is off); ``rings``: every classified ring (with ``cage``). The
    handles caged are the rank of the topological cages' linking vectors: H1 of the complement
    has rank g, and rings around different handles have independent linking numbers."""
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
