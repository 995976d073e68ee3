"""Base placement reach: boxes hanging above the base's body leave the floor beneath them free, and a level
hand low in front of the base is reached with the wrist turned over (executor.placement)."""

import numpy as np
import pytest

from executor.errors import Unreachable
from executor.ik import POS_TOL_M, ROT_TOL_RAD
from executor.obstacles import ObstacleBox
from executor.placement import (BASE_BODY_TOP_M, BASE_CLEARANCE_M, BASE_RADIUS_M, COARSE_TOL_FACTOR, Q_WRIST_OVER,
                                coarse_ik, coarse_ik_seeded, floor_blockers, ranked_bases)
from executor.planner import pinocchio_model
from robots.panda import Q_HOME

FRONT_Y_M = 1.0  # the handles' y in the world; their fronts face -y [m]
HIGH_BOTTOM_M = 1.45  # a wall cabinet's underside [m]
NEAR_M = 0.01  # just above / below the base body's top [m]
HOME_MISS_M = 0.02  # Q_HOME's branch misses a low level pose by at least this [m]
COARSE_POS_TOL_M = COARSE_TOL_FACTOR * POS_TOL_M
COARSE_ROT_TOL_RAD = COARSE_TOL_FACTOR * ROT_TOL_RAD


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
