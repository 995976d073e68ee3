"""The planner: ``plan_open(graph, "microwave")`` -> OpenPlan, a validated 1 kHz joint trajectory that opens the element.

Pipeline (each stage timed): retrieve the element (executor.retrieve) -> its pull path as UMI
tip poses (demonstrated for "memory"; from artisg.baselines.static_inference's articulation
for "static"; straight back for "pull") wrapped with pre-grasp and retreat lines
(executor.retarget) -> the base placement (executor.placement) -> mink IK along the TCP path
(executor.ik) -> Pinocchio check (executor.pinocchio_check) -> timing: ruckig approach,
pre-grasp line, grasp dwell, toppra pull, release dwell, retreat line (each line a ruckig move between
its ends, or toppra along the IK'd line where the joint-space move would leave the line by more than
PREGRASP_LINE_TOL_M / RETREAT_LINE_TOL_M) (executor.timing) -> validation of every limit
(executor.validate). Reads only the graph.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from artisg.baselines.static_inference import describe_element, estimate_front, infer_articulation
from artisg.errors import GraphError, InputError
from artisg.features import TextEncoder
from artisg.memory import Articulation, ElementNode, ObjectNode, SceneGraph
from artisg.validation import check_number
from executor.bar_grip import GRIP_ROLLS_RAD, rolled_pull, rolls_in_grip
from executor.errors import CollisionError, IKFailed, PlanningError, SceneCollisionError, TargetNotFound, Unreachable
from executor.ik import POS_TOL_M, ROT_TOL_RAD, SELF_CLEARANCE_M, DiffIK, IKTrack, PlanningModel, check_track
from executor.joint_trajectory import JointTrajectory
from executor.obstacles import ObstacleBox, box_from_points, obstacle_boxes
from executor.opened_parts import with_opened_parts
from executor.path_repair import extend_to_range, opening_along, repair_bumps, repair_glitches
from executor.pinocchio_check import PinocchioCheck, check_ik_solution
from executor.placement import WIDE_GRID, Placement, PlacementGrid, posture_reference, ranked_bases
from executor.retarget import (GRIPPER_OPEN_M, PATH_SPACING_M, PREGRASP_BACKOFF_M, RETREAT_BACKOFF_M, TipPath,
                               build_tip_path, choose_grasp, demonstrated_pull, hook_pull, path_from_articulation,
                               path_span, pose_matrix, pull_path, truncate_path)
from executor.retrieve import METHOD_REQUIREMENT, Retrieval, retrieve_element, usable
from executor.moving_part import MovingPart, moving_part
from executor.scene_collision import (ARM_LINKS, HAND_BODIES, HAND_CHECKED_STAGES, REST_BODIES, SceneCollision,
                                      bodies_for)
from executor.sweep import DoorSweep, door_axial_extent, door_sweep_points
from executor.timing import (DT_S, MAX_TCP_SPEED_MPS, SAFETY_FACTOR, TimedSegment, assemble, dwell, point_to_point,
                             time_path)
from executor.validate import ValidationReport, validate_trajectory
from robots.limits import FRANKA_LIMITS
from robots.panda import Q_HOME, PandaPinocchio, load_pinocchio

METHODS = tuple(METHOD_REQUIREMENT)
PULL_DISTANCE_M = 0.30  # the "pull" baseline's straight pull [m]
MIN_GUESSED_RADIUS_M = 0.05  # a static guess whose hinge passes closer to the handle turns it at most this tightly
# Grasp and release: the arm at rest while the gripper moves [s]. The Franka Hand's fingers move at 0.1 m/s
# (the width, as simulated): from open (0.08 m) to a 16 mm bar takes 0.64 s, so at 0.6 s a pull started with
# the fingers still closing and struck the bar (31 N, a sliding door in the rollouts). Long enough to close
# fully (0.8 s) and settle.
DWELL_S = 1.0
# TCP acceleration cap on the pull [m/s^2], per component: the hand drags a door or drawer of several kg
# (a sliding door's reflex tripped at 30.5 N where toppra's timing sped up and stopped at 2 m/s^2). A person
# opening a door speeds up at about this; reaching the 0.25 m/s cap takes 0.5 s over 6 cm.
PULL_TCP_ACC_MPS2 = 0.5
APPROACH_CLEARANCE_M = 0.0  # the joint-space approach/retreat may not bring a link into a box
APPROACH_SPACING_M = 0.02  # TCP waypoint spacing of a Cartesian approach [m]
# The hand is checked against the scan outside the target's box grown by this [m] while it holds or nears the
# element (hand_zone): a voxel, so that the target's own front readings stay inside; a neighbour beside it does not.
HAND_ZONE_MARGIN_M = 0.02
# ... and keeps this far from it at the IK's poses [m] (a base whose hand comes nearer is dropped; the timed moves
# between them keep SCENE_CLEARANCE_M): half a voxel, where a reading's true surface may lie (the IK keeps the
# links 1 cm off; nothing steers the hand): a pantry's knob cabinet plan passed 0.3 mm from a fridge door and
# struck it.
HAND_SCENE_CLEARANCE_M = 0.01
CLEARANCE_SAMPLE_S = 0.025  # configurations of a joint-space move checked for collision, every [s]
# Pre-grasp and retreat lines are ruckig moves between their ends unless the TCP would leave the straight
# line by more than this; then toppra times them along the IK'd line [m]. The pre-grasp slides the open
# fingers (8 cm) around the handle: tighter.
PREGRASP_LINE_TOL_M = 0.003
# Consecutive IK configurations whose joint-space midpoint puts the TCP further than this from the midpoint of
# their two poses [m]: the IK jumped between branches (a knob cabinet's pre-grasp: q3 +0.79 rad and q5 -0.91 rad
# over its last 2 cm step; the timed move swung the fingers 3.5 cm sideways into the knob, 37 N). Over the
# 100 rollout cases' plans the largest other gap is 8.3 mm; that base is refused and the next one tried.
IK_INTERP_TOL_M = 0.015
RETREAT_LINE_TOL_M = 0.01
# Generated (static) revolute paths open at most this far [rad]: a fixed-base arm follows a 90 deg door arc
# from few placements, and the success criterion asks for 80 % of the demonstrated opening, not more.
GENERATED_OPENING_CAP_RAD = 1.2
# Fractions of the pull tried in turn when the whole opening is unreachable: success asks for 80 % of the
# demonstrated opening, so 0.9 still leaves room for the execution's tracking losses.
OPENING_FRACTIONS = (1.0, 0.9)
# Tried last (executor.stances, after a second stance): the end of a drop-down door's swing puts the hand under
# the leaf a hand's length above the floor, its approach pointing up (a dishwasher at 78 deg: the tip 0.18 m up),
# where no base of the grids reaches. Over the 13 dishwashers and ovens of the 100 rollout cases whose whole
# opening no base reached, the furthest planned was 0.75-0.9 of it.
LAST_RESORT_FRACTIONS = (0.875, 0.85, 0.825, 0.8, 0.775, 0.75, 0.7)
FRONT_FIT_POINTS = 5000  # parent points the grasp frame's front-face fit uses (a stride subsample)
# A hook grasp starts its pull slowly over the fingers' play in the pocket (6 mm each side in the catalogue's
# 30 mm recessed pull, plus the demonstrated grasp's lateral error) [m]: at 0.02 m/s the fingers meet the
# wall with ~2 N, at the pull's speed (0.2 m/s after 9 mm) with ~100 N, past the 30 N hand reflex.
HOOK_ENGAGE_M = 0.015
HOOK_ENGAGE_SPEED_MPS = 0.02
# A hook cannot brake what it pushes: when the push stops, the part runs on by its own momentum and, past the
# fingers' play, strikes them with the pocket's trailing wall (the catalogue's 4-6 kg sliding door at
# 0.2 m/s: 55 N). Pushed at 0.1 m/s it runs on ~1.5 cm (6 N s/m, 1 N friction), about the play: the
# rollouts' recessed pulls peak at 7-10 N.
HOOK_PUSH_SPEED_MPS = 0.1
# The release backs the fingertips out of the pocket, to where the grasp's tip was and this much further [m].
HOOK_RELEASE_CLEARANCE_M = 0.005
SHORT_RETREAT_M = 0.04  # the retreat tried when the full one (PlannerConfig.retreat_m) is out of reach [m]
IK_RESTARTS = 1  # extra seeds (perturbed with the rng) per base if the IK misses the path
MAX_BASES_TRIED = 3  # the fine IK tries the best bases of the placement search in turn
# The base body keeps this far from the scanned scene [m]: as from the boxes (placement.BASE_CLEARANCE_M less the
# voxel a surface reading may lie inside).
BASE_SCENE_CLEARANCE_M = 0.05
# A planned move may bring a sphere this close to the scanned scene [m]: the spheres reach past the links by
# 1-5 cm already (executor.arm_spheres), and the IK keeps them scene_limit.SCENE_MIN_DISTANCE_M off.
SCENE_CLEARANCE_M = 0.0
# Placement's coarse IK knows no obstacles: its arm may graze the scene where the fine IK, which keeps clear of it,
# turns the wrist away. Only a coarse arm deeper in the scene than this drops the base [m] (a sliding door beside a
# fridge: the coarse wrist 5-6 mm into the fridge's side at every base, the fine IK's clear of it).
COARSE_SCENE_TOLERANCE_M = 0.03
RESTART_NOISE_RAD = 0.15


def _turned(q: np.ndarray, dq1_rad: float) -> np.ndarray:
    out = np.array(q, dtype=float)
    out[0] += dq1_rad
    out.setflags(write=False)
    return out


# Where a simulated arm placed at a base (plan_open without q_start) rests when the plan starts [rad]: Q_HOME
# (the hand 0.49 m out in front), else Q_HOME turned a quarter turn about joint 1 to either side, the pose an
# arm on a mobile base drives up in when a near base would put its hand inside the furniture.
START_POSES = (Q_HOME, _turned(Q_HOME, -np.pi / 2), _turned(Q_HOME, np.pi / 2))


@dataclass(frozen=True)
class PlannerConfig:
    """Tunable settings of plan_open (SI units)."""

    pregrasp_m: float = PREGRASP_BACKOFF_M
    retreat_m: float = RETREAT_BACKOFF_M
    pull_distance_m: float = PULL_DISTANCE_M
    generated_opening_cap_rad: float = GENERATED_OPENING_CAP_RAD
    opening_fractions: tuple[float, ...] = OPENING_FRACTIONS
    spacing_m: float = PATH_SPACING_M
    dwell_s: float = DWELL_S
    safety: float = SAFETY_FACTOR
    max_tcp_speed_mps: float = MAX_TCP_SPEED_MPS
    max_pull_acc_mps2: float | None = PULL_TCP_ACC_MPS2
    pos_tol_m: float = POS_TOL_M
    rot_tol_rad: float = ROT_TOL_RAD
    collision: bool = True
    scene_collision: bool = True  # plan against the memory's collision world (the whole scan), where it has one
    grid: PlacementGrid = field(default_factory=PlacementGrid)
    fallback_grid: PlacementGrid | None = WIDE_GRID  # searched when `grid` has no base in reach; None: none

    def __post_init__(self):
        for name in ("pregrasp_m", "retreat_m", "pull_distance_m", "spacing_m", "safety", "max_tcp_speed_mps",
                     "pos_tol_m", "rot_tol_rad"):
            check_number("PlannerConfig", name, getattr(self, name), positive=True)
        if not 0 < self.safety <= 1:
            raise InputError(f"planner safety factor must be in (0, 1], got {self.safety}")
        if self.max_pull_acc_mps2 is not None:
            check_number("PlannerConfig", "max_pull_acc_mps2", self.max_pull_acc_mps2, positive=True)
        if not self.opening_fractions or any(not 0 < f <= 1 for f in self.opening_fractions):
            raise InputError(f"opening fractions must be a non-empty sequence in (0, 1], got {self.opening_fractions!r}")


@dataclass(frozen=True)
class OpenPlan:
    """A validated plan to open one element.

    Attributes:
        target: the query text.
        element_id, object_id: the element and its parent.
        method: "memory", "static" or "pull".
        T_world_base: where the Panda's base stands, 4x4 (world = graph frame).
        tip_path: the Cartesian segments as UMI tip poses in the world.
        articulation: the articulation the path follows (the graph's, the static guess, or None for "pull").
        expected_opening: how far the planned path opens the element [rad or m] (None if unknown); a
            fraction (PlannerConfig.opening_fractions) of the whole when that was out of reach.
        opening_fraction: the fraction of the pull path that was planned (1.0 = all of it).
        q_path: IK joint configurations along tip_path's segments in order (shared boundary poses once), (M, 7).
        trajectory: the validated 1 kHz JointTrajectory.
        check: Pinocchio's check of q_path against the TCP targets.
        retreat_line_dev_m: largest TCP distance of the timed retreat from the straight back-off line [m].
        pregrasp_line_dev_m: the same for the pre-grasp line [m].
        approach_clearance_m: smallest link-to-box distance along the approach move [m].
        clearance_m: per timed move ("approach", "pregrasp", "grasp", "pull", "release", "retreat", "stow"), the
            smallest clearance of the checked bodies (executor.scene_collision.bodies_for) to the memory's
            collision world [m], every move sampled finely (SceneCollision.path_clearance); empty where the memory
            has no collision world or PlannerConfig.scene_collision is off.
        validation: the limit usage of the trajectory.
        placement: the base search's figures.
        retrieval: the retrieval's figures.
        timings_s: planning compute per stage [s]: retrieve, retarget, place, ik, check, timing, validate, total.
        grip_roll_rad: how far the pull lets a bar handle turn between the pads [rad] (executor.bar_grip): 0 where
            the hand keeps the demonstrated orientation.
    """

    target: str
    element_id: str
    object_id: str
    method: str
    T_world_base: np.ndarray
    tip_path: TipPath
    articulation: Articulation | None
    expected_opening: float | None
    opening_fraction: float
    q_path: np.ndarray
    trajectory: JointTrajectory
    check: PinocchioCheck
    retreat_line_dev_m: float
    pregrasp_line_dev_m: float
    approach_clearance_m: float
    validation: ValidationReport
    placement: Placement
    retrieval: Retrieval
    timings_s: dict
    clearance_m: dict = field(default_factory=dict)
    grip_roll_rad: float = 0.0


class Planner:
    """The robot models one planner owns: the MuJoCo planning model (mink IK, collision queries; executor.ik) and
    the Pinocchio Panda (kinematics, dynamics for the timing), both in the robot base frame.

    Their scratch data is not re-entrant: one Planner per thread. Building one takes about 0.15 s the first time
    in a process and about 12 ms after (the URDF is parsed once). ``plan_open(..., planner=None)`` builds its
    own; pass one to plan many times (executor.stances does).
    """

    def __init__(self, pm: PlanningModel | None = None, pin_model: PandaPinocchio | None = None):
        self.pm = pm if pm is not None else PlanningModel()
        self.pin = pin_model if pin_model is not None else load_pinocchio()

    def scene(self, graph: SceneGraph, config: PlannerConfig | None = None) -> SceneCollision | None:
        """The arm against the memory's collision world (executor.scene_collision) on this planner's model; None
        where the memory has none or the config turns it off."""
        cfg = config or PlannerConfig()
        world = getattr(graph, "collision_world", None) if cfg.scene_collision else None
        if world is None:
            return None
        pm = self.pm
        return SceneCollision(world, pm.model, pm.data, pm.full_q, pm.arm_qpos, pm.finger_qpos)

    def plan_open(self, graph: SceneGraph, target: str, **kwargs) -> "OpenPlan":
        """``plan_open`` with this planner's models."""
        return plan_open(graph, target, planner=self, **kwargs)


def _horizontal(v: np.ndarray) -> np.ndarray | None:
    h = np.array([v[0], v[1], 0.0])
    n = float(np.linalg.norm(h))
    return None if n < 1e-9 else h / n


def grasp_frame(graph: SceneGraph, el: ElementNode) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(grasp point, approach direction, tip-y hint) for a generated path, world frame.

    Grasp point = element centroid; approach = into the parent's front (static inference's
    front-face normal, negated; without element points, the horizontal direction from the
    element towards the parent's centroid); tip y along a horizontal bar, else up.
    """
    parent = graph.objects[el.parent_id]
    c = el.centroid
    up = np.array([0.0, 0.0, 1.0])
    if len(el.points) and len(parent.points) >= 10:
        stride = max(1, int(np.ceil(len(parent.points) / FRONT_FIT_POINTS)))  # the face normal needs few points
        front = estimate_front(ObjectNode(parent.id, parent.label, points=parent.points[::stride]), el.points)
        if describe_element(el.points, front).shape == "horizontal_bar":
            up = front.right
        return c, -front.normal, up
    try:
        toward = _horizontal(parent.centroid - c)
    except GraphError:
        toward = None
    if toward is None:
        raise PlanningError(f"element {el.id}: cannot tell which way its front faces (no points on it or its parent)")
    return c, toward, up


def _pull_tip(graph: SceneGraph, el: ElementNode, method: str, cfg: PlannerConfig, travel_m: float | None = None):
    """The pull segment (tip poses), the articulation it follows, and the expected opening.

    `travel_m`: how far the task asks the grasp point to travel [m] (arc length), for the
    generated paths: "static" turns it into an angle with its guessed radius (or a distance),
    "pull" pulls that far. None: the guessed range capped at generated_opening_cap_rad, and
    PULL_DISTANCE_M.
    """
    if method == "memory":
        art = el.articulation
        pull, _ = repair_glitches(demonstrated_pull(el.trajectory, spacing_m=cfg.spacing_m), art,
                                  spacing_m=cfg.spacing_m)
        pull, _ = repair_bumps(pull, art)
        return pull, art, (None if art is None else art.range)
    point, approach, up = grasp_frame(graph, el)
    if method == "static":
        art = infer_articulation(el, graph.objects[el.parent_id])
        if art.type == "revolute":
            if travel_m is not None:
                r = np.asarray(point) - art.axis_point
                radius = float(np.linalg.norm(r - art.axis_direction * (r @ art.axis_direction)))
                opening = travel_m / max(radius, MIN_GUESSED_RADIUS_M)
            else:
                opening = min(art.range, cfg.generated_opening_cap_rad)
        else:
            opening = art.range if travel_m is None else travel_m
        return path_from_articulation(art, point, approach, opening, up_hint=up, spacing_m=cfg.spacing_m), art, opening
    distance = cfg.pull_distance_m if travel_m is None else travel_m
    return pull_path(point, approach, distance, up_hint=up, spacing_m=cfg.spacing_m), None, distance


def full_pull(graph: SceneGraph, el: ElementNode, method: str, cfg: PlannerConfig, travel_m: float | None = None):
    """The pull a plan follows before any shortening: (tip poses (M, 4, 4), articulation, expected opening, the
    pull as demonstrated and repaired, the opening the completion of a lost tail added [rad or m]).

    A memory pull is the demonstration, repaired (path_repair) and completed along its articulation to its range
    (extend_to_range); a generated one is as _pull_tip makes it (nothing added)."""
    pull, art, opening = _pull_tip(graph, el, method, cfg, travel_m)
    kept, added = pull, 0.0
    if method == "memory":
        shown = 0.0 if art is None else float(opening_along(pose_matrix(el.trajectory.poses), art).max())
        pull, added = extend_to_range(pull, art, spacing_m=cfg.spacing_m, shown=shown)
    return pull, art, opening, kept, added


def resolve_element(graph: SceneGraph, target: str, *, method: str, encoder: TextEncoder | None = None,
                    element_id: str | None = None) -> Retrieval:
    """The element a plan is for: retrieved from the target text, or ``element_id`` (which must carry what
    the method needs: TargetNotFound otherwise)."""
    if element_id is None:
        return retrieve_element(graph, target, method=method, encoder=encoder)
    return _given_element(graph, target, element_id, method)


def door_sweep(graph: SceneGraph, el: ElementNode, art, grasp_path_world: np.ndarray) -> DoorSweep | None:
    """The space a revolute articulation's door sweeps along the planned pull (executor.sweep); None for a
    prismatic joint, no articulation, or a parent object without points."""
    if art is None or art.type != "revolute":
        return None
    parent = graph.objects.get(el.parent_id)
    if parent is None or not len(parent.points):
        return None
    extent = door_extent(graph, el, art.axis_point, art.axis_direction, grasp_path_world[:1])
    return door_sweep_points(art.axis_point, art.axis_direction, grasp_path_world, extent)


def door_extent(graph: SceneGraph, el: ElementNode, axis_point_world: np.ndarray, axis_direction_world: np.ndarray,
                fallback_world: np.ndarray) -> tuple[float, float]:
    """The door's extent (lo, hi) [m] along its axis (executor.sweep.door_axial_extent) from the graph: the
    parent object's points, cut at the object's other elements in line; ``fallback_world`` (K, 3) stands in
    for the element's or the parent's points where they have none."""
    parent = graph.objects[el.parent_id]
    mine = el.points if len(el.points) else fallback_world
    others = [o.points for o in graph.elements.values() if o.parent_id == el.parent_id and o.id != el.id]
    return door_axial_extent(axis_point_world, axis_direction_world, mine,
                             parent.points if len(parent.points) else fallback_world, others)


def _given_element(graph: SceneGraph, target: str, element_id: str, method: str) -> Retrieval:
    """A Retrieval for an element chosen by id (not by text), checked for what `method` needs."""
    if element_id not in graph.elements:
        raise TargetNotFound(f"the graph has no element {element_id!r}", target=target)
    el = graph.elements[element_id]
    if not usable(el, graph, METHOD_REQUIREMENT[method]):
        raise TargetNotFound(f"element {element_id} (of {graph.objects[el.parent_id].label!r}) lacks what method "
                             f"{method!r} needs", target=target)
    return Retrieval(target, element_id, el.parent_id, 1.0, 1.0, ((element_id, 1.0),))


def _solve_ik(ik: DiffIK, q_ref: np.ndarray, q_seed: np.ndarray, T_base_tcp: np.ndarray, segments: list[tuple[str, slice]],
              rng: np.random.Generator, cfg: PlannerConfig) -> IKTrack:
    err: IKFailed | None = None
    for attempt in range(IK_RESTARTS + 1):
        q0 = q_seed if attempt == 0 else np.clip(q_seed + rng.normal(0.0, RESTART_NOISE_RAD, 7),
                                                 FRANKA_LIMITS.q_min + 0.05, FRANKA_LIMITS.q_max - 0.05)
        track = ik.track(q0, T_base_tcp, q_ref, key_poses=tuple(sl.stop - 1 for _, sl in segments),
                         stop_beyond=(cfg.pos_tol_m, cfg.rot_tol_rad))
        try:
            for name, sl in segments:
                check_track(IKTrack(track.q[sl], track.pos_err_m[sl], track.rot_err_rad[sl], 0), name,
                            cfg.pos_tol_m, cfg.rot_tol_rad)
            return track
        except IKFailed as e:
            err = e
    raise err


def clear_start(pm, start_poses: tuple[np.ndarray, ...], scene: SceneCollision | None = None,
                graph: SceneGraph | None = None) -> tuple[np.ndarray | None, CollisionError | None]:
    """The first start configuration (7,) [rad] whose links clear the planning model's boxes (set for the
    base in question) and whose links, hand and fingers (open: the arm rests so before the approach) clear the
    scanned scene (``scene``, its base set), and None; or None and the CollisionError of the last one tried. The
    fingers count here though the moves do not check them (executor.scene_collision): at rest they are nowhere
    near the target's front, and a fresh scene sequence's robot started with a finger pad in a drawer (239 N at
    the first period)."""
    err = None
    for q in start_poses:
        clearance, link, obstacle = pm.clearance(q[None])
        if clearance < APPROACH_CLEARANCE_M:
            err = CollisionError("start", clearance, (link, obstacle))
            continue
        if scene is not None:
            hit = scene.clearance(q[None], REST_BODIES, finger_width_m=GRIPPER_OPEN_M)
            if hit.clearance_m < SCENE_CLEARANCE_M:
                err = SceneCollisionError("start", hit.clearance_m, hit.body, hit.describe(graph),
                                          point_world=hit.point_world)
                continue
        return q, None
    return None, err


def hand_zone(graph: SceneGraph, el: ElementNode) -> ObstacleBox:
    """The target object's box (its element's points included; world) grown by HAND_ZONE_MARGIN_M: where the
    hand, holding or about to hold the element, is not checked against the scanned scene (its front, its handle,
    its closed leaf); everything else the scan saw is (a neighbour whose front stands proud of the target's)."""
    pts = graph.objects[el.parent_id].points
    if len(el.points):  # a handle standing proud of what the object's points hold
        pts = np.concatenate([pts, el.points])
    box = box_from_points(el.parent_id, pts)
    return ObstacleBox(box.object_id, box.T_world_box, box.half_extents_m + HAND_ZONE_MARGIN_M)


def _check_arm_clearance(pm, q_path: np.ndarray, segments: list[tuple[str, slice]], tip: TipPath,
                         scene: SceneCollision | None = None, graph: SceneGraph | None = None,
                         zone: ObstacleBox | None = None) -> None:
    """Raise CollisionError where a configuration of the IK path brings the arm within SELF_CLEARANCE_M of
    itself (self_collision: the pre-grasp and the retreat, from the release on, with the fingers open, the pull
    with them half open, closed on the handle; an open finger meets link 5 when the wrist folds), or a link
    into the floor. The IK's collision limit keeps links off the floor where it can, not always: a rollout's
    short retreat under an oven door ended with link 6 3.5 mm into it (the floor is exact; the boxes, drawn
    round the furniture, are not checked here)."""
    for stage, sl in segments:
        width = tip.open_width_m if stage != "pull" else 0.5 * tip.open_width_m
        distance, geom1, geom2 = pm.self_clearance(q_path[sl], width)
        if distance < SELF_CLEARANCE_M:
            raise CollisionError(stage, distance, (geom1, geom2), self_collision=True)
        distance, geom = pm.floor_clearance(q_path[sl])
        if distance < 0.0:
            raise CollisionError(stage, distance, (geom, "floor"))
        if scene is not None:
            checks = [(scene.path_clearance(q_path[sl], bodies_for(stage)), SCENE_CLEARANCE_M)]
            if zone is not None and stage not in HAND_CHECKED_STAGES:
                checks.append((scene.path_clearance(q_path[sl], HAND_BODIES, ignore=zone), HAND_SCENE_CLEARANCE_M))
            for hit, least in checks:
                if hit.clearance_m < least:
                    raise SceneCollisionError(stage, hit.clearance_m, hit.body, hit.describe(graph),
                                              point_world=hit.point_world)


def _move_clearance(pm, seg: TimedSegment) -> tuple[float, str, str]:
    step = max(1, int(round(CLEARANCE_SAMPLE_S / DT_S)))
    return pm.clearance(np.r_[seg.q[::step], seg.q[-1:]])


def _approach(pm, pin_model: PandaPinocchio, ik: DiffIK, q_start: np.ndarray, q_goal: np.ndarray,
              has_boxes: bool, cfg: PlannerConfig, scene: SceneCollision | None = None,
              graph: SceneGraph | None = None, stage: str = "approach") -> tuple[TimedSegment, float]:
    """The move from rest at `q_start` to the pre-grasp configuration `q_goal`, and its clearance [m].

    First the jerk-limited joint-space move (ruckig). If it brings an arm link into an obstacle
    box, the move is made in Cartesian space instead: a straight TCP line from the start pose to
    the pre-grasp pose (slerped orientation), solved by the collision-aware mink IK (links keep
    away from the boxes) with the posture blending from start to goal, and timed by toppra.

    Raises:
        CollisionError: the Cartesian approach still comes closer than APPROACH_CLEARANCE_M.
    """
    direct = point_to_point(q_start, q_goal, safety=cfg.safety, pin_model=pin_model)
    if not has_boxes and scene is None:
        return direct, float("inf")
    clearance, link, obstacle = _move_clearance(pm, direct)
    if clearance >= APPROACH_CLEARANCE_M and _scene_clear(scene, direct, stage):
        return direct, clearance
    from scipy.spatial.transform import Rotation, Slerp

    T0, T1 = pin_model.tcp_pose(q_start), pin_model.tcp_pose(q_goal)
    n = max(2, int(np.ceil(np.linalg.norm(T1[:3, 3] - T0[:3, 3]) / APPROACH_SPACING_M)) + 1)
    s = np.linspace(0.0, 1.0, n)
    rot = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([T0[:3, :3], T1[:3, :3]])))(s).as_matrix()
    poses = np.repeat(np.eye(4)[None], n, axis=0)
    poses[:, :3, :3] = rot
    poses[:, :3, 3] = T0[:3, 3] + s[:, None] * (T1[:3, 3] - T0[:3, 3])
    posture = q_start + s[:, None] * (q_goal - q_start)
    track = ik.track(q_start, poses, posture)
    q_line = np.r_[q_start[None], track.q[1:-1], q_goal[None]]
    seg = time_path(q_line, pin_model, safety=cfg.safety, max_tcp_speed_mps=cfg.max_tcp_speed_mps)
    clearance2, link2, obstacle2 = _move_clearance(pm, seg)
    if clearance2 < APPROACH_CLEARANCE_M:
        raise CollisionError(stage, clearance2, (link2, obstacle2))
    if scene is not None:
        hit = scene.path_clearance(seg.q, bodies_for(stage))
        if hit.clearance_m < SCENE_CLEARANCE_M:
            raise SceneCollisionError(stage, hit.clearance_m, hit.body, hit.describe(graph),
                                      point_world=hit.point_world)
    return seg, clearance2


