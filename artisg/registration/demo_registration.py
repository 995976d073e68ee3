"""Registering a demonstration's SLAM frame to the scan (world) frame through the anchor marker (paper IV-B).

A demonstration recorded with ``registration == "anchor"`` has camera poses in its own
SLAM frame; its first frames look at the wall marker. With the marker's pose in the scan
frame (``T_world_anchor``, located in the scan by `locate_anchor` and stored in the graph),
the demo is registered by ``T_world_slam = T_world_anchor T_slam_anchor^-1``. A demo with
``"shared"`` registration is already in the scan frame.

Both SLAM frames are gravity-aligned (z up), as visual-inertial SLAM gives them: only yaw
and position are unobservable there. With ``gravity_aligned`` (the default) the
registration is therefore a yaw rotation plus a translation, fitted to the two marker
poses; the marker's roll and pitch, which one 16 cm marker measures worst, do not tilt
the demonstration. Pass ``gravity_aligned=False`` for SLAM frames that are not.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from artisg.errors import InputError
from artisg.registration.anchor_pose import AnchorObservation, anchor_sightings, locate_anchor

FRAMES: tuple[str, ...] = ("world", "demo-slam")
# Stop looking for the anchor after it has been seen and then missed this many frames in a row.
ANCHOR_MISS_FRAMES = 15
# Use sightings only while the camera has walked at most this far since the first one [m]: SLAM drift
# grows with the distance walked, and frames taken on the way to the task would carry it into the anchor.
ANCHOR_MAX_PATH_M = 0.3


@dataclass(frozen=True)
class Registration:
    """How a demonstration's poses map to the world (scan) frame.

    Attributes:
        T_world_slam: 4x4 transform from the demo's SLAM frame to the world frame [m].
        frame: "world" (registered, or shared with the scan) or "demo-slam" (not registered:
            an "anchor" demo tracked without the anchor's world pose).
        method: "anchor", "shared" or "none".
        anchor_in_demo: the anchor located in the demo's SLAM frame (method "anchor"), else None.
    """

    T_world_slam: np.ndarray
    frame: str
    method: str
    anchor_in_demo: AnchorObservation | None = None

    def as_dict(self) -> dict:
        return {"frame": self.frame, "method": self.method, "T_world_slam": self.T_world_slam.reshape(-1).tolist(),
                "anchor_in_demo": None if self.anchor_in_demo is None else self.anchor_in_demo.as_dict()}


def check_pose(T, name: str) -> np.ndarray:
    """A 4x4 rigid transform as float array, or InputError naming `name`."""
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise InputError(f"{name} must be a finite 4x4 transform, got shape {T.shape}")
    R = T[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or abs(np.linalg.det(R) - 1.0) > 1e-6 \
            or np.abs(T[3] - [0, 0, 0, 1]).max() > 1e-9:
        raise InputError(f"{name} is not a rigid transform (rotation not orthonormal or bottom row not 0 0 0 1)")
    return T


def yaw_translation_fit(T_world_anchor: np.ndarray, T_slam_anchor: np.ndarray) -> np.ndarray:
    """The yaw-plus-translation T_world_slam closest to mapping `T_slam_anchor` onto `T_world_anchor`.

    Rotation: the z rotation nearest (Frobenius) to R_wa R_sa^T; translation: the marker centre maps exactly.
    """
    M = T_world_anchor[:3, :3] @ T_slam_anchor[:3, :3].T
    yaw = np.arctan2(M[1, 0] - M[0, 1], M[0, 0] + M[1, 1])
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    T[:3, 3] = T_world_anchor[:3, 3] - T[:3, :3] @ T_slam_anchor[:3, 3]
    return T


def near_first_sighting(sightings: dict, T_world_cam: np.ndarray, max_path_m: float) -> dict:
    """The sightings taken before the camera has walked `max_path_m` [m] (along its path) from the first one."""
    if not sightings:
        return sightings
    k0 = min(sightings)
    steps = np.linalg.norm(np.diff(T_world_cam[k0:, :3, 3], axis=0), axis=1)
    path = np.concatenate([[0.0], np.cumsum(steps)])
    return {k: c for k, c in sightings.items() if path[k - k0] <= max_path_m}


def register_demo(demo, T_world_anchor=None, *, gravity_aligned: bool = True) -> Registration:
    """The demo's registration to the world frame.

    Args:
        demo: an artisg.demo.Demonstration.
        T_world_anchor: the anchor marker's pose in the world (scan) frame, 4x4; needed to
            register an "anchor" demo. Without it an "anchor" demo stays in its SLAM frame
            (frame "demo-slam"); ignored for "shared" demos.
        gravity_aligned: both frames have z up (VIO): fit yaw + translation only.

    Raises:
        AnchorNotFound: an "anchor" demo whose first frames do not show the marker well enough.
    """
    if demo.registration == "shared":
        return Registration(np.eye(4), "world", "shared")
    if T_world_anchor is None:
        return Registration(np.eye(4), "demo-slam", "none")
    T_world_anchor = check_pose(T_world_anchor, "T_world_anchor")
    images = (demo.frames[k].color() for k in range(demo.first_contact))
    sightings = anchor_sightings(images, demo.anchor, stop_after_miss=ANCHOR_MISS_FRAMES,
                                 depth_of=lambda k: demo.frames[k].depth_m(), intrinsics=demo.intrinsics)
    sightings = near_first_sighting(sightings, demo.T_world_cam, ANCHOR_MAX_PATH_M)
    obs = locate_anchor(sightings, demo.T_world_cam, demo.intrinsics, demo.anchor)
    if gravity_aligned:
        T_world_slam = yaw_translation_fit(T_world_anchor, obs.T_world_anchor)
    else:
        T_world_slam = T_world_anchor @ np.linalg.inv(obs.T_world_anchor)
    return Registration(T_world_slam, "world", "anchor", obs)


def anchor_pose_from_meta(meta: dict, source: str = "graph") -> np.ndarray:
    """The anchor's world pose stored by the graph builder in ``meta["anchor"]`` (see
    artisg.graph.builder.scan_anchor_meta); InputError naming `source` if the build did not locate it."""
    anchor = meta.get("anchor") if isinstance(meta, dict) else None
    if not isinstance(anchor, dict):
        raise InputError(f"{source} has no anchor marker pose (its scan shows no anchor marker); "
                         "demonstrations recorded with anchor registration cannot be registered to it")
    if "T_world_anchor" not in anchor:
        raise InputError(f"{source}: the anchor marker was not located in its scan ({anchor.get('error', '?')})")
    try:
        return check_pose(np.asarray(anchor["T_world_anchor"], dtype=float).reshape(4, 4), f"{source} anchor pose")
    except (TypeError, ValueError):
        raise InputError(f"{source}: anchor pose must be 16 numbers (a row-major 4x4)") from None
