"""The numba kernels as a whole: compiling them ahead into numba's on-disk cache, and counting
what a process loaded from that cache or compiled.

numba (``@njit(cache=True)``) keeps each kernel's machine code beside its source
(``__pycache__/*.nbi``, ``*.nbc``), keyed on the source file's content hash, the numba version,
the Python version, the CPU and the argument types. :func:`compile_ahead` plans a small torus
and a small bottle (every stage, grasps included), which compiles every specialisation a plan
calls from Python;
setup.py runs it (``rope-caging compile``) on the tree it installs, so an install on the machine
that built it loads the kernels instead of compiling them. A kernel whose cache is missing or
stale (another numba, another CPU, ``NUMBA_CACHE_DIR`` pointing elsewhere) is compiled on its
first call, as before.
"""
from __future__ import annotations

import importlib
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

KERNEL_MODULES = (
    "rope_caging.mesh.grid", "rope_caging.mesh.rings", "rope_caging.mesh.stretch",
    "rope_caging.mesh.prepare", "rope_caging.mesh.surface",
    "rope_caging.mesh.topology", "rope_caging.cage.classify", "rope_caging.cage.homology",
    "rope_caging.cage.linking", "rope_caging.cage.rank", "rope_caging.cage.routes",
    "rope_caging.cage.thickness", "rope_caging.grasp.collision", "rope_caging.grasp.soft_kernels",
    "rope_caging.perception.cloud", "rope_caging.perception.implicit",
)
"""The modules that define numba kernels (a test checks that no other module does)."""


def warmup_mesh(nu: int = 24, nv: int = 12, R: float = 0.05, r: float = 0.015
                ) -> tuple[np.ndarray, np.ndarray]:
    """A small closed torus standing on z = 0 [m] (numpy only): the warm-up plan's object."""
    u, v = np.meshgrid(np.arange(nu) * 2 * np.pi / nu, np.arange(nv) * 2 * np.pi / nv,
                       indexing="ij")
    verts = np.column_stack([((R + r * np.cos(v)) * np.cos(u)).ravel(), (r * np.sin(v)).ravel(),
                             ((R + r * np.cos(v)) * np.sin(u) + R + r).ravel()])
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a, b = i * nv + j, ((i + 1) % nu) * nv + j
    c, d = ((i + 1) % nu) * nv + (j + 1) % nv, i * nv + (j + 1) % nv
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                            np.stack([a, c, d], -1).reshape(-1, 3)])
    return verts, faces


def warmup_bottle(sections: int = 24, h: float = 0.22, R: float = 0.033, neck: float = 0.0125,
                  cap: float = 0.016) -> tuple[np.ndarray, np.ndarray]:
    """A small closed bottle standing on z = 0 [m] (numpy only): body of radius ``R``, a neck
    waist of radius ``neck`` at 0.84 ``h``, a cap; a geometric cage, where the torus has a
    topological one (the escape-route and the grasp-clearance kernels run on it)."""
    z_body, z_neck, z_cap = 0.58 * h, 0.84 * h, 0.90 * h
    ease = lambda u: 0.5 - 0.5 * np.cos(np.pi * u)  # noqa: E731 - zero slope at both ends
    u = np.linspace(0.0, 1.0, 9)[1:]
    z = np.concatenate([np.linspace(0.0, z_body, 9), z_body + (z_neck - z_body) * u,
                        z_neck + (z_cap - z_neck) * u, np.linspace(z_cap, h, 4)[1:]])
    r = np.concatenate([np.full(9, R), R + (neck - R) * ease(u), neck + (cap - neck) * ease(u),
                        np.full(3, cap)])
    phi = np.arange(sections) * 2 * np.pi / sections
    rings = np.stack([np.outer(r, np.cos(phi)), np.outer(r, np.sin(phi)),
                      np.repeat(z[:, None], sections, 1)], -1).reshape(-1, 3)
    n = len(rings)
    verts = np.vstack([rings, [[0.0, 0.0, 0.0], [0.0, 0.0, h]]])
    i, j = np.meshgrid(np.arange(len(z) - 1), np.arange(sections), indexing="ij")
    a, b = i * sections + j, i * sections + (j + 1) % sections
    c, d = b + sections, a + sections
    k = np.arange(sections)
    top = (len(z) - 1) * sections
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                            np.stack([a, c, d], -1).reshape(-1, 3),
                            np.stack([np.full(sections, n), (k + 1) % sections, k], -1),
                            np.stack([np.full(sections, n + 1), top + k,
                                      top + (k + 1) % sections], -1)])
    return verts, faces


def warmup_objects() -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """The warm-up plans' objects, (vertices, faces) each: the torus, then the bottle."""
    return warmup_mesh(), warmup_bottle()


