"""What the topological certificate and the homology seeds cost:
`python3 bench/bench_topology.py [--size 100000] [--repeat 3] [--meshes PATH ...]`.

Per mesh, in the same run and alternating: the full plan (grasps included) without homology
seeds and with them; then, timed alone on a fresh surface, what the topological stages add:
the solid basis and the seeds, stretching the seeds, and the linking numbers of every returned
ring. Prints medians [ms] and the added time as a fraction of the plan without seeds (the
difference of the two plan totals is given too, but on a shared machine it is mostly noise)."""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rope_caging.benchmark import SHARED, mesh_params  # noqa: E402
from rope_caging.cage.linking import homology_seeds, is_linked, ring_linking, solid_basis  # noqa: E402
from rope_caging.model.params import Params  # noqa: E402
from rope_caging.pipeline import plan_mesh  # noqa: E402
from rope_caging.mesh.prepare import load_mesh  # noqa: E402
from rope_caging.mesh.stretch import stretch_all  # noqa: E402
from rope_caging.mesh.surface import build_surface  # noqa: E402


def bench(name: str, V: np.ndarray, F: np.ndarray, params: Params, repeat: int) -> None:
    off = params.replace(homology_seeds=False)
    plan_mesh(V, F, params)  # warm-up (numba caches, imports)
    runs: dict[str, list[float]] = {k: [] for k in ("off", "on", "seeds", "stretch", "cert")}
    for _ in range(repeat):
        p0 = plan_mesh(V, F, off)
        p = plan_mesh(V, F, params)
        runs["off"].append(p0.timing_s["total"])
        runs["on"].append(p.timing_s["total"])
        surf = build_surface(p.vertices, p.faces)  # a fresh surface: nothing cached
        t = time.perf_counter()
        seeds = homology_seeds(surf)  # builds the solid basis too
        runs["seeds"].append(time.perf_counter() - t)
        t = time.perf_counter()
        stretch_all(surf, seeds, params["max_stretch_rounds"])
        runs["stretch"].append(time.perf_counter() - t)
        t = time.perf_counter()
        basis = solid_basis(surf)  # cached by now: the rings' linking numbers are the cost
        lk = [ring_linking(surf, r.points, r.normals, basis) for r in p.rings]
        runs["cert"].append(time.perf_counter() - t)
    m = {k: statistics.median(v) for k, v in runs.items()}
    added = m["seeds"] + m["stretch"] + m["cert"]
    print(f"{name:22s} faces {len(p.faces):7d} g {surf.genus}  plan without seeds {m['off'] * 1e3:8.1f}  "
          f"(with {m['on'] * 1e3:8.1f})  basis+seeds {m['seeds'] * 1e3:6.1f}  stretching "
          f"{len(seeds)} seeds {m['stretch'] * 1e3:6.1f}  linking of {len(p.rings)} rings "
          f"{m['cert'] * 1e3:6.1f}  -> added {added * 1e3:6.1f} ms = {100 * added / m['off']:4.1f} % "
          f"of the plan without; linked rings {sum(map(is_linked, lk))}", flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=100000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--meshes", nargs="*", type=Path, default=None)
    a = ap.parse_args(argv)
    from rope_caging.objects.shapes import bottle, genus2, mug

    print(f"median of {a.repeat} runs, ms; 'added' = basis and seeds + stretching them + linking")
    for fn in (bottle, mug, genus2):
        m = fn(faces_hint=a.size)
        bench(f"{fn.__name__}-{a.size}", m.vertices, m.faces, Params(), a.repeat)
    paths = a.meshes if a.meshes is not None else sorted(SHARED.glob("*.*")) if SHARED.is_dir() else []
    for path in paths:
        if path.suffix.lower() not in (".obj", ".ply", ".off", ".stl"):
            continue
        V, F = load_mesh(path)
        if len(F) < 0.5 * a.size:
            continue
        params = mesh_params(V)
        bench(path.name, V, F, params, a.repeat)
    return 0


if __name__ == "__main__":
    sys.exit(main())
