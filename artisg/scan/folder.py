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

The JSON and path checks here (`read_json`, `folder_file`, `real_number`, ...) are shared with
artisg.demo.folder, which passes its own error class.
"""

from __future__ import annotations

import io
import json
import math
import os
import re
import shutil
import stat
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

import cv2
import numpy as np
from PIL import Image

from artisg.atomic import StagedWriter, publish_folder, staging_dir
from artisg.errors import ArtisgError
from artisg.registration.anchor_marker import AnchorMarker, AnchorMarkerError
from artisg.strict_json import JSONRefused, brief, loads_strict
from robots.camera import PinholeIntrinsics

SCAN_FORMAT_NAME = "artisg-scan"
SCAN_FORMAT_VERSION = 1
SCAN_JSON = "scan.json"
DEPTH_UNIT_M = 0.001
# A 16-bit depth image whose valid readings all lie below this is almost surely in
# metres or centimetres, not millimetres.
MIN_PLAUSIBLE_MEDIAN_DEPTH_MM = 50
ROTATION_ORTHONORMAL_TOL = 1e-4
# A 100 000-frame scan.json is about 30 MB; bounds what a hostile manifest makes the reader load.
MAX_JSON_BYTES = 64 * 2**20
# The formats nest 3 levels deep; free-form fields get room, and code that later recurses over
# them (repr, json.dumps into a graph's meta) stays far from Python's recursion limit.
MAX_JSON_DEPTH = 32
# An 8K colour camera's width; keeps a frame under Pillow's decompression-bomb limit (89 M pixels).
MAX_IMAGE_SIDE_PX = 8192
# An uncompressed PNG is its raw size plus 12 bytes a chunk; twice the raw size plus room for
# metadata chunks is no image an encoder writes, and bounds what one frame's check reads.
PNG_MAX_RAW_FACTOR = 2
PNG_MAX_EXTRA_BYTES = 2**20
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_CHUNK_TYPE = re.compile(rb"[A-Za-z]{4}")
_PNG_CRITICAL = (b"IHDR", b"PLTE", b"IDAT", b"IEND")
_CHUNK_HEAD = struct.Struct(">I4s")  # length, type
_CHUNK_CRC = struct.Struct(">I")
_INSTANCE_ID = re.compile(r"[0-9]{1,5}")
MAX_INSTANCE_ID = 2**16 - 1  # instance images are 16-bit
MAX_FOCAL_SIDES = 100.0  # the longest focal length accepted, in image sides
# Pillow's PNG decoder raises these for a corrupt file (cv2.imdecode would print libpng's complaints
# on stderr instead).
_DECODE_ERRORS = (OSError, SyntaxError, ValueError, EOFError, struct.error, zlib.error)


class ScanError(ArtisgError):
    """A scan folder is missing a file, or a file is malformed or inconsistent; names the file."""

    def __init__(self, path, problem: str):
        self.path = str(path)
        super().__init__(f"{self.path}: {problem}")


# ----------------------------------------------------------------------------------------- JSON and paths

def real_number(value) -> float | None:
    """``value`` as a float if it is a JSON number (not a bool, not a string) within float range, else None."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    try:
        return float(value)
    except OverflowError:
        return None


def real_numbers(value, n: int) -> np.ndarray | None:
    """A list of exactly ``n`` JSON numbers as a float array, shape (n,), else None (NaN and inf pass)."""
    if not isinstance(value, list) or len(value) != n:
        return None
    out = [real_number(x) for x in value]
    return None if any(x is None for x in out) else np.array(out)


def folder_file(root_real: str, path: Path, error: type[ArtisgError], missing: str) -> int:
    """Check that ``path`` is a regular file inside the folder whose real path is ``root_real``
    (symlinks resolved); return its size [bytes]. ``missing`` is the message if it does not exist."""
    real = os.path.realpath(path)
    if os.path.commonpath([real, root_real]) != root_real:
        raise error(path, f"resolves to {real}, outside the folder {root_real}; only files inside it are read")
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise error(path, missing) from None
    except OSError as exc:
        raise error(path, f"cannot be read ({exc.strerror or exc})") from None
    if not stat.S_ISREG(st.st_mode):
        raise error(path, "is not a regular file (a folder, device or pipe); expected a file")
    return st.st_size


