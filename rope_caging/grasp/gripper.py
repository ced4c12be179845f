"""Geometry of the two-finger soft hand (linear-motor, cable-driven silicone fingers on a palm).

All lengths in metres, all coordinates in the input frame unless said otherwise. A hand frame is
a rotation ``R`` whose columns are (x, y, z) = (approach, ring tangent, x × y) and an origin
``p_g`` (the hand position); "hand coordinates" (a, b, c) mean the point ``p_g + a x + b y + c z``.

The hand model (what the collision checker tests, and what a grasp's pose and tips imply):

- **Palm**: a box of size ``palm_size`` along (x, y, z), centred at hand coordinates
  ``palm_offset``. Its front face (towards the object) is at ``a_front = offset_x + size_x / 2``
  (0 with the defaults: the front face contains the hand position).
- **Finger roots**: on the palm's front-face plane, symmetric about the hand axis, at hand
  coordinates ``(a_front, ±opening / 2, 0)`` — root 0 on the +y side (the side of tip f_0).
  ``opening`` is the smallest one that lets the *open* (straight) fingers pass beside the ring:
  ``opening / 2 = max(tau_0, -tau_1) + 2 tau_tip + finger_radius + collision_margin``, i.e. each
  open finger's surface clears the ring's extent along y by ``tau_tip + collision_margin``
  (the same clearance by which the tips are inset). The hand must have
  ``opening <= max_opening``.
- **Fingers in the cage configuration** (``finger_shape``):

  - ``"hook"`` (default): the soft finger runs straight along x from its root to the depth of its
    tip, then curls in along y to the tip: a polyline root → knuckle → tip with the knuckle at hand
    coordinates ``(a_tip, ±opening / 2, 0)``. This is how the cable-driven fingers wrap an object.
  - ``"straight"``: the finger is the segment root → tip (a rigid finger; with tips behind a convex
    object it usually cuts through it).

  Each finger is a chain of capsules of radius ``finger_radius`` around that polyline; its
  centre-line length must not exceed ``finger_length`` (otherwise it cannot reach its tip).

- **Open hand and approach**: the same palm and roots with each finger straightened along +x to
  the centre-line length it uses in the cage configuration (``reach``; the soft finger unbent).
  The open hand moves from the pre-grasp pose ``p_g - approach_distance x`` straight to the grasp
  pose. Because the motion is a translation along x and the open palm box and straight fingers
  are aligned with x, the swept volume is exactly the palm box lengthened backwards by
  ``approach_distance`` plus, per finger, the capsule from ``root - approach_distance x`` to
  ``root + reach x`` (``swept_open_hand``): no sampling of the motion, nothing can be skipped.
- **Closing loop**: the closed polyline root 1 → root 0 (palm face) → knuckle 0 → tip 0 → tip 1 (the
  gap) → knuckle 1 → root 1, in the hand plane (x, y). The ring's cross-section must lie inside
  it; its length (``loop_length``, centre-line, so an upper bound of the hole the fingers leave)
  is what an object would have to pass through.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator

import fcl
import numpy as np

from ..model.params import Params

FINGER_SHAPES = ("hook", "straight")


@dataclass(frozen=True)
class GripperGeometry:
    """Hand geometry and Algorithm 1 offsets [m]; see the module docstring for the model."""

    palm_size: tuple[float, float, float]
    palm_offset: tuple[float, float, float]
    finger_length: float
    finger_radius: float
    max_opening: float
    tau_g: float
    tau_f: float
    tau_tip: float
    margin: float = 0.0
    finger_shape: str = "hook"

    def __post_init__(self) -> None:
        if self.finger_shape not in FINGER_SHAPES:
            raise ValueError(f"finger_shape must be one of {FINGER_SHAPES}, got {self.finger_shape!r}")

    @classmethod
    def from_params(cls, params: Params, finger_shape: str = "hook") -> GripperGeometry:
        """Read the grasp-section parameters (``gripper.*``, ``tau_*``, ``collision_margin``)."""
        p = params
        return cls(palm_size=tuple(float(v) for v in p["gripper.palm_size"]),
                   palm_offset=tuple(float(v) for v in p["gripper.palm_offset"]),
                   finger_length=float(p["gripper.finger_length"]),
                   finger_radius=float(p["gripper.finger_radius"]),
                   max_opening=float(p["gripper.max_opening"]),
                   tau_g=float(p["tau_g"]), tau_f=float(p["tau_f"]), tau_tip=float(p["tau_tip"]),
                   margin=float(p["collision_margin"]), finger_shape=finger_shape)

    @classmethod
    def default(cls) -> GripperGeometry:
        """The geometry of the default parameters."""
        return cls.from_params(Params())

    @property
    def palm_front(self) -> float:
        """Hand x coordinate of the palm's front face [m]."""
        return float(self.palm_offset[0] + 0.5 * self.palm_size[0])


