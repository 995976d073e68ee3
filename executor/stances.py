"""Opening a side-hinged door from two stances of a mobile base: pull part way, let go, drive, take it again.

A fixed base reaches a wide door's whole swing only rarely. A fridge door swung 80-90 deg carries its
handle from in front of the cabinet round to beside the hinge, about a metre, and the base has to stay
out of the door's way meanwhile (executor.sweep): in the 100 rollout cases six of the ten fridges had no
base from which the arm could follow the whole demonstrated pull. People step along as such a door opens.

``plan_open_in_stances`` first plans the usual single stance (``plan_open``). When that finds no base
(unreachable, IK, timing or collision), it splits the demonstrated pull at an arc-length fraction: the
first stance pulls the first part, lets go, retreats and folds the arm back to its start pose ("stow");
the base then drives, with the arm held, to a second stance, which takes the handle where the first left
it (the demonstrated path's pose there) and pulls the rest. The second stance's planning sees the door
where the first leaves it (``door_leaf_box``): its arm keeps clear of the open leaf, its base of the rest
of the swing. The drive between the stances is a straight line in x, y and yaw; it is checked before
anything moves: the column's footprint and the stowed arm stay clear of the furniture and the open door
(``drive_clearance``). The second stance may stand where the first did (a regrasp without driving). What the
memory's joint states say stands open besides the target (executor.opened_parts) both stances plan round
(plan_open applies it) and the drive is checked against (the open parts' boxes and the opened collision world).

Executing (``execute_stances``), the second stance does not start against an arm that may still move: after
the drive the arm is held until it is at rest (executor.execute.hold_until_rest, bounded by REST_TIMEOUT_S of
robot time), its measured joints are read, and where they are further than the start tolerance from the
planned start the second stance is re-planned from them (``StancePlan.replan``: plan_open with that
q_start), so the trajectory that runs starts where the arm is.

Only for side-hinged doors (a vertical axis): a drop-down door's leaf is no upright box and its swing
leaves no room to step along. Everything comes from the graph (the element's articulation and trajectory,
the objects' points); nothing from the simulator.

Where neither opens the whole door, one stance plans a shorter part of it (LAST_RESORT_FRACTIONS of the
planner), and last the demonstrated pull as kept, without the part its articulation completed: the end of
a drop-down door's swing is out of every base's reach.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import partial
from typing import Callable

import numpy as np

from artisg.errors import InputError
from artisg.memory import SceneGraph
from executor.errors import CollisionError, IKFailed, PlanningError, Unreachable
from executor.control import JointImpedanceController
from executor.execute import ExecutionReport, ReflexLimits, execute, hold_until_rest
from executor.obstacles import ObstacleBox, obstacle_boxes
from executor.opened_parts import with_opened_parts
from executor.placement import BASE_CLEARANCE_M, BASE_RADIUS_M
from executor.planner import (APPROACH_CLEARANCE_M, BASE_SCENE_CLEARANCE_M, LAST_RESORT_FRACTIONS, SCENE_CLEARANCE_M,
                              OpenPlan, Planner, PlannerConfig, door_extent, full_pull, plan_open, resolve_element)
from executor.scene_collision import REST_BODIES
from executor.retarget import GRIPPER_OPEN_M, path_span
from executor.robot_interface import MobileBase, RobotInterface, drive_pose, yaw_change_rad
from executor.sweep import DOOR_EDGE_MARGIN_M

# Where the pull is split, arc-length fractions of the whole, in the order tried: half-way first (each stance
# then has the least to reach), then nearer either end.
SPLIT_FRACTIONS = (0.5, 0.6, 0.4, 0.7, 0.3)
# A side-hinged door's axis is within this of vertical [deg].
VERTICAL_AXIS_TOL_DEG = 10.0
# The open leaf as an obstacle: from HANDLE_STANDOFF_M behind the grasp point (a bar handle stands off its
# door; the hand, which is not checked against the boxes, holds it there) LEAF_THICKNESS_M into the door [m].
HANDLE_STANDOFF_M = 0.03
LEAF_THICKNESS_M = 0.05
DRIVE_STEP_M = 0.02  # the straight drive is checked at this spacing of its base positions [m]
DRIVE_STEP_RAD = 0.05  # ... and of its yaw [rad]
FAILURES = (Unreachable, IKFailed, CollisionError, PlanningError)
# A re-planned stance stands where the base is when its base pose is within these of it [m, rad]; else the base
# drives to it first (and the arm is held to rest again). At most MAX_REPLANS re-plans per stance.
BASE_MATCH_TOL_M = 1e-6
BASE_MATCH_TOL_RAD = 1e-6
MAX_REPLANS = 2


@dataclass(frozen=True)
class StancePlan:
    """One or more stances of the base, each an OpenPlan executed in turn.

    Attributes:
        stances: the plans, in order; each but the last ends with the "stow" stage, and each after the first
            starts from the configuration the one before ended in.
        split: the arc-length fraction of the demonstrated pull where the second stance takes over; None for
            one stance.
        drive_clearance_m: the smallest clearance of the drive between the stances [m] (inf for one stance).
        replan: None, or ``replan(k, q_measured, T_world_base)``: stance k (>= 1) planned again from the arm's
            measured joints [rad] (7,) at rest, with the base at T_world_base (4x4), as it was planned
            (the same split, the open leaf, seed); an OpenPlan starting at q_measured, or one of FAILURES.
            execute_stances calls it when the arm rests further than the start tolerance from the stance's
            planned start.
    """

    stances: tuple[OpenPlan, ...]
    split: float | None = None
    drive_clearance_m: float = math.inf
    replan: Callable[[int, np.ndarray, np.ndarray], OpenPlan] | None = field(default=None, repr=False,
                                                                              compare=False)

    @property
    def first(self) -> OpenPlan:
        return self.stances[0]

    @property
    def opening(self) -> float | None:
        """The opening the stances plan together [rad or m] (None for a generated pull without articulation)."""
        parts = [p.expected_opening for p in self.stances]
        return None if any(o is None for o in parts) else float(sum(parts))

    @property
    def opening_fraction(self) -> float:
        return float(sum(p.opening_fraction for p in self.stances))

    @property
    def timings_s(self) -> dict[str, float]:
        """Planning time per stage [s], summed over the stances (the failed single-stance attempt before them is
        not in it: artisg.eval.open_eval's "plan" is the whole wall time)."""
        out: dict[str, float] = {}
        for p in self.stances:
            for k, v in p.timings_s.items():
                out[k] = out.get(k, 0.0) + v
        return out


def door_leaf_box(graph: SceneGraph, element_id: str, T_world_tip: np.ndarray, axis_point_world: np.ndarray,
                  axis_direction_world: np.ndarray, name: str = "door_leaf") -> ObstacleBox:
    """The door leaf as an upright box when the grasp point is at T_world_tip (4x4; its z axis the approach,
    into the door), turned about a vertical axis (a point on it, its direction) [m, world].

    Radially from the axis out to the grasp point's radius plus DOOR_EDGE_MARGIN_M; across, from
    HANDLE_STANDOFF_M behind the grasp point LEAF_THICKNESS_M into the door; along the axis, the door's extent
    (planner.door_extent, as the door's sweep has it).
    """
    el = graph.elements[element_id]
    c = np.asarray(axis_point_world, dtype=float).reshape(3)
    a = np.asarray(axis_direction_world, dtype=float).reshape(3)
    a = a / np.linalg.norm(a)
    if abs(a[2]) < math.cos(math.radians(VERTICAL_AXIS_TOL_DEG)):
        raise InputError(f"a door leaf box needs a vertical axis (within {VERTICAL_AXIS_TOL_DEG} deg), got "
                         f"{np.round(a, 3).tolist()}")
    T = np.asarray(T_world_tip, dtype=float)
    g = T[:3, 3]
    radial = (g - c) - a * ((g - c) @ a)
    r = float(np.linalg.norm(radial[:2]))
    if r < 1e-6:
        raise InputError("the grasp point lies on the door's axis: no leaf to model")
    u = np.array([radial[0], radial[1], 0.0]) / r
    n_in = np.array([-u[1], u[0], 0.0])  # horizontal, across the leaf; pointed along the approach
    if n_in @ T[:3, 2] < 0:
        n_in = -n_in
    lo, hi = door_extent(graph, el, c, a, g[None])
    r_out = r + DOOR_EDGE_MARGIN_M
    Tb = np.eye(4)
    Tb[:3, 0], Tb[:3, 1], Tb[:3, 2] = u, np.cross([0.0, 0.0, 1.0], u), [0.0, 0.0, 1.0]
    Tb[:3, 3] = (c + u * (0.5 * r_out) + n_in * (HANDLE_STANDOFF_M + 0.5 * LEAF_THICKNESS_M)
                 + a * (0.5 * (lo + hi)))
    return ObstacleBox(name, Tb, np.array([0.5 * r_out, 0.5 * LEAF_THICKNESS_M, 0.5 * abs(hi - lo)]))


def drive_poses(T_world_from: np.ndarray, T_world_to: np.ndarray) -> np.ndarray:
    """The base poses (K, 4, 4) along the straight drive in x, y, z and yaw (as FrankaSimWorld.move_base
    drives it), at DRIVE_STEP_M / DRIVE_STEP_RAD spacing, both ends included."""
    dyaw = yaw_change_rad(T_world_from, T_world_to)
    travel = float(np.linalg.norm(T_world_to[:3, 3] - T_world_from[:3, 3]))
    n = max(2, int(math.ceil(max(travel / DRIVE_STEP_M, abs(dyaw) / DRIVE_STEP_RAD))) + 1)
    return np.stack([drive_pose(T_world_from, T_world_to, s) for s in np.linspace(0.0, 1.0, n)])


def drive_clearance(boxes: list[ObstacleBox], T_world_from: np.ndarray, T_world_to: np.ndarray,
                    q_stowed: np.ndarray, planner: Planner | None = None, graph: SceneGraph | None = None,
                    config: PlannerConfig | None = None) -> tuple[float, str]:
    """The smallest clearance [m] along the drive, and what sets it: the column's footprint (a disc of
    BASE_RADIUS_M) to each box's footprint, less BASE_CLEARANCE_M, and the stowed arm's links to the boxes
    (planning model), less APPROACH_CLEARANCE_M; where ``graph`` has a collision world, also the base body
    (less BASE_SCENE_CLEARANCE_M) and the stowed arm and hand (less SCENE_CLEARANCE_M) to the scanned scene.
    Negative: the drive would strike something."""
    poses = drive_poses(np.asarray(T_world_from, float), np.asarray(T_world_to, float))
    xy = poses[:, :2, 3]
    best, what = math.inf, ""
    for b in boxes:
        d = float(np.min(b.footprint_distance(xy))) - BASE_RADIUS_M - BASE_CLEARANCE_M
        if d < best:
            best, what = d, f"base footprint vs {b.object_id}"
    planner = planner if planner is not None else Planner()
    pm = planner.pm
    scene = None if graph is None else planner.scene(graph, config)
    if scene is not None:
        for h in np.unique(poses[:, 2, 3]):
            on = poses[:, 2, 3] == h
            d = float(np.min(scene.base_clearance(xy[on], float(h)))) - BASE_SCENE_CLEARANCE_M
            if d < best:
                best, what = d, "base body vs the scanned scene"
    for T in poses[:: max(1, len(poses) // 20)].tolist() + [poses[-1]]:
        T = np.asarray(T)
        T_base_world = np.linalg.inv(T)
        pm.set_obstacles([b.in_frame(T_base_world) for b in boxes], floor_z_m=-float(T[2, 3]))
        d, link, obstacle = pm.clearance(np.asarray(q_stowed, float)[None])
        if d - APPROACH_CLEARANCE_M < best:
            best, what = float(d - APPROACH_CLEARANCE_M), f"stowed arm {link} vs {obstacle}"
        if scene is not None:
            scene.set_base(T)
            hit = scene.clearance(np.asarray(q_stowed, float)[None], REST_BODIES,
                                  finger_width_m=GRIPPER_OPEN_M)  # as planner.clear_start checks a start pose
            if hit.clearance_m - SCENE_CLEARANCE_M < best:
                best, what = hit.clearance_m - SCENE_CLEARANCE_M, f"stowed arm: {hit.describe(graph)}"
    return best, what


def plan_open_in_stances(graph: SceneGraph, target: str, *, method: str = "memory", seed: int = 0,
                         config: PlannerConfig | None = None, element_id: str | None = None,
                         travel_m: float | None = None, splits: tuple[float, ...] = SPLIT_FRACTIONS,
                         **kwargs) -> StancePlan:
    """Plan to open `target` from one stance (executor.planner.plan_open), else from two (module doc).

    Args:
        graph, target, method, seed, config, element_id, travel_m: as plan_open.
        splits: arc-length fractions of the pull at which to split, in the order tried; () plans one stance only
            (an arm bolted down).
        kwargs: passed to plan_open (q_start, encoder, rng, planner: one Planner serves every stance; a new one
            if not given).

    Raises:
        what plan_open raises for the single stance, when neither a split nor a shorter opening plans (and at
        once for retrieval, input and limit errors).
    """
    cfg = config or PlannerConfig()
    if kwargs.get("planner") is None:
        kwargs["planner"] = Planner()
    try:
        return StancePlan((plan_open(graph, target, method=method, seed=seed, config=cfg, element_id=element_id,
                                     travel_m=travel_m, kept_fallback=False, **kwargs),))
    except FAILURES as exc:
        single_failure = exc
    element_id = resolve_element(graph, target, method=method, encoder=kwargs.get("encoder"),
                                 element_id=element_id).element_id
    pull, art, _, _, added = full_pull(graph, graph.elements[element_id], method, cfg, travel_m)
    kwargs.pop("rng", None)
    if art is not None and art.type == "revolute" \
            and abs(art.axis_direction[2]) >= math.cos(math.radians(VERTICAL_AXIS_TOL_DEG)):
        two = _two_stances(graph, target, method, seed, cfg, element_id, travel_m, splits, pull, art, kwargs)
        if two is not None:
            return two
    # Last, one stance again: a shorter part of the opening, then the demonstrated pull as kept.
    lower = tuple(f for f in LAST_RESORT_FRACTIONS if f < min(cfg.opening_fractions))
    if not lower and not added:
        raise single_failure
    try:
        return StancePlan((plan_open(graph, target, method=method, seed=seed, element_id=element_id,
                                     config=replace(cfg, opening_fractions=lower or (min(cfg.opening_fractions),)),
                                     travel_m=travel_m, **kwargs),))
    except FAILURES:
        raise single_failure from None


def _two_stances(graph: SceneGraph, target: str, method: str, seed: int, cfg: PlannerConfig, element_id: str,
                 travel_m: float | None, splits: tuple[float, ...], pull: np.ndarray, art, kwargs: dict
                 ) -> StancePlan | None:
    """The first split (module doc) whose two stances both plan and whose drive is clear; None if none."""
    seen, boxes = _seen(graph, element_id)
    for split in splits:
        first_part = path_span(pull, 0.0, split)
        leaf = door_leaf_box(graph, element_id, first_part[-1], art.axis_point, art.axis_direction)
        try:
            first = plan_open(graph, target, method=method, seed=seed, config=cfg, element_id=element_id,
                              travel_m=travel_m, span=(0.0, split), stow_boxes=[leaf], **kwargs)
            rest = {k: v for k, v in kwargs.items() if k != "q_start"}
            second = plan_open(graph, target, method=method, seed=seed + 1, config=cfg, element_id=element_id,
                               travel_m=travel_m, span=(split, 1.0), extra_boxes=[leaf],
                               q_start=first.trajectory.q[-1], **rest)
        except FAILURES:
            continue
        clearance, _ = drive_clearance(boxes + [leaf], first.T_world_base, second.T_world_base,
                                       first.trajectory.q[-1], kwargs["planner"], seen, cfg)
        if clearance < 0:
            continue
        replan = partial(_replan_second, graph, target, method, seed + 1, cfg, element_id, travel_m, float(split),
                         leaf, rest)
        return StancePlan((first, second), float(split), float(clearance), replan)
    return None


def _seen(graph: SceneGraph, element_id: str) -> tuple[SceneGraph, list[ObstacleBox]]:
    """The graph as plan_open sees it for `element_id` (executor.opened_parts.with_opened_parts: what else stands
    open cut out of the collision world and marked where it stands; the graph itself where nothing does) and its
    obstacle boxes with the open parts', for the drive between two stances (plan_open applies the same itself)."""
    seen, opened = with_opened_parts(graph, exclude=(element_id,))
    return seen, obstacle_boxes(graph) + opened.boxes


def same_base(T_a: np.ndarray, T_b: np.ndarray) -> bool:
    """Whether two upright base poses agree within BASE_MATCH_TOL_M and BASE_MATCH_TOL_RAD."""
    T_a, T_b = np.asarray(T_a, dtype=float), np.asarray(T_b, dtype=float)
    return (float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3])) <= BASE_MATCH_TOL_M
            and abs(yaw_change_rad(T_a, T_b)) <= BASE_MATCH_TOL_RAD)


