"""The space a swinging door sweeps (executor.sweep), the base kept out of it (placement.swept_base), and the
glitch repair of a demonstrated pull against its articulation (executor.path_repair)."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from test_executor_plan_scenes import kitchen  # noqa: E402

import executor.planner as planner  # noqa: E402
from artisg.memory import Articulation  # noqa: E402
from executor.path_repair import BUMP_DEV_M, GLITCH_DEV_M, repair_bumps, repair_glitches  # noqa: E402
from executor.placement import COLUMN_RADIUS_M, swept_base  # noqa: E402
from executor.sweep import DOOR_EDGE_MARGIN_M, DoorSweep, door_axial_extent, door_sweep_points  # noqa: E402

Z = np.array([0.0, 0.0, 1.0])
HINGE = np.array([0.0, 0.0, 0.0])
RADIUS_M = 0.6
GEOM_TOL_M = 1e-6


def arc(radius_m: float, angles_rad: np.ndarray, z_m: float) -> np.ndarray:
    """Grasp points on a circle about the world z axis through HINGE, starting along +x."""
    return np.stack([radius_m * np.cos(angles_rad), radius_m * np.sin(angles_rad), np.full(len(angles_rad), z_m)], 1)


def test_a_door_ends_half_way_to_the_handle_of_the_door_above_it():
    """A fridge door under a freezer door: each has its bar handle on the same edge."""
    fridge = np.zeros((50, 3)) + [0.3, 0.0, 0.0]
    fridge[:, 2] = np.linspace(0.0, 1.9, 50)
    handle = np.array([[RADIUS_M, 0.0, z] for z in np.linspace(0.7, 1.2, 20)])
    freezer_handle = np.array([[RADIUS_M, 0.0, z] for z in np.linspace(1.35, 1.6, 10)])
    lo, hi = door_axial_extent(HINGE, Z, handle, fridge, [freezer_handle])
    assert lo == pytest.approx(0.0) and hi == pytest.approx(0.5 * (1.2 + 1.35))
    lo, hi = door_axial_extent(HINGE, Z, freezer_handle, fridge, [handle])
    assert lo == pytest.approx(0.5 * (1.2 + 1.35)) and hi == pytest.approx(1.9)
    # Two detections of one long bar, end to end, or a knob across the door: no split.
    end_to_end = np.array([[RADIUS_M, 0.0, z] for z in np.linspace(1.22, 1.5, 10)])
    elsewhere = freezer_handle + [0.0, -0.4, 0.0]
    assert door_axial_extent(HINGE, Z, handle, fridge, [end_to_end, elsewhere]) == pytest.approx((0.0, 1.9))


def test_sweep_points_cover_the_door_through_the_planned_opening():
    angles = np.linspace(0.0, 1.2, 40)
    sweep = door_sweep_points(HINGE, Z, arc(RADIUS_M, angles, 1.0), (0.05, 1.8))
    r = np.linalg.norm(sweep.points_world[:, :2], axis=1)
    phi = np.arctan2(sweep.points_world[:, 1], sweep.points_world[:, 0])
    assert r.max() == pytest.approx(RADIUS_M + DOOR_EDGE_MARGIN_M)
    assert phi.min() > -GEOM_TOL_M and phi.max() == pytest.approx(1.2)
    assert sweep.points_world[:, 2].min() == pytest.approx(0.05) and sweep.points_world[:, 2].max() == pytest.approx(1.8)
    assert sweep.grasp_world.shape == sweep.points_world.shape


def test_the_base_body_is_kept_out_of_the_sweep_by_height_and_shape():
    """Base positions on the door's swing: blocked where the door passes its body, not above it; link0's foot
    is a box in the base frame (its cable outlet behind); link1's joint-2 housing sticks out to the arm's right."""
    angles = np.linspace(0.0, 1.5, 60)
    inside = np.array([0.3, 0.3])  # 0.42 m from the hinge, the door's tip at 0.68 m passes over it
    yaw = np.array([0.0])
    low_door = door_sweep_points(HINGE, Z, arc(RADIUS_M, angles, 0.8), (0.03, 1.2))
    freezer = door_sweep_points(HINGE, Z, arc(RADIUS_M, angles, 1.5), (1.3, 1.9))
    assert swept_base(inside, yaw, 0.0, low_door)[0] and swept_base(inside, yaw, 0.5, low_door)[0]
    assert not swept_base(inside, yaw, 0.5, freezer)[0]  # body top at 0.89 m, the freezer door from 1.3 m
    assert swept_base(inside, yaw, 1.0, freezer)[0]  # raised into it
    base = np.zeros(2)
    grasp = np.array([[0.5, 0.0, 0.7]])  # the arm reaches along +x
    # A door point 0.1 m from the base at housing height: on the arm's right (-y) inside the housing, on its
    # left and in front (along the reach) clear of it.
    right, left, front = (DoorSweep(np.array([p]), grasp) for p in ([0.0, -0.1, 0.35], [0.0, 0.1, 0.35],
                                                                   [0.1, 0.0, 0.35]))
    assert swept_base(base, yaw, 0.0, right)[0]
    assert not swept_base(base, yaw, 0.0, left)[0] and not swept_base(base, yaw, 0.0, front)[0]
    # At the floor: 0.15 m behind the base is the foot's cable outlet, 0.15 m in front is clear; turning the
    # base half a turn swaps them.
    behind, ahead = (DoorSweep(np.array([p]), grasp) for p in ([-0.15, 0.0, 0.05], [0.15, 0.0, 0.05]))
    assert swept_base(base, yaw, 0.0, behind)[0] and not swept_base(base, yaw, 0.0, ahead)[0]
    assert not swept_base(base, np.array([np.pi]), 0.0, behind)[0] and swept_base(base, np.array([np.pi]), 0.0, ahead)[0]
    # The lift column under a raised base.
    column = DoorSweep(np.array([[COLUMN_RADIUS_M - 0.01, 0.0, 0.3]]), grasp)
    assert swept_base(base, yaw, 0.6, column)[0] and not swept_base(base, yaw, 0.0, column)[0]


def test_the_fridge_base_stands_clear_of_the_door_it_opens(monkeypatch):
    """The synthetic kitchen's fridge: without the sweep the planner stood the base where the door swings."""
    g = kitchen(0)
    seen = {}
    door_sweep = planner.door_sweep

    def spy(*args, **kwargs):
        seen["sweep"] = door_sweep(*args, **kwargs)
        return seen["sweep"]

    monkeypatch.setattr(planner, "door_sweep", spy)
    plan = planner.plan_open(g, "refrigerator", method="memory", seed=0)
    T = plan.T_world_base
    assert len(seen["sweep"]) > 0
    yaw = np.arctan2(T[1, 0], T[0, 0])
    assert not swept_base(T[:2, 3], np.array([yaw]), float(T[2, 3]), seen["sweep"])[0]


