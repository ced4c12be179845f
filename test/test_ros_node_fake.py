"""rope_caging.ros.node's wiring against a stand-in rclpy (no ROS here): every parameter declared
with its descriptor, start-up and on-set validation, topics, QoS, service, publishing from the
worker and main()'s exit codes. Message classes are the rosbags Jazzy ones. The real thing is
exercised by test/launch/test_rope_caging_launch.py on a Jazzy install."""
from __future__ import annotations

import importlib
import sys
import threading
import types as pytypes
from types import SimpleNamespace

import numpy as np
import pytest

from helpers import ListLogger
from test_ros_fixtures import make_plan, torus_mesh

from rope_caging.model.errors import ParameterError
from rope_caging.model.params import SPECS
from rope_caging.ros import conversions as C
from rope_caging.ros import interfaces as I
from rope_caging.service import planning as L

T = I.message_types()


class Kw:
    """Keyword-argument record (stands in for rcl_interfaces / QoS classes)."""

    def __init__(self, **kw):
        self.__dict__.update(kw)


OVERRIDES: dict = {}
RUN = SimpleNamespace(spin_raises=KeyboardInterrupt, inits=0, shutdowns=0)


class FakeNode:
    def __init__(self, name, **kwargs):
        self.name = name
        self.params, self.descriptors, self.on_set = {}, {}, []
        self.pubs, self.subs, self.services, self.timers = {}, {}, {}, []
        self.logger = ListLogger()
        self.destroyed = False

    def declare_parameter(self, name, value, descriptor):
        value = OVERRIDES.get(name, value)
        rng = getattr(descriptor, "floating_point_range", None)
        if rng and not rng[0].from_value <= value <= rng[0].to_value:
            raise RuntimeError(f"Parameter {name} out of range")  # what rclpy does
        self.params[name], self.descriptors[name] = value, descriptor

    def get_parameter(self, name):
        return SimpleNamespace(name=name, value=self.params[name])

    def add_on_set_parameters_callback(self, cb):
        self.on_set.append(cb)

    def set_parameters(self, values: dict):
        plist = [SimpleNamespace(name=k, value=v) for k, v in values.items()]
        for cb in self.on_set:
            res = cb(plist)
            if not res.successful:
                return res
        self.params.update(values)
        return res

    def create_publisher(self, cls, topic, qos):
        pub = SimpleNamespace(cls=cls, topic=topic, qos=qos, sent=[])
        pub.publish = pub.sent.append
        self.pubs[topic] = pub
        return pub

    def create_subscription(self, cls, topic, cb, qos, callback_group=None):
        self.subs[topic] = SimpleNamespace(cls=cls, cb=cb, qos=qos, group=callback_group)

    def create_service(self, cls, name, cb, callback_group=None):
        self.services[name] = SimpleNamespace(cls=cls, cb=cb, group=callback_group)

    def create_timer(self, period, cb, callback_group=None):
        self.timers.append((period, cb))

    def get_logger(self):
        return self.logger

    def get_clock(self):
        return SimpleNamespace(now=lambda: SimpleNamespace(nanoseconds=5_000_000_000))

    def resolve_topic_name(self, name):
        return "/" + name

    def destroy_node(self):
        self.destroyed = True


class FakeExecutor:
    def __init__(self, *a, **k):
        self.nodes = []

    def add_node(self, node):
        self.nodes.append(node)

    def spin(self):
        raise RUN.spin_raises()

    def shutdown(self):
        pass


def _module(name, **attrs):
    m = pytypes.ModuleType(name)
    m.__dict__.update(attrs)
    return m


