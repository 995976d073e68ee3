"""Two stances of a mobile base: the path split, the open door as an obstacle, the drive, the simulated base's
move, joined reports, and a kitchen fridge that no single stance opens."""

from __future__ import annotations

import math

import numpy as np
import pytest

from artisg.errors import InputError
from executor.obstacles import ObstacleBox
from executor.retarget import path_span
from executor.stances import concat_reports, drive_clearance, drive_poses
from executor_scenarios import concat as concat_segments, quick_rollout_memory
from robots.panda import Q_HOME

POSE_TOL = 1e-9
CARRY_TOL_M = 1e-6  # the held arm rides with the base: its TCP moves by the base's motion
SUCCESS_FRACTION_MIN = 0.8
FORCE_MAX_N = 30.0
# Rollout case 43 (kitchen seed 177): a fridge door demonstrated to 91 deg, whose every single-stance base in
# reach stands in the door's sweep (docs/results.md).
FRIDGE_CASE = 43


def _line(n: int = 21) -> np.ndarray:
    T = np.repeat(np.eye(4)[None], n, axis=0)
    T[:, 0, 3] = np.linspace(0.0, 1.0, n)
    return T


def test_path_spans_share_their_boundary_pose():
    T = _line()
    first, second = path_span(T, 0.0, 0.5), path_span(T, 0.5, 1.0)
    assert np.allclose(first[-1], second[0], atol=POSE_TOL)
    assert np.allclose(first[0], T[0]) and np.allclose(second[-1], T[-1])
    assert len(path_span(T, 0.0, 1.0)) == len(T)
    assert len(first) + len(second) == len(T) + 1
    for bad in ((0.5, 0.5), (-0.1, 0.5), (0.2, 1.1)):
        with pytest.raises(InputError, match="path span"):
            path_span(T, *bad)


