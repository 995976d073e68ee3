"""Time parameterization: joint paths -> 1 kHz samples under the Franka limits, and their assembly into a JointTrajectory.

- ``time_path``: toppra (time-optimal, reachability analysis) along a joint path under
  joint velocity, acceleration and torque limits (torque via Pinocchio's RNEA plus the
  drives' armature, as the MuJoCo model has it), all scaled by a safety factor, and an
  optional Cartesian TCP speed cap. toppra's constant-acceleration profile s(t) is sampled
  at dt and smoothed by two box filters (SMOOTHING_S): acceleration becomes continuous, so
  the jerk is bounded (toppra has no jerk limit), and the motion still starts and ends at
  rest. The sampled result is checked against the true limits; on a miss the safety factor
  shrinks (SAFETY_SHRINK) and it is re-timed.
- ``time_path`` takes an optional TCP acceleration cap too (a toppra second-order constraint on the
  TCP's classical acceleration, Pinocchio): on the pull the hand drags a door or drawer of several kg,
  and a 2 m/s^2 speed-up or stop at the joint limits' pace is a 20-30 N shove on the handle.
- ``point_to_point``: ruckig (community edition), a jerk-limited rest-to-rest move with phase
  synchronization (a straight line in joint space), duration a multiple of dt. Given the
  Pinocchio model, its jerk also keeps the torque rate within TORQUE_RATE_SHARE of the Franka's
  1000 Nm/s: on a line q0 + s(t) dq the inertial torque changes at M(q) dq d3s/dt3, so the
  jerk limits are scaled to the configuration's inertia. Franka's own jerk limits (7500
  rad/s^3 on joint 1) would ask an outstretched arm for ~14000 Nm/s, which the torque-rate
  limiter turns into a lag that the stiff controller then overshoots.
- ``time_path`` checks the torque rate of its samples too (re-timing slower on a miss).
- ``time_path`` keeps the spline within the position limits: where the joint path turns back near a
  limit (the IK holds the joint LIMIT margin inside and lets it go again), a cubic spline through the
  waypoints overshoots between them. Midpoints of the straight joint-space segments there (inside the
  limits, which are a box) are added until the spline stays inside (``contain_spline``).
- ``dwell``: the arm at rest while the gripper moves.
- ``assemble``: segments -> one JointTrajectory with gripper widths and stage labels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from artisg.errors import InputError
from executor.errors import PlanningError
from executor.joint_trajectory import STAGES, JointTrajectory
from robots.limits import FRANKA_LIMITS, FrankaLimits
from robots.panda import ARM_ARMATURE, FINGER_JOINT_NAMES, PandaPinocchio

DT_S = FRANKA_LIMITS.control_period  # 1 ms
SAFETY_FACTOR = 0.85  # fraction of each Franka limit the time parameterization may use
SAFETY_SHRINK = 0.8  # factor applied to the safety factor when a sampled trajectory misses a limit
MAX_RETIMES = 3
# Waypoints nearer than this to the previous one are dropped before the spline [rad]: a hand holding still
# (a demonstration's first contact) leaves millimetre steps in changing directions, and a spline through them
# in arc length turns so sharply that no timing keeps the acceleration limit.
MIN_WAYPOINT_STEP_RAD = 0.02
# A short step (below CORNER_STEP_RAD) that turns the path by more than MAX_CORNER_DEG is jitter (the hand
# settling at the end of a demonstration), not motion: its waypoint is dropped too. A spline through such a
# corner nearly stops there, and toppra timed one microwave pull (2.2 s without it) at 944 s.
MAX_CORNER_DEG = 45.0
CORNER_STEP_RAD = 0.05
GRIDPOINTS_PER_WAYPOINT = 3
MIN_GRIDPOINTS = 100
MAX_GRIDPOINTS = 1000
SMOOTHING_S = (0.02, 0.01)  # widths of the two box filters on s(t) [s]
MAX_TCP_SPEED_MPS = 0.25  # TCP speed cap on Cartesian segments (pull, pre-grasp line) [m/s]
MAX_TCP_ROT_SPEED_RADPS = 1.0  # TCP rotation speed cap [rad/s]
MIN_SEGMENT_LENGTH_RAD = 1e-6  # joint paths shorter than this are a dwell
# The spline may come no nearer a position limit than this [rad] (validation allows 0); at most
# SPLINE_REFINEMENTS rounds of midpoints are added where it does, SPLINE_CHECKS_PER_INTERVAL samples per interval.
SPLINE_LIMIT_MARGIN_RAD = 0.002
SPLINE_REFINEMENTS = 6
SPLINE_CHECKS_PER_INTERVAL = 16
# Share of the torque-rate limit a ruckig move's inertial torque may use; the rest is left to the
# velocity terms and the feedback.
TORQUE_RATE_SHARE = 0.5
INERTIA_SAMPLES = 5  # configurations along a ruckig line where the mass matrix is taken


@dataclass(frozen=True)
class TimedSegment:
    """Arm samples at a fixed period from t = 0: q [rad], qd [rad/s], qdd [rad/s^2], each shape (K, 7), K >= 1."""

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray

    def __len__(self) -> int:
        return len(self.q)


_ARM_MODELS: dict = {}


def arm_dynamics_model(pin_model: PandaPinocchio):
    """(model, data) of the 7 arm joints with the fingers locked closed (pinocchio.buildReducedModel),
    cached per Panda model: RNEA then takes arm arrays (7,) directly."""
    import pinocchio as pin

    key = id(pin_model.model)
    if key not in _ARM_MODELS:
        model = pin_model.model
        lock = [model.getJointId(n) for n in FINGER_JOINT_NAMES]
        arm = pin.buildReducedModel(model, lock, pin.neutral(model))
        _ARM_MODELS[key] = (arm, arm.createData(), pin_model.model)  # keep the full model alive with its id
    arm, data, _ = _ARM_MODELS[key]
    return arm, data


def inverse_dynamics(pin_model: PandaPinocchio):
    """tau(q, qd, qdd) [Nm], shape (7,), for arm arrays (7,): RNEA (fingers closed) + ARM_ARMATURE * qdd."""
    import pinocchio as pin

    model, data = arm_dynamics_model(pin_model)
    rnea = pin.rnea

    def inv_dyn(q, qd, qdd):
        return rnea(model, data, q, qd, qdd) + ARM_ARMATURE * qdd

    return inv_dyn


def tcp_acceleration(pin_model: PandaPinocchio):
    """a(q, qd, qdd) [m/s^2], shape (3,), for arm arrays (7,): the TCP's classical linear acceleration in the
    base frame (J qdd + dJ qd, with the omega x v term), as toppra's second-order constraints want it."""
    import pinocchio as pin

    model, data = arm_dynamics_model(pin_model)
    fid = model.getFrameId(pin_model.model.frames[pin_model.tcp_frame_id].name)
    frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

    def acc(q, qd, qdd):
        pin.forwardKinematics(model, data, q, qd, qdd)
        pin.updateFramePlacement(model, data, fid)
        return pin.getFrameClassicalAcceleration(model, data, fid, frame).linear.copy()

    return acc


