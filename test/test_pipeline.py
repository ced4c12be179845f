"""The ring pipeline end to end on objects built in code: necks, handles, holes, blobs."""
import numpy as np
import pytest
import trimesh

from checks import (certificate_error, consecutive_share_a_face, separates, separates_where,
                    winding_number)
from helpers import KEEP_ALL, planned


def test_bottle_gets_a_separating_ring_at_its_neck():
    mesh, plan = planned("bottle", 4000)
    top = plan.rings[0]
    assert top.separating
    # the narrowest cross-section by slicing
    zs = np.linspace(0.02 * mesh.bounds[1, 2], 0.98 * mesh.bounds[1, 2], 300)
    lengths = []
    for z in zs:
        s = mesh.section(plane_origin=[0, 0, z], plane_normal=[0, 0, 1])
        lengths.append(np.inf if s is None else
                       float(sum(np.linalg.norm(np.diff(d, axis=0), axis=1).sum() for d in s.discrete)))
    i = int(np.argmin(lengths))
    assert top.length == pytest.approx(lengths[i], rel=0.05)
    assert top.points[:, 2].mean() == pytest.approx(zs[i], rel=0.05)
    assert top.points[:, 2].mean() == pytest.approx(mesh.metadata["neck_z"], rel=0.05)


def test_mug_gets_a_non_separating_ring_on_its_handle():
    mesh, plan = planned("mug", 5000)
    md = mesh.metadata
    c = np.asarray(md["handle_center"])
    handle = [r for r in plan.rings if not r.separating
              and np.linalg.norm(r.points.mean(axis=0) - c) < md["handle_radius"] + 2 * md["handle_tube"]]
    assert handle
    best = min(handle, key=lambda r: r.length)
    # around the tube: about 2*pi*tube
    assert best.length == pytest.approx(2 * np.pi * md["handle_tube"], rel=0.1)
    tm = trimesh.Trimesh(plan.vertices, plan.faces, process=False)
    assert not separates(tm, best.points)


@pytest.mark.parametrize("shape", ["sphere", "ellipsoid"])
def test_blobs_without_a_waist_get_no_ring(shape):
    _, plan = planned(shape, 1280)
    assert plan.rings == []


@pytest.mark.parametrize("shape,genus,kw", [("torus", 1, ()), ("genus2", 2, ()), ("genus3", 3, ()),
                                            ("torus", 1, (("upright", True),))])
def test_genus_g_gets_g_non_separating_rings(shape, genus, kw):
    _, plan = planned(shape, 3000, **dict(kw))
    assert plan.mesh.genus == genus
    non_sep = [r for r in plan.rings if not r.separating]
    assert len(non_sep) >= genus


@pytest.mark.parametrize("shape", ["bottle", "mug", "genus2", "chair"])
def test_every_ring_is_certified_on_surface_with_inward_normals(shape):
    _, plan = planned(shape, 3000, params=KEEP_ALL)  # every certified ring, cage or not
    tm = trimesh.Trimesh(plan.vertices, plan.faces, process=False)
    assert plan.rings
    for r in plan.rings:
        w = r.where()
        assert certificate_error(tm, w) < 1e-4
        assert consecutive_share_a_face(plan.faces, w)
        assert np.allclose(np.linalg.norm(r.normals, axis=1), 1)
        # inward: stepping along the normal from the surface goes inside the solid
        probe = r.points + 1e-3 * tm.scale * r.normals
        assert np.mean(winding_number(plan.vertices, plan.faces, probe) > 0.5) > 0.9
        assert r.length <= r.initial_length * (1 + 1e-12)
        assert separates_where(len(plan.vertices), plan.faces, w) == r.separating


