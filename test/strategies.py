"""Fuzz cases shared by test/test_fuzz.py (hypothesis) and bench/fuzz.py (a plain random
generator for volume): bad PointCloud2 layouts and bytes, bad meshes, parameters, service
requests, damaged rosbag2 bags and small broken meshes for whole plans.

Every builder takes a :class:`Draw` (the few choices a case needs) so that the same builder runs
under hypothesis (:class:`HypothesisDraw`, shrinkable) and under ``random.Random``
(:class:`RandomDraw`, fast). A builder returns a :class:`Case`: the input, and where the input is
honest, the answer an independent decoder expects. ``check_*`` functions run one case through
the project's code and raise :class:`Crash` for anything but a result or a clear error
(RopeCagingError, BagError), or for a result that breaks a stated property.
"""
from __future__ import annotations

import array
import copy
import itertools
import math
import random
import signal
import tempfile
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Protocol, Sequence

import numpy as np
from helpers import ListLogger

from rope_caging.model.errors import ParameterError, RopeCagingError
from rope_caging.model.params import SPEC_BY_NAME, SPECS, Params
from rope_caging.ros import conversions as C
from rope_caging.ros import interfaces as I
from rope_caging.service import planning as L
from rope_caging.kernels import warmup_mesh

TS = I.get_typestore()
T = TS.types

SPECIAL_FLOATS = (math.nan, math.inf, -math.inf, 0.0, -0.0, 1e308, -1e308, 5e-324, 1e-300,
                  3.4e38, -3.4e38, 1e20, 1e-20)
UINT32_MAX = 2 ** 32 - 1


class Crash(AssertionError):
    """A case ended in something other than a result or a clear error."""


class Hang(Exception):
    """A case ran past its time limit."""


# --- choices --------------------------------------------------------------------------------------

class Draw(Protocol):
    def int(self, lo: int, hi: int) -> int: ...          # inclusive
    def float(self, lo: float, hi: float) -> float: ...  # finite
    def flag(self, p: float = 0.5) -> bool: ...           # False is the honest / simple choice
    def pick(self, seq: Sequence[Any]) -> Any: ...
    def bytes(self, n: int) -> bytes: ...
    def floats(self, n: int, lo: float, hi: float) -> np.ndarray: ...
    def perm(self, seq: Sequence[Any]) -> list[Any]: ...


class RandomDraw:
    """Choices from ``random.Random`` and numpy's generator; ``flag(p)`` is true with chance p."""

    def __init__(self, seed: int) -> None:
        self.r = random.Random(seed)
        self.g = np.random.default_rng(seed)

    def int(self, lo: int, hi: int) -> int:
        return self.r.randint(lo, hi)

    def float(self, lo: float, hi: float) -> float:
        return self.r.uniform(lo, hi)

    def flag(self, p: float = 0.5) -> bool:
        return self.r.random() < p

    def pick(self, seq: Sequence[Any]) -> Any:
        return seq[self.r.randrange(len(seq))]

    def bytes(self, n: int) -> bytes:
        return self.r.randbytes(n)

    def floats(self, n: int, lo: float, hi: float) -> np.ndarray:
        return self.g.uniform(lo, hi, n)

    def perm(self, seq: Sequence[Any]) -> list[Any]:
        out = list(seq)
        self.r.shuffle(out)
        return out


class HypothesisDraw:
    """Choices drawn by hypothesis (``draw`` of ``st.composite`` or ``st.data()``); shrinking
    goes towards small numbers, the first item of a pick and ``flag() == False``."""

    def __init__(self, draw: Callable[[Any], Any]) -> None:
        from hypothesis import strategies as st

        self.d, self.st = draw, st

    def int(self, lo: int, hi: int) -> int:
        return self.d(self.st.integers(lo, hi))

    def float(self, lo: float, hi: float) -> float:
        return self.d(self.st.floats(lo, hi, allow_nan=False, allow_infinity=False))

    def flag(self, p: float = 0.5) -> bool:
        return self.d(self.st.booleans())

    def pick(self, seq: Sequence[Any]) -> Any:
        return self.d(self.st.sampled_from(list(seq)))

    def bytes(self, n: int) -> bytes:
        return self.d(self.st.binary(min_size=n, max_size=n))

    def floats(self, n: int, lo: float, hi: float) -> np.ndarray:
        f = self.st.floats(lo, hi, allow_nan=False, allow_infinity=False)
        return np.array(self.d(self.st.lists(f, min_size=n, max_size=n)), dtype=np.float64)

    def perm(self, seq: Sequence[Any]) -> list[Any]:
        return list(self.d(self.st.permutations(list(seq))))


@dataclass
class Case:
    """One fuzz input. ``expect`` is what an honest input must give (None: only 'a result or a
    clear error' is required); ``notes`` say what was done to the input."""

    kind: str
    value: Any
    expect: Any = None
    notes: list[str] = field(default_factory=list)
    params: dict[str, Any] = field(default_factory=dict)  # planner parameter overrides

    def describe(self) -> str:
        return f"{self.kind}: {', '.join(self.notes) or 'honest'}"


def _header(d: Draw) -> Any:
    frame = d.pick(["", "obj", "camera_link", "ü/ñ frame", "x" * 300])
    sec = d.pick([0, 1, 1_700_000_000, 2 ** 31 - 1, d.int(0, 2 ** 31 - 1)])
    nsec = d.pick([0, 999_999_999, d.int(0, 999_999_999)])
    return C.make_header(T, frame, (sec, nsec))


def _u8(data: bytes, how: str) -> Any:
    if how == "ndarray":
        return np.frombuffer(data, dtype=np.uint8).copy()
    if how == "bytes":
        return data
    if how == "array":
        return array.array("B", data)
    return list(data)


# --- PointCloud2 ----------------------------------------------------------------------------------

