"""Simulated scans: the walk, rendering vs ray casting, the noise model's statistics, instance ids, atomicity."""

import argparse
import json
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

import artisg
from artisg.cli import scan_cmd
from artisg.errors import InputError
from artisg.scan import load_scan
from artisg.sim import scanner as scanner_mod
from artisg.sim.scanner import FOVY_DEG, ScanRenderer, look_at_opencv, plan_walk, scan_scene
from artisg.sim.scene import build_object_scene, build_scene
from artisg.sim.sensor_noise import (NOISE_PRESETS, SensorNoise, apply_depth_noise, depth_sigma_m,
                                     incidence_angle_rad, slam_poses)
from robots.camera import PinholeIntrinsics

W, H = 320, 240  # [px]
N_FRAMES = 10
SEED = 7
DEPTH_TOL_M = 0.002  # rendered vs ray-cast depth on flat geoms, 1 mm quantisation included
FLOOR_Z_TOL_M = 0.002
SIGMA_REL_TOL = 0.15  # per-bin noise std vs the model
VISIBLE_GROUPS = np.array([1, 1, 1, 0, 0, 0], np.uint8)
FLAT_GEOMS = (int(mujoco.mjtGeom.mjGEOM_BOX), int(mujoco.mjtGeom.mjGEOM_PLANE))
EXAMPLE = Path(artisg.__file__).parent / "sim" / "data" / "example_cabinet.xml"


@pytest.fixture(scope="module")
def kitchen():
    return build_scene("kitchen", 0)


@pytest.fixture(scope="module")
def scans(kitchen, tmp_path_factory):
    """The same walk scanned without and with noise, true poses beside."""
    root = tmp_path_factory.mktemp("scans")
    out = {}
    for name, noise in (("clean", SensorNoise.none()), ("noisy", SensorNoise.default())):
        scan_scene(kitchen, root / name, n_frames=N_FRAMES, noise=noise, rng=np.random.default_rng(SEED),
                   width=W, height=H, progress=False, truth_path=root / f"{name}_truth.json")
        out[name] = load_scan(root / name)
        out[name + "_truth"] = np.array([np.reshape(f["T_world_cam"], (4, 4)) for f in
                                         json.loads((root / f"{name}_truth.json").read_text())["frames"]])
    return out


def _pixel_rays(K: PinholeIntrinsics, step: int):
    u, v = np.meshgrid(np.arange(0, K.width, step), np.arange(0, K.height, step))
    rays = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones(u.shape)], axis=-1).reshape(-1, 3)
    return u.ravel(), v.ravel(), rays


def _raycast(model, data, T_world_cam, rays_cam):
    """Planar depth [m], hit geom and world normal of each camera-frame ray (N, 3) (z = 1)."""
    n = len(rays_cam)
    vec = (rays_cam @ T_world_cam[:3, :3].T).ravel()
    geom, dist, normal = np.zeros(n, np.int32), np.zeros(n), np.zeros(3 * n)
    mujoco.mj_multiRay(model, data, T_world_cam[:3, 3].copy(), vec, VISIBLE_GROUPS, True, -1, geom, dist, normal,
                       n, 100.0)
    return dist, geom, normal.reshape(n, 3)  # rays have z = 1: distance along them is planar depth


def test_scan_loads_with_the_camera_and_labels(scans, kitchen):
    scan = scans["noisy"]
    assert len(scan) == N_FRAMES and scan.has_instances
    K = scan.intrinsics
    assert (K.width, K.height) == (W, H)
    assert K.fy == pytest.approx(H / (2 * math.tan(math.radians(FOVY_DEG) / 2)))
    assert scan.instance_labels == {k: o.label for k, o in enumerate(kitchen.truth.objects, start=1)}
    t = [f.t for f in scan.frames]
    assert all(b > a for a, b in zip(t, t[1:]))
    # Only sensor data: no object ids, joints or element names in scan.json.
    text = (scan.root / "scan.json").read_text()
    for o in kitchen.truth.objects:
        assert o.id not in text and o.body_name + "/" not in text


