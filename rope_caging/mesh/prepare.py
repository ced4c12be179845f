"""Stage 'prepare' (paper §II): from a mesh file or arrays to one closed, consistently oriented
triangle 2-manifold in metres, or a MeshError that says what is wrong."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import scipy.sparse as sp
from numba import njit
from scipy.sparse.csgraph import connected_components

from ..model.errors import MeshError
from ..model.params import UNIT_SCALE, Params
from ..model.results import MeshInfo
from . import stretch
from .surface import Surface, build_surface, edge_table
from .topology import find_root

MESH_SUFFIXES = (".ply", ".obj", ".stl", ".off", ".glb", ".gltf")


def load_mesh(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a PLY/OBJ/STL/OFF file as (vertices (V,3) float64, faces (F,3) int64), unprocessed.

    Materials and textures are skipped, so a textured OBJ loads without an image library."""
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise MeshError(f"mesh file not found: {path}")
    try:
        geom = trimesh.load(str(path), force="mesh", process=False, skip_materials=True)
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise MeshError(f"cannot read mesh file {path}: {exc}") from None
    faces = getattr(geom, "faces", None)
    if faces is None or len(faces) == 0:
        raise MeshError(f"{path} has no faces (is it a point cloud?)")
    return np.asarray(geom.vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64)


def prepare_mesh(vertices: np.ndarray, faces: np.ndarray, params: Params | None = None
                 ) -> tuple[Surface, MeshInfo]:
    """Weld, clean, keep one object, check it is a closed 2-manifold and orient it outward.

    Vertices are scaled by ``mesh_units`` to metres. With a face budget (``max_faces`` > 0)
    the full object is checked and repaired the same way first, then decimated, and the small
    mesh is checked again (see _decimated_prepared). Raises MeshError naming the problem."""
    params = params or Params()
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces)
    if V.ndim != 2 or V.shape[1] != 3 or len(V) == 0:
        raise MeshError(f"vertices must be a non-empty (N, 3) array, got shape {V.shape}")
    if F.ndim != 2 or F.shape[1] != 3 or len(F) == 0:
        raise MeshError(f"faces must be a non-empty (M, 3) array of triangles, got shape {F.shape}")
    if not np.issubdtype(F.dtype, np.integer):
        if not np.all(np.isfinite(F)) or np.any(F != np.round(F)):
            raise MeshError("face indices must be integers")
    F = F.astype(np.int64)
    if F.min() < 0 or F.max() >= len(V):
        raise MeshError(f"face indices out of range [0, {len(V) - 1}]: min {F.min()}, max {F.max()}")
    if not np.all(np.isfinite(V)):
        raise MeshError(f"{int(np.sum(~np.isfinite(V).all(axis=1)))} vertices are NaN or infinite")
    V = V * UNIT_SCALE[params["mesh_units"]]
    repairs: dict[str, int] = {}

    diag = _diagonal(V, F)
    _check_size(diag, params)
    V, F, n_comp = _clean(V, F, diag, params, repairs)

    budget = int(params["max_faces"])
    if 0 < budget < len(F):
        # check (and repair) the full object first, so that decimation can neither hide a defect
        # nor be blamed for one; then decimate and prepare the small mesh again
        F = _close_and_orient(V, F, params, repairs)
        V, F, n_comp = _split_and_keep_one(V, F, params, repairs, n_comp)
        small = _decimated_prepared(V, F, budget, params)
        if small is not None:
            V, F, surf, small_repairs = small
            repairs.update(small_repairs)
            return surf, _info(V, F, surf, n_comp, repairs, params)
        repairs["decimation_refused"] = 1  # every decimation changed the surface: plan it whole

    F = _close_and_orient(V, F, params, repairs)
    V, F, n_comp = _split_and_keep_one(V, F, params, repairs, n_comp)
    surf = build_surface(V, F, stretch.FAST)
    return surf, _info(V, F, surf, n_comp, repairs, params)


def _diagonal(V: np.ndarray, F: np.ndarray) -> float:
    """Bounding-box diagonal of the vertices the faces use."""
    used = np.zeros(len(V), dtype=bool)
    used[F.reshape(-1)] = True
    U = V[used] if not used.all() else V
    return float(np.linalg.norm(U.max(axis=0) - U.min(axis=0)))


