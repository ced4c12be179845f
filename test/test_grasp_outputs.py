"""Grasp outputs for the controller and MoveIt: Grasp.msg margins and pre-grasp pose,
the pre_grasp_poses PoseArray, moveit_msgs/Grasp messages (rosbags typestore, CDR round trip,
fields checked against the definitions in moveit/moveit_msgs) and the replayed bag's topics."""
from __future__ import annotations

import io
import math

import numpy as np
import pytest

from rope_caging.objects import shapes
from rope_caging.model.params import Params
from rope_caging.service.replay import output_topics, replay
from rope_caging.ros import conversions as C
from rope_caging.ros import interfaces as I
from rope_caging.service import planning as L

TS = I.get_typestore()
T = TS.types


def roundtrip(msg, name):
    return TS.deserialize_cdr(TS.serialize_cdr(msg, name), name)


@pytest.fixture(scope="module")
def plan():
    from rope_caging.pipeline import plan_mesh

    m = shapes.bottle(faces_hint=3000)
    p = plan_mesh(m.vertices, m.faces, Params({"num_isovalues": 20}))
    assert p.grasps, p.rejections
    return p


def test_moveit_definitions_match_moveit_msgs():
    """Field names and types as in moveit_msgs/msg/Grasp.msg and GripperTranslation.msg."""
    grasp = T[C.MOVEIT_GRASP]
    assert list(grasp.__dataclass_fields__)[:-1] == [
        "id", "pre_grasp_posture", "grasp_posture", "grasp_pose", "grasp_quality",
        "pre_grasp_approach", "post_grasp_retreat", "post_place_retreat", "max_contact_force",
        "allowed_touch_objects"]
    assert list(T[C.MOVEIT_GRIPPER_TRANSLATION].__dataclass_fields__)[:-1] == [
        "direction", "desired_distance", "min_distance"]


def test_moveit_grasps_follow_the_plan(plan):
    header = C.make_header(T, "base", (7, 8))
    p = Params({"moveit.joint_names": "left, right", "moveit.open_positions": [0.1, 0.2],
                "moveit.closed_positions": [0.9, 0.8], "moveit.posture_time": 1.5})
    msgs = C.moveit_grasps(T, plan, header, p)
    assert len(msgs) == len(plan.grasps)
    for k, (m, g) in enumerate(zip(msgs, plan.grasps)):
        m = roundtrip(m, C.MOVEIT_GRASP)
        assert m.id == f"grasp_{k}"
        assert m.grasp_pose.header.frame_id == "base" and m.grasp_pose.header.stamp.sec == 7
        pos = m.grasp_pose.pose.position
        assert np.allclose([pos.x, pos.y, pos.z], g.position)
        q = m.grasp_pose.pose.orientation
        assert np.allclose(np.abs([q.x, q.y, q.z, q.w]), np.abs(g.orientation))
        assert m.grasp_quality == g.score
        d = m.pre_grasp_approach.direction.vector
        assert np.allclose([d.x, d.y, d.z], g.rotation[:, 0])
        assert m.pre_grasp_approach.desired_distance == pytest.approx(p["approach_distance"])
        assert m.pre_grasp_approach.min_distance == pytest.approx(p["moveit.approach_min_distance"])
        r = m.post_grasp_retreat.direction.vector
        assert np.allclose([r.x, r.y, r.z], [0, 0, 1])
        assert m.post_grasp_retreat.desired_distance == pytest.approx(p["moveit.retreat_distance"])
        b = m.post_place_retreat.direction.vector
        assert np.allclose([b.x, b.y, b.z], -g.rotation[:, 0])
        assert m.pre_grasp_posture.joint_names == ["left", "right"]
        assert np.allclose(m.pre_grasp_posture.points[0].positions, [0.1, 0.2])
        assert np.allclose(m.grasp_posture.points[0].positions, [0.9, 0.8])
        t = m.grasp_posture.points[0].time_from_start
        assert (t.sec, t.nanosec) == (1, 500_000_000)
    with pytest.raises(ValueError, match="joint_names"):
        C.moveit_grasps(T, plan, header, p.replace(**{"moveit.open_positions": [0.0]}))


