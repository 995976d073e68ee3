"""Articulation estimation from a demonstrated trajectory: fit both joint models, pick one by BIC (paper IV-B)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from artisg.articulation.circle import plane_basis
from artisg.articulation.model_selection import (
    MODEL_PARAMETERS,
    MODEL_PARAMETERS_6DOF,
    TravelTurn,
    bic,
    is_long_radius,
    positions_refute_rigid,
    rigid_motion_fits,
    travel_turn,
    turns_with_travel,
)
from artisg.articulation.prismatic_fit import PrismaticFit, fit_prismatic
from artisg.articulation.revolute_fit import DegenerateFitError, RevoluteFit, fit_revolute
from artisg.articulation.rigid_revolute_fit import CHI3_MEDIAN, RigidRevoluteFit, fit_rigid_revolute
from artisg.articulation.robust import LOSSES, inlier_threshold
from artisg.articulation.rotation_axis import MIN_ROTATION_SIGMA, relative_rotvecs
from artisg.errors import InputError
from artisg.memory.articulation import QUAT_NORM_TOL, Articulation, Trajectory

# A track whose robust extent is below this does not move [m].
MIN_TRACK_EXTENT = 1e-6
# Largest coordinate magnitude of a track [m]: a kilometre is beyond any room-scale demonstration, and its
# squares stay far from float overflow in the fits (1e160 overflowed thin_track).
MAX_COORDINATE = 1e3
# Percentiles bounding the robust extent of a track along its principal direction.
EXTENT_PERCENTILES = (2.0, 98.0)
# Poses in the running median through which the opening is measured.
RANGE_WINDOW = 5
# How the model was chosen (ArticulationEstimate.selection). "orientation": the long-radius
# guard fired, or the BIC took the line, but the orientations turn with the travel
# (model_selection.turns_with_travel);
# "positions": the BIC chose the rigid revolute motion, but it does not explain the
# positions (model_selection.positions_refute_rigid); "given": the caller named the type
# (estimate_articulation's joint_type).
SELECTIONS = ("bic", "long_radius", "revolute_degenerate", "orientation", "positions", "given")
JOINT_TYPES = ("prismatic", "revolute")


@dataclass(frozen=True)
class EstimatorOptions:
    """Settings of estimate_articulation; the defaults are the ones the tests and docs/articulation.md use.

    Attributes:
        min_sigma: floor of every residual scale [m]; residuals below it are noise.
        inlier_sigmas: a pose is an inlier within inlier_sigmas x sigma of the model.
        thin_fraction: a pose is fitted only if it lies at least thin_fraction x the track's
            extent from the last fitted pose, so a gripper standing still does not outweigh
            the motion (and the fit sees ~1/thin_fraction points).
        max_radius_ratio: an arc whose radius exceeds this many chords is a straight slide.
        min_swept_angle: an arc sweeping less than this [rad] is a straight slide.
        loss: robust loss of the revolute refinement, one of LOSSES.
        use_quaternions: let 6-DoF orientations aid the revolute fit.
        seed: seeds the candidate draws, so the same input gives the same estimate.
    """

    min_sigma: float = 1e-4
    inlier_sigmas: float = 3.0
    thin_fraction: float = 0.005
    max_radius_ratio: float = 5.0
    min_swept_angle: float = float(np.radians(10.0))
    loss: str = "soft_l1"
    use_quaternions: bool = True
    seed: int = 0

    def __post_init__(self):
        for name in ("min_sigma", "inlier_sigmas", "max_radius_ratio"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise InputError(f"estimator option {name} must be finite and > 0, got {v}")
        if not (0 <= self.thin_fraction < 0.5):
            raise InputError(f"estimator option thin_fraction must lie in [0, 0.5), got {self.thin_fraction}")
        if not (0 <= self.min_swept_angle < np.pi):
            raise InputError(f"estimator option min_swept_angle must lie in [0, pi) rad, got {self.min_swept_angle}")
        if self.loss not in LOSSES:
            raise InputError(f"estimator option loss {self.loss!r} is not one of {', '.join(LOSSES)}")


@dataclass(frozen=True)
class ArticulationEstimate:
    """The estimated joint of one demonstration, with the evidence for it.

    Attributes:
        type: "prismatic" or "revolute".
        axis_point: p_c [m], shape (3,): the inliers' centroid (prismatic) or the circle
            centre, on the axis in the plane of the motion (revolute).
        axis_direction: p_d, unit, shape (3,): points from the first pose towards the most
            opened one (prismatic), or the axis about which the motion from the first pose to
            the most opened one is a positive rotation (revolute). For a demonstration that
            opens monotonically the most opened pose is the last.
        range: largest opening from the first (inlier) pose, [m] (prismatic) or [rad] (revolute).
        residual: RMS distance of the inlier positions to the chosen model [m].
        bic: {"prismatic": ..., "revolute": ...}, lower is better (inf where a model could
            not be fitted).
        inlier_fraction: share of the N poses within the inlier threshold of the chosen model.
        n_poses: N, the poses given.
        radius: circle radius of the revolute fit [m] (inf if it failed), whichever is chosen.
        swept_angle: angle the revolute fit's inliers span [rad] (0 if it failed).
        selection: why the type was chosen, one of SELECTIONS.
        slip_detected: the positions-only revolute fit found the tip sliding along the axis
            and took its axis from the velocity (see revolute_fit.fit_revolute).
        used_quaternions: the orientations took part (6-DoF models).
        inliers: shape (N,) bool, the inlier poses of the chosen model.
    """

    type: str
    axis_point: np.ndarray
    axis_direction: np.ndarray
    range: float
    residual: float
    bic: dict
    inlier_fraction: float
    n_poses: int
    radius: float
    swept_angle: float
    selection: str
    slip_detected: bool
    used_quaternions: bool
    inliers: np.ndarray = field(repr=False)

    def to_articulation(self) -> Articulation:
        """The graph-memory Articulation of this estimate."""
        return Articulation(self.type, self.axis_point, self.axis_direction, range=self.range, residual=self.residual)


@dataclass(frozen=True)
class _Model:
    """One fitted model evaluated on the track: what an estimate reports, and its BIC inputs."""

    type: str
    point: np.ndarray
    direction: np.ndarray
    range: float
    swept: float
    radius: float
    dist: np.ndarray  # (N,) position residual norms of all poses [m]
    threshold: float  # inlier threshold on dist [m]
    fit_dist: np.ndarray  # (n,) the same for the thinned poses
    rot_dist: np.ndarray | None  # (n,) rotation residual norms of the thinned poses [rad]
    rot_threshold: float
    n_parameters: int

    @property
    def inliers(self) -> np.ndarray:
        inl = self.dist < self.threshold
        return inl if inl.any() else self.dist <= self.dist.min()


def estimate_from_trajectory(trajectory: Trajectory, *, options: EstimatorOptions | None = None,
                             joint_type: str | None = None) -> ArticulationEstimate:
    """estimate_articulation on a Trajectory's positions and orientations."""
    return estimate_articulation(trajectory.positions, trajectory.poses[:, 3:7], options=options,
                                 joint_type=joint_type)


