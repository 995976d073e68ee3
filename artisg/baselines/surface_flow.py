"""Surface point tracking baseline (the paper's CoTracker row): articulation from the moving part's own pixels.

Instead of the UMI's tracking sphere, points on the moving part's surface are tracked:

1. Seed: Shi-Tomasi corners in the first grasped frame, inside a square window of half-size
   ``seed_region_px`` around the projection of the tip's first grasped position p_1 (from
   ``artisg.tracking.track_demo``, used only to know where the interaction happens), minus a
   disc of ``exclude_radius_px`` around it (the gripper itself). Without a tip position the
   whole image is seeded.
2. Track frame to frame through the grasped frames with pyramidal Lucas-Kanade
   (``cv2.calcOpticalFlowPyrLK``); a point is lost for good when its forward-backward error
   exceeds ``fb_max_px`` or LK fails.
3. Lift each tracked pixel to the world frame [m] with the frame's depth and ``T_world_cam``
   (OpenCV convention); NaN depth leaves a gap.
4. Keep tracks valid in at least ``min_track_fraction`` of the frames whose 3D displacement
   exceeds ``min_motion_m`` (static background barely moves in the world frame).
5. Fit a rigid motion (trimmed Kabsch) of the kept points from the first frame to each frame,
   and feed the motion of their centroid (positions and orientations) to
   ``artisg.articulation.estimate_articulation``.

It reads only the demonstration folder. As a baseline it degrades with camera motion (depth
and pose noise enter every point), poor texture, and occlusion of the part.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from artisg.articulation import estimate_articulation
from artisg.articulation.estimator import ArticulationEstimate, EstimatorOptions
from artisg.errors import ArtisgError, InputError
from artisg.transforms import transform_points

# Lucas-Kanade window [px] and pyramid levels.
LK_WIN_PX = 21
LK_LEVELS = 3
# Shi-Tomasi corner quality (fraction of the best corner) and minimum spacing [px].
CORNER_QUALITY = 0.001
CORNER_MIN_DISTANCE_PX = 4
# Trimmed Kabsch: drop points whose residual exceeds this many times the median, this many rounds.
TRIM_FACTOR = 3.0
TRIM_ROUNDS = 3
MIN_RIGID_POINTS = 3
# A pixel whose 3x3 depth neighbourhood spans more than this [m] sits on a depth edge: no 3D point.
DEPTH_EDGE_M = 0.02


class SurfaceFlowError(ArtisgError):
    """Surface tracking gave too few moving points to estimate a joint."""


@dataclass(frozen=True)
class SurfaceTracks:
    """Tracked surface points over the grasped frames; P points, M frames.

    Attributes:
        frame_indices: positions in the demonstration of the tracked frames, shape (M,).
        pixels: pixel (u, v) per point and frame [px], NaN once lost, shape (P, M, 2).
        points_world: the pixels lifted to the world frame [m], NaN where lost or no depth, shape (P, M, 3).
        moving: tracks that last and move (the moving part), shape (P,).
        seed_px: the seed window's centre (u, v) [px] (projection of p_1), or None (whole image).
    """

    frame_indices: np.ndarray
    pixels: np.ndarray
    points_world: np.ndarray
    moving: np.ndarray
    seed_px: np.ndarray | None = field(default=None)


def _seed_pixel(demo, k0: int, p1_slam: np.ndarray | None = None) -> np.ndarray | None:
    """Projection of the tip's first contact p_1 (in the demo's SLAM frame; tracked here if not given)
    into the first grasped frame, or None."""
    if p1_slam is None:
        try:
            from artisg.tracking import track_demo

            p1_slam = track_demo(demo).trajectory.positions[k0]
        except ArtisgError:
            return None
    p1 = np.asarray(p1_slam, float)
    if not np.all(np.isfinite(p1)):
        return None
    T_cam_world = np.linalg.inv(demo.T_world_cam[k0])
    pc = T_cam_world[:3, :3] @ p1 + T_cam_world[:3, 3]
    if pc[2] <= 0:
        return None
    K = demo.intrinsics
    return np.array([K.fx * pc[0] / pc[2] + K.cx, K.fy * pc[1] / pc[2] + K.cy])


def _lift(px: np.ndarray, depth: np.ndarray, T_world_cam: np.ndarray, K) -> np.ndarray:
    """Pixels (P, 2) -> world points (P, 3) [m], NaN where lost, outside the image or without depth."""
    out = np.full((len(px), 3), np.nan)
    ok = np.all(np.isfinite(px), axis=1)
    h, w = depth.shape
    u = np.full(len(px), -1)
    v = np.full(len(px), -1)
    u[ok] = np.rint(px[ok, 0]).astype(int)
    v[ok] = np.rint(px[ok, 1]).astype(int)
    ok &= (u >= 0) & (u < w) & (v >= 0) & (v < h)
    z = np.full(len(px), np.nan)
    padded = np.pad(depth, 1, constant_values=np.nan)
    patch = np.stack([padded[v[ok] + 1 + dv, u[ok] + 1 + du] for dv in (-1, 0, 1) for du in (-1, 0, 1)], axis=1)
    with np.errstate(invalid="ignore"):
        span = np.nanmax(patch, axis=1) - np.nanmin(patch, axis=1) if len(patch) else np.zeros(0)
    zc = depth[v[ok], u[ok]]
    zc[~(np.all(np.isfinite(patch), axis=1) & (span <= DEPTH_EDGE_M))] = np.nan
    z[ok] = zc
    ok &= np.isfinite(z) & (z > 0)
    out[ok] = transform_points(T_world_cam, K.unproject(px[ok], z[ok]))
    return out


def track_surface_points(demo, *, p1_slam: np.ndarray | None = None, seed_region_px: float | None = None,
                         exclude_radius_px: float = 10.0,
                         max_points: int = 200, fb_max_px: float = 2.0, min_track_fraction: float = 0.4,
                         min_motion_m: float = 0.02, rng: np.random.Generator) -> SurfaceTracks:
    """Track Shi-Tomasi corners near the interaction through the grasped frames (module docstring).

    Args:
        demo: an artisg.demo.Demonstration.
        p1_slam: the tip's first contact [m] in the demo's SLAM frame, if already tracked.
        seed_region_px: half-size of the seed window around p_1's projection [px]; None = 0.3 of the image width.
        exclude_radius_px: radius around p_1's projection left unseeded (the gripper) [px].
        max_points: most corners to seed (a random subset of rng if more are found).
        fb_max_px: forward-backward error above which a point is lost [px].
        min_track_fraction: fraction of the frames a moving track must be valid (3D) in.
        min_motion_m: 3D displacement [m] from its first to its last valid frame that makes a track moving.
        rng: picks the seeds when more than max_points are found.
    """
    if int(max_points) < MIN_RIGID_POINTS:
        raise InputError(f"max_points must be >= {MIN_RIGID_POINTS}, got {max_points!r}")
    if not 0.0 < min_track_fraction <= 1.0:
        raise InputError(f"min_track_fraction must be in (0, 1], got {min_track_fraction!r}")
    frames_idx = np.flatnonzero(np.asarray(demo.grasped, bool))
    if len(frames_idx) < 3:
        raise SurfaceFlowError(f"need at least 3 grasped frames, got {len(frames_idx)}")
    K = demo.intrinsics
    k0 = int(frames_idx[0])
    gray0 = cv2.cvtColor(demo.frames[k0].color(), cv2.COLOR_RGB2GRAY)
    h, w = gray0.shape
    mask = np.zeros((h, w), np.uint8)
    seed = _seed_pixel(demo, k0, p1_slam)
    if seed is not None and 0 <= seed[0] < w and 0 <= seed[1] < h:
        half = 0.3 * w if seed_region_px is None else float(seed_region_px)
        u0, u1 = int(max(0, seed[0] - half)), int(min(w, seed[0] + half + 1))
        v0, v1 = int(max(0, seed[1] - half)), int(min(h, seed[1] + half + 1))
        mask[v0:v1, u0:u1] = 255
        if exclude_radius_px > 0:
            cv2.circle(mask, (int(round(seed[0])), int(round(seed[1]))), int(round(exclude_radius_px)), 0, -1)
    else:
        seed = None
        mask[:] = 255
    corners = cv2.goodFeaturesToTrack(gray0, maxCorners=4 * int(max_points), qualityLevel=CORNER_QUALITY,
                                      minDistance=CORNER_MIN_DISTANCE_PX, mask=mask)
    if corners is None or len(corners) < MIN_RIGID_POINTS:
        raise SurfaceFlowError("too few corners in the seed region (poor texture)")
    corners = corners.reshape(-1, 2)
    if len(corners) > max_points:
        corners = corners[np.sort(rng.choice(len(corners), size=int(max_points), replace=False))]

    P, M = len(corners), len(frames_idx)
    pixels = np.full((P, M, 2), np.nan)
    world = np.full((P, M, 3), np.nan)
    pixels[:, 0] = corners
    world[:, 0] = _lift(corners, demo.frames[k0].depth_m(), demo.T_world_cam[k0], K)
    lk = dict(winSize=(LK_WIN_PX, LK_WIN_PX), maxLevel=LK_LEVELS,
              criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01))
    alive = np.ones(P, bool)
    prev_gray = gray0
    for j in range(1, M):
        k = int(frames_idx[j])
        gray = cv2.cvtColor(demo.frames[k].color(), cv2.COLOR_RGB2GRAY)
        if alive.any():
            p0 = pixels[alive, j - 1].astype(np.float32).reshape(-1, 1, 2)
            p1, st1, _ = cv2.calcOpticalFlowPyrLK(prev_gray, gray, p0, None, **lk)
            pb, st2, _ = cv2.calcOpticalFlowPyrLK(gray, prev_gray, p1, None, **lk)
            fb = np.linalg.norm(pb.reshape(-1, 2) - p0.reshape(-1, 2), axis=1)
            p1 = p1.reshape(-1, 2)
            good = (st1.ravel() == 1) & (st2.ravel() == 1) & (fb <= fb_max_px)
            good &= (p1[:, 0] >= 0) & (p1[:, 0] < w) & (p1[:, 1] >= 0) & (p1[:, 1] < h)
            ids = np.flatnonzero(alive)
            pixels[ids[good], j] = p1[good]
            alive[ids[~good]] = False
            world[:, j] = _lift(pixels[:, j], demo.frames[k].depth_m(), demo.T_world_cam[k], K)
        prev_gray = gray

    valid = np.all(np.isfinite(world), axis=2)
    moving = np.zeros(P, bool)
    for i in range(P):
        vi = np.flatnonzero(valid[i])
        if len(vi) >= max(2, min_track_fraction * M):
            moving[i] = np.linalg.norm(world[i, vi[-1]] - world[i, vi[0]]) > min_motion_m
    return SurfaceTracks(frame_indices=frames_idx, pixels=pixels, points_world=world, moving=moving, seed_px=seed)


def _kabsch(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R, t minimising |R a + t - b| over rows (trimmed: outliers beyond TRIM_FACTOR x median dropped)."""
    keep = np.ones(len(a), bool)
    for _ in range(TRIM_ROUNDS + 1):
        ca, cb = a[keep].mean(0), b[keep].mean(0)
        U, _, Vt = np.linalg.svd((a[keep] - ca).T @ (b[keep] - cb))
        d = np.sign(np.linalg.det(Vt.T @ U.T))
        R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
        t = cb - R @ ca
        r = np.linalg.norm(a @ R.T + t - b, axis=1)
        new = r <= TRIM_FACTOR * max(np.median(r[keep]), 1e-4)
        if new.sum() < MIN_RIGID_POINTS or np.array_equal(new, keep):
            break
        keep = new
    return R, t


