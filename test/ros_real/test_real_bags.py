"""Bags on real ROS 2, both storage plugins: the output of ``rope-caging replay`` plays in
``ros2 bag play`` into a subscriber, message for message; a bag that ``ros2 bag record`` made of
the node's outputs reads back with rope_caging's own reader (rope_caging.service.replay.BagSource and the
rosbags typestore of msg_defs/), and replaying its input gives the node's plan again."""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

import ros_harness as h
from ros_harness import client  # noqa: F401  (the fixture)

h.skip_without_ros()

import bag_replay  # noqa: E402  (test/launch, on the pytest pythonpath: writes a small input bag)

NS = "rc_real_bags"
STORAGES = ("mcap", "sqlite3")


def read_bag(path: Path) -> dict[str, list]:
    """topic -> deserialised messages (rosbags classes), read with rope_caging's reader."""
    from rope_caging.service.replay import BagSource
    from rope_caging.ros import interfaces

    ts = interfaces.get_typestore()
    src = BagSource(path)
    try:
        conns = {c.id: c for c in src.connections}
        out: dict[str, list] = {c.topic: [] for c in conns.values()}
        for cid, _t, raw in src.messages():
            c = conns[cid]
            out[c.topic].append(ts.deserialize_cdr(raw, c.msgtype))
    finally:
        src.close()
    return out


def bag_types(path: Path) -> dict[str, str]:
    from rope_caging.service.replay import BagSource

    src = BagSource(path)
    try:
        return {c.topic: c.msgtype for c in src.connections}
    finally:
        src.close()


def _importable(msgtype: str) -> bool:
    from rosidl_runtime_py.utilities import get_message

    try:
        get_message(msgtype)
    except (ImportError, AttributeError, ValueError):
        return False
    return True


@pytest.mark.parametrize("storage", STORAGES)
def test_replay_output_plays_in_ros2_bag_play(storage, client, tmp_path):
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosidl_runtime_py.utilities import get_message

    in_bag = bag_replay.write_bag(tmp_path / "inputs", bag_replay.scenario(f"/{NS}/play_in"),
                                  storage=storage)
    out_bag = tmp_path / "planned"
    h.run(h.rope_caging_cli() + ["replay", str(in_bag), str(out_bag), "--storage", storage,
                                 "--namespace", f"/{NS}/replayed_{storage}"], timeout=300)
    expected = read_bag(out_bag)
    types = bag_types(out_bag)
    assert set(types.values()) >= {"geometry_msgs/msg/PoseArray",
                                   "rope_caging_interfaces/msg/CagingPlan",
                                   "visualization_msgs/msg/MarkerArray"}, types
    # moveit_msgs is optional (the bundle has it): its topic is played only where it is installed
    types = {t: ty for t, ty in types.items() if _importable(ty)}
    # volatile: compatible with the bag's inputs (no QoS recorded) and its transient-local outputs
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    got = {t: client.collect(get_message(ty), t, qos) for t, ty in types.items()}
    # the delay lets discovery match our subscriptions before the first message
    h.run(["ros2", "bag", "play", str(out_bag), "-s", storage, "--delay", "2",
           "--disable-keyboard-controls", "--topics", *types], timeout=120)
    ok = h.wait_until(lambda: all(len(got[t]) >= len(expected[t]) for t in types), 30.0)
    assert ok, {t: (len(got[t]), len(expected[t])) for t in types}
    for t in types:
        assert len(got[t]) == len(expected[t]), t
        if types[t] != "visualization_msgs/msg/MarkerArray":
            assert [h.stamp_of(m) for m in got[t]] == [h.stamp_of(m) for m in expected[t]], t
    plans = [m for t, ms in got.items() if types[t].endswith("CagingPlan") for m in ms]
    assert [len(m.grasps) for m in plans] == [
        len(m.grasps) for t, ms in expected.items() if t in types and types[t].endswith("CagingPlan")
        for m in ms]
    assert any(len(m.grasps) > 0 for m in plans), "the bottle is caged at its neck"


@pytest.fixture(scope="module")
def node(tmp_path_factory):
    yield from h.serve(h.Node("launch", NS, {"publish_markers": True},
                              tmp_path_factory.mktemp("bags"),
                              remaps={"mesh_topic": f"/{NS}/object_mesh"}))


@pytest.mark.parametrize("storage", STORAGES)
def test_recorded_node_outputs_read_back_with_our_reader(storage, node, client, tmp_path):
    from rope_caging_interfaces.msg import StampedMesh

    names, out = h.subscribe_outputs(client, node)
    mesh_topic = f"/{NS}/object_mesh"
    pub = client.publisher(StampedMesh, mesh_topic)
    bag = tmp_path / f"recorded_{storage}"
    topics = [mesh_topic] + sorted(names.values())
    rec = h.Proc(["ros2", "bag", "record", "-s", storage, "-o", str(bag), "--topics", *topics],
                 tmp_path / "record.log")
    try:
        # the recorder subscribed to the input and to every output (beside the node / us)
        ready = h.wait_until(lambda: client.node.count_subscribers(mesh_topic) >= 2 and all(
            client.node.count_subscribers(t) >= 2 for t in names.values()), 60.0)
        assert ready, f"ros2 bag record did not subscribe:\n{rec.tail()}"
        stamp = (6000 + STORAGES.index(storage), 500)
        v, f = h.bottle()
        pub.publish(h.stamped_mesh("recorded_frame", stamp, v, f))
        assert h.wait_until(lambda: all(h.with_stamp(m, stamp) for m in out.values()))
        live = h.check_outputs(out, "recorded_frame", stamp)
        time.sleep(1.0)  # the recorder got them too (same discovery, reliable QoS)
    finally:
        rc = rec.stop()
    assert rc == 0, rec.tail()

    back = read_bag(bag)
    assert set(back) == set(topics), (sorted(back), topics)
    sent = h.with_stamp(back[mesh_topic], stamp)
    assert len(sent) == 1 and len(sent[0].mesh.vertices) == len(v)
    assert np.allclose([[p.x, p.y, p.z] for p in sent[0].mesh.vertices], v)
    plan = h.with_stamp(back[names["plan"]], stamp)[-1]
    hands = h.with_stamp(back[names["hand_poses"]], stamp)[-1]
    assert plan.header.frame_id == hands.header.frame_id == "recorded_frame"
    assert len(plan.grasps) == len(hands.poses) == len(live["hand_poses"].poses) > 0
    assert len(plan.rings) == len(live["plan"].rings)
    assert np.allclose([[p.position.x, p.position.y, p.position.z] for p in hands.poses],
                       [[p.position.x, p.position.y, p.position.z]
                        for p in live["hand_poses"].poses])

    # the recorded input through rope-caging replay: the same plan as the node's
    again = tmp_path / "replayed"
    h.run(h.rope_caging_cli() + ["replay", str(bag), str(again), "--topics", mesh_topic,
                                 "--namespace", "/replayed"], timeout=300)
    replayed = h.with_stamp(read_bag(again)["/replayed/plan"], stamp)
    assert len(replayed) == 1
    assert len(replayed[0].rings) == len(plan.rings)
    assert len(replayed[0].grasps) == len(plan.grasps)
