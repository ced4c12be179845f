"""Planner parameters: one table of specs that the core, the CLI, config/params.yaml and the ROS
node all read, so names, defaults, ranges and descriptions cannot drift apart.

Lengths are in metres (the mesh is expected in metres; see ``mesh_units``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

import yaml

from .errors import ParameterError

NODE_NAME = "rope_caging_node"
DEFAULT_NAMESPACE = "/rope_caging"
"""Where the launch file puts the node and where ``rope-caging replay`` writes its outputs."""


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: dotted name, default, allowed range / choices and a description."""

    name: str
    default: Any
    description: str
    min: float | None = None
    max: float | None = None
    choices: tuple[str, ...] | None = None
    length: int | None = None  # for list parameters: exact number of elements
    section: str = "core"

    @property
    def kind(self) -> type:
        d = self.default
        if isinstance(d, bool):
            return bool
        if isinstance(d, int):
            return int
        if isinstance(d, float):
            return float
        if isinstance(d, str):
            return str
        return list

    def validate(self, value: Any) -> Any:
        """Return the value coerced to this parameter's type, or raise ParameterError naming why."""
        kind = self.kind
        n = self.name
        if kind is bool:
            if not isinstance(value, bool):
                raise ParameterError(f"parameter '{n}' must be true or false, got {value!r}")
            return value
        if kind in (int, float):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParameterError(f"parameter '{n}' must be a number, got {value!r}")
            # finite first: int(nan) / int(inf) and float(10**400) would raise other errors
            if not math.isfinite(_as_float(value)):
                raise ParameterError(f"parameter '{n}' must be finite, got {value!r}")
            if kind is int and float(value) != int(value):
                raise ParameterError(f"parameter '{n}' must be an integer, got {value!r}")
            value = kind(value)
            self._check_range(value)
            return value
        if kind is str:
            if not isinstance(value, str):
                raise ParameterError(f"parameter '{n}' must be a string, got {value!r}")
            if self.choices is not None and value not in self.choices:
                raise ParameterError(
                    f"parameter '{n}' must be one of {', '.join(self.choices)}; got {value!r}")
            return value
        # list of numbers
        if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
            try:
                value = list(value)  # numpy arrays, ROS array.array
            except TypeError:
                raise ParameterError(f"parameter '{n}' must be a list, got {value!r}") from None
        out = []
        for v in value:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(_as_float(v)):
                raise ParameterError(f"parameter '{n}' must be a list of finite numbers, got {list(value)!r}")
            out.append(float(v))
            self._check_range(float(v))
        if self.length is not None and len(out) != self.length:
            raise ParameterError(f"parameter '{n}' must have {self.length} elements, got {len(out)}")
        return out

    def _check_range(self, v: float) -> None:
        if self.min is not None and v < self.min:
            raise ParameterError(f"parameter '{self.name}' = {v} is below its minimum {self.min}")
        if self.max is not None and v > self.max:
            raise ParameterError(f"parameter '{self.name}' = {v} is above its maximum {self.max}")


def _as_float(v: int | float) -> float:
    """``float(v)``, or inf for an int too large for a float."""
    try:
        return float(v)
    except OverflowError:
        return math.inf


