"""Reading a recording back: which entities it holds, on which timelines, with how many rows (tests, review)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

# Rerun's own bookkeeping: the wall-clock timeline and the row ids differ per run.
VOLATILE_COLUMNS = ("rerun.controls.RowId", "log_time")
PROPERTIES_ENTITY = "/__properties"


@dataclass
class EntityContents:
    """What a recording holds at one entity path.

    Attributes:
        rows: temporal rows per timeline name (log_time excluded), e.g. {"frame": 6}.
        static_rows: static rows.
        components: component column names seen, e.g. {"Points3D:positions"}.
    """

    rows: dict[str, int] = field(default_factory=dict)
    static_rows: int = 0
    components: set[str] = field(default_factory=set)

    @property
    def timelines(self) -> set[str]:
        return set(self.rows)


def read_recording(path: str | os.PathLike) -> dict[str, EntityContents]:
    """Entity path (leading "/") -> EntityContents of the .rrd at `path` (Rerun's RrdReader)."""
    from rerun.chunk import RrdReader

    out: dict[str, EntityContents] = {}
    for chunk in RrdReader(Path(path)).stream().to_chunks():
        e = out.setdefault(chunk.entity_path, EntityContents())
        names = chunk.to_record_batch().schema.names
        e.components.update(n for n in names if ":" in n)
        if chunk.is_static:
            e.static_rows += chunk.num_rows
        for tl in chunk.timeline_names:
            if tl != "log_time":
                e.rows[tl] = e.rows.get(tl, 0) + chunk.num_rows
    return out


def recording_values(path: str | os.PathLike) -> dict[str, list]:
    """A comparable view of a recording's content: per entity, its rows as sorted tuples of
    (timeline values, component values) without row ids, log_time and the recording start time.

    Two runs with the same seed give equal values.
    """
    from rerun.chunk import RrdReader

    out: dict[str, list] = {}
    for chunk in RrdReader(Path(path)).stream().to_chunks():
        batch = chunk.to_record_batch()
        keep = [n for n in batch.schema.names if n not in VOLATILE_COLUMNS and n != "RecordingInfo:start_time"]
        if not keep:
            continue
        cols = {n: _plain(batch.column(batch.schema.names.index(n))) for n in sorted(keep)}
        rows = [tuple((n, repr(cols[n][i])) for n in sorted(keep)) for i in range(batch.num_rows)]
        out.setdefault(chunk.entity_path, []).extend(rows)
    return {k: sorted(v) for k, v in sorted(out.items())}


def _plain(column) -> list:
    """Python values of an Arrow column; durations and timestamps as integer nanoseconds."""
    import pyarrow as pa

    if pa.types.is_duration(column.type) or pa.types.is_timestamp(column.type):
        column = column.cast(pa.int64())
    return column.to_pylist()


def component_rows(path: str | os.PathLike, entity_path: str, component: str, timeline: str) -> dict:
    """One component of one entity, per time on `timeline`: {time: value} (the Python value of the row,
    e.g. a list of [x, y] for "Points2D:positions"; durations in integer nanoseconds). A later row at the
    same time replaces an earlier one. `entity_path` with a leading "/", as read_recording names them."""
    from rerun.chunk import RrdReader

    out: dict = {}
    for chunk in RrdReader(Path(path)).stream().to_chunks():
        if chunk.entity_path != entity_path:
            continue
        batch = chunk.to_record_batch()
        names = batch.schema.names
        if component not in names or timeline not in names:
            continue
        times = _plain(batch.column(names.index(timeline)))
        for t, v in zip(times, _plain(batch.column(names.index(component)))):
            out[t] = v
    return dict(sorted(out.items()))


def static_component(path: str | os.PathLike, entity_path: str, component: str):
    """One component of one entity's static rows: the Python value of the last static row that holds it (e.g. a
    list of [x, y, z] for "Points3D:positions"), or None. `entity_path` with a leading "/"."""
    from rerun.chunk import RrdReader

    out = None
    for chunk in RrdReader(Path(path)).stream().to_chunks():
        if chunk.entity_path != entity_path or not chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        if component in batch.schema.names:
            values = [v for v in _plain(batch.column(batch.schema.names.index(component))) if v is not None]
            out = values[-1] if values else out
    return out