def joint_torques(pin_model: PandaPinocchio, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
    """Arm torques [Nm] (N, 7) along samples (N, 7): RNEA (fingers closed) + ARM_ARMATURE * qdd.
    Runs of identical samples (the arm at rest in a dwell) are computed once."""
    inv_dyn = inverse_dynamics(pin_model)
    x = np.ascontiguousarray(np.stack([q, qd, qdd], axis=1))  # (N, 3, 7)
    same = np.r_[False, np.all(np.diff(x, axis=0) == 0.0, axis=(1, 2))]
    tau = np.empty((len(q), 7))
    for k in range(len(q)):
        tau[k] = tau[k - 1] if same[k] else inv_dyn(x[k, 0], x[k, 1], x[k, 2])
    return tau


_STACKED_EYES_3 = np.vstack([np.eye(3), -np.eye(3)])


def _box_kernel(widths_s, dt) -> np.ndarray:
    k = np.ones(1)
    for w in widths_s:
        n = max(1, int(round(w / dt)))
        k = np.convolve(k, np.ones(n) / n)
    return k


def _sample_const_accel(grid: np.ndarray, sd: np.ndarray, dt: float):
    """Sample a piecewise-constant-acceleration profile (gridpoints s_i [rad], path speeds sd_i) at dt."""
    ds = np.diff(grid)
    v0, v1 = sd[:-1], sd[1:]
    dur = 2.0 * ds / np.maximum(v0 + v1, 1e-12)
    acc = (v1 ** 2 - v0 ** 2) / (2.0 * ds)
    t_grid = np.r_[0.0, np.cumsum(dur)]
    T = float(t_grid[-1])
    t = np.arange(int(np.ceil(T / dt)) + 1) * dt
    i = np.clip(np.searchsorted(t_grid, t, side="right") - 1, 0, len(ds) - 1)
    tau = np.minimum(t - t_grid[i], dur[i])
    s = grid[i] + v0[i] * tau + 0.5 * acc[i] * tau ** 2
    s_d = v0[i] + acc[i] * tau
    s_dd = np.where(t <= T, acc[i], 0.0)
    s[-1], s_d[-1], s_dd[-1] = grid[-1], 0.0, 0.0
    return np.minimum(s, grid[-1]), np.maximum(s_d, 0.0), s_dd


def _smooth(s, s_d, s_dd, s_end, kernel):
    L = len(kernel) - 1
    if L == 0:
        return s, s_d, s_dd
    z = np.zeros(L)
    s_f = np.convolve(np.r_[z, s, np.full(L, s_end)], kernel, "valid")
    sd_f = np.convolve(np.r_[z, s_d, z], kernel, "valid")
    sdd_f = np.convolve(np.r_[z, s_dd, z], kernel, "valid")
    return s_f, sd_f, sdd_f


def thin_waypoints(q_waypoints: np.ndarray, min_step_rad: float) -> np.ndarray:
    """The waypoints (M, 7) [rad] without those closer than `min_step_rad` (joint-space norm) to the last
    one kept; the first and the last are always kept (the last replaces a kept one too near it)."""
    kept = [0]
    for k in range(1, len(q_waypoints)):
        if np.linalg.norm(q_waypoints[k] - q_waypoints[kept[-1]]) >= min_step_rad:
            kept.append(k)
    if kept[-1] != len(q_waypoints) - 1:
        if len(kept) > 1:
            kept[-1] = len(q_waypoints) - 1
        else:
            kept.append(len(q_waypoints) - 1)
    return np.asarray(q_waypoints)[kept]


def drop_sharp_corners(q_waypoints: np.ndarray, max_turn_deg: float = MAX_CORNER_DEG,
                       short_step_rad: float = CORNER_STEP_RAD) -> np.ndarray:
    """The waypoints (M, 7) [rad] without interior ones where the joint path turns by more than
    `max_turn_deg` [deg] next to a step shorter than `short_step_rad` [rad]; first and last kept."""
    q = np.asarray(q_waypoints, dtype=float)
    cos_max = np.cos(np.radians(max_turn_deg))
    while len(q) > 2:
        d = np.diff(q, axis=0)
        n = np.linalg.norm(d, axis=1)
        cos = np.einsum("ij,ij->i", d[1:], d[:-1]) / np.maximum(n[1:] * n[:-1], 1e-12)
        bad = np.flatnonzero((cos < cos_max) & (np.minimum(n[1:], n[:-1]) < short_step_rad))
        if not len(bad):
            break
        k = int(bad[np.argmin(cos[bad])]) + 1  # the sharpest corner's waypoint
        q = np.delete(q, k, axis=0)
    return q


def _spline(qw: np.ndarray):
    import toppra as ta

    ss = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(qw, axis=0), axis=1))]
    return ss, ta.SplineInterpolator(ss, qw)


