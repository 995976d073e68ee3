"""The executor against the memory's collision world (executor.scene_collision, scene_limit, the planner's use).

The failure classes of issue 19, each on a synthetic memory whose collision world holds a surface the graph has
no object for: the boxes-only planner (PlannerConfig(scene_collision=False), today's behaviour before the world)
runs the arm into it; with the world, the plan keeps clear. "Into it" is judged independently of the spheres and
the voxels: MuJoCo's distance between the arm's collision meshes and the true box (the planning model's geoms).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from test_executor_plan_scenes import lone_drawer, world_from_boxes  # noqa: E402

from executor.errors import SceneCollisionError  # noqa: E402
from executor.ik import PlanningModel  # noqa: E402
from executor.obstacles import ObstacleBox  # noqa: E402
from executor.planner import Planner, PlannerConfig, plan_open  # noqa: E402
from executor.scene_collision import ARM_LINKS, SceneCollision  # noqa: E402
from robots.panda import Q_HOME  # noqa: E402

CHEST = ([0.0, -0.3, 0.0], [0.45, 0.3, 0.8])  # lone_drawer()'s chest [m]
# A counter run beside the chest, reaching 0.35 m into the room where the boxes-only base stands [m].
COUNTER = ([-1.3, -1.0, 0.0], [-0.35, -0.2, 0.9])
# A shelf 0.25 m above a low drawer's handle (0.45 m), jutting 0.35 m out over the approach [m].
LOW_HANDLE_Z_M = 0.45
SHELF = ([-0.35, -0.8, 0.70], [0.45, 0.8, 0.75])
BOXES_ONLY = PlannerConfig(scene_collision=False)
TRAJECTORY_STRIDE = 5  # the executed 1 kHz trajectory checked every 5 ms
# Distance of the arm's meshes to the true box that counts as clear [m]: the planner keeps the measured surface
# (voxel centres, 1 cm voxels here) at >= 0 with spheres that over-reach; the meshes stay clear of the true box.
CLEAR_M = 0.0
LONG_PATH_SAMPLES = 3000  # a timed pull's samples, all near the part
PART_QUERY_PEAK_MB = 150  # every pair in one query (a (N, 4, 4) pose per hull point): 582 MB for this
KNOB_BESIDE_FRIDGE_SEED = 98  # a development pantry whose knob cabinet stands beside the fridge
HAND_SHELF_Z_M = 0.45  # the low drawer's handle under the proud shelf [m]
PRUNE_SEED, PRUNE_TRIALS = 19, 12  # random straight joint paths about Q_HOME
PRUNE_BASE_M = (-0.6, 0.1, 0.0)  # where the base stands for them (world = the chest's frame) [m]
MAX_HULL_SLACK_M = 0.005  # the spheres cover their hulls to within this (measured: 3.2 mm at most, link 4)
CLEARANCE_TOL_M = 0.012  # the narrow phase's distance vs MuJoCo's mesh distance: half a voxel + hull sampling


def _box(lo, hi, name: str) -> ObstacleBox:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    T = np.eye(4)
    T[:3, 3] = 0.5 * (lo + hi)
    return ObstacleBox(name, T, 0.5 * (hi - lo))


def true_clearance(plan, lo, hi) -> tuple[float, str]:
    """Smallest distance [m] of the arm's collision meshes (links 1..7) to the true box over the whole trajectory."""
    pm = PlanningModel()
    T_base_world = np.linalg.inv(plan.T_world_base)
    pm.set_obstacles([_box(lo, hi, "truth").in_frame(T_base_world)], floor_z_m=-float(plan.T_world_base[2, 3]))
    d, link, _ = pm.clearance(plan.trajectory.q[::TRAJECTORY_STRIDE])
    return d, link


def _with_world(graph, *boxes):
    graph.collision_world = world_from_boxes(boxes)
    return graph