def test_clean_depth_matches_ray_casting(scans, kitchen):
    """Noise-free depth, back-projected with the written pose and intrinsics, lands on the scene's geometry."""
    scan = scans["clean"]
    model, data = kitchen.model, kitchen.make_data()
    np.testing.assert_allclose(np.array([f.T_world_cam for f in scan.frames]), scans["clean_truth"], atol=1e-12)
    lut = {}
    for k, o in enumerate(kitchen.truth.objects, start=1):
        for g in o.geom_names:
            lut[model.geom(g).id] = k
    element_geoms = {model.geom(g).id for e in kitchen.truth.elements for g in e.geom_names}
    floor = model.geom("room/floor").id
    n_flat = n_floor = n_element = 0
    for frame in scan.frames[::3]:
        u, v, rays = _pixel_rays(scan.intrinsics, 2)
        dist, geom, _ = _raycast(model, data, frame.T_world_cam, rays)
        depth, inst = frame.depth_m()[v, u], frame.instances()[v, u]
        # Away from depth edges a pixel's centre ray and the rasteriser agree on what is hit.
        d_full = frame.depth_m()
        pad = np.pad(d_full, 1, mode="edge")
        jump = np.max([np.abs(pad[1 + dy:H + 1 + dy, 1 + dx:W + 1 + dx] - d_full)
                       for dy in (-1, 0, 1) for dx in (-1, 0, 1)], axis=0)[v, u]
        ok = (geom >= 0) & (jump < 0.02) & np.isfinite(depth)
        flat = ok & np.isin(model.geom_type[geom], FLAT_GEOMS)
        assert np.abs(depth[flat] - dist[flat]).max() < DEPTH_TOL_M
        expected = np.array([lut.get(int(g), 0) for g in geom])
        assert (inst[ok] == expected[ok]).mean() > 0.995
        on_floor = ok & (geom == floor)
        pts = frame.T_world_cam[:3, :3] @ (rays[on_floor] * depth[on_floor, None]).T + frame.T_world_cam[:3, 3:4]
        assert np.abs(pts[2]).max() < FLOOR_Z_TOL_M
        is_element = ok & np.isin(geom, list(element_geoms))
        assert (inst[is_element] == expected[is_element]).all()  # element pixels carry their object's id
        n_flat, n_floor, n_element = n_flat + flat.sum(), n_floor + on_floor.sum(), n_element + is_element.sum()
    assert n_flat > 5000 and n_floor > 1000 and n_element > 10


def test_depth_noise_grows_with_distance_as_modelled(scans):
    noise = SensorNoise.default()
    err, z_all, th_all = [], [], []
    for clean, noisy in zip(scans["clean"].frames, scans["noisy"].frames):
        z, zn = clean.depth_m(), noisy.depth_m()
        theta = incidence_angle_rad(z, scans["clean"].intrinsics)
        ok = np.isfinite(z) & np.isfinite(zn) & (np.nan_to_num(theta, nan=2.0) < math.radians(45))
        err.append(zn[ok] - z[ok])
        z_all.append(z[ok])
        th_all.append(theta[ok])
    err, z, theta = np.concatenate(err), np.concatenate(z_all), np.concatenate(th_all)
    quant_var = 2 / 12 * 0.001**2  # both depths are rounded to 1 mm
    bins = np.arange(1.0, 4.01, 0.5)
    measured, modelled = [], []
    for lo, hi in zip(bins, bins[1:]):
        sel = (z >= lo) & (z < hi)
        if sel.sum() < 2000:
            continue
        e = err[sel]
        robust_std = 1.4826 * np.median(np.abs(e - np.median(e)))
        measured.append(robust_std)
        modelled.append(np.sqrt(np.mean(depth_sigma_m(noise, z[sel], theta[sel]) ** 2) + quant_var))
    measured, modelled = np.array(measured), np.array(modelled)
    assert len(measured) >= 3
    np.testing.assert_allclose(measured, modelled, rtol=SIGMA_REL_TOL)
    assert np.all(np.diff(measured) > 0)  # grows with distance
    # Fit sigma = a + b (z - 0.4)^2 to the bins: the model's coefficients come back.
    centres = (bins[:-1] + bins[1:])[: len(measured)] / 2
    A = np.column_stack([np.ones_like(centres), (centres - noise.depth_sigma_z0_m) ** 2])
    a, b = np.linalg.lstsq(A, measured, rcond=None)[0]
    assert b == pytest.approx(noise.depth_sigma_quad_m_per_m2, rel=0.25)
    assert abs(a - noise.depth_sigma_base_m) < 0.001


