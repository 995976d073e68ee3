"""Track files: demonstrated tip positions (and optional xyzw quaternions) as whitespace-separated text rows."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from artisg.articulation.estimator import MAX_COORDINATE, MIN_TRACK_EXTENT, estimate_articulation, track_extent
from artisg.errors import InputError
from artisg.memory.articulation import QUAT_NORM_TOL
from artisg.strict_json import brief

# A track needs at least this many poses to define a line or a circle.
MIN_TRACK_POSES = 3
# Columns of a row: x y z [m], then optionally qx qy qz qw (artisg.transforms order).
POSITION_COLUMNS = 3
POSE_COLUMNS = 7
# Largest file read [bytes]: half an hour of 9-column rows at 100 Hz (the real tracks are under 40 kB).
MAX_TRACK_BYTES = 16 * 2**20
# Characters of a line or field quoted in an error message, escaped (a hostile line can be 100 MB).
EXCERPT_CHARS = 80
# A value as track writers print it: plain decimal or scientific notation in ASCII digits. float() also
# takes "1_0" (as 10), "nan", "inf", "infinity" and non-ASCII digits, none of which a track holds.
_NUMBER = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
# Fields are separated by ASCII blanks only: str.split() would also split on Unicode spaces.
_BLANKS = " \t\r\f\v"
_FIELD_SEPARATOR = re.compile(f"[{_BLANKS}]+")
_ROW = re.compile(f"{_NUMBER.pattern}(?:[{_BLANKS}]+{_NUMBER.pattern})*")


def load_track(path) -> tuple[np.ndarray, np.ndarray | None]:
    """Read a track file.

    Format: UTF-8 text (at most MAX_TRACK_BYTES), one pose per line, ``x y z`` [m] or
    ``x y z qx qy qz qw`` (unit quaternion, scalar last); further columns are ignored (so the
    marker tracks' ``w h`` columns are skipped) but must be numbers too. A number is plain
    decimal or scientific notation (``-0.25``, ``1.5e-3``); ``nan``, ``inf``, hex and ``1_0``
    are refused. Coordinates lie within +-MAX_COORDINATE m (the estimator's bound). Text after ``#`` and blank lines
    are skipped. Whether the file carries quaternions is decided by its first pose row having
    at least 7 columns; then every row must.

    Returns:
        positions: shape (N, 3) [m], N >= 3, finite, spanning at least MIN_TRACK_EXTENT.
        quaternions: shape (N, 4) xyzw, normalised, or None for a position-only track.

    Raises:
        InputError: missing, unreadable, oversized, binary or non-UTF-8 file, a value that
            is not a plain number, a coordinate beyond MAX_COORDINATE, a row with fewer than 3
            (or, in a 6-DoF file, 7) columns, a quaternion whose norm differs from 1 by more
            than QUAT_NORM_TOL, fewer than 3 poses, or a track that does not move. The
            message is one line; it names the file and, where one is at fault, the line, and
            quotes at most EXCERPT_CHARS escaped characters of it.
    """
    p = Path(path)
    name = _display(p)
    data, linenos = _parse_rows(_read_text(p, name), name)
    _check_values(data, linenos, name)
    positions = data[:, :3].copy()
    extent = track_extent(positions)
    if extent < MIN_TRACK_EXTENT:
        raise InputError(f"{name}: the track does not move: its extent is {extent:.3g} m (< {MIN_TRACK_EXTENT} m)")
    if data.shape[1] == POSITION_COLUMNS:
        return positions, None
    quats = data[:, 3:7]
    return positions, quats / np.linalg.norm(quats, axis=1, keepdims=True)


def estimate_track_file(path, options=None):
    """load_track, then estimate_articulation with `options` (EstimatorOptions or None): the ``artisg estimate`` verb.

    Returns:
        ArticulationEstimate.

    Raises:
        InputError: as load_track, or the estimator refuses the track (e.g. too few distinct
            poses); every message names the file.
    """
    positions, quaternions = load_track(path)
    try:
        return estimate_articulation(positions, quaternions, options=options)
    except InputError as exc:
        raise InputError(f"{_display(Path(path))}: {exc}") from exc


def _display(p: Path) -> str:
    """The path as one printable line (a file name may hold a newline)."""
    s = str(p)
    return s if s.isprintable() else ascii(s)


def _read_text(p: Path, name: str) -> str:
    """The file's text; InputError if it is missing, unreadable, over MAX_TRACK_BYTES, binary or not UTF-8."""
    try:
        if not p.is_file():
            raise InputError(f"{name}: track file not found" + (" (it is a directory)" if p.is_dir() else ""))
        with p.open("rb") as fh:
            raw = fh.read(MAX_TRACK_BYTES + 1)
    except OSError as exc:
        raise InputError(f"{name}: cannot read track file: {exc.strerror or type(exc).__name__}") from exc
    if len(raw) > MAX_TRACK_BYTES:
        raise InputError(f"{name}: track file larger than {MAX_TRACK_BYTES // 2**20} MiB; is it a track?")
    nul = raw.find(b"\0")
    if nul >= 0:
        raise InputError(f"{name}: binary file (NUL byte at offset {nul}); a track file is text rows 'x y z ...'")
    try:
        return raw.decode("utf-8-sig")  # a byte-order mark, as some editors write, is not a value
    except UnicodeDecodeError as exc:
        raise InputError(f"{name}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start}); "
                         "a track file is text rows 'x y z ...'") from None


def _parse_rows(text: str, name: str) -> tuple[np.ndarray, np.ndarray]:
    """The pose rows of a track file's text: (N, 3 or 7) values and (N,) their 1-based line numbers.

    InputError, naming `name` and the line, for a value that is not a plain number, too few
    columns, or fewer than MIN_TRACK_POSES rows.
    """
    rows: list[list[float]] = []
    linenos: list[int] = []
    width = None  # POSITION_COLUMNS or POSE_COLUMNS, fixed by the first row
    for lineno, line in enumerate(text.split("\n"), start=1):
        body = line.split("#", 1)[0].strip(_BLANKS)
        if not body:
            continue
        if not _ROW.fullmatch(body):
            bad = next(f for f in _FIELD_SEPARATOR.split(body) if not _NUMBER.fullmatch(f))
            raise InputError(f"{name}:{lineno}: {brief(bad, EXCERPT_CHARS)} is not a plain decimal number "
                             "(allowed: e.g. 0.25, -1.5e-3; no nan, inf, hex or '_')")
        fields = body.split()  # the separators are ASCII blanks (_ROW)
        if len(fields) < POSITION_COLUMNS:
            raise InputError(f"{name}:{lineno}: {len(fields)} columns, need at least 3 (x y z)")
        if width is None:
            width = POSE_COLUMNS if len(fields) >= POSE_COLUMNS else POSITION_COLUMNS
        elif len(fields) < width:
            raise InputError(
                f"{name}:{lineno}: {len(fields)} columns, but line {linenos[0]} has a quaternion: "
                f"every row needs {POSE_COLUMNS} (x y z qx qy qz qw)"
            )
        rows.append(list(map(float, fields[:width])))
        linenos.append(lineno)
    if len(rows) < MIN_TRACK_POSES:
        raise InputError(f"{name}: {len(rows)} pose rows, a track needs at least {MIN_TRACK_POSES}")
    return np.asarray(rows, dtype=float), np.asarray(linenos)


def _check_values(data: np.ndarray, linenos: np.ndarray, name: str) -> None:
    """InputError, naming the first bad line, for a coordinate beyond MAX_COORDINATE or a non-unit quaternion.

    data: (N, 3 or 7) rows of _parse_rows; linenos: (N,) their line numbers.
    """
    far = ~(np.abs(data[:, :3]) <= MAX_COORDINATE)  # a plain number can still overflow to inf ("1e999")
    if far.any():
        i, k = np.argwhere(far)[0]
        raise InputError(f"{name}:{linenos[i]}: coordinate {data[i, k]:.6g} beyond +-{MAX_COORDINATE:g} m "
                         "(a track is in metres, room scale)")
    if data.shape[1] == POSE_COLUMNS:
        qn = np.hypot.reduce(data[:, 3:7], axis=1)  # no overflow for huge components
        bad = ~(np.abs(qn - 1.0) <= QUAT_NORM_TOL)
        if bad.any():
            i = int(np.argmax(bad))
            raise InputError(f"{name}:{linenos[i]}: quaternion (qx qy qz qw) has norm {qn[i]:.6g}, "
                             f"must be 1 within {QUAT_NORM_TOL}")
