"""The point-cloud path (cloud -> mesh -> plan): per-stage times, and scans of the test objects.

    python bench/bench_cloud.py                 # 20k and 100k points, 5 runs each
    python bench/bench_cloud.py --points 20000 --runs 3 --shape mug --methods
    python bench/bench_cloud.py --points 20000 --cpu  # the perception steps in CPU seconds
    python bench/bench_cloud.py --scans         # every test object, 1/2/3 mm, fused and one view
    python bench/bench_cloud.py --scans --objects mug cup --noise 0.002 --views 3
    python bench/bench_cloud.py --table --runs 3  # table scans, ~20k object points, tilted frame
    python bench/bench_cloud.py --genus --noise 0.0015 0.0025 0.0035 --views 2 3 4 --seeds 1 2 3 \
        --objects bottle flat_bottle mug cup pitcher torus --method auto poisson

Timing clouds: a shape from rope_caging.objects.shapes on a table, scanned by 3 virtual depth cameras
with 2 mm depth noise and 1 % outliers, subsampled to the requested size; per-point viewpoints
are passed, as a calibrated multi-camera rig would. ``--methods`` also compares the grid
Poisson, open3d's screened Poisson and ball pivoting on the same object points (time, faces,
open edges); ``--method auto poisson`` plans with each reconstruction, their runs alternating.
Target: 20k points -> grasps in <= 1 s, a table scan in <= 2 s, one core (the default:
NUMBA_NUM_THREADS, OMP_NUM_THREADS and open3d's thread count set to 1; ``--all-cores`` lifts
that). The machine
may be shared: CPU time is the steadier figure, and a change is best judged by its ratio to a
baseline run in the same session; the machine reference printed before and after the runs
(``benchmark.machine_reference``: bench_plan's Dijkstra baseline on the generated 5k bottle)
puts figures from the machine's fast and slow hours in one unit.

``--scans``: the objects of objects.synthetic.household_objects (waisted and flat bottles, mug, cup,
pitcher, flat torus, genus 2 and 3), each scanned on its table (scan_object: 3 views
fused, or 1) at each noise level, planned from the cloud and compared with the plan on the
object's own mesh: reconstructed genus against the true one, handles removed / kept /
unresolved, cages (kind and length [mm]; a mesh cage is matched by a scan cage of the same kind
within 5 %), grasps, the fraction of the surface not observed, wall and CPU time [s].

``--genus``: the reconstruction alone over many scans (every --noise, --views and --seeds), each
--method on the same scan: per scan the genus, the surface used and the handles kept; per method
how many scans got the true genus, more handles or fewer.

``--table``: table scans like a fused real one: each test object (``--objects``) ray-cast by 3
cameras 30 degrees up at a resolution that puts about 20k points on the object, 2 mm depth
noise, 1 % outliers, the table in view, and the whole cloud (points and viewpoints) moved into
a tilted camera-like frame (rotated -110/5/30 degrees about x/y/z, shifted 0.7 m); per object
the median CPU time of the whole plan and of perception, its steps, genus, cages and grasps.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

if "--all-cores" not in sys.argv:  # one core, before numba and open3d start their pools
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    os.environ.setdefault("OMP_NUM_THREADS", "1")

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


def table_scan(mesh, n_object: int = 20000, noise: float = 0.002, seed: int = 7
               ) -> tuple[np.ndarray, np.ndarray, int]:
    """A fused 3-view table scan of ``mesh`` with about ``n_object`` points on the object, in a
    tilted frame: (points, per-point viewpoints, points on the object)."""
    from scipy.spatial.transform import Rotation

    from rope_caging.objects.synthetic import scan_object

    w, h = 320, 240
    for _ in range(4):
        s = scan_object(mesh, 3, noise=noise, seed=seed, width=w, height=h)
        k = int(np.sum(s.labels == 0))
        if abs(k - n_object) < 0.1 * n_object:
            break
        f = np.sqrt(n_object / k)
        w, h = int(w * f), int(h * f)
    rot = Rotation.from_euler("xyz", [-110.0, 5.0, 30.0], degrees=True).as_matrix()
    shift = np.array([0.05, -0.1, 0.7])
    return s.points @ rot.T + shift, s.viewpoints @ rot.T + shift, k


def table_scans(objects: list[str], runs: int, methods: list[str]) -> None:
    """Time the whole plan of each object's table scan (see --table); CPU seconds, medians. With
    several reconstruction methods their runs alternate (each run: every method once)."""
    from rope_caging.objects.synthetic import household_objects

    table = household_objects()
    P.STEP_CLOCK = time.process_time
    print(f"{'object':12s} {'method':8s} {'points':>7s} {'object':>6s} {'cpu':>6s} {'percep':>6s} "
          f"{'recon':>6s} {'faces':>5s} {'g':>2s} {'cages':24s} {'grasps':>6s}  steps (s)")
    for name in objects:
        pts, cam, k = table_scan(table[name])
        rows: dict[str, list] = {m: [] for m in methods}
        for _ in range(runs):
            for m in methods:
                c0 = time.process_time()
                (plan,) = P.plan_cloud(pts, {"perception.method": m}, camera=cam)
                rows[m].append((time.process_time() - c0, plan))
        for m in methods:
            cpu = statistics.median(r[0] for r in rows[m])
            steps = {s[11:]: statistics.median(r[1].timing_s[s] for r in rows[m])
                     for s in rows[m][0][1].timing_s if s.startswith("perception.")}
            plan = rows[m][-1][1]
            cs = " ".join(f"{kd[0]}{1000 * x:.0f}" for kd, x in cages(plan)) or "-"
            big = " ".join(f"{s} {t:.2f}" for s, t in steps.items() if t >= 0.02)
            print(f"{name:12s} {m:8s} {len(pts):7d} {k:6d} {cpu:6.2f} {sum(steps.values()):6.2f} "
                  f"{steps.get('reconstruct', 0.0):6.2f} {plan.mesh.faces:5d} "
                  f"{plan.mesh.genus:2d} {cs:24s} {len(plan.grasps):6d}  {big}", flush=True)


def run_once(points: np.ndarray, views: np.ndarray, params: Params, plan: bool
             ) -> dict[str, float]:
    t0, c0 = time.perf_counter(), time.process_time()
    if plan:
        (p,) = P.plan_cloud(points, params, camera=views)
        stages = {k: float(v) for k, v in p.timing_s.items()}
        stages["count.rings"] = len(p.rings)
        stages["count.grasps"] = len(p.grasps)
    else:
        res = P.cloud_to_meshes(points, params, camera=views, all_objects=False)
        stages = {f"perception.{k}": v for k, v in {**res.steps, **res.objects[0].steps}.items()}
    stages["wall"] = time.perf_counter() - t0
    stages["cpu"] = time.process_time() - c0
    return stages


def compare_methods(points: np.ndarray, views: np.ndarray, params: Params) -> None:
    """The grid Poisson, open3d's screened Poisson and ball pivoting on the same object points
    (normals oriented along a spanning tree for all, then smoothed), before the table cut."""
    import trimesh

    obj = P.cloud_to_meshes(points, params, camera=views, all_objects=False).objects[0]
    normals = P.estimate_normals(obj.points, params["perception.normal_radius"],
                                 params["perception.normal_neighbors"])
    pts = P.smooth_points(obj.points, normals, params["perception.smooth_neighbors"])
    spacing = max(params["perception.voxel_size"], 1e-3)
    noise, gap = P.cloud_noise(obj.points)
    extent = float(np.max(np.ptp(obj.points, axis=0)))
    cell = P.reconstruction_cell(noise, gap, extent, params)
    for name in ("grid", "poisson", "ball_pivoting"):
        t0 = time.perf_counter()
        if name == "grid":
            vv, ff, _, _ = P.grid_poisson(pts, normals, cell)
        elif name == "poisson":
            depth = P.poisson_depth(pts, cell, params["perception.poisson_depth"])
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


def cages(plan) -> list[tuple[str, float]]:
    """(kind, length [m]) of a plan's cages."""
    return [(r.cage.kind, float(r.length)) for r in plan.rings
            if r.cage is not None and r.cage.kind != "none"]


