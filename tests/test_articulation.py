"""Articulation estimation on seeded synthetic tracks: accuracy, robustness, model selection, track files, CLI."""

import argparse
import json

import numpy as np
import pytest
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from artisg.articulation import EstimatorOptions, estimate_articulation, estimate_from_trajectory, load_track
from artisg.articulation.circle import Circle, kasa_circle
from artisg.articulation import track_file
from artisg.articulation.estimator import thin_track
from artisg.articulation.revolute_fit import FixedAxisCircleProblem, RevoluteProblem, fit_revolute
from artisg.articulation.robust import LOSSES, robust_least_squares
from artisg.articulation.synthetic import (
    axis_angle_error,
    axis_line_distance,
    prismatic_track,
    random_unit,
    revolute_track,
)
from artisg.cli import estimate_cmd
from artisg.errors import ArtisgError, InputError
from artisg.memory import Articulation, Trajectory

# Named tolerances of the synthetic checks (1 mm noise, 5 % outliers, 1 mm drift).
AXIS_ANGLE_TOL = np.radians(1.0)  # [rad]
AXIS_LINE_TOL = 0.005  # [m]
REVOLUTE_RANGE_TOL = np.radians(2.0)  # [rad]
PRISMATIC_RANGE_TOL = 0.01  # [m]
NOISE = 0.001  # [m]
OUTLIERS = 0.05
DRIFT = 0.001  # [m]
# The outliers injected are 5 % of the poses; the inlier fraction may also drop a few
# clean poses in the tails (about 1 % at 3 sigma).
INLIER_FRACTION_RANGE = (0.90, 0.97)

REVOLUTE_CASES = [  # radius [m], angle [deg], axis (None: random)
    (0.45, 90, (0.0, 0.0, 1.0)),  # a kitchen door
    (0.30, 75, (0.3, 0.2, 1.0)),  # tilted
    (0.65, 60, (1.0, 0.0, 0.0)),  # a dishwasher front, horizontal axis
    (0.25, 120, None),
    (0.60, 80, None),
    (0.35, 150, None),
]
PRISMATIC_CASES = [0.2, 0.35, 0.5]  # slide length [m]


def _axis(rng, axis):
    return random_unit(rng) if axis is None else np.asarray(axis, dtype=float) / np.linalg.norm(axis)


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("radius, angle_deg, axis", REVOLUTE_CASES)
def test_revolute_arcs_with_noise_outliers_and_drift(radius, angle_deg, axis, seed):
    rng = np.random.default_rng(seed)
    axis = _axis(rng, axis)
    track = revolute_track(rng, radius=radius, angle=np.radians(angle_deg), axis=axis, noise=NOISE,
                           outlier_fraction=OUTLIERS, drift=DRIFT)
    est = estimate_articulation(track.positions)
    assert est.type == "revolute" and est.selection == "bic"
    assert axis_angle_error(est.axis_direction, track.truth.axis_direction) < AXIS_ANGLE_TOL
    assert est.axis_direction @ track.truth.axis_direction > 0  # opening is a positive rotation
    assert axis_line_distance(est.axis_point, track.truth.axis_point, track.truth.axis_direction) < AXIS_LINE_TOL
    assert abs(est.range - track.truth.range) < REVOLUTE_RANGE_TOL
    assert abs(est.radius - radius) < AXIS_LINE_TOL
    assert INLIER_FRACTION_RANGE[0] <= est.inlier_fraction <= INLIER_FRACTION_RANGE[1]
    # Injected outliers are rejected, except one that happens to land near the circle.
    assert est.inliers[track.outliers].sum() <= 1
    assert est.residual < 2 * NOISE


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("length", PRISMATIC_CASES)
def test_prismatic_slides_with_noise_outliers_and_drift(length, seed):
    rng = np.random.default_rng(seed)
    track = prismatic_track(rng, length=length, direction=random_unit(rng), noise=NOISE,
                            outlier_fraction=OUTLIERS, drift=DRIFT)
    est = estimate_articulation(track.positions)
    assert est.type == "prismatic"
    assert axis_angle_error(est.axis_direction, track.truth.axis_direction) < AXIS_ANGLE_TOL
    assert est.axis_direction @ track.truth.axis_direction > 0  # points from the first pose to the opened one
    assert axis_line_distance(est.axis_point, track.truth.axis_point, track.truth.axis_direction) < AXIS_LINE_TOL
    assert abs(est.range - length) < PRISMATIC_RANGE_TOL
    assert est.inliers[track.outliers].sum() <= 1


