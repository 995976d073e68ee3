"""An independent check of the IK solution with Pinocchio: TCP error along the path and joint-limit margin.

MuJoCo (mink's model) and Pinocchio are built from the same URDF but are separate code, so
agreement here is a real check of the kinematics mink used. Pinocchio's model is in the
robot's base frame: world-frame targets are mapped with T_base_world = inv(T_world_base).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from executor.errors import IKFailed, LimitViolation
from executor.ik import POS_TOL_M, ROT_TOL_RAD, rotation_angle
from robots.limits import FRANKA_LIMITS
from robots.panda import PandaPinocchio

# Joints must stay this far inside the Franka position limits along the IK path [rad].
LIMIT_MARGIN_RAD = 0.02


@dataclass(frozen=True)
class PinocchioCheck:
    """TCP error and limit margin of joint configurations against their target poses.

    Attributes:
        pos_err_m: TCP position error per pose [m], shape (M,).
        rot_err_rad: TCP orientation error per pose [rad], shape (M,).
        limit_margin_rad: per pose, the smallest distance of a joint to its limit [rad], shape (M,).
        max_pos_err_m, max_rot_err_rad, min_limit_margin_rad: their worst values.
    """

    pos_err_m: np.ndarray
    rot_err_rad: np.ndarray
    limit_margin_rad: np.ndarray

    @property
    def max_pos_err_m(self) -> float:
        return float(self.pos_err_m.max())

    @property
    def max_rot_err_rad(self) -> float:
        return float(self.rot_err_rad.max())

    @property
    def min_limit_margin_rad(self) -> float:
        return float(self.limit_margin_rad.min())

    def raise_if_beyond(self, stage: str = "path", pos_tol_m: float = POS_TOL_M, rot_tol_rad: float = ROT_TOL_RAD,
                        margin_rad: float = LIMIT_MARGIN_RAD, q: np.ndarray | None = None) -> None:
        """IKFailed if a pose is beyond the tolerances; LimitViolation if a joint is within ``margin_rad`` of a limit."""
        bad = (self.pos_err_m > pos_tol_m) | (self.rot_err_rad > rot_tol_rad)
        if np.any(bad):
            k = int(np.flatnonzero(bad)[0])
            raise IKFailed(stage, k, float(self.pos_err_m[k]), float(self.rot_err_rad[k]), pos_tol_m, rot_tol_rad)
        if self.min_limit_margin_rad < margin_rad:
            k = int(np.argmin(self.limit_margin_rad))
            j, value, limit = 0, float("nan"), float("nan")
            if q is not None:
                qk = np.asarray(q)[k]
                gap = np.minimum(qk - FRANKA_LIMITS.q_min, FRANKA_LIMITS.q_max - qk)
                j = int(np.argmin(gap))
                near_max = qk[j] - FRANKA_LIMITS.q_min[j] > FRANKA_LIMITS.q_max[j] - qk[j]
                value = float(qk[j])
                limit = float(FRANKA_LIMITS.q_max[j] - margin_rad if near_max else FRANKA_LIMITS.q_min[j] + margin_rad)
            raise LimitViolation("position", j, k, value, limit, stage=stage)


def check_ik_solution(pin_model: PandaPinocchio, q: np.ndarray, T_world_tcp: np.ndarray,
                      T_world_base: np.ndarray) -> PinocchioCheck:
    """Compare Pinocchio's TCP at each configuration (M, 7) with the target poses T_world_tcp (M, 4, 4)."""
    T_base_world = np.linalg.inv(T_world_base)
    q = np.atleast_2d(q)
    M = len(q)
    pe, re = np.empty(M), np.empty(M)
    for k in range(M):
        T = pin_model.tcp_pose(q[k])
        target = T_base_world @ T_world_tcp[k]
        pe[k] = float(np.linalg.norm(T[:3, 3] - target[:3, 3]))
        re[k] = rotation_angle(T[:3, :3].T @ target[:3, :3])
    margin = np.min(np.minimum(q - FRANKA_LIMITS.q_min, FRANKA_LIMITS.q_max - q), axis=1)
    return PinocchioCheck(pe, re, margin)