def _info(V: np.ndarray, F: np.ndarray, surf: Surface, n_comp: int, repairs: dict[str, int],
          params: Params) -> MeshInfo:
    diag = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
    _check_size(diag, params)  # the object kept may be smaller than the input
    return MeshInfo(vertices=len(V), faces=len(F), components=n_comp, genus=surf.genus,
                    watertight=True, bbox_diagonal=diag, repairs=repairs)


def _clean(V: np.ndarray, F: np.ndarray, diag: float, params: Params, repairs: dict[str, int]
           ) -> tuple[np.ndarray, np.ndarray, int]:
    """Weld equal positions, drop degenerate and doubled faces, keep the largest component."""
    # weld: OBJ files split vertices at texture seams; merge equal positions
    tol = 1e-9 * diag
    keys = np.round(V / tol).astype(np.int64) if tol > 0 else V
    first, inv = _unique_rows(keys)
    del keys
    repairs["welded_vertices"] = int(len(V) - len(first))
    V, F = V[first], inv[F]

    degenerate = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 0] == F[:, 2])
    repairs["degenerate_faces"] = int(degenerate.sum())
    if repairs["degenerate_faces"]:
        F = F[~degenerate]
    keep = _unique_faces(F, len(V))
    repairs["duplicate_faces"] = int(len(F) - len(keep))
    if repairs["duplicate_faces"]:
        F = F[keep]
    if len(F) == 0:
        raise MeshError("no faces left after removing degenerate ones")

    n_comp, labels = face_components(F, len(V))
    if n_comp > 1:
        if params["component"] == "error":
            raise MeshError(f"mesh has {n_comp} connected components; plan one object at a time")
        repairs["dropped_components"] = n_comp - 1
    V, F = largest_component(V, F, labels)
    return V, F, n_comp


def _split_and_keep_one(V: np.ndarray, F: np.ndarray, params: Params, repairs: dict[str, int],
                        n_comp: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Split pinch vertices; parts that only touched there are then separate components."""
    V, F = _split_pinched_vertices(V, F, repairs)
    if repairs.get("split_vertices"):  # parts that only touched at a vertex are apart now
        n_split, labels = face_components(F, len(V))
        if n_split > 1:
            if params["component"] == "error":
                raise MeshError(f"mesh has {n_split} parts touching at single vertices; plan one "
                                f"object at a time")
            V, F = largest_component(V, F, labels)
            n_comp += n_split - 1
            repairs["dropped_components"] = repairs.get("dropped_components", 0) + n_split - 1
    return V, F, n_comp


def _decimated_prepared(V: np.ndarray, F: np.ndarray, budget: int, params: Params
                        ) -> tuple[np.ndarray, np.ndarray, Surface, dict[str, int]] | None:
    """The checked full object (closed, oriented 2-manifold, no pinch) decimated to the face
    budget and prepared again: (V, F, surface, repairs). Vertex clustering first (isotropic
    triangles) at three grid shifts, then quadric-error decimation; a candidate is kept only if
    it is one closed 2-manifold without pinches with the full object's Euler characteristic
    (so the same genus). None when no candidate is: the full object must be planned."""
    n_in = len(F)
    chi = _euler(F, len(V))
    for shift in (0.0, 0.5, 0.25, None):  # clustering grid shifts, then quadric decimation
        if shift is None:
            v, f = quadric_decimate(V, F, budget)
        else:  # a defect depends on where the grid falls: shift it
            v, f = cluster_vertices(V, F, budget, shift)
        small = _checked_candidate(np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64),
                                   chi, params)
        if small is None:
            continue
        v2, f2, rep = small
        surf = build_surface(v2, f2, stretch.FAST)
        rep["decimated_faces"] = int(n_in - len(f2))
        if shift is None:
            rep["decimated_quadric"] = 1
        return v2, f2, surf, rep
    return None


def _checked_candidate(v: np.ndarray, f: np.ndarray, chi: int, params: Params
                       ) -> tuple[np.ndarray, np.ndarray, dict[str, int]] | None:
    """A decimated mesh cleaned (collapses leave degenerate or doubled faces and unused
    vertices) and oriented, or None if it is not one closed pinch-free 2-manifold of Euler
    characteristic ``chi``."""
    if len(f) == 0:
        return None
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    f = f[_unique_faces(f, len(v))]
    if len(f) == 0:
        return None
    n_comp, labels = face_components(f, len(v))
    if n_comp != 1:
        return None
    v, f = largest_component(v, f, labels)  # renumbers away unused vertices
    if _euler(f, len(v)) != chi:
        return None
    rep: dict[str, int] = {}
    try:
        f = _close_and_orient(v, f, params.replace(fill_holes=False), rep)
    except MeshError:
        return None
    if _fan_count(f, len(v)) != len(v):
        return None
    return v, f, {}


def cluster_vertices(V: np.ndarray, F: np.ndarray, max_faces: int, shift: float = 0.0
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Vertex-clustering decimation: vertices in one cube of a grid (shifted by ``shift`` cells)
    become their mean; the grid is refined until at most ``max_faces`` faces are left. Keeps
    triangles near-isotropic (the rope stretches on them about as fast as on the original
    surface, unlike on quadric decimation's slivers), moves the surface by under a cell."""
    area = 0.5 * float(np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]),
                                      axis=1).sum())
    h = np.sqrt(2.5 * area / max_faces)  # about 2.35 faces per h^2 of area: one round, mostly
    G, P = F, V
    for _ in range(6):
        lo = V.min(axis=0) - shift * h
        cell = np.floor((V - lo) / h).astype(np.int64)
        n = cell.max(axis=0) + 1
        key = cell[:, 0] + n[0] * (cell[:, 1] + n[1] * cell[:, 2])
        inv = _dense_ids(key)
        count = np.bincount(inv)
        P = np.column_stack([np.bincount(inv, weights=V[:, k]) for k in range(3)]) / count[:, None]
        G = inv[F]
        G = G[(G[:, 0] != G[:, 1]) & (G[:, 1] != G[:, 2]) & (G[:, 0] != G[:, 2])]
        G = G[_unique_faces(G, len(count))]
        if len(G) <= max_faces:
            break
        h *= np.sqrt(len(G) / max_faces) * 1.02
    return P, G


