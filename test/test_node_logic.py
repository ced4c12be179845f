"""The node's logic without rclpy: latest-wins queue, worker, request handling, parameters."""
from __future__ import annotations

import array
import logging
import re
import threading
import time

import numpy as np
import pytest

from helpers import ListLogger
from test_ros_fixtures import make_plan, torus_mesh

from rope_caging.model.errors import InputError, MeshError
from rope_caging.model.params import SPECS, Params
from rope_caging.ros import conversions as C
from rope_caging.ros import interfaces as I
from rope_caging.service import planning as L

TS = I.get_typestore()
T = TS.types


class FakePlanners:
    """Records calls; returns a hand-built plan or raises what it is told to."""

    def __init__(self, raise_exc=None, n_plans=1, delay=0.0):
        self.calls = []
        self.raise_exc = raise_exc
        self.n_plans = n_plans
        self.delay = delay

    def mesh(self, vertices, faces, params=None, up=None):
        self.calls.append(("mesh", len(vertices), len(faces), params, up))
        time.sleep(self.delay)
        if self.raise_exc:
            raise self.raise_exc
        return make_plan(n_rings=2, grasps_per_ring=3)

    def cloud(self, points, params):
        self.calls.append(("cloud", len(points), params))
        if self.raise_exc:
            raise self.raise_exc
        return [make_plan(n_rings=1, grasps_per_ring=2) for _ in range(self.n_plans)]

    def planners(self):
        return L.Planners(self.mesh, self.cloud)


def header(frame="obj", stamp=(100, 5)):
    return C.make_header(T, frame, stamp)


def request(mesh=None, cloud=None, frame="obj", stamp=(100, 5), up=(0, 0, 0), max_grasps=0,
            timeout=0.0):
    return T[I.PLAN_GRASPS_REQUEST](
        header=header(frame, stamp),
        mesh=mesh if mesh is not None else T[C.MESH](triangles=[], vertices=[]),
        cloud=cloud if cloud is not None else C.empty_cloud(T),
        up=C.make_vector3(T, up), max_grasps=max_grasps, timeout=timeout)


def mesh_msg():
    return C.arrays_to_mesh(T, *torus_mesh(nu=8, nv=4))


def cloud_msg(frame="camera", stamp=(7, 8)):
    pts = np.random.default_rng(0).normal(size=(50, 3))
    return C.points_to_cloud(T, pts, header(frame, stamp))


def roundtrip(msg, name):
    return TS.deserialize_cdr(TS.serialize_cdr(msg, name), name)


# --- queue and worker ----------------------------------------------------------------------------

def test_latest_wins_queue():
    q = L.LatestWinsQueue()
    assert q.put("a") is False
    assert q.put("b") is True and q.put("c") is True
    assert (q.received, q.dropped) == (3, 2)
    assert q.get(timeout=0.1) == "c"
    assert not q.pending
    with pytest.raises(TimeoutError):
        q.get(timeout=0.01)
    q.put("d")
    q.close()
    with pytest.raises(L.Closed):
        q.get(timeout=0.1)
    with pytest.raises(L.Closed):
        q.put("e")


def test_worker_replaces_the_waiting_input_while_busy():
    q = L.LatestWinsQueue()
    started, release = threading.Event(), threading.Event()
    seen = []

    def handle(item):
        seen.append(item)
        started.set()
        release.wait(5)

    w = L.Worker(q, handle).start()
    try:
        q.put(1)
        assert started.wait(5)
        assert w.busy
        for k in (2, 3, 4):  # while 1 is being planned
            q.put(k)
        assert q.dropped == 2
        release.set()
        assert w.wait_idle(5)
        assert seen == [1, 4]
        assert w.processed == 2
    finally:
        release.set()
        w.stop()


def test_worker_survives_a_failing_handler():
    q = L.LatestWinsQueue()
    log = ListLogger()
    seen = []

    def handle(item):
        if item == "bad":
            raise RuntimeError("boom")
        seen.append(item)

    w = L.Worker(q, handle, log).start()
    try:
        q.put("bad")
        assert w.wait_idle(5)
        q.put("good")
        assert w.wait_idle(5)
        assert seen == ["good"] and w.failed == 1
        assert "boom" in log.text("error")
    finally:
        w.stop()


