"""Property-based fuzzing of every input the node and the CLI take (hypothesis; strategies in
test/strategies.py, the same builders bench/fuzz.py runs in volume).

Every case must end in a result or a clear error (a RopeCagingError subclass, BagError for bags),
an honest input must give exactly what it encodes, and one PlannerCore lives through all cases
and still answers a good request after each. Example counts are explicit and small: the whole
file runs in well under two minutes; bench/fuzz.py is for volume.
"""
from __future__ import annotations

import tempfile
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import strategies as S

HANG_GUARD_S = 300.0  # an infinite loop, not a slow case: no timing is asserted


@pytest.fixture(scope="module")
def stand_in_core():
    h = S.CoreHarness(S.StandInPlanners().planners())
    yield h
    h.close()


@pytest.fixture(scope="module")
def real_core():
    h = S.CoreHarness(S.real_planners())
    h.alive()  # numba compilation (or its cache) before the examples
    yield h
    h.close()


@settings(max_examples=400)
@given(S.clouds)
def test_cloud_layouts_and_bytes(case):
    """PointCloud2: any field order, datatype, endianness, padding, organised or not, NaN/inf,
    and lies in point_step / row_step / offsets / sizes / data -> exact points or InputError."""
    S.check_cloud(case)


@settings(max_examples=300)
@given(S.meshes)
def test_mesh_messages(case):
    """Mesh / StampedMesh with bad indices (past the end, 2**32-1, negative, not 3 per face),
    degenerate or duplicate faces, NaN/huge coordinates, empty -> the arrays or InputError."""
    S.check_mesh(case)


@settings(max_examples=400)
@given(S.parameter_changes)
def test_parameters(case):
    """Wrong types, out of range, NaN/inf, huge ints: Params() raises only ParameterError and
    check_parameters always answers (ok, reason)."""
    S.check_params(case)


@settings(max_examples=200)
@given(S.requests)
def test_service_requests(stand_in_core, case):
    """Both / neither of mesh and cloud, broken ones, any up, max_grasps 0 .. 2**32-1: an answer
    with success or a clear message that serialises; the core keeps answering."""
    with S.time_limit(HANG_GUARD_S):
        stand_in_core.request(case)


@settings(max_examples=100)
@given(st.one_of(S.clouds, S.meshes))
def test_topic_inputs(stand_in_core, case):
    """The topic path (submit -> worker): nothing raises in the caller, the worker never fails,
    what is published serialises, and the core keeps answering."""
    with S.time_limit(HANG_GUARD_S):
        stand_in_core.submit(case)
        stand_in_core.alive()


@settings(max_examples=40)
@given(S.bags)
def test_damaged_bags(case):
    """Truncated, bit-flipped, mislabelled, unknown-type or empty mcap / sqlite3 bags: a replay
    report or a BagError, never another exception."""
    planners = S.StandInPlanners().planners()
    with tempfile.TemporaryDirectory(prefix="fuzzbag") as tmp, S.time_limit(HANG_GUARD_S):
        S.check_bag(case, planners, Path(tmp))


@settings(max_examples=30)
@given(S.plans)
def test_whole_plans(real_core, case):
    """Small broken meshes (tori, cubes, soups with holes, flips, duplicates, far translations,
    odd parameters) through PlannerCore with the real planner: a plan or a clear error, and
    the core keeps answering."""
    with S.time_limit(HANG_GUARD_S):
        S.run_plan_case(real_core, case)
        real_core.alive()


def test_strategies_reach_the_layers_they_claim():
    """The random builders produce honest inputs, lies and both outcomes (results and clear
    errors), so the properties above are not checked on refusals only."""
    outcomes = {"cloud": set(), "mesh": set()}
    honest = {"cloud": 0, "mesh": 0}
    for seed in range(300):
        d = S.RandomDraw(seed)
        c = S.cloud_case(d)
        honest["cloud"] += c.expect is not None and len(c.expect) > 0
        outcomes["cloud"].add(S.check_cloud(c) is not None)
        m = S.mesh_case(d)
        honest["mesh"] += m.expect is not None
        outcomes["mesh"].add(S.check_mesh(m) is not None)
    assert outcomes == {"cloud": {True, False}, "mesh": {True, False}}
    assert honest["cloud"] > 50 and honest["mesh"] > 50
