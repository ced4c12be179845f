"""``rope-caging verify``: a physical second opinion on a plan's cages (pybullet, rope.py).

For each ring of a plan (JSON, schema ``rope_caging.plan/1``: lengths in metres, in the frame of
the mesh file scaled by the plan's ``mesh_units``) a closed rope of ``cage.rope_radius`` is
started around it and shaken (rope.Scene): first at ``factor`` (1.05) times the ring's length,
then bisected on the length factor for the shortest rope that escapes. The outcome is set beside
the certificate: a topological cage should hold at every length, a geometric one up to its
``escape_length``; where they disagree the verdict says so. Runs whose rope ends up inside the
solid are invalid and decide nothing.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..grasp.collision import MeshCollider
from ..mesh.prepare import load_mesh, prepare_mesh
from ..model.errors import InputError, RopeCagingError
from ..model.params import SPEC_BY_NAME, Params, flatten
from ..model.results import SCHEMA
from .rope import Scene, Shake, Trial

TOLERANCE = 0.05  # relative: a simulated escape this close to the claim agrees with it


@dataclass
class RingCheck:
    """Physics' verdict on one ring. Lengths [plan units] are zero-thickness equivalents (the
    rope's centreline less 2π·radius, rope.py); ``escape_hi`` is the shortest rope seen escaping
    (its largest stretch included), ``escape_lo`` the longest held below it."""

    ring: int
    kind: str  # the certificate's: topological | geometric | none
    length: float
    claimed: float | None  # the certificate's escape_length
    at_factor: str  # held | escaped | invalid | not run, at Verification.factor × length
    escape_lo: float | None = None
    escape_hi: float | None = None
    agrees: bool | None = None  # None: inconclusive
    note: str = ""
    trials: list[Trial] = field(default_factory=list)
    wall_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return {"ring": self.ring, "kind": self.kind, "length": self.length,
                "claimed_escape_length": self.claimed, "at_factor": self.at_factor,
                "escape_lo": self.escape_lo, "escape_hi": self.escape_hi,
                "ratio": None if self.escape_hi is None or not self.claimed
                else self.escape_hi / self.claimed,
                "agrees": self.agrees, "note": self.note, "wall_s": self.wall_s,
                "trials": [{"outcome": t.outcome, "length": t.length, "links": t.links,
                            "sim_s": t.sim_s, "phase": t.phase, "stretch": t.stretch,
                            "inside": t.inside, "wall_s": t.wall_s} for t in self.trials]}


@dataclass
class Verification:
    """Every ring's check, and how they were run."""

    plan: str
    mesh: str
    radius: float  # [plan units]
    factor: float
    shake: Shake
    rings: list[RingCheck]
    wall_s: float = 0.0
    messages: list[str] = field(default_factory=list)

    @property
    def disagreements(self) -> list[RingCheck]:
        return [r for r in self.rings if r.agrees is False]

    def to_dict(self) -> dict[str, Any]:
        sh = self.shake
        return {"schema": "rope_caging.verify/1", "plan": self.plan, "mesh": self.mesh,
                "rope_radius": self.radius, "factor": self.factor,
                "shake": {"directions": sh.directions, "phase_s": sh.phase_s, "dt": sh.dt,
                          "iterations": sh.iterations, "wobble": sh.wobble, "pulse": sh.pulse,
                          "damping": sh.damping},
                "rings": [r.to_dict() for r in self.rings],
                "disagreements": [r.ring for r in self.disagreements],
                "messages": list(self.messages), "wall_s": self.wall_s}

    def text(self) -> str:
        out = [f"verify {self.plan} on {self.mesh}: rope radius {self.radius:.4g}, "
               f"{self.shake.directions} gravity directions × {self.shake.phase_s:g} s"]
        for r in self.rings:
            claim = ("topological" if r.kind == "topological" else
                     f"{r.kind}, escape {r.claimed:.4g}" if r.claimed else r.kind)
            esc = ("held at every length tried" if r.escape_hi is None and r.escape_lo is not None
                   else "escape not found" if r.escape_hi is None
                   else f"escapes at {r.escape_hi:.4g}" + (
                       f" (held at {r.escape_lo:.4g})" if r.escape_lo is not None else "")
                   + (f" = {r.escape_hi / r.claimed:.3f} × claimed" if r.claimed else ""))
            verdict = {True: "agrees", False: "DISAGREES", None: "inconclusive"}[r.agrees]
            out.append(f"  ring {r.ring} ({claim}; length {r.length:.4g}): {r.at_factor} at "
                       f"{self.factor:g}×; {esc}; {verdict}" + (f": {r.note}" if r.note else "")
                       + f" [{len(r.trials)} runs, {r.wall_s:.1f} s]")
        out += [f"  {m}" for m in self.messages]
        bad = self.disagreements
        out.append(f"  physics and the certificate disagree on ring(s) "
                   f"{', '.join(str(r.ring) for r in bad)}" if bad else
                   "  no disagreement between physics and the certificate")
        return "\n".join(out)


