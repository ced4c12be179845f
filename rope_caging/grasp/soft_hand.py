"""The seed's soft hand: two silicone fingers that a cable on a linear motor curls inwards.

Lengths in metres, angles in radians. Hand frame as in ``gripper``: columns (x, y, z) =
(approach, ring tangent, x × y), origin p_g = p_r − tau_g·x; hand coordinates (a, b, c) mean
p_g + a x + b y + c z. All fingers lie in the hand plane c = 0 (the ring's plane).

- **Palm**: the box ``gripper.palm_size`` at ``gripper.palm_offset`` (as for the rigid hand).
  A mount runs along x from the palm's front face to the finger roots.
- **Roots**: finger i (side s_i = +1 for finger 0, −1 for finger 1) is rooted at
  ``R_i = (root_depth, s_i·root_spacing/2)`` with unbent direction
  ``e_i = (cos root_angle, s_i·sin root_angle)`` (root_angle = pi/2: the open fingers stand out
  sideways, a straight bar across the approach) and curls towards
  ``n_i = (sin root_angle, −s_i·cos root_angle)``.
- **Curl**: a finger of length L = ``finger_length`` bends at constant curvature k: its
  centre-line is ``p(t) = R + e·sin(k t)/k + n·(1 − cos(k t))/k``, t in [0, L]; the bending angle
  is k·L and the cable (``cable_offset`` d from the centre-line) is pulled by the stroke
  ``d·k·L``. k runs from 0 (open, stroke 0) to 1/``min_bend_radius``.
- **Cage configuration**: per finger the tightest curl of the closing motion (k rising from 0)
  whose finger stays ``cage_clearance`` + radius + collision margin away from the ring's section
  (the ring's points in the hand plane), both curls scaled back together until the two fingers
  keep 2·(radius + margin) apart (they cannot cross: they lie in one plane). The closing loop is
  finger 0, the gap between the tips, finger 1 (and the mount between the roots); its free hole is
  bounded by the fingers' inner sides (the centre-lines offset by the radius towards their
  centres of curvature).
- **Grasp (wrapped) configuration**: the curls go on until each finger touches the section
  (clearance 0) or the fingers touch each other: the stroke the controller drives to.
- **Closing sweep**: the curls of k in [0, k_cage] of a finger fill the planar region bounded by
  the open finger, the cage finger and the tip's path (arcs of one root and one tangent do not
  cross), so a point lies in it iff the circle through it tangent to the finger at the root has a
  curvature in [0, k_cage] and reaches it within L. The swept finger is that region grown by the
  radius: tested exactly against points, with no sampling of the stroke.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Mapping

import numpy as np

from ..mesh import stretch

CURL_STEPS = 40
"""Curvature grid of the cage search (the chosen curl is refined by bisection)."""
SECTION_POINTS = 48
"""Section points the curl search uses (spread evenly along the ring)."""
ARC_POINTS = 48
"""Points per finger centre-line for the loop and the finger-finger test."""
TIP_PATH_POINTS = 96
"""Points of a finger tip's path during closing (distance to it is bounded below, see
``fan_distance``)."""


@dataclass(frozen=True)
class SoftGeometry:
    """The soft hand's parameters [m, rad]; see the module docstring."""

    finger_length: float
    finger_radius: float
    root_depth: float
    root_spacing: float
    root_angle: float
    min_bend_radius: float
    cable_offset: float
    cage_clearance: float
    max_tilt: float
    margin: float
    palm_size: tuple[float, float, float]
    palm_offset: tuple[float, float, float]
    tau_g: float

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> "SoftGeometry":
        from ..model.params import as_params

        p = as_params(params)
        return cls(finger_length=float(p["gripper.soft.finger_length"]),
                   finger_radius=float(p["gripper.finger_radius"]),
                   root_depth=float(p["gripper.soft.root_depth"]),
                   root_spacing=float(p["gripper.soft.root_spacing"]),
                   root_angle=float(p["gripper.soft.root_angle"]),
                   min_bend_radius=float(p["gripper.soft.min_bend_radius"]),
                   cable_offset=float(p["gripper.soft.cable_offset"]),
                   cage_clearance=float(p["gripper.soft.cage_clearance"]),
                   max_tilt=float(p["gripper.soft.max_tilt"]),
                   margin=float(p["collision_margin"]),
                   palm_size=tuple(float(v) for v in p["gripper.palm_size"]),
                   palm_offset=tuple(float(v) for v in p["gripper.palm_offset"]),
                   tau_g=float(p["tau_g"]))

    @property
    def k_max(self) -> float:
        """Largest curvature [1/m]."""
        return 1.0 / self.min_bend_radius

    @property
    def body(self) -> float:
        """Finger radius plus collision margin [m]."""
        return self.finger_radius + self.margin

    @property
    def palm_front(self) -> float:
        return float(self.palm_offset[0] + 0.5 * self.palm_size[0])

    def stroke(self, k: np.ndarray) -> np.ndarray:
        """Cable stroke [m] of curvatures k [1/m]."""
        return self.cable_offset * np.asarray(k, float) * self.finger_length

    def root(self, side: float) -> np.ndarray:
        return np.array([self.root_depth, side * 0.5 * self.root_spacing])

    def frame(self, side: float) -> tuple[np.ndarray, np.ndarray]:
        """(e, n): unbent direction and curl direction of the finger on ``side`` (+1 / -1)."""
        a = self.root_angle
        return (np.array([math.cos(a), side * math.sin(a)]),
                np.array([math.sin(a), -side * math.cos(a)]))


