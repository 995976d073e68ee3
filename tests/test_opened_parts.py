"""What stands open (the memory's joint states) as the planner must see it: executor.opened_parts.

Synthetic rooms (the fronts face -x, z up, floor at z = 0) built with tests/test_executor_plan_scenes' helpers, and
collision worlds made from their points (CollisionWorld.from_states: each object's box occupied, the floor, the
rest free).
"""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from test_executor_plan_scenes import box_points, demonstration, kitchen, tip_rotation  # noqa: E402

from artisg.errors import InputError
from artisg.features import HashingEncoder, embed_graph
from artisg.memory import Articulation, CollisionWorld, ElementNode, ObjectNode, SceneGraph, VoxelState
from executor.execute import ExecutionReport
from executor import opened_parts
from executor.opened_parts import (as_scanned, measured_opening, opened_obstacles, opened_part, record_joint_state,
                                   swing_conflicts, with_opened_parts)
from executor.placement import BASE_RADIUS_M
from executor.planner import Planner, plan_open

VOXEL_M = 0.02
SPACING_M = 0.01  # a scan's object clouds hold a point a centimetre or so (the builders' 3 cm leave holes)


def hinged(g, obj_id, lo, hi, *, hinge_y, handle_y, handle_z, axis_sign, opening, rng, demonstrated=True):
    """A cabinet with a side-hinged door on its -x front (vertical bar handle 3 cm in front), dense points."""
    g.add_object(ObjectNode(obj_id, "cabinet", points=box_points(lo, hi, rng, SPACING_M)))
    handle = np.array([lo[0] - 0.03, handle_y, handle_z])
    art = Articulation("revolute", [lo[0], hinge_y, 0.5 * (lo[2] + hi[2])], [0, 0, axis_sign], range=opening)
    traj = demonstration(handle, tip_rotation([1, 0, 0], [0, 0, 1]), art, opening, rng) if demonstrated else None
    bar = handle + np.linspace(-0.075, 0.075, 30)[:, None] * [0, 0, 1]
    g.add_element(ElementNode(f"{obj_id}/handle_0", "handle", obj_id, points=bar, articulation=art,
                              trajectory=traj, n_demonstrations=int(demonstrated)))


def two_cabinets(gap_m: float = 0.2, open_rad: float = 1.7, seed: int = 0) -> SceneGraph:
    """cabinet_0 (y -0.3..0.3, hinged at -0.3) and beside it, `gap_m` further along -y, cabinet_1 hinged at its
    +y side (next to cabinet_0), its door standing `open_rad` open: past a right angle it leans over the floor
    in front of cabinet_0, where a robot opening cabinet_0 stands."""
    rng = np.random.default_rng(seed)
    g = SceneGraph(meta={"scene": "synthetic-two-cabinets", "seed": seed})
    hinged(g, "cabinet_0", [0, -0.3, 0], [0.5, 0.3, 0.9], hinge_y=-0.3, handle_y=0.24, handle_z=0.7,
           axis_sign=1.0, opening=1.2, rng=rng)
    y1 = -0.3 - gap_m
    hinged(g, "cabinet_1", [0, y1 - 0.6, 0], [0.5, y1, 0.9], hinge_y=y1, handle_y=y1 - 0.54, handle_z=0.7,
           axis_sign=-1.0, opening=2.0, rng=rng)
    embed_graph(g, HashingEncoder())
    g.elements["cabinet_1/handle_0"].joint_state = open_rad
    return g


