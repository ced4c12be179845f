"""Caging grasps from stretched rings: the paper's Algorithm 1 made precise by DESIGN.md §2.

Per ring (lengths in metres, input frame):

1. ``sample_ring``: ``samples_per_ring`` points p_r evenly by arc length along the closed
   polyline, starting at its first point, each with the inward unit normal n_r interpolated
   linearly between the two polyline points around it and re-normalised (this is also the rope
   end-effector's output).
2. ``ring_frames``: x = n_r, y = the polyline tangent at p_r (central difference over a quarter
   sample spacing each way, in the polyline's order) made orthogonal to x, z = x × y.
3. Hand position p_g = p_r − tau_g·x; finger tips f_i = p_r + tau_f·x + tau_i·y with
   tau_0 = max over all ring points p of (p − p_r)·y − tau_tip and tau_1 = min of the same + tau_tip;
   the ring's width along y is max − min.
4. Orientation: quaternion [x, y, z, w] of ``R @ tool_frame_rotation``.
5. Rejections, first failing check wins (the reason names are the keys of ``rejections``):
   ``degenerate_frame`` (normal or tangent vanishes, or they are parallel), ``tips_cross``
   (tau_0 < tau_1: the ring is narrower than 2·tau_tip), ``tip_gap`` (tip gap tau_0 − tau_1 not
   smaller than the width: the cage would not close), ``opening`` (the open hand needs more than
   ``gripper.max_opening``), ``reach`` (a finger is shorter than its path to its tip),
   ``palm_collision`` / ``finger_collision`` (fcl, surface contact) and ``inside`` (the hand lies
   inside the solid). The hand model is ``gripper.py``'s; the configuration checked is the one the
   returned pose and tips define.
"""
from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np
from scipy.spatial.transform import Rotation

from .collision import MeshCollider, check_hands
from .errors import ParameterError
from .gripper import GripperGeometry, GripperShapes, Hands, hands as make_hands
from .params import Params, as_params
from .results import Grasp, Ring

_EPS = 1e-12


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


@dataclass
class _Batch:
    """All samples of one ring (vectorised)."""

    samples: np.ndarray  # (n, 3) p_r
    rotation: np.ndarray  # (n, 3, 3)
    quat: np.ndarray  # (n, 4)
    width: np.ndarray  # (n,)
    hands: Hands
    reasons: list[str | None]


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


def _params(params: Mapping[str, Any] | None) -> Params:
    return as_params(params)


def _ring_batch(ring: Ring, geom: GripperGeometry, n: int, tool: np.ndarray) -> _Batch:
    """Hand configurations for all n samples of a ring, with their geometric verdicts."""
    pr, nr, tr = _sample(ring.points, ring.normals, n)
    R, ok = ring_frames(nr, tr)
    x, y = R[:, :, 0], R[:, :, 1]
    pg = pr - geom.tau_g * x
    proj = np.einsum("nmk,nk->nm", np.asarray(ring.points, float)[None] - pr[:, None], y)
    hi, lo = proj.max(axis=1), proj.min(axis=1)
    width = hi - lo
    tau = np.stack([hi - geom.tau_tip, lo + geom.tau_tip], axis=1)  # (n, 2)
    tips = pr[:, None] + geom.tau_f * x[:, None] + tau[:, :, None] * y[:, None]
    quat = Rotation.from_matrix(R @ tool).as_quat()
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    h = make_hands(geom, pg, R, tips)
    gap = tau[:, 0] - tau[:, 1]
    checks = [("degenerate_frame", ~ok), ("tips_cross", gap < 0.0), ("tip_gap", gap >= width),
              ("opening", h.opening > geom.max_opening + _EPS),
              ("reach", h.reach.max(axis=1) > geom.finger_length + _EPS)]
    reasons: list[str | None] = [None] * n
    for name, bad in reversed(checks):  # first failing check wins
        for i in np.flatnonzero(bad):
            reasons[i] = name
    return _Batch(samples=pr, rotation=R, quat=quat, width=width, hands=h, reasons=reasons)


def _grasp(ring: Ring, b: _Batch, i: int) -> Grasp:
    return Grasp(ring_id=int(ring.id), score=float(ring.score), position=b.hands.position[i].copy(),
                 rotation=b.rotation[i].copy(), orientation=b.quat[i].copy(),
                 fingertips=b.hands.tips[i].copy(), sample=b.samples[i].copy(),
                 width=float(b.width[i]))


def grasp_candidates(ring: Ring, params: Mapping[str, Any] | None = None,
                     geom: GripperGeometry | None = None) -> list[GraspCandidate]:
    """Every sample's hand configuration for one ring, with its geometric verdict (no mesh)."""
    p = _params(params)
    geom = geom or GripperGeometry.from_params(p)
    b = _ring_batch(ring, geom, int(p["samples_per_ring"]), tool_rotation(p["tool_frame_rotation"]))
    h = b.hands
    return [GraspCandidate(grasp=_grasp(ring, b, i), roots=h.roots[i].copy(),
                           knuckles=h.knuckles[i].copy(), opening=float(h.opening[i]),
                           reach=h.reach[i].copy(), reason=b.reasons[i]) for i in range(len(h))]


def plan_grasps(vertices: np.ndarray, faces: np.ndarray, rings: list[Ring],
                params: Mapping[str, Any] | None = None,
                geom: GripperGeometry | None = None) -> GraspResult:
    """Collision-free caging grasps for ranked rings on the prepared mesh.

    Grasps come in ring order (``rings`` is already ranked), then sample order; score = the
    ring's score. With ``max_grasps`` > 0 planning stops at that many grasps and later candidates
    are neither checked nor counted. ``geom`` overrides the gripper parameters (e.g. to select
    ``finger_shape='straight'``)."""
    t0 = time.perf_counter()
    p = _params(params)
    geom = geom or GripperGeometry.from_params(p)
    n = int(p["samples_per_ring"])
    cap = int(p["max_grasps"])
    tool = tool_rotation(p["tool_frame_rotation"])
    collider: MeshCollider | None = None
    shapes = GripperShapes(geom)
    grasps: list[Grasp] = []
    rejections: Counter[str] = Counter()
    for ring in rings:
        b = _ring_batch(ring, geom, n, tool)
        verdicts = list(b.reasons)
        feasible = np.array([r is None for r in verdicts], bool)
        if feasible.any():
            if collider is None:
                collider = MeshCollider(vertices, faces)
            idx = np.flatnonzero(feasible)
            for i, v in zip(idx, check_hands(collider, geom, b.hands.take(idx), shapes)):
                verdicts[i] = v
        for i, v in enumerate(verdicts):
            if v is None:
                grasps.append(_grasp(ring, b, i))
                if cap and len(grasps) >= cap:
                    break
            else:
                rejections[v] += 1
        if cap and len(grasps) >= cap:
            break
    return GraspResult(grasps=grasps, rejected=int(sum(rejections.values())),
                       rejections=dict(sorted(rejections.items())),
                       seconds=time.perf_counter() - t0)