@lru_cache(maxsize=32)
def _constants(geom: SoftGeometry) -> tuple[np.ndarray, ...]:
    """(roots (2, 2), unbent directions (2, 2), curl directions (2, 2) of the fingers on the
    +1 and -1 sides, the curl search's curvature grid (CURL_STEPS + 1,), the open fingers'
    tips (2, 2)): the same arrays as from ``root``, ``frame``, ``np.linspace`` and
    ``arc_points``, made once per geometry; the kernels only read them)."""
    sides = (1.0, -1.0)
    tip = np.array([float(geom.finger_length)])  # linspace's last point
    out = (np.array([geom.root(s) for s in sides]), np.array([geom.frame(s)[0] for s in sides]),
           np.array([geom.frame(s)[1] for s in sides]),
           np.linspace(0.0, geom.k_max, CURL_STEPS + 1),
           np.stack([arc_points(geom, s, np.zeros(1), tip, compiled=False) for s in sides],
                    axis=1)[0, :, 0])
    return out


def arc_points(geom: SoftGeometry, side: float, k: np.ndarray, t: np.ndarray,
               compiled: bool = True) -> np.ndarray:
    """Centre-line points (..., T, 2) in the hand plane of curvatures k (...) at arc lengths t (T,).

    ``compiled``: the same numbers from a compiled loop (``soft_kernels.arc_points_kernel``;
    on a batch's few dozen points numpy's per-operation overhead dominates: 7 against 23 us a
    call for 16 curvatures at 8 points); False: the vectorised definition below (the tests
    compare the two)."""
    k = np.asarray(k, float)
    t = np.asarray(t, float)
    if compiled and t.ndim == 1:
        from .soft_kernels import arc_points_kernel

        f = 0 if side > 0 else 1
        roots, es, ns = _constants(geom)[:3]
        flat = np.ascontiguousarray(k.reshape(-1))
        return arc_points_kernel(roots[f], es[f], ns[f], flat, np.ascontiguousarray(t), t ** 2,
                                 t ** 3).reshape(k.shape + (len(t), 2))
    e, n = geom.frame(side)
    k = k[..., None]
    kt = k * t
    small = np.abs(kt) < 1e-6
    ks = np.where(small, 1.0, k)
    s = np.where(small, t - k * t ** 3 / 6.0, np.sin(kt) / ks)
    c = np.where(small, k * t ** 2 / 2.0, (1.0 - np.cos(kt)) / ks)
    return geom.root(side) + s[..., None] * e + c[..., None] * n


