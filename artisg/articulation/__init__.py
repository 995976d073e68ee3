"""Articulation estimation: from a demonstrated tip track to a prismatic or revolute joint (paper IV-B)."""

from artisg.articulation.estimator import (
    ArticulationEstimate,
    EstimatorOptions,
    estimate_articulation,
    estimate_from_trajectory,
)
from artisg.articulation.track_file import estimate_track_file, load_track

__all__ = [
    "ArticulationEstimate",
    "EstimatorOptions",
    "estimate_articulation",
    "estimate_from_trajectory",
    "estimate_track_file",
    "load_track",
]