def contain_spline(q_waypoints: np.ndarray, limits: FrankaLimits = FRANKA_LIMITS, *,
                   margin_rad: float = SPLINE_LIMIT_MARGIN_RAD, rounds: int = SPLINE_REFINEMENTS):
    """The waypoints (M, 7) [rad], with midpoints added in the intervals where the cubic spline through them
    (in joint-space arc length) comes within ``margin_rad`` of a position limit, and that spline: returns
    (waypoints (M', 7), ss (M',), path).

    Raises:
        PlanningError: a waypoint is outside the limits, or the spline still leaves them after ``rounds``.
    """
    qw = np.asarray(q_waypoints, dtype=float)
    lo, hi = limits.q_min + margin_rad, limits.q_max - margin_rad
    if np.any(qw < limits.q_min) or np.any(qw > limits.q_max):
        raise PlanningError("a joint-path waypoint is outside the Franka position limits")
    u = np.linspace(0.0, 1.0, SPLINE_CHECKS_PER_INTERVAL + 1)[1:-1]
    for _ in range(rounds + 1):
        ss, path = _spline(qw)
        s = (ss[:-1, None] + np.diff(ss)[:, None] * u[None, :]).ravel()
        q = path(s).reshape(len(ss) - 1, len(u), 7)
        out = np.flatnonzero(np.any((q < lo) | (q > hi), axis=(1, 2)))
        if not len(out):
            return qw, ss, path
        mid = 0.5 * (qw[out] + qw[out + 1])
        qw = np.insert(qw, out + 1, mid, axis=0)
    raise PlanningError(f"the joint-path spline still leaves the position limits after {rounds} refinements")


