"""The posed RGB-D scan folder: layout, validated reader, and an all-or-nothing writer.

Layout (documented in docs/scan_format.md)::

    SCAN_DIR/
      scan.json               format, version, intrinsics, depth unit, frames
      color/000000.png        8-bit RGB
      depth/000000.png        16-bit depth, millimetres (depth_unit_m = 0.001), 0 = no reading
      instances/000000.png    optional, 16-bit object-instance ids from an instance segmenter
                              (0 = none), labels in scan.json "instances"

Depth is planar z along the optical axis. Camera poses ``T_world_cam`` (4x4, row-major
in JSON) use the OpenCV camera frame: x right, y down, z forward.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import struct
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from artisg.atomic import StagedWriter, staging_dir
from artisg.errors import ArtisgError
from artisg.registration.anchor_marker import AnchorMarker, AnchorMarkerError
from robots.camera import PinholeIntrinsics

SCAN_FORMAT_NAME = "artisg-scan"
SCAN_FORMAT_VERSION = 1
SCAN_JSON = "scan.json"
DEPTH_UNIT_M = 0.001
# A 16-bit depth image whose valid readings all lie below this is almost surely in
# metres or centimetres, not millimetres.
MIN_PLAUSIBLE_MEDIAN_DEPTH_MM = 50
ROTATION_ORTHONORMAL_TOL = 1e-4
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


class ScanError(ArtisgError):
    """A scan folder is missing a file, or a file is malformed or inconsistent; names the file."""

    def __init__(self, path, problem: str):
        self.path = str(path)
        super().__init__(f"{self.path}: {problem}")


def _png_header(path: Path) -> tuple[int, int, int, int]:
    """(width, height, bit depth, colour type) from a PNG's IHDR chunk, without decoding it."""
    try:
        with open(path, "rb") as f:
            head = f.read(26)
    except FileNotFoundError:
        raise ScanError(path, "missing frame image") from None
    if len(head) < 26 or head[:8] != _PNG_SIGNATURE or head[12:16] != b"IHDR":
        raise ScanError(path, "not a PNG image")
    width, height = struct.unpack(">II", head[16:24])
    return width, height, head[24], head[25]


@dataclass(frozen=True)
class ScanFrame:
    """One posed RGB-D frame; images are read on demand.

    Attributes:
        index: position in the scan.
        t: timestamp [s].
        T_world_cam: camera pose (4x4), OpenCV camera frame.
        color_path, depth_path: image files.
        instances_path: per-pixel instance ids from an instance segmenter, or None.
    """

    index: int
    t: float
    T_world_cam: np.ndarray
    color_path: Path
    depth_path: Path
    instances_path: Path | None = None

    def color(self) -> np.ndarray:
        """RGB image, (H, W, 3) uint8."""
        img = cv2.imread(str(self.color_path), cv2.IMREAD_COLOR)
        if img is None:
            raise ScanError(self.color_path, "cannot decode the colour image")
        return img[:, :, ::-1].copy()

    def depth_m(self) -> np.ndarray:
        """Depth [m], (H, W) float32; NaN where the sensor gave no reading."""
        raw = cv2.imread(str(self.depth_path), cv2.IMREAD_UNCHANGED)
        if raw is None or raw.dtype != np.uint16 or raw.ndim != 2:
            raise ScanError(self.depth_path, "depth must be a single-channel 16-bit PNG in millimetres")
        valid = raw > 0
        if valid.any() and np.median(raw[valid]) < MIN_PLAUSIBLE_MEDIAN_DEPTH_MM:
            raise ScanError(
                self.depth_path,
                f"median depth {np.median(raw[valid]):.0f} mm is implausibly small: depth must be in millimetres "
                f"(depth_unit_m {DEPTH_UNIT_M}), not metres or centimetres",
            )
        depth = raw.astype(np.float32) * DEPTH_UNIT_M
        depth[~valid] = np.nan
        return depth

    def instances(self) -> np.ndarray:
        """Per-pixel instance ids, (H, W) int32, 0 = no instance."""
        if self.instances_path is None:
            raise ScanError(self.color_path.parent.parent, "this scan has no instance images")
        raw = cv2.imread(str(self.instances_path), cv2.IMREAD_UNCHANGED)
        if raw is None or raw.dtype != np.uint16 or raw.ndim != 2:
            raise ScanError(self.instances_path, "instance ids must be a single-channel 16-bit PNG")
        return raw.astype(np.int32)


