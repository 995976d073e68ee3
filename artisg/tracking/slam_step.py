"""Finding and undoing a SLAM relocalisation (a step in the camera's world pose) in a camera or sphere track.

When the head camera's SLAM relocalises, every later T_world_cam is offset by a constant
translation, and so is every later measured sphere position: the hand did not move, the frame
did. When the step is large for the filter's uncertainty, its gate rejects the first offset
measurement, the next ones pass (their innovation shrinks as the filter walks over to them),
and the smoother bends the track into a ramp. On a short arc (a drop-down door whose end the camera loses) the ramp alone
stretches the fitted radius by several centimetres.

A step is told from a bad detection (a one-frame spike) and from a real change of motion (a
kink: the position stays continuous) by fitting a line in time to the measured sphere positions
just before a rejected frame and to those just after it: a relocalisation leaves the two lines
apart at the rejected frame's time, a spike or a kink does not. The measurements from the step
on are then moved back by it, so the whole track stays in the frame the registration (made at
the start of the demonstration, at the anchor) holds. Translation only: a rotation step would
also move the sphere about the camera, which this does not model.

A relocalisation while the sphere is not measured (hidden, out of view, frames dropped) leaves no
sphere measurement on one side to test, and a drawer's loose prediction lets it through the gate
anyway; the camera's own SLAM track still shows it. There the test is two-sided quadratic fits in
time over STEP_WINDOW_S (a head turning or swinging bends its track; a line would take that for a
step), and a step is told from a head that starts or stops swinging by what jumps at the frame: a
relocalisation moves the position and leaves the velocity continuous, a swing changes the velocity.
That test misses a jump made while the head starts or stops a side-step; where the demonstration
has depth, the camera's own frame-to-frame motion in its images (artisg.tracking.visual_odometry)
is a second measurement of the jump, and it judges the camera track's candidates
(find_camera_steps with `odometry`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from artisg.tracking.pose_filter import STATUS_REJECTED, FilteredTrack, PoseFilterParams, filter_poses

# Each side's line is fitted over the measured frames this close to the rejected one [s]: short
# enough that a hand's motion is nearly constant-velocity within it (30 fps: ~9 frames).
STEP_WINDOW_S = 0.3
# Fewest measured frames on each side of a step; a line through 2 has no residual to judge it by.
MIN_SIDE_FRAMES = 3
# Smallest step undone [m]: half the benchmark fault set's 2 cm relocalisation. Not a noise bound
# by itself: an isolated rejection in a clean dynamic-view demonstration (drawer 004) left a
# 1.2 cm gap between its two lines; STEP_CHI2_3DOF is what refuses that one.
MIN_STEP_M = 0.01
# chi-square(3) quantile 1 - 1e-6: a continuous track is taken for a step once in 10^6 tests. The
# 1 - 1e-4 quantile (21.1) took a clean dynamic-view drawer demonstration's isolated rejection (a
# 1.2 cm gap, chi2 23) for a step; the fault set's 2 cm relocalisation gave chi2 133.
STEP_CHI2_3DOF = 30.66


# Fewest camera poses on each side of a camera-track step: a quadratic has 3 coefficients per axis,
# and 2 residual degrees of freedom per side at least keep its scatter estimate from being ~0.
MIN_CAMERA_SIDE_FRAMES = 5
# MAD -> standard deviation for normally distributed values.
MAD_TO_STD = 1.4826
# Variance of a second difference x[k+1] - 2 x[k] + x[k-1] of white noise, in units of its variance.
SECOND_DIFFERENCE_VAR = 6.0

# Checking camera-track steps against the images' own frame-to-frame motion (find_camera_steps with
# `odometry`). A camera-track gap this significant (chi2(3) quantile 1 - 1e-2) is a candidate. The first 20
# fault jumps of Table III gave 21 or more; of 20 more, two gave 11.7 and 16.1 (missed at the 1 - 1e-3
# quantile, 16.27, with which this was first set). The images' judgement, not this, keeps false steps out.
CANDIDATE_CHI2_3DOF = 11.34
# The images' residuals are scaled by their spread over this many frame pairs across the grasp ...
SCALE_PAIRS = 40
# ... of which at least this many must be measured.
MIN_SCALE_PAIRS = 10
# The scale is floored here: SLAM's per-frame jitter alone gives about 2 mm per axis a pair [m].
ODOMETRY_STD_FLOOR_M = 0.001
# The two measurements of a jump must agree within the chi2(3) quantile 1 - 1e-3 ...
CONSISTENT_CHI2_3DOF = 16.27
# ... and together exceed this chi2. On the Table III renders (100 demonstrations, 20 with a 2 cm jump) the
# jumps scored 56-229 and every other judged candidate at most 44 (a three-frame SLAM glitch of 1 cm).
STEP_CHI2_JOINT = 50.0


@dataclass(frozen=True)
class SlamStep:
    """A relocalisation found in a track: from frame `frame` on, positions are `offset_m` (3,) [m] off."""

    frame: int
    offset_m: np.ndarray
    chi2: float


def _line_at(t: np.ndarray, x: np.ndarray, t0: float) -> tuple[np.ndarray, np.ndarray]:
    """Value at t0 of per-axis lines fitted to x (n, 3) over t (n,), and its variance per axis (3,)."""
    tc = t - t0
    A = np.stack([np.ones_like(tc), tc], axis=1)
    coef, *_ = np.linalg.lstsq(A, x, rcond=None)
    resid = x - A @ coef
    dof = max(len(t) - 2, 1)
    s2 = np.sum(resid ** 2, axis=0) / dof
    AtA_inv = np.linalg.inv(A.T @ A)
    return coef[0], s2 * AtA_inv[0, 0]


def _quadratic_at(t: np.ndarray, x: np.ndarray, t0: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
    """Per-axis quadratics fitted to x (n, 3) [m] over t (n,) [s], taken at t0.

    Returns (value (3,) [m], velocity (3,) [m/s], residual variance per axis (3,) [m^2], and the
    value's and the velocity's variance factors: times a position variance [m^2] they give the
    variance of the value [m^2] and of the velocity [m^2/s^2])."""
    tc = t - t0
    A = np.stack([np.ones_like(tc), tc, tc ** 2], axis=1)
    coef, *_ = np.linalg.lstsq(A, x, rcond=None)
    resid = x - A @ coef
    s2 = np.sum(resid ** 2, axis=0) / max(len(t) - 3, 1)
    AtA_inv = np.linalg.inv(A.T @ A)
    return coef[0], coef[1], s2, AtA_inv[0, 0], AtA_inv[1, 1]


def white_noise_var(p: np.ndarray) -> np.ndarray:
    """Per-axis variance (3,) [m^2] of the frame-to-frame noise of a track p (N, 3) [m], from the median
    absolute second difference: robust to the track's motion and to a few steps or swings."""
    d2 = p[2:] - 2.0 * p[1:-1] + p[:-2]
    mad = np.median(np.abs(d2 - np.median(d2, axis=0)), axis=0)
    return (MAD_TO_STD * mad) ** 2 / SECOND_DIFFERENCE_VAR


