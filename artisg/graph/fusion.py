"""Back-projection of posed depth images and voxel fusion into one scene point cloud."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from artisg.errors import InputError
from robots.camera import PinholeIntrinsics

# Integer voxel coordinates are packed into one int64 key, 21 bits per axis, offset so
# that negative coordinates stay positive: +-10 km at 1 cm voxels.
_KEY_BITS = 21
_KEY_OFFSET = 1 << (_KEY_BITS - 1)


def pixel_rays(intrinsics: PinholeIntrinsics) -> np.ndarray:
    """Rays (H, W, 3) float32 with z = 1 in the OpenCV camera frame: point = depth * ray."""
    u = (np.arange(intrinsics.width, dtype=np.float32) - intrinsics.cx) / intrinsics.fx
    v = (np.arange(intrinsics.height, dtype=np.float32) - intrinsics.cy) / intrinsics.fy
    rays = np.ones((intrinsics.height, intrinsics.width, 3), np.float32)
    rays[:, :, 0] = u[None, :]
    rays[:, :, 1] = v[:, None]
    return rays


def backproject(depth_m: np.ndarray, rays: np.ndarray, T_world_cam: np.ndarray,
                mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """World points of the valid pixels of a planar depth image.

    Args:
        depth_m: planar depth [m], (H, W); NaN = no reading.
        rays: `pixel_rays` of the camera (or a slice of them matching `depth_m`), (H, W, 3).
        T_world_cam: camera pose (4, 4), OpenCV camera frame.
        mask: optional (H, W) bool; only these pixels are used.

    Returns:
        points_world (N, 3) float32 [m] and their flat pixel indices (N,) into the (H, W) image.
    """
    valid = np.isfinite(depth_m) & (depth_m > 0)
    if mask is not None:
        valid &= mask
    flat = np.flatnonzero(valid)
    z = depth_m.reshape(-1)[flat].astype(np.float32)
    points_cam = rays.reshape(-1, 3)[flat] * z[:, None]
    R = T_world_cam[:3, :3].astype(np.float32)
    t = T_world_cam[:3, 3].astype(np.float32)
    return points_cam @ R.T + t, flat


def voxel_keys(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """One int64 key per point (N,) naming the voxel of edge `voxel_m` [m] that holds it."""
    ijk = np.floor(np.asarray(points, dtype=np.float64) / voxel_m).astype(np.int64) + _KEY_OFFSET
    return (ijk[:, 0] << (2 * _KEY_BITS)) | (ijk[:, 1] << _KEY_BITS) | ijk[:, 2]


def voxel_downsample(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """Centroid of the points in each occupied voxel, (M, 3) float32, sorted by voxel key."""
    points = np.asarray(points, dtype=np.float32)
    if len(points) == 0:
        return points.reshape(0, 3)
    _, inverse, counts = np.unique(voxel_keys(points, voxel_m), return_inverse=True, return_counts=True)
    out = np.empty((len(counts), 3), np.float64)
    for axis in range(3):
        out[:, axis] = np.bincount(inverse, weights=points[:, axis], minlength=len(counts))
    return (out / counts[:, None]).astype(np.float32)


@dataclass(frozen=True)
class SceneCloud:
    """A scan fused into voxels.

    Attributes:
        points_world: voxel centroids [m], (N, 3) float32.
        instance_ids: per voxel, the instance id most of its points had (0 = none or the scan
            has no instance images), (N,) int32.
        n_hits: number of back-projected pixels that fell into each voxel, (N,) int32.
        n_edge_hits: how many of them bordered a thin depth gap in their image (see
            depth_gap_borders), (N,) int32 (all 0 unless the frames were added with edge flags).
        voxel_m: voxel edge [m].
    """

    points_world: np.ndarray
    instance_ids: np.ndarray
    n_hits: np.ndarray
    n_edge_hits: np.ndarray
    voxel_m: float

    @property
    def edge_ratio(self) -> np.ndarray:
        """Share of each voxel's hits that bordered a thin depth gap, (N,) float32."""
        return (self.n_edge_hits / np.maximum(self.n_hits, 1)).astype(np.float32)

    def __len__(self) -> int:
        return len(self.points_world)


# Fusion packs (voxel, instance id) into one int64: 15 bits per voxel axis (+-164 m at 1 cm, any room), and
# the 16 bits of an instance image's id (15 bits refused the ids 32768..65535 the scan format allows).
_PACK_AXIS_BITS = 15
_PACK_ID_BITS = 16
MAX_INSTANCE_ID = (1 << _PACK_ID_BITS) - 1