XYZ_TYPES = (7, 7, 7, 8, 8, 1, 2, 3, 4, 5, 6)
EXTRA_FIELDS = ("intensity", "rgb", "ring", "t", "normal_x")


def _typed(values: np.ndarray, code: str) -> np.ndarray:
    """``values`` as PointField type ``code`` the way a sensor would store them."""
    dt = np.dtype(code)
    if dt.kind == "f":
        with np.errstate(over="ignore", invalid="ignore"):
            return values.astype(dt)
    info = np.iinfo(dt)
    v = np.nan_to_num(values, nan=0.0, posinf=info.max, neginf=info.min)
    return np.clip(np.round(v), info.min, info.max).astype(dt)


def cloud_case(d: Draw, max_points: int = 48) -> Case:
    """A PointCloud2: any field order, datatypes, endianness, padding, organised or not, with
    NaN/inf values; sometimes with lies in its layout or bytes (then ``expect`` is None)."""
    notes: list[str] = []
    names = ["x", "y", "z"] + [EXTRA_FIELDS[i] for i in range(d.int(0, 2))]
    names = d.perm(names)
    types = [d.pick(XYZ_TYPES) if n in "xyz" else d.int(1, 8) for n in names]
    big = d.flag()
    endian = ">" if big else "<"
    offsets, pos = [], 0
    for t in types:
        size = np.dtype(C.POINT_FIELD_DTYPES[t]).itemsize
        if d.flag(0.3):
            pos += d.int(1, 4)  # padding between fields
        offsets.append(pos)
        pos += size
    point_step = pos + (d.int(1, 8) if d.flag(0.3) else 0)
    height = d.pick([1, 1, 1, 2, 3, 4])
    width = d.int(0, max(max_points // height, 0))
    n = width * height
    row_pad = d.int(1, 8) if d.flag(0.3) else 0
    row_step = width * point_step + row_pad

    values = d.floats(n * len(names), -10.0, 10.0).reshape(n, len(names))
    if n and d.flag(0.4):
        for _ in range(d.int(1, 4)):
            values[d.int(0, n - 1), d.int(0, len(names) - 1)] = d.pick(SPECIAL_FLOATS)
        notes.append("special values")
    fmt = [endian + C.POINT_FIELD_DTYPES[t] for t in types]
    dtype = np.dtype({"names": names, "formats": fmt, "offsets": offsets, "itemsize": point_step})
    grid = np.zeros(n, dtype=dtype)
    typed = {}
    for i, name in enumerate(names):
        typed[name] = _typed(values[:, i], C.POINT_FIELD_DTYPES[types[i]])
        grid[name] = typed[name]
    rows = grid.tobytes()
    data = b"".join(rows[r * width * point_step:(r + 1) * width * point_step] + bytes(row_pad)
                    for r in range(height))
    if height == 1 and d.flag(0.2):
        row_step = 0  # many drivers leave it unset for unorganised clouds
        notes.append("row_step 0")
    xyz = np.column_stack([typed[k].astype(np.float64) for k in "xyz"]) if n else np.zeros((0, 3))
    expect = xyz[np.isfinite(xyz).all(axis=1)]
    fields = [T[C.POINT_FIELD](name=nm, offset=o, datatype=t, count=1)
              for nm, o, t in zip(names, offsets, types)]

    # lies: each breaks the honest answer (except trailing bytes)
    lie = False
    if d.flag(0.1):
        fields = [f for f in fields if f.name != d.pick("xyz")]
        notes.append("missing a coordinate field")
        lie = True
    if d.flag(0.05):
        fields.append(T[C.POINT_FIELD](name=d.pick("xyz"), offset=d.int(0, point_step),
                                       datatype=d.pick(XYZ_TYPES), count=1))
        notes.append("duplicate field name")
        # the first field of a name counts (documented), so the answer stays
    if d.flag(0.1):
        f = d.pick(fields) if fields else None
        if f is not None:
            f.offset = d.pick([d.int(0, point_step + 8), UINT32_MAX, point_step])
            notes.append(f"offset of {f.name} = {f.offset}")
            lie = True
    if d.flag(0.1):
        f = d.pick(fields) if fields else None
        if f is not None:
            f.datatype = d.pick([0, 9, 255, d.int(1, 8)])
            notes.append(f"datatype of {f.name} = {f.datatype}")
            lie = True
    if d.flag(0.1):
        point_step = d.pick([0, 1, point_step - 1, point_step + 1, d.int(0, 64), UINT32_MAX])
        notes.append(f"point_step {point_step}")
        lie = True
    if d.flag(0.1):
        row_step = d.pick([0, 1, max(row_step - 1, 0), row_step + 7, d.int(0, 512), UINT32_MAX])
        notes.append(f"row_step {row_step}")
        lie = True
    if d.flag(0.1):
        width = d.pick([0, width + 1, max(width - 1, 0), d.int(0, 100), UINT32_MAX])
        notes.append(f"width {width}")
        lie = True
    if d.flag(0.1):
        height = d.pick([0, height + 1, max(height - 1, 0), d.int(0, 10), UINT32_MAX])
        notes.append(f"height {height}")
        lie = True
    if d.flag(0.1):
        big = not big
        notes.append("endianness flipped")
        lie = True
    if data and d.flag(0.1):
        data = data[:d.int(0, len(data) - 1)]
        notes.append(f"truncated to {len(data)} bytes")
        lie = True
    if d.flag(0.1):
        data = data + d.bytes(d.int(1, 16))
        notes.append("trailing bytes")
    if data and d.flag(0.1):
        data = d.bytes(len(data))
        notes.append("random bytes")
        lie = True
    how = d.pick(["ndarray", "ndarray", "bytes", "array", "list"])
    msg = T[C.POINT_CLOUD2](header=_header(d), height=height, width=width, fields=fields,
                            is_bigendian=big, point_step=point_step, row_step=row_step,
                            data=_u8(data, how), is_dense=d.flag())
    return Case("cloud", msg, None if lie else expect, notes)


def check_cloud(case: Case) -> np.ndarray | None:
    """cloud_to_points gives finite (N, 3) points (exactly the encoded ones for an honest
    cloud) or an InputError."""
    try:
        pts, idx = C.cloud_to_points(case.value, return_index=True)
    except RopeCagingError:
        if case.expect is not None and len(case.expect):
            raise Crash(f"honest cloud refused ({case.describe()})") from None
        return None
    except Exception as exc:  # noqa: BLE001
        raise Crash(f"cloud_to_points: {type(exc).__name__}: {exc} ({case.describe()})") from exc
    msg = case.value
    if pts.dtype != np.float64 or pts.ndim != 2 or pts.shape[1] != 3 or not len(pts):
        raise Crash(f"points of shape {pts.shape} {pts.dtype} ({case.describe()})")
    if not np.isfinite(pts).all():
        raise Crash(f"non-finite point returned ({case.describe()})")
    if len(idx) != len(pts) or (len(idx) and (idx.min() < 0 or idx.max() >= msg.width * msg.height)):
        raise Crash(f"indices do not match the points ({case.describe()})")
    if case.expect is not None:
        if case.expect.shape != pts.shape or not np.array_equal(case.expect, pts):
            raise Crash(f"honest cloud decoded wrongly ({case.describe()})")
    return pts


# --- shape_msgs/Mesh ------------------------------------------------------------------------------

def tetrahedron(s: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float) * s
    return v, np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])


