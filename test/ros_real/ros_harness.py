"""What the real-ROS tests share: starting rope_caging_node (and other ROS 2 command-line tools)
as a user would, in their own process groups, an rclpy client in its own context, and the
objects the tests send.

Nothing here imports rclpy at module level: :func:`skip_without_ros` decides first, so that a
run without ROS skips these tests with the reason instead of failing to import them.
"""
from __future__ import annotations

import importlib
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Sequence

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
REASON = ("needs a ROS 2 Jazzy environment with rope_caging and rope_caging_interfaces built and "
          "sourced (colcon build --base-paths src/rope_caging src/rope_caging/msg_defs; "
          "source install/setup.bash): see README, 'Tests on real ROS 2'")
START_TIMEOUT = 600.0
"""Seconds for a node to start and finish its warm-up plan (a few seconds: the build compiled the
installed copy's numba kernels; room for compiling them, 20-60 s, should that cache not fit)."""
TIMEOUT = 120.0
"""Seconds to wait for one answer or output (planning takes well under a second)."""


def _own_domain() -> None:
    """Under pytest-xdist, each worker's processes in a DDS domain of their own (ROS_DOMAIN_ID
    plus the worker's number): the nodes of two workers share their names and topics, and must
    not see each other."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    if re.fullmatch(r"gw\d+", worker):
        base = int(os.environ.get("ROS_DOMAIN_ID", "0"))
        os.environ["ROS_DOMAIN_ID"] = str(base + int(worker[2:]))


_own_domain()


def _missing_ros() -> str | None:
    """Why the real-ROS tests cannot run here, or None."""
    for mod in ("rclpy", "rope_caging_interfaces.msg", "rope_caging_interfaces.srv"):
        try:
            importlib.import_module(mod)
        except Exception as exc:  # noqa: BLE001 - ImportError, or a broken extension module
            return f"{mod} is not importable ({type(exc).__name__}: {exc})"
    if shutil.which("ros2") is None:
        return "the ros2 command is not on PATH"
    try:
        from ament_index_python.packages import get_package_prefix

        get_package_prefix("rope_caging")
    except Exception:  # noqa: BLE001 - PackageNotFoundError, or ament_index missing
        return "the rope_caging package is not in the ament index (AMENT_PREFIX_PATH)"
    return None


def skip_without_ros() -> None:
    """Skip the calling test module (at import) unless real ROS 2 and our packages are there."""
    why = _missing_ros()
    if why is not None:
        _give_up(why)


def require(module: str) -> Any:
    """``module`` imported (e.g. ``launch_testing``), or the calling test module skipped as by
    :func:`skip_without_ros`."""
    try:
        return importlib.import_module(module)
    except Exception as exc:  # noqa: BLE001 - ImportError, or a broken extension module
        _give_up(f"{module} is not importable ({type(exc).__name__}: {exc})")


def _give_up(why: str) -> None:
    if os.environ.get("ROPE_CAGING_REQUIRE_ROS"):  # CI's real-ROS run: testing nothing is a failure
        pytest.fail(f"ROPE_CAGING_REQUIRE_ROS is set but {why}", pytrace=False)
    pytest.skip(f"{REASON}; here {why}", allow_module_level=True)


def open3d_missing() -> str | None:
    """Why clouds cannot be made or planned here (open3d), or None."""
    try:
        import open3d  # noqa: F401
    except Exception as exc:  # noqa: BLE001 - ImportError or a missing system library
        return f"open3d is not importable ({type(exc).__name__}: {exc})"
    return None


# --- processes -----------------------------------------------------------------------------------

def quiet_env(extra: dict[str, str] | None = None) -> dict[str, str]:
    """The current environment, with unbuffered, uncoloured ROS and Python output."""
    env = dict(os.environ)
    env.update(PYTHONUNBUFFERED="1", RCUTILS_COLORIZED_OUTPUT="0",
               RCUTILS_LOGGING_BUFFERED_STREAM="0")
    env.update(extra or {})
    return env


def _die_with_parent() -> None:
    """In the child before exec: SIGTERM it when the test process dies (even by SIGKILL), so that
    no node outlives an interrupted test run (Linux prctl PR_SET_PDEATHSIG)."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM, 0, 0, 0)
    except Exception:  # noqa: BLE001 - not Linux: the fixtures still stop what they started
        pass


