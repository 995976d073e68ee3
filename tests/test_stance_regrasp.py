"""The second stance of a mobile base starts where the arm is once it has settled (issue 19).

A two-stance fridge opening failed at its second stance: "start_mismatch: robot is 0.0384 rad from the trajectory
start (tolerance 0.01) moving at 0.0672 rad/s", after the first stance had pulled 49 %: the second stance's
trajectory, planned beforehand from the first stance's stow pose, started at once after the drive, against an arm
that still swung. Here the drive is made to leave the arm so (the issue's offset and speed, in seeded random
directions); the executor holds it to rest, reads its joints and re-plans the second stance from them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np
import pytest

from artisg.sim.franka_world import FrankaSimWorld
from executor.execute import START_SPEED_TOLERANCE, START_TOLERANCE_RAD
from executor.joint_trajectory import JointTrajectory
from executor_scenarios import WIDTH_OPEN, concat, hold, joint_move, quick_rollout_memory
from robots.panda import Q_HOME

# What the issue's second stance met after the drive [rad, rad/s] (per joint, the largest).
ISSUE_OFFSET_RAD = 0.0384
ISSUE_SPEED_RAD_S = 0.0672
DISTURB_SEED = 19  # the directions of the offset and the swing
TRACK_TOL_RAD = 1e-9  # a re-planned trajectory starts at the measured joints (plan_open's q_start)
HELD_DRIFT_RAD = 5e-3  # the hold brings a swinging arm to rest within this of where it began
SUCCESS_FRACTION_MIN = 0.8
FORCE_MAX_N = 30.0
# Rollout case 43 (kitchen seed 177, refrigerator_0/handle_0): a fridge door no single stance opens
# (tests/test_stances.py); its two-stance plan is the one disturbed here.
FRIDGE_CASE = 43


def disturb(world: FrankaSimWorld, rng: np.random.Generator, offset_rad: float = ISSUE_OFFSET_RAD,
            speed_rad_s: float = ISSUE_SPEED_RAD_S) -> None:
    """Leave the arm `offset_rad` off (largest joint) and swinging at `speed_rad_s` (largest joint), in random
    directions: what a drive that brushed something, or an arm swinging on its hold, leaves behind."""
    dq = rng.uniform(-1.0, 1.0, 7)
    qd = rng.uniform(-1.0, 1.0, 7)
    world.data.qpos[world.indices.arm_qpos] += dq * (offset_rad / np.abs(dq).max())
    world.data.qvel[world.indices.arm_dof] = qd * (speed_rad_s / np.abs(qd).max())
    mujoco.mj_forward(world.model, world.data)


class UnsettledDrive(FrankaSimWorld):
    """A mobile-base world whose drive leaves the arm displaced and moving (disturb) each time it ends."""

    def __init__(self, *args, offset_rad: float = ISSUE_OFFSET_RAD, speed_rad_s: float = ISSUE_SPEED_RAD_S,
                 **kwargs):
        super().__init__(*args, mobile_base=True, **kwargs)
        self._rng = np.random.default_rng(DISTURB_SEED)
        self._offset, self._speed = offset_rad, speed_rad_s
        self.drives = 0

    def move_base(self, T_world_base):
        super().move_base(T_world_base)
        disturb(self, self._rng, self._offset, self._speed)
        self.drives += 1
        return self.read_state()


@dataclass(frozen=True)
class _Stance:
    """What execute_stances reads of a stance's plan (executor.planner.OpenPlan's trajectory and base)."""

    trajectory: JointTrajectory
    T_world_base: np.ndarray


def _base(x: float, y: float, yaw: float) -> np.ndarray:
    T = np.eye(4)
    T[:2, :2] = [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]
    T[:2, 3] = [x, y]
    return T


Q_GOAL = Q_HOME + np.array([0.3, -0.2, 0.2, 0.3, -0.2, 0.2, 0.3])  # [rad] where the second stance moves to
# Facing the drawer chest from 0.9 m (nothing in reach), then 0.3 m to the side, turned 0.2 rad
T_FIRST, T_SECOND = _base(0.0, 0.0, math.pi / 2), _base(0.3, 0.0, math.pi / 2 - 0.2)


def _second(q_start: np.ndarray, T_world_base: np.ndarray) -> _Stance:
    return _Stance(concat([("approach", joint_move(q_start, Q_GOAL, 0.6), WIDTH_OPEN)], T_world_base), T_world_base)


def _plan(replan=None):
    from executor.stances import StancePlan

    first = _Stance(concat([("approach", hold(Q_HOME, 0.2), WIDTH_OPEN)], T_FIRST), T_FIRST)
    return StancePlan((first, _second(Q_HOME, T_SECOND)), 0.5, 1.0, replan)


@pytest.fixture(scope="module")
def drawer_scene():
    from artisg.sim.scene import build_object_scene

    return build_object_scene("drawer", 0)


def test_an_arm_left_swinging_is_held_to_rest_where_it_is(drawer_scene):
    from executor.execute import REST_TIMEOUT_S, hold_until_rest

    world = FrankaSimWorld(drawer_scene, T_FIRST, mobile_base=True)
    world.connect()
    disturb(world, np.random.default_rng(DISTURB_SEED))
    start = world.read_state()
    assert np.abs(start.qd).max() > START_SPEED_TOLERANCE  # execute() would refuse this start
    rest = hold_until_rest(world)
    assert rest.completed, rest.detail
    assert 0 < rest.sim_time_s < REST_TIMEOUT_S and rest.n_samples == 0
    assert set(rest.stage_names[i] for i in rest.stage) == {"settle"}
    now = world.read_state()
    assert np.abs(now.qd).max() < START_SPEED_TOLERANCE
    assert np.abs(now.q - start.q).max() < HELD_DRIFT_RAD  # held where it was, not pulled to a plan


def test_a_hold_that_never_rests_gives_up_in_robot_time(drawer_scene):
    from executor.execute import hold_until_rest

    world = FrankaSimWorld(drawer_scene, T_FIRST, mobile_base=True)
    world.connect()
    disturb(world, np.random.default_rng(DISTURB_SEED))
    timeout_s = 0.05  # far too short for the swing to die out
    rest = hold_until_rest(world, timeout_s=timeout_s, rest_speed_rad_s=1e-9)
    assert not rest.completed and rest.reason == "start_mismatch" and "did not come to rest" in rest.detail
    assert math.isclose(rest.sim_time_s, timeout_s, rel_tol=1e-9)


def test_the_second_stance_is_replanned_from_the_arm_at_rest(drawer_scene):
    """The old code ran the second stance at once after the drive: start_mismatch."""
    from executor.stances import execute_stances

    calls = []

    def replan(k, q_measured, T_world_base):
        calls.append((k, np.array(q_measured), np.array(T_world_base)))
        return _second(q_measured, T_world_base)

    world = UnsettledDrive(drawer_scene, T_FIRST, q_start=Q_HOME)
    report = execute_stances(_plan(replan), world)
    assert world.drives == 1
    assert report.completed, f"{report.reason}: {report.detail}"
    assert len(report.parts) == 2
    (k, q_measured, T_at), = calls
    assert k == 1 and np.allclose(T_at, T_SECOND)
    second = report.parts[1]
    # the first rows are the hold (stage "settle"), then the re-planned trajectory, which starts at rest where
    # the arm rested: further from the old plan's start than the start tolerance
    stages = [second.stage_names[i] for i in second.stage]
    assert stages[0] == "settle" and "approach" in stages
    assert np.abs(second.trajectory.q[0] - q_measured).max() <= TRACK_TOL_RAD
    assert np.abs(q_measured - Q_HOME).max() > START_TOLERANCE_RAD
    assert np.abs(world.read_state().q - Q_GOAL).max() < START_TOLERANCE_RAD
    assert np.all(np.diff(report.t_s) > 0)


def test_a_small_swing_waits_for_rest_and_keeps_the_plan(drawer_scene):
    from executor.stances import execute_stances

    def replan(k, q_measured, T_world_base):
        raise AssertionError("an arm at rest within the start tolerance needs no re-plan")

    world = UnsettledDrive(drawer_scene, T_FIRST, q_start=Q_HOME, offset_rad=0.2 * START_TOLERANCE_RAD)
    plan = _plan(replan)
    report = execute_stances(plan, world)
    assert report.completed, f"{report.reason}: {report.detail}"
    assert report.parts[1].trajectory is plan.stances[1].trajectory


def test_without_a_replanner_the_stance_refuses_and_says_why(drawer_scene):
    from executor.stances import execute_stances

    world = UnsettledDrive(drawer_scene, T_FIRST, q_start=Q_HOME)
    report = execute_stances(_plan(None), world)
    assert not report.completed and report.reason == "start_mismatch"
    assert "cannot be re-planned" in report.detail
    # refused at rest, not against a moving arm
    assert "moving at 0.00" in report.detail


@pytest.fixture(scope="module")
def fridge():
    return quick_rollout_memory(FRIDGE_CASE)


def test_a_fridge_opens_when_the_drive_leaves_the_arm_swinging(fridge, monkeypatch):
    """The issue's failure on a development case: the arm off by 0.0384 rad and moving at 0.0672 rad/s when the
    second stance begins. Before the fix: start_mismatch after the first stance's pull."""
    from artisg.eval.open_eval import run_open

    case, scene, graph = fridge
    truth = {e.id: e for e in scene.truth.elements}[case.element_id]
    el = min((e for e in graph.elements.values() if e.trajectory is not None),
             key=lambda e: float(np.linalg.norm(e.centroid - truth.grasp_point_world)))
    rng = np.random.default_rng(DISTURB_SEED)
    drive = FrankaSimWorld.move_base
    left = []

    def unsettled(world, T_world_base):
        drive(world, T_world_base)
        disturb(world, rng)
        left.append(world.read_state())
        return left[-1]

    monkeypatch.setattr(FrankaSimWorld, "move_base", unsettled)
    result = run_open(scene, graph, case.target, method="memory", seed=0, intended_element=truth, element_id=el.id)
    assert result.stances == 2 and len(left) == 1, result.reason  # planned from two stances, driven once
    assert result.success, result.reason
    assert result.opening_fraction >= SUCCESS_FRACTION_MIN and result.peak_force_n < FORCE_MAX_N
    planned = result.plan.stances[1].trajectory
    ran = result.report.parts[1].trajectory
    assert np.abs(left[0].q - planned.q[0]).max() > START_TOLERANCE_RAD  # the old plan could not start
    assert ran is not planned and np.abs(ran.q[0] - planned.q[0]).max() > START_TOLERANCE_RAD
    assert np.allclose(ran.T_world_base, planned.T_world_base)  # re-planned at the base it drove to
