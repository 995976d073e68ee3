"""A bar handle along its door's hinge turns in a pinching hand: the roll the demonstration's hand made with it is
not part of the task.

A parallel gripper pinching a round bar holds it at two pads across the bar. Where the bar lies along the
door's hinge (a dishwasher's or an oven's horizontal bar, a fridge's vertical one), the door's rotation about
the hinge carries the bar round its own axis too, and a hand that does not turn with the door lets the bar
turn between its pads: the grasp point's path, the door's opening and the pads' hold are the same. A person's
hand turns with the door (the demonstration shows it); a Panda following a drop-down door's leaf down to the
floor, or a fridge's door round beside its hinge, runs out of wrist. So where the demonstrated orientation is
out of reach, the planner tries the same path with the hand held at its grasp orientation while the door turns
its first GRIP_ROLLS_RAD (each in turn), then turning with it (``rolled_pull``; executor.planner.plan_open).

Only for a pinched element labelled a handle whose points form a bar (``BAR_ELONGATION`` and
``MIN_BAR_LENGTH_M``) along a revolute hinge, held across the bar, the hinge within ``BAR_AXIS_TOL_RAD`` of
both the bar and the demonstrated hand's bar direction (``rolls_in_grip``): a knob, a door edge the hand
pinches (a microwave revealed by the demonstration) or a bar across its hinge would be wrenched, not rolled.
Everything comes from the graph: the element's points and label, its articulation, the demonstrated path.

Why 30 and 40 deg: the Panda hand reaches 0.1 m to each side along its fingers' closing direction about 6 cm
behind the pads. Rolled by phi about the bar, its edge comes y sin(phi) - z cos(phi) towards the face the bar
stands off: within the bar's 4-5.5 cm standoff up to about 50 deg, within the 3 cm the planner's leaf model
keeps (executor.moving_part, against which the rolled hand is checked) up to about 45 deg. Over the bar handles
of two whole-scene development memories and three rollout cases that did not open whole, a roll of 30 deg
planned the furthest opening for four (an oven, a wall cabinet, a flip box, a dishwasher), 40 deg for three (a
fridge and two wall cabinets; 45 deg for none): docs/executor_planning.md. Rolls are tried only where the
memory has a collision world (the moving part the hand is checked against is built from it).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from artisg.memory import Articulation, ElementNode
from executor.path_repair import opening_along
from executor.retarget import Grasp

# The rolls of the bar between the pads the planner tries, in turn, after the demonstrated orientation [rad].
GRIP_ROLLS_RAD = (math.radians(30.0), math.radians(40.0))
# The element's points form a bar: at least MIN_BAR_POINTS (fewer give no direction worth trusting; a scanned
# handle has 300-1300), its longest extent MIN_BAR_LENGTH_M (the catalogue's bars are 0.16-0.6 m; a knob is
# 4 cm) and BAR_ELONGATION times its second (rms extents; a capsule bar scanned from the front is 6-27 times).
MIN_BAR_POINTS = 20
MIN_BAR_LENGTH_M = 0.08
BAR_ELONGATION = 3.0
# The bar, and the demonstrated hand's bar direction (its tip y axis), lie along the hinge within this [rad]: the
# development memories' are within 4 deg; 15 leaves room for a real scan's error (at 15 deg a 40 deg roll also
# turns the bar about 10 deg across the pads).
BAR_AXIS_TOL_RAD = math.radians(15.0)
BAR_LABEL = "handle"
TIP_BAR_AXIS = 1  # the UMI tip frame's y axis runs along the gap between its fingers (retarget.T_TIP_TCP)


def bar_direction(points_world: np.ndarray) -> np.ndarray | None:
    """The unit direction of a bar's points (N, 3) [m, world], or None where they form no bar (module doc)."""
    p = np.asarray(points_world, dtype=float).reshape(-1, 3)
    if len(p) < MIN_BAR_POINTS:
        return None
    c = p - p.mean(axis=0)
    var, vecs = np.linalg.eigh(c.T @ c / len(p))
    major = vecs[:, 2]
    length = float(np.ptp(c @ major))
    if length < MIN_BAR_LENGTH_M or var[2] < BAR_ELONGATION ** 2 * max(var[1], 1e-12):
        return None
    return major


def rolls_in_grip(element: ElementNode, articulation: Articulation | None, grasp: Grasp,
                  T_world_tip: np.ndarray) -> bool:
    """Whether the pinched `element`, grasped at the tip pose T_world_tip (4x4, world), is a bar along its
    revolute hinge held across the bar (module doc), so that the door may turn it between the pads."""
    if (articulation is None or articulation.type != "revolute" or grasp.mode != "pinch"
            or element.label != BAR_LABEL):
        return False
    bar = bar_direction(element.points)
    if bar is None:
        return False
    a = np.asarray(articulation.axis_direction, dtype=float)
    a = a / np.linalg.norm(a)
    held = np.asarray(T_world_tip, dtype=float)[:3, TIP_BAR_AXIS]
    cos_tol = math.cos(BAR_AXIS_TOL_RAD)
    return abs(float(bar @ a)) >= cos_tol and abs(float(held @ a)) / float(np.linalg.norm(held)) >= cos_tol


def rolled_pull(T_world_tip: np.ndarray, articulation: Articulation, max_roll_rad: float) -> tuple[np.ndarray, float]:
    """The pull (M, 4, 4) with the hand held at its first pose's orientation while the door turns its first
    `max_roll_rad` [rad], then turning with it (the bar rolled that far between the pads): every pose's
    orientation turned back about the hinge axis by the door's opening there (opening_along), at most
    `max_roll_rad`; positions unchanged. Returns (poses, the largest roll applied [rad])."""
    T = np.array(T_world_tip, dtype=float)
    a = np.asarray(articulation.axis_direction, dtype=float)
    a = a / np.linalg.norm(a)
    roll = np.clip(opening_along(T, articulation), 0.0, max_roll_rad)  # (M,) [rad]
    T[:, :3, :3] = Rotation.from_rotvec(-roll[:, None] * a).as_matrix() @ T[:, :3, :3]
    return T, float(roll.max(initial=0.0))
