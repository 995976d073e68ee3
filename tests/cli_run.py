"""A command line's exit code, whether main() returns it or argparse raises SystemExit with it (usage errors)."""

from artisg.cli.main import main


def exit_code(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code
