"""The ``artisg`` command: parse, call the library, print. Exit codes and error lines: docs/cli.md."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import signal
import sys
import threading
import traceback
from typing import Sequence

from artisg.errors import ArtisgError, TaskFailedError

EXIT_OK = 0
EXIT_TASK_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_SIGNAL_BASE = 128  # stopped by signal N: exit 128 + N, as a shell reports a process killed by it
EXIT_BROKEN_PIPE = EXIT_SIGNAL_BASE + 13  # SIGPIPE's number: the reader of stdout went away (`| head -1`)
DEBUG_ENV = "ARTISG_DEBUG"
# An error line stays one readable line even when a value it quotes is a whole file.
MAX_MESSAGE_CHARS = 1000
# SIGINT, SIGTERM and SIGHUP all stop a command the way Ctrl-C does (SIGHUP is missing on Windows).
INTERRUPT_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name))
# The first signal starts the cleanup, the next is ignored so that it finishes; this one stops it at once.
FORCE_QUIT_SIGNALS = 3

# C0 controls, DEL, C1 controls, the Unicode line and paragraph separators, and lone surrogates (undecodable
# bytes of a file name): each would split, colour or garble an error line, or fail to encode.
_UNPRINTABLE = re.compile("[\x00-\x1f\x7f-\x9f\u2028\u2029\ud800-\udfff]")
_NAMED_ESCAPES = {"\n": "\\n", "\r": "\\r", "\t": "\\t"}


class Interrupted(KeyboardInterrupt):
    """SIGINT, SIGTERM or SIGHUP arrived while a command ran; a KeyboardInterrupt, so every cleanup runs.

    Attributes:
        signum: the signal's number; the command exits EXIT_SIGNAL_BASE + signum.
    """

    def __init__(self, signum: int):
        self.signum = int(signum)
        super().__init__(signal_name(signum))


def signal_name(signum: int) -> str:
    """ "SIGTERM" for 15; "signal 99" for a number this platform has no name for."""
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def _escape(ch: str) -> str:
    if not _UNPRINTABLE.match(ch):
        return ch
    if ch in _NAMED_ESCAPES:
        return _NAMED_ESCAPES[ch]
    return f"\\x{ord(ch):02x}" if ord(ch) < 0x100 else f"\\u{ord(ch):04x}"


def one_line(text: object, limit: int = MAX_MESSAGE_CHARS) -> str:
    """`text` as one safe terminal line: control characters escaped (\\n, \\x1b...), at most `limit`
    characters, then "... (N more characters)"."""
    text = str(text)
    pieces, width = [], 0
    for ch in text[:limit]:  # escaping never shortens: the first `limit` characters are all that can show
        piece = _escape(ch)
        if width + len(piece) > limit:
            break
        pieces.append(piece)
        width += len(piece)
    line = "".join(pieces)
    return line if len(pieces) == len(text) else f"{line}... ({len(text) - len(pieces)} more characters)"


def _say(line: str) -> None:
    """Write one line on stderr; a stderr that cannot be written is no reason for a traceback."""
    with contextlib.suppress(OSError, ValueError):
        sys.stderr.write(line + "\n")
        sys.stderr.flush()


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line on stderr and exit code 2, and that takes --debug
    (every subcommand's parser is one of these, so --debug is accepted after the verb too)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                          help=f"print the traceback of an error on stderr (also {DEBUG_ENV}=1)")

    def error(self, message: str):
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {one_line(message)} (see {self.prog} --help)\n")


def print_json(document: dict) -> None:
    """Print one JSON document on stdout."""
    sys.stdout.write(json.dumps(document, indent=2) + "\n")


def build_parser() -> argparse.ArgumentParser:
    from artisg.cli import (build_cmd, demo_cmd, estimate_cmd, eval_cmd, graph_cmd, memory_cmd, open_cmd, query_cmd,
                            refine_cmd, review_cmd, rollouts_cmd, scan_cmd, scene_cmd, track_cmd)

    parser = _Parser(prog="artisg", description=__doc__.split(":")[0] + ": functional scene graphs and a Franka executor.")
    parser.add_argument("--version", action="version", version=_version())
    parser.add_argument("--no-record", action="store_true", help="write no run folder or recording to logs/")
    parser.add_argument("--rerun-spawn", action="store_true", help="stream the recording to a Rerun viewer")
    verbs = parser.add_subparsers(dest="verb", metavar="COMMAND", parser_class=_Parser)
    verbs.required = True
    scene_cmd.add_parser(verbs)
    scan_cmd.add_parser(verbs)
    build_cmd.add_parser(verbs)
    graph_cmd.add_parser(verbs)
    query_cmd.add_parser(verbs)
    demo_cmd.add_parser(verbs)
    track_cmd.add_parser(verbs)
    estimate_cmd.add_parser(verbs)
    refine_cmd.add_parser(verbs)
    memory_cmd.add_parser(verbs)
    open_cmd.add_parser(verbs)
    rollouts_cmd.add_parser(verbs)
    eval_cmd.add_parser(verbs)
    review_cmd.add_parser(verbs)
    return parser


def _version() -> str:
    from artisg import __version__

    return f"artisg {__version__}"


def debug_requested(argv: Sequence[str]) -> bool:
    """--debug on the command line (before a "--"), or ARTISG_DEBUG set to anything but "" or "0"."""
    options = list(argv)[:list(argv).index("--")] if "--" in argv else argv
    return "--debug" in options or os.environ.get(DEBUG_ENV, "") not in ("", "0")


def main(argv: Sequence[str] | None = None) -> int:
    """Run one ``artisg`` command line and return its exit code (docs/cli.md, "Exit codes and errors").

    argparse's --help, --version and usage errors raise SystemExit, as argparse does.
    """
    argv = [str(a) for a in (sys.argv[1:] if argv is None else argv)]
    debug = debug_requested(argv)
    with _signals_interrupt():
        try:
            try:
                code = _run(argv, debug)
            except SystemExit:  # --help, --version, a usage error: what they printed must reach stdout
                code = _flush_stdout(None)
                if code is not None:
                    raise SystemExit(code) from None
                raise
            return _flush_stdout(code)
        except KeyboardInterrupt as exc:  # arrived while the output was flushed or the runs closed
            return _interrupted(exc)
        except Exception as exc:  # a bug while the runs were closed
            return _internal_error(exc, argv, debug)


class _WatchedOutput:
    """sys.stdout while a command runs: the same stream, noting the error when a write or flush to it fails,
    so that a full disk or a closed pipe on stdout is told apart from an OSError of the command's own."""

    def __init__(self, stream):
        self.stream = stream
        self.failure: OSError | None = None

    def _call(self, method, *args):
        try:
            return getattr(self.stream, method)(*args)
        except OSError as exc:
            self.failure = exc
            raise

    def write(self, text: str) -> int:
        return self._call("write", text)

    def writelines(self, lines) -> None:
        return self._call("writelines", lines)

    def flush(self) -> None:
        return self._call("flush")

    def __getattr__(self, name):  # fileno, isatty, encoding, buffer... of the stream
        return getattr(self.stream, name)