def world_for(g: SceneGraph, lo=(-1.4, -1.7, -0.04), hi=(0.6, 0.7, 1.3)) -> CollisionWorld:
    """A collision world of the graph as scanned: the voxels of each object's bounding box occupied, the floor's
    layer, the rest free."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    states = np.full(tuple(int(n) for n in np.ceil((hi - lo) / VOXEL_M)), VoxelState.FREE, np.uint8)
    states[:, :, :2] = VoxelState.OCCUPIED
    for o in g.objects.values():
        a = np.floor((o.points.min(0) - lo) / VOXEL_M).astype(int)
        b = np.ceil((o.points.max(0) - lo) / VOXEL_M).astype(int)
        states[a[0]:b[0], a[1]:b[1], a[2]:b[2]] = VoxelState.OCCUPIED
    return CollisionWorld.from_states(lo, VOXEL_M, states)


def inside(box, points) -> np.ndarray:
    local = (np.atleast_2d(points) - box.T_world_box[:3, 3]) @ box.T_world_box[:3, :3]
    return np.all(np.abs(local) <= box.half_extents_m + 1e-9, axis=1)


def corners(box) -> np.ndarray:
    s = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij")).reshape(3, -1).T * box.half_extents_m
    return box.T_world_box[:3, 3] + s @ box.T_world_box[:3, :3].T


def turned(art: Articulation, points, angle: float) -> np.ndarray:
    R = Rotation.from_rotvec(art.axis_direction * angle).as_matrix()
    return art.axis_point + (np.atleast_2d(points) - art.axis_point) @ R.T


# ------------------------------------------------------------------------------------------------- geometry

def test_a_closed_memory_has_nothing_open():
    g = kitchen(0)
    opened = opened_obstacles(g)
    assert opened.parts == () and opened.boxes == [] and opened.world is None
    assert opened_part(g, "cabinet_0/handle_0") is None


def test_a_side_hinged_door_stands_where_its_joint_state_says():
    g = two_cabinets(open_rad=math.pi / 2)
    el = g.elements["cabinet_1/handle_0"]
    part = opened_part(g, el.id)
    leaf, handle = part.boxes
    assert (part.joint_type, part.joint_state) == ("revolute", pytest.approx(math.pi / 2))
    np.testing.assert_allclose(leaf.T_world_box[:3, 2], [0, 0, 1])  # upright
    c = corners(leaf)
    # At a right angle the leaf stands out of the front along -x from the hinge (y -0.5), grasp radius + 8 cm.
    assert c[:, 0].min() == pytest.approx(-(np.hypot(0.54, 0.03) + 0.08) - 0.01, abs=0.01)
    assert c[:, 0].max() == pytest.approx(0.01, abs=0.005)
    assert -0.62 < c[:, 1].min() < c[:, 1].max() < -0.42  # a slab 8 cm (+ 1 cm margins) at the hinge
    assert c[:, 2].min() < 0.0 and c[:, 2].max() > 0.9  # the door's height, the cabinet's extent
    moved = turned(el.articulation, el.points, math.pi / 2)
    assert inside(handle, moved).all() and not inside(handle, el.points).any()
    assert inside(leaf, turned(el.articulation, [[0.0, -0.5 - 0.3, 0.45]], math.pi / 2)).all()  # mid-leaf


def test_the_cut_is_the_closed_leaf_and_stops_at_a_second_door_in_line():
    """A fridge door under a freezer door (both hinged at y = -0.35): the main door's part, as scanned, is its
    front below half-way between the two handles; the freezer door's front is not in it."""
    rng = np.random.default_rng(1)
    g = SceneGraph()
    g.add_object(ObjectNode("fridge_0", "refrigerator", points=box_points([0, -0.35, 0], [0.65, 0.35, 1.8], rng,
                                                                          SPACING_M)))
    for name, z in (("door", 0.9), ("freezer", 1.5)):
        art = Articulation("revolute", [0.0, -0.35, 0.9], [0, 0, 1.0], range=1.5)
        bar = np.array([-0.03, 0.29, z]) + np.linspace(-0.1, 0.1, 30)[:, None] * [0, 0, 1]
        g.add_element(ElementNode(f"fridge_0/{name}", "handle", "fridge_0", points=bar, articulation=art))
    g.elements["fridge_0/door"].joint_state = 1.0
    part = opened_part(g, "fridge_0/door")
    cut = part.cut_points_world
    assert len(cut) > 1000
    assert cut[:, 2].max() <= 0.5 * (1.0 + 1.4) + 0.01  # half-way between the handles' ends
    assert cut[:, 0].max() < 0.09  # the door, not the fridge's body behind it
    assert np.isin(g.elements["fridge_0/door"].points, cut).all(axis=1).all()  # its handle goes with it
    assert not np.isin(g.elements["fridge_0/freezer"].points, cut).all(axis=1).any()