def cube(s: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    v = np.array(list(itertools.product([0, 1], repeat=3)), dtype=float) * s
    f = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return v, f


def octahedron(s: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    v = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]]) * s
    f = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5],
                  [0, 3, 5]])
    return v.astype(float) + s, f


def small_torus(nu: int, nv: int, upright: bool = True) -> tuple[np.ndarray, np.ndarray]:
    v, f = warmup_mesh(nu=nu, nv=nv)
    if not upright:
        v = v[:, [0, 2, 1]]
        f = f[:, [0, 2, 1]]  # the swap of axes mirrors: keep the orientation outward
    return v, f


BASE_MESHES: dict[str, Callable[[], tuple[np.ndarray, np.ndarray]]] = {
    "tetrahedron": tetrahedron,
    "cube": cube,
    "octahedron": octahedron,
    "torus8x4": lambda: small_torus(8, 4),
    "torus12x6": lambda: small_torus(12, 6),
    "torus16x8_flat": lambda: small_torus(16, 8, upright=False),
    "torus24x12": lambda: small_torus(24, 12),
}
_BASE_CACHE: dict[str, tuple[np.ndarray, np.ndarray]] = {}


def base_mesh(name: str) -> tuple[np.ndarray, np.ndarray]:
    if name not in _BASE_CACHE:
        _BASE_CACHE[name] = BASE_MESHES[name]()
    v, f = _BASE_CACHE[name]
    return v.copy(), f.copy()