def warmup_cloud_steps() -> None:
    """Run the point-cloud path's own kernels (down-sampling, the plane's scores, clustering,
    smoothing, the points' areas, the half-edge counts, ear clipping, the short loops' codes) on
    the warm-up bottle, a hexagon and the warm-up torus: numpy and scipy only, no open3d."""
    from .perception.cloud import (as_surface, closed_genus, cluster_labels, ear_clip,
                                   open_half_edges, ransac_plane, shortest_loops, smooth_points,
                                   voxel_downsample)
    from .perception.implicit import point_area

    v, f = warmup_bottle()
    closed_genus(f)
    open_half_edges(f[1:])
    voxel_downsample(v, 0.01, np.zeros(len(v), np.int64))
    ransac_plane(v, 0.005, 8, 0)
    cluster_labels(v, 0.01, 4)
    axis = v.copy()
    axis[:, :2] = 0.0
    normals = v - axis
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    normals[np.linalg.norm(v[:, :2], axis=1) < 1e-9] = (0.0, 0.0, 1.0)
    smooth_points(v, normals, 12)
    point_area(v, normals, 0.02)
    a = np.arange(6) * np.pi / 3
    ear_clip(np.column_stack([np.cos(a), np.sin(a)]))
    shortest_loops(as_surface(*warmup_mesh()), roots=2)


def warmup_collision_steps() -> None:
    """Run the soft hand's box checks (``MeshCollider.farther_than``, ``holds_a_vertex``,
    ``boxes_decided``, ``collides_near``, ``box_distance``) on the warm-up bottle: a plan calls
    each only where the cheaper ones before it did not decide."""
    import fcl

    from .grasp.collision import MeshCollider

    v, f = warmup_bottle()
    col = MeshCollider(v, f)
    centre, R, half = v.mean(axis=0), np.eye(3), np.full(3, 0.01)
    col.farther_than(centre, R, half, 0.0)
    col.holds_a_vertex(centre, R, half)
    col.boxes_decided(centre[None], R[None], half)
    col.collides_near(fcl.CollisionObject(fcl.Box(*(2.0 * half)), fcl.Transform(R, centre)),
                      centre, R, half)
    col.box_distance(fcl.CollisionObject(fcl.Box(*(2.0 * half)), fcl.Transform(R, centre)),
                     centre, R, half)


def dispatchers() -> dict[str, Any]:
    """Every numba kernel of the package by dotted name (imports :data:`KERNEL_MODULES`)."""
    from numba.core.registry import CPUDispatcher

    out = {}
    for name in KERNEL_MODULES:
        mod = importlib.import_module(name)
        for attr, obj in vars(mod).items():
            if isinstance(obj, CPUDispatcher) and obj.py_func.__module__ == name:
                out[f"{name}.{attr}"] = obj
    return out


@dataclass(frozen=True)
class CompileCounts:
    """Kernel specialisations this process loaded from numba's cache and compiled itself."""

    loaded: int
    compiled: int
    compiled_names: tuple[str, ...]  # the kernels that compiled at least one specialisation


def compile_counts() -> CompileCounts:
    """What the kernels cost this process so far (numba's per-dispatcher cache statistics)."""
    loaded, compiled, names = 0, 0, []
    for name, d in dispatchers().items():
        stats = d.stats
        loaded += sum(stats.cache_hits.values())
        misses = sum(stats.cache_misses.values())
        compiled += misses
        if misses:
            names.append(name)
    return CompileCounts(loaded, compiled, tuple(names))


def compile_ahead() -> tuple[CompileCounts, float]:
    """Plan the warm-up torus (a topological cage: homology, linking) and the warm-up bottle (a
    geometric cage: escape routes, grasp clearances) with the default parameters, every stage
    included, then the point-cloud kernels and the box checks that these plans need not reach
    (``warmup_cloud_steps``, ``warmup_collision_steps``), so that every kernel specialisation a
    plan calls is in numba's cache (compiled now if it was not). Returns this process's counts
    afterwards and the seconds it took."""
    from .mesh.stretch import threading_layer
    from .pipeline import plan_mesh

    t = time.perf_counter()
    threading_layer()  # its probe kernel: the node logs the layer at start-up
    for v, f in warmup_objects():
        plan_mesh(v, f)
    warmup_cloud_steps()
    warmup_collision_steps()
    return compile_counts(), time.perf_counter() - t


def main() -> int:
    """``rope-caging compile`` and ``python -m rope_caging.kernels`` (setup.py: it needs no
    more than a plan imports): compile ahead, say what it cost. 0 if the cache now holds the
    ring-stretching kernel."""
    from .mesh.stretch import kernel_cache_dir, kernels_cached

    counts, seconds = compile_ahead()
    print(f"numba kernels: {counts.compiled} specialisations compiled, {counts.loaded} loaded "
          f"from the cache, in {seconds:.1f} s; cache: {kernel_cache_dir()}", flush=True)
    return 0 if kernels_cached() is not False else 1


if __name__ == "__main__":
    raise SystemExit(main())


__all__ = ["KERNEL_MODULES", "CompileCounts", "compile_ahead", "compile_counts", "dispatchers",
           "main", "warmup_bottle", "warmup_cloud_steps", "warmup_collision_steps", "warmup_mesh",
           "warmup_objects"]
