"""``rope_caging_node``: the thin rclpy layer over :mod:`rope_caging.service.planning`.

Topics (relative names, remap them; all outputs in the input's frame and stamp):

====================  =========================================  ==================================
``cloud``        in   sensor_msgs/PointCloud2                    sensor-data QoS (best effort)
``mesh``         in   rope_caging_interfaces/StampedMesh         reliable, volatile, depth 1
``mesh_plain``   in   shape_msgs/Mesh (frame: ``mesh_frame_id``)  reliable, volatile, depth 1
``hand_poses``   out  geometry_msgs/PoseArray                    reliable, transient local, depth 1
``finger_tips``  out  geometry_msgs/PoseArray (2 per grasp)      reliable, transient local, depth 1
``ring_samples`` out  geometry_msgs/PoseArray                    reliable, transient local, depth 1
``plan``         out  rope_caging_interfaces/CagingPlan          reliable, transient local, depth 1
``markers``      out  visualization_msgs/MarkerArray             reliable, transient local, depth 1
``pre_grasp_poses`` out geometry_msgs/PoseArray (grasp order)    reliable, transient local, depth 1
``moveit_grasps`` out moveit_msgs/Grasp, one message per grasp   reliable, volatile, depth 1000
                      in grasp order (only with moveit_msgs)
``plan_grasps``  srv  rope_caging_interfaces/srv/PlanGrasps
====================  =========================================  ==================================

Topic inputs only enqueue (latest wins); a worker thread plans. The service plans in its own
callback group of a MultiThreadedExecutor, so neither blocks the other or the executor.
"""
from __future__ import annotations

import signal
import sys
from typing import Any

import rclpy
from geometry_msgs.msg import PoseArray
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.logging import get_logger
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)
from rope_caging_interfaces.msg import CagingPlan, StampedMesh
from rope_caging_interfaces.srv import PlanGrasps
from sensor_msgs.msg import PointCloud2
from shape_msgs.msg import Mesh
from visualization_msgs.msg import MarkerArray

from ..model.errors import ParameterError
from ..model.params import NODE_NAME, Params
from ..service import planning as logic
from .conversions import RclpyTypes

OUTPUT_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
MESH_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
STATS_PERIOD_S = 60.0
# one message per grasp: volatile (a late subscriber must not mix plans), deep enough for a plan
MOVEIT_QOS = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)


def _descriptor(info: logic.DescriptorInfo) -> ParameterDescriptor:
    d = ParameterDescriptor(name=info.name, description=info.description,
                            additional_constraints=info.additional_constraints,
                            read_only=info.read_only)
    if info.float_range is not None:
        d.floating_point_range = [FloatingPointRange(
            from_value=info.float_range[0], to_value=info.float_range[1], step=0.0)]
    if info.integer_range is not None:
        d.integer_range = [IntegerRange(
            from_value=info.integer_range[0], to_value=info.integer_range[1], step=1)]
    return d


