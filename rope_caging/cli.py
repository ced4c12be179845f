"""Command line: ``rope-caging plan | demo | replay | bench``.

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

from .errors import RopeCagingError
from .params import Params
from .results import Plan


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
    r.add_argument("--namespace", default="/rope_caging", help="namespace of the output topics")
    r.add_argument("--quiet", action="store_true", help="no progress lines")

    e = sub.add_parser("example-bag", help="write a small rosbag2 (meshes and synthetic scans of a "
                       "generated object) to try replay on")
    e.add_argument("out_bag", type=Path)
    e.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    e.add_argument("--shape", choices=_shape_names(), default="bottle")
    e.add_argument("--count", type=int, default=3)

    b = sub.add_parser("bench", help="time the stages on generated meshes (and ../shared/meshes)")
    b.add_argument("--sizes", nargs="+", type=int, default=[5000, 20000, 100000])
    b.add_argument("--repeat", type=int, default=5)
    b.add_argument("--meshes", nargs="*", type=Path, default=None, help="extra mesh files")
    return ap


def _shape_names() -> list[str]:
    from .shapes import SHAPES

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
        kind = "separating" if r.separating else "non-separating"
        w(f"  ring {r.id}: length {r.length:.4g} m (from {r.initial_length:.4g}), {kind}, "
          f"support {r.support}, moved {r.score:.4g} m, {len(r.points)} points\n")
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
            from .render import render_png

            render_png(plan, _suffixed(args.png, i, many))
        if args.html:
            from .html_view import write_html

            write_html(plan, _suffixed(args.html, i, many))
    if args.json:
        data: Any = [p.to_dict() for p in plans] if as_list else plans[0].to_dict()
        args.json.write_text(json.dumps(data))


def cmd_plan(args: argparse.Namespace) -> int:
    from .perception import is_cloud_file, load_cloud, plan_cloud
    from .pipeline import plan_file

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
    from .shapes import SHAPES

    params = _params(args)
    mesh = SHAPES[args.shape](faces_hint=args.faces)
    plan = plan_mesh(mesh.vertices, mesh.faces, params, grasps=not args.no_grasps,
                     input_info={"type": "mesh", "path": f"demo:{args.shape}"})
    summary(plan)
    _write_outputs([plan], args, as_list=False)
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from .replay import BagError, replay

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
    from .replay import write_example_bag

    path = write_example_bag(args.out_bag, args.storage, args.shape, args.count)
    print(f"wrote {path} ({args.storage}): /object/mesh (StampedMesh) and, with open3d, "
          f"/camera/points (PointCloud2)")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from .benchmark import run

    run(args.sizes, args.repeat, args.meshes)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        commands = {"plan": cmd_plan, "demo": cmd_demo, "replay": cmd_replay,
                    "example-bag": cmd_example_bag, "bench": cmd_bench}
        return commands[args.command](args)
    except RopeCagingError as exc:
        print(f"rope-caging: error: {exc}", file=sys.stderr)
        return 2
    except (OSError, ImportError) as exc:
        print(f"rope-caging: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
