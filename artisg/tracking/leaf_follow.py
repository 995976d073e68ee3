"""Following a door's leaf in the depth images once the camera has lost the hand on it.

A drop-down door (dishwasher, oven) ends with the hand under the door, out of a standing
person's sight, and a sphere hidden while the door swings leaves the rest of the swing unseen:
the sphere track stops, the door does not. The door leaf itself stays in view, and the hand
holds it, so the leaf's angle about the joint axis is the tip's angle too.

The leaf is found in the plane at right angles to the axis (the cross-section): with the axis
fitted to the measured span (point p, direction u), every depth point x of a frame is written as
its travel along the axis a = (x - p) . u and its cross-section position c = ((x - p) . e1,
(x - p) . e2), where e1 is the radial direction of the last measured tip and e2 = u x e1. The leaf
is a slab whose faces are parallel to the axis: in the cross-section, a straight segment from near
the axis out to the handle. Its direction is the leaf's angle, whichever face the camera sees (the
outer face early, the inner one once the door has turned past the line of sight) and whatever the
hinge's offset from the axis. Per frame:

1. depth pixels on a PIXEL_STRIDE grid, lifted to the world with the frame's (registered) camera
   pose, kept where a lies within LEAF_HALF_WIDTH_M of the tip's and the radius |c| between
   LEAF_MIN_RADIUS_FRACTION of the tip's radius and LEAF_RADIUS_MARGIN_M beyond it;
2. of those, the ones whose angle lies within LEAF_WEDGE_DEG of where the leaf is expected (the
   last angle found, moved on at the last rate);
3. a straight line through them by RANSAC (LINE_INLIER_M) and least squares on its inliers; its
   direction, pointing away from the axis, is the leaf angle.

The leaf angle is referred to the tip by the last measured frames, where both are known (where
the leaf is not seen in them, the tip is taken to lie on its line); the angle found later then
turns the last measured tip pose about the axis. A frame where too few points lie on a line
(MIN_LEAF_POINTS) is left out, and the wedge widens with the time since the leaf was last found
(LEAF_WEDGE_GROWTH_DEG_S); the follow ends when nothing has been found for MAX_GAP_S.

An axis fitted to a short arc has a good direction and a poor radius; the leaf's lines, which all
pass near the true hinge line, then miss it by centimetres, and the axis is re-placed where they
meet for the second pass (follow_leaf). The leaf's planes found in that pass give the axis its
direction (the one they all contain) and, with the measured tips, its place (_planes_tips_point).
Only depth images and the track are read: no scene or ground truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from artisg.transforms import transform_points
from robots.camera import PinholeIntrinsics

PIXEL_STRIDE = 4  # depth pixels used: every 4th row and column (160 x 120 at 640 x 480)
LEAF_HALF_WIDTH_M = 0.2  # leaf points lie within this of the tip along the axis [m]
LEAF_MIN_RADIUS_FRACTION = 0.35  # ... from this fraction of the tip's distance to the axis ...
LEAF_RADIUS_MARGIN_M = 0.05  # ... out to this beyond it [m]
LEAF_WEDGE_DEG = 10.0  # ... and within this angle of the leaf's expected angle [deg]
# The first pass, about the fitted axis (which may be off, see follow_leaf), looks twice as wide: about a
# misplaced axis a leaf's points do not share one angle.
FIRST_PASS_WEDGE_DEG = 20.0
LINE_INLIER_M = 0.012  # RANSAC inlier distance from the leaf's line in the cross-section [m]
RANSAC_ITERATIONS = 60
MIN_LEAF_POINTS = 120  # fewest inliers for a leaf angle
# The leaf's line passes at most this far from the fitted axis [m]: hinge offset and thickness are a few
# centimetres, but an axis fitted to a short arc can be 10-15 cm off along the leaf (its radius is the
# least determined part); the leaf's lines then fix it (see follow_leaf).
LEAF_AXIS_OFFSET_MAX_M = 0.2
MIN_AXIS_LINES = 5  # leaf lines needed to re-place the axis at their intersection ...
MIN_AXIS_SPREAD_DEG = 15.0  # ... spread over at least this angle
# The fitted axis is kept while the leaf's lines pass it this near (median) [m]: a face is a few centimetres
# off the hinge line. Further, the axis is re-placed, and lines twice as far from the new one dropped.
LINE_THROUGH_AXIS_M = 0.04
# ... but only an axis fitted to an arc below this [deg] is re-placed. The lines meet off the hinge line by up
# to the offset of the face seen (a face tangent to a circle about the hinge: 3.6 cm on a Table III
# dishwasher whose fitted axis was 0.8 cm off), while the axes fitted to the 40 clean Table III arcs
# (33-98 deg) were all within 1.4 cm; the 1 s hide leaves arcs of 7-18 deg, their axes 1-11 cm off.
REPLACE_MAX_SWEPT_DEG = 25.0
# Every leaf plane contains the hinge line, so the axis direction is the one at right angles to all their
# normals (the smallest eigenvector of sum n n^T), given MIN_AXIS_LINES planes whose normals spread over
# this much about the axis [deg]: on the Table III drop-down doors, planes over 30-53 deg gave the axis
# within 0.03-0.18 deg where the short arcs' fits were 0.4-2.8 deg off; over 4 deg, 2.4 deg off.
MIN_PLANE_SPREAD_DEG = 20.0
PLANE_INLIER_M = 0.008  # a leaf plane is refitted to the band's points within this of it [m] ...
PLANE_REFITS = 2  # ... this many times, starting from the line's inliers
# A direction from the planes further than this from the fitted one [deg] is not the door's (something else
# was followed): the fitted one is kept.
MAX_PLANE_TILT_DEG = 10.0
LEAF_MIN_SPAN_FRACTION = 0.3  # its inliers span at least this fraction of the radius band along it
RATE_WINDOW_S = 0.2  # the leaf's rate is fitted over the angles found this recently [s]
MAX_RATE_RAD_S = 3.0  # the leaf turns at most this fast [rad/s] (a person swinging a door: ~1-2)
REFERENCE_FRAMES = 5  # measured frames at the end of the span that refer the leaf to the tip ...
# ... the last ones where the leaf is found, among this many [frames]: in the last few the hand or the
# gripper can hide it.
REFERENCE_SEARCH_FRAMES = 30
# ... looking this far either side of the tip's angle [deg]: a handle stands 5-8 cm off the face it is on,
# and a fridge door is 5-7 cm thick, so the face seen can lie 10-15 deg from the tip at 0.6 m.
REFERENCE_WEDGE_DEG = 20.0
LEAF_WEDGE_GROWTH_DEG_S = 30.0  # the wedge widens by this for each second since the leaf was last found
MAX_GAP_S = 1.0  # the follow stops once the leaf has not been found for this long [s]


class _AxisFrame:
    """The joint's cross-section frame: origin p, axis u, e1 towards the reference tip, e2 = u x e1."""

    def __init__(self, point: np.ndarray, direction: np.ndarray, tip: np.ndarray):
        self.p = np.asarray(point, float)
        self.u = np.asarray(direction, float) / np.linalg.norm(direction)
        r = np.asarray(tip, float) - self.p
        r = r - (r @ self.u) * self.u
        self.radius = float(np.linalg.norm(r))
        self.e1 = r / max(self.radius, 1e-12)
        self.e2 = np.cross(self.u, self.e1)
        self.a_tip = float((np.asarray(tip, float) - self.p) @ self.u)

    def coordinates(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Axial travel (n,) [m] and cross-section positions (n, 2) [m] of world points x (n, 3)."""
        r = x - self.p
        return r @ self.u, np.column_stack([r @ self.e1, r @ self.e2])

    def angle(self, x: np.ndarray) -> float:
        """Angle [rad] of world point x (3,) about the axis, from e1 towards e2."""
        _, c = self.coordinates(np.asarray(x, float)[None])
        return float(math.atan2(c[0, 1], c[0, 0]))


def _world_points(depth_m: np.ndarray, intrinsics: PinholeIntrinsics, T_world_cam: np.ndarray) -> np.ndarray:
    """World points (n, 3) [m] of the depth pixels on the PIXEL_STRIDE grid that have a reading."""
    z = depth_m[::PIXEL_STRIDE, ::PIXEL_STRIDE].astype(float)
    v, u = np.mgrid[0:depth_m.shape[0]:PIXEL_STRIDE, 0:depth_m.shape[1]:PIXEL_STRIDE]
    ok = np.isfinite(z) & (z > 0)
    return transform_points(T_world_cam, intrinsics.unproject(np.column_stack([u[ok], v[ok]]), z[ok]))


def _wrap(angle: np.ndarray | float):
    return (np.asarray(angle) + math.pi) % (2 * math.pi) - math.pi


def leaf_line(c: np.ndarray, expected_rad: float, rng: np.random.Generator,
              half_width_rad: float = math.radians(LEAF_WEDGE_DEG)) -> tuple[float, np.ndarray] | None:
    """The leaf's line in the cross-section from points c (n, 2) [m] already cut to the leaf's radius
    band, looked for within `half_width_rad` of `expected_rad`: (direction angle [rad], pointing away
    from the axis; a point on it (2,) [m]), or None where fewer than MIN_LEAF_POINTS lie on a line."""
    phi = np.arctan2(c[:, 1], c[:, 0])
    c = c[np.abs(_wrap(phi - expected_rad)) < half_width_rad]
    if len(c) < MIN_LEAF_POINTS:
        return None
    best, best_count = None, 0
    for _ in range(RANSAC_ITERATIONS):
        i, j = rng.choice(len(c), 2, replace=False)
        d = c[j] - c[i]
        norm = float(np.hypot(d[0], d[1]))
        if norm < 0.05:
            continue
        n = np.array([-d[1], d[0]]) / norm
        inliers = np.abs((c - c[i]) @ n) < LINE_INLIER_M
        count = int(inliers.sum())
        if count > best_count:
            best, best_count = inliers, count
    if best is None or best_count < MIN_LEAF_POINTS:
        return None
    pts = c[best]
    centre = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - centre, full_matrices=False)
    direction = vt[0] if vt[0] @ centre >= 0 else -vt[0]  # away from the axis
    # The leaf is hinged on the axis and reaches out to the hand: its line passes near the axis and its
    # points run along it over a good part of the radius (not across it: an edge, a handle, a shelf).
    along = pts @ direction
    if abs(float(centre[0] * direction[1] - centre[1] * direction[0])) > LEAF_AXIS_OFFSET_MAX_M:
        return None
    if float(along.max() - along.min()) < LEAF_MIN_SPAN_FRACTION * float(np.max(np.hypot(c[:, 0], c[:, 1]))):
        return None
    return float(math.atan2(direction[1], direction[0])), centre


def _intersection(lines: list[tuple[float, np.ndarray]]) -> np.ndarray:
    """The point (2,) [m] nearest, in least squares, to lines given as (direction angle, point on it)."""
    A = np.zeros((2, 2))
    b = np.zeros(2)
    for angle, q in lines:
        n = np.array([-math.sin(angle), math.cos(angle)])
        A += np.outer(n, n)
        b += n * (n @ q)
    return np.linalg.solve(A, b)


def _distance(line: tuple[float, np.ndarray], q: np.ndarray) -> float:
    """Distance [m] of point q (2,) from a line (direction angle [rad], point on it (2,) [m])."""
    angle, c = line
    return abs(float((c - q) @ np.array([-math.sin(angle), math.cos(angle)])))


def _leaf_plane(x: np.ndarray, c: np.ndarray, line: tuple[float, np.ndarray]) -> tuple[np.ndarray, np.ndarray] | None:
    """The leaf's plane through the world points x (n, 3) [m] of a frame's radius band (their cross-section
    positions c (n, 2)) near the leaf's `line` there: (unit normal (3,), a point on it (3,) [m]); None with
    too few points."""
    angle, q = line
    y = x[np.abs((c - q) @ np.array([-math.sin(angle), math.cos(angle)])) < LINE_INLIER_M]
    plane = None
    for _ in range(PLANE_REFITS + 1):
        if len(y) < MIN_LEAF_POINTS:
            return plane
        centre = y.mean(axis=0)
        plane = (np.linalg.svd(y - centre, full_matrices=False)[2][2], centre)
        y = x[np.abs((x - centre) @ plane[0]) < PLANE_INLIER_M]
    return plane


def _follow_pass(points, t, m, lost, tips_world, point, direction, rate_rad_s: float,
                 seed: int, wedge_deg: float, planes: bool = False
                 ) -> tuple[np.ndarray, dict[int, tuple[float, np.ndarray]], dict[int, np.ndarray]]:
    """One follow of the leaf about the axis (point, direction), `points(k)` giving frame k's world
    points (n, 3) [m]: (turn (N,) [rad], NaN where not found; the leaf line found per frame, in this
    axis's cross-section; with `planes`, the leaf's plane per frame where found: its world normal (3,), turned
    to the side the leaf turns towards, and a point on it (3,) [m])."""
    rng = np.random.default_rng(seed)
    n = len(t)
    turn = np.full(n, np.nan)
    lines: dict[int, tuple[float, np.ndarray]] = {}
    k_last = int(m[-1])
    frame = _AxisFrame(point, direction, tips_world[k_last])
    r_lo = LEAF_MIN_RADIUS_FRACTION * frame.radius
    r_hi = frame.radius + LEAF_RADIUS_MARGIN_M

    planes_found: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def band(k: int) -> tuple[np.ndarray, np.ndarray]:
        x = points(k)
        a, c = frame.coordinates(x)
        rho = np.hypot(c[:, 0], c[:, 1])
        keep = (np.abs(a - frame.a_tip) < LEAF_HALF_WIDTH_M) & (rho > r_lo) & (rho < r_hi)
        return x[keep], c[keep]

    # Refer the leaf to the tip: leaf angle minus tip angle over the last measured frames where the leaf is
    # seen (the grasp is rigid: the offset is the same in all of them).
    offsets = []
    for k in m[::-1][:REFERENCE_SEARCH_FRAMES]:
        tip_angle = frame.angle(tips_world[k])
        found = leaf_line(band(int(k))[1], tip_angle, rng, math.radians(REFERENCE_WEDGE_DEG))
        if found is not None:
            offsets.append(float(_wrap(found[0] - tip_angle)))
            if len(offsets) == REFERENCE_FRAMES:
                break
    # Where the leaf is not seen there (a gripper or a hand in front of it), the tip is taken to lie on
    # the leaf's line: a handle's 5-8 cm standoff then turns into a 5-8 deg error at 0.6 m.
    offset = float(np.median(offsets)) if offsets else 0.0
    sign = 1.0 if rate_rad_s >= 0 else -1.0
    rate = float(np.clip(rate_rad_s, -MAX_RATE_RAD_S, MAX_RATE_RAD_S))
    angle, t_prev = 0.0, float(t[k_last])  # tip angle: 0 at the last measurement
    history: list[tuple[float, float]] = [(t_prev, 0.0)]
    for k in np.flatnonzero(lost):
        gap = float(t[k]) - t_prev
        if gap > MAX_GAP_S:
            break
        expected = angle + rate * gap
        half_width = math.radians(wedge_deg + LEAF_WEDGE_GROWTH_DEG_S * gap)
        x, c = band(int(k))
        found = leaf_line(c, expected + offset, rng, half_width)
        if found is None:
            continue
        if planes:
            plane = _leaf_plane(x, c, found)
            if plane is not None:
                # The leaf's side that faces the way it turns: the normal of a face is signed by it.
                side = math.cos(found[0]) * frame.e2 - math.sin(found[0]) * frame.e1
                planes_found[int(k)] = (plane[0] if plane[0] @ side >= 0 else -plane[0], plane[1])
        new = expected + float(_wrap(found[0] - offset - expected))
        history.append((float(t[k]), new))
        recent = [h for h in history if h[0] >= float(t[k]) - RATE_WINDOW_S]
        if len(recent) >= 2:
            ts, ys = np.array(recent).T
            rate = sign * float(np.clip(sign * np.polyfit(ts - ts[-1], ys, 1)[0], 0.0, MAX_RATE_RAD_S))
        angle, t_prev = new, float(t[k])
        turn[k] = new
        lines[int(k)] = found
    return turn, lines, planes_found


def _planes_axis(planes: dict[int, tuple[np.ndarray, np.ndarray]], frame: "_AxisFrame") -> np.ndarray | None:
    """The axis direction (3,) all leaf planes (unit normal, point) contain, signed as `frame`'s axis; None
    when they are fewer than MIN_AXIS_LINES, spread less than MIN_PLANE_SPREAD_DEG about the axis, or
    give a direction over MAX_PLANE_TILT_DEG from the fitted one."""
    if len(planes) < MIN_AXIS_LINES:
        return None
    n = np.array([normal for normal, _ in planes.values()])
    # A normal's sign is arbitrary: spread of the doubled angles about the fitted axis, halved.
    doubled = np.unwrap(2.0 * np.arctan2(n @ frame.e2, n @ frame.e1))
    if math.degrees(float(np.ptp(doubled)) / 2.0) < MIN_PLANE_SPREAD_DEG:
        return None
    u = np.linalg.eigh(n.T @ n)[1][:, 0]
    u = u if u @ frame.u >= 0 else -u
    if math.degrees(math.acos(min(1.0, float(u @ frame.u)))) > MAX_PLANE_TILT_DEG:
        return None
    return u


def _planes_tips_point(planes: dict[int, tuple[np.ndarray, np.ndarray]], cameras_world: np.ndarray,
                       tips_world: np.ndarray, frame: "_AxisFrame") -> np.ndarray | None:
    """The axis point (3,) [m] that the leaf's planes and the measured tips place together, on `frame`'s axis
    direction; None with too few planes, too alike, or too few tips.

    In the cross-section, a face of the leaf lies a fixed distance s from the hinge, whatever the angle
    (n . (q - c) = s for its normal n and a point q on it), and the tips lie on a circle about it
    (2 p . c - k = |p|^2, k = |c|^2 - R^2): linear in the hinge c, k and one s for each face seen (the side
    the camera is on says which). A short arc fixes c across the leaf and leaves its radius loose; the planes
    fix c along the leaf (their normals turn) and leave across it loose (their offsets s): together both."""
    if len(planes) < MIN_AXIS_LINES or len(tips_world) < 3:
        return None
    ks = list(planes)
    n3 = np.array([planes[k][0] for k in ks])
    q3 = np.array([planes[k][1] for k in ks])
    _, q = frame.coordinates(q3)
    n = np.column_stack([n3 @ frame.e1, n3 @ frame.e2])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    if math.degrees(float(np.ptp(np.unwrap(np.arctan2(n[:, 1], n[:, 0]))))) < MIN_PLANE_SPREAD_DEG:
        return None
    face = np.einsum("ij,ij->i", n3, cameras_world[ks] - q3) >= 0  # the face on the normal's side is seen
    faces = [f for f in (True, False) if np.any(face == f)]
    _, p = frame.coordinates(np.asarray(tips_world, float))
    radius = float(np.median(np.hypot(p[:, 0], p[:, 1])))
    A_planes = np.column_stack([n, np.zeros(len(n))] + [(face == f).astype(float) for f in faces])
    A_tips = np.column_stack([2.0 * p, -np.ones(len(p))] + [np.zeros(len(p)) for _ in faces]) / (2.0 * radius)
    b = np.concatenate([np.einsum("ij,ij->i", n, q), np.einsum("ij,ij->i", p, p) / (2.0 * radius)])
    sol = np.linalg.lstsq(np.vstack([A_planes, A_tips]), b, rcond=None)[0]
    c = sol[:2]
    if float(np.hypot(c[0], c[1])) > LEAF_AXIS_OFFSET_MAX_M:
        return None
    return frame.p + c[0] * frame.e1 + c[1] * frame.e2


def _replaced_axis(lines: dict[int, tuple[float, np.ndarray]], frame: "_AxisFrame") -> np.ndarray | None:
    """Where the axis (3,) [m] is re-placed by the leaf lines found about `frame`'s axis, or None to keep it."""
    if len(lines) < MIN_AXIS_LINES:
        return None
    if np.degrees(np.ptp(np.unwrap([v[0] for v in lines.values()]))) < MIN_AXIS_SPREAD_DEG:
        return None
    if np.median([_distance(line, np.zeros(2)) for line in lines.values()]) <= LINE_THROUGH_AXIS_M:
        return None
    # The fitted axis is off (a short arc's radius): the leaf turns about the point its lines meet.
    q = _intersection(list(lines.values()))
    near = [line for line in lines.values() if _distance(line, q) <= 2.0 * LINE_THROUGH_AXIS_M]
    if len(near) < MIN_AXIS_LINES:
        return None
    q = _intersection(near)
    return frame.p + q[0] * frame.e1 + q[1] * frame.e2


@dataclass(frozen=True)
class LeafFollow:
    """The door leaf followed through the lost frames.

    Attributes:
        turn_rad: (N,) the tip's turn about the axis since the last measured frame, at each lost frame
            where the leaf was found (sign as artisg.tracking.lost_end.joint_coordinate); NaN elsewhere.
        axis_point: (3,) [m] the axis re-placed by the leaf's planes and the measured tips together
            (_planes_tips_point), else where the leaf's lines meet; None where neither was enough to say.
        axis_direction: (3,) unit, the axis direction all the leaf planes found contain (signed as the
            fitted one), or None where they were too few or too alike to say.
    """

    turn_rad: np.ndarray
    axis_point: np.ndarray | None
    axis_direction: np.ndarray | None = None


def follow_leaf(frames, intrinsics: PinholeIntrinsics, T_world_cam: np.ndarray, t: np.ndarray,
                measured: np.ndarray, lost: np.ndarray, tips_world: np.ndarray, point: np.ndarray, direction: np.ndarray,
                rate_rad_s: float = 0.0, seed: int = 0, swept_rad: float = 0.0) -> LeafFollow:
    """The door leaf in each lost frame's depth image, and so the tip's turn about the axis.

    Args:
        frames: the demonstration's frames (each with .depth_m()).
        intrinsics: the camera's pinhole intrinsics [px].
        T_world_cam: registered camera poses (N, 4, 4) [m].
        t: timestamps (N,) [s].
        measured: bool (N,), grasped frames with a sphere measurement.
        lost: bool (N,), the grasped frames after the last measurement, to follow.
        tips_world: tip positions (N, 3) [m] of the track (valid at the measured frames).
        point, direction: the revolute axis fitted to the measured span [m].
        rate_rad_s: the tip's turn rate at the last measurement [rad/s]; the leaf is first looked for
            where it puts it, and later rates keep its sign (a door does not swing back on its own).
        seed: RANSAC's seed.
        swept_rad: the arc [rad] the axis was fitted to; from REPLACE_MAX_SWEPT_DEG on, the axis is kept.

    The leaf's lines of all found frames pass near the true axis (a face is a few centimetres off
    the hinge line). Where they pass the fitted axis further than LINE_THROUGH_AXIS_M (median) and
    there are MIN_AXIS_LINES or more, spread over MIN_AXIS_SPREAD_DEG, and the arc is short
    (`swept_rad` below REPLACE_MAX_SWEPT_DEG), the fitted axis is off (a short arc fixes the
    axis's direction well and its radius badly): it is re-placed at the lines'
    least-squares intersection, lines passing further than twice that from it are dropped, and the
    intersection is taken again. Angles are directions, so they do not depend on where the axis is.

    The second pass also fits each found leaf's plane in 3D (the band's points near its line, refitted
    PLANE_REFITS times), and the axis direction is the one all those planes contain (_planes_axis):
    an arc of 10-20 deg fixes it to a degree or two, a leaf followed over 30-50 deg to a tenth.
    With that direction, the planes and the measured tips place the axis together
    (_planes_tips_point), whatever the arc: each face lies a fixed distance from the hinge and the
    tips a fixed radius. That is the axis point returned where there are MIN_AXIS_LINES planes or
    more, spread over MIN_PLANE_SPREAD_DEG or more.
    """
    n = len(t)
    m = np.flatnonzero(measured)
    if len(m) == 0 or not np.any(lost):
        return LeafFollow(np.full(n, np.nan), None, None)

    lifted: dict[int, np.ndarray] = {}  # both passes cut the same frames: decode and lift each depth image once

    def points(k: int) -> np.ndarray:
        if k not in lifted:
            lifted[k] = _world_points(frames[k].depth_m(), intrinsics, T_world_cam[k])
        return lifted[k]

    def follow(about: np.ndarray, wedge_deg: float, planes: bool = False):
        return _follow_pass(points, t, m, lost, tips_world, about, direction, rate_rad_s, seed, wedge_deg, planes)

    _, lines, _ = follow(np.asarray(point, float), FIRST_PASS_WEDGE_DEG)
    axis_point = None
    if math.degrees(abs(swept_rad)) < REPLACE_MAX_SWEPT_DEG:
        axis_point = _replaced_axis(lines, _AxisFrame(point, direction, tips_world[int(m[-1])]))
    about = np.asarray(point, float) if axis_point is None else axis_point
    turn, _, planes = follow(about, LEAF_WEDGE_DEG, planes=True)
    frame = _AxisFrame(about, direction, tips_world[int(m[-1])])
    axis_direction = _planes_axis(planes, frame)
    if axis_direction is not None:  # the point is placed in the cross-section of the planes' direction
        frame = _AxisFrame(about, axis_direction, tips_world[int(m[-1])])
    fitted = _planes_tips_point(planes, np.asarray(T_world_cam)[:, :3, 3], tips_world[m], frame)
    if fitted is not None:
        axis_point = fitted
    return LeafFollow(turn, axis_point, axis_direction)


__all__ = ["LeafFollow", "follow_leaf", "leaf_line"]
