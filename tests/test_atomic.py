"""Atomic writes and staging folders: failures leave the previous output and no temporaries; stale ones are swept."""

import errno
import os
import shutil
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from artisg import atomic
from artisg.atomic import (STALE_AGE_S, atomic_write, atomic_write_bytes, check_output, scratch_dir, staging_dir,
                           sweep_stale, write_errors)
from artisg.errors import InputError, MemoryFileError

OLD = b"previous output\n"
IS_ROOT = hasattr(os, "geteuid") and os.geteuid() == 0


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


def _previous(tmp_path: Path) -> Path:
    path = tmp_path / "g.npz"
    path.write_bytes(OLD)
    return path


def _dead_pid() -> int:
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def _age(path: Path, seconds: float) -> None:
    """Set the mtime of `path` and of every folder under it `seconds` into the past."""
    t = time.time() - seconds
    for p in [path, *(p for p in path.rglob("*") if p.is_dir())] if path.is_dir() else [path]:
        os.utime(p, (t, t))


# ------------------------------------------------------------------------------------------- writes that work
def test_atomic_write_replaces_the_file_and_names_its_temporary_after_the_owner(tmp_path):
    path = _previous(tmp_path)
    seen = []

    def write(f):
        seen.extend(_leftovers(tmp_path))
        f.write(b"new")

    atomic_write(path, write)
    assert path.read_bytes() == b"new" and _leftovers(tmp_path) == []
    assert len(seen) == 1 and seen[0].startswith(f".g.npz.{os.getpid()}.") and seen[0].endswith(".tmp")
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~atomic._current_umask()


def test_staging_dir_and_scratch_dir_are_named_after_the_owner_and_removed_on_interrupt(tmp_path):
    stage = staging_dir(tmp_path / "scan")
    assert stage.parent == tmp_path and stage.name.startswith(f".scan.{os.getpid()}.") and stage.is_dir()
    shutil.rmtree(stage)
    with pytest.raises(KeyboardInterrupt):
        with scratch_dir(tmp_path / "m.npz") as tmp:
            (tmp / "scan").mkdir()
            raise KeyboardInterrupt
    assert _leftovers(tmp_path) == []


def test_scratch_dir_without_an_output_goes_to_the_system_temp_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    monkeypatch.setattr(atomic.tempfile, "tempdir", None)  # re-read TMPDIR
    with scratch_dir(name="artisg-memory") as tmp:
        assert tmp.parent == tmp_path and tmp.name.startswith(f".artisg-memory.{os.getpid()}.")
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------------------- writes that fail
def test_a_full_disk_during_the_write_is_one_error_naming_the_file_and_the_old_file_stays(tmp_path):
    path = _previous(tmp_path)

    def write(f):
        f.write(b"half")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    with pytest.raises(InputError, match=r"g\.npz: cannot be written: No space left on device \(ENOSPC\); the prev"):
        atomic_write(path, write)
    with pytest.raises(MemoryFileError, match="ENOSPC") as info:
        atomic_write(path, write, error=MemoryFileError)
    assert info.value.path == str(path)
    assert path.read_bytes() == OLD and _leftovers(tmp_path) == []


def test_an_interrupt_during_the_write_leaves_the_old_file_and_no_temporary(tmp_path):
    path = _previous(tmp_path)

    def write(f):
        f.write(b"half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(path, write)
    assert path.read_bytes() == OLD and _leftovers(tmp_path) == []


def test_a_bug_in_the_writer_is_not_disguised_as_a_disk_error(tmp_path):
    path = _previous(tmp_path)
    with pytest.raises(ValueError):
        atomic_write(path, lambda f: int("x"))
    assert path.read_bytes() == OLD and _leftovers(tmp_path) == []


def test_a_read_only_folder_simulated_at_the_rename_keeps_the_old_file(tmp_path, monkeypatch):
    # As root a chmod'ed folder still takes files, so the refusal is simulated where the file system says it.
    path = _previous(tmp_path)

    def replace(src, dst):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(dst))

    monkeypatch.setattr(atomic.os, "replace", replace)
    with pytest.raises(InputError, match=r"Read-only file system \(EROFS\)"):
        atomic_write_bytes(path, b"new")
    assert path.read_bytes() == OLD and _leftovers(tmp_path) == []


