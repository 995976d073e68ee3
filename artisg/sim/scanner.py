"""The simulated scan: a walk with a head-mounted RGB-D camera, rendered, made noisy, written as a scan folder.

World frame: z up, floor at z = 0, metres. Camera poses ``T_world_cam`` use the
OpenCV camera frame (x right, y down, z forward). The scan folder receives only
what a real scanner and its software would produce: images, SLAM poses, and
per-pixel object-instance ids standing in for a trained 3D instance segmenter.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from scipy.ndimage import gaussian_filter1d

from artisg.atomic import atomic_write_bytes
from artisg.errors import InputError
from artisg.progress import progress as progress_bar
from artisg.scan.folder import ScanWriter
from artisg.sim.anchor import anchor_plate_half_side_m, scene_anchor, with_anchor_marker
from artisg.sim.records import closed_data, subtree_bodies
from artisg.sim.sensor_noise import SensorNoise, apply_color_noise, apply_depth_noise, slam_poses
from artisg.sim.sim_scene import SimScene
from robots.camera import R_MJCAM_CV, PinholeIntrinsics, intrinsics_from_mujoco

SCANNER_CAMERA = "artisg/scanner"
DEFAULT_FRAMES = 160
MAX_FRAMES = 20000
DEFAULT_WIDTH, DEFAULT_HEIGHT = 640, 480  # [px]
MIN_SIDE, MAX_SIDE = 16, 4096  # image side [px]
FOVY_DEG = 58.0  # vertical field of view, like a RealSense D435 depth camera [deg]
VISIBLE_GEOM_GROUPS = (0, 1, 2)  # groups 3-5 hold invisible helpers (edge grip strips)

EYE_HEIGHT_M = 1.60  # camera height of an average person [m]
EYE_HEIGHT_SPREAD_M = 0.07  # per-scan person height: uniform +- this [m]
HEIGHT_JITTER_M = 0.015  # slow head bob, std [m]
ROLL_JITTER_DEG = 1.5  # slow head roll, std [deg]
GAZE_JITTER_M = 0.05  # slow wander of the gaze point, std per axis [m]
JITTER_CORRELATION_M = 0.4  # walking distance over which the head jitter decorrelates [m]

PASS_DISTANCES_M = (2.2, 1.5, 0.95)  # walking passes, distance from the object fronts [m], for full-size units
PASS_SCALE_SIZE_M = 0.85  # passes come closer for objects whose median size (max of width, height) is below this [m]
PASS_SCALE_MIN = 0.65  # ... by at most this factor [-]
PASS_LEAD_DEG = (20.0, 20.0, 12.0)  # gaze ahead of the walking direction on each pass [deg]
PASS_NOD = (0.25, 0.7, 1.0)  # fraction of the objects' height span swept by the gaze on each pass
YAW_SWEEP = 0.25  # lateral gaze sweep amplitude, fraction of the distance [-]
YAW_SWEEP_PERIOD_M = 2.2  # walking distance per left-right gaze sweep [m]
NOD_PERIOD_M = 1.3  # walking distance per down-up gaze sweep [m]
END_OVERSHOOT_M = 0.6  # walk this far past the first and last object [m]
WALL_CLEARANCE_M = 0.35  # the camera stays this far inside the walls [m]
GAZE_DEPTH_M = 0.2  # gaze points lie this far behind the object fronts [m]
GAZE_HEIGHT_MARGIN_M = 0.15  # gaze stays this far inside the objects' height span [m]
FRONT_LINE_SMOOTHING_M = 0.3  # smoothing of the line through the object fronts [m]
PATH_SMOOTHING_M = 0.2  # smoothing of the walked path (rounds the turns between passes) [m]
DENSE_STEP_M = 0.01  # sampling of the path before it is resampled to frames [m]
WALK_SPEED_M_S = 0.5  # timestamps: frames are keyframes spaced along a walk at this speed [m/s]
ORBIT_RADII_FACTOR = (1.4, 1.0)  # user scenes: orbits at these multiples of the base radius [-]
ORBIT_MIN_RADIUS_M = 1.3  # [m]
ORBIT_MARGIN_M = 0.9  # base radius = objects' horizontal half-diagonal + this [m]
# The scan starts with a glance at the room's anchor marker (as each demonstration does), so that the
# graph can locate it and demonstrations register to the scan frame through it.
ANCHOR_GLANCE_FRAMES = 10  # keyframes looking at the anchor, taken from the scan's frame budget
ANCHOR_GLANCE_MIN_SCAN = 30  # shorter scans skip the glance
ANCHOR_GLANCE_DISTANCE_M = (0.8, 1.2)  # eye to marker, horizontally [m]
ANCHOR_GLANCE_ANGLE_DEG = 25.0  # off the marker normal, either side, at most [deg]
ANCHOR_GLANCE_STEP_M = 0.05  # head moves between glance keyframes [m]
ANCHOR_GLANCE_CANDIDATES = 24
MARKER_SIGHT_STANDOFF_M = 0.01  # sight lines end this far in front of the wall [m]
SEGMENTER_NOTE = ("object-instance ids stand in for a trained 3D instance segmenter's output; "
                  "in this simulated scan they come from the renderer's segmentation and are ideal")
Z = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class Walk:
    """The true camera path of a scan.

    Attributes:
        T_world_cam: (N, 4, 4) true camera poses, OpenCV camera frame.
        t: (N,) timestamps [s], increasing.
        length_m: length of the walked path [m].
    """

    T_world_cam: np.ndarray
    t: np.ndarray
    length_m: float

    def __len__(self) -> int:
        return len(self.t)


@dataclass(frozen=True)
class _Front:
    """What the walk needs of an object: its front centre (3,) [m], outward normal (2,), height span [m]."""

    centre: np.ndarray
    normal: np.ndarray
    z_lo: float
    z_hi: float
    on_floor: bool
    size_m: float


def look_at_opencv(position_world: np.ndarray, target_world: np.ndarray, roll_rad: float = 0.0) -> np.ndarray:
    """T_world_cam (4, 4) of a camera at `position_world` [m] looking at `target_world` [m], OpenCV frame,
    image x level with the floor except for a roll of `roll_rad` [rad] about the optical axis."""
    f = np.asarray(target_world, float) - np.asarray(position_world, float)
    f /= np.linalg.norm(f)
    x = np.cross(f, Z)
    if np.linalg.norm(x) < 1e-9:  # looking straight up or down: any level x
        x = np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(f, x)
    c, s = math.cos(roll_rad), math.sin(roll_rad)
    x, y = c * x + s * y, -s * x + c * y
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, f, position_world
    return T


def _smooth_noise(rng: np.random.Generator, n: int, sigma_samples: float, dims: int = 1) -> np.ndarray:
    """(n, dims) smooth Gaussian noise of unit std, correlated over about `sigma_samples` samples."""
    white = rng.standard_normal((n + int(8 * sigma_samples), dims))
    smooth = gaussian_filter1d(white, max(sigma_samples, 1e-6), axis=0, mode="wrap")[: n]
    return smooth / max(float(smooth.std()), 1e-12)


def _fronts(scene: SimScene) -> list[_Front]:
    out = []
    for p in scene.placements:
        n = p.front_normal_world[:2]
        z0 = float(p.T_world_obj[2, 3])
        out.append(_Front(p.front_center_world, n / np.linalg.norm(n), z0, z0 + float(p.size[2]),
                          p.support == "floor", float(max(p.size[1], p.size[2]))))
    return out


def _resample(polyline: np.ndarray, step: float) -> np.ndarray:
    """Points every `step` along a polyline (K, D) (distances measured on the first two columns)."""
    seg = np.linalg.norm(np.diff(polyline[:, :2], axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    q = np.linspace(0.0, arc[-1], max(int(math.ceil(arc[-1] / step)) + 1, 2))
    return np.column_stack([np.interp(q, arc, polyline[:, k]) for k in range(polyline.shape[1])])


class _FrontLine:
    """A smooth line through the fronts of the floor-standing objects, ordered left to right as seen from the
    room; arc length s = 0 at the first object. `point(s)` (2,), `normal(s)` (2,) toward the room."""

    def __init__(self, fronts: list[_Front], floor_centre: np.ndarray, extend_m: float):
        base = [f for f in fronts if f.on_floor] or fronts
        pts = np.array([f.centre[:2] for f in base])
        if len(pts) == 1:
            n = base[0].normal
            along = np.array([-n[1], n[0]])  # z x n: to the right of a person facing the object
            pts = np.array([pts[0] - 1e-3 * along, pts[0] + 1e-3 * along])
        else:
            ang = np.arctan2(pts[:, 1] - floor_centre[1], pts[:, 0] - floor_centre[0])
            order = np.argsort(-ang)  # clockwise = left to right for a viewer at the floor centre
            gaps = (ang[order] - np.roll(ang[order], -1)) % (2 * math.pi)
            start = (int(np.argmax(gaps)) + 1) % len(pts)  # cut the ring at its widest gap
            pts = pts[np.roll(order, -start)]
        pad = extend_m + 4 * FRONT_LINE_SMOOTHING_M
        head = pts[0] - pad * self._unit(pts[1] - pts[0])
        tail = pts[-1] + pad * self._unit(pts[-1] - pts[-2])
        dense = _resample(np.vstack([head, pts, tail]), DENSE_STEP_M)
        dense = gaussian_filter1d(dense, FRONT_LINE_SMOOTHING_M / DENSE_STEP_M, axis=0, mode="nearest")
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))])
        tangent = np.gradient(dense, arc, axis=0)
        tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
        normal = np.column_stack([tangent[:, 1], -tangent[:, 0]])  # t x z: toward a viewer facing the objects
        if np.mean(normal @ np.mean([f.normal for f in base], axis=0)) < 0:
            normal = -normal
        self._pts, self._normal = dense, normal
        self._arc = arc - self.project(pts[0], arc_raw=arc)
        self.s_first, self.s_last = 0.0, float(self.project(pts[-1]))

    @staticmethod
    def _unit(v: np.ndarray) -> np.ndarray:
        return v / max(float(np.linalg.norm(v)), 1e-9)

    def project(self, xy: np.ndarray, arc_raw: np.ndarray | None = None) -> float:
        """Arc length s [m] of the line point nearest `xy` (2,)."""
        arc = self._arc if arc_raw is None else arc_raw
        return float(arc[int(np.argmin(np.linalg.norm(self._pts - np.asarray(xy)[None, :2], axis=1)))])

    def point(self, s: np.ndarray) -> np.ndarray:
        return np.column_stack([np.interp(s, self._arc, self._pts[:, k]) for k in range(2)])

    def normal(self, s: np.ndarray) -> np.ndarray:
        n = np.column_stack([np.interp(s, self._arc, self._normal[:, k]) for k in range(2)])
        return n / np.linalg.norm(n, axis=1, keepdims=True)


def _height_profile(line: _FrontLine, fronts: list[_Front], s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lowest and highest extent [m] of the objects near each front-line coordinate s (K,)."""
    s_obj = np.array([line.project(f.centre[:2]) for f in fronts])
    lo, hi = np.full(len(s), np.inf), np.full(len(s), -np.inf)
    for f, so in zip(fronts, s_obj):
        near = np.abs(s - so) < 0.5
        lo[near] = np.minimum(lo[near], f.z_lo)
        hi[near] = np.maximum(hi[near], f.z_hi)
    nearest = np.argmin(np.abs(s[:, None] - s_obj[None, :]), axis=1)
    empty = ~np.isfinite(lo)
    lo[empty] = [fronts[k].z_lo for k in nearest[empty]]
    hi[empty] = [fronts[k].z_hi for k in nearest[empty]]
    sigma = 0.3 / DENSE_STEP_M
    return gaussian_filter1d(lo, sigma, mode="nearest"), gaussian_filter1d(hi, sigma, mode="nearest")


