"""Obstacle boxes for planning: one oriented box per object, fitted to its point cloud in the world frame."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from artisg.memory import SceneGraph

# The box spans these percentiles of the cloud along each axis: a few stray scan points do not inflate it.
EXTENT_PERCENTILES = (0.5, 99.5)
# Clouds are subsampled (deterministic stride) to at most this many points for the fit.
MAX_FIT_POINTS = 4000
FOOTPRINT_ANGLE_STEP_DEG = 1.0
# Rectangles within this share of the smallest area are near-ties (a cloud showing two faces of a box, an L
# seen from a corner, fits a diagonal rectangle about as small as the true one); among them the one with most
# points within FOOTPRINT_BAND_M of its sides wins: its sides are the faces the scan saw.
FOOTPRINT_AREA_SLACK = 0.15
FOOTPRINT_BAND_M = 0.03
MIN_BOX_POINTS = 4
# Boxes grow by this on every side [m]: scan noise and the arm's mesh approximation.
DEFAULT_BOX_MARGIN_M = 0.01


@dataclass(frozen=True)
class ObstacleBox:
    """An upright oriented box (yaw only) around one object's points.

    Attributes:
        object_id: the graph object it stands for.
        T_world_box: pose of the box centre in the world frame, 4x4; z axis = world z.
        half_extents_m: half sizes along the box's x, y, z axes [m], shape (3,).
    """

    object_id: str
    T_world_box: np.ndarray
    half_extents_m: np.ndarray

    def footprint_distance(self, xy_world: np.ndarray) -> np.ndarray:
        """Signed horizontal distance [m] from points (K, 2) in the world to the box's footprint
        rectangle (negative inside), shape (K,)."""
        xy = np.atleast_2d(np.asarray(xy_world, dtype=float))
        R = self.T_world_box[:2, :2]
        local = (xy - self.T_world_box[:2, 3]) @ R
        d = np.abs(local) - self.half_extents_m[:2]
        outside = np.linalg.norm(np.maximum(d, 0.0), axis=1)
        inside = np.minimum(np.max(d, axis=1), 0.0)
        return outside + inside

    def in_frame(self, T_frame_world: np.ndarray) -> "ObstacleBox":
        """The same box expressed in another frame (e.g. the robot base): T_frame_box = T_frame_world T_world_box."""
        return ObstacleBox(self.object_id, T_frame_world @ self.T_world_box, self.half_extents_m)


def _footprint_yaw(xy: np.ndarray) -> float:
    """Yaw [rad] of the footprint rectangle around xy (N, 2) [m], in [0, pi/2): the minimum-area one,
    or among near-ties (FOOTPRINT_AREA_SLACK) the one whose sides hold most points.

    The rectangle is aligned with an edge of the convex hull (rotating calipers), so only the
    hull edges' angles are tried; a degenerate hull falls back to a 1-degree sweep.
    """
    from scipy.spatial import ConvexHull, QhullError

    points = np.asarray(xy, dtype=float)
    try:
        hull = xy[ConvexHull(xy).vertices]
        e = np.diff(np.vstack([hull, hull[:1]]), axis=0)
        thetas = np.mod(np.arctan2(e[:, 1], e[:, 0]), np.pi / 2)
        xy = hull
    except (QhullError, ValueError):
        thetas = np.deg2rad(np.arange(0.0, 90.0, FOOTPRINT_ANGLE_STEP_DEG))
    c, s = np.cos(thetas), np.sin(thetas)
    u = xy @ np.stack([c, s])  # (K, A)
    w = xy @ np.stack([-s, c])
    area = np.ptp(u, axis=0) * np.ptp(w, axis=0)
    near = np.flatnonzero(area <= (1.0 + FOOTPRINT_AREA_SLACK) * area.min())
    if len(near) == 1:
        return float(thetas[int(np.argmin(area))])
    pu, pw = points @ np.stack([c[near], s[near]]), points @ np.stack([-s[near], c[near]])  # (N, A')
    lo_u, hi_u, lo_w, hi_w = u[:, near].min(0), u[:, near].max(0), w[:, near].min(0), w[:, near].max(0)
    gap = np.minimum(np.minimum(pu - lo_u, hi_u - pu), np.minimum(pw - lo_w, hi_w - pw))  # to the nearest side
    support = np.mean(gap <= FOOTPRINT_BAND_M, axis=0)
    return float(thetas[near[int(np.argmax(support))]])


def box_from_points(object_id: str, points_world: np.ndarray, margin_m: float = DEFAULT_BOX_MARGIN_M) -> ObstacleBox:
    """Fit an upright oriented box (min-area footprint rectangle x robust height range) to points (N, 3) [m]."""
    p = np.asarray(points_world, dtype=float)
    if len(p) > MAX_FIT_POINTS:
        p = p[:: int(np.ceil(len(p) / MAX_FIT_POINTS))]
    yaw = _footprint_yaw(p[:, :2] - p[:, :2].mean(axis=0))
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    local = p @ R
    lo, hi = np.percentile(local, EXTENT_PERCENTILES, axis=0)
    centre_local = 0.5 * (lo + hi)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = R @ centre_local
    half = 0.5 * (hi - lo) + margin_m
    return ObstacleBox(object_id, T, np.maximum(half, margin_m))


def obstacle_boxes(graph: SceneGraph, margin_m: float = DEFAULT_BOX_MARGIN_M) -> list[ObstacleBox]:
    """One box per object node with at least MIN_BOX_POINTS points, in graph order (world frame)."""
    return [box_from_points(o.id, o.points, margin_m) for o in graph.objects.values() if len(o.points) >= MIN_BOX_POINTS]
