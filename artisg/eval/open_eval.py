"""One `open` run scored against the simulator: plan from the graph, execute on the simulated Franka, measure.

The planner and the executor read only the graph and the robot's proprioception. This
module is the evaluator: it places the simulated Franka where the plan says, runs the
trajectory, and reads the articulated joint's opening from the simulator (ground truth).

Success: the joint reached at least SUCCESS_FRACTION of the target opening, the opening the
memory's demonstration showed (the element's articulation range in the graph) — the same
target for every method of a case; without a demonstrated range, TARGET_FRACTION_OF_RANGE
of the joint's range.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from artisg.errors import ArtisgError, InputError
from artisg.memory import SceneGraph
from artisg.sim.ground_truth import ElementTruth, JointTruth
from artisg.sim.sim_scene import SimScene

SUCCESS_FRACTION = 0.8
TARGET_FRACTION_OF_RANGE = 0.7  # target opening when the graph holds no demonstrated range
MATCH_DISTANCE_M = 0.15  # a graph element farther than this from every true element is matched to none
# A push this strong (half the reflex's thresholds) makes the probe note the simulator's contacts [Nm], [N].
CONTACT_SNAPSHOT_TORQUE_NM = 15.0
CONTACT_SNAPSHOT_FORCE_N = 15.0


@dataclass
class OpenResult:
    """The outcome of one `open` (the CLI's --json document is `as_dict()`).

    Attributes:
        success: the joint reached SUCCESS_FRACTION of `opening_target`.
        target: the query text.
        method: "memory", "static" or "pull".
        element_id: the graph element the planner chose (None if planning failed before retrieval).
        joint: the true joint the evaluator measured (None if no true element matches).
        opening: reached opening [m or rad] (from the closed rest value), NaN if not executed.
        opening_target: the opening asked for [m or rad].
        opening_fraction: opening / opening_target.
        peak_force_n: largest external hand force during execution [N].
        reason: None on success, else why not ("planning: IKFailed: ...", "contact_force", "opened too little").
        timings_s: planning stages, "plan", "execute_wall", "execute_sim" [s].
        real_time_factor: simulated seconds per wall second during execution.
        stances: the base's stances (executor.stances): 2 where the door was pulled part way, let go and
            taken again after the mobile base drove; 0 if planning failed.
        clearance_m: per planned move, the smallest clearance of the arm to the memory's collision world [m]
            (executor.planner.OpenPlan.clearance_m; a second stance's moves as "stance2/<move>"); empty
            without a collision world.
        grip_roll_deg: per stance, how far its pull lets a bar handle turn between the pads [deg]
            (executor.bar_grip; 0: the demonstrated orientation).
        contacts: where a contact reflex stopped the run, the simulator's contacts of the robot with the scene at the
            last strong push (OpeningProbe), else when it had stopped, "robot geom -> scene geom (scene body)" (read
            on the simulator's side, for the report; the executor never sees them); else empty.
    """

    success: bool
    target: str
    method: str
    element_id: str | None = None
    joint: str | None = None
    opening: float = math.nan
    opening_target: float = math.nan
    opening_fraction: float = math.nan
    peak_force_n: float = math.nan
    reason: str | None = None
    timings_s: dict = field(default_factory=dict)
    real_time_factor: float = math.nan
    stances: int = 0
    clearance_m: dict = field(default_factory=dict)
    grip_roll_deg: list = field(default_factory=list)
    contacts: list = field(default_factory=list)
    plan: object = field(default=None, repr=False, compare=False)  # the StancePlan (not in as_dict)
    report: object = field(default=None, repr=False, compare=False)  # the ExecutionReport (not in as_dict)

    def as_dict(self) -> dict:
        d = {k: v for k, v in asdict(replace(self, plan=None, report=None)).items() if k not in ("plan", "report")}
        for k, v in d.items():
            if isinstance(v, float) and not math.isfinite(v):
                d[k] = None
        d["timings_s"] = {k: round(v, 4) for k, v in self.timings_s.items()}
        return d


def scene_contacts(world) -> list[str]:
    """The simulated robot's contacts with the scene now, "robot geom -> scene geom (scene body)", each pair once."""
    read = getattr(world, "robot_contact_bodies", None)  # a simulated world's; another robot has none to give
    out = []
    for robot_geom, other, body in (read() if read is not None else ()):
        text = f"{robot_geom} -> {other or '(unnamed geom)'} ({body or 'world'})"
        if text not in out:
            out.append(text)
    return out


class OpeningProbe:
    """The simulated robot as the executor sees it, plus the evaluator's reading of one scene joint.

    Every call is forwarded to `world`, so the executor gets the same states and sends the same
    commands; after each command (one control period) the probe reads the joint's opening from the
    simulator (ground truth), which the executor never sees. `series()` gives them after execution
    for ExecutionReport.joint_opening.

    Args:
        world: the simulated robot (artisg.sim.franka_world.FrankaSimWorld or any object with
            send_command and joint_position).
        joint_name: the articulated scene joint, e.g. "microwave_0/door_hinge".
        closed: its position before execution [rad or m]; openings are measured from it.
    """

    def __init__(self, world, joint_name: str, closed: float):
        self._world = world
        self._joint = joint_name
        self._closed = float(closed)
        self._opening: list[float] = []
        self.contacts: list[str] = []  # the simulator's robot contacts at the last strong push (send_command)
        self._read = self._qpos_reader(world, joint_name)

    @staticmethod
    def _qpos_reader(world, joint_name: str):
        """A reader of the joint's position: its MuJoCo qpos entry directly (~0.3 us, where joint_position
        looks the name up each time, ~5 us per control period), else world.joint_position."""
        world.joint_position(joint_name)  # validates the name
        model, data = getattr(world, "model", None), getattr(world, "data", None)
        try:
            import mujoco

            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, joint_name)
            adr = int(model.jnt_qposadr[jid])
            qpos = data.qpos
        except (ImportError, TypeError, AttributeError, ValueError, IndexError):
            return lambda: world.joint_position(joint_name)
        return lambda: float(qpos[adr])

    def send_command(self, command):
        state = self._world.send_command(command)
        self._opening.append(self._read() - self._closed)
        # The simulator's contacts when the robot feels a push (the reflex may trip on it, after which the hand
        # bounces clear): the last such snapshot names what was hit.
        tau, force = getattr(state, "tau_ext_nm", None), getattr(state, "f_ext_n", None)
        if tau is not None and force is not None and (float(np.abs(tau).max()) > CONTACT_SNAPSHOT_TORQUE_NM
                                                      or float(np.linalg.norm(force)) > CONTACT_SNAPSHOT_FORCE_N):
            pairs = scene_contacts(self._world)
            if pairs:
                self.contacts = pairs
        return state

    def series(self, n: int) -> np.ndarray:
        """The opening after each of the first `n` control periods [rad or m], shape (n,)."""
        if len(self._opening) < n:
            raise ValueError(f"the probe saw {len(self._opening)} control periods, the report has {n}")
        return np.asarray(self._opening[:n], dtype=float)

    def __getattr__(self, name):  # connect, read_state, stop, control_period_s, ...
        if name.startswith("_"):  # not found on the probe itself (e.g. while unpickling): not the world's
            raise AttributeError(name)
        return getattr(self._world, name)


def task_opening(element, joint: JointTruth) -> float:
    """How far a task opens `joint` [rad or m]: the range demonstrated on `element` (a graph ElementNode or
    None) when its articulation has the joint's type and a positive range, else TARGET_FRACTION_OF_RANGE
    of the joint's range."""
    art = None if element is None else element.articulation
    if art is not None and art.range > 0 and art.type == joint.type:
        return float(art.range)
    return TARGET_FRACTION_OF_RANGE * abs(joint.range[1] - joint.range[0])


def grasp_travel_m(element: ElementTruth, joint: JointTruth, opening: float) -> float:
    """How far the grasp point travels [m] when `joint` opens by `opening` [rad or m] (arc length)."""
    if joint.type == "prismatic":
        return float(opening)
    r = np.asarray(element.grasp_point_world) - joint.point_world
    radius = float(np.linalg.norm(r - joint.direction_world * (r @ joint.direction_world)))
    return float(opening) * radius


def match_element(scene: SimScene, point_world: np.ndarray) -> tuple[ElementTruth, JointTruth] | None:
    """The true articulated element nearest to `point_world` (within MATCH_DISTANCE_M) and its joint."""
    best, best_d = None, MATCH_DISTANCE_M
    for obj in scene.truth.objects:
        joints = {j.name: j for j in obj.joints}
        for e in obj.elements:
            if e.joint not in joints:
                continue
            d = float(np.linalg.norm(np.asarray(e.grasp_point_world) - point_world))
            if d < best_d:
                best, best_d = (e, joints[e.joint]), d
    return best


def scene_joint_positions(world, scene: SimScene) -> dict[str, float]:
    """Every articulated scene joint's position in the simulated `world` now [rad or m], by MuJoCo name
    (simulator side: the evaluator's persistent state of a room)."""
    return {j.name: float(world.joint_position(j.name)) for rec in scene.records for j in rec.joints}


def set_scene_joints(world, scene: SimScene, positions: dict[str, float]) -> None:
    """Put the scene joints of the simulated `world` (FrankaSimWorld) at `positions` [rad or m] by MuJoCo name,
    at rest, each clipped to its [closed, open] range (simulator side; the executor learns nothing of it).

    Raises:
        InputError: a name that is no articulated joint of the scene, or a value that is not a finite number.
    """
    import mujoco

    ranges = {j.name: (j.closed, j.open) for rec in scene.records for j in rec.joints}
    model, data = world.model, world.data
    for name, value in positions.items():
        if name not in ranges:
            raise InputError(f"scene joint {name!r} is no articulated joint of scene {scene.name!r}; joints: "
                             f"{', '.join(sorted(ranges)) or 'none'}")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise InputError(f"scene joint {name!r}: position must be a finite number [rad or m], got {value!r}")
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        lo, hi = sorted(ranges[name])
        data.qpos[model.jnt_qposadr[jid]] = min(max(float(value), lo), hi)
        data.qvel[model.jnt_dofadr[jid]] = 0.0
    mujoco.mj_forward(model, data)


def run_open(scene: SimScene, graph: SceneGraph, target: str, *, method: str = "memory", seed: int = 0,
             intended_element: ElementTruth | None = None, opening_target: float | None = None,
             element_id: str | None = None, travel_m: float | None = None, progress: bool = False,
             scene_joints: dict[str, float] | None = None) -> OpenResult:
    """Plan `target` from `graph`, execute it in `scene` on a simulated Franka, and score it.

    Args:
        intended_element: the true element a rollout case asks for; None = whatever the
            planner retrieved (matched to the truth by position).
        opening_target: the opening that counts as the task [m or rad]; None = the graph
            element's demonstrated range (or TARGET_FRACTION_OF_RANGE of the joint range).
        element_id, travel_m: passed to executor.planner.plan_open (plan for this graph element
            instead of retrieving the text; how far a generated path moves the grasp point [m]).
        scene_joints: the simulator's state of the room (a sequence of tasks in one scene,
            artisg.eval.scene_sequence): the scene joints' positions [rad or m] by MuJoCo name where the
            run starts (others closed), updated in place to where every scene joint stands when the run
            ends (unchanged where nothing was executed). None: every joint starts closed. The planner
            never sees it; the opening is measured from where the target's joint starts.
    """
    from executor.stances import execute_stances, plan_open_in_stances

    from artisg.sim.franka_world import FrankaSimWorld

    result = OpenResult(False, target, method)
    t0 = time.perf_counter()
    try:
        plan = plan_open_in_stances(graph, target, method=method, seed=seed, element_id=element_id,
                                    travel_m=travel_m)
    except ArtisgError as exc:
        result.timings_s["plan"] = time.perf_counter() - t0
        result.reason = f"planning: {type(exc).__name__}: {exc}"
        if isinstance(exc, InputError):
            raise
        return result
    result.timings_s.update({f"plan_{k}": v for k, v in plan.timings_s.items()})
    result.timings_s["plan"] = time.perf_counter() - t0
    result.element_id = plan.first.element_id
    result.plan = plan
    result.stances = len(plan.stances)
    result.grip_roll_deg = [round(math.degrees(p.grip_roll_rad), 1) for p in plan.stances]
    for k, stance in enumerate(plan.stances):
        prefix = "" if k == 0 else f"stance{k + 1}/"
        result.clearance_m.update({prefix + name: v for name, v in stance.clearance_m.items()})
    element = graph.elements[plan.first.element_id]
    if intended_element is not None:
        joints = {j.name: j for o in scene.truth.objects for j in o.joints}
        match = (intended_element, joints[intended_element.joint])
    else:
        match = match_element(scene, element.centroid)
    if match is None:
        result.reason = f"the chosen element {plan.first.element_id} is no articulated element of the scene"
        return result
    truth_el, joint = match
    result.joint = joint.name
    if opening_target is None:
        opening_target = task_opening(element, joint)
    result.opening_target = float(opening_target)
    world = FrankaSimWorld(scene, plan.first.T_world_base, q_start=plan.first.trajectory.q[0],
                           mobile_base=len(plan.stances) > 1)
    if scene_joints:
        set_scene_joints(world, scene, scene_joints)
    closed = world.joint_position(joint.name)
    probe = OpeningProbe(world, joint.name, closed)
    report = execute_stances(plan, probe, progress=progress)
    if scene_joints is not None:
        scene_joints.update(scene_joint_positions(world, scene))
    series = probe.series(len(report.t_s))
    parts = report.parts
    if parts:
        ends = np.cumsum([len(p.t_s) for p in parts])[:-1]
        parts = tuple(replace(p, joint_opening=o) for p, o in zip(parts, np.split(series, ends)))
    report = replace(report, joint_opening=series, parts=parts)
    result.report = report
    opened = max(0.0, world.joint_position(joint.name) - closed)  # joints open with increasing value
    result.opening = float(opened)
    result.opening_fraction = float(opened / result.opening_target) if result.opening_target > 0 else math.nan
    result.peak_force_n = float(report.peak_force_n)
    result.timings_s["execute_wall"] = float(report.wall_time_s)
    result.timings_s["execute_sim"] = float(report.sim_time_s)
    result.real_time_factor = float(report.sim_time_s / max(report.wall_time_s, 1e-9))
    result.success = bool(report.completed and result.opening_fraction >= SUCCESS_FRACTION)
    if not report.completed:
        result.reason = f"execution: {report.reason}: {report.detail}"
        if report.reason == "contact_force":
            result.contacts = probe.contacts or scene_contacts(world)
            if result.contacts:
                result.reason += f"; simulator contacts: {', '.join(result.contacts)}"
    elif not result.success:
        result.reason = f"opened {100 * result.opening_fraction:.0f} % of the target (needs {100 * SUCCESS_FRACTION:.0f} %)"
    return result
