"""Conversions and interfaces on messages of the rosbags Jazzy typestore, with CDR round trips."""
from __future__ import annotations

import array
import re
import sys
from pathlib import Path
from types import ModuleType, SimpleNamespace

import numpy as np
import pytest

from test_ros_fixtures import circle_ring, make_plan, torus_mesh

from rope_caging.model.errors import InputError
from rope_caging.ros import conversions as C
from rope_caging.ros import interfaces as I

ROOT = Path(__file__).resolve().parents[1]
TS = I.get_typestore()
T = TS.types


def roundtrip(msg, typename):
    """Serialise with CDR and read back (what a bag or the wire does)."""
    return TS.deserialize_cdr(TS.serialize_cdr(msg, typename), typename)


def header(frame="camera", stamp=(12, 345)):
    return C.make_header(T, frame, stamp)


def raw_cloud(points, *, order=("x", "y", "z"), dtype="f4", big=False, point_step=None,
              extra=(), height=1, row_pad=0, datatype=None):
    """A PointCloud2 laid out by hand: fields in ``order`` (plus extra float32 fields such as
    'rgb'), each ``dtype``; optional padding per point and per row; organised if height > 1."""
    pts = np.asarray(points, dtype=np.float64)
    n = len(pts)
    width = n // height
    names = list(order) + list(extra)
    size = np.dtype(dtype).itemsize
    offsets = {name: k * size for k, name in enumerate(names)}
    step = point_step or size * len(names)
    e = ">" if big else "<"
    rec = np.dtype({"names": names, "formats": [e + dtype] * len(names),
                    "offsets": [offsets[nm] for nm in names], "itemsize": step})
    row_step = width * step + row_pad
    buf = bytearray(row_step * height)
    for r in range(height):
        row = np.zeros(width, dtype=rec)
        for k, nm in enumerate("xyz"):
            row[nm] = pts[r * width:(r + 1) * width, k]
        for nm in extra:
            row[nm] = 7.0
        buf[r * row_step:r * row_step + width * step] = row.tobytes()
    code = datatype or (C.FLOAT32 if dtype == "f4" else C.FLOAT64)
    fields = [T[C.POINT_FIELD](name=nm, offset=offsets[nm], datatype=code, count=1)
              for nm in names]
    return T[C.POINT_CLOUD2](header=header(), height=height, width=width, fields=fields,
                             is_bigendian=big, point_step=step, row_step=row_step,
                             data=np.frombuffer(bytes(buf), dtype=np.uint8), is_dense=False)


# --- interfaces ----------------------------------------------------------------------------------

def test_our_types_are_registered_under_ros2_names():
    for name in (I.RING, I.GRASP, I.CAGING_PLAN, I.STAMPED_MESH, I.PLAN_GRASPS_REQUEST,
                 I.PLAN_GRASPS_RESPONSE, I.PLAN_GRASPS_EVENT):
        assert name in T, name
        assert re.fullmatch(r"RIHS01_[0-9a-f]{64}", TS.hash_rihs01(name))
    assert not [k for k in T if "/srv/msg/" in k]  # rosbags' .msg parser default was undone
    req_fields = [f[0] for f in TS.fielddefs[I.PLAN_GRASPS_REQUEST][1]]
    assert req_fields == ["header", "mesh", "cloud", "up", "max_grasps", "timeout"]
    resp = dict(TS.fielddefs[I.PLAN_GRASPS_RESPONSE][1])
    assert resp["plan"][1] == I.CAGING_PLAN  # bare 'CagingPlan' resolved to our msg package
    event = dict(TS.fielddefs[I.PLAN_GRASPS_EVENT][1])
    assert event["request"][1][0][1] == I.PLAN_GRASPS_REQUEST