def read_plan(path: str | Path) -> dict[str, Any]:
    """The plan's JSON (one plan, schema rope_caging.plan/1, with rings); InputError naming
    what is wrong otherwise."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"plan file not found: {path}")
    try:
        doc = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"cannot read plan {path} as JSON: {exc}") from None
    if isinstance(doc, list):
        raise InputError(f"{path} holds {len(doc)} plans (--all-objects); verify takes one: "
                         "write them one per file")
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
        raise InputError(f"{path} is not a plan (schema {SCHEMA!r} expected, got "
                         f"{doc.get('schema') if isinstance(doc, dict) else type(doc).__name__!r})")
    if not doc.get("rings"):
        raise InputError(f"the plan {path} has no rings to verify")
    return doc


def _ring_points(doc: dict[str, Any]) -> np.ndarray:
    return np.vstack([np.asarray(r["points"], float) for r in doc["rings"]])


def _surface_gap(collider: MeshCollider, pts: np.ndarray) -> float:
    """Largest distance [mesh units] from ``pts`` to the mesh's surface."""
    import fcl

    sph = fcl.Sphere(1e-12)
    gap = 0.0
    for p in pts:
        obj = fcl.CollisionObject(sph, fcl.Transform(p))
        gap = max(gap, collider.distance(obj))
    return gap


def object_for(doc: dict[str, Any], mesh_path: str | Path) -> tuple[np.ndarray, np.ndarray, str]:
    """(vertices [plan units], faces, how) of the solid the plan's rings lie on: the mesh file
    prepared as the plan's parameters say (its ``mesh_units``, repairs, face budget) - or, for
    a mesh saved with ``--save-mesh``, already in metres. InputError when the rings do not lie
    on it (a plan for another mesh)."""
    V0, F0 = load_mesh(mesh_path)
    flat = flatten(doc.get("params") or {})
    base = {k: v for k, v in flat.items() if k in SPEC_BY_NAME}
    try:
        params = Params(base)
    except RopeCagingError as exc:
        raise InputError(f"the plan's parameters are not valid here: {exc}") from None
    pts = _ring_points(doc)
    pts = pts[np.linspace(0, len(pts) - 1, min(len(pts), 200)).astype(int)]
    diag = float(doc.get("mesh", {}).get("bbox_diagonal") or 0.0)
    tries = [("as planned", params)]
    if params["mesh_units"] != "m":
        tries.append(("as a mesh in metres", params.replace(mesh_units="m")))
    best, sizes = math.inf, []
    for how, p in tries:
        surface, _ = prepare_mesh(V0, F0, p)
        V, F = np.asarray(surface.vertices, float), np.asarray(surface.faces, np.int64)
        d = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
        sizes.append(f"{d:.4g} read {how}")
        if diag and abs(d - diag) > 0.02 * diag:
            continue  # another object, or other units
        # rings of a plan lie on its edges; 0.5 % lets in a ring drawn on the smooth shape the
        # mesh approximates (the tests' own), and no other object
        gap = _surface_gap(MeshCollider(V, F), pts)
        if gap <= 5e-3 * d:
            return V, F, how
        best = min(best, gap)
    what = (f"its rings lie up to {best:.3g} from the surface" if best < math.inf else
            f"the plan's mesh has a bounding-box diagonal of {diag:.4g}, this one "
            + " / ".join(sizes))
    raise InputError(f"the plan is not for this mesh ({mesh_path}): {what} "
                     f"(the plan's mesh_units: {params['mesh_units']!r})")


