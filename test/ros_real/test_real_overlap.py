"""Overlapping plans on a real executor (issue #8): several service calls in flight while topic
inputs keep the worker planning, under every numba threading layer importable here. Every call
must be answered and the node must stay alive (workqueue aborted the process when two threads
entered the parallel stretching kernel at once)."""
from __future__ import annotations

import subprocess
import sys
import threading

import pytest

import ros_harness as h
from ros_harness import client  # noqa: F401  (the fixture)

h.skip_without_ros()

LAYERS = {"workqueue": "numba.np.ufunc.workqueue", "omp": "numba.np.ufunc.omppool",
          "tbb": "numba.np.ufunc.tbbpool"}
CALLS = 8
# more rings and fewer grasp samples than the defaults: a larger share of each plan is spent in the
# parallel stretching kernel, so that two plans are often inside it at the same moment (without
# the serialising lock in stretch.py, workqueue aborts in most runs of this test)
PARAMS = {"num_isovalues": 200, "samples_per_ring": 2}
SHAPE = ("genus2", 3000)


def layer_missing(layer: str) -> str | None:
    """Why the node could not run numba's ``layer`` here, or None. Asked of a fresh Python, as
    the node is: in this process a library another test imported (open3d brings its own libtbb)
    can make a layer importable that the node's process lacks."""
    run = subprocess.run([sys.executable, "-c", f"import {LAYERS[layer]}"], capture_output=True,
                         text=True, timeout=120)
    if run.returncode != 0:
        lines = run.stderr.strip().splitlines() or ["(no output)"]
        return f"numba threading layer '{layer}' is not available here ({lines[-1]})"
    return None


@pytest.fixture(scope="module", params=sorted(LAYERS))
def node(request, tmp_path_factory):
    layer = request.param
    why = layer_missing(layer)
    if why:
        pytest.skip(why)
    ns = f"rc_real_overlap_{layer}"
    yield from h.serve(h.Node("launch", ns, PARAMS, tmp_path_factory.mktemp(f"overlap_{layer}"),
                              env={"NUMBA_THREADING_LAYER": layer}))


def test_service_calls_beside_busy_topic_worker_all_answered(node, client):
    from rope_caging.ros import conversions as conv
    from rope_caging_interfaces.msg import StampedMesh
    from rope_caging_interfaces.srv import PlanGrasps

    mesh_topic = client.find(node, "subscriptions", "rope_caging_interfaces/msg/StampedMesh")
    srv_name = client.find(node, "services", "rope_caging_interfaces/srv/PlanGrasps")
    _, out = h.subscribe_outputs(client, node)
    pub = client.publisher(StampedMesh, mesh_topic)
    srv = client.service_client(PlanGrasps, srv_name)

    topic_v, topic_f = service_v, service_f = h.shape(*SHAPE)
    stop = threading.Event()
    sent: list[tuple[int, int]] = []

    def keep_worker_busy() -> None:
        i = 0
        while not stop.is_set():
            stamp = (3000 + i, 0)
            pub.publish(h.stamped_mesh("busy", stamp, topic_v, topic_f))
            sent.append(stamp)
            i += 1
            stop.wait(0.05)

    feeder = threading.Thread(target=keep_worker_busy, daemon=True)
    feeder.start()
    try:
        node.proc.wait_log(r"\[topic\] mesh", count=1)  # the worker is planning topic inputs
        futures = []
        for i in range(CALLS):  # all in flight at once
            req = conv.plan_grasps_request(h.types(), h.header("svc", (4000 + i, 0)),
                                           vertices=service_v, faces=service_f)
            futures.append(srv.call_async(req))
        answered = h.wait_until(lambda: all(f.done() for f in futures) or not node.alive(),
                                CALLS * h.TIMEOUT) and all(f.done() for f in futures)
        topic_plans = len(node.proc.wait_log(r"\[topic\] mesh"))
    finally:
        stop.set()
        feeder.join(5.0)
    assert node.alive(), f"the node died:\n{node.proc.tail()}"
    assert answered, (f"{sum(f.done() for f in futures)} of {CALLS} calls answered:\n"
                      f"{node.proc.tail()}")
    for i, f in enumerate(futures):
        resp = f.result()
        assert resp.success, resp.message
        assert h.stamp_of(resp.plan) == (4000 + i, 0)
    assert topic_plans >= 2, "the topic worker must have planned beside the service calls"
    lines = [ln for ln in node.proc.log().splitlines() if "[service]" in ln or "[topic]" in ln]
    svc = [i for i, ln in enumerate(lines) if "[service]" in ln]
    assert any("[topic]" in ln for ln in lines[svc[0]:svc[-1]]), \
        "no topic plan finished while the service calls were being answered: no overlap tested"
    # the worker still serves: the last input sent (latest wins) gets its outputs
    last = sent[-1]
    assert h.wait_until(lambda: all(h.with_stamp(m, last) for m in out.values())), \
        f"no outputs for the last topic input {last}:\n{node.proc.tail()}"
    h.check_outputs(out, "busy", last)
