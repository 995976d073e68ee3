"""Base placement reach: boxes hanging above the base's body leave the floor beneath them free, a level
hand low in front of the base is reached with the wrist turned over, and a wall cabinet's lift-up door is
reached from the lift's high heights, searched only where nothing lower reaches (executor.placement)."""

from dataclasses import replace
from functools import lru_cache

import numpy as np
import pytest

from artisg.memory import Articulation
from executor.errors import Unreachable
from executor.ik import POS_TOL_M, ROT_TOL_RAD
from executor.obstacles import ObstacleBox
from executor.placement import (BASE_BODY_TOP_M, BASE_CLEARANCE_M, BASE_RADIUS_M, COARSE_TOL_FACTOR,
                                HIGH_LIFT_HEIGHTS_M, Q_WRIST_OVER, WIDE_GRID, coarse_ik, coarse_ik_seeded,
                                floor_blockers, ranked_bases)

from executor.retarget import build_tip_path, path_from_articulation
from robots.panda import Q_HOME, load_pinocchio

# One Pinocchio Panda for the module's tests (the planner builds its own: executor.planner.Planner).
pinocchio_model = lru_cache(maxsize=1)(load_pinocchio)

FRONT_Y_M = 1.0  # the handles' y in the world; their fronts face -y [m]
HIGH_BOTTOM_M = 1.45  # a wall cabinet's underside [m]
NEAR_M = 0.01  # just above / below the base body's top [m]
HOME_MISS_M = 0.02  # Q_HOME's branch misses a low level pose by at least this [m]
COARSE_POS_TOL_M = COARSE_TOL_FACTOR * POS_TOL_M
COARSE_ROT_TOL_RAD = COARSE_TOL_FACTOR * ROT_TOL_RAD
# A wall cabinet above a counter, as in the rollouts' kitchens (artisg.sim.catalogue.wall_cabinet; the 100-case
# rollouts' case 24: bottom 1.48 m, 0.59 m tall, handle 1.55 m up, a 1.62 rad opening) [m, rad].
CABINET_BOTTOM_M, CABINET_TOP_M, CABINET_DEPTH_M = 1.45, 2.0, 0.33
COUNTER_TOP_M, COUNTER_OUT_M = 0.9, 0.18  # the counter's top, and how far its front stands out of the cabinet's
HINGE_Z_M = 1.99  # the lift-up door's hinge, along the cabinet's top-front edge
HANDLE_Z_M, HANDLE_OUT_M = 1.5, 0.03  # the bar handle near the door's bottom edge, standing out of the front
OPENING_RAD = 1.35  # 90 % of a 1.5 rad opening: the planner's second opening fraction
LIFTED_BELOW_HINGE_M = 0.1  # the pull lifts the handle to within this of the hinge's height


def level_path(z_m: float, x_from_m: float, x_to_m: float, n: int = 30) -> np.ndarray:
    """TCP poses (n, 4, 4) in the world: approach +y into a front at FRONT_Y_M, TCP x up (a vertical bar),
    sliding along x from x_from_m to x_to_m at height z_m [m]."""
    T = np.repeat(np.eye(4)[None], n, axis=0)
    T[:, :3, 0] = [0.0, 0.0, 1.0]
    T[:, :3, 1] = [1.0, 0.0, 0.0]
    T[:, :3, 2] = [0.0, 1.0, 0.0]
    T[:, 0, 3] = np.linspace(x_from_m, x_to_m, n)
    T[:, 1, 3] = FRONT_Y_M
    T[:, 2, 3] = z_m
    return T


def slab(bottom_m: float, top_m: float) -> ObstacleBox:
    """A box over the whole floor in front of the handles (x within +-1.5 m, y from -0.2 to 1.3 m)."""
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.55, 0.5 * (bottom_m + top_m)]
    return ObstacleBox("slab", T, np.array([1.5, 0.75, 0.5 * (top_m - bottom_m)]))


@pytest.fixture(scope="module")
def pin_model():
    return pinocchio_model()


def test_only_boxes_reaching_down_to_the_base_body_block_its_footprint():
    for h in (0.0, 0.25, 0.5, 0.75):
        body_top = h + BASE_BODY_TOP_M + BASE_CLEARANCE_M
        boxes = [slab(body_top + NEAR_M, body_top + 0.5), slab(body_top - NEAR_M, body_top + 0.5), slab(0.0, 0.3)]
        assert floor_blockers(boxes, h).tolist() == [False, True, True]
    assert floor_blockers([], 0.0).shape == (0,)


def test_a_wall_cabinet_above_leaves_the_floor_beneath_it_free(pin_model):
    T = level_path(0.8, 0.0, 0.2)
    high = slab(HIGH_BOTTOM_M, HIGH_BOTTOM_M + 0.6)  # covers every grid base's footprint, 1.45 m up
    bases = ranked_bases(T, [high], pin_model)
    xy = bases[0].T_world_base[:2, 3]
    assert high.footprint_distance(xy)[0] < -BASE_RADIUS_M  # the base stands beneath it
    with pytest.raises(Unreachable, match="stands clear"):
        ranked_bases(T, [slab(0.0, 0.6)], pin_model)  # the same footprint on the floor leaves no base


