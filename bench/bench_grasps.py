"""Grasp-stage benchmark: `python bench/bench_grasps.py [--repeat 5] [--baseline DIR] [meshes...]`.

Plans the rings of each mesh once (no grasps), then times the grasp stage (`plan_grasps`) on those
same rings ``--repeat`` times and prints the median. With ``--baseline DIR`` (a checkout of another
revision, e.g. `git archive main | tar -x -C DIR`), the grasp stage of that revision is timed in the
same run on the same rings, alternating with ours, and the ratio is printed; ``--same-hand``
gives the baseline our hand geometry (else it runs with its own defaults).

``--pipeline`` (with ``--baseline``) compares the grasp stage of each revision's own pipeline:
each side plans its own rings (its own stages, its own defaults), and the timed call is what
that side's pipeline times as ``timing_s['grasps']`` (ours: ``plan_grasps`` on the caging rings
only; the baseline's: ``plan_grasps`` on all its rings), alternating, medians. Without mesh
arguments it also runs the generated bottle/mug/genus-2 of bench_plan.py (``--sizes``)."""
from __future__ import annotations

import argparse
import importlib
import pickle
import shutil
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rope_caging.benchmark import SHARED, mesh_params  # noqa: E402
from rope_caging.grasp.grasps import plan_grasps  # noqa: E402
from rope_caging.model.params import Params  # noqa: E402
from rope_caging.pipeline import plan_mesh  # noqa: E402
from rope_caging.mesh.prepare import load_mesh  # noqa: E402


def _baseline_module(root: Path):
    """The baseline's rope_caging package imported under another name."""
    dst = root / "rope_caging_baseline"
    if not dst.exists():
        shutil.copytree(root / "rope_caging", dst)
    sys.path.insert(0, str(root))
    known = _baseline_import("model.params").SPEC_BY_NAME
    return _baseline_import("grasp.grasps"), known


def _baseline_import(name: str):
    """A module of the baseline, in the layered layout (``grasp.grasps``) or the older flat one."""
    try:
        return importlib.import_module("rope_caging_baseline." + name)
    except ModuleNotFoundError:
        return importlib.import_module("rope_caging_baseline." + name.rsplit(".", 1)[-1])


def _accepts(spec, value) -> bool:
    """Whether the baseline's parameter spec accepts our value (else it keeps its own default:
    e.g. a range that our revision widened)."""
    try:
        spec.validate(value)
    except Exception:
        return False
    return True


def _cached_plan(cache: Path | None, key: str, make):
    f = cache / (key + ".pkl") if cache else None
    if f is not None and f.exists():
        return pickle.loads(f.read_bytes())
    plan = make()
    if f is not None:
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_bytes(pickle.dumps(plan))
    return plan


def _pipeline_inputs(args: argparse.Namespace, shared: Path) -> list[tuple[str, np.ndarray, np.ndarray]]:
    from rope_caging.objects.shapes import bottle, genus2, mug
    out = []
    if not args.meshes:
        for n in args.sizes:
            for name, fn in (("bottle", bottle), ("mug", mug), ("genus2", genus2)):
                m = fn(faces_hint=n)
                out.append((f"{name}-{n}", m.vertices, m.faces))
    paths = args.meshes or sorted(p for p in shared.glob("*.*")
                                  if p.suffix.lower() in (".obj", ".ply", ".off", ".stl"))
    for p in paths:
        V, F = load_mesh(p)
        out.append((p.name, V, F))
    return out


