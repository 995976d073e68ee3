"""Articulation and demonstrated trajectory: the kinematic attributes of a functional element."""

from __future__ import annotations

import numbers
import reprlib
from dataclasses import dataclass
from typing import Literal

import numpy as np

from artisg.errors import GraphError

JointType = Literal["prismatic", "revolute"]
JOINT_TYPES: tuple[str, ...] = ("prismatic", "revolute")

# A direction shorter than this cannot be normalised meaningfully.
MIN_DIRECTION_NORM = 1e-9
# Tolerance on |q| - 1 for stored unit quaternions.
QUAT_NORM_TOL = 1e-3
# Array dtype kinds that hold real numbers: signed and unsigned integers, floats (not bool, complex, dates, text).
REAL_KINDS = "iuf"


def real_array(name: str, value, dtype) -> np.ndarray:
    """`value` as an array of `dtype`; GraphError unless it holds real numbers (integers or floats).

    Bool, complex, date, text and object arrays are refused rather than converted (a string "1.5" or
    a complex value is not a coordinate); values too large for `dtype` become inf, for callers to refuse.
    """
    try:
        a = np.asarray(value)
    except (ValueError, TypeError) as exc:  # ragged nesting
        raise GraphError(f"{name} must be an array of real numbers ({' '.join(str(exc).split())})") from None
    if a.dtype.kind not in REAL_KINDS:
        raise GraphError(f"{name} must hold real numbers, got dtype {a.dtype} (allowed: integer or floating point)")
    with np.errstate(over="ignore"):
        return a.astype(dtype, copy=False)


def real_number(name: str, value) -> float:
    """`value` as a float; GraphError unless it is a real number (not bool, not a string)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise GraphError(f"{name} must be a real number, got {reprlib.repr(value)}")
    try:
        return float(value)
    except OverflowError:
        return float("inf") if value > 0 else float("-inf")


def _finite_vector(name: str, value, length: int) -> np.ndarray:
    v = real_array(name, value, float)
    if v.shape != (length,):
        raise GraphError(f"{name} must have shape ({length},), got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise GraphError(f"{name} must be finite, got {v.tolist()}")
    return v


@dataclass(frozen=True)
class Articulation:
    """How a functional element moves: the paper's articulation type and axis A = {p_c, p_d}.

    Attributes:
        type: "prismatic" or "revolute".
        axis_point: p_c, a point on the axis in the world frame [m], shape (3,).
            For prismatic joints the centroid of the demonstrated path.
        axis_direction: p_d, unit axis direction in the world frame, shape (3,).
            Normalised on construction; for a revolute joint the opening motion is
            a positive rotation about it, for a prismatic one a translation along it.
        range: opened range along the axis, [m] (prismatic) or [rad] (revolute), >= 0.
        residual: RMS fit residual of the estimate [m] (0 when not estimated).
    """

    type: JointType
    axis_point: np.ndarray
    axis_direction: np.ndarray
    range: float = 0.0
    residual: float = 0.0

    def __post_init__(self):
        if not isinstance(self.type, str) or self.type not in JOINT_TYPES:
            raise GraphError(f"articulation type {reprlib.repr(self.type)} is not one of {', '.join(JOINT_TYPES)}")
        p = _finite_vector("axis point", self.axis_point, 3)
        d = _finite_vector("axis direction", self.axis_direction, 3)
        with np.errstate(over="ignore"):
            n = float(np.linalg.norm(d))
        if not np.isfinite(n):  # the norm of [1e300, 1e300, 0] overflows: normalise the scaled vector
            d = d / np.max(np.abs(d))
            n = float(np.linalg.norm(d))
        if n < MIN_DIRECTION_NORM:
            raise GraphError(f"axis direction has zero length ({d.tolist()})")
        for name in ("range", "residual"):
            v = real_number(f"articulation {name}", getattr(self, name))
            if not np.isfinite(v) or v < 0:
                raise GraphError(f"articulation {name} must be finite and >= 0, got {v}")
            object.__setattr__(self, name, v)
        object.__setattr__(self, "axis_point", p)
        object.__setattr__(self, "axis_direction", d / n)


@dataclass(frozen=True)
class Trajectory:
    """A demonstrated 6-DoF tip trajectory in the world frame.

    Attributes:
        t: timestamps [s], shape (N,), strictly increasing.
        poses: tip poses T_world_tip, shape (N, 7) as [x, y, z, qx, qy, qz, qw]
            (metres; unit quaternion, scalar last: the ArtiSG order, see artisg.transforms).
        quality: per-pose tracking quality in [0, 1], shape (N,); 1 = confident measurement,
            0 = predicted only (e.g. the sphere was occluded).
    """

    t: np.ndarray
    poses: np.ndarray
    quality: np.ndarray

    def __post_init__(self):
        t = real_array("trajectory timestamps", self.t, float)
        poses = real_array("trajectory poses", self.poses, float)
        quality = real_array("trajectory quality", self.quality, float)
        if t.ndim != 1 or len(t) < 2:
            raise GraphError(f"trajectory needs at least 2 timestamps in a 1-D array, got shape {t.shape}")
        n = len(t)
        if poses.shape != (n, 7):
            raise GraphError(f"trajectory poses must have shape ({n}, 7), got {poses.shape}")
        if quality.shape != (n,):
            raise GraphError(f"trajectory quality must have shape ({n},), got {quality.shape}")
        for name, arr in (("timestamps", t), ("poses", poses), ("quality", quality)):
            if not np.all(np.isfinite(arr)):
                raise GraphError(f"trajectory {name} contain NaN or inf")
        if np.any(np.diff(t) <= 0):
            raise GraphError("trajectory timestamps must be strictly increasing")
        with np.errstate(over="ignore"):  # a huge component gives an infinite norm, refused below
            qn = np.linalg.norm(poses[:, 3:], axis=1)
        if np.any(np.abs(qn - 1.0) > QUAT_NORM_TOL):
            worst = int(np.argmax(np.abs(qn - 1.0)))
            raise GraphError(f"trajectory quaternion {worst} is not unit (norm {qn[worst]:.6f})")
        if np.any((quality < 0) | (quality > 1)):
            raise GraphError("trajectory quality must lie in [0, 1]")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "poses", poses)
        object.__setattr__(self, "quality", quality)

    @property
    def positions(self) -> np.ndarray:
        """Tip positions in the world frame [m], shape (N, 3)."""
        return self.poses[:, :3]

    @property
    def duration(self) -> float:
        """Duration of the demonstration [s]."""
        return float(self.t[-1] - self.t[0])

    def __len__(self) -> int:
        return len(self.t)
