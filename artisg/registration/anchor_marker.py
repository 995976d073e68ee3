"""The fixed anchor marker: one ArUco marker on a wall whose pose ties a demonstration's SLAM frame to the scan's."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from artisg.errors import InputError, RobotModelError
from artisg.strict_json import brief
from robots.tracking_sphere import aruco_dictionary

ANCHOR_CORNER_ORDER: tuple[str, ...] = ("top_left", "top_right", "bottom_right", "bottom_left")
# Under 1 cm a wall marker spans too few pixels to be located from where a scan or a demonstration looks [m].
MIN_ANCHOR_SIDE_M = 0.01
# No wall print is larger; a bigger side is a size in mm or cm written as metres [m].
MAX_ANCHOR_SIDE_M = 2.0
# The free-text "frame" note that `as_dict` writes [characters].
MAX_FRAME_NOTE_CHARS = 200
_REQUIRED_KEYS: tuple[str, ...] = ("dictionary", "id", "side_m")
_OPTIONAL_KEYS: tuple[str, ...] = ("frame", "corner_order")  # written by as_dict, for the reader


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
            raise AnchorMarkerError(f"anchor: dictionary: {exc}") from None
        mid = self.marker_id
        if isinstance(mid, (bool, np.bool_)) or not isinstance(mid, (int, np.integer)) or not 0 <= mid < n:
            raise AnchorMarkerError(f"anchor: marker id {brief(mid)} is not an integer in [0, {n}) of {self.dictionary}")
        side = self.side_m
        # compared before any float(): a huge int must not overflow, NaN fails every comparison
        if isinstance(side, (bool, np.bool_)) or not isinstance(side, (int, float, np.integer, np.floating)) \
                or not MIN_ANCHOR_SIDE_M <= side <= MAX_ANCHOR_SIDE_M:
            raise AnchorMarkerError(f"anchor: marker side must be a number in [{MIN_ANCHOR_SIDE_M}, "
                                    f"{MAX_ANCHOR_SIDE_M}] [m], got {brief(side)}")
        object.__setattr__(self, "marker_id", int(mid))
        object.__setattr__(self, "side_m", float(side))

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
        """Parse ``{"dictionary", "id", "side_m"}`` and the optional "frame" and "corner_order" that `as_dict` writes.

        Raises AnchorMarkerError for a missing or unknown key, a corner_order other than ANCHOR_CORNER_ORDER,
        or a field AnchorMarker refuses.
        """
        allowed = _REQUIRED_KEYS + _OPTIONAL_KEYS
        if not isinstance(doc, dict):
            raise AnchorMarkerError(f"anchor must be an object with keys {', '.join(allowed)}, got {brief(doc)}")
        unknown = [k for k in doc if k not in allowed]
        if unknown:
            raise AnchorMarkerError(f"anchor: unknown key {brief(unknown[0])}; allowed: {', '.join(allowed)}")
        missing = [k for k in _REQUIRED_KEYS if k not in doc]
        if missing:
            raise AnchorMarkerError(f"anchor: missing key {missing[0]!r}; required: {', '.join(_REQUIRED_KEYS)}")
        order = doc.get("corner_order", list(ANCHOR_CORNER_ORDER))
        if not isinstance(order, list) or order != list(ANCHOR_CORNER_ORDER):  # a numpy value compares elementwise
            raise AnchorMarkerError(f"anchor: corner_order must be {list(ANCHOR_CORNER_ORDER)}, "
                                    f"got {brief(doc['corner_order'])}")
        frame = doc.get("frame", "")
        if not isinstance(frame, str) or len(frame) > MAX_FRAME_NOTE_CHARS:
            raise AnchorMarkerError(f"anchor: frame must be a note of at most {MAX_FRAME_NOTE_CHARS} characters, "
                                    f"got {brief(frame)}")
        return cls(doc["dictionary"], doc["id"], doc["side_m"])