def _sample_by_arc(xy: np.ndarray, n_frames: int) -> tuple[np.ndarray, np.ndarray, float]:
    """Indices-as-floats into dense samples `xy` (K, 2) spaced evenly along the path, and their arc lengths."""
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    q = np.linspace(0.0, arc[-1], n_frames) if n_frames > 1 else np.array([0.0])
    return np.interp(q, arc, np.arange(len(xy), dtype=float)), q, float(arc[-1])


def _interp_rows(values: np.ndarray, idx: np.ndarray) -> np.ndarray:
    k = np.arange(len(values), dtype=float)
    values = values.reshape(len(values), -1)
    return np.column_stack([np.interp(idx, k, values[:, j]) for j in range(values.shape[1])])


def _head_motion(rng: np.random.Generator, n: int, eye_height_m: float):
    """Per dense sample: camera height [m] (n,), roll [rad] (n,), gaze offset [m] (n, 3)."""
    corr = JITTER_CORRELATION_M / DENSE_STEP_M
    height = eye_height_m + HEIGHT_JITTER_M * _smooth_noise(rng, n, corr)[:, 0]
    roll = math.radians(ROLL_JITTER_DEG) * _smooth_noise(rng, n, corr)[:, 0]
    gaze = GAZE_JITTER_M * _smooth_noise(rng, n, corr, dims=3)
    return height, roll, gaze


