"""The batch's summary: one row per input (from its plan JSON), the Parquet/CSV table, index.html.

Rows are read from the plan JSON defensively but explicitly: a ring's cage kind and margin come
from ``rings[i]["cage"]`` when the planner wrote one; a ring without a cage record counts as
``unclassified`` and gives no margin (never an invented value).
"""
from __future__ import annotations

import csv
import html
import math
import re
from pathlib import Path
from typing import Any, Iterable

CAGE_KINDS = ("topological", "geometric", "none")
INT_COLUMNS = ("faces", "vertices", "genus", "rings", "rings_topological", "rings_geometric",
               "rings_none", "rings_unclassified", "grasps", "rejected_grasps", "messages",
               "planned")
COLUMNS = ("input", "name", "kind", "status", "error", "faces", "vertices", "genus", "rings",
           "rings_topological", "rings_geometric", "rings_none", "rings_unclassified",
           "best_margin", "grasps", "rejected_grasps", "complete", "messages", "planned")
TAIL = ("t_render", "t_task", "worker", "key")
FLOAT_COLUMNS = ("best_margin",)
BOOL_COLUMNS = ("complete",)


def _stage_column(stage: str) -> str:
    return "t_" + re.sub(r"[^A-Za-z0-9]+", "_", stage)


def plan_row(doc: dict[str, Any]) -> dict[str, Any]:
    """Summary fields of one plan JSON (schema rope_caging.plan/1)."""
    mesh = doc.get("mesh") or {}
    rings = doc.get("rings") or []
    counts = {k: 0 for k in (*CAGE_KINDS, "unclassified")}
    margins: list[float] = []
    for r in rings:
        cage = r.get("cage") if isinstance(r, dict) else None
        kind = cage.get("kind") if isinstance(cage, dict) else None
        if kind not in CAGE_KINDS:
            counts["unclassified"] += 1
            continue
        counts[kind] += 1
        m = cage.get("margin")
        if kind != "none" and isinstance(m, (int, float)) and math.isfinite(m):
            margins.append(float(m))
    row: dict[str, Any] = {
        "status": "ok", "error": None,
        "faces": mesh.get("faces"), "vertices": mesh.get("vertices"), "genus": mesh.get("genus"),
        "rings": len(rings), **{f"rings_{k}": v for k, v in counts.items()},
        "best_margin": max(margins) if margins else None,
        "grasps": len(doc.get("grasps") or []), "rejected_grasps": doc.get("rejected_grasps"),
        "complete": doc.get("complete") if isinstance(doc.get("complete"), bool) else None,
    }
    for stage, sec in (doc.get("timing_s") or {}).items():
        if isinstance(sec, (int, float)):
            row[_stage_column(stage)] = float(sec)
    return row


def bag_row(doc: dict[str, Any]) -> dict[str, Any]:
    """Summary fields of a replayed bag: counts summed over its planned messages, faces and
    genus the largest, best margin the best, stage times summed."""
    rep = doc.get("replay") or {}
    msgs = rep.get("messages") or []
    rows = [plan_row(e["plan"]) for e in doc.get("plans") or []]
    out: dict[str, Any] = {"messages": len(msgs), "planned": int(rep.get("planned") or 0)}
    for k in ("faces", "vertices", "genus"):
        vals = [r[k] for r in rows if r.get(k) is not None]
        out[k] = max(vals) if vals else None
    for k in ("rings", "rings_topological", "rings_geometric", "rings_none",
              "rings_unclassified", "grasps", "rejected_grasps"):
        out[k] = sum(int(r.get(k) or 0) for r in rows)
    margins = [r["best_margin"] for r in rows if r.get("best_margin") is not None]
    out["best_margin"] = max(margins) if margins else None
    flags = [r["complete"] for r in rows if r.get("complete") is not None]
    out["complete"] = all(flags) if flags else None
    for r in rows:
        for k, v in r.items():
            if k.startswith("t_"):
                out[k] = out.get(k, 0.0) + v
    failed = [m for m in msgs if not m.get("success")]
    if doc.get("error"):
        out.update(status="error", error=doc["error"])
    elif not msgs:
        out.update(status="error", error="the bag has no message to plan")
    elif len(failed) == len(msgs):
        out.update(status="error", error=f"no message could be planned: {failed[0].get('message')}")
    else:
        out["status"] = "ok"
        out["error"] = (f"{len(failed)} of {len(msgs)} messages failed: {failed[0].get('message')}"
                        if failed else None)
    return out


