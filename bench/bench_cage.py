"""Cage stage time against other versions of the package, and whether its records agree:
`NUMBA_NUM_THREADS=1 python3 bench/bench_cage.py --version baseline=/tmp/base --version
before=/tmp/before --version after=. [--repeat 5] [--meshes NAME_OR_PATH ...] [--records]`.

Each ``--version NAME=ROOT`` is a source tree (a checkout or ``git archive`` of the repository,
holding ``rope_caging/``); the first is the baseline the ratios are against, the last the version
measured. Per mesh one worker process per version imports the package from its ROOT, plans the
mesh once without grasps and keeps a deep copy of what its pipeline hands to the cage stage
(``classify``'s arguments, and the rest of the stage's inputs). The driver then asks the workers in
turn, ``--repeat`` times (the order rotated each round), to time that stage - ``classify``, the
handle message where the version has one, ``rank_rings`` - on a fresh copy of the snapshot, so the
versions are interleaved on a noisy machine and every run starts from the state a real plan has.
Prints per mesh the ring counts into the stage, the median wall and process-CPU times [ms] of each
version and the last one's ratios to the first (and to the second, with three versions or more);
on a loaded machine the CPU columns are the steadier ones. A synthetic shape is built once, by the
last version's builder, and planned by every version (the builders changed between versions).

``--records``: also compare the cage record of every ring (kind, length, escape length, margin,
escape route, stability, linking, family extent, reason, escape width) between the versions after
the first (so it needs three versions at least), planned with ``cage.keep_all`` (so every ring gets one): equal floats to 1e-12 relative,
everything else exactly. Meshes: the shared bench models by file name or path, and ``bottle-N``,
``mug-N``, ``genus2-N`` (the synthetic shapes with about N faces)."""
from __future__ import annotations

import argparse
import copy
import json
import math
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

SHARED = next((p for p in (Path(__file__).resolve().parents[1].parent / "shared" / "meshes",
                           Path("/work/shared/meshes")) if p.is_dir()), Path("meshes"))
BENCH = ["bottle-20000", "mug-20000", "genus2-20000", "3holes.off", "YcbPowerDrill.obj",
         "armadillo.obj", "bob_tri.obj", "feline.off", "horse.ply", "quadknot.obj", "repellent.obj",
         "rocker-arm.obj", "spot.obj", "torus.STL", "venus-original.off", "venus.off"]


# ---------------------------------------------------------------------------------------------
# worker: one version of the package


def _load(name: str):
    """(vertices, faces, mm units?) of a bench mesh in the imported version of the package."""
    import numpy as np

    import rope_caging.pipeline as pl
    if _synthetic(name):
        base, _, n = name.partition("-")
        try:
            from rope_caging.objects import shapes
        except ImportError:  # the flat layout
            from rope_caging import shapes
        m = getattr(shapes, base)(faces_hint=int(n))
        return m.vertices, m.faces, False
    if name.endswith(".npz"):  # a synthetic shape made once for every version (make_shape)
        z = np.load(name)
        return z["vertices"], z["faces"], False
    p = Path(name)
    if not p.exists():
        p = SHARED / name
    V, F = pl.load_mesh(p)
    diag = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
    return V, F, diag > pl.Params()["max_object_size"]  # as rope_caging.benchmark decides


def _synthetic(name: str) -> bool:
    base, _, n = name.partition("-")
    return base in ("bottle", "mug", "genus2") and n.isdigit()


def make_shape(root: str, name: str, out: str) -> None:
    """Write the synthetic shape ``name`` of the package at ``root`` to ``out`` (.npz), so that
    every version plans the same mesh (the shape builders changed between versions)."""
    import numpy as np
    sys.path.insert(0, str(Path(root).resolve()))
    V, F, _ = _load(name)
    np.savez(out, vertices=V, faces=F)


def _jsonable(x):
    import numpy as np
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return repr(x)
    return x