@dataclass
class Hands:
    """A batch of n hand configurations (vectorised); every array's first axis is the grasp."""

    position: np.ndarray  # (n, 3) hand origin p_g
    rotation: np.ndarray  # (n, 3, 3) columns x, y, z
    tips: np.ndarray  # (n, 2, 3) finger tips f_0, f_1
    roots: np.ndarray  # (n, 2, 3) finger roots on the palm face
    knuckles: np.ndarray  # (n, 2, 3) bend point of each finger (hook) or segment midpoint (straight)
    opening: np.ndarray  # (n,) distance between the roots [m]
    reach: np.ndarray  # (n, 2) centre-line length each finger needs [m]

    def __len__(self) -> int:
        return len(self.position)

    def take(self, idx: np.ndarray) -> "Hands":
        """The configurations at indices ``idx``."""
        return Hands(**{k: getattr(self, k)[idx] for k in self.__dataclass_fields__})

    def fingers(self) -> np.ndarray:
        """(n, 2, 3, 3) finger polylines root → knuckle → tip."""
        return np.stack([self.roots, self.knuckles, self.tips], axis=2)

    def palm_centre(self, geom: GripperGeometry) -> np.ndarray:
        """(n, 3) palm box centres."""
        return self.position + np.einsum("nij,j->ni", self.rotation, np.asarray(geom.palm_offset))

    def palm_corners(self, geom: GripperGeometry) -> np.ndarray:
        """(n, 8, 3) palm box corners."""
        signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
        local = np.asarray(geom.palm_offset) + 0.5 * signs * np.asarray(geom.palm_size)
        return self.position[:, None, :] + np.einsum("nij,kj->nki", self.rotation, local)


def hands(geom: GripperGeometry, position: np.ndarray, rotation: np.ndarray,
          tips: np.ndarray) -> Hands:
    """The cage configurations (module docstring) for hand poses and finger tips.

    position (n, 3), rotation (n, 3, 3), tips (n, 2, 3) -> Hands. The opening is derived from the
    tips' y coordinates (tau_0 = y of f_0, tau_1 = y of f_1 in hand coordinates)."""
    position = np.asarray(position, float).reshape(-1, 3)
    rotation = np.asarray(rotation, float).reshape(-1, 3, 3)
    tips = np.asarray(tips, float).reshape(-1, 2, 3)
    x, y = rotation[:, :, 0], rotation[:, :, 1]
    local = np.einsum("nkj,nji->nki", tips - position[:, None, :], rotation)  # (n, 2, 3) hand coords
    half = (np.maximum(local[:, 0, 1], -local[:, 1, 1]) + 2.0 * geom.tau_tip
            + geom.finger_radius + geom.margin)
    side = np.array([1.0, -1.0])
    roots = (position[:, None, :] + geom.palm_front * x[:, None, :]
             + (half[:, None] * side)[:, :, None] * y[:, None, :])
    if geom.finger_shape == "hook":
        knuckles = roots + (local[:, :, 0] - geom.palm_front)[:, :, None] * x[:, None, :]
    else:
        knuckles = 0.5 * (roots + tips)
    reach = (np.linalg.norm(knuckles - roots, axis=2) + np.linalg.norm(tips - knuckles, axis=2))
    return Hands(position=position, rotation=rotation, tips=tips, roots=roots, knuckles=knuckles,
                 opening=2.0 * half, reach=reach)


