"""Pinhole camera: back-projection is the inverse of projection."""

import numpy as np

from robots.camera import PinholeIntrinsics

PIXEL_TOL = 1e-3  # [px]


def test_backproject_then_project_gives_the_pixel_back():
    K = PinholeIntrinsics(40, 30, 35.0, 36.0, 19.5, 14.5)
    depth = np.random.default_rng(0).uniform(0.3, 4.0, (30, 40))
    depth[3, 4] = np.nan
    points = K.backproject(depth)
    assert points.shape == (30, 40, 3) and np.isnan(points[3, 4]).all()
    np.testing.assert_allclose(points[..., 2], np.where(np.isnan(depth), np.nan, depth), rtol=1e-6)
    v, u = np.mgrid[0:30, 0:40]
    ok = ~np.isnan(depth)
    uv = K.project(points[ok])
    np.testing.assert_allclose(uv, np.stack([u[ok], v[ok]], axis=1), atol=PIXEL_TOL)