def test_grazing_and_edge_pixels_are_missing(scans):
    noise = SensorNoise.default()
    K = scans["clean"].intrinsics
    n_graze = n_edge = 0
    interior_missing = []
    for clean, noisy in zip(scans["clean"].frames, scans["noisy"].frames):
        z, zn = clean.depth_m(), noisy.depth_m()
        theta = np.nan_to_num(incidence_angle_rad(z, K), nan=0.0)
        grazing = theta > math.radians(noise.grazing_max_deg + 2)
        pad = np.pad(z, 1, mode="edge")
        jump = np.max([np.abs(pad[1 + dy:H + 1 + dy, 1 + dx:W + 1 + dx] - z)
                       for dy in (-1, 0, 1) for dx in (-1, 0, 1)], axis=0)
        edge = jump > 0.1
        assert np.isnan(zn[grazing]).all() and np.isnan(zn[edge]).all()
        n_graze, n_edge = n_graze + grazing.sum(), n_edge + edge.sum()
        interior = (theta < math.radians(60)) & (jump < 0.01) & np.isfinite(z)
        interior_missing.append(np.isnan(zn[interior]).mean())
    assert n_graze > 100 and n_edge > 500
    assert np.mean(interior_missing) < 0.02  # elsewhere only the random dropouts


def test_noise_on_synthetic_surfaces():
    """Closed-form cases: incidence of a tilted plane, and the band lost at a step, dropouts, range."""
    K = PinholeIntrinsics(200, 150, 120.0, 120.0, 99.5, 74.5)
    u, v = np.meshgrid(np.arange(K.width), np.arange(K.height))
    rays = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones(u.shape)], axis=-1)
    for tilt_deg in (30.0, 70.0):
        n = np.array([0.0, math.sin(math.radians(tilt_deg)), -math.cos(math.radians(tilt_deg))])
        z = 1.5 / (rays @ -n)  # plane n.X = -1.5
        true = np.arccos(np.abs(rays @ n) / np.linalg.norm(rays, axis=-1))
        z[(z < 0) | (z > 6.0)] = np.nan  # in range only (past the horizon float32 differences fail)
        got = incidence_angle_rad(z.astype(np.float32), K)
        assert np.nanmax(np.abs(got - true)[1:-1, 1:-1]) < 1e-3 and np.isfinite(got[1:-1, 1:-1]).mean() > 0.5
    step = np.full((K.height, K.width), 2.0, np.float32)
    step[:, 100:] = 1.0
    noise = SensorNoise(dropout_prob=0.0)
    out = apply_depth_noise(step, K, noise, np.random.default_rng(0))
    missing_cols = np.where(np.isnan(out[1:-1, 1:-1]).all(axis=0))[0] + 1
    assert missing_cols.tolist() == [99, 100]  # one pixel each side of the step
    far = np.full((K.height, K.width), 7.0, np.float32)
    assert np.isnan(apply_depth_noise(far, K, noise, np.random.default_rng(0))).all()
    flat = np.full((K.height, K.width), 1.0, np.float32)
    lost = np.isnan(apply_depth_noise(flat, K, SensorNoise(), np.random.default_rng(0))[1:-1, 1:-1]).mean()
    assert lost == pytest.approx(SensorNoise().dropout_prob, abs=0.002)
    ideal = apply_depth_noise(step, K, SensorNoise.none(), np.random.default_rng(0))
    np.testing.assert_array_equal(ideal, step)