def arc_inner_normals(geom: SoftGeometry, side: float, k: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Unit normals (..., T, 2) of the centre-line towards its centre of curvature."""
    e, n = geom.frame(side)
    kt = np.asarray(k, float)[..., None] * t
    return np.cos(kt)[..., None] * n - np.sin(kt)[..., None] * e


def arc_distance(geom: SoftGeometry, side: float, k: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Distance of 2-D points q (..., M, 2) to the finger centre-line of curvature k (...), exact.

    The arc has centre R + n/k and radius 1/k over the angles [0, kL] from the root; a point
    whose angle lies outside is nearest to an end."""
    e, n = geom.frame(side)
    R = geom.root(side)
    L = geom.finger_length
    k = np.asarray(k, float)[..., None]
    u = q - R
    ue, un = u @ e, u @ n
    straight = k < 1e-9
    ks = np.where(straight, 1.0, k)
    rho = 1.0 / ks
    wx, wy = ue, un - rho  # q - centre in the (e, n) basis
    phi = np.mod(np.arctan2(wx, -wy), 2.0 * np.pi)
    on_arc = np.abs(np.hypot(wx, wy) - rho)
    tip = arc_points(geom, side, k[..., 0], np.array([L]))[..., 0, :]  # (..., 2)
    ends = np.minimum(np.hypot(ue, un), np.linalg.norm(q - tip[..., None, :], axis=-1))
    curved = np.where(phi <= k * L, on_arc, ends)
    seg = np.hypot(np.clip(ue, 0.0, L) - ue, un)
    return np.where(straight, seg, curved)


def fan_distance(geom: SoftGeometry, side: float, k_c: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Lower bound of the distance [m] of 2-D points q (n, M, 2) to the region the finger's
    centre-line sweeps while its curvature rises from 0 to k_c (n,): 0 inside.

    Inside: the circle through q tangent to the finger at its root has curvature
    kq = 2 (u·n) / |u|^2 in [0, k_c] and reaches q within L. Outside: the nearest of the open
    finger, the cage finger (both exact) and the tip's path (its sampled points, less half the
    largest step between samples: a tip moves at most L^2/2 per unit curvature)."""
    e, n = geom.frame(side)
    R = geom.root(side)
    L = geom.finger_length
    k_c = np.asarray(k_c, float)
    u = q - R
    ue, un = u @ e, u @ n
    uu = ue * ue + un * un
    kq = 2.0 * un / np.maximum(uu, 1e-300)
    t = np.where(kq > 1e-9, 2.0 * np.arctan2(un, ue) / np.maximum(kq, 1e-9), np.hypot(ue, un))
    inside = (un >= 0.0) & (kq <= k_c[:, None]) & (t <= L) & ((kq > 1e-9) | (ue >= 0.0))
    d = np.minimum(arc_distance(geom, side, np.zeros(len(k_c)), q),
                   arc_distance(geom, side, k_c, q))
    d = np.where(inside, 0.0, d)
    s = np.linspace(0.0, 1.0, TIP_PATH_POINTS)
    path = arc_points(geom, side, k_c[:, None] * s, np.array([L]))[..., 0, :]  # (n, P, 2)
    slack = 0.25 * L * L * k_c / (TIP_PATH_POINTS - 1)  # half a step of L^2/2 * dk
    coarse = np.linspace(0, TIP_PATH_POINTS - 1, 9).round().astype(int)
    step_c = float(np.diff(coarse).max())
    for i in range(len(q)):
        # a point is measured against the whole path only if its bound from every coarse path
        # point (less the coarse step's slack) can beat the nearest distance found so far
        best = d[i].min() if d.shape[1] else np.inf
        cs = step_c * slack[i]
        dc = np.sqrt(((q[i, :, None, :] - path[i][coarse][None, :, :]) ** 2).sum(axis=-1)).min(axis=1)
        sel = np.flatnonzero(dc - cs < best)
        if len(sel):
            dp = np.sqrt(((q[i, sel, None, :] - path[i, None, :, :]) ** 2).sum(axis=-1)).min(axis=1)
            d[i, sel] = np.minimum(d[i, sel], np.maximum(dp - slack[i], 0.0))
    return d


def _first_blocked(ok: np.ndarray) -> np.ndarray:
    """Index of the last True of the leading run of True along the last axis (-1 if none)."""
    bad = ~ok
    first = np.where(bad.any(axis=-1), bad.argmax(axis=-1), ok.shape[-1])
    return first - 1


CURL_BISECTIONS = 8
"""Bisection steps that refine the chosen curl (and the separation factor) after the grid."""


def closing_curls(geom: SoftGeometry, side: float, q: np.ndarray, clearances: tuple[float, ...],
                  compiled: bool = True) -> list[np.ndarray]:
    """Per clearance: (n,) the largest curvature [1/m] the finger reaches while closing (k rising
    from 0) with every section point q (n, M, 2) at least that far from its centre-line; 0 when
    even the open finger is closer (grid of CURL_STEPS, refined by bisection).

    ``compiled``: the same search as a compiled loop (``soft_kernels.curls_kernel``; it stops
    at the first grid curvature that comes too close instead of evaluating the whole grid);
    False runs the vectorised definition below (the tests compare the two)."""
    ks = _constants(geom)[3]
    n = len(q)
    if compiled:
        from .soft_kernels import curls_kernel

        f = 0 if side > 0 else 1
        roots, es, ns = _constants(geom)[:3]
        if n == 0:
            return [np.zeros(0) for _ in clearances]
        out = curls_kernel(np.ascontiguousarray(q, float), roots[f], es[f], ns[f],
                           float(geom.finger_length), ks, np.asarray(clearances, float),
                           CURL_BISECTIONS, bool(stretch.FAST))
        return list(out)
    dist = arc_distance(geom, side, np.broadcast_to(ks, (n, len(ks))),
                        q[:, None, :, :]).min(axis=-1)  # (n, K)
    out = []
    for clearance in clearances:
        j = _first_blocked(dist >= clearance)
        lo = ks[np.maximum(j, 0)]
        hi = np.where(j + 1 < len(ks), ks[np.minimum(j + 1, len(ks) - 1)], lo)
        for _ in range(CURL_BISECTIONS):
            mid = 0.5 * (lo + hi)
            ok = arc_distance(geom, side, mid, q).min(axis=-1) >= clearance
            lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
        out.append(np.where(j >= 0, lo, 0.0))
    return out


def _polylines(geom: SoftGeometry, k: np.ndarray) -> np.ndarray:
    """(n, 2, T, 2) centre-lines of both fingers at curvatures k (n, 2)."""
    t = np.linspace(0.0, geom.finger_length, ARC_POINTS)
    return np.stack([arc_points(geom, 1.0, k[:, 0], t), arc_points(geom, -1.0, k[:, 1], t)], axis=1)


GAP_POINTS = 24
"""Points per finger of the finger-finger distance (the fingers' gap is kept with a margin of
the chord sag, see ``separate``)."""


def finger_gap(geom: SoftGeometry, k: np.ndarray, near: float) -> np.ndarray:
    """(n,) smallest distance between the two fingers' centre-lines (pairs of points less than
    ``near`` apart along the fingers and the mount excluded: there the fingers leave the mount),
    from GAP_POINTS points per finger: within half a sample step of the true distance."""
    t = np.linspace(0.0, geom.finger_length, GAP_POINTS)
    poly = np.stack([arc_points(geom, 1.0, k[:, 0], t), arc_points(geom, -1.0, k[:, 1], t)], axis=1)
    d = np.linalg.norm(poly[:, 0, :, None, :] - poly[:, 1, None, :, :], axis=-1)
    near_root = (t[:, None] + t[None, :] + geom.root_spacing) < near
    return np.where(near_root[None], np.inf, d).min(axis=(1, 2))


def separate(geom: SoftGeometry, k: np.ndarray, gap: float, compiled: bool = True) -> np.ndarray:
    """Curvatures (n, 2) scaled back together, from k (n, 2), until the fingers keep ``gap``
    (plus half a sample step of ``finger_gap``). ``compiled``: the same bisection as a compiled
    loop (``soft_kernels.separate_kernel``); False: the vectorised definition below."""
    gap = gap + 0.5 * geom.finger_length / (GAP_POINTS - 1)
    out = np.array(k, float)
    near = 1.5 * gap
    if compiled:
        from .soft_kernels import separate_kernel

        t = np.linspace(0.0, geom.finger_length, GAP_POINTS)
        skip = (t[:, None] + t[None, :] + geom.root_spacing) < near
        roots, es, ns = _constants(geom)[:3]
        return separate_kernel(out.reshape(-1, 2), roots, es, ns, t, skip, float(gap),
                               CURL_BISECTIONS).reshape(out.shape)
    bad = np.flatnonzero(finger_gap(geom, out, near) < gap)
    if len(bad):
        lo, hi = np.zeros(len(bad)), np.ones(len(bad))
        for _ in range(CURL_BISECTIONS):
            mid = 0.5 * (lo + hi)
            good = finger_gap(geom, out[bad] * mid[:, None], near) >= gap
            lo, hi = np.where(good, mid, lo), np.where(good, hi, mid)
        out[bad] *= lo[:, None]
    return out


@dataclass
class SoftConfig:
    """Vectorised soft-hand configurations of n candidates (hand-plane quantities)."""

    k_cage: np.ndarray  # (n, 2) curvatures [1/m]
    k_grasp: np.ndarray  # (n, 2)
    tips: np.ndarray  # (n, 2, 2) cage tips in the hand plane
    loop: list[np.ndarray]  # per candidate: closed polygon (m, 2) finger 0 -> gap -> finger 1
    hole: list[np.ndarray]  # per candidate: points whose hull holds the free hole (m, 2)


def _curl_section(q: np.ndarray, sel: np.ndarray) -> np.ndarray:
    """The section points of the candidates ``sel`` that the curl search uses: at most
    SECTION_POINTS of each, spread along it (the enclosure and collision checks use every point
    and the whole surface)."""
    return q[sel][:, _section_index(q.shape[1])]


@lru_cache(maxsize=64)
def _section_index(m: int) -> np.ndarray:
    """The indices of ``_curl_section``'s points among m (computed once per m)."""
    idx = np.unique(np.linspace(0, m - 1, SECTION_POINTS).round().astype(int))
    idx.flags.writeable = False
    return idx


