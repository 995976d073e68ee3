"""Recessed pulls: the sliding door's finger pocket, and the executor's hook grasp that opens it."""

from __future__ import annotations

import artisg  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
import mujoco
import numpy as np
import pytest

from artisg.memory import Articulation
from artisg.sim.catalogue.sliding_door import POCKET_DEPTH, POCKET_HEIGHT, POCKET_PLATE, POCKET_WIDTH
from artisg.sim.scene import build_object_scene
from executor.retarget import (ELEMENT_REACH_PERCENTILE, GRIPPER_CLOSED_M, HOOK_CLEARANCE_M, HOOK_PROUD_MAX_M, PANDA_FINGERTIP_Z_M,
                               T_TIP_TCP, build_tip_path, choose_grasp, hook_pull)
from robots.panda import FINGER_PAD_GEOM_NAMES, Q_HOME, TCP_SITE_NAME, panda_spec
from robots.umi import FINGER_SPAN_Z

RECESSED_SEEDS = (0, 3, 4)  # build_object_scene("sliding_door", seed) draws a recessed pull for these
BAR_SEED = 1  # ... and a bar handle for this one
RAY_START_M = 0.1  # rays start this far in front of the grasp point [m]
GEOM_TOL_M = 1e-6
PANDA_CLOSED_FINGERTIP_M = 0.0176  # the closed Panda fingertips across their pads (robots.panda's pad boxes) [m]
SUCCESS_FRACTION_MIN = 0.8  # the rollouts' success criterion
FORCE_MAX_N = 30.0  # the executor's hand-force reflex
FINGERTIP_Z_TOL_M = 5e-4


def _recessed(seed):
    scene = build_object_scene("sliding_door", seed)
    (e,) = [e for e in scene.truth.elements if e.joint]
    return scene, e


def _ray(scene, data, start, direction):
    """(distance [m], geom name) of the first geom a ray from `start` along unit `direction` meets."""
    gid = np.zeros(1, np.int32)
    dist = mujoco.mj_ray(scene.model, data, np.asarray(start, float), np.asarray(direction, float), None, 1, -1, gid)
    return dist, scene.model.geom(int(gid[0])).name if gid[0] >= 0 else None


@pytest.mark.parametrize("seed", RECESSED_SEEDS)
def test_a_recessed_pull_is_a_pocket_cut_into_the_door(seed):
    scene, e = _recessed(seed)
    assert e.label == "handle" and e.detail == "recessed handle"
    data = scene.make_data()
    n = scene.placements[0].front_normal_world  # out of the front, horizontal
    up = np.array([0.0, 0.0, 1.0])
    across = np.cross(up, n)  # along the slide
    g = e.grasp_point_world
    start = g + RAY_START_M * n
    d_pull, hit = _ray(scene, data, start, -n)
    assert hit == e.geom_names[0]  # the dark insert at the pocket bottom is what the ray meets first
    # Beside the pocket (either side, above, below) the ray meets the door's front, well ahead of the insert.
    for offset in (across * POCKET_WIDTH, -across * POCKET_WIDTH, up * POCKET_HEIGHT * 0.6, -up * POCKET_HEIGHT * 0.6):
        d_face, hit_face = _ray(scene, data, start + offset, -n)
        assert hit_face is not None and hit_face.startswith("sliding_door_0/door"), hit_face
        assert d_pull - d_face == pytest.approx(POCKET_DEPTH, abs=GEOM_TOL_M)
    # The pocket is open over its whole width and height: room for the Panda's closed fingertips.
    for offset in (across * 0.45 * POCKET_WIDTH, -across * 0.45 * POCKET_WIDTH, up * 0.45 * POCKET_HEIGHT):
        assert _ray(scene, data, start + offset, -n) == (pytest.approx(d_pull, abs=GEOM_TOL_M), e.geom_names[0])
    assert POCKET_WIDTH > PANDA_CLOSED_FINGERTIP_M + 0.01
    # The grasp point (the insert's centre) lies in the pocket, behind the door's front.
    assert d_pull - RAY_START_M == pytest.approx(-POCKET_PLATE / 2, abs=GEOM_TOL_M)