def _run(argv: list[str], debug: bool) -> int:
    """Parse and run the command; every error becomes its exit code and (at most) one line on stderr."""
    from artisg.cli.run_record import NO_RESULT_SUMMARY, close_runs

    summary = NO_RESULT_SUMMARY
    out = sys.stdout = _WatchedOutput(sys.stdout)
    try:
        args = build_parser().parse_args(argv)
        args.argv = argv  # what run folders log as the command line
        debug = debug or getattr(args, "debug", False)
        code = int(args.run(args) or EXIT_OK)
        return code if out.failure is None else _output_refused(out.failure, code)
    except SystemExit:  # argparse's --help, --version, usage errors; argparse ignores a failed write to stdout
        if out.failure is not None:
            raise SystemExit(_output_refused(out.failure)) from None
        raise
    except ArtisgError as exc:
        if debug:
            traceback.print_exception(exc)
        failed = isinstance(exc, TaskFailedError)  # valid input, a task that could not be done: exit 1
        _say(f"artisg: {'failed' if failed else 'error'}: {one_line(exc)}")
        summary = f"no result: {'failed' if failed else 'error'}: {one_line(exc)}"
        return EXIT_TASK_FAILED if failed else EXIT_BAD_INPUT
    except KeyboardInterrupt as exc:
        summary = f"no result: interrupted ({signal_name(getattr(exc, 'signum', signal.SIGINT))})"
        return _interrupted(exc)
    except OSError as exc:
        if exc is out.failure:
            return _output_refused(exc)
        summary = f"no result: internal error: {type(exc).__name__}"
        return _internal_error(exc, argv, debug)
    except Exception as exc:  # a bug, not bad input: one line, the traceback kept for the report
        interrupt = _interrupt_behind(exc)
        if interrupt is not None:  # a signal inside an extension's import comes back as its ImportError
            summary = f"no result: interrupted ({signal_name(getattr(interrupt, 'signum', signal.SIGINT))})"
            return _interrupted(interrupt)
        summary = f"no result: internal error: {type(exc).__name__}"
        return _internal_error(exc, argv, debug)
    finally:
        try:
            close_runs(summary)
        finally:
            if sys.stdout is out:
                sys.stdout = out.stream


