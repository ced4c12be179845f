"""Conversions between ROS messages and the planner's arrays / results. No rclpy import.

Reading is duck-typed on ROS field names, so it works on rclpy messages and on rosbags message
classes alike. Building goes through a ``types`` mapping (ROS 2 type name such as
``"geometry_msgs/msg/Pose"`` -> message class): :class:`RclpyTypes` in the node,
``rope_caging.ros.interfaces.message_types()`` (a rosbags typestore) for bags and tests. Every
field is passed explicitly (rosbags dataclasses need them) and with the exact Python type rclpy's
C conversion expects (``float``/``int``/``bool``, never numpy scalars).

Conventions (DESIGN.md §2): poses are in the input frame; a hand pose's rotation has columns
x = approach (inward normal), y = ring tangent, z = x × y; quaternions are [x, y, z, w], unit.
"""
from __future__ import annotations

import array
import dataclasses
import importlib
import math
from collections.abc import Mapping
from typing import Any, Iterator, Sequence

import numpy as np

from ..model.errors import InputError
from ..model.results import Grasp, Plan, Ring

# ROS 2 type names used by the builders ------------------------------------------------------------
TIME = "builtin_interfaces/msg/Time"
DURATION = "builtin_interfaces/msg/Duration"
HEADER = "std_msgs/msg/Header"
COLOR = "std_msgs/msg/ColorRGBA"
POINT = "geometry_msgs/msg/Point"
VECTOR3 = "geometry_msgs/msg/Vector3"
QUATERNION = "geometry_msgs/msg/Quaternion"
POSE = "geometry_msgs/msg/Pose"
POSE_ARRAY = "geometry_msgs/msg/PoseArray"
POINT_FIELD = "sensor_msgs/msg/PointField"
POINT_CLOUD2 = "sensor_msgs/msg/PointCloud2"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
MESH = "shape_msgs/msg/Mesh"
MESH_TRIANGLE = "shape_msgs/msg/MeshTriangle"
MARKER = "visualization_msgs/msg/Marker"
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"
MESH_FILE = "visualization_msgs/msg/MeshFile"
RING = "rope_caging_interfaces/msg/Ring"
GRASP = "rope_caging_interfaces/msg/Grasp"
CAGING_PLAN = "rope_caging_interfaces/msg/CagingPlan"
STAMPED_MESH = "rope_caging_interfaces/msg/StampedMesh"

# sensor_msgs/PointField datatypes -> numpy type codes
POINT_FIELD_DTYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
FLOAT32 = 7
FLOAT64 = 8

# visualization_msgs/Marker constants
ARROW, LINE_STRIP, LINE_LIST, SPHERE_LIST, TRIANGLE_LIST = 0, 4, 5, 7, 11
TEXT_VIEW_FACING = 9
ADD, DELETEALL = 0, 3


class RclpyTypes(Mapping):
    """Type name -> rclpy message class, imported lazily (``geometry_msgs/msg/Pose`` ->
    ``geometry_msgs.msg.Pose``; ``pkg/srv/Name_Request`` -> ``pkg.srv.Name.Request``).
    Importing this module does not import any ROS package."""

    def __init__(self) -> None:
        self._cache: dict[str, Any] = {}

    def __getitem__(self, name: str) -> Any:
        if name not in self._cache:
            parts = name.split("/")
            if len(parts) == 2:
                parts = [parts[0], "msg", parts[1]]
            if len(parts) != 3:
                raise KeyError(name)
            pkg, kind, typ = parts
            try:
                module = importlib.import_module(f"{pkg}.{kind}")
                if kind == "srv" and typ.rsplit("_", 1)[-1] in ("Request", "Response", "Event"):
                    base, part = typ.rsplit("_", 1)
                    cls = getattr(getattr(module, base), part)
                else:
                    cls = getattr(module, typ)
            except (ImportError, AttributeError) as exc:
                raise KeyError(f"{name}: {exc}") from None
            self._cache[name] = cls
        return self._cache[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._cache)

    def __len__(self) -> int:
        return len(self._cache)


# --- small builders ------------------------------------------------------------------------------

def _is_rosbags(cls: Any) -> bool:
    """rosbags message classes are dataclasses and want numpy arrays for primitive sequences;
    rclpy's want ``array.array`` (or a list / bytes)."""
    return dataclasses.is_dataclass(cls)


def _u8_seq(owner: Any, data: bytes | np.ndarray) -> Any:
    """A ``uint8[]`` field value for a message of class ``owner``."""
    if _is_rosbags(owner):
        return np.frombuffer(bytes(data), dtype=np.uint8).copy()
    return array.array("B", bytes(data))


def _u32_seq(owner: Any, values: Sequence[int]) -> Any:
    """A ``uint32[]`` field value for a message of class ``owner``."""
    if _is_rosbags(owner):
        return np.asarray(list(values), dtype=np.uint32)
    return array.array("I", [int(v) for v in values])


