"""Simulated demonstrations: the planned motion, the folder and its reader, sphere tracking consistency, anchor
registration, visibility, faults, determinism and atomicity."""

import argparse
import json
import shutil

import cv2
import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from artisg.cli import demo_cmd
from artisg.demo import DemoError, load_demo
from artisg.demo import folder as demo_folder
from artisg.errors import InputError
from artisg.sim import demonstrator as dm
from artisg.sim.demonstrator import DemoFaults, articulated_elements, demonstrate, plan_demo, resolve_element
from artisg.sim.records import closed_data
from artisg.sim.scene import build_scene
from artisg.sim.sensor_noise import SensorNoise
from artisg.transforms import invert_transform, make_transform
from robots.tracking_sphere import SphereMarkerDetector, aruco_dictionary
from robots.umi import T_SPHERE_TIP

SEED = 4
FAULTY_SEED = 6  # its glance away falls outside the hidden-sphere second
FAULTY_FPS = 12
CLEAN_FPS = 8
TABLETOP_DOOR = "cabinet_0/handle_0"  # tabletop seed 0: a revolute door with a bar handle
TABLETOP_DRAWER = "drawer_0/handle_0"
TABLETOP_EDGE = "microwave_0/edge_0"  # a handle-less door pulled at its edge; a short walk from the anchor
TIP_TOL_M = 0.004  # sphere PnP + T_SPHERE_TIP vs true tip, median, ideal sensor at 640x480
TIP_MAX_TOL_M = 0.012  # worst detected frame (a few markers at a grazing angle)
ANCHOR_POS_TOL_M = 0.01  # SLAM frame registered from the anchor marker (subpixel corners) vs true
ANCHOR_ROT_TOL_DEG = 0.5
GRASP_SLACK_M = 0.01  # tip to the element's grasp point, beyond back-off and tremor
STATIC_PATH_MAX_M = 0.05  # camera path length while grasping, static view
DYNAMIC_PATH_MIN_M = 0.3
HAND_VIEW_SLACK_DEG = 1.0  # head roll and the sphere's offset from the tip, beyond dm.HAND_IN_VIEW_DEG
GLANCE_MAX_S = 1.2  # the one glance away (dm.GLANCE_S at most 1 s) and its ramps
NEAR_HAND_M = 1.0  # median eye-to-tip distance while holding a low drop-down door (arm's length)
BEND_MIN_M = 0.15  # the eye goes at least this much lower as a dishwasher door comes down


def _T(pose: dict) -> np.ndarray:
    return make_transform(Rotation.from_quat(pose["q_xyzw"]).as_matrix(), pose["p"])


@pytest.fixture(scope="module")
def tabletop():
    return build_scene("tabletop", 0)


@pytest.fixture(scope="module")
def kitchen():
    return build_scene("kitchen", 0)


@pytest.fixture(scope="module")
def clean(tabletop, tmp_path_factory):
    """A static demo with anchor registration and an ideal sensor, 640x480 (sphere detectable) at 8 Hz."""
    root = tmp_path_factory.mktemp("clean")
    out = demonstrate(tabletop, root / "demo", element_id=TABLETOP_EDGE, view="static", registration="anchor",
                      rng=np.random.default_rng(SEED), noise=SensorNoise.none(), fps=CLEAN_FPS, open_duration_s=1.0,
                      progress=False, truth_path=root / "demo.truth.json")
    return load_demo(out), json.loads((root / "demo.truth.json").read_text())


@pytest.fixture(scope="module")
def faulty(tabletop, tmp_path_factory):
    """A dynamic demo with every fault and default noise, 320x240 at 12 Hz."""
    root = tmp_path_factory.mktemp("faulty")
    out = demonstrate(tabletop, root / "demo", element_id=TABLETOP_DOOR, view="dynamic", registration="shared",
                      rng=np.random.default_rng(FAULTY_SEED), faults=DemoFaults.evaluation(), fps=FAULTY_FPS,
                      open_duration_s=3.0,
                      width=320, height=240, progress=False, truth_path=root / "demo.truth.json")
    return load_demo(out), json.loads((root / "demo.truth.json").read_text())


