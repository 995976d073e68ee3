"""Tiny end-to-end runs of the ``artisg`` command: exit codes, JSON output, one-line errors."""

import json
import subprocess
import sys

import pytest

from artisg.memory import save_graph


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
