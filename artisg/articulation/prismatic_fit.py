"""The prismatic model: a robust 3D line fit (least-median start, then the paper's SVD on the inliers)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from artisg.articulation.robust import inlier_threshold, rayleigh_sigma, spread_indices

# Parameters of a 3D line: 2 for the direction, 2 for the offset across it.
PRISMATIC_PARAMETERS = 4
# Candidate lines drawn from point pairs for the least-median start.
N_LINE_CANDIDATES = 16
# Trimmed-SVD passes after the least-median start.
N_REFIT = 2
# A fit whose points spread less than this along the line is degenerate [m].
MIN_EXTENT = 1e-9


@dataclass(frozen=True)
class PrismaticFit:
    """A 3D line through ``point`` along unit ``direction``.

    Attributes:
        point: the centroid of the inliers, shape (3,) [m] (the paper's p_c).
        direction: unit direction, shape (3,), sign not yet fixed (see orient_prismatic).
        sigma: robust per-axis residual scale [m].
    """

    point: np.ndarray
    direction: np.ndarray
    sigma: float

    def distances(self, points: np.ndarray) -> np.ndarray:
        """Perpendicular distance of points (N, 3) [m] to the line, shape (N,) [m]."""
        return line_distances(points, self.point[None], self.direction[None])[0]


def line_distances(points: np.ndarray, points_on: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Distances of points (N, 3) to K lines (points_on (K, 3), unit directions (K, 3)); shape (K, N) [m]."""
    d = points[None, :, :] - points_on[:, None, :]
    along = np.einsum("knj,kj->kn", d, directions)
    perp2 = np.einsum("knj,knj->kn", d, d) - along**2
    return np.sqrt(np.maximum(perp2, 0.0))


def _svd_line(points: np.ndarray, weights: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Centroid (3,) and first principal direction (3,) of points (N, 3), optionally weighted."""
    if weights is None:
        c = points.mean(axis=0)
        _, _, vt = np.linalg.svd(points - c, full_matrices=False)
    else:
        w = weights / weights.sum()
        c = w @ points
        _, _, vt = np.linalg.svd((points - c) * np.sqrt(w)[:, None], full_matrices=False)
    return c, vt[0]


def fit_prismatic(points: np.ndarray, rng: np.random.Generator, *, min_sigma: float,
                  inlier_sigmas: float) -> PrismaticFit:
    """Fit a line to points (N, 3) [m], N >= 2.

    Least-median-of-distances over the SVD line and lines through point pairs drawn from
    the two ends of the track, then the paper's SVD (direction = first singular vector,
    point = centroid) on the inliers, N_REFIT times.

    Args:
        rng: draws the candidate pairs.
        min_sigma: floor of the residual scale [m].
        inlier_sigmas: inliers lie within inlier_threshold(sigma) of the line.
    """
    c0, d0 = _svd_line(points)
    order = np.argsort((points - c0) @ d0)
    i, j = spread_indices(order, 2, N_LINE_CANDIDATES, rng)
    dirs = points[j] - points[i]
    norms = np.linalg.norm(dirs, axis=1)
    ok = norms > MIN_EXTENT
    starts = np.vstack([c0[None], points[i][ok]])
    dirs = np.vstack([d0[None], dirs[ok] / norms[ok, None]])
    med = np.median(line_distances(points, starts, dirs), axis=1)
    best = int(np.argmin(med))
    centre, direction = starts[best], dirs[best]
    sigma = max(rayleigh_sigma(med[best]), min_sigma)
    for _ in range(N_REFIT):
        dist = line_distances(points, centre[None], direction[None])[0]
        inliers = dist < inlier_threshold(sigma, inlier_sigmas)
        if inliers.sum() < 2:
            break
        centre, direction = _svd_line(points[inliers])
        sigma = max(rayleigh_sigma(float(np.median(line_distances(points, centre[None], direction[None])))), min_sigma)
    return PrismaticFit(centre, direction, sigma)
