"""Replay a rosbag2 bag through the planner into a new bag (``rope-caging replay``).

Every ``sensor_msgs/PointCloud2``, ``rope_caging_interfaces/StampedMesh`` or ``shape_msgs/Mesh``
message on the chosen topics is planned exactly as ``rope_caging_node`` plans a topic input
(``service.planning.run_plan`` / ``build_outputs``). The output bag holds every input message
unchanged plus, per planned input, the node's outputs ``hand_poses``, ``pre_grasp_poses``,
``moveit_grasps`` (one ``moveit_msgs/msg/Grasp`` per grasp, in grasp order), ``finger_tips``,
``ring_samples`` (``geometry_msgs/PoseArray``), ``plan`` (``rope_caging_interfaces/CagingPlan``)
and ``markers`` (``visualization_msgs/MarkerArray``) under ``namespace`` (default
``/rope_caging``), in the input's frame and header stamp and at the input's bag time. An input
that cannot be planned gets empty outputs (and a DELETEALL marker), so outputs and inputs
pair one to one. Message definitions of every type are written into the bag (our
``msg_defs/`` included), so ``ros2 bag play`` and Foxglove can decode them.

Reading stops at the first unreadable message; the output written so far is closed properly
(indexed, with ``metadata.yaml``) and a :class:`BagError` says what happened. An MCAP file whose
end is missing (a recording that was cut off) is read record by record up to the damage.
"""
from __future__ import annotations

import statistics
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from struct import unpack_from

import numpy as np
from typing import TYPE_CHECKING, Any, Iterator, Mapping, Sequence, TextIO

from ..model.errors import InputError, RopeCagingError
from ..model.params import DEFAULT_NAMESPACE, Params, as_params  # the namespace is the launch file's default too

if TYPE_CHECKING:  # the service and the ROS interfaces are imported when a replay starts
    from .planning import Planners

PLANNABLE = {
    "sensor_msgs/msg/PointCloud2": "cloud",
    "rope_caging_interfaces/msg/StampedMesh": "stamped_mesh",
    "shape_msgs/msg/Mesh": "mesh",
}
OUTPUT_TYPES = {
    "hand_poses": "geometry_msgs/msg/PoseArray",
    "finger_tips": "geometry_msgs/msg/PoseArray",
    "ring_samples": "geometry_msgs/msg/PoseArray",
    "plan": "rope_caging_interfaces/msg/CagingPlan",
    "markers": "visualization_msgs/msg/MarkerArray",
    "pre_grasp_poses": "geometry_msgs/msg/PoseArray",
    "moveit_grasps": "moveit_msgs/msg/Grasp",  # one message per grasp, in grasp order
}
MCAP_MAGIC = b"\x89MCAP0\r\n"
NO_HASH = "RIHS01_" + "0" * 64


class BagError(InputError):
    """A bag cannot be read or written. ``report`` holds what was done before the failure."""

    def __init__(self, message: str, report: "ReplayReport | None" = None) -> None:
        super().__init__(message)
        self.report = report


@dataclass
class MessageTiming:
    """One planned input: where it came from and what planning it gave."""

    topic: str
    kind: str  # "cloud" | "stamped_mesh" | "mesh"
    bag_time: int  # [ns]
    stamp: tuple[int, int]  # header stamp (sec, nanosec)
    seconds: float  # planning wall time [s]
    success: bool
    message: str
    rings: int = 0
    grasps: int = 0


