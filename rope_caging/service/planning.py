"""Everything the ROS node does except talking to rclpy: turning inputs into planner calls,
answering the service, the latest-wins work queue and its worker thread, parameter checks and
timing logs. ``rope_caging.ros.node`` only wires this to publishers, subscriptions and the
parameter API; here it runs with fake planners, a rosbags typestore and a Python logger.
"""
from __future__ import annotations

import threading
import time
import traceback
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Protocol

import numpy as np

from ..kernels import compile_counts, warmup_cloud_steps, warmup_objects
from ..model.errors import InputError, ParameterError, RopeCagingError
from ..mesh.field import unit
from ..model.params import SPEC_BY_NAME, SPECS, UNIT_SCALE, ParamSpec, Params
from ..model.results import Plan, scale_lengths
from ..ros import conversions as conv

PLAN_GRASPS_RESPONSE = "rope_caging_interfaces/srv/PlanGrasps_Response"

MAX_TIMEOUT_S = float(SPEC_BY_NAME["planning_timeout"].max)
"""Longest request timeout accepted [s], as for 'planning_timeout' (far longer ones overflow the
platform's timed waits)."""
ANSWER_GRACE_S = 0.25
"""A request with a deadline is answered by deadline + this, finished or not [s]."""
MAX_OVERDUE = 2
"""Requests refused while this many plans that missed their deadline are still finishing."""

OUTPUT_TOPICS = ("hand_poses", "finger_tips", "ring_samples", "plan", "markers",
                 "pre_grasp_poses", "moveit_grasps")
"""Keys of :func:`build_outputs`; also the node's (remappable) output topic names.
``moveit_grasps`` maps to a *list* of ``moveit_msgs/msg/Grasp`` (published one by one)."""


class Logger(Protocol):
    def info(self, msg: str) -> Any: ...
    def warning(self, msg: str) -> Any: ...
    def error(self, msg: str) -> Any: ...


# --- inputs --------------------------------------------------------------------------------------

@dataclass
class PlanInput:
    """One object to plan for, already converted to arrays."""

    kind: str  # "mesh" | "cloud"
    frame_id: str
    stamp: tuple[int, int]  # (sec, nanosec)
    vertices: np.ndarray | None = None
    faces: np.ndarray | None = None
    points: np.ndarray | None = None
    up: np.ndarray | None = None  # None: the 'up' parameter
    max_grasps: int | None = None  # None: the 'max_grasps' parameter
    timeout: float | None = None  # [s] None: the 'planning_timeout' parameter
    received: float | None = None  # time.monotonic() on arrival: a request's deadline counts from it
    source: str = "topic"

    def describe(self) -> str:
        if self.kind == "mesh":
            return f"mesh ({len(self.vertices)} vertices, {len(self.faces)} faces)"
        return f"cloud ({len(self.points)} points)"


def input_from_cloud(msg: Any) -> PlanInput:
    """PlanInput from a ``sensor_msgs/PointCloud2`` (InputError if unusable)."""
    frame, stamp = conv.header_fields(msg.header)
    return PlanInput("cloud", frame, stamp, points=conv.cloud_to_points(msg))


def input_from_stamped_mesh(msg: Any) -> PlanInput:
    """PlanInput from a ``rope_caging_interfaces/StampedMesh``."""
    frame, stamp = conv.header_fields(msg.header)
    v, f = conv.mesh_to_arrays(msg.mesh)
    return PlanInput("mesh", frame, stamp, vertices=v, faces=f)


def input_from_mesh(msg: Any, frame_id: str, stamp: tuple[int, int] = (0, 0)) -> PlanInput:
    """PlanInput from a plain ``shape_msgs/Mesh`` (no header: frame from a parameter)."""
    v, f = conv.mesh_to_arrays(msg)
    return PlanInput("mesh", frame_id, stamp, vertices=v, faces=f)


def _cloud_filled(cloud: Any) -> bool:
    return int(cloud.width) * int(cloud.height) > 0 or len(cloud.data) > 0


def _mesh_filled(mesh: Any) -> bool:
    return len(mesh.triangles) > 0 or len(mesh.vertices) > 0