def test_a_read_only_folder_simulated_at_the_probe_fails_the_check(tmp_path, monkeypatch):
    path = _previous(tmp_path)

    def mkstemp(*a, **kw):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS))

    monkeypatch.setattr(atomic.tempfile, "mkstemp", mkstemp)
    with pytest.raises(MemoryFileError, match=r"g\.npz: cannot be written: Read-only file system \(EROFS\)"):
        check_output(path, error=MemoryFileError)
    assert path.read_bytes() == OLD


@pytest.mark.skipif(IS_ROOT, reason="root writes into a chmod 555 folder; the simulations above stand in")
def test_a_chmod_read_only_folder_fails_the_check_and_the_write(tmp_path):
    folder = tmp_path / "ro"
    folder.mkdir()
    path = folder / "g.npz"
    path.write_bytes(OLD)
    folder.chmod(0o555)
    try:
        with pytest.raises(InputError, match=r"Permission denied \(EACCES\)"):
            check_output(path)
        with pytest.raises(InputError, match=r"Permission denied \(EACCES\)"):
            atomic_write_bytes(path, b"new")
        with pytest.raises(InputError, match=r"Permission denied \(EACCES\)"):
            check_output(folder / "scan", folder=True)
    finally:
        folder.chmod(0o755)
    assert path.read_bytes() == OLD and _leftovers(folder) == []


def _can_mount_in_a_private_namespace() -> bool:
    if not IS_ROOT or shutil.which("unshare") is None:
        return False
    probe = subprocess.run(["unshare", "--mount", "--propagation", "private", "sh", "-c",
                            "d=$(mktemp -d) && mount -t tmpfs -o size=64k tmpfs $d && umount $d; r=$?; rmdir $d; "
                            "exit $r"], capture_output=True)
    return probe.returncode == 0


REAL_FS = """
import os, sys
from artisg.atomic import atomic_write_bytes, check_output
from artisg.errors import ArtisgError
path = sys.argv[1]
for call in (lambda: check_output(path), lambda: atomic_write_bytes(path, b"new")):
    try:
        call()
        print("written")
    except ArtisgError as exc:
        print(exc)
print(open(path, "rb").read().decode().strip())
"""


@pytest.mark.skipif(not _can_mount_in_a_private_namespace(), reason="needs root and mount namespaces (unshare)")
@pytest.mark.parametrize("make, reason", [("mount -o remount,ro {d}", "Read-only file system (EROFS)"),
                                          ("dd if=/dev/zero of={d}/fill bs=4k 2>/dev/null; true",
                                           "No space left on device (ENOSPC)")])