def test_grasp_message_carries_margins_pre_grasp_and_widths(plan):
    g = plan.grasps[0]
    m = roundtrip(C.grasp_message(T, g), I.GRASP)
    pre = m.pre_grasp_pose.position
    assert np.allclose([pre.x, pre.y, pre.z], g.position - 0.1 * g.rotation[:, 0])
    assert m.approach_distance == 0.1 and m.open_width == g.open_width
    assert m.closing_width == g.closing_width < m.open_width
    assert m.clearance == g.margins["clearance"]
    assert m.cage_kind == g.margins["cage_kind"] != "unknown"  # the cage stage ran
    # the default soft hand has no finger reach (a rigid hand's margin): NaN, like other Nones
    for field, key in (("cage_margin", "cage"), ("loop_margin", "loop"), ("reach_margin", "reach")):
        v = g.margins[key]
        assert math.isnan(getattr(m, field)) if v is None else getattr(m, field) == v
    assert np.allclose([m.retreat_direction.x, m.retreat_direction.y, m.retreat_direction.z], [0, 0, 1])
    # the linear motors' set-points: open, cage, grasp per finger [m], in the message as planned
    assert m.hand_model == g.model == "soft"
    for key in ("open", "cage", "grasp"):
        assert np.array_equal(getattr(m, f"stroke_{key}"), g.stroke[key])
    assert np.all(np.asarray(m.stroke_open) == 0.0)
    assert np.all((0.0 < np.asarray(m.stroke_cage)) & (np.asarray(m.stroke_cage) <= m.stroke_grasp))


def test_outputs_have_pre_grasp_poses_in_grasp_order_and_best_marker(plan):
    out = L.Outcome(True, "", "base", (1, 2), plan=plan)
    msgs = L.build_outputs(T, out, Params())
    pre = msgs["pre_grasp_poses"]
    assert len(pre.poses) == len(plan.grasps)
    for pose, g in zip(pre.poses, plan.grasps):
        assert np.allclose([pose.position.x, pose.position.y, pose.position.z], g.pre_grasp_position)
    assert len(msgs["moveit_grasps"]) == len(plan.grasps)
    assert "moveit_grasps" not in L.build_outputs(T, out, Params({"publish_moveit_grasps": False}))
    best = [mk for mk in msgs["markers"].markers if mk.ns == "best_grasp"][0]
    top = max(plan.grasps, key=lambda g: g.score)
    assert top is plan.grasps[0]
    assert np.allclose([best.points[0].x, best.points[0].y, best.points[0].z], top.position)


def test_replayed_bag_has_pre_grasp_poses_and_moveit_grasps(tmp_path):
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer

    m = shapes.bottle(faces_hint=3000)
    msg = C.make_stamped_mesh(T, C.make_header(T, "object", (5, 6)), m.vertices, m.faces)
    with Writer(tmp_path / "in", version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/object/mesh", I.STAMPED_MESH, typestore=TS)
        w.write(c, 10 ** 9, bytes(TS.serialize_cdr(msg, I.STAMPED_MESH)))
    report = replay(tmp_path / "in", tmp_path / "out", params={"num_isovalues": 20},
                    stream=io.StringIO())
    assert report.timings[0].success and report.timings[0].grasps > 0
    out = output_topics()
    got = {}
    with Reader(tmp_path / "out") as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        for conn, t, raw in reader.messages():
            got.setdefault(conn.topic, []).append(TS.deserialize_cdr(raw, conn.msgtype))
    assert types[out["moveit_grasps"]] == C.MOVEIT_GRASP
    n = report.timings[0].grasps
    assert len(got[out["pre_grasp_poses"]]) == 1 and len(got[out["pre_grasp_poses"]][0].poses) == n
    assert [g.id for g in got[out["moveit_grasps"]]] == [f"grasp_{k}" for k in range(n)]
    qualities = [g.grasp_quality for g in got[out["moveit_grasps"]]]
    assert qualities == sorted(qualities, reverse=True)
    # the plan in the bag carries each grasp's cable strokes: open 0 < cage <= grasp [m]
    plan = got[out["plan"]][0]
    assert len(plan.grasps) == n
    for g in plan.grasps:
        assert g.hand_model == "soft" and np.all(np.asarray(g.stroke_open) == 0.0)
        assert np.all((0.0 < np.asarray(g.stroke_cage)) & (np.asarray(g.stroke_cage) <= g.stroke_grasp))


def test_node_refuses_moveit_postures_that_do_not_match_the_joints():
    ok, reason = L.check_parameters({"moveit.joint_names": "a,b,c"})
    assert not ok and "moveit.open_positions" in reason
    ok, _ = L.check_parameters({"moveit.joint_names": "motor", "moveit.open_positions": [0.0],
                                "moveit.closed_positions": [0.02]})
    assert ok
