"""Point cloud -> closed object meshes -> plans.

Steps, each timed: drop non-finite points, crop to the workspace box, voxel down-sampling,
the point budget (``perception.max_points``: a seeded random subset), statistical outlier
removal, support plane (RANSAC; its normal, pointing to the side the camera and the objects are
on, is ``up`` only when the 'up' parameter / the request's up is zero: a given up wins), plane
removal, Euclidean clustering (DBSCAN); then per object:
normals (PCA, oriented towards the camera that saw each point, else along a spanning tree),
smoothing (each point moved onto the plane of its neighbours on the same side of a thin wall),
closing the bottom (the footprint on the table is filled and the walls extended a little below
it), screened Poisson (or ball pivoting), the cut at the table plane with a flat cap (that contact
is the planner's AGD ground), decimation to a face budget and a check that the result is one
closed, consistently oriented 2-manifold.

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
from typing import Any, Iterator, Mapping, Sequence

import numpy as np

from ..model.errors import InputError, RopeCagingError
from ..mesh.field import unit
from ..model.params import UNIT_SCALE, Params, as_params

CLOUD_SUFFIXES = (".pcd", ".xyz", ".xyzn", ".xyzrgb", ".pts")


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
    method: str  # "poisson" | "ball_pivoting"
    points: np.ndarray | None = None  # (n, 3) the object's points, for pictures
    messages: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {"points": self.n_points, "centroid": [float(x) for x in self.centroid],
                "vertices": int(len(self.vertices)), "faces": int(len(self.faces)),
                "method": self.method, "steps": dict(self.steps)}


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


@contextmanager
def _timed(steps: dict[str, float], name: str) -> Iterator[None]:
    t0 = time.perf_counter()
    try:
        yield
    finally:
        steps[name] = steps.get(name, 0.0) + time.perf_counter() - t0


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
    mask = np.isfinite(p[:, :3]).all(axis=1)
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
    known = np.isfinite(c).all(axis=1)
    groups = np.full(n, -1, np.int64)
    rows = np.ascontiguousarray(c[known]).view(np.dtype((np.void, 24))).reshape(-1)
    _, first, inv = np.unique(rows, return_index=True, return_inverse=True)  # 1-D: fast
    groups[known] = inv.reshape(-1)
    return groups, c[known][first]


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
    return np.all((points >= np.asarray(lo, float)) & (points <= np.asarray(hi, float)), axis=1)


def voxel_downsample(points: np.ndarray, size: float,
                     groups: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The mean point of each occupied voxel of edge ``size`` [m], separately per group (view);
    returns (points, groups). Unchanged if size <= 0."""
    g = np.zeros(len(points), np.int64) if groups is None else np.asarray(groups, np.int64)
    if size <= 0 or len(points) == 0:
        return points, g
    ijk = np.floor((points - points.min(axis=0)) / size).astype(np.int64)
    dims = ijk.max(axis=0) + 1
    key = ((g - g.min()) * dims[0] + ijk[:, 0]) * dims[1] + ijk[:, 1]
    key = key * dims[2] + ijk[:, 2]
    _, first, inv = np.unique(key, return_index=True, return_inverse=True)
    inv = inv.reshape(-1)
    count = np.bincount(inv).astype(np.float64)
    mean = np.stack([np.bincount(inv, weights=points[:, k]) for k in range(3)], axis=1)
    return mean / count[:, None], g[first]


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
    o3d = import_open3d()
    if len(points) < 3:
        raise InputError(f"too few points ({len(points)}) to find the support plane")
    o3d.utility.random.seed(int(seed))
    model, idx = _pcd(points).segment_plane(distance_threshold=float(distance), ransac_n=3,
                                            num_iterations=int(iterations))
    n = np.asarray(model[:3], float)
    norm = float(np.linalg.norm(n))
    n, d = n / norm, float(model[3]) / norm
    h = points @ n + d
    objects_side = 1.0 if np.sum(h > distance) >= np.sum(h < -distance) else -1.0
    notes: list[str] = []
    side = objects_side
    if views is not None and len(views):
        side = 1.0 if np.sum(np.sign(views @ n + d)) >= 0 else -1.0
        if side != objects_side:
            notes.append("most off-plane points lie on the other side of the support plane "
                         "from the camera; up is taken towards the camera")
    return Plane(side * n, side * d, len(idx)), notes