def parse_up(v: Any) -> np.ndarray | None:
    """A ``geometry_msgs/Vector3`` up direction: None for the zero vector, else unit length."""
    up = np.array([float(v.x), float(v.y), float(v.z)])
    if not np.isfinite(up).all():
        raise InputError(f"up vector {up.tolist()} is not finite")
    return None if not np.any(up) else unit(up)


def input_from_request(req: Any) -> PlanInput:
    """PlanInput from a ``PlanGrasps`` request: the mesh if it is filled, else the cloud."""
    has_mesh, has_cloud = _mesh_filled(req.mesh), _cloud_filled(req.cloud)
    if has_mesh and has_cloud:
        raise InputError("request has both a mesh and a cloud; fill exactly one")
    if not has_mesh and not has_cloud:
        raise InputError("request has neither a mesh (no triangles) nor a cloud (no points)")
    frame, stamp = conv.header_fields(req.header)
    if has_mesh:
        inp = input_from_mesh(req.mesh, frame, stamp)
    else:
        inp = input_from_cloud(req.cloud)
        cloud_frame, cloud_stamp = inp.frame_id, inp.stamp
        inp.frame_id = frame or cloud_frame
        inp.stamp = stamp if stamp != (0, 0) else cloud_stamp
    inp.up = parse_up(req.up)
    # uint32: "at most 4e9" asks for all of them, not for a parameter error
    inp.max_grasps = min(int(req.max_grasps), int(SPEC_BY_NAME["max_grasps"].max)) or None
    timeout = float(getattr(req, "timeout", 0.0))
    if not np.isfinite(timeout) or timeout < 0:
        raise InputError(f"timeout must be a finite number of seconds >= 0, got {timeout}")
    if timeout > MAX_TIMEOUT_S:
        raise InputError(f"timeout must be at most {MAX_TIMEOUT_S:g} s (0 = the "
                         f"'planning_timeout' parameter), got {timeout:g}")
    inp.timeout = timeout or None
    inp.source = "service"
    return inp


# --- planning ------------------------------------------------------------------------------------

@dataclass
class Planners:
    """The planner functions: ``mesh(vertices, faces, params=) -> Plan`` (a requested up travels
    in ``params['up']``, the one channel) and
    ``cloud(points, params) -> list[Plan]`` (objects, the one to plan for first); both also
    take ``deadline=`` (a ``time.monotonic()`` value) when a timeout applies."""

    mesh: Callable[..., Any]
    cloud: Callable[..., Any]


def default_planners() -> Planners:
    """rope_caging.pipeline.plan_mesh and rope_caging.perception.cloud.plan_cloud, imported on first use
    (a missing module becomes an error answer, not a crash at start-up)."""

    def mesh(*args: Any, **kwargs: Any) -> Any:
        from ..pipeline import plan_mesh
        return plan_mesh(*args, **kwargs)

    def cloud(*args: Any, **kwargs: Any) -> Any:
        from ..perception.cloud import plan_cloud
        return plan_cloud(*args, **kwargs)

    return Planners(mesh, cloud)


@dataclass
class Outcome:
    """Result of one planning call, ready to be published or answered."""

    success: bool
    message: str
    frame_id: str
    stamp: tuple[int, int]
    plan: Plan | None = None
    elapsed_s: float = 0.0
    objects: int = 0  # objects found (cloud input)
    input: str = ""

    @property
    def header(self) -> "HeaderLike":
        return HeaderLike(self.frame_id, self.stamp)


@dataclass
class _Stamp:
    sec: int
    nanosec: int


class HeaderLike:
    """A minimal Header-shaped object (``frame_id``, ``stamp.sec``, ``stamp.nanosec``)."""

    def __init__(self, frame_id: str, stamp: tuple[int, int]) -> None:
        self.frame_id = frame_id
        self.stamp = _Stamp(int(stamp[0]), int(stamp[1]))


def _request_timeout(request: Any, params: Params) -> float | None:
    """A request's timeout [s]: its own, else 'planning_timeout'; None for no deadline (and for
    a bad value, which reading the request then refuses)."""
    try:
        t = float(getattr(request, "timeout", 0.0))
    except (TypeError, ValueError):
        return None
    if not np.isfinite(t) or t < 0 or t > MAX_TIMEOUT_S:
        return None
    t = t or float(params["planning_timeout"])
    return t or None


