"""Circles in 3D: distances, circumcircles of point triples, the algebraic (Kasa) fit."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# |u x v| below this (relative to |u||v|) marks a triple as collinear.
COLLINEAR_SINE = 1e-6


@dataclass(frozen=True)
class Circle:
    """A circle in 3D: ``centre`` (3,) [m], unit ``normal`` (3,) (the rotation axis), ``radius`` [m].

    Stacked arrays (centres (K, 3), normals (K, 3), radii (K,)) hold K circles where a
    function says so.
    """

    centre: np.ndarray
    normal: np.ndarray
    radius: float

    def distances(self, points: np.ndarray) -> np.ndarray:
        """Distance of points (N, 3) [m] to this circle, shape (N,) [m]."""
        return circle_distances(points, self.centre[None], self.normal[None], np.array([self.radius]))[0]


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of vectors (..., 3) (np.cross without its overhead, which dominates on small arrays)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def plane_basis(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (3,), (3,) with (e1, e2, normal) a right-handed orthonormal frame; normal (3,) unit."""
    n0, n1, n2 = float(normal[0]), float(normal[1]), float(normal[2])
    if abs(n0) < 0.9:  # e1 = normal x [1, 0, 0]
        e1 = np.array([0.0, n2, -n1])
    else:  # e1 = normal x [0, 1, 0]
        e1 = np.array([-n2, 0.0, n0])
    e1 /= np.sqrt(e1 @ e1)
    return e1, np.array([n1 * e1[2] - n2 * e1[1], n2 * e1[0] - n0 * e1[2], n0 * e1[1] - n1 * e1[0]])


def circle_distances(points: np.ndarray, centres: np.ndarray, normals: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Distances of points (N, 3) to K circles (centres (K, 3), unit normals (K, 3), radii (K,)); shape (K, N) [m]."""
    d = points[None, :, :] - centres[:, None, :]
    axial = np.einsum("knj,kj->kn", d, normals)
    radial = np.sqrt(np.maximum(np.einsum("knj,knj->kn", d, d) - axial**2, 0.0)) - radii[:, None]
    return np.hypot(radial, axial)


def circumcircles(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple[Circle, np.ndarray]:
    """Circles through K point triples (each (K, 3) [m]).

    Returns a stacked Circle (centres (K, 3), normals (K, 3), radii (K,)) and a (K,) mask
    of the non-collinear triples (the others hold NaN or inf).
    """
    u, v = a - c, b - c
    w = cross(u, v)
    w2 = np.einsum("kj,kj->k", w, w)
    uu, vv = np.einsum("kj,kj->k", u, u), np.einsum("kj,kj->k", v, v)
    ok = w2 > (COLLINEAR_SINE**2) * uu * vv
    with np.errstate(divide="ignore", invalid="ignore"):
        centre = c + cross(uu[:, None] * v - vv[:, None] * u, w) / (2.0 * w2[:, None])
        normal = w / np.sqrt(w2)[:, None]
        radius = np.linalg.norm(centre - c, axis=1)
    return Circle(centre, normal, radius), ok & np.isfinite(radius)


def kasa_circle(points: np.ndarray, normal: np.ndarray | None = None) -> Circle:
    """Algebraic (Kasa) circle of points (N, 3) [m] in the plane through their centroid.

    The plane's normal is ``normal`` or, if None, the last singular vector of the centred
    points (the paper's revolute axis). Closed form: linear least squares on
    x^2 + y^2 = 2 a x + 2 b y + c. Radius inf when the points are collinear.
    """
    m = points.mean(axis=0)
    if normal is None:
        _, _, vt = np.linalg.svd(points - m, full_matrices=False)
        normal = vt[2]
    e1, e2 = plane_basis(normal)
    xy = np.stack([(points - m) @ e1, (points - m) @ e2], axis=1)
    sv = np.linalg.svd(xy - xy.mean(axis=0), compute_uv=False)
    if sv[1] <= COLLINEAR_SINE * sv[0]:
        return Circle(m, np.asarray(normal, dtype=float), np.inf)
    A = np.column_stack([2.0 * xy, np.ones(len(xy))])
    sol, *_ = np.linalg.lstsq(A, (xy**2).sum(axis=1), rcond=None)
    r2 = sol[2] + sol[0] ** 2 + sol[1] ** 2
    radius = float(np.sqrt(r2)) if r2 > 0 else np.inf
    return Circle(m + sol[0] * e1 + sol[1] * e2, np.asarray(normal, dtype=float), radius)
