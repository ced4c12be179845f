"""rope-caging verify (issue 16, point 5): the physics second opinion, on objects whose answer
is known from their construction - rings built here, around a torus's tube (linked: held at
any length), round a sphere and a straight bar (no waist: off at once), on the neck under a
sphere head (off at 2πR of the head) - never from the planner's own functions."""
import json
import math

import numpy as np
import pytest
import trimesh

pytest.importorskip("pybullet", reason="verify needs pybullet (pip install 'rope_caging[verify]')")

from rope_caging import cli  # noqa: E402
from rope_caging.objects import shapes  # noqa: E402
from rope_caging.verify.check import verify_plan  # noqa: E402
from rope_caging.verify.rope import Shake  # noqa: E402

FAST = Shake(directions=6, phase_s=0.2)  # short runs for the tests (the command's parameters)
RADIUS = 0.002


def circle(centre, a, b, rho, n=48):
    """(points, inward normals) of the circle centre + rho (cos t a + sin t b)."""
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    d = np.outer(np.cos(t), a) + np.outer(np.sin(t), b)
    return np.asarray(centre) + rho * d, -d


def doc_for(rings, kind="geometric", escape=None):
    """A plan's JSON as verify reads it, around rings [(points, normals)] of ours."""
    out = []
    for i, (p, n) in enumerate(rings):
        length = float(np.linalg.norm(np.roll(p, -1, axis=0) - p, axis=1).sum())
        out.append({"id": i, "length": length, "points": p.tolist(), "normals": n.tolist(),
                    "cage": {"kind": kind, "escape_length": escape}})
    return {"schema": "rope_caging.plan/1", "up": [0.0, 0.0, 1.0], "rings": out,
            "params": {"mesh_units": "m", "cage": {"rope_radius": RADIUS}}}


def torus_ring(m, scale=1.0):
    R, r, c = m.metadata["R"], m.metadata["r"], np.asarray(m.metadata["center"])
    return circle(c + [R, 0, 0], [1.0, 0, 0], [0, 0, 1.0], r * scale)


def sphere_head(R=0.02, neck=0.011, faces=3000):
    """A short body, a neck cylinder of radius ``neck`` and a sphere head of radius ``R``: the
    rope round the neck gets off only over the head's equator, at 2πR."""
    body, z1, z2 = 1.35 * R, 0.02, 0.035
    zc = z2 + math.sqrt(R * R - neck * neck)
    arc = np.linspace(-math.acos(neck / R), math.pi / 2, 60)
    head = np.column_stack([R * np.cos(arc), zc + R * np.sin(arc)])
    head[0] = [neck, z2]
    pieces = [np.array([[0.0, 0.0], [body, 0.0]]), np.array([[body, 0.0], [body, z1]]),
              np.array([[body, z1], [neck, z1 + 0.004]]), np.array([[neck, z1 + 0.004], [neck, z2]]),
              head]
    return shapes.revolved(pieces, faces_hint=faces), 0.5 * (z1 + 0.004 + z2), neck


def test_a_ring_round_a_torus_tube_is_held_at_every_length():
    m = shapes.torus(R=0.04, r=0.012, faces_hint=2000)
    res = verify_plan(doc_for([torus_ring(m)], kind="topological"), np.asarray(m.vertices),
                      np.asarray(m.faces), shake=FAST, max_factor=1.8)
    rc = res.rings[0]
    assert rc.at_factor == "held"
    assert [t.outcome for t in rc.trials] == ["held", "held"]  # 1.05x and 1.8x
    assert rc.escape_hi is None and rc.agrees is True
    assert all(t.stretch < 1.03 for t in rc.trials)


@pytest.mark.parametrize("make", [
    lambda: (shapes.sphere(radius=0.03, faces_hint=1280),
             lambda m: circle([0, 0, 0.03 - 0.015], [1.0, 0, 0], [0, 1.0, 0], math.sqrt(0.03**2 - 0.015**2))),
    lambda: (shapes.rhombus_bar(faces_hint=1500, length=0.05, diagonals=(0.05, 0.03)),
             None)])
def test_no_waist_no_hold(make):
    m, ring = make()
    V = np.asarray(m.vertices)
    if ring is None:  # the bar: a loop round its middle section, the section's own hull
        mid = 0.5 * (V[:, 2].min() + V[:, 2].max())
        sec = m.section([0, 0, 1.0], [0, 0, mid]).discrete[0][:-1]
        c = sec.mean(axis=0)
        d = sec - c
        ring = (sec, -d / np.linalg.norm(d, axis=1)[:, None])
    else:
        ring = ring(m)
    res = verify_plan(doc_for([ring], kind="geometric", escape=None), V, np.asarray(m.faces),
                      shake=FAST, steps=1)
    rc = res.rings[0]
    assert rc.at_factor == "escaped"
    assert rc.escape_hi is not None and rc.escape_hi < 1.06 * rc.length


