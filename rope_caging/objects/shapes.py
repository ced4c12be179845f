"""Test and demo objects built in code: closed, outward-oriented, watertight triangle meshes.

Every shape is in metres, stands on z = 0 with +z up, is one connected component and is returned
as a welded ``trimesh.Trimesh``. ``faces_hint`` is the approximate number of triangles wanted
(about 1k to 100k are sensible; the result is within roughly a factor of two of it).

``mesh.metadata`` records what tests compare against:

- ``name``, ``genus``
- ``ground_regions`` / ``ground_euler``: number of components and Euler characteristic of the set
  of vertices lying exactly on z = 0 (what the field's ground region G is for a tiny tolerance)
- shape-specific facts, e.g. the bottle's ``neck_z`` / ``neck_radius``, the mug's handle.
"""
from __future__ import annotations

import math
from typing import Callable

import manifold3d as mf
import numpy as np
import trimesh

__all__ = ["bottle", "mug", "torus", "genus2", "genus3", "chair", "sphere", "ellipsoid", "SHAPES",
           "rhombus_bar", "flat_bottle", "tube", "bent_spout", "coiled_neck", "tilted_plate"]


# ---------------------------------------------------------------------------------------------
# helpers


def _finish(vertices: np.ndarray, faces: np.ndarray, meta: dict) -> trimesh.Trimesh:
    """Weld, orient outwards, drop onto z = 0 and check the invariants every shape promises."""
    mesh = trimesh.Trimesh(np.asarray(vertices, dtype=np.float64),
                           np.asarray(faces, dtype=np.int64), process=True)
    if mesh.volume < 0:
        mesh.invert()
    mesh.apply_translation([0.0, 0.0, -mesh.vertices[:, 2].min()])
    # snap round-off from booleans so that the ground really is z == 0
    z = mesh.vertices[:, 2]
    ground = z < 1e-9
    if ground.any():
        v = mesh.vertices.copy()
        v[ground, 2] = 0.0
        mesh.vertices = v
    if not (mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0):
        raise RuntimeError(f"shape {meta.get('name')!r} is not a closed oriented solid")
    if mesh.body_count != 1:
        raise RuntimeError(f"shape {meta.get('name')!r} has {mesh.body_count} components")
    mesh.metadata.update(meta)
    return mesh


def _to_manifold(mesh: trimesh.Trimesh) -> mf.Manifold:
    v = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    return mf.Manifold(mf.Mesh64(vert_properties=v,
                                 tri_verts=np.ascontiguousarray(mesh.faces, dtype=np.uint64)))


def _from_manifold(solid: mf.Manifold) -> tuple[np.ndarray, np.ndarray]:
    m = solid.to_mesh64()
    return (np.asarray(m.vert_properties[:, :3], dtype=np.float64),
            np.asarray(m.tri_verts, dtype=np.int64))


def _edge_for(area: float, faces_hint: int) -> float:
    """Edge length [m] of equilateral triangles that tile ``area`` [m^2] with ``faces_hint``."""
    return math.sqrt(4.0 * area / (math.sqrt(3.0) * max(int(faces_hint), 8)))


def _refined(solid: mf.Manifold, faces_hint: int) -> mf.Manifold:
    """Split edges (watertight, consistent across shared edges) until near ``faces_hint``."""
    # refine_to_length's count depends on the solid's edge lengths (skinny boolean triangles
    # split more than their area says): adjust the length a few times, keep the nearest count
    h = _edge_for(solid.surface_area(), faces_hint)
    best = None
    for _ in range(8):
        out = solid.refine_to_length(h)
        n = out.num_tri()
        if best is None or abs(math.log(n / faces_hint)) < abs(math.log(best.num_tri() / faces_hint)):
            best = out
        if 0.85 * faces_hint <= n <= 1.2 * faces_hint or n <= solid.num_tri() < 0.85 * faces_hint:
            break
        h *= math.sqrt(n / faces_hint) if n > faces_hint else 0.5 * (1.0 + math.sqrt(n / faces_hint))
    return best