def test_a_real_read_only_or_full_file_system_is_refused(tmp_path, make, reason):
    """A tmpfs in a private mount namespace, made read-only or filled up: the check and the write both refuse."""
    d = tmp_path / "mnt"
    d.mkdir()
    script = (f"mount -t tmpfs -o size=1m tmpfs {d} && printf 'previous output\\n' > {d}/g.npz && "
              f"{make.format(d=d)} && {sys.executable} -c '{REAL_FS}' {d}/g.npz")
    out = subprocess.run(["unshare", "--mount", "--propagation", "private", "sh", "-c", script],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    check, write, content = out.stdout.splitlines()
    assert reason in check and reason in write and "the previous output is unchanged" in write
    assert content == "previous output"


def test_dev_full_is_refused_before_anything_is_written():
    with pytest.raises(InputError, match=r"/dev/full: is not a regular file"):
        check_output("/dev/full")
    with pytest.raises(InputError, match=r"/dev/full: is not a regular file"):
        atomic_write_bytes("/dev/full", b"x")
    assert stat.S_ISCHR(os.stat("/dev/full").st_mode)
    assert not [p for p in os.listdir("/dev") if p.startswith(".full.")]


def test_check_output_names_a_missing_folder_a_folder_and_a_full_disk(tmp_path, monkeypatch):
    with pytest.raises(InputError, match=r"missing/g\.npz: folder .*missing does not exist"):
        check_output(tmp_path / "missing" / "g.npz")
    with pytest.raises(InputError, match="is a folder; give a file path"):
        check_output(tmp_path)
    (tmp_path / "scan").write_text("a file")
    with pytest.raises(InputError, match="exists and is not a folder"):
        check_output(tmp_path / "scan", folder=True)
    assert check_output(tmp_path / "new_scan", folder=True) == tmp_path / "new_scan"
    real = os.statvfs(tmp_path)

    class Full:
        f_bavail, f_frsize, f_flag = 10, real.f_frsize, 0

    monkeypatch.setattr(atomic.os, "statvfs", lambda p: Full)
    with pytest.raises(InputError, match=r"MB free in .*, need at least 1\.0 MB"):
        check_output(tmp_path / "g.npz")
    assert _leftovers(tmp_path) == []


def test_write_errors_turns_disk_errors_into_one_line_and_leaves_others(tmp_path):
    with pytest.raises(MemoryFileError, match=r"out: cannot be written: Disk quota exceeded \(EDQUOT\)"):
        with write_errors(tmp_path / "out", MemoryFileError):
            raise OSError(errno.EDQUOT, os.strerror(errno.EDQUOT))
    with pytest.raises(FileNotFoundError):
        with write_errors(tmp_path / "out"):
            raise FileNotFoundError(errno.ENOENT, "an input is missing")


# ---------------------------------------------------------------------------------------------- stale sweep
def test_the_sweep_removes_dead_owners_leftovers_and_keeps_live_young_and_foreign_ones(tmp_path):
    dead = _dead_pid()
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        dead_file = tmp_path / f".g.npz.{dead}.abcd1234.tmp"
        dead_dir = tmp_path / f".g.npz.{dead}.efgh_567.tmp"
        young = tmp_path / f".g.npz.{dead}.young123.tmp"
        live = tmp_path / f".g.npz.{sleeper.pid}.live1234.tmp"
        mine = tmp_path / f".g.npz.{os.getpid()}.mine1234.tmp"
        other = tmp_path / f".h.npz.{dead}.abcd1234.tmp"  # another output's: not this sweep's business
        legacy_old = tmp_path / ".g.npz.old12345.tmp"  # before names carried a PID
        legacy_new = tmp_path / ".g.npz.new12345.tmp"
        unrelated = tmp_path / ".g.npz.notours.tmp"
        for p in (dead_file, young, live, mine, other, legacy_old, legacy_new, unrelated):
            p.write_bytes(b"x")
        (dead_dir / "scan" / "color").mkdir(parents=True)
        (dead_dir / "scan" / "color" / "000000.png").write_bytes(b"x")
        for p in (dead_file, dead_dir, live, mine, other, legacy_new, unrelated):
            _age(p, STALE_AGE_S + 60)
        _age(legacy_old, atomic.LEGACY_STALE_AGE_S + 60)
        removed = sweep_stale(tmp_path, "g.npz")
        assert sorted(removed) == sorted([dead_file, dead_dir, legacy_old])
        assert {p.name for p in tmp_path.iterdir()} == {p.name for p in (young, live, mine, other, legacy_new,
                                                                           unrelated)}
    finally:
        sleeper.kill()
        sleeper.wait()


def test_a_dead_owners_folder_is_kept_while_a_subfolder_is_still_being_written(tmp_path):
    dead = _dead_pid()
    stage = tmp_path / f".scan.{dead}.abcd1234.tmp"
    (stage / "color").mkdir(parents=True)
    os.utime(stage, (time.time() - STALE_AGE_S - 60,) * 2)  # the top is old, color/ was touched just now
    assert sweep_stale(tmp_path, "scan") == [] and stage.is_dir()


def test_the_next_write_and_the_next_check_sweep_a_killed_runs_leftovers(tmp_path):
    dead = _dead_pid()
    path = _previous(tmp_path)
    for n, call in enumerate((lambda: atomic_write_bytes(path, b"new"), lambda: check_output(path),
                              lambda: staging_dir(path))):
        left = tmp_path / f".g.npz.{dead}.abcd123{n}.tmp"
        left.mkdir()
        _age(left, STALE_AGE_S + 60)
        made = call()
        assert not left.exists()
        if isinstance(made, Path) and made.name.endswith(".tmp"):
            made.rmdir()
    assert _leftovers(tmp_path) == [] and path.read_bytes() == b"new"


# ------------------------------------------------------------------------------- the commands check first
FILE_COMMANDS = {  # each with inputs that do not exist: the output is checked before any input is read
    "build": lambda out: ["build", "no_scan", "--out", out, "--encoder", "hashing"],
    "memory": lambda out: ["memory", "tabletop", "--out", out, "--encoder", "hashing"],
    "refine": lambda out: ["refine", "no_graph.npz", "no_demo", "--out", out],
    "track": lambda out: ["track", "no_demo", "--out", out],
}
FOLDER_COMMANDS = {
    "scan": lambda out: ["scan", "tabletop", "--out", out],
    "demo": lambda out: ["demo", "tabletop", "--element", "drawer_0/handle_0", "--out", out],
}


def _run(argv, capsys) -> str:
    from artisg.cli.main import main

    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("artisg: error: ") and "Traceback" not in err, err
    return err


@pytest.mark.parametrize("command", sorted(FILE_COMMANDS))
def test_file_commands_refuse_an_unwritable_out_before_the_work(command, tmp_path, capsys, monkeypatch):
    argv = FILE_COMMANDS[command]
    assert "/dev/full: is not a regular file" in _run(argv("/dev/full"), capsys)
    assert "does not exist" in _run(argv(str(tmp_path / "missing" / "g.npz")), capsys)
    assert "is a folder" in _run(argv(str(tmp_path)), capsys)
    path = _previous(tmp_path)

    def mkstemp(*a, **kw):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS))

    monkeypatch.setattr(atomic.tempfile, "mkstemp", mkstemp)
    err = _run(argv(str(path)), capsys)
    assert f"{path}: cannot be written: Read-only file system (EROFS); the previous output is unchanged" in err
    assert path.read_bytes() == OLD and _leftovers(tmp_path) == []