def test_cmake_lists_every_definition_file():
    cmake = (ROOT / "msg_defs" / "CMakeLists.txt").read_text()
    listed = set(re.findall(r'"((?:msg|srv)/\w+\.(?:msg|srv))"', cmake))
    on_disk = {str(p.relative_to(ROOT / "msg_defs")) for p in (ROOT / "msg_defs").glob("*/*.*")}
    assert listed == on_disk
    assert {f"msg/{m}.msg" for m in I.MESSAGES} | {f"srv/{s}.srv" for s in I.SERVICES} == on_disk
    pkg = (ROOT / "msg_defs" / "package.xml").read_text()
    assert "<name>rope_caging_interfaces</name>" in pkg and 'format="3"' in pkg
    assert "<member_of_group>rosidl_interface_packages</member_of_group>" in pkg


def test_definitions_found_in_an_installed_share(tmp_path, monkeypatch):
    share = tmp_path / "install" / "share" / I.PACKAGE
    for sub in ("msg", "srv"):
        (share / sub).mkdir(parents=True)
        for f in (ROOT / "msg_defs" / sub).iterdir():
            (share / sub / f.name).write_text(f.read_text())
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path / "nothing") + ":" + str(tmp_path / "install"))
    assert share in I.candidate_dirs()
    monkeypatch.setattr(I, "_is_defs_dir", lambda d, real=I._is_defs_dir: real(d) and "msg_defs" not in str(d))
    assert I.find_definitions() == share
    store = I.get_typestore(share, fresh=True)
    assert I.CAGING_PLAN in store.types
    monkeypatch.setenv(I.ENV_DIR, str(share))
    assert I.candidate_dirs()[0] == share


def test_missing_definitions_name_where_they_were_looked_for(monkeypatch, tmp_path):
    monkeypatch.setattr(I, "candidate_dirs", lambda: [tmp_path])
    with pytest.raises(FileNotFoundError, match=str(tmp_path)):
        I.find_definitions()


def test_split_srv():
    req, resp = I.split_srv("int32 a\n---\nbool ok\n")
    assert req.strip() == "int32 a" and resp.strip() == "bool ok"
    with pytest.raises(ValueError):
        I.split_srv("int32 a\n")


def test_service_parts_roundtrip():
    v, f = torus_mesh(nu=8, nv=4)
    req = T[I.PLAN_GRASPS_REQUEST](
        header=header("obj"), mesh=C.arrays_to_mesh(T, v, f),
        cloud=C.points_to_cloud(T, np.zeros((0, 3)), header("")),
        up=C.make_vector3(T, (0, 0, 1)), max_grasps=3, timeout=0.5)
    back = roundtrip(req, I.PLAN_GRASPS_REQUEST)
    assert back.max_grasps == 3 and back.header.frame_id == "obj" and back.timeout == 0.5
    v2, f2 = C.mesh_to_arrays(back.mesh)
    assert np.allclose(v2, v) and (f2 == f).all()


# --- PointCloud2 ---------------------------------------------------------------------------------

PTS = np.array([[0.1, -0.2, 0.3], [1.5, 2.5, -3.5], [0.0, 0.0, 1.0], [-1.0, 0.25, 0.125],
                [2.0, 3.0, 4.0], [5.0, -6.0, 7.0]])


@pytest.mark.parametrize("layout", [
    dict(),
    dict(order=("z", "x", "y")),
    dict(order=("y", "z", "x"), extra=("rgb", "intensity")),
    dict(dtype="f8"),
    dict(big=True),
    dict(big=True, dtype="f8", order=("z", "y", "x")),
    dict(point_step=32),
    dict(point_step=48, dtype="f8", extra=("rgb",)),
    dict(height=2, row_pad=12),
    dict(height=3, row_pad=5, big=True, point_step=20),
])
def test_cloud_layouts(layout):
    cloud = roundtrip(raw_cloud(PTS, **layout), C.POINT_CLOUD2)
    got = C.cloud_to_points(cloud)
    assert got.dtype == np.float64 and got.shape == (len(PTS), 3)
    tol = 1e-12 if layout.get("dtype") == "f8" else 1e-6
    assert np.allclose(got, PTS, atol=tol)


