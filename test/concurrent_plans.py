"""Service plans and topic plans overlapping in real threads through service.planning.PlannerCore,
with the real planner. Run as a script (test_concurrency.py starts it in a subprocess, because
numba's workqueue layer aborts the whole process on concurrent kernel entry): prints one JSON
line with what happened and exits 0 if every plan succeeded.

    NUMBA_THREADING_LAYER=workqueue python3 test/concurrent_plans.py [rounds]
"""
from __future__ import annotations

import json
import sys
import threading
import time

import numpy as np
from helpers import ListLogger  # test/ is the script's own directory

from rope_caging.objects import shapes
from rope_caging.model.params import Params
from rope_caging.ros import conversions as C
from rope_caging.ros import interfaces as I
from rope_caging.service import planning as L

PARAMS = Params({"num_isovalues": 20, "samples_per_ring": 8, "publish_service_results": False})


def main(rounds: int = 6) -> int:
    types = I.message_types()
    m = shapes.bottle(faces_hint=3000)
    v, f = np.asarray(m.vertices), np.asarray(m.faces)
    intervals: list[tuple[str, float, float]] = []
    lock = threading.Lock()

    def timed(kind, fn):
        def run(*a, **k):
            t0 = time.monotonic()
            try:
                return fn(*a, **k)
            finally:
                with lock:
                    intervals.append((kind, t0, time.monotonic()))
        return run

    base = L.default_planners()
    published: list[int] = []
    log = ListLogger()

    # the service and the worker share one PlannerCore, as in the node; which thread a plan
    # runs in tells the two apart
    def planner_mesh(*a, **k):
        kind = "service" if threading.current_thread().name.startswith("svc") else "topic"
        return timed(kind, base.mesh)(*a, **k)

    core = L.PlannerCore(types, lambda: PARAMS, lambda msgs: published.append(len(msgs)), log,
                         L.Planners(planner_mesh, base.cloud)).start()
    header = C.make_header(types, "obj", (1, 2))
    request = C.plan_grasps_request(types, header, vertices=v, faces=f, max_grasps=4)
    stamped = C.make_stamped_mesh(types, header, v, f)
    answers: list[tuple[bool, int, str]] = []

    def service() -> None:
        for _ in range(rounds):
            resp = core.handle_request(request)
            with lock:
                answers.append((bool(resp.success), len(resp.plan.grasps), str(resp.message)))

    def topics() -> None:
        for _ in range(3 * rounds):
            core.submit("stamped_mesh", stamped)
            time.sleep(0.01)

    threads = [threading.Thread(target=service, name=f"svc{i}") for i in range(2)]
    threads.append(threading.Thread(target=topics, name="topics"))
    t0 = time.monotonic()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    core.worker.wait_idle(timeout=600)
    core.stop()
    svc = [(a, b) for k, a, b in intervals if k == "service"]
    top = [(a, b) for k, a, b in intervals if k == "topic"]
    overlaps = sum(1 for a0, a1 in svc for b0, b1 in top if a0 < b1 and b0 < a1)
    report = {
        "threading_layer": L.threading_report(),
        "service_answers": len(answers),
        "service_ok": sum(a[0] for a in answers),
        "service_grasps": [a[1] for a in answers],
        "service_messages": sorted({a[2] for a in answers if not a[0]}),
        "topic_plans": len(top), "published": len(published),
        "overlapping_pairs": overlaps,
        "errors": log.errors(),
        "seconds": round(time.monotonic() - t0, 2),
    }
    print(json.dumps(report))
    ok = (report["service_ok"] == 2 * rounds and not report["errors"] and len(top) >= 1
          and len(published) == len(top))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(int(sys.argv[1]) if len(sys.argv) > 1 else 6))