# ------------------------------------------------------------------------------------------ the planned motion

def test_every_articulated_element_gets_a_plan(kitchen):
    for e in articulated_elements(kitchen):
        plan = plan_demo(kitchen, e.id, view="static", registration="shared", rng=np.random.default_rng(0))
        assert plan.grasped.any() and plan.phase[0] == "start" and plan.phase[-1] == "hold_end"


def test_joint_opens_through_the_seeded_fraction_with_minimum_jerk(tabletop):
    plan = plan_demo(tabletop, TABLETOP_DOOR, rng=np.random.default_rng(SEED))
    q0, q1 = plan.grasp.joint.range
    assert dm.OPEN_FRACTION[0] <= plan.open_fraction <= dm.OPEN_FRACTION[1]
    assert plan.q[-1] == pytest.approx(q0 + plan.open_fraction * (q1 - q0))
    assert np.all(np.diff(plan.q) >= -1e-12) and plan.q[0] == q0
    opening = np.array(plan.phase) == "open"
    t_open = opening.sum() / plan.fps
    assert dm.OPEN_DURATION_S[0] - 0.1 <= t_open <= dm.OPEN_DURATION_S[1] + 0.1
    v = np.diff(plan.q) * plan.fps
    peak = np.abs(v).max()
    assert abs(v[np.flatnonzero(opening)[0]]) < 0.05 * peak and abs(v[np.flatnonzero(opening)[-1]]) < 0.05 * peak
    assert peak == pytest.approx(1.875 * (plan.q[-1] - q0) / t_open, rel=0.05)  # min-jerk peak speed
    other = plan_demo(tabletop, TABLETOP_DOOR, rng=np.random.default_rng(SEED + 1))
    assert other.open_fraction != plan.open_fraction


@pytest.mark.parametrize("element_id", [TABLETOP_DOOR, TABLETOP_DRAWER, TABLETOP_EDGE])
def test_tip_follows_the_element(tabletop, element_id):
    plan = plan_demo(tabletop, element_id, view="dynamic", rng=np.random.default_rng(SEED))
    model = tabletop.model
    data = closed_data(model, tabletop.records)
    adr = model.jnt_qposadr[model.joint(plan.grasp.joint.name).id]
    geom = model.geom(plan.grasp.element.geom_names[0]).id
    bound = plan.grasp.back_off_m + GRASP_SLACK_M + plan.tremor_max_m
    for k in np.flatnonzero(plan.grasped):
        data.qpos[adr] = plan.q[k]
        mujoco.mj_kinematics(model, data)
        assert np.linalg.norm(plan.T_world_tip[k, :3, 3] - data.geom_xpos[geom]) < bound
    # tremor: 1-2 mm at 8-12 Hz, ~0.5 deg
    assert 0.001 <= plan.tremor_max_m <= 0.004 and 0.2 <= plan.tremor_max_deg <= 1.2
    # approach: the contact pose p_1 is reached from 15-25 cm behind it
    k1 = int(np.argmax(plan.grasped))
    k_app = plan.phase.index("approach")
    gap = np.linalg.norm(plan.T_world_tip[k_app, :3, 3] - plan.T_world_tip[k1, :3, 3])
    assert 0.14 <= gap <= 0.27


