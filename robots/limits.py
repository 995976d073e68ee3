"""The Franka Emika Panda's motion limits (libfranka datasheet): the one place they live."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def _frozen(values) -> np.ndarray:
    a = np.array(values, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class FrankaLimits:
    """Joint, Cartesian and control-rate limits of the Panda arm (7 joints, base to flange).

    Arrays are read-only, shape (7,), ordered panda_joint1..panda_joint7.

    Attributes:
        q_min: lower joint position limits [rad].
        q_max: upper joint position limits [rad].
        dq_max: joint velocity limits (symmetric) [rad/s].
        ddq_max: joint acceleration limits (symmetric) [rad/s^2].
        dddq_max: joint jerk limits (symmetric) [rad/s^3].
        tau_max: joint torque limits (symmetric) [Nm].
        tau_rate_max: joint torque rate limits (symmetric) [Nm/s]: libfranka rate-limits the
            commanded torque to this, so a reference whose torque changes faster is not tracked.
        v_tcp_max: Cartesian translational velocity limit of the flange [m/s].
        a_tcp_max: Cartesian translational acceleration limit [m/s^2].
        w_tcp_max: Cartesian rotational velocity limit [rad/s].
        control_rate: rate of the real-time control loop [Hz]; a motion starts
            and ends at rest.
    """

    q_min: np.ndarray = field(
        default_factory=lambda: _frozen([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
    )
    q_max: np.ndarray = field(
        default_factory=lambda: _frozen([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
    )
    dq_max: np.ndarray = field(default_factory=lambda: _frozen([2.175] * 4 + [2.61] * 3))
    ddq_max: np.ndarray = field(default_factory=lambda: _frozen([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0]))
    dddq_max: np.ndarray = field(
        default_factory=lambda: _frozen([7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0])
    )
    tau_max: np.ndarray = field(default_factory=lambda: _frozen([87.0] * 4 + [12.0] * 3))
    tau_rate_max: np.ndarray = field(default_factory=lambda: _frozen([1000.0] * 7))
    v_tcp_max: float = 1.7
    a_tcp_max: float = 13.0
    w_tcp_max: float = 2.5
    control_rate: float = 1000.0

    @property
    def control_period(self) -> float:
        """Period of the real-time control loop [s] (1 / control_rate)."""
        return 1.0 / self.control_rate

    def within_position_limits(self, q: np.ndarray, margin: float = 0.0) -> bool:
        """True if every joint of q, shape (7,) [rad], lies in [q_min + margin, q_max - margin]."""
        q = np.asarray(q, dtype=float)
        return bool(np.all(q >= self.q_min + margin) and np.all(q <= self.q_max - margin))


FRANKA_LIMITS = FrankaLimits()
