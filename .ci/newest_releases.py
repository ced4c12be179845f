#!/usr/bin/env python3
"""What the newest releases break, reported without failing CI.

The README's test command installs the known-good versions of constraints.txt. Run after it, this
step makes a venv over that installation, upgrades everything in it to the newest releases that
setup.py allows, runs a fast subset of the tests (the demo objects and one test file per stage)
and prints one line: that the newest releases pass (or are the lock itself, when nothing runs
beyond the locked run), or which package at which version breaks
which tests. To attribute a failure it takes the lock alone and upgrades one differing package at
a time, re-running only the failed tests. It always exits 0: the locked run decides CI.

    python3 .ci/newest_releases.py [--venv DIR] [--budget SECONDS]
"""
from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import time
import venv
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
LOCK = REPO / "constraints.txt"
# one plan per stage, the demo objects, the CLI and the ROS-free message layer
SUBSET = ["test/test_demo_objects.py", "test/test_shapes.py", "test/test_field.py",
          "test/test_topology.py", "test/test_rings.py", "test/test_stretch.py",
          "test/test_pipeline.py", "test/test_cli.py", "test/test_ros_conversions.py"]


def parse_pins(text: str) -> dict[str, str]:
    """name (normalised) -> version of 'name==version' lines."""
    pins = {}
    for line in text.splitlines():
        m = re.match(r"^\s*([A-Za-z0-9_.\-]+)\s*==\s*([^\s;#]+)", line)
        if m:
            pins[norm(m.group(1))] = m.group(2)
    return pins


def norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def run(cmd: list[str], timeout: float, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=max(timeout, 1.0),
                          cwd=REPO, **kw)


def make_venv(path: Path) -> Path:
    """A fresh venv over this Python's site-packages (where the locked run installed the lock),
    so that only packages whose newest release differs from the lock are downloaded into it."""
    venv.EnvBuilder(with_pip=True, clear=True, system_site_packages=True).create(path)
    return path / "bin" / "python"


def pytest_failures(py: Path, tests: list[str], timeout: float) -> tuple[bool, list[str], str]:
    """(passed, failed test ids, last lines) of a pytest run of ``tests`` in venv ``py``."""
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    r = run([str(py), "-m", "pytest", "-q", "-rfE", "-p", "no:cacheprovider", *tests],
            timeout, env=env)
    failed = sorted(set(re.findall(r"^(?:FAILED|ERROR) (\S+)", r.stdout, flags=re.M)))
    tail = " | ".join(r.stdout.strip().splitlines()[-1:])
    return r.returncode in (0, 5), failed, tail


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--venv", type=Path, default=REPO / ".ci-newest")
    ap.add_argument("--budget", type=float, default=420.0, help="seconds for the whole step")
    args = ap.parse_args()
    t0 = time.monotonic()
    # the installs below skip the build's compile-ahead (the subset compiles what it runs, and a
    # newer numba would otherwise recompile every kernel inside this step's budget)
    os.environ["ROPE_CAGING_NO_COMPILE"] = "1"
    left = lambda: args.budget - (time.monotonic() - t0)  # noqa: E731
    lock = parse_pins(LOCK.read_text())

    try:
        py = make_venv(args.venv / "newest")
        r = run([str(py), "-m", "pip", "install", "-q", "--disable-pip-version-check", "-U",
                 "--upgrade-strategy", "eager", "-e", ".[test]"], left())
        if r.returncode != 0:
            last = (r.stderr.strip().splitlines() or ["?"])[-1]
            print(f"newest releases: cannot be installed together: {last}")
            return 0
        newest = parse_pins(run([str(py), "-m", "pip", "freeze", "--exclude-editable"],
                                left()).stdout)
        moved = {n: (v0, newest[n]) for n, v0 in lock.items() if n in newest and newest[n] != v0}
        moved_txt = ", ".join(f"{n} {a} -> {b}" for n, (a, b) in sorted(moved.items()))
        if not moved:
            # the same versions as the locked run, which has just run the whole suite
            print("newest releases: the same as the lock (nothing newer that setup.py allows); "
                  "the locked run above stands for them")
            return 0
        subset = [t for t in SUBSET if (REPO / t).exists()]
        ok, failed, tail = pytest_failures(py, subset, left())
        if ok:
            print(f"newest releases: the fast subset passes ({tail}); newer than the lock: "
                  f"{moved_txt or 'nothing'}")
            return 0
        if not failed:
            print(f"newest releases: the fast subset failed without a test id ({tail})")
            return 0
        # attribute: the lock (the base site-packages) plus one newer package at a time,
        # re-running only the failed tests
        blame = []
        pins = [p for p in LOCK.read_text().splitlines() if "==" in p and not p.startswith("#")]
        for name, (_, version) in sorted(moved.items()):
            if left() < 60:
                blame.append("(time budget spent before every package was tried)")
                break
            one = make_venv(args.venv / "one")
            cons = args.venv / "one-newer.txt"
            cons.write_text("\n".join([p for p in pins if norm(p.split("==")[0]) != name]
                                      + [f"{name}=={version}"]) + "\n")
            r = run([str(one), "-m", "pip", "install", "-q", "--disable-pip-version-check",
                     "-c", str(LOCK), "-e", ".[test]"], left())  # a no-op over the locked run
            if r.returncode == 0:
                r = run([str(one), "-m", "pip", "install", "-q", "--disable-pip-version-check",
                         "-c", str(cons), f"{name}=={version}"], left())
            if r.returncode != 0:
                continue  # needs other upgrades too: not attributable alone
            ok1, failed1, _ = pytest_failures(one, failed, left())
            if not ok1:
                blame.append(f"{name} {version} breaks {', '.join(failed1[:6])}"
                             + (f" (+{len(failed1) - 6} more)" if len(failed1) > 6 else ""))
        who = "; ".join(blame) if blame else (
            "no single package reproduces it alone (a combination of: " + moved_txt + ")")
        print(f"newest releases BREAK {len(failed)} test(s) of the fast subset: {who}")
    except subprocess.TimeoutExpired as exc:
        print(f"newest releases: not finished within the {args.budget:.0f} s budget "
              f"({' '.join(map(str, exc.cmd[:4]))} ...)")
    except Exception as exc:  # noqa: BLE001 - this step reports, it never fails CI
        print(f"newest releases: the check itself failed: {exc!r}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
