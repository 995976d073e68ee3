"""Timing (toppra, ruckig) and the planning model's collision geometry, on small closed-form cases."""

import json
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from executor.ik import PlanningModel
from executor.obstacles import ObstacleBox, box_from_points

from executor.errors import LimitViolation, PlanningError
from executor.timing import (DT_S, MIN_WAYPOINT_STEP_RAD, TORQUE_RATE_SHARE, assemble, contain_spline,
                             drop_sharp_corners, dwell, joint_torques, point_to_point, thin_waypoints, time_path)
from executor.validate import validate_trajectory
from robots.limits import FRANKA_LIMITS
from robots.panda import Q_HOME, load_pinocchio

# One Pinocchio Panda for the module's tests (the planner builds its own: executor.planner.Planner).
pinocchio_model = lru_cache(maxsize=1)(load_pinocchio)
planning_model = lru_cache(maxsize=1)(PlanningModel)

SPEED_TOL = 1e-9
TCP_SPEED_TOL = 0.02  # sampled TCP speed over the cap, as a fraction of it


def test_point_to_point_is_jerk_limited_and_rests_at_both_ends():
    q1 = Q_HOME + np.array([0.5, -0.3, 0.2, 0.4, -0.5, 0.3, 1.0])
    seg = point_to_point(Q_HOME, q1)
    np.testing.assert_allclose(seg.q[0], Q_HOME)
    np.testing.assert_array_equal(seg.q[-1], q1)
    assert np.abs(seg.qd[[0, -1]]).max() < SPEED_TOL
    assert np.all(np.abs(seg.qd) <= FRANKA_LIMITS.dq_max + SPEED_TOL)
    assert np.all(np.abs(np.diff(seg.qdd, axis=0)) / DT_S <= FRANKA_LIMITS.dddq_max * 1.001)
    # Phase synchronisation: a straight line in joint space.
    u = (seg.q - Q_HOME) / (q1 - Q_HOME)
    assert np.ptp(u, axis=1).max() < 1e-6


# An outstretched arm swinging about joint 1: the case where Franka's own jerk limits ask ~14 kNm/s.
Q_REACH = np.array([-1.3, 0.6, 1.2, -1.2, -0.4, 2.2, 0.8])
DQ_SWING = np.array([1.2, -0.3, 0.4, -0.5, 0.2, 0.3, 0.1])
# The end of a rollout's retreat under an oven door: the wrist folded, joint 6 at 0.17 rad.
Q_FOLDED_WRIST = np.array([0.503, 1.46, 0.302, -1.951, -1.755, 0.169, 2.867])
RATE_TOL = 1.02  # sampled torque rate over the limit, as a fraction (finite differences)


@pytest.fixture
def pm():
    """The planning model (one cached instance, shared by the planner and every test), given back with no boxes
    and the floor at 0 whatever the test set, also when it fails."""
    model = planning_model()
    yield model
    model.set_obstacles([])


def _torque_rate(seg) -> np.ndarray:
    return np.abs(np.diff(joint_torques(pinocchio_model(), seg.q, seg.qd, seg.qdd), axis=0)) / DT_S


def test_point_to_point_keeps_the_torque_rate_with_the_model():
    q1 = Q_REACH + DQ_SWING
    fast = point_to_point(Q_REACH, q1)
    assert _torque_rate(fast).max() > 2 * FRANKA_LIMITS.tau_rate_max[0]  # Franka's jerk alone: far beyond
    seg = point_to_point(Q_REACH, q1, pin_model=pinocchio_model())
    np.testing.assert_array_equal(seg.q[-1], q1)
    rate = _torque_rate(seg)
    assert np.all(rate <= FRANKA_LIMITS.tau_rate_max * TORQUE_RATE_SHARE * 1.5)  # velocity terms use the rest
    assert len(seg) < 2.0 * len(fast)  # the jerk phases lengthen, the move stays about as quick