@pytest.fixture
def node_module(monkeypatch):
    OVERRIDES.clear()
    RUN.inits = RUN.shutdowns = 0
    enum = SimpleNamespace(KEEP_LAST="keep_last", RELIABLE="reliable", BEST_EFFORT="best_effort",
                           TRANSIENT_LOCAL="transient_local", VOLATILE="volatile")
    msg = lambda *names: {n.rsplit("/", 1)[-1]: T[n] for n in names}  # noqa: E731
    srv = SimpleNamespace(Request=T[I.PLAN_GRASPS_REQUEST], Response=T[I.PLAN_GRASPS_RESPONSE])

    def init(args=None):
        RUN.inits += 1

    def try_shutdown():
        RUN.shutdowns += 1

    mods = {
        "rclpy": _module("rclpy", init=init, try_shutdown=try_shutdown),
        "rclpy.node": _module("rclpy.node", Node=FakeNode),
        "rclpy.qos": _module("rclpy.qos", QoSProfile=Kw, HistoryPolicy=enum,
                             ReliabilityPolicy=enum, DurabilityPolicy=enum,
                             qos_profile_sensor_data="SENSOR_DATA"),
        "rclpy.callback_groups": _module("rclpy.callback_groups",
                                         MutuallyExclusiveCallbackGroup=object),
        "rclpy.executors": _module("rclpy.executors", MultiThreadedExecutor=FakeExecutor,
                                   ExternalShutdownException=type("ESE", (Exception,), {})),
        "rclpy.logging": _module("rclpy.logging", get_logger=lambda n: ListLogger()),
        "rcl_interfaces": _module("rcl_interfaces"),
        "rcl_interfaces.msg": _module("rcl_interfaces.msg", FloatingPointRange=Kw,
                                      IntegerRange=Kw, ParameterDescriptor=Kw,
                                      SetParametersResult=Kw),
        "geometry_msgs": _module("geometry_msgs"),
        "geometry_msgs.msg": _module("geometry_msgs.msg", **msg(
            "geometry_msgs/msg/PoseArray", "geometry_msgs/msg/Pose", "geometry_msgs/msg/Point",
            "geometry_msgs/msg/Quaternion", "geometry_msgs/msg/Vector3")),
        "sensor_msgs": _module("sensor_msgs"),
        "sensor_msgs.msg": _module("sensor_msgs.msg", **msg(
            "sensor_msgs/msg/PointCloud2", "sensor_msgs/msg/PointField",
            "sensor_msgs/msg/CompressedImage")),
        "shape_msgs": _module("shape_msgs"),
        "shape_msgs.msg": _module("shape_msgs.msg", **msg("shape_msgs/msg/Mesh",
                                                          "shape_msgs/msg/MeshTriangle")),
        "std_msgs": _module("std_msgs"),
        "std_msgs.msg": _module("std_msgs.msg", **msg("std_msgs/msg/Header",
                                                      "std_msgs/msg/ColorRGBA")),
        "builtin_interfaces": _module("builtin_interfaces"),
        "builtin_interfaces.msg": _module("builtin_interfaces.msg", **msg(
            "builtin_interfaces/msg/Time", "builtin_interfaces/msg/Duration")),
        "visualization_msgs": _module("visualization_msgs"),
        "visualization_msgs.msg": _module("visualization_msgs.msg", **msg(
            "visualization_msgs/msg/MarkerArray", "visualization_msgs/msg/Marker",
            "visualization_msgs/msg/MeshFile")),
        "rope_caging_interfaces": _module("rope_caging_interfaces"),
        "rope_caging_interfaces.msg": _module("rope_caging_interfaces.msg", **msg(
            I.RING, I.GRASP, I.CAGING_PLAN, I.STAMPED_MESH)),
        "rope_caging_interfaces.srv": _module("rope_caging_interfaces.srv", PlanGrasps=srv),
    }
    for k, v in mods.items():
        monkeypatch.setitem(sys.modules, k, v)
    monkeypatch.delitem(sys.modules, "rope_caging.ros.node", raising=False)
    mod = importlib.import_module("rope_caging.ros.node")
    yield mod
    sys.modules.pop("rope_caging.ros.node", None)


def fake_planners(calls=None):
    def mesh(vertices, faces, params=None, up=None):
        if calls is not None:
            calls.append(len(vertices))
        return make_plan()
    return L.Planners(mesh, lambda points, params: [make_plan()])


def test_declares_every_parameter_with_descriptors(node_module):
    node = node_module.RopeCagingNode(planners=fake_planners())
    try:
        assert node.name == "rope_caging_node"
        assert set(node.params) == {s.name for s in SPECS}
        for s in SPECS:
            d = node.descriptors[s.name]
            assert d.description == s.description and d.read_only is False
            assert node.params[s.name] == s.default
        r = node.descriptors["tau_g"].floating_point_range[0]
        assert (r.from_value, r.to_value, r.step) == (0.0, 10.0, 0.0)
        r = node.descriptors["num_isovalues"].integer_range[0]
        assert (r.from_value, r.to_value, r.step) == (1, 1000, 1)
        assert "one of" in node.descriptors["mesh_units"].additional_constraints
    finally:
        node.destroy_node()


