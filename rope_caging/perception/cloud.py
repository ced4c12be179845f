"""Point cloud -> closed object meshes -> plans.

Steps, each timed: drop non-finite points, crop to the workspace box, voxel down-sampling,
the point budget (``perception.max_points``: a seeded random subset), statistical outlier
removal, support plane (RANSAC; its normal, pointing to the side the camera and the objects are
on, is ``up`` only when the 'up' parameter / the request's up is zero: a given up wins), plane
removal, Euclidean clustering (DBSCAN); then per object:
noise and spacing (cloud_noise: they set the reconstruction cell: the grid's cells, or the
Poisson octree's depth and cube),
normals (PCA, oriented towards the camera that saw each point, else along a spanning tree),
smoothing (each point moved onto the local quadric of its neighbours on the same side of a thin
wall; two passes, which keeps thin tubes from shrinking), closing the bottom (the footprint on the table, filled where the object covers it, and the
walls extended a little below it), the reconstruction (perception.method: 'grid', Poisson's
indicator on a regular grid of the reconstruction cell and its level set, perception.implicit;
'poisson', open3d's screened Poisson on an octree; 'auto', the default, the grid's surface where
it is closed and its genus, after the short tunnels' removal, is 0 or that of the grid's solid
thickened (AUTO_THICKEN), else the octree's; or ball pivoting), the cut at the table
plane with a flat cap (bridged holes; a fan where ear clipping refuses; that contact is the
planner's AGD ground), decimation to a face budget, a check that the result is one closed,
consistently oriented 2-manifold, the removal of tunnels shorter than the noise allows a handle
to be (short_handles) and the parts the cloud did not observe (unobserved_parts). plan_cloud
then withdraws the cages the cloud does not support (certify_observed).

Cameras: a cloud from one sensor should come with the sensor position (``camera``, e.g. the
origin for a cloud in the camera's optical frame); clouds merged from several views may give one
viewpoint per point. Normals and smoothing then work per view, which keeps the two sides of thin
walls (a mug's) apart. Without a camera, normals are oriented along a spanning tree.

open3d is optional (``pip install 'rope_caging[perception]'``) and imported inside functions.
Lengths are in metres (clouds are scaled by ``mesh_units`` like meshes), times in seconds.
"""
from __future__ import annotations

import math
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterator, Mapping, Sequence

import numpy as np
from numba import njit

from ..model.errors import InputError, RopeCagingError
from ..mesh.field import unit
from ..mesh.prepare import unique_inverse
from ..mesh.topology import find_root
from ..model.params import UNIT_SCALE, Params, as_params
from . import implicit

if TYPE_CHECKING:  # imported on use: perception loads without the grasp stage and the pipeline
    from ..grasp.grasps import Support
    from ..model.results import Plan

CLOUD_SUFFIXES = (".pcd", ".xyz", ".xyzn", ".xyzrgb", ".pts")
POISSON_SLACK = 0.1  # a Poisson cell up to 10 % over the reconstruction cell saves a level
# the reconstruction's cells (the grid's; the octree's finest, by its cube's scale,
# poisson_scale) are POISSON_CELL x the reconstruction cell. Measured with the octree: at the
# depth's power of two they were up to 2 x finer. At 0.8 x the cell (before the short tunnels
# were removed) the fused scans kept genus right in 23 of 24, at 1.0 in 24 of 24 with the same
# cages matched (bench_cloud.py --scans) and 0.64 x Poisson's nodes; at 1.2 the cup at 3 mm
# loses its handle and the pitcher at 2 mm gets genus 3
POISSON_CELL = 1.0
# objects most of whose points come without a viewpoint (normals oriented along a spanning
# tree, smoothed across views) keep cells of 0.8 x the cell: at 1.0 the bottle scanned without cameras loses its neck cage
# (the waist's margin falls below cage.min_margin)
POISSON_CELL_NO_VIEW = 0.8
# perception.method auto keeps the grid's surface of genus g > 0 only where the same indicator's
# level surface AUTO_THICKEN of its jump further out (the solid thickened) has genus g too: a
# tunnel the grid opens through a thin, partly seen wall, where the indicator barely falls below
# its level, closes there; a real handle's hole, where the indicator is near its outside value,
# stays. On the fused scans of bench_cloud.py --scans at 1-3 mm, 0.1 kept every grid surface of
# the right genus and refused the two of the wrong genus (the mug at 3 mm: genus 2, thickened 4;
# the pitcher at 3 mm: 15, thickened 3); at 0.15 the cup at 3 mm, thickened, had 3 tunnels
AUTO_THICKEN = 0.1


def import_open3d() -> Any:
    """Import open3d, or raise ImportError saying how to install it."""
    try:
        import open3d as o3d  # noqa: PLC0415 (optional dependency)
    except ImportError as exc:  # also when the system library libusb-1.0 is missing
        raise ImportError(
            "point-cloud support needs open3d: pip install 'rope_caging[perception]' (open3d also "
            "needs the system library libusb-1.0: apt-get install libusb-1.0-0); "
            f"import failed: {exc}") from exc
    return o3d


# ------------------------------------------------------------------------------------------------
# results


@dataclass
class Plane:
    """Support plane n·x + d = 0 with unit ``normal`` pointing up (away from the table)."""

    normal: np.ndarray  # (3,)
    offset: float  # d [m]
    inliers: int

    def height(self, points: np.ndarray) -> np.ndarray:
        """Signed distance of points above the plane [m]."""
        return points @ self.normal + self.offset

    def to_dict(self) -> dict[str, Any]:
        return {"normal": [float(x) for x in self.normal], "offset": float(self.offset),
                "inliers": int(self.inliers)}


@dataclass
class MeshedObject:
    """One object's closed mesh, made from ``n_points`` cloud points."""

    vertices: np.ndarray  # (V, 3) float64 [m]
    faces: np.ndarray  # (F, 3) int64, outward winding
    n_points: int
    centroid: np.ndarray  # (3,) of the object's points [m]
    steps: dict[str, float]  # per-object step -> seconds
    method: str  # the reconstruction used: "grid" | "poisson" | "ball_pivoting"
    points: np.ndarray | None = None  # (n, 3) the object's points, for pictures
    messages: list[str] = field(default_factory=list)
    noise: float = 0.0  # [m] estimated depth noise of the points (cloud_noise)
    spacing: float = 0.0  # [m] median distance between neighbouring points
    cell: float = 0.0  # [m] reconstruction cell size
    handles: list["Handle"] = field(default_factory=list)  # tunnels removed, handles kept / unresolved
    unobserved: dict[str, Any] = field(default_factory=dict)  # unobserved_parts
    observed: "Observed | None" = None  # which places the cloud saw

    def to_dict(self) -> dict[str, Any]:
        return {"points": self.n_points, "centroid": [float(x) for x in self.centroid],
                "vertices": int(len(self.vertices)), "faces": int(len(self.faces)),
                "method": self.method, "steps": dict(self.steps), "noise": float(self.noise),
                "spacing": float(self.spacing), "cell": float(self.cell),
                "handles": [h.to_dict() for h in self.handles], "unobserved": self.unobserved}


@dataclass
class CloudResult:
    """Objects found in a cloud (largest first), the up direction and what was done."""

    objects: list[MeshedObject]
    up: np.ndarray  # (3,) unit
    plane: Plane | None
    steps: dict[str, float]  # cloud-level step -> seconds
    n_input: int  # points given
    n_used: int  # object points: left after cropping, down-sampling, plane and outlier removal
    messages: list[str] = field(default_factory=list)

    def meshing(self, obj: MeshedObject) -> dict[str, Any]:
        """What ``plan.input['meshing']`` says about one object: steps and their seconds."""
        steps = {**self.steps, **obj.steps}
        return {"method": obj.method, "steps": steps, "seconds": float(sum(steps.values()))}


STEP_CLOCK = time.perf_counter  # the steps' clock [s]; bench_cloud.py --cpu sets process_time


@contextmanager
def _timed(steps: dict[str, float], name: str) -> Iterator[None]:
    t0 = STEP_CLOCK()
    try:
        yield
    finally:
        steps[name] = steps.get(name, 0.0) + STEP_CLOCK() - t0


# ------------------------------------------------------------------------------------------------
# cloud-level steps


def finite_points(points: Any) -> np.ndarray:
    """Boolean mask of the finite rows of an (N, 3+) array; InputError if none is finite."""
    try:
        p = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"point cloud is not a numeric array: {exc}") from None
    if p.ndim != 2 or p.shape[1] < 3:
        raise InputError(f"point cloud must be an (N, 3) array, got shape {p.shape}")
    if len(p) == 0:
        raise InputError("point cloud is empty (0 points)")
    mask = all_finite_rows(p[:, :3])
    if not mask.any():
        raise InputError(f"point cloud has no finite points (all {len(p)} are NaN or infinite)")
    return mask


def view_groups(camera: Any, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-point view index (N,) and viewpoints (K, 3) from ``camera``: None (unknown: all -1),
    one position (3,), or one viewpoint per point (N, 3)."""
    if camera is None:
        return np.full(n, -1, np.int64), np.zeros((0, 3))
    c = np.asarray(camera, dtype=np.float64)
    if c.shape == (3,):
        if not np.isfinite(c).all():
            raise InputError(f"camera position must be finite, got {c.tolist()}")
        return np.zeros(n, np.int64), c[None, :]
    if c.shape != (n, 3):
        raise InputError(f"camera must be a position (3,) or one viewpoint per point ({n}, 3); "
                         f"got shape {c.shape}")
    known = all_finite_rows(c)
    groups = np.full(n, -1, np.int64)
    ck = c if known.all() else np.compress(known, c, axis=0)  # a[mask]: 4 x slower
    if len(ck) == 0:
        return groups, np.zeros((0, 3))
    # a camera's points usually come in runs: the distinct viewpoints of the runs' first rows
    run = np.ones(len(ck), bool)
    run[1:] = (ck[1:, 0] != ck[:-1, 0]) | (ck[1:, 1] != ck[:-1, 1]) | (ck[1:, 2] != ck[:-1, 2])
    heads = np.ascontiguousarray(ck[run])
    rows = heads.view(np.dtype((np.void, 24))).reshape(-1)
    _, first, inv = np.unique(rows, return_index=True, return_inverse=True)  # 1-D: fast
    groups[known] = inv.reshape(-1)[np.cumsum(run) - 1]
    return groups, heads[first]


def cloud_up(given: Sequence[float], plane: Plane | None) -> np.ndarray:
    """Up for a cloud's objects: ``given`` (the request's or the 'up' parameter) unless it is
    zero; then the support plane's normal, or +z when no plane was fitted. Unit length."""
    g = np.asarray(given, dtype=np.float64).reshape(3)
    if np.any(g):
        return unit(g)
    if plane is not None:
        return np.asarray(plane.normal, dtype=np.float64)
    return np.array([0.0, 0.0, 1.0])


def point_budget(n: int, budget: int, seed: int = 0) -> np.ndarray:
    """Sorted indices of a seeded random subset of ``budget`` of ``n`` points (all if n <= budget)."""
    if budget <= 0 or n <= budget:
        return np.arange(n)
    return np.sort(np.random.default_rng(seed).choice(n, size=budget, replace=False))


def crop_box(points: np.ndarray, lo: Sequence[float], hi: Sequence[float]) -> np.ndarray:
    """Boolean mask of the points inside the axis-aligned box [lo, hi] [m]."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    inside = (points[:, 0] >= lo[0]) & (points[:, 0] <= hi[0])
    for c in (1, 2):
        inside &= (points[:, c] >= lo[c]) & (points[:, c] <= hi[c])
    return inside


def voxel_downsample(points: np.ndarray, size: float,
                     groups: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The mean point of each occupied voxel of edge ``size`` [m], separately per group (view),
    in the order of the voxels' keys (group, i, j, k); returns (points, groups). Unchanged if
    size <= 0."""
    g = np.zeros(len(points), np.int64) if groups is None else \
        np.ascontiguousarray(groups, np.int64)  # (one kernel specialisation: C order)
    if size <= 0 or len(points) == 0:
        return points, g
    p = np.ascontiguousarray(points, np.float64)
    g0 = int(g.min())
    lo, hi = column_min(p), column_max(p)
    if float(np.prod(np.floor((hi - lo) / size) + 1.0)) * (int(g.max()) - g0 + 1) > 2.0 ** 62:
        raise InputError(f"the cloud spans {np.round(hi - lo, 3).tolist()} m, too many voxels of "
                         f"perception.voxel_size = {size} m to down-sample: crop it "
                         f"(perception.crop_min/max) or raise voxel_size")
    key, span = _voxel_keys(p, lo, float(size), g, g0)
    cells, inv = unique_inverse(key)  # a stable sort: fast on a scan's runs of near points
    return _group_means(p, inv, len(cells)), cells // span + g0