def test_a_drawer_stands_out_by_its_joint_state_within_its_chest():
    """Two stacked drawers of one chest (front at x = 0, y -0.3..0.3, z 0..0.8); the lower one pulled 0.3 m out:
    its box reaches from behind its front out to 0.3 m in front, up to half-way to the upper one's handle, no
    wider than the chest."""
    rng = np.random.default_rng(2)
    g = SceneGraph()
    g.add_object(ObjectNode("drawer_0", "drawer", points=box_points([0, -0.3, 0], [0.5, 0.3, 0.8], rng, SPACING_M)))
    for k, z in enumerate((0.2, 0.6)):
        handle = np.array([-0.03, 0.0, z])
        art = Articulation("prismatic", handle, [-1, 0, 0], range=0.35)
        traj = demonstration(handle, tip_rotation([1, 0, 0], [0, 1, 0]), art, 0.35, rng)
        bar = handle + np.linspace(-0.1, 0.1, 30)[:, None] * [0, 1, 0]
        g.add_element(ElementNode(f"drawer_0/handle_{k}", "handle", "drawer_0", points=bar, articulation=art,
                                  trajectory=traj, n_demonstrations=1))
    g.elements["drawer_0/handle_0"].joint_state = 0.3
    part = opened_part(g, "drawer_0/handle_0")
    panel, handle = part.boxes
    c = corners(panel)
    assert c[:, 0].min() == pytest.approx(-0.31, abs=0.015) and 0.03 < c[:, 0].max() < 0.07
    assert c[:, 1].min() == pytest.approx(-0.31, abs=0.01) and c[:, 1].max() == pytest.approx(0.31, abs=0.01)
    assert c[:, 2].max() == pytest.approx(0.41, abs=0.015)  # half-way to the upper handle, + 1 cm
    assert inside(handle, g.elements["drawer_0/handle_0"].points + [-0.3, 0, 0]).all()
    assert not inside(panel, g.elements["drawer_0/handle_1"].points).any()
    assert opened_part(g, "drawer_0/handle_1") is None


def test_a_drop_down_door_is_boxed_with_what_lies_under_it():
    """A dishwasher's door hinged along y at its bottom front, opened 1.3 rad: the upright box along the axis
    holds the turned leaf, its handle end out in front near the floor."""
    rng = np.random.default_rng(3)
    g = SceneGraph()
    g.add_object(ObjectNode("dishwasher_0", "dishwasher", points=box_points([0, -0.3, 0.1], [0.6, 0.3, 0.85], rng,
                                                                             SPACING_M)))
    art = Articulation("revolute", [0.0, 0.0, 0.1], [0, -1.0, 0], range=1.45)  # about -y: the top comes out, -x
    bar = np.array([-0.03, 0.0, 0.78]) + np.linspace(-0.2, 0.2, 30)[:, None] * [0, 1, 0]
    g.add_element(ElementNode("dishwasher_0/handle_0", "handle", "dishwasher_0", points=bar, articulation=art))
    g.elements["dishwasher_0/handle_0"].joint_state = 1.3
    leaf, handle = opened_part(g, "dishwasher_0/handle_0").boxes
    moved = turned(art, bar, 1.3)
    assert moved[:, 0].max() < -0.6 and moved[:, 2].max() < 0.4  # out in front, low
    assert inside(handle, moved).all() and inside(leaf, moved + [0.0, 0.0, 0.01]).any()
    np.testing.assert_allclose(leaf.T_world_box[:3, 0], [0, -1, 0], atol=1e-9)  # along the axis, upright
    c = corners(leaf)
    assert c[:, 0].min() < -0.75 and c[:, 2].min() < 0.1 and c[:, 2].max() > 0.25