def _resample(points: np.ndarray, h: float) -> np.ndarray:
    """Resample a 2-D polyline at spacing about ``h``, keeping its end points (closed interval)."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(int(math.ceil(s[-1] / h)), 1)
    t = np.linspace(0.0, s[-1], n + 1)
    return np.column_stack([np.interp(t, s, points[:, 0]), np.interp(t, s, points[:, 1])])


def _profile(pieces: list[np.ndarray], h: float) -> np.ndarray:
    """Join polyline pieces (each resampled on its own, so corners between pieces stay sharp)."""
    out = [_resample(pieces[0], h)]
    for p in pieces[1:]:
        out.append(_resample(p, h)[1:])
    return np.vstack(out)


def _revolve(profile: np.ndarray, sections: int) -> tuple[np.ndarray, np.ndarray]:
    """Revolve an (r, z) profile that starts and ends on the axis about +z."""
    m = trimesh.creation.revolve(profile, sections=int(sections), process=False)
    return m.vertices, m.faces


def _smooth(u: np.ndarray) -> np.ndarray:
    """Cosine ease 0 -> 1 on [0, 1] with zero slope at both ends."""
    return 0.5 - 0.5 * np.cos(np.pi * np.clip(u, 0.0, 1.0))


def _revolve_to_hint(pieces: list[np.ndarray], faces_hint: int) -> tuple[np.ndarray, np.ndarray]:
    """Revolve profile pieces: spacing h along the profile and about h around the widest ring."""
    dense = np.vstack(pieces)
    rmax = float(dense[:, 0].max())
    length = float(np.sum(np.linalg.norm(np.diff(dense, axis=0), axis=1)))
    # faces ~ 2 * (length / h) * (2 pi rmax / h)
    h = math.sqrt(4.0 * math.pi * rmax * length / max(int(faces_hint), 8))
    sections = max(int(round(2.0 * math.pi * rmax / h)), 8)
    return _revolve(_profile(pieces, h), sections)


# ---------------------------------------------------------------------------------------------
# shapes


def revolved(pieces: list[np.ndarray], faces_hint: int = 6000, name: str = "revolved",
             **meta: float) -> trimesh.Trimesh:
    """A solid of revolution about +z [m] from (r, z) profile pieces that start and end on the axis
    (each piece resampled on its own, so corners between pieces stay sharp). Genus 0."""
    v, f = _revolve_to_hint([np.asarray(p, dtype=float) for p in pieces], faces_hint)
    return _finish(v, f, {"name": name, "genus": 0, "ground_regions": 1, "ground_euler": 1, **meta})



def bottle(faces_hint: int = 5000, height: float = 0.22, radius: float = 0.033,
           neck_radius: float = 0.0125, cap_radius: float = 0.016) -> trimesh.Trimesh:
    """A bottle [m]: cylindrical body, smooth shoulder, a neck waist, a cap, flat bottom and top.

    The radius has a strict local (and global) minimum ``neck_radius`` at ``metadata['neck_z']``;
    the profile has a vertex ring exactly there."""
    if not 0 < neck_radius < cap_radius < radius:
        raise ValueError("bottle needs 0 < neck_radius < cap_radius < radius")
    z_body, z_neck, z_cap = 0.58 * height, 0.84 * height, 0.90 * height
    n = 200

    def seg(z0: float, z1: float, r0: float, r1: float) -> np.ndarray:
        z = np.linspace(z0, z1, n)
        return np.column_stack([r0 + (r1 - r0) * _smooth((z - z0) / (z1 - z0)), z])

    pieces = [
        np.array([[0.0, 0.0], [radius, 0.0]]),  # bottom disk
        np.array([[radius, 0.0], [radius, z_body]]),  # body
        seg(z_body, z_neck, radius, neck_radius),  # shoulder down to the neck
        seg(z_neck, z_cap, neck_radius, cap_radius),  # flare up to the cap
        np.array([[cap_radius, z_cap], [cap_radius, height]]),  # cap side
        np.array([[cap_radius, height], [0.0, height]]),  # cap top
    ]
    v, f = _revolve_to_hint(pieces, faces_hint)
    return _finish(v, f, {"name": "bottle", "genus": 0, "ground_regions": 1, "ground_euler": 1,
                          "neck_z": float(z_neck), "neck_radius": float(neck_radius),
                          "height": float(height), "radius": float(radius)})


def mug(faces_hint: int = 6000, radius: float = 0.04, height: float = 0.095, wall: float = 0.005,
        bottom: float = 0.008, handle_radius: float = 0.028, handle_tube: float = 0.0065
        ) -> trimesh.Trimesh:
    """A hollow cup [m] with a semicircular handle (a torus half) on its side: genus 1.

    ``metadata``: ``handle_center`` (centre of the handle's torus, on the cup wall),
    ``handle_radius`` (its major radius), ``handle_tube`` (tube radius), ``handle_normal`` (the
    torus axis, +y), and ``handle_outer`` (tube centre at the handle's far point)."""
    zc = 0.5 * height
    if handle_radius + handle_tube >= zc - bottom or handle_tube >= handle_radius:
        raise ValueError("mug handle does not fit on the cup")
    # surface areas decide how to split the face budget between the cup and the handle
    cup_area = 2 * math.pi * radius * (2 * height + radius) + 2 * math.pi * (radius - wall) * height
    tube_area = 4 * math.pi ** 2 * handle_radius * handle_tube
    h = _edge_for(cup_area + 0.5 * tube_area, faces_hint)

    outer_pieces = [np.array([[0.0, 0.0], [radius, 0.0]]),
                    np.array([[radius, 0.0], [radius, height]]),
                    np.array([[radius, height], [0.0, height]])]
    inner_r = radius - wall
    # the cavity pokes out through the top so the rim is an open annulus
    cavity_pieces = [np.array([[0.0, bottom], [inner_r, bottom]]),
                     np.array([[inner_r, bottom], [inner_r, height + 0.01]]),
                     np.array([[inner_r, height + 0.01], [0.0, height + 0.01]])]
    sections = max(int(round(2 * math.pi * radius / h)), 12)
    outer = _to_manifold(trimesh.Trimesh(*_revolve(_profile(outer_pieces, h), sections)))
    cavity = _to_manifold(trimesh.Trimesh(*_revolve(_profile(cavity_pieces, h), sections)))

    major = max(int(round(2 * math.pi * handle_radius / h)), 12)
    minor = max(int(round(2 * math.pi * handle_tube / h)), 8)
    handle = trimesh.creation.torus(handle_radius, handle_tube, major_sections=major,
                                    minor_sections=minor)
    # torus axis z -> y, so the handle loop lies in the xz-plane, centred on the cup wall
    handle.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [1, 0, 0]))
    handle.apply_translation([radius, 0.0, zc])
    # the inner half of the torus would stick into the cavity: cutting the cavity last removes it
    solid = (outer + _to_manifold(handle)) - cavity
    # manifold3d 4 merges coplanar triangles of a boolean's result (3.x kept the inputs'
    # tessellation): refine back to the face budget, the same on both lines
    v, f = _from_manifold(_refined(solid, faces_hint))
    return _finish(v, f, {"name": "mug", "genus": 1, "ground_regions": 1, "ground_euler": 1,
                          "handle_center": [float(radius), 0.0, float(zc)],
                          "handle_radius": float(handle_radius), "handle_tube": float(handle_tube),
                          "handle_normal": [0.0, 1.0, 0.0],
                          "handle_outer": [float(radius + handle_radius), 0.0, float(zc)],
                          "radius": float(radius), "height": float(height)})