@dataclass
class ReplayReport:
    """What a replay read, planned and wrote."""

    in_bag: str
    out_bag: str
    storage: str
    topics: list[str]  # input topics planned
    output_topics: dict[str, str]  # output key -> topic
    read: int = 0  # messages read from the input bag
    written: dict[str, int] = field(default_factory=dict)  # topic -> messages written
    timings: list[MessageTiming] = field(default_factory=list)
    seconds: float = 0.0
    error: str | None = None  # why reading stopped early, if it did
    notes: list[str] = field(default_factory=list)

    @property
    def planned(self) -> int:
        return sum(t.success for t in self.timings)

    @property
    def failed(self) -> int:
        return sum(not t.success for t in self.timings)

    def summary(self) -> str:
        """Human-readable report: totals, then per-message timing."""
        lines = [f"replayed {self.in_bag} -> {self.out_bag} ({self.storage}): read {self.read} "
                 f"messages, planned {self.planned} of {len(self.timings)} inputs on "
                 f"{', '.join(self.topics) or 'no topic'} in {self.seconds:.2f} s"]
        secs = [t.seconds for t in self.timings]
        if secs:
            lines.append(f"planning time per input: median {statistics.median(secs):.3f} s, "
                         f"min {min(secs):.3f} s, max {max(secs):.3f} s, total {sum(secs):.3f} s")
            lines.append("  #  topic                          stamp                 seconds  "
                         "rings  grasps  result")
            for i, t in enumerate(self.timings):
                result = "ok" if t.success else f"failed: {t.message}"
                lines.append(f"{i:3d}  {t.topic:30s} {t.stamp[0]:>10d}.{t.stamp[1]:09d} "
                             f"{t.seconds:8.3f}  {t.rings:5d}  {t.grasps:6d}  {result}")
        lines += [f"note: {n}" for n in self.notes]
        if self.error:
            lines.append(f"stopped early: {self.error}")
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        return {"in_bag": self.in_bag, "out_bag": self.out_bag, "storage": self.storage,
                "topics": self.topics, "output_topics": self.output_topics, "read": self.read,
                "planned": self.planned, "failed": self.failed, "written": self.written,
                "seconds": self.seconds, "error": self.error, "notes": self.notes,
                "messages": [t.__dict__ | {"stamp": list(t.stamp)} for t in self.timings]}


# ------------------------------------------------------------------------------------------------
# reading


@dataclass
class SourceConnection:
    """An input topic as read from the bag."""

    id: int
    topic: str
    msgtype: str
    msgdef: str  # ros2msg text ('' if the bag has none)
    digest: str  # RIHS01 type hash ('' if the bag has none)
    serialization_format: str
    qos: list[Any]
    count: int | None  # messages, if the bag's index says


class BagSource:
    """Messages of a rosbag2 (directory or single .mcap / .db3 file), through rosbags; an MCAP
    file without its summary and footer (cut off) is scanned record by record instead."""

    def __init__(self, path: str | Path) -> None:
        from rosbags.rosbag2 import Reader  # noqa: PLC0415

        self.path = Path(path)
        if not self.path.exists():
            raise BagError(f"input bag {self.path} does not exist")
        self.salvaged = False
        self._reader = None
        try:
            reader = Reader(self.path)
            reader.open()
        except Exception as exc:  # noqa: BLE001 - rosbags raises many kinds for bad files
            mcap = self._mcap_file()
            if mcap is None:
                raise BagError(f"cannot read bag {self.path}: {exc}") from None
            self._scan = _McapScan(mcap)  # raises BagError if not even the start is readable
            self.salvaged = True
            self.storage = "mcap"
            self.open_error = str(exc)
            return
        self._reader = reader
        self.storage = _storage_of(self.path)
        self.open_error = ""

    def _mcap_file(self) -> Path | None:
        if self.path.is_file():
            return self.path if _starts_with_magic(self.path) else None
        files = sorted(self.path.glob("*.mcap"))
        return files[0] if files and _starts_with_magic(files[0]) else None

    @property
    def connections(self) -> list[SourceConnection]:
        if self._reader is None:
            return self._scan.connections()
        out = []
        for c in self._reader.connections:
            ext = c.ext
            out.append(SourceConnection(
                c.id, c.topic, c.msgtype, getattr(c.msgdef, "data", "") or "", c.digest or "",
                getattr(ext, "serialization_format", "cdr"),
                list(getattr(ext, "offered_qos_profiles", []) or []), int(c.msgcount)))
        return out

    def messages(self) -> Iterator[tuple[int, int, bytes]]:
        """(connection id, bag time [ns], raw CDR) in bag order."""
        if self._reader is None:
            yield from self._scan.messages()
            return
        for conn, t, raw in self._reader.messages():
            yield conn.id, int(t), bytes(raw)

    def close(self) -> None:
        if self._reader is not None:
            self._reader.close()


def _storage_of(path: Path) -> str:
    """'mcap' or 'sqlite3', from the bag's file names."""
    files = [path] if path.is_file() else list(path.iterdir())
    return "mcap" if any(f.suffix == ".mcap" for f in files) else "sqlite3"


def _starts_with_magic(path: Path) -> bool:
    try:
        with path.open("rb") as fh:
            return fh.read(8) == MCAP_MAGIC
    except OSError:
        return False