def dishwasher_beside_a_cabinet(cabinet_open_rad: float, shared_m: float = 0.0) -> SceneGraph:
    """A dishwasher (front x = 0, y 0..0.6, drop-down door hinged along y at z 0.1) and on its -y side a cabinet
    (y -0.61..-0.01) hinged at y = -0.01, next to it, its door `cabinet_open_rad` open (past a right angle it leans
    over the dishwasher's front); the cabinet's cloud reaches `shared_m` into the dishwasher (a segmentation's
    leak)."""
    rng = np.random.default_rng(4)
    g = SceneGraph()
    pts = box_points([0, -0.61, 0], [0.55, -0.01 + shared_m, 0.85], rng, SPACING_M)
    g.add_object(ObjectNode("cabinet_0", "cabinet", points=pts))
    art = Articulation("revolute", [0.0, -0.01, 0.45], [0, 0, -1.0], range=1.8)
    bar = np.array([-0.03, -0.55, 0.7]) + np.linspace(-0.07, 0.07, 20)[:, None] * [0, 0, 1]
    g.add_element(ElementNode("cabinet_0/handle_0", "handle", "cabinet_0", points=bar, articulation=art,
                              joint_state=cabinet_open_rad))
    g.add_object(ObjectNode("dishwasher_0", "dishwasher", points=box_points([0, 0.0, 0.1], [0.6, 0.6, 0.85], rng,
                                                                             SPACING_M)))
    art = Articulation("revolute", [0.0, 0.3, 0.1], [0, -1.0, 0], range=1.45)
    bar = np.array([-0.03, 0.3, 0.78]) + np.linspace(-0.2, 0.2, 30)[:, None] * [0, 1, 0]
    g.add_element(ElementNode("dishwasher_0/handle_0", "handle", "dishwasher_0", points=bar, articulation=art))
    return g


def test_a_door_coming_down_onto_a_neighbour_standing_open_is_foreseen():
    """Failure class 'the target's own swing blocked': kitchen seed 0's dishwasher, pulled down beside a cabinet
    door standing 1.7 rad open (leaning 12 cm over the dishwasher's front), stalled at 0.14 rad on the hand-force
    reflex (127 N). The memory says so before anything moves: the dishwasher's door meets the cabinet's at
    about 0.1 rad. A cabinet door at a right angle stands beside the dishwasher's swing, and a neighbour's cloud
    reaching a few centimetres into the dishwasher is no conflict."""
    blocked = swing_conflicts(dishwasher_beside_a_cabinet(1.7), "dishwasher_0/handle_0")
    assert [e for e, _ in blocked] == ["cabinet_0/handle_0"]
    assert 0.03 < blocked[0][1] < 0.4
    assert swing_conflicts(dishwasher_beside_a_cabinet(1.5), "dishwasher_0/handle_0") == []
    assert swing_conflicts(dishwasher_beside_a_cabinet(1.5, shared_m=0.025), "dishwasher_0/handle_0") == []
    assert swing_conflicts(dishwasher_beside_a_cabinet(0.0), "dishwasher_0/handle_0") == []  # nothing open
    # The cabinet's own swing meets nothing: the dishwasher stands closed.
    assert swing_conflicts(dishwasher_beside_a_cabinet(1.7), "cabinet_0/handle_0") == []


# ------------------------------------------------------------------------------------------------- the world

def test_the_opened_world_frees_the_closed_leaf_and_fills_the_open_one():
    g = two_cabinets(open_rad=math.pi / 2)
    g.collision_world = world_for(g)
    opened = opened_obstacles(g)
    w0, w1 = g.collision_world, opened.world
    y1 = -0.5
    # The closed leaf's face, but for the strip by the hinge where the open leaf's box (8 cm deep, grown by its
    # margin and a voxel's touch) stands on it.
    closed_face = np.array([[0.01, y, z] for y in np.arange(y1 - 0.55, y1 - 0.12, 0.04)
                            for z in np.arange(0.1, 0.85, 0.05)])
    assert (w0.state(closed_face) == VoxelState.OCCUPIED).all()
    assert (w1.state(closed_face) == VoxelState.FREE).all()
    beside = closed_face + [0.0, 0.6 + 0.2, 0.0]  # the same front of cabinet_0, still closed
    assert (w1.state(beside) == VoxelState.OCCUPIED).all()
    leaf_now = np.array([[x, y1 - 0.04, z] for x in np.arange(-0.55, -0.05, 0.05) for z in np.arange(0.1, 0.85, 0.1)])
    assert (w0.state(leaf_now) == VoxelState.FREE).all()
    assert (w1.state(leaf_now) == VoxelState.OCCUPIED).all()
    assert (w1.distance(leaf_now) < 0).all()
    behind = np.array([[0.25, y1 - 0.3, 0.45]])  # the cabinet's inside: no scan saw it, it stays an obstacle
    assert w1.state(behind)[0] == VoxelState.OCCUPIED


