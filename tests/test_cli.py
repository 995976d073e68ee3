"""Tiny end-to-end runs of the ``artisg`` command: exit codes, JSON output, one-line errors, internal errors,
signals, closed pipes, unknown targets, arguments checked before work (docs/cli.md, "Exit codes and errors")."""

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from artisg.cli import scene_cmd
from artisg.cli.main import EXIT_BROKEN_PIPE, MAX_MESSAGE_CHARS, main, one_line
from artisg.errors import InputError
from artisg.memory import save_graph
from cli_run import exit_code  # tests/ is on sys.path under pytest


def artisg(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "artisg", *args], capture_output=True, text=True, cwd=cwd)


def test_help_for_every_command():
    for args in (["--help"], ["scene", "--help"], ["scene", "render", "--help"], ["graph", "show", "--help"]):
        out = artisg(*args)
        assert out.returncode == 0, out.stderr
        assert "usage:" in out.stdout


def test_graph_show_text_and_json(graph, tmp_path):
    path = save_graph(graph, tmp_path / "g.npz")
    out = artisg("graph", "show", str(path))
    assert out.returncode == 0, out.stderr
    assert "2 objects, 3 elements" in out.stdout
    out = artisg("graph", "show", str(path), "--json")
    doc = json.loads(out.stdout)
    assert [o["id"] for o in doc["objects"]] == ["cabinet_0", "microwave_0"]
    art = doc["objects"][0]["elements"][0]["articulation"]
    assert art["type"] == "revolute" and set(art["axis"]) == {"point", "direction"}


@pytest.mark.parametrize("content", [b"garbage", b""])
def test_bad_memory_file_is_one_line_exit_2(tmp_path, content):
    path = tmp_path / "bad.npz"
    path.write_bytes(content)
    out = artisg("graph", "show", str(path))
    assert out.returncode == 2
    assert out.stderr.count("\n") == 1 and str(path) in out.stderr
    assert "Traceback" not in out.stderr


def test_usage_error_is_one_line_exit_2():
    out = artisg("scene", "frobnicate")
    assert out.returncode == 2
    assert out.stderr.count("\n") == 1 and "invalid choice" in out.stderr


INTERNAL_LINE = re.compile(r"^artisg: internal error: ZeroDivisionError: boom\\nsecond line \(details: (?P<path>.+)\)\n$")


def _bug(args):
    raise ZeroDivisionError("boom\nsecond line")


