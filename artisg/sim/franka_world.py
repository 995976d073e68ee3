"""FrankaSimWorld: a Panda in a SimScene, simulated in MuJoCo behind the executor's RobotInterface.

The robot side behaves like a torque-controlled Franka: the command is the joint torque
*excluding gravity* (the robot compensates its own gravity, hand and fingers included, not
a grasped payload), clipped at the Franka torque limits; one command advances physics by
one control period (SIM_TIMESTEP, 1 ms). The state reports proprioception only.

External force estimate (RobotState.tau_ext_nm, f_ext_n): taken from the simulated
constraint forces, i.e. an ideal, noise-free version of the Franka's model-based estimate:

- tau_ext_nm: ``qfrc_constraint`` on the arm joints, the generalized force of every
  contact and joint-limit constraint acting on the arm (what tau_J - tau_model estimates
  on the real arm, without model error or noise).
- f_ext_n: the net force [N] in the world frame that everything outside the robot exerts
  on the hand and the fingers (MuJoCo's cfrc_ext, i.e. the sum of their contact forces;
  the grasp squeeze cancels out).

The gripper follows the commanded width at up to GRIPPER_SPEED_MAX, like the Franka Hand.

Ground truth for evaluators and tests only (the executor never calls these):
``joint_position``, ``tcp_pose_world``, ``robot_contacts``, ``model`` / ``data``.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from artisg.errors import InputError
from artisg.sim.records import closed_data, subtree_bodies
from artisg.sim.sim_scene import SimScene
from executor.robot_interface import JointCommand, RobotState, drive_pose, yaw_change_rad
from robots.limits import FRANKA_LIMITS
from robots.panda import (
    ARM_JOINT_NAMES,
    BASE_BODY_NAME,
    FINGER_BODY_NAMES,
    GRIPPER_OPEN,
    HAND_BODY_NAME,
    MOUNT_BODY_NAME,
    Q_HOME,
    SIM_TIMESTEP,
    PandaIndices,
    attach_panda,
    site_pose,
)

ROBOT_PREFIX = "panda/"
GRIPPER_WIDTH_MAX = 2.0 * GRIPPER_OPEN  # [m] finger gap when fully open
# The Franka Hand moves its fingers at up to ~50 mm/s each: the commanded width is a target that the
# simulated gripper approaches at this rate (a faster squeeze slams a misaligned handle into the hand).
GRIPPER_SPEED_MAX = 0.1  # [m/s] of finger gap
# Links that stand on (or just above) the floor: their contacts with the room shell are
# meaningless for a base bolted to the floor and are excluded.
FLOOR_LINKS = ("panda_link0", "panda_link1")
# stop(): brake with a strong joint damper until the arm is at rest.
BRAKE_DAMPING = 60.0  # [Nm s/rad] joint damping while braking
BRAKE_REST_SPEED = 1e-3  # [rad/s] max joint speed that counts as stopped
BRAKE_MAX_S = 0.5  # [s] braking gives up after this long
# move_base: the mobile base drives at these speeds (a Franka on a mobile platform: TIAGo-class bases drive
# at 0.5-1 m/s, turn at ~1 rad/s, lift at ~0.05-0.1 m/s), with a minimum-jerk profile, while the arm holds
# its joints with the Franka example controllers' joint-impedance gains.
BASE_SPEED_MPS = 0.3
BASE_YAW_RATE_RAD_S = 0.5
BASE_LIFT_SPEED_MPS = 0.1
BASE_MOVE_MIN_S = 0.5
BASE_SETTLE_S = 0.3  # [s] held after the base stops
HOLD_STIFFNESS_NM_RAD = (600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0)
HOLD_DAMPING_NMS_RAD = (50.0, 50.0, 50.0, 20.0, 20.0, 20.0, 10.0)
PEDESTAL_PARKED_HALF_M = 0.0005  # a mobile base's column at a floor-level base: a 1 mm plate under it


class RobotStateError(InputError):
    """The simulated robot was used out of order (command before connect, after stop)."""


# The lift column under a raised base: square, inside the planner's footprint disc (executor.placement
# BASE_RADIUS_M 0.15 m: the corners at 0.17 m stay within its BASE_CLEARANCE_M) and its pedestal box for the arm
# (executor.ik PEDESTAL_HALF_WIDTH_M 0.15 m).
PEDESTAL_HALF_SIDE_M = 0.12
PEDESTAL_MIN_HEIGHT_M = 0.01  # a base lower than this [m] stands on the floor: no column
PEDESTAL_RGBA = [0.35, 0.35, 0.38, 1.0]


def _pedestal_size_pos(z: float) -> tuple[list[float], list[float]]:
    """Half sizes and position (in the base frame) of a mobile base's column for a base z [m] above the floor."""
    half = max(0.5 * z, PEDESTAL_PARKED_HALF_M) if z >= PEDESTAL_MIN_HEIGHT_M else PEDESTAL_PARKED_HALF_M
    side = PEDESTAL_HALF_SIDE_M if z >= PEDESTAL_MIN_HEIGHT_M else PEDESTAL_PARKED_HALF_M
    return [side, side, half], [0.0, 0.0, -half]


