"""The first plan in a fresh process: with numba's kernel cache empty (cold) and filled (warm).

    python bench/bench_first_plan.py                  # demo bottle and a scanned bottle, 3 each
    python bench/bench_first_plan.py --runs 5 --only demo

Each run is a new ``python -m rope_caging.cli`` process, one core (NUMBA_NUM_THREADS=1), timed
from start to exit (imports, kernel loading or compiling, the plan). *cold*: NUMBA_CACHE_DIR is a
new empty directory, so numba compiles every kernel the plan calls (what the first plan after an
install paid before the kernels were compiled at install time); *warm*: the directory a previous
run filled; *installed*: the cache the package was installed with (NUMBA_CACHE_DIR unset). The
cloud is a 3-view synthetic scan of the demo bottle (objects.synthetic.scan_object), written once
into the work directory. Medians over ``--runs`` processes; the machine may be shared.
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


def _run(args: list[str], cache: str | None) -> float:
    env = dict(os.environ, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    env.pop("NUMBA_CACHE_DIR", None)
    if cache is not None:
        env["NUMBA_CACHE_DIR"] = cache
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "rope_caging.cli", *args], cwd=ROOT, env=env,
                   check=True, stdout=subprocess.DEVNULL)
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
    for name, args in cases.items():
        if a.only and name != a.only:
            continue
        cold, warm, inst = [], [], []
        for i in range(a.runs):
            cache = tempfile.mkdtemp(prefix="cache_", dir=a.work)
            if not a.no_cold:
                cold.append(_run(args, cache))
            else:
                _run(args, cache)
            warm.append(_run(args, cache))
            inst.append(_run(args, None))
        line = f"{name:6s}"
        if cold:
            line += f" cold {statistics.median(cold):6.1f} s"
        line += (f"  warm {statistics.median(warm):6.2f} s  installed cache "
                 f"{statistics.median(inst):6.2f} s  (medians of {a.runs} processes)")
        print(line, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