def worker(root: str, mesh: str, keep_all: bool) -> None:
    sys.path.insert(0, str(Path(root).resolve()))
    import rope_caging
    import rope_caging.pipeline as pl
    assert Path(rope_caging.__file__).resolve().is_relative_to(Path(root).resolve()), \
        f"imported {rope_caging.__file__}, not from {root}"
    V, F, mm = _load(mesh)
    params = pl.Params()
    if mm:
        params = params.replace(mesh_units="mm")
    if keep_all:
        params = params.replace(**{"cage.keep_all": True})
    real_classify, real_rank = pl.classify, pl.rank_rings
    real_cover = getattr(pl, "handle_coverage", None)
    snap: dict = {}

    def classify(*args):
        if "classify" not in snap:
            snap["classify"] = copy.deepcopy(args)
        return real_classify(*args)

    def cover(genus, verified, seeds, rings):
        snap.setdefault("seeds", copy.deepcopy(seeds))
        return real_cover(genus, verified, seeds, rings)

    pl.classify = classify
    if real_cover is not None:
        pl.handle_coverage = cover
    plan = pl.plan_mesh(V, F, params, grasps=False)
    pl.classify, pl.handle_coverage = real_classify, real_cover
    out = sys.stdout
    out.write(json.dumps({"ready": True, "faces": int(plan.mesh.faces), "rings": len(plan.rings),
                          "plan_cage_s": plan.timing_s["cage"], "file": rope_caging.__file__})
              + "\n")
    out.flush()
    last = None
    for line in sys.stdin:
        cmd = line.strip()
        if cmd == "quit":
            break
        surface, rings, sleeves, prm, step = copy.deepcopy(snap["classify"])
        c = time.process_time()
        t = time.perf_counter()
        classified = rings
        kept, _ = real_classify(surface, rings, sleeves, prm, step)
        if real_cover is not None:
            from rope_caging.cage.linking import solid_basis
            real_cover(surface.genus, solid_basis(surface).verified, snap.get("seeds"), classified)
        real_rank(kept, prm["max_rings"])
        dt = time.perf_counter() - t
        cpu = time.process_time() - c
        last = classified
        if cmd == "records":
            rec = [None if r.cage is None else _jsonable(r.cage.to_dict()) for r in last]
            out.write(json.dumps({"s": dt, "cpu": cpu, "records": rec}) + "\n")
        else:
            out.write(json.dumps({"s": dt, "cpu": cpu}) + "\n")
        out.flush()


# ---------------------------------------------------------------------------------------------
# driver