def test_validation_rejects_a_torque_rate_the_robot_cannot_follow():
    q1 = Q_REACH + DQ_SWING
    traj = assemble([("approach", point_to_point(Q_REACH, q1), (0.08, 0.08))], np.eye(4))
    with pytest.raises(LimitViolation, match="torque rate"):
        validate_trajectory(traj, pinocchio_model(), q_start=Q_REACH)
    ok = assemble([("approach", point_to_point(Q_REACH, q1, pin_model=pinocchio_model()), (0.08, 0.08))], np.eye(4))
    assert validate_trajectory(ok, pinocchio_model(), q_start=Q_REACH).ratios["torque_rate_fd"] <= RATE_TOL


def test_time_path_holds_the_limits_and_the_tcp_speed_cap():
    pin = pinocchio_model()
    s = np.linspace(0.0, 1.0, 40)[:, None]
    q = Q_HOME + s * np.array([0.6, 0.3, -0.2, 0.5, 0.3, -0.4, 0.8]) + 0.05 * np.sin(6 * s)
    seg = time_path(q, pin, max_tcp_speed_mps=0.2)
    np.testing.assert_allclose(seg.q[[0, -1]], q[[0, -1]])
    assert np.abs(seg.qd[[0, -1]]).max() < SPEED_TOL
    tcp = np.stack([pin.tcp_pose(x)[:3, 3] for x in seg.q[::5]])
    speed = np.linalg.norm(np.diff(tcp, axis=0), axis=1) / (5 * DT_S)
    assert speed.max() <= 0.2 * (1 + TCP_SPEED_TOL)
    traj = assemble([("pull", seg, (0.0, 0.0)), ("release", dwell(seg.q[-1], 0.2), (0.0, 0.08))], np.eye(4))
    report = validate_trajectory(traj, pin, q_start=q[0])
    assert max(report.ratios[k] for k in ("velocity", "acceleration", "torque")) <= 1.0


PULL_WITH_END_JITTER = Path(__file__).parent / "data" / "pull_with_end_jitter.json"
PULL_DURATION_MAX_S = 5.0  # 42 IK'd poses, 2.2 s timed; 944 s before the corner was dropped


def test_a_jitter_corner_at_the_end_does_not_stall_the_timing():
    """A demonstrated microwave pull whose last two short steps turn 60 deg (the hand settling)."""
    q = np.asarray(json.loads(PULL_WITH_END_JITTER.read_text())["q_rad"])
    thinned = thin_waypoints(q, MIN_WAYPOINT_STEP_RAD)
    kept = drop_sharp_corners(thinned)
    assert len(kept) == len(thinned) - 1 and np.array_equal(kept[-1], q[-1])  # only the corner goes
    seg = time_path(q, pinocchio_model())
    assert len(seg) * DT_S < PULL_DURATION_MAX_S
    np.testing.assert_allclose(seg.q[-1], q[-1])


PULL_TURNING_AT_LIMIT = Path(__file__).parent / "data" / "pull_turning_at_joint_limit.json"
SPLINE_OVERSHOOT_MIN_RAD = 0.005  # the plain spline leaves joint 2's limit by 0.010 rad on this path


def test_a_path_turning_back_at_a_joint_limit_is_timed_within_the_limits():
    """A dishwasher pull on which joint 2 turns back 0.035 rad inside its lower limit: a cubic spline through
    the waypoints overshoots the limit (validation refused the plan); the timed path stays inside."""
    import toppra as ta

    q = np.asarray(json.loads(PULL_TURNING_AT_LIMIT.read_text())["q_rad"])
    assert FRANKA_LIMITS.within_position_limits(q)
    kept = drop_sharp_corners(thin_waypoints(q, MIN_WAYPOINT_STEP_RAD))
    ss = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(kept, axis=0), axis=1))]
    plain = ta.SplineInterpolator(ss, kept)(np.linspace(0.0, ss[-1], 20000))
    assert (FRANKA_LIMITS.q_min - plain).max() > SPLINE_OVERSHOOT_MIN_RAD  # the case is still the case
    qw, _, _ = contain_spline(kept)
    assert len(qw) > len(kept)
    seg = time_path(q, pinocchio_model())
    assert np.all(seg.q >= FRANKA_LIMITS.q_min) and np.all(seg.q <= FRANKA_LIMITS.q_max)
    np.testing.assert_allclose(seg.q[-1], q[-1])


