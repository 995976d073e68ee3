"""Articulation estimation: from a demonstrated tip track to a prismatic or revolute joint (paper IV-B)."""

from artisg.articulation.estimator import (
    ArticulationEstimate,
    EstimatorOptions,
    estimate_articulation,
    estimate_from_trajectory,
)
from artisg.articulation.track_file import load_track

__all__ = [
    "ArticulationEstimate",
    "EstimatorOptions",
    "estimate_articulation",
    "estimate_from_trajectory",
    "load_track",
]
