"""One test per crash the fuzzing found (test_fuzz.py, bench/fuzz.py), on the smallest input."""
from __future__ import annotations

import math

import numpy as np
import pytest

import strategies as S
from rope_caging.model.errors import InputError, ParameterError
from rope_caging.mesh.field import unit
from rope_caging.grasp.grasps import tool_rotation
from rope_caging.model.params import Params
from rope_caging.pipeline import plan_mesh
from rope_caging.ros import conversions as C
from rope_caging.service import planning as L


@pytest.mark.parametrize("name, value", [
    ("num_isovalues", math.nan), ("num_isovalues", math.inf), ("max_grasps", -math.inf),
    ("tau_g", 10 ** 400), ("num_isovalues", 10 ** 400), ("up", [0.0, 10 ** 400, 1.0]),
])
def test_params_non_finite_or_huge_numbers_are_parameter_errors(name, value):
    # were ValueError (int(nan)) and OverflowError (int(inf), float(10**400))
    with pytest.raises(ParameterError, match=name):
        Params({name: value})
    ok, reason = L.check_parameters({name: value})
    assert not ok and name in reason


def test_check_parameters_reports_a_bad_current_value():
    ok, reason = L.check_parameters({"mesh_units": "m"}, {"perception.plane_iterations": math.nan})
    assert not ok and "perception.plane_iterations" in reason


@pytest.mark.parametrize("v, want", [
    ((1e200, 1e200, 0.0), (2 ** -0.5, 2 ** -0.5, 0.0)),  # the norm overflowed: up became 0
    ((-1e308, 1e308, 1e308), (-(3 ** -0.5), 3 ** -0.5, 3 ** -0.5)),
    ((1e-200, 0.0, 0.0), (1.0, 0.0, 0.0)),  # the norm underflowed: a direction became "unset"
    ((5e-324, 0.0, -5e-324), (2 ** -0.5, 0.0, -(2 ** -0.5))),
])
def test_up_with_huge_or_tiny_components_keeps_its_direction(v, want):
    got = L.parse_up(C.make_vector3(S.T, v))
    np.testing.assert_allclose(got, want, atol=1e-12)
    np.testing.assert_allclose(unit(np.array(v)), want, atol=1e-12)
    assert L.parse_up(C.make_vector3(S.T, (0.0, -0.0, 0.0))) is None


def test_request_with_huge_up_reaches_the_planner_as_a_unit_vector():
    seen = []
    stand_in = S.StandInPlanners()

    def mesh(v, f, params=None, up=None, **kw):
        assert up is None  # one channel: the request's up travels in the parameters
        seen.append(params["up"])
        return stand_in.mesh(v, f, params=params, **kw)

    h = S.CoreHarness(L.Planners(mesh, stand_in.cloud))
    try:
        v, f = S.tetrahedron()
        req = C.plan_grasps_request(S.T, C.make_header(S.T, "obj"), vertices=v, faces=f,
                                    up=(0.0, 1e200, 1e200))
        resp = h.core.handle_request(req)
    finally:
        h.close()
    assert resp.success, resp.message
    np.testing.assert_allclose(seen[0], (0.0, 2 ** -0.5, 2 ** -0.5), atol=1e-12)


def test_huge_quaternions_normalise():
    R = tool_rotation([1e300, 0.0, 0.0, 1e300])  # was a zero quaternion: scipy ValueError
    np.testing.assert_allclose(R, tool_rotation([1.0, 0.0, 0.0, 1.0]), atol=1e-12)
    np.testing.assert_allclose(C.unit_quaternion([0.0, 1e300, 0.0, 1e300]),
                               [0.0, 2 ** -0.5, 0.0, 2 ** -0.5], atol=1e-12)
    with pytest.raises(ValueError):
        C.unit_quaternion([0.0, 0.0, 0.0, 0.0])


def test_plan_with_huge_tool_frame_rotation_equals_its_unit_version():
    v, f = S.small_torus(8, 4)
    # held in the air: on its table, a flat torus has no meridian grasp (the fingers would have
    # to pass under the tube)
    # (the rigid hand: the soft hand's 5 cm fingers find no meridian grasp on this small torus)
    air = {"support_plane": "none", "gripper.model": "rigid"}
    a = plan_mesh(v, f, params={**air, "tool_frame_rotation": [1e300, 0.0, 0.0, 1e300]})
    b = plan_mesh(v, f, params={**air, "tool_frame_rotation": [1.0, 0.0, 0.0, 1.0]})
    assert len(a.grasps) == len(b.grasps) > 0
    for ga, gb in zip(a.grasps, b.grasps):
        np.testing.assert_allclose(ga.orientation, gb.orientation, atol=1e-9)


@pytest.mark.parametrize("indices", [[0, 1], [0, 1, 2, 3], []])
def test_mesh_triangle_without_three_indices_is_an_input_error(indices):
    v, f = S.tetrahedron()
    msg = S.mesh_msg(v, f.tolist())
    msg.triangles[1].vertex_indices = indices  # was a numpy ValueError (ragged) or a silent regroup
    with pytest.raises(InputError, match="triangle 1 has"):
        C.mesh_to_arrays(msg)


def test_every_triangle_with_four_indices_is_not_regrouped():
    v, f = S.cube()
    msg = S.mesh_msg(v, [list(t) + [0] for t in f[:3].tolist()])  # 12 indices = 4 "triangles"
    with pytest.raises(InputError, match="triangle 0 has 4"):
        C.mesh_to_arrays(msg)