def _walk_along_fronts(scene: SimScene, n_frames: int, rng: np.random.Generator) -> Walk:
    fronts = _fronts(scene)
    bounds = np.asarray(scene.room_bounds, dtype=float)
    lo, hi = bounds[0] + WALL_CLEARANCE_M, bounds[1] - WALL_CLEARANCE_M
    line = _FrontLine(fronts, bounds.mean(axis=0), END_OVERSHOOT_M)
    s_a, s_b = line.s_first - END_OVERSHOOT_M, line.s_last + END_OVERSHOOT_M
    # Knots in (s, d, signed lead [m], nod fraction): passes alternate left-right and right-left.
    scale = float(np.clip(np.median([f.size_m for f in fronts]) / PASS_SCALE_SIZE_M, PASS_SCALE_MIN, 1.0))
    knots = []
    for k, d in enumerate(scale * np.array(PASS_DISTANCES_M)):
        start, end, direction = (s_a, s_b, 1.0) if k % 2 == 0 else (s_b, s_a, -1.0)
        lead = direction * d * math.tan(math.radians(PASS_LEAD_DEG[k]))
        knots += [(start, d, lead, PASS_NOD[k]), (end, d, lead, PASS_NOD[k])]
    dense = _resample(np.array(knots), DENSE_STEP_M)
    s, d, lead, nod = dense.T
    xy = line.point(s) + d[:, None] * line.normal(s)
    xy = np.clip(xy, lo, hi)  # stay inside the free floor (a convex box: smoothing keeps it there)
    sigma = PATH_SMOOTHING_M / DENSE_STEP_M
    xy = gaussian_filter1d(xy, sigma, axis=0, mode="nearest")
    s, d, lead, nod = (gaussian_filter1d(v, sigma, mode="nearest") for v in (s, d, lead, nod))

    eye = EYE_HEIGHT_M + float(rng.uniform(-EYE_HEIGHT_SPREAD_M, EYE_HEIGHT_SPREAD_M))
    height, roll, gaze_jitter = _head_motion(rng, len(s), eye)
    idx, arc, length = _sample_by_arc(xy, n_frames)
    s, d, lead, nod, height, roll = (_interp_rows(v, idx)[:, 0] for v in (s, d, lead, nod, height, roll))
    xy, gaze_jitter = _interp_rows(xy, idx), _interp_rows(gaze_jitter, idx)
    phase_yaw, phase_nod = rng.uniform(0, 2 * math.pi, 2)

    s_look = s + lead + YAW_SWEEP * d * np.sin(2 * math.pi * arc / YAW_SWEEP_PERIOD_M + phase_yaw)
    s_look = np.clip(s_look, line.s_first - 0.1, line.s_last + 0.1)  # past the ends, look back at the end objects
    z_lo, z_hi = _height_profile(line, fronts, s_look)
    zc = (z_lo + z_hi) / 2
    zr = np.maximum((z_hi - z_lo) / 2 - GAZE_HEIGHT_MARGIN_M, 0.0)
    z_look = zc + nod * zr * np.sin(2 * math.pi * arc / NOD_PERIOD_M + phase_nod)
    target_xy = line.point(s_look) - GAZE_DEPTH_M * line.normal(s_look)
    targets = np.column_stack([target_xy, z_look]) + gaze_jitter
    positions = np.column_stack([xy, height])
    T = np.array([look_at_opencv(p, q, r) for p, q, r in zip(positions, targets, roll)])
    return Walk(T, arc / WALK_SPEED_M_S, length)


