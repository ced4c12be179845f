"""Where the planar model fits, the escape lengths are the analytic ones (issue 16: they must stay
so while routes follow the object): a sphere head (2 pi R), thin disks (between 4 R and this file's
explicit route), hourglass waists (margin 2 pi depth), a waist too shallow to hold a rope, the same
object at x0.1 and x10 with its lengths scaled, and turned 90 degrees with its ``up``. Expected
values come from each solid's own construction and test_cage's exact plane sections."""
import math

import numpy as np
import pytest

from rope_caging.objects.shapes import revolved
from rope_caging.pipeline import plan_mesh

from test_cage import _ease, route_barrier

NECK = 0.008  # waist radius of the sphere head and the disks [m]
HEAD = 0.020  # sphere head radius [m]
HOUR_R = 0.03  # hourglass radius away from its waist [m]
LENGTHS = ("ground_tolerance", "cage.min_margin", "cage.rope_radius")  # [m] parameters that scale


def plan(mesh, up=None, **params):
    return plan_mesh(mesh.vertices, mesh.faces, params, up=up, grasps=False)


def sphere_head(faces=12000):
    """Body, shoulder, a strict waist NECK at z = 0.10 flaring into a sphere of radius HEAD (the
    flare meets the sphere where it has radius HEAD / 2, with the sphere's own slope)."""
    Rb = 0.03
    t0 = math.asin(0.5)  # the sphere's angle from its bottom at the junction
    zj = 0.115
    zc = zj + HEAD * math.cos(t0)
    t = np.linspace(t0, math.pi, 120)
    arc = np.column_stack([HEAD * np.sin(t), zc - HEAD * np.cos(t)])
    arc[-1, 0] = 0.0
    return revolved([np.array([[0, 0], [Rb, 0]]), np.array([[Rb, 0], [Rb, 0.07]]),
                     _ease(0.07, 0.10, Rb, NECK), _ease(0.10, zj, NECK, HEAD * math.sin(t0)), arc],
                    faces, name="sphere_head", neck_z=0.10)


def disk_head(radius, faces=16000, thick=0.002):
    """Body, shoulder, a strict waist NECK at z = 0.10, a thin disk of ``radius`` x ``thick`` on
    the neck at z = 0.107, a short stub above it."""
    Rb, top = 0.03, 0.107
    return revolved([np.array([[0, 0], [Rb, 0]]), np.array([[Rb, 0], [Rb, 0.07]]),
                     _ease(0.07, 0.10, Rb, NECK), _ease(0.10, top, NECK, 0.010),
                     np.array([[0.010, top], [radius, top]]),
                     np.array([[radius, top], [radius, top + thick]]),
                     np.array([[radius, top + thick], [0.010, top + thick]]),
                     np.array([[0.010, top + thick], [0.010, top + thick + 0.008]]),
                     np.array([[0.010, top + thick + 0.008], [0, top + thick + 0.008]])],
                    faces, name="disk_head", neck_z=0.10)


def hourglass(depth, faces=8000, scale=1.0):
    """Two cylinders of radius HOUR_R joined by a smooth waist ``depth`` deep at z = 0.06 (a strict
    minimum of the radius), 0.12 high; every length times ``scale``."""
    R, h = HOUR_R, 0.12
    mesh = revolved([np.array([[0, 0], [R, 0]]), np.array([[R, 0], [R, 0.03]]),
                     _ease(0.03, 0.06, R, R - depth), _ease(0.06, 0.09, R - depth, R),
                     np.array([[R, 0.09], [R, h]]), np.array([[R, h], [0, h]])],
                    faces, name="hourglass", neck_z=0.06)
    if scale != 1.0:
        mesh.apply_scale(scale)
    return mesh


def _waist(p, z, tol):
    """The one ring returned, checked to lie at height z."""
    assert len(p.rings) == 1, [(r.length, r.cage.kind, r.cage.reason) for r in p.rings]
    ring = p.rings[0]
    assert ring.cage.kind == "geometric"
    assert abs(ring.points[:, 2].mean() - z) < tol
    return ring


