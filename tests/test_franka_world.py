"""Tests of FrankaSimWorld: the MuJoCo Panda behind RobotInterface (gravity by the robot, state, gripper,
stop, ground-truth accessors)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from artisg.errors import InputError
from artisg.sim.franka_world import (
    BRAKE_REST_SPEED,
    GRIPPER_SPEED_MAX,
    GRIPPER_WIDTH_MAX,
    FrankaSimWorld,
    RobotStateError,
)
from artisg.sim.scene import build_object_scene
from executor.robot_interface import JointCommand, RobotInterface
from robots.limits import FRANKA_LIMITS
from robots.panda import Q_HOME, SIM_TIMESTEP, load_pinocchio
from executor_scenarios import base_facing  # tests/ is on sys.path under pytest

SEED = 3
HOLD_DRIFT_TOL = 1e-4  # [rad] zero command for 1 s: gravity is compensated by the robot
FK_TOL = 1e-9  # [m] TCP vs Pinocchio
GRIPPER_CLOSED_TOL = 1e-3  # [m] fingers touching
GRIPPER_LAG_TOL = 2e-3  # [m] finger gap vs the rate-limited reference (servo lag)
ZERO = np.zeros(7)


@pytest.fixture(scope="module")
def scene():
    return build_object_scene("drawer", SEED)


@pytest.fixture(scope="module")
def T_world_base(scene):
    obj = scene.truth.objects[0]
    g = obj.elements[0].grasp_point_world
    return base_facing(g, -obj.joints[0].direction_world, 0.9)


def test_is_a_robot_interface(scene, T_world_base):
    world = FrankaSimWorld(scene, T_world_base)
    assert isinstance(world, RobotInterface)
    assert world.control_period_s == SIM_TIMESTEP == FRANKA_LIMITS.control_period
    assert world.model.opt.timestep == SIM_TIMESTEP


def test_scene_left_unchanged_and_objects_closed(scene, T_world_base):
    nbody = scene.model.nbody
    world = FrankaSimWorld(scene, T_world_base)
    assert scene.spec.body("panda/panda_link0") is None and scene.model.nbody == nbody
    for j in scene.truth.joints:
        assert world.joint_position(j.name) == pytest.approx(j.range[0])
    with pytest.raises(InputError, match="no articulated joint 'nope'.*drawer_0/"):
        world.joint_position("nope")
    with pytest.raises(InputError, match="panda_joint1"):  # robot joints are not articulated scene joints
        world.joint_position("panda/panda_joint1")


def test_gravity_is_compensated_by_the_robot(scene, T_world_base):
    world = FrankaSimWorld(scene, T_world_base, q_start=Q_HOME)
    state = world.connect()
    assert np.array_equal(state.q, Q_HOME) and state.t_s == 0.0
    for _ in range(1000):
        state = world.send_command(JointCommand(ZERO, GRIPPER_WIDTH_MAX))
    assert state.t_s == pytest.approx(1.0)
    assert np.abs(state.q - Q_HOME).max() < HOLD_DRIFT_TOL
    assert world.robot_contacts() == []  # base on the floor, arm clear of the room and the chest
    assert np.all(state.tau_ext_nm == 0.0) and np.all(state.f_ext_n == 0.0)


def test_tcp_pose_matches_pinocchio(scene, T_world_base):
    rng = np.random.default_rng(SEED)
    q = Q_HOME + rng.uniform(-0.3, 0.3, 7)
    world = FrankaSimWorld(scene, T_world_base, q_start=q)
    T = T_world_base @ load_pinocchio().tcp_pose(q)
    assert np.abs(world.tcp_pose_world() - T).max() < FK_TOL


def test_gripper_closes_at_its_speed_and_reports_width(scene, T_world_base):
    world = FrankaSimWorld(scene, T_world_base)
    state = world.connect()
    assert state.gripper_width_m == pytest.approx(GRIPPER_WIDTH_MAX)
    for _ in range(200):
        state = world.send_command(JointCommand(ZERO, 0.0))
    expected = GRIPPER_WIDTH_MAX - GRIPPER_SPEED_MAX * 0.2  # rate limited like the Franka Hand
    assert abs(state.gripper_width_m - expected) < GRIPPER_LAG_TOL
    for _ in range(800):
        state = world.send_command(JointCommand(ZERO, 0.0))
    assert state.gripper_width_m < GRIPPER_CLOSED_TOL


def test_torque_is_clipped_at_franka_limits(scene, T_world_base):
    world = FrankaSimWorld(scene, T_world_base)
    world.connect()
    world.send_command(JointCommand(np.full(7, 1e4), GRIPPER_WIDTH_MAX))
    arm = world.indices.arm_dof
    # gravity compensation is routed through the motors: the sum is clipped too
    assert np.all(np.abs(world.data.qfrc_actuator[arm]) <= FRANKA_LIMITS.tau_max + 1e-9)


def test_command_order_and_stop(scene, T_world_base):
    world = FrankaSimWorld(scene, T_world_base)
    with pytest.raises(RobotStateError, match="connect"):
        world.send_command(JointCommand(ZERO, GRIPPER_WIDTH_MAX))
    world.connect()
    with pytest.raises(InputError, match="7 finite"):
        world.send_command(JointCommand(np.full(7, np.nan), GRIPPER_WIDTH_MAX))
    push = np.array([8.0, 0, 0, 0, 0, 0, 0])
    for _ in range(200):
        state = world.send_command(JointCommand(push, GRIPPER_WIDTH_MAX))
    assert abs(state.qd[0]) > 0.1  # it moves
    world.stop()
    assert np.abs(world.read_state().qd).max() < BRAKE_REST_SPEED  # braked to rest
    world.stop()  # idempotent
    with pytest.raises(RobotStateError, match="connect"):
        world.send_command(JointCommand(ZERO, GRIPPER_WIDTH_MAX))
    world.connect()
    world.send_command(JointCommand(ZERO, GRIPPER_WIDTH_MAX))


def test_rejects_bad_arguments(scene, T_world_base):
    with pytest.raises(InputError, match="outside the Franka joint limits"):
        FrankaSimWorld(scene, T_world_base, q_start=np.full(7, 3.5))
    with pytest.raises(InputError, match="gripper width"):
        FrankaSimWorld(scene, T_world_base, gripper_width_m=0.2)
    with pytest.raises(InputError, match="timestep"):
        FrankaSimWorld(scene, T_world_base, timestep_s=0.01)
    with pytest.raises(InputError, match="4x4"):
        FrankaSimWorld(scene, np.eye(3))


def test_state_is_proprioception_copies(scene, T_world_base):
    world = FrankaSimWorld(scene, T_world_base)
    state = world.connect()
    state.q[:] = 0.0  # the caller cannot reach into the simulation through the state
    assert np.array_equal(world.read_state().q, Q_HOME)
    assert mujoco.mj_name2id(world.model, mujoco.mjtObj.mjOBJ_SITE, "panda/tcp") >= 0
