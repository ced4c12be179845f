"""Batch runs (rope-caging batch): inputs and their options, summary rows read from plan JSON,
a real batch on the local Dask engine with 2 workers over generated meshes, a broken mesh, a
worker crash, a hung input past its timeout and a generated bag; resume, Ctrl-C and --compare.

Expected values are computed here from the files the test wrote (Euler characteristic, the
plan JSON, the output bag read back with rosbags), not with the batch code."""
from __future__ import annotations

import csv
import io
import json
import os
import shutil
import signal
import sys
import threading
import time
from pathlib import Path

import pytest

from rope_caging.objects import shapes
from rope_caging.batch.inputs import FAULTS_ENV, expand
from rope_caging.batch.progress import Progress
from rope_caging.batch.report import bag_row, plan_row
from rope_caging.cli import main

FAST = {"num_isovalues": 20, "samples_per_ring": 8, "perception.resolution": 0.005,
        "perception.max_faces": 3000}
MESHES = {"torus.ply": ("torus", 400), "bottle.ply": ("bottle", 600), "sphere.ply": ("sphere", 300)}


def write_mesh(path: Path, shape: str, faces: int) -> None:
    shapes.SHAPES[shape](faces_hint=faces).export(path)


def genus_of_file(path: Path) -> int:
    """Genus from the Euler characteristic of the file's (welded) triangles."""
    import trimesh

    m = trimesh.load(path, force="mesh", process=True)
    chi = len(m.vertices) - len(m.edges_unique) + len(m.faces)
    return (2 - chi) // 2


# ------------------------------------------------------------------------------------------------
# without the engine


