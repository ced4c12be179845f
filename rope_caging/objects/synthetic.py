"""Synthetic point clouds: objects standing on a table, seen by virtual depth cameras.

Ray casting is done with open3d's ``RaycastingScene`` (optional dependency: ``pip install
'rope_caging[perception]'``). Everything is in metres, in the world frame of the meshes (+z up,
table top at z = 0 by default). Results are deterministic for a given ``seed``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from ..model.errors import InputError
from ..perception.cloud import import_open3d

TABLE_LABEL = -1
OUTLIER_LABEL = -2


@dataclass(frozen=True)
class Camera:
    """A pinhole depth camera looking from ``eye`` at ``target`` [m]; ``fov_deg`` is vertical."""

    eye: tuple[float, float, float]
    target: tuple[float, float, float] = (0.0, 0.0, 0.05)
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    fov_deg: float = 45.0
    width: int = 320
    height: int = 240


def ring_cameras(views: int = 3, distance: float = 0.6, elevation_deg: float = 30.0,
                 target: Sequence[float] = (0.0, 0.0, 0.05), azimuth0_deg: float = 0.0,
                 width: int = 320, height: int = 240, fov_deg: float = 45.0) -> list[Camera]:
    """``views`` cameras evenly spaced in azimuth around ``target`` at ``distance`` [m], raised by
    ``elevation_deg`` above the horizontal, all looking at ``target``."""
    if views < 1:
        raise ValueError("views must be at least 1")
    t = np.asarray(target, float)
    el = math.radians(elevation_deg)
    cams = []
    for i in range(views):
        az = math.radians(azimuth0_deg) + 2.0 * math.pi * i / views
        d = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        eye = t + distance * d
        cams.append(Camera(tuple(eye.tolist()), tuple(t.tolist()), fov_deg=fov_deg,
                           width=width, height=height))
    return cams


def _as_vf(mesh: Any) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, faces) from a trimesh.Trimesh or a (V, F) pair."""
    if hasattr(mesh, "vertices") and hasattr(mesh, "faces"):
        return np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces, np.uint32)
    v, f = mesh
    return np.asarray(v, np.float32), np.asarray(f, np.uint32)


