"""What the node promises a caller, with the real planner where it matters: outputs in the
input's units, a given up wins for clouds, honest rejection counts, deadlines (anytime plans,
answers on time), face and point budgets. Expected values come from the shapes' own metadata
and from geometry computed here, not from the planner."""
from __future__ import annotations

import sys
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest

from helpers import ListLogger
from test_ros_fixtures import make_plan, torus_mesh

from rope_caging import pipeline
from rope_caging.perception import cloud as perception
from rope_caging.objects import shapes
from rope_caging.mesh import stretch
from rope_caging.model.errors import MeshError
from rope_caging.model.params import Params
from rope_caging.model.results import scale_lengths
from rope_caging.pipeline import plan_mesh
from rope_caging.ros import conversions as C
from rope_caging.ros import interfaces as I
from rope_caging.service import planning as L

TS = I.get_typestore()
T = TS.types
FAST = {"num_isovalues": 20, "samples_per_ring": 8}


def roundtrip(msg, name):
    return TS.deserialize_cdr(TS.serialize_cdr(msg, name), name)


def xyz(points):
    return np.array([[p.position.x, p.position.y, p.position.z] for p in points])


@pytest.fixture(scope="module")
def bottle():
    m = shapes.bottle(faces_hint=3000)
    return np.asarray(m.vertices), np.asarray(m.faces), m.metadata


# --- 2. units ------------------------------------------------------------------------------------

def test_a_bottle_in_millimetres_gets_answers_in_millimetres(bottle):
    v, f, md = bottle
    published = []
    params = Params({**FAST, "mesh_units": "mm"})
    core = L.PlannerCore(T, lambda: params, published.append, ListLogger())
    header = C.make_header(T, "bottle_mm", (3, 4))
    req = C.plan_grasps_request(T, header, vertices=v * 1000.0, faces=f)
    resp = roundtrip(core.handle_request(req), I.PLAN_GRASPS_RESPONSE)
    assert resp.success, resp.message
    neck_z, neck_r, height = 1000 * md["neck_z"], 1000 * md["neck_radius"], 1000 * md["height"]
    # the neck ring, in mm: on the neck's circle
    necks = [r for r in resp.plan.rings
             if abs(np.mean([p.z for p in r.points]) - neck_z) < 0.05 * neck_z]
    assert necks, [np.mean([p.z for p in r.points]) for r in resp.plan.rings]
    ring = necks[0]
    pts = np.array([[p.x, p.y, p.z] for p in ring.points])
    assert np.allclose(np.hypot(pts[:, 0], pts[:, 1]), neck_r, rtol=0.03)
    assert abs(ring.length - 2 * np.pi * neck_r) < 0.05 * 2 * np.pi * neck_r  # mm, not m
    # hands stand off the surface by about tau_g (in mm here); tips are within the bottle's extent
    tau_g_mm = 1000.0 * params["tau_g"]
    hands = xyz(resp.hand_poses.poses)
    tips = xyz(resp.finger_tips.poses)
    assert len(hands) and len(tips) == 2 * len(hands)
    assert np.all(np.abs(hands[:, 2] - neck_z) < 0.2 * height)
    assert np.all(np.hypot(hands[:, 0], hands[:, 1]) > neck_r + 0.5 * tau_g_mm)
    assert np.all(np.hypot(tips[:, 0], tips[:, 1]) < 1000 * md["radius"] + 30.0)
    assert [g.ring_id for g in resp.plan.grasps]
    g = resp.plan.grasps[0]
    assert np.isclose(np.linalg.norm([g.ring_point.x, g.ring_point.y]), neck_r, rtol=0.05)
    # pre-grasp poses, the approach distance and the widths are in mm too: each pre-grasp pose
    # stands approach_distance (mm) back from its hand pose
    pre = xyz(published[0]["pre_grasp_poses"].poses)
    assert len(pre) == len(hands)
    d_mm = 1000.0 * params["approach_distance"]
    assert np.allclose(np.linalg.norm(pre - hands, axis=1), d_mm, rtol=1e-6)
    assert all(np.isclose(m.approach_distance, d_mm) for m in resp.plan.grasps)
    assert all(neck_r < m.open_width < 10 * neck_r for m in resp.plan.grasps)  # mm, not m
    # markers are sized in mm too (marker_line_width = 2 mm), and labels give cm
    markers = published[0]["markers"].markers
    labels = [m.text for m in markers if m.ns == "ring_labels"]
    margin_cm = [float(t.split("+")[1].split()[0]) for t in labels if t.startswith("geometric +")]
    assert margin_cm and all(0.1 < v < 10.0 for v in margin_cm), labels
    rings = [m for m in markers if m.ns == "rings"]
    assert rings and np.isclose(rings[0].scale.x, 1000 * params["marker_line_width"])