def test_internal_error_is_one_line_and_the_traceback_goes_to_a_file(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv("ARTISG_LOGS", str(tmp_path / "logs"))
    monkeypatch.delenv("ARTISG_DEBUG", raising=False)
    monkeypatch.setattr(scene_cmd, "_list", _bug)
    assert main(["scene", "list"]) == 1
    err = capsys.readouterr().err
    m = INTERNAL_LINE.match(err)
    assert m, err
    saved = Path(m["path"])
    assert saved.parent == tmp_path / "logs" and saved.name.startswith("error-")
    text = saved.read_text()
    assert text.startswith("$ artisg scene list\n") and "Traceback" in text and "in _bug" in text


def test_a_signal_inside_an_extension_import_is_an_interruption(monkeypatch, capsys):
    """pybind11 turns a KeyboardInterrupt raised while an extension initialises into ImportError("initialization
    failed") from it: a SIGHUP during `build`'s imports was reported as an internal error."""
    from artisg.cli.main import Interrupted

    def importing(args):
        try:
            raise Interrupted(signal.SIGHUP)
        except KeyboardInterrupt as exc:
            raise ImportError("initialization failed") from exc

    monkeypatch.setattr(scene_cmd, "_list", importing)
    assert main(["scene", "list"]) == 128 + signal.SIGHUP
    assert capsys.readouterr().err == "artisg: interrupted (SIGHUP)\n"


def test_internal_error_in_a_run_goes_to_its_folder(monkeypatch, tmp_path, capsys):
    import artisg.eval.rollouts

    monkeypatch.setenv("ARTISG_NO_RECORD", "0")
    monkeypatch.setenv("ARTISG_LOGS", str(tmp_path / "logs"))
    monkeypatch.setattr(artisg.eval.rollouts, "run_rollouts", lambda *a, **k: _bug(None))
    assert main(["rollouts", "--n", "1", "--json"]) == 1
    m = INTERNAL_LINE.match(capsys.readouterr().err)
    assert m
    run = Path(m["path"]).parent
    assert Path(m["path"]).name == "error.txt" and run.parent == tmp_path / "logs" and run.name.startswith("rollouts-")
    assert "ZeroDivisionError" in Path(m["path"]).read_text()
    assert json.loads((run / "result.json").read_text())["summary"] == "no result: internal error: ZeroDivisionError"


def test_internal_error_says_when_the_traceback_cannot_be_saved(monkeypatch, tmp_path, capsys):
    import tempfile

    blocker = tmp_path / "a-file"
    blocker.write_text("")
    monkeypatch.setenv("ARTISG_LOGS", str(blocker / "logs"))
    monkeypatch.setattr(tempfile, "tempdir", str(blocker / "tmp"))
    monkeypatch.setattr(scene_cmd, "_list", _bug)
    assert main(["scene", "list"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("artisg: internal error: ZeroDivisionError: boom")
    assert "no traceback saved" in err and "--debug" in err


@pytest.mark.parametrize("how", ["option", "option after the verb", "environment"])
def test_debug_puts_the_traceback_on_stderr(monkeypatch, tmp_path, capsys, how):
    monkeypatch.setenv("ARTISG_LOGS", str(tmp_path / "logs"))
    monkeypatch.setattr(scene_cmd, "_list", _bug)
    argv = {"option": ["--debug", "scene", "list"], "option after the verb": ["scene", "list", "--debug"],
            "environment": ["scene", "list"]}[how]
    if how == "environment":
        monkeypatch.setenv("ARTISG_DEBUG", "1")
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err and "in _bug" in err
    assert err.splitlines()[-1] == "artisg: internal error: ZeroDivisionError: boom\\nsecond line"
    assert not (tmp_path / "logs").exists()


def test_debug_shows_the_traceback_of_an_input_error_too(tmp_path, capsys):
    assert main(["--debug", "graph", "show", str(tmp_path / "none.npz")]) == 2
    err = capsys.readouterr().err
    assert "Traceback" in err and err.splitlines()[-1].startswith("artisg: error: ")


def test_a_failure_while_building_the_parser_is_an_internal_error(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv("ARTISG_LOGS", str(tmp_path / "logs"))
    monkeypatch.setattr(scene_cmd, "add_parser", _bug)
    assert main(["scene", "list"]) == 1
    assert INTERNAL_LINE.match(capsys.readouterr().err)


def test_one_line_escapes_control_characters_and_caps_the_length():
    assert one_line("a\nb\rc\td\x1b[31me\x00\x7f\x85\u2028\udcff") == \
        "a\\nb\\rc\\td\\x1b[31me\\x00\\x7f\\x85\\u2028\\udcff"
    long = one_line("x" * 100_000_000)
    assert len(long) < MAX_MESSAGE_CHARS + 40 and long.endswith(f"... ({100_000_000 - MAX_MESSAGE_CHARS} more characters)")
    assert one_line("\n" * 2000).endswith(f"... ({2000 - MAX_MESSAGE_CHARS // 2} more characters)")


def test_error_lines_stay_one_line(tmp_path, monkeypatch, capsys):
    out = artisg("graph", "show", str(tmp_path / "evil\nname\x1b[31m.npz"))
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "\x1b" not in out.stderr
    assert "evil\\nname\\x1b[31m.npz" in out.stderr
    out = artisg("scene", "list", "--bo\x1bgus\nflag")  # argparse's own message quotes the argument raw
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "--bo\\x1bgus\\nflag" in out.stderr

    def huge(args):
        raise InputError("y" * 10_000_000)

    monkeypatch.setattr(scene_cmd, "_list", huge)
    assert main(["scene", "list"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and len(err) < MAX_MESSAGE_CHARS + 100


# A command that signals itself, then again while it cleans up; the cleanup must still finish.
SELF_SIGNAL = """
import os, signal, sys, time
from artisg.cli import scene_cmd
from artisg.cli.main import main
def run(args):
    try:
        os.kill(os.getpid(), {sig})
        time.sleep(30)
    finally:
        os.kill(os.getpid(), {sig})  # a second signal during cleanup
        time.sleep(0.2)
        open(sys.argv[1], "w").write("cleaned")
scene_cmd._list = run
sys.exit(main(["scene", "list"]))
"""


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT], ids=lambda s: s.name)
def test_signals_interrupt_cleanly(tmp_path, sig):
    marker = tmp_path / "cleaned"
    out = subprocess.run([sys.executable, "-c", SELF_SIGNAL.format(sig=int(sig)), str(marker)],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 128 + sig, out.stderr
    assert out.stderr == f"artisg: interrupted ({sig.name})\n"
    assert marker.read_text() == "cleaned"


def test_sigterm_stops_a_scan_and_removes_its_staged_folder(tmp_path):
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    proc = subprocess.Popen([sys.executable, "-m", "artisg", "scan", "kitchen", "--frames", "60", "--json",
                             "--out", str(tmp_path / "scan")], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env)
    t0 = time.monotonic()
    while not any(p.name.startswith(".scan.") for p in tmp_path.iterdir()):  # frames are being written
        assert proc.poll() is None and time.monotonic() - t0 < 60, proc.communicate()[1]
        time.sleep(0.05)
    time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143 and err == "artisg: interrupted (SIGTERM)\n", err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("json_flag", [[], ["--json"]], ids=["text", "json"])
def test_a_closed_pipe_on_stdout_exits_quietly(graph, tmp_path, json_flag):
    path = save_graph(graph, tmp_path / "g.npz")
    read, write = os.pipe()
    os.close(read)  # the reader (`head -1`) has gone before the output comes
    try:
        out = subprocess.run([sys.executable, "-m", "artisg", "graph", "show", str(path), *json_flag],
                             stdout=write, stderr=subprocess.PIPE, text=True)
    finally:
        os.close(write)
    assert out.returncode == EXIT_BROKEN_PIPE and out.stderr == ""


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
@pytest.mark.parametrize("argv", [["scene", "list"], ["--help"]])
def test_a_full_device_on_stdout_is_one_line(argv):
    with open("/dev/full", "w") as full:
        out = subprocess.run([sys.executable, "-m", "artisg", *argv], stdout=full, stderr=subprocess.PIPE, text=True)
    assert out.returncode == 1
    assert out.stderr == "artisg: error: cannot write the output to stdout: No space left on device\n"


@pytest.fixture
def hashed_graph_file(tmp_path):
    from artisg.features import embed_graph, get_encoder

    from conftest import make_graph

    graph = make_graph()
    embed_graph(graph, get_encoder("hashing"))
    return save_graph(graph, tmp_path / "g.npz")


def test_a_target_that_names_nothing_is_bad_input(hashed_graph_file, monkeypatch, tmp_path, capsys):
    import artisg.eval.open_eval
    import artisg.sim.memory_builder

    def no_work(*args, **kwargs):
        raise AssertionError("work started for a target that names nothing")

    monkeypatch.setattr(artisg.sim.memory_builder, "build_memory", no_work)
    monkeypatch.setattr(artisg.eval.open_eval, "run_open", no_work)
    monkeypatch.setenv("ARTISG_CACHE", str(tmp_path / "cache"))
    for argv in (["query", str(hashed_graph_file), "toaster"],
                 ["open", "toaster", "--graph", str(hashed_graph_file)],
                 ["open", "toaster"]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "names nothing in" in err, err
    assert main(["query", str(hashed_graph_file), "the cabinet"]) == 0
    assert "cabinet_0" in capsys.readouterr().out


@pytest.mark.parametrize("argv, message", [
    (["eval", "graph", "--k", "0"], "argument --k: must be an integer in 1..1000, got '0'"),
    (["eval", "graph", "--noise", "loud"], "unknown noise preset 'loud'"),
    (["eval", "graph", "--encoder", "clip"], "unknown encoder 'clip'"),
    (["eval", "graph", "--scenes", "kitchen", "garage"], "unknown scene 'garage'"),
    (["eval", "graph", "--variants", "artisg", "magic"], "unknown variant 'magic'"),
    (["eval", "graph", "--demo-open-s", "0"], "argument --demo-open-s: must be a number in [0.3, 30] s"),
    (["eval", "graph", "--k", "1" + "0" * 30], "must be an integer in 1..1000"),
    (["eval", "graph", "--demo-open-s", "1e30"], "must be a number in [0.3, 30] s"),
    (["eval", "tracking", "--n", "1" + "0" * 30], "must be an integer in 1..100000"),
    (["eval", "tracking", "--workers", "1" + "0" * 30], "must be an integer in 1..256"),
    (["rollouts", "--workers", "1" + "0" * 30], "must be an integer in 1..256"),
    (["rollouts", "--n", "1" + "0" * 30], "must be an integer in 1..100000"),
    (["build", "scan", "--out", "g.npz", "--seed", "1_0"], "must be an integer in 0..4294967295, got '1_0'"),
    (["memory", "kitchen", "--out", "m.npz", "--frames", "1" + "0" * 30], "must be an integer in 2..20000"),
    (["scan", "kitchen", "--out", "s", "--frames", "nan"], "must be an integer in 1..20000"),
    (["demo", "kitchen", "--out", "d", "--duration", "nan"], "must be a number in [0.3, 30] s"),
    (["eval", "graph", "--work-dir", "/nonexistent/artisg"], "is not an existing folder"),
    (["eval", "tracking", "--views", "sideways"], "unknown view 'sideways'"),
    (["eval", "tracking", "--methods", "artisg", "magic"], "unknown method 'magic'"),
])
def test_eval_arguments_are_checked_before_any_work(monkeypatch, argv, message, capsys):
    import artisg.eval.graph_suite
    import artisg.eval.tracking_suite

    def no_work(*args, **kwargs):
        raise AssertionError("the suite started with a bad argument")

    monkeypatch.setattr(artisg.eval.graph_suite, "run_graph_suite", no_work)
    monkeypatch.setattr(artisg.eval.tracking_suite, "run_tracking_suite", no_work)
    assert exit_code(argv) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1, err
