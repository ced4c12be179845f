"""The first plan in a fresh process: with numba's kernel cache empty (cold), filled by the
install's compile step only (installed), and filled by a plan of the same input (warm).

    python bench/bench_first_plan.py                  # demo bottle and a scanned bottle, 3 each
    python bench/bench_first_plan.py --runs 5 --only demo

Each run is a new ``python -m rope_caging.cli`` process, one core (NUMBA_NUM_THREADS=1), timed
from start to exit (imports, loading or compiling the kernels, the plan), each with a new
NUMBA_CACHE_DIR. *cold*: the directory is empty, numba compiles every kernel the plan calls (the
first plan after an install before the build compiled them); *warm*: the directory the cold run
filled; *installed*: a directory filled by ``python -m rope_caging.kernels`` alone (what
setup.py runs when it builds the package; its time, once per input, is the *compile step*),
the same for every run (a plan that finds all its kernels there writes nothing to it). The cloud
is a 3-view synthetic scan of the demo bottle (objects.synthetic.scan_object), written once into
the work directory. Medians over ``--runs`` processes; the machine may be shared.
"""
from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


CPU: list[float] = []  # the child's CPU seconds of each _run, in order


def _run(args: list[str], cache: str, module: str = "rope_caging.cli") -> float:
    """Wall seconds of one fresh process (its CPU seconds appended to CPU)."""
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1", NUMBA_CACHE_DIR=cache)
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", module, *args], cwd=ROOT, env=env, check=True,
                   stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    CPU.append(r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime)
    return wall


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--only", choices=("demo", "cloud"))
    ap.add_argument("--no-cold", action="store_true", help="skip the cold runs")
    ap.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "rc_first_plan")
    a = ap.parse_args()
    a.work.mkdir(parents=True, exist_ok=True)
    cloud = a.work / "bottle_scan.ply"
    if not cloud.exists():
        sys.path.insert(0, str(ROOT))
        from rope_caging.objects import shapes, synthetic
        from rope_caging.perception.cloud import save_cloud

        save_cloud(cloud, synthetic.scan_object(shapes.SHAPES["bottle"]()).points)
    cases = {"demo": ["demo", "bottle"], "cloud": ["plan", str(cloud)]}
    med = statistics.median
    for name, args in cases.items():
        if a.only and name != a.only:
            continue
        times: dict[str, list[tuple[float, float]]] = {k: [] for k in
                                                       ("cold", "warm", "installed", "compile step")}

        def timed(key: str, *run_args: Any, **kw: Any) -> None:
            times[key].append((_run(*run_args, **kw), CPU[-1]))

        installed = tempfile.mkdtemp(prefix="cache_", dir=a.work)
        timed("compile step", [], installed, module="rope_caging.kernels")
        for _ in range(a.runs):
            if not a.no_cold:
                cache = tempfile.mkdtemp(prefix="cache_", dir=a.work)
                timed("cold", args, cache)
                timed("warm", args, cache)
            # the same cache each time: a plan that finds every kernel there writes nothing
            timed("installed", args, installed)
        cells = [f"{k} {med(w for w, _ in v):.2f} s (CPU {med(c for _, c in v):.2f} s)"
                 for k, v in times.items() if v]
        print(f"{name:6s} " + ", ".join(cells) + f"; medians of {a.runs} processes", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