def broken_mesh(d: Draw, max_faces: int = 600) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """A small mesh (tetrahedron, cube, tori, or a random triangle soup) with some of: jitter,
    scale, far translation, holes, flipped / duplicate / degenerate faces, a second component,
    split or collapsed vertices. Coordinates stay finite; indices stay in range."""
    notes: list[str] = []
    if d.flag(0.15):
        nv = d.int(3, 40)
        v = d.floats(nv * 3, -0.05, 0.05).reshape(nv, 3)
        f = np.array([[d.int(0, nv - 1) for _ in range(3)] for _ in range(d.int(1, 60))])
        notes.append(f"soup {nv}v {len(f)}f")
    else:
        name = d.pick(list(BASE_MESHES))
        v, f = base_mesh(name)
        notes.append(name)
    edge = float(np.ptp(v, axis=0).max()) / max(len(v) ** 0.5, 1.0)
    if d.flag(0.3):
        v = v + d.floats(v.size, -0.3, 0.3).reshape(v.shape) * edge
        notes.append("jitter")
    if d.flag(0.2):
        a, b, c = d.float(-math.pi, math.pi), d.float(-math.pi, math.pi), d.float(-math.pi, math.pi)
        R = _rotation(a, b, c)
        v = v @ R.T
        notes.append("rotated")
    if d.flag(0.15):
        s = d.pick([1e-3, 1e3, 1e-6, 1e6, 0.1, 10.0])
        v = v * s
        notes.append(f"scaled {s:g}")
    if d.flag(0.1):
        t = d.pick([1.0, 1e3, 1e6, 1e9, -1e5])
        v = v + t
        notes.append(f"translated {t:g}")
    if len(f) > 1 and d.flag(0.15):
        k = d.int(1, max(1, len(f) // 4))
        drop = {d.int(0, len(f) - 1) for _ in range(k)}
        f = np.array([t for i, t in enumerate(f.tolist()) if i not in drop]).reshape(-1, 3)
        notes.append(f"{len(drop)} faces removed")
    if len(f) and d.flag(0.15):
        for _ in range(d.int(1, 3)):
            i = d.int(0, len(f) - 1)
            f[i] = f[i][::-1]
        notes.append("flipped faces")
    if len(f) and d.flag(0.15):
        dup = [f[d.int(0, len(f) - 1)] for _ in range(d.int(1, 3))]
        f = np.vstack([f] + dup)
        notes.append("duplicate faces")
    if len(f) and d.flag(0.15):
        deg = []
        for _ in range(d.int(1, 3)):
            t = f[d.int(0, len(f) - 1)].copy()
            t[d.int(0, 2)] = t[d.int(0, 2)]
            deg.append(t)
        f = np.vstack([f] + deg)
        notes.append("degenerate faces")
    if d.flag(0.1):
        shift = np.array([3 * float(np.ptp(v[:, 0])) + 0.01, 0.0, 0.0])
        f = np.vstack([f, f + len(v)])
        v = np.vstack([v, v * d.pick([1.0, 0.5, 1.0 + 1e-9]) + shift])
        notes.append("second component")
    if len(f) and d.flag(0.1):
        i = d.int(0, len(f) - 1)
        k = d.int(0, 2)
        v = np.vstack([v, v[f[i, k]]])
        f[i, k] = len(v) - 1
        notes.append("split vertex")
    if len(v) > 1 and d.flag(0.1):
        a, b = d.int(0, len(v) - 1), d.int(0, len(v) - 1)
        v[a] = v[b]
        notes.append("collapsed vertex")
    if len(f) > max_faces:
        f = f[:max_faces]
        notes.append(f"cut to {max_faces} faces")
    return np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64).reshape(-1, 3), notes


def _rotation(a: float, b: float, c: float) -> np.ndarray:
    ca, sa, cb, sb, cc, sc = math.cos(a), math.sin(a), math.cos(b), math.sin(b), math.cos(c), math.sin(c)
    Rz = np.array([[ca, -sa, 0], [sa, ca, 0], [0, 0, 1]])
    Ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    Rx = np.array([[1, 0, 0], [0, cc, -sc], [0, sc, cc]])
    return Rz @ Ry @ Rx


def mesh_msg(vertices: np.ndarray, faces: Sequence[Sequence[int]], how: str = "ndarray") -> Any:
    """shape_msgs/Mesh with index triples as uint32 arrays (rosbags), lists or array.array."""
    def idx(t: Sequence[int]) -> Any:
        if how == "ndarray":
            return np.array(t, dtype=np.uint32)
        if how == "array":
            return array.array("I", t)
        return list(t)

    return T[C.MESH](triangles=[T[C.MESH_TRIANGLE](vertex_indices=idx(t)) for t in faces],
                     vertices=[T[C.POINT](x=float(p[0]), y=float(p[1]), z=float(p[2]))
                               for p in np.asarray(vertices, dtype=float).reshape(-1, 3)])


def mesh_case(d: Draw, stamped: bool | None = None) -> Case:
    """A shape_msgs/Mesh or StampedMesh, broken (see :func:`broken_mesh`) and sometimes with
    indices out of range (past the end, 2**32-1, negative), NaN/inf/huge coordinates, no
    vertices or no triangles; ``expect`` = the arrays mesh_to_arrays must give, or None."""
    v, f, notes = broken_mesh(d, max_faces=80)
    bad = False
    faces = f.tolist()
    how = d.pick(["ndarray", "ndarray", "array", "list"])
    if faces and d.flag(0.1):
        i, k = d.int(0, len(faces) - 1), d.int(0, 2)
        faces[i][k] = d.pick([len(v), len(v) + 7, UINT32_MAX, -1, -(2 ** 31)])
        if faces[i][k] < 0 and how != "list":
            how = "list"  # uint32 cannot hold it; a duck-typed source can
        notes.append(f"index {faces[i][k]}")
        bad = True
    if len(v) and d.flag(0.1):
        for _ in range(d.int(1, 3)):
            v[d.int(0, len(v) - 1), d.int(0, 2)] = d.pick(SPECIAL_FLOATS)
        notes.append("special coordinates")
        if not np.isfinite(v).all():
            bad = True
    if d.flag(0.05):
        v = v[:0]
        notes.append("no vertices")
        bad = True
    if d.flag(0.05):
        faces = []
        notes.append("no triangles")
        bad = True
    msg = mesh_msg(v, faces, how)
    if faces and d.flag(0.03):
        t = msg.triangles[d.int(0, len(faces) - 1)]
        t.vertex_indices = d.pick([[0, 1], [0, 1, 2, 3], []])
        notes.append(f"index list of length {len(t.vertex_indices)}")
        bad = True
    expect = None if bad else (v, np.asarray(faces, dtype=np.int64).reshape(-1, 3))
    stamped = d.flag() if stamped is None else stamped
    if stamped:
        msg = T[C.STAMPED_MESH](header=_header(d), mesh=msg)
    return Case("stamped_mesh" if stamped else "mesh", msg, expect, notes)


def check_mesh(case: Case) -> tuple[np.ndarray, np.ndarray] | None:
    """mesh_to_arrays gives the mesh's finite arrays with indices in range, or an InputError."""
    mesh = case.value.mesh if case.kind == "stamped_mesh" else case.value
    try:
        v, f = C.mesh_to_arrays(mesh)
    except RopeCagingError:
        if case.expect is not None:
            raise Crash(f"honest mesh refused ({case.describe()})") from None
        return None
    except Exception as exc:  # noqa: BLE001
        raise Crash(f"mesh_to_arrays: {type(exc).__name__}: {exc} ({case.describe()})") from exc
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
        raise Crash(f"arrays of shapes {v.shape}, {f.shape} ({case.describe()})")
    if not np.isfinite(v).all() or (len(f) and (f.min() < 0 or f.max() >= len(v))):
        raise Crash(f"bad arrays accepted ({case.describe()})")
    if case.expect is not None:
        ev, ef = case.expect
        if not (np.array_equal(ev, v) and np.array_equal(ef, f)):
            raise Crash(f"honest mesh converted wrongly ({case.describe()})")
    return v, f


# --- parameters -----------------------------------------------------------------------------------

def _param_value(d: Draw, spec: Any) -> tuple[Any, str]:
    """A value for ``spec``: valid, out of range, non-finite or of a wrong type."""
    kind = spec.kind
    lo = spec.min if spec.min is not None else -1e3
    hi = spec.max if spec.max is not None else 1e3
    how = d.pick(["default", "valid", "low", "high", "nan", "inf", "huge_int", "str", "none",
                  "bool", "list", "dict", "numpy", "array", "float_for_int", "nested"])
    if how == "default":
        v: Any = copy.deepcopy(spec.default)
    elif how == "valid":
        if kind is bool:
            v = d.flag()
        elif kind is int:
            v = d.int(int(lo), int(min(hi, 10 ** 7)))
        elif kind is float:
            v = d.float(float(lo), float(hi))
        elif kind is str:
            v = d.pick(spec.choices) if spec.choices else d.pick(["", "obj", "a/b"])
        else:
            v = [d.float(float(lo), float(hi)) for _ in range(spec.length or d.int(0, 4))]
    elif how == "low":
        v = lo - d.pick([1e-9, 1, 1e6]) if kind is not int else int(lo) - d.int(1, 10)
        v = [v] * (spec.length or 1) if kind is list else v
    elif how == "high":
        v = hi + d.pick([1e-9, 1, 1e6]) if kind is not int else int(hi) + d.int(1, 10)
        v = [v] * (spec.length or 1) if kind is list else v
    elif how == "nan":
        v = [math.nan] * (spec.length or 1) if kind is list else math.nan
    elif how == "inf":
        s = d.pick([math.inf, -math.inf])
        v = [s] * (spec.length or 1) if kind is list else s
    elif how == "huge_int":
        s = d.pick([10 ** 400, -(10 ** 400), 2 ** 63, 2 ** 64])
        v = [s] * (spec.length or 1) if kind is list else s
    elif how == "str":
        v = d.pick(["", "1", "nan", "true", "m", "poisson", "0.5"])
    elif how == "none":
        v = None
    elif how == "bool":
        v = d.flag()
    elif how == "list":
        v = [d.float(-1, 1) for _ in range(d.int(0, 5))]
    elif how == "dict":
        v = {"a": 1}
    elif how == "numpy":
        v = d.pick([np.float64(0.5), np.float32(0.5), np.int64(3), np.bool_(True),
                    np.array([0.0, 0.0, 1.0]), np.array(2.0), np.array([[1.0, 2.0]])])
    elif how == "array":
        v = array.array("d", [d.float(-1, 1) for _ in range(spec.length or 3)])
    elif how == "float_for_int":
        v = d.float(0.0, 100.0) + 0.5
    else:
        v = [[1.0, 2.0], [3.0]]
    return v, how


def params_case(d: Draw) -> Case:
    """A dict of parameter changes (1-5 of ours, sometimes an unknown name) and a current set."""
    changes: dict[str, Any] = {}
    notes = []
    for _ in range(d.int(1, 5)):
        spec = d.pick(SPECS)
        changes[spec.name], how = _param_value(d, spec)
        notes.append(f"{spec.name}={how}")
    if d.flag(0.1):
        changes[d.pick(["use_sim_time", "unknown", "gripper", ""])] = d.pick([True, 1, "x"])
        notes.append("foreign name")
    current = {}
    if d.flag(0.3):
        spec = d.pick(SPECS)
        current[spec.name], how = _param_value(d, spec)
        notes.append(f"current {spec.name}={how}")
    return Case("params", (changes, current), None, notes)


def check_params(case: Case) -> None:
    """Params() gives validated values or a ParameterError; check_parameters always answers
    (ok, reason) and agrees with Params()."""
    changes, current = case.value
    ours = {k: v for k, v in changes.items() if k in SPEC_BY_NAME}
    try:
        p = Params(ours)
    except ParameterError:
        p = None
    except Exception as exc:  # noqa: BLE001
        raise Crash(f"Params: {type(exc).__name__}: {exc} ({case.describe()})") from exc
    if p is not None:
        try:
            again = Params(dict(p))
        except Exception as exc:  # noqa: BLE001
            raise Crash(f"validated params do not validate again: {exc} ({case.describe()})") from exc
        if dict(again) != dict(p):
            raise Crash(f"validation is not idempotent ({case.describe()})")
    try:
        ok, reason = L.check_parameters(changes, current)
    except Exception as exc:  # noqa: BLE001
        raise Crash(f"check_parameters: {type(exc).__name__}: {exc} ({case.describe()})") from exc
    if not isinstance(ok, bool) or not isinstance(reason, str) or (not ok and not reason):
        raise Crash(f"check_parameters answered {ok!r}, {reason!r} ({case.describe()})")
    if ok and p is None and not current:
        raise Crash(f"check_parameters accepted what Params refuses ({case.describe()})")


# --- stand-in planner and service requests --------------------------------------------------------

class StandInPlanners:
    """Fast planners for the conversion layer: check the arrays they get like the real ones
    expect them and return a copy of a small hand-built plan."""

    def __init__(self) -> None:
        from test_ros_fixtures import make_plan

        self._plan = make_plan(n_rings=2, grasps_per_ring=3)
        self.calls = 0

    def _copy(self) -> Any:
        p = copy.copy(self._plan)
        p.grasps = list(p.grasps)
        return p

    def mesh(self, vertices: np.ndarray, faces: np.ndarray, params: Any = None, up: Any = None,
             **kw: Any) -> Any:
        self.calls += 1
        assert vertices.ndim == 2 and vertices.shape[1] == 3 and np.isfinite(vertices).all()
        assert faces.ndim == 2 and faces.shape[1] == 3
        assert len(faces) == 0 or (faces.min() >= 0 and faces.max() < len(vertices))
        if up is not None:
            assert np.isfinite(up).all() and abs(np.linalg.norm(up) - 1.0) < 1e-9, up
        return self._copy()

    def cloud(self, points: np.ndarray, params: Any, **kw: Any) -> Any:
        self.calls += 1
        assert points.ndim == 2 and points.shape[1] == 3 and np.isfinite(points).all()
        up = np.asarray(params["up"], dtype=float)  # zero: the table's normal
        assert np.isfinite(up).all() and (not up.any() or np.linalg.norm(up) > 0), up
        return [self._copy()]

    def planners(self) -> L.Planners:
        return L.Planners(self.mesh, self.cloud)


def real_planners() -> L.Planners:
    return L.default_planners()


UP_CHOICES = ((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, 0.0, -1.0), (1.0, 0.0, 0.0),
              (0.0, 0.0, 2.0), (math.nan, 0.0, 1.0), (math.inf, 0.0, 0.0), (1e200, 1e200, 0.0),
              (1e-200, 0.0, 0.0), (5e-324, 0.0, 0.0), (-1e308, 1e308, 1e308), (0.3, -0.2, 0.9))


def request_case(d: Draw, plan_mesh: Callable[[Draw], Case] | None = None) -> Case:
    """A PlanGrasps request: a mesh, a cloud, both or neither (each possibly broken), any up,
    max_grasps 0 .. 2**32-1. ``plan_mesh`` builds the mesh part (default: :func:`mesh_case`)."""
    notes = []
    which = d.pick(["mesh", "cloud", "both", "neither"])
    notes.append(which)
    mesh = T[C.MESH](triangles=[], vertices=[])
    cloud = C.empty_cloud(T)
    if which in ("mesh", "both"):
        mc = (plan_mesh or (lambda dd: mesh_case(dd, stamped=False)))(d)
        mesh = mc.value
        notes += mc.notes
    if which in ("cloud", "both"):
        cc = cloud_case(d)
        cloud = cc.value
        notes += cc.notes
    if which == "neither" and d.flag(0.3):
        cloud = C.empty_cloud(T)
        cloud.width = d.pick([0, 5])
        cloud.height = 0 if cloud.width else 3
        notes.append(f"empty cloud {cloud.width}x{cloud.height}")
    up = d.pick(UP_CHOICES)
    if d.flag(0.2):
        up = tuple(d.floats(3, -1.0, 1.0))
    max_grasps = d.pick([0, 0, 1, 3, 1000, 10 ** 6, 10 ** 6 + 1, 2 ** 31, UINT32_MAX])
    timeout = d.pick([0.0, 0.0, 0.0, 0.5, 30.0, -1.0, math.nan, math.inf, 1e300])
    notes.append(f"up={tuple(float(x) for x in up)} max_grasps={max_grasps} timeout={timeout}")
    req = T[I.PLAN_GRASPS_REQUEST](header=_header(d), mesh=mesh, cloud=cloud,
                                  up=C.make_vector3(T, up), max_grasps=max_grasps,
                                  timeout=timeout)
    return Case("request", req, None, notes)


# --- the node logic under fuzz --------------------------------------------------------------------

class CoreHarness:
    """One PlannerCore kept across cases: every case goes through the service path or the topic
    path, then a known good request must still be answered."""

    def __init__(self, planners: L.Planners, params: Params | None = None) -> None:
        self.logger = ListLogger()
        self.published: list[dict[str, Any]] = []
        self.params = params or Params()
        self.core = L.PlannerCore(T, lambda: self.params, self.published.append, self.logger,
                                  planners=planners, clock=lambda: 0.0)
        self.core.start()
        v, f = tetrahedron()
        self._good = C.plan_grasps_request(T, C.make_header(T, "obj", (1, 2)), vertices=v, faces=f)

    def close(self) -> None:
        self.core.stop()

    def _check_errors(self, what: str) -> None:
        errs = self.logger.errors()
        self.logger.clear()
        if errs:
            raise Crash(f"{what}: the node logic logged an error:\n{errs[0]}")

    def request(self, case: Case, check_alive: bool = True) -> Any:
        """handle_request answers with success or a clear message; the answer serialises."""
        resp = self.core.handle_request(case.value)
        self._check_errors(case.describe())
        self._check_response(resp, case)
        if check_alive:
            self.alive()
        return resp

    def _check_response(self, resp: Any, case: Case) -> None:
        if not isinstance(resp.message, str) or (not resp.success and not resp.message):
            raise Crash(f"answer without a message ({case.describe()})")
        if resp.message.startswith("internal error"):
            raise Crash(f"{resp.message} ({case.describe()})")
        try:
            TS.serialize_cdr(resp, I.PLAN_GRASPS_RESPONSE)
        except Exception as exc:  # noqa: BLE001
            raise Crash(f"answer does not serialise: {type(exc).__name__}: {exc} "
                        f"({case.describe()})") from exc
        if resp.success:
            n = len(resp.plan.grasps)
            if len(resp.hand_poses.poses) != n or len(resp.finger_tips.poses) != 2 * n:
                raise Crash(f"{n} grasps but {len(resp.hand_poses.poses)} hand poses and "
                            f"{len(resp.finger_tips.poses)} tips ({case.describe()})")
            limit = int(case.value.max_grasps) if case.kind == "request" else 0
            if 0 < limit < n:
                raise Crash(f"{n} grasps returned for max_grasps {limit} ({case.describe()})")
            for pose in resp.hand_poses.poses:
                q = pose.orientation
                vals = [pose.position.x, pose.position.y, pose.position.z, q.x, q.y, q.z, q.w]
                if not all(math.isfinite(x) for x in vals):
                    raise Crash(f"non-finite hand pose ({case.describe()})")

    def submit(self, case: Case, timeout: float = 300.0) -> None:
        """The topic path: submit must not raise, the worker must not fail, and what it
        publishes must serialise."""
        kind = case.kind
        n_failed = self.core.worker.failed
        try:
            self.core.submit(kind, case.value)
        except Exception as exc:  # noqa: BLE001
            raise Crash(f"submit: {type(exc).__name__}: {exc} ({case.describe()})") from exc
        if not self.core.worker.wait_idle(timeout):
            raise Hang(f"worker still busy after {timeout} s ({case.describe()})")
        self._check_errors(case.describe())
        if self.core.worker.failed != n_failed:
            raise Crash(f"worker failed on {case.describe()}")
        while self.published:
            outs = self.published.pop()
            for key, msg in outs.items():
                name = {"plan": C.CAGING_PLAN, "markers": C.MARKER_ARRAY,
                        "moveit_grasps": "moveit_msgs/msg/Grasp"}.get(key, C.POSE_ARRAY)
                try:
                    for one in (msg if isinstance(msg, list) else [msg]):  # moveit: one per grasp
                        TS.serialize_cdr(one, name)
                except Exception as exc:  # noqa: BLE001
                    raise Crash(f"published {key} does not serialise: {exc} "
                                f"({case.describe()})") from exc

    def alive(self) -> None:
        """The core still answers a good request."""
        resp = self.core.handle_request(self._good)
        if not resp.success:
            raise Crash(f"the node logic no longer plans a good request: {resp.message}")
        self.published.clear()
        self.logger.clear()


# --- whole plans ----------------------------------------------------------------------------------

PLAN_PARAM_CHOICES: tuple[dict[str, Any], ...] = (
    {}, {}, {}, {"num_isovalues": 8}, {"samples_per_ring": 4}, {"fill_holes": True},
    {"component": "error"}, {"mesh_units": "mm"}, {"ground_tolerance": 0.0},
    {"max_stretch_rounds": 5}, {"merge_tolerance": 0.0}, {"max_rings": 1},
    {"max_grasps": 2}, {"collision_margin": 0.01}, {"up": [1e200, 0.0, 1e200]},
    {"up": [0.0, 1e-200, 1e-200]}, {"tool_frame_rotation": [1e300, 0.0, 0.0, 1e300]},
    {"tool_frame_rotation": [0.0, 1e-8, 0.0, 0.0]}, {"samples_per_ring": 1},
)


def plan_case(d: Draw) -> Case:
    """A whole-plan input for the real planner: a small broken mesh as a service request
    (with any up and max_grasps) or as a topic StampedMesh / Mesh, and planner parameters."""
    v, f, notes = broken_mesh(d)
    if d.flag(0.05):
        v[d.int(0, len(v) - 1), d.int(0, 2)] = d.pick([math.nan, math.inf, 1e308])
        notes.append("special coordinate")
    path = d.pick(["request", "request", "stamped_mesh", "mesh"])
    overrides = dict(d.pick(PLAN_PARAM_CHOICES))
    if overrides:
        notes.append(str(overrides))
    if path == "request":
        up = d.pick(UP_CHOICES)
        max_grasps = d.pick([0, 0, 1, 5, UINT32_MAX])
        notes.append(f"up={up} max_grasps={max_grasps}")
        req = T[I.PLAN_GRASPS_REQUEST](header=_header(d), mesh=mesh_msg(v, f.tolist()),
                                      cloud=C.empty_cloud(T), up=C.make_vector3(T, up),
                                      max_grasps=max_grasps, timeout=0.0)
        case = Case("request", req, None, notes, overrides)
    elif path == "stamped_mesh":
        case = Case("stamped_mesh", T[C.STAMPED_MESH](header=_header(d), mesh=mesh_msg(v, f.tolist())),
                    None, notes, overrides)
    else:
        case = Case("mesh", mesh_msg(v, f.tolist()), None, notes, overrides)
    return case


def run_plan_case(h: CoreHarness, case: Case, base: Params | None = None) -> None:
    """Plan one case through the harness's PlannerCore with the case's parameter overrides."""
    base = base or Params()
    h.params = base.replace(**{k.replace(".", "__"): v for k, v in case.params.items()})
    try:
        if case.kind == "request":
            h.request(case, check_alive=False)
        else:
            h.submit(case)
    finally:
        h.params = base


# --- bags -----------------------------------------------------------------------------------------

BAG_TOPICS = {"/object/mesh": "rope_caging_interfaces/msg/StampedMesh",
              "/camera/points": "sensor_msgs/msg/PointCloud2",
              "/object/plain": "shape_msgs/msg/Mesh",
              "/chatter": "std_msgs/msg/String"}
BAG_VARIANTS = ("good", "mislabelled", "unknown_type", "no_messages")
NO_HASH = "RIHS01_" + "0" * 64
_BAG_CACHE: dict[tuple[str, str], dict[str, bytes]] = {}


def _bag_messages() -> list[tuple[str, bytes]]:
    """(topic, CDR) of a few small inputs."""
    v, f = tetrahedron()
    hdr = C.make_header(T, "obj", (1_700_000_000, 0))
    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.05, 0.05, (40, 3))
    out = [
        ("/object/mesh", TS.serialize_cdr(C.make_stamped_mesh(T, hdr, v, f), BAG_TOPICS["/object/mesh"])),
        ("/camera/points", TS.serialize_cdr(C.points_to_cloud(T, pts, hdr), BAG_TOPICS["/camera/points"])),
        ("/object/plain", TS.serialize_cdr(C.arrays_to_mesh(T, v, f), BAG_TOPICS["/object/plain"])),
        ("/chatter", TS.serialize_cdr(T["std_msgs/msg/String"](data="hello"), BAG_TOPICS["/chatter"])),
    ]
    return [(t, bytes(b)) for t, b in out]