SPECS: tuple[ParamSpec, ...] = (
    # --- prepare -------------------------------------------------------------------------------
    ParamSpec("mesh_units", "m", "Units of input meshes; they are scaled to metres on load.",
              choices=("m", "cm", "mm", "in")),
    ParamSpec("max_object_size", 10.0, "Largest accepted object bounding-box diagonal after unit "
              "scaling [m]; larger inputs are refused (usually a mesh in millimetres).",
              min=1e-6, max=1e6),
    ParamSpec("min_object_size", 1e-3, "Smallest accepted object bounding-box diagonal [m].",
              min=0.0, max=1e6),
    ParamSpec("component", "largest", "Which connected component to plan on when the input has "
              "several: 'largest' (by area) or 'error' (refuse).", choices=("largest", "error")),
    ParamSpec("fill_holes", False, "Try to close small open boundaries instead of refusing an "
              "open mesh."),
    ParamSpec("max_faces", 100000, "Face budget of a mesh input: a larger object is decimated "
              "(quadric error) to this many faces before planning, and the plan says so; bounds "
              "time and memory per input (0 = no limit).", min=0, max=100000000),
    # --- field -------------------------------------------------------------------------------------
    ParamSpec("up", [0.0, 0.0, 0.0], "Up direction in the input frame; the ground is the lowest "
              "region along it. [0, 0, 0] (the default): +z for meshes, the support plane's "
              "normal for clouds; a non-zero up wins over the plane's normal.", length=3),
    ParamSpec("ground_tolerance", 0.002, "Vertices within this height of the lowest point along "
              "'up' are geodesic sources (the ground) [m].", min=0.0, max=10.0),
    # --- rings ---------------------------------------------------------------------------------
    ParamSpec("num_isovalues", 50, "k: number of uniform isovalues i/(k+1)*g_max for initial rings.",
              min=1, max=1000),
    ParamSpec("max_stretch_rounds", 2000, "Upper bound on node-operator rounds per ring.",
              min=1, max=1000000),
    ParamSpec("merge_tolerance", 0.25, "Rings whose points are all within this fraction of the "
              "mean edge length of each other are merged (support counted).", min=0.0, max=10.0),
    ParamSpec("max_rings", 0, "Keep at most this many ranked rings (0 = all).", min=0, max=100000),
    ParamSpec("homology_seeds", True, "Also stretch seeds from a homology basis of the surface "
              "(short loops linked with the solid), so that every handle gets its ring whatever "
              "the up direction (a torus lying flat, a mug on its side)."),
    # --- cage (DESIGN §6; rope_caging/cage/classify.py) -------------------------------------------
    ParamSpec("cage.min_margin", 0.006, "A geometric cage (waist) is returned only when escaping "
              "needs a loop at least this much longer than the ring (escape_length - length) [m]; "
              "the default is above the bumps of the point-cloud reconstruction.", min=0.0, max=10.0),
    ParamSpec("cage.keep_all", False, "Also return the rings that do not cage (unstable, neutral, "
              "no margin, duplicates of a family) with cage kind 'none', for debugging; they get no "
              "grasps."),
    ParamSpec("cage.perturbation", 2.0, "Stability test: each ring is pushed this many mean edge "
              "lengths sideways along the surface (both sides) and re-stretched.", min=0.1, max=100.0),
    # --- cage: the rope's thickness (rope_caging/cage/thickness.py) ---------------------------------
    ParamSpec("cage.rope_radius", 0.002, "Radius of the rope the cages are certified for [m]: a ring "
              "where a ball of this radius cannot sit clear of the solid along it (a groove narrower "
              "than the rope, a hole it cannot thread), or a waist that loses its margin because the "
              "rope cannot reach its bottom, is no cage (reason rope_too_thick); 0 = a rope of no "
              "thickness.", min=0.0, max=1.0),
    # --- grasps --------------------------------------------------------------------------------
    ParamSpec("samples_per_ring", 16, "Grasp samples per ring, evenly spaced by arc length.",
              min=1, max=10000, section="grasps"),
    ParamSpec("max_grasps", 0, "Return at most this many grasps, best first (0 = all).",
              min=0, max=1000000, section="grasps"),
    ParamSpec("tau_g", 0.02, "Hand stand-off: the hand origin is tau_g outside the ring point along "
              "the inward normal [m].", min=0.0, max=10.0, section="grasps"),
    ParamSpec("tau_f", 0.01, "Tip clearance past the ring's far side: the finger tips end this far "
              "beyond the ring's largest depth along the approach [m]; keep it above "
              "gripper.finger_radius + collision_margin so the curled tips clear the ring.",
              min=0.0, max=10.0, section="grasps"),
    ParamSpec("tau_tip", 0.002, "Finger-tip inset from the ring's extent along y [m]; the fingers "
              "also run this far outside the ring, so a cap or lip must overhang the caged "
              "neck by more than this for the closed hand to hold it (loop_too_long).",
              min=0.0, max=10.0, section="grasps"),
    ParamSpec("tool_frame_rotation", [0.0, 0.0, 0.0, 1.0], "Fixed tool-frame correction applied "
              "to every published hand orientation, as a quaternion [x, y, z, w].", length=4,
              section="grasps"),
    ParamSpec("gripper.model", "soft", "Hand model: 'soft' = the seed's soft hand (two fingers "
              "a cable curls at constant curvature; gripper.soft.*), 'rigid' = two straight "
              "fingers on an opening palm that hook in (gripper.finger_length, max_opening).",
              choices=("soft", "rigid"), section="grasps"),
    ParamSpec("gripper.palm_size", [0.03, 0.09, 0.04], "Palm box size along the hand x, y, z "
              "axes [m].", length=3, min=0.0, max=10.0, section="grasps"),
    ParamSpec("gripper.palm_offset", [-0.015, 0.0, 0.0], "Palm box centre relative to the hand "
              "position, in hand axes [m].", length=3, min=-10.0, max=10.0, section="grasps"),
    ParamSpec("gripper.finger_length", 0.16, "Centre-line length of each soft finger, from its "
              "root on the palm face to the tip [m]; a bent (hook) finger needs about tau_g + "
              "(the ring's depth along the approach) + tau_f + (half the ring's width) + "
              "2*tau_tip + finger_radius (palm face at the hand position).", min=1e-4, max=10.0, section="grasps"),
    ParamSpec("gripper.finger_radius", 0.006, "Radius of each finger (capsule) [m].",
              min=1e-5, max=1.0, section="grasps"),
    ParamSpec("gripper.max_opening", 0.14, "Largest distance between the two finger roots the "
              "hand can open to [m].", min=1e-4, max=10.0, section="grasps"),
    # --- the soft hand (gripper.model: soft; see rope_caging/grasp/soft_hand.py) ---
    ParamSpec("gripper.soft.finger_length", 0.05, "Centre-line length of each soft finger, from "
              "its root to its tip [m]; a finger wraps a section of radius up to about "
              "finger_length / pi - finger_radius - cage_clearance with its tips meeting.",
              min=1e-4, max=10.0, section="grasps"),
    ParamSpec("gripper.soft.root_depth", 0.011, "Hand x of the finger roots, on a mount in front "
              "of the palm [m]; the ring's near side is tau_g out: the fingers' inner side starts "
              "tau_g - root_depth - finger_radius from it (the default: cage_clearance).",
              min=-10.0, max=10.0, section="grasps"),
    ParamSpec("gripper.soft.root_spacing", 0.0, "Distance between the two finger roots along the "
              "hand y axis [m] (0: both fingers leave one mount, in opposite directions).",
              min=0.0, max=10.0, section="grasps"),
    ParamSpec("gripper.soft.root_angle", 1.5707963267948966, "Angle of the open (straight) "
              "fingers from the approach axis towards their side [rad]: pi/2 = they stand out "
              "sideways, 0 = they point along the approach.", min=0.0, max=3.14159,
              section="grasps"),
    ParamSpec("gripper.soft.min_bend_radius", 0.012, "Smallest bending radius of a finger (its "
              "tightest constant-curvature curl, at full cable stroke) [m].", min=1e-4, max=10.0,
              section="grasps"),
    ParamSpec("gripper.soft.cable_offset", 0.004, "Distance of the cable from the finger's "
              "centre-line [m]: the stroke that bends a finger by the angle theta is "
              "cable_offset * theta.", min=1e-5, max=1.0, section="grasps"),
    ParamSpec("gripper.soft.cage_clearance", 0.002, "In the cage configuration each finger stops "
              "this far from the ring's section (in the hand plane) [m].", min=0.0, max=1.0,
              section="grasps"),
    ParamSpec("gripper.soft.max_tilt", 0.5235987755982988, "Largest tilt of the approach from "
              "the inward normal, within the ring's plane, tried at a ring whose untilted "
              "samples all fail [rad] (0: none).", min=0.0, max=1.5, section="grasps"),
    ParamSpec("collision_margin", 0.0, "Extra clearance required between gripper and object [m].",
              min=0.0, max=1.0, section="grasps"),
    ParamSpec("approach_distance", 0.1, "Pre-grasp stand-off: the open hand starts this far back "
              "along -x from the grasp pose and moves straight in; the swept open hand must be "
              "collision-free [m].", min=0.0, max=10.0, section="grasps"),
    ParamSpec("support_plane", "lowest", "Obstacle under the object: 'lowest' = the plane "
              "through the lowest point along 'up' (on the cloud path: the table plane perception "
              "found), 'none' = no support (an object held in the air).",
              choices=("lowest", "none"), section="grasps"),
    ParamSpec("table_clearance", 0.005, "Smallest height of palm, fingers and the approach above "
              "the support plane [m].", min=0.0, max=1.0, section="grasps"),
    ParamSpec("moveit.joint_names", "finger_0_joint,finger_1_joint", "Comma-separated hand joint "
              "names of the moveit_msgs/Grasp postures (the robot's SRDF end-effector joints).",
              section="grasps"),
    ParamSpec("moveit.open_positions", [0.0, 0.0], "Joint positions of the open hand "
              "(pre_grasp_posture), one per joint name.", min=-1e6, max=1e6, section="grasps"),
    ParamSpec("moveit.closed_positions", [1.0, 1.0], "Joint positions of the closed (caging) "
              "hand (grasp_posture), one per joint name.", min=-1e6, max=1e6, section="grasps"),
    ParamSpec("moveit.posture_time", 1.0, "time_from_start of the single posture trajectory "
              "point [s].", min=0.0, max=1e3, section="grasps"),
    ParamSpec("moveit.approach_min_distance", 0.05, "pre_grasp_approach.min_distance; "
              "desired_distance is approach_distance [m].", min=0.0, max=10.0, section="grasps"),
    ParamSpec("moveit.retreat_distance", 0.1, "post_grasp_retreat.desired_distance (along up) [m].",
              min=0.0, max=10.0, section="grasps"),
    ParamSpec("moveit.retreat_min_distance", 0.05, "post_grasp_retreat.min_distance [m].",
              min=0.0, max=10.0, section="grasps"),
    # --- perception (point cloud -> mesh; rope_caging.perception.cloud) ---------------------------
    ParamSpec("perception.crop_min", [-5.0, -5.0, -5.0], "Workspace box lower corner in the cloud "
              "frame; points outside the box are dropped [m].", length=3, min=-1e6, max=1e6,
              section="perception"),
    ParamSpec("perception.crop_max", [5.0, 5.0, 5.0], "Workspace box upper corner in the cloud "
              "frame [m].", length=3, min=-1e6, max=1e6, section="perception"),
    ParamSpec("perception.voxel_size", 0.002, "Voxel down-sampling edge (0 = off); also the "
              "spacing of the points that close the bottom [m].", min=0.0, max=1.0,
              section="perception"),
    ParamSpec("perception.outlier_neighbors", 20, "Statistical outlier removal: neighbours "
              "compared (0 = off).", min=0, max=1000, section="perception"),
    ParamSpec("perception.outlier_std", 2.0, "Statistical outlier removal: a point is dropped "
              "when its mean neighbour distance is this many standard deviations above the "
              "average.", min=0.01, max=100.0, section="perception"),
    ParamSpec("perception.remove_plane", True, "Find the support plane (RANSAC), remove it and "
              "take 'up' from its normal; false: the cloud holds objects only and 'up' is used.",
              section="perception"),
    ParamSpec("perception.plane_distance", 0.005, "RANSAC inlier distance for the support plane; "
              "points this close to the plane or under it are removed [m].", min=1e-5, max=1.0,
              section="perception"),
    ParamSpec("perception.plane_iterations", 1000, "RANSAC iterations for the support plane.",
              min=10, max=1000000, section="perception"),
    ParamSpec("perception.cluster_eps", 0.01, "DBSCAN neighbourhood radius that splits the "
              "points left into objects [m].", min=1e-5, max=1.0, section="perception"),
    ParamSpec("perception.cluster_min_points", 10, "DBSCAN core-point neighbour count.",
              min=1, max=100000, section="perception"),
    ParamSpec("perception.min_object_points", 200, "Clusters with fewer points are not objects.",
              min=1, max=10000000, section="perception"),
    ParamSpec("perception.normal_radius", 0.01, "Normal estimation neighbourhood radius [m].",
              min=1e-5, max=1.0, section="perception"),
    ParamSpec("perception.normal_neighbors", 30, "Normal estimation: at most this many neighbours.",
              min=3, max=1000, section="perception"),
    ParamSpec("perception.method", "auto", "Surface reconstruction: 'grid' (Poisson's "
              "indicator on a regular grid, its level following the points, marching cubes: a "
              "fifth of the octree's time, but more spurious tunnels at 3 mm noise and in single "
              "views), 'poisson' (open3d's screened Poisson on an octree), 'auto' (the grid, "
              "and 'poisson' again where the grid's surface is open or its tunnels change when "
              "its solid is thickened) or 'ball_pivoting' "
              "(only where sampling is dense and complete; the holes it leaves are closed with "
              "fans). All but ball pivoting close unseen sides.",
              choices=("auto", "grid", "poisson", "ball_pivoting"),
              section="perception"),
    ParamSpec("perception.smooth_neighbors", 20, "Smoothing: each point is moved onto the plane "
              "of this many neighbours whose normals agree (0 = off).", min=0, max=1000,
              section="perception"),
    ParamSpec("perception.resolution", 0.0, "Reconstruction cell size: the grid's cells, or "
              "for 'poisson' the octree's finest (0 = from the cloud: 1.5 x the larger of its "
              "point spacing and its noise) [m].",
              min=0.0, max=1.0, section="perception"),
    ParamSpec("perception.poisson_depth", 9, "Largest screened Poisson octree depth; the "
              "reconstruction cell is never finer than the object's extent / 2^depth.", min=5,
              max=12, section="perception"),
    ParamSpec("perception.density_quantile", 0.0, "'poisson': trim the vertices whose density is "
              "below this quantile (0 = off); the holes left are closed with fans. 0.02 shrinks "
              "the surface guessed behind a single-view scan.", min=0.0, max=0.5,
              section="perception"),
    ParamSpec("perception.bottom_band", 0.01, "Points up to this height above the support plane "
              "outline the object's footprint, which is filled to close the bottom [m].",
              min=0.0, max=1.0, section="perception"),
    ParamSpec("perception.min_handle_loop", 0.0, "Tunnels of the reconstruction whose shortest "
              "non-separating loop is shorter are noise: cut along the loop and filled (0 = from "
              "the cloud: 2 pi x the larger of 1.5 x its noise and the reconstruction cell) [m].",
              min=0.0, max=1.0, section="perception"),
    ParamSpec("perception.observed_distance", 0.0, "A surface point farther than this from every "
              "cloud point was not observed; no ring through it is certified (0 = from the "
              "cloud: the largest of 5 x spacing, 3 x (noise + spacing) and 1.5 x the cell) [m].",
              min=0.0, max=1.0, section="perception"),
    ParamSpec("perception.max_faces", 8000, "Decimate each object mesh to at most this many faces "
              "(0 = no limit).", min=0, max=10000000, section="perception"),
    ParamSpec("perception.max_points", 300000, "Point budget: after voxel down-sampling, a "
              "cloud with more points is thinned to this many (a seeded random subset), and the "
              "plan says so (0 = no limit).", min=0, max=100000000, section="perception"),
    ParamSpec("perception.seed", 0, "Random seed of the RANSAC plane fit.", min=0,
              max=2147483647, section="perception"),
    ParamSpec("perception.viewpoint", "none", "Where the sensor is when a cloud comes without "
              "one: 'origin' if clouds are in the sensor's own (optical) frame, so normals and "
              "the table's up face (0, 0, 0); 'none' orients normals along a spanning tree (thin "
              "walls may then fuse).", choices=("none", "origin"), section="perception"),
    # --- ROS node (rope_caging.ros.node; topics are remapped, not parameters) -------------------
    ParamSpec("mesh_frame_id", "world", "Frame of plain shape_msgs/Mesh input on 'mesh_plain' "
              "(it has no header); StampedMesh and PointCloud2 inputs carry their own frame.",
              section="node"),
    ParamSpec("publish_markers", True, "Publish the visualization_msgs/MarkerArray on 'markers'.",
              section="node"),
    ParamSpec("marker_object", True, "Include the planned object mesh (TRIANGLE_LIST) in the "
              "markers.", section="node"),
    ParamSpec("marker_line_width", 0.002, "Line width of ring and axis markers [m].",
              min=1e-5, max=1.0, section="node"),
    ParamSpec("marker_axis_length", 0.03, "Length of each grasp's axis markers [m].",
              min=1e-4, max=10.0, section="node"),
    ParamSpec("publish_moveit_grasps", True, "Publish every grasp as a moveit_msgs/Grasp on "
              "'moveit_grasps', in grasp order (needs moveit_msgs; without it the topic is off).",
              section="node"),
    ParamSpec("publish_service_results", True, "Also publish the results of service calls on the "
              "output topics (as for topic input).", section="node"),
    ParamSpec("planning_timeout", 0.0, "Deadline of one plan, from when planning starts (0 = "
              "none): ring stretching stops when it passes and the plan returns the rings "
              "certified so far, marked incomplete; a service request's 'timeout' overrides it "
              "[s].", min=0.0, max=1e6, section="node"),
    ParamSpec("max_input_age", 0.0, "Skip a queued topic input whose stamp is older than this "
              "when planning would start, measured on the node's clock (0 = never skip) [s].",
              min=0.0, max=1e6, section="node"),
)