def matched(want: list[tuple[str, float]], got: list[tuple[str, float]]) -> int:
    """How many of the mesh plan's cages a scan cage of the same kind matches within 5 %."""
    return sum(any(k == kind and abs(g - length) <= 0.05 * length for k, g in got)
               for kind, length in want)


def scans(objects: list[str], noises: list[float], views: list[int], method: str) -> None:
    """Plan every object's scans and compare them with the plan on its mesh (see --scans), the
    scans reconstructed by ``method``."""
    from rope_caging.pipeline import plan_mesh
    from rope_caging.objects.synthetic import household_objects, scan_object

    def fmt(cs: list[tuple[str, float]]) -> str:
        return " ".join(f"{k[0]}{1000 * x:.0f}" for k, x in cs) or "-"

    table = household_objects()
    print(f"{'object':12s} {'g':>2s} {'noise':>5s} {'views':>5s} {'g_rec':>5s} {'handles':18s} "
          f"{'cages (mesh plan)':22s} {'cages (scan)':22s} {'match':>5s} {'grasps':>6s} "
          f"{'unseen':>6s} {'wall':>6s} {'cpu':>6s}")
    totals = {"genus": 0, "fused": 0, "matched": 0, "want": 0, "topo0": 0, "failed": 0}
    for name in objects:
        mesh = table[name]
        true_g = mesh.metadata["genus"]
        want = cages(plan_mesh(mesh.vertices, mesh.faces, grasps=False))
        for noise in noises:
            for nv in views:
                scan = scan_object(mesh, nv, noise=noise, seed=7)
                camera = scan.viewpoints if nv > 1 else scan.cameras[0].eye
                t0, c0 = time.perf_counter(), time.process_time()
                try:
                    (plan,) = P.plan_cloud(scan.points, {"perception.method": method},
                                           camera=camera)
                except Exception as exc:  # a bench reports every failure and goes on
                    totals["failed"] += 1
                    print(f"{name:12s} {true_g:2d} {1000 * noise:5.1f} {nv:5d} FAILED: {exc}")
                    continue
                wall, cpu = time.perf_counter() - t0, time.process_time() - c0
                got = cages(plan)
                hs = plan.input["handles"]
                hdesc = "/".join(str(sum(h["status"] == s for h in hs))
                                 for s in ("removed", "kept", "unresolved"))
                m = matched(want, got)
                if nv > 1:
                    totals["fused"] += 1
                    totals["genus"] += plan.mesh.genus == true_g
                    totals["matched"] += m
                    totals["want"] += len(want)
                totals["topo0"] += true_g == 0 and any(k == "topological" for k, _ in got)
                print(f"{name:12s} {true_g:2d} {1000 * noise:5.1f} {nv:5d} {plan.mesh.genus:5d} "
                      f"{'r/k/u ' + hdesc:18s} {fmt(want):22s} {fmt(got):22s} "
                      f"{f'{m}/{len(want)}':>5s} {len(plan.grasps):6d} "
                      f"{plan.input['unobserved']['fraction']:6.2f} {wall:6.2f} {cpu:6.2f}",
                      flush=True)
    print(f"{method}: fused scans: genus right {totals['genus']}/{totals['fused']}, mesh-plan "
          f"cages matched {totals['matched']}/{totals['want']}; topological cages on genus-0 objects: "
          f"{totals['topo0']}; failed to mesh or plan: {totals['failed']}")