SPACING_M = 0.02
BUMP_M = 0.05  # a tracking glitch: the demonstration 5 cm off the arc over 3 poses
AXIS_OFFSET_M = 0.015  # the estimated axis 1.5 cm off the demonstration's own arc


def poses(points: np.ndarray) -> np.ndarray:
    T = np.repeat(np.eye(4)[None], len(points), axis=0)
    T[:, :3, 3] = points
    return T


def test_a_glitch_in_a_demonstrated_pull_is_repaired_and_a_steady_offset_kept():
    rng = np.random.default_rng(0)
    n = 60
    angles = np.arange(n) * SPACING_M / RADIUS_M
    true = arc(RADIUS_M, angles, 0.7)
    demo = true + rng.normal(0.0, 0.001, true.shape)
    demo[30:33, 2] += BUMP_M
    art = Articulation("revolute", HINGE + [AXIS_OFFSET_M, 0.0, 0.0], Z, range=float(angles[-1]))
    T, n_fixed = repair_glitches(poses(demo), art, spacing_m=SPACING_M)
    assert n_fixed == 3
    assert np.abs(T[:, :3, 3] - true).max() < GLITCH_DEV_M
    untouched = np.ones(n, bool)
    untouched[30:33] = False
    np.testing.assert_array_equal(T[untouched, :3, 3], demo[untouched])  # the axis offset is not "repaired"
    T_none, n_none = repair_glitches(poses(demo), None, spacing_m=SPACING_M)
    assert n_none == 0 and np.array_equal(T_none[:, :3, 3], demo)


def test_a_prismatic_pull_glitch_is_repaired():
    rng = np.random.default_rng(1)
    s = np.arange(30) * SPACING_M
    true = np.stack([-s, np.full(30, 0.2), np.full(30, 0.6)], 1)
    demo = true + rng.normal(0.0, 0.001, true.shape)
    demo[12:14, 1] += 0.03
    art = Articulation("prismatic", true[0], [-1.0, 0.0, 0.0], range=float(s[-1]))
    T, n_fixed = repair_glitches(poses(demo), art, spacing_m=SPACING_M)
    assert n_fixed == 2 and np.abs(T[:, :3, 3] - true).max() < GLITCH_DEV_M


