"""Execution recording on the `sim_time` timeline: the robot, TCP planned vs executed, joints vs limits, force, stage.

Entities (times in [s] from the first executed period):
    world/robot                         Transform3D T_world_base, static
    world/robot/<link>                  Transform3D T_base_link (Pinocchio FK of the measured q) at LINK_RATE_HZ;
                                        Asset3D collision mesh (STL from example-robot-data), static
    world/robot/tcp_planned             LineStrips3D of the planned TCP path (FK of the trajectory), static
    world/robot/tcp_executed            LineStrips3D of the executed TCP path (FK of the measured q), static
    execution/q/j<i>/{measured,reference,min,max}     Scalars [rad]
    execution/qd/j<i>/{measured,max,min}              Scalars [rad/s]
    execution/force_n/{measured,reflex}               Scalars [N]: external hand force and the abort threshold
    execution/tracking_error_rad                      Scalars: max_j |q_ref - q| [rad]
    execution/gripper_width_m                         Scalars [m]
    execution/stage                     TextLog at each stage change (approach, pregrasp, grasp, pull, ...)
    execution/outcome                   TextLog at the end: completed, or the reason it stopped
    execution/opening/joint             Scalars at SCALAR_RATE_HZ: the articulated joint's opening from its closed
                                        value [rad or m] (ExecutionReport.joint_opening: the evaluator's ground-truth
                                        probe; absent when the report has none, e.g. on a real robot)
    execution/opening/{reached,target}  Scalars at the end: the evaluator's reached opening and its target
    execution/result                    TextDocument: the final result document (JSON), static
    execution/contact                   TextLog (WARN) at the stop time of a contact reflex (reason "contact_force"):
                                        the contacts (OpenResult.contacts: "robot geom -> scene geom (body)", the
                                        simulator's) and the TCP's world position
    world/contact                       Points3D at the stop time of a contact reflex: the TCP, labelled with the
                                        contacts

Joint scalars are logged at SCALAR_RATE_HZ (the force at the full control rate, so no contact spike is lost).
`record_open` adds the plan (tip path, base, retrieval) for ``artisg open``, the planned moves' clearance to the
memory's collision world (artisg.recording.world.record_clearance: world/plan/clearance/<move>, plan/clearance),
and for a planning failure with a scene collision (executor.errors.SceneCollisionError), at sim_time 0:
    plan/scene_collision                TextLog (WARN): the move and where it meets the scene (the error's `where`)
    world/plan/scene_collision          Points3D at the place it names (SceneCollisionError.point_world), labelled
"""

from __future__ import annotations

import json

import numpy as np
from scipy.spatial.transform import Rotation

from artisg.recording.palette import CONTACT_COLOR, EXECUTED_COLOR, PLANNED_COLOR
from artisg.recording.recorder import SIM_TIME, Recorder

SCALAR_RATE_HZ = 200.0
LINK_RATE_HZ = 50.0
PATH_RATE_HZ = 100.0
LINK_FRAMES = tuple(f"panda_link{i}" for i in range(8)) + ("panda_hand", "panda_leftfinger", "panda_rightfinger")
# collision mesh of each link (example-robot-data meshes/collision), and a rotation about z of the mesh [rad]
LINK_MESHES = {**{f"panda_link{i}": (f"link{i}.stl", 0.0) for i in range(8)}, "panda_hand": ("hand.stl", 0.0),
               "panda_leftfinger": ("finger.stl", 0.0), "panda_rightfinger": ("finger.stl", np.pi)}
MESH_COLOR = (200, 200, 210)
CONTACT_MARK_RADIUS_M = 0.03  # the sphere marking a contact reflex's TCP or a planning failure's scene collision


def _stride(dt_s: float, rate_hz: float) -> int:
    return max(1, int(round(1.0 / (rate_hz * dt_s))))


