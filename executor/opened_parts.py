"""What the memory says stands open (each element's joint state), as the planner must see it.

The memory's points and collision world are the room as scanned, every door and drawer closed. An element
whose ``joint_state`` is not 0 (the opening the robot measured when it last left it: ``measured_opening``,
``record_joint_state``) has its moving part elsewhere now. For each such element ``opened_obstacles`` gives

(a) the moving part as scanned (closed), as world points to cut out of the collision world
    (``CollisionWorld.without_points``: the voxels near them become FREE), and
(b) the part where it stands now, as upright obstacle boxes (executor.obstacles.ObstacleBox),

and the collision world with (a) cut out and (b) marked OCCUPIED, so that every check made against the scanned
scene (placement's base body, the IK's scene limit, the arm's and hand's path checks, a mobile base's drive)
sees the door where it stands. The boxes serve the box-based checks (placement footprints, the IK's box
avoidance). ``executor.planner.plan_open`` applies both itself (``with_opened_parts``, the target excepted), and
so does ``executor.stances`` for the drive between two stances: a caller passes the memory as it is.

The part, from the graph alone (frames: world, z up; lengths m, angles rad):

- **Revolute** (a door, a flap): the leaf from the axis out to the grasp point's radius + DOOR_EDGE_MARGIN_M
  (executor.sweep: a handle sits a few cm in from the free edge), across from the grasp line (the handle's
  centre; the front face lies behind it, from 0 at the hinge to the handle's stand-off at the handle) to
  HANDLE_STANDOFF_M + LEAF_THICKNESS_M behind it (executor.stances' leaf), along the axis the door's extent
  (executor.sweep.door_axial_extent: the parent object's extent, cut half-way to another element of the
  object in line with this one, a freezer door above a fridge door). Cut: the parent's points in that leaf,
  closed. Now: the leaf turned about the axis by the joint state, grown by DEFAULT_BOX_MARGIN_M; an upright
  box in the leaf's own frame for a vertical axis (within VERTICAL_AXIS_TOL_DEG), else the upright box around
  the turned leaf in a frame along the axis' horizontal direction (a drop-down or lift-up door: it covers
  what lies under or over the tilted leaf too, conservative). executor.stances.door_leaf_box is the same leaf
  from HANDLE_STANDOFF_M behind the grasp line only: near the hinge the front face lies in front of that.
- **Prismatic** (a drawer, a sliding door): the front panel in the plane across the approach (the
  demonstrated grasp's tip z, else the horizontal direction from the element to its parent's centre): its face
  is where the parent's points lie nearest the room around the handle (PRISMATIC_FACE_PERCENTILE of the
  depths within PRISMATIC_FACE_WINDOW_M), PRISMATIC_FRONT_DEPTH_M deep; across, the parent's extent in that
  face, cut half-way to another element of the object in line (the drawers of a chest, stacked). Cut: the
  parent's points in that panel. Now: the box from where the panel was to where it is (a drawer's front and
  the box behind it, pulled out; a sliding door in front of the panel it slides over), kept within the
  parent's extent across the front (a drawer or sliding door does not leave its carcass sideways).
- Either: the element's own points (and those of the object's other elements on the same part) are part of
  it: cut, and moved with it as one more box (the handle stands in front of the leaf).

Only what the graph knows: nothing of the simulator. The target's own element is left out where it is named
(``exclude``): its plan starts from where its demonstration did.
"""

from __future__ import annotations

import copy
import math
import weakref
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from artisg.errors import InputError
from artisg.memory import Articulation, ElementNode, SceneGraph
from artisg.memory.collision_world import CollisionWorld, VoxelState
from executor.obstacles import DEFAULT_BOX_MARGIN_M, MIN_BOX_POINTS, ObstacleBox, box_from_points
from executor.sweep import DOOR_EDGE_MARGIN_M, door_axial_extent

