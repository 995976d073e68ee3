"""The camera's frame-to-frame motion from rendered RGB-D images (artisg.tracking.visual_odometry): right where
SLAM's prior is off by centimetres, and a SLAM jump shows in the images-vs-SLAM residual."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

import artisg  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
import cv2
import mujoco

from artisg.tracking.visual_odometry import odometry_residuals, relative_motion
from artisg.transforms import make_transform, quat_wxyz_from_xyzw
from robots.camera import R_MJCAM_CV, PinholeIntrinsics, intrinsics_from_mujoco

WIDTH, HEIGHT = 640, 480
MOTION_TOL_M = 0.003  # measured camera motion vs the true one (measured: under 1 mm)
MOTION_TOL_DEG = 0.2
JUMP = np.array([0.012, -0.015, 0.008])  # a SLAM relocalisation [m]
JUMP_TOL_M = 0.004  # the residual at the jump vs -JUMP; SLAM is exact here, so this is the images' error


def _room():
    """A floor and three boxes with random-dot textures, and a camera on a mocap body."""
    spec = mujoco.MjSpec()
    tex = spec.add_texture(name="dots", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_FLAT,
                           mark=mujoco.mjtMark.mjMARK_RANDOM, random=0.08, width=512, height=512,
                           rgb1=[0.55, 0.5, 0.45], rgb2=[0.1, 0.1, 0.1], markrgb=[0.95, 0.95, 0.9])
    mat = spec.add_material(name="dots", texrepeat=[3, 3])
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "dots"
    del tex
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.1], material="dots")
    for pos, size in (([1.2, 0.3, 0.4], [0.3, 0.3, 0.4]), ([1.5, -0.6, 0.6], [0.25, 0.35, 0.6]),
                      ([0.9, -0.2, 0.15], [0.15, 0.15, 0.15])):
        spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=pos, size=size, material="dots")
    head = spec.worldbody.add_body(name="head", mocap=True)
    head.add_camera(name="cam", fovy=58.0)
    model = spec.compile()
    return model, mujoco.MjData(model)


def _render(model, data, renderer, T_world_cam):
    """RGB, grey and planar depth [m] seen from T_world_cam (OpenCV camera convention)."""
    R_mj = T_world_cam[:3, :3] @ R_MJCAM_CV.T
    data.mocap_pos[0] = T_world_cam[:3, 3]
    data.mocap_quat[0] = quat_wxyz_from_xyzw(Rotation.from_matrix(R_mj).as_quat())
    mujoco.mj_forward(model, data)
    renderer.update_scene(data, "cam")
    rgb = renderer.render().copy()
    renderer.enable_depth_rendering()
    renderer.update_scene(data, "cam")
    depth = renderer.render().copy()
    renderer.disable_depth_rendering()
    return rgb, cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), depth.astype(np.float32)


def _look(eye, target):
    z = (np.asarray(target, float) - eye) / np.linalg.norm(np.asarray(target, float) - eye)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    return make_transform(np.column_stack([x, np.cross(z, x), z]), eye)


class _Frame:
    def __init__(self, rgb, depth):
        self.rgb, self.depth = rgb, depth

    def color(self):
        return self.rgb

    def depth_m(self):
        return self.depth


def _poses():
    """Three head poses, each 3 cm sideways and 3.4 deg turned from the one before."""
    eye = np.array([-0.3, 0.0, 1.5])
    return [_look(eye + [0.0, 0.03 * i, -0.01 * i], [1.2, -0.15 + 0.12 * i, 0.3]) for i in range(3)]


def test_motion_is_measured_where_the_prior_is_off():
    model, data = _room()
    renderer = mujoco.Renderer(model, HEIGHT, WIDTH)
    camera = intrinsics_from_mujoco(model, "cam", WIDTH, HEIGHT)
    T0, T1, _ = _poses()
    _, g0, d0 = _render(model, data, renderer, T0)
    _, g1, _ = _render(model, data, renderer, T1)
    renderer.close()
    T_true = np.linalg.inv(T0) @ T1
    prior = T_true.copy()
    prior[:3, 3] += [0.02, -0.015, 0.01]  # SLAM 2.7 cm off
    motion = relative_motion(g0, d0, g1, camera, prior)
    assert motion is not None and motion.n_inliers > 50
    assert np.linalg.norm(motion.T_cam0_cam1[:3, 3] - T_true[:3, 3]) < MOTION_TOL_M
    dR = motion.T_cam0_cam1[:3, :3].T @ T_true[:3, :3]
    assert np.degrees(np.linalg.norm(Rotation.from_matrix(dR).as_rotvec())) < MOTION_TOL_DEG


def test_slam_jump_shows_in_the_residual_and_nowhere_else():
    model, data = _room()
    renderer = mujoco.Renderer(model, HEIGHT, WIDTH)
    camera = intrinsics_from_mujoco(model, "cam", WIDTH, HEIGHT)
    poses = _poses()
    frames = [_Frame(*(lambda r: (r[0], r[2]))(_render(model, data, renderer, T))) for T in poses]
    renderer.close()
    T_slam = np.array(poses)
    T_slam[2:, :3, 3] += JUMP  # relocalisation at frame 2
    r = odometry_residuals(frames, camera, T_slam, np.array([1, 2]))
    assert np.linalg.norm(r[0]) < JUMP_TOL_M  # frames 0 -> 1: SLAM and images agree
    assert np.linalg.norm(r[1] + JUMP) < JUMP_TOL_M  # frames 1 -> 2: the images did not jump


def test_blank_images_give_no_motion():
    camera = PinholeIntrinsics(WIDTH, HEIGHT, 400.0, 400.0, 319.5, 239.5)
    grey = np.full((HEIGHT, WIDTH), 128, np.uint8)
    assert relative_motion(grey, np.ones((HEIGHT, WIDTH), np.float32), grey, camera, np.eye(4)) is None