def deadline_of(inp: PlanInput, params: Params, start: float) -> float | None:
    """``time.monotonic()`` deadline of a plan: the request's timeout, else 'planning_timeout',
    from ``inp.received`` (or ``start``); None when both are 0."""
    timeout = inp.timeout if inp.timeout else float(params["planning_timeout"])
    if not timeout:
        return None
    return (inp.received if inp.received is not None else start) + float(timeout)


def run_plan(inp: PlanInput, params: Params, planners: Planners,
             logger: Logger | None = None) -> Outcome:
    """Call the planner for one input. RopeCagingError -> success=False with its text; any other
    exception -> success=False with 'internal error: ...' (logged with its traceback).

    Outputs are in the input's coordinates: with ``mesh_units`` other than metres the plan's
    positions and lengths are scaled back to those units (the planner works in metres)."""
    t0 = time.perf_counter()
    deadline = deadline_of(inp, params, time.monotonic())
    out = Outcome(False, "", inp.frame_id, inp.stamp, input=inp.describe())
    try:
        overrides: dict[str, Any] = {}
        if inp.max_grasps:
            overrides["max_grasps"] = int(inp.max_grasps)
        if inp.up is not None:
            overrides["up"] = [float(x) for x in inp.up]
        p = params.replace(**overrides) if overrides else params
        extra = {} if deadline is None else {"deadline": deadline}
        if inp.kind == "mesh":
            plan = planners.mesh(inp.vertices, inp.faces, params=p, **extra)  # up: in p
            out.objects = 1
        else:
            result = planners.cloud(inp.points, p, **extra)  # a requested up travels in p['up']
            plans = [result] if hasattr(result, "grasps") else list(result)
            out.objects = len(plans)
            if not plans:
                raise InputError(f"no object found in the point cloud ({len(inp.points)} points)")
            plan = plans[0]
        limit = int(p["max_grasps"])
        if limit > 0 and len(plan.grasps) > limit:
            plan.grasps = list(plan.grasps)[:limit]
        out.plan = scale_lengths(plan, 1.0 / UNIT_SCALE[p["mesh_units"]])
        out.success = True
    except RopeCagingError as exc:
        out.message = str(exc) or type(exc).__name__
    except Exception as exc:  # noqa: BLE001 - the node must answer, not die
        out.message = f"internal error: {type(exc).__name__}: {exc}"
        if logger is not None:
            logger.error(f"planning {inp.describe()} failed unexpectedly:\n{traceback.format_exc()}")
    out.elapsed_s = time.perf_counter() - t0
    if out.success:
        out.message = summary(out)
    return out


def rejection_text(plan: Plan) -> str:
    """'N rejected: reason k, ...' (every rejected candidate, by reason, most frequent first)."""
    reasons = dict(getattr(plan, "rejections", {}) or {})
    total = int(plan.rejected_grasps)
    if not reasons:
        return f"{total} rejected"
    parts = ", ".join(f"{k} {v}" for k, v in sorted(reasons.items(), key=lambda kv: (-kv[1], kv[0])))
    return f"{total} rejected: {parts}"


def summary(out: Outcome) -> str:
    """One line: what was planned, what came out, how long it took."""
    if not out.success:
        return f"{out.input}: failed after {out.elapsed_s:.3f} s: {out.message}"
    plan = out.plan
    rings, grasps = len(plan.rings), len(plan.grasps)
    text = (f"{out.input}: {rings} ring{'s' * (rings != 1)}, {grasps} grasp{'s' * (grasps != 1)} "
            f"({rejection_text(plan)}) in {out.elapsed_s:.3f} s")
    if out.objects > 1:
        text += f"; {out.objects} objects in the cloud, planned the first"
    if not getattr(plan, "complete", True):
        late = [m for m in getattr(plan, "messages", []) if m.startswith("deadline reached")]
        text += "; INCOMPLETE: " + ("; ".join(late) if late else "stopped at the deadline")
    if grasps == 0:
        text += "; no collision-free grasp"
    return text