def estimate_articulation(
    positions: np.ndarray, quaternions: np.ndarray | None = None, *, options: EstimatorOptions | None = None,
    joint_type: str | None = None,
) -> ArticulationEstimate:
    """Estimate a prismatic or revolute joint from a tip track.

    Args:
        positions: tip positions in the world frame, shape (N, 3) [m], N >= 3, time order.
        quaternions: tip orientations, shape (N, 4) xyzw (artisg.transforms order), or None.
        options: EstimatorOptions (defaults if None).
        joint_type: None to choose the type (below); "prismatic" or "revolute" to fit that model
            only, the type being known from elsewhere (selection "given"): e.g. the axis refitted to
            a track's measured poses alone once the type is chosen on the track with its gaps
            bridged (artisg.tracking.tracker).

    Both models are fitted robustly to the thinned track (EstimatorOptions.thin_fraction):
    from positions alone a line and a circle; with orientations a line with a constant
    orientation and a rigid revolute motion (the tip turning with its orientation). The
    lower BIC wins, except that an arc of very long radius or small swept angle is taken as
    prismatic, unless the orientations turn with the travel, clearly above their scatter, and
    predict the positions about as well as the line does (a short arc seen of a revolute
    joint: model_selection.turns_with_travel), which also overrules a BIC that took the line
    (its rotation term is truncated); and that a rigid revolute motion that
    predicts the positions far worse than the line is not taken, whatever the BIC
    (model_selection.positions_refute_rigid). Method, parameters and measured figures:
    docs/articulation.md.

    Raises:
        InputError: wrong shapes, non-finite values, positions beyond MAX_COORDINATE,
            non-unit quaternions, fewer than 3 poses, a track that does not move, or an unknown
            joint_type.
        DegenerateFitError: joint_type "revolute" and no circle can be fitted.
    """
    if joint_type is not None and joint_type not in JOINT_TYPES:
        raise InputError(f"unknown joint type {joint_type!r}; choose one of {', '.join(JOINT_TYPES)}")
    opts = options or EstimatorOptions()
    P, Q = _validated(positions, quaternions)
    if not opts.use_quaternions:
        Q = None
    keep = thin_track(P, opts.thin_fraction)
    rng = np.random.default_rng(opts.seed)

    pris_fit = fit_prismatic(P[keep], rng, min_sigma=opts.min_sigma, inlier_sigmas=opts.inlier_sigmas)
    revolute, rigid, slip = None, None, False
    if Q is not None:
        try:
            rigid = fit_rigid_revolute(P[keep], Q[keep], min_sigma=opts.min_sigma, inlier_sigmas=opts.inlier_sigmas)
            revolute = _rigid_model(rigid, P, Q, keep, opts)
        except DegenerateFitError:
            rigid, Q = None, None  # the orientations do not turn: judge by the positions alone
    if revolute is None:
        try:
            rev_fit = fit_revolute(P[keep], rng, min_sigma=opts.min_sigma, inlier_sigmas=opts.inlier_sigmas,
                                   loss=opts.loss)
            revolute, slip = _circle_model(rev_fit, P, keep, opts), rev_fit.slip
        except DegenerateFitError:
            if joint_type == "revolute":
                raise
            revolute = None
    prismatic = _prismatic_model(pris_fit, P, Q, keep, opts)

    scores = _bic_scores(prismatic, revolute, opts.min_sigma)
    if joint_type is not None:
        radius, swept = (float("inf"), 0.0) if revolute is None else (revolute.radius, revolute.swept)
        return _finish(revolute if joint_type == "revolute" else prismatic, scores, "given", radius, swept, slip,
                       Q is not None)
    if revolute is None:
        return _finish(prismatic, scores, "revolute_degenerate", float("inf"), 0.0, slip, Q is not None)
    chord = float(np.ptp((P[prismatic.inliers] - prismatic.point) @ prismatic.direction))
    if is_long_radius(revolute.radius, chord, revolute.swept,
                      max_radius_ratio=opts.max_radius_ratio, min_swept_angle=opts.min_swept_angle):
        # The BIC cannot overrule the guard for a short arc: its rotation term is truncated
        # at a few rotation sigmas, so a clear turn of a few degrees barely counts there.
        if _orientation_turns(rigid, pris_fit, P, Q, keep, revolute.radius):
            return _finish(revolute, scores, "orientation", revolute.radius, revolute.swept, slip, True)
        return _finish(prismatic, scores, "long_radius", revolute.radius, revolute.swept, slip, Q is not None)
    chosen = revolute if scores["revolute"] < scores["prismatic"] else prismatic
    if chosen is prismatic and _orientation_turns(rigid, pris_fit, P, Q, keep, revolute.radius):
        # The same orientation evidence as above, where the BIC (its rotation term truncated) took the line.
        return _finish(revolute, scores, "orientation", revolute.radius, revolute.swept, slip, True)
    if chosen is revolute and rigid is not None and positions_refute_rigid(rigid.sigma, pris_fit.sigma):
        return _finish(prismatic, scores, "positions", revolute.radius, revolute.swept, slip, True)
    return _finish(chosen, scores, "bic", revolute.radius, revolute.swept, slip, Q is not None)


