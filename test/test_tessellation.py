"""Handles caged at any tessellation (issue 15): a genus-g solid gets topological cages around all
g handles whatever its triangulation - the demo mug (a manifold3d boolean refined by
refine_to_length: skinny triangles), the torus lying flat and upright, at 400 to 100k faces, and
the same objects re-triangulated with slivers and edge flips. Where no certificate can be made the
plan says so in a message.

Which handles the topological cages go around is judged by the test's own exact Gauss linking
integrals against the shapes' analytic core loops (checks.core_loops), not by the planner's
linking module: the rank of that matrix is the number of handles caged."""
import functools

import numpy as np
import pytest
import trimesh

from checks import core_loops, gauss_linking
from rope_caging.objects import shapes
from rope_caging.pipeline import plan_mesh

SIZES = (400, 800, 2000, 5000, 20000, 100000)
HANDLED = {"mug": (shapes.mug, {}), "torus": (shapes.torus, {}),
           "torus_upright": (shapes.torus, {"upright": True})}


@functools.lru_cache(maxsize=None)
def solid(name: str, faces: int) -> trimesh.Trimesh:
    make, kw = HANDLED[name]
    return make(faces_hint=faces, **kw)


def planned_no_grasps(mesh: trimesh.Trimesh, **params):
    """The plan without grasps (the cage stage decides what is a cage)."""
    return plan_mesh(mesh.vertices, mesh.faces, params, grasps=False)


def handles_caged(plan, meta: dict) -> int:
    """Number of handles the plan's topological cages go around: the rank of their (checker)
    linking numbers with the core loops; every topological cage must be linked with some core."""
    cores = core_loops(meta)
    topo = [r for r in plan.rings if r.cage.kind == "topological"]
    if not topo:
        return 0
    M = np.array([[gauss_linking(r.points, c) for c in cores] for r in topo])
    assert np.allclose(M, np.round(M), atol=1e-6)
    M = np.round(M)
    assert np.all(np.any(M != 0, axis=1)), "a topological cage the checker finds unlinked"
    return int(np.linalg.matrix_rank(M))


def no_handle_message(plan) -> bool:
    return not any("topological cages around" in msg for msg in plan.messages)


@pytest.mark.parametrize("faces", SIZES)
@pytest.mark.parametrize("name", sorted(HANDLED))
def test_every_handle_is_caged_at_every_size(name, faces):
    m = solid(name, faces)
    plan = planned_no_grasps(m)
    assert plan.mesh.genus == 1
    assert abs(plan.mesh.faces - faces) <= 0.3 * faces  # the size asked for is the size planned
    assert handles_caged(plan, m.metadata) == 1, plan.messages
    assert no_handle_message(plan), plan.messages


@pytest.mark.parametrize("faces", (400, 2000, 8000))
@pytest.mark.parametrize("name,upright", [("genus2", True), ("genus2", False),
                                          ("genus3", True), ("genus3", False)])
def test_every_handle_of_genus_2_and_3_is_caged(name, upright, faces):
    m = shapes.SHAPES[name](faces_hint=faces, upright=upright)
    plan = planned_no_grasps(m)
    g = m.metadata["genus"]
    assert plan.mesh.genus == g
    assert handles_caged(plan, m.metadata) == g, plan.messages
    assert no_handle_message(plan), plan.messages


# ---------------------------------------------------------------------------------------------
# the same solids triangulated badly


def boolean_mug(faces: int) -> trimesh.Trimesh:
    """The mug straight from its manifold3d boolean, without the refinement to the face budget:
    on manifold3d 4 a few hundred faces, long slivers where coplanar triangles were merged."""
    orig = shapes._refined
    shapes._refined = lambda solid, faces_hint: solid
    try:
        return shapes.mug(faces_hint=faces)
    finally:
        shapes._refined = orig