def test_the_neck_under_a_sphere_head_escapes_near_2_pi_r():
    m, z, neck = sphere_head()
    R = 0.02
    truth = 2 * math.pi * R  # a loop must pass the head's equator
    ring = circle([0, 0, z], [1.0, 0, 0], [0, 1.0, 0], neck)
    res = verify_plan(doc_for([ring], escape=truth), np.asarray(m.vertices), np.asarray(m.faces),
                      shake=FAST, steps=3)
    rc = res.rings[0]
    assert rc.at_factor == "held"
    assert rc.escape_hi is not None and rc.escape_lo is not None
    assert rc.escape_lo < rc.escape_hi
    # the bisection brackets the analytic value, within its last step and the mesh's facets
    assert 0.93 * truth < rc.escape_hi < 1.10 * truth, rc.escape_hi / truth
    assert rc.escape_lo < 1.02 * truth
    assert rc.agrees is True
    # a claim far above the truth is flagged: physics lets a shorter rope off
    res2 = verify_plan(doc_for([ring], escape=1.3 * truth), np.asarray(m.vertices),
                       np.asarray(m.faces), shake=FAST, steps=0)
    assert res2.rings[0].agrees is False and "shorter" in res2.rings[0].note
    assert "DISAGREES" in res2.text()


def test_a_rope_started_inside_the_solid_is_invalid_not_an_escape():
    m = shapes.torus(R=0.04, r=0.012, faces_hint=2000)
    p, n = torus_ring(m, scale=0.4)  # inside the tube
    res = verify_plan(doc_for([(p, n)], kind="topological"), np.asarray(m.vertices),
                      np.asarray(m.faces), shake=FAST)
    rc = res.rings[0]
    assert rc.at_factor == "invalid" and rc.escape_hi is None
    assert rc.agrees is None and "invalid" in rc.note
    assert rc.trials[0].inside > 0


# --- the command line ----------------------------------------------------------------------

@pytest.fixture()
def files(tmp_path):
    m = shapes.sphere(radius=0.03, faces_hint=1280)
    mesh = tmp_path / "sphere.ply"
    m.export(mesh)
    ring = circle([0, 0, 0.015], [1.0, 0, 0], [0, 1.0, 0], math.sqrt(0.03**2 - 0.015**2))
    plan = tmp_path / "plan.json"
    plan.write_text(json.dumps(doc_for([ring], escape=0.2)))
    return tmp_path, plan, mesh


def _err(capsys, *argv):
    assert cli.main(["verify", *map(str, argv)]) == 2
    return capsys.readouterr().err


def test_cli_errors_name_the_problem(files, capsys):
    tmp, plan, mesh = files
    assert "plan file not found" in _err(capsys, tmp / "nope.json", mesh)
    assert "mesh file not found" in _err(capsys, plan, tmp / "nope.ply")
    bad = tmp / "bad.json"
    bad.write_text("{not json")
    assert "as JSON" in _err(capsys, bad, mesh)
    other = tmp / "other.json"
    other.write_text(json.dumps({"schema": "something/1"}))
    assert "is not a plan" in _err(capsys, other, mesh)
    empty = tmp / "empty.json"
    empty.write_text(json.dumps({**json.loads(plan.read_text()), "rings": []}))
    assert "no rings" in _err(capsys, empty, mesh)
    torus = shapes.torus(R=0.04, r=0.012, faces_hint=1500)
    tmesh = tmp / "torus.ply"
    torus.export(tmesh)
    assert "not for this mesh" in _err(capsys, plan, tmesh)
    assert "no ring(s) [7]" in _err(capsys, plan, mesh, "--rings", "7")


def test_cli_writes_text_and_json(files, capsys):
    tmp, plan, mesh = files
    out = tmp / "v.json"
    assert cli.main(["verify", str(plan), str(mesh), "--directions", "6", "--phase", "0.2",
                     "--steps", "1", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "ring 0" in text and "escaped at 1.05" in text
    assert "pybullet build time" not in text
    doc = json.loads(out.read_text())
    assert doc["schema"] == "rope_caging.verify/1"
    r = doc["rings"][0]
    assert r["at_factor"] == "escaped" and r["escape_hi"] < 1.06 * r["length"]
    # a claimed escape of 0.2 m for a ring with no waist under it: the two disagree
    assert doc["disagreements"] == [0] and r["agrees"] is False
    assert len(r["trials"]) == 2 and {t["outcome"] for t in r["trials"]} == {"escaped"}
