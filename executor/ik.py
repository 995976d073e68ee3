"""Differential IK with mink on a MuJoCo planning model: the Panda plus the graph's obstacle boxes.

The planning model is expressed in the robot's BASE frame (its world is ``panda_link0``):
the Panda of ``robots.panda.panda_spec`` at the origin, plus MAX_OBSTACLES box geoms that
``PlanningModel.set_obstacles`` moves onto the obstacle boxes (given in the base frame)
and a floor slab; unused boxes are parked far away. Building it once and moving boxes
avoids recompiling the URDF per plan. Pinocchio's model shares this frame.

Collision choice: only the arm links panda_link1..7 avoid the boxes (every box, the target
object's included); the hand and fingers do not, because they must close on the handle,
which sits on the target's box surface (the hand is <= 0.11 m behind the TCP, link7 ~0.2 m,
so the links stay clear of a front they reach into). The pull moves the door out of its
closed-state box, so the links need not enter it. The floor is avoided by links 3..7 and
the hand.

Tasks per step: FrameTask on the ``tcp`` site (the target pose), PostureTask towards the
seed posture (light), limits: ConfigurationLimit, VelocityLimit (Franka joint velocities),
CollisionAvoidanceLimit (arm links vs boxes). QP solver: daqp.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from executor.errors import IKFailed
from executor.obstacles import ObstacleBox
from robots.limits import FRANKA_LIMITS
from robots.panda import ARM_JOINT_NAMES, FINGER_JOINT_NAMES, GRIPPER_OPEN, TCP_SITE_NAME, panda_spec

MAX_OBSTACLES = 24
OBSTACLE_PREFIX = "obstacle"
FLOOR_GEOM = "floor_slab"
FLOOR_HALF_THICKNESS_M = 0.05
PEDESTAL_HALF_WIDTH_M = 0.15  # a pedestal under a raised base [m]
PEDESTAL_TOP_GAP_M = 0.02  # its top stays this far below panda_link0 (link1 sits right above it) [m]
ARM_COLLISION_BODIES = tuple(f"panda_link{i}" for i in range(1, 8))
FLOOR_COLLISION_BODIES = tuple(f"panda_link{i}" for i in range(3, 8)) + ("panda_hand",)
PARKED_POS = np.array([50.0, 50.0, -50.0])  # unused boxes wait here [m], far from any link
# The arm against itself: pairs of the Panda's bodies that are neither parent and child nor excluded by the
# SRDF (the simulated arm collides on exactly these), e.g. an open finger against link 5 when the wrist
# folds (joint 6 near 0). A planned configuration keeps its geoms this far apart [m].
SELF_CLEARANCE_M = 0.005

IK_SOLVER = "daqp"
IK_DT_S = 0.05  # integration step of the differential IK [s]: VelocityLimit caps a step at dq_max * dt
POSTURE_COST = 1e-3
FRAME_POSITION_COST = 1.0  # [1/m]
FRAME_ORIENTATION_COST = 0.5  # [1/rad]
LM_DAMPING = 1e-3
COLLISION_MIN_DISTANCE_M = 0.01  # links keep at least this from the boxes
COLLISION_DETECTION_DISTANCE_M = 0.05  # pairs closer than this enter the QP
LIMIT_MIN_DISTANCE_RAD = 0.03  # the IK keeps joints this far inside their limits [rad]
FIRST_POSE_ITERATIONS = 60
ITERATIONS_PER_POSE = 3
# Named tolerances of the tracked path (the brief: 5 mm / 3 deg).
POS_TOL_M = 0.005
ROT_TOL_RAD = np.deg2rad(3.0)
# A pose is done once within this fraction of the tolerance (saves iterations).
CONVERGED_FRACTION = 0.2


def rotation_angle(R: np.ndarray) -> float:
    """Angle [rad] of a rotation matrix (3, 3)."""
    return float(np.arccos(np.clip(0.5 * (np.trace(R) - 1.0), -1.0, 1.0)))


@dataclass(frozen=True)
class IKTrack:
    """Arm configurations solving a pose path.

    Attributes:
        q: arm joints [rad] per target pose, shape (M, 7).
        pos_err_m: TCP position error per pose [m], shape (M,).
        rot_err_rad: TCP orientation error per pose [rad], shape (M,).
        steps: QP steps taken.
    """

    q: np.ndarray
    pos_err_m: np.ndarray
    rot_err_rad: np.ndarray
    steps: int


class PlanningModel:
    """The Panda and obstacle boxes in the base frame, with mink's configuration, tasks and limits.

    Not re-entrant: one instance per thread (executor.planner.Planner owns one).
    """

    def __init__(self):
        spec = panda_spec()
        for k in range(MAX_OBSTACLES):
            spec.worldbody.add_geom(name=f"{OBSTACLE_PREFIX}{k}", type=mujoco.mjtGeom.mjGEOM_BOX,
                                    size=[0.01, 0.01, 0.01], pos=PARKED_POS, contype=1, conaffinity=1, group=2)
        spec.worldbody.add_geom(name=FLOOR_GEOM, type=mujoco.mjtGeom.mjGEOM_BOX, size=[5.0, 5.0, FLOOR_HALF_THICKNESS_M],
                                pos=[0, 0, -FLOOR_HALF_THICKNESS_M], contype=1, conaffinity=1, group=2)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.arm_qpos = np.array([m.jnt_qposadr[m.joint(n).id] for n in ARM_JOINT_NAMES])
        self.finger_qpos = np.array([m.jnt_qposadr[m.joint(n).id] for n in FINGER_JOINT_NAMES])
        # The fingers' 4 cm range cannot hold the ConfigurationLimit's margin on both sides; they take
        # no part in the TCP or the collision pairs, so planning leaves them unlimited (posture holds them).
        for n in FINGER_JOINT_NAMES:
            m.jnt_limited[m.joint(n).id] = 0
        self.obstacle_geoms = np.array([m.geom(f"{OBSTACLE_PREFIX}{k}").id for k in range(MAX_OBSTACLES)])
        # Compiled with identity orientation, MuJoCo would keep taking their rotation from the world body
        # (geom_sameframe) and ignore the geom_quat set_obstacles writes: make it read the geom's own frame.
        m.geom_sameframe[self.obstacle_geoms] = 0
        self.floor_geom = m.geom(FLOOR_GEOM).id
        body_of = {m.body(n).id: n for n in ARM_COLLISION_BODIES + ("panda_hand",)}
        self.arm_geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] in body_of
                          and body_of[m.geom_bodyid[g]] in ARM_COLLISION_BODIES]
        self.floor_link_geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] in body_of
                                 and body_of[m.geom_bodyid[g]] in FLOOR_COLLISION_BODIES]
        self.tcp_site = m.site(TCP_SITE_NAME).id
        self.self_pairs = _self_collision_pairs(m)
        self.obstacle_names: list[str] = []
        self.n_active = 0

    def full_q(self, q_arm: np.ndarray) -> np.ndarray:
        """Arm joints (7,) -> the model's qpos (fingers half open: mid-range, clear of the
        ConfigurationLimit's margin; they take no part in the TCP pose or the collision pairs)."""
        q = np.zeros(self.model.nq)
        q[self.arm_qpos] = q_arm
        q[self.finger_qpos] = 0.5 * GRIPPER_OPEN
        return q

    def _nearest(self, q_arm: np.ndarray, pairs: list[tuple[int, int, str]],
                 finger_width_m: float | None = None) -> tuple[float, str, str]:
        """Smallest signed distance [m] over configurations (K, 7) and geom pairs (g1, g2, name of what g2
        belongs to), with g1's name and that name; fingers `finger_width_m` [m] apart (None: full_q's).
        Distances are capped at 1 m."""
        m, d = self.model, self.data
        best = (np.inf, "", "")
        fromto = np.zeros(6)
        for q in np.atleast_2d(q_arm):
            d.qpos[:] = self.full_q(q)
            if finger_width_m is not None:
                d.qpos[self.finger_qpos] = 0.5 * float(finger_width_m)
            mujoco.mj_kinematics(m, d)
            for g1, g2, name in pairs:
                dist = mujoco.mj_geomDistance(m, d, g1, g2, 1.0, fromto)
                if dist < best[0]:
                    best = (float(dist), m.geom(g1).name, name)
        return best

    def floor_clearance(self, q_arm: np.ndarray) -> tuple[float, str]:
        """Smallest signed distance [m] of links 3..7 and the hand to the floor slab over configurations
        (K, 7), and the nearest geom's name. Capped at 1 m."""
        return self._nearest(q_arm, self._floor_pairs())[:2]

    def self_clearance(self, q_arm: np.ndarray, finger_width_m: float) -> tuple[float, str, str]:
        """Smallest signed distance [m] between the arm's own geoms that may collide (SRDF), over configurations
        (K, 7) with the fingers `finger_width_m` [m] apart, and the two geoms' names. Capped at 1 m."""
        return self._nearest(q_arm, self.self_pairs, finger_width_m)

    def _floor_pairs(self) -> list[tuple[int, int, str]]:
        return [(g, self.floor_geom, "floor") for g in self.floor_link_geoms]

    def set_obstacles(self, boxes_base: list[ObstacleBox], floor_z_m: float = 0.0) -> None:
        """Move the first len(boxes) obstacle geoms onto ``boxes_base`` (poses in the BASE frame); park the rest.

        ``floor_z_m`` is the floor's height in the base frame (-pedestal height); with a pedestal
        (floor_z_m < 0) its column under the base, PEDESTAL_HALF_WIDTH_M wide, is one more box.
        """
        if floor_z_m < -1e-6:
            T = np.eye(4)
            T[2, 3] = 0.5 * (floor_z_m - PEDESTAL_TOP_GAP_M)
            half = np.array([PEDESTAL_HALF_WIDTH_M, PEDESTAL_HALF_WIDTH_M, 0.5 * (-floor_z_m - PEDESTAL_TOP_GAP_M)])
            boxes_base = [*boxes_base, ObstacleBox("pedestal", T, half)]
        self.model.geom_pos[self.floor_geom] = [0.0, 0.0, floor_z_m - FLOOR_HALF_THICKNESS_M]
        if len(boxes_base) > MAX_OBSTACLES:  # the nearest ones matter
            boxes_base = sorted(boxes_base, key=lambda b: float(np.linalg.norm(b.T_world_box[:2, 3])))[:MAX_OBSTACLES]
        m = self.model
        for k, g in enumerate(self.obstacle_geoms):
            if k < len(boxes_base):
                b = boxes_base[k]
                m.geom_pos[g] = b.T_world_box[:3, 3]
                quat = np.zeros(4)
                mujoco.mju_mat2Quat(quat, b.T_world_box[:3, :3].flatten())
                m.geom_quat[g] = quat
                m.geom_size[g] = b.half_extents_m
                m.geom_rbound[g] = float(np.linalg.norm(b.half_extents_m))
                m.geom_aabb[g] = np.r_[np.zeros(3), b.half_extents_m]
            else:
                m.geom_pos[g] = PARKED_POS
                m.geom_size[g] = 0.01
                m.geom_rbound[g] = float(np.sqrt(3) * 0.01)
                m.geom_aabb[g] = np.r_[np.zeros(3), np.full(3, 0.01)]
        self.n_active = min(len(boxes_base), MAX_OBSTACLES)
        self.obstacle_names = [b.object_id for b in boxes_base[: self.n_active]]

    def geom_pairs(self) -> list[tuple[list[int], list[int]]]:
        """Collision pairs for mink: arm links vs active boxes; floor links vs the floor slab."""
        pairs = [(self.floor_link_geoms, [self.floor_geom])]
        if self.n_active:
            pairs.insert(0, (self.arm_geoms, [int(g) for g in self.obstacle_geoms[: self.n_active]]))
        return pairs

    def clearance(self, q_arm: np.ndarray) -> tuple[float, str, str]:
        """Smallest signed distance [m] between the collision pairs over configurations (K, 7),
        with the arm geom's and the obstacle's names. Distances are capped at 1 m."""
        boxes = [(g1, int(g2), self.obstacle_names[k]) for k, g2 in enumerate(self.obstacle_geoms[: self.n_active])
                 for g1 in self.arm_geoms]
        return self._nearest(q_arm, boxes + self._floor_pairs())