def genus_sweep(objects: list[str], noises: list[float], views: list[int], seeds: list[int],
                methods: list[str]) -> None:
    """Reconstruct (no plan) every object's scan for each noise, view count and seed with each
    method and compare the genus with the true one (see --genus)."""
    from rope_caging.objects.synthetic import household_objects, scan_object

    table = household_objects()
    tally = {m: {"right": 0, "extra": 0, "missing": 0, "failed": 0} for m in methods}
    surfaces = {m: {} for m in methods}
    print(f"{'object':12s} {'g':>2s} {'seed':>4s} {'noise':>5s} {'views':>5s}  " +
          "  ".join(f"{m + ' (g, surface, kept)':28s}" for m in methods))
    for name in objects:
        true_g = table[name].metadata["genus"]
        for seed in seeds:
            for noise in noises:
                for nv in views:
                    scan = scan_object(table[name], nv, noise=noise, seed=seed)
                    camera = scan.viewpoints if nv > 1 else scan.cameras[0].eye
                    cols = []
                    for m in methods:
                        try:
                            obj = P.cloud_to_meshes(scan.points, {"perception.method": m},
                                                    camera=camera, all_objects=False).objects[0]
                        except Exception as exc:  # a bench reports every failure and goes on
                            tally[m]["failed"] += 1
                            cols.append(f"failed: {str(exc)[:20]}")
                            continue
                        g = P.closed_genus(obj.faces)  # the meshes are closed (mesh_object)
                        kept = sum(h.status == "kept" for h in obj.handles)
                        tally[m]["right" if g == true_g else "extra" if g > true_g else "missing"] += 1
                        surfaces[m][obj.method] = surfaces[m].get(obj.method, 0) + 1
                        cols.append(f"{g}, {obj.method}, {kept}")
                    print(f"{name:12s} {true_g:2d} {seed:4d} {1000 * noise:5.1f} {nv:5d}  " +
                          "  ".join(f"{c:28s}" for c in cols), flush=True)
    for m in methods:
        t = tally[m]
        print(f"{m}: genus right {t['right']}, more handles {t['extra']}, fewer {t['missing']}, "
              f"failed {t['failed']}; surfaces used {surfaces[m]}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scans", action="store_true", help="scan and plan the test objects")
    ap.add_argument("--table", action="store_true",
                    help="time table scans of the test objects (~20k object points, tilted frame)")
    ap.add_argument("--genus", action="store_true",
                    help="reconstruct the test objects' scans over --noise, --views and --seeds "
                         "with each --method and count the genus right, too high, too low")
    ap.add_argument("--seeds", type=int, nargs="+", default=[7], help="--genus: scan seeds")
    ap.add_argument("--objects", nargs="+", default=None,
                    help="--scans, --genus, --table: these objects only")
    ap.add_argument("--noise", type=float, nargs="+", default=[0.001, 0.002, 0.003])
    ap.add_argument("--views", type=int, nargs="+", default=[3, 1])
    ap.add_argument("--points", type=int, nargs="+", default=[20000, 100000])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--shape", default="bottle", choices=sorted(shapes.SHAPES))
    ap.add_argument("--mesh-only", action="store_true", help="skip the planner")
    ap.add_argument("--methods", action="store_true", help="compare Poisson and ball pivoting")
    ap.add_argument("--method", nargs="+", default=[Params()["perception.method"]],
                    choices=["auto", "grid", "poisson", "ball_pivoting"],
                    help="perception.method: the reconstruction (several: side by side)")
    ap.add_argument("--cpu", action="store_true",
                    help="time the perception steps in CPU seconds (process time), not wall")
    ap.add_argument("--all-cores", action="store_true",
                    help="let numba and open3d use every core (default: one core)")
    args = ap.parse_args()
    limit = getattr(P.import_open3d().utility, "set_max_threads", None)  # open3d >= 0.19
    if limit is not None and not args.all_cores:
        limit(1)
    if args.cpu:
        P.STEP_CLOCK = time.process_time
    from rope_caging.benchmark import machine_reference

    ref = machine_reference()
    print(f"machine reference (bench_plan's baseline on the 5k bottle): {ref * 1000:.2f} ms")
    try:
        return _run(args)
    finally:
        after = machine_reference()
        print(f"machine reference after the runs: {after * 1000:.2f} ms (a figure over their "
              f"mean, {0.5 * (ref + after) * 1000:.2f} ms, compares across the machine's hours)")