@pytest.mark.parametrize("seed", range(3))
def test_long_radius_arc_is_a_noisy_slide(seed):
    """A straight slide with 2 mm noise, and a 20 m arc over 0.4 m, are prismatic."""
    rng = np.random.default_rng(seed)
    slide = prismatic_track(rng, length=0.4, direction=random_unit(rng), noise=0.002)
    arc = revolute_track(rng, radius=20.0, angle=0.4 / 20.0, axis=random_unit(rng), noise=0.002)
    for track in (slide, arc):
        est = estimate_articulation(track.positions)
        assert est.type == "prismatic", est.selection
    # Without the guard the BIC alone may prefer a huge circle fitted to the noise; the
    # guard is what decides, and it says why.
    est = estimate_articulation(arc.positions)
    assert est.selection in ("long_radius", "bic") and est.radius > 5.0 * 0.4


def test_quaternions_aid_the_axis_of_a_noisy_6dof_track():
    """Marker-like track: 5 mm position noise over a 0.15 m radius, 0.5 deg orientation noise."""
    errors_pos, errors_6dof = [], []
    for seed in range(4):
        rng = np.random.default_rng(seed)
        track = revolute_track(rng, radius=0.15, angle=np.radians(60), axis=random_unit(rng), noise=0.005,
                               with_quaternions=True, rotation_noise=np.radians(0.5))
        pos_only = estimate_articulation(track.positions)
        six = estimate_articulation(track.positions, track.quaternions)
        assert six.type == "revolute" and six.used_quaternions
        assert six.axis_direction @ track.truth.axis_direction > 0
        errors_pos.append(axis_angle_error(pos_only.axis_direction, track.truth.axis_direction))
        errors_6dof.append(axis_angle_error(six.axis_direction, track.truth.axis_direction))
        assert axis_line_distance(six.axis_point, track.truth.axis_point, track.truth.axis_direction) < AXIS_LINE_TOL
    assert max(errors_6dof) < AXIS_ANGLE_TOL
    assert max(errors_6dof) < 0.5 * max(errors_pos)


def test_6dof_slide_keeps_its_orientation_and_is_prismatic():
    rng = np.random.default_rng(7)
    track = prismatic_track(rng, length=0.3, direction=random_unit(rng), noise=0.005, with_quaternions=True,
                            rotation_noise=np.radians(1.0))
    est = estimate_articulation(track.positions, track.quaternions)
    assert est.type == "prismatic" and est.used_quaternions
    assert axis_angle_error(est.axis_direction, track.truth.axis_direction) < np.radians(2.0)


# A front seen over a short arc only (a fault hid the rest of the swing): 2 mm position
# noise, 0.3 deg orientation noise, 5 % outliers.
SHORT_ARC_RADIUS = 0.7  # [m], a dishwasher or oven front
SHORT_ARC_NOISE = 0.002  # [m]
SHORT_ARC_ROTATION_NOISE = np.radians(0.3)  # [rad]
SHORT_ARC_AXIS_TOL = np.radians(1.5)  # [rad]
SHORT_ARC_RADIUS_TOL = 0.03  # [m]
# A 0.3 m drawer pull whose gripper orientation twists while the handle cannot.
DRAWER_LENGTH = 0.3  # [m]
DRAWER_AXIS_TOL = np.radians(2.0)  # [rad]


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("angle_deg", [6, 7, 8])
def test_a_short_arc_is_revolute_by_its_orientations(angle_deg, seed):
    """Under the 10 deg swept-angle guard, and a line fits the positions; the orientations turn with the travel."""
    rng = np.random.default_rng(seed)
    track = revolute_track(rng, radius=SHORT_ARC_RADIUS, angle=np.radians(angle_deg), axis=random_unit(rng),
                           noise=SHORT_ARC_NOISE, outlier_fraction=OUTLIERS, with_quaternions=True,
                           rotation_noise=SHORT_ARC_ROTATION_NOISE)
    assert estimate_articulation(track.positions).selection == "long_radius"
    est = estimate_articulation(track.positions, track.quaternions)
    assert est.type == "revolute" and est.selection == "orientation"
    assert axis_angle_error(est.axis_direction, track.truth.axis_direction) < SHORT_ARC_AXIS_TOL
    assert est.axis_direction @ track.truth.axis_direction > 0
    assert abs(est.radius - SHORT_ARC_RADIUS) < SHORT_ARC_RADIUS_TOL
    assert abs(est.range - track.truth.range) < REVOLUTE_RANGE_TOL


