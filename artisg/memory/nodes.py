"""Object and functional element nodes of the functional scene graph (paper section III)."""

from __future__ import annotations

import numbers
import re
import reprlib
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from artisg.errors import GraphError
from artisg.memory.articulation import Articulation, Trajectory, real_array

# Node ids are used in file keys and on the command line: keep them plain.
NODE_ID_PATTERN = re.compile(r"^[A-Za-z0-9_.:/-]{1,128}$")
ElementSource = Literal["seen", "interaction"]
ELEMENT_SOURCES: tuple[str, ...] = ("seen", "interaction")
# A joint state may exceed its articulation's range by this share of the range, plus the absolute slack below
# (float rounding of a value written as the range, a range refitted a little smaller): beyond, it is refused.
JOINT_STATE_RANGE_TOLERANCE = 0.01
JOINT_STATE_ABS_TOLERANCE = 1e-6  # [rad or m]


def check_node_id(node_id: str) -> str:
    if not isinstance(node_id, str) or not NODE_ID_PATTERN.fullmatch(node_id):  # match's $ allows a final newline
        raise GraphError(
            f"node id {reprlib.repr(node_id)} is not allowed: use 1-128 characters of letters, digits and _ . : / -"
        )
    return node_id


def check_joint_state(element_id: str, articulation: Articulation | None, value) -> float:
    """The joint state `value` of element `element_id` as a float [rad for a revolute, m for a prismatic
    articulation, from closed]: a finite real number in [0, range] (JOINT_STATE_RANGE_TOLERANCE of the range and
    JOINT_STATE_ABS_TOLERANCE beyond it allowed); 0 for an element without an articulation (nothing to measure it
    along).

    Raises:
        GraphError: one line naming the element, the value and the bounds.
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise GraphError(f"element {element_id}: joint_state must be a real number, got {reprlib.repr(value)}")
    v = float(value)
    if not np.isfinite(v):
        raise GraphError(f"element {element_id}: joint_state must be finite, got {v}")
    if articulation is None:
        if v != 0.0:
            raise GraphError(f"element {element_id}: joint_state {v:g} needs an articulation to stand open along; "
                             f"the element has none (joint_state must be 0)")
        return 0.0
    unit = "rad" if articulation.type == "revolute" else "m"
    hi = articulation.range * (1.0 + JOINT_STATE_RANGE_TOLERANCE) + JOINT_STATE_ABS_TOLERANCE
    if not (0.0 <= v <= hi):
        raise GraphError(f"element {element_id}: joint_state {v:g} {unit} is outside [0, {articulation.range:g}] "
                         f"{unit}, its articulation's range")
    return v


def _points(name: str, value) -> np.ndarray:
    p = real_array(f"{name} point cloud", value, np.float32)
    if p.ndim != 2 or p.shape[1] != 3:
        raise GraphError(f"{name} point cloud must have shape (N, 3), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise GraphError(f"{name} point cloud contains NaN or inf")
    return p


def _feature(name: str, value) -> np.ndarray:
    f = real_array(f"{name} feature", value, np.float32)
    if f.ndim != 1:
        raise GraphError(f"{name} feature must be a 1-D vector, got shape {f.shape}")
    if not np.all(np.isfinite(f)):
        raise GraphError(f"{name} feature contains NaN or inf")
    return f


@dataclass
class ObjectNode:
    """An object: category label, open-vocabulary feature and point cloud.

    Attributes:
        id: unique node id.
        label: category label, e.g. "microwave".
        feature: open-vocabulary feature vector, shape (D,), float32.
        points: object point cloud in the world frame [m], shape (N, 3), float32.
    """

    id: str
    label: str
    feature: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))

    def __post_init__(self):
        check_node_id(self.id)
        if not isinstance(self.label, str) or not self.label.strip():
            raise GraphError(f"object {self.id}: label must be a non-empty string")
        self.feature = _feature(f"object {self.id}", self.feature)
        self.points = _points(f"object {self.id}", self.points)

    @property
    def centroid(self) -> np.ndarray:
        """Centroid of the point cloud [m], shape (3,); NaN-free only if points exist."""
        if len(self.points) == 0:
            raise GraphError(f"object {self.id} has no points")
        return self.points.mean(axis=0).astype(float)


@dataclass
class ElementNode:
    """A functional element (handle, knob, button, edge...) under exactly one parent object.

    Attributes:
        id: unique node id.
        label: functional label, e.g. "handle".
        parent_id: id of the parent object node (the edge element -> object).
        feature: open-vocabulary feature vector, shape (D,), float32.
        points: element point cloud in the world frame [m], shape (N, 3), float32.
        articulation: how it moves, once known.
        trajectory: the demonstrated tip trajectory, once demonstrated.
        source: "seen" (found in the static scan) or "interaction" (discovered by a demonstration).
        n_demonstrations: how many demonstrations contributed to the articulation.
        joint_state: how far the articulation stands open now, from closed [rad for a revolute, m for a prismatic
            one], as the robot last left it (the opening its executor measured: executor.opened_parts); 0 = as
            scanned (closed). In [0, articulation.range] (check_joint_state); 0 without an articulation. Only the
            execution side writes it; the points, the articulation and the collision world stay as scanned.
    """

    id: str
    label: str
    parent_id: str
    feature: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))
    articulation: Articulation | None = None
    trajectory: Trajectory | None = None
    source: ElementSource = "seen"
    n_demonstrations: int = 0
    joint_state: float = 0.0

    def __post_init__(self):
        check_node_id(self.id)
        check_node_id(self.parent_id)
        if not isinstance(self.label, str) or not self.label.strip():
            raise GraphError(f"element {self.id}: label must be a non-empty string")
        if not isinstance(self.source, str) or self.source not in ELEMENT_SOURCES:
            raise GraphError(
                f"element {self.id}: source {reprlib.repr(self.source)} is not one of {', '.join(ELEMENT_SOURCES)}"
            )
        if self.articulation is not None and not isinstance(self.articulation, Articulation):
            raise GraphError(f"element {self.id}: articulation must be an Articulation")
        if self.trajectory is not None and not isinstance(self.trajectory, Trajectory):
            raise GraphError(f"element {self.id}: trajectory must be a Trajectory")
        n = self.n_demonstrations
        if isinstance(n, (bool, np.bool_)) or not isinstance(n, numbers.Integral) or n < 0:
            raise GraphError(f"element {self.id}: n_demonstrations must be an integer >= 0, got {reprlib.repr(n)}")
        self.n_demonstrations = int(self.n_demonstrations)
        self.joint_state = check_joint_state(self.id, self.articulation, self.joint_state)
        self.feature = _feature(f"element {self.id}", self.feature)
        self.points = _points(f"element {self.id}", self.points)

    @property
    def centroid(self) -> np.ndarray:
        """Centroid of the element [m], shape (3,): its points, else the first demonstrated pose."""
        if len(self.points):
            return self.points.mean(axis=0).astype(float)
        if self.trajectory is not None:
            return self.trajectory.positions[0].copy()
        raise GraphError(f"element {self.id} has neither points nor a trajectory")
