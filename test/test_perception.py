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
    for step in ("normals", "smooth", "bottom", "reconstruct", "cut", "decimate", "check"):
        assert obj.steps[step] >= 0.0
    assert obj.method == "poisson"


def test_mug_from_three_views_keeps_its_handle(mug, mug_scan):
    res = P.cloud_to_meshes(mug_scan.points, camera=mug_scan.viewpoints)
    m = check_closed_manifold(res.objects[0])
    assert genus(m) == 1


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


def test_ball_pivoting_gives_a_closed_manifold_or_a_clear_error(bottle_scan):
    params = {"perception.method": "ball_pivoting"}
    try:
        res = P.cloud_to_meshes(bottle_scan.points, params, camera=bottle_scan.viewpoints)
    except InputError as exc:
        assert "no object could be meshed" in str(exc)
    else:  # if it does close, the result must still be a closed manifold
        check_closed_manifold(res.objects[0])


# --- small pieces -------------------------------------------------------------------------------


def test_ear_clip_triangulates_a_non_convex_polygon_either_way_round():
    # an L shape, area 3
    uv = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], float)
    for poly in (uv, uv[::-1]):
        tri = P.ear_clip(poly)
        assert len(tri) == 4
        a, b, c = poly[tri[:, 0]], poly[tri[:, 1]], poly[tri[:, 2]]
        cross = (b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0]
        assert np.allclose(np.sum(np.abs(cross)) / 2, 3.0)
        nxt = np.roll(poly, -1, axis=0)
        turn = np.sign(np.sum(poly[:, 0] * nxt[:, 1] - nxt[:, 0] * poly[:, 1]))
        assert np.all(np.sign(cross) == turn)  # wound like the polygon
    with pytest.raises(InputError, match="degenerate"):
        P.ear_clip(np.array([[0, 0], [1, 0], [2, 0], [3, 0]], float))


def test_cut_at_plane_closes_the_cut_flat(bottle):
    plane = P.Plane(np.array([0.0, 0.0, 1.0]), -0.05, 0)  # z = 0.05
    v, f = P.cut_at_plane(np.asarray(bottle.vertices), np.asarray(bottle.faces), plane)
    m = trimesh.Trimesh(v, f)
    assert m.is_watertight and m.is_winding_consistent and m.volume > 0
    assert m.bounds[0, 2] == pytest.approx(0.05)
    r = bottle.metadata["radius"]
    h = bottle.metadata["height"]
    assert m.volume == pytest.approx(bottle.volume - np.pi * r * r * 0.05, rel=0.01)
    assert m.bounds[1, 2] == pytest.approx(h)


def test_voxel_downsample_keeps_views_apart():
    pts = np.array([[0.0001, 0, 0], [0.0002, 0, 0], [0.0003, 0, 0], [0.5, 0, 0]])
    out, g = P.voxel_downsample(pts, 0.01, np.array([0, 0, 1, 1]))
    assert len(out) == 3 and sorted(g.tolist()) == [0, 1, 1]
    assert np.allclose(sorted(out[:, 0]), [0.00015, 0.0003, 0.5])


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