@dataclass(frozen=True)
class Scan:
    """A validated scan folder.

    Attributes:
        root: the folder.
        intrinsics: pinhole intrinsics shared by all frames.
        frames: the frames in order.
        instance_labels: instance id -> label, from the instance segmenter (empty if none).
        source: free-form provenance (informational only; never used to read ground truth).
        anchor: the fixed wall marker the room carries (what it looks like, not where it is:
            `artisg.registration.locate_anchor` finds it in the frames), or None.
    """

    root: Path
    intrinsics: PinholeIntrinsics
    frames: tuple[ScanFrame, ...]
    instance_labels: dict[int, str] = field(default_factory=dict)
    source: dict = field(default_factory=dict)
    anchor: AnchorMarker | None = None

    @property
    def has_instances(self) -> bool:
        return all(f.instances_path is not None for f in self.frames)

    def __len__(self) -> int:
        return len(self.frames)


def _pose(value, where: Path, i: int) -> np.ndarray:
    try:
        T = np.asarray(value, dtype=float).reshape(4, 4)
    except (TypeError, ValueError):
        raise ScanError(where, f"frame {i}: T_world_cam must be 16 numbers (a row-major 4x4)") from None
    if not np.all(np.isfinite(T)):
        raise ScanError(where, f"frame {i}: T_world_cam contains NaN or inf")
    R = T[:3, :3]
    if np.abs(R @ R.T - np.eye(3)).max() > ROTATION_ORTHONORMAL_TOL or np.linalg.det(R) < 0:
        raise ScanError(where, f"frame {i}: T_world_cam rotation is not a rotation matrix")
    if not np.allclose(T[3], [0, 0, 0, 1]):
        raise ScanError(where, f"frame {i}: T_world_cam last row must be [0, 0, 0, 1]")
    return T