def test_grasp_orientation_closes_the_fingers_across_the_bar(tabletop):
    for element_id in (TABLETOP_DOOR, TABLETOP_DRAWER):
        plan = plan_demo(tabletop, element_id, rng=np.random.default_rng(0))
        model, data = tabletop.model, closed_data(tabletop.model, tabletop.records)
        g = model.geom(plan.grasp.element.geom_names[0]).id
        bar = data.geom_xmat[g].reshape(3, 3)[:, 2]
        T_world_grasp = dm._Kinematics(tabletop, plan.grasp).T_world_grasp(plan.grasp.joint.range[0])
        x, z = T_world_grasp[:3, 0], T_world_grasp[:3, 2]
        front = tabletop.placement(plan.grasp.element.object_id).front_normal_world
        assert abs(x @ bar) < 1e-9 and z @ front == pytest.approx(-1.0)


def test_dynamic_view_moves_and_turns_much_more_than_static(tabletop):
    def motion(view, seed):
        plan = plan_demo(tabletop, TABLETOP_DOOR, view=view, registration="shared", rng=np.random.default_rng(seed))
        T = plan.T_world_cam[plan.grasped]
        path = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1).sum()
        yaw = np.unwrap(np.arctan2(T[:, 1, 2], T[:, 0, 2]))
        return path, np.degrees(yaw.max() - yaw.min())

    for seed in range(3):
        static, dynamic = motion("static", seed), motion("dynamic", seed)
        assert static[0] < STATIC_PATH_MAX_M and static[1] < 2.0
        assert dynamic[0] > DYNAMIC_PATH_MIN_M and dynamic[1] > 20.0


def test_dynamic_view_keeps_the_sphere_mostly_but_not_always_in_view(tabletop):
    fractions = []
    for seed in range(4):
        plan = plan_demo(tabletop, TABLETOP_DRAWER, view="dynamic", rng=np.random.default_rng(seed))
        fractions.append(dm._sphere_in_view(plan, 640, 480)[plan.grasped].mean())
    assert min(fractions) > 0.6 and min(fractions) < 1.0


def test_person_keeps_the_hand_in_view_except_one_glance_bends_and_stays_within_reach(kitchen):
    for seed in range(3):
        plan = plan_demo(kitchen, "dishwasher_0/handle_0", view="dynamic", rng=np.random.default_rng(seed))
        keep = np.isin(plan.phase, dm.HAND_IN_VIEW_PHASES)
        eye, f = plan.T_world_cam[:, :3, 3], plan.T_world_cam[:, :3, 2]
        h = plan.T_world_tip[:, :3, 3] - eye
        off = np.degrees(np.arccos(np.clip(np.einsum("ni,ni->n", f, h) / np.linalg.norm(h, axis=1), -1, 1)))
        away = np.flatnonzero(keep & (off > dm.HAND_IN_VIEW_DEG + HAND_VIEW_SLACK_DEG))
        if len(away):
            assert np.all(np.diff(away) == 1), "the hand leaves the view more than once"
            assert len(away) / plan.fps <= GLANCE_MAX_S
        g = plan.grasped
        assert np.median(np.linalg.norm(h[g], axis=1)) <= NEAR_HAND_M
        first = int(np.flatnonzero(g)[0])
        assert eye[first, 2] - eye[g][:, 2].min() >= BEND_MIN_M


FAR_HAND_M = 1.15  # eye to tip at most, holding that oven door (it ends 0.35 m above the floor)


def test_person_stands_within_reach_of_a_drop_down_door_no_spot_sees_well():
    """Kitchen seed 1's oven door (Table III's dynamic case 32, its very seed): the sphere faces no free spot
    well (the door sweeps the floor in front), which once left the stand point to chance, 1.5 m from the
    handle the person holds; the tracker saw single markers at 1.3-1.6 m and was off by 10 cm."""
    plan = plan_demo(build_scene("kitchen", 1), "stove_0/handle_0", view="dynamic",
                     rng=np.random.default_rng([7000, 32, 1]).spawn(5)[0])
    g = plan.grasped
    eye_to_tip = np.linalg.norm(plan.T_world_cam[g, :3, 3] - plan.T_world_tip[g, :3, 3], axis=1)
    assert np.median(eye_to_tip) <= NEAR_HAND_M and eye_to_tip.max() <= FAR_HAND_M


