"""The robot behind the executor: connect, read state, send one command per control period.

The executor talks to a robot only through `RobotInterface`. The MuJoCo simulation
(``artisg.sim.franka_world``) is one implementation; a real Franka client is another.
Frames: joint space of the 7 arm joints in robots.panda.ARM_JOINT_NAMES order; forces in
the world frame [N].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class RobotState:
    """What the robot reports each control period (proprioception only: no world state).

    Attributes:
        t_s: robot clock [s].
        q: measured joint positions [rad], shape (7,).
        qd: measured joint velocities [rad/s], shape (7,).
        tau_ext_nm: estimated external joint torques [Nm], shape (7,).
        f_ext_n: estimated external force at the hand in the world frame [N], shape (3,).
        gripper_width_m: measured finger opening [m].
    """

    t_s: float
    q: np.ndarray
    qd: np.ndarray
    tau_ext_nm: np.ndarray
    f_ext_n: np.ndarray
    gripper_width_m: float


@dataclass(frozen=True)
class JointCommand:
    """One control period's command: a joint torque (gravity compensation is the robot's, as on a Franka)
    and a gripper width target.

    Attributes:
        tau_nm: commanded joint torques excluding gravity [Nm], shape (7,).
        gripper_width_m: target finger opening [m].
    """

    tau_nm: np.ndarray
    gripper_width_m: float


@runtime_checkable
class RobotInterface(Protocol):
    """A torque-controlled 7-DoF arm with a parallel gripper, stepped one control period per command."""

    control_period_s: float

    def connect(self) -> RobotState:
        """Open the connection; returns the first state. The robot does not move."""
        ...

    def read_state(self) -> RobotState:
        """The latest state."""
        ...

    def send_command(self, command: JointCommand) -> RobotState:
        """Apply `command` for one control period; returns the state at its end."""
        ...

    def stop(self) -> None:
        """Stop moving and hold (brakes or a zero-velocity hold); idempotent."""
        ...


def yaw_change_rad(T_world_from: np.ndarray, T_world_to: np.ndarray) -> float:
    """The turn [rad] from one upright base pose (4x4) to another about world z, the short way, in [-pi, pi)."""
    yaw = lambda T: math.atan2(float(T[1, 0]), float(T[0, 0]))
    return (yaw(T_world_to) - yaw(T_world_from) + math.pi) % (2.0 * math.pi) - math.pi


def drive_pose(T_world_from: np.ndarray, T_world_to: np.ndarray, s: float) -> np.ndarray:
    """The base pose (4x4) the fraction ``s`` in [0, 1] along a MobileBase's straight drive between two upright
    poses: position (x, y and the lift's z) linear, yaw turned the short way (yaw_change_rad)."""
    T0 = np.asarray(T_world_from, dtype=float)
    y = math.atan2(float(T0[1, 0]), float(T0[0, 0])) + s * yaw_change_rad(T0, T_world_to)
    T = np.eye(4)
    T[:2, :2] = [[math.cos(y), -math.sin(y)], [math.sin(y), math.cos(y)]]
    T[:3, 3] = T0[:3, 3] + s * (np.asarray(T_world_to, dtype=float)[:3, 3] - T0[:3, 3])
    return T


@runtime_checkable
class MobileBase(Protocol):
    """A robot whose base can drive: a Franka on a mobile platform (artisg.sim.franka_world with mobile_base).

    Attributes:
        mobile_base: whether this robot's base can drive now (a simulated world made bolted down cannot).
    """

    mobile_base: bool

    def move_base(self, T_world_base: np.ndarray) -> RobotState:
        """Drive the base to T_world_base (4x4, upright) along drive_pose with the arm held still; returns the
        state after it."""
        ...