def columns(rows: Iterable[dict[str, Any]]) -> list[str]:
    """Fixed columns, then the stage times that occur (in order of first appearance)."""
    stages: list[str] = []
    for r in rows:
        for k in r:
            if k.startswith("t_") and k not in TAIL and k not in stages:
                stages.append(k)
    return [*COLUMNS, *stages, *TAIL]


def write_summary(rows: list[dict[str, Any]], out_dir: Path) -> tuple[Path, Path | None]:
    """summary.csv always; summary.parquet when pyarrow is importable. Returns both paths."""
    cols = columns(rows)
    csv_path = out_dir / "summary.csv"
    with open(csv_path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in rows:
            w.writerow(["" if r.get(c) is None else r.get(c) for c in cols])
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return csv_path, None

    def typ(c: str) -> Any:
        if c in INT_COLUMNS:
            return pa.int64()
        if c in BOOL_COLUMNS:
            return pa.bool_()
        if c in FLOAT_COLUMNS or c.startswith("t_"):
            return pa.float64()
        return pa.string()

    schema = pa.schema([(c, typ(c)) for c in cols])
    table = pa.table({c: pa.array([r.get(c) for r in rows], type=schema.field(c).type)
                      for c in cols}, schema=schema)
    pq_path = out_dir / "summary.parquet"
    pq.write_table(table, pq_path)
    return csv_path, pq_path


def _parse(c: str, v: str) -> Any:
    if v == "":
        return None
    if c in INT_COLUMNS:
        return int(v)
    if c in BOOL_COLUMNS:
        return v == "True"
    if c in FLOAT_COLUMNS or (c.startswith("t_")):
        return float(v)
    return v


def read_summary(out_dir: Path) -> list[dict[str, Any]]:
    """Rows of a batch directory's summary.csv, typed."""
    path = Path(out_dir) / "summary.csv"
    if not path.is_file():
        from ..model.errors import InputError

        raise InputError(f"{out_dir} holds no batch summary (summary.csv)")
    with open(path, newline="") as fh:
        return [{c: _parse(c, v) for c, v in r.items()} for r in csv.DictReader(fh)]


def write_index(rows: list[dict[str, Any]], out_dir: Path, title: str = "rope_caging batch"
                ) -> Path:
    """index.html: one card per input, its thumbnail linking to its interactive view."""
    cards = []
    for r in rows:
        name = str(r.get("name") or "")
        item = out_dir / "items" / name
        esc = html.escape
        facts = [esc(str(r.get("status")))]
        if r.get("status") == "ok":
            kinds = ", ".join(f"{r.get('rings_' + k) or 0} {k}" for k in
                              (*CAGE_KINDS, "unclassified") if r.get("rings_" + k))
            facts.append(f"{r.get('faces')} faces, genus {r.get('genus')}")
            facts.append(f"{r.get('rings')} ring(s)" + (f" ({kinds})" if kinds else "")
                         + f", {r.get('grasps')} grasp(s)")
            if r.get("best_margin") is not None:
                facts.append(f"best margin {r['best_margin']:.4g} m")
        if r.get("error"):
            facts.append(esc(str(r["error"])))
        picture = (f'<img src="items/{esc(name)}/thumb.png" alt="{esc(name)}">'
                   if (item / "thumb.png").is_file() else '<div class="none">no picture</div>')
        if (item / "view.html").is_file():
            picture = f'<a href="items/{esc(name)}/view.html">{picture}</a>'
        cards.append(f'<div class="card {esc(str(r.get("status")))}">{picture}'
                     f'<b>{esc(name)}</b><br>{"<br>".join(facts)}</div>')
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>
body {{ font: 13px sans-serif; margin: 16px; }}
.grid {{ display: flex; flex-wrap: wrap; gap: 12px; }}
.card {{ width: 320px; border: 1px solid #bbb; padding: 6px; border-radius: 4px; }}
.card img {{ width: 320px; display: block; }}
.card.error, .card.timeout {{ background: #fde8e8; }}
.none {{ height: 80px; color: #888; }}
</style></head><body>
<h1>{html.escape(title)}</h1>
<p>{len(rows)} inputs; table: <a href="summary.csv">summary.csv</a>, summary.parquet</p>
<div class="grid">
{chr(10).join(cards)}
</div></body></html>
"""
    path = out_dir / "index.html"
    path.write_text(page, encoding="utf-8")
    return path
