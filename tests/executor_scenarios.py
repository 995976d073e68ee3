"""Test-only plans for the execution tests and the execution benchmark: quintic joint moves and straight
TCP lines by damped least-squares IK (Pinocchio), and a drawer-opening scenario built from ground truth.

Not the planner (executor/retarget.py, ik.py, timing.py do that): simple, independent means, so the
execution side is tested on its own. Ground truth (scene.truth) is read here, in tests only.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import pinocchio as pin
from ruckig import InputParameter, OutputParameter, Result, Ruckig

from artisg.sim.scene import build_object_scene
from artisg.sim.sim_scene import SimScene
from executor.joint_trajectory import STAGES, JointTrajectory
from robots.limits import FRANKA_LIMITS
from robots.panda import GRIPPER_OPEN, Q_HOME, load_pinocchio

DT = FRANKA_LIMITS.control_period  # [s]
WIDTH_OPEN = 2 * GRIPPER_OPEN  # [m]
IK_DAMPING = 1e-8  # [-] DLS regularisation
IK_STEP_MAX = 0.2  # [rad] per iteration
IK_TOL = 1e-9  # [m, rad] log6 error norm
LINE_IK_TOL = 1e-6  # [m, rad] per sample of a line
DRAWER_SEED = 0
BASE_DISTANCE = 0.70  # [m] robot base to the handle, horizontally
PREGRASP_OFFSET = 0.10  # [m] in front of the handle
PULL_DISTANCE = 0.20  # [m] commanded opening
RETREAT_DISTANCE = 0.08  # [m] hand back off the open drawer's handle
GRIPPER_MOVE_S = 0.8  # [s] full open <-> closed (the Franka Hand's 0.1 m/s)
GRASP_S = 1.0  # [s] hold while the gripper closes
RELEASE_S = 0.8  # [s] hold while it opens


@lru_cache(maxsize=1)
def _pinocchio():
    return load_pinocchio()


def quintic_profile(duration_s: float, dt: float = DT):
    """s, sd, sdd, shape (N,) each, of a rest-to-rest quintic 0 -> 1 over duration_s."""
    n = int(round(duration_s / dt))
    tau = np.arange(n + 1) / n
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    sd = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / duration_s
    sdd = (60 * tau - 180 * tau**2 + 120 * tau**3) / duration_s**2
    return s, sd, sdd


def joint_move(q0, q1, duration_s: float):
    """q, qd, qdd (N, 7) of a quintic straight line in joint space."""
    s, sd, sdd = quintic_profile(duration_s)
    q0 = np.asarray(q0, float)
    dq = np.asarray(q1, float) - q0
    return q0 + s[:, None] * dq, sd[:, None] * dq, sdd[:, None] * dq


def hold(q, duration_s: float):
    """q, qd, qdd (N, 7) at rest at q."""
    n = int(round(duration_s / DT)) + 1
    return np.repeat(np.asarray(q, float)[None], n, axis=0), np.zeros((n, 7)), np.zeros((n, 7))


def ik(T_base_tcp: np.ndarray, q_seed, iters: int = 200) -> tuple[np.ndarray, float]:
    """Arm q (7,) [rad] whose TCP reaches T_base_tcp (4x4), fingers open; returns (q, log6 error)."""
    robot = _pinocchio()
    model, data, fid = robot.model, robot.data, robot.tcp_frame_id
    target = pin.SE3(T_base_tcp[:3, :3], T_base_tcp[:3, 3])
    q = np.r_[np.asarray(q_seed, float), GRIPPER_OPEN, GRIPPER_OPEN]
    err = np.full(6, np.inf)
    for _ in range(iters):
        pin.framesForwardKinematics(model, data, q)
        dM = data.oMf[fid].actInv(target)
        err = pin.log(dM).vector
        if err @ err < IK_TOL**2:
            break
        J = -pin.Jlog6(dM.inverse()) @ pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL)[:, :7]
        dq = -J.T @ np.linalg.solve(J @ J.T + IK_DAMPING * np.eye(6), err)
        q[:7] += dq * min(1.0, IK_STEP_MAX / np.abs(dq).max())
    return q[:7].copy(), float(np.linalg.norm(err))


def tcp_line(T_base_tcp0: np.ndarray, p1_base: np.ndarray, q_seed, duration_s: float):
    """q, qd, qdd (N, 7) moving the TCP on a straight quintic-timed line to p1_base [m], orientation held."""
    s, _, _ = quintic_profile(duration_s)
    q = np.zeros((len(s), 7))
    qk = np.asarray(q_seed, float)
    p0 = T_base_tcp0[:3, 3]
    T = T_base_tcp0.copy()
    for k, sk in enumerate(s):
        T[:3, 3] = p0 + sk * (p1_base - p0)
        qk, err = ik(T, qk, iters=20)
        if err > LINE_IK_TOL:
            raise RuntimeError(f"test IK failed on a line at sample {k}: error {err:.2e}")
        q[k] = qk
    qd = np.gradient(q, DT, axis=0)
    qdd = np.gradient(qd, DT, axis=0)
    qd[[0, -1]] = 0.0
    qdd[[0, -1]] = 0.0
    return q, qd, qdd


def concat(segments, T_world_base: np.ndarray) -> JointTrajectory:
    """A JointTrajectory from [(stage, (q, qd, qdd), gripper width [m], scalar or (N,))]; consecutive
    segments share their boundary sample."""
    qs, qds, qdds, widths, stages = [], [], [], [], []
    for i, (name, (q, qd, qdd), width) in enumerate(segments):
        sl = slice(0 if i == 0 else 1, None)
        qs.append(q[sl])
        qds.append(qd[sl])
        qdds.append(qdd[sl])
        widths.append(np.broadcast_to(np.asarray(width, float), (len(q),))[sl])
        stages.append(np.full(len(q[sl]), STAGES.index(name)))
    return JointTrajectory(DT, np.vstack(qs), np.vstack(qds), np.vstack(qdds), np.concatenate(widths),
                           np.concatenate(stages), STAGES, T_world_base)


def gripper_ramp(duration_s: float, opening: bool) -> np.ndarray:
    """Gripper width (N,) [m]: open -> closed (or back) in GRIPPER_MOVE_S, then held."""
    t = np.arange(int(round(duration_s / DT)) + 1) * DT
    frac = np.clip(t / GRIPPER_MOVE_S, 0.0, 1.0)
    return WIDTH_OPEN * (frac if opening else 1.0 - frac)


@dataclass(frozen=True)
class DrawerScenario:
    """A drawer chest, a Panda in front of its top drawer, and a grasp-and-pull trajectory.

    Attributes:
        scene: the single-object scene.
        trajectory: approach, pregrasp, grasp, pull (PULL_DISTANCE along the drawer axis), release, retreat.
        joint_name: the top drawer's slide joint.
        opening_dir_world: unit opening direction of the drawer, shape (3,).
        handle_world: grasp point of the handle at the closed state [m], shape (3,).
        R_world_tcp: grasp orientation (approach into the front, fingers closing vertically).
        pull_distance_m: commanded opening [m].
    """

    scene: SimScene
    trajectory: JointTrajectory
    joint_name: str
    opening_dir_world: np.ndarray
    handle_world: np.ndarray
    R_world_tcp: np.ndarray
    pull_distance_m: float

    def T_base_tcp(self, p_world: np.ndarray) -> np.ndarray:
        """Grasp-oriented TCP pose at p_world, in the base frame, 4x4."""
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = self.R_world_tcp, p_world
        return np.linalg.inv(self.trajectory.T_world_base) @ T


def base_facing(point_world: np.ndarray, toward: np.ndarray, distance: float) -> np.ndarray:
    """T_world_base on the floor, `distance` from point_world along -toward, base x pointing along `toward`."""
    T = np.eye(4)
    T[:3, 0] = toward
    T[:3, 2] = [0.0, 0.0, 1.0]
    T[:3, 1] = np.cross(T[:3, 2], toward)
    T[:2, 3] = point_world[:2] - distance * toward[:2]
    return T


@lru_cache(maxsize=4)
def drawer_scenario(seed: int = DRAWER_SEED, pull_distance_m: float = PULL_DISTANCE,
                    pull_yaw_error_rad: float = 0.0, grasp_offset_world: tuple[float, float, float] = (0.0, 0.0, 0.0),
                    ) -> DrawerScenario:
    """Grasp the top drawer's bar handle of a seeded drawer chest and pull it straight out (ground truth).

    pull_yaw_error_rad: turn the commanded pull direction about the vertical by this much, as an
    estimated axis that is off would (the hand orientation is kept).
    grasp_offset_world: plan the grasp this far [m] from the true grasp point, as a perception error would.
    """
    scene = build_object_scene("drawer", seed)
    obj = scene.truth.objects[0]
    handle = max((e for e in obj.elements if e.label == "handle" and e.detail.endswith("bar handle")),
                 key=lambda e: e.grasp_point_world[2])
    joint = next(j for j in obj.joints if j.name == handle.joint)
    n = np.asarray(joint.direction_world, float)  # opening direction = out of the front
    g_true = np.asarray(handle.grasp_point_world, float)
    T_wb = base_facing(g_true, -n, BASE_DISTANCE)
    g = g_true + np.asarray(grasp_offset_world, float)
    R = np.eye(3)
    R[:, 2] = -n  # approach into the front
    R[:, 1] = [0.0, 0.0, 1.0]  # fingers close vertically across the horizontal bar
    R[:, 0] = np.cross(R[:, 1], R[:, 2])
    T_base = lambda p: np.linalg.inv(T_wb) @ np.block([[R, p[:, None]], [np.zeros((1, 3)), np.ones((1, 1))]])
    T_pre, T_grasp = T_base(g + PREGRASP_OFFSET * n), T_base(g)
    c, s_ = np.cos(pull_yaw_error_rad), np.sin(pull_yaw_error_rad)
    n_pull = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]]) @ n
    T_pulled = T_base(g + pull_distance_m * n_pull)
    T_away = T_base(g + pull_distance_m * n_pull + RETREAT_DISTANCE * n)

    seed_q = Q_HOME.copy()
    seed_q[6] -= np.pi / 2  # Q_HOME's fingers close horizontally; turn the hand a quarter
    q_pre, err = ik(T_pre, seed_q)
    if err > LINE_IK_TOL:
        raise RuntimeError(f"test IK cannot reach the pregrasp pose: error {err:.2e}")
    segments = [("approach", joint_move(Q_HOME, q_pre, 1.5), WIDTH_OPEN),
                ("pregrasp", tcp_line(T_pre, T_grasp[:3, 3], q_pre, 1.0), WIDTH_OPEN)]
    q_at = segments[-1][1][0][-1]
    segments.append(("grasp", hold(q_at, GRASP_S), gripper_ramp(GRASP_S, opening=False)))
    segments.append(("pull", tcp_line(T_grasp, T_pulled[:3, 3], q_at, 2.0), 0.0))
    q_at = segments[-1][1][0][-1]
    segments.append(("release", hold(q_at, RELEASE_S), gripper_ramp(RELEASE_S, opening=True)))
    segments.append(("retreat", tcp_line(T_pulled, T_away[:3, 3], q_at, 0.8), WIDTH_OPEN))
    return DrawerScenario(scene=scene, trajectory=concat(segments, T_wb), joint_name=joint.name,
                          opening_dir_world=n, handle_world=g_true, R_world_tcp=R, pull_distance_m=pull_distance_m)


FREE_SPACE_DELTA = np.array([0.8, -0.4, 0.5, 0.6, -0.7, -0.5, 1.0])  # [rad] from Q_HOME


def free_space_trajectory(T_world_base: np.ndarray, duration_s: float = 1.0) -> JointTrajectory:
    """Q_HOME -> Q_HOME + FREE_SPACE_DELTA, a quintic in joint space (peak 1.9 rad/s, 5.8 rad/s^2)."""
    return concat([("approach", joint_move(Q_HOME, Q_HOME + FREE_SPACE_DELTA, duration_s), WIDTH_OPEN)],
                  T_world_base)



def ruckig_move(q0, q1, limit_scale: float):
    """q, qd, qdd (N, 7) of a time-optimal jerk-limited rest-to-rest move at limit_scale x the Franka
    velocity, acceleration and jerk limits (ruckig)."""
    otg, inp, out = Ruckig(7, DT), InputParameter(7), OutputParameter(7)
    inp.current_position, inp.target_position = list(q0), list(q1)
    inp.current_velocity = inp.current_acceleration = inp.target_velocity = inp.target_acceleration = [0.0] * 7
    inp.max_velocity = list(limit_scale * FRANKA_LIMITS.dq_max)
    inp.max_acceleration = list(limit_scale * FRANKA_LIMITS.ddq_max)
    inp.max_jerk = list(limit_scale * FRANKA_LIMITS.dddq_max)
    rows = [(list(q0), [0.0] * 7, [0.0] * 7)]
    while True:
        result = otg.update(inp, out)
        rows.append((list(out.new_position), list(out.new_velocity), list(out.new_acceleration)))
        out.pass_to_input(inp)
        if result == Result.Finished:
            break
        if result != Result.Working:
            raise RuntimeError(f"ruckig failed: {result}")
    q, qd, qdd = (np.array(x) for x in zip(*rows))
    return q, qd, qdd


# A rollout case's memory as the slower tests build it: a 30-frame scan, one 10 fps demonstration opened in 2 s.
QUICK_SCAN_FRAMES = 30
QUICK_DEMO_FPS = 10
QUICK_OPEN_S = 2.0


def quick_memory(family: str, seed: int, element_id: str):
    """(scene, graph): the scene `family` of `seed` and a quick memory of one element (QUICK_SCAN_FRAMES,
    QUICK_DEMO_FPS, QUICK_OPEN_S)."""
    from artisg.sim.memory_builder import build_memory
    from artisg.sim.scene import build_scene

    scene = build_scene(family, seed=seed)
    built = build_memory(scene, seed=seed, n_frames=QUICK_SCAN_FRAMES, elements=[element_id],
                         demo_fps=QUICK_DEMO_FPS, open_duration_s=QUICK_OPEN_S, progress=False)
    return scene, built.graph


def quick_rollout_memory(index: int):
    """(case, scene, graph) of development rollout case `index` (artisg.eval.rollouts.rollout_cases, seed 0) with
    a quick memory of its element (quick_memory)."""
    from artisg.eval.rollouts import rollout_cases

    case = rollout_cases(index + 1)[index]
    return (case, *quick_memory(case.family, case.seed, case.element_id))
