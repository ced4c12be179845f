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

import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np
from scipy.spatial.transform import Rotation

from .collision import MeshCollider, check_hands, check_sweeps, clearances, hand_boxes
from ..model.errors import ParameterError
from ..mesh.field import up_or_z
from .gripper import (GripperGeometry, GripperShapes, Hands, hands as make_hands, loop_length,
                      loop_polygon, lowest_height, pre_grasp_positions, swept_open_hand)
from ..model.params import as_params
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


def support_plane(vertices: np.ndarray, params: Mapping[str, Any] | None = None,
                  table: Support | None = None) -> Support | None:
    """The support plane the grasps must stay above: None with ``support_plane: none``, else
    ``table`` if given (the cloud path's table plane), else the plane through the lowest vertex
    along ``up``."""
    p = as_params(params)
    if p["support_plane"] == "none":
        return None
    if table is not None:
        return table
    up = up_or_z(p["up"])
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


def grasp_candidates(ring: Ring, params: Mapping[str, Any] | None = None,
                     geom: GripperGeometry | None = None,
                     support: Support | None = None) -> list[GraspCandidate]:
    """Every sample's hand configuration for one ring, with its geometric verdict (no mesh; the
    table check only when a ``support`` plane is given)."""
    p = as_params(params)
    geom = geom or GripperGeometry.from_params(p)
    d = float(p["approach_distance"])
    b = _ring_batch(ring, geom, int(p["samples_per_ring"]), tool_rotation(p["tool_frame_rotation"]),
                    support, d, float(p["table_clearance"]))
    h = b.hands
    up = up_or_z(p["up"])
    return [GraspCandidate(grasp=_grasp(ring, b, i, d, up), roots=h.roots[i].copy(),
                           knuckles=h.knuckles[i].copy(), opening=float(h.opening[i]),
                           reach=h.reach[i].copy(), reason=b.reasons[i]) for i in range(len(h))]


def plan_grasps(vertices: np.ndarray, faces: np.ndarray, rings: list[Ring],
                params: Mapping[str, Any] | None = None,
                geom: GripperGeometry | None = None, table: Support | None = None) -> GraspResult:
    """Collision-free caging grasps for ranked rings on the prepared mesh, best first.

    Every candidate of every ring is checked; the survivors get their margins and score (module
    docstring) and are sorted best first across rings; ``max_grasps`` > 0 keeps the best that
    many. ``geom`` overrides the gripper parameters (e.g. to select ``finger_shape='straight'``);
    ``table`` is the cloud path's table plane (else the lowest point along ``up``)."""
    t0 = time.perf_counter()
    p = as_params(params)
    geom = geom or GripperGeometry.from_params(p)
    n = int(p["samples_per_ring"])
    cap = int(p["max_grasps"])
    d = float(p["approach_distance"])
    up = up_or_z(p["up"])
    support = support_plane(vertices, p, table)
    tool = tool_rotation(p["tool_frame_rotation"])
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
    found.sort(key=lambda t: (-t[0], t[1], t[2]))
    grasps = [t[3] for t in found]
    if cap and len(grasps) > cap:
        grasps = grasps[:cap]
    return GraspResult(grasps=grasps, rejected=int(sum(rejections.values())),
                       rejections=dict(sorted(rejections.items())),
                       seconds=time.perf_counter() - t0, support=support)
