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
the axis line, or translation along it), orientation included. Predicted frames keep quality 0
and their "predicted" status: they are a model's guess, never evidence for the joint.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from artisg.errors import ArtisgError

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


def predicted_end(t: np.ndarray, T_world_tip: np.ndarray, measured: np.ndarray, lost: np.ndarray,
                  estimate, tau_s: float) -> np.ndarray:
    """Poses T_world_tip (N, 4, 4) with the `lost` frames (bool (N,), all after the last `measured` one)
    predicted along the joint `estimate` (an artisg.articulation.ArticulationEstimate of the measured
    span); other rows unchanged."""
    out = np.array(T_world_tip, dtype=float)
    k_last = int(np.flatnonzero(measured)[-1])
    ks = np.flatnonzero(measured & (t >= t[k_last] - RATE_WINDOW_S))
    s = joint_coordinate(out[ks, :3, 3], estimate.type, estimate.axis_point, estimate.axis_direction)
    rate = float(np.polyfit(t[ks] - t[k_last], s, 1)[0]) if len(ks) >= MIN_RATE_SAMPLES else 0.0
    for k in np.flatnonzero(lost):
        amount = rate * tau_s * (1.0 - np.exp(-(t[k] - t[k_last]) / tau_s))
        out[k] = joint_motion(estimate.type, estimate.axis_point, estimate.axis_direction, amount) @ out[k_last]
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


def complete_lost_end(t, T_world_tip, grasped, measured, evidence, tau_s: float) -> tuple[np.ndarray, bool]:
    """T_world_tip (N, 4, 4) with the grasped frames after the last measurement predicted on the joint that
    `evidence` (the measured-span Trajectory) shows; (poses, whether any frame was predicted). Without a
    lost end, or when no joint can be fitted to the evidence, the poses come back unchanged."""
    from artisg.articulation import estimate_from_trajectory

    lost = lost_end_frames(grasped, measured)
    if not lost.any():
        return np.asarray(T_world_tip, float), False
    try:
        est = estimate_from_trajectory(evidence)
    except ArtisgError:
        return np.asarray(T_world_tip, float), False
    m = np.asarray(grasped, bool) & np.asarray(measured, bool)
    return predicted_end(np.asarray(t, float), T_world_tip, m, lost, est, tau_s), True