def make_time(types: Mapping[str, Any], sec: int = 0, nanosec: int = 0) -> Any:
    return types[TIME](sec=int(sec), nanosec=int(nanosec))


def make_header(types: Mapping[str, Any], frame_id: str = "", stamp: tuple[int, int] = (0, 0)) -> Any:
    """``std_msgs/Header`` from a frame id and a ``(sec, nanosec)`` stamp."""
    return types[HEADER](stamp=make_time(types, *stamp), frame_id=str(frame_id))


def header_fields(header: Any) -> tuple[str, tuple[int, int]]:
    """``(frame_id, (sec, nanosec))`` of any Header-like object."""
    return str(header.frame_id), (int(header.stamp.sec), int(header.stamp.nanosec))


def copy_header(types: Mapping[str, Any], header: Any) -> Any:
    """A Header of ``types``' backend with the frame and stamp of ``header`` (any backend)."""
    frame, stamp = header_fields(header)
    return make_header(types, frame, stamp)


def make_point(types: Mapping[str, Any], p: Sequence[float]) -> Any:
    return types[POINT](x=float(p[0]), y=float(p[1]), z=float(p[2]))


def make_vector3(types: Mapping[str, Any], v: Sequence[float]) -> Any:
    return types[VECTOR3](x=float(v[0]), y=float(v[1]), z=float(v[2]))


def unit_quaternion(q: Sequence[float]) -> np.ndarray:
    """``q`` ([x, y, z, w]) scaled to unit length; ValueError if it is zero or not finite."""
    q = np.asarray(q, dtype=np.float64).reshape(4)
    with np.errstate(over="ignore"):
        n = float(np.linalg.norm(q))
    if np.isfinite(q).all() and n == np.inf:  # the norm overflowed: scale first
        q = q / np.abs(q).max()
        n = float(np.linalg.norm(q))
    if not np.isfinite(n) or n < 1e-12:
        raise ValueError(f"quaternion {q.tolist()} cannot be normalised")
    return q / n


def make_quaternion(types: Mapping[str, Any], q: Sequence[float]) -> Any:
    x, y, z, w = unit_quaternion(q)
    return types[QUATERNION](x=float(x), y=float(y), z=float(z), w=float(w))


def make_pose(types: Mapping[str, Any], position: Sequence[float],
              orientation: Sequence[float] = (0.0, 0.0, 0.0, 1.0)) -> Any:
    return types[POSE](position=make_point(types, position),
                       orientation=make_quaternion(types, orientation))


def make_pose_array(types: Mapping[str, Any], header: Any, poses: list[Any]) -> Any:
    return types[POSE_ARRAY](header=copy_header(types, header), poses=list(poses))


def make_color(types: Mapping[str, Any], rgba: Sequence[float]) -> Any:
    r, g, b, a = rgba
    return types[COLOR](r=float(r), g=float(g), b=float(b), a=float(a))


