"""``rope-caging batch --compare DIR_A DIR_B``: what changed between two batch runs, and whether
it crosses a regression threshold (for a nightly job to gate on)."""
from __future__ import annotations

import statistics
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .report import CAGE_KINDS, read_summary

KIND_COLUMNS = tuple(f"rings_{k}" for k in (*CAGE_KINDS, "unclassified"))


@dataclass
class Thresholds:
    """When B counts as a regression of A."""

    max_new_failures: int = 0  # inputs ok in A and not ok in B
    max_grasp_drop: float = 0.0  # fraction: an input with grasps below (1 - this) x A's regresses
    max_lost_cages: int = 0  # inputs with fewer caging rings (topological + geometric) than in A
    max_time_ratio: float = 1.5  # median over inputs ok in both of B's t_total / A's t_total
    max_missing: int = 0  # inputs of A that B lacks


@dataclass
class Comparison:
    lines: list[str] = field(default_factory=list)
    regressions: list[str] = field(default_factory=list)
    time_ratio: float | None = None

    @property
    def regressed(self) -> bool:
        return bool(self.regressions)


def _time(r: dict[str, Any]) -> float | None:
    for c in ("t_total", "t_task"):
        if r.get(c):
            return float(r[c])
    return None


def _cages(r: dict[str, Any]) -> int:
    return int(r.get("rings_topological") or 0) + int(r.get("rings_geometric") or 0)


def compare_dirs(a: str | Path, b: str | Path, th: Thresholds | None = None) -> Comparison:
    """Compare two batch directories input by input (matched by input name)."""
    th = th or Thresholds()
    ra = {r["name"]: r for r in read_summary(Path(a))}
    rb = {r["name"]: r for r in read_summary(Path(b))}
    c = Comparison()
    missing = sorted(set(ra) - set(rb))
    added = sorted(set(rb) - set(ra))
    new_fail, grasp_drop, lost, ratios = [], [], [], []
    for name in sorted(set(ra) & set(rb)):
        x, y = ra[name], rb[name]
        diffs = []
        if x["status"] != y["status"]:
            diffs.append(f"status {x['status']} -> {y['status']}"
                         + (f" ({y['error']})" if y.get("error") else ""))
            if x["status"] == "ok":
                new_fail.append(name)
        if x["status"] == "ok" and y["status"] == "ok":
            if x.get("rings") != y.get("rings"):
                diffs.append(f"rings {x.get('rings')} -> {y.get('rings')}")
            kinds = [f"{k[6:]} {x.get(k) or 0} -> {y.get(k) or 0}" for k in KIND_COLUMNS
                     if (x.get(k) or 0) != (y.get(k) or 0)]
            if kinds:
                diffs.append("cage kinds: " + ", ".join(kinds))
            if _cages(y) < _cages(x):
                lost.append(name)
            ga, gb = int(x.get("grasps") or 0), int(y.get("grasps") or 0)
            if ga != gb:
                diffs.append(f"grasps {ga} -> {gb}")
            if gb < (1.0 - th.max_grasp_drop) * ga:
                grasp_drop.append(name)
            ta, tb = _time(x), _time(y)
            if ta and tb:
                ratios.append(tb / ta)
                if diffs or abs(tb / ta - 1.0) > 0.1:
                    diffs.append(f"time x{tb / ta:.2f}")
        if diffs:
            c.lines.append(f"{name}: " + "; ".join(diffs))
    common = len(set(ra) & set(rb))
    if ratios:
        c.time_ratio = statistics.median(ratios)
    c.lines.append(f"{common} inputs in both, {len(missing)} only in A, {len(added)} only in B; "
                   f"{len(new_fail)} newly failing, {len(lost)} lost caging rings, "
                   f"{len(grasp_drop)} lost grasps; median time ratio B/A "
                   + (f"{c.time_ratio:.3f}" if c.time_ratio is not None else "n/a"))
    if missing:
        c.lines.append("only in A: " + ", ".join(missing))
    if added:
        c.lines.append("only in B: " + ", ".join(added))
    if len(new_fail) > th.max_new_failures:
        c.regressions.append(f"{len(new_fail)} inputs newly fail (allowed {th.max_new_failures}): "
                             + ", ".join(new_fail))
    if len(grasp_drop) > 0:
        c.regressions.append(f"{len(grasp_drop)} inputs lost more than "
                             f"{th.max_grasp_drop:.0%} of their grasps: " + ", ".join(grasp_drop))
    if len(lost) > th.max_lost_cages:
        c.regressions.append(f"{len(lost)} inputs have fewer caging rings (allowed "
                             f"{th.max_lost_cages}): " + ", ".join(lost))
    if c.time_ratio is not None and c.time_ratio > th.max_time_ratio:
        c.regressions.append(f"median time ratio {c.time_ratio:.3f} exceeds {th.max_time_ratio}")
    if len(missing) > th.max_missing:
        c.regressions.append(f"{len(missing)} inputs of A are missing in B (allowed "
                             f"{th.max_missing})")
    return c
