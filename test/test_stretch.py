"""Stage 'stretch': rings stay on the surface, never lengthen, pass the geodesic certificate, and are
as short as FlipOut's loops (potpourri3d, Sharp & Crane 2020) from the same start."""
import numpy as np
import pytest
import trimesh

from checks import certificate_error, consecutive_share_a_face, ring_location_points
from rope_caging.mesh.field import compute_field
from rope_caging.mesh.prepare import prepare_mesh
from rope_caging.mesh.rings import initial_rings
from rope_caging.objects.shapes import SHAPES
from rope_caging.mesh.stretch import CONVERGED, sleeve_polyline, stretch
from rope_caging.mesh.topology import critical_points


def stretched(shape, faces=3000, **kw):
    m = SHAPES[shape](faces_hint=faces, **kw)
    surf, _ = prepare_mesh(m.vertices, m.faces)
    f = compute_field(surf, np.array([0, 0, 1.0]), 0.002)
    sleeves = initial_rings(surf, f.values, critical_points(surf, f), 20)
    out = []
    for s in sleeves:
        status, res = stretch(surf, s)
        out.append((s, status, res))
    return surf, out


def where_of(a, b, t):
    return [{"vertex": int(x)} if y < 0 else {"edge": [int(x), int(y)], "t": float(z)}
            for x, y, z in zip(a, b, t)]


@pytest.mark.parametrize("shape,kw", [("bottle", {}), ("mug", {}), ("genus2", {}),
                                      ("torus", {"upright": True}), ("chair", {})])
def test_converged_rings_are_certified_on_surface_and_shorter(shape, kw):
    surf, out = stretched(shape, **kw)
    tm = trimesh.Trimesh(surf.vertices, surf.faces, process=False)
    n_conv = 0
    for init, status, res in out:
        if status != CONVERGED:
            continue
        n_conv += 1
        pts, a, b, t = sleeve_polyline(surf, res)
        w = where_of(a, b, t)
        assert np.allclose(ring_location_points(surf.vertices, w), pts, atol=1e-15)
        assert consecutive_share_a_face(surf.faces, w)
        L0 = np.linalg.norm(np.roll(init.points(surf), -1, 0) - init.points(surf), axis=1).sum()
        L = np.linalg.norm(np.roll(pts, -1, 0) - pts, axis=1).sum()
        assert L <= L0 * (1 + 1e-12)
        assert certificate_error(tm, w) < 1e-4
    assert n_conv > 0


def test_sphere_rings_all_collapse():
    _, out = stretched("sphere", faces=1280)
    assert all(status != CONVERGED for _, status, _ in out)


def _vertex_loop(surf, sleeve, values):
    """The lower endpoints of the crossed edges: a closed edge path next to the isocurve."""
    E = surf.edges[sleeve.edges]
    low = np.where(values[E[:, 0]] < values[E[:, 1]], E[:, 0], E[:, 1])
    keep = np.ones(len(low), bool)
    keep[1:] = low[1:] != low[:-1]
    loop = low[keep]
    if len(loop) > 1 and loop[0] == loop[-1]:
        loop = loop[:-1]
    return loop.tolist()


@pytest.mark.parametrize("shape,kw", [("bottle", {}), ("mug", {}), ("torus", {"upright": True}),
                                      ("genus2", {}), ("chair", {})])
def test_lengths_match_flipout_from_the_same_start(shape, kw):
    """Both engines start from the same closed edge path (next to each initial isocurve)."""
    pp = pytest.importorskip("potpourri3d", reason="FlipOut reference needs potpourri3d")
    from rope_caging.mesh.rings import sleeve_from_vertex_loop

    m = SHAPES[shape](faces_hint=3000, **kw)
    surf, _ = prepare_mesh(m.vertices, m.faces)
    f = compute_field(surf, np.array([0, 0, 1.0]), 0.002)
    sleeves = initial_rings(surf, f.values, critical_points(surf, f), 20)
    solver = pp.EdgeFlipGeodesicSolver(surf.vertices, surf.faces)
    ratios = []
    collapsed_theirs: list[float] = []
    for s in sleeves:
        loop = _vertex_loop(surf, s, f.values)
        if len(loop) < 3 or len(set(loop)) != len(loop):
            continue
        path = np.asarray(solver.find_geodesic_loop(loop, max_iterations=100000))
        theirs = np.linalg.norm(np.diff(path, axis=0), axis=1).sum()
        status, res = stretch(surf, sleeve_from_vertex_loop(surf, loop))
        if status != CONVERGED:
            # FlipOut cannot shrink a contractible loop to a point: it stops around one vertex
            d = np.linalg.norm(surf.vertices[:, None, :] - path[None, :, :], axis=2).max(axis=1)
            collapsed_theirs.append(float(d.min() / surf.mean_edge_length))
            continue
        pts = sleeve_polyline(surf, res)[0]
        ratios.append(np.linalg.norm(np.roll(pts, -1, 0) - pts, axis=1).sum() / theirs)
    ratios = np.array(ratios)
    assert len(ratios) >= 3
    assert np.all(np.abs(ratios - 1) <= 0.005), ratios
    assert all(r < 3 for r in collapsed_theirs), collapsed_theirs
