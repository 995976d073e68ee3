"""Demonstration tracking: sphere PnP covariance, the SE(3) Kalman filter and smoother, track_demo on rendered frames,
and the `artisg track` command."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import artisg  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
import cv2
import mujoco

from artisg.errors import InputError
from artisg.tracking import (
    PoseFilterParams,
    TrackingError,
    TrackOptions,
    filter_poses,
    poses_from_xyzw,
    track_demo,
)
from artisg.tracking.pose_filter import STATUS_MEASURED, STATUS_PREDICTED, STATUS_REJECTED
from artisg.tracking.sphere_pose import solve_sphere_pose
from artisg.transforms import make_transform, quat_wxyz_from_xyzw
from robots.camera import T_world_cam_from_mujoco, intrinsics_from_mujoco
from robots.tracking_sphere import MarkerCorrespondences, generate_layout
from robots.umi import T_SPHERE_TIP, UmiNames, umi_spec

FPS = 30.0
SIGMA_POS_M = 0.002  # synthetic measurement noise
SIGMA_ROT_RAD = np.deg2rad(1.0)
SMOOTH_GAIN = 0.7  # smoothed mean error must be below this fraction of the raw one
JUMP_TOL_RAD = np.deg2rad(3.0)  # largest frame-to-frame rotation of the output (true motion ~0.5 deg/frame)
OUTLIER_POS_TOL_M = 0.008  # worst error vs truth with an outlier in 2 mm noise (4 sigma)
GAP_FORWARD_TOL_M = 0.12  # forward prediction after 1 s without measurements; the tip moves 9 cm meanwhile
GAP_SMOOTH_TOL_M = 0.02  # smoothed (interpolated) through the same gap; measured 14 mm
LOST_END_ON_CIRCLE_TOL_M = 0.003  # predicted lost end vs the 0.3 m circle the measured part shows
LOST_END_GAIN = 0.7  # its worst error vs truth is below this fraction of holding the last pose
LOST_END_YAW_TOL_DEG = 1.0  # predicted hand heading vs the predicted door angle (they turn together)
STOP_RANGE_TOL_RAD = np.radians(1.0)  # the range of a door lost as it reaches its end stop vs its last angle seen
HELD_FORWARD_MOVES_M = 0.02  # the online filter still runs on after the track is lost (it cannot know)
FOLLOW_TOL_M = 0.002  # after a persistent 30 cm offset the track follows the new measurements
NOISY_MOVE_RATIO = 0.6  # a 10x noisier PnP pose (100x covariance) moves the estimate at most this much as far
RENDER_TIP_MEDIAN_TOL_M = 0.002  # tracked tip vs truth on rendered 640x480 frames
RENDER_TIP_MAX_TOL_M = 0.005
RENDER_ROT_MEDIAN_TOL_RAD = np.deg2rad(0.5)
WIDTH, HEIGHT, FOVY_DEG = 640, 480, 45.0


# ------------------------------------------------------------------------------------------ synthetic tracks

def _door_track(n: int, rng=None, tremor_m: float = 0.0):
    """A tip sweeping 0.8 rad on a 0.3 m circle in a minimum-jerk profile, turning with it; (t, T (n, 4, 4))."""
    t = np.arange(n) / FPS
    s = t / t[-1]
    ang = 0.8 * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5)
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, 3] = np.stack([0.3 * np.cos(ang), 0.3 * np.sin(ang), 0.5 + 0.0 * ang], axis=1)
    if tremor_m:
        T[:, :3, 3] += tremor_m * np.sin(2 * np.pi * 10.0 * t)[:, None] * rng.normal(size=3)
    T[:, :3, :3] = Rotation.from_rotvec(np.outer(ang, [0.0, 0.0, 1.0])).as_matrix()
    return t, T


def _noisy(T, rng, sigma_pos=SIGMA_POS_M, sigma_rot=SIGMA_ROT_RAD):
    Tm = T.copy()
    Tm[:, :3, 3] += rng.normal(0.0, sigma_pos, (len(T), 3))
    Tm[:, :3, :3] = Rotation.from_rotvec(rng.normal(0.0, sigma_rot, (len(T), 3))).as_matrix() @ T[:, :3, :3]
    cov = np.tile(np.diag([sigma_pos ** 2] * 3 + [sigma_rot ** 2] * 3), (len(T), 1, 1))
    return Tm, cov


def _pos_err(A, B):
    return np.linalg.norm(A[:, :3, 3] - B[:, :3, 3], axis=1)


def _rot_err(A, B):
    return np.linalg.norm(Rotation.from_matrix(np.einsum("nij,nkj->nik", A[:, :3, :3], B[:, :3, :3])).as_rotvec(),
                          axis=1)


def test_smoothed_error_is_lower_than_raw():
    rng = np.random.default_rng(0)
    t, T = _door_track(150)
    Tm, cov = _noisy(T, rng)
    raw_p, raw_r = _pos_err(Tm, T).mean(), _rot_err(Tm, T).mean()
    fwd = filter_poses(t, Tm, cov, smooth=False)
    smo = filter_poses(t, Tm, cov, smooth=True)
    assert set(smo.status) == {STATUS_MEASURED}
    assert _pos_err(fwd.T_world, T).mean() < raw_p and _rot_err(fwd.T_world, T).mean() < raw_r
    assert _pos_err(smo.T_world, T).mean() < SMOOTH_GAIN * raw_p
    assert _rot_err(smo.T_world, T).mean() < SMOOTH_GAIN * raw_r


def test_quaternion_sign_flips_produce_no_jump():
    rng = np.random.default_rng(1)
    t, T = _door_track(90)
    Tm, cov = _noisy(T, rng)
    rows = np.concatenate([Tm[:, :3, 3], Rotation.from_matrix(Tm[:, :3, :3]).as_quat()], axis=1)
    flip = rng.random(len(rows)) < 0.5
    rows[flip, 3:] *= -1.0  # q and -q: the same rotation
    out = filter_poses(t, poses_from_xyzw(rows), cov)
    q = out.quaternions_xyzw()
    assert np.all(np.einsum("ij,ij->i", q[1:], q[:-1]) > 0)  # sign-continuous output
    assert np.max(_rot_err(out.T_world[1:], out.T_world[:-1])) < JUMP_TOL_RAD
    ref = filter_poses(t, Tm, cov)
    np.testing.assert_allclose(out.T_world, ref.T_world, atol=1e-9)


@pytest.mark.parametrize("kind", ["flip_180deg", "offset_10cm"])
def test_outlier_pose_is_rejected(kind):
    rng = np.random.default_rng(2)
    t, T = _door_track(90)
    Tm, cov = _noisy(T, rng)
    clean = filter_poses(t, Tm, cov)
    k = 45
    dropped, cov_dropped = Tm.copy(), cov.copy()
    dropped[k], cov_dropped[k] = np.nan, np.nan
    bad = Tm.copy()
    if kind == "flip_180deg":  # a PnP flip: turned half a turn about an axis through the sphere
        bad[k, :3, :3] = Rotation.from_rotvec([np.pi, 0, 0]).as_matrix() @ bad[k, :3, :3]
    else:
        bad[k, :3, 3] += [0.0, 0.1, 0.0]
    out = filter_poses(t, bad, cov)
    assert out.status[k] == STATUS_REJECTED
    assert np.sum(out.status == STATUS_REJECTED) == 1
    # rejected = not averaged in: the same as a frame without a measurement
    np.testing.assert_allclose(out.T_world, filter_poses(t, dropped, cov_dropped).T_world, atol=1e-12)
    assert np.max(_pos_err(out.T_world, T)) < OUTLIER_POS_TOL_M
    assert np.max(_pos_err(clean.T_world, T)) < OUTLIER_POS_TOL_M


def test_persistent_offset_restarts_the_track():
    """A registration jump moves every later measurement: they are rejected until the filter restarts on them."""
    rng = np.random.default_rng(3)
    t, T = _door_track(120)
    Tm, cov = _noisy(T, rng, sigma_pos=0.0005, sigma_rot=np.deg2rad(0.2))
    Tm[60:, :3, 3] += [0.3, 0.0, 0.0]  # too far for the coasting prediction to ever accept
    params = PoseFilterParams()
    out = filter_poses(t, Tm, cov, params=params)
    restart = 60 + params.max_consecutive_rejects - 1
    assert np.all(out.status[60:restart] == STATUS_REJECTED)
    assert out.restarts.tolist() == [0, restart]
    assert np.median(_pos_err(out.T_world[restart:], Tm[restart:])) < FOLLOW_TOL_M


def test_one_second_gap_is_coasted():
    rng = np.random.default_rng(4)
    t, T = _door_track(150)
    Tm, cov = _noisy(T, rng)
    gap = slice(60, 90)  # 1 s without a marker
    Tm[gap] = np.nan
    cov[gap] = np.nan
    fwd = filter_poses(t, Tm, cov, smooth=False)
    smo = filter_poses(t, Tm, cov, smooth=True)
    assert np.all(fwd.status[gap] == STATUS_PREDICTED)
    assert np.all(np.isfinite(fwd.T_world))
    assert np.max(_pos_err(fwd.T_world[gap], T[gap])) < GAP_FORWARD_TOL_M
    assert np.max(_pos_err(smo.T_world[gap], T[gap])) < GAP_SMOOTH_TOL_M
    assert np.all(np.diff(fwd.position_std[gap]) > 0)  # uncertainty grows while coasting


def test_smoothed_track_holds_the_last_measured_pose_instead_of_extrapolating():
    rng = np.random.default_rng(5)
    t, T = _door_track(150)
    Tm, cov = _noisy(T, rng)
    lost = slice(70, None)  # the sphere is lost while the tip is still moving fast
    Tm[lost] = np.nan
    cov[lost] = np.nan
    fwd = filter_poses(t, Tm, cov, smooth=False)
    smo = filter_poses(t, Tm, cov, smooth=True)
    last = 69
    assert np.allclose(smo.T_world[lost], smo.T_world[last])  # held, not run on at the last velocity
    assert np.linalg.norm(fwd.T_world[-1, :3, 3] - fwd.T_world[last, :3, 3]) > HELD_FORWARD_MOVES_M  # online: predicts
    assert np.all(smo.status[lost] == STATUS_PREDICTED)


def test_lost_end_is_predicted_along_the_joint_not_held_or_run_off_along_the_tangent():
    from artisg.articulation import estimate_from_trajectory
    from artisg.memory.articulation import Trajectory
    from artisg.tracking.lost_end import complete_lost_end, joint_coordinate

    rng = np.random.default_rng(8)
    t, T = _door_track(150)  # 0.8 rad on a 0.3 m circle about z through the origin, minimum jerk
    Tm, cov = _noisy(T, rng, sigma_pos=0.0005, sigma_rot=np.radians(0.2))
    lost = np.zeros(len(t), bool)
    lost[100:] = True  # the last 50 frames (1.7 s) out of sight, the door still closing its last 0.1 rad
    Tm[lost], cov[lost] = np.nan, np.nan
    smo = filter_poses(t, Tm, cov, smooth=True)
    measured = smo.status == STATUS_MEASURED
    poses = np.concatenate([smo.T_world[:, :3, 3], Rotation.from_matrix(smo.T_world[:, :3, :3]).as_quat()], axis=1)
    evidence = Trajectory(t[~lost], poses[~lost], np.ones((~lost).sum()))
    grasped = np.ones(len(t), bool)
    joint = estimate_from_trajectory(evidence)
    end = complete_lost_end(t, smo.T_world, grasped, measured, joint, tau_s=1.0)
    out = end.T_world_tip
    assert end.n_predicted == lost.sum() and end.axis_point is None and np.allclose(out[~lost], smo.T_world[~lost])
    radius = np.linalg.norm(out[lost, :2, 3], axis=1)
    assert np.max(np.abs(radius - 0.3)) < LOST_END_ON_CIRCLE_TOL_M  # on the door's circle, not off on a tangent
    angle = joint_coordinate(out[:, :3, 3], "revolute", np.zeros(3), np.array([0.0, 0.0, 1.0]))
    assert np.all(np.diff(angle[lost]) >= -1e-9)  # it goes on opening, slowing down
    held = np.max(_pos_err(smo.T_world[lost], T[lost]))
    assert np.max(_pos_err(out[lost], T[lost])) < LOST_END_GAIN * held  # nearer the truth than holding
    yaw = Rotation.from_matrix(out[lost, :3, :3]).as_rotvec()[:, 2]  # the hand turns with the door
    assert np.max(np.abs(yaw - angle[lost])) < np.radians(LOST_END_YAW_TOL_DEG)
    none = complete_lost_end(t, smo.T_world, np.zeros(len(t), bool), measured, joint, tau_s=1.0)
    assert none.n_predicted == 0 and np.allclose(none.T_world_tip, smo.T_world)  # nothing grasped after the last measurement: unchanged


def test_range_ends_where_the_evidence_does_not_where_the_extrapolated_lost_end_runs_on():
    """A lid swung at 1 rad/s into its end stop at 0.8 rad, the sphere lost just as it gets there: the lost end
    is extrapolated on past the stop (its rate decaying), but the range is the opening the evidence shows."""
    from types import SimpleNamespace

    from artisg.articulation import estimate_from_trajectory
    from artisg.memory.articulation import Trajectory
    from artisg.tracking.lost_end import joint_coordinate
    from artisg.tracking.tracker import TrackOptions, _completed_on_joint

    rng = np.random.default_rng(9)
    n = 150
    t = np.arange(n) / FPS
    stop_rad = 0.8
    ang = np.minimum(np.maximum(t - 1.0, 0.0) * 1.0, stop_rad)  # still for 1 s, then 1 rad/s into the stop at 1.8 s
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, 3] = np.stack([0.3 * np.cos(ang), 0.3 * np.sin(ang), 0.5 + 0.0 * ang], axis=1)
    T[:, :3, :3] = Rotation.from_rotvec(np.outer(ang, [0.0, 0.0, 1.0])).as_matrix()
    Tm, cov = _noisy(T, rng, sigma_pos=0.0005, sigma_rot=np.radians(0.2))
    lost = t > 1.78  # lost a frame before the stop, still moving
    Tm[lost], cov[lost] = np.nan, np.nan
    smo = filter_poses(t, Tm, cov, smooth=True)
    poses = np.concatenate([smo.T_world[:, :3, 3], Rotation.from_matrix(smo.T_world[:, :3, :3]).as_quat()], axis=1)
    joint = estimate_from_trajectory(Trajectory(t[~lost], poses[~lost], np.ones((~lost).sum())))
    result = SimpleNamespace(trajectory=SimpleNamespace(t=t), status=smo.status, grasped=np.ones(n, bool))
    T_final, completed = _completed_on_joint(result, smo.T_world, joint, TrackOptions())
    opened = joint_coordinate(T_final[:, :3, 3], "revolute", np.zeros(3), np.array([0.0, 0.0, 1.0]))
    assert opened[-1] > stop_rad + 2 * STOP_RANGE_TOL_RAD  # the extrapolation runs on past the stop ...
    assert abs(completed.range - ang[~lost][-1]) < STOP_RANGE_TOL_RAD  # ... the range is the last one seen


def test_noisier_measurement_moves_the_estimate_less():
    rng = np.random.default_rng(5)
    t, T = _door_track(60)
    Tm, cov = _noisy(T, rng, sigma_pos=0.0005, sigma_rot=np.deg2rad(0.2))
    k = 40
    moves = []
    for scale in (1.0, 10.0):  # PnP with a 10x larger reprojection error -> 100x the covariance
        m, c = Tm.copy(), cov.copy()
        m[k, :3, 3] += [0.004, 0.0, 0.0]  # a 4 mm disturbance, inside the gate either way
        c[k] *= scale ** 2
        base = filter_poses(t[:k + 1], Tm[:k + 1], cov[:k + 1], smooth=False).T_world[k]
        out = filter_poses(t[:k + 1], m[:k + 1], c[:k + 1], smooth=False)
        assert out.status[k] == STATUS_MEASURED
        moves.append(np.linalg.norm(out.T_world[k, :3, 3] - base[:3, 3]))
    assert moves[1] < NOISY_MOVE_RATIO * moves[0]  # measured 0.49


def test_filter_inputs_are_checked():
    t, T = _door_track(10)
    with pytest.raises(InputError, match="no frame has a pose measurement"):
        filter_poses(t, np.full_like(T, np.nan), np.full((10, 6, 6), np.nan))
    with pytest.raises(InputError, match="strictly increasing"):
        filter_poses(t[::-1], T, np.tile(np.eye(6), (10, 1, 1)))
    with pytest.raises(InputError, match="accel_psd"):
        PoseFilterParams(accel_psd=-1.0)


def test_pnp_covariance_grows_with_pixel_noise_and_shrinks_with_corners():
    layout = generate_layout()
    from robots.camera import PinholeIntrinsics

    intr = PinholeIntrinsics(WIDTH, HEIGHT, 580.0, 580.0, (WIDTH - 1) / 2, (HEIGHT - 1) / 2)
    T_cam_sphere = make_transform(Rotation.from_rotvec([0.3, -0.4, 0.2]).as_matrix(), [0.02, -0.01, 0.6])
    rng = np.random.default_rng(6)

    def meas(ids, noise_px):
        obj = np.concatenate([layout.corners_of(i) for i in ids])
        cam = obj @ T_cam_sphere[:3, :3].T + T_cam_sphere[:3, 3]
        img = intr.project(cam) + rng.normal(0.0, noise_px, (len(obj), 2))
        return solve_sphere_pose(MarkerCorrespondences(obj, img, np.array(ids)), intr)

    few, many, noisy = meas([0, 6, 7], 0.5), meas([0, 6, 7, 8, 18, 19, 20], 0.5), meas([0, 6, 7], 3.0)
    pos_var = [np.trace(m.cov_cam[:3, :3]) for m in (few, many, noisy)]
    assert pos_var[1] < pos_var[0] < pos_var[2]
    assert np.linalg.norm(few.T_cam_sphere[:3, 3] - T_cam_sphere[:3, 3]) < 0.005
    assert solve_sphere_pose(MarkerCorrespondences(np.zeros((0, 3)), np.zeros((0, 2)), np.zeros(0, int)), intr) is None


# ------------------------------------------------------------------------------------------ rendered frames

def _render_demo(root, n_frames: int, seed: int, hide=slice(0, 0), distractors: bool = False):
    """Render the UMI sphere sweeping a door-like arc in front of a fixed camera; write a demo folder.

    Returns (demo folder, true T_world_tip (n, 4, 4)). Truth stays in the test.
    """
    from artisg.demo import DemoWriter

    spec = umi_spec()
    spec.worldbody.add_camera(name="cam", pos=[0, 0, 0], fovy=FOVY_DEG)
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[2, 2, 0.1], pos=[0, 0, -1.5],
                            rgba=[0.5, 0.48, 0.45, 1])
    model = spec.compile()
    data = mujoco.MjData(model)
    renderer = mujoco.Renderer(model, HEIGHT, WIDTH)
    mujoco.mj_forward(model, data)
    T_world_cam = T_world_cam_from_mujoco(data, "cam")
    intr = intrinsics_from_mujoco(model, "cam", WIDTH, HEIGHT)
    rng = np.random.default_rng(seed)
    # the sphere seen from above its handle: its camera direction has a sphere-frame y >= 0.3
    while True:
        R0 = Rotation.random(random_state=rng).as_matrix()
        if (R0.T @ [0.0, 0.0, -1.0])[1] > 0.3:
            break
    t, T_door = _door_track(n_frames, rng, tremor_m=0.001)
    names = UmiNames("umi")
    adr = model.joint(names.free_joint).qposadr[0]
    truth = []
    d4 = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    d5 = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_5X5_50)
    stray = [cv2.aruco.generateImageMarker(d5, 3, 60), cv2.aruco.generateImageMarker(d4, 40, 60)]
    with DemoWriter(root, intr, fps=FPS, registration="shared", anchor=None, sphere_layout=generate_layout(),
                    T_sphere_tip=T_SPHERE_TIP) as writer:
        for k in range(n_frames):
            # door frame: circle centre 0.65 m ahead, 0.3 m left; the sphere turns about the camera's y
            p = T_door[k, :3, 3]
            R_y = Rotation.from_rotvec([0.0, -0.6 * np.arctan2(p[1], p[0]), 0.0]).as_matrix()
            T_cam_sphere = make_transform(R_y @ R0, [p[0] - 0.3 + 0.05, 0.02 + (p[2] - 0.5), 0.55 + 0.5 * p[1]])
            T_world_tip = T_world_cam @ T_cam_sphere @ T_SPHERE_TIP
            data.qpos[adr:adr + 3] = T_world_tip[:3, 3]
            data.qpos[adr + 3:adr + 7] = quat_wxyz_from_xyzw(Rotation.from_matrix(T_world_tip[:3, :3]).as_quat())
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, "cam")
            img = renderer.render().copy()
            if hide.start <= k < hide.stop:
                img[:] = 128
            if distractors:
                for j, m in enumerate(stray):
                    img[20:100, 20 + 100 * j:100 + 100 * j] = 255
                    img[30:90, 30 + 100 * j:90 + 100 * j] = m[:, :, None]
            truth.append(T_world_tip)
            writer.add(img, np.full((HEIGHT, WIDTH), np.nan, np.float32), T_world_cam, k, True)
    renderer.close()
    return root, np.array(truth)


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    from artisg.demo import load_demo

    root, truth = _render_demo(tmp_path_factory.mktemp("track") / "demo", 60, seed=7, hide=slice(30, 40))
    return load_demo(root), truth


def test_tracked_tip_matches_truth_on_rendered_frames(rendered):
    demo, truth = rendered
    res = track_demo(demo)
    T_tip = poses_from_xyzw(res.trajectory.poses)
    err = _pos_err(T_tip, truth)
    rot = _rot_err(T_tip, truth)
    ok = res.status == STATUS_MEASURED
    print(f"\ntracked tip: median {1e3 * np.median(err):.2f} mm, max {1e3 * err.max():.2f} mm, "
          f"rot median {np.rad2deg(np.median(rot)):.3f} deg; measured {ok.sum()}/{len(ok)}, "
          f"rms px {np.nanmedian(res.reprojection_rms_px):.3f}, markers {res.n_markers[ok].min()}-{res.n_markers.max()}; "
          f"raw median {1e3 * np.median(_pos_err(poses_from_xyzw(res.raw_poses[ok]), truth[ok])):.2f} mm")
    assert np.all(res.status[30:40] == STATUS_PREDICTED)  # the hidden frames
    assert res.count(STATUS_MEASURED) >= 45
    assert np.median(err) < RENDER_TIP_MEDIAN_TOL_M and np.max(err) < RENDER_TIP_MAX_TOL_M
    assert np.median(rot) < RENDER_ROT_MEDIAN_TOL_RAD
    assert np.all(res.trajectory.quality[~ok] == 0) and np.all(res.trajectory.quality[ok] > 0)


def test_wrong_dictionary_and_wrong_id_markers_are_ignored(tmp_path):
    from artisg.demo import load_demo

    root, _ = _render_demo(tmp_path / "demo", 12, seed=7, distractors=True)
    a = track_demo(load_demo(root))
    clean_root, _ = _render_demo(tmp_path / "clean", 12, seed=7)
    c = track_demo(load_demo(clean_root))
    np.testing.assert_allclose(a.trajectory.poses, c.trajectory.poses, atol=1e-9)
    np.testing.assert_array_equal(a.n_markers, c.n_markers)


def test_tracking_fails_clearly_without_markers(tmp_path):
    from artisg.demo import load_demo

    root, _ = _render_demo(tmp_path / "dark", 4, seed=1, hide=slice(0, 4))
    with pytest.raises(TrackingError, match="no frame shows"):
        track_demo(load_demo(root))
    with pytest.raises(InputError, match="refinement"):
        TrackOptions(refinement="sharpen")


def test_track_command_writes_a_track_that_estimate_reads(rendered, tmp_path, capsys):
    import argparse

    from artisg.cli import track_cmd
    from artisg.articulation import estimate_track_file

    demo, _ = rendered
    parser = argparse.ArgumentParser(prog="artisg")
    track_cmd.add_parser(parser.add_subparsers(dest="verb"))
    out = tmp_path / "door.txt"
    args = parser.parse_args(["track", str(demo.root), "--json", "--out", str(out)])
    assert args.run(args) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["n_frames"] == 60 and doc["n_measured"] + doc["n_rejected"] + doc["n_predicted"] == 60
    assert doc["n_predicted"] >= 10 and doc["out"] == str(out)
    assert set(doc["articulation"]) >= {"type", "axis", "range", "residual", "bic", "n_poses", "inlier_fraction"}
    rows = np.loadtxt(out)
    assert rows.shape == (60, 9) and np.all(np.diff(rows[:, 7]) > 0)
    est = estimate_track_file(out)
    assert est.type == doc["articulation"]["type"] and est.n_poses == 60
    assert not list(tmp_path.glob(".door.txt.*"))  # written atomically, no temporary left


def test_single_marker_sightings_after_a_hide_are_not_the_span_s_end():
    """The sphere going under a drop-down door after a hide: three single-marker sightings 2-3 cm off ended
    the measured span, and the lost end started from the last. They are predicted frames instead; a single
    marker right after good measurements, or followed by a good one, is kept."""
    from artisg.tracking.tracker import STATUS_MEASURED, STATUS_PREDICTED, WEAK_SIGHTING_GAP_S, _weak_sightings

    n = 60
    t = np.arange(n) / 30.0
    grasped = np.ones(n, bool)

    def pattern(s: str):
        status = np.array([STATUS_MEASURED if c in "Mm" else STATUS_PREDICTED for c in s.ljust(n, ".")])
        markers = np.array([3 if c == "M" else 1 if c == "m" else 0 for c in s.ljust(n, ".")])
        return _weak_sightings(t, status, markers, grasped)

    gap = "." * int(np.ceil(WEAK_SIGHTING_GAP_S * 30.0))
    weak = pattern("M" * 20 + gap + "m..m..m")
    assert np.flatnonzero(weak).tolist() == [20 + len(gap), 23 + len(gap), 26 + len(gap)]
    assert not pattern("M" * 20 + "m" + "." * 20).any()  # no hide between: kept
    assert np.flatnonzero(pattern("M" * 20 + "m" + gap + "m")).tolist() == [21 + len(gap)]  # only after the hide
    assert not pattern("M" * 20 + gap + "m..M").any()  # a good measurement after them: kept