def _full_q(pin_model, q: np.ndarray, width: np.ndarray | None) -> np.ndarray:
    """(K, nq) Pinocchio configurations: arm joints and each finger at half the measured opening."""
    k = len(q)
    out = np.zeros((k, pin_model.model.nq))
    out[:, :7] = q
    if width is not None and pin_model.model.nq >= 9:
        out[:, 7] = out[:, 8] = np.clip(np.asarray(width) / 2.0, 0.0, 0.04)
    return out


def _fk(pin_model, qs: np.ndarray, frame_ids: list[int]) -> np.ndarray:
    """T_base_frame (K, F, 4, 4) for configurations (K, nq)."""
    import pinocchio as pin

    model, data = pin_model.model, pin_model.data
    out = np.empty((len(qs), len(frame_ids), 4, 4))
    for k, q in enumerate(qs):
        pin.framesForwardKinematics(model, data, q)
        for j, fid in enumerate(frame_ids):
            out[k, j] = data.oMf[fid].homogeneous
    return out


def _scalars(recorder: Recorder, path: str, t: np.ndarray, values: np.ndarray) -> None:
    recorder.send_columns(path, SIM_TIME, t, recorder.rr.Scalars.columns(scalars=np.asarray(values, dtype=float)),
                          seconds=True)


