"""Rigid transforms and the project's one quaternion convention.

Quaternion order: everywhere in ArtiSG (graph memory, trajectories, track files)
a quaternion is stored **[qx, qy, qz, qw]** (scalar last, SciPy and Pinocchio
XYZQUAT order). MuJoCo uses [qw, qx, qy, qz]; convert at that border with
``quat_xyzw_from_wxyz`` / ``quat_wxyz_from_xyzw`` and nowhere else.

A 4x4 homogeneous matrix ``T_a_b`` maps coordinates in frame b to frame a:
``p_a = T_a_b @ p_b``.
"""

from __future__ import annotations

import numpy as np

QUAT_ORDER = "xyzw"


def quat_xyzw_from_wxyz(q_wxyz: np.ndarray) -> np.ndarray:
    """Reorder quaternion(s) from MuJoCo's [w, x, y, z] to ArtiSG's [x, y, z, w]. Shape (..., 4)."""
    q = np.asarray(q_wxyz, dtype=float)
    return np.concatenate([q[..., 1:4], q[..., 0:1]], axis=-1)


def quat_wxyz_from_xyzw(q_xyzw: np.ndarray) -> np.ndarray:
    """Reorder quaternion(s) from ArtiSG's [x, y, z, w] to MuJoCo's [w, x, y, z]. Shape (..., 4)."""
    q = np.asarray(q_xyzw, dtype=float)
    return np.concatenate([q[..., 3:4], q[..., 0:3]], axis=-1)


def make_transform(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Build a 4x4 transform from a rotation matrix (3, 3) and a translation (3,) [m]."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def invert_transform(T_a_b: np.ndarray) -> np.ndarray:
    """Return T_b_a for a rigid 4x4 transform T_a_b."""
    R = T_a_b[:3, :3]
    p = T_a_b[:3, 3]
    return make_transform(R.T, -R.T @ p)


def transform_points(T_a_b: np.ndarray, points_b: np.ndarray) -> np.ndarray:
    """Map points (N, 3) given in frame b into frame a."""
    P = np.asarray(points_b, dtype=float)
    return P @ T_a_b[:3, :3].T + T_a_b[:3, 3]