def _moving_part(graph: SceneGraph, el: ElementNode, art, tip: TipPath, segments) -> tuple[MovingPart | None, np.ndarray | None]:
    """The target's moving part (executor.moving_part) and its opening at each IK pose of the path (pre-grasp 0,
    the pull's along the articulation, the retreat's the last); (None, None) without an articulation."""
    if art is None:
        return None, None
    pull = tip.pull
    axis_point, axis_dir = np.asarray(art.axis_point, float), np.asarray(art.axis_direction, float)
    extent = door_extent(graph, el, axis_point, axis_dir, pull[:1, :3, 3]) if art.type == "revolute" else (0.0, 0.0)
    part = moving_part(art, pull[0], extent, name=f"{graph.objects[el.parent_id].label} ({el.parent_id})'s moving part")
    opened = opening_along(pull, art)
    n = segments[-1][1].stop
    openings = np.zeros(n)
    sl_pull, sl_ret = segments[1][1], segments[2][1]
    openings[sl_pull] = opened[: sl_pull.stop - sl_pull.start]
    openings[sl_ret] = opened[-1]
    return part, openings


def part_bodies(grip_roll_rad: float) -> tuple[str, ...]:
    """The bodies checked against the target's moving part: the arm's links, and the hand where the pull lets the
    bar turn between the pads (executor.bar_grip: its rolled edge comes towards the leaf); never the fingers that
    hold the handle."""
    return ARM_LINKS + HAND_BODIES if grip_roll_rad > 0 else ARM_LINKS


