"""Pinhole intrinsics of a MuJoCo camera and its pose in the OpenCV camera convention.

OpenCV camera frame: x right, y down, z forward (out of the lens). MuJoCo's camera
frame looks down -z with +y up, so R_world_cv = cam_xmat @ diag(1, -1, -1).
Pixel (u, v) has its origin at the centre of the top-left pixel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from artisg.errors import RobotModelError
from artisg.transforms import make_transform

# MuJoCo camera axes -> OpenCV camera axes (flip y and z).
R_MJCAM_CV = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class PinholeIntrinsics:
    """Distortion-free pinhole camera.

    Attributes:
        width, height: image size [px].
        fx, fy: focal lengths [px].
        cx, cy: principal point [px], pixel-centre convention ((W-1)/2 for a centred one).
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self):
        if self.width <= 0 or self.height <= 0:
            raise RobotModelError(f"image size must be positive, got {self.width}x{self.height}")
        if not (self.fx > 0 and self.fy > 0):
            raise RobotModelError(f"focal lengths must be > 0 [px], got fx={self.fx}, fy={self.fy}")

    @property
    def K(self) -> np.ndarray:
        """The 3x3 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def backproject(self, depth_m: np.ndarray) -> np.ndarray:
        """Camera-frame points (H, W, 3) [m], float32, of a planar depth image (H, W) [m] (NaN stays NaN)."""
        h, w = depth_m.shape
        u = (np.arange(w, dtype=np.float32) - self.cx) / self.fx
        v = (np.arange(h, dtype=np.float32) - self.cy) / self.fy
        z = depth_m.astype(np.float32)
        return np.stack([z * u[None, :], z * v[:, None], z], axis=-1)

    def unproject(self, pixels: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
        """Camera-frame points (N, 3) [m] at pixels (N, 2) (x right, y down) with planar depth (N,) [m]:
        the inverse of `project`."""
        px = np.asarray(pixels, dtype=float).reshape(-1, 2)
        z = np.asarray(depth_m, dtype=float).reshape(-1)
        return np.stack([(px[:, 0] - self.cx) / self.fx * z, (px[:, 1] - self.cy) / self.fy * z, z], axis=1)

    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """Pixels (N, 2) of points (N, 3) [m] given in the OpenCV camera frame (z > 0)."""
        P = np.asarray(points_cam, dtype=float).reshape(-1, 3)
        return np.stack([self.fx * P[:, 0] / P[:, 2] + self.cx, self.fy * P[:, 1] / P[:, 2] + self.cy], axis=1)


def _camera_id(model, camera) -> int:
    import mujoco

    if isinstance(camera, str):
        cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if cam_id < 0:
            names = [model.camera(i).name for i in range(model.ncam)]
            raise RobotModelError(f"no camera named {camera!r}; the model has {names}")
        return cam_id
    if not 0 <= int(camera) < model.ncam:
        raise RobotModelError(f"camera id {camera} out of range [0, {model.ncam})")
    return int(camera)


def intrinsics_from_mujoco(model, camera: str | int, width: int, height: int) -> PinholeIntrinsics:
    """Intrinsics of a perspective MuJoCo camera rendered at width x height [px].

    fovy is vertical: fy = fx = H / (2 tan(fovy/2)); the principal point is the image centre.
    """
    cam_id = _camera_id(model, camera)
    if model.cam_projection[cam_id] != 0:
        raise RobotModelError(f"camera {camera!r} is orthographic; only perspective cameras have pinhole intrinsics")
    f = height / (2.0 * np.tan(np.deg2rad(model.cam_fovy[cam_id]) / 2.0))
    return PinholeIntrinsics(width, height, f, f, (width - 1) / 2.0, (height - 1) / 2.0)


def T_world_cam_from_mujoco(data, camera: str | int) -> np.ndarray:
    """Pose T_world_cam (4x4) of a MuJoCo camera, camera frame in the OpenCV convention."""
    cam_id = _camera_id(data.model, camera)
    return make_transform(data.cam_xmat[cam_id].reshape(3, 3) @ R_MJCAM_CV, data.cam_xpos[cam_id])