def cluster_labels(points: np.ndarray, eps: float, min_points: int) -> np.ndarray:
    """DBSCAN labels (-1 = noise), renumbered so that 0 is the largest cluster, 1 the next, ..."""
    if len(points) == 0:
        return np.zeros(0, np.int64)
    labels = np.asarray(_pcd(points).cluster_dbscan(eps=float(eps), min_points=int(min_points)),
                        np.int64)
    good = labels >= 0
    if not good.any():
        return labels
    order = np.argsort(-np.bincount(labels[good]), kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    out = np.full_like(labels, -1)
    out[good] = rank[labels[good]]
    return out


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
                  min_cos: float = 0.7) -> np.ndarray:
    """Move each point along its normal onto the plane through the mean of its ``neighbors``
    nearest points whose normals agree (cosine > ``min_cos``): depth noise shrinks while the
    two sides of a thin wall, whose normals are opposite, stay apart. Unchanged if neighbors < 2."""
    from scipy.spatial import cKDTree  # noqa: PLC0415

    k = min(int(neighbors), len(points))
    if k < 2:
        return points
    _, idx = cKDTree(points).query(points, k)
    agree = np.einsum("ikj,ij->ik", normals[idx], normals) > min_cos  # includes the point itself
    w = agree.astype(np.float64)
    centre = np.einsum("ik,ikj->ij", w, points[idx]) / w.sum(axis=1, keepdims=True)
    return points - np.einsum("ij,ij->i", points - centre, normals)[:, None] * normals


