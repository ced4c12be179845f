"""Ring stretching on one thread against all threads: `python bench/bench_threads.py MESH ...`.

Per mesh: prepare, field, topology and initial rings once, then stretch.stretch_all on all
initial rings with numba.set_num_threads(1) and with every thread, interleaved, --repeat times;
prints median wall and process CPU seconds and whether both gave the same sleeves (bit for bit)."""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numba
import numpy as np

# this checkout's package, not whichever one is installed (an editable install of another tree)
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rope_caging.benchmark import initial_sleeves
from rope_caging.mesh import stretch
from rope_caging.mesh.prepare import load_mesh


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("meshes", nargs="+")
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args(argv)
    most = numba.config.NUMBA_NUM_THREADS
    if most < 2:
        print(f"numba has {most} thread here (NUMBA_NUM_THREADS): nothing to compare")
        return 1
    print(f"stretch_all on every initial ring: median of {a.repeat}, wall / CPU seconds")
    for path in a.meshes:
        params, surface, _, sleeves = initial_sleeves(*load_mesh(path))
        wall: dict[int, list[float]] = {1: [], most: []}
        cpu: dict[int, list[float]] = {1: [], most: []}
        out = {}
        for _ in range(a.repeat):
            for k in (1, most):
                numba.set_num_threads(k)
                t, c = time.perf_counter(), time.process_time()
                out[k] = stretch.stretch_all(surface, sleeves, params["max_stretch_rounds"])[0]
                wall[k].append(time.perf_counter() - t)
                cpu[k].append(time.process_time() - c)
        numba.set_num_threads(most)
        same = all(x[0] == y[0] and np.array_equal(x[1].edges, y[1].edges)
                   and np.array_equal(x[1].t, y[1].t) for x, y in zip(out[1], out[most]))
        w1, wn = statistics.median(wall[1]), statistics.median(wall[most])
        print(f"{path.split('/')[-1]:22s} rings {len(sleeves):5d}  1 thread {w1:6.2f} / "
              f"{statistics.median(cpu[1]):6.2f}  {most} threads {wn:6.2f} / "
              f"{statistics.median(cpu[most]):6.2f}  speed-up {w1 / wn:4.2f}  same sleeves {same}",
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
