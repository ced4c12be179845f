"""Replaying bags through the planner: pairing of outputs with inputs (frame, stamp, bag time,
count), copies of the other topics, message definitions, storage formats, topic choice, and
what happens with damaged or missing bags. The bags are written here with rosbags."""
from __future__ import annotations

import io
import os

import numpy as np
import pytest
from rosbags.rosbag2 import Reader, StoragePlugin, Writer

from rope_caging.objects import shapes
from rope_caging.service.replay import BagError, output_topics, replay
from rope_caging.ros import conversions as conv
from rope_caging.ros import interfaces


CLOUD, MESH, NOTE = "/camera/points", "/object/mesh", "/note"
PC2, STAMPED, STRING = ("sensor_msgs/msg/PointCloud2", "rope_caging_interfaces/msg/StampedMesh",
                        "std_msgs/msg/String")
T0 = 1_700_000_000 * 10 ** 9
FAST = {"perception.resolution": 0.005, "perception.max_faces": 3000, "num_isovalues": 20,
        "samples_per_ring": 8}
OUT = output_topics()


def write_bag(path, messages, storage):
    """messages: (topic, type, message, bag time [ns]) -> a rosbag2 at path."""
    ts = interfaces.get_typestore()
    plugin = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}[storage]
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        conns = {}
        for topic, msgtype, msg, t in messages:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            writer.write(conns[topic], t, bytes(ts.serialize_cdr(msg, msgtype)))
    return path


def read_bag(path):
    """topic -> list of (bag time, deserialised message, raw bytes); and the connections."""
    ts = interfaces.get_typestore()
    out = {}
    with Reader(path) as reader:
        for conn, t, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t, ts.deserialize_cdr(raw, conn.msgtype),
                                                   bytes(raw)))
        return out, {c.topic: c for c in reader.connections}


def bottle_mesh():
    m = shapes.bottle()
    return np.asarray(m.vertices), np.asarray(m.faces)


def scene_messages():
    """A cloud (empty), two meshes (a bottle, a broken one) and a note on a topic that is not
    planned, with distinct frames and stamps (no open3d needed: the scanned cloud has its own
    test)."""
    types = interfaces.message_types()
    hdr = lambda frame, sec, nsec: conv.make_header(types, frame, (sec, nsec))  # noqa: E731
    v, f = bottle_mesh()
    msgs = []
    msgs.append((CLOUD, PC2, conv.points_to_cloud(types, np.zeros((0, 3)), hdr("table", 101, 7)),
                 T0 + 10 ** 8))
    msgs.append((MESH, STAMPED, conv.make_stamped_mesh(types, hdr("object", 102, 9), v, f),
                 T0 + 2 * 10 ** 8))
    bad = conv.make_stamped_mesh(types, hdr("object", 103, 11), v, f)
    bad.mesh.triangles[0].vertex_indices = np.array([0, 1, len(v) + 5], dtype=np.uint32)
    msgs.append((MESH, STAMPED, bad, T0 + 3 * 10 ** 8))
    msgs.append((NOTE, STRING, types[STRING](data="not planned, copied"), T0 + 4 * 10 ** 8))
    return msgs


@pytest.fixture(scope="module")
def scene():
    return scene_messages()


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_replay_pairs_outputs_with_inputs(tmp_path, scene, storage):
    src = write_bag(tmp_path / "in", scene, storage)
    log = io.StringIO()
    report = replay(src, tmp_path / "out", params=FAST, stream=log)
    inputs = [m for m in scene if m[0] != NOTE]
    assert len(report.timings) == len(inputs) and report.read == len(scene)
    assert report.storage == storage
    got, conns = read_bag(tmp_path / "out")
    # inputs and the unplanned topic are copied byte for byte
    ts = interfaces.get_typestore()
    for topic in (CLOUD, MESH, NOTE):
        want = [bytes(ts.serialize_cdr(m, ty)) for tp, ty, m, _ in scene if tp == topic]
        assert [raw for _, _, raw in got[topic]] == want
    # one output of each kind per input, in the input's frame, stamp and bag time
    for key in ("hand_poses", "finger_tips", "ring_samples", "plan", "markers"):
        rows = got[OUT[key]]
        assert len(rows) == len(inputs), key
        for (t, msg, _), (_, _, inp, t_in) in zip(rows, inputs):
            assert t == t_in
            header = msg.header if key != "markers" else msg.markers[0].header
            assert header.frame_id == inp.header.frame_id
            assert (header.stamp.sec, header.stamp.nanosec) == (inp.header.stamp.sec,
                                                                inp.header.stamp.nanosec)
    assert conns[OUT["hand_poses"]].msgtype == "geometry_msgs/msg/PoseArray"
    plan_conn = conns[OUT["plan"]]
    assert plan_conn.msgtype == "rope_caging_interfaces/msg/CagingPlan"
    assert "rope_caging_interfaces/Ring[] rings" in plan_conn.msgdef.data  # decodable elsewhere
    assert plan_conn.digest.startswith("RIHS01_")
    # the broken inputs say why, with empty outputs
    fails = {t.stamp: t for t in report.timings if not t.success}
    assert "empty" in fails[(101, 7)].message
    assert "refers to vertex" in fails[(103, 11)].message
    assert "median" in report.summary() and "replay:" in log.getvalue()
    ok = {t.stamp: t for t in report.timings if t.success}
    assert ok[(102, 9)].grasps > 0  # the bottle mesh is caged at its neck
    hands = {(m.header.stamp.sec, m.header.stamp.nanosec): len(m.poses)
             for _, m, _ in got[OUT["hand_poses"]]}
    tips = [len(m.poses) for _, m, _ in got[OUT["finger_tips"]]]
    assert tips == [2 * n for n in hands.values()]
    assert hands[(102, 9)] == ok[(102, 9)].grasps


