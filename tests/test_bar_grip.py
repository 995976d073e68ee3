"""A bar handle along its hinge turns between the pads (executor.bar_grip): the rolled pull, and where it applies."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from artisg.memory import Articulation, ElementNode
from executor.bar_grip import GRIP_ROLLS_RAD, bar_direction, rolled_pull, rolls_in_grip
from executor.ik import rotation_angle
from executor.retarget import PINCH, hook_grasp
from executor_scenarios import quick_rollout_memory

HINGE_POINT = np.array([0.5, 1.4, 0.12])  # a dishwasher's bottom hinge [m, world]
HINGE_AXIS = np.array([1.0, 0.0, 0.0])
RADIUS_M = 0.62  # the handle's distance from the hinge [m]
OPENING_RAD = math.radians(85.0)
ROTATION_TOL_RAD = 1e-9
POSITION_TOL_M = 1e-12
BAR_SEED = 3


def drop_down_pull(n: int = 60) -> np.ndarray:
    """Tip poses of a hand turning with a drop-down door about HINGE_AXIS, its tip y axis along the bar."""
    theta = np.linspace(0.0, OPENING_RAD, n)
    R_door = Rotation.from_rotvec(np.outer(theta, HINGE_AXIS)).as_matrix()
    R0 = np.column_stack([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # x up, y along the bar, z in
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = R_door @ R0
    T[:, :3, 3] = HINGE_POINT + (R_door @ np.array([0.0, -0.05, RADIUS_M - 0.12]))
    # a positive turn about the axis opens: the handle comes out of the front (-y) and down
    return T


def hinge(kind: str = "revolute", axis=HINGE_AXIS) -> Articulation:
    return Articulation(kind, HINGE_POINT, np.asarray(axis, float), OPENING_RAD)


def bar_points(direction, length_m: float = 0.4, radius_m: float = 0.008, n: int = 400) -> np.ndarray:
    rng = np.random.default_rng(BAR_SEED)
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    side = np.cross(d, [0.0, 0.0, 1.0] if abs(d[2]) < 0.9 else [1.0, 0.0, 0.0])
    side /= np.linalg.norm(side)
    up = np.cross(d, side)
    s = rng.uniform(-0.5, 0.5, n) * length_m
    phi = rng.uniform(-0.5 * np.pi, 0.5 * np.pi, n)  # the half the scan sees
    around = np.outer(np.cos(phi), side) + np.outer(np.sin(phi), up)
    return np.array([0.5, 1.3, 0.75]) + np.outer(s, d) + radius_m * around


def element(points, label: str = "handle") -> ElementNode:
    return ElementNode("dishwasher_0/handle_0", label, "dishwasher_0", points=points)


def test_the_rolled_hand_keeps_its_grasp_orientation_for_the_roll_then_turns_with_the_door():
    T = drop_down_pull()
    roll_max = GRIP_ROLLS_RAD[-1]
    out, applied = rolled_pull(T, hinge(), roll_max)
    np.testing.assert_allclose(out[:, :3, 3], T[:, :3, 3], atol=POSITION_TOL_M)  # the grasp point's path as shown
    theta = np.linspace(0.0, OPENING_RAD, len(T))
    turned = np.array([rotation_angle(out[0, :3, :3].T @ R) for R in out[:, :3, :3]])
    expected = np.maximum(theta - roll_max, 0.0)  # held, then turning with the door
    np.testing.assert_allclose(turned, expected, atol=1e-6)
    assert applied == pytest.approx(roll_max, abs=ROTATION_TOL_RAD)
    # the roll is about the bar (tip y): the bar's direction is the same in every pose
    np.testing.assert_allclose(out[:, :3, 1], np.tile(T[0, :3, 1], (len(T), 1)), atol=1e-9)


def test_a_short_opening_rolls_no_further_than_the_door_turned():
    T = drop_down_pull()[:10]
    out, applied = rolled_pull(T, hinge(), GRIP_ROLLS_RAD[-1])
    assert applied == pytest.approx(OPENING_RAD * 9 / 59, abs=1e-9)
    for R in out[:, :3, :3]:
        assert rotation_angle(out[0, :3, :3].T @ R) < 1e-6


def test_a_bar_along_its_hinge_pinched_across_rolls():
    T = drop_down_pull()
    assert rolls_in_grip(element(bar_points(HINGE_AXIS)), hinge(), PINCH, T[0])


@pytest.mark.parametrize("case", ["knob", "edge label", "bar across the hinge", "prismatic", "hook", "held along",
                                  "no articulation"])
def test_what_would_be_wrenched_is_not_rolled(case):
    T = drop_down_pull()
    el, art, grasp, T0 = element(bar_points(HINGE_AXIS)), hinge(), PINCH, T[0].copy()
    if case == "knob":
        el = element(bar_points(HINGE_AXIS, length_m=0.03, radius_m=0.012))
    elif case == "edge label":
        el = element(bar_points(HINGE_AXIS), label="edge")  # a door edge the demonstration revealed
    elif case == "bar across the hinge":
        el = element(bar_points([0.0, 0.0, 1.0]))
    elif case == "prismatic":
        art = hinge("prismatic", [0.0, -1.0, 0.0])
    elif case == "hook":
        grasp = hook_grasp(0.02)
    elif case == "held along":  # the hand's fingers close along the bar: it would be twisted off
        T0[:3, :3] = T0[:3, :3] @ Rotation.from_rotvec([0.0, 0.0, np.pi / 2]).as_matrix()
    elif case == "no articulation":
        art = None
    assert not rolls_in_grip(el, art, grasp, T0)


def test_bar_direction_needs_an_elongated_cloud():
    d = bar_direction(bar_points([0.0, 0.0, 1.0]))
    assert d is not None and abs(d[2]) > math.cos(math.radians(1.0))
    assert bar_direction(bar_points(HINGE_AXIS)[:5]) is None  # too few points to tell
    assert bar_direction(np.random.default_rng(BAR_SEED).normal(0.0, 0.05, (200, 3))) is None


# ----------------------------------------------------------------------------------- an oven door, planned and run
# Rollout case 6 (kitchen seed 180, stove_0/handle_0): the demonstrated hand turns with the drop-down door down
# towards the floor; no base follows it over the last 10 % of the opening (the plan stops at 0.9).
OVEN_CASE = 6
FURTHER_MIN = 0.05  # the rolled plan opens at least this much more of the pull [fraction]
SUCCESS_FRACTION_MIN = 0.8
FORCE_MAX_N = 30.0


@pytest.fixture(scope="module")
def oven():
    return quick_rollout_memory(OVEN_CASE)


def test_an_oven_door_opens_further_with_the_bar_rolled_between_the_pads(oven, monkeypatch):
    import executor.planner as planner
    from artisg.eval.open_eval import run_open
    from executor.stances import plan_open_in_stances

    case, scene, graph = oven
    element_id = next(el.id for el in graph.elements.values() if el.trajectory is not None)
    with monkeypatch.context() as m:
        m.setattr(planner, "GRIP_ROLLS_RAD", ())  # the demonstrated orientation only
        shown = plan_open_in_stances(graph, case.target, element_id=element_id)
    rolled = plan_open_in_stances(graph, case.target, element_id=element_id)
    assert shown.first.grip_roll_rad == 0.0
    assert rolled.first.grip_roll_rad > 0.0
    assert rolled.opening_fraction >= shown.opening_fraction + FURTHER_MIN
    result = run_open(scene, graph, case.target, element_id=element_id, seed=case.seed)
    assert result.success, result.reason
    assert result.opening_fraction >= SUCCESS_FRACTION_MIN
    assert result.peak_force_n <= FORCE_MAX_N
