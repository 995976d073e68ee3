"""The target's moving part while the arm opens it: its leaf as a box that turns (or slides) with the articulation.

The collision world is the scene as scanned, the target closed. As the pull opens a door, the leaf swings out into
the room beside the arm (a fridge door: round to the forearm's side); the boxes and the world hold it where it
was. ``MovingPart`` is the leaf from the graph alone: a slab from the joint axis out past the handle
(executor.sweep's radius, DOOR_EDGE_MARGIN_M), from HANDLE_STANDOFF_M behind the grasp point LEAF_THICKNESS_M into
the door, along the axis over the door's extent (planner.door_extent). ``box_at(opening)`` turns it about the
axis (revolute) or slides it along it (prismatic: the drawer's front). The planner checks the arm's links (not
the hand and fingers holding the handle; the hand too where the pull lets a bar handle roll in the grip,
executor.bar_grip) against it at the opening of every configuration of the grasp, pull,
release and retreat (``executor.scene_collision.SceneCollision.part_clearance``).

The closed leaf stays in the collision world: it lies behind the grasp point, where no link goes while the part
opens (cutting it out costs a new distance field, ~1.5 s). Frames: world [m, rad].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from artisg.errors import InputError
from artisg.memory import Articulation
from executor.obstacles import ObstacleBox
from executor.sweep import DOOR_EDGE_MARGIN_M

# A bar handle stands off its door; the hand holds it there: the leaf starts this far behind the grasp point [m].
HANDLE_STANDOFF_M = 0.03
LEAF_THICKNESS_M = 0.05  # a cabinet or fridge door, its inner panel included [m]
# A drawer's front, modelled as far as the graph shows it: this far to either side of the handle and above and
# below it [m] (the catalogue's drawer fronts are 0.3-0.6 m wide, 0.15-0.3 m tall).
DRAWER_FRONT_HALF_WIDTH_M = 0.15
DRAWER_FRONT_HALF_HEIGHT_M = 0.06


@dataclass(frozen=True)
class MovingPart:
    """A leaf (or drawer front) as an oriented box, closed, and the articulation that moves it.

    Attributes:
        closed: the box at opening 0 (world frame).
        articulation: the element's articulation (axis in the world).
    """

    closed: ObstacleBox
    articulation: Articulation

    def box_at(self, opening: float) -> ObstacleBox:
        """The box at an opening [rad or m] from closed."""
        a = np.asarray(self.articulation.axis_direction, dtype=float)
        a = a / np.linalg.norm(a)
        T = np.array(self.closed.T_world_box, dtype=float)
        if self.articulation.type == "revolute":
            R = Rotation.from_rotvec(a * float(opening)).as_matrix()
            c = np.asarray(self.articulation.axis_point, dtype=float)
            T[:3, :3] = R @ T[:3, :3]
            T[:3, 3] = c + R @ (T[:3, 3] - c)
        else:
            T[:3, 3] = T[:3, 3] + a * float(opening)
        return ObstacleBox(self.closed.object_id, T, self.closed.half_extents_m)


    def poses_at(self, openings: np.ndarray) -> np.ndarray:
        """The box's poses T_world_box (K, 4, 4) at openings (K,) [rad or m]."""
        o = np.asarray(openings, dtype=float).reshape(-1)
        a = np.asarray(self.articulation.axis_direction, dtype=float)
        a = a / np.linalg.norm(a)
        T0 = np.asarray(self.closed.T_world_box, dtype=float)
        T = np.repeat(T0[None], len(o), axis=0)
        if self.articulation.type == "revolute":
            R = Rotation.from_rotvec(o[:, None] * a).as_matrix()  # (K, 3, 3)
            c = np.asarray(self.articulation.axis_point, dtype=float)
            T[:, :3, :3] = R @ T0[:3, :3]
            T[:, :3, 3] = c + R @ (T0[:3, 3] - c)
        else:
            T[:, :3, 3] = T0[:3, 3] + o[:, None] * a
        return T

    def distance(self, points_world: np.ndarray, openings: np.ndarray) -> np.ndarray:
        """Signed distance [m] (N,) of points (N, 3) in the world to the box, each at its opening (N,) [rad or m]."""
        values, which = np.unique(np.asarray(openings, dtype=float).reshape(-1), return_inverse=True)
        T = self.poses_at(values)[which]  # one pose per distinct opening (a configuration's points share one)
        local = np.einsum("nji,nj->ni", T[:, :3, :3], np.asarray(points_world, dtype=float) - T[:, :3, 3])
        q = np.abs(local) - self.closed.half_extents_m
        return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)


