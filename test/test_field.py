"""Stage 'field': sources, Bellman optimality of the distances, no spurious minima, total order."""
import numpy as np
import pytest

from rope_caging.mesh.field import compute_field
from rope_caging.mesh.prepare import prepare_mesh
from rope_caging.objects.shapes import SHAPES


@pytest.mark.parametrize("shape", ["bottle", "mug", "chair", "torus"])
def test_field_is_a_geodesic_edge_distance(shape):
    m = SHAPES[shape](faces_hint=3000)
    surf, _ = prepare_mesh(m.vertices, m.faces)
    up = np.array([0.0, 0.0, 1.0])
    f = compute_field(surf, up, 0.002)
    V, E = surf.vertices, surf.edges
    h = V @ up
    assert set(f.sources.tolist()) == set(np.flatnonzero(h <= h.min() + 0.002).tolist())
    assert np.all(f.values[f.sources] == 0)
    # Bellman certificate: value(v) = min over neighbours (value(u) + |uv|) away from the sources
    w = np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)
    best = np.full(len(V), np.inf)
    np.minimum.at(best, E[:, 0], f.values[E[:, 1]] + w)
    np.minimum.at(best, E[:, 1], f.values[E[:, 0]] + w)
    src = np.zeros(len(V), bool)
    src[f.sources] = True
    assert np.allclose(f.values[~src], best[~src], rtol=1e-12, atol=1e-15)
    # no local minimum outside the sources: some neighbour is strictly lower in the total order
    lower = np.zeros(len(V), bool)
    o = f.order
    lower[E[:, 0][o[E[:, 1]] < o[E[:, 0]]]] = True
    lower[E[:, 1][o[E[:, 0]] < o[E[:, 1]]]] = True
    assert lower[~src].all()
    # the total order sorts by (value, index)
    perm = np.argsort(o)
    assert np.all(np.diff(f.values[perm]) >= 0)
    ties = np.diff(f.values[perm]) == 0
    assert np.all(np.diff(perm)[ties] > 0)


def test_ground_topology_counts_patches_and_rims():
    chair = SHAPES["chair"](faces_hint=3000)
    surf, _ = prepare_mesh(chair.vertices, chair.faces)
    f = compute_field(surf, np.array([0, 0, 1.0]), 0.002)
    assert (f.ground_regions, f.ground_euler) == (4, 4)  # four disk-shaped feet
    torus = SHAPES["torus"](faces_hint=3000)  # lying flat: the ground is a ring
    surf, _ = prepare_mesh(torus.vertices, torus.faces)
    f = compute_field(surf, np.array([0, 0, 1.0]), 0.002)
    assert f.ground_regions == 1 and f.ground_euler == 0


def test_up_vector_is_validated():
    from rope_caging.model.errors import ParameterError

    m = SHAPES["sphere"]()
    surf, _ = prepare_mesh(m.vertices, m.faces)
    with pytest.raises(ParameterError, match="up"):
        compute_field(surf, np.zeros(3), 0.002)