# --- outputs -------------------------------------------------------------------------------------

def build_outputs(types: Mapping[str, Any], out: Outcome, params: Params) -> dict[str, Any]:
    """Messages for the output topics (keys :data:`OUTPUT_TOPICS`; no ``markers`` when
    ``publish_markers`` is false; ``moveit_grasps``, a list of ``moveit_msgs/msg/Grasp`` in grasp
    order, only when ``publish_moveit_grasps`` is true and ``types`` has moveit_msgs), in the
    input's frame and stamp."""
    plan, header = out.plan, out.header
    msgs = {
        "hand_poses": conv.hand_poses(types, plan, header),
        "pre_grasp_poses": conv.pre_grasp_poses(types, plan, header),
        "finger_tips": conv.finger_tips(types, plan, header),
        "ring_samples": conv.ring_sample_poses(types, plan, header, int(params["samples_per_ring"])),
        "plan": conv.caging_plan(types, plan, header, out.elapsed_s),
    }
    k = 1.0 / UNIT_SCALE[params["mesh_units"]]  # parameters are metres: into input units
    if params["publish_markers"]:
        msgs["markers"] = conv.markers(
            types, plan, header, line_width=k * float(params["marker_line_width"]),
            axis_length=k * float(params["marker_axis_length"]),
            tip_diameter=k * 2.0 * float(params["gripper.finger_radius"]),
            include_mesh=bool(params["marker_object"]), metres_per_unit=1.0 / k)
    if params["publish_moveit_grasps"] and conv.has_moveit(types):
        msgs["moveit_grasps"] = conv.moveit_grasps(types, plan, header, params, units_per_metre=k)
    return msgs


def make_response(types: Mapping[str, Any], out: Outcome) -> Any:
    """A ``PlanGrasps`` response (every field filled; empty plan and arrays on failure)."""
    header = out.header
    if out.success:
        plan_msg = conv.caging_plan(types, out.plan, header, out.elapsed_s)
        hands = conv.hand_poses(types, out.plan, header)
        tips = conv.finger_tips(types, out.plan, header)
    else:
        plan_msg = conv.caging_plan(types, None, header, out.elapsed_s)
        hands = conv.make_pose_array(types, header, [])
        tips = conv.make_pose_array(types, header, [])
    return types[PLAN_GRASPS_RESPONSE](success=bool(out.success), message=str(out.message),
                                       plan=plan_msg, hand_poses=hands, finger_tips=tips)


# --- latest-wins queue and worker ----------------------------------------------------------------

class Closed(Exception):
    """The queue was closed."""


class LatestWinsQueue:
    """A single-slot queue: ``put`` replaces a waiting item (counted in ``dropped``)."""

    def __init__(self) -> None:
        self._cv = threading.Condition()
        self._item: Any = None
        self._full = False
        self._closed = False
        self.received = 0
        self.dropped = 0

    def put(self, item: Any) -> bool:
        """Queue ``item``; True if it replaced one that was still waiting."""
        with self._cv:
            if self._closed:
                raise Closed("queue is closed")
            replaced = self._full
            self.dropped += int(replaced)
            self.received += 1
            self._item, self._full = item, True
            self._cv.notify_all()
            return replaced

    def get(self, timeout: float | None = None) -> Any:
        """Take the waiting item, blocking until there is one. Raises Closed once closed (a
        waiting item is discarded), TimeoutError after ``timeout`` seconds."""
        with self._cv:
            if not self._cv.wait_for(lambda: self._full or self._closed, timeout):
                raise TimeoutError
            if self._closed:
                raise Closed("queue is closed")
            item, self._item, self._full = self._item, None, False
            return item

    @property
    def pending(self) -> bool:
        with self._cv:
            return self._full

    def close(self) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify_all()