def test_a_low_level_hand_is_reached_with_the_wrist_turned_over(pin_model):
    T_base_tcp = level_path(0.45, 0.0, 0.0, n=1)
    T_base_tcp[0, :3, :3] = np.array(pin_model.tcp_pose(Q_HOME))[:3, :3]  # level along base x, TCP x up
    T_base_tcp[0, :3, 3] = [0.4, 0.0, 0.45]
    _, pe, _ = coarse_ik(pin_model, T_base_tcp, np.array(Q_HOME))
    assert pe[0] > HOME_MISS_M  # q6 runs into its upper limit on Q_HOME's branch
    ok, q, pe, re = coarse_ik_seeded(pin_model, T_base_tcp, Q_WRIST_OVER)
    assert ok and pe[0] < COARSE_POS_TOL_M and re[0] < COARSE_ROT_TOL_RAD


def test_a_low_sliding_door_handle_gets_a_base(pin_model):
    T = level_path(0.54, 0.0, 0.45)  # a sliding door's handle 0.54 m up, slid 0.45 m
    bases = ranked_bases(T, [], pin_model)
    assert bases[0].max_pos_err_m < COARSE_POS_TOL_M and bases[0].max_rot_err_rad < COARSE_ROT_TOL_RAD


def test_a_handle_out_of_reach_says_how_far_the_wrist_is(pin_model):
    with pytest.raises(Unreachable, match=r"every wrist point in reach \(the farthest \d\.\d\d m"):
        ranked_bases(level_path(2.5, 0.0, 0.2), [], pin_model)  # 2.5 m up: beyond the column and the arm


def upright_box(name: str, lo_m, hi_m) -> ObstacleBox:
    """An axis-aligned box from corner lo_m to corner hi_m (3,) in the world [m]."""
    lo, hi = np.asarray(lo_m, float), np.asarray(hi_m, float)
    T = np.eye(4)
    T[:3, 3] = 0.5 * (lo + hi)
    return ObstacleBox(name, T, 0.5 * (hi - lo))


def wall_cabinet_scene() -> tuple[np.ndarray, list[ObstacleBox]]:
    """The TCP path (pre-grasp, pull, retreat; (M, 4, 4), world) that lifts a wall cabinet's door (front at
    FRONT_Y_M facing -y, hinged along its top-front edge) by OPENING_RAD, and the boxes of the cabinet and of
    the counter below it."""
    art = Articulation("revolute", np.array([0.0, FRONT_Y_M, HINGE_Z_M]), np.array([-1.0, 0.0, 0.0]), OPENING_RAD)
    pull = path_from_articulation(art, np.array([0.0, FRONT_Y_M - HANDLE_OUT_M, HANDLE_Z_M]),
                                  np.array([0.0, 1.0, 0.0]), OPENING_RAD,
                                  up_hint=np.array([1.0, 0.0, 0.0]))  # a horizontal bar along x
    tip = build_tip_path(pull)
    T = np.concatenate([tip.tcp("pregrasp"), tip.tcp("pull")[1:], tip.tcp("retreat")[1:]])
    back = FRONT_Y_M + CABINET_DEPTH_M
    cabinet = upright_box("wall_cabinet", [-0.4, FRONT_Y_M, CABINET_BOTTOM_M], [0.4, back, CABINET_TOP_M])
    counter = upright_box("counter", [-1.5, FRONT_Y_M - COUNTER_OUT_M, 0.0], [1.5, back, COUNTER_TOP_M])
    return T, [cabinet, counter]


def test_a_raised_base_keeps_its_column_off_boxes_level_with_its_body():
    _, (cabinet, counter) = wall_cabinet_scene()
    for h in HIGH_LIFT_HEIGHTS_M:
        assert floor_blockers([counter], h).tolist() == [True]  # the column stands on the floor beside it
        body_top = h + BASE_BODY_TOP_M + BASE_CLEARANCE_M
        assert floor_blockers([cabinet], h).tolist() == [body_top > CABINET_BOTTOM_M]


def test_a_wall_cabinet_door_is_reached_from_the_lift_raised_high(pin_model):
    T, boxes = wall_cabinet_scene()
    assert T[:, 2, 3].max() > HINGE_Z_M - LIFTED_BELOW_HINGE_M
    with pytest.raises(Unreachable, match="every wrist point in reach"):
        ranked_bases(T, boxes, pin_model, grid=replace(WIDE_GRID, high_heights_m=()))  # the column up to 0.75 m
    bases = ranked_bases(T, boxes, pin_model, grid=WIDE_GRID)
    best = bases[0]
    assert best.T_world_base[2, 3] in HIGH_LIFT_HEIGHTS_M
    assert best.max_pos_err_m < COARSE_POS_TOL_M and best.max_rot_err_rad < COARSE_ROT_TOL_RAD
    for b in bases:  # every base's column stands clear of the counter's footprint, and of the cabinet's
        for box in boxes:
            assert box.footprint_distance(b.T_world_base[:2, 3])[0] >= BASE_RADIUS_M + BASE_CLEARANCE_M


def test_the_high_heights_are_searched_only_where_nothing_lower_reaches(pin_model):
    bases = ranked_bases(level_path(0.54, 0.0, 0.45), [], pin_model, grid=WIDE_GRID)
    assert bases[0].T_world_base[2, 3] in WIDE_GRID.heights_m
    per_height = len(WIDE_GRID.distances_m) * len(WIDE_GRID.laterals_m) * len(WIDE_GRID.yaws_rad)
    assert bases[0].n_candidates == per_height * len(WIDE_GRID.heights_m)  # grid poses searched
