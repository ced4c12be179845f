"""One batch task, run on an engine worker: plan one input and return its row and files.

The task reads its input by path (a real cluster must see the inputs, e.g. on a shared file
system) and returns every output as bytes, so that only the driver writes under DIR.
"""
from __future__ import annotations

import io
import json
import os
import socket
import tempfile
import time
from pathlib import Path
from typing import Any

from ..model.errors import RopeCagingError
from .engine import announce
from .inputs import InputItem
from .report import bag_row, plan_row

THUMB_SIZE = (480, 360)  # [px] width, height of the index thumbnails
_WARM = False  # this worker process has loaded the planner


def worker_id() -> str:
    """The engine's name for this worker (its address), else host:pid."""
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):
        return f"{socket.gethostname()}:{os.getpid()}"


def warm_up() -> str:
    """Import the planner and load its compiled kernels (``kernels.compile_ahead``: the warm-up
    plans that call every kernel), so that the first real task's timeout does not count start-up
    work. Returns the worker id."""
    from ..kernels import compile_ahead

    compile_ahead()
    return worker_id()


def _fault(kind: str | None) -> None:
    """Test hook: misbehave the way a broken input or library can."""
    if not kind:
        return
    if kind == "hang":
        while True:
            time.sleep(1.0)
    if kind == "exit":
        os._exit(3)
    if kind == "segfault":
        import ctypes

        ctypes.string_at(0)
    if kind == "raise":
        raise RuntimeError("fault injected by the test hook")


def _pictures(plan: Any, files: dict[str, bytes]) -> None:
    from ..views.html import write_html
    from ..views.render import render_png

    with tempfile.TemporaryDirectory(prefix="rope_caging_batch_") as tmp:
        png, html = Path(tmp) / "thumb.png", Path(tmp) / "view.html"
        render_png(plan, png, views=1, size=THUMB_SIZE)
        write_html(plan, html)
        files["thumb.png"], files["view.html"] = png.read_bytes(), html.read_bytes()


def run_task(item: InputItem, params: dict[str, Any], grasps: bool = True,
             pictures: bool = True, warm: bool = True) -> dict[str, Any]:
    """Plan one input with ``params`` (flat names, before the input's own overrides). The first
    task of a worker process warms it up (``warm_up``) before it announces its start.

    Returns {"row": summary row, "files": {relative name: bytes}}; a RopeCagingError (bad input)
    becomes status 'error' with its one-line message. Other exceptions propagate: the driver
    records them as errors too, with their type."""
    global _WARM
    if warm and not _WARM:
        warm_up()
        _WARM = True
    announce(item.name)
    t0 = time.perf_counter()
    _fault(item.fault)
    files: dict[str, bytes] = {}
    row: dict[str, Any] = {"input": str(item.path), "name": item.name, "kind": item.kind}
    try:
        from ..model.params import Params

        p = Params({**params, **item.overrides()})
        if item.kind == "bag":
            doc, plans = _bag(item, p, grasps, files)
            row.update(bag_row(doc))
        else:
            plan = _mesh(item, p, grasps)
            plans = [plan]
            doc = plan.to_dict()
            row.update(plan_row(doc))
        files["plan.json"] = json.dumps(doc).encode()
        t = time.perf_counter()
        if pictures and plans:
            try:
                _pictures(plans[0], files)
            except Exception as exc:  # noqa: BLE001 - a picture is no reason to lose the plan
                note = f"pictures failed: {type(exc).__name__}: {_one_line(str(exc))}"
                row["error"] = f"{row['error']}; {note}" if row.get("error") else note
        row["t_render"] = time.perf_counter() - t
    except RopeCagingError as exc:
        row.update(status="error", error=_one_line(str(exc) or type(exc).__name__))
    row["t_task"] = time.perf_counter() - t0
    row["worker"] = worker_id()
    return {"row": row, "files": files}


def _one_line(text: str) -> str:
    return " ".join(text.split())[:500]


def _mesh(item: InputItem, p: Any, grasps: bool) -> Any:
    from ..perception.cloud import is_cloud_file

    if is_cloud_file(item.path):
        from ..model.errors import InputError
        from ..perception.cloud import load_cloud, plan_cloud

        plans = plan_cloud(load_cloud(item.path), p, grasps=grasps)
        if not plans:
            raise InputError(f"no object found in the point cloud {item.path}")
        plan = plans[0]
        plan.input["path"] = str(item.path)
        return plan
    from ..pipeline import plan_file

    return plan_file(item.path, p, grasps=grasps)


def _bag(item: InputItem, p: Any, grasps: bool, files: dict[str, bytes]
         ) -> tuple[dict[str, Any], list[Any]]:
    """Replay a bag into an output bag (returned as files under out_bag/); the document holds
    the replay report and the plan of every planned message."""
    from ..service.replay import BagError, replay
    from ..service import planning as logic

    base = logic.default_planners()
    made: list[Any] = []

    def mesh(*args: Any, **kwargs: Any) -> Any:
        made.append(None)
        made[-1] = base.mesh(*args, **kwargs)
        return made[-1]

    def cloud(*args: Any, **kwargs: Any) -> Any:
        made.append(None)
        result = base.cloud(*args, **kwargs)
        plans = [result] if hasattr(result, "grasps") else list(result)
        made[-1] = plans[0] if plans else None
        return result

    planners = logic.Planners(mesh, cloud)  # replay plans grasps always, as the node does
    with tempfile.TemporaryDirectory(prefix="rope_caging_batch_") as tmp:
        out = Path(tmp) / "out_bag"
        try:
            report = replay(item.path, out, topics=item.topics, params=p, progress=False,
                            planners=planners, stream=io.StringIO())
            error = None
        except BagError as exc:
            report, error = exc.report, _one_line(str(exc))
            if report is None:
                raise
        if out.exists():
            for f in sorted(out.rglob("*")):
                if f.is_file():
                    files[f"out_bag/{f.relative_to(out)}"] = f.read_bytes()
    plans = [m for m in made if m is not None]
    ok = [t for t in report.timings if t.success]
    entries = []
    for t, plan in zip(ok, plans):
        entries.append({"topic": t.topic, "stamp": list(t.stamp), "bag_time": t.bag_time,
                        "plan": plan.to_dict()})
    doc = {"schema": "rope_caging.batch_bag/1", "replay": report.to_dict(), "error": error,
           "plans": entries}
    return doc, plans