def test_scale_lengths_scales_lengths_and_positions_only():
    plan = make_plan(n_rings=1, grasps_per_ring=1)
    r, g = plan.rings[0], plan.grasps[0]
    before = (r.points.copy(), r.normals.copy(), r.length, g.position.copy(), g.orientation.copy(),
              g.fingertips.copy(), g.width)
    scale_lengths(plan, 1000.0)
    assert np.allclose(r.points, 1000 * before[0]) and np.allclose(r.normals, before[1])
    assert np.isclose(r.length, 1000 * before[2])
    assert np.allclose(g.position, 1000 * before[3]) and np.allclose(g.orientation, before[4])
    assert np.allclose(g.fingertips, 1000 * before[5]) and np.isclose(g.width, 1000 * before[6])


# --- 3. up for clouds ----------------------------------------------------------------------------

def test_a_given_up_wins_over_the_table_normal():
    plane = SimpleNamespace(normal=np.array([0.0, -1.0, 0.0]))
    assert np.allclose(perception.cloud_up([0, 0, 2], plane), [0, 0, 1])
    assert np.allclose(perception.cloud_up([0, 0, 0], plane), [0, -1, 0])
    assert np.allclose(perception.cloud_up([0, 0, 0], None), [0, 0, 1])


def test_request_up_reaches_the_cloud_planner_and_zero_keeps_the_parameter():
    seen = []

    def cloud(points, params, **kw):
        seen.append(list(params["up"]))
        return [make_plan(n_rings=1, grasps_per_ring=1)]

    params = Params({"up": [0.0, 0.0, 0.0]})
    core = L.PlannerCore(T, lambda: params, lambda m: None, ListLogger(), L.Planners(None, cloud))
    pts = np.random.default_rng(0).normal(size=(50, 3))
    for up in ((0, 2, 0), (0, 0, 0)):
        req = C.plan_grasps_request(T, C.make_header(T, "cam", (1, 2)), points=pts, up=up)
        assert core.handle_request(req).success
    assert seen == [[0.0, 1.0, 0.0], [0.0, 0.0, 0.0]]  # zero: the table normal decides


def test_zero_up_means_plus_z_for_a_mesh(bottle):
    v, f, _ = bottle
    plan = plan_mesh(v, f, Params({**FAST, "up": [0.0, 0.0, 0.0]}), grasps=False)
    assert np.allclose(plan.up, [0, 0, 1]) and plan.rings


def test_cloud_plan_uses_the_given_up():
    pytest.importorskip("open3d", reason="meshing a cloud needs open3d (optional, with the "
                        "system library libusb-1.0)", exc_type=ImportError)
    from rope_caging.objects.synthetic import ring_cameras, scan_full

    sc = scan_full(shapes.bottle(), ring_cameras(3), noise=0.002, outliers=0.01, seed=1)
    coarse = {"perception.resolution": 0.005, "perception.max_faces": 3000}
    tilted = np.array([0.1, 0.0, 1.0]) / np.linalg.norm([0.1, 0.0, 1.0])
    (plan,) = perception.plan_cloud(sc.points, {**coarse, "up": tilted.tolist()},
                                    camera=sc.viewpoints, grasps=False)
    assert np.allclose(plan.up, tilted)
    (plan,) = perception.plan_cloud(sc.points, {**coarse, "up": [0.0, 0.0, 0.0]},
                                    camera=sc.viewpoints, grasps=False)
    assert np.allclose(plan.up, [0, 0, 1], atol=0.02)  # the table's normal (the table is z = 0)
    assert not np.allclose(plan.up, [0, 0, 1], atol=0)


