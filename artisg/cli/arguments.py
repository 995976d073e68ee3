"""Argument types of the ``artisg`` command: numbers inside their allowed range, refused while parsing.

A type refuses its value when the command line is parsed, so a bad number is one line and exit 2
before a scan, a build or a rendering starts (``--k=1e30`` used to build, then fail at the save).
"""

from __future__ import annotations

import argparse
import re
from typing import Callable

# Seeds: numpy takes any integer, but a seed is stored in memory files' JSON (int64) and printed.
SEED_MAX = 2**32 - 1
# Worker processes: more than any machine this runs on has cores.
WORKERS_MAX = 256
# Cases of an evaluation or rollout run: a week of a 2-core machine; a cluster run splits by --seed.
CASES_MAX = 100_000
# Frames per object for the top-k selection: a scan shows an object in at most a few hundred frames.
TOP_K_MAX = 1000
# Scan frames of a simulated walk (a 160-frame kitchen scan is the usual size; artisg.sim.scanner.MAX_FRAMES).
SCAN_FRAMES_MAX = 20_000
# Demonstration frame rates [Hz]: the simulated demonstrator renders at most this (artisg.sim.demonstrator).
DEMO_FPS_MAX = 120.0
# A demonstrated opening's duration [s], as artisg.sim.demonstrator.OPEN_DURATION_LIMITS_S (a test keeps them equal).
OPEN_DURATION_LIMITS_S = (0.3, 30.0)
# Case sets of `eval tracking --seed` (artisg.eval.tracking_suite.MAX_CASE_SET_SEED; a test keeps them equal).
TRACKING_CASE_SETS_MAX = 2**32 // 200 - 1
# Query results printed.
TOP_MAX = 10_000


# Plain decimal numbers only: int() and float() also take "1_0" (as 10), "nan", "inf" and other scripts' digits.
_INTEGER = re.compile(r"[+-]?[0-9]{1,40}")
_NUMBER = re.compile(r"[+-]?(?:[0-9]{1,40}(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]{1,4})?")


def _shown(text: str) -> str:
    return repr(text if len(text) <= 40 else text[:37] + "...")


def int_in(lo: int, hi: int) -> Callable[[str], int]:
    """An argparse type: a decimal integer in [lo, hi]."""

    def parse(text: str) -> int:
        if not (_INTEGER.fullmatch(text) and lo <= int(text) <= hi):
            raise argparse.ArgumentTypeError(f"must be an integer in {lo}..{hi}, got {_shown(text)}")
        return int(text)

    parse.__name__ = "integer"  # what argparse names in "invalid integer value"
    return parse


def float_in(lo: float, hi: float, *, lo_open: bool = False, unit: str = "") -> Callable[[str], float]:
    """An argparse type: a finite number in [lo, hi] ((lo, hi] with ``lo_open``), in ``unit``."""
    span = f"{'(' if lo_open else '['}{lo:g}, {hi:g}]{' ' + unit if unit else ''}"

    def parse(text: str) -> float:
        value = float(text) if _NUMBER.fullmatch(text) else float("nan")
        if not ((value > lo if lo_open else value >= lo) and value <= hi):  # NaN fails both
            raise argparse.ArgumentTypeError(f"must be a number in {span}, got {_shown(text)}")
        return value

    parse.__name__ = "number"
    return parse


seed = int_in(0, SEED_MAX)
workers = int_in(1, WORKERS_MAX)
