"""Our ROS interfaces off ROS: a rosbags Jazzy typestore with ``msg_defs/`` registered.

The ``.msg``/``.srv`` files colcon builds into ``rope_caging_interfaces`` are the one source of
truth; this module reads the same files, from the source tree or from an installed
``share/rope_caging_interfaces`` (``AMENT_PREFIX_PATH``), and registers them with
``rosbags.typesys.get_types_from_msg``.

A service ``pkg/srv/Name`` is registered as its two ROS 2 message parts
``pkg/srv/Name_Request`` and ``pkg/srv/Name_Response`` (the names rclpy and rosbag2 use), plus
``pkg/srv/Name_Event`` (the service-introspection message ``ros2 bag record --services`` stores).
"""
from __future__ import annotations

import os
import sys
from functools import lru_cache
from pathlib import Path
from typing import Any, Iterable

PACKAGE = "rope_caging_interfaces"
ENV_DIR = "ROPE_CAGING_INTERFACES_DIR"
"""Environment variable naming a directory with ``msg/`` and ``srv/`` to use instead."""

MESSAGES = ("Ring", "Grasp", "CagingPlan", "StampedMesh")
SERVICES = ("PlanGrasps",)

RING = f"{PACKAGE}/msg/Ring"
GRASP = f"{PACKAGE}/msg/Grasp"
CAGING_PLAN = f"{PACKAGE}/msg/CagingPlan"
STAMPED_MESH = f"{PACKAGE}/msg/StampedMesh"
PLAN_GRASPS_REQUEST = f"{PACKAGE}/srv/PlanGrasps_Request"
PLAN_GRASPS_RESPONSE = f"{PACKAGE}/srv/PlanGrasps_Response"
PLAN_GRASPS_EVENT = f"{PACKAGE}/srv/PlanGrasps_Event"


def _is_defs_dir(path: Path) -> bool:
    return (path / "msg" / "Ring.msg").is_file() and (path / "srv" / "PlanGrasps.srv").is_file()


def candidate_dirs() -> list[Path]:
    """Directories that may hold our ``msg/`` and ``srv/``, in the order they are tried:
    ``$ROPE_CAGING_INTERFACES_DIR``, the source tree's ``msg_defs/``, then
    ``share/rope_caging_interfaces`` under every ``AMENT_PREFIX_PATH`` entry and ``sys.prefix``."""
    out: list[Path] = []
    if os.environ.get(ENV_DIR):
        out.append(Path(os.environ[ENV_DIR]))
    out.append(Path(__file__).resolve().parents[2] / "msg_defs")
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    for prefix in prefixes:
        out.append(Path(prefix) / "share" / PACKAGE)
        out.append(Path(prefix) / "share" / "rope_caging" / "msg_defs")
    return out


def find_definitions(extra: Iterable[str | Path] = ()) -> Path:
    """The first directory (``extra`` first) holding our interface definitions."""
    tried = [Path(p) for p in extra] + candidate_dirs()
    for d in tried:
        if _is_defs_dir(d):
            return d
    raise FileNotFoundError(
        f"cannot find the {PACKAGE} .msg/.srv files; looked in: "
        + ", ".join(str(d) for d in tried)
        + f". Set {ENV_DIR} or source a workspace where {PACKAGE} is installed.")


def split_srv(text: str) -> tuple[str, str]:
    """Request and response parts of a ``.srv`` file (split at the ``---`` line)."""
    lines = text.splitlines()
    seps = [i for i, line in enumerate(lines) if line.strip() == "---"]
    if len(seps) != 1:
        raise ValueError(f"a .srv file needs exactly one '---' line, found {len(seps)}")
    i = seps[0]
    return "\n".join(lines[:i]) + "\n", "\n".join(lines[i + 1:]) + "\n"


def _event_text(service: str) -> str:
    return ("service_msgs/ServiceEventInfo info\n"
            f"{PACKAGE}/msg/{service}_Request[<=1] request\n"
            f"{PACKAGE}/msg/{service}_Response[<=1] response\n")


def _rename(typs: dict, old: str, new: str) -> dict:
    """Rename a type in a rosbags Typesdict, including references to it."""
    def fix(node: Any) -> Any:
        if isinstance(node, tuple):
            return tuple(fix(x) for x in node)
        if isinstance(node, list):
            return [fix(x) for x in node]
        return new if node == old else node
    return {(new if k == old else k): fix(v) for k, v in typs.items()}


