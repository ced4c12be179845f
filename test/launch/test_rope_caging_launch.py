"""Launch test on a real ROS 2 Jazzy install: start rope_caging_node through
launch/rope_caging.launch.py, replay a rosbag2 written here with rosbags (read back with rosbags,
deserialised and published with rclpy at the recorded pace), check the published PoseArrays, then
call the PlanGrasps service with good and bad requests and try a refused parameter change.

Needs rclpy, launch_testing and the built workspace (rope_caging and rope_caging_interfaces
sourced). Run with ``colcon test --packages-select rope_caging`` or
``python3 -m pytest test/launch/test_rope_caging_launch.py`` (launch_testing's pytest plugin);
without ROS it is skipped with the reason (a failure when ROPE_CAGING_REQUIRE_ROS=1).
"""
from __future__ import annotations

import tempfile
import time
import unittest
from pathlib import Path

import pytest

import ros_harness  # test/ros_real, on the pytest pythonpath (setup.cfg)

# without ROS: skipped with the reason, or a failure when ROPE_CAGING_REQUIRE_ROS=1 (.ci/ros-tests)
ros_harness.skip_without_ros()
rclpy = ros_harness.require("rclpy")
launch_testing = ros_harness.require("launch_testing")

import launch  # noqa: E402
import launch_testing.actions  # noqa: E402
import launch_testing.asserts  # noqa: E402
from geometry_msgs.msg import PoseArray  # noqa: E402
from launch.actions import IncludeLaunchDescription  # noqa: E402
from launch.launch_description_sources import PythonLaunchDescriptionSource  # noqa: E402
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from rope_caging_interfaces.msg import CagingPlan, StampedMesh  # noqa: E402
from rope_caging_interfaces.srv import PlanGrasps  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

import bag_replay  # noqa: E402

from rope_caging.ros import conversions as conv  # noqa: E402

NS = "rc_test"
LAUNCH_FILE = Path(__file__).resolve().parents[2] / "launch" / "rope_caging.launch.py"
MESH_TOPIC = f"/{NS}/object_mesh"
TIMEOUT = 120.0  # planning takes about a second; leave room for slow CI machines
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
MSG_CLASSES = {bag_replay.STAMPED_MESH: StampedMesh}


def _params_file() -> str:
    """A parameter file for the test (so the test does not depend on config/params.yaml)."""
    d = Path(tempfile.mkdtemp(prefix="rope_caging_launch_"))
    path = d / "params.yaml"
    path.write_text("/**:\n  ros__parameters:\n    mesh_frame_id: object\n"
                    "    publish_markers: true\n")
    return str(path)


@pytest.mark.launch_test
def generate_test_description():
    include = IncludeLaunchDescription(
        PythonLaunchDescriptionSource(str(LAUNCH_FILE)),
        launch_arguments={"params_file": _params_file(), "namespace": NS,
                          "mesh_topic": "object_mesh"}.items())
    return launch.LaunchDescription([include, launch_testing.actions.ReadyToTest()]), {}


def _stamp(h) -> tuple[int, int]:
    return int(h.stamp.sec), int(h.stamp.nanosec)


