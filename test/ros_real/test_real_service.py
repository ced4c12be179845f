"""The PlanGrasps service on real ROS 2: rope_caging_node started with ``ros2 run ... --ros-args
--params-file``, called from this test's process and from the example client
(examples/plan_client.py) in a process of its own."""
from __future__ import annotations

import json
import sys

import numpy as np
import pytest

import ros_harness as h
from ros_harness import client  # noqa: F401  (the fixture)

h.skip_without_ros()

NS = "rc_real_service"
MAX_GRASPS = 3


@pytest.fixture(scope="module")
def node(tmp_path_factory):
    yield from h.serve(h.Node("run", NS, {"max_grasps": MAX_GRASPS, "mesh_frame_id": "unused"},
                              tmp_path_factory.mktemp("service")))


@pytest.fixture(scope="module")
def service(node, client):
    from rope_caging_interfaces.srv import PlanGrasps

    name = client.find(node, "services", "rope_caging_interfaces/srv/PlanGrasps")
    return client.service_client(PlanGrasps, name)


def request(frame="request_frame", stamp=(2001, 7), mesh=True, points=None, max_grasps=0):
    from rope_caging.ros import conversions as conv

    v, f = h.bottle()
    if mesh:
        return conv.plan_grasps_request(h.types(), h.header(frame, stamp), vertices=v, faces=f,
                                        max_grasps=max_grasps)
    return conv.plan_grasps_request(h.types(), h.header(frame, stamp), points=points,
                                    max_grasps=max_grasps)


def check_answer(resp, frame, stamp, max_grasps):
    assert resp.success, resp.message
    assert "ring" in resp.message and "grasp" in resp.message, resp.message  # the summary line
    for part in (resp.plan, resp.hand_poses, resp.finger_tips):
        assert part.header.frame_id == frame and h.stamp_of(part) == stamp, part.header
    n = len(resp.hand_poses.poses)
    assert 0 < n <= max_grasps, (n, resp.message)
    assert len(resp.plan.grasps) == n and len(resp.finger_tips.poses) == 2 * n
    xyz = lambda p: [p.x, p.y, p.z]  # noqa: E731
    for i, (g, p) in enumerate(zip(resp.plan.grasps, resp.hand_poses.poses)):
        assert np.allclose(xyz(g.hand_pose.position), xyz(p.position))
        tips = [xyz(q.position) for q in resp.finger_tips.poses[2 * i:2 * i + 2]]
        assert np.allclose([xyz(t) for t in g.finger_tips], tips)


def test_good_mesh_request(client, service):
    resp = client.call(service, request(stamp=(2001, 7)))
    check_answer(resp, "request_frame", (2001, 7), MAX_GRASPS)  # max_grasps 0: the parameter
    resp = client.call(service, request(stamp=(2002, 0), max_grasps=1))
    check_answer(resp, "request_frame", (2002, 0), 1)


def test_good_cloud_request(client, service):
    why = h.open3d_missing()
    if why:
        pytest.skip(f"the cloud path needs open3d: {why}")
    resp = client.call(service, request(stamp=(2003, 0), mesh=False, points=h.scan_points()),
                       timeout=2 * h.TIMEOUT)
    check_answer(resp, "request_frame", (2003, 0), MAX_GRASPS)


def test_request_with_neither_mesh_nor_cloud(client, service, node):
    from rope_caging_interfaces.srv import PlanGrasps

    req = PlanGrasps.Request()
    req.header = h.header("request_frame", (2004, 0))
    resp = client.call(service, req)
    assert not resp.success
    assert "neither a mesh" in resp.message, resp.message
    assert len(resp.hand_poses.poses) == 0 and len(resp.plan.grasps) == 0
    assert resp.hand_poses.header.frame_id == "request_frame"
    assert node.alive()


def test_request_with_both_mesh_and_cloud(client, service, node):
    from rope_caging.ros import conversions as conv

    req = request(stamp=(2005, 0))
    req.cloud = conv.points_to_cloud(h.types(), np.random.default_rng(0).random((100, 3)),
                                     h.header("request_frame", (2005, 0)))
    resp = client.call(service, req)
    assert not resp.success
    assert "both a mesh and a cloud" in resp.message, resp.message
    assert len(resp.hand_poses.poses) == 0
    assert node.alive()


def test_bad_mesh_request_is_answered_and_the_node_keeps_serving(client, service, node):
    req = request(stamp=(2006, 0))
    req.mesh.triangles[2].vertex_indices[0] = 100_000
    resp = client.call(service, req)
    assert not resp.success and "refers to vertex" in resp.message, resp.message
    resp = client.call(service, request(stamp=(2007, 0)))
    check_answer(resp, "request_frame", (2007, 0), MAX_GRASPS)
    assert node.alive()


def test_example_client_in_its_own_process(service, node):
    """examples/plan_client.py, as the README runs it, against the node's service."""
    out = h.run([sys.executable, str(h.REPO / "examples" / "plan_client.py"), "--shape", "bottle",
                 "--frame", "table", "--service", service.srv_name, "--json", "--timeout", "60"],
                timeout=h.TIMEOUT)
    best = json.loads(out.stdout[out.stdout.index("{"):])
    assert best["frame_id"] == "table"
    assert 0 < best["grasps"] <= MAX_GRASPS
    assert abs(np.linalg.norm(best["hand_orientation_xyzw"]) - 1.0) < 1e-6
    assert node.alive()
