"""Plans overlapping in threads, numba's threading layer, and the anytime (batched) stretching
that deadlines use: batches give the same rings as one call."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import ListLogger

from rope_caging.objects import shapes
from rope_caging.mesh.field import compute_field
from rope_caging.model.params import Params
from rope_caging.mesh.prepare import prepare_mesh
from rope_caging.mesh.rings import initial_rings
from rope_caging.service import planning as L
from rope_caging.mesh.stretch import coarse_to_fine, stretch_all, threading_layer
from rope_caging.mesh.topology import critical_points

HERE = Path(__file__).resolve().parent


def test_service_and_topic_plans_overlap_in_threads_without_aborting():
    """Under numba's workqueue layer (not threadsafe: concurrent entry aborts the process with
    exit 134) two service threads and the topic worker plan at the same time; every plan must
    succeed. A subprocess, because an abort would take pytest down with it."""
    # the script imports this tree's rope_caging, whatever is installed
    path = os.pathsep.join(p for p in (str(HERE.parent), os.environ.get("PYTHONPATH")) if p)
    env = dict(os.environ, NUMBA_THREADING_LAYER="workqueue", PYTHONPATH=path)
    proc = subprocess.run([sys.executable, str(HERE / "concurrent_plans.py"), "3"], env=env,
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, (proc.returncode, proc.stdout[-2000:], proc.stderr[-2000:])
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert "workqueue" in report["threading_layer"]
    assert report["service_ok"] == report["service_answers"] == 6
    assert all(n > 0 for n in report["service_grasps"])  # the bottle's neck is graspable
    assert report["topic_plans"] >= 1 and report["published"] == report["topic_plans"]
    assert report["overlapping_pairs"] > 0  # plans really ran at the same time
    assert report["errors"] == []


def test_threading_layer_is_reported():
    name, safe, threads = threading_layer()
    assert name in ("tbb", "omp", "workqueue") and threads >= 1
    assert safe == (name != "workqueue")
    line = L.threading_report()
    assert name in line and ("NOT threadsafe" in line) == (not safe)


def test_plannercore_logs_the_threading_layer_at_start():
    log = ListLogger()
    core = L.PlannerCore({}, Params, lambda m: None, log, L.Planners(None, None)).start()
    core.stop()
    assert any(m.startswith("numba threading layer: ") for m in log.messages())


@pytest.mark.parametrize("n", [0, 1, 2, 5, 8, 13, 64, 100])
def test_coarse_to_fine_is_a_permutation_that_spreads(n):
    order = coarse_to_fine(n)
    assert sorted(order.tolist()) == list(range(n))
    if n >= 8:  # the first half of the order touches every quarter of the range
        first = order[: n // 2]
        assert len({int(i) * 4 // n for i in first}) == 4


@pytest.fixture(scope="module")
def bottle_sleeves():
    m = shapes.bottle(faces_hint=3000)
    surface, _ = prepare_mesh(np.asarray(m.vertices), np.asarray(m.faces), Params())
    field = compute_field(surface, np.array([0.0, 0.0, 1.0]), 0.002)
    sleeves = initial_rings(surface, field.values, critical_points(surface, field), 20)
    return surface, sleeves


def test_batched_stretching_gives_the_same_rings_as_one_call(bottle_sleeves):
    surface, sleeves = bottle_sleeves
    whole, work = stretch_all(surface, sleeves, 2000)
    batched, work_b = stretch_all(surface, sleeves, 2000, deadline=time.monotonic() + 3600, batch=3)
    assert len(batched) == len(whole) == len(sleeves)
    for (s1, a), (s2, b) in zip(whole, batched):
        assert s1 == s2
        assert np.array_equal(a.edges, b.edges) and np.allclose(a.t, b.t, rtol=0, atol=0)
    assert np.array_equal(work, work_b)


def test_past_deadline_stretches_nothing(bottle_sleeves):
    surface, sleeves = bottle_sleeves
    out, work = stretch_all(surface, sleeves, 2000, deadline=time.monotonic() - 1.0)
    assert out == [None] * len(sleeves) and not work.any()