class Proc:
    """A command in its own process group, stdout and stderr in a log file; ``stop()`` ends the
    whole group (``ros2 launch`` and the node it started, ``ros2 bag`` and its player)."""

    def __init__(self, cmd: Sequence[str], log: Path, env: dict[str, str] | None = None,
                 cwd: Path | None = None) -> None:
        self.cmd = [str(c) for c in cmd]
        self.log_path = Path(log)
        self._fh = self.log_path.open("wb")
        self.popen = subprocess.Popen(self.cmd, stdout=self._fh, stderr=subprocess.STDOUT,
                                      stdin=subprocess.DEVNULL, env=quiet_env(env), cwd=cwd,
                                      start_new_session=True, preexec_fn=_die_with_parent)

    @property
    def pid(self) -> int:
        return self.popen.pid

    def alive(self) -> bool:
        return self.popen.poll() is None

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def tail(self, n: int = 40) -> str:
        return "\n".join(self.log().splitlines()[-n:])

    def wait_log(self, pattern: str, timeout: float = TIMEOUT, count: int = 1) -> list[str]:
        """Wait until ``pattern`` (a regex) matches ``count`` lines of the log; the lines.
        Fails with the log's tail if the process ends or time runs out first."""
        rx = re.compile(pattern)
        end = time.monotonic() + timeout
        while True:
            lines = [ln for ln in self.log().splitlines() if rx.search(ln)]
            if len(lines) >= count:
                return lines
            if not self.alive():
                pytest.fail(f"{self.cmd[:3]} exited with {self.popen.returncode} before logging "
                            f"/{pattern}/:\n{self.tail()}")
            if time.monotonic() > end:
                pytest.fail(f"no /{pattern}/ (x{count}) within {timeout} s in the log of "
                            f"{self.cmd[:3]}:\n{self.tail()}")
            time.sleep(0.1)

    def signal(self, sig: int) -> None:
        try:
            os.killpg(self.popen.pid, sig)  # our own group: the command and its children
        except ProcessLookupError:
            pass

    def stop(self, timeout: float = 15.0) -> int | None:
        """SIGINT (what Ctrl-C sends), then SIGTERM, then SIGKILL to the group; the exit code."""
        for sig, wait in ((signal.SIGINT, timeout), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
            if self.popen.poll() is not None:
                break
            self.signal(sig)
            try:
                self.popen.wait(wait)
            except subprocess.TimeoutExpired:
                continue
        # children left behind in the group (a launched node whose parent exited first)
        self.signal(signal.SIGKILL)
        self._fh.close()
        return self.popen.returncode


def run(cmd: Sequence[str], timeout: float = TIMEOUT, env: dict[str, str] | None = None,
        check: bool = True) -> subprocess.CompletedProcess:
    """Run a command to its end (its own process group, killed on time-out); output as text."""
    p = subprocess.Popen([str(c) for c in cmd], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         stdin=subprocess.DEVNULL, env=quiet_env(env), start_new_session=True,
                         preexec_fn=_die_with_parent, text=True)
    try:
        out, _ = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        out, _ = p.communicate()
        pytest.fail(f"{' '.join(map(str, cmd))} did not finish within {timeout} s:\n{out}")
    res = subprocess.CompletedProcess(p.args, p.returncode, out, "")
    if check and p.returncode != 0:
        pytest.fail(f"{' '.join(map(str, cmd))} exited with {p.returncode}:\n{out}")
    return res


def rope_caging_cli() -> list[str]:
    """The ``rope-caging`` command as the user has it (console script), else ``python -m``."""
    exe = shutil.which("rope-caging")
    return [exe] if exe else [sys.executable, "-m", "rope_caging.cli"]


def params_file(directory: Path, values: dict[str, Any]) -> Path:
    """A ROS 2 parameter file for every node (``/**``) with ``values``."""
    import yaml

    path = Path(directory) / "params.yaml"
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": values}}))
    return path


class Node:
    """rope_caging_node started as a user starts it, stopped (SIGINT) at the end."""

    def __init__(self, how: str, namespace: str, params: dict[str, Any], workdir: Path,
                 remaps: dict[str, str] | None = None, env: dict[str, str] | None = None) -> None:
        self.namespace = "/" + namespace.strip("/")
        self.name = "rope_caging_node"
        self.params_path = params_file(workdir, params)
        remaps = remaps or {}
        if how == "launch":
            cmd = ["ros2", "launch", "rope_caging", "rope_caging.launch.py",
                   f"namespace:={namespace.strip('/')}", f"params_file:={self.params_path}"]
            cmd += [f"{k}:={v}" for k, v in remaps.items()]  # launch arguments: cloud_topic, ...
        elif how == "run":
            cmd = ["ros2", "run", "rope_caging", "rope_caging_node", "--ros-args",
                   "--params-file", str(self.params_path), "-r", f"__ns:={self.namespace}"]
            for k, v in remaps.items():
                cmd += ["-r", f"{k}:={v}"]
        else:
            raise ValueError(how)
        self.proc = Proc(cmd, Path(workdir) / f"node_{how}.log", env=env)

    @property
    def full_name(self) -> str:
        return f"{self.namespace}/{self.name}"

    def wait_ready(self, timeout: float = START_TIMEOUT) -> "Node":
        """Wait until the node is ready: its warm-up plan done (the kernels loaded), then its
        subscriptions and service made ('ready: inputs ...')."""
        self.proc.wait_log(r"ready: inputs", timeout)
        return self

    def alive(self) -> bool:
        return self.proc.alive()

    def stop(self) -> int | None:
        return self.proc.stop()

    def stop_cleanly(self) -> None:
        """Stop (SIGINT to the process group, as Ctrl-C in a terminal) and check that the node
        shut down without a traceback and with exit code 0."""
        rc = self.proc.stop()
        text = self.proc.log()
        assert "Traceback" not in text, f"traceback at shutdown:\n{self.proc.tail(60)}"
        assert rc == 0, f"exit code {rc} after SIGINT:\n{self.proc.tail()}"


def serve(node: Node) -> Iterator[Node]:
    """For a fixture: ``yield from serve(Node(...))`` -- ready node in, clean shutdown checked
    after the tests (a start-up failure stops the node and fails the fixture)."""
    try:
        node.wait_ready()
    except BaseException:
        node.stop()
        raise
    yield node
    node.stop_cleanly()


# --- the client: an rclpy node in a private context, spun in a thread ----------------------------

def latched_qos(depth: int = 50) -> Any:
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def reliable_qos(depth: int = 10) -> Any:
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)