def _twisted_drawer(rng, twist: str, amplitude: float):
    """A 6-DoF drawer pull whose orientation also turns by ``amplitude`` [rad]: "noise" per pose (sigma),
    "wander" slowly about a random axis, not with the opening (like drawer.txt), "pull" steadily with the
    travel about the pull direction (a turning wrist), "yaw" steadily with the travel across it."""
    track = prismatic_track(rng, length=DRAWER_LENGTH, direction=random_unit(rng), noise=SHORT_ARC_NOISE,
                            with_quaternions=True, rotation_noise=SHORT_ARC_ROTATION_NOISE)
    d = track.truth.axis_direction
    n = len(track.positions)
    frac = np.clip((track.positions - track.positions[0]) @ d / DRAWER_LENGTH, 0.0, 1.0)
    if twist == "noise":
        rotvecs = rng.normal(scale=amplitude, size=(n, 3))
    elif twist == "wander":
        phase = 2.0 * np.pi * (1.5 * np.linspace(0.0, 1.0, n) + rng.uniform())
        rotvecs = np.outer(amplitude * np.sin(phase), random_unit(rng))
    else:
        across = np.cross(d, random_unit(rng))
        rotvecs = np.outer(amplitude * frac, d if twist == "pull" else across / np.linalg.norm(across))
    quaternions = (Rotation.from_rotvec(rotvecs) * Rotation.from_quat(track.quaternions)).as_quat()
    return track, quaternions


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("twist, amplitude_deg", [("noise", 3.0), ("wander", 8.0), ("pull", 15.0), ("yaw", 8.0)])
def test_a_drawer_pulled_with_a_twisting_wrist_stays_prismatic(twist, amplitude_deg, seed):
    track, quaternions = _twisted_drawer(np.random.default_rng(seed), twist, np.radians(amplitude_deg))
    est = estimate_articulation(track.positions, quaternions)
    assert est.type == "prismatic", est.selection
    assert axis_angle_error(est.axis_direction, track.truth.axis_direction) < DRAWER_AXIS_TOL


def test_a_naive_circle_fit_from_a_poor_guess_fails_where_the_estimator_does_not():
    """The paper's plane + least squares, started on the convex side of the arc, runs off to a line."""
    rng = np.random.default_rng(3)
    track = revolute_track(rng, radius=0.65, angle=np.radians(60), axis=(1.0, 0.0, 0.0), noise=NOISE)
    P = track.positions
    m = P.mean(axis=0)
    _, _, vt = np.linalg.svd(P - m)
    xy = np.stack([(P - m) @ vt[0], (P - m) @ vt[1]], axis=1)
    # A guess 0.3 m off the centroid, away from the true centre: a fixed default guess is
    # on this side for half of all mechanisms.
    true_xy = np.array([(track.truth.axis_point - m) @ vt[0], (track.truth.axis_point - m) @ vt[1]])
    away = -true_xy / np.linalg.norm(true_xy)
    naive = least_squares(lambda x: np.hypot(xy[:, 0] - x[0], xy[:, 1] - x[1]) - x[2],
                          np.r_[0.3 * away, 0.3])
    assert naive.x[2] > 100.0  # the naive fit slid down the straight-line valley
    est = estimate_articulation(P)
    assert est.type == "revolute" and abs(est.radius - 0.65) < AXIS_LINE_TOL