def test_contain_spline_refuses_a_waypoint_outside_the_limits():
    q = np.stack([Q_HOME, Q_HOME + 0.2, Q_HOME + 0.4])
    q[1, 1] = FRANKA_LIMITS.q_max[1] + 0.01
    with pytest.raises(PlanningError, match="outside the Franka position limits"):
        contain_spline(q)


def test_a_pose_the_few_tracking_steps_miss_gets_the_full_budget(pm):
    """A path that jumps 30 cm between two poses: 3 QP steps (velocity-limited) fall short, the rest converge."""
    from executor.ik import ITERATIONS_PER_POSE, POS_TOL_M, DiffIK

    pm.set_obstacles([])
    T0 = pinocchio_model().tcp_pose(Q_HOME)
    poses = np.repeat(T0[None], 5, axis=0)
    poses[2:, :3, 3] += [0.0, 0.25, -0.15]  # the jump, then two more poses there
    ik = DiffIK(pm, Q_HOME, collision=False)
    track = ik.track(Q_HOME, poses)
    assert track.pos_err_m[2] <= POS_TOL_M  # an interior pose: ITERATIONS_PER_POSE alone would not do
    assert track.steps > 2 * ITERATIONS_PER_POSE


def test_a_track_stops_at_a_pose_out_of_reach_and_fails_there(pm):
    """A pose 2 m off in the middle of a path: with stop_beyond the track ends there (every later pose given its
    configuration and error, fewer QP steps), and check_track names that pose whichever way it was tracked."""
    from executor.errors import IKFailed
    from executor.ik import POS_TOL_M, ROT_TOL_RAD, DiffIK, check_track

    pm.set_obstacles([])
    T0 = pinocchio_model().tcp_pose(Q_HOME)
    poses = np.repeat(T0[None], 8, axis=0)
    poses[:, 0, 3] += np.linspace(0.0, 0.07, 8)  # 1 cm apart: within reach of each other
    poses[4, :3, 3] += [2.0, 0.0, 0.0]  # out of every reach
    whole = DiffIK(pm, Q_HOME, collision=False).track(Q_HOME, poses)
    cut = DiffIK(pm, Q_HOME, collision=False).track(Q_HOME, poses, stop_beyond=(POS_TOL_M, ROT_TOL_RAD))
    assert np.all(whole.pos_err_m[5:] < whole.pos_err_m[4] - 0.5)  # tracked on: the arm heads back to the path
    assert cut.pos_err_m[4] > 1.0 and np.all(cut.pos_err_m[5:] == cut.pos_err_m[4])
    assert np.array_equal(cut.q[5:], np.repeat(cut.q[4][None], 3, axis=0))
    assert np.allclose(cut.q[:5], whole.q[:5]) and cut.steps < whole.steps
    for track in (whole, cut):
        with pytest.raises(IKFailed) as e:
            check_track(track, "pull")
        assert e.value.index == 4 and e.value.pos_err_m > 1.0


def test_planning_model_sees_a_box_around_a_link(pm):
    box = ObstacleBox("probe", np.eye(4), np.full(3, 0.05))
    box.T_world_box[:3, 3] = pinocchio_model().tcp_pose(Q_HOME)[:3, 3] - [0.25, 0.0, 0.0]  # on the wrist
    pm.set_obstacles([box])
    d, link, name = pm.clearance(Q_HOME)
    assert d < 0 and name == "probe" and link.startswith("panda_link")
    pm.set_obstacles([])
    assert pm.clearance(Q_HOME)[0] > 0.05  # only the floor is left, well below the arm