def _dense_ids(key: np.ndarray) -> np.ndarray:
    """0.. ids of the distinct values of a 1-D int array, in sorted order (argsort-based: faster
    here than np.unique's hash table)."""
    order = _stable_argsort(key)
    k = key[order]
    new = np.ones(len(k), dtype=np.int64)
    new[0] = 0
    new[1:] = k[1:] != k[:-1]
    ids = np.empty(len(k), dtype=np.int64)
    ids[order] = np.cumsum(new)
    return ids


def _unique_faces(F: np.ndarray, nv: int) -> np.ndarray:
    """Sorted indices of the first face of each vertex set (doubled faces dropped)."""
    S = np.sort(F, axis=1)
    if nv < 2_000_000:  # one int64 key per face: much faster than unique rows
        key = (S[:, 0] * nv + S[:, 1]) * nv + S[:, 2]
        order = _stable_argsort(key)
        k = key[order]
        first = np.ones(len(k), dtype=bool)
        first[1:] = k[1:] != k[:-1]
        keep = order[first]
    else:
        _, keep = np.unique(S, axis=0, return_index=True)
    return np.sort(keep)


def quadric_decimate(V: np.ndarray, F: np.ndarray, max_faces: int
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Quadric-error decimation to about ``max_faces`` faces with fast_simplification (open3d's
    if that is missing); MeshError if neither is installed."""
    try:
        import fast_simplification
    except ImportError:
        fast_simplification = None
    if fast_simplification is not None:
        v, f = fast_simplification.simplify(np.ascontiguousarray(V, dtype=np.float64),
                                            np.ascontiguousarray(F, dtype=np.int64),
                                            target_reduction=1.0 - max_faces / len(F))
        return np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64)
    try:
        import open3d as o3d
    except ImportError:
        raise MeshError(f"mesh has {len(F)} faces, more than max_faces = {max_faces}; vertex "
                        f"clustering would change its topology and no quadric decimation library "
                        f"is installed: pip install fast_simplification, or raise max_faces "
                        f"(0 = no limit)") from None
    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(V),
                                  o3d.utility.Vector3iVector(F.astype(np.int32)))
    m = m.simplify_quadric_decimation(target_number_of_triangles=int(max_faces))
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.triangles, dtype=np.int64)


def _euler(F: np.ndarray, nv: int) -> int:
    """V - E + F over the vertices used."""
    n_edges = len(edge_table(F, nv)[0]) if stretch.FAST else len(_edge_use(F, nv)[1])
    used = int(np.count_nonzero(np.bincount(F.reshape(-1), minlength=nv)))
    return used - n_edges + len(F)


def largest_component(V: np.ndarray, F: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The component with the largest area, with its vertices renumbered."""
    if not labels.any() and len(F) and F.max() == len(V) - 1 and \
            np.bincount(F.reshape(-1), minlength=len(V)).all():
        return V, F  # one component using every vertex: nothing to drop
    areas = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    F = F[labels == int(np.argmax(np.bincount(labels, weights=areas)))]
    used = np.flatnonzero(np.bincount(F.reshape(-1), minlength=len(V)))  # np.unique(F) without a sort
    remap = np.full(len(V), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return V[used], remap[F]


def _split_pinched_vertices(V: np.ndarray, F: np.ndarray, repairs: dict[str, int]
                            ) -> tuple[np.ndarray, np.ndarray]:
    """Give each fan of faces around a vertex its own vertex (a pinch point, e.g. two parts
    welded where they touch, becomes two coincident vertices): the surface is then a 2-manifold."""
    nf = len(F)
    a = F.reshape(-1)
    if _fan_count(F, len(V)) == int(np.count_nonzero(np.bincount(a, minlength=len(V)))):
        return V.copy(), F.copy()  # one fan per vertex: no pinch
    b = F[:, [1, 2, 0]].reshape(-1)
    corner_a = np.arange(3 * nf)
    corner_b = (np.arange(3 * nf) // 3) * 3 + (np.arange(3 * nf) % 3 + 1) % 3
    key = np.minimum(a, b) * len(V) + np.maximum(a, b)
    order = _stable_argsort(key)
    h1, h2 = order[0::2], order[1::2]  # the two half-edges of each edge (closed manifold edges)
    # corners at the same vertex across an edge are in the same fan
    same_a = np.where(a[h1] == a[h2], corner_a[h2], corner_b[h2])
    same_b = np.where(a[h1] == a[h2], corner_b[h2], corner_a[h2])
    rows = np.concatenate([corner_a[h1], corner_b[h1]])
    cols = np.concatenate([same_a, same_b])
    g = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(3 * nf, 3 * nf))
    n_fans, fan = connected_components(g, directed=False)
    if n_fans == int(np.count_nonzero(np.bincount(a, minlength=len(V)))):
        return V.copy(), F.copy()
    # one vertex per fan; the first fan of each vertex keeps its index
    fan_vertex = np.empty(n_fans, dtype=np.int64)
    fan_vertex[fan] = a
    first = np.full(len(V), -1, dtype=np.int64)
    new_index = np.empty(n_fans, dtype=np.int64)
    extra = []
    for k in np.argsort(fan_vertex, kind="stable"):
        v = fan_vertex[k]
        if first[v] < 0:
            first[v] = k
            new_index[k] = v
        else:
            new_index[k] = len(V) + len(extra)
            extra.append(v)
    repairs["split_vertices"] = len(extra)
    V2 = np.vstack([V, V[np.array(extra, dtype=np.int64)]])
    return V2, new_index[fan].reshape(-1, 3)


def _fan_count(F: np.ndarray, nv: int) -> int:
    """Number of fans of faces around vertices of a closed, consistently wound 2-manifold: the
    cycles of the permutation 'corner -> the same vertex's corner in the face across its
    outgoing edge', counted by pointer doubling (log2 of the largest valence rounds); with
    stretch.FAST by walking the cycles through the edge table (the same count)."""
    if stretch.FAST:
        _, face_edges, edge_faces, boundary, non_manifold, _ = edge_table(F, nv)
        if not boundary and not non_manifold:  # (else: the reference's pairing of half-edges)
            return int(_fan_cycles(face_edges, edge_faces))
    a = F.reshape(-1)
    b = F[:, [1, 2, 0]].reshape(-1)
    key = np.minimum(a, b) * nv + np.maximum(a, b)
    order = _stable_argsort(key)
    del key, b
    twin = np.empty(len(a), dtype=np.int64)
    twin[order[0::2]] = order[1::2]
    twin[order[1::2]] = order[0::2]
    del order
    succ = 3 * (twin // 3) + (twin % 3 + 1) % 3  # the corner at a in the face across a -> b
    del twin
    lab = np.arange(len(a), dtype=np.int64)
    steps = 1
    valence = int(np.bincount(a, minlength=nv).max())
    while steps < valence:
        lab = np.minimum(lab, lab[succ])
        succ = succ[succ]
        steps *= 2
    return int(np.count_nonzero(lab == np.arange(len(a))))


@njit(cache=True)
def _fan_cycles(face_edges, edge_faces):
    """The cycles of 'corner -> the corner after its outgoing edge's twin' (each edge in two
    faces): corner 3 f + k starts the half-edge of face_edges[f, k]."""
    n = 3 * len(face_edges)
    seen = np.zeros(n, dtype=np.bool_)
    cycles = 0
    for c0 in range(n):
        if seen[c0]:
            continue
        cycles += 1
        c = c0
        while not seen[c]:
            seen[c] = True
            f = c // 3
            e = face_edges[f, c % 3]
            g = edge_faces[e, 0] if edge_faces[e, 1] == f else edge_faces[e, 1]
            kk = 0
            while kk < 2 and face_edges[g, kk] != e:
                kk += 1
            c = 3 * g + (kk + 1) % 3
    return cycles


@njit(cache=True)
def _vertex_components(F, nv):
    """Components of the vertex graph of the faces' edges, numbered 0.. in order of their
    smallest vertex (as scipy's connected_components numbers them): union-find by size."""
    parent = np.arange(nv)
    size = np.ones(nv, dtype=np.int64)
    for f in range(len(F)):
        for k in range(3):
            a = find_root(parent, F[f, k])
            b = find_root(parent, F[f, (k + 1) % 3])
            if a != b:
                if size[a] < size[b]:
                    a, b = b, a
                parent[b] = a
                size[a] += size[b]
    label = np.full(nv, -1, dtype=np.int64)
    out = np.empty(nv, dtype=np.int64)
    count = 0
    for v in range(nv):
        r = find_root(parent, v)
        if label[r] < 0:
            label[r] = count
            count += 1
        out[v] = label[r]
    return out


def _check_size(diag: float, params: Params) -> None:
    hi, lo = params["max_object_size"], params["min_object_size"]
    if diag > hi:
        raise MeshError(
            f"object is {diag:.4g} m across (bounding-box diagonal), more than max_object_size = "
            f"{hi:g} m: is the mesh in millimetres? pass --units mm (or cm, in), or raise "
            f"max_object_size")
    if diag < lo:
        raise MeshError(f"object is {diag:.4g} m across, less than min_object_size = {lo:g} m: "
                        f"is the mesh in another unit? set --units, or lower min_object_size")


def face_components(F: np.ndarray, nv: int) -> tuple[int, np.ndarray]:
    """Connected components of faces joined through shared vertices (components of the
    vertex graph of the face edges, numbered 0.. in order of their smallest vertex)."""
    if stretch.FAST:
        vlabel = _vertex_components(np.ascontiguousarray(F, dtype=np.int64), int(nv))
    else:
        a = F.reshape(-1)
        b = F[:, [1, 2, 0]].reshape(-1)
        g = sp.coo_matrix((np.ones(len(a), dtype=np.int32), (a, b)), shape=(nv, nv)).tocsr()
        _, vlabel = connected_components(g, directed=False)
    _, labels = unique_inverse(vlabel[F[:, 0]])
    return int(labels.max()) + 1, labels.reshape(-1)


def unique_inverse(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """np.unique(a, return_inverse=True) of a 1-D integer array, by a stable sort (timsort on
    the runs that meshes' and grids' numbering leaves: half the time of numpy's quicksort)."""
    a = np.asarray(a).reshape(-1)
    order = np.argsort(a, kind="stable")
    s = a[order]
    first = np.empty(len(s), bool)
    first[:1] = True
    first[1:] = s[1:] != s[:-1]
    inv = np.empty(len(a), np.int64)
    inv[order] = np.cumsum(first) - 1
    return s[first], inv


def _unique_rows(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """np.unique(keys, axis=0, return_index=True, return_inverse=True)[1:] for an (N, 3) array,
    by a lexicographic sort (unique rows sort a void dtype, several times slower)."""
    order = np.lexsort((keys[:, 2], keys[:, 1], keys[:, 0]))
    k = keys[order]
    new = np.ones(len(k), dtype=bool)
    new[1:] = np.any(k[1:] != k[:-1], axis=1)
    inv = np.empty(len(k), dtype=np.int64)
    inv[order] = np.cumsum(new) - 1
    return order[new], inv


def _stable_argsort(key: np.ndarray) -> np.ndarray:
    """np.argsort(key, kind="stable") for a 1-D array of non-negative integers: when key and
    index fit together in 63 bits, one np.sort of key << bits | index (about 10 times faster)."""
    n = len(key)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    bits = max(int(n - 1).bit_length(), 1)
    top = int(key.max())
    if top < 0 or int(key.min()) < 0 or top.bit_length() + bits > 63:
        return np.argsort(key, kind="stable")
    packed = (key.astype(np.int64) << bits) | np.arange(n, dtype=np.int64)
    packed.sort()
    return packed & ((1 << bits) - 1)


def _edge_use(F: np.ndarray, nv: int) -> tuple[np.ndarray, np.ndarray]:
    a = F.reshape(-1)
    b = F[:, [1, 2, 0]].reshape(-1)
    key = np.minimum(a, b) * nv + np.maximum(a, b)
    uniq, counts = np.unique(key, return_counts=True)
    return uniq, counts


def _close_and_orient(V: np.ndarray, F: np.ndarray, params: Params, repairs: dict[str, int]) -> np.ndarray:
    """F of a closed, consistently wound 2-manifold with outward normals, or MeshError. Checked
    with one edge sort (stretch.FAST: the edge table); trimesh only fills holes or fixes the
    winding when they need it."""
    if stretch.FAST:
        _, _, _, n_open, n_multi, misoriented = edge_table(F, len(V))
        if n_multi:
            raise MeshError(f"not a 2-manifold: {n_multi} edges are shared by more than two faces")
        return _closed_oriented(V, F, params, repairs, n_open, n_open == 0 and misoriented == 0)
    a = F.reshape(-1)
    b = F[:, [1, 2, 0]].reshape(-1)
    key = np.minimum(a, b) * len(V) + np.maximum(a, b)
    order = _stable_argsort(key)
    k = key[order]
    new = np.ones(len(k), dtype=bool)
    new[1:] = k[1:] != k[:-1]
    counts = np.diff(np.append(np.flatnonzero(new), len(k)))
    if np.any(counts > 2):
        raise MeshError(f"not a 2-manifold: {int(np.sum(counts > 2))} edges are shared by more than "
                        f"two faces")
    n_open = int(np.sum(counts == 1))
    if n_open == 0:
        # closed 2-manifold: the two half-edges of each edge are neighbours in the sort; the
        # winding is consistent when they run in opposite directions
        h1, h2 = order[0::2], order[1::2]
        consistent = bool(np.all(a[h1] != a[h2]))
    else:
        consistent = False
    del a, b, key, order, k, new
    return _closed_oriented(V, F, params, repairs, n_open, consistent)


def _closed_oriented(V: np.ndarray, F: np.ndarray, params: Params, repairs: dict[str, int],
                     n_open: int, consistent: bool) -> np.ndarray:
    """_close_and_orient after its check: trimesh's repairs if needed, then normals outward."""
    if consistent:
        F = F.astype(np.int64, copy=True)
    else:
        F = _close_and_orient_trimesh(V, F, params, repairs, n_open)
    # signed volume: positive when normals point outward (in chunks: bounded temporaries)
    vol = 0.0
    for i in range(0, len(F), 262_144):
        G = F[i:i + 262_144]
        vol += float(np.einsum("ij,ij->", V[G[:, 0]], np.cross(V[G[:, 1]], V[G[:, 2]]))) / 6.0
    if vol < 0:
        F = F[:, ::-1].copy()
        repairs["inverted"] = 1
    return F


def _close_and_orient_trimesh(V: np.ndarray, F: np.ndarray, params: Params,
                              repairs: dict[str, int], n_open: int) -> np.ndarray:
    """Fill holes (when asked) and make the winding consistent, with trimesh."""
    import trimesh

    if n_open:
        if not params["fill_holes"]:
            raise MeshError(f"mesh is open: {n_open} boundary edges; it must be closed "
                            f"(watertight) — pass --fill-holes to try to close small holes")
        tm = trimesh.Trimesh(V, F, process=False)
        trimesh.repair.fill_holes(tm)
        if len(tm.vertices) != len(V):
            raise MeshError(f"mesh is open ({n_open} boundary edges) and hole filling failed")
        _, counts = _edge_use(np.asarray(tm.faces), len(V))
        if np.any(counts != 2):
            raise MeshError(f"mesh is open ({n_open} boundary edges) and hole filling could not "
                            f"close it ({int(np.sum(counts == 1))} boundary edges left)")
        repairs["filled_faces"] = int(len(tm.faces) - len(F))
        F = np.asarray(tm.faces, dtype=np.int64)
    tm = trimesh.Trimesh(V, F, process=False)
    if not tm.is_winding_consistent:
        trimesh.repair.fix_winding(tm)
        repairs["reoriented_faces"] = int(np.sum(np.any(np.asarray(tm.faces) != F, axis=1)))
        if not tm.is_winding_consistent:
            raise MeshError("faces cannot be oriented consistently (non-orientable surface?)")
    return np.asarray(tm.faces, dtype=np.int64)