def test_replay_plans_a_scanned_cloud(tmp_path):
    pytest.importorskip("open3d", reason="scanning and meshing a cloud needs open3d (optional, "
                        "with the system library libusb-1.0)", exc_type=ImportError)
    from rope_caging.objects.synthetic import ring_cameras, scan

    types = interfaces.message_types()
    pts = scan(shapes.bottle(), ring_cameras(3), noise=0.002, seed=1)
    cloud = conv.points_to_cloud(types, pts, conv.make_header(types, "table", (100, 5)))
    src = write_bag(tmp_path / "in", [(CLOUD, PC2, cloud, T0)], "mcap")
    report = replay(src, tmp_path / "out", params=FAST, progress=False)
    assert [t.stamp for t in report.timings if t.success] == [(100, 5)]
    got, _ = read_bag(tmp_path / "out")
    (row,) = got[OUT["plan"]]
    assert row[1].header.frame_id == "table" and len(row[1].rings) > 0


def test_replay_chooses_topics_and_converts_storage(tmp_path, scene):
    meshes = [m for m in scene if m[0] != CLOUD]
    src = write_bag(tmp_path / "in", meshes, "mcap")
    report = replay(src, tmp_path / "out", topics=[MESH], storage="sqlite3", progress=False,
                    namespace="/cage")
    assert report.topics == [MESH] and len(report.timings) == 2
    got, _ = read_bag(tmp_path / "out")
    assert len(got["/cage/hand_poses"]) == 2 and len(got[NOTE]) == 1
    assert list((tmp_path / "out").glob("*.db3"))
    with pytest.raises(BagError, match="not in bag.*" + MESH):
        replay(src, tmp_path / "out2", topics=["/nope"], progress=False)
    with pytest.raises(BagError, match="has type std_msgs/msg/String"):
        replay(src, tmp_path / "out3", topics=[NOTE], progress=False)
    with pytest.raises(BagError, match="exists already"):
        replay(src, tmp_path / "out", progress=False)
    only_note = write_bag(tmp_path / "notes", [m for m in scene if m[0] == NOTE], "sqlite3")
    with pytest.raises(BagError, match="no point-cloud or mesh topic"):
        replay(only_note, tmp_path / "out4", progress=False)


def test_replaying_an_output_bag_replaces_its_old_outputs(tmp_path, scene):
    meshes = [m for m in scene if m[0] == MESH]
    write_bag(tmp_path / "in", meshes, "mcap")
    replay(tmp_path / "in", tmp_path / "once", progress=False)
    report = replay(tmp_path / "once", tmp_path / "twice", progress=False)
    got, _ = read_bag(tmp_path / "twice")
    assert len(got[OUT["plan"]]) == len(meshes)
    assert any("output topic" in n for n in report.notes)


def test_a_cut_off_mcap_bag_is_replayed_up_to_the_damage(tmp_path):
    types = interfaces.message_types()
    v, f = bottle_mesh()
    msgs = []
    for i in range(8):
        t = T0 + i * 10 ** 8
        msgs.append((MESH, STAMPED, conv.make_stamped_mesh(
            types, conv.make_header(types, "object", (200 + i, 0)), v, f), t))
        # ~0.6 MB of padding per step so that the writer closes a chunk every other message
        msgs.append((NOTE, STRING, types[STRING](data="x" * 600_000), t + 1))
    src = write_bag(tmp_path / "in", msgs, "mcap")
    (mcap,) = src.glob("*.mcap")
    size = os.path.getsize(mcap)
    with open(mcap, "r+b") as fh:
        fh.truncate(int(size * 0.6))
    with pytest.raises(BagError, match="truncated or damaged") as err:
        replay(src, tmp_path / "out", progress=False)
    report = err.value.report
    assert 1 <= len(report.timings) < 8
    assert "record by record" in " ".join(report.notes)
    got, _ = read_bag(tmp_path / "out")  # closed properly: indexed and with metadata.yaml
    assert len(got[OUT["hand_poses"]]) == len(report.timings) == len(got[MESH])
    assert [m.header.stamp.sec for _, m, _ in got[OUT["plan"]]] == \
        [200 + i for i in range(len(report.timings))]


def test_unreadable_bags_are_reported(tmp_path):
    with pytest.raises(BagError, match="does not exist"):
        replay(tmp_path / "missing", tmp_path / "out", progress=False)
    bad = tmp_path / "garbage"
    bad.mkdir()
    (bad / "metadata.yaml").write_text("rosbag2_bagfile_information: [not, a, bag\n")
    (bad / "garbage_0.db3").write_bytes(b"SQLite format 3\x00" + b"\x00" * 100)
    with pytest.raises(BagError, match="cannot read bag"):
        replay(bad, tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()