def _self_collision_pairs(m: mujoco.MjModel) -> list[tuple[int, int, str]]:
    """Geom pairs (ids, and the second one's name) of the Panda's bodies that MuJoCo collides: not parent and
    child, not excluded."""
    bodies = [b for b in range(m.nbody) if m.body(b).name.startswith("panda_")]
    excluded = {int(s) for s in m.exclude_signature}
    geoms = {b: [g for g in range(m.ngeom) if m.geom_bodyid[g] == b and (m.geom_contype[g] or m.geom_conaffinity[g])]
             for b in bodies}
    pairs = []
    for i, b1 in enumerate(bodies):
        for b2 in bodies[i + 1:]:
            if m.body_parentid[b1] == b2 or m.body_parentid[b2] == b1:
                continue
            if ((b1 << 16) + b2) in excluded or ((b2 << 16) + b1) in excluded:
                continue
            pairs += [(g1, g2, m.geom(g2).name) for g1 in geoms[b1] for g2 in geoms[b2]]
    return pairs


class DiffIK:
    """mink differential IK on a PlanningModel whose obstacles are set.

    Args:
        pm: the planning model (obstacles already placed with ``set_obstacles``).
        q_posture: posture target of the arm [rad], shape (7,) (the seed's posture).
        collision: add the CollisionAvoidanceLimit (arm links vs boxes, links vs floor).
        extra_limits: more mink limits (executor.scene_limit.SceneCollisionLimit: the links vs the scanned scene).
    """

    def __init__(self, pm: PlanningModel, q_posture: np.ndarray, *, collision: bool = True, extra_limits=()):
        import mink

        self.pm = pm
        self.mink = mink
        model = pm.model
        self.configuration = mink.Configuration(model)
        self.frame_task = mink.FrameTask(TCP_SITE_NAME, "site", position_cost=FRAME_POSITION_COST,
                                         orientation_cost=FRAME_ORIENTATION_COST, lm_damping=LM_DAMPING)
        self.posture_task = mink.PostureTask(model, cost=POSTURE_COST)
        self.posture_task.set_target(pm.full_q(q_posture))
        self.tasks = [self.frame_task, self.posture_task]
        vel = {n: float(v) for n, v in zip(ARM_JOINT_NAMES, FRANKA_LIMITS.dq_max)}
        self.limits = [mink.ConfigurationLimit(model, min_distance_from_limits=LIMIT_MIN_DISTANCE_RAD),
                       mink.VelocityLimit(model, vel)]
        if collision:
            self.limits.append(mink.CollisionAvoidanceLimit(
                model, geom_pairs=pm.geom_pairs(), minimum_distance_from_collisions=COLLISION_MIN_DISTANCE_M,
                collision_detection_distance=COLLISION_DETECTION_DISTANCE_M))
        self.limits.extend(extra_limits)
        self.steps = 0

    def _errors(self, T_base_tcp: np.ndarray) -> tuple[float, float]:
        d = self.configuration.data
        p = d.site_xpos[self.pm.tcp_site]
        R = d.site_xmat[self.pm.tcp_site].reshape(3, 3)
        return float(np.linalg.norm(p - T_base_tcp[:3, 3])), rotation_angle(R.T @ T_base_tcp[:3, :3])

    def _solve(self, T_base_tcp: np.ndarray, iterations: int) -> tuple[float, float]:
        mink = self.mink
        self.frame_task.set_target(mink.SE3.from_matrix(T_base_tcp))
        cfg = self.configuration
        err = self._errors(T_base_tcp)
        for _ in range(iterations):
            if err[0] <= CONVERGED_FRACTION * POS_TOL_M and err[1] <= CONVERGED_FRACTION * ROT_TOL_RAD:
                break
            try:
                v = mink.solve_ik(cfg, self.tasks, IK_DT_S, IK_SOLVER, limits=self.limits)
            except mink.exceptions.NoSolutionFound:
                break  # infeasible QP (e.g. started in collision): the error stays and check_track reports it
            cfg.integrate_inplace(v, IK_DT_S)
            self.steps += 1
            err = self._errors(T_base_tcp)
        return err

    def track(self, q_start: np.ndarray, T_base_tcp: np.ndarray, q_posture: np.ndarray | None = None, *,
              first_iterations: int = FIRST_POSE_ITERATIONS, iterations: int = ITERATIONS_PER_POSE,
              key_poses: tuple[int, ...] = (), stop_beyond: tuple[float, float] | None = None) -> IKTrack:
        """Solve poses (M, 4, 4) in the base frame in order, each warm-started from the previous solution.

        The first pose gets up to ``first_iterations`` QP steps from ``q_start`` (7,), the
        others up to ``iterations``, except the last and ``key_poses`` (e.g. grasp and release),
        which get ``first_iterations`` to converge fully; a pose still beyond POS_TOL_M / ROT_TOL_RAD
        after its ``iterations`` gets the rest of ``first_iterations``. ``q_posture`` (M, 7), e.g. a coarse IK of the same path,
        is the posture target per pose (it picks the redundant DoF); else the constructor's.
        Never raises on a large error: see ``IKTrack`` and ``check_track``. ``stop_beyond`` (pos [m], rot [rad]):
        stop at the first pose still beyond these after its whole budget, and give every later pose its
        configuration and errors (such a track fails ``check_track`` at those tolerances whatever follows, and a
        pose out of reach would cost the rest of the path a full budget each).
        """
        self.configuration.update(self.pm.full_q(q_start))
        M = len(T_base_tcp)
        q = np.empty((M, 7))
        pe = np.empty(M)
        re = np.empty(M)
        for k in range(M):
            if q_posture is not None:
                self.posture_task.set_target(self.pm.full_q(q_posture[k]))
            full = k == 0 or k == M - 1 or k in key_poses
            pe[k], re[k] = self._solve(T_base_tcp[k], first_iterations if full else iterations)
            if not full and (pe[k] > POS_TOL_M or re[k] > ROT_TOL_RAD):  # a harder step: the full budget
                pe[k], re[k] = self._solve(T_base_tcp[k], first_iterations - iterations)
            q[k] = self.configuration.q[self.pm.arm_qpos]
            if stop_beyond is not None and (pe[k] > stop_beyond[0] or re[k] > stop_beyond[1]):
                q[k + 1:], pe[k + 1:], re[k + 1:] = q[k], pe[k], re[k]
                break
        return IKTrack(q, pe, re, self.steps)


def check_track(track: IKTrack, stage: str, pos_tol_m: float = POS_TOL_M, rot_tol_rad: float = ROT_TOL_RAD) -> None:
    """Raise IKFailed for the worst pose of ``track`` if any pose is beyond the tolerances."""
    bad = (track.pos_err_m > pos_tol_m) | (track.rot_err_rad > rot_tol_rad)
    if np.any(bad):
        score = np.where(bad, track.pos_err_m / pos_tol_m + track.rot_err_rad / rot_tol_rad, -np.inf)
        k = int(np.argmax(score))  # the worst of the poses beyond a tolerance (the first of equals)
        raise IKFailed(stage, k, float(track.pos_err_m[k]), float(track.rot_err_rad[k]), pos_tol_m, rot_tol_rad)
