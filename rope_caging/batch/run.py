"""The batch driver: expand inputs, skip what is done, run the rest on the engine, write DIR.

Layout of DIR::

    summary.parquet, summary.csv   one row per input (report.COLUMNS + stage times)
    index.html                     one thumbnail per input, linking to its interactive view
    batch.json                     how the last run went (engine, workers, counts, wall time)
    items/<name>/record.json       status, fingerprint and row of one input (written last)
    items/<name>/plan.json         the plan (bags: the replay report and one plan per message)
    items/<name>/thumb.png, view.html, out_bag/   picture, interactive view, replayed bag
"""
from __future__ import annotations

import datetime as dt
import json
import os
import shutil
import signal
import sys
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Sequence, TextIO

from .. import __version__
from ..model.errors import InputError, RopeCagingError
from ..model.params import Params
from .engine import Engine, describe_death
from .inputs import FAULTS_ENV, InputItem, expand, fingerprint
from .progress import Progress
from .report import write_index, write_summary

POLL_S = 0.2  # [s] how often the driver looks at its tasks
STARTUP_GRACE_S = 300.0  # [s] beyond its timeout, for a task to start on a cold worker
RESULT_WAIT_S = 60.0  # [s] for a finished task's result to arrive from its worker


@dataclass
class BatchResult:
    """What one run did. ``rows`` covers every input that has a result, in input order."""

    rows: list[dict[str, Any]]
    ran: int = 0
    skipped: int = 0
    interrupted: bool = False
    wall_s: float = 0.0
    counts: dict[str, int] = field(default_factory=dict)
    workers: int = 0


def _record_path(out: Path, item: InputItem) -> Path:
    return out / "items" / item.name / "record.json"


def _load_record(out: Path, item: InputItem) -> dict[str, Any] | None:
    try:
        return json.loads(_record_path(out, item).read_text())
    except (OSError, ValueError):
        return None


def _reusable(rec: dict[str, Any] | None, key: str, timeout: float | None, retry: bool,
              pictures: bool) -> bool:
    if not rec or rec.get("key") != key:
        return False
    status = rec.get("status")
    if status == "ok":  # a run without pictures does not satisfy one that wants them
        return rec.get("pictures", True) or not pictures
    if retry:
        return False
    if status == "timeout":  # a longer limit deserves another try
        before = rec.get("timeout")
        return timeout is not None and before is not None and timeout <= before
    return status == "error"


def _store(out: Path, item: InputItem, key: str, row: dict[str, Any], files: dict[str, bytes],
           timeout: float | None, pictures: bool) -> None:
    """Replace the item's folder contents; record.json goes last, so it marks a complete result."""
    d = out / "items" / item.name
    if d.exists():
        shutil.rmtree(d)
    d.mkdir(parents=True)
    for rel, data in files.items():
        p = d / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(data)
    row = {**row, "key": key}
    tmp = d / "record.json.tmp"
    tmp.write_text(json.dumps({"key": key, "status": row["status"], "timeout": timeout,
                               "pictures": pictures, "row": row,
                               "finished": dt.datetime.now(dt.timezone.utc).isoformat()}))
    os.replace(tmp, d / "record.json")


def _failed_row(item: InputItem, status: str, error: str, worker: str | None = None
                ) -> dict[str, Any]:
    return {"input": str(item.path), "name": item.name, "kind": item.kind, "status": status,
            "error": error, "worker": worker}


