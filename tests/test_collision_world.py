"""The collision world carved from a scan: states, signed distances, cutting parts out, array round trip."""

import numpy as np
import pytest

from artisg.errors import GraphError, InputError
from artisg.graph.collision_world import (CollisionWorld, CollisionWorldParams, VoxelState, build_collision_world)
from artisg.graph.fusion import backproject, pixel_rays
from artisg.scan import ScanWriter, load_scan
from robots.camera import PinholeIntrinsics

VOXEL_M = 0.02
# The carved surface lies on a voxel face, the true one anywhere in the voxel: distances agree within a voxel.
DISTANCE_TOL_M = VOXEL_M
# Trilinear gradients of a distance field have norm about 1 away from its ridges.
GRADIENT_NORM_TOL = 0.15
# Box in front of the cameras: x (depth direction), y, z ranges [m]; its face at x = 1.01 lies mid-voxel.
BOX = np.array([[1.01, 1.4], [-0.3, 0.3], [0.6, 1.4]])
CAMERA_Z_M = 1.0
# The cameras look along world +x: OpenCV x right = world -y, y down = world -z, z forward = world +x.
R_WORLD_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
K = PinholeIntrinsics(96, 72, 60.0, 60.0, 47.5, 35.5)
# Camera y offsets [m]: three views, so each face voxel gets the default min_hits readings.
CAMERA_Y_M = (-0.05, 0.0, 0.05)


