"""Killed commands: SIGTERM/SIGHUP (cleaned up) and SIGKILL (swept by the next run) leave the previous output
loadable and no temporaries beside it or in the system temp folder."""

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from artisg.atomic import STALE_AGE_S
from artisg.memory import load_graph, save_graph

from conftest import make_graph

WAIT_S = 60.0  # the longest a child may take to reach the point where it is killed [s]
POLL_S = 0.01

# Run as `python -c MID_WRITE <artisg args>`: the memory file's write stops half-way (a marker file says so)
# for as long as the test needs to signal it; then the command is main() as `artisg` runs it.
MID_WRITE = """
import sys, time
from pathlib import Path
import artisg.atomic, artisg.memory.store as store
original = artisg.atomic.atomic_write
def slow(path, write, **kw):
    def half(f):
        write(f)
        f.flush()
        Path(str(path) + ".writing").touch()
        time.sleep(60)
    return original(path, half, **kw)
store.atomic_write = slow
from artisg.cli.main import main
sys.exit(main(sys.argv[1:]))
"""


class Child:
    """An `artisg` subprocess whose stderr is collected as it comes."""

    def __init__(self, argv: list[str], tmpdir: Path, code: str | None = None):
        env = dict(os.environ, TMPDIR=str(tmpdir), MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"),
                   PYTHONUNBUFFERED="1")
        head = [sys.executable, "-c", code] if code else [sys.executable, "-m", "artisg"]
        self.proc = subprocess.Popen(head + argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
        self.err = b""
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for chunk in iter(lambda: self.proc.stderr.read1(4096), b""):
            self.err += chunk

    def wait_for(self, ready) -> None:
        """Poll `ready()` until true; fail if the child ends first or WAIT_S passes."""
        t0 = time.monotonic()
        while not ready():
            assert self.proc.poll() is None, f"ended (rc {self.proc.returncode}) before the kill: {self.err[-800:]!r}"
            assert time.monotonic() - t0 < WAIT_S, f"not ready after {WAIT_S} s: {self.err[-800:]!r}"
            time.sleep(POLL_S)

    def kill(self, sig: int) -> int:
        self.proc.send_signal(sig)
        rc = self.proc.wait(timeout=WAIT_S)
        self._reader.join(timeout=5)
        return rc


def _temporaries(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp") or ".writing" in p.name)


def _age(path: Path, seconds: float) -> None:
    t = time.time() - seconds
    for p in [path, *(p for p in path.rglob("*") if p.is_dir())]:
        os.utime(p, (t, t))


def _expected_rc(sig: int) -> int:
    return 128 + sig  # artisg.cli.main turns SIGTERM and SIGHUP into KeyboardInterrupt and exits 128 + signum


@pytest.fixture(scope="module")
def tiny_scan(tmp_path_factory):
    from artisg.sim.scanner import scan_scene
    from artisg.sim.scene import build_scene

    return scan_scene(build_scene("tabletop", seed=0), tmp_path_factory.mktemp("kill") / "scan", n_frames=6,
                      rng=np.random.default_rng(0), progress=False)


@pytest.fixture
def previous(tmp_path):
    """An output folder holding a valid previous memory file, and an empty folder as the children's TMPDIR."""
    out = tmp_path / "out" / "g.npz"
    out.parent.mkdir()
    save_graph(make_graph(), out)
    (tmp_path / "systmp").mkdir()
    return out


def _assert_intact(out: Path) -> None:
    assert len(load_graph(out).objects) == len(make_graph().objects)  # the previous file, still loadable
    assert _temporaries(out.parent) == [], "temporaries left beside the output"
    assert list((out.parent.parent / "systmp").iterdir()) == [], "temporaries left in the system temp folder"


def _build_argv(scan: Path, out: Path, *extra) -> list[str]:
    return ["build", str(scan), "--out", str(out), "--encoder", "hashing", *extra]


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_build_signalled_mid_work_leaves_the_previous_graph(tiny_scan, previous, sig):
    child = Child(_build_argv(tiny_scan, previous), previous.parent.parent / "systmp")
    child.wait_for(lambda: b"fuse " in child.err)  # the build's first stage has started
    assert child.kill(sig) == _expected_rc(sig), child.err[-800:]
    _assert_intact(previous)


def test_build_sigterm_mid_write_leaves_the_previous_graph(tiny_scan, previous):
    child = Child(_build_argv(tiny_scan, previous, "--json"), previous.parent.parent / "systmp", code=MID_WRITE)
    marker = Path(str(previous) + ".writing")
    child.wait_for(marker.exists)
    half = [n for n in _temporaries(previous.parent) if n.endswith(".tmp")]
    assert len(half) == 1 and half[0].startswith(f".g.npz.{child.proc.pid}.")  # the half-written temporary
    assert child.kill(signal.SIGTERM) == _expected_rc(signal.SIGTERM), child.err[-800:]
    marker.unlink()
    _assert_intact(previous)


def _memory_argv(out: Path) -> list[str]:
    # The cheapest real memory: 2 scan frames, one element, a slow demonstration camera, the hashing encoder.
    return ["memory", "tabletop", "--frames", "2", "--elements", "drawer_0/handle_0", "--demo-fps", "2",
            "--encoder", "hashing", "--out", str(out)]


def _scratch(out: Path) -> list[Path]:
    return [p for p in out.parent.iterdir() if p.is_dir() and p.name.startswith(f".{out.name}.")]


def _scratch_has_a_scan(out: Path) -> bool:
    return any(any(p.iterdir()) for p in _scratch(out))


def test_memory_sigterm_mid_scan_removes_its_scratch_folder(previous):
    child = Child(_memory_argv(previous), previous.parent.parent / "systmp")
    child.wait_for(lambda: _scratch_has_a_scan(previous))  # scanning into the scratch folder beside the output
    assert child.kill(signal.SIGTERM) == _expected_rc(signal.SIGTERM), child.err[-800:]
    _assert_intact(previous)


def test_memory_sigkill_leaves_a_scratch_folder_that_the_next_run_sweeps(tiny_scan, previous):
    child = Child(_memory_argv(previous), previous.parent.parent / "systmp")
    child.wait_for(lambda: _scratch_has_a_scan(previous))
    assert child.kill(signal.SIGKILL) == -signal.SIGKILL
    left = _scratch(previous)
    assert [p.name.split(".")[3] for p in left] == [str(child.proc.pid)]  # .g.npz.<pid>.<random>.tmp
    assert len(load_graph(previous).objects) == len(make_graph().objects)
    _age(left[0], STALE_AGE_S + 60)  # a killed run's folder is swept once it is this old
    rerun = subprocess.run([sys.executable, "-m", "artisg", *_build_argv(tiny_scan, previous, "--json")],
                           capture_output=True, env=dict(os.environ, TMPDIR=str(previous.parent.parent / "systmp")))
    assert rerun.returncode == 0, rerun.stderr[-800:]
    assert not left[0].exists()
    assert load_graph(previous).meta["builder"]  # the new graph, written where the old one was
    assert _temporaries(previous.parent) == [] and list((previous.parent.parent / "systmp").iterdir()) == []