# The leaf across, behind the grasp line (the handle's centre) [m]: as executor.stances' open leaf (a bar handle
# stands this far off its door; the leaf this thick from there). Not imported: stances imports the planner.
HANDLE_STANDOFF_M = 0.03
LEAF_THICKNESS_M = 0.05
# A side-hinged door's axis is within this of vertical [deg] (executor.stances.VERTICAL_AXIS_TOL_DEG).
VERTICAL_AXIS_TOL_DEG = 10.0
# The cut of a moving part reaches this many voxels from its points: a point's own voxel centre lies within
# 0.87 voxel of it, and a wider cut would reach a neighbouring unit 1 cm away (artisg.sim.layout.UNIT_GAP).
CUT_RADIUS_VOXELS = 1.0
# The cut leaf starts this far in front of the grasp line [m]: the element's own points (the handle) are cut
# whole; the parent's points in front of its face are scan smear (+-15 mm near a door, executor.retarget).
CUT_FRONT_M = 0.02
# A prismatic part's face: parent points within this of the grasp point across the approach [m] ...
PRISMATIC_FACE_WINDOW_M = 0.10
# ... the depth (towards the room) this share of them reach: the face, not the odd handle point [%] ...
PRISMATIC_FACE_PERCENTILE = 90.0
# ... the panel from there this far in [m]: a drawer front or sliding door (18-22 mm) and the scan's smear ...
PRISMATIC_FRONT_DEPTH_M = 0.04
# ... and its extent across: the parent's points within this of the face [m].
PRISMATIC_FACE_SLAB_M = 0.03
# The parent's extent across a face: these percentiles of its points there (stray scan points do not widen it).
EXTENT_PERCENTILES = (0.5, 99.5)
# An element's points within this of its part's cut region are on the same part (a handle detected twice) [m].
SAME_PART_M = 0.03
# opened_obstacles keeps the worlds of this many (scanned world, joint states) in memory: a kitchen's world with
# its distance field is ~25 MB, and a plan (its stances, re-plans) asks for the same one many times.
CACHE_SIZE = 2
# measured_opening reads the arm's TCP every this many control periods while it holds the part (and the last).
MEASURE_STRIDE = 20
# swing_conflicts: the target's part is taken every this far along its opening [rad] (~3 deg, as the door sweep's
# executor.sweep.SWEEP_ANGLE_STEP_RAD) or [m] ...
SWING_STEP_RAD = 0.05
SWING_STEP_M = 0.02
# ... as points this far apart [m] (executor.sweep's panel spacing) ...
SWING_POINT_STEP_M = 0.04
# ... and meets another part where a point that has moved more than this from its closed place [m] ...
SWING_MOVED_M = 0.05
# ... lies in that part's box shrunk by its margin and this [m]: neighbouring units' clouds share up to ~3 cm of
# points (a stove's reached 2.4 cm into the dishwasher beside it), so their boxes overlap that much closed.
SWING_SHARED_M = 0.03
# The execution stages in which the hand holds the part: its opening follows the TCP.
HOLD_STAGES = ("grasp", "pull")


@dataclass(frozen=True)
class OpenedPart:
    """One element standing open.

    Attributes:
        element_id, object_id: the element and its parent object.
        joint_type: "revolute" or "prismatic".
        joint_state: how far it stands open [rad or m, from closed].
        cut_points_world: the moving part as scanned (closed), to cut out of the collision world [m], (K, 3).
        boxes: where it stands now: the leaf or panel, and the handle moved with it (world frame).
    """

    element_id: str
    object_id: str
    joint_type: str
    joint_state: float
    cut_points_world: np.ndarray
    boxes: tuple[ObstacleBox, ...]


@dataclass(frozen=True)
class OpenedParts:
    """Every element of a graph standing open.

    Attributes:
        world: the graph's collision world with the open parts cut out where they were scanned and marked
            occupied where they stand (None: the graph has none); the graph's own world where nothing stands open.
        boxes: the parts where they stand (plan_open adds them to the graph's obstacle boxes).
        parts: one OpenedPart per element standing open, in graph order.
    """

    world: CollisionWorld | None
    boxes: list[ObstacleBox]
    parts: tuple[OpenedPart, ...]


