"""The demonstration folder: a scan folder plus demo.json and the gripper's marker layout; validated reader and writer.

Layout (documented in docs/demo_format.md)::

    DEMO_DIR/
      scan.json            a scan folder (artisg.scan): intrinsics, frames (colour, depth, t, T_world_cam)
      color/000000.png     8-bit RGB
      depth/000000.png     16-bit depth, millimetres, 0 = no reading
      demo.json            format, version, fps, registration, per-frame stream index and grasp flag,
                           the fixed anchor marker, the gripper calibration
      sphere_layout.json   the tracking sphere's marker layout (robots.tracking_sphere format)

Camera poses are SLAM poses ``T_world_cam`` (OpenCV camera frame) in the demo's SLAM
world frame; registration to the scan frame is described by ``registration``. A
demonstration folder never holds ground truth.
"""

from __future__ import annotations

import json
import os
import shutil
from contextlib import contextmanager
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from artisg.atomic import StagedWriter, publish_folder, staging_dir
from artisg.errors import ArtisgError
from artisg.registration.anchor_marker import ANCHOR_CORNER_ORDER, AnchorMarker
from artisg.scan.folder import (SCAN_JSON, Scan, ScanError, ScanFrame, ScanWriter, anchor_from_json, load_scan,
                                optional_object, read_json, real_number, real_numbers)
from artisg.strict_json import brief
from robots.camera import PinholeIntrinsics
from robots.tracking_sphere import MarkerLayout, MarkerLayoutError, load_layout, save_layout

DEMO_FORMAT_NAME = "artisg-demo"
DEMO_FORMAT_VERSION = 1
DEMO_JSON = "demo.json"
LAYOUT_JSON = "sphere_layout.json"
REGISTRATIONS: tuple[str, ...] = ("anchor", "shared")
MAX_FPS = 1000.0  # [Hz]
# scan.json timestamps vs stream index / fps [s]: both are written from the same float.
TIME_TOL_S = 1e-6
RIGID_TOL = 1e-6
# Stream positions beyond this (a year at 30 Hz) are no camera's; keeps index / fps a float.
MAX_STREAM_INDEX = 10**9


class DemoError(ArtisgError):
    """A demonstration folder is missing a file, or a file is malformed or inconsistent; names the file."""

    def __init__(self, path, problem: str):
        self.path = str(path)
        super().__init__(f"{self.path}: {problem}")


@dataclass(frozen=True)
class Demonstration:
    """A validated demonstration folder.

    Attributes:
        root: the folder.
        scan: its frames as a scan (colour, depth, SLAM pose T_world_cam, time) and intrinsics.
        fps: frame rate of the camera stream [Hz]; frame k of the stream is at t = k / fps.
        stream_index: index of each stored frame in the camera stream, shape (N,), increasing;
            gaps are dropped frames.
        grasped: per stored frame, True while the gripper holds the element, shape (N,);
            the first grasped frame is the first contact (p_1).
        registration: "anchor" (the SLAM world frame is the demo's own; the first frames
            look at ``anchor``) or "shared" (the SLAM world frame is the scan's).
        anchor: the fixed wall marker; None only with registration "shared" in a room without one.
        sphere_layout: the gripper's tracking-sphere marker layout (sphere frame).
        T_sphere_tip: the gripper calibration, tip frame to sphere frame, shape (4, 4).
        recording: free-form recording conditions (view, noise); informational.
    """

    root: Path
    scan: Scan
    fps: float
    stream_index: np.ndarray
    grasped: np.ndarray
    registration: str
    anchor: AnchorMarker | None
    sphere_layout: MarkerLayout
    T_sphere_tip: np.ndarray
    recording: dict = field(default_factory=dict)

    @property
    def frames(self) -> tuple[ScanFrame, ...]:
        return self.scan.frames

    @property
    def intrinsics(self) -> PinholeIntrinsics:
        return self.scan.intrinsics

    @property
    def t(self) -> np.ndarray:
        """Timestamps [s], shape (N,)."""
        return np.array([f.t for f in self.scan.frames])

    @property
    def T_world_cam(self) -> np.ndarray:
        """SLAM camera poses, shape (N, 4, 4), OpenCV camera frame."""
        return np.array([f.T_world_cam for f in self.scan.frames])

    @property
    def first_contact(self) -> int:
        """Position (in ``frames``) of the first grasped frame."""
        return int(np.argmax(self.grasped))

    def __len__(self) -> int:
        return len(self.scan.frames)


class DemoFrame(ScanFrame):
    """A demonstration's frame: a ScanFrame whose decode errors are DemoErrors."""

    def color(self) -> np.ndarray:
        """RGB image, (H, W, 3) uint8."""
        with _as_demo_error():
            return super().color()

    def depth_m(self) -> np.ndarray:
        """Depth [m], (H, W) float32; NaN where the sensor gave no reading."""
        with _as_demo_error():
            return super().depth_m()

    def instances(self) -> np.ndarray:
        """Per-pixel instance ids, (H, W) int32 (demonstrations have none: raises DemoError)."""
        with _as_demo_error():
            return super().instances()