def configure(geom: SoftGeometry, q: np.ndarray, todo: np.ndarray | None = None) -> SoftConfig:
    """Cage and grasp configurations for the ring sections q (n, M, 2) (hand-plane coordinates);
    only the candidates where ``todo`` (n,) is true are computed (the others stay open)."""
    n = len(q)
    sel = np.arange(n) if todo is None else np.flatnonzero(todo)
    k_cage, k_grasp = np.zeros((n, 2)), np.zeros((n, 2))
    if len(sel):
        qs = _curl_section(q, sel)
        both = (geom.body + geom.cage_clearance, geom.finger_radius)
        (c0, t0), (c1, t1) = closing_curls(geom, 1.0, qs, both), closing_curls(geom, -1.0, qs, both)
        kc = separate(geom, np.stack([c0, c1], axis=1), 2.0 * geom.body)
        kt = np.stack([t0, t1], axis=1)
        kg = np.maximum(separate(geom, np.maximum(kt, kc), 2.0 * geom.finger_radius), kc)
        k_cage[sel], k_grasp[sel] = kc, kg
    t = np.linspace(0.0, geom.finger_length, ARC_POINTS)
    poly = np.zeros((n, 2, ARC_POINTS, 2))
    poly[:] = _polylines(geom, np.zeros((1, 2)))
    loops: list[np.ndarray] = [np.zeros((0, 2))] * n
    holes: list[np.ndarray] = [np.zeros((0, 2))] * n
    if len(sel):
        poly[sel] = _polylines(geom, k_cage[sel])
        inner = poly[sel] + geom.finger_radius * np.stack(
            [arc_inner_normals(geom, 1.0, k_cage[sel, 0], t),
             arc_inner_normals(geom, -1.0, k_cage[sel, 1], t)], axis=1)
        for j, i in enumerate(sel):
            loops[i] = np.vstack([poly[i, 0], poly[i, 1, ::-1]])
            holes[i] = np.vstack([inner[j, 0], inner[j, 1]])
    return SoftConfig(k_cage=k_cage, k_grasp=k_grasp, tips=poly[:, :, -1], loop=loops, hole=holes)