@pytest.mark.parametrize("name,make,obstacle", [
    ("a counter that is no object", lambda: lone_drawer(), COUNTER),
    ("a shelf overhanging the approach", lambda: lone_drawer(handle_z=LOW_HANDLE_Z_M), SHELF),
])
def test_the_plan_keeps_clear_of_a_surface_no_object_holds(name, make, obstacle):
    chest = (CHEST[0], [CHEST[1][0], CHEST[1][1], make().objects["drawer_0"].points[:, 2].max()])
    boxes_only = plan_open(_with_world(make(), chest, obstacle), "drawer", config=BOXES_ONLY)
    assert true_clearance(boxes_only, *obstacle)[0] < CLEAR_M, f"{name}: the boxes-only plan was clear already"
    plan = plan_open(_with_world(make(), chest, obstacle), "drawer")
    d, link = true_clearance(plan, *obstacle)
    assert d >= CLEAR_M, f"{name}: {link} {d * 1e3:.1f} mm"
    moves = {"approach", "pregrasp", "grasp", "pull", "release", "retreat"}
    assert moves <= set(plan.clearance_m) and min(plan.clearance_m.values()) >= 0.0


def test_without_a_world_the_planner_plans_as_before():
    a, b = plan_open(lone_drawer(), "drawer"), plan_open(lone_drawer(), "drawer", config=BOXES_ONLY)
    assert a.clearance_m == {} and np.array_equal(a.trajectory.q, b.trajectory.q)


def test_a_failed_plan_names_the_move_the_body_and_the_place():
    # The shelf lower still: the arm's start pose at every base stands in it.
    shelf = ([-0.5, -0.8, 0.60], [0.45, 0.8, 0.65])
    with pytest.raises(SceneCollisionError) as info:
        plan_open(_with_world(lone_drawer(handle_z=0.3), ([0, -0.3, 0], [0.45, 0.3, 0.45]), shelf), "drawer")
    e = info.value
    assert e.stage == "start" and e.distance_m < 0 and e.pair[1] == "scene"
    assert e.pair[0].startswith("panda_link") and "above the floor" in str(e) and "no object node" in str(e)


def test_the_narrow_phase_measures_the_meshes():
    """Against a wall the spheres over-reach; the clearance the planner reports is the meshes' (MuJoCo) to within
    half a voxel and the hull points' spacing."""
    planner = Planner()
    pm = planner.pm
    wall = ([0.55, -1.0, 0.0], [0.8, 1.0, 1.5])  # in the base frame = world here: 0.55 m in front of the base
    g = _with_world(lone_drawer(), wall)
    scene = planner.scene(g)
    scene.set_base(np.eye(4))
    pm.set_obstacles([_box(*wall, "wall")], floor_z_m=-10.0)  # the floor far away: the wall alone
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = Q_HOME + rng.normal(0.0, 0.3, 7)
        truth, _, _ = pm.clearance(q[None])
        hit = scene.clearance(q[None], ARM_LINKS)
        if truth < 0.1:
            assert abs(hit.clearance_m - truth) <= CLEARANCE_TOL_M, (hit, truth)
        else:
            assert hit.clearance_m >= 0.05


def test_a_fast_move_is_sampled_finely_enough():
    """Between consecutive samples of a checked move no sphere moves more than SAMPLE_TRAVEL_M (plus the motion of
    one 1 kHz step, by which the refinement's evenly spaced samples may round)."""
    from executor.scene_collision import SAMPLE_TRAVEL_M

    scene = Planner().scene(_with_world(lone_drawer(), CHEST))
    # A fast joint-space move at 1 kHz: 2 s, joints 1, 2, 4 and 6 turning by up to 1.5 rad.
    t = np.linspace(0.0, 1.0, 2001)[:, None]
    q = Q_HOME + (3 * t**2 - 2 * t**3) * np.array([1.5, 0.5, 0.0, 0.8, 0.0, 0.9, 0.0])
    pick = scene.path_samples(q)
    assert pick[0] == 0 and pick[-1] == len(q) - 1 and len(pick) < len(q) / 2
    c = scene.centres_world(q[pick])
    one_step = np.linalg.norm(np.diff(scene.centres_world(q), axis=0), axis=2).max()
    assert np.linalg.norm(np.diff(c, axis=0), axis=2).max() <= SAMPLE_TRAVEL_M + one_step


