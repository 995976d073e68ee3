"""The scene's collision world: an occupancy voxel grid carved from a posed depth scan, with its signed distance field.

Frames: everything is in the world frame of the scan (z up, floor at z = 0, docs/executor_planning.md).
Voxel (i, j, k) spans ``origin_m + voxel_size_m * [i, i+1) x [j, j+1) x [k, k+1)``; its centre is at
``origin_m + voxel_size_m * (ijk + 0.5)``. See docs/collision_world.md.

Perception side only: reads the Scan (depth, camera poses, intrinsics), never simulator state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from artisg.errors import InputError
from artisg.graph.fusion import pixel_rays
from artisg.memory.collision_world import (MAX_SIDE_VOXELS, MAX_VOXELS, MIN_SIDE_VOXELS, VOXEL_SIZE_RANGE_M,
                                           CollisionWorld, VoxelState, obstacle_mask, signed_distance)
from artisg.scan import Scan
from robots.camera import PinholeIntrinsics

__all__ = ["CollisionWorld", "CollisionWorldParams", "VoxelState", "build_collision_world", "obstacle_mask",
           "signed_distance"]

# The world frame's floor (docs/executor_planning.md): everything below it is solid.
FLOOR_Z_M = 0.0
# Samples along a ray are this many voxels apart: a ray can skip the corner of a voxel it grazes, but the
# many overlapping rays of a scan fill such gaps, and halving it doubles the carving time.
RAY_STEP_VOXELS = 1.0
# Rays carved together: enough to amortise numpy's per-call cost, few enough that similar lengths share a chunk.
RAYS_PER_CHUNK = 512
# A closing of more iterations than this would fill doorways and the space under tables, not gaps between rays.
MAX_GAP_FILL_ITERATIONS = 4


@dataclass(frozen=True)
class CollisionWorldParams:
    """How a scan is carved into a collision world.

    Attributes:
        voxel_size_m: voxel edge [m]; 2 cm keeps a kitchen's grid to a few million voxels and a distance
            error under a voxel.
        max_range_m: readings with planar depth beyond this are not hits (depth noise grows with z^2); their
            rays carve free space only up to this planar depth [m].
        pixel_stride: every stride-th pixel (both axes) of each depth image casts a ray; the time budget sets
            it (a 160-frame 640x480 scan at stride 8 is ~770k rays).
        min_hits: a voxel is occupied when at least this many readings ended in it (a lone noisy reading or a
            flying pixel at an edge does not make an obstacle; what it leaves unknown still counts as one when
            `unknown_is_occupied`).
        margin_m: the grid spans the cameras and every carved ray and reading, plus this on every side [m].
        unknown_is_occupied: unknown voxels (never seen) are obstacles for the distance field, as MoveIt's
            octomap treats them: the planner must not drive into what the scan never looked at.
        floor_is_occupied: voxels below the floor (z < FLOOR_Z_M) are occupied.
        gap_fill_iterations: unknown voxels inside a morphological closing of the free space (6-connected, this
            many iterations) become free: strided rays fan apart (8 pixels at 2 m are 3 cm, more than a voxel), and
            the unknown voxels left between them would make every base in front of a 30-frame scan's furniture
            look blocked. A closing fills holes and gaps; it leaves flat and convex free boundaries as they are,
            so it does not eat into what lies behind a surface. 0: none.
    """

    voxel_size_m: float = 0.02
    max_range_m: float = 3.5
    pixel_stride: int = 8
    min_hits: int = 2
    margin_m: float = 0.1
    unknown_is_occupied: bool = True
    floor_is_occupied: bool = True
    gap_fill_iterations: int = 1

    def __post_init__(self):
        lo, hi = VOXEL_SIZE_RANGE_M
        if not (isinstance(self.voxel_size_m, (int, float)) and lo <= self.voxel_size_m <= hi):
            raise InputError(f"CollisionWorldParams.voxel_size_m must be in [{lo}, {hi}] [m], "
                             f"got {self.voxel_size_m!r}")
        for name in ("max_range_m", "margin_m"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise InputError(f"CollisionWorldParams.{name} must be a finite number >= 0 [m], got {value!r}")
        if not self.max_range_m > 0:
            raise InputError(f"CollisionWorldParams.max_range_m must be > 0 [m], got {self.max_range_m!r}")
        if (isinstance(self.gap_fill_iterations, bool) or not isinstance(self.gap_fill_iterations, (int, np.integer))
                or not 0 <= self.gap_fill_iterations <= MAX_GAP_FILL_ITERATIONS):
            raise InputError(f"CollisionWorldParams.gap_fill_iterations must be an integer in [0, "
                             f"{MAX_GAP_FILL_ITERATIONS}], got {self.gap_fill_iterations!r}")
        for name in ("pixel_stride", "min_hits"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise InputError(f"CollisionWorldParams.{name} must be an integer >= 1, got {value!r}")
        for name in ("unknown_is_occupied", "floor_is_occupied"):
            if not isinstance(getattr(self, name), bool):
                raise InputError(f"CollisionWorldParams.{name} must be True or False, got {getattr(self, name)!r}")


# ----------------------------------------------------------------------------------------- building

def build_collision_world(scan: Scan, params: CollisionWorldParams = CollisionWorldParams()) -> CollisionWorld:
    """Carve the collision world of a scan: every surface seen, objects or not.

    1. Read each frame's depth at `pixel_stride` (`_strided_depths`).
    2. Bound the grid: the cameras, the readings and the carved rays, plus `margin_m`, the floor level on
       a voxel face (`_grid_bounds`).
    3. Cast each pixel's ray: voxels it passes up to a voxel before its reading are FREE; voxels with at least
       `min_hits` readings are OCCUPIED (they win over free); the rest (behind surfaces, never in view) stay
       UNKNOWN; below the floor is OCCUPIED; UNKNOWN voxels in the gaps between the rays' free space become
       FREE (`fill_gaps`, `gap_fill_iterations`) (`_carve`).
    4. The signed distance field of the obstacles (`signed_distance`).

    Args:
        scan: a loaded scan (depth [m], T_world_cam, intrinsics).
        params: the carving parameters.

    Returns:
        The CollisionWorld in the scan's world frame.

    Raises:
        InputError: the scan gives no depth reading, or its readings span more than MAX_VOXELS voxels.
    """
    rays_cam, depths = _strided_depths(scan, params.pixel_stride)
    poses = np.stack([f.T_world_cam for f in scan.frames])
    origin, shape = _grid_bounds(rays_cam, depths, poses, params)
    states = _carve(rays_cam, depths, poses, origin, shape, params)
    return CollisionWorld.from_states(origin, params.voxel_size_m, states, params.unknown_is_occupied)


def _strided_depths(scan: Scan, stride: int) -> tuple[np.ndarray, list[np.ndarray]]:
    """Camera rays (M, 3) float32 (z = 1, OpenCV frame) of the strided pixels and each frame's planar depth at
    them (M,) float32 [m], NaN where there was no reading."""
    K = scan.intrinsics
    s = int(stride)
    K_small = PinholeIntrinsics(len(range(0, K.width, s)), len(range(0, K.height, s)), K.fx / s, K.fy / s,
                                K.cx / s, K.cy / s)
    rays = pixel_rays(K_small).reshape(-1, 3)
    depths = [np.ascontiguousarray(f.depth_m()[::s, ::s]).reshape(-1) for f in scan.frames]
    return rays, depths


def _ray_ends(rays_cam: np.ndarray, depth: np.ndarray, params: CollisionWorldParams):
    """Per ray (M,): whether its reading is a hit, and how far [m] (Euclidean, from the camera) it carves."""
    valid = np.isfinite(depth) & (depth > 0)
    hit = valid & (depth <= params.max_range_m)
    norm = np.linalg.norm(rays_cam, axis=1)
    carve = np.where(hit, depth * norm - params.voxel_size_m, params.max_range_m * norm)
    return hit, np.where(valid, np.maximum(carve, 0.0), 0.0)


def _grid_bounds(rays_cam, depths, poses, params: CollisionWorldParams) -> tuple[np.ndarray, tuple[int, int, int]]:
    """Origin [m] (3,) and shape of a grid that holds every camera, reading and carved ray with `margin_m` to
    spare, its z faces on the floor level (and below it by the margin when the floor is occupied)."""
    lo = poses[:, :3, 3].min(axis=0)
    hi = poses[:, :3, 3].max(axis=0)
    n_hits = 0
    unit = rays_cam / np.linalg.norm(rays_cam, axis=1, keepdims=True)
    for depth, T in zip(depths, poses):
        hit, carve = _ray_ends(rays_cam, depth, params)
        n_hits += int(hit.sum())
        reach = np.where(hit, carve + params.voxel_size_m, carve)
        keep = reach > 0
        if keep.any():
            ends = (unit[keep] * reach[keep, None]) @ T[:3, :3].T + T[:3, 3]
            lo = np.minimum(lo, ends.min(axis=0))
            hi = np.maximum(hi, ends.max(axis=0))
    if n_hits == 0:
        raise InputError(f"the scan gives no depth reading within {params.max_range_m} m in its {len(depths)} "
                         "frames; a collision world needs at least one")
    vs = params.voxel_size_m
    lo, hi = lo - params.margin_m, hi + params.margin_m
    if params.floor_is_occupied:
        lo[2] = min(lo[2], FLOOR_Z_M - max(params.margin_m, vs))
    # Snap z so that the floor lies on a voxel face, x and y onto the voxel lattice through the world origin.
    origin = np.floor(lo / vs) * vs
    origin[2] = FLOOR_Z_M + math.floor((lo[2] - FLOOR_Z_M) / vs) * vs
    shape = np.maximum(np.floor((hi - origin) / vs).astype(np.int64) + 1, MIN_SIDE_VOXELS)  # hi lies inside
    if shape.prod() > MAX_VOXELS or shape.max() > MAX_SIDE_VOXELS:
        raise InputError(f"the scan spans {np.round(hi - lo, 2).tolist()} m: {shape.tolist()} voxels of {vs} m, more "
                         f"than {MAX_VOXELS} (or {MAX_SIDE_VOXELS} a side); use larger voxels or a smaller max_range_m")
    return origin, tuple(int(n) for n in shape)


def _carve(rays_cam, depths, poses, origin, shape, params: CollisionWorldParams) -> np.ndarray:
    """State grid (nx, ny, nz) uint8 of the rays (see build_collision_world, step 3)."""
    vs = params.voxel_size_m
    n = int(np.prod(shape))
    strides = np.array([shape[1] * shape[2], shape[2], 1], np.int64)
    free = np.zeros(n, bool)
    hits = []
    unit = (rays_cam / np.linalg.norm(rays_cam, axis=1, keepdims=True)).astype(np.float32)
    for depth, T in zip(depths, poses):
        hit, carve = _ray_ends(rays_cam, depth, params)
        # Hits: the voxel of each reading.
        R, t = T[:3, :3], T[:3, 3]
        ends = (unit[hit] * (depth[hit] * np.linalg.norm(rays_cam[hit], axis=1))[:, None]) @ R.T + t
        hits.append(np.floor((ends - origin) / vs).astype(np.int64) @ strides)
        # Free: samples every RAY_STEP_VOXELS along each ray, in voxel units.
        go = carve > 0
        if not go.any():
            continue
        length = (carve[go] / vs).astype(np.float32)  # [voxels]
        dirs = (unit[go] @ R.T.astype(np.float32))  # (m, 3) world
        start = ((t - origin) / vs).astype(np.float32)
        order = np.argsort(length)  # chunks of similar length waste few samples past their rays' ends
        for chunk in np.array_split(order, max(1, len(order) // RAYS_PER_CHUNK)):
            free[_sample_indices(start, dirs[chunk], length[chunk], strides)] = True
    counts = np.bincount(np.concatenate(hits), minlength=n)
    states = np.where(free, np.uint8(VoxelState.FREE), np.uint8(VoxelState.UNKNOWN))
    states[counts >= params.min_hits] = VoxelState.OCCUPIED
    states = states.reshape(shape)
    if params.floor_is_occupied:
        below = int(round((FLOOR_Z_M - origin[2]) / vs))  # the floor lies on this voxel face
        states[:, :, :max(below, 0)] = VoxelState.OCCUPIED
    if params.gap_fill_iterations:
        states[fill_gaps(states, params.gap_fill_iterations)] = VoxelState.FREE
    return states


def fill_gaps(states: np.ndarray, iterations: int) -> np.ndarray:
    """(nx, ny, nz) bool: the UNKNOWN voxels inside the closing (6-connected, `iterations`) of the FREE ones."""
    from scipy import ndimage

    free = states == VoxelState.FREE
    closed = ndimage.binary_closing(free, structure=ndimage.generate_binary_structure(3, 1), iterations=iterations)
    return closed & (states == VoxelState.UNKNOWN)


def _sample_indices(start: np.ndarray, dirs: np.ndarray, length: np.ndarray, strides: np.ndarray) -> np.ndarray:
    """Flat voxel indices (m * S,) int32 of samples every RAY_STEP_VOXELS along m rays from `start` (3,) along unit
    `dirs` (m, 3) for `length` (m,) [voxels]; samples past a ray's end collapse onto it, so that its last voxel
    is always carved. int32 halves the memory traffic (MAX_VOXELS < 2^31); coordinates are >= 0 inside the
    grid, so truncation floors."""
    k = np.minimum(np.arange(0, float(length.max()) + RAY_STEP_VOXELS, RAY_STEP_VOXELS, dtype=np.float32)[None, :],
                   length[:, None])
    idx = np.zeros(k.shape, np.int32)
    for axis in range(3):
        coord = (start[axis] + dirs[:, axis, None] * k).astype(np.int32)
        if strides[axis] != 1:
            coord *= np.int32(strides[axis])
        idx += coord
    return idx.reshape(-1)
