"""ObjectAsset: one procedurally built object in its own MjSpec, before it is placed in a scene.

Object frame (all catalogue kinds): origin at the centre of the bottom face of the
closed object's box, +x the front normal (towards the person using it), +y to the
right of a person facing the front, +z up. Lengths in metres, angles in radians.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from artisg.sim.ground_truth import ElementLabel


@dataclass(frozen=True)
class JointSpec:
    """An articulated joint by its local name; the joint value is `closed` at rest and grows to `open`."""

    name: str
    closed: float
    open: float


@dataclass(frozen=True)
class ElementSpec:
    """A functional element by local names.

    Attributes:
        name: local element name, e.g. "handle_0"; its first geom carries the same name
            and its centre is the grasp point.
        label: "handle", "knob", "button" or "edge".
        detail: finer description, e.g. "bar handle".
        geoms: local geom names, the grasped/pressed geom first.
        visible: False for inconspicuous elements (drawn in a hidden geom group).
        joint: local name of the joint it moves, or None.
    """

    name: str
    label: ElementLabel
    detail: str
    geoms: tuple[str, ...]
    visible: bool
    joint: str | None


@dataclass
class ObjectAsset:
    """A built object, ready to be attached to a scene spec.

    Attributes:
        kind: catalogue kind, e.g. "flip_box".
        label: category name, e.g. "box".
        spec: MjSpec whose world holds one root body named "root"; names are local
            (the scene prefixes them with "<object_id>/").
        size: (depth, width, height) of the closed object's box without handles [m].
        aabb: (2, 3) min/max corners of all geoms in the object frame, handles included [m].
        joints: articulated joints, all closed at value 0 (qpos0).
        elements: functional elements.
    """

    kind: str
    label: str
    spec: mujoco.MjSpec
    size: np.ndarray
    aabb: np.ndarray
    joints: tuple[JointSpec, ...]
    elements: tuple[ElementSpec, ...]

    @property
    def depth(self) -> float:
        return float(self.size[0])

    @property
    def width(self) -> float:
        return float(self.size[1])

    @property
    def height(self) -> float:
        return float(self.size[2])
