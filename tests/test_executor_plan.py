"""The executor's planning half: retrieval, retargeting, placement, IK, timing and validation on synthetic graphs."""

import dataclasses
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from test_executor_plan_scenes import kitchen, lone_cabinet  # noqa: E402

from artisg.errors import ArtisgError  # noqa: E402
from artisg.memory import ElementNode  # noqa: E402
from executor.errors import AmbiguousTarget, LimitViolation, TargetNotFound, Unreachable  # noqa: E402
from executor.joint_trajectory import STAGES, JointTrajectory  # noqa: E402
from executor.obstacles import obstacle_boxes  # noqa: E402
from executor.placement import BASE_RADIUS_M  # noqa: E402
from executor.planner import PlannerConfig, plan_open  # noqa: E402

from executor.retarget import (  # noqa: E402
    PATH_SPACING_M, T_TIP_TCP, build_tip_path, demonstrated_pull, path_from_articulation, pull_path, truncate_path)
from executor.retrieve import retrieve_element  # noqa: E402
from executor.validate import validate_trajectory  # noqa: E402
from robots.limits import FRANKA_LIMITS  # noqa: E402
from robots.panda import Q_HOME, load_pinocchio  # noqa: E402

# One Pinocchio Panda for the module's tests (the planner builds its own: executor.planner.Planner).
pinocchio_model = lru_cache(maxsize=1)(load_pinocchio)

POS_TOL_M = 0.005  # IK TCP position error along the path (Pinocchio)
ROT_TOL_RAD = np.deg2rad(3.0)
TRACK_TOL_M = 0.005  # timed TCP vs the tip path during the pull
DEMO_TOL_M = 0.003  # smoothed demonstration vs the true arc
SEED = 0


@pytest.fixture(scope="module")
def cabinet():
    return lone_cabinet(SEED)


@pytest.fixture(scope="module")
def kitchen_graph():
    return kitchen(SEED)


@pytest.fixture(scope="module")
def memory_plan(cabinet):
    return plan_open(cabinet, "open the cabinet", method="memory", seed=SEED)


def _tcp_world(plan, q):
    pin = pinocchio_model()
    return np.stack([plan.T_world_base @ pin.tcp_pose(x) for x in np.atleast_2d(q)])


def _distance_to_polyline(p, pts):
    a, b = pts[:-1], pts[1:]
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12), 0, 1)
    return float(np.min(np.linalg.norm(a + t[:, None] * ab - p, axis=1)))


# --------------------------------------------------------------------------- retrieval

@pytest.mark.parametrize("target, element", [
    ("microwave", "microwave_0/handle_0"),
    ("open the fridge", "refrigerator_0/handle_0"),
    ("the left cabinet door", "cabinet_1/handle_0"),
    ("the right cabinet door", "cabinet_0/handle_0"),
    ("open the drawer", "drawer_0/handle_0"),
])
def test_targets_resolve_to_one_element(kitchen_graph, target, element):
    assert retrieve_element(kitchen_graph, target).element_id == element


def test_ambiguous_target_is_reported_with_the_candidates(kitchen_graph):
    with pytest.raises(AmbiguousTarget) as e:
        retrieve_element(kitchen_graph, "open the cabinet")
    assert {c[0] for c in e.value.candidates} == {"cabinet_0/handle_0", "cabinet_1/handle_0"}
    assert isinstance(e.value, ArtisgError)


def test_unknown_target_is_no_match(kitchen_graph):
    with pytest.raises(TargetNotFound) as e:
        retrieve_element(kitchen_graph, "the toaster")
    assert e.value.best_score < e.value.threshold


def test_memory_needs_a_demonstrated_element():
    g = kitchen(SEED, demonstrated=False)
    with pytest.raises(TargetNotFound, match="trajectory"):
        retrieve_element(g, "microwave", method="memory")
    assert retrieve_element(g, "microwave", method="static").element_id == "microwave_0/handle_0"


def test_an_undemonstrated_target_is_not_swapped_for_another_object():
    g = kitchen(SEED)
    g.elements["microwave_0/handle_0"].trajectory = None
    with pytest.raises(TargetNotFound, match="microwave_0/handle_0"):
        retrieve_element(g, "microwave", method="memory")


