"""Batch benchmark: throughput of ``rope-caging batch`` against one ``rope-caging plan`` process
per input run one after another, on ../shared/meshes, in the same run; and the engine's
overhead per task.

    python3 bench/bench_batch.py [--meshes DIR] [--max-faces 25000] [--workers 1 2] [--repeat 3]
    python3 bench/bench_batch.py --engines      # Dask vs Ray: start-up, per-task overhead, memory

Modes run interleaved (sequential, batch with 1 worker, with 2 workers, then again) so that the
load of a shared machine affects them alike; figures are medians over the repeats. Plans only
(no pictures) in both, so the comparison is about scheduling, not rendering. Files the planner
refuses as they are get their options in OPTIONS (quadknot.obj is in millimetres).
"""
from __future__ import annotations

import argparse
import csv
import io
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rope_caging.benchmark import shared_meshes  # noqa: E402

OPTIONS = {"quadknot.obj": ["--units", "mm"]}  # per-input options the files need
MESH_SUFFIXES = (".obj", ".off", ".ply", ".stl")


def select(folder: Path, max_faces: int) -> tuple[list[Path], list[str]]:
    """Mesh files of ``folder`` with at most ``max_faces`` faces (MANIFEST.tsv, else trimesh)."""
    faces: dict[str, int] = {}
    manifest = folder / "MANIFEST.tsv"
    if manifest.is_file():
        with open(manifest, newline="") as fh:
            for r in csv.DictReader(fh, delimiter="\t"):
                faces[r["name"]] = int(r["faces"])
    chosen, notes = [], []
    for f in sorted(folder.iterdir()):
        if f.suffix.lower() not in MESH_SUFFIXES:
            continue
        n = faces.get(f.name)
        if n is None:
            import trimesh

            n = len(trimesh.load(f, force="mesh").faces)
        if n > max_faces:
            notes.append(f"skipped {f.name}: {n} faces > --max-faces {max_faces}")
        else:
            chosen.append(f)
    return chosen, notes


def sequential(files: list[Path], tmp: Path, sets: list[str]) -> dict:
    """One `python3 -m rope_caging.cli plan` process per input, one after another."""
    walls, ok = [], 0
    t0 = time.perf_counter()
    for f in files:
        t = time.perf_counter()
        r = subprocess.run([sys.executable, "-m", "rope_caging.cli", "plan", str(f),
                            *OPTIONS.get(f.name, []), *sets, "--json", str(tmp / f"{f.stem}.json")],
                           cwd=ROOT, capture_output=True, text=True)
        walls.append(time.perf_counter() - t)
        ok += r.returncode == 0
    return {"wall": time.perf_counter() - t0, "per_input": statistics.median(walls), "ok": ok}


def batched(files: list[Path], tmp: Path, workers: int, sets: list[str]) -> dict:
    from rope_caging.batch.inputs import parse_set
    from rope_caging.batch.run import run_batch
    from rope_caging.model.params import Params

    lst = tmp / "inputs.txt"
    lst.write_text("".join(f"{f} {' '.join(OPTIONS.get(f.name, []))}\n" for f in files))
    out = Path(tempfile.mkdtemp(prefix=f"w{workers}_", dir=tmp))
    params = Params(parse_set(sets[1::2]))
    t0 = time.perf_counter()
    res = run_batch([lst], out, params, workers=workers, pictures=False, stream=io.StringIO())
    wall = time.perf_counter() - t0
    tasks = [r["t_task"] for r in res.rows if r.get("t_task") is not None]
    return {"wall": wall, "per_input": statistics.median(tasks) if tasks else float("nan"),
            "ok": res.counts.get("ok", 0)}


def engine_overhead(workers: int, n: int = 200) -> dict:
    """Start-up of the embedded cluster; round trip and pipelined cost of a no-op task."""
    from rope_caging.batch.engine import Engine

    t = time.perf_counter()
    eng = Engine(workers=workers)
    startup = time.perf_counter() - t
    try:
        eng.submit(int, 0).result()
        rt = []
        for i in range(n):
            t = time.perf_counter()
            eng.submit(int, i).result()
            rt.append(time.perf_counter() - t)
        t = time.perf_counter()
        futs = [eng.submit(int, i) for i in range(5 * n)]
        eng.client.gather(futs)
        piped = (time.perf_counter() - t) / (5 * n)
    finally:
        eng.close()
    return {"startup": startup, "round_trip": statistics.median(rt), "pipelined": piped}


def _rss_tree() -> float:
    import psutil

    me = psutil.Process()
    return (me.memory_info().rss + sum(p.memory_info().rss for p in me.children(recursive=True))
            ) / 2 ** 20