def interface_types(defs_dir: str | Path | None = None) -> dict:
    """Our types as a rosbags ``Typesdict`` (name -> parse tree), ready for ``register``."""
    from rosbags.typesys import get_types_from_msg

    d = Path(defs_dir) if defs_dir is not None else find_definitions()
    typs: dict = {}
    for name in MESSAGES:
        text = (d / "msg" / f"{name}.msg").read_text()
        typs.update(get_types_from_msg(text, f"{PACKAGE}/msg/{name}"))
    for name in SERVICES:
        request, response = split_srv((d / "srv" / f"{name}.srv").read_text())
        # rosbags' .msg parser puts every type under .../msg/; parse the parts there (so bare
        # type names resolve to our messages) and move them to the ROS 2 names .../srv/Name_*.
        parts = {
            f"{name}_Request": request,
            f"{name}_Response": response,
            f"{name}_Event": _event_text(name),
        }
        for part, text in parts.items():
            typs.update(get_types_from_msg(text, f"{PACKAGE}/msg/{part}"))
        for part in parts:
            typs = _rename(typs, f"{PACKAGE}/msg/{part}", f"{PACKAGE}/srv/{part}")
    return typs


# moveit_msgs definitions for the optional ``moveit_grasps`` output, field for field as in
# moveit/moveit_msgs (ROS 2 branch: msg/Grasp.msg, msg/GripperTranslation.msg; comments dropped).
# They are complete (not only the fields we fill), so that the CDR bytes and type hashes match
# the real moveit_msgs and a bag written here plays into MoveIt unchanged. rope_caging_interfaces
# does not depend on moveit_msgs; only this off-ROS typestore and the node (when moveit_msgs is
# installed) use them.
MOVEIT_DEFINITIONS = {
    "moveit_msgs/msg/GripperTranslation": (
        "geometry_msgs/Vector3Stamped direction\n"
        "float32 desired_distance\n"
        "float32 min_distance\n"),
    "moveit_msgs/msg/Grasp": (
        "string id\n"
        "trajectory_msgs/JointTrajectory pre_grasp_posture\n"
        "trajectory_msgs/JointTrajectory grasp_posture\n"
        "geometry_msgs/PoseStamped grasp_pose\n"
        "float64 grasp_quality\n"
        "GripperTranslation pre_grasp_approach\n"
        "GripperTranslation post_grasp_retreat\n"
        "GripperTranslation post_place_retreat\n"
        "float32 max_contact_force\n"
        "string[] allowed_touch_objects\n"),
}


def moveit_types() -> dict:
    """The moveit_msgs types above as a rosbags ``Typesdict``."""
    from rosbags.typesys import get_types_from_msg

    typs: dict = {}
    for name, text in MOVEIT_DEFINITIONS.items():
        typs.update(get_types_from_msg(text, name))
    return typs


def register(typestore: Any, defs_dir: str | Path | None = None) -> Any:
    """Register our interfaces (and the moveit_msgs types the store lacks) in a rosbags
    typestore; returns it."""
    typestore.register(interface_types(defs_dir))
    missing = {k: v for k, v in moveit_types().items() if k not in typestore.types}
    if missing:
        typestore.register(missing)
    return typestore


@lru_cache(maxsize=4)
def _cached(defs_dir: str | None) -> Any:
    from rosbags.typesys import Stores, get_typestore

    return register(get_typestore(Stores.ROS2_JAZZY), defs_dir)


def get_typestore(defs_dir: str | Path | None = None, *, fresh: bool = False) -> Any:
    """A rosbags typestore for ROS 2 Jazzy with our messages and service parts registered.

    The store is cached per definitions directory; pass ``fresh=True`` for a private copy that
    may be modified."""
    key = str(Path(defs_dir).resolve()) if defs_dir is not None else None
    if fresh:
        from rosbags.typesys import Stores, get_typestore as _get

        return register(_get(Stores.ROS2_JAZZY), key)
    return _cached(key)


def message_types(defs_dir: str | Path | None = None) -> Any:
    """``typestore.types``: the type name -> message class mapping used by the conversions."""
    return get_typestore(defs_dir).types