# --- requests ------------------------------------------------------------------------------------

def test_input_from_request_mesh_and_cloud():
    inp = L.input_from_request(roundtrip(request(mesh=mesh_msg(), up=(0, 0, 2), max_grasps=4),
                                         I.PLAN_GRASPS_REQUEST))
    assert inp.kind == "mesh" and inp.frame_id == "obj" and inp.stamp == (100, 5)
    assert np.allclose(inp.up, [0, 0, 1]) and inp.max_grasps == 4 and inp.source == "service"
    inp = L.input_from_request(request(cloud=cloud_msg(), frame="", stamp=(0, 0)))
    assert inp.kind == "cloud" and inp.frame_id == "camera" and inp.stamp == (7, 8)
    assert inp.up is None and inp.max_grasps is None and inp.points.shape == (50, 3)
    inp = L.input_from_request(request(cloud=cloud_msg(), frame="base", stamp=(1, 2)))
    assert inp.frame_id == "base" and inp.stamp == (1, 2)


@pytest.mark.parametrize("req, match", [
    (lambda: request(), "neither a mesh"),
    (lambda: request(mesh=mesh_msg(), cloud=cloud_msg()), "both a mesh and a cloud"),
    (lambda: request(mesh=mesh_msg(), up=(0, float("nan"), 1)), "not finite"),
])
def test_input_from_request_errors(req, match):
    with pytest.raises(InputError, match=match):
        L.input_from_request(req())


def _core(fake, publish=None, params=None, clock=None, types=T):
    log = ListLogger()
    got = [] if publish is None else publish
    core = L.PlannerCore(types, lambda: params or Params(), got.append, log, fake.planners(),
                         clock=clock)
    return core, log, got


def test_service_success_fills_every_field():
    fake = FakePlanners()
    core, log, published = _core(fake)
    resp = core.handle_request(request(mesh=mesh_msg(), up=(1, 0, 0), max_grasps=4))
    resp = roundtrip(resp, I.PLAN_GRASPS_RESPONSE)
    assert resp.success, resp.message
    assert "2 rings, 4 grasps" in resp.message and "in " in resp.message
    assert len(resp.plan.grasps) == 4 and len(resp.plan.rings) == 2  # 6 truncated to max_grasps
    assert len(resp.hand_poses.poses) == 4 and len(resp.finger_tips.poses) == 8
    assert resp.hand_poses.header.frame_id == "obj" and resp.plan.header.stamp.sec == 100
    assert resp.plan.planning_time > 0
    _, nv, nf, params, up = fake.calls[0]
    assert params["max_grasps"] == 4 and params["up"] == [1.0, 0.0, 0.0]
    assert up is None  # one channel: the request's up reaches the planner in its parameters
    assert len(published) == 1 and set(published[0]) == set(L.OUTPUT_TOPICS)
    assert "[service]" in log.text("info")


@pytest.mark.parametrize("exc, expect, level", [
    (MeshError("mesh is not closed: 3 boundary edges"), "mesh is not closed: 3 boundary edges",
     "warning"),
    (ZeroDivisionError("oops"), "internal error: ZeroDivisionError: oops", "error"),
])
def test_service_planner_errors_become_answers(exc, expect, level):
    fake = FakePlanners(raise_exc=exc)
    core, log, published = _core(fake)
    resp = roundtrip(core.handle_request(request(mesh=mesh_msg())), I.PLAN_GRASPS_RESPONSE)
    assert resp.success is False and resp.message == expect
    assert resp.plan.grasps == [] and resp.hand_poses.poses == [] and resp.finger_tips.poses == []
    assert resp.hand_poses.header.frame_id == "obj"
    assert published == []
    assert expect in log.text("warning")  # the one-line summary
    if level == "error":  # unexpected: the traceback is logged as an error as well
        assert "Traceback" in log.text("error") and "ZeroDivisionError" in log.text("error")
    else:
        assert log.text("error") == ""


