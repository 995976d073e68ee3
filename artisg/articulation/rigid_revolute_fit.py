"""The revolute model of a 6-DoF track: the tip is a rigid point turning with its orientation about one axis."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from artisg.articulation.circle import Circle, plane_basis
from artisg.articulation.revolute_fit import DegenerateFitError
from artisg.articulation.rotation_axis import relative_rotvecs, rotation_axis
from artisg.articulation.velocity_axis import CAUCHY_C, velocity_axis

# Parameters: axis direction 2, axis point across the axis 2, the tip's reference position 3,
# the mean orientation 3. (The angle of each pose is one latent per pose, like the
# position along the line of the prismatic model.)
RIGID_REVOLUTE_PARAMETERS = 10
# Median of the length of a 3-D isotropic Gaussian residual, in units of its per-axis sigma.
CHI3_MEDIAN = 1.5382
# Reweighting passes of the linear rigid-motion solve.
N_IRLS = 5


def axis_rotations(axis: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Rotation matrices R(axis, angle) (Rodrigues), shape (N, 3, 3); axis (3,) unit, angles (N,) [rad]."""
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    s, c = np.sin(angles)[:, None, None], np.cos(angles)[:, None, None]
    return np.eye(3)[None] + s * K[None] + (1.0 - c) * (K @ K)[None]


@dataclass(frozen=True)
class RigidRevoluteFit:
    """A revolute joint fitted to positions and orientations together.

    The tip at pose i is p_i = c + R(a, theta_i) (q - c), theta_i being the angle of the
    orientation R_i R_mean^T about a.

    Attributes:
        circle: centre (the axis point in the plane of q) [m], unit axis a (sign not yet
            fixed), radius |q - c| across the axis [m].
        reference: q, the tip position at the mean orientation, shape (3,) [m].
        mean_rotation: R_mean as a quaternion (4,) xyzw.
        sigma: robust per-axis scale of the position residuals [m].
        rotation_sigma: robust scale of the rotation vectors' components across a [rad].
    """

    circle: Circle
    reference: np.ndarray
    mean_rotation: np.ndarray
    sigma: float
    rotation_sigma: float

    def angles(self, quaternions: np.ndarray) -> np.ndarray:
        """theta_i of orientations (N, 4) xyzw, shape (N,) [rad]."""
        return relative_rotvecs(quaternions, self.mean_rotation) @ self.circle.normal

    def predict(self, quaternions: np.ndarray) -> np.ndarray:
        """Tip positions (N, 3) [m] predicted from orientations (N, 4) xyzw."""
        R = axis_rotations(self.circle.normal, self.angles(quaternions))
        c = self.circle.centre
        return c + np.einsum("nij,j->ni", R, self.reference - c)

    def position_residuals(self, points: np.ndarray, quaternions: np.ndarray) -> np.ndarray:
        """|p_i - predicted p_i| of poses (positions (N, 3), orientations (N, 4) xyzw), shape (N,) [m]."""
        return np.linalg.norm(points - self.predict(quaternions), axis=1)

    def rotation_residuals(self, quaternions: np.ndarray) -> np.ndarray:
        """Component across the axis of each R_i R_mean^T's rotation vector, shape (N,) [rad]."""
        om = relative_rotvecs(quaternions, self.mean_rotation)
        return np.linalg.norm(om - np.outer(om @ self.circle.normal, self.circle.normal), axis=1)


def fit_rigid_revolute(points: np.ndarray, quaternions: np.ndarray, *, min_sigma: float,
                       inlier_sigmas: float) -> RigidRevoluteFit:
    """Fit a revolute joint to positions (N, 3) [m] and orientations (N, 4) xyzw of the same poses.

    The axis direction weighs the orientations' rotation vectors (which lie along it) with
    the positions' local chords (which lie across it), each by its inverse noise
    (velocity_axis with ``rotation``). Given the axis and each pose's angle about it, the
    axis point c (across the axis) and the reference q solve p_i = (I - R_i) c + R_i q,
    linear least squares, Cauchy-reweighted N_IRLS times.

    Raises:
        DegenerateFitError: the orientations do not turn.
    """
    rot = rotation_axis(quaternions, inlier_sigmas)
    if rot is None:
        raise DegenerateFitError(points, "the orientations do not turn")
    axis = velocity_axis(points, min_sigma=min_sigma, rotation=rot).direction
    if axis @ rot.direction < 0:
        axis = -axis
    theta = rot.rotvecs @ axis
    R = axis_rotations(axis, theta)
    e1, e2 = plane_basis(axis)
    I_R = np.eye(3)[None] - R
    A = np.concatenate([(I_R @ e1)[:, :, None], (I_R @ e2)[:, :, None], R], axis=2)  # (N, 3, 5)
    A2 = A.reshape(-1, 5)
    b = points.reshape(-1)
    w = np.ones(len(points))
    scale = min_sigma
    for _ in range(N_IRLS):
        sw = np.repeat(np.sqrt(w), 3)
        x, *_ = np.linalg.lstsq(A2 * sw[:, None], b * sw, rcond=None)
        res = np.linalg.norm((b - A2 @ x).reshape(-1, 3), axis=1)
        scale = max(float(np.median(res)) / CHI3_MEDIAN, min_sigma)
        w = 1.0 / (1.0 + (res / (CAUCHY_C * scale)) ** 2)
    c = x[0] * e1 + x[1] * e2
    q = x[2:5]
    centre = c + (q @ axis) * axis
    radius = float(np.linalg.norm(q - centre))
    rot_scale = max(float(np.median(rot.residuals(axis))) / np.sqrt(2.0 * np.log(2.0)), 1e-12)
    return RigidRevoluteFit(Circle(centre, axis, radius), q, rot.mean, scale, rot_scale)