def test_a_slip_along_the_handle_does_not_tilt_the_axis():
    """A 2.5 cm step along the axis early in the opening tilts the plane fit, not the estimate."""
    worst_plane, worst_est = 0.0, 0.0
    for seed in range(4):
        rng = np.random.default_rng(seed)
        track = revolute_track(rng, radius=0.35, angle=np.radians(90), axis=(0.0, 0.0, 1.0), noise=NOISE,
                               slip=0.025, slip_at=0.2)
        keep = thin_track(track.positions, EstimatorOptions().thin_fraction)
        plane = kasa_circle(track.positions[keep]).normal  # the paper's SVD plane normal
        est = estimate_articulation(track.positions)
        assert est.type == "revolute" and est.slip_detected
        worst_plane = max(worst_plane, axis_angle_error(plane, track.truth.axis_direction))
        worst_est = max(worst_est, axis_angle_error(est.axis_direction, track.truth.axis_direction))
    assert worst_plane > np.radians(2.0)
    assert worst_est < AXIS_ANGLE_TOL


def test_no_slip_is_reported_on_clean_arcs():
    for seed in range(6):
        rng = np.random.default_rng(seed)
        track = revolute_track(rng, radius=0.4, angle=np.radians(80), axis=random_unit(rng), noise=NOISE)
        assert not estimate_articulation(track.positions).slip_detected


def test_same_input_same_estimate_and_to_articulation():
    rng = np.random.default_rng(11)
    track = revolute_track(rng, radius=0.4, angle=1.2, axis=random_unit(rng), outlier_fraction=OUTLIERS)
    a = estimate_articulation(track.positions)
    b = estimate_articulation(track.positions.copy())
    assert np.array_equal(a.axis_direction, b.axis_direction) and a.bic == b.bic
    art = a.to_articulation()
    assert isinstance(art, Articulation) and art.type == "revolute"
    assert np.allclose(art.axis_direction, a.axis_direction) and art.range == pytest.approx(a.range)


def test_estimate_from_trajectory_uses_the_orientations():
    rng = np.random.default_rng(5)
    track = revolute_track(rng, radius=0.3, angle=1.0, axis=random_unit(rng), n=120, with_quaternions=True,
                           rotation_noise=np.radians(0.3))
    traj = Trajectory(np.linspace(0.0, 4.0, 120), np.hstack([track.positions, track.quaternions]), np.ones(120))
    est = estimate_from_trajectory(traj)
    assert est.type == "revolute" and est.used_quaternions


@pytest.mark.parametrize("loss", LOSSES)
def test_robust_solver_matches_scipy_least_squares(loss):
    """Independent reference: scipy.optimize.least_squares minimises the same robust cost."""
    rng = np.random.default_rng(2)
    track = revolute_track(rng, radius=0.4, angle=1.3, axis=random_unit(rng), n=150, outlier_fraction=OUTLIERS)
    P = track.positions
    start = kasa_circle(P)
    problem = RevoluteProblem(P, Circle(start.centre, start.normal, start.radius * 1.1))
    x, cost, _ = robust_least_squares(problem.residuals, problem.jacobian, problem.x0(), f_scale=0.002, loss=loss)
    ref = least_squares(problem.residuals, problem.x0(), jac=problem.jacobian, loss=loss, f_scale=0.002,
                        xtol=1e-12, ftol=1e-12, gtol=1e-12)
    assert cost == pytest.approx(ref.cost, rel=1e-6)
    assert np.degrees(axis_angle_error(problem.decode(x).normal, problem.decode(ref.x).normal)) < 1e-3


def test_problem_jacobians_match_finite_differences():
    rng = np.random.default_rng(0)
    P = rng.normal(size=(25, 3))
    n = random_unit(rng)
    problems = [(RevoluteProblem(P, Circle(rng.normal(size=3), n, 0.7)), np.r_[rng.normal(size=4) * 0.1, 0.7, 0.1]),
                (FixedAxisCircleProblem(P, n, np.zeros(3)), np.array([0.1, -0.2, 0.6]))]
    h = 1e-6
    for problem, x in problems:
        numeric = np.stack([(problem.residuals(x + h * e) - problem.residuals(x - h * e)) / (2 * h)
                            for e in np.eye(len(x))], axis=1)
        assert np.abs(problem.jacobian(x) - numeric).max() < 1e-6


def test_collinear_points_give_a_prismatic_estimate_not_an_error():
    P = np.outer(np.linspace(0.0, 0.4, 50), [1.0, 2.0, 2.0]) / 3.0
    est = estimate_articulation(P)
    assert est.type == "prismatic" and est.range == pytest.approx(0.4)
    assert est.residual < 1e-6 and est.inlier_fraction == 1.0
    with pytest.raises(ArtisgError, match="collinear"):
        fit_revolute(P, np.random.default_rng(0), min_sigma=1e-4, inlier_sigmas=3.0)


