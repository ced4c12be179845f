"""A closed rope of capsules shaken around a fixed object in pybullet: one trial at one length.

The object is a static concave triangle mesh; the rope is ``links`` capsules of the rope's
radius in chains of ball joints (pybullet multibodies: reduced coordinates, so a chain does not
stretch under load), the chains joined end to end by point-to-point constraints, closing the
loop. The rope starts around a ring, offset outward from the surface, and is shaken: gravity
turns through a set of directions, wobbling about each and pulsing. Nothing is random: a run
is a function of its inputs. The trial ends ``escaped``
when the rope no longer touches the object's bounding box, ``invalid`` when a link's axis lies
inside the solid (the rope went through the surface: the run says nothing), else ``held``.

Lengths given to and returned from this module are the plan's units; the simulation runs in a
world scaled so that the rope's radius is :data:`SIM_RADIUS` (Bullet's contact thresholds and
margins are tuned for bodies of about that size and larger), with gravity scaled alike, so time
is physical. The rope's *length* is the length of the zero-thickness loop it stands for: its
centreline is longer by 2π·radius (exact around a convex section, where the centreline runs at
the radius from the loop it wraps).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from ..mesh.stretch import polyline_length
from ..model.errors import RopeCagingError

CHAIN = 20  # links per multibody
SIM_RADIUS = 0.1  # the rope's radius in the simulated world [sim units]
G = 9.81  # [m/s^2], scaled with the world

Outcome = Literal["held", "escaped", "invalid"]


class PhysicsMissing(RopeCagingError):
    """pybullet is not installed (the optional extra ``[verify]``)."""


def import_pybullet():
    """The pybullet module, or PhysicsMissing naming the extra to install."""
    import os
    import sys

    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    sys.stdout.flush()
    saved = os.dup(1)  # its import prints its build time on the C stdout: keep ours clean
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            import pybullet
    except ImportError:
        raise PhysicsMissing("verify needs pybullet: pip install 'rope_caging[verify]' "
                             "(or pip install pybullet)") from None
    finally:
        os.dup2(saved, 1)
        os.close(saved)
    return pybullet


@dataclass(frozen=True)
class Shake:
    """How a trial shakes the rope (times in physical seconds).

    ``directions``: gravity directions (14: the 6 axes and 8 cube diagonals of the frame whose z is
    the plan's up; 6: the axes only); ``phase_s`` seconds per direction; gravity wobbles by
    ``wobble`` (tangent of the cone's half-angle) at ``wobble_hz`` and its magnitude pulses by
    ± ``pulse`` at twice that; ``dt`` the time step, ``iterations`` solver iterations, ``erp``
    the joints' error reduction (0.8: the chains' end-to-end constraints stay within about 1 %
    under the load of a rope wedged on a shoulder; Bullet's default 0.2 let them stretch 20 %);
    ``damping`` the multibodies' damping (2: a free rope falls at about 0.3 m/s, a third of its
    radius per step); ``friction`` rope-object friction (0: caging is frictionless);
    ``check_s`` how often the rope is tested for being inside the solid or off the object (every
    other step, under 1 mm of travel: a link that tunnelled through a 5 mm wall between two looks
    would pass for an escape)."""

    directions: int = 14
    phase_s: float = 0.3
    wobble: float = 0.35
    wobble_hz: float = 3.0
    pulse: float = 0.3
    dt: float = 1.0 / 300.0
    iterations: int = 20
    damping: float = 2.0
    erp: float = 0.8
    friction: float = 0.0
    check_s: float = 1.0 / 150.0

    def __post_init__(self) -> None:
        if self.directions not in (6, 14):
            raise RopeCagingError(f"directions must be 6 or 14, got {self.directions}")
        if not (self.phase_s > 0 and self.dt > 0 and self.iterations > 0):
            raise RopeCagingError("phase_s, dt and iterations must be positive")


def gravity_directions(up: np.ndarray, count: int) -> np.ndarray:
    """(count, 3) unit directions covering the sphere in a frame whose z is ``up``: the 6 axes,
    opposite ones in turn, then (count 14) the 8 cube diagonals."""
    z = np.asarray(up, float) / np.linalg.norm(up)
    a = np.array([1.0, 0, 0]) if abs(z[0]) < 0.9 else np.array([0, 1.0, 0])
    x = np.cross(a, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    frame = np.stack([x, y, z])
    local = [(0, 0, 1), (0, 0, -1), (1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0)]
    if count == 14:
        local += [(sx, sy, sz) for sz in (1, -1) for sx in (1, -1) for sy in (1, -1)]
    d = np.asarray(local, float) @ frame
    return d / np.linalg.norm(d, axis=1)[:, None]


@dataclass
class Trial:
    """One shaken rope: what became of it, when (physical seconds of the run) and where."""

    outcome: Outcome
    length: float  # the rope's length [plan units] (its centreline less 2π·radius)
    links: int
    sim_s: float  # physical seconds simulated
    phase: int  # the gravity direction (index) during which it escaped or went invalid; -1 held
    wall_s: float = 0.0
    detail: str = ""
    inside: int = 0  # links found inside the solid
    stretch: float = 1.0  # largest centreline length seen / the rope's own (joint drift)
    final: np.ndarray | None = field(default=None, repr=False)  # (links, 3) pivots at the end


def _resample_closed(p: np.ndarray, n: int) -> np.ndarray:
    """``n`` points at equal arc length along the closed polyline ``p``."""
    seg = np.linalg.norm(np.roll(p, -1, axis=0) - p, axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    t = np.linspace(0.0, s[-1], n, endpoint=False)
    q = np.vstack([p, p[:1]])
    return np.column_stack([np.interp(t, s, q[:, k]) for k in range(3)])


def rope_start(points: np.ndarray, inward: np.ndarray, radius: float, length: float,
               links: int) -> tuple[np.ndarray, np.ndarray]:
    """(pivots, sweep) of a rope of ``length`` (zero-thickness equivalent) around a ring: the
    ring offset outward by 1.1 radii along its normals, resampled at ``links`` points, then
    scaled about its centroid until its centreline is ``length`` + 2π·radius long (never
    shrunk: a ring whose offset is already longer keeps that length). ``sweep`` (k, links, 3)
    are the loops passed on the way, spaced so that no pivot moves more than half a radius
    between two: Scene.run checks that none crosses the solid (scaling a loop up can carry it
    across a handle, which its end state alone does not show). A zig-zag of the slack instead
    keeps the rope by the ring but concentrates its load on the kinks, which pybullet's
    triangle-mesh contacts let through the surface."""
    P = np.asarray(points, float)
    out = -np.asarray(inward, float)
    out /= np.linalg.norm(out, axis=1)[:, None]
    piv = _resample_closed(P + 1.1 * radius * out, links)
    target = length + 2.0 * np.pi * radius
    s = max(1.0, target / polyline_length(piv))
    c = piv.mean(axis=0)
    reach = float(np.linalg.norm(piv - c, axis=1).max())
    k = int(np.clip(np.ceil((s - 1.0) * reach / (0.5 * radius)), 1, 400)) + 1
    sweep = c + np.linspace(1.0, s, k)[:, None, None] * (piv - c)[None]
    return sweep[-1], sweep


def _quat_z_to(d: np.ndarray) -> np.ndarray:
    """(n, 4) quaternions [x, y, z, w] turning +z onto the unit rows of ``d``."""
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, d)
    c = d @ z
    q = np.column_stack([axis, 1.0 + c])
    flip = 1.0 + c < 1e-9  # d = -z: half a turn about x
    q[flip] = [1.0, 0.0, 0.0, 0.0]
    return q / np.linalg.norm(q, axis=1)[:, None]


class Scene:
    """A pybullet world (DIRECT, no window) holding the fixed object; ropes come and go.

    ``vertices``/``faces``: the object [plan units]; ``radius``: the rope's [plan units];
    ``inside``: a function (n, 3) plan-unit points -> (n,) bool, the solid's own inside test;
    ``crosses``: optional, (n, 3) pivots -> (n,) bool, whether the link from pivot i to i+1
    meets the solid (checked on the rope's start and the loops it was scaled through)."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, radius: float, inside,
                 up: np.ndarray, shake: Shake = Shake(), crosses=None) -> None:
        if not radius > 0:
            raise RopeCagingError(f"the rope's radius must be positive, got {radius}")
        self.pb = import_pybullet()
        self.radius, self.inside, self.shake = float(radius), inside, shake
        self.crosses = crosses
        self.scale = SIM_RADIUS / self.radius
        self.lo = vertices.min(axis=0) - 3.0 * radius
        self.hi = vertices.max(axis=0) + 3.0 * radius
        self.dirs = gravity_directions(up, shake.directions)
        self._mesh = (np.asarray(vertices, float) * self.scale, np.asarray(faces, int))
        self.cid = self.pb.connect(self.pb.DIRECT)

    def _world(self) -> None:
        """A fresh world holding only the object (every trial starts from the same state)."""
        pb, cid, sh = self.pb, self.cid, self.shake
        pb.resetSimulation(physicsClientId=cid)
        pb.setPhysicsEngineParameter(fixedTimeStep=sh.dt, numSolverIterations=sh.iterations,
                                     numSubSteps=1, deterministicOverlappingPairs=1, erp=sh.erp,
                                     physicsClientId=cid)
        v, f = self._mesh
        col = pb.createCollisionShape(pb.GEOM_MESH, vertices=v.tolist(),
                                      indices=f.reshape(-1).tolist(),
                                      flags=pb.GEOM_FORCE_CONCAVE_TRIMESH, physicsClientId=cid)
        if col < 0:
            raise RopeCagingError("pybullet could not make a collision shape of the mesh")
        self.obj = pb.createMultiBody(0.0, col, physicsClientId=cid)
        pb.changeDynamics(self.obj, -1, lateralFriction=sh.friction, restitution=0.0,
                          collisionMargin=0.02 * SIM_RADIUS, physicsClientId=cid)
        pb.setCollisionFilterGroupMask(self.obj, -1, 1, 2, physicsClientId=cid)

    def close(self) -> None:
        if self.cid is not None and self.pb.isConnected(self.cid):
            self.pb.disconnect(self.cid)
        self.cid = None

    def __enter__(self) -> "Scene":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _rope(self, piv: np.ndarray) -> list[int]:
        """The rope as a few multibodies of at most :data:`CHAIN` links: link i runs from pivot i
        to pivot i+1 (its frame at pivot i, z along the link, its mass at the pivot), each joined
        to the previous by a ball joint (reduced coordinates: a chain cannot stretch); a
        point-to-point constraint joins each chain's end to the next chain's start, closing the
        loop (pybullet 3.2.7 garbles a multibody of more than 43 links)."""
        pb, k, cid, sh = self.pb, self.scale, self.cid, self.shake
        a = piv * k
        seg = np.roll(a, -1, axis=0) - a
        ln = np.linalg.norm(seg, axis=1)
        q = _quat_z_to(seg / ln[:, None])
        n = len(piv)
        chains = np.array_split(np.arange(n), -(-n // CHAIN))
        bodies = []
        for idx in chains:
            shapes = [pb.createCollisionShape(pb.GEOM_CAPSULE, radius=SIM_RADIUS,
                                              height=float(ln[i]),
                                              collisionFramePosition=[0, 0, 0.5 * float(ln[i])],
                                              physicsClientId=cid) for i in idx]
            rel_orn = []
            for i in idx[1:]:
                inv = pb.invertTransform([0, 0, 0], q[i - 1].tolist())
                rel_orn.append(pb.multiplyTransforms(*inv, [0, 0, 0], q[i].tolist())[1])
            m = len(idx) - 1
            body = pb.createMultiBody(
                baseMass=1.0, baseCollisionShapeIndex=shapes[0], basePosition=a[idx[0]].tolist(),
                baseOrientation=q[idx[0]].tolist(), linkMasses=[1.0] * m,
                linkCollisionShapeIndices=shapes[1:], linkVisualShapeIndices=[-1] * m,
                linkPositions=[[0.0, 0.0, float(ln[i - 1])] for i in idx[1:]],
                linkOrientations=rel_orn, linkInertialFramePositions=[[0, 0, 0]] * m,
                linkInertialFrameOrientations=[[0, 0, 0, 1]] * m,
                linkParentIndices=list(range(m)), linkJointTypes=[pb.JOINT_SPHERICAL] * m,
                linkJointAxis=[[0, 0, 1]] * m, physicsClientId=cid)
            for j in range(-1, m):
                pb.changeDynamics(body, j, lateralFriction=sh.friction, restitution=0.0,
                                  linearDamping=sh.damping, angularDamping=sh.damping,
                                  jointDamping=0.0, collisionMargin=0.02 * SIM_RADIUS,
                                  physicsClientId=cid)
                pb.setCollisionFilterGroupMask(body, j, 2, 1, physicsClientId=cid)
            for j in range(m):  # free ball joints: no motor holding them
                pb.setJointMotorControlMultiDof(body, j, pb.POSITION_CONTROL,
                                                targetPosition=[0, 0, 0, 1], positionGain=0,
                                                velocityGain=0, force=[0, 0, 0],
                                                physicsClientId=cid)
            bodies.append(body)
        for c, idx in enumerate(chains):
            nxt = bodies[(c + 1) % len(bodies)]
            con = pb.createConstraint(bodies[c], len(idx) - 2, nxt, -1, pb.JOINT_POINT2POINT,
                                      [0, 0, 0], [0, 0, float(ln[idx[-1]])], [0, 0, 0],
                                      physicsClientId=cid)
            pb.changeConstraint(con, maxForce=1e6, physicsClientId=cid)
        self._chains = [len(idx) for idx in chains]
        return bodies

    def _pivots(self, bodies: list[int]) -> np.ndarray:
        """(n, 3) link start points [plan units] (each link runs from its pivot to the next)."""
        pb, cid = self.pb, self.cid
        out = []
        for body, m in zip(bodies, self._chains):
            out.append(pb.getBasePositionAndOrientation(body, physicsClientId=cid)[0])
            if m > 1:
                out += [s[4] for s in pb.getLinkStates(body, list(range(m - 1)),
                                                       physicsClientId=cid)]
        return np.asarray(out, float) / self.scale

    def run(self, points: np.ndarray, inward: np.ndarray, length: float, links: int) -> Trial:
        """Shake a rope of ``length`` [plan units] and ``links`` capsules started around the ring
        ``points`` (with its inward unit ``normals``); see the module's docstring."""
        t0 = time.perf_counter()
        pb, cid, sh = self.pb, self.cid, self.shake
        piv, sweep = rope_start(points, inward, self.radius, length, links)
        centre = polyline_length(piv)
        length = centre - 2.0 * np.pi * self.radius  # the rope's own (a long offset ring keeps its)
        self._world()
        bodies = self._rope(piv)
        steps = max(1, int(round(sh.phase_s / sh.dt)))
        check = max(1, int(round(sh.check_s / sh.dt)))
        g = G * self.scale
        sim, stretch = 0.0, 1.0

        def done(outcome: Outcome, phase: int, detail: str = "", inside: int = 0,
                 final: np.ndarray | None = None) -> Trial:
            return Trial(outcome, float(length), links, sim, phase, time.perf_counter() - t0,
                         detail, inside, stretch, final)

        def look(phase: int) -> Trial | None:
            nonlocal stretch
            now = self._pivots(bodies)
            stretch = max(stretch, polyline_length(now) / centre)
            pts = np.vstack([now, 0.5 * (now + np.roll(now, -1, axis=0))])  # on the link axes
            bad = self.inside(pts)
            if bad.any():
                return done("invalid", phase, "rope links ended up inside the solid",
                            int(bad.sum()), now)
            if ((pts < self.lo) | (pts > self.hi)).any(axis=1).all():
                return done("escaped", phase, final=now)
            return None

        if self.crosses is not None:
            for loop in sweep:
                cut = self.crosses(loop)
                if cut.any():
                    return done("invalid", -1, "the rope cannot start there: the loop scaled up "
                                "to this length crosses the solid", int(cut.sum()), loop)
        first = look(-1)
        if first is not None:
            first.detail = first.detail.replace("ended up", "start")
            return first
        for ph, d in enumerate(self.dirs):
            a = np.array([1.0, 0, 0]) if abs(d[0]) < 0.9 else np.array([0, 1.0, 0])
            e1 = np.cross(d, a)
            e1 /= np.linalg.norm(e1)
            e2 = np.cross(d, e1)
            for s in range(steps):
                w = 2.0 * np.pi * sh.wobble_hz * s * sh.dt
                gv = d + sh.wobble * (np.cos(w) * e1 + np.sin(w) * e2)
                gs = g * (1.0 + sh.pulse * np.sin(2.0 * w)) / np.linalg.norm(gv)
                pb.setGravity(*(gv * gs).tolist(), physicsClientId=cid)
                pb.stepSimulation(physicsClientId=cid)
                sim += sh.dt
                if (s + 1) % check == 0 or s == steps - 1:
                    end = look(ph)
                    if end is not None:
                        return end
        return done("held", -1, final=self._pivots(bodies))
