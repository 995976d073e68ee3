"""Deterministic colours for recordings: the same node, label or series gets the same colour in every run."""

from __future__ import annotations

import hashlib

import numpy as np

# Tableau-like qualitative palette (RGB, 0-255): distinct on the viewer's dark background.
PALETTE = np.array([
    (78, 121, 167), (242, 142, 43), (225, 87, 89), (118, 183, 178), (89, 161, 79),
    (237, 201, 72), (176, 122, 161), (255, 157, 167), (156, 117, 95), (186, 176, 172),
], dtype=np.uint8)
# Element kinds the detectors and demonstrations produce; other labels hash into the palette.
ELEMENT_KIND_COLORS = {
    "handle": (255, 196, 0),
    "knob": (0, 200, 255),
    "button": (255, 64, 160),
    "edge": (160, 255, 64),
}
INTERACTION_COLOR = (255, 255, 255)  # outline of elements discovered by a demonstration
PLANNED_COLOR = (120, 170, 255)
EXECUTED_COLOR = (255, 120, 60)
RAW_COLOR = (255, 80, 80)
FILTERED_COLOR = (80, 255, 120)
JOINT_TYPE_COLORS = {"revolute": (255, 90, 200), "prismatic": (90, 200, 255)}


def indexed_color(i: int) -> tuple[int, int, int]:
    """The i-th palette colour (cycles)."""
    return tuple(int(c) for c in PALETTE[int(i) % len(PALETTE)])


def label_color(label: str) -> tuple[int, int, int]:
    """A colour for an element kind: fixed for known kinds, else a stable hash of the label (not Python's hash())."""
    if label in ELEMENT_KIND_COLORS:
        return ELEMENT_KIND_COLORS[label]
    h = int.from_bytes(hashlib.sha1(label.encode()).digest()[:4], "big")
    return indexed_color(h)
# The collision world (artisg.recording.world): occupied voxels (shaded by height), the unknown frontier.
OCCUPIED_COLOR = (170, 175, 190)
UNKNOWN_COLOR = (120, 80, 200)
CONTACT_COLOR = (255, 30, 30)  # a contact reflex's stop, a planning failure's scene collision
FLOOR_BAND_COLOR = (110, 110, 110)  # arm spheres the floor slab judges, not the voxels
