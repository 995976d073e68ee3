"""The run folder: ``logs/<command>-<YYYYmmdd-HHMMSS>[-N]/`` with a recording, the result document and a text log.

Layout (documented in docs/recording.md)::

    logs/                      $ARTISG_LOGS, else ./logs
      scan-20261212-181530/    one folder per command run; "-2", "-3"... when two start in the same second
        recording.rrd          the Rerun recording (absent with --no-record or --rerun-spawn)
        result.json            {"command", "argv", "started", "duration_s", "summary", "result"}, written atomically
        log.txt                what the command printed on stdout and stderr (progress bars reduced to lines)
"""

from __future__ import annotations

import json
import os
import re
import sys
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

from artisg.atomic import atomic_write_bytes
from artisg.errors import InputError

LOGS_ENV = "ARTISG_LOGS"
RECORDING_FILE = "recording.rrd"
RESULT_FILE = "result.json"
LOG_FILE = "log.txt"
STAMP_FORMAT = "%Y%m%d-%H%M%S"
COMMAND_PATTERN = re.compile(r"^[a-z][a-z0-9_]*(?:-[a-z][a-z0-9_]*)*$")
RUN_NAME_PATTERN = re.compile(r"^(?P<command>[a-z][a-z0-9_-]*?)-(?P<stamp>\d{8}-\d{6})(?:-(?P<n>\d+))?$")
MAX_SAME_SECOND = 1000  # runs of one command started within one second


def logs_root(root: str | os.PathLike | None = None) -> Path:
    """The logs folder: `root`, else $ARTISG_LOGS, else ./logs (relative to the current directory)."""
    if root is not None:
        return Path(root)
    return Path(os.environ.get(LOGS_ENV) or "logs")