def _yaw_pose(x: float, y: float, yaw: float, z: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[:2, :2] = [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]
    T[:3, 3] = [x, y, z]
    return T


def test_the_drive_turns_the_short_way_and_ends_where_asked():
    a, b = _yaw_pose(0, 0, math.radians(170)), _yaw_pose(1.0, 0.5, math.radians(-170), 0.25)
    poses = drive_poses(a, b)
    assert np.allclose(poses[0], a) and np.allclose(poses[-1], b)
    yaws = np.unwrap(np.arctan2(poses[:, 1, 0], poses[:, 0, 0]))
    assert abs(yaws[-1] - yaws[0] - math.radians(20)) < 1e-9  # through 180, not back through 0
    assert np.all(np.linalg.norm(np.diff(poses[:, :2, 3], axis=0), axis=1) <= 0.02 + 1e-12)


def test_a_drive_through_a_box_is_refused_and_one_beside_it_is_not():
    box = ObstacleBox("leaf", _yaw_pose(1.0, 0.0, 0.0, 0.9), np.array([0.05, 0.4, 0.9]))
    clearance, what = drive_clearance([box], _yaw_pose(0, 0, 0), _yaw_pose(2.0, 0, 0), Q_HOME)
    assert clearance < 0 and "leaf" in what
    clearance, _ = drive_clearance([box], _yaw_pose(0, -1.2, 0), _yaw_pose(2.0, -1.2, 0), Q_HOME)
    assert clearance > 0


def test_joined_reports_add_up():
    from executor_scenarios import drawer_scenario, hold

    from artisg.sim.franka_world import FrankaSimWorld
    from executor.execute import execute

    drawer = drawer_scenario()
    T_base, q0 = drawer.trajectory.T_world_base, drawer.trajectory.q[0]
    still = concat_segments([("approach", hold(q0, 0.2), 0.08)], T_base)
    world = FrankaSimWorld(drawer.scene, T_base, q_start=q0)
    reports = [execute(still, world, settle_s=0.0) for _ in range(2)]
    joined = concat_reports(reports)
    assert joined.completed and len(joined.t_s) == 2 * len(still) and joined.parts == tuple(reports)
    assert math.isclose(joined.sim_time_s, sum(r.sim_time_s for r in reports))
    assert np.all(np.diff(joined.t_s) > 0)  # one robot clock across the stances
    with pytest.raises(InputError, match="no execution reports"):
        concat_reports([])


def test_the_mobile_base_carries_the_held_arm_and_its_column():
    from artisg.sim.franka_world import FrankaSimWorld, RobotStateError
    from artisg.sim.scene import build_object_scene

    scene = build_object_scene("drawer", 0)
    a, b = _yaw_pose(-1.5, 0.0, 0.0, 0.25), _yaw_pose(-1.2, 0.6, 0.6, 0.5)
    bolted = FrankaSimWorld(scene, a)
    bolted.connect()
    with pytest.raises(RobotStateError, match="mobile_base=True"):
        bolted.move_base(b)
    world = FrankaSimWorld(scene, a, mobile_base=True)
    with pytest.raises(RobotStateError, match="connect"):
        world.move_base(b)
    start = world.connect()
    tcp0 = world.tcp_pose_world()
    state = world.move_base(b)
    assert np.allclose(world.tcp_pose_world(), b @ np.linalg.inv(a) @ tcp0, atol=CARRY_TOL_M)
    assert np.abs(state.q - start.q).max() < CARRY_TOL_M and state.t_s > start.t_s
    g = world.model.geom("robot/pedestal").id
    assert abs(world.data.geom_xpos[g][2] - 0.25) < 1e-9 and abs(world.model.geom_size[g][2] - 0.25) < 1e-9
    tilted = b.copy()
    tilted[:3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]
    with pytest.raises(InputError, match="world z only"):
        world.move_base(tilted)


@pytest.fixture(scope="module")
def fridge_memory():
    return quick_rollout_memory(FRIDGE_CASE)


def test_a_fridge_door_no_single_stance_reaches_opens_from_two(fridge_memory):
    from artisg.eval.open_eval import run_open
    from executor.errors import Unreachable
    from executor.planner import plan_open

    case, scene, graph = fridge_memory
    truth = {e.id: e for e in scene.truth.elements}[case.element_id]
    el = min((e for e in graph.elements.values() if e.trajectory is not None),
             key=lambda e: float(np.linalg.norm(e.centroid - truth.grasp_point_world)))
    with pytest.raises(Unreachable):
        plan_open(graph, case.target, method="memory", element_id=el.id)
    result = run_open(scene, graph, case.target, method="memory", seed=0, intended_element=truth)
    assert result.stances == 2, result.reason
    assert result.success, result.reason
    assert result.opening_fraction >= SUCCESS_FRACTION_MIN and result.peak_force_n < FORCE_MAX_N
    plan = result.plan
    assert [s[0] for s in plan.stances[0].trajectory.stage_spans()][-1] in ("stow", "retreat")
    assert np.allclose(plan.stances[1].trajectory.q[0], plan.stances[0].trajectory.q[-1])
    assert plan.drive_clearance_m >= 0
    assert result.as_dict()["stances"] == 2


def test_both_stances_are_recorded_on_one_timeline(fridge_memory, tmp_path):
    from artisg.eval.open_eval import run_open
    from artisg.recording import Recorder
    from artisg.recording.execution import record_open
    from artisg.recording import SIM_TIME
    from artisg.recording.readback import component_rows

    case, scene, graph = fridge_memory
    truth = {e.id: e for e in scene.truth.elements}[case.element_id]
    result = run_open(scene, graph, case.target, method="memory", seed=0, intended_element=truth)
    report = result.report
    assert len(report.parts) == 2 and report.joint_opening.shape == report.t_s.shape
    assert all(p.joint_opening.shape == p.t_s.shape for p in report.parts)
    path = tmp_path / "o.rrd"
    with Recorder.to_file(path, "test") as rec:
        record_open(rec, result.plan, report, result.as_dict())
    key = "Transform3D:translation"
    first = component_rows(path, "/world/robot/panda_link7", key, SIM_TIME)
    second = component_rows(path, "/world/robot_stance2/panda_link7", key, SIM_TIME)
    assert first and second and max(first) < min(second)  # the second stance continues the first's timeline


def test_a_bolted_arm_refuses_a_two_stance_plan_before_moving(fridge_memory):
    from artisg.sim.franka_world import FrankaSimWorld
    from executor.errors import Unreachable
    from executor.planner import LAST_RESORT_FRACTIONS
    from executor.stances import execute_stances, plan_open_in_stances

    case, scene, graph = fridge_memory
    plan = plan_open_in_stances(graph, case.target, method="memory", seed=0)
    assert len(plan.stances) == 2
    bolted = FrankaSimWorld(scene, plan.first.T_world_base, q_start=plan.first.trajectory.q[0])
    with pytest.raises(InputError, match="mobile base"):
        execute_stances(plan, bolted)
    assert bolted.data.time == 0.0  # nothing moved
    # A bolted arm plans one stance only: the part of the opening it reaches (a last-resort fraction), or none.
    try:
        bolted_plan = plan_open_in_stances(graph, case.target, method="memory", seed=0, splits=())
    except Unreachable:
        return
    assert len(bolted_plan.stances) == 1
    assert bolted_plan.opening_fraction in LAST_RESORT_FRACTIONS