def record_execution(recorder: Recorder, trajectory, report, *, pin_model=None, limits=None,
                     hand_force_limit_n: float | None = None, meshes: bool = True, robot_path: str = "world/robot",
                     t0_s: float | None = None, contacts=None) -> None:
    """Record one execution of `trajectory` (executor.joint_trajectory.JointTrajectory) as `report` tells it.

    Args:
        recorder: where to log; returns at once when disabled.
        trajectory: the planned JointTrajectory (its T_world_base places the robot).
        report: the executor.execute.ExecutionReport (or any object with its fields t_s, q, qd, q_ref,
            force_n, gripper_width_m, stage, stage_names, completed, reason, detail; and optionally
            joint_opening, the evaluator's per-period opening of the articulated joint).
        pin_model: a robots.panda.PandaPinocchio to reuse (else one is loaded, ~0.1 s).
        limits: robots.limits.FrankaLimits (default FRANKA_LIMITS).
        hand_force_limit_n: the reflex threshold drawn with the force [N] (default executor.execute.HAND_FORCE_N).
        meshes: log the collision meshes (Asset3D, ~130 kB once).
        robot_path: the entity the robot is drawn under (one per stance of a mobile base).
        t0_s: the robot time [s] that is 0 on the timeline (default: the report's first period): a later
            stance continues the timeline of the first.
        contacts: what the robot touched when a contact reflex stopped it (OpenResult.contacts, strings), named in
            the contact mark (execution/contact, world/contact) a report with reason "contact_force" gets.
    """
    if not recorder.enabled:
        return
    from robots.limits import FRANKA_LIMITS
    from robots.panda import load_pinocchio, panda_description_dir

    rr = recorder.rr
    limits = limits or FRANKA_LIMITS
    if hand_force_limit_n is None:
        from executor.execute import HAND_FORCE_N

        hand_force_limit_n = HAND_FORCE_N
    pin_model = pin_model or load_pinocchio()
    T_world_base = np.asarray(trajectory.T_world_base, dtype=float)
    t_all = np.asarray(report.t_s, dtype=float)
    n = len(t_all)
    recorder.log(robot_path, rr.Transform3D(translation=T_world_base[:3, 3], mat3x3=T_world_base[:3, :3]),
                 static=True)
    tcp_id = pin_model.tcp_frame_id
    # planned path (the whole plan, even if the execution stopped early)
    sp = _stride(trajectory.dt_s, PATH_RATE_HZ)
    q_plan = _full_q(pin_model, trajectory.q[::sp], trajectory.gripper_width_m[::sp])
    planned = _fk(pin_model, q_plan, [tcp_id])[:, 0, :3, 3]
    recorder.log(f"{robot_path}/tcp_planned", rr.LineStrips3D([planned], colors=PLANNED_COLOR, radii=0.003,
                                                            labels=["planned TCP"]), static=True)
    if n == 0:  # refused before moving (start mismatch): the plan and the outcome only
        _record_outcome(recorder, report, 0.0)
        return
    t = t_all - (t_all[0] if t0_s is None else t0_s)
    dt = float(np.median(np.diff(t))) if n > 1 else trajectory.dt_s
    q = np.asarray(report.q, dtype=float)
    width = np.asarray(report.gripper_width_m, dtype=float)
    # executed path and the link transforms
    frame_ids = [pin_model.model.getFrameId(name) for name in LINK_FRAMES]
    sl = _stride(dt, LINK_RATE_HZ)
    idx = np.r_[np.arange(0, n, sl), n - 1] if (n - 1) % sl else np.arange(0, n, sl)
    T_links = _fk(pin_model, _full_q(pin_model, q[idx], width[idx]), frame_ids)
    executed = _fk(pin_model, _full_q(pin_model, q[::_stride(dt, PATH_RATE_HZ)], None), [tcp_id])[:, 0, :3, 3]
    recorder.log(f"{robot_path}/tcp_executed", rr.LineStrips3D([executed], colors=EXECUTED_COLOR, radii=0.003,
                                                             labels=["executed TCP"]), static=True)
    mesh_dir = panda_description_dir() / "meshes" / "collision" if meshes else None
    for j, name in enumerate(LINK_FRAMES):
        path = f"{robot_path}/{name}"
        T = T_links[:, j]
        quat = Rotation.from_matrix(T[:, :3, :3]).as_quat()  # xyzw, Rerun's order
        recorder.send_columns(path, SIM_TIME, t[idx], rr.Transform3D.columns(translation=T[:, :3, 3], quaternion=quat),
                              seconds=True)
        if mesh_dir is not None:
            mesh, yaw = LINK_MESHES[name]
            mesh_path = f"{path}/mesh"
            if yaw:
                recorder.log(mesh_path, rr.Transform3D(rotation_axis_angle=rr.RotationAxisAngle([0, 0, 1], yaw)),
                             static=True)
            recorder.log(mesh_path, rr.Asset3D(path=mesh_dir / mesh, albedo_factor=MESH_COLOR), static=True)
    # scalars
    ss = _stride(dt, SCALAR_RATE_HZ)
    ts = t[::ss]
    q_ref = np.asarray(report.q_ref, dtype=float)
    qd = np.asarray(report.qd, dtype=float)
    ends = np.array([t[0], t[-1]])
    for i in range(q.shape[1]):
        jn = f"j{i + 1}"
        _scalars(recorder, f"execution/q/{jn}/measured", ts, q[::ss, i])
        _scalars(recorder, f"execution/q/{jn}/reference", ts, q_ref[::ss, i])
        _scalars(recorder, f"execution/q/{jn}/min", ends, np.full(2, limits.q_min[i]))
        _scalars(recorder, f"execution/q/{jn}/max", ends, np.full(2, limits.q_max[i]))
        _scalars(recorder, f"execution/qd/{jn}/measured", ts, qd[::ss, i])
        _scalars(recorder, f"execution/qd/{jn}/max", ends, np.full(2, limits.dq_max[i]))
        _scalars(recorder, f"execution/qd/{jn}/min", ends, np.full(2, -limits.dq_max[i]))
    _scalars(recorder, "execution/force_n/measured", t, report.force_n)
    _scalars(recorder, "execution/force_n/reflex", ends, np.full(2, hand_force_limit_n))
    _scalars(recorder, "execution/tracking_error_rad", ts, np.abs(q_ref[::ss] - q[::ss]).max(axis=1))
    _scalars(recorder, "execution/gripper_width_m", ts, width[::ss])
    opening = getattr(report, "joint_opening", None)
    if opening is not None and len(opening) == n:
        _scalars(recorder, "execution/opening/joint", ts, np.asarray(opening, dtype=float)[::ss])
    # stage changes
    stage = np.asarray(report.stage, dtype=int)
    starts = np.r_[0, np.flatnonzero(np.diff(stage)) + 1]
    names = [str(report.stage_names[stage[k]]) for k in starts]
    recorder.send_columns("execution/stage", SIM_TIME, t[starts], rr.TextLog.columns(text=names), seconds=True)
    if getattr(report, "reason", None) == "contact_force":
        T_base_tcp = _fk(pin_model, _full_q(pin_model, q[-1:], width[-1:]), [tcp_id])[0, 0]
        _record_contact(recorder, report, float(t[-1]), (T_world_base @ T_base_tcp)[:3, 3], names[-1], contacts)
    _record_outcome(recorder, report, float(t[-1]))