@pytest.mark.parametrize("seed", RECESSED_SEEDS)
def test_the_demonstrators_fingers_reach_into_the_pocket(seed):
    from artisg.sim.demonstrator import grasp_for

    scene, e = _recessed(seed)
    grasp = grasp_for(scene, e)
    finger_end_behind_insert = FINGER_SPAN_Z[1] - grasp.back_off_m  # along the approach, from the grasp point
    behind_front = POCKET_DEPTH + POCKET_PLATE / 2 + finger_end_behind_insert
    assert 0.0 < -finger_end_behind_insert < POCKET_DEPTH / 2  # short of the insert ...
    assert behind_front > POCKET_DEPTH / 2  # ... and deep in the pocket
    assert grasp.opening_m == pytest.approx(POCKET_WIDTH)  # across the pocket, like a hand hooking into it


def test_the_panda_fingertip_constant_matches_the_model():
    m = panda_spec().compile()
    d = mujoco.MjData(m)
    d.qpos[:7] = Q_HOME
    mujoco.mj_forward(m, d)
    s = m.site(TCP_SITE_NAME).id
    R, p = d.site_xmat[s].reshape(3, 3), d.site_xpos[s]
    tips = []
    for name in FINGER_PAD_GEOM_NAMES:
        g = m.geom(name).id
        corners = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)]) * m.geom_aabb[g, 3:]
        world = (corners + m.geom_aabb[g, :3]) @ d.geom_xmat[g].reshape(3, 3).T + d.geom_xpos[g]
        tips.append(((world - p) @ R)[:, 2].max())
    assert max(tips) == pytest.approx(PANDA_FINGERTIP_Z_M, abs=FINGERTIP_Z_TOL_M)


def _face_and_tip(depth_front_m: float):
    """A flat front at x = 0 seen along +x (1 cm grid, 0.3 m square) and a tip pose `depth_front_m` in front of it."""
    yy, zz = np.meshgrid(np.arange(-0.15, 0.151, 0.01), np.arange(0.45, 0.751, 0.01))
    face = np.stack([np.zeros(yy.size), yy.ravel(), zz.ravel()], 1)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])  # x across, y up, z = approach
    T[:3, 3] = [-depth_front_m, 0.0, 0.6]
    return face, T


def _finger_region(T, reach_m=FINGER_SPAN_Z[1]):
    """Points filling the demonstrator's closed-finger region in front of tip pose T (like a discovered element)."""
    g = np.stack(np.meshgrid(np.linspace(-0.01, 0.01, 5), np.linspace(-0.011, 0.011, 5), np.linspace(0.0, reach_m, 6),
                             indexing="ij"), -1).reshape(-1, 3)
    return g @ T[:3, :3].T + T[:3, 3]


def _slide(direction):
    return Articulation("prismatic", np.zeros(3), np.asarray(direction, float), 0.4, 0.002)


