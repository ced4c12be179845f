"""Point cloud -> mesh -> plan, on synthetic scans of shapes standing on a table.

The expected values come from the shapes' own metadata (neck height, handle geometry) and from
open3d's ray casting against the true meshes, never from the planner's code."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

try:
    import open3d as o3d
except ImportError as exc:  # also when the system library libusb-1.0 is missing
    pytest.skip(f"open3d cannot be imported ({exc}); pip install 'rope_caging[perception]'",
                allow_module_level=True)

from rope_caging.perception import cloud as P
from rope_caging.objects import shapes
from rope_caging.model.errors import InputError, RopeCagingError
from rope_caging.model.params import Params
from rope_caging.objects.synthetic import place, ring_cameras, scan_full

COARSE = {"perception.resolution": 0.005, "perception.max_faces": 3000}  # quicker meshing


def check_closed_manifold(obj: P.MeshedObject) -> trimesh.Trimesh:
    m = trimesh.Trimesh(obj.vertices, obj.faces, process=False)
    assert m.is_watertight and m.is_winding_consistent and m.volume > 0
    assert m.body_count == 1
    om = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(obj.vertices),
                                   o3d.utility.Vector3iVector(obj.faces.astype(np.int32)))
    assert om.is_edge_manifold() and om.is_vertex_manifold()
    return m


def genus(m: trimesh.Trimesh) -> int:
    return (2 - m.euler_number) // 2


def section_radius(m: trimesh.Trimesh, z: float, axis_xy=(0.0, 0.0)) -> float:
    """Mean distance from the vertical axis of the mesh's cross-section at height z [m]."""
    seg = trimesh.intersections.mesh_plane(m, [0, 0, 1], [0, 0, z]).reshape(-1, 3)
    return float(np.mean(np.linalg.norm(seg[:, :2] - np.asarray(axis_xy), axis=1)))


@pytest.fixture(scope="module")
def bottle():
    return shapes.bottle()


@pytest.fixture(scope="module")
def mug():
    return shapes.mug()


@pytest.fixture(scope="module")
def bottle_scan(bottle):
    return scan_full(bottle, ring_cameras(3), noise=0.002, outliers=0.01, seed=1)


@pytest.fixture(scope="module")
def mug_scan(mug):
    return scan_full(mug, ring_cameras(3), noise=0.002, outliers=0.01, seed=2)


@pytest.fixture(scope="module")
def bottle_meshed(bottle_scan):
    return P.cloud_to_meshes(bottle_scan.points, camera=bottle_scan.viewpoints)


@pytest.fixture(scope="module")
def two_objects_scan(bottle):
    torus = shapes.torus()
    scene = [place(bottle, (-0.08, 0.0)), place(torus, (0.09, 0.0))]
    return scan_full(scene, ring_cameras(3, target=(0.0, 0.0, 0.05)), noise=0.002, seed=3)


# --- clouds that cannot be used -----------------------------------------------------------------


@pytest.mark.parametrize("cloud, match", [
    (np.zeros((0, 3)), "empty"),
    (np.full((500, 3), np.nan), "no finite point"),
    (np.array([[np.inf, 0, 0], [np.nan, 1, 2]]), "no finite point"),
    (np.zeros((10, 2)), r"\(N, 3\)"),
    ([["a", "b", "c"]], "numeric"),
])
def test_unusable_clouds_are_refused_clearly(cloud, match):
    with pytest.raises(InputError, match=match):
        P.cloud_to_meshes(cloud)


def test_a_cloud_of_only_a_table_has_no_object():
    rng = np.random.default_rng(0)
    table = np.column_stack([rng.uniform(-0.3, 0.3, (5000, 2)), rng.normal(0, 0.001, 5000)])
    with pytest.raises(InputError, match="no object found"):
        P.cloud_to_meshes(table)


def test_crop_box_that_holds_nothing_is_reported(bottle_scan):
    with pytest.raises(InputError, match="workspace box"):
        P.cloud_to_meshes(bottle_scan.points, {"perception.crop_min": [5.0, 5.0, 5.0],
                                               "perception.crop_max": [6.0, 6.0, 6.0]})


# --- meshing ------------------------------------------------------------------------------------


def test_bottle_from_three_views_is_a_closed_manifold_with_its_neck(bottle, bottle_meshed):
    res = bottle_meshed
    assert len(res.objects) == 1
    assert np.allclose(res.up, [0, 0, 1], atol=0.01)  # the table's normal, towards the cameras
    obj = res.objects[0]
    m = check_closed_manifold(obj)
    assert genus(m) == 0
    assert len(obj.faces) <= Params()["perception.max_faces"]
    md = bottle.metadata
    h = res.plane.height(m.vertices)  # the closed bottom lies flat on the fitted table plane
    assert h.min() > -1e-6 and np.sum(h < 1e-6) >= 10 and abs(m.bounds[0, 2]) < 0.001
    assert abs(m.bounds[1, 2] - md["height"]) < 0.005
    assert section_radius(m, md["neck_z"]) == pytest.approx(md["neck_radius"], rel=0.1)
    assert section_radius(m, 0.05) == pytest.approx(md["radius"], rel=0.05)
    for step in ("crop", "downsample", "plane", "outliers", "cluster"):
        assert res.steps[step] >= 0.0
    for step in ("noise", "normals", "smooth", "bottom", "reconstruct", "cut", "decimate",
                 "check", "topology", "observed"):
        assert obj.steps[step] >= 0.0
    assert Params()["perception.method"] == "auto"
    assert obj.method == "grid"  # no handle: the grid's surface stands


def test_mug_from_three_views_keeps_its_handle(mug, mug_scan):
    res = P.cloud_to_meshes(mug_scan.points, camera=mug_scan.viewpoints)
    m = check_closed_manifold(res.objects[0])
    assert genus(m) == 1
    # 'auto': the handle is there too when the grid's solid is thickened, so the grid's surface
    assert res.objects[0].method == "grid"
    assert not any("after the grid" in note for note in res.objects[0].messages)


@pytest.mark.parametrize("name", ["bottle", "mug"])
def test_single_view_still_gives_a_closed_mesh(name):
    r = scan_full(getattr(shapes, name)(), ring_cameras(1), noise=0.002, seed=4)
    res = P.cloud_to_meshes(r.points, camera=r.cameras[0].eye)
    check_closed_manifold(res.objects[0])


