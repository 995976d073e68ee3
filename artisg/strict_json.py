"""Strict JSON for files read from outside: one parser with the refusals every reader shares, and `brief`."""

from __future__ import annotations

import json
import math
import reprlib
import sys

# int() of a long digit string is quadratic and Python refuses past 4300 digits; no format needs more than a few.
MAX_INT_DIGITS = 1000
# The int64 range, for formats whose integers go into numpy or C (the memory store).
INT64_MAX = 2**63 - 1
# Message excerpts of a bad value [characters].
BRIEF_CHARS = 80
# Integers wider than this [bits] are described by their size: their repr is long, and past 4300 digits refused.
_BRIEF_INT_BITS = 64


class JSONRefused(ValueError):
    """A JSON text that `loads_strict` refuses; the message says what was wrong, in one short line.

    Not an ArtisgError: each reader turns it into its own error class, naming its file.
    """


def brief(value, limit: int = BRIEF_CHARS) -> str:
    """A short, one-line description of any value for a message: its repr cut to at most ``limit`` characters
    (ending in "..." when cut); a long list or dict is described by its size, a huge integer by its bits."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > _BRIEF_INT_BITS:
        return f"an integer of {value.bit_length()} bits"
    if isinstance(value, str):
        text = repr(value[: limit + 1])  # never the repr of a megabyte string
    else:
        try:
            text = reprlib.repr(value)  # depth- and length-limited
        except Exception:  # e.g. a huge integer inside a list: repr refuses past 4300 digits
            text = f"a {type(value).__name__}"
        if "\n" in text:  # e.g. a numpy array's repr
            text = " ".join(text.split())
    if len(text) <= limit:
        return text
    if isinstance(value, (list, dict)):
        return f"a {type(value).__name__} of {len(value)} items"
    return text[: limit - 3] + "..."


def loads_strict(raw: bytes | str, *, max_depth: int, max_int_digits: int = MAX_INT_DIGITS, int64: bool = False,
                 allow_nan: bool = False, allow_duplicate_keys: bool = False, allow_lone_surrogates: bool = False,
                 what: str = "JSON"):
    """The JSON document in ``raw`` (UTF-8 bytes, or text), refusing what a file read from outside must not hold.

    Always refused: bytes that are not UTF-8, invalid JSON, arrays and objects nested deeper than ``max_depth``
    levels (the outermost is level 1), integers of more than ``max_int_digits`` digits.
    Refused unless allowed (a reader whose own checks name the field may let them through): NaN, Infinity and
    numbers beyond a 64-bit float (``allow_nan``), a key given twice in one object (``allow_duplicate_keys``;
    json keeps the last), strings and keys that are not valid Unicode, lone surrogates that cannot be printed
    or encoded (``allow_lone_surrogates``).
    Refused when asked: integers outside int64 (``int64``).

    Raises:
        JSONRefused: one short line saying what was wrong; ``what`` names the text in it ("JSON").
    """
    if isinstance(raw, (bytes, bytearray)):
        try:
            raw = bytes(raw).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise JSONRefused(f"not valid {what}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset "
                              f"{exc.start})") from None
    hooks = {"parse_int": lambda text: _integer(text, max_int_digits, int64)}
    if not allow_nan:
        hooks.update(parse_constant=_refuse_constant, parse_float=_finite_float)
    if not allow_duplicate_keys:
        hooks["object_pairs_hook"] = _unique_object
    try:
        doc = json.loads(raw, **hooks)
    except RecursionError:
        raise JSONRefused(f"{what} nested deeper than {max_depth} levels") from None
    except json.JSONDecodeError as exc:
        raise JSONRefused(f"not valid {what}: {exc.msg} at line {exc.lineno} column {exc.colno}") from None
    _check_tree(doc, max_depth, allow_lone_surrogates, what)
    return doc


def _integer(text: str, max_digits: int, int64: bool) -> int:
    digits = len(text) - text.startswith("-")
    if int64 and (digits > len(str(INT64_MAX)) or abs(int(text)) > INT64_MAX):
        raise JSONRefused(f"the integer {brief(text)}: integers are allowed up to {INT64_MAX} in size")
    if digits > max_digits:
        raise JSONRefused(f"an integer of {digits} digits; at most {max_digits} are allowed")
    try:
        return int(text)
    except ValueError:  # max_digits above Python's own limit (sys.get_int_max_str_digits)
        raise JSONRefused(f"an integer of {digits} digits; Python converts at most "
                          f"{sys.get_int_max_str_digits()}") from None


def _refuse_constant(name: str):
    raise JSONRefused(f"{name} is not allowed; numbers must be finite")


def _finite_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise JSONRefused(f"the number {brief(text)} is beyond a 64-bit float; numbers must be finite")
    return value


def _unique_object(pairs: list[tuple[str, object]]) -> dict:
    obj = {}
    for key, value in pairs:
        if key in obj:
            raise JSONRefused(f"duplicate key {brief(key)} in one JSON object")
        obj[key] = value
    return obj


def _check_tree(doc, max_depth: int, allow_lone_surrogates: bool, what: str) -> None:
    """Refuse nesting deeper than ``max_depth`` and lone surrogates; iterative, so it cannot overflow the stack
    (json.loads itself only stops near Python's recursion limit)."""
    stack = [(doc, 1)]
    while stack:
        value, depth = stack.pop()
        if isinstance(value, str):
            if not allow_lone_surrogates and not value.isascii():
                try:
                    value.encode("utf-8")
                except UnicodeEncodeError:
                    raise JSONRefused(f"the string {brief(value)} is not valid Unicode (a lone surrogate)") from None
        elif isinstance(value, (dict, list)):
            if depth > max_depth:
                raise JSONRefused(f"{what} nested deeper than {max_depth} levels")
            children = [*value.keys(), *value.values()] if isinstance(value, dict) else value
            stack.extend((child, depth + 1) for child in children)