def link_crossings(collider: MeshCollider, radius: float):
    """(n, 3) pivots -> (n,) bool: whether the capsule of half the rope's radius from pivot i to
    pivot i+1 touches the mesh (fcl): a link across a wall, which its sampled axis can miss."""
    import fcl

    def crosses(piv: np.ndarray) -> np.ndarray:
        a, b = piv, np.roll(piv, -1, axis=0)
        out = np.zeros(len(piv), bool)
        z = np.array([0.0, 0.0, 1.0])
        for i in range(len(piv)):
            d = b[i] - a[i]
            ln = float(np.linalg.norm(d))
            u = d / ln
            axis = np.cross(z, u)
            s, c = float(np.linalg.norm(axis)), float(u @ z)
            if s < 1e-12:
                rot = np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
            else:
                k = axis / s
                K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
                rot = np.eye(3) + s * K + (1 - c) * K @ K
            obj = fcl.CollisionObject(fcl.Capsule(0.5 * radius, ln),
                                      fcl.Transform(rot, 0.5 * (a[i] + b[i])))
            out[i] = collider.collides(obj)
        return out

    return crosses


def default_links(length: float, radius: float) -> int:
    """Capsules for a rope of ``length``: about 2.5 radii per link, 40 to 100."""
    return int(np.clip(round((length + 2.0 * np.pi * radius) / (2.5 * radius)), 40, 100))


def _held_beyond(rc: RingCheck) -> str:
    return (f"held at {rc.escape_lo / rc.claimed:.3f} × the claimed escape length under these "
            "shakes: the claim may be cautious, or the shakes missed the way off (a hold proves "
            "no cage)")


def _agreement(rc: RingCheck, max_factor: float) -> None:
    """Fill ``agrees`` and ``note`` from the runs."""
    if rc.at_factor == "invalid" and rc.escape_hi is None and rc.escape_lo is None:
        rc.agrees, rc.note = None, "runs invalid (the rope went into the solid)"
        return
    if rc.kind == "topological":
        if rc.escape_hi is not None:
            rc.agrees, rc.note = False, "a topological cage, yet the rope escaped"
        elif rc.escape_lo is not None and rc.escape_lo >= 0.99 * max_factor * rc.length:
            rc.agrees = True
        else:
            rc.agrees, rc.note = None, rc.note or "not run at every length"
        return
    if rc.claimed is None:  # no claim to compare with
        rc.agrees = None
        return
    lo_ok = rc.escape_lo is None or rc.escape_lo <= rc.claimed * (1 + TOLERANCE)
    if rc.escape_hi is None:
        if rc.escape_lo is not None and rc.escape_lo > rc.claimed * (1 + TOLERANCE):
            rc.agrees, rc.note = False, _held_beyond(rc)
        else:
            rc.agrees, rc.note = None, rc.note or "no escape found to compare"
        return
    hi_ok = rc.escape_hi >= rc.claimed * (1 - TOLERANCE)
    rc.agrees = bool(lo_ok and hi_ok)
    if not hi_ok:
        rc.note = (f"escaped with a rope {1 - rc.escape_hi / rc.claimed:.1%} shorter than the "
                   "claimed escape length")
        if rc.kind == "geometric" and rc.escape_hi <= rc.length * 1.05 + 1e-12:
            rc.note += "; no cage for this rope"
    elif not lo_ok:
        rc.note = _held_beyond(rc)