def test_organised_cloud_with_nans_drops_them_and_reports_indices():
    pts = np.arange(24, dtype=float).reshape(8, 3) / 10
    pts[1, 0] = np.nan
    pts[5] = np.inf
    pts[6, 2] = -np.inf
    cloud = roundtrip(raw_cloud(pts, height=2, row_pad=8, point_step=16), C.POINT_CLOUD2)
    assert (cloud.height, cloud.width) == (2, 4)
    got, idx = C.cloud_to_points(cloud, return_index=True)
    assert idx.tolist() == [0, 2, 3, 4, 7]
    assert np.allclose(got, pts[idx], atol=1e-6)


def test_cloud_from_rclpy_like_buffers():
    base = raw_cloud(PTS, order=("z", "y", "x"))
    data = bytes(base.data)
    for buf in (array.array("B", data), data, list(data)):
        msg = SimpleNamespace(**{k: getattr(base, k) for k in (
            "header", "height", "width", "fields", "is_bigendian", "point_step", "row_step",
            "is_dense")}, data=buf)
        assert np.allclose(C.cloud_to_points(msg), PTS, atol=1e-6)


def test_points_to_cloud_roundtrip():
    for f64 in (False, True):
        cloud = roundtrip(C.points_to_cloud(T, PTS, header(), float64=f64), C.POINT_CLOUD2)
        assert cloud.header.frame_id == "camera" and cloud.width == len(PTS)
        assert np.allclose(C.cloud_to_points(cloud), PTS, atol=1e-12 if f64 else 1e-6)


@pytest.mark.parametrize("broken, match", [
    (lambda c: setattr(c, "fields", [f for f in c.fields if f.name != "z"]), "no z field"),
    (lambda c: setattr(c, "fields", []), "no x/y/z field"),
    (lambda c: (setattr(c, "width", 0), setattr(c, "data", np.zeros(0, np.uint8))), "empty"),
    (lambda c: setattr(c, "data", c.data[:-1]), "bytes but"),
    (lambda c: setattr(c, "point_step", 8), "does not fit in point_step"),
    (lambda c: setattr(c.fields[0], "datatype", 42), "unknown datatype 42"),
    (lambda c: setattr(c, "point_step", 0), "point_step 0"),
])
def test_bad_clouds_raise_input_error(broken, match):
    cloud = raw_cloud(PTS)
    broken(cloud)
    with pytest.raises(InputError, match=match):
        C.cloud_to_points(cloud)


def test_organised_cloud_with_too_small_row_step():
    cloud = raw_cloud(PTS, height=2)
    cloud.row_step = cloud.row_step - 4
    with pytest.raises(InputError, match="row_step"):
        C.cloud_to_points(cloud)


def test_all_nan_cloud():
    with pytest.raises(InputError, match="no finite point"):
        C.cloud_to_points(raw_cloud(np.full((4, 3), np.nan)))


def test_integer_fields_are_read_too():
    pts = np.array([[1, 2, 3], [4, 5, 6]], dtype=float)
    cloud = raw_cloud(pts, dtype="i2", datatype=3)
    assert np.allclose(C.cloud_to_points(roundtrip(cloud, C.POINT_CLOUD2)), pts)


# --- shape_msgs/Mesh -----------------------------------------------------------------------------

def test_mesh_roundtrip_through_stamped_mesh():
    v, f = torus_mesh()
    msg = roundtrip(C.make_stamped_mesh(T, header("table", (1, 2)), v, f), I.STAMPED_MESH)
    assert msg.header.frame_id == "table" and (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1, 2)
    v2, f2 = C.mesh_to_arrays(msg.mesh)
    assert v2.dtype == np.float64 and f2.dtype == np.int64
    assert np.array_equal(v2, v) and np.array_equal(f2, f)


def test_mesh_errors():
    v, f = torus_mesh(nu=6, nv=4)
    bad = C.arrays_to_mesh(T, v, f)
    bad.triangles[5].vertex_indices = np.array([0, 1, len(v)], dtype=np.uint32)
    with pytest.raises(InputError, match=rf"triangle 5 refers to vertex {len(v)}.*0\.\.{len(v) - 1}"):
        C.mesh_to_arrays(roundtrip(bad, C.MESH))
    with pytest.raises(InputError, match="no triangles"):
        C.mesh_to_arrays(T[C.MESH](triangles=[], vertices=bad.vertices))
    with pytest.raises(InputError, match="no vertices"):
        C.mesh_to_arrays(T[C.MESH](triangles=[], vertices=[]))
    nan = C.arrays_to_mesh(T, v, f)
    nan.vertices[2].y = float("nan")
    with pytest.raises(InputError, match="non-finite"):
        C.mesh_to_arrays(nan)
    with pytest.raises(InputError):
        C.arrays_to_mesh(T, v, f + len(v))


