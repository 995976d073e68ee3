"""Static-inference baseline (the paper's GFlow row): guess an element's articulation from appearance alone.

No demonstration is used: the guess comes from the static scan of the element and its parent
object, both in the world frame [m] with z up, and from the rules a person would apply.

Cues (all in the world frame, z up):

* Front face of the parent: the object's horizontal footprint is boxed by its minimum-area
  rectangle; of its four horizontal face normals the one the element protrudes furthest beyond
  (ties broken by the direction from the object's centroid toward the element) is the front.
  The normal is then refined by a plane fit of the front-face points near the element and kept
  horizontal. It points out of the object into the free room.
* Front frame: ``normal`` (outward), ``right = z x normal`` (the viewer's right when facing the
  front) and ``z``; the front's lateral [m] and vertical [m] extents come from its points.
* Element shape: PCA of its points in the front plane gives the long axis (vertical or
  horizontal) and its length [m]; a bar is one at least ``ELONGATION_RATIO`` times longer than wide.
* Element position on the front: the fraction across the width / height; within
  ``EDGE_FRACTION`` of an edge it is "near" that edge, else centred.
* Object shape: front width and height, depth, bottom and top heights above the floor.

Rules, in order:

1. button -> prismatic push along -normal, range ``BUTTON_RANGE_M``.
2. vertical bar handle -> revolute door hinged on the vertical edge opposite the handle
   (a centred bar: the edge further from it), range ``DOOR_RANGE_RAD``.
3. horizontal bar handle near the bottom of a front mounted high (bottom above
   ``HIGH_MOUNT_Z_M``, a wall cabinet) -> lift-up flap about a horizontal axis at the top edge,
   range ``FLAP_RANGE_RAD``.
4. horizontal bar handle on a front wider than tall, or on a low (top below ``LOW_TOP_Z_M``) and
   shallow (depth below ``SHALLOW_DEPTH_M``) object -> drawer: prismatic along +normal,
   range ``DRAWER_RANGE_M``.
5. horizontal bar handle near the top of a tall-ish front (height >= ``TALLISH_RATIO`` x width)
   whose object stands low (bottom below ``LOW_TO_FLOOR_Z_M``; dishwasher, oven) -> flap that
   flips down about a horizontal axis at the bottom edge, range ``FLAP_RANGE_RAD``.
6. any other horizontal bar handle -> drawer.
7. knob (or a compact handle) near a side edge -> door hinged on the opposite vertical edge;
   near the top / bottom edge -> flap hinged on the bottom / top edge; centred -> drawer.

Revolute axes lie in the front plane on the hinge edge; their sign makes pulling the element
open the front outward (a positive rotation moves the element along +normal). Prismatic axes
pass through the element's centroid.

This baseline is meant to be fooled: the flip box looks like a drawer (it rotates), and the
handle-less microwave has no element to see at all.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.spatial import cKDTree

from artisg.errors import InputError
from artisg.memory.articulation import Articulation
from artisg.memory.nodes import ElementNode, ObjectNode

ELEMENT_LABELS: tuple[str, ...] = ("handle", "knob", "button")

# Default opening ranges.
DOOR_RANGE_RAD = 1.57
FLAP_RANGE_RAD = 1.2
DRAWER_RANGE_M = 0.35
BUTTON_RANGE_M = 0.01

# Shape and position thresholds.
ELONGATION_RATIO = 2.0  # major / minor in-plane extent of a bar handle
MIN_BAR_LENGTH_M = 0.04  # shorter elements are compact (knob-like) whatever their ratio
EDGE_FRACTION = 0.3  # within this fraction of the width / height from an edge is "near" it
HIGH_MOUNT_Z_M = 1.0  # an object whose bottom is above this hangs on the wall
LOW_TO_FLOOR_Z_M = 0.3  # an object whose bottom is below this stands on the floor
LOW_TOP_Z_M = 1.0  # "low" object: its top is below this
SHALLOW_DEPTH_M = 0.45  # "shallow" object: its depth is below this
TALLISH_RATIO = 0.8  # a "tall-ish" front has height >= this x width

# Point-cloud processing.
MIN_OBJECT_POINTS = 10
MAX_POINTS = 20000  # clouds are subsampled (deterministic stride) to this many points
ELEMENT_CLEARANCE_M = 0.015  # object points this close to the element are taken as element
FRONT_BAND_M = 0.03  # points within this of the front plane belong to the front face
PLANE_INLIER_M = 0.01  # plane-fit inlier distance
NEAR_ELEMENT_RADIUS_M = 0.3  # front points this close (in plane) to the element feed the fit
MAX_REFINE_ANGLE_RAD = np.deg2rad(20.0)  # a refit further than this from the box face is ignored
EXTENT_PERCENTILE = 0.5  # robust extremes: the 0.5th and 99.5th percentiles
FOOTPRINT_ANGLE_STEP_DEG = 1.0

_Z = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class FrontFace:
    """The parent's front face, in the world frame.

    Attributes:
        normal: unit horizontal outward normal, shape (3,).
        right: unit horizontal in-plane direction, ``z x normal``, shape (3,).
        offset_m: the plane is ``{x : x . normal = offset_m}`` [m].
        lateral_m: (min, max) of the front along ``right`` [m].
        height_m: (min, max) of the front along z [m].
        depth_m: extent of the object behind the front along -normal [m].
        object_z_m: (bottom, top) heights of the whole object [m].
    """

    normal: np.ndarray
    right: np.ndarray
    offset_m: float
    lateral_m: tuple[float, float]
    height_m: tuple[float, float]
    depth_m: float
    object_z_m: tuple[float, float]

    @property
    def width(self) -> float:
        """Front width [m]."""
        return self.lateral_m[1] - self.lateral_m[0]

    @property
    def height(self) -> float:
        """Front height [m]."""
        return self.height_m[1] - self.height_m[0]

    def point(self, lateral_m: float, z_m: float) -> np.ndarray:
        """World point [m], shape (3,), on the front plane at the given lateral / vertical coordinates."""
        return self.offset_m * self.normal + lateral_m * self.right + z_m * _Z


@dataclass(frozen=True)
class ElementCues:
    """What the element looks like on its front.

    Attributes:
        centroid: element centroid in the world frame [m], shape (3,).
        lateral_fraction: position across the front width, 0 = left edge, 1 = right edge.
        height_fraction: position up the front, 0 = bottom edge, 1 = top edge.
        shape: "vertical_bar", "horizontal_bar" or "compact".
        length_m: extent along the element's long in-plane axis [m].
    """

    centroid: np.ndarray
    lateral_fraction: float
    height_fraction: float
    shape: Literal["vertical_bar", "horizontal_bar", "compact"]
    length_m: float


def _subsample(points: np.ndarray) -> np.ndarray:
    p = np.asarray(points, dtype=float)
    if len(p) > MAX_POINTS:
        p = p[:: int(np.ceil(len(p) / MAX_POINTS))]
    return p


def _horizontal_unit(v: np.ndarray) -> np.ndarray | None:
    h = np.array([v[0], v[1], 0.0])
    n = float(np.linalg.norm(h))
    return h / n if n > 1e-9 else None


def _footprint_axes(xy: np.ndarray) -> np.ndarray:
    """The two unit axes (rows, shape (2, 2)) of the minimum-area bounding rectangle of xy [m]."""
    best_area, best_theta = np.inf, 0.0
    for theta in np.deg2rad(np.arange(0.0, 90.0, FOOTPRINT_ANGLE_STEP_DEG)):
        c, s = np.cos(theta), np.sin(theta)
        u = xy @ np.array([c, s])
        w = xy @ np.array([-s, c])
        area = (u.max() - u.min()) * (w.max() - w.min())
        if area < best_area:
            best_area, best_theta = area, theta
    c, s = np.cos(best_theta), np.sin(best_theta)
    return np.array([[c, s], [-s, c]])


def _fit_plane_normal(points: np.ndarray) -> np.ndarray:
    """Unit normal, shape (3,), of the least-squares plane through points [m]."""
    centred = points - points.mean(axis=0)
    return np.linalg.svd(centred, full_matrices=False)[2][-1]


def estimate_front(parent: ObjectNode, element_points: np.ndarray) -> FrontFace:
    """The face of ``parent`` that the element (points [m], shape (M, 3), world) sits on.

    Raises:
        InputError: the parent has fewer than ``MIN_OBJECT_POINTS`` points, or none remain
            once the element's own points are set aside.
    """
    if len(parent.points) < MIN_OBJECT_POINTS:
        raise InputError(
            f"object {parent.id} has {len(parent.points)} points; static inference needs at least {MIN_OBJECT_POINTS}"
        )
    elem = _subsample(element_points)
    obj_all = _subsample(parent.points)
    dist, _ = cKDTree(elem).query(obj_all, k=1)
    obj = obj_all[dist > ELEMENT_CLEARANCE_M]
    if len(obj) < MIN_OBJECT_POINTS:
        raise InputError(f"object {parent.id} has too few points apart from its element's ({len(obj)})")
    elem_c = elem.mean(axis=0)
    toward = _horizontal_unit(elem_c - obj.mean(axis=0))

    # Candidate fronts: the four faces of the footprint rectangle; the element protrudes beyond the front.
    axes = _footprint_axes(obj[:, :2])
    best, best_score = None, -np.inf
    for axis in axes:
        for sign in (1.0, -1.0):
            n = np.array([sign * axis[0], sign * axis[1], 0.0])
            hi = np.percentile(obj @ n, 100.0 - EXTENT_PERCENTILE)
            score = float(elem_c @ n - hi)
            tie = 1e-3 * float(n @ toward) if toward is not None else 0.0
            if score + tie > best_score:
                best, best_score = n, score + tie
    normal = best

    # Refine by a plane fit of the front-face points near the element.
    offset = float(np.percentile(obj @ normal, 100.0 - EXTENT_PERCENTILE))
    band = obj[obj @ normal >= offset - FRONT_BAND_M]
    in_plane = (band - elem_c) - np.outer((band - elem_c) @ normal, normal)
    near = band[np.linalg.norm(in_plane, axis=1) <= NEAR_ELEMENT_RADIUS_M]
    if len(near) >= MIN_OBJECT_POINTS:
        fitted = _fit_plane_normal(near)
        resid = np.abs((near - near.mean(axis=0)) @ fitted)
        inliers = near[resid <= PLANE_INLIER_M]
        if len(inliers) >= MIN_OBJECT_POINTS:
            fitted = _fit_plane_normal(inliers)
        refined = _horizontal_unit(fitted)
        if refined is not None:
            refined = refined if refined @ normal >= 0 else -refined
            if np.arccos(np.clip(refined @ normal, -1.0, 1.0)) <= MAX_REFINE_ANGLE_RAD:
                normal = refined
                offset = float(np.median(inliers @ normal)) if len(inliers) else offset
    right = np.cross(_Z, normal)
    proj = obj @ normal
    front = obj[proj >= offset - FRONT_BAND_M]
    lo, hi = EXTENT_PERCENTILE, 100.0 - EXTENT_PERCENTILE
    lateral = front @ right
    return FrontFace(
        normal=normal,
        right=right,
        offset_m=offset,
        lateral_m=(float(np.percentile(lateral, lo)), float(np.percentile(lateral, hi))),
        height_m=(float(np.percentile(front[:, 2], lo)), float(np.percentile(front[:, 2], hi))),
        depth_m=float(offset - np.percentile(proj, lo)),
        object_z_m=(float(np.percentile(obj[:, 2], lo)), float(np.percentile(obj[:, 2], hi))),
    )


def describe_element(element_points: np.ndarray, front: FrontFace) -> ElementCues:
    """Shape and position of the element (points [m], shape (M, 3), world) on ``front``."""
    p = np.asarray(element_points, dtype=float)
    c = p.mean(axis=0)
    uv = np.stack([p @ front.right, p[:, 2]], axis=1)
    uv_c = uv - uv.mean(axis=0)
    if len(p) >= 2:
        _, vecs = np.linalg.eigh(uv_c.T @ uv_c)
        major, minor = vecs[:, 1], vecs[:, 0]
    else:
        major, minor = np.array([0.0, 1.0]), np.array([1.0, 0.0])
    major_len = float(np.ptp(uv_c @ major))
    minor_len = float(np.ptp(uv_c @ minor))
    if major_len >= MIN_BAR_LENGTH_M and major_len >= ELONGATION_RATIO * minor_len:
        shape = "vertical_bar" if abs(major[1]) >= abs(major[0]) else "horizontal_bar"
    else:
        shape = "compact"
    width = max(front.width, 1e-6)
    height = max(front.height, 1e-6)
    return ElementCues(
        centroid=c,
        lateral_fraction=float(np.clip((c @ front.right - front.lateral_m[0]) / width, 0.0, 1.0)),
        height_fraction=float(np.clip((c[2] - front.height_m[0]) / height, 0.0, 1.0)),
        shape=shape,
        length_m=major_len,
    )


def _revolute(
    hinge_point: np.ndarray, edge_direction: np.ndarray, cues: ElementCues, front: FrontFace, range_rad: float
) -> Articulation:
    """Revolute joint along the hinge edge (``hinge_point`` [m], unit ``edge_direction``).

    The sign is chosen so that a positive rotation moves the element along +normal (pulls it out).
    """
    lever = cues.centroid - hinge_point
    outward = np.cross(edge_direction, lever) @ front.normal
    axis = edge_direction if outward >= 0 else -edge_direction
    return Articulation("revolute", hinge_point, axis, range_rad)


def _side_door(cues: ElementCues, front: FrontFace) -> Articulation:
    """Door hinged on the vertical edge opposite (further from) the element."""
    edge = front.lateral_m[0] if cues.lateral_fraction >= 0.5 else front.lateral_m[1]
    hinge = front.point(edge, 0.5 * (front.height_m[0] + front.height_m[1]))
    return _revolute(hinge, _Z, cues, front, DOOR_RANGE_RAD)


def _flap(cues: ElementCues, front: FrontFace, hinge_at_top: bool) -> Articulation:
    """Flap hinged on the top (lift-up) or bottom (flip-down) edge of the front."""
    z = front.height_m[1] if hinge_at_top else front.height_m[0]
    hinge = front.point(0.5 * (front.lateral_m[0] + front.lateral_m[1]), z)
    return _revolute(hinge, front.right, cues, front, FLAP_RANGE_RAD)


def _drawer(cues: ElementCues, front: FrontFace) -> Articulation:
    return Articulation("prismatic", cues.centroid, front.normal, DRAWER_RANGE_M)


def infer_articulation(element: ElementNode, parent: ObjectNode) -> Articulation:
    """Guess how ``element`` moves from the static scan of it and its parent (rules: module docstring).

    Args:
        element: a "handle", "knob" or "button" with points in the world frame [m].
        parent: its parent object with points in the world frame [m].

    Returns:
        The guessed articulation in the world frame; ``residual`` is 0 (nothing was fitted to motion).

    Raises:
        InputError: the element has no points, its label is not one of ``ELEMENT_LABELS``,
            it does not belong to ``parent``, or the parent has too few points.
    """
    if element.label not in ELEMENT_LABELS:
        raise InputError(
            f"element {element.id}: label {element.label!r} is not one of {', '.join(ELEMENT_LABELS)}"
        )
    if element.parent_id != parent.id:
        raise InputError(f"element {element.id} has parent {element.parent_id!r}, not {parent.id!r}")
    if len(element.points) == 0:
        raise InputError(f"element {element.id} has no points; static inference needs its appearance")
    front = estimate_front(parent, element.points)
    cues = describe_element(element.points, front)

    if element.label == "button":
        return Articulation("prismatic", cues.centroid, -front.normal, BUTTON_RANGE_M)
    near_side = cues.lateral_fraction < EDGE_FRACTION or cues.lateral_fraction > 1.0 - EDGE_FRACTION
    near_top = cues.height_fraction > 1.0 - EDGE_FRACTION
    near_bottom = cues.height_fraction < EDGE_FRACTION
    bottom_z, top_z = front.object_z_m

    if element.label == "handle" and cues.shape == "vertical_bar":
        return _side_door(cues, front)
    if element.label == "handle" and cues.shape == "horizontal_bar":
        if near_bottom and bottom_z > HIGH_MOUNT_Z_M:
            return _flap(cues, front, hinge_at_top=True)
        wide = front.width > front.height
        low_shallow = top_z < LOW_TOP_Z_M and front.depth_m < SHALLOW_DEPTH_M
        if wide or low_shallow:
            return _drawer(cues, front)
        tallish = front.height >= TALLISH_RATIO * front.width
        if near_top and tallish and bottom_z < LOW_TO_FLOOR_Z_M:
            return _flap(cues, front, hinge_at_top=False)
        return _drawer(cues, front)
    # A knob, or a handle too compact to show a direction.
    if near_side:
        return _side_door(cues, front)
    if near_top:
        return _flap(cues, front, hinge_at_top=False)
    if near_bottom:
        return _flap(cues, front, hinge_at_top=True)
    return _drawer(cues, front)
