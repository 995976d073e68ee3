"""``artisg review [RUN_DIR] [--list]``: open a run's Rerun recording in the viewer, or list the runs in logs/."""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

from artisg.errors import InputError


def add_parser(verbs) -> None:
    p = verbs.add_parser("review", help="open a run's recording in the Rerun viewer; --list lists the runs",
                         description="Open the recording of RUN_DIR (default: the newest run with one) in the "
                                     "Rerun viewer, or print the command that opens it when there is no display. "
                                     "Runs live in $ARTISG_LOGS or ./logs (docs/recording.md).")
    p.add_argument("run_dir", nargs="?", metavar="RUN_DIR",
                   help="a run folder (logs/scan-20261212-181530), its name, or its recording.rrd")
    p.add_argument("--list", action="store_true", help="list the runs, newest first: command, time, size, result")
    p.add_argument("--print", action="store_true", help="print the viewer command instead of starting the viewer")
    p.add_argument("--json", action="store_true", help="with --list: print one JSON document")
    p.set_defaults(run=_review)


def has_display() -> bool:
    """A viewer window can open: an X11/Wayland display, or macOS/Windows."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) or sys.platform in ("darwin", "win32")


def viewer_executable() -> str | None:
    """The `rerun` viewer executable: on PATH, or beside this Python (a virtual environment's bin/)."""
    found = shutil.which("rerun")
    if found:
        return found
    beside = Path(sys.executable).parent / "rerun"
    return str(beside) if beside.is_file() else None


def resolve_run(run_dir: str | None):
    """The RunDir RUN_DIR names (a folder, a folder name under the logs folder, or a recording.rrd), or the newest.

    Raises:
        InputError: it does not exist, is not a run folder, or has no recording.
    """
    from artisg.recording.run_dir import RECORDING_FILE, RunDir, latest_run, logs_root

    if run_dir is None:
        return latest_run()
    path = Path(run_dir)
    if path.name == RECORDING_FILE and path.is_file():
        path = path.parent
    if not path.exists() and (logs_root() / run_dir).is_dir():
        path = logs_root() / run_dir
    if not path.exists():
        raise InputError(f"run folder {run_dir} does not exist (list runs with 'artisg review --list')")
    run = RunDir.open(path)
    if not run.has_recording:
        raise InputError(f"{run.path} has no {RECORDING_FILE} (recorded with --no-record or --rerun-spawn?)")
    return run


def _size(n: int) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000.0
    return ""


def run_rows(runs) -> list[dict]:
    rows = []
    for run in runs:
        doc = run.read_result() or {}
        rows.append({"run": str(run.path), "command": run.command, "started": run.started.isoformat(sep=" "),
                     "size_bytes": run.size_bytes(), "recording": run.has_recording,
                     "summary": doc.get("summary") or ("(running or interrupted)" if not doc else "")})
    return rows


def _review(args) -> int:
    from artisg.cli.main import print_json
    from artisg.recording.run_dir import list_runs, logs_root

    if args.list:
        if args.run_dir is not None:
            raise InputError("--list takes no RUN_DIR")
        rows = run_rows(list_runs())
        if args.json:
            print_json({"logs": str(logs_root()), "runs": rows})
            return 0
        if not rows:
            print(f"no runs in {logs_root()}")
            return 0
        width = max(len(Path(r["run"]).name) for r in rows)
        for r in rows:
            rec = "" if r["recording"] else "  (no recording)"
            print(f"{Path(r['run']).name:{width}s}  {r['command']:10s} {r['started']}  {_size(r['size_bytes']):>9s}  "
                  f"{r['summary']}{rec}")
        return 0
    run = resolve_run(args.run_dir)
    exe = viewer_executable()
    command = f"{shlex.quote(exe) if exe else 'rerun'} {shlex.quote(str(run.recording_path.resolve()))}"
    if args.print or not has_display() or exe is None:
        if not args.print:
            why = "no display" if exe is not None else "no 'rerun' executable found (pip install rerun-sdk)"
            sys.stderr.write(f"{why}: open the recording with this command where a display is:\n")
        print(command)
        return 0
    subprocess.Popen([exe, str(run.recording_path.resolve())], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                     stderr=subprocess.DEVNULL, start_new_session=True)
    print(f"opened {run.recording_path} in the Rerun viewer ({run.command}, {run.started.isoformat(sep=' ')})")
    return 0