def test_topics_qos_and_service(node_module):
    node = node_module.RopeCagingNode(planners=fake_planners())
    try:
        assert set(node.subs) == {"cloud", "mesh", "mesh_plain"}
        assert node.subs["cloud"].qos == "SENSOR_DATA"
        assert node.subs["cloud"].cls is T[C.POINT_CLOUD2]
        assert node.subs["mesh"].cls is T[I.STAMPED_MESH] and node.subs["mesh_plain"].cls is T[C.MESH]
        assert node.subs["mesh"].qos.reliability == "reliable"
        assert set(node.pubs) == set(L.OUTPUT_TOPICS) - {"moveit_grasps"}  # no moveit_msgs here
        assert sum("moveit_grasps' topic is off" in m for _, m in node.logger.records) == 1
        for pub in node.pubs.values():
            assert (pub.qos.reliability, pub.qos.durability, pub.qos.depth) == (
                "reliable", "transient_local", 1)
        assert node.services["plan_grasps"].group is not node.subs["cloud"].group
        assert any(p == node_module.STATS_PERIOD_S for p, _ in node.timers)
    finally:
        node.destroy_node()
    assert node.destroyed


def test_warm_up_at_start(node_module, monkeypatch):
    calls, seen = [], []
    made = FakeNode.__init__

    def init(self, *args, **kwargs):
        made(self, *args, **kwargs)
        seen.append(self)

    monkeypatch.setattr(FakeNode, "__init__", init)

    def mesh(vertices, faces, params=None, up=None):  # what exists while the warm-up plans
        calls.append(len(vertices))
        node = seen[0]
        seen.append((dict(node.subs), dict(node.services), threading.current_thread()))
        return make_plan()

    node = node_module.RopeCagingNode(planners=L.Planners(mesh, lambda p, q: [make_plan()]))
    try:
        assert node.core.worker.wait_idle(5)
        assert calls == [288, 674]  # the warm-up torus and bottle, planned once
        # in the constructor's thread, before any subscription or service existed: no input
        # can wait on the kernels
        assert seen[1:] == [({}, {}, threading.current_thread())] * 2
        assert set(node.subs) == {"cloud", "mesh", "mesh_plain"} and "plan_grasps" in node.services
        warm = [m for lv, m in node.logger.records if lv == "info" and "warm-up plan" in m]
        assert len(warm) == 1 and "numba kernels:" in warm[0]
    finally:
        node.destroy_node()
    calls.clear()
    node = node_module.RopeCagingNode(planners=fake_planners(calls), warm_up=False)
    node.core.worker.wait_idle(5)
    node.destroy_node()
    assert calls == []


def test_topic_input_is_planned_off_the_callback_and_published(node_module):
    calls = []
    node = node_module.RopeCagingNode(planners=fake_planners(calls), warm_up=False)
    try:
        msg = C.make_stamped_mesh(T, C.make_header(T, "table", (8, 9)), *torus_mesh(nu=6, nv=3))
        node.subs["mesh"].cb(msg)
        assert node.core.worker.wait_idle(5)
        assert calls == [18]
        for topic in set(L.OUTPUT_TOPICS) - {"moveit_grasps"}:
            sent = node.pubs[topic].sent
            assert len(sent) == 1, topic
            assert isinstance(sent[0], node.pubs[topic].cls)
        hp = node.pubs["hand_poses"].sent[0]
        assert hp.header.frame_id == "table" and (hp.header.stamp.sec, hp.header.stamp.nanosec) == (8, 9)
        node.subs["mesh_plain"].cb(C.arrays_to_mesh(T, *torus_mesh(nu=6, nv=3)))
        assert node.core.worker.wait_idle(5)
        plan = node.pubs["plan"].sent[-1]
        assert plan.header.frame_id == "world" and plan.header.stamp.sec == 5  # node clock
        bad = C.points_to_cloud(T, np.full((3, 3), np.nan), C.make_header(T, "cam"))
        node.subs["cloud"].cb(bad)  # logged, not fatal
        assert node.core.worker.wait_idle(5)
        assert any("no finite point" in m for lv, m in node.logger.records if lv == "warning")
        node._log_stats()
        assert sum("planned 2, failed 1" in m for _, m in node.logger.records) == 1
        node._log_stats()  # nothing new: no repeated line
        assert sum("planned 2, failed 1" in m for _, m in node.logger.records) == 1
    finally:
        node.destroy_node()