def test_the_demonstrated_element_of_an_object_is_preferred():
    g = kitchen(SEED)
    handle = g.elements["microwave_0/handle_0"]
    g.add_element(ElementNode("microwave_0/knob_0", "knob", "microwave_0", feature=handle.feature,
                              points=handle.points + [0.0, -0.1, 0.0]))
    assert retrieve_element(g, "microwave", method="memory").element_id == "microwave_0/handle_0"
    # Without the demonstration both are candidates; the handle is known to open, the bare knob is not.
    assert retrieve_element(g, "microwave", method="static").element_id == "microwave_0/handle_0"


# --------------------------------------------------------------------------- retargeting

def test_tip_to_tcp_correspondence_keeps_the_hand_upright():
    # tcp z = tip z (approach), tcp y along the finger axis (tip x), tcp x = tip y (up).
    R = T_TIP_TCP[:3, :3]
    np.testing.assert_allclose(R[:, 2], [0, 0, 1])
    assert abs(R[:, 1] @ [1, 0, 0]) == pytest.approx(1.0)
    np.testing.assert_allclose(R[:, 0], [0, 1, 0])
    np.testing.assert_allclose(T_TIP_TCP[:3, 3], 0)
    # An upright UMI (tip y = world z) maps to a TCP whose x is up, as at Q_HOME (TCP x = base z there).
    T_home = pinocchio_model().tcp_pose(Q_HOME)
    assert T_home[:3, 0] @ [0, 0, 1] == pytest.approx(1.0, abs=1e-6)


def test_demonstration_is_smoothed_resampled_and_ignores_bad_poses(cabinet):
    el = cabinet.elements["cabinet_0/handle_0"]
    pull = demonstrated_pull(el.trajectory)
    art = el.articulation
    r = pull[:, :3, 3] - art.axis_point
    radial = np.linalg.norm(r[:, :2], axis=1)
    r0 = np.linalg.norm((el.trajectory.positions[0] - art.axis_point)[:2])
    assert np.max(np.abs(radial - r0)) < DEMO_TOL_M  # low-quality outliers (3 cm) do not pull the path off the arc
    steps = np.linalg.norm(np.diff(pull[:, :3, 3], axis=0), axis=1)
    assert steps.max() < 1.2 * PATH_SPACING_M
    assert np.linalg.norm(pull[0, :3, 3] - el.trajectory.positions[0]) < DEMO_TOL_M


def test_poorly_tracked_demonstrations_still_give_a_path(cabinet):
    el = cabinet.elements["cabinet_0/handle_0"]
    tr = el.trajectory
    dim = dataclasses.replace(tr, quality=tr.quality * 0.05)  # real tracks: mean quality ~0.05
    np.testing.assert_allclose(demonstrated_pull(dim)[:, :3, 3], demonstrated_pull(tr)[:, :3, 3], atol=1e-3)


def test_truncated_path_keeps_the_start_and_a_fraction_of_the_arc(cabinet):
    el = cabinet.elements["cabinet_0/handle_0"]
    arc = path_from_articulation(el.articulation, el.trajectory.positions[0], [1, 0, 0], 1.0)
    part = truncate_path(arc, 0.5)
    np.testing.assert_array_equal(part[0], arc[0])
    turned = np.arccos(np.clip(part[-1, :3, 2] @ arc[0, :3, 2], -1, 1))
    assert turned == pytest.approx(0.5, abs=0.03)