def configure_cage(geom: SoftGeometry, q: np.ndarray, todo: np.ndarray) -> SoftConfig:
    """``configure`` in stages (stretch.FAST), first stage: the cage curvatures and tips of the
    candidates where ``todo`` (n,) is true, the same numbers; their loops, holes and grasp
    curvatures stay as for the open candidates until ``configure_loops`` and
    ``configure_grasp`` compute them for the candidates still in question."""
    n = len(q)
    sel = np.flatnonzero(todo)
    k_cage = np.zeros((n, 2))
    t = np.array([float(geom.finger_length)])  # the tip's arc length (linspace's last point)
    tips = np.zeros((n, 2, 2))
    tips[:] = _constants(geom)[4]
    if len(sel):
        qs = _curl_section(q, sel)
        cage = (geom.body + geom.cage_clearance,)
        c0, c1 = closing_curls(geom, 1.0, qs, cage)[0], closing_curls(geom, -1.0, qs, cage)[0]
        k_cage[sel] = separate(geom, np.stack([c0, c1], axis=1), 2.0 * geom.body)
        tips[sel] = np.stack([arc_points(geom, 1.0, k_cage[sel, 0], t),
                              arc_points(geom, -1.0, k_cage[sel, 1], t)], axis=1)[:, :, 0]
    return SoftConfig(k_cage=k_cage, k_grasp=np.zeros((n, 2)), tips=tips,
                      loop=[np.zeros((0, 2))] * n, hole=[np.zeros((0, 2))] * n)


