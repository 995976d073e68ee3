"""Completing a track whose end the camera lost, along the joint its measured part shows.

A drop-down door (dishwasher, oven) ends with the hand under the door, out of any standing
person's sight: the last second or two of the motion has no measurement. A smoother holds
the last pose there (or, with a constant-velocity model, runs off along the tangent); the
element itself constrains the hand to its joint. So the lost end is predicted on the joint:
the joint fitted to the measured part (artisg.articulation), its coordinate (angle about the
axis, or travel along it) continued at its last measured rate decaying with the filter's
velocity time constant tau:

    s(t) = s_last + v_last * tau * (1 - exp(-(t - t_last) / tau))

and every predicted pose is the last measured one moved by that joint motion (rotation about
the axis line, or translation along it), orientation included. On a revolute joint the motion
is measured instead where the door leaf is found in the depth images (`complete_lost_end`'s
`follow`: artisg.tracking.leaf_follow); between those frames it is interpolated, after them it
continues at their last rate, decaying the same way. Predicted frames keep quality 0
and their "predicted" status: they are a model's guess, never evidence for the joint.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

RATE_WINDOW_S = 0.3  # the joint's last rate is fitted over this much of the measured end [s]
MIN_RATE_SAMPLES = 3


def joint_coordinate(positions: np.ndarray, joint_type: str, point: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Joint coordinate of tip positions (N, 3) [m]: unwrapped angle about the axis line [rad] (revolute,
    from the first position) or travel along the axis [m] (prismatic, from the first position)."""
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    r = np.asarray(positions, float) - np.asarray(point, float)
    if joint_type == "prismatic":
        return (r - r[0]) @ d
    radial = r - np.outer(r @ d, d)
    e1 = radial[0] / max(np.linalg.norm(radial[0]), 1e-12)
    e2 = np.cross(d, e1)
    return np.unwrap(np.arctan2(radial @ e2, radial @ e1))


def joint_motion(joint_type: str, point: np.ndarray, direction: np.ndarray, amount: float) -> np.ndarray:
    """4x4 world-frame motion of the joint by `amount` [rad or m] about/along the axis line."""
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    T = np.eye(4)
    if joint_type == "prismatic":
        T[:3, 3] = amount * d
        return T
    R = Rotation.from_rotvec(amount * d).as_matrix()
    T[:3, :3] = R
    T[:3, 3] = np.asarray(point, float) - R @ np.asarray(point, float)
    return T


def last_rate(t: np.ndarray, T_world_tip: np.ndarray, measured: np.ndarray, estimate) -> float:
    """The joint's rate [rad/s or m/s] over the last RATE_WINDOW_S of the `measured` frames (0 with fewer
    than MIN_RATE_SAMPLES there)."""
    k_last = int(np.flatnonzero(measured)[-1])
    ks = np.flatnonzero(measured & (t >= t[k_last] - RATE_WINDOW_S))
    if len(ks) < MIN_RATE_SAMPLES:
        return 0.0
    s = joint_coordinate(np.asarray(T_world_tip, float)[ks, :3, 3], estimate.type, estimate.axis_point,
                         estimate.axis_direction)
    return float(np.polyfit(t[ks] - t[k_last], s, 1)[0])


def _known_frames(k_last: int, lost: np.ndarray, followed: np.ndarray | None) -> list[int]:
    """The frames whose joint motion is known: the last measured one, then the `lost` frames where `followed`
    is finite."""
    return [k_last] + ([] if followed is None else [int(k) for k in np.flatnonzero(lost) if np.isfinite(followed[k])])


def lost_amounts(t: np.ndarray, k_last: int, lost: np.ndarray, rate: float, tau_s: float,
                 followed: np.ndarray | None = None) -> np.ndarray:
    """The joint's motion since frame k_last at each `lost` frame (N,) [rad or m] (0 elsewhere).

    Without `followed` (or where it is NaN throughout) the last rate decays with tau_s:
    rate * tau * (1 - exp(-(t - t_last) / tau)). With `followed` ((N,), the motion measured some other
    way at some lost frames, NaN elsewhere: artisg.tracking.leaf_follow) those frames take it, lost
    frames between two measured values (the last measurement counting as 0) are interpolated in
    time, and frames after the last one continue from it at its rate, decaying the same way."""
    amounts = np.zeros(len(t))
    L = np.flatnonzero(lost)
    known_k = _known_frames(k_last, lost, followed)
    known_v = [0.0] + [float(followed[k]) for k in known_k[1:]]
    k_end, v_end = known_k[-1], known_v[-1]
    if len(known_k) >= 3:  # the followed motion's own last rate
        tail = [i for i, k in enumerate(known_k) if t[k] >= t[k_end] - RATE_WINDOW_S]
        if len(tail) >= 2:
            rate = float(np.polyfit(t[[known_k[i] for i in tail]] - t[k_end], [known_v[i] for i in tail], 1)[0])
    for k in L:
        if k <= k_end:
            amounts[k] = float(np.interp(t[k], t[known_k], known_v))
        else:
            amounts[k] = v_end + rate * tau_s * (1.0 - np.exp(-(t[k] - t[k_end]) / tau_s))
    return amounts


