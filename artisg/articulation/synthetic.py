"""Seeded synthetic demonstration tracks with a known joint, for tests and benchmarks (the estimator never reads it)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from artisg.articulation.rigid_revolute_fit import axis_rotations
from artisg.memory.articulation import Articulation


@dataclass(frozen=True)
class SyntheticTrack:
    """A tip track and the joint that made it.

    Attributes:
        positions: shape (N, 3) [m], noise, outliers and drift included.
        quaternions: shape (N, 4) xyzw, or None for a position-only track.
        truth: the true joint (axis point on the axis in the plane of the motion; direction
            signed as ArticulationEstimate.axis_direction is; range [m] or [rad]).
        outliers: shape (N,) bool, the poses replaced by outliers.
    """

    positions: np.ndarray
    quaternions: np.ndarray | None
    truth: Articulation
    outliers: np.ndarray


def random_unit(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random unit vector (3,)."""
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def _profile(n: int, dwell: float) -> np.ndarray:
    """Opening fraction in [0, 1] of n poses: still for a share ``dwell`` at each end, smooth in between."""
    t = np.linspace(0.0, 1.0, n)
    s = np.clip((t - dwell) / max(1.0 - 2.0 * dwell, 1e-9), 0.0, 1.0)
    return 0.5 * (1.0 - np.cos(np.pi * s))


def _corrupt(rng, positions, noise, outlier_fraction, outlier_scale, drift):
    n = len(positions)
    p = positions + rng.normal(scale=noise, size=positions.shape)
    p += np.linspace(0.0, 1.0, n)[:, None] * drift * random_unit(rng)[None]
    outliers = np.zeros(n, dtype=bool)
    k = int(round(outlier_fraction * n))
    if k:
        idx = rng.choice(np.arange(1, n), size=k, replace=False)  # keep the first pose: the range starts there
        outliers[idx] = True
        offsets = rng.normal(size=(k, 3))
        offsets *= (outlier_scale * rng.uniform(0.5, 1.0, size=k) / np.linalg.norm(offsets, axis=1))[:, None]
        p[idx] += offsets
    return p, outliers


def revolute_track(rng: np.random.Generator, *, radius: float, angle: float, axis: np.ndarray, n: int = 300,
                   noise: float = 0.001, outlier_fraction: float = 0.0, outlier_scale: float = 0.05,
                   drift: float = 0.0, dwell: float = 0.1, with_quaternions: bool = False,
                   rotation_noise: float = 0.0, slip: float = 0.0, slip_at: float = 0.15) -> SyntheticTrack:
    """A tip turning by ``angle`` [rad] on a circle of ``radius`` [m] about a unit ``axis`` (3,) through a random point.

    Noise is Gaussian per axis [m]; ``outlier_fraction`` of the poses jump 0.5-1 x
    ``outlier_scale`` [m] away; ``drift`` [m] is a linear drift over the track in a random
    direction; ``slip`` [m] is a step of the tip along the axis (the gripper sliding along
    the handle) at the share ``slip_at`` of the opening. With quaternions the tip's
    orientation turns with the door, noise ``rotation_noise`` [rad] per axis.
    """
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    centre = rng.uniform(-0.5, 0.5, size=3)
    start = np.cross(axis, random_unit(rng))
    start *= radius / np.linalg.norm(start)
    frac = _profile(n, dwell)
    theta = angle * frac
    R = axis_rotations(axis, theta)
    clean = centre + np.einsum("nij,j->ni", R, start)
    clean += slip * (frac > slip_at)[:, None] * axis[None]
    positions, outliers = _corrupt(rng, clean, noise, outlier_fraction, outlier_scale, drift)
    quats = None
    if with_quaternions:
        from scipy.spatial.transform import Rotation

        R0 = Rotation.from_rotvec(rng.uniform(-np.pi, np.pi, size=3))
        rots = Rotation.from_matrix(R) * R0
        if rotation_noise > 0:
            rots = Rotation.from_rotvec(rng.normal(scale=rotation_noise, size=(n, 3))) * rots
        quats = rots.as_quat()
    truth = Articulation("revolute", centre, axis, range=angle)
    return SyntheticTrack(positions, quats, truth, outliers)


def prismatic_track(rng: np.random.Generator, *, length: float, direction: np.ndarray, n: int = 300,
                    noise: float = 0.001, outlier_fraction: float = 0.0, outlier_scale: float = 0.05,
                    drift: float = 0.0, dwell: float = 0.1, with_quaternions: bool = False,
                    rotation_noise: float = 0.0) -> SyntheticTrack:
    """A tip sliding ``length`` [m] along a unit ``direction`` (3,) from a random point; corruption as revolute_track.

    The truth's axis point is the midpoint of the clean slide (the estimator reports the
    inliers' centroid, which lies on the same line).
    """
    direction = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    start = rng.uniform(-0.5, 0.5, size=3)
    clean = start + np.outer(length * _profile(n, dwell), direction)
    positions, outliers = _corrupt(rng, clean, noise, outlier_fraction, outlier_scale, drift)
    quats = None
    if with_quaternions:
        from scipy.spatial.transform import Rotation

        R0 = Rotation.from_rotvec(rng.uniform(-np.pi, np.pi, size=3))
        quats = (Rotation.from_rotvec(rng.normal(scale=max(rotation_noise, 0.0), size=(n, 3))) * R0).as_quat()
    truth = Articulation("prismatic", start + 0.5 * length * direction, direction, range=length)
    return SyntheticTrack(positions, quats, truth, outliers)


def axis_angle_error(direction: np.ndarray, truth: np.ndarray) -> float:
    """Angle between two unit directions (3,), sign-free [rad]."""
    return float(np.arccos(np.clip(abs(float(np.dot(direction, truth))), 0.0, 1.0)))


def axis_line_distance(point: np.ndarray, truth_point: np.ndarray, truth_direction: np.ndarray) -> float:
    """Distance [m] of an estimated axis point (3,) from the true axis line (point (3,), unit direction (3,))."""
    d = np.asarray(point) - np.asarray(truth_point)
    return float(np.linalg.norm(d - (d @ truth_direction) * truth_direction))
