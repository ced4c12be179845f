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



def shared_meshes() -> Path:
    """The bench models: ``$ROPE_CAGING_MESHES`` if set, else the first ``shared/meshes`` beside
    the checkout or beside one of its parents (a worktree kept inside another directory); the
    path beside the checkout when there is none."""
    import os

    if os.environ.get("ROPE_CAGING_MESHES"):
        return Path(os.environ["ROPE_CAGING_MESHES"])
    here = Path(__file__).resolve().parents[1]
    for base in here.parents:
        if (base / "shared" / "meshes").is_dir():
            return base / "shared" / "meshes"
    return here.parent / "shared" / "meshes"


SHARED = shared_meshes()


def mesh_params(vertices: np.ndarray) -> Params:
    """Default parameters for a bench mesh, in millimetres when it is larger than
    ``max_object_size`` metres (the bench models come in either unit)."""
    params = Params()
    V = np.asarray(vertices, float)
    if float(np.linalg.norm(V.max(axis=0) - V.min(axis=0))) > params["max_object_size"]:
        params = params.replace(mesh_units="mm")
    return params


def initial_sleeves(vertices: np.ndarray, faces: np.ndarray):
    """(params, prepared Surface, field, the plan's initial isocurve sleeves) of a bench mesh:
    the stages before 'stretch' as ``pipeline.plan_surface`` runs them (no homology seeds)."""
    from .mesh.field import compute_field
    from .mesh.rings import initial_rings
    from .mesh.topology import critical_points

    params = mesh_params(vertices)
    surface, _ = prepare_mesh(vertices, faces, params)
    field = compute_field(surface, mesh_up(params), params["ground_tolerance"])
    sleeves = initial_rings(surface, field.values, critical_points(surface, field),
                            params["num_isovalues"])
    return params, surface, field, sleeves


def _baseline_problem(vertices: np.ndarray, faces: np.ndarray, params: Params):
    """The baseline's input: the prepared mesh's edge graph and its ground vertices."""
    surf, _ = prepare_mesh(vertices, faces, params)
    return edge_graph(surf), ground_sources(surf, mesh_up(params), params["ground_tolerance"])


def _dijkstra_seconds(g, src: np.ndarray) -> float:
    """[s] one multi-source scipy Dijkstra from ``src`` over the edge graph ``g``."""
    t = time.perf_counter()
    dijkstra(g, directed=False, indices=src, min_only=True)
    return time.perf_counter() - t


def _baseline(vertices: np.ndarray, faces: np.ndarray, params: Params) -> float:
    """[s] the baseline on this mesh: one multi-source Dijkstra from the ground."""
    return _dijkstra_seconds(*_baseline_problem(vertices, faces, params))


def machine_reference(runs: int = 15) -> float:
    """[s] the machine's speed as bench_plan sees it: the median of ``runs`` multi-source
    Dijkstras (bench_plan's baseline) on the generated 5k-face bottle, to quote figures of other
    benches (clouds) in the same unit across the shared machine's fast and slow hours."""
    from .objects import shapes

    mesh = shapes.SHAPES["bottle"](faces_hint=5000)
    g, src = _baseline_problem(mesh.vertices, mesh.faces, Params())
    return statistics.median([_dijkstra_seconds(g, src) for _ in range(runs)])


def _timed_plan(vertices: np.ndarray, faces: np.ndarray, params: Params, fast: bool):
    """One plan with the speed-ups on or off (stretch.FAST); returns (plan, process CPU s)."""
    from .mesh import stretch

    stretch.FAST = fast
    try:
        c = time.process_time()
        plan = plan_mesh(vertices, faces, params)
        return plan, time.process_time() - c
    finally:
        stretch.FAST = True


def bench_mesh(name: str, vertices: np.ndarray, faces: np.ndarray, repeat: int,
               params: Params | None = None, out=sys.stdout, reference: bool = False
               ) -> dict[str, float]:
    """Print and return median stage times [s] for one mesh. ``reference``: also plan with the
    speed-ups off (stretch.FAST = False) in the same runs, interleaved, and print that line and
    the two plans' largest ring-length difference."""
    params = params or Params()
    modes = (True, False) if reference else (True,)
    for fast in modes:
        _timed_plan(vertices, faces, params, fast)  # warm-up: numba caches, imports
    runs: dict[bool, dict[str, list[float]]] = {m: {} for m in modes}
    base = []
    plans: dict[bool, object] = {}
    for _ in range(repeat):
        base.append(_baseline(vertices, faces, params))
        for fast in modes:
            plan, cpu = _timed_plan(vertices, faces, params, fast)
            plans[fast] = plan
            for k, v in plan.timing_s.items():
                runs[fast].setdefault(k, []).append(v)
            runs[fast].setdefault("cpu", []).append(cpu)
    b = statistics.median(base)
    result: dict[str, float] = {}
    for fast in modes:
        med = {k: statistics.median(v) for k, v in runs[fast].items()}
        plan = plans[fast]
        stages = " ".join(f"{k} {v * 1000:.1f}" for k, v in med.items() if k not in ("total", "cpu"))
        label = name if fast else f"{name} (reference)"
        out.write(f"{label:28s} faces {plan.mesh.faces:7d}  total {med['total'] * 1000:8.1f} ms  "
                  f"({med['total'] / b:7.0f} x dijkstra {b * 1000:.2f} ms)  cpu "
                  f"{med['cpu'] * 1000:8.1f} ms  rings {len(plan.rings):3d} grasps "
                  f"{len(plan.grasps):4d}  [{stages}]\n")
        if fast:
            result = med
    if reference:
        fp, rp = plans[True], plans[False]
        same = len(fp.rings) == len(rp.rings) and len(fp.grasps) == len(rp.grasps)
        rel = max((abs(a.length - r.length) / r.length for a, r in zip(fp.rings, rp.rings)),
                  default=0.0)
        out.write(f"{'':28s} same ring and grasp counts: {same}; largest ring-length "
                  f"difference {rel:.1e} (relative)\n")
    out.flush()
    return result


def run(sizes: Sequence[int] = (5000, 20000, 100000), repeat: int = 5,
        meshes: Sequence[Path] | None = None, reference: bool = False) -> None:
    from .objects.shapes import bottle, genus2, mug

    print(f"median of {repeat} runs per mesh; stage times in ms; baseline = one multi-source "
          f"scipy Dijkstra on the same mesh, measured in the same run")
    for n in sizes:
        for name, fn in (("bottle", bottle), ("mug", mug), ("genus2", genus2)):
            m = fn(faces_hint=n)
            bench_mesh(f"{name}-{n}", m.vertices, m.faces, repeat, reference=reference)
    paths = list(meshes) if meshes is not None else sorted(SHARED.glob("*.*")) if SHARED.is_dir() else []
    for p in paths:
        if p.suffix.lower() not in (".obj", ".ply", ".off", ".stl"):
            continue
        V, F = load_mesh(p)
        params = mesh_params(V)
        try:
            bench_mesh(p.name, V, F, repeat, params, reference=reference)
        except Exception as exc:  # report and go on: a benchmark covers what it can
            print(f"{p.name:28s} failed: {exc}")