def quaternion_from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternion [x, y, z, w] of a rotation matrix (columns = rotated axes)."""
    R = np.asarray(R, dtype=np.float64)
    m00, m01, m02 = R[0]
    m10, m11, m12 = R[1]
    m20, m21, m22 = R[2]
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [(m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s, 0.25 * s]
    elif m00 > m11 and m00 > m22:
        s = 2.0 * np.sqrt(1.0 + m00 - m11 - m22)
        q = [0.25 * s, (m01 + m10) / s, (m02 + m20) / s, (m21 - m12) / s]
    elif m11 > m22:
        s = 2.0 * np.sqrt(1.0 + m11 - m00 - m22)
        q = [(m01 + m10) / s, 0.25 * s, (m12 + m21) / s, (m02 - m20) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m22 - m00 - m11)
        q = [(m02 + m20) / s, (m12 + m21) / s, 0.25 * s, (m10 - m01) / s]
    q = unit_quaternion(q)
    return q if q[3] >= 0 else -q


def matrix_from_quaternion(q: Sequence[float]) -> np.ndarray:
    """Rotation matrix of a quaternion [x, y, z, w] (normalised first)."""
    x, y, z, w = unit_quaternion(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


# --- PointCloud2 ---------------------------------------------------------------------------------

def _buffer(data: Any) -> memoryview | bytes:
    """The bytes of a ``uint8[]`` field (rclpy array.array, rosbags ndarray, bytes, list)."""
    if isinstance(data, (bytes, bytearray, memoryview)):
        return data
    if isinstance(data, np.ndarray):
        return np.ascontiguousarray(data, dtype=np.uint8).data
    if isinstance(data, array.array):
        return memoryview(data).cast("B")
    return np.asarray(list(data), dtype=np.uint8).tobytes()


def cloud_to_points(cloud: Any, *, return_index: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """``sensor_msgs/PointCloud2`` -> (N, 3) float64 array of its finite x, y, z.

    Any field order and offsets, any PointField datatype (FLOAT32 and FLOAT64 in practice),
    big- or little-endian, padded ``point_step`` and ``row_step``, organised (height > 1) or not.
    Points with a NaN or infinite coordinate are dropped; with ``return_index`` the row-major
    indices (``row * width + column``) of the kept points are returned too.
    Raises InputError for a cloud without x/y/z, an empty or all-NaN cloud, or sizes that do
    not match the data."""
    fields: dict[str, Any] = {}
    for f in cloud.fields:
        fields.setdefault(str(f.name), f)
    missing = [n for n in ("x", "y", "z") if n not in fields]
    if missing:
        have = ", ".join(fields) or "none"
        raise InputError(f"point cloud has no {'/'.join(missing)} field (fields: {have})")
    width, height = int(cloud.width), int(cloud.height)
    point_step, row_step = int(cloud.point_step), int(cloud.row_step)
    if width * height == 0:
        raise InputError(f"point cloud is empty (width {width} x height {height})")
    if point_step <= 0:
        raise InputError(f"point cloud has point_step {point_step}")
    endian = ">" if bool(cloud.is_bigendian) else "<"
    formats, offsets = [], []
    for name in ("x", "y", "z"):
        f = fields[name]
        code = POINT_FIELD_DTYPES.get(int(f.datatype))
        if code is None:
            raise InputError(f"point cloud field '{name}' has unknown datatype {int(f.datatype)}")
        dt = np.dtype(endian + code)
        off = int(f.offset)
        if off < 0 or off + dt.itemsize > point_step:
            raise InputError(f"point cloud field '{name}' (offset {off}, {dt.itemsize} bytes) "
                             f"does not fit in point_step {point_step}")
        formats.append(dt)
        offsets.append(off)
    if height > 1 and row_step < width * point_step:
        raise InputError(f"point cloud row_step {row_step} is smaller than width * point_step "
                         f"= {width * point_step}")
    if height == 1:
        row_step = max(row_step, width * point_step)
    buf = _buffer(cloud.data)
    need = (height - 1) * row_step + width * point_step
    if len(buf) < need:
        raise InputError(f"point cloud data has {len(buf)} bytes but width {width}, height "
                         f"{height}, point_step {point_step}, row_step {row_step} need {need}")
    dtype = np.dtype({"names": ["x", "y", "z"], "formats": formats, "offsets": offsets,
                      "itemsize": point_step})
    grid = np.ndarray(shape=(height, width), dtype=dtype, buffer=buf, offset=0,
                      strides=(row_step, point_step))
    xyz = np.empty((height * width, 3), dtype=np.float64)
    with np.errstate(invalid="ignore"):  # signalling-NaN bit patterns warn when widened
        for i, name in enumerate(("x", "y", "z")):
            xyz[:, i] = grid[name].reshape(-1)
    keep = np.isfinite(xyz).all(axis=1)
    if not keep.any():
        raise InputError(f"point cloud has no finite point (all {len(xyz)} are NaN or inf)")
    points = np.ascontiguousarray(xyz[keep])
    if return_index:
        return points, np.flatnonzero(keep)
    return points


def points_to_cloud(types: Mapping[str, Any], points: np.ndarray, header: Any,
                    *, float64: bool = False) -> Any:
    """(N, 3) array -> unorganised, little-endian, dense ``sensor_msgs/PointCloud2`` (x, y, z)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    dt = np.dtype("<f8" if float64 else "<f4")
    size = dt.itemsize
    cls = types[POINT_CLOUD2]
    fields = [types[POINT_FIELD](name=n, offset=i * size, datatype=FLOAT64 if float64 else FLOAT32,
                                 count=1) for i, n in enumerate("xyz")]
    return cls(header=copy_header(types, header), height=1, width=int(len(pts)), fields=fields,
               is_bigendian=False, point_step=3 * size, row_step=3 * size * int(len(pts)),
               data=_u8_seq(cls, pts.astype(dt).tobytes()),
               is_dense=bool(np.isfinite(pts).all()))


# --- shape_msgs/Mesh -----------------------------------------------------------------------------