def test_rings_are_ranked_cages_first_then_score_support_moved():
    _, plan = planned("bottle", 4000, params=KEEP_ALL)
    kinds = [r.cage.kind for r in plan.rings]
    order = {"topological": 0, "geometric": 1, "none": 2}
    assert [order[k] for k in kinds] == sorted(order[k] for k in kinds)
    keys = [(r.cage.kind == "none", -r.score, -r.support, -r.moved) for r in plan.rings]
    assert keys == sorted(keys)
    assert [r.id for r in plan.rings] == list(range(len(plan.rings)))
    # the paper's score (how far the ring moved) is kept for every ring
    assert all(r.moved >= 0 for r in plan.rings) and max(r.moved for r in plan.rings) > 0


def test_merged_rings_count_their_support():
    _, plan = planned("torus", 3000, params=KEEP_ALL)
    assert sum(r.support for r in plan.rings) == plan.stats["converged"] - plan.stats["failed_certificate"]
    assert max(r.support for r in plan.rings) > 1


def test_chair_morse_relation_and_ground():
    _, plan = planned("chair", 4000)
    c = plan.critical_counts()
    assert plan.field.ground_regions == 4 and plan.field.ground_euler == 4
    assert 4 - (c["split"] + c["merge"]) + c["tail"] == 2


def _violations(plan, grasps, p):
    from test_grasps import hand_violations, surface_samples

    tm = trimesh.Trimesh(plan.vertices, plan.faces, process=False)
    surface = surface_samples(tm, 30000)
    return [v for g in grasps for v in hand_violations(tm, surface, g, p)]


def test_bottle_plan_has_collision_free_grasps_at_its_neck():
    from rope_caging.model.params import Params

    mesh, plan = planned("bottle", 4000, grasps=True)
    neck = plan.rings[0]
    at_neck = [g for g in plan.grasps if g.ring_id == neck.id]
    assert len(at_neck) >= 4, plan.rejections
    assert _violations(plan, at_neck, Params()) == []
    for g in at_neck:
        assert abs(g.sample[2] - mesh.metadata["neck_z"]) < 0.05 * mesh.metadata["neck_z"]


def test_mug_plan_has_collision_free_grasps_on_its_handle():
    from rope_caging.model.params import Params

    # the default hand cannot curl into the generated handle's 1.5 cm gap (README: what the
    # default hand serves), so it grasps the mug by a loop through the handle: a ring linked
    # with the handle (checked here by a winding number of our own), which no rope length frees
    mesh, plan = planned("mug", 5000, grasps=True)
    md = mesh.metadata
    c, n = np.asarray(md["handle_center"]), np.asarray(md["handle_normal"], float)
    through = set()
    for r in plan.rings:
        # the handle's core circle bounds a disk in its plane (centre c, normal n, radius R):
        # a loop through the handle crosses that disk an odd number of times
        h = (r.points - c) @ n
        side = h >= 0.0  # a point on the plane counts on one side: each crossing once
        k = np.flatnonzero(side != np.roll(side, -1))
        a, b = r.points[k], np.roll(r.points, -1, axis=0)[k]
        t = h[k] / (h[k] - np.roll(h, -1)[k])
        hit = a + t[:, None] * (b - a)
        if np.count_nonzero(np.linalg.norm(hit - c, axis=1) < md["handle_radius"]) % 2:
            through.add(r.id)
    assert through and all(plan.rings[i].cage.kind == "topological" for i in range(len(plan.rings))
                           if plan.rings[i].id in through)
    held = [g for g in plan.grasps if g.ring_id in through]
    assert held, plan.rejections
    assert _violations(plan, held, Params()) == []


def test_a_gripper_too_large_gets_no_grasp_and_says_why():
    from rope_caging.pipeline import plan_mesh
    from rope_caging.objects.shapes import bottle

    m = bottle(faces_hint=3000)
    plan = plan_mesh(m.vertices, m.faces, {"gripper.palm_size": [0.03, 0.5, 0.5],
                                          "gripper.palm_offset": [-0.015, 0.0, 0.0], "tau_g": 0.01})
    assert plan.grasps == [] and plan.rejected_grasps > 0
    assert any("no collision-free caging grasp" in m for m in plan.messages)
    assert {"palm_collision", "table"} & set(plan.rejections)  # a 50 cm palm reaches the table
