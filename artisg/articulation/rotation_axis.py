"""The rotation axis seen by a 6-DoF track's orientations."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from artisg.articulation.circle import cross
from artisg.articulation.robust import rayleigh_sigma

# Rotations smaller than this [rad] say nothing about the axis direction.
MIN_ROTATION_ANGLE = 1e-3
# Floor of the rotation residual scale [rad].
MIN_ROTATION_SIGMA = 1e-4


@dataclass(frozen=True)
class RotationAxis:
    """The axis about which a track's orientations turn.

    Attributes:
        direction: unit axis in the world frame (3,), sign not fixed.
        mean: the chordal mean orientation R_mean as a quaternion (4,) xyzw.
        rotvecs: rotation vectors of R_i R_mean^T, shape (N, 3) [rad]; for a body turning
            about a fixed world axis they are all parallel to it.
        sigma: robust scale of their components across the axis [rad].
    """

    direction: np.ndarray
    mean: np.ndarray
    rotvecs: np.ndarray
    sigma: float

    def residuals(self, axis: np.ndarray) -> np.ndarray:
        """Length of each rotation vector's component across a unit axis (3,), shape (N,) [rad]."""
        return np.linalg.norm(cross(self.rotvecs, axis), axis=1)


def relative_rotvecs(quaternions: np.ndarray, mean: np.ndarray) -> np.ndarray:
    """Rotation vectors of R_i R_mean^T for quaternions (N, 4) and mean (4,), xyzw; shape (N, 3) [rad]."""
    from scipy.spatial.transform import Rotation

    return (Rotation.from_quat(quaternions) * Rotation.from_quat(mean).inv()).as_rotvec()


def rotation_axis(quaternions: np.ndarray, inlier_sigmas: float) -> RotationAxis | None:
    """Axis of the relative rotations of unit quaternions (N, 4) xyzw; None if they do not turn.

    A body turning about a world axis a has R_i = R(a, theta_i) R_0, so R_i R_mean^T (the
    chordal mean lies on the same one-parameter family) is a rotation about a: the axis is
    the first singular vector of those rotation vectors (larger rotations, more reliable
    directions, weigh more), refitted on the poses within inlier_sigmas of it.
    """
    from scipy.spatial.transform import Rotation

    mean = Rotation.from_quat(quaternions).mean().as_quat()
    rotvecs = relative_rotvecs(quaternions, mean)
    turning = np.linalg.norm(rotvecs, axis=1) > MIN_ROTATION_ANGLE
    if turning.sum() < 2:
        return None
    use = turning
    for _ in range(2):
        _, _, vt = np.linalg.svd(rotvecs[use], full_matrices=False)
        axis = vt[0]
        perp = np.linalg.norm(cross(rotvecs, axis), axis=1)
        sigma = max(rayleigh_sigma(float(np.median(perp[turning]))), MIN_ROTATION_SIGMA)
        keep = turning & (perp < inlier_sigmas * sigma)
        if keep.sum() < 2:
            break
        use = keep
    return RotationAxis(axis, mean, rotvecs, sigma)