def base_bag(storage: str, variant: str) -> dict[str, bytes]:
    """The files (relative path -> bytes) of a small rosbag2 bag: ``good`` (two of each input),
    ``mislabelled`` (topics whose declared type is not what their bytes hold),
    ``unknown_type`` (a type that is in no typestore, with its definition) or
    ``no_messages``."""
    key = (storage, variant)
    if key in _BAG_CACHE:
        return _BAG_CACHE[key]
    from rosbags.rosbag2 import StoragePlugin, Writer

    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    msgs = _bag_messages()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bag"
        with Writer(path, version=9, storage_plugin=plugin) as w:
            conns = {}
            for topic, typ in BAG_TOPICS.items():
                if variant == "mislabelled":
                    typ = {"rope_caging_interfaces/msg/StampedMesh": "sensor_msgs/msg/PointCloud2",
                           "sensor_msgs/msg/PointCloud2": "shape_msgs/msg/Mesh",
                           "shape_msgs/msg/Mesh": "rope_caging_interfaces/msg/StampedMesh"
                           }.get(typ, typ)
                conns[topic] = w.add_connection(topic, typ, typestore=TS)
            if variant == "unknown_type":
                conns["/weird"] = w.add_connection("/weird", "weird_msgs/msg/Thing",
                                                   msgdef="int32 a\nstring b\n",
                                                   rihs01=NO_HASH)
            if variant != "no_messages":
                t = 1_700_000_000 * 10 ** 9
                for rep in range(2):
                    for topic, raw in msgs:
                        w.write(conns[topic], t, raw)
                        t += 10 ** 8
                    if variant == "unknown_type":
                        w.write(conns["/weird"], t, b"\x00\x01\x00\x00\x07\x00\x00\x00\x00\x00\x00\x00")
        files = {str(p.relative_to(path)): p.read_bytes() for p in path.rglob("*") if p.is_file()}
    _BAG_CACHE[key] = files
    return files