@pytest.mark.parametrize("command", sorted(FOLDER_COMMANDS))
def test_folder_commands_refuse_an_unwritable_out_before_rendering(command, tmp_path, capsys, monkeypatch):
    argv = FOLDER_COMMANDS[command]
    assert "does not exist" in _run(argv(str(tmp_path / "missing" / "scan")), capsys)
    assert "exists and is not a folder" in _run(argv(str(_previous(tmp_path))), capsys)

    def mkdtemp(*a, **kw):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(atomic.tempfile, "mkdtemp", mkdtemp)
    assert "cannot be written: No space left on device (ENOSPC)" in _run(argv(str(tmp_path / "out")), capsys)
    assert not (tmp_path / "out").exists() and _leftovers(tmp_path) == []


def test_a_kill_between_the_folder_renames_loses_nothing(tmp_path):
    """publish_folder's two renames: a kill after the first left the only copy of the previous folder in
    .<name>.old, and the next writer removed it."""
    from artisg.atomic import publish_folder, staging_dir

    final = tmp_path / "scan"
    final.mkdir()
    (final / "scan.json").write_text("previous")
    os.replace(final, tmp_path / ".scan.old")  # what the kill left: the first rename done, not the second
    stage = staging_dir(final)  # the next writer
    assert (final / "scan.json").read_text() == "previous" and not (tmp_path / ".scan.old").exists()
    (stage / "scan.json").write_text("new")
    publish_folder(stage, final)
    assert (final / "scan.json").read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scan"]


def test_a_kill_after_the_folder_renames_leaves_no_copy(tmp_path):
    from artisg.atomic import staging_dir

    final, kept = tmp_path / "scan", tmp_path / ".scan.old"
    final.mkdir()
    kept.mkdir()  # the kill came after both renames, before the kept copy was removed
    stage = staging_dir(final)
    assert final.is_dir() and not kept.exists()
    stage.rmdir()


def test_a_name_the_file_system_refuses_is_one_error(tmp_path):
    """A 300-character --out name raised a raw OSError (ENAMETOOLONG) from pathlib's exists()."""
    with pytest.raises(InputError, match="File name too long"):
        check_output(tmp_path / ("x" * 300), folder=True)
    with pytest.raises(InputError, match="File name too long"):
        check_output(tmp_path / ("x" * 300 + ".npz"))