def box_distance(points_world: np.ndarray, box: ObstacleBox) -> np.ndarray:
    """Signed distance [m] (N,) of points (N, 3) in the world to an oriented box (negative inside)."""
    local = (np.asarray(points_world, dtype=float) - box.T_world_box[:3, 3]) @ box.T_world_box[:3, :3]
    q = np.abs(local) - box.half_extents_m
    return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)


def moving_part(art: Articulation, T_world_tip_grasp: np.ndarray, axial_extent_m: tuple[float, float],
                name: str = "moving_part") -> MovingPart:
    """The part the grasp at T_world_tip_grasp (4x4, z = approach into the part) moves along ``art``.

    Revolute: the leaf from the axis out to the grasp point's radius + DOOR_EDGE_MARGIN_M, across from
    HANDLE_STANDOFF_M behind the grasp point LEAF_THICKNESS_M deep, along the axis over axial_extent_m (lo, hi)
    from art.axis_point. Prismatic: the front around the handle, DRAWER_FRONT_HALF_WIDTH_M x
    DRAWER_FRONT_HALF_HEIGHT_M, LEAF_THICKNESS_M deep behind the standoff.
    """
    T = np.asarray(T_world_tip_grasp, dtype=float)
    g, approach = T[:3, 3], T[:3, 2] / np.linalg.norm(T[:3, 2])
    a = np.asarray(art.axis_direction, dtype=float)
    a = a / np.linalg.norm(a)
    B = np.eye(4)
    if art.type == "revolute":
        c = np.asarray(art.axis_point, dtype=float)
        radial = (g - c) - a * ((g - c) @ a)
        r = float(np.linalg.norm(radial))
        if r < 1e-6:
            raise InputError("the grasp point lies on the joint axis: no leaf to model")
        u = radial / r
        n_in = np.cross(a, u)
        if n_in @ approach < 0:
            n_in = -n_in
        lo, hi = (float(x) for x in axial_extent_m)
        r_out = r + DOOR_EDGE_MARGIN_M
        B[:3, 0], B[:3, 1], B[:3, 2] = u, n_in, np.cross(u, n_in)
        B[:3, 3] = c + u * (0.5 * r_out) + n_in * (HANDLE_STANDOFF_M + 0.5 * LEAF_THICKNESS_M) + a * (0.5 * (lo + hi))
        half = np.array([0.5 * r_out, 0.5 * LEAF_THICKNESS_M, 0.5 * abs(hi - lo)])
    else:
        # The front's plane is across the approach; its width along the tip's x (the handle bar), height along y.
        x = T[:3, 0] - approach * (T[:3, 0] @ approach)
        x = x / np.linalg.norm(x)
        B[:3, 0], B[:3, 1], B[:3, 2] = x, np.cross(approach, x), approach
        B[:3, 3] = g + approach * (HANDLE_STANDOFF_M + 0.5 * LEAF_THICKNESS_M)
        half = np.array([DRAWER_FRONT_HALF_WIDTH_M, DRAWER_FRONT_HALF_HEIGHT_M, 0.5 * LEAF_THICKNESS_M])
    return MovingPart(ObstacleBox(name, B, half), art)