DIP_M = 0.027  # fridge 73's demonstration: 2.7 cm inside the door's circle around 50 deg of 83
DIP_WIDTH_RAD = np.radians(8.0)  # the dip's Gaussian sigma (about 30 cm of path at full depth and shoulders)
AXIS_SHIFT_M = np.array([0.012, -0.008, 0.0])  # an estimated axis this far off the true one
DIP_REPAIR_LEFT = 0.45  # at most this share of the dip is left after repair_bumps


def _fridge_pull(rng, dip_m: float) -> tuple[np.ndarray, np.ndarray]:
    angles = np.arange(0.0, np.radians(83.0), SPACING_M / RADIUS_M)
    true = arc(RADIUS_M, angles, 1.0)
    radial = true / np.linalg.norm(true[:, :2], axis=1)[:, None] * [1, 1, 0]
    dip = dip_m * np.exp(-0.5 * ((angles - np.radians(50.0)) / DIP_WIDTH_RAD) ** 2)
    return true, true - radial * dip[:, None] + rng.normal(0.0, 0.001, true.shape)


def test_a_wide_dip_off_the_door_circle_is_repaired_and_an_axis_error_kept():
    rng = np.random.default_rng(2)
    true, demo = _fridge_pull(rng, DIP_M)
    art = Articulation("revolute", HINGE + AXIS_SHIFT_M, Z, range=float(np.radians(83.0)))
    glitched, n_glitch = repair_glitches(poses(demo), art, spacing_m=SPACING_M)
    assert n_glitch == 0  # too wide for the running median: this is what repair_bumps is for
    T, n_fixed = repair_bumps(glitched, art)
    assert n_fixed > 0
    assert np.linalg.norm(T[:, :3, 3] - demo, axis=1).max() > DIP_M - BUMP_DEV_M
    # Nearer the door's circle: a low-order axis-error model absorbs part of so wide a dip (seeds 0-4: the
    # largest error left is 30-38 % of the dip).
    assert np.linalg.norm(T[:, :3, 3] - true, axis=1).max() < DIP_REPAIR_LEFT * DIP_M
    assert np.array_equal(T[0], glitched[0])  # the grasp stays
    # Without the dip, the same axis error makes deviations of 1-2 cm from the model circle: none is moved.
    _, clean = _fridge_pull(np.random.default_rng(2), 0.0)
    T_clean, n_clean = repair_bumps(poses(clean), art)
    assert n_clean == 0 and np.array_equal(T_clean[:, :3, 3], clean)


def test_a_lost_tail_is_completed_along_the_articulation():
    """A demonstration kept to 43 deg of a 60 deg opening (its tail tracked poorly): carried on to 60 deg on
    the door's circle, the hand turning with the door."""
    from scipy.spatial.transform import Rotation

    from executor.path_repair import extend_to_range, opening_along

    kept = np.radians(43.0)
    angles = np.arange(0.0, kept, SPACING_M / RADIUS_M)
    T = poses(arc(RADIUS_M, angles, 0.7))
    T[:, :3, :3] = Rotation.from_rotvec(np.outer(angles, Z)).as_matrix()
    art = Articulation("revolute", HINGE, Z, range=np.radians(60.0))
    T_ext, added = extend_to_range(T, art, spacing_m=SPACING_M)
    assert added == pytest.approx(np.radians(60.0) - angles[-1])
    assert opening_along(T_ext, art)[-1] == pytest.approx(np.radians(60.0))
    np.testing.assert_allclose(np.linalg.norm(T_ext[:, :2, 3], axis=1), RADIUS_M, atol=GEOM_TOL_M)
    np.testing.assert_allclose(T_ext[-1, :3, :3], Rotation.from_rotvec(np.radians(60.0) * Z).as_matrix(),
                               atol=GEOM_TOL_M)
    steps = np.linalg.norm(np.diff(T_ext[:, :3, 3], axis=0), axis=1)
    assert steps.max() < 1.01 * SPACING_M
    # Nothing missing, or too much missing (not a lost tail): unchanged.
    full = Articulation("revolute", HINGE, Z, range=float(angles[-1]))
    assert extend_to_range(T, full, spacing_m=SPACING_M)[1] == 0.0
    far = Articulation("revolute", HINGE, Z, range=np.radians(120.0))
    assert extend_to_range(T, far, spacing_m=SPACING_M)[1] == 0.0
    # ... unless the demonstration's predicted poses show it (the tracker completed a lost end on the joint):
    # then the cap counts from there.
    T_far, added_far = extend_to_range(T, far, spacing_m=SPACING_M, shown=np.radians(110.0))
    assert added_far == pytest.approx(np.radians(120.0) - angles[-1])
    assert opening_along(T_far, far)[-1] == pytest.approx(np.radians(120.0))