def test_the_marked_voxels_hold_the_whole_open_part():
    """Every point of an open part's boxes lies in a marked (occupied) voxel, half a voxel inside the measured
    surface (the world's distance + half a voxel is <= 0 there), for a door turned 30 deg (boxes yawed to the
    grid): the IK and the checks, which keep the links off the measured surface, then keep them off the boxes
    too. A point three voxels outside a box's face is not marked."""
    from executor.scene_collision import surface_distance

    g = two_cabinets(open_rad=math.radians(30))
    g.collision_world = world_for(g)
    opened = opened_obstacles(g)
    rng = np.random.default_rng(3)
    v = g.collision_world.voxel_size_m
    for b in opened.boxes:
        local = rng.uniform(-1.0, 1.0, (400, 3)) * b.half_extents_m
        local[:200] = np.sign(local[:200]) * b.half_extents_m  # on the corners and faces too
        points = local @ b.T_world_box[:3, :3].T + b.T_world_box[:3, 3]
        assert (opened.world.state(points) == VoxelState.OCCUPIED).all(), b
        assert (surface_distance(opened.world, points) <= 1e-9).all(), b
    b = max(opened.boxes, key=lambda b: float(np.prod(b.half_extents_m)))
    centre_face = b.T_world_box[:3, 3] + b.T_world_box[:3, :3] @ np.array([0.0, b.half_extents_m[1] + 3.0 * v, 0.0])
    if opened.world.state(centre_face[None])[0] == VoxelState.OCCUPIED:  # something else stands there
        assert g.collision_world.state(centre_face[None])[0] == VoxelState.OCCUPIED
    else:
        assert opened.world.state(centre_face[None])[0] != VoxelState.OCCUPIED


def test_the_opened_world_is_made_once_per_room_state():
    g = two_cabinets()
    g.collision_world = world_for(g)
    first = opened_obstacles(g).world
    assert opened_obstacles(g).world is first
    copy_, parts = with_opened_parts(g)
    assert copy_.collision_world is first and g.collision_world is not first and copy_.elements is g.elements
    assert opened_obstacles(copy_).world is first  # opened from the scanned world, not cut twice
    assert with_opened_parts(copy_)[0].collision_world is first  # plan_open given with_opened_parts' copy
    assert with_opened_parts(copy_, exclude=("cabinet_1/handle_0",))[0].collision_world is g.collision_world
    blind = as_scanned(copy_)
    assert blind.collision_world is g.collision_world and blind.elements["cabinet_1/handle_0"].joint_state == 0
    assert g.elements["cabinet_1/handle_0"].joint_state == 1.7 and blind.elements["cabinet_0/handle_0"] is \
        g.elements["cabinet_0/handle_0"]
    g.elements["cabinet_0/handle_0"].joint_state = 0.5
    second = opened_obstacles(g).world
    assert second is not first and len(opened_obstacles(g).parts) == 2
    assert opened_obstacles(g, exclude=("cabinet_0/handle_0",)).world is first
    g.elements["cabinet_0/handle_0"].joint_state = 0.0
    g.elements["cabinet_1/handle_0"].joint_state = 0.0
    assert opened_obstacles(g).world is g.collision_world
    assert opened_obstacles(copy_).world is g.collision_world
    assert with_opened_parts(g)[0] is g and as_scanned(g) is g  # nothing open: the graph itself, no copy