def test_scan_poses_are_slam_like(scans):
    T_rep = np.array([f.T_world_cam for f in scans["noisy"].frames])
    T_true = scans["noisy_truth"]
    np.testing.assert_allclose(T_true, scans["clean_truth"], atol=1e-12)  # the walk does not depend on the noise
    dp = np.linalg.norm(T_rep[:, :3, 3] - T_true[:, :3, 3], axis=1)
    angle = np.degrees(np.arccos(np.clip((np.einsum("nij,nij->n", T_rep[:, :3, :3], T_true[:, :3, :3]) - 1) / 2,
                                         -1, 1)))
    assert np.all(dp > 1e-5) and dp.max() < 0.03 and dp[0] < 0.01
    assert np.all(angle > 1e-4) and angle.max() < 1.0


def test_pose_drift_is_a_random_walk_in_distance():
    noise = SensorNoise.default()
    n, trials, step_m = 201, 400, 0.5  # 100 m straight walks
    T = np.repeat(np.eye(4)[None], n, axis=0)
    T[:, 0, 3] = step_m * np.arange(n)
    rng = np.random.default_rng(3)
    errs = np.array([slam_poses(T, noise, rng)[:, :3, 3] - T[:, :3, 3] for _ in range(trials)])  # (trials, n, 3)
    walked = step_m * (n - 1)
    expected_end = math.sqrt(noise.pose_trans_sigma_m**2 + noise.drift_trans_m_per_sqrt_m**2 * walked)
    expected_start = noise.pose_trans_sigma_m
    assert errs[:, -1].std() == pytest.approx(expected_end, rel=0.1)
    assert errs[:, 0].std() == pytest.approx(expected_start, rel=0.1)
    # ~1 cm (norm) after 10 m
    at_10m = np.linalg.norm(errs[:, int(10 / step_m)], axis=1)
    assert 0.006 < np.sqrt(np.mean(at_10m**2)) < 0.015


def test_every_object_is_seen_in_several_frames(kitchen):
    walk = plan_walk(kitchen, 24, np.random.default_rng(SEED))
    lo, hi = kitchen.room_bounds[0], kitchen.room_bounds[1]
    P = walk.T_world_cam[:, :3, 3]
    assert np.all(P[:, :2] > lo + 0.3) and np.all(P[:, :2] < hi - 0.3)
    assert np.all((P[:, 2] > 1.45) & (P[:, 2] < 1.75))
    steps = np.linalg.norm(np.diff(P, axis=0), axis=1)
    assert steps.max() < 1.5 * steps.mean()  # evenly spaced along a smooth path
    with ScanRenderer(kitchen, 160, 120) as r:
        counts = np.zeros(len(kitchen.truth.objects) + 1, int)
        directions = {k: [] for k in range(1, len(counts))}
        for T in walk.T_world_cam:
            ids = r.render(T)[2]
            assert ids.min() >= 0 and ids.max() <= len(kitchen.truth.objects)  # whole objects only
            share = np.bincount(ids.ravel(), minlength=len(counts)) / ids.size
            for k in np.where(share > 0.005)[0]:
                counts[k] += 1
                if k:
                    directions[k].append(T[:3, 2])
    assert np.all(counts[1:] >= 4), counts
    for k, dirs in directions.items():  # seen along directions at least 25 deg apart
        d = np.array(dirs)[:, :2]
        yaw = np.degrees(np.arctan2(d[:, 1], d[:, 0]))
        assert yaw.max() - yaw.min() > 25, (kitchen.truth.objects[k - 1].id, yaw)


def test_hidden_groups_are_not_rendered():
    """The microwave's edge strip (group 4, magenta) shows in neither RGB, depth nor instances."""
    scene = build_object_scene("microwave", 0)
    edge = next(e for e in scene.truth.elements if e.label == "edge")
    p = scene.placement(edge.object_id)
    target = edge.grasp_point_world
    cam = target + 0.8 * p.front_normal_world + np.array([0.0, 0.0, 0.3])
    T = look_at_opencv(cam, target)
    with ScanRenderer(scene, 160, 120) as r:
        rgb, depth, _ = r.render(T)
        K = r.intrinsics
    magenta = (rgb[..., 0] > 200) & (rgb[..., 1] < 90) & (rgb[..., 2] > 150)
    assert magenta.sum() == 0
    u, v, rays = _pixel_rays(K, 1)
    dist, geom, _ = _raycast(scene.model, scene.make_data(), T, rays)
    hit = (geom >= 0) & np.isin(scene.model.geom_type[geom], FLAT_GEOMS)
    assert np.median(np.abs(depth.ravel()[hit] - dist[hit])) < 1e-3


