"""Demonstration tracking: the gripper tip's world trajectory from a demo folder (paper IV-B, eqs. 1-3)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial.transform import Rotation

from artisg.articulation import ArticulationEstimate, estimate_from_trajectory
from artisg.errors import ArtisgError, InputError
from artisg.memory.articulation import Trajectory
from artisg.progress import progress as progress_bar
from artisg.registration.demo_registration import Registration, register_demo
from artisg.tracking.pose_filter import (
    STATUS_MEASURED,
    STATUS_PREDICTED,
    STATUS_REJECTED,
    PoseFilterParams,
    continuous_quaternions,
    filter_poses,
)
from artisg.tracking.gap_fill import fill_gaps
from artisg.tracking.leaf_follow import follow_leaf
from artisg.tracking.lost_end import complete_lost_end, joint_coordinate
from artisg.tracking.slam_step import SlamStep, filter_undoing_steps, find_camera_steps, undo_slam_steps
from artisg.tracking.sphere_pose import SpherePoseEstimator, planar_alternatives
from artisg.tracking.visual_odometry import odometry_residuals
from robots.tracking_sphere import REFINEMENTS, MarkerLayout

# Position std [m] of a measurement that earns quality 1; a std s gives min(1, ref / s).
QUALITY_REF_STD_M = 0.001
# Pose distance for choosing between a one-marker view's two poses: metres per radian of rotation.
DISAMBIGUATION_M_PER_RAD = 0.1


class TrackingError(ArtisgError):
    """A demonstration cannot be tracked (e.g. the sphere is never seen)."""


# Single-marker sightings after a hide of at least this [s], with no better measurement after them, are not
# measurements the joint or the lost end can start from (see track_demo).
WEAK_SIGHTING_GAP_S = 0.2


@dataclass(frozen=True)
class TrackOptions:
    """How track_demo works.

    Attributes:
        refinement: ArUco corner refinement, one of robots.tracking_sphere.REFINEMENTS.
        smooth: run the RTS smoother after the forward filter (offline); False = causal.
        min_markers: fewest markers a frame needs to give a measurement.
        filter: the Kalman filter's noise model and gate.
        disambiguate: choose each one-marker frame's pose between its two planar solutions by the
            track of the multi-marker frames (two filter passes).
        fill_gaps: with `smooth`, bridge each gap of the grasp's measurements of at least
            artisg.tracking.gap_fill.MIN_GAP_S on the joint (artisg.tracking.gap_fill) instead of by
            the smoother's constant-velocity curve, which cuts a door's arc; the frames stay "predicted".
        complete_lost_end: with `smooth`, predict the grasped frames after the last measurement
            along the joint the measured part shows (artisg.tracking.lost_end), instead of holding
            the last pose; they stay "predicted" with quality 0.
        follow_leaf: with `complete_lost_end`, on a revolute joint take the lost frames' angle from
            the door leaf in their depth images (artisg.tracking.leaf_follow) where it is found,
            instead of the decaying last rate; the frames stay "predicted", never evidence.
        undo_slam_steps: find SLAM relocalisations during the grasp and take them off the later
            frames (artisg.tracking.slam_step): first steps of the camera's SLAM track (they show
            while the sphere is hidden or out of view), taken off the camera poses before the
            measurements are made; then steps of the measured sphere positions at a frame the
            gate rejected, taken off the measurements before filtering again.
        check_odometry: with `undo_slam_steps`, judge the camera track's candidate steps by the
            camera motion the demonstration's own RGB-D images show between the two frames
            (artisg.tracking.visual_odometry): a relocalisation jumps in SLAM, not in the images,
            while a head that turns or stops moves both. Without depth the camera track decides alone.
    """

    refinement: str = "edges"
    smooth: bool = True
    min_markers: int = 1
    filter: PoseFilterParams = field(default_factory=PoseFilterParams)
    disambiguate: bool = True
    fill_gaps: bool = True
    complete_lost_end: bool = True
    undo_slam_steps: bool = True
    check_odometry: bool = True
    follow_leaf: bool = True

    def __post_init__(self):
        if self.refinement not in REFINEMENTS:
            raise InputError(f"unknown corner refinement {self.refinement!r}; choose one of {', '.join(REFINEMENTS)}")
        if int(self.min_markers) < 1:
            raise InputError(f"min_markers must be >= 1, got {self.min_markers!r}")


@dataclass(frozen=True)
class TrackResult:
    """The tracked tip of one demonstration; arrays have one row per stored frame (N).

    Attributes:
        trajectory: T_world_tip over all frames in the frame `registration.frame` names (the
            world/scan frame once registered), quality 0 where not measured.
        status: "measured" | "rejected" | "predicted", shape (N,).
        reprojection_rms_px: PnP reprojection RMS [px], NaN without a pose, shape (N,).
        n_markers: sphere markers used, shape (N,).
        raw_poses: unfiltered T_world_tip rows [x y z qx qy qz qw], NaN without a pose, shape (N, 7).
        mahalanobis2: squared Mahalanobis distance to the prediction, NaN without a pose, shape (N,).
        grasped: the demo's grasp flags, shape (N,).
        registration: how the demo's SLAM frame was mapped to the world frame.
        detected_corners_px: per frame, the detected corners of the layout's markers in full-image
            pixels (x right, y down; row 4k+j is corner j of the frame's k-th matched marker, cv2.aruco
            order), shape (4M, 2), (0, 2) when none; None when the tracker did not keep them.
            Recordings draw them on the head-camera images.
        slam_steps: the SLAM relocalisations found and taken off the measurements (and so off
            `raw_poses`) before the final filter pass, earliest first; offsets in the world frame
            the trajectory is in (the camera track's first, then the sphere track's).
        joint: the element's joint estimated from the track (estimate_joint), in the trajectory's
            frame, its axis refined by the door leaf where one was followed, its range the opening
            the whole grasped trajectory reaches (bridged gaps and completed end included); None
            where none could be estimated (`joint_error` says why).
        joint_error: why `joint` is None, else None.
    """

    trajectory: Trajectory
    status: np.ndarray
    reprojection_rms_px: np.ndarray
    n_markers: np.ndarray
    raw_poses: np.ndarray
    mahalanobis2: np.ndarray
    grasped: np.ndarray
    registration: Registration
    detected_corners_px: tuple[np.ndarray, ...] | None = None
    slam_steps: tuple[SlamStep, ...] = ()
    joint: ArticulationEstimate | None = None
    joint_error: str | None = None

    @property
    def frame(self) -> str:
        """"world" (registered or shared with the scan) or "demo-slam" (not registered)."""
        return self.registration.frame

    def count(self, status: str) -> int:
        return int(np.sum(self.status == status))

    @property
    def duration_s(self) -> float:
        return float(self.trajectory.t[-1] - self.trajectory.t[0])

    def evidence_trajectory(self) -> Trajectory:
        """The grasped frames from the first to the last measured one: what the joint is estimated from.
        Gaps between measurements are kept (the smoother interpolates them from both sides); predicted
        frames before the first or after the last measurement are extrapolations, not evidence. The
        full grasped path is `grasped_trajectory()`.

        Raises TrackingError with fewer than 3 such frames."""
        measured = np.flatnonzero(self._measured_grasped())
        keep = self.grasped.copy()
        keep[: measured[0]] = False
        keep[measured[-1] + 1:] = False
        return self._frames(keep)

    def measured_trajectory(self) -> Trajectory:
        """The grasped frames with a measurement (status "measured"), nothing bridged or predicted.

        Raises TrackingError with fewer than 3 such frames."""
        return self._frames(self._measured_grasped())

    def _measured_grasped(self) -> np.ndarray:
        """bool (N,): the grasped frames with a measurement. Raises TrackingError with fewer than 3."""
        keep = self.grasped & (self.status == STATUS_MEASURED)
        if keep.sum() < 3:
            raise TrackingError(f"{int(keep.sum())} measured grasped frame(s): estimating a joint needs at least 3")
        return keep

    def _frames(self, keep: np.ndarray) -> Trajectory:
        """The trajectory at the frames `keep` (bool (N,)) selects."""
        tr = self.trajectory
        return Trajectory(tr.t[keep], tr.poses[keep], tr.quality[keep])

    def grasped_trajectory(self) -> Trajectory:
        """The trajectory restricted to the grasped frames (the element's motion)."""
        g = self.grasped
        if g.sum() < 2:
            raise TrackingError(f"{int(g.sum())} grasped frame(s): a grasped trajectory needs at least 2")
        return self._frames(g)


def _weak_sightings(t: np.ndarray, status: np.ndarray, n_markers: np.ndarray, grasped: np.ndarray) -> np.ndarray:
    """bool (N,): the grasped frames measured on one marker alone, with none on two or more after them, that a
    hide of WEAK_SIGHTING_GAP_S or more separates from the measurements before; none otherwise."""
    measured = grasped & (status == STATUS_MEASURED)
    out = np.zeros(len(t), bool)
    good = np.flatnonzero(measured & (n_markers >= 2))
    if len(good) == 0:
        return out
    seq = np.flatnonzero(measured)
    seq = seq[seq >= good[-1]]  # the last good measurement, then the one-marker ones after it
    hides = np.flatnonzero(np.diff(t[seq]) >= WEAK_SIGHTING_GAP_S)
    if len(hides):
        out[seq[hides[0] + 1:]] = True
    return out


def _disambiguate_single_markers(t, T_meas, cov, alternatives: dict[int, list[np.ndarray]],
                                 opts: TrackOptions) -> None:
    """One-marker frames: keep, of the two planar (IPPE) poses, the one nearer the track of the frames
    with two or more markers (filtered and smoothed without the one-marker frames). In place.

    A single square marker seen at an angle fits two poses; the wrong one is a few centimetres off
    and tilted tens of degrees, and a run of such frames drags a filter with it. Frames with no
    multi-marker track around them keep the full PnP's choice.
    """
    multi = T_meas.copy()
    for k in alternatives:
        multi[k] = np.nan
    if not np.isfinite(multi[:, 0, 0]).any():
        return
    ref = filter_poses(t, multi, cov, params=opts.filter, smooth=True).T_world
    for k, cands in alternatives.items():
        if not cands:
            continue
        R_ref, p_ref = ref[k][:3, :3], ref[k][:3, 3]

        def distance(T):
            angle = np.arccos(np.clip((np.trace(R_ref.T @ T[:3, :3]) - 1.0) / 2.0, -1.0, 1.0))
            return angle * DISAMBIGUATION_M_PER_RAD + float(np.linalg.norm(T[:3, 3] - p_ref))

        best = min(cands + [T_meas[k]], key=distance)
        T_meas[k] = best


def track_demo(demo, *, layout: MarkerLayout | None = None, options: TrackOptions | None = None,
               T_world_anchor: np.ndarray | None = None, gravity_aligned: bool = True,
               progress: bool = False) -> TrackResult:
    """Track the UMI tip through a demonstration.

    Args:
        demo: an artisg.demo.Demonstration (frames with colour images, t, T_world_cam,
            intrinsics, sphere_layout, T_sphere_tip, grasped).
        layout: marker layout to use instead of the demo's own (e.g. a calibrated print).
        options: TrackOptions.
        T_world_anchor: the anchor marker's pose in the world (scan) frame (from the graph
            or the scan, artisg.registration.locate_anchor); registers an "anchor" demo to
            the world frame (artisg.registration.register_demo). Without it an "anchor" demo
            is tracked in its own SLAM frame (``result.frame == "demo-slam"``).
        gravity_aligned: the SLAM frames are z-up (registration fits yaw + translation).
        progress: draw a progress bar on stderr.

    Per frame: detect the layout's markers, PnP on all corners (SQPNP + LM) -> T_cam_sphere
    with a covariance from the reprojection error and the corner geometry; T_world_sphere =
    T_world_cam T_cam_sphere; then the adaptive Kalman filter (and smoother) on SE(3);
    finally T_world_tip = T_world_sphere T_sphere_tip. The element's joint is estimated from the track
    (estimate_joint: `result.joint`); offline (`smooth`), the grasp's hidden stretches are bridged and its
    lost end predicted on that joint (artisg.tracking.gap_fill, lost_end, leaf_follow).

    Raises:
        TrackingError: fewer than 2 frames, or no frame shows enough sphere markers.
        AnchorNotFound: `T_world_anchor` is given but the demo's first frames do not show the anchor.
    """
    opts = options or TrackOptions()
    n = len(demo.frames)
    if n < 2:
        raise TrackingError(f"{getattr(demo, 'root', 'demo')}: {n} frame(s); tracking needs at least 2")
    registration = register_demo(demo, T_world_anchor, gravity_aligned=gravity_aligned)
    estimator = SpherePoseEstimator(layout or demo.sphere_layout, demo.intrinsics, refinement=opts.refinement)
    T_world_cam = registration.T_world_slam @ np.asarray(demo.T_world_cam, dtype=float)
    t = demo.t
    camera_steps: list[SlamStep] = []
    if opts.undo_slam_steps:
        R_world_slam = registration.T_world_slam[:3, :3]
        T_slam_cam = np.asarray(demo.T_world_cam, dtype=float)
        odometry = None
        if opts.check_odometry:
            def odometry(ks):
                return odometry_residuals(demo.frames, demo.intrinsics, T_slam_cam, ks)
        camera_steps = [replace(s, offset_m=R_world_slam @ s.offset_m) for s in find_camera_steps(
            t, T_slam_cam[:, :3, 3], np.asarray(demo.grasped, dtype=bool), odometry=odometry)]
        T_world_cam = undo_slam_steps(T_world_cam, camera_steps)
    T_meas = np.full((n, 4, 4), np.nan)
    cov = np.full((n, 6, 6), np.nan)
    rms = np.full(n, np.nan)
    n_markers = np.zeros(n, dtype=int)
    frames = progress_bar(demo.frames, total=n, label="track", enabled=progress)
    alternatives: dict[int, list[np.ndarray]] = {}
    no_corners = np.zeros((0, 2))
    corners_px = [no_corners] * n
    for k, frame in enumerate(frames):
        meas, corr = estimator.estimate(frame.color())
        if len(corr):
            corners_px[k] = np.asarray(corr.image_points, dtype=float)
        if meas is None or meas.n_markers < opts.min_markers:
            continue
        T_meas[k], cov[k] = meas.in_world(T_world_cam[k])
        rms[k] = meas.rms_px
        n_markers[k] = meas.n_markers
        if meas.n_markers == 1 and opts.disambiguate:
            alternatives[k] = [T_world_cam[k] @ T for T in planar_alternatives(corr, demo.intrinsics)]
    if not np.isfinite(rms).any():
        raise TrackingError(f"{getattr(demo, 'root', 'demo')}: no frame shows {opts.min_markers}+ sphere markers")
    if alternatives and opts.disambiguate:
        _disambiguate_single_markers(t, T_meas, cov, alternatives, opts)
    if opts.undo_slam_steps:
        track, T_meas, steps = filter_undoing_steps(t, T_meas, cov, params=opts.filter, smooth=opts.smooth,
                                                    search=np.asarray(demo.grasped, dtype=bool))
    else:
        track, steps = filter_poses(t, T_meas, cov, params=opts.filter, smooth=opts.smooth), []
    T_sphere_tip = np.asarray(demo.T_sphere_tip, dtype=float)
    T_world_tip = track.T_world @ T_sphere_tip
    poses = np.concatenate([T_world_tip[:, :3, 3], continuous_quaternions(
        Rotation.from_matrix(T_world_tip[:, :3, :3]).as_quat())], axis=1)
    status = np.array(track.status)
    # A few single-marker sightings after a hide, as the sphere goes under a drop-down door, were 2-3 cm off
    # (one marker's pose is weak); the lost end would start from the last of them: they are predicted instead.
    status[_weak_sightings(t, status, n_markers, np.asarray(demo.grasped, bool))] = STATUS_PREDICTED
    measured = status == STATUS_MEASURED
    quality = np.zeros(n)
    pos_std = np.sqrt(np.trace(cov[measured, :3, :3], axis1=1, axis2=2) / 3.0)
    quality[measured] = np.minimum(1.0, QUALITY_REF_STD_M / np.maximum(pos_std, 1e-12))
    raw = np.full((n, 7), np.nan)
    has = np.isfinite(rms)
    raw_tip = T_meas[has] @ T_sphere_tip
    raw[has] = np.concatenate([raw_tip[:, :3, 3], Rotation.from_matrix(raw_tip[:, :3, :3]).as_quat()], axis=1)
    result = TrackResult(Trajectory(t, poses, quality), status, rms, n_markers, raw, track.mahalanobis2,
                         np.asarray(demo.grasped, dtype=bool), registration, tuple(corners_px),
                         tuple(camera_steps) + tuple(steps))
    joint, problem = estimate_joint(result)
    if joint is None or not opts.smooth:
        return replace(result, joint=joint, joint_error=problem)
    follow = None
    if opts.follow_leaf:
        T_world_cam_final = undo_slam_steps(T_world_cam, steps)  # the sphere track's steps are the camera's

        def follow(est, measured, lost, rate):
            return follow_leaf(demo.frames, demo.intrinsics, T_world_cam_final, t, measured, lost,
                               T_world_tip[:, :3, 3], est.axis_point, est.axis_direction, rate_rad_s=rate,
                               swept_rad=est.swept_angle)
    T_final, joint = _completed_on_joint(result, T_world_tip, joint, opts, follow)
    poses = np.concatenate([T_final[:, :3, 3], continuous_quaternions(
        Rotation.from_matrix(T_final[:, :3, :3]).as_quat())], axis=1)
    return replace(result, trajectory=Trajectory(t, poses, quality), joint=joint, joint_error=problem)


def _completed_on_joint(result: TrackResult, T_world_tip: np.ndarray, joint: ArticulationEstimate,
                        opts: TrackOptions, follow=None) -> tuple[np.ndarray, ArticulationEstimate]:
    """The smoothed tip poses T_world_tip (N, 4, 4) with the grasp's gaps bridged and its lost end predicted on
    `joint` (as `opts` asks; `follow`, if any, follows the door leaf: see complete_lost_end), and the joint with
    what the leaf showed of its axis and the opening the completed grasp reaches as its range."""
    t = result.trajectory.t
    measured = result.status == STATUS_MEASURED
    T_final = T_world_tip
    if opts.fill_gaps:
        T_final, _ = fill_gaps(t, T_final, result.grasped & measured, joint)
    shown = np.asarray(result.grasped, bool)  # the grasped frames whose poses rest on evidence
    if opts.complete_lost_end:
        end = complete_lost_end(t, T_final, result.grasped, measured, joint, opts.filter.velocity_tau_s,
                                follow)
        T_final = end.T_world_tip
        if end.evidence_end is not None:
            shown = shown & (np.arange(len(t)) <= end.evidence_end)
        if end.axis_point is not None:  # the leaf's planes and the tips place the axis (leaf_follow)
            joint = replace(joint, axis_point=end.axis_point)
        if end.axis_direction is not None:  # ... and its planes orient it better than a short arc
            joint = replace(joint, axis_direction=end.axis_direction)
    # The opening demonstrated is the whole grasp's, bridged and completed, not the measured span's alone:
    # a drop-down door seen over its first 40 deg and followed to 80 deg was opened 80 deg. Where the lost end
    # runs on past its evidence (the last measurement or leaf found), that extrapolation is not an opening
    # shown: a flip box's lid seen up to its end stop at 90 deg was carried on to 98 deg, and the robot
    # replaying that range pulled the lid into its stop.
    opened = joint_coordinate(T_final[shown, :3, 3], joint.type, joint.axis_point, joint.axis_direction)
    return T_final, replace(joint, range=max(joint.range, float(np.max(np.abs(opened - opened[0])))))


def estimate_joint(result: TrackResult) -> tuple[ArticulationEstimate | None, str | None]:
    """The element's joint from a track: (estimate, None), or (None, why not).

    The type is chosen (artisg.articulation.estimate_from_trajectory) on the measured span with its
    gaps bridged by the smoother (`evidence_trajectory`): a door seen before and after a long
    hide is two short clusters of poses on their own, which a line through both can seem to
    explain, while the bridged span is one continuous motion. The axis of that type is then
    fitted to the measured frames alone (`measured_trajectory`): the bridged frames cut a door's
    arc short and would pull its centre in. Where the measured frames alone admit no fit of the
    type, the span's axis is kept.
    """
    try:
        chosen = estimate_from_trajectory(result.evidence_trajectory())
    except ArtisgError as exc:
        return None, str(exc)
    try:
        return estimate_from_trajectory(result.measured_trajectory(), joint_type=chosen.type), None
    except ArtisgError:
        return chosen, None


__all__ = ["QUALITY_REF_STD_M", "STATUS_MEASURED", "STATUS_PREDICTED", "STATUS_REJECTED", "TrackOptions",
           "TrackResult", "TrackingError", "estimate_joint", "track_demo"]
