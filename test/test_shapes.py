"""Properties every built-in shape promises: closed, oriented, one piece, right genus, on z = 0."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from rope_caging.objects import shapes
from rope_caging.objects.shapes import SHAPES

GENUS = {"bottle": 0, "mug": 1, "torus": 1, "genus2": 2, "genus3": 3, "chair": 0, "sphere": 0,
         "ellipsoid": 0}


VARIANTS = [(name, {}) for name in sorted(SHAPES)] + [
    ("torus", {"upright": True}), ("genus2", {"upright": False}), ("genus3", {"upright": False})]


@pytest.fixture(scope="module", params=VARIANTS, ids=lambda p: p[0] + "".join(f"-{k}={v}" for k, v in p[1].items()))
def built(request) -> tuple[str, trimesh.Trimesh]:
    name, kwargs = request.param
    return name, SHAPES[name](faces_hint=3000, **kwargs)


def test_every_shape_listed():
    assert set(SHAPES) == set(GENUS)


def test_closed_oriented_single_component(built):
    name, m = built
    assert m.is_watertight, name
    assert m.is_winding_consistent, name
    assert m.volume > 0, name
    assert m.body_count == 1, name
    # welded: no two vertices at the same place
    assert len(np.unique(np.round(m.vertices, 10), axis=0)) == len(m.vertices), name
    # no degenerate faces that a prepare step would drop (and so open the mesh)
    assert m.area_faces.min() > 0, name
    # outward: the face normals point away from the centroid on average
    out = np.einsum("ij,ij->i", m.face_normals, m.triangles_center - m.center_mass)
    assert np.sum(m.area_faces * out) > 0, name


def test_genus_from_euler_number(built):
    name, m = built
    assert m.euler_number == 2 - 2 * GENUS[name], name
    assert m.metadata["genus"] == GENUS[name]


def test_stands_on_ground_plane(built):
    name, m = built
    assert m.vertices[:, 2].min() == 0.0, name
    # real-object sizes: a few centimetres to a metre
    assert 0.02 < m.extents.max() < 1.5, name


def _ground_complex(m: trimesh.Trimesh) -> tuple[int, int]:
    """(components, Euler characteristic) of the subcomplex spanned by the vertices at z = 0."""
    on = m.vertices[:, 2] == 0.0
    verts = np.flatnonzero(on)
    edges = m.edges_unique[on[m.edges_unique].all(axis=1)]
    faces = m.faces[on[m.faces].all(axis=1)]
    graph = trimesh.graph.connected_components(edges, nodes=verts, min_len=1)
    return len(graph), len(verts) - len(edges) + len(faces)


def test_ground_metadata_matches_mesh(built):
    name, m = built
    regions, euler = _ground_complex(m)
    assert regions == m.metadata["ground_regions"], name
    assert euler == m.metadata["ground_euler"], name


@pytest.mark.parametrize("name", sorted(SHAPES))
def test_face_count_follows_resolution(name):
    small = SHAPES[name](faces_hint=1200)
    large = SHAPES[name](faces_hint=12000)
    assert len(large.faces) > 3 * len(small.faces), name
    for hint, m in ((1200, small), (12000, large)):
        assert hint / 2.5 < len(m.faces) < hint * 2.5, (name, hint, len(m.faces))


@pytest.mark.parametrize("faces_hint", [1500, 8000])
def test_bottle_neck_is_narrowest_section(faces_hint):
    m = shapes.bottle(faces_hint=faces_hint)
    nz, nr = m.metadata["neck_z"], m.metadata["neck_radius"]
    h = m.metadata["height"]
    assert 0.5 * h < nz < h

    def max_radius(z: float) -> float:
        sec = m.section(plane_origin=[0, 0, z], plane_normal=[0, 0, 1])
        return float(np.linalg.norm(sec.vertices[:, :2], axis=1).max())

    # the polygonal neck section is inscribed in the circle of radius neck_radius
    assert max_radius(nz) == pytest.approx(nr, rel=1e-6)
    zs = np.linspace(0.01 * h, 0.99 * h, 60)
    radii = np.array([max_radius(z) for z in zs])
    assert radii.min() >= nr * (1 - 1e-9)
    # a waist: strictly wider a little below and a little above the neck
    assert max_radius(nz - 0.05 * h) > 1.1 * nr
    assert max_radius(nz + 0.05 * h) > 1.1 * nr


def _winding_number(m: trimesh.Trimesh, p: np.ndarray) -> float:
    """Sum of the faces' signed solid angles seen from p, over 4 pi: 1 inside, 0 outside."""
    a, b, c = (m.vertices[m.faces[:, i]] - p for i in range(3))
    la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
    num = np.einsum("ij,ij->i", a, np.cross(b, c))
    den = (la * lb * lc + np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", b, c) * la
           + np.einsum("ij,ij->i", c, a) * lb)
    return float(np.sum(2.0 * np.arctan2(num, den)) / (4.0 * np.pi))


