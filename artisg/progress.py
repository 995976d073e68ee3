"""A minimal progress bar on stderr for long work (scans, builds, evaluations, rollouts)."""

from __future__ import annotations

import sys
import time
from typing import Iterable, Iterator, TypeVar

T = TypeVar("T")
BAR_WIDTH = 28
MIN_REDRAW_S = 0.1


def progress(items: Iterable[T], total: int | None = None, label: str = "", enabled: bool = True,
             stream=None) -> Iterator[T]:
    """Yield ``items`` while drawing ``label [#####   ] i/total  elapsed  eta`` on stderr.

    Draws nothing when ``enabled`` is False (e.g. ``--json`` runs or ``--quiet``). Only
    redraws in place on a terminal; elsewhere prints a line at 0 %, every 25 % and 100 %.
    """
    stream = stream or sys.stderr
    if total is None:
        try:
            total = len(items)  # type: ignore[arg-type]
        except TypeError:
            total = None
    if not enabled:
        yield from items
        return
    tty = stream.isatty()
    start = time.monotonic()
    last_draw = -1.0
    next_quarter = 0
    i = 0

    def draw(final=False):
        elapsed = time.monotonic() - start
        if total:
            frac = min(i / total, 1.0)
            filled = int(BAR_WIDTH * frac)
            eta = elapsed / i * (total - i) if i else 0.0
            text = f"{label} [{'#' * filled}{' ' * (BAR_WIDTH - filled)}] {i}/{total} {elapsed:5.1f}s eta {eta:5.1f}s"
        else:
            text = f"{label} {i} {elapsed:5.1f}s"
        if tty:
            stream.write("\r" + text + ("\n" if final else ""))
        else:
            stream.write(text + "\n")
        stream.flush()

    for item in items:
        yield item
        i += 1
        now = time.monotonic()
        if tty and now - last_draw >= MIN_REDRAW_S:
            draw()
            last_draw = now
        elif not tty and total and i / total * 4 >= next_quarter + 1:
            next_quarter = int(i / total * 4)
            if i < total:
                draw()
    draw(final=True)
