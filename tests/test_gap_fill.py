"""Bridging a hidden stretch of a grasp on the joint (artisg.tracking.gap_fill), and the tracker's joint estimate:
the type on the bridged span, the axis on the measured frames alone (artisg.tracking.tracker.estimate_joint)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from artisg.articulation import estimate_articulation, estimate_from_trajectory
from artisg.articulation.revolute_fit import DegenerateFitError
from artisg.errors import InputError
from artisg.memory.articulation import Trajectory
from artisg.registration.demo_registration import Registration
from artisg.tracking import TrackResult, filter_poses
from artisg.tracking.gap_fill import MIN_GAP_S, fill_gaps, hermite, measured_gaps
from artisg.tracking.pose_filter import STATUS_MEASURED, STATUS_PREDICTED
from artisg.tracking.tracker import estimate_joint

FPS = 30.0
RADIUS_M = 0.5
SWEEP_RAD = 2.0
HIDE_S = (1.0, 2.0)  # the sphere hidden for 1 s, in the fastest part of the swing
SIGMA_POS_M = 0.0005
SIGMA_ROT_RAD = np.radians(0.2)
# The smoother's constant-velocity curve through the 1 s hide cuts the arc: its worst error there is more
# than this [m] (measured 1.6 cm) ...
SMOOTHER_GAP_ERR_MIN_M = 0.012
# ... while the gap bridged on the fitted joint stays within this of the true path (measured 2.0 mm: the
# minimum-jerk angle against a cubic with the ends' fitted rates, and the fitted axis).
BRIDGED_GAP_ERR_TOL_M = 0.004
BRIDGED_YAW_TOL_DEG = 1.0  # the bridged hand turns with the door
AXIS_RADIUS_TOL_M = 0.005  # the axis fitted to the measured frames alone: radius within this of the truth ...
# ... and direction within this [deg] (measured 0.035 deg; 0.51 deg on the span with the bridged frames, whose
# orientations the smoother turns at a constant rate while the positions cut across)
AXIS_ANGLE_TOL_DEG = 0.15


def _door(n: int = 90):
    """A tip on a 0.5 m circle about z through the origin, sweeping 2 rad in 3 s with a minimum-jerk
    profile and turning with it; (t (n,), T (n, 4, 4), angle (n,))."""
    t = np.arange(n) / FPS
    s = t / t[-1]
    ang = SWEEP_RAD * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, 3] = np.stack([RADIUS_M * np.cos(ang), RADIUS_M * np.sin(ang), np.full(n, 0.8)], axis=1)
    T[:, :3, :3] = Rotation.from_rotvec(np.outer(ang, [0.0, 0.0, 1.0])).as_matrix()
    return t, T, ang


def _hidden_track(rng):
    """The door measured with noise except while hidden, smoothed: (t, truth T, smoothed track, measured (n,))."""
    t, T, _ = _door()
    Tm = T.copy()
    Tm[:, :3, 3] += rng.normal(0.0, SIGMA_POS_M, (len(t), 3))
    Tm[:, :3, :3] = Rotation.from_rotvec(rng.normal(0.0, SIGMA_ROT_RAD, (len(t), 3))).as_matrix() @ T[:, :3, :3]
    cov = np.tile(np.diag([SIGMA_POS_M ** 2] * 3 + [SIGMA_ROT_RAD ** 2] * 3), (len(t), 1, 1))
    hidden = (t > HIDE_S[0]) & (t < HIDE_S[1])
    Tm[hidden], cov[hidden] = np.nan, np.nan
    track = filter_poses(t, Tm, cov, smooth=True)
    return t, T, track, track.status == STATUS_MEASURED


def _poses(T):
    return np.concatenate([T[:, :3, 3], Rotation.from_matrix(T[:, :3, :3]).as_quat()], axis=1)


def _result(t, T_track, status) -> TrackResult:
    n = len(t)
    return TrackResult(Trajectory(t, _poses(T_track), np.where(status == STATUS_MEASURED, 1.0, 0.0)), status,
                       np.full(n, 0.3), np.full(n, 4), _poses(T_track), np.zeros(n), np.ones(n, bool),
                       Registration(np.eye(4), "world", "shared"))


def test_hermite_meets_both_ends_with_their_rates():
    x = np.array([0.0, 1.0])
    np.testing.assert_allclose(hermite(x, 0.2, 1.5, 0.9, -0.5, 2.0), [0.2, 0.9])
    h = 1e-6
    slope = (hermite(np.array([h, 1.0]), 0.2, 1.5, 0.9, -0.5, 2.0) - hermite(np.array([0.0, 1.0 - h]), 0.2, 1.5,
                                                                                0.9, -0.5, 2.0)) / (h * 2.0)
    np.testing.assert_allclose(slope, [1.5, -0.5], atol=1e-4)  # d s / d t = (d s / d x) / duration


def test_hidden_stretch_is_bridged_on_the_door_arc_not_across_its_chord():
    rng = np.random.default_rng(3)
    t, T, track, measured = _hidden_track(rng)
    gap = ~measured
    smoother_err = np.linalg.norm(track.T_world[gap, :3, 3] - T[gap, :3, 3], axis=1)
    assert smoother_err.max() > SMOOTHER_GAP_ERR_MIN_M
    joint = estimate_from_trajectory(Trajectory(t[measured], _poses(track.T_world[measured]), np.ones(measured.sum())))
    out, n_filled = fill_gaps(t, track.T_world, measured, joint)
    assert n_filled == gap.sum()
    np.testing.assert_array_equal(out[measured], track.T_world[measured])  # the measured frames are left alone
    err = np.linalg.norm(out[gap, :3, 3] - T[gap, :3, 3], axis=1)
    assert err.max() < BRIDGED_GAP_ERR_TOL_M
    yaw_err = Rotation.from_matrix(out[gap, :3, :3] @ np.transpose(T[gap, :3, :3], (0, 2, 1))).magnitude()
    assert np.degrees(yaw_err.max()) < BRIDGED_YAW_TOL_DEG


def test_short_gaps_are_left_to_the_smoother():
    t = np.arange(30) / FPS
    measured = np.ones(30, bool)
    measured[[5, 12, 13]] = False  # one and two frames: 67 and 100 ms
    assert measured_gaps(t, measured) == []
    measured[20:27] = False  # 8 frames between measurements: 267 ms
    assert measured_gaps(t, measured) == [(19, 27)] and t[27] - t[19] >= MIN_GAP_S
    T = np.tile(np.eye(4), (30, 1, 1))
    T[:, 0, 3] = np.linspace(0.0, 0.3, 30)

    class Slide:
        type, axis_point, axis_direction = "prismatic", np.zeros(3), np.array([1.0, 0.0, 0.0])

    out, n = fill_gaps(t, T, measured, Slide)
    assert n == 7
    np.testing.assert_array_equal(np.delete(out, np.arange(20, 27), axis=0), np.delete(T, np.arange(20, 27), axis=0))
    np.testing.assert_allclose(out[20:27, 0, 3], T[20:27, 0, 3], atol=1e-9)  # a uniform slide stays itself


def test_joint_axis_is_fitted_to_the_measured_frames_not_the_bridged_chord():
    rng = np.random.default_rng(4)
    t, T, track, measured = _hidden_track(rng)
    result = _result(t, track.T_world, track.status)
    span = estimate_from_trajectory(result.evidence_trajectory())
    joint, problem = estimate_joint(result)
    assert problem is None and joint.type == "revolute" and joint.selection == "given"
    radius = float(np.linalg.norm(T[0, :2, 3] - joint.axis_point[:2]))
    assert abs(radius - RADIUS_M) < AXIS_RADIUS_TOL_M

    def tilt_deg(estimate):
        return float(np.degrees(np.arccos(abs(estimate.axis_direction[2]))))

    assert tilt_deg(joint) < AXIS_ANGLE_TOL_DEG < tilt_deg(span)  # the bridged frames tilt the span's axis
    none, why = estimate_joint(_result(t[:2], track.T_world[:2], np.array([STATUS_MEASURED, STATUS_PREDICTED])))
    assert none is None and "at least 3" in why


def test_estimator_fits_the_type_it_is_given():
    rng = np.random.default_rng(5)
    t, T, ang = _door()
    P = T[:, :3, 3] + rng.normal(0.0, SIGMA_POS_M, (len(t), 3))
    est = estimate_articulation(P, joint_type="revolute")
    assert est.type == "revolute" and est.selection == "given" and abs(est.radius - RADIUS_M) < AXIS_RADIUS_TOL_M
    assert estimate_articulation(P, joint_type="prismatic").type == "prismatic"
    line = np.outer(np.linspace(0.0, 0.3, 40), [1.0, 0.0, 0.0])
    with pytest.raises(DegenerateFitError):
        estimate_articulation(line, joint_type="revolute")
    with pytest.raises(InputError, match="unknown joint type 'ball'"):
        estimate_articulation(P, joint_type="ball")