class _McapScan:
    """Sequential reader of the records of a (possibly cut-off) MCAP file: schemas, channels
    and messages, inside chunks too, up to the first incomplete or damaged record."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.data = path.read_bytes()
        if not self.data.startswith(MCAP_MAGIC):
            raise BagError(f"cannot read bag {path}: not an MCAP file")
        self.schemas: dict[int, tuple[str, str, str]] = {}
        self.channels: dict[int, SourceConnection] = {}
        self.damage = ""
        self._records = list(self._walk())  # cheap: message payloads stay as memoryviews

    def connections(self) -> list[SourceConnection]:
        return list(self.channels.values())

    def messages(self) -> Iterator[tuple[int, int, bytes]]:
        for cid, t, raw in self._records:
            yield cid, t, bytes(raw)
        if self.damage:
            raise BagError(self.damage)

    def _walk(self) -> Iterator[tuple[int, int, memoryview]]:
        stack = [(memoryview(self.data), len(MCAP_MAGIC), True)]
        while stack:
            buf, pos, top = stack.pop()
            while pos < len(buf):
                if len(buf) - pos < 9:
                    self._stop(top, pos, "an incomplete record header")
                    return
                op = buf[pos]
                (size,) = unpack_from("<Q", buf, pos + 1)
                body = buf[pos + 9:pos + 9 + size]
                if len(body) < size:
                    self._stop(top, pos, f"a record of {size} bytes cut off")
                    return
                pos += 9 + size
                try:
                    if op == 0x02:  # footer: the file is complete after all
                        return
                    if op == 0x03:
                        self._schema(body)
                    elif op == 0x04:
                        self._channel(body)
                    elif op == 0x05:
                        cid, _, log_time, _ = unpack_from("<HIQQ", body, 0)
                        if cid in self.channels:
                            yield cid, int(log_time), body[22:]
                    elif op == 0x06:
                        stack.append((buf, pos, top))
                        buf, pos, top = memoryview(self._chunk(body)), 0, False
                except Exception as exc:  # noqa: BLE001 - damaged record contents
                    self._stop(top, pos, f"a damaged record ({exc})")
                    return

    def _stop(self, top: bool, pos: int, what: str) -> None:
        where = f"byte {pos}" if top else "a chunk"
        self.damage = (f"input bag {self.path} is truncated or damaged: {what} at {where}; "
                       f"the messages before it were replayed")

    @staticmethod
    def _string(b: memoryview, pos: int) -> tuple[str, int]:
        (n,) = unpack_from("<I", b, pos)
        return bytes(b[pos + 4:pos + 4 + n]).decode(), pos + 4 + n

    def _schema(self, b: memoryview) -> None:
        (sid,) = unpack_from("<H", b, 0)
        name, pos = self._string(b, 2)
        encoding, pos = self._string(b, pos)
        data, _ = self._string(b, pos)
        self.schemas[sid] = (name, encoding, data)

    def _channel(self, b: memoryview) -> None:
        cid, sid = unpack_from("<HH", b, 0)
        topic, pos = self._string(b, 4)
        encoding, pos = self._string(b, pos)
        (n,) = unpack_from("<I", b, pos)
        try:  # the offered QoS profiles sit in the channel's metadata map
            from rosbags.rosbag2.storage_mcap import get_qos  # noqa: PLC0415

            qos = get_qos(bytes(b[pos + 4:pos + 4 + n]))
        except Exception:  # noqa: BLE001 - QoS is optional
            qos = []
        name, _, data = self.schemas.get(sid, ("", "", ""))
        self.channels[cid] = SourceConnection(cid, topic, name, data, "", encoding, qos, None)

    @staticmethod
    def _chunk(b: memoryview) -> bytes:
        _, _, size, crc = unpack_from("<QQQI", b, 0)
        (n,) = unpack_from("<I", b, 28)
        compression = bytes(b[32:32 + n]).decode()
        (csize,) = unpack_from("<Q", b, 32 + n)
        payload = bytes(b[40 + n:40 + n + csize])
        if compression == "":
            return payload
        from rosbags.rosbag2.storage_mcap import decompress  # noqa: PLC0415

        return decompress(payload, compression, size, crc)


# ------------------------------------------------------------------------------------------------
# writing


def _qos_like_node() -> list[Any]:
    """The node's output QoS (reliable, transient local, keep last 1) for ``ros2 bag play``."""
    from rosbags.interfaces import (  # noqa: PLC0415
        Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime)

    never = QosTime(0, 0)
    return [Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL,
                never, never, QosLiveliness.AUTOMATIC, never, False)]


