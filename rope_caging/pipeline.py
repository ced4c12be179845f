"""The planning pipeline: prepare -> field -> topology -> initial rings -> stretch -> cage -> rank
-> grasps.

``plan_mesh`` is the one entry point the CLI, the bag replay, perception and the ROS node call.
Coordinates stay in the input frame; lengths are metres after ``mesh_units`` scaling.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence

import numpy as np

from .mesh.field import compute_field, up_or_z
from .cage.linking import handle_coverage, homology_seeds, solid_basis
from .model.errors import InputError
from .model.params import Params, as_params
from .mesh.prepare import load_mesh, prepare_mesh
from .cage.classify import UNSUPPORTED, classify
from .cage.rank import finish_rings, rank_rings
from .model.results import MeshInfo, Plan, Ring
from .mesh.rings import initial_rings
from .mesh import stretch as _stretch
from .mesh.stretch import COLLAPSED, CONVERGED, stretch_all
from .mesh.surface import Surface
from .mesh.topology import critical_points

if TYPE_CHECKING:  # the grasp stage is imported when grasps are planned
    from .grasp.grasps import GraspResult, Support


def mesh_up(params: Params) -> np.ndarray:
    """The unit up direction of a mesh plan: ``params['up']``, or +z when it is zero (the zero
    vector means 'the table normal' for clouds, and a mesh has no table)."""
    return up_or_z(params["up"])


def plan_mesh(vertices: np.ndarray, faces: np.ndarray, params: Params | Mapping[str, Any] | None = None,
              up: Sequence[float] | np.ndarray | None = None, *, grasps: bool = True,
              input_info: dict[str, Any] | None = None, deadline: float | None = None,
              support: Support | None = None,
              unsupported: Callable[[np.ndarray], np.ndarray] | None = None) -> Plan:
    """Plan caging rings (and grasps) on one mesh given as arrays in the input frame.

    ``up`` overrides ``params['up']``; the unit up direction is made here, once, and handed to
    every stage (the field, the grasps and their support plane). ``deadline`` (a ``time.monotonic()`` value) makes the
    plan anytime: see :func:`plan_surface`. ``support`` (a ``grasps.Support``, e.g. the
    cloud's table plane) replaces the lowest point along up as the obstacle under the object.
    ``unsupported`` (points (n, 3) -> (n,) bool, e.g. a scan's: where no cloud point supports its
    reconstruction): those vertices of the prepared surface hold no rope in the escape-length
    estimate (``cage.classify.escape_length``). Raises a RopeCagingError subclass on bad input."""
    params = as_params(params)
    if up is not None:
        params = params.replace(up=[float(x) for x in np.asarray(up, dtype=float).reshape(-1)])
    up_v = mesh_up(params)
    timing: dict[str, float] = {}
    t_all = time.perf_counter()

    t = time.perf_counter()
    surface, info = prepare_mesh(vertices, faces, params)
    if unsupported is not None:  # on the prepared vertices (prepare may merge or reorder them)
        mask = np.asarray(unsupported(surface.vertices), dtype=bool)
        if mask.shape != (surface.n_vertices,):
            raise InputError(f"unsupported(points) must give one bool per point: got shape "
                             f"{mask.shape} for {surface.n_vertices} points")
        surface.cached(UNSUPPORTED, lambda s: mask)
    timing["prepare"] = time.perf_counter() - t

    plan = plan_surface(surface, info, params, up_v, timing, grasps=grasps, deadline=deadline,
                        support=support)
    removed = info.repairs.get("decimated_faces", 0)
    if removed:
        how = ("quadric decimation" if info.repairs.get("decimated_quadric")
               else "vertex clustering")
        plan.messages.insert(0, f"decimated the mesh from {info.faces + removed} to {info.faces} "
                                f"faces by {how} (max_faces = {params['max_faces']}); rings and "
                                f"grasps refer to the decimated surface")
    elif info.repairs.get("decimation_refused"):
        plan.messages.insert(0, f"did not decimate the mesh to max_faces = {params['max_faces']}: "
                                f"every decimation tried changed its topology; planned all "
                                f"{info.faces} faces")
    plan.input = dict(input_info or {"type": "mesh"})
    timing["total"] = time.perf_counter() - t_all
    return plan


def _late(deadline: float | None) -> bool:
    return deadline is not None and time.monotonic() >= deadline


def plan_surface(surface: Surface, info: MeshInfo, params: Params, up: np.ndarray,
                 timing: dict[str, float], *, grasps: bool = True,
                 deadline: float | None = None, support: Support | None = None) -> Plan:
    """The stages after 'prepare', on a prepared Surface.

    With a ``deadline`` (``time.monotonic()``) rings are stretched in batches until it passes
    (stretch.stretch_all) and grasps on chunks of rings, best ring first, until it passes;
    what was certified so far is returned with ``plan.complete = False`` and a message."""
    t = time.perf_counter()
    field = compute_field(surface, up, params["ground_tolerance"])
    timing["field"] = time.perf_counter() - t

    t = time.perf_counter()
    critical = critical_points(surface, field)
    timing["topology"] = time.perf_counter() - t

    t = time.perf_counter()
    sleeves = initial_rings(surface, field.values, critical, params["num_isovalues"],
                            fast=_stretch.FAST)
    timing["rings"] = time.perf_counter() - t

    n_iso = len(sleeves)
    notes: list[str] = []
    if params["homology_seeds"]:
        # loops around every handle, whatever the pose; stretched and merged like the isocurves
        t = time.perf_counter()
        sleeves = sleeves + homology_seeds(surface)
        timing["homology"] = time.perf_counter() - t

    t = time.perf_counter()
    stretched, stats = [], {"converged": 0, "collapsed": 0, "unconverged": 0}
    results, work = stretch_all(surface, sleeves, params["max_stretch_rounds"], deadline=deadline)
    skipped = sum(r is None for r in results)
    # how the homology seeds that did not become rings ended
    seeds = dict.fromkeys(("collapsed", "unconverged", "failed_certificate", "not_stretched"), 0)
    for k, (s, res) in enumerate(zip(sleeves, results)):
        seed = k >= n_iso
        if res is None:
            seeds["not_stretched"] += seed
            continue
        status, out = res
        if status == CONVERGED:
            stats["converged"] += 1
            stretched.append((s, out))
            if seed and not finish_rings(surface, [(s, out)], params)[0]:
                seeds["failed_certificate"] += 1
        elif status == COLLAPSED:
            stats["collapsed"] += 1
            seeds["collapsed"] += seed
        else:
            stats["unconverged"] += 1
            seeds["unconverged"] += seed
    rings, dropped, ring_sleeves = finish_rings(surface, stretched, params)
    stats["failed_certificate"] = dropped
    stats["homology_seeds"] = len(sleeves) - n_iso
    timing["stretch"] = time.perf_counter() - t

    t = time.perf_counter()
    certified = len(rings)
    step = field.g_max / (params["num_isovalues"] + 1)
    classified = rings  # the same list: classify puts slid linked rings in their places
    rings, cstats = classify(surface, rings, ring_sleeves, params, step)
    handles = handle_coverage(surface.genus, solid_basis(surface).verified,
                              seeds if params["homology_seeds"] else None, classified)
    if handles:
        notes.append(handles)
    rings = rank_rings(rings, params["max_rings"])
    timing["cage"] = time.perf_counter() - t

    plan = Plan(
        mesh=info, up=up, params=params.nested(), field=field, critical_points=critical,
        initial_rings=len(sleeves), rings=rings, timing_s=timing,
        vertices=surface.vertices, faces=surface.faces)
    plan.messages.append(
        f"stretched {len(sleeves)} initial rings: {stats['converged']} converged, "
        f"{stats['collapsed']} collapsed, {stats['unconverged']} did not converge, "
        f"{dropped} failed the geodesic certificate; {certified} distinct certified rings")
    cages = sum(1 for r in rings if r.cage is not None and r.cage.kind != "none")
    rej = cstats.rejections()
    plan.messages.append(
        f"cage: {cstats.topological} topological, {cstats.geometric} geometric cages"
        + ("; not cages: " + ", ".join(f"{k} {v}" for k, v in rej.items()) if rej else "")
        + (f"; {len(rings) - cages} non-cages returned (cage.keep_all)" if len(rings) > cages else ""))
    stats["rounds"], stats["newton_iterations"] = int(work[0]), int(work[1])
    if skipped:
        stats["not_stretched"] = skipped
        plan.complete = False
        plan.messages.append(
            f"deadline reached: stretched {len(sleeves) - skipped} of {len(sleeves)} initial "
            f"rings (spread over the object's height); the rings returned are certified, rings "
            f"from the {skipped} others may be missing")
    plan.messages.extend(notes)
    plan.stats = stats
    plan.cage_stats = cstats.to_dict()

    if grasps:
        t = time.perf_counter()
        cage_rings = [r for r in rings if r.cage is None or r.cage.kind != "none"]
        res, planned = _grasps(surface, cage_rings, params, deadline, support, up,
                               topological_families(classified, cage_rings))
        plan.grasps, plan.rejected_grasps, plan.rejections = res.grasps, res.rejected, dict(res.rejections)
        plan.support = res.support.to_dict() if res.support is not None else None
        timing["grasps"] = time.perf_counter() - t
        if planned < len(cage_rings):
            plan.complete = False
            plan.messages.append(f"deadline reached: grasps planned on the best {planned} of "
                                 f"{len(cage_rings)} rings")
        if not res.grasps:
            if not plan.complete and not (cage_rings[:planned] and res.rejections):
                plan.messages.append("no grasps: the deadline passed before a caging ring was "
                                     "certified and grasped (not a verdict on the object)")
            else:
                plan.messages.append(_no_grasp_reason(cage_rings[:planned], res.rejections))
    return plan


def topological_families(classified: list[Ring], reported: list[Ring]) -> dict[int, list[Ring]]:
    """Ring id -> the other members (``duplicate_family``) of each reported topological ring's
    family: linked rings around the same handle, any of which cages it."""
    out: dict[int, list[Ring]] = {}
    for r in reported:
        if r.cage is None or r.cage.kind != "topological" or r.cage.family is None:
            continue
        out[int(r.id)] = [m for m in classified if m is not r and m.cage is not None
                          and m.cage.family == r.cage.family and m.cage.reason == "duplicate_family"]
    return out


def _grasps(surface: Surface, rings: list[Ring], params: Params, deadline: float | None,
            support: Support | None, up: np.ndarray,
            families: Mapping[int, list[Ring]] | None = None) -> tuple[GraspResult, int]:
    """plan_grasps on all rings; with a deadline on chunks of 1, 2, 4, ... rings, best first,
    while time is left (each call builds its own collision BVH: doubling keeps the calls few).
    Returns (GraspResult with the grasps sorted best first, number of rings planned)."""
    from .grasp.grasps import GraspResult, plan_grasps

    if deadline is None or not rings:
        return (plan_grasps(surface.vertices, surface.faces, rings, params, table=support, up=up,
                            families=families, surface=surface), len(rings))
    cap = int(params["max_grasps"])
    out = GraspResult(grasps=[], rejected=0, rejections={}, seconds=0.0)
    planned, chunk = 0, 1
    while planned < len(rings):
        if _late(deadline) or (cap and len(out.grasps) >= cap):
            break
        p = params.replace(max_grasps=cap - len(out.grasps)) if cap else params
        res = plan_grasps(surface.vertices, surface.faces, rings[planned:planned + chunk], p,
                          table=support, up=up, families=families, surface=surface)
        out.grasps += res.grasps
        out.support = res.support
        out.rejected += res.rejected
        for k, v in res.rejections.items():
            out.rejections[k] = out.rejections.get(k, 0) + v
        out.seconds += res.seconds
        planned = min(planned + chunk, len(rings))
        chunk *= 2
    if cap and len(out.grasps) >= cap:
        planned = len(rings)  # stopped by max_grasps, not by the deadline
    out.grasps.sort(key=lambda g: -g.score)  # stable: ties keep the ring order
    out.rejections = dict(sorted(out.rejections.items()))
    return out, planned


def _no_grasp_reason(rings: list, rejections: Mapping[str, int]) -> str:
    if not rings:
        return ("no grasps: no caging ring (no handle, and no waist deeper than cage.min_margin)")
    from .grasp.grasps import no_grasp_reason

    return no_grasp_reason(rejections)


def plan_file(path: str | Path, params: Params | Mapping[str, Any] | None = None,
              up: Sequence[float] | np.ndarray | None = None, *, grasps: bool = True) -> Plan:
    """Load a mesh file and plan on it."""
    V, F = load_mesh(path)
    return plan_mesh(V, F, params, up, grasps=grasps,
                     input_info={"type": "mesh", "path": str(path)})
