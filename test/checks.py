"""Independent checks for the tests: written from the definitions in DESIGN.md with trimesh's
adjacency and plain numpy, sharing no code with the planner they check."""
from __future__ import annotations

import math

import numpy as np
import trimesh


def ring_location_points(V: np.ndarray, where: list[dict]) -> np.ndarray:
    """Points from a ring's ``where`` list on the prepared mesh vertices V."""
    out = []
    for w in where:
        if "vertex" in w:
            out.append(V[w["vertex"]])
        else:
            a, b = w["edge"]
            out.append((1 - w["t"]) * V[a] + w["t"] * V[b])
    return np.array(out)


def _support(w: dict) -> set[int]:
    return {w["vertex"]} if "vertex" in w else set(w["edge"])


def consecutive_share_a_face(F: np.ndarray, where: list[dict]) -> bool:
    """Every pair of consecutive ring points lies in one triangle of F."""
    faces = [set(f) for f in F.tolist()]
    by_vertex: dict[int, list[set[int]]] = {}
    for f in faces:
        for v in f:
            by_vertex.setdefault(v, []).append(f)
    n = len(where)
    for i in range(n):
        s = _support(where[i]) | _support(where[(i + 1) % n])
        v0 = next(iter(s))
        if not any(s <= f for f in by_vertex[v0]):
            return False
    return True


def _angle(u: np.ndarray, v: np.ndarray) -> float:
    return math.atan2(float(np.linalg.norm(np.cross(u, v))), float(np.dot(u, v)))


def vertex_side_angles(mesh: trimesh.Trimesh, v: int, p: np.ndarray, q: np.ndarray) -> tuple[float, float]:
    """Surface angles at vertex v on both sides of the path p -> v -> q: angular coordinates of
    the two directions in the unfolded one-ring (faces walked counter-clockwise: face (v, a, b)
    is followed by the face (v, b, c))."""
    V, F = mesh.vertices, mesh.faces
    corners = {}
    for f in mesh.vertex_faces[v]:
        if f < 0:
            continue
        fl = F[f].tolist()
        k = fl.index(v)
        corners[fl[(k + 1) % 3]] = fl[(k + 2) % 3]  # spoke a -> spoke b, counter-clockwise
    start = next(iter(corners))
    walk = [start]
    while len(walk) < len(corners):
        walk.append(corners[walk[-1]])
    coords = []  # (a, b, angle of a)
    acc = 0.0
    for a in walk:
        b = corners[a]
        coords.append((a, b, acc))
        acc += _angle(V[a] - V[v], V[b] - V[v])
    total = acc

    def coord(x: np.ndarray) -> float:
        d = x - V[v]
        best = None
        for a, b, ta in coords:
            ua, ub = V[a] - V[v], V[b] - V[v]
            da, db, corner = _angle(ua, d), _angle(d, ub), _angle(ua, ub)
            off = abs(np.dot(np.cross(ua, ub), d)) / (np.linalg.norm(np.cross(ua, ub)) * np.linalg.norm(d))
            gap = abs(da + db - corner) + off
            if best is None or gap < best[0]:
                best = (gap, ta + da)
        assert best[0] < 1e-6, "direction not in the one-ring"
        return best[1]

    side = (coord(q) - coord(p)) % total
    return side, total - side


def certificate_error(mesh: trimesh.Trimesh, where: list[dict]) -> float:
    """Largest violation [rad] of: straightness after unfolding at edge points; both surface
    angles >= pi at vertex points."""
    V = mesh.vertices
    P = ring_location_points(V, where)
    n = len(P)
    worst = 0.0
    for i, w in enumerate(where):
        p, x, q = P[i - 1], P[i], P[(i + 1) % n]
        if "edge" in w:
            a, b = w["edge"]
            D = V[b] - V[a]
            worst = max(worst, abs(_angle(p - x, D) + _angle(q - x, D) - math.pi))
        else:
            s1, s2 = vertex_side_angles(mesh, w["vertex"], p, q)
            worst = max(worst, math.pi - min(s1, s2))
    return worst