def test_service_bad_request_answers_without_calling_the_planner():
    fake = FakePlanners()
    core, log, _ = _core(fake)
    bad = mesh_msg()
    bad.triangles[0].vertex_indices = np.array([0, 1, 999], dtype=np.uint32)
    for req, match in ((request(mesh=bad), "refers to vertex 999"), (request(), "neither")):
        resp = core.handle_request(req)
        assert resp.success is False and match in resp.message
    assert fake.calls == []
    assert core.stats.failed == 2


def test_service_cloud_input_plans_the_first_object():
    fake = FakePlanners(n_plans=3)
    core, _, _ = _core(fake)
    resp = core.handle_request(request(cloud=cloud_msg(), frame=""))
    assert resp.success and "3 objects in the cloud, planned the first" in resp.message
    assert resp.hand_poses.header.frame_id == "camera" and len(resp.hand_poses.poses) == 2
    fake0 = FakePlanners(n_plans=0)
    core0, _, _ = _core(fake0)
    resp = core0.handle_request(request(cloud=cloud_msg()))
    assert not resp.success and "no object found" in resp.message


def test_plan_grasps_request_builder():
    v, f = torus_mesh(nu=6, nv=3)
    req = roundtrip(C.plan_grasps_request(T, header("o", (1, 2)), vertices=v, faces=f, up=(0, 1, 0),
                                          max_grasps=2), I.PLAN_GRASPS_REQUEST)
    inp = L.input_from_request(req)
    assert inp.kind == "mesh" and np.allclose(inp.vertices, v) and inp.max_grasps == 2
    assert np.allclose(inp.up, [0, 1, 0]) and inp.frame_id == "o"
    pts = np.random.default_rng(1).normal(size=(20, 3))
    req = roundtrip(C.plan_grasps_request(T, header("cam"), points=pts), I.PLAN_GRASPS_REQUEST)
    inp = L.input_from_request(req)
    assert inp.kind == "cloud" and np.allclose(inp.points, pts, atol=1e-6) and inp.up is None
    with pytest.raises(ValueError):
        C.plan_grasps_request(T, header(), points=pts, vertices=v, faces=f)


def test_service_results_are_not_published_when_disabled():
    core, _, published = _core(FakePlanners(), params=Params({"publish_service_results": False}))
    assert core.handle_request(request(mesh=mesh_msg())).success
    assert published == []


def test_run_plan_without_grasps_is_a_success():
    class NoGrasps(FakePlanners):
        def mesh(self, *a, **k):
            plan = make_plan()
            plan.grasps = []
            return plan
    inp = L.PlanInput("mesh", "f", (0, 0), *torus_mesh(nu=4, nv=3))
    out = L.run_plan(inp, Params(), NoGrasps().planners())
    assert out.success and "no collision-free grasp" in out.message


# --- topics through the worker -------------------------------------------------------------------

def test_topic_inputs_are_planned_and_published_in_the_input_frame():
    fake = FakePlanners()
    core, log, published = _core(fake)
    core.start()
    try:
        core.submit("stamped_mesh", C.make_stamped_mesh(T, header("table", (3, 4)),
                                                        *torus_mesh(nu=8, nv=4)))
        assert core.worker.wait_idle(5)
        out = published[-1]
        assert set(out) == set(L.OUTPUT_TOPICS)
        for key in L.OUTPUT_TOPICS:
            if key == "moveit_grasps":  # a list: one moveit_msgs/Grasp per grasp
                assert len(out[key]) == len(out["hand_poses"].poses)
                for m in out[key]:
                    h = roundtrip(m, C.MOVEIT_GRASP).grasp_pose.header
                    assert (h.frame_id, h.stamp.sec, h.stamp.nanosec) == ("table", 3, 4), key
                continue
            name = {"plan": I.CAGING_PLAN, "markers": C.MARKER_ARRAY}.get(key, C.POSE_ARRAY)
            msg = roundtrip(out[key], name)  # each output serialises as its ROS type
            h = msg.markers[0].header if key == "markers" else msg.header
            assert (h.frame_id, h.stamp.sec, h.stamp.nanosec) == ("table", 3, 4), key
        assert len(out["finger_tips"].poses) == 2 * len(out["hand_poses"].poses) == 12
        assert len(out["ring_samples"].poses) == 2 * Params()["samples_per_ring"]

        core.submit("cloud", cloud_msg("cam", (9, 9)))
        assert core.worker.wait_idle(5)
        assert published[-1]["hand_poses"].header.frame_id == "cam"
        assert fake.calls[-1][0] == "cloud"
    finally:
        core.stop()


