"""Consumer RGB-D sensor and SLAM pose noise: a frozen parameter set and the functions that apply it.

Depth follows the axial noise model of a Kinect-class structured-light camera
(Nguyen, Izadi, Lovell, "Modeling Kinect Sensor Noise for Improved 3D
Reconstruction and Tracking", 3DIMPVT 2012), with the data loss such sensors
show: no reading at grazing angles, at depth discontinuities, at random pixels
and outside the working range. Poses carry SLAM-like error: per-frame jitter
plus a random-walk drift in the four directions visual-inertial SLAM cannot
observe (x, y, z, yaw). Depth images are planar z [m], NaN = no reading; the
camera frame is OpenCV's (x right, y down, z forward). Parameters and defaults
are documented in docs/scan_format.md.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from artisg.errors import InputError
from artisg.validation import check_number
from robots.camera import PinholeIntrinsics

NOISE_PRESETS = ("default", "none")


@dataclass(frozen=True)
class SensorNoise:
    """Noise of a head-mounted RGB-D camera and of the SLAM that poses it. All values >= 0.

    Depth (per pixel, true planar depth z [m], incidence angle theta [rad] between the
    surface normal and the viewing ray):
        sigma(z, theta) = depth_sigma_base_m + depth_sigma_quad_m_per_m2 * (z - depth_sigma_z0_m)^2
                          + depth_sigma_angle_m / sqrt(z) * theta^2 / (pi/2 - theta)^2   [m]

    Attributes:
        depth_sigma_base_m: constant term of the axial depth noise [m] (Kinect v1: 0.0012).
        depth_sigma_quad_m_per_m2: quadratic growth with range [m/m^2] (Kinect v1: 0.0019).
        depth_sigma_z0_m: range at which the quadratic term vanishes [m] (Kinect v1: 0.4).
        depth_sigma_angle_m: coefficient of the incidence-angle term [m^1.5] (Kinect v1: 0.0001).
        grazing_max_deg: no reading where theta exceeds this [deg].
        edge_jump_m, edge_jump_rel: a depth discontinuity is a jump within the
            (2 * edge_band_px + 1)^2 window larger than max(edge_jump_m, edge_jump_rel * z) [m].
        edge_band_px: half width of the band lost on each side of a discontinuity [px] (0: keep edges).
        dropout_prob: probability that any other pixel gives no reading.
        min_range_m, max_range_m: working range on true depth [m]; no reading outside it.
        color_sigma: Gaussian noise of each 8-bit colour channel [digital numbers, 0..255 scale].
        pose_trans_sigma_m: per-frame position jitter of the reported pose, per world axis [m].
        pose_rot_sigma_deg: per-frame orientation jitter, per camera axis [deg].
        drift_trans_m_per_sqrt_m: position random walk per world axis [m per sqrt(m walked)].
        drift_yaw_deg_per_sqrt_m: heading (about world z) random walk [deg per sqrt(m walked)].
    """

    depth_sigma_base_m: float = 0.0012
    depth_sigma_quad_m_per_m2: float = 0.0019
    depth_sigma_z0_m: float = 0.4
    depth_sigma_angle_m: float = 0.0001
    grazing_max_deg: float = 78.0
    edge_jump_m: float = 0.03
    edge_jump_rel: float = 0.02
    edge_band_px: int = 1
    dropout_prob: float = 0.003
    min_range_m: float = 0.2
    max_range_m: float = 6.0
    color_sigma: float = 2.0
    pose_trans_sigma_m: float = 0.0015
    pose_rot_sigma_deg: float = 0.12
    drift_trans_m_per_sqrt_m: float = 0.002
    drift_yaw_deg_per_sqrt_m: float = 0.03

    def __post_init__(self):
        for f in fields(self):
            check_number("SensorNoise", f.name, getattr(self, f.name), finite=False)
        if not isinstance(self.edge_band_px, int):
            raise InputError(f"SensorNoise.edge_band_px must be an integer [px], got {self.edge_band_px!r}")
        if not self.grazing_max_deg <= 90.0:
            raise InputError(f"SensorNoise.grazing_max_deg must be in [0, 90] deg, got {self.grazing_max_deg}")
        if not self.dropout_prob <= 1.0:
            raise InputError(f"SensorNoise.dropout_prob must be in [0, 1], got {self.dropout_prob}")
        if not self.max_range_m > self.min_range_m:
            raise InputError(f"SensorNoise.max_range_m ({self.max_range_m}) must exceed min_range_m "
                             f"({self.min_range_m})")

    @classmethod
    def default(cls) -> "SensorNoise":
        """A consumer structured-light / ToF camera with a good visual-inertial SLAM (the documented defaults)."""
        return cls()

    @classmethod
    def none(cls) -> "SensorNoise":
        """An ideal sensor and exact poses, for ablations: no noise, no lost pixels, unlimited range."""
        return cls(depth_sigma_base_m=0.0, depth_sigma_quad_m_per_m2=0.0, depth_sigma_angle_m=0.0,
                   grazing_max_deg=90.0, edge_band_px=0, dropout_prob=0.0, min_range_m=0.0,
                   max_range_m=math.inf, color_sigma=0.0, pose_trans_sigma_m=0.0, pose_rot_sigma_deg=0.0,
                   drift_trans_m_per_sqrt_m=0.0, drift_yaw_deg_per_sqrt_m=0.0)

    @classmethod
    def preset(cls, name: str) -> "SensorNoise":
        """The preset called `name`: one of NOISE_PRESETS."""
        if name == "default":
            return cls.default()
        if name == "none":
            return cls.none()
        raise InputError(f"unknown noise preset {name!r}; allowed: {', '.join(NOISE_PRESETS)}")

    @property
    def is_none(self) -> bool:
        return self == SensorNoise.none()

    def as_dict(self) -> dict:
        """Parameters by name (JSON-ready; an infinite range is written as None)."""
        return {k: (None if isinstance(v, float) and math.isinf(v) else v) for k, v in asdict(self).items()}


def depth_sigma_m(noise: SensorNoise, z_m: np.ndarray, incidence_rad: np.ndarray | float = 0.0) -> np.ndarray:
    """Axial depth noise std [m] at true depth `z_m` [m] and incidence angle `incidence_rad` [rad] (same shape)."""
    z = np.asarray(z_m, dtype=np.float32)
    theta = np.clip(np.asarray(incidence_rad, dtype=np.float32), 0.0, math.pi / 2 - 1e-3)
    sigma = noise.depth_sigma_base_m + noise.depth_sigma_quad_m_per_m2 * (z - noise.depth_sigma_z0_m) ** 2
    if noise.depth_sigma_angle_m > 0:
        sigma = sigma + noise.depth_sigma_angle_m / np.sqrt(np.maximum(z, 1e-6)) * (theta / (math.pi / 2 - theta)) ** 2
    return sigma.astype(np.float32, copy=False)



def incidence_angle_rad(depth_m: np.ndarray, intrinsics: PinholeIntrinsics) -> np.ndarray:
    """Angle [rad] between the surface normal and the viewing ray per pixel, (H, W) float32, from the depth itself.

    Normals come from central differences of the depth image: for P = z (x~, y~, 1) with
    x~ = (u - cx) / fx, y~ = (v - cy) / fy and g = (fx z_u / z, fy z_v / z), the normal is
    parallel to (-g_u, -g_v, 1 + g_u x~ + g_v y~) and cos(theta) = 1 / (|n| |(x~, y~, 1)|).
    Border pixels and pixels next to missing depth are NaN. Across depth discontinuities the
    angle is meaningless (those pixels are dropped as edges anyway).
    """
    z = np.asarray(depth_m, dtype=np.float32)
    h, w = z.shape
    xt = ((np.arange(w, dtype=np.float32) - intrinsics.cx) / intrinsics.fx)[None, :]
    yt = ((np.arange(h, dtype=np.float32) - intrinsics.cy) / intrinsics.fy)[:, None]
    gu = np.full_like(z, np.nan)
    gv = np.full_like(z, np.nan)
    gu[:, 1:-1] = (z[:, 2:] - z[:, :-2]) * (0.5 * intrinsics.fx)
    gv[1:-1] = (z[2:] - z[:-2]) * (0.5 * intrinsics.fy)
    gu /= z
    gv /= z
    nz = 1.0 + gu * xt + gv * yt
    cos = 1.0 / np.sqrt((gu * gu + gv * gv + nz * nz) * (xt * xt + yt * yt + 1.0))
    return np.arccos(np.minimum(cos, 1.0))


def depth_edges(depth_m: np.ndarray, noise: SensorNoise) -> np.ndarray:
    """Pixels within `edge_band_px` of a depth discontinuity, (H, W) bool (all False if edge_band_px is 0)."""
    if noise.edge_band_px == 0:
        return np.zeros(depth_m.shape, bool)
    z = np.nan_to_num(depth_m.astype(np.float32), nan=0.0)
    kernel = np.ones((2 * noise.edge_band_px + 1,) * 2, np.uint8)
    jump = cv2.dilate(z, kernel) - cv2.erode(z, kernel)
    return jump > np.maximum(noise.edge_jump_m, noise.edge_jump_rel * z)


def apply_depth_noise(depth_m: np.ndarray, intrinsics: PinholeIntrinsics, noise: SensorNoise,
                      rng: np.random.Generator) -> np.ndarray:
    """A sensor reading (H, W) float32 [m], NaN = no reading, of the true planar depth `depth_m` (H, W) [m].

    Pixels with non-finite or non-positive true depth give no reading.
    """
    z = np.asarray(depth_m, dtype=np.float32)
    valid = np.isfinite(z) & (z > 0) & (z >= noise.min_range_m) & (z <= noise.max_range_m)
    out = np.where(valid, z, np.nan).astype(np.float32)
    need_angle = noise.depth_sigma_angle_m > 0 or noise.grazing_max_deg < 90.0
    theta = incidence_angle_rad(out, intrinsics) if need_angle else np.zeros_like(out)
    if noise.grazing_max_deg < 90.0:
        valid &= ~(np.nan_to_num(theta, nan=0.0) > math.radians(noise.grazing_max_deg))
    valid &= ~depth_edges(out, noise)
    if noise.dropout_prob > 0:
        valid &= rng.random(z.shape, dtype=np.float32) >= noise.dropout_prob
    sigma = depth_sigma_m(noise, np.nan_to_num(out, nan=1.0), np.nan_to_num(theta, nan=0.0))
    if np.any(sigma > 0):
        out += sigma * rng.standard_normal(z.shape, dtype=np.float32)
    out[~valid] = np.nan
    return out


def apply_color_noise(rgb: np.ndarray, noise: SensorNoise, rng: np.random.Generator) -> np.ndarray:
    """`rgb` (H, W, 3) uint8 with Gaussian noise of std `color_sigma` per channel, rounded and clipped."""
    if noise.color_sigma == 0:
        return np.array(rgb, dtype=np.uint8, copy=True)
    noisy = rgb.astype(np.float32) + noise.color_sigma * rng.standard_normal(rgb.shape, dtype=np.float32)
    return np.clip(np.rint(noisy), 0, 255).astype(np.uint8)


def slam_poses(T_world_cam_true: np.ndarray, noise: SensorNoise, rng: np.random.Generator) -> np.ndarray:
    """What SLAM reports for the true camera poses (N, 4, 4): drift (a random walk in x, y, z and yaw,
    indexed by distance walked, zero at the first frame) plus independent per-frame jitter.

    Reported R = Rz(yaw drift) R_true Exp(jitter in the camera frame); reported p = p_true + drift + jitter.
    Returns (N, 4, 4).
    """
    T = np.asarray(T_world_cam_true, dtype=float)
    n = len(T)
    walked = np.concatenate([[0.0], np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1)])  # [m] per step
    steps = np.sqrt(walked)[:, None] * rng.standard_normal((n, 4))
    drift = np.cumsum(steps, axis=0)  # zero walked before frame 0, so frame 0 has no drift
    drift_p = noise.drift_trans_m_per_sqrt_m * drift[:, :3]
    drift_yaw = math.radians(noise.drift_yaw_deg_per_sqrt_m) * drift[:, 3]
    jitter_p = noise.pose_trans_sigma_m * rng.standard_normal((n, 3))
    jitter_r = math.radians(noise.pose_rot_sigma_deg) * rng.standard_normal((n, 3))
    out = np.repeat(np.eye(4)[None], n, axis=0)
    R_drift = Rotation.from_rotvec(np.column_stack([np.zeros((n, 2)), drift_yaw])).as_matrix()
    R_jitter = Rotation.from_rotvec(jitter_r).as_matrix()
    out[:, :3, :3] = R_drift @ T[:, :3, :3] @ R_jitter
    out[:, :3, 3] = T[:, :3, 3] + drift_p + jitter_p
    return out
