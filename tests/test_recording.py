"""Run folders, the Recorder, per-command runs and `artisg review`; recordings read back with RrdReader."""

from __future__ import annotations

import json
from datetime import datetime
from pathlib import Path

import numpy as np
import pytest

from artisg.cli.main import main
from artisg.errors import InputError
from artisg.recording import FRAME, Recorder, RunDir, latest_run, list_runs
from artisg.recording.readback import read_recording, recording_values
from artisg.recording.run_dir import TextLogTee

NOW = datetime(2026, 12, 12, 18, 15, 30)


@pytest.fixture
def logs(tmp_path, monkeypatch):
    root = tmp_path / "logs"
    monkeypatch.setenv("ARTISG_LOGS", str(root))
    monkeypatch.delenv("ARTISG_NO_RECORD", raising=False)
    return root


# ------------------------------------------------------------------------------------------ run folders

def test_run_dirs_are_named_by_command_and_second_and_listed_newest_first(logs):
    a = RunDir.create("scan", now=NOW)
    b = RunDir.create("scan", now=NOW)
    c = RunDir.create("eval-graph", now=NOW.replace(second=31))
    assert a.path == logs / "scan-20261212-181530" and a.index == 1
    assert b.path.name == "scan-20261212-181530-2" and b.index == 2
    assert [r.path.name for r in list_runs()] == [c.path.name, b.path.name, a.path.name]
    assert RunDir.open(c.path).command == "eval-graph"
    assert [r.path.name for r in list_runs(command="scan")] == [b.path.name, a.path.name]
    (logs / "notes").mkdir()  # other folders are not runs
    assert len(list_runs()) == 3


def test_run_dir_rejects_bad_names(logs, tmp_path):
    with pytest.raises(InputError, match="lower-case"):
        RunDir.create("Scan Now")
    (tmp_path / "random").mkdir()
    with pytest.raises(InputError, match="not a run folder"):
        RunDir.open(tmp_path / "random")
    with pytest.raises(InputError, match="does not exist"):
        RunDir.open(tmp_path / "missing")
    with pytest.raises(InputError, match="no run with a recording"):
        latest_run()


def test_result_json_is_plain_json(logs):
    run = RunDir.create("track", now=NOW)
    run.write_result({"x": np.float64(1.5), "v": np.arange(3), "nan": float("nan"), "p": Path("a")}, summary="ok",
                     argv=["track", "d"], duration_s=1.23456)
    doc = json.loads(run.result_path.read_text())
    assert doc == {"command": "track", "argv": ["track", "d"], "started": "2026-12-12T18:15:30",
                   "duration_s": 1.235, "summary": "ok", "result": {"x": 1.5, "v": [0, 1, 2], "nan": None, "p": "a"}}


def test_text_log_keeps_the_last_state_of_progress_lines(tmp_path):
    import io

    out, log = io.StringIO(), io.StringIO()
    tee = TextLogTee(out, log)
    tee.write("scan [#  ] 1/3\rscan [## ] 2/3\rscan [###] 3/3\nwrote 3 frames\npartial")
    tee.close_log()
    assert log.getvalue() == "scan [###] 3/3\nwrote 3 frames\npartial\n"
    assert out.getvalue().startswith("scan [#  ] 1/3\r")


# ------------------------------------------------------------------------------------------ recorder

def test_recorder_writes_an_rrd_with_the_frame_timeline(tmp_path):
    path = tmp_path / "r.rrd"
    with Recorder.to_file(path, "test") as rec:
        for k in range(3):
            rec.set_time(FRAME, sequence=k)
            rec.log("world/p", rec.rr.Points3D([[k, 0.0, 0.0]]))
        rec.send_columns("plots/x", "sim_time", np.arange(4) * 0.5, rec.rr.Scalars.columns(scalars=np.ones(4)),
                         seconds=True)
    contents = read_recording(path)
    assert contents["/world/p"].rows == {FRAME: 3}
    assert contents["/plots/x"].rows == {"sim_time": 4}
    assert contents["/world"].static_rows == 1  # z-up view coordinates


def test_disabled_recorder_has_the_same_methods_and_writes_nothing(tmp_path):
    rec = Recorder.disabled("scan")
    assert not rec.enabled and rec.path is None
    rec.set_time(FRAME, sequence=1)
    rec.log("world/p", object())
    rec.send_columns("a", FRAME, [0], [])
    rec.reset_time()
    rec.close()
    assert list(tmp_path.iterdir()) == []


