"""The ``artisg`` command: parse, call the library, print. Exit 0 ok, 1 task failed, 2 bad input."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Sequence

from artisg.errors import ArtisgError

EXIT_OK = 0
EXIT_TASK_FAILED = 1
EXIT_BAD_INPUT = 2


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line on stderr and exit code 2."""

    def error(self, message: str):
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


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


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)  # what run folders log as the command line
    try:
        return int(args.run(args) or EXIT_OK)
    except ArtisgError as exc:
        sys.stderr.write(f"artisg: error: {exc}\n")
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        sys.stderr.write("artisg: interrupted\n")
        return 130
    finally:
        from artisg.cli.run_record import close_runs

        close_runs()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
