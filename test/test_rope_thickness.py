"""A rope that has a thickness (issue 16): a groove 1 mm wide and a 1 mm pinhole cage a rope of no
thickness but not a rope of 2 mm radius; the same bottle without them keeps its cage for both.
The objects are built here (a revolved bottle, a tab on its cap, manifold3d booleans)."""
import math

import manifold3d as mf
import numpy as np
import pytest
import trimesh

from rope_caging.objects.shapes import revolved
from rope_caging.pipeline import plan_mesh

H, R, NECK, CAP = 0.22, 0.033, 0.0125, 0.016
Z_GROOVE, W_GROOVE, D_GROOVE = 0.06, 0.001, 0.003
HOLE_R, Z_HOLE = 0.0005, H + 0.005


def _mf(m):
    return mf.Manifold(mf.Mesh64(vert_properties=np.ascontiguousarray(m.vertices, float),
                                 tri_verts=np.ascontiguousarray(m.faces, np.uint64)))


def bottle(defects: bool) -> trimesh.Trimesh:
    """A bottle with a tab (8 x 2 x 8 mm) on its cap; with ``defects`` a groove (1 mm wide, 3 mm
    deep) around the body and a pinhole (1 mm across) through the tab."""
    def ease(z0, z1, r0, r1):
        z = np.linspace(z0, z1, 100)
        return np.column_stack([r0 + (r1 - r0) * (0.5 - 0.5 * np.cos(np.pi * (z - z0) / (z1 - z0))), z])
    zg = Z_GROOVE + W_GROOVE if defects else Z_GROOVE
    pieces = [np.array([[0, 0], [R, 0]]), np.array([[R, 0], [R, Z_GROOVE]])]
    if defects:
        pieces += [np.array([[R, Z_GROOVE], [R - D_GROOVE, Z_GROOVE]]),
                   np.array([[R - D_GROOVE, Z_GROOVE], [R - D_GROOVE, zg]]),
                   np.array([[R - D_GROOVE, zg], [R, zg]])]
    pieces += [np.array([[R, zg], [R, 0.58 * H]]), ease(0.58 * H, 0.84 * H, R, NECK),
               ease(0.84 * H, 0.90 * H, NECK, CAP), np.array([[CAP, 0.9 * H], [CAP, H]]),
               np.array([[CAP, H], [0, H]])]
    tab = trimesh.creation.box([0.008, 0.002, 0.008])
    tab.apply_translation([0, 0, H + 0.003])
    solid = _mf(revolved(pieces, 12000)) + _mf(tab)
    if defects:
        hole = trimesh.creation.cylinder(radius=HOLE_R, height=0.01, sections=16)
        hole.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [1, 0, 0]))
        hole.apply_translation([0, 0, Z_HOLE])
        solid = solid - _mf(hole)
    out = solid.to_mesh64()
    return trimesh.Trimesh(np.asarray(out.vert_properties[:, :3]), np.asarray(out.tri_verts, np.int64))


def cages(mesh, rho):
    p = plan_mesh(mesh.vertices, mesh.faces, {"cage.rope_radius": rho}, grasps=False)
    return p, [r for r in p.rings if r.cage.kind != "none"]


def _at_groove(r):
    return abs(r.points[:, 2].mean() - (Z_GROOVE + 0.5 * W_GROOVE)) < 0.002 and \
        np.linalg.norm(r.points[:, :2], axis=1).max() < R - 0.5 * D_GROOVE


def _through_hole(r):  # some of its points on the hole's wall (the hole's axis is along y)
    return np.min(np.hypot(r.points[:, 0], r.points[:, 2] - Z_HOLE)) < 1.5 * HOLE_R


@pytest.fixture(scope="module")
def defective():
    return bottle(True)


def test_a_rope_of_no_thickness_is_caged_by_the_groove_and_the_pinhole(defective):
    _, found = cages(defective, 0.0)
    assert any(r.cage.kind == "geometric" and _at_groove(r) for r in found)
    assert any(r.cage.kind == "topological" and _through_hole(r) for r in found)


def test_a_2mm_rope_is_caged_by_neither_but_keeps_the_neck(defective):
    p, found = cages(defective, 0.002)
    assert not any(_at_groove(r) or _through_hole(r) for r in found), \
        [(r.cage.kind, r.length) for r in found]
    assert p.cage_stats["rope_too_thick"] >= 2
    neck = [r for r in found if r.length == pytest.approx(2 * math.pi * NECK, rel=0.03)]
    assert len(neck) == 1 and neck[0].cage.escape_length == pytest.approx(2 * math.pi * CAP, rel=0.03)


@pytest.mark.parametrize("rho", [0.0, 0.002])
def test_without_the_defects_the_bottle_keeps_its_cage_for_either_rope(rho):
    _, found = cages(bottle(False), rho)
    assert [r.cage.kind for r in found] == ["geometric"]
    assert found[0].length == pytest.approx(2 * math.pi * NECK, rel=0.03)
    assert found[0].cage.margin == pytest.approx(2 * math.pi * (CAP - NECK), rel=0.05)