def time_path(q_waypoints: np.ndarray, pin_model: PandaPinocchio, *, dt: float = DT_S,
              safety: float = SAFETY_FACTOR, max_tcp_speed_mps: float | None = MAX_TCP_SPEED_MPS,
              max_tcp_rot_speed_radps: float = MAX_TCP_ROT_SPEED_RADPS, limits: FrankaLimits = FRANKA_LIMITS,
              gridpoints: int | None = None, max_tcp_acc_mps2: float | None = None) -> TimedSegment:
    """Time a joint path (waypoints (M, 7) [rad]) from rest to rest under the Franka limits (module docstring).

    The waypoints are joined by a cubic spline in the joint-space arc length s [rad].
    ``max_tcp_acc_mps2``: a cap on each component of the TCP's acceleration [m/s^2] (None: none), kept by
    toppra at its gridpoints (the smoothing of s(t) only lowers it).

    Raises:
        PlanningError: toppra finds no parameterization, or the sampled result misses a limit
            after MAX_RETIMES re-timings.
    """
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    qw = np.asarray(q_waypoints, dtype=float)
    if qw.ndim != 2 or qw.shape[1] != 7 or len(qw) < 1:
        raise InputError(f"joint waypoints must have shape (M >= 1, 7), got {qw.shape}")
    qw = drop_sharp_corners(thin_waypoints(qw, MIN_WAYPOINT_STEP_RAD))
    length = float(np.sum(np.linalg.norm(np.diff(qw, axis=0), axis=1)))
    if len(qw) < 2 or length < MIN_SEGMENT_LENGTH_RAD:
        return dwell(qw[0], 0.0, dt)
    if len(qw) == 2:  # a spline needs 3 points: add the midpoint
        qw = np.stack([qw[0], 0.5 * (qw[0] + qw[1]), qw[1]])
    qw, ss, path = contain_spline(qw, limits)
    inv_dyn = inverse_dynamics(pin_model)
    tcp_acc = tcp_acceleration(pin_model) if max_tcp_acc_mps2 is not None else None

    # Cartesian speed factor c(s) = max(|dp/ds| / v_max, |dtheta/ds| / w_max): the cap is sd <= 1 / c(s).
    cart = None
    if max_tcp_speed_mps is not None:
        T = np.stack([pin_model.tcp_pose(q) for q in qw])
        dp = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1)
        rel = np.einsum("nji,njk->nik", T[:-1, :3, :3], T[1:, :3, :3])
        dth = np.arccos(np.clip(0.5 * (np.trace(rel, axis1=1, axis2=2) - 1.0), -1.0, 1.0))
        c_seg = np.maximum(dp / max_tcp_speed_mps, dth / max_tcp_rot_speed_radps) / np.diff(ss)
        cart = (0.5 * (ss[:-1] + ss[1:]), c_seg)

    n_grid = gridpoints or int(np.clip(GRIDPOINTS_PER_WAYPOINT * len(qw), MIN_GRIDPOINTS, MAX_GRIDPOINTS))
    grid = np.linspace(0.0, ss[-1], n_grid)
    kernel = _box_kernel(SMOOTHING_S, dt)
    f = float(safety)
    worst = ""
    # toppra calls the velocity-limit function at the gridpoints only: tabulate it there once.
    ps_grid = np.abs(path(grid, 1))
    c_grid = np.interp(grid, cart[0], cart[1]) if cart is not None else np.zeros(len(grid))
    cart_cap = np.where(c_grid[:, None] > 1e-12, ps_grid / np.maximum(c_grid, 1e-12)[:, None] + 1e-9, np.inf)
    for _ in range(MAX_RETIMES + 1):
        v_grid = np.minimum(f * limits.dq_max[None, :], cart_cap)

        def vlim(s, v_grid=v_grid):
            v = v_grid[min(int(np.searchsorted(grid, s - 1e-12)), len(grid) - 1)]
            return np.stack([-v, v], axis=1)

        cons = [
            constraint.JointVelocityConstraintVarying(vlim),
            constraint.JointAccelerationConstraint(np.stack([-f * limits.ddq_max, f * limits.ddq_max], axis=1)),
            constraint.JointTorqueConstraint(inv_dyn, np.stack([-f * limits.tau_max, f * limits.tau_max], axis=1),
                                             np.zeros(7)),
        ]
        if max_tcp_acc_mps2 is not None:
            cons.append(constraint.SecondOrderConstraint(tcp_acc, lambda q: _STACKED_EYES_3,
                                                         lambda q, a=max_tcp_acc_mps2: np.full(6, a), 7))
        inst = algo.TOPPRA(cons, path, gridpoints=grid, parametrizer="ParametrizeConstAccel")
        inst.compute_parameterization(0.0, 0.0)
        data = inst.problem_data
        if data.sd_vec is None or str(data.return_code) != str(algo.ParameterizationReturnCode.Ok) \
                or not np.all(np.isfinite(data.sd_vec)):
            raise PlanningError(f"toppra found no time parameterization of the joint path ({data.return_code})")
        s, s_d, s_dd = _sample_const_accel(np.asarray(data.gridpoints), np.asarray(data.sd_vec), dt)
        s, s_d, s_dd = _smooth(s, s_d, s_dd, ss[-1], kernel)
        ps, pss = path(s, 1), path(s, 2)
        seg = TimedSegment(path(s), ps * s_d[:, None], ps * s_dd[:, None] + pss * (s_d ** 2)[:, None])
        seg.q[0], seg.q[-1] = qw[0], qw[-1]
        seg.qd[[0, -1]] = 0.0
        seg.qdd[[0, -1]] = 0.0
        jerk = np.abs(np.diff(seg.qdd, axis=0)) / dt
        tau_rate = np.abs(np.diff(joint_torques(pin_model, seg.q, seg.qd, seg.qdd), axis=0)) / dt
        ratios = {"velocity": np.max(np.abs(seg.qd) / limits.dq_max),
                  "acceleration": np.max(np.abs(seg.qdd) / limits.ddq_max),
                  "jerk": np.max(jerk / limits.dddq_max) if len(jerk) else 0.0,
                  "torque rate": np.max(tau_rate / limits.tau_rate_max) if len(tau_rate) else 0.0}
        worst = max(ratios, key=ratios.get)
        if ratios[worst] <= 1.0:
            return seg
        f *= SAFETY_SHRINK
    raise PlanningError(f"timed path still breaks the {worst} limit after {MAX_RETIMES} re-timings (safety {f:.2f})")