def _object_boxes(model: mujoco.MjModel, data: mujoco.MjData, scene: SimScene) -> np.ndarray:
    """(2, 3) world AABB [m] of all recorded objects' visible geoms."""
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for rec in scene.records:
        bodies = set(subtree_bodies(model, model.body(rec.body).id))
        for g in range(model.ngeom):
            if model.geom_bodyid[g] not in bodies or model.geom_group[g] not in VISIBLE_GEOM_GROUPS:
                continue
            centre, half = model.geom_aabb[g, :3], model.geom_aabb[g, 3:]
            R = data.geom_xmat[g].reshape(3, 3)
            c = data.geom_xpos[g] + R @ centre
            h = np.abs(R) @ half
            lo, hi = np.minimum(lo, c - h), np.maximum(hi, c + h)
    if not np.all(np.isfinite(lo)):
        raise InputError(f"scene {scene.name!r} has no visible object geoms to scan")
    return np.array([lo, hi])


def _orbit(scene: SimScene, n_frames: int, rng: np.random.Generator) -> Walk:
    """User scenes (no placements or free-floor bounds): orbits around the objects at two radii."""
    model = scene.model
    box = _object_boxes(model, scene.make_data(), scene)
    centre = box.mean(axis=0)
    base = max(ORBIT_MIN_RADIUS_M, float(np.linalg.norm(box[1, :2] - box[0, :2])) / 2 + ORBIT_MARGIN_M)
    start = float(rng.uniform(0, 2 * math.pi))
    knots = []
    for k, f in enumerate(ORBIT_RADII_FACTOR):
        a = start + np.linspace(0, 2 * math.pi, 721) * (1 if k % 2 == 0 else -1)
        knots.append(np.column_stack([centre[0] + f * base * np.cos(a), centre[1] + f * base * np.sin(a)]))
    dense = _resample(np.vstack(knots), DENSE_STEP_M)
    dense = gaussian_filter1d(dense, PATH_SMOOTHING_M / DENSE_STEP_M, axis=0, mode="nearest")
    eye = EYE_HEIGHT_M + float(rng.uniform(-EYE_HEIGHT_SPREAD_M, EYE_HEIGHT_SPREAD_M))
    height, roll, gaze_jitter = _head_motion(rng, len(dense), eye)
    idx, arc, length = _sample_by_arc(dense, n_frames)
    xy, height, roll, gaze_jitter = (_interp_rows(v, idx) for v in (dense, height, roll, gaze_jitter))
    span = max((box[1, 2] - box[0, 2]) / 2 - GAZE_HEIGHT_MARGIN_M, 0.0)
    z_look = centre[2] + span * np.sin(2 * math.pi * arc / NOD_PERIOD_M + float(rng.uniform(0, 2 * math.pi)))
    targets = np.column_stack([np.repeat(centre[None, :2], len(arc), axis=0), z_look]) + gaze_jitter
    positions = np.column_stack([xy, height[:, 0]])
    T = np.array([look_at_opencv(p, q, r) for p, q, r in zip(positions, targets, roll[:, 0])])
    return Walk(T, arc / WALK_SPEED_M_S, length)