def _pack(points: np.ndarray, ids: np.ndarray, voxel_m: float) -> np.ndarray:
    """(N,) int64 keys of (voxel, id); raises InputError if the points span too many voxels or an id is too large."""
    ijk = np.floor(np.asarray(points, dtype=np.float64) / voxel_m).astype(np.int64)
    half = 1 << (_PACK_AXIS_BITS - 1)
    if len(ijk) and (ijk.min() < -half or ijk.max() >= half):
        raise InputError(f"points reach {np.abs(points).max():.1f} m from the origin; fusion at {voxel_m} m voxels "
                         f"covers +-{half * voxel_m:.0f} m")
    if len(ids) and (ids.min() < 0 or ids.max() > MAX_INSTANCE_ID):
        raise InputError(f"instance ids must lie in 0..{MAX_INSTANCE_ID}, got {ids.min()}..{ids.max()}")
    ijk += half
    voxel = (ijk[:, 0] << (2 * _PACK_AXIS_BITS)) | (ijk[:, 1] << _PACK_AXIS_BITS) | ijk[:, 2]
    return (voxel << _PACK_ID_BITS) | ids


def _reduce(keys: np.ndarray, counts: np.ndarray, sums: np.ndarray):
    """Sum counts (N,) and the columns of sums (N, C) per distinct key; keys come back sorted."""
    uniq, inverse = np.unique(keys, return_inverse=True)
    inverse = inverse.reshape(-1)
    total = np.bincount(inverse, weights=counts, minlength=len(uniq))
    out = np.empty((len(uniq), sums.shape[1]), np.float64)
    for col in range(sums.shape[1]):
        out[:, col] = np.bincount(inverse, weights=sums[:, col], minlength=len(uniq))
    return uniq, total, out


class VoxelFuser:
    """Accumulates back-projected frames into voxels; `finish()` gives the SceneCloud.

    Each frame is reduced to its own (voxel, instance id) pairs first, so memory grows
    with the number of (voxel, frame) pairs, not with the number of pixels.
    """

    def __init__(self, voxel_m: float):
        self.voxel_m = float(voxel_m)
        self._parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def add(self, points_world: np.ndarray, instance_ids: np.ndarray | None = None,
            at_edge: np.ndarray | None = None) -> None:
        """Add one frame's points (N, 3) [m], their instance ids (N,) (None: no instances) and
        whether each bordered a depth gap (N,) bool (None: none did)."""
        if len(points_world) == 0:
            return
        ids = np.zeros(len(points_world), np.int64) if instance_ids is None else np.asarray(instance_ids, np.int64)
        keys = _pack(points_world, ids, self.voxel_m)
        cols = np.empty((len(keys), 4), np.float64)
        cols[:, :3] = points_world
        cols[:, 3] = 0.0 if at_edge is None else at_edge
        self._parts.append(_reduce(keys, np.ones(len(keys)), cols))

    def finish(self) -> SceneCloud:
        """The fused cloud: one point per voxel at the centroid of all its hits, with its majority id."""
        if not self._parts:
            empty = np.zeros(0, np.int32)
            return SceneCloud(np.zeros((0, 3), np.float32), empty, empty, empty, self.voxel_m)
        keys, counts, sums = _reduce(*(np.concatenate([p[i] for p in self._parts]) for i in range(3)))
        self._parts = []
        voxel = keys >> _PACK_ID_BITS
        ids = keys & MAX_INSTANCE_ID
        # Keys are sorted, so each voxel's (voxel, id) pairs are contiguous.
        start = np.flatnonzero(np.r_[True, voxel[1:] != voxel[:-1]])
        group = np.repeat(np.arange(len(start)), np.diff(np.r_[start, len(keys)]))
        hits = np.add.reduceat(counts, start)
        sums = np.add.reduceat(sums, start, axis=0)
        xyz = sums[:, :3] / hits[:, None]
        best = np.maximum.reduceat(counts, start)
        candidates = np.flatnonzero(counts == best[group])
        winners, first = np.unique(group[candidates], return_index=True)  # ties: the smallest id
        majority = np.zeros(len(start), np.int64)
        majority[winners] = ids[candidates[first]]
        return SceneCloud(xyz.astype(np.float32), majority.astype(np.int32), hits.astype(np.int32),
                          np.rint(sums[:, 3]).astype(np.int32), self.voxel_m)


def depth_gap_borders(depth_m: np.ndarray, jump_m: float, width_px: int = 5) -> np.ndarray:
    """(H, W) bool: valid pixels that border a thin gap, a line narrower than `width_px` [px] that lies
    more than `jump_m` [m] deeper than both its sides (or has no reading), e.g. the 1 cm gap
    between two side-by-side cabinets. An object's outline against a far background is no
    gap: the background there is wide.
    """
    valid = np.isfinite(depth_m)
    far = np.where(valid, depth_m, np.float32(1e3)).astype(np.float32)
    kernel = np.ones((width_px, width_px), np.uint8)
    opened = cv2.dilate(cv2.erode(far, kernel), kernel)  # grey opening removes thin far lines
    gap = (far - opened) > jump_m
    return valid & ~gap & (cv2.dilate(gap.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0)
