"""Fuzz the input layers and whole plans in volume with the strategies of test/test_fuzz.py.

    python3 bench/fuzz.py --conversions 1000000 --plans 10000 --bags 2000 [--seed 1] [--json out.json]
    python3 bench/fuzz.py --replay cloud:123456   # re-run one case and show it

Conversion-layer cases (PointCloud2, Mesh / StampedMesh, parameters, PlanGrasps requests through
PlannerCore.handle_request, and every 8th one through the topic path PlannerCore.submit) run with a
stand-in planner; ``--plans`` cases run small broken meshes through PlannerCore with the real
planner; ``--bags`` cases replay damaged mcap / sqlite3 bags. Every case must end in a result or a
clear error (RopeCagingError / BagError) within its time limit; anything else is a crash, a case
past its limit a hang. Cases are built by ``random.Random`` from the same builders hypothesis uses
(test/strategies.py), so case ``kind:seed`` can be replayed exactly.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "test")]

import strategies as S  # noqa: E402

CONVERSION_KINDS = ("cloud", "mesh", "params", "request", "cloud", "mesh", "request", "params") * 2
CONVERSION_KINDS = CONVERSION_KINDS[:-1] + ("topic",)  # a thread hand-off each: 1 in 16


def case_seed(base: int, i: int) -> int:
    return base * 1_000_003 + i


class Tally:
    """Counts, crashes (first few kept), hangs and the slowest case of one kind."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self.count = 0
        self.ok = 0  # ended in a result (the rest in a clear error)
        self.crashes: list[dict] = []
        self.n_crashes = 0
        self.hangs: list[dict] = []
        self.slowest = (0.0, "", 0)
        self.seconds = 0.0

    def add(self, seed: int, seconds: float, desc: str, outcome: str, detail: str = "") -> None:
        self.count += 1
        self.seconds += seconds
        if seconds > self.slowest[0]:
            self.slowest = (seconds, desc, seed)
        if outcome == "ok":
            self.ok += 1
        elif outcome == "crash":
            self.n_crashes += 1
            if len(self.crashes) < 20:
                self.crashes.append({"seed": seed, "case": desc, "detail": detail[-3000:]})
        elif outcome == "hang":
            self.hangs.append({"seed": seed, "case": desc, "seconds": seconds})

    def to_dict(self) -> dict:
        return {"count": self.count, "result": self.ok, "clear_error": self.count - self.ok
                - self.n_crashes - len(self.hangs), "crashes": self.n_crashes,
                "hangs": len(self.hangs), "seconds": round(self.seconds, 3),
                "mean_ms": round(1e3 * self.seconds / max(self.count, 1), 4),
                "slowest": {"seconds": round(self.slowest[0], 4), "case": self.slowest[1],
                            "seed": self.slowest[2]},
                "crash_examples": self.crashes, "hang_examples": self.hangs[:20]}


def run_conversion(kind: str, seed: int, h: S.CoreHarness) -> tuple[str, str]:
    """Build and check one conversion-layer case; returns (description, 'ok' | 'error')."""
    d = S.RandomDraw(seed)
    if kind == "cloud":
        case = S.cloud_case(d, max_points=48)
        return case.describe(), "ok" if S.check_cloud(case) is not None else "error"
    if kind == "mesh":
        case = S.mesh_case(d)
        return case.describe(), "ok" if S.check_mesh(case) is not None else "error"
    if kind == "params":
        case = S.params_case(d)
        S.check_params(case)
        return case.describe(), "ok"
    if kind == "request":
        case = S.request_case(d)
        resp = h.request(case, check_alive=False)
        return case.describe(), "ok" if resp.success else "error"
    if kind == "topic":
        case = d.pick([S.cloud_case, S.mesh_case])(d)
        before = h.core.stats.planned
        h.submit(case, timeout=60.0)
        return case.describe(), "ok" if h.core.stats.planned > before else "error"
    raise ValueError(kind)