def test_elements_are_named_by_id_or_object(kitchen):
    assert resolve_element(kitchen, object_label="microwave").id == "microwave_0/edge_0"
    assert resolve_element(kitchen, object_label="dishwasher_0").id == "dishwasher_0/handle_0"
    with pytest.raises(InputError, match=r"no articulated element 'nope'.*valid: cabinet_0/knob_0, "):
        resolve_element(kitchen, element_id="nope")
    with pytest.raises(InputError, match="several articulated elements: stove_0/knob_0, .*choose one with --element"):
        resolve_element(kitchen, object_label="stove")
    with pytest.raises(InputError, match=r"no object 'sofa'.*microwave_0 \(microwave\)"):
        resolve_element(kitchen, object_label="sofa")
    with pytest.raises(InputError, match="no articulated element 'microwave_0/button_0'"):
        resolve_element(kitchen, element_id="microwave_0/button_0")


def test_bad_inputs_raise_one_clear_error(tabletop, tmp_path):
    with pytest.raises(InputError, match="view must be one of static, dynamic, got 'moving'"):
        plan_demo(tabletop, TABLETOP_DOOR, view="moving", rng=np.random.default_rng(0))
    with pytest.raises(InputError, match="registration must be one of anchor, shared"):
        plan_demo(tabletop, TABLETOP_DOOR, registration="gps", rng=np.random.default_rng(0))
    with pytest.raises(InputError, match=r"opening duration must be in 0.3..30.0 s, got 0.1"):
        plan_demo(tabletop, TABLETOP_DOOR, open_duration_s=0.1, rng=np.random.default_rng(0))
    with pytest.raises(InputError, match="unknown fault"):
        DemoFaults.from_names(["explode"])
    with pytest.raises(InputError, match="drop_fraction must be below 0.5"):
        DemoFaults(drop_fraction=0.7)
    with pytest.raises(InputError, match="must lie outside the demonstration folder"):
        demonstrate(tabletop, tmp_path / "d", element_id=TABLETOP_DOOR, rng=np.random.default_rng(0),
                    truth_path=tmp_path / "d" / "truth.json")


# ------------------------------------------------------------------------------------------ the folder

def test_folder_loads_and_holds_sensor_data_only(clean, tmp_path):
    demo, truth = clean
    assert len(demo) == len(truth["frames"]) and demo.registration == "anchor" and demo.fps == CLEAN_FPS
    assert np.array_equal(demo.stream_index, np.arange(len(demo)))
    assert np.array_equal(demo.grasped, [f["grasped"] for f in truth["frames"]])
    assert demo.first_contact == [f["phase"] for f in truth["frames"]].index("hold")
    assert np.allclose(demo.T_sphere_tip, T_SPHERE_TIP)
    assert demo.anchor.dictionary == "DICT_4X4_50" and demo.anchor.marker_id == 40
    assert demo.anchor.marker_id not in demo.sphere_layout
    assert demo.frames[0].color().shape == (480, 640, 3) and np.nanmedian(demo.frames[0].depth_m()) > 0.3
    # the reader needs nothing outside the folder, and the folder names no element, joint or true pose
    copy = shutil.copytree(demo.root, tmp_path / "moved")
    assert len(load_demo(copy)) == len(demo)
    text = " ".join(p.read_text() for p in copy.glob("*.json"))
    for secret in (truth["element"]["id"], truth["joint"]["name"], "T_world_tip", "grasp_point", "truth"):
        assert secret not in text