def column_min(a: np.ndarray) -> np.ndarray:
    """a.min(axis=0) of an (N, k) array, column by column (numpy's axis-0 reduction of narrow
    rows is about 10 x slower); exact."""
    return np.array([a[:, c].min() for c in range(a.shape[1])])


def column_max(a: np.ndarray) -> np.ndarray:
    """a.max(axis=0) of an (N, k) array, column by column; exact."""
    return np.array([a[:, c].max() for c in range(a.shape[1])])


def all_finite_rows(a: np.ndarray) -> np.ndarray:
    """np.isfinite(a).all(axis=1) of an (N, k) array, column by column."""
    ok = np.isfinite(a[:, 0])
    for c in range(1, a.shape[1]):
        ok &= np.isfinite(a[:, c])
    return ok


@njit(cache=True)
def _voxel_keys(p: np.ndarray, lo: np.ndarray, size: float, g: np.ndarray, g0: int
                ) -> tuple[np.ndarray, int]:
    """Each point's voxel key ((g - g0) * X + i) * Y + j) * Z + k, with (i, j, k) =
    floor((p - lo) / size) and X, Y, Z the largest index + 1 on each axis, and X * Y * Z."""
    n = len(p)
    ijk = np.empty((n, 3), np.int64)
    dims = np.ones(3, np.int64)
    for t in range(n):
        for c in range(3):
            v = np.int64(np.floor((p[t, c] - lo[c]) / size))
            ijk[t, c] = v
            if v + 1 > dims[c]:
                dims[c] = v + 1
    key = np.empty(n, np.int64)
    for t in range(n):
        key[t] = (((g[t] - g0) * dims[0] + ijk[t, 0]) * dims[1] + ijk[t, 1]) * dims[2] \
            + ijk[t, 2]
    return key, dims[0] * dims[1] * dims[2]


@njit(cache=True)
def _group_means(p: np.ndarray, group: np.ndarray, m: int) -> np.ndarray:
    """(m, 3) mean of the points of each group 0..m-1, each sum in the points' own order (as
    np.bincount's, in one pass instead of four)."""
    total = np.zeros((m, 3))
    count = np.zeros(m)
    for t in range(len(p)):
        r = group[t]
        count[r] += 1.0
        for c in range(3):
            total[r, c] += p[t, c]
    for r in range(m):
        for c in range(3):
            total[r, c] /= count[r]
    return total


def _pcd(points: np.ndarray, normals: np.ndarray | None = None) -> Any:
    o3d = import_open3d()
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(points)))
    if normals is not None:
        pc.normals = o3d.utility.Vector3dVector(np.ascontiguousarray(normals))
    return pc


def statistical_inliers(points: np.ndarray, neighbors: int, std_ratio: float) -> np.ndarray:
    """Boolean mask of points whose mean distance to their ``neighbors`` nearest points is within
    ``std_ratio`` standard deviations of the average; all true if neighbors == 0."""
    if neighbors <= 0 or len(points) <= neighbors:
        return np.ones(len(points), bool)
    _, idx = _pcd(points).remove_statistical_outlier(nb_neighbors=int(neighbors),
                                                     std_ratio=float(std_ratio))
    mask = np.zeros(len(points), bool)
    mask[np.asarray(idx, np.int64)] = True
    return mask


def fit_support_plane(points: np.ndarray, distance: float, iterations: int, seed: int,
                      views: np.ndarray | None = None) -> tuple[Plane, list[str]]:
    """RANSAC plane (inlier threshold ``distance`` [m]). Its normal points to the side the
    cameras are on, else to the side holding more of the off-plane points (objects stand on the
    table). Returns the plane and notes."""
    if len(points) < 3:
        raise InputError(f"too few points ({len(points)}) to find the support plane")
    if not np.all(np.isfinite(points)):
        raise InputError("the support plane cannot be fitted to non-finite (NaN or inf) points")
    n, d, inliers = ransac_plane(points, distance, iterations, seed)
    h = points @ n + d
    objects_side = 1.0 if np.sum(h > distance) >= np.sum(h < -distance) else -1.0
    notes: list[str] = []
    side = objects_side
    if views is not None and len(views):
        side = 1.0 if np.sum(np.sign(views @ n + d)) >= 0 else -1.0
        if side != objects_side:
            notes.append("most off-plane points lie on the other side of the support plane "
                         "from the camera; up is taken towards the camera")
    return Plane(side * n, side * d, inliers), notes


RANSAC_SCORE_POINTS = 4096
"""Candidate planes are scored on a seeded subset of this many points (the winner is then
refitted and counted on all of them)."""


def ransac_plane(points: np.ndarray, distance: float, iterations: int, seed: int
                 ) -> tuple[np.ndarray, float, int]:
    """(unit normal n, offset d, inlier count) of the plane n·x + d = 0 that most points lie
    within ``distance`` [m] of: ``iterations`` planes through seeded random triples, scored on a
    seeded subset, the best refitted twice by least squares to its inliers among all points.
    The same points and seed give the same plane on every run (open3d's parallel RANSAC did
    not: its plane changed from run to run, and with it the inliers, the cut and the mesh)."""
    P = np.ascontiguousarray(points, np.float64)
    rng = np.random.default_rng(int(seed))
    tri = P[rng.integers(0, len(P), size=(max(int(iterations), 1), 3))]
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    size = np.linalg.norm(nrm, axis=1)
    ok = size > 1e-12 * max(float(np.max(column_max(P) - column_min(P))), 1e-12) ** 2
    if not ok.any():
        raise InputError(f"no support plane: the {len(P)} points are (nearly) collinear")
    nrm = nrm[ok] / size[ok, None]
    off = -np.einsum("ij,ij->i", nrm, tri[ok, 0])
    sub = P if len(P) <= RANSAC_SCORE_POINTS else P[np.sort(rng.choice(
        len(P), RANSAC_SCORE_POINTS, replace=False))]
    score = _plane_scores(np.ascontiguousarray(sub), nrm, off, float(distance))
    best = int(np.argmax(score))
    n, d = nrm[best], float(off[best])
    inl = np.abs(P @ n + d) <= distance
    for _ in range(2):  # a plane through three noisy points is tilted by noise / their spread
        q = np.compress(inl, P, axis=0)
        if len(q) < 3:
            break
        c = np.array([q[:, k].mean() for k in range(3)])
        x = q - c
        n2 = np.linalg.eigh(x.T @ x)[1][:, 0]  # the scatter's least axis (as svd's, 10 x faster)
        inl2 = np.abs(P @ n2 - float(n2 @ c)) <= distance
        if inl2.sum() < 3:
            break
        n, d, inl = n2, -float(n2 @ c), inl2
    return n, d, int(inl.sum())


@njit(cache=True)
def _plane_scores(p: np.ndarray, nrm: np.ndarray, off: np.ndarray, distance: float
                  ) -> np.ndarray:
    """For each plane n·x + d = 0 (rows of ``nrm``, ``off``), how many points of ``p`` lie within
    ``distance`` [m] of it."""
    score = np.zeros(len(nrm), np.int64)
    for k in range(len(nrm)):
        a, b, c, d = nrm[k, 0], nrm[k, 1], nrm[k, 2], off[k]
        m = 0
        for t in range(len(p)):
            if abs(p[t, 0] * a + p[t, 1] * b + p[t, 2] * c + d) <= distance:
                m += 1
        score[k] = m
    return score


def cluster_labels(points: np.ndarray, eps: float, min_points: int) -> np.ndarray:
    """DBSCAN labels (-1 = noise), renumbered so that 0 is the largest cluster, 1 the next, ...:
    a point with at least ``min_points`` points (itself included) within ``eps`` [m] is a core
    point, cores within ``eps`` of each other share a cluster, and a non-core point joins the
    cluster of a core within ``eps`` (the first found), else it is noise."""
    if len(points) == 0:
        return np.zeros(0, np.int64)
    p = np.ascontiguousarray(points, np.float64)
    ijk = np.floor((p - column_min(p)) / float(eps)).astype(np.int64)
    dims = column_max(ijk) + 3  # a margin of one cell on each side: neighbours never wrap
    if float(np.prod(dims.astype(np.float64))) > 2.0 ** 62:
        raise InputError(f"the cloud spans {np.ptp(p, axis=0).round(3).tolist()} m, too many "
                         f"cells of perception.cluster_eps = {eps} m to cluster: crop it "
                         f"(perception.crop_min/max) or raise cluster_eps")
    key = ((ijk[:, 0] + 1) * dims[1] + ijk[:, 1] + 1) * dims[2] + ijk[:, 2] + 1
    order = np.argsort(key, kind="stable")
    cells, start = np.unique(key[order], return_index=True)
    start = np.append(start, len(order)).astype(np.int64)
    labels = _grid_dbscan(p[order], cells, start, np.array([dims[1], dims[2]]),
                          float(eps) ** 2, int(min_points))
    out = np.empty_like(labels)
    out[order] = labels
    labels = out
    good = labels >= 0
    if not good.any():
        return labels
    rank_of = np.argsort(-np.bincount(labels[good]), kind="stable")
    rank = np.empty_like(rank_of)
    rank[rank_of] = np.arange(len(rank_of))
    out = np.full_like(labels, -1)
    out[good] = rank[labels[good]]
    return out


@njit(cache=True)
def _within(p: np.ndarray, near: np.ndarray, start: np.ndarray, i: int, eps2: float,
            found: np.ndarray, enough: int) -> int:
    """How many points of the cells ``near`` (-1 ends the list) lie within sqrt(eps2) of point
    i, counting stopped at ``enough``; their indices go to the front of ``found``."""
    m = 0
    for cj in near:
        if cj < 0:
            break
        for j in range(start[cj], start[cj + 1]):
            d0, d1, d2 = p[j, 0] - p[i, 0], p[j, 1] - p[i, 1], p[j, 2] - p[i, 2]
            if d0 * d0 + d1 * d1 + d2 * d2 <= eps2:
                found[m] = j
                m += 1
                if m >= enough:
                    return m
    return m


@njit(cache=True)
def _grid_dbscan(p: np.ndarray, cells: np.ndarray, start: np.ndarray,
                 dims: np.ndarray, eps2: float, min_points: int) -> np.ndarray:
    """DBSCAN over points sorted by their grid cell (edge eps; ``cells``: the sorted occupied
    cell keys, ``start``: each cell's first point, then n), neighbours from the 27 cells around;
    labels are cluster ids in order of the first core point, -1 for noise."""
    n = len(p)
    offsets = np.empty(27, np.int64)
    m = 0
    for a in range(-1, 2):
        for b in range(-1, 2):
            for c in range(-1, 2):
                offsets[m] = (a * dims[0] + b) * dims[1] + c
                m += 1
    near = np.full((len(cells), 27), -1, np.int64)  # each cell's occupied neighbour cells
    for ci in range(len(cells)):
        m = 0
        for o in range(27):
            cj = np.searchsorted(cells, cells[ci] + offsets[o])
            if cj < len(cells) and cells[cj] == cells[ci] + offsets[o]:
                near[ci, m] = cj
                m += 1
    found = np.empty(n, np.int64)
    count = np.zeros(n, np.int64)
    for ci in range(len(cells)):
        for i in range(start[ci], start[ci + 1]):
            count[i] = _within(p, near[ci], start, i, eps2, found, min_points)  # core?
    core = count >= min_points
    parent = np.arange(n)
    attach = np.full(n, -1, np.int64)
    for ci in range(len(cells)):
        for i in range(start[ci], start[ci + 1]):
            if not core[i]:  # the first core within eps, in the cells' order
                for j in found[:_within(p, near[ci], start, i, eps2, found, n)]:
                    if core[j]:
                        attach[i] = j
                        break
                continue
            # union with the cores j > i within eps: they lie in the cell's own points after i
            # or in the later half of its neighbour cells (sorted keys: j > i exactly there)
            for m in range(27):
                cj = near[ci, m]
                if cj < 0:
                    break
                if cj < ci:
                    continue
                for j in range(i + 1 if cj == ci else start[cj], start[cj + 1]):
                    if not core[j]:
                        continue
                    d0, d1, d2 = p[j, 0] - p[i, 0], p[j, 1] - p[i, 1], p[j, 2] - p[i, 2]
                    if d0 * d0 + d1 * d1 + d2 * d2 <= eps2:
                        ra, rb = find_root(parent, i), find_root(parent, j)
                        if ra != rb:
                            parent[max(ra, rb)] = min(ra, rb)
    labels = np.full(n, -1, np.int64)
    ids = np.full(n, -1, np.int64)
    next_id = 0
    for i in range(n):
        r = i if core[i] else attach[i]
        if r < 0:
            continue
        while parent[r] != r:
            r = parent[r]
        if ids[r] < 0:
            ids[r] = next_id
            next_id += 1
        labels[i] = ids[r]
    return labels


