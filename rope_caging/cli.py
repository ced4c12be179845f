"""Command line: ``rope-caging plan | demo | replay | batch | bench | verify``.

Errors in the input are reported in one line naming the problem, with exit code 2; nothing is
written for a failed plan.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import yaml

from .model.errors import RopeCagingError
from .model.params import DEFAULT_NAMESPACE, Params
from .model.results import Plan


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="rope-caging", description=(
        "Caging grasps from ropes stretched on a 3D object's surface (Kwok et al., ICRA 2016)."))
    sub = ap.add_subparsers(dest="command", required=True)

    def outputs(p: argparse.ArgumentParser) -> None:
        p.add_argument("--up", nargs=3, type=float, metavar=("X", "Y", "Z"),
                       help="up direction (default: the 'up' parameter, +z)")
        p.add_argument("--config", type=Path, help="parameter YAML (config/params.yaml format)")
        p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                       help="override one parameter, e.g. --set num_isovalues=30 (repeatable)")
        p.add_argument("--json", type=Path, help="write the plan as JSON")
        p.add_argument("--save-mesh", type=Path, help="write the prepared mesh the rings refer to "
                       "(PLY, vertex coordinates in double precision)")
        p.add_argument("--png", type=Path, help="render the plan to a PNG (a few views)")
        p.add_argument("--html", type=Path, help="write a self-contained interactive 3D view")
        p.add_argument("--no-grasps", action="store_true", help="rings only")

    p = sub.add_parser("plan", help="plan on a mesh file (PLY/OBJ/STL/OFF) or a point cloud (PLY/PCD)")
    p.add_argument("path", type=Path)
    outputs(p)
    p.add_argument("--units", choices=("m", "cm", "mm", "in"), help="units of the mesh file "
                   "(it is scaled to metres)")
    p.add_argument("--fill-holes", action="store_true", help="try to close an open mesh")
    p.add_argument("--all-objects", action="store_true", help="point clouds: plan every object "
                   "(JSON: a list of plans, files get a _<i> suffix)")
    p.add_argument("--near", nargs=3, type=float, metavar=("X", "Y", "Z"),
                   help="point clouds: plan the object nearest this point")
    p.add_argument("--camera", nargs=3, type=float, metavar=("X", "Y", "Z"),
                   help="point clouds: sensor position in the cloud's frame (orients normals)")
    p.add_argument("--crop", nargs=6, type=float, metavar=("XMIN", "YMIN", "ZMIN", "XMAX", "YMAX", "ZMAX"),
                   help="point clouds: workspace box (sets perception.crop_min / crop_max)")

    d = sub.add_parser("demo", help="plan on a generated object: " + ", ".join(_shape_names()))
    d.add_argument("shape", choices=_shape_names())
    d.add_argument("--faces", type=int, default=6000, help="approximate face count")
    outputs(d)

    r = sub.add_parser("replay", help="replay a rosbag2 bag (mcap or sqlite3) through the planner")
    r.add_argument("in_bag", type=Path)
    r.add_argument("out_bag", type=Path)
    r.add_argument("--topics", nargs="+", help="input topics (default: all clouds and meshes)")
    r.add_argument("--config", type=Path)
    r.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    r.add_argument("--storage", choices=("mcap", "sqlite3"), help="output storage (default: input's)")
    r.add_argument("--namespace", default=DEFAULT_NAMESPACE,
                   help="namespace of the output topics (the launch file's default too)")
    r.add_argument("--quiet", action="store_true", help="no progress lines")

    e = sub.add_parser("example-bag", help="write a small rosbag2 (meshes and synthetic scans of a "
                       "generated object) to try replay on")
    e.add_argument("out_bag", type=Path)
    e.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    e.add_argument("--shape", choices=_shape_names(), default="bottle")
    e.add_argument("--count", type=int, default=3)

    _batch_parser(sub)

    sub.add_parser("compile", help="compile the numba kernels into numba's cache now (the build "
                   "does it at install; after a numba update or with NUMBA_CACHE_DIR set, the first "
                   "plan would wait for it)")

    _verify_parser(sub)

    b = sub.add_parser("bench", help="time the stages on generated meshes (and ../shared/meshes)")
    b.add_argument("--sizes", nargs="*", type=int, default=[5000, 20000, 100000],
                   help="generated bottles, mugs and genus-2 solids of about these face counts "
                   "(none: only --meshes)")
    b.add_argument("--repeat", type=int, default=5)
    b.add_argument("--meshes", nargs="*", type=Path, default=None, help="extra mesh files")
    b.add_argument("--reference", action="store_true", help="also plan with the speed-ups off "
                   "(same runs, interleaved) and compare the rings")
    return ap


def _batch_parser(sub: Any) -> None:
    a = sub.add_parser("batch", help="plan many meshes / bags as tasks on a distributed engine "
                       "(Dask), or compare two batch runs (--compare)")
    a.add_argument("inputs", nargs="*", type=Path, help="mesh files, bags, directories of them, "
                   "or list files (.txt: one input per line, with per-input options)")
    a.add_argument("--out", type=Path, help="output directory (plans, summary, index.html)")
    a.add_argument("--engine", choices=("local", "dask", "ray"), default=None,
                   help="local: an embedded Dask cluster (default); dask: the scheduler at "
                   "--address; ray: not supported (see README, Batch runs)")
    a.add_argument("--address", help="scheduler address of a running Dask cluster, e.g. "
                   "tcp://10.0.0.5:8786")
    a.add_argument("--workers", type=int, default=2, help="local cluster: worker processes")
    a.add_argument("--config", type=Path, help="parameter YAML (config/params.yaml format)")
    a.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    a.add_argument("--timeout", type=float, help="seconds per input (its worker is restarted)")
    a.add_argument("--no-grasps", action="store_true", help="rings only (mesh inputs)")
    a.add_argument("--no-pictures", action="store_true", help="no thumbnails / interactive views")
    a.add_argument("--retry", action="store_true", help="re-run inputs that failed or timed out")
    a.add_argument("--compare", nargs=2, type=Path, metavar=("DIR_A", "DIR_B"),
                   help="print what changed from run A to run B; exit 1 past a threshold")
    a.add_argument("--max-new-failures", type=int, default=0)
    a.add_argument("--max-grasp-drop", type=float, default=0.0,
                   help="fraction of an input's grasps it may lose (default 0)")
    a.add_argument("--max-lost-cages", type=int, default=0,
                   help="inputs allowed to lose caging rings")
    a.add_argument("--max-time-ratio", type=float, default=1.5,
                   help="median planning-time ratio B/A allowed")
    a.add_argument("--max-missing", type=int, default=0, help="inputs of A allowed to lack in B")


def _verify_parser(sub: Any) -> None:
    v = sub.add_parser("verify", help="a physics second opinion (pybullet; extra [verify]): shake a "
                       "rope around each ring of a plan and compare with its certificate")
    v.add_argument("plan", type=Path, help="plan JSON (rope-caging plan/demo --json)")
    v.add_argument("mesh", type=Path, help="the mesh file it was planned on (or its --save-mesh)")
    v.add_argument("--json", type=Path, help="write the verdicts as JSON")
    v.add_argument("--rings", nargs="+", type=int, help="ring ids to check (default: all)")
    v.add_argument("--radius", type=float, help="rope radius [m] (default: the plan's "
                   "cage.rope_radius)")
    v.add_argument("--factor", type=float, default=1.05, help="first rope length / ring length")
    v.add_argument("--max-factor", type=float, default=2.0, help="longest rope tried / ring length")
    v.add_argument("--steps", type=int, default=4, help="bisection steps on the length factor")
    v.add_argument("--directions", type=int, choices=(6, 14), default=14,
                   help="gravity directions (6 axes, or those and the 8 cube diagonals)")
    v.add_argument("--phase", type=float, default=0.3, help="simulated seconds per direction")
    v.add_argument("--links", type=int, help="capsules per rope (default: 2.5 radii each, 40-100)")
    v.add_argument("--budget", type=float, help="wall-clock seconds for the whole check")


def _shape_names() -> list[str]:
    from .objects.shapes import SHAPES

    return sorted(SHAPES)


def _params(args: argparse.Namespace) -> Params:
    params = Params.from_yaml(args.config) if getattr(args, "config", None) else Params()
    over: dict[str, Any] = {}
    for item in getattr(args, "set", []):
        if "=" not in item:
            raise RopeCagingError(f"--set expects NAME=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        over[k.strip()] = yaml.safe_load(v)
    if getattr(args, "up", None):
        over["up"] = list(args.up)
    if getattr(args, "units", None):
        over["mesh_units"] = args.units
    if getattr(args, "fill_holes", False):
        over["fill_holes"] = True
    if getattr(args, "crop", None):
        over["perception.crop_min"] = list(args.crop[:3])
        over["perception.crop_max"] = list(args.crop[3:])
    return Params({**dict(params), **over}) if over else params


def write_ply(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    """ASCII PLY with double-precision vertices (round-trips exactly: 17 significant digits)."""
    lines = ["ply", "format ascii 1.0", f"element vertex {len(vertices)}",
             "property double x", "property double y", "property double z",
             f"element face {len(faces)}", "property list uchar int vertex_indices", "end_header"]
    body = [f"{x!r} {y!r} {z!r}" for x, y, z in vertices.tolist()]
    body += [f"3 {a} {b} {c}" for a, b, c in faces.tolist()]
    path.write_text("\n".join(lines + body) + "\n")


def cage_text(r) -> str:
    """'topological cage', 'geometric cage, margin 0.022 m (escape 0.1 m)' or 'no cage (reason)'."""
    c = r.cage
    if c is None:
        return "not classified"
    if c.kind == "topological":
        return "topological cage" + (f" (family over {c.family_extent:.3g} m)" if c.family_extent else "")
    if c.kind == "geometric":
        return f"geometric cage, margin {c.margin:.3g} m (escape length {c.escape_length:.4g} m)"
    extra = f", margin {c.margin:.3g} m" if c.margin is not None else ""
    return f"no cage ({c.reason}{extra})"


def summary(plan: Plan, out=None) -> None:
    """A short human summary of a plan: mesh facts, critical points, rings, grasps, times."""
    m = plan.mesh
    w = (out or sys.stdout).write
    src = plan.input.get("path") or plan.input.get("type", "mesh")
    w(f"{src}: {m.vertices} vertices, {m.faces} faces, genus {m.genus}, "
      f"{m.components} input component(s), bbox diagonal {m.bbox_diagonal:.4g} m\n")
    if m.repairs and any(m.repairs.values()):
        w("  repairs: " + ", ".join(f"{k} {v}" for k, v in m.repairs.items() if v) + "\n")
    f = plan.field
    w(f"  up {np.round(plan.up, 4).tolist()}; ground: {len(f.sources)} vertices in "
      f"{f.ground_regions} region(s), chi(G) = {f.ground_euler}; g_max {f.g_max:.4g} m\n")
    c = plan.critical_counts()
    w(f"  critical points: {c['split']} split, {c['merge']} merge, {c['tail']} tail "
      f"(Morse: {f.ground_euler} - {c['split'] + c['merge']} + {c['tail']} = "
      f"{f.ground_euler - c['split'] - c['merge'] + c['tail']} = 2 - 2g)\n")
    for msg in plan.messages:
        w(f"  {msg}\n")
    for r in plan.rings[:10]:
        w(f"  ring {r.id}: {cage_text(r)}; length {r.length:.4g} m (from {r.initial_length:.4g}), "
          f"{'separating' if r.separating else 'non-separating'}, support {r.support}, "
          f"moved {r.moved:.4g} m, {len(r.points)} points\n")
    if len(plan.rings) > 10:
        w(f"  ... {len(plan.rings) - 10} more rings\n")
    if "grasps" in plan.timing_s:
        w(f"  grasps: {len(plan.grasps)} collision-free, {plan.rejected_grasps} rejected"
          + (" (" + ", ".join(f"{k} {v}" for k, v in sorted(plan.rejections.items())) + ")"
             if plan.rejections else "") + "\n")
        for g in plan.grasps[:3]:
            w(f"    ring {g.ring_id}: score {g.score:.4g} m, hand at {np.round(g.position, 4).tolist()}, quaternion "
              f"{np.round(g.orientation, 4).tolist()}, tips {np.round(g.fingertips, 4).tolist()}\n")
    w("  time: " + ", ".join(f"{k} {v * 1000:.1f} ms" for k, v in plan.timing_s.items()) + "\n")


def _suffixed(path: Path | None, i: int, many: bool) -> Path | None:
    if path is None or not many:
        return path
    return path.with_name(f"{path.stem}_{i}{path.suffix}")


def _write_outputs(plans: list[Plan], args: argparse.Namespace, as_list: bool) -> None:
    many = len(plans) > 1 or as_list
    for i, plan in enumerate(plans):
        if args.save_mesh:
            write_ply(_suffixed(args.save_mesh, i, many), plan.vertices, plan.faces)
        if args.png:
            from .views.render import render_png

            render_png(plan, _suffixed(args.png, i, many))
        if args.html:
            from .views.html import write_html

            write_html(plan, _suffixed(args.html, i, many))
    if args.json:
        data: Any = [p.to_dict() for p in plans] if as_list else plans[0].to_dict()
        args.json.write_text(json.dumps(data))


def _compile_notice() -> None:
    from .mesh.stretch import kernels_cached

    if kernels_cached() is False:
        print("compiling the numba kernels first (numba's cache has none for these sources, this "
              "numba and this CPU: a few minutes of CPU, once; the install normally does it, "
              "`rope-caging compile` does it ahead)", file=sys.stderr, flush=True)


def cmd_compile(args: argparse.Namespace) -> int:
    from .kernels import main as compile_kernels

    return compile_kernels()  # every stage of a plan on a small torus and a small bottle


def cmd_plan(args: argparse.Namespace) -> int:
    from .perception.cloud import is_cloud_file, load_cloud, plan_cloud
    from .pipeline import plan_file

    _compile_notice()
    params = _params(args)
    grasps = not args.no_grasps
    if is_cloud_file(args.path):
        plans = plan_cloud(load_cloud(args.path), params, all_objects=args.all_objects,
                           near=args.near, camera=args.camera, grasps=grasps)
        for p in plans:
            p.input["path"] = str(args.path)
    else:
        plans = [plan_file(args.path, params, grasps=grasps)]
    for p in plans:
        summary(p)
    _write_outputs(plans, args, as_list=args.all_objects)
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from .pipeline import plan_mesh
    from .objects.shapes import SHAPES

    _compile_notice()
    params = _params(args)
    mesh = SHAPES[args.shape](faces_hint=args.faces)
    plan = plan_mesh(mesh.vertices, mesh.faces, params, grasps=not args.no_grasps,
                     input_info={"type": "mesh", "path": f"demo:{args.shape}"})
    summary(plan)
    _write_outputs([plan], args, as_list=False)
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from .service.replay import BagError, replay

    try:
        report = replay(args.in_bag, args.out_bag, topics=args.topics, params=_params(args),
                        progress=not args.quiet, storage=args.storage, namespace=args.namespace)
    except BagError as exc:
        print(f"rope-caging: error: {exc}", file=sys.stderr)
        done = getattr(exc, "report", None)
        if done is not None:
            print(done.summary(), file=sys.stderr)
        return 2
    print(report.summary())
    return 0


def cmd_example_bag(args: argparse.Namespace) -> int:
    from .service.replay import write_example_bag

    path = write_example_bag(args.out_bag, args.storage, args.shape, args.count)
    print(f"wrote {path} ({args.storage}): /object/mesh (StampedMesh) and, with open3d, "
          f"/camera/points (PointCloud2)")
    return 0


def cmd_batch(args: argparse.Namespace) -> int:
    if args.compare:
        from .batch.compare import Thresholds, compare_dirs

        th = Thresholds(args.max_new_failures, args.max_grasp_drop, args.max_lost_cages,
                        args.max_time_ratio, args.max_missing)
        cmp = compare_dirs(args.compare[0], args.compare[1], th)
        print("\n".join(cmp.lines))
        for r in cmp.regressions:
            print(f"REGRESSION: {r}")
        return 1 if cmp.regressed else 0
    if not args.inputs or args.out is None:
        raise RopeCagingError("batch needs INPUTS and --out DIR (or --compare DIR_A DIR_B)")
    if args.engine == "ray":
        raise RopeCagingError("--engine ray is not supported: batches run on Dask.distributed, "
                              "chosen by measurement (README, Batch runs); use --engine local, "
                              "or --engine dask --address ADDR")
    if args.engine == "dask" and not args.address:
        raise RopeCagingError("--engine dask needs --address of a running scheduler")
    if args.engine == "local" and args.address:
        raise RopeCagingError("--engine local starts its own cluster; drop --address or use "
                              "--engine dask")
    if args.workers < 1:
        raise RopeCagingError(f"--workers must be at least 1, got {args.workers}")
    from .batch.engine import EngineMissing
    from .batch.run import run_batch

    try:
        res = run_batch(args.inputs, args.out, _params(args), workers=args.workers,
                        address=args.address, timeout=args.timeout, grasps=not args.no_grasps,
                        pictures=not args.no_pictures, retry=args.retry)
    except EngineMissing as exc:
        print(f"rope-caging: error: {exc}", file=sys.stderr)
        return 2
    c = res.counts
    print(f"batch: {len(res.rows)} inputs with results ({c.get('ok', 0)} ok, {c.get('error', 0)} "
          f"error, {c.get('timeout', 0)} timeout); ran {res.ran}, skipped {res.skipped} in "
          f"{res.wall_s:.1f} s; summary {args.out / 'summary.parquet'}, {args.out / 'index.html'}")
    return 130 if res.interrupted else 0


def cmd_verify(args: argparse.Namespace) -> int:
    from .verify.check import verify_files
    from .verify.rope import Shake, import_pybullet

    import_pybullet()  # before reading anything: say at once what is missing
    if args.links is not None and not 3 <= args.links <= 400:
        raise RopeCagingError(f"--links must be between 3 and 400, got {args.links}")
    res = verify_files(args.plan, args.mesh, radius=args.radius, factor=args.factor,
                       max_factor=args.max_factor, steps=args.steps, budget_s=args.budget,
                       rings=args.rings, links=args.links,
                       shake=Shake(directions=args.directions, phase_s=args.phase))
    print(res.text())
    if args.json:
        args.json.write_text(json.dumps(res.to_dict()))
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from .benchmark import run

    run(args.sizes, args.repeat, args.meshes, reference=args.reference)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        commands = {"plan": cmd_plan, "demo": cmd_demo, "replay": cmd_replay,
                    "example-bag": cmd_example_bag, "bench": cmd_bench, "compile": cmd_compile,
                    "batch": cmd_batch, "verify": cmd_verify}
        return commands[args.command](args)
    except RopeCagingError as exc:
        print(f"rope-caging: error: {exc}", file=sys.stderr)
        return 2
    except (OSError, ImportError) as exc:
        print(f"rope-caging: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