# ------------------------------------------------------------------------------------------------- planning

def _leaf_clearance(planner: Planner, plan, boxes) -> tuple[float, float]:
    """An independent check: the smallest distance [m] of the planning model's arm link geoms to `boxes` over the
    whole trajectory, and of the base footprint (a disc of BASE_RADIUS_M) to their footprints."""
    pm = planner.pm
    T_base_world = np.linalg.inv(plan.T_world_base)
    pm.set_obstacles([b.in_frame(T_base_world) for b in boxes], floor_z_m=-float(plan.T_world_base[2, 3]) - 1.0)
    links, _, _ = pm.clearance(plan.trajectory.q[::10])
    base = min(float(b.footprint_distance(plan.T_world_base[:2, 3][None])[0]) for b in boxes) - BASE_RADIUS_M
    return links, base


@pytest.fixture(scope="module")
def planner():
    return Planner()


def _count_opened_worlds(monkeypatch) -> list:
    """Count the opened worlds made from here on (executor.opened_parts.opened_world's calls)."""
    made: list = []
    real = opened_parts.opened_world

    def counted(world, parts):
        made.append(world)
        return real(world, parts)
    monkeypatch.setattr(opened_parts, "opened_world", counted)
    return made


def test_a_door_left_open_beside_the_target(planner, monkeypatch):
    """Failure class 'a door left open beside the target': cabinet_1's door stands 1.7 rad open over the floor in
    front of cabinet_0. Planned from the memory as scanned (today's code: the memory knows no joint state), the
    arm opening cabinet_0 runs 5-6 cm into the open leaf; planned with what stands open (the collision world cut
    and marked, the leaf as a box), it keeps clear of it. Given the graph already opened so (with_opened_parts' copy,
    as callers made it before plan_open did it itself), plan_open opens nothing again; given the memory as
    scanned (nothing open) it builds no opened world at all."""
    g = two_cabinets(gap_m=0.2, open_rad=1.7)
    g.collision_world = world_for(g)
    made = _count_opened_worlds(monkeypatch)
    leaf = opened_obstacles(g).boxes
    assert len(made) == 1
    blind = plan_open(as_scanned(g), "cabinet", element_id="cabinet_0/handle_0", planner=planner)
    assert len(made) == 1
    links, _ = _leaf_clearance(planner, blind, leaf)
    assert links < -0.02, f"the scenario must put the blind plan into the open door (clearance {links:.3f} m)"
    aware_graph, opened = with_opened_parts(g, exclude=("cabinet_0/handle_0",))
    aware = plan_open(aware_graph, "cabinet", element_id="cabinet_0/handle_0", planner=planner)
    assert len(made) == 1  # the copy's world is opened_obstacles' own: opened from its scanned world, from the cache
    links, base = _leaf_clearance(planner, aware, leaf)
    assert links >= 0.0 and base >= 0.0, (links, base)
    assert aware.clearance_m and min(aware.clearance_m.values()) >= 0.0  # against the opened world too


def test_a_door_left_open_in_front_of_the_target_fails_planning_saying_so(planner):
    """cabinet_1, 1 cm beside cabinet_0's free edge and hinged next to it, stands open at a right angle where the
    arm's approach to cabinet_0 from its rest pose passes (5 cm into it, planned blind): with the joint state
    the plan is refused, naming the open door (the planner re-plans the approach no further)."""
    from executor.errors import CollisionError

    rng = np.random.default_rng(0)
    g = SceneGraph(meta={"scene": "synthetic-two-cabinets"})
    hinged(g, "cabinet_0", [0, -0.3, 0], [0.5, 0.3, 0.9], hinge_y=-0.3, handle_y=0.24, handle_z=0.7, axis_sign=1.0,
           opening=1.2, rng=rng)
    hinged(g, "cabinet_1", [0, 0.31, 0], [0.5, 0.91, 0.9], hinge_y=0.31, handle_y=0.85, handle_z=0.7, axis_sign=1.0,
           opening=2.0, rng=rng)
    embed_graph(g, HashingEncoder())
    g.elements["cabinet_1/handle_0"].joint_state = 1.57
    leaf = opened_obstacles(g).boxes
    blind = plan_open(as_scanned(g), "cabinet", element_id="cabinet_0/handle_0", planner=planner)
    assert _leaf_clearance(planner, blind, leaf)[0] < -0.02
    with pytest.raises(CollisionError, match="opened:cabinet_1/handle_0"):
        plan_open(g, "cabinet", element_id="cabinet_0/handle_0", planner=planner)