def _min_jerk(tau: float) -> float:
    return tau ** 3 * (10.0 - 15.0 * tau + 6.0 * tau ** 2)


def _add_pedestal(spec, T_world_base: np.ndarray, mount=None) -> None:
    """A column from the floor up to a raised base (a mobile base's lift, up to 1.25 m: executor.placement
    HIGH_LIFT_HEIGHTS_M). It collides with the arm folded down onto it (links 2-7, which the planner keeps off
    it, the hand and fingers), not with panda_link0/link1 standing on it (FLOOR_LINKS are excluded); like the
    furniture it makes no contact with the static scene, whose footprint the placement keeps it off.

    Bolted (``mount`` None): a world geom, none for a base on the floor. On a mobile base: a geom of its
    ``mount`` body that rides and turns with it (a 1 mm plate at floor level), resized by move_base."""
    z = float(T_world_base[2, 3])
    size, pos = _pedestal_size_pos(z)
    if mount is not None:
        mount.add_geom(name="robot/pedestal", type=mujoco.mjtGeom.mjGEOM_BOX, size=size, pos=pos, rgba=PEDESTAL_RGBA)
    elif z >= PEDESTAL_MIN_HEIGHT_M:
        spec.worldbody.add_geom(name="robot/pedestal", type=mujoco.mjtGeom.mjGEOM_BOX, size=size,
                                pos=[float(T_world_base[0, 3]), float(T_world_base[1, 3]), z + pos[2]],
                                rgba=PEDESTAL_RGBA)