def separates(mesh: trimesh.Trimesh, points: np.ndarray, eps_frac: float = 1e-3) -> bool:
    """Whether removing a thin tube around the ring disconnects the mesh surface (sampled)."""
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    mesh2 = mesh.subdivide().subdivide() if len(mesh.faces) < 20000 else mesh
    seg_pts = []
    m = len(points)
    for i in range(m):
        a, b = points[i], points[(i + 1) % m]
        k = max(2, int(np.linalg.norm(b - a) / (mesh2.edges_unique_length.mean() / 4)) + 1)
        seg_pts.append(a + np.linspace(0, 1, k)[:, None] * (b - a))
    tree = cKDTree(np.vstack(seg_pts))
    d, _ = tree.query(mesh2.vertices)
    keep = d > 1.5 * mesh2.edges_unique_length.max()
    e = mesh2.edges_unique
    e = e[keep[e[:, 0]] & keep[e[:, 1]]]
    import scipy.sparse as sp

    nv = len(mesh2.vertices)
    g = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(nv, nv))
    _, lab = connected_components(g, directed=False)
    return len(np.unique(lab[keep])) > 1


def separates_where(n_vertices: int, faces: np.ndarray, where: list[dict]) -> bool:
    """Whether the ring given by its exact locations cuts the surface in two: the graph of mesh
    vertices and edges, less every edge the ring crosses inside and every vertex it runs through,
    has more than one component (inside a crossed face, the uncrossed edge joins the vertices on
    one side; no sampling, so nearby features cannot be swallowed)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    F = np.asarray(faces)
    e = np.sort(np.vstack([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    e = np.unique(e, axis=0)
    cut = {tuple(sorted(w["edge"])) for w in where if "edge" in w}
    gone = {int(w["vertex"]) for w in where if "vertex" in w}
    keep = np.array([(int(a), int(b)) not in cut and int(a) not in gone and int(b) not in gone
                     for a, b in e], dtype=bool)
    e = e[keep]
    g = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n_vertices, n_vertices))
    _, lab = connected_components(g, directed=False)
    alive = np.setdiff1d(np.arange(n_vertices), np.fromiter(gone, dtype=np.int64, count=len(gone)))
    return len(np.unique(lab[alive])) > 1


def winding_number(V: np.ndarray, F: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Generalised winding number of a closed mesh at points (1 inside, 0 outside): the sum of
    the triangles' solid angles (Van Oosterom & Strackee), by coordinates, 256 points at a time."""
    out = np.empty(len(points))
    corners = [np.ascontiguousarray(V[F[:, k]].T) for k in range(3)]  # (3 coordinates, faces)
    for s in range(0, len(points), 256):
        p = points[s:s + 256]
        a, b, c = ([q[i][None, :] - p[:, i, None] for i in range(3)] for q in corners)
        la, lb, lc = (np.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]) for x in (a, b, c))
        det = (a[0] * (b[1] * c[2] - b[2] * c[1]) + a[1] * (b[2] * c[0] - b[0] * c[2])
               + a[2] * (b[0] * c[1] - b[1] * c[0]))
        ab, bc, ca = (x[0] * y[0] + x[1] * y[1] + x[2] * y[2] for x, y in ((a, b), (b, c), (c, a)))
        den = la * lb * lc + ab * lc + bc * la + ca * lb
        out[s:s + 256] = 2 * np.arctan2(det, den).sum(axis=1) / (4 * np.pi)
    return out