def _same(a, b, path="") -> list[str]:
    """Differences between two JSON values (floats to 1e-12 relative)."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = [f"{path}.{k}: only in one" for k in set(a) ^ set(b)]
        for k in sorted(set(a) & set(b)):
            out += _same(a[k], b[k], f"{path}.{k}")
        return out
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: length {len(a)} != {len(b)}"]
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in _same(x, y, f"{path}[{i}]")]
    if isinstance(a, float) or isinstance(b, float):
        if isinstance(a, (int, float)) and isinstance(b, (int, float)) and \
                abs(a - b) <= 1e-12 * max(abs(a), abs(b), 1e-300):
            return []
        return [f"{path}: {a!r} != {b!r}"]
    return [] if a == b else [f"{path}: {a!r} != {b!r}"]


def _start(root: str, mesh: str, keep_all: bool) -> tuple[subprocess.Popen, dict]:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", root, mesh]
    if keep_all:
        cmd.append("--keep-all")
    env = dict(os.environ, NUMBA_NUM_THREADS=os.environ.get("NUMBA_NUM_THREADS", "1"))
    p = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env,
                         cwd=str(Path(root).resolve()))
    line = p.stdout.readline()
    if not line:
        raise RuntimeError(f"worker {root} {mesh} failed")
    return p, json.loads(line)


def _ask(p: subprocess.Popen, cmd: str) -> dict:
    p.stdin.write(cmd + "\n")
    p.stdin.flush()
    line = p.stdout.readline()
    if not line:
        raise RuntimeError("worker died")
    return json.loads(line)


def bench(mesh: str, versions: list[tuple[str, str]], repeat: int, records: bool) -> dict:
    if _synthetic(mesh):  # one mesh for every version: the last one's shape builder
        out = str(Path(os.environ.get("TMPDIR", "/tmp")) / f"bench_cage_{os.getpid()}_{mesh}.npz")
        subprocess.run([sys.executable, str(Path(__file__).resolve()), "--make-shape",
                        versions[-1][1], mesh, out], check=True, cwd=str(Path(versions[-1][1]).resolve()))
        mesh_arg = out
    else:
        mesh_arg = mesh
    procs = [_start(root, mesh_arg, False) for _, root in versions]
    times: list[list[float]] = [[] for _ in versions]
    cpus: list[list[float]] = [[] for _ in versions]
    try:
        for p, _ in procs:
            _ask(p, "time")  # warm-up: the first run after planning
        for k in range(repeat):
            n = len(versions)
            for j in range(n):
                i = (j + k) % n
                r = _ask(procs[i][0], "time")
                times[i].append(r["s"])
                cpus[i].append(r["cpu"])
    finally:
        for p, _ in procs:
            p.stdin.write("quit\n")
            p.stdin.flush()
            p.wait()
    med = [statistics.median(t) * 1e3 for t in times]
    cpu = [statistics.median(t) * 1e3 for t in cpus]
    row = {"mesh": mesh, "faces": [p[1]["faces"] for p in procs],
           "rings": [p[1]["rings"] for p in procs], "ms": med, "cpu_ms": cpu,
           "all_ms": [[x * 1e3 for x in t] for t in times],
           "all_cpu_ms": [[x * 1e3 for x in t] for t in cpus]}
    if records and len(versions) > 2:
        recs = []
        for _, root in versions[1:]:
            p, _ = _start(root, mesh_arg, True)
            recs.append(_ask(p, "records")["records"])
            p.stdin.write("quit\n")
            p.stdin.flush()
            p.wait()
        diffs = [d for r in recs[1:] for d in _same(recs[0], r)]
        row["records"] = len(recs[0])
        row["record_diffs"] = diffs
    return row


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worker", nargs=2, metavar=("ROOT", "MESH"), help=argparse.SUPPRESS)
    ap.add_argument("--keep-all", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--make-shape", nargs=3, help=argparse.SUPPRESS)
    ap.add_argument("--version", action="append", default=[], metavar="NAME=ROOT")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--meshes", nargs="*", default=None)
    ap.add_argument("--records", action="store_true")
    ap.add_argument("--json", type=Path, default=None, help="write the rows here too")
    a = ap.parse_args(argv)
    if a.worker:
        worker(a.worker[0], a.worker[1], a.keep_all)
        return 0
    if a.make_shape:
        make_shape(*a.make_shape)
        return 0
    versions = [tuple(v.split("=", 1)) for v in a.version]
    if not versions or any(len(v) != 2 for v in versions):
        ap.error("give --version NAME=ROOT at least once")
    if a.records and len(versions) < 3:
        # the records are compared among the versions after the baseline (whose records may
        # predate fields the later ones have): with one such version there is nothing to compare
        ap.error("--records compares the versions after the first: give at least three "
                 "--version (baseline, the reference to compare with, the version measured)")
    names = [v[0] for v in versions]
    ratios = f"{names[-1]}/{names[0]}" + (f" {names[-1]}/{names[1]}" if len(names) > 2 else "")
    head = (f"{'mesh':20s} {'faces':>7s} {'rings':>9s} | wall: " + " ".join(f"{n:>9s}" for n in names)
            + f" {ratios} | cpu: " + " ".join(f"{n:>9s}" for n in names) + f" {ratios}")
    print(f"cage stage, median of {a.repeat} interleaved runs [ms] (wall and process CPU), "
          f"NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS', '1')}\n{head}", flush=True)
    rows = []
    for mesh in a.meshes or BENCH:
        try:
            row = bench(mesh, versions, a.repeat, a.records)
        except Exception as exc:  # report and go on
            print(f"{mesh:20s} failed: {exc}", flush=True)
            continue
        rows.append(row)
        line = f"{mesh:20s} {row['faces'][-1]:7d} {'/'.join(map(str, row['rings'])):>9s} |"
        for key in ("ms", "cpu_ms"):
            ms = row[key]
            line += (" wall: " if key == "ms" else " | cpu: ") + " ".join(f"{x:9.1f}" for x in ms)
            line += f" {ms[-1] / ms[0]:6.2f}" + (f" {ms[-1] / ms[1]:6.2f}" if len(ms) > 2 else "")
        if "records" in row:
            line += (f" | records: {row['records']} rings, "
                     + ("identical" if not row["record_diffs"] else
                        f"{len(row['record_diffs'])} DIFFER: {row['record_diffs'][:3]}"))
        print(line, flush=True)
    if a.json:
        a.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