def mesh_to_arrays(mesh: Any) -> tuple[np.ndarray, np.ndarray]:
    """``shape_msgs/Mesh`` -> (vertices (V, 3) float64, faces (F, 3) int64).

    InputError for a mesh without vertices or triangles, non-finite vertices or triangle
    indices outside 0..V-1."""
    verts = np.array([(p.x, p.y, p.z) for p in mesh.vertices], dtype=np.float64).reshape(-1, 3)
    tris = [[int(i) for i in t.vertex_indices] for t in mesh.triangles]
    short = next((k for k, t in enumerate(tris) if len(t) != 3), None)
    if short is not None:  # rclpy enforces uint32[3]; duck-typed sources may not
        raise InputError(f"mesh triangle {short} has {len(tris[short])} vertex indices, not 3")
    faces = np.array(tris, dtype=np.int64).reshape(-1, 3)
    if len(verts) == 0:
        raise InputError("mesh has no vertices")
    if len(faces) == 0:
        raise InputError("mesh has no triangles")
    bad_v = ~np.isfinite(verts).all(axis=1)
    if bad_v.any():
        raise InputError(f"mesh has {int(bad_v.sum())} non-finite vertices "
                         f"(first: {int(np.flatnonzero(bad_v)[0])})")
    bad = (faces < 0) | (faces >= len(verts))
    if bad.any():
        t, k = np.argwhere(bad)[0]
        raise InputError(f"mesh triangle {int(t)} refers to vertex {int(faces[t, k])}, but the mesh "
                         f"has {len(verts)} vertices (valid indices 0..{len(verts) - 1}); "
                         f"{int(bad.any(axis=1).sum())} triangles are out of range")
    return verts, faces


def arrays_to_mesh(types: Mapping[str, Any], vertices: np.ndarray, faces: np.ndarray) -> Any:
    """(vertices, faces) -> ``shape_msgs/Mesh``."""
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(faces).reshape(-1, 3)
    if len(f) and (f.min() < 0 or f.max() >= len(v)):
        raise InputError(f"face indices must be in 0..{len(v) - 1}")
    tri = types[MESH_TRIANGLE]
    return types[MESH](
        triangles=[tri(vertex_indices=np.array(t, dtype=np.uint32)) for t in f.tolist()],
        vertices=[make_point(types, p) for p in v.tolist()])


def make_stamped_mesh(types: Mapping[str, Any], header: Any, vertices: np.ndarray,
                      faces: np.ndarray) -> Any:
    """``rope_caging_interfaces/StampedMesh``."""
    return types[STAMPED_MESH](header=copy_header(types, header),
                               mesh=arrays_to_mesh(types, vertices, faces))


# --- plan -> messages ----------------------------------------------------------------------------

def hand_poses(types: Mapping[str, Any], plan: Plan, header: Any) -> Any:
    """PoseArray of the plan's hand poses, in grasp order (best first)."""
    return make_pose_array(types, header, [
        make_pose(types, g.position, g.orientation) for g in plan.grasps])


def finger_tips(types: Mapping[str, Any], plan: Plan, header: Any) -> Any:
    """PoseArray of finger tips: two per grasp in grasp order, orientation = hand orientation."""
    poses = []
    for g in plan.grasps:
        tips = np.asarray(g.fingertips, dtype=np.float64).reshape(2, 3)
        poses.extend(make_pose(types, tip, g.orientation) for tip in tips)
    return make_pose_array(types, header, poses)


def _frame(x: np.ndarray, tangent: np.ndarray) -> np.ndarray:
    """Right-handed rotation with columns x, y = tangent made orthogonal to x, z = x × y."""
    x = x / np.linalg.norm(x)
    y = tangent - np.dot(tangent, x) * x
    if np.linalg.norm(y) < 1e-9:  # tangent along the normal: any perpendicular will do
        helper = np.eye(3)[int(np.argmin(np.abs(x)))]
        y = helper - np.dot(helper, x) * x
    y /= np.linalg.norm(y)
    return np.column_stack([x, y, np.cross(x, y)])


def ring_sample_poses(types: Mapping[str, Any], plan: Plan, header: Any, samples_per_ring: int) -> Any:
    """PoseArray of ring samples for a rope end-effector: ``samples_per_ring`` per ring (ring
    order, then along the ring), x axis along the inward normal, y along the ring."""
    from ..grasp.grasps import sample_ring as sampler  # noqa: PLC0415 (the one ring sampler)

    poses = []
    for ring in plan.rings:
        if len(ring.points) == 0:
            continue
        pts, nrm = sampler(np.asarray(ring.points), np.asarray(ring.normals), int(samples_per_ring))
        pts = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
        nrm = np.asarray(nrm, dtype=np.float64).reshape(-1, 3)
        tangents = np.roll(pts, -1, axis=0) - np.roll(pts, 1, axis=0)
        if len(pts) < 3:  # too few samples for central differences: use the ring itself
            ring_pts = np.asarray(ring.points, dtype=np.float64)
            tangents = np.repeat((np.roll(ring_pts, -1, 0) - ring_pts)[:1], len(pts), axis=0)
        for p, n, t in zip(pts, nrm, tangents):
            if not np.isfinite(n).all() or np.linalg.norm(n) < 1e-12:
                continue
            poses.append(make_pose(types, p, quaternion_from_matrix(_frame(n, t))))
    return make_pose_array(types, header, poses)


