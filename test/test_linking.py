"""Topological cages (DESIGN §6): linking numbers with a basis of H1 of the solid.

The planner counts signed crossings in a projection; the checks here use the exact Gauss
solid-angle sum (checks.gauss_linking) and loops built from the shapes' analytic descriptions."""
import math

import numpy as np
import pytest
import trimesh

from checks import core_loops, gauss_linking, polyline_inside
from rope_caging.cage.linking import is_linked, linking_number, ring_linking, solid_basis
from rope_caging.mesh.prepare import prepare_mesh
from rope_caging.objects.shapes import SHAPES, genus3, sphere, torus


def circle(center, u, v, r, n=90, phase=0.0):
    a = np.linspace(0.0, 2 * math.pi, n, endpoint=False) + phase
    return np.asarray(center) + r * (np.cos(a)[:, None] * np.asarray(u) + np.sin(a)[:, None] * np.asarray(v))


def torus_knot(p, q, R=2.0, r=0.5, n=600):
    t = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    rho = R + r * np.cos(q * t)
    return np.column_stack([rho * np.cos(p * t), rho * np.sin(p * t), r * np.sin(q * t)])


def test_two_interlocked_rings_are_linked_once_with_the_gauss_sign():
    a = circle([0, 0, 0], [1, 0, 0], [0, 1, 0], 1.0)
    b = circle([1, 0, 0], [1, 0, 0], [0, 0, 1], 1.0)
    ref = gauss_linking(a, b)
    assert abs(abs(ref) - 1) < 1e-9
    assert linking_number(a, b) == round(ref)
    assert linking_number(b, a) == round(gauss_linking(b, a))
    assert linking_number(a, b[::-1]) == -round(ref)
    # pulled apart: not linked, whatever the overlap of the bounding boxes
    assert linking_number(a, b + [2.5, 0, 0]) == 0
    assert linking_number(a, b + [1.5, 0.0, 0.0]) == round(gauss_linking(a, b + [1.5, 0, 0])) == 0


@pytest.mark.parametrize("p,q", [(1, 3), (2, 3), (3, 2), (1, -4), (5, 1)])
def test_torus_knots_wind_around_the_core(p, q):
    core = circle([0, 0, 0], [1, 0, 0], [0, 1, 0], 2.0, n=120)
    k = torus_knot(p, q)
    assert linking_number(k, core) == round(gauss_linking(k, core))
    assert abs(linking_number(k, core)) == abs(q)
    # a small circle around the tube (a meridian) links the knot p times
    mer = circle([2.0, 0, 0], [1, 0, 0], [0, 0, 1], 0.8, phase=0.1)
    assert linking_number(mer, k) == round(gauss_linking(mer, k))
    assert abs(linking_number(mer, k)) == abs(p)


def test_random_polygons_agree_with_the_solid_angle_sum():
    rng = np.random.default_rng(7)
    for _ in range(25):
        # closed random walks (the last step returns to the start)
        a = np.cumsum(rng.normal(size=(41, 3)), axis=0)
        a = (a - np.linspace(0, 1, 41)[:, None] * (a[-1] - a[0]))[:-1]
        b = np.cumsum(rng.normal(size=(31, 3)), axis=0)
        b = (b - np.linspace(0, 1, 31)[:, None] * (b[-1] - b[0]))[:-1] + rng.normal(size=3)
        ref = gauss_linking(a, b)
        assert abs(ref - round(ref)) < 1e-6
        assert linking_number(a, b) == round(ref)


def _vertex_loops_of_torus(mesh):
    """Meridian, inner and outer equator of a flat trimesh torus as mesh-vertex loops."""
    V = mesh.vertices
    c = np.asarray(mesh.metadata["center"])
    d = V - c
    theta = np.arctan2(d[:, 1], d[:, 0])
    rho = np.hypot(d[:, 0], d[:, 1])
    phi = np.arctan2(d[:, 2], rho - mesh.metadata["R"])
    th0 = theta[np.argmin(np.abs(theta - 0.3))]
    mer = np.flatnonzero(np.abs(theta - th0) < 1e-9)
    mer = mer[np.argsort(phi[mer])]
    inner = np.flatnonzero(rho < rho.min() + 1e-9)
    inner = inner[np.argsort(theta[inner])]
    outer = np.flatnonzero(rho > rho.max() - 1e-9)
    outer = outer[np.argsort(theta[outer])]
    return mer, inner, outer


