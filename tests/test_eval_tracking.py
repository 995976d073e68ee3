"""The Table III tracking benchmark: case selection, metrics, scoring one rendered demonstration, CLI errors."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cli_run import exit_code  # tests/ is on sys.path under pytest
from artisg.errors import InputError
from artisg.eval.tracking_suite import (
    DEMO_SEED_BASE,
    DRIFT_WINDOW_S,
    JOINT_TYPES,
    MAX_SCENE_SEEDS,
    _summarise,
    FAULT_SET,
    axis_errors,
    render_case,
    score_case,
    slam_drift_floor,
    slam_floor,
    tracking_cases,
)

ANGLE_TOL_DEG = 1e-9
DIST_TOL_M = 1e-12
# One 8 Hz dynamic demo with default noise: world-frame errors carry the walk's SLAM drift (~1 cm).
SCORE_T_ERR_MAX_CM = 3.0
SCORE_SHAPE_MAX_CM = 0.6
SCORE_THETA_MAX_DEG = 3.0


def test_axis_errors_are_sign_free_and_measure_at_the_path():
    theta, d = axis_errors([0, 0, -1], [0.1, 0, 5.0], [0, 0, 1], [0, 0, 0], [0.3, 0.2, 1.0])
    assert abs(theta) < ANGLE_TOL_DEG and abs(d - 0.1) < DIST_TOL_M
    theta, _ = axis_errors([1, 0, 0], [0, 0, 0], [0, 0, 1], [0, 0, 0], [0, 0, 0])
    assert abs(theta - 90.0) < ANGLE_TOL_DEG
    # a tilted estimate: the distance is taken where the path is (height 1 m), not at the closest approach
    tilt = np.radians(2.0)
    _, d = axis_errors([np.sin(tilt), 0, np.cos(tilt)], [0, 0, 0], [0, 0, 1], [0, 0, 0], [0.4, 0, 1.0])
    assert abs(d - np.sin(tilt)) < DIST_TOL_M  # 1 m up a line tilted by 2 deg


def test_slam_drift_floor_keeps_the_drift_and_averages_the_jitter_out():
    rng = np.random.default_rng(0)
    t = np.arange(300) / 30.0
    jitter = rng.normal(0.0, 0.004, (300, 3))  # 4 mm per axis, white
    drift = np.outer(t / t[-1], [0.006, 0.0, 0.0])  # 6 mm over the demo, slow
    n_window = DRIFT_WINDOW_S * 30.0 + 1
    assert slam_drift_floor(jitter, t) < 2.0 * 0.004 * np.sqrt(3.0 / n_window)  # averaged out
    drift_rms = float(np.sqrt(np.mean(np.sum(drift ** 2, axis=1))))
    assert abs(slam_drift_floor(drift + jitter, t) - drift_rms) < 0.1 * drift_rms  # the drift stays
    assert np.isnan(slam_drift_floor(np.zeros((0, 3)), np.zeros(0)))


def test_slam_floor_is_the_tip_displacement_of_the_camera_pose_error():
    from types import SimpleNamespace

    from scipy.spatial.transform import Rotation

    T_world_cam = np.eye(4)
    T_world_cam[:3, 3] = [1.0, 0.0, 1.5]
    yaw = np.radians(0.5)
    reported = np.eye(4)  # the camera reported 2 cm off in x and turned 0.5 deg about its own position
    reported[:3, :3] = Rotation.from_rotvec([0, 0, yaw]).as_matrix()
    reported[:3, 3] = T_world_cam[:3, 3] + [0.02, 0.0, 0.0]
    tip = [2.0, 0.0, 1.5]  # 1 m ahead along world x: the turn moves it 1 m * yaw along y
    frame = {"T_world_cam": {"p": T_world_cam[:3, 3].tolist(), "q_xyzw": [0.0, 0.0, 0.0, 1.0]},
             "T_world_tip": {"p": tip}}
    demo = SimpleNamespace(T_world_cam=np.stack([np.eye(4), reported]))
    floor = slam_floor(demo, [frame], np.array([1]), np.eye(4))
    assert abs(floor - np.hypot(0.02 - (1 - np.cos(yaw)), np.sin(yaw))) < 1e-9
    assert slam_floor(SimpleNamespace(T_world_cam=np.stack([T_world_cam])), [frame], np.array([0]), np.eye(4)) < 1e-12


def test_cases_cover_both_types_and_several_kinds_deterministically():
    cases = tracking_cases(6)
    assert cases == tracking_cases(6)
    for jtype in JOINT_TYPES:
        mine = [c for c in cases if c.joint_type == jtype]
        assert len(mine) == 6
        assert len({c.object_kind for c in mine}) >= 2
    assert len({c.name for c in cases}) == len(cases)


def test_a_case_set_seed_draws_other_scenes_and_other_people(monkeypatch, tmp_path):
    """`eval tracking` always drew its scenes from seed 0 up; --seed S draws them from 200 S up, and its
    demonstrations from DEMO_SEED_BASE + S, so a new S gives cases nobody tuned on. Set 0 is unchanged."""
    import artisg.eval.tracking_suite as suite
    from artisg.cli import arguments

    dev, fresh = tracking_cases(2), tracking_cases(2, seed=3)
    assert all(c.seed < MAX_SCENE_SEEDS for c in dev)
    assert all(3 * MAX_SCENE_SEEDS <= c.seed < 4 * MAX_SCENE_SEEDS for c in fresh)
    assert {c.joint_type for c in fresh} == set(JOINT_TYPES)
    with pytest.raises(InputError, match="case-set seed"):
        tracking_cases(2, seed=-1)
    assert arguments.TRACKING_CASE_SETS_MAX == suite.MAX_CASE_SET_SEED

    drawn = []
    monkeypatch.setattr(suite, "render_case", lambda case, cond, work, seed_base: drawn.append(seed_base) or (0, 0))
    monkeypatch.setattr(suite, "score_case", lambda *a, **k: {})
    monkeypatch.setattr(suite, "_summarise", lambda rows, method: {})
    report = suite.run_tracking_suite(1, n_fault_per_type=0, views=["dynamic"], methods=["artisg"],
                                      work_dir=tmp_path, seed=3, progress=False)
    assert drawn == [DEMO_SEED_BASE + 3] * 2 and report["settings"]["seed"] == 3
    assert [c["seed"] for c in report["cases"]] == [c.seed for c in tracking_cases(1, seed=3)]


def _seeds_drawn(monkeypatch, case, tmp_path, **kwargs) -> dict[str, tuple]:
    """The seed each condition's demonstration of `case` is drawn with, and whether it has faults
    (demonstrate is replaced: nothing is rendered)."""
    import artisg.sim.demonstrator as demonstrator
    import artisg.sim.scene as scene

    seen = {}
    monkeypatch.setattr(scene, "build_scene", lambda family, seed: None)
    monkeypatch.setattr(demonstrator, "demonstrate",
                        lambda _scene, out, *, rng, faults, **kw: seen.setdefault(out.parent.name, (
                            rng.bit_generator.seed_seq.entropy, faults.pose_jump_m > 0)))
    for condition in ("dynamic", FAULT_SET):
        render_case(case, condition, tmp_path, **kwargs)
    return seen


def test_paired_draw_renders_clean_and_faults_from_one_seed(monkeypatch, tmp_path):
    """With `draw` the fault demonstration is the dynamic one's walk with the faults on top (bench_fault_holdout
    --paired); without, each condition has its own seed (the eval)."""
    case = tracking_cases(2)[0]
    own = _seeds_drawn(monkeypatch, case, tmp_path / "eval")
    assert own["dynamic"][0] != own[FAULT_SET][0] and own[FAULT_SET][1] and not own["dynamic"][1]
    paired = _seeds_drawn(monkeypatch, case, tmp_path / "pairs", seed_base=7077, draw=1)
    assert paired["dynamic"][0] == paired[FAULT_SET][0] == [7077, case.index, 1]
    assert paired[FAULT_SET][1] and not paired["dynamic"][1]


def test_summary_averages_and_counts_failures_as_wrong_type():
    from artisg.eval.tracking_suite import TrackingCase

    ok = {"type_ok": True, "t_err_cm": 1.0, "theta_err_deg": 2.0, "d_err_cm": 3.0, "t_err_shape_cm": 0.5,
          "t_err_tracking_cm": 0.7, "registration_at_element_cm": 0.2, "error": None}
    bad = {"type_ok": False, "t_err_cm": math.nan, "theta_err_deg": math.nan, "d_err_cm": math.nan,
           "t_err_shape_cm": math.nan, "t_err_tracking_cm": math.nan, "registration_at_element_cm": math.nan,
           "error": "TrackingError: no markers"}
    rows = [(TrackingCase(0, "kitchen", 0, "a/h", "cabinet", "revolute"), {"artisg": ok}),
            (TrackingCase(1, "kitchen", 0, "b/h", "cabinet", "revolute"), {"artisg": bad}),
            (TrackingCase(2, "kitchen", 0, "c/h", "drawer", "prismatic"), {"artisg": ok})]
    s = _summarise(rows, "artisg")
    assert s["revolute"]["t_err_cm"] == 1.0 and s["revolute"]["failed"] == 1 and s["revolute"]["n"] == 2
    assert s["type_accuracy"] == pytest.approx(2 / 3, abs=1e-4)


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    from artisg.sim.demonstrator import demonstrate
    from artisg.sim.scene import build_scene

    root = tmp_path_factory.mktemp("eval_tracking")
    demonstrate(build_scene("tabletop", 0), root / "demo", element_id="cabinet_0/handle_0", view="dynamic",
                rng=np.random.default_rng(3), fps=8, open_duration_s=2.0, progress=False,
                truth_path=root / "truth.json", sphere_visibility=False)
    return root / "demo", root / "truth.json"


def test_score_case_tracks_estimates_and_registers(rendered):
    demo, truth = rendered
    scores = score_case(demo, truth, ["artisg"], seed=0)["artisg"]
    assert scores["error"] is None and scores["type_ok"]
    assert scores["t_err_cm"] < SCORE_T_ERR_MAX_CM
    assert scores["t_err_shape_cm"] < SCORE_SHAPE_MAX_CM <= SCORE_T_ERR_MAX_CM
    assert scores["theta_err_deg"] < SCORE_THETA_MAX_DEG
    assert math.isfinite(scores["d_err_cm"])
    assert 0.0 < scores["t_err_slam_floor_cm"] < SCORE_T_ERR_MAX_CM  # default SLAM noise is on
    assert 0.0 < scores["t_err_slam_drift_cm"] < scores["t_err_slam_floor_cm"]  # the jitter averaged out
    assert json.loads(truth.read_text())["frames"][0]["sphere_px"] is None  # visibility pass skipped


@pytest.mark.parametrize("argv, message", [
    (["eval", "tracking", "--n", "0"], "argument --n: must be an integer in 1..100000, got '0'"),
    (["eval", "tracking", "--n", "2", "--fault-n", "3"], "--fault-n must be in 0..--n"),
    (["eval", "tracking", "--n", "1", "--fault-n", "0", "--methods", "magic"], "unknown method 'magic'"),
])
def test_bad_arguments_exit_2(argv, message, capsys):
    assert exit_code(argv) == 2
    assert message in capsys.readouterr().err
