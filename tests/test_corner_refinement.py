"""Edge-line corner refinement on synthetic, anti-aliased marker images with known sub-pixel corners."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from robots.corner_refinement import MAX_SHIFT_PX, refine_corners

SUPERSAMPLE = 8
REFINED_TOL_PX = 0.15  # worst corner after refinement, coarse corners off by up to 0.8 px
COARSE_NOISE_PX = 0.8


def _marker_image(corners_px: np.ndarray, size=(160, 200), seed=0) -> np.ndarray:
    """A 4x4 ArUco marker (id 7) with a white quiet zone warped onto `corners_px` (4, 2), grey uint8, with
    8x supersampled anti-aliasing and a little sensor noise."""
    h, w = size
    marker = cv2.aruco.generateImageMarker(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), 7, 60, 1)
    quiet = 20
    sheet = np.full((60 + 2 * quiet, 60 + 2 * quiet), 255, np.uint8)
    sheet[quiet:quiet + 60, quiet:quiet + 60] = marker
    src = np.array([[quiet, quiet], [quiet + 60, quiet], [quiet + 60, quiet + 60], [quiet, quiet + 60]], np.float32)
    # pixel-centre convention: a corner at x maps to x*S + (S-1)/2 in the supersampled image
    dst = (corners_px * SUPERSAMPLE + (SUPERSAMPLE - 1) / 2).astype(np.float32)
    H = cv2.getPerspectiveTransform(src - 0.5, dst)
    big = cv2.warpPerspective(sheet, H, (w * SUPERSAMPLE, h * SUPERSAMPLE), flags=cv2.INTER_LINEAR,
                              borderValue=128)
    small = cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA).astype(float)
    small += np.random.default_rng(seed).normal(0, 2.0, small.shape)
    return np.clip(small, 0, 255).astype(np.uint8)


@pytest.mark.parametrize("seed", range(4))
def test_refined_corners_are_sub_pixel_accurate(seed):
    rng = np.random.default_rng(seed)
    centre = np.array([100.0, 80.0]) + rng.uniform(-5, 5, 2)
    side = rng.uniform(28, 40)
    angle = rng.uniform(-0.6, 0.6)
    R = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    square = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * side / 2
    skew = np.array([[1.0, rng.uniform(-0.15, 0.15)], [0.0, rng.uniform(0.75, 1.0)]])  # a view at an angle
    truth = centre + square @ (R @ skew).T
    image = _marker_image(truth, seed=seed)
    coarse = truth + rng.uniform(-COARSE_NOISE_PX, COARSE_NOISE_PX, truth.shape)
    refined = refine_corners(image, [coarse])[0]
    assert np.abs(refined - truth).max() < REFINED_TOL_PX
    assert np.abs(refined - truth).max() < np.abs(coarse - truth).max()


def test_a_flat_image_leaves_the_corners_alone():
    coarse = np.array([[50.0, 50.0], [80.0, 50.0], [80.0, 80.0], [50.0, 80.0]])
    out = refine_corners(np.full((120, 120), 128, np.uint8), [coarse])[0]
    assert np.array_equal(out, coarse)
    assert refine_corners(np.zeros((10, 10), np.uint8), []) == []
    assert MAX_SHIFT_PX > COARSE_NOISE_PX
