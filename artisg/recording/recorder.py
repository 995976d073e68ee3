"""Recorder: one Rerun recording of a command run, to an .rrd file, to a spawned viewer, or nowhere.

Every recorder function (artisg.recording.scan, .graph, ...) takes a Recorder and returns at once
when it is disabled, so commands call them unconditionally. Rerun is imported only when a
recording is opened.

Timelines (besides Rerun's own ``log_time``): ``frame`` (sequence: scan or demonstration frame
index), ``sim_time`` (duration [s]: robot time of an execution), ``case`` (sequence: rollout case).
The world frame is z-up, right-handed, metres.
"""

from __future__ import annotations

import os
from pathlib import Path

from artisg.errors import InputError

APPLICATION_ID = "artisg"
FRAME = "frame"
SIM_TIME = "sim_time"
CASE = "case"


def entity(*parts: str) -> str:
    """An entity path from parts; "/" inside a part (node ids like "cabinet_0/handle_0") nests, other
    characters Rerun reserves are escaped."""
    import rerun as rr

    out = []
    for part in parts:
        out += [rr.escape_entity_path_part(p) for p in str(part).split("/") if p]
    return "/".join(out)


class Recorder:
    """A Rerun recording (application id "artisg", recording name = the command).

    Build one with `Recorder.to_file`, `Recorder.spawn` or `Recorder.disabled`; close it (or
    use it as a context manager) to flush the file.

    Attributes:
        name: the recording name (the command).
        path: the .rrd file written, or None (spawned viewer, or disabled).
    """

    enabled = True

    def __init__(self, name: str, stream, path: Path | None = None):
        self.name = name
        self.path = path
        self._stream = stream
        self._closed = False
        self._logged: dict[int, tuple[object, str]] = {}

    # ------------------------------------------------------------------ construction
    @staticmethod
    def _new_stream(recording_id: str | None):
        try:
            import rerun as rr
        except ImportError as exc:  # pragma: no cover - rerun-sdk is a dependency
            raise InputError(f"recording needs rerun-sdk ({exc}); pass --no-record to run without") from None
        return rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)

    @classmethod
    def to_file(cls, path: str | os.PathLike, name: str, *, recording_id: str | None = None) -> "Recorder":
        """A recording saved to `path` (.rrd), no viewer."""
        stream = cls._new_stream(recording_id)
        path = Path(path)
        stream.save(str(path))
        stream.send_recording_name(name)
        rec = cls(name, stream, path)
        rec._log_world_axes()
        return rec

    @classmethod
    def spawn(cls, name: str, *, recording_id: str | None = None) -> "Recorder":
        """A recording streamed to a newly spawned (or already running) Rerun viewer."""
        stream = cls._new_stream(recording_id)
        stream.spawn()
        stream.send_recording_name(name)
        rec = cls(name, stream, None)
        rec._log_world_axes()
        return rec

    @staticmethod
    def disabled(name: str = "") -> "NullRecorder":
        """A recorder that records nothing (``--no-record``); same methods, no cost."""
        return NullRecorder(name)

    def _log_world_axes(self) -> None:
        self.log("world", self.rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

    # ------------------------------------------------------------------ logging
    @property
    def rr(self):
        """The rerun module (for archetypes: ``recorder.rr.Points3D(...)``)."""
        import rerun

        return rerun

    def log(self, entity_path: str, archetype, *extra, static: bool = False) -> None:
        """Log `archetype` at `entity_path` at the current times (or static)."""
        self._stream.log(entity_path, archetype, *extra, static=static)

    def set_time(self, timeline: str, *, sequence: int | None = None, seconds: float | None = None) -> None:
        """Set the current time on `timeline`: a sequence number, or a duration [s]."""
        if (sequence is None) == (seconds is None):
            raise InputError("set_time needs exactly one of sequence= or seconds=")
        if sequence is not None:
            self._stream.set_time(timeline, sequence=int(sequence))
        else:
            self._stream.set_time(timeline, duration=float(seconds))

    def reset_time(self) -> None:
        """Forget the current times (later logs carry only log_time until set_time)."""
        self._stream.reset_time()

    def send_columns(self, entity_path: str, timeline: str, times, columns, *, seconds: bool = False) -> None:
        """Log many rows at once: `times` (N,) on `timeline` (sequence, or durations [s] with seconds=True)
        and the archetype `columns` (e.g. ``rr.Scalars.columns(scalars=values)``)."""
        rr = self.rr
        index = rr.TimeColumn(timeline, duration=times) if seconds else rr.TimeColumn(timeline, sequence=times)
        self._stream.send_columns(entity_path, indexes=[index], columns=columns)

    def logged_before(self, obj, entity_path: str) -> str | None:
        """Where this recording logged `obj` (the same object, by identity) before, or None; a first call
        remembers `entity_path` for it (and keeps the object alive, so that its identity stays its own).
        For large data two recorders would log alike (the memory's collision world under two graphs)."""
        seen = self._logged.get(id(obj))
        if seen is not None and seen[0] is obj:
            return seen[1]
        self._logged[id(obj)] = (obj, entity_path)
        return None

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        """Flush and close the recording (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._stream.flush()
        self._stream.disconnect()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class NullRecorder(Recorder):
    """The disabled recorder: every method does nothing; `enabled` is False."""

    enabled = False

    def __init__(self, name: str = ""):
        super().__init__(name, None, None)

    def log(self, entity_path, archetype, *extra, static=False) -> None:
        pass

    def set_time(self, timeline, *, sequence=None, seconds=None) -> None:
        pass

    def reset_time(self) -> None:
        pass

    def send_columns(self, entity_path, timeline, times, columns, *, seconds=False) -> None:
        pass

    def close(self) -> None:
        self._closed = True