# --- 4. diagnostics ------------------------------------------------------------------------------

def test_log_line_and_message_name_every_rejection_reason():
    plan = make_plan(n_rings=1, grasps_per_ring=1, rejected=6)
    plan.rejections = {"finger_collision": 4, "tips_cross": 2}
    out = L.Outcome(True, "", "f", (0, 0), plan=plan, input="mesh")
    line = L.summary(out)
    assert "6 rejected: finger_collision 4, tips_cross 2" in line
    assert "rejected by collision" not in line
    msg = C.caging_plan(T, plan, C.make_header(T, "f", (0, 0)))
    assert dict(zip(msg.rejection_reasons, msg.rejection_counts.tolist())) == plan.rejections


def test_real_plan_counts_add_up(bottle):
    v, f, _ = bottle
    plan = plan_mesh(v, f, Params(FAST))
    msg = roundtrip(C.caging_plan(T, plan, C.make_header(T, "f", (0, 0))), I.CAGING_PLAN)
    assert int(sum(msg.rejection_counts)) == msg.rejected_grasps == plan.rejected_grasps
    assert msg.complete


# --- 5. deadlines --------------------------------------------------------------------------------

def test_past_deadline_gives_an_incomplete_plan_that_says_so(bottle):
    v, f, _ = bottle
    plan = plan_mesh(v, f, Params(FAST), deadline=time.monotonic() - 1.0)
    assert plan.complete is False and plan.rings == [] and plan.grasps == []
    assert any(m.startswith("deadline reached: stretched 0 of") for m in plan.messages)
    assert not any("the object has no waist" in m for m in plan.messages)  # no false verdict
    assert plan.to_dict()["complete"] is False


def test_anytime_plan_keeps_only_certified_rings_of_the_full_plan(bottle, monkeypatch):
    """A fake clock that advances one second per stretching batch: a deadline 2.5 s away
    admits exactly two batches. The rings returned are rings of the complete plan."""
    v, f, _ = bottle
    full = plan_mesh(v, f, Params(FAST), grasps=False)
    clock = [1000.0]
    batches = []
    real_batch = stretch._stretch_batch

    def batch(surface, sleeves, *a):
        batches.append(len(sleeves))
        out = real_batch(surface, sleeves, *a)
        clock[0] += 1.0
        return out

    monkeypatch.setattr(stretch, "_stretch_batch", batch)
    monkeypatch.setattr(stretch, "time", SimpleNamespace(monotonic=lambda: clock[0]))
    monkeypatch.setattr(pipeline, "_late", lambda d: False)
    part = plan_mesh(v, f, Params(FAST), deadline=clock[0] + 2.5)
    # two batches of initial rings; later calls are the cage stage re-stretching perturbed rings
    # (its stability test), which certification needs and which has no deadline of its own
    restretched = part.cage_stats.get("restretched", 0)
    assert len(batches) >= 2 and sum(batches[2:]) == restretched and part.complete is False
    assert part.stats["not_stretched"] == full.initial_rings - sum(batches[:2])
    assert 0 < len(part.rings) <= len(full.rings)
    for r in part.rings:  # each kept ring is one the complete plan has too (same loop)
        assert any(abs(q.length - r.length) < 1e-6 * q.length and _near(r.points, q.points)
                   for q in full.rings), r.length


