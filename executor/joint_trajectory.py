"""The executor's plan as data: a time-sampled joint trajectory for the Panda arm and gripper, with stage labels.

This is the one object the planner (retrieve, place, retarget, IK, timing, validation)
hands to the execution side (controller and robot interface). Units: seconds, radians,
metres. Joint order: panda_joint1..7 (robots.panda.ARM_JOINT_NAMES).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from artisg.errors import InputError

N_ARM_JOINTS = 7
# "stow": back to the rest pose after the retreat, before a mobile base drives to another stance.
STAGES: tuple[str, ...] = ("approach", "pregrasp", "grasp", "pull", "release", "retreat", "stow")


@dataclass(frozen=True)
class JointTrajectory:
    """Arm and gripper references sampled at a fixed control period.

    Attributes:
        dt_s: sample period [s] (1 ms for a Franka at 1 kHz).
        q: joint positions [rad], shape (N, 7).
        qd: joint velocities [rad/s], shape (N, 7).
        qdd: joint accelerations [rad/s^2], shape (N, 7).
        gripper_width_m: commanded finger opening [m] (0 = closed, 0.08 = fully open), shape (N,).
        stage: index into `stage_names` per sample, shape (N,) int.
        stage_names: the stage of each index, e.g. STAGES.
        T_world_base: 4x4 pose of the arm's base (panda_link0) in the world (graph) frame [m].
    """

    dt_s: float
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    gripper_width_m: np.ndarray
    stage: np.ndarray
    stage_names: tuple[str, ...]
    T_world_base: np.ndarray

    def __post_init__(self):
        if not (np.isfinite(self.dt_s) and self.dt_s > 0):
            raise InputError(f"trajectory period must be > 0 s, got {self.dt_s!r}")
        q = np.asarray(self.q, dtype=float)
        if q.ndim != 2 or q.shape[1] != N_ARM_JOINTS or len(q) < 2:
            raise InputError(f"trajectory q must have shape (N >= 2, {N_ARM_JOINTS}), got {q.shape}")
        n = len(q)
        arrays = {"q": q}
        for name in ("qd", "qdd"):
            a = np.asarray(getattr(self, name), dtype=float)
            if a.shape != q.shape:
                raise InputError(f"trajectory {name} must have shape {q.shape}, got {a.shape}")
            arrays[name] = a
        width = np.asarray(self.gripper_width_m, dtype=float)
        if width.shape != (n,):
            raise InputError(f"trajectory gripper width must have shape ({n},), got {width.shape}")
        stage = np.asarray(self.stage, dtype=int)
        if stage.shape != (n,) or stage.min() < 0 or stage.max() >= len(self.stage_names):
            raise InputError(f"trajectory stage must be ({n},) indices into {len(self.stage_names)} stage names")
        T = np.asarray(self.T_world_base, dtype=float)
        if T.shape != (4, 4):
            raise InputError(f"T_world_base must be 4x4, got {T.shape}")
        for name, a in (*arrays.items(), ("gripper width", width), ("T_world_base", T)):
            if not np.all(np.isfinite(a)):
                raise InputError(f"trajectory {name} contains NaN or inf")
        for name, a in arrays.items():
            object.__setattr__(self, name, a)
        object.__setattr__(self, "gripper_width_m", width)
        object.__setattr__(self, "stage", stage)
        object.__setattr__(self, "stage_names", tuple(self.stage_names))
        object.__setattr__(self, "T_world_base", T)

    def __len__(self) -> int:
        return len(self.q)

    @property
    def t_s(self) -> np.ndarray:
        """Sample times from 0 [s], shape (N,)."""
        return np.arange(len(self.q)) * self.dt_s

    @property
    def duration_s(self) -> float:
        return (len(self.q) - 1) * self.dt_s

    def stage_at(self, k: int) -> str:
        """The stage name of sample `k`."""
        return self.stage_names[int(self.stage[k])]

    def stage_spans(self) -> list[tuple[str, int, int]]:
        """(name, first sample, last sample + 1) of each run of equal stage, in order."""
        edges = np.flatnonzero(np.diff(self.stage)) + 1
        starts = np.r_[0, edges]
        ends = np.r_[edges, len(self.stage)]
        return [(self.stage_at(s), int(s), int(e)) for s, e in zip(starts, ends)]