def test_up_follows_a_tilted_table_and_points_to_the_camera(bottle, bottle_scan):
    R = trimesh.transformations.rotation_matrix(np.radians(35), [1, 1, 0])[:3, :3]
    flip = np.diag([1.0, -1.0, -1.0])  # upside down: the table normal is now -z
    for rot in (R, flip @ R):
        pts = bottle_scan.points @ rot.T
        views = bottle_scan.viewpoints @ rot.T
        res = P.cloud_to_meshes(pts, COARSE, camera=views)
        assert np.allclose(res.up, rot[:, 2], atol=0.01)
        check_closed_manifold(res.objects[0])
    # without any camera, up points to the side the objects are on
    res = P.cloud_to_meshes(bottle_scan.points @ (flip @ R).T, COARSE)
    assert np.allclose(res.up, (flip @ R)[:, 2], atol=0.01)


def test_two_objects_are_meshed_largest_first_or_the_nearest(two_objects_scan):
    pts = two_objects_scan.points
    res = P.cloud_to_meshes(pts, camera=two_objects_scan.viewpoints)
    assert len(res.objects) == 2
    assert res.objects[0].n_points >= res.objects[1].n_points
    xs = sorted(o.centroid[0] for o in res.objects)
    assert xs[0] < -0.05 and xs[1] > 0.05
    for o in res.objects:
        check_closed_manifold(o)
    near = P.cloud_to_meshes(pts, COARSE, camera=two_objects_scan.viewpoints, all_objects=False,
                             near=(0.09, 0.0, 0.0))
    assert len(near.objects) == 1 and near.objects[0].centroid[0] > 0.05
    first = P.cloud_to_meshes(pts, COARSE, camera=two_objects_scan.viewpoints, all_objects=False)
    assert len(first.objects) == 1
    assert np.allclose(first.objects[0].centroid, res.objects[0].centroid, atol=0.005)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_clusters_are_dbscans_by_its_definition(seed):
    """cluster_labels against DBSCAN by brute force: cores have min_points points (themselves
    included) within eps, cores within eps of each other share a cluster, a non-core point takes
    the cluster of some core within eps, else it is noise; 0 is the largest cluster."""
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial.distance import cdist

    rng = np.random.default_rng(seed)
    blobs = [rng.normal(c, s, (n, 3)) for c, s, n in
             (((0, 0, 0), 0.004, 150), ((0.05, 0, 0), 0.006, 90), ((0, 0.04, 0.01), 0.003, 40))]
    pts = np.vstack(blobs + [rng.uniform(-0.03, 0.08, (40, 3))])
    eps, min_points = 0.006, 6
    labels = P.cluster_labels(pts, eps, min_points)
    near = cdist(pts, pts) <= eps
    core = near.sum(axis=1) >= min_points
    _, comp = connected_components(near[np.ix_(core, core)], directed=False)
    truth = np.full(len(pts), -1)
    truth[core] = comp
    assert np.all((labels >= 0) == (core | (near[:, core].any(axis=1))))
    for c in np.unique(comp):  # the cores of one component: one label, its own
        assert len(np.unique(labels[np.flatnonzero(core)[comp == c]])) == 1
    assert len(np.unique(labels[core])) == comp.max() + 1
    for i in np.flatnonzero(~core & (labels >= 0)):  # a border point: the label of a near core
        assert labels[i] in labels[core & near[i]]
    sizes = np.bincount(labels[labels >= 0])
    assert np.all(np.diff(sizes) <= 0)


def test_ball_pivoting_gives_a_closed_manifold_or_a_clear_error(bottle_scan):
    params = {"perception.method": "ball_pivoting"}
    try:
        res = P.cloud_to_meshes(bottle_scan.points, params, camera=bottle_scan.viewpoints)
    except InputError as exc:
        assert "no object could be meshed" in str(exc)
    else:  # if it does close, the result must still be a closed manifold
        check_closed_manifold(res.objects[0])


# --- small pieces -------------------------------------------------------------------------------


def test_voxel_downsample_keeps_views_apart():
    pts = np.array([[0.0001, 0, 0], [0.0002, 0, 0], [0.0003, 0, 0], [0.5, 0, 0]])
    out, g = P.voxel_downsample(pts, 0.01, np.array([0, 0, 1, 1]))
    assert len(out) == 3 and sorted(g.tolist()) == [0, 1, 1]
    assert np.allclose(sorted(out[:, 0]), [0.00015, 0.0003, 0.5])