def _torus_mesh(R: float, r: float, faces_hint: int) -> trimesh.Trimesh:
    """Torus about +z centred at the origin with roughly square quads."""
    # faces = 2 * major * minor with major / minor = R / r
    # multiples of 4 put vertices exactly at the lowest points, lying flat or upright
    minor = 4 * max(int(math.ceil(math.sqrt(faces_hint * r / (2.0 * R)) / 4)), 2)
    major = 4 * max(int(round(faces_hint / (8.0 * minor))), 2)
    return trimesh.creation.torus(R, r, major_sections=major, minor_sections=minor)


def _stand(points: list[np.ndarray], upright: bool) -> list[np.ndarray]:
    """Turn (n, 3) point sets [m] together about +x by 90 degrees if ``upright`` (the xy-plane
    becomes the xz-plane), then lift them so that the first set's lowest point is at z = 0."""
    out = [np.asarray(p, dtype=np.float64).reshape(-1, 3) for p in points]
    if upright:
        out = [np.column_stack([p[:, 0], -p[:, 2], p[:, 1]]) for p in out]
    z0 = out[0][:, 2].min()
    return [p - [0.0, 0.0, z0] for p in out]


def torus(R: float = 0.05, r: float = 0.015, faces_hint: int = 4000, upright: bool = False
          ) -> trimesh.Trimesh:
    """A torus [m] of major radius ``R`` and tube radius ``r`` lying flat on z = 0 (ground: the
    bottom circle, a ring-shaped patch), or ``upright`` standing on one vertex in the xz-plane."""
    if not 0 < r < R:
        raise ValueError("torus needs 0 < r < R")
    m = _torus_mesh(R, r, faces_hint)
    v, center = _stand([m.vertices, np.zeros(3)], upright)
    return _finish(v, m.faces, {"name": "torus", "genus": 1, "ground_regions": 1,
                                "ground_euler": 1 if upright else 0, "R": float(R), "r": float(r),
                                "center": center[0].tolist(), "upright": upright})


def genus2(faces_hint: int = 8000, R: float = 0.04, r: float = 0.012, upright: bool = True
           ) -> trimesh.Trimesh:
    """Two tori [m] side by side along x, fused where their tubes overlap: genus 2.

    Core circles are 0.5 r apart, so the tubes merge in one region. ``upright`` (default): the
    tori stand in the xz-plane, each on one vertex (two point-like ground patches); otherwise
    they lie flat and the two bottom circles are the (ring-shaped) ground patches."""
    d = 2.0 * R + 0.5 * r
    a = _torus_mesh(R, r, faces_hint // 2)
    b = a.copy()
    a.apply_translation([-0.5 * d, 0.0, 0.0])
    b.apply_translation([0.5 * d, 0.0, 0.0])
    v, f = _from_manifold(_to_manifold(a) + _to_manifold(b))
    v, centers = _stand([v, np.array([[-0.5 * d, 0.0, 0.0], [0.5 * d, 0.0, 0.0]])], upright)
    return _finish(v, f, {"name": "genus2", "genus": 2, "ground_regions": 2,
                          "ground_euler": 2 if upright else 0, "hole_centers": centers.tolist(),
                          "R": R, "r": r, "upright": upright})


def _loop_resample(dense: np.ndarray, h: float) -> np.ndarray:
    """Points about ``h`` apart along a closed dense 2-D polyline (first point not repeated)."""
    closed = np.vstack([dense, dense[:1]])
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=1))])
    n = max(int(math.ceil(s[-1] / h)), 8)
    t = np.linspace(0.0, s[-1], n + 1)[:-1]
    return np.column_stack([np.interp(t, s, closed[:, 0]), np.interp(t, s, closed[:, 1])])


