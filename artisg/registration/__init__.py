"""Registration of camera streams to one world frame through a fixed wall marker (the anchor)."""

from artisg.registration.anchor_marker import ANCHOR_CORNER_ORDER, AnchorMarker, AnchorMarkerError
from artisg.registration.anchor_pose import (AnchorDetector, AnchorNotFound, AnchorObservation, anchor_sightings,
                                             locate_anchor)
from artisg.registration.demo_registration import (FRAMES, Registration, anchor_pose_from_meta, check_pose,
                                                    register_demo, yaw_translation_fit)

__all__ = ["ANCHOR_CORNER_ORDER", "AnchorDetector", "AnchorMarker", "AnchorMarkerError", "AnchorNotFound",
           "AnchorObservation", "FRAMES", "Registration", "anchor_pose_from_meta", "anchor_sightings", "check_pose",
           "locate_anchor", "register_demo", "yaw_translation_fit"]
