"""Tests of the execution half of the executor: controller, gain schedule, reflexes and a drawer opened
by grasping its handle and pulling, on the MuJoCo Panda (FrankaSimWorld)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from artisg.errors import InputError
from artisg.sim.franka_world import FrankaSimWorld
from executor.control import (
    COMPLIANT_WN,
    FINGER_LOCK_M,
    STIFF_WN,
    ControllerGains,
    JointImpedanceController,
    gain_schedule,
)
from executor.execute import SETTLE_S, ExecutionReport, ReflexLimits, execute
from executor.joint_trajectory import STAGES, JointTrajectory
from executor.robot_interface import JointCommand, RobotState
from executor_scenarios import (
    DT,
    FREE_SPACE_DELTA,
    PREGRASP_OFFSET,
    WIDTH_OPEN,
    concat,
    drawer_scenario,
    free_space_trajectory,
    hold,
    ik,
    joint_move,
    ruckig_move,
    tcp_line,
)
from robots.panda import ARM_DAMPING, Q_HOME, PandaIndices, panda_spec

FREE_SPACE_TRACKING_TOL = 0.005  # [rad] computed torque on a 1.9 rad/s, 5.8 rad/s^2 quintic
RUCKIG_LIMIT_SCALE = 0.85  # the planner's safety factor on the Franka limits
RUCKIG_TRACKING_TOL = 0.03  # [rad] with the 1000 Nm/s torque rate limit (measured 0.024)
FINAL_POSE_TOL = 1e-3  # [rad] after the settle hold
OPEN_FRACTION_MIN = 0.9  # drawer opening / commanded pull distance
PULL_FORCE_MAX = 10.0  # [N] pulling a drawer at ~0.2 m/s
STOPPED_SPEED = 0.01  # [rad/s] after a reflex
CRASH_DEPTH = 0.06  # [m] the crash trajectory aims this far behind the handle axis (the front is ~5 cm behind it)
CRASH_EDGE_MARGIN = 0.06  # [m] crash point inside the chest's side edge, beyond the bar's end
GRASP_ERROR_M = 0.01  # [m] planned grasp point below the true one
PULL_AXIS_ERROR_RAD = 0.2  # [rad] commanded pull direction vs the drawer's axis
CONTROLLER_TOL = 1e-6  # [Nm] controller torque vs MuJoCo's dynamics


@pytest.fixture(scope="module")
def controller():
    return JointImpedanceController()


@pytest.fixture(scope="module")
def drawer():
    return drawer_scenario()


def _world(sc, q_start=None) -> FrankaSimWorld:
    return FrankaSimWorld(sc.scene, sc.trajectory.T_world_base,
                          q_start=sc.trajectory.q[0] if q_start is None else q_start)


class RecordingRobot:
    """Passes everything to a robot and keeps the states it returned."""

    def __init__(self, robot):
        self.robot = robot
        self.control_period_s = robot.control_period_s
        self.states: list[RobotState] = []

    def connect(self):
        return self.robot.connect()

    def read_state(self):
        return self.robot.read_state()

    def send_command(self, command):
        s = self.robot.send_command(command)
        self.states.append(s)
        return s

    def stop(self):
        self.robot.stop()


class FakeRobot:
    """A robot that follows the commanded torque as a unit-inertia double integrator, optionally
    reporting NaN after `nan_after` commands."""

    control_period_s = DT

    def __init__(self, q0, nan_after: int | None = None):
        self.q, self.qd, self.t, self.n = np.array(q0, float), np.zeros(7), 0.0, 0
        self.nan_after = nan_after
        self.stopped = False

    def _state(self):
        bad = self.nan_after is not None and self.n > self.nan_after
        q = np.full(7, np.nan) if bad else self.q.copy()
        return RobotState(self.t, q, self.qd.copy(), np.zeros(7), np.zeros(3), WIDTH_OPEN)

    def connect(self):
        return self._state()

    def read_state(self):
        return self._state()

    def send_command(self, command: JointCommand):
        self.qd += command.tau_nm * DT
        self.q += self.qd * DT
        self.t += DT
        self.n += 1
        return self._state()

    def stop(self):
        self.stopped = True


def test_controller_matches_mujoco_dynamics():
    """tau = M a + C qd + damping qd, against MuJoCo's M (armature included) and bias forces."""
    controller = JointImpedanceController(ControllerGains(tau_rate_max=np.inf))  # the dynamics, not the rate limit
    model = panda_spec().compile()
    idx = PandaIndices.from_model(model)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(1)
    controller.reset(DT)
    for _ in range(5):
        q = Q_HOME + rng.uniform(-0.5, 0.5, 7)
        qd = rng.uniform(-1, 1, 7)
        qdd = rng.uniform(-3, 3, 7)
        data.qpos[idx.arm_qpos], data.qpos[idx.finger_qpos] = q, FINGER_LOCK_M
        data.qvel[:] = 0.0
        mujoco.mj_forward(model, data)
        gravity = data.qfrc_bias[idx.arm_dof].copy()
        data.qvel[idx.arm_dof] = qd
        mujoco.mj_forward(model, data)
        M = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, M)  # MuJoCo 4 signature
        arm = idx.arm_dof
        expected = M[np.ix_(arm, arm)] @ qdd + data.qfrc_bias[arm] - gravity + ARM_DAMPING * qd
        tau = controller.torque(q, qd, q, qd, qdd, STIFF_WN)
        assert np.abs(np.clip(expected, -controller.tau_max, controller.tau_max) - tau).max() < CONTROLLER_TOL