def _orientation_turns(rigid: RigidRevoluteFit | None, line: PrismaticFit, P: np.ndarray, Q: np.ndarray | None,
                       keep: np.ndarray, radius: float) -> bool:
    """model_selection.turns_with_travel for the poses P (N, 3) [m], Q (N, 4) xyzw thinned by `keep`: the cheap
    test of the positions first (a drawer fails it), the TravelTurn's Theil-Sen slope only then."""
    if rigid is None or not rigid_motion_fits(radius, rigid.sigma, line.sigma):
        return False
    return turns_with_travel(_travel_turn(rigid, line, P[keep], Q[keep]), radius, rigid.sigma, line.sigma)


def _travel_turn(rigid: RigidRevoluteFit, line: PrismaticFit, P: np.ndarray, Q: np.ndarray) -> TravelTurn:
    """TravelTurn of poses P (M, 3) [m], Q (M, 4) xyzw: the rigid fit's angles against the travel along the line."""
    travel = (P - line.point) @ line.direction
    lo, hi = np.percentile(travel, EXTENT_PERCENTILES)
    return travel_turn(rigid.angles(Q), travel, float(hi - lo))


def thin_track(positions: np.ndarray, thin_fraction: float) -> np.ndarray:
    """Indices (M,) of the poses kept for fitting: each at least thin_fraction x extent [m] from the previous kept one.

    positions (N, 3) [m]. Time order is kept; the first pose always is.

    Raises:
        InputError: the track's robust extent is below MIN_TRACK_EXTENT, or fewer than 3 poses remain.
    """
    extent = track_extent(positions)
    if extent < MIN_TRACK_EXTENT:
        raise InputError(f"the track does not move: its extent is {extent:.3g} m (< {MIN_TRACK_EXTENT} m)")
    spacing2 = (thin_fraction * extent) ** 2
    keep = [0]
    lx, ly, lz = positions[0]
    for i, (x, y, z) in enumerate(positions.tolist()[1:], start=1):
        if (x - lx) ** 2 + (y - ly) ** 2 + (z - lz) ** 2 >= spacing2:
            keep.append(i)
            lx, ly, lz = x, y, z
    if len(keep) < 3:
        raise InputError(
            f"only {len(keep)} distinct poses after merging those closer than {np.sqrt(spacing2):.3g} m; need 3"
        )
    return np.asarray(keep)


