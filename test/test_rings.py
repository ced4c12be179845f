"""Stage 'initial rings': isovalues of eq. (1)-(2), isocurve loops on edges, one ring per Reeb arc."""
import numpy as np
import pytest

from rope_caging.mesh.field import compute_field
from rope_caging.mesh.prepare import prepare_mesh
from rope_caging.mesh.rings import initial_rings, isocurve_sleeves, isovalues
from rope_caging.objects.shapes import SHAPES
from rope_caging.mesh.topology import critical_points


def test_isovalues_follow_eq_1_and_2():
    k, g = 4, 10.0
    crit = np.array([0.5, 1.0, 5.5, 9.0, 10.0])
    vals = isovalues(g, crit, k)
    uniform = [2.0, 4.0, 6.0, 8.0]
    # no uniform isovalue in (0, .5), (.5, 1) -> midpoints .25, .75 (the paper's floor test agrees);
    # (9, 10): the floor test says 4 != 5, but no isovalue lies between: midpoint 9.5 too
    assert np.allclose(vals, sorted(uniform + [0.25, 0.75, 9.5]))


@pytest.mark.parametrize("shape", ["mug", "genus2", "chair"])
def test_isocurves_are_closed_loops_on_edges(shape):
    m = SHAPES[shape](faces_hint=3000)
    surf, _ = prepare_mesh(m.vertices, m.faces)
    f = compute_field(surf, np.array([0, 0, 1.0]), 0.002)
    c = 0.37 * f.g_max
    sleeves = isocurve_sleeves(surf, f.values, c)
    assert sleeves
    E, F = surf.edges, surf.faces
    crossed = 0
    for s in sleeves:
        va, vb = f.values[E[s.edges, 0]], f.values[E[s.edges, 1]]
        assert np.all((s.t > 0) & (s.t < 1))
        assert np.allclose((1 - s.t) * va + s.t * vb, s.isovalue, atol=1e-12)
        # face i holds crossings i and i+1 (closed loop)
        nxt = np.roll(s.edges, -1)
        for f_, e1, e2 in zip(s.faces, s.edges, nxt):
            fv = set(F[f_].tolist())
            assert set(E[e1].tolist()) <= fv and set(E[e2].tolist()) <= fv
        crossed += len(s.edges)
    below = f.values < sleeves[0].isovalue
    assert crossed == int(np.sum(below[E[:, 0]] != below[E[:, 1]]))


@pytest.mark.parametrize("shape", ["genus2", "chair", "mug"])
def test_every_reeb_arc_gets_a_ring(shape):
    m = SHAPES[shape](faces_hint=3000)
    surf, _ = prepare_mesh(m.vertices, m.faces)
    f = compute_field(surf, np.array([0, 0, 1.0]), 0.002)
    cps = critical_points(surf, f)
    assert cps, "no critical point: nothing to check"  # the loop below would check nothing
    rings = initial_rings(surf, f.values, cps, 50)
    levels = np.array(sorted({r.isovalue for r in rings}))
    cv = np.unique([0.0] + [c.value for c in cps])
    cv = cv[np.concatenate([[True], np.diff(cv) > 1e-9 * f.g_max])]  # tied values: one level
    assert len(cv) >= 2
    for lo, hi in zip(cv[:-1], cv[1:]):
        assert np.any((levels > lo) & (levels < hi)), (lo, hi)