def chest(n_drawers: int, open_drawers: tuple[int, ...], pulled_m: float = 0.33) -> SceneGraph:
    """A chest of `n_drawers` stacked demonstrated drawers (front x = 0, y -0.3..0.3, z 0.1..0.8, horizontal bars),
    those in `open_drawers` (0 = the lowest) standing `pulled_m` out."""
    rng = np.random.default_rng(5)
    g = SceneGraph(meta={"scene": "synthetic-chest"})
    g.add_object(ObjectNode("drawer_0", "drawer", points=box_points([0, -0.3, 0], [0.5, 0.3, 0.8], rng, SPACING_M)))
    pitch = 0.7 / n_drawers
    for k in range(n_drawers):
        handle = np.array([-0.03, 0.0, 0.1 + (k + 0.5) * pitch])
        art = Articulation("prismatic", handle, [-1, 0, 0], range=0.35)
        traj = demonstration(handle, tip_rotation([1, 0, 0], [0, 1, 0]), art, 0.35, rng)
        bar = handle + np.linspace(-0.1, 0.1, 30)[:, None] * [0, 1, 0]
        g.add_element(ElementNode(f"drawer_0/handle_{k}", "handle", "drawer_0", points=bar, articulation=art,
                                  trajectory=traj, n_demonstrations=1, joint_state=pulled_m * (k in open_drawers)))
    embed_graph(g, HashingEncoder())
    return g


def test_a_drawer_left_open_below_the_target(planner):
    """Failure class 'a drawer left open below the target' (pantry seed 1, blind: the arm placed into an open
    drawer of the same chest, 5972 N at the first period): the middle drawer of three stands 0.33 m out; planned
    blind, the arm opening the top one runs into it; planned with the joint state, it keeps clear or the plan is
    refused (here the pre-grasp's forearm cannot keep clear of it: SceneCollisionError)."""
    from executor.errors import CollisionError, IKFailed, Unreachable

    g = chest(3, open_drawers=(1,))
    g.collision_world = world_for(g)
    drawer = opened_obstacles(g).boxes
    blind = plan_open(as_scanned(g), "drawer", element_id="drawer_0/handle_2", planner=planner)
    assert _leaf_clearance(planner, blind, drawer)[0] < -0.02
    try:
        aware = plan_open(g, "drawer", element_id="drawer_0/handle_2", planner=planner)
    except (CollisionError, IKFailed, Unreachable) as exc:
        assert "pregrasp" in str(exc) or "approach" in str(exc) or isinstance(exc, Unreachable), exc
    else:
        assert min(_leaf_clearance(planner, aware, drawer)) >= 0.0


def test_plan_open_itself_keeps_clear_of_a_door_left_open(planner):
    """plan_open reads the memory's joint states itself: given the memory as it is, cabinet_1's door standing open
    (the blind plan runs into it: test_a_door_left_open_beside_the_target), it plans clear of the leaf."""
    g = two_cabinets(gap_m=0.2, open_rad=1.7)
    g.collision_world = world_for(g)
    plan = plan_open(g, "cabinet", element_id="cabinet_0/handle_0", planner=planner)
    assert _leaf_clearance(planner, plan, opened_obstacles(g).boxes)[0] >= 0.0
    assert g.collision_world.state(np.array([[-0.3, -0.45, 0.5]]))[0] == VoxelState.FREE  # the memory unchanged