def nearest_cluster(points: np.ndarray, labels: np.ndarray, candidates: Sequence[int],
                    near: Sequence[float]) -> int:
    """The candidate label whose points come closest to ``near`` [m]."""
    q = np.asarray(near, float)
    if q.shape != (3,) or not np.isfinite(q).all():
        raise InputError(f"'near' must be a finite point (x, y, z), got {near!r}")
    dist = [float(np.min(np.linalg.norm(points[labels == k] - q, axis=1))) for k in candidates]
    return int(candidates[int(np.argmin(dist))])


# ------------------------------------------------------------------------------------------------
# per-object steps


def estimate_normals(points: np.ndarray, radius: float, max_nn: int,
                     groups: np.ndarray | None = None, views: np.ndarray | None = None,
                     orient_neighbors: int = 15) -> np.ndarray:
    """Unit normals by local PCA (ball of ``radius`` [m], at most ``max_nn`` points), computed
    per view group and oriented towards that group's viewpoint; points of unknown view (group
    -1) are oriented along a spanning tree, then flipped so most point away from their centroid."""
    o3d = import_open3d()
    search = o3d.geometry.KDTreeSearchParamHybrid(radius=float(radius), max_nn=int(max_nn))
    g = np.full(len(points), -1) if groups is None else groups
    out = np.zeros_like(points)
    for k in np.unique(g):
        sel = g == k
        pc = _pcd(points[sel])
        pc.estimate_normals(search)
        if k >= 0:
            pc.orient_normals_towards_camera_location(np.asarray(views[k], float))
            out[sel] = np.asarray(pc.normals)
            continue
        if sel.sum() > orient_neighbors + 1:
            pc.orient_normals_consistent_tangent_plane(int(orient_neighbors))
        n = np.asarray(pc.normals)
        if np.sum(np.einsum("ij,ij->i", n, points[sel] - points[sel].mean(axis=0))) < 0:
            n = -n
        out[sel] = n
    return out


def smooth_points(points: np.ndarray, normals: np.ndarray, neighbors: int,
                  min_cos: float = 0.7, passes: int = 2, compiled: bool = True) -> np.ndarray:
    """Move each point along its normal onto the quadric height field h(u, v) = a + b u + c v
    + d u^2 + e u v + f v^2 fitted (least squares, in the tangent frame of its normal) to its
    ``neighbors`` nearest points whose normals agree (cosine > ``min_cos``): depth noise shrinks,
    a curved surface does not (a plane through the neighbours' mean would cut a thin tube's
    radius by its sagitta), and the two sides of a thin wall, whose normals are opposite, stay
    apart. Points with fewer than 8 agreeing neighbours use the plane through their mean.

    The heights h always come from the measured points; the tangent coordinates (u, v) of the
    second and later ``passes`` from the previous pass's smoothed points. On a curved surface a
    neighbour's noise along its normal also stretches its (u, v) (it sits on a larger or smaller
    offset surface), and that correlation biases one pass inwards on convex parts by about
    curvature x noise^2 (0.2 mm on a 6.5 mm tube at 1.2 mm noise); the smoothed coordinates no
    longer carry the neighbour's own noise. Unchanged if neighbors < 2. ``compiled`` False: the
    batched numpy definition (``_smooth_numpy``, for the tests) instead of the numba kernel."""
    from scipy.spatial import cKDTree  # noqa: PLC0415

    k = min(int(neighbors), len(points))
    if k < 2:
        return points
    _, idx = cKDTree(points).query(points, k)
    a = np.where(np.abs(normals[:, 0]) < 0.9, 0, 1)
    t = np.zeros_like(normals)
    t[np.arange(len(t)), a] = 1.0
    eu = np.cross(normals, t)
    eu /= np.linalg.norm(eu, axis=1, keepdims=True)
    ev = np.cross(normals, eu)
    if not compiled:
        return _smooth_numpy(points, normals, eu, ev, idx, float(min_cos), max(int(passes), 1))
    return _smooth_kernel(np.ascontiguousarray(points, np.float64),
                          np.ascontiguousarray(normals, np.float64), eu, ev,
                          np.ascontiguousarray(idx, np.int64), float(min_cos),
                          max(int(passes), 1))


def _smooth_numpy(points: np.ndarray, normals: np.ndarray, eu: np.ndarray, ev: np.ndarray,
                  idx: np.ndarray, min_cos: float, passes: int) -> np.ndarray:
    """``_smooth_kernel``'s fits as batched numpy (eigvalsh, solve): the definition it is
    tested against."""
    agree = np.einsum("ikj,ij->ik", normals[idx], normals) > min_cos  # includes the point itself
    w = agree.astype(np.float64)
    count = w.sum(axis=1)
    h = np.einsum("ikj,ij->ik", points[idx] - points[:, None, :], normals)
    plane = np.einsum("ik,ik->i", w, h) / count  # the mean's height: the plane fit
    frame = points
    for _ in range(passes):
        d = frame[idx] - frame[:, None, :]  # (N, k, 3) neighbours relative to the point
        u, v = np.einsum("ikj,ij->ik", d, eu), np.einsum("ikj,ij->ik", d, ev)
        scale = np.sqrt(np.einsum("ik,ik->i", w, u * u + v * v) / count)[:, None] + 1e-12
        u, v = u / scale, v / scale  # well-conditioned normal equations
        design = np.stack([np.ones_like(u), u, v, u * u, u * v, v * v], axis=2)  # (N, k, 6)
        weighted = design * w[:, :, None]
        ata = np.matmul(weighted.transpose(0, 2, 1), design)
        atb = np.matmul(weighted.transpose(0, 2, 1), h[:, :, None])[:, :, 0]
        offset = plane.copy()
        eig = np.linalg.eigvalsh(ata)  # ata is symmetric: its condition number from eigenvalues
        quad = (count >= 8) & (eig[:, 0] > 1e-8 * np.abs(eig[:, -1]))
        if quad.any():
            offset[quad] = np.linalg.solve(ata[quad], atb[quad][:, :, None])[:, 0, 0]
        frame = points + offset[:, None] * normals
    return frame


@njit(cache=True)
def _smooth_kernel(points: np.ndarray, normals: np.ndarray, eu: np.ndarray, ev: np.ndarray,
                   idx: np.ndarray, min_cos: float, passes: int) -> np.ndarray:
    """smooth_points' fits, point by point: the agreeing neighbours' heights h along the normal,
    the plane offset (their mean), then per pass the quadric in (u, v) scaled to unit RMS
    radius by least squares (normal equations, solved when at least 8 neighbours agree and
    they are well conditioned: smallest eigenvalue > 1e-8 x the largest)."""
    n, k = idx.shape
    h = np.empty((n, k))
    w = np.empty((n, k))
    count = np.empty(n)
    plane = np.empty(n)
    for i in range(n):
        c, sh = 0.0, 0.0
        for j in range(k):
            q = idx[i, j]
            agree = (normals[q, 0] * normals[i, 0] + normals[q, 1] * normals[i, 1]
                     + normals[q, 2] * normals[i, 2]) > min_cos
            w[i, j] = 1.0 if agree else 0.0
            h[i, j] = ((points[q, 0] - points[i, 0]) * normals[i, 0]
                       + (points[q, 1] - points[i, 1]) * normals[i, 1]
                       + (points[q, 2] - points[i, 2]) * normals[i, 2])
            if agree:
                c += 1.0
                sh += h[i, j]
        count[i] = c
        plane[i] = sh / c
    frame = points.copy()
    out = points.copy()
    u = np.empty(k)
    v = np.empty(k)
    ata = np.empty((6, 6))
    atb = np.empty(6)
    row = np.empty(6)
    sym = np.empty((6, 6))
    work = np.empty((6, 7))
    for _ in range(passes):
        for i in range(n):
            offset = plane[i]
            if count[i] >= 8:
                r2 = 0.0
                for j in range(k):
                    q = idx[i, j]
                    d0 = frame[q, 0] - frame[i, 0]
                    d1 = frame[q, 1] - frame[i, 1]
                    d2 = frame[q, 2] - frame[i, 2]
                    u[j] = d0 * eu[i, 0] + d1 * eu[i, 1] + d2 * eu[i, 2]
                    v[j] = d0 * ev[i, 0] + d1 * ev[i, 1] + d2 * ev[i, 2]
                    r2 += w[i, j] * (u[j] * u[j] + v[j] * v[j])
                scale = np.sqrt(r2 / count[i]) + 1e-12
                ata[:] = 0.0
                atb[:] = 0.0
                for j in range(k):
                    if w[i, j] == 0.0:
                        continue
                    uj, vj = u[j] / scale, v[j] / scale
                    row[0], row[1], row[2] = 1.0, uj, vj
                    row[3], row[4], row[5] = uj * uj, uj * vj, vj * vj
                    for a in range(6):
                        atb[a] += row[a] * h[i, j]
                        for b in range(6):
                            ata[a, b] += row[a] * row[b]
                if _surely_conditioned(ata, sym, row):
                    offset = _solve_first(ata, atb, work)
                else:
                    lo, hi = _eig_range(ata, sym)
                    if lo > 1e-8 * abs(hi):
                        offset = _solve_first(ata, atb, work)
            for c in range(3):
                out[i, c] = points[i, c] + offset * normals[i, c]
        frame[:] = out
    return out


@njit(cache=True)
def _surely_conditioned(a: np.ndarray, m: np.ndarray, x: np.ndarray) -> bool:
    """True when the symmetric 6 x 6 ``a`` is certainly positive definite with its smallest
    eigenvalue over 1e-8 x its largest, with a margin of 10 for rounding: lambda_min >= 1 /
    trace(a^-1) and lambda_max <= trace(a), trace(a^-1) being the squared Frobenius norm of
    L^-1 for the Cholesky factor L (``m``: 6 x 6 and ``x``: 6 scratch). False (a failed
    factorisation, or bounds too loose) decides nothing: the caller asks _eig_range. Far
    cheaper than Jacobi's rotations, and it agrees with them wherever it answers: their
    eigenvalues' rounding (~1e-15 x the matrix) is far inside the margin."""
    for j in range(6):  # a = L L^T, L in the lower triangle of m
        d = a[j, j]
        for k in range(j):
            d -= m[j, k] * m[j, k]
        if not d > 0.0:
            return False
        m[j, j] = np.sqrt(d)
        for i in range(j + 1, 6):
            s = a[i, j]
            for k in range(j):
                s -= m[i, k] * m[j, k]
            m[i, j] = s / m[j, j]
    trace, inv_trace = 0.0, 0.0
    for j in range(6):  # column j of L^-1 (zero above row j) by forward substitution
        trace += a[j, j]
        x[j] = 1.0 / m[j, j]
        inv_trace += x[j] * x[j]
        for i in range(j + 1, 6):
            s = 0.0
            for k in range(j, i):
                s -= m[i, k] * x[k]
            x[i] = s / m[i, i]
            inv_trace += x[i] * x[i]
    return 1.0 / inv_trace > 1e-7 * trace


