"""Stage 'prepare': welding, cleaning, one object, closed oriented 2-manifold, clear errors."""
import numpy as np
import pytest
import trimesh

from rope_caging.model.errors import MeshError
from rope_caging.model.params import Params
from rope_caging.mesh.prepare import load_mesh, prepare_mesh


def box(size=0.1):
    return trimesh.creation.box(extents=[size] * 3)


def test_weld_split_vertices():
    m = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    V = m.vertices[m.faces.reshape(-1)]  # every face has its own three vertices (OBJ seams)
    F = np.arange(len(V)).reshape(-1, 3)
    surf, info = prepare_mesh(V, F)
    assert info.vertices == len(m.vertices)
    assert info.repairs["welded_vertices"] == len(V) - len(m.vertices)
    assert surf.genus == 0


def test_degenerate_and_duplicate_faces_dropped():
    m = box()
    F = np.vstack([m.faces, m.faces[:2], [[0, 0, 1]]])
    surf, info = prepare_mesh(m.vertices, F)
    assert info.faces == len(m.faces)
    assert info.repairs["degenerate_faces"] == 1 and info.repairs["duplicate_faces"] == 2


def test_inverted_orientation_fixed():
    m = box()
    surf, info = prepare_mesh(m.vertices, m.faces[:, ::-1])
    # outward: signed volume positive
    V, F = surf.vertices, surf.faces
    vol = np.einsum("ij,ij->i", V[F[:, 0]], np.cross(V[F[:, 1]], V[F[:, 2]])).sum() / 6
    assert vol > 0


def test_inconsistent_winding_fixed():
    m = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    F = m.faces.copy()
    F[::7] = F[::7, ::-1]
    surf, _ = prepare_mesh(m.vertices, F)
    assert trimesh.Trimesh(surf.vertices, surf.faces, process=False).is_winding_consistent


def test_open_mesh_error_names_boundary():
    m = box()
    with pytest.raises(MeshError, match="open.*boundary edges"):
        prepare_mesh(m.vertices, m.faces[:-1])


def test_open_mesh_filled_on_request():
    m = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    surf, info = prepare_mesh(m.vertices, m.faces[1:], Params({"fill_holes": True}))
    assert info.faces == len(m.faces) and info.repairs["filled_faces"] == 1


def test_non_manifold_edge_error():
    m = box()
    V = np.vstack([m.vertices, [[0.3, 0.3, 0.3]]])
    e = m.faces[0][:2]
    F = np.vstack([m.faces, [[e[0], e[1], len(V) - 1]]])
    with pytest.raises(MeshError, match="more than\\s+two faces|2-manifold"):
        prepare_mesh(V, F)


def test_several_components_largest_kept_or_refused():
    a = trimesh.creation.icosphere(radius=0.05)
    b = trimesh.creation.icosphere(radius=0.02)
    b.apply_translation([0.2, 0, 0])
    both = trimesh.util.concatenate([a, b])
    surf, info = prepare_mesh(both.vertices, both.faces)
    assert info.components == 2 and info.vertices == len(a.vertices)
    assert np.allclose(surf.vertices.mean(axis=0), 0, atol=1e-9)
    with pytest.raises(MeshError, match="2 connected components"):
        prepare_mesh(both.vertices, both.faces, Params({"component": "error"}))


def test_millimetres_refused_with_hint_and_accepted_with_units():
    m = box(100.0)  # a 10 cm box written in millimetres
    with pytest.raises(MeshError, match="millimetres.*--units mm"):
        prepare_mesh(m.vertices, m.faces)
    surf, info = prepare_mesh(m.vertices, m.faces, Params({"mesh_units": "mm"}))
    assert info.bbox_diagonal == pytest.approx(0.1 * np.sqrt(3))


@pytest.mark.parametrize("V,F,msg", [
    (np.zeros((0, 3)), np.zeros((0, 3), int), "non-empty"),
    (np.array([[0, 0, 0], [1, 0, 0], [np.nan, 0, 0]]) * 0.1, np.array([[0, 1, 2]]), "NaN"),
    (np.eye(3) * 0.1, np.array([[0, 1, 5]]), "out of range"),
])
def test_bad_arrays(V, F, msg):
    with pytest.raises(MeshError, match=msg):
        prepare_mesh(V, F)