def compare_engines(workers: int = 2, n: int = 200) -> None:
    """The measurement behind the engine choice: Dask.distributed vs Ray, embedded, 2 workers."""
    d = engine_overhead(workers, n)
    from rope_caging.batch.engine import Engine

    eng = Engine(workers=workers)
    eng.client.gather([eng.submit(int, i) for i in range(10)])
    d_mem = _rss_tree()
    eng.close()
    print(f"dask.distributed: start {d['startup']:.2f} s, no-op round trip "
          f"{d['round_trip'] * 1e3:.2f} ms, pipelined {d['pipelined'] * 1e3:.2f} ms/task, "
          f"resident {d_mem:.0f} MiB (driver + scheduler + {workers} workers)")
    try:
        import ray
    except ImportError:
        print("ray: not installed (pip install ray) - not measured")
        return
    t = time.perf_counter()
    ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
    noop = ray.remote(max_retries=0)(lambda x: x)
    ray.get([noop.remote(i) for i in range(workers)])
    startup = time.perf_counter() - t
    rt = []
    for i in range(n):
        t = time.perf_counter()
        ray.get(noop.remote(i))
        rt.append(time.perf_counter() - t)
    t = time.perf_counter()
    ray.get([noop.remote(i) for i in range(5 * n)])
    piped = (time.perf_counter() - t) / (5 * n)
    import psutil

    mem = 0.0
    for p in psutil.process_iter(["cmdline"]):  # ray's daemons are not our children
        try:
            cmd = " ".join(p.info["cmdline"] or [])
            if p.pid == os.getpid() or "ray" in cmd.split("/")[-1] or "raylet" in cmd \
                    or "gcs_server" in cmd or "ray::" in cmd or "default_worker.py" in cmd:
                mem += p.memory_info().rss / 2 ** 20
        except (psutil.Error, OSError):
            pass
    ray.shutdown()
    print(f"ray: start {startup:.2f} s, no-op round trip {statistics.median(rt) * 1e3:.2f} ms, "
          f"pipelined {piped * 1e3:.2f} ms/task, resident {mem:.0f} MiB")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--meshes", type=Path, default=shared_meshes())
    ap.add_argument("--max-faces", type=int, default=25000)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--engines", action="store_true", help="only compare Dask and Ray")
    args = ap.parse_args()
    if args.engines:
        compare_engines()
        return 0
    files, notes = select(args.meshes, args.max_faces)
    if not files:
        print(f"no mesh files in {args.meshes}")
        return 1
    sets = [a for s in args.set for a in ("--set", s)]
    for n in notes:
        print(n)
    print(f"{len(files)} inputs: " + ", ".join(f.name + (" " + " ".join(OPTIONS[f.name])
                                                          if f.name in OPTIONS else "")
                                                for f in files))
    print(f"load average at start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    runs: dict[str, list[dict]] = {}
    with tempfile.TemporaryDirectory(prefix="bench_batch_") as tmp_s:
        tmp = Path(tmp_s)
        for rep in range(args.repeat):
            r = sequential(files, tmp, sets)
            runs.setdefault("sequential plan", []).append(r)
            print(f"  repeat {rep}: sequential {r['wall']:.1f} s ({r['ok']} ok)", flush=True)
            for w in args.workers:
                r = batched(files, tmp, w, sets)
                runs.setdefault(f"batch, {w} worker(s)", []).append(r)
                print(f"  repeat {rep}: batch {w} worker(s) {r['wall']:.1f} s ({r['ok']} ok)",
                      flush=True)
    base = statistics.median(r["wall"] for r in runs["sequential plan"])
    print(f"\nmedians over {args.repeat} repeats, {len(files)} inputs "
          f"(wall includes process / cluster start-up):")
    print(f"{'mode':24s} {'wall [s]':>9s} {'objects/min':>12s} {'speed-up':>9s} "
          f"{'per input [s]':>14s} {'ok':>4s}")
    for mode, rs in runs.items():
        wall = statistics.median(r["wall"] for r in rs)
        per = statistics.median(r["per_input"] for r in rs)
        ok = min(r["ok"] for r in rs)
        print(f"{mode:24s} {wall:9.1f} {60 * len(files) / wall:12.1f} {base / wall:9.2f} "
              f"{per:14.2f} {ok:4d}")
    print("(per input: sequential = wall of one plan process incl. imports; batch = task time "
          "on its worker, warm)")
    ov = [engine_overhead(2) for _ in range(args.repeat)]
    print("engine (Dask, embedded, 2 workers): start-up "
          f"{statistics.median(o['startup'] for o in ov):.2f} s, "
          f"no-op task round trip {statistics.median(o['round_trip'] for o in ov) * 1e3:.2f} ms, "
          f"pipelined {statistics.median(o['pipelined'] for o in ov) * 1e3:.2f} ms/task")
    return 0


if __name__ == "__main__":
    sys.exit(main())