def test_recording_values_ignore_timestamps_and_ids(tmp_path):
    def write(path):
        with Recorder.to_file(path, "test") as rec:
            rec.set_time(FRAME, sequence=0)
            rec.log("world/p", rec.rr.Points3D([[1.0, 2.0, 3.0]], colors=[(1, 2, 3)]))

    write(tmp_path / "a.rrd")
    write(tmp_path / "b.rrd")
    assert recording_values(tmp_path / "a.rrd") == recording_values(tmp_path / "b.rrd")


# ------------------------------------------------------------------------------------------ commands

@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory):
    from test_tracking import _render_demo

    root, _ = _render_demo(tmp_path_factory.mktemp("rec") / "demo", 10, seed=7, hide=slice(4, 6))
    return root


def test_track_command_records_a_run(logs, demo_dir, capsys):
    assert main(["track", str(demo_dir), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    [run] = list_runs()
    assert run.command == "track" and run.has_recording
    result = run.read_result()
    assert result["result"] == doc and "frames measured" in result["summary"]
    assert run.log_path.read_text().startswith(f"$ artisg track {demo_dir} --json\n")  # the argv main() was given
    assert result["argv"] == ["track", str(demo_dir), "--json"]
    contents = read_recording(run.recording_path)
    assert contents["/world/demo/camera"].rows[FRAME] == 10
    assert contents["/tracking/quality"].rows[FRAME] == 10


@pytest.mark.parametrize("argv", [["--no-record", "track"], ["track", "--no-record"]])
def test_no_record_writes_no_run(logs, demo_dir, capsys, argv):
    verb_at = argv.index("track")
    assert main(argv[:verb_at + 1] + [str(demo_dir), "--json"] + argv[verb_at + 1:]) == 0
    assert not logs.exists() or list(logs.iterdir()) == []


def test_no_record_from_the_environment(logs, demo_dir, capsys, monkeypatch):
    monkeypatch.setenv("ARTISG_NO_RECORD", "1")
    assert main(["track", str(demo_dir), "--json"]) == 0
    assert list_runs() == []


def test_review_lists_runs_and_prints_the_viewer_command(logs, demo_dir, capsys, monkeypatch):
    assert main(["track", str(demo_dir), "--json"]) == 0
    capsys.readouterr()
    assert main(["review", "--list"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    [run] = list_runs()
    assert len(out) == 1 and out[0].startswith(run.path.name) and " track " in out[0]
    assert "frames measured" in out[0] and "kB" in out[0]
    assert main(["review", "--list", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)["runs"]
    assert listed[0]["run"] == str(run.path) and listed[0]["recording"] is True
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    for target in ([], [str(run.path)], [run.path.name], [str(run.recording_path)]):
        assert main(["review", *target]) == 0
        captured = capsys.readouterr()
        assert captured.out.strip().endswith(str(run.recording_path.resolve()))
        assert "no display" in captured.err


def test_review_of_a_bad_run_dir_exits_2_with_one_message(logs, tmp_path, capsys):
    assert main(["review", str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"artisg: error: run folder {tmp_path / 'nope'} does not exist (list runs with 'artisg review "
                   f"--list')"]
    empty = RunDir.create("scan", now=NOW)
    assert main(["review", str(empty.path)]) == 2
    assert "has no recording.rrd" in capsys.readouterr().err
    assert main(["review", "--list"]) == 0
    assert "(no recording)" in capsys.readouterr().out


def test_rerun_spawn_streams_instead_of_writing_an_rrd(logs, demo_dir, capsys, monkeypatch):
    import artisg.cli.run_record as run_record

    spawned = []

    def fake_spawn(name, *, recording_id=None):  # no viewer here: record what would be streamed
        spawned.append(name)
        return Recorder.disabled(name)

    monkeypatch.setattr(run_record.Recorder, "spawn", staticmethod(fake_spawn))
    assert main(["--rerun-spawn", "track", str(demo_dir), "--json"]) == 0
    [run] = list_runs()
    assert spawned == ["track"] and not run.has_recording
    assert run.read_result()["result"]["n_frames"] == 10 and run.log_path.is_file()
    assert main(["--no-record", "--rerun-spawn", "track", str(demo_dir)]) == 2
    assert "exclude each other" in capsys.readouterr().err


# ------------------------------------------------------------------------------------------ demo, memory, refine, eval

DEMO_FPS = 5  # a tiny demonstration: 96x72 at 5 Hz, 0.5 s of opening
DEMO_SIZE = (96, 72)
DEMO_ENTITIES = {"/__properties", "/world", "/demo_slam", "/demo_slam/camera", "/demo_slam/camera/image",
                 "/demo_slam/camera_path", "/demo/grasped", "/demo/info"}


def test_demo_command_records_the_folders_images_slam_poses_and_grasp_flags(logs, tmp_path, monkeypatch, capsys):
    from artisg.demo import load_demo
    from artisg.recording.demo import IMAGE_STRIDE
    from artisg.recording.readback import component_rows
    from artisg.sim import demonstrator as dm

    real = dm.demonstrate

    def tiny(scene, out, **kw):
        return real(scene, out, **{**kw, "fps": DEMO_FPS, "width": DEMO_SIZE[0], "height": DEMO_SIZE[1]})

    monkeypatch.setattr(dm, "demonstrate", tiny)
    assert main(["demo", "tabletop", "--element", "drawer_0/handle_0", "--view", "static", "--duration", "0.5",
                 "--out", str(tmp_path / "demo"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    [run] = list_runs()
    assert run.command == "demo" and run.read_result()["result"] == doc
    assert "drawer_0/handle_0" in run.read_result()["summary"]
    demo = load_demo(tmp_path / "demo")
    n = len(demo.frames)
    c = read_recording(run.recording_path)
    assert c["/demo_slam/camera"].rows == {FRAME: n}
    assert c["/demo_slam/camera/image"].rows == {FRAME: len(range(0, n, IMAGE_STRIDE))}
    assert "Pinhole:image_from_camera" in c["/demo_slam/camera/image"].components
    assert c["/demo/grasped"].rows == {FRAME: n} and c["/demo/info"].static_rows == 1
    # the camera poses are the folder's SLAM poses, not the simulator's true ones
    logged = component_rows(run.recording_path, "/demo_slam/camera", "Transform3D:translation", FRAME)
    assert np.allclose([v[0] if np.ndim(v) == 2 else v for v in logged.values()], demo.T_world_cam[:, :3, 3],
                       atol=1e-6)
    grasped = component_rows(run.recording_path, "/demo/grasped", "Scalars:scalars", FRAME)
    assert [v[0] for v in grasped.values()] == demo.grasped.astype(float).tolist()
    assert set(c) == DEMO_ENTITIES  # nothing beyond the folder's content


def test_refine_command_records_the_refined_graph_and_each_tracked_path(logs, demo_dir, tmp_path, capsys):
    from conftest import make_graph

    from artisg.memory import save_graph

    save_graph(make_graph(), tmp_path / "g.npz")
    assert main(["refine", str(tmp_path / "g.npz"), str(demo_dir), "--out", str(tmp_path / "r.npz"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    [run] = list_runs()
    assert run.command == "refine" and run.read_result()["result"] == doc
    [decision] = doc["decisions"]
    c = read_recording(run.recording_path)
    assert c["/graph/summary"].static_rows == 1 and c["/refine/decisions"].static_rows == 1
    assert any(p.startswith("/world/graph/objects/") for p in c)
    assert c["/world/refine/trajectories"].static_rows == 1 and c["/world/refine/contacts"].static_rows == 1
    assert decision["action"] == "created"  # the test demo is far from the graph's elements: a new node
    assert f"/world/graph/elements/{decision['node_id']}" in c  # the refined graph holds it


def test_memory_command_records_the_graph_before_and_after_refinement(logs, tmp_path, monkeypatch, capsys):
    from conftest import make_graph

    from artisg.memory.refine import RefineDecision
    from artisg.sim import memory_builder
    from artisg.sim.memory_builder import MemoryBuild

    built = make_graph()
    del built.elements["microwave_0/edge_0"]  # what the demonstration found: not in the scan's graph
    decision = RefineDecision("demos/00_microwave_0", "created", "microwave_0/edge_0", "microwave_0", 0.2, 0.3,
                              "cabinet_0/handle_0", "revolute", 0.9)
    fake = MemoryBuild(make_graph(), built, (decision,), ({"element": "microwave_0/edge_0", "n_frames": 90},),
                       {"scan": 1.0})
    monkeypatch.setattr(memory_builder, "build_memory", lambda scene, **kw: fake)  # no rendering here
    assert main(["memory", "tabletop", "--out", str(tmp_path / "m.npz"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    [run] = list_runs()
    assert run.command == "memory" and run.read_result()["result"] == doc and "1 demonstrations" in \
        run.read_result()["summary"]
    c = read_recording(run.recording_path)
    assert "/world/graph/elements/microwave_0/edge_0" in c
    assert "/world/graph_built/elements/microwave_0/edge_0" not in c
    assert "/world/graph_built/elements/cabinet_0/handle_0" in c
    assert c["/graph/summary"].static_rows == 1 and c["/graph_built/summary"].static_rows == 1
    assert c["/world/graph/trajectories"].static_rows == 1  # the demonstrated (tracked) tip paths
    assert c["/refine/decisions"].static_rows == 1


def test_eval_graph_records_scores_per_scene_on_the_case_timeline(logs, capsys):
    from artisg.recording import CASE
    from artisg.recording.readback import component_rows

    assert main(["eval", "graph", "--scenes", "tabletop", "--seeds", "0", "1", "--variants", "artisg",
                 "--frames", "8", "--encoder", "hashing", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    [run] = list_runs()
    assert run.command == "eval-graph" and run.read_result()["result"] == report
    assert "elements R" in run.read_result()["summary"]
    header, printed = run.log_path.read_text().split("\n", 1)
    assert header.startswith("$ artisg ") and json.loads(printed) == report  # the plain-text log: what was printed
    c = read_recording(run.recording_path)
    for key, group in (("recall", "elements_visible"), ("precision", "elements_visible"), ("r_at_1", "queries")):
        assert c[f"/eval/graph/{key}/artisg"].rows == {CASE: 2}
        logged = component_rows(run.recording_path, f"/eval/graph/{key}/artisg", "Scalars:scalars", CASE)
        assert [v[0] for v in logged.values()] == pytest.approx(
            [case["variants"]["artisg"][group][key] for case in report["cases"]])
    assert c["/eval/graph/case"].rows == {CASE: 2} and c["/eval/graph/summary"].static_rows == 1


def _tracking_case(index, joint_type, condition, t_err, error=None):
    scores = {"type_ok": error is None, "t_err_cm": t_err, "theta_err_deg": None if error else 2.0 + index,
              "d_err_cm": 1.5 if joint_type == "revolute" and not error else None, "error": error}
    return {"index": index, "family": "kitchen", "seed": index, "element_id": f"cabinet_0/handle_{index}",
            "object_kind": "cabinet", "joint_type": joint_type, "condition": condition,
            "scores": {"artisg": scores}}


def test_eval_tracking_records_errors_per_case_on_the_case_timeline(logs, monkeypatch, capsys):
    from artisg.eval import tracking_suite
    from artisg.recording import CASE
    from artisg.recording.readback import component_rows

    cases = [_tracking_case(0, "prismatic", "static", 0.8), _tracking_case(1, "revolute", "static", 1.2),
             _tracking_case(2, "revolute", "dynamic", None, error="TrackingError: no frame shows the sphere")]
    report = {"settings": {"n_per_type": 1}, "methods": {"artisg": {"static": {"type_accuracy": 1.0}}},
              "cases": cases}
    seen = {}

    def fake(n, **kw):  # the suite renders hundreds of demonstrations: its report's shape is what matters here
        seen.update(kw, n=n)
        return report

    monkeypatch.setattr(tracking_suite, "run_tracking_suite", fake)
    assert main(["eval", "tracking", "--n", "1", "--fault-n", "0", "--methods", "artisg", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == report and seen["n"] == 1
    [run] = list_runs()
    assert run.command == "eval-tracking" and run.read_result()["result"] == report
    c = read_recording(run.recording_path)
    t_err = component_rows(run.recording_path, "/eval/tracking/t_err_cm/artisg", "Scalars:scalars", CASE)
    assert {k: v[0] for k, v in t_err.items()} == {0: 0.8, 1: 1.2}  # the failed case has no error value
    assert c["/eval/tracking/theta_err_deg/artisg"].rows == {CASE: 2}
    assert c["/eval/tracking/d_err_cm/artisg"].rows == {CASE: 1}  # revolute cases only
    ok = component_rows(run.recording_path, "/eval/tracking/type_ok/artisg", "Scalars:scalars", CASE)
    assert [v[0] for v in ok.values()] == [1.0, 1.0, 0.0]
    lines = component_rows(run.recording_path, "/eval/tracking/case", "TextLog:text", CASE)
    assert len(lines) == 3 and "no frame shows the sphere" in lines[2][0]
    assert c["/eval/tracking/summary"].static_rows == 1