def test_textured_obj_loads_without_image(tmp_path):
    m = trimesh.creation.icosphere(subdivisions=1, radius=0.05)
    lines = ["mtllib mat.mtl", "usemtl skin"]
    lines += [f"v {x} {y} {z}" for x, y, z in m.vertices[m.faces.reshape(-1)]]
    lines += [f"vt {u} {u}" for u in np.linspace(0, 1, 3 * len(m.faces))]
    lines += [f"f {3*i+1}/{3*i+1} {3*i+2}/{3*i+2} {3*i+3}/{3*i+3}" for i in range(len(m.faces))]
    (tmp_path / "obj.obj").write_text("\n".join(lines) + "\n")
    (tmp_path / "mat.mtl").write_text("newmtl skin\nmap_Kd missing_texture.png\n")
    V, F = load_mesh(tmp_path / "obj.obj")
    surf, info = prepare_mesh(V, F)
    assert info.vertices == len(m.vertices) and surf.genus == 0


def test_unreadable_files(tmp_path):
    with pytest.raises(MeshError, match="not found"):
        load_mesh(tmp_path / "nope.ply")
    bad = tmp_path / "bad.stl"
    bad.write_bytes(b"\x00\x01garbage")
    with pytest.raises(MeshError):
        load_mesh(bad)


def test_pinched_vertex_is_split():
    # two spheres welded where they touch: a non-manifold vertex; each part gets its own copy
    a = trimesh.creation.icosphere(subdivisions=1, radius=0.05)
    b = trimesh.creation.icosphere(subdivisions=1, radius=0.03)
    top = int(np.argmax(a.vertices[:, 2]))
    b.apply_translation(a.vertices[top] - b.vertices[int(np.argmin(b.vertices[:, 2]))])
    both = trimesh.util.concatenate([a, b])
    surf, info = prepare_mesh(both.vertices, both.faces)
    assert info.repairs["split_vertices"] == 1 and info.repairs["dropped_components"] == 1
    assert surf.genus == 0 and info.vertices == len(a.vertices)
    with pytest.raises(MeshError, match="touching at single vertices"):
        prepare_mesh(both.vertices, both.faces, Params({"component": "error"}))


def test_collinear_face_is_kept_with_a_borrowed_normal():
    m = trimesh.creation.box(extents=[0.1, 0.1, 0.1])
    F = m.faces.tolist()
    a, b, c = F[0]
    nb = next(i for i, f in enumerate(F) if i != 0 and {a, b} <= set(f))
    d = next(x for x in F[nb] if x not in (a, b))
    V = np.vstack([m.vertices, (m.vertices[a] + m.vertices[b]) / 2])
    mid = len(V) - 1
    # (a, mid, b) has three collinear corners; the neighbour (b, a, d) is split at mid
    F = [f for i, f in enumerate(F) if i != nb] + [[a, mid, b], [b, mid, d], [mid, a, d]]
    surf, info = prepare_mesh(V, np.array(F))
    assert info.faces == 14 and surf.genus == 0
    flat = surf.face_areas == 0
    assert flat.sum() == 1
    assert np.all(np.isfinite(surf.face_normals))
    assert np.allclose(np.linalg.norm(surf.face_normals, axis=1), 1)


# --- the face budget (max_faces): the full input is checked before it is decimated -----------

def _sphere(subdivisions=4, radius=0.05, at=(0.0, 0.0, 0.0)):
    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    m.apply_translation(at)
    return m


def _error(V, F, **params):
    with pytest.raises(MeshError) as e:
        prepare_mesh(V, F, Params(params))
    return str(e.value)


def _closed_outward(V, F):
    """Every edge is used once in each direction and the signed volume is positive."""
    half = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    directed = {tuple(h) for h in half.tolist()}
    vol = np.einsum("ij,ij->i", V[F[:, 0]], np.cross(V[F[:, 1]], V[F[:, 2]])).sum() / 6
    return len(directed) == len(half) and all((b, a) in directed for a, b in directed) and vol > 0