def test_the_drive_between_two_stances_sees_a_door_left_open(planner):
    """executor.stances checks the drive between two stances against what plan_open plans round: the open leaf's
    boxes and the opened world. A drive past cabinet_1's door standing open over the floor, clear in the memory as
    scanned, runs the stowed arm into the leaf: each of the two says so."""
    from executor.obstacles import obstacle_boxes
    from executor.stances import _seen, drive_clearance
    from robots.panda import Q_HOME

    g = two_cabinets(gap_m=0.2, open_rad=1.7)
    g.collision_world = world_for(g)
    seen, boxes = _seen(g, "cabinet_0/handle_0")
    opened = opened_obstacles(g, exclude=("cabinet_0/handle_0",))
    assert seen.collision_world is opened.world and seen.elements is g.elements
    assert [b.object_id for b in boxes] == [b.object_id for b in obstacle_boxes(g) + opened.boxes]
    start, end = np.eye(4), np.eye(4)
    start[:3, 3], end[:3, 3] = [-1.0, -1.4, 0.0], [-1.0, 0.4, 0.0]
    assert drive_clearance(obstacle_boxes(g), start, end, Q_HOME, planner, g)[0] > 0.0
    assert drive_clearance(boxes, start, end, Q_HOME, planner, seen)[0] < 0.0
    assert drive_clearance(obstacle_boxes(g), start, end, Q_HOME, planner, seen)[0] < 0.0  # the opened world
    clearance, what = drive_clearance(boxes, start, end, Q_HOME, planner)  # the boxes
    assert clearance < 0.0 and "opened:cabinet_1/handle_0" in what, what
    assert _seen(as_scanned(g), "cabinet_0/handle_0")[0].collision_world is g.collision_world


# ------------------------------------------------------------------------------------------------- the joint state

def _report(trajectory, n: int | None = None) -> ExecutionReport:
    """An ExecutionReport of the first `n` samples of `trajectory` run exactly (measured q = reference)."""
    n = len(trajectory) if n is None else n
    q = trajectory.q[:n]
    zeros = np.zeros_like(q)
    return ExecutionReport(n == len(trajectory), None, "", 0.0, np.zeros(7), 0.0, n,
                           trajectory.stage_names + ("settle",), {}, {}, n * trajectory.dt_s, 0.0,
                           trajectory.t_s[:n], q, zeros, q, zeros, zeros, np.zeros(n), trajectory.gripper_width_m[:n],
                           trajectory.stage[:n], trajectory=trajectory)


def test_the_measured_opening_comes_from_the_arm(planner):
    """The joint state the executor writes is the opening its own arm measured holding the part: the whole pull's
    for a run that completed, the part reached for one stopped in the pull, none for one stopped before."""
    g = kitchen(0)
    el = g.elements["drawer_0/handle_0"]
    plan = plan_open(g, "drawer", element_id=el.id, planner=planner)
    traj = plan.trajectory
    whole = measured_opening(_report(traj), el.articulation, planner.pin)
    assert whole == pytest.approx(plan.expected_opening, abs=0.01)
    spans = {name: (a, b) for name, a, b in traj.stage_spans()}
    a, b = spans["pull"]
    half = measured_opening(_report(traj, (a + b) // 2), el.articulation, planner.pin)
    assert 0.1 * whole < half < 0.9 * whole
    assert measured_opening(_report(traj, spans["pregrasp"][1] - 1), el.articulation, planner.pin) is None
    assert record_joint_state(g, el.id, whole) == pytest.approx(min(whole, el.articulation.range))
    assert g.elements[el.id].joint_state > 0.25


def test_record_joint_state_clips_to_the_range_and_needs_an_articulation():
    g = kitchen(0)
    assert record_joint_state(g, "drawer_0/handle_0", 0.31) == 0.3  # its range
    assert record_joint_state(g, "drawer_0/handle_0", -0.004) == 0.0
    with pytest.raises(InputError, match="finite"):
        record_joint_state(g, "drawer_0/handle_0", float("nan"))
    g.add_element(ElementNode("table_0/knob_0", "knob", "table_0", points=np.zeros((3, 3))))
    with pytest.raises(InputError, match="no articulation"):
        record_joint_state(g, "table_0/knob_0", 0.1)