SPEC_BY_NAME: dict[str, ParamSpec] = {s.name: s for s in SPECS}


@dataclass(frozen=True)
class Params(Mapping):
    """Resolved, validated planner parameters (flat dotted names)."""

    values: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        resolved = {s.name: s.default for s in SPECS}
        for k, v in dict(self.values).items():
            if k not in SPEC_BY_NAME:
                raise ParameterError(f"unknown parameter '{k}'")
            resolved[k] = SPEC_BY_NAME[k].validate(v)
        object.__setattr__(self, "values", resolved)

    def __getitem__(self, key: str) -> Any:
        return self.values[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self.values)

    def __len__(self) -> int:
        return len(self.values)

    def replace(self, **overrides: Any) -> "Params":
        """A copy with some values replaced; dotted names may be given with '__' for '.'."""
        new = dict(self.values)
        new.update({k.replace("__", "."): v for k, v in overrides.items()})
        return Params(new)

    def nested(self, section: str | None = None) -> dict[str, Any]:
        """Values as nested dicts (``gripper.palm_size`` -> ``{"gripper": {"palm_size": ...}}``)."""
        out: dict[str, Any] = {}
        for s in SPECS:
            if section is not None and s.section != section:
                continue
            node = out
            *head, last = s.name.split(".")
            for h in head:
                node = node.setdefault(h, {})
            node[last] = self.values[s.name]
        return out

    @classmethod
    def from_yaml(cls, path: str | Path, node_name: str = NODE_NAME) -> "Params":
        """Read a ROS 2 parameter file (``node: ros__parameters: {...}``) or a plain mapping.

        Keys that are not parameters of ours (e.g. ROS's own ``use_sim_time``) are ignored."""
        try:
            data = yaml.safe_load(Path(path).read_text())
        except (OSError, yaml.YAMLError) as exc:
            raise ParameterError(f"cannot read parameter file {path}: {exc}") from None
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise ParameterError(f"parameter file {path} must hold a mapping")
        if node_name in data or "/**" in data:
            data = data.get(node_name) or data.get("/**") or {}
            data = data.get("ros__parameters", {}) if isinstance(data, dict) else {}
        flat = flatten(data)
        return cls({k: v for k, v in flat.items() if k in SPEC_BY_NAME})