def test_torus_meridian_is_linked_and_its_equators_are_not():
    m = torus(faces_hint=3000)
    surf, _ = prepare_mesh(m.vertices, m.faces)
    basis = solid_basis(surf)
    assert basis.verified and len(basis.loops) == 2
    core = core_loops(m.metadata)[0]
    mesh = trimesh.Trimesh(surf.vertices, surf.faces, process=False)
    for want, loop in zip((1, 0, 0), _vertex_loops_of_torus(trimesh.Trimesh(surf.vertices, surf.faces,
                                                                           process=False, metadata=m.metadata))):
        assert len(loop) >= 8
        pts = surf.vertices[loop]
        assert abs(gauss_linking(pts, core)) == pytest.approx(want, abs=1e-6)
        lk = ring_linking(surf, pts, -mesh.vertex_normals[loop], basis)
        assert is_linked(lk) == bool(want)
    # the basis loops themselves are strictly inside the solid
    for loop in basis.loops:
        assert polyline_inside(surf.vertices, surf.faces, loop)


def test_genus0_has_no_basis_and_nothing_is_linked():
    m = sphere(faces_hint=1280)
    surf, _ = prepare_mesh(m.vertices, m.faces)
    basis = solid_basis(surf)
    assert basis.loops == ()
    eq = np.flatnonzero(np.abs(surf.vertices[:, 2] - np.median(surf.vertices[:, 2])) < 1e-3)
    lk = ring_linking(surf, surf.vertices[eq], -surf.vertex_normals[eq], basis)
    assert lk.shape == (0,) and not is_linked(lk)


@pytest.mark.parametrize("shape,kw", [("torus", {}), ("torus", {"upright": True}), ("genus2", {}),
                                      ("genus2", {"upright": False}), ("genus3", {}),
                                      ("genus3", {"upright": False}), ("mug", {})])
def test_solid_basis_is_inside_and_spans_h1_of_the_solid(shape, kw):
    m = SHAPES[shape](faces_hint=3000, **kw)
    surf, _ = prepare_mesh(m.vertices, m.faces)
    g = m.metadata["genus"]
    basis = solid_basis(surf)
    assert basis.verified and len(basis.loops) == 2 * g
    for loop in basis.loops:
        assert polyline_inside(surf.vertices, surf.faces, loop)
    cores = core_loops(m.metadata)
    assert len(cores) == g
    # the surface loops of the basis: their linking numbers with the analytic cores (their
    # classes in H1 of the complement) have rank g, as for any basis of H1(surface)
    M = np.array([[gauss_linking(surf.vertices[v], c) for c in cores] for v in basis.vertex_loops])
    assert np.allclose(M, np.round(M), atol=1e-6)
    assert np.linalg.matrix_rank(np.round(M)) == g
    # end to end: the planner calls a surface loop linked exactly when the analytic truth does,
    # and its numbers are the exact Gauss integrals with the pushed loops
    for v, row in zip(basis.vertex_loops, np.round(M)):
        pts = surf.vertices[v]
        lk = ring_linking(surf, pts, -surf.vertex_normals[v], basis)
        assert is_linked(lk) == bool(np.any(row != 0))
        eps = 0.01 * basis.depth
        ref = [round(gauss_linking(pts + eps * surf.vertex_normals[v], b)) for b in basis.loops]
        assert lk.tolist() == ref


def test_thin_plate_basis_stays_inside():
    # a 1.5 mm plate with 6 mm triangles: a push by a fraction of the edge length alone would
    # come out on the far side
    m = genus3(faces_hint=1500, thickness=0.0015, upright=False)
    surf, _ = prepare_mesh(m.vertices, m.faces)
    assert surf.mean_edge_length > 3 * 0.0015
    basis = solid_basis(surf)
    assert basis.verified and len(basis.loops) == 6
    for loop in basis.loops:
        assert polyline_inside(surf.vertices, surf.faces, loop)
    cores = core_loops(m.metadata)
    for v in basis.vertex_loops:
        pts = surf.vertices[v]
        ref = [round(gauss_linking(pts, c)) for c in cores]
        lk = ring_linking(surf, pts, -surf.vertex_normals[v], basis)
        assert is_linked(lk) == any(ref)