def plan_anchor_glance(scene: SimScene, T_world_anchor: np.ndarray, n_frames: int,
                       rng: np.random.Generator, half_side_m: float = 0.0) -> np.ndarray | None:
    """True camera poses (n_frames, 4, 4) of a person standing in front of the anchor marker and looking at
    it, or None when no candidate viewpoint sees the whole marker (its centre and the corners of a square
    `half_side_m` [m] about it, checked by ray casting)."""
    model = scene.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    centre, normal = T_world_anchor[:3, 3], T_world_anchor[:3, 2]
    n_xy = normal[:2] / max(np.linalg.norm(normal[:2]), 1e-9)
    side = np.array([-n_xy[1], n_xy[0]])
    for _ in range(ANCHOR_GLANCE_CANDIDATES):
        dist = rng.uniform(*ANCHOR_GLANCE_DISTANCE_M)
        angle = math.radians(rng.uniform(-ANCHOR_GLANCE_ANGLE_DEG, ANCHOR_GLANCE_ANGLE_DEG))
        xy = centre[:2] + dist * (math.cos(angle) * n_xy + math.sin(angle) * side)
        eye = np.r_[xy, EYE_HEIGHT_M + rng.uniform(-EYE_HEIGHT_SPREAD_M, EYE_HEIGHT_SPREAD_M)]
        eyes = eye + np.cumsum(rng.normal(0.0, ANCHOR_GLANCE_STEP_M / 2, (n_frames, 3)), axis=0) * [1, 1, 0.3]
        if all(marker_in_sight(model, data, T_world_anchor, half_side_m, e) for e in eyes):
            return np.array([look_at_opencv(e, centre + rng.normal(0.0, 0.02, 3),
                                            math.radians(rng.normal(0.0, ROLL_JITTER_DEG))) for e in eyes])
    return None


