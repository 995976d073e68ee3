"""Per-frame sphere pose: ArUco corners -> PnP (SQPNP + LM) -> T_cam_sphere with its covariance."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from robots.camera import PinholeIntrinsics
from robots.tracking_sphere import MarkerCorrespondences, MarkerLayout, SphereMarkerDetector

# Corner noise assumed when the residual says less: apriltag corners on rendered
# 640x480 views leave ~0.1-0.3 px RMS, but their errors are partly systematic [px].
SIGMA_PX_FLOOR = 0.3
# A marker whose corners reproject worse than this after the joint solve is dropped
# (a stray marker with a layout id, a mis-decoded id) and the pose solved again [px].
MARKER_OUTLIER_PX = 3.0
# Fewest markers left for the outlier pass to drop one.
MIN_MARKERS_FOR_OUTLIER_PASS = 3
# Fewest corners a PnP solve needs (SQPNP: 3; one marker gives 4).
MIN_CORNERS = 4
# Region of interest around the last seen sphere: its corner box grown by this fraction of
# its size on every side, and by at least ROI_MIN_MARGIN_PX. AprilTag refinement costs
# ~30 ms on a full 640x480 frame on a loaded core and scales with the searched area.
ROI_MARGIN_FRACTION = 0.75
ROI_MIN_MARGIN_PX = 48


@dataclass(frozen=True)
class SphereMeasurement:
    """One frame's PnP pose of the sphere in the camera frame.

    Attributes:
        T_cam_sphere: sphere frame -> OpenCV camera frame, shape (4, 4) [m].
        cov_cam: covariance of the left perturbation (dt [m], dtheta [rad]) of T_cam_sphere,
            shape (6, 6): points map as X_cam' = Exp(dtheta) X_cam + dt.
        rms_px: reprojection RMS over the used corners [px].
        sigma_px: corner noise used for cov_cam [px] (residual-based, floored).
        marker_ids: ids of the markers used, shape (M,).
        n_corners: corners used (4 M).
    """

    T_cam_sphere: np.ndarray
    cov_cam: np.ndarray
    rms_px: float
    sigma_px: float
    marker_ids: np.ndarray
    n_corners: int

    @property
    def n_markers(self) -> int:
        return len(self.marker_ids)

    def in_world(self, T_world_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """T_world_sphere (4, 4) and the covariance (6, 6) of its world-frame left perturbation (dp, dtheta).

        T_world_sphere = T_world_cam @ T_cam_sphere; the camera pose is taken as exact here
        (the filter adds its own floor for SLAM noise).
        """
        R_wc = T_world_cam[:3, :3]
        t = self.T_cam_sphere[:3, 3]
        M = np.zeros((6, 6))
        M[:3, :3] = R_wc
        M[:3, 3:] = -R_wc @ _skew(t)  # a rotation about the camera origin moves the sphere centre
        M[3:, 3:] = R_wc
        return T_world_cam @ self.T_cam_sphere, M @ self.cov_cam @ M.T


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _projection_jacobian(points_cam: np.ndarray, fx: float, fy: float) -> np.ndarray:
    """d(pixels)/d(dt, dtheta) for points (N, 3) in the camera frame, shape (2N, 6)."""
    x, y, z = points_cam[:, 0], points_cam[:, 1], points_cam[:, 2]
    iz = 1.0 / z
    n = len(points_cam)
    J_proj = np.zeros((n, 2, 3))
    J_proj[:, 0, 0] = fx * iz
    J_proj[:, 0, 2] = -fx * x * iz * iz
    J_proj[:, 1, 1] = fy * iz
    J_proj[:, 1, 2] = -fy * y * iz * iz
    # dX/d(dt) = I, dX/d(dtheta) = -[X]x
    J_pose = np.zeros((n, 3, 6))
    J_pose[:, :, :3] = np.eye(3)
    J_pose[:, 0, 4], J_pose[:, 0, 5] = z, -y
    J_pose[:, 1, 3], J_pose[:, 1, 5] = -z, x
    J_pose[:, 2, 3], J_pose[:, 2, 4] = y, -x
    return (J_proj @ J_pose).reshape(2 * n, 6)


def planar_alternatives(corr: MarkerCorrespondences, intrinsics: PinholeIntrinsics) -> list[np.ndarray]:
    """Both IPPE solutions T_cam_sphere (4, 4) of a one-marker view (its corners are coplanar: a planar
    target seen at an angle has two poses that fit the image about equally well); [] otherwise."""
    if len(corr.marker_ids) != 1:
        return []
    obj = np.ascontiguousarray(corr.object_points_sphere, np.float64)
    img = np.ascontiguousarray(corr.image_points, np.float64)
    ok, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj, img, intrinsics.K, None, flags=cv2.SOLVEPNP_IPPE)
    out = []
    for rvec, tvec in zip(rvecs if ok else [], tvecs if ok else []):
        T = np.eye(4)
        T[:3, :3] = cv2.Rodrigues(rvec)[0]
        T[:3, 3] = np.asarray(tvec).reshape(3)
        if np.all(obj @ T[:3, :3].T[:, 2] + T[2, 3] > 0):
            out.append(T)
    return out


def _solve(obj: np.ndarray, img: np.ndarray, K: np.ndarray):
    ok, rvec, tvec = cv2.solvePnP(obj, img, K, None, flags=cv2.SOLVEPNP_SQPNP)
    if not ok:
        return None
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, None, rvec, tvec)
    R = cv2.Rodrigues(rvec)[0]
    t = tvec.reshape(3)
    points_cam = obj @ R.T + t
    if np.any(points_cam[:, 2] <= 0):
        return None
    proj = points_cam[:, :2] / points_cam[:, 2:3] * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
    return R, t, points_cam, proj - img


def solve_sphere_pose(corr: MarkerCorrespondences, intrinsics: PinholeIntrinsics) -> SphereMeasurement | None:
    """PnP on all corners of ``corr`` (SQPNP, then Levenberg-Marquardt); None when no pose is possible.

    No pose (an expected outcome, not an error): fewer than MIN_CORNERS corners, a failed solve,
    or a solution behind the camera. With 3 or more markers, one marker reprojecting worse than
    MARKER_OUTLIER_PX is dropped and the pose solved again.
    """
    obj = np.ascontiguousarray(corr.object_points_sphere, dtype=np.float64)
    img = np.ascontiguousarray(corr.image_points, dtype=np.float64)
    ids = corr.marker_ids
    if len(obj) < MIN_CORNERS:
        return None
    K = intrinsics.K
    sol = _solve(obj, img, K)
    if sol is None:
        return None
    if len(ids) >= MIN_MARKERS_FOR_OUTLIER_PASS:
        per_marker = np.sqrt((sol[3].reshape(-1, 4, 2) ** 2).sum(axis=2).mean(axis=1))
        worst = int(np.argmax(per_marker))
        if per_marker[worst] > MARKER_OUTLIER_PX:
            keep = np.repeat(np.arange(len(ids)) != worst, 4)
            retry = _solve(obj[keep], img[keep], K)
            if retry is not None:
                obj, img, ids, sol = obj[keep], img[keep], ids[np.arange(len(ids)) != worst], retry
    R, t, points_cam, residual = sol
    n = len(obj)
    rms = float(np.sqrt((residual ** 2).sum(axis=1).mean()))
    dof = max(2 * n - 6, 1)
    sigma = max(float(np.sqrt((residual ** 2).sum() / dof)), SIGMA_PX_FLOOR)
    J = _projection_jacobian(points_cam, K[0, 0], K[1, 1])
    try:
        cov = sigma ** 2 * np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        return None
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return SphereMeasurement(T, 0.5 * (cov + cov.T), rms, sigma, np.asarray(ids, dtype=int), n)


class SpherePoseEstimator:
    """Detect the layout's markers in an image and solve the sphere pose (the paper's eq. 1).

    Args:
        layout: the sphere's marker layout (markers of other ids or dictionaries are ignored).
        intrinsics: the colour camera's pinhole intrinsics (distortion-free images).
        refinement: corner refinement of robots.tracking_sphere.SphereMarkerDetector.
    """

    def __init__(self, layout: MarkerLayout, intrinsics: PinholeIntrinsics, refinement: str = "edges",
                 use_roi: bool = True):
        self.detector = SphereMarkerDetector(layout, refinement=refinement)
        self.intrinsics = intrinsics
        self.use_roi = use_roi
        self._roi: tuple[int, int, int, int] | None = None  # x0, y0, x1, y1 [px] of the last sphere

    def detect(self, image: np.ndarray) -> MarkerCorrespondences:
        """The layout's markers in a uint8 grey (H, W) or RGB (H, W, 3) image (whole image)."""
        return self.detector.detect(image)

    def _detect_in(self, image: np.ndarray, roi) -> MarkerCorrespondences:
        x0, y0, x1, y1 = roi
        c = self.detector.detect(np.ascontiguousarray(image[y0:y1, x0:x1]))
        return MarkerCorrespondences(c.object_points_sphere, c.image_points + [x0, y0], c.marker_ids)

    def estimate(self, image: np.ndarray) -> tuple[SphereMeasurement | None, MarkerCorrespondences]:
        """The sphere pose in one image (None when too few corners), and the detections it used.

        With ``use_roi``, frames after a detection are searched first around the last sphere
        (a video stream); the whole image is searched when that finds no pose.
        """
        meas = None
        if self.use_roi and self._roi is not None:
            corr = self._detect_in(image, self._roi)
            meas = solve_sphere_pose(corr, self.intrinsics)
        if meas is None:
            corr = self.detector.detect(image)
            meas = solve_sphere_pose(corr, self.intrinsics)
        self._roi = None if meas is None else self._roi_around(corr.image_points, image.shape)
        return meas, corr

    @staticmethod
    def _roi_around(points: np.ndarray, shape) -> tuple[int, int, int, int]:
        lo, hi = points.min(axis=0), points.max(axis=0)
        m = np.maximum((hi - lo) * ROI_MARGIN_FRACTION, ROI_MIN_MARGIN_PX)
        x0, y0 = np.floor(np.maximum(lo - m, 0)).astype(int)
        x1, y1 = np.ceil(np.minimum(hi + m, [shape[1], shape[0]])).astype(int)
        return int(x0), int(y0), int(x1), int(y1)
