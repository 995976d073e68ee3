"""Validation of a JointTrajectory against every Franka limit, before anything moves.

Checks, per sample and joint: position within [q_min, q_max]; velocity (the stored qd and
the finite difference of q); acceleration (stored qdd and the finite difference of qd);
jerk (finite difference of qdd); torque (Pinocchio RNEA + drive armature, gravity
included, no external load) and its rate (finite difference); consistency of q with qd (trapezoidal integration); the
start equal to the robot's current state; start and end at rest. The first breach raises
LimitViolation naming quantity, joint, sample, value and limit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from executor.errors import LimitViolation
from executor.joint_trajectory import JointTrajectory
from executor.timing import joint_torques
from robots.limits import FRANKA_LIMITS, FrankaLimits
from robots.panda import PandaPinocchio

# Finite differences of a sampled trajectory carry O(dt) discretization error: allow this much over a limit.
FINITE_DIFFERENCE_TOL = 0.02  # fraction of the limit
CONTINUITY_TOL_RAD = 1e-6  # start q vs the current q [rad]
REST_TOL_RADPS = 1e-6  # |qd| at the first and last sample [rad/s]
INTEGRATION_TOL_RAD = 1e-4  # |q[k+1] - q[k] - dt (qd[k] + qd[k+1]) / 2| [rad]
GRIPPER_RANGE_M = (0.0, 0.08)


@dataclass(frozen=True)
class ValidationReport:
    """The largest fraction of each limit the trajectory uses (1.0 = at the limit), and its length.

    Attributes:
        ratios: quantity -> max |value| / limit over samples and joints.
        n_samples: samples checked.
    """

    ratios: dict
    n_samples: int


def _check(quantity: str, values: np.ndarray, limit: np.ndarray, traj: JointTrajectory, tol: float = 0.0,
           offset: int = 0) -> float:
    ratio = np.abs(values) / limit
    k, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    if ratio[k, j] > 1.0 + tol:
        raise LimitViolation(quantity, j, k + offset, float(values[k, j]), float(limit[j] * (1.0 + tol)),
                             stage=traj.stage_at(min(k + offset, len(traj) - 1)))
    return float(ratio[k, j])


def validate_trajectory(traj: JointTrajectory, pin_model: PandaPinocchio, *, q_start: np.ndarray | None = None,
                        limits: FrankaLimits = FRANKA_LIMITS, fd_tol: float = FINITE_DIFFERENCE_TOL) -> ValidationReport:
    """Check ``traj`` against every limit (module docstring); raise LimitViolation on the first breach.

    Args:
        traj: the trajectory to check.
        pin_model: Pinocchio Panda for the torques.
        q_start: the robot's current joints [rad] (7,); the trajectory must start there.
        limits: the Franka limits.
        fd_tol: allowance of the finite-difference checks, as a fraction of the limit.
    """
    dt = traj.dt_s
    q, qd, qdd = traj.q, traj.qd, traj.qdd
    r = {}
    if q_start is not None:
        gap = q[0] - np.asarray(q_start, dtype=float)
        j = int(np.argmax(np.abs(gap)))
        if abs(gap[j]) > CONTINUITY_TOL_RAD:
            raise LimitViolation("continuity", j, 0, float(q[0, j]), float(q_start[j]), stage=traj.stage_at(0))
    for k in (0, len(q) - 1):
        j = int(np.argmax(np.abs(qd[k])))
        if abs(qd[k, j]) > REST_TOL_RADPS:
            raise LimitViolation("rest", j, k, float(qd[k, j]), REST_TOL_RADPS, stage=traj.stage_at(k))
    lo = q - limits.q_min
    hi = limits.q_max - q
    k, j = np.unravel_index(int(np.argmin(np.minimum(lo, hi))), q.shape)
    if min(lo[k, j], hi[k, j]) < 0:
        lim = limits.q_min[j] if lo[k, j] < hi[k, j] else limits.q_max[j]
        raise LimitViolation("position", j, k, float(q[k, j]), float(lim), stage=traj.stage_at(k))
    r["position_margin_rad"] = float(min(lo[k, j], hi[k, j]))
    r["velocity"] = _check("velocity", qd, limits.dq_max, traj)
    r["velocity_fd"] = _check("velocity", np.diff(q, axis=0) / dt, limits.dq_max, traj, fd_tol)
    r["acceleration"] = _check("acceleration", qdd, limits.ddq_max, traj)
    r["acceleration_fd"] = _check("acceleration", np.diff(qd, axis=0) / dt, limits.ddq_max, traj, fd_tol)
    r["jerk_fd"] = _check("jerk", np.diff(qdd, axis=0) / dt, limits.dddq_max, traj, fd_tol)
    drift = q[1:] - q[:-1] - 0.5 * dt * (qd[1:] + qd[:-1])
    r["integration"] = _check("continuity", drift, np.full(7, INTEGRATION_TOL_RAD), traj)
    tau = joint_torques(pin_model, q, qd, qdd)
    r["torque"] = _check("torque", tau, limits.tau_max, traj)
    r["torque_rate_fd"] = _check("torque rate", np.diff(tau, axis=0) / dt, limits.tau_rate_max, traj, fd_tol)
    w = traj.gripper_width_m
    if w.min() < GRIPPER_RANGE_M[0] - 1e-9 or w.max() > GRIPPER_RANGE_M[1] + 1e-9:
        k = int(np.argmax(np.abs(w - np.clip(w, *GRIPPER_RANGE_M))))
        raise LimitViolation("gripper", 0, k, float(w[k]), GRIPPER_RANGE_M[1], stage=traj.stage_at(k))
    return ValidationReport(r, len(q))