def planning_time(plan: Plan) -> float:
    """Total planning time [s] from ``plan.timing_s`` (its 'total' entry, else the sum)."""
    timing = dict(getattr(plan, "timing_s", {}) or {})
    if "total" in timing:
        return float(timing["total"])
    return float(sum(float(v) for v in timing.values()))


def ring_message(types: Mapping[str, Any], ring: Ring) -> Any:
    return types[RING](
        id=int(ring.id),
        points=[make_point(types, p) for p in np.asarray(ring.points, dtype=float).reshape(-1, 3)],
        normals=[make_vector3(types, n) for n in np.asarray(ring.normals, dtype=float).reshape(-1, 3)],
        length=float(ring.length), initial_length=float(ring.initial_length),
        support=int(ring.support), score=float(ring.score), separating=bool(ring.separating),
        **cage_fields(getattr(ring, "cage", None)))


def cage_fields(cage: Any) -> dict[str, Any]:
    """Ring.msg cage fields: kind ("" when unclassified), escape length and margin [m] (+inf for a
    topological cage: no rope length lets it off; NaN when unknown), stable."""
    if cage is None:
        return dict(cage_kind="", escape_length=math.nan, margin=math.nan, stable=False)
    topo = cage.kind == "topological"
    esc = math.inf if topo else (math.nan if cage.escape_length is None else float(cage.escape_length))
    mar = math.inf if topo else (math.nan if cage.margin is None else float(cage.margin))
    return dict(cage_kind=str(cage.kind), escape_length=esc, margin=mar, stable=bool(cage.stable))


def _margin(grasp: Grasp, key: str) -> float:
    v = (getattr(grasp, "margins", None) or {}).get(key)
    return float("nan") if v is None else float(v)


def pre_grasp_position(grasp: Grasp) -> np.ndarray:
    """The grasp's pre-grasp hand origin (its hand origin when it has none)."""
    pre = getattr(grasp, "pre_grasp_position", None)
    return np.asarray(grasp.position if pre is None else pre, dtype=np.float64).reshape(3)


def _direction(grasp: Grasp, name: str, default: Sequence[float]) -> np.ndarray:
    v = getattr(grasp, name, None)
    return np.asarray(default if v is None else v, dtype=np.float64).reshape(3)


def _stroke(grasp: Grasp, key: str) -> np.ndarray:
    """float64[2] cable strokes of one configuration [m] (NaN without a soft-hand stroke); the
    motor's own length, in metres whatever the input's units."""
    v = (grasp.stroke or {}).get(key)
    return np.array([math.nan, math.nan] if v is None else [float(x) for x in v], dtype=np.float64)


def grasp_message(types: Mapping[str, Any], grasp: Grasp) -> Any:
    tips = np.asarray(grasp.fingertips, dtype=np.float64).reshape(2, 3)
    margins = getattr(grasp, "margins", None) or {}
    return types[GRASP](
        hand_pose=make_pose(types, grasp.position, grasp.orientation),
        finger_tips=[make_point(types, tips[0]), make_point(types, tips[1])],
        ring_point=make_point(types, grasp.sample), ring_id=int(grasp.ring_id),
        score=float(grasp.score), width=float(getattr(grasp, "width", 0.0)),
        pre_grasp_pose=make_pose(types, pre_grasp_position(grasp), grasp.orientation),
        approach_direction=make_vector3(types, _direction(grasp, "approach",
                                                          np.asarray(grasp.rotation)[:, 0])),
        approach_distance=float(getattr(grasp, "approach_distance", 0.0)),
        retreat_direction=make_vector3(types, _direction(grasp, "retreat", (0.0, 0.0, 1.0))),
        open_width=float(getattr(grasp, "open_width", 0.0)),
        closing_width=float(getattr(grasp, "closing_width", 0.0)),
        hand_model=str(getattr(grasp, "model", "rigid")),
        stroke_open=_stroke(grasp, "open"), stroke_cage=_stroke(grasp, "cage"),
        stroke_grasp=_stroke(grasp, "grasp"),
        cage_kind=str(margins.get("cage_kind", "unknown")),
        cage_margin=_margin(grasp, "cage"), loop_margin=_margin(grasp, "loop"),
        loop_length=_margin(grasp, "loop_length"), clearance=_margin(grasp, "clearance"),
        approach_clearance=_margin(grasp, "approach"),
        enclosure_margin=_margin(grasp, "enclosure"),
        tip_depth_margin=_margin(grasp, "tip_depth"), opening_margin=_margin(grasp, "opening"),
        reach_margin=_margin(grasp, "reach"), table_margin=_margin(grasp, "table"))


def pre_grasp_poses(types: Mapping[str, Any], plan: Plan, header: Any) -> Any:
    """PoseArray of the plan's pre-grasp hand poses (open hand, ``approach_distance`` back along
    -x), in grasp order (best first)."""
    return make_pose_array(types, header, [
        make_pose(types, pre_grasp_position(g), g.orientation) for g in plan.grasps])