def verify_plan(doc: dict[str, Any], vertices: np.ndarray, faces: np.ndarray, *,
                plan_name: str = "plan", mesh_name: str = "mesh", radius: float | None = None,
                shake: Shake = Shake(), factor: float = 1.05, steps: int = 4,
                max_factor: float = 2.0, budget_s: float | None = None,
                rings: list[int] | None = None, links: int | None = None) -> Verification:
    """Shake a rope around each ring of ``doc`` (a plan's JSON) on the solid ``vertices``,
    ``faces`` [plan units] and compare with the certificate.

    ``radius``: the rope's [plan units; default the plan's ``cage.rope_radius``, converted];
    ``factor``: the first rope length / ring length; ``steps``: bisection steps on the length
    factor between the longest rope held and the shortest escaped (the first upper try is 1.15 ×
    the claimed escape length, or ``max_factor``, at most ``max_factor``); ``budget_s``: wall
    seconds for the whole check (rings not reached are reported as not run); ``rings``: ids to
    check (default all); ``links``: capsules per rope (default: default_links)."""
    t0 = time.perf_counter()
    if not factor > 1.0 or not max_factor > factor:
        raise InputError(f"need 1 < factor < max_factor, got {factor} and {max_factor}")
    if steps < 0:
        raise InputError(f"steps must be >= 0, got {steps}")
    by_id = {int(r["id"]): r for r in doc["rings"]}
    if rings:
        missing = sorted(set(rings) - set(by_id))
        if missing:
            raise InputError(f"the plan has no ring(s) {missing}; its rings: {sorted(by_id)}")
    chosen = [by_id[i] for i in (rings or sorted(by_id))]
    params = doc.get("params") or {}
    if radius is None:
        radius = float(flatten(params).get("cage.rope_radius") or 0.0) or 0.002
    if not radius > 0:
        raise InputError(f"the rope's radius must be positive, got {radius}")
    up = np.asarray(doc.get("up") or [0.0, 0.0, 1.0], float)
    collider = MeshCollider(vertices, faces)
    out = Verification(plan_name, mesh_name, radius, factor, shake, [])

    def over() -> bool:
        return budget_s is not None and time.perf_counter() - t0 > budget_s

    with Scene(vertices, faces, radius, collider.contains, up, shake,
               crosses=link_crossings(collider, radius)) as scene:
        for r in chosen:
            cage = r.get("cage") or {}
            L = float(r["length"])
            rc = RingCheck(int(r["id"]), str(cage.get("kind", "none")), L,
                           cage.get("escape_length"), "not run")
            out.rings.append(rc)
            if over():
                rc.note = "not run: time budget spent"
                continue
            t1 = time.perf_counter()
            P, N = np.asarray(r["points"], float), np.asarray(r["normals"], float)

            def trial(f: float) -> Trial:
                n = links or default_links(f * L, radius)
                t = scene.run(P, N, f * L, n)
                rc.trials.append(t)
                return t

            def escaped_at(t: Trial) -> float:  # the rope's length with its stretch
                c = t.length + 2.0 * np.pi * radius
                return float(t.stretch * c - 2.0 * np.pi * radius)

            first = trial(factor)
            rc.at_factor = first.outcome
            lo = factor if first.outcome == "held" else None
            hi = factor if first.outcome == "escaped" else None
            if first.outcome == "escaped":
                rc.escape_hi = escaped_at(first)
            if first.outcome == "held" and not over():
                top = max_factor
                if rc.claimed:
                    top = min(max_factor, max(factor * 1.1, 1.15 * rc.claimed / L))
                tries = [top] + ([max_factor] if top < max_factor else [])
                while tries and not over():
                    f = tries.pop(0)
                    t = trial(f)
                    if t.outcome == "held":
                        lo = f
                    elif t.outcome == "escaped":
                        hi, rc.escape_hi = f, escaped_at(t)
                        break
                    elif t.phase < 0 and f - factor > 0.1:  # cannot start: try a shorter rope
                        rc.note = (f"a rope of {f:.3g}x cannot start by the ring without "
                                   "crossing the solid")
                        tries = [0.5 * (f + (lo or factor))]
                    else:
                        rc.note = f"the run at {f:.3g}x went invalid"
                        break
            if hi is not None:
                a = lo if lo is not None else 1.0
                for _ in range(steps):
                    if over():
                        rc.note = "bisection cut short by the time budget"
                        break
                    mid = 0.5 * (a + hi)
                    t = trial(mid)
                    if t.outcome == "escaped":
                        hi, rc.escape_hi = mid, escaped_at(t)
                    elif t.outcome == "held":
                        a = lo = mid
                    else:
                        rc.note = f"a run at {mid:.3f}× went invalid; bisection stopped there"
                        break
            held = [t.length for t in rc.trials if t.outcome == "held"]
            gone = [escaped_at(t) for t in rc.trials if t.outcome == "escaped"]
            rc.escape_lo = max(held) if held else None
            rc.escape_hi = min(gone) if gone else None
            if held and gone and rc.escape_lo > rc.escape_hi:
                rc.note = ((rc.note + "; " if rc.note else "")
                           + "a longer rope held than one that escaped")
            _agreement(rc, max_factor)
            rc.wall_s = time.perf_counter() - t1
    out.wall_s = time.perf_counter() - t0
    if any(r.at_factor == "not run" for r in out.rings):
        out.messages.append("the time budget ran out: some rings were not run")
    return out


def verify_files(plan_path: str | Path, mesh_path: str | Path, **kw: Any) -> Verification:
    """read_plan + object_for + verify_plan."""
    doc = read_plan(plan_path)
    V, F, how = object_for(doc, mesh_path)
    out = verify_plan(doc, V, F, plan_name=str(plan_path), mesh_name=str(mesh_path), **kw)
    if how != "as planned":
        out.messages.append(f"the mesh file was read {how} (a prepared mesh saved with "
                            "--save-mesh), not in the plan's mesh_units")
    return out