def run_plan(seed: int, h: S.CoreHarness) -> tuple[str, str]:
    case = S.plan_case(S.RandomDraw(seed))
    before = h.core.stats.planned
    S.run_plan_case(h, case)
    return case.describe(), "ok" if h.core.stats.planned > before else "error"


def run_bag(seed: int, planners: S.L.Planners) -> tuple[str, str]:
    case = S.bag_case(S.RandomDraw(seed))
    with tempfile.TemporaryDirectory(prefix="fuzzbag") as tmp:
        report = S.check_bag(case, planners, Path(tmp))
    return case.describe(), "ok" if report is not None and report.error is None else "error"


def drive(tally: Tally, n: int, base: int, limit: float, one: callable, progress: float,
          alive: callable | None = None) -> None:
    t_last = time.perf_counter()
    for i in range(n):
        seed = case_seed(base, i)
        t0 = time.perf_counter()
        desc, outcome, detail = "", "crash", ""
        try:
            with S.time_limit(limit):
                desc, outcome = one(seed)
        except S.Hang as exc:
            outcome, detail = "hang", str(exc)
        except S.Crash as exc:
            detail = str(exc)
        except Exception:  # noqa: BLE001 - a crash of the checks themselves is one too
            detail = traceback.format_exc()
        dt = time.perf_counter() - t0
        if dt > limit and outcome != "hang":
            outcome = "hang"
        tally.add(seed, dt, desc or detail.splitlines()[-1][:200] if detail else desc, outcome, detail)
        if alive is not None and outcome in ("crash", "hang"):
            try:
                alive()
            except Exception as exc:  # noqa: BLE001
                tally.add(seed, 0.0, "node logic stopped answering", "crash", str(exc))
        now = time.perf_counter()
        if now - t_last > progress:
            t_last = now
            print(f"[{time.strftime('%H:%M:%S')}] {tally.kind}: {i + 1}/{n} crashes "
                  f"{tally.n_crashes} hangs {len(tally.hangs)} slowest {tally.slowest[0]:.3f} s",
                  file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--conversions", type=int, default=10000)
    ap.add_argument("--plans", type=int, default=0)
    ap.add_argument("--bags", type=int, default=0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--time-limit", type=float, default=10.0, help="per conversion / bag case [s]")
    ap.add_argument("--plan-time-limit", type=float, default=60.0, help="per whole plan [s]")
    ap.add_argument("--alive-every", type=int, default=1000,
                    help="check that the node logic still answers a good request every N cases")
    ap.add_argument("--progress", type=float, default=60.0, help="progress line every N s")
    ap.add_argument("--json", help="write the figures here")
    ap.add_argument("--replay", help="KIND:SEED: run one case, print it and its outcome")
    a = ap.parse_args(argv)

    if a.replay:
        kind, seed = a.replay.split(":")
        seed = int(seed)
        planners = S.real_planners() if kind == "plan" else S.StandInPlanners().planners()
        h = S.CoreHarness(planners)
        d = S.RandomDraw(seed)
        build = {"cloud": S.cloud_case, "mesh": S.mesh_case, "params": S.params_case,
                 "request": S.request_case, "plan": S.plan_case, "bag": S.bag_case}
        if kind in build:
            print(build[kind](S.RandomDraw(seed)).describe())
        if kind == "plan":
            print(run_plan(seed, h))
        elif kind == "bag":
            print(run_bag(seed, planners))
        else:
            print(run_conversion(kind, seed, h))
        h.close()
        return 0

    report: dict = {"argv": sys.argv[1:], "started": time.strftime("%Y-%m-%d %H:%M:%S"),
                    "cpu_count": os.cpu_count(), "kinds": {}}
    t_all = time.perf_counter()
    if a.conversions:
        stand_in = S.StandInPlanners()
        h = S.CoreHarness(stand_in.planners())
        tallies = {k: Tally(k) for k in dict.fromkeys(CONVERSION_KINDS)}
        per = {k: 0 for k in tallies}
        t_last = time.perf_counter()
        for i in range(a.conversions):
            kind = CONVERSION_KINDS[i % len(CONVERSION_KINDS)]
            seed = case_seed(a.seed, i)
            t0 = time.perf_counter()
            desc, outcome, detail = "", "crash", ""
            try:
                with S.time_limit(a.time_limit):
                    desc, outcome = run_conversion(kind, seed, h)
            except S.Hang as exc:
                outcome, detail = "hang", str(exc)
            except S.Crash as exc:
                detail = str(exc)
            except Exception:  # noqa: BLE001
                detail = traceback.format_exc()
            dt = time.perf_counter() - t0
            if dt > a.time_limit:
                outcome = "hang"
            tallies[kind].add(seed, dt, desc or detail[:200], outcome, detail)
            per[kind] += 1
            if (i + 1) % a.alive_every == 0 or outcome in ("crash", "hang"):
                try:
                    h.alive()
                except Exception as exc:  # noqa: BLE001
                    tallies[kind].add(seed, 0.0, "node logic stopped answering", "crash", str(exc))
            now = time.perf_counter()
            if now - t_last > a.progress:
                t_last = now
                crashes = sum(t.n_crashes for t in tallies.values())
                hangs = sum(len(t.hangs) for t in tallies.values())
                print(f"[{time.strftime('%H:%M:%S')}] conversions {i + 1}/{a.conversions} "
                      f"crashes {crashes} hangs {hangs}", file=sys.stderr, flush=True)
                if a.json:  # partial figures, in case the run is stopped
                    report["kinds"] = {k: t.to_dict() for k, t in tallies.items()}
                    report["partial"] = i + 1
                    Path(a.json).write_text(json.dumps(report, indent=1))
        h.close()
        for k, t in tallies.items():
            report["kinds"][k] = t.to_dict()
        report["stand_in_planner_calls"] = stand_in.calls
    if a.bags:
        t = Tally("bag")
        planners = S.StandInPlanners().planners()
        drive(t, a.bags, a.seed, a.time_limit, lambda s: run_bag(s, planners), a.progress)
        report["kinds"]["bag"] = t.to_dict()
    if a.plans:
        t = Tally("plan")
        h = S.CoreHarness(S.real_planners())
        h.alive()  # compiles the kernels (or loads them from numba's cache) before timing
        drive(t, a.plans, a.seed, a.plan_time_limit, lambda s: run_plan(s, h), a.progress,
              alive=h.alive)
        h.alive()
        h.close()
        report["kinds"]["plan"] = t.to_dict()
    report["seconds"] = round(time.perf_counter() - t_all, 1)
    total = {"cases": sum(k["count"] for k in report["kinds"].values()),
             "crashes": sum(k["crashes"] for k in report["kinds"].values()),
             "hangs": sum(k["hangs"] for k in report["kinds"].values())}
    report["total"] = total
    for k, v in report["kinds"].items():
        s = v["slowest"]
        print(f"{k:8s} {v['count']:9d} cases  result {v['result']:8d}  clear error "
              f"{v['clear_error']:8d}  crashes {v['crashes']:4d}  hangs {v['hangs']:3d}  "
              f"mean {v['mean_ms']:8.3f} ms  slowest {s['seconds']:.3f} s ({k}:{s['seed']}: "
              f"{s['case'][:100]})")
        for c in v["crash_examples"][:3]:
            print(f"   crash {k}:{c['seed']}: {c['detail'][-400:]}")
    print(f"total {total['cases']} cases, {total['crashes']} crashes, {total['hangs']} hangs, "
          f"{report['seconds']} s")
    if a.json:
        Path(a.json).write_text(json.dumps(report, indent=1))
    return 1 if total["crashes"] or total["hangs"] else 0


if __name__ == "__main__":
    sys.exit(main())