def _rounded_rect(length: float, width: float, corner: float) -> np.ndarray:
    """Dense counter-clockwise outline of a rectangle with rounded corners, centred at 0."""
    cx, cy = 0.5 * length - corner, 0.5 * width - corner
    pts = []
    for k, (sx, sy) in enumerate(((1, 1), (-1, 1), (-1, -1), (1, -1))):
        a = np.linspace(0.5 * math.pi * k, 0.5 * math.pi * (k + 1), 200)
        pts.append(np.column_stack([sx * cx + corner * np.cos(a), sy * cy + corner * np.sin(a)]))
    return np.vstack(pts)


def _slab(loops: list[np.ndarray], inside: Callable[[np.ndarray], np.ndarray], thickness: float,
          h: float) -> tuple[np.ndarray, np.ndarray]:
    """A flat slab z in [0, thickness] over a 2-D region, meshed with near-equilateral triangles.

    ``loops``: boundary point loops about ``h`` apart, the outer one counter-clockwise and holes
    clockwise; ``inside(p)`` is the region's signed distance (< 0 inside) for (n, 2) points."""
    from scipy.spatial import Delaunay

    # hexagonal grid inside, kept half a spacing clear of the boundary
    lo = np.min(np.vstack(loops), axis=0)
    hi = np.max(np.vstack(loops), axis=0)
    ys = np.arange(lo[1], hi[1] + h, h * math.sqrt(3) / 2)
    grid = np.vstack([np.column_stack([xs, np.full(len(xs), y)]) for i, y in enumerate(ys)
                      for xs in [np.arange(lo[0] + (0.5 * h if i % 2 else 0.0), hi[0] + h, h)]])
    grid = grid[inside(grid) < -0.55 * h]
    boundary = np.vstack(loops)
    pts = np.vstack([boundary, grid])
    tri = Delaunay(pts).simplices
    tri = tri[inside(pts[tri].mean(axis=1)) < 0]
    # counter-clockwise seen from +z
    e1, e2 = pts[tri[:, 1]] - pts[tri[:, 0]], pts[tri[:, 2]] - pts[tri[:, 0]]
    cw = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] < 0
    tri[cw] = tri[cw][:, ::-1]

    layers = max(int(round(thickness / h)), 1)
    n = len(pts)
    verts = [np.column_stack([pts, np.zeros(n)]), np.column_stack([pts, np.full(n, thickness)])]
    faces = [tri[:, ::-1], tri + n]  # bottom faces down, top faces up
    offset = 2 * n
    for loop in loops:
        m = len(loop)
        z = np.linspace(0.0, thickness, layers + 1)
        ring = np.column_stack([np.tile(loop, (layers + 1, 1)), np.repeat(z, m)])
        i = np.arange(m)
        j = (i + 1) % m
        for k in range(layers):
            a, b = offset + k * m + i, offset + k * m + j
            c, d = b + m, a + m
            faces += [np.column_stack([a, b, c]), np.column_stack([a, c, d])]
        verts.append(ring)
        offset += len(ring)
    return np.vstack(verts), np.vstack(faces)


def genus3(faces_hint: int = 8000, length: float = 0.18, width: float = 0.07,
           thickness: float = 0.012, hole_radius: float = 0.014, upright: bool = True
           ) -> trimesh.Trimesh:
    """A rounded plate [m] with three round through-holes in a row along x: genus 3.

    ``upright`` (default): the plate stands in the xz-plane on its long straight side (ground:
    that strip, one disk). Otherwise it lies flat and the ground is its bottom face: one patch
    with three holes (Euler characteristic -2), and the field has a ridge over the top face."""
    pitch = length / 3.0
    corner = 0.3 * width
    if hole_radius >= 0.5 * min(pitch, width) - 0.002:
        raise ValueError("genus3 holes do not fit in the plate")
    centers = np.array([(-pitch, 0.0), (0.0, 0.0), (pitch, 0.0)])
    outline = _rounded_rect(length, width, corner)
    perimeter = float(np.sum(np.linalg.norm(np.diff(np.vstack([outline, outline[:1]]), axis=0),
                                            axis=1)))
    area = length * width - (4 - math.pi) * corner ** 2 - 3 * math.pi * hole_radius ** 2
    side = (perimeter + 3 * 2 * math.pi * hole_radius) * thickness
    h = _edge_for(2 * area + side, faces_hint)

    def inside(p: np.ndarray) -> np.ndarray:
        q = np.abs(p) - [0.5 * length - corner, 0.5 * width - corner]
        rect = np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0) - corner
        holes = np.min(np.linalg.norm(p[:, None, :] - centers[None], axis=2), axis=1) - hole_radius
        return np.maximum(rect, -holes)

    loops = [_loop_resample(outline, h)]
    for c in centers:
        n = max(int(math.ceil(2 * math.pi * hole_radius / h)), 12)
        a = -np.linspace(0.0, 2 * math.pi, n, endpoint=False)  # clockwise: a hole
        loops.append(c + hole_radius * np.column_stack([np.cos(a), np.sin(a)]))
    v, f = _slab(loops, inside, thickness, h)
    # the slab spans z in [0, thickness]: centre it so that upright it stands in the xz-plane
    v, c3 = _stand([v - [0.0, 0.0, 0.5 * thickness], np.column_stack([centers, np.zeros(3)])],
                   upright)
    return _finish(v, f, {"name": "genus3", "genus": 3, "ground_regions": 1,
                          "ground_euler": 1 if upright else -2, "hole_centers": c3.tolist(),
                          "upright": upright,
                          "hole_radius": float(hole_radius), "thickness": float(thickness)})


