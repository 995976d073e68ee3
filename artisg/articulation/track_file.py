"""Track files: demonstrated tip positions (and optional xyzw quaternions) as whitespace-separated text rows."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from artisg.errors import InputError
from artisg.memory.articulation import QUAT_NORM_TOL

# A track needs at least this many poses to define a line or a circle.
MIN_TRACK_POSES = 3
# Columns of a row: x y z [m], then optionally qx qy qz qw (artisg.transforms order).
POSITION_COLUMNS = 3
POSE_COLUMNS = 7


def load_track(path) -> tuple[np.ndarray, np.ndarray | None]:
    """Read a track file.

    Format: one pose per line, ``x y z`` [m] or ``x y z qx qy qz qw`` (unit quaternion,
    scalar last); further columns are ignored (so the marker tracks' ``w h`` columns are
    skipped). Text after ``#`` and blank lines are skipped. Whether the file carries
    quaternions is decided by its first pose row having at least 7 columns; then every
    row must.

    Returns:
        positions: shape (N, 3) [m], N >= 3.
        quaternions: shape (N, 4) xyzw, normalised, or None for a position-only track.

    Raises:
        InputError: missing or unreadable file, a non-numeric or non-finite value, a row
            with fewer than 3 (or, in a 6-DoF file, 7) columns, a quaternion whose norm
            differs from 1 by more than QUAT_NORM_TOL, or fewer than 3 poses. The message
            names the file and, where one is at fault, the line.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: track file not found" + (" (it is a directory)" if p.is_dir() else ""))
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{p}: cannot read track file: {exc}") from exc

    rows: list[list[float]] = []
    width = None  # POSITION_COLUMNS or POSE_COLUMNS, fixed by the first row
    first_line = 0
    for lineno, line in enumerate(text.splitlines(), start=1):
        fields = line.split("#", 1)[0].split()
        if not fields:
            continue
        try:
            values = [float(f) for f in fields]
        except ValueError:
            raise InputError(f"{p}:{lineno}: non-numeric value in {line.strip()!r}") from None
        if len(values) < POSITION_COLUMNS:
            raise InputError(f"{p}:{lineno}: {len(values)} columns, need at least 3 (x y z)")
        if width is None:
            width = POSE_COLUMNS if len(values) >= POSE_COLUMNS else POSITION_COLUMNS
            first_line = lineno
        elif len(values) < width:
            raise InputError(
                f"{p}:{lineno}: {len(values)} columns, but line {first_line} has a quaternion: "
                f"every row needs {POSE_COLUMNS} (x y z qx qy qz qw)"
            )
        row = values[:width]
        if not all(np.isfinite(row)):
            raise InputError(f"{p}:{lineno}: non-finite value (NaN or inf) in {line.strip()!r}")
        if width == POSE_COLUMNS:
            qn = float(np.linalg.norm(row[3:7]))
            if abs(qn - 1.0) > QUAT_NORM_TOL:
                raise InputError(
                    f"{p}:{lineno}: quaternion (qx qy qz qw) has norm {qn:.6f}, must be 1 within {QUAT_NORM_TOL}"
                )
        rows.append(row)

    if len(rows) < MIN_TRACK_POSES:
        raise InputError(f"{p}: {len(rows)} pose rows, a track needs at least {MIN_TRACK_POSES}")
    data = np.asarray(rows, dtype=float)
    positions = data[:, :3].copy()
    if width == POSITION_COLUMNS:
        return positions, None
    quats = data[:, 3:7]
    return positions, quats / np.linalg.norm(quats, axis=1, keepdims=True)