class Worker:
    """A daemon thread that takes items from a LatestWinsQueue and hands them to ``handle``;
    an exception in ``handle`` is logged and the worker goes on."""

    def __init__(self, queue: LatestWinsQueue, handle: Callable[[Any], Any],
                 logger: Logger | None = None, name: str = "rope_caging_worker") -> None:
        self.queue = queue
        self.handle = handle
        self.logger = logger
        self.processed = 0
        self.failed = 0
        self._busy = threading.Event()
        self._idle = threading.Condition()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> "Worker":
        self._thread.start()
        return self

    @property
    def busy(self) -> bool:
        return self._busy.is_set()

    def _run(self) -> None:
        while True:
            try:
                item = self.queue.get()
            except Closed:
                return
            self._busy.set()
            try:
                self.handle(item)
            except Exception:  # noqa: BLE001
                self.failed += 1
                if self.logger is not None:
                    self.logger.error(f"worker: handling an input failed:\n{traceback.format_exc()}")
            finally:
                self.processed += 1
                self._busy.clear()
                with self._idle:
                    self._idle.notify_all()

    def wait_idle(self, timeout: float = 10.0) -> bool:
        """Wait until nothing is queued or being handled; False on time-out."""
        deadline = time.monotonic() + timeout
        with self._idle:
            # counts, not only pending/busy: between the queue handing an item over and the
            # worker marking itself busy, neither flag is set
            while (self.queue.pending or self.busy
                   or self.processed + self.queue.dropped < self.queue.received):
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._idle.wait(min(left, 0.05))
        return True

    def stop(self, timeout: float | None = 5.0) -> None:
        self.queue.close()
        if self._thread.is_alive():
            self._thread.join(timeout)


# --- parameters ----------------------------------------------------------------------------------

def node_specs() -> tuple[ParamSpec, ...]:
    """Every parameter the node declares: all of params.SPECS (core, grasps, perception, node)."""
    return SPECS


def params_from_values(values: Mapping[str, Any]) -> Params:
    """Params from ROS parameter values (names not in SPECS, e.g. use_sim_time, are ignored;
    ROS arrays such as array.array are accepted)."""
    return Params({k: v for k, v in values.items() if k in SPEC_BY_NAME})


def _cross_check(p: Params) -> None:
    if p["min_object_size"] > p["max_object_size"]:
        raise ParameterError(f"min_object_size ({p['min_object_size']}) must not exceed "
                             f"max_object_size ({p['max_object_size']})")
    q = np.asarray(p["tool_frame_rotation"], dtype=float)
    if not np.linalg.norm(q) > 1e-9:
        raise ParameterError("tool_frame_rotation must be a non-zero quaternion [x, y, z, w]")
    if not p["publish_moveit_grasps"]:
        return  # the postures are only used for the moveit_grasps output
    names = conv.joint_names(p["moveit.joint_names"])
    for key in ("moveit.open_positions", "moveit.closed_positions"):
        if len(p[key]) != len(names) or not names:
            raise ParameterError(f"{key} needs one value per name in moveit.joint_names "
                                 f"({len(names)}), got {len(p[key])}")


def check_parameters(changes: Mapping[str, Any],
                     current: Mapping[str, Any] | None = None) -> tuple[bool, str]:
    """Validate parameter changes against the current values (defaults if None).

    Returns ``(ok, reason)``; reason names the offending parameter. Names that are not ours are
    accepted untouched. Usable directly in an on-set-parameters callback."""
    merged = dict(current or {})
    merged.update(changes)
    try:
        _cross_check(params_from_values(merged))
    except ParameterError as exc:
        return False, str(exc)
    return True, ""


@dataclass(frozen=True)
class DescriptorInfo:
    """What a ROS ParameterDescriptor for one spec holds, without rclpy types."""

    name: str
    type: str  # "bool" | "integer" | "double" | "string" | "double_array"
    description: str
    additional_constraints: str
    float_range: tuple[float, float] | None = None
    integer_range: tuple[int, int] | None = None
    read_only: bool = False


def _fmt(v: float) -> str:
    return f"{v:g}"