def test_gain_schedule_is_compliant_while_coupled(drawer):
    tr = drawer.trajectory
    gains = ControllerGains()
    wn = gain_schedule(tr, gains)
    names = np.array(tr.stage_names)[tr.stage]
    assert np.all(wn[np.isin(names, gains.compliant_stages)] == COMPLIANT_WN)
    assert wn[0] == STIFF_WN and wn[-1] == STIFF_WN
    assert np.abs(np.diff(wn)).max() <= (STIFF_WN - COMPLIANT_WN) * DT / gains.ramp_s + 1e-12
    assert wn.min() >= COMPLIANT_WN and wn.max() <= STIFF_WN
    with pytest.raises(InputError, match="compliant_wn"):
        ControllerGains(stiff_wn=10.0, compliant_wn=20.0)


def test_free_space_tracking_is_tight_and_deterministic(drawer, controller):
    tr = free_space_trajectory(drawer.trajectory.T_world_base)
    reports = [execute(tr, FrankaSimWorld(drawer.scene, tr.T_world_base, q_start=tr.q[0]), controller=controller)
               for _ in range(2)]
    r = reports[0]
    assert isinstance(r, ExecutionReport)
    assert r.completed and r.reason is None, r.detail
    assert r.max_tracking_error_rad < FREE_SPACE_TRACKING_TOL
    assert np.abs(r.q[-1] - tr.q[-1]).max() < FINAL_POSE_TOL
    assert r.n_samples == len(tr) and len(r.t_s) == len(tr) + round(SETTLE_S / DT)
    assert r.stage_sim_s["approach"] == pytest.approx(len(tr) * DT)
    assert r.stage_sim_s["settle"] == pytest.approx(SETTLE_S)
    assert r.peak_force_n == 0.0 and r.saturated == 0
    assert r.real_time_factor > 0
    assert np.array_equal(reports[0].q, reports[1].q)  # deterministic


def test_start_mismatch_is_refused_and_nothing_moves(drawer, controller):
    q_start = drawer.trajectory.q[0] + np.array([0.05, 0, 0, 0, 0, 0, 0])
    world = _world(drawer, q_start=q_start)
    r = execute(drawer.trajectory, world, controller=controller)
    assert not r.completed and r.reason == "start_mismatch"
    assert "0.05" in r.detail and r.n_samples == 0 and len(r.q) == 0
    assert world.data.time == 0.0 and np.array_equal(world.read_state().q, q_start)


def test_period_mismatch_raises(drawer, controller):
    tr = drawer.trajectory
    slow = JointTrajectory(2 * DT, tr.q, tr.qd, tr.qdd, tr.gripper_width_m, tr.stage, tr.stage_names,
                           tr.T_world_base)
    with pytest.raises(InputError, match="control period"):
        execute(slow, _world(drawer), controller=controller)


def test_crash_into_furniture_is_stopped_by_the_reflex(drawer, controller):
    """Drive the open hand straight into the drawer front beside the handle: the contact reflex stops the arm."""
    sc = drawer
    n = sc.opening_dir_world
    front = sc.scene.placements[0]
    side = sc.R_world_tcp[:, 0] * (front.size[1] / 2 - CRASH_EDGE_MARGIN)  # along the bar, past its end
    aim = sc.handle_world + side
    T_pre = sc.T_base_tcp(aim + PREGRASP_OFFSET * n)
    q_pre, _ = ik(T_pre, sc.trajectory.q[-1])
    T_in = sc.T_base_tcp(aim - CRASH_DEPTH * n)
    line = tcp_line(T_pre, T_in[:3, 3], q_pre, 1.0)
    tr = concat([("approach", joint_move(sc.trajectory.q[0], q_pre, 1.5), WIDTH_OPEN),
                 ("pregrasp", line, WIDTH_OPEN), ("pregrasp", hold(line[0][-1], 0.3), WIDTH_OPEN)],
                sc.trajectory.T_world_base)
    world = _world(sc)
    reflex = ReflexLimits()
    r = execute(tr, world, controller=controller, reflex=reflex)
    assert not r.completed and r.reason == "contact_force", r.detail
    assert r.stage_names[r.stage[-1]] == "pregrasp" and r.n_samples < len(tr)
    assert r.peak_force_n > reflex.hand_force_n or np.any(r.peak_tau_ext_nm > reflex.joint_torque_nm)
    assert np.abs(world.read_state().qd).max() < STOPPED_SPEED  # the arm stopped
    # stopped at the front: the TCP is still in front of the chest's front face
    assert float(np.dot(world.tcp_pose_world()[:3, 3] - front.front_center_world, n)) > 0
    assert any(other.startswith("drawer_0/") for _, other in world.robot_contacts())
    assert world.joint_position(sc.joint_name) < 1e-3  # nothing got pushed open


