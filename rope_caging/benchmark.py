"""Benchmark of the planning stages: median seconds per stage over repeated runs, next to a baseline
measured in the same run on the same mesh (one multi-source scipy Dijkstra over the edge graph), so
that figures from a shared, noisy machine can be compared as ratios."""
from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path
from typing import Sequence

import numpy as np
from scipy.sparse.csgraph import dijkstra

from .mesh.field import edge_graph, ground_sources
from .pipeline import mesh_up, plan_mesh
from .mesh.prepare import load_mesh, prepare_mesh
from .model.params import Params

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "meshes"


def _baseline(vertices: np.ndarray, faces: np.ndarray, params: Params) -> float:
    surf, _ = prepare_mesh(vertices, faces, params)
    g = edge_graph(surf)
    src = ground_sources(surf, mesh_up(params), params["ground_tolerance"])
    t = time.perf_counter()
    dijkstra(g, directed=False, indices=src, min_only=True)
    return time.perf_counter() - t


def bench_mesh(name: str, vertices: np.ndarray, faces: np.ndarray, repeat: int,
               params: Params | None = None, out=sys.stdout) -> dict[str, float]:
    """Print and return median stage times [s] for one mesh."""
    params = params or Params()
    plan_mesh(vertices, faces, params)  # warm-up: numba caches, imports
    runs: dict[str, list[float]] = {}
    base = []
    plan = None
    for _ in range(repeat):
        base.append(_baseline(vertices, faces, params))
        plan = plan_mesh(vertices, faces, params)
        for k, v in plan.timing_s.items():
            runs.setdefault(k, []).append(v)
    med = {k: statistics.median(v) for k, v in runs.items()}
    b = statistics.median(base)
    assert plan is not None
    stages = " ".join(f"{k} {v * 1000:.1f}" for k, v in med.items() if k != "total")
    out.write(f"{name:28s} faces {plan.mesh.faces:7d}  total {med['total'] * 1000:8.1f} ms  "
              f"({med['total'] / b:7.0f} x dijkstra {b * 1000:.2f} ms)  rings {len(plan.rings):3d} "
              f"grasps {len(plan.grasps):4d}  [{stages}]\n")
    out.flush()
    return med


def run(sizes: Sequence[int] = (5000, 20000, 100000), repeat: int = 5,
        meshes: Sequence[Path] | None = None) -> None:
    from .objects.shapes import bottle, genus2, mug

    print(f"median of {repeat} runs per mesh; stage times in ms; baseline = one multi-source "
          f"scipy Dijkstra on the same mesh, measured in the same run")
    for n in sizes:
        for name, fn in (("bottle", bottle), ("mug", mug), ("genus2", genus2)):
            m = fn(faces_hint=n)
            bench_mesh(f"{name}-{n}", m.vertices, m.faces, repeat)
    paths = list(meshes) if meshes is not None else sorted(SHARED.glob("*.*")) if SHARED.is_dir() else []
    for p in paths:
        if p.suffix.lower() not in (".obj", ".ply", ".off", ".stl"):
            continue
        V, F = load_mesh(p)
        params = Params()
        diag = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
        if diag > params["max_object_size"]:
            params = params.replace(mesh_units="mm")
        try:
            bench_mesh(p.name, V, F, repeat, params)
        except Exception as exc:  # report and go on: a benchmark covers what it can
            print(f"{p.name:28s} failed: {exc}")
