"""The lift column under a raised base (artisg.sim.franka_world): the arm folded down onto it touches it, the
links standing on it (panda_link0, link1) do not, and at rest in the planner's start pose nothing does."""

from __future__ import annotations

import numpy as np
import pytest

from artisg.sim.franka_world import FrankaSimWorld
from artisg.sim.scene import build_object_scene
from executor.placement import HIGH_LIFT_HEIGHTS_M, base_pose
from robots.limits import FRANKA_LIMITS
from robots.panda import Q_HOME

SEED = 3
COLUMN = "robot/pedestal"
FAR_FROM_SCENE_M = 3.0  # the base stands this far out on the floor, clear of the object [m]
SAMPLES = 400  # random arm configurations tried for one that reaches into the column
LIMIT_MARGIN_RAD = 0.05  # the samples stay this far inside the Franka limits [rad]


@pytest.fixture(scope="module")
def world():
    scene = build_object_scene("drawer", SEED)
    T_world_base = base_pose(np.array([FAR_FROM_SCENE_M, FAR_FROM_SCENE_M]), 0.0, max(HIGH_LIFT_HEIGHTS_M))
    return FrankaSimWorld(scene, T_world_base)


def _column_contacts(world: FrankaSimWorld, q: np.ndarray) -> list[str]:
    import mujoco

    world.data.qpos[world.indices.arm_qpos] = q
    mujoco.mj_forward(world.model, world.data)
    return [link for link, other in world.robot_contacts() if other == COLUMN]


def test_the_column_stands_under_the_raised_base_and_leaves_the_start_pose_free(world):
    g = world.model.geom(COLUMN)
    assert g.size[2] * 2 == pytest.approx(max(HIGH_LIFT_HEIGHTS_M))  # from the floor up to panda_link0
    assert _column_contacts(world, np.array(Q_HOME)) == []


def test_an_arm_link_driven_into_the_column_touches_it(world):
    rng = np.random.default_rng(SEED)
    lo, hi = FRANKA_LIMITS.q_min + LIMIT_MARGIN_RAD, FRANKA_LIMITS.q_max - LIMIT_MARGIN_RAD
    touching = set()
    for _ in range(SAMPLES):
        touching.update(_column_contacts(world, rng.uniform(lo, hi)))
    assert touching  # some configurations fold the arm down into its own column
    assert not any(name.startswith(("panda/panda_link0", "panda/panda_link1_")) or name == "panda/panda_link1"
                   for name in touching), touching
