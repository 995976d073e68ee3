"""SLAM relocalisations in a sphere track: a step of the measured positions is found and taken off; a spike or a
change of motion is not taken for one."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).parent))
from test_tracking import _noisy  # noqa: E402  (synthetic PnP noise and its covariance)

from artisg.tracking import filter_poses
from artisg.tracking.slam_step import MIN_STEP_M, filter_undoing_steps, find_camera_steps, find_slam_steps

FPS = 30.0
SIGMA_POS_M = 0.001  # synthetic PnP noise per axis [m]
SIGMA_ROT_RAD = np.deg2rad(1.0)
# A 2.6 cm relocalisation: large enough for the gate to reject its first frame (as the fault set's 2 cm
# jump was on dishwasher 021, d2 33 > 27.9), after which the filter walks over to the offset.
STEP_M = np.array([-0.018, -0.009, 0.015])
STEP_FRAME = 60
STEP_OFFSET_TOL_M = 0.003  # found offset vs the true one (1 mm noise, lines through 9 frames each side)
AFTER_STEP_TOL_M = 0.003  # mean smoothed position error after the step, once undone (measured 1.2 mm)
KINK_DV_M_S = 0.3  # a hand stopping abruptly: velocity change within one frame [m/s]
# Camera track: white SLAM noise per axis [m] (the benchmark's dynamic-view camera tracks: 1.4-1.7 mm by
# white_noise_var), the fault set's 2 cm relocalisation, and a head that starts swinging at the speed
# the tabletop drawer demonstration's head did (0.9 m/s within a frame, its frames 248-260).
SIGMA_CAM_M = 0.0015
CAM_STEP_M = np.array([0.012, -0.014, 0.007])
CAM_STEP_FRAME = 80
CAM_STEP_OFFSET_TOL_M = 0.009  # found vs true offset; largest over seeds 0-299 at SIGMA_CAM_M: 8.9 mm
SWING_SPEED_M_S = 0.9


def _door(n: int):
    """A tip sweeping 0.8 rad on a 0.3 m circle at constant rate, turning with it; (t, T (n, 4, 4))."""
    t = np.arange(n) / FPS
    ang = 0.8 * t / t[-1]
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, 3] = np.stack([0.3 * np.cos(ang), 0.3 * np.sin(ang), 0.5 + 0 * ang], axis=1)
    T[:, :3, :3] = Rotation.from_rotvec(np.outer(ang, [0.0, 0.0, 1.0])).as_matrix()
    return t, T


def _after_step_error(T_est, T_true):
    return float(np.linalg.norm(T_est[STEP_FRAME:, :3, 3] - T_true[STEP_FRAME:, :3, 3], axis=1).mean())


def test_slam_step_is_found_and_taken_off():
    rng = np.random.default_rng(10)
    t, T = _door(120)
    Tm, cov = _noisy(T, rng, SIGMA_POS_M, SIGMA_ROT_RAD)
    Tm[STEP_FRAME:, :3, 3] += STEP_M
    plain = filter_poses(t, Tm, cov)
    track, T_fixed, steps = filter_undoing_steps(t, Tm, cov)
    assert [s.frame for s in steps] == [STEP_FRAME]
    assert np.linalg.norm(steps[0].offset_m - STEP_M) < STEP_OFFSET_TOL_M
    assert _after_step_error(track.T_world, T) < AFTER_STEP_TOL_M
    assert _after_step_error(plain.T_world, T) > np.linalg.norm(STEP_M) / 2  # what the filter alone leaves
    np.testing.assert_allclose(T_fixed[:STEP_FRAME], Tm[:STEP_FRAME])  # the frame before the step is kept


def test_step_outside_the_searched_frames_is_left_alone():
    rng = np.random.default_rng(10)
    t, T = _door(120)
    Tm, cov = _noisy(T, rng, SIGMA_POS_M, SIGMA_ROT_RAD)
    Tm[STEP_FRAME:, :3, 3] += STEP_M
    search = np.zeros(len(t), bool)
    search[STEP_FRAME + 10:] = True  # e.g. the grasp starts later
    track, T_fixed, steps = filter_undoing_steps(t, Tm, cov, search=search)
    assert steps == [] and np.array_equal(T_fixed, Tm)
    np.testing.assert_allclose(track.T_world, filter_poses(t, Tm, cov).T_world)


def test_spike_and_abrupt_stop_are_not_steps():
    rng = np.random.default_rng(12)
    t, T = _door(120)
    Tm, cov = _noisy(T, rng, SIGMA_POS_M, SIGMA_ROT_RAD)
    Tm[STEP_FRAME, :3, 3] += 5 * STEP_M  # one bad detection
    _, T_fixed, steps = filter_undoing_steps(t, Tm, cov)
    assert steps == [] and np.array_equal(T_fixed, Tm)
    # a hand that stops within a frame: continuous position, velocity jumps by KINK_DV_M_S
    n = 120
    t = np.arange(n) / FPS
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 0, 3] = KINK_DV_M_S * np.minimum(t, t[STEP_FRAME])
    Tm, cov = _noisy(T, rng, SIGMA_POS_M, SIGMA_ROT_RAD)
    _, _, steps = filter_undoing_steps(t, Tm, cov)
    assert steps == []
    var = np.full(n, SIGMA_POS_M ** 2)
    assert find_slam_steps(t, Tm[:, :3, 3], np.array([STEP_FRAME]), var) == []  # even when tested there
    assert MIN_STEP_M > 3 * SIGMA_POS_M  # the threshold sits well above the noise the test uses


def _swaying_head(n: int, rng: np.random.Generator):
    """A head camera swaying a few centimetres (periods 2-4 s) with white SLAM noise; (t (n,), p (n, 3))."""
    t = np.arange(n) / FPS
    p = np.stack([0.03 * np.sin(2 * np.pi * t / 3.0), 0.02 * np.cos(2 * np.pi * t / 2.0),
                  1.6 + 0.01 * np.sin(2 * np.pi * t / 4.0)], axis=1)
    return t, p + rng.normal(0.0, SIGMA_CAM_M, p.shape)


def test_camera_relocalisation_is_found():
    rng = np.random.default_rng(0)
    t, p = _swaying_head(150, rng)
    assert find_camera_steps(t, p) == []
    p[CAM_STEP_FRAME:] += CAM_STEP_M
    steps = find_camera_steps(t, p)
    assert [s.frame for s in steps] == [CAM_STEP_FRAME]
    assert np.linalg.norm(steps[0].offset_m - CAM_STEP_M) < CAM_STEP_OFFSET_TOL_M
    search = np.zeros(len(t), bool)
    search[CAM_STEP_FRAME + 20:] = True  # the grasp starts after the step
    assert find_camera_steps(t, p, search) == []


def test_head_starting_to_swing_is_not_a_camera_step():
    rng = np.random.default_rng(0)
    n = 150
    t = np.arange(n) / FPS
    direction = np.array([0.3, -0.9, -0.3]) / np.linalg.norm([0.3, -0.9, -0.3])
    p = np.array([0.0, 0.0, 1.6]) + np.maximum(t - t[CAM_STEP_FRAME], 0.0)[:, None] * SWING_SPEED_M_S * direction
    p += rng.normal(0.0, SIGMA_CAM_M, p.shape)
    keep = np.ones(n, bool)
    keep[CAM_STEP_FRAME:CAM_STEP_FRAME + 2] = False  # two frames dropped at the kink, as at that drawer's
    assert find_camera_steps(t[keep], p[keep]) == []


# Checking camera-track candidates against the images' own motion (find_camera_steps with `odometry`). The
# images' residual per frame pair: SLAM's jitter of two frames plus the images' own error, about 2.5-3 mm
# per axis on the benchmark's renders.
SIGMA_ODOMETRY_M = 0.003
GLITCH_M = np.array([0.006, -0.007, 0.005])  # a one-frame SLAM glitch, as seen in clean renders (1 cm)


def _odometry(p_true: np.ndarray, p_slam: np.ndarray, rng: np.random.Generator):
    """Images-vs-SLAM residuals for pairs (k - 1, k): true motion less SLAM's, plus the images' own error."""
    def residuals(ks):
        ks = np.asarray(ks, int)
        true = p_true[ks] - p_true[ks - 1]
        slam = p_slam[ks] - p_slam[ks - 1]
        return true - slam + rng.normal(0.0, SIGMA_ODOMETRY_M / np.sqrt(2), (len(ks), 3))
    return residuals


def _swing_start(n: int, rng: np.random.Generator):
    """A head that starts swinging at CAM_STEP_FRAME (0.9 m/s within a frame): (t, true p, SLAM p)."""
    t = np.arange(n) / FPS
    direction = np.array([0.3, -0.9, -0.3]) / np.linalg.norm([0.3, -0.9, -0.3])
    p = np.array([0.0, 0.0, 1.6]) + np.maximum(t - t[CAM_STEP_FRAME], 0.0)[:, None] * SWING_SPEED_M_S * direction
    return t, p, p + rng.normal(0.0, SIGMA_CAM_M, p.shape)


def test_jump_as_the_head_starts_swinging_is_found_with_the_images():
    # The camera track alone cannot tell this jump from the swing (the velocity gap is larger): the fault
    # set's missed jumps were of this kind. The images show the jump and not the swing.
    found_alone, found_checked = 0, 0
    for seed in range(10):
        rng = np.random.default_rng(seed)
        t, p_true, p = _swing_start(150, rng)
        p[CAM_STEP_FRAME:] += CAM_STEP_M
        found_alone += len(find_camera_steps(t, p))
        steps = find_camera_steps(t, p, odometry=_odometry(p_true, p, rng))
        assert [s.frame for s in steps] == [CAM_STEP_FRAME], seed
        assert np.linalg.norm(steps[0].offset_m - CAM_STEP_M) < CAM_STEP_OFFSET_TOL_M
        found_checked += 1
    assert found_alone < found_checked


def test_swing_and_one_frame_glitch_are_not_steps_with_the_images():
    for seed in range(10):
        rng = np.random.default_rng(100 + seed)
        t, p_true, p = _swing_start(150, rng)
        assert find_camera_steps(t, p, odometry=_odometry(p_true, p, rng)) == []
        p[CAM_STEP_FRAME + 10] += GLITCH_M
        assert find_camera_steps(t, p, odometry=_odometry(p_true, p, rng)) == []