def _check_part(scene: SceneCollision, part: MovingPart, q_path: np.ndarray, openings: np.ndarray, segments,
                graph: SceneGraph, bodies: tuple[str, ...] = ARM_LINKS) -> None:
    """SceneCollisionError where one of `bodies` on the IK path (pull and retreat) comes into the moving part at
    its opening there."""
    for stage, sl in segments[1:]:
        hit = scene.part_clearance(q_path[sl], openings[sl], part, bodies)
        if hit.clearance_m < SCENE_CLEARANCE_M:
            raise SceneCollisionError(stage, hit.clearance_m, hit.body, _part_hit(hit, part, openings[sl][hit.index]),
                                      point_world=hit.point_world)


def _part_hit(hit, part: MovingPart, opening: float) -> str:
    unit = "rad" if part.articulation.type == "revolute" else "m"
    depth = f"{-hit.clearance_m * 1e3:.1f} mm into" if hit.clearance_m < 0 else f"{hit.clearance_m * 1e3:.1f} mm from"
    x, y, z = (float(v) for v in hit.point_world)
    return f"{hit.body} {depth} {part.closed.object_id} opened {opening:.2f} {unit}, at ({x:.2f}, {y:.2f}, {z:.2f}) m"


def _timed_part_clearances(scene: SceneCollision, part: MovingPart, parts, pin_model: PandaPinocchio,
                           T_world_base: np.ndarray, graph: SceneGraph, clearance_m: dict,
                           bodies: tuple[str, ...] = ARM_LINKS) -> dict[str, float]:
    """The grasp, pull, release and retreat as timed, against the moving part (`bodies` of the arm): the pull's
    opening from the TCP's turn (or travel) about the articulation since the grasp, the others' its ends. Returns
    each move's clearance, the smaller of the scene's (clearance_m) and the part's; SceneCollisionError below
    SCENE_CLEARANCE_M."""
    art = part.articulation
    a = np.asarray(art.axis_direction, float)
    a = a / np.linalg.norm(a)
    c = np.asarray(art.axis_point, float)
    out, last = {}, 0.0
    for name, seg, _ in parts:
        if name not in ("grasp", "pull", "release", "retreat"):
            continue
        q = seg.q[scene.path_samples(seg.q)]
        if name == "pull":
            p = np.stack([(T_world_base @ pin_model.tcp_pose(qk))[:3, 3] for qk in q])
            if art.type == "revolute":
                rel = p - c
                rad = rel - np.outer(rel @ a, a)
                e1 = rad[0] / max(float(np.linalg.norm(rad[0])), 1e-9)
                openings = np.unwrap(np.arctan2(rad @ np.cross(a, e1), rad @ e1))
            else:
                openings = (p - p[0]) @ a
            last = float(openings[-1])
        else:
            openings = np.full(len(q), 0.0 if name == "grasp" else last)
        hit = scene.part_clearance(q, openings, part, bodies)
        if hit.clearance_m < SCENE_CLEARANCE_M:
            raise SceneCollisionError(name, hit.clearance_m, hit.body, _part_hit(hit, part, openings[hit.index]),
                                      point_world=hit.point_world)
        out[name] = round(min(clearance_m.get(name, np.inf), hit.clearance_m), 4)
    return out


