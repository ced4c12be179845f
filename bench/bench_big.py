"""Big inputs and deadlines: `python bench/bench_big.py [--repeat 3] [--faces 100000 300000 1000000]`.

1. Bottles of about 100k, 300k and 1M faces (rope_caging.objects.shapes.bottle, linearly subdivided to
   reach the count; the shape and its neck are unchanged; made once in a child process and cached
   in the temporary directory) planned with the face budget (``max_faces``, default and a second
   value) and, up to 300k faces, without it. Each row: median total seconds, the 'prepare' share
   (decimation included), RSS with the input loaded and peak RSS after the plans (before the
   baseline) of the process that planned, whether a
   separating ring lies at the neck, and a same-run baseline: one multi-source scipy Dijkstra
   over the input's edge graph (the cheapest thing any planner must do on the full mesh).
2. Deadlines: a 327k-face sphere (no ring to find: every ring must be stretched) planned
   through the node logic's service path (request -> response, conversion included) with the
   default face budget and with none, with request timeouts; overshoot = answer time - timeout.
3. The cost of batching: the same rings stretched in one kernel call and in deadline batches.

Each case runs in its own process (clean peak RSS, no cache sharing between cases).
"""
from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def big_bottle(faces: int):
    """(vertices, faces, neck_z) of a bottle with about ``faces`` faces."""
    import numpy as np
    import trimesh

    from rope_caging.objects import shapes

    k = 0
    while faces / 4 ** k > 110_000:  # shapes.bottle stays welded up to ~100k faces
        k += 1
    m = shapes.bottle(faces_hint=int(faces / 4 ** k))
    v, f = np.asarray(m.vertices), np.asarray(m.faces)
    for _ in range(k):
        v, f = trimesh.remesh.subdivide(v, f)
    t = trimesh.Trimesh(v, f, process=True)  # weld the split edges' new vertices
    return np.asarray(t.vertices), np.asarray(t.faces), float(m.metadata["neck_z"])


def baseline(v, f) -> float:
    import numpy as np
    from scipy.sparse.csgraph import dijkstra

    from rope_caging.mesh.field import edge_graph, ground_sources
    from rope_caging.model.params import Params
    from rope_caging.mesh.prepare import prepare_mesh

    p = Params({"max_faces": 0})
    surf, _ = prepare_mesh(v, f, p)
    g = edge_graph(surf)
    src = ground_sources(surf, np.array([0.0, 0.0, 1.0]), p["ground_tolerance"])
    t = time.perf_counter()
    dijkstra(g, directed=False, indices=src, min_only=True)
    return time.perf_counter() - t


def cached_bottle(faces: int):
    """big_bottle(faces), made once in a child process and kept in a temporary file, so that
    making it (subdivision, trimesh's welding) counts neither in the time nor in the peak RSS."""
    import tempfile

    import numpy as np

    path = Path(tempfile.gettempdir()) / f"rope_caging_bench_bottle_{faces}.npz"
    if not path.exists():
        v, f, neck_z = big_bottle(faces)
        tmp = path.with_suffix(".tmp.npz")
        np.savez(tmp, v=v, f=f, neck_z=neck_z)
        tmp.replace(path)
    d = np.load(path)
    return d["v"], d["f"], float(d["neck_z"])


def case_bottle(faces: int, budget: int, repeat: int) -> dict:
    import numpy as np

    from rope_caging.model.params import Params
    from rope_caging.pipeline import plan_mesh

    small = big_bottle(3000)[:2]
    v, f, neck_z = cached_bottle(faces)
    p = Params({"max_faces": budget})
    plan_mesh(*small, p)  # warm-up (numba cache, imports)
    rss_in = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    totals, prep, found = [], [], []
    plan = None
    for _ in range(repeat):
        t = time.perf_counter()
        plan = plan_mesh(v, f, p)
        totals.append(time.perf_counter() - t)
        prep.append(plan.timing_s["prepare"])
        found.append(any(r.separating and abs(float(np.mean(r.points[:, 2])) - neck_z) < 0.05 * neck_z
                         for r in plan.rings))
    rss_plan = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # before the baseline
    return {"case": "bottle", "input_faces": len(f), "max_faces": budget,
            "planned_faces": plan.mesh.faces, "total_s": statistics.median(totals),
            "prepare_s": statistics.median(prep), "neck_found": all(found),
            "rings": len(plan.rings), "grasps": len(plan.grasps),
            "baseline_s": statistics.median(baseline(v, f) for _ in range(repeat)),
            "rss_before_mb": rss_in, "peak_rss_mb": rss_plan}


def case_deadline(budget: int, timeouts: list[float], repeat: int) -> dict:
    import numpy as np

    from rope_caging.objects import shapes
    from rope_caging.model.params import Params
    from rope_caging.ros import conversions as C
    from rope_caging.ros import interfaces as I
    from rope_caging.service import planning as L

    m = shapes.sphere(radius=0.05, faces_hint=327_680)
    v, f = np.asarray(m.vertices), np.asarray(m.faces)
    types = I.message_types()
    p = Params({"max_faces": budget, "publish_service_results": False})

    class Quiet:
        info = warning = error = lambda self, m: None  # noqa: E731

    core = L.PlannerCore(types, lambda: p, lambda m: None, Quiet())
    header = C.make_header(types, "obj", (1, 2))
    L.run_plan(L.PlanInput("mesh", "o", (0, 0), vertices=big_bottle(3000)[0],
                           faces=big_bottle(3000)[1]), p, core.planners)  # warm-up
    rows = []
    for timeout in timeouts:
        req = C.plan_grasps_request(types, header, vertices=v, faces=f, timeout=timeout)
        answers, complete, rings = [], [], []
        for _ in range(repeat):
            t = time.monotonic()
            resp = core.handle_request(req)
            answers.append(time.monotonic() - t)
            complete.append(bool(resp.plan.complete) if resp.success else None)
            rings.append(len(resp.plan.rings))
            while core._overdue:  # a plan answered as timed out still runs: let it end
                time.sleep(0.05)
        rows.append({"timeout_s": timeout, "answer_s": statistics.median(answers),
                     "overshoot_median_s": statistics.median(a - timeout for a in answers) if timeout else None,
                     "overshoot_max_s": max(a - timeout for a in answers) if timeout else None,
                     "complete": complete, "rings": rings, "success": bool(resp.success)})
    return {"case": "deadline", "faces": len(f), "max_faces": budget, "rows": rows}


