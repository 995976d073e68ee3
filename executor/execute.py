"""Execution: play a JointTrajectory on a RobotInterface at its control rate, with reflexes, and report.

`execute` checks the start, runs `JointImpedanceController` once per sample, holds the final
configuration for a settle time, and stops the robot. It aborts (and stops) on:

- "contact_force": the estimated external force at the hand exceeds
  `ReflexLimits.hand_force_n`, or an external joint torque exceeds `joint_torque_nm`
  (a collision anywhere on the arm);
- "tracking_error": a joint is further than the stage's tracking bound from its reference;
- "non_finite": the robot reports NaN/inf or the controller produces it.

Before anything moves it refuses with "start_mismatch" if the robot is not at rest at the
trajectory's first configuration. These are outcomes, returned in an ExecutionReport, not
exceptions; a trajectory whose period differs from the robot's raises InputError.

`hold_until_rest` holds the arm where it is until it has come to rest (bounded in robot time by
REST_TIMEOUT_S), e.g. after a mobile base has driven with the arm held (executor.stances): the next
motion is then checked, and if need be re-planned, against a robot that no longer moves.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from artisg.errors import InputError
from executor.control import ControllerGains, JointImpedanceController, gain_schedule
from executor.joint_trajectory import N_ARM_JOINTS, STAGES, JointTrajectory
from executor.robot_interface import JointCommand, RobotInterface, RobotState

# Reflex thresholds, 1.5 x franka_ros' default collision behaviour (20 N at the hand;
# [20, 20, 18, 18, 16, 14, 12] Nm at the joints): a drawer or door pulled at planning speed
# needs < 10 N, a hand driven into furniture by the stiff controller passes 30 N within
# a few millimetres.
HAND_FORCE_N = 30.0  # [N]
JOINT_TORQUE_NM = (30.0, 30.0, 27.0, 27.0, 24.0, 21.0, 18.0)  # [Nm]
TRACKING_ERROR_RAD = 0.05  # [rad] per joint in stiff stages (free-space error is ~0.005)
TRACKING_ERROR_COMPLIANT_RAD = 0.2  # [rad] per joint while compliant
START_TOLERANCE_RAD = 0.01  # [rad] robot vs trajectory start, per joint
START_SPEED_TOLERANCE = 0.05  # [rad/s] a motion starts at rest
SETTLE_S = 0.3  # [s] hold of the final configuration after the trajectory
SETTLE_STAGE = "settle"
# hold_until_rest: the arm is at rest once every joint has been slower than REST_SPEED_RAD_S for REST_DWELL_S
# (well inside the start check's speed tolerance, so a motion that follows meets it); a hold that is not at rest
# after REST_TIMEOUT_S of robot time gives up (the stiff hold, wn 40 rad/s critically damped, stops a joint
# swinging at 0.1 rad/s within ~0.1 s).
REST_SPEED_RAD_S = 0.1 * START_SPEED_TOLERANCE  # [rad/s]
REST_DWELL_S = 0.05  # [s]
REST_TIMEOUT_S = 2.0  # [s]


@dataclass(frozen=True)
class ReflexLimits:
    """Thresholds that abort an execution.

    Attributes:
        hand_force_n: max norm of the external force at the hand [N].
        joint_torque_nm: max |external torque| per joint [Nm], shape (7,).
        tracking_error_rad: max |q_ref - q| per joint in stiff stages [rad].
        tracking_error_compliant_rad: the same while the controller is compliant [rad].
        start_tolerance_rad: max |q - q_ref[0]| per joint before starting [rad].
        start_speed_rad_s: max |qd| per joint before starting [rad/s].
    """

    hand_force_n: float = HAND_FORCE_N
    joint_torque_nm: tuple[float, ...] = JOINT_TORQUE_NM
    tracking_error_rad: float = TRACKING_ERROR_RAD
    tracking_error_compliant_rad: float = TRACKING_ERROR_COMPLIANT_RAD
    start_tolerance_rad: float = START_TOLERANCE_RAD
    start_speed_rad_s: float = START_SPEED_TOLERANCE

    def __post_init__(self):
        tau = tuple(float(v) for v in np.ravel(self.joint_torque_nm))
        if len(tau) != N_ARM_JOINTS or not all(v > 0 for v in tau):
            raise InputError(f"joint_torque_nm must be {N_ARM_JOINTS} values > 0 [Nm], got {self.joint_torque_nm!r}")
        object.__setattr__(self, "joint_torque_nm", tau)
        for name in ("hand_force_n", "tracking_error_rad", "tracking_error_compliant_rad", "start_tolerance_rad",
                     "start_speed_rad_s"):
            v = getattr(self, name)
            if not v > 0:
                raise InputError(f"ReflexLimits.{name} must be > 0, got {v!r}")


@dataclass(frozen=True)
class ExecutionReport:
    """What happened when a trajectory was executed. Arrays hold one row per executed control period
    (trajectory samples, then the settle hold), shape (K, ...).

    Attributes:
        completed: the whole trajectory and the settle hold ran without a reflex.
        reason: None, or why it stopped: "start_mismatch", "contact_force", "tracking_error", "non_finite".
        detail: a readable sentence with the values behind `reason` ("" when completed).
        peak_force_n: max external hand force norm seen [N].
        peak_tau_ext_nm: max |external joint torque| seen, per joint [Nm], shape (7,).
        max_tracking_error_rad: max |q_ref - q| over joints and samples [rad] (trajectory samples only).
        n_samples: trajectory samples executed (of len(trajectory)).
        stage_names: the trajectory's stage names plus "settle".
        stage_sim_s: simulated/robot time spent per stage name [s].
        stage_wall_s: wall-clock time spent per stage name (controller + robot step) [s].
        sim_time_s: robot time of the whole execution [s].
        wall_time_s: wall-clock time of the whole execution [s].
        t_s: robot clock per period [s], shape (K,).
        q, qd: measured joint positions and velocities [rad, rad/s], shape (K, 7).
        q_ref: the reference followed [rad], shape (K, 7).
        tau_cmd_nm: commanded torque without gravity [Nm], shape (K, 7).
        tau_ext_nm: estimated external joint torque [Nm], shape (K, 7).
        force_n: external hand force norm [N], shape (K,).
        gripper_width_m: measured finger opening [m], shape (K,).
        stage: index into stage_names per period, shape (K,).
        saturated: periods in which a commanded torque sat at its limit.
        parts: the reports this one joins, one per stance of a mobile base (executor.stances), or None.
        trajectory: the trajectory execute() ran (of joined reports: the last part's), None from
            hold_until_rest. A stance of a mobile base re-planned from the measured state (executor.stances)
            ran another trajectory than its plan's.
        joint_opening: an evaluator's probe, not the executor's: the articulated scene joint's opening
            from its closed value per period [rad or m], shape (K,), read from the simulator's ground
            truth and attached after execution (artisg.eval.open_eval); None from execute() itself,
            which never sees it.
    """

    completed: bool
    reason: str | None
    detail: str
    peak_force_n: float
    peak_tau_ext_nm: np.ndarray
    max_tracking_error_rad: float
    n_samples: int
    stage_names: tuple[str, ...]
    stage_sim_s: dict[str, float]
    stage_wall_s: dict[str, float]
    sim_time_s: float
    wall_time_s: float
    t_s: np.ndarray = field(repr=False)
    q: np.ndarray = field(repr=False)
    qd: np.ndarray = field(repr=False)
    q_ref: np.ndarray = field(repr=False)
    tau_cmd_nm: np.ndarray = field(repr=False)
    tau_ext_nm: np.ndarray = field(repr=False)
    force_n: np.ndarray = field(repr=False)
    gripper_width_m: np.ndarray = field(repr=False)
    stage: np.ndarray = field(repr=False)
    saturated: int = 0
    joint_opening: np.ndarray | None = field(default=None, repr=False)
    parts: tuple | None = field(default=None, repr=False)
    trajectory: JointTrajectory | None = field(default=None, repr=False)

    @property
    def real_time_factor(self) -> float:
        """Robot time per wall-clock time (> 1: faster than real time)."""
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else math.inf


def _finite(state: RobotState) -> bool:
    return math.isfinite(float(state.q @ state.q + state.qd @ state.qd + state.f_ext_n @ state.f_ext_n
                               + state.tau_ext_nm @ state.tau_ext_nm))


def execute(trajectory: JointTrajectory, robot: RobotInterface, *, reflex: ReflexLimits = ReflexLimits(),
            gains: ControllerGains | None = None, controller: JointImpedanceController | None = None,
            settle_s: float = SETTLE_S, progress: bool = False) -> ExecutionReport:
    """Run `trajectory` on `robot` (connect, check start, track, settle, stop) and report.

    Args:
        trajectory: the plan; its dt_s must equal robot.control_period_s.
        robot: any RobotInterface (the MuJoCo world, a real Franka client).
        reflex: abort thresholds.
        gains: controller gains (ignored when `controller` is given).
        controller: a JointImpedanceController to reuse (saves loading Pinocchio).
        settle_s: hold of the final configuration after the last sample [s], >= 0.
        progress: draw a progress bar on stderr.
    """
    if not math.isclose(trajectory.dt_s, robot.control_period_s, rel_tol=1e-9):
        raise InputError(f"trajectory period {trajectory.dt_s} s differs from the robot's control period "
                         f"{robot.control_period_s} s; re-time the trajectory at the robot's rate")
    if not settle_s >= 0:
        raise InputError(f"settle_s must be >= 0 s, got {settle_s!r}")
    ctrl = controller if controller is not None else JointImpedanceController(gains)
    g = ctrl.gains
    wn_traj = gain_schedule(trajectory, g)
    n_traj = len(trajectory)
    n_settle = int(round(settle_s / trajectory.dt_s))
    n_total = n_traj + n_settle
    wn = np.r_[wn_traj, np.full(n_settle, wn_traj[-1])]
    # tracking bound follows the stiffness: compliant bound at compliant_wn, stiff bound at stiff_wn
    span = g.stiff_wn - g.compliant_wn
    blend = np.ones_like(wn) if span == 0 else (wn - g.compliant_wn) / span
    err_bound = reflex.tracking_error_compliant_rad + blend * (reflex.tracking_error_rad
                                                               - reflex.tracking_error_compliant_rad)
    stage_names = trajectory.stage_names + (SETTLE_STAGE,)
    stage = np.r_[trajectory.stage, np.full(n_settle, len(trajectory.stage_names))].astype(int)
    tau_limit = np.asarray(reflex.joint_torque_nm)
    inv_tau_limit = 1.0 / tau_limit

    t_s = np.zeros(n_total)
    q_log = np.zeros((n_total, N_ARM_JOINTS))
    qd_log = np.zeros((n_total, N_ARM_JOINTS))
    tau_log = np.zeros((n_total, N_ARM_JOINTS))
    tau_ext_log = np.zeros((n_total, N_ARM_JOINTS))
    f_log = np.zeros(n_total)
    w_log = np.zeros(n_total)
    wall = np.zeros(n_total)
    reason, detail = None, ""
    k_done = 0

    state = robot.connect()
    t0_sim = state.t_s
    start_err = float(np.abs(state.q - trajectory.q[0]).max())
    start_speed = float(np.abs(state.qd).max())
    wall0 = time.perf_counter()
    if not _finite(state):
        reason, detail = "non_finite", "the robot's first state holds NaN or inf"
    elif start_err > reflex.start_tolerance_rad or start_speed > reflex.start_speed_rad_s:
        reason = "start_mismatch"
        detail = (f"robot is {start_err:.4f} rad from the trajectory start (tolerance {reflex.start_tolerance_rad}) "
                  f"moving at {start_speed:.4f} rad/s (tolerance {reflex.start_speed_rad_s})")
    else:
        ctrl.reset(trajectory.dt_s)
        steps = range(n_total)
        if progress:
            from artisg.progress import progress as progress_bar

            steps = progress_bar(steps, total=n_total, label="execute")
        # references extended by the settle hold, so the loop has no branches; iterated row by row and
        # scalars as Python floats (zip over them is cheaper than indexing numpy arrays)
        q_ref_all = np.vstack([trajectory.q, np.repeat(trajectory.q[-1:], n_settle, axis=0)])
        qd_ref_all = np.vstack([trajectory.qd, np.zeros((n_settle, N_ARM_JOINTS))])
        qdd_ref_all = np.vstack([trajectory.qdd, np.zeros((n_settle, N_ARM_JOINTS))])
        width_all = np.r_[trajectory.gripper_width_m, np.full(n_settle, trajectory.gripper_width_m[-1])].tolist()
        wn_all = wn.tolist()
        err_sq_all = (err_bound**2).tolist()
        force_sq_max = reflex.hand_force_n**2
        tau_sq_min = float(tau_limit.min()) ** 2  # below this no joint can be over its threshold
        torque, send_command, clock, isfinite = ctrl.torque, robot.send_command, time.perf_counter, math.isfinite
        tocs = []  # wall clock at the end of each period that sent a command
        tic0 = clock()
        # Written for speed (Python at 1 kHz): each check first tests a cheap sufficient bound.
        for k, q_ref, qd_ref, qdd_ref, wn_k, width_k, err_sq in zip(steps, q_ref_all, qd_ref_all, qdd_ref_all,
                                                                    wn_all, width_all, err_sq_all):
            tau = torque(state.q, state.qd, q_ref, qd_ref, qdd_ref, wn_k)
            if not isfinite(tau.dot(tau)):
                reason, detail = "non_finite", f"controller torque is not finite at sample {k}"
                break
            state = send_command(JointCommand(tau, width_k))
            tocs.append(clock())
            q, qd, tau_ext, f = state.q, state.qd, state.tau_ext_nm, state.f_ext_n
            t_s[k] = state.t_s
            q_log[k] = q
            qd_log[k] = qd
            tau_log[k] = tau
            tau_ext_log[k] = tau_ext
            w_log[k] = state.gripper_width_m
            f_sq, tau_sq = float(f.dot(f)), float(tau_ext.dot(tau_ext))
            f_log[k] = f_sq
            # a dot product per array: NaN or inf anywhere makes the sum non-finite
            if not isfinite(f_sq + tau_sq + float(q.dot(qd))):
                reason, detail = "non_finite", f"robot state holds NaN or inf at sample {k}"
                break
            if f_sq > force_sq_max:
                reason = "contact_force"
                detail = (f"hand force {math.sqrt(f_sq):.1f} N > {reflex.hand_force_n} N at "
                          f"t = {state.t_s - t0_sim:.3f} s ({stage_names[stage[k]]})")
                break
            if tau_sq > tau_sq_min:
                ratio = np.abs(tau_ext) * inv_tau_limit
                j = int(np.argmax(ratio))
                if ratio[j] > 1.0:
                    reason = "contact_force"
                    detail = (f"external torque {abs(tau_ext[j]):.1f} Nm > {tau_limit[j]} Nm on joint {j + 1} at "
                              f"t = {state.t_s - t0_sim:.3f} s ({stage_names[stage[k]]})")
                    break
            e = q_ref - q
            if e.dot(e) > err_sq:  # |e|_2 >= |e|_inf: only then look per joint
                err = float(np.abs(e).max())
                if err > err_bound[k]:
                    reason = "tracking_error"
                    detail = (f"tracking error {err:.4f} rad > {err_bound[k]:.4f} rad at "
                              f"t = {state.t_s - t0_sim:.3f} s ({stage_names[stage[k]]})")
                    break
        k_done = len(tocs)
        wall[:k_done] = np.diff(np.r_[tic0, tocs])
    robot.stop()
    wall_total = time.perf_counter() - wall0

    k = k_done
    stage_k = stage[:k]
    n_ref = min(k, n_traj)
    ref = np.r_[trajectory.q[:n_ref], np.repeat(trajectory.q[-1:], k - n_ref, axis=0)]
    f_log = np.sqrt(f_log)
    stage_sim = {name: 0.0 for name in stage_names}
    stage_wall = {name: 0.0 for name in stage_names}
    counts = np.bincount(stage_k, minlength=len(stage_names))
    walls = np.bincount(stage_k, weights=wall[:k], minlength=len(stage_names))
    for i, name in enumerate(stage_names):
        stage_sim[name] += float(counts[i] * trajectory.dt_s)
        stage_wall[name] += float(walls[i])
    tracking = np.abs(ref[:n_ref] - q_log[:n_ref]).max() if n_ref else 0.0
    return ExecutionReport(
        completed=reason is None, reason=reason, detail=detail,
        peak_force_n=float(f_log[:k].max()) if k else 0.0,
        peak_tau_ext_nm=np.abs(tau_ext_log[:k]).max(axis=0) if k else np.zeros(N_ARM_JOINTS),
        max_tracking_error_rad=float(tracking), n_samples=n_ref, stage_names=stage_names,
        stage_sim_s=stage_sim, stage_wall_s=stage_wall, sim_time_s=k * trajectory.dt_s, wall_time_s=wall_total,
        t_s=t_s[:k], q=q_log[:k], qd=qd_log[:k], q_ref=ref, tau_cmd_nm=tau_log[:k], tau_ext_nm=tau_ext_log[:k],
        force_n=f_log[:k],
        gripper_width_m=w_log[:k], stage=stage_k,
        saturated=int(np.any(np.abs(tau_log[:k]) >= ctrl.tau_max * (1 - 1e-9), axis=1).sum()),
        trajectory=trajectory,
    )


def hold_until_rest(robot: RobotInterface, *, stage_names: tuple[str, ...] = STAGES,
                    gripper_width_m: float | None = None, reflex: ReflexLimits = ReflexLimits(),
                    gains: ControllerGains | None = None, controller: JointImpedanceController | None = None,
                    timeout_s: float = REST_TIMEOUT_S, rest_speed_rad_s: float = REST_SPEED_RAD_S,
                    dwell_s: float = REST_DWELL_S) -> ExecutionReport:
    """Hold the arm where it is until it is at rest, then stop the robot; report the hold.

    The reference is the measured configuration at connect(), at zero velocity, with the stiff gains (a
    joint still swinging is braked and brought back to where the hold began, within a mrad of it). The
    hold ends once every joint has been slower than `rest_speed_rad_s` for `dwell_s` in a row, or after
    `timeout_s` of robot time. Reads only the robot's state. The reflexes are execute()'s: the hand force,
    the external joint torques and the stiff tracking bound about the hold's reference.

    Args:
        robot: a RobotInterface (connected or not; connect() is called).
        stage_names: the stage names of the report (those of the trajectory that follows, so the reports
            join: concat_reports); every period is labelled SETTLE_STAGE.
        gripper_width_m: the width commanded meanwhile [m]; None: the measured one at connect().
        reflex, gains, controller: as execute().
        timeout_s, rest_speed_rad_s, dwell_s: the bound [s], the speed that is at rest [rad/s] and how
            long it must last [s].

    Returns:
        An ExecutionReport of the hold's periods (n_samples 0: no trajectory samples; q_ref the hold's
        reference): completed once at rest, the last row then the configuration it rests in; otherwise
        reason "start_mismatch" (not at rest within timeout_s: the next motion cannot start) or a reflex's.
    """
    if not (timeout_s > 0 and rest_speed_rad_s > 0 and dwell_s >= 0):
        raise InputError(f"hold_until_rest needs timeout_s > 0, rest_speed_rad_s > 0 and dwell_s >= 0, got "
                         f"{timeout_s!r}, {rest_speed_rad_s!r}, {dwell_s!r}")
    ctrl = controller if controller is not None else JointImpedanceController(gains)
    dt = robot.control_period_s
    n_max = max(1, int(math.ceil(timeout_s / dt - 1e-9)))
    n_dwell = max(1, int(round(dwell_s / dt)))
    names = tuple(stage_names) + (SETTLE_STAGE,)
    tau_limit = np.asarray(reflex.joint_torque_nm)
    err_bound = reflex.tracking_error_rad
    rows: dict[str, list] = {key: [] for key in ("t", "q", "qd", "tau", "tau_ext", "f", "w", "wall")}
    reason, detail = None, ""
    state = robot.connect()
    wall0 = time.perf_counter()
    if not _finite(state):
        reason, detail = "non_finite", "the robot's state holds NaN or inf before the hold"
    else:
        q_hold = state.q.copy()
        zero = np.zeros(N_ARM_JOINTS)
        width = float(state.gripper_width_m if gripper_width_m is None else gripper_width_m)
        wn = ctrl.gains.stiff_wn
        ctrl.reset(dt)
        still = 0
        tic = time.perf_counter()
        for k in range(n_max):
            tau = ctrl.torque(state.q, state.qd, q_hold, zero, zero, wn)
            if not math.isfinite(float(tau @ tau)):
                reason, detail = "non_finite", f"controller torque is not finite in the hold at period {k}"
                break
            state = robot.send_command(JointCommand(tau, width))
            toc = time.perf_counter()
            for key, v in (("t", state.t_s), ("q", state.q), ("qd", state.qd), ("tau", tau),
                           ("tau_ext", state.tau_ext_nm), ("f", float(np.linalg.norm(state.f_ext_n))),
                           ("w", state.gripper_width_m), ("wall", toc - tic)):
                rows[key].append(v)
            tic = toc
            if not _finite(state):
                reason, detail = "non_finite", f"robot state holds NaN or inf in the hold at period {k}"
                break
            if rows["f"][-1] > reflex.hand_force_n:
                reason = "contact_force"
                detail = f"hand force {rows['f'][-1]:.1f} N > {reflex.hand_force_n} N while holding for rest"
                break
            ratio = np.abs(state.tau_ext_nm) / tau_limit
            j = int(np.argmax(ratio))
            if ratio[j] > 1.0:
                reason = "contact_force"
                detail = (f"external torque {abs(state.tau_ext_nm[j]):.1f} Nm > {tau_limit[j]} Nm on joint {j + 1} "
                          f"while holding for rest")
                break
            err = float(np.abs(q_hold - state.q).max())
            if err > err_bound:
                reason = "tracking_error"
                detail = f"the held arm is {err:.4f} rad > {err_bound} rad from where the hold began"
                break
            still = still + 1 if float(np.abs(state.qd).max()) < rest_speed_rad_s else 0
            if still >= n_dwell:
                break
        else:
            reason = "start_mismatch"
            detail = (f"the arm did not come to rest within {timeout_s} s of holding: moving at "
                      f"{float(np.abs(state.qd).max()):.4f} rad/s (at rest: < {rest_speed_rad_s} rad/s for "
                      f"{dwell_s} s)")
    robot.stop()
    wall_total = time.perf_counter() - wall0
    k = len(rows["t"])
    arr = lambda key: np.asarray(rows[key], dtype=float).reshape((k, N_ARM_JOINTS))
    tau_ext = arr("tau_ext")
    tau_log = arr("tau")
    stage_sim = {name: 0.0 for name in names}
    stage_wall = {name: 0.0 for name in names}
    stage_sim[SETTLE_STAGE] = k * dt
    stage_wall[SETTLE_STAGE] = float(sum(rows["wall"]))
    force = np.asarray(rows["f"], dtype=float)
    return ExecutionReport(
        completed=reason is None, reason=reason, detail=detail,
        peak_force_n=float(force.max()) if k else 0.0,
        peak_tau_ext_nm=np.abs(tau_ext).max(axis=0) if k else np.zeros(N_ARM_JOINTS),
        max_tracking_error_rad=0.0, n_samples=0, stage_names=names, stage_sim_s=stage_sim,
        stage_wall_s=stage_wall, sim_time_s=k * dt, wall_time_s=wall_total,
        t_s=np.asarray(rows["t"], dtype=float), q=arr("q"), qd=arr("qd"),
        q_ref=np.repeat(q_hold[None], k, axis=0) if k else np.zeros((0, N_ARM_JOINTS)),
        tau_cmd_nm=tau_log, tau_ext_nm=tau_ext, force_n=force, gripper_width_m=np.asarray(rows["w"], dtype=float),
        stage=np.full(k, len(names) - 1, dtype=int),
        saturated=int(np.any(np.abs(tau_log) >= ctrl.tau_max * (1 - 1e-9), axis=1).sum()) if k else 0,
    )