def _near(a, b, tol=1e-3):
    """Every point of polyline a within tol [m] of polyline b's segments."""
    p, q = b, np.roll(b, -1, axis=0)
    d = q - p
    t = np.clip(np.einsum("ijk,jk->ij", a[:, None, :] - p[None], d) / np.einsum("ij,ij->i", d, d),
                0, 1)
    closest = p[None] + t[..., None] * d[None]
    return float(np.linalg.norm(a[:, None, :] - closest, axis=2).min(axis=1).max()) < tol


def test_generous_deadline_changes_nothing(bottle):
    v, f, _ = bottle
    a = plan_mesh(v, f, Params(FAST))
    b = plan_mesh(v, f, Params(FAST), deadline=time.monotonic() + 3600)
    assert b.complete and len(a.rings) == len(b.rings) and len(a.grasps) == len(b.grasps)
    for x, y in zip(a.rings, b.rings):
        assert np.allclose(x.points, y.points)


class Blocking:
    """A mesh planner that waits until released (it ignores its deadline, like a stage that
    cannot be interrupted) and records the deadline it was given."""

    def __init__(self):
        self.release = threading.Event()
        self.deadlines = []

    def mesh(self, vertices, faces, params=None, up=None, deadline=None):
        self.deadlines.append(deadline)
        self.release.wait(120)
        return make_plan(n_rings=1, grasps_per_ring=1)


def _mesh_request(timeout):
    v, f = torus_mesh(nu=8, nv=4)
    return C.plan_grasps_request(T, C.make_header(T, "o", (1, 2)), vertices=v, faces=f,
                                 timeout=timeout)


def test_service_answers_at_its_deadline_even_if_planning_goes_on():
    slow = Blocking()
    log = ListLogger()
    core = L.PlannerCore(T, Params, lambda m: None, log, L.Planners(slow.mesh, None))
    t0 = time.monotonic()
    resp = core.handle_request(_mesh_request(0.05))
    assert not slow.release.is_set()  # answered while the plan was still running
    assert not resp.success and "no plan within the timeout of 0.05 s" in resp.message
    assert slow.deadlines[0] is not None and abs(slow.deadlines[0] - (t0 + 0.05)) < 0.05
    # two overdue plans: the next request is refused at once, saying why
    core.handle_request(_mesh_request(0.05))
    busy = core.handle_request(_mesh_request(0.05))
    assert not busy.success and busy.message.startswith("busy: 2 earlier plans")
    slow.release.set()
    for _ in range(1200):
        if core._overdue == 0 and len([m for _, m in log.records if "result dropped" in m]) == 2:
            break
        time.sleep(0.05)
    assert core._overdue == 0
    ok = core.handle_request(_mesh_request(5.0))
    assert ok.success, ok.message


def test_planning_timeout_parameter_reaches_the_planner_and_zero_means_none():
    seen = []

    def mesh(vertices, faces, params=None, up=None, **kw):
        seen.append(kw.get("deadline"))
        return make_plan(n_rings=1, grasps_per_ring=1)

    for timeout in (30.0, 0.0):
        p = Params({"planning_timeout": timeout})
        core = L.PlannerCore(T, lambda: p, lambda m: None, ListLogger(), L.Planners(mesh, None))
        assert core.handle_request(_mesh_request(0.0)).success
        core.start()
        v, f = torus_mesh(nu=8, nv=4)
        core.submit("stamped_mesh", C.make_stamped_mesh(T, C.make_header(T, "o", (0, 0)), v, f))
        assert core.worker.wait_idle(60)
        core.stop()
    assert seen[0] is not None and seen[1] is not None and seen[2:] == [None, None]


def test_bad_request_timeout_is_refused():
    core = L.PlannerCore(T, Params, lambda m: None, ListLogger(), L.Planners(None, None))
    resp = core.handle_request(_mesh_request(-1.0))
    assert not resp.success and "timeout must be" in resp.message


# --- 6. budgets ----------------------------------------------------------------------------------

