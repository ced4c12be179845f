"""Synthetic depth scans: geometry of the hits, noise, outliers, table, determinism."""
from __future__ import annotations

import numpy as np
import pytest

try:
    import open3d  # noqa: F401
except ImportError as exc:  # also when the system library libusb-1.0 is missing
    pytest.skip(f"open3d cannot be imported ({exc}); pip install 'rope_caging[perception]'",
                allow_module_level=True)

from rope_caging.objects import shapes
from rope_caging.objects.synthetic import (OUTLIER_LABEL, TABLE_LABEL, Camera, place, ring_cameras, scan,
                                   scan_full)


@pytest.fixture(scope="module")
def sphere():
    return shapes.sphere(radius=0.04, faces_hint=2000)


def test_ring_cameras_look_at_the_target_from_the_given_distance():
    cams = ring_cameras(4, distance=0.5, elevation_deg=30.0, target=(0.1, 0.0, 0.05))
    assert len(cams) == 4
    for c in cams:
        d = np.subtract(c.eye, c.target)
        assert np.isclose(np.linalg.norm(d), 0.5)
        assert np.isclose(np.degrees(np.arcsin(d[2] / 0.5)), 30.0)
    with pytest.raises(ValueError):
        ring_cameras(0)


def test_noise_free_hits_lie_on_the_surfaces(sphere):
    r = scan_full(sphere, ring_cameras(2), noise=0.0, outliers=0.0, seed=0)
    on_sphere = r.labels == 0
    centre = np.array([0.0, 0.0, 0.04])
    assert on_sphere.sum() > 1000
    assert np.allclose(np.linalg.norm(r.points[on_sphere] - centre, axis=1), 0.04, atol=1e-3)
    assert np.allclose(r.points[r.labels == TABLE_LABEL][:, 2], 0.0, atol=1e-6)
    # every hit faces the camera that saw it (no see-through)
    eye = r.viewpoints[on_sphere]
    normal = (r.points[on_sphere] - centre) / 0.04
    assert np.all(np.einsum("ij,ij->i", normal, eye - r.points[on_sphere]) > 0)


def test_noise_is_gaussian_along_the_rays(sphere):
    clean = scan_full(sphere, ring_cameras(1), noise=0.0, outliers=0.0, seed=0)
    noisy = scan_full(sphere, ring_cameras(1), noise=0.002, outliers=0.0, seed=0)
    assert len(clean.points) == len(noisy.points)
    d = noisy.points - clean.points
    ray = clean.points - np.asarray(clean.cameras[0].eye)
    ray /= np.linalg.norm(ray, axis=1)[:, None]
    assert np.allclose(np.linalg.norm(np.cross(d, ray), axis=1), 0.0, atol=1e-9)
    along = np.einsum("ij,ij->i", d, ray)
    assert abs(along.mean()) < 2e-4 and 0.0018 < along.std() < 0.0022


def test_outliers_table_switch_and_determinism(sphere):
    a = scan_full(sphere, 3, noise=0.002, outliers=0.05, seed=7)
    b = scan_full(sphere, 3, noise=0.002, outliers=0.05, seed=7)
    c = scan_full(sphere, 3, noise=0.002, outliers=0.05, seed=8)
    assert np.array_equal(a.points, b.points) and not np.array_equal(a.points, c.points)
    hits = np.sum(a.labels != OUTLIER_LABEL)
    assert np.sum(a.labels == OUTLIER_LABEL) == round(0.05 * hits)
    assert np.all(np.isnan(a.viewpoints[a.labels == OUTLIER_LABEL]))
    no_table = scan(sphere, 3, noise=0.002, outliers=0.0, table=False, seed=7)
    assert np.all(no_table[:, 2] > 0.005)
    assert scan(sphere, 3, noise=0.002, outliers=0.05, seed=7).shape == a.points.shape


def test_several_meshes_occlude_each_other(sphere):
    left, right = place(sphere, (-0.1, 0.0)), place(sphere, (0.1, 0.0))
    cam = Camera(eye=(0.6, 0.0, 0.04), target=(0.0, 0.0, 0.04))
    r = scan_full([left, right], [cam], noise=0.0, outliers=0.0)
    # the right sphere hides the left one's centre from a camera on the +x axis
    assert np.sum(r.labels == 1) > 5 * np.sum(r.labels == 0)
    vf = (np.asarray(sphere.vertices), np.asarray(sphere.faces))
    assert len(scan_full(vf, [cam], noise=0.0, outliers=0.0).points) > 0