def _check_stow(scene: SceneCollision, part: MovingPart, el: ElementNode, stow: TimedSegment, opening: float) -> None:
    """SceneCollisionError where the stow (the open hand folding back from the retreat) comes into the target's
    moving part, or its handle, where the pull left them (``opening`` [rad or m]): the scanned scene the stow is
    otherwise checked against holds them closed. The hand and fingers count (a stow swept a finger pad into the
    handle of a cabinet door it had pulled 40 % open: 370 N)."""
    handle = MovingPart(box_from_points(el.id, el.points), part.articulation)
    q = stow.q[scene.path_samples(stow.q, REST_BODIES)]
    for moving in (part, handle):
        hit = scene.part_clearance(q, np.full(len(q), opening), moving, REST_BODIES)
        if hit.clearance_m < SCENE_CLEARANCE_M:
            raise SceneCollisionError("stow", hit.clearance_m, hit.body, _part_hit(hit, moving, opening),
                                      point_world=hit.point_world)


def _scene_clear(scene: SceneCollision | None, seg: TimedSegment, stage: str) -> bool:
    return scene is None or scene.path_clearance(seg.q, bodies_for(stage)).clearance_m >= SCENE_CLEARANCE_M


def scene_clearances(scene: SceneCollision, parts, graph: SceneGraph | None = None,
                     zone: ObstacleBox | None = None) -> dict[str, float]:
    """Per timed move (name, TimedSegment, finger widths), the smallest clearance [m] of its checked bodies to the
    scanned scene (bodies_for), and of the hand outside `zone` (hand_zone) in the moves bodies_for leaves it out of,
    sampled finely; SceneCollisionError where one comes closer than SCENE_CLEARANCE_M."""
    out = {}
    for name, seg, (w0, w1) in parts:
        hit = scene.path_clearance(seg.q, bodies_for(name), finger_width_m=min(w0, w1))
        if zone is not None and name not in HAND_CHECKED_STAGES:  # the IK poses kept it HAND_SCENE_CLEARANCE_M off
            hand = scene.path_clearance(seg.q, HAND_BODIES, ignore=zone)
            hit = hand if hand.clearance_m < hit.clearance_m else hit
        if hit.clearance_m < SCENE_CLEARANCE_M:
            raise SceneCollisionError(name, hit.clearance_m, hit.body, hit.describe(graph),
                                      point_world=hit.point_world)
        out[name] = min(out.get(name, np.inf), round(hit.clearance_m, 4))
    return out