def test_a_flush_element_on_a_sliding_part_is_hooked_and_a_bar_is_pinched():
    face, T = _face_and_tip(0.013)  # the demonstrator's tip 13 mm in front: its fingers 12 mm into a pocket
    pocket = _finger_region(T)
    hook = choose_grasp(pocket, face, T, _slide([0.0, 1.0, 0.0]))
    assert hook.mode == "hook" and hook.open_width_m == hook.closed_width_m == GRIPPER_CLOSED_M
    reach = np.percentile((pocket - T[:3, 3]) @ T[:3, 2], ELEMENT_REACH_PERCENTILE)
    assert hook.fingertip_reach_m == pytest.approx(reach - HOOK_CLEARANCE_M)
    assert hook.T_tip_tcp[2, 3] == pytest.approx(hook.fingertip_reach_m - PANDA_FINGERTIP_Z_M)
    # The closed fingers' thin side (tcp x) across the pocket, along the demonstrator's finger axis (tip x).
    np.testing.assert_allclose(hook.T_tip_tcp[:3, :3], np.eye(3))
    # A drawer pulled straight out, a door swung on a hinge: a hook cannot drag them; a pinch.
    assert choose_grasp(pocket, face, T, _slide([-1.0, 0.0, 0.0])).mode == "pinch"
    hinge = Articulation("revolute", np.array([0.0, 0.3, 0.6]), np.array([0.0, 0.0, 1.0]), 1.5, 0.002)
    assert choose_grasp(pocket, face, T, hinge).mode == "pinch"
    assert choose_grasp(pocket, face, T, None).mode == "pinch"
    # A bar 45 mm proud of the same sliding front: pinched.
    _, T_bar = _face_and_tip(0.045)
    bar = np.stack([np.full(20, -0.045), np.zeros(20), np.linspace(0.5, 0.7, 20)], 1)
    pinch = choose_grasp(bar, face, T_bar, _slide([0.0, 1.0, 0.0]))
    assert pinch.mode == "pinch" and pinch.flush_depth_m < -HOOK_PROUD_MAX_M
    np.testing.assert_allclose(pinch.T_tip_tcp, T_TIP_TCP)
    # Nothing of the parent near the grasp: no front to be flush with; a pinch.
    assert choose_grasp(pocket, face + [0.0, 1.0, 0.0], T, _slide([0.0, 1.0, 0.0])).mode == "pinch"


def test_a_hook_pushes_along_the_axis_and_keeps_its_depth():
    face, T = _face_and_tip(0.013)
    rng = np.random.default_rng(0)
    n = 25
    wobbly = np.tile(T, (n, 1, 1))
    wobbly[:, :3, 3] += np.linspace(0.0, 0.45, n)[:, None] * [0.0, 1.0, 0.0] + rng.normal(0.0, 0.01, (n, 3))
    wobbly[0] = T
    axis = _slide([0.0, 1.0, 0.0])
    line = hook_pull(wobbly, axis)
    assert np.allclose(line[:, 0, 3], T[0, 3]) and np.allclose(line[:, 2, 3], T[2, 3])  # same depth and height
    assert line[-1, 1, 3] == pytest.approx(wobbly[-1, 1, 3])  # as far along the axis as the demonstration went
    assert np.allclose(line[:, :3, :3], T[:3, :3])
    hinge = Articulation("revolute", np.array([0.0, 0.3, 0.6]), np.array([0.0, 0.0, 1.0]), 1.5, 0.002)
    np.testing.assert_array_equal(hook_pull(wobbly, hinge), wobbly)
    grasp = choose_grasp(_finger_region(T), face, T, axis)
    tip = build_tip_path(line, grasp=grasp)
    tcp = tip.tcp("pull")
    np.testing.assert_allclose(tcp[0, :3, 3], T[:3, 3] + grasp.T_tip_tcp[2, 3] * T[:3, 2])
    assert tip.open_width_m == tip.closed_width_m == GRIPPER_CLOSED_M


@pytest.fixture(scope="module")
def recessed_memory():
    from artisg.sim.memory_builder import build_memory

    scene, e = _recessed(RECESSED_SEEDS[0])
    built = build_memory(scene, seed=RECESSED_SEEDS[0], n_frames=30, elements=[e.id], demo_fps=10,
                         open_duration_s=1.5, progress=False)
    return scene, built.graph, e


def test_the_executor_opens_a_recessed_pull_by_hooking_it(recessed_memory):
    from artisg.eval.open_eval import run_open
    from executor.planner import plan_open

    scene, graph, truth = recessed_memory
    (node,) = [el for el in graph.elements.values() if el.trajectory is not None]
    plan = plan_open(graph, "sliding door cabinet", element_id=node.id)
    assert plan.tip_path.grasp.mode == "hook"
    assert np.all(plan.trajectory.gripper_width_m == GRIPPER_CLOSED_M)  # fingers closed from start to end
    result = run_open(scene, graph, "sliding door cabinet", method="memory", seed=0, intended_element=truth,
                      element_id=node.id)
    assert result.success, result.reason
    assert result.opening_fraction >= SUCCESS_FRACTION_MIN
    assert result.peak_force_n < FORCE_MAX_N
