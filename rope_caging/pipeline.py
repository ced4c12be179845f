"""The planning pipeline: prepare -> field -> topology -> initial rings -> stretch -> rank -> grasps.

``plan_mesh`` is the one entry point the CLI, the bag replay, perception and the ROS node call.
Coordinates stay in the input frame; lengths are metres after ``mesh_units`` scaling.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .field import compute_field, unit
from .homology import homology_seeds
from .linking import solid_basis
from .params import Params
from .prepare import load_mesh, prepare_mesh
from .rank import finish_rings
from .results import MeshInfo, Plan
from .rings import initial_rings
from .stretch import COLLAPSED, CONVERGED, stretch_all
from .surface import Surface
from .topology import critical_points


def resolve_params(params: Params | Mapping[str, Any] | None) -> Params:
    if params is None:
        return Params()
    if isinstance(params, Params):
        return params
    return Params(dict(params))


def plan_mesh(vertices: np.ndarray, faces: np.ndarray, params: Params | Mapping[str, Any] | None = None,
              up: Any = None, *, grasps: bool = True, input_info: dict[str, Any] | None = None) -> Plan:
    """Plan caging rings (and grasps) on one mesh given as arrays in the input frame.

    ``up`` overrides ``params['up']``. Raises a RopeCagingError subclass on bad input."""
    params = resolve_params(params)
    if up is not None:
        params = params.replace(up=[float(x) for x in np.asarray(up, dtype=float).reshape(-1)])
    up_v = unit(np.asarray(params["up"]))
    timing: dict[str, float] = {}
    t_all = time.perf_counter()

    t = time.perf_counter()
    surface, info = prepare_mesh(vertices, faces, params)
    timing["prepare"] = time.perf_counter() - t

    plan = plan_surface(surface, info, params, up_v, timing, grasps=grasps)
    plan.input = dict(input_info or {"type": "mesh"})
    timing["total"] = time.perf_counter() - t_all
    return plan


def plan_surface(surface: Surface, info: MeshInfo, params: Params, up: np.ndarray,
                 timing: dict[str, float], *, grasps: bool = True) -> Plan:
    """The stages after 'prepare', on a prepared Surface."""
    t = time.perf_counter()
    field = compute_field(surface, up, params["ground_tolerance"])
    timing["field"] = time.perf_counter() - t

    t = time.perf_counter()
    critical = critical_points(surface, field)
    timing["topology"] = time.perf_counter() - t

    t = time.perf_counter()
    sleeves = initial_rings(surface, field.values, critical, params["num_isovalues"])
    timing["rings"] = time.perf_counter() - t

    n_iso = len(sleeves)
    notes: list[str] = []
    if params["homology_seeds"]:
        # loops around every handle, whatever the pose; stretched and merged like the isocurves
        t = time.perf_counter()
        sleeves = sleeves + homology_seeds(surface)
        timing["homology"] = time.perf_counter() - t
        if not solid_basis(surface).verified:
            notes.append("no verified homology basis of the solid: no homology seeds, and no ring "
                         "can be certified as linked")

    t = time.perf_counter()
    stretched, stats = [], {"converged": 0, "collapsed": 0, "unconverged": 0}
    results, work = stretch_all(surface, sleeves, params["max_stretch_rounds"])
    for s, (status, out) in zip(sleeves, results):
        if status == CONVERGED:
            stats["converged"] += 1
            stretched.append((s, out))
        elif status == COLLAPSED:
            stats["collapsed"] += 1
        else:
            stats["unconverged"] += 1
    rings, dropped = finish_rings(surface, stretched, params)
    stats["failed_certificate"] = dropped
    stats["homology_seeds"] = len(sleeves) - n_iso
    timing["stretch"] = time.perf_counter() - t

    plan = Plan(
        mesh=info, up=up, params=params.nested(), field=field, critical_points=critical,
        initial_rings=len(sleeves), rings=rings, timing_s=timing,
        vertices=surface.vertices, faces=surface.faces)
    plan.messages.append(
        f"stretched {len(sleeves)} initial rings: {stats['converged']} converged, "
        f"{stats['collapsed']} collapsed, {stats['unconverged']} did not converge, "
        f"{dropped} failed the geodesic certificate; {len(rings)} distinct rings kept")
    stats["rounds"], stats["newton_iterations"] = int(work[0]), int(work[1])
    plan.messages.extend(notes)
    plan.stats = stats

    if grasps:
        from .grasps import plan_grasps

        t = time.perf_counter()
        res = plan_grasps(surface.vertices, surface.faces, rings, params)
        plan.grasps, plan.rejected_grasps, plan.rejections = res.grasps, res.rejected, dict(res.rejections)
        timing["grasps"] = time.perf_counter() - t
        if not res.grasps:
            plan.messages.append(_no_grasp_reason(rings, res.rejections))
    return plan


def _no_grasp_reason(rings: list, rejections: Mapping[str, int]) -> str:
    if not rings:
        return "no grasps: no caging ring (the object has no waist, handle or hole to cage)"
    if not rejections:
        return "no grasps"
    parts = ", ".join(f"{k}: {v}" for k, v in sorted(rejections.items(), key=lambda kv: -kv[1]))
    return f"no collision-free caging grasp: every candidate was rejected ({parts})"


def plan_file(path: str | Path, params: Params | Mapping[str, Any] | None = None, up: Any = None,
              *, grasps: bool = True) -> Plan:
    """Load a mesh file and plan on it."""
    V, F = load_mesh(path)
    return plan_mesh(V, F, params, up, grasps=grasps,
                     input_info={"type": "mesh", "path": str(path)})