def _posts_world():
    """Free space above a floor slab with 60 posts of 1-2 voxels (2 cm), seeded: corners everywhere, where the
    trilinear field is least like a distance."""
    from artisg.memory.collision_world import CollisionWorld, VoxelState

    rng = np.random.default_rng(PRUNE_SEED)
    lo, voxel = np.array([-1.0, -1.0, -0.1]), 0.02
    shape = (100, 100, 85)
    states = np.full(shape, VoxelState.FREE, np.uint8)
    states[:, :, :5] = VoxelState.OCCUPIED
    for _ in range(60):
        i, j, k = rng.integers(10, 90), rng.integers(10, 90), rng.integers(20, 80)
        states[i:i + rng.integers(1, 3), j:j + rng.integers(1, 3), k:k + rng.integers(1, 3)] = VoxelState.OCCUPIED
    return CollisionWorld.from_states(lo, voxel, states)


@pytest.mark.parametrize("world", ["chest and counter", "small posts"])
def test_the_pruned_narrow_phase_finds_the_same_closest_point(world):
    """The narrow phase measures only the near (configuration, body) pairs whose bound could beat the nearest point
    found (SceneCollision._closest): the same clearance, body and sample as measuring every near pair, over random
    paths that graze and hit boxes or small posts, with the floor band in play."""
    from executor.scene_collision import REST_BODIES, surface_distance

    graph = _with_world(lone_drawer(), CHEST, COUNTER)
    T_world_base = np.eye(4)
    if world == "small posts":
        graph.collision_world = _posts_world()
    else:
        T_world_base[:3, 3] = PRUNE_BASE_M  # the hand ~0.5 m out reaches the chest's front at x = 0
    scene = Planner().scene(graph)
    scene.set_base(T_world_base)
    rng = np.random.default_rng(PRUNE_SEED)
    t = np.linspace(0.0, 1.0, 400)[:, None]
    for trial in range(PRUNE_TRIALS):
        q0, q1 = Q_HOME + rng.normal(0.0, 0.7, 7), Q_HOME + rng.normal(0.0, 0.7, 7)
        q = q0 + t * (q1 - q0)
        for bodies in (ARM_LINKS, REST_BODIES):
            def closest(qs, prune):
                return scene._closest(qs, bodies, 0.08, lambda pts, k: surface_distance(scene.world, pts),
                                      floor_band=True, gradient=True, field=True, prune=prune)

            pruned, every = closest(q, True), closest(q, False)
            assert pruned.clearance_m == every.clearance_m, (trial, pruned, every)
            # the sample it names holds that clearance (several may: a plateau of the field, a body deep inside)
            assert closest(q[pruned.index:pruned.index + 1], False).clearance_m == every.clearance_m


def test_the_narrow_phase_stays_small_over_a_long_path_held_near_the_part():
    """A fresh rollout's timed pull, its rolled hand near the door leaf at every sample, put every sample's hull
    points into one query against the moving part: 22 GB, and the kernel killed the run. The narrow phase asks
    NARROW_BATCH pairs at a time: 3000 samples of a hand holding a handle 3 cm off a slab stay under
    PART_QUERY_PEAK_MB."""
    import tracemalloc

    from artisg.memory import Articulation
    from executor.moving_part import MovingPart
    from executor.scene_collision import HAND_BODIES

    planner = Planner()
    scene = planner.scene(_with_world(lone_drawer(), CHEST))
    scene.set_base(np.eye(4))
    T = planner.pin.tcp_pose(Q_HOME)
    B = np.array(T)
    B[:3, 3] = T[:3, 3] + 0.03 * T[:3, 2]  # a slab 3 cm past the TCP, across the approach (a leaf)
    leaf = MovingPart(ObstacleBox("leaf", B, np.array([0.3, 0.3, 0.01])),
                      Articulation("prismatic", B[:3, 3], T[:3, 2], 0.3))
    q = Q_HOME + np.random.default_rng(PRUNE_SEED).normal(0.0, 0.003, (LONG_PATH_SAMPLES, 7))
    tracemalloc.start()
    try:
        hit = scene.part_clearance(q, np.zeros(len(q)), leaf, ARM_LINKS + HAND_BODIES)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert hit.body == "panda_hand" and 0.0 < hit.clearance_m < 0.1
    assert peak < PART_QUERY_PEAK_MB * 1e6, f"{peak / 1e6:.0f} MB"


