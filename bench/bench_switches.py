"""Same results with and without the speed-ups: `python bench/bench_switches.py [--switch fast]
[--repeat N] [--sizes 5000 ...] [MESH ...]` (default: the generated 5k shapes and every model in
../shared/meshes when no MESH is given; `--sizes` with no value: no generated shapes).

Per mesh, after one untimed plan each way, plans with the switch on and off (interleaved, in one process, one core unless
NUMBA_NUM_THREADS says otherwise), then compares the two plans: the same number of rings, each
ring's length within 1e-6 relative, the same kind, cage kind, support and `moved`, the same
grasps (ring, position, finger tips, score). Prints per mesh the median process CPU time of the
stretch stage and of the whole plan both ways and the verdict; exits 1 if any plan differs."""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

# this checkout's package, not whichever one is installed (an editable install of another tree)
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rope_caging.benchmark import SHARED, mesh_params
from rope_caging.mesh import stretch
from rope_caging.mesh.prepare import load_mesh
from rope_caging.pipeline import plan_mesh

SWITCHES = {"fast": ("FAST",)}


def set_switch(names, on: bool) -> None:
    for n in names:
        setattr(stretch, n, on)


def differences(a, b) -> list[str]:
    """What differs between plans a and b (empty: the same rings and grasps)."""
    out = []
    if len(a.rings) != len(b.rings):
        out.append(f"{len(a.rings)} rings against {len(b.rings)}")
    for r, s in zip(a.rings, b.rings):
        if abs(r.length - s.length) > 1e-6 * s.length:
            out.append(f"ring {r.id}: length {r.length:.9g} against {s.length:.9g}")
        if r.support != s.support:
            out.append(f"ring {r.id}: support {r.support} against {s.support}")
        if abs(r.moved - s.moved) > 1e-9 * abs(s.moved) + 1e-15:
            out.append(f"ring {r.id}: moved {r.moved:.9g} against {s.moved:.9g}")
        ka = None if r.cage is None else (r.cage.kind, r.cage.reason)
        kb = None if s.cage is None else (s.cage.kind, s.cage.reason)
        if ka != kb or r.separating != s.separating:
            out.append(f"ring {r.id}: cage {ka} against {kb}")
    if len(a.grasps) != len(b.grasps):
        out.append(f"{len(a.grasps)} grasps against {len(b.grasps)}")
    for g, h in zip(a.grasps, b.grasps):
        if (g.ring_id != h.ring_id or not np.allclose(g.position, h.position, rtol=0, atol=1e-9)
                or not np.allclose(g.fingertips, h.fingertips, rtol=0, atol=1e-9)
                or abs(g.score - h.score) > 1e-9 * abs(h.score) + 1e-12):
            out.append("grasps differ")
            break
    return out


def timed(V, F, params, names, on):
    set_switch(names, on)
    try:
        c = time.process_time()
        plan = plan_mesh(V, F, params)
        return plan, time.process_time() - c
    finally:
        set_switch(names, True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("meshes", nargs="*")
    ap.add_argument("--switch", choices=sorted(SWITCHES), default="fast")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--sizes", type=int, nargs="*", default=[5000])
    a = ap.parse_args(argv)
    names = SWITCHES[a.switch]
    cases = []
    if a.sizes:
        from rope_caging.objects.shapes import bottle, genus2, mug
        for n in a.sizes:
            for name, fn in (("bottle", bottle), ("mug", mug), ("genus2", genus2)):
                m = fn(faces_hint=n)
                cases.append((f"{name}-{n}", m.vertices, m.faces))
    paths = [Path(p) for p in a.meshes] or sorted(SHARED.glob("*.*"))
    for p in paths:
        if p.suffix.lower() in (".obj", ".ply", ".off", ".stl"):
            V, F = load_mesh(p)
            cases.append((p.name, V, F))
    bad = 0
    print(f"switch {a.switch} ({', '.join(names)}): process CPU s, median of {a.repeat}; "
          f"stretch stage wall s in brackets")
    for name, V, F in cases:
        params = mesh_params(V)
        cpu = {True: [], False: []}
        st = {True: [], False: []}
        plans = {}
        for on in (False, True):  # warm-up: imports and caches, paid by neither side
            timed(V, F, params, names, on)
        for _ in range(a.repeat):
            for on in (False, True):
                plan, c = timed(V, F, params, names, on)
                plans[on] = plan
                cpu[on].append(c)
                st[on].append(plan.timing_s["stretch"])
        diff = differences(plans[True], plans[False])
        bad += bool(diff)
        off, on = statistics.median(cpu[False]), statistics.median(cpu[True])
        print(f"{name:22s} faces {plans[True].mesh.faces:7d} rings {len(plans[True].rings):3d} "
              f"grasps {len(plans[True].grasps):3d}  off {off:7.3f} [{statistics.median(st[False]):6.3f}]"
              f"  on {on:7.3f} [{statistics.median(st[True]):6.3f}]  ratio {on / off:5.2f}  "
              + ("SAME" if not diff else "DIFFERENT: " + "; ".join(diff[:6])), flush=True)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