def _plane_basis(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(normal, a)
    u /= np.linalg.norm(u)
    return u, np.cross(normal, u)


def footprint_cells(uv: np.ndarray, cell: float, close_cells: int) -> np.ndarray:
    """Centres (K, 2) [m] of a footprint: the grid cells (edge ``cell``) holding 2-D points
    ``uv``, morphologically closed over ``close_cells`` cells, with enclosed holes filled."""
    from scipy import ndimage  # noqa: PLC0415

    pad = close_cells + 2
    origin = uv.min(axis=0) - pad * cell
    ij = np.floor((uv - origin) / cell).astype(np.int64)
    grid = np.zeros(tuple(ij.max(axis=0) + pad + 1), bool)
    grid[ij[:, 0], ij[:, 1]] = True
    if close_cells > 0:
        grid = ndimage.binary_closing(grid, iterations=close_cells)
    grid = ndimage.binary_fill_holes(grid)
    return (np.argwhere(grid) + 0.5) * cell + origin


def bottom_closure(points: np.ndarray, normals: np.ndarray, plane: Plane, band: float,
                   depth: float, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Oriented points that close an object where it stands on the table: its footprint (points
    within ``band`` [m] above the plane, projected, closed and filled) as a cap
    ``depth`` [m] below the plane facing down, and the low walls (points in the band with a
    mostly horizontal normal) extended down to the cap, ``cell`` [m] apart."""
    up = plane.normal
    h = plane.height(points)
    low = h <= band
    if low.sum() < 3:
        return np.zeros((0, 3)), np.zeros((0, 3))
    u, v = _plane_basis(up)
    base = points[low] - h[low, None] * up  # projections onto the plane
    centres = footprint_cells(np.stack([base @ u, base @ v], axis=1), cell,
                              close_cells=max(1, int(round(band / cell))))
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


def poisson_depth(points: np.ndarray, resolution: float, max_depth: int) -> int:
    """Octree depth whose cells are at most ``resolution`` [m] over the points' extent (x 1.1)."""
    extent = float(np.max(points.max(axis=0) - points.min(axis=0))) * 1.1
    return int(min(max_depth, max(5, math.ceil(math.log2(max(extent / resolution, 1.0))))))


def poisson(points: np.ndarray, normals: np.ndarray, depth: int,
            density_quantile: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Screened Poisson surface at octree ``depth``. With ``density_quantile`` > 0 the vertices
    whose point density is below that quantile are trimmed (this opens the surface)."""
    o3d = import_open3d()
    mesh, dens = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(
        _pcd(points, normals), depth=int(depth), scale=1.1, linear_fit=False, n_threads=1)
    if density_quantile > 0:
        dens = np.asarray(dens)
        mesh.remove_vertices_by_mask(dens < np.quantile(dens, density_quantile))
    return _largest_manifold_part(mesh)


def _largest_manifold_part(mesh: Any) -> tuple[np.ndarray, np.ndarray]:
    """The largest connected part of an open3d mesh, welded, with the faces of edges shared by
    more than two faces removed (the holes this leaves are capped later)."""
    mesh.remove_duplicated_vertices()
    mesh.remove_degenerate_triangles()
    mesh.remove_duplicated_triangles()
    labels, sizes, _ = mesh.cluster_connected_triangles()
    labels, sizes = np.asarray(labels), np.asarray(sizes)
    if len(sizes) > 1:
        mesh.remove_triangles_by_mask(labels != int(np.argmax(sizes)))
    mesh.remove_non_manifold_edges()
    mesh.remove_unreferenced_vertices()
    return np.asarray(mesh.vertices), np.asarray(mesh.triangles, np.int64)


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
    n = int(faces.max()) + 1 if len(faces) else 0
    return he[~np.isin(he[:, 0] * n + he[:, 1], he[:, 1] * n + he[:, 0])]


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
    idx = list(range(n))
    tris: list[tuple[int, int, int]] = []
    misses = 0
    i = 0
    while len(idx) > 3:
        k = len(idx)
        ia, ib, ic = idx[(i - 1) % k], idx[i % k], idx[(i + 1) % k]
        a, b, c = p[ia], p[ib], p[ic]
        ear = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]) > eps
        if ear:
            rest = np.array(idx, np.int64)
            rest = rest[(rest != ia) & (rest != ib) & (rest != ic)]
            q = p[rest]
            q = q[np.any(q != a, axis=1) & np.any(q != b, axis=1) & np.any(q != c, axis=1)]
            d1 = (b[0] - a[0]) * (q[:, 1] - a[1]) - (b[1] - a[1]) * (q[:, 0] - a[0])
            d2 = (c[0] - b[0]) * (q[:, 1] - b[1]) - (c[1] - b[1]) * (q[:, 0] - b[0])
            d3 = (a[0] - c[0]) * (q[:, 1] - c[1]) - (a[1] - c[1]) * (q[:, 0] - c[0])
            ear = not np.any((d1 > -eps) & (d2 > -eps) & (d3 > -eps))
        if ear:
            tris.append((ia, ib, ic))
            idx.pop(i % k)
            i = (i - 1) % len(idx)
            misses = 0
            continue
        misses += 1
        if misses > k:  # a full round without an ear: the outline crosses itself
            raise InputError("cannot triangulate a cap: its outline is degenerate or intersects "
                             "itself")
        i = (i + 1) % k
    tris.append((idx[0], idx[1], idx[2]))
    return np.array(tris, np.int64)


def cap_loops(vertices: np.ndarray, faces: np.ndarray, loops: Sequence[np.ndarray],
              normal: np.ndarray) -> np.ndarray:
    """Faces plus flat caps over ``loops`` that lie in a plane of the given ``normal``; cap
    faces run against the loop so every open edge gets its twin."""
    u, v = _plane_basis(np.asarray(normal, float))
    caps = [faces]
    for loop in loops:
        pts = vertices[loop]
        caps.append(loop[ear_clip(np.stack([pts @ u, pts @ v], axis=1))][:, ::-1])
    return np.vstack(caps)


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
                 plane: Plane) -> tuple[np.ndarray, np.ndarray]:
    """Keep the part above the support plane and close each cut with a flat cap on the plane.
    Other open boundaries are left as they are."""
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
    return v, cap_loops(v, f, on_plane, plane.normal)


def decimate(vertices: np.ndarray, faces: np.ndarray,
             max_faces: int) -> tuple[np.ndarray, np.ndarray]:
    """Quadric-error decimation to at most ``max_faces`` faces (unchanged if already below)."""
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


def closed_manifold(vertices: np.ndarray, faces: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Weld, drop degenerate faces, keep the largest component, close planar holes, orient
    outwards, and check that the result is one closed, consistently oriented 2-manifold;
    InputError names what fails."""
    import trimesh  # noqa: PLC0415

    notes: list[str] = []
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
    o3d = import_open3d()
    om = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(m.vertices),
                                   o3d.utility.Vector3iVector(np.asarray(m.faces, np.int32)))
    if not om.is_vertex_manifold():
        bad = len(om.get_non_manifold_vertices())
        raise InputError(f"reconstructed mesh is not a 2-manifold: {bad} vertices join separate "
                         "sheets of surface")
    if m.volume < 0:
        m.invert()
    return np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64), notes


# ------------------------------------------------------------------------------------------------
# whole cloud



def mesh_object(points: np.ndarray, plane: Plane | None, params: Params,
                groups: np.ndarray | None = None, views: np.ndarray | None = None
                ) -> MeshedObject:
    """One object's closed mesh from its points [m] (see the module docstring for the steps)."""
    p = params
    steps: dict[str, float] = {}
    spacing = max(p["perception.voxel_size"], 1e-3)
    with _timed(steps, "normals"):
        normals = estimate_normals(points, p["perception.normal_radius"],
                                   p["perception.normal_neighbors"], groups, views)
    with _timed(steps, "smooth"):
        pts = smooth_points(points, normals, p["perception.smooth_neighbors"])
    nrm = normals
    if plane is not None:
        with _timed(steps, "bottom"):
            below = 2.0 * max(spacing, p["perception.plane_distance"])
            extra_p, extra_n = bottom_closure(pts, normals, plane, p["perception.bottom_band"],
                                              below, spacing)
            pts, nrm = np.vstack([pts, extra_p]), np.vstack([normals, extra_n])
    method = p["perception.method"]
    with _timed(steps, "reconstruct"):
        if method == "poisson":
            depth = poisson_depth(pts, p["perception.resolution"], p["perception.poisson_depth"])
            v, f = poisson(pts, nrm, depth, p["perception.density_quantile"])
        else:
            v, f = ball_pivoting(pts, nrm, spacing)
    if plane is not None:
        with _timed(steps, "cut"):
            v, f = cut_at_plane(v, f, plane)
    with _timed(steps, "decimate"):
        v, f = decimate(v, f, p["perception.max_faces"])
    with _timed(steps, "check"):
        v, f, notes = closed_manifold(v, f)
    return MeshedObject(v, f, len(points), points.mean(axis=0), steps, method, points, notes)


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
        pts = np.asarray(points, np.float64)[keep, :3] * scale
        groups, views = view_groups(camera, len(keep))
        groups = groups[keep]
        views = views * scale
    n_input = len(keep)
    if len(pts) < n_input:
        messages.append(f"dropped {n_input - len(pts)} non-finite points")
    with _timed(steps, "crop"):
        inside = crop_box(pts, p["perception.crop_min"], p["perception.crop_max"])
        pts, groups = pts[inside], groups[inside]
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
            pts, groups = pts[above], groups[above]
    up = cloud_up(p["up"], plane)  # a given up wins; the table's normal stands in for none
    with _timed(steps, "outliers"):
        inl = statistical_inliers(pts, p["perception.outlier_neighbors"],
                                  p["perception.outlier_std"])
        pts, groups = pts[inl], groups[inl]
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
               deadline: float | None = None) -> list[Any]:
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
                             deadline=deadline, support=_table_support(res.plane))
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
        plan.messages = res.messages + obj.messages + list(plan.messages)
        plans.append(plan)
    if not plans:
        raise InputError("no object could be planned: " + "; ".join(failures))
    for plan in plans:
        plan.messages += failures
    return plans


def _table_support(plane: Plane | None) -> Any:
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
