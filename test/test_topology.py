"""Stage 'topology': the Morse relation, and split/merge/tail counts against an independent count
of the level set's loops before and after every vertex."""
import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from rope_caging.mesh.field import compute_field
from rope_caging.mesh.prepare import prepare_mesh
from rope_caging.objects.shapes import SHAPES
from rope_caging.mesh.topology import critical_points


def analyse(mesh, up=(0, 0, 1.0)):
    surf, _ = prepare_mesh(mesh.vertices, mesh.faces)
    f = compute_field(surf, np.array(up), 0.002)
    return surf, f, critical_points(surf, f)


def counts(cps):
    c = {"split": 0, "merge": 0, "tail": 0}
    for p in cps:
        c[p.kind] += p.multiplicity
    return c


CASES = [
    ("torus", {}, 1), ("torus", {"upright": True}, 1), ("genus2", {}, 2), ("genus3", {}, 3),
    ("chair", {}, 0), ("mug", {}, 1), ("bottle", {}, 0), ("sphere", {}, 0),
    ("genus2", {"upright": False}, 2), ("genus3", {"upright": False}, 3),
]


@pytest.mark.parametrize("shape,kw,genus", CASES)
def test_morse_relation(shape, kw, genus):
    surf, f, cps = analyse(SHAPES[shape](faces_hint=3000, **kw))
    assert surf.genus == genus
    c = counts(cps)
    assert f.ground_euler - (c["split"] + c["merge"]) + c["tail"] == 2 - 2 * genus
    assert all(p.vertex not in set(f.sources.tolist()) for p in cps)


def test_sphere_has_one_tail_only():
    _, _, cps = analyse(SHAPES["sphere"](faces_hint=1280))
    assert counts(cps) == {"split": 0, "merge": 0, "tail": 1}


def _face_edge_ids(F, edges_unique):
    nv = int(F.max()) + 1
    key = edges_unique[:, 0] * nv + edges_unique[:, 1]
    srt = np.argsort(key)
    fk = np.sort(np.stack([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]], axis=1), axis=2)
    q = fk[..., 0] * nv + fk[..., 1]
    return srt[np.searchsorted(key[srt], q)]


def loops_after(mesh_faces, edges_unique, order, k):
    """Number of loops of the level set separating ranks <= k from the rest (independent code)."""
    below = order <= k
    F = mesh_faces
    crossed = below[edges_unique[:, 0]] != below[edges_unique[:, 1]]
    fe = _face_edge_ids(F, edges_unique)
    c = crossed[fe]
    two = c.sum(axis=1) == 2
    pairs = fe[two][c[two]].reshape(-1, 2)
    rows, cols = pairs[:, 0], pairs[:, 1]
    ne = len(edges_unique)
    g = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(ne, ne))
    _, lab = connected_components(g, directed=False)
    return len(np.unique(lab[crossed]))


@pytest.mark.parametrize("shape,kw", [("torus", {"upright": True}), ("genus2", {}), ("mug", {}),
                                      ("chair", {})])
def test_split_merge_tail_match_loop_counts(shape, kw):
    surf, f, cps = analyse(SHAPES[shape](faces_hint=1500, **kw))
    edges = np.sort(surf.edges, axis=1)
    net = {}
    for p in cps:
        d = {"split": 1, "merge": -1, "tail": -1}[p.kind] * p.multiplicity
        net[p.vertex] = net.get(p.vertex, 0) + d
    src = set(f.sources.tolist())
    nsrc = len(src)
    prev = loops_after(surf.faces, edges, f.order, nsrc - 1)
    assert prev == 2 * f.ground_regions - f.ground_euler  # boundary loops of planar ground patches
    for k in range(nsrc, len(f.order)):
        v = int(np.flatnonzero(f.order == k)[0])
        now = loops_after(surf.faces, edges, f.order, k) if k < len(f.order) - 1 else 0
        assert now - prev == net.get(v, 0), (v, now, prev)
        prev = now