# --- moveit_msgs/Grasp (optional) ----------------------------------------------------------------

MOVEIT_GRASP = "moveit_msgs/msg/Grasp"
MOVEIT_GRIPPER_TRANSLATION = "moveit_msgs/msg/GripperTranslation"
JOINT_TRAJECTORY = "trajectory_msgs/msg/JointTrajectory"
JOINT_TRAJECTORY_POINT = "trajectory_msgs/msg/JointTrajectoryPoint"
VECTOR3_STAMPED = "geometry_msgs/msg/Vector3Stamped"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"


def has_moveit(types: Mapping[str, Any]) -> bool:
    """Whether ``types`` can build ``moveit_msgs/msg/Grasp`` (rclpy: moveit_msgs installed)."""
    try:
        types[MOVEIT_GRASP]
        types[MOVEIT_GRIPPER_TRANSLATION]
    except KeyError:
        return False
    return True


def _f64_seq(owner: Any, values: Sequence[float]) -> Any:
    if _is_rosbags(owner):
        return np.asarray(values, dtype=np.float64).copy()
    return array.array("d", [float(v) for v in values])


def joint_names(spec: str) -> list[str]:
    """Joint names from the comma-separated ``moveit.joint_names`` parameter."""
    return [n.strip() for n in str(spec).split(",") if n.strip()]


def _posture(types: Mapping[str, Any], header: Any, names: list[str], positions: Sequence[float],
             seconds: float) -> Any:
    point_cls = types[JOINT_TRAJECTORY_POINT]
    sec = int(seconds)
    point = point_cls(positions=_f64_seq(point_cls, positions), velocities=_f64_seq(point_cls, []),
                      accelerations=_f64_seq(point_cls, []), effort=_f64_seq(point_cls, []),
                      time_from_start=types[DURATION](sec=sec, nanosec=int(round((seconds - sec) * 1e9))
                                                      % 1_000_000_000))
    return types[JOINT_TRAJECTORY](header=copy_header(types, header), joint_names=list(names),
                                   points=[point])


def _translation(types: Mapping[str, Any], header: Any, direction: Sequence[float],
                 desired: float, minimum: float) -> Any:
    vs = types[VECTOR3_STAMPED](header=copy_header(types, header),
                                vector=make_vector3(types, direction))
    return types[MOVEIT_GRIPPER_TRANSLATION](direction=vs, desired_distance=float(desired),
                                             min_distance=float(minimum))


def moveit_grasps(types: Mapping[str, Any], plan: Plan, header: Any, params: Mapping[str, Any],
                  units_per_metre: float = 1.0) -> list[Any]:
    """One ``moveit_msgs/msg/Grasp`` per grasp, in grasp order (best first): ``id`` "grasp_<k>",
    ``grasp_pose`` the hand pose in the input frame, ``pre_grasp_approach`` along the hand's x
    (desired ``approach_distance``, min ``moveit.approach_min_distance``), ``post_grasp_retreat``
    along the grasp's retreat direction (up), ``post_place_retreat`` back out along -x (the
    approach reversed), postures from the ``moveit.*`` joint parameters, ``grasp_quality`` = our
    score. ValueError if the joint names and positions disagree."""
    names = joint_names(params["moveit.joint_names"])
    open_q = list(params["moveit.open_positions"])
    closed_q = list(params["moveit.closed_positions"])
    if not names or len(open_q) != len(names) or len(closed_q) != len(names):
        raise ValueError(f"moveit.joint_names has {len(names)} names but moveit.open_positions "
                         f"{len(open_q)} and moveit.closed_positions {len(closed_q)} values")
    seconds = float(params["moveit.posture_time"])
    out = []
    for k, g in enumerate(plan.grasps):
        x = _direction(g, "approach", np.asarray(g.rotation)[:, 0])
        up = _direction(g, "retreat", (0.0, 0.0, 1.0))
        out.append(types[MOVEIT_GRASP](
            id=f"grasp_{k}",
            pre_grasp_posture=_posture(types, header, names, open_q, seconds),
            grasp_posture=_posture(types, header, names, closed_q, seconds),
            grasp_pose=types[POSE_STAMPED](header=copy_header(types, header),
                                           pose=make_pose(types, g.position, g.orientation)),
            grasp_quality=float(g.score),
            pre_grasp_approach=_translation(types, header, x,
                                            float(getattr(g, "approach_distance", 0.0)),
                                            units_per_metre * float(params["moveit.approach_min_distance"])),
            post_grasp_retreat=_translation(types, header, up, units_per_metre * float(params["moveit.retreat_distance"]),
                                            units_per_metre * float(params["moveit.retreat_min_distance"])),
            post_place_retreat=_translation(types, header, -x,
                                            float(getattr(g, "approach_distance", 0.0)),
                                            units_per_metre * float(params["moveit.approach_min_distance"])),
            max_contact_force=0.0, allowed_touch_objects=[]))
    return out