class FrankaSimWorld:
    """A Panda at T_world_base in a copy of `scene`, stepped at 1 kHz; implements RobotInterface.

    Args:
        scene: the scene; its spec is copied, the scene itself is left unchanged.
        T_world_base: 4x4 pose of panda_link0 in the world [m].
        q_start: initial arm configuration [rad], shape (7,); default robots.panda.Q_HOME.
        gripper_width_m: initial finger opening [m], in [0, 0.08].
        timestep_s: physics step = control period [s]; the finger contacts want <= 2.5 ms.
        mobile_base: mount the Panda (and its lift column) on a mocap body that ``move_base`` drives: a Franka
            on a mobile platform. False: bolted at T_world_base.

    Attributes:
        control_period_s: one send_command advances this much [s].
        model, data: the compiled MuJoCo model and its data (privileged, for recording).
        indices: PandaIndices of the robot (names prefixed ROBOT_PREFIX).
        T_world_base: the base pose, 4x4.
    """

    def __init__(self, scene: SimScene, T_world_base: np.ndarray, q_start: np.ndarray | None = None,
                 gripper_width_m: float = GRIPPER_WIDTH_MAX, timestep_s: float = SIM_TIMESTEP,
                 mobile_base: bool = False):
        q_start = np.array(Q_HOME if q_start is None else q_start, dtype=float)
        if q_start.shape != (len(ARM_JOINT_NAMES),) or not np.all(np.isfinite(q_start)):
            raise InputError(f"q_start must be 7 finite joint positions [rad], got {q_start!r}")
        if not FRANKA_LIMITS.within_position_limits(q_start):
            raise InputError(f"q_start {np.round(q_start, 4).tolist()} is outside the Franka joint limits "
                             f"[{FRANKA_LIMITS.q_min.tolist()}, {FRANKA_LIMITS.q_max.tolist()}]")
        if not 0.0 <= gripper_width_m <= GRIPPER_WIDTH_MAX:
            raise InputError(f"gripper width must be in [0, {GRIPPER_WIDTH_MAX}] m, got {gripper_width_m!r}")
        if not (np.isfinite(timestep_s) and 0 < timestep_s <= 0.0025):
            raise InputError(f"timestep must be in (0, 0.0025] s for stable finger contacts, got {timestep_s!r}")
        self.scene = scene
        self.T_world_base = np.array(T_world_base, dtype=float)
        self.control_period_s = float(timestep_s)
        self.mobile_base = bool(mobile_base)
        if self.mobile_base:
            _check_upright(self.T_world_base)

        spec = scene.spec.copy()
        attach_panda(spec, self.T_world_base, prefix=ROBOT_PREFIX, mocap=self.mobile_base)
        mount = ROBOT_PREFIX + MOUNT_BODY_NAME
        _add_pedestal(spec, self.T_world_base, spec.body(mount) if self.mobile_base else None)
        spec.option.timestep = self.control_period_s
        _robot_gravity_compensation(spec)
        for link in FLOOR_LINKS:  # the world body holds the floor, walls and counters; the mount, the column
            spec.add_exclude(bodyname1="world", bodyname2=ROBOT_PREFIX + link)
            if self.mobile_base and link != BASE_BODY_NAME:  # panda_link0 is welded to the mount
                spec.add_exclude(bodyname1=mount, bodyname2=ROBOT_PREFIX + link)
        self.model = spec.compile()
        if self.mobile_base:
            self._mocap = int(self.model.body_mocapid[self.model.body(mount).id])
            self._pedestal_geom = int(self.model.geom("robot/pedestal").id)
        self.indices = PandaIndices.from_model(self.model, ROBOT_PREFIX)
        m = self.model
        base = m.body(ROBOT_PREFIX + BASE_BODY_NAME).id
        robot_bodies = np.array(subtree_bodies(m, base))
        self._robot_geom = np.isin(m.geom_bodyid, robot_bodies)
        hand_bodies = subtree_bodies(m, m.body(ROBOT_PREFIX + HAND_BODY_NAME).id)  # hand, tcp frame, fingers
        if not {m.body(ROBOT_PREFIX + n).id for n in FINGER_BODY_NAMES} <= set(hand_bodies):
            raise InputError("the Panda's fingers are not below its hand body")
        self._hand_bodies = _as_slice(np.array(sorted(hand_bodies)))
        self._joint_ids = {m.joint(j).id for rec in scene.records for j in (r.name for r in rec.joints)}

        self.data = closed_data(m, scene.records)
        self.data.qpos[self.indices.arm_qpos] = q_start
        self.data.qpos[self.indices.finger_qpos] = gripper_width_m / 2.0
        self.data.ctrl[self.indices.gripper_actuator] = gripper_width_m / 2.0
        mujoco.mj_forward(m, self.data)
        self._gripper_ref_m = float(gripper_width_m)  # rate-limited width reference [m]
        self._gripper_step_m = GRIPPER_SPEED_MAX * self.control_period_s
        # Views into MjData, made once: the 1 kHz loop reads and writes these every period
        # (each MjData attribute access builds a new array object, ~1 us).
        d = self.data
        qpos, dof, act = (_as_slice(a) for a in (self.indices.arm_qpos, self.indices.arm_dof,
                                                 self.indices.arm_actuators))
        if not all(isinstance(x, slice) for x in (qpos, dof, act)):
            raise InputError("the Panda's arm joints and motors are not contiguous in the compiled model")
        self._q, self._qd, self._tau_ext = d.qpos[qpos], d.qvel[dof], d.qfrc_constraint[dof]
        self._ctrl, self._ctrl_arm = d.ctrl, d.ctrl[act]
        self._qpos_all = d.qpos
        self._fingers = tuple(int(a) for a in self.indices.finger_qpos)
        self._gripper_act = int(self.indices.gripper_actuator)
        self._tau_shape = (len(ARM_JOINT_NAMES),)
        # force rows of cfrc_ext for the hand bodies: a view into MjData when they are contiguous
        self._cfrc_hand = d.cfrc_ext[self._hand_bodies, 3:] if isinstance(self._hand_bodies, slice) else None
        self._add_reduce = np.add.reduce  # what ndarray.sum calls, without the wrapper
        self._connected = False

    # ------------------------------------------------------------------ RobotInterface
    def connect(self) -> RobotState:
        """Mark the robot ready for commands; returns the current state, nothing moves."""
        self._connected = True
        return self.read_state()

    def read_state(self) -> RobotState:
        # written for speed (called once per 1 kHz period): views made once in __init__, positional fields
        qpos = self._qpos_all
        f1, f2 = self._fingers
        return RobotState(self.data.time, self._q.copy(), self._qd.copy(), self._tau_ext.copy(),
                          self._hand_force_world(), qpos.item(f1) + qpos.item(f2))

    def send_command(self, command: JointCommand) -> RobotState:
        """Apply `command` (torque without gravity [Nm], gripper width [m]) for one control period."""
        if not self._connected:
            raise RobotStateError("send_command before connect() (or after stop()); call connect() first")
        tau = command.tau_nm
        if type(tau) is not np.ndarray or tau.dtype != np.float64:
            tau = np.asarray(tau, dtype=float)
        if tau.shape != self._tau_shape or not math.isfinite(tau.dot(tau)):
            raise InputError(f"command torque must be 7 finite values [Nm], got {tau!r}")
        width = float(command.gripper_width_m)
        if not math.isfinite(width):
            raise InputError(f"command gripper width must be finite [m], got {width!r}")
        self._ctrl_arm[:] = tau  # clipped at ctrlrange = Franka tau_max; gravity added by gravcomp
        target = min(max(width, 0.0), GRIPPER_WIDTH_MAX)
        ref = self._gripper_ref_m
        if target != ref:  # approach the target at the gripper's speed
            step = self._gripper_step_m
            ref = self._gripper_ref_m = ref + min(max(target - ref, -step), step)
        self._ctrl[self._gripper_act] = ref / 2.0  # the tendon is half the gap
        mujoco.mj_step(self.model, self.data)
        return self.read_state()

    def stop(self) -> None:
        """Brake to rest (strong joint damping, gripper held), then refuse commands until connect(); idempotent."""
        if not self._connected:
            return
        d, idx = self.data, self.indices
        for _ in range(int(round(BRAKE_MAX_S / self.control_period_s))):
            qd = d.qvel[idx.arm_dof]
            if np.abs(qd).max() < BRAKE_REST_SPEED:
                break
            d.ctrl[idx.arm_actuators] = -BRAKE_DAMPING * qd
            mujoco.mj_step(self.model, d)
        d.ctrl[idx.arm_actuators] = 0.0
        self._connected = False

    def move_base(self, T_world_base: np.ndarray) -> RobotState:
        """Drive the mobile base to T_world_base (4x4, z up; x, y, yaw and the lift's height) while the arm
        holds its joints, then settle; returns the state at the end. The drive is a straight line in x, y,
        yaw and height at BASE_SPEED_MPS / BASE_YAW_RATE_RAD_S / BASE_LIFT_SPEED_MPS with a minimum-jerk
        profile; what it strikes on the way is simulated (the column and the arm push what they touch).

        Raises:
            RobotStateError: not connected, or the world was made without ``mobile_base``.
            InputError: T_world_base is not an upright 4x4 pose.
        """
        if not self.mobile_base:
            raise RobotStateError("this FrankaSimWorld is bolted down; make it with mobile_base=True to move its base")
        if not self._connected:
            raise RobotStateError("move_base before connect() (or after stop()); call connect() first")
        T_goal = np.array(T_world_base, dtype=float)
        _check_upright(T_goal)
        m, d = self.model, self.data
        T_from = self.T_world_base.copy()
        p0, p1 = T_from[:3, 3], T_goal[:3, 3]
        dyaw = yaw_change_rad(T_from, T_goal)
        duration = max(float(np.linalg.norm(p1[:2] - p0[:2])) / BASE_SPEED_MPS, abs(dyaw) / BASE_YAW_RATE_RAD_S,
                       abs(float(p1[2] - p0[2])) / BASE_LIFT_SPEED_MPS, BASE_MOVE_MIN_S)
        n_move = int(math.ceil(duration / self.control_period_s))
        n_total = n_move + int(round(BASE_SETTLE_S / self.control_period_s))
        q_hold = self._q.copy()
        K, D = np.asarray(HOLD_STIFFNESS_NM_RAD), np.asarray(HOLD_DAMPING_NMS_RAD)
        quat = np.zeros(4)
        g = self._pedestal_geom
        for k in range(1, n_total + 1):
            T = drive_pose(T_from, T_goal, _min_jerk(min(k / n_move, 1.0)))
            p = T[:3, 3]
            d.mocap_pos[self._mocap] = p
            mujoco.mju_mat2Quat(quat, T[:3, :3].flatten())
            d.mocap_quat[self._mocap] = quat
            size, pos = _pedestal_size_pos(float(p[2]))
            m.geom_size[g], m.geom_pos[g] = size, pos
            m.geom_rbound[g] = float(np.linalg.norm(size))
            m.geom_aabb[g] = np.r_[np.zeros(3), size]
            self._ctrl_arm[:] = K * (q_hold - self._q) - D * self._qd
            mujoco.mj_step(m, d)
        self.T_world_base = T_goal
        return self.read_state()

    # ------------------------------------------------------------------ privileged (evaluators, tests)
    def joint_position(self, joint_name: str) -> float:
        """Opening of an articulated scene joint, e.g. "microwave_0/door_hinge" [rad] or [m] (ground truth)."""
        jid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, joint_name)
        if jid < 0 or jid not in self._joint_ids:
            names = sorted(self.model.joint(j).name for j in self._joint_ids)
            raise InputError(f"no articulated joint {joint_name!r} in the scene; joints: {', '.join(names) or 'none'}")
        return float(self.data.qpos[self.model.jnt_qposadr[jid]])

    def tcp_pose_world(self) -> np.ndarray:
        """T_world_tcp, 4x4, of the Panda's TCP site (ground truth)."""
        return site_pose(self.data, self.indices.tcp_site)

    def robot_contacts(self) -> list[tuple[str, str]]:
        """(robot geom, other geom) names of every current contact between the robot and the scene."""
        return [(rg, og) for rg, og, _ in self.robot_contact_bodies()]

    def robot_contact_bodies(self) -> list[tuple[str, str, str]]:
        """(robot geom, other geom, other geom's body) names of every current contact between the robot and the
        scene (ground truth: for the evaluator's reports)."""
        m, d = self.model, self.data
        out = []
        for c in d.contact[: d.ncon] if d.ncon else ():
            g1, g2 = int(c.geom1), int(c.geom2)
            r1, r2 = self._robot_geom[g1], self._robot_geom[g2]
            if r1 != r2:
                rg, og = (g1, g2) if r1 else (g2, g1)
                out.append((m.geom(rg).name, m.geom(og).name, m.body(m.geom_bodyid[og]).name))
        return out

    # ------------------------------------------------------------------ internals
    def _hand_force_world(self) -> np.ndarray:
        """Net external force [N] on the hand and fingers, world frame, shape (3,).

        From MuJoCo's per-body external forces (cfrc_ext, contacts included) after the step;
        contacts inside the robot are excluded by the SRDF pairs, so this is the force of the scene.
        Without contacts it is zero and mj_rnePostConstraint is skipped.
        """
        d = self.data
        if d.ncon == 0:
            return np.zeros(3)
        mujoco.mj_rnePostConstraint(self.model, d)
        if self._cfrc_hand is not None:  # the hand's rows of cfrc_ext, a view made once
            return self._add_reduce(self._cfrc_hand, axis=0)
        return d.cfrc_ext[self._hand_bodies, 3:].sum(axis=0)