def _replan_second(graph: SceneGraph, target: str, method: str, seed: int, cfg: PlannerConfig, element_id: str,
                   travel_m: float | None, split: float, leaf: ObstacleBox, kwargs: dict,
                   k: int, q_measured: np.ndarray, T_world_base: np.ndarray) -> OpenPlan:
    """StancePlan.replan of a two-stance plan: the second stance as _two_stances planned it, from q_measured.
    Where its base is not T_world_base, the drive there (the arm as measured) must be clear."""
    if k != 1:
        raise InputError(f"a two-stance plan re-plans stance 1 only, not {k}")
    second = plan_open(graph, target, method=method, seed=seed, config=cfg, element_id=element_id,
                       travel_m=travel_m, span=(split, 1.0), extra_boxes=[leaf], q_start=np.asarray(q_measured),
                       **kwargs)
    if not same_base(second.T_world_base, T_world_base):
        seen, boxes = _seen(graph, element_id)
        clearance, what = drive_clearance(boxes + [leaf], T_world_base, second.T_world_base, q_measured,
                                          kwargs.get("planner"), seen, cfg)
        if clearance < 0:
            raise PlanningError(f"the second stance re-planned from the measured arm stands elsewhere, and the "
                                f"drive there is not clear ({clearance:.3f} m: {what})")
    return second