def marker_in_sight(model, data, T_world_marker: np.ndarray, half_side_m: float, eye: np.ndarray) -> bool:
    """A wall marker (centre at T_world_marker, z out of the wall) is wholly in sight from `eye` [m]:
    clear lines of sight to its centre and to the four corners of the square `half_side_m` [m] about it,
    each taken MARKER_SIGHT_STANDOFF_M in front of the wall. A marker with a hidden corner is still
    detected, but its corners are then wrong."""
    T = np.asarray(T_world_marker, dtype=float)
    x, y, z = T[:3, 0], T[:3, 1], T[:3, 2]
    offsets = [(0.0, 0.0)] + ([(sx, sy) for sx in (-1.0, 1.0) for sy in (-1.0, 1.0)] if half_side_m > 0 else [])
    return all(clear_line_of_sight(model, data, T[:3, 3] + half_side_m * (sx * x + sy * y)
                                   + MARKER_SIGHT_STANDOFF_M * z, eye) for sx, sy in offsets)


def clear_line_of_sight(model, data, a: np.ndarray, b: np.ndarray) -> bool:
    """No visible geometry between points a and b [m] (and b not inside a room wall)."""
    v = b - a
    length = float(np.linalg.norm(v))
    geomid = np.zeros(1, np.int32)
    groups = np.array([int(g in VISIBLE_GEOM_GROUPS) for g in range(6)], np.uint8)
    hit = mujoco.mj_ray(model, data, a, v / length, groups, 1, -1, geomid)
    return hit < 0 or hit > length


def _prepend(glance: np.ndarray, walk: Walk) -> Walk:
    """`walk` preceded by the glance keyframes; the walk from the anchor to the scan's start is not filmed."""
    gap = float(np.linalg.norm(walk.T_world_cam[0, :3, 3] - glance[-1, :3, 3]))
    steps = np.linalg.norm(np.diff(glance[:, :3, 3], axis=0), axis=1)
    t_glance = np.concatenate([[0.0], np.cumsum(np.maximum(steps, 0.05) / WALK_SPEED_M_S)])
    t0 = t_glance[-1] + max(gap, 0.1) / WALK_SPEED_M_S
    return Walk(np.concatenate([glance, walk.T_world_cam]), np.concatenate([t_glance, t0 + walk.t - walk.t[0]]),
                walk.length_m + gap + float(steps.sum()))


def _check_frames(n_frames) -> int:
    if isinstance(n_frames, bool) or not isinstance(n_frames, (int, np.integer)) or not 1 <= n_frames <= MAX_FRAMES:
        raise InputError(f"number of frames must be an integer in 1..{MAX_FRAMES}, got {n_frames!r}")
    return int(n_frames)


def plan_walk(scene: SimScene, n_frames: int, rng: np.random.Generator) -> Walk:
    """The true camera path of a person scanning `scene` with a head-mounted camera, `n_frames` keyframes.

    Built-in scenes: three passes along the object fronts (2.2 m left to right, 1.5 m back,
    0.95 m left to right again; down to 0.65 times closer for small objects), walking 0.6 m
    past the end objects, the gaze leading the walk and sweeping left-right and down-up over
    the objects' height span (counters, wall cabinets).
    User scenes without placements: two orbits around the objects.
    """
    n_frames = _check_frames(n_frames)
    if scene.placements and scene.room_bounds is not None:
        return _walk_along_fronts(scene, n_frames, rng)
    return _orbit(scene, n_frames, rng)