def run_batch(inputs: Sequence[str | Path], out: str | Path, params: Params | None = None, *,
              workers: int = 2, address: str | None = None, timeout: float | None = None,
              grasps: bool = True, pictures: bool = True, retry: bool = False,
              stream: TextIO | None = None, tty: bool | None = None,
              warm: bool = True) -> BatchResult:
    """Plan every input on the engine (an embedded local cluster of ``workers`` processes, or the
    scheduler at ``address``), writing DIR as described above. ``timeout`` [s] per input (None:
    none; a list entry's ``--timeout`` wins). Inputs whose record matches their fingerprint are
    skipped (``retry``: except errors and timeouts). Ctrl-C cancels what runs and keeps what
    finished (``interrupted`` in the result). ``warm``: each worker plans a tiny object before its
    first task starts its clock (keeps imports and kernel loading out of the timeouts)."""
    t_start = time.perf_counter()
    stream = stream or sys.stderr
    params = params or Params()
    out = Path(out)
    items = expand(inputs)
    if not items:
        raise InputError("no input found (give mesh files, bags, directories or a list file)")
    if any(it.fault for it in items) and os.environ.get(FAULTS_ENV) != "1":
        raise InputError(f"--fault is a test hook; set {FAULTS_ENV}=1 to use it")
    out.mkdir(parents=True, exist_ok=True)
    base = dict(params)
    rows: dict[str, dict[str, Any]] = {}
    todo: list[tuple[InputItem, str, float | None]] = []
    skipped = 0
    for it in items:
        limit = it.timeout if it.timeout is not None else timeout
        try:
            effective = dict(Params({**base, **it.overrides()}))
        except RopeCagingError as exc:
            rows[it.name] = _failed_row(it, "error", str(exc))
            continue
        key = fingerprint(it, effective, grasps, __version__)
        rec = _load_record(out, it)
        if _reusable(rec, key, limit, retry, pictures):
            rows[it.name] = rec["row"]
            skipped += 1
        else:
            todo.append((it, key, limit))

    result = BatchResult([], skipped=skipped)
    if skipped:
        print(f"batch: {skipped} of {len(items)} inputs already done with these parameters "
              "(skipped)", file=stream, flush=True)
    engine = None
    progress = Progress(len(todo), stream, tty)
    try:
        with _ctrl_c() as pressed:
            if todo:
                engine = Engine(workers=workers, address=address)
                result.workers = engine.n_workers()
                print(f"batch: {len(todo)} inputs on {result.workers} Dask worker(s) "
                      f"({address or 'embedded local cluster'})", file=stream, flush=True)
                _drive(engine, todo, base, grasps, pictures, warm, out, rows, progress, result,
                       pressed)
    except KeyboardInterrupt:
        result.interrupted = True
        print(f"\nbatch: interrupted; {progress.done} of {len(todo)} finished this run and are "
              "kept; run the same command again to resume", file=stream, flush=True)
    finally:
        progress.close()
        if engine is not None:
            try:
                engine.close()
            except (Exception, KeyboardInterrupt):  # noqa: BLE001 - already shutting down
                pass
        result.rows = [rows[it.name] for it in items if it.name in rows]
        result.wall_s = time.perf_counter() - t_start
        _finish(out, result, items, params, workers, address, timeout)
    return result


@contextmanager
def _ctrl_c() -> Iterator[threading.Event]:
    """An event set by Ctrl-C (SIGINT) while the block runs, in the main thread; elsewhere one
    that is never set. The handler only sets it (a second Ctrl-C raises KeyboardInterrupt as
    usual): raised inside the engine's client calls, a KeyboardInterrupt can be swallowed there,
    and the batch would run on until its timeouts; the driver raises it itself instead."""
    pressed = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield pressed
        return

    def handler(signum: int, frame: Any) -> None:
        if pressed.is_set():
            raise KeyboardInterrupt
        pressed.set()

    before = signal.signal(signal.SIGINT, handler)
    try:
        yield pressed
    finally:
        signal.signal(signal.SIGINT, before)