def test_an_open_finger_against_the_forearm_is_a_self_collision(pm):
    """With the wrist folded the open left finger meets link 5 (the simulated arm stopped on that contact at the
    end of a retreat, 77 N); closed or half open it clears it. A retreat ending there is refused, a pull there is
    not (the fingers are closed on the handle)."""
    from types import SimpleNamespace

    from executor.errors import CollisionError
    from executor.ik import SELF_CLEARANCE_M
    from executor.planner import _check_arm_clearance

    pm.set_obstacles([], floor_z_m=-0.25)  # the rollout's base stood on a 0.25 m column
    d_open, geom1, geom2 = pm.self_clearance(Q_FOLDED_WRIST, 0.08)
    assert d_open < SELF_CLEARANCE_M and {geom1.split("_")[1], geom2.split("_")[1]} == {"link5", "leftfinger"}
    assert pm.self_clearance(Q_FOLDED_WRIST, 0.04)[0] > SELF_CLEARANCE_M
    assert pm.self_clearance(Q_HOME, 0.08)[0] > SELF_CLEARANCE_M
    tip = SimpleNamespace(open_width_m=0.08)
    q = np.stack([Q_HOME, Q_FOLDED_WRIST])
    with pytest.raises(CollisionError) as refused:
        _check_arm_clearance(pm, q, [("pull", slice(0, 1)), ("retreat", slice(0, 2))], tip)
    assert refused.value.self_collision and refused.value.stage == "retreat" and "arm geom" in str(refused.value)
    _check_arm_clearance(pm, q, [("pull", slice(0, 2))], tip)


def test_a_path_with_a_link_in_the_floor_is_refused(pm):
    """The IK's collision limit keeps links off the floor where it can, not always (a short retreat under an oven
    door ended with link 6 3.5 mm into it): the planned path is checked against the floor too."""
    from types import SimpleNamespace

    from executor.errors import CollisionError
    from executor.planner import _check_arm_clearance

    pm.set_obstacles([], floor_z_m=-0.25)
    height = pm.floor_clearance(Q_FOLDED_WRIST)[0]
    assert 0.0 < height < 0.25
    pm.set_obstacles([], floor_z_m=-0.25 + height + 0.01)  # the floor 1 cm above the lowest link
    assert pm.floor_clearance(Q_FOLDED_WRIST)[0] < 0
    with pytest.raises(CollisionError) as refused:
        _check_arm_clearance(pm, Q_FOLDED_WRIST[None], [("pull", slice(0, 1))], SimpleNamespace(open_width_m=0.08))
    assert refused.value.pair[1] == "floor" and not refused.value.self_collision


def test_a_placed_arm_starts_in_the_first_pose_clear_of_the_furniture(pm):
    from executor.planner import START_POSES, clear_start

    front = ObstacleBox("cabinet", np.eye(4), np.array([0.1, 0.4, 0.4]))  # where Q_HOME's forearm and hand are
    front.T_world_box[:3, 3] = [0.45, 0.0, 0.5]
    pm.set_obstacles([front])
    assert pm.clearance(Q_HOME)[0] < 0
    q, blocked = clear_start(pm, START_POSES)
    assert blocked is None and q is START_POSES[1] and pm.clearance(q)[0] > 0  # turned away, a quarter turn
    wide = ObstacleBox("wall", np.eye(4), np.array([0.1, 3.0, 1.0]))  # in front and both sides: nothing is clear
    wide.T_world_box[:3, 3] = [0.45, 0.0, 0.5]
    side = [ObstacleBox(n, np.eye(4), np.array([3.0, 0.1, 1.0])) for n in ("left", "right")]
    side[0].T_world_box[:3, 3], side[1].T_world_box[:3, 3] = [0.0, 0.45, 0.5], [0.0, -0.45, 0.5]
    pm.set_obstacles([wide, *side])
    q, blocked = clear_start(pm, START_POSES)
    assert q is None and blocked is not None and blocked.stage == "start"


FACE_YAW_TOL_DEG = 2.0  # box axes vs the faces a scan saw


def test_box_fit_is_oriented_and_conservative():
    rng = np.random.default_rng(0)
    yaw = 0.4
    R = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    local = rng.uniform([-0.3, -0.2, 0.0], [0.3, 0.2, 0.9], (3000, 3))
    box = box_from_points("b", local @ R.T + [1.0, 2.0, 0.0], margin_m=0.0)
    np.testing.assert_allclose(np.sort(box.half_extents_m[:2]), [0.2, 0.3], atol=0.01)
    assert box.footprint_distance(np.array([[1.0, 2.0]]))[0] < 0
    assert box.footprint_distance(np.array([[3.0, 2.0]]))[0] == pytest.approx(2.0 - 0.3 * np.cos(yaw) - 0.2 * np.sin(yaw), abs=0.05)