@contextmanager
def _as_demo_error():
    try:
        yield
    except ScanError as exc:
        raise DemoError(exc.path, str(exc).removeprefix(exc.path + ": ")) from None


def _rigid(value, path, what: str) -> np.ndarray:
    flat = real_numbers(value, 16)
    if flat is None:
        raise DemoError(path, f"{what} must be a list of 16 numbers (a row-major 4x4 matrix), got {brief(value)}")
    T = flat.reshape(4, 4)
    R = T[:3, :3]
    if not (np.all(np.isfinite(T)) and np.abs(R).max() <= 1 + RIGID_TOL
            and np.allclose(R @ R.T, np.eye(3), atol=RIGID_TOL)
            and np.linalg.det(R) > 0 and np.allclose(T[3], [0, 0, 0, 1])):
        raise DemoError(path, f"{what} is not a rigid transform")
    return T


def _stream(entries, scan: Scan, fps: float, meta_path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(stream index, grasped) per frame from demo.json's frames, checked against scan.json's times."""
    if not isinstance(entries, list) or len(entries) != len(scan.frames):
        raise DemoError(meta_path, f"frames must be a list with one entry per scan.json frame ({len(scan.frames)}), "
                                   f"got {brief(entries)}")
    index, grasped = [], []
    for i, (entry, frame) in enumerate(zip(entries, scan.frames)):
        k, g = (entry.get("index"), entry.get("grasped")) if isinstance(entry, dict) else (None, None)
        if isinstance(k, bool) or not isinstance(k, int) or not 0 <= k <= MAX_STREAM_INDEX or not isinstance(g, bool):
            raise DemoError(meta_path, f"frame {i} needs an integer index in [0, {MAX_STREAM_INDEX}] and a boolean "
                                       f"grasped, got {brief(entry)}")
        if index and k <= index[-1]:
            raise DemoError(meta_path, f"frame {i}: stream indices must increase, got {k} after {index[-1]}")
        if abs(frame.t - k / fps) > TIME_TOL_S:
            raise DemoError(meta_path, f"frame {i}: scan.json time {frame.t} s is not index / fps = {k / fps} s")
        index.append(k)
        grasped.append(g)
    if not any(grasped):
        raise DemoError(meta_path, "no frame is grasped: a demonstration needs at least one contact frame")
    return np.array(index, dtype=int), np.array(grasped, dtype=bool)


def _gripper(meta: dict, meta_path: Path) -> np.ndarray:
    """T_sphere_tip from demo.json's gripper object."""
    gripper = meta.get("gripper")
    if not isinstance(gripper, dict) or "T_sphere_tip" not in gripper:
        raise DemoError(meta_path, f"gripper must be an object with T_sphere_tip, got {brief(gripper)}")
    layout_name = gripper.get("sphere_layout", LAYOUT_JSON)
    if layout_name != LAYOUT_JSON:
        raise DemoError(meta_path, f"gripper.sphere_layout must be {LAYOUT_JSON!r}, got {brief(layout_name)}")
    return _rigid(gripper["T_sphere_tip"], meta_path, "gripper.T_sphere_tip")


def _layout(root: Path, root_real: str) -> MarkerLayout:
    """The sphere layout file, checked as a JSON file inside the folder before robots.tracking_sphere reads it."""
    path = root / LAYOUT_JSON
    read_json(path, root_real, DemoError, "file not found")
    try:
        return load_layout(path)
    except MarkerLayoutError as exc:
        raise DemoError(exc.path, exc.problem) from None
    except OverflowError:  # load_layout converts corners with numpy, which overflows on an integer past 1e308
        raise DemoError(path, "corners/normal hold a number too large for a float") from None


def load_demo(root: str | os.PathLike) -> Demonstration:
    """Read and validate a demonstration folder: its scan folder (`load_scan`: files inside the folder,
    PNG structure, decoded on demand), every demo.json field's type and range, the sphere layout.

    Raises:
        DemoError: naming the offending file and the problem, also from decoding a frame later.
    """
    root = Path(root)
    if not root.is_dir():
        raise DemoError(root, "demonstration folder not found")
    root_real = os.path.realpath(root)
    meta_path = root / DEMO_JSON
    meta = read_json(meta_path, root_real, DemoError, "missing: not a demonstration folder")
    if not isinstance(meta, dict) or meta.get("format") != DEMO_FORMAT_NAME:
        got = brief(meta.get("format")) if isinstance(meta, dict) else brief(meta)
        raise DemoError(meta_path, f"not a demonstration (expected format {DEMO_FORMAT_NAME!r}, got {got})")
    version = meta.get("version")
    if isinstance(version, bool) or not isinstance(version, int) or version != DEMO_FORMAT_VERSION:
        raise DemoError(meta_path, f"version {brief(version)} is not supported (expected {DEMO_FORMAT_VERSION})")
    with _as_demo_error():
        scan = load_scan(root)
    scan = replace(scan, frames=tuple(DemoFrame(**{f.name: getattr(frame, f.name) for f in fields(frame)})
                                      for frame in scan.frames))
    fps = real_number(meta.get("fps"))
    if fps is None or not 0 < fps <= MAX_FPS:
        raise DemoError(meta_path, f"fps must be a number in (0, {MAX_FPS:g}] [Hz], got {brief(meta.get('fps'))}")
    registration = meta.get("registration")
    if registration not in REGISTRATIONS:
        raise DemoError(meta_path, f"registration must be one of {', '.join(REGISTRATIONS)}, got {brief(registration)}")
    index, grasped = _stream(meta.get("frames"), scan, fps, meta_path)
    marker = None if meta.get("anchor") is None else anchor_from_json(meta["anchor"], meta_path, DemoError)
    if marker is None and registration == "anchor":
        raise DemoError(meta_path, "registration 'anchor' needs an anchor marker {dictionary, id, side_m}")
    T_sphere_tip = _gripper(meta, meta_path)
    recording = optional_object(meta, "recording", meta_path, DemoError)
    layout = _layout(root, root_real)
    if marker is not None and layout.dictionary == marker.dictionary and marker.marker_id in layout:
        raise DemoError(meta_path, f"anchor marker id {marker.marker_id} is also on the tracking sphere")
    return Demonstration(root, scan, fps, index, grasped, registration, marker, layout, T_sphere_tip, recording)


class DemoWriter(StagedWriter):
    """Write a demonstration folder all-or-nothing (a hidden temporary folder beside ``root`` replaces
    ``root`` only when ``close()`` succeeds). Use as a context manager; on an exception nothing is left.
    Refuses to replace a folder that is not a demonstration.
    """

    def __init__(self, root: str | os.PathLike, intrinsics: PinholeIntrinsics, *, fps: float, registration: str,
                 anchor: AnchorMarker | None, sphere_layout: MarkerLayout, T_sphere_tip: np.ndarray,
                 recording: dict | None = None, source: dict | None = None):
        self.root = Path(root)
        if not self.root.parent.is_dir():
            raise DemoError(self.root.parent, "output folder's parent does not exist")
        if self.root.exists() and not (self.root / DEMO_JSON).is_file():
            raise DemoError(self.root, "exists and is not a demonstration folder; refusing to overwrite it")
        if registration not in REGISTRATIONS:
            raise DemoError(self.root, f"registration must be one of {', '.join(REGISTRATIONS)}, got {registration!r}")
        if anchor is None and registration == "anchor":
            raise DemoError(self.root, "registration 'anchor' needs an anchor marker")
        if not 0 < fps <= MAX_FPS:
            raise DemoError(self.root, f"fps must be in (0, {MAX_FPS:g}] Hz, got {fps}")
        self.fps = float(fps)
        self._meta = {"format": DEMO_FORMAT_NAME, "version": DEMO_FORMAT_VERSION, "fps": self.fps,
                      "registration": registration,
                      "anchor": None if anchor is None else anchor.as_dict(),
                      "gripper": {"T_sphere_tip": np.asarray(T_sphere_tip, float).reshape(-1).tolist(),
                                  "sphere_layout": LAYOUT_JSON},
                      "recording": dict(recording or {}), "frames": []}
        self._layout = sphere_layout
        self._stage = staging_dir(self.root)
        try:
            self._scan = ScanWriter(self._stage / "demo", intrinsics, source=source)
        except BaseException:
            shutil.rmtree(self._stage, ignore_errors=True)
            raise

    def add(self, color_rgb: np.ndarray, depth_m: np.ndarray, T_world_cam: np.ndarray, index: int,
            grasped: bool) -> None:
        """Add stream frame `index` (t = index / fps): RGB (H, W, 3) uint8, depth [m] (H, W) NaN = none, pose 4x4."""
        frames = self._meta["frames"]
        if frames and index <= frames[-1]["index"]:
            raise DemoError(self.root, f"stream indices must increase, got {index} after {frames[-1]['index']}")
        self._scan.add(color_rgb, depth_m, T_world_cam, index / self.fps)
        frames.append({"index": int(index), "grasped": bool(grasped)})

    def close(self) -> Path:
        """Write the metadata and move the finished folder into place."""
        try:
            staged = self._scan.close()
            save_layout(self._layout, staged / LAYOUT_JSON)
            (staged / DEMO_JSON).write_text(json.dumps(self._meta, indent=1) + "\n")
            publish_folder(staged, self.root)
        finally:
            shutil.rmtree(self._stage, ignore_errors=True)
        return self.root

    def abort(self) -> None:
        self._scan.abort()
        shutil.rmtree(self._stage, ignore_errors=True)


__all__ = ["ANCHOR_CORNER_ORDER", "AnchorMarker", "DEMO_FORMAT_VERSION", "DemoError", "DemoWriter",
           "Demonstration", "REGISTRATIONS", "SCAN_JSON", "load_demo"]