def test_service_callback(node_module):
    node = node_module.RopeCagingNode(planners=fake_planners())
    try:
        cb = node.services["plan_grasps"].cb
        v, f = torus_mesh(nu=6, nv=3)
        req = C.plan_grasps_request(T, C.make_header(T, "o"), vertices=v, faces=f)
        resp = cb(req, T[I.PLAN_GRASPS_RESPONSE])
        assert resp.success and len(resp.finger_tips.poses) == 2 * len(resp.hand_poses.poses)
        empty = C.plan_grasps_request(T, C.make_header(T, "o"), points=np.zeros((0, 3)))
        resp = cb(empty, None)
        assert not resp.success and "neither" in resp.message
    finally:
        node.destroy_node()


def test_parameter_changes_are_validated(node_module):
    node = node_module.RopeCagingNode(planners=fake_planners())
    try:
        res = node.set_parameters({"tau_g": -1.0})
        assert res.successful is False and "tau_g" in res.reason
        res = node.set_parameters({"min_object_size": 50.0})
        assert res.successful is False and "max_object_size" in res.reason
        assert node.params["min_object_size"] == SPECS[[s.name for s in SPECS].index(
            "min_object_size")].default
        res = node.set_parameters({"samples_per_ring": 4, "use_sim_time": True})
        assert res.successful and node.current_params()["samples_per_ring"] == 4
        assert any("refused" in m for lv, m in node.logger.records if lv == "warning")
    finally:
        node.destroy_node()


def test_start_up_validation(node_module):
    OVERRIDES.update({"min_object_size": 20.0, "max_object_size": 5.0})
    with pytest.raises(ParameterError, match="min_object_size"):
        node_module.RopeCagingNode(planners=fake_planners())
    OVERRIDES.clear()
    OVERRIDES["tau_g"] = 99.0
    with pytest.raises(ParameterError, match="tau_g.*out of range"):
        node_module.RopeCagingNode(planners=fake_planners())


def test_main_exit_codes(node_module):
    assert node_module.main([]) == 0  # Ctrl-C while spinning
    assert RUN.inits == 1 and RUN.shutdowns == 1
    OVERRIDES["mesh_units"] = "furlong"
    assert node_module.main([]) == 2


def test_moveit_grasps_are_published_one_per_grasp_when_moveit_msgs_is_there(node_module, monkeypatch):
    monkeypatch.setitem(sys.modules, "moveit_msgs", _module("moveit_msgs"))
    monkeypatch.setitem(sys.modules, "moveit_msgs.msg", _module("moveit_msgs.msg", **{
        n.rsplit("/", 1)[-1]: T[n] for n in (C.MOVEIT_GRASP, C.MOVEIT_GRIPPER_TRANSLATION)}))
    monkeypatch.setitem(sys.modules, "trajectory_msgs", _module("trajectory_msgs"))
    monkeypatch.setitem(sys.modules, "trajectory_msgs.msg", _module("trajectory_msgs.msg", **{
        n.rsplit("/", 1)[-1]: T[n] for n in (C.JOINT_TRAJECTORY, C.JOINT_TRAJECTORY_POINT)}))
    geo = sys.modules["geometry_msgs.msg"]
    monkeypatch.setattr(geo, "PoseStamped", T[C.POSE_STAMPED], raising=False)
    monkeypatch.setattr(geo, "Vector3Stamped", T[C.VECTOR3_STAMPED], raising=False)
    node = node_module.RopeCagingNode(planners=fake_planners(), warm_up=False)
    try:
        pub = node.pubs["moveit_grasps"]
        assert pub.cls is T[C.MOVEIT_GRASP]
        assert (pub.qos.reliability, pub.qos.durability, pub.qos.depth) == ("reliable", "volatile", 1000)
        node.subs["mesh"].cb(C.make_stamped_mesh(T, C.make_header(T, "table", (8, 9)),
                                                 *torus_mesh(nu=6, nv=3)))
        assert node.core.worker.wait_idle(5)
        n = len(node.pubs["hand_poses"].sent[0].poses)
        assert n > 0 and [m.id for m in pub.sent] == [f"grasp_{k}" for k in range(n)]
        assert all(m.grasp_pose.header.frame_id == "table" for m in pub.sent)
        assert len(node.pubs["pre_grasp_poses"].sent[0].poses) == n
    finally:
        node.destroy_node()