def _record_contact(recorder: Recorder, report, t_stop: float, tcp_world: np.ndarray, stage: str, contacts) -> None:
    """The contact reflex's stop on `sim_time`: execution/contact (text) and world/contact (the TCP)."""
    rr = recorder.rr
    touched = ", ".join(str(c) for c in contacts or ()) or "no contacts reported"
    x, y, z = (float(v) for v in tcp_world)
    text = (f"contact reflex at {t_stop:.3f} s in the {stage}: {touched}; TCP at ({x:.3f}, {y:.3f}, {z:.3f}) m; "
            f"{report.detail}")
    recorder.set_time(SIM_TIME, seconds=t_stop)
    recorder.log("execution/contact", rr.TextLog(text, level="WARN"))
    recorder.log("world/contact", rr.Points3D([tcp_world], radii=CONTACT_MARK_RADIUS_M, colors=CONTACT_COLOR,
                                              labels=[f"contact: {touched}"], show_labels=True))
    recorder.reset_time()


def record_scene_collision(recorder: Recorder, error=None, reason: str | None = None) -> None:
    """A planning failure's scene collision at sim_time 0: plan/scene_collision (text: the error's stage and
    `where`, else `reason` as given) and, where the error names the place (point_world), world/plan/scene_collision.

    Args:
        recorder: where to log; returns at once when disabled.
        error: the executor.errors.SceneCollisionError, or None.
        reason: the result's reason text, logged when there is no error object (nothing is parsed from it).
    """
    if not recorder.enabled or (error is None and not reason):
        return
    rr = recorder.rr
    text = f"planning: the {error.stage} move meets the scene: {error.where}" if error is not None else str(reason)
    recorder.set_time(SIM_TIME, seconds=0.0)
    recorder.log("plan/scene_collision", rr.TextLog(text, level="WARN"))
    point = getattr(error, "point_world", None)
    if point is not None:
        recorder.log("world/plan/scene_collision", rr.Points3D([point], radii=CONTACT_MARK_RADIUS_M,
                                                               colors=CONTACT_COLOR, labels=[text], show_labels=True))
    recorder.reset_time()


def _record_outcome(recorder: Recorder, report, t_end: float) -> None:
    rr = recorder.rr
    recorder.set_time(SIM_TIME, seconds=t_end)
    text = "completed" if report.completed else f"stopped: {report.reason}: {report.detail}"
    recorder.log("execution/outcome", rr.TextLog(text, level="INFO" if report.completed else "WARN"))
    recorder.reset_time()


def record_result(recorder: Recorder, result: dict, *, t_end: float | None = None,
                  entity_path: str = "execution") -> None:
    """Log a result document: TextDocument `<entity_path>/result` (JSON, static); with `t_end` [s] and an
    "opening" in it, the reached opening and its target as Scalars at `t_end` on `sim_time`."""
    if not recorder.enabled:
        return
    rr = recorder.rr
    recorder.log(f"{entity_path}/result", rr.TextDocument("```json\n" + json.dumps(result, indent=2, default=str)
                                                          + "\n```", media_type="text/markdown"), static=True)
    if t_end is not None:
        recorder.set_time(SIM_TIME, seconds=t_end)
        for key, name in (("opening", "reached"), ("opening_target", "target")):
            v = result.get(key)
            if isinstance(v, (int, float)) and np.isfinite(v):
                recorder.log(f"{entity_path}/opening/{name}", rr.Scalars(float(v)))
        recorder.reset_time()