def configure_loops(geom: SoftGeometry, conf: SoftConfig, sel: np.ndarray) -> None:
    """Second stage of ``configure_cage``: the loops and holes of the candidates ``sel``, in
    place (``configure``'s arrays)."""
    if not len(sel):
        return
    t = np.linspace(0.0, geom.finger_length, ARC_POINTS)
    kc = conf.k_cage[sel]
    poly = _polylines(geom, kc)
    inner = poly + geom.finger_radius * np.stack(
        [arc_inner_normals(geom, 1.0, kc[:, 0], t), arc_inner_normals(geom, -1.0, kc[:, 1], t)],
        axis=1)
    loops = np.concatenate([poly[:, 0], poly[:, 1, ::-1]], axis=1)
    holes = inner.reshape(len(sel), 2 * ARC_POINTS, 2)
    for j, i in enumerate(sel):
        conf.loop[i], conf.hole[i] = loops[j], holes[j]


def configure_grasp(geom: SoftGeometry, conf: SoftConfig, q: np.ndarray, sel: np.ndarray) -> None:
    """Last stage of ``configure_cage``: the grasp curvatures of the candidates ``sel``, in place
    (``configure``'s numbers)."""
    if not len(sel):
        return
    qs = _curl_section(q, sel)
    tight = (geom.finger_radius,)
    kt = np.stack([closing_curls(geom, 1.0, qs, tight)[0], closing_curls(geom, -1.0, qs, tight)[0]],
                  axis=1)
    kc = conf.k_cage[sel]
    conf.k_grasp[sel] = np.maximum(separate(geom, np.maximum(kt, kc), 2.0 * geom.finger_radius), kc)


def hull_perimeter(points: np.ndarray) -> float:
    """Perimeter [m] of the convex hull of 2-D points, enlarged to cover the arcs between the
    samples of a centre-line (chords of ARC_POINTS samples are shorter than their arcs by at
    most the factor cos(step / 2), step = the largest bending angle per sample)."""
    from scipy.spatial import ConvexHull, QhullError

    pts = np.unique(np.asarray(points, float), axis=0)
    if len(pts) < 3:
        return 0.0
    try:
        hull = ConvexHull(pts)
    except QhullError:
        return 0.0
    hv = pts[hull.vertices]
    return float(np.linalg.norm(np.roll(hv, -1, axis=0) - hv, axis=1).sum())


def chord_factor(geom: SoftGeometry) -> float:
    """Factor by which a hull of ARC_POINTS samples per finger may fall short of the arcs."""
    step = geom.k_max * geom.finger_length / (ARC_POINTS - 1)
    return 1.0 / math.cos(min(0.5 * step, 1.0))


# --- planning: candidates, checks, collisions --------------------------------------------------

SAMPLE_SPACING = 0.001
"""[m] spacing of the object's surface samples that the fingers and their closing sweep are
tested against; every surface point lies within this of a sample, so the test requires the
swept fingers to stay this much farther away (conservative)."""


def sample_steps(tri: np.ndarray, h: float = SAMPLE_SPACING) -> np.ndarray:
    """(F,) grid steps of the triangles ``tri`` (F, 3, 3) [m]: ceil(longest edge / h), at least
    1, so that the sub-triangles of ``triangle_samples``' grid have edges of at most h."""
    edge = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
    return np.maximum(1, np.ceil(edge / h).astype(np.int64))