def test_user_scene_is_orbited():
    scene = build_scene(str(EXAMPLE))
    walk = plan_walk(scene, 12, np.random.default_rng(0))
    centre = np.array([0.0, 0.0, 0.35])
    for T in walk.T_world_cam:
        p_cam = T[:3, :3].T @ (centre - T[:3, 3])
        assert p_cam[2] > 0.5 and abs(p_cam[0] / p_cam[2]) < 0.6  # the cabinet is ahead, inside the image


def test_deterministic_per_seed(kitchen, tmp_path):
    def scan(name, seed):
        scan_scene(kitchen, tmp_path / name, n_frames=3, rng=np.random.default_rng(seed), width=64, height=48,
                   progress=False)
        return tmp_path / name
    a, b, c = scan("a", 1), scan("b", 1), scan("c", 2)
    assert (a / "scan.json").read_text() == (b / "scan.json").read_text()
    for sub in ("color", "depth", "instances"):
        for f in (a / sub).iterdir():
            assert f.read_bytes() == (b / sub / f.name).read_bytes()
    assert (a / "scan.json").read_text() != (c / "scan.json").read_text()


def test_interrupted_scan_leaves_nothing(kitchen, tmp_path, monkeypatch):
    calls = {"n": 0}
    real = ScanRenderer.render

    def flaky(self, T):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(self, T)

    monkeypatch.setattr(ScanRenderer, "render", flaky)
    with pytest.raises(KeyboardInterrupt):
        scan_scene(kitchen, tmp_path / "scan", n_frames=5, rng=np.random.default_rng(0), width=64, height=48,
                   progress=False, truth_path=tmp_path / "truth.json")
    assert list(tmp_path.iterdir()) == []


def test_bad_inputs_raise_one_clear_error(kitchen, tmp_path):
    with pytest.raises(InputError, match="number of frames must be an integer in 1..20000, got 0"):
        plan_walk(kitchen, 0, np.random.default_rng(0))
    with pytest.raises(InputError, match="dropout_prob must be in"):
        SensorNoise(dropout_prob=1.5)
    with pytest.raises(InputError, match=r"grazing_max_deg must be a number >= 0, got -1"):
        SensorNoise(grazing_max_deg=-1)
    with pytest.raises(InputError, match="unknown noise preset 'loud'; allowed: default, none"):
        SensorNoise.preset("loud")
    with pytest.raises(InputError, match="must lie outside the scan folder"):
        scan_scene(kitchen, tmp_path / "s", n_frames=1, rng=np.random.default_rng(0),
                   truth_path=tmp_path / "s" / "truth.json")
    with pytest.raises(InputError, match="image width must be an integer in 16..4096 px, got 8"):
        ScanRenderer(kitchen, 8, 48)


def _cli(argv):
    parser = argparse.ArgumentParser(prog="artisg")
    verbs = parser.add_subparsers(dest="verb", required=True)
    scan_cmd.add_parser(verbs)
    args = parser.parse_args(argv)
    return args.run(args)


def test_cli_scan_json(tmp_path, capsys):
    assert (scan_cmd.DEFAULT_FRAMES, scan_cmd.MAX_FRAMES) == (scanner_mod.DEFAULT_FRAMES, scanner_mod.MAX_FRAMES)
    assert scan_cmd.NOISE_CHOICES == NOISE_PRESETS
    rc = _cli(["scan", "tabletop", "--seed", "1", "--frames", "2", "--noise", "none", "--out",
               str(tmp_path / "s"), "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert rc == 0 and doc == {"scan": str(tmp_path / "s"), "frames": 2, "scene": "tabletop", "seed": 1,
                               "noise": "none"}
    scan = load_scan(tmp_path / "s")
    assert len(scan) == 2 and (scan.intrinsics.width, scan.intrinsics.height) == (640, 480)
    with pytest.raises(SystemExit):  # argparse refuses it: "argument --frames: must be an integer in 1..20000"
        _cli(["scan", "tabletop", "--frames", "0", "--out", str(tmp_path / "t")])
