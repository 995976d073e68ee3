"""Sub-pixel marker corners from edge lines: the four sides of each detected square fitted to the image.

cv2.aruco finds markers and their corners to about a pixel. OpenCV's AprilTag refinement
fits the quad's edges and is accurate on small markers but slow (10-15x the detection);
its sub-pixel refinement is fast but poor on ~30 px markers. This refinement fits the
edges too, for all markers of an image at once in a few vectorised numpy steps:

1. along each side of each coarse quad, sample SAMPLES_PER_SIDE intensity profiles
   across the side (bilinear, PROFILE_SAMPLES over up to PROFILE_HALF_PX either side, never past
   half the black border cell);
2. the edge point on each profile is where the intensity crosses halfway between the
   profile's dark (inside: the marker's black border) and bright (outside: the white quiet
   zone) levels, linearly interpolated: unbiased for a blurred step edge;
3. a line is fitted to each side's edge points (total least squares, then again without
   points farther than INLIER_PX from the first fit);
4. each corner is the intersection of its two adjacent side lines.

Pixel convention: the centre of the top-left pixel is (0, 0), as solvePnP expects.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import map_coordinates

PROFILE_HALF_PX = 3.0  # profile extent either side of the coarse edge, at most [px]
PROFILE_SAMPLES = 25
SIDE_MARGIN = 0.15  # profiles avoid this fraction of the side at each corner (corners blur the edge)
SAMPLES_PER_SIDE = 12
LEVEL_SAMPLES = 3  # profile samples averaged for the dark and the bright level at each end
MIN_CONTRAST = 20.0  # grey levels between dark and bright for a usable profile
INLIER_PX = 0.4  # edge points farther than this from the first line fit are dropped [px]
MAX_SHIFT_PX = 2.0  # a refined corner moving farther than this from the coarse one is not trusted [px]
MIN_SIDE_PX = 6.0  # shorter sides are left unrefined [px]


def _fit_lines(points: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted total-least-squares lines through point sets (L, S, 2), weights (L, S):
    (a point on each line (L, 2), unit normals (L, 2))."""
    w = weights / np.maximum(weights.sum(axis=1, keepdims=True), 1e-12)
    c = np.einsum("ls,lsk->lk", w, points)
    d = points - c[:, None, :]
    cxx = np.einsum("ls,ls->l", w, d[..., 0] ** 2)
    cyy = np.einsum("ls,ls->l", w, d[..., 1] ** 2)
    cxy = np.einsum("ls,ls->l", w, d[..., 0] * d[..., 1])
    theta = 0.5 * np.arctan2(2 * cxy, cxx - cyy)  # direction of largest spread
    normal = np.stack([-np.sin(theta), np.cos(theta)], axis=1)
    return c, normal