class TestRopeCagingNode(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        rclpy.init()
        cls.node = rclpy.create_node("rope_caging_launch_test")

    @classmethod
    def tearDownClass(cls):
        cls.node.destroy_node()
        rclpy.shutdown()

    def spin_until(self, cond, timeout=TIMEOUT) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if cond():
                return True
            rclpy.spin_once(self.node, timeout_sec=0.1)
        return cond()

    def call(self, client, request):
        future = client.call_async(request)
        self.assertTrue(self.spin_until(future.done), "service call timed out")
        return future.result()

    def test_1_replayed_bag_gives_pose_arrays_in_the_input_frame(self):
        got: dict[str, list] = {"hand_poses": [], "finger_tips": [], "ring_samples": [],
                                "plan": [], "markers": []}
        types = {"hand_poses": PoseArray, "finger_tips": PoseArray, "ring_samples": PoseArray,
                 "plan": CagingPlan, "markers": MarkerArray}
        subs = [self.node.create_subscription(types[k], f"/{NS}/{k}",
                                              lambda m, k=k: got[k].append(m), LATCHED)
                for k in got]
        pub = self.node.create_publisher(StampedMesh, MESH_TOPIC, RELIABLE)
        self.assertTrue(self.spin_until(lambda: pub.get_subscription_count() > 0, 30.0),
                        "rope_caging_node did not subscribe to the mesh topic")

        bag = bag_replay.write_bag(Path(tempfile.mkdtemp()) / "inputs",
                                   bag_replay.scenario(MESH_TOPIC))

        def publish(topic, msgtype, raw):
            # CDR written by rosbags' Jazzy typestore, read by rclpy unchanged
            msg = deserialize_message(raw, MSG_CLASSES[msgtype])
            self.assertEqual(topic, MESH_TOPIC)
            pub.publish(msg)
            rclpy.spin_once(self.node, timeout_sec=0.0)

        self.assertEqual(bag_replay.replay(bag, publish), 3)
        last = bag_replay.GOOD_STAMPS[-1]
        ok = self.spin_until(lambda: any(_stamp(m.header) == last for m in got["hand_poses"])
                             and any(_stamp(m.header) == last for m in got["finger_tips"]))
        self.assertTrue(ok, f"no hand poses for the last input; got {len(got['hand_poses'])} arrays")
        self.assertFalse(any(_stamp(m.header) == bag_replay.BAD_STAMP for m in got["plan"]),
                         "the broken mesh must not produce a plan")
        hands = [m for m in got["hand_poses"] if _stamp(m.header) == last][-1]
        tips = [m for m in got["finger_tips"] if _stamp(m.header) == last][-1]
        self.assertEqual(hands.header.frame_id, "object")
        self.assertGreater(len(hands.poses), 0, "the bottle must have a caging grasp")
        self.assertEqual(len(tips.poses), 2 * len(hands.poses))
        for p in hands.poses:
            q = p.orientation
            self.assertAlmostEqual(q.x ** 2 + q.y ** 2 + q.z ** 2 + q.w ** 2, 1.0, places=6)
        self.assertTrue(self.spin_until(lambda: any(_stamp(m.header) == last for m in got["plan"])))
        plan = [m for m in got["plan"] if _stamp(m.header) == last][-1]
        self.assertEqual(len(plan.grasps), len(hands.poses))
        self.assertGreater(len(plan.rings), 0)
        self.assertTrue(self.spin_until(lambda: len(got["markers"]) > 0))
        self.assertEqual(got["markers"][-1].markers[0].action, 3)  # DELETEALL first
        for s in subs:
            self.node.destroy_subscription(s)

    def test_2_service_good_and_bad_requests(self):
        client = self.node.create_client(PlanGrasps, f"/{NS}/plan_grasps")
        self.assertTrue(client.wait_for_service(timeout_sec=30.0))
        types = conv.RclpyTypes()
        v, f = bag_replay.object_mesh()
        header = conv.make_header(types, "object", (42, 0))

        good = conv.plan_grasps_request(types, header, vertices=v, faces=f, max_grasps=3)
        resp = self.call(client, good)
        self.assertTrue(resp.success, resp.message)
        self.assertLessEqual(len(resp.hand_poses.poses), 3)
        self.assertEqual(len(resp.plan.grasps), len(resp.hand_poses.poses))
        self.assertEqual(len(resp.finger_tips.poses), 2 * len(resp.hand_poses.poses))
        self.assertEqual(resp.hand_poses.header.frame_id, "object")
        self.assertEqual(_stamp(resp.plan.header), (42, 0))

        bad = conv.plan_grasps_request(types, header, vertices=v, faces=f)
        bad.mesh.triangles[3].vertex_indices[1] = len(v) + 100
        resp = self.call(client, bad)
        self.assertFalse(resp.success)
        self.assertIn("refers to vertex", resp.message)
        self.assertEqual(len(resp.hand_poses.poses), 0)

        empty = PlanGrasps.Request()
        resp = self.call(client, empty)
        self.assertFalse(resp.success)
        self.assertIn("neither a mesh", resp.message)

        resp = self.call(client, good)  # the node is still there and still plans
        self.assertTrue(resp.success, resp.message)

    def test_3_out_of_range_parameter_is_refused(self):
        client = self.node.create_client(SetParameters, f"/{NS}/rope_caging_node/set_parameters")
        self.assertTrue(client.wait_for_service(timeout_sec=30.0))
        req = SetParameters.Request()
        req.parameters = [Parameter(name="marker_line_width", value=ParameterValue(
            type=ParameterType.PARAMETER_DOUBLE, double_value=-1.0))]
        result = self.call(client, req).results[0]
        self.assertFalse(result.successful)
        self.assertIn("marker_line_width", result.reason)  # rclpy's range check
        req.parameters = [Parameter(name="min_object_size", value=ParameterValue(
            type=ParameterType.PARAMETER_DOUBLE, double_value=100.0))]
        result = self.call(client, req).results[0]
        self.assertFalse(result.successful)  # our cross check: above max_object_size
        self.assertIn("max_object_size", result.reason)


@launch_testing.post_shutdown_test()
class TestShutdown(unittest.TestCase):
    def test_exit_code(self, proc_info):
        launch_testing.asserts.assertExitCodes(proc_info, allowable_exit_codes=[0, -2, -15])
