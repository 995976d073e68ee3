"""Atomic file writes and staging folders: a failed or killed write leaves the previous output intact.

Every temporary file or folder is named ``.<name>.<pid>.<random>.tmp`` beside the output ``<name>``
it will become (or, for scratch work with no output, in the system temp folder): ``<pid>`` is the
process that owns it. A process killed outright (SIGKILL, a power cut) cannot remove its
temporaries, so each new write to ``<name>`` first sweeps the ones whose owner is no longer alive
(``sweep_stale``); a temporary of a live process is never touched.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import shutil
import stat
import tempfile
import time
from pathlib import Path
from typing import BinaryIO, Callable, Iterator

from artisg.errors import ArtisgError, InputError

TMP_SUFFIX = ".tmp"
# A dead owner's leftover is removed only once it is this old [s]: a PID that looks dead may belong to
# another host or container sharing the folder, whose writer touches its temporary at least this often.
STALE_AGE_S = 15 * 60.0
# A temporary named without an owner (written before names carried the PID) is removed once this old [s].
LEGACY_STALE_AGE_S = 24 * 3600.0
# The probe write: enough bytes that a full disk refuses it, few enough to cost nothing [bytes].
PROBE_BYTES = 4096
# An output folder with less free space than this is refused before the work starts [bytes].
MIN_FREE_BYTES = 1 << 20
# OSErrors that mean "the disk or folder refuses this output" (one-line errors), not a bug.
WRITE_ERRNOS = frozenset({errno.ENOSPC, errno.EROFS, errno.EACCES, errno.EPERM, errno.EDQUOT, errno.EIO,
                          errno.EFBIG})
# Inside atomic_write every step is a write, so a vanished or unusable folder is also the output's problem.
_ATOMIC_ERRNOS = WRITE_ERRNOS | {errno.ENOENT, errno.ENOTDIR, errno.EISDIR, errno.ENAMETOOLONG}

_OWNED = re.compile(r"(?P<pid>\d+)\.[a-z0-9_]{8}")  # "<pid>.<random>": tempfile's 8-character random part
_LEGACY = re.compile(r"[a-z0-9_]{8}")

ErrorFactory = Callable[[Path, str], ArtisgError]


def _output_error(path: Path, problem: str) -> ArtisgError:
    return InputError(f"{path}: {problem}")


def _prefix(name: str) -> str:
    return f".{name}.{os.getpid()}."


def atomic_write(path: str | os.PathLike, write: Callable[[BinaryIO], None], *,
                 error: ErrorFactory = _output_error) -> Path:
    """Call ``write(file)`` on a temporary file beside ``path``, then move it over ``path``.

    The temporary file lives in the same folder so ``os.replace`` is atomic; it is fsynced before
    the move and removed if anything fails or the process is interrupted (KeyboardInterrupt).
    Stale temporaries of ``path`` left by killed processes are swept first.

    Raises:
        ArtisgError (``error(path, problem)``, default InputError): the folder or disk refused the
            write (full, read-only, no permission, I/O error, quota); the previous file is unchanged.
    """
    path = Path(path)
    _refuse_non_file(path, error)
    sweep_stale(path.parent, path.name)
    try:
        fd, tmp = tempfile.mkstemp(prefix=_prefix(path.name), suffix=TMP_SUFFIX, dir=path.parent)
    except OSError as exc:
        raise _write_error(path, exc, error) from exc
    try:
        # mkstemp makes the file private (0600); give it the permissions a plain open() would.
        os.fchmod(fd, 0o666 & ~_current_umask())
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(exc, OSError) and exc.errno in _ATOMIC_ERRNOS:
            raise _write_error(path, exc, error) from exc
        raise
    _fsync_folder(path.parent)
    return path


def atomic_write_bytes(path: str | os.PathLike, data: bytes, *, error: ErrorFactory = _output_error) -> Path:
    """Write ``data`` to ``path`` atomically (see atomic_write)."""
    return atomic_write(path, lambda f: f.write(data), error=error)


def _previous_folder(final: Path) -> Path:
    """Where publish_folder keeps the previous ``final`` while the new one moves in: ``.<name>.old``."""
    return final.with_name(f".{final.name}.old")


def recover_folder(final: str | os.PathLike) -> None:
    """Undo what a kill inside publish_folder left: put a previous folder back where ``final`` is missing,
    or remove the kept copy where the new folder made it into place."""
    final = Path(final)
    previous = _previous_folder(final)
    if previous.is_dir() and not previous.is_symlink():
        if final.exists():
            shutil.rmtree(previous, ignore_errors=True)
        else:
            os.replace(previous, final)


def publish_folder(staged: str | os.PathLike, final: str | os.PathLike) -> Path:
    """Move the finished folder ``staged`` onto ``final``, replacing a previous one.

    Two renames, so not atomic: a kill between them leaves the previous folder in ``.<name>.old``,
    which recover_folder (called by staging_dir, so by the next writer of ``final``) puts back.
    """
    final = Path(final)
    if final.exists():
        previous = _previous_folder(final)
        shutil.rmtree(previous, ignore_errors=True)
        os.replace(final, previous)
        os.replace(staged, final)
        shutil.rmtree(previous, ignore_errors=True)
    else:
        os.replace(staged, final)
    _fsync_folder(final.parent)
    return final


def staging_dir(final: str | os.PathLike) -> Path:
    """A new hidden temporary folder ``.<name>.<pid>.<random>.tmp`` beside ``final``, with ordinary
    permissions, to be moved onto it when complete. Stale staging folders of ``final`` are swept first,
    and a previous folder that a killed publish_folder left aside is put back."""
    final = Path(final)
    sweep_stale(final.parent, final.name)
    recover_folder(final)
    tmp = Path(tempfile.mkdtemp(prefix=_prefix(final.name), suffix=TMP_SUFFIX, dir=final.parent))
    try:
        os.chmod(tmp, 0o777 & ~_current_umask())
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return tmp


@contextlib.contextmanager
def scratch_dir(beside: str | os.PathLike | None = None, name: str = "artisg-scratch") -> Iterator[Path]:
    """A temporary work folder, removed on leaving the block (also on KeyboardInterrupt).

    It is a staging folder beside ``beside`` (an output path), or, with None, one named after
    ``name`` in the system temp folder; either way a killed run's folder is swept by the next.
    """
    tmp = staging_dir(Path(tempfile.gettempdir()) / name if beside is None else beside)
    try:
        yield tmp
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def check_output(path: str | os.PathLike, *, folder: bool = False, error: ErrorFactory = _output_error,
                 min_free_bytes: int = MIN_FREE_BYTES) -> Path:
    """Check, before the long work, that ``path`` can be written as a file (or, with ``folder``, as a
    folder replaced all at once): its folder exists, it is not the wrong kind of thing, a probe
    temporary named like the real one can be created, written, fsynced and removed there, and the
    disk has ``min_free_bytes`` (or the previous output's size, if larger) free. Sweeps stale
    temporaries of ``path``. Returns ``path``.

    Raises:
        ArtisgError (``error(path, problem)``): naming the problem and what is allowed.
    """
    path = Path(path)
    parent = path.parent
    try:
        os.stat(path)  # pathlib's exists() raises on a name the file system refuses, such as one too long
    except FileNotFoundError:
        pass
    except OSError as exc:
        raise error(path, f"cannot be used as an output: {exc.strerror or type(exc).__name__}") from None
    if not parent.is_dir():
        raise error(path, f"folder {parent} does not exist; give a path in an existing folder")
    if folder:
        if path.exists() and not path.is_dir():
            raise error(path, "exists and is not a folder; give a folder path")
    else:
        _refuse_non_file(path, error)
    sweep_stale(parent, path.name)
    _probe(path, folder, error)
    need = max(min_free_bytes, 0 if folder or not path.is_file() else path.stat().st_size)
    try:
        st = os.statvfs(parent)
    except OSError:
        return path  # no free-space figure here; the probe and the final write still guard it
    free = st.f_bavail * st.f_frsize
    if free < need:
        raise error(path, f"only {free / 1e6:.1f} MB free in {parent}, need at least {need / 1e6:.1f} MB; "
                          "free space or choose another folder")
    return path


def _probe(path: Path, folder: bool, error: ErrorFactory) -> None:
    tmp = None
    try:
        if folder:
            tmp = tempfile.mkdtemp(prefix=_prefix(path.name), suffix=TMP_SUFFIX, dir=path.parent)
            with open(os.path.join(tmp, "probe"), "wb") as f:
                _probe_bytes(f)
        else:
            fd, tmp = tempfile.mkstemp(prefix=_prefix(path.name), suffix=TMP_SUFFIX, dir=path.parent)
            with os.fdopen(fd, "wb") as f:
                _probe_bytes(f)
    except OSError as exc:
        raise _write_error(path, exc, error) from exc
    finally:
        if tmp is not None:
            _remove(Path(tmp))


def _probe_bytes(f: BinaryIO) -> None:
    f.write(b"\0" * PROBE_BYTES)
    f.flush()
    os.fsync(f.fileno())


@contextlib.contextmanager
def write_errors(path: str | os.PathLike, error: ErrorFactory = _output_error) -> Iterator[None]:
    """Turn an OSError that means the output cannot be written (full disk, read-only, no permission,
    I/O error, quota) raised in the block into ``error(path, problem)`` naming the OS reason."""
    try:
        yield
    except OSError as exc:
        if exc.errno not in WRITE_ERRNOS:
            raise
        raise _write_error(Path(path), exc, error) from exc


def _write_error(path: Path, exc: OSError, error: ErrorFactory) -> ArtisgError:
    reason = exc.strerror or str(exc)
    code = errno.errorcode.get(exc.errno) if exc.errno else None
    kept = "; the previous output is unchanged" if os.path.lexists(path) else ""
    return error(path, f"cannot be written: {reason}{f' ({code})' if code else ''}{kept}")


def _refuse_non_file(path: Path, error: ErrorFactory) -> None:
    # os.replace onto a device (/dev/full, /dev/null), a pipe or a socket would swap the node for a file.
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return
    if stat.S_ISDIR(mode):
        raise error(path, f"is a folder; give a file path such as {path / 'out.npz'}")
    if not stat.S_ISREG(mode):
        raise error(path, "is not a regular file (a device, pipe or socket); give a file path such as out.npz")


def sweep_stale(folder: str | os.PathLike, name: str, *, now: float | None = None) -> list[Path]:
    """Remove the temporaries of ``folder/name`` (``.<name>.<pid>.<random>.tmp``, files or folders)
    whose owner process is dead and which are at least STALE_AGE_S old (newest mtime of the entry and
    its subfolders); unowned ones of older versions once LEGACY_STALE_AGE_S old. Never touches a live
    process's temporary or any other name. Returns the paths removed; errors removing them are ignored.
    """
    folder = Path(folder)
    now = time.time() if now is None else now
    head = f".{name}."
    removed = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for entry in entries:
        if not (entry.name.startswith(head) and entry.name.endswith(TMP_SUFFIX)):
            continue
        middle = entry.name[len(head):-len(TMP_SUFFIX)]
        owned = _OWNED.fullmatch(middle)
        if owned:
            min_age, alive = STALE_AGE_S, _pid_alive(int(owned["pid"]))
        elif _LEGACY.fullmatch(middle):
            min_age, alive = LEGACY_STALE_AGE_S, False
        else:
            continue
        if alive or now - _newest_mtime(Path(entry.path)) < min_age:
            continue
        _remove(Path(entry.path))
        removed.append(Path(entry.path))
    return removed


def _pid_alive(pid: int) -> bool:
    """Whether a process with this id exists (one of another user counts: it may own the file)."""
    if pid == os.getpid():
        return True
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, OSError):
        return True  # exists but not ours, or not a PID this system can check: keep the file
    return True


def _newest_mtime(path: Path) -> float:
    try:
        newest = path.lstat().st_mtime
        if path.is_dir() and not path.is_symlink():
            for root, dirs, _files in os.walk(path):
                for d in dirs:
                    with contextlib.suppress(OSError):
                        newest = max(newest, os.lstat(os.path.join(root, d)).st_mtime)
    except OSError:
        return time.time()  # vanished or unreadable: treat as fresh, leave it
    return newest


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(OSError):
            path.unlink()


def _fsync_folder(folder: Path) -> None:
    # The rename is durable only once the folder's entry is on disk; not every system can open a folder.
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


class StagedWriter:
    """Context-manager protocol for writers that stage output and publish it all at once.

    Subclasses define ``close()`` (publish, return the path) and ``abort()`` (discard the
    staged output). Leaving the ``with`` block normally publishes; an exception aborts.
    """

    def close(self) -> Path:  # pragma: no cover - interface
        raise NotImplementedError

    def abort(self) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
