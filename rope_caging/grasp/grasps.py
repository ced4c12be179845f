"""Caging grasps from stretched rings: the paper's Algorithm 1 made precise by DESIGN.md §2.

Per ring (lengths in metres, input frame):

1. ``sample_ring``: ``samples_per_ring`` points p_r evenly by arc length along the closed
   polyline, starting at its first point, each with the inward unit normal n_r interpolated
   linearly between the two polyline points around it and re-normalised (this is also the rope
   end-effector's output).
2. ``ring_frames``: x = n_r, y = the polyline tangent at p_r (central difference over a quarter
   sample spacing each way, in the polyline's order) made orthogonal to x, z = x × y.
3. Hand position p_g = p_r − tau_g·x. Finger tips f_i = p_r + d·x + tau_i·y with the tip depth
   d = (the ring's largest depth max_p (p − p_r)·x over the whole polyline) + tau_f: the tips pass
   the ring's far side by the clearance tau_f. tau_0 = max_p (p − p_r)·y − tau_tip and
   tau_1 = min_p (p − p_r)·y + tau_tip; the ring's width along y is max − min.
4. Orientation: quaternion [x, y, z, w] of ``R @ tool_frame_rotation``. The pre-grasp pose is
   ``p_g − approach_distance·x`` with the same orientation; the retreat direction is ``up``.
5. Rejections, first failing check wins (the reason names are the keys of ``rejections``):
   ``degenerate_frame`` (normal or tangent vanishes, or they are parallel), ``tips_cross``
   (tau_0 < tau_1: the ring is narrower than 2·tau_tip), ``tip_gap`` (tip gap tau_0 − tau_1 not
   smaller than the width: the object would slip out between the tips), ``opening`` (the open
   hand needs more than ``gripper.max_opening``), ``reach`` (a finger is shorter than its path to
   its tip), ``not_enclosing`` (in the hand plane (x, y) a ring point lies outside the closing loop
   palm face → finger 0 → gap → finger 1 (``gripper.loop_polygon``), or closer to a finger's
   centre-line than finger_radius + collision_margin), ``loop_too_long`` (the ring's cage is
   geometric, the closing loop is not shorter than its ``escape_length`` and the hand's free hole
   (``hole_width``: the roots' spacing less both finger radii) is not narrower than its
   ``escape_width``: neither certificate shows that the object cannot pass through the closed
   hand. A rope loop of the hand's length could take the hand's shape, so a loop shorter than the
   escape length holds; and a rigid hole holds what has a section wider than the hole on every
   escape route, which is what saves a short hand loop around a bottle neck under a wider cap), ``table`` (palm, fingers or the swept approach come lower than
   ``table_clearance`` above the support plane), ``palm_collision`` / ``finger_collision`` (fcl,
   surface contact of the closed hand), ``inside`` (the hand lies inside the solid) and
   ``approach_collision`` (the swept open hand, ``gripper.swept_open_hand``, touches the object).
6. A ring without a cage record (``ring.cage is None``: the cage stage did not run) gets no
   ``loop_too_long`` check and its cage margin is reported as unknown (``cage_kind`` "unknown",
   ``cage`` None).

Margins (``Grasp.margins``, metres; None = not applicable / unknown): ``cage`` (the ring's cage
margin escape_length − length; None for a topological cage, which no length lets escape, and when
unknown), ``cage_kind``, ``loop`` (the larger of escape_length − closing-loop length and escape_width − hole width,
geometric cages only), ``loop_length``, ``hole_width``, ``clearance`` (fcl distance from the closed hand to the object; a lower bound:
see ``collision.clearances``), ``approach`` (fcl distance from the swept open hand to the object), ``enclosure`` (in-plane distance of the
ring's section from the fingers' surfaces), ``tip_depth`` (in-plane distance of the section from
the curled finger ends, beyond their radius), ``opening`` (max_opening − opening), ``reach``
(finger_length − the longer finger's path), ``table`` (lowest hand point above the support plane
minus table_clearance; None without a support plane).

Score (metres, larger is better): every applicable margin among clearance, approach, enclosure,
tip_depth, opening / 2 (per side), reach, table, cage and loop is capped at ``SCORE_CAP``; the
score is the smallest of them (the grasp's weakest point) plus 0.1 × their mean (so that grasps
whose weakest point ties are still ordered by the rest). All grasps are sorted by score, best
first, across rings (ties keep ring rank, then sample order).
"""
from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np
from scipy.spatial.transform import Rotation

from . import soft_hand as soft
from .soft_kernels import slab_faces_kernel
from ..cage.classify import hull_min_width
from ..cage.routes import DIRS, PERIM_LOW, width_low
from ..cage.slide import STEPS_PER_LENGTH, Section, handle_sections
from .collision import MeshCollider, check_hands, check_sweeps, clearances, hand_boxes, shapes_pool
from ..model.errors import ParameterError
from ..mesh import stretch
from ..mesh.field import up_or_z
from ..mesh.surface import Surface, build_surface
from .gripper import (GripperGeometry, GripperShapes, Hands, hands as make_hands, loop_length,
                      loop_polygon, lowest_height, pre_grasp_positions, swept_open_hand)
from ..model.params import Params
from ..model.results import Grasp, Ring

_EPS = 1e-12
SCORE_CAP = 0.02
"""Margins above this [m] count as this much in the score (plenty for a soft hand)."""
_REGION_PAD = 0.03
"""[m] the local collision BVH covers the candidates' boxes grown by this: clearances up to
about this much are measured on it; farther ones on the whole mesh's BVH (same answers)."""

REASONS = ("degenerate_frame", "tips_cross", "tip_gap", "opening", "reach", "not_enclosing",
           "loop_too_long", "table", "palm_collision", "finger_collision", "inside",
           "approach_collision")
"""Every rejection reason, in the order the checks run."""


@dataclass
class Support:
    """The support plane {p : p·normal = height}; the object is on the +normal side."""

    normal: np.ndarray  # (3,) unit
    height: float  # [m]
    source: str = "lowest"  # "lowest" (lowest mesh point along up) | "table" (perception)

    def to_dict(self) -> dict[str, Any]:
        return {"normal": [float(v) for v in self.normal], "height": float(self.height),
                "source": self.source}


@dataclass
class GraspCandidate:
    """One sample's hand configuration before collision checking, with its geometric verdict."""

    grasp: Grasp
    roots: np.ndarray  # (2, 3) finger roots on the palm face
    knuckles: np.ndarray  # (2, 3) finger bend points
    opening: float  # distance between the roots [m]
    reach: np.ndarray  # (2,) finger centre-line length needed [m]
    reason: str | None  # None if geometrically feasible


@dataclass
class GraspResult:
    """Collision-free grasps, best first, and how many candidates were rejected and why."""

    grasps: list[Grasp]
    rejected: int
    rejections: dict[str, int] = field(default_factory=dict)
    seconds: float = 0.0
    support: Support | None = None


@dataclass
class _Batch:
    """All samples of one ring (vectorised)."""

    samples: np.ndarray  # (n, 3) p_r
    rotation: np.ndarray  # (n, 3, 3)
    quat: np.ndarray  # (n, 4)
    width: np.ndarray  # (n,)
    hands: Hands
    reasons: list[str | None]
    margins: dict[str, np.ndarray]  # geometric margins (n,) each
    loop: np.ndarray  # (n,) closing-loop length
    hole: np.ndarray  # (n,) upper bound of the closed hand's free-hole width [m]


def _closed(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Segment vectors, cumulative arc length (m + 1,) and total length of a closed polyline."""
    seg = np.roll(points, -1, axis=0) - points
    lengths = np.linalg.norm(seg, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(lengths)])
    return seg, cum, lengths


def _locate(cum: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Segment index and fraction along it for arc lengths s (taken modulo the length)."""
    total = cum[-1]
    s = np.mod(s, total) if total > 0 else np.zeros_like(s)
    j = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(cum) - 2)
    seg_len = cum[j + 1] - cum[j]
    u = np.where(seg_len > 0, (s - cum[j]) / np.where(seg_len > 0, seg_len, 1.0), 0.0)
    return j, np.clip(u, 0.0, 1.0)