@njit(cache=True)
def _eig_range(a: np.ndarray, m: np.ndarray) -> tuple[float, float]:
    """Smallest and largest eigenvalue of the symmetric 6 x 6 matrix ``a`` (cyclic Jacobi
    rotations until the off-diagonal part is below 1e-15 of the matrix; ``m``: scratch)."""
    m[:] = a
    total = 0.0
    for p in range(6):
        for q in range(6):
            total += m[p, q] * m[p, q]
    for _ in range(50):
        off = 0.0
        for p in range(6):
            for q in range(p + 1, 6):
                off += m[p, q] * m[p, q]
        if off <= 1e-30 * total:
            break
        for p in range(6):
            for q in range(p + 1, 6):
                if m[p, q] == 0.0:
                    continue
                theta = (m[q, q] - m[p, p]) / (2.0 * m[p, q])
                t = (1.0 if theta >= 0.0 else -1.0) / (abs(theta) + np.sqrt(theta * theta + 1.0))
                c = 1.0 / np.sqrt(t * t + 1.0)
                s = t * c
                for r in range(6):  # columns p, q
                    mrp, mrq = m[r, p], m[r, q]
                    m[r, p] = c * mrp - s * mrq
                    m[r, q] = s * mrp + c * mrq
                for r in range(6):  # rows p, q
                    mpr, mqr = m[p, r], m[q, r]
                    m[p, r] = c * mpr - s * mqr
                    m[q, r] = s * mpr + c * mqr
    lo, hi = m[0, 0], m[0, 0]
    for p in range(1, 6):
        lo, hi = min(lo, m[p, p]), max(hi, m[p, p])
    return lo, hi


