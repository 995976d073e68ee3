"""The collision world held in the memory: an occupancy voxel grid in the world frame and its signed distance field.

Frames: world frame of the scan (z up, floor at z = 0, docs/executor_planning.md). Voxel (i, j, k) spans
``origin_m + voxel_size_m * [i, i+1) x [j, j+1) x [k, k+1)``; its centre is at ``origin_m + voxel_size_m *
(ijk + 0.5)``. Carving one from a scan is artisg.graph.collision_world's job; this module is the data and its
queries, which the memory stores and the executor plans against. See docs/collision_world.md.
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Mapping

import numpy as np

from artisg.errors import GraphError, InputError
from artisg.strict_json import brief

# Bounds a grid may have: 512^3 voxels is 128 MiB of uint8 states plus 512 MiB of float32 distances.
MAX_VOXELS = 512**3
MAX_SIDE_VOXELS = 4096
# A grid needs two voxels per axis for trilinear interpolation.
MIN_SIDE_VOXELS = 2
# Voxel edges a stored grid may have [m]: 1 mm to 1 m.
VOXEL_SIZE_RANGE_M = (1e-3, 1.0)
# Origins a stored grid may have: a room-scale scene lies within 1 km of its world origin [m].
MAX_ORIGIN_M = 1e3

# Threads of the distance transform: the machines ArtiSG runs on have 2 cores or more; more buys little.
EDT_THREADS = max(1, min(4, os.cpu_count() or 1))


class VoxelState(IntEnum):
    """What the scan says about a voxel (the uint8 values of `CollisionWorld.state_grid`)."""

    UNKNOWN = 0  # no depth ray passed through it and no reading ended in it
    FREE = 1  # a depth ray passed through it
    OCCUPIED = 2  # at least `min_hits` depth readings ended in it, or it lies below the floor



@dataclass(frozen=True)
class CollisionWorld:
    """An occupancy voxel grid in the world frame and its Euclidean signed distance field.

    Attributes:
        origin_m: world position of the grid's minimum corner [m], shape (3,) float64.
        voxel_size_m: voxel edge [m].
        state_grid: `VoxelState` per voxel, shape (nx, ny, nz) uint8, read-only.
        unknown_is_occupied: whether unknown voxels count as obstacles (and points outside the grid lie on one).
        sdf_m (property): signed distance [m] from each voxel centre to the obstacle surface (positive in free
            space, negative inside obstacles), shape (nx, ny, nz) float32, read-only. Obstacles are occupied
            voxels, and unknown ones when `unknown_is_occupied`; the surface is the faces between obstacle and
            non-obstacle voxels (so trilinear interpolation is 0 on it). Computed from the states on first use
            (one distance transform, ~0.2 s for a kitchen on 2 cores) and kept: a loaded memory pays for it only
            when queried.

    Queries outside the grid: `state` is UNKNOWN; `distance` is 0.0 (on an obstacle: never clear) when
    unknown_is_occupied, else +inf; `gradient` is 0.

    A world is immutable (its arrays are read-only), so copies share it: `copy.copy` and `copy.deepcopy` return
    the world itself (a refined graph's deep copy does not duplicate the grid and its field).
    """

    origin_m: np.ndarray
    voxel_size_m: float
    state_grid: np.ndarray
    unknown_is_occupied: bool = True
    # The distance field once computed (or as given by from_arrays); None until then. Use `sdf_m`. Not an
    # __init__ argument, so that dataclasses.replace of the states cannot carry a stale field over.
    _sdf_m: np.ndarray | None = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self):
        for array in (self.origin_m, self.state_grid):
            array.setflags(write=False)

    def __copy__(self) -> "CollisionWorld":
        return self

    def __deepcopy__(self, memo) -> "CollisionWorld":
        return self

    @property
    def sdf_m(self) -> np.ndarray:
        """The signed distance field [m] (nx, ny, nz) float32, read-only (see the class); computed on first use."""
        sdf = self._sdf_m
        if sdf is None:
            sdf = signed_distance(obstacle_mask(self.state_grid, self.unknown_is_occupied), self.voxel_size_m)
            sdf.setflags(write=False)
            object.__setattr__(self, "_sdf_m", sdf)  # a cache: the world's value does not change
        return sdf

    @property
    def sdf_computed(self) -> bool:
        """Whether the distance field has been computed (or was given) yet."""
        return self._sdf_m is not None

    @classmethod
    def from_states(cls, origin_m: np.ndarray, voxel_size_m: float, state_grid: np.ndarray,
                    unknown_is_occupied: bool = True) -> "CollisionWorld":
        """A world from its state grid (nx, ny, nz) uint8 (copied: the world's arrays are read-only); the distance
        field is computed on first use (`sdf_m`)."""
        state_grid = np.array(state_grid, dtype=np.uint8, order="C")
        return cls(np.array(origin_m, dtype=np.float64), float(voxel_size_m), state_grid, bool(unknown_is_occupied))

    @functools.cached_property
    def shape(self) -> tuple[int, int, int]:
        """Voxels along x, y, z."""
        return tuple(int(n) for n in self.state_grid.shape)

    @functools.cached_property
    def upper_m(self) -> np.ndarray:
        """World position of the grid's maximum corner [m], shape (3,), read-only."""
        upper = self.origin_m + self.voxel_size_m * np.array(self.shape)
        upper.setflags(write=False)
        return upper

    def fractions(self) -> dict[str, float]:
        """Share of the grid's voxels in each state, by state name (lower case)."""
        counts = np.bincount(self.state_grid.reshape(-1), minlength=len(VoxelState))
        return {s.name.lower(): float(counts[s]) / self.state_grid.size for s in VoxelState}

    def voxel_centres(self, ijk: np.ndarray) -> np.ndarray:
        """World positions [m] (N, 3) of the centres of voxels ijk (N, 3) int."""
        return self.origin_m + self.voxel_size_m * (np.asarray(ijk, dtype=np.float64) + 0.5)

    def _voxel_index(self, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Voxel indices (N, 3) int64 of points (N, 3) [m] and whether each lies in the grid (N,) bool."""
        ijk = np.floor((_points(points_world) - self.origin_m) / self.voxel_size_m).astype(np.int64)
        inside = np.all((ijk >= 0) & (ijk < np.array(self.shape)), axis=1)
        return ijk, inside

    def state(self, points_world: np.ndarray) -> np.ndarray:
        """`VoxelState` of the voxel holding each point (N, 3) [m], shape (N,) uint8; UNKNOWN outside the grid."""
        ijk, inside = self._voxel_index(points_world)
        out = np.full(len(ijk), VoxelState.UNKNOWN, np.uint8)
        i = ijk[inside]
        out[inside] = self.state_grid[i[:, 0], i[:, 1], i[:, 2]]
        return out

    def _corners(self, points_world: np.ndarray):
        """Trilinear stencil of points (N, 3) [m]: corner values (N, 2, 2, 2), fractions (N, 3), inside (N,)."""
        p = _points(points_world)
        g = (p - self.origin_m) / self.voxel_size_m - 0.5  # in voxel-centre coordinates
        shape = np.array(self.shape)
        inside = np.all((p >= self.origin_m) & (p <= self.upper_m), axis=1)
        i0 = np.clip(np.floor(g).astype(np.int64), 0, shape - 2)
        frac = np.clip(g - i0, 0.0, 1.0)  # the half voxel along the grid's faces takes the nearest centre's value
        corners = np.empty((len(p), 2, 2, 2), np.float64)
        sdf = self.sdf_m
        for a in (0, 1):
            for b in (0, 1):
                for c in (0, 1):
                    corners[:, a, b, c] = sdf[i0[:, 0] + a, i0[:, 1] + b, i0[:, 2] + c]
        return corners, frac, inside

    def distance(self, points_world: np.ndarray) -> np.ndarray:
        """Signed distance [m] from points (N, 3) [m] in the world to the nearest obstacle surface, shape (N,):
        trilinear interpolation of `sdf_m`; negative inside obstacles. Outside the grid: 0.0 when unknown
        space is occupied, else +inf."""
        from scipy import ndimage

        p = _points(points_world)
        inside = np.all((p >= self.origin_m) & (p <= self.upper_m), axis=1)
        # Voxel-centre coordinates, clamped so that the half voxel along the grid's faces takes the nearest
        # centre's value (as `_corners`); scipy's C trilinear interpolation is 4-5x faster than numpy's for the
        # few dozen points an IK step asks about.
        g = np.clip((p - self.origin_m) / self.voxel_size_m - 0.5, 0.0, np.array(self.shape) - 1.0)
        d = ndimage.map_coordinates(self.sdf_m, g.T, output=np.float64, order=1, mode="nearest", prefilter=False)
        d[~inside] = 0.0 if self.unknown_is_occupied else np.inf
        return d

    def gradient(self, points_world: np.ndarray) -> np.ndarray:
        """Gradient of `distance` [m/m] at points (N, 3) [m] in the world, shape (N, 3): it points away from
        the nearest obstacle (norm about 1 where the field is smooth). Zero outside the grid."""
        corners, f, inside = self._corners(points_world)
        grad = np.empty((len(f), 3), np.float64)
        for axis in range(3):
            diff = np.take(corners, 1, axis=axis + 1) - np.take(corners, 0, axis=axis + 1)  # (N, 2, 2)
            u, v = [f[:, k] for k in range(3) if k != axis]
            row = diff[:, 0] * (1 - v[:, None]) + diff[:, 1] * v[:, None]
            grad[:, axis] = (row[:, 0] * (1 - u) + row[:, 1] * u) / self.voxel_size_m
        grad[~inside] = 0.0
        return grad

    def without_points(self, points_world: np.ndarray, radius_m: float) -> "CollisionWorld":
        """A new world with every voxel whose centre lies within `radius_m` [m] of one of the points (N, 3) [m]
        set FREE (a target's moving part cut out of the static map by its points); its distance field is
        computed afresh on first use (one distance transform of the whole grid, as in the build). Points outside the grid are
        ignored. A voxel within radius of a point lies within ceil(radius / voxel) voxels of the point's own."""
        if not (isinstance(radius_m, (int, float)) and math.isfinite(radius_m) and radius_m >= 0):
            raise InputError(f"without_points: radius_m must be a finite number >= 0 [m], got {radius_m!r}")
        ijk, inside = self._voxel_index(points_world)
        shape = np.array(self.shape)
        reach = int(math.ceil(radius_m / self.voxel_size_m))  # a point's voxel and this many on each side
        seeds = np.unique(ijk[inside], axis=0)
        near = np.zeros(self.state_grid.size, bool)
        for off in np.stack(np.meshgrid(*[np.arange(-reach, reach + 1)] * 3, indexing="ij"), -1).reshape(-1, 3):
            target = seeds + off
            target = target[np.all((target >= 0) & (target < shape), axis=1)]
            near[np.ravel_multi_index(target.T, self.shape)] = True
        candidates = np.stack(np.unravel_index(np.flatnonzero(near), self.shape), -1)
        cut = candidates[_within(self.voxel_centres(candidates), _points(points_world)[inside], radius_m)]
        states = self.state_grid.copy()
        states[cut[:, 0], cut[:, 1], cut[:, 2]] = VoxelState.FREE
        return CollisionWorld.from_states(self.origin_m, self.voxel_size_m, states, self.unknown_is_occupied)

    def to_arrays(self, with_sdf: bool = True) -> dict[str, np.ndarray]:
        """Plain arrays for a memory file: ``state`` (nx, ny, nz) uint8, ``origin_m`` (3,) float64,
        ``voxel_size_m`` () float64, ``unknown_is_occupied`` () bool, and ``sdf_m`` (nx, ny, nz) float32 unless
        `with_sdf` is False (then `from_arrays` recomputes it)."""
        out = {"state": self.state_grid.copy(), "origin_m": self.origin_m.copy(),
               "voxel_size_m": np.array(self.voxel_size_m, np.float64),
               "unknown_is_occupied": np.array(self.unknown_is_occupied)}
        if with_sdf:
            out["sdf_m"] = self.sdf_m.copy()
        return out

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, np.ndarray]) -> "CollisionWorld":
        """The world `to_arrays` gave, validated: keys, dtypes, shapes, sizes, finite values, states in
        VoxelState, and a stored SDF whose sign agrees with the states (it is not recomputed; without
        ``sdf_m`` it is computed from the states on first use).

        Raises:
            GraphError: naming the array and what was wrong with it.
        """
        return _from_arrays(cls, arrays)


def _points(points_world) -> np.ndarray:
    """Points as (N, 3) float64 [m]; InputError for another shape or non-finite values."""
    p = np.asarray(points_world, dtype=np.float64)
    if p.ndim == 1 and p.shape == (3,):
        p = p[None]
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"points_world must have shape (N, 3) [m], got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise InputError("points_world contains NaN or inf")
    return p


def _within(centres: np.ndarray, points: np.ndarray, radius_m: float) -> np.ndarray:
    """(M,) bool: which centres (M, 3) [m] lie within radius_m [m] of any of the points (N, 3) [m]."""
    from scipy.spatial import cKDTree

    if len(points) == 0 or len(centres) == 0:
        return np.zeros(len(centres), bool)
    d, _ = cKDTree(points).query(centres, k=1, distance_upper_bound=np.nextafter(radius_m, np.inf))
    return np.isfinite(d)


def obstacle_mask(state_grid: np.ndarray, unknown_is_occupied: bool) -> np.ndarray:
    """(nx, ny, nz) bool: the voxels the distance field keeps out of: occupied, and unknown when asked."""
    if unknown_is_occupied:
        return state_grid != VoxelState.FREE
    return state_grid == VoxelState.OCCUPIED


def signed_distance(obstacle: np.ndarray, voxel_m: float) -> np.ndarray:
    """Signed distance [m] (nx, ny, nz) float32 from each voxel centre to the faces between obstacle and
    non-obstacle voxels: positive outside obstacles, negative inside.

    One Euclidean distance transform to the obstacle's boundary layer (obstacle voxels with a free 6-neighbour):
    for a free voxel that is exactly the distance to the nearest obstacle voxel; inside, it is the depth to the
    boundary layer, within a voxel of the distance to the nearest free voxel (a second transform on the
    complement would give it exactly, at twice the time). The transform is the `edt` package's (exact, the
    same values as scipy.ndimage.distance_transform_edt, in float32; 0.2 s on 2 threads against 0.8-1.6 s for
    a kitchen's 5.2 M voxels).
    """
    import edt
    from scipy import ndimage

    if not obstacle.any() or obstacle.all():
        far = voxel_m * float(np.linalg.norm(obstacle.shape))  # no surface: everything is this far from one
        return np.full(obstacle.shape, -far if obstacle.all() else far, np.float32)
    free = ~obstacle
    boundary = obstacle & ndimage.binary_dilation(free, structure=ndimage.generate_binary_structure(3, 1))
    d = edt.edt(~boundary, black_border=False, parallel=EDT_THREADS).astype(np.float32, copy=False)
    half = np.float32(0.5)
    return np.where(obstacle, -(d + half), d - half) * np.float32(voxel_m)


# ----------------------------------------------------------------------------------------- validation

def check_grid_shape(shape) -> tuple[int, int, int]:
    """A grid shape (nx, ny, nz) within the bounds (MIN_SIDE_VOXELS..MAX_SIDE_VOXELS a side, at most MAX_VOXELS),
    checked before anything of that size is allocated (a memory file's header gives it first).

    Raises:
        GraphError: naming the shape and the bounds.
    """
    sides = tuple(shape) if isinstance(shape, (tuple, list)) else (shape,)
    if len(sides) != 3 or not all(type(n) is int for n in sides):
        raise GraphError(f"collision world: state must be 3-D with integer sides, got shape {brief(sides)}")
    if min(sides) < MIN_SIDE_VOXELS or max(sides) > MAX_SIDE_VOXELS or math.prod(sides) > MAX_VOXELS:
        raise GraphError(f"collision world: state has shape {sides}; each side must be in "
                         f"[{MIN_SIDE_VOXELS}, {MAX_SIDE_VOXELS}] voxels and the grid at most {MAX_VOXELS} voxels")
    return sides


def _from_arrays(cls, arrays: Mapping[str, np.ndarray]) -> CollisionWorld:
    """See CollisionWorld.from_arrays."""
    if not isinstance(arrays, Mapping):
        raise GraphError(f"collision world: expected a mapping of arrays, got {type(arrays).__name__}")
    required = {"state", "origin_m", "voxel_size_m", "unknown_is_occupied"}
    allowed = required | {"sdf_m"}
    keys = set(arrays)
    if not required <= keys or not keys <= allowed:
        raise GraphError(f"collision world: arrays must be {sorted(required)} and optionally 'sdf_m'; missing "
                         f"{sorted(required - keys)}, unknown {sorted(map(str, keys - allowed))}")
    arr = {k: arrays[k] for k in keys}
    for k, v in arr.items():
        if not isinstance(v, np.ndarray):
            raise GraphError(f"collision world: {k} must be a numpy array, got {type(v).__name__}")
    state = arr["state"]
    if state.dtype != np.uint8 or state.ndim != 3:
        raise GraphError(f"collision world: state must be a 3-D uint8 array, got {state.ndim}-D {state.dtype}")
    check_grid_shape(state.shape)
    if state.max() > max(VoxelState):
        raise GraphError(f"collision world: state holds {int(state.max())}; states are "
                         + ", ".join(f"{s.value} ({s.name})" for s in VoxelState))
    origin = arr["origin_m"]
    if origin.dtype.kind != "f" or origin.shape != (3,) or not np.all(np.isfinite(origin)) \
            or np.abs(origin).max() > MAX_ORIGIN_M:
        raise GraphError(f"collision world: origin_m must be 3 finite floats within {MAX_ORIGIN_M} m, got "
                         f"{origin.dtype} shape {origin.shape}")
    size = arr["voxel_size_m"]
    lo, hi = VOXEL_SIZE_RANGE_M
    if size.dtype.kind != "f" or size.shape != () or not (lo <= float(size) <= hi):
        raise GraphError(f"collision world: voxel_size_m must be a float scalar in [{lo}, {hi}] m, got "
                         f"{size.dtype} shape {size.shape}" + (f" = {size.reshape(-1)[0]}" if size.size == 1 else ""))
    flag = arr["unknown_is_occupied"]
    if flag.dtype != np.bool_ or flag.shape != ():
        raise GraphError(f"collision world: unknown_is_occupied must be a bool scalar, got {flag.dtype} "
                         f"shape {flag.shape}")
    if "sdf_m" not in arr:
        return cls.from_states(origin.astype(np.float64), float(size), state, bool(flag))
    sdf = arr["sdf_m"]
    if sdf.dtype != np.float32 or sdf.shape != state.shape or not np.all(np.isfinite(sdf)):
        raise GraphError(f"collision world: sdf_m must be finite float32 of the state's shape {state.shape}, got "
                         f"{sdf.dtype} shape {sdf.shape}")
    # Cheap consistency checks instead of a recompute (which would make storing the field pointless).
    diagonal = float(size) * float(np.linalg.norm(state.shape))
    if np.abs(sdf).max() > diagonal:
        raise GraphError(f"collision world: sdf_m reaches {float(np.abs(sdf).max()):.3f} m, beyond the grid's "
                         f"diagonal {diagonal:.3f} m")
    wrong = int(np.count_nonzero((sdf < 0) != obstacle_mask(state, bool(flag))))
    if wrong:
        raise GraphError(f"collision world: sdf_m's sign disagrees with the state grid in {wrong} voxels (negative "
                         "exactly in obstacles); the arrays do not belong together")
    world = cls(origin.astype(np.float64), float(size), state.copy(), bool(flag))
    sdf = sdf.copy()
    sdf.setflags(write=False)
    object.__setattr__(world, "_sdf_m", sdf)  # checked against the states above: the world's own field
    return world