def predicted_end(t: np.ndarray, T_world_tip: np.ndarray, measured: np.ndarray, lost: np.ndarray,
                  estimate, tau_s: float, followed: np.ndarray | None = None,
                  axis_point: np.ndarray | None = None, rate: float | None = None,
                  axis_direction: np.ndarray | None = None) -> np.ndarray:
    """Poses T_world_tip (N, 4, 4) with the `lost` frames (bool (N,), all after the last `measured` one)
    moved along the joint `estimate` (an artisg.articulation.ArticulationEstimate of the measured
    span) from the last measured pose by `lost_amounts`; other rows unchanged. `axis_point` (3,) [m]
    moves a revolute axis (same direction) for that motion, e.g. to where a followed door leaf turns;
    `rate` is `last_rate` when the caller has it already; `axis_direction` (3,) turns a revolute axis about
    its point, e.g. to the direction a followed door leaf's planes contain."""
    out = np.array(T_world_tip, dtype=float)
    k_last = int(np.flatnonzero(measured)[-1])
    if rate is None:
        rate = last_rate(t, out, measured, estimate)
    amounts = lost_amounts(t, k_last, lost, rate, tau_s, followed)
    point = estimate.axis_point if axis_point is None else np.asarray(axis_point, float)
    direction = estimate.axis_direction if axis_direction is None else np.asarray(axis_direction, float)
    for k in np.flatnonzero(lost):
        out[k] = joint_motion(estimate.type, point, direction, amounts[k]) @ out[k_last]
    return out


def lost_end_frames(grasped: np.ndarray, measured: np.ndarray) -> np.ndarray:
    """Grasped frames after the last measured grasped frame (bool (N,)); none if no grasped frame is measured."""
    g = np.asarray(grasped, bool)
    m = g & np.asarray(measured, bool)
    out = np.zeros(len(g), bool)
    if m.any():
        k_last = int(np.flatnonzero(m)[-1])
        out[k_last + 1:] = g[k_last + 1:]
    return out


@dataclass(frozen=True)
class LostEnd:
    """What complete_lost_end did.

    Attributes:
        T_world_tip: (N, 4, 4) the poses, the lost end's frames predicted on the joint.
        n_predicted: lost frames predicted (0: no lost end, the poses are the input's).
        axis_point: (3,) [m] where the followed door leaf turns about (artisg.tracking.leaf_follow), when
            it re-placed the fitted axis (same direction); None otherwise.
        axis_direction: (3,) unit, the direction the followed leaf's planes contain, when they were
            enough to say; None otherwise.
        evidence_end: the last frame whose pose rests on evidence: the last measured one, or the last lost
            frame where the leaf was found; after it the motion is extrapolated (its rate decaying), a guess
            that runs on past a door that stopped (at its end stop) out of sight. None without a lost end.
    """

    T_world_tip: np.ndarray
    n_predicted: int
    axis_point: np.ndarray | None = None
    axis_direction: np.ndarray | None = None
    evidence_end: int | None = None


def complete_lost_end(t, T_world_tip, grasped, measured, estimate, tau_s: float, follow=None) -> LostEnd:
    """The grasped frames after the last measurement predicted on the joint `estimate` (an
    artisg.articulation.ArticulationEstimate of the measured span) from the last measured pose.
    Without a lost end the poses come back unchanged.

    `follow`, optional: callable (estimate, measured (N,) bool, lost (N,) bool, rate) -> an object with
    `turn_rad` ((N,) the motion since the last measurement, measured at some lost frames, NaN
    elsewhere), `axis_point` ((3,) where that motion turns about, or None) and `axis_direction` ((3,)
    the axis it turns about, or None): revolute joints only, the door leaf in depth
    (artisg.tracking.leaf_follow.follow_leaf)."""
    lost = lost_end_frames(grasped, measured)
    if not lost.any():
        return LostEnd(np.asarray(T_world_tip, float), 0)
    m = np.asarray(grasped, bool) & np.asarray(measured, bool)
    t = np.asarray(t, float)
    rate = last_rate(t, T_world_tip, m, estimate)
    followed, axis_point, axis_direction = None, None, None
    if follow is not None and estimate.type == "revolute":
        leaf = follow(estimate, m, lost, rate)
        followed, axis_point, axis_direction = leaf.turn_rad, leaf.axis_point, leaf.axis_direction
    T = predicted_end(t, T_world_tip, m, lost, estimate, tau_s, followed, axis_point, rate, axis_direction)
    end = _known_frames(int(np.flatnonzero(m)[-1]), lost, followed)[-1]
    return LostEnd(T, int(lost.sum()), axis_point, axis_direction, end)
