"""The numba kernels compiled ahead: ``compile_ahead`` covers every specialisation the plans
call, a fresh process on a filled cache plans without compiling, the cache survives being
copied into an installed tree (new paths, new file times), and the build compiles with the
numba the package runs with."""
from __future__ import annotations

import ast
import json
import os
import re
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from rope_caging import kernels

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "rope_caging"

# a fresh process: plan the demo bottle (a geometric cage) and a torus (a topological one) and
# print numba's own per-kernel cache statistics
PLAN_AND_COUNT = """
import json, sys
from numba.core.registry import CPUDispatcher
from rope_caging.cli import main
assert main(["demo", "bottle", "--faces", "3000"]) == 0
assert main(["demo", "torus", "--faces", "2000"]) == 0
hits = misses = 0
compiled = []
for name, mod in list(sys.modules.items()):
    if name.startswith("rope_caging"):
        for attr, d in vars(mod).items():
            if isinstance(d, CPUDispatcher) and d.py_func.__module__ == name:
                hits += sum(d.stats.cache_hits.values())
                m = sum(d.stats.cache_misses.values())
                misses += m
                compiled += [f"{name}.{attr}"] * bool(m)
import rope_caging
from rope_caging.mesh.stretch import stretch_many
print("COUNTS " + json.dumps({"hits": hits, "misses": misses, "compiled": compiled,
                              "package": rope_caging.__file__,
                              "cache": str(stretch_many.stats.cache_path)}))
"""


def _njit_modules() -> set[str]:
    """Modules whose source decorates a function with numba's njit / jit (read with ast)."""
    out = set()
    for p in PKG.rglob("*.py"):
        tree = ast.parse(p.read_text())
        for fn in ast.walk(tree):
            if isinstance(fn, ast.FunctionDef):
                for dec in fn.decorator_list:
                    target = dec.func if isinstance(dec, ast.Call) else dec
                    name = (target.attr if isinstance(target, ast.Attribute)
                            else getattr(target, "id", ""))
                    if name in ("njit", "jit"):
                        out.add(".".join(p.relative_to(ROOT).with_suffix("").parts))
    return out


def test_every_kernel_module_is_listed():
    assert set(kernels.KERNEL_MODULES) == _njit_modules()
    found = kernels.dispatchers()
    assert {n.rsplit(".", 1)[0] for n in found} == set(kernels.KERNEL_MODULES)
    assert "rope_caging.mesh.stretch.stretch_many" in found and len(found) > 50


def test_the_warm_up_objects_are_closed_solids_on_the_table():
    for v, f in (kernels.warmup_mesh(), kernels.warmup_bottle()):
        # every edge in exactly two faces, once each way (closed, consistently oriented)
        e = {}
        for a, b, c in f:
            for u, w in ((a, b), (b, c), (c, a)):
                e[(u, w)] = e.get((u, w), 0) + 1
        assert all(n == 1 and e.get((w, u)) == 1 for (u, w), n in e.items())
        p = v[f]  # signed volume (divergence theorem): a solid, not a flat or folded sheet
        assert abs(np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum() / 6) > 1e-5
        assert abs(v[:, 2].min()) < 1e-12  # standing on z = 0


# a fresh process (the test process may have planned other objects already): compile ahead
# (ONLY_TORUS: the warm-up of before, for the check that this test can fail; then the first
# object alone is enough), then plan other objects, the rigid hand and a point cloud, and report
# every kernel that gained a specialisation
COVERAGE = """
import json, os, sys
from rope_caging import kernels
from rope_caging.model.params import Params
from rope_caging.objects.shapes import SHAPES
from rope_caging.pipeline import plan_mesh
if os.environ.get("ONLY_TORUS"):
    plan_mesh(*kernels.warmup_mesh())
else:
    kernels.compile_ahead()
sigs = lambda: {n: len(d.signatures) for n, d in kernels.dispatchers().items()}
before = sigs()
rigid = Params({"gripper.model": "rigid"})
cases = (("bottle", None), ("mug", None), ("genus2", None), ("chair", None), ("bottle", rigid),
         ("torus", rigid))
for shape, params in cases[:1] if os.environ.get("ONLY_TORUS") else cases:
    mesh = SHAPES[shape](faces_hint=3000)
    plan = plan_mesh(mesh.vertices, mesh.faces, params)
    assert plan.rings or shape == "chair", shape  # the chair: stretching, no cage
cloud = "no open3d"
try:
    from rope_caging.objects import synthetic
    from rope_caging.perception.cloud import plan_cloud
except ImportError as exc:  # open3d (the perception extra) or its system library missing
    cloud = str(exc)
else:
    if not os.environ.get("ONLY_TORUS"):
        plans = plan_cloud(synthetic.scan_object(SHAPES["bottle"]()).points)
        assert plans and plans[0].rings
        cloud = "planned"
grown = {n: (before[n], k) for n, k in sigs().items() if k != before[n]}
print("COVERAGE " + json.dumps({"before": sum(before.values()), "grown": grown, "cloud": cloud}))
"""


