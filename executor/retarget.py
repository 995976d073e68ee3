"""Retargeting: the UMI tip frame onto the Panda TCP frame, and the tip-pose paths the arm follows.

Frames (all 4x4, ``T_a_b`` maps b coordinates into a):

- tip (``robots.umi``): origin midway between the finger pads, z = approach (into the
  front), x = finger axis (closing direction), y = z x x, "up" for a vertical bar.
- tcp (``robots.panda``, frame ``panda_hand_tcp`` / site ``tcp``): origin between the
  finger pads, z = approach, y = finger motion axis, x = y x z.

Correspondence, stated once (``T_TIP_TCP``): same origin, same approach axis, and the
finger axes aligned: tcp y = -tip x, tcp x = tip y, tcp z = tip z (a +90 deg turn about
the approach). The parallel gripper is symmetric, so the sign of the finger axis is free;
this one keeps the Panda's hand upright (tcp x up, as at ``robots.panda.Q_HOME``) when the
UMI is held upright (tip y up).

The Cartesian segments of an opening (``TipPath``): "pregrasp" from a pose backed off
along -approach to the grasp pose (gripper open), "pull" from the grasp pose along the
demonstrated (or generated) path to the release pose (gripper closed), "retreat" from the
release pose backed off along -approach (gripper open). The joint-space "approach" move
and the "grasp"/"release" dwells are added by the timing stage.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from artisg.errors import InputError
from artisg.memory import Articulation, Trajectory

# T_tip_tcp: the Panda TCP expressed in the UMI tip frame (see the module docstring).
T_TIP_TCP = np.array([
    [0.0, -1.0, 0.0, 0.0],
    [1.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, 1.0, 0.0],
    [0.0, 0.0, 0.0, 1.0],
])
T_TIP_TCP.setflags(write=False)

PREGRASP_BACKOFF_M = 0.10  # pre-grasp pose behind the grasp pose, along -approach [m]
RETREAT_BACKOFF_M = 0.10  # retreat pose behind the release pose, along -approach [m]
PATH_SPACING_M = 0.02  # resampled arc-length step of every segment [m] (IK poses and spline knots)
ROTATION_LENGTH_M = 0.1  # arc length counted per radian of tip rotation [m/rad]
SMOOTHING_M = 0.015  # Gaussian width of the local-linear smoother along the arc [m]
# Demonstrated poses below this fraction of the demonstration's best quality are ignored; the rest are
# weighted by quality + QUALITY_FLOOR (a filter's prediction between measurements is still informative).
MIN_QUALITY_FRACTION = 0.3
QUALITY_FLOOR = 0.05
GRIPPER_OPEN_M = 0.08  # finger opening while free [m]
GRIPPER_CLOSED_M = 0.0  # commanded opening while holding (the fingers stop on the handle) [m]
_Z = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class TipPath:
    """The three Cartesian segments of an opening as UMI tip poses T_world_tip, each shape (K, 4, 4).

    Attributes:
        pregrasp: pre-grasp pose -> grasp pose (last pose = grasp), gripper open.
        pull: grasp pose (first) -> release pose (last), gripper closed.
        retreat: release pose (first) -> backed-off pose, gripper open.
        open_width_m: finger opening while free [m].
        closed_width_m: commanded finger opening while holding [m].
    """

    pregrasp: np.ndarray
    pull: np.ndarray
    retreat: np.ndarray
    open_width_m: float = GRIPPER_OPEN_M
    closed_width_m: float = GRIPPER_CLOSED_M

    SEGMENTS = ("pregrasp", "pull", "retreat")

    def segment(self, name: str) -> np.ndarray:
        if name not in self.SEGMENTS:
            raise InputError(f"unknown tip-path segment {name!r}: choose one of {', '.join(self.SEGMENTS)}")
        return getattr(self, name)

    def tcp(self, name: str) -> np.ndarray:
        """The segment as Panda TCP poses T_world_tcp = T_world_tip T_TIP_TCP, shape (K, 4, 4)."""
        return self.segment(name) @ T_TIP_TCP


def pose_matrix(poses_xyzw: np.ndarray) -> np.ndarray:
    """[x y z qx qy qz qw] rows (N, 7) -> 4x4 transforms (N, 4, 4)."""
    p = np.asarray(poses_xyzw, dtype=float)
    T = np.tile(np.eye(4), (len(p), 1, 1))
    T[:, :3, :3] = Rotation.from_quat(p[:, 3:]).as_matrix()
    T[:, :3, 3] = p[:, :3]
    return T


def _arc_length(T: np.ndarray) -> np.ndarray:
    """Cumulative arc length [m] of poses (N, 4, 4): translation plus ROTATION_LENGTH_M per radian."""
    dp = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1)
    rel = np.einsum("nji,njk->nik", T[:-1, :3, :3], T[1:, :3, :3])
    dth = Rotation.from_matrix(rel).magnitude()
    return np.r_[0.0, np.cumsum(dp + ROTATION_LENGTH_M * dth)]


def _local_linear(s: np.ndarray, y: np.ndarray, w: np.ndarray, s_out: np.ndarray, sigma: float) -> np.ndarray:
    """Weighted local-linear regression of y (N, D) over s at s_out (M,): unbiased at the path ends."""
    d = s_out[:, None] - s[None, :]  # (M, N)
    k = w[None, :] * np.exp(-0.5 * (d / sigma) ** 2)
    s0 = k.sum(1)
    s1 = (k * -d).sum(1)
    s2 = (k * d * d).sum(1)
    # Weights of the local linear fit evaluated at its centre: (s2 - s1 * (x - x0)) / det.
    det = s0 * s2 - s1 * s1
    lw = k * (s2[:, None] - s1[:, None] * -d)
    ok = det > 1e-12 * np.maximum(s0 * s2, 1e-30)
    lw[ok] /= det[ok, None]
    lw[~ok] = k[~ok] / np.maximum(s0[~ok, None], 1e-30)  # too few neighbours: plain kernel mean
    return lw @ y


def resample(T_world_tip: np.ndarray, weights: np.ndarray | None = None, *, spacing_m: float = PATH_SPACING_M,
             smoothing_m: float = SMOOTHING_M) -> np.ndarray:
    """Resample poses (N, 4, 4) at equal arc-length steps, smoothing positions and orientations.

    Arc length counts translation plus ROTATION_LENGTH_M per radian, so a turn in place is
    resampled too. ``weights`` (N,) in [0, 1] down-weight poor measurements. Returns (M, 4, 4),
    M >= 2; the first and last poses stay at the path's ends (local-linear fit, no shrinkage).
    """
    T = np.asarray(T_world_tip, dtype=float)
    w = np.ones(len(T)) if weights is None else np.asarray(weights, dtype=float)
    s = _arc_length(T)
    length = float(s[-1])
    n = max(2, int(np.ceil(length / spacing_m)) + 1)
    s_out = np.linspace(0.0, length, n)
    q = Rotation.from_matrix(T[:, :3, :3]).as_quat()
    for i in range(1, len(q)):  # one hemisphere, so averaging is meaningful
        if q[i] @ q[i - 1] < 0:
            q[i] = -q[i]
    if smoothing_m > 0 and len(T) >= 3:
        sigma = max(smoothing_m, 1e-6)
        pos = _local_linear(s, T[:, :3, 3], w, s_out, sigma)
        quat = _local_linear(s, q, w, s_out, sigma)
    else:
        pos = np.stack([np.interp(s_out, s, T[:, i, 3]) for i in range(3)], axis=1)
        quat = np.stack([np.interp(s_out, s, q[:, i]) for i in range(4)], axis=1)
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    out = np.tile(np.eye(4), (n, 1, 1))
    out[:, :3, :3] = Rotation.from_quat(quat).as_matrix()
    out[:, :3, 3] = pos
    return out


def demonstrated_pull(trajectory: Trajectory, *, min_quality_fraction: float = MIN_QUALITY_FRACTION,
                      spacing_m: float = PATH_SPACING_M, smoothing_m: float = SMOOTHING_M) -> np.ndarray:
    """The pull segment from a demonstration: tip poses T_world_tip (M, 4, 4) from grasp to release.

    Poses with quality below ``min_quality_fraction`` x the best quality are dropped (all are
    kept if fewer than 2 remain, or if none was measured), the rest weighted by quality +
    QUALITY_FLOOR, resampled every ``spacing_m`` of arc length and smoothed (``resample``). The
    first kept pose is the grasp (the tracked trajectory starts at the first contact p_1).
    """
    q = trajectory.quality
    keep = q >= min_quality_fraction * q.max() if q.max() > 0 else np.ones(len(q), bool)
    if int(keep.sum()) < 2:
        keep = np.ones(len(q), bool)
    T = pose_matrix(trajectory.poses[keep])
    return resample(T, q[keep] + QUALITY_FLOOR, spacing_m=spacing_m, smoothing_m=smoothing_m)


def grasp_pose(grasp_point: np.ndarray, approach_dir: np.ndarray, up_hint: np.ndarray | None = None) -> np.ndarray:
    """T_world_tip for a grasp at ``grasp_point`` [m] approaching along ``approach_dir`` (into the front).

    Tip y is ``up_hint`` (default world z; for a horizontal bar, the bar's direction) made
    orthogonal to the approach; x = y x z closes the fingers across it.
    """
    z = np.asarray(approach_dir, dtype=float)
    nz = float(np.linalg.norm(z))
    if nz < 1e-9:
        raise InputError(f"approach direction has zero length: {z.tolist()}")
    z = z / nz
    up = _Z if up_hint is None else np.asarray(up_hint, dtype=float)
    y = up - (up @ z) * z
    if np.linalg.norm(y) < 1e-6:  # approach along the hint: any perpendicular will do
        y = np.array([1.0, 0.0, 0.0]) - z[0] * z
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, z])
    T[:3, 3] = np.asarray(grasp_point, dtype=float)
    return T


def _axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    return Rotation.from_rotvec(np.asarray(axis, dtype=float) * angle).as_matrix()


def path_from_articulation(articulation: Articulation, grasp_point: np.ndarray, approach_dir: np.ndarray,
                           opening: float, *, up_hint: np.ndarray | None = None,
                           spacing_m: float = PATH_SPACING_M) -> np.ndarray:
    """The pull segment an articulation predicts: tip poses T_world_tip (M, 4, 4) from the grasp.

    Revolute: the grasp pose rotated about the axis (through ``axis_point`` along
    ``axis_direction``) by 0..``opening`` [rad], positive = opening. Prismatic: translated
    along the axis by 0..``opening`` [m]. The tip turns with the moving part.
    """
    if not np.isfinite(opening) or opening <= 0:
        raise InputError(f"opening must be > 0 (rad or m), got {opening!r}")
    T0 = grasp_pose(grasp_point, approach_dir, up_hint)
    d = articulation.axis_direction
    if articulation.type == "revolute":
        r = T0[:3, 3] - articulation.axis_point
        radius = float(np.linalg.norm(r - (r @ d) * d))
        n = max(2, int(np.ceil(opening * (radius + ROTATION_LENGTH_M) / spacing_m)) + 1)
        out = np.empty((n, 4, 4))
        for k, a in enumerate(np.linspace(0.0, opening, n)):
            R = _axis_rotation(d, a)
            out[k] = np.eye(4)
            out[k, :3, :3] = R @ T0[:3, :3]
            out[k, :3, 3] = articulation.axis_point + R @ (T0[:3, 3] - articulation.axis_point)
        return out
    n = max(2, int(np.ceil(opening / spacing_m)) + 1)
    out = np.tile(T0, (n, 1, 1))
    out[:, :3, 3] += np.linspace(0.0, opening, n)[:, None] * d
    return out


def pull_path(grasp_point: np.ndarray, approach_dir: np.ndarray, distance: float, *,
              up_hint: np.ndarray | None = None, spacing_m: float = PATH_SPACING_M) -> np.ndarray:
    """Straight back from the handle: tip poses (M, 4, 4), orientation fixed, moving ``distance`` [m] along -approach."""
    if not np.isfinite(distance) or distance <= 0:
        raise InputError(f"pull distance must be > 0 m, got {distance!r}")
    T0 = grasp_pose(grasp_point, approach_dir, up_hint)
    n = max(2, int(np.ceil(distance / spacing_m)) + 1)
    out = np.tile(T0, (n, 1, 1))
    out[:, :3, 3] -= np.linspace(0.0, distance, n)[:, None] * T0[:3, 2]
    return out


def truncate_path(T_world_tip: np.ndarray, fraction: float) -> np.ndarray:
    """The first ``fraction`` (0, 1] of a path (M, 4, 4) by arc length (translation + ROTATION_LENGTH_M per
    radian; for an arc about a fixed axis that is the same fraction of the opening angle); >= 2 poses."""
    if not 0 < fraction <= 1:
        raise InputError(f"path fraction must be in (0, 1], got {fraction!r}")
    T = np.asarray(T_world_tip, dtype=float)
    if fraction == 1:
        return T
    s = _arc_length(T)
    return T[: max(2, int(np.searchsorted(s, fraction * s[-1], side="right")))]


def _backoff_line(T_end: np.ndarray, backoff_m: float, spacing_m: float, towards_end: bool) -> np.ndarray:
    """Poses along the approach axis of ``T_end`` between T_end and T_end backed off by ``backoff_m``."""
    n = max(2, int(np.ceil(backoff_m / spacing_m)) + 1)
    d = np.linspace(backoff_m, 0.0, n) if towards_end else np.linspace(0.0, backoff_m, n)
    out = np.tile(T_end, (n, 1, 1))
    out[:, :3, 3] -= d[:, None] * T_end[:3, 2]
    return out


def build_tip_path(pull_tip: np.ndarray, *, pregrasp_m: float = PREGRASP_BACKOFF_M, retreat_m: float = RETREAT_BACKOFF_M,
                   spacing_m: float = PATH_SPACING_M) -> TipPath:
    """Wrap a pull segment (tip poses (M, 4, 4), grasp first) with the pre-grasp approach line and the retreat line."""
    pull = np.asarray(pull_tip, dtype=float)
    if pull.ndim != 3 or pull.shape[1:] != (4, 4) or len(pull) < 2:
        raise InputError(f"pull path must have shape (M >= 2, 4, 4), got {pull.shape}")
    return TipPath(
        pregrasp=_backoff_line(pull[0], pregrasp_m, spacing_m, towards_end=True),
        pull=pull,
        retreat=_backoff_line(pull[-1], retreat_m, spacing_m, towards_end=False),
    )