def test_sphere_head_escapes_over_its_equator():
    mesh = sphere_head()
    ring = _waist(plan(mesh), 0.10, 0.003)
    assert ring.length == pytest.approx(2 * math.pi * NECK, rel=0.01)
    # the equator is the largest section of every upright route: 2 pi R, the polygon a little less
    assert ring.cage.escape_length == pytest.approx(2 * math.pi * HEAD, rel=0.005)
    assert ring.cage.escape_length <= route_barrier(mesh, ring.points, True, [0, 0, 1]) * 1.001


@pytest.mark.parametrize("radius", [0.02, 0.03])
def test_thin_disk_is_passed_between_4r_and_an_explicit_route(radius):
    mesh = disk_head(radius)
    ring = _waist(plan(mesh), 0.10, 0.003)
    esc = ring.cage.escape_length
    # no loop shorter than 4 R passes a disk (its width, twice); tilted, one passes it in less
    # than its rim: never above this file's explicit sweeps, upright to nearly edgewise
    assert 4 * radius <= esc <= 0.9 * 2 * math.pi * radius
    for tilt in (0, 60, 80, 85, 88):
        t = math.radians(tilt)
        assert esc <= route_barrier(mesh, ring.points, True, [math.sin(t), 0, math.cos(t)]) * 1.001


@pytest.mark.parametrize("depth", [0.003, 0.010])
def test_hourglass_margin_is_two_pi_depth(depth):
    mesh = hourglass(depth)
    ring = _waist(plan(mesh), 0.06, 0.002)
    assert ring.length == pytest.approx(2 * math.pi * (HOUR_R - depth), rel=0.01)
    assert ring.cage.escape_length == pytest.approx(2 * math.pi * HOUR_R, rel=0.005)
    assert ring.cage.margin == pytest.approx(2 * math.pi * depth, rel=0.03)
    for side_up in (True, False):  # either way off: at most the cylinder's own sections
        axis = [0, 0, 1] if side_up else [0, 0, -1]
        assert ring.cage.escape_length <= route_barrier(mesh, ring.points, side_up, axis) * 1.001


def test_a_waist_shallower_than_the_margin_is_no_cage():
    mesh = hourglass(0.0005)  # margin 2 pi 0.5 mm = 3.1 mm, below the default 6 mm
    assert plan(mesh).rings == []
    every = plan(mesh, **{"cage.keep_all": True}).rings
    waist = [r for r in every if abs(r.points[:, 2].mean() - 0.06) < 0.002
             and r.cage.reason != "duplicate_family"]
    assert waist and all(r.cage.kind == "none" for r in waist)
    assert all(r.cage.margin is None or r.cage.margin < 0.006 for r in waist)


@pytest.mark.parametrize("scale", [0.1, 10.0])
def test_scaled_hourglass_scales_its_escape(scale):
    from rope_caging.model.params import Params

    depth = 0.010
    base = _waist(plan(hourglass(depth)), 0.06, 0.002).cage
    defaults = Params()
    lengths = {k: defaults[k] * scale for k in LENGTHS}
    ring = _waist(plan(hourglass(depth, scale=scale), **lengths), 0.06 * scale, 0.002 * scale)
    assert ring.cage.escape_length == pytest.approx(2 * math.pi * HOUR_R * scale, rel=0.005)
    assert ring.cage.margin == pytest.approx(2 * math.pi * depth * scale, rel=0.03)
    assert ring.cage.margin / scale == pytest.approx(base.margin, rel=0.01)


def test_sphere_head_turned_90_degrees_with_its_up():
    mesh = sphere_head()
    upright = _waist(plan(mesh), 0.10, 0.003).cage
    turned = mesh.copy()
    turned.apply_transform(np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1.0]]))
    p = plan(turned, up=[0.0, -1.0, 0.0])  # the old +z is now -y
    assert len(p.rings) == 1
    ring = p.rings[0]
    assert ring.cage.kind == "geometric"
    assert abs(-ring.points[:, 1].mean() - 0.10) < 0.003
    assert ring.cage.escape_length == pytest.approx(2 * math.pi * HEAD, rel=0.005)
    assert ring.cage.margin == pytest.approx(upright.margin, rel=0.01)
