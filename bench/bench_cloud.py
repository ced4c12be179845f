"""Per-stage time of the point-cloud path (cloud -> mesh -> plan), median of several runs.

    python bench/bench_cloud.py                 # 20k and 100k points, 5 runs each
    python bench/bench_cloud.py --points 20000 --runs 3 --shape mug --methods

Clouds: a shape from rope_caging.objects.shapes on a table, scanned by 3 virtual depth cameras with
2 mm depth noise and 1 % outliers, subsampled to the requested size; per-point viewpoints are
passed, as a calibrated multi-camera rig would. ``--methods`` also compares screened Poisson with
ball pivoting on the same object points (time, faces, open edges). Target: 20k points -> plan
in <= 3 s on this 2-core machine.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rope_caging.perception import cloud as P  # noqa: E402
from rope_caging.objects import shapes  # noqa: E402
from rope_caging.model.params import Params  # noqa: E402
from rope_caging.objects.synthetic import ring_cameras, scan_full, subsample  # noqa: E402


def make_cloud(shape: str, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """About ``n`` points: 3 views of the shape on a table (subsampled), and their viewpoints."""
    mesh = getattr(shapes, shape)()
    # camera resolution so that the three views together hold a little more than n points
    scale = 1.0
    for _ in range(4):
        w, h = int(160 * scale), int(120 * scale)
        cams = ring_cameras(3, distance=0.45, fov_deg=40.0, width=w, height=h,
                            target=(0.0, 0.0, 0.5 * float(mesh.bounds[1, 2])))
        r = scan_full(mesh, cams, noise=0.002, outliers=0.01, seed=seed)
        if len(r.points) >= n:
            break
        scale *= 1.1 * np.sqrt(n / len(r.points))
    both = subsample(np.hstack([r.points, r.viewpoints]), n, seed)
    return both[:, :3], both[:, 3:]


def run_once(points: np.ndarray, views: np.ndarray, params: Params, plan: bool
             ) -> dict[str, float]:
    t0 = time.perf_counter()
    if plan:
        (p,) = P.plan_cloud(points, params, camera=views)
        stages = {k: float(v) for k, v in p.timing_s.items()}
        stages["count.rings"] = len(p.rings)
        stages["count.grasps"] = len(p.grasps)
    else:
        res = P.cloud_to_meshes(points, params, camera=views, all_objects=False)
        stages = {f"perception.{k}": v for k, v in {**res.steps, **res.objects[0].steps}.items()}
    stages["wall"] = time.perf_counter() - t0
    return stages


def compare_methods(points: np.ndarray, views: np.ndarray, params: Params) -> None:
    """Poisson vs ball pivoting on the same object points (normals oriented along a spanning
    tree for both, then smoothed), before the table cut."""
    import trimesh

    obj = P.cloud_to_meshes(points, params, camera=views, all_objects=False).objects[0]
    normals = P.estimate_normals(obj.points, params["perception.normal_radius"],
                                 params["perception.normal_neighbors"])
    pts = P.smooth_points(obj.points, normals, params["perception.smooth_neighbors"])
    spacing = max(params["perception.voxel_size"], 1e-3)
    for name in ("poisson", "ball_pivoting"):
        t0 = time.perf_counter()
        if name == "poisson":
            depth = P.poisson_depth(pts, params["perception.resolution"],
                                    params["perception.poisson_depth"])
            vv, ff = P.poisson(pts, normals, depth)
        else:
            vv, ff = P.ball_pivoting(pts, normals, spacing)
        dt = time.perf_counter() - t0
        m = trimesh.Trimesh(vv, ff, process=True)
        edges = np.unique(m.edges_sorted, axis=0, return_counts=True)[1]
        print(f"    {name:14s} {dt:6.3f} s  {len(ff):7d} faces  "
              f"open edges {int(np.sum(edges == 1)):6d}  "
              f"non-manifold edges {int(np.sum(edges > 2)):4d}  components {m.body_count}"
              f"  (object: {len(obj.points)} points)")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, nargs="+", default=[20000, 100000])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--shape", default="bottle", choices=sorted(shapes.SHAPES))
    ap.add_argument("--mesh-only", action="store_true", help="skip the planner")
    ap.add_argument("--methods", action="store_true", help="compare Poisson and ball pivoting")
    args = ap.parse_args()
    try:
        import rope_caging.pipeline  # noqa: F401
        plan = not args.mesh_only
    except ImportError:
        print("note: rope_caging.pipeline is not there: timing the meshing only")
        plan = False
    params = Params()
    P.cloud_to_meshes(*make_cloud(args.shape, 5000, seed=99)[:1], params)  # warm-up (imports)
    for n in args.points:
        points, views = make_cloud(args.shape, n)
        runs = [run_once(points, views, params, plan) for _ in range(args.runs)]
        keys = [k for k in runs[0] if all(k in r for r in runs)]
        print(f"{args.shape}, {n} points, median of {args.runs} runs:")
        for k in keys:
            med = statistics.median(r[k] for r in runs)
            unit = "" if k.startswith("count.") else " s"
            print(f"  {k:28s} {med:8.3f}{unit}")
        if args.methods:
            compare_methods(points, views, params)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