def test_voxel_downsample_is_the_numpy_definition_to_the_bit():
    """The compiled keys and means against np.unique and np.bincount (each voxel's mean in the
    points' order), with views, a negative group and a scan-like run order."""
    rng = np.random.default_rng(5)
    for n, size in ((5000, 0.004), (20000, 0.002), (300, 0.05)):
        pts = rng.normal(size=(n, 3)) * [0.1, 0.05, 0.2]
        pts[: n // 2] = np.sort(pts[: n // 2], axis=0)  # long runs of near points
        g = rng.integers(-1, 3, n)
        ijk = np.floor((pts - pts.min(axis=0)) / size).astype(np.int64)
        dims = ijk.max(axis=0) + 1
        key = (((g + 1) * dims[0] + ijk[:, 0]) * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
        cells, inv = np.unique(key, return_inverse=True)
        mean = np.stack([np.bincount(inv, weights=pts[:, k]) for k in range(3)], axis=1)
        mean /= np.bincount(inv)[:, None]
        out, groups = P.voxel_downsample(pts, size, g)
        assert np.array_equal(out, mean) and np.array_equal(groups, cells // dims.prod() - 1)


def test_a_cloud_with_more_voxels_than_keys_is_refused_by_name():
    """Voxel keys are int64: a cloud 1800 km across at 1 mm voxels once wrapped them silently,
    mixed the views' groups and failed later with an IndexError; now it is an InputError."""
    pts = np.random.default_rng(0).normal(size=(3000, 3)) * 0.05
    pts[:10], pts[10:20] = 9e5, -9e5
    with pytest.raises(InputError, match="perception.voxel_size"):
        P.cloud_to_meshes(pts, {"perception.crop_min": [-1e6] * 3,
                                "perception.crop_max": [1e6] * 3, "perception.voxel_size": 1e-3})


def test_half_edge_counts_are_the_sorted_keys_definition():
    """open_half_edges and the closed-and-oriented check (counts from half-edges bucketed by
    vertex) against pair keys sorted and searched, on closed meshes, holes, a repeated face, a
    flipped face and two pieces."""
    rng = np.random.default_rng(7)
    for m in (trimesh.creation.icosphere(3), trimesh.creation.torus(0.05, 0.01, 30, 12)):
        f = np.asarray(m.faces, np.int64)
        for c in (f, f[5:], np.vstack([f, f[:3]]), np.vstack([f[:-1], f[-1:, ::-1]]),
                  f[rng.random(len(f)) < 0.9], np.vstack([f, f + f.max() + 1])):
            he = np.concatenate([c[:, [0, 1]], c[:, [1, 2]], c[:, [2, 0]]])
            n = int(c.max()) + 1
            keys = np.sort(he[:, 0] * n + he[:, 1])
            twin = he[:, 1] * n + he[:, 0]
            has = keys[np.minimum(np.searchsorted(keys, twin), len(keys) - 1)] == twin
            assert np.array_equal(P.open_half_edges(c), he[~has])
            oriented = not np.any(keys[1:] == keys[:-1]) and has.all()
            one = trimesh.Trimesh(np.zeros((n, 3)), c, process=False).body_count == 1
            assert P._closed_and_oriented(c) == (oriented and one)


def test_the_planes_scores_count_the_points_within_the_distance():
    rng = np.random.default_rng(6)
    p = rng.normal(size=(3000, 3))
    n = rng.normal(size=(200, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    off = rng.normal(size=200) * 0.3
    want = (np.abs(p @ n.T + off) <= 0.05).sum(axis=0)
    assert np.array_equal(P._plane_scores(p, n, off, 0.05), want)
    # a table under noise: the refit's plane is the least-squares one (svd's)
    table = np.column_stack([rng.uniform(-0.4, 0.4, (2, 6000)).T, 0.001 * rng.normal(size=6000)])
    tilt = trimesh.transformations.rotation_matrix(0.3, [1, 2, 0])[:3, :3]
    pts = np.vstack([table @ tilt.T + [0.1, 0.2, 0.3], rng.uniform(-0.4, 0.4, (1500, 3))])
    normal, d, count = P.ransac_plane(pts, 0.004, 200, 0)
    inl = np.abs(pts @ normal + d) <= 0.004
    q = pts[inl] - pts[inl].mean(axis=0)
    ref = np.linalg.svd(q, full_matrices=False)[2][2]
    assert count == inl.sum() >= 5900 and abs(abs(ref @ normal) - 1.0) < 1e-12


def test_shortest_loops_are_the_per_root_tree_cotree_definition():
    """One decomposition's dual loops for every root give each root the same shortest
    non-separating lasso as that root's own tree-cotree decomposition (homology.tree_cotree)."""
    from rope_caging.cage.homology import simple_cycle, tree_cotree

    def per_root(surface, roots):
        V, E = surface.vertices, surface.edges
        w = np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1)
        far = np.full(len(V), np.inf)
        root = int(np.argmax(np.linalg.norm(V - V.mean(axis=0), axis=1)))
        found = {}
        for _ in range(min(roots, len(V))):
            tc = tree_cotree(surface, root)
            cand = np.flatnonzero(tc.code.any(axis=1))
            e = int(cand[np.argmin(tc.dist[E[cand, 0]] + tc.dist[E[cand, 1]] + w[cand])])
            cyc = np.asarray(simple_cycle(tc.pred, int(E[e, 0]), int(E[e, 1])), np.int64)
            length = float(np.linalg.norm(V[cyc] - V[np.roll(cyc, -1)], axis=1).sum())
            found.setdefault(np.sort(cyc).tobytes(), (length, cyc))
            far = np.minimum(far, np.linalg.norm(V - V[root], axis=1))
            root = int(np.argmax(far))
        return sorted(found.values(), key=lambda t: t[0])

    meshes = [shapes.genus2(4000), shapes.genus3(4000), shapes.torus(faces_hint=2000)]
    for m in meshes:
        surface = P.as_surface(np.asarray(m.vertices, float), np.asarray(m.faces, np.int64))
        assert surface.genus >= 1
        got, want = P.shortest_loops(surface, 12), per_root(surface, 12)
        assert len(got) == len(want) >= 2
        for (la, ca), (lb, cb) in zip(got, want):
            assert la == lb and np.array_equal(ca, cb)
    sphere = trimesh.creation.icosphere(2)
    assert P.shortest_loops(P.as_surface(sphere.vertices, sphere.faces.astype(np.int64))) == []


def test_cloud_files_and_mesh_files_are_told_apart(tmp_path, bottle_scan, bottle):
    pts = bottle_scan.points[:2000]
    for name in ("cloud.ply", "cloud.pcd"):
        P.save_cloud(tmp_path / name, pts)
        assert P.is_cloud_file(tmp_path / name)
        assert np.allclose(P.load_cloud(tmp_path / name), pts, atol=1e-6)
    bottle.export(tmp_path / "mesh.ply")
    bottle.export(tmp_path / "mesh.stl")
    assert not P.is_cloud_file(tmp_path / "mesh.ply")
    assert not P.is_cloud_file(tmp_path / "mesh.stl")
    (tmp_path / "bad.ply").write_bytes(b"not a ply\n")
    with pytest.raises(InputError, match="not a PLY"):
        P.is_cloud_file(tmp_path / "bad.ply")
    with pytest.raises(InputError, match="not found"):
        P.load_cloud(tmp_path / "missing.pcd")


# --- planning from clouds -----------------------------------------------------------------------


def outside_true_mesh(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Signed distance [m] of points to the true mesh (positive outside), by open3d ray casting."""
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(
        o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(mesh.vertices),
                                  o3d.utility.Vector3iVector(mesh.faces.astype(np.int32)))))
    q = o3d.core.Tensor(np.asarray(points, np.float32))
    return scene.compute_signed_distance(q).numpy()


def test_bottle_cloud_gives_a_neck_ring_and_collision_free_grasps(bottle, bottle_scan):
    (plan,) = P.plan_cloud(bottle_scan.points, camera=bottle_scan.viewpoints)
    md = bottle.metadata
    neck = [r for r in plan.rings if r.separating
            and abs(np.mean(r.points[:, 2]) - md["neck_z"]) <= 0.05 * md["neck_z"]]
    assert neck, [(r.separating, float(np.mean(r.points[:, 2]))) for r in plan.rings]
    assert plan.grasps
    radius = Params()["gripper.finger_radius"]
    hands = np.array([g.position for g in plan.grasps])
    tips = np.array([g.fingertips for g in plan.grasps]).reshape(-1, 3)
    assert np.all(outside_true_mesh(bottle, hands) > 0)
    assert np.all(outside_true_mesh(bottle, tips) > radius * 0.5)
    assert plan.input["type"] == "cloud" and plan.input["points"] == len(bottle_scan.points)
    assert "reconstruct" in plan.input["meshing"]["steps"]
    assert plan.timing_s["perception.reconstruct"] > 0
    assert np.allclose(plan.up, [0, 0, 1], atol=0.01)


def test_mug_cloud_gives_a_ring_around_the_handle(mug, mug_scan):
    (plan,) = P.plan_cloud(mug_scan.points, camera=mug_scan.viewpoints)
    md = mug.metadata
    centre, R, tube = np.asarray(md["handle_center"]), md["handle_radius"], md["handle_tube"]

    def off_centreline(p: np.ndarray) -> np.ndarray:
        # distance to the handle's centre circle (in the xz-plane, around the y axis)
        d = p - centre
        radial = np.linalg.norm(d[:, [0, 2]], axis=1)
        return np.hypot(radial - R, d[:, 1])

    handle = [r for r in plan.rings if not r.separating
              and np.all(off_centreline(r.points) < tube + 0.006)
              and np.mean(r.points[:, 0]) > md["radius"]]
    assert handle, [(r.separating, np.round(r.points.mean(axis=0), 3).tolist()) for r in plan.rings]


def test_two_objects_give_two_plans(two_objects_scan):
    plans = P.plan_cloud(two_objects_scan.points, camera=two_objects_scan.viewpoints,
                         all_objects=True)
    assert len(plans) == 2
    assert [p.input["object"] for p in plans] == [0, 1]
    xs = sorted(float(np.mean(p.vertices[:, 0])) for p in plans)
    assert xs[0] < -0.05 and xs[1] > 0.05


@pytest.mark.parametrize("name", ["bottle", "mug"])
def test_single_view_gives_a_plan_or_says_why_not(name):
    r = scan_full(getattr(shapes, name)(), ring_cameras(1), noise=0.002, seed=5)
    try:
        plans = P.plan_cloud(r.points, camera=r.cameras[0].eye)
    except RopeCagingError as exc:
        assert len(str(exc)) > 10
        return
    plan = plans[0]
    assert plan.rings or plan.messages
    m = trimesh.Trimesh(plan.vertices, plan.faces)
    assert m.is_watertight


def test_scanned_bottle_returns_its_neck_and_no_reconstruction_bumps(bottle, bottle_scan):
    (plan,) = P.plan_cloud(bottle_scan.points, camera=bottle_scan.viewpoints, grasps=False)
    assert 1 <= len(plan.rings) <= 5, [(r.cage.kind, r.cage.margin) for r in plan.rings]
    md = bottle.metadata
    neck = plan.rings[0]
    assert neck.cage.kind == "geometric"
    assert abs(np.mean(neck.points[:, 2]) - md["neck_z"]) <= 0.05 * md["neck_z"]
    # the body's bumps are waists too shallow to hold a rope: counted, not returned
    assert plan.cage_stats["rings"] > len(plan.rings)


@pytest.mark.parametrize("with_cameras", [True, False])
def test_scanned_bottle_neck_keeps_the_mesh_plans_margin(bottle, bottle_scan, with_cameras):
    """The scan's bumps make spurious maxima of the skeleton field next to the neck (issue 16): a
    way off at no cost had the neck at margin 0 when the cloud came without its viewpoints. The
    margin is a property of the bottle: the true mesh's plan's."""
    from rope_caging.pipeline import plan_mesh

    md = bottle.metadata
    (want,) = plan_mesh(bottle.vertices, bottle.faces, grasps=False).rings
    camera = bottle_scan.viewpoints if with_cameras else None
    (plan,) = P.plan_cloud(bottle_scan.points, camera=camera, grasps=False)
    neck = [r for r in plan.rings if abs(np.mean(r.points[:, 2]) - md["neck_z"]) <= 0.05 * md["neck_z"]]
    assert len(neck) == 1 and neck[0].cage.kind == "geometric", [
        (float(np.mean(r.points[:, 2])), r.cage.kind, r.cage.margin) for r in plan.rings]
    # each length within the reconstruction's few per cent; the margin, their difference, within
    # 15 % (the regression was a margin of 0)
    assert neck[0].length == pytest.approx(want.length, rel=0.03)
    assert neck[0].cage.escape_length == pytest.approx(want.cage.escape_length, rel=0.05)
    assert neck[0].cage.margin == pytest.approx(want.cage.margin, rel=0.15)


# --- topology, every object meshed, the mesh plan's cages, single views -------------------------

from scipy.spatial import cKDTree  # noqa: E402

from checks import core_loops, gauss_linking  # noqa: E402

from rope_caging.pipeline import plan_mesh  # noqa: E402
from rope_caging.objects.synthetic import household_objects, scan_object  # noqa: E402

OBJECTS = household_objects()


def euler_genus(vertices: np.ndarray, faces: np.ndarray) -> int:
    edges = np.unique(np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]],
                                              faces[:, [2, 0]]]), axis=1), axis=0)
    used = len(np.unique(faces))
    return (2 - (used - len(edges) + len(faces))) // 2


@pytest.fixture(scope="module")
def fused_scans():
    return {name: scan_object(mesh, 3, noise=0.002, seed=11) for name, mesh in OBJECTS.items()}


@pytest.mark.parametrize("method", ["poisson", "grid"])
@pytest.mark.parametrize("name", sorted(OBJECTS))
def test_fused_scan_at_2mm_meshes_with_the_true_genus(name, method, fused_scans):
    scan = fused_scans[name]
    res = P.cloud_to_meshes(scan.points, {"perception.method": method}, camera=scan.viewpoints,
                            all_objects=False)
    assert res.objects[0].method == method
    obj = res.objects[0]
    check_closed_manifold(obj)
    assert euler_genus(obj.vertices, obj.faces) == OBJECTS[name].metadata["genus"]
    # the bottom stands flat on the fitted table plane
    h = res.plane.height(obj.vertices)
    assert h.min() > -1e-6 and np.sum(np.abs(h) < 1e-6) >= 10


@pytest.mark.parametrize("name", ["pitcher", "genus2", "flat_bottle"])
def test_single_view_scan_meshes_and_says_what_it_did_not_see(name):
    scan = scan_object(OBJECTS[name], 1, noise=0.002, seed=12)
    res = P.cloud_to_meshes(scan.points, camera=scan.cameras[0].eye, all_objects=False)
    obj = res.objects[0]
    check_closed_manifold(obj)
    assert obj.unobserved["fraction"] > 0.3  # about half an object is behind it
    assert any("not observed" in m for m in obj.messages)
    # 'auto': these views' grid surfaces are open or have a tunnel that is not confirmed
    assert obj.method == "poisson"
    assert any("after the grid" in m for m in obj.messages)


def test_auto_refuses_a_grid_surface_whose_tunnels_change_when_thickened():
    """The mug's fused scan at 3 mm: the grid opens a tunnel through a thin wall, longer than the
    short-tunnel removal takes out (genus 2), which closes when the solid is thickened; 'auto'
    reconstructs it with the octree instead, with the true genus, and says why."""
    scan = scan_object(OBJECTS["mug"], 3, noise=0.003, seed=7)
    got = {}
    for method in ("grid", "auto"):
        res = P.cloud_to_meshes(scan.points, {"perception.method": method},
                                camera=scan.viewpoints, all_objects=False)
        obj = res.objects[0]
        check_closed_manifold(obj)
        got[method] = (obj.method, euler_genus(obj.vertices, obj.faces), obj.messages)
    assert got["grid"][:2] == ("grid", 2)  # the case this test is about
    method, g, messages = got["auto"]
    assert (method, g) == ("poisson", 1)
    assert any("after the grid" in m and "not stable" in m for m in messages)


def test_ropes_whose_newton_stalls_stop_unconverged_before_the_round_limit():
    """The cup seen from one camera: about ten rings round its body run through many vertices of
    the reconstruction's guess at its back, crossings a micrometre from them. Newton used its
    whole budget every round and the ropes shortened by microns a round until
    max_stretch_rounds (2000 each: 22k rounds, 14 s); they stop after tolerances.CAPPED such
    rounds in a row now, unconverged as before.

    Whether Newton stalls there depends on the mesh's last bits: a perception change that only
    moves the reconstruction by rounding can make the case vanish (it did when the support plane
    and the points' areas changed their arithmetic). The seeded 1 nm jitter below picks, of 30
    tried, the mesh on which it occurs; if the first assertion fails, find another seed."""
    scan = scan_object(OBJECTS["cup"], 1, noise=0.002, seed=7)
    obj = P.cloud_to_meshes(scan.points, camera=scan.cameras[0].eye,
                            all_objects=False).objects[0]
    v = obj.vertices + 1e-9 * np.random.default_rng(14).normal(size=obj.vertices.shape)
    stats = plan_mesh(v, obj.faces, grasps=False).stats
    assert stats["unconverged"] >= 5, "the case this test is about: re-seed the jitter"
    assert stats["rounds"] < 0.5 * Params()["max_stretch_rounds"] * stats["unconverged"]


def test_the_grids_thickened_surface_encloses_its_surface():
    rng = np.random.default_rng(3)
    u, w = rng.uniform(0, 2 * np.pi, (2, 20000))
    c = np.stack([np.cos(u), np.sin(u), np.zeros_like(u)], 1)
    n = np.cos(w)[:, None] * c + np.sin(w)[:, None] * np.array([0.0, 0.0, 1.0])
    p = 0.03 * c + 0.008 * n
    v, f, cell, thick = P.grid_poisson(p, n, 0.002, thicken=0.1)
    assert cell == 0.002
    surface, thickened = trimesh.Trimesh(v, f), trimesh.Trimesh(*thick)
    for m in (surface, thickened):
        assert m.is_watertight and m.is_winding_consistent and m.body_count == 1
        assert euler_genus(m.vertices, m.faces) == 1
    assert P.closed_genus(f) == 1 and P.closed_genus(thick[1]) == 1  # agrees with the count
    assert thickened.volume > 1.05 * surface.volume
    # the surface's vertices lie inside the thickened solid: its winding number there is 1
    # (solid angles, van Oosterom and Strackee)
    q = v[np.random.default_rng(4).choice(len(v), 300, replace=False)]
    a, b, c = (thick[0][thick[1][:, k]][None] - q[:, None] for k in range(3))
    la, lb, lc = (np.linalg.norm(x, axis=2) for x in (a, b, c))
    num = np.einsum("pfk,pfk->pf", a, np.cross(b, c))
    den = (la * lb * lc + np.einsum("pfk,pfk->pf", a, b) * lc
           + np.einsum("pfk,pfk->pf", b, c) * la + np.einsum("pfk,pfk->pf", c, a) * lb)
    winding = 2.0 * np.arctan2(num, den).sum(axis=1) / (4.0 * np.pi)
    assert np.mean(np.abs(winding - 1.0) < 0.01) > 0.99
    tube = np.linalg.norm(np.column_stack([np.linalg.norm(thick[0][:, :2], axis=1) - 0.03,
                                           thick[0][:, 2]]), axis=1)
    assert 0.008 < np.median(tube) < 0.008 + 2 * cell  # thicker, by a fraction of the jump
    assert P.grid_poisson(p, n, 0.002)[3] is None
    assert P.closed_genus(f[:-1]) is None  # open: no genus


def test_a_tiny_tunnel_is_removed_and_a_real_handle_kept():
    import manifold3d as mf

    def solid(m):
        return mf.Manifold(mf.Mesh(np.asarray(m.vertices, np.float32),
                                   np.asarray(m.faces, np.uint32)))

    body = trimesh.creation.icosphere(4, radius=0.04)
    # a ring 2.5 mm thick with a 3 mm hole, half sunk into the sphere: a 2 cm tunnel loop
    ring = trimesh.creation.torus(0.0028, 0.0013, major_sections=24, minor_sections=12)
    ring.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    ring.apply_translation([0.0, 0.0, 0.0405])  # an arch over the top: a tiny tunnel
    handle = trimesh.creation.torus(0.03, 0.007, major_sections=48, minor_sections=16)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    handle.apply_translation([0.04, 0.0, 0.0])
    out = (solid(body) + solid(ring) + solid(handle)).to_mesh()
    v, f = np.asarray(out.vert_properties[:, :3], float), np.asarray(out.tri_verts, np.int64)
    assert euler_genus(v, f) == 2
    seen = P.Observed(v, 0.001)
    v2, f2, handles = P.short_handles(P.as_surface(v, f), 0.025, seen)
    assert [h.status for h in handles] == ["removed", "kept"]
    assert euler_genus(v2, f2) == 1
    m = trimesh.Trimesh(v2, f2, process=False)
    assert m.is_watertight and m.is_winding_consistent
    assert abs(m.volume - trimesh.Trimesh(v, f).volume) < 0.01 * m.volume
    # the kept handle's loop goes around its tube (2 pi x 7 mm), not the tunnel
    assert 2 * np.pi * 0.007 * 0.9 < handles[1].length < 2 * np.pi * 0.007 * 1.3
    assert np.linalg.norm(handles[0].centre - [0, 0, 0.04]) < 0.005


def test_flat_torus_keeps_the_hole_the_cameras_see_through(fused_scans):
    scan = fused_scans["torus"]
    obj = P.cloud_to_meshes(scan.points, camera=scan.viewpoints).objects[0]
    centre = np.asarray(OBJECTS["torus"].metadata["center"])
    # no surface over the middle of the hole (a filled footprint would put a floor there)
    d = np.linalg.norm(obj.vertices[:, :2] - centre[:2], axis=1)
    assert d.min() > 0.5 * (OBJECTS["torus"].metadata["R"] - OBJECTS["torus"].metadata["r"])


def cage_list(plan) -> list[tuple[str, float]]:
    return [(r.cage.kind, float(r.length)) for r in plan.rings
            if r.cage is not None and r.cage.kind != "none"]


@pytest.mark.parametrize("method", ["poisson", "grid"])
@pytest.mark.parametrize("name", ["bottle", "mug"])
def test_scan_plan_finds_the_mesh_plans_cages(name, method, fused_scans):
    mesh = OBJECTS[name]
    want = cage_list(plan_mesh(mesh.vertices, mesh.faces, grasps=False))
    scan = fused_scans[name]
    (plan,) = P.plan_cloud(scan.points, {"perception.method": method}, camera=scan.viewpoints,
                           grasps=False)
    got = cage_list(plan)
    assert want
    for kind, length in want:  # every cage of the mesh plan, same kind, length within 5 %
        assert any(k == kind and abs(g - length) <= 0.05 * length for k, g in got), (want, got)
    assert {k for k, _ in got} <= {k for k, _ in want}  # no kind the object does not have


# the mug: the mesh plan's one grasp is on a family member at the handle's far point; the scan's
# stretched meridians settle at girth minima either side (by the table, by the handle's bend),
# where every candidate collides; the grasp stage then slides round planar sections of the
# handle's tube (cage/slide.py), each linked with the solid as the ring (test/test_slide.py)
@pytest.mark.parametrize("name", ["bottle", "mug"])
def test_scan_plan_grasps_where_the_mesh_plan_does(name, fused_scans):
    from rope_caging.grasp.grasps import Support

    mesh = OBJECTS[name]
    table = Support(normal=np.array([0.0, 0.0, 1.0]), height=0.0, source="table")
    assert plan_mesh(mesh.vertices, mesh.faces, support=table).grasps
    scan = fused_scans[name]
    (plan,) = P.plan_cloud(scan.points, camera=scan.viewpoints)
    assert plan.grasps
    # a grasp round a section of a handle: that section links the true handle's core loop (deep
    # inside the tube, so inside the reconstruction too)
    cages = {r.id: r.cage for r in plan.rings}
    for g in plan.grasps:
        if g.section_offset is not None:
            assert cages[g.ring_id].kind == "topological"
            assert any(abs(gauss_linking(g.ring_points, c)) > 0.5 for c in core_loops(mesh.metadata))


@pytest.mark.parametrize("method", ["poisson", "grid"])
@pytest.mark.parametrize("name", ["bottle", "flat_bottle"])
def test_a_genus_0_object_gets_no_topological_cage(name, method, fused_scans):
    scan = fused_scans[name]
    (plan,) = P.plan_cloud(scan.points, {"perception.method": method}, camera=scan.viewpoints,
                           grasps=False)
    assert all(r.cage is None or r.cage.kind != "topological" for r in plan.rings)
    assert plan.mesh.genus == 0


@pytest.mark.parametrize("name", ["bottle", "mug"])
def test_single_view_certifies_nothing_across_its_unseen_side(name):
    """No cage of a single view crosses its unseen back (the bottle's neck ring, a cage on its
    mesh, is withdrawn there or no cage already; the mug's handle, seen from one side, is no
    handle of the reconstruction). The withdrawal itself: test_withdrawal_..."""
    scan = scan_object(OBJECTS[name], 1, noise=0.002, seed=13)
    obj_points = scan.points[scan.labels == 0]
    (plan,) = P.plan_cloud(scan.points, {"cage.keep_all": True}, camera=scan.cameras[0].eye)
    seen = cKDTree(obj_points)
    tol = 0.012  # more than the planner's observed distance (about 9 mm here)
    for r in plan.rings:
        if r.cage is not None and r.cage.kind != "none":
            d, _ = seen.query(r.points)
            low = r.points[:, 2] < tol  # on the table: the object stands there
            assert np.all((d < tol) | low), (r.cage.kind, float(np.max(d)))
    # around the whole object (its neck, its handle's tube) the ring crosses the unseen back
    withdrawn = [r for r in plan.rings if r.cage is not None and r.cage.reason == "unobserved"]
    assert plan.cage_stats.get("unobserved", 0) == len(withdrawn)
    if withdrawn:
        assert any("did not observe" in m for m in plan.messages)
    assert not any(r.cage.kind == "topological" for r in plan.rings)
    assert any("not observed" in m for m in plan.messages)
    assert plan.input["unobserved"]["fraction"] > 0.3
    assert {g.ring_id for g in plan.grasps} <= {r.id for r in plan.rings
                                              if r.cage.kind != "none"}


def test_withdrawal_of_cages_through_unobserved_parts():
    """certify_observed on the bottle's mesh plan, with its back (y > 0) unseen: the neck cage
    goes round the back and is withdrawn with its grasps; seen whole, it stays."""
    mesh = shapes.bottle(faces_hint=4000)
    front = mesh.vertices[mesh.vertices[:, 1] < -0.002]  # the points a camera at -y saw

    def meshed(observed):
        return P.MeshedObject(vertices=mesh.vertices, faces=mesh.faces, n_points=len(front),
                              centroid=front.mean(axis=0), steps={}, method="poisson",
                              observed=observed)

    plan = plan_mesh(mesh.vertices, mesh.faces)
    cages = [r for r in plan.rings if r.cage is not None and r.cage.kind == "geometric"]
    assert cages and plan.grasps
    kinds = [r.cage.kind for r in plan.rings if r.cage is not None]
    P.certify_observed(plan, meshed(P.Observed(front, 0.004)))
    assert not any(r.cage is not None and r.cage.kind != "none" for r in plan.rings)
    assert plan.grasps == [] and plan.cage_stats["unobserved"] == len(cages)
    assert any("did not observe" in m for m in plan.messages)
    whole = plan_mesh(mesh.vertices, mesh.faces)
    n = len(whole.grasps)
    P.certify_observed(whole, meshed(P.Observed(mesh.vertices, 0.004)))
    assert len(whole.grasps) == n and [r.cage.kind for r in whole.rings if r.cage] == kinds


def test_the_scan_plan_holds_no_rope_on_geometry_the_cloud_does_not_support(monkeypatch):
    """plan_cloud hands each object's unsupported test to the plan (the reconstruction where no
    cloud point lies within 2 x (noise + spacing)): on a fused bottle scan that is the bottom it
    closed against the table and nothing the cameras saw; the bottle keeps its neck cage."""
    import rope_caging.pipeline as PL

    seen = {}
    real = PL.plan_mesh

    def spy(*a, **k):
        seen["unsupported"] = k.get("unsupported")
        return real(*a, **k)

    monkeypatch.setattr(PL, "plan_mesh", spy)
    scan = scan_object(OBJECTS["bottle"], 3, noise=0.002, seed=3)
    obj_points = scan.points[scan.labels == 0]
    (plan,) = P.plan_cloud(scan.points, {}, camera=scan.viewpoints, grasps=False)
    test = seen["unsupported"]
    assert callable(test)
    V = np.asarray(plan.vertices)
    mask = test(V)
    # the object's points above the table band (those within perception.plane_distance of
    # the table go with the table): what is unsupported lies in the bottom the table hides,
    # farther from them than the vertices the cameras saw
    above = obj_points[obj_points[:, 2] > 0.006]
    d, _ = cKDTree(above).query(V)
    assert d[mask].min() > np.median(d[~mask])
    low = V[:, 2] - V[:, 2].min() < 0.012
    assert mask.any() and np.all(low[mask])
    assert not test(above[above[:, 2] > 0.02]).any()  # the body the cameras saw supports itself
    assert any(r.cage is not None and r.cage.kind == "geometric" for r in plan.rings)


def test_a_cut_with_a_hole_is_capped_as_an_annulus():
    # a flat torus cut 5 mm above its bottom: the section is an annulus (outer and inner loop)
    m = shapes.torus()
    plane = P.Plane(np.array([0.0, 0.0, 1.0]), -0.005, 0)
    v, f, fans = P.cut_at_plane(np.asarray(m.vertices), np.asarray(m.faces), plane)
    assert fans == 0
    cut = trimesh.Trimesh(v, f)
    assert cut.is_watertight and cut.is_winding_consistent
    assert genus(cut) == 1
    R, r = m.metadata["R"], m.metadata["r"]
    half = np.sqrt(r * r - (r - 0.005) ** 2)  # half-width of the section's ring
    annulus = np.pi * ((R + half) ** 2 - (R - half) ** 2)
    flat = trimesh.Trimesh(v, f[np.all(np.abs(v[f][:, :, 2] - 0.005) < 1e-9, axis=1)])
    assert flat.area == pytest.approx(annulus, rel=0.05)


def test_an_outline_ear_clipping_refuses_still_gets_a_cap():
    # a degenerate outline: its points lie on a line
    v = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]], float)
    loop = np.array([0, 1, 2, 3])
    v2, f2, fans = P.cap_loops(v, np.zeros((0, 3), np.int64), [loop], np.array([0, 0, 1.0]))
    assert fans == 1 and len(f2) == 4 and len(v2) == 5
    he = {(int(a), int(b)) for a, b in np.concatenate([f2[:, [0, 1]], f2[:, [1, 2]],
                                                       f2[:, [2, 0]]])}
    for a, b in zip(loop, np.roll(loop, -1)):  # every loop edge, against the loop
        assert (int(b), int(a)) in he


def test_compiled_smoothing_fits_the_numpy_definition():
    """smooth_points' numba kernel (Jacobi eigenvalue range, pivoted elimination per 6x6 fit)
    moves the points where the batched numpy fits (eigvalsh, solve) do, on noisy samples of a
    thin tube and a plane with two passes, the plane-fit fallback included (too few agreeing
    neighbours where the normals are scrambled)."""
    rng = np.random.default_rng(3)
    t, z = rng.uniform(0, 2 * np.pi, 3000), rng.uniform(0, 0.05, 3000)
    tube = np.column_stack([0.007 * np.cos(t), 0.007 * np.sin(t), z])
    n_tube = tube * (1, 1, 0) / 0.007
    flat = np.column_stack([rng.uniform(-0.03, 0.03, (1500, 2)), np.zeros(1500)]) + (0.1, 0, 0)
    n_flat = np.tile((0.0, 0.0, 1.0), (1500, 1))
    n_flat[:100] = rng.normal(size=(100, 3))
    n_flat[:100] /= np.linalg.norm(n_flat[:100], axis=1, keepdims=True)
    pts = np.vstack([tube, flat])
    nrm = np.vstack([n_tube, n_flat])
    pts = pts + rng.normal(scale=0.001, size=pts.shape) * nrm
    fast = P.smooth_points(pts, nrm, 20, passes=2)
    slow = P.smooth_points(pts, nrm, 20, passes=2, compiled=False)
    moved = np.linalg.norm(fast - pts, axis=1)
    assert np.median(moved) > 2e-4  # the smoothing does something
    assert np.abs(fast - slow).max() < 1e-12


def test_support_plane_is_found_the_same_on_every_run():
    """A tilted table under a box and 5 % outliers: the fitted plane is within 0.2 degrees and
    0.5 mm of the true one, holds the table's points, and comes out bit for bit the same on every
    run and for the same seed (open3d's parallel RANSAC gave another plane on each run)."""
    rng = np.random.default_rng(3)
    n_true = np.array([0.1, -0.2, 1.0]) / np.linalg.norm([0.1, -0.2, 1.0])
    u = np.cross(n_true, [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(n_true, u)
    ab = rng.uniform(-0.2, 0.2, size=(6000, 2))
    table = ab[:, :1] * u + ab[:, 1:] * v + 0.4 * n_true + rng.normal(0, 0.001, (6000, 1)) * n_true
    box = rng.uniform(-0.05, 0.05, size=(3000, 3)) + 0.4 * n_true + 0.06 * n_true
    noise = rng.uniform(-0.3, 0.5, size=(450, 3))
    pts = np.concatenate([table, box, noise])[rng.permutation(9450)]
    planes = [P.fit_support_plane(pts, 0.005, 1000, 7)[0] for _ in range(3)]
    for pl in planes[1:]:
        assert np.array_equal(pl.normal, planes[0].normal) and pl.offset == planes[0].offset
    pl = planes[0]
    assert np.degrees(np.arccos(abs(pl.normal @ n_true))) < 0.2
    assert abs(pl.height(table).mean()) < 5e-4
    assert pl.inliers >= 0.99 * len(table)
    assert pl.normal @ n_true > 0  # up is towards the box standing on it
    with pytest.raises(InputError, match="collinear"):
        P.fit_support_plane(np.outer(np.linspace(0, 1, 50), [1.0, 2.0, 3.0]), 0.005, 100, 0)
    with pytest.raises(InputError, match="non-finite"):
        P.fit_support_plane(np.vstack([pts, [[np.nan, 0.0, 0.0]]]), 0.005, 100, 0)


def test_a_cloud_meshes_the_same_on_every_run(fused_scans):
    """Replaying the same cloud gives the same mesh, bit for bit (what a rosbag test relies on)."""
    scan = fused_scans["mug"]
    a, b = (P.cloud_to_meshes(scan.points, camera=scan.viewpoints, all_objects=False)
            for _ in range(2))
    assert np.array_equal(a.objects[0].vertices, b.objects[0].vertices)
    assert np.array_equal(a.objects[0].faces, b.objects[0].faces)
    assert np.array_equal(a.plane.normal, b.plane.normal) and a.plane.offset == b.plane.offset


def test_the_cheap_conditioning_test_never_contradicts_the_eigenvalues():
    """The smoothing's Cholesky bound (_surely_conditioned) only says "well conditioned" where
    the eigenvalues (numpy's eigvalsh) say so, at condition numbers from 1 to 1e12 around the
    1e8 threshold, and it does say so for most of the well-conditioned ones (it is what saves
    the Jacobi rotations); indefinite matrices are never passed."""
    rng = np.random.default_rng(5)
    m, x = np.empty((6, 6)), np.empty(6)
    said, well = 0, 0
    for cond in np.logspace(0, 12, 400):
        q, _ = np.linalg.qr(rng.normal(size=(6, 6)))
        eig = np.geomspace(1.0, 1.0 / cond, 6) * rng.uniform(0.1, 10.0)
        a = (q * eig) @ q.T
        a = 0.5 * (a + a.T)
        lam = np.linalg.eigvalsh(a)
        sure = P._surely_conditioned(a, m, x)
        if sure:
            assert lam[0] > 1e-8 * lam[-1]
        if cond < 1e6:
            well += 1
            said += sure
        assert not P._surely_conditioned(-a, m, x)
    assert said >= 0.9 * well


def test_one_clean_piece_is_told_from_what_open3ds_clean_up_would_change():
    """_one_clean_piece (which lets the Poisson clean-up skip open3d's clustering) answers for
    one edge-connected piece without degenerate or repeated faces, open edges or not, saying
    whether an edge has more than two faces, and gives None for two pieces touching only at a
    vertex, a repeated face (either winding), a degenerate face and two separate pieces."""
    tet = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])
    assert P._one_clean_piece(tet) is False
    assert P._one_clean_piece(tet[:3]) is False  # open, still one piece
    fin = np.vstack([tet, [[0, 1, 4]]])  # a third face on edge 0-1
    assert P._one_clean_piece(fin) is True
    touching = np.vstack([tet, tet + 3])  # vertex 3 shared, no edge
    assert P._one_clean_piece(touching) is None
    assert P._one_clean_piece(np.vstack([tet, tet + 4])) is None
    assert P._one_clean_piece(np.vstack([tet, tet[:1]])) is None
    assert P._one_clean_piece(np.vstack([tet, tet[:1, ::-1]])) is None
    assert P._one_clean_piece(np.vstack([tet, [[0, 1, 1]]])) is None


def test_handles_the_reconstructions_disagree_on_certify_no_cage():
    """A pitcher with a bottle 3 cm away: the bottle hides part of the pitcher from one camera,
    and the grid's two surfaces (1 and 2 handles) and the octree's (2) disagree. A topological
    cage must be linked with a handle the object has: by this test's own Gauss linking with the
    pitcher's analytic handle core, every topological ring of the plan is; and where the
    octree's surface has more handles than the object, none is certified (the extra one made a
    66 mm ring at the rim a 'topological cage' linked with nothing real)."""
    table = household_objects()
    pitcher, bottle = table["pitcher"], table["bottle"]
    cp = np.asarray(pitcher.vertices)[:, :2].mean(axis=0)
    cb = np.asarray(bottle.vertices)[:, :2].mean(axis=0)
    a = place(pitcher, -cp)
    b0 = place(bottle, -cb)
    dx = float(np.asarray(a.vertices)[:, 0].max() - np.asarray(b0.vertices)[:, 0].min()) + 0.03
    b = place(b0, (dx, 0.0))
    top = float(max(np.asarray(a.vertices)[:, 2].max(), np.asarray(b.vertices)[:, 2].max()))
    cams = ring_cameras(3, distance=0.7, target=(0.5 * dx, 0.0, 0.5 * top), width=400, height=300)
    scan = scan_full([a, b], cams, noise=0.002, seed=3)
    plans = P.plan_cloud(scan.points, {}, camera=scan.viewpoints, all_objects=True, grasps=False)
    core = [L + np.array([-cp[0], -cp[1], 0.0]) for L in core_loops(pitcher.metadata)]
    near = [pl for pl in plans if np.linalg.norm(np.asarray(pl.vertices)[:, :2].mean(axis=0)) < 0.05]
    assert len(near) == 1
    plan = near[0]
    for r in plan.rings:
        if r.cage is not None and r.cage.kind == "topological":
            assert any(abs(gauss_linking(r.points, L)) > 0.5 for L in core), r.length
    if plan.mesh.genus > 1:
        assert not any(r.cage is not None and r.cage.kind == "topological" for r in plan.rings)
        assert any("not resolved by the cloud" in m for m in plan.messages)