def output_topics(namespace: str = DEFAULT_NAMESPACE, markers: bool = True,
                  moveit: bool = True) -> dict[str, str]:
    """Output key -> topic under ``namespace`` (the node's own names, as if it ran there)."""
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    return {k: f"{ns}/{k}" for k in OUTPUT_TYPES
            if (markers or k != "markers") and (moveit or k != "moveit_grasps")}


def _copy_connection(writer: Any, typestore: Any, c: SourceConnection) -> Any:
    known = c.msgtype in typestore.fielddefs
    if c.msgdef and (c.digest or not known):
        digest = c.digest or NO_HASH
        return writer.add_connection(c.topic, c.msgtype, msgdef=c.msgdef, rihs01=digest,
                                     serialization_format=c.serialization_format,
                                     offered_qos_profiles=c.qos)
    if not known:
        raise BagError(f"topic {c.topic}: type {c.msgtype} has no definition in the bag and is "
                       "not a known ROS 2 Jazzy type; it cannot be copied")
    return writer.add_connection(c.topic, c.msgtype, typestore=typestore,
                                 serialization_format=c.serialization_format,
                                 offered_qos_profiles=c.qos)


# ------------------------------------------------------------------------------------------------
# replay


def replay(in_bag: str | Path, out_bag: str | Path, topics: Sequence[str] | None = None,
           params: Params | Mapping[str, Any] | None = None, progress: bool = True,
           storage: str | None = None, namespace: str = DEFAULT_NAMESPACE,
           planners: Planners | None = None, stream: TextIO | None = None) -> ReplayReport:
    """Plan for every cloud / mesh message of ``in_bag`` on ``topics`` (default: every topic of a
    plannable type) and write ``out_bag`` (``storage`` 'mcap' or 'sqlite3', default: the
    input's) with the inputs and the node's outputs under ``namespace``. Progress lines go to
    ``stream`` (stderr) when ``progress``; ``report.summary()`` is the caller's to print. Raises
    BagError (with ``.report``) for an unreadable input, after closing what was written."""
    from ..ros import interfaces  # noqa: PLC0415
    from . import planning as logic  # noqa: PLC0415

    t_start = time.perf_counter()
    p = as_params(params)
    stream = stream or sys.stderr
    planners = planners or logic.default_planners()
    typestore = interfaces.get_typestore()
    types = typestore.types
    out_path = Path(out_bag)
    if out_path.exists():
        raise BagError(f"output bag {out_path} exists already; give a new path")
    if storage not in (None, "mcap", "sqlite3"):
        raise BagError(f"storage must be 'mcap' or 'sqlite3', got {storage!r}")

    source = BagSource(in_bag)
    try:
        conns = source.connections
        chosen = _choose(conns, topics, source.path)
        outs = output_topics(namespace, bool(p["publish_markers"]), bool(p["publish_moveit_grasps"]))
        report = ReplayReport(str(in_bag), str(out_path), storage or source.storage,
                              sorted({c.topic for c in chosen}), outs)
        if source.salvaged:
            report.notes.append(f"the input could not be opened normally ({source.open_error}); "
                                "it was read record by record")
        _run(source, conns, chosen, out_path, report, p, typestore, types, logic, planners,
             progress, stream)
    finally:
        source.close()
    report.seconds = time.perf_counter() - t_start
    if report.error:
        raise BagError(f"{report.error}; the output bag {out_path} holds the "
                       f"{len(report.timings)} inputs planned before it", report)
    return report


def _choose(conns: list[SourceConnection], topics: Sequence[str] | None,
            path: Path) -> list[SourceConnection]:
    have = ", ".join(f"{c.topic} [{c.msgtype}]" for c in conns) or "none"
    if topics:
        chosen = []
        for t in topics:
            match = [c for c in conns if c.topic == t]
            if not match:
                raise BagError(f"topic {t} is not in bag {path}; its topics: {have}")
            bad = [c for c in match if c.msgtype not in PLANNABLE]
            if bad:
                raise BagError(f"topic {t} has type {bad[0].msgtype}; plannable types are "
                               f"{', '.join(PLANNABLE)}")
            chosen += match
        return chosen
    chosen = [c for c in conns if c.msgtype in PLANNABLE]
    if not chosen:
        raise BagError(f"bag {path} has no point-cloud or mesh topic (types "
                       f"{', '.join(PLANNABLE)}); its topics: {have}")
    return chosen