def test_saturating_trajectory_aborts_on_tracking_error(drawer, controller):
    q0 = drawer.trajectory.q[0]
    tr = concat([("approach", joint_move(q0, q0 + np.array([1.5, 0, 0, 0, 0, 0, 0]), 0.1), WIDTH_OPEN)],
                drawer.trajectory.T_world_base)
    r = execute(tr, _world(drawer), controller=controller)
    assert not r.completed and r.reason == "tracking_error", r.detail
    assert r.saturated > 0
    assert r.max_tracking_error_rad > ReflexLimits().tracking_error_rad


def test_non_finite_state_aborts(controller):
    tr = concat([("approach", hold(Q_HOME, 0.1), WIDTH_OPEN)], np.eye(4))
    robot = FakeRobot(Q_HOME, nan_after=20)
    r = execute(tr, robot, controller=controller)
    assert not r.completed and r.reason == "non_finite" and robot.stopped
    assert r.n_samples == 21


def test_drawer_is_pulled_open_by_its_handle(drawer, controller):
    """The key physics case: grasp the top drawer's bar, pull 0.2 m along the drawer axis, release."""
    sc = drawer
    robot = RecordingRobot(_world(sc))
    reflex = ReflexLimits()
    r = execute(sc.trajectory, robot, controller=controller, reflex=reflex)
    assert r.completed, r.detail
    opening = robot.robot.joint_position(sc.joint_name)
    assert opening >= OPEN_FRACTION_MIN * sc.pull_distance_m
    assert r.peak_force_n < min(PULL_FORCE_MAX, reflex.hand_force_n)
    pull = np.flatnonzero(r.stage == STAGES.index("pull"))
    f = np.array([robot.states[k].f_ext_n for k in pull])
    assert np.mean(f @ sc.opening_dir_world) < 0  # the drawer holds the hand back
    assert r.gripper_width_m[pull].max() < 0.03  # fingers stayed closed on the bar (not at 0: holding it)
    assert r.gripper_width_m[pull].min() > 0.005
    assert r.stage_sim_s["pull"] == pytest.approx(pull.size * DT)


def test_compliance_absorbs_a_wrong_pull_axis(controller):
    """Pull along an axis 0.2 rad off the drawer's: the compliant pull stage opens the drawer with a
    moderate force; the same plan with free-space stiffness throughout trips the contact reflex."""
    sc = drawer_scenario(pull_yaw_error_rad=PULL_AXIS_ERROR_RAD)
    reflex = ReflexLimits()
    world = _world(sc)
    r = execute(sc.trajectory, world, controller=controller, reflex=reflex)
    assert r.completed, r.detail
    assert r.peak_force_n < reflex.hand_force_n
    assert world.joint_position(sc.joint_name) >= OPEN_FRACTION_MIN * sc.pull_distance_m * np.cos(PULL_AXIS_ERROR_RAD)
    stiff = JointImpedanceController(ControllerGains(compliant_wn=STIFF_WN))
    r_stiff = execute(sc.trajectory, _world(sc), controller=stiff, reflex=reflex)
    assert not r_stiff.completed and r_stiff.reason == "contact_force"
    assert r_stiff.stage_names[r_stiff.stage[-1]] == "pull"


class FakeFranky:
    """A stand-in for the franky module: the API surface FrankyRobot uses, recording the calls."""

    class Duration:
        def __init__(self, s):
            self.s = s

        def to_sec(self):
            return self.s

    class _State:
        def __init__(self, q):
            self.q, self.dq = list(q), [0.0] * 7
            self.tau_ext_hat_filtered = [0.0] * 7
            self.O_F_ext_hat_K = [1.0, 2.0, 3.0, 0.0, 0.0, 0.0]
            self.time = FakeFranky.Duration(0.0)

    class SimpleTorqueMotion:
        def __init__(self, initial_torque=None, signal_timeout=0.05):
            self.torques, self.signal_timeout = [], signal_timeout

        def set_torque(self, tau):
            self.torques.append(np.array(tau))

    class TorqueStopMotion:
        pass

    def __init__(self, q0):
        fake = self

        class Robot:
            def __init__(self, host):
                self.host, self.moves, self.collision = host, [], None
                self.state = FakeFranky._State(q0)
                fake.robot = self

            def recover_from_errors(self):
                pass

            def set_collision_behavior(self, torque_thresholds, force_thresholds):
                self.collision = (np.array(torque_thresholds), np.array(force_thresholds))

            def move(self, motion, asynchronous=False):
                self.moves.append((motion, asynchronous))

        class Gripper:
            def __init__(self, host):
                self.width, self.commands = WIDTH_OPEN, []
                fake.gripper = self

            def move_async(self, width, speed):
                self.commands.append((width, speed))

        self.Robot, self.Gripper = Robot, Gripper