def _interrupt_behind(exc: BaseException) -> KeyboardInterrupt | None:
    """The KeyboardInterrupt among ``exc``'s causes and contexts (pybind11 turns one raised while an extension
    module initialises into ImportError("initialization failed") from it), or None."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None


def _interrupted(exc: BaseException) -> int:
    signum = getattr(exc, "signum", signal.SIGINT)  # a bare KeyboardInterrupt is Python's own SIGINT
    _say(f"artisg: interrupted ({signal_name(signum)})")
    return EXIT_SIGNAL_BASE + int(signum)


def _internal_error(exc: Exception, argv: list[str], debug: bool) -> int:
    """Report a bug: one line on stderr naming where the traceback went (stderr itself with --debug)."""
    from artisg.cli.run_record import write_error_report

    line = f"artisg: internal error: {one_line(f'{type(exc).__name__}: {exc}' if str(exc) else type(exc).__name__)}"
    if debug:
        traceback.print_exception(exc)
        _say(line)
        return EXIT_TASK_FAILED
    report = (f"$ artisg {' '.join(argv)}\n{_version_or_unknown()}, Python {sys.version.split()[0]} on {sys.platform}"
              f"\n\n{''.join(traceback.format_exception(exc))}")
    try:
        path = write_error_report(report)
    except Exception as failure:  # noqa: BLE001 - the line must still come out
        _say(f"{line} (no traceback saved: {one_line(failure, MAX_MESSAGE_CHARS // 4)}; rerun with --debug)")
    else:
        _say(f"{line} (details: {one_line(path, MAX_MESSAGE_CHARS // 4)})")
    return EXIT_TASK_FAILED


def _version_or_unknown() -> str:
    try:
        return _version()
    except Exception:  # noqa: BLE001 - a broken install must not hide the error being reported
        return "artisg (version unknown)"


def _flush_stdout(code: int | None) -> int | None:
    """Flush stdout now, so that a full disk or a closed pipe is an exit code here rather than a traceback
    that Python prints at shutdown; `code`, else what _output_refused says."""
    try:
        sys.stdout.flush()
    except (OSError, ValueError) as exc:
        return _output_refused(exc, code)
    return code


def _output_refused(exc: BaseException, code: int | None = None) -> int:
    """Stdout refused the output. A closed pipe (`| head -1`): no line, EXIT_BROKEN_PIPE. Anything else (a full
    disk): one line, and exit 1 unless the command had already failed with its own code."""
    if isinstance(exc, BrokenPipeError):
        return _silence_stdout(EXIT_BROKEN_PIPE)
    why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
    _say(f"artisg: error: cannot write the output to stdout: {one_line(why)}")
    return _silence_stdout(code or EXIT_TASK_FAILED)


def _silence_stdout(code: int) -> int:
    """Point stdout at the null device, so that what is still buffered cannot fail again at exit."""
    with contextlib.suppress(OSError, ValueError, AttributeError):
        fd = sys.stdout.fileno()
        null = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(null, fd)
        finally:
            os.close(null)
    with contextlib.suppress(OSError, ValueError):
        sys.stdout.flush()
    return code


@contextlib.contextmanager
def _signals_interrupt():
    """While the command runs, the first SIGINT, SIGTERM or SIGHUP raises Interrupted in the main thread, so
    that every `finally` and `except BaseException` cleanup runs; the next ones are ignored until that cleanup
    is done, and the FORCE_QUIT_SIGNALS-th exits at once, without cleanup. The old handlers come back after."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received: list[int] = []

    def handler(signum, frame):
        received.append(signum)
        if len(received) == 1:
            raise Interrupted(signum)
        if len(received) >= FORCE_QUIT_SIGNALS:
            _say(f"artisg: interrupted ({signal_name(signum)}), cleanup abandoned")
            os._exit(EXIT_SIGNAL_BASE + signum)

    previous = {}
    try:
        for signum in INTERRUPT_SIGNALS:
            previous[signum] = signal.signal(signum, handler)
        yield
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old if old is not None else signal.SIG_DFL)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
