"""Write a small rosbag2 of planner inputs with rosbags, read it back and replay it at the
recorded pace. Shared by test/test_ros_bag.py (no ROS) and the launch test (real rclpy)."""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from rope_caging.ros import conversions as conv
from rope_caging.ros import interfaces

STAMPED_MESH = interfaces.STAMPED_MESH
GOOD_STAMPS = ((10, 0), (11, 0))
BAD_STAMP = (10, 500_000_000)


def object_mesh() -> tuple[np.ndarray, np.ndarray]:
    """The object the launch test plans for: the project's bottle (caged at its neck with the
    default gripper), or a torus if rope_caging.objects.shapes cannot build it."""
    try:
        from rope_caging.objects.shapes import bottle

        m = bottle()
        return np.asarray(m.vertices, dtype=float), np.asarray(m.faces)
    except Exception:  # noqa: BLE001 - e.g. manifold3d missing: fall back to a plain torus
        return torus()


def torus(nu: int = 32, nv: int = 16, R: float = 0.05, r: float = 0.015
          ) -> tuple[np.ndarray, np.ndarray]:
    """A closed torus standing on z = 0 with a horizontal axis, built with numpy only."""
    from rope_caging.kernels import warmup_mesh

    return warmup_mesh(nu=nu, nv=nv, R=R, r=r)


def scenario(topic: str, frame: str = "object") -> list[tuple[str, str, Any, int]]:
    """(topic, type, rosbags message, bag time [ns]): the object, a broken mesh (index out of
    range) half a second later, and the object again with a newer stamp after one second."""
    types = interfaces.message_types()
    v, f = object_mesh()
    bad_f = f.copy()
    bad_f[0, 2] = len(v) + 7
    good = [conv.make_stamped_mesh(types, conv.make_header(types, frame, s), v, f)
            for s in GOOD_STAMPS]
    bad = conv.make_stamped_mesh(types, conv.make_header(types, frame, BAD_STAMP), v, f)
    bad.mesh.triangles[0].vertex_indices = np.array(bad_f[0], dtype=np.uint32)
    t0 = 1_700_000_000 * 10 ** 9
    return [(topic, STAMPED_MESH, good[0], t0), (topic, STAMPED_MESH, bad, t0 + 500_000_000),
            (topic, STAMPED_MESH, good[1], t0 + 1_000_000_000)]


def write_bag(path: str | Path, messages: list[tuple[str, str, Any, int]],
              storage: str = "mcap") -> Path:
    """Write messages (topic, type, message, time [ns]) to a new rosbag2 (mcap or sqlite3)."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    ts = interfaces.get_typestore()
    plugin = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}[storage]
    path = Path(path)
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        conns: dict[tuple[str, str], Any] = {}
        for topic, msgtype, msg, t in messages:
            key = (topic, msgtype)
            if key not in conns:
                conns[key] = writer.add_connection(topic, msgtype, typestore=ts)
            writer.write(conns[key], int(t), bytes(ts.serialize_cdr(msg, msgtype)))
    return path


def read_bag(path: str | Path) -> Iterator[tuple[str, str, int, bytes]]:
    """(topic, type, time [ns], CDR bytes) in time order."""
    from rosbags.rosbag2 import Reader

    with Reader(path) as reader:
        for conn, t, raw in reader.messages():
            yield conn.topic, conn.msgtype, int(t), bytes(raw)


def replay(path: str | Path, publish: Callable[[str, str, bytes], Any], *,
           rate: float = 1.0, clock: Callable[[], float] = time.monotonic,
           sleep: Callable[[float], Any] = time.sleep) -> int:
    """Hand every message to ``publish(topic, type, cdr)`` at the recorded pace (scaled by
    ``rate``); returns the number published."""
    start = None
    t_first = None
    n = 0
    for topic, msgtype, t, raw in read_bag(path):
        if start is None:
            start, t_first = clock(), t
        due = start + (t - t_first) * 1e-9 / rate
        wait = due - clock()
        if wait > 0:
            sleep(wait)
        publish(topic, msgtype, raw)
        n += 1
    return n