def test_franky_backend_against_a_fake_client(controller):
    from executor.franky_backend import HARDWARE_TORQUE_THRESHOLDS_NM, FrankyRobot

    T_world_base = np.eye(4)
    T_world_base[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]  # base turned 90 deg about z
    fake = FakeFranky(Q_HOME)
    robot = FrankyRobot("172.16.0.2", T_world_base, client=fake)
    tr = concat([("approach", hold(Q_HOME, 0.05), WIDTH_OPEN)], T_world_base)
    r = execute(tr, robot, controller=controller, settle_s=0.01,
                reflex=ReflexLimits(hand_force_n=100.0))  # the fake reports a constant 3.7 N
    assert r.completed, r.detail
    assert np.allclose(fake.robot.collision[0], HARDWARE_TORQUE_THRESHOLDS_NM)
    torque_motion, asynchronous = fake.robot.moves[0]
    assert isinstance(torque_motion, FakeFranky.SimpleTorqueMotion) and asynchronous
    assert len(torque_motion.torques) == len(r.t_s) and np.abs(np.array(torque_motion.torques)).max() < 1e-6
    assert isinstance(fake.robot.moves[-1][0], FakeFranky.TorqueStopMotion)  # stopped at the end
    assert fake.gripper.commands == [(WIDTH_OPEN, pytest.approx(0.1))]  # one gripper command, width unchanged
    assert np.allclose(robot.read_state().f_ext_n, [-2.0, 1.0, 3.0])  # base-frame force rotated to world
    robot.stop()  # idempotent
    assert sum(isinstance(m, FakeFranky.TorqueStopMotion) for m, _ in fake.robot.moves) == 1


def test_franky_backend_reports_a_missing_client(monkeypatch):
    import sys

    from executor.errors import RobotUnavailable
    from executor.franky_backend import FrankyRobot

    monkeypatch.setitem(sys.modules, "franky", None)  # import franky raises ImportError
    with pytest.raises(RobotUnavailable, match="franky-control"):
        FrankyRobot("172.16.0.2").connect()


def test_compliance_absorbs_a_grasp_point_error(controller):
    """Plan the grasp 1 cm below the bar: the closing fingers pull the compliant hand onto it."""
    sc = drawer_scenario(grasp_offset_world=(0.0, 0.0, -GRASP_ERROR_M))
    reflex = ReflexLimits()
    world = _world(sc)
    r = execute(sc.trajectory, world, controller=controller, reflex=reflex)
    assert r.completed, r.detail
    assert r.peak_force_n < reflex.hand_force_n
    assert world.joint_position(sc.joint_name) >= OPEN_FRACTION_MIN * sc.pull_distance_m


def test_time_optimal_move_tracks_under_the_torque_rate_limit(drawer, controller):
    """A ruckig move at 85 % of the Franka limits: the torque rate limit (1000 Nm/s) costs tracking
    accuracy but stays well inside the reflex bound; without it computed torque tracks to mrad."""
    q0 = drawer.trajectory.q[0]
    tr = concat([("approach", ruckig_move(q0, q0 + FREE_SPACE_DELTA, RUCKIG_LIMIT_SCALE), WIDTH_OPEN)],
                drawer.trajectory.T_world_base)
    r = execute(tr, _world(drawer), controller=controller)
    assert r.completed, r.detail
    assert r.max_tracking_error_rad < RUCKIG_TRACKING_TOL
    assert np.abs(np.diff(r.tau_cmd_nm, axis=0)).max() <= 1000.0 * DT + 1e-9
    free = JointImpedanceController(ControllerGains(tau_rate_max=np.inf))
    r_free = execute(tr, _world(drawer), controller=free)
    assert r_free.completed and r_free.max_tracking_error_rad < FREE_SPACE_TRACKING_TOL


def test_progress_bar_is_drawn_on_request(controller, capsys):
    tr = concat([("approach", hold(Q_HOME, 0.05), WIDTH_OPEN)], np.eye(4))
    r = execute(tr, FakeRobot(Q_HOME), controller=controller, settle_s=0.0, progress=True)
    assert r.completed and len(r.t_s) == len(tr)
    assert "execute" in capsys.readouterr().err