def bag_case(d: Draw) -> Case:
    """A bag's files after damage: truncation, bit flips, overwritten bytes, a type name
    replaced, metadata.yaml removed or garbled, an empty data file."""
    storage = d.pick(["mcap", "sqlite3"])
    variant = d.pick(BAG_VARIANTS)
    files = dict(base_bag(storage, variant))
    notes = [storage, variant]
    data_name = next(k for k in files if k.endswith((".mcap", ".db3")))
    data = bytearray(files[data_name])
    if d.flag(0.4):
        cut = d.int(0, len(data))
        del data[cut:]
        notes.append(f"truncated at {cut}")
    if data and d.flag(0.4):
        k = d.int(1, 8)
        for _ in range(k):
            i = d.int(0, len(data) - 1)
            data[i] ^= 1 << d.int(0, 7)
        notes.append(f"{k} bits flipped")
    if data and d.flag(0.2):
        i = d.int(0, len(data) - 1)
        n = d.int(1, 64)
        data[i:i + n] = d.bytes(n)
        notes.append(f"{n} bytes overwritten at {i}")
    if d.flag(0.2):
        old = d.pick([b"rope_caging_interfaces/msg/StampedMesh", b"sensor_msgs/msg/PointCloud2",
                      b"shape_msgs/msg/Mesh"])
        new = d.pick([b"sensor_msgs/msg/PointCloud2", b"shape_msgs/msg/Mesh", b"nope/msg/Nothing",
                      b"rope_caging_interfaces/msg/StampedMeshX", b""])
        data = bytearray(bytes(data).replace(old, new))
        if "metadata.yaml" in files and d.flag():
            files["metadata.yaml"] = files["metadata.yaml"].replace(old, new)
        notes.append(f"type {old.decode()} -> {new.decode() or 'empty'}")
    files[data_name] = bytes(data)
    if d.flag(0.1):
        files.pop("metadata.yaml", None)
        notes.append("no metadata.yaml")
    elif d.flag(0.1):
        files["metadata.yaml"] = d.pick([b"", b"rosbag2_bagfile_information: 3\n", b"{[", d.bytes(40)])
        notes.append("garbled metadata.yaml")
    single = d.flag(0.2)  # the data file alone, not the bag directory
    if single:
        notes.append("single file")
    return Case("bag", (files, data_name, single), None, notes)


