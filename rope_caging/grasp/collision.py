"""Collision checking of hand configurations against the prepared mesh (lengths in metres).

Two tests, because FCL meshes are surfaces only:

- surface: python-fcl, the mesh's BVH (built once) against the palm box and the finger capsules;
  ``MeshCollider.restrict`` replaces it, for queries inside given boxes (the candidates' hands
  and approaches, grown), by a BVH of only the faces meeting those boxes: the same answers
  (a distance is taken from it only when the nearest face is nearer than the box's edge), at a
  fraction of the build cost on a large mesh;
- approach: the swept volume of the open hand (``gripper.swept_open_hand``: a lengthened palm
  box and one capsule per straight finger, exact for the straight-line approach) against the
  BVH (``check_sweeps``); no containment test is needed there, because the swept volume is
  connected to the palm, which the grasp check already found outside the solid;
- clearance: fcl distances from the closed hand and from the swept open hand to the mesh
  (``clearances``), for the grasps' margins;
- containment: whether query points (palm centre and corners, points along each finger) lie inside
  the closed mesh, by ray parity. A configuration that does not touch the surface is either wholly
  outside or wholly inside the solid (the hand is one connected body), so the containment test
  catches a hand that sits entirely inside the object.

Containment casts axis-aligned rays in a few fixed, generic rotated frames (so rays through the
symmetric points of test meshes do not graze edges); the triangles whose projected boxes hold a
point give its candidates (one compiled scan for a few hundred points, a uniform grid over the
projections, built once, beyond that), and points whose ray passes within round-off of an edge are
re-cast in the next frame. Vectorised over all query points.
"""
from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Any

import fcl
import numpy as np
from numba import njit
from scipy.spatial.transform import Rotation

from ..model.errors import MeshError
from .gripper import GripperGeometry, GripperShapes, Hands, Sweep, z_to

# generic fixed frames for the containment rays (rotation vectors, radians)
_RAY_FRAMES = ((0.5237, -0.3113, 0.9761), (-1.1719, 0.7151, 0.2417), (0.3391, 1.3013, -0.6803))
_BARY_TOL = 1e-9  # barycentric round-off band treated as "on an edge": re-cast
FAR_PAD = 1e-4
"""[m] ``MeshCollider.farther_than``'s margin: far beyond fcl's distance tolerances, so that a
box it finds farther than d has an fcl distance above d too."""


@dataclass
class _RayGrid:
    """Triangles projected along the x axis of one rotated frame, bucketed in a (u, v) grid."""

    rot: np.ndarray  # (3, 3) rows: world -> frame
    tri_x: np.ndarray  # (F, 3) x coordinate of each triangle corner in the frame
    tri_uv: np.ndarray  # (F, 3, 2)
    area2: np.ndarray  # (F,) twice the signed projected area
    lo: np.ndarray  # (2,) grid origin
    cell: np.ndarray  # (2,) cell size
    shape: tuple[int, int]
    ptr: np.ndarray  # (cells + 1,) CSR offsets into tri
    tri: np.ndarray  # triangle indices per cell