def test_request_for_up_to_uint32_max_grasps_gets_all_of_them():
    # was "parameter 'max_grasps' = 4294967295 is above its maximum 1000000"
    h = S.CoreHarness(S.StandInPlanners().planners())
    try:
        v, f = S.tetrahedron()
        req = C.plan_grasps_request(S.T, C.make_header(S.T, "obj"), vertices=v, faces=f,
                                    max_grasps=2 ** 32 - 1)
        resp = h.core.handle_request(req)
    finally:
        h.close()
    assert resp.success, resp.message
    assert len(resp.plan.grasps) == 6  # all of the stand-in plan's grasps


def test_finger_capsules_are_resized_in_place_and_collide_as_new_ones():
    # the soak grew 10 kB per plan: python-fcl leaks ~32 B per CollisionObject, and a new one was
    # made for every finger segment whose length changed
    import fcl

    from rope_caging.grasp.gripper import GripperGeometry, GripperShapes, Hands

    geom = GripperGeometry.default()
    n = 6
    rng = np.random.default_rng(3)
    roots = np.zeros((n, 2, 3))
    roots[:, 1, 1] = 0.04
    knuckles = roots + np.array([0.0, 0.0, 1.0]) * rng.uniform(0.01, 0.08, (n, 2, 1))
    tips = knuckles + np.array([1.0, 0.0, 0.0]) * rng.uniform(0.01, 0.08, (n, 2, 1))
    hands = Hands(position=np.zeros((n, 3)), rotation=np.repeat(np.eye(3)[None], n, axis=0),
                  tips=tips, roots=roots, knuckles=knuckles, opening=np.full(n, 0.04),
                  reach=np.full((n, 2), 0.1))
    shapes = GripperShapes(geom)
    probe = fcl.CollisionObject(fcl.Sphere(0.004), fcl.Transform())
    seen = []  # kept alive, so that no id is reused
    for i, (_, fingers) in enumerate(shapes.posed(hands)):
        seen.extend(fingers)
        segments = [(roots[i, 0], knuckles[i, 0]), (knuckles[i, 0], tips[i, 0]),
                    (roots[i, 1], knuckles[i, 1]), (knuckles[i, 1], tips[i, 1])]
        for obj, (a, b) in zip(fingers, segments):
            fresh = GripperShapes(geom)._capsule(0, float(np.linalg.norm(b - a)), *_pose(a, b))
            for t in np.linspace(-0.2, 1.2, 15):  # probes along the segment, past both ends
                p = a + t * (b - a) + np.array([0.0, 0.0, 0.0085])
                probe.setTransform(fcl.Transform(p))
                req = fcl.CollisionRequest()
                assert (fcl.collide(obj, probe, req, fcl.CollisionResult()) > 0) == (
                    fcl.collide(fresh, probe, req, fcl.CollisionResult()) > 0)
    assert len({id(c) for c in seen}) == 4  # one object per finger segment, whatever the lengths


def _pose(a, b):
    from rope_caging.grasp.gripper import z_to

    return z_to((b - a)[None])[0], 0.5 * (a + b)


def test_damaged_mcap_that_repeats_a_channel_replays(tmp_path):
    # bench/fuzz.py bag:1000548 (bits flipped in a mislabelled mcap): two channel records with the
    # same topic and type; rosbags' writer raised "Connection can only be added once"
    from rope_caging.service.replay import BagSource, replay

    case = S.bag_case(S.RandomDraw(1000548))
    src = S.write_bag_case(case, tmp_path)
    source = BagSource(src)
    keys = [(c.topic, c.msgtype) for c in source.connections]
    source.close()
    assert len(keys) > len(set(keys)), "the case no longer repeats a channel"
    report = replay(src, tmp_path / "out", planners=S.StandInPlanners().planners(), progress=False)
    assert report.read > 0 and report.timings
    assert not any(t.message.startswith("internal error") for t in report.timings)


def test_damaged_mcap_with_a_time_beyond_int32_seconds_replays(tmp_path):
    # bench/fuzz.py bag:2114006406 (an mcap cut short and overwritten): a bare Mesh message at a
    # bag time of 1.2e19 ns took that time as its outputs' header stamp, and serialising the
    # PoseArray raised struct.error (sec is an int32)
    from rope_caging.service.replay import BagError, bag_stamp, replay

    assert bag_stamp(12_164_790_675 * 10 ** 9 + 5) == (0, 0)
    assert bag_stamp(-1) == (0, 0)
    assert bag_stamp(1_700_000_000 * 10 ** 9 + 5) == (1_700_000_000, 5)
    assert bag_stamp((2 ** 31 - 1) * 10 ** 9) == (2 ** 31 - 1, 0)
    case = S.bag_case(S.RandomDraw(2114006406))
    src = S.write_bag_case(case, tmp_path)
    # the cut-off end is reported as such, with what was planned before it
    with pytest.raises(BagError, match="truncated or damaged") as err:
        replay(src, tmp_path / "out", planners=S.StandInPlanners().planners(), progress=False)
    report = err.value.report
    assert report.timings and report.written
    assert not any(t.message.startswith("internal error") for t in report.timings)


def test_wait_idle_does_not_return_while_an_item_is_handed_over():
    # the soak counted a topic plan as unpublished: wait_idle returned in the gap between the
    # queue giving the item away (not pending) and the worker setting busy
    import time

    class SlowHandOver(L.LatestWinsQueue):
        def get(self, timeout=None):
            item = super().get(timeout)
            time.sleep(0.2)  # widen the gap
            return item

    handled = []
    w = L.Worker(SlowHandOver(), handled.append).start()
    try:
        for k in range(3):
            w.queue.put(k)
            time.sleep(0.05)  # let the worker take it: the queue is no longer pending
            assert w.wait_idle(30.0)
            assert handled == list(range(k + 1))
    finally:
        w.stop()