def as_params(params: "Params | Mapping[str, Any] | None") -> Params:
    """The one way to make Params: None -> defaults, Params -> itself, a mapping (flat dotted
    names or nested sections) -> validated Params."""
    if params is None:
        return Params()
    if isinstance(params, Params):
        return params
    return Params(flatten(params))


def flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested mapping -> dotted names."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        name = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten(v, name + "."))
        else:
            out[name] = v
    return out


UNIT_SCALE = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}


def _yaml_value(v: Any) -> str:
    return yaml.safe_dump(v, default_flow_style=True).strip().removesuffix("...").strip()


def params_yaml(node_name: str = NODE_NAME) -> str:
    """config/params.yaml text: every parameter with its default, description and range."""
    lines = ["# rope_caging parameters: a ROS 2 parameter file, also read by `rope-caging --config`.",
             "# Generated from rope_caging/model/params.py (SPECS); lengths in metres, angles in radians.",
             f"{node_name}:", "  ros__parameters:"]
    opened: list[str] = []
    for s in SPECS:
        *head, last = s.name.split(".")
        common = 0
        while common < min(len(head), len(opened)) and head[common] == opened[common]:
            common += 1
        opened = opened[:common]
        for h in head[common:]:
            lines.append("    " + "  " * len(opened) + f"{h}:")
            opened.append(h)
        indent = "    " + "  " * len(opened)
        rng = []
        if s.min is not None or s.max is not None:
            rng.append(f"range [{s.min if s.min is not None else '-inf'}, "
                       f"{s.max if s.max is not None else 'inf'}]")
        if s.choices:
            rng.append("one of " + ", ".join(s.choices))
        lines.append(f"{indent}# {s.description}" + (f" ({'; '.join(rng)})" if rng else ""))
        lines.append(f"{indent}{last}: {_yaml_value(s.default)}")
    return "\n".join(lines) + "\n"
