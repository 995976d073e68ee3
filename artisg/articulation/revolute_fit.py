"""The revolute model from positions: a robust 3D circle fit (least-median starts, robust refinement), slip-checked."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from artisg.articulation.circle import Circle, circle_distances, circumcircles, kasa_circle, plane_basis
from artisg.articulation.robust import loss_weights, rayleigh_sigma, robust_least_squares, spikes, spread_indices
from artisg.articulation.velocity_axis import velocity_axis
from artisg.errors import ArtisgError

# Parameters of a circle in 3D: 3 for the centre, 2 for the axis direction, 1 for the radius.
REVOLUTE_PARAMETERS = 6
# Candidate circles drawn from point triples for the least-median start.
N_CIRCLE_CANDIDATES = 24
# Chi-square (2 dof) above which the circle's axis and the slip-robust velocity axis
# disagree beyond chance (p = 0.001): the tip slid along the axis.
SLIP_CHI2 = 13.8
# The refit about the velocity axis is kept only if its median radial offset is at most
# this multiple of the circle fit's.
SLIP_RADIAL_RATIO = 1.2
# Two starts are refined separately if their centres lie further apart than this share of the radius.
START_SEPARATION = 0.05
# Poses in the running median that finds isolated outliers before the velocity axis.
SPIKE_WINDOW = 5
# A refined circle whose median distance is within this multiple of the best start's
# needs no second start.
GOOD_FIT_RATIO = 1.5
# A circle whose radius passes this many track extents is a straight line: its fit stops.
RADIUS_STOP_RATIO = 20.0
# Iteration budget of the robust least squares.
MAX_ITER = 12


class DegenerateFitError(ArtisgError):
    """No circle can be fitted (the points are collinear or coincide). Carries the points (N, 3) [m]."""

    def __init__(self, points: np.ndarray, problem: str):
        self.points = points
        super().__init__(f"revolute fit of {len(points)} points is degenerate: {problem}")


@dataclass(frozen=True)
class RevoluteFit:
    """A fitted revolute joint: the circle traced by the tip and the evidence for it.

    Attributes:
        circle: centre (a point on the axis, in the plane of the motion) [m], unit axis
            (sign not yet fixed), radius [m].
        sigma: robust per-axis residual scale of the positions [m].
        slip_chi2: chi-square of the circle axis against the velocity axis (see SLIP_CHI2).
        slip: True if they disagreed, so the axis is the velocity axis and the circle was
            refitted about it.
        n_candidates: candidate circles scored for the starts.
    """

    circle: Circle
    sigma: float
    slip_chi2: float
    slip: bool
    n_candidates: int

    def distances(self, points: np.ndarray) -> np.ndarray:
        """Distance of points (N, 3) [m] to the circle, shape (N,) [m]."""
        return self.circle.distances(points)


@dataclass(frozen=True)
class RevoluteProblem:
    """The robust least-squares problem of a revolute fit, built around a start circle.

    Parameters x (6,): [alpha, beta] tilt the axis to normalise(n0 + alpha e1 + beta e2)
    (e1, e2 = plane_basis(n0)); [u, v] move the axis point to c0 + u e1 + v e2 [m]; r is
    the radius [m]; h moves the centre along the axis [m]. Residuals [m]: the N radial,
    then the N axial offsets of the points from the circle.
    """

    points: np.ndarray
    start: Circle

    def __post_init__(self):
        object.__setattr__(self, "_basis", plane_basis(self.start.normal))

    def x0(self) -> np.ndarray:
        return np.array([0.0, 0.0, 0.0, 0.0, self.start.radius, 0.0])

    def _frame(self, x):
        e1, e2 = self._basis
        b = self.start.normal + x[0] * e1 + x[1] * e2
        nb = float(np.linalg.norm(b))
        a = b / nb
        return e1, e2, a, nb, self.start.centre + x[2] * e1 + x[3] * e2

    def decode(self, x: np.ndarray) -> Circle:
        """The circle of parameters x (6,)."""
        _, _, a, _, c = self._frame(x)
        return Circle(c + x[5] * a, a, float(x[4]))

    def residuals(self, x: np.ndarray) -> np.ndarray:
        """Residual vector [m], shape (2N,)."""
        _, _, a, _, c = self._frame(x)
        d = self.points - c
        s = d @ a
        radial = np.sqrt(np.maximum(np.einsum("nj,nj->n", d, d) - s**2, 0.0)) - x[4]
        return np.concatenate([radial, s - x[5]])

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """d residuals / d x, shape (len(residuals), 6)."""
        e1, e2, a, nb, c = self._frame(x)
        d = self.points - c
        n = len(d)
        s = d @ a
        rho = np.maximum(np.sqrt(np.maximum(np.einsum("nj,nj->n", d, d) - s**2, 0.0)), 1e-12)
        da1 = (e1 - (a @ e1) * a) / nb  # d a / d alpha
        da2 = (e2 - (a @ e2) * a) / nb  # d a / d beta
        ds = np.empty((n, 4))  # d s / d (alpha, beta, u, v)
        ds[:, :2] = d @ np.stack([da1, da2], axis=1)
        ds[:, 2] = -(e1 @ a)
        ds[:, 3] = -(e2 @ a)
        de = d @ np.stack([e1, e2], axis=1)
        J = np.zeros((2 * n, 6))
        J[:n, :4] = -(s / rho)[:, None] * ds
        J[:n, 2:4] -= de / rho[:, None]
        J[n:2 * n, :4] = ds
        J[:n, 4] = -1.0
        J[n:2 * n, 5] = -1.0
        return J


@dataclass(frozen=True)
class FixedAxisCircleProblem:
    """Circle about a fixed unit ``axis`` (3,): parameters x = [u, v, r] put the axis through origin + u e1 + v e2 [m].

    Residuals: the radial offsets of the points (N, 3) [m] only, so a slip along the axis
    costs nothing.
    """

    points: np.ndarray
    axis: np.ndarray
    origin: np.ndarray

    def __post_init__(self):
        e1, e2 = plane_basis(self.axis)
        d = self.points - self.origin
        object.__setattr__(self, "_cache", (e1, e2, np.stack([d @ e1, d @ e2], axis=1)))

    def _xy(self):
        return self._cache

    def residuals(self, x: np.ndarray) -> np.ndarray:
        _, _, xy = self._xy()
        return np.hypot(xy[:, 0] - x[0], xy[:, 1] - x[1]) - x[2]

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        _, _, xy = self._xy()
        dx, dy = xy[:, 0] - x[0], xy[:, 1] - x[1]
        r = np.maximum(np.hypot(dx, dy), 1e-12)
        return np.stack([-dx / r, -dy / r, -np.ones(len(r))], axis=1)

    def decode(self, x: np.ndarray) -> Circle:
        """The circle of x (3,), its centre at the median axial height of the points."""
        e1, e2, _ = self._xy()
        c = self.origin + x[0] * e1 + x[1] * e2
        h = float(np.median((self.points - c) @ self.axis))
        return Circle(c + h * self.axis, self.axis, float(x[2]))


def fit_revolute(
    points: np.ndarray,
    rng: np.random.Generator,
    *,
    min_sigma: float,
    inlier_sigmas: float,
    loss: str = "soft_l1",
    slip_chi2: float = SLIP_CHI2,
) -> RevoluteFit:
    """Fit a circle to points (N, 3) [m] in time order, N >= 3.

    1. Starts: circumcircles of point triples drawn from the start, middle and end of the
       track, and the algebraic (Kasa) circle in the SVD plane (the paper's plane). The
       least-median one sets the residual scale s [m].
    2. Refine the best triple and, if it is a different start, the Kasa circle by robust
       least squares (RevoluteProblem, ``loss`` with scale s); keep the lower cost. Several
       starts keep the fit out of the straight-line valley (radius -> inf) that a single
       poor start slides into.
    3. Slip check: compare the axis with velocity_axis (normal to the local chords, blind to
       slips along the axis); if they disagree beyond chance (chi-square > slip_chi2), take
       the velocity axis and refit the circle about it (FixedAxisCircleProblem).

    Raises:
        DegenerateFitError: no finite circle (the points are collinear or coincide).
    """
    m = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - m, full_matrices=False)
    order = np.argsort((points - m) @ vt[0])
    i, j, k = spread_indices(order, 3, N_CIRCLE_CANDIDATES, rng)
    tri, ok = circumcircles(points[i], points[j], points[k])
    kasa = kasa_circle(points)
    has_kasa = bool(np.isfinite(kasa.radius) and np.all(np.isfinite(kasa.centre)))
    centres = np.vstack([tri.centre[ok]] + ([kasa.centre[None]] if has_kasa else []))
    normals = np.vstack([tri.normal[ok]] + ([kasa.normal[None]] if has_kasa else []))
    radii = np.concatenate([tri.radius[ok]] + ([np.array([kasa.radius])] if has_kasa else []))
    if len(radii) == 0:
        raise DegenerateFitError(points, "the points are collinear")
    med = np.median(circle_distances(points, centres, normals, radii), axis=1)
    scale = max(rayleigh_sigma(float(med.min())), min_sigma)
    n_tri = int(ok.sum())
    picks = [int(np.argmin(med[:n_tri]))] if n_tri else []
    if has_kasa and (not picks or np.linalg.norm(kasa.centre - centres[picks[0]]) > START_SEPARATION * radii[picks[0]]):
        picks.append(len(radii) - 1)
    picks.sort(key=lambda p: med[p])

    # A fit sliding down the straight-line valley is stopped early: it is a line.
    max_radius = RADIUS_STOP_RATIO * float(np.ptp((points - m) @ vt[0]))
    best = None
    for p in picks:
        problem = RevoluteProblem(points, Circle(centres[p], normals[p], float(radii[p])))
        x, cost, _ = robust_least_squares(problem.residuals, problem.jacobian, problem.x0(),
                                          f_scale=scale, loss=loss, max_iter=MAX_ITER,
                                          stop=lambda x: x[4] > max_radius)
        circle = problem.decode(x)
        if np.isfinite(cost) and circle.radius > 0 and (best is None or cost < best[0]):
            best = (cost, circle)
        # The next start is tried only if this one did not converge to a circle that
        # fits as well as the least-median start promised.
        if best is not None and best[1].radius < max_radius and \
                np.median(best[1].distances(points)) <= GOOD_FIT_RATIO * med.min():
            break
    if best is None:
        raise DegenerateFitError(points, "no start converged to a finite circle")
    circle = best[1]

    sigma = max(rayleigh_sigma(float(np.median(circle.distances(points)))), min_sigma)
    if circle.radius > max_radius:
        return RevoluteFit(circle, sigma, 0.0, False, len(radii))
    # Velocity axis from the points near the cylinder and off the running median by less
    # than the inlier threshold: that drops outliers but keeps a slip, which moves along
    # the cylinder in one step.
    radial = np.abs(_radial_offsets(points, circle))
    near = (radial < inlier_sigmas * sigma) & ~spikes(points, SPIKE_WINDOW, inlier_sigmas, min_sigma)
    chi2, vel_axis = _slip_chi2(points, near, circle, sigma, loss, min_sigma)
    slip = False
    if chi2 > slip_chi2:
        problem = FixedAxisCircleProblem(points, vel_axis, circle.centre)
        x, _, _ = robust_least_squares(problem.residuals, problem.jacobian, np.array([0.0, 0.0, circle.radius]),
                                       f_scale=sigma, loss=loss, max_iter=MAX_ITER)
        refit = problem.decode(x)
        # A true slip leaves the tip on the cylinder about the velocity axis; a velocity
        # axis that is merely wrong turns the circle into an ellipse about it.
        if (np.isfinite(refit.radius) and refit.radius > 0 and
                np.median(np.abs(_radial_offsets(points, refit))) <= SLIP_RADIAL_RATIO * np.median(radial)):
            circle, slip = refit, True
            sigma = max(rayleigh_sigma(float(np.median(circle.distances(points)))), min_sigma)
    return RevoluteFit(circle, sigma, float(chi2), bool(slip), len(radii))


def _radial_offsets(points: np.ndarray, circle: Circle) -> np.ndarray:
    """Distance of points (N, 3) from the circle's cylinder minus its radius, shape (N,) [m]."""
    d = points - circle.centre
    s = d @ circle.normal
    return np.sqrt(np.maximum(np.einsum("nj,nj->n", d, d) - s**2, 0.0)) - circle.radius


def _slip_chi2(points, near, circle: Circle, sigma: float, loss: str, min_sigma: float) -> tuple[float, np.ndarray]:
    """Chi-square (2 dof) of the velocity axis of points[near] against the circle's axis; that axis, signed like it."""
    problem = RevoluteProblem(points, circle)
    x = problem.x0()
    J = problem.jacobian(x)
    w = loss_weights(problem.residuals(x), sigma, loss)
    cov_circle = sigma**2 * np.linalg.pinv((J * w[:, None]).T @ J)[:2, :2]
    vel = velocity_axis(points[near], min_sigma=min_sigma, start=circle.normal)
    a = vel.direction if vel.direction @ circle.normal >= 0 else -vel.direction
    e1, e2 = plane_basis(circle.normal)
    delta = np.array([a @ e1, a @ e2])
    total = cov_circle + _rebase(vel.covariance, vel.direction, e1, e2)
    return float(delta @ np.linalg.pinv(total) @ delta), a


def _rebase(cov: np.ndarray, axis: np.ndarray, e1: np.ndarray, e2: np.ndarray) -> np.ndarray:
    """Express a 2x2 tilt covariance given in plane_basis(axis) in the basis (e1, e2) of a nearby axis."""
    f1, f2 = plane_basis(axis)
    R = np.array([[e1 @ f1, e1 @ f2], [e2 @ f1, e2 @ f2]])
    return R @ cov @ R.T