def test_reader_rejects_broken_folders(clean, tmp_path):
    demo, _ = clean
    root = shutil.copytree(demo.root, tmp_path / "broken")
    meta_path = root / demo_folder.DEMO_JSON
    meta = json.loads(meta_path.read_text())

    def broken(change, match):
        doc = json.loads(json.dumps(meta))
        change(doc)
        meta_path.write_text(json.dumps(doc))
        with pytest.raises(DemoError, match=match):
            load_demo(root)

    broken(lambda d: d.update(version=7), "version 7 is not supported")
    broken(lambda d: d["frames"].pop(), "one entry per scan.json frame")
    broken(lambda d: d["frames"][3].update(index=99), "stream indices must increase|is not index / fps")
    broken(lambda d: d.update(registration="gps"), "registration must be one of anchor, shared")
    broken(lambda d: d["anchor"].update(id=3), "anchor marker id 3 is also on the tracking sphere")
    broken(lambda d: d.update(anchor=None), "registration 'anchor' needs an anchor marker")
    broken(lambda d: [f.update(grasped=False) for f in d["frames"]], "no frame is grasped")
    meta_path.write_text(json.dumps(meta))
    (root / demo_folder.LAYOUT_JSON).unlink()
    with pytest.raises(DemoError, match="sphere_layout.json: file not found"):
        load_demo(root)
    with pytest.raises(DemoError, match="missing: not a demonstration folder"):
        load_demo(tmp_path)


# ------------------------------------------------------------------------------------------ tracking consistency

def test_sphere_pnp_and_slam_poses_recover_the_true_tip(clean):
    demo, truth = clean
    detector = SphereMarkerDetector(demo.sphere_layout)
    K = demo.intrinsics.K
    T_world_slam = np.reshape(truth["T_world_slam"], (4, 4))
    errors = []
    for frame, k in zip(demo.frames, demo.stream_index):
        if not truth["frames"][k]["grasped"]:
            continue
        corr = detector.detect(frame.color())
        if len(corr) < 2:
            continue
        _, rvec, tvec = cv2.solvePnP(corr.object_points_sphere, corr.image_points, K, None, flags=cv2.SOLVEPNP_SQPNP)
        rvec, tvec = cv2.solvePnPRefineLM(corr.object_points_sphere, corr.image_points, K, None, rvec, tvec)
        T_cam_sphere = make_transform(cv2.Rodrigues(rvec)[0], tvec.ravel())
        T_world_tip = T_world_slam @ frame.T_world_cam @ T_cam_sphere @ demo.T_sphere_tip
        errors.append(np.linalg.norm(T_world_tip[:3, 3] - _T(truth["frames"][k]["T_world_tip"])[:3, 3]))
    n_grasped = int(demo.grasped.sum())
    assert len(errors) >= 0.6 * n_grasped, f"sphere detected in {len(errors)} of {n_grasped} grasped frames"
    assert np.median(errors) < TIP_TOL_M and np.max(errors) < TIP_MAX_TOL_M


def test_anchor_marker_registers_the_demo_slam_frame(clean, tabletop):
    demo, truth = clean
    m = demo.anchor
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    detector = cv2.aruco.ArucoDetector(aruco_dictionary(m.dictionary), params)
    T_world_anchor = np.array(tabletop.anchor_pose_world)
    assert np.allclose(np.reshape(truth["T_world_anchor"], (4, 4)), T_world_anchor)
    estimates = []
    for frame, k in zip(demo.frames, demo.stream_index):
        if truth["frames"][k]["phase"] != "anchor":
            continue
        corners, ids, _ = detector.detectMarkers(cv2.cvtColor(frame.color(), cv2.COLOR_RGB2GRAY))
        hit = [c for c, i in zip(corners, [] if ids is None else ids.ravel()) if i == m.marker_id]
        if not hit:
            continue
        _, rvec, tvec = cv2.solvePnP(m.corners_anchor(), hit[0].reshape(4, 2), demo.intrinsics.K, None,
                                     flags=cv2.SOLVEPNP_IPPE_SQUARE)
        T_slam_anchor = frame.T_world_cam @ make_transform(cv2.Rodrigues(rvec)[0], tvec.ravel())
        estimates.append(T_world_anchor @ invert_transform(T_slam_anchor))
    n_anchor = sum(f["phase"] == "anchor" for f in truth["frames"])
    assert len(estimates) >= 0.8 * n_anchor
    T_true = np.reshape(truth["T_world_slam"], (4, 4))
    assert np.linalg.norm(T_true[:3, 3]) > 0.5  # the demo's SLAM has its own origin
    est_p = np.median([T[:3, 3] for T in estimates], axis=0)
    angles = [Rotation.from_matrix(T[:3, :3] @ T_true[:3, :3].T).magnitude() for T in estimates]
    assert np.linalg.norm(est_p - T_true[:3, 3]) < ANCHOR_POS_TOL_M
    assert np.degrees(np.median(angles)) < ANCHOR_ROT_TOL_DEG