def execute_stances(plan: StancePlan, robot: RobotInterface, **kwargs) -> ExecutionReport:
    """Execute each stance's trajectory in turn (executor.execute.execute, `kwargs` passed on), driving the
    base between them (MobileBase.move_base); stops at the first stance that does not complete. One report,
    the stances' concatenated (times summed, peaks the largest), one part per stance.

    Before each stance after the first (module doc): the arm is held until at rest (hold_until_rest, its
    periods the start of that stance's part, stage "settle"); where it then rests further than the start
    tolerance from the stance's first configuration, the stance is re-planned from the measured joints
    (plan.replan; where the new plan stands elsewhere, the base drives there and the arm is held to rest
    again; at most MAX_REPLANS times). The trajectory that ran is the part's ``trajectory``. Where no re-plan
    is possible, execute() refuses with "start_mismatch", its detail saying why.

    Raises:
        InputError: a plan of more than one stance for a robot without a mobile base (before anything moves).
    """
    if len(plan.stances) > 1 and not (isinstance(robot, MobileBase) and robot.mobile_base):  # before anything moves
        raise InputError(f"a {len(plan.stances)}-stance plan needs a robot with a mobile base (move_base); "
                         f"{type(robot).__name__} has none: plan with splits=() for a bolted arm")
    if len(plan.stances) > 1 and kwargs.get("controller") is None:  # one controller (Pinocchio model) for all
        kwargs["controller"] = JointImpedanceController(kwargs.get("gains"))
    reports: list[ExecutionReport] = []
    for k, p in enumerate(plan.stances):
        if k:
            robot.connect()
            robot.move_base(p.T_world_base)
            reports.append(_start_stance(plan, k, p, robot, kwargs))
        else:
            reports.append(execute(p.trajectory, robot, **kwargs))
        if not reports[-1].completed:
            break
    return concat_reports(reports)


