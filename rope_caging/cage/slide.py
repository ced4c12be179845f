"""Meridians slid along a handle: planar sections of the tube around a topological ring.

A topological cage (DESIGN §6) is a ring linked with the solid: any loop of the same linking
class cages the object whatever its length, so the hand may close around any meridian of the
handle, not only around the stretched ring (which settles at a girth minimum of the tube, where a
scan's noise may put it next to the table or a bend). ``handle_sections`` marches along the tube
from the ring both ways: at each step the surface is cut by the plane through the predicted
tube centre, perpendicular to the tube's direction there (first the ring's own axis, its vector
area; then the chord between the last two section centres), and the section's closed loop around
the predicted centre is kept if it is linked with the solid exactly as the ring is (the same
linking numbers with the solid's H1 basis, up to orientation: the same handle). A section that
is not found, not linked that way, or much longer than the ring (the plane has left the tube:
the handle's root on the body, a bulge) ends the march on that side.

Each section is a closed polyline on the surface: its points lie on mesh edges (the isocurve of
the plane's height function, ``mesh.rings.isocurve_sleeves``, strictly inside the edges) and
consecutive points share a face. Lengths in metres.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..mesh.rings import isocurve_sleeves
from ..mesh.surface import Surface
from .linking import SolidBasis, ring_linking, solid_basis
from .rank import inward_normals

STEPS_PER_LENGTH = 16
"""Sections per ring length along the tube (a 40 mm meridian: one every 2.5 mm)."""
MAX_GROWTH = 1.5
"""A section longer than this times the ring's length ends the march (it is no meridian of the
tube any more: the plane cuts into the handle's root or the body)."""
MAX_TURN_COS = 0.5
"""The tube's direction may turn by at most 60 degrees from one step to the next (else the
section jumped to another part of the surface)."""


@dataclass
class Section:
    """One planar section of the handle's tube, linked with the solid as the ring it slid from.

    ``offset`` [m]: signed distance along the tube's centre line from the ring's centre (the
    sum of the steps; + along the ring's vector-area axis); ``linking``: its linking numbers
    with the solid's H1 basis (equal to the ring's up to sign); ``edges``/``t``: the surface
    edges it crosses and the crossing parameters along edges[e, 0] -> edges[e, 1]."""

    points: np.ndarray  # (n, 3) [m], first point not repeated
    normals: np.ndarray  # (n, 3) inward unit normals
    length: float  # [m]
    offset: float  # [m]
    centre: np.ndarray  # (3,) [m]
    axis: np.ndarray  # (3,) unit, the cutting plane's normal
    linking: np.ndarray  # (k,) int
    edges: np.ndarray  # (n,) int
    t: np.ndarray  # (n,)


def _centre_axis(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """(length-weighted centre, unit vector-area axis, length) of a closed polygon."""
    q = np.roll(points, -1, axis=0)
    seg = np.linalg.norm(q - points, axis=1)
    length = float(seg.sum())
    centre = ((points + q) * seg[:, None]).sum(axis=0) / (2.0 * length) if length > 0 else points.mean(axis=0)
    area = 0.5 * np.cross(points - centre, q - centre).sum(axis=0)
    n = float(np.linalg.norm(area))
    return centre, (area / n if n > 0 else np.zeros(3)), length


def _same_class(lk: np.ndarray, ref: np.ndarray) -> bool:
    return len(lk) == len(ref) and bool(np.any(ref != 0)) and (
        bool(np.all(lk == ref)) or bool(np.all(lk == -ref)))


def _section_at(surface: Surface, basis: SolidBasis, point: np.ndarray, axis: np.ndarray,
                ref: np.ndarray, max_length: float, near: float) -> Section | None:
    """The loop of the plane (point, axis) section nearest ``point`` (centre within ``near``),
    if it is no longer than ``max_length`` and linked as ``ref``."""
    values = (surface.vertices - point) @ axis
    found = []
    for s in isocurve_sleeves(surface, values, 0.0):
        if len(s.edges) < 3:
            continue
        pts = s.points(surface)
        c, _, length = _centre_axis(pts)
        d = float(np.linalg.norm(c - point))
        if d <= near and length <= max_length:
            found.append((d, s, pts, c, length))
    for _, s, pts, c, length in sorted(found, key=lambda f: f[0]):
        E = surface.edges[s.edges]
        nrm = inward_normals(surface, E[:, 0], E[:, 1], s.t)
        lk = np.asarray(ring_linking(surface, pts, nrm, basis), dtype=np.int64)
        if _same_class(lk, ref):
            return Section(points=pts, normals=nrm, length=length, offset=0.0, centre=c,
                           axis=axis.copy(), linking=lk, edges=s.edges.copy(), t=s.t.copy())
    return None


def handle_sections(surface: Surface, points: np.ndarray, linking: np.ndarray,
                    reach: float | None = None, step: float | None = None) -> list[Section]:
    """Planar sections of the handle around the topological ring ``points`` (n, 3) [m] whose
    linking numbers with the solid's H1 basis are ``linking``, marching both ways along the tube
    up to ``reach`` [m] (default: the ring's length) in steps of ``step`` [m] (default: the
    ring's length / ``STEPS_PER_LENGTH``). Ordered by distance from the ring, the two sides
    alternating. Empty when the ring is not linked or the basis is unverified."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    ref = np.asarray(linking, dtype=np.int64)
    basis = solid_basis(surface)
    if len(pts) < 3 or not basis.loops or len(ref) != len(basis.loops) or not np.any(ref != 0):
        return []
    c0, a0, length = _centre_axis(pts)
    if length <= 0 or not np.any(a0):
        return []
    step = length / STEPS_PER_LENGTH if step is None else float(step)
    reach = length if reach is None else float(reach)
    if step <= 0 or reach <= 0:
        raise ValueError(f"handle_sections: step and reach must be positive, got {step}, {reach}")
    near, longest = 0.25 * length, MAX_GROWTH * length
    sides: list[list[Section]] = []
    for sign in (1.0, -1.0):
        out: list[Section] = []
        centre, axis, travelled = c0, sign * a0, 0.0
        while travelled + step <= reach + 1e-12:
            sec = _section_at(surface, basis, centre + step * axis, axis, ref, longest, near)
            if sec is None:
                break
            chord = sec.centre - centre
            d = float(np.linalg.norm(chord))
            if d <= 0.25 * step or float(chord @ axis) < MAX_TURN_COS * d:
                break  # no progress along the tube, or the section jumped
            travelled += d
            sec.offset = sign * travelled
            out.append(sec)
            centre, axis = sec.centre, chord / d
        sides.append(out)
    merged: list[Section] = []
    for k in range(max(len(s) for s in sides)):
        merged += [s[k] for s in sides if k < len(s)]
    return merged


__all__ = ["Section", "handle_sections", "STEPS_PER_LENGTH", "MAX_GROWTH"]