class ScanRenderer:
    """One reused mujoco.Renderer drawing RGB, true depth and object-instance ids from a freely posed camera.

    Renders a private copy of the scene with every object closed. Hidden geom groups
    (3-5) and all sites are not drawn. Instance ids are 1..N in the order of
    `scene.truth.objects`, naming whole objects (an element's pixels carry its object's
    id); room, counters and walls are 0. Use as a context manager.

    Attributes:
        intrinsics: pinhole intrinsics of the rendered images.
        instance_labels: instance id -> object label.
    """

    def __init__(self, scene: SimScene, width: int = DEFAULT_WIDTH, height: int = DEFAULT_HEIGHT,
                 fovy_deg: float = FOVY_DEG, shadows: bool = False):
        for name, value in (("width", width), ("height", height)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not MIN_SIDE <= value <= MAX_SIDE:
                raise InputError(f"image {name} must be an integer in {MIN_SIDE}..{MAX_SIDE} px, got {value!r}")
        if not 1.0 <= fovy_deg <= 170.0:
            raise InputError(f"vertical field of view must be in 1..170 deg, got {fovy_deg}")
        spec = scene.spec.copy()
        spec.worldbody.add_camera(name=SCANNER_CAMERA, fovy=float(fovy_deg))
        model = spec.compile()
        model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), int(width))
        model.vis.global_.offheight = max(int(model.vis.global_.offheight), int(height))
        self.model = model
        self._data = closed_data(model, scene.records)
        self._cam = model.camera(SCANNER_CAMERA).id
        self.intrinsics: PinholeIntrinsics = intrinsics_from_mujoco(model, SCANNER_CAMERA, int(width), int(height))
        self._far_m = float(model.vis.map.zfar * model.stat.extent)
        self._option = mujoco.MjvOption()
        self._option.geomgroup[:] = [int(g in VISIBLE_GEOM_GROUPS) for g in range(len(self._option.geomgroup))]
        self._option.sitegroup[:] = 0
        lut = np.zeros(model.ngeom + 1, np.int32)  # index ngeom: anything that is not a geom
        self.instance_labels: dict[int, str] = {}
        for k, obj in enumerate(scene.truth.objects, start=1):
            bodies = subtree_bodies(model, model.body(obj.body_name).id)
            lut[:-1][np.isin(model.geom_bodyid, bodies)] = k
            self.instance_labels[k] = obj.label
        self._lut = lut
        self._renderer = mujoco.Renderer(model, height=int(height), width=int(width))
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = bool(shadows)
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = bool(shadows)

    def render(self, T_world_cam: np.ndarray, instances: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """RGB (H, W, 3) uint8, true planar depth [m] (H, W) float32 (NaN = nothing hit), instance ids (H, W) int32
        (None with ``instances=False``: one render pass fewer)."""
        # mjv_updateScene reads the camera pose from data.cam_xpos/cam_xmat: set them directly (no mj_forward).
        self._data.cam_xpos[self._cam] = T_world_cam[:3, 3]
        self._data.cam_xmat[self._cam] = (T_world_cam[:3, :3] @ R_MJCAM_CV).reshape(-1)
        r = self._renderer
        r.update_scene(self._data, camera=self._cam, scene_option=self._option)
        rgb = r.render().copy()
        r.enable_depth_rendering()
        try:
            depth = r.render().copy()
        finally:
            r.disable_depth_rendering()
        depth[depth >= 0.999 * self._far_m] = np.nan
        if not instances:
            return rgb, depth, None
        r.enable_segmentation_rendering()
        try:
            seg = r.render()
        finally:
            r.disable_segmentation_rendering()
        is_geom = (seg[:, :, 1] == int(mujoco.mjtObj.mjOBJ_GEOM)) & (seg[:, :, 0] >= 0)
        instances = self._lut[np.where(is_geom, seg[:, :, 0], self.model.ngeom)]
        return rgb, depth, instances

    def close(self) -> None:
        self._renderer.close()

    def __enter__(self) -> "ScanRenderer":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()


def _check_truth_path(truth_path, out_dir: Path) -> Path | None:
    if truth_path is None:
        return None
    p = Path(truth_path)
    if p.resolve().is_relative_to(out_dir.resolve()):
        raise InputError(f"truth file {p} must lie outside the scan folder {out_dir}: "
                         "the scan holds sensor data only")
    if not p.parent.is_dir():
        raise InputError(f"truth file folder {p.parent} does not exist")
    return p


def scan_scene(scene: SimScene, out_dir: str | os.PathLike, *, n_frames: int = DEFAULT_FRAMES,
               noise: SensorNoise = SensorNoise.default(), rng: np.random.Generator, with_instances: bool = True,
               progress: bool = True, width: int = DEFAULT_WIDTH, height: int = DEFAULT_HEIGHT,
               truth_path: str | os.PathLike | None = None) -> Path:
    """Scan `scene` along `plan_walk` and write the scan folder `out_dir` all-or-nothing; returns its path.

    Rendering uses the true poses; scan.json gets the SLAM poses (`slam_poses`), depth and
    colour carry `noise`. `rng` seeds everything (path, depth, colour, pose noise drawn from
    separate child streams, so the path does not depend on `noise`). With `truth_path`, the
    true poses go to that JSON file, which must lie outside `out_dir` (for evaluators).
    Nothing is left at `out_dir` if rendering fails or is interrupted.
    """
    n_frames = _check_frames(n_frames)
    if not isinstance(noise, SensorNoise):
        raise InputError(f"noise must be a SensorNoise, got {type(noise).__name__}")
    out_dir = Path(out_dir)
    truth_file = _check_truth_path(truth_path, out_dir)
    rng_walk, rng_depth, rng_color, rng_pose, rng_glance = rng.spawn(5)
    # The room's anchor marker is printed on its plate, as in the demonstrations (the scan sees, not knows, it).
    anchor = scene_anchor(scene) if scene.anchor_pose_world is not None else None
    glance = None
    if anchor is not None and n_frames >= ANCHOR_GLANCE_MIN_SCAN:
        glance = plan_anchor_glance(scene, anchor.T_world_anchor, ANCHOR_GLANCE_FRAMES, rng_glance,
                                    anchor_plate_half_side_m(anchor))
    walk = plan_walk(scene, n_frames - (0 if glance is None else len(glance)), rng_walk)
    if glance is not None:
        walk = _prepend(glance, walk)
    T_reported = slam_poses(walk.T_world_cam, noise, rng_pose)
    source = {"generator": "artisg scan (MuJoCo simulation)", "scene": scene.name, "seed": scene.seed,
              "camera": f"head-mounted RGB-D, fovy {FOVY_DEG} deg", "noise": noise.as_dict(),
              "poses": "SLAM estimate (noisy)", "instances": SEGMENTER_NOTE if with_instances else None}
    world = scene if anchor is None else with_anchor_marker(scene, anchor)
    with ScanRenderer(world, width, height) as renderer, \
            ScanWriter(out_dir, renderer.intrinsics, with_instances=with_instances, source=source,
                       anchor=None if anchor is None else anchor.marker) as writer:
        if with_instances:
            writer.instance_labels = dict(renderer.instance_labels)
        for i in progress_bar(range(n_frames), total=n_frames, label="scan", enabled=progress):
            rgb, depth, instances = renderer.render(walk.T_world_cam[i])
            writer.add(apply_color_noise(rgb, noise, rng_color),
                       apply_depth_noise(depth, renderer.intrinsics, noise, rng_depth),
                       T_reported[i], float(walk.t[i]), instances if with_instances else None)
    if truth_file is not None:
        doc = {"format": "artisg-scan-truth", "version": 1, "scan": str(out_dir), "scene": scene.name,
               "seed": scene.seed, "camera_convention": "opencv (x right, y down, z forward)",
               "frames": [{"t": float(t), "T_world_cam": T.reshape(-1).tolist()}
                          for t, T in zip(walk.t, walk.T_world_cam)]}
        atomic_write_bytes(truth_file, (json.dumps(doc, indent=1) + "\n").encode())
    return out_dir