def test_plain_mesh_takes_the_frame_parameter_and_arrival_stamp():
    core, _, published = _core(FakePlanners(), params=Params({"mesh_frame_id": "world_x"}),
                               clock=lambda: 1234.5)
    core.start()
    try:
        core.submit("mesh", mesh_msg())
        assert core.worker.wait_idle(5)
        h = published[-1]["plan"].header
        assert h.frame_id == "world_x" and (h.stamp.sec, h.stamp.nanosec) == (1234, 500000000)
    finally:
        core.stop()


def test_bad_topic_input_is_logged_not_published():
    core, log, published = _core(FakePlanners())
    core.start()
    try:
        bad = cloud_msg()
        bad.fields = bad.fields[:2]
        core.submit("cloud", bad)
        assert core.worker.wait_idle(5)
        assert published == [] and "no z field" in log.text("warning")
        assert core.worker.failed == 0 and core.stats.failed == 1
        core.submit("cloud", cloud_msg())  # the node goes on
        assert core.worker.wait_idle(5)
        assert len(published) == 1
    finally:
        core.stop()


def test_latest_wins_through_the_core():
    fake = FakePlanners(delay=0.3)
    core, log, published = _core(fake)
    core.start()
    try:
        for k in range(4):
            core.submit("stamped_mesh", C.make_stamped_mesh(T, header(f"f{k}", (k + 1, 0)),
                                                            *torus_mesh(nu=6, nv=3)))
            time.sleep(0.02)
        assert core.worker.wait_idle(10)
        frames = [p["plan"].header.frame_id for p in published]
        assert frames == ["f0", "f3"]
        assert core.queue.dropped == 2 and "latest wins" in log.text("info")
        assert "dropped 2" in core.stats_line()
    finally:
        core.stop()


def test_stale_inputs_are_skipped():
    now = [200.0]
    core, log, published = _core(FakePlanners(), params=Params({"max_input_age": 1.0}),
                                 clock=lambda: now[0])
    core.start()
    try:
        core.submit("cloud", cloud_msg(stamp=(198, 0)))  # 2 s old
        assert core.worker.wait_idle(5)
        assert published == [] and core.stats.stale == 1 and "old" in log.text("warning")
        core.submit("cloud", cloud_msg(stamp=(199, 600_000_000)))
        assert core.worker.wait_idle(5)
        assert len(published) == 1
    finally:
        core.stop()


def test_markers_can_be_switched_off():
    out = L.Outcome(True, "", "f", (0, 0), plan=make_plan())
    assert "markers" not in L.build_outputs(T, out, Params({"publish_markers": False}))
    msgs = L.build_outputs(T, out, Params({"marker_object": False}))
    assert not [m for m in msgs["markers"].markers if m.ns == "object"]


def test_warm_up_plans_a_torus_and_a_bottle_before_any_input():
    fake = FakePlanners()
    core, log, published = _core(fake)
    assert core.warm_up()
    core.start()
    try:
        assert core.worker.wait_idle(5)
        assert [c[:3] for c in fake.calls] == [("mesh", 288, 576), ("mesh", 674, 1344)]
        assert published == [] and "warm-up plan (576 and 1344 faces)" in log.text("info")
        assert core.stats.planned == 0  # not counted as a plan
    finally:
        core.stop()
    broken = FakePlanners(raise_exc=RuntimeError("no numba"))
    core, log, _ = _core(broken)
    assert not core.warm_up()
    core.start()
    try:
        assert "warm-up plan failed (RuntimeError: no numba)" in log.text("warning")
        core.submit("cloud", cloud_msg())  # still serves inputs
        assert core.worker.wait_idle(5)
        assert core.stats.failed == 1
    finally:
        core.stop()


def test_stats_line_only_when_something_changed():
    core, _, _ = _core(FakePlanners())
    assert core.stats_line_if_changed() is None  # nothing happened yet
    core.handle_request(request(mesh=mesh_msg()))
    line = core.stats_line_if_changed()
    assert line is not None and line.startswith("planned 1, failed 0")
    assert core.stats_line_if_changed() is None
    core.handle_request(request())
    assert "failed 1" in core.stats_line_if_changed()