def load_scan(root: str | os.PathLike) -> Scan:
    """Read and validate a scan folder (structure, file presence, image sizes and bit depths, poses).

    Raises:
        ScanError: naming the offending file and the problem.
    """
    root = Path(root)
    meta_path = root / SCAN_JSON
    if not root.is_dir():
        raise ScanError(root, "no such scan folder")
    try:
        meta = json.loads(meta_path.read_text())
    except FileNotFoundError:
        raise ScanError(meta_path, "missing: not a scan folder") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ScanError(meta_path, f"not valid JSON ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != SCAN_FORMAT_NAME:
        raise ScanError(meta_path, f"format must be {SCAN_FORMAT_NAME!r}")
    if meta.get("version") != SCAN_FORMAT_VERSION:
        raise ScanError(meta_path, f"version {meta.get('version')!r} is not supported (expected {SCAN_FORMAT_VERSION})")
    if meta.get("depth_unit_m") != DEPTH_UNIT_M:
        raise ScanError(meta_path, f"depth_unit_m must be {DEPTH_UNIT_M} (millimetres), got {meta.get('depth_unit_m')!r}")
    try:
        k = meta["intrinsics"]
        intrinsics = PinholeIntrinsics(int(k["width"]), int(k["height"]), float(k["fx"]), float(k["fy"]),
                                       float(k["cx"]), float(k["cy"]))
    except (KeyError, TypeError, ValueError, ArtisgError) as exc:
        raise ScanError(meta_path, f"bad intrinsics ({exc})") from None
    entries = meta.get("frames")
    if not isinstance(entries, list) or not entries:
        raise ScanError(meta_path, "frames must be a non-empty list")
    labels = {}
    for key, value in (meta.get("instances") or {}).items():
        try:
            labels[int(key)] = str(value["label"])
        except (ValueError, TypeError, KeyError):
            raise ScanError(meta_path, f"instances entry {key!r} must map an integer id to {{\"label\": ...}}") from None
    frames = []
    last_t = -math.inf
    for i, entry in enumerate(entries):
        try:
            color = root / entry["color"]
            depth = root / entry["depth"]
            inst = root / entry["instances"] if entry.get("instances") else None
            t = float(entry["t"])
            pose = entry["T_world_cam"]
        except (KeyError, TypeError, ValueError):
            raise ScanError(meta_path, f"frame {i} needs color, depth, t and T_world_cam") from None
        if not math.isfinite(t) or t <= last_t:
            raise ScanError(meta_path, f"frame {i}: timestamps must be finite and increasing")
        last_t = t
        for path, bits, channels in ((color, 8, (2, 6)), (depth, 16, (0,)), (inst, 16, (0,))):
            if path is None:
                continue
            w, h, bit_depth, colour_type = _png_header(path)
            if (w, h) != (intrinsics.width, intrinsics.height):
                raise ScanError(path, f"image is {w}x{h}, the intrinsics say {intrinsics.width}x{intrinsics.height}")
            if bit_depth != bits or colour_type not in channels:
                kind = "an 8-bit RGB" if bits == 8 else "a single-channel 16-bit (millimetres)"
                raise ScanError(path, f"must be {kind} PNG, got {bit_depth}-bit colour type {colour_type}")
        frames.append(ScanFrame(i, t, _pose(pose, meta_path, i), color, depth, inst))
    anchor = None
    if meta.get("anchor") is not None:
        try:
            anchor = AnchorMarker.from_dict(meta["anchor"])
        except AnchorMarkerError as exc:
            raise ScanError(meta_path, str(exc)) from None
    return Scan(root, intrinsics, tuple(frames), labels, meta.get("source") or {}, anchor)


# zlib level 1: ~40 % faster writes than OpenCV's default 3 for ~3 % larger files (lossless either way).
PNG_FAST = [cv2.IMWRITE_PNG_COMPRESSION, 1]


class ScanWriter(StagedWriter):
    """Write a scan folder all-or-nothing: frames go to a hidden temporary folder beside
    ``root``, which replaces ``root`` only when ``close()`` succeeds. Use as a context manager;
    on an exception nothing is left at ``root``.
    """

    def __init__(self, root: str | os.PathLike, intrinsics: PinholeIntrinsics, *, with_instances: bool = False,
                 source: dict | None = None, anchor: AnchorMarker | None = None):
        self.root = Path(root)
        if not self.root.parent.is_dir():
            raise ScanError(self.root.parent, "output folder's parent does not exist")
        if self.root.exists() and not (self.root / SCAN_JSON).is_file():
            raise ScanError(self.root, "exists and is not a scan folder; refusing to overwrite it")
        self.intrinsics = intrinsics
        self.with_instances = with_instances
        self.source = dict(source or {})
        self.anchor = anchor
        self.instance_labels: dict[int, str] = {}
        self._tmp = staging_dir(self.root)
        for sub in ("color", "depth") + (("instances",) if with_instances else ()):
            (self._tmp / sub).mkdir()
        self._frames: list[dict] = []

    def add(self, color_rgb: np.ndarray, depth_m: np.ndarray, T_world_cam: np.ndarray, t: float,
            instances: np.ndarray | None = None) -> None:
        """Add a frame: RGB (H, W, 3) uint8, depth [m] (H, W) with NaN/0 for no reading, pose 4x4, time [s]."""
        i = len(self._frames)
        name = f"{i:06d}.png"
        self._write_png(f"color/{name}", np.ascontiguousarray(color_rgb[:, :, ::-1]))
        d = np.nan_to_num(np.asarray(depth_m, dtype=float), nan=0.0)
        d_mm = np.clip(np.round(d / DEPTH_UNIT_M), 0, np.iinfo(np.uint16).max).astype(np.uint16)
        self._write_png(f"depth/{name}", d_mm)
        entry = {"color": f"color/{name}", "depth": f"depth/{name}", "t": float(t),
                 "T_world_cam": np.asarray(T_world_cam, dtype=float).reshape(-1).tolist()}
        if self.with_instances:
            if instances is None:
                raise ScanError(self.root, f"frame {i}: this scan records instances; none given")
            self._write_png(f"instances/{name}", np.asarray(instances).astype(np.uint16))
            entry["instances"] = f"instances/{name}"
        self._frames.append(entry)

    def _write_png(self, rel: str, image: np.ndarray) -> None:
        """Write `image` as PNG at `rel` inside the staging folder, or raise ScanError saying why.

        cv2.imwrite reports a failed write (a full disk, a removed folder) only by returning False, so a
        scan could be published with frames missing; the encoded bytes are written by Python instead, whose
        OSError names the cause."""
        ok, buf = cv2.imencode(".png", image, PNG_FAST)
        if not ok:
            raise ScanError(self.root, f"{rel}: the image (shape {image.shape}, {image.dtype}) cannot be encoded as PNG")
        try:
            (self._tmp / rel).write_bytes(buf.tobytes())
        except OSError as exc:
            raise ScanError(self.root, f"{rel}: cannot be written ({exc.strerror or exc})") from exc

    def close(self) -> Path:
        """Write scan.json and move the finished folder into place."""
        k = self.intrinsics
        meta = {
            "format": SCAN_FORMAT_NAME, "version": SCAN_FORMAT_VERSION,
            "camera_convention": "opencv (x right, y down, z forward)",
            "intrinsics": {"width": k.width, "height": k.height, "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy},
            "depth_unit_m": DEPTH_UNIT_M,
            "frames": self._frames,
            "source": self.source,
        }
        if self.anchor is not None:
            meta["anchor"] = self.anchor.as_dict()
        if self.with_instances:
            meta["instances"] = {str(i): {"label": lab} for i, lab in sorted(self.instance_labels.items())}
        (self._tmp / SCAN_JSON).write_text(json.dumps(meta, indent=1))
        if self.root.exists():
            old = self.root.with_name(f".{self.root.name}.old")
            shutil.rmtree(old, ignore_errors=True)
            os.replace(self.root, old)
            os.replace(self._tmp, self.root)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(self._tmp, self.root)
        return self.root

    def abort(self) -> None:
        shutil.rmtree(self._tmp, ignore_errors=True)