@njit(cache=True)
def _solve_first(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> float:
    """x[0] of a x = b for a 6 x 6 ``a`` (Gaussian elimination, partial pivoting; ``w``: 6 x 7
    scratch)."""
    for r in range(6):
        for c in range(6):
            w[r, c] = a[r, c]
        w[r, 6] = b[r]
    for c in range(6):
        piv = c
        for r in range(c + 1, 6):
            if abs(w[r, c]) > abs(w[piv, c]):
                piv = r
        if piv != c:
            for j in range(7):
                w[c, j], w[piv, j] = w[piv, j], w[c, j]
        for r in range(c + 1, 6):
            f = w[r, c] / w[c, c]
            for j in range(c, 7):
                w[r, j] -= f * w[c, j]
    x = np.zeros(6)
    for r in range(5, -1, -1):
        acc = w[r, 6]
        for j in range(r + 1, 6):
            acc -= w[r, j] * x[j]
        x[r] = acc / w[r, r]
    return x[0]


def _plane_basis(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(normal, a)
    u /= np.linalg.norm(u)
    return u, np.cross(normal, u)


def footprint_cells(uv: np.ndarray, cell: float, close_cells: int,
                    cover: np.ndarray | None = None) -> np.ndarray:
    """Centres (K, 2) [m] of a footprint: the grid cells (edge ``cell``) holding 2-D points
    ``uv``, morphologically closed over ``close_cells`` cells, with enclosed holes filled where
    ``cover`` (2-D points: the whole object seen from above) lies over them (all holes without
    ``cover``). A hole nothing covers is seen through (a torus lying flat) and stays open."""
    from scipy import ndimage  # noqa: PLC0415

    pad = close_cells + 2
    origin = uv.min(axis=0) - pad * cell
    ij = np.floor((uv - origin) / cell).astype(np.int64)
    grid = np.zeros(tuple(ij.max(axis=0) + pad + 1), bool)
    grid[ij[:, 0], ij[:, 1]] = True
    if close_cells > 0:
        grid = ndimage.binary_closing(grid, iterations=close_cells)
    filled = ndimage.binary_fill_holes(grid)
    if cover is not None:
        cij = np.floor((cover - origin) / cell).astype(np.int64)
        cij = cij[np.all((cij >= 0) & (cij < grid.shape), axis=1)]
        over = np.zeros_like(grid)
        over[cij[:, 0], cij[:, 1]] = True
        over = ndimage.binary_closing(over, iterations=max(close_cells, 1))
        filled = grid | (filled & over)
    return (np.argwhere(filled) + 0.5) * cell + origin


def bottom_closure(points: np.ndarray, normals: np.ndarray, plane: Plane, band: float,
                   depth: float, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Oriented points that close an object where it stands on the table: its footprint (points
    within ``band`` [m] above the plane, projected, closed and filled where the object covers it)
    as a cap ``depth`` [m] below the plane facing down, and the low walls (points in the band
    with a mostly horizontal normal) extended down to the cap, ``cell`` [m] apart. The
    reconstruction closes the object there and the cut at the plane keeps what is above."""
    up = plane.normal
    h = plane.height(points)
    low = h <= band
    if low.sum() < 3:
        return np.zeros((0, 3)), np.zeros((0, 3))
    u, v = _plane_basis(up)
    base = points[low] - h[low, None] * up  # projections onto the plane
    centres = footprint_cells(np.stack([base @ u, base @ v], axis=1), cell,
                              close_cells=max(1, int(round(band / cell))),
                              cover=np.stack([points @ u, points @ v], axis=1))
    on_plane = -plane.offset * up  # the plane point nearest the origin: orthogonal to u and v
    out_p = [on_plane + centres[:, :1] * u + centres[:, 1:] * v - depth * up]
    out_n = [np.tile(-up, (len(centres), 1))]
    horiz = normals[low] - (normals[low] @ up)[:, None] * up
    length = np.linalg.norm(horiz, axis=1)
    side = length > 0.5
    if side.any():
        pb, nb, hb = base[side], horiz[side] / length[side, None], h[low][side]
        for s in np.arange(-depth, float(hb.max()), cell):
            sel = hb > s + 0.5 * cell
            out_p.append(pb[sel] + s * up)
            out_n.append(nb[sel])
    return np.vstack(out_p), np.vstack(out_n)


def cloud_noise(points: np.ndarray, groups: np.ndarray | None = None,
                neighbors: int = 16, samples: int = 2000) -> tuple[float, float]:
    """(noise, spacing) [m] of an object's points: the median RMS distance of each point's
    ``neighbors`` nearest points of the same view from their least-squares plane (the depth noise
    left after voxel averaging; the two sides of a thin wall come from different views and do
    not inflate it), and the median distance to the nearest point; over at most ``samples``
    points per view."""
    from scipy.spatial import cKDTree  # noqa: PLC0415

    g = np.zeros(len(points), np.int64) if groups is None else np.asarray(groups)
    rms, nn = [], []
    for k in np.unique(g):
        p = points[g == k]
        if len(p) <= neighbors:
            continue
        q = p[point_budget(len(p), samples)]  # a median needs no more
        d, idx = cKDTree(p).query(q, neighbors)
        q = p[idx] - p[idx].mean(axis=1, keepdims=True)
        cov = np.einsum("nki,nkj->nij", q, q) / neighbors
        rms.append(np.sqrt(np.maximum(np.linalg.eigvalsh(cov)[:, 0], 0.0)))
        nn.append(d[:, 1])
    if not rms:
        return 0.0, 0.0
    return float(np.median(np.concatenate(rms))), float(np.median(np.concatenate(nn)))


def reconstruction_cell(noise: float, spacing: float, extent: float, params: Params) -> float:
    """Poisson cell size [m]: ``perception.resolution`` when non-zero, else from the cloud (as
    fine as its point spacing supports and no finer than its noise resolves: the larger of 1.5 x
    spacing and 1.5 x noise); never finer than the object's ``extent`` [m] / 2^poisson_depth."""
    fixed = float(params["perception.resolution"])
    cell = fixed if fixed > 0 else max(1.5 * spacing, 1.5 * noise, 1e-4)
    return max(cell, 1.1 * extent / 2 ** int(params["perception.poisson_depth"]))


def poisson_depth(points: np.ndarray, resolution: float, max_depth: int,
                  slack: float = 0.0) -> int:
    """Octree depth whose cells are at most ``resolution`` [m] over the points' extent (x 1.1);
    with ``slack`` > 0 the depth one coarser is taken when its cell is at most (1 + slack) x
    ``resolution`` (each level costs about 1.5 x the time: a cell a few per cent over the target
    does not need one)."""
    extent = float(np.max(points.max(axis=0) - points.min(axis=0))) * 1.1
    levels = math.log2(max(extent / resolution, 1.0))
    depth = math.ceil(levels)
    if depth - levels > 1.0 - math.log2(1.0 + slack):
        depth -= 1
    return int(min(max_depth, max(5, depth)))


def poisson_scale(points: np.ndarray, resolution: float, depth: int) -> float:
    """Poisson's ``scale`` (its cube's edge over the points' extent) whose cells at ``depth``
    are ``resolution`` [m]; at least 1.1 (the cube holds the points with a margin). The depth
    is a power of two: the cube, not a finer depth, takes up the rest, so the cells are the
    reconstruction cell rather than up to 2 x finer (4 x the faces, for decimation to undo)."""
    extent = float(np.max(points.max(axis=0) - points.min(axis=0)))
    return max(1.1, resolution * 2 ** int(depth) / max(extent, 1e-12))


def poisson(points: np.ndarray, normals: np.ndarray, depth: int,
            density_quantile: float = 0.0, scale: float = 1.1) -> tuple[np.ndarray, np.ndarray]:
    """Screened Poisson surface at octree ``depth`` in a cube ``scale`` x the points' extent.
    With ``density_quantile`` > 0 the vertices whose point density is below that quantile are
    trimmed (this opens the surface)."""
    o3d = import_open3d()
    mesh, dens = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(
        _pcd(points, normals), depth=int(depth), scale=float(scale), linear_fit=False,
        n_threads=1)
    if density_quantile > 0:
        dens = np.asarray(dens)
        mesh.remove_vertices_by_mask(dens < np.quantile(dens, density_quantile))
    return _largest_manifold_part(mesh)


def grid_poisson(points: np.ndarray, normals: np.ndarray, cell: float, thicken: float = 0.0
                 ) -> tuple[np.ndarray, np.ndarray, float, tuple[np.ndarray, np.ndarray] | None]:
    """Poisson's indicator on a regular grid of ``cell`` [m] (coarser if the grid would exceed
    implicit.MAX_NODES) and its level surface (perception.implicit), the piece of largest area:
    (vertices, faces, the cell used, the thickened surface). With ``thicken`` > 0 the last is
    the level surface of the same indicator ``thicken`` (in units of its jump across the
    surface) further out, the solid thickened (its largest piece); else None."""
    values, origin, cell = grid_indicator(points, normals, cell)
    v, f = grid_surface(values, origin, cell)
    return v, f, cell, grid_surface(values, origin, cell, thicken) if thicken > 0 else None


def grid_indicator(points: np.ndarray, normals: np.ndarray, cell: float
                   ) -> tuple[np.ndarray, np.ndarray, float]:
    """Poisson's indicator minus its level (implicit.indicator) on a regular grid of ``cell``
    [m], coarser if the grid would exceed implicit.MAX_NODES: (values, origin [m], the cell
    used [m])."""
    cell = implicit.fitting_cell(points, cell)
    values, origin = implicit.indicator(points, normals, cell)
    return values, origin, cell


def grid_surface(values: np.ndarray, origin: np.ndarray, cell: float, level: float = 0.0
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The piece of largest area of the level set ``values`` = ``level`` (grid_indicator's
    output; a positive level thickens the solid): vertices [m], faces."""
    from ..mesh.prepare import face_components, largest_component  # noqa: PLC0415

    v, f = implicit.level_surface(values, origin, cell, level)
    if len(f):
        v, f = largest_component(v, f, face_components(f, len(v))[1])
    return v, f


def _largest_manifold_part(mesh: Any) -> tuple[np.ndarray, np.ndarray]:
    """The largest connected part of an open3d mesh, welded, with the faces of edges shared by
    more than two faces removed (the holes this leaves are capped later)."""
    mesh.remove_duplicated_vertices()
    faces = np.asarray(mesh.triangles, np.int64)
    if len(faces) and _closed_and_oriented(faces):  # Poisson's usual output: nothing to remove
        mesh.remove_unreferenced_vertices()
        return np.asarray(mesh.vertices), np.asarray(mesh.triangles, np.int64)
    clean = _one_clean_piece(faces) if len(faces) else None
    if clean is not None:  # open3d's clean-up would only remove non-manifold edges, if any
        if clean:
            mesh.remove_non_manifold_edges()
        mesh.remove_unreferenced_vertices()
        return np.asarray(mesh.vertices), np.asarray(mesh.triangles, np.int64)
    mesh.remove_degenerate_triangles()
    mesh.remove_duplicated_triangles()
    labels, sizes, _ = mesh.cluster_connected_triangles()
    labels, sizes = np.asarray(labels), np.asarray(sizes)
    if len(sizes) > 1:
        mesh.remove_triangles_by_mask(labels != int(np.argmax(sizes)))
    mesh.remove_non_manifold_edges()
    mesh.remove_unreferenced_vertices()
    return np.asarray(mesh.vertices), np.asarray(mesh.triangles, np.int64)


def _one_clean_piece(faces: np.ndarray) -> bool | None:
    """Whether ``faces`` has edges shared by more than two faces, when it has no degenerate face
    (a vertex twice), no two faces on the same three vertices and forms one piece through shared
    edges; None otherwise. Where it answers, open3d's removal of degenerate and duplicated
    triangles and of all but the largest edge-connected cluster would change nothing (a mug
    scan's Poisson surface with a few open edges: 0.08 s of open3d's clustering), nor its
    non-manifold edge removal when the answer is False."""
    from scipy.sparse import coo_matrix  # noqa: PLC0415
    from scipy.sparse.csgraph import connected_components  # noqa: PLC0415

    f = np.asarray(faces, np.int64)
    n = int(f.max()) + 1
    if n >= 2 ** 21 or _any_degenerate(f):  # the face keys below stay < 2^63 for n < 2^21
        return None
    tri = np.sort(f, axis=1)
    tri_key = np.sort((tri[:, 0] * n + tri[:, 1]) * n + tri[:, 2])
    if np.any(tri_key[1:] == tri_key[:-1]):
        return None
    a, b = f.reshape(-1), f[:, [1, 2, 0]].reshape(-1)  # edge 3 i + j belongs to face i
    key = np.minimum(a, b) * n + np.maximum(a, b)
    order = np.argsort(key, kind="stable")
    same = key[order][1:] == key[order][:-1]
    face = order // 3
    g = coo_matrix((np.ones(int(same.sum())), (face[:-1][same], face[1:][same])),
                   shape=(len(f), len(f)))
    if connected_components(g, directed=False)[0] != 1:
        return None
    return bool(np.any(same[1:] & same[:-1]))  # three faces or more on one edge


def ball_pivoting(points: np.ndarray, normals: np.ndarray,
                  spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Ball-pivoting triangulation with radii 1.5, 3 and 6 x ``spacing`` [m]; usually open where
    the sampling is sparse or noisy (such holes are refused later)."""
    o3d = import_open3d()
    radii = o3d.utility.DoubleVector([1.5 * spacing, 3.0 * spacing, 6.0 * spacing])
    mesh = o3d.geometry.TriangleMesh.create_from_point_cloud_ball_pivoting(
        _pcd(points, normals), radii)
    return _largest_manifold_part(mesh)


def open_half_edges(faces: np.ndarray) -> np.ndarray:
    """(K, 2) half-edges a->b of ``faces`` without a twin b->a (the boundary)."""
    he = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    if len(he) == 0:
        return he
    twins, _ = _half_edge_counts(he[:, 0].copy(), he[:, 1].copy(), int(faces.max()) + 1)
    return he[twins == 0]


@njit(cache=True)
def _half_edge_counts(a: np.ndarray, b: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Per half-edge a[i] -> b[i] (vertex ids < n): how many half-edges run b[i] -> a[i] (its
    twins) and how many run a[i] -> b[i] (itself included), from the half-edges bucketed by
    their first vertex (a sort of the pair keys and a binary search per twin cost 10 x more)."""
    m = len(a)
    start = np.zeros(n + 1, np.int64)
    for i in range(m):
        start[a[i] + 1] += 1
    for v in range(n):
        start[v + 1] += start[v]
    fill = start[:-1].copy()
    head = np.empty(m, np.int64)
    for i in range(m):
        head[fill[a[i]]] = b[i]
        fill[a[i]] += 1
    twins = np.zeros(m, np.int64)
    same = np.zeros(m, np.int64)
    for i in range(m):
        x, y = a[i], b[i]
        for s in range(start[y], start[y + 1]):
            if head[s] == x:
                twins[i] += 1
        for s in range(start[x], start[x + 1]):
            if head[s] == y:
                same[i] += 1
    return twins, same


def simple_boundary(faces: np.ndarray, rounds: int = 10) -> np.ndarray:
    """Faces without those around boundary vertices where holes touch (two open edges leave
    the vertex), repeated until every hole has a simple outline."""
    for _ in range(rounds):
        start = open_half_edges(faces)[:, 0]
        uniq, count = np.unique(start, return_counts=True)
        bad = uniq[count > 1]
        if len(bad) == 0:
            break
        faces = faces[~np.isin(faces, bad).any(axis=1)]
    return faces


def boundary_loops(faces: np.ndarray) -> list[np.ndarray]:
    """Loops of boundary half-edges (a->b without a twin b->a), each in its faces' direction.
    InputError if boundary loops touch (a vertex with two outgoing boundary edges)."""
    open_he = open_half_edges(faces)
    if len(open_he) == 0:
        return []
    if len(np.unique(open_he[:, 0])) != len(open_he):
        raise InputError("the mesh boundary touches itself (a vertex with two open edges)")
    nxt = dict(zip(open_he[:, 0].tolist(), open_he[:, 1].tolist()))
    loops = []
    while nxt:
        start, cur = nxt.popitem()
        loop = [start]
        while cur != start:
            loop.append(cur)
            if cur not in nxt:
                raise InputError("the mesh boundary has an open chain of edges")
            cur = nxt.pop(cur)
        loops.append(np.array(loop, np.int64))
    return loops


def ear_clip(uv: np.ndarray) -> np.ndarray:
    """Triangles (M, 3) of indices into a simple polygon ``uv`` (n, 2), wound like the polygon.
    InputError if it cannot be triangulated (self-intersecting outline)."""
    n = len(uv)
    area2 = float(np.sum(uv[:, 0] * np.roll(uv[:, 1], -1) - np.roll(uv[:, 0], -1) * uv[:, 1]))
    p = uv * (1.0 if area2 >= 0 else -1.0, 1.0)  # mirrored to counter-clockwise if needed
    scale = float(np.max(np.ptp(p, axis=0))) or 1.0
    eps = 1e-12 * scale * scale
    tris = _ear_clip_kernel(np.ascontiguousarray(p, np.float64), eps)
    if len(tris) == 0 and n >= 3:
        raise InputError("cannot triangulate a cap: its outline is degenerate or intersects "
                         "itself")
    return tris


@njit(cache=True)
def _ear_clip_kernel(p: np.ndarray, eps: float) -> np.ndarray:
    """ear_clip on a counter-clockwise polygon: each vertex in turn is cut off when it is a
    convex corner (turn > ``eps``) whose triangle holds no other vertex of the polygon (vertices
    at the corners' positions, a bridge's copies, do not count); (0, 3) when a full round finds
    no ear."""
    n = len(p)
    idx = np.arange(n)
    k = n
    tris = np.empty((max(n - 2, 0), 3), np.int64)
    t = 0
    misses = 0
    i = 0
    while k > 3:
        ia, ib, ic = idx[(i - 1) % k], idx[i % k], idx[(i + 1) % k]
        ax, ay, bx, by, cx, cy = p[ia, 0], p[ia, 1], p[ib, 0], p[ib, 1], p[ic, 0], p[ic, 1]
        ear = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax) > eps
        if ear:
            for m in range(k):
                r = idx[m]
                if r == ia or r == ib or r == ic:
                    continue
                qx, qy = p[r, 0], p[r, 1]
                if (qx == ax and qy == ay) or (qx == bx and qy == by) or (qx == cx and qy == cy):
                    continue
                d1 = (bx - ax) * (qy - ay) - (by - ay) * (qx - ax)
                d2 = (cx - bx) * (qy - by) - (cy - by) * (qx - bx)
                d3 = (ax - cx) * (qy - cy) - (ay - cy) * (qx - cx)
                if d1 > -eps and d2 > -eps and d3 > -eps:
                    ear = False
                    break
        if ear:
            tris[t, 0], tris[t, 1], tris[t, 2] = ia, ib, ic
            t += 1
            j = i % k
            idx[j:k - 1] = idx[j + 1:k]
            k -= 1
            i = (i - 1) % k
            misses = 0
            continue
        misses += 1
        if misses > k:  # a full round without an ear: the outline crosses itself
            return np.empty((0, 3), np.int64)
        i = (i + 1) % k
    if k == 3:
        tris[t, 0], tris[t, 1], tris[t, 2] = idx[0], idx[1], idx[2]
    return tris


def _inside(pt: np.ndarray, poly: np.ndarray) -> bool:
    """Even-odd test of a 2-D point against a polygon (n, 2)."""
    a, b = poly, np.roll(poly, -1, axis=0)
    cross = (a[:, 1] > pt[1]) != (b[:, 1] > pt[1])
    with np.errstate(divide="ignore", invalid="ignore"):
        x = a[:, 0] + (pt[1] - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
    return bool(np.sum(cross & (x > pt[0])) % 2)


def _crosses(p: np.ndarray, q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Whether segment p-q properly crosses each segment a[i]-b[i] (2-D; shared ends do not
    count)."""
    def orient(x, y, z):
        return (y[..., 0] - x[..., 0]) * (z[..., 1] - x[..., 1]) - \
            (y[..., 1] - x[..., 1]) * (z[..., 0] - x[..., 0])
    d1, d2 = orient(a, b, p[None]), orient(a, b, q[None])
    d3, d4 = orient(p[None], q[None], a), orient(p[None], q[None], b)
    return (d1 * d2 < 0) & (d3 * d4 < 0)


def bridged_outlines(uv: list[np.ndarray]) -> list[np.ndarray]:
    """Group 2-D loops into outer outlines and the holes inside them (even-odd nesting) and join
    each hole to its outline by a bridge (two coincident edges from the hole's vertex of largest
    u to the nearest outline vertex the segment reaches without crossing an edge): one polygon
    per outline, as indices (into the concatenated loops) that ear clipping can triangulate."""
    starts = np.cumsum([0] + [len(x) for x in uv])
    depth = [sum(_inside(uv[i][0], uv[j]) for j in range(len(uv)) if j != i)
             for i in range(len(uv))]
    out = []
    for i in [k for k in range(len(uv)) if depth[k] % 2 == 0]:
        holes = [k for k in range(len(uv)) if depth[k] == depth[i] + 1
                 and _inside(uv[k][0], uv[i])]
        poly = list(range(starts[i], starts[i + 1]))
        pts = np.vstack(uv)
        for k in sorted(holes, key=lambda k: -uv[k][:, 0].max()):
            hole = list(range(starts[k], starts[k + 1]))
            m = int(np.argmax(uv[k][:, 0]))
            M = pts[hole[m]]
            edges_a = np.vstack([pts[poly], *[uv[h] for h in holes]])
            edges_b = np.vstack([pts[np.roll(poly, -1)], *[np.roll(uv[h], -1, axis=0)
                                                           for h in holes]])
            order = np.argsort(np.linalg.norm(pts[poly] - M, axis=1))
            j = int(order[0])
            for j in order.tolist():
                if not np.any(_crosses(M, pts[poly[j]], edges_a, edges_b)):
                    break
            ring = hole[m:] + hole[:m]
            poly = poly[:j + 1] + ring + [ring[0]] + poly[j:]
        out.append(np.asarray(poly, np.int64))
    return out


def cap_loops(vertices: np.ndarray, faces: np.ndarray, loops: Sequence[np.ndarray],
              normal: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Vertices and faces plus flat caps over ``loops`` that lie in a plane of the given
    ``normal`` (holes inside an outline are bridged to it: a flat torus's cut is an annulus; cap
    faces run against the loops, so every open edge gets its twin), and how many outlines were
    closed by fans around their loops' centroids instead: an outline that ear clipping cannot
    triangulate (degenerate or crossing itself) still gets a closed cap."""
    u, v = _plane_basis(np.asarray(normal, float))
    loops = [np.asarray(lp, np.int64) for lp in loops]
    if not loops:
        return vertices, faces, 0
    uv = [np.stack([vertices[lp] @ u, vertices[lp] @ v], axis=1) for lp in loops]
    ids = np.concatenate(loops)
    pts = np.vstack(uv)
    caps = [faces]
    fans: list[np.ndarray] = []
    starts = np.cumsum([0] + [len(x) for x in loops])
    for poly in bridged_outlines(uv):
        try:
            caps.append(ids[poly][ear_clip(pts[poly])][:, ::-1])
        except InputError:
            fans += [loops[i] for i in range(len(loops)) if np.isin(starts[i], poly)]
    faces = np.vstack(caps)
    if fans:
        vertices, faces = fan_caps(vertices, faces, fans)
    return vertices, faces, len(fans)


def fan_caps(vertices: np.ndarray, faces: np.ndarray,
             loops: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Close each loop with a fan around a new vertex at its centroid (any outline, planar or
    not); returns the new vertices and faces."""
    new_v, new_f = [vertices], [faces]
    n = len(vertices)
    for loop in loops:
        centre = n + len(new_v) - 1
        new_v.append(vertices[loop].mean(axis=0)[None, :])
        nxt = np.roll(loop, -1)
        new_f.append(np.stack([nxt, loop, np.full(len(loop), centre)], axis=1))
    return np.vstack(new_v), np.vstack(new_f)


def cut_at_plane(vertices: np.ndarray, faces: np.ndarray,
                 plane: Plane) -> tuple[np.ndarray, np.ndarray, int]:
    """Keep the part above the support plane and close each cut with a flat cap on the plane
    (cap_loops: ear clipping, a fan where that fails); returns vertices, faces and the number
    of fans. Other open boundaries are left as they are."""
    import trimesh  # noqa: PLC0415
    from trimesh.intersections import slice_faces_plane  # noqa: PLC0415 (pure numpy)

    origin = -plane.offset * plane.normal
    v, f, _ = slice_faces_plane(np.asarray(vertices, float), np.asarray(faces, np.int64),
                                plane_normal=plane.normal, plane_origin=origin)
    if len(f) == 0:
        raise InputError("the reconstructed object lies entirely below the support plane")
    m = trimesh.Trimesh(v, f, process=True)  # welds the cut points shared by two faces
    v, f = np.asarray(m.vertices), simple_boundary(np.asarray(m.faces, np.int64))
    tol = 1e-7 * max(float(np.max(np.ptp(v, axis=0))), 1e-9)
    on_plane = [lp for lp in boundary_loops(f) if np.all(np.abs(plane.height(v[lp])) < tol)]
    return cap_loops(v, f, on_plane, plane.normal)


def decimate(vertices: np.ndarray, faces: np.ndarray,
             max_faces: int) -> tuple[np.ndarray, np.ndarray]:
    """Quadric-error decimation to at most ``max_faces`` faces (unchanged if already below), by
    open3d: on a mug scan fast_simplification's result (prepare.quadric_decimate) gave a solid
    homology basis that could not be verified, open3d's did on that scan and two others."""
    if max_faces <= 0 or len(faces) <= max_faces:
        return vertices, faces
    o3d = import_open3d()
    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(vertices),
                                  o3d.utility.Vector3iVector(faces.astype(np.int32)))
    m = m.simplify_quadric_decimation(target_number_of_triangles=int(max_faces))
    m.remove_degenerate_triangles()
    m.remove_duplicated_triangles()
    m.remove_unreferenced_vertices()
    return np.asarray(m.vertices), np.asarray(m.triangles, np.int64)


def _any_degenerate(f: np.ndarray) -> bool:
    """Whether a face of ``f`` (m, 3) names a vertex twice."""
    return bool(np.any((f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])))


def _closed_and_oriented(faces: np.ndarray) -> bool:
    """True when every half-edge of ``faces`` has exactly one twin running the other way, no
    face is degenerate and the faces form one connected piece."""
    from scipy.sparse import coo_matrix  # noqa: PLC0415
    from scipy.sparse.csgraph import connected_components  # noqa: PLC0415

    f = np.asarray(faces, np.int64)
    if _any_degenerate(f):
        return False
    n = int(f.max()) + 1
    a = f.reshape(-1)
    b = f[:, [1, 2, 0]].reshape(-1)
    twins, same = _half_edge_counts(np.ascontiguousarray(a), np.ascontiguousarray(b), n)
    if np.any(same != 1) or np.any(twins == 0):  # a repeated half-edge, or one without a twin
        return False
    g = coo_matrix((np.ones(len(a)), (a, b)), shape=(n, n))
    used = np.flatnonzero(np.bincount(a, minlength=n))  # np.unique(a), without a sort
    count, label = connected_components(g, directed=False)
    return len(np.unique(label[used])) == 1


def closed_manifold(vertices: np.ndarray, faces: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Weld, drop degenerate faces, keep the largest component, close planar holes, orient
    outwards, and check that the result is one closed, consistently oriented 2-manifold;
    InputError names what fails."""
    import trimesh  # noqa: PLC0415

    notes: list[str] = []
    if len(faces) and _closed_and_oriented(faces):  # the usual case after Poisson: nothing to do
        v = np.asarray(vertices, np.float64)
        f = np.asarray(faces, np.int64)
        tri = v[f]
        volume = float(np.einsum("ij,ij->", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])))
        return v, (f if volume > 0 else f[:, ::-1].copy()), notes
    m = trimesh.Trimesh(vertices, faces, process=True, validate=True)
    if len(m.faces) == 0:
        raise InputError("reconstruction produced no faces")
    parts = m.split(only_watertight=False)
    if len(parts) > 1:
        m = max(parts, key=lambda q: q.area)
        notes.append(f"reconstruction had {len(parts)} components; kept the largest")
    edges, edge_of_face, used = np.unique(m.edges_sorted, axis=0, return_inverse=True,
                                          return_counts=True)
    if np.any(used > 2):  # drop the faces on such edges; the holes left are capped below
        bad_face = (used[edge_of_face.reshape(-1)] > 2).reshape(-1, 3).any(axis=1)
        m = trimesh.Trimesh(m.vertices, np.asarray(m.faces)[~bad_face], process=True)
        notes.append(f"removed {int(bad_face.sum())} faces on edges shared by more than two")
    if not m.is_watertight:
        faces = simple_boundary(np.asarray(m.faces, np.int64))
        loops = boundary_loops(faces)
        m = trimesh.Trimesh(*fan_caps(np.asarray(m.vertices), faces, loops), process=True)
        notes.append(f"closed {len(loops)} holes (unseen or trimmed surface) with fans")
        parts = m.split(only_watertight=False)  # trimming touching holes may cut pieces off
        if len(parts) > 1:
            m = max(parts, key=lambda q: q.area)
    trimesh.repair.fix_normals(m)
    problems = []
    if not m.is_watertight:
        problems.append("it is not closed")
    if not m.is_winding_consistent:
        problems.append("its faces cannot be oriented consistently")
    if problems:
        raise InputError("reconstructed mesh is unusable: " + " and ".join(problems))
    if m.volume < 0:
        m.invert()
    return np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64), notes


def as_surface(vertices: np.ndarray, faces: np.ndarray) -> Any:
    """The planner's Surface of a reconstructed mesh [m] (prepare.prepare_mesh without a face
    budget: pinch vertices, where separate sheets touch, are split); InputError if it is no closed
    2-manifold."""
    from ..model.errors import MeshError  # noqa: PLC0415
    from ..mesh.prepare import prepare_mesh  # noqa: PLC0415

    try:
        surface, _ = prepare_mesh(vertices, faces, Params().replace(max_faces=0))
    except MeshError as exc:
        raise InputError(f"reconstructed mesh is unusable: {exc}; try a larger "
                         f"perception.resolution or perception.voxel_size") from None
    return surface


# ------------------------------------------------------------------------------------------------
# topology: tunnels the noise allows, handles the cloud shows, parts it did not see


@dataclass
class Handle:
    """One handle of the reconstruction: its shortest non-separating loop (``length`` [m],
    ``centre`` [m]) and what was decided: "removed" (shorter than the noise allows a real handle
    to be: cut along the loop and filled), "kept", or "unresolved" (the cloud does not show it:
    part of its loop was not observed)."""

    length: float
    centre: np.ndarray
    status: str

    def to_dict(self) -> dict[str, Any]:
        return {"loop_length": float(self.length), "centre": [float(x) for x in self.centre],
                "status": self.status}


def cut_and_fill(vertices: np.ndarray, faces: np.ndarray, loop: np.ndarray,
                 shift: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """Cut a closed oriented manifold along a simple edge loop (vertex ids in order) and close
    both sides with fans: a non-separating loop's handle is removed (genus - 1). The faces left
    of the loop get copies of the loop's vertices; each side's loop vertex moves ``shift`` of the
    way to the centroid of its side's faces around it, so the two sides stay apart (a weld would
    join them again)."""
    n = len(vertices)
    loop = np.asarray(loop, np.int64)
    # the half-edges leaving the loop's vertices, and the faces round each: all the walk needs
    he_face: dict[tuple[int, int], int] = {}
    fan: dict[int, list[int]] = {}
    rows, cols = np.nonzero(np.isin(faces, loop))
    for f, a, b in zip(rows.tolist(), faces[rows, cols].tolist(),
                       faces[rows, (cols + 1) % 3].tolist()):
        he_face[(a, b)] = f
        fan.setdefault(a, []).append(f)
    new_faces = faces.copy()
    v = np.vstack([vertices, vertices[loop]])
    centres = vertices[faces].mean(axis=1)
    m = len(loop)
    for i in range(m):
        prev, cur, nxt = int(loop[i - 1]), int(loop[i]), int(loop[(i + 1) % m])
        f = he_face[(cur, nxt)]
        left = []
        for _ in range(len(faces)):
            row = faces[f]
            j = int(np.flatnonzero(row == cur)[0])
            new_faces[f, j] = n + i
            left.append(f)
            incoming = int(row[(j + 2) % 3])  # the face's half-edge incoming -> cur
            if incoming == prev:
                break
            f = he_face[(cur, incoming)]
        right = np.setdiff1d(np.array(fan[cur], np.int64), left)
        v[n + i] += shift * (centres[left].mean(axis=0) - vertices[cur])
        v[cur] += shift * (centres[right].mean(axis=0) - vertices[cur])
    return fan_caps(v, new_faces, boundary_loops(new_faces))


def shortest_loops(surface: Any, roots: int = 16) -> list[tuple[float, np.ndarray]]:
    """Short non-separating edge loops (length [m], vertex ids), shortest first, at most one per
    root: through each of ``roots`` vertices spread over the surface (farthest-point sampling),
    the shortest loop of non-zero class in H1(surface; Z2), i.e. the shortest lasso
    root ~> u -> v ~> root over the edges uv outside the root's shortest-path tree whose lasso
    crosses the dual loops of one tree-cotree decomposition (homology.tree_cotree, after
    Erickson & Har-Peled) an odd number of times, with its tail dropped. One decomposition's
    dual loops serve every root: a closed path's crossing parities with them are its class."""
    from scipy.sparse.csgraph import dijkstra  # noqa: PLC0415

    from ..cage.homology import (edge_graph, lasso_codes, simple_cycle,  # noqa: PLC0415
                                 tree_cotree)

    V, E = surface.vertices, surface.edges
    w = np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1)
    # the roots: Euclidean farthest-point sampling from the vertex farthest from the centroid
    picks = [int(np.argmax(np.linalg.norm(V - V.mean(axis=0), axis=1)))]
    far = np.full(len(V), np.inf)
    for _ in range(min(roots, len(V)) - 1):
        far = np.minimum(far, np.linalg.norm(V - V[picks[-1]], axis=1))
        picks.append(int(np.argmax(far)))
    base = tree_cotree(surface, picks[0])
    if len(base.leftover) == 0:
        return []
    dist, pred = dijkstra(edge_graph(surface), directed=False, indices=picks,
                          return_predecessors=True)
    pred = pred.astype(np.int64)
    pred[pred < 0] = -1
    found: dict[bytes, tuple[float, np.ndarray]] = {}
    for k, root in enumerate(picks):
        d, pr = dist[k], pred[k]
        # the decomposition's own tree (k = 0): its edges cross no dual loop
        code = base.code if k == 0 else lasso_codes(surface, base, root, pr)
        cand = np.flatnonzero(code.any(axis=1))
        e = int(cand[np.argmin(d[E[cand, 0]] + d[E[cand, 1]] + w[cand])])
        cyc = np.asarray(simple_cycle(pr, int(E[e, 0]), int(E[e, 1])), np.int64)
        length = float(np.linalg.norm(V[cyc] - V[np.roll(cyc, -1)], axis=1).sum())
        found.setdefault(np.sort(cyc).tobytes(), (length, cyc))
    return sorted(found.values(), key=lambda t: t[0])


def short_handles(surface: Any, noise_loop: float, observed: Any, roots: int = 16
                  ) -> tuple[np.ndarray, np.ndarray, list[Handle]]:
    """Remove the handles whose shortest non-separating loop (:func:`shortest_loops`) is shorter
    than ``noise_loop`` [m], one at a time (each cut changes the others), and judge the handles
    left by their shortest loops: "unresolved" when ``observed(points) -> bool mask`` is false
    somewhere on the loop, else "kept". Returns the vertices, faces and the handles."""
    v, f = surface.vertices, surface.faces
    handles: list[Handle] = []
    loops: list[tuple[float, np.ndarray]] = []
    while surface.genus > 0:
        loops = shortest_loops(surface, roots)
        if not loops or loops[0][0] >= noise_loop:
            break
        length, cyc = loops[0]
        handles.append(Handle(length, v[cyc].mean(axis=0), "removed"))
        v, f = cut_and_fill(v, f, cyc)
        surface = as_surface(v, f)
        v, f = surface.vertices, surface.faces
    if surface.genus > 0:
        for length, cyc in loops[:surface.genus]:
            status = "kept" if bool(np.all(observed(v[cyc]))) else "unresolved"
            handles.append(Handle(length, v[cyc].mean(axis=0), status))
    return v, f, handles


class Observed:
    """Which places the cloud saw: a point is observed when an object point lies within
    ``tolerance`` [m] of it (a reconstruction's guess over an unseen side lies farther), or when
    it lies within ``tolerance`` of the support ``plane`` (the bottom the object stands on: the
    table hides it, and the table is where it is).

    Stricter, for what a rope may rest against: a point is *unsupported* when no object point
    lies within ``support`` [m] of it (``unsupported``): the reconstruction's own guess, such as
    the walls and the cap that close the bottom against the table below the lowest points seen,
    which stand straight down where a rounded or tilted object curves away."""

    def __init__(self, points: np.ndarray, tolerance: float, plane: Plane | None = None,
                 support: float | None = None) -> None:
        from scipy.spatial import cKDTree  # noqa: PLC0415

        self.tree = cKDTree(points)
        self.tolerance = float(tolerance)
        self.plane = plane
        self.support = float(tolerance if support is None else support)

    def unsupported(self, points: np.ndarray) -> np.ndarray:
        """(n,) bool: the points farther than ``support`` from every object point."""
        q = np.asarray(points, np.float64).reshape(-1, 3)
        d, _ = self.tree.query(q, distance_upper_bound=self.support)
        return ~np.isfinite(d)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        q = np.asarray(points, np.float64).reshape(-1, 3)
        d, _ = self.tree.query(q, distance_upper_bound=self.tolerance)
        seen = np.isfinite(d)
        if self.plane is not None:
            seen |= self.plane.height(q) < self.tolerance
        return seen


def unobserved_parts(vertices: np.ndarray, faces: np.ndarray, observed: Observed
                     ) -> dict[str, Any]:
    """Area fraction of the mesh whose faces have a vertex the cloud did not see, and those
    parts' connected pieces (centre [m], area [m^2], largest first, at most 5)."""
    from scipy.sparse import coo_matrix  # noqa: PLC0415
    from scipy.sparse.csgraph import connected_components  # noqa: PLC0415

    seen = observed(vertices)
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    bad = ~seen[faces].all(axis=1)
    total = float(area.sum())
    parts = []
    if bad.any():
        fb = faces[bad]
        rows = np.concatenate([fb[:, 0], fb[:, 1], fb[:, 2]])
        cols = np.concatenate([fb[:, 1], fb[:, 2], fb[:, 0]])
        g = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(vertices),) * 2)
        _, label = connected_components(g, directed=False)
        lab = label[fb[:, 0]]
        for k in np.unique(lab):
            sel = lab == k
            a = float(area[bad][sel].sum())
            parts.append({"centre": [float(x) for x in tri[bad][sel].mean(axis=(0, 1))],
                          "area": a})
        parts.sort(key=lambda q: -q["area"])
    return {"fraction": float(area[bad].sum() / total) if total > 0 else 0.0,
            "tolerance": observed.tolerance, "parts": parts[:5]}