def _run(source: BagSource, conns: list[SourceConnection], chosen: list[SourceConnection],
         out_path: Path, report: ReplayReport, p: Params, typestore: Any, types: Any,
         logic: Any, planners: Planners, progress: bool, stream: TextIO) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: PLC0415

    plugin = StoragePlugin.MCAP if report.storage == "mcap" else StoragePlugin.SQLITE3
    out_topics = set(report.output_topics.values())
    plan_ids = {c.id: c for c in chosen}
    topic_of = {c.id: c.topic for c in conns}
    total = sum(c.count or 0 for c in chosen) or None
    try:
        writer = Writer(out_path, version=9, storage_plugin=plugin)
        writer.open()
    except Exception as exc:  # noqa: BLE001
        raise BagError(f"cannot write output bag {out_path}: {exc}") from None
    try:
        copy: dict[int, Any] = {}
        added: dict[tuple[str, str, str, str], Any] = {}
        for c in conns:
            if c.topic in out_topics:  # outputs of an earlier replay: replaced by new ones
                report.notes.append(f"dropped the input's {c.topic}: it is an output topic")
                continue
            key = (c.topic, c.msgtype, c.msgdef, c.digest)
            if key in added:  # a damaged MCAP can repeat a channel under another id
                copy[c.id] = added[key]
                continue
            try:
                copy[c.id] = added[key] = _copy_connection(writer, typestore, c)
            except BagError:
                raise
            except Exception as exc:  # noqa: BLE001 - rosbags refuses a damaged definition
                raise BagError(f"cannot copy topic {c.topic} [{c.msgtype}] of the input bag: "
                               f"{type(exc).__name__}: {exc}") from None
        qos = _qos_like_node()
        out_conns = {k: writer.add_connection(t, OUTPUT_TYPES[k], typestore=typestore,
                                              offered_qos_profiles=qos)
                     for k, t in report.output_topics.items()}

        def write(conn: Any, topic: str, t: int, raw: bytes) -> None:
            writer.write(conn, t, raw)
            report.written[topic] = report.written.get(topic, 0) + 1

        last_print = 0.0
        it = source.messages()
        while True:
            try:
                cid, t, raw = next(it)
            except StopIteration:
                break
            except Exception as exc:  # noqa: BLE001 - a damaged or cut-off input bag
                report.error = str(exc) if isinstance(exc, BagError) else (
                    f"reading input bag {source.path} failed after {report.read} messages: "
                    f"{type(exc).__name__}: {exc}")
                break
            report.read += 1
            if cid in copy:
                write(copy[cid], topic_of[cid], t, raw)
            if cid not in plan_ids:
                continue
            conn = plan_ids[cid]
            timing, msgs = _plan_one(conn, t, raw, p, typestore, types, logic, planners)
            report.timings.append(timing)
            for key, msg in msgs.items():
                if key in out_conns:
                    for m in (msg if isinstance(msg, list) else [msg]):  # moveit_grasps: a list
                        data = typestore.serialize_cdr(m, OUTPUT_TYPES[key])
                        write(out_conns[key], report.output_topics[key], t, bytes(data))
            now = time.perf_counter()
            if progress and (now - last_print > 1.0 or len(report.timings) == total):
                last_print = now
                of = f"/{total}" if total else ""
                status = (f"{timing.rings} rings, {timing.grasps} grasps" if timing.success
                          else f"failed: {timing.message}")
                print(f"replay: {len(report.timings)}{of} {conn.topic} "
                      f"{timing.seconds:.2f} s: {status}", file=stream, flush=True)
    finally:
        writer.close()  # index and metadata.yaml: what was written stays readable


def bag_stamp(t: int) -> tuple[int, int]:
    """The header stamp (sec, nanosec) of bag time ``t`` [ns] for an input without a header; (0,
    0) where its seconds do not fit builtin_interfaces/Time's int32 (a damaged bag's time: the
    outputs could not be serialised)."""
    sec, nanosec = divmod(int(t), 1_000_000_000)
    return (sec, nanosec) if 0 <= sec <= 2 ** 31 - 1 else (0, 0)


