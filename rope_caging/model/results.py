"""Data classes for the planner's results, and their JSON form (schema ``rope_caging.plan/1``).

Coordinates are in the input frame, lengths in metres (after ``mesh_units`` scaling).

Every field holding numbers other than counts declares its unit kind in its metadata
(``field(metadata=M)``): :data:`M` lengths and positions [m], :data:`ONE` dimensionless
(directions, orientations, scores in [0, 1], indices), :data:`S` seconds, :data:`RAW` records kept
as given (the parameters, the input's description), or a mapping key -> kind for a dict whose
entries differ. :func:`scale_lengths` converts a plan to other length units from these alone.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Literal, Mapping, Union

import numpy as np

SCHEMA = "rope_caging.plan/1"

CriticalKind = Literal["split", "merge", "tail"]
CageKind = Literal["topological", "geometric", "none"]
NoCageReason = Literal["unstable", "neutral", "no_margin", "duplicate_family", "unclassified",
                       "unverified", "rope_too_thick", "unobserved", "unresolved_handle"]
RingSource = Literal["isocurve", "homology"]

UnitKind = Literal["m", "1", "s", "raw"]
M: dict[str, Any] = {"unit": "m"}
ONE: dict[str, Any] = {"unit": "1"}
S: dict[str, Any] = {"unit": "s"}
RAW: dict[str, Any] = {"unit": "raw"}
Unit = Union[UnitKind, Mapping[str, UnitKind]]


@dataclass
class MeshInfo:
    """Facts about the prepared mesh (and what preparing it changed)."""

    vertices: int
    faces: int
    components: int  # connected components of the input, before one object was kept
    genus: int
    watertight: bool
    bbox_diagonal: float = field(metadata=M)
    repairs: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"vertices": self.vertices, "faces": self.faces, "components": self.components,
                "genus": self.genus, "watertight": self.watertight,
                "bbox_diagonal": self.bbox_diagonal, "repairs": dict(self.repairs)}


@dataclass
class Field:
    """Approximate geodesic distance from the ground, one value per vertex [m]."""

    values: np.ndarray = field(metadata=M)  # (V,) float64
    sources: np.ndarray = field(metadata=ONE)  # (S,) vertex indices on the ground
    ground_regions: int  # connected components of the ground region G
    ground_euler: int  # chi(G) = V - E + F of the subcomplex spanned by the sources
    order: np.ndarray = field(metadata=ONE)  # (V,) rank of each vertex in the order (value, index)

    @property
    def g_max(self) -> float:
        return float(self.values.max())


@dataclass
class CriticalPoint:
    vertex: int
    value: float = field(metadata=M)
    kind: CriticalKind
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

    kind: CageKind
    length: float = field(metadata=M)
    escape_length: float | None = field(default=None, metadata=M)
    margin: float | None = field(default=None, metadata=M)  # escape_length - length [m]
    # how and past which side (directions, angles in degrees, counts)
    escape_route: dict[str, Any] = field(default_factory=dict, metadata=ONE)
    stable: bool = True
    linking: list[int] = field(default_factory=list)  # with the solid's H1 basis
    # [m] extent of the neutral family this ring represents
    family_extent: float = field(default=0.0, metadata=M)
    reason: NoCageReason | None = None
    # [m] smallest width of the sections an escape must pass (min over the same routes): a rigid
    # hole narrower than this (the closed hand) holds the object; None when not computed
    escape_width: float | None = field(default=None, metadata=M)
    # index of the ring's family within its plan (cage.classify; not in the JSON): the grasp
    # stage tries the other members of a topological family when the reported one fails
    family: int | None = None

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
    points: np.ndarray = field(metadata=M)  # (n, 3)
    normals: np.ndarray = field(metadata=ONE)  # (n, 3) inward unit normals
    edge_a: np.ndarray = field(metadata=ONE)  # (n,) int
    edge_b: np.ndarray = field(metadata=ONE)  # (n,) int, -1 for a vertex point
    edge_t: np.ndarray = field(metadata=ONE)  # (n,) float
    length: float = field(metadata=M)
    initial_length: float = field(metadata=M)
    support: int = 1
    # ranking score in [0, 1]: rank.cage_score (1 topological, 1 - length/escape)
    score: float = field(default=0.0, metadata=ONE)
    separating: bool = False
    isovalue: float = field(default=0.0, metadata=M)  # the field's value it was drawn at [m]
    # (m, 3) the isocurve it was stretched from
    initial_points: np.ndarray | None = field(default=None, metadata=M)
    cage: Cage | None = None  # filled by the cage stage
    # [m] how far stretching moved it from its isocurve (the paper's score)
    moved: float = field(default=0.0, metadata=M)
    source: RingSource = "isocurve"  # the seed it was first stretched from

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
    score: float = field(metadata=M)  # the grasp's smallest margin [m]
    position: np.ndarray = field(metadata=M)  # (3,) hand origin p_g
    # (3, 3) columns x (approach, inward normal), y (ring tangent), z = x * y
    rotation: np.ndarray = field(metadata=ONE)
    # (4,) quaternion [x, y, z, w] of rotation @ tool correction
    orientation: np.ndarray = field(metadata=ONE)
    fingertips: np.ndarray = field(metadata=M)  # (2, 3)
    sample: np.ndarray = field(metadata=M)  # (3,) the ring point p_r
    width: float = field(default=0.0, metadata=M)  # ring extent along y [m]
    # see rope_caging.grasp.grasps [m]
    margins: dict[str, Any] = field(default_factory=dict, metadata=M)
    # (3,) hand origin before the approach
    pre_grasp_position: np.ndarray | None = field(default=None, metadata=M)
    approach: np.ndarray | None = field(default=None, metadata=ONE)  # (3,) unit approach (= x)
    approach_distance: float = field(default=0.0, metadata=M)  # [m] pre-grasp to grasp pose
    # (3,) unit retreat direction after grasping (up)
    retreat: np.ndarray | None = field(default=None, metadata=ONE)
    # [m] between the finger tips of the open hand (= root spacing)
    open_width: float = field(default=0.0, metadata=M)
    # [m] between the finger tips in the cage configuration
    closing_width: float = field(default=0.0, metadata=M)
    # [m] cable stroke per finger (soft hand): {"open": [s0, s1], "cage": [...], "grasp": [...]};
    # the motor's own length: metres whatever the input's units (not scaled)
    stroke: dict[str, list[float]] | None = field(default=None, metadata=RAW)
    model: str = "rigid"  # the hand model that planned it: "soft" | "rigid"
    # [rad] approach turned from the inward normal, within the ring's plane
    tilt: float = field(default=0.0, metadata=ONE)
    family_member: int = 0  # 0: on the reported ring (or a section of its handle, when section_offset is set); k: on the k-th other member of its family
    # [m] the hand closes round a planar section of the handle's tube this far along the tube
    # from the reported ring (cage.slide; None: round the ring or a family member itself)
    section_offset: float | None = field(default=None, metadata=M)
    # the linking numbers with the solid's H1 basis of the loop the hand closes round, where
    # the grasp stage checked them itself (a section); None: the ring's own (``cage.linking``)
    ring_linking: list[int] | None = None
    # (m, 3) the ring whose section the hand encloses
    ring_points: np.ndarray | None = field(default=None, metadata=M)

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
        out["stroke"] = None if self.stroke is None else {k: [float(x) for x in v]
                                                          for k, v in self.stroke.items()}
        out["model"] = self.model
        out["tilt_deg"] = float(np.degrees(self.tilt))
        out["family_member"] = int(self.family_member)
        out["section_offset"] = None if self.section_offset is None else float(self.section_offset)
        out["linking"] = None if self.ring_linking is None else [int(v) for v in self.ring_linking]
        out["margins"] = dict(self.margins)
        return out


@dataclass
class Plan:
    """Everything one planning call produced."""

    mesh: MeshInfo
    up: np.ndarray = dataclasses.field(metadata=ONE)
    params: dict[str, Any] = dataclasses.field(metadata=RAW)  # as used (lengths in metres)
    field: Field
    critical_points: list[CriticalPoint]
    initial_rings: int
    rings: list[Ring]
    timing_s: dict[str, float] = dataclasses.field(metadata=S)
    # prepared mesh the rings refer to
    vertices: np.ndarray = dataclasses.field(metadata=M)
    faces: np.ndarray = dataclasses.field(metadata=ONE)
    grasps: list[Grasp] = field(default_factory=list)
    rejected_grasps: int = 0
    rejections: dict[str, int] = field(default_factory=dict)
    input: dict[str, Any] = dataclasses.field(default_factory=dict, metadata=RAW)
    messages: list[str] = field(default_factory=list)
    stats: dict[str, int] = field(default_factory=dict)  # what became of the initial rings
    complete: bool = True  # False: a deadline stopped planning early (messages say where)
    cage_stats: dict[str, int] = field(default_factory=dict)  # the cage stage's counts
    # support plane the grasps avoid (grasps.Support.to_dict)
    support: dict[str, Any] | None = dataclasses.field(
        default=None, metadata={"unit": {"normal": "1", "height": "m", "source": "raw"}})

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


def scale_lengths(result: Any, k: float) -> Any:
    """Multiply every length of ``result`` (a :class:`Plan` or another result above, with the
    results nested in it) by ``k`` in place, e.g. metres -> input units; the fields to scale are
    the ones whose metadata says ``"m"``, nothing else changes. Returns ``result``."""
    if k != 1.0:
        _scale(result, float(k))
    return result


def _scale(obj: Any, k: float) -> None:
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if "unit" in f.metadata:
            setattr(obj, f.name, _scaled(v, f.metadata["unit"], k))
        elif dataclasses.is_dataclass(v):
            _scale(v, k)
        elif isinstance(v, list):
            for x in v:
                if dataclasses.is_dataclass(x):
                    _scale(x, k)


def _scaled(v: Any, unit: Unit, k: float) -> Any:
    if v is None:
        return None
    if isinstance(unit, Mapping):  # a dict whose entries have kinds of their own
        return {key: _scaled(x, unit.get(key, "raw"), k) for key, x in v.items()}
    if unit != "m":
        return v
    if isinstance(v, dict):  # every number in it is a length
        return {key: x * k if isinstance(x, float) else x for key, x in v.items()}
    if isinstance(v, (np.ndarray, list, tuple)):
        return np.asarray(v, dtype=np.float64) * k
    return v * k
