"""Data classes for the planner's results, and their JSON form (schema ``rope_caging.plan/1``).

Coordinates are in the input frame, lengths in metres (after ``mesh_units`` scaling).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

SCHEMA = "rope_caging.plan/1"


@dataclass
class MeshInfo:
    """Facts about the prepared mesh (and what preparing it changed)."""

    vertices: int
    faces: int
    components: int  # connected components of the input, before one object was kept
    genus: int
    watertight: bool
    bbox_diagonal: float
    repairs: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"vertices": self.vertices, "faces": self.faces, "components": self.components,
                "genus": self.genus, "watertight": self.watertight,
                "bbox_diagonal": self.bbox_diagonal, "repairs": dict(self.repairs)}


@dataclass
class Field:
    """Approximate geodesic distance from the ground, one value per vertex [m]."""

    values: np.ndarray  # (V,) float64
    sources: np.ndarray  # (S,) vertex indices on the ground
    ground_regions: int  # connected components of the ground region G
    ground_euler: int  # chi(G) = V - E + F of the subcomplex spanned by the sources
    order: np.ndarray  # (V,) rank of each vertex in the total order (value, index)

    @property
    def g_max(self) -> float:
        return float(self.values.max())


@dataclass
class CriticalPoint:
    vertex: int
    value: float
    kind: str  # "split" | "merge" | "tail"
    multiplicity: int = 1

    def to_dict(self) -> dict[str, Any]:
        return {"vertex": int(self.vertex), "value": float(self.value), "kind": self.kind,
                "multiplicity": int(self.multiplicity)}


@dataclass
class Cage:
    """What a ring certifies (DESIGN §6): how it cages the object and by how much.

    ``kind`` is "topological" (linked with the solid: no rope length lets it off), "geometric"
    (a waist: escaping needs a loop longer than ``escape_length``) or "none" (returned only with
    ``cage.keep_all``; ``reason`` says why: unstable, neutral, no_margin, duplicate_family).
    Lengths in metres; ``escape_length`` and ``margin`` are None for a topological cage."""

    kind: str
    length: float
    escape_length: float | None = None
    margin: float | None = None  # escape_length - length [m]
    escape_route: dict[str, Any] = field(default_factory=dict)  # how and past which side
    stable: bool = True
    linking: list[int] = field(default_factory=list)  # with the solid's H1 basis
    family_extent: float = 0.0  # [m] extent of the neutral family this ring represents
    reason: str | None = None
    # [m] smallest width of the sections an escape must pass (min over the same routes): a rigid
    # hole narrower than this (the closed hand) holds the object; None when not computed
    escape_width: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "length": self.length, "escape_length": self.escape_length,
                "margin": self.margin, "escape_route": dict(self.escape_route),
                "stable": self.stable, "linking": [int(x) for x in self.linking],
                "family_extent": self.family_extent, "reason": self.reason,
                "escape_width": self.escape_width}


@dataclass
class Ring:
    """A closed rope on the surface: points on edges or at vertices, consecutive ones sharing a face.

    ``edge_a``/``edge_b``/``edge_t`` locate point i at (1-t)*V[a] + t*V[b]; a point at a vertex has
    ``edge_b == -1`` and ``edge_t == 0``. The first point is not repeated at the end."""

    id: int
    points: np.ndarray  # (n, 3)
    normals: np.ndarray  # (n, 3) inward unit normals
    edge_a: np.ndarray  # (n,) int
    edge_b: np.ndarray  # (n,) int, -1 for a vertex point
    edge_t: np.ndarray  # (n,) float
    length: float
    initial_length: float
    support: int = 1
    score: float = 0.0  # ranking score in [0, 1]: rank.cage_score (1 topological, 1 - length/escape)
    separating: bool = False
    isovalue: float = 0.0
    initial_points: np.ndarray | None = None  # (m, 3) the isocurve it was stretched from
    cage: Cage | None = None  # filled by the cage stage
    moved: float = 0.0  # [m] how far stretching moved it from its isocurve (the paper's score)
    source: str = "isocurve"  # the seed it was first stretched from: "isocurve" | "homology"

    def where(self) -> list[dict[str, Any]]:
        out: list[dict[str, Any]] = []
        for a, b, t in zip(self.edge_a.tolist(), self.edge_b.tolist(), self.edge_t.tolist()):
            out.append({"vertex": a} if b < 0 else {"edge": [a, b], "t": t})
        return out

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "length": self.length, "initial_length": self.initial_length,
                "support": self.support, "score": self.score, "moved": self.moved,
                "separating": self.separating, "source": self.source,
                "cage": self.cage.to_dict() if self.cage is not None else None,
                "points": self.points.tolist(), "normals": self.normals.tolist(),
                "where": self.where()}


@dataclass
class Grasp:
    """A hand configuration caging one ring: frame columns (x, y, z), position and finger tips."""

    ring_id: int
    score: float
    position: np.ndarray  # (3,) hand origin p_g
    rotation: np.ndarray  # (3, 3) columns x (approach, inward normal), y (ring tangent), z = x * y
    orientation: np.ndarray  # (4,) quaternion [x, y, z, w] of rotation @ tool correction
    fingertips: np.ndarray  # (2, 3)
    sample: np.ndarray  # (3,) the ring point p_r
    width: float = 0.0  # ring extent along y [m]
    margins: dict[str, Any] = field(default_factory=dict)  # see rope_caging.grasp.grasps [m]
    pre_grasp_position: np.ndarray | None = None  # (3,) hand origin before the approach
    approach: np.ndarray | None = None  # (3,) unit approach direction (= x)
    approach_distance: float = 0.0  # [m] from the pre-grasp to the grasp pose
    retreat: np.ndarray | None = None  # (3,) unit retreat direction after grasping (up)
    open_width: float = 0.0  # [m] between the finger tips of the open hand (= root spacing)
    closing_width: float = 0.0  # [m] between the finger tips in the cage configuration

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "ring_id": self.ring_id, "score": self.score, "position": self.position.tolist(),
            "orientation": self.orientation.tolist(), "fingertips": self.fingertips.tolist()}
        if self.pre_grasp_position is not None:
            out["pre_grasp"] = {"position": np.asarray(self.pre_grasp_position).tolist(),
                                "orientation": self.orientation.tolist()}
        if self.approach is not None:
            out["approach"] = {"direction": np.asarray(self.approach).tolist(),
                               "distance": self.approach_distance}
        if self.retreat is not None:
            out["retreat"] = {"direction": np.asarray(self.retreat).tolist()}
        out["open_width"] = self.open_width
        out["closing_width"] = self.closing_width
        out["margins"] = dict(self.margins)
        return out


@dataclass
class Plan:
    """Everything one planning call produced."""

    mesh: MeshInfo
    up: np.ndarray
    params: dict[str, Any]
    field: Field
    critical_points: list[CriticalPoint]
    initial_rings: int
    rings: list[Ring]
    timing_s: dict[str, float]
    vertices: np.ndarray  # prepared mesh the rings refer to
    faces: np.ndarray
    grasps: list[Grasp] = field(default_factory=list)
    rejected_grasps: int = 0
    rejections: dict[str, int] = field(default_factory=dict)
    input: dict[str, Any] = field(default_factory=dict)
    messages: list[str] = field(default_factory=list)
    stats: dict[str, int] = field(default_factory=dict)  # what became of the initial rings
    complete: bool = True  # False: a deadline stopped planning early (messages say where)
    cage_stats: dict[str, int] = field(default_factory=dict)  # the cage stage's counts
    support: dict[str, Any] | None = None  # support plane the grasps avoid (grasps.Support)

    def critical_counts(self) -> dict[str, int]:
        counts = {"split": 0, "merge": 0, "tail": 0}
        for c in self.critical_points:
            counts[c.kind] += c.multiplicity
        return counts

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "schema": SCHEMA,
            "mesh": self.mesh.to_dict(),
            "up": [float(x) for x in self.up],
            "params": self.params,
            "field": {"g_max": self.field.g_max, "sources": int(len(self.field.sources)),
                      "ground_regions": self.field.ground_regions,
                      "ground_euler": self.field.ground_euler},
            "critical_points": [c.to_dict() for c in self.critical_points],
            "initial_rings": self.initial_rings,
            "rings": [r.to_dict() for r in self.rings],
            "grasps": [g.to_dict() for g in self.grasps],
            "rejected_grasps": self.rejected_grasps,
            "rejections": dict(self.rejections),
            "complete": bool(self.complete),
            "timing_s": dict(self.timing_s),
        }
        if self.stats:
            out["stretch"] = dict(self.stats)
        if self.cage_stats:
            out["cage"] = dict(self.cage_stats)
        if self.grasps or self.support is not None:
            out["support_plane"] = self.support
        if self.input:
            out["input"] = self.input
        if self.messages:
            out["messages"] = list(self.messages)
        return out