def chair(faces_hint: int = 8000, seat: float = 0.42, seat_height: float = 0.45,
          seat_thickness: float = 0.04, back_height: float = 0.42, leg_radius: float = 0.018
          ) -> trimesh.Trimesh:
    """A chair [m]: square seat, solid back and four round legs on z = 0: genus 0.

    The ground is the four leg bottoms: four disk-shaped patches (Euler characteristic 4)."""
    half = 0.5 * seat - 2.0 * leg_radius
    legs_top = seat_height - 0.5 * seat_thickness  # legs end inside the seat: no coplanar faces
    h = _edge_for(seat * seat * 4, faces_hint)
    n_leg = max(int(round(2 * math.pi * leg_radius / h)), 12)
    solid = mf.Manifold.cube((seat, seat, seat_thickness), center=True).translate(
        (0.0, 0.0, seat_height - 0.5 * seat_thickness))
    back_t = 0.03
    back = mf.Manifold.cube((seat, back_t, back_height + 0.5 * seat_thickness), center=True)
    solid = solid + back.translate((0.0, 0.5 * seat - 0.5 * back_t,
                                    seat_height + 0.5 * back_height - 0.25 * seat_thickness))
    for sx in (-1, 1):
        for sy in (-1, 1):
            # built by trimesh: manifold3d renamed Manifold.cylinder's segment keyword in 4.0
            leg = trimesh.creation.cylinder(leg_radius, legs_top, sections=n_leg)
            leg.apply_translation((sx * half, sy * half, 0.5 * legs_top))
            solid = solid + _to_manifold(leg)
    v, f = _from_manifold(_refined(solid, faces_hint))
    return _finish(v, f, {"name": "chair", "genus": 0, "ground_regions": 4, "ground_euler": 4,
                          "leg_radius": float(leg_radius), "seat_height": float(seat_height),
                          "height": float(seat_height + back_height)})


def _geodesic_sphere(frequency: int) -> trimesh.Trimesh:
    """Unit geodesic sphere: each icosahedron face cut into ``frequency``^2 triangles by a
    barycentric grid, the grid points projected onto the sphere (20 * frequency^2 faces)."""
    ico = trimesh.creation.icosahedron()
    n = int(frequency)
    i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
    keep = i + j <= n
    i, j = i[keep], j[keep]
    index = -np.ones((n + 1, n + 1), dtype=np.int64)
    index[i, j] = np.arange(len(i))
    a, b = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    up = a + b <= n - 1  # (a, b), (a+1, b), (a, b+1)
    down = a + b <= n - 2  # (a+1, b), (a+1, b+1), (a, b+1)
    local = np.vstack([np.column_stack([index[a[up], b[up]], index[a[up] + 1, b[up]],
                                        index[a[up], b[up] + 1]]),
                       np.column_stack([index[a[down] + 1, b[down]], index[a[down] + 1, b[down] + 1],
                                        index[a[down], b[down] + 1]])])
    corners = ico.vertices[ico.faces]  # (20, 3, 3)
    u, w = (i / n)[None, :, None], (j / n)[None, :, None]
    points = corners[:, :1] + u * (corners[:, 1:2] - corners[:, :1]) + w * (corners[:, 2:] - corners[:, :1])
    faces = local[None] + len(i) * np.arange(20)[:, None, None]
    v = points.reshape(-1, 3)
    m = trimesh.Trimesh(v / np.linalg.norm(v, axis=1, keepdims=True), faces.reshape(-1, 3),
                        process=True)
    if m.volume < 0:
        m.invert()
    return m


def _icosphere(faces_hint: int) -> trimesh.Trimesh:
    """Unit sphere of about ``faces_hint`` faces with a vertex at -z: the icosphere of 20 * 4^s
    faces where a subdivision step is within 25 % of the hint, else a geodesic sphere of the
    frequency nearest to it."""
    hint = max(int(faces_hint), 20)
    s = int(min(max(round(math.log(hint / 20.0, 4)), 1), 7))
    if abs(20 * 4 ** s - hint) <= 0.25 * hint:
        m = trimesh.creation.icosphere(subdivisions=s)
    else:
        m = _geodesic_sphere(max(int(round(math.sqrt(hint / 20.0))), 2))
    # rotate a vertex onto the south pole so the ground is one vertex (a disk patch)
    low = m.vertices[np.argmin(m.vertices[:, 2])]
    rot = trimesh.geometry.align_vectors(low, [0.0, 0.0, -1.0])
    m.apply_transform(rot)
    return m


def sphere(radius: float = 0.04, faces_hint: int = 5120) -> trimesh.Trimesh:
    """An icosphere [m] resting on its lowest vertex: genus 0, no waist.

    Subdivision steps give 1280, 5120, 20480, 81920 ... faces; between them, a geodesic sphere of
    about ``faces_hint`` faces."""
    m = _icosphere(faces_hint)
    m.apply_scale(radius)
    return _finish(m.vertices, m.faces, {"name": "sphere", "genus": 0, "ground_regions": 1,
                                         "ground_euler": 1, "radius": float(radius)})