def table_quad(size: float = 1.0, height: float = 0.0,
               center: Sequence[float] = (0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """A square table top of side ``size`` [m] at z = ``height``, facing +z."""
    h = size / 2.0
    cx, cy = center
    v = np.array([[cx - h, cy - h, height], [cx + h, cy - h, height],
                  [cx + h, cy + h, height], [cx - h, cy + h, height]], np.float32)
    f = np.array([[0, 1, 2], [0, 2, 3]], np.uint32)
    return v, f


@dataclass
class ScanResult:
    """A synthetic scan: points [m], the label of each point (mesh index, TABLE_LABEL or
    OUTLIER_LABEL) and the index of the camera that saw it (-1 for outliers)."""

    points: np.ndarray  # (N, 3) float64
    labels: np.ndarray  # (N,) int
    camera_index: np.ndarray  # (N,) int
    cameras: list[Camera]

    @property
    def viewpoints(self) -> np.ndarray:
        """(N, 3) position of the camera that saw each point, NaN for outliers: the per-point
        ``camera`` argument of :func:`rope_caging.perception.cloud.cloud_to_meshes`."""
        eyes = np.array([c.eye for c in self.cameras], np.float64).reshape(-1, 3)
        out = np.full((len(self.points), 3), np.nan)
        seen = self.camera_index >= 0
        out[seen] = eyes[self.camera_index[seen]]
        return out


def scan_full(meshes: Any, cameras: Sequence[Camera] | int = 3, noise: float = 0.002,
              outliers: float = 0.01, table: bool = True, table_size: float = 0.6,
              table_height: float = 0.0, seed: int = 0) -> ScanResult:
    """Ray-cast ``meshes`` (one mesh or a list) from ``cameras`` (a list, or a number of
    :func:`ring_cameras`), adding Gaussian depth noise of std ``noise`` [m] along each ray and
    ``outliers`` (a fraction of the hit count) uniform in the scene box expanded by 10 %.

    The table (a square of side ``table_size`` at z = ``table_height``) occludes and, when
    ``table`` is true, its points are returned too. Deterministic for a given ``seed``."""
    o3d = import_open3d()
    if hasattr(meshes, "vertices") or (isinstance(meshes, tuple) and len(meshes) == 2
                                       and isinstance(meshes[0], np.ndarray)):
        meshes = [meshes]  # one mesh, not a list of them
    meshes = list(meshes)
    cams = ring_cameras(cameras) if isinstance(cameras, int) else list(cameras)
    if not cams:
        raise InputError("scan needs at least one camera")
    rng = np.random.default_rng(seed)

    scene = o3d.t.geometry.RaycastingScene()
    geometry_label: dict[int, int] = {}
    for i, m in enumerate(meshes):
        v, f = _as_vf(m)
        geometry_label[scene.add_triangles(v, f)] = i
    tv, tf = table_quad(table_size, table_height)
    geometry_label[scene.add_triangles(tv, tf)] = TABLE_LABEL

    pts, labels, cam_idx = [], [], []
    for ci, cam in enumerate(cams):
        rays = o3d.t.geometry.RaycastingScene.create_rays_pinhole(
            fov_deg=cam.fov_deg, center=list(cam.target), eye=list(cam.eye), up=list(cam.up),
            width_px=cam.width, height_px=cam.height)
        ans = scene.cast_rays(rays)
        r = rays.numpy().reshape(-1, 6).astype(np.float64)
        t = ans["t_hit"].numpy().reshape(-1).astype(np.float64)
        gid = ans["geometry_ids"].numpy().reshape(-1)
        hit = np.isfinite(t)
        origin, direction = r[hit, :3], r[hit, 3:]
        norm = np.linalg.norm(direction, axis=1)
        direction = direction / norm[:, None]
        depth = t[hit] * norm + rng.normal(0.0, noise, hit.sum()) if noise > 0 else t[hit] * norm
        pts.append(origin + depth[:, None] * direction)
        labels.append(np.array([geometry_label[int(g)] for g in gid[hit]], int)
                      if hit.any() else np.zeros(0, int))
        cam_idx.append(np.full(hit.sum(), ci, int))

    points = np.concatenate(pts) if pts else np.zeros((0, 3))
    lab = np.concatenate(labels)
    cidx = np.concatenate(cam_idx)
    n_out = int(round(outliers * len(points))) if len(points) else 0
    if n_out > 0:
        lo, hi = points.min(0), points.max(0)
        pad = 0.1 * (hi - lo)
        points = np.vstack([points, rng.uniform(lo - pad, hi + pad, (n_out, 3))])
        lab = np.concatenate([lab, np.full(n_out, OUTLIER_LABEL)])
        cidx = np.concatenate([cidx, np.full(n_out, -1)])
    if not table:
        keep = lab != TABLE_LABEL
        points, lab, cidx = points[keep], lab[keep], cidx[keep]
    return ScanResult(points, lab, cidx, cams)


def scan(meshes: Any, cameras: Sequence[Camera] | int = 3, noise: float = 0.002,
         outliers: float = 0.01, table: bool = True, seed: int = 0, **kwargs: Any) -> np.ndarray:
    """Like :func:`scan_full` but returns only the (N, 3) points [m]."""
    return scan_full(meshes, cameras, noise=noise, outliers=outliers, table=table, seed=seed,
                     **kwargs).points


def place(mesh: Any, xy: Sequence[float]) -> Any:
    """A copy of a trimesh mesh translated by (x, y, 0) [m]."""
    out = mesh.copy()
    out.apply_translation([float(xy[0]), float(xy[1]), 0.0])
    return out


def subsample(points: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    """At most ``n`` of ``points``, chosen uniformly without replacement (deterministic)."""
    if len(points) <= n:
        return points
    idx = np.random.default_rng(seed).choice(len(points), n, replace=False)
    return points[np.sort(idx)]


def household_objects() -> dict[str, Any]:
    """The test set of objects built in code (trimesh meshes [m] standing on z = 0; ``metadata
    ['genus']`` is the true genus): a waisted bottle and a flat (mustard-like) bottle (genus 0),
    a mug, a cup with a 1 cm handle and a pitcher (genus 1), a torus lying flat (genus 1, its hole
    open to the table), two fused tori (genus 2) and a plate with three holes (genus 3)."""
    from . import shapes  # noqa: PLC0415 (manifold3d, only for objects built in code)

    return {
        "bottle": shapes.bottle(),
        "flat_bottle": shapes.flat_bottle(),
        "mug": shapes.mug(),
        "cup": shapes.mug(radius=0.035, height=0.08, handle_radius=0.016, handle_tube=0.0045),
        "pitcher": shapes.mug(radius=0.055, height=0.2, handle_radius=0.05, handle_tube=0.009),
        "torus": shapes.torus(),
        "genus2": shapes.genus2(),
        "genus3": shapes.genus3(),
    }


def scan_object(mesh: Any, views: int = 3, noise: float = 0.002, outliers: float = 0.01,
                seed: int = 0, distance: float = 0.6, width: int = 320, height: int = 240
                ) -> ScanResult:
    """A table scan of one object [m]: ``views`` :func:`ring_cameras` 30 degrees above the
    table (1 = a single view) aimed at the object's mid-height, the table in view, depth noise
    ``noise`` [m] and ``outliers``."""
    top = float(np.asarray(mesh.vertices)[:, 2].max())
    cams = ring_cameras(views, distance=distance, target=(0.0, 0.0, 0.5 * top), width=width,
                        height=height)
    return scan_full(mesh, cams, noise=noise, outliers=outliers, seed=seed)


__all__ = ["household_objects", "scan_object", "Camera", "ring_cameras", "scan", "scan_full", "ScanResult", "table_quad", "place",
           "subsample", "TABLE_LABEL", "OUTLIER_LABEL"]