def triangle_samples(tri: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """(M, 3) points of the triangles ``tri`` (F, 3, 3), triangle by triangle: its three
    corners, then, where its ``steps`` m > 1, its barycentric grid (1 - i/m - j/m, i/m, j/m)
    for i + j <= m (i the outer index). With ``sample_steps`` every point of a triangle is
    within h of one of its own points. The arithmetic is ``soft_kernels.face_clearance_kernel``'s,
    operation for operation (it makes the same points as it needs them)."""
    tri = np.asarray(tri, float)
    steps = np.asarray(steps, np.int64)
    count = np.where(steps > 1, 3 + (steps + 1) * (steps + 2) // 2, 3)
    start = np.concatenate([[0], np.cumsum(count)[:-1]])
    out = np.empty((int(count.sum()), 3))
    for m in np.unique(steps):
        sel = np.flatnonzero(steps == m)
        t = tri[sel]
        block = t
        if m > 1:
            i, j = np.array([(i, j) for i in range(m + 1) for j in range(m + 1 - i)]).T
            wi, wj = (i / m)[None, :, None], (j / m)[None, :, None]
            w0 = 1.0 - (wi + wj)
            grid = w0 * t[:, None, 0] + wi * t[:, None, 1] + wj * t[:, None, 2]
            block = np.concatenate([t, grid], axis=1)
        idx = start[sel][:, None] + np.arange(block.shape[1])
        out[idx.reshape(-1)] = block.reshape(-1, 3)
    return out


def finger_slab(geom: SoftGeometry, pad: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Hand-coordinate box (lo, hi) holding both fingers in every curl and the mount, grown by
    the radius, the margin and ``pad``."""
    g = geom.body + pad
    reach = geom.finger_length
    lo = np.array([min(geom.palm_front, geom.root_depth - reach) - g,
                   -0.5 * geom.root_spacing - reach - g, -g])
    hi = np.array([geom.root_depth + reach + g, 0.5 * geom.root_spacing + reach + g, g])
    return lo, hi


def _box_corners_local(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def open_finger_box(geom: SoftGeometry, distance: float) -> tuple[np.ndarray, np.ndarray]:
    """Hand-coordinate box (lo, hi) holding both open (straight) fingers and the mount swept
    ``distance`` back along -x, grown by the finger radius and margin."""
    b = geom.body
    ends = np.array([geom.root(1.0), geom.root(-1.0),
                     geom.root(1.0) + geom.finger_length * geom.frame(1.0)[0],
                     geom.root(-1.0) + geom.finger_length * geom.frame(-1.0)[0],
                     [geom.palm_front, 0.0]])
    lo = np.array([ends[:, 0].min() - distance - b, ends[:, 1].min() - b, -b])
    hi = np.array([ends[:, 0].max() + b, ends[:, 1].max() + b, b])
    return lo, hi


def palm_box(geom: SoftGeometry, distance: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Hand-coordinate box of the palm (lengthened ``distance`` back along -x), with the margin."""
    c, s = np.asarray(geom.palm_offset, float), np.asarray(geom.palm_size, float)
    lo, hi = c - 0.5 * s - geom.margin, c + 0.5 * s + geom.margin
    lo[0] -= distance
    return lo, hi


def curl_outline(geom: SoftGeometry, k: np.ndarray) -> np.ndarray:
    """(n, P, 2) points on the boundary of both fingers' closing regions up to curvatures k (n, 2):
    open fingers, curled fingers, tip paths (the region's extremes in any direction lie on it)."""
    t = np.linspace(0.0, geom.finger_length, ARC_POINTS)
    s = np.linspace(0.0, 1.0, TIP_PATH_POINTS)
    parts = []
    for i, side in enumerate((1.0, -1.0)):
        parts.append(np.broadcast_to(arc_points(geom, side, np.zeros(1), t), (len(k), len(t), 2)))
        parts.append(arc_points(geom, side, k[:, i], t))
        parts.append(arc_points(geom, side, k[:, i:i + 1] * s, np.array([geom.finger_length]))[..., 0, :])
    return np.concatenate(parts, axis=1)


def to_world(pg: np.ndarray, R: np.ndarray, local: np.ndarray) -> np.ndarray:
    """Hand coordinates (n, P, 2 or 3) -> world (n, P, 3)."""
    local = np.asarray(local, float)
    if local.shape[-1] == 2:
        local = np.concatenate([local, np.zeros(local.shape[:-1] + (1,))], axis=-1)
    return pg[:, None, :] + np.matmul(local, R.transpose(0, 2, 1))


def inside_polygon(q: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Crossing-number test of 2-D points q (M, 2) in the closed polygon poly (k, 2): (M,)."""
    a, b = poly, np.roll(poly, -1, axis=0)
    ay, by = a[None, :, 1], b[None, :, 1]
    qy, qx = q[:, None, 1], q[:, None, 0]
    straddle = (ay > qy) != (by > qy)
    dy = np.where(by != ay, by - ay, 1.0)
    xc = a[None, :, 0] + (qy - ay) * (b[None, :, 0] - a[None, :, 0]) / dy
    return (np.count_nonzero(straddle & (qx < xc), axis=1) % 2).astype(bool)


def all_inside(q: np.ndarray, poly: np.ndarray) -> bool:
    """``inside_polygon(q, poly).all()``, compiled (``soft_kernels.all_inside_kernel``: the same
    test point by point, stopping at the first point outside)."""
    from .soft_kernels import all_inside_kernel

    return bool(all_inside_kernel(np.ascontiguousarray(q, float), np.ascontiguousarray(poly, float)))


def centre_line_distance(geom: SoftGeometry, k_cage: np.ndarray, local: np.ndarray) -> np.ndarray:
    """(M, 2) distances [m] of the points ``local`` (M, 3, hand coordinates) from the centre-lines
    of the cage fingers and the mount (column 0) and from the region the centre-lines sweep
    while closing, the cage fingers included (column 1); lower bounds where ``fan_distance`` is."""
    out = np.full((len(local), 2), np.inf)
    if len(local) == 0:
        return out
    q = local[None, :, :2]
    c2 = local[:, 2] ** 2
    for i, side in enumerate((1.0, -1.0)):
        kc = np.asarray(k_cage, float)[i:i + 1]
        out[:, 0] = np.minimum(out[:, 0], np.sqrt(arc_distance(geom, side, kc, q)[0] ** 2 + c2))
        out[:, 1] = np.minimum(out[:, 1], np.sqrt(fan_distance(geom, side, kc, q)[0] ** 2 + c2))
    a0, a1 = sorted((geom.palm_front, geom.root_depth))  # the mount, palm face -> roots
    mount = np.sqrt((np.clip(local[:, 0], a0, a1) - local[:, 0]) ** 2
                    + np.maximum(np.abs(local[:, 1]) - 0.5 * geom.root_spacing, 0.0) ** 2 + c2)
    out[:, 0] = np.minimum(out[:, 0], mount)
    out[:, 1] = np.minimum(out[:, 1], out[:, 0])
    return out


def _mount(geom: SoftGeometry) -> np.ndarray:
    """The mount as the clearance kernels take it: its extent along the approach, palm face to
    roots [m] (two values, ascending), and its half-width across it [m]."""
    a0, a1 = sorted((geom.palm_front, geom.root_depth))
    return np.array([a0, a1, 0.5 * geom.root_spacing])


def finger_clearance(geom: SoftGeometry, k_cage: np.ndarray, local: np.ndarray, h: float,
                     prune: bool = True, early: bool = False) -> tuple[float, bool]:
    """(the smallest distance [m] of the points ``local`` (M, 3, hand coordinates) from the cage
    fingers' centre-lines and the mount, whether some point comes within h + radius + margin
    of the region the centre-lines sweep while closing): ``centre_line_distance``'s column 0
    minimum and the verdict on its column 1 (compiled; same definitions, and the same verdict
    as from the column's minimum: ``(min - h) - body < 0``). ``prune`` False measures every
    point against the tip's whole path (``soft_kernels.clearance_kernel``; for the tests).
    ``early``: stop at the first point that puts the fingers in collision (``(d - h) - body <
    0``): the distance returned is then that point's, which gives the same collision verdict."""
    if len(local) == 0:
        return math.inf, False
    roots, es, ns = _constants(geom)[:3]
    mount = _mount(geom)
    from .soft_kernels import clearance_kernel

    return clearance_kernel(np.ascontiguousarray(local, float), roots, es, ns,
                             np.asarray(k_cage, float), float(geom.finger_length), mount,
                             TIP_PATH_POINTS, float(h), float(geom.body), bool(prune), bool(early))


def face_clearance(geom: SoftGeometry, k_cage: np.ndarray, tri: np.ndarray, steps: np.ndarray,
                   h: float, early: bool = False) -> tuple[float, bool]:
    """``finger_clearance`` (pruned) of ``triangle_samples(tri, steps)``, the triangles ``tri``
    (F, 3, 3) in hand coordinates, with ``sample_steps`` each: the samples made in the compiled
    loop as a triangle needs them, each triangle bounded as a whole first
    (``soft_kernels.face_clearance_kernel``): the same minimum and verdicts, bit for bit."""
    if len(tri) == 0:
        return math.inf, False
    roots, es, ns = _constants(geom)[:3]
    mount = _mount(geom)
    from .soft_kernels import face_clearance_kernel

    return face_clearance_kernel(np.ascontiguousarray(tri, float),
                                 np.ascontiguousarray(steps, np.int64), roots, es, ns,
                                 np.asarray(k_cage, float), float(geom.finger_length), mount,
                                 TIP_PATH_POINTS, float(h), float(geom.body), bool(early))