class Client:
    """Subscriptions, publishers and service clients of one rclpy node in its own Context (so
    that it does not touch the default context other tests init and shut down)."""

    def __init__(self, name: str) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except Exception:  # noqa: BLE001 - shutdown while spinning
            pass

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()
        self._thread.join(5.0)

    # graph
    def topics_of(self, node: Node, kind: str = "publishers") -> dict[str, list[str]]:
        ns, name = node.namespace, node.name
        get = {"publishers": self.node.get_publisher_names_and_types_by_node,
               "subscriptions": self.node.get_subscriber_names_and_types_by_node,
               "services": self.node.get_service_names_and_types_by_node}[kind]
        try:
            return {t: list(types) for t, types in get(name, ns)}
        except Exception:  # noqa: BLE001 - NodeNameNonExistentError until discovered
            return {}

    def find(self, node: Node, kind: str, msgtype: str, suffix: str | None = None,
             timeout: float = 30.0) -> str:
        """The name of the node's topic / service of type ``msgtype`` (ending in ``/suffix``),
        as the graph shows it: the tests follow the node's naming and remapping, not ours."""
        got: list[str] = []

        def look() -> bool:
            got[:] = [t for t, types in self.topics_of(node, kind).items()
                      if msgtype in types and (suffix is None or t.endswith("/" + suffix))]
            return len(got) == 1

        if not wait_until(look, timeout):
            pytest.fail(f"{node.full_name} has no single {kind[:-1]} of {msgtype}"
                        f"{' ending in ' + suffix if suffix else ''}: {got or self.topics_of(node, kind)}")
        return got[0]

    # topics
    def collect(self, msg_cls: Any, topic: str, qos: Any = None) -> list:
        """Messages arriving on ``topic`` are appended to the returned list."""
        got: list = []
        self.node.create_subscription(msg_cls, topic, got.append,
                                      qos if qos is not None else latched_qos())
        return got

    def publisher(self, msg_cls: Any, topic: str, qos: Any = None,
                  subscribers: int = 1, timeout: float = 30.0) -> Any:
        """A publisher on ``topic``, once ``subscribers`` subscriptions matched it."""
        pub = self.node.create_publisher(msg_cls, topic, qos if qos is not None else reliable_qos())
        if not wait_until(lambda: pub.get_subscription_count() >= subscribers, timeout):
            pytest.fail(f"nobody subscribed to {topic} within {timeout} s")
        return pub

    # services
    def service_client(self, srv_cls: Any, name: str, timeout: float = 30.0) -> Any:
        cli = self.node.create_client(srv_cls, name)
        if not cli.wait_for_service(timeout_sec=timeout):
            pytest.fail(f"service {name} not available within {timeout} s")
        return cli

    def call(self, cli: Any, request: Any, timeout: float = TIMEOUT) -> Any:
        future = cli.call_async(request)
        if not wait_until(future.done, timeout):
            pytest.fail(f"no answer from {cli.srv_name} within {timeout} s")
        return future.result()


