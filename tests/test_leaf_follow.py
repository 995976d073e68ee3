"""Following a door leaf in depth images after the sphere is lost: synthetic depth of a flat leaf turning
about a horizontal axis (a drop-down door) above a floor, seen by a fixed camera."""

from __future__ import annotations

import math

import numpy as np

from artisg.tracking.leaf_follow import REPLACE_MAX_SWEPT_DEG, follow_leaf
from artisg.transforms import make_transform
from robots.camera import PinholeIntrinsics

W, H = 640, 480
CAMERA = PinholeIntrinsics(W, H, 433.0, 433.0, (W - 1) / 2, (H - 1) / 2)
K = CAMERA.K
AXIS_P = np.array([0.0, 0.0, 0.1])  # hinge line along world x, 10 cm above the floor [m]
AXIS_U = np.array([1.0, 0.0, 0.0])
LEAF_HALF_WIDTH_M = 0.3
LEAF_LENGTH_M = 0.65
HANDLE_RADIUS_M = 0.6  # the tip holds the leaf this far from the hinge ...
HANDLE_STANDOFF_M = 0.04  # ... and this far in front of its face [m]
FPS = 30.0
N_MEASURED, N_LOST = 20, 45
TURN_TOL_DEG = 0.5  # followed turn vs the true one (measured: 0.08 deg, 2 mm depth noise)
AXIS_TOL_M = 0.01  # re-placed axis vs the true hinge line (measured: 0.3 mm)
AXIS_DIRECTION_TOL_DEG = 0.3  # the leaf planes' axis vs the hinge, from a fitted one 4 deg off (measured: 0.016 deg)


class _Frame:
    def __init__(self, depth):
        self._depth = depth

    def depth_m(self):
        return self._depth


def _leaf_angle(k: int) -> float:
    """The leaf's angle from vertical [rad]: 0.1 rad while measured, then a smooth swing to 1.2 rad."""
    if k < N_MEASURED:
        return 0.1 * k / N_MEASURED
    s = min(1.0, (k - N_MEASURED) / (N_LOST - 10))
    return 0.1 + 1.1 * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5)