def interpolation_gap(pin_model: PandaPinocchio, q: np.ndarray, T_base_tcp: np.ndarray) -> tuple[float, int]:
    """The largest distance [m] between the TCP at the joint-space midpoint of consecutive configurations q
    (M, 7) [rad] and the midpoint of their TCP poses T_base_tcp (M, 4, 4), and the index k of the pair (k, k+1)."""
    q = np.asarray(q, dtype=float)
    p = np.asarray(T_base_tcp, dtype=float)[:, :3, 3]
    if len(q) < 2:
        return 0.0, 0
    mid = 0.5 * (q[1:] + q[:-1])
    gaps = np.array([np.linalg.norm(pin_model.tcp_pose(m)[:3, 3] - 0.5 * (a + b))
                     for m, a, b in zip(mid, p[:-1], p[1:])])
    k = int(np.argmax(gaps))
    return float(gaps[k]), k


def _time_pull(q_pull: np.ndarray, tip: TipPath, pin_model: PandaPinocchio,
               cfg: PlannerConfig) -> tuple[TimedSegment, TimedSegment]:
    """The "grasp" and "pull" stages along the pull's IK configurations (K, 7) [rad].

    A pinch: the grasp is a dwell while the fingers close, then the whole pull is timed. A hook: the
    grasp is the first HOOK_ENGAGE_M of the pull (TCP arc length, at least one path step) at
    HOOK_ENGAGE_SPEED_MPS, taking up the fingers' play in the pocket against the wall they push
    (at pull speed they would strike it), and the pull is the rest.
    """
    if tip.grasp.mode == "hook" and len(q_pull) >= 3:
        k = _arc_index(tip.tcp("pull"), HOOK_ENGAGE_M)
        engage = time_path(q_pull[: k + 1], pin_model, safety=cfg.safety, max_tcp_speed_mps=HOOK_ENGAGE_SPEED_MPS,
                           max_tcp_acc_mps2=cfg.max_pull_acc_mps2)
        push = time_path(q_pull[k:], pin_model, safety=cfg.safety,
                         max_tcp_speed_mps=min(cfg.max_tcp_speed_mps, HOOK_PUSH_SPEED_MPS),
                         max_tcp_acc_mps2=cfg.max_pull_acc_mps2)
        return engage, push
    pull = time_path(q_pull, pin_model, safety=cfg.safety, max_tcp_speed_mps=cfg.max_tcp_speed_mps,
                     max_tcp_acc_mps2=cfg.max_pull_acc_mps2)
    return dwell(q_pull[0], cfg.dwell_s), pull