def torque_rate_jerk(q0: np.ndarray, q1: np.ndarray, pin_model: PandaPinocchio, *, share: float = TORQUE_RATE_SHARE,
                     limits: FrankaLimits = FRANKA_LIMITS) -> np.ndarray:
    """Per-joint jerk limits [rad/s^3] (7,) under which a move q0 -> q1 [rad] keeps its inertial torque rate
    within ``share`` of ``limits.tau_rate_max``: jerk_j = |dq_j| c with sum_j |M_ij| jerk_j <= share *
    tau_rate_max_i for every joint i (M with the drives' armature, the worst of INERTIA_SAMPLES
    configurations on the line). The bound holds however ruckig times the joints (it falls back from
    phase to time synchronization when the velocity or acceleration limits force it). Never above
    ``limits.dddq_max``."""
    import pinocchio as pin

    model, data = arm_dynamics_model(pin_model)
    q0 = np.asarray(q0, dtype=float)
    dq = np.asarray(q1, dtype=float) - q0
    worst = 0.0  # largest sum_j |M_ij dq_j| / tau_rate_max_i over the line [s]
    for s in np.linspace(0.0, 1.0, INERTIA_SAMPLES):
        M = pin.crba(model, data, q0 + s * dq)
        M = np.triu(M) + np.triu(M, 1).T  # crba fills the upper triangle
        M[np.diag_indices(7)] += ARM_ARMATURE
        worst = max(worst, float(np.max(np.abs(M) @ np.abs(dq) / limits.tau_rate_max)))
    if worst <= 0.0:
        return np.array(limits.dddq_max)
    s_jerk = share / worst  # the largest allowed jerk per radian of the move [1/s^3]
    return np.minimum(limits.dddq_max, np.maximum(np.abs(dq) * s_jerk, 1e-3 * limits.dddq_max))