def test_generated_paths_follow_the_articulation(cabinet):
    el = cabinet.elements["cabinet_0/handle_0"]
    art = el.articulation
    g = el.trajectory.positions[0]
    arc = path_from_articulation(art, g, [1, 0, 0], 1.0)
    r = arc[:, :3, 3] - art.axis_point
    np.testing.assert_allclose(np.linalg.norm(r[:, :2], axis=1), np.linalg.norm((g - art.axis_point)[:2]), atol=1e-9)
    np.testing.assert_allclose(arc[-1, :3, 2], [np.cos(1.0), np.sin(1.0), 0], atol=1e-9)  # the tip turns with the door
    line = pull_path(g, [1, 0, 0], 0.3)
    np.testing.assert_allclose(line[-1, :3, 3], g - [0.3, 0, 0], atol=1e-12)
    tip = build_tip_path(line)
    np.testing.assert_allclose(tip.pregrasp[0, :3, 3], g - [0.1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(tip.retreat[-1, :3, 3], g - [0.4, 0, 0], atol=1e-12)


# --------------------------------------------------------------------------- the whole plan

def test_memory_plan_tracks_the_demonstration_within_tolerance(memory_plan):
    p = memory_plan
    assert p.element_id == "cabinet_0/handle_0" and p.method == "memory"
    assert p.check.max_pos_err_m < POS_TOL_M
    assert p.check.max_rot_err_rad < ROT_TOL_RAD
    assert p.check.min_limit_margin_rad > 0.0
    # The timed pull stage follows the tip path (TCP = tip at the origin).
    traj = p.trajectory
    (_, a, b), = [s for s in traj.stage_spans() if s[0] == "pull"]
    tcp = _tcp_world(p, traj.q[a:b:25])
    pts = p.tip_path.pull[:, :3, 3]
    assert max(_distance_to_polyline(x, pts) for x in tcp[:, :3, 3]) < TRACK_TOL_M


def test_memory_plan_is_a_valid_staged_trajectory(memory_plan):
    traj = memory_plan.trajectory
    assert isinstance(traj, JointTrajectory) and traj.dt_s == pytest.approx(0.001)
    assert [s[0] for s in traj.stage_spans()] == [s for s in STAGES if s != "stow"]
    np.testing.assert_allclose(traj.q[0], Q_HOME)
    for name, a, b in traj.stage_spans():
        if name in ("grasp", "release"):  # dwell: arm at rest, gripper moving
            assert np.all(traj.qd[a:b] == 0) and np.ptp(traj.gripper_width_m[a:b]) > 0.07
        if name == "pull":  # starts and ends at rest, gripper closed
            assert np.abs(traj.qd[a - 1]).max() == 0 and np.abs(traj.qd[b - 1]).max() < 1e-9
            assert np.all(traj.gripper_width_m[a:b] == 0.0)
    report = validate_trajectory(traj, pinocchio_model(), q_start=Q_HOME)
    for quantity in ("velocity", "acceleration", "torque"):
        assert report.ratios[quantity] <= 1.0
    assert report.ratios["jerk_fd"] <= 1.0 + 0.02


def test_base_stands_clear_of_every_object(cabinet, memory_plan):
    xy = memory_plan.T_world_base[:2, 3]
    for box in obstacle_boxes(cabinet):
        assert box.footprint_distance(xy[None])[0] > BASE_RADIUS_M
    np.testing.assert_allclose(memory_plan.T_world_base[2, :3], [0, 0, 1], atol=1e-12)  # z up
    assert memory_plan.T_world_base[2, 3] in PlannerConfig().grid.heights_m  # on the floor or its column


def test_planning_is_deterministic(cabinet, memory_plan):
    again = plan_open(cabinet, "open the cabinet", method="memory", seed=SEED)
    np.testing.assert_array_equal(again.trajectory.q, memory_plan.trajectory.q)


@pytest.mark.parametrize("method", ["static", "pull"])
def test_baselines_plan_from_the_articulation_or_straight_back(cabinet, method):
    p = plan_open(cabinet, "cabinet", method=method, seed=SEED)
    assert p.check.max_pos_err_m < POS_TOL_M and p.check.max_rot_err_rad < ROT_TOL_RAD
    validate_trajectory(p.trajectory, pinocchio_model(), q_start=Q_HOME)
    if method == "static":
        assert p.articulation.type == "revolute" and abs(p.articulation.axis_direction[2]) > 0.99
    else:
        assert p.articulation is None
        d = p.tip_path.pull[-1, :3, 3] - p.tip_path.pull[0, :3, 3]
        assert np.linalg.norm(d) == pytest.approx(PlannerConfig().pull_distance_m)


def test_prismatic_drawer_plans(kitchen_graph):
    p = plan_open(kitchen_graph, "open the drawer", method="memory", seed=SEED)
    assert p.element_id == "drawer_0/handle_0"
    assert p.check.max_pos_err_m < POS_TOL_M
    (_, a, b), = [s for s in p.trajectory.stage_spans() if s[0] == "pull"]
    tcp = _tcp_world(p, p.trajectory.q[[a, b - 1]])
    assert tcp[0, 0, 3] - tcp[1, 0, 3] == pytest.approx(0.3, abs=0.01)  # pulled 0.3 m along -x


def test_unreachable_target_raises():
    with pytest.raises(Unreachable) as e:
        plan_open(lone_cabinet(SEED, handle_z=3.0), "cabinet", method="memory", seed=SEED)
    assert e.value.best_pos_err_m > POS_TOL_M or e.value.n_candidates == 0


def test_wide_grid_is_searched_when_the_default_reaches_no_base(cabinet):
    from executor.placement import PlacementGrid
    from executor.planner import PlannerConfig

    too_far = PlacementGrid(distances_m=(2.0,), laterals_m=(0.0,), yaws_rad=(0.0,), heights_m=(0.0,))
    with pytest.raises(Unreachable):
        plan_open(cabinet, "cabinet", method="memory", seed=SEED,
                  config=PlannerConfig(grid=too_far, fallback_grid=None))
    plan = plan_open(cabinet, "cabinet", method="memory", seed=SEED, config=PlannerConfig(grid=too_far))
    assert plan.check.max_pos_err_m <= POS_TOL_M  # found by the fallback (executor.placement.WIDE_GRID)


# --------------------------------------------------------------------------- validation

def test_validation_catches_a_velocity_spike(memory_plan):
    traj = memory_plan.trajectory
    k = len(traj) // 2
    q = traj.q.copy()
    q[k, 3] += 0.01  # 10 rad/s by finite differences
    broken = dataclasses.replace(traj, q=q)
    with pytest.raises(LimitViolation) as e:
        validate_trajectory(broken, pinocchio_model(), q_start=Q_HOME)
    assert e.value.quantity == "velocity" and e.value.joint == 3 and e.value.sample in (k - 1, k)
    assert abs(e.value.value) > FRANKA_LIMITS.dq_max[3]


def test_validation_catches_a_start_away_from_the_robot(memory_plan):
    with pytest.raises(LimitViolation) as e:
        validate_trajectory(memory_plan.trajectory, pinocchio_model(), q_start=Q_HOME + 0.01)
    assert e.value.quantity == "continuity" and e.value.sample == 0


def test_validation_catches_a_torque_beyond_the_limit(memory_plan):
    traj = memory_plan.trajectory
    weak = dataclasses.replace(FRANKA_LIMITS, tau_max=FRANKA_LIMITS.tau_max * 0.1)
    with pytest.raises(LimitViolation) as e:
        validate_trajectory(traj, pinocchio_model(), limits=weak)
    assert e.value.quantity == "torque"


def test_a_jump_between_ik_branches_is_told_from_a_followed_path():
    """The IK's configurations must follow the path between its poses too: a swing of two joints sampled only at
    its ends puts the TCP at the joint-space midpoint 8 cm off the poses' midpoint (a knob cabinet's pre-grasp
    jumped so, 0.8-0.9 rad in q3 and q5 over its last 2 cm step, and the timed move struck the knob)."""
    from executor.planner import IK_INTERP_TOL_M, interpolation_gap

    pin = pinocchio_model()
    swing = np.array([0.0, 0.0, 0.8, 0.0, -0.9, 0.0, 0.0])
    q = np.array(Q_HOME) + np.linspace(0.0, 1.0, 41)[:, None] * swing
    T = np.stack([pin.tcp_pose(x) for x in q])
    gap, _ = interpolation_gap(pin, q, T)
    assert gap < 0.1 * IK_INTERP_TOL_M  # finely sampled: the midpoints lie on the path
    ends = [0, 40]
    gap, k = interpolation_gap(pin, q[ends], T[ends])
    assert gap > IK_INTERP_TOL_M and k == 0