def test_expand_directories_bags_and_list_options(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    (tmp_path / "a" / "cup.ply").write_text("x")
    (tmp_path / "b" / "cup.ply").write_text("y")
    (tmp_path / "b" / "notes.md").write_text("ignored")
    bag = tmp_path / "b" / "rec"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: {}")
    (bag / "rec_0.mcap").write_bytes(b"")
    (tmp_path / "knot.obj").write_text("z")
    archive = tmp_path / "b" / "archive"  # loose single-file bags: one input each
    archive.mkdir()
    (archive / "run1.mcap").write_bytes(b"")
    (archive / "run2.db3").write_bytes(b"")
    lst = tmp_path / "list.txt"
    lst.write_text("# catalogue\nknot.obj --units mm --set num_isovalues=30 --timeout 9\n"
                   "a   # a directory\nb/rec --topics /camera/points\n")
    items = expand([lst, tmp_path / "b"])
    by = {(it.path.parent.name, it.path.name): it for it in items}
    assert set(by) == {(tmp_path.name, "knot.obj"), ("a", "cup.ply"), ("b", "cup.ply"),
                       ("b", "rec"), ("archive", "run1.mcap"), ("archive", "run2.db3")}
    assert by[("archive", "run1.mcap")].kind == by[("archive", "run2.db3")].kind == "bag"
    knot = by[(tmp_path.name, "knot.obj")]
    assert knot.overrides() == {"mesh_units": "mm", "num_isovalues": 30} and knot.timeout == 9
    assert by[("b", "rec")].kind == "bag" and by[("a", "cup.ply")].kind == "mesh"
    assert by[("b", "rec")].topics == ["/camera/points"]  # listed before the directory b
    names = [it.name for it in items]
    assert len(set(names)) == len(names)  # the two cup.ply get distinct folders
    with pytest.raises(Exception, match="does not exist"):
        expand([tmp_path / "nope.ply"])
    with pytest.raises(Exception, match="not a mesh"):
        expand([tmp_path / "b" / "notes.md"])


def test_rows_read_cage_records_and_mark_their_absence():
    ring = {"id": 0, "length": 0.1}
    doc = {"mesh": {"faces": 10, "vertices": 7, "genus": 1},
           "rings": [dict(ring, cage={"kind": "topological", "margin": None}),
                     dict(ring, cage={"kind": "geometric", "margin": 0.012}),
                     dict(ring, cage={"kind": "geometric", "margin": 0.03}),
                     dict(ring, cage={"kind": "none", "margin": 0.5, "reason": "unstable"}),
                     dict(ring)],
           "grasps": [{}, {}], "rejected_grasps": 3, "timing_s": {"prepare": 0.5, "total": 2.0}}
    r = plan_row(doc)
    assert (r["rings"], r["rings_topological"], r["rings_geometric"], r["rings_none"],
            r["rings_unclassified"]) == (5, 1, 2, 1, 1)
    assert r["best_margin"] == 0.03  # a non-cage's margin never counts
    assert (r["grasps"], r["faces"], r["genus"], r["t_total"]) == (2, 10, 1, 2.0)
    today = plan_row({"mesh": {"faces": 4}, "rings": [ring, ring], "grasps": []})
    assert today["rings_unclassified"] == 2 and today["best_margin"] is None
    assert today["complete"] is None
    bag = bag_row({"replay": {"planned": 1, "messages": [{"success": True}, {"success": False,
                                                                             "message": "bad"}]},
                   "plans": [{"plan": doc}]})
    assert bag["status"] == "ok" and bag["messages"] == 2
    assert "1 of 2 messages failed" in bag["error"]


def test_without_the_engine_the_command_says_what_to_install(monkeypatch, tmp_path, capsys):
    write_mesh(tmp_path / "s.ply", "sphere", 200)
    monkeypatch.setitem(sys.modules, "distributed", None)
    assert main(["batch", str(tmp_path / "s.ply"), "--out", str(tmp_path / "o")]) == 2
    assert "pip install -e '.[batch]'" in capsys.readouterr().err


def test_progress_plain_lines_and_terminal_bar():
    s = io.StringIO()
    p = Progress(3, s, tty=False)
    p.finished("a", "ok", 1.0)
    p.finished("b", "timeout", None)
    lines = s.getvalue().splitlines()
    assert lines[0].startswith("batch: a: ok in 1.0 s | 1/3 (ok 1, error 0, timeout 0)")
    assert all(w in lines[1] for w in ("2/3", "timeout 1", "/min", "ETA"))
    t = io.StringIO()
    q = Progress(2, t, tty=True)
    q.finished("a", "ok", 1.0)
    q.close()
    assert t.getvalue().startswith("\r[") and "1/2" in t.getvalue() and "ETA" in t.getvalue()


def test_which_records_a_rerun_reuses():
    from rope_caging.batch.run import _reusable

    ok = {"key": "k", "status": "ok", "pictures": False}
    assert _reusable(ok, "k", None, retry=True, pictures=False)
    assert not _reusable(ok, "other", None, retry=False, pictures=False)  # parameters changed
    assert not _reusable(ok, "k", None, retry=False, pictures=True)  # thumbnails wanted now
    err = {"key": "k", "status": "error"}
    assert _reusable(err, "k", None, retry=False, pictures=True)
    assert not _reusable(err, "k", None, retry=True, pictures=True)
    slow = {"key": "k", "status": "timeout", "timeout": 10.0}
    assert _reusable(slow, "k", 10.0, retry=False, pictures=True)
    assert not _reusable(slow, "k", 60.0, retry=False, pictures=True)  # a longer limit: try again
    assert not _reusable(slow, "k", None, retry=False, pictures=True)
    assert not _reusable(None, "k", None, retry=False, pictures=True)


class KilledWorker(Exception):
    """Named as Dask's: the driver tells a dead worker by the exception's type name."""


class _Future:
    def __init__(self, key: str, status: str, result=None, fetch_error=None) -> None:
        self.key, self.status, self._result, self._fetch_error = key, status, result, fetch_error
        self.cancelled = False

    def done(self) -> bool:
        return True

    def result(self, timeout=None):
        if self._fetch_error is not None:
            raise self._fetch_error
        return self._result

    def exception(self):
        return self._fetch_error

    def cancel(self) -> None:
        self.cancelled = True


class ScriptedEngine:
    """Answers each submission of an input with the next outcome scripted for it."""

    def __init__(self, script: dict[str, list[str]]) -> None:
        self.script, self.submitted, self.futures = script, [], []

    def submit(self, fn, item, *args):
        self.submitted.append(item.name)
        outcome = self.script[item.name].pop(0)
        row = {"input": str(item.path), "name": item.name, "kind": item.kind, "status": "ok"}
        fut = {"ok": lambda: _Future(item.name, "finished", {"row": row, "files": {}}),
               # finished on its worker, which died before the driver fetched the result
               "lost": lambda: _Future(item.name, "finished", fetch_error=KilledWorker("gone")),
               "cancelled": lambda: _Future(item.name, "cancelled"),
               "crash": lambda: _Future(item.name, "error", fetch_error=KilledWorker("died")),
               }[outcome]()
        self.futures.append(fut)
        return fut

    def forget(self, name: str) -> None:
        pass

    def started(self, name: str):
        return (0.0, "w1")  # every task had started: only a lost result earns another run

    def processing(self) -> dict:
        return {}


def test_a_result_lost_with_its_worker_is_planned_again(tmp_path):
    from rope_caging.batch.inputs import InputItem
    from rope_caging.batch.run import BatchResult, _drive

    script = {"a": ["lost", "ok"], "b": ["cancelled", "ok"], "c": ["lost", "lost"],
              "d": ["crash"], "e": ["ok"]}
    items = [InputItem(tmp_path / f"{n}.ply", "mesh", name=n) for n in script]
    engine = ScriptedEngine({k: list(v) for k, v in script.items()})
    rows: dict = {}
    result = BatchResult([])
    _drive(engine, [(it, f"key-{it.name}", None) for it in items], {}, True, False, False,
           tmp_path, rows, Progress(len(items), io.StringIO(), tty=False), result,
           threading.Event())
    assert sorted(engine.submitted) == ["a", "a", "b", "b", "c", "c", "d", "e"]
    assert {n: r["status"] for n, r in rows.items()} == {
        "a": "ok", "b": "ok", "c": "error", "d": "error", "e": "ok"}
    assert "lost, again" in rows["c"]["error"] and "died while planning" in rows["d"]["error"]
    assert result.ran == 5
    for n in script:  # each input's record is on disk, and marks the final outcome
        rec = json.loads((tmp_path / "items" / n / "record.json").read_text())
        assert rec["status"] == rows[n]["status"] and rec["key"] == f"key-{n}"
    # a lost result's future is cancelled, so that Dask does not compute it a second time
    assert all(f.cancelled for f in engine.futures if f.status == "finished" and f._fetch_error)


# ------------------------------------------------------------------------------------------------
# a real batch on the local engine (inputs that kill their worker: --fault exit | segfault)


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    pytest.importorskip("distributed")
    pytest.importorskip("pyarrow")
    from rope_caging.batch.run import run_batch
    from rope_caging.model.params import Params
    from rope_caging.service.replay import write_example_bag

    d = tmp_path_factory.mktemp("batch_in")
    for name, (shape, faces) in MESHES.items():
        write_mesh(d / name, shape, faces)
    (d / "broken.obj").write_text("v 0 0 0\nv 1 0 0\nf 1 2 3\n")
    shutil.copy(d / "sphere.ply", d / "hang.ply")
    shutil.copy(d / "sphere.ply", d / "crash.ply")
    shutil.copy(d / "sphere.ply", d / "segv.ply")
    write_example_bag(d / "scene", "mcap", "torus", count=1, faces=400)
    lst = d / "inputs.txt"
    # the hung and the crashing inputs first, so that the rest runs on recycled workers
    lst.write_text("hang.ply --fault hang --timeout 3\ncrash.ply --fault exit\n"
                   "segv.ply --fault segfault\ntorus.ply\nbroken.obj\nscene --topics /object/mesh\n"
                   "bottle.ply\nsphere.ply\n")
    os.environ[FAULTS_ENV] = "1"
    out = tmp_path_factory.mktemp("batch_out")
    log = io.StringIO()
    # no warm-up: only the hung input has a timeout, and it hangs before any import
    res = run_batch([lst], out, Params(FAST), workers=2, stream=log, warm=False)
    return {"in": d, "out": out, "list": lst, "result": res, "log": log.getvalue()}


def rows_by_name(out: Path) -> dict[str, dict]:
    with open(out / "summary.csv", newline="") as fh:
        return {r["name"]: r for r in csv.DictReader(fh)}


def test_batch_records_every_input_and_goes_on_past_failures(batch):
    res, rows = batch["result"], rows_by_name(batch["out"])
    assert res.ran == 8 and not res.interrupted and res.workers == 2
    status = {n: r["status"] for n, r in rows.items()}
    assert status == {"hang.ply": "timeout", "crash.ply": "error", "segv.ply": "error",
                      "torus.ply": "ok",
                      "broken.obj": "error", "scene": "ok", "bottle.ply": "ok", "sphere.ply": "ok"}
    assert rows["hang.ply"]["error"] == ("exceeded the timeout of 3 s; its worker process was "
                                         "killed and restarted")
    assert "worker process died" in rows["crash.ply"]["error"]
    assert "worker process died" in rows["segv.ply"]["error"]
    assert "broken.obj" in rows["broken.obj"]["error"] and "\n" not in rows["broken.obj"]["error"]
    assert all(r["worker"] for r in rows.values() if r["status"] == "ok")
    assert "8/8 (ok 4, error 3, timeout 1)" in batch["log"]


def test_batch_rows_agree_with_the_plans_and_the_files(batch):
    out, rows = batch["out"], rows_by_name(batch["out"])
    for name in MESHES:
        plan = json.loads((out / "items" / name / "plan.json").read_text())
        r = rows[name]
        assert int(r["faces"]) == plan["mesh"]["faces"]
        assert int(r["genus"]) == genus_of_file(batch["in"] / name)
        assert int(r["rings"]) == len(plan["rings"])
        no_cage = sum("cage" not in ring for ring in plan["rings"])
        assert int(r["rings_unclassified"]) == no_cage
        if no_cage == len(plan["rings"]):
            assert r["best_margin"] == ""  # nothing invented
        assert int(r["grasps"]) == len(plan["grasps"])
        assert float(r["t_total"]) == pytest.approx(plan["timing_s"]["total"])
        assert (out / "items" / name / "thumb.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert int(rows["torus.ply"]["genus"]) == 1 and int(rows["sphere.ply"]["genus"]) == 0


def test_batch_bag_input_gets_its_output_bag(batch):
    from rosbags.rosbag2 import Reader

    out, rows = batch["out"], rows_by_name(batch["out"])
    with Reader(out / "items" / "scene" / "out_bag") as reader:
        counts: dict[str, int] = {}
        for conn, _t, _raw in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
    inputs = counts.get("/object/mesh", 0)  # the list entry plans this topic only
    assert inputs == 1 and counts["/rope_caging/plan"] == inputs
    doc = json.loads((out / "items" / "scene" / "plan.json").read_text())
    assert int(rows["scene"]["messages"]) == inputs
    assert int(rows["scene"]["grasps"]) == sum(len(e["plan"]["grasps"]) for e in doc["plans"])


def test_batch_parquet_matches_csv_and_index_links_exist(batch):
    import pyarrow.parquet as pq

    out = batch["out"]
    table = pq.read_table(out / "summary.parquet").to_pylist()
    rows = rows_by_name(out)
    assert [t["name"] for t in table] == list(rows)
    for t in table:
        r = rows[t["name"]]
        assert t["status"] == r["status"]
        assert ("" if t["grasps"] is None else str(t["grasps"])) == r["grasps"]
    page = (out / "index.html").read_text()
    for name in ("torus.ply", "bottle.ply", "sphere.ply", "scene"):
        assert f'href="items/{name}/view.html"' in page and f'src="items/{name}/thumb.png"' in page
        assert (out / "items" / name / "view.html").stat().st_size > 1000
    assert 'src="items/broken.obj/thumb.png"' not in page


def test_batch_rerun_resumes_without_running_anything(batch):
    from rope_caging.batch.run import run_batch
    from rope_caging.model.params import Params

    before = (batch["out"] / "summary.csv").read_text()
    res = run_batch([batch["list"]], batch["out"], Params(FAST), workers=2, stream=io.StringIO())
    assert (res.ran, res.skipped, res.workers) == (0, 8, 0)  # no engine was even started
    assert (batch["out"] / "summary.csv").read_text() == before


def test_compare_reports_changes_and_gates_on_regressions(batch, tmp_path, capsys):
    a = batch["out"]
    assert main(["batch", "--compare", str(a), str(a)]) == 0
    b = tmp_path / "b"
    shutil.copytree(a, b)
    rows = list(rows_by_name(b).values())
    for r in rows:
        if r["name"] == "bottle.ply":
            r["status"], r["error"] = "error", "mesh is open"
        if r["name"] == "torus.ply":
            r["t_total"] = str(float(r["t_total"]) * 1.2)
    with open(b / "summary.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    capsys.readouterr()
    assert main(["batch", "--compare", str(a), str(b)]) == 1
    text = capsys.readouterr().out
    assert "bottle.ply: status ok -> error (mesh is open)" in text
    assert "torus.ply: time x1.20" in text and "REGRESSION: 1 inputs newly fail" in text
    assert main(["batch", "--compare", str(a), str(b), "--max-new-failures", "1"]) == 0


def test_ctrl_c_keeps_what_finished_and_the_rerun_resumes(batch, tmp_path):
    from rope_caging.batch.run import run_batch
    from rope_caging.model.params import Params

    d = batch["in"]
    lst = tmp_path / "stuck.txt"
    # the timeout only matters if the Ctrl-C were lost: the test then fails instead of hanging
    lst.write_text(f"{d / 'torus.ply'}\n{d / 'hang.ply'} --fault hang --timeout 300\n")
    out = tmp_path / "out"
    record = out / "items" / "torus.ply" / "record.json"

    def press_ctrl_c() -> None:  # once torus is done; the hung input keeps the batch running
        deadline = time.monotonic() + 240
        while not record.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(0.3)
        os.kill(os.getpid(), signal.SIGINT)

    thread = threading.Thread(target=press_ctrl_c, daemon=True)
    thread.start()
    log = io.StringIO()
    res = run_batch([lst], out, Params(FAST), workers=1, pictures=False, stream=log, warm=False)
    thread.join()
    assert res.interrupted and "interrupted" in log.getvalue()
    rows = rows_by_name(out)
    assert list(rows) == ["torus.ply"] and rows["torus.ply"]["status"] == "ok"
    assert not (out / "items" / "hang.ply").exists()
    # resume: what finished before Ctrl-C is done with these parameters (no engine needed)
    lst.write_text(f"{d / 'torus.ply'}\n")
    res = run_batch([lst], out, Params(FAST), workers=1, pictures=False, stream=io.StringIO(),
                    warm=False)
    assert (res.ran, res.skipped) == (0, 1)
    assert {r["name"]: r["status"] for r in res.rows} == {"torus.ply": "ok"}


def test_ctrl_c_only_sets_the_drivers_flag_and_a_second_one_raises():
    """The batch's SIGINT handler (main thread): the first Ctrl-C sets the event the driver
    polls and raises nothing where it lands (inside an engine call it could be swallowed), a
    second one raises KeyboardInterrupt, and the handler before is back afterwards."""
    from rope_caging.batch.run import _ctrl_c

    before = signal.getsignal(signal.SIGINT)
    with _ctrl_c() as pressed:
        assert not pressed.is_set()
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)  # the handler runs in this (the main) thread
        assert pressed.is_set()
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.5)
    assert signal.getsignal(signal.SIGINT) is before
    # off the main thread there is no handler to install: an event that stays clear
    seen = {}

    def off_main() -> None:
        with _ctrl_c() as ev:
            seen["set"] = ev.is_set()

    t = threading.Thread(target=off_main)
    t.start()
    t.join()
    assert seen == {"set": False} and signal.getsignal(signal.SIGINT) is before
