"""Grasp-stage benchmark: `python bench/bench_grasps.py [--repeat 5] [--baseline DIR] [meshes...]`.

Plans the rings of each mesh once (no grasps), then times the grasp stage (`plan_grasps`) on those
same rings ``--repeat`` times and prints the median. With ``--baseline DIR`` (a checkout of another
revision, e.g. `git archive main | tar -x -C DIR`), the grasp stage of that revision is timed in the
same run on the same rings, alternating with ours, and the ratio is printed; ``--same-hand``
gives the baseline our hand geometry (else it runs with its own defaults)."""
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

from rope_caging.benchmark import SHARED  # noqa: E402
from rope_caging.grasps import plan_grasps  # noqa: E402
from rope_caging.params import Params  # noqa: E402
from rope_caging.pipeline import plan_mesh  # noqa: E402
from rope_caging.prepare import load_mesh  # noqa: E402


def _baseline_module(root: Path):
    """The baseline's rope_caging package imported under another name."""
    dst = root / "rope_caging_baseline"
    if not dst.exists():
        shutil.copytree(root / "rope_caging", dst)
    sys.path.insert(0, str(root))
    known = importlib.import_module("rope_caging_baseline.params").SPEC_BY_NAME
    return importlib.import_module("rope_caging_baseline.grasps"), known


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("meshes", nargs="*", type=Path)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--baseline", type=Path, default=None)
    ap.add_argument("--cache", type=Path, default=None, help="directory for the planned rings")
    ap.add_argument("--same-hand", action="store_true",
                    help="give the baseline our default hand geometry (tau_g, tau_f, finger "
                         "length, max opening), so that both check the same candidates")
    args = ap.parse_args()
    base, known = _baseline_module(args.baseline) if args.baseline else (None, {})
    shared = SHARED if SHARED.is_dir() else Path("/work/shared/meshes")  # from a worktree
    paths = args.meshes or sorted(p for p in shared.glob("*.*")
                                  if p.suffix.lower() in (".obj", ".ply", ".off", ".stl"))
    print(f"grasp stage, median of {args.repeat} runs [ms]" + (", baseline " + str(args.baseline) if base else ""))
    for p in paths:
        V, F = load_mesh(p)
        params = Params()
        if float(np.linalg.norm(V.max(axis=0) - V.min(axis=0))) > params["max_object_size"]:
            params = params.replace(mesh_units="mm")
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
        bparams = {k: v for k, v in params.items() if k in known}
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
