"""The launch test's bag: written with rosbags (mcap and sqlite3), read back, replayed at the
recorded pace, and its messages turned into planner inputs (no ROS needed)."""
from __future__ import annotations

import numpy as np
import bag_replay  # test/launch (pytest pythonpath, setup.cfg)
import pytest

from rope_caging.model.errors import InputError
from rope_caging.pipeline import plan_mesh
from rope_caging.ros import interfaces
from rope_caging.service import planning as L


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_bag_roundtrip_and_paced_replay(tmp_path, storage):
    msgs = bag_replay.scenario("/rc_test/object_mesh")
    path = bag_replay.write_bag(tmp_path / "bag", msgs, storage)
    rows = list(bag_replay.read_bag(path))
    assert [(r[0], r[1], r[2]) for r in rows] == [(m[0], m[1], m[3]) for m in msgs]

    now = [100.0]
    sent = []

    def sleep(dt):
        assert dt > 0
        now[0] += dt

    n = bag_replay.replay(path, lambda t, ty, raw: sent.append((now[0], t, ty, raw)),
                          clock=lambda: now[0], sleep=sleep)
    assert n == 3
    assert np.allclose([s[0] - 100.0 for s in sent], [0.0, 0.5, 1.0])
    n = bag_replay.replay(path, lambda *a: None, rate=2.0, clock=lambda: now[0], sleep=sleep)
    assert n == 3

    ts = interfaces.get_typestore()
    decoded = [ts.deserialize_cdr(raw, ty) for _, _, ty, raw in sent]
    good = L.input_from_stamped_mesh(decoded[0])
    assert good.frame_id == "object" and good.stamp == bag_replay.GOOD_STAMPS[0]
    v, f = bag_replay.object_mesh()
    assert np.allclose(good.vertices, v) and np.array_equal(good.faces, f)
    with pytest.raises(InputError, match="refers to vertex"):
        L.input_from_stamped_mesh(decoded[1])
    assert L.input_from_stamped_mesh(decoded[2]).stamp == bag_replay.GOOD_STAMPS[1]


def test_replayed_object_has_a_caging_grasp():
    """What the launch test expects of the real planner, checked here without ROS."""
    plan = plan_mesh(*bag_replay.object_mesh())
    assert plan.rings and plan.grasps


def test_torus_is_closed():
    v, f = bag_replay.torus()
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert (counts == 2).all() and len(v) - len(counts) + len(f) == 0  # genus 1
    assert np.isclose(v[:, 2].min(), 0.0, atol=1e-3)