def test_every_hull_point_lies_within_its_slack_of_a_sphere():
    """The bound the pruned narrow phase relies on (ArmSpheres.hull_slack_m)."""
    from executor.arm_spheres import panda_spheres

    spheres = panda_spheres()
    names = np.asarray(spheres.body_names)
    for body, hull in spheres.hull_points_body_m.items():
        mine = names == body
        gap = np.linalg.norm(hull[:, None] - spheres.centres_body_m[mine][None], axis=2) - spheres.radii_m[mine]
        assert gap.min(axis=1).max() <= spheres.hull_slack_m[body] + 1e-12
        assert spheres.hull_slack_m[body] <= MAX_HULL_SLACK_M


def true_hand_clearance(plan, lo, hi) -> float:
    """Smallest distance [m] of the hand's collision meshes to the true box over the whole trajectory (MuJoCo)."""
    pm = PlanningModel()
    pm.set_obstacles([_box(lo, hi, "truth").in_frame(np.linalg.inv(plan.T_world_base))], floor_z_m=-10.0)
    m = pm.model
    hand = [g for g in range(m.ngeom) if m.body(m.geom_bodyid[g]).name == "panda_hand"
            and (m.geom_contype[g] or m.geom_conaffinity[g])]
    pairs = [(g, int(pm.obstacle_geoms[0]), "truth") for g in hand]
    return pm._nearest(plan.trajectory.q[::TRAJECTORY_STRIDE], pairs)[0]


def test_the_hand_at_the_handle_keeps_clear_of_what_stands_beside_the_target(monkeypatch):
    """A shelf 6 cm above a low drawer's handle standing 10 cm proud of its front: the hand, whose fingers close
    across the bar (its 20 cm along them), reaches 10 cm above the handle. Checked only outside the target's box
    (planner.hand_zone) in the pre-grasp and the pull, it is refused there; before, the plan ran the hand 3.3 cm
    into the shelf (a fresh rollout's hand met a fridge door standing proud beside a knob cabinet, 195 N)."""
    shelf = ([-0.10, -0.8, HAND_SHELF_Z_M + 0.06], [0.45, 0.8, HAND_SHELF_Z_M + 0.11])
    make = lambda: lone_drawer(handle_z=HAND_SHELF_Z_M)  # noqa: E731
    chest = (CHEST[0], [CHEST[1][0], CHEST[1][1], make().objects["drawer_0"].points[:, 2].max()])
    with pytest.raises(SceneCollisionError) as info:
        plan_open(_with_world(make(), chest, shelf), "drawer")
    assert info.value.pair[0] == "panda_hand" and info.value.stage == "pregrasp", str(info.value)
    import executor.planner as planner

    # Without the hand's check (its zone the whole room): the plan the planner made before.
    monkeypatch.setattr(planner, "hand_zone", lambda graph, el: _box([-5, -5, -5], [5, 5, 5], "everything"))
    old = plan_open(_with_world(make(), chest, shelf), "drawer")
    assert true_hand_clearance(old, *shelf) < CLEAR_M


def test_a_knob_cabinet_beside_a_fridge_is_refused_not_struck():
    """Development pantry of seed 98: a knob cabinet 18 cm wide beside a fridge whose door stands proud of it. Its
    plan took the hand 0.3 mm past the fridge door's scanned surface in the pre-grasp, and the hand struck the door
    (117.5 N); planned keeping the hand half a voxel off what stands beside the target (HAND_SCENE_CLEARANCE_M),
    it is refused at planning, naming the hand and the fridge."""
    from executor.stances import plan_open_in_stances
    from executor_scenarios import quick_memory

    _, graph = quick_memory("pantry", KNOB_BESIDE_FRIDGE_SEED, "cabinet_0/knob_0")
    element = next(el.id for el in graph.elements.values() if el.trajectory is not None)
    with pytest.raises(SceneCollisionError) as info:
        plan_open_in_stances(graph, "cabinet", element_id=element)
    assert info.value.pair[0] == "panda_hand" and "refrigerator" in str(info.value), str(info.value)