def _frame_triangles(vertices: np.ndarray, faces: np.ndarray, rotvec: tuple[float, float, float]
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The triangles in the ray frame of rotation vector ``rotvec``: (its rotation, the corners
    (F, 3, 3) in the frame, their (u, v) = the last two coordinates (F, 3, 2), twice the
    projected triangles' signed areas (F,))."""
    rot = Rotation.from_rotvec(rotvec).as_matrix()
    t = (vertices @ rot.T)[faces]
    uv = t[:, :, 1:]
    e1, e2 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
    return rot, t, uv, e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]


def _build_grid(vertices: np.ndarray, faces: np.ndarray, rotvec: tuple[float, float, float]
                ) -> _RayGrid:
    """The ray grid of the mesh's triangles in the frame of rotation vector ``rotvec``."""
    rot, t, uv, area2 = _frame_triangles(vertices, faces, rotvec)
    keep = np.flatnonzero(area2 != 0.0)  # edge-on triangles: neighbours decide (and flag) the ray
    if len(faces):
        lo, hi = uv.reshape(-1, 2).min(axis=0), uv.reshape(-1, 2).max(axis=0)
    else:
        lo, hi = np.zeros(2), np.ones(2)
    hi = hi + 1e-9 * np.maximum(hi - lo, 1e-12)  # a point on the far side falls in the last cell
    n = max(1, int(np.sqrt(max(len(keep), 1) / 2.0)))
    shape = (min(n, 1024), min(n, 1024))
    cell = np.maximum((hi - lo) / np.array(shape), 1e-12)
    tri, cells = _raster(uv[keep], lo, cell, shape)
    order = np.argsort(cells, kind="stable")
    ptr = np.concatenate([[0], np.cumsum(np.bincount(cells, minlength=shape[0] * shape[1]))])
    return _RayGrid(rot=rot, tri_x=t[:, :, 0], tri_uv=uv, area2=area2, lo=lo, cell=cell,
                    shape=shape, ptr=ptr, tri=keep[tri[order]])


def _raster(uv: np.ndarray, lo: np.ndarray, cell: np.ndarray, shape: tuple[int, int]
            ) -> tuple[np.ndarray, np.ndarray]:
    """(triangle, cell) pairs for the grid cells each 2-D triangle (F, 3, 2) overlaps.

    Strip by strip along u: the triangle's v range inside a strip comes from its corners in the
    strip and its edges' crossings of the strip's sides (slightly widened: conservative)."""
    top = np.array(shape) - 1
    i0 = np.clip(np.floor((uv[:, :, 0].min(axis=1) - lo[0]) / cell[0]).astype(np.int64), 0, top[0])
    i1 = np.clip(np.floor((uv[:, :, 0].max(axis=1) - lo[0]) / cell[0]).astype(np.int64), 0, top[0])
    ns = i1 - i0 + 1
    k = np.repeat(np.arange(len(uv)), ns)
    strip = i0[k] + np.arange(ns.sum()) - np.repeat(np.cumsum(ns) - ns, ns)
    eps = 1e-9 * cell[0]
    ua = lo[0] + strip * cell[0] - eps
    ub = lo[0] + (strip + 1) * cell[0] + eps
    t = uv[k]  # (P, 3, 2)
    u, v = t[:, :, 0], t[:, :, 1]
    vmin = np.full(len(k), np.inf)
    vmax = np.full(len(k), -np.inf)
    inside = (u >= ua[:, None]) & (u <= ub[:, None])
    vmin = np.minimum(vmin, np.where(inside, v, np.inf).min(axis=1))
    vmax = np.maximum(vmax, np.where(inside, v, -np.inf).max(axis=1))
    for a, b in ((0, 1), (1, 2), (2, 0)):
        du = u[:, b] - u[:, a]
        for c in (ua, ub):
            cross = ((u[:, a] - c) * (u[:, b] - c) <= 0.0) & (du != 0.0)
            s = np.clip((c - u[:, a]) / np.where(du != 0.0, du, 1.0), 0.0, 1.0)
            vc = v[:, a] + s * (v[:, b] - v[:, a])
            vmin = np.where(cross, np.minimum(vmin, vc), vmin)
            vmax = np.where(cross, np.maximum(vmax, vc), vmax)
    ok = vmin <= vmax
    k, strip, vmin, vmax = k[ok], strip[ok], vmin[ok], vmax[ok]
    veps = 1e-9 * cell[1]
    j0 = np.clip(np.floor((vmin - veps - lo[1]) / cell[1]).astype(np.int64), 0, top[1])
    j1 = np.clip(np.floor((vmax + veps - lo[1]) / cell[1]).astype(np.int64), 0, top[1])
    nj = j1 - j0 + 1
    r = np.repeat(np.arange(len(k)), nj)
    j = j0[r] + np.arange(nj.sum()) - np.repeat(np.cumsum(nj) - nj, nj)
    return k[r], strip[r] * shape[1] + j


def _cast(grid: _RayGrid, points: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Ray parity along +x of the grid's frame: (inside (m,) bool, ambiguous (m,) bool).

    A point within ``tol`` of the surface along its ray counts as inside."""
    p = points @ grid.rot.T
    m = len(p)
    ij = np.floor((p[:, 1:] - grid.lo) / grid.cell).astype(np.int64)
    ok = np.all((ij >= 0) & (ij < np.array(grid.shape)), axis=1)
    cell = np.where(ok, ij[:, 0] * grid.shape[1] + ij[:, 1], 0)
    start, stop = grid.ptr[cell], grid.ptr[cell + 1]
    cnt = np.where(ok, stop - start, 0)
    q = np.repeat(np.arange(m), cnt)
    idx = np.repeat(start - (np.cumsum(cnt) - cnt), cnt) + np.arange(cnt.sum())
    return _parity(p, q, grid.tri[idx], grid.tri_uv, grid.area2, grid.tri_x, tol)


def _parity(p: np.ndarray, q: np.ndarray, t: np.ndarray, tri_uv: np.ndarray, area2: np.ndarray,
            tri_x: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """``_cast``'s verdicts from the (point q, triangle t) pairs to test, the points ``p`` in the
    frame: every pair whose triangle's projection may cover its point must be among them."""
    m = len(p)
    uv, a2 = tri_uv[t], area2[t]
    pu = p[q, 1:]

    def edge(i: int, j: int) -> np.ndarray:
        a, b = uv[:, i], uv[:, j]
        return ((b[:, 0] - a[:, 0]) * (pu[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (pu[:, 0] - a[:, 0])) / a2

    lam = np.stack([edge(1, 2), edge(2, 0), edge(0, 1)], axis=1)  # barycentric of corners 0, 1, 2
    lmin = lam.min(axis=1)
    covered = lmin > _BARY_TOL
    edgy = (lmin >= -_BARY_TOL) & ~covered
    xh = np.einsum("ij,ij->i", lam, tri_x[t])
    px = p[q, 0]
    on_surface = (covered | edgy) & (np.abs(xh - px) <= tol)
    hit = covered & (xh > px + tol)
    ambiguous = edgy & (xh > px - tol)
    inside = (np.bincount(q[hit], minlength=m) % 2).astype(bool)
    inside |= np.bincount(q[on_surface], minlength=m).astype(bool)
    amb = np.bincount(q[ambiguous & ~on_surface], minlength=m).astype(bool)
    return inside, amb & ~np.bincount(q[on_surface], minlength=m).astype(bool)


class MeshCollider:
    """The prepared mesh as an fcl BVH plus a containment index; built once, queried many times."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        v = np.ascontiguousarray(vertices, dtype=np.float64)
        f = np.ascontiguousarray(faces, dtype=np.int64)
        if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
            raise MeshError("collision mesh needs (V, 3) vertices and (F, 3) faces")
        if f.min() < 0 or f.max() >= len(v):
            raise MeshError("collision mesh faces index missing vertices")
        self.vertices, self.faces = v, f
        self._object: fcl.CollisionObject | None = None  # the whole mesh's BVH, built on demand
        self._local: fcl.CollisionObject | None = None  # BVH of the faces meeting the regions
        self._local_faces = np.zeros(0, dtype=np.int64)  # those faces (the BVH is built on use)
        self._regions: np.ndarray | None = None  # (K, 2, 3) lo, hi of each region box
        self._bounds: tuple[np.ndarray, np.ndarray] | None = None  # per-face boxes
        self._request = fcl.CollisionRequest(num_max_contacts=1, enable_contact=False)
        self._dist_request = fcl.DistanceRequest(enable_nearest_points=False)
        self._tol = 1e-9 * float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
        self._grids: list[_RayGrid] = []
        # per ray frame: its rotation, the triangles' (u, v) corners, twice their areas, their
        # x coordinates and widened boxes (contains without a grid); the points cast so far
        self._frames: list[tuple[np.ndarray, ...]] = []
        self._cast_directly = [0] * len(_RAY_FRAMES)  # against those boxes, per frame

    @property
    def object(self) -> fcl.CollisionObject:
        """The whole mesh as an fcl object (its BVH is built on first use)."""
        if self._object is None:
            self._object = _bvh_object(self.vertices, self.faces)
        return self._object

    def restrict(self, lo: np.ndarray, hi: np.ndarray) -> int:
        """Answer queries that lie in one of the boxes [lo_k, hi_k] (K, 3) each [m] from a BVH
        of only the faces meeting those boxes: a face outside every box can neither touch such
        a query nor be its nearest face when the nearest face is nearer than the box's edge (the
        queries check that, and fall back to the whole mesh otherwise). Skipped when the boxes
        meet most of the mesh. The local BVH is built when a query first needs it. Returns the
        number of faces in it (0: not restricted)."""
        lo, hi = np.asarray(lo, float).reshape(-1, 3), np.asarray(hi, float).reshape(-1, 3)
        if len(lo) == 0:
            return 0
        flo, fhi = self.face_bounds()
        sel = np.flatnonzero(_meeting_kernel(flo, fhi, lo, hi))
        if 5 * len(sel) > 3 * len(self.faces):
            return 0  # most of the mesh: the whole BVH costs about the same
        self._regions = np.stack([lo, hi], axis=1)
        self._local, self._local_faces = None, sel  # its BVH: on the first query that needs it
        return len(sel)

    def _local_bvh(self) -> fcl.CollisionObject:
        """The BVH of the faces meeting the regions (``restrict``), built on first use."""
        if self._local is None:
            self._local = _bvh_object(self.vertices, self.faces[self._local_faces])
        return self._local

    def face_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(F, 3) lower and upper corners of each face's box [m] (computed once)."""
        if self._bounds is None:
            tri = self.vertices[self.faces]
            self._bounds = (tri.min(axis=1), tri.max(axis=1))
        return self._bounds

    def _within(self, box: tuple[np.ndarray, np.ndarray] | None, grow: float = 0.0) -> bool:
        """Whether the query box, grown by ``grow`` [m], lies in one of the regions."""
        if self._regions is None or box is None:
            return False
        lo, hi = np.asarray(box[0], float) - grow, np.asarray(box[1], float) + grow
        r = self._regions
        return bool(np.any(np.all((r[:, 0] <= lo) & (r[:, 1] >= hi), axis=1)))

    def distance(self, obj: fcl.CollisionObject,
                 box: tuple[np.ndarray, np.ndarray] | None = None) -> float:
        """Distance [m] between one fcl object and the mesh surface (0 if they touch).
        ``box`` (lo, hi): a world box containing the object, to allow the local BVH."""
        if self._within(box):
            if not len(self._local_faces):
                d = np.inf  # no face meets the regions
            else:
                d = max(float(fcl.distance(obj, self._local_bvh(), self._dist_request,
                                           fcl.DistanceResult())), 0.0)
            if self._within(box, d):  # every face nearer than d meets the box grown by d
                return d
            if np.isfinite(d):
                # d is the distance to some faces, so the nearest face is no farther: it meets
                # the query box grown by d, and a BVH of the faces there answers exactly
                sel = self.faces_meeting(np.asarray(box[0], float) - d, np.asarray(box[1], float) + d)
                if 5 * len(sel) <= 3 * len(self.faces) and len(sel):
                    near = _bvh_object(self.vertices, self.faces[sel])
                    return max(float(fcl.distance(obj, near, self._dist_request,
                                                  fcl.DistanceResult())), 0.0)
        d = fcl.distance(obj, self.object, self._dist_request, fcl.DistanceResult())
        return max(float(d), 0.0)

    def farther_than(self, centre: np.ndarray, R: np.ndarray, half: np.ndarray, d: float) -> bool:
        """Whether every face is provably more than ``d`` + ``FAR_PAD`` [m] from the oriented box
        (``centre``, rotation ``R`` whose columns are its axes, half-extents ``half``), so that
        fcl's distance to it exceeds ``d`` (False where these bounds cannot show it): faces whose
        boxes miss the box's world box grown by that much, and for the others the gap between
        the box and the face's box in the box's own frame (``_farther_kernel``)."""
        if not math.isfinite(d):
            return False
        centre, R, half = _box_arrays(centre, R, half)
        flo, fhi = self.face_bounds()
        return bool(_farther_kernel(self.vertices, self.faces, flo, fhi, centre, R, half,
                                    np.abs(R) @ half + (d + FAR_PAD), (d + FAR_PAD) ** 2))

    def holds_a_vertex(self, centre: np.ndarray, R: np.ndarray, half: np.ndarray) -> bool:
        """Whether some vertex of the mesh lies inside the oriented box (``centre``, rotation
        ``R`` whose columns are its axes, half-extents ``half``) shrunk by ``FAR_PAD`` [m] on
        every side: then the box and the surface overlap, as fcl finds (``_inside_kernel``)."""
        centre, R, half = _box_arrays(centre, R, half)
        inner = half - FAR_PAD
        if np.any(inner <= 0.0):
            return False
        return bool(_inside_kernel(self.vertices, centre, R, inner, np.abs(R) @ inner))

    def boxes_decided(self, centres: np.ndarray, Rs: np.ndarray, half: np.ndarray
                      ) -> np.ndarray:
        """(n,) int8 verdicts of n oriented boxes (``centres`` (n, 3), rotations ``Rs``
        (n, 3, 3) whose columns are their axes, one ``half`` (3,) for all): 0 where
        ``farther_than(box, 0)`` (clear of the surface), 1 where ``holds_a_vertex(box)``
        (touching it), -1 where neither decides (fcl must: ``collides_near``). The same scans
        as those two, in one compiled call (``_decide_kernel``)."""
        C = np.ascontiguousarray(np.asarray(centres, np.float64).reshape(-1, 3))
        Rs = np.ascontiguousarray(np.asarray(Rs, np.float64).reshape(-1, 3, 3))
        half = np.ascontiguousarray(half, dtype=np.float64)
        flo, fhi = self.face_bounds()
        inner = half - FAR_PAD
        return _decide_kernel(self.vertices, self.faces, flo, fhi, C, Rs, half, FAR_PAD,
                              inner, bool(np.all(inner > 0.0)))

    def box_distance(self, obj: fcl.CollisionObject, centre: np.ndarray, R: np.ndarray,
                     half: np.ndarray) -> float:
        """``distance`` [m] for an fcl box ``obj`` that is the oriented box (``centre``,
        rotation ``R`` whose columns are its axes, half-extents ``half``): fcl's distance to a
        BVH of only the faces that may be its nearest (``_nearest_kernel``: those whose box in
        the box's frame is no farther than some face's corner), so that the nearest face, and
        the distance fcl finds to it, are the whole mesh's."""
        centre, R, half = _box_arrays(centre, R, half)
        flo, fhi = self.face_bounds()
        near = _nearest_kernel(self.vertices, self.faces, flo, fhi, centre, R, half,
                               np.abs(R) @ half, FAR_PAD)
        if len(near) == 0:  # only with non-finite coordinates: fcl on the whole mesh decides
            return self.distance(obj)
        return max(float(fcl.distance(obj, _bvh_object(self.vertices, self.faces[near]),
                                      self._dist_request, fcl.DistanceResult())), 0.0)

    def faces_meeting(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Indices of the faces whose boxes meet the box [lo, hi] (closed boxes)."""
        flo, fhi = self.face_bounds()
        return np.flatnonzero(_meeting_kernel(flo, fhi, np.asarray(lo, float).reshape(1, 3),
                                              np.asarray(hi, float).reshape(1, 3)))

    def collides(self, obj: fcl.CollisionObject,
                 box: tuple[np.ndarray, np.ndarray] | None = None) -> bool:
        """Whether one fcl object touches the mesh surface. ``box`` (lo, hi): a world box
        containing the object, to allow the local BVH."""
        if self._within(box):
            return bool(len(self._local_faces)) and fcl.collide(
                obj, self._local_bvh(), self._request, fcl.CollisionResult()) > 0
        return fcl.collide(obj, self.object, self._request, fcl.CollisionResult()) > 0

    def collides_near(self, obj: fcl.CollisionObject, centre: np.ndarray, R: np.ndarray,
                      half: np.ndarray) -> bool:
        """``collides`` for an fcl box ``obj`` that is the oriented box (``centre``, rotation
        ``R`` whose columns are its axes, half-extents ``half``): fcl against a BVH of only the
        faces whose box in the box's frame comes within ``FAR_PAD`` of it (``_near_kernel``).
        fcl's verdict is whether some face touches the box, and every other face is provably
        farther than that, so the verdict is the whole mesh's. For the few queries no cheaper
        bound decides (``_collides`` of grasps.py): a BVH of the faces the box grazes, not of
        its world box (about a thousand of a 6k-face cup's faces for a tilted palm)."""
        centre, R, half = _box_arrays(centre, R, half)
        flo, fhi = self.face_bounds()
        sel = _near_kernel(self.vertices, self.faces, flo, fhi, centre, R, half,
                           np.abs(R) @ half + FAR_PAD, FAR_PAD ** 2)
        return bool(len(sel)) and fcl.collide(obj, _bvh_object(self.vertices, self.faces[sel]),
                                              self._request, fcl.CollisionResult()) > 0

    def contains(self, points: np.ndarray, local: bool = True) -> np.ndarray:
        """(m,) bool: points inside the closed mesh (points on the surface count as inside).

        ``local``: while the points cast so far number at most ``DIRECT_POINTS`` per frame,
        each point's ray is tested against the triangles whose projected box (widened far beyond
        the barycentric round-off band) holds it (``_pairs_kernel``: the boxes sorted by where
        they start), instead of building the whole mesh's grid. Only such triangles can cross its ray, so the answer is the same as
        with the grid (``local=False``), at a fraction of the cost for the few points of one
        ring's hands."""
        pts = np.asarray(points, float).reshape(-1, 3)
        inside = np.zeros(len(pts), bool)
        todo = np.arange(len(pts))
        for i, rv in enumerate(_RAY_FRAMES):
            if len(todo) == 0:
                break
            if local and i >= len(self._grids) and self._cast_directly[i] + len(todo) <= DIRECT_POINTS:
                self._cast_directly[i] += len(todo)
                ins, amb = self._cast_pairs(i, pts[todo])
            else:
                if i == len(self._grids):
                    self._grids.append(_build_grid(self.vertices, self.faces, rv))
                ins, amb = _cast(self._grids[i], pts[todo], self._tol)
            inside[todo] = ins
            todo = todo[amb]
        inside[todo] = True  # still ambiguous after every frame: on an edge, count as touching
        return inside

    def _cast_pairs(self, i: int, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``_cast`` in frame i without a grid: the (point, triangle) pairs from the triangles'
        projected boxes, each widened by 1e-6 of its size and 1e3 x the surface tolerance."""
        while len(self._frames) <= i:
            rot, t, uv, area2 = _frame_triangles(self.vertices, self.faces,
                                                 _RAY_FRAMES[len(self._frames)])
            tlo, thi = uv.min(axis=1), uv.max(axis=1)
            pad = 1e-6 * (thi - tlo).max(axis=1) + 1e3 * self._tol
            lo, hi = tlo - pad[:, None], thi + pad[:, None]
            # the boxes in classes of widths within a factor 2 (in u), each class by the boxes'
            # u start: a point's candidates are the boxes of each class starting within that
            # class's widest width before it
            width = hi[:, 0] - lo[:, 0]
            cls = np.floor(np.log2(np.maximum(width, 1e-300) / max(float(width.min()), 1e-300)))
            cls = np.minimum(cls, 60).astype(np.int64)
            order = np.lexsort((lo[:, 0], cls))
            ptr = np.searchsorted(cls[order], np.arange(int(cls.max()) + 2))
            cuts = np.array([width[order[a:b]].max() if b > a else 0.0
                             for a, b in zip(ptr[:-1], ptr[1:])])
            self._frames.append((rot, uv, area2, t[:, :, 0].copy(), order,
                                 np.ascontiguousarray(lo[order]), np.ascontiguousarray(hi[order]),
                                 np.ascontiguousarray(area2[order]), ptr, cuts))
        rot, uv, area2, tri_x, order, lo, hi, a2, ptr, cuts = self._frames[i]
        p = pts @ rot.T
        q, t = _pairs_kernel(np.ascontiguousarray(p[:, 1:]), lo, hi, a2, ptr, cuts)
        return _parity(p, q, order[t], uv, area2, tri_x, self._tol)


DIRECT_POINTS = 20000
"""Points per ray frame that ``MeshCollider.contains`` casts against the triangles' boxes
directly before it builds the mesh's grid (which is about as costly as casting these)."""


@njit(cache=True)
def _pairs_kernel(pu, lo, hi, area2, ptr, cuts):
    """(point, box) pairs where the point pu[q] (2-D) lies in the box [lo[t], hi[t]] of a
    triangle that is not edge-on (area2 != 0). The boxes come in classes ptr[c]:ptr[c + 1],
    each sorted by its u start and no wider than cuts[c] in u: only those starting within
    cuts[c] before the point can hold it."""
    m = pu.shape[0]
    qs = np.empty(16 * m + 16, dtype=np.int64)
    ts = np.empty(16 * m + 16, dtype=np.int64)
    k = 0
    for q in range(m):
        u, v = pu[q, 0], pu[q, 1]
        for c in range(ptr.shape[0] - 1):
            a0, b0 = ptr[c], ptr[c + 1]
            if a0 == b0:
                continue
            a = a0 + np.searchsorted(lo[a0:b0, 0], u - cuts[c], side="left")
            b = a0 + np.searchsorted(lo[a0:b0, 0], u, side="right")
            for t in range(a, b):
                if area2[t] != 0.0 and u <= hi[t, 0] and lo[t, 1] <= v <= hi[t, 1]:
                    if k == qs.shape[0]:
                        qs = np.concatenate((qs, np.empty_like(qs)))
                        ts = np.concatenate((ts, np.empty_like(ts)))
                    qs[k], ts[k] = q, t
                    k += 1
    return qs[:k], ts[:k]


@njit(cache=True)
def _meeting_kernel(flo, fhi, lo, hi):
    """(F,) whether face f's box [flo[f], fhi[f]] meets one of the boxes [lo[k], hi[k]] (K, 3)
    (closed boxes; the boxes' union box first)."""
    ulo = np.empty(3)
    uhi = np.empty(3)
    for a in range(3):
        ulo[a] = lo[:, a].min()
        uhi[a] = hi[:, a].max()
    out = np.zeros(flo.shape[0], dtype=np.bool_)
    for f in range(flo.shape[0]):
        if not (flo[f, 0] <= uhi[0] and fhi[f, 0] >= ulo[0] and flo[f, 1] <= uhi[1]
                and fhi[f, 1] >= ulo[1] and flo[f, 2] <= uhi[2] and fhi[f, 2] >= ulo[2]):
            continue  # (as numpy's comparisons: a NaN meets nothing)
        for k in range(lo.shape[0]):
            if (flo[f, 0] <= hi[k, 0] and fhi[f, 0] >= lo[k, 0] and flo[f, 1] <= hi[k, 1]
                    and fhi[f, 1] >= lo[k, 1] and flo[f, 2] <= hi[k, 2] and fhi[f, 2] >= lo[k, 2]):
                out[f] = True
                break
    return out


@njit(cache=True)
def _in_box(V, w, centre, R, a):
    """Vertex w's coordinate along axis a of the frame (``centre``, ``R``: columns are axes)."""
    return ((V[w, 0] - centre[0]) * R[0, a] + (V[w, 1] - centre[1]) * R[1, a]
            + (V[w, 2] - centre[2]) * R[2, a])


@njit(cache=True)
def _meets(flo, fhi, f, centre, grow):
    """Whether face f's world box meets the box ``centre`` +- ``grow``."""
    for a in range(3):
        if flo[f, a] > centre[a] + grow[a] or fhi[f, a] < centre[a] - grow[a]:
            return False
    return True


@njit(cache=True)
def _face_gap2(V, F, f, centre, R, half):
    """Squared distance from the box [-half, half] in the frame (``centre``, ``R``) to face f's
    box in that frame: a lower bound on the box's distance to the face."""
    g2 = 0.0
    for a in range(3):
        lo, hi = np.inf, -np.inf
        for c in range(3):
            x = _in_box(V, F[f, c], centre, R, a)
            lo = min(lo, x)
            hi = max(hi, x)
        gap = max(lo - half[a], -half[a] - hi, 0.0)
        g2 += gap * gap
    return g2


@njit(cache=True)
def _corner_gap2(V, F, f, centre, R, half):
    """Squared distance from the box [-half, half] in the frame (``centre``, ``R``) to the
    nearest corner of face f: an upper bound on the box's distance to the surface."""
    best = np.inf
    for c in range(3):
        d2 = 0.0
        for a in range(3):
            g = max(abs(_in_box(V, F[f, c], centre, R, a)) - half[a], 0.0)
            d2 += g * g
        best = min(best, d2)
    return best


@njit(cache=True)
def _farther_kernel(V, F, flo, fhi, centre, R, half, grow, reach2):
    """``MeshCollider.farther_than``'s scan: False at the first face whose world box meets the
    box ``centre`` +- ``grow`` and whose box in the frame ``R`` comes within sqrt(``reach2``) of
    [-half, half]; True when no face does."""
    for f in range(F.shape[0]):
        if _meets(flo, fhi, f, centre, grow) and _face_gap2(V, F, f, centre, R, half) <= reach2:
            return False
    return True


@njit(cache=True)
def _near_kernel(V, F, flo, fhi, centre, R, half, grow, reach2):
    """``MeshCollider.collides_near``'s faces: those whose world box meets the box ``centre``
    +- ``grow`` and whose box in the frame ``R`` comes within sqrt(``reach2``) of [-half, half]
    (the faces ``_farther_kernel`` stops at)."""
    out = np.empty(F.shape[0], dtype=np.int64)
    k = 0
    for f in range(F.shape[0]):
        if _meets(flo, fhi, f, centre, grow) and _face_gap2(V, F, f, centre, R, half) <= reach2:
            out[k] = f
            k += 1
    return out[:k]


@njit(cache=True)
def _inside_kernel(V, centre, R, inner, grow):
    """``MeshCollider.holds_a_vertex``'s scan: True at the first vertex inside the world box
    ``centre`` +- ``grow`` that lies within [-inner, inner] in the frame ``R``."""
    for w in range(V.shape[0]):
        if (abs(V[w, 0] - centre[0]) >= grow[0] or abs(V[w, 1] - centre[1]) >= grow[1]
                or abs(V[w, 2] - centre[2]) >= grow[2]):
            continue
        inside = True
        for a in range(3):
            if not abs(_in_box(V, w, centre, R, a)) < inner[a]:
                inside = False
                break
        if inside:
            return True
    return False


@njit(cache=True)
def _decide_kernel(V, F, flo, fhi, C, Rs, half, pad, inner, shrinkable):
    """``MeshCollider.boxes_decided``: per box, ``_farther_kernel`` at distance 0 (grown by
    ``pad``), else ``_inside_kernel`` with the box shrunk to ``inner`` (when ``shrinkable``: every
    inner half-extent positive), with the grow vectors those methods compute."""
    n = C.shape[0]
    out = np.full(n, -1, dtype=np.int8)
    grow = np.empty(3)
    igrow = np.empty(3)
    for b in range(n):
        R = Rs[b]
        for a in range(3):
            grow[a] = (abs(R[a, 0]) * half[0] + abs(R[a, 1]) * half[1] + abs(R[a, 2]) * half[2]
                       + pad)
            igrow[a] = abs(R[a, 0]) * inner[0] + abs(R[a, 1]) * inner[1] + abs(R[a, 2]) * inner[2]
        if _farther_kernel(V, F, flo, fhi, C[b], R, half, grow, pad * pad):
            out[b] = 0
        elif shrinkable and _inside_kernel(V, C[b], R, inner, igrow):
            out[b] = 1
    return out


@njit(cache=True)
def _nearest_kernel(V, F, flo, fhi, centre, R, half, extent, pad):
    """``MeshCollider.box_distance``'s faces: u = the smallest distance from the box to a face
    corner (an upper bound on the box's distance to the surface), then every face whose box in
    the box's frame is within u + ``pad`` of it (a face nearer than u is among them).
    ``extent``: the box's world half-extents."""
    u2 = np.inf
    grow = np.empty(3)
    for f in range(F.shape[0]):
        if u2 < np.inf:
            u = math.sqrt(u2)
            for a in range(3):
                grow[a] = extent[a] + u
            if not _meets(flo, fhi, f, centre, grow):
                continue
        u2 = min(u2, _corner_gap2(V, F, f, centre, R, half))
    reach = math.sqrt(u2) + pad
    for a in range(3):
        grow[a] = extent[a] + reach
    out = np.empty(F.shape[0], dtype=np.int64)
    k = 0
    for f in range(F.shape[0]):
        if _meets(flo, fhi, f, centre, grow) and _face_gap2(V, F, f, centre, R,
                                                             half) <= reach * reach:
            out[k] = f
            k += 1
    return out[:k]


def _box_arrays(centre: np.ndarray, R: np.ndarray, half: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An oriented box's centre, rotation and half-extents as the kernels take them."""
    return tuple(np.ascontiguousarray(x, dtype=np.float64) for x in (centre, R, half))


def _bvh_object(vertices: np.ndarray, faces: np.ndarray) -> fcl.CollisionObject:
    used, f = np.unique(faces, return_inverse=True)
    v = np.ascontiguousarray(vertices[used])
    f = np.ascontiguousarray(f.reshape(-1, 3), dtype=np.int64)
    bvh = fcl.BVHModel()
    bvh.beginModel(len(v), len(f))
    bvh.addSubModel(v, f)
    bvh.endModel()
    return fcl.CollisionObject(bvh, fcl.Transform())


def _box_corners(centre: np.ndarray, rotation: np.ndarray, size: np.ndarray) -> np.ndarray:
    """(n, 8, 3) corners of boxes (centre (n, 3), rotation (n, 3, 3), size (3,))."""
    signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
    local = 0.5 * signs * np.asarray(size, float)
    return centre[:, None, :] + np.einsum("nij,kj->nki", rotation, local)


def hand_boxes(geom: GripperGeometry, hands: Hands | None = None,
               sweep: Sweep | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(n, 3) lo, (n, 3) hi: world boxes containing the closed hand's collision shapes (palm
    box and finger capsules, with the margin) and / or the swept open hand's [m]."""
    m = geom.margin
    r = geom.finger_radius + m
    boxes = []
    if hands is not None:
        palm = _box_corners(hands.palm_centre(geom), hands.rotation,
                            np.asarray(geom.palm_size, float) + 2.0 * m)
        f = hands.fingers().reshape(len(hands), -1, 3)
        boxes.append((np.minimum(palm.min(axis=1), f.min(axis=1) - r),
                      np.maximum(palm.max(axis=1), f.max(axis=1) + r)))
    if sweep is not None:
        palm = _box_corners(sweep.palm_centre, sweep.rotation, sweep.palm_size + 2.0 * m)
        f = np.concatenate([sweep.finger_a, sweep.finger_b], axis=1)
        boxes.append((np.minimum(palm.min(axis=1), f.min(axis=1) - r),
                      np.maximum(palm.max(axis=1), f.max(axis=1) + r)))
    lo = np.minimum.reduce([b[0] for b in boxes])
    hi = np.maximum.reduce([b[1] for b in boxes])
    return lo, hi


def query_points(hands: Hands, geom: GripperGeometry, per_segment: int = 2) -> np.ndarray:
    """(n, k, 3) points whose containment is tested: palm centre and 8 corners, and along each
    finger polyline its root, knuckle, tip and ``per_segment`` interior points per segment."""
    palm = np.concatenate([hands.palm_centre(geom)[:, None], hands.palm_corners(geom)], axis=1)
    poly = hands.fingers()  # (n, 2, 3, 3)
    s = np.linspace(0.0, 1.0, per_segment + 2)
    a, b = poly[:, :, :-1, None, :], poly[:, :, 1:, None, :]
    seg = a + (b - a) * s[None, None, None, :, None]  # (n, 2, 2, per+2, 3)
    fingers = seg.reshape(len(hands), -1, 3)
    return np.concatenate([palm, fingers], axis=1)


def check_hands(collider: MeshCollider, geom: GripperGeometry, hands: Hands,
                shapes: GripperShapes | None = None) -> list[str | None]:
    """Collision verdict per configuration: None (free), ``"palm_collision"``,
    ``"finger_collision"`` (fcl surface contact) or ``"inside"`` (hand inside the solid)."""
    shapes = shapes or GripperShapes(geom)
    out: list[str | None] = []
    lo, hi = hand_boxes(geom, hands)
    for i, (palm, fingers) in enumerate(shapes.posed(hands)):
        box = (lo[i], hi[i])
        if collider.collides(palm, box):
            out.append("palm_collision")
        elif any(collider.collides(c, box) for c in fingers):
            out.append("finger_collision")
        else:
            out.append(None)
    free = np.array([r is None for r in out], bool)
    if free.any():
        pts = query_points(hands, geom)[free]
        inside = collider.contains(pts.reshape(-1, 3)).reshape(pts.shape[:2]).any(axis=1)
        for i, bad in zip(np.flatnonzero(free), inside):
            if bad:
                out[i] = "inside"
    return out


class _Shapes:
    """Reusable fcl objects, one per slot, resized and re-posed in place: python-fcl leaks about
    32 bytes per CollisionObject it ever made (see gripper.GripperShapes), and the approach and
    clearance tests would otherwise make several per candidate for the node's whole life. An
    object is valid until its slot is asked for again."""

    def __init__(self) -> None:
        self._slots: dict[str, tuple[Any, fcl.CollisionObject]] = {}

    def get(self, slot: str, kind: str, dims: tuple[float, ...], rot: np.ndarray | None,
            pos: np.ndarray) -> fcl.CollisionObject:
        """kind "capsule" (radius, length; a sphere when the length is 0) or "box" (sizes)."""
        if kind == "capsule" and dims[1] < 1e-12:
            kind, dims = "sphere", dims[:1]
        key = f"{slot}:{kind}"
        cached = self._slots.get(key)
        if cached is None:
            g = (fcl.Box(*dims) if kind == "box" else fcl.Capsule(*dims) if kind == "capsule"
                 else fcl.Sphere(dims[0]))
            obj = fcl.CollisionObject(g, fcl.Transform())
            self._slots[key] = (g, obj)
        else:
            g, obj = cached
            if kind == "box":
                g.side = np.asarray(dims, dtype=np.float64)
            elif kind == "capsule":
                g.radius, g.lz = float(dims[0]), float(dims[1])
            else:
                g.radius = float(dims[0])
            g.computeLocalAABB()
        obj.setTransform(fcl.Transform(pos) if rot is None else fcl.Transform(rot, pos))
        return obj


_SHAPES = threading.local()


def shapes_pool() -> _Shapes:
    """This thread's reusable objects (a service plan may run beside a topic plan)."""
    if not hasattr(_SHAPES, "pool"):
        _SHAPES.pool = _Shapes()
    return _SHAPES.pool


def sweep_objects(sweep: Sweep, geom: GripperGeometry, i: int) -> list[fcl.CollisionObject]:
    """fcl objects (swept palm box, swept finger 0, swept finger 1; inflated by the collision
    margin) of configuration i of a sweep."""
    m = geom.margin
    palm = shapes_pool().get("sweep_palm", "box", tuple(float(v) + 2.0 * m for v in sweep.palm_size),
                         sweep.rotation[i], sweep.palm_centre[i])
    return [palm] + _swept_fingers(sweep, geom, i)


def _swept_fingers(sweep: Sweep, geom: GripperGeometry, i: int) -> list[fcl.CollisionObject]:
    # the straight fingers run along the hand's x: the capsule's axis is x, rotation (y, z, x)
    R = sweep.rotation[i]
    rot = np.column_stack([R[:, 1], R[:, 2], R[:, 0]])
    r = geom.finger_radius + geom.margin
    out = []
    for k in range(2):
        a, b = sweep.finger_a[i, k], sweep.finger_b[i, k]
        out.append(shapes_pool().get(f"sweep_finger{k}", "capsule", (r, float(np.linalg.norm(b - a))),
                                 rot, 0.5 * (a + b)))
    return out


def check_sweeps(collider: MeshCollider, geom: GripperGeometry, sweep: Sweep) -> list[str | None]:
    """Per configuration: None if the open hand's approach is free, else ``"approach_collision"``."""
    out: list[str | None] = []
    lo, hi = hand_boxes(geom, sweep=sweep)
    for i in range(len(sweep.palm_centre)):
        hit = any(collider.collides(o, (lo[i], hi[i])) for o in sweep_objects(sweep, geom, i))
        out.append("approach_collision" if hit else None)
    return out


def _free_within(collider: MeshCollider, kind: str, dims: tuple[float, ...], rot: np.ndarray,
                 pos: np.ndarray, delta: float, box: tuple[np.ndarray, np.ndarray] | None = None
                 ) -> bool:
    """True if the shape grown by ``delta`` does not touch the mesh (so its distance >= delta).
    ``box`` contains the ungrown shape."""
    if kind == "capsule":
        grown = (dims[0] + delta, dims[1])
        grow = delta
    else:
        grown = tuple(d + 2.0 * delta for d in dims)
        grow = np.sqrt(3.0) * delta  # a corner moves by delta along each box axis
    if box is not None:
        box = (box[0] - grow, box[1] + grow)
    return not collider.collides(shapes_pool().get("grown", kind, grown, rot, pos), box)


def clearances(collider: MeshCollider, geom: GripperGeometry, hands: Hands, sweep: Sweep,
               shapes: GripperShapes | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(n,) clearance [m] of the closed hand and (n,) of the open hand's swept approach, from
    fcl distances of the margin-inflated shapes to the mesh (0 means touching).

    The approach clearance is the distance of the swept volume (palm box lengthened back,
    straight fingers). The closed hand's palm and the straight (proximal) parts of its fingers
    lie inside that volume, so their distance is at least the approach clearance; the closed
    hand's clearance is therefore taken as min(distance of the curled finger ends, approach
    clearance): a lower bound of the true distance, exact whenever the curled ends or the
    approach are the nearest. A part is only measured when it can be nearer than the minimum
    found so far: an fcl collision test of the part grown by that minimum decides (free: the
    part is farther, and the minimum stands), which saves most of the slow distance queries."""
    shapes = shapes or GripperShapes(geom)
    m = geom.margin
    r = geom.finger_radius + m
    grasp = np.empty(len(hands))
    approach = np.empty(len(hands))
    poly = hands.fingers()  # (n, 2, 3, 3)
    seg = poly[:, :, 2] - poly[:, :, 1]  # the curled ends, knuckle -> tip
    seg_len = np.linalg.norm(seg, axis=2)
    seg_rot = z_to(np.where((seg_len > 1e-12)[..., None], seg, [0.0, 0.0, 1.0]))
    seg_mid = 0.5 * (poly[:, :, 1] + poly[:, :, 2])
    lo, hi = hand_boxes(geom, hands, sweep)
    for i in range(len(hands)):
        box = (lo[i], hi[i])
        R = sweep.rotation[i]
        along_x = np.column_stack([R[:, 1], R[:, 2], R[:, 0]])
        parts = []
        for k in range(2):
            a, b = sweep.finger_a[i, k], sweep.finger_b[i, k]
            parts.append(("capsule", (r, float(np.linalg.norm(b - a))), along_x, 0.5 * (a + b)))
        parts.append(("box", tuple(float(v) + 2.0 * m for v in sweep.palm_size), R,
                      sweep.palm_centre[i]))
        best = _measure(collider, parts, np.inf, box)
        approach[i] = best
        distal = [("capsule", (r, float(seg_len[i, k])), seg_rot[i, k], seg_mid[i, k]) for k in range(2)]
        grasp[i] = _measure(collider, distal, best, box)
    return grasp, approach


def _measure(collider: MeshCollider, parts: list, best: float,
             box: tuple[np.ndarray, np.ndarray] | None = None) -> float:
    """min(best, distance of each part), skipping parts that a grown-shape test shows are
    farther than the running minimum. ``box`` contains every part."""
    for kind, dims, rot, pos in parts:
        if np.isfinite(best) and _free_within(collider, kind, dims, rot, pos, best, box):
            continue
        best = min(best, collider.distance(shapes_pool().get("measured", kind, dims, rot, pos), box))
    return float(best)