def track_extent(positions: np.ndarray) -> float:
    """Robust length of a track (N, 3) along its principal direction [m] (2nd to 98th percentile)."""
    c = positions.mean(axis=0)
    _, _, vt = np.linalg.svd(positions - c, full_matrices=False)
    along = np.sort((positions - c) @ vt[0])
    lo, hi = (int(round(q / 100.0 * (len(along) - 1))) for q in EXTENT_PERCENTILES)
    return float(along[hi] - along[lo])


def _validated(positions, quaternions) -> tuple[np.ndarray, np.ndarray | None]:
    P = np.asarray(positions, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3:
        raise InputError(f"positions must have shape (N, 3), got {P.shape}")
    if len(P) < 3:
        raise InputError(f"a track needs at least 3 poses, got {len(P)}")
    if not np.all(np.isfinite(P)):
        raise InputError(f"positions contain NaN or inf (row {int(np.argmax(~np.isfinite(P).all(axis=1)))})")
    if np.abs(P).max() > MAX_COORDINATE:
        row = int(np.argmax(np.abs(P).max(axis=1)))
        raise InputError(f"positions beyond +-{MAX_COORDINATE:g} m (row {row}: {np.abs(P[row]).max():.3g} m); "
                         "a track is in metres, room scale")
    if quaternions is None:
        return P, None
    Q = np.asarray(quaternions, dtype=float)
    if Q.shape != (len(P), 4):
        raise InputError(f"quaternions must have shape ({len(P)}, 4) xyzw, got {Q.shape}")
    if not np.all(np.isfinite(Q)):
        raise InputError("quaternions contain NaN or inf")
    qn = np.linalg.norm(Q, axis=1)
    if np.any(np.abs(qn - 1.0) > QUAT_NORM_TOL):
        worst = int(np.argmax(np.abs(qn - 1.0)))
        raise InputError(f"quaternion {worst} is not unit (norm {qn[worst]:.6f}, tolerance {QUAT_NORM_TOL})")
    return P, Q / qn[:, None]


def _prismatic_model(fit: PrismaticFit, P: np.ndarray, Q: np.ndarray | None, keep: np.ndarray,
                     opts: EstimatorOptions) -> _Model:
    dist = fit.distances(P)
    threshold = inlier_threshold(fit.sigma, opts.inlier_sigmas)
    inl = dist < threshold
    inl = inl if inl.any() else dist <= dist.min()
    along = _running_median((P[inl] - fit.point) @ fit.direction)
    along = along - along[0]
    far = along[int(np.argmax(np.abs(along)))]
    rot_dist, rot_threshold, k = None, 0.0, MODEL_PARAMETERS["prismatic"]
    if Q is not None:
        # A prismatic joint keeps the tip's orientation: residual = rotation from the mean.
        from scipy.spatial.transform import Rotation

        mean = Rotation.from_quat(Q[keep]).mean().as_quat()
        rot_dist = np.linalg.norm(relative_rotvecs(Q[keep], mean), axis=1)
        rot_threshold = opts.inlier_sigmas * max(float(np.median(rot_dist)) / CHI3_MEDIAN, MIN_ROTATION_SIGMA)
        k = MODEL_PARAMETERS_6DOF["prismatic"]
    return _Model("prismatic", P[inl].mean(axis=0), fit.direction if far >= 0 else -fit.direction, float(abs(far)),
                  0.0, float("inf"), dist, threshold, dist[keep], rot_dist, rot_threshold, k)


def _circle_model(fit: RevoluteFit, P: np.ndarray, keep: np.ndarray, opts: EstimatorOptions) -> _Model:
    c = fit.circle
    dist = fit.distances(P)
    threshold = inlier_threshold(fit.sigma, opts.inlier_sigmas)
    inl = dist < threshold
    inl = inl if inl.any() else dist <= dist.min()
    e1, e2 = plane_basis(c.normal)
    d = P[inl] - c.centre
    phi = _running_median(np.unwrap(np.arctan2(d @ e2, d @ e1)))
    return _revolute_model(c, phi - phi[0], dist, threshold, keep, None, 0.0, MODEL_PARAMETERS["revolute"])


def _rigid_model(fit: RigidRevoluteFit, P: np.ndarray, Q: np.ndarray, keep: np.ndarray,
                 opts: EstimatorOptions) -> _Model:
    dist = fit.position_residuals(P, Q)
    threshold = inlier_threshold(fit.sigma, opts.inlier_sigmas)
    inl = dist < threshold
    inl = inl if inl.any() else dist <= dist.min()
    theta = _running_median(np.unwrap(fit.angles(Q[inl])))
    rot_dist = fit.rotation_residuals(Q[keep])
    rot_threshold = inlier_threshold(max(fit.rotation_sigma, MIN_ROTATION_SIGMA), opts.inlier_sigmas)
    return _revolute_model(fit.circle, theta - theta[0], dist, threshold, keep, rot_dist, rot_threshold,
                           MODEL_PARAMETERS_6DOF["revolute"])


def _revolute_model(circle, angles, dist, threshold, keep, rot_dist, rot_threshold, k) -> _Model:
    """Sign the axis so the most opened pose (angles (M,) [rad] from the first inlier) is a positive rotation."""
    far = angles[int(np.argmax(np.abs(angles)))]
    direction = circle.normal if far >= 0 else -circle.normal
    return _Model("revolute", circle.centre, direction, float(abs(far)), float(np.ptp(angles)), circle.radius,
                  dist, threshold, dist[keep], rot_dist, rot_threshold, k)


def _running_median(x: np.ndarray) -> np.ndarray:
    """x (M,) in time order through a running median of RANGE_WINDOW: an outlier along the
    motion (on the line or circle, so an inlier) cannot stretch the range."""
    h = RANGE_WINDOW // 2
    if len(x) < RANGE_WINDOW:
        return x
    idx = np.clip(np.arange(len(x))[:, None] + np.arange(-h, h + 1)[None, :], 0, len(x) - 1)
    return np.median(x[idx], axis=1)


def _bic_scores(prismatic: _Model, revolute: _Model | None, min_sigma: float) -> dict:
    """BIC of both models over the thinned poses, residuals truncated at the tighter inlier threshold.

    A model that could not be fitted scores inf.
    """
    models = [prismatic] if revolute is None else [prismatic, revolute]
    truncation = min(m.threshold for m in models)
    with_rot = all(m.rot_dist is not None for m in models)
    scores = {"prismatic": float("inf"), "revolute": float("inf")}
    for m in models:
        score = bic(m.fit_dist, truncation, m.n_parameters, min_sigma)
        if with_rot:
            score += bic(m.rot_dist, min(x.rot_threshold for x in models), 0, MIN_ROTATION_SIGMA)
        scores[m.type] = float(score)
    return scores


def _finish(chosen: _Model, scores: dict, selection: str, radius: float, swept: float, slip: bool,
            used_quaternions: bool) -> ArticulationEstimate:
    inl = chosen.inliers
    return ArticulationEstimate(
        type=chosen.type,
        axis_point=np.asarray(chosen.point, dtype=float),
        axis_direction=np.asarray(chosen.direction, dtype=float),
        range=chosen.range,
        residual=float(np.sqrt(np.mean(chosen.dist[inl] ** 2))),
        bic=dict(scores),
        inlier_fraction=float(inl.mean()),
        n_poses=len(inl),
        radius=float(radius),
        swept_angle=float(swept),
        selection=selection,
        slip_detected=bool(slip and chosen.type == "revolute" and not used_quaternions),
        used_quaternions=used_quaternions,
        inliers=inl,
    )