def _genus(faces: np.ndarray) -> int:
    """The genus of a closed 2-manifold's ``faces``: V - E + F = 2 - 2 g with E = 3 F / 2."""
    used = np.count_nonzero(np.bincount(np.asarray(faces).reshape(-1)))  # len(np.unique(faces))
    return (2 - (used - len(faces) // 2)) // 2


def closed_genus(faces: np.ndarray) -> int | None:
    """The genus of ``faces`` when they form one closed, consistently oriented 2-manifold, else
    None."""
    f = np.asarray(faces, np.int64)
    if len(f) == 0 or not _closed_and_oriented(f):
        return None
    return _genus(f)


def _cut_surface(method: str, pts: np.ndarray, nrm: np.ndarray, cell: float, fine: float,
                 spacing: float, plane: Plane | None, p: Params, steps: dict[str, float],
                 thicken: float = 0.0
                 ) -> tuple[np.ndarray, np.ndarray, list[str], int | None, int | None]:
    """The surface reconstructed by ``method`` and cut at the table (mesh_object's steps
    'reconstruct' and 'cut', timed into ``steps``): vertices, faces, notes, and for the grid
    with ``thicken`` > 0 the cut surface's closed_genus and, where that is > 0, the closed_genus
    of its thickened surface (grid_surface) cut the same way (each None where not closed or not
    computed)."""
    notes: list[str] = []
    values = None
    with _timed(steps, "reconstruct"):
        if method == "poisson":
            depth = poisson_depth(pts, cell, p["perception.poisson_depth"], POISSON_SLACK)
            v, f = poisson(pts, nrm, depth, p["perception.density_quantile"],
                           poisson_scale(pts, fine * cell, depth))
        elif method == "grid":
            values, origin, used = grid_indicator(pts, nrm, fine * cell)
            v, f = grid_surface(values, origin, used)
            if used > 1.001 * fine * cell:
                notes.append(f"reconstructed on {1000 * used:.1f} mm cells instead of "
                             f"{1000 * fine * cell:.1f} mm: a finer grid would have more than "
                             f"{implicit.MAX_NODES} nodes (set a larger perception.resolution)")
        else:
            v, f = ball_pivoting(pts, nrm, spacing)
    with _timed(steps, "cut"):
        if plane is not None:
            v, f, fans = cut_at_plane(v, f, plane)
            if fans:
                notes.append(f"closed {fans} outlines of the cut at the table, which ear "
                             f"clipping could not triangulate (degenerate or crossing "
                             f"themselves), with fans")
    genus = thick_genus = None
    if values is not None and thicken > 0:
        genus = closed_genus(f)
    if genus:
        with _timed(steps, "thicken"):
            tv, tf = grid_surface(values, origin, used, thicken)
            try:
                if plane is not None and len(tf):
                    tf = cut_at_plane(tv, tf, plane)[1]
                thick_genus = closed_genus(tf)
            except RopeCagingError:  # the thickened surface only ever confirms: no answer
                thick_genus = None
    return v, f, notes, genus, thick_genus


def _finish(v: np.ndarray, f: np.ndarray, cell: float, noise: float, noise_loop: float,
            plane: Plane | None, observed: Observed, p: Params, steps: dict[str, float]
            ) -> tuple[np.ndarray, np.ndarray, list[str], list[Handle]]:
    """mesh_object's steps after the cut: decimation, the manifold check and the removal of
    short tunnels (timed into ``steps``): vertices, faces, notes and handles."""
    with _timed(steps, "decimate"):
        v, f = decimate(v, f, p["perception.max_faces"])
        if plane is not None:  # the cap's vertices, moved off the plane by the decimation
            h = plane.height(v)
            near = np.abs(h) < 0.25 * cell
            v[near] -= h[near, None] * plane.normal
    with _timed(steps, "check"):
        v, f, notes = closed_manifold(v, f)
    handles: list[Handle] = []
    with _timed(steps, "topology"):
        if len(v) - len(f) // 2 != 2:  # V - E + F = V - F / 2 on a closed mesh: genus > 0
            v, f, handles = short_handles(as_surface(v, f), noise_loop, observed)
    removed = [h for h in handles if h.status == "removed"]
    if removed:
        notes.append(f"removed {len(removed)} tunnels of the reconstruction whose shortest loop "
                     f"({', '.join(f'{1000 * h.length:.0f}' for h in removed)} mm) is shorter than "
                     f"the {1000 * noise_loop:.0f} mm a real handle needs at "
                     f"{1000 * noise:.1f} mm noise (perception.min_handle_loop)")
    return v, f, notes, handles


def mesh_object(points: np.ndarray, plane: Plane | None, params: Params,
                groups: np.ndarray | None = None, views: np.ndarray | None = None
                ) -> MeshedObject:
    """One object's closed mesh from its points [m] (see the module docstring for the steps)."""
    p = params
    steps: dict[str, float] = {}
    with _timed(steps, "noise"):
        noise, spacing = cloud_noise(points, groups)
        spacing = max(spacing, 0.5 * p["perception.voxel_size"], 1e-4)
    with _timed(steps, "normals"):
        normals = estimate_normals(points, p["perception.normal_radius"],
                                   p["perception.normal_neighbors"], groups, views)
    with _timed(steps, "smooth"):
        pts = smooth_points(points, normals, p["perception.smooth_neighbors"])
    extent = float(np.max(column_max(points) - column_min(points)))
    cell = reconstruction_cell(noise, spacing, extent, p)
    nrm = normals
    if plane is not None:
        with _timed(steps, "bottom"):
            below = 2.0 * max(cell, p["perception.plane_distance"])
            extra_p, extra_n = bottom_closure(pts, normals, plane, p["perception.bottom_band"],
                                              below, min(cell, spacing * 1.5))
            pts, nrm = np.vstack([pts, extra_p]), np.vstack([normals, extra_n])
    # most normals oriented towards a camera (outliers may come without a viewpoint)
    seen_from = groups is not None and float(np.mean(np.asarray(groups) >= 0)) >= 0.5
    fine = POISSON_CELL if seen_from else POISSON_CELL_NO_VIEW
    observed = Observed(points, p["perception.observed_distance"] or
                        max(5.0 * spacing, 3.0 * (noise + spacing), 1.5 * cell), plane,
                        support=2.0 * (noise + spacing))
    noise_loop = p["perception.min_handle_loop"] or 2.0 * math.pi * max(1.5 * noise, cell)
    method = p["perception.method"]
    tried = "grid" if method == "auto" else method
    done = None
    why = ""
    fewest = None  # the fewest handles of the grid's two surfaces, where they disagreed
    extra = 0  # handles the octree's fallback has beyond those
    try:
        v, f, notes, raw, thick_genus = _cut_surface(
            tried, pts, nrm, cell, fine, spacing, plane, p, steps,
            AUTO_THICKEN if method == "auto" else 0.0)
        if method != "auto":
            done = _finish(v, f, cell, noise, noise_loop, plane, observed, p, steps)
        elif raw is None:
            why = ("its surface, cut at the table, is not one closed oriented piece (as where a "
                   "single view's unseen side reaches the grid's box)")
        elif raw > 0 and thick_genus is None:
            why = (f"its surface has {raw} tunnel{'s' if raw > 1 else ''} and the thickened one "
                   f"is not closed")
        else:
            done = _finish(v, f, cell, noise, noise_loop, plane, observed, p, steps)
            genus = _genus(done[1])
            if genus != 0 and genus != thick_genus:
                if thick_genus is not None:
                    fewest = min(genus, thick_genus)
                why = (f"its handles are not stable (genus {genus} after removing short tunnels, "
                       f"{thick_genus} with the solid thickened by {AUTO_THICKEN} of the "
                       f"indicator's jump)" if thick_genus is not None else
                       f"its decimated surface has {genus} tunnels the cut surface did not have")
                done = None
    except RopeCagingError as exc:
        if method != "auto":
            raise
        why = f"it failed ({exc})"
    if done is None:
        tried = "poisson"
        v, f, notes, _, _ = _cut_surface(tried, pts, nrm, cell, fine, spacing, plane, p, steps)
        done = _finish(v, f, cell, noise, noise_loop, plane, observed, p, steps)
        notes.insert(0, f"reconstructed by screened Poisson after the grid (perception.method "
                        f"auto): {why}")
        extra = _genus(done[1]) - fewest if fewest is not None else 0
    v, f, finished, handles = done
    notes += finished
    if extra > 0:
        # three surfaces of one cloud, three answers: which handles are real the cloud does not
        # say, so none of them is (a cage linked with a phantom one is no cage)
        notes.append(f"the octree's surface has {extra} more handle{'s' if extra > 1 else ''} "
                     f"than the grid's with the fewer ({fewest}): its handles are not resolved "
                     f"by the cloud")
        handles = [Handle(h.length, h.centre, "unresolved") if h.status == "kept" else h
                   for h in handles]
    unresolved = [h for h in handles if h.status == "unresolved"]
    if unresolved:
        notes.append(f"{len(unresolved)} handles of the reconstruction are unresolved (their "
                     f"loops cross parts the cloud did not see): no topological cage is certified")
    with _timed(steps, "observed"):
        unseen = unobserved_parts(v, f, observed)
    if unseen["fraction"] > 0.02:
        notes.append(f"{100 * unseen['fraction']:.0f} % of the surface was not observed (more than "
                     f"{1000 * observed.tolerance:.0f} mm from every point; largest part around "
                     f"{np.round(unseen['parts'][0]['centre'], 3).tolist()} m): no ring through "
                     f"it is certified")
    return MeshedObject(v, f, len(points), points.mean(axis=0), steps, tried, points, notes,
                        noise, spacing, cell, handles, unseen, observed)


def cloud_to_meshes(points: Any, params: Params | Mapping[str, Any] | None = None,
                    camera: Any = None, all_objects: bool = True,
                    near: Sequence[float] | None = None) -> CloudResult:
    """Find the support plane and the objects in an (N, 3) cloud and mesh them.

    ``camera``: the sensor position (3,) in the cloud's frame, or one viewpoint per point (N, 3),
    or None. Objects come largest first; with ``all_objects=False`` only the largest, or the one
    whose points come nearest to ``near`` (x, y, z). Raises InputError for an unusable cloud."""
    p = as_params(params)
    scale = UNIT_SCALE[p["mesh_units"]]
    steps: dict[str, float] = {}
    messages: list[str] = []
    with _timed(steps, "finite"):
        keep = finite_points(points)
        every = bool(keep.all())  # the usual case: no copies by a mask
        pts = np.asarray(points, np.float64)[:, :3] if every else \
            np.compress(keep, np.asarray(points, np.float64)[:, :3], axis=0)
        pts = pts * scale
        groups, views = view_groups(camera, len(keep))
        groups = groups if every else groups[keep]
        views = views * scale
    n_input = len(keep)
    if len(pts) < n_input:
        messages.append(f"dropped {n_input - len(pts)} non-finite points")
    with _timed(steps, "crop"):
        inside = crop_box(pts, p["perception.crop_min"], p["perception.crop_max"])
        if not inside.all():
            pts, groups = np.compress(inside, pts, axis=0), groups[inside]
    if len(pts) == 0:
        raise InputError(f"no points inside the workspace box perception.crop_min "
                         f"{p['perception.crop_min']} .. crop_max {p['perception.crop_max']}")
    with _timed(steps, "downsample"):
        pts, groups = voxel_downsample(pts, p["perception.voxel_size"], groups)
        budget = int(p["perception.max_points"])
        if 0 < budget < len(pts):
            messages.append(f"thinned the cloud from {len(pts)} to {budget} points after voxel "
                            f"down-sampling (perception.max_points)")
            keep_idx = point_budget(len(pts), budget, int(p["perception.seed"]))
            pts, groups = pts[keep_idx], groups[keep_idx]
    plane = None
    if p["perception.remove_plane"]:
        with _timed(steps, "plane"):
            plane, notes = fit_support_plane(pts, p["perception.plane_distance"],
                                             p["perception.plane_iterations"],
                                             p["perception.seed"], views)
            messages += notes
            # the table, and whatever is under it (noise, the floor seen past the table's edge)
            above = plane.height(pts) > p["perception.plane_distance"]
            pts, groups = np.compress(above, pts, axis=0), groups[above]
    up = cloud_up(p["up"], plane)  # a given up wins; the table's normal stands in for none
    with _timed(steps, "outliers"):
        inl = statistical_inliers(pts, p["perception.outlier_neighbors"],
                                  p["perception.outlier_std"])
        pts, groups = np.compress(inl, pts, axis=0), groups[inl]
    n_used = len(pts)
    with _timed(steps, "cluster"):
        labels = cluster_labels(pts, p["perception.cluster_eps"],
                                p["perception.cluster_min_points"])
        sizes = np.bincount(labels[labels >= 0]) if np.any(labels >= 0) else np.zeros(0, int)
        chosen = [k for k in range(len(sizes)) if sizes[k] >= p["perception.min_object_points"]]
    if not chosen:
        raise InputError(
            f"no object found: {len(pts)} points are left after removing the support plane and "
            f"no cluster has perception.min_object_points = {p['perception.min_object_points']} "
            f"points (perception.cluster_eps = {p['perception.cluster_eps']} m)")
    if len(sizes) > len(chosen):
        messages.append(f"ignored {len(sizes) - len(chosen)} clusters with fewer than "
                        f"{p['perception.min_object_points']} points")
    if not all_objects:
        chosen = [nearest_cluster(pts, labels, chosen, near)] if near is not None else chosen[:1]
    objects = []
    failures = []
    for k in chosen:
        sel = labels == k
        try:
            objects.append(mesh_object(pts[sel], plane, p, groups[sel], views))
        except RopeCagingError as exc:
            failures.append(f"object of {int(sel.sum())} points at "
                            f"{np.round(pts[sel].mean(axis=0), 3).tolist()} m: {exc}")
    if not objects:
        raise InputError("no object could be meshed: " + "; ".join(failures))
    messages += [f"skipped {f}" for f in failures]
    return CloudResult(objects, up, plane, steps, n_input, n_used, messages)


def plan_cloud(points: Any, params: Params | Mapping[str, Any] | None = None,
               all_objects: bool = False, near: Sequence[float] | None = None,
               camera: Any = None, grasps: bool = True,
               deadline: float | None = None) -> list[Plan]:
    """Plans for the objects in a cloud: the largest object (or the one nearest ``near``), or
    every object, largest first, with ``all_objects``. Each plan's ``up`` is ``params['up']``,
    or the table normal when that is zero; ``deadline`` (``time.monotonic()``) bounds the
    stretching and grasps of each plan (pipeline.plan_surface), not the meshing;
    ``plan.input`` describes the cloud and the meshing; ``plan.timing_s`` gains the perception
    steps as ``perception.<step>`` (and its ``total``, if any, includes them). ``camera``: as for
    :func:`cloud_to_meshes`; when None, ``perception.viewpoint`` = 'origin' puts it at (0, 0, 0)."""
    from ..pipeline import plan_mesh  # noqa: PLC0415 (perception stays importable on its own)

    p = as_params(params)
    if camera is None and p["perception.viewpoint"] == "origin":
        camera = (0.0, 0.0, 0.0)
    res = cloud_to_meshes(points, p, camera=camera, all_objects=all_objects, near=near)
    mesh_params = p.replace(mesh_units="m")  # the object meshes are in metres already
    described = [o.to_dict() for o in res.objects]
    plans, failures = [], []
    for i, obj in enumerate(res.objects):
        try:
            plan = plan_mesh(obj.vertices, obj.faces, mesh_params, up=res.up, grasps=grasps,
                             deadline=deadline, support=_table_support(res.plane),
                             unsupported=None if obj.observed is None else obj.observed.unsupported)
        except RopeCagingError as exc:
            if len(res.objects) == 1:
                raise
            failures.append(f"object {i} ({obj.n_points} points) was not planned: {exc}")
            continue
        meshing = res.meshing(obj)
        plan.input = {"type": "cloud", "points": res.n_input, "points_used": res.n_used,
                      "plane": res.plane.to_dict() if res.plane is not None else None,
                      "meshing": meshing, "objects": described, "object": i}
        timing = {f"perception.{k}": v for k, v in meshing["steps"].items()}
        timing.update(plan.timing_s)
        if "total" in timing:
            timing["total"] = float(timing["total"]) + meshing["seconds"]
        plan.timing_s = timing
        plan.input["handles"] = [h.to_dict() for h in obj.handles]
        plan.input["unobserved"] = obj.unobserved
        plan.messages = res.messages + obj.messages + list(plan.messages)
        certify_observed(plan, obj)
        plans.append(plan)
    if not plans:
        raise InputError("no object could be planned: " + "; ".join(failures))
    for plan in plans:
        plan.messages += failures
    return plans


def certify_observed(plan: Plan, obj: MeshedObject) -> None:
    """Withdraw, in place, the cages a cloud does not support: a ring through a part the cloud
    did not observe (a reconstruction's guess: single views see half an object) is no cage
    (reason "unobserved"), nor is a topological ring while a handle is unresolved (reason
    "unresolved_handle": the linking it rests on may be an artefact); their grasps go too, and the
    plan's cage counts and messages say so."""
    if obj.observed is None:
        return
    unresolved = any(h.status == "unresolved" for h in obj.handles)
    kept, withdrawn = [], {"unobserved": 0, "unresolved_handle": 0}
    for ring in plan.rings:
        kind = ring.cage.kind if ring.cage is not None else "none"
        pts = np.asarray(ring.points)
        mids = 0.5 * (pts + np.roll(pts, -1, axis=0))
        if kind != "none" and not np.all(obj.observed(np.vstack([pts, mids]))):
            reason = "unobserved"
        elif kind == "topological" and unresolved:
            reason = "unresolved_handle"
        else:
            kept.append(ring)
            continue
        withdrawn[reason] += 1
        plan.cage_stats[kind] = plan.cage_stats.get(kind, 1) - 1
        plan.cage_stats[reason] = plan.cage_stats.get(reason, 0) + 1
        ring.cage.kind, ring.cage.reason, ring.score = "none", reason, 0.0
        if plan.params.get("cage", {}).get("keep_all"):
            kept.append(ring)
    if not any(withdrawn.values()):
        return
    caging = {r.id for r in kept if r.cage is None or r.cage.kind != "none"}
    before = len(plan.grasps)
    plan.grasps = [g for g in plan.grasps if g.ring_id in caging]
    plan.rings = kept
    plan.messages.append(
        f"withdrew {withdrawn['unobserved']} cages through parts the cloud did not observe and "
        f"{withdrawn['unresolved_handle']} topological cages around unresolved handles, with "
        f"their {before - len(plan.grasps)} grasps")


def _table_support(plane: Plane | None) -> Support | None:
    """The table plane as the grasps' support obstacle (None without a plane)."""
    if plane is None:
        return None
    from ..grasp.grasps import Support  # noqa: PLC0415

    return Support(normal=np.asarray(plane.normal, float), height=-float(plane.offset), source="table")


# ------------------------------------------------------------------------------------------------
# files


def is_cloud_file(path: str | Path) -> bool:
    """True for a point-cloud file (PCD, XYZ, PTS, or a PLY without faces), False for a mesh."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in CLOUD_SUFFIXES:
        return True
    if suffix != ".ply":
        return False
    try:
        with path.open("rb") as fh:
            if fh.readline().strip() != b"ply":
                raise InputError(f"{path} is not a PLY file (its first line is not 'ply')")
            for line in iter(fh.readline, b""):
                words = line.split()
                if words[:2] == [b"element", b"face"] and len(words) >= 3:
                    return int(words[2]) == 0
                if words[:1] == [b"end_header"]:
                    break
    except OSError as exc:
        raise InputError(f"cannot read {path}: {exc}") from None
    return True


def load_cloud(path: str | Path) -> np.ndarray:
    """Points (N, 3) of a PLY / PCD / XYZ / PTS point cloud, read with open3d (file units)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"point cloud file not found: {path}")
    o3d = import_open3d()
    pts = np.asarray(o3d.io.read_point_cloud(str(path)).points, np.float64)
    if len(pts) == 0:
        raise InputError(f"{path}: no points read (empty, unreadable or unsupported file)")
    return pts


def save_cloud(path: str | Path, points: np.ndarray) -> None:
    """Write (N, 3) points [m] to a PLY / PCD / XYZ file with open3d."""
    o3d = import_open3d()
    if not o3d.io.write_point_cloud(str(path), _pcd(np.asarray(points, np.float64))):
        raise InputError(f"cannot write point cloud {path}")