def with_slivers(mesh: trimesh.Trimesh, height: float, seed: int = 0) -> trimesh.Trimesh:
    """Every face split into three at a point ``height`` (relative) above the midpoint of one of
    its edges (chosen at random): one sliver per face, the surface unchanged."""
    V, F = mesh.vertices, mesh.faces
    k = np.random.default_rng(seed).integers(0, 3, len(F))
    r = np.arange(len(F))
    a, b, c = F[r, k], F[r, (k + 1) % 3], F[r, (k + 2) % 3]
    p = len(V) + r
    P = (1 - height) * 0.5 * (V[a] + V[b]) + height * V[c]
    faces = np.vstack([np.column_stack(x) for x in ((a, b, p), (b, c, p), (c, a, p))])
    out = trimesh.Trimesh(np.vstack([V, P]), faces, process=False)
    out.metadata.update(mesh.metadata)
    return out


def flipped(mesh: trimesh.Trimesh, seed: int = 0) -> trimesh.Trimesh:
    """Edges flipped at random where the two faces form a convex quad and both new faces keep a
    little area: the same surface up to the flips' chords, long skinny triangles."""
    V, F = mesh.vertices, mesh.faces.copy()
    have = {tuple(e) for e in np.sort(mesh.edges_unique, axis=1).tolist()}
    used = np.zeros(len(F), dtype=bool)

    def normal(x, y, z):
        return np.cross(V[y] - V[x], V[z] - V[x])

    def shape_ok(x, y, z):
        longest = max(np.linalg.norm(V[y] - V[x]), np.linalg.norm(V[z] - V[y]),
                      np.linalg.norm(V[x] - V[z]))
        return np.linalg.norm(normal(x, y, z)) >= 1e-3 * longest ** 2

    rng = np.random.default_rng(seed)
    adj, shared = mesh.face_adjacency, mesh.face_adjacency_edges
    for i in rng.permutation(len(adj))[: len(adj) // 2]:
        f, g = adj[i]
        if used[f] or used[g]:
            continue
        a, b = shared[i]
        t = F[f].tolist()
        if t[(t.index(a) + 1) % 3] != b:
            a, b = b, a  # f = (a, b, c) counter-clockwise, g = (b, a, d)
        c = next(x for x in F[f] if x not in (a, b))
        d = next(x for x in F[g] if x not in (a, b))
        if (min(c, d), max(c, d)) in have:
            continue
        n0, n1, n2 = normal(a, b, c) + normal(b, a, d), normal(c, a, d), normal(d, b, c)
        if min(n1 @ n0, n2 @ n0, n1 @ n2) <= 0.05 * np.linalg.norm(n1) * np.linalg.norm(n2):
            continue  # not convex: the flip would fold the surface
        if not (shape_ok(c, a, d) and shape_ok(d, b, c)):
            continue
        F[f], F[g] = [c, a, d], [d, b, c]
        used[f] = used[g] = True
        have.add((min(c, d), max(c, d)))
    out = trimesh.Trimesh(V, F, process=False)
    out.metadata.update(mesh.metadata)
    return out


def with_flat_faces(mesh: trimesh.Trimesh, fraction: float, seed: int = 0) -> trimesh.Trimesh:
    """A T-junction repair's output: a ``fraction`` of the edges ab (faces abc and bad, each face
    used once) split at their midpoint m on the abc side only, and closed by the zero-area face
    abm (three collinear vertices): watertight, consistently oriented, faces without a normal."""
    V, F = mesh.vertices, mesh.faces.tolist()
    used = np.zeros(len(F), dtype=bool)
    rng = np.random.default_rng(seed)
    adj, shared = mesh.face_adjacency, mesh.face_adjacency_edges
    new_v = []
    for i in rng.permutation(len(adj))[: int(fraction * len(adj))]:
        f, g = adj[i]
        if used[f] or used[g]:
            continue
        used[f] = used[g] = True
        a, b = shared[i]
        t = F[f]
        if t[(t.index(a) + 1) % 3] != b:
            a, b = b, a  # f = (a, b, c) counter-clockwise
        c = next(x for x in t if x not in (a, b))
        m = len(V) + len(new_v)
        new_v.append(0.5 * (V[a] + V[b]))
        F[f] = [a, m, c]
        F.append([m, b, c])
        F.append([a, b, m])  # flat
    out = trimesh.Trimesh(np.vstack([V, new_v]), np.array(F), process=False)
    out.metadata.update(mesh.metadata)
    return out


def skinniest(mesh: trimesh.Trimesh) -> float:
    """Smallest twice-area / longest-edge^2 over the faces (about 0.87 for equilateral ones)."""
    tri = mesh.vertices[mesh.faces]
    longest = np.linalg.norm(tri - np.roll(tri, -1, axis=1), axis=2).max(axis=1)
    return float((2.0 * mesh.area_faces / longest ** 2).min())


# 8100: the 770-face mug of issue 15 (manifold3d 4; the shapes' budget split of then), whose
# handle was lost: perturbations of 2 mean edge lengths (0.024 m) jumped off the 0.041 m handle
@pytest.mark.parametrize("faces", (400, 800, 2000, 5000, 6000, 8100, 20000))
def test_the_boolean_mug_without_refinement_has_its_handle_caged(faces):
    m = boolean_mug(faces)
    plan = planned_no_grasps(m)
    assert plan.mesh.genus == 1
    assert handles_caged(plan, m.metadata) == 1, plan.messages
    assert no_handle_message(plan), plan.messages


@pytest.mark.parametrize("name", sorted(HANDLED))
@pytest.mark.parametrize("how,faces", [("slivers", 400), ("slivers", 2000), ("tiny_slivers", 400),
                                       ("tiny_slivers", 1200), ("flips", 400), ("flips", 2000)])
def test_skinny_retriangulations_keep_every_handle_caged(name, how, faces):
    if how == "flips":
        base = solid(name, faces)
        m = flipped(base)
        changed = np.any(np.sort(m.faces, axis=1) != np.sort(base.faces, axis=1), axis=1)
        assert changed.mean() > 0.3  # a good part of the faces are new
    else:  # three faces for each of the base's
        base = solid(name, faces // 3)
        m = with_slivers(base, 0.02 if how == "slivers" else 1e-4)
        assert skinniest(m) < 0.05 * skinniest(base)
    assert m.is_watertight and m.is_winding_consistent
    plan = planned_no_grasps(m)
    assert plan.mesh.genus == 1
    assert handles_caged(plan, m.metadata) == 1, plan.messages
    assert no_handle_message(plan), plan.messages


@pytest.mark.parametrize("name", sorted(HANDLED))
@pytest.mark.parametrize("faces", (400, 2000))
def test_zero_area_faces_never_lose_a_handle_silently(name, faces):
    """Faces without a normal (5 % of the edges repaired as T-junctions) defeat the rope's
    geodesic certificate where a ring crosses them: a handle may go uncaged, but then the plan
    says how many handles are caged and why."""
    m = with_flat_faces(solid(name, faces), 0.05)
    assert m.is_watertight and m.is_winding_consistent
    assert np.mean(m.area_faces <= 1e-12 * m.area) > 0.02
    plan = planned_no_grasps(m)
    assert plan.mesh.genus == 1
    caged = handles_caged(plan, m.metadata)
    said = [x for x in plan.messages if "topological cages around" in x]
    if caged == 1:
        assert not said, plan.messages
    else:
        assert len(said) == 1 and "around 0 of 1 handles: " in said[0], plan.messages


# ---------------------------------------------------------------------------------------------
# no silent loss


def test_without_a_certificate_the_plan_says_which_handles_are_not_caged(monkeypatch):
    import rope_caging.cage.linking as linking

    monkeypatch.setattr(linking, "push_inward", lambda *a, **k: None)  # no loop can be pushed in
    m = shapes.torus(faces_hint=1000, upright=True)
    plan = planned_no_grasps(m)
    assert handles_caged(plan, m.metadata) == 0
    msg = [x for x in plan.messages if "topological cages around 0 of 1 handles" in x]
    assert msg and "no verified homology basis" in msg[0]


def test_a_handle_no_isocurve_reaches_is_reported_when_seeds_are_off():
    m = solid("torus", 2000)  # lying flat: its meridians are no isocurves of the field
    plan = planned_no_grasps(m, homology_seeds=False)
    assert handles_caged(plan, m.metadata) == 0
    assert any("topological cages around 0 of 1 handles: homology_seeds is off" in x
               for x in plan.messages), plan.messages
