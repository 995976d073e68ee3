"""Frame-to-frame camera motion from a demonstration's own RGB-D images, to check the SLAM's.

The head camera's SLAM poses are the only link between the sphere seen in the image and the
world. When SLAM relocalises, every later pose jumps; while the head turns or side-steps the
jump hides in the head's own motion (artisg.tracking.slam_step). The images do not jump:
between two consecutive frames the static room moves in the image exactly as the camera moved.
So the camera's motion between frames k-1 and k is measured a second time, from the images
alone, and compared with what SLAM reports.

One pair of frames (k-1, k):

1. Shi-Tomasi corners in frame k-1's grey image, lifted to 3D with its depth (OpenCV camera
   frame: x right, y down, z forward [m]); corners without a depth reading are left out.
2. Pyramidal Lucas-Kanade flow into frame k, started where SLAM's relative pose puts each
   lifted corner (a head turning 10 deg per frame moves the image by 80 px; a SLAM jump of a
   few centimetres moves that start by a few pixels only), kept where the backward flow returns
   within FB_MAX_PX of the corner.
3. PnP RANSAC (EPnP, RANSAC_REPROJ_PX) on the 3D corners of k-1 and their 2D positions in k,
   then Levenberg-Marquardt on the inliers: T_cam{k-1}_cam{k}. Whatever moves with the hand
   (the gripper, the sphere, the door) is outvoted by the room.

The measured motion does not see SLAM's drift or jumps; it has its own error (about 1-2 mm per
pair in position on the benchmark's renders, with occasional worse pairs where the moving door
fills the view), which is why it checks SLAM rather than replacing it.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from artisg.transforms import transform_points
from robots.camera import PinholeIntrinsics

MAX_CORNERS = 600
CORNER_QUALITY = 0.002  # cv2.goodFeaturesToTrack qualityLevel: low, so wood grain and plaster count
CORNER_MIN_DISTANCE_PX = 6.0
LK_WINDOW_PX = 21
LK_LEVELS = 2  # pyramid levels above the base: SLAM's prior leaves only a few pixels to find
FB_MAX_PX = 0.5  # forward-backward flow disagreement above which a corner is dropped [px]
MIN_DEPTH_M = 0.1  # a lifted corner predicted nearer than this to the camera is dropped [m]
RANSAC_REPROJ_PX = 1.0
RANSAC_ITERATIONS = 200
MIN_INLIERS = 12


@dataclass(frozen=True)
class FrameMotion:
    """The camera's motion between two frames, measured from the images.

    Attributes:
        T_cam0_cam1: pose of the later camera in the earlier one's frame (OpenCV convention) [m].
        n_inliers: corners that agreed on it.
        rms_px: reprojection RMS of the inliers in the later image [px].
    """

    T_cam0_cam1: np.ndarray
    n_inliers: int
    rms_px: float


def relative_motion(gray0: np.ndarray, depth0_m: np.ndarray, gray1: np.ndarray,
                    intrinsics: PinholeIntrinsics, T_cam0_cam1_prior: np.ndarray) -> FrameMotion | None:
    """The camera's motion from frame 0 to frame 1 measured from the images.

    Args:
        gray0, gray1: (H, W) uint8 grey images of the two frames.
        depth0_m: (H, W) planar depth of frame 0 [m], NaN where none.
        intrinsics: the camera's pinhole intrinsics [px].
        T_cam0_cam1_prior: the motion SLAM reports (4x4) [m]; only where the flow search starts.

    Returns the motion, or None where too few corners agree (a blank wall, no depth).
    """
    corners = cv2.goodFeaturesToTrack(gray0, MAX_CORNERS, CORNER_QUALITY, CORNER_MIN_DISTANCE_PX)
    if corners is None:
        return None
    u = np.clip(np.rint(corners[:, 0, 0]).astype(int), 0, gray0.shape[1] - 1)
    v = np.clip(np.rint(corners[:, 0, 1]).astype(int), 0, gray0.shape[0] - 1)
    z = depth0_m[v, u].astype(float)
    has = np.isfinite(z) & (z > MIN_DEPTH_M)
    corners, z = corners[has], z[has]
    if len(z) < MIN_INLIERS:
        return None
    X0 = intrinsics.unproject(corners[:, 0], z)
    X1 = transform_points(np.linalg.inv(T_cam0_cam1_prior), X0)
    front = X1[:, 2] > MIN_DEPTH_M
    corners, X0, X1 = corners[front], X0[front], X1[front]
    if len(X0) < MIN_INLIERS:
        return None
    start = intrinsics.project(X1).astype(np.float32).reshape(-1, 1, 2)
    lk = dict(winSize=(LK_WINDOW_PX, LK_WINDOW_PX), maxLevel=LK_LEVELS, flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
    p1, ok1, _ = cv2.calcOpticalFlowPyrLK(gray0, gray1, corners, start, **lk)
    back, ok2, _ = cv2.calcOpticalFlowPyrLK(gray1, gray0, p1, corners.copy(), **lk)
    ok = (ok1[:, 0] == 1) & (ok2[:, 0] == 1) & (np.linalg.norm(back - corners, axis=2)[:, 0] < FB_MAX_PX)
    X0, uv1 = X0[ok], p1[ok, 0].astype(float)
    if len(X0) < MIN_INLIERS:
        return None
    K = intrinsics.K
    found, rvec, tvec, inliers = cv2.solvePnPRansac(X0, uv1, K, None, reprojectionError=RANSAC_REPROJ_PX,
                                                    iterationsCount=RANSAC_ITERATIONS, flags=cv2.SOLVEPNP_EPNP)
    if not found or inliers is None or len(inliers) < MIN_INLIERS:
        return None
    inl = inliers[:, 0]
    rvec, tvec = cv2.solvePnPRefineLM(X0[inl], uv1[inl], K, None, rvec, tvec)
    proj, _ = cv2.projectPoints(X0[inl], rvec, tvec, K, None)
    rms = float(np.sqrt(np.mean(np.sum((proj[:, 0] - uv1[inl]) ** 2, axis=1))))
    T_10 = np.eye(4)
    T_10[:3, :3] = cv2.Rodrigues(rvec)[0]
    T_10[:3, 3] = tvec[:, 0]
    return FrameMotion(np.linalg.inv(T_10), int(len(inl)), rms)


def odometry_residuals(frames, intrinsics: PinholeIntrinsics, T_slam_cam: np.ndarray,
                       pairs: np.ndarray) -> np.ndarray:
    """Where the images put each camera, less where SLAM puts it, relative to the frame before.

    Args:
        frames: the demonstration's frames (each with .color() RGB and .depth_m()).
        intrinsics: the camera's pinhole intrinsics [px].
        T_slam_cam: SLAM camera poses (N, 4, 4) [m].
        pairs: frames k (K,), each measured against frame k-1.

    Returns (K, 3) [m] in the SLAM frame's axes: R_slam_cam[k-1] (p_images - p_slam), where p is
    camera k's position in camera k-1's frame. A SLAM jump of J at frame k gives about -J; NaN
    rows where the images could not tell.
    """
    T = np.asarray(T_slam_cam, dtype=float)
    out = np.full((len(pairs), 3), np.nan)
    cache: dict[int, tuple[np.ndarray, np.ndarray | None]] = {}

    def grey(k: int, need_depth: bool):
        if k not in cache or (need_depth and cache[k][1] is None):
            g = cv2.cvtColor(frames[k].color(), cv2.COLOR_RGB2GRAY)
            cache[k] = (g, frames[k].depth_m() if need_depth else None)
        return cache[k]

    for i, k in enumerate(np.asarray(pairs, dtype=int)):
        if k < 1 or k >= len(T):
            continue
        g0, d0 = grey(k - 1, True)
        g1, _ = grey(k, False)
        T_slam = np.linalg.inv(T[k - 1]) @ T[k]
        motion = relative_motion(g0, d0, g1, intrinsics, T_slam)
        if motion is not None:
            out[i] = T[k - 1][:3, :3] @ (motion.T_cam0_cam1[:3, 3] - T_slam[:3, 3])
    return out


__all__ = ["FrameMotion", "odometry_residuals", "relative_motion"]
