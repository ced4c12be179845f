"""Hand-built Plans and cloud/message helpers shared by the ROS-layer tests (no tests here)."""
from __future__ import annotations

import numpy as np

from rope_caging.model.results import Cage, Field, Grasp, MeshInfo, Plan, Ring


def quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """Independent of the code under test: via scipy."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_quat()  # [x, y, z, w]


def circle_ring(ring_id: int = 0, radius: float = 0.03, height: float = 0.1, n: int = 24,
                separating: bool = True) -> Ring:
    """A ring around a vertical cylinder: a circle in a horizontal plane, normals to the axis."""
    a = np.arange(n) * 2 * np.pi / n
    pts = np.column_stack([radius * np.cos(a), radius * np.sin(a), np.full(n, height)])
    normals = -pts.copy()
    normals[:, 2] = 0.0
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return Ring(id=ring_id, points=pts, normals=normals, edge_a=np.arange(n),
                edge_b=np.full(n, -1), edge_t=np.zeros(n), length=2 * np.pi * radius,
                initial_length=2 * np.pi * radius * 1.5, support=3, score=0.7 - 0.1 * ring_id,
                separating=separating)


def grasp_on(ring: Ring, i: int, tau_g: float = 0.06, tau_f: float = 0.03,
             scale_quat: float = 1.0) -> Grasp:
    """A grasp at ring point i following DESIGN §2 (quaternion optionally not unit length)."""
    p = ring.points[i]
    x = ring.normals[i]
    t = ring.points[(i + 1) % len(ring.points)] - ring.points[i - 1]
    y = t - np.dot(t, x) * x
    y /= np.linalg.norm(y)
    z = np.cross(x, y)
    R = np.column_stack([x, y, z])
    proj = (ring.points - p) @ y
    tips = np.array([p + tau_f * x + (proj.max() - 0.005) * y, p + tau_f * x + (proj.min() + 0.005) * y])
    return Grasp(ring_id=ring.id, score=float(ring.score) - 0.01 * i, position=p - tau_g * x,
                 rotation=R, orientation=quat_from_matrix(R) * scale_quat, fingertips=tips,
                 sample=p.copy(), width=float(proj.max() - proj.min()))


def make_plan(n_rings: int = 2, grasps_per_ring: int = 2, rejected: int = 5) -> Plan:
    """A Plan with circle rings, DESIGN-conformant grasps and a small prepared mesh."""
    rings = [circle_ring(k, radius=0.03 + 0.01 * k, height=0.05 + 0.05 * k, separating=k == 0)
             for k in range(n_rings)]
    for k, r in enumerate(rings):  # a waist, a handle, then rings that are no cage (keep_all)
        r.cage = (Cage("geometric", r.length, escape_length=r.length + 0.02, margin=0.02) if k == 0
                  else Cage("topological", r.length, linking=[1]) if k == 1
                  else Cage("none", r.length, escape_length=r.length, margin=0.0, stable=False,
                            reason="no_margin"))
    grasps = [grasp_on(r, 3 * j, scale_quat=2.0 if j == 1 else 1.0)
              for r in rings for j in range(grasps_per_ring)]
    verts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float) * 0.1
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    field = Field(values=np.zeros(4), sources=np.array([0]), ground_regions=1, ground_euler=1,
                  order=np.arange(4))
    return Plan(mesh=MeshInfo(4, 4, 1, 0, True, 0.17), up=np.array([0.0, 0.0, 1.0]), params={},
                field=field, critical_points=[], initial_rings=n_rings * 3, rings=rings,
                timing_s={"field": 0.01, "rings": 0.02}, vertices=verts, faces=faces,
                grasps=grasps, rejected_grasps=rejected)


def torus_mesh(R: float = 0.05, r: float = 0.015, nu: int = 24, nv: int = 12
               ) -> tuple[np.ndarray, np.ndarray]:
    """A closed torus standing on z = 0 (axis horizontal), built without trimesh."""
    from rope_caging.kernels import warmup_mesh

    return warmup_mesh(nu=nu, nv=nv, R=R, r=r)
