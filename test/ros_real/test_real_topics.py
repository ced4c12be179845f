"""Topics on real ROS 2: rope_caging_node started with ``ros2 launch`` (remapped inputs, a params
file), inputs published by this test's process, outputs read back in the input's frame and stamp;
bad inputs are logged and the node keeps serving."""
from __future__ import annotations

import re
import time

import numpy as np
import pytest

import ros_harness as h
from ros_harness import client  # noqa: F401  (the fixture)

h.skip_without_ros()

NS = "rc_real_topics"
INPUTS = {"mesh_topic": f"/{NS}/in/stamped", "mesh_plain_topic": f"/{NS}/in/plain",
          "cloud_topic": f"/{NS}/in/cloud"}
PLAIN_FRAME = "plain_mesh_frame"
SAMPLES = 7


@pytest.fixture(scope="module")
def node(tmp_path_factory):
    yield from h.serve(h.Node("launch", NS, {"mesh_frame_id": PLAIN_FRAME, "publish_markers": True,
                                             "samples_per_ring": SAMPLES},
                              tmp_path_factory.mktemp("topics"), remaps=INPUTS))


@pytest.fixture(scope="module")
def io(node, client):
    """(input publishers by kind, output lists by key)."""
    from rope_caging_interfaces.msg import StampedMesh
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import PointCloud2
    from shape_msgs.msg import Mesh

    # the launch file's remappings reached the node (once discovery shows its subscriptions)
    h.wait_until(lambda: set(INPUTS.values()) <= set(client.topics_of(node, "subscriptions")), 30)
    subs = client.topics_of(node, "subscriptions")
    for arg, topic in INPUTS.items():
        assert topic in subs, f"{arg}:={topic} not among the node's subscriptions {sorted(subs)}"
    _, out = h.subscribe_outputs(client, node)
    pubs = {"stamped": client.publisher(StampedMesh, INPUTS["mesh_topic"]),
            "plain": client.publisher(Mesh, INPUTS["mesh_plain_topic"]),
            "cloud": client.publisher(PointCloud2, INPUTS["cloud_topic"], qos_profile_sensor_data)}
    return pubs, out


def wait_outputs(out, stamp, timeout=h.TIMEOUT):
    ok = h.wait_until(lambda: all(h.with_stamp(msgs, stamp) for msgs in out.values()), timeout)
    assert ok, {k: [h.stamp_of(m) for m in v] for k, v in out.items()}


def test_the_node_loads_its_kernels_from_the_build_before_it_subscribes(node):
    """The warm-up plan is logged before 'ready:' (subscriptions and service made after it), and
    colcon build's kernel cache served it: every kernel loaded, none compiled at start-up."""
    log = node.proc.log()
    warm, ready = log.find("warm-up plan"), log.find("ready: inputs")
    assert 0 <= warm < ready, node.proc.tail()
    line = log[warm:].splitlines()[0]
    assert re.search(r"numba kernels: [1-9]\d* loaded from the cache, 0 compiled", line), line


def test_stamped_mesh_gives_outputs_in_its_frame_and_stamp(node, io):
    pubs, out = io
    stamp = (1001, 250)
    pubs["stamped"].publish(h.stamped_mesh("bottle_frame", stamp))
    wait_outputs(out, stamp)
    got = h.check_outputs(out, "bottle_frame", stamp, samples_per_ring=SAMPLES)
    assert len(got["hand_poses"].poses) > 0, "the bottle's neck must give a caging grasp"
    assert len(got["plan"].rings) > 0
    assert node.alive()


def test_plain_mesh_takes_mesh_frame_id_and_arrival_time(node, io):
    pubs, out = io
    before = {k: len(v) for k, v in out.items()}
    t0 = time.time()
    pubs["plain"].publish(h.plain_mesh())
    assert h.wait_until(lambda: all(len(out[k]) > before[k] for k in out)), "no outputs"
    t1 = time.time()
    stamp = h.stamp_of(out["plan"][-1])
    got = h.check_outputs(out, PLAIN_FRAME, stamp, samples_per_ring=SAMPLES)
    # a plain Mesh has no header: the node stamps it on arrival (its clock is the system clock)
    assert t0 - 1.0 <= stamp[0] + stamp[1] * 1e-9 <= t1 + 1.0, (t0, stamp, t1)
    assert len(got["hand_poses"].poses) > 0


