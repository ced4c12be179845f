"""Every demo object of the README runs through the real command line, on the installed
manifold3d line, at the face count asked for."""
import re
import subprocess
import sys

import pytest

from rope_caging.objects.shapes import SHAPES

# objects whose grasp stage is cheap enough to run here; the others plan without grasps
WITH_GRASPS = {"bottle"}


@pytest.mark.parametrize("name", sorted(SHAPES))
def test_demo_object_runs_without_a_traceback(name):
    cmd = [sys.executable, "-m", "rope_caging.cli", "demo", name]
    if name not in WITH_GRASPS:
        cmd.append("--no-grasps")
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert "Traceback" not in r.stderr, r.stderr
    assert r.returncode == 0, r.stderr
    m = re.search(r"faces, genus (\d+)", r.stdout)
    assert m, r.stdout
    cages = re.search(r"cage: (\d+) topological, (\d+) geometric", r.stdout)
    assert cages, r.stdout
    expected_genus = SHAPES[name](faces_hint=1000).metadata["genus"]
    assert int(m.group(1)) == expected_genus
    # a handle is a topological cage: at least one per handle, at the default tessellation
    assert int(cages.group(1)) >= expected_genus, r.stdout
    if name in WITH_GRASPS:
        assert re.search(r"grasps: [1-9]\d* collision-free", r.stdout), r.stdout


@pytest.mark.parametrize("name", sorted(SHAPES))
@pytest.mark.parametrize("faces", [500, 2000, 6000, 20000])
def test_faces_hint_is_honoured_within_30_percent(name, faces):
    mesh = SHAPES[name](faces_hint=faces)
    assert 0.7 * faces <= len(mesh.faces) <= 1.3 * faces, len(mesh.faces)
    assert mesh.is_watertight and mesh.body_count == 1
