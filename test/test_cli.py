"""The command line: plan / demo, JSON contract, prepared mesh in double precision, clear errors."""
import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from checks import ring_location_points
from rope_caging.cli import main
from rope_caging.objects.shapes import bottle

RING_KEYS = {"id", "length", "initial_length", "support", "score", "separating", "points", "normals", "where"}


@pytest.fixture(scope="module")
def bottle_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    p = d / "bottle.stl"
    bottle(faces_hint=3000).export(p)
    return p


def test_plan_writes_the_json_contract_and_the_prepared_mesh(bottle_file, tmp_path, capsys):
    out, ply = tmp_path / "plan.json", tmp_path / "prepared.ply"
    assert main(["plan", str(bottle_file), "--json", str(out), "--save-mesh", str(ply)]) == 0
    text = capsys.readouterr().out
    assert "critical points" in text and "ring 0" in text and "time:" in text
    plan = json.loads(out.read_text())
    assert plan["schema"] == "rope_caging.plan/1"
    assert {"vertices", "faces", "components", "genus", "watertight", "bbox_diagonal"} <= plan["mesh"].keys()
    assert {"g_max", "sources", "ground_regions", "ground_euler"} <= plan["field"].keys()
    assert {"prepare", "field", "topology", "rings", "stretch", "grasps", "total"} <= plan["timing_s"].keys()
    assert plan["up"] == [0.0, 0.0, 1.0] and plan["params"]["num_isovalues"] == 50
    assert plan["params"]["gripper"]["palm_size"] and "tau_g" in plan["params"]
    for c in plan["critical_points"]:
        assert c["kind"] in ("split", "merge", "tail") and c["multiplicity"] >= 1
    assert isinstance(plan["initial_rings"], int) and plan["rings"]
    mesh = trimesh.load(ply, process=False)
    V = np.asarray(mesh.vertices, dtype=np.float64)
    # the PLY keeps double precision: where reproduces the points exactly
    raw = [line.split() for line in ply.read_text().splitlines()[9:9 + len(V)]]
    V = np.array(raw, dtype=np.float64)
    for r in plan["rings"]:
        assert RING_KEYS <= r.keys()
        P = np.array(r["points"])
        assert np.abs(ring_location_points(V, r["where"]) - P).max() < 1e-15
        assert len(r["points"]) == len(r["normals"]) == len(r["where"])
        assert not np.allclose(P[0], P[-1])  # first point not repeated
    for g in plan["grasps"]:
        assert {"ring_id", "score", "position", "orientation", "fingertips"} <= g.keys()
    assert "rejected_grasps" in plan


def test_demo_runs(capsys):
    assert main(["demo", "mug", "--faces", "2000", "--no-grasps"]) == 0
    assert "genus 1" in capsys.readouterr().out


@pytest.mark.parametrize("content,match", [
    (b"solid x\nendsolid x\n", "no faces|cannot read"),
    (b"garbage that is no mesh", "cannot read|no faces"),
])
def test_bad_files_give_one_line_errors(tmp_path, content, match):
    p = tmp_path / "bad.stl"
    p.write_bytes(content)
    r = subprocess.run([sys.executable, "-m", "rope_caging.cli", "plan", str(p)],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("rope-caging: error:")


def test_open_and_millimetre_meshes_are_refused_with_the_reason(tmp_path, capsys):
    m = trimesh.creation.icosphere(radius=0.05)
    open_mesh = trimesh.Trimesh(m.vertices, m.faces[1:], process=False)
    p = tmp_path / "open.ply"
    open_mesh.export(p)
    assert main(["plan", str(p)]) == 2
    assert "open" in capsys.readouterr().err
    big = trimesh.creation.box(extents=[100.0, 60.0, 40.0])
    q = tmp_path / "mm.stl"
    big.export(q)
    assert main(["plan", str(q)]) == 2
    assert "millimetres" in capsys.readouterr().err
    assert main(["plan", str(q), "--units", "mm", "--no-grasps"]) == 0


def test_bad_parameters_are_named(bottle_file, capsys):
    assert main(["plan", str(bottle_file), "--set", "num_isovalues=-3"]) == 2
    assert "num_isovalues" in capsys.readouterr().err
    assert main(["plan", str(bottle_file), "--set", "no_such_param=1"]) == 2
    assert "no_such_param" in capsys.readouterr().err


def test_example_bag_replays_through_the_cli(tmp_path, capsys):
    bag, out = tmp_path / "in.mcap", tmp_path / "out.mcap"
    assert main(["example-bag", str(bag), "--count", "1", "--shape", "mug"]) == 0
    assert main(["replay", str(bag), str(out), "--topics", "/object/mesh", "--quiet"]) == 0
    assert "/object/mesh" in capsys.readouterr().out
    from rosbags.rosbag2 import Reader

    with Reader(out) as r:
        topics = {c.topic for c in r.connections}
    assert {"/rope_caging/hand_poses", "/rope_caging/finger_tips", "/rope_caging/plan"} <= topics
    assert main(["replay", str(tmp_path / "missing.mcap"), str(tmp_path / "o2.mcap")]) == 2
    assert "error" in capsys.readouterr().err


def test_cloud_file_plans_like_a_mesh_and_honours_no_grasps(tmp_path, capsys):
    pytest.importorskip("open3d", reason="the point-cloud path needs open3d (and libusb-1.0)",
                        exc_type=ImportError)
    from rope_caging.perception.cloud import save_cloud
    from rope_caging.objects.synthetic import ring_cameras, scan

    cloud = tmp_path / "scan.ply"
    save_cloud(cloud, scan(bottle(), ring_cameras(3), noise=0.002, seed=1))
    out = tmp_path / "plan.json"
    assert main(["plan", str(cloud), "--no-grasps", "--json", str(out)]) == 0
    plan = json.loads(out.read_text())
    assert plan["input"]["type"] == "cloud" and plan["rings"]
    assert "grasps" not in plan["timing_s"] and plan["grasps"] == []
