"""Border checks for numeric settings in config dataclasses, with one message format."""

from __future__ import annotations

import math

from artisg.errors import InputError


def check_number(owner: str, name: str, value, *, finite: bool = True, positive: bool = False) -> float:
    """Return ``value`` if it is a real number (not a bool) that is >= 0 (> 0 if ``positive``)
    and, if ``finite``, not inf; NaN is never allowed. Raises InputError naming ``owner.name``."""
    ok = not isinstance(value, bool) and isinstance(value, (int, float)) and not math.isnan(value)
    ok = ok and (value > 0 if positive else value >= 0) and (math.isfinite(value) or not finite)
    if not ok:
        kind = "a finite number" if finite else "a number"
        raise InputError(f"{owner}.{name} must be {kind} {'>' if positive else '>='} 0, got {value!r}")
    return value
