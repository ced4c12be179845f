#!/usr/bin/env python3
"""Ask rope_caging_node for caging grasps on one object and print the best grasp the way a
gripper controller consumes it: a hand pose and two finger-tip targets, in the object's frame.

    ros2 launch rope_caging rope_caging.launch.py          # in another terminal
    python3 examples/plan_client.py --shape mug             # a generated shape
    python3 examples/plan_client.py model.obj --units mm --frame table --max-grasps 5
    python3 examples/plan_client.py --shape torus --offline # no ROS: same code path, in-process

The mesh is sent in the frame given by --frame, standing on its lowest point along --up.
"""
from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import numpy as np

from rope_caging.model.params import UNIT_SCALE
from rope_caging.ros import conversions as conv


def load_object(args: argparse.Namespace) -> tuple[np.ndarray, np.ndarray]:
    """(vertices [m], faces) of a mesh file (trimesh) or of a generated shape."""
    if args.mesh:
        try:
            from rope_caging.mesh.prepare import load_mesh  # trimesh, welds seams, skips textures
            vertices, faces = load_mesh(args.mesh)
        except ImportError:
            import trimesh

            mesh = trimesh.load(args.mesh, force="mesh")
            vertices, faces = mesh.vertices, mesh.faces
        return np.asarray(vertices, dtype=float) * UNIT_SCALE[args.units], np.asarray(faces)
    from rope_caging.objects.shapes import SHAPES

    mesh = SHAPES[args.shape]()
    return np.asarray(mesh.vertices, dtype=float), np.asarray(mesh.faces)


def _xyz(p: Any) -> list[float]:
    return [float(p.x), float(p.y), float(p.z)]


def best_grasp(response: Any) -> dict[str, Any] | None:
    """The first (best) grasp of a PlanGrasps response as plain numbers, or None."""
    if not response.success or not response.plan.grasps:
        return None
    g = response.plan.grasps[0]
    q = g.hand_pose.orientation
    quat = [float(q.x), float(q.y), float(q.z), float(q.w)]
    R = conv.matrix_from_quaternion(quat)
    return {
        "frame_id": response.hand_poses.header.frame_id,
        "hand_position": _xyz(g.hand_pose.position),
        "hand_orientation_xyzw": quat,
        "approach_x": R[:, 0].tolist(), "closing_y": R[:, 1].tolist(), "z": R[:, 2].tolist(),
        "finger_tip_0": _xyz(g.finger_tips[0]), "finger_tip_1": _xyz(g.finger_tips[1]),
        "finger_gap": float(np.linalg.norm(np.subtract(_xyz(g.finger_tips[0]),
                                                       _xyz(g.finger_tips[1])))),
        "ring_id": int(g.ring_id), "score": float(g.score),
        "grasps": len(response.plan.grasps), "rejected": int(response.plan.rejected_grasps),
        "rejections": {str(k): int(v) for k, v in zip(response.plan.rejection_reasons,
                                                      response.plan.rejection_counts)},
        "complete": bool(response.plan.complete),
    }


def format_grasp(b: dict[str, Any]) -> str:
    f = lambda v: "[" + ", ".join(f"{x:+.4f}" for x in v) + "]"  # noqa: E731
    why = ", ".join(f"{k} {v}" for k, v in sorted(b["rejections"].items(), key=lambda kv: -kv[1]))
    return "\n".join([
        f"best of {b['grasps']} grasps ({b['rejected']} candidates rejected"
        f"{': ' + why if why else ''}), ring {b['ring_id']}, score {b['score']:.4f}, "
        f"frame '{b['frame_id']}'" + ("" if b["complete"] else
                                      " (INCOMPLETE: the deadline stopped planning early)"),
        f"  hand position      {f(b['hand_position'])} m",
        f"  hand orientation   {f(b['hand_orientation_xyzw'])} (x, y, z, w)",
        f"    approach (x)     {f(b['approach_x'])}",
        f"    closing  (y)     {f(b['closing_y'])}",
        f"  finger tip 0       {f(b['finger_tip_0'])} m",
        f"  finger tip 1       {f(b['finger_tip_1'])} m",
        f"  finger gap         {b['finger_gap']:.4f} m",
    ])


def call_service(request: Any, service: str, timeout: float) -> Any:
    import rclpy
    from rope_caging_interfaces.srv import PlanGrasps

    rclpy.init()
    node = rclpy.create_node("rope_caging_plan_client")
    try:
        client = node.create_client(PlanGrasps, service)
        if not client.wait_for_service(timeout_sec=timeout):
            raise SystemExit(f"service {service} not available after {timeout} s "
                             "(is rope_caging_node running?)")
        future = client.call_async(request)
        rclpy.spin_until_future_complete(node, future, timeout_sec=timeout)
        if not future.done():
            raise SystemExit(f"no answer from {service} within {timeout} s")
        return future.result()
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def plan_offline(request: Any) -> Any:
    """Answer the request in-process with the node's own logic (rosbags message types)."""
    import logging

    from rope_caging.model.params import Params
    from rope_caging.ros.interfaces import message_types
    from rope_caging.service.planning import PlannerCore

    logging.basicConfig(level=logging.INFO, format="%(message)s")
    core = PlannerCore(message_types(), Params, lambda msgs: None, logging.getLogger("offline"))
    return core.handle_request(request)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    src = ap.add_mutually_exclusive_group()
    src.add_argument("mesh", nargs="?", help="mesh file (OBJ, STL, PLY, ...)")
    src.add_argument("--shape", default="torus", help="generated shape if no file: "
                     "bottle, mug, torus, genus2, genus3, chair, sphere, ellipsoid")
    ap.add_argument("--units", default="m", choices=sorted(UNIT_SCALE), help="mesh file units")
    ap.add_argument("--frame", default="world", help="frame id of the mesh")
    ap.add_argument("--up", type=float, nargs=3, default=None, metavar=("X", "Y", "Z"),
                    help="up direction (default: the node's 'up' parameter)")
    ap.add_argument("--max-grasps", type=int, default=0, help="0 = the node's parameter")
    ap.add_argument("--service", default="/rope_caging/plan_grasps",
                    help="service name (the launch file's default namespace is rope_caging)")
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds to wait for an answer")
    ap.add_argument("--deadline", type=float, default=0.0, help="the request's planning "
                    "timeout [s]: the node answers by then with what it has (0 = the node's "
                    "planning_timeout)")
    ap.add_argument("--offline", action="store_true", help="plan in-process, no ROS needed")
    ap.add_argument("--json", action="store_true", help="print the best grasp as JSON")
    args = ap.parse_args(argv)

    vertices, faces = load_object(args)
    if args.offline:
        from rope_caging.ros.interfaces import message_types
        types: Any = message_types()
    else:
        types = conv.RclpyTypes()
    header = conv.make_header(types, args.frame)
    request = conv.plan_grasps_request(types, header, vertices=vertices, faces=faces,
                                       up=args.up, max_grasps=args.max_grasps,
                                       timeout=args.deadline)
    response = plan_offline(request) if args.offline else call_service(
        request, args.service, args.timeout)
    if not response.success:
        print(f"planning failed: {response.message}", file=sys.stderr)
        return 1
    best = best_grasp(response)
    if best is None:
        print(f"no collision-free grasp: {response.message}", file=sys.stderr)
        return 1
    print(json.dumps(best, indent=2) if args.json else format_grasp(best))
    return 0


if __name__ == "__main__":
    sys.exit(main())
