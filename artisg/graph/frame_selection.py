"""Top-k frame selection: each frame's contribution score for an object, and the frames kept (paper IV-A)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Sequence

import numpy as np

from artisg.errors import InputError
from robots.camera import PinholeIntrinsics

Selection = Literal["topk", "random"]
SELECTIONS: tuple[str, ...] = ("topk", "random")
# A projected point is occluded when the measured depth is nearer than its own depth by more
# than OCCLUSION_TOL_M + OCCLUSION_TOL_REL * z: depth noise and voxel size stay below it.
OCCLUSION_TOL_M = 0.03
OCCLUSION_TOL_REL = 0.02
# Visible points nearer than this count fully in the contribution score; farther ones count
# (REFERENCE_RANGE_M / z)^2, the share of pixels they would get at the reference range [m].
REFERENCE_RANGE_M = 1.2


@dataclass(frozen=True)
class FrameView:
    """How one frame sees one object.

    Attributes:
        frame: index of the frame in the scan.
        score: contribution s_{t,i}: share of the object's points that project inside the
            image and pass the depth-consistency (occlusion) test, in [0, 1].
        bbox_px: (u0, v0, u1, v1) pixel box of the valid projected points, end-exclusive.
    """

    frame: int
    score: float
    bbox_px: tuple[int, int, int, int]


def project_points(points_world: np.ndarray, T_world_cam: np.ndarray,
                   intrinsics: PinholeIntrinsics) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel column u (N,) int, row v (N,) int and depth z (N,) [m] of world points (N, 3) in a camera;
    points behind the camera get z <= 0."""
    R = T_world_cam[:3, :3]
    p_cam = (np.asarray(points_world, np.float64) - T_world_cam[:3, 3]) @ R
    z = p_cam[:, 2]
    safe = np.where(z > 1e-6, z, 1.0)
    u = np.rint(intrinsics.fx * p_cam[:, 0] / safe + intrinsics.cx).astype(np.int64)
    v = np.rint(intrinsics.fy * p_cam[:, 1] / safe + intrinsics.cy).astype(np.int64)
    return u, v, z


def visible_points(points_world: np.ndarray, depth_m: np.ndarray, T_world_cam: np.ndarray,
                   intrinsics: PinholeIntrinsics) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(N,) bool mask of points that project inside the image onto a depth reading consistent with
    theirs (not occluded, not missing), and their pixel columns and rows (N,)."""
    u, v, z = project_points(points_world, T_world_cam, intrinsics)
    h, w = depth_m.shape
    inside = (z > 0) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
    ok = np.zeros(len(z), bool)
    idx = np.flatnonzero(inside)
    measured = depth_m[v[idx], u[idx]].astype(np.float64)
    tol = OCCLUSION_TOL_M + OCCLUSION_TOL_REL * z[idx]
    ok[idx] = np.isfinite(measured) & (np.abs(measured - z[idx]) < tol)
    return ok, u, v


def contribution(points_world: np.ndarray, depth_m: np.ndarray, T_world_cam: np.ndarray,
                 intrinsics: PinholeIntrinsics, frame: int,
                 reference_range_m: float | None = REFERENCE_RANGE_M) -> FrameView:
    """The FrameView of one frame for an object's points (N, 3) [m] (depth (H, W) [m], NaN = none).

    With `reference_range_m` None the score is the paper's: the share of points that are
    visible. Otherwise each visible point beyond the reference range counts
    (reference_range_m / z)^2: a view from twice as far resolves a quarter of the pixels, and
    with depth noise growing as z^2 small elements vanish from far views, which a plain
    visibility share would prefer because they frame the whole object.
    """
    ok, u, v = visible_points(points_world, depth_m, T_world_cam, intrinsics)
    if not ok.any():
        return FrameView(frame, 0.0, (0, 0, 0, 0))
    bbox = (int(u[ok].min()), int(v[ok].min()), int(u[ok].max()) + 1, int(v[ok].max()) + 1)
    if reference_range_m is None:
        return FrameView(frame, float(ok.mean()), bbox)
    z = (np.asarray(points_world[ok], np.float64) - T_world_cam[:3, 3]) @ T_world_cam[:3, 2]
    weight = np.minimum(1.0, (reference_range_m / np.maximum(z, 1e-6)) ** 2)
    return FrameView(frame, float(weight.sum() / len(points_world)), bbox)


def select_views(views: Sequence[FrameView], k: int, selection: Selection = "topk",
                 rng: np.random.Generator | None = None, camera_positions: np.ndarray | None = None,
                 min_separation_m: float = 0.0) -> list[FrameView]:
    """The k views to detect elements in.

    "topk": the k highest contribution scores (ties by frame order), skipping a frame whose
    camera lies within `min_separation_m` of one already chosen (consecutive keyframes are
    near duplicates; `camera_positions` (T, 3) [m] indexed by frame) unless too few frames
    remain; "random": the ablation without viewpoint selection, k frames drawn uniformly
    (seeded `rng`) among those where the object projects at all (score > 0).
    """
    if int(k) < 1:
        raise InputError(f"k must be >= 1, got {k}")
    if selection not in SELECTIONS:
        raise InputError(f"frame selection {selection!r} is not one of {', '.join(SELECTIONS)}")
    seen = [view for view in views if view.score > 0]
    if selection == "topk":
        order = sorted(range(len(seen)), key=lambda i: (-seen[i].score, seen[i].frame))
        if camera_positions is None or min_separation_m <= 0:
            return [seen[i] for i in order[:k]]
        chosen: list[int] = []
        for i in order:
            p = camera_positions[seen[i].frame]
            if all(np.linalg.norm(p - camera_positions[seen[j].frame]) >= min_separation_m for j in chosen):
                chosen.append(i)
                if len(chosen) == k:
                    break
        for i in order:  # too few separated frames: fill up with the best of the rest
            if len(chosen) == k:
                break
            if i not in chosen:
                chosen.append(i)
        return [seen[i] for i in chosen]
    if rng is None:
        raise InputError("random frame selection needs a seeded rng (np.random.Generator)")
    if len(seen) <= k:
        return list(seen)
    pick = np.sort(rng.choice(len(seen), size=k, replace=False))
    return [seen[i] for i in pick]