def _plan_one(conn: SourceConnection, t: int, raw: bytes, p: Params, typestore: Any,
              types: Any, logic: Any, planners: Planners) -> tuple[MessageTiming, dict[str, Any]]:
    """Plan one input message; returns its timing and the output messages (empty ones with the
    input's header when it cannot be planned)."""
    from ..ros import conversions as conv  # noqa: PLC0415

    kind = PLANNABLE[conn.msgtype]
    frame, stamp = str(p["mesh_frame_id"]), bag_stamp(t)
    t0 = time.perf_counter()
    try:
        msg = typestore.deserialize_cdr(raw, conn.msgtype)
        if kind != "mesh":
            frame, stamp = conv.header_fields(msg.header)
        if kind == "cloud":
            inp = logic.input_from_cloud(msg)
        elif kind == "stamped_mesh":
            inp = logic.input_from_stamped_mesh(msg)
        else:
            inp = logic.input_from_mesh(msg, frame, stamp)
    except RopeCagingError as exc:
        out = logic.Outcome(False, str(exc), frame, stamp, input=kind)
    except Exception as exc:  # noqa: BLE001 - undecodable message
        out = logic.Outcome(False, f"cannot decode the message: {type(exc).__name__}: {exc}",
                            frame, stamp, input=kind)
    else:
        out = logic.run_plan(inp, p, planners)
    seconds = time.perf_counter() - t0
    if out.success:
        msgs = logic.build_outputs(types, out, p)
        timing = MessageTiming(conn.topic, kind, t, stamp, seconds, True, out.message,
                               len(out.plan.rings), len(out.plan.grasps))
    else:
        header = out.header
        empty = conv.make_pose_array(types, header, [])
        msgs = {"hand_poses": empty, "finger_tips": empty, "ring_samples": empty,
                "pre_grasp_poses": empty, "moveit_grasps": [],
                "plan": conv.caging_plan(types, None, header, seconds),
                "markers": conv.markers(types, None, header)}
        timing = MessageTiming(conn.topic, kind, t, stamp, seconds, False, out.message)
    return timing, msgs


def write_example_bag(path: str | Path, storage: str = "mcap", shape: str = "bottle",
                      count: int = 3, faces: int | None = None) -> Path:
    """A small rosbag2 to try ``replay`` on: ``count`` StampedMesh messages of a generated shape on
    /object/mesh and, when open3d is importable, as many synthetic 3-view scans of it standing on a
    table on /camera/points (frames 'object' and 'table', 1 s apart). ``faces``: the shape's
    approximate face count (default: the shape's own)."""
    from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: PLC0415

    from ..objects import shapes  # noqa: PLC0415
    from ..ros import conversions as conv  # noqa: PLC0415
    from ..ros import interfaces  # noqa: PLC0415

    path = Path(path)
    if path.exists():
        raise BagError(f"{path} exists already; give a new path")
    ts = interfaces.get_typestore()
    types = interfaces.message_types()
    mesh = shapes.SHAPES[shape]() if faces is None else shapes.SHAPES[shape](faces_hint=faces)
    clouds = []
    try:
        from ..objects.synthetic import ring_cameras, scan  # noqa: PLC0415

        clouds = [scan(mesh, ring_cameras(3), noise=0.002, seed=i) for i in range(count)]
    except ImportError:
        pass
    plugin = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}[storage]
    t0 = 1_700_000_000
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        mconn = writer.add_connection("/object/mesh", "rope_caging_interfaces/msg/StampedMesh",
                                      typestore=ts)
        cconn = (writer.add_connection("/camera/points", "sensor_msgs/msg/PointCloud2", typestore=ts)
                 if clouds else None)
        for i in range(count):
            stamp = (t0 + i, 0)
            msg = conv.make_stamped_mesh(types, conv.make_header(types, "object", stamp),
                                         np.asarray(mesh.vertices), np.asarray(mesh.faces))
            writer.write(mconn, (t0 + i) * 10**9,
                         bytes(ts.serialize_cdr(msg, "rope_caging_interfaces/msg/StampedMesh")))
            if cconn is not None:
                cmsg = conv.points_to_cloud(types, clouds[i], conv.make_header(types, "table", stamp))
                writer.write(cconn, (t0 + i) * 10**9 + 5 * 10**8,
                             bytes(ts.serialize_cdr(cmsg, "sensor_msgs/msg/PointCloud2")))
    return path