def _arc_index(T_tcp: np.ndarray, length_m: float) -> int:
    """Index of the first pose (4x4 each, (K >= 3, 4, 4)) at least `length_m` [m] of TCP travel from the first,
    kept within 1..K-2 so that both parts of a split path have two poses."""
    p = T_tcp[:, :3, 3]
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))]
    return int(np.clip(np.searchsorted(s, length_m), 1, len(T_tcp) - 2))


def _time_release(pin_model: PandaPinocchio, q_ret: np.ndarray, T_base_ret: np.ndarray, tip: TipPath,
                  cfg: PlannerConfig) -> tuple[TimedSegment, TimedSegment, float]:
    """The "release" and "retreat" stages along the retreat's IK configurations (K, 7) [rad] of TCP poses
    T_base_ret (K, 4, 4), and the retreat's largest TCP distance from its line [m].

    A pinch: the release is a dwell while the fingers open, then the retreat line (RETREAT_LINE_TOL_M).
    A hook: the release backs the fingers out of the pocket (the first fingertip reach +
    HOOK_RELEASE_CLEARANCE_M of the line, at least one path step) at HOOK_ENGAGE_SPEED_MPS, in the
    compliant release stage (a rubber pad dragged out along a pocket wall at speed wedges against it), and
    the retreat is the rest, held to the line as tightly as the pre-grasp.
    """
    if tip.grasp.mode == "hook" and len(q_ret) >= 3:
        k = _arc_index(T_base_ret, tip.grasp.fingertip_reach_m + HOOK_RELEASE_CLEARANCE_M)
        out = time_path(q_ret[: k + 1], pin_model, safety=cfg.safety, max_tcp_speed_mps=HOOK_ENGAGE_SPEED_MPS)
        retreat, dev = _line_move(pin_model, q_ret[k:], T_base_ret[k:], PREGRASP_LINE_TOL_M, cfg)
        return out, retreat, dev
    retreat, dev = _line_move(pin_model, q_ret, T_base_ret, RETREAT_LINE_TOL_M, cfg)
    return dwell(q_ret[0], cfg.dwell_s), retreat, dev