@pytest.fixture(scope="module")
def client() -> Iterator[Client]:
    """An rclpy client node for one test module (import this fixture into the module: no
    conftest.py here, whose module name would shadow test/conftest.py for the base suite)."""
    c = Client("rope_caging_real_test")
    yield c
    c.close()


def wait_until(cond: Callable[[], bool], timeout: float = TIMEOUT, step: float = 0.05) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(step)
    return bool(cond())


# --- messages ------------------------------------------------------------------------------------

def stamp_of(msg: Any) -> tuple[int, int]:
    """Header stamp; a MarkerArray's is its last marker's and a moveit_msgs/Grasp's its grasp
    pose's (neither has a header of its own)."""
    if hasattr(msg, "markers"):
        h = msg.markers[-1].header
    elif hasattr(msg, "grasp_pose"):
        h = msg.grasp_pose.header
    else:
        h = msg.header
    return int(h.stamp.sec), int(h.stamp.nanosec)


def with_stamp(msgs: Iterable[Any], stamp: tuple[int, int]) -> list[Any]:
    return [m for m in msgs if stamp_of(m) == stamp]


_OBJECT: dict[Any, tuple[np.ndarray, np.ndarray]] = {}


def bottle(faces_hint: int = 800) -> tuple[np.ndarray, np.ndarray]:
    """The project's bottle, small: a neck the default gripper cages (about 850 faces)."""
    if faces_hint not in _OBJECT:
        from rope_caging.objects.shapes import bottle as make

        m = make(faces_hint=faces_hint)
        _OBJECT[faces_hint] = (np.asarray(m.vertices, float), np.asarray(m.faces, np.int64))
    return _OBJECT[faces_hint]


def shape(name: str, faces_hint: int) -> tuple[np.ndarray, np.ndarray]:
    """One of rope_caging.objects.shapes.SHAPES as (vertices, faces)."""
    key = (name, faces_hint)
    if key not in _OBJECT:
        from rope_caging.objects.shapes import SHAPES

        m = SHAPES[name](faces_hint=faces_hint)
        _OBJECT[key] = (np.asarray(m.vertices, float), np.asarray(m.faces, np.int64))
    return _OBJECT[key]


def types() -> Any:
    from rope_caging.ros.conversions import RclpyTypes

    return RclpyTypes()


def header(frame: str, stamp: tuple[int, int]) -> Any:
    from rope_caging.ros import conversions as conv

    return conv.make_header(types(), frame, stamp)


