"""The space a revolute door sweeps while the planned pull opens it, as points in the world frame [m].

The planning model's obstacle boxes are the furniture as scanned (closed). A door held at its handle
swings out through the space in front, and the arm's base (panda_link0, link1 and the lift column) cannot
move out of its way: a base inside that space is struck by the door (a fridge door hit panda_link1 at 65 %
of its opening, 120-140 N). Placement therefore keeps the base body clear of these points.

The door is modelled from the graph alone: a panel from the joint axis out to the handle's radius plus
DOOR_EDGE_MARGIN_M, turned through the angles the planned grasp-point path passes. Along the axis it spans
the parent object's extent (its point cloud), cut half-way to any other element of the object that lies
beyond the grasped one along the axis, in line with it (a fridge's freezer door above its main door: each
has its handle; ``door_axial_extent``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from artisg.errors import InputError

# A handle sits a few centimetres in from the door's free edge; the panel is taken this far past it [m].
DOOR_EDGE_MARGIN_M = 0.08
SWEEP_ANGLE_STEP_RAD = 0.05  # door positions sampled along the opening (~3 deg)
SWEEP_RADIAL_STEP_M = 0.04  # point spacing across the panel, from the axis out [m]
SWEEP_AXIAL_STEP_M = 0.05  # point spacing along the axis [m]
# Another element splits the door's extent only if it lies at least this far beyond the grasped one along
# the axis (two detections of one long bar handle lie end to end) [m] ...
DOOR_SPLIT_GAP_M = 0.05
# ... and within this of the grasped element's line along the axis (a handle on the same edge) [m].
DOOR_SPLIT_OFFSET_M = 0.15


def door_axial_extent(axis_point_world: np.ndarray, axis_direction_world: np.ndarray,
                      element_points_world: np.ndarray, object_points_world: np.ndarray,
                      other_elements_world: list[np.ndarray] = ()) -> tuple[float, float]:
    """The door's extent (lo, hi) [m] along the unit axis from axis_point: the object's points (P, 3), cut
    half-way to each other element (its points (Q, 3)) that lies DOOR_SPLIT_GAP_M or more beyond the grasped
    element (points (E, 3), E >= 1) along the axis and within DOOR_SPLIT_OFFSET_M of its line."""
    c = np.asarray(axis_point_world, dtype=float).reshape(3)
    a = np.asarray(axis_direction_world, dtype=float).reshape(3)
    a = a / np.linalg.norm(a)
    along = lambda p: (np.asarray(p, dtype=float).reshape(-1, 3) - c) @ a
    across = lambda p: (np.asarray(p, dtype=float).reshape(-1, 3) - c) - np.outer(along(p), a)
    s_obj, s_el = along(object_points_world), along(element_points_world)
    lo, hi = float(s_obj.min()), float(s_obj.max())
    e_lo, e_hi = float(s_el.min()), float(s_el.max())
    line = across(element_points_world).mean(axis=0)
    for pts in other_elements_world:
        if not len(pts) or np.linalg.norm(across(pts).mean(axis=0) - line) > DOOR_SPLIT_OFFSET_M:
            continue
        s_o = along(pts)
        if s_o.min() - e_hi >= DOOR_SPLIT_GAP_M:
            hi = min(hi, 0.5 * (e_hi + float(s_o.min())))
        elif e_lo - s_o.max() >= DOOR_SPLIT_GAP_M:
            lo = max(lo, 0.5 * (e_lo + float(s_o.max())))
    return min(lo, e_lo), max(hi, e_hi)


@dataclass(frozen=True)
class DoorSweep:
    """Points on a swinging door and where the hand is meanwhile.

    Attributes:
        points_world: points on the door panel [m], shape (K, 3).
        grasp_world: the grasp point at the door position of each point [m], shape (K, 3): the arm reaches
            towards it, which orients its shoulder housing (executor.placement.swept_base).
    """

    points_world: np.ndarray
    grasp_world: np.ndarray

    def __len__(self) -> int:
        return len(self.points_world)


def door_sweep_points(axis_point_world: np.ndarray, axis_direction_world: np.ndarray,
                      grasp_path_world: np.ndarray, axial_extent_m: tuple[float, float], *,
                      edge_margin_m: float = DOOR_EDGE_MARGIN_M) -> DoorSweep:
    """Points [m, world] on the door panel at the door positions a grasp-point path (N, 3) passes.

    Args:
        axis_point_world, axis_direction_world: the revolute joint axis (a point on it, its direction).
        grasp_path_world: the grasp point along the planned pull [m], (N, 3), N >= 1.
        axial_extent_m: the door's extent (lo, hi) [m] along the unit axis from axis_point (door_axial_extent).
        edge_margin_m: how far the panel reaches past the grasp point's radius [m].
    """
    c = np.asarray(axis_point_world, dtype=float).reshape(3)
    a = np.asarray(axis_direction_world, dtype=float).reshape(3)
    norm = np.linalg.norm(a)
    path = np.asarray(grasp_path_world, dtype=float)
    if not (np.isfinite(norm) and norm > 1e-9):
        raise InputError(f"door axis direction must be a finite non-zero vector, got {a.tolist()}")
    lo, hi = (float(x) for x in axial_extent_m)
    if path.ndim != 2 or path.shape[1] != 3 or not len(path) or not (np.isfinite(lo) and np.isfinite(hi)
                                                                      and lo <= hi):
        raise InputError(f"door sweep needs a grasp path (N, 3) and an axial extent lo <= hi, got {path.shape} "
                         f"and {axial_extent_m!r}")
    a = a / norm
    rel = path - c
    radial = rel - np.outer(rel @ a, a)  # (N, 3), perpendicular to the axis
    r = np.linalg.norm(radial, axis=1)
    keep = r > 1e-6
    if not np.any(keep):
        return DoorSweep(np.zeros((0, 3)), np.zeros((0, 3)))
    radial, r, path = radial[keep], r[keep], path[keep]
    u = radial / r[:, None]
    # Door positions every SWEEP_ANGLE_STEP_RAD along the path (the first and last always).
    turn = np.r_[0.0, np.cumsum(np.arccos(np.clip(np.einsum("ij,ij->i", u[1:], u[:-1]), -1.0, 1.0)))]
    pick = np.unique(np.searchsorted(turn, np.arange(0.0, turn[-1] + 1e-12, SWEEP_ANGLE_STEP_RAD)).clip(0, len(u) - 1))
    pick = np.union1d(pick, [len(u) - 1])
    r_out = float(r.max()) + edge_margin_m
    t = np.linspace(0.0, r_out, max(2, int(np.ceil(r_out / SWEEP_RADIAL_STEP_M)) + 1))
    s = np.linspace(lo, hi, max(2, int(np.ceil((hi - lo) / SWEEP_AXIAL_STEP_M)) + 1))
    pts = (c[None, None, None, :] + u[pick][:, None, None, :] * t[None, :, None, None]
           + a[None, None, None, :] * s[None, None, :, None])
    grasp = np.broadcast_to(path[pick][:, None, None, :], pts.shape)
    return DoorSweep(pts.reshape(-1, 3), grasp.reshape(-1, 3).copy())
