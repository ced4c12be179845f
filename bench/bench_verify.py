"""Physics second opinion on generated objects: `python bench/bench_verify.py [--directions 14]
[--phase 0.3] [--steps 4] [--objects bottle mug spout-10 spout-13] [--json OUT]`.

Plans each object (no grasps; the demo bottle and mug of `rope-caging demo` at 6000 faces, and
the bent spouts of test/test_escape_routes.py, built the same way), then runs `verify` on every
ring of the plan and prints per ring: the certificate, held or escaped at 1.05 × its length, the
shortest rope seen escaping / the claimed escape length (and the longest held), the wall time
per ring. The machine is shared: times are this run's, not a baseline's."""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rope_caging.objects import shapes  # noqa: E402
from rope_caging.pipeline import plan_mesh  # noqa: E402
from rope_caging.verify.check import verify_plan  # noqa: E402
from rope_caging.verify.rope import Shake  # noqa: E402

OBJECTS = {
    "bottle": lambda: shapes.SHAPES["bottle"](faces_hint=6000),
    "mug": lambda: shapes.SHAPES["mug"](faces_hint=6000),
    "spout-10": lambda: shapes.bent_spout(spout_radius=0.010),
    "spout-13": lambda: shapes.bent_spout(spout_radius=0.013),
}
# the spouts' necks are no cage by default (margin under cage.min_margin): keep every ring, as
# test_escape_routes.py does, and check the ones with a claimed escape length
KEEP_ALL = {"spout-10", "spout-13"}
MAX_RINGS = 3


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--objects", nargs="+", choices=sorted(OBJECTS), default=list(OBJECTS))
    ap.add_argument("--directions", type=int, choices=(6, 14), default=14)
    ap.add_argument("--phase", type=float, default=0.3)
    ap.add_argument("--steps", type=int, default=4)
    ap.add_argument("--json", type=Path, help="write every verdict as JSON")
    args = ap.parse_args()
    shake = Shake(directions=args.directions, phase_s=args.phase)
    rows, docs = [], {}
    for name in args.objects:
        mesh = OBJECTS[name]()
        t = time.perf_counter()
        plan = plan_mesh(mesh.vertices, mesh.faces, {"cage.keep_all": name in KEEP_ALL},
                         grasps=False)
        plan_s = time.perf_counter() - t
        ids = [r.id for r in plan.rings if r.cage is not None and r.cage.reason != "duplicate_family"
               and (r.cage.kind != "none" or r.cage.escape_length is not None)][:MAX_RINGS]
        if not ids:
            print(f"{name}: no rings to check ({plan_s:.1f} s to plan)")
            continue
        res = verify_plan(plan.to_dict(), np.asarray(plan.vertices), np.asarray(plan.faces),
                          plan_name=name, mesh_name=name, shake=shake, steps=args.steps,
                          rings=ids)
        docs[name] = res.to_dict()
        print(f"{name}: {len(plan.faces)} faces, planned in {plan_s:.1f} s")
        for r in res.rings:
            ratio = (f"{r.escape_hi / r.claimed:.3f}" if r.escape_hi and r.claimed else "-")
            held = (f"{r.escape_lo / r.claimed:.3f}" if r.escape_lo and r.claimed else "-")
            esc = "-" if r.escape_hi is None else f"{r.escape_hi * 1000:.1f} mm"
            why = next((x.cage.reason for x in plan.rings if x.id == r.ring), None)
            claim = ("topological" if r.kind == "topological"
                     else f"{r.kind}{' (' + why + ')' if why else ''} {r.claimed * 1000:.1f} mm"
                     if r.claimed else r.kind)
            verdict = {True: "agrees", False: "DISAGREES", None: "inconclusive"}[r.agrees]
            print(f"  ring {r.ring}: {claim}, length {r.length * 1000:.1f} mm; {r.at_factor} at "
                  f"1.05x; escapes at {esc} (escape/claim {ratio}, held/claim {held}); {verdict}"
                  f"{': ' + r.note if r.note else ''}; {len(r.trials)} runs, {r.wall_s:.1f} s")
            rows.append(r.wall_s)
    if rows:
        print(f"time per ring: median {float(np.median(rows)):.1f} s, max {max(rows):.1f} s "
              f"({len(rows)} rings, {shake.directions} directions x {shake.phase_s:g} s)")
    if args.json:
        args.json.write_text(json.dumps(docs))
    return 0


if __name__ == "__main__":
    sys.exit(main())