def test_submit_rejects_unknown_kinds():
    core, _, _ = _core(FakePlanners())
    with pytest.raises(ValueError):
        core.submit("pointcloud", None)


def test_python_logging_logger_works_too():
    records = []

    class Collect(logging.Handler):
        def emit(self, record):
            records.append(record.getMessage())

    logger = logging.getLogger("rope_caging_test_node_logic")
    handler = Collect()
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    try:
        core = L.PlannerCore(T, Params, lambda m: None, logger,
                             FakePlanners(raise_exc=KeyError("x")).planners())
        resp = core.handle_request(request(mesh=mesh_msg()))
    finally:
        logger.removeHandler(handler)
    assert not resp.success and any("KeyError" in r for r in records)


# --- parameters ----------------------------------------------------------------------------------

def test_defaults_pass_and_every_spec_is_declared():
    values = {s.name: s.default for s in SPECS}
    assert L.check_parameters(values) == (True, "")
    assert {s.name for s in L.node_specs()} == set(values)
    assert {"mesh_frame_id", "publish_markers", "max_input_age"} <= set(values)
    assert all(s.section == "node" for s in SPECS if s.name in ("mesh_frame_id", "max_input_age"))


@pytest.mark.parametrize("changes, match", [
    ({"tau_g": -0.1}, "tau_g.*below its minimum"),
    ({"num_isovalues": 2.5}, "num_isovalues.*integer"),
    ({"mesh_units": "furlong"}, "mesh_units.*one of"),
    ({"up": [0.0, 1.0]}, "up.*3 elements"),
    ({"publish_markers": 1}, "publish_markers.*true or false"),
    ({"min_object_size": 5.0, "max_object_size": 1.0}, "min_object_size.*max_object_size"),
    ({"tool_frame_rotation": [0.0, 0.0, 0.0, 0.0]}, "tool_frame_rotation"),
    ({"marker_line_width": 0.0}, "marker_line_width"),
])
def test_bad_parameter_changes_are_refused_with_a_reason(changes, match):
    ok, reason = L.check_parameters(changes, {s.name: s.default for s in SPECS})
    assert ok is False
    assert re.search(match, reason), reason


def test_parameter_changes_are_checked_against_current_values():
    current = {s.name: s.default for s in SPECS}
    current["max_object_size"] = 0.5
    assert not L.check_parameters({"min_object_size": 0.6}, current)[0]
    assert L.check_parameters({"min_object_size": 0.4}, current)[0]
    assert L.check_parameters({"use_sim_time": True}, current) == (True, "")  # not ours
    ok, _ = L.check_parameters({"up": array.array("d", [0.0, 1.0, 0.0])}, current)
    assert ok  # ROS hands arrays over as array.array
    assert L.params_from_values({"up": array.array("d", [1, 0, 0]), "x": 1})["up"] == [1.0, 0, 0]


def test_descriptor_info():
    by = {s.name: L.descriptor_info(s) for s in SPECS}
    assert by["tau_g"].type == "double" and by["tau_g"].float_range == (0.0, 10.0)
    assert by["num_isovalues"].type == "integer" and by["num_isovalues"].integer_range == (1, 1000)
    assert isinstance(by["num_isovalues"].integer_range[0], int)
    assert by["mesh_units"].type == "string" and "m, cm, mm, in" in by["mesh_units"].additional_constraints
    assert by["gripper.palm_size"].type == "double_array"
    assert "exactly 3" in by["gripper.palm_size"].additional_constraints
    assert by["publish_markers"].type == "bool" and by["publish_markers"].float_range is None
    assert by["mesh_frame_id"].type == "string" and by["mesh_frame_id"].additional_constraints == ""
    assert not any(d.read_only for d in by.values())
    assert all(d.description for d in by.values())
    for spec in SPECS:  # every default lies inside its declared range
        d = by[spec.name]
        if d.float_range:
            assert d.float_range[0] <= spec.default <= d.float_range[1]
        if d.integer_range:
            assert d.integer_range[0] <= spec.default <= d.integer_range[1]