def _drive(engine: Engine, todo: list[tuple[InputItem, str, float | None]], base: dict[str, Any],
           grasps: bool, pictures: bool, warm: bool, out: Path, rows: dict[str, dict[str, Any]],
           progress: Progress, result: BatchResult, pressed: threading.Event) -> None:
    from .task import run_task

    pending: dict[Any, tuple[InputItem, str, float | None]] = {}

    def submit(entry: tuple[InputItem, str, float | None]) -> None:
        engine.forget(entry[0].name)
        pending[engine.submit(run_task, entry[0], base, grasps, pictures, warm)] = entry

    for entry in todo:
        submit(entry)
    innocent: set[str] = set()  # names whose worker we killed for another task's timeout
    retried: set[str] = set()

    def done(item: InputItem, key: str, limit: float | None, row: dict[str, Any],
             files: dict[str, bytes]) -> None:
        _store(out, item, key, row, files, limit, pictures)
        rows[item.name] = {**row, "key": key}
        result.ran += 1
        progress.finished(item.name, row["status"], row.get("t_task"))

    recycling: set[str] = set()
    threads: list[threading.Thread] = []
    recycle_errors: list[str] = []

    def recycle(worker: str, fut: Any) -> None:
        # restart first, cancel after: a cancelled task frees its slot on the scheduler while
        # the worker's thread still hangs, and the next task sent there would die with it
        err = engine.recycle(worker)
        fut.cancel()
        if err:
            recycle_errors.append(f"restarting worker {worker} failed: {err}")

    assigned: dict[str, float] = {}  # task key -> when the scheduler was first seen running it
    last_look = 0.0
    while pending:
        if pressed.is_set():  # Ctrl-C (_ctrl_c)
            raise KeyboardInterrupt
        now = time.monotonic()
        if now - last_look > 2.0:  # a worker that hangs while starting up never announces
            last_look = now
            for worker, keys in engine.processing().items():
                for k in keys:
                    assigned.setdefault(k, now)
        for fut in [f for f in pending if f.done()]:
            item, key, limit = pending.pop(fut)
            res, exc, lost = _outcome(fut)
            if res is not None:
                done(item, key, limit, res["row"], res["files"])
                continue
            started = engine.started(item.name)
            # a task that died before it started (its worker was being recycled or died for
            # another task) gets one more try; so does a bystander of a recycled worker, and a
            # task whose result went down with its worker before the driver fetched it
            collateral = item.name in innocent or (item.name not in retried and (lost or (
                started is None and type(exc).__name__ == "KilledWorker")))
            if collateral:
                innocent.discard(item.name)
                retried.add(item.name)
                submit((item, key, limit))
                continue
            text = (f"its result was lost, again after one more run: {describe_death(exc)}" if lost
                    else describe_death(exc))
            done(item, key, limit, _failed_row(item, "error", text,
                                               started[1] if started else None), {})
        stuck = {f for f, (it, _k, lim) in pending.items()
                 if lim is not None and engine.started(it.name) is None and str(f.key) in assigned
                 and now - assigned[str(f.key)] > lim + STARTUP_GRACE_S}
        by_key = ({k: w for w, keys in engine.processing().items() for k in keys}
                  if stuck else {})
        for fut, (item, key, limit) in list(pending.items()):
            if limit is None:
                continue
            started = engine.started(item.name)
            if started is not None and now - started[0] > limit:
                worker, what = started[1], f"exceeded the timeout of {limit:g} s"
            elif fut in stuck and str(fut.key) in by_key:
                worker = by_key[str(fut.key)]
                what = f"did not start within {limit + STARTUP_GRACE_S:g} s (worker start-up hung)"
            else:
                continue
            del pending[fut]
            for it2, _k, _l in pending.values():  # tasks sharing that worker process
                s2 = engine.started(it2.name)
                if s2 is not None and s2[1] == worker:
                    innocent.add(it2.name)
            if worker not in recycling:  # in the background: the others' results keep coming
                recycling.add(worker)
                t = threading.Thread(target=recycle, args=(worker, fut), daemon=True)
                t.start()
                threads.append(t)
            msg = f"{what}; its worker process was killed and restarted"
            done(item, key, limit, _failed_row(item, "timeout", msg, worker), {})
        progress.tick()
        if pending:
            time.sleep(POLL_S)
    for t in threads:
        t.join()
    for line in recycle_errors:
        print(f"batch: {line}", file=progress.stream, flush=True)


def _outcome(fut: Any) -> tuple[dict[str, Any] | None, BaseException | None, bool]:
    """(result, exception, lost) of a done task. ``lost``: the task finished but its result, held
    by its worker until fetched, could not be fetched (that worker died, say running the next
    input, which crashed), or the scheduler cancelled the task; it deserves another run."""
    if fut.status == "error":
        return None, fut.exception(), False
    if fut.status == "finished":
        try:
            return fut.result(timeout=RESULT_WAIT_S), None, False
        except Exception as exc:  # noqa: BLE001 - any failure to fetch is a lost result
            fut.cancel()  # dask may be recomputing it; the driver submits it afresh instead
            return None, exc, True
    return None, RuntimeError(f"the engine reported the task {fut.status}"), True


def _finish(out: Path, result: BatchResult, items: list[InputItem], params: Params,
            workers: int, address: str | None, timeout: float | None) -> None:
    counts: dict[str, int] = {}
    for r in result.rows:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    result.counts = counts
    write_summary(result.rows, out)
    write_index(result.rows, out)
    (out / "batch.json").write_text(json.dumps({
        "schema": "rope_caging.batch/1", "version": __version__, "engine": "dask",
        "address": address, "workers": result.workers or workers, "timeout": timeout,
        "params": params.nested(),
        "inputs": len(items), "ran": result.ran, "skipped": result.skipped,
        "interrupted": result.interrupted, "counts": counts, "wall_s": result.wall_s,
        "finished": dt.datetime.now(dt.timezone.utc).isoformat()}, indent=1))