def rigid_track(tracks: SurfaceTracks) -> tuple[np.ndarray, np.ndarray]:
    """The moving points' rigid motion as a track of their first-frame centroid.

    Returns positions (L, 3) [m] and quaternions (L, 4) xyzw (relative to the first frame) for the
    frames with at least MIN_RIGID_POINTS moving points valid in both that frame and the first.
    """
    pts = tracks.points_world[tracks.moving]
    if len(pts) < MIN_RIGID_POINTS:
        raise SurfaceFlowError(f"only {len(pts)} moving surface points (need {MIN_RIGID_POINTS})")
    valid = np.all(np.isfinite(pts), axis=2)
    ref = valid[:, 0]
    if ref.sum() < MIN_RIGID_POINTS:
        raise SurfaceFlowError("too few moving points with depth in the first grasped frame")
    centre = pts[ref, 0].mean(0)
    positions, quats = [], []
    for j in range(pts.shape[1]):
        both = ref & valid[:, j]
        if both.sum() < MIN_RIGID_POINTS:
            continue
        R, t = _kabsch(pts[both, 0], pts[both, j])
        positions.append(R @ centre + t)
        quats.append(Rotation.from_matrix(R).as_quat())
    if len(positions) < 3:
        raise SurfaceFlowError(f"the moving points span only {len(positions)} frames (need 3)")
    return np.array(positions), np.array(quats)


def estimate_from_surface_flow(demo, *, rng: np.random.Generator, options: EstimatorOptions | None = None,
                               **track_kwargs) -> ArticulationEstimate:
    """Estimate the demonstrated joint from tracked surface points (module docstring).

    Args:
        demo: an artisg.demo.Demonstration.
        rng: passed to track_surface_points.
        options: EstimatorOptions for the estimator (defaults if None).
        **track_kwargs: track_surface_points' keyword arguments.

    Raises SurfaceFlowError when too few moving points are tracked.
    """
    tracks = track_surface_points(demo, rng=rng, **track_kwargs)
    positions, quats = rigid_track(tracks)
    return estimate_articulation(positions, quats, options=options)
