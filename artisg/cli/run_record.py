"""Per-command runs: ``open_run(args, command)`` makes logs/<command>-<stamp>/ and its Recorder; main() closes them.

A command does::

    run, recorder = open_run(args, "scan")
    ...                                   # work, calling artisg.recording.* recorder functions
    finish_run(run, document, summary="6 frames of drawer")

`--no-record` (or ARTISG_NO_RECORD=1) gives (None, a disabled Recorder) and writes nothing;
`--rerun-spawn` streams to a viewer and keeps result.json and log.txt in the run folder. While
a run is open, what the command prints on stdout and stderr is also written to its log.txt.
`close_runs()` (called by artisg.cli.main.main when the command returns or raises) closes
the recording, the log, and writes a result.json saying "no result" if the command wrote none.
`write_error_report(text)` keeps the traceback of an internal error: in the open run's error.txt,
else in a new logs/error-<stamp>-<pid>.txt.
"""

from __future__ import annotations

import argparse
import atexit
import os
import sys
import tempfile
import time
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

from artisg.atomic import atomic_write_bytes
from artisg.errors import ArtisgError, InputError
from artisg.recording.recorder import Recorder
from artisg.recording.run_dir import STAMP_FORMAT, RunDir, TextLogTee, logs_root

NO_RECORD_ENV = "ARTISG_NO_RECORD"
ERROR_FILE = "error.txt"  # in a run folder: the traceback of the internal error that ended the run
NO_RESULT_SUMMARY = "no result: the command failed or was interrupted"


@dataclass
class _OpenRun:
    run: RunDir | None
    recorder: Recorder
    t0: float
    log_file: object = None
    stdout: object = None
    stderr: object = None
    tee_out: TextLogTee | None = None
    tee_err: TextLogTee | None = None
    finished: bool = False
    argv: list | None = None


_OPEN: list[_OpenRun] = []
_EXIT_HOOK = False


def add_record_options(parser: argparse.ArgumentParser) -> None:
    """Accept --no-record / --rerun-spawn after the verb too (`artisg scan ... --no-record`); the global ones
    of artisg.cli.main stay in force when they are not repeated here."""
    parser.add_argument("--no-record", action="store_true", default=argparse.SUPPRESS,
                        help="write no run folder or recording to logs/ (also ARTISG_NO_RECORD=1)")
    parser.add_argument("--rerun-spawn", action="store_true", default=argparse.SUPPRESS,
                        help="stream the recording to a Rerun viewer instead of logs/<run>/recording.rrd")


def recording_disabled(args) -> bool:
    return bool(getattr(args, "no_record", False)) or os.environ.get(NO_RECORD_ENV, "") not in ("", "0")


def open_run(args, command: str) -> tuple[RunDir | None, Recorder]:
    """The run folder and Recorder of one command run (see the module docstring).

    Raises:
        InputError: --no-record together with --rerun-spawn, or the logs folder cannot be made.
    """
    spawn = bool(getattr(args, "rerun_spawn", False))
    if recording_disabled(args):
        if spawn and getattr(args, "no_record", False):
            raise InputError("--no-record and --rerun-spawn exclude each other; give one")
        entry = _OpenRun(None, Recorder.disabled(command), time.perf_counter())
        _OPEN.append(entry)
        return None, entry.recorder
    run = RunDir.create(command)
    if spawn:
        recorder = Recorder.spawn(command, recording_id=run.path.name)
    else:
        recorder = Recorder.to_file(run.recording_path, command, recording_id=run.path.name)
    argv = [str(a) for a in getattr(args, "argv", None) or sys.argv[1:]]  # main() keeps the parsed argv
    entry = _OpenRun(run, recorder, time.perf_counter(), argv=argv)
    entry.log_file = open(run.log_path, "w", encoding="utf-8")
    entry.log_file.write(f"$ artisg {' '.join(argv)}\n")
    entry.stdout, entry.stderr = sys.stdout, sys.stderr
    entry.tee_out = sys.stdout = TextLogTee(sys.stdout, entry.log_file)
    entry.tee_err = sys.stderr = TextLogTee(sys.stderr, entry.log_file)
    _register_exit_hook()
    _OPEN.append(entry)
    return run, recorder


def _register_exit_hook() -> None:
    """Close runs a caller left open (a command run without artisg.cli.main.main) when Python exits."""
    global _EXIT_HOOK
    if not _EXIT_HOOK:
        atexit.register(close_runs)
        _EXIT_HOOK = True


def finish_run(run: RunDir | None, result: dict | None, *, summary: str = "") -> None:
    """Write the run's result.json (the command's result document and a one-line summary); no-op for None."""
    for entry in _OPEN:
        if entry.run is run:
            entry.finished = True
            if run is not None:
                run.write_result(result, summary=summary, duration_s=time.perf_counter() - entry.t0,
                                 argv=entry.argv)
            return
    if run is not None:
        run.write_result(result, summary=summary)


def write_error_report(text: str) -> Path:
    """Write `text` (an internal error's traceback) atomically where the user can find it; returns that path.

    The newest open run folder's error.txt; without one (--no-record, or the error came before a run
    opened), or when that fails, a new error-<stamp>-<pid>.txt in the logs folder, else in the system
    temporary folder.

    Raises:
        OSError or ArtisgError: none of those could be written (the last failure).
    """
    data = text.encode("utf-8", "backslashreplace")
    targets = [e.run.path / ERROR_FILE for e in reversed(_OPEN) if e.run is not None][:1]
    name = f"error-{datetime.now().strftime(STAMP_FORMAT)}-{os.getpid()}.txt"
    targets += [lambda: logs_root() / name, lambda: Path(tempfile.gettempdir()) / f"artisg-{name}"]
    failure: Exception | None = None
    for target in targets:
        try:
            path = target() if callable(target) else target
            path.parent.mkdir(parents=True, exist_ok=True)
            return atomic_write_bytes(path, data)
        except (OSError, ArtisgError) as exc:
            failure = exc
    raise failure


def close_runs(summary: str = NO_RESULT_SUMMARY) -> None:
    """Close every open run, newest first: recording, stdout/stderr tee, log.txt, and a placeholder
    result.json saying `summary` where the command wrote none."""
    while _OPEN:
        entry = _OPEN.pop()
        try:
            entry.recorder.close()
        finally:
            if entry.log_file is not None:
                for name, tee, original in (("stdout", entry.tee_out, entry.stdout),
                                            ("stderr", entry.tee_err, entry.stderr)):
                    tee.close_log()
                    if getattr(sys, name) is tee:  # else someone (pytest's capture) replaced it since
                        setattr(sys, name, original)
                entry.log_file.close()
            if entry.run is not None and not entry.finished:
                entry.run.write_result(None, summary=summary,
                                       duration_s=time.perf_counter() - entry.t0, argv=entry.argv)
        if entry.run is not None and entry.run.has_recording and sys.stderr.isatty():
            sys.stderr.write(f"recorded {entry.run.path} (watch it: artisg review {entry.run.path})\n")
