"""Scene-graph initialisation from a scan (paper IV-A): fused cloud, object nodes, top-k frames, element nodes."""

from artisg.graph.builder import BuildParams, NoObjectsError, build_graph
from artisg.graph.element_detector import DepthRegionDetector, ElementDetector, ElementMask
from artisg.graph.segmenter import GeometricSegmenter, Instance, InstanceSegmenter, LabelReadingSegmenter

__all__ = [
    "BuildParams",
    "DepthRegionDetector",
    "ElementDetector",
    "ElementMask",
    "GeometricSegmenter",
    "Instance",
    "InstanceSegmenter",
    "LabelReadingSegmenter",
    "NoObjectsError",
    "build_graph",
]