def caging_plan(types: Mapping[str, Any], plan: Plan | None, header: Any,
                planning_time_s: float | None = None) -> Any:
    """``rope_caging_interfaces/CagingPlan`` of a Plan (``plan=None`` gives an empty one)."""
    if plan is None:
        return types[CAGING_PLAN](header=copy_header(types, header), rings=[], grasps=[],
                                  rejected_grasps=0, rejection_reasons=[],
                                  rejection_counts=_u32_seq(types[CAGING_PLAN], []),
                                  complete=False, planning_time=float(planning_time_s or 0.0))
    t = planning_time(plan) if planning_time_s is None else planning_time_s
    reasons = sorted(dict(getattr(plan, "rejections", {}) or {}).items())
    return types[CAGING_PLAN](
        header=copy_header(types, header),
        rings=[ring_message(types, r) for r in plan.rings],
        grasps=[grasp_message(types, g) for g in plan.grasps],
        rejected_grasps=int(plan.rejected_grasps),
        rejection_reasons=[str(k) for k, _ in reasons],
        rejection_counts=_u32_seq(types[CAGING_PLAN], [int(v) for _, v in reasons]),
        complete=bool(getattr(plan, "complete", True)), planning_time=float(t))


# --- markers -------------------------------------------------------------------------------------

RING_COLOR_SEPARATING = (1.0, 0.55, 0.0, 1.0)  # geometric cage (a waist)
RING_COLOR_HANDLE = (0.0, 0.75, 1.0, 1.0)  # topological cage (around a handle)
RING_COLOR_NONE = (0.5, 0.5, 0.5, 0.6)  # no cage (returned with cage.keep_all)
RING_COLORS = {"geometric": RING_COLOR_SEPARATING, "topological": RING_COLOR_HANDLE,
               "none": RING_COLOR_NONE}
AXIS_COLORS = ((1.0, 0.0, 0.0, 1.0), (0.0, 1.0, 0.0, 1.0), (0.0, 0.0, 1.0, 1.0))
TIP_COLOR = (1.0, 0.0, 1.0, 1.0)
FINGER_COLOR = (0.9, 0.9, 0.2, 1.0)
BEST_COLOR = (1.0, 1.0, 1.0, 1.0)
OBJECT_COLOR = (0.6, 0.6, 0.6, 0.5)


def ring_label(cage: Any, metres_per_unit: float = 1.0) -> str:
    """Short marker text: 'topological', 'geometric +2.2 cm', 'none: unstable'. The cage's
    lengths are in input units, ``metres_per_unit`` metres each."""
    if cage.kind == "topological":
        return "topological"
    if cage.kind == "geometric":
        if cage.margin is None:
            return "geometric"
        return f"geometric +{100 * cage.margin * metres_per_unit:.1f} cm"
    return f"none: {cage.reason}"


def make_marker(types: Mapping[str, Any], header: Any, ns: str, id: int, type: int, *,
                action: int = ADD, points: Sequence[Sequence[float]] = (),
                colors: Sequence[Sequence[float]] = (), color: Sequence[float] = (1, 1, 1, 1),
                scale: Sequence[float] = (1.0, 1.0, 1.0),
                pose: Any = None, text: str = "") -> Any:
    """A ``visualization_msgs/Marker`` with every field given."""
    cls = types[MARKER]
    image = types[COMPRESSED_IMAGE]
    return cls(
        header=copy_header(types, header), ns=str(ns), id=int(id), type=int(type),
        action=int(action),
        pose=pose if pose is not None else make_pose(types, (0.0, 0.0, 0.0)),
        scale=make_vector3(types, scale), color=make_color(types, color),
        lifetime=types[DURATION](sec=0, nanosec=0), frame_locked=False,
        points=[make_point(types, p) for p in points],
        colors=[make_color(types, c) for c in colors],
        texture_resource="",
        texture=image(header=make_header(types), format="", data=_u8_seq(image, b"")),
        uv_coordinates=[], text=str(text), mesh_resource="",
        mesh_file=types[MESH_FILE](filename="", data=_u8_seq(types[MESH_FILE], b"")),
        mesh_use_embedded_materials=False)


