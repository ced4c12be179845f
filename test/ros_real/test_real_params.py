"""Parameters on real ROS 2 through ``ros2 param``: a bad value is refused with the reason and
not applied; a good one is applied to the next plan."""
from __future__ import annotations

import pytest

import ros_harness as h
from ros_harness import client  # noqa: F401  (the fixture)

h.skip_without_ros()

NS = "rc_real_params"


@pytest.fixture(scope="module")
def node(tmp_path_factory):
    yield from h.serve(h.Node("run", NS, {"max_grasps": 0, "samples_per_ring": 16},
                              tmp_path_factory.mktemp("params")))


def param(node, *args, check=True):
    """``ros2 param VERB node ARGS`` (no daemon: nothing left running); its output."""
    verb, *rest = args
    return h.run(["ros2", "param", verb, "--no-daemon", "--spin-time", "0.5", "--timeout", "30",
                  node.full_name, *rest], check=check).stdout


@pytest.fixture(scope="module")
def io(node, client):
    from rope_caging_interfaces.msg import StampedMesh

    topic = client.find(node, "subscriptions", "rope_caging_interfaces/msg/StampedMesh")
    _, out = h.subscribe_outputs(client, node)
    return client.publisher(StampedMesh, topic), out


def plan_once(io, stamp):
    pub, out = io
    pub.publish(h.stamped_mesh("params_frame", stamp))
    assert h.wait_until(lambda: all(h.with_stamp(m, stamp) for m in out.values())), \
        {k: [h.stamp_of(m) for m in v] for k, v in out.items()}
    return h.check_outputs(out, "params_frame", stamp)


@pytest.mark.parametrize("name, value, reason", [
    ("marker_line_width", "-1.0", "marker_line_width"),  # below the declared range
    ("min_object_size", "100.0", "max_object_size"),  # our cross-check: above max_object_size
    ("num_isovalues", "not_a_number", "Wrong parameter type"),  # rclpy's type check
])
def test_bad_value_is_refused_with_the_reason(node, name, value, reason):
    before = param(node, "get", name)
    out = param(node, "set", name, value, check=False)
    assert "Setting parameter failed" in out, out
    assert reason in out, out
    assert param(node, "get", name) == before, "a refused value must not be applied"
    assert node.alive()


def test_good_value_applies_to_the_next_plan(node, io):
    first = plan_once(io, (5001, 0))
    n_hands = len(first["hand_poses"].poses)
    assert n_hands > 1, "the bottle gives several grasps with max_grasps 0 (all)"
    assert len(first["ring_samples"].poses) == 16 * len(first["plan"].rings)

    assert "Set parameter successful" in param(node, "set", "max_grasps", "1")
    assert "Set parameter successful" in param(node, "set", "samples_per_ring", "3")
    assert "Integer value is: 1" in param(node, "get", "max_grasps")
    second = plan_once(io, (5002, 0))
    assert len(second["hand_poses"].poses) == 1
    assert len(second["finger_tips"].poses) == 2
    assert len(second["ring_samples"].poses) == 3 * len(second["plan"].rings)
    assert node.alive()
