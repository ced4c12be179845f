"""rope_caging.model.libm: the C library's results, elementwise, whatever numpy's SIMD code does."""
import math

import numpy as np

from rope_caging.model import libm


def test_atan2_is_the_c_librarys_for_every_element():
    rng = np.random.default_rng(7)
    y = np.concatenate([rng.normal(size=5000), rng.normal(size=5000) * 1e-12,
                        [0.0, -0.0, 1.0, -1.0, np.inf, -np.inf, np.nan, 1e-310]])
    x = np.concatenate([rng.normal(size=5000), rng.normal(size=5000) * 1e6,
                        [0.0, -0.0, -0.0, 0.0, 1.0, np.inf, 1.0, -1e-310]])
    got = libm.atan2(y, x)
    want = np.array([math.atan2(a, b) for a, b in zip(y.tolist(), x.tolist())])
    assert got.dtype == np.float64 and got.shape == y.shape
    same = (got == want) | (np.isnan(got) & np.isnan(want))
    assert same.all()
    assert np.signbit(got[np.isfinite(got)]).tolist() == np.signbit(want[np.isfinite(want)]).tolist()


def test_atan2_broadcasts_like_numpy():
    y = np.array([[1.0], [2.0]])
    x = np.array([1.0, -1.0, 0.5])
    assert libm.atan2(y, x).shape == np.arctan2(y, x).shape == (2, 3)
    np.testing.assert_allclose(libm.atan2(y, x), np.arctan2(y, x), rtol=1e-15)