def test_box_of_two_faces_seen_from_a_corner_keeps_their_directions():
    """A scan sees a fridge's front and one side: an L of points whose diagonal rectangle is about as
    small as the true one; the box must follow the faces (measured: a 43 deg box before)."""
    rng = np.random.default_rng(1)
    front = np.column_stack([rng.uniform(0.0, 0.70, 1500), rng.normal(0.0, 0.002, 1500), rng.uniform(0, 1.8, 1500)])
    side = np.column_stack([rng.normal(0.70, 0.002, 1000), rng.uniform(0.0, 0.65, 1000), rng.uniform(0, 1.8, 1000)])
    box = box_from_points("fridge", np.vstack([front, side]), margin_m=0.0)
    yaw = np.degrees(np.arctan2(box.T_world_box[1, 0], box.T_world_box[0, 0])) % 90.0
    assert min(yaw, 90.0 - yaw) < FACE_YAW_TOL_DEG
    np.testing.assert_allclose(np.sort(box.half_extents_m[:2]), [0.325, 0.35], atol=0.01)


def test_waypoints_of_a_hand_holding_still_are_thinned_before_timing():
    from executor.timing import MIN_WAYPOINT_STEP_RAD, thin_waypoints, time_path

    rng = np.random.default_rng(3)
    hold = Q_HOME + rng.normal(0.0, 0.003, (6, 7))  # millimetre jitter in changing directions at first contact
    sweep = Q_HOME + np.linspace(0.0, 1.0, 30)[:, None] * np.array([0.6, -0.3, 0.2, 0.4, -0.2, 0.3, 0.1])
    q = np.vstack([hold, sweep])
    thin = thin_waypoints(q, MIN_WAYPOINT_STEP_RAD)
    assert np.array_equal(thin[0], q[0]) and np.array_equal(thin[-1], q[-1])
    assert np.all(np.linalg.norm(np.diff(thin[:-1], axis=0), axis=1) >= MIN_WAYPOINT_STEP_RAD)
    seg = time_path(q, pinocchio_model(), max_tcp_speed_mps=None)
    np.testing.assert_allclose(seg.q[-1], q[-1])
    assert np.max(np.abs(seg.qdd) / FRANKA_LIMITS.ddq_max) <= 1.0


def test_arm_torques_match_the_full_model():
    import pinocchio as pin

    from executor.timing import inverse_dynamics
    from robots.panda import ARM_ARMATURE

    P = pinocchio_model()
    rng = np.random.default_rng(0)
    inv_dyn = inverse_dynamics(P)
    for _ in range(5):
        q, v, a = Q_HOME + rng.normal(0, 0.3, 7), rng.normal(0, 1, 7), rng.normal(0, 5, 7)
        full = pin.rnea(P.model, P.data, P.full_q(q), np.r_[v, 0, 0], np.r_[a, 0, 0])[:7] + ARM_ARMATURE * a
        np.testing.assert_allclose(inv_dyn(q, v, a), full, atol=1e-9)


def test_obstacle_boxes_take_their_orientation_in_the_planning_model(pm):
    import mujoco

    T = np.eye(4)
    c, s = np.cos(0.7), np.sin(0.7)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = [1.0, 2.0, 0.5]
    pm.set_obstacles([ObstacleBox("yawed", T, np.array([0.3, 0.2, 0.1]))])
    mujoco.mj_kinematics(pm.model, pm.data)
    g = pm.obstacle_geoms[0]
    np.testing.assert_allclose(pm.data.geom_xmat[g].reshape(3, 3), T[:3, :3], atol=1e-12)
    np.testing.assert_allclose(pm.data.geom_xpos[g], T[:3, 3], atol=1e-12)
