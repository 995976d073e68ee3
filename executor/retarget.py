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

Grasp modes (``Grasp``, chosen from the graph by ``choose_grasp``): "pinch" closes the
fingers on a handle (``T_TIP_TCP``). "hook" takes a recessed pull, a finger pocket in the
front: the part slides across its front (its articulation) and the element does not stand
proud of the parent's scanned front (for a demonstrated element, its points are the region
the demonstrator's fingers filled), so there is nothing to close the fingers on.
The fingers stay closed throughout, the TCP is pushed along the approach until the Panda's
fingertips are as deep as the element reaches (less HOOK_CLEARANCE_M), and the hand is
turned a quarter turn about the approach (``T_TIP_TCP_HOOK``) so the closed fingers' thin
side (the pads' 17.6 mm) lies across the pocket, along the demonstrator's finger axis, and
their 30 mm side along it. The path then drags the pocket wall along (a prismatic part along
its articulation's straight line: ``hook_pull``); releasing is backing out along -approach.
The planner runs a hook's first centimetres and its way out of the pocket slowly, as the
"grasp" and "release" stages (executor.planner).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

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
# T_tip_tcp of a hook grasp without insertion: tcp x = tip x (the closed fingers' thin side across the pocket),
# tcp y = tip y. Of the two quarter turns from T_TIP_TCP this is the one that lowers joint 7 (from Q_HOME's
# pi/4 to -pi/4, 2.1 rad inside its limit; the other turn leaves 0.5 rad).
T_TIP_TCP_HOOK = np.eye(4)
T_TIP_TCP_HOOK.setflags(write=False)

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
# Hook grasps (see the module docstring). A hook is chosen where the part slides across its front (a prismatic
# articulation whose axis makes at most this cosine with the approach: 60 deg or more) and the element does not
# stand proud of that front: its points' median depth, along the approach, is at most HOOK_PROUD_MAX_M in front
# of the parent's front surface. A bar handle's points sit 35-60 mm in front (40-55 mm standoff), a recessed
# pull's (a demonstrated element: the region the demonstrator's fingers filled) about level with it; the scanned
# front near a part is smeared over +-15 mm (views registered a centimetre apart), so the cut is in between.
HOOK_MAX_AXIS_COS = 0.5
HOOK_PROUD_MAX_M = 0.02
# The front surface near the grasp: the median depth, along the approach, of the parent's points within this
# radius of the grasp axis [m] (twice the pocket's height, so the face outnumbers the pocket) and within
# FRONT_SLAB_M of the element's centroid along it (not the carcass sides further back).
FRONT_WINDOW_RADIUS_M = 0.12
FRONT_SLAB_M = 0.05
FRONT_MIN_POINTS = 20  # fewer parent points near the grasp: no front estimate, a pinch
ELEMENT_REACH_PERCENTILE = 95.0  # how deep the element reaches: this percentile of its points' depths
# A hook's Panda fingertips stop this short of the element's deepest points [m]: for a demonstrated element,
# where the demonstrator's fingertips were, 1-3 mm short of the pocket bottom give or take the 2 mm grasp
# offset and the tracking error; nearer, a tilted pad's corner reaches the bottom.
HOOK_CLEARANCE_M = 0.005
# The Panda's finger pads end this far past panda_hand_tcp along the approach [m]: measured on the pad boxes
# of robots.panda.panda_spec (example-robot-data's URDF), 9.5 mm; tests check it against the model.
PANDA_FINGERTIP_Z_M = 0.0095
GraspMode = Literal["pinch", "hook"]
GRASP_MODES: tuple[str, ...] = ("pinch", "hook")
_Z = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class Grasp:
    """How the hand takes the element (see the module docstring).

    Attributes:
        mode: "pinch" or "hook".
        T_tip_tcp: the Panda TCP in the UMI tip frame, 4x4.
        open_width_m: finger opening while free [m] (closed for a hook: the fingers go in closed).
        closed_width_m: commanded finger opening while holding [m].
        flush_depth_m: the element's median depth behind its parent's front surface [m] (negative: in front;
            NaN where it was not measured), the figure the mode was chosen on with the articulation.
        fingertip_reach_m: a hook's fingertips go this far past the tip along the approach [m] (NaN for a
            pinch): backing out this far takes them back to where the grasp's tip was.
    """

    mode: GraspMode = "pinch"
    T_tip_tcp: np.ndarray = field(default_factory=lambda: T_TIP_TCP)
    open_width_m: float = GRIPPER_OPEN_M
    closed_width_m: float = GRIPPER_CLOSED_M
    flush_depth_m: float = float("nan")
    fingertip_reach_m: float = float("nan")

    def __post_init__(self):
        if self.mode not in GRASP_MODES:
            raise InputError(f"unknown grasp mode {self.mode!r}: choose one of {', '.join(GRASP_MODES)}")
        T = np.array(self.T_tip_tcp, dtype=float)
        if T.shape != (4, 4):
            raise InputError(f"T_tip_tcp must be 4x4, got shape {T.shape}")
        T.setflags(write=False)
        object.__setattr__(self, "T_tip_tcp", T)


PINCH = Grasp()


def hook_grasp(fingertip_reach_m: float, flush_depth_m: float = float("nan")) -> Grasp:
    """A hook grasp (fingers closed) whose Panda fingertips go ``fingertip_reach_m`` [m] past the tip along the
    approach: the TCP sits PANDA_FINGERTIP_Z_M less far in."""
    if not np.isfinite(fingertip_reach_m):
        raise InputError(f"hook fingertip reach must be finite [m], got {fingertip_reach_m!r}")
    T = T_TIP_TCP_HOOK.copy()
    T[2, 3] = float(fingertip_reach_m) - PANDA_FINGERTIP_Z_M
    return Grasp("hook", T, GRIPPER_CLOSED_M, GRIPPER_CLOSED_M, float(flush_depth_m), float(fingertip_reach_m))


def flush_depth(element_points: np.ndarray, parent_points: np.ndarray, T_world_tip: np.ndarray) -> float:
    """The element's median depth behind its parent's front surface [m], along the approach of the grasp.

    Args:
        element_points: the element's points, world frame, shape (N, 3).
        parent_points: its parent object's points, world frame, shape (P, 3).
        T_world_tip: the grasp pose (tip z = approach, into the front), 4x4.

    Depths are measured from the tip along the approach; the front's is the median of the parent's
    points within FRONT_WINDOW_RADIUS_M of the grasp axis and FRONT_SLAB_M of the element's median
    depth. Returns element - front (> 0: behind the front, < 0: standing proud of it); NaN without
    element points or without FRONT_MIN_POINTS parent points there.
    """
    e = np.asarray(element_points, dtype=float).reshape(-1, 3)
    P = np.asarray(parent_points, dtype=float).reshape(-1, 3)
    if len(e) == 0 or len(P) == 0:
        return float("nan")
    z, o = T_world_tip[:3, 2], T_world_tip[:3, 3]
    d_el = float(np.median((e - o) @ z))
    rel = P - o
    d = rel @ z
    lateral = np.linalg.norm(rel - d[:, None] * z, axis=1)
    near = (lateral <= FRONT_WINDOW_RADIUS_M) & (np.abs(d - d_el) <= FRONT_SLAB_M)
    if int(near.sum()) < FRONT_MIN_POINTS:
        return float("nan")
    return d_el - float(np.median(d[near]))


def slides_across(articulation: Articulation | None, approach: np.ndarray) -> bool:
    """Whether the articulation slides its part across the front: prismatic, its axis within
    acos(HOOK_MAX_AXIS_COS) of perpendicular to the unit ``approach`` (3,)."""
    if articulation is None or articulation.type != "prismatic":
        return False
    return abs(float(articulation.axis_direction @ np.asarray(approach, dtype=float))) <= HOOK_MAX_AXIS_COS


def choose_grasp(element_points: np.ndarray, parent_points: np.ndarray, T_world_tip: np.ndarray,
                 articulation: Articulation | None) -> Grasp:
    """The grasp of an element whose pull starts at the tip pose ``T_world_tip`` (4x4).

    A hook where ``articulation`` slides the part across its front (``slides_across``) and the
    element does not stand proud of it (``flush_depth`` >= -HOOK_PROUD_MAX_M): nothing there to
    close the fingers on, a recess to push sideways. Its Panda fingertips go as deep as the element
    reaches (ELEMENT_REACH_PERCENTILE of its depths) less HOOK_CLEARANCE_M. Else a pinch.
    """
    depth = flush_depth(element_points, parent_points, T_world_tip)
    if not (depth >= -HOOK_PROUD_MAX_M and slides_across(articulation, T_world_tip[:3, 2])):  # NaN: a pinch
        return Grasp(flush_depth_m=depth)
    e = np.asarray(element_points, dtype=float).reshape(-1, 3)
    reach = float(np.percentile((e - T_world_tip[:3, 3]) @ T_world_tip[:3, 2], ELEMENT_REACH_PERCENTILE))
    return hook_grasp(reach - HOOK_CLEARANCE_M, depth)


@dataclass(frozen=True)
class TipPath:
    """The three Cartesian segments of an opening as UMI tip poses T_world_tip, each shape (K, 4, 4).

    Attributes:
        pregrasp: pre-grasp pose -> grasp pose (last pose = grasp), gripper open (a hook: closed).
        pull: grasp pose (first) -> release pose (last), gripper closed.
        retreat: release pose (first) -> backed-off pose, gripper open (a hook: closed).
        grasp: how the hand takes the element: the TCP in the tip frame and the finger widths.
    """

    pregrasp: np.ndarray
    pull: np.ndarray
    retreat: np.ndarray
    grasp: Grasp = PINCH

    SEGMENTS = ("pregrasp", "pull", "retreat")

    @property
    def open_width_m(self) -> float:
        """Finger opening while free [m]."""
        return self.grasp.open_width_m

    @property
    def closed_width_m(self) -> float:
        """Commanded finger opening while holding [m]."""
        return self.grasp.closed_width_m

    def segment(self, name: str) -> np.ndarray:
        if name not in self.SEGMENTS:
            raise InputError(f"unknown tip-path segment {name!r}: choose one of {', '.join(self.SEGMENTS)}")
        return getattr(self, name)

    def tcp(self, name: str) -> np.ndarray:
        """The segment as Panda TCP poses T_world_tcp = T_world_tip T_tip_tcp (the grasp's), shape (K, 4, 4)."""
        return self.segment(name) @ self.grasp.T_tip_tcp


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


# Arc-length steps longer than this many smoothing widths are tracking gaps, bridged linearly before smoothing:
# the tracked steps stay below it (median 5-10 mm; a stove's largest 21 mm), dropouts lie far above (the
# 100-case rollouts: 0.09-0.35 m of arc, rotation included, in a microwave's, a fridge's and wall cabinets' demos).
GAP_FILL_WIDTHS = 3.0


def _fill_gaps(s: np.ndarray, y: np.ndarray, w: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Samples s (N,), y (N, D), weights w (N,) with linearly interpolated ones every ``step`` or less in each
    step of s longer than GAP_FILL_WIDTHS x ``step`` (weighted like the lighter of the two ends), so that the
    local-linear smoother sees no gap.

    Where tracking dropped out (low-quality poses removed), a gap of many smoothing widths is left; there the
    kernel fit extrapolates one side's last slope and the path ran back and forth (a wall cabinet's door:
    19 -> 7 -> 40 -> 28 deg, 30 N against the hinge)."""
    parts_s, parts_y, parts_w = [s[:1]], [y[:1]], [w[:1]]
    for i in range(1, len(s)):
        ds = s[i] - s[i - 1]
        if ds > GAP_FILL_WIDTHS * step:
            k = int(np.ceil(ds / step)) - 1
            t = np.arange(1, k + 1) / (k + 1)
            parts_s.append(s[i - 1] + t * ds)
            parts_y.append(y[i - 1] + t[:, None] * (y[i] - y[i - 1]))
            parts_w.append(np.full(k, min(w[i - 1], w[i])))
        parts_s.append(s[i:i + 1])
        parts_y.append(y[i:i + 1])
        parts_w.append(w[i:i + 1])
    return np.concatenate(parts_s), np.concatenate(parts_y), np.concatenate(parts_w)


def resample(T_world_tip: np.ndarray, weights: np.ndarray | None = None, *, spacing_m: float = PATH_SPACING_M,
             smoothing_m: float = SMOOTHING_M) -> np.ndarray:
    """Resample poses (N, 4, 4) at equal arc-length steps, smoothing positions and orientations.

    Arc length counts translation plus ROTATION_LENGTH_M per radian, so a turn in place is
    resampled too. ``weights`` (N,) in [0, 1] down-weight poor measurements; gaps longer than
    GAP_FILL_WIDTHS smoothing widths are bridged linearly (``_fill_gaps``). Returns (M, 4, 4),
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
        s_f, y_f, w_f = _fill_gaps(s, np.concatenate([T[:, :3, 3], q], axis=1), w, sigma)
        fit = _local_linear(s_f, y_f, w_f, s_out, sigma)
        pos, quat = fit[:, :3], fit[:, 3:]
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


def hook_pull(pull_tip: np.ndarray, articulation: Articulation | None, *,
              spacing_m: float = PATH_SPACING_M) -> np.ndarray:
    """A hook grasp's pull segment (tip poses (M, 4, 4), grasp first) from a pull segment ``pull_tip``.

    Fingers hooked into a pocket only push its wall; they neither hold the part nor tolerate depth
    errors a held handle absorbs: the tracked path's centimetre noise along the approach would pull
    them out of a 13 mm pocket or drive them into its bottom, and its stalls would let the part run
    ahead and strike them. So a prismatic part is pushed along a straight line: the first pose
    translated along ``articulation``'s axis as far as ``pull_tip`` goes along it. A revolute part,
    or none known, keeps ``pull_tip``.
    """
    pull = np.asarray(pull_tip, dtype=float)
    if pull.ndim != 3 or pull.shape[1:] != (4, 4) or len(pull) < 2:
        raise InputError(f"pull path must have shape (M >= 2, 4, 4), got {pull.shape}")
    if articulation is None or articulation.type != "prismatic":
        return pull
    d = articulation.axis_direction
    length = float((pull[-1, :3, 3] - pull[0, :3, 3]) @ d)
    if not length > 0:
        return pull
    n = max(2, int(np.ceil(length / spacing_m)) + 1)
    out = np.tile(pull[0], (n, 1, 1))
    out[:, :3, 3] += np.linspace(0.0, length, n)[:, None] * d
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


def path_span(T_world_tip: np.ndarray, start: float, end: float) -> np.ndarray:
    """The part of a path (M, 4, 4) between the arc-length fractions ``start`` < ``end`` in [0, 1] (as
    truncate_path measures them): from the last pose at or before ``start`` to the last at or before ``end``
    (the end itself for 1), so that the spans (a, b) and (b, c) share their boundary pose; >= 2 poses."""
    if not 0.0 <= start < end <= 1.0:
        raise InputError(f"path span must satisfy 0 <= start < end <= 1, got ({start!r}, {end!r})")
    T = np.asarray(T_world_tip, dtype=float)
    s = _arc_length(T)
    i0 = int(np.clip(np.searchsorted(s, start * s[-1], side="right") - 1, 0, len(T) - 2))
    i1 = len(T) if end == 1.0 else int(np.searchsorted(s, end * s[-1], side="right"))
    return T[i0: max(i1, i0 + 2)]


def _backoff_line(T_end: np.ndarray, backoff_m: float, spacing_m: float, towards_end: bool) -> np.ndarray:
    """Poses along the approach axis of ``T_end`` between T_end and T_end backed off by ``backoff_m``."""
    n = max(2, int(np.ceil(backoff_m / spacing_m)) + 1)
    d = np.linspace(backoff_m, 0.0, n) if towards_end else np.linspace(0.0, backoff_m, n)
    out = np.tile(T_end, (n, 1, 1))
    out[:, :3, 3] -= d[:, None] * T_end[:3, 2]
    return out


def build_tip_path(pull_tip: np.ndarray, *, pregrasp_m: float = PREGRASP_BACKOFF_M, retreat_m: float = RETREAT_BACKOFF_M,
                   spacing_m: float = PATH_SPACING_M, grasp: Grasp = PINCH) -> TipPath:
    """Wrap a pull segment (tip poses (M, 4, 4), grasp first) with the pre-grasp approach line and the retreat line.

    ``grasp``: how the hand takes the element (``choose_grasp``); a hook's lines are the same approach-axis
    lines, run with the fingers closed (in and out of the pocket).
    """
    pull = np.asarray(pull_tip, dtype=float)
    if pull.ndim != 3 or pull.shape[1:] != (4, 4) or len(pull) < 2:
        raise InputError(f"pull path must have shape (M >= 2, 4, 4), got {pull.shape}")
    return TipPath(
        pregrasp=_backoff_line(pull[0], pregrasp_m, spacing_m, towards_end=True),
        pull=pull,
        retreat=_backoff_line(pull[-1], retreat_m, spacing_m, towards_end=False),
        grasp=grasp,
    )
