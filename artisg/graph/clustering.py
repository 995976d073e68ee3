"""DBSCAN clustering of point clouds on a k-d tree and sparse connected components (no scikit-learn)."""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

NOISE = -1  # label of points in no cluster


def _components(n: int, pairs: np.ndarray) -> np.ndarray:
    """Connected-component label per node (n,) of the graph with edges `pairs` (M, 2)."""
    if len(pairs) == 0:
        return np.arange(n)
    graph = coo_matrix((np.ones(len(pairs), np.int8), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(graph, directed=False)[1]


def neighbour_pairs(points: np.ndarray, radius_m: float) -> np.ndarray:
    """(M, 2) index pairs i < j of points (N, 3) [m] closer than `radius_m`."""
    return cKDTree(np.asarray(points, dtype=np.float64)).query_pairs(radius_m, output_type="ndarray")


def dbscan(points: np.ndarray, eps_m: float, min_samples: int, pairs: np.ndarray | None = None) -> np.ndarray:
    """DBSCAN labels (N,) of `points` (N, 3) [m]: 0, 1, ... by decreasing cluster size, NOISE for outliers.

    A core point has at least `min_samples` points (itself included) within `eps_m`;
    clusters are the connected core points plus the border points within `eps_m` of one
    (a border point next to several clusters joins the one of its nearest core).
    `pairs`: the `neighbour_pairs(points, eps_m)` if already computed.
    """
    points = np.asarray(points, dtype=np.float64)
    n = len(points)
    if n == 0:
        return np.zeros(0, np.int64)
    if pairs is None:
        pairs = neighbour_pairs(points, eps_m)
    degree = np.bincount(pairs.reshape(-1), minlength=n) + 1
    core = degree >= min_samples
    core_pairs = pairs[core[pairs[:, 0]] & core[pairs[:, 1]]]
    comp = _components(n, core_pairs)
    labels = np.full(n, NOISE, np.int64)
    labels[core] = comp[core]
    border = np.flatnonzero(~core)
    if len(border) and core.any():
        core_idx = np.flatnonzero(core)
        dist, nearest = cKDTree(points[core_idx]).query(points[border], distance_upper_bound=eps_m)
        hit = np.isfinite(dist)
        labels[border[hit]] = comp[core_idx[nearest[hit]]]
    return _relabel_by_size(labels)


def _relabel_by_size(labels: np.ndarray) -> np.ndarray:
    """Renumber non-noise labels 0, 1, ... by decreasing size (ties by first occurrence)."""
    out = np.full(len(labels), NOISE, np.int64)
    keep = labels != NOISE
    if not keep.any():
        return out
    uniq, inverse, counts = np.unique(labels[keep], return_inverse=True, return_counts=True)
    rank = np.empty(len(uniq), np.int64)
    rank[np.lexsort((uniq, -counts))] = np.arange(len(uniq))
    out[keep] = rank[inverse.reshape(-1)]
    return out
