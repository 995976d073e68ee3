"""Robust statistics shared by the fits: residual scales, spike detection, candidate draws, robust least squares."""

from __future__ import annotations

import numpy as np

# Median of a 2-D isotropic Gaussian residual's length, in units of its per-axis sigma: sqrt(2 ln 2).
RAYLEIGH_MEDIAN = float(np.sqrt(2.0 * np.log(2.0)))


def rayleigh_sigma(median_distance: float) -> float:
    """Per-axis noise sigma [m] whose 2-D residual (distance to a line or a 3D circle) has this median [m]."""
    return float(median_distance) / RAYLEIGH_MEDIAN


def inlier_threshold(sigma: float, inlier_sigmas: float) -> float:
    """Largest distance [m] of an inlier for per-axis noise sigma [m]."""
    return inlier_sigmas * sigma


def spikes(points: np.ndarray, window: int, inlier_sigmas: float, min_sigma: float) -> np.ndarray:
    """Isolated outliers of a track (N, 3) [m] in time order: shape (N,) bool.

    A pose is a spike when it lies further than inlier_sigmas robust sigmas from the
    running median of the ``window`` poses around it. A step (the tip sliding along a
    handle) survives a running median; an isolated jump does not.
    """
    n = len(points)
    h = window // 2
    if n < window:
        return np.zeros(n, dtype=bool)
    idx = np.clip(np.arange(n)[:, None] + np.arange(-h, h + 1)[None, :], 0, n - 1)
    med = np.median(points[idx], axis=1)
    dev = np.linalg.norm(points - med, axis=1)
    sigma = max(float(np.median(dev)) / 1.5382, min_sigma)  # 3-D deviations: median = 1.538 sigma
    return dev > inlier_sigmas * sigma


def spread_indices(order: np.ndarray, m: int, k: int, rng: np.random.Generator) -> list[np.ndarray]:
    """k random m-tuples of indices, the t-th member drawn from the t-th of m equal segments of ``order``.

    ``order`` (N,) lists point indices sorted along the track, so the members of a tuple lie
    far apart along it (well-conditioned lines and circles). Returns m arrays of shape (k,).
    """
    n = len(order)
    bounds = np.linspace(0, n, m + 1).astype(int)
    out = []
    for t in range(m):
        lo, hi = bounds[t], max(bounds[t + 1], bounds[t] + 1)
        out.append(order[np.minimum(rng.integers(lo, hi, size=k), n - 1)])
    return out


# rho(z), rho'(z), rho''(z) of z = (f / f_scale)^2, as scipy.optimize.least_squares defines its losses.
_LOSSES = {
    "linear": (lambda z: z, lambda z: np.ones_like(z), lambda z: np.zeros_like(z)),
    "soft_l1": (lambda z: 2.0 * (np.sqrt(1.0 + z) - 1.0), lambda z: 1.0 / np.sqrt(1.0 + z),
                lambda z: -0.5 * (1.0 + z) ** -1.5),
    "huber": (lambda z: np.where(z <= 1.0, z, 2.0 * np.sqrt(z) - 1.0),
              lambda z: np.where(z <= 1.0, 1.0, 1.0 / np.sqrt(np.maximum(z, 1.0))),
              lambda z: np.where(z <= 1.0, 0.0, -0.5 * np.maximum(z, 1.0) ** -1.5)),
    "cauchy": (lambda z: np.log1p(z), lambda z: 1.0 / (1.0 + z), lambda z: -1.0 / (1.0 + z) ** 2),
    "arctan": (lambda z: np.arctan(z), lambda z: 1.0 / (1.0 + z**2), lambda z: -2.0 * z / (1.0 + z**2) ** 2),
}
LOSSES = tuple(_LOSSES)
# Below this share of rho', the Triggs curvature factor is replaced by rho' (plain IRLS).
TRIGGS_MIN = 0.1
# Levenberg-Marquardt damping: start, growth on a rejected step, shrink on an accepted one.
LM_DAMPING = (1e-3, 10.0, 0.3)


def robust_cost(f: np.ndarray, f_scale: float, loss: str) -> float:
    """0.5 sum f_scale^2 rho((f / f_scale)^2): the cost scipy.optimize.least_squares minimises."""
    rho = _LOSSES[loss][0]
    return 0.5 * f_scale**2 * float(np.sum(rho((f / f_scale) ** 2)))


def robust_least_squares(fun, jac, x0: np.ndarray, *, f_scale: float, loss: str, max_iter: int = 50,
                         tol: float = 1e-10, stop=None) -> tuple[np.ndarray, float, int]:
    """Minimise robust_cost(fun(x)) by iteratively reweighted Levenberg-Marquardt.

    The objective is scipy.optimize.least_squares(fun, x0, jac=jac, loss=loss,
    f_scale=f_scale)'s, and so is the step: Gauss-Newton on residuals and Jacobian rescaled
    by the loss's first and second derivatives (Triggs et al., as scipy does), damped
    Levenberg-Marquardt style. The tests use scipy as the reference; this loop has less
    overhead on the small problems here. fun(x) -> residuals (m,), jac(x) -> (m, n).

    Returns (x, cost, iterations). Stops when a step lowers the cost by less than tol
    (relative) or moves x by less than tol (relative), or when stop(x) (optional) is true.
    """
    _, drho, d2rho = _LOSSES[loss]
    x = np.asarray(x0, dtype=float).copy()
    f = fun(x)
    cost = robust_cost(f, f_scale, loss)
    mu, grow, shrink = LM_DAMPING
    it = 0
    for it in range(1, max_iter + 1):
        J = jac(x)
        z = (f / f_scale) ** 2
        r1 = drho(z)
        # Triggs' rescaling, where it is positive enough; plain reweighting (always a
        # descent direction) where the loss curves down too fast, far out in its tail.
        alpha = r1 + 2.0 * d2rho(z) * z
        alpha = np.where(alpha > TRIGGS_MIN * r1, alpha, r1)
        scale = np.sqrt(alpha)
        Js = J * scale[:, None]
        fs = f * (r1 / scale)
        H = Js.T @ Js
        g = Js.T @ fs
        diag = np.maximum(np.diag(H), 1e-12)
        first_try = True
        while True:
            try:
                step = np.linalg.solve(H + mu * np.diag(diag), -g)
            except np.linalg.LinAlgError:
                step = np.zeros_like(x)
            x_new = x + step
            f_new = fun(x_new)
            cost_new = robust_cost(f_new, f_scale, loss) if np.all(np.isfinite(f_new)) else np.inf
            if cost_new <= cost:
                break
            first_try = False
            mu *= grow
            if mu > 1e12:
                return x, cost, it
        # Converged when an undamped-enough step barely changes the cost, or x.
        small = (cost - cost_new) <= tol * max(cost, 1e-300) and first_try
        done = small or np.linalg.norm(step) <= tol * (np.linalg.norm(x) + tol)
        x, f, cost = x_new, f_new, cost_new
        mu = max(mu * shrink, 1e-12) if first_try else mu
        if done or (stop is not None and stop(x)):
            break
    return x, cost, it


def loss_weights(f: np.ndarray, f_scale: float, loss: str) -> np.ndarray:
    """Reweighting factors rho'((f / f_scale)^2) of residuals f (m,): 1 for an inlier, less further out."""
    return _LOSSES[loss][1]((f / f_scale) ** 2)
