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
    assert run.log_path.read_text().startswith("$ artisg ")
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
