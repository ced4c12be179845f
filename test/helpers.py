"""What several test modules share: a logger that keeps what it is told, and meshes and plans
computed once per session. (A module of its own, on the pytest ``pythonpath``: a
`from conftest import` would find another conftest.py once that one is loaded.)"""
from __future__ import annotations

import functools
import threading


class ListLogger:
    """A logger (the node's ``Logger`` protocol, plus rclpy's ``debug`` and ``fatal``) that keeps
    every record as (level, message); safe to use from several threads."""

    def __init__(self) -> None:
        self.records: list[tuple[str, str]] = []
        self._lock = threading.Lock()

    def _log(self, level: str, msg: str) -> None:
        with self._lock:
            self.records.append((level, msg))

    def debug(self, msg: str) -> None:
        self._log("debug", msg)

    def info(self, msg: str) -> None:
        self._log("info", msg)

    def warning(self, msg: str) -> None:
        self._log("warning", msg)

    def error(self, msg: str) -> None:
        self._log("error", msg)

    def fatal(self, msg: str) -> None:
        self._log("fatal", msg)

    def messages(self, level: str | None = None) -> list[str]:
        """The messages of one level (all levels: None), oldest first."""
        with self._lock:
            return [m for lv, m in self.records if level in (None, lv)]

    def text(self, level: str | None = None) -> str:
        return "\n".join(self.messages(level))

    def errors(self) -> list[str]:
        return self.messages("error")

    def clear(self) -> None:
        with self._lock:
            self.records.clear()


@functools.lru_cache(maxsize=None)
def mesh_of(shape: str, faces: int = 4000, **kw):
    """One of rope_caging.objects.shapes.SHAPES, built once per (shape, size, options)."""
    from rope_caging.objects.shapes import SHAPES

    return SHAPES[shape](faces_hint=faces, **kw)


@functools.lru_cache(maxsize=None)
def planned(shape: str, faces: int = 4000, grasps: bool = False, params: tuple = (),
            up: tuple | None = None, **kw):
    """(mesh, plan), planned once per (shape, size, parameter overrides as ((name, value), ...),
    up direction (None: the parameter's default), shape options) for the session."""
    from rope_caging.pipeline import plan_mesh

    mesh = mesh_of(shape, faces, **kw)
    extra = {} if up is None else {"up": list(up)}
    return mesh, plan_mesh(mesh.vertices, mesh.faces, dict(params), grasps=grasps, **extra)


KEEP_ALL = (("cage.keep_all", True),)  # every certified ring, cage or not (tests of the stretch)