@pytest.mark.parametrize(
    "positions, quaternions, match",
    [
        (np.zeros((10, 2)), None, r"shape \(N, 3\)"),
        (np.zeros((2, 3)), None, "at least 3 poses"),
        (np.full((5, 3), np.nan), None, "NaN"),
        (np.zeros((5, 3)), None, "does not move"),
        (np.eye(3), np.zeros((3, 4)), "not unit"),
        (np.eye(3), np.ones((2, 4)) * 0.5, r"shape \(3, 4\)"),
    ],
)
def test_bad_estimator_input_raises_input_error(positions, quaternions, match):
    with pytest.raises(InputError, match=match):
        estimate_articulation(positions, quaternions)


@pytest.mark.parametrize("kwargs, match", [({"loss": "l3"}, "soft_l1"), ({"inlier_sigmas": 0}, "inlier_sigmas"),
                                           ({"thin_fraction": 0.7}, "thin_fraction")])
def test_bad_options_raise_input_error(kwargs, match):
    with pytest.raises(InputError, match=match):
        EstimatorOptions(**kwargs)


# --- track files ---


def _write(tmp_path, text, name="track.txt"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_load_track_positions_comments_and_extra_columns(tmp_path):
    path = _write(tmp_path, "# x y z\n\n0 0 0\n0.1 0 0  # first move\n0.2 0 0 7 8\n")
    P, Q = load_track(path)
    assert Q is None and P.shape == (3, 3) and P[2, 0] == pytest.approx(0.2)


def test_load_track_pose_rows_ignore_marker_size(tmp_path):
    rows = "\n".join(f"{0.1 * i} 0 0 0 0 {np.sin(0.1 * i):.9f} {np.cos(0.1 * i):.9f} 0.5 0.56" for i in range(4))
    P, Q = load_track(_write(tmp_path, rows))
    assert P.shape == (4, 3) and Q.shape == (4, 4)
    assert np.allclose(np.linalg.norm(Q, axis=1), 1.0) and Q[1, 2] == pytest.approx(np.sin(0.1))


@pytest.mark.parametrize(
    "text, match",
    [
        ("0 0 0\n1 1 1\n", "2 pose rows, a track needs at least 3"),
        ("0 0 0\n1 x 1\n2 2 2\n", r"track.txt:2: 'x' is not a plain decimal number"),
        ("0 0 0\n1 nan 1\n2 2 2\n", r"track.txt:2: 'nan' is not a plain decimal number"),
        ("0 0 0\n1 1\n2 2 2\n", r"track.txt:2: 2 columns, need at least 3"),
        ("0 0 0 0 0 0 1\n1 1 1 0 0 0 1\n2 2 2 0 0 0 2\n", r"track.txt:3: quaternion .* norm 2, must be 1"),
        ("0 0 0 0 0 0 1\n1 1 1\n2 2 2 0 0 0 1\n", r"track.txt:2: 3 columns, but line 1 has a quaternion"),
    ],
)
def test_load_track_rejects_bad_files_naming_file_and_line(tmp_path, text, match):
    with pytest.raises(InputError, match=match):
        load_track(_write(tmp_path, text))


def test_load_track_missing_file(tmp_path):
    with pytest.raises(InputError, match="not found"):
        load_track(tmp_path / "nope.txt")
    with pytest.raises(InputError, match="directory"):
        load_track(tmp_path)
    with pytest.raises(InputError, match="track file"):  # the OS refuses the name: OSError before
        load_track(tmp_path / ("a" * 5000))


def _one_line_input_error(path, match) -> str:
    """The InputError message of load_track(path): one line, naming the file, matching `match`."""
    with pytest.raises(InputError, match=match) as err:
        load_track(path)
    msg = str(err.value)
    assert "\n" not in msg and str(path) in msg
    return msg


@pytest.mark.parametrize("value", ["1e160", "-1e160", "1e999", "1000.5"])
def test_load_track_refuses_coordinates_beyond_the_physical_bound(tmp_path, value):
    # 1e160 loaded and overflowed in thin_track (OverflowError); 1e999 is a plain number that float() makes inf.
    _one_line_input_error(_write(tmp_path, f"0 0 0\n{value} 0 0\n0 1 0\n"),
                          rf"track.txt:2: coordinate .* beyond \+-{track_file.MAX_COORDINATE:g} m")


def test_estimator_refuses_positions_beyond_the_physical_bound():
    # estimate_articulation raised OverflowError in thin_track.
    P = np.array([[0.0, 0.0, 0.0], [1e160, 0.0, 0.0], [0.0, 1.0, 0.0]])
    with pytest.raises(InputError, match=r"positions beyond \+-1000 m \(row 1: 1e\+160 m\)"):
        estimate_articulation(P)


def test_load_track_accepts_coordinates_at_the_bound(tmp_path):
    P, _ = load_track(_write(tmp_path, f"0 0 0\n{track_file.MAX_COORDINATE} 0 0\n0 -1e3 0\n"))
    assert np.abs(P).max() == track_file.MAX_COORDINATE


def test_load_track_refuses_huge_quaternion_components_without_overflow(tmp_path):
    text = "0 0 0 0 0 0 1\n1 0 0 1e300 1e300 0 1\n2 0 0 0 0 0 1\n"
    _one_line_input_error(_write(tmp_path, text), r"track.txt:2: quaternion .* norm 1.41421e\+300")


def test_load_track_binary_file_is_refused_without_echoing_it(tmp_path):
    # A line of NUL bytes was echoed whole in the message (419 MB of stderr for a 100 MB line).
    path = tmp_path / "track.txt"
    path.write_bytes(b"0 0 0\n" + b"\0" * 2_000_000 + b"\n1 1 1\n")
    msg = _one_line_input_error(path, r"track.txt: binary file \(NUL byte at offset 6\)")
    assert len(msg) < len(str(path)) + 200


def test_load_track_non_utf8_file_is_refused(tmp_path):
    path = tmp_path / "track.txt"
    path.write_bytes(b"0 0 0\n1 1 \xff\n")
    _one_line_input_error(path, r"track.txt: not UTF-8 text \(byte 0xff at offset 10\)")


def test_load_track_quotes_a_short_escaped_excerpt_of_a_long_bad_line(tmp_path):
    path = _write(tmp_path, "0 0 0\n" + "\x01" * 1_000_000 + "\n")
    msg = _one_line_input_error(path, r"track.txt:2: '\\x01\\x01.*\.\.\. is not a plain decimal number")
    quoted = msg.split(": ", 2)[2].split(" is not")[0]
    assert len(quoted) <= track_file.EXCERPT_CHARS


def test_load_track_refuses_files_over_the_size_limit(tmp_path, monkeypatch):
    path = _write(tmp_path, "0 0 0\n1 0 0\n2 0 0\n")  # 18 bytes
    monkeypatch.setattr(track_file, "MAX_TRACK_BYTES", 17)
    _one_line_input_error(path, "track.txt: track file larger than")
    monkeypatch.setattr(track_file, "MAX_TRACK_BYTES", 18)
    assert load_track(path)[0].shape == (3, 3)


def test_load_track_size_limit_is_generous_for_real_tracks():
    # Half an hour of 9-column "%.6f" rows at 100 Hz.
    assert track_file.MAX_TRACK_BYTES >= 30 * 60 * 100 * 9 * 9


@pytest.mark.parametrize("value", ["1_0", "nan", "NaN", "inf", "-inf", "+Infinity", "0x10", "1e5_0", "1,5",
                                   "\u0661", "1.5f", "1e", ".", "--1", "1.0.0", "0b1", "1j"])
def test_load_track_accepts_only_plain_decimal_numbers(tmp_path, value):
    # float() takes "1_0" as 10, and nan, inf and Arabic-Indic digits.
    _one_line_input_error(_write(tmp_path, f"0 0 0\n{value} 0 0\n0 1 0\n"), r"track.txt:2: .* is not a plain decimal")


@pytest.mark.parametrize("value, expected", [("10", 10.0), ("-1.5e-3", -1.5e-3), ("+.5", 0.5), ("3.", 3.0),
                                             ("2E2", 200.0), ("007", 7.0)])
def test_load_track_reads_decimal_and_scientific_notation(tmp_path, value, expected):
    P, _ = load_track(_write(tmp_path, f"0 0 0\n{value}\t0 0\r\n0 1 0\n"))
    assert P[1, 0] == expected


def test_load_track_unicode_space_is_not_a_separator(tmp_path):
    _one_line_input_error(_write(tmp_path, "0 0 0\n1\u30000 0\n0 1 0\n"), r"track.txt:2: '1\\u30000'")


def test_a_track_that_does_not_move_names_the_file(tmp_path, capsys):
    path = _write(tmp_path, "0.5 0.5 0.5\n" * 10)
    _one_line_input_error(path, r"track.txt: the track does not move")
    with pytest.raises(InputError, match=r"track.txt: the track does not move"):
        _cli(["estimate", str(path)])


def test_estimate_track_file_names_the_file_when_the_estimator_refuses_the_track(tmp_path):
    # It moves, but only two distinct poses remain after thinning: refused inside estimate_articulation.
    path = _write(tmp_path, "0 0 0\n0 0 0\n0 0 0\n1 0 0\n1 0 0\n1 0 0\n")
    assert load_track(path)[0].shape == (6, 3)
    with pytest.raises(InputError, match=r"track.txt: only 2 distinct poses") as err:
        track_file.estimate_track_file(path)
    assert "\n" not in str(err.value)


def test_estimate_track_file_is_load_then_estimate(tmp_path):
    track = revolute_track(np.random.default_rng(2), radius=0.4, angle=1.2, axis=(0.0, 0.0, 1.0), n=80)
    path = tmp_path / "door.txt"
    np.savetxt(path, track.positions)
    est = track_file.estimate_track_file(path, EstimatorOptions(seed=3))
    ref = estimate_articulation(*load_track(path), options=EstimatorOptions(seed=3))
    assert est.type == ref.type == "revolute" and np.array_equal(est.axis_direction, ref.axis_direction)


def test_load_track_file_name_with_a_newline_stays_one_line(tmp_path):
    path = tmp_path / "a\nb.txt"
    path.write_text("0 0 0\n1 0 0\n")
    with pytest.raises(InputError, match="pose rows") as err:
        load_track(path)
    assert "\n" not in str(err.value)


# --- CLI ---


def _cli(argv):
    parser = argparse.ArgumentParser(prog="artisg")
    estimate_cmd.add_parser(parser.add_subparsers(dest="verb"))
    args = parser.parse_args(argv)
    return args.run(args)


def test_cli_estimate_json_and_text(tmp_path, capsys):
    rng = np.random.default_rng(4)
    track = revolute_track(rng, radius=0.4, angle=1.4, axis=(0.0, 0.0, 1.0), n=200)
    path = tmp_path / "door.txt"
    np.savetxt(path, track.positions, header="x y z [m]")
    assert _cli(["estimate", str(path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert set(doc) == {"type", "axis", "range", "residual", "bic", "n_poses", "inlier_fraction"}
    assert doc["type"] == "revolute" and doc["n_poses"] == 200 and set(doc["bic"]) == {"prismatic", "revolute"}
    assert len(doc["axis"]["point"]) == 3 and abs(doc["axis"]["direction"][2]) > 0.999
    assert _cli(["estimate", str(path)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("type            revolute") and "axis direction" in out


def test_cli_estimate_bad_file_is_one_line_input_error(tmp_path):
    path = _write(tmp_path, "0 0 0\nbad row here\n")
    with pytest.raises(InputError, match="track.txt:2") as err:
        _cli(["estimate", str(path)])
    assert "\n" not in str(err.value)


def test_short_arc_whose_orientation_turns_with_the_travel_is_revolute_though_the_bic_takes_the_line():
    from pathlib import Path

    # A dishwasher door seen over 13.8 deg (faults hid the rest): the BIC, its rotation term truncated,
    # prefers the line by 5; the gripper turns with the travel as only a revolute joint turns it.
    P, Q = load_track(Path(__file__).parent / "data" / "short_arc_dishwasher.txt")
    est = estimate_articulation(P, Q)
    assert est.bic["prismatic"] < est.bic["revolute"]
    assert est.type == "revolute" and est.selection == "orientation"
    # Measured 2.9 deg from 13.8 deg of arc; in the tracker the door leaf's planes then orient it.
    assert np.arccos(min(1.0, abs(float(est.axis_direction @ [1.0, 0.0, 0.0])))) < np.radians(4.0)