# --- plan -> messages ----------------------------------------------------------------------------

def _xyz(p):
    return np.array([p.x, p.y, p.z])


def _q(o):
    return np.array([o.x, o.y, o.z, o.w])


def test_hand_poses_and_finger_tips():
    plan = make_plan(n_rings=2, grasps_per_ring=2)
    hp = roundtrip(C.hand_poses(T, plan, header("obj", (5, 6))), C.POSE_ARRAY)
    ft = roundtrip(C.finger_tips(T, plan, header("obj", (5, 6))), C.POSE_ARRAY)
    assert hp.header.frame_id == "obj" and (ft.header.stamp.sec, ft.header.stamp.nanosec) == (5, 6)
    assert len(hp.poses) == len(plan.grasps) == 4 and len(ft.poses) == 8
    for i, g in enumerate(plan.grasps):
        q = _q(hp.poses[i].orientation)
        assert np.isclose(np.linalg.norm(q), 1.0, atol=1e-12)  # grasp 1 had a |q| = 2 input
        assert np.allclose(C.matrix_from_quaternion(q), g.rotation, atol=1e-9)
        assert np.allclose(_xyz(hp.poses[i].position), g.position)
        for k in range(2):
            tip = ft.poses[2 * i + k]
            assert np.allclose(_xyz(tip.position), g.fingertips[k])
            assert np.allclose(_q(tip.orientation), q)


def test_quaternion_matrix_roundtrip():
    from scipy.spatial.transform import Rotation

    for R in Rotation.random(50, random_state=1).as_matrix():
        q = C.quaternion_from_matrix(R)
        assert np.isclose(np.linalg.norm(q), 1.0) and q[3] >= 0
        assert np.allclose(C.matrix_from_quaternion(q), R, atol=1e-9)
    with pytest.raises(ValueError):
        C.unit_quaternion([0, 0, 0, 0])


def test_ring_sample_poses():
    plan = make_plan(n_rings=2)
    msg = roundtrip(C.ring_sample_poses(T, plan, header(), 8), C.POSE_ARRAY)
    assert len(msg.poses) == 16
    for k, ring in enumerate(plan.rings):
        radius = np.linalg.norm(ring.points[0, :2])
        for pose in msg.poses[8 * k:8 * k + 8]:
            p = _xyz(pose.position)
            R = C.matrix_from_quaternion(_q(pose.orientation))
            assert np.isclose(p[2], ring.points[0, 2])
            assert np.isclose(np.linalg.norm(p[:2]), radius, rtol=0.02)  # on the polyline
            inward = -np.array([p[0], p[1], 0]) / np.linalg.norm(p[:2])
            assert np.dot(R[:, 0], inward) > 0.99  # x along the inward normal
            assert abs(R[2, 1]) < 1e-6  # y along the (horizontal) ring
            assert np.isclose(np.linalg.det(R), 1.0)
        spacing = np.linalg.norm(np.diff([_xyz(p.position) for p in msg.poses[8 * k:8 * k + 8]],
                                         axis=0), axis=1)
        assert spacing.std() < 0.05 * spacing.mean()  # evenly by arc length


