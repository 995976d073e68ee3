"""FrankyRobot: RobotInterface for a real Franka through the `franky` Python client (imported lazily, optional).

Mapping onto franky (https://github.com/TimSchneider42/franky):

- connect: ``Robot(host)``, ``recover_from_errors()``, ``set_collision_behavior`` with the
  hardware thresholds (above the executor's own reflex, so the software reflex acts first
  and the robot's is the backstop), ``Gripper(host)``, then a ``SimpleTorqueMotion``
  started asynchronously. franky adds the robot's gravity compensation to every torque;
  its Coriolis compensation stays off (the controller includes C(q, qd) qd) and its torque
  rate limit (1 Nm per cycle) matches the controller's.
- send_command: ``motion.set_torque(tau)``; a changed gripper width becomes one
  ``Gripper.move_async(width, speed)``; then the call waits for the next control period
  (wall clock) and returns the robot's state.
- read_state: ``robot.state``: q, dq, tau_ext_hat_filtered, and the force part of
  O_F_ext_hat_K (libfranka's external-wrench estimate on the stiffness frame, base frame)
  rotated into the world with T_world_base; gripper width polled every GRIPPER_POLL_S.
- stop: ``robot.move(TorqueStopMotion())`` (brings the arm to rest, ends the torque loop).

Caveat: this loop runs in Python, so its 1 ms period is best effort; franky's signal
watchdog (`signal_timeout_s`) ends the motion if commands stall. For production, the same
controller belongs in franky's C++ real-time loop.
"""

from __future__ import annotations

import importlib
import time
from types import ModuleType

import numpy as np

from artisg.errors import InputError
from executor.errors import RobotUnavailable
from executor.robot_interface import JointCommand, RobotState
from robots.limits import FRANKA_LIMITS

HARDWARE_TORQUE_THRESHOLDS_NM = (45.0, 45.0, 40.0, 40.0, 36.0, 32.0, 27.0)  # [Nm] 1.5 x the software reflex
HARDWARE_FORCE_THRESHOLDS = (45.0, 45.0, 45.0, 30.0, 30.0, 30.0)  # [N, N, N, Nm, Nm, Nm]
SIGNAL_TIMEOUT_S = 0.05  # [s] franky's watchdog on set_torque
GRIPPER_SPEED = 0.1  # [m/s]
GRIPPER_DEADBAND_M = 1e-3  # [m] width changes below this send no new gripper command
GRIPPER_POLL_S = 0.05  # [s] the gripper's width is a network query: read it at this period


def _import_franky() -> ModuleType:
    try:
        return importlib.import_module("franky")
    except ImportError as e:
        raise RobotUnavailable(
            "the real-robot backend needs the 'franky' package (pip install franky-control), which is not "
            f"installed: {e}"
        ) from e


class FrankyRobot:
    """A real Panda/FR3 behind RobotInterface, through franky.

    Args:
        host: the robot's FCI hostname or IP, e.g. "172.16.0.2".
        T_world_base: 4x4 pose of the robot base in the world frame (rotates the force estimate).
        client: the franky module or a stand-in with the same API (default: ``import franky`` on connect).
        signal_timeout_s: franky's torque watchdog [s].
    """

    control_period_s: float = FRANKA_LIMITS.control_period

    def __init__(self, host: str, T_world_base: np.ndarray = np.eye(4), *, client: ModuleType | None = None,
                 signal_timeout_s: float = SIGNAL_TIMEOUT_S):
        T = np.asarray(T_world_base, dtype=float)
        if T.shape != (4, 4):
            raise InputError(f"T_world_base must be 4x4, got shape {T.shape}")
        if not signal_timeout_s > 0:
            raise InputError(f"signal_timeout_s must be > 0 s, got {signal_timeout_s!r}")
        self.host = host
        self.R_world_base = T[:3, :3].copy()
        self.signal_timeout_s = float(signal_timeout_s)
        self._client = client
        self._robot = None
        self._gripper = None
        self._motion = None
        self._width_target = None
        self._width_m = 0.0
        self._width_read_at = -np.inf
        self._deadline = 0.0

    def connect(self) -> RobotState:
        """Connect, set the collision behaviour, start the torque motion (zero torque: the arm floats)."""
        franky = self._client if self._client is not None else _import_franky()
        self._client = franky
        try:
            self._robot = franky.Robot(self.host)
            self._gripper = franky.Gripper(self.host)
        except Exception as e:  # the client raises its own network/command exceptions
            raise RobotUnavailable(f"cannot connect to the Franka at {self.host!r}: {e}") from e
        self._robot.recover_from_errors()
        self._robot.set_collision_behavior(np.array(HARDWARE_TORQUE_THRESHOLDS_NM),
                                           np.array(HARDWARE_FORCE_THRESHOLDS))
        self._motion = franky.SimpleTorqueMotion(initial_torque=np.zeros(7), signal_timeout=self.signal_timeout_s)
        self._robot.move(self._motion, asynchronous=True)
        self._width_target = None
        self._width_read_at = -np.inf
        self._deadline = time.perf_counter()
        return self.read_state()

    def read_state(self) -> RobotState:
        if self._robot is None:
            raise RobotUnavailable("read_state before connect()")
        s = self._robot.state
        now = time.perf_counter()
        if now - self._width_read_at >= GRIPPER_POLL_S:
            self._width_m = float(self._gripper.width)
            self._width_read_at = now
        wrench = np.asarray(s.O_F_ext_hat_K, dtype=float)
        t = s.time.to_sec() if hasattr(s.time, "to_sec") else float(s.time)
        return RobotState(t_s=float(t), q=np.array(s.q, dtype=float), qd=np.array(s.dq, dtype=float),
                          tau_ext_nm=np.array(s.tau_ext_hat_filtered, dtype=float),
                          f_ext_n=self.R_world_base @ wrench[:3], gripper_width_m=self._width_m)

    def send_command(self, command: JointCommand) -> RobotState:
        """Publish the torque, move the gripper if its target changed, wait out the period, return the state."""
        if self._motion is None:
            raise RobotUnavailable("send_command before connect() (or after stop())")
        tau = np.asarray(command.tau_nm, dtype=float)
        if tau.shape != (7,) or not np.all(np.isfinite(tau)):
            raise InputError(f"command torque must be 7 finite values [Nm], got {tau!r}")
        self._motion.set_torque(tau)
        width = float(command.gripper_width_m)
        if self._width_target is None or abs(width - self._width_target) > GRIPPER_DEADBAND_M:
            self._gripper.move_async(width, GRIPPER_SPEED)
            self._width_target = width
        self._deadline += self.control_period_s
        delay = self._deadline - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        else:
            self._deadline = time.perf_counter()  # late: do not try to catch up
        return self.read_state()

    def stop(self) -> None:
        """Bring the arm to rest with franky's TorqueStopMotion; idempotent."""
        if self._motion is None:
            return
        self._motion = None
        self._robot.move(self._client.TorqueStopMotion())