def pipeline_main(args: argparse.Namespace, shared: Path) -> int:
    """Each revision's grasp stage on its own pipeline's rings, interleaved, medians."""
    root = args.baseline
    _baseline_module(root)
    bpipe = importlib.import_module("rope_caging_baseline.pipeline")
    bgrasps = _baseline_import("grasp.grasps")
    BParams = _baseline_import("model.params").Params
    print(f"grasp stage of each side's pipeline, median of {args.repeat} interleaved runs [ms]; "
          f"baseline {root}")
    print(f"{'mesh':22s} {'faces':>6s} | {'rings':>5s} {'grasps':>6s} {'ours':>9s} | "
          f"{'rings':>5s} {'grasps':>6s} {'base':>9s} | ratio")
    for name, V, F in _pipeline_inputs(args, shared):
        params, bparams = Params(), BParams()
        if float(np.linalg.norm(V.max(axis=0) - V.min(axis=0))) > params["max_object_size"]:
            params, bparams = params.replace(mesh_units="mm"), bparams.replace(mesh_units="mm")
        try:
            plan = _cached_plan(args.cache, name + ".ours",
                                lambda: plan_mesh(V, F, params, grasps=False))
            bplan = _cached_plan(args.cache, name + ".base",
                                 lambda: bpipe.plan_mesh(V, F, bparams, grasps=False))
        except Exception as exc:  # report and go on
            print(f"{name:22s} failed: {exc}", flush=True)
            continue
        # what plan_surface hands to the grasp stage (no deadline)
        cage_rings = [r for r in plan.rings if r.cage is None or r.cage.kind != "none"]
        ours, theirs, same = [], [], []
        res = bres = sres = None
        # cheap meshes get more runs (a few ms are at the mercy of the other processes)
        while len(ours) < args.repeat or (sum(ours) + sum(theirs) < args.min_seconds
                                          and len(ours) < 200):
            t = time.perf_counter()
            res = plan_grasps(plan.vertices, plan.faces, cage_rings, params)
            ours.append(time.perf_counter() - t)
            t = time.perf_counter()
            bres = bgrasps.plan_grasps(bplan.vertices, bplan.faces, bplan.rings, bparams)
            theirs.append(time.perf_counter() - t)
            if args.same_rings:
                t = time.perf_counter()
                sres = bgrasps.plan_grasps(plan.vertices, plan.faces, cage_rings, bparams)
                same.append(time.perf_counter() - t)
        m, b = statistics.median(ours) * 1000, statistics.median(theirs) * 1000
        print(f"{name:22s} {len(plan.faces):6d} | {len(cage_rings):5d} {len(res.grasps):6d} "
              f"{m:9.1f} | {len(bplan.rings):5d} {len(bres.grasps):6d} {b:9.1f} | {m / b:5.2f}"
              f"  ({len(ours)} runs)"
              + (f"  baseline on our rings {statistics.median(same) * 1000:.1f} ms "
                 f"({len(sres.grasps)} grasps), ratio {m / (statistics.median(same) * 1000):.2f}"
                 if args.same_rings else ""),
              flush=True)
    return 0


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("meshes", nargs="*", type=Path)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--baseline", type=Path, default=None)
    ap.add_argument("--cache", type=Path, default=None, help="directory for the planned rings")
    ap.add_argument("--same-hand", action="store_true",
                    help="give the baseline our default hand geometry (tau_g, tau_f, finger "
                         "length, max opening), so that both check the same candidates")
    ap.add_argument("--pipeline", action="store_true",
                    help="each side's grasp stage on its own pipeline's rings (needs --baseline)")
    ap.add_argument("--sizes", type=int, nargs="*", default=[5000, 20000],
                    help="face counts of the generated meshes in --pipeline mode")
    ap.add_argument("--same-rings", action="store_true",
                    help="--pipeline: also time the baseline's grasp stage on our caging rings")
    ap.add_argument("--min-seconds", type=float, default=2.0,
                    help="--pipeline: repeat beyond --repeat until both sides took this long")
    args = ap.parse_args()
    if args.pipeline:
        if args.baseline is None:
            ap.error("--pipeline needs --baseline")
        return pipeline_main(args, SHARED)
    base, known = _baseline_module(args.baseline) if args.baseline else (None, {})
    shared = SHARED
    paths = args.meshes or sorted(p for p in shared.glob("*.*")
                                  if p.suffix.lower() in (".obj", ".ply", ".off", ".stl"))
    print(f"grasp stage, median of {args.repeat} runs [ms]" + (", baseline " + str(args.baseline) if base else ""))
    for p in paths:
        V, F = load_mesh(p)
        params = mesh_params(V)
        cached = args.cache / (p.name + ".pkl") if args.cache else None
        if cached is not None and cached.exists():
            plan = pickle.loads(cached.read_bytes())
        else:
            try:
                plan = plan_mesh(V, F, params, grasps=False)
            except Exception as exc:  # report and go on
                print(f"{p.name:24s} failed: {exc}")
                continue
            if cached is not None:
                cached.parent.mkdir(parents=True, exist_ok=True)
                cached.write_bytes(pickle.dumps(plan))
        bparams = {k: v for k, v in params.items() if k in known and _accepts(known[k], v)}
        if not args.same_hand:  # the baseline's own defaults
            for k in ("tau_g", "tau_f", "gripper.finger_length", "gripper.max_opening"):
                bparams.pop(k, None)
        ours, theirs = [], []
        res = bres = None
        for _ in range(args.repeat):
            t = time.perf_counter()
            res = plan_grasps(plan.vertices, plan.faces, plan.rings, params)
            ours.append(time.perf_counter() - t)
            if base is not None:
                t = time.perf_counter()
                bres = base.plan_grasps(plan.vertices, plan.faces, plan.rings, bparams)
                theirs.append(time.perf_counter() - t)
        m = statistics.median(ours) * 1000
        line = f"{p.name:24s} rings {len(plan.rings):3d} ours {m:8.1f} ms grasps {len(res.grasps):4d}"
        if base is not None:
            b = statistics.median(theirs) * 1000
            line += f"  baseline {b:8.1f} ms grasps {len(bres.grasps):4d}  ratio {m / b:5.2f}"
        print(line, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