def _start_stance(plan: StancePlan, k: int, p: OpenPlan, robot: RobotInterface, kwargs: dict) -> ExecutionReport:
    """Stance k (>= 1) after the drive: hold to rest, re-plan from the measured joints where they are off the
    planned start, execute (execute_stances). One report: the holds' periods, then the execution's."""
    reflex = kwargs.get("reflex", ReflexLimits())
    hold = {key: kwargs[key] for key in ("reflex", "controller") if key in kwargs}
    parts: list[ExecutionReport] = []
    note = ""
    for attempt in range(MAX_REPLANS + 1):
        rest = hold_until_rest(robot, stage_names=p.trajectory.stage_names,
                               gripper_width_m=float(p.trajectory.gripper_width_m[0]), **hold)
        parts.append(rest)
        if not rest.completed:
            return concat_reports(parts)
        q = robot.read_state().q  # measured, at rest
        off = float(np.abs(q - p.trajectory.q[0]).max())
        if off <= reflex.start_tolerance_rad:
            break
        if plan.replan is None:
            note = f"the arm rests {off:.4f} rad from the stance's start and the plan cannot be re-planned"
            break
        if attempt == MAX_REPLANS:
            note = f"the arm rests {off:.4f} rad from the stance's start after {MAX_REPLANS} re-plans"
            break
        T_base = p.T_world_base
        try:
            p = plan.replan(k, q, T_base)
        except (*FAILURES, InputError) as exc:
            note = (f"the arm rests {off:.4f} rad from the stance's start; re-planning from the measured joints "
                    f"failed: {type(exc).__name__}: {exc}")
            break
        if same_base(p.T_world_base, T_base):
            break  # the new plan starts at q, where the arm rests
        robot.connect()
        robot.move_base(p.T_world_base)
    report = execute(p.trajectory, robot, **kwargs)
    if note and not report.completed:
        report = replace(report, detail=f"{report.detail}; {note}")
    parts.append(report)
    return concat_reports(parts)