def _camera_gaps(t: np.ndarray, p: np.ndarray,
                 frames: np.ndarray) -> list[tuple[int, np.ndarray, np.ndarray, float, float]]:
    """For each frame k of `frames` with enough poses on both sides: (k, position gap d (3,) [m], its
    variance per axis (3,) [m^2], its chi2, the velocity gap's chi2) of the two-sided quadratic fits
    (the before side ends before k, the after side starts at k). Frames within MIN_CAMERA_SIDE_FRAMES
    of either end have no gap."""
    noise_var = white_noise_var(p) if len(p) >= 3 else np.zeros(3)
    out = []
    for k in frames:
        before = np.flatnonzero((t < t[k]) & (t >= t[k] - STEP_WINDOW_S))
        after = np.flatnonzero((t >= t[k]) & (t <= t[k] + STEP_WINDOW_S))
        if len(before) < MIN_CAMERA_SIDE_FRAMES or len(after) < MIN_CAMERA_SIDE_FRAMES:
            continue
        xb, vb, s2b, cxb, cvb = _quadratic_at(t[before], p[before], t[k])
        xa, va, s2a, cxa, cva = _quadratic_at(t[after], p[after], t[k])
        d = xa - xb
        s2b, s2a = np.maximum(s2b, noise_var), np.maximum(s2a, noise_var)
        var = s2b * cxb + s2a * cxa
        with np.errstate(divide="ignore", invalid="ignore"):  # a noiseless track: a step is certain
            chi2 = float(np.sum(d ** 2 / var))
            chi2_velocity = float(np.sum((va - vb) ** 2 / (s2b * cvb + s2a * cva)))
        out.append((int(k), d, var, chi2, chi2_velocity))
    return out


