"""The first plan in a fresh process: with numba's kernel cache empty (cold), filled by the
install's compile step only (installed), and filled by a plan of the same input (warm).

    python bench/bench_first_plan.py                  # demo bottle and a scanned bottle, 3 each
    python bench/bench_first_plan.py --runs 5 --only demo

Each run is a new ``python -m rope_caging.cli`` process, one core (NUMBA_NUM_THREADS=1), timed
from start to exit (imports, loading or compiling the kernels, the plan), each with a new
NUMBA_CACHE_DIR. *cold*: the directory is empty, numba compiles every kernel the plan calls (the
first plan after an install before the build compiled them); *installed*: the directory was
filled by ``python -m rope_caging.kernels`` alone (what setup.py runs when it builds the package;
its time is reported as *compile step*); *warm*: the directory the cold run filled. The cloud
is a 3-view synthetic scan of the demo bottle (objects.synthetic.scan_object), written once into
the work directory. Medians over ``--runs`` processes; the machine may be shared.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _run(args: list[str], cache: str, module: str = "rope_caging.cli") -> float:
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1", NUMBA_CACHE_DIR=cache)
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", module, *args], cwd=ROOT, env=env, check=True,
                   stdout=subprocess.DEVNULL)
    return time.perf_counter() - t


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
        cold, warm, ahead, inst = [], [], [], []
        for _ in range(a.runs):
            if not a.no_cold:
                cache = tempfile.mkdtemp(prefix="cache_", dir=a.work)
                cold.append(_run(args, cache))
                warm.append(_run(args, cache))
            cache = tempfile.mkdtemp(prefix="cache_", dir=a.work)
            ahead.append(_run([], cache, module="rope_caging.kernels"))
            inst.append(_run(args, cache))
        line = f"{name:6s}"
        if cold:
            line += f" cold {med(cold):6.1f} s  warm {med(warm):6.2f} s "
        line += (f" installed {med(inst):6.2f} s  (compile step {med(ahead):6.1f} s; medians of "
                 f"{a.runs} processes)")
        print(line, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
