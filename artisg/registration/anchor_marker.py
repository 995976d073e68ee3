"""The fixed anchor marker: one ArUco marker on a wall whose pose ties a demonstration's SLAM frame to the scan's."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from artisg.errors import InputError, RobotModelError
from robots.tracking_sphere import aruco_dictionary

ANCHOR_CORNER_ORDER: tuple[str, ...] = ("top_left", "top_right", "bottom_right", "bottom_left")


class AnchorMarkerError(InputError):
    """An anchor marker description is invalid (unknown dictionary, id out of range, bad side)."""


@dataclass(frozen=True)
class AnchorMarker:
    """The fixed ArUco marker on the wall that registers a demonstration to the scan frame.

    Marker frame: origin at the marker centre, x right and y up as seen facing it, z out of
    the wall (OpenCV's ArUco convention). ``side_m`` is the black square's side (its
    one-cell black border included).

    Attributes:
        dictionary: cv2.aruco predefined dictionary name, e.g. "DICT_4X4_50".
        marker_id: the marker's id in that dictionary.
        side_m: marker side [m].
    """

    dictionary: str
    marker_id: int
    side_m: float

    def __post_init__(self):
        try:
            n = aruco_dictionary(self.dictionary).bytesList.shape[0]
        except RobotModelError as exc:
            raise AnchorMarkerError(f"anchor: {exc}") from None
        if isinstance(self.marker_id, bool) or not isinstance(self.marker_id, (int, np.integer)) \
                or not 0 <= self.marker_id < n:
            raise AnchorMarkerError(f"anchor: marker id {self.marker_id!r} is not an integer in [0, {n}) "
                                    f"of {self.dictionary}")
        if isinstance(self.side_m, bool) or not isinstance(self.side_m, (int, float)) \
                or not (math.isfinite(self.side_m) and self.side_m > 0):
            raise AnchorMarkerError(f"anchor: marker side must be a number > 0 [m], got {self.side_m!r}")

    def corners_anchor(self) -> np.ndarray:
        """Marker corners in the marker frame [m], shape (4, 3), in cv2.aruco order (top-left first, clockwise)."""
        h = self.side_m / 2.0
        return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])

    def as_dict(self) -> dict:
        return {"dictionary": self.dictionary, "id": int(self.marker_id), "side_m": float(self.side_m),
                "frame": "origin at the marker centre, x right, y up (seen facing it), z out of the wall",
                "corner_order": list(ANCHOR_CORNER_ORDER)}

    @classmethod
    def from_dict(cls, doc) -> "AnchorMarker":
        """Parse ``{"dictionary", "id", "side_m"}`` (as written by `as_dict`)."""
        if not isinstance(doc, dict):
            raise AnchorMarkerError("anchor must be an object {dictionary, id, side_m}")
        return cls(doc.get("dictionary"), doc.get("id"), doc.get("side_m"))