def _strongest_apart(t: np.ndarray, found: list[SlamStep]) -> list[SlamStep]:
    """Of steps within STEP_WINDOW_S of each other the most significant, earliest first."""
    kept: list[SlamStep] = []
    for s in sorted(found, key=lambda s: -s.chi2):
        if all(abs(t[s.frame] - t[o.frame]) > STEP_WINDOW_S for o in kept):
            kept.append(s)
    return sorted(kept, key=lambda s: s.frame)


def odometry_scale_var(residuals: np.ndarray) -> np.ndarray | None:
    """Per-axis variance (3,) [m^2] of image-vs-SLAM residuals (K, 3) [m] (NaN rows skipped), from their
    median absolute deviation; None with fewer than MIN_SCALE_PAIRS usable rows."""
    r = np.asarray(residuals, float)
    r = r[np.all(np.isfinite(r), axis=1)]
    if len(r) < MIN_SCALE_PAIRS:
        return None
    mad = np.median(np.abs(r - np.median(r, axis=0)), axis=0)
    return np.maximum(MAD_TO_STD * mad, ODOMETRY_STD_FLOOR_M) ** 2


def joint_step(d: np.ndarray, var_d: np.ndarray, r: np.ndarray, var_r: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Two independent measurements of one SLAM jump J: the camera track's position gap d = J (variance
    var_d per axis) and the images-vs-SLAM residual r = -J (variance var_r per axis), all [m], [m^2].

    Returns (J's weighted estimate (3,) [m], its chi2 against no jump, the chi2 of the two
    measurements' disagreement)."""
    w_d, w_r = 1.0 / var_d, 1.0 / var_r
    J = (w_d * d - w_r * r) / (w_d + w_r)
    return J, float(np.sum(J ** 2 * (w_d + w_r))), float(np.sum((d + r) ** 2 / (var_d + var_r)))


def scored_camera_candidates(t: np.ndarray, p_slam_cam: np.ndarray, search: np.ndarray | None,
                             odometry) -> list[tuple[int, np.ndarray, float, float]]:
    """The camera-track candidates that the images can judge, scored: (k, J (3,) [m], joint chi2,
    disagreement chi2; inf where pair k looks like a one-frame glitch). See find_camera_steps;
    exposed for calibrating its thresholds."""
    t = np.asarray(t, float)
    p = np.asarray(p_slam_cam, float)
    frames = np.arange(len(t)) if search is None else np.flatnonzero(np.asarray(search, bool))
    return _score_candidates(_camera_gaps(t, p, frames), frames, len(t), odometry)


def _score_candidates(gaps, frames: np.ndarray, n: int, odometry) -> list[tuple[int, np.ndarray, float, float]]:
    """scored_camera_candidates on the gaps (`_camera_gaps`) of the searched `frames` of an n-frame track."""
    inside = frames[(frames >= 2) & (frames + 1 < n)]
    gaps = [g for g in gaps if np.linalg.norm(g[1]) > MIN_STEP_M and g[3] > CANDIDATE_CHI2_3DOF]
    if not gaps:
        return []
    sample = inside[np.unique(np.linspace(0, len(inside) - 1, min(SCALE_PAIRS, len(inside))).astype(int))]
    ks = np.array([g[0] for g in gaps], dtype=int)
    pairs = np.unique(np.concatenate([sample, ks - 1, ks, ks + 1]))
    residuals = np.asarray(odometry(pairs), float)
    var_r = odometry_scale_var(residuals[np.isin(pairs, sample)])
    if var_r is None:
        return []
    at = dict(zip(pairs.tolist(), residuals))
    scored = []
    for k, d, var_d, _, _ in gaps:
        r_before, r, r_after = at[k - 1], at[k], at[k + 1]
        if not np.all(np.isfinite(np.concatenate([r_before, r, r_after]))):
            continue
        J, chi2, disagreement = joint_step(d, var_d, r, var_r)
        # A one-frame SLAM glitch at k (or at k - 1) shows in pair k and, reversed, in pair k + 1 (or k - 1);
        # a jump leaves those neighbours alone. A neighbour nearer the reversal than zero is a glitch.
        glitch = any(np.sum((nb + r) ** 2) < np.sum(nb ** 2) for nb in (r_before, r_after))
        scored.append((k, J, chi2, np.inf if glitch else disagreement))
    return scored


def find_camera_steps(t: np.ndarray, p_slam_cam: np.ndarray, search: np.ndarray | None = None,
                      odometry=None) -> list[SlamStep]:
    """Relocalisations in a camera's SLAM track: frames from which its position is offset.

    Args:
        t: timestamps (N,) [s].
        p_slam_cam: the camera's positions (N, 3) [m] in the SLAM frame (T_slam_cam[:, :3, 3]).
        search: bool (N,), the frames where a step may begin (all when None).
        odometry: optional callable, frames ks (K,) -> (K, 3) [m]: where the images put camera k
            relative to camera k-1 less where SLAM does, in SLAM-frame axes, NaN where the images
            cannot tell (artisg.tracking.visual_odometry.odometry_residuals). A jump J at k shows
            there as -J; a head that turns or stops does not show at all.

    A frame k is tested with a quadratic in time through the poses of the STEP_WINDOW_S before it
    and one through k and the poses of the STEP_WINDOW_S after it, both taken at t[k] (a step
    begins at k); their position gap d must exceed MIN_STEP_M.

    Without `odometry` (or where the images cannot tell) the camera track decides alone: d must lie
    further than STEP_CHI2_3DOF in the combined variance (each side's residual scatter, floored
    by the track's white noise), and be more significant than the gap of the velocities: a head
    that starts or stops swinging within the window leaves a larger velocity gap than position
    gap. Measured on the benchmark's dynamic-view demonstrations (grasped frames): every
    head-motion position gap above STEP_CHI2_3DOF (chi2 31-65, 7 of them) came with a larger
    velocity gap (chi2 55-230); of the fault set's 20 two-centimetre relocalisations, 15 passed
    both tests (position chi2 37-70), 5 did not (position chi2 21-29, or a velocity gap larger
    than the position gap while the head swung).

    With `odometry`, a gap above CANDIDATE_CHI2_3DOF is a candidate, and the images judge it: the
    residual r at k, with its scale from SCALE_PAIRS pairs spread over the searched frames
    (robust: `odometry_scale_var`), is a second measurement of the same jump. The two are
    combined (`joint_step`); the candidate is a step when they agree (disagreement chi2 below
    CONSISTENT_CHI2_3DOF), the combined jump exceeds MIN_STEP_M and its chi2 exceeds
    STEP_CHI2_JOINT. The offset taken off is the combined estimate. A one-frame SLAM glitch
    shows in pair k and reversed in a neighbouring pair; where a neighbour's residual is nearer
    -r than zero (a glitch, or images that went wrong there) the camera track decides alone.
    Of steps within STEP_WINDOW_S of each other the most significant is kept.

    Returns the steps, earliest first, `offset_m` (3,) [m] in the SLAM frame.
    """
    t = np.asarray(t, float)
    p = np.asarray(p_slam_cam, float)
    frames = np.arange(len(t)) if search is None else np.flatnonzero(np.asarray(search, bool))
    gaps = _camera_gaps(t, p, frames)  # both tests read the same two-sided fits
    found: list[SlamStep] = []
    judged: set[int] = set()
    if odometry is not None:
        for k, J, chi2, disagreement in _score_candidates(gaps, frames, len(t), odometry):
            if np.isinf(disagreement):
                continue  # a glitch, or a neighbour the images got wrong: the camera track decides
            judged.add(k)
            if disagreement < CONSISTENT_CHI2_3DOF and np.linalg.norm(J) > MIN_STEP_M and chi2 > STEP_CHI2_JOINT:
                found.append(SlamStep(k, J, chi2))
    for k, d, _, chi2, chi2_velocity in gaps:
        if k in judged or np.linalg.norm(d) <= MIN_STEP_M:
            continue
        if chi2 > STEP_CHI2_3DOF and chi2 > chi2_velocity:
            found.append(SlamStep(k, d, chi2))
    return _strongest_apart(t, found)


def find_slam_steps(t: np.ndarray, p_world: np.ndarray, candidates: np.ndarray,
                    position_var_m2: np.ndarray) -> list[SlamStep]:
    """Steps of a measured position track at candidate frames.

    Args:
        t: timestamps (N,) [s].
        p_world: measured positions (N, 3) [m], NaN where a frame has none.
        candidates: frames (K,) to test (the filter's isolated rejections).
        position_var_m2: per-frame measurement variance of each position axis (N,) [m^2]; a floor
            on the lines' scatter, so a side whose few points happen to be collinear is not
            taken for exact.

    A candidate k is a step when the line through the measurements of the STEP_WINDOW_S before it
    and the line through those of the STEP_WINDOW_S after it, both evaluated at t[k], are more
    than MIN_STEP_M apart and further than STEP_CHI2_3DOF in their combined variance. Frame k
    itself is left out of both lines, so a one-frame spike there leaves them together.
    """
    t = np.asarray(t, float)
    p = np.asarray(p_world, float)
    has = np.all(np.isfinite(p), axis=1)
    steps: list[SlamStep] = []
    for k in np.asarray(candidates, int):
        before = np.flatnonzero(has & (t < t[k]) & (t >= t[k] - STEP_WINDOW_S))
        after = np.flatnonzero(has & (t > t[k]) & (t <= t[k] + STEP_WINDOW_S))
        if len(before) < MIN_SIDE_FRAMES or len(after) < MIN_SIDE_FRAMES or not has[k]:
            continue
        xb, vb = _line_at(t[before], p[before], t[k])
        xa, va = _line_at(t[after], p[after], t[k])
        floor_b = float(np.mean(position_var_m2[before])) / len(before)
        floor_a = float(np.mean(position_var_m2[after])) / len(after)
        var = np.maximum(vb, floor_b) + np.maximum(va, floor_a)
        d = xa - xb
        chi2 = float(np.sum(d ** 2 / var))
        if np.linalg.norm(d) > MIN_STEP_M and chi2 > STEP_CHI2_3DOF:
            steps.append(SlamStep(int(k), d, chi2))
    return steps


def isolated_rejections(status: np.ndarray, has_measurement: np.ndarray, rejected: str) -> np.ndarray:
    """Frames (K,) whose measurement was rejected while the previous and the next measured frames' were
    not: where a step the filter then walks over begins, or a one-frame spike. A run of rejections is
    left out: it is a run of wrong detections (or a step the filter restarts on, whose track is
    already cut there)."""
    m = np.flatnonzero(np.asarray(has_measurement, bool))
    s = np.asarray(status)
    return np.array([m[i] for i in range(1, len(m) - 1)
                     if s[m[i]] == rejected and s[m[i - 1]] != rejected and s[m[i + 1]] != rejected], dtype=int)


def undo_slam_steps(T_world: np.ndarray, steps: list[SlamStep]) -> np.ndarray:
    """Poses (N, 4, 4) with each step's offset taken off the positions of its frame and all later ones."""
    out = np.array(T_world, dtype=float)
    for s in steps:
        out[s.frame:, :3, 3] -= s.offset_m
    return out


def filter_undoing_steps(t: np.ndarray, T_meas: np.ndarray, cov_meas: np.ndarray, *,
                         params: PoseFilterParams | None = None, smooth: bool = True,
                         search: np.ndarray | None = None) -> tuple[FilteredTrack, np.ndarray, list[SlamStep]]:
    """filter_poses, then, if the track shows SLAM steps at frames the gate rejected, the same on the
    measurements with the steps taken off.

    Args: as filter_poses (t (N,) [s], T_meas (N, 4, 4) world-frame poses, NaN where none, cov_meas
    (N, 6, 6) of (dp [m], dtheta [rad])), and `search`, bool (N,): the frames where a step may be
    found (all when None). track_demo passes the grasped frames: there the tip is held to the
    element's joint and moves smoothly; the free hand's reach and stop at the handle is not a line
    over STEP_WINDOW_S (on the fault set's dynamic-view demonstrations, isolated rejections there
    left lines 1.5-4 cm apart without any relocalisation).

    Returns (track, measurements (N, 4, 4) as filtered, the steps found (empty: the first pass)).
    """
    T_meas = np.asarray(T_meas, dtype=float)
    cov_meas = np.asarray(cov_meas, dtype=float)
    track = filter_poses(t, T_meas, cov_meas, params=params, smooth=smooth)
    has = np.all(np.isfinite(T_meas.reshape(len(T_meas), -1)), axis=1)
    position_var = np.full(len(T_meas), np.nan)
    position_var[has] = np.trace(cov_meas[has, :3, :3], axis1=1, axis2=2) / 3.0
    candidates = isolated_rejections(track.status, has, STATUS_REJECTED)
    if search is not None:
        candidates = candidates[np.asarray(search, bool)[candidates]]
    steps = find_slam_steps(t, np.where(has[:, None], T_meas[:, :3, 3], np.nan), candidates, position_var)
    if not steps:
        return track, T_meas, steps
    T_fixed = undo_slam_steps(T_meas, steps)
    return filter_poses(t, T_fixed, cov_meas, params=params, smooth=smooth), T_fixed, steps