def refine_corners(grey: np.ndarray, corners: list | np.ndarray, cells_per_side: int = 6) -> list[np.ndarray]:
    """Refined corners of every marker in an image.

    Args:
        grey: uint8 grey image (H, W).
        corners: K coarse corner sets, each (4, 2) or (1, 4, 2) [px], in cv2.aruco order.
        cells_per_side: marker bits plus the 2 border cells across a side (6 for 4x4 markers).

    Returns:
        K arrays (4, 2) [px]. A side without a usable edge (too short, too little contrast)
        leaves its corners coarse; so does a corner that would move more than MAX_SHIFT_PX.
    """
    if len(corners) == 0:
        return []
    c = np.asarray(corners, dtype=float).reshape(-1, 4, 2)  # (K, 4, 2)
    a = c.reshape(-1, 2)  # side i of marker k runs from corner i to corner i+1: (K*4, 2)
    b = np.roll(c, -1, axis=1).reshape(-1, 2)
    side = b - a
    length = np.linalg.norm(side, axis=1)
    normal = np.stack([side[:, 1], -side[:, 0]], axis=1) / np.maximum(length, 1e-9)[:, None]
    # cv2.aruco corners run clockwise in the image (y down): this normal points out of the marker.
    t = np.linspace(SIDE_MARGIN, 1.0 - SIDE_MARGIN, SAMPLES_PER_SIDE)
    unit = np.linspace(-1.0, 1.0, PROFILE_SAMPLES)
    # Profiles reach into the black border only: at most half a cell (a cell is 1/cells_per_side of the side).
    half_px = np.minimum(PROFILE_HALF_PX, 0.5 * length.reshape(-1, 4).mean(axis=1) / cells_per_side)
    half_px = np.repeat(half_px, 4)  # (L,)
    offsets = unit[None, :] * half_px[:, None]  # (L, P)
    base = a[:, None, :] + t[None, :, None] * side[:, None, :]  # (L, S, 2)
    pts = base[:, :, None, :] + offsets[:, None, :, None] * normal[:, None, None, :]  # (L, S, P, 2)
    prof = map_coordinates(np.asarray(grey, np.float32), [pts[..., 1].ravel(), pts[..., 0].ravel()], order=1,
                           mode="nearest").reshape(pts.shape[:3])
    inside = prof[..., :LEVEL_SAMPLES].mean(axis=2)
    outside = prof[..., -LEVEL_SAMPLES:].mean(axis=2)
    half = 0.5 * (inside + outside)
    contrast = outside - inside  # the quiet zone is brighter than the black border
    above = prof > half[..., None]
    # first crossing from dark to bright along the profile
    k = np.argmax(above, axis=2)  # (L, S)
    valid = (contrast > MIN_CONTRAST) & (k > 0) & above.any(axis=2)
    km = np.clip(k - 1, 0, PROFILE_SAMPLES - 1)
    p0 = np.take_along_axis(prof, km[..., None], axis=2)[..., 0]
    p1 = np.take_along_axis(prof, k[..., None], axis=2)[..., 0]
    frac = np.clip((half - p0) / np.where(p1 - p0 == 0, 1.0, p1 - p0), 0.0, 1.0)
    step = 2.0 * half_px / (PROFILE_SAMPLES - 1)
    s = -half_px[:, None] + (km + frac) * step[:, None]
    edge = base + s[..., None] * normal[:, None, :]
    w = np.where(valid, contrast, 0.0)
    line_p, line_n = _fit_lines(edge, w)
    dist = np.abs(np.einsum("lsk,lk->ls", edge - line_p[:, None, :], line_n))
    w2 = np.where(dist <= INLIER_PX, w, 0.0)
    refit = (w2 > 0).sum(axis=1) >= 3
    p2, n2 = _fit_lines(edge, np.where(refit[:, None], w2, w))
    usable = (valid.sum(axis=1) >= 3) & (length >= MIN_SIDE_PX)
    P, N = p2.reshape(-1, 4, 2), n2.reshape(-1, 4, 2)
    ok = usable.reshape(-1, 4)
    # corner i joins side i-1 and side i
    Pa, Na, oka = np.roll(P, 1, axis=1), np.roll(N, 1, axis=1), np.roll(ok, 1, axis=1)
    A = np.stack([Na, N], axis=2)  # (K, 4, 2, 2): rows are the two normals
    rhs = np.stack([np.einsum("kij,kij->ki", Na, Pa), np.einsum("kij,kij->ki", N, P)], axis=2)
    det = A[..., 0, 0] * A[..., 1, 1] - A[..., 0, 1] * A[..., 1, 0]
    good = ok & oka & (np.abs(det) > 1e-3)
    safe = np.where(good, det, 1.0)
    x = (rhs[..., 0] * A[..., 1, 1] - rhs[..., 1] * A[..., 0, 1]) / safe
    y = (A[..., 0, 0] * rhs[..., 1] - A[..., 1, 0] * rhs[..., 0]) / safe
    refined = np.stack([x, y], axis=2)
    good &= np.linalg.norm(refined - c, axis=2) <= MAX_SHIFT_PX
    out = np.where(good[..., None], refined, c)
    return [out[i] for i in range(len(out))]