def relative_file(root: Path, rel, where: Path, what: str, error: type[ArtisgError]) -> Path:
    """``root / rel`` for a manifest's file entry ``rel``: a non-empty relative path with no '..' (checked
    lexically here; `folder_file` checks where it resolves)."""
    if not isinstance(rel, str) or not rel:
        raise error(where, f"{what} must be a non-empty path string, got {brief(rel)}")
    pure = PurePosixPath(rel)
    if "\x00" in rel or pure.is_absolute() or ".." in pure.parts:
        raise error(where, f"{what} {brief(rel)} must be a relative path inside the folder (no leading '/', no '..')")
    return root / rel


def read_json(path: Path, root_real: str, error: type[ArtisgError], missing: str):
    """The parsed JSON document at ``path`` (a file inside the folder, at most MAX_JSON_BYTES, nested at
    most MAX_JSON_DEPTH levels); every problem is an ``error`` naming the file. NaN, Infinity and repeated
    keys pass the parser: the field checks name the field."""
    size = folder_file(root_real, path, error, missing)
    if size > MAX_JSON_BYTES:
        raise error(path, f"is {size} bytes; at most {MAX_JSON_BYTES} are read")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise error(path, f"cannot be read ({exc.strerror or exc})") from None
    try:
        return loads_strict(raw, max_depth=MAX_JSON_DEPTH, allow_nan=True, allow_duplicate_keys=True)
    except JSONRefused as exc:
        raise error(path, str(exc)) from None


def optional_object(meta: dict, key: str, where: Path, error: type[ArtisgError]) -> dict:
    """``meta[key]`` if it is a JSON object, {} if absent or null."""
    value = meta.get(key)
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise error(where, f"{key} must be an object or null, got {brief(value)}")
    return value


def anchor_from_json(doc, where: Path, error: type[ArtisgError]) -> AnchorMarker:
    """An AnchorMarker from ``{"dictionary", "id", "side_m"}``; checks the JSON types AnchorMarker does not."""
    if not isinstance(doc, dict):
        raise error(where, f"anchor must be an object {{dictionary, id, side_m}} or null, got {brief(doc)}")
    if not isinstance(doc.get("dictionary"), str):
        raise error(where, f"anchor: dictionary must be a cv2.aruco dictionary name, got {brief(doc.get('dictionary'))}")
    if real_number(doc.get("side_m")) is None:
        raise error(where, f"anchor: side_m must be a number > 0 [m], got {brief(doc.get('side_m'))}")
    try:
        return AnchorMarker.from_dict(doc)
    except AnchorMarkerError as exc:
        raise error(where, str(exc)) from None


# ----------------------------------------------------------------------------------------- PNG files

