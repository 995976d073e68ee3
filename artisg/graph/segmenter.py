"""3D instance segmenters: what splits the fused scene cloud into objects (the paper uses Mask3D).

``LabelReadingSegmenter`` reads the per-pixel instance ids a 2D/3D instance segmenter
wrote into the scan (the stand-in for a trained model's output); ``GeometricSegmenter``
is label-free: it removes the floor, walls and large support surfaces found by RANSAC
and clusters what is left. The world frame is assumed gravity-aligned with +z up.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from artisg.errors import InputError
from artisg.graph.clustering import NOISE, dbscan, neighbour_pairs
from artisg.graph.fusion import SceneCloud, voxel_downsample
from artisg.scan import Scan
from artisg.scan.folder import ScanError

UP = np.array([0.0, 0.0, 1.0])
OPEN_ABOVE_M = 0.3  # a support surface is free of points up to this above it, except where objects stand [m]
GEOMETRIC_LABEL = "object"


@dataclass(frozen=True)
class Instance:
    """One object instance found in the scene cloud.

    Attributes:
        points_world: its points [m], (N, 3) float32.
        label: category label ("object" when the segmenter has no semantics).
        score: confidence in [0, 1].
    """

    points_world: np.ndarray
    label: str
    score: float


class InstanceSegmenter(ABC):
    """Splits a fused scene cloud into object instances."""

    name: str = "segmenter"
    reads_instances: bool = False  # whether the cloud must carry the scan's instance ids
    reads_depth_edges: bool = False  # whether the cloud must count hits bordering depth gaps

    @abstractmethod
    def segment(self, scan: Scan, cloud: SceneCloud) -> list[Instance]:
        """Instances of `cloud` (fused from `scan`), largest first."""


@dataclass(frozen=True)
class LabelReadingSegmenter(InstanceSegmenter):
    """Groups cloud voxels by the instance id the scan's instance images gave them (majority vote
    per voxel) and names them with the scan's instance labels: the output a trained instance
    segmenter would give, read from the scan rather than computed.

    Attributes:
        min_points: instances with fewer voxels are dropped (slivers at object borders).
    """

    min_points: int = 50
    name: str = "labels"
    reads_instances: bool = True

    def segment(self, scan: Scan, cloud: SceneCloud) -> list[Instance]:
        if not scan.has_instances:
            raise ScanError(scan.root, "this scan has no instance images, so the label-reading segmenter has "
                                       "nothing to read; use the geometric segmenter")
        ids, counts = np.unique(cloud.instance_ids[cloud.instance_ids > 0], return_counts=True)
        out = []
        for i in ids[np.argsort(-counts, kind="stable")]:
            points = cloud.points_world[cloud.instance_ids == i]
            if len(points) >= self.min_points:
                out.append(Instance(points, scan.instance_labels.get(int(i), GEOMETRIC_LABEL), 1.0))
        return out


@dataclass(frozen=True)
class GeometricSegmenter(InstanceSegmenter):
    """Label-free segmentation: RANSAC planes of the room (floor and walls: planes with nothing
    behind them, seen from the cameras) and large support surfaces (counter and table tops)
    are removed; the rest is clustered with DBSCAN; every cluster is labelled "object".

    Attributes:
        plane_voxel_m: voxel of the coarse cloud RANSAC runs on [m].
        plane_inlier_m: plane inlier distance [m] (noise at 3 m range is ~1.5 cm).
        room_band_m: floor and walls take everything from behind them up to this in front [m].
        behind_tol_m, max_behind_fraction: a plane is room structure when at most this share of
            the coarse points lies more than behind_tol_m behind it (the side away from the cameras).
        ransac_iterations: hypotheses per plane.
        max_planes: planes tried at most.
        min_plane_area_m2: smaller planes end the search [m^2].
        horizontal_tol_deg, vertical_tol_deg: tilt tolerance of horizontal and vertical planes [deg].
        min_support_area_m2: horizontal planes at least this large with something under them are
            support surfaces (counters, table tops) and removed [m^2]; smaller ones are object tops.
        support_band_m: band above a support surface removed with it [m].
        support_slab_m: depth below a support surface removed with it, within its outline (the
            counter slab's front edge) [m].
        cluster_eps_m, cluster_min_samples: DBSCAN on the remaining voxels.
        boundary_ratio: voxels whose neighbourhood (cluster_eps_m) has at least this share of hits
            bordering a thin depth gap are boundaries (the 1 cm gaps between side-by-side units, which a 1 cm cloud cannot resolve):
            left out of the clustering, then given to the nearest cluster within boundary_assign_m.
        min_core_hits: voxels hit fewer times are depth-noise outliers (their edge ratio means
            little): left out of the clustering and assigned afterwards like boundaries; at most
            half the median hit count, so that a sparse scan keeps its cores.
        boundary_assign_m: see boundary_ratio [m].
        min_object_points: clusters with fewer voxels are stray pieces: merged into an object within
            attach_distance_m (a handle bar seen apart from its door) or dropped.
        attach_distance_m: see min_object_points [m].
        min_object_width_m: clusters whose second-largest extent is below this are bars or strips
            (counter edges, table legs) and dropped [m].
        max_object_size_m: clusters larger than this along any axis are room structure [m].
        seed: seed of the RANSAC sampling.
    """

    plane_voxel_m: float = 0.02
    plane_inlier_m: float = 0.02
    room_band_m: float = 0.035
    behind_tol_m: float = 0.06
    max_behind_fraction: float = 0.005
    ransac_iterations: int = 200
    max_planes: int = 14
    min_plane_area_m2: float = 0.25
    horizontal_tol_deg: float = 8.0
    vertical_tol_deg: float = 8.0
    min_support_area_m2: float = 0.3
    support_band_m: float = 0.02
    support_slab_m: float = 0.045
    cluster_eps_m: float = 0.015
    cluster_min_samples: int = 5
    min_object_points: int = 600
    attach_distance_m: float = 0.06
    min_object_width_m: float = 0.15
    max_object_size_m: float = 2.4
    boundary_ratio: float = 0.3
    min_core_hits: int = 3
    boundary_assign_m: float = 0.03
    seed: int = 0
    name: str = "geometric"
    reads_depth_edges: bool = True

    def __post_init__(self):
        for f in ("plane_voxel_m", "plane_inlier_m", "room_band_m", "behind_tol_m", "min_plane_area_m2",
                  "cluster_eps_m", "attach_distance_m", "max_object_size_m"):
            if not getattr(self, f) > 0:
                raise InputError(f"GeometricSegmenter.{f} must be > 0, got {getattr(self, f)}")

    def segment(self, scan: Scan, cloud: SceneCloud) -> list[Instance]:
        rng = np.random.default_rng(self.seed)
        cameras = np.array([f.T_world_cam[:3, 3] for f in scan.frames])
        keep = ~self.structure_mask(cloud.points_world, cameras, rng)
        rest = cloud.points_world[keep]
        if len(rest) == 0:
            return []
        labels = self.cluster(rest, cloud.n_hits[keep], cloud.n_edge_hits[keep])
        n = int(labels.max()) + 1
        order = np.argsort(labels, kind="stable")
        bounds = np.searchsorted(labels[order], np.arange(n + 1))
        clusters = [rest[order[bounds[c]:bounds[c + 1]]] for c in range(n)]
        big = [c for c in clusters if len(c) >= self.min_object_points]
        small = [c for c in clusters if len(c) < self.min_object_points]
        out = []
        for c in self._attach(big, small):
            extent = np.sort(np.percentile(c, 99, axis=0) - np.percentile(c, 1, axis=0))
            if extent[1] < self.min_object_width_m or extent[2] > self.max_object_size_m:
                continue
            out.append(Instance(c, GEOMETRIC_LABEL, 1.0))
        return sorted(out, key=lambda i: -len(i.points_world))

    def cluster(self, points: np.ndarray, hits: np.ndarray, edge_hits: np.ndarray) -> np.ndarray:
        """Cluster labels (N,) of the non-structure voxels (N, 3) [m] given their hit and gap-border
        hit counts (N,); NOISE for voxels in no cluster."""
        pairs = neighbour_pairs(points, self.cluster_eps_m)
        n = len(points)

        def pooled(values: np.ndarray) -> np.ndarray:  # sum over each voxel and its neighbours
            v = values.astype(np.float64)
            return v + np.bincount(pairs[:, 0], v[pairs[:, 1]], n) + np.bincount(pairs[:, 1], v[pairs[:, 0]], n)

        # Gap evidence pooled over each voxel's neighbourhood: a single voxel in a gap's band has
        # too few hits to tell, and one of them left as a core bridges two units.
        ratio = pooled(edge_hits) / np.maximum(pooled(hits), 1.0)
        min_hits = max(1.0, min(self.min_core_hits, 0.5 * float(np.median(hits))))
        inner = (ratio < self.boundary_ratio) & (hits >= min_hits)
        index = np.cumsum(inner) - 1
        labels = np.full(n, NOISE, np.int64)
        labels[inner] = dbscan(points[inner], self.cluster_eps_m, self.cluster_min_samples,
                               index[pairs[inner[pairs[:, 0]] & inner[pairs[:, 1]]]])
        clustered = labels != NOISE
        if clustered.any() and (~clustered).any():
            dist, nearest = cKDTree(points[clustered]).query(points[~clustered],
                                                             distance_upper_bound=self.boundary_assign_m)
            hit = np.isfinite(dist)
            labels[np.flatnonzero(~clustered)[hit]] = labels[clustered][nearest[hit]]
        # What is left (a handle bar ringed by gap borders, 4-6 cm off its door) forms clusters
        # of its own, for the small-cluster attachment.
        left = np.flatnonzero(labels == NOISE)
        if len(left):
            extra = dbscan(points[left], self.cluster_eps_m, 3)
            labels[left[extra != NOISE]] = extra[extra != NOISE] + (labels.max() + 1)
        return labels

    def structure_mask(self, points_world: np.ndarray, cameras_world: np.ndarray,
                       rng: np.random.Generator) -> np.ndarray:
        """(N,) bool: points on the floor, a wall or a large support surface.

        Args:
            points_world: (N, 3) [m].
            cameras_world: (T, 3) camera centres [m]; a plane's front is the side they are on.
        """
        coarse = voxel_downsample(points_world, self.plane_voxel_m).astype(np.float64)
        cell_area = self.plane_voxel_m ** 2
        viewpoint = cameras_world.mean(axis=0)
        free = np.ones(len(coarse), bool)  # coarse points not yet explained by a plane
        removed = np.zeros(len(points_world), bool)
        room = np.zeros(len(coarse), bool)  # coarse points on the floor or a wall
        cos_h = math.cos(math.radians(self.horizontal_tol_deg))
        sin_v = math.sin(math.radians(self.vertical_tol_deg))
        for _ in range(self.max_planes):
            idx = np.flatnonzero(free)
            if len(idx) * cell_area < self.min_plane_area_m2:
                break
            plane = _ransac_plane(coarse[idx], self.plane_inlier_m, self.ransac_iterations, rng)
            if plane is None:
                break
            n, d = plane
            if n @ viewpoint - d < 0:  # face the cameras
                n, d = -n, -d
            height_all = coarse @ n - d
            inl = np.abs(height_all[idx]) < self.plane_inlier_m
            area = inl.sum() * cell_area
            if area < self.min_plane_area_m2:
                break
            tilt = abs(n @ UP)
            if tilt >= cos_h or tilt <= sin_v:
                behind = float(np.mean(height_all < -self.behind_tol_m))
                height = points_world @ n - d
                if behind <= self.max_behind_fraction:  # floor or wall: the room ends here
                    removed |= height < self.room_band_m
                    free &= ~(height_all < self.room_band_m)
                    room |= height_all < self.room_band_m
                    continue
                if tilt >= cos_h and area >= self.min_support_area_m2:  # counter or table top
                    # Only the large connected patches: the plane also cuts a thin band out of every
                    # object that stands beside the counter (a refrigerator) at that height.
                    patch = coarse[self._open_top(coarse, height_all, room)]
                    parts = dbscan(patch, 1.5 * self.plane_voxel_m, 1)
                    sizes = np.bincount(parts)
                    patch = patch[(sizes * cell_area >= self.min_support_area_m2)[parts]]
                    if len(patch):
                        # The slab under the top too: a counter's front edge is a strip that would
                        # otherwise join the units below it.
                        band = np.flatnonzero((height < self.support_band_m) & (height > -self.support_slab_m))
                        near, _ = cKDTree(patch[:, :2]).query(points_world[band, :2],
                                                              distance_upper_bound=1.5 * self.plane_voxel_m)
                        removed[band[np.isfinite(near)]] = True
            free[idx[inl]] = False
        return removed

    def _open_top(self, coarse: np.ndarray, height: np.ndarray, room: np.ndarray) -> np.ndarray:
        """(M,) bool: coarse points on a horizontal plane (signed `height` (M,) [m]) with nothing
        but room structure (`room` (M,) bool) standing on them within OPEN_ABOVE_M: the free top of
        a counter or table, not the band the plane cuts out of a refrigerator beside it."""
        on = np.abs(height) < self.plane_inlier_m
        above = (height > self.support_band_m) & (height < OPEN_ABOVE_M) & ~room
        cell = np.floor(coarse[:, :2] / self.plane_voxel_m).astype(np.int64)
        key = cell[:, 0] * 1_000_003 + cell[:, 1]
        return on & ~np.isin(key, key[above])

    def _attach(self, big: list[np.ndarray], small: list[np.ndarray]) -> list[np.ndarray]:
        """Merge each small cluster into the nearest big one within attach_distance_m; drop the rest."""
        if not big or not small:
            return big
        owner = np.concatenate([np.full(len(c), i) for i, c in enumerate(big)])
        tree = cKDTree(np.concatenate(big))
        extra: list[list[np.ndarray]] = [[] for _ in big]
        for c in small:
            dist, nearest = tree.query(c[:: max(1, len(c) // 50)], distance_upper_bound=self.attach_distance_m)
            hit = np.isfinite(dist)
            if hit.any():
                extra[int(np.bincount(owner[nearest[hit]]).argmax())].append(c)
        return [np.concatenate([b] + e) if e else b for b, e in zip(big, extra)]

def _ransac_plane(points: np.ndarray, inlier_m: float, iterations: int,
                  rng: np.random.Generator) -> tuple[np.ndarray, float] | None:
    """Plane (unit normal n (3,), offset d) with n . p = d maximising inliers, refined by least squares;
    None when fewer than 3 points."""
    if len(points) < 3:
        return None
    sample = points if len(points) <= 20000 else points[rng.choice(len(points), 20000, replace=False)]
    tri = sample[rng.integers(0, len(sample), size=(iterations, 3))]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(normals, axis=1)
    ok = norm > 1e-9
    if not ok.any():
        return None
    normals = normals[ok] / norm[ok, None]
    offsets = np.einsum("ij,ij->i", normals, tri[ok, 0])
    counts = (np.abs(sample @ normals.T - offsets) < inlier_m).sum(axis=0)
    best = int(np.argmax(counts))
    n, d = normals[best], offsets[best]
    inl = points[np.abs(points @ n - d) < inlier_m]
    if len(inl) >= 3:
        c = inl.mean(axis=0)
        n = np.linalg.svd(inl - c, full_matrices=False)[2][-1]
        d = float(n @ c)
    return n, float(d)