# ------------------------------------------------------------------------------------------- geometry

def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def _upright_frame(x_dir: np.ndarray) -> np.ndarray:
    """An upright rotation (3, 3) whose x axis is the horizontal part of `x_dir` (world x if it has none)."""
    h = np.array([x_dir[0], x_dir[1], 0.0])
    h = h / np.linalg.norm(h) if np.linalg.norm(h) > 1e-6 else np.array([1.0, 0.0, 0.0])
    return np.column_stack([h, np.cross([0.0, 0.0, 1.0], h), [0.0, 0.0, 1.0]])


def _upright_box(name: str, corners_world: np.ndarray, R: np.ndarray) -> ObstacleBox:
    """The upright box of frame R (3, 3) around points (K, 3) [m]."""
    local = corners_world @ R
    lo, hi = local.min(axis=0), local.max(axis=0)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = R @ (0.5 * (lo + hi))
    return ObstacleBox(name, T, np.maximum(0.5 * (hi - lo), 1e-4))


def _corners(origin: np.ndarray, axes: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The 8 corners [m] (8, 3) of the box [lo, hi] (3,) in the frame (origin, columns of axes (3, 3))."""
    grid = np.array(np.meshgrid(*[(lo[k], hi[k]) for k in range(3)], indexing="ij")).reshape(3, -1).T
    return origin + grid @ axes.T


def _in_box(points: np.ndarray, origin: np.ndarray, axes: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(N,) bool: which points (N, 3) lie in the box [lo, hi] of the frame (origin, columns of axes)."""
    local = (np.asarray(points, dtype=float) - origin) @ axes
    return np.all((local >= lo) & (local <= hi), axis=1)


def scanned_grasp(graph: SceneGraph, el: ElementNode) -> tuple[np.ndarray, np.ndarray]:
    """(grasp point, approach) of an element as scanned, world frame: its centroid and the demonstrated grasp's
    tip z (into the front), else the horizontal direction from the element to its parent's centroid."""
    g = el.centroid
    if el.trajectory is not None:
        approach = Rotation.from_quat(el.trajectory.poses[0, 3:]).as_matrix()[:, 2]
    else:
        parent = graph.objects[el.parent_id]
        d = parent.centroid - g if len(parent.points) else np.array([1.0, 0.0, 0.0])
        approach = np.array([d[0], d[1], 0.0])
        if np.linalg.norm(approach) < 1e-9:
            raise InputError(f"element {el.id}: cannot tell which way its front faces (no approach, its parent's "
                             "centre above it)")
    return g, _unit(approach)


def _others(graph: SceneGraph, el: ElementNode) -> list[np.ndarray]:
    return [o.points.astype(float) for o in graph.elements.values()
            if o.parent_id == el.parent_id and o.id != el.id and len(o.points)]


def _own_points(el: ElementNode, g: np.ndarray) -> np.ndarray:
    return el.points.astype(float) if len(el.points) else g[None]


def _same_part(graph: SceneGraph, el: ElementNode, inside) -> np.ndarray:
    """The points (K, 3) of the object's elements (this one's always) whose points lie in the part: `inside`
    (points -> bool mask) of any of them, with SAME_PART_M of slack given by the caller's region."""
    pts = [el.points.astype(float)]
    for o in graph.elements.values():
        if o.parent_id == el.parent_id and o.id != el.id and len(o.points) and np.any(inside(o.points)):
            pts.append(o.points.astype(float))
    return np.concatenate(pts) if pts else np.zeros((0, 3))


@dataclass(frozen=True)
class _Frame:
    """A part as scanned (closed), in its own frame: origin (3,) and axes (3, 3, columns) in the world, the part
    [lo, hi] (3,) there, the parent's extent across the front [outer_lo, outer_hi] (prismatic only), and the
    region whose points are the part's (cut_lo, cut_hi)."""

    origin: np.ndarray
    axes: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    cut_lo: np.ndarray
    cut_hi: np.ndarray
    outer_lo: np.ndarray | None = None
    outer_hi: np.ndarray | None = None


def _leaf_frame(graph: SceneGraph, el: ElementNode, art: Articulation) -> _Frame:
    """A revolute part: the leaf frame at the axis point (radial to the grasp point, across into the door, axial)."""
    parent = graph.objects[el.parent_id]
    g, approach = scanned_grasp(graph, el)
    c = np.asarray(art.axis_point, dtype=float)
    a = _unit(art.axis_direction)
    radial = (g - c) - a * ((g - c) @ a)
    r = float(np.linalg.norm(radial))
    if r < 1e-6:
        raise InputError(f"element {el.id}: its grasp point lies on its axis: no leaf to model")
    u = radial / r
    n_in = np.cross(a, u)
    if n_in @ approach < 0:
        n_in = -n_in
    lo_ax, hi_ax = door_axial_extent(c, a, _own_points(el, g), parent.points if len(parent.points) else g[None],
                                     _others(graph, el))
    lo = np.array([0.0, 0.0, lo_ax])
    hi = np.array([r + DOOR_EDGE_MARGIN_M, HANDLE_STANDOFF_M + LEAF_THICKNESS_M, hi_ax])
    return _Frame(c, np.column_stack([u, n_in, a]), lo, hi, lo - np.array([0.0, CUT_FRONT_M, 0.0]), hi)


def _panel_frame(graph: SceneGraph, el: ElementNode) -> _Frame:
    """A prismatic part: the front frame at the grasp point (out of the front, across, up) and its front panel."""
    parent = graph.objects[el.parent_id]
    g, approach = scanned_grasp(graph, el)
    n_out = -approach
    e1 = np.cross([0.0, 0.0, 1.0], n_out)
    e1 = _unit(e1) if np.linalg.norm(e1) > 1e-6 else _unit(np.cross(n_out, [1.0, 0.0, 0.0]))
    e2 = np.cross(n_out, e1)
    P = parent.points.astype(float)
    local = (P - g) @ np.column_stack([n_out, e1, e2])
    near = np.all(np.abs(local[:, 1:]) <= PRISMATIC_FACE_WINDOW_M, axis=1)
    face = float(np.percentile(local[near, 0], PRISMATIC_FACE_PERCENTILE)) if near.sum() >= MIN_BOX_POINTS \
        else -HANDLE_STANDOFF_M
    face = min(face, 0.0)  # the handle stands in front of its face, not behind it
    slab = np.abs(local[:, 0] - face) <= PRISMATIC_FACE_SLAB_M
    own, others = _own_points(el, g), _others(graph, el)
    lo, hi = np.array([face - PRISMATIC_FRONT_DEPTH_M, 0.0, 0.0]), np.array([face, 0.0, 0.0])
    outer_lo, outer_hi = np.zeros(3), np.zeros(3)
    for k, e in ((1, e1), (2, e2)):
        if slab.sum() >= MIN_BOX_POINTS:
            outer_lo[k], outer_hi[k] = np.percentile(local[slab, k], EXTENT_PERCENTILES)
            lo[k], hi[k] = door_axial_extent(g, e, own, P[slab], others)
        else:  # no face seen: the element itself
            s = (own - g) @ e
            lo[k], hi[k] = outer_lo[k], outer_hi[k] = float(s.min()), float(s.max())
    cut_hi = np.r_[face + CUT_FRONT_M, hi[1:]]  # the face's smear in front of it too
    return _Frame(g, np.column_stack([n_out, e1, e2]), lo, hi, lo, cut_hi, outer_lo, outer_hi)


def _part_frame(graph: SceneGraph, el: ElementNode, art: Articulation) -> _Frame:
    return _leaf_frame(graph, el, art) if art.type == "revolute" else _panel_frame(graph, el)


def _cut_and_handle(graph: SceneGraph, el: ElementNode, f: _Frame) -> tuple[np.ndarray, np.ndarray]:
    """The part's points as scanned (the parent's in its cut region, and the elements on it), and the elements'."""
    parent = graph.objects[el.parent_id]
    grow = np.full(3, SAME_PART_M)
    on_part = _same_part(graph, el, lambda p: _in_box(p, f.origin, f.axes, f.cut_lo - grow, f.cut_hi + grow))
    P = parent.points.astype(float)
    return np.concatenate([P[_in_box(P, f.origin, f.axes, f.cut_lo, f.cut_hi)], on_part]), on_part


def _revolute_part(graph: SceneGraph, el: ElementNode, art: Articulation, theta: float) -> OpenedPart:
    f = _leaf_frame(graph, el, art)
    cut, on_part = _cut_and_handle(graph, el, f)
    a = f.axes[:, 2]
    R = Rotation.from_rotvec(a * theta).as_matrix()
    margin = np.full(3, DEFAULT_BOX_MARGIN_M)
    turned = R @ f.axes
    if abs(a[2]) >= math.cos(math.radians(VERTICAL_AXIS_TOL_DEG)):  # side-hinged: upright in its own frame
        frame = _upright_frame(turned[:, 0])
    else:  # drop-down, lift-up: the upright box around the tilted leaf, along the axis
        frame = _upright_frame(a)
    leaf = _upright_box(f"opened:{el.id}", _corners(f.origin, turned, f.lo - margin, f.hi + margin), frame)
    handle = f.origin + (on_part - f.origin) @ R.T
    return OpenedPart(el.id, el.parent_id, "revolute", theta, cut, (leaf, *_handle_box(el, handle)))


def _handle_box(el: ElementNode, points_world: np.ndarray) -> tuple[ObstacleBox, ...]:
    if len(points_world) < MIN_BOX_POINTS:
        return ()
    return (box_from_points(f"opened:{el.id}/handle", points_world),)


def _prismatic_part(graph: SceneGraph, el: ElementNode, art: Articulation, d: float) -> OpenedPart:
    f = _panel_frame(graph, el)
    cut, on_part = _cut_and_handle(graph, el, f)
    shift = d * (_unit(art.axis_direction) @ f.axes)  # the motion in the front frame
    now_lo, now_hi = f.lo + np.minimum(shift, 0.0), f.hi + np.maximum(shift, 0.0)
    margin = np.full(3, DEFAULT_BOX_MARGIN_M)  # grown once, after the clip: a margin past the carcass, not two
    now_lo[1:] = np.maximum(now_lo[1:], f.outer_lo[1:])
    now_hi[1:] = np.minimum(now_hi[1:], f.outer_hi[1:])
    panel = _upright_box(f"opened:{el.id}", _corners(f.origin, f.axes, now_lo - margin, now_hi + margin),
                         _upright_frame(f.axes[:, 0]))
    handle = on_part + d * _unit(art.axis_direction)
    return OpenedPart(el.id, el.parent_id, "prismatic", d, cut, (panel, *_handle_box(el, handle)))


def opened_part(graph: SceneGraph, element_id: str) -> OpenedPart | None:
    """The part of element `element_id` standing open (module doc), or None where its joint state is 0."""
    el = graph.elements[element_id]
    art = el.articulation
    if art is None or el.joint_state <= 0.0:
        return None
    if art.type == "revolute":
        return _revolute_part(graph, el, art, float(el.joint_state))
    return _prismatic_part(graph, el, art, float(el.joint_state))


# ------------------------------------------------------------------------------------------- the target's swing

def _inside_any(points: np.ndarray, boxes, shrink_m: float) -> np.ndarray:
    """(N,) bool: which points (N, 3) lie inside one of the upright boxes shrunk by `shrink_m` on every side."""
    hit = np.zeros(len(points), bool)
    for b in boxes:
        half = b.half_extents_m - shrink_m
        if np.all(half > 0):
            hit |= _in_box(points, b.T_world_box[:3, 3], b.T_world_box[:3, :3], -half, half)
    return hit


def _part_points(lo: np.ndarray, hi: np.ndarray, step_m: float) -> np.ndarray:
    """A grid of points (K, 3) over the box [lo, hi] (3,) of a part's own frame, `step_m` apart at most."""
    axes = [np.linspace(lo[k], hi[k], max(2, int(math.ceil((hi[k] - lo[k]) / step_m)) + 1)) for k in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)


def swing_conflicts(graph: SceneGraph, element_id: str, opening: float | None = None) -> list[tuple[str, float]]:
    """What the target's own part would run into on its way open: the other elements standing open whose parts
    (opened_obstacles' boxes, less their margin) hold a point of the target's part that has moved more than
    SWING_MOVED_M from where it was closed, between closed and `opening` [rad or m] (None: its articulation's
    range); each with the opening where they first meet, in graph order. The part is the one opened_part models
    (the leaf, or the front panel), points SWING_POINT_STEP_M apart, taken every SWING_STEP_RAD or
    SWING_STEP_M of the opening, and the other parts' boxes less their margin and SWING_SHARED_M. A neighbour
    standing open just beside the closed part, or a box that reaches a centimetre or two into the target's carcass
    (neighbouring clouds share a few points), is no conflict; a door coming down onto a neighbour's leaf standing
    past a right angle in front of it is. [] without an
    articulation, or where nothing else stands open."""
    el = graph.elements[element_id]
    art = el.articulation
    if art is None:
        return []
    opening = float(art.range if opening is None else opening)
    others = [(p.element_id, p.boxes) for p in opened_obstacles(graph, exclude=(element_id,)).parts]
    if not others or opening <= 0:
        return []
    f = _part_frame(graph, el, art)
    closed = f.origin + _part_points(f.lo, f.hi, SWING_POINT_STEP_M) @ f.axes.T
    a = _unit(art.axis_direction)
    if art.type == "revolute":
        steps = np.linspace(0.0, opening, max(2, int(math.ceil(opening / SWING_STEP_RAD)) + 1))[1:]
        at = lambda t: art.axis_point + (closed - art.axis_point) @ Rotation.from_rotvec(a * t).as_matrix().T
    else:
        steps = np.linspace(0.0, opening, max(2, int(math.ceil(opening / SWING_STEP_M)) + 1))[1:]
        at = lambda t: closed + t * a
    out, left = [], dict(others)
    for t in steps:
        pts = at(float(t))
        moved = pts[np.linalg.norm(pts - closed, axis=1) > SWING_MOVED_M]
        for other in [o for o, _ in others if o in left]:
            if np.any(_inside_any(moved, left[other], DEFAULT_BOX_MARGIN_M + SWING_SHARED_M)):
                out.append((other, float(t)))
                del left[other]
    return sorted(out, key=lambda x: [o for o, _ in others].index(x[0]))


# ------------------------------------------------------------------------------------------- the world

def mark_boxes(world: CollisionWorld, states: np.ndarray, boxes) -> None:
    """Set the voxels of `states` (the world's grid shape, uint8, written in place) within a voxel of a box (upright
    boxes, world frame) OCCUPIED: those whose centres lie in the box grown, along each box axis u, by the voxel's
    extent along u (v |u|_1). The marked voxels then hold the box with half a voxel to spare, which the scene's
    checks need: they take a surface to lie at its voxels' centres (executor.scene_collision.surface_distance),
    so a body may reach half a voxel into marked voxels and still count as clear. Marking only the voxels whose
    centres lie in the box let the IK leave link 5 4.1 mm into an open drawer's box, which the approach's check
    against the box then refused (a development sequence)."""
    shape = np.array(world.shape)
    for b in boxes:
        R = b.T_world_box[:3, :3]
        half = b.half_extents_m + world.voxel_size_m * np.abs(R).sum(axis=0)
        corners = _corners(b.T_world_box[:3, 3], R, -half, half)
        i0 = np.clip(np.floor((corners.min(0) - world.origin_m) / world.voxel_size_m).astype(int), 0, shape)
        i1 = np.clip(np.ceil((corners.max(0) - world.origin_m) / world.voxel_size_m).astype(int) + 1, 0, shape)
        if np.any(i1 <= i0):
            continue
        ijk = np.stack(np.meshgrid(*[np.arange(i0[k], i1[k]) for k in range(3)], indexing="ij"), -1).reshape(-1, 3)
        inside = _in_box(world.voxel_centres(ijk), b.T_world_box[:3, 3], R, -half, half)
        hit = ijk[inside]
        states[hit[:, 0], hit[:, 1], hit[:, 2]] = VoxelState.OCCUPIED


def opened_world(world: CollisionWorld, parts) -> CollisionWorld:
    """`world` with each part's cut points cut out (CUT_RADIUS_VOXELS) and its boxes marked occupied."""
    cut = [p.cut_points_world for p in parts if len(p.cut_points_world)]
    out = world.without_points(np.concatenate(cut), CUT_RADIUS_VOXELS * world.voxel_size_m) if cut else world
    states = out.state_grid.copy()
    mark_boxes(world, states, [b for p in parts for b in p.boxes])
    return CollisionWorld.from_states(world.origin_m, world.voxel_size_m, states, world.unknown_is_occupied)


# The worlds opened_obstacles made: id -> (a weak reference to it, the scanned world it was made from), so that a
# graph carrying one (with_opened_parts' copy) is opened from its scanned world again, not twice.
_DERIVED: dict[int, tuple[weakref.ref, CollisionWorld]] = {}
# (id of the scanned world, signature of what stands open) -> (that world, the opened world): the opened world and
# its distance field are made once per state of the room.
_CACHE: OrderedDict[tuple, tuple[CollisionWorld, CollisionWorld, tuple]] = OrderedDict()


def _scanned(world: CollisionWorld | None) -> CollisionWorld | None:
    entry = _DERIVED.get(id(world))
    return entry[1] if entry is not None and entry[0]() is world else world


def _depends(graph: SceneGraph, opened: list[ElementNode]) -> tuple:
    """What the opened world depends on besides the joint states: each opened element's articulation, points and
    trajectory and its parent's points (immutable, or replaced and never edited in place)."""
    return tuple((el.articulation, el.points, el.trajectory, graph.objects[el.parent_id].points) for el in opened)


def opened_obstacles(graph: SceneGraph, exclude=()) -> OpenedParts:
    """The graph's elements standing open (joint_state > 0, an articulation), but those in `exclude` (element
    ids: the target): each one's part (module doc), and the collision world as the planner must see the room.

    The opened world is made once per scanned world and state of the room (CACHE_SIZE kept); a graph whose world
    this function made (with_opened_parts' copy) is opened from the scanned world it came from.
    """
    excluded = set(exclude)
    opened = [el for el in graph.elements.values()
              if el.id not in excluded and el.articulation is not None and el.joint_state > 0.0]
    parts = tuple(opened_part(graph, el.id) for el in opened)
    boxes = [b for p in parts for b in p.boxes]
    scanned = _scanned(graph.collision_world)
    if scanned is None or not parts:
        return OpenedParts(scanned, boxes, parts)
    depends = _depends(graph, opened)
    key = (id(scanned), tuple((el.id, float(el.joint_state)) for el in opened), tuple(map(id, sum(depends, ()))))
    hit = _CACHE.get(key)
    if hit is not None and hit[0] is scanned:  # the entry holds what the ids name: they cannot have been reused
        _CACHE.move_to_end(key)
        return OpenedParts(hit[1], boxes, parts)
    world = opened_world(scanned, parts)
    _DERIVED[id(world)] = (weakref.ref(world, lambda _, k=id(world): _DERIVED.pop(k, None)), scanned)
    _CACHE[key] = (scanned, world, depends)
    while len(_CACHE) > CACHE_SIZE:
        _CACHE.popitem(last=False)
    return OpenedParts(world, boxes, parts)


def with_opened_parts(graph: SceneGraph, exclude=()) -> tuple[SceneGraph, OpenedParts]:
    """The graph as the planner sees it, and the parts: a shallow copy of `graph` whose collision world is
    opened_obstacles' (nodes shared), with `graph.collision_world` untouched; `graph` itself where that world is
    the graph's own (nothing stands open, or no collision world: no copy, no world built). plan_open calls it
    with its target excepted, plan_open_in_stances for the drive; the parts' boxes are ``opened.boxes``.

    Idempotent: a graph this returned is opened from the scanned world its world came from (opened_obstacles), so
    calling it again, with the same or another `exclude`, neither cuts nor marks twice."""
    opened = opened_obstacles(graph, exclude)
    if opened.world is graph.collision_world:
        return graph, opened
    out = copy.copy(graph)
    out.collision_world = opened.world
    return out, opened


def as_scanned(graph: SceneGraph) -> SceneGraph:
    """The graph as scanned, every element closed: a shallow copy whose elements with a joint state are copies at
    0 (the others shared) and whose collision world is the scanned one (a with_opened_parts copy's own scanned
    world); `graph` itself where nothing stands open and its world is the scanned one. What a plan that must not
    know what stands open plans with (``artisg eval scene --compare blind``)."""
    world = _scanned(graph.collision_world)
    if world is graph.collision_world and not any(el.joint_state > 0 for el in graph.elements.values()):
        return graph
    out = copy.copy(graph)
    out.elements = {k: el if el.joint_state == 0 else _closed(el) for k, el in graph.elements.items()}
    out.collision_world = world
    return out


def _closed(el: ElementNode) -> ElementNode:
    out = copy.copy(el)
    out.joint_state = 0.0
    return out


# ------------------------------------------------------------------------------------------- the joint state

def measured_opening(report, articulation: Articulation, pin_model=None) -> float | None:
    """How far the robot left the part open [rad or m, from where it grasped it], from its own measured joints:
    the TCP (forward kinematics of the measured q at each stance's base, T_world_base of the trajectory that ran)
    while the hand held the part (HOLD_STAGES), along `articulation` (executor.path_repair.opening_along), at the
    last period it held it. None where the hand never held it (the run stopped before the grasp).

    The executor's measurement, not the simulator's: a door that swings on after the release is not in it.

    Args:
        report: the ExecutionReport (executor.execute; of two stances, the joined one with its parts).
        articulation: the element's articulation in the memory (what the joint state is measured along).
        pin_model: a robots.panda.PandaPinocchio (None: one is loaded).
    """
    from executor.path_repair import opening_along

    poses = []
    for part in report.parts or (report,):
        traj = part.trajectory
        if traj is None:
            continue
        held = [k for k, name in enumerate(part.stage_names) if name in HOLD_STAGES]
        rows = np.flatnonzero(np.isin(part.stage, held))
        if not len(rows):
            continue
        if pin_model is None:
            from robots.panda import load_pinocchio

            pin_model = load_pinocchio()
        for q in part.q[np.unique(np.r_[rows[::MEASURE_STRIDE], rows[-1]])]:
            poses.append(traj.T_world_base @ pin_model.tcp_pose(q))
    if not poses:
        return None
    return float(opening_along(np.stack(poses), articulation)[-1])


def record_joint_state(graph: SceneGraph, element_id: str, opening: float) -> float:
    """Write what the robot measured into the memory: element `element_id`'s joint state becomes `opening`
    [rad or m] clipped to [0, its articulation's range] (a pull that ran a little past the demonstrated range
    leaves the part at most there as far as the memory can say). Returns the value written.

    Raises:
        InputError: the element has no articulation (nothing to measure an opening along), or `opening` is not
            finite.
    """
    el = graph.elements[element_id]
    if el.articulation is None:
        raise InputError(f"element {element_id} has no articulation in the memory: its opening cannot be recorded")
    if not math.isfinite(opening):
        raise InputError(f"element {element_id}: a measured opening must be finite, got {opening!r}")
    el.joint_state = float(np.clip(opening, 0.0, el.articulation.range))
    return el.joint_state


__all__ = ["OpenedPart", "OpenedParts", "as_scanned", "scanned_grasp", "mark_boxes", "measured_opening",
           "opened_obstacles", "opened_part", "opened_world", "record_joint_state", "swing_conflicts",
           "with_opened_parts"]