def _run(args: argparse.Namespace) -> int:
    if args.table:
        warm, warm_views = make_cloud("bottle", 5000, seed=99)
        P.plan_cloud(warm, camera=warm_views)  # warm-up: imports and numba's compile
        table_scans(args.objects or ["bottle", "mug", "cup", "pitcher"], args.runs, args.method)
        return 0
    if args.genus:
        from rope_caging.objects.synthetic import household_objects
        genus_sweep(args.objects or list(household_objects()), args.noise, args.views,
                    args.seeds, args.method)
        return 0
    if args.scans:
        from rope_caging.objects.synthetic import household_objects
        for method in args.method:
            scans(args.objects or list(household_objects()), args.noise, args.views, method)
        return 0
    try:
        import rope_caging.pipeline  # noqa: F401
        plan = not args.mesh_only
    except ImportError:
        print("note: rope_caging.pipeline is not there: timing the meshing only")
        plan = False
    params = {m: Params().replace(**{"perception.method": m}) for m in args.method}
    for m in args.method:  # warm-up (imports)
        P.cloud_to_meshes(*make_cloud(args.shape, 5000, seed=99)[:1], params[m])
    for n in args.points:
        points, views = make_cloud(args.shape, n)
        runs = {m: [] for m in args.method}
        for _ in range(args.runs):  # the methods' runs alternate
            for m in args.method:
                runs[m].append(run_once(points, views, params[m], plan))
        for m in args.method:
            keys = [k for k in runs[m][0] if all(k in r for r in runs[m])]
            print(f"{args.shape}, {n} points, {m}, median of {args.runs} runs:")
            for k in keys:
                med = statistics.median(r[k] for r in runs[m])
                unit = "" if k.startswith("count.") else " s"
                print(f"  {k:28s} {med:8.3f}{unit}")
        if args.methods:
            compare_methods(points, views, Params())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
