"""Units in one place: every number-holding field of the result types declares its unit kind,
and scaling a plan to input units converts exactly the lengths (positions included)."""
from __future__ import annotations

import copy
import dataclasses
import inspect
import re

import numpy as np
import pytest
from test_ros_fixtures import make_plan

from rope_caging.model import results
from rope_caging.model.results import Plan, scale_lengths

RESULT_TYPES = [c for _, c in inspect.getmembers(results, inspect.isclass)
                if dataclasses.is_dataclass(c) and c.__module__ == results.__name__]
KINDS = {"m", "1", "s", "raw"}
NUMERIC = ("float", "ndarray", "Any")  # in the annotation: numbers whose unit is not obvious


def test_every_numeric_result_field_declares_its_unit_kind():
    assert {"Plan", "Ring", "Grasp", "Cage", "Field", "MeshInfo", "CriticalPoint"} <= {
        c.__name__ for c in RESULT_TYPES}
    names = {c.__name__ for c in RESULT_TYPES}
    missing, bad = [], []
    for cls in RESULT_TYPES:
        for f in dataclasses.fields(cls):
            ann = str(f.type)
            nested = any(n in ann.replace("list[", " ").replace("|", " ").split() for n in names)
            if "unit" not in f.metadata:
                if any(word in ann for word in NUMERIC) and not nested:
                    missing.append(f"{cls.__name__}.{f.name}: {ann}")
                continue
            unit = f.metadata["unit"]
            kinds = set(unit.values()) if isinstance(unit, dict) else {unit}
            if not kinds <= KINDS:
                bad.append(f"{cls.__name__}.{f.name}: {unit}")
    assert not missing, f"declare the unit kind (results.M, ONE, S, RAW) of {missing}"
    assert not bad, bad


def _full_plan() -> Plan:
    plan = make_plan(n_rings=3, grasps_per_ring=2)
    for r in plan.rings:
        r.initial_points, r.isovalue, r.moved = r.points * 1.1, 0.07, 0.004
    plan.rings[0].cage.escape_width, plan.rings[0].cage.family_extent = 0.01, 0.02
    for g in plan.grasps:
        g.pre_grasp_position, g.approach, g.retreat = g.position - 0.1, np.array([1.0, 0, 0]), \
            np.array([0, 0, 1.0])
        g.approach_distance, g.open_width, g.closing_width = 0.1, 0.08, 0.02
        g.margins = {"cage": 0.01, "table": 0.03, "note": "x", "count": 2}
    plan.support = {"normal": [0.0, 0.0, 1.0], "height": -0.02, "source": "lowest"}
    plan.critical_points = [results.CriticalPoint(vertex=1, value=0.05, kind="split")]
    return plan


def _leaves(obj, path=""):
    """(path, value) of every non-dataclass value of a result, through lists and dicts."""
    if dataclasses.is_dataclass(obj):
        for f in dataclasses.fields(obj):
            yield from _leaves(getattr(obj, f.name), f"{path}.{f.name}")
    elif isinstance(obj, list) and obj and dataclasses.is_dataclass(obj[0]):
        for i, x in enumerate(obj):
            yield from _leaves(x, f"{path}[{i}]")
    elif isinstance(obj, dict):
        for k, v in obj.items():
            yield f"{path}.{k}", v
    else:
        yield path, obj


# the lengths of a plan, listed independently of the metadata ([] = every element of a list)
LENGTHS = {".vertices", ".mesh.bbox_diagonal", ".field.values", ".critical_points[].value",
           ".support.height"}
LENGTHS |= {".rings[]." + n for n in ("points", "initial_points", "length", "initial_length",
                                      "moved", "isovalue", "cage.length", "cage.escape_length",
                                      "cage.margin", "cage.escape_width", "cage.family_extent")}
LENGTHS |= {".grasps[]." + n for n in ("position", "fingertips", "sample", "pre_grasp_position",
                                       "score", "width", "approach_distance", "open_width",
                                       "closing_width", "margins.cage", "margins.table")}


def test_scale_lengths_converts_the_lengths_and_nothing_else():
    plan = _full_plan()
    before = dict(_leaves(copy.deepcopy(plan)))
    scale_lengths(plan, 1000.0)
    after = dict(_leaves(plan))
    assert before.keys() == after.keys()
    seen = set()
    for path, old in before.items():
        new, general = after[path], re.sub(r"\[\d+\]", "[]", path)
        if general in LENGTHS and old is not None:  # a topological cage has no escape length
            seen.add(general)
            assert np.allclose(np.asarray(new, float), 1000.0 * np.asarray(old, float)), path
        elif isinstance(old, np.ndarray):
            assert np.array_equal(new, old), path
        else:
            assert new == old, path
    assert seen == LENGTHS  # the plan above has every length filled in


@pytest.mark.parametrize("k", [1.0, 0.001])
def test_scale_lengths_returns_the_plan(k):
    plan = make_plan()
    assert scale_lengths(plan, k) is plan
