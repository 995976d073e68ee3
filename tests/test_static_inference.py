"""Static-inference baseline on synthetic box scans: the person's rules give the expected joints."""

import numpy as np
import pytest

from artisg.baselines import infer_articulation
from artisg.errors import InputError
from artisg.memory import ElementNode, ObjectNode

SPACING_M = 0.02
NOISE_M = 0.002


def _box(rng, x_range, y_range, z_range):
    """Surface points [m] of an axis-aligned box; its front is the +x face."""
    xs = np.arange(x_range[0], x_range[1] + 1e-9, SPACING_M)
    ys = np.arange(y_range[0], y_range[1] + 1e-9, SPACING_M)
    zs = np.arange(z_range[0], z_range[1] + 1e-9, SPACING_M)
    faces = []
    for x in x_range:
        yy, zz = np.meshgrid(ys, zs)
        faces.append(np.stack([np.full(yy.size, x), yy.ravel(), zz.ravel()], 1))
    for y in y_range:
        xx, zz = np.meshgrid(xs, zs)
        faces.append(np.stack([xx.ravel(), np.full(xx.size, y), zz.ravel()], 1))
    for z in z_range:
        xx, yy = np.meshgrid(xs, ys)
        faces.append(np.stack([xx.ravel(), yy.ravel(), np.full(xx.size, z)], 1))
    pts = np.concatenate(faces)
    return pts + rng.normal(0.0, NOISE_M, pts.shape)


def _bar(rng, centre, direction, length_m, n=200):
    """Points [m] of a thin bar handle of the given length along direction."""
    t = rng.uniform(-0.5, 0.5, n) * length_m
    pts = np.asarray(centre) + np.outer(t, direction)
    return pts + rng.normal(0.0, 0.004, pts.shape)


def _knob(rng, centre, radius_m=0.015, n=100):
    return np.asarray(centre) + rng.normal(0.0, radius_m / 2.0, (n, 3))


def _nodes(obj_pts, elem_pts, label):
    parent = ObjectNode(id="obj", label="cabinet", points=obj_pts)
    element = ElementNode(id="el", label=label, parent_id="obj", points=elem_pts)
    return element, parent


def _angle_deg(a, b):
    return np.degrees(np.arccos(np.clip(abs(np.dot(a, b)), 0.0, 1.0)))


def test_vertical_bar_near_right_edge_gives_door_hinged_on_left():
    rng = np.random.default_rng(0)
    # Front at x = 0.5 facing +x, y in [-0.3, 0.3]; viewer's right is +y.
    obj = _box(rng, (0.0, 0.5), (-0.3, 0.3), (0.0, 0.8))
    bar = _bar(rng, (0.53, 0.24, 0.45), (0.0, 0.0, 1.0), 0.15)
    art = infer_articulation(*_nodes(obj, bar, "handle"))
    assert art.type == "revolute"
    assert _angle_deg(art.axis_direction, [0, 0, 1]) < 5.0
    assert np.hypot(art.axis_point[0] - 0.5, art.axis_point[1] + 0.3) < 0.02
    # Pulling the handle (positive rotation) moves it out along +x.
    lever = np.array([0.53, 0.24, 0.45]) - art.axis_point
    assert np.cross(art.axis_direction, lever)[0] > 0
    assert art.range == pytest.approx(1.57)


def test_horizontal_bar_on_wide_low_front_gives_drawer():
    rng = np.random.default_rng(1)
    # Rotated box: front normal at 30 deg in the xy plane.
    obj = _box(rng, (0.0, 0.4), (-0.4, 0.4), (0.3, 0.55))
    bar = _bar(rng, (0.43, 0.0, 0.45), (0.0, 1.0, 0.0), 0.2)
    theta = np.deg2rad(30.0)
    R = np.array([[np.cos(theta), -np.sin(theta), 0], [np.sin(theta), np.cos(theta), 0], [0, 0, 1]])
    art = infer_articulation(*_nodes(obj @ R.T, bar @ R.T, "handle"))
    assert art.type == "prismatic"
    normal = R @ np.array([1.0, 0.0, 0.0])
    assert np.dot(art.axis_direction, normal) > 0
    assert _angle_deg(art.axis_direction, normal) < 5.0
    assert art.range == pytest.approx(0.35)