def _line_deviation(pin_model: PandaPinocchio, seg: TimedSegment, T_base_start: np.ndarray,
                    T_base_end: np.ndarray) -> float:
    """Largest TCP distance [m] of a joint-space move from the segment between its end poses."""
    a, b = T_base_start[:3, 3], T_base_end[:3, 3]
    ab = b - a
    L2 = max(float(ab @ ab), 1e-12)
    worst = 0.0
    for q in np.r_[seg.q[:: max(1, len(seg) // 40)], seg.q[-1:]]:
        p = pin_model.tcp_pose(q)[:3, 3]
        t = np.clip((p - a) @ ab / L2, 0.0, 1.0)
        worst = max(worst, float(np.linalg.norm(p - (a + t * ab))))
    return worst


def _line_move(pin_model: PandaPinocchio, q_line: np.ndarray, T_base_line: np.ndarray, tol_m: float,
               cfg: PlannerConfig) -> tuple[TimedSegment, float]:
    """A straight Cartesian segment (IK'd configurations (K, 7) of poses (K, 4, 4)): a ruckig move between its
    ends if the TCP stays within ``tol_m`` of the line, else toppra along the configurations. Returns it and
    its largest TCP distance from the line [m]."""
    seg = point_to_point(q_line[0], q_line[-1], safety=cfg.safety, pin_model=pin_model)
    dev = _line_deviation(pin_model, seg, T_base_line[0], T_base_line[-1])
    if dev > tol_m:
        seg = time_path(q_line, pin_model, safety=cfg.safety, max_tcp_speed_mps=cfg.max_tcp_speed_mps)
        dev = _line_deviation(pin_model, seg, T_base_line[0], T_base_line[-1])
    return seg, dev


def plan_open(graph: SceneGraph, target: str, *, method: str = "memory", q_start: np.ndarray | None = None,
              rng: np.random.Generator | None = None, seed: int = 0, encoder: TextEncoder | None = None,
              config: PlannerConfig | None = None, element_id: str | None = None,
              travel_m: float | None = None, span: tuple[float, float] = (0.0, 1.0),
              extra_boxes: Sequence[ObstacleBox] = (), stow_boxes: Sequence[ObstacleBox] | None = None,
              kept_fallback: bool = True, planner: Planner | None = None) -> OpenPlan:
    """Plan the Panda's motion to open the element ``target`` names.

    Args:
        graph: the embedded scene-graph memory (world frame, z up, floor at z = 0). The parts its elements'
            joint states say stand open (the target's own excepted) are planned round where they stand
            (executor.opened_parts.with_opened_parts); the graph itself is not changed.
        target: natural-language target, e.g. "microwave", "open the fridge", "the left cabinet door".
        method: "memory" (the demonstrated path), "static" (the static-inference articulation) or "pull".
        q_start: the arm's current joints [rad] (7,), at rest; the plan starts there. None (a simulated
            arm placed at the chosen base): the first of START_POSES that is clear of the obstacle
            boxes at that base.
        rng: randomness for IK restarts (perturbed seeds); ``np.random.default_rng(seed)`` if None.
        seed: seed of the default rng.
        encoder: the graph's text encoder (loaded by name from graph.meta if None).
        config: planner settings.
        element_id: plan for this element node instead of retrieving `target` (it must still
            carry what the method needs: TargetNotFound otherwise).
        travel_m: how far the task asks the grasp point to travel [m] (generated paths only).
        span: plan only this part of the pull, (start, end) arc-length fractions of the whole (the part one
            stance of a multi-stance opening takes: executor.stances); not (0, 1): no shorter-opening fallback.
        extra_boxes: obstacles beyond the graph's (world frame): a door already opened by an earlier stance. The
            parts the memory's joint states say stand open need none: plan_open applies them itself (above).
        stow_boxes: None, or end with a "stow" move back to the start pose (before the base drives on),
            kept clear of the graph's boxes, ``extra_boxes`` and these (the door as this plan leaves it);
            where that move collides, the plan ends at the retreat as usual.
        kept_fallback: where the pull was completed along its articulation (path_repair.extend_to_range), try
            the demonstrated pull as kept after every fraction of the completed one (False: do not).
        planner: the robot models to plan with (Planner); None: a new one.

    Raises:
        TargetNotFound, AmbiguousTarget: retrieval failed.
        Unreachable: no base placement reaches the path.
        IKFailed: the fine IK misses a pose by more than the tolerance (from every base tried).
        CollisionError: the joint-space approach hits an obstacle box.
        LimitViolation: the trajectory breaks a limit (it is never returned).
        PlanningError: toppra or ruckig found no timing (the pull: from every base tried).
    """
    if method not in METHODS:
        raise InputError(f"unknown method {method!r}: choose one of {', '.join(METHODS)}")
    cfg = config or PlannerConfig()
    rng = rng if rng is not None else np.random.default_rng(seed)
    if q_start is None:
        start_poses = START_POSES
    else:
        q_start = np.array(q_start, dtype=float)
        if q_start.shape != (7,) or not FRANKA_LIMITS.within_position_limits(q_start):
            raise InputError(f"q_start must be 7 joint positions within the Franka limits, got {q_start.tolist()}")
        start_poses = (q_start,)
    planner = planner if planner is not None else Planner()
    pin_model = planner.pin
    timings: dict[str, float] = {}
    t_all = t0 = time.perf_counter()

    def lap(name: str) -> None:  # stages repeated for a shorter opening add up
        nonlocal t0
        t = time.perf_counter()
        timings[name] = timings.get(name, 0.0) + t - t0
        t0 = t

    retrieval = resolve_element(graph, target, method=method, encoder=encoder, element_id=element_id)
    el = graph.elements[retrieval.element_id]
    lap("retrieve")
    # What the memory's joint states say stands open, the target's own part excepted (its plan starts where its
    # demonstration did): every check below plans on a copy whose collision world has those parts cut out where
    # they were scanned and marked where they stand, with their boxes among the obstacles (executor.opened_parts).
    # Nothing open: the graph itself. A graph already opened so (with_opened_parts' copy) is not opened twice.
    graph, opened = with_opened_parts(graph, exclude=(el.id,))
    if opened.parts:
        lap("opened")

    # A demonstration whose tail was lost is carried on along its articulation to the range (path_repair); if
    # the completed path is out of reach, the demonstrated one as kept is tried last.
    pull_full, art, opening, pull_kept, added = full_pull(graph, el, method, cfg, travel_m)
    # Pinch a handle, or hook closed fingers into a recessed pull (a flush element on a sliding part).
    grasp = choose_grasp(el.points, graph.objects[el.parent_id].points, pull_full[0], art)
    boxes = obstacle_boxes(graph) + opened.boxes + list(extra_boxes)
    pm = planner.pm
    scene = planner.scene(graph, cfg)
    if scene is not None:
        from executor.scene_limit import SceneCollisionLimit
    zone = None if scene is None else hand_zone(graph, el)
    base_clear = None if scene is None else (lambda xys, h: scene.base_clearance(xys, h) >= BASE_SCENE_CLEARANCE_M)

    def arm_clear(T_world_base: np.ndarray, q: np.ndarray) -> bool:
        scene.set_base(T_world_base)
        return scene.clearance(q, ARM_LINKS).clearance_m >= -COARSE_SCENE_TOLERANCE_M
    failure: Unreachable | IKFailed | CollisionError | None = None
    shown_failure = None  # the last failure with the demonstrated orientation
    held_whole = None  # the (path, fraction) a roll held the hand over entirely (a larger roll adds nothing)

    def path_key(path, fraction):
        return (id(path), float(fraction))
    retreats = (cfg.retreat_m,) + ((SHORT_RETREAT_M,) if cfg.retreat_m > SHORT_RETREAT_M else ())
    if tuple(span) != (0.0, 1.0):  # one stance's part: no shorter-opening fallbacks
        paths = [(path_span(pull_full, float(span[0]), float(span[1])), 1.0, float(span[1]) - float(span[0]))]
    else:
        paths = [(pull_full, f, f) for f in cfg.opening_fractions]
        if added and kept_fallback:
            paths.append((pull_kept, 1.0, 1.0 - added / art.range))
    # A bar along its hinge may turn between the pads: where the demonstrated orientation is out of reach, the same
    # path with the hand held while the door turns (executor.bar_grip), before a shorter opening.
    # Only where the rolled hand can be checked against the leaf (the moving part needs the collision world).
    rolls = (0.0,) + (GRIP_ROLLS_RAD if scene is not None and rolls_in_grip(el, art, grasp, pull_full[0]) else ())
    attempts = [(path, f, of, roll, r) for path, f, of in paths for roll in rolls for r in retreats]
    for path, truncate_fraction, fraction, roll, retreat_m in attempts:
        # A shorter pull (the first `fraction` of the opening) when the whole one is out of reach; a shorter
        # retreat first when only the retreat was (the hand under a drop-down door backs off towards the floor).
        if retreat_m != cfg.retreat_m and not (isinstance(failure, (IKFailed, CollisionError))
                                               and failure.stage == "retreat"):
            continue
        pull_tip = truncate_path(path, truncate_fraction)
        grip_roll = 0.0
        if roll > 0:
            if held_whole == path_key(path, truncate_fraction):
                continue  # a smaller roll already held the hand over this whole pull: the same path again
            pull_tip, grip_roll = rolled_pull(pull_tip, art, roll)
            if grip_roll < roll:
                held_whole = path_key(path, truncate_fraction)
        if grasp.mode == "hook":  # pushed along the articulation's line, not the tracked path
            pull_tip = hook_pull(pull_tip, art, spacing_m=cfg.spacing_m)
        tip = build_tip_path(pull_tip, pregrasp_m=cfg.pregrasp_m, retreat_m=retreat_m, spacing_m=cfg.spacing_m,
                             grasp=grasp)
        na, npull, nr = len(tip.pregrasp), len(tip.pull), len(tip.retreat)
        # Boundary poses are shared: the last pre-grasp pose is the first pull pose, and so on.
        T_world_tcp = np.concatenate([tip.tcp("pregrasp"), tip.tcp("pull")[1:], tip.tcp("retreat")[1:]])
        segments = [("pregrasp", slice(0, na)), ("pull", slice(na - 1, na - 1 + npull)),
                    ("retreat", slice(na + npull - 2, na + npull - 2 + nr))]
        sweep = door_sweep(graph, el, art, tip.tcp("pull")[:, :3, 3])
        part, part_openings = _moving_part(graph, el, art, tip, segments) if scene is not None else (None, None)
        lap("retarget")
        track = None
        tried_bases: list[np.ndarray] = []  # base poses the fine IK tried on this path: not tried again
        # The fallback grid is searched when the default one has no base in reach, or none the fine IK (with
        # collisions) follows the path from; a base of both grids that failed on the first is not tried again (the
        # same coarse seed, the same fine IK).
        for grid in (cfg.grid,) + (() if cfg.fallback_grid is None else (cfg.fallback_grid,)):
            try:
                bases = ranked_bases(T_world_tcp, boxes, pin_model, grid=grid, pos_tol_m=cfg.pos_tol_m,
                                     rot_tol_rad=cfg.rot_tol_rad, door_sweep=sweep, base_clear=base_clear,
                                     arm_clear=None if scene is None else arm_clear)
            except Unreachable as e:
                failure = e
                lap("place")
                continue
            lap("place")
            tried = 0
            for placement in bases:
                if tried == MAX_BASES_TRIED:
                    break
                T_world_base = placement.T_world_base
                if any(np.allclose(T_world_base, T, atol=1e-9) for T in tried_bases):
                    continue
                T_base_world = np.linalg.inv(T_world_base)
                pm.set_obstacles([b.in_frame(T_base_world) for b in boxes], floor_z_m=-float(T_world_base[2, 3]))
                if scene is not None:
                    scene.set_base(T_world_base)
                # The arm arrives at rest in q_start: a base that puts it inside furniture is no base.
                q_start, blocked = (clear_start(pm, start_poses, scene, graph) if boxes or scene is not None
                                    else (start_poses[0], None))
                if blocked is not None:
                    failure = blocked
                    continue
                tried += 1
                tried_bases.append(T_world_base)
                ik = DiffIK(pm, placement.q_seed, collision=cfg.collision,
                            extra_limits=() if scene is None else (SceneCollisionLimit(scene),))
                T_base_tcp = T_base_world @ T_world_tcp
                q_ref = posture_reference(placement, len(T_base_tcp))
                try:
                    track = _solve_ik(ik, q_ref, placement.q_seed, T_base_tcp, segments, rng, cfg)
                    gap, k_gap = interpolation_gap(pin_model, track.q, T_base_tcp)
                    if gap > IK_INTERP_TOL_M:  # a branch jump between two poses: this base's failure
                        stage, sl = next((name, sl) for name, sl in reversed(segments) if sl.start <= k_gap)
                        raise IKFailed(stage, k_gap - sl.start, gap, 0.0, IK_INTERP_TOL_M, cfg.rot_tol_rad)
                    _check_arm_clearance(pm, track.q, segments, tip, scene, graph, zone)
                    if part is not None:
                        _check_part(scene, part, track.q, part_openings, segments, graph, part_bodies(grip_roll))
                    # The pull is timed here: a joint path toppra cannot keep within the limits (a tight turn of
                    # the arm) is as much this base's failure as an IK miss, and the next base may not have it.
                    t_pull = time.perf_counter()
                    grasp_seg, pull = _time_pull(track.q[segments[1][1]], tip, pin_model, cfg)
                    # So is an approach that cannot reach the pre-grasp clear of the boxes and the scene.
                    approach, clearance = _approach(pm, pin_model, ik, q_start, track.q[segments[0][1]][0],
                                                    bool(boxes), cfg, scene, graph)
                    pull_timing_s = time.perf_counter() - t_pull
                    break
                except (IKFailed, PlanningError) as e:  # SceneCollisionError included
                    failure, track = e, None
            lap("ik")
            if track is not None:
                break
        if track is not None:
            break
        if roll == 0.0:
            shown_failure = failure
    else:
        # What the demonstrated orientation last met: a rolled hand's miss says less about the scene than that.
        raise shown_failure or failure
    opening = None if opening is None else opening * fraction
    q_path = track.q

    check = check_ik_solution(pin_model, q_path, T_world_tcp, T_world_base)
    check.raise_if_beyond("path", cfg.pos_tol_m, cfg.rot_tol_rad, q=q_path)
    lap("check")

    q_pre, q_pull, q_ret = (q_path[sl] for _, sl in segments)
    pre, pre_dev = _line_move(pin_model, q_pre, T_base_tcp[segments[0][1]], PREGRASP_LINE_TOL_M, cfg)
    release, retreat, dev = _time_release(pin_model, q_ret, T_base_tcp[segments[2][1]], tip, cfg)
    w_open, w_closed = tip.open_width_m, tip.closed_width_m
    parts = [
        ("approach", approach, (w_open, w_open)),
        ("pregrasp", pre, (w_open, w_open)),
        ("grasp", grasp_seg, (w_open, w_closed)),
        ("pull", pull, (w_closed, w_closed)),
        ("release", release, (w_closed, w_open)),
        ("retreat", retreat, (w_open, w_open)),
    ]
    if stow_boxes is not None:  # the arm folds back to its start pose with the door where this plan left it
        pm.set_obstacles([b.in_frame(T_base_world) for b in [*boxes, *stow_boxes]],
                         floor_z_m=-float(T_world_base[2, 3]))
        try:
            stow, _ = _approach(pm, pin_model, ik, retreat.q[-1], q_start, True, cfg, scene, graph, stage="stow")
            if part is not None:
                _check_stow(scene, part, graph.elements[el.id], stow, float(part_openings[-1]))
            parts.append(("stow", stow, (w_open, w_open)))
        except CollisionError:  # the opened door stands in the way: the arm stays where the retreat left it
            pass
    clearance_m = {} if scene is None else scene_clearances(scene, parts, graph, zone)
    if part is not None:  # the timed moves against the part as it opens
        clearance_m.update(_timed_part_clearances(scene, part, parts, pin_model, T_world_base, graph, clearance_m,
                                                  part_bodies(grip_roll)))
    traj = assemble(parts, T_world_base)
    lap("timing")
    timings["ik"] -= pull_timing_s  # the pull's and the approach's timing ran inside the base loop: count it as timing
    timings["timing"] += pull_timing_s

    validation = validate_trajectory(traj, pin_model, q_start=q_start)
    lap("validate")
    timings["total"] = time.perf_counter() - t_all
    return OpenPlan(target, el.id, el.parent_id, method, T_world_base, tip, art, opening, float(fraction), q_path,
                    traj, check,
                    dev, pre_dev, float(clearance), validation, placement, retrieval, timings, clearance_m,
                    grip_roll)