def test_cloud_gives_outputs_in_its_frame_and_stamp(node, io):
    why = h.open3d_missing()
    if why:
        pytest.skip(f"the cloud path needs open3d: {why}")
    pubs, out = io
    stamp = (1003, 0)
    pubs["cloud"].publish(h.cloud("camera_frame", stamp))
    wait_outputs(out, stamp, timeout=2 * h.TIMEOUT)
    got = h.check_outputs(out, "camera_frame", stamp, samples_per_ring=SAMPLES)
    assert len(got["plan"].rings) > 0, node.proc.tail()


def _bad_clouds():
    from sensor_msgs.msg import PointCloud2, PointField

    empty = h.cloud("camera_frame", (1010, 0), np.zeros((0, 3)))
    no_xyz = PointCloud2(header=h.header("camera_frame", (1011, 0)), height=1, width=4,
                         fields=[PointField(name="intensity", offset=0, datatype=7, count=1)],
                         is_bigendian=False, point_step=4, row_step=16, data=bytes(16),
                         is_dense=True)
    nan = h.cloud("camera_frame", (1012, 0), np.full((50, 3), np.nan))
    return [empty, no_xyz, nan]


def test_bad_inputs_are_logged_and_the_node_keeps_serving(node, io):
    pubs, out = io
    v, f = h.bottle()
    out_of_range = h.stamped_mesh("bottle_frame", (1020, 0))
    out_of_range.mesh.triangles[5].vertex_indices[1] = len(v) + 3
    plain_out_of_range = h.plain_mesh()
    plain_out_of_range.triangles[0].vertex_indices[2] = len(v)
    bad = [
        ("stamped", out_of_range, r"refers to vertex"),
        ("plain", plain_out_of_range, r"refers to vertex"),
        ("stamped", h.stamped_mesh("bottle_frame", (1021, 0), v * 1000.0, f),  # millimetres
         r"max_object_size|too large|across"),
    ] + [("cloud", c, r"point cloud") for c in _bad_clouds()]
    for i, (kind, msg, pattern) in enumerate(bad, start=1):
        # one at a time: the topic queue is latest-wins, a second bad input would replace the first
        pubs[kind].publish(msg)
        lines = node.proc.wait_log(r"ignored bad|\[topic\].*failed", count=i)
        assert __import__("re").search(pattern, lines[-1]), (kind, lines[-1])
        assert node.alive(), node.proc.tail()
    for msgs in out.values():
        assert not [m for m in msgs if h.stamp_of(m) in ((1020, 0), (1021, 0))]
    stamp = (1030, 0)
    pubs["stamped"].publish(h.stamped_mesh("bottle_frame", stamp))
    wait_outputs(out, stamp)
    h.check_outputs(out, "bottle_frame", stamp, samples_per_ring=SAMPLES)
    assert node.alive()


def test_moveit_grasps_and_strokes_reach_a_real_graph(node, io, client):
    """One moveit_msgs/Grasp per grasp on 'moveit_grasps' (the bundle has moveit_msgs), in grasp
    order, in the input's frame and stamp; the plan's grasps carry the soft hand's strokes."""
    from moveit_msgs.msg import Grasp as MoveItGrasp
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    topic = client.find(node, "publishers", "moveit_msgs/msg/Grasp", suffix="moveit_grasps")
    got = client.collect(MoveItGrasp, topic, QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    assert h.wait_until(lambda: client.node.count_publishers(topic) >= 1, 30.0)
    time.sleep(1.0)  # discovery: our subscription matched before the plan is published
    pubs, out = io
    stamp = (1040, 125)
    pubs["stamped"].publish(h.stamped_mesh("moveit_frame", stamp))
    wait_outputs(out, stamp)
    plan = h.with_stamp(out["plan"], stamp)[-1]
    assert len(plan.grasps) > 0
    assert h.wait_until(lambda: len(h.with_stamp(got, stamp)) >= len(plan.grasps), h.TIMEOUT)
    mine = h.with_stamp(got, stamp)
    assert [m.id for m in mine] == [f"grasp_{k}" for k in range(len(plan.grasps))]
    for m, g in zip(mine, plan.grasps):
        assert m.grasp_pose.header.frame_id == "moveit_frame"
        p, q = m.grasp_pose.pose.position, g.hand_pose.position
        assert np.allclose([p.x, p.y, p.z], [q.x, q.y, q.z])
        assert m.grasp_quality == pytest.approx(g.score)
        assert g.hand_model == "soft"
        assert np.all(np.asarray(g.stroke_open) == 0.0)
        assert np.all((0.0 < np.asarray(g.stroke_cage)) & (np.asarray(g.stroke_cage) <= g.stroke_grasp))