def _two_touching_spheres():
    a, b = _sphere(3, 0.05), _sphere(3, 0.03)
    top = int(np.argmax(a.vertices[:, 2]))
    b.apply_translation(a.vertices[top] - b.vertices[int(np.argmin(b.vertices[:, 2]))])
    return trimesh.util.concatenate([a, b])


BAD_INPUTS = {
    "open": lambda: (_sphere().vertices, _sphere().faces[1:], {}),
    "non-manifold edge": lambda: (np.vstack([_sphere().vertices, [[0.3, 0.3, 0.3]]]),
                                  np.vstack([_sphere().faces, [[*_sphere().faces[0][:2],
                                                                len(_sphere().vertices)]]]), {}),
    "two components": lambda: (trimesh.util.concatenate([_sphere(), _sphere(3, 0.02, (0.2, 0, 0))]).vertices,
                               trimesh.util.concatenate([_sphere(), _sphere(3, 0.02, (0.2, 0, 0))]).faces,
                               {"component": "error"}),
    "pinched": lambda: (_two_touching_spheres().vertices, _two_touching_spheres().faces,
                        {"component": "error"}),
}


@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_face_budget_refuses_exactly_what_is_refused_without_it(case):
    V, F, extra = BAD_INPUTS[case]()
    assert len(F) > 1000
    assert _error(V, F, max_faces=1000, **extra) == _error(V, F, max_faces=0, **extra)


def test_face_budget_repairs_the_full_input_then_decimates():
    m = _sphere()
    cases = [
        (m.vertices, m.faces[1:], {"fill_holes": True}, "filled_faces", 1),
        (m.vertices, np.where(np.arange(len(m.faces))[:, None] % 7 == 0, m.faces[:, ::-1], m.faces),
         {}, "reoriented_faces", None),
        (m.vertices, m.faces[:, ::-1], {}, "inverted", 1),
        (_two_touching_spheres().vertices, _two_touching_spheres().faces, {}, "split_vertices", 1),
    ]
    for V, F, extra, repair, count in cases:
        _, whole = prepare_mesh(V, F, Params({**extra, "max_faces": 0}))
        surf, info = prepare_mesh(V, F, Params({**extra, "max_faces": 1000}))
        assert info.repairs[repair] == whole.repairs[repair] and (count is None or
                                                                  whole.repairs[repair] == count)
        assert info.faces <= 1000 and info.repairs["decimated_faces"] > 0 and surf.genus == 0
        assert _closed_outward(surf.vertices, surf.faces)
        assert info.components == whole.components


def _open_result(V, F, budget, shift=0.0):
    return V, F[1:]


def _two_pieces(V, F, budget):
    return np.vstack([V, V + [1.0, 0, 0]]), np.vstack([F, F + len(V)])


@pytest.mark.parametrize("quadric", [_open_result, _two_pieces])
def test_face_budget_plans_the_whole_mesh_when_every_decimation_changes_it(monkeypatch, quadric):
    from rope_caging.mesh import prepare

    m = _sphere()
    monkeypatch.setattr(prepare, "cluster_vertices", _open_result)
    monkeypatch.setattr(prepare, "quadric_decimate", quadric)
    surf, info = prepare_mesh(m.vertices, m.faces, Params({"max_faces": 1000}))
    assert info.faces == len(m.faces) and info.repairs["decimation_refused"] == 1
    assert "decimated_faces" not in info.repairs and _closed_outward(surf.vertices, surf.faces)


def test_unique_inverse_is_numpys():
    from rope_caging.mesh.prepare import unique_inverse

    rng = np.random.default_rng(3)
    for a in (rng.integers(0, 50, 1000), np.repeat(rng.integers(-9, 9, 40), 7), np.zeros(0, int),
              np.arange(100)[::-1]):
        u, inv = np.unique(a, return_inverse=True)
        got = unique_inverse(a)
        assert np.array_equal(got[0], u) and np.array_equal(got[1], inv.reshape(-1))