def ellipsoid(axes: tuple[float, float, float] = (0.06, 0.04, 0.03), faces_hint: int = 5120
              ) -> trimesh.Trimesh:
    """An ellipsoid [m] with semi-axes ``axes`` along x, y, z: genus 0, convex, no waist."""
    m = _icosphere(faces_hint)
    m.apply_scale(np.asarray(axes, dtype=np.float64))
    return _finish(m.vertices, m.faces, {"name": "ellipsoid", "genus": 0, "ground_regions": 1,
                                         "ground_euler": 1, "axes": [float(a) for a in axes]})


# ---------------------------------------------------------------------------------------------
# lofted objects for the grasp tests (not in SHAPES: their own checks live in test_grasps)


def _loft(sections: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A closed solid from stacked closed sections (L, k, 3), bottom to top, capped by fans."""
    L, k, _ = sections.shape
    v = np.vstack([sections.reshape(-1, 3), sections[0].mean(axis=0), sections[-1].mean(axis=0)])
    bottom, top = L * k, L * k + 1
    i = np.arange(L - 1)[:, None] * k
    j = np.arange(k)[None, :]
    a, b = i + j, i + (j + 1) % k
    c, d = a + k, b + k
    side = np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)])
    jj = np.arange(k)
    caps = np.concatenate([np.stack([np.full(k, bottom), (jj + 1) % k, jj], -1),
                           np.stack([np.full(k, top), (L - 1) * k + jj, (L - 1) * k + (jj + 1) % k], -1)])
    return v, np.concatenate([side, caps])


def _counts(perimeter: float, length: float, faces_hint: int) -> tuple[int, int]:
    """Points per section and number of sections for about ``faces_hint`` well-shaped faces."""
    k = max(16, int(round(math.sqrt(max(faces_hint, 64) / 2.0 * perimeter / max(length, 1e-9)))))
    return k, max(3, int(round(faces_hint / (2.0 * k))))


def rhombus_bar(faces_hint: int = 4000, length: float = 0.3,
                diagonals: tuple[float, float] = (0.20, 0.06)) -> trimesh.Trimesh:
    """A straight bar [m] standing along +z whose cross-section is a rhombus with the given
    diagonals along x and y (the 20 x 6 cm bar whose ring is 10 cm deep from its acute corners).
    ``metadata['section']``: the rhombus corners (4, 2)."""
    dx, dy = 0.5 * diagonals[0], 0.5 * diagonals[1]
    corners = np.array([[dx, 0.0], [0.0, dy], [-dx, 0.0], [0.0, -dy]])
    side = float(np.hypot(dx, dy))
    k, layers = _counts(4 * side, length, faces_hint)
    per = max(2, k // 4)
    t = np.arange(per) / per
    loop = np.vstack([a + t[:, None] * (b - a) for a, b in zip(corners, np.roll(corners, -1, axis=0))])
    z = np.linspace(0.0, length, layers + 1)
    sections = np.stack([np.column_stack([loop, np.full(len(loop), zz)]) for zz in z])
    v, f = _loft(sections)
    return _finish(v, f, {"name": "rhombus_bar", "genus": 0, "ground_regions": 1, "ground_euler": 1,
                          "section": corners.tolist(), "length": float(length),
                          "diagonals": [float(diagonals[0]), float(diagonals[1])]})


def flat_bottle(faces_hint: int = 6000, height: float = 0.2, body: tuple[float, float] = (0.05, 0.02),
                neck_radius: float = 0.0125, cap_radius: float = 0.015) -> trimesh.Trimesh:
    """A flat (shampoo-like) bottle [m]: elliptic body with semi-axes ``body`` along x and y
    (1 : 0.4 by default: 10 x 4 cm), a smooth shoulder into a round neck (``neck_radius``, a strict
    minimum of both semi-axes at ``metadata['neck_z']``), a flare up to a round cap."""
    if not 0 < neck_radius < cap_radius < min(body):
        raise ValueError("flat_bottle needs 0 < neck_radius < cap_radius < both body semi-axes")
    z_body, z_neck, z_cap = 0.55 * height, 0.8 * height, 0.87 * height
    perimeter = math.pi * (3 * (body[0] + body[1]) - math.sqrt((3 * body[0] + body[1]) * (body[0] + 3 * body[1])))
    k, layers = _counts(perimeter, height + body[0], faces_hint)
    z = np.unique(np.concatenate([np.linspace(0.0, height, layers + 1), [z_neck]]))

    def axes(zz: float) -> tuple[float, float]:
        if zz <= z_body:
            return body
        if zz <= z_neck:
            u = float(_smooth(np.array((zz - z_body) / (z_neck - z_body))))
            return (body[0] + (neck_radius - body[0]) * u, body[1] + (neck_radius - body[1]) * u)
        if zz <= z_cap:
            u = float(_smooth(np.array((zz - z_neck) / (z_cap - z_neck))))
            r = neck_radius + (cap_radius - neck_radius) * u
            return (r, r)
        return (cap_radius, cap_radius)

    th = 2.0 * np.pi * np.arange(k) / k
    sections = []
    for zz in z:
        a, b = axes(float(zz))
        sections.append(np.column_stack([a * np.cos(th), b * np.sin(th), np.full(k, zz)]))
    v, f = _loft(np.stack(sections))
    return _finish(v, f, {"name": "flat_bottle", "genus": 0, "ground_regions": 1, "ground_euler": 1,
                          "neck_z": float(z_neck), "neck_radius": float(neck_radius),
                          "body": [float(body[0]), float(body[1])], "height": float(height)})


# ---------------------------------------------------------------------------------------------
# tubes along a curve (held-out escape routes: the rope follows the tube's cross-sections)


def _arc_resample(points: np.ndarray, h: float) -> np.ndarray:
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    t = np.linspace(0.0, s[-1], max(int(math.ceil(s[-1] / h)), 2) + 1)
    return np.column_stack([np.interp(t, s, points[:, i]) for i in range(points.shape[1])])


def tube(centreline: np.ndarray, radius: Callable[[np.ndarray], np.ndarray], faces_hint: int = 12000,
         name: str = "tube", k: int = 48) -> trimesh.Trimesh:
    """A solid tube [m] of circular sections (``k`` points each) centred on a polyline, at right
    angles to it, with radius ``radius(s)`` at arc length s [m] from its start; flat end caps.
    Sections carry rotation-minimising frames (no twist). Raises ValueError where the tube would
    cut itself (a bend tighter than its radius, or two parts of the curve closer than their radii).

    ``metadata['sections']``: centres (L, 3), unit tangents (L, 3) and radii (L,) of the sections,
    whose polygons are the mesh's vertices (for the tests' own explicit routes)."""
    C = np.asarray(centreline, float)
    length = float(np.sum(np.linalg.norm(np.diff(C, axis=0), axis=1)))
    C = _arc_resample(C, max(length * 2.0 * k / max(int(faces_hint), 4 * k), 1e-6))
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(C, axis=0), axis=1))])
    r = np.asarray(radius(s), float)
    T = np.gradient(C, s, axis=0)
    T /= np.linalg.norm(T, axis=1, keepdims=True)
    curv = np.linalg.norm(np.gradient(T, s, axis=0), axis=1)
    if np.any(curv * r >= 0.9):
        raise ValueError(f"tube {name!r}: a bend is tighter than the tube's radius")
    far = np.abs(s[:, None] - s[None, :]) > 4.0 * r.max()
    gap = np.linalg.norm(C[:, None] - C[None], axis=2) - r[:, None] - r[None, :]
    if np.any(far & (gap < 0.1 * r.min())):
        raise ValueError(f"tube {name!r}: two parts of the curve are closer than their radii")
    a = np.array([1.0, 0.0, 0.0]) if abs(T[0, 0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    U = np.empty_like(T)
    U[0] = np.cross(T[0], a)
    U[0] /= np.linalg.norm(U[0])
    for i in range(1, len(T)):  # parallel transport of the normal
        u = U[i - 1] - (U[i - 1] @ T[i]) * T[i]
        U[i] = u / np.linalg.norm(u)
    W = np.cross(T, U)
    th = 2.0 * np.pi * np.arange(k) / k
    ring = np.cos(th)[None, :, None] * U[:, None, :] + np.sin(th)[None, :, None] * W[:, None, :]
    sections = C[:, None, :] + r[:, None, None] * ring
    v, f = _loft(sections)
    z0 = float(v[:, 2].min())
    mesh = _finish(v, f, {"name": name, "genus": 0, "ground_regions": 1, "ground_euler": 1})
    mesh.metadata["sections"] = {"centres": (C - [0.0, 0.0, z0]).tolist(), "tangents": T.tolist(),
                                 "radii": r.tolist()}
    return mesh


def _eased(s: np.ndarray, knots: list[tuple[float, float]]) -> np.ndarray:
    """Piecewise radius through (s, r) knots, eased (zero slope) between consecutive knots."""
    ks = np.array([x for x, _ in knots])
    kr = np.array([y for _, y in knots])
    i = np.clip(np.searchsorted(ks, s, side="right") - 1, 0, len(ks) - 2)
    u = _smooth((s - ks[i]) / (ks[i + 1] - ks[i]))
    return kr[i] + (kr[i + 1] - kr[i]) * u


def bent_spout(faces_hint: int = 12000, body_radius: float = 0.025, neck_radius: float = 0.0096,
               spout_radius: float = 0.010, bend_radius: float = 0.03, spout_length: float = 0.04
               ) -> trimesh.Trimesh:
    """A bottle [m] whose neck (a strict waist ``neck_radius`` at ``metadata['neck_s']`` along the
    centreline) widens into a spout of ``spout_radius`` that bends 90 degrees (a constant-radius
    bend of ``bend_radius`` about its centreline) and runs ``spout_length`` sideways."""
    z_body, z_neck, z_bend = 0.06, 0.09, 0.11
    straight = np.column_stack([np.zeros(200), np.zeros(200), np.linspace(0.0, z_bend, 200)])
    a = np.linspace(0.0, 0.5 * math.pi, 200)[1:]
    bend = np.column_stack([bend_radius * (1 - np.cos(a)), np.zeros_like(a), z_bend + bend_radius * np.sin(a)])
    out = bend[-1] + np.outer(np.linspace(0.0, spout_length, 100)[1:], [1.0, 0.0, 0.0])
    knots = [(0.0, body_radius), (z_body, body_radius), (z_neck, neck_radius),
             (z_neck + 0.012, spout_radius), (1.0, spout_radius)]
    mesh = tube(np.vstack([straight, bend, out]), lambda s: _eased(s, knots), faces_hint,
                name="bent_spout")
    mesh.metadata.update(neck_s=z_neck, neck_radius=neck_radius, spout_radius=spout_radius,
                         constant_from_s=z_neck + 0.012)
    return mesh


def coiled_neck(faces_hint: int = 16000, body_radius: float = 0.025, neck_radius: float = 0.008,
                tube_radius: float = 0.011, turns: float = 1.25, coil_radius: float = 0.03,
                pitch: float = 0.04) -> trimesh.Trimesh:
    """A bottle [m] whose neck (a strict waist ``neck_radius``) widens into a tube of
    ``tube_radius`` that leans over and coils ``turns`` times (a helix of ``coil_radius`` and
    ``pitch``) before it ends."""
    z_body, z_neck, z_coil = 0.06, 0.09, 0.105
    straight = np.column_stack([np.zeros(200), np.zeros(200), np.linspace(0.0, z_coil, 200)])
    # a quarter turn of radius coil_radius leans the tube over into the helix's tangent
    th = np.linspace(0.0, 2 * math.pi * turns, int(400 * turns))
    slope = pitch / (2 * math.pi * coil_radius)
    tilt = math.atan2(1.0, slope)  # the helix's tangent from vertical
    bend_r = 2.0 * tube_radius
    b = np.linspace(0.0, tilt, 100)[1:]
    lean = np.column_stack([np.zeros_like(b), bend_r * (1 - np.cos(b)), z_coil + bend_r * np.sin(b)])
    # the helix starts at the lean's end, along its tangent (0, sin tilt, cos tilt)
    p0 = lean[-1]
    helix = np.column_stack([p0[0] - coil_radius * (1.0 - np.cos(th)), p0[1] + coil_radius * np.sin(th),
                             p0[2] + pitch * th / (2 * math.pi)])
    knots = [(0.0, body_radius), (z_body, body_radius), (z_neck, neck_radius),
             (z_neck + 0.012, tube_radius), (10.0, tube_radius)]
    mesh = tube(np.vstack([straight, lean, helix[1:]]), lambda s: _eased(s, knots), faces_hint,
                name="coiled_neck")
    mesh.metadata.update(neck_s=z_neck, neck_radius=neck_radius, tube_radius=tube_radius,
                         constant_from_s=z_neck + 0.012)
    return mesh


def tilted_plate(faces_hint: int = 12000, body_radius: float = 0.025, neck_radius: float = 0.008,
                 plate_radius: float = 0.03, plate_thickness: float = 0.002, tilt_deg: float = 45.0
                 ) -> trimesh.Trimesh:
    """A bottle [m] whose neck (a strict waist ``neck_radius`` at ``metadata['neck_z']``) carries
    a thin round plate (``plate_radius`` x ``plate_thickness``) centred on its axis and tilted by
    ``tilt_deg`` about +y: a loop passes it edgewise, at that angle to the neck."""
    z_neck, top = 0.08, 0.11
    pieces = [np.array([[0.0, 0.0], [body_radius, 0.0]]), np.array([[body_radius, 0.0], [body_radius, 0.05]]),
              np.column_stack([body_radius + (neck_radius - body_radius) * _smooth(np.linspace(0, 1, 60)),
                               np.linspace(0.05, z_neck, 60)]),
              np.column_stack([neck_radius + 0.0015 * _smooth(np.linspace(0, 1, 40)),
                               np.linspace(z_neck, top, 40)]),
              np.array([[neck_radius + 0.0015, top], [0.0, top]])]
    h = _edge_for(2 * math.pi * body_radius * 0.12 + 2 * math.pi * plate_radius ** 2, faces_hint)
    body = trimesh.Trimesh(*_revolve(_profile(pieces, h), max(int(2 * math.pi * body_radius / h), 24)))
    plate = trimesh.creation.cylinder(radius=plate_radius, height=plate_thickness,
                                      sections=max(int(2 * math.pi * plate_radius / h), 32))
    plate.apply_transform(trimesh.transformations.rotation_matrix(math.radians(tilt_deg), [0, 1, 0]))
    plate.apply_translation([0.0, 0.0, top - 0.003])
    v, f = _from_manifold(_refined(_to_manifold(body) + _to_manifold(plate), faces_hint))
    return _finish(v, f, {"name": "tilted_plate", "genus": 0, "ground_regions": 1, "ground_euler": 1,
                          "neck_z": z_neck, "neck_radius": neck_radius, "plate_radius": plate_radius,
                          "plate_normal": [math.sin(math.radians(tilt_deg)), 0.0,
                                           math.cos(math.radians(tilt_deg))],
                          "plate_centre": [0.0, 0.0, top - 0.003]})


SHAPES: dict[str, Callable[..., trimesh.Trimesh]] = {
    "bottle": bottle,
    "mug": mug,
    "torus": torus,
    "genus2": genus2,
    "genus3": genus3,
    "chair": chair,
    "sphere": sphere,
    "ellipsoid": ellipsoid,
}