def test_without_a_valid_push_nothing_is_called_linked(monkeypatch):
    """The conservative answer: no verified basis, no seeds, no ring certified as linked."""
    import rope_caging.cage.linking as linking
    from rope_caging.pipeline import plan_mesh

    monkeypatch.setattr(linking, "push_inward", lambda *a, **k: None)
    m = torus(faces_hint=2000)
    plan = plan_mesh(m.vertices, m.faces, {"cage.keep_all": True}, up=[1.0, 0.0, 0.0],
                     grasps=False)
    assert plan.stats["homology_seeds"] == 0
    assert any("no verified homology basis" in msg for msg in plan.messages)
    surf, _ = prepare_mesh(m.vertices, m.faces)
    basis = solid_basis(surf)
    assert not basis.verified and basis.loops == ()
    assert plan.rings
    # the cage stage does not guess: a non-separating ring's linking is unknown, so it is no cage
    assert all(r.cage.kind != "topological" for r in plan.rings)
    assert all(r.cage.reason in ("unclassified", "duplicate_family")
               for r in plan.rings if not r.separating)
    assert not plan_mesh(m.vertices, m.faces, up=[1.0, 0.0, 0.0], grasps=False).rings


def _push_reference(V, F, g, base, direc, cap, face, rounds):
    """linking._push_polyline as first written: every segment tested in every round."""
    from rope_caging.cage.linking import _first_hit

    k = len(base)
    d = cap.astype(float).copy()
    for i in range(k):
        if face[i] >= 0:
            reach = 2.5 * cap[i]
            t = _first_hit(V, F, g.origin, g.cell, g.dims, g.ptr, g.ids, base[i].copy(),
                           base[i] - reach * direc[i], face[i])
            d[i] = min(cap[i], 0.4 * t * reach)
            if d[i] <= 0.0:
                return None, False
    for i in range(k):
        if face[i] < 0:
            d[i] = min(d[i], d[(i - 1) % k], d[(i + 1) % k])
    for _ in range(rounds):
        P = base - d[:, None] * direc
        bad = np.zeros(k, bool)
        for i in range(k):
            j = (i + 1) % k
            if _first_hit(V, F, g.origin, g.cell, g.dims, g.ptr, g.ids, P[i], P[j], -1) <= 1.0:
                bad[i] = bad[j] = True
        if not bad.any():
            return P, True
        d[bad] *= 0.5
    return P, False


def test_pushes_retest_only_moved_segments_and_agree_with_testing_all():
    """_push_polyline tests again only the segments with a halved end; its points and verdicts
    equal the every-segment-every-round definition, on loops that push and loops that do not
    (a deep push fraction makes segments cross)."""
    from rope_caging.cage.homology import homology_loops
    from rope_caging.cage import linking as LK

    surface, _ = prepare_mesh(*(lambda m: (m.vertices, m.faces))(genus3()))
    loops = [lp.vertices for lp in homology_loops(surface)]
    g = surface.face_grid
    seen = set()
    for loop in loops:
        for fraction in (0.25, 3.0, 12.0):
            base, direc, face, edges = LK._route(surface, loop)
            tri = surface.vertices[surface.faces]
            fmin = np.linalg.norm(tri - np.roll(tri, -1, axis=1), axis=2).min(axis=1)
            ef = surface.edge_faces[np.maximum(edges, 0)]
            cap = np.where(face >= 0, fraction * fmin[np.maximum(face, 0)],
                           fraction * np.minimum(fmin[ef[:, 0]], fmin[ef[:, 1]]))
            for rounds in (1, 3, 14):
                P, d, ok = LK._push_polyline(surface.vertices, surface.faces, g.origin, g.cell,
                                             g.dims, g.ptr, g.ids, base, direc, cap, face, rounds)
                want, ok_want = _push_reference(surface.vertices, surface.faces, g, base, direc,
                                                cap, face, rounds)
                assert ok == ok_want
                if want is not None:
                    assert np.array_equal(P, want)
                seen.add(ok)
    assert seen == {True, False}