# ------------------------------------------------------------------------------------------ faults and visibility

def test_faults_do_what_they_say(faulty):
    demo, truth = faulty
    frames, faults = truth["frames"], truth["faults"]
    n = len(frames)
    # 10 % of the stream is missing from the folder; the timestamps show the gaps
    dropped = faults["dropped_frames"]
    assert len(dropped) == round(0.1 * n) and len(demo) == n - len(dropped) and 0 not in dropped
    assert set(demo.stream_index) == set(range(n)) - set(dropped)
    gaps = np.diff(demo.stream_index)
    assert np.allclose(np.diff(demo.t), gaps / FAULTY_FPS) and gaps.max() >= 2
    # the sphere is hidden for 1 s in the middle of the grasp, drawn elsewhere
    hidden = faults["hidden_frames"]
    assert abs(len(hidden) - FAULTY_FPS) <= 1
    grasped = [k for k, f in enumerate(frames) if f["grasped"]]
    assert abs(np.mean(hidden) - np.mean(grasped)) <= 1.0
    assert all(frames[k]["sphere_px"] == 0 for k in hidden if not frames[k]["dropped"])
    assert any(frames[k]["sphere_px"] > 100 for k in grasped if k not in hidden and not frames[k]["dropped"])
    # one 2 cm SLAM jump, then a constant offset
    jump = faults["pose_jump"]
    residual = np.array([demo.frames[i].T_world_cam[:3, 3] - frames[k]["T_world_cam"]["p"]
                         for i, k in enumerate(demo.stream_index)])
    steps = np.linalg.norm(np.diff(residual, axis=0), axis=1)
    i_jump = int(np.argmax(steps)) + 1
    assert demo.stream_index[i_jump] >= jump["frame"] > demo.stream_index[i_jump - 1]
    assert steps.max() == pytest.approx(0.02, abs=0.006) and np.sort(steps)[-2] < 0.012
    assert frames[jump["frame"]]["grasped"]


def test_dynamic_sphere_visible_in_most_frames_occluded_or_out_of_view_in_some(faulty):
    _, truth = faulty
    hidden = set(truth["faults"]["hidden_frames"])
    seen = [f["sphere_visible"] for k, f in enumerate(truth["frames"])
            if f["grasped"] and not f["dropped"] and k not in hidden]
    assert 0.6 < np.mean(seen) < 1.0
    lost = [f for k, f in enumerate(truth["frames"])
            if f["grasped"] and f["sphere_visible"] is False and k not in hidden]
    assert all(f["sphere_seen_fraction"] < 0.5 for f in lost)


# ------------------------------------------------------------------------------------------ determinism, atomicity

def _tiny(scene, out, seed, **kw):
    return demonstrate(scene, out, element_id=TABLETOP_DRAWER, view="dynamic", registration="shared",
                       rng=np.random.default_rng(seed), fps=5, open_duration_s=0.5, width=96, height=72,
                       progress=False, **kw)