def test_top_horizontal_bar_on_tallish_low_front_flips_down_about_bottom_edge():
    rng = np.random.default_rng(2)
    # Dishwasher-like: 0.6 wide, 0.8 tall, 0.6 deep, on the floor.
    obj = _box(rng, (0.0, 0.6), (-0.3, 0.3), (0.0, 0.8))
    bar = _bar(rng, (0.63, 0.0, 0.74), (0.0, 1.0, 0.0), 0.4)
    art = infer_articulation(*_nodes(obj, bar, "handle"))
    assert art.type == "revolute"
    assert _angle_deg(art.axis_direction, [0, 1, 0]) < 5.0
    assert abs(art.axis_point[0] - 0.6) < 0.02
    assert abs(art.axis_point[2] - 0.0) < 0.02
    lever = np.array([0.63, 0.0, 0.74]) - art.axis_point
    assert np.cross(art.axis_direction, lever)[0] > 0
    assert art.range == pytest.approx(1.2)


def test_knob_in_middle_of_small_front_gives_drawer():
    rng = np.random.default_rng(3)
    obj = _box(rng, (0.0, 0.4), (-0.2, 0.2), (0.5, 0.7))
    knob = _knob(rng, (0.42, 0.0, 0.6))
    art = infer_articulation(*_nodes(obj, knob, "knob"))
    assert art.type == "prismatic"
    assert _angle_deg(art.axis_direction, [1, 0, 0]) < 5.0
    assert art.axis_direction[0] > 0


def test_button_pushes_inward_with_tiny_range():
    rng = np.random.default_rng(4)
    obj = _box(rng, (0.0, 0.4), (-0.3, 0.3), (0.9, 1.2))
    button = _knob(rng, (0.41, 0.2, 1.1), radius_m=0.01)
    art = infer_articulation(*_nodes(obj, button, "button"))
    assert art.type == "prismatic"
    assert art.axis_direction[0] < -0.99
    assert art.range < 0.05


def test_element_without_points_is_rejected():
    rng = np.random.default_rng(5)
    obj = _box(rng, (0.0, 0.4), (-0.3, 0.3), (0.0, 0.5))
    element, parent = _nodes(obj, np.zeros((0, 3)), "handle")
    with pytest.raises(InputError, match="no points"):
        infer_articulation(element, parent)


def test_unknown_label_is_rejected():
    rng = np.random.default_rng(6)
    obj = _box(rng, (0.0, 0.4), (-0.3, 0.3), (0.0, 0.5))
    element, parent = _nodes(obj, _knob(rng, (0.42, 0.0, 0.25)), "lever")
    with pytest.raises(InputError, match="handle, knob, button"):
        infer_articulation(element, parent)


def test_bottom_handle_on_wall_cabinet_lifts_up_about_top_edge():
    rng = np.random.default_rng(7)
    # Wall cabinet hung at 1.4-1.8 m, 0.8 wide: a horizontal bar near its bottom edge.
    obj = _box(rng, (0.0, 0.35), (-0.4, 0.4), (1.4, 1.8))
    bar = _bar(rng, (0.38, 0.0, 1.45), (0.0, 1.0, 0.0), 0.3)
    art = infer_articulation(*_nodes(obj, bar, "handle"))
    assert art.type == "revolute"
    assert _angle_deg(art.axis_direction, [0, 1, 0]) < 5.0
    assert abs(art.axis_point[2] - 1.8) < 0.02
    lever = np.array([0.38, 0.0, 1.45]) - art.axis_point
    assert np.cross(art.axis_direction, lever)[0] > 0