def gauss_linking(a: np.ndarray, b: np.ndarray) -> float:
    """Gauss linking integral of two closed polygons (first point not repeated), evaluated exactly
    as a sum of signed solid angles of segment pairs (Klenin & Langowski 2000); an integer up to
    round-off for disjoint polygons."""
    p1 = np.asarray(a, dtype=float)[:, None, :]
    p2 = np.roll(np.asarray(a, dtype=float), -1, axis=0)[:, None, :]
    p3 = np.asarray(b, dtype=float)[None, :, :]
    p4 = np.roll(np.asarray(b, dtype=float), -1, axis=0)[None, :, :]
    r13, r14, r23, r24 = p3 - p1, p4 - p1, p3 - p2, p4 - p2

    def nrm(u, v):
        c = np.cross(u, v)
        ln = np.linalg.norm(c, axis=-1, keepdims=True)
        return c / np.where(ln == 0, 1.0, ln)

    n1, n2, n3, n4 = nrm(r13, r14), nrm(r14, r24), nrm(r24, r23), nrm(r23, r13)

    def asin_dot(u, v):
        return np.arcsin(np.clip(np.sum(u * v, axis=-1), -1.0, 1.0))

    omega = asin_dot(n1, n2) + asin_dot(n2, n3) + asin_dot(n3, n4) + asin_dot(n4, n1)
    sign = np.sign(np.sum(np.cross(p4 - p3, p2 - p1) * r13, axis=-1))
    # a zero-length segment subtends no solid angle (its normals above are meaningless)
    tiny = 1e-12 * (np.ptp(np.asarray(a), axis=0).max() + np.ptp(np.asarray(b), axis=0).max())
    live = (np.linalg.norm(p2 - p1, axis=-1) > tiny) & (np.linalg.norm(p4 - p3, axis=-1) > tiny)
    return float(np.sum(np.where(live, omega * sign, 0.0)) / (4.0 * math.pi))


def core_loops(meta: dict, n: int = 160) -> list[np.ndarray]:
    """Closed polygons deep inside the solids of rope_caging.objects.shapes, one around each handle,
    built from the shape's own analytic description (its metadata): together they generate H1
    of the solid, so a ring is linked with the solid iff some Gauss linking number with them is
    non-zero."""
    name = meta["name"]
    a = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    cos, sin, zero = np.cos(a), np.sin(a), np.zeros(n)
    if name in ("torus", "genus2"):
        centers = [meta["center"]] if name == "torus" else meta["hole_centers"]
        R = meta["R"]
        out = []
        for c in centers:
            if meta["upright"]:  # tori standing in the xz-plane
                loop = np.column_stack([R * cos, zero, R * sin])
            else:
                loop = np.column_stack([R * cos, R * sin, zero])
            out.append(loop + np.asarray(c))
        return out
    if name == "genus3":
        rho = meta["hole_radius"] + 0.4 * meta["hole_radius"]
        out = []
        for c in meta["hole_centers"]:
            if meta["upright"]:
                loop = np.column_stack([rho * cos, zero, rho * sin])
            else:
                loop = np.column_stack([rho * cos, rho * sin, zero])
            out.append(loop + np.asarray(c))
        return out
    if name == "mug":
        # the handle's core arc outside the wall's mid-surface, closed by a segment in the wall
        cx, _, cz = meta["handle_center"]
        Rh = meta["handle_radius"]
        wall_mid = meta["radius"] - 0.5 * (meta["radius"] - meta.get("inner_radius", meta["radius"] - 0.005))
        amax = math.acos((wall_mid - cx) / Rh)
        t = np.linspace(-amax, amax, n)
        arc = np.column_stack([cx + Rh * np.cos(t), np.zeros(n), cz + Rh * np.sin(t)])
        z = np.linspace(arc[-1, 2], arc[0, 2], n // 4)[1:-1]
        back = np.column_stack([np.full(len(z), wall_mid), np.zeros(len(z)), z])
        return [np.vstack([arc, back])]
    if meta.get("genus", 0) == 0:
        return []
    raise ValueError(f"no analytic core loops for {name!r}")


def polyline_inside(V: np.ndarray, F: np.ndarray, loop: np.ndarray, per_segment: int = 6) -> bool:
    """Every sampled point of the closed polyline is inside the mesh (winding number > 1/2)."""
    q = np.roll(loop, -1, axis=0)
    s = np.linspace(0.0, 1.0, per_segment, endpoint=False)
    pts = (loop[:, None, :] + s[None, :, None] * (q - loop)[:, None, :]).reshape(-1, 3)
    return bool(np.all(winding_number(V, F, pts) > 0.5))