def test_a_start_pose_with_a_finger_in_the_scene_is_refused():
    """The start check takes the open fingers too (a fresh sequence's robot started with a finger pad in a drawer,
    239 N at the first period): a 6 cm block round a fingertip of the rest pose refuses it, naming the
    finger; the same block 0.3 m lower does not."""
    from executor.planner import clear_start
    from executor.retarget import GRIPPER_OPEN_M
    from executor.scene_collision import FINGER_BODIES, HAND_BODIES

    planner = Planner()
    probe = planner.scene(_with_world(lone_drawer()))
    probe.set_base(np.eye(4))
    tips = probe.centres_world(Q_HOME[None], FINGER_BODIES, finger_width_m=GRIPPER_OPEN_M)[0]
    hand = probe.centres_world(Q_HOME[None], HAND_BODIES)[0]
    tip = tips[np.argmax(np.min(np.linalg.norm(tips[:, None] - hand[None], axis=2), axis=1))]  # the fingertip
    for drop_m, refused in ((0.0, True), (0.3, False)):
        c = tip - [0.0, 0.0, drop_m]
        scene = planner.scene(_with_world(lone_drawer(), (c - 0.03, c + 0.03)))
        scene.set_base(np.eye(4))
        planner.pm.set_obstacles([])
        q, err = clear_start(planner.pm, (Q_HOME,), scene)
        if refused:
            assert q is None and isinstance(err, SceneCollisionError) and "finger" in err.pair[0], err
            assert scene.clearance(Q_HOME[None], ARM_LINKS + HAND_BODIES).clearance_m >= 0.0  # the finger's alone
        else:
            assert err is None and np.array_equal(q, Q_HOME)


def test_a_stow_through_the_pulled_handle_is_refused():
    """The stow (the open hand folding back after the retreat) is checked against the target's moving part and its
    handle where the pull left them, which the scanned scene holds closed (a fresh sequence's cabinet door, pulled
    40 % open by a first stance: the stow swept a finger pad into its handle, 370 N). A handle the hand passes
    through refuses it, naming the stow; the same handle 0.4 m aside does not."""
    from artisg.memory import Articulation, ElementNode
    from executor.moving_part import moving_part
    from executor.planner import _check_stow
    from executor.timing import TimedSegment

    planner = Planner()
    scene = planner.scene(_with_world(lone_drawer()))
    scene.set_base(np.eye(4))
    # A stow sweeping the hand through the TCP of Q_HOME (the base at the world origin).
    t = np.linspace(0.0, 1.0, 1001)[:, None]
    q = Q_HOME + (t - 0.5) * np.array([0.8, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    stow = TimedSegment(q, np.zeros_like(q), np.zeros_like(q))
    tcp = planner.pin.tcp_pose(Q_HOME)
    for offset_m, refused in ((0.0, True), (0.4, False)):
        bar = tcp[:3, 3] + [0.0, 0.0, offset_m] + np.linspace(-0.05, 0.05, 20)[:, None] * [0.0, 1.0, 0.0]
        art = Articulation("revolute", bar.mean(0) + [0.0, -0.5, 0.0], [0.0, 0.0, 1.0], range=1.5)
        T_grasp = np.eye(4)
        T_grasp[:3, 3] = bar.mean(0)
        T_grasp[:3, :3] = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # approach along +x
        part = moving_part(art, T_grasp, (-0.3, 0.3))
        el = ElementNode("cabinet_0/handle_0", "handle", "cabinet_0", points=bar, articulation=art)
        if refused:
            with pytest.raises(SceneCollisionError, match="stow"):
                _check_stow(scene, part, el, stow, 0.0)
        else:
            _check_stow(scene, part, el, stow, 0.0)


def test_scene_collision_reads_the_memory_only():
    import executor.scene_collision as sc
    import executor.scene_limit as sl

    assert isinstance(Planner().scene(_with_world(lone_drawer(), CHEST)), SceneCollision)
    for module in (sc, sl):
        src = Path(module.__file__).read_text()
        assert "artisg.sim" not in src and "artisg.eval" not in src
