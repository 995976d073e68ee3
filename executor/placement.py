"""Base placement: where to stand the Panda (panda_link0 on the floor or raised on its mobile base's lift column,
z up) so that it reaches a whole TCP path.

Candidates form a grid in front of the target: distance from the grasp point along the
front direction, lateral offset along the front, and a yaw offset from facing the grasp
point. A candidate is dropped if the base's footprint disc (BASE_RADIUS_M + margin) overlaps
the footprint of an object box that reaches down to the base's body (a wall cabinet hanging
above it does not: floor_blockers), or if a path point leaves the arm's reach shell around the
shoulder (judged at the wrist centre); a grid's high lift heights are searched only where no base at its usual
heights is left. The rest are ranked by a geometric score, and the best TOP_K are scored by a
coarse IK (damped least squares on Pinocchio, a subsample of the path, from seed_for's seed; where that
reaches no candidate, again from the wrist-over seeds Q_WRIST_OVER): success = every
sampled pose within tolerance; among successes the largest joint-limit margin wins. Scoring stops
early (in geometric order) at a success with GOOD_MARGIN_RAD, or at ENOUGH_SUCCESSES successes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from executor.errors import Unreachable
from executor.ik import POS_TOL_M, ROT_TOL_RAD
from executor.obstacles import ObstacleBox
from robots.limits import FRANKA_LIMITS
from robots.panda import Q_HOME, PandaPinocchio

BASE_RADIUS_M = 0.15  # the Panda base's footprint radius [m]
BASE_CLEARANCE_M = 0.08  # extra room between the base and any object box [m]
SWEEP_CLEARANCE_M = 0.03  # extra room between the base body and the space a door sweeps (executor.sweep) [m]
# The base body against a swinging door (swept_base), from the Panda's collision meshes (base frame, arm
# reaching along +x at q1 = 0): link0's foot, to 0.1 m up, spans x -0.153..0.072 m (its cable outlet behind),
# y +-0.094 m; above it link0/link1 are a column of radius 0.055 m; link1's joint-2 housing (0.3-0.39 m) reaches
# 0.129 m out on the arm's right side (-y at q1 = 0), turning with q1 towards the hand.
FOOT_TOP_M = 0.10
FOOT_X_RANGE_M = (-0.153, 0.072)
FOOT_HALF_WIDTH_M = 0.094
STEM_RADIUS_M = 0.055
HOUSING_BOTTOM_M = 0.30
HOUSING_REACH_M = 0.129
COLUMN_RADIUS_M = 0.17  # the lift column under a raised base (0.24 m square, as franka_world draws it) [m]
MIN_COLUMN_HEIGHT_M = 0.01  # a base lower than this stands on the floor: no column
# Top of the base's body above panda_link0 [m]: link0 and link1 (collision meshes up to 0.388 m) only turn
# about the base z axis. A box whose bottom lies above it (plus BASE_CLEARANCE_M) does not keep the base off
# the floor beneath it; the arm's links up there are for the fine IK's collision limit and the start check.
BASE_BODY_TOP_M = 0.39
SHOULDER_BASE = np.array([0.0, 0.0, 0.333])  # panda_joint2 in the base frame [m]
# Reach is judged at the wrist centre, WRIST_BEHIND_TCP_M behind the TCP along -approach (hand 0.1034 m +
# flange 0.107 m): upper arm 0.316 m + forearm 0.384 m put it at most ~0.76 m from the shoulder, stretched.
WRIST_BEHIND_TCP_M = 0.21
REACH_MAX_M = 0.72  # keeps the elbow bent (away from the q4 -> 0 singularity)
REACH_MIN_M = 0.15
REACH_PREFERRED_M = 0.5
TOP_K = 10  # candidates scored by coarse IK
COARSE_POSES = 8  # path poses the coarse IK checks per candidate
COARSE_FIRST_ITERATIONS = 60
COARSE_ITERATIONS = 15
COARSE_DAMPING = 0.05  # DLS damping [m or rad]
COARSE_STEP_MAX_RAD = 0.3  # largest joint step per DLS iteration [rad]
COARSE_LIMIT_GAIN = 0.5  # null-space push away from a limit closer than LIMIT_BAND_RAD [1/iteration]
LIMIT_BAND_RAD = 0.4
# Geometric ranking: a hand pointing back at the base (approach against the base->TCP direction) is costly.
FACING_AWAY_COS = 0.2  # wanted minimum of cos(horizontal approach, base->TCP)
FACING_WEIGHT = 0.5  # cost per unit of cosine short of FACING_AWAY_COS
# Stop scoring once a candidate is reached with at least this joint-limit margin [rad].
GOOD_MARGIN_RAD = 0.15
HEIGHT_COST_PER_M = 0.2  # a taller pedestal ranks a little lower than the floor
# ... or once this many candidates are reached; the best margin among those scored wins.
ENOUGH_SUCCESSES = 2
# Coarse IK counts as reached within this multiple of the fine IK tolerance (it is only a screen).
COARSE_TOL_FACTOR = 2.0
COARSE_CONVERGED = 0.3  # a coarse pose is done within this fraction of the fine tolerance
LIMIT_EPS_RAD = 0.04  # coarse solutions stay this far inside the limits (the fine IK keeps 0.03) [rad]

# A seed for a gripper pointing down (TCP z = -base z), hand's x along base -y... the ready pose.
Q_DOWN = np.array([0.0, -0.5, 0.0, -2.3, 0.0, 1.8, np.pi / 4])
Q_DOWN.setflags(write=False)
DOWN_APPROACH_COS = 0.7  # an approach with z-component below -this uses Q_DOWN
# Seeds with the wrist turned over (q5 near +-2.7) [rad], tried where seed_for's seed reaches no base. On
# Q_HOME's branch (q5 = 0) a level hand pointing along base x drives q6 into its upper limit (3.75 rad) below
# about 0.6 m above panda_link0 (a sliding-door handle at 0.54 m: missed by 40-250 mm); turned over, the wrist
# holds it level down to about 0.4 m. Both put the hand level along base x, TCP x up, ~0.45 m out, 0.5 m up.
Q_WRIST_OVER = (np.array([-0.35, -1.0, 0.4, -2.75, 2.7, 2.85, -1.6]),
                np.array([0.55, -1.1, -0.6, -2.8, -2.5, 2.75, 2.75]))
for _q in Q_WRIST_OVER:
    _q.setflags(write=False)


@dataclass(frozen=True)
class PlacementGrid:
    """Candidate base poses relative to the grasp point (front frame: n = out of the front, l = along it).

    Attributes:
        distances_m: base distance from the grasp point along the front normal [m].
        laterals_m: offsets along the front [m].
        yaws_rad: yaw offsets from facing the grasp point [rad].
        heights_m: heights of panda_link0 above the floor [m]; 0 = on the floor. The default lets the
            search raise the arm on its mobile base's column (0.25 or 0.5 m, as a Franka on a
            mobile platform or a table stands) to reach a microwave on a counter or a fridge
            handle a floor-mounted arm cannot; (0.0,) keeps it on the floor.
        high_heights_m: heights of panda_link0 [m] searched only where no base at ``heights_m`` stands clear
            with the whole path in reach (a high target: a wall cabinet's lift-up door), so that a path the
            usual heights reach keeps its low base; () searches none.
    """

    distances_m: tuple[float, ...] = (0.4, 0.5, 0.6, 0.7, 0.8)
    laterals_m: tuple[float, ...] = (-0.45, -0.3, -0.15, 0.0, 0.15, 0.3, 0.45)
    yaws_rad: tuple[float, ...] = (-0.4, 0.0, 0.4)
    heights_m: tuple[float, ...] = (0.0, 0.25, 0.5)
    high_heights_m: tuple[float, ...] = ()


# Heights of panda_link0 [m] for targets the column's usual range (up to 0.75 m) cannot reach: a Franka on a
# mobile base whose vertical lift has about 1 m of stroke. Measured against the 10 wall cabinets of the
# 100-case rollouts (handles 1.49-1.55 m up, lifted to 1.84-2.11 m, the wrist centre up to 2.31 m, the counter
# keeping the base >= 0.5 m back): at 90 % of the opening (the planner's second opening fraction) each has a
# base in reach at 1.25 m; the whole opening of three of them needs more (1.375 m), taller than such a lift.
HIGH_LIFT_HEIGHTS_M = (1.0, 1.25)

# Searched when PlacementGrid() has no base in reach: 0.3-0.9 m out, +-0.75 m along the front, yaw +-0.6 rad,
# the column up to 0.75 m, and up to HIGH_LIFT_HEIGHTS_M where nothing lower reaches. A fridge door swinging
# 80 deg needs the base well to the side of the hinge, clear of the door's sweep, and raised to its handle; a
# wall cabinet's lift-up door, the arm raised on its lift above the counter. Only a fallback: the default's
# nearer bases time better.
WIDE_GRID = PlacementGrid(distances_m=(0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9),
                          laterals_m=(-0.75, -0.6, -0.45, -0.3, -0.15, 0.0, 0.15, 0.3, 0.45, 0.6, 0.75),
                          yaws_rad=(-0.6, -0.3, 0.0, 0.3, 0.6), heights_m=(0.0, 0.25, 0.5, 0.75),
                          high_heights_m=HIGH_LIFT_HEIGHTS_M)


@dataclass(frozen=True)
class Placement:
    """The chosen base pose and its coarse-IK figures.

    Attributes:
        T_world_base: base pose in the world, 4x4 (z up; panda_link0 on the floor or raised on the column).
        q_seed: coarse IK solution at the first path pose [rad], shape (7,): the fine IK's seed.
        max_pos_err_m: worst coarse-IK position error over the sampled poses [m].
        max_rot_err_rad: worst orientation error [rad].
        limit_margin_rad: smallest distance of a sampled solution to a joint limit [rad].
        n_candidates: grid candidates; n_feasible: left after footprint and reach checks; n_scored: IK-scored.
        sample_index: the path poses the coarse IK solved, shape (S,).
        q_samples: its solutions there [rad], shape (S, 7): a posture reference for the fine IK.
    """

    T_world_base: np.ndarray
    q_seed: np.ndarray
    max_pos_err_m: float
    max_rot_err_rad: float
    limit_margin_rad: float
    n_candidates: int
    n_feasible: int
    n_scored: int
    sample_index: np.ndarray
    q_samples: np.ndarray
    scores: list = field(default_factory=list, repr=False)


def base_pose(xy: np.ndarray, yaw: float, height_m: float = 0.0) -> np.ndarray:
    """T_world_base at xy [m], ``height_m`` above the floor, with yaw [rad] about world z."""
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:2, 3] = xy
    T[2, 3] = height_m
    return T


def seed_for(T_base_tcp: np.ndarray) -> np.ndarray:
    """Q_HOME (hand horizontal, along base x) unless the approach points down: then Q_DOWN."""
    return np.array(Q_DOWN if T_base_tcp[2, 2] < -DOWN_APPROACH_COS else Q_HOME)


def floor_blockers(boxes: list[ObstacleBox], height_m: float) -> np.ndarray:
    """Which boxes (B,) bool a base ``height_m`` [m] above the floor must keep its footprint off: those whose
    bottom (world z) lies below the top of the base's body, height_m + BASE_BODY_TOP_M, plus BASE_CLEARANCE_M."""
    top = height_m + BASE_BODY_TOP_M + BASE_CLEARANCE_M
    return np.array([b.T_world_box[2, 3] - b.half_extents_m[2] < top for b in boxes], bool)


def swept_base(xy: np.ndarray, yaws_rad: np.ndarray, height_m: float, sweep) -> np.ndarray:
    """Which yaws (Y,) [rad] of a base at ``xy`` (2,) [m] with panda_link0 ``height_m`` above the floor have a
    point of a door's sweep (executor.sweep.DoorSweep) inside their body plus SWEEP_CLEARANCE_M: the lift column
    below panda_link0 (COLUMN_RADIUS_M), link0's foot (a box in the base frame), the column of link0/link1,
    and link1's joint-2 housing, a capsule out to the right of the direction from the base to the grasp point
    at that door position (the arm's azimuth). Returns (Y,) bool."""
    pts = np.asarray(sweep.points_world, dtype=float)
    rel_z = pts[:, 2] - height_m
    sel = rel_z < BASE_BODY_TOP_M
    if height_m < MIN_COLUMN_HEIGHT_M:
        sel &= rel_z >= 0.0
    xy = np.asarray(xy, dtype=float)
    d = pts[sel, :2] - xy  # (K, 2), base -> door point
    rel_z, grasp = rel_z[sel], np.asarray(sweep.grasp_world, dtype=float)[sel, :2]
    yaws = np.atleast_1d(np.asarray(yaws_rad, dtype=float))
    if not len(d):
        return np.zeros(len(yaws), bool)
    cl = SWEEP_CLEARANCE_M
    r = np.linalg.norm(d, axis=1)
    hit = np.zeros(len(yaws), bool)
    column = rel_z < 0.0
    stem = (rel_z >= FOOT_TOP_M) & (rel_z < BASE_BODY_TOP_M)
    hit |= np.any(column & (r < COLUMN_RADIUS_M + cl)) | np.any(stem & (r < STEM_RADIUS_M + cl))
    housing = rel_z >= HOUSING_BOTTOM_M
    if np.any(housing):
        reach = grasp[housing] - xy
        reach /= np.maximum(np.linalg.norm(reach, axis=1, keepdims=True), 1e-9)
        right = np.stack([reach[:, 1], -reach[:, 0]], axis=1)  # reach x z: the housing's side
        u = np.clip(np.einsum("kj,kj->k", d[housing], right), 0.0, HOUSING_REACH_M - STEM_RADIUS_M)
        gap = np.linalg.norm(d[housing] - u[:, None] * right, axis=1)
        hit |= bool(np.any(gap < STEM_RADIUS_M + cl))
    foot = (rel_z >= 0.0) & (rel_z < FOOT_TOP_M)
    if np.any(foot):
        c, s_ = np.cos(yaws)[:, None], np.sin(yaws)[:, None]
        bx = c * d[foot, 0] + s_ * d[foot, 1]  # (Y, F) in the base frame
        by = -s_ * d[foot, 0] + c * d[foot, 1]
        inside = ((bx > FOOT_X_RANGE_M[0] - cl) & (bx < FOOT_X_RANGE_M[1] + cl)
                  & (np.abs(by) < FOOT_HALF_WIDTH_M + cl))
        hit |= np.any(inside, axis=1)
    return hit


def coarse_ik(pin_model: PandaPinocchio, T_base_tcp: np.ndarray, q0: np.ndarray, *,
              first_iterations: int = COARSE_FIRST_ITERATIONS, iterations: int = COARSE_ITERATIONS,
              stop_beyond: tuple[float, float] | None = None):
    """Damped-least-squares IK along poses (M, 4, 4) in the base frame, warm-started pose to pose.

    Joints stay LIMIT_EPS_RAD inside the Franka limits (clipped); within LIMIT_BAND_RAD of a
    limit a null-space push moves them away. ``stop_beyond`` (pos [m], rot [rad]): stop at the first pose
    still beyond these after its iterations; every later pose gets its configuration and errors (the path is
    missed whatever follows). Returns (q (M, 7), pos_err_m (M,), rot_err_rad (M,)).
    """
    import pinocchio as pin

    model, data, fid = pin_model.model, pin_model.data, pin_model.tcp_frame_id
    local = pin.ReferenceFrame.LOCAL
    lo = FRANKA_LIMITS.q_min + LIMIT_EPS_RAD
    hi = FRANKA_LIMITS.q_max - LIMIT_EPS_RAD
    band_lo, band_hi = lo + LIMIT_BAND_RAD, hi - LIMIT_BAND_RAD
    q = pin_model.full_q(np.clip(q0, lo, hi))
    M = len(T_base_tcp)
    qs = np.empty((M, 7))
    pe = np.empty(M)
    re = np.empty(M)
    lam2 = COARSE_DAMPING ** 2
    diag = np.arange(6)
    p_tol2 = (COARSE_CONVERGED * POS_TOL_M) ** 2
    r_tol2 = (COARSE_CONVERGED * ROT_TOL_RAD) ** 2
    for k in range(M):
        target = pin.SE3(T_base_tcp[k][:3, :3], T_base_tcp[k][:3, 3])
        n_it = first_iterations if k == 0 else iterations
        for it in range(n_it + 1):
            pin.framesForwardKinematics(model, data, q)
            err = pin.log6(data.oMf[fid].actInv(target)).vector  # in the TCP frame
            if it == n_it or (err[:3] @ err[:3] < p_tol2 and err[3:] @ err[3:] < r_tol2):
                break
            J = pin.computeFrameJacobian(model, data, q, fid, local)[:, :7]
            A = J @ J.T
            A[diag, diag] += lam2
            dq = J.T @ np.linalg.solve(A, err)
            qa = q[:7]
            if np.any(qa < band_lo) or np.any(qa > band_hi):
                push = COARSE_LIMIT_GAIN * (np.maximum(0.0, band_lo - qa) - np.maximum(0.0, qa - band_hi))
                dq += push - J.T @ np.linalg.solve(A, J @ push)  # its null-space part
            step = np.abs(dq).max()
            if step > COARSE_STEP_MAX_RAD:
                dq *= COARSE_STEP_MAX_RAD / step
            q[:7] = np.minimum(np.maximum(qa + dq, lo), hi)
        pe[k] = np.sqrt(err[:3] @ err[:3])  # log6's translation part: the position error up to O(angle)
        re[k] = np.sqrt(err[3:] @ err[3:])
        qs[k] = q[:7]
        if stop_beyond is not None and (pe[k] > stop_beyond[0] or re[k] > stop_beyond[1]):
            qs[k + 1:], pe[k + 1:], re[k + 1:] = qs[k], pe[k], re[k]
            break
    return qs, pe, re


def coarse_ik_seeded(pin_model: PandaPinocchio, T_base_tcp: np.ndarray, seeds: tuple[np.ndarray, ...],
                     pos_tol_m: float = POS_TOL_M, rot_tol_rad: float = ROT_TOL_RAD):
    """coarse_ik along poses (M, 4, 4) in the base frame from each seed (7,) [rad] in turn while the path is
    missed (a pose beyond COARSE_TOL_FACTOR x the tolerances [m], [rad]).

    Returns (reached, q (M, 7), pos_err_m (M,), rot_err_rad (M,)): the first reach, else the try with the
    smallest worst-pose error (position over pos_tol_m plus rotation over rot_tol_rad); a try stops at the
    first pose it misses (coarse_ik's stop_beyond), so its worst-pose error is that pose's.
    """
    best = None
    stop = (COARSE_TOL_FACTOR * pos_tol_m, COARSE_TOL_FACTOR * rot_tol_rad)
    for q0 in seeds:
        q, pe, re = coarse_ik(pin_model, T_base_tcp, q0, stop_beyond=stop)
        if np.all(pe <= stop[0]) and np.all(re <= stop[1]):
            return True, q, pe, re
        err = pe.max() / pos_tol_m + re.max() / rot_tol_rad
        if best is None or err < best[0]:
            best = (err, q, pe, re)
    return False, best[1], best[2], best[3]


def limit_margin(q: np.ndarray) -> float:
    """Smallest distance [rad] of configurations (M, 7) to a Franka position limit."""
    q = np.atleast_2d(q)
    return float(np.min(np.minimum(q - FRANKA_LIMITS.q_min, FRANKA_LIMITS.q_max - q)))


def front_frame(T_world_tcp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(n, l): the horizontal unit direction out of the front (against the first pose's approach)
    and the direction along the front (z x n)."""
    a = T_world_tcp[0][:3, 2]
    n = -np.array([a[0], a[1], 0.0])
    if np.linalg.norm(n) < 1e-3:  # a vertical approach: face the path's horizontal spread, else world x
        d = T_world_tcp[-1][:3, 3] - T_world_tcp[0][:3, 3]
        n = np.array([d[0], d[1], 0.0]) if np.hypot(d[0], d[1]) > 1e-3 else np.array([1.0, 0.0, 0.0])
    n /= np.linalg.norm(n)
    return n, np.cross([0.0, 0.0, 1.0], n)


def ranked_bases(T_world_tcp: np.ndarray, boxes: list[ObstacleBox], pin_model: PandaPinocchio, *,
                 grid: PlacementGrid = PlacementGrid(), front: np.ndarray | None = None,
                 pos_tol_m: float = POS_TOL_M, rot_tol_rad: float = ROT_TOL_RAD, top_k: int = TOP_K,
                 door_sweep=None, base_clear=None, arm_clear=None) -> list[Placement]:
    """The base poses that reach every pose of a TCP path (M, 4, 4) in the world frame, best first
    (largest joint-limit margin of the coarse IK); at least one.

    Args:
        T_world_tcp: the whole path (pre-grasp, pull, retreat) as TCP poses.
        boxes: obstacle boxes in the world (the base stands clear of those that reach down to its body).
        pin_model: Pinocchio Panda (base frame).
        grid: the candidate grid.
        front: horizontal direction out of the target's front; from the first pose's approach if None.
        door_sweep: the space a door sweeps as the pull opens it (executor.sweep.DoorSweep), which the base's
            body must stand clear of (swept_base); None: no door swings.
        base_clear: None, or (xy (C, 2) [m, world], height_m) -> (C,) bool: whether the base body stands clear
            there of what the boxes do not hold (the scanned scene: executor.scene_collision).
        arm_clear: None, or (T_world_base (4, 4), q (K, 7) [rad]) -> bool: whether the arm's coarse solutions at
            that base stay clear of the scanned scene; a base whose do not counts as not reached.

    Raises:
        Unreachable: no candidate stands clear with every path point in reach, or none passes the coarse IK;
            carries the best worst-pose error.
    """
    T_world_tcp = np.asarray(T_world_tcp, dtype=float)
    n, lateral = front_frame(T_world_tcp) if front is None else (front, np.cross([0.0, 0.0, 1.0], front))
    g = T_world_tcp[0][:3, 3]
    pts = T_world_tcp[:, :3, 3]
    wrist = pts - WRIST_BEHIND_TCP_M * T_world_tcp[:, :3, 2]
    D, L = np.meshgrid(np.asarray(grid.distances_m, float), np.asarray(grid.laterals_m, float), indexing="ij")
    D, L = D.ravel(), L.ravel()
    xys = g[:2] + D[:, None] * n[:2] + L[:, None] * lateral[:2]  # (C, 2)
    total = 0  # grid poses searched
    gaps = np.array([b.footprint_distance(xys) for b in boxes]).reshape(len(boxes), len(xys))  # (B, C) [m]
    u = pts[None, :, :2] - xys[:, None, :]
    u /= np.maximum(np.linalg.norm(u, axis=2, keepdims=True), 1e-9)
    a = T_world_tcp[:, :2, 2]
    a = a / np.maximum(np.linalg.norm(a, axis=1, keepdims=True), 1e-9)
    facing = np.min(np.einsum("cmi,mi->cm", u, a), axis=1)  # cos(horizontal approach, base->TCP), worst pose
    cands = []
    n_clear, nearest_m = 0, np.inf  # clear bases; the smallest farthest-wrist-point distance among them [m]
    n_swept = 0  # clear and in reach, but struck by the door (swept_base)
    for k, h in enumerate(grid.heights_m + grid.high_heights_m):
        if k == len(grid.heights_m) and cands:
            break  # the usual heights reach the path: no higher lift
        total += len(xys) * len(grid.yaws_rad)
        # A raised body level with a box (the counter below a wall cabinet; the cabinet itself, from about
        # 1 m up) keeps the column's footprint off the box's: floor_blockers.
        clear = np.all(gaps[floor_blockers(boxes, h)] >= BASE_RADIUS_M + BASE_CLEARANCE_M, axis=0)  # (C,)
        if base_clear is not None:
            clear &= np.asarray(base_clear(xys, h), bool)
        shoulder = np.concatenate([xys, np.full((len(xys), 1), h + SHOULDER_BASE[2])], axis=1)
        reach = np.linalg.norm(wrist[None, :, :] - shoulder[:, None, :], axis=2)  # (C, M)
        n_clear += int(clear.sum())
        nearest_m = min(nearest_m, float(reach.max(axis=1)[clear].min(initial=np.inf)))
        in_reach = (reach.max(axis=1) <= REACH_MAX_M) & (reach.min(axis=1) >= REACH_MIN_M)
        base_cost = (np.max(np.abs(reach - REACH_PREFERRED_M), axis=1) + 0.05 * np.abs(L)
                     + FACING_WEIGHT * np.maximum(0.0, FACING_AWAY_COS - facing) + HEIGHT_COST_PER_M * h)
        for c in np.flatnonzero(clear & in_reach):
            yaw0 = np.arctan2(g[1] - xys[c, 1], g[0] - xys[c, 0])
            yaws = yaw0 + np.asarray(grid.yaws_rad, dtype=float)
            swept = (swept_base(xys[c], yaws, h, door_sweep) if door_sweep is not None and len(door_sweep)
                     else np.zeros(len(yaws), bool))
            n_swept += int(swept.sum())
            for dyaw, yaw, hit in zip(grid.yaws_rad, yaws, swept):
                if not hit:
                    cands.append((float(base_cost[c] + 0.1 * abs(dyaw)), xys[c], float(yaw), float(h)))
    cands.sort(key=lambda c: c[0])
    idx = np.unique(np.linspace(0, len(T_world_tcp) - 1, COARSE_POSES).round().astype(int))
    best_fail = (np.inf, np.inf)
    n_struck = 0  # reached by the coarse IK, but the arm there is in the scanned scene (arm_clear)
    # Seed_for's seed first; the wrist-over seeds only where it reaches the path from none of the top_k bases.
    for wrist_over in (False, True):
        scored = []
        for cost, xy, yaw, h in cands[:top_k]:
            T_wb = base_pose(xy, yaw, h)
            T_bw = np.linalg.inv(T_wb)
            T_b = T_bw @ T_world_tcp[idx]
            ok, q, pe, re = coarse_ik_seeded(pin_model, T_b, Q_WRIST_OVER if wrist_over else (seed_for(T_b[0]),),
                                             pos_tol_m, rot_tol_rad)
            if ok and arm_clear is not None and not arm_clear(T_wb, q):
                ok = False
                n_struck += 1
            margin = limit_margin(q)
            scored.append((ok, margin, T_wb, q, float(pe.max()), float(re.max())))
            if ok and (margin >= GOOD_MARGIN_RAD or sum(x[0] for x in scored) >= ENOUGH_SUCCESSES):
                break
            if not ok and (pe.max() / pos_tol_m + re.max() / rot_tol_rad
                           < best_fail[0] / pos_tol_m + best_fail[1] / rot_tol_rad):
                best_fail = (float(pe.max()), float(re.max()))
        good = [s for s in scored if s[0]]
        if good:
            break
    if not good:
        if not n_clear:
            why = ("no candidate base stands clear of the objects" + ("" if base_clear is None else
                                                                         " and the scanned scene"))
        elif not cands and n_swept:
            why = f"every candidate base clear of the objects and in reach ({n_swept}) is in the door's sweep"
        elif not cands:
            why = (f"no candidate base clear of the objects has every wrist point in reach (the farthest "
                   f"{nearest_m:.2f} m from the shoulder at best; reach {REACH_MIN_M}-{REACH_MAX_M} m)")
        else:
            why = (f"coarse IK reached no path from {len(scored)} candidate bases (best worst-pose error "
                   f"{best_fail[0] * 1e3:.0f} mm / {np.rad2deg(best_fail[1]):.1f} deg)"
                   + (f"; {n_struck} reached it with the arm in the scanned scene" if n_struck else ""))
        raise Unreachable(
            f"target unreachable: {why}; {total} grid poses, {len(cands)} clear and in reach",
            best_pos_err_m=best_fail[0], best_rot_err_rad=best_fail[1], n_candidates=len(scored))
    summary = [(s[0], s[1], s[4], s[5]) for s in scored]
    return [Placement(T_wb, q[0], pe, re, margin, total, len(cands), len(scored), idx, q, scores=summary)
            for ok, margin, T_wb, q, pe, re in sorted(good, key=lambda s: -s[1])]


def posture_reference(placement: Placement, n_poses: int) -> np.ndarray:
    """The coarse solutions linearly interpolated over the path's pose index: (n_poses, 7) [rad]."""
    k = np.arange(n_poses)
    return np.stack([np.interp(k, placement.sample_index, placement.q_samples[:, j]) for j in range(7)], axis=1)