def descriptor_info(spec: ParamSpec) -> DescriptorInfo:
    """Descriptor fields for a spec: ranges for scalar numbers (an open side becomes the type's
    extreme), choices / element ranges / lengths as additional_constraints."""
    kind = spec.kind
    constraints: list[str] = []
    float_range = integer_range = None
    if kind is bool:
        typ = "bool"
    elif kind is int:
        typ = "integer"
        if spec.min is not None or spec.max is not None:
            lo = int(spec.min) if spec.min is not None else -(2 ** 63)
            hi = int(spec.max) if spec.max is not None else 2 ** 63 - 1
            integer_range = (lo, hi)
    elif kind is float:
        typ = "double"
        if spec.min is not None or spec.max is not None:
            lo = float(spec.min) if spec.min is not None else -1.7976931348623157e308
            hi = float(spec.max) if spec.max is not None else 1.7976931348623157e308
            float_range = (lo, hi)
    elif kind is str:
        typ = "string"
        if spec.choices:
            constraints.append("one of: " + ", ".join(spec.choices))
    else:
        typ = "double_array"
        if spec.length is not None:
            constraints.append(f"exactly {spec.length} numbers")
        if spec.min is not None or spec.max is not None:
            lo = _fmt(spec.min) if spec.min is not None else "-inf"
            hi = _fmt(spec.max) if spec.max is not None else "inf"
            constraints.append(f"each in [{lo}, {hi}]")
    return DescriptorInfo(spec.name, typ, spec.description, "; ".join(constraints),
                          float_range, integer_range, False)


# --- the node's behaviour ------------------------------------------------------------------------

def threading_report() -> str:
    """One log line on numba's threading layer and how concurrent plans share the kernel."""
    try:
        from ..mesh.stretch import threading_layer
        name, safe, threads = threading_layer()
    except Exception as exc:  # noqa: BLE001 - a report, never a reason not to start
        return f"numba threading layer unknown ({type(exc).__name__}: {exc})"
    how = ("threadsafe" if safe else
           "NOT threadsafe: it aborts the process on concurrent entry")
    return (f"numba threading layer: {name} ({how}), {threads} threads; a service plan runs "
            f"beside a topic plan, but one plan at a time enters the parallel ring-stretching "
            f"kernel (a lock, taken per batch of rings when a deadline applies)")


def kernel_report() -> str:
    """numba's kernels in this process so far: how many specialisations were loaded from the
    cache and how many compiled (a compile means the install's cache was missing or stale)."""
    try:
        counts = compile_counts()
    except Exception as exc:  # noqa: BLE001 - a report, never a reason not to start
        return f"numba kernels unknown ({type(exc).__name__}: {exc})"
    return (f"numba kernels: {counts.loaded} loaded from the cache, {counts.compiled} compiled"
            + (" (no usable cache: see `rope-caging compile`)" if counts.compiled else ""))


@dataclass
class Stats:
    planned: int = 0
    failed: int = 0
    stale: int = 0
    total_s: float = 0.0


