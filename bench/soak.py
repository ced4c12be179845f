"""Soak: many plans in a row through the node logic, memory and latency watched.

    python3 bench/soak.py --plans 10000 [--warmup 1000] [--json out.json]
    python3 bench/soak.py --ros --plans 2000        # through the real rclpy node (ROS sourced)

Without ``--ros``: one PlannerCore with the real planner (as in rope_caging_node) gets small
meshes (tori, an octahedron, a cube; each plan a freshly jittered copy), alternately as a
PlanGrasps service request (``handle_request``) and as a StampedMesh topic input (``submit``,
timed until the outputs are published). With ``--ros``: rope_caging_node runs in a child process
and this process is its client (service calls and topic messages, timed until /plan arrives).
RSS (the planning process's, from /proc/<pid>/statm) is sampled every ``--sample-every`` plans;
the growth is measured from the end of the warm-up to the end, with a least-squares slope over
the samples after the warm-up. Latencies are per plan, p50 / p90 / p99 / max, per path.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "test")]

PAGE = os.sysconf("SC_PAGE_SIZE")


def rss_bytes(pid: int | str = "self") -> int:
    with open(f"/proc/{pid}/statm") as fh:
        return int(fh.read().split()[1]) * PAGE


def soak_meshes() -> list[tuple[str, np.ndarray, np.ndarray]]:
    import strategies as S

    return [(name, *S.base_mesh(name)) for name in
            ("torus8x4", "torus12x6", "torus16x8_flat", "torus24x12", "octahedron", "cube")]


def jittered(v: np.ndarray, f: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    edge = float(np.linalg.norm(v[f[:, 0]] - v[f[:, 1]], axis=1).mean())
    return v + rng.uniform(-0.05, 0.05, v.shape) * edge


def percentiles(xs: list[float]) -> dict[str, float]:
    if not xs:
        return {}
    a = np.asarray(xs) * 1e3
    return {"n": len(xs), "p50_ms": round(float(np.percentile(a, 50)), 2),
            "p90_ms": round(float(np.percentile(a, 90)), 2),
            "p99_ms": round(float(np.percentile(a, 99)), 2), "max_ms": round(float(a.max()), 2),
            "mean_ms": round(float(a.mean()), 2)}


def memory_report(samples: list[tuple[int, int]], warmup: int) -> dict[str, float]:
    """Growth from the first sample at or after the warm-up to the last one."""
    after = [(i, r) for i, r in samples if i >= warmup]
    if len(after) < 2:
        return {}
    i0, r0 = after[0]
    i1, r1 = after[-1]
    x = np.array([i for i, _ in after], dtype=float)
    y = np.array([r for _, r in after], dtype=float)
    slope = float(np.polyfit(x, y, 1)[0]) if len(after) > 2 else (r1 - r0) / max(i1 - i0, 1)
    return {"rss_start_mb": round(samples[0][1] / 2 ** 20, 1),
            "rss_after_warmup_mb": round(r0 / 2 ** 20, 1), "rss_end_mb": round(r1 / 2 ** 20, 1),
            "rss_max_mb": round(max(r for _, r in samples) / 2 ** 20, 1),
            "growth_after_warmup_pct": round(100.0 * (r1 - r0) / r0, 2),
            "slope_kb_per_1000_plans": round(slope * 1000 / 1024, 1),
            "plans_measured": i1 - i0}


def soak_logic(n: int, warmup: int, every: int, seed: int, progress: float,
               partial: Any = None) -> dict:
    import strategies as S
    from rope_caging.model.params import Params
    from rope_caging.ros import conversions as C

    T = S.T
    logger = S.ListLogger()
    published = threading.Event()
    n_published = [0]

    def publish(outs: dict) -> None:
        n_published[0] += 1
        published.set()

    params = Params()
    core = S.L.PlannerCore(T, lambda: params, publish, logger, planners=S.real_planners())
    core.start()
    meshes = soak_meshes()
    rng = np.random.default_rng(seed)
    lat = {"service": [], "topic": []}
    rings = grasps = failures = 0
    failed: list[dict] = []
    samples: list[tuple[int, int]] = [(0, rss_bytes())]
    t_last = t_start = time.perf_counter()

    def result(done: int) -> dict:
        return {"path": "node_logic", "plans": done, "seconds": round(time.perf_counter() - t_start, 1),
                "failures": failures, "failed": failed, "rings": rings, "grasps_service": grasps,
                "stats": core.stats_line(), "latency": {k: percentiles(v) for k, v in lat.items()}
                | {"all": percentiles(lat["service"] + lat["topic"])},
                "memory": memory_report(samples, warmup), "rss_samples": samples}

    for i in range(n):
        name, v, f = meshes[i % len(meshes)]
        vj = jittered(v, f, rng)
        header = C.make_header(T, "soak", (1_700_000_000 + i, 0))
        if i % 2 == 0:
            req = C.plan_grasps_request(T, header, vertices=vj, faces=f)
            t0 = time.perf_counter()
            resp = core.handle_request(req)
            lat["service"].append(time.perf_counter() - t0)
            ok = resp.success
            if ok:
                rings += len(resp.plan.rings)
                grasps += len(resp.plan.grasps)
        else:
            msg = C.make_stamped_mesh(T, header, vj, f)
            published.clear()
            before = n_published[0]
            t0 = time.perf_counter()
            core.submit("stamped_mesh", msg)
            if not core.worker.wait_idle(300.0):
                raise RuntimeError(f"topic plan {i} did not finish in 300 s")
            lat["topic"].append(time.perf_counter() - t0)
            ok = n_published[0] > before
        failures += not ok
        if not ok and len(failed) < 20:  # what went wrong: the answer, or the worker's log line
            why = resp.message if i % 2 == 0 else " | ".join(m for lv, m in logger.records
                                                            if lv != "info") or "not published"
            failed.append({"plan": i, "mesh": name, "path": "service" if i % 2 == 0 else "topic",
                           "message": why})
        if (i + 1) % every == 0:
            samples.append((i + 1, rss_bytes()))
        logger.records.clear()
        now = time.perf_counter()
        if now - t_last > progress:
            t_last = now
            print(f"[{time.strftime('%H:%M:%S')}] soak {i + 1}/{n} rss {rss_bytes() / 2**20:.1f} MB",
                  file=sys.stderr, flush=True)
            if partial is not None:  # figures so far, in case the run is stopped
                partial(result(i + 1))

    core.stop()
    return result(n)


def soak_ros(n: int, warmup: int, every: int, seed: int, progress: float,
             node_log: str = "soak_node.log") -> dict:
    """The real node in a child process, driven over DDS by this process."""
    import rclpy
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from rope_caging.ros import conversions as C
    from rope_caging.ros.conversions import RclpyTypes
    from rope_caging_interfaces.msg import CagingPlan, StampedMesh
    from rope_caging_interfaces.srv import PlanGrasps

    ns = f"soak{os.getpid()}"
    log = open(node_log, "w")  # the node logs a line per plan: a pipe nobody reads would fill
    child = subprocess.Popen([sys.executable, "-m", "rope_caging.ros.node", "--ros-args", "-r",
                              f"__ns:=/{ns}", "-p", "publish_markers:=false"],
                             cwd=str(ROOT), stdout=log, stderr=subprocess.STDOUT)
    rclpy.init()
    node = Node("rope_caging_soak_client")
    types = RclpyTypes()
    try:
        cli = node.create_client(PlanGrasps, f"/{ns}/plan_grasps")
        if not cli.wait_for_service(timeout_sec=120.0):
            raise RuntimeError("the node's service did not appear in 120 s")
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        got = threading.Event()
        last = {}

        def on_plan(msg: CagingPlan) -> None:
            last["stamp"] = (msg.header.stamp.sec, msg.header.stamp.nanosec)
            got.set()

        node.create_subscription(CagingPlan, f"/{ns}/plan", on_plan, qos)
        pub = node.create_publisher(StampedMesh, f"/{ns}/mesh", 10)
        meshes = soak_meshes()
        rng = np.random.default_rng(seed)
        # warm-up plan of the node itself may still run: one service call to wait for it
        lat = {"service": [], "topic": []}
        failures = 0
        samples = [(0, rss_bytes(child.pid))]
        t_last = t_start = time.perf_counter()
        for i in range(n):
            name, v, f = meshes[i % len(meshes)]
            vj = jittered(v, f, rng)
            stamp = (1_700_000_000 + i, 0)
            header = C.make_header(types, "soak", stamp)
            if i % 2 == 0:
                req = C.plan_grasps_request(types, header, vertices=vj, faces=f)
                t0 = time.perf_counter()
                fut = cli.call_async(req)
                rclpy.spin_until_future_complete(node, fut, timeout_sec=300.0)
                lat["service"].append(time.perf_counter() - t0)
                failures += not (fut.done() and fut.result().success)
            else:
                got.clear()
                t0 = time.perf_counter()
                pub.publish(C.make_stamped_mesh(types, header, vj, f))
                deadline = t0 + 300.0
                while not (got.is_set() and last.get("stamp") == stamp):
                    got.clear()
                    rclpy.spin_once(node, timeout_sec=0.05)
                    if time.perf_counter() > deadline:
                        failures += 1
                        break
                lat["topic"].append(time.perf_counter() - t0)
            if (i + 1) % every == 0:
                samples.append((i + 1, rss_bytes(child.pid)))
            now = time.perf_counter()
            if now - t_last > progress:
                t_last = now
                print(f"[{time.strftime('%H:%M:%S')}] ros soak {i + 1}/{n} node rss "
                      f"{rss_bytes(child.pid) / 2**20:.1f} MB", file=sys.stderr, flush=True)
        return {"path": "ros_node", "plans": n, "seconds": round(time.perf_counter() - t_start, 1),
                "failures": failures, "latency": {k: percentiles(v) for k, v in lat.items()}
                | {"all": percentiles(lat["service"] + lat["topic"])},
                "memory": memory_report(samples, warmup), "rss_samples": samples}
    finally:
        node.destroy_node()
        rclpy.shutdown()
        child.terminate()
        try:
            child.wait(20)
        except subprocess.TimeoutExpired:
            child.kill()
        log.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plans", type=int, default=10000)
    ap.add_argument("--warmup", type=int, default=1000, help="plans before memory is measured")
    ap.add_argument("--sample-every", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--ros", action="store_true", help="through the real node (needs rclpy)")
    ap.add_argument("--progress", type=float, default=60.0)
    ap.add_argument("--node-log", default="soak_node.log", help="the node's output (--ros)")
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    if a.ros:
        out = soak_ros(a.plans, a.warmup, a.sample_every, a.seed, a.progress, a.node_log)
    else:
        save = (lambda r: Path(a.json).write_text(json.dumps(r | {"partial": True}, indent=1))
                ) if a.json else None
        out = soak_logic(a.plans, a.warmup, a.sample_every, a.seed, a.progress, save)
    mem, lat = out["memory"], out["latency"]
    print(f"{out['path']}: {out['plans']} plans in {out['seconds']} s, {out['failures']} failed")
    for f in out.get("failed", [])[:5]:
        print(f"  failed: plan {f['plan']} ({f['mesh']}, {f['path']}): {f['message'][:300]}")
    for k, v in lat.items():
        if v:
            print(f"  latency {k:8s} n={v['n']:6d} p50 {v['p50_ms']:8.2f} ms  p90 {v['p90_ms']:8.2f} ms  "
                  f"p99 {v['p99_ms']:8.2f} ms  max {v['max_ms']:8.2f} ms")
    if mem:
        print(f"  RSS {mem['rss_start_mb']} MB at start, {mem['rss_after_warmup_mb']} MB after "
              f"{a.warmup} plans, {mem['rss_end_mb']} MB at the end (max {mem['rss_max_mb']} MB): "
              f"growth {mem['growth_after_warmup_pct']} % over {mem['plans_measured']} plans, "
              f"slope {mem['slope_kb_per_1000_plans']} kB / 1000 plans")
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