def _sample(points: np.ndarray, normals: np.ndarray, n: int
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(n, 3) samples, unit normals and (unnormalised) tangents of a closed polyline."""
    points = np.asarray(points, float).reshape(-1, 3)
    normals = np.asarray(normals, float).reshape(-1, 3)
    if len(points) == 0 or len(points) != len(normals):
        raise ValueError("a ring needs as many normals as points, and at least one point")
    if n < 1:
        raise ValueError("need at least one sample per ring")
    seg, cum, _ = _closed(points)
    total = cum[-1]
    s = np.arange(n) * (total / n)
    j, u = _locate(cum, s)
    p = points[j] + u[:, None] * seg[j]
    nn = (1.0 - u)[:, None] * normals[j] + u[:, None] * normals[(j + 1) % len(points)]
    norm = np.linalg.norm(nn, axis=1)
    fallback = normals[j] / np.maximum(np.linalg.norm(normals[j], axis=1), _EPS)[:, None]
    nn = np.where((norm > _EPS)[:, None], nn / np.maximum(norm, _EPS)[:, None], fallback)
    d = total / (4.0 * n)
    ja, ua = _locate(cum, s + d)
    jb, ub = _locate(cum, s - d)
    t = (points[ja] + ua[:, None] * seg[ja]) - (points[jb] + ub[:, None] * seg[jb])
    return p, nn, t


def sample_ring(points: np.ndarray, normals: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """n points evenly spaced by arc length along the closed polyline ``points`` (m, 3) [m],
    starting at points[0], with the inward normals interpolated and re-normalised: (n, 3), (n, 3)."""
    p, nn, _ = _sample(points, normals, n)
    return p, nn


def ring_frames(normals: np.ndarray, tangents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Right-handed frames (n, 3, 3) with columns x = normal, y = tangent ⟂ x, z = x × y, and a
    (n,) mask of the samples where they are well defined (others get an arbitrary valid frame)."""
    nrm = np.asarray(normals, float).reshape(-1, 3)
    tan = np.asarray(tangents, float).reshape(-1, 3)
    xl = np.linalg.norm(nrm, axis=1)
    x = nrm / np.maximum(xl, _EPS)[:, None]
    y = tan - np.einsum("ij,ij->i", tan, x)[:, None] * x
    yl = np.linalg.norm(y, axis=1)
    ok = (xl > _EPS) & (yl > 1e-9 * np.maximum(np.linalg.norm(tan, axis=1), _EPS)) & (yl > _EPS)
    x = np.where(ok[:, None], x, np.array([1.0, 0.0, 0.0]))
    y = np.where(ok[:, None], y / np.maximum(yl, _EPS)[:, None], np.array([0.0, 1.0, 0.0]))
    z = np.cross(x, y)
    return np.stack([x, y, z], axis=2), ok


def tool_rotation(quat: Any) -> np.ndarray:
    """(3, 3) rotation of the tool-frame correction quaternion [x, y, z, w]."""
    q = np.asarray(quat, float).reshape(-1)
    big = float(np.abs(q).max()) if q.shape == (4,) else 0.0
    qs = q / big if np.isfinite(big) and big > 0 else q  # scaled: the norm of [1e300, 0, 0, 1e300] overflows
    if q.shape != (4,) or not np.all(np.isfinite(q)) or big * np.linalg.norm(qs) < 1e-9:
        raise ParameterError(f"tool_frame_rotation must be a non-zero quaternion [x, y, z, w], got {quat!r}")
    return Rotation.from_quat(qs / np.linalg.norm(qs)).as_matrix()


def plan_up(params: Params, up: np.ndarray | None = None) -> np.ndarray:
    """``up`` when the caller has it (the pipeline's, normalised once), else the unit direction
    of ``params['up']`` (+z for the zero vector), for callers of the grasp stage alone."""
    return up_or_z(params["up"]) if up is None else up


def support_plane(vertices: np.ndarray, params: Params, table: Support | None = None,
                  up: np.ndarray | None = None) -> Support | None:
    """The support plane the grasps must stay above: None with ``support_plane: none``, else
    ``table`` if given (the cloud path's table plane), else the plane through the lowest vertex
    along ``up`` (a unit vector; None: ``params['up']``)."""
    if params["support_plane"] == "none":
        return None
    if table is not None:
        return table
    up = plan_up(params, up)
    return Support(normal=up, height=float((np.asarray(vertices, float) @ up).min()), source="lowest")


def _seg_dist2(q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances of 2-D points q (n, m, 2) to segments a, b (n, k, 2): (n, m, k)."""
    dx, dy = (b[..., 0] - a[..., 0])[:, None, :], (b[..., 1] - a[..., 1])[:, None, :]  # (n, 1, k)
    wx = q[:, :, None, 0] - a[:, None, :, 0]  # (n, m, k)
    wy = q[:, :, None, 1] - a[:, None, :, 1]
    t = np.clip((wx * dx + wy * dy) / np.maximum(dx * dx + dy * dy, 1e-300), 0.0, 1.0)
    return np.hypot(wx - t * dx, wy - t * dy)


def _inside2(q: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Crossing-number test of 2-D points q (n, m, 2) in closed polygons poly (n, k, 2): (n, m)."""
    a, b = poly, np.roll(poly, -1, axis=1)
    ay, by = a[:, None, :, 1], b[:, None, :, 1]
    qy, qx = q[:, :, None, 1], q[:, :, None, 0]
    straddle = (ay > qy) != (by > qy)
    dy = np.where(by != ay, by - ay, 1.0)
    xc = a[:, None, :, 0] + (qy - ay) * (b[:, None, :, 0] - a[:, None, :, 0]) / dy
    return (np.count_nonzero(straddle & (qx < xc), axis=2) % 2).astype(bool)


def _enclosure(ring_points: np.ndarray, h: Hands, geom: GripperGeometry
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """In the hand plane: (n,) whether every ring point is inside the closing loop, (n,) the
    smallest distance of the ring from the finger surfaces (and from the palm face beyond the
    margin), (n,) the smallest distance from the curled finger ends beyond their radius [m]."""
    R, pg = h.rotation, h.position
    xy = R[:, :, :2]  # (n, 3, 2) columns x, y

    def plane(pts: np.ndarray) -> np.ndarray:
        return np.einsum("nmk,nkj->nmj", pts - pg[:, None, :], xy)

    q = plane(np.broadcast_to(ring_points, (len(h),) + ring_points.shape))
    poly = plane(loop_polygon(h))  # root1, root0, knuckle0, tip0, tip1, knuckle1
    inside = _inside2(q, poly).all(axis=1)
    a, b = poly, np.roll(poly, -1, axis=1)
    dist = _seg_dist2(q, a, b).min(axis=1)  # (n, 6): per loop edge, over the ring points
    body = geom.finger_radius + geom.margin
    fingers = dist[:, [1, 2, 4, 5]].min(axis=1) - body
    palm = dist[:, 0] - geom.margin
    return inside, np.minimum(fingers, palm), dist[:, [2, 4]].min(axis=1) - body


def _ring_batch(ring: Ring, geom: GripperGeometry, n: int, tool: np.ndarray,
                support: Support | None = None, approach_distance: float = 0.0,
                table_clearance: float = 0.0) -> _Batch:
    """Hand configurations for all n samples of a ring, with their geometric verdicts."""
    pts = np.asarray(ring.points, float).reshape(-1, 3)
    pr, nr, tr = _sample(pts, ring.normals, n)
    R, ok = ring_frames(nr, tr)
    x, y = R[:, :, 0], R[:, :, 1]
    pg = pr - geom.tau_g * x
    rel = pts[None] - pr[:, None]
    depth = np.einsum("nmk,nk->nm", rel, x).max(axis=1)
    proj = np.einsum("nmk,nk->nm", rel, y)
    hi, lo = proj.max(axis=1), proj.min(axis=1)
    width = hi - lo
    tau = np.stack([hi - geom.tau_tip, lo + geom.tau_tip], axis=1)  # (n, 2)
    tip_depth = depth + geom.tau_f
    tips = pr[:, None] + (tip_depth[:, None] * x)[:, None] + tau[:, :, None] * y[:, None]
    quat = Rotation.from_matrix(R @ tool).as_quat()
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    h = make_hands(geom, pg, R, tips)
    gap = tau[:, 0] - tau[:, 1]
    early = (~ok | (gap < 0.0) | (gap >= width) | (h.opening > geom.max_opening + _EPS)
             | (h.reach.max(axis=1) > geom.finger_length + _EPS))
    # the in-plane test is the costly one (ring points x loop edges): only where it can matter
    inside = np.zeros(n, bool)
    enclosure, tip_margin = np.full(n, np.nan), np.full(n, np.nan)
    todo = np.flatnonzero(~early)
    if len(todo):
        inside[todo], enclosure[todo], tip_margin[todo] = _enclosure(pts, h.take(todo), geom)
    loop = loop_length(h)
    hole = hole_width(h, geom)
    cage = ring.cage
    geometric = cage is not None and cage.kind == "geometric"
    escape = cage.escape_length if geometric else None
    escape_w = cage.escape_width if geometric else None
    too_long = (loop >= escape) if escape is not None else np.zeros(n, bool)
    if escape_w is not None:
        too_long &= hole >= escape_w  # narrower than every section on the way out: it holds
    margins = {"enclosure": enclosure, "tip_depth": tip_margin,
               "opening": geom.max_opening - h.opening,
               "reach": geom.finger_length - h.reach.max(axis=1)}
    sweep = swept_open_hand(h, geom, approach_distance)
    low_table = np.zeros(n, bool)
    if support is not None:
        margins["table"] = lowest_height(h, geom, sweep, support.normal) - support.height - table_clearance
        low_table = margins["table"] < 0.0
    checks = [("degenerate_frame", ~ok), ("tips_cross", gap < 0.0), ("tip_gap", gap >= width),
              ("opening", h.opening > geom.max_opening + _EPS),
              ("reach", h.reach.max(axis=1) > geom.finger_length + _EPS),
              ("not_enclosing", ~inside | ~(enclosure >= 0.0)),
              ("loop_too_long", too_long), ("table", low_table)]
    reasons: list[str | None] = [None] * n
    for name, bad in reversed(checks):  # first failing check wins
        for i in np.flatnonzero(bad):
            reasons[i] = name
    return _Batch(samples=pr, rotation=R, quat=quat, width=width, hands=h, reasons=reasons,
                  margins=margins, loop=loop, hole=hole)


def hole_width(h: Hands, geom: GripperGeometry) -> np.ndarray:
    """(n,) an upper bound of the smallest width of the closed hand's free hole [m]: the hole lies
    between the two fingers' centre-lines less their radius, and those run at most the roots'
    spacing apart along y."""
    return h.opening - 2.0 * geom.finger_radius


def _cage_margins(ring: Ring, loop: float, hole: float) -> dict[str, Any]:
    cage = ring.cage
    if cage is None:
        return {"cage_kind": "unknown", "cage": None, "loop": None}
    if cage.kind == "geometric" and cage.escape_length is not None:
        margin = cage.margin if cage.margin is not None else cage.escape_length - cage.length
        loop_margin = cage.escape_length - loop
        if cage.escape_width is not None:
            loop_margin = max(loop_margin, cage.escape_width - hole)
        return {"cage_kind": "geometric", "cage": float(margin), "loop": float(loop_margin)}
    return {"cage_kind": str(cage.kind), "cage": None if cage.margin is None else float(cage.margin),
            "loop": None}


def grasp_score(margins: Mapping[str, Any]) -> float:
    """The documented score (module docstring) of one grasp's margins [m]."""
    terms = []
    for key in ("clearance", "approach", "enclosure", "tip_depth", "opening", "reach", "table",
                "cage", "loop"):
        v = margins.get(key)
        if v is None:
            continue
        v = float(v) / 2.0 if key == "opening" else float(v)
        terms.append(min(v, SCORE_CAP))
    return float(min(terms) + 0.1 * sum(terms) / len(terms)) if terms else 0.0


def _grasp(ring: Ring, b: _Batch, i: int, approach_distance: float = 0.0,
           up: np.ndarray | None = None, scored: bool = True) -> Grasp:
    h = b.hands
    margins: dict[str, Any] = {k: float(v[i]) for k, v in b.margins.items()}
    margins.setdefault("table", None)
    margins["loop_length"] = float(b.loop[i])
    margins["hole_width"] = float(b.hole[i])
    margins.update(_cage_margins(ring, float(b.loop[i]), float(b.hole[i])))
    x = b.rotation[i][:, 0]
    return Grasp(ring_id=int(ring.id), score=grasp_score(margins) if scored else 0.0,
                 position=h.position[i].copy(),
                 rotation=b.rotation[i].copy(), orientation=b.quat[i].copy(),
                 fingertips=h.tips[i].copy(), sample=b.samples[i].copy(),
                 width=float(b.width[i]), margins=margins,
                 pre_grasp_position=pre_grasp_positions(h.take(np.array([i])), approach_distance)[0],
                 approach=x.copy(), approach_distance=float(approach_distance),
                 retreat=(np.asarray(up, float).copy() if up is not None else np.array([0.0, 0.0, 1.0])),
                 open_width=float(h.opening[i]),
                 closing_width=float(np.linalg.norm(h.tips[i, 0] - h.tips[i, 1])))


def grasp_candidates(ring: Ring, params: Params | None = None,
                     geom: GripperGeometry | None = None,
                     support: Support | None = None,
                     up: np.ndarray | None = None) -> list[GraspCandidate]:
    """Every sample's hand configuration for one ring, with its geometric verdict (no mesh; the
    table check only when a ``support`` plane is given; ``up`` as for :func:`plan_grasps`)."""
    p = Params() if params is None else params
    geom = geom or GripperGeometry.from_params(p)
    d = float(p["approach_distance"])
    b = _ring_batch(ring, geom, int(p["samples_per_ring"]), tool_rotation(p["tool_frame_rotation"]),
                    support, d, float(p["table_clearance"]))
    h = b.hands
    up = plan_up(p, up)
    return [GraspCandidate(grasp=_grasp(ring, b, i, d, up), roots=h.roots[i].copy(),
                           knuckles=h.knuckles[i].copy(), opening=float(h.opening[i]),
                           reach=h.reach[i].copy(), reason=b.reasons[i]) for i in range(len(h))]


def _settings(p: Params, vertices: np.ndarray, table: Support | None, up: np.ndarray | None
              ) -> tuple[int, int, float, np.ndarray, Support | None, np.ndarray]:
    """(samples per ring, max grasps, approach distance, up, support plane, tool rotation)."""
    up = plan_up(p, up)
    return (int(p["samples_per_ring"]), int(p["max_grasps"]), float(p["approach_distance"]),
            up, support_plane(vertices, p, table, up), tool_rotation(p["tool_frame_rotation"]))


def plan_grasps(vertices: np.ndarray, faces: np.ndarray, rings: list[Ring],
                params: Params | None = None,
                geom: GripperGeometry | None = None, table: Support | None = None,
                up: np.ndarray | None = None,
                families: Mapping[int, list[Ring]] | None = None,
                surface: Surface | None = None) -> GraspResult:
    """Collision-free caging grasps for ranked rings on the prepared mesh, best first.

    ``gripper.model: soft`` (the default, unless a rigid ``geom`` is given) plans the soft hand
    (``plan_soft_grasps``; ``families``: ring id -> the other members of its topological family,
    tried when the ring itself gives no grasp; ``surface``: the prepared mesh's Surface, whose
    solid H1 basis checks the handle sections tried last); ``rigid`` the two straight fingers below.

    Every candidate of every ring is checked; the survivors get their margins and score (module
    docstring) and are sorted best first across rings; ``max_grasps`` > 0 keeps the best that
    many. ``geom`` overrides the gripper parameters (e.g. to select ``finger_shape='straight'``);
    ``table`` is the cloud path's table plane (else the lowest point along ``up``). ``up`` is the
    plan's unit up direction as the pipeline normalised it (None: from ``params['up']``)."""
    t0 = time.perf_counter()
    p = Params() if params is None else params
    if geom is None and p["gripper.model"] == "soft":
        return plan_soft_grasps(vertices, faces, rings, p, table, families, up, surface)
    geom = geom or GripperGeometry.from_params(p)
    n, cap, d, up, support, tool = _settings(p, vertices, table, up)
    collider: MeshCollider | None = None
    shapes = GripperShapes(geom)
    found: list[tuple[float, int, int, Grasp]] = []
    rejections: Counter[str] = Counter()
    batches = [_ring_batch(ring, geom, n, tool, support, d, float(p["table_clearance"]))
               for ring in rings]
    # fcl only ever sees the candidates that pass the geometric checks: a BVH of the faces
    # near them (collision.MeshCollider.restrict) answers their queries exactly
    regions = []
    for b in batches:
        idx = np.flatnonzero([v is None for v in b.reasons])
        if len(idx):
            sub = b.hands.take(idx)
            lo, hi = hand_boxes(geom, sub, swept_open_hand(sub, geom, d))
            regions.append((lo.min(axis=0) - _REGION_PAD, hi.max(axis=0) + _REGION_PAD))
    if regions:
        collider = MeshCollider(vertices, faces)
        collider.restrict(np.array([r[0] for r in regions]), np.array([r[1] for r in regions]))
    for rank, (ring, b) in enumerate(zip(rings, batches)):
        verdicts = list(b.reasons)
        idx = np.flatnonzero([v is None for v in verdicts])
        if len(idx):
            assert collider is not None
            for i, v in zip(idx, check_hands(collider, geom, b.hands.take(idx), shapes)):
                verdicts[i] = v
            idx = np.flatnonzero([v is None for v in verdicts])
        if len(idx):
            sub = b.hands.take(idx)
            sweep = swept_open_hand(sub, geom, d)
            for i, v in zip(idx, check_sweeps(collider, geom, sweep)):
                verdicts[i] = v
            keep = np.array([verdicts[i] is None for i in idx], bool)
            idx = idx[keep]
            if len(idx):
                sub = b.hands.take(idx)
                grasp_d, approach_d = clearances(collider, geom, sub, swept_open_hand(sub, geom, d),
                                                 shapes)
                for k, i in enumerate(idx):
                    g = _grasp(ring, b, int(i), d, up, scored=False)
                    g.margins["clearance"] = float(grasp_d[k])
                    g.margins["approach"] = float(approach_d[k])
                    g.score = grasp_score(g.margins)
                    found.append((g.score, rank, int(i), g))
        for v in verdicts:
            if v is not None:
                rejections[v] += 1
    return _result(found, cap, rejections, t0, support)


def _result(found: list[tuple[float, int, int, Grasp]], cap: int, rejections: Counter[str],
            t0: float, support: Support | None) -> GraspResult:
    """The grasps best first (score, then ring rank, then sample order), at most ``cap``."""
    found.sort(key=lambda t: (-t[0], t[1], t[2]))
    grasps = [t[3] for t in found]
    if cap and len(grasps) > cap:
        grasps = grasps[:cap]
    return GraspResult(grasps=grasps, rejected=int(sum(rejections.values())),
                       rejections=dict(sorted(rejections.items())),
                       seconds=time.perf_counter() - t0, support=support)


# --- the soft hand (gripper.model: soft; geometry in soft_hand.py) -------------------------------

SOFT_REASONS = ("degenerate_frame", "tip_gap", "not_enclosing", "loop_too_long", "table",
                "palm_collision", "approach_collision", "inside", "finger_collision",
                "closing_collision")
"""Rejection reasons of the soft hand, in the order its checks run."""
TILT_FIXABLE = ("table", "palm_collision", "approach_collision", "inside", "finger_collision",
                "closing_collision")
"""Rejections that another approach direction may avoid (the others depend on the section)."""


@dataclass
class _SoftBatch:
    """All samples of one ring for the soft hand (vectorised)."""

    ring: Ring
    points: np.ndarray  # (m, 3) the ring whose section the hand encloses
    samples: np.ndarray  # (n, 3)
    position: np.ndarray  # (n, 3)
    rotation: np.ndarray  # (n, 3, 3)
    tool: np.ndarray  # (3, 3) tool-frame correction (orientations are made per grasp)
    width: np.ndarray  # (n,)
    conf: soft.SoftConfig
    reasons: list[str | None]
    margins: dict[str, np.ndarray]
    loop: np.ndarray  # (n,) hull perimeter of the free hole [m]
    hole: np.ndarray  # (n,) upper bound of the hole's smallest width [m]
    tilt: float
    member: int
    # stretch.FAST: the grasp curls and the closing fingers' table test wait for the candidates
    # that pass the collision tests (``_closing_table``); until then k_grasp is zero and
    # margins["table"] the open approach's. q (n, m, 2): the ring in each hand's plane; low
    # (n,): the open approach's lowest height along the support normal [m]; closing: (support
    # or None, table_clearance).
    q: np.ndarray | None = None
    low: np.ndarray | None = None
    closing: tuple[Support | None, float] | None = None


def _tilted(R: np.ndarray, tilt: float) -> np.ndarray:
    """Frames turned by ``tilt`` [rad] about their z (the approach stays in the ring's plane)."""
    if tilt == 0.0:
        return R
    c, s = math.cos(tilt), math.sin(tilt)
    x, y = R[:, :, 0], R[:, :, 1]
    return np.stack([c * x + s * y, -s * x + c * y, R[:, :, 2]], axis=2)


def _soft_batch(ring: Ring, points: np.ndarray, normals: np.ndarray, geom: soft.SoftGeometry,
                n: int, tool: np.ndarray, support: Support | None, approach_distance: float,
                table_clearance: float, tilt: float = 0.0, member: int = 0,
                memo: dict | None = None) -> _SoftBatch:
    """Soft-hand configurations of n samples of one ring (or of a member of its family)."""
    return _soft_batches(ring, points, normals, geom, n, tool, support, approach_distance,
                         table_clearance, [tilt], member, memo)[0]


def _split(b: _SoftBatch, lo: int, hi: int, tilt: float) -> _SoftBatch:
    """The candidates lo:hi of a batch, as a batch of their own (its arrays are views of the
    batch's; its ``reasons`` list and the configurations' lists are copies)."""
    s = slice(lo, hi)
    c = b.conf
    conf = soft.SoftConfig(k_cage=c.k_cage[s], k_grasp=c.k_grasp[s], tips=c.tips[s],
                           loop=c.loop[s], hole=c.hole[s])
    return _SoftBatch(ring=b.ring, points=b.points, samples=b.samples[s], position=b.position[s],
                      rotation=b.rotation[s], tool=b.tool, width=b.width[s], conf=conf,
                      reasons=b.reasons[s], margins={k: v[s] for k, v in b.margins.items()},
                      loop=b.loop[s], hole=b.hole[s], tilt=tilt, member=b.member,
                      q=None if b.q is None else b.q[s], low=None if b.low is None else b.low[s],
                      closing=b.closing)


def _soft_batches(ring: Ring, points: np.ndarray, normals: np.ndarray, geom: soft.SoftGeometry,
                  n: int, tool: np.ndarray, support: Support | None, approach_distance: float,
                  table_clearance: float, tilts: list[float], member: int = 0,
                  memo: dict | None = None) -> list[_SoftBatch]:
    """``_soft_batch`` of one ring at each of ``tilts`` [rad], computed in one pass (the
    samples and their frames once; every candidate's verdict is its own). No tilts: no batch
    (``gripper.soft.max_tilt`` = 0). ``memo`` (a dict, stretch.FAST): the samples and frames
    of the polylines seen before, by their bytes (the untilted and then the tilted candidates
    of one polyline share them)."""
    if not len(tilts):
        return []
    pts = np.asarray(points, float).reshape(-1, 3)
    key = None
    if memo is not None:
        key = (n, pts.tobytes(), np.asarray(normals, float).reshape(-1, 3).tobytes())
    seen = memo.get(key) if memo is not None else None
    if seen is not None:
        pr, R0, ok0 = seen
    else:
        pr, nr, tr = _sample(pts, normals, n)
        R0, ok0 = ring_frames(nr, tr)
        if memo is not None:
            memo[key] = (pr, R0, ok0)
    per = len(pr)
    R = np.concatenate([_tilted(R0, t) for t in tilts])
    ok, pr = np.tile(ok0, len(tilts)), np.tile(pr, (len(tilts), 1))
    n = len(pr)
    x = R[:, :, 0]
    pg = pr - geom.tau_g * x
    # (n, m, 2) hand plane; a stacked matmul (einsum's loop over this product was 10 x slower)
    q = np.matmul(pts[None] - pg[:, None], R[:, :, :2])
    width = q[:, :, 1].max(axis=1) - q[:, :, 1].min(axis=1)
    reasons = np.array([None] * n, dtype=object)
    reasons[~ok] = "degenerate_frame"
    # a section reaching farther from the roots than the fingers cannot be enclosed
    roots = np.array([geom.root(1.0), geom.root(-1.0)])
    # the largest over the section of the nearer root's distance, squared: sqrt is monotone,
    # so it is the same comparison as with the distances (without (n, m, 2, 2) temporaries)
    near2 = np.minimum((q[:, :, 0] - roots[0, 0]) ** 2 + (q[:, :, 1] - roots[0, 1]) ** 2,
                       (q[:, :, 0] - roots[1, 0]) ** 2 + (q[:, :, 1] - roots[1, 1]) ** 2)
    far = np.sqrt(near2.max(axis=1)) > geom.finger_length + geom.root_spacing
    reasons[(reasons == None) & far] = "not_enclosing"  # noqa: E711
    margins: dict[str, np.ndarray] = {"enclosure": np.full(n, np.nan)}
    low = np.full(n, np.inf)
    if support is not None:  # the open hand's approach first: it needs no curl
        for lo, hi in (soft.palm_box(geom, approach_distance), soft.open_finger_box(geom, approach_distance)):
            low = np.minimum(low, (to_world_box(pg, R, lo, hi) @ support.normal).min(axis=1))
        low_table = low - support.height - table_clearance < 0.0
        reasons[(reasons == None) & low_table] = "table"  # noqa: E711
    # stretch.FAST: each stage of the configurations only for the candidates still in question
    staged = stretch.FAST
    conf = (soft.configure_cage if staged else soft.configure)(geom, q, reasons == None)  # noqa: E711
    loop, hole = np.full(n, np.nan), np.full(n, np.nan)
    if not np.any(reasons == None):  # noqa: E711  every candidate is out already
        b = _SoftBatch(ring=ring, points=pts, samples=pr, position=pg, rotation=R, tool=tool,
                       width=width, conf=conf, reasons=list(reasons), margins=margins,
                       loop=loop, hole=hole, tilt=0.0, member=member)
        return [_split(b, k * per, (k + 1) * per, t) for k, t in enumerate(tilts)]
    gap = np.linalg.norm(conf.tips[:, 0] - conf.tips[:, 1], axis=1) - 2.0 * geom.finger_radius
    live = np.flatnonzero(reasons == None)  # noqa: E711
    below, above = _width_bounds(q[live])
    for i, lo_w, hi_w in zip(live, below, above):
        # the exact hull width only where its bounds do not already decide
        if gap[i] >= hi_w or (gap[i] >= lo_w and gap[i] >= hull_min_width(q[i])):
            reasons[i] = "tip_gap"
    live = np.flatnonzero(reasons == None)  # noqa: E711
    if staged:
        soft.configure_loops(geom, conf, live)
    if len(live):
        enc = np.minimum(soft.arc_distance(geom, 1.0, conf.k_cage[live, 0], q[live]).min(axis=1),
                         soft.arc_distance(geom, -1.0, conf.k_cage[live, 1], q[live]).min(axis=1))
        margins["enclosure"][live] = enc - geom.body
        inside = soft.all_inside if staged else lambda a, b: bool(soft.inside_polygon(a, b).all())
        for i, e in zip(live, enc):
            if not (e >= geom.body and inside(q[i], conf.loop[i])):
                reasons[i] = "not_enclosing"
    cage = ring.cage
    geometric = cage is not None and cage.kind == "geometric" and cage.escape_length is not None
    # only a geometric cage's verdict needs the hole's measures; the others get them when
    # they become grasps (_soft_grasp)
    live = np.flatnonzero(reasons == None) if geometric else np.zeros(0, int)  # noqa: E711
    sag = _hole_sag(geom)
    pts_live = np.array([conf.hole[i] for i in live]).reshape(len(live), 2 * soft.ARC_POINTS, 2)
    below = _width_bounds(pts_live)[0] + 2.0 * sag
    long = _perimeter_low(pts_live) * soft.chord_factor(geom)
    for i, lo_w, lo_p in zip(live, below, long):
        # the exact measures only where their lower bounds do not already reject
        if lo_p >= cage.escape_length and (cage.escape_width is None or lo_w >= cage.escape_width):
            reasons[i] = "loop_too_long"
            continue
        loop[i] = _soft_loop(conf.hole[i], geom)
        if (loop[i] >= cage.escape_length and cage.escape_width is not None
                and lo_w >= cage.escape_width):
            reasons[i] = "loop_too_long"
            continue
        hole[i] = _soft_hole(conf.hole[i], geom)
        if loop[i] >= cage.escape_length and (cage.escape_width is None or hole[i] >= cage.escape_width):
            reasons[i] = "loop_too_long"
    deferred: dict[str, Any] = {}
    if staged:  # the grasp curls and the closing fingers' table test: in _closing_table
        if support is not None:
            margins["table"] = low - support.height - table_clearance
        deferred = {"q": q, "low": low, "closing": (support, table_clearance)}
    elif support is not None:
        live = np.flatnonzero(reasons == None)  # noqa: E711
        if len(live):  # the closing and wrapping fingers
            outline = soft.to_world(pg[live], R[live], soft.curl_outline(geom, conf.k_grasp[live]))
            low[live] = np.minimum(low[live], (outline @ support.normal).min(axis=1) - geom.body)
        margins["table"] = low - support.height - table_clearance
        reasons[(reasons == None) & (margins["table"] < 0.0)] = "table"  # noqa: E711
    b = _SoftBatch(ring=ring, points=pts, samples=pr, position=pg, rotation=R, tool=tool,
                   width=width, conf=conf, reasons=list(reasons), margins=margins, loop=loop,
                   hole=hole, tilt=0.0, member=member, **deferred)
    return [_split(b, k * per, (k + 1) * per, t) for k, t in enumerate(tilts)]


def _closing_table(b: _SoftBatch, geom: soft.SoftGeometry, idx: list[int]) -> list[int]:
    """The deferred last stage of ``_soft_batches`` (stretch.FAST) for the candidates ``idx``
    (``b.closing`` set): their grasp curls, and with a support, their closing and wrapping
    fingers' lowest point and table margins, in place (the numbers the batch gives without
    FAST). Returns the candidates whose fingers come too near the table.

    The collision tests run before it: none depends on the grasp curls, and every rejection of
    either kind is one another approach may avoid (``TILT_FIXABLE``), so which grasps are found
    and which sections are tilted do not depend on the order; only the rejection counts do."""
    if b.closing is None or not idx:
        return []
    sel = np.asarray(idx, np.int64)
    soft.configure_grasp(geom, b.conf, b.q, sel)
    support, clearance = b.closing
    if support is None:
        return []
    outline = soft.to_world(b.position[sel], b.rotation[sel],
                            soft.curl_outline(geom, b.conf.k_grasp[sel]))
    low = np.minimum(b.low[sel], (outline @ support.normal).min(axis=1) - geom.body)
    b.margins["table"][sel] = low - support.height - clearance
    return [int(i) for i in sel[b.margins["table"][sel] < 0.0]]


def _hole_sag(geom: soft.SoftGeometry) -> float:
    """[m] how far a curled finger's arc may bulge beyond the chords between its samples."""
    return geom.min_bend_radius * (1.0 - 1.0 / soft.chord_factor(geom))


def _soft_loop(hole: np.ndarray, geom: soft.SoftGeometry) -> float:
    """[m] the free hole's hull perimeter (hole: its bounding points), enlarged to cover the arcs."""
    return soft.hull_perimeter(hole) * soft.chord_factor(geom)


def _soft_hole(hole: np.ndarray, geom: soft.SoftGeometry) -> float:
    """[m] an upper bound of the free hole's smallest width (hole: its bounding points)."""
    return hull_min_width(hole) + 2.0 * _hole_sag(geom)


def _hole_measures(b: "_SoftBatch", i: int, geom: soft.SoftGeometry) -> tuple[float, float]:
    """(loop, hole) [m] of candidate i, computed once (the batch computes them only where a
    verdict needs them)."""
    if np.isnan(b.loop[i]):
        b.loop[i] = _soft_loop(b.conf.hole[i], geom)
    if np.isnan(b.hole[i]):
        b.hole[i] = _soft_hole(b.conf.hole[i], geom)
    return float(b.loop[i]), float(b.hole[i])


_WIDTH_SLACK = 1e-9
"""[m] (and relative) the width bounds are widened by this against round-off: only where they
decide with that much to spare is the exact ``hull_min_width`` skipped."""


def _width_bounds(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(n,) lower and (n,) upper bounds [m] of ``hull_min_width`` of each point set q (n, M, 2):
    ``width_low`` of the support values in the DIRS directions, and the smallest of those
    directions' widths (each is the hull's width in that direction, not below the smallest),
    both widened by ``_WIDTH_SLACK``."""
    if len(q) == 0:
        return np.zeros(0), np.zeros(0)
    sup = (q @ DIRS).max(axis=1).T  # (K, n)
    half = len(sup) // 2
    above = (sup[:half] + sup[half:]).min(axis=0)
    below = width_low(sup)
    return (below * (1.0 - _WIDTH_SLACK) - _WIDTH_SLACK,
            above * (1.0 + _WIDTH_SLACK) + _WIDTH_SLACK)


def _perimeter_low(q: np.ndarray) -> np.ndarray:
    """(n,) lower bounds [m] of the hull perimeters of the point sets q (n, M, 2): PERIM_LOW
    times the sum of the support values in the DIRS directions (Cauchy's formula), narrowed by
    ``_WIDTH_SLACK``. (``hull_perimeter`` gives 0 only for collinear points: a hole of two
    straight fingers in line, which encloses nothing, so never reaches the loop test.)"""
    if len(q) == 0:
        return np.zeros(0)
    low = PERIM_LOW * (q @ DIRS).max(axis=1).sum(axis=1)
    return low * (1.0 - _WIDTH_SLACK) - _WIDTH_SLACK


def to_world_box(pg: np.ndarray, R: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(n, 8, 3) world corners of the hand-coordinate box [lo, hi] of each hand."""
    corners = np.array([[a, b, c] for a in (lo[0], hi[0]) for b in (lo[1], hi[1]) for c in (lo[2], hi[2])])
    return pg[:, None, :] + np.matmul(corners, R.transpose(0, 2, 1))


def _world_aabb(pg: np.ndarray, R: np.ndarray, lo: np.ndarray, hi: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    c = to_world_box(pg[None], R[None], lo, hi)[0]
    return c.min(axis=0), c.max(axis=0)


def _fcl_box(slot: str, pg: np.ndarray, R: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """A reusable fcl box of the hand-coordinate box [lo, hi] of the hand at (pg, R)."""
    centre = _oriented(pg, R, lo, hi)[0]
    return shapes_pool().get(slot, "box", tuple(float(v) for v in hi - lo), R, centre)


def _box_object(slot: str, pg: np.ndarray, R: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """``_fcl_box``, and its world AABB (for ``MeshCollider``'s region-restricted queries)."""
    return _fcl_box(slot, pg, R, lo, hi), _world_aabb(pg, R, lo, hi)


def _oriented(pg: np.ndarray, R: np.ndarray, lo: np.ndarray, hi: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(world centre, rotation, half-extents) of the hand-coordinate box [lo, hi] of the hand at
    (pg, R): the box ``_fcl_box`` gives fcl."""
    return pg + R @ (0.5 * (lo + hi)), R, 0.5 * (hi - lo)


def _collides(collider: MeshCollider, slot: str, pg: np.ndarray, R: np.ndarray,
              lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(n,) whether the hand-coordinate box [lo, hi] of each of n hands (pg (n, 3), R
    (n, 3, 3)) touches the mesh. Under stretch.FAST the bounds of every box in one call
    (``MeshCollider.boxes_decided``: clear where no face comes within ``FAR_PAD``, touching
    where a vertex lies inside), and fcl, against a BVH of the faces near the box, only for
    the boxes they leave open (the same verdicts); otherwise fcl on each box."""
    if not stretch.FAST:
        return np.array([collider.collides(*_box_object(slot, pg[i], R[i], lo, hi))
                         for i in range(len(pg))], dtype=bool)
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    verdict = collider.boxes_decided(pg + np.einsum("nij,j->ni", R, mid), R, half)
    out = verdict == 1
    for i in np.flatnonzero(verdict < 0):
        out[i] = collider.collides_near(_fcl_box(slot, pg[i], R[i], lo, hi),
                                        *_oriented(pg[i], R[i], lo, hi))
    return out


def _distance(collider: MeshCollider, slot: str, pg: np.ndarray, R: np.ndarray, lo: np.ndarray,
              hi: np.ndarray) -> float:
    """fcl's distance [m] of the hand-coordinate box [lo, hi] of the hand at (pg, R) from the
    mesh, from a BVH of only the faces that may be its nearest (``box_distance``)."""
    return collider.box_distance(_fcl_box(slot, pg, R, lo, hi), *_oriented(pg, R, lo, hi))


class _FingerFaces:
    """A mesh's faces as the finger test needs them: their corners (world), the ball round each
    (a centre and a reach) and ``soft.sample_steps`` (the grid of ``soft.triangle_samples``
    that puts every point of a face within h of one of its samples)."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, h: float) -> None:
        self.tri = vertices[faces]  # (F, 3, 3)
        # each face's box lies within sqrt(3) * radius of its centroid, in any frame
        self.centre = self.tri.mean(axis=1)
        self.reach = math.sqrt(3.0) * np.linalg.norm(self.tri - self.centre[:, None], axis=2).max(axis=1)
        self.steps = soft.sample_steps(self.tri, h)


def _soft_checks(collider: MeshCollider, geom: soft.SoftGeometry, b: _SoftBatch, idx: list[int],
                 samples: tuple[_FingerFaces, np.ndarray], approach_distance: float
                 ) -> dict[int, tuple[str | None, dict[str, float]]]:
    """Collision verdicts of the candidates ``idx`` and their clearances, cheap tests first:
    palm and the open hand's approach (fcl boxes), containment (one ray test for all), the
    batch's deferred grasp curls and closing-finger table test (``_closing_table``, stretch.FAST),
    then the cage fingers and their closing sweep (the exact swept region against surface samples of the
    faces ``samples`` = (the collider's faces, ``_FingerFaces``; the indices of the faces near
    the candidates))."""
    out: dict[int, tuple[str | None, dict[str, float]]] = {}
    plo, phi = soft.palm_box(geom)
    sweeps = (soft.palm_box(geom, approach_distance), soft.open_finger_box(geom, approach_distance))
    # the palm, then each approach box, for the candidates still open: one call per box
    left = np.asarray(idx, np.int64)
    for slot, (lo, hi), reason in (("soft_palm", (plo, phi), "palm_collision"),
                                   ("soft_sweep0", sweeps[0], "approach_collision"),
                                   ("soft_sweep1", sweeps[1], "approach_collision")):
        hit = _collides(collider, slot, b.position[left], b.rotation[left], lo, hi)
        for i in left[hit]:
            out[int(i)] = (reason, {})
        left = left[~hit]
    todo = [int(i) for i in left]
    if not todo:
        return out
    t = np.linspace(0.0, geom.finger_length, 8)
    sel = np.array(todo)
    fingers = np.concatenate([soft.arc_points(geom, 1.0, b.conf.k_cage[sel, 0], t),
                              soft.arc_points(geom, -1.0, b.conf.k_cage[sel, 1], t)], axis=1)
    key = np.concatenate([soft.to_world(b.position[sel], b.rotation[sel], fingers),
                          to_world_box(b.position[sel], b.rotation[sel], plo, phi)], axis=1)
    inside = collider.contains(key.reshape(-1, 3)).reshape(key.shape[:2]).any(axis=1)
    h = soft.SAMPLE_SPACING
    slo, shi = soft.finger_slab(geom, h)
    mid, half = 0.5 * (slo + shi), 0.5 * float(np.linalg.norm(shi - slo)) * (1.0 + 1e-9) + 1e-9
    for i, bad in zip(todo, inside):
        if bad:
            out[i] = ("inside", {})
    low = set(_closing_table(b, geom, [i for i in todo if i not in out]))
    for i in todo:
        if i in out:
            continue
        if i in low:
            out[i] = ("table", {})
            continue
        pg, R = b.position[i], b.rotation[i]
        cache, near = samples
        # the faces meeting the fingers' box, in hand coordinates (the faces too far from the
        # box's centre for their boxes to meet it skipped first), in one compiled pass
        tri, hit = slab_faces_kernel(cache.tri, cache.centre, cache.reach, near, pg, R,
                                     pg + R @ mid, half, slo, shi)
        # every surface point is within h of a sample: clearances less h are lower bounds
        if stretch.FAST:  # the samples made as needed, each face bounded as a whole first
            cage_d, swept = soft.face_clearance(geom, b.conf.k_cage[i], tri,
                                                cache.steps[hit], h, early=True)
        else:
            local = soft.triangle_samples(tri, cache.steps[hit])
            cage_d, swept = soft.finger_clearance(geom, b.conf.k_cage[i], local, h, early=True)
        cage_d = (cage_d - h) - geom.body  # surface clearance
        if cage_d < 0.0:
            out[i] = ("finger_collision", {})
        elif swept:
            out[i] = ("closing_collision", {})
        elif stretch.FAST:
            # the same minima, fcl asked only for what they need: the open fingers' sweep is
            # usually nearer than the palm's, and the fingers nearer than the palm; a box that
            # farther_than places beyond the nearer value cannot change a minimum
            (lo0, hi0), (lo1, hi1) = sweeps
            d1 = _distance(collider, "soft_sweep1", pg, R, lo1, hi1)
            if collider.farther_than(*_oriented(pg, R, lo0, hi0), d1):
                approach = d1
            else:
                approach = min(_distance(collider, "soft_sweep0", pg, R, lo0, hi0), d1)
            if collider.farther_than(*_oriented(pg, R, plo, phi), cage_d):
                clearance = cage_d
            else:
                clearance = min(_distance(collider, "soft_palm", pg, R, plo, phi), cage_d)
            out[i] = (None, {"clearance": float(clearance), "approach": float(approach)})
        else:
            palm, box = _box_object("soft_palm", pg, R, plo, phi)
            approach = min(collider.distance(*_box_object(f"soft_sweep{k}", pg, R, lo, hi))
                           for k, (lo, hi) in enumerate(sweeps))
            out[i] = (None, {"clearance": float(min(collider.distance(palm, box), cage_d)),
                             "approach": float(approach)})
    return out


def _orientation(R: np.ndarray, tool: np.ndarray) -> np.ndarray:
    """(4,) unit quaternion [x, y, z, w] of the frame R (1, 3, 3) corrected by ``tool``."""
    quat = Rotation.from_matrix(R @ tool).as_quat()
    return (quat / np.linalg.norm(quat, axis=1, keepdims=True))[0]


def _soft_grasp(b: _SoftBatch, i: int, geom: soft.SoftGeometry, approach_distance: float,
                up: np.ndarray, extra: Mapping[str, float]) -> Grasp:
    pg, R = b.position[i], b.rotation[i]
    margins: dict[str, Any] = {k: float(v[i]) for k, v in b.margins.items()}
    margins.setdefault("table", None)
    margins.update({"tip_depth": None, "opening": None, "reach": None})
    loop, hole = _hole_measures(b, i, geom)
    margins["loop_length"] = loop
    margins["hole_width"] = hole
    margins.update(_cage_margins(b.ring, loop, hole))
    margins.update(extra)
    tips = soft.to_world(pg[None], R[None], b.conf.tips[i:i + 1])[0]
    open_tips = np.array([geom.root(s) + geom.finger_length * geom.frame(s)[0] for s in (1.0, -1.0)])
    x = R[:, 0]
    return Grasp(ring_id=int(b.ring.id), score=grasp_score(margins), position=pg.copy(),
                 rotation=R.copy(), orientation=_orientation(b.rotation[i:i + 1], b.tool),
                 fingertips=tips,
                 sample=b.samples[i].copy(), width=float(b.width[i]), margins=margins,
                 pre_grasp_position=pg - approach_distance * x, approach=x.copy(),
                 approach_distance=float(approach_distance), retreat=np.asarray(up, float).copy(),
                 open_width=float(np.linalg.norm(open_tips[0] - open_tips[1])),
                 closing_width=float(np.linalg.norm(tips[0] - tips[1])),
                 stroke={"open": [0.0, 0.0],
                         "cage": [float(v) for v in geom.stroke(b.conf.k_cage[i])],
                         "grasp": [float(v) for v in geom.stroke(b.conf.k_grasp[i])]},
                 model="soft", tilt=float(b.tilt), family_member=int(b.member),
                 ring_points=b.points)


def _tilts(geom: soft.SoftGeometry) -> list[float]:
    """Approach tilts tried after the untilted samples of a ring all failed: +-15 deg steps up
    to max_tilt, smallest first."""
    step = math.radians(15.0)
    out = []
    k = 1
    while k * step <= geom.max_tilt + 1e-12:
        out += [k * step, -k * step]
        k += 1
    if geom.max_tilt > 0.0 and (not out or abs(out[-2]) < geom.max_tilt - 1e-9):
        out += [geom.max_tilt, -geom.max_tilt]
    return out


def plan_soft_grasps(vertices: np.ndarray, faces: np.ndarray, rings: list[Ring], p: Params,
                     table: Support | None = None,
                     families: Mapping[int, list[Ring]] | None = None,
                     up: np.ndarray | None = None,
                     surface: Surface | None = None) -> GraspResult:
    """Collision-free caging grasps of the soft hand, best first (``plan_grasps`` with
    ``gripper.model: soft``). Per ring: its samples along the inward normal, then those of the
    other members of its topological family in ``families`` (linked rings around the same
    handle), nearest the reported ring first, until one gives grasps; if none does, approaches
    tilted within the ring's plane (``_tilts``) on those whose candidates failed on what the
    approach changes. If a topological ring still has no grasp: planar sections of its handle's
    tube (``cage.slide.handle_sections``, each checked closed on the surface and linked with
    the solid's H1 basis as the ring is: a cage whatever its length), nearest first, untilted
    then tilted, until one gives grasps; ``surface`` is the prepared mesh's Surface (built from
    vertices and faces when None). Geometric cages never move off their ring. Rejections count
    every candidate tried."""
    t0 = time.perf_counter()
    geom = soft.SoftGeometry.from_params(p)
    n, cap, d, up, support, tool = _settings(p, vertices, table, up)
    clear = float(p["table_clearance"])
    found: list[tuple[float, int, int, Grasp]] = []
    if not rings:
        return GraspResult(grasps=[], rejected=0, rejections={},
                           seconds=time.perf_counter() - t0, support=support)
    colliders: list[MeshCollider] = []  # built when a first candidate needs it (as the rigid hand's)
    face_samples: list[_FingerFaces] = []  # the collider's faces for the finger test, as needed
    rejections: Counter[str] = Counter()
    tried: list[tuple[tuple[int, ...], np.ndarray]] = []  # the handle sections tried (_slide)
    memo: dict | None = {} if stretch.FAST else None  # samples and frames per polyline

    def collider_for(bs: list[_SoftBatch]) -> MeshCollider:
        """The collider, its fcl queries restricted to the faces near the palm and approach
        boxes of the open candidates of ``bs``."""
        if not colliders:
            colliders.append(MeshCollider(vertices, faces))
        box = np.concatenate([
            np.concatenate([to_world_box(b.position[idx], b.rotation[idx], lo_, hi_)
                            for lo_, hi_ in (soft.palm_box(geom, d), soft.open_finger_box(geom, d))],
                           axis=1)
            for b in bs for idx in [[i for i, v in enumerate(b.reasons) if v is None]] if idx])
        colliders[0].restrict(box.min(axis=1) - _REGION_PAD, box.max(axis=1) + _REGION_PAD)
        return colliders[0]

    def batches(ring: Ring, pts: np.ndarray, nrm: np.ndarray, tilts: list[float],
                member: int) -> list[tuple[_SoftBatch, MeshCollider | None]]:
        """The candidates at each tilt, and the collider restricted once for all of them."""
        bs = _soft_batches(ring, pts, nrm, geom, n, tool, support, d, clear, tilts, member, memo)
        live = any(v is None for b in bs for v in b.reasons)
        collider = collider_for(bs) if live else None
        return [(b, collider) for b in bs]

    def attempt(ring: Ring, pts: np.ndarray, nrm: np.ndarray, tilt: float, member: int,
                rank: int, section: Section | None = None,
                pre: tuple[_SoftBatch, MeshCollider | None] | None = None) -> tuple[int, bool]:
        """(grasps found, whether a tilt might help: some candidate failed on what the approach
        direction changes - the table, a collision - rather than on its section's shape).
        ``pre``: the candidates and their collider, when computed already (``batches``)."""
        b = _soft_batch(ring, pts, nrm, geom, n, tool, support, d, clear, tilt, member,
                        memo) if pre is None else pre[0]
        idx = [i for i, v in enumerate(b.reasons) if v is None]
        got = 0
        if idx:
            collider = collider_for([b]) if pre is None or pre[1] is None else pre[1]
            slo, shi = soft.finger_slab(geom, soft.SAMPLE_SPACING)
            corners = to_world_box(b.position[idx], b.rotation[idx], slo, shi).reshape(-1, 3)
            near = collider.faces_meeting(corners.min(axis=0), corners.max(axis=0))
            if not face_samples:
                face_samples.append(_FingerFaces(collider.vertices, collider.faces,
                                                 soft.SAMPLE_SPACING))
            samples = (face_samples[0], near)
            for i, (verdict, extra) in sorted(_soft_checks(collider, geom, b, idx, samples, d).items()):
                if verdict is None:
                    g = _soft_grasp(b, i, geom, d, up, extra)
                    if section is not None:
                        g.section_offset = float(section.offset)
                        g.ring_linking = [int(v) for v in section.linking]
                    found.append((g.score, rank, len(found), g))
                    got += 1
                else:
                    b.reasons[i] = verdict
        for v in b.reasons:
            if v is not None:
                rejections[v] += 1
        return got, any(v in TILT_FIXABLE for v in b.reasons)

    for rank, ring in enumerate(rings):
        members = sorted((families or {}).get(int(ring.id), []), key=lambda r: float(
            np.linalg.norm(np.asarray(r.points).mean(axis=0) - np.asarray(ring.points).mean(axis=0))))
        # the reported ring, then the other members nearest first; untilted, then tilted
        tries = [(0, ring)] + list(enumerate(members, start=1))
        reachable = []
        for k, m in tries:
            got, fixable = attempt(ring, np.asarray(m.points, float), np.asarray(m.normals, float),
                                   0.0, k, rank)
            if got:
                break
            if fixable:
                reachable.append((k, m))
        else:
            if ring.cage is None or ring.cage.kind != "topological":
                continue  # tilts are for handles (a waist's samples already go all round it)
            # all tilts of a member in one batch, tried in order until one gives grasps
            if any(any(attempt(ring, pts, nrm, b[0].tilt, k, rank, pre=b)[0]
                       for b in batches(ring, pts, nrm, _tilts(geom), k))
                   for k, m in reachable
                   for pts, nrm in [(np.asarray(m.points, float), np.asarray(m.normals, float))]):
                continue
            # the stretched ring is locally the shortest loop of its class: where its section
            # (and its family's) failed on its shape alone, the longer sections do too
            if not reachable or not any(ring.cage.linking):
                continue  # (no linking numbers: a ring whose class is not known here)
            if surface is None:
                surface = build_surface(vertices, faces)
            _slide(surface, ring, geom, n, attempt, batches, rank, tried)
    return _result(found, cap, rejections, t0, support)


def _slide(surface: Surface, ring: Ring, geom: soft.SoftGeometry, n: int, attempt, batches,
           rank: int, tried: list[tuple[tuple[int, ...], np.ndarray]]) -> None:
    """Grasps round planar sections of a topological ring's handle (``handle_sections``: on the
    surface, closed, linked as the ring): nearest first untilted, then tilted on those whose
    candidates failed on what the approach changes, until one section gives grasps. The samples
    of every other step start half a sample spacing further along the section than its first
    point (which is where the isocurve walk started, not a fixed place round the tube: this
    spreads the samples, it does not interleave them exactly). ``tried``: (linking class,
    centre) of the sections tried for other rings of this plan; a section of the same class
    centred within half a step of one is not tried again (two rings around one handle sweep the
    same tube), and only sections actually tried are added."""
    assert ring.cage is not None and ring.cage.kind == "topological"
    linking = np.asarray(ring.cage.linking, dtype=np.int64)
    sections = handle_sections(surface, np.asarray(ring.points, float), linking)
    nz = linking[linking != 0]
    key = tuple(int(v) for v in (linking if len(nz) and nz[0] > 0 else -linking))
    near = 0.5 * float(ring.length) / STEPS_PER_LENGTH
    seen = [c for k, c in tried if k == key]
    reachable = []
    for k, sec in enumerate(sections):  # the two sides alternate: k // 2 counts the steps
        if any(float(np.linalg.norm(sec.centre - c)) < near for c in seen):
            continue
        tried.append((key, sec.centre))
        pts, nrm = _restart(sec.points, sec.normals, 0.5 / n) if (k // 2) % 2 else (
            sec.points, sec.normals)
        got, fixable = attempt(ring, pts, nrm, 0.0, 0, rank, sec)
        if got:
            return
        if fixable:
            reachable.append((sec, pts, nrm))
    for sec, pts, nrm in reachable:
        if any(attempt(ring, pts, nrm, b[0].tilt, 0, rank, sec, b)[0]
               for b in batches(ring, pts, nrm, _tilts(geom), 0)):
            return


def _restart(points: np.ndarray, normals: np.ndarray, fraction: float
             ) -> tuple[np.ndarray, np.ndarray]:
    """The closed polyline (n, 3) started ``fraction`` (in [0, 1)) of its length further along:
    a point inserted there on its segment (the normal interpolated linearly and re-normalised),
    the rest in order. The same closed curve."""
    q = np.roll(points, -1, axis=0)
    seg = np.linalg.norm(q - points, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    i = int(min(np.searchsorted(cum, fraction * cum[-1], side="right") - 1, len(points) - 1))
    t = (fraction * cum[-1] - cum[i]) / seg[i] if seg[i] > 0 else 0.0
    p = points[i] + t * (q[i] - points[i])
    nn = normals[i] + t * (normals[(i + 1) % len(points)] - normals[i])
    nn = nn / max(float(np.linalg.norm(nn)), _EPS)
    order = np.r_[i + 1:len(points), 0:i + 1]
    return np.vstack([p, points[order]]), np.vstack([nn, normals[order]])


HINTS = {
    "tip_gap": "the fingers' tips stay too far apart to close round the ring's section: longer "
               "fingers (gripper.soft.finger_length; rigid: a smaller tau_tip) would close it",
    "tips_cross": "the ring is narrower than 2 * tau_tip: a smaller tau_tip",
    "not_enclosing": "the ring's section is larger than the fingers can wrap: longer fingers "
                     "(gripper.soft.finger_length, or gripper.finger_length for the rigid hand)",
    "loop_too_long": "the closed hand's hole is not shorter than the ring's escape length (nor "
                     "narrower than its escape width): thinner fingers (gripper.finger_radius), a "
                     "smaller gripper.soft.cage_clearance, or a waist with a larger margin",
    "opening": "the ring is wider than the hand opens: a larger gripper.max_opening",
    "reach": "the fingers are too short to reach past the ring: a longer gripper.finger_length",
    "table": "the hand or its approach comes down to the support plane: support_plane: none "
             "for an object held in the air, a smaller gripper.palm_size or approach_distance",
    "palm_collision": "the palm hits the object: a larger tau_g or a smaller gripper.palm_size",
    "approach_collision": "the open hand's approach hits the object: a smaller approach_distance "
                          "or shorter fingers",
    "finger_collision": "the curled fingers hit the object: a larger gripper.soft.cage_clearance "
                        "or thinner fingers (gripper.finger_radius)",
    "closing_collision": "the fingers hit the object while curling in (they swing out before "
                         "they close): shorter fingers (gripper.soft.finger_length)",
    "inside": "the hand would lie inside the object",
    "degenerate_frame": "the ring's samples have no well-defined frame (a degenerate ring)",
}
"""What to change, by rejection reason, when a plan ends without a grasp."""


def no_grasp_reason(rejections: Mapping[str, int]) -> str:
    """One line for a plan whose every candidate was rejected: the counts, and what would change
    the two commonest verdicts."""
    if not rejections:
        return "no grasps"
    top = sorted(rejections.items(), key=lambda kv: -kv[1])
    parts = ", ".join(f"{k}: {v}" for k, v in top)
    hints = "; ".join(f"{k}: {HINTS[k]}" for k, _ in top[:2] if k in HINTS)
    return f"no collision-free caging grasp: every candidate was rejected ({parts})" + (
        f" - {hints}" if hints else "")
