"""Demonstration tracking: sphere PnP per frame, an adaptive Kalman filter on SE(3), the tip trajectory (paper IV-B)."""

from artisg.tracking.pose_filter import (
    STATUSES,
    FilteredTrack,
    PoseFilter,
    PoseFilterParams,
    continuous_quaternions,
    filter_poses,
    poses_from_xyzw,
)
from artisg.tracking.sphere_pose import SphereMeasurement, SpherePoseEstimator, solve_sphere_pose
from artisg.tracking.tracker import TrackingError, TrackOptions, TrackResult, track_demo

__all__ = [
    "FilteredTrack",
    "PoseFilter",
    "PoseFilterParams",
    "STATUSES",
    "SphereMeasurement",
    "SpherePoseEstimator",
    "TrackOptions",
    "TrackResult",
    "TrackingError",
    "continuous_quaternions",
    "filter_poses",
    "poses_from_xyzw",
    "solve_sphere_pose",
    "track_demo",
]
