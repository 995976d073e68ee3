"""Bridging a track's gaps along the joint: the frames between two measurements, moved on the joint.

While the sphere is hidden in the middle of a grasp (the gripper turned away, a door or an arm in
front of it) the smoother bridges the gap with its constant-velocity model: a smooth curve from
one side to the other, which on a door cuts the arc's chord. A door swung 1 rad/s by its handle at
0.5 m, hidden for 1 s, is bridged up to ~3 cm inside its arc. The element constrains the hand to
its joint, so a gap of at least MIN_GAP_S is bridged on the joint instead: the joint coordinate s
(angle about the axis, or travel along it; artisg.tracking.lost_end.joint_coordinate) by a cubic
Hermite curve between its values at the gap's two measured ends, with their rates as end slopes
(the slope at the end of a quadratic fitted over RATE_WINDOW_S of measured frames on each side: a
line's slope there is the rate half a window back, 17 % low on a door still speeding up):

    s(x) = h00(x) s_a + h10(x) T v_a + h01(x) s_b + h11(x) T v_b,   x = (t - t_a) / T,

and each gap pose is the end poses moved on the joint to s, blended by x (positions linearly,
orientations by slerp), so the non-joint part (a grip that slid, tremor) passes from one end's
to the other's. Bridged frames stay "predicted" with quality 0: they are a model's guess, never
evidence for the joint. Only the track and the joint estimate are read.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from artisg.tracking.lost_end import joint_coordinate, joint_motion

MIN_GAP_S = 0.2  # shorter gaps (a dropped frame or two) are left to the smoother [s]
RATE_WINDOW_S = 0.3  # each end's rate is fitted over this much of the measured frames beyond it [s] ...
MIN_RATE_SAMPLES = 4  # ... from at least this many (a quadratic), else the mean rate across the gap


def hermite(x: np.ndarray, s_a: float, v_a: float, s_b: float, v_b: float, duration: float) -> np.ndarray:
    """Cubic Hermite curve at x = (t - t_a) / duration in [0, 1] from (s_a, rate v_a) to (s_b, rate v_b)."""
    x = np.asarray(x, float)
    x2, x3 = x * x, x * x * x
    return ((2 * x3 - 3 * x2 + 1) * s_a + (x3 - 2 * x2 + x) * duration * v_a
            + (-2 * x3 + 3 * x2) * s_b + (x3 - x2) * duration * v_b)


def measured_gaps(t: np.ndarray, measured: np.ndarray, min_gap_s: float = MIN_GAP_S) -> list[tuple[int, int]]:
    """Pairs (a, b) of consecutive `measured` frames (bool (N,)) at least `min_gap_s` [s] apart with frames between."""
    m = np.flatnonzero(measured)
    return [(int(a), int(b)) for a, b in zip(m[:-1], m[1:]) if b > a + 1 and t[b] - t[a] >= min_gap_s]


def fill_gaps(t: np.ndarray, T_world_tip: np.ndarray, measured: np.ndarray, estimate,
              min_gap_s: float = MIN_GAP_S) -> tuple[np.ndarray, int]:
    """T_world_tip (N, 4, 4) with the frames inside each gap of `measured_gaps` moved on the joint `estimate`
    (an artisg.articulation.ArticulationEstimate: type, axis_point, axis_direction); (poses, frames bridged).

    t (N,) [s]; measured: bool (N,), the frames with a measurement (the grasped ones: gaps outside
    the grasp are not the joint's). Rows outside the gaps are returned unchanged."""
    t = np.asarray(t, float)
    out = np.array(T_world_tip, dtype=float)
    gaps = measured_gaps(t, measured, min_gap_s)
    if not gaps:
        return out, 0
    m = np.flatnonzero(measured)
    s = joint_coordinate(out[:, :3, 3], estimate.type, estimate.axis_point, estimate.axis_direction)
    # joint_coordinate unwraps over all rows; the measured ones decide.

    def rate(ks: np.ndarray, at: int, fallback: float) -> float:
        if len(ks) < MIN_RATE_SAMPLES:
            return fallback
        return float(np.polyfit(t[ks] - t[at], s[ks], 2)[1])  # the quadratic's slope at the gap's end

    filled = 0
    for a, b in gaps:
        duration = float(t[b] - t[a])
        mean_rate = float(s[b] - s[a]) / duration
        v_a = rate(m[(t[m] <= t[a]) & (t[m] >= t[a] - RATE_WINDOW_S)], a, mean_rate)
        v_b = rate(m[(t[m] >= t[b]) & (t[m] <= t[b] + RATE_WINDOW_S)], b, mean_rate)
        ks = np.arange(a + 1, b)
        x = (t[ks] - t[a]) / duration
        s_k = hermite(x, float(s[a]), v_a, float(s[b]), v_b, duration)
        T_a, T_b = out[a].copy(), out[b].copy()
        for k, xk, sk in zip(ks, x, s_k):
            A = joint_motion(estimate.type, estimate.axis_point, estimate.axis_direction, sk - s[a]) @ T_a
            B = joint_motion(estimate.type, estimate.axis_point, estimate.axis_direction, sk - s[b]) @ T_b
            out[k, :3, 3] = (1.0 - xk) * A[:3, 3] + xk * B[:3, 3]
            out[k, :3, :3] = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([A[:3, :3], B[:3, :3]])))(xk).as_matrix()
        filled += len(ks)
    return out, filled


__all__ = ["MIN_GAP_S", "fill_gaps", "hermite", "measured_gaps"]