def markers(types: Mapping[str, Any], plan: Plan, header: Any, *, line_width: float = 0.002,
            axis_length: float = 0.03, tip_diameter: float = 0.008,
            include_mesh: bool = True, metres_per_unit: float = 1.0) -> Any:
    """MarkerArray for RViz: DELETEALL first, then the object (``object``, TRIANGLE_LIST), rings
    (``rings``, LINE_STRIP, id = ring id; blue topological cage, orange geometric, grey no cage;
    ``ring_labels``, TEXT_VIEW_FACING: kind and margin), each grasp's
    axes (``grasp_axes``, LINE_LIST x red / y green / z blue, id = grasp index), fingers
    (``fingers``, LINE_LIST hand -> tips), finger tips (``finger_tips``, SPHERE_LIST) and the
    best grasp's approach (``best_grasp``, ARROW from the hand to the ring point)."""
    out = [make_marker(types, header, "", 0, ARROW, action=DELETEALL)]
    if plan is None:
        return types[MARKER_ARRAY](markers=out)
    if include_mesh and getattr(plan, "faces", None) is not None and len(plan.faces):
        tri = np.asarray(plan.vertices, dtype=float)[np.asarray(plan.faces)].reshape(-1, 3)
        out.append(make_marker(types, header, "object", 0, TRIANGLE_LIST, points=tri,
                               color=OBJECT_COLOR))
    for ring in plan.rings:
        pts = np.asarray(ring.points, dtype=float).reshape(-1, 3)
        if len(pts) == 0:
            continue
        cage = getattr(ring, "cage", None)
        color = (RING_COLORS.get(cage.kind, RING_COLOR_NONE) if cage is not None else
                 RING_COLOR_SEPARATING if ring.separating else RING_COLOR_HANDLE)
        out.append(make_marker(
            types, header, "rings", int(ring.id), LINE_STRIP, points=np.vstack([pts, pts[:1]]),
            color=color, scale=(line_width, 0.0, 0.0)))
        if cage is not None:
            label = make_marker(types, header, "ring_labels", int(ring.id), TEXT_VIEW_FACING,
                                pose=make_pose(types, pts.max(axis=0)), color=color,
                                scale=(0.0, 0.0, 6 * line_width), text=ring_label(cage, metres_per_unit))
            out.append(label)
    tips_all, fingers = [], []
    for i, g in enumerate(plan.grasps):
        p = np.asarray(g.position, dtype=float)
        R = matrix_from_quaternion(g.orientation)
        axes = []
        for k in range(3):
            axes.extend([p, p + axis_length * R[:, k]])
        out.append(make_marker(types, header, "grasp_axes", i, LINE_LIST, points=axes,
                               colors=[c for c in AXIS_COLORS for _ in range(2)],
                               scale=(line_width, 0.0, 0.0)))
        tips = np.asarray(g.fingertips, dtype=float).reshape(2, 3)
        tips_all.extend(tips)
        fingers.extend([p, tips[0], p, tips[1]])
    if plan.grasps:
        out.append(make_marker(types, header, "fingers", 0, LINE_LIST, points=fingers,
                               color=FINGER_COLOR, scale=(0.5 * line_width, 0.0, 0.0)))
        out.append(make_marker(types, header, "finger_tips", 0, SPHERE_LIST, points=tips_all,
                               color=TIP_COLOR, scale=(tip_diameter,) * 3))
        best = max(plan.grasps, key=lambda g: float(g.score))  # grasps[0] when sorted
        out.append(make_marker(types, header, "best_grasp", 0, ARROW,
                               points=[best.position, best.sample], color=BEST_COLOR,
                               scale=(2 * line_width, 4 * line_width, 6 * line_width)))
    return types[MARKER_ARRAY](markers=out)


# --- service request -----------------------------------------------------------------------------

PLAN_GRASPS_REQUEST = "rope_caging_interfaces/srv/PlanGrasps_Request"


def empty_cloud(types: Mapping[str, Any], header: Any = None) -> Any:
    """A PointCloud2 with no points (the unused input of a PlanGrasps request)."""
    cls = types[POINT_CLOUD2]
    return cls(header=copy_header(types, header) if header is not None else make_header(types),
               height=0, width=0, fields=[], is_bigendian=False, point_step=0, row_step=0,
               data=_u8_seq(cls, b""), is_dense=True)


def plan_grasps_request(types: Mapping[str, Any], header: Any, *,
                        vertices: np.ndarray | None = None, faces: np.ndarray | None = None,
                        points: np.ndarray | None = None,
                        up: Sequence[float] | None = None, max_grasps: int = 0,
                        timeout: float = 0.0) -> Any:
    """A ``PlanGrasps`` request for a mesh (vertices + faces) or a cloud (points); ``timeout``
    [s], 0 = the node's 'planning_timeout'."""
    if (vertices is None) == (points is None):
        raise ValueError("give either vertices and faces or points")
    if vertices is not None:
        mesh = arrays_to_mesh(types, vertices, faces)
        cloud = empty_cloud(types)
    else:
        mesh = types[MESH](triangles=[], vertices=[])
        cloud = points_to_cloud(types, points, header)
    return types[PLAN_GRASPS_REQUEST](
        header=copy_header(types, header), mesh=mesh, cloud=cloud,
        up=make_vector3(types, up if up is not None else (0.0, 0.0, 0.0)),
        max_grasps=int(max_grasps), timeout=float(timeout))
