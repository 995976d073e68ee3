"""Ground truth of a simulated scene: objects, functional elements and joints, in the world frame.

Only the simulator (``artisg.sim``) and the evaluators may read these types.
Perception, tracking, estimation, refinement and execution take sensor data and
the scene graph instead; ``tests/test_ground_truth_isolation.py`` enforces it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

JointType = Literal["prismatic", "revolute"]
ElementLabel = Literal["handle", "knob", "button", "edge"]


@dataclass(frozen=True)
class JointTruth:
    """One articulated joint of an object.

    Attributes:
        name: MuJoCo joint name.
        type: "prismatic" or "revolute".
        point_world: a point on the joint axis in the world frame [m], shape (3,).
            For revolute joints the point on the hinge line nearest the part's centre.
        direction_world: unit axis direction in the world frame, shape (3,),
            signed so that increasing the joint value opens the part.
        range: (closed, open) joint values [m] or [rad]; closed is the rest value.
    """

    name: str
    type: JointType
    point_world: np.ndarray
    direction_world: np.ndarray
    range: tuple[float, float]


@dataclass(frozen=True)
class ElementTruth:
    """A functional element: what a hand grasps, turns or presses.

    Attributes:
        id: unique in the scene, e.g. "microwave_0/edge_0".
        label: "handle", "knob", "button" or "edge" (an edge pull on a door that has no handle).
        detail: finer description, e.g. "bar handle", "long bar handle", "round knob", "push button".
        object_id: id of the parent object.
        geom_names: MuJoCo geoms that make up the element (for "edge" elements a thin
            invisible strip along the pulled edge of the door, in a hidden geom group).
        visible: False for inconspicuous elements that only a demonstration reveals.
        joint: name of the joint this element moves, or None (e.g. a push button).
        grasp_point_world: where a hand grasps or presses it at the closed state [m], shape (3,).
    """

    id: str
    label: ElementLabel
    detail: str
    object_id: str
    geom_names: tuple[str, ...]
    visible: bool
    joint: str | None
    grasp_point_world: np.ndarray


@dataclass(frozen=True)
class ObjectTruth:
    """An object of the scene.

    Attributes:
        id: unique in the scene, e.g. "microwave_0".
        label: category name, e.g. "microwave", "refrigerator", "cabinet".
        kind: catalogue kind it was built from (e.g. "flip_box"); "user" for user MJCF scenes.
        body_name: MuJoCo root body of the object.
        geom_names: all geoms of the object, elements included.
        joints: articulated joints of the object.
        elements: functional elements of the object.
    """

    id: str
    label: str
    kind: str
    body_name: str
    geom_names: tuple[str, ...]
    joints: tuple[JointTruth, ...] = ()
    elements: tuple[ElementTruth, ...] = field(default_factory=tuple)


@dataclass(frozen=True)
class SceneTruth:
    """Ground truth of a whole scene."""

    scene: str
    seed: int
    objects: tuple[ObjectTruth, ...]

    def object(self, object_id: str) -> ObjectTruth:
        for obj in self.objects:
            if obj.id == object_id:
                return obj
        raise KeyError(object_id)

    @property
    def elements(self) -> tuple[ElementTruth, ...]:
        return tuple(e for o in self.objects for e in o.elements)

    @property
    def joints(self) -> tuple[JointTruth, ...]:
        return tuple(j for o in self.objects for j in o.joints)