def _jsonable(value):
    """Plain JSON types for numpy scalars/arrays and paths inside a result document."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and value != value:  # NaN
        return None
    if hasattr(value, "tolist"):
        return _jsonable(value.tolist())
    if isinstance(value, Path):
        return str(value)
    return value


@dataclass(frozen=True)
class RunDir:
    """One command run's folder under the logs folder.

    Attributes:
        path: the folder, e.g. logs/scan-20261212-181530.
        command: the command that made it, e.g. "scan" or "eval-graph".
        started: when the run started (local time, second resolution).
        index: 1 for the first run of `command` in that second, then 2, 3...
    """

    path: Path
    command: str
    started: datetime
    index: int = 1

    @classmethod
    def create(cls, command: str, root: str | os.PathLike | None = None, now: datetime | None = None) -> "RunDir":
        """Make a new run folder for `command` under `logs_root(root)` (created if missing).

        Raises:
            InputError: `command` is not a plain lower-case name, or the logs folder cannot be made.
        """
        if not COMMAND_PATTERN.match(command or ""):
            raise InputError(f"run command name {command!r} must be lower-case words joined by '-', e.g. 'scan'")
        base = logs_root(root)
        try:
            base.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(f"cannot create the logs folder {base} ({exc.strerror}); set ${LOGS_ENV}") from None
        started = (now or datetime.now()).replace(microsecond=0)
        stem = f"{command}-{started.strftime(STAMP_FORMAT)}"
        for n in range(1, MAX_SAME_SECOND + 1):
            path = base / (stem if n == 1 else f"{stem}-{n}")
            try:
                path.mkdir()
            except FileExistsError:
                continue
            return cls(path, command, started, n)
        raise InputError(f"{MAX_SAME_SECOND} runs named {stem} already exist in {base}")

    @classmethod
    def open(cls, path: str | os.PathLike) -> "RunDir":
        """An existing run folder.

        Raises:
            InputError: `path` is not a folder, or its name is not <command>-<YYYYmmdd-HHMMSS>[-N].
        """
        path = Path(path)
        if not path.is_dir():
            raise InputError(f"run folder {path} does not exist (list runs with 'artisg review --list')")
        m = RUN_NAME_PATTERN.match(path.name)
        if m is None:
            raise InputError(f"{path} is not a run folder: its name must be <command>-<YYYYmmdd-HHMMSS>[-N], "
                             f"e.g. scan-20261212-181530")
        started = datetime.strptime(m["stamp"], STAMP_FORMAT)
        return cls(path, m["command"], started, int(m["n"] or 1))

    @property
    def recording_path(self) -> Path:
        return self.path / RECORDING_FILE

    @property
    def result_path(self) -> Path:
        return self.path / RESULT_FILE

    @property
    def log_path(self) -> Path:
        return self.path / LOG_FILE

    @property
    def has_recording(self) -> bool:
        return self.recording_path.is_file()

    def write_result(self, result: dict | None, *, summary: str = "", argv: list[str] | None = None,
                     duration_s: float | None = None) -> Path:
        """Write result.json atomically: the command, its argv, start time, duration, a one-line summary, `result`."""
        doc = {"command": self.command, "argv": list(sys.argv[1:] if argv is None else argv),
               "started": self.started.isoformat(), "duration_s": None if duration_s is None else round(duration_s, 3),
               "summary": summary, "result": _jsonable(result)}
        return atomic_write_bytes(self.result_path, (json.dumps(doc, indent=2) + "\n").encode())

    def read_result(self) -> dict | None:
        """result.json as a dict, or None when it is missing or unreadable (a run that was interrupted)."""
        try:
            doc = json.loads(self.result_path.read_text())
        except (OSError, ValueError):
            return None
        return doc if isinstance(doc, dict) else None

    def size_bytes(self) -> int:
        """Total size of the files in the folder [bytes]."""
        return sum(p.stat().st_size for p in self.path.iterdir() if p.is_file())

    def _order(self) -> tuple:
        return (self.started, self.index, self.path.name)


def list_runs(root: str | os.PathLike | None = None, command: str | None = None) -> list[RunDir]:
    """The run folders under `logs_root(root)`, newest first (optionally of one command); [] when there are none."""
    base = logs_root(root)
    if not base.is_dir():
        return []
    runs = []
    for p in base.iterdir():
        if p.is_dir() and RUN_NAME_PATTERN.match(p.name):
            run = RunDir.open(p)
            if command is None or run.command == command:
                runs.append(run)
    return sorted(runs, key=RunDir._order, reverse=True)


def latest_run(root: str | os.PathLike | None = None, *, with_recording: bool = True) -> RunDir:
    """The newest run (that has a recording, by default).

    Raises:
        InputError: there is none.
    """
    for run in list_runs(root):
        if run.has_recording or not with_recording:
            return run
    raise InputError(f"no run with a recording under {logs_root(root)}; run a command such as "
                     f"'artisg scan drawer --out scan' first (set ${LOGS_ENV} to look elsewhere)")


class TextLogTee:
    """A text stream that writes to `stream` and, line by line, to a log file.

    Progress bars redraw a line with carriage returns: only the text after a line's last
    '\\r' reaches the log.
    """

    def __init__(self, stream, log_file):
        self._stream = stream
        self._log = log_file
        self._partial = ""

    def write(self, text: str) -> int:
        n = self._stream.write(text)
        self._partial += text
        if "\n" in self._partial:
            *lines, self._partial = self._partial.split("\n")
            self._log.write("".join(line.rsplit("\r", 1)[-1] + "\n" for line in lines))
        return n if n is not None else len(text)

    def flush(self) -> None:
        self._stream.flush()
        self._log.flush()

    def close_log(self) -> None:
        if self._partial:
            self._log.write(self._partial.rsplit("\r", 1)[-1] + "\n")
            self._partial = ""
        self._log.flush()

    def isatty(self) -> bool:
        return self._stream.isatty()

    def __getattr__(self, name):  # encoding, fileno, ... of the wrapped stream
        return getattr(self._stream, name)