def test_mug_handle_metadata_is_on_the_handle():
    m = shapes.mug(faces_hint=4000)
    c = np.array(m.metadata["handle_outer"])
    r = m.metadata["handle_tube"]
    # the handle's far tube centre is inside the solid, a tube radius from the surface
    assert _winding_number(m, c) == pytest.approx(1.0, abs=1e-6)
    assert np.linalg.norm(m.vertices - c, axis=1).min() == pytest.approx(r, rel=1e-3)
    assert m.bounds[1, 0] == pytest.approx(c[0] + r, rel=1e-3)
    # the hole of the handle (between tube and cup wall) is outside the solid
    hole = c - [0.5 * m.metadata["handle_radius"], 0.0, 0.0]
    assert _winding_number(m, hole) == pytest.approx(0.0, abs=1e-6)
    # and so is the cavity of the cup
    assert _winding_number(m, np.array([0.0, 0.0, 0.8 * m.metadata["height"]])) == \
        pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("upright", [False, True])
def test_torus_dimensions(upright):
    m = shapes.torus(R=0.05, r=0.01, faces_hint=4000, upright=upright)
    thin, wide = (1, 2) if upright else (2, 1)
    assert m.extents[thin] == pytest.approx(0.02, rel=1e-9)
    assert m.extents[wide] == pytest.approx(0.12, rel=1e-9)
    center = np.array(m.metadata["center"])
    # every vertex lies on the tube: distance r from the core circle around the centre
    p = m.vertices - center
    axis = np.array([0.0, 1.0, 0.0]) if upright else np.array([0.0, 0.0, 1.0])
    along = p @ axis
    radial = np.linalg.norm(p - np.outer(along, axis), axis=1)
    assert np.allclose(np.hypot(radial - 0.05, along), 0.01, atol=1e-12)


@pytest.mark.parametrize("name", ["genus2", "genus3"])
@pytest.mark.parametrize("upright", [False, True])
def test_hole_centres_are_outside_the_solid(name, upright):
    m = SHAPES[name](faces_hint=3000, upright=upright)
    centres = np.array(m.metadata["hole_centers"])
    assert len(centres) == m.metadata["genus"]
    for c in centres:
        assert _winding_number(m, c) == pytest.approx(0.0, abs=1e-6)
    # the bar (or fused tubes) between neighbouring holes is solid
    for a, b in zip(centres[:-1], centres[1:]):
        assert _winding_number(m, 0.5 * (a + b)) == pytest.approx(1.0, abs=1e-6)
    assert m.metadata["upright"] == upright


def test_bad_dimensions_rejected():
    with pytest.raises(ValueError):
        shapes.bottle(neck_radius=0.02, cap_radius=0.015)
    with pytest.raises(ValueError):
        shapes.torus(R=0.01, r=0.02)