def stamped_mesh(frame: str, stamp: tuple[int, int], vertices: np.ndarray | None = None,
                 faces: np.ndarray | None = None) -> Any:
    from rope_caging.ros import conversions as conv

    if vertices is None:
        vertices, faces = bottle()
    return conv.make_stamped_mesh(types(), header(frame, stamp), vertices, faces)


def plain_mesh(vertices: np.ndarray | None = None, faces: np.ndarray | None = None) -> Any:
    from rope_caging.ros import conversions as conv

    if vertices is None:
        vertices, faces = bottle()
    return conv.arrays_to_mesh(types(), vertices, faces)


_SCAN: list[np.ndarray] = []


def scan_points() -> np.ndarray:
    """A synthetic 3-view depth scan of the bottle standing on a table (open3d ray casting)."""
    if not _SCAN:
        from rope_caging.objects.shapes import bottle as make
        from rope_caging.objects.synthetic import ring_cameras, scan

        _SCAN.append(scan(make(faces_hint=3000), ring_cameras(3, width=160, height=120),
                          noise=0.001, seed=3))
    return _SCAN[0]


def cloud(frame: str, stamp: tuple[int, int], points: np.ndarray | None = None) -> Any:
    from rope_caging.ros import conversions as conv

    return conv.points_to_cloud(types(), scan_points() if points is None else points,
                                header(frame, stamp))


# --- checks --------------------------------------------------------------------------------------

def check_outputs(out: dict[str, list], frame: str, stamp: tuple[int, int],
                  samples_per_ring: int | None = None) -> dict[str, Any]:
    """The outputs of one input (the last message of each topic with its stamp): all in its
    frame, tips two per hand pose, plan and arrays consistent. Returns them by key."""
    got = {}
    for key, msgs in out.items():
        mine = with_stamp(msgs, stamp)
        assert mine, f"no {key} with stamp {stamp}; stamps seen {[stamp_of(m) for m in msgs]}"
        got[key] = mine[-1]
    for key in ("hand_poses", "finger_tips", "ring_samples", "plan"):
        assert got[key].header.frame_id == frame, (key, got[key].header.frame_id)
    hands, tips, plan = got["hand_poses"], got["finger_tips"], got["plan"]
    assert len(tips.poses) == 2 * len(hands.poses)
    assert len(plan.grasps) == len(hands.poses)
    for g, p in zip(plan.grasps, hands.poses):
        assert np.allclose([g.hand_pose.position.x, g.hand_pose.position.y, g.hand_pose.position.z],
                           [p.position.x, p.position.y, p.position.z])
    for p in hands.poses:
        q = p.orientation
        assert abs(q.x ** 2 + q.y ** 2 + q.z ** 2 + q.w ** 2 - 1.0) < 1e-6
    if samples_per_ring is not None:
        assert len(got["ring_samples"].poses) == samples_per_ring * len(plan.rings)
    if "markers" in got:
        ms = got["markers"].markers
        assert ms and ms[0].action == 3, "markers start with DELETEALL"
        for m in ms[1:]:
            assert m.header.frame_id == frame and stamp_of(m) == stamp, (m.ns, m.header)
    return got


def output_types() -> dict[str, Any]:
    from geometry_msgs.msg import PoseArray
    from rope_caging_interfaces.msg import CagingPlan
    from visualization_msgs.msg import MarkerArray

    return {"hand_poses": PoseArray, "finger_tips": PoseArray, "ring_samples": PoseArray,
            "plan": CagingPlan, "markers": MarkerArray}


TYPE_NAMES = {"hand_poses": "geometry_msgs/msg/PoseArray",
              "finger_tips": "geometry_msgs/msg/PoseArray",
              "ring_samples": "geometry_msgs/msg/PoseArray",
              "plan": "rope_caging_interfaces/msg/CagingPlan",
              "markers": "visualization_msgs/msg/MarkerArray"}


def subscribe_outputs(client: Client, node: Node) -> tuple[dict[str, str], dict[str, list]]:
    """Find the node's output topics in the graph and collect what they carry."""
    names = {k: client.find(node, "publishers", t, suffix=k) for k, t in TYPE_NAMES.items()}
    cls = output_types()
    return names, {k: client.collect(cls[k], names[k]) for k in names}
