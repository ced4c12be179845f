"""Every demo object of the README runs through the command line, at the face count asked for:
the one planned with grasps in a process of its own (python -m rope_caging.cli), the others
through the same entry point in this process (the start-up of a process is that one's test)."""
import re
import subprocess
import sys

import pytest

from rope_caging.cli import main
from rope_caging.objects.shapes import SHAPES

# objects whose grasp stage is cheap enough to run here; the others plan without grasps
WITH_GRASPS = {"bottle"}


@pytest.mark.parametrize("name", sorted(SHAPES))
def test_demo_object_runs_without_a_traceback(name, capsys):
    argv = ["demo", name]
    if name in WITH_GRASPS:
        r = subprocess.run([sys.executable, "-m", "rope_caging.cli", *argv], capture_output=True,
                           text=True, timeout=600)
        assert "Traceback" not in r.stderr, r.stderr
        code, out, err = r.returncode, r.stdout, r.stderr
    else:
        code = main(argv + ["--no-grasps"])
        out, err = capsys.readouterr()
    assert code == 0, err
    m = re.search(r"faces, genus (\d+)", out)
    assert m, out
    cages = re.search(r"cage: (\d+) topological, (\d+) geometric", out)
    assert cages, out
    expected_genus = SHAPES[name](faces_hint=1000).metadata["genus"]
    assert int(m.group(1)) == expected_genus
    # a handle is a topological cage: at least one per handle, at the default tessellation
    assert int(cages.group(1)) >= expected_genus, out
    if name in WITH_GRASPS:
        assert re.search(r"grasps: [1-9]\d* collision-free", out), out


@pytest.mark.parametrize("name", sorted(SHAPES))
@pytest.mark.parametrize("faces", [500, 2000, 6000, 20000])
def test_faces_hint_is_honoured_within_30_percent(name, faces):
    mesh = SHAPES[name](faces_hint=faces)
    assert 0.7 * faces <= len(mesh.faces) <= 1.3 * faces, len(mesh.faces)
    assert mesh.is_watertight and mesh.body_count == 1