def _box_depth(T_world_cam: np.ndarray) -> np.ndarray:
    """Planar depth [m] (H, W) of the solid BOX and the floor z = 0 seen from T_world_cam (slab ray casting)."""
    rays_cam = pixel_rays(K).reshape(-1, 3).astype(np.float64)
    dirs = rays_cam @ T_world_cam[:3, :3].T
    origin = T_world_cam[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = (BOX[:, 0] - origin) / dirs
        t1 = (BOX[:, 1] - origin) / dirs
        near = np.nanmax(np.minimum(t0, t1), axis=1)
        far = np.nanmin(np.maximum(t0, t1), axis=1)
        t_box = np.where((near <= far) & (near > 0), near, np.inf)
        t_floor = np.where(dirs[:, 2] < 0, -origin[2] / dirs[:, 2], np.inf)
    t = np.minimum(t_box, t_floor)  # ray parameter = planar depth, since the rays have z = 1
    return np.where(np.isfinite(t), t, np.nan).reshape(K.height, K.width)


def _pose(y: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R_WORLD_CAM
    T[:3, 3] = [0.0, y, CAMERA_Z_M]
    return T


@pytest.fixture(scope="module")
def box_scan(tmp_path_factory):
    root = tmp_path_factory.mktemp("box") / "scan"
    with ScanWriter(root, K) as w:
        for i, y in enumerate(CAMERA_Y_M):
            T = _pose(y)
            w.add(np.zeros((K.height, K.width, 3), np.uint8), _box_depth(T), T, 0.1 * i)
    return load_scan(root)


PARAMS = CollisionWorldParams(voxel_size_m=VOXEL_M, pixel_stride=1)


@pytest.fixture(scope="module")
def world(box_scan):
    return build_collision_world(box_scan, PARAMS)


@pytest.fixture(scope="module")
def world_unknown_free(box_scan):
    return build_collision_world(box_scan, CollisionWorldParams(voxel_size_m=VOXEL_M, pixel_stride=1,
                                                                unknown_is_occupied=False))


def _at(x, y, z):
    return np.array([[x, y, z]], float)


def test_the_camera_frame_is_a_rotation():
    assert np.allclose(R_WORLD_CAM @ R_WORLD_CAM.T, np.eye(3)) and np.isclose(np.linalg.det(R_WORLD_CAM), 1.0)


def test_face_is_occupied_the_space_before_it_free_and_behind_it_unknown(world):
    face = np.array([[1.015, y, z] for y in (-0.2, 0.0, 0.2) for z in (0.7, 1.0, 1.3)])
    assert np.all(world.state(face) == VoxelState.OCCUPIED)
    between = np.array([[x, 0.0, 1.0] for x in (0.2, 0.5, 0.8, 0.95)])
    assert np.all(world.state(between) == VoxelState.FREE)
    behind = np.array([[x, 0.0, 1.0] for x in (1.1, 1.3, 1.6)])
    assert np.all(world.state(behind) == VoxelState.UNKNOWN)
    assert world.state(_at(1e3, 0, 0))[0] == VoxelState.UNKNOWN  # outside the grid


def test_grid_covers_cameras_and_readings_with_the_floor_on_a_voxel_face(world):
    assert np.all(world.origin_m <= [-PARAMS.margin_m, min(CAMERA_Y_M) - PARAMS.margin_m, -PARAMS.margin_m])
    assert np.all(world.upper_m >= [1.01, max(CAMERA_Y_M), CAMERA_Z_M])
    assert np.isclose(world.origin_m[2] / VOXEL_M, round(world.origin_m[2] / VOXEL_M))
    assert world.state_grid.dtype == np.uint8 and world.sdf_m.dtype == np.float32
    assert sum(world.fractions().values()) == pytest.approx(1.0)


def test_distance_before_the_face_matches_the_analytic_distance(world):
    for x in (0.95, 0.9, 0.8):
        assert world.distance(_at(x, 0.0, 1.0))[0] == pytest.approx(1.01 - x, abs=DISTANCE_TOL_M)
    assert world.distance(_at(1.2, 0.0, 1.0))[0] < 0  # inside the (unknown) box


def test_gradient_points_away_from_the_box(world):
    g = world.gradient(_at(0.85, 0.0, 1.0))[0]
    assert g[0] < 0 and abs(np.linalg.norm(g) - 1.0) < GRADIENT_NORM_TOL
    # Against finite differences of `distance` (the interpolation is linear along each axis within a cell).
    p = _at(0.853, 0.011, 1.007)
    h = 1e-4
    fd = [(world.distance(p + h * e) - world.distance(p - h * e))[0] / (2 * h) for e in np.eye(3)]
    assert np.allclose(world.gradient(p)[0], fd, atol=1e-6)
    assert np.all(world.gradient(_at(1e3, 0, 0)) == 0)


def test_the_floor_is_an_obstacle(world, world_unknown_free):
    below = np.array([[x, 0.0, -0.01] for x in (0.0, 0.5, 1.0, 2.0)])
    assert np.all(world.state(below) == VoxelState.OCCUPIED)
    # Unknown as free: the floor is the nearest obstacle under the cameras.
    for z in (0.1, 0.3):
        assert world_unknown_free.distance(_at(0.3, 0.0, z))[0] == pytest.approx(z, abs=DISTANCE_TOL_M)
    assert world.distance(_at(0.3, 0.0, 0.3))[0] < 0.3 - DISTANCE_TOL_M  # unknown below the view comes closer


def test_outside_the_grid_follows_the_unknown_policy(world, world_unknown_free):
    assert world.distance(_at(-50, 0, 1))[0] == 0.0
    assert world_unknown_free.distance(_at(-50, 0, 1))[0] == np.inf


def test_without_points_frees_the_box(world_unknown_free):
    ys, zs = np.meshgrid(np.arange(-0.3, 0.301, 0.01), np.arange(0.6, 1.401, 0.01))
    face = np.stack([np.full(ys.size, 1.015), ys.ravel(), zs.ravel()], -1)
    cut = world_unknown_free.without_points(face, radius_m=0.03)
    assert np.all(cut.state(face) == VoxelState.FREE)
    assert cut.distance(_at(0.9, 0.0, 1.0))[0] > 0.5  # the box was the nearest obstacle; now the floor is
    assert world_unknown_free.state(face[:1])[0] == VoxelState.OCCUPIED  # a new world; the old one unchanged
    assert np.all(cut.state(_at(0.5, 0, -0.01)) == VoxelState.OCCUPIED)  # far from the points: as it was
    with pytest.raises(InputError, match="radius_m"):
        world_unknown_free.without_points(face, radius_m=-1.0)


def test_worlds_are_read_only(world):
    with pytest.raises(ValueError):
        world.state_grid[0, 0, 0] = VoxelState.FREE


def test_round_trip_through_arrays(world):
    for with_sdf in (True, False):
        arrays = world.to_arrays(with_sdf=with_sdf)
        back = CollisionWorld.from_arrays(arrays)
        assert arrays["state"].flags.writeable  # the caller's arrays are left as they were
        assert np.array_equal(back.state_grid, world.state_grid) and np.array_equal(back.sdf_m, world.sdf_m)
        assert np.array_equal(back.origin_m, world.origin_m) and back.voxel_size_m == world.voxel_size_m
        assert back.unknown_is_occupied == world.unknown_is_occupied


def _bad(arrays, key, value):
    out = dict(arrays)
    if value is None:
        del out[key]
    else:
        out[key] = value
    return out


@pytest.mark.parametrize("key, value, match", [
    ("state", None, "missing"),
    ("extra", np.zeros(3), "unknown"),
    ("state", "float", "uint8"),
    ("state", "seven", "holds 7"),
    ("state", np.zeros((1, 4, 4), np.uint8), "shape"),
    ("state", np.zeros((4097, 2, 2), np.uint8), "shape"),
    ("origin_m", np.array([0.0, np.nan, 0.0]), "origin_m"),
    ("origin_m", np.zeros(2), "origin_m"),
    ("voxel_size_m", np.array(0.0), "voxel_size_m"),
    ("voxel_size_m", np.array([0.02]), "voxel_size_m"),
    ("unknown_is_occupied", np.array(1), "bool"),
    ("sdf_m", "shape", "sdf_m"),
    ("sdf_m", "nan", "sdf_m"),
    ("sdf_m", "flipped", "sign"),
    ("sdf_m", "huge", "diagonal"),
])
def test_from_arrays_refuses_bad_arrays(world, key, value, match):
    arrays = world.to_arrays()
    if isinstance(value, str):
        value = {"float": arrays["state"].astype(np.float32), "seven": np.full_like(arrays["state"], 7),
                 "shape": arrays["sdf_m"][:-1], "nan": np.where(arrays["state"] == 1, np.nan, arrays["sdf_m"]),
                 "flipped": -arrays["sdf_m"], "huge": arrays["sdf_m"] * np.float32(1e4)}[value]
        value = value.astype(np.float32) if key == "sdf_m" else value
    with pytest.raises(GraphError, match=match):
        CollisionWorld.from_arrays(_bad(arrays, key, value))
    with pytest.raises(GraphError, match="mapping"):
        CollisionWorld.from_arrays([1, 2])


@pytest.mark.parametrize("kwargs", [{"voxel_size_m": 0.0}, {"voxel_size_m": float("nan")}, {"pixel_stride": 0},
                                    {"min_hits": True}, {"max_range_m": 0.0}, {"margin_m": -1.0},
                                    {"unknown_is_occupied": 1}])
def test_params_are_validated(kwargs):
    with pytest.raises(InputError, match=next(iter(kwargs))):
        CollisionWorldParams(**kwargs)


def test_a_scan_without_readings_is_refused(tmp_path):
    with ScanWriter(tmp_path / "blank", K) as w:
        for i in range(2):
            w.add(np.zeros((K.height, K.width, 3), np.uint8), np.zeros((K.height, K.width)), _pose(0.0), 0.1 * i)
    with pytest.raises(InputError, match="no depth reading"):
        build_collision_world(load_scan(tmp_path / "blank"))


def test_the_module_reads_no_simulator_state():
    import ast
    import inspect

    import artisg.graph.collision_world as builder
    import artisg.memory.collision_world as data

    for module in (builder, data):
        tree = ast.parse(inspect.getsource(module))
        names = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
        names += [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
        assert not [n for n in names if n.startswith(("artisg.sim", "artisg.eval", "mujoco"))], module.__name__


# ---------------------------------------------------------------------------------------- a rendered scan
N_TABLETOP_FRAMES = 10
# Share of the non-object surfaces (table, walls, floor: instance id 0) the scan saw that the world holds as
# obstacles within a voxel: a reading that only one ray ended in may stay unknown, and rarely one is carved.
MIN_NON_OBJECT_OBSTACLE_SHARE = 0.95


@pytest.fixture(scope="module")
def tabletop_scan(tmp_path_factory):
    import artisg  # noqa: F401  (MUJOCO_GL before mujoco)
    from artisg.sim.scanner import scan_scene
    from artisg.sim.scene import build_scene

    out = tmp_path_factory.mktemp("tabletop") / "scan"
    scan_scene(build_scene("tabletop", 0), out, n_frames=N_TABLETOP_FRAMES, rng=np.random.default_rng(0),
               progress=False)
    return load_scan(out)


def test_surfaces_that_are_no_object_are_obstacles_in_a_rendered_scan(tabletop_scan):
    """The table, walls and floor (no object node: instance id 0) are in the collision world."""
    world = build_collision_world(tabletop_scan)
    rays = pixel_rays(tabletop_scan.intrinsics)
    points = []
    for frame in tabletop_scan.frames[::3]:
        depth = frame.depth_m()
        keep = (frame.instances() == 0) & (depth < CollisionWorldParams().max_range_m)
        p, _ = backproject(depth, rays, frame.T_world_cam, keep)
        points.append(p[::50])
    points = np.concatenate(points).astype(np.float64)
    above_floor = points[points[:, 2] > 0.1]  # the table top and walls, not the floor slab the world adds anyway
    assert len(above_floor) > 100
    share = np.mean(world.distance(above_floor) <= world.voxel_size_m)
    assert share >= MIN_NON_OBJECT_OBSTACLE_SHARE
    fractions = world.fractions()
    assert fractions["free"] > 0.2 and fractions["occupied"] > 0.01


def test_signed_distance_against_two_exact_transforms():
    """Outside: exactly scipy's EDT to the obstacle voxels; inside: within a voxel of the EDT to free space."""
    from scipy import ndimage

    from artisg.graph.collision_world import signed_distance

    obstacle = np.random.default_rng(0).random((30, 25, 20)) < 0.05
    obstacle = ndimage.binary_dilation(obstacle, iterations=2)
    sdf = signed_distance(obstacle, VOXEL_M)
    outside = ndimage.distance_transform_edt(~obstacle) * VOXEL_M - VOXEL_M / 2
    inside = -(ndimage.distance_transform_edt(obstacle) * VOXEL_M - VOXEL_M / 2)
    assert np.allclose(sdf[~obstacle], outside[~obstacle], atol=1e-6)
    assert np.all(np.abs(sdf[obstacle] - inside[obstacle]) <= VOXEL_M + 1e-6)
    assert np.all(sdf[obstacle] < 0) and np.all(sdf[~obstacle] > 0)


def test_the_build_is_deterministic_and_queries_take_empty_input(box_scan, world):
    again = build_collision_world(box_scan, PARAMS)
    assert np.array_equal(again.state_grid, world.state_grid) and np.array_equal(again.sdf_m, world.sdf_m)
    empty = np.zeros((0, 3))
    assert world.distance(empty).shape == (0,) and world.gradient(empty).shape == (0, 3)
    assert world.state(empty).shape == (0,)
    with pytest.raises(InputError, match="shape"):
        world.distance(np.zeros((4, 2)))


def test_gap_filling_frees_holes_between_rays_but_not_behind_a_wall():
    from artisg.graph.collision_world import fill_gaps

    states = np.full((12, 12, 12), VoxelState.FREE, np.uint8)
    states[:, :, 8:] = VoxelState.UNKNOWN  # behind a flat boundary: never seen
    states[:, :, 7] = VoxelState.OCCUPIED  # the wall the rays ended on
    holes = [(3, 3, 3), (6, 2, 4), (8, 8, 2)]  # voxels no ray passed, inside the free space
    for h in holes:
        states[h] = VoxelState.UNKNOWN
    filled = fill_gaps(states, 1)
    assert all(filled[h] for h in holes)
    assert not filled[:, :, 8:].any() and not filled[:, :, 7].any()
    with pytest.raises(InputError, match="gap_fill_iterations"):
        CollisionWorldParams(gap_fill_iterations=-1)