class RopeCagingNode(Node):
    """Plans caging grasps for clouds / meshes on topics and for PlanGrasps service calls."""

    def __init__(self, planners: logic.Planners | None = None, warm_up: bool = True,
                 **kwargs: Any) -> None:
        """``warm_up``: plan the warm-up torus and bottle before subscribing and advertising the
        service, so that numba's kernels are loaded (from the install's cache; compiled if it
        has none) before any input can arrive."""
        super().__init__(NODE_NAME, **kwargs)
        self._names = [s.name for s in logic.node_specs()]
        for spec in logic.node_specs():
            try:
                self.declare_parameter(spec.name, spec.default,
                                       _descriptor(logic.descriptor_info(spec)))
            except Exception as exc:  # rclpy's range / type exceptions for bad overrides
                raise ParameterError(f"parameter '{spec.name}': {exc}") from None
        ok, reason = logic.check_parameters(self._values())
        if not ok:
            raise ParameterError(reason)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self._pubs = {
            "hand_poses": self.create_publisher(PoseArray, "hand_poses", OUTPUT_QOS),
            "finger_tips": self.create_publisher(PoseArray, "finger_tips", OUTPUT_QOS),
            "ring_samples": self.create_publisher(PoseArray, "ring_samples", OUTPUT_QOS),
            "plan": self.create_publisher(CagingPlan, "plan", OUTPUT_QOS),
            "markers": self.create_publisher(MarkerArray, "markers", OUTPUT_QOS),
            "pre_grasp_poses": self.create_publisher(PoseArray, "pre_grasp_poses", OUTPUT_QOS),
        }
        try:  # optional: moveit_msgs may not be installed
            from moveit_msgs.msg import Grasp as MoveItGrasp
        except ImportError:
            self.get_logger().info("moveit_msgs is not installed: the 'moveit_grasps' topic is off")
        else:
            self._pubs["moveit_grasps"] = self.create_publisher(MoveItGrasp, "moveit_grasps",
                                                                MOVEIT_QOS)
        self.core = logic.PlannerCore(
            RclpyTypes(), self.current_params, self._publish, self.get_logger(), planners,
            clock=lambda: self.get_clock().now().nanoseconds * 1e-9,
        )
        if warm_up:  # in this thread: no subscription or service exists until it is done
            self.core.warm_up()
        self.core.start()

        inputs = MutuallyExclusiveCallbackGroup()
        service = MutuallyExclusiveCallbackGroup()
        self.create_subscription(PointCloud2, "cloud", lambda m: self.core.submit("cloud", m),
                                 qos_profile_sensor_data, callback_group=inputs)
        self.create_subscription(StampedMesh, "mesh",
                                 lambda m: self.core.submit("stamped_mesh", m), MESH_QOS,
                                 callback_group=inputs)
        self.create_subscription(Mesh, "mesh_plain", lambda m: self.core.submit("mesh", m),
                                 MESH_QOS, callback_group=inputs)
        self.create_service(PlanGrasps, "plan_grasps", self._on_request, callback_group=service)
        self.create_timer(STATS_PERIOD_S, self._log_stats, callback_group=inputs)
        self.get_logger().info(
            f"ready: inputs {self._topic('cloud')}, {self._topic('mesh')}, "
            f"{self._topic('mesh_plain')}; service {self._topic('plan_grasps')}")

    def _topic(self, name: str) -> str:
        return self.resolve_topic_name(name)

    def _values(self) -> dict[str, Any]:
        return {n: self.get_parameter(n).value for n in self._names}

    def current_params(self) -> Params:
        return logic.params_from_values(self._values())

    def _on_set_parameters(self, parameters: list[Any]) -> SetParametersResult:
        ok, reason = logic.check_parameters({p.name: p.value for p in parameters}, self._values())
        if not ok:
            self.get_logger().warning(f"refused parameter change: {reason}")
        return SetParametersResult(successful=ok, reason=reason)

    def _on_request(self, request: Any, response: Any) -> Any:
        return self.core.handle_request(request)

    def _publish(self, msgs: dict[str, Any]) -> None:
        for key, msg in msgs.items():
            pub = self._pubs.get(key)
            if pub is None:  # moveit_grasps without moveit_msgs
                continue
            for m in (msg if isinstance(msg, list) else [msg]):
                pub.publish(m)

    def _log_stats(self) -> None:
        line = self.core.stats_line_if_changed()
        if line is not None:
            self.get_logger().info(line)

    def destroy_node(self) -> None:
        self.core.stop()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    rclpy.init(args=args)
    try:
        node = RopeCagingNode()
    except ParameterError as exc:
        get_logger(NODE_NAME).fatal(f"invalid parameters: {exc}")
        rclpy.try_shutdown()
        return 2
    executor = MultiThreadedExecutor()
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        # Ctrl-C under ros2 launch arrives twice (from the terminal and forwarded by launch): a
        # second KeyboardInterrupt must not cut the clean-up short (a traceback, exit code -2)
        _ignore_sigint()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _ignore_sigint() -> None:
    """Ignore SIGINT from now on; the second Ctrl-C may land while this very call runs (a
    KeyboardInterrupt raised inside it): then it is simply made again."""
    for _ in range(10):
        try:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            return
        except KeyboardInterrupt:
            continue


if __name__ == "__main__":
    sys.exit(main())
