"""Outlier removal per object instance with DBSCAN (paper IV-A, object node construction)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from artisg.errors import InputError
from artisg.graph.clustering import NOISE, dbscan


@dataclass(frozen=True)
class DenoiseParams:
    """DBSCAN outlier removal.

    Attributes:
        eps_m: neighbourhood radius [m]; a few voxel edges.
        min_samples: points (itself included) within eps_m that make a core point.
        min_cluster_fraction: clusters smaller than this share of the largest one are dropped
            as stray pieces of a neighbour; larger ones (a handle bar seen apart from its door)
            are kept.
    """

    eps_m: float = 0.03
    min_samples: int = 6
    min_cluster_fraction: float = 0.02

    def __post_init__(self):
        if not self.eps_m > 0:
            raise InputError(f"DenoiseParams.eps_m must be > 0 [m], got {self.eps_m}")
        if int(self.min_samples) < 1:
            raise InputError(f"DenoiseParams.min_samples must be >= 1, got {self.min_samples}")
        if not 0 <= self.min_cluster_fraction <= 1:
            raise InputError(f"DenoiseParams.min_cluster_fraction must lie in [0, 1], got {self.min_cluster_fraction}")


def denoise_instance(points_world: np.ndarray, params: DenoiseParams = DenoiseParams()) -> np.ndarray:
    """Keep mask (N,) bool of `points_world` (N, 3) [m]: DBSCAN noise and small stray clusters are dropped."""
    labels = dbscan(points_world, params.eps_m, params.min_samples)
    keep = labels != NOISE
    if not keep.any():
        return keep
    sizes = np.bincount(labels[keep])
    big = sizes >= params.min_cluster_fraction * sizes[0]
    return keep & big[np.where(keep, labels, 0)]