def test_same_seed_same_demo_and_a_demo_replaces_only_a_demo(tabletop, tmp_path):
    a, b = _tiny(tabletop, tmp_path / "a", 1), _tiny(tabletop, tmp_path / "b", 1)
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    assert all((a / f).read_bytes() == (b / f).read_bytes() for f in files)
    _tiny(tabletop, b, 2)  # replaces the demo at b
    assert len(load_demo(b)) > 0 and (a / "scan.json").read_bytes() != (b / "scan.json").read_bytes()
    (tmp_path / "other").mkdir()
    with pytest.raises(DemoError, match="not a demonstration folder; refusing to overwrite"):
        _tiny(tabletop, tmp_path / "other", 0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "b", "other"]


def test_interrupted_demo_leaves_nothing(tabletop, tmp_path, monkeypatch):
    calls = {"n": 0}
    real = dm.apply_color_noise

    def flaky(*args):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(*args)

    monkeypatch.setattr(dm, "apply_color_noise", flaky)
    with pytest.raises(KeyboardInterrupt):
        _tiny(tabletop, tmp_path / "demo", 0, truth_path=tmp_path / "demo.truth.json")
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------------------------------ CLI

def _cli(argv):
    parser = argparse.ArgumentParser(prog="artisg")
    verbs = parser.add_subparsers(dest="verb", required=True)
    demo_cmd.add_parser(verbs)
    return parser.parse_args(argv)


def test_cli_mirrors_the_library_constants():
    assert demo_cmd.VIEWS == dm.VIEWS and demo_cmd.REGISTRATIONS == demo_folder.REGISTRATIONS
    assert demo_cmd.FAULT_CHOICES == dm.FAULT_NAMES + ("all",)
    assert demo_cmd.OPEN_DURATION_LIMITS_S == dm.OPEN_DURATION_LIMITS_S


def test_cli_wires_the_arguments(tmp_path, monkeypatch, capsys):
    seen = {}

    def fake(scene, out, **kw):
        seen.update(kw, scene=scene.name, out=out)
        return out

    monkeypatch.setattr(dm, "demonstrate", fake)
    args = _cli(["demo", "kitchen", "--object", "microwave", "--view", "static", "--fault", "drop-frames",
                 "--seed", "2", "--out", str(tmp_path / "d"), "--json"])
    assert args.run(args) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["element"] == seen["element_id"] == "microwave_0/edge_0" and seen["view"] == "static"
    assert seen["faults"] == DemoFaults(drop_fraction=0.1) and seen["registration"] == "anchor"
    args = _cli(["demo", "kitchen", "--object", "stove", "--out", str(tmp_path / "d")])
    with pytest.raises(InputError, match="several articulated elements"):
        args.run(args)
    with pytest.raises(SystemExit):  # argparse refuses it: "argument --duration: must be a number in [0.3, 30] s"
        _cli(["demo", "kitchen", "--element", "x", "--duration", "99", "--out", str(tmp_path / "d")])


def test_person_steps_back_where_furniture_hides_the_anchor():
    # Kitchen seed 5: furniture stands in front of the wall marker, and from no spot 0.6-0.9 m in front of
    # it is the marker in sight (the Table III drawer case 18 first looked at a cabinet side instead).
    from artisg.eval.tracking_suite import DEMO_SEED_BASE
    from artisg.sim.anchor import anchor_plate_half_side_m, scene_anchor
    from artisg.sim.scanner import marker_in_sight

    scene = build_scene("kitchen", seed=5)
    anchor = scene_anchor(scene)
    data0 = closed_data(scene.model, scene.records)
    half = anchor_plate_half_side_m(anchor)
    for condition in (1, 2):
        rng_plan, *_ = np.random.default_rng([DEMO_SEED_BASE, 18, condition]).spawn(5)
        plan = plan_demo(scene, "drawer_0/handle_0", view="dynamic", rng=rng_plan)
        eye = plan.T_world_cam[0, :3, 3]
        assert marker_in_sight(scene.model, data0, anchor.T_world_anchor, half, eye)
        assert np.linalg.norm(eye[:2] - anchor.T_world_anchor[:2, 3]) > 0.9  # it stepped back