def test_caging_plan_message_roundtrip():
    plan = make_plan(n_rings=3, grasps_per_ring=2, rejected=7)
    msg = roundtrip(C.caging_plan(T, plan, header("obj"), 0.25), I.CAGING_PLAN)
    assert msg.header.frame_id == "obj" and msg.rejected_grasps == 7
    assert np.isclose(msg.planning_time, 0.25)
    assert [r.id for r in msg.rings] == [0, 1, 2]
    r0 = msg.rings[0]
    assert len(r0.points) == len(r0.normals) == len(plan.rings[0].points)
    assert np.allclose(_xyz(r0.normals[3]), plan.rings[0].normals[3])
    assert r0.separating and not msg.rings[1].separating and r0.support == 3
    assert np.isclose(r0.length, plan.rings[0].length)
    assert np.isclose(r0.initial_length, plan.rings[0].initial_length)
    # the cage certificate: kind, escape length, margin (+inf when topological), stability
    r1, r2 = msg.rings[1], msg.rings[2]
    assert (r0.cage_kind, r1.cage_kind, r2.cage_kind) == ("geometric", "topological", "none")
    assert np.isclose(r0.margin, 0.02) and np.isclose(r0.escape_length, plan.rings[0].length + 0.02)
    assert r0.stable and not r2.stable
    assert np.isinf(r1.escape_length) and np.isinf(r1.margin) and r1.margin > 0
    assert np.isclose(r2.margin, 0.0)
    assert len(msg.grasps) == 6
    g, src = msg.grasps[1], plan.grasps[1]
    assert g.ring_id == src.ring_id and np.isclose(g.score, src.score)
    assert np.allclose(_xyz(g.finger_tips[1]), src.fingertips[1])
    assert np.allclose(_xyz(g.ring_point), src.sample)
    assert np.isclose(np.linalg.norm(_q(g.hand_pose.orientation)), 1.0)
    empty = roundtrip(C.caging_plan(T, None, header()), I.CAGING_PLAN)
    assert empty.rings == [] and empty.grasps == []
    assert list(empty.rejection_reasons) == [] and len(empty.rejection_counts) == 0
    assert np.isclose(C.planning_time(plan), 0.03)


def test_caging_plan_counts_rejections_by_reason_and_says_if_complete():
    plan = make_plan(n_rings=1, grasps_per_ring=1, rejected=7)
    plan.rejections = {"palm_collision": 2, "finger_collision": 4, "tips_cross": 1}
    assert msg_complete(plan) is True
    plan.complete = False
    msg = roundtrip(C.caging_plan(T, plan, header("obj")), I.CAGING_PLAN)
    assert msg.complete is False
    by_reason = dict(zip(msg.rejection_reasons, [int(c) for c in msg.rejection_counts]))
    assert by_reason == plan.rejections
    assert sum(by_reason.values()) == msg.rejected_grasps


def msg_complete(plan):
    return roundtrip(C.caging_plan(T, plan, header("obj")), I.CAGING_PLAN).complete


def test_markers():
    plan = make_plan(n_rings=2, grasps_per_ring=3)
    msg = roundtrip(C.markers(T, plan, header("obj")), C.MARKER_ARRAY)
    ms = msg.markers
    assert ms[0].action == C.DELETEALL
    assert all(m.header.frame_id == "obj" for m in ms)
    keys = [(m.ns, m.id) for m in ms]
    assert len(set(keys)) == len(keys)
    rings = [m for m in ms if m.ns == "rings"]
    assert [m.id for m in rings] == [0, 1] and all(m.type == C.LINE_STRIP for m in rings)
    assert len(rings[0].points) == len(plan.rings[0].points) + 1  # closed strip
    assert np.allclose(_xyz(rings[0].points[0]), _xyz(rings[0].points[-1]))
    # coloured by cage kind, labelled with kind and margin
    for m, kind in zip(rings, ("geometric", "topological")):
        assert np.allclose([m.color.r, m.color.g, m.color.b], C.RING_COLORS[kind][:3], atol=1e-6)
    labels = {m.id: m.text for m in ms if m.ns == "ring_labels"}
    assert labels == {0: "geometric +2.0 cm", 1: "topological"}
    assert all(m.type == C.TEXT_VIEW_FACING for m in ms if m.ns == "ring_labels")
    axes = [m for m in ms if m.ns == "grasp_axes"]
    assert len(axes) == 6 and all(m.type == C.LINE_LIST and len(m.points) == 6 for m in axes)
    ax = axes[0]
    x_dir = _xyz(ax.points[1]) - _xyz(ax.points[0])
    assert np.allclose(x_dir / np.linalg.norm(x_dir), plan.grasps[0].rotation[:, 0])
    assert (ax.colors[0].r, ax.colors[0].g) == (1.0, 0.0)
    tips = [m for m in ms if m.ns == "finger_tips"]
    assert len(tips) == 1 and tips[0].type == C.SPHERE_LIST and len(tips[0].points) == 12
    obj = [m for m in ms if m.ns == "object"]
    assert len(obj) == 1 and obj[0].type == C.TRIANGLE_LIST and len(obj[0].points) == 12
    for m in ms:
        assert np.isclose(np.linalg.norm(_q(m.pose.orientation)), 1.0)
    none = C.markers(T, plan, header(), include_mesh=False)
    assert not [m for m in none.markers if m.ns == "object"]
    assert len(C.markers(T, None, header()).markers) == 1


