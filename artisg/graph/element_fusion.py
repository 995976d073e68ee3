"""Multi-view lifting of element masks: back-projected observations merged into one point cloud per element."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from artisg.errors import InputError
from artisg.graph.clustering import dbscan
from artisg.graph.fusion import voxel_downsample


@dataclass(frozen=True)
class ElementObservation:
    """One element mask of one crop, lifted to the world.

    Attributes:
        object_index: the object whose crop it was found in (the edge to its parent).
        frame: scan frame index.
        label: detected label.
        score: detector confidence in [0, 1].
        points_world: back-projected mask pixels [m], (N, 3) float32.
        view_score: the frame's contribution score for the object, in [0, 1].
        bbox_px: (u0, v0, u1, v1) of the mask in full-image pixels, end-exclusive.
    """

    object_index: int
    frame: int
    label: str
    score: float
    points_world: np.ndarray
    view_score: float
    bbox_px: tuple[int, int, int, int]


@dataclass(frozen=True)
class FusedElement:
    """Observations of one physical element merged across views.

    Attributes:
        object_index: parent object.
        label: the label of its observations.
        points_world: merged points [m], (N, 3) float32, voxel-downsampled.
        score: mean observation score.
        observations: the merged observations.
    """

    object_index: int
    label: str
    points_world: np.ndarray
    score: float
    observations: tuple[ElementObservation, ...]

    @property
    def n_views(self) -> int:
        return len({o.frame for o in self.observations})


@dataclass(frozen=True)
class ElementFusionParams:
    """Merging observations across views.

    Attributes:
        link_distance_m: observations with points closer than this are the same element [m]
            (a few mm of pose and depth error between views, well below the spacing of
            neighbouring knobs).
        min_views: an element needs observations in this many distinct frames (fewer when the
            object had fewer selected frames).
        voxel_m: voxel of the merged element cloud [m].
        outlier_eps_m: DBSCAN radius that drops stray pixels (mask edges on the door) [m].
    """

    link_distance_m: float = 0.012
    min_views: int = 2
    voxel_m: float = 0.005
    outlier_eps_m: float = 0.02

    def __post_init__(self):
        if not self.link_distance_m > 0 or not self.voxel_m > 0 or not self.outlier_eps_m > 0:
            raise InputError("ElementFusionParams: link_distance_m, voxel_m and outlier_eps_m must be > 0 [m]")
        if int(self.min_views) < 1:
            raise InputError(f"ElementFusionParams.min_views must be >= 1, got {self.min_views}")


def fuse_observations(observations: list[ElementObservation], n_views_available: dict[int, int],
                      params: ElementFusionParams = ElementFusionParams()) -> list[FusedElement]:
    """Merge observations into elements.

    Observations of one object with the same label whose point sets come within
    link_distance_m are linked; each connected group is one element. Groups seen in too few
    frames are dropped. Of two elements that overlap (one element in two objects' crops, or
    under two labels) the one seen in more views stays.

    Args:
        observations: all lifted masks of the scan.
        n_views_available: object index -> number of frames selected for it.
    """
    elements: list[FusedElement] = []
    by_object: dict[int, list[ElementObservation]] = {}
    for obs in observations:
        if len(obs.points_world):
            by_object.setdefault(obs.object_index, []).append(obs)
    for obj, group in sorted(by_object.items()):
        need = min(params.min_views, max(1, n_views_available.get(obj, 1)))
        for label in sorted({o.label for o in group}):
            for members in _link([o for o in group if o.label == label], params.link_distance_m):
                element = _merge(obj, members, params)
                if element is not None and element.n_views >= need:
                    elements.append(element)
    return _resolve_overlaps(elements, params.link_distance_m)


def _link(group: list[ElementObservation], link_m: float) -> list[list[ElementObservation]]:
    """Connected groups of observations whose points come within link_m."""
    sparse = [voxel_downsample(o.points_world, link_m / 2) for o in group]
    points = np.concatenate(sparse)
    owner = np.concatenate([np.full(len(p), i) for i, p in enumerate(sparse)])
    pairs = cKDTree(points).query_pairs(link_m, output_type="ndarray")
    pairs = pairs[owner[pairs[:, 0]] != owner[pairs[:, 1]]]
    n = len(group)
    edges = np.unique(owner[pairs], axis=0) if len(pairs) else np.zeros((0, 2), np.int64)
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    labels = connected_components(graph, directed=False)[1]
    return [[group[i] for i in np.flatnonzero(labels == c)] for c in range(labels.max() + 1)]


def _merge(obj: int, members: list[ElementObservation], params: ElementFusionParams) -> FusedElement | None:
    label = members[0].label
    points = voxel_downsample(np.concatenate([o.points_world for o in members]), params.voxel_m)
    keep = dbscan(points, params.outlier_eps_m, 3) == 0
    if not keep.any():
        return None
    score = float(np.mean([o.score for o in members]))
    return FusedElement(obj, label, points[keep], score, tuple(members))


def _resolve_overlaps(elements: list[FusedElement], link_m: float) -> list[FusedElement]:
    """Drop the weaker of two elements that overlap in space: one element seen in two objects'
    crops, or one element given two labels in different views."""
    if len(elements) < 2:
        return elements
    strength = [(e.n_views, e.score, -i) for i, e in enumerate(elements)]
    order = sorted(range(len(elements)), key=lambda i: strength[i], reverse=True)
    kept: list[int] = []
    trees: dict[int, cKDTree] = {}
    for i in order:
        e = elements[i]
        clash = False
        for j in kept:
            tree = trees.setdefault(j, cKDTree(elements[j].points_world))
            if np.isfinite(tree.query(e.points_world, distance_upper_bound=link_m)[0]).mean() > 0.3:
                clash = True
                break
        if not clash:
            kept.append(i)
    return [elements[i] for i in sorted(kept)]