class PlannerCore:
    """The node without rclpy: topic inputs go through a latest-wins queue to a worker thread
    that plans and calls ``publish(outputs)``; service requests are planned in the caller's
    thread (the node gives the service its own callback group).

    ``params()`` returns the current Params; ``clock()`` the current time in seconds on the
    same clock as the input stamps (for ``max_input_age``)."""

    def __init__(self, types: Mapping[str, Any], params: Callable[[], Params],
                 publish: Callable[[dict[str, Any]], Any], logger: Logger,
                 planners: Planners | None = None,
                 clock: Callable[[], float] | None = None) -> None:
        self.types = types
        self.params = params
        self.publish = publish
        self.logger = logger
        self.planners = planners or default_planners()
        self.clock = clock or time.time
        self.queue = LatestWinsQueue()
        self.worker = Worker(self.queue, self._process, logger)
        self.stats = Stats()
        self._lock = threading.Lock()
        self._last_stats: str | None = None
        self._overdue = 0  # service plans answered as timed out that are still running

    def start(self) -> "PlannerCore":
        """Start the worker (the node calls :meth:`warm_up` first). Logs numba's threading
        layer first."""
        self.logger.info(threading_report())
        self.worker.start()
        return self

    def warm_up(self) -> bool:
        """Plan the warm-up torus and bottle and run the point-cloud steps' kernels on the bottle
        (kernels.py: between them every kernel a plan calls) now, in the caller's thread, so
        that the first real input does not pay for loading (or, without a cache, compiling)
        numba's kernels; logs how long it took and what the kernels cost. False if a plan
        failed (logged; inputs are still served)."""
        objects = warmup_objects()
        t0 = time.perf_counter()
        try:
            for v, f in objects:
                self.planners.mesh(v, f, params=self.params())
            warmup_cloud_steps()
        except Exception as exc:  # noqa: BLE001 - a warm-up failure must not stop the node
            self.logger.warning(f"warm-up plan failed ({type(exc).__name__}: {exc})")
            return False
        faces = " and ".join(str(len(f)) for _, f in objects)
        self.logger.info(f"warm-up plan ({faces} faces) in {time.perf_counter() - t0:.2f} s; "
                         f"{kernel_report()}")
        return True

    def stop(self) -> None:
        self.worker.stop()

    # topic inputs: cheap in the subscription callback, converted and planned in the worker
    def submit(self, kind: str, msg: Any) -> bool:
        """Queue a topic input: kind 'cloud' (PointCloud2), 'stamped_mesh' (StampedMesh) or
        'mesh' (shape_msgs/Mesh). True if it replaced a waiting input (that one is dropped)."""
        if kind not in ("cloud", "stamped_mesh", "mesh"):
            raise ValueError(f"unknown input kind {kind!r}")
        stamp = (0, 0) if kind == "mesh" else conv.header_fields(msg.header)[1]
        if kind == "mesh":  # plain meshes carry no stamp: take it on arrival
            now = self.clock()
            stamp = (int(now), int(round((now - int(now)) * 1e9)) % 1_000_000_000)
        replaced = self.queue.put((kind, msg, stamp))
        if replaced:
            self.logger.info(f"input replaced a waiting one (latest wins); "
                             f"{self.queue.dropped} dropped so far")
        return replaced

    def to_input(self, kind: str, msg: Any, stamp: tuple[int, int], params: Params) -> PlanInput:
        if kind == "cloud":
            return input_from_cloud(msg)
        if kind == "stamped_mesh":
            return input_from_stamped_mesh(msg)
        return input_from_mesh(msg, str(params["mesh_frame_id"]), stamp)

    def _too_old(self, stamp: tuple[int, int], params: Params) -> float | None:
        limit = float(params["max_input_age"])
        if limit <= 0 or stamp == (0, 0):
            return None
        age = self.clock() - (stamp[0] + stamp[1] * 1e-9)
        return age if age > limit else None

    def _process(self, item: tuple[str, Any, tuple[int, int]]) -> Outcome | None:
        kind, msg, stamp = item
        params = self.params()
        age = self._too_old(stamp, params)
        if age is not None:
            self._count(stale=True)
            self.logger.warning(f"skipped a {kind} input {age:.2f} s old "
                                f"(max_input_age {params['max_input_age']} s)")
            return None
        try:
            inp = self.to_input(kind, msg, stamp, params)
        except RopeCagingError as exc:
            self._count(failed=True)
            self.logger.warning(f"ignored bad {kind} input: {exc}")
            return None
        out = run_plan(inp, params, self.planners, self.logger)
        self._finish(out, params, publish=True)
        return out

    def handle_request(self, request: Any) -> Any:
        """Answer a PlanGrasps request (never raises); returns the response message. Its
        deadline (``timeout``, else 'planning_timeout') counts from the call: reading the
        request and planning then run in a helper thread (see :meth:`_plan_by`)."""
        received = time.monotonic()
        params = self.params()
        try:
            frame, stamp = conv.header_fields(request.header)
        except Exception:  # noqa: BLE001
            frame, stamp = "", (0, 0)
        timeout = _request_timeout(request, params)
        if timeout is None:
            out = self._answer(request, params, received)
        else:
            out = self._plan_by(lambda: self._answer(request, params, received),
                                received + timeout, received, frame, stamp)
        self._finish(out, params, publish=bool(params["publish_service_results"]), service=True)
        try:
            return make_response(self.types, out)
        except Exception as exc:  # noqa: BLE001
            self.logger.error(f"building the response failed:\n{traceback.format_exc()}")
            bad = Outcome(False, f"internal error: {type(exc).__name__}: {exc}", out.frame_id,
                          out.stamp)
            return make_response(self.types, bad)

    def _answer(self, request: Any, params: Params, received: float) -> Outcome:
        """Read a request and plan for it (never raises)."""
        try:
            inp = input_from_request(request)
            inp.received = received
        except RopeCagingError as exc:
            frame, stamp = conv.header_fields(request.header)
            return Outcome(False, str(exc), frame, stamp, input="request")
        except Exception as exc:  # noqa: BLE001
            self.logger.error(f"reading a request failed:\n{traceback.format_exc()}")
            try:
                frame, stamp = conv.header_fields(request.header)
            except Exception:  # noqa: BLE001
                frame, stamp = "", (0, 0)
            return Outcome(False, f"internal error: {type(exc).__name__}: {exc}", frame, stamp,
                           input="request")
        return run_plan(inp, params, self.planners, self.logger)

    def _plan_by(self, answer: Callable[[], Outcome], deadline: float, received: float,
                 frame: str, stamp: tuple[int, int]) -> Outcome:
        """``answer()`` in a helper thread, waited for until ``deadline`` + ANSWER_GRACE_S. The
        plan itself stops stretching at the deadline; a stage it cannot interrupt (reading or
        preparing a huge mesh, meshing a cloud) may keep it running: then the answer says so,
        the plan finishes in the background and its result is dropped."""
        with self._lock:
            if self._overdue >= MAX_OVERDUE:
                return Outcome(False, f"busy: {self._overdue} earlier plans ran past their "
                               f"deadline and are still finishing; try again later",
                               frame, stamp, input="request")
        box: dict[str, Any] = {}
        done = threading.Event()

        def work() -> None:
            out = answer()
            with self._lock:
                box["out"] = out
                if box.get("abandoned"):
                    self._overdue -= 1
            done.set()
            if box.get("abandoned"):
                self.logger.warning(f"[service] a plan answered as timed out finished "
                                    f"{time.monotonic() - deadline:.2f} s after its deadline "
                                    f"(result dropped): {summary(out)}")

        threading.Thread(target=work, name="rope_caging_service_plan", daemon=True).start()
        done.wait(max(deadline + ANSWER_GRACE_S - time.monotonic(), 0.0))
        with self._lock:
            if "out" in box:
                return box["out"]
            box["abandoned"] = True
            self._overdue += 1
        return Outcome(False, f"no plan within the timeout of {deadline - received:.3g} s: the "
                       f"planner is still in a stage it cannot interrupt (reading or preparing a "
                       f"large mesh, meshing a cloud; lower max_faces or perception.max_points, "
                       f"or allow more time)", frame, stamp,
                       elapsed_s=time.monotonic() - received, input="request")

    def stats_line_if_changed(self) -> str | None:
        """The stats line if anything happened since the last call that returned one."""
        line = self.stats_line()
        with self._lock:
            s = self.stats
            idle = s.planned + s.failed + s.stale + self.queue.dropped == 0
            if idle or line == self._last_stats:
                return None
            self._last_stats = line
        return line

    def stats_line(self) -> str:
        """Counters since start-up, for a periodic log line."""
        with self._lock:
            s = self.stats
            n = s.planned + s.failed
            mean = s.total_s / n if n else 0.0
            return (f"planned {s.planned}, failed {s.failed}, dropped {self.queue.dropped} "
                    f"(latest wins), skipped stale {s.stale}, mean {mean:.3f} s per plan")

    def _count(self, failed: bool = False, stale: bool = False, elapsed: float = 0.0) -> None:
        with self._lock:
            if stale:
                self.stats.stale += 1
            elif failed:
                self.stats.failed += 1
            else:
                self.stats.planned += 1
            self.stats.total_s += elapsed

    def _finish(self, out: Outcome, params: Params, publish: bool, service: bool = False) -> None:
        self._count(failed=not out.success, elapsed=out.elapsed_s)
        where = "service" if service else "topic"
        if out.success:
            self.logger.info(f"[{where}] {summary(out)}")
        else:
            self.logger.warning(f"[{where}] {summary(out)}")
        if out.success and publish:
            try:
                self.publish(build_outputs(self.types, out, params))
            except Exception:  # noqa: BLE001
                self.logger.error(f"publishing the plan failed:\n{traceback.format_exc()}")
