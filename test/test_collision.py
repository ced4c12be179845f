"""Collision checking: fcl surface contact, ray-parity containment, and whole-hand verdicts.

Containment is checked against an independent generalised winding number (the tests' own
checks.winding_number)."""
from __future__ import annotations

import time

import fcl
import numpy as np
import pytest
import trimesh

from checks import winding_number as winding
from rope_caging.grasp.collision import MeshCollider, check_hands, query_points
from rope_caging.grasp.gripper import GripperGeometry, GripperShapes, capsule_object, hands
from rope_caging.model.params import Params


def neck_mesh(sections: int = 32) -> trimesh.Trimesh:
    profile = np.array([[0, 0], [0.03, 0], [0.03, 0.08], [0.0125, 0.15], [0.016, 0.175],
                        [0.016, 0.2], [0, 0.2]], float)
    return trimesh.creation.revolve(profile, sections=sections)


MESHES = {
    "torus": lambda: trimesh.creation.torus(0.05, 0.015, major_sections=24, minor_sections=12),
    "sphere": lambda: trimesh.creation.icosphere(2, 0.05),
    "box": lambda: trimesh.creation.box((0.1, 0.06, 0.04)),
    "neck": neck_mesh,
}


@pytest.mark.parametrize("name", sorted(MESHES))
def test_contains_matches_winding_number(name: str) -> None:
    mesh = MESHES[name]()
    mc = MeshCollider(mesh.vertices, mesh.faces)
    lo, hi = mesh.bounds
    rng = np.random.default_rng(3)
    random = rng.uniform(lo - 0.01, hi + 0.01, (800, 3))
    # structured points: rays through them hit vertices and edges of the symmetric meshes
    axes = [np.linspace(a - 0.01, b + 0.01, 8) for a, b in zip(lo, hi)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    pts = np.vstack([random, grid, [[0.0, 0.0, 0.1], [0.0, 0.0, 0.0]]])
    w = winding(mesh.vertices, mesh.faces, pts) > 0.5
    # points on (or within 0.1 mm of) the surface are ambiguous: keep those whose neighbours agree
    clear = np.ones(len(pts), bool)
    for step in np.vstack([np.eye(3), -np.eye(3)]) * 1e-4:
        clear &= (winding(mesh.vertices, mesh.faces, pts + step) > 0.5) == w
    assert clear.sum() > 0.9 * len(pts)
    got = mc.contains(pts)
    assert np.array_equal(got[clear], w[clear])
    assert got[clear].any() and not got[clear].all()



@pytest.mark.parametrize("name", sorted(MESHES) + ["sphere20k"])
def test_direct_containment_gives_the_grids_answers(name: str) -> None:
    """contains() on clustered points (one ring's hands) casts against the triangles whose
    projected boxes hold each point, without a grid: the same answers as the whole mesh's grid,
    also for points on vertices, edges and faces (which are ambiguous in some frames and re-cast
    in the next); past DIRECT_POINTS per frame it builds and uses the grid."""
    from rope_caging.grasp import collision

    mesh = trimesh.creation.icosphere(5, 0.05) if name == "sphere20k" else MESHES[name]()
    V, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    lo, hi = mesh.bounds
    size = float(np.linalg.norm(hi - lo))
    rng = np.random.default_rng(11)
    for trial in range(40):
        centre = rng.uniform(lo, hi)
        spread = size * rng.choice([0.01, 0.05, 0.2])
        pts = [centre + rng.normal(scale=spread, size=(60, 3))]
        near = np.flatnonzero(np.linalg.norm(V - centre, axis=1) < 2 * spread)[:20]
        f = F[rng.integers(len(F), size=10)]
        pts += [V[near], 0.5 * (V[f[:, 0]] + V[f[:, 1]]), V[f].mean(axis=1),
                V[f].mean(axis=1) + 1e-4 * rng.normal(size=(10, 3))]
        q = np.vstack(pts)
        slow = MeshCollider(V, F).contains(q, local=False)
        direct = MeshCollider(V, F)
        fast = direct.contains(q)
        assert direct._cast_directly[0] == len(q) and not direct._grids
        assert np.array_equal(fast, slow), (trial, np.flatnonzero(fast != slow))
    many = MeshCollider(V, F)
    q = rng.uniform(lo, hi, size=(collision.DIRECT_POINTS // 2, 3))
    answers = [many.contains(q) for _ in range(3)]  # the third call builds the first grid
    assert len(many._grids) >= 1 and many._cast_directly[0] == 2 * len(q)
    assert all(np.array_equal(a, answers[0]) for a in answers)
    assert np.array_equal(answers[0], MeshCollider(V, F).contains(q, local=False))


def test_pairs_kernel_finds_every_box_holding_a_point() -> None:
    """The direct cast's candidates (``_pairs_kernel`` over a frame's sorted boxes) are exactly
    the non-edge-on triangles whose widened box holds the point, by a plain numpy test, on a
    mesh whose triangles range from slivers to long fans (a cylinder's caps) and random points,
    some on the boxes' corners."""
    mesh = trimesh.creation.cylinder(0.03, 0.2, sections=48)
    mesh = trimesh.Trimesh(np.vstack([mesh.vertices, trimesh.creation.icosphere(3, 0.02).vertices
                                      + [0.0, 0.0, 0.15]]),
                           np.vstack([mesh.faces, trimesh.creation.icosphere(3, 0.02).faces
                                      + len(mesh.vertices)]), process=False)
    V, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    mc = MeshCollider(V, F)
    rng = np.random.default_rng(8)
    from rope_caging.grasp.collision import _pairs_kernel

    for i in range(3):
        mc._cast_pairs(i, V[:1])  # builds the frame's boxes
        rot, uv, area2, tri_x, order, lo, hi, a2, ptr, cuts = mc._frames[i]
        assert np.count_nonzero(np.diff(ptr)) >= 3  # boxes of several width classes
        pu = np.vstack([rng.uniform(lo.min(axis=0), hi.max(axis=0), size=(400, 2)), lo[:50], hi[:50]])
        q, t = _pairs_kernel(pu, lo, hi, a2, ptr, cuts)
        holds = ((lo[None] <= pu[:, None]) & (pu[:, None] <= hi[None])).all(axis=2) & (a2 != 0.0)
        want = set(zip(*np.nonzero(holds)))
        got = list(zip(q.tolist(), t.tolist()))
        assert len(got) == len(set(got)) and set(got) == {(int(a), int(b)) for a, b in want}


def test_contains_ignores_face_orientation_and_reports_surface_points() -> None:
    mesh = trimesh.creation.icosphere(2, 0.05)
    flipped = MeshCollider(mesh.vertices, mesh.faces[:, ::-1])
    pts = np.array([[0, 0, 0], [0, 0, 0.049], [0, 0, 0.06], mesh.vertices[0]])
    assert flipped.contains(pts).tolist() == [True, True, False, True]


def test_fcl_surface_contact_versus_containment() -> None:
    mesh = trimesh.creation.icosphere(3, 0.05)
    mc = MeshCollider(mesh.vertices, mesh.faces)
    far = fcl.CollisionObject(fcl.Box(0.01, 0.01, 0.01), fcl.Transform(np.array([0.2, 0, 0])))
    crossing = capsule_object(np.array([0.0, 0, 0]), np.array([0.1, 0, 0]), 0.005)
    buried = fcl.CollisionObject(fcl.Box(0.01, 0.01, 0.01), fcl.Transform())
    enclosing = fcl.CollisionObject(fcl.Box(0.3, 0.3, 0.3), fcl.Transform())
    assert not mc.collides(far)
    assert mc.collides(crossing)
    assert mc.collides(enclosing)  # a box around the whole object is a solid: contact
    # FCL meshes are surfaces: a box buried inside the solid does not touch the surface ...
    assert not mc.collides(buried)
    # ... which is why the containment test exists
    assert mc.contains(np.zeros((1, 3)))[0]


def _hand_at(geom: GripperGeometry, origin: np.ndarray, half_width: float) -> tuple:
    """A hand with identity frame at ``origin`` caging a ring of half width ``half_width``
    whose sample point lies tau_g ahead of the hand."""
    pr = origin + np.array([geom.tau_g, 0, 0])
    tips = np.array([pr + [geom.tau_f, half_width - geom.tau_tip, 0],
                     pr + [geom.tau_f, -half_width + geom.tau_tip, 0]])
    return hands(geom, origin[None], np.eye(3)[None], tips[None])


def test_check_hands_verdicts() -> None:
    geom = GripperGeometry.from_params(Params())
    big = trimesh.creation.icosphere(3, 0.5)
    mc = MeshCollider(big.vertices, big.faces)
    inside = _hand_at(geom, np.array([-0.05, 0, 0]), 0.01)
    outside = _hand_at(geom, np.array([-0.8, 0, 0]), 0.01)
    palm_hits = _hand_at(geom, np.array([-0.5, 0, 0]), 0.01)  # palm straddles the surface
    fingers_hit = _hand_at(geom, np.array([-0.52, 0, 0]), 0.01)  # only the tips reach in
    verdicts = [check_hands(mc, geom, h)[0] for h in (inside, outside, palm_hits, fingers_hit)]
    assert verdicts == ["inside", None, "palm_collision", "finger_collision"]


def test_query_points_cover_palm_and_fingers() -> None:
    geom = GripperGeometry.from_params(Params())
    h = _hand_at(geom, np.zeros(3), 0.01)
    q = query_points(h, geom)[0]
    assert np.allclose(q[0], geom.palm_offset)  # palm centre first
    for p in list(h.tips[0]) + list(h.roots[0]) + list(h.knuckles[0]):
        assert np.min(np.linalg.norm(q - p, axis=1)) < 1e-12


def test_shapes_pose_palm_and_capsules_where_the_model_says() -> None:
    """The posed fcl objects must sit where Hands says: probe them with tiny spheres."""
    geom = GripperGeometry.from_params(Params())
    h = _hand_at(geom, np.array([0.01, 0.02, 0.03]), 0.015)
    palm, fingers = next(GripperShapes(geom).posed(h))
    probe = lambda p: fcl.CollisionObject(fcl.Sphere(1e-5), fcl.Transform(np.asarray(p, float)))  # noqa: E731
    hit = lambda a, b: fcl.collide(a, b, fcl.CollisionRequest(), fcl.CollisionResult()) > 0  # noqa: E731
    centre = h.palm_centre(geom)[0]
    assert hit(palm, probe(centre))
    assert not hit(palm, probe(centre + [0, 0, geom.palm_size[2] / 2 + 1e-3]))
    for f in range(2):
        for a, b, k in ((h.roots[0, f], h.knuckles[0, f], 2 * f), (h.knuckles[0, f], h.tips[0, f], 2 * f + 1)):
            mid = 0.5 * (a + b)
            assert hit(fingers[k], probe(mid))
            off = np.cross(b - a, [0, 0, 1.0])
            off /= np.linalg.norm(off)
            assert hit(fingers[k], probe(mid + 0.9 * geom.finger_radius * off))
            assert not hit(fingers[k], probe(mid + 1.1 * geom.finger_radius * off))


def test_checks_many_hands_on_20k_faces() -> None:
    """Verdicts for a thousand random hands (throughput is measured in bench/, not asserted)."""
    mesh = trimesh.creation.icosphere(5, 0.05)  # 20480 faces
    assert len(mesh.faces) > 20000
    geom = GripperGeometry.from_params(Params())
    t0 = time.perf_counter()
    mc = MeshCollider(mesh.vertices, mesh.faces)
    build = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    n = 1000
    # frames approaching the sphere centre from a random direction
    d, x, y, R = _random_frames(rng, n)
    pr = d * rng.uniform(0.03, 0.12, n)[:, None]  # some hands buried, some touching, some free
    pg = pr + d * geom.tau_g
    tips = np.stack([pr + geom.tau_f * x + 0.04 * y, pr + geom.tau_f * x - 0.04 * y], axis=1)
    h = hands(geom, pg, R, tips)
    t0 = time.perf_counter()
    verdicts = check_hands(mc, geom, h)
    dt = time.perf_counter() - t0
    rate = n / dt
    print(f"\nMeshCollider build {build * 1e3:.1f} ms; {rate:.0f} hand checks/s "
          f"({sum(v is None for v in verdicts)} free of {n})")
    assert len(verdicts) == n and len(set(verdicts)) >= 2


def test_swept_approach_and_clearances() -> None:
    """The open hand's sweep (palm box lengthened back, straight fingers from the pre-grasp
    roots) hits a wall behind the hand that the hand at the grasp pose clears; fcl distances
    are the gaps to a wall placed by hand."""
    from rope_caging.grasp.collision import check_sweeps, clearances
    from rope_caging.grasp.gripper import lowest_height, swept_open_hand

    geom = GripperGeometry.from_params(Params())
    h = _hand_at(geom, np.array([0.0, 0, 0]), 0.01)
    wall = trimesh.creation.box([0.005, 0.4, 0.4])
    back = -0.05 - 0.0025 - float(geom.palm_size[0])  # 5 cm behind the palm's back face
    wall.apply_translation([back, 0, 0])
    mc = MeshCollider(wall.vertices, wall.faces)
    assert check_hands(mc, geom, h) == [None]
    assert check_sweeps(mc, geom, swept_open_hand(h, geom, 0.1)) == ["approach_collision"]
    assert check_sweeps(mc, geom, swept_open_hand(h, geom, 0.04)) == [None]
    grasp_d, approach_d = clearances(mc, geom, h, swept_open_hand(h, geom, 0.04))
    assert approach_d[0] == pytest.approx(0.01, abs=1e-6)
    # the closed hand is 5 cm from the wall; its clearance is reported as a lower bound that
    # the approach clearance caps (palm and straight finger parts lie in the swept volume)
    assert grasp_d[0] == pytest.approx(0.01, abs=1e-6)
    grasp_d, approach_d = clearances(mc, geom, h, swept_open_hand(h, geom, 0.0))
    assert grasp_d[0] == pytest.approx(0.05, abs=1e-6) == approach_d[0]
    # the palm box is 4 cm tall along z (hand z = world z here): its bottom is 2 cm down
    low = lowest_height(h, geom, swept_open_hand(h, geom, 0.1), np.array([0, 0, 1.0]))
    assert low[0] == pytest.approx(-0.5 * geom.palm_size[2])


def _random_frames(rng: np.random.Generator, n: int):
    """n random unit directions d and right-handed frames (x = -d, y, z) as (d, x, y, R)."""
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    x = -d
    a = np.where(np.abs(x[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    y = np.cross(x, a)
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    return d, x, y, np.stack([x, y, np.cross(x, y)], axis=2)


def _random_hands(geom: GripperGeometry, rng: np.random.Generator, n: int, centre: np.ndarray,
                  spread: float):
    _, x, y, R = _random_frames(rng, n)
    pr = centre + rng.normal(scale=spread, size=(n, 3))
    pg = pr - geom.tau_g * x
    w = rng.uniform(0.005, 0.03, n)[:, None]
    tips = np.stack([pr + geom.tau_f * x + w * y, pr + geom.tau_f * x - w * y], axis=1)
    return hands(geom, pg, R, tips)


@pytest.mark.parametrize("seed", range(4))
def test_restricted_bvh_gives_the_whole_meshs_verdicts_and_clearances(seed: int) -> None:
    """MeshCollider.restrict (a BVH of the faces near the candidates) against the whole mesh's
    BVH: the same collision verdicts, approach verdicts and clearances (to the bit) for random
    hands around two random spots of a large 20k-face sphere or bumpy ellipsoid, the regions
    covering some hands of the first spot only (the others must fall back to the whole BVH),
    with paddings below and above the hands' clearances."""
    from rope_caging.grasp.collision import check_sweeps, clearances, hand_boxes
    from rope_caging.grasp.gripper import swept_open_hand

    rng = np.random.default_rng(seed)
    mesh = trimesh.creation.icosphere(5, 0.3)
    if seed % 2:
        v = mesh.vertices * [1.5, 1.0, 0.6]
        v = v * (1.0 + 0.03 * np.sin(60 * v[:, :1]))
        mesh = trimesh.Trimesh(v, mesh.faces)
    geom = GripperGeometry.from_params(Params())
    V, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    restricted = free = 0
    for trial in range(6):
        spots = V[rng.integers(len(V), size=2)] * rng.uniform(1.0, 1.15, (2, 1))
        spread = rng.choice([0.002, 0.01, 0.03])
        h = _random_hands(geom, rng, 24, spots[0], spread)
        h2 = _random_hands(geom, rng, 24, spots[1], spread)
        h = type(h)(**{k: np.concatenate([getattr(h, k), getattr(h2, k)])
                       for k in h.__dataclass_fields__})
        sw = swept_open_hand(h, geom, rng.choice([0.0, 0.05, 0.1]))
        lo, hi = hand_boxes(geom, h, sw)
        pad = rng.choice([0.0, 0.005, 0.03])
        m = int(rng.integers(1, 25))
        fast = MeshCollider(V, F)
        restricted += fast.restrict(lo[:m] - pad, hi[:m] + pad) > 0
        slow = MeshCollider(V, F)
        verdicts = check_hands(slow, geom, h)
        free += sum(v is None for v in verdicts)
        assert check_hands(fast, geom, h) == verdicts
        assert check_sweeps(fast, geom, sw) == check_sweeps(slow, geom, sw)
        gf, af = clearances(fast, geom, h, sw)
        gs, as_ = clearances(slow, geom, h, sw)
        assert np.array_equal(gf, gs) and np.array_equal(af, as_)
    assert restricted >= 3 and free > 0


def test_restrict_keeps_exactly_the_faces_meeting_a_region() -> None:
    """MeshCollider.restrict's faces (``_meeting_kernel``) are those whose boxes meet one of the
    region boxes, closed, by a plain numpy test, in index order, for random boxes round a
    bumpy sphere (some touching a face's box only at its boundary), and none for a NaN box."""
    from rope_caging.grasp.collision import _meeting_kernel

    rng = np.random.default_rng(3)
    mesh = trimesh.creation.icosphere(4, 0.1)
    V = np.asarray(mesh.vertices) * (1.0 + 0.05 * rng.random((len(mesh.vertices), 1)))
    F = np.asarray(mesh.faces)
    tri = V[F]
    flo, fhi = tri.min(axis=1), tri.max(axis=1)
    kept = 0
    for trial in range(60):
        k = int(rng.integers(1, 30))
        c = V[rng.integers(len(V), size=k)] + rng.normal(scale=0.01, size=(k, 3))
        half = rng.uniform(0.0, 0.02, size=(k, 3))
        lo, hi = c - half, c + half
        if trial % 3 == 0:  # a box whose face is exactly a face box's face
            f = int(rng.integers(len(F)))
            lo[0, 0] = hi[0, 0] = fhi[f, 0]
        want = np.flatnonzero(np.any(np.all((flo[:, None] <= hi[None]) & (fhi[:, None] >= lo[None]),
                                            axis=2), axis=1))
        got = np.flatnonzero(_meeting_kernel(flo, fhi, lo, hi))
        assert np.array_equal(got, want)
        kept += len(got)
        col = MeshCollider(V, F)
        if col.restrict(lo, hi):
            assert np.array_equal(col._local_faces, want)
    assert kept > 0
    nan = np.full((1, 3), np.nan)
    assert not _meeting_kernel(flo, fhi, np.vstack([nan, [[-1.0] * 3]]),
                               np.vstack([nan, [[-0.9] * 3]])).any()


def _box_distance_samples(V: np.ndarray, F: np.ndarray, centre: np.ndarray, R: np.ndarray,
                          half: np.ndarray, per_side: int = 12) -> float:
    """Smallest distance [m] of points sampled on every face (a barycentric grid) from the solid
    oriented box: an upper bound on the true box-surface distance, tight as the grid refines."""
    t = np.linspace(0.0, 1.0, per_side + 1)
    a, b = np.meshgrid(t, t, indexing="ij")
    keep = a + b <= 1.0 + 1e-12
    w = np.column_stack([1.0 - a[keep] - b[keep], a[keep], b[keep]])  # (S, 3)
    pts = np.einsum("sk,fkd->fsd", w, V[F]).reshape(-1, 3)
    out = np.maximum(np.abs((pts - centre) @ R) - half, 0.0)
    return float(np.sqrt((out ** 2).sum(axis=1)).min())


@pytest.mark.parametrize("name", sorted(MESHES))
def test_farther_than_only_claims_what_fcl_and_sampled_distances_confirm(name: str) -> None:
    """MeshCollider.farther_than(box, d): whenever it answers True, fcl's box-mesh distance and a
    sampled distance (points on every face against the box) both exceed d; and it answers True
    for boxes well clear of the surface (d well below both distances), so it can fail both ways."""
    mesh = MESHES[name]()
    V, F = np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64)
    col = MeshCollider(V, F)
    rng = np.random.default_rng(11)
    size = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
    claimed = clear = 0
    for _ in range(60):
        centre = V.mean(axis=0) + rng.normal(size=3) * size * rng.uniform(0.3, 1.2)
        R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        half = rng.uniform(0.002, 0.03, 3)
        box = fcl.CollisionObject(fcl.Box(*(2.0 * half)), fcl.Transform(R, centre))
        d_fcl = col.distance(box)
        d_samp = _box_distance_samples(V, F, centre, R, half)
        if d_fcl <= 0.0:
            continue
        for d in (0.25 * d_fcl, 0.9 * d_fcl, d_fcl, 1.1 * d_samp, 2.0 * d_samp):
            if col.farther_than(centre, R, half, d):
                claimed += 1
                assert d_fcl > d and d_samp > d
        clear += col.farther_than(centre, R, half, 0.25 * d_fcl)
    assert claimed > 0 and clear > 0
    assert not col.farther_than(V[0], np.eye(3), np.full(3, 0.001), 0.0)  # a box on a vertex


def _two_colliders(name: str):
    """(V, F, a collider under test, another for fcl's whole-mesh answers, the mesh's size [m])."""
    mesh = MESHES[name]()
    V, F = np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64)
    return V, F, MeshCollider(V, F), MeshCollider(V, F), float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))


@pytest.mark.parametrize("name", sorted(MESHES))
def test_collides_near_gives_fcls_whole_mesh_verdict(name: str) -> None:
    """MeshCollider.collides_near (fcl on a BVH of only the faces whose box in the query box's
    frame comes within FAR_PAD of it) gives fcl's verdict on the whole mesh, for random boxes
    near the surface (cutting it, grazing it, clear of it), and finds contacts."""
    V, F, col, whole, size = _two_colliders(name)
    rng = np.random.default_rng(6)
    seen = set()
    for trial in range(200):
        f = F[rng.integers(len(F))]
        w = rng.dirichlet(np.ones(3))
        normal = np.cross(V[f[1]] - V[f[0]], V[f[2]] - V[f[0]])
        normal /= np.linalg.norm(normal)
        R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        half = rng.uniform(0.001, 0.02, 3) * size / 0.1
        reach = float(np.abs(R.T @ normal) @ half)  # the box's extent along the face normal
        centre = w @ V[f] + normal * reach * rng.choice([0.5, 0.999, 1.0, 1.001, 1.5])
        box = fcl.CollisionObject(fcl.Box(*(2.0 * half)), fcl.Transform(R, centre))
        want = fcl.collide(box, whole.object, fcl.CollisionRequest(), fcl.CollisionResult()) > 0
        assert col.collides_near(box, centre, R, half) == want, trial
        seen.add(want)
    assert seen == {True, False}


@pytest.mark.parametrize("name", sorted(MESHES))
def test_box_distance_and_holds_a_vertex_give_fcls_whole_mesh_answers(name: str) -> None:
    """MeshCollider.box_distance (fcl on only the faces that may be nearest) gives fcl's distance
    to the whole mesh to the bit, for random boxes near and far; holds_a_vertex only claims boxes
    that fcl finds in contact with the surface, and claims some (boxes cutting the surface)."""
    V, F, col, whole, size = _two_colliders(name)
    rng = np.random.default_rng(5)
    held = 0
    for trial in range(80):
        base = V[rng.integers(len(V))] if trial % 2 else V.mean(axis=0)
        centre = base + rng.normal(size=3) * size * rng.choice([0.02, 0.2, 0.8])
        R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        half = rng.uniform(0.002, 0.04, 3)
        box = fcl.CollisionObject(fcl.Box(*(2.0 * half)), fcl.Transform(R, centre))
        assert col.box_distance(box, centre, R, half) == whole.distance(box)
        if col.holds_a_vertex(centre, R, half):
            held += 1
            assert fcl.collide(box, whole.object, fcl.CollisionRequest(), fcl.CollisionResult()) > 0
    assert held > 0
    for w in rng.integers(len(V), size=10):  # small boxes round a vertex hold it
        centre = V[w] + rng.uniform(-5e-4, 5e-4, 3)
        R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        half = rng.uniform(2e-3, 4e-3, 3)
        assert col.holds_a_vertex(centre, R, half)
        assert not col.holds_a_vertex(centre + 3.0 * size, R, half)  # moved away from the mesh


@pytest.mark.parametrize("name", sorted(MESHES))
def test_boxes_decided_claims_only_what_fcl_finds(name: str) -> None:
    """MeshCollider.boxes_decided over many boxes of one size: 0 (clear) only where fcl finds
    no contact with the whole mesh, 1 (touching) only where it finds one, and some boxes of
    each kind (boxes near faces at random offsets along their normals, and far away)."""
    V, F, col, whole, size = _two_colliders(name)
    rng = np.random.default_rng(8)
    n = 120
    half = np.array([0.01, 0.004, 0.02]) * size / 0.1
    f = F[rng.integers(len(F), size=n)]
    w = rng.dirichlet(np.ones(3), size=n)
    centres = np.einsum("nk,nkd->nd", w, V[f])
    normal = np.cross(V[f[:, 1]] - V[f[:, 0]], V[f[:, 2]] - V[f[:, 0]])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    centres += normal * size * rng.choice([0.0, 0.02, 0.1, 0.5], size=n)[:, None]
    Rs = np.stack([np.linalg.qr(rng.normal(size=(3, 3)))[0] for _ in range(n)])
    verdict = col.boxes_decided(centres, Rs, half)
    assert verdict.shape == (n,) and set(verdict.tolist()) == {-1, 0, 1}
    for c, R, v in zip(centres, Rs, verdict):
        box = fcl.CollisionObject(fcl.Box(*(2.0 * half)), fcl.Transform(R, c))
        touches = fcl.collide(box, whole.object, fcl.CollisionRequest(), fcl.CollisionResult()) > 0
        if v >= 0:
            assert touches == bool(v)
    assert col.boxes_decided(np.zeros((0, 3)), np.zeros((0, 3, 3)), half).shape == (0,)