def concat_reports(reports: list[ExecutionReport]) -> ExecutionReport:
    """Reports of consecutive executions (the same stage names) as one."""
    if not reports:
        raise InputError("no execution reports to join")
    if len(reports) == 1:
        return reports[0]
    last = reports[-1]
    names = reports[0].stage_names
    if any(r.stage_names != names for r in reports):
        raise InputError("execution reports with different stage names cannot be joined")
    cat = lambda key: np.concatenate([getattr(r, key) for r in reports])
    summed = lambda key: {s: sum(getattr(r, key).get(s, 0.0) for r in reports) for s in
                          dict.fromkeys(k for r in reports for k in getattr(r, key))}
    return replace(
        last,
        completed=all(r.completed for r in reports), peak_force_n=max(r.peak_force_n for r in reports),
        peak_tau_ext_nm=np.max([r.peak_tau_ext_nm for r in reports], axis=0),
        max_tracking_error_rad=max(r.max_tracking_error_rad for r in reports),
        n_samples=sum(r.n_samples for r in reports), stage_sim_s=summed("stage_sim_s"),
        stage_wall_s=summed("stage_wall_s"), sim_time_s=sum(r.sim_time_s for r in reports),
        wall_time_s=sum(r.wall_time_s for r in reports), t_s=cat("t_s"), q=cat("q"), qd=cat("qd"),
        q_ref=cat("q_ref"), tau_cmd_nm=cat("tau_cmd_nm"), tau_ext_nm=cat("tau_ext_nm"), force_n=cat("force_n"),
        gripper_width_m=cat("gripper_width_m"), stage=cat("stage"), saturated=sum(r.saturated for r in reports),
        joint_opening=None, parts=tuple(reports), trajectory=last.trajectory)