def check_png(path: Path, size: int, width: int, height: int, bits: int, colour_types: tuple[int, ...],
              error: type[ArtisgError]) -> None:
    """Check a PNG without decoding it: signature, IHDR (size, bit depth, colour type), chunk order,
    every chunk's CRC, and IEND as the last bytes. Catches truncation and any flipped byte cheaply
    (reading and CRC-ing a file costs about a tenth of decoding it).

    Args:
        size: file size [bytes] (from `folder_file`).
        width, height: expected image size [px].
        bits, colour_types: expected bit depth and allowed PNG colour types (2 RGB, 6 RGBA, 0 grey).
    """
    channels = 4 if 6 in colour_types else 3 if 2 in colour_types else 1
    limit = PNG_MAX_RAW_FACTOR * height * (1 + width * channels * bits // 8) + PNG_MAX_EXTRA_BYTES
    if size > limit:
        raise error(path, f"is {size} bytes, more than a {width}x{height} PNG can need ({limit})")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise error(path, f"cannot be read ({exc.strerror or exc})") from None
    if data[:8] != _PNG_SIGNATURE:
        raise error(path, "not a PNG image (bad signature)")
    view, n, pos, seen = memoryview(data), len(data), 8, []
    while True:
        if pos + 12 > n:
            raise error(path, f"truncated: the file ends at byte {n} before its IEND chunk")
        length, ctype = _CHUNK_HEAD.unpack_from(data, pos)
        end = pos + 12 + length
        if end > n:
            raise error(path, f"truncated: chunk {brief(ctype)} at byte {pos} runs past the end of the file")
        if zlib.crc32(view[pos + 4:end - 4]) != _CHUNK_CRC.unpack_from(data, end - 4)[0]:
            raise error(path, f"corrupt: chunk {brief(ctype)} at byte {pos} fails its CRC")
        if ctype == b"IDAT" and seen and seen[-1] == b"IDAT":  # the bulk of the file: nothing more to check
            pos = end
            continue
        if not _PNG_CHUNK_TYPE.fullmatch(ctype):
            raise error(path, f"corrupt: bad chunk type {brief(ctype)} at byte {pos}")
        if not seen:
            if ctype != b"IHDR" or length != 13:
                raise error(path, "not a PNG image (IHDR is not the first chunk)")
            w, h, bit_depth, colour_type, compression, filtering, interlace = struct.unpack_from(
                ">IIBBBBB", data, pos + 8)
            if (w, h) != (width, height):
                raise error(path, f"image is {w}x{h}, the intrinsics say {width}x{height}")
            if bit_depth != bits or colour_type not in colour_types:
                kind = "an 8-bit RGB" if bits == 8 else "a single-channel 16-bit (millimetres)"
                raise error(path, f"must be {kind} PNG, got {bit_depth}-bit colour type {colour_type}")
            if compression != 0 or filtering != 0 or interlace not in (0, 1):
                raise error(path, f"corrupt IHDR: compression {compression}, filter {filtering}, "
                                  f"interlace {interlace} (allowed 0, 0, 0 or 1)")
        elif ctype in _PNG_CRITICAL:
            if ctype == b"IHDR" or (ctype == b"PLTE" and (colour_type == 0 or b"IDAT" in seen)) \
                    or (ctype == b"IDAT" and b"IDAT" in seen):
                raise error(path, f"corrupt: chunk {ctype.decode()} at byte {pos} out of order")
        elif ctype[0:1].isupper():
            raise error(path, f"unsupported critical chunk {ctype.decode()} at byte {pos}")
        seen.append(ctype)
        if ctype == b"IEND":
            break
        pos = end
    if b"IDAT" not in seen:
        raise error(path, "corrupt: no image data (IDAT)")
    if end != n:
        raise error(path, f"corrupt: {n - end} bytes after the IEND chunk")


def decode_png(path: Path, modes: tuple[str, ...], kind: str, error: type[ArtisgError]) -> np.ndarray:
    """Decode a PNG with Pillow (which raises on corrupt data where libpng via cv2 prints on stderr).

    Returns the pixels, (H, W) or (H, W, C), writable; ``error`` naming the file if it cannot be read or
    decoded, is larger than MAX_IMAGE_SIDE_PX (checked first: Pillow warns on stderr past 89 M pixels), or
    its Pillow mode is not one of ``modes``.
    """
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise error(path, f"cannot be read ({exc.strerror or exc})") from None
    if len(data) >= 24 and max(struct.unpack_from(">II", data, 16)) > MAX_IMAGE_SIDE_PX:
        raise error(path, f"image is larger than {MAX_IMAGE_SIDE_PX} px on a side")
    try:
        with Image.open(io.BytesIO(data), formats=("PNG",)) as im:
            im.load()
            mode = im.mode
            if mode in modes:
                return np.array(im)
    except _DECODE_ERRORS as exc:
        raise error(path, f"cannot decode the {kind} PNG ({exc})") from None
    raise error(path, f"must be {kind} PNG, got Pillow mode {mode}")


# ----------------------------------------------------------------------------------------- the scan

@dataclass(frozen=True)
class ScanFrame:
    """One posed RGB-D frame; images are read on demand.

    Attributes:
        index: position in the scan.
        t: timestamp [s].
        T_world_cam: camera pose (4x4), OpenCV camera frame.
        color_path, depth_path: image files.
        instances_path: per-pixel instance ids from an instance segmenter, or None.

    A file that cannot be decoded (changed since `load_scan` checked it) raises ScanError naming it.
    """

    index: int
    t: float
    T_world_cam: np.ndarray
    color_path: Path
    depth_path: Path
    instances_path: Path | None = None

    def color(self) -> np.ndarray:
        """RGB image, (H, W, 3) uint8."""
        img = decode_png(self.color_path, ("RGB", "RGBA"), "an 8-bit RGB", ScanError)
        return np.ascontiguousarray(img[:, :, :3]) if img.shape[2] == 4 else img

    def depth_m(self) -> np.ndarray:
        """Depth [m], (H, W) float32; NaN where the sensor gave no reading."""
        raw = decode_png(self.depth_path, _GREY16_MODES, "a single-channel 16-bit (millimetres)", ScanError)
        raw = raw.astype(np.uint16, copy=False)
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
        raw = decode_png(self.instances_path, _GREY16_MODES, "a single-channel 16-bit instance-id", ScanError)
        return raw.astype(np.int32)


# Pillow's modes for a 16-bit grey PNG: I;16 (Pillow >= 10), I (older), I;16B (big-endian raw).
_GREY16_MODES = ("I;16", "I;16B", "I")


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
    flat = real_numbers(value, 16)
    if flat is None:
        raise ScanError(where, f"frame {i}: T_world_cam must be a list of 16 numbers (a row-major 4x4), "
                               f"got {brief(value)}")
    T = flat.reshape(4, 4)
    if not np.all(np.isfinite(T)):
        raise ScanError(where, f"frame {i}: T_world_cam contains NaN or inf")
    R = T[:3, :3]
    if np.abs(R).max() > 1 + ROTATION_ORTHONORMAL_TOL or np.abs(R @ R.T - np.eye(3)).max() > ROTATION_ORTHONORMAL_TOL \
            or np.linalg.det(R) < 0:
        raise ScanError(where, f"frame {i}: T_world_cam rotation is not a rotation matrix")
    if not np.allclose(T[3], [0, 0, 0, 1]):
        raise ScanError(where, f"frame {i}: T_world_cam last row must be [0, 0, 0, 1]")
    return T


def _intrinsics(value, where: Path) -> PinholeIntrinsics:
    if not isinstance(value, dict):
        raise ScanError(where, f"intrinsics must be an object {{width, height, fx, fy, cx, cy}}, got {brief(value)}")
    size = {}
    for key in ("width", "height"):
        v = value.get(key)
        if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= MAX_IMAGE_SIDE_PX:
            raise ScanError(where, f"intrinsics.{key} must be an integer in [1, {MAX_IMAGE_SIDE_PX}] [px], "
                                   f"got {brief(v)}")
        size[key] = v
    lens = {}
    for key in ("fx", "fy", "cx", "cy"):
        v = real_number(value.get(key))
        side = size["width"] if key in ("fx", "cx") else size["height"]
        # A focal length up to MAX_FOCAL_SIDES image sides (a 0.6 deg field of view); a principal point on the image.
        low, high = (0.0, MAX_FOCAL_SIDES * side) if key in ("fx", "fy") else (0.0, side - 1.0)
        if v is None or not (low < v <= high if key in ("fx", "fy") else low <= v <= high):
            span = f"in (0, {high:g}]" if key in ("fx", "fy") else f"in [0, {high:g}], on the image"
            raise ScanError(where, f"intrinsics.{key} must be a number {span} [px], got {brief(value.get(key))}")
        lens[key] = v
    return PinholeIntrinsics(size["width"], size["height"], lens["fx"], lens["fy"], lens["cx"], lens["cy"])


def _instance_labels(meta: dict, where: Path) -> dict[int, str]:
    labels = {}
    for key, value in optional_object(meta, "instances", where, ScanError).items():
        label = value.get("label") if isinstance(value, dict) else None
        if not (_INSTANCE_ID.fullmatch(key) and 1 <= int(key) <= MAX_INSTANCE_ID and isinstance(label, str)):
            raise ScanError(where, f"instances entry {brief(key)} must map an integer id in [1, {MAX_INSTANCE_ID}] "
                                   f"to {{\"label\": string}}, got {brief(value)}")
        labels[int(key)] = label
    return labels


def _frame(entry, i: int, root: Path, root_real: str, where: Path, K: PinholeIntrinsics, last_t: float) -> ScanFrame:
    """Frame ``i`` of scan.json, its files checked (inside the folder, PNG structure, size and format)."""
    if not isinstance(entry, dict):
        raise ScanError(where, f"frame {i} must be an object {{color, depth, t, T_world_cam}}, got {brief(entry)}")
    missing = [key for key in ("color", "depth", "t", "T_world_cam") if key not in entry]
    if missing:
        raise ScanError(where, f"frame {i} needs color, depth, t and T_world_cam; {', '.join(missing)} missing")
    t = real_number(entry["t"])
    if t is None or not math.isfinite(t) or t <= last_t:
        raise ScanError(where, f"frame {i}: t must be a finite number of seconds, increasing, got {brief(entry['t'])}"
                               + (f" after {last_t}" if math.isfinite(last_t) else ""))
    pose = _pose(entry["T_world_cam"], where, i)
    files = {}
    for key, bits, colour_types in (("color", 8, (2, 6)), ("depth", 16, (0,)), ("instances", 16, (0,))):
        if entry.get(key) is None and key == "instances":
            files[key] = None
            continue
        path = relative_file(root, entry[key], where, f"frame {i}: {key}", ScanError)
        size = folder_file(root_real, path, ScanError, "missing frame image")
        check_png(path, size, K.width, K.height, bits, colour_types, ScanError)
        files[key] = path
    return ScanFrame(i, t, pose, files["color"], files["depth"], files["instances"])


def load_scan(root: str | os.PathLike) -> Scan:
    """Read and validate a scan folder: every scan.json field's type and range, that every file lies inside
    the folder (symlinks resolved), and every PNG's structure (signature, IHDR size and format, chunk CRCs,
    IEND) without decoding it.

    Raises:
        ScanError: naming the offending file and the problem.
    """
    root = Path(root)
    if not root.is_dir():
        raise ScanError(root, "no such scan folder")
    root_real = os.path.realpath(root)
    meta_path = root / SCAN_JSON
    meta = read_json(meta_path, root_real, ScanError, "missing: not a scan folder")
    if not isinstance(meta, dict) or meta.get("format") != SCAN_FORMAT_NAME:
        got = brief(meta.get("format")) if isinstance(meta, dict) else brief(meta)
        raise ScanError(meta_path, f"format must be {SCAN_FORMAT_NAME!r}, got {got}")
    version = meta.get("version")
    if isinstance(version, bool) or version != SCAN_FORMAT_VERSION or not isinstance(version, int):
        raise ScanError(meta_path, f"version {brief(version)} is not supported (expected {SCAN_FORMAT_VERSION})")
    unit = meta.get("depth_unit_m")
    if isinstance(unit, bool) or unit != DEPTH_UNIT_M:
        raise ScanError(meta_path, f"depth_unit_m must be {DEPTH_UNIT_M} (millimetres), got {brief(unit)}")
    if not isinstance(meta.get("camera_convention", ""), str):
        raise ScanError(meta_path, f"camera_convention must be a string, got {brief(meta['camera_convention'])}")
    intrinsics = _intrinsics(meta.get("intrinsics"), meta_path)
    labels = _instance_labels(meta, meta_path)
    source = optional_object(meta, "source", meta_path, ScanError)
    anchor = None if meta.get("anchor") is None else anchor_from_json(meta["anchor"], meta_path, ScanError)
    entries = meta.get("frames")
    if not isinstance(entries, list) or not entries:
        raise ScanError(meta_path, f"frames must be a non-empty list, got {brief(entries)}")
    frames = []
    last_t = -math.inf
    for i, entry in enumerate(entries):
        frames.append(_frame(entry, i, root, root_real, meta_path, intrinsics, last_t))
        last_t = frames[-1].t
    return Scan(root, intrinsics, tuple(frames), labels, source, anchor)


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
        return publish_folder(self._tmp, self.root)

    def abort(self) -> None:
        shutil.rmtree(self._tmp, ignore_errors=True)