def test_face_budget_decimates_says_so_and_still_finds_the_neck():
    m = shapes.bottle(faces_hint=20000)
    v, f, md = np.asarray(m.vertices), np.asarray(m.faces), m.metadata
    plan = plan_mesh(v, f, Params({**FAST, "max_faces": 6000}))
    assert plan.mesh.faces <= 6000 and plan.mesh.repairs["decimated_faces"] == len(f) - plan.mesh.faces
    assert any(f"decimated the mesh from {len(f)} to {plan.mesh.faces} faces by vertex "
               f"clustering" in x for x in plan.messages)
    neck = [r for r in plan.rings if r.separating
            and abs(np.mean(r.points[:, 2]) - md["neck_z"]) < 0.05 * md["neck_z"]]
    assert neck
    assert np.allclose(np.hypot(neck[0].points[:, 0], neck[0].points[:, 1]), md["neck_radius"],
                       rtol=0.05)
    assert plan.vertices[:, 2].max() == pytest.approx(md["height"], abs=1e-3)


def test_face_budget_keeps_a_torus_a_torus():
    from rope_caging.mesh.prepare import prepare_mesh

    v, f = torus_mesh(nu=120, nv=40)
    surf, info = prepare_mesh(v, f, Params({"max_faces": 2000}))
    assert info.faces <= 2000 and surf.genus == 1 and info.repairs["decimated_faces"] > 0
    assert "decimated_quadric" not in info.repairs  # clustering kept the topology


def _broken_clustering(V, F, budget, shift=0.0):
    return V, np.vstack([F, F[:1]])[:, [0, 1, 2]][: len(F) - 5]  # open: a topology change


def test_face_budget_falls_back_to_quadric_decimation(bottle, monkeypatch):
    from rope_caging.mesh import prepare

    v, f, _ = bottle
    monkeypatch.setattr(prepare, "cluster_vertices", _broken_clustering)
    pytest.importorskip("fast_simplification", reason="the quadric fallback needs "
                        "fast_simplification (a dependency in setup.py)")
    plan = plan_mesh(v, f, Params({**FAST, "max_faces": 2000}), grasps=False)
    assert plan.mesh.faces <= 2000 and plan.mesh.repairs["decimated_quadric"] == 1
    assert any("by quadric decimation" in m for m in plan.messages)


def test_face_budget_without_a_library_is_a_clear_error(bottle, monkeypatch):
    from rope_caging.mesh import prepare

    v, f, _ = bottle
    monkeypatch.setattr(prepare, "cluster_vertices", _broken_clustering)
    monkeypatch.setitem(sys.modules, "fast_simplification", None)
    monkeypatch.setitem(sys.modules, "open3d", None)
    with pytest.raises(MeshError, match="pip install fast_simplification"):
        plan_mesh(v, f, Params({"max_faces": 1000}))


def test_face_budget_says_when_it_planned_the_whole_mesh(bottle, monkeypatch):
    from rope_caging.mesh import prepare

    v, f, _ = bottle
    monkeypatch.setattr(prepare, "cluster_vertices", _broken_clustering)
    monkeypatch.setattr(prepare, "quadric_decimate", lambda V, F, budget: (V, F[:-3]))  # open
    plan = plan_mesh(v, f, Params({**FAST, "max_faces": 1000}), grasps=False)
    assert plan.mesh.faces == len(f) and plan.mesh.repairs["decimation_refused"] == 1
    assert any(f"did not decimate the mesh to max_faces = 1000: every decimation tried changed "
               f"its topology; planned all {len(f)} faces" in m for m in plan.messages)
    assert not any("decimated the mesh from" in m for m in plan.messages)


def test_point_budget_is_a_seeded_subset():
    idx = perception.point_budget(1000, 100, seed=3)
    assert len(idx) == 100 and len(np.unique(idx)) == 100 and np.all(np.diff(idx) > 0)
    assert np.array_equal(idx, perception.point_budget(1000, 100, seed=3))
    assert np.array_equal(perception.point_budget(50, 100), np.arange(50))
    assert np.array_equal(perception.point_budget(50, 0), np.arange(50))