def z_to(d: np.ndarray) -> np.ndarray:
    """Rotations (..., 3, 3) taking the local z axis to the directions d (..., 3) (any length > 0)."""
    d = np.asarray(d, float)
    d = d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-300)
    a = np.where((np.abs(d[..., 0]) < 0.9)[..., None], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    u = np.cross(a, d)
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    return np.stack([u, np.cross(d, u), d], axis=-1)


def capsule_object(a: np.ndarray, b: np.ndarray, radius: float) -> fcl.CollisionObject:
    """An fcl capsule of ``radius`` around the segment a → b (a sphere if it is degenerate)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    length = float(np.linalg.norm(b - a))
    mid = 0.5 * (a + b)
    if length < 1e-12:
        return fcl.CollisionObject(fcl.Sphere(radius), fcl.Transform(mid))
    return fcl.CollisionObject(fcl.Capsule(radius, length), fcl.Transform(z_to(b - a), mid))


class GripperShapes:
    """fcl collision objects for the hand (palm box and four finger capsules, inflated by the
    collision margin), posed for each configuration of a batch. The palm object is reused; a
    finger capsule is reused while its length stays the same (the hook's straight part)."""

    def __init__(self, geom: GripperGeometry) -> None:
        self.geom = geom
        m = geom.margin
        self.palm = fcl.CollisionObject(fcl.Box(*[float(s) + 2.0 * m for s in geom.palm_size]),
                                        fcl.Transform())
        self.radius = geom.finger_radius + m
        self._slots: list[tuple[float, fcl.CollisionObject, fcl.Capsule | None] | None] = [None] * 4

    def posed(self, hands: Hands) -> Iterator[tuple[fcl.CollisionObject, list[fcl.CollisionObject]]]:
        """For each configuration: (palm, [finger 0 proximal, distal, finger 1 proximal, distal]).

        The objects are re-posed in place: use them before advancing the iterator."""
        centre = hands.palm_centre(self.geom)
        poly = hands.fingers()  # (n, 2, 3, 3)
        a = poly[:, :, :-1].reshape(len(hands), 4, 3)
        b = poly[:, :, 1:].reshape(len(hands), 4, 3)
        length = np.linalg.norm(b - a, axis=2)
        mid = 0.5 * (a + b)
        rot = z_to(np.where((length > 1e-12)[..., None], b - a, [0.0, 0.0, 1.0]))
        for i in range(len(hands)):
            self.palm.setTransform(fcl.Transform(hands.rotation[i], centre[i]))
            fingers = [self._capsule(k, float(length[i, k]), rot[i, k], mid[i, k]) for k in range(4)]
            yield self.palm, fingers

    def _capsule(self, slot: int, length: float, rot: np.ndarray, mid: np.ndarray) -> fcl.CollisionObject:
        cached = self._slots[slot]
        if cached is not None and cached[0] == length:
            obj = cached[1]
            obj.setTransform(fcl.Transform(rot, mid))
            return obj
        if cached is not None and cached[2] is not None and length >= 1e-12:
            # python-fcl leaks ~32 bytes per CollisionObject (10 kB per plan, without bound in a
            # long-running node): resize the slot's capsule in place instead of making a new one
            obj, capsule = cached[1], cached[2]
            capsule.lz = length
            capsule.computeLocalAABB()
            obj.setTransform(fcl.Transform(rot, mid))
            self._slots[slot] = (length, obj, capsule)
            return obj
        if length < 1e-12:
            obj, capsule = fcl.CollisionObject(fcl.Sphere(self.radius), fcl.Transform(mid)), None
        else:
            capsule = fcl.Capsule(self.radius, length)
            obj = fcl.CollisionObject(capsule, fcl.Transform(rot, mid))
        self._slots[slot] = (length, obj, capsule)
        return obj


def loop_polygon(hands: Hands) -> np.ndarray:
    """(n, 6, 3) vertices of the closing loop: root 1, root 0, knuckle 0, tip 0, tip 1, knuckle 1
    (closed: the last connects back to the first)."""
    return np.stack([hands.roots[:, 1], hands.roots[:, 0], hands.knuckles[:, 0], hands.tips[:, 0],
                     hands.tips[:, 1], hands.knuckles[:, 1]], axis=1)


def loop_length(hands: Hands) -> np.ndarray:
    """(n,) centre-line length of the closing loop [m]: palm face between the roots, both
    fingers and the gap between the tips."""
    poly = loop_polygon(hands)
    return np.linalg.norm(np.roll(poly, -1, axis=1) - poly, axis=2).sum(axis=1)


@dataclass
class Sweep:
    """Swept volume of the open hand moving ``distance`` along x into each grasp pose."""

    palm_centre: np.ndarray  # (n, 3) centre of the lengthened palm box
    palm_size: np.ndarray  # (3,) its size along the hand x, y, z
    rotation: np.ndarray  # (n, 3, 3)
    finger_a: np.ndarray  # (n, 2, 3) back end of each swept straight finger (root at pre-grasp)
    finger_b: np.ndarray  # (n, 2, 3) front end (the open finger's tip at the grasp pose)


def swept_open_hand(hands: Hands, geom: GripperGeometry, distance: float) -> Sweep:
    """The exact swept volume of the open hand's approach (module docstring)."""
    x = hands.rotation[:, :, 0]
    d = float(distance)
    size = np.asarray(geom.palm_size, float) + np.array([d, 0.0, 0.0])
    centre = hands.palm_centre(geom) - 0.5 * d * x
    a = hands.roots - d * x[:, None, :]
    b = hands.roots + hands.reach[:, :, None] * x[:, None, :]
    return Sweep(palm_centre=centre, palm_size=size, rotation=hands.rotation, finger_a=a, finger_b=b)


def pre_grasp_positions(hands: Hands, distance: float) -> np.ndarray:
    """(n, 3) hand origins of the pre-grasp poses: ``distance`` back along -x."""
    return hands.position - float(distance) * hands.rotation[:, :, 0]


def _box_low(centre: np.ndarray, rotation: np.ndarray, size: np.ndarray, up: np.ndarray) -> np.ndarray:
    """(n,) lowest height along unit ``up`` of boxes (centre (n, 3), rotation (n, 3, 3), size (3,))."""
    extent = 0.5 * np.abs(np.einsum("nij,i->nj", rotation, up)) @ np.asarray(size, float)
    return centre @ up - extent


def lowest_height(hands: Hands, geom: GripperGeometry, sweep: Sweep, up: np.ndarray) -> np.ndarray:
    """(n,) lowest point along unit ``up`` of the whole hand at the grasp (palm, bent fingers) and
    of its open approach (swept palm and fingers), including the collision margin [m]."""
    up = np.asarray(up, float)
    m = geom.margin
    low = _box_low(sweep.palm_centre, sweep.rotation, sweep.palm_size + 2.0 * m, up)
    r = geom.finger_radius + m
    pts = np.concatenate([hands.fingers().reshape(len(hands), -1, 3), sweep.finger_a, sweep.finger_b],
                         axis=1)
    return np.minimum(low, (pts @ up).min(axis=1) - r)