def _leaf_frame(angle: float) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors (along the leaf away from the hinge, face normal towards the camera side)."""
    along = np.array([0.0, -math.sin(angle), math.cos(angle)])  # turns from up towards -y (the person)
    normal = np.array([0.0, -math.cos(angle), -math.sin(angle)])
    return along, normal


def _tip(angle: float) -> np.ndarray:
    along, normal = _leaf_frame(angle)
    return AXIS_P + HANDLE_RADIUS_M * along + HANDLE_STANDOFF_M * normal


def _depth(T_world_cam: np.ndarray, angle: float, face_offset_m: float = 0.0) -> np.ndarray:
    """Planar depth [m] of the leaf (a rectangle whose face lies `face_offset_m` from the hinge line, on the
    camera's side) and the floor z = 0."""
    v, u = np.mgrid[0:H, 0:W]
    rays_cam = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones((H, W))], axis=-1)
    R, o = T_world_cam[:3, :3], T_world_cam[:3, 3]
    rays = rays_cam @ R.T  # world direction per unit of planar depth
    depth = np.full((H, W), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        z_floor = -o[2] / rays[..., 2]
        depth = np.where(z_floor > 0, z_floor, depth)
        along, normal = _leaf_frame(angle)
        z_leaf = ((AXIS_P + face_offset_m * normal - o) @ normal) / (rays @ normal)
        hit = o + z_leaf[..., None] * rays - AXIS_P
        on = (z_leaf > 0) & (np.abs(hit @ AXIS_U) < LEAF_HALF_WIDTH_M) & (hit @ along > 0) & (hit @ along < LEAF_LENGTH_M)
        depth = np.where(on & (z_leaf < depth), z_leaf, depth)
    depth[~np.isfinite(depth)] = np.nan
    return depth.astype(np.float32)


def _scene(rng, face_offset_m: float = 0.0, tip_noise_m: float = 0.0):
    # A person-height camera 1.1 m in front of the door (-y), looking down at it.
    eye = np.array([0.15, -1.1, 1.5])
    target = np.array([0.0, -0.2, 0.35])
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    T_world_cam = make_transform(np.column_stack([x, np.cross(z, x), z]), eye)
    n = N_MEASURED + N_LOST
    t = np.arange(n) / FPS
    angles = np.array([_leaf_angle(k) for k in range(n)])
    frames = []
    for a in angles:
        d = _depth(T_world_cam, a, face_offset_m)
        frames.append(_Frame(d + rng.normal(0.0, 0.002, d.shape).astype(np.float32)))
    tips = np.array([_tip(a) for a in angles]) + rng.normal(0.0, tip_noise_m, (n, 3))
    measured = np.arange(n) < N_MEASURED
    return frames, np.repeat(T_world_cam[None], n, axis=0), t, measured, ~measured, tips, angles


def test_leaf_is_followed_through_the_lost_end():
    frames, T_wc, t, measured, lost, tips, angles = _scene(np.random.default_rng(0))
    rate = (angles[N_MEASURED - 1] - angles[N_MEASURED - 4]) / (3 / FPS)
    leaf = follow_leaf(frames, CAMERA, T_wc, t, measured, lost, tips, AXIS_P, AXIS_U, rate_rad_s=rate)
    found = np.isfinite(leaf.turn_rad)
    assert found[lost].mean() > 0.9
    # The leaf turns from +z towards -y: about +x that is a positive angle, and the tip turns with it.
    true_turn = angles - angles[N_MEASURED - 1]
    err = np.degrees(np.abs(leaf.turn_rad[found] - true_turn[found]))
    assert err.max() < TURN_TOL_DEG, err.max()
    r = leaf.axis_point - AXIS_P  # the given axis is right: the planes and tips place it there too
    assert np.linalg.norm(r - (r @ AXIS_U) * AXIS_U) < AXIS_TOL_M


def test_leaf_hidden_in_the_last_measured_frames_is_referred_to_the_tip_from_earlier_ones():
    """The hand hides the leaf in the last measured frames: the leaf-to-tip angle (the handle's 4 cm
    standoff at 0.6 m, 3.8 deg) is taken from the last frames where it is seen, not assumed zero."""
    frames, T_wc, t, measured, lost, tips, angles = _scene(np.random.default_rng(5))
    for k in range(N_MEASURED - 6, N_MEASURED):
        frames[k] = _Frame(np.full_like(frames[k].depth_m(), np.nan))
    rate = (angles[N_MEASURED - 1] - angles[N_MEASURED - 4]) / (3 / FPS)
    leaf = follow_leaf(frames, CAMERA, T_wc, t, measured, lost, tips, AXIS_P, AXIS_U, rate_rad_s=rate)
    found = np.isfinite(leaf.turn_rad)
    assert found[lost].mean() > 0.9
    true_turn = angles - angles[N_MEASURED - 1]
    assert np.degrees(np.abs(leaf.turn_rad[found] - true_turn[found])).max() < TURN_TOL_DEG


def test_misplaced_axis_is_replaced_where_the_leaf_lines_meet():
    frames, T_wc, t, measured, lost, tips, angles = _scene(np.random.default_rng(1))
    rate = (angles[N_MEASURED - 1] - angles[N_MEASURED - 4]) / (3 / FPS)
    # An axis fitted to a 6 deg arc: right direction, 12 cm too high (along the leaf: its radius is off).
    wrong = AXIS_P + np.array([0.0, 0.0, 0.12])
    leaf = follow_leaf(frames, CAMERA, T_wc, t, measured, lost, tips, wrong, AXIS_U, rate_rad_s=rate)
    assert leaf.axis_point is not None
    r = leaf.axis_point - AXIS_P
    assert np.linalg.norm(r - (r @ AXIS_U) * AXIS_U) < AXIS_TOL_M
    found = np.isfinite(leaf.turn_rad)
    assert found[lost].mean() > 0.8
    true_turn = angles - angles[N_MEASURED - 1]
    assert np.degrees(np.abs(leaf.turn_rad[found] - true_turn[found])).max() < 1.5 * TURN_TOL_DEG
    # An axis fitted to a long arc is not re-placed where the lines meet (which a face's offset biases) for the
    # second pass; the planes and the tips still place it.
    kept = follow_leaf(frames, CAMERA, T_wc, t, measured, lost, tips, wrong, AXIS_U, rate_rad_s=rate,
                       swept_rad=np.radians(REPLACE_MAX_SWEPT_DEG + 5.0))
    r = kept.axis_point - AXIS_P
    assert np.linalg.norm(r - (r @ AXIS_U) * AXIS_U) < AXIS_TOL_M


FACE_OFFSET_M = 0.04  # a dishwasher's outer face from its hinge line (the hold-out fit found 4.4 cm)
TIP_NOISE_M = 0.003  # tracked tip noise per axis [m]
AXIS_OFFSET_TOL_M = 0.01  # planes + tips vs the true hinge, face offset and noisy tips (measured: 5.5 mm)


def test_planes_and_tips_place_an_axis_whose_face_is_off_the_hinge():
    """The leaf's face 4 cm off the hinge line: its lines meet 4 cm off it, but each plane lies the same
    distance from the hinge and the tips the same radius, so the two together place it."""
    from artisg.tracking.leaf_follow import _AxisFrame, _intersection, _planes_tips_point

    frames, T_wc, t, measured, lost, tips, angles = _scene(np.random.default_rng(4), FACE_OFFSET_M, TIP_NOISE_M)
    rate = (angles[N_MEASURED - 1] - angles[N_MEASURED - 4]) / (3 / FPS)
    wrong = AXIS_P + np.array([0.0, 0.0, 0.06])  # 6 cm along the leaf: a short arc's radius
    leaf = follow_leaf(frames, CAMERA, T_wc, t, measured, lost, tips, wrong, AXIS_U, rate_rad_s=rate,
                       swept_rad=np.radians(REPLACE_MAX_SWEPT_DEG + 5.0))
    r = leaf.axis_point - AXIS_P
    err = float(np.linalg.norm(r - (r @ AXIS_U) * AXIS_U))
    assert err < AXIS_OFFSET_TOL_M, err
    # Where the face's lines meet is off by about the face's offset, and the tips alone (a 6 deg arc) say
    # nothing of the radius: neither alone places it.
    frame = _AxisFrame(AXIS_P, AXIS_U, tips[N_MEASURED - 1])
    lines = []
    for k in range(N_MEASURED, N_MEASURED + N_LOST, 5):
        along, normal = _leaf_frame(angles[k])
        q = AXIS_P + FACE_OFFSET_M * normal + 0.3 * along
        lines.append((math.atan2(along @ frame.e2, along @ frame.e1), frame.coordinates(q[None])[1][0]))
    assert np.linalg.norm(_intersection(lines)) > 0.5 * FACE_OFFSET_M
    assert _planes_tips_point({}, T_wc[:, :3, 3], tips[measured], frame) is None


def test_leaf_planes_orient_an_axis_a_short_arc_tilted():
    frames, T_wc, t, measured, lost, tips, angles = _scene(np.random.default_rng(3))
    rate = (angles[N_MEASURED - 1] - angles[N_MEASURED - 4]) / (3 / FPS)
    tilted = np.array([math.cos(math.radians(4.0)), 0.0, math.sin(math.radians(4.0))])  # 4 deg up out of the floor
    leaf = follow_leaf(frames, CAMERA, T_wc, t, measured, lost, tips, AXIS_P, tilted, rate_rad_s=rate)
    assert leaf.axis_direction is not None and leaf.axis_direction @ tilted > 0  # signed as the fitted axis
    err = math.degrees(math.acos(min(1.0, abs(float(leaf.axis_direction @ AXIS_U)))))
    assert err < AXIS_DIRECTION_TOL_DEG, err
    # Planes that barely turn (a leaf followed over a few degrees) say nothing about the direction.
    few = np.zeros(len(t), bool)
    few[N_MEASURED:N_MEASURED + 4] = True
    assert follow_leaf(frames, CAMERA, T_wc, t, measured, few, tips, AXIS_P, tilted, rate_rad_s=rate).axis_direction is None


def test_nothing_is_followed_without_a_leaf_in_view():
    frames, T_wc, t, measured, lost, tips, angles = _scene(np.random.default_rng(2))
    empty = [type(f)(np.full_like(f.depth_m(), np.nan)) for f in frames]
    leaf = follow_leaf(empty, CAMERA, T_wc, t, measured, lost, tips, AXIS_P, AXIS_U, rate_rad_s=1.0)
    assert not np.isfinite(leaf.turn_rad).any() and leaf.axis_point is None and leaf.axis_direction is None


# ------------------------------------------------------------------------------------------ a rendered dishwasher

RANGE_TOL_RAD = 0.1  # the tracked joint's range vs the true opening (measured: 0.009 rad of 1.25)
SPAN_SHORT_FRACTION = 0.8  # the measured span alone falls short of the opening by more than this (0.58 of it)


def test_rendered_dishwasher_range_is_the_whole_opening_not_the_seen_part(tmp_path):
    import json

    from artisg.articulation import estimate_from_trajectory
    from artisg.demo import load_demo
    from artisg.sim.demonstrator import demonstrate
    from artisg.sim.scene import build_scene
    from artisg.tracking import track_demo

    # A drop-down door: the hand ends under it, out of the camera's sight, for the last ~40 % of the swing.
    demonstrate(build_scene("kitchen", 0), tmp_path / "demo", element_id="dishwasher_0/handle_0", view="static",
                rng=np.random.default_rng(3), fps=10, open_duration_s=3.0, progress=False,
                truth_path=tmp_path / "truth.json", sphere_visibility=False)
    truth = json.loads((tmp_path / "truth.json").read_text())
    result = track_demo(load_demo(tmp_path / "demo"), T_world_anchor=np.reshape(truth["T_world_anchor"], (4, 4)))
    opened = float(np.ptp([f["q"] for f in truth["frames"] if f["grasped"]]))
    assert result.joint.type == "revolute"
    assert abs(result.joint.range - opened) < RANGE_TOL_RAD
    assert estimate_from_trajectory(result.evidence_trajectory()).range < SPAN_SHORT_FRACTION * opened