def point_to_point(q0: np.ndarray, q1: np.ndarray, *, dt: float = DT_S, safety: float = SAFETY_FACTOR,
                   limits: FrankaLimits = FRANKA_LIMITS, pin_model: PandaPinocchio | None = None) -> TimedSegment:
    """A jerk-limited rest-to-rest move q0 -> q1 [rad], shape (7,), with ruckig; samples at dt, both ends included.

    With ``pin_model`` the jerk limits also keep the torque rate in bounds (``torque_rate_jerk``).
    """
    import ruckig

    q0, q1 = np.asarray(q0, dtype=float), np.asarray(q1, dtype=float)
    if np.max(np.abs(q1 - q0)) < MIN_SEGMENT_LENGTH_RAD:
        return dwell(q0, 0.0, dt)
    jerk_max = safety * limits.dddq_max
    if pin_model is not None:
        jerk_max = np.minimum(jerk_max, torque_rate_jerk(q0, q1, pin_model, limits=limits))
    otg = ruckig.Ruckig(7, dt)
    inp = ruckig.InputParameter(7)
    inp.current_position, inp.target_position = q0.tolist(), q1.tolist()
    inp.current_velocity = inp.current_acceleration = inp.target_velocity = inp.target_acceleration = [0.0] * 7
    inp.max_velocity = (safety * limits.dq_max).tolist()
    inp.max_acceleration = (safety * limits.ddq_max).tolist()
    inp.max_jerk = jerk_max.tolist()
    inp.synchronization = ruckig.Synchronization.Phase
    inp.duration_discretization = ruckig.DurationDiscretization.Discrete
    traj = ruckig.Trajectory(7)
    result = otg.calculate(inp, traj)
    if result not in (ruckig.Result.Working, ruckig.Result.Finished):
        raise PlanningError(f"ruckig could not plan the move ({result})")
    n = int(round(traj.duration / dt)) + 1
    out = np.empty((3, n, 7))
    for k in range(n):
        p, v, a = traj.at_time(min(k * dt, traj.duration))
        out[0, k], out[1, k], out[2, k] = p, v, a
    out[0, -1], out[1:, -1] = q1, 0.0
    return TimedSegment(out[0], out[1], out[2])


def dwell(q: np.ndarray, duration_s: float, dt: float = DT_S) -> TimedSegment:
    """The arm at rest at q [rad] (7,) for duration_s [s] (round(duration / dt) + 1 samples)."""
    n = int(round(max(duration_s, 0.0) / dt)) + 1
    return TimedSegment(np.tile(np.asarray(q, dtype=float), (n, 1)), np.zeros((n, 7)), np.zeros((n, 7)))


def assemble(parts: list[tuple[str, TimedSegment, tuple[float, float]]], T_world_base: np.ndarray,
             dt: float = DT_S) -> JointTrajectory:
    """Concatenate segments into one JointTrajectory.

    Args:
        parts: (stage name in STAGES, segment, (gripper width at its start, at its end) [m]);
            each segment starts where the previous ended (its first sample is dropped as a duplicate).
            The width ramps linearly over the segment.
        T_world_base: the base pose the joint trajectory belongs to.
    """
    qs, qds, qdds, widths, stages = [], [], [], [], []
    prev = None
    for k, (name, seg, (w0, w1)) in enumerate(parts):
        if name not in STAGES:
            raise InputError(f"unknown stage {name!r}: choose one of {', '.join(STAGES)}")
        if prev is not None and np.max(np.abs(seg.q[0] - prev)) > 1e-9:
            raise PlanningError(f"stage {name!r} does not start where the previous one ended "
                                f"(gap {np.max(np.abs(seg.q[0] - prev)):.2e} rad)")
        sl = slice(0 if k == 0 else 1, None)
        n = len(seg)
        w = np.linspace(w0, w1, n) if n > 1 else np.array([w1])
        qs.append(seg.q[sl]), qds.append(seg.qd[sl]), qdds.append(seg.qdd[sl]), widths.append(w[sl])
        stages.append(np.full(len(seg.q[sl]), STAGES.index(name)))
        prev = seg.q[-1]
    return JointTrajectory(dt, np.concatenate(qs), np.concatenate(qds), np.concatenate(qdds),
                           np.concatenate(widths), np.concatenate(stages), STAGES, T_world_base)
