"""Anchor-marker registration: locating the marker in a posed stream, the gravity-aligned fit, and the demo
registered end to end (scan locates the anchor, the tracker maps the demo onto the scan frame)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from artisg.demo import load_demo
from artisg.errors import InputError
from artisg.registration import (AnchorMarker, AnchorMarkerError, AnchorNotFound, anchor_pose_from_meta,
                                 locate_anchor, register_demo, yaw_translation_fit)
from artisg.registration.anchor_marker import MAX_ANCHOR_SIDE_M, MIN_ANCHOR_SIDE_M
from artisg.transforms import make_transform
from robots.camera import PinholeIntrinsics

MARKER = AnchorMarker("DICT_4X4_50", 40, 0.16)
K = PinholeIntrinsics(640, 480, 440.0, 440.0, 319.5, 239.5)
PIXEL_NOISE = 0.3  # corner noise of a good detection [px]
SYNTH_POS_TOL_M = 0.002  # anchor from 20 noisy views at ~0.8 m
SYNTH_ROT_TOL_DEG = 0.3
FIT_TOL = 1e-9
RENDER_ANCHOR_POS_TOL_M = 0.008  # registered SLAM frame at the element vs truth (SLAM drift 2 mm/sqrt(m) included)
RENDER_ANCHOR_YAW_TOL_DEG = 0.5
# Registered tip path vs truth, default noise, 8 Hz: dominated by the SLAM drift of the walk from the anchor to
# the task (2 mm/sqrt(m) per axis plus yaw drift: ~1.2 cm here), which no marker at the start can remove.
RENDER_TIP_RMS_TOL_M = 0.025
RENDER_TIP_SHAPE_TOL_M = 0.005  # the same with its mean offset removed: the tracker's own error
SCAN_ANCHOR_POS_TOL_M = 0.02  # anchor located in a 30-frame 320x240 scan with SLAM noise  # registered tip path vs truth, default noise, 8 Hz demo


def _wall_anchor() -> np.ndarray:
    R = np.column_stack([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])  # marker on the wall x = 0
    return make_transform(R, [0.0, 1.0, 1.4])


def _views(T_world_anchor, n, rng):
    """Camera poses looking at the anchor from 0.6-1.0 m, 15-35 deg off its normal (OpenCV frame)."""
    c = T_world_anchor[:3, 3]
    out = []
    for _ in range(n):
        ang = np.radians(rng.uniform(15, 35)) * rng.choice([-1, 1])
        d = rng.uniform(0.6, 1.0)
        eye = c + d * (np.cos(ang) * T_world_anchor[:3, 2] + np.sin(ang) * T_world_anchor[:3, 0]) \
            + rng.normal(0, 0.05, 3)
        f = (c - eye) / np.linalg.norm(c - eye)
        x = np.cross(f, [0, 0, 1.0])
        x /= np.linalg.norm(x)
        y = np.cross(f, x)
        out.append(make_transform(np.column_stack([x, y, f]), eye))
    return np.array(out)


def _project(T_world_cam, T_world_anchor, rng, noise_px=PIXEL_NOISE):
    corners = MARKER.corners_anchor() @ T_world_anchor[:3, :3].T + T_world_anchor[:3, 3]
    T_cw = np.linalg.inv(T_world_cam)
    p = corners @ T_cw[:3, :3].T + T_cw[:3, 3]
    uv = np.column_stack([K.fx * p[:, 0] / p[:, 2] + K.cx, K.fy * p[:, 1] / p[:, 2] + K.cy])
    return uv + rng.normal(0, noise_px, uv.shape)


def test_anchor_is_located_from_noisy_views_and_a_bad_frame_is_outvoted():
    rng = np.random.default_rng(0)
    T_wa = _wall_anchor()
    cams = _views(T_wa, 20, rng)
    sightings = {k: _project(cams[k], T_wa, rng) for k in range(len(cams))}
    sightings[5] = sightings[5][[1, 2, 3, 0]]  # a wrong corner order: a pose rotated by 90 deg
    obs = locate_anchor(sightings, cams, K, MARKER)
    assert 5 not in obs.frames and len(obs.frames) == 19
    assert np.linalg.norm(obs.T_world_anchor[:3, 3] - T_wa[:3, 3]) < SYNTH_POS_TOL_M
    angle = np.degrees(Rotation.from_matrix(obs.T_world_anchor[:3, :3].T @ T_wa[:3, :3]).magnitude())
    assert angle < SYNTH_ROT_TOL_DEG
    assert obs.rms_px < 3 * PIXEL_NOISE


def test_too_few_sightings_are_refused():
    rng = np.random.default_rng(1)
    T_wa = _wall_anchor()
    cams = _views(T_wa, 2, rng)
    with pytest.raises(AnchorNotFound, match="at least 3"):
        locate_anchor({k: _project(cams[k], T_wa, rng) for k in range(2)}, cams, K, MARKER)


def test_yaw_translation_fit_recovers_a_gravity_aligned_transform_and_ignores_tilt():
    rng = np.random.default_rng(2)
    T_ws = make_transform(Rotation.from_euler("z", 0.7).as_matrix(), [1.0, -2.0, 0.1])
    T_sa = make_transform(Rotation.random(random_state=3).as_matrix(), rng.normal(0, 1, 3))
    T_wa = T_ws @ T_sa
    assert np.abs(yaw_translation_fit(T_wa, T_sa) - T_ws).max() < FIT_TOL
    tilt = make_transform(Rotation.from_rotvec([0.01, -0.01, 0.0]).as_matrix(), [0, 0, 0])
    fit = yaw_translation_fit(T_wa @ tilt, T_sa)
    assert np.allclose(fit[2, :3], [0, 0, 1]) and np.allclose(fit[:3, 2], [0, 0, 1])  # still z-up


def test_marker_and_stored_pose_are_validated():
    with pytest.raises(AnchorMarkerError, match="marker side"):
        AnchorMarker("DICT_4X4_50", 40, -1.0)
    with pytest.raises(AnchorMarkerError, match="DICT_NOPE"):
        AnchorMarker("DICT_NOPE", 40, 0.1)
    with pytest.raises(InputError, match="no anchor marker pose"):
        anchor_pose_from_meta({}, "g.npz")
    with pytest.raises(InputError, match="was not located"):
        anchor_pose_from_meta({"anchor": {"marker": {}, "error": "seen in 0 frame(s)"}}, "g.npz")
    bad = np.eye(4)
    bad[0, 0] = 2.0
    with pytest.raises(InputError, match="not a rigid transform"):
        anchor_pose_from_meta({"anchor": {"T_world_anchor": bad.reshape(-1).tolist()}}, "g.npz")


# ------------------------------------------------------------------------------ rendered, end to end

@pytest.fixture(scope="module")
def scene():
    from artisg.sim.scene import build_scene

    return build_scene("tabletop", 0)


@pytest.fixture(scope="module")
def anchor_demo(scene, tmp_path_factory):
    """A dynamic demo with anchor registration and the default sensor noise, 640x480 at 8 Hz."""
    from artisg.sim.demonstrator import demonstrate

    root = tmp_path_factory.mktemp("anchor_demo")
    out = demonstrate(scene, root / "demo", element_id="drawer_0/handle_0", view="dynamic", registration="anchor",
                      rng=np.random.default_rng(11), fps=8, open_duration_s=1.5, progress=False,
                      truth_path=root / "truth.json")
    return load_demo(out), json.loads((root / "truth.json").read_text())


def test_demo_registers_to_the_world_through_the_anchor(anchor_demo):
    demo, truth = anchor_demo
    T_world_anchor = np.reshape(truth["T_world_anchor"], (4, 4))
    reg = register_demo(demo, T_world_anchor)
    assert reg.frame == "world" and reg.method == "anchor" and len(reg.anchor_in_demo.frames) >= 3
    E = np.linalg.inv(np.reshape(truth["T_world_slam"], (4, 4))) @ reg.T_world_slam
    p = np.asarray(truth["element"]["grasp_point_world"])
    p_slam = np.linalg.inv(np.reshape(truth["T_world_slam"], (4, 4))) @ np.r_[p, 1.0]
    assert np.linalg.norm((reg.T_world_slam @ p_slam)[:3] - p) < RENDER_ANCHOR_POS_TOL_M
    assert np.degrees(Rotation.from_matrix(E[:3, :3]).magnitude()) < RENDER_ANCHOR_YAW_TOL_DEG
    unregistered = register_demo(demo)
    assert unregistered.frame == "demo-slam" and np.array_equal(unregistered.T_world_slam, np.eye(4))


def test_tracked_tip_lands_in_the_world_frame(anchor_demo):
    from artisg.tracking import track_demo

    demo, truth = anchor_demo
    res = track_demo(demo, T_world_anchor=np.reshape(truth["T_world_anchor"], (4, 4)))
    assert res.frame == "world"
    frames = [f for f in truth["frames"] if f["stored"] is not None and f["grasped"]]
    idx = [f["stored"] for f in frames]
    err = res.trajectory.positions[idx] - np.array([f["T_world_tip"]["p"] for f in frames])
    assert np.sqrt(np.mean(np.sum(err ** 2, axis=1))) < RENDER_TIP_RMS_TOL_M
    shape = err - err.mean(axis=0)
    assert np.sqrt(np.mean(np.sum(shape ** 2, axis=1))) < RENDER_TIP_SHAPE_TOL_M


def test_a_stream_without_the_marker_is_reported(anchor_demo):
    demo, truth = anchor_demo
    blank = type(demo)(demo.root, demo.scan, demo.fps, demo.stream_index, demo.grasped, demo.registration,
                       AnchorMarker("DICT_4X4_50", 41, 0.16), demo.sphere_layout, demo.T_sphere_tip)
    with pytest.raises(AnchorNotFound, match="id 41"):
        register_demo(blank, np.reshape(truth["T_world_anchor"], (4, 4)))


def test_scan_glances_at_the_anchor_and_the_graph_records_its_pose(scene, tmp_path):
    from artisg.graph.builder import scan_anchor_meta
    from artisg.scan import load_scan
    from artisg.sim.scanner import ANCHOR_GLANCE_FRAMES, scan_scene

    scan_scene(scene, tmp_path / "scan", n_frames=30, rng=np.random.default_rng(0), progress=False,
               width=320, height=240)
    scan = load_scan(tmp_path / "scan")
    assert scan.anchor.marker_id == MARKER.marker_id and scan.anchor.side_m == pytest.approx(MARKER.side_m)
    meta = scan_anchor_meta(scan)
    assert "T_world_anchor" in meta, meta.get("error")
    assert len(meta["frames"]) >= ANCHOR_GLANCE_FRAMES // 2
    T = anchor_pose_from_meta({"anchor": meta})
    assert np.linalg.norm(T[:3, 3] - scene.anchor_pose_world[:3, 3]) < SCAN_ANCHOR_POS_TOL_M


def _wall_depth(T_world_cam, T_world_anchor, occluder=None):
    """Planar depth [m] of the wall x = 0 seen from T_world_cam; `occluder` (u0, u1) columns read
    `occluder_depth` instead (a float: nearer geometry; NaN: no reading)."""
    T_cw = np.linalg.inv(T_world_cam)
    u, v = np.meshgrid(np.arange(K.width), np.arange(K.height))
    rays_cam = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u, float)], -1)
    R_wc, o = T_world_cam[:3, :3], T_world_cam[:3, 3]
    n, p0 = T_world_anchor[:3, 2], T_world_anchor[:3, 3]
    z = ((p0 - o) @ n) / (rays_cam @ (R_wc.T @ n))  # ray depth along the camera z to the wall plane
    if occluder is not None:
        (u0, u1), depth = occluder
        z[:, u0:u1] = depth
    return z


def test_a_sighting_with_an_occluded_edge_is_dropped():
    from artisg.registration.anchor_pose import edge_occluded

    rng = np.random.default_rng(7)
    T_wa = _wall_anchor()
    cam = _views(T_wa, 1, rng)[0]
    corners = _project(cam, T_wa, rng, noise_px=0.0)
    clear = _wall_depth(cam, T_wa)
    assert not edge_occluded(corners, clear, K.K)
    right = int(corners[:, 0].max()) + 1  # something stands just right of the marker's right edge
    near = float(np.nanmedian(clear)) - 0.2
    assert edge_occluded(corners, _wall_depth(cam, T_wa, ((right, right + 40), near)), K.K)
    assert edge_occluded(corners, _wall_depth(cam, T_wa, ((right, right + 40), np.nan)), K.K)  # seen edge-on
    far_off = right + 40  # an object beyond the quiet zone does not count
    assert not edge_occluded(corners, _wall_depth(cam, T_wa, ((far_off, far_off + 40), near)), K.K)
    assert not edge_occluded(corners, np.full((K.height, K.width), np.nan), K.K)  # no depth: cannot judge


# ---------------------------------------------------------------- anchor marker description: only AnchorMarkerError

def test_anchor_side_of_a_huge_integer_is_an_anchor_error():
    with pytest.raises(AnchorMarkerError, match="marker side must be a number in .*, got an integer of 1329 bits"):
        AnchorMarker("DICT_4X4_50", 40, 10**400)  # math.isfinite(10**400) raised OverflowError


def test_anchor_side_must_be_a_physical_size():
    for side in (1e6, 1e-9, 2.5, 0.0, -0.16, float("nan"), float("inf"), True, "0.16", None, [0.16], np.float64("nan")):
        with pytest.raises(AnchorMarkerError, match=rf"marker side must be a number in \[{MIN_ANCHOR_SIDE_M}, "
                                                    rf"{MAX_ANCHOR_SIDE_M}\] \[m\]"):
            AnchorMarker("DICT_4X4_50", 40, side)
    m = AnchorMarker("DICT_4X4_50", np.int64(40), np.float32(0.125))
    assert type(m.marker_id) is int and type(m.side_m) is float and m.side_m == 0.125
    assert AnchorMarker("DICT_4X4_50", 40, 1).side_m == 1.0


def test_anchor_dictionary_that_is_not_a_string_is_an_anchor_error():
    for name in (5, None, ["DICT_4X4_50"], b"DICT_4X4_50"):  # aruco_dictionary raised AttributeError
        with pytest.raises(AnchorMarkerError, match="anchor: dictionary: unknown ArUco dictionary.*DICT_4X4_50"):
            AnchorMarker(name, 40, 0.16)


def test_anchor_id_must_be_an_integer_in_the_dictionary_and_is_described_briefly():
    for mid in (True, np.bool_(True), 40.0, "40", -1, 50, None):
        with pytest.raises(AnchorMarkerError, match=r"anchor: marker id .* is not an integer in \[0, 50\) of DICT_4X4_50"):
            AnchorMarker("DICT_4X4_50", mid, 0.16)
    with pytest.raises(AnchorMarkerError, match="marker id an integer of 16610 bits"):
        AnchorMarker("DICT_4X4_50", 10**5000, 0.16)  # its repr (over 4300 digits) raised ValueError


def test_anchor_description_keys_are_checked():
    assert AnchorMarker.from_dict(MARKER.as_dict()) == MARKER  # as_dict's frame and corner_order are allowed
    assert AnchorMarker.from_dict({"dictionary": "DICT_4X4_50", "id": 40, "side_m": 0.16}) == MARKER
    doc = {**MARKER.as_dict(), "size_mm": 160}
    with pytest.raises(AnchorMarkerError, match="anchor: unknown key 'size_mm'; allowed: dictionary, id, side_m, frame, "
                                                "corner_order"):
        AnchorMarker.from_dict(doc)
    with pytest.raises(AnchorMarkerError, match="anchor: missing key 'dictionary'"):
        AnchorMarker.from_dict({"id": 40, "side_m": 0.16})  # was None into aruco_dictionary: AttributeError
    with pytest.raises(AnchorMarkerError, match="anchor: corner_order must be"):
        AnchorMarker.from_dict({**MARKER.as_dict(), "corner_order": ["bottom_left", "top_left", "top_right",
                                                                     "bottom_right"]})
    with pytest.raises(AnchorMarkerError, match="anchor: frame must be a note"):
        AnchorMarker.from_dict({**MARKER.as_dict(), "frame": 5})
    with pytest.raises(AnchorMarkerError, match="anchor must be an object"):
        AnchorMarker.from_dict([MARKER.as_dict()])