def _check_upright(T: np.ndarray) -> None:
    """A mobile base's pose: a 4x4 rigid transform turned about world z only."""
    if T.shape != (4, 4) or not np.all(np.isfinite(T)) or not np.allclose(T[3], [0, 0, 0, 1]):
        raise InputError(f"a base pose must be a finite 4x4 homogeneous transform, got {T!r}")
    R = T[:3, :3]
    if not (np.allclose(R.T @ R, np.eye(3), atol=1e-6) and np.allclose(R[:, 2], [0.0, 0.0, 1.0], atol=1e-6)):
        raise InputError("a mobile base turns about world z only: its pose's z axis must be (0, 0, 1), got "
                         f"{np.round(R[:, 2], 6).tolist()}")


def _as_slice(a: np.ndarray) -> slice | np.ndarray:
    """`a` as a slice if it is a contiguous ascending run of indices (faster indexing), else `a`."""
    a = np.asarray(a)
    if a.size and np.array_equal(a, np.arange(a[0], a[0] + a.size)):
        return slice(int(a[0]), int(a[0]) + a.size)
    return a


def _robot_gravity_compensation(spec: mujoco.MjSpec) -> None:
    """Gravity of every robot body compensated through the arm actuators (like the Franka's own model),
    the sum of command and compensation clipped at the Franka torque limits."""
    for body in spec.bodies:
        if body.name.startswith(ROBOT_PREFIX):
            body.gravcomp = 1.0
    for name, tau_max in zip(ARM_JOINT_NAMES, FRANKA_LIMITS.tau_max):
        joint = spec.joint(ROBOT_PREFIX + name)
        joint.actgravcomp = True
        joint.actfrclimited = True
        joint.actfrcrange = [-tau_max, tau_max]


__all__ = ["FrankaSimWorld", "RobotStateError", "ROBOT_PREFIX", "GRIPPER_WIDTH_MAX", "GRIPPER_SPEED_MAX"]