def record_open(recorder: Recorder, plan, report, result: dict, *, graph=None, pin_model=None,
                error=None) -> None:
    """Record one ``artisg open``: the plan, its execution and the evaluator's result.

    Args:
        recorder: where to log; returns at once when disabled.
        plan: the executor.planner.OpenPlan or executor.stances.StancePlan, or None when planning failed
            (then only `result` is logged).
        report: the executor.execute.ExecutionReport of plan.trajectory (of a StancePlan: the joined report,
            its ``parts`` one per executed stance), or None when it was not executed.
        result: the result document (artisg.eval.open_eval.OpenResult.as_dict(): success, opening,
            opening_target, reason...).
        graph: the scene graph the plan came from, recorded with artisg.recording.graph.record_graph (its
            collision world too), and the plan's clearance to that world (artisg.recording.world.record_clearance).
        pin_model: a robots.panda.PandaPinocchio to reuse.
        error: the planning error when planning failed (plan None): a SceneCollisionError is marked at the place
            it names; without it, a result reason naming a SceneCollisionError is logged as text.
    """
    if not recorder.enabled:
        return
    rr = recorder.rr
    if graph is not None:
        from artisg.recording.graph import record_graph

        record_graph(recorder, graph)
    t_end = None
    stances = tuple(getattr(plan, "stances", ()))
    if stances:
        plan = stances[0]
    if plan is None:
        from executor.errors import SceneCollisionError

        reason = str(result.get("reason") or "")
        if isinstance(error, SceneCollisionError):
            record_scene_collision(recorder, error)
        elif "SceneCollisionError" in reason:
            record_scene_collision(recorder, reason=reason)
    if plan is not None:
        if pin_model is None:
            from robots.panda import load_pinocchio

            pin_model = load_pinocchio()
        if graph is not None:
            from artisg.recording.world import record_clearance

            record_clearance(recorder, stances or (plan,), graph, pin_model=pin_model)
        bases = [np.asarray(p.T_world_base, dtype=float)[:3, 3] for p in (stances or (plan,))]
        recorder.log("world/plan/base", rr.Points3D(bases, radii=0.04, colors=PLANNED_COLOR,
                                                    labels=["Panda base"] if len(bases) == 1 else
                                                    [f"Panda base, stance {k + 1}" for k in range(len(bases))]),
                     static=True)
        tip = plan.tip_path
        for seg in tip.SEGMENTS:
            poses = np.asarray(tip.segment(seg))
            if len(poses):
                recorder.log(f"world/plan/tip_path/{seg}", rr.LineStrips3D([poses[:, :3, 3]], labels=[seg],
                                                                           radii=0.003), static=True)
        retrieval = getattr(plan, "retrieval", None)
        lines = [f"# open {plan.target!r}: {plan.method}", "",
                 f"element {plan.element_id} of {plan.object_id}, planned opening fraction {plan.opening_fraction}"]
        if retrieval is not None:
            lines += ["", "candidates: " + ", ".join(f"{e} {s:.3f}" for e, s in retrieval.candidates[:5])]
        lines += ["", "planning [s]: " + ", ".join(f"{k} {v:.3f}" for k, v in plan.timings_s.items())]
        recorder.log("plan/summary", rr.TextDocument("\n".join(lines), media_type="text/markdown"), static=True)
        if report is not None:
            parts = getattr(report, "parts", None) or (report,)
            t0 = float(report.t_s[0]) if len(report.t_s) else None
            contacts = result.get("contacts") if getattr(report, "reason", None) == "contact_force" else None
            for k, (p, part) in enumerate(zip(stances or (plan,), parts)):
                record_execution(recorder, p.trajectory, part, pin_model=pin_model, t0_s=t0,
                                 robot_path="world/robot" if k == 0 else f"world/robot_stance{k + 1}",
                                 contacts=contacts)
            t_s = np.asarray(report.t_s)
            t_end = float(t_s[-1] - t_s[0]) if len(t_s) else 0.0
    record_result(recorder, result, t_end=t_end)
