"""The joint-space controller: computed torque with a stage-dependent stiffness, gravity left to the robot.

Control law, per 1 kHz sample (joint order panda_joint1..7)::

    e, ed = q_ref - q, qd_ref - qd
    a     = qdd_ref + wn^2 e + 2 zeta wn ed                       # desired acceleration [rad/s^2]
    tau   = M(q) a + C(q, qd) qd + armature a + damping qd        # [Nm], gravity excluded

M and C come from Pinocchio (robots.panda.load_pinocchio, fingers locked half open) with
gravity set to zero, in one RNEA call (RNEA(q, qd, a) = M a + C qd); the rotor armature
(in the model) and viscous joint damping of robots.panda are added as known drive terms.
The robot adds its own gravity compensation.

Because the feedback is scaled by M, the closed loop is wn, zeta on every joint, and the
stiffness the hand shows in Cartesian space is about wn^2 Lambda(q) (Lambda: the
operational-space inertia, 2-5 kg at the Panda's hand). Two settings:

- stiff (approach, pregrasp, retreat): wn = STIFF_WN (40 rad/s, ~5 kN/m at the hand), so
  free-space tracking is within a few mrad;
- compliant (grasp, pull, release: the hand is coupled to a door or drawer): wn =
  COMPLIANT_WN (12 rad/s, ~0.4 kN/m), so a centimetre between the planned path and the
  real joint's path costs a few newtons instead of tens.

`gain_schedule` turns the stage labels into per-sample gains with linear ramps (no step in
stiffness while an error is present). The torque is rate limited (libfranka's 1000 Nm/s)
and clipped at the Franka torque limits (robots.limits.FRANKA_LIMITS.tau_max).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from artisg.errors import InputError
from executor.joint_trajectory import N_ARM_JOINTS, JointTrajectory
from robots.limits import FRANKA_LIMITS
from robots.panda import (
    ARM_ARMATURE,
    ARM_DAMPING,
    FINGER_JOINT_NAMES,
    GRIPPER_OPEN,
    PandaPinocchio,
    load_pinocchio,
)

STIFF_WN = 40.0  # [rad/s] natural frequency in free space
COMPLIANT_WN = 12.0  # [rad/s] while the hand is coupled to an articulated part
DAMPING_RATIO = 1.0  # [-] critical
GAIN_RAMP_S = 0.2  # [s] time to go between the two stiffness settings
TAU_RATE_MAX = 1000.0  # [Nm/s] libfranka's torque rate limit
COMPLIANT_STAGES = ("grasp", "pull", "release")
FINGER_LOCK_M = GRIPPER_OPEN / 2  # [m] finger joint position of the controller's model


@dataclass(frozen=True)
class ControllerGains:
    """Computed-torque gains and where the compliant setting applies.

    Attributes:
        stiff_wn: closed-loop natural frequency in free-space stages [rad/s].
        compliant_wn: natural frequency in `compliant_stages` [rad/s].
        damping_ratio: closed-loop damping ratio [-].
        ramp_s: time to ramp between the two frequencies [s].
        compliant_stages: stage names during which the hand may be coupled to a part.
        tau_rate_max: torque rate limit per joint [Nm/s]; inf disables it.
    """

    stiff_wn: float = STIFF_WN
    compliant_wn: float = COMPLIANT_WN
    damping_ratio: float = DAMPING_RATIO
    ramp_s: float = GAIN_RAMP_S
    compliant_stages: tuple[str, ...] = COMPLIANT_STAGES
    tau_rate_max: float = TAU_RATE_MAX

    def __post_init__(self):
        for name in ("stiff_wn", "compliant_wn", "damping_ratio", "tau_rate_max"):
            v = getattr(self, name)
            if not v > 0:
                raise InputError(f"ControllerGains.{name} must be > 0, got {v!r}")
        if self.compliant_wn > self.stiff_wn:
            raise InputError(f"compliant_wn {self.compliant_wn} must not exceed stiff_wn {self.stiff_wn} [rad/s]")
        if not self.ramp_s >= 0:
            raise InputError(f"ControllerGains.ramp_s must be >= 0 s, got {self.ramp_s!r}")
        object.__setattr__(self, "compliant_stages", tuple(self.compliant_stages))


def gain_schedule(trajectory: JointTrajectory, gains: ControllerGains) -> np.ndarray:
    """Natural frequency per sample [rad/s], shape (N,): compliant in the compliant stages, stiff elsewhere,
    ramped linearly at `gains.ramp_s` between them (the ramp into a compliant stage ends at its first sample)."""
    compliant = np.array([name in gains.compliant_stages for name in trajectory.stage_names], dtype=bool)
    target = np.where(compliant[trajectory.stage], gains.compliant_wn, gains.stiff_wn)
    if gains.ramp_s == 0 or gains.stiff_wn == gains.compliant_wn:
        return target
    step = (gains.stiff_wn - gains.compliant_wn) * trajectory.dt_s / gains.ramp_s
    # Softening is anticipated (backward pass), stiffening is delayed (forward pass): both min-limited.
    wn = target.copy()
    for k in range(len(wn) - 2, -1, -1):
        wn[k] = min(wn[k], wn[k + 1] + step)
    for k in range(1, len(wn)):
        wn[k] = min(wn[k], wn[k - 1] + step)
    return wn


class JointImpedanceController:
    """Computed-torque joint controller for the Panda arm (see the module docstring).

    Args:
        gains: ControllerGains.
        pinocchio: a PandaPinocchio (default: load_pinocchio()); a 7-DoF copy is made with the fingers
            locked at FINGER_LOCK_M, zero gravity and the drives' armature.
        tau_max: per-joint torque limit [Nm], shape (7,).
    """

    def __init__(self, gains: ControllerGains | None = None, pinocchio: PandaPinocchio | None = None,
                 tau_max: np.ndarray = FRANKA_LIMITS.tau_max):
        import pinocchio as pin

        self.gains = gains if gains is not None else ControllerGains()
        robot = pinocchio if pinocchio is not None else load_pinocchio()
        full = robot.model
        # The fingers (2 x 15 g) are locked half open: the 7-DoF model saves the padding per call and
        # moves M by < 1e-3 of its entries over the finger travel.
        q_lock = pin.neutral(full)
        q_lock[N_ARM_JOINTS:] = FINGER_LOCK_M
        finger_ids = [full.getJointId(n) for n in FINGER_JOINT_NAMES]
        self._model = pin.buildReducedModel(full, finger_ids, q_lock)
        if self._model.nv != N_ARM_JOINTS:
            raise InputError(f"reduced Panda model has {self._model.nv} joints, expected {N_ARM_JOINTS}")
        self._model.gravity = pin.Motion.Zero()  # the robot compensates gravity itself
        self._model.armature = np.full(N_ARM_JOINTS, ARM_ARMATURE)  # Pinocchio's RNEA adds armature * a
        self._data = self._model.createData()
        self._rnea = pin.rnea
        self.tau_max = np.asarray(tau_max, dtype=float)
        self._tau_max_list = np.broadcast_to(self.tau_max, (N_ARM_JOINTS,)).tolist()
        self._tau_prev = [0.0] * N_ARM_JOINTS  # last torque [Nm], as floats
        self._dtau_max = np.inf

    def reset(self, control_period_s: float, tau_prev: np.ndarray | None = None) -> None:
        """Start a new motion: the rate limit starts from `tau_prev` [Nm] (default zero)."""
        prev = np.zeros(N_ARM_JOINTS) if tau_prev is None else np.array(tau_prev, dtype=float)
        self._tau_prev = prev.tolist()
        self._dtau_max = float(self.gains.tau_rate_max * control_period_s)

    def torque(self, q: np.ndarray, qd: np.ndarray, q_ref: np.ndarray, qd_ref: np.ndarray, qdd_ref: np.ndarray,
               wn: float) -> np.ndarray:
        """Joint torque without gravity [Nm], shape (7,), for the measured q, qd [rad, rad/s] and the
        reference q_ref, qd_ref, qdd_ref at natural frequency `wn` [rad/s]; rate limited and clipped.
        Returns a new array each call."""
        # Written for speed: this runs at 1 kHz in Python. On 7 elements a numpy ufunc costs ~0.4 us of
        # dispatch for a few ns of arithmetic, so the element-wise part of the law is done on Python
        # floats, with the same IEEE double operations in the same order as the array expressions
        #   a   = qdd_ref + (wn * wn) * (q_ref - q) + (2 zeta wn) * (qd_ref - qd)
        #   tau = rnea(q, qd, a) + damping * qd, then np.minimum/np.maximum with prev +- dtau, then +-tau_max
        # so the torque is bit-identical to them; only the RNEA goes through Pinocchio.
        try:
            ql, qdl, qrl, qdrl, qddl = q.tolist(), qd.tolist(), q_ref.tolist(), qd_ref.tolist(), qdd_ref.tolist()
        except AttributeError:  # sequences rather than arrays
            q, qd = np.asarray(q, dtype=float), np.asarray(qd, dtype=float)
            ql, qdl = q.tolist(), qd.tolist()
            qrl, qdrl, qddl = (np.asarray(v, dtype=float).tolist() for v in (q_ref, qd_ref, qdd_ref))
        wn = float(wn)
        kp, kd = wn * wn, 2.0 * self.gains.damping_ratio * wn
        a = np.array([c + kp * (r - x) + kd * (rd - xd) for c, r, x, rd, xd in zip(qddl, qrl, ql, qdrl, qdl)])
        rnea = self._rnea(self._model, self._data, q, qd, a).tolist()
        dtau, damping = self._dtau_max, ARM_DAMPING
        tau = []
        for t, v, p, hi in zip(rnea, qdl, self._tau_prev, self._tau_max_list):
            t = t + damping * v
            up, down = p + dtau, p - dtau
            if t > up:  # np.minimum / np.maximum, element-wise (NaN passes through as there)
                t = up
            if t < down:
                t = down
            if t > hi:
                t = hi
            if t < -hi:
                t = -hi
            tau.append(t)
        self._tau_prev = tau
        return np.array(tau)