def _coverage(**env: str) -> dict:
    run = subprocess.run([sys.executable, "-c", COVERAGE], cwd=ROOT, env=_env(**env),
                         capture_output=True, text=True, timeout=1800)
    assert run.returncode == 0, run.stderr[-2000:]
    line = [x for x in run.stdout.splitlines() if x.startswith("COVERAGE ")]
    return json.loads(line[-1][len("COVERAGE "):])


def test_compile_ahead_covers_the_specialisations_plans_call():
    """After compile_ahead, plans of other objects, with the rigid hand, and from a point cloud
    add no specialisation to any kernel: nothing they call is missing from the cache it fills.
    The torus alone (the warm-up before) misses the escape-route and clearance kernels."""
    c = _coverage()
    assert c["before"] >= 20 and not c["grown"], c
    if c["cloud"] != "planned":
        warnings.warn(f"the point-cloud plan was not checked: {c['cloud']}")
    old = _coverage(ONLY_TORUS="1")
    assert {"rope_caging.cage.routes.group_support_kernel",
            "rope_caging.grasp.soft_kernels.face_clearance_kernel"} <= set(old["grown"]), old


def _env(**extra: str) -> dict[str, str]:
    env = dict(os.environ, NUMBA_NUM_THREADS="1", **extra)
    env.pop("NUMBA_DISABLE_JIT", None)
    return env


def _counts(out: str) -> dict:
    line = [x for x in out.splitlines() if x.startswith("COUNTS ")]
    assert line, out[-2000:]
    return json.loads(line[-1][len("COUNTS "):])


@pytest.fixture(scope="module")
def compiled() -> str:
    """``rope-caging compile`` run once in a fresh process (fills the sources' cache); its output."""
    run = subprocess.run([sys.executable, "-m", "rope_caging.cli", "compile"], cwd=ROOT,
                         env=_env(), capture_output=True, text=True, timeout=1200)
    assert run.returncode == 0, run.stderr[-2000:]
    assert re.search(r"numba kernels: \d+ specialisations compiled, \d+ loaded", run.stdout)
    return run.stdout


def test_a_fresh_process_on_a_compiled_cache_plans_without_compiling(compiled):
    run = subprocess.run([sys.executable, "-c", PLAN_AND_COUNT], cwd=ROOT, env=_env(),
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    c = _counts(run.stdout)
    assert c["misses"] == 0 and c["compiled"] == [], c
    assert c["hits"] >= 15  # the kernels were loaded from the cache, not skipped
    assert "compiling the numba kernels" not in run.stderr  # the CLI's notice


def test_the_cache_survives_the_copy_an_install_makes(tmp_path, compiled):
    """What a wheel carries: the package's sources and its __pycache__/*.nbi, *.nbc, copied to
    another directory with new file times. A fresh process importing that copy loads every
    kernel from the copied cache."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        pytest.skip("NUMBA_CACHE_DIR is set: the cache does not sit beside the sources here")
    site = tmp_path / "site"
    shutil.copytree(PKG, site / "rope_caging", ignore=shutil.ignore_patterns("*.pyc"))
    nbi = list((site / "rope_caging").rglob("*.nbi"))
    assert len(nbi) >= 15
    for p in (site / "rope_caging").rglob("*"):
        os.utime(p, (1.7e9, 1.7e9))  # not the sources' times
    run = subprocess.run([sys.executable, "-c", PLAN_AND_COUNT], cwd=tmp_path,
                         env=_env(PYTHONPATH=str(site)), capture_output=True, text=True,
                         timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    c = _counts(run.stdout)
    assert c["misses"] == 0 and c["hits"] >= 15, c
    # and it ran the copy, reading the copy's cache
    assert Path(c["package"]).is_relative_to(site) and Path(c["cache"]).is_relative_to(site), c


def test_the_build_compiles_with_the_numba_it_runs_with():
    """pip builds in an environment of its own (pyproject.toml's build requirements, not the
    lock): numba there must be the lock's, or the cache it writes is ignored at run time."""
    text = (ROOT / "pyproject.toml").read_text()
    requires = ast.literal_eval(re.search(r"^requires\s*=\s*(\[.*?\])", text, re.M | re.S)[1])
    lock = dict(re.findall(r"^([A-Za-z0-9_.-]+)==(\S+)", (ROOT / "constraints.txt").read_text(),
                           re.M))
    pins = dict(r.split("==") for r in requires if "==" in r)
    assert pins.get("numba") == lock["numba"]
    # what a plan imports (setup.py runs one)
    names = {re.split(r"[<>=!]", r)[0].lower() for r in requires}
    assert {"numba", "numpy", "scipy", "pyyaml", "python-fcl", "setuptools"} <= names