def case_batches(faces: int, repeat: int) -> dict:
    import numpy as np

    from rope_caging.mesh.field import compute_field
    from rope_caging.model.params import Params
    from rope_caging.mesh.prepare import prepare_mesh
    from rope_caging.mesh.rings import initial_rings
    from rope_caging.mesh.stretch import stretch_all
    from rope_caging.mesh.topology import critical_points

    v, f, _ = cached_bottle(faces)
    surface, _ = prepare_mesh(v, f, Params({"max_faces": 0}))
    field = compute_field(surface, np.array([0.0, 0.0, 1.0]), 0.002)
    sleeves = initial_rings(surface, field.values, critical_points(surface, field), 50)
    stretch_all(surface, sleeves[:4])  # warm-up
    one, batched = [], []
    for _ in range(repeat):
        t = time.perf_counter()
        stretch_all(surface, sleeves)
        one.append(time.perf_counter() - t)
        t = time.perf_counter()
        stretch_all(surface, sleeves, deadline=time.monotonic() + 1e6)
        batched.append(time.perf_counter() - t)
    return {"case": "batches", "faces": len(surface.faces), "rings": len(sleeves),
            "one_call_s": statistics.median(one), "batched_s": statistics.median(batched)}


def run_child(args: list[str]) -> dict:
    out = subprocess.run([sys.executable, __file__, "--child", *args], capture_output=True,
                         text=True, timeout=3600)
    if out.returncode != 0:
        return {"case": "error", "args": args, "stderr": out.stderr[-1500:]}
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--faces", type=int, nargs="+", default=[100_000, 300_000, 1_000_000])
    ap.add_argument("--budgets", type=int, nargs="+", default=[100_000, 50_000])
    ap.add_argument("--timeouts", type=float, nargs="+", default=[0.5, 1.0, 2.0, 4.0, 0.0])
    ap.add_argument("--bottles-only", action="store_true", help="skip deadlines and batching")
    ap.add_argument("--no-unbudgeted", action="store_true", help="skip the max_faces 0 rows")
    ap.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        kind = a.child[0]
        if kind == "bottle":
            res = case_bottle(int(a.child[1]), int(a.child[2]), a.repeat)
        elif kind == "gen":
            cached_bottle(int(a.child[1]))
            res = {"case": "gen"}
        elif kind == "deadline":
            res = case_deadline(int(a.child[1]), [float(x) for x in a.child[2:]], a.repeat)
        else:
            res = case_batches(int(a.child[1]), a.repeat)
        print(json.dumps(res))
        return 0

    print(f"medians of {a.repeat} runs; baseline = one multi-source Dijkstra on the input mesh; "
          f"RSS: peak of the planning process (input loaded: 'in', after the plans: 'peak')")
    print(f"{'input faces':>11} {'max_faces':>9} {'planned':>8} {'total s':>8} {'prep s':>7} "
          f"{'neck':>5} {'rings':>5} {'grasps':>6} {'x base':>7} {'in MB':>6} {'peak MB':>7}")
    for n in a.faces:
        run_child(["gen", str(n)])
        budgets = list(a.budgets) + ([0] if n <= 300_000 and not a.no_unbudgeted else [])
        for b in budgets:
            r = run_child(["bottle", str(n), str(b)])
            if r["case"] == "error":
                print(f"{n:>11} {b:>9} failed: {r['stderr']}")
                continue
            print(f"{r['input_faces']:>11} {r['max_faces']:>9} {r['planned_faces']:>8} "
                  f"{r['total_s']:>8.2f} {r['prepare_s']:>7.2f} {str(r['neck_found']):>5} "
                  f"{r['rings']:>5} {r['grasps']:>6} {r['total_s'] / r['baseline_s']:>7.0f} "
                  f"{r['rss_before_mb']:>6.0f} {r['peak_rss_mb']:>7.0f}", flush=True)
    if a.bottles_only:
        return 0
    for budget in (100_000, 0):
        r = run_child(["deadline", str(budget), *[str(t) for t in a.timeouts]])
        if r["case"] == "error":
            print("deadline case failed:", r["stderr"])
            continue
        print(f"\nservice deadlines on a {r['faces']}-face sphere (max_faces {budget}):")
        for row in r["rows"]:
            over = ("" if row["overshoot_median_s"] is None else
                    f" overshoot median {row['overshoot_median_s']:.3f} s, max {row['overshoot_max_s']:.3f} s")
            print(f"  timeout {row['timeout_s']:>4} s: answer {row['answer_s']:.3f} s{over}; "
                  f"complete {row['complete']} (None: no plan in time), rings {row['rings']}")
    r = run_child(["batches", "100000"])
    if r["case"] != "error":
        print(f"\nbatching: {r['rings']} rings on {r['faces']} faces: one call {r['one_call_s']:.3f} s, "
              f"deadline batches {r['batched_s']:.3f} s "
              f"({100 * (r['batched_s'] / r['one_call_s'] - 1):+.1f} %)")
    else:
        print("batches case failed:", r["stderr"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