def write_bag_case(case: Case, workdir: Path) -> Path:
    """Write a bag case's files under workdir/in; returns the path replay should open."""
    files, data_name, single = case.value
    bag = workdir / "in"
    bag.mkdir()
    for name, data in files.items():
        (bag / name).write_bytes(data)
    return bag / data_name if single else bag


def check_bag(case: Case, planners: L.Planners, workdir: Path) -> Any:
    """replay() gives a report or a BagError; no planned input fails with an internal error."""
    from rope_caging.service.replay import BagError, replay

    src = write_bag_case(case, workdir)
    out = workdir / "out"
    try:
        report = replay(src, out, planners=planners, progress=False)
    except BagError as exc:
        report = exc.report
        if not str(exc):
            raise Crash(f"BagError without a message ({case.describe()})") from None
    except Exception as exc:  # noqa: BLE001
        raise Crash(f"replay: {type(exc).__name__}: {exc} ({case.describe()})") from exc
    if report is not None:
        for t in report.timings:
            if not t.success and t.message.startswith("internal error"):
                raise Crash(f"replay planned with {t.message} ({case.describe()})")
    return report


# --- time limit -----------------------------------------------------------------------------------

@contextmanager
def time_limit(seconds: float) -> Iterator[None]:
    """Raise :class:`Hang` in the main thread after ``seconds`` (SIGALRM; elsewhere: no limit).
    Compiled numba code is interrupted when it returns to Python."""
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "setitimer"):
        yield
        return

    def on_alarm(signum: int, frame: Any) -> None:
        raise Hang(f"over {seconds} s")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


# --- hypothesis strategies (the same builders) ----------------------------------------------------

try:
    from hypothesis import strategies as _st
except ImportError:  # the bench runs without hypothesis
    _st = None

if _st is not None:
    def _strategy(builder: Callable[..., Case], **kw: Any) -> Any:
        @_st.composite
        def strat(draw: Callable[[Any], Any]) -> Case:
            return builder(HypothesisDraw(draw), **kw)
        return strat()

    clouds = _strategy(cloud_case, max_points=24)
    meshes = _strategy(mesh_case)
    parameter_changes = _strategy(params_case)
    requests = _strategy(request_case)
    bags = _strategy(bag_case)
    plans = _strategy(plan_case)