# --- rclpy-style construction ----------------------------------------------------------------------

class _StrictMsg:
    """Stands in for an rclpy message class: keyword-only, not a dataclass."""

    def __init__(self, **kwargs):
        self.__dict__.update(kwargs)


class _Types(dict):
    def __missing__(self, name):
        cls = type(name.rsplit("/", 1)[-1], (_StrictMsg,), {"__msgtype__": name})
        self[name] = cls
        return cls


def _walk(obj, path="msg"):
    """Yield (path, value) for every leaf; rclpy's C conversion takes exact Python types."""
    if isinstance(obj, _StrictMsg):
        for k, v in obj.__dict__.items():
            yield from _walk(v, f"{path}.{k}")
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _walk(v, f"{path}[{i}]")
    else:
        yield path, obj


def test_builders_give_rclpy_exact_python_types():
    types = _Types()
    plan = make_plan()
    msgs = [C.hand_poses(types, plan, header()), C.finger_tips(types, plan, header()),
            C.ring_sample_poses(types, plan, header(), 4), C.caging_plan(types, plan, header()),
            C.markers(types, plan, header()), C.points_to_cloud(types, PTS, header()),
            C.make_stamped_mesh(types, header(), *torus_mesh(nu=4, nv=3)),
            C.plan_grasps_request(types, header(), vertices=PTS[:3], faces=[[0, 1, 2]],
                                  up=(0, 0, 1), max_grasps=2),
            C.plan_grasps_request(types, header(), points=PTS)]
    for msg in msgs:
        for path, v in _walk(msg):
            ok = type(v) in (float, int, bool, str, array.array) or (
                isinstance(v, np.ndarray) and (path.endswith("vertex_indices")  # fixed-size
                                               or ".stroke_" in path))
            assert ok, f"{path}: {type(v).__name__}"
    cloud = msgs[5]
    assert isinstance(cloud.data, array.array) and cloud.data.typecode == "B"
    assert np.allclose(C.cloud_to_points(cloud), PTS, atol=1e-6)


def test_rclpy_types_mapping_imports_lazily(monkeypatch):
    msg_mod, srv_mod = ModuleType("fake_msgs.msg"), ModuleType("fake_msgs.srv")
    msg_mod.Thing = type("Thing", (), {})
    srv_mod.Ask = SimpleNamespace(Request=type("Req", (), {}), Response=type("Resp", (), {}))
    monkeypatch.setitem(sys.modules, "fake_msgs", ModuleType("fake_msgs"))
    monkeypatch.setitem(sys.modules, "fake_msgs.msg", msg_mod)
    monkeypatch.setitem(sys.modules, "fake_msgs.srv", srv_mod)
    types = C.RclpyTypes()
    assert types["fake_msgs/msg/Thing"] is msg_mod.Thing
    assert types["fake_msgs/Thing"] is msg_mod.Thing
    assert types["fake_msgs/srv/Ask_Request"] is srv_mod.Ask.Request
    assert types["fake_msgs/srv/Ask_Response"] is srv_mod.Ask.Response
    with pytest.raises(KeyError):
        types["fake_msgs/msg/Missing"]
    with pytest.raises(KeyError):
        types["no_such_pkg_xyz/msg/Thing"]
