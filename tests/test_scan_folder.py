"""Scan folder format: round trip, all-or-nothing writes, one clear error per bad input."""

import json
import shutil
import struct
import zlib

import cv2
import numpy as np
import pytest

from artisg.scan import ScanWriter, load_scan
from artisg.scan.folder import ScanError
from robots.camera import PinholeIntrinsics

K = PinholeIntrinsics(64, 48, 50.0, 50.0, 31.5, 23.5)
DEPTH_QUANTUM_M = 0.001


def _write(root, n=3, rng=None):
    rng = rng or np.random.default_rng(0)
    with ScanWriter(root, K, with_instances=True, source={"note": "test"}) as w:
        w.instance_labels = {1: "cabinet"}
        for i in range(n):
            depth = rng.uniform(0.5, 3.0, (48, 64))
            depth[0, 0] = np.nan
            T = np.eye(4)
            T[:3, 3] = [i, 0, 1]
            w.add(rng.integers(0, 255, (48, 64, 3), dtype=np.uint8), depth, T, 0.1 * i,
                  instances=np.ones((48, 64), np.int32))
    return root


def test_round_trip(tmp_path):
    scan = load_scan(_write(tmp_path / "s"))
    assert len(scan) == 3 and scan.has_instances and scan.instance_labels == {1: "cabinet"}
    f = scan.frames[2]
    assert f.color().shape == (48, 64, 3)
    d = f.depth_m()
    assert np.isnan(d[0, 0]) and np.nanmax(np.abs(d[1:] - np.clip(d[1:], 0.5, 3.0))) <= DEPTH_QUANTUM_M
    np.testing.assert_allclose(f.T_world_cam[:3, 3], [2, 0, 1])
    assert (f.instances() == 1).all()


def test_failed_write_leaves_nothing(tmp_path):
    with pytest.raises(RuntimeError):
        with ScanWriter(tmp_path / "s", K) as w:
            w.add(np.zeros((48, 64, 3), np.uint8), np.ones((48, 64)), np.eye(4), 0.0)
            raise RuntimeError("interrupted")
    assert list(tmp_path.iterdir()) == []


def test_refused_image_write_raises_and_publishes_nothing(tmp_path):
    """A frame the file system refuses (here its folder is gone; a full disk alike) stops the scan with a
    ScanError naming the file, and nothing is published: cv2.imwrite alone only returned False, and a
    scan with frames missing was published."""
    with pytest.raises(ScanError, match=r"depth/000001\.png: cannot be written"):
        with ScanWriter(tmp_path / "s", K) as w:
            w.add(np.zeros((48, 64, 3), np.uint8), np.ones((48, 64)), np.eye(4), 0.0)
            shutil.rmtree(w._tmp / "depth")
            w.add(np.zeros((48, 64, 3), np.uint8), np.ones((48, 64)), np.eye(4), 0.1)
    assert list(tmp_path.iterdir()) == []


def _meta(root):
    return json.loads((root / "scan.json").read_text())


def _save_meta(root, meta):
    (root / "scan.json").write_text(json.dumps(meta))


def test_missing_frame(tmp_path):
    root = _write(tmp_path / "s")
    (root / "depth" / "000001.png").unlink()
    with pytest.raises(ScanError, match=r"000001.png: missing frame image"):
        load_scan(root)


def test_mismatched_size(tmp_path):
    root = _write(tmp_path / "s")
    cv2.imwrite(str(root / "color" / "000002.png"), np.zeros((40, 64, 3), np.uint8))
    with pytest.raises(ScanError, match=r"000002.png: image is 64x40, the intrinsics say 64x48"):
        load_scan(root)


def test_depth_in_wrong_units(tmp_path):
    root = _write(tmp_path / "s")
    cv2.imwrite(str(root / "depth" / "000000.png"), np.full((48, 64), 2, np.uint16))  # metres
    scan = load_scan(root)
    with pytest.raises(ScanError, match="must be in millimetres"):
        scan.frames[0].depth_m()
    cv2.imwrite(str(root / "depth" / "000000.png"), np.full((48, 64), 200, np.uint8))
    with pytest.raises(ScanError, match="16-bit"):
        load_scan(root)


def test_nan_pose(tmp_path):
    root = _write(tmp_path / "s")
    meta = _meta(root)
    meta["frames"][1]["T_world_cam"][3] = float("nan")
    _save_meta(root, meta)
    with pytest.raises(ScanError, match="frame 1: T_world_cam contains NaN"):
        load_scan(root)


def test_not_a_rotation(tmp_path):
    root = _write(tmp_path / "s")
    meta = _meta(root)
    meta["frames"][0]["T_world_cam"][0] = 2.0
    _save_meta(root, meta)
    with pytest.raises(ScanError, match="not a rotation"):
        load_scan(root)


def test_missing_folder_and_json(tmp_path):
    with pytest.raises(ScanError, match="no such scan folder"):
        load_scan(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ScanError, match="scan.json: missing"):
        load_scan(tmp_path / "empty")


def test_writer_refuses_to_overwrite_other_folders(tmp_path):
    (tmp_path / "precious").mkdir()
    (tmp_path / "precious" / "thesis.tex").write_text("x")
    with pytest.raises(ScanError, match="refusing to overwrite"):
        ScanWriter(tmp_path / "precious", K)


def test_scan_folder_gets_ordinary_permissions(tmp_path):
    import os

    mask = os.umask(0o022)
    try:
        root = _write(tmp_path / "s", n=1)
    finally:
        os.umask(mask)
    assert root.stat().st_mode & 0o777 == 0o755
    assert (root / "scan.json").stat().st_mode & 0o777 == 0o644


# ------------------------------------------------------------------------------ hostile folders: only ScanError

def _png_with_bad_idat(good: bytes) -> bytes:
    """`good` with one byte of its compressed image data changed and that chunk's CRC recomputed: the file
    passes every structural check and fails only when decoded."""
    pos = good.index(b"IDAT") - 4
    length = struct.unpack(">I", good[pos:pos + 4])[0]
    data = bytearray(good[pos + 8:pos + 8 + length])
    data[2] ^= 0xFF  # the first deflate block header byte after the zlib header
    crc = struct.pack(">I", zlib.crc32(b"IDAT" + bytes(data)))
    return good[:pos + 8] + bytes(data) + crc + good[pos + 12 + length:]


def test_frame_path_that_is_a_folder_is_a_scan_error(tmp_path):
    """It was IsADirectoryError from the header read."""
    root = _write(tmp_path / "s")
    meta = _meta(root)
    meta["frames"][1]["color"] = "color"
    _save_meta(root, meta)
    with pytest.raises(ScanError, match=r"s/color: is not a regular file"):
        load_scan(root)


def _deep(n):
    return "[" * n + "]" * n


WRONG_TYPES = {  # scan.json change -> what the error says; each crashed or was silently accepted before
    "instances as a list": (lambda m: m.update(instances=[]), "instances must be an object or null"),
    "label not a string": (lambda m: m.update(instances={"1": {"label": 5}}), "instances entry '1'"),
    "instance id not decimal": (lambda m: m.update(instances={"+1": {"label": "x"}}), "instances entry"),
    "width as a string": (lambda m: m["intrinsics"].update(width="64"), "intrinsics.width must be an integer"),
    "fx as a bool": (lambda m: m["intrinsics"].update(fx=True), "intrinsics.fx must be a number in"),
    "intrinsics null": (lambda m: m.update(intrinsics=None), "intrinsics must be an object"),
    "t as a string": (lambda m: m["frames"][0].update(t="0.0"), "frame 0: t must be a finite number"),
    "t null": (lambda m: m["frames"][1].update(t=None), "frame 1: t must be a finite number"),
    "pose with a bool": (lambda m: m["frames"][0]["T_world_cam"].__setitem__(0, True), "16 numbers"),
    "pose with a string": (lambda m: m["frames"][0]["T_world_cam"].__setitem__(0, "1"), "16 numbers"),
    "pose 4x4 nested": (lambda m: m["frames"][0].update(T_world_cam=[[1, 0, 0, 0]] * 4), "16 numbers"),
    "huge pose number": (lambda m: m["frames"][0]["T_world_cam"].__setitem__(3, 10**400), "16 numbers"),
    "frame not an object": (lambda m: m["frames"].__setitem__(0, [1]), "frame 0 must be an object"),
    "path a number": (lambda m: m["frames"][0].update(depth=7), "frame 0: depth must be a non-empty path"),
    "empty instances path": (lambda m: m["frames"][0].update(instances=""), "frame 0: instances must be"),
    "version true": (lambda m: m.update(version=True), "version True is not supported"),
    "version 1.0": (lambda m: m.update(version=1.0), "version 1.0 is not supported"),
    "source a list": (lambda m: m.update(source=[1]), "source must be an object or null"),
    "camera_convention a number": (lambda m: m.update(camera_convention=3), "camera_convention must be a string"),
    "anchor dictionary a number": (lambda m: m.update(anchor={"dictionary": 5, "id": 40, "side_m": 0.16}),
                                   "anchor: dictionary must be"),
    "anchor side huge": (lambda m: m.update(anchor={"dictionary": "DICT_4X4_50", "id": 40, "side_m": 10**400}),
                         "anchor: side_m must be a number"),
    "lone surrogate": (lambda m: m["source"].update(note="\ud800"), "not valid Unicode"),
}

RAW_JSON = {  # scan.json text edits json.dumps cannot make
    "deep nesting": (lambda text: text.replace('"note": "test"', f'"note": {_deep(100_000)}'), "nested deeper than"),
    "nesting under the recursion limit": (lambda text: text.replace('"note": "test"', f'"note": {_deep(900)}'),
                                          "nested deeper than"),
    "5000-digit integer": (lambda text: text.replace('"version": 1', '"version": ' + "9" * 5000), "an integer of 5000 digits"),
    "NaN width": (lambda text: text.replace('"width": 64', '"width": NaN'), "intrinsics.width"),
    "Infinity t": (lambda text: text.replace('"t": 0.0', '"t": -Infinity'), "frame 0: t must be"),
    "not UTF-8": (lambda text: text.replace('"test"', '"\xff"'), "not valid JSON"),
}


@pytest.mark.parametrize("case", sorted(WRONG_TYPES))
def test_wrong_json_types_anywhere_in_the_manifest_are_scan_errors(tmp_path, case):
    change, match = WRONG_TYPES[case]
    root = _write(tmp_path / "s")
    meta = _meta(root)
    change(meta)
    _save_meta(root, meta)
    with pytest.raises(ScanError, match=match):
        load_scan(root)


@pytest.mark.parametrize("case", sorted(RAW_JSON))
def test_hostile_json_text_is_a_scan_error(tmp_path, case):
    change, match = RAW_JSON[case]
    root = _write(tmp_path / "s")
    text = change((root / "scan.json").read_text())
    (root / "scan.json").write_bytes(text.encode("utf-8", "surrogateescape").replace(b"\xc3\xbf", b"\xff"))
    with pytest.raises(ScanError, match=match):
        load_scan(root)


def test_frame_paths_outside_the_folder_are_refused(tmp_path):
    """Absolute paths, '..', and symlinks out of the folder (to a file or a folder) are refused even when they
    name a valid frame: the reader reads nothing outside the scan folder."""
    root = _write(tmp_path / "s")
    outside = tmp_path / "elsewhere"
    shutil.copytree(root / "depth", outside)
    (root / "depth" / "link.png").symlink_to(outside / "000000.png")
    (root / "ext").symlink_to(outside)
    (root / "depth" / "loop.png").symlink_to(root / "depth" / "loop.png")
    meta = _meta(root)
    for path, match in ((str(outside / "000000.png"), "must be a relative path inside the folder"),
                        ("../elsewhere/000000.png", "must be a relative path inside the folder"),
                        ("depth/../../elsewhere/000000.png", "must be a relative path inside the folder"),
                        ("depth/link.png", "outside the folder"),
                        ("ext/000000.png", "outside the folder"),
                        ("depth/loop.png", "cannot be read")):
        doc = json.loads(json.dumps(meta))
        doc["frames"][1]["depth"] = path
        _save_meta(root, doc)
        with pytest.raises(ScanError, match=match):
            load_scan(root)
    (root / "scan.json").rename(tmp_path / "scan.json")
    (root / "scan.json").symlink_to(tmp_path / "scan.json")
    with pytest.raises(ScanError, match="scan.json: resolves to .* outside the folder"):
        load_scan(root)


@pytest.mark.parametrize("damage", ["truncated", "byte flipped", "no IEND", "after IEND", "empty"])
def test_corrupt_png_is_found_when_the_folder_is_loaded(tmp_path, damage):
    """Found before, by cv2 with libpng text on stderr, only when the build reached the frame."""
    root = _write(tmp_path / "s")
    path = root / "color" / "000001.png"
    good = path.read_bytes()
    bad = {"truncated": good[:len(good) // 2], "byte flipped": good[:200] + bytes([good[200] ^ 1]) + good[201:],
           "no IEND": good[:-12], "after IEND": good + b"\0", "empty": b""}[damage]
    path.write_bytes(bad)
    with pytest.raises(ScanError, match=r"color/000001\.png: (truncated|corrupt|not a PNG)"):
        load_scan(root)


def test_decode_failure_is_a_scan_error_naming_the_file_and_silent(tmp_path, capfd):
    """A frame that passes the structural checks but cannot be decoded (or was damaged since loading) raises
    ScanError naming it, and nothing is printed: cv2.imdecode printed libpng's complaint on stderr."""
    root = _write(tmp_path / "s")
    scan = load_scan(root)
    for kind in ("color", "depth", "instances"):
        path = root / kind / "000002.png"
        path.write_bytes(_png_with_bad_idat(path.read_bytes()))
    assert len(load_scan(root)) == 3  # the structure is sound: only decoding can tell
    frame = scan.frames[2]
    for read, name in ((frame.color, "color"), (frame.depth_m, "depth"), (frame.instances, "instances")):
        with pytest.raises(ScanError, match=rf"{name}/000002\.png: cannot decode"):
            read()
    assert capfd.readouterr().err == ""


def test_frame_grown_past_the_size_limit_since_loading_is_refused_before_decoding(tmp_path, capfd):
    """Pillow warned on stderr (decompression bomb) for a header claiming 10000x10000 pixels."""
    root = _write(tmp_path / "s")
    frame = load_scan(root).frames[0]
    png = bytearray(frame.depth_path.read_bytes())
    png[16:24] = struct.pack(">II", 10_000, 10_000)
    png[29:33] = struct.pack(">I", zlib.crc32(png[12:29]))
    frame.depth_path.write_bytes(bytes(png))
    with pytest.raises(ScanError, match=r"depth/000000\.png: image is larger than 8192 px"):
        frame.depth_m()
    assert capfd.readouterr().err == ""


@pytest.mark.parametrize("key, value", [("cx", 1e300), ("cx", -1.0), ("cy", 48.0), ("fx", 1e300), ("fy", 0.0)])
def test_intrinsics_off_the_image_are_refused_at_load(tmp_path, key, value):
    """A fresh fuzz draw: cx = 1e300 loaded, and fusion failed after the work had started (NaN points)."""
    root = _write(tmp_path / "s")
    meta = json.loads((root / "scan.json").read_text())
    meta["intrinsics"][key] = value
    (root / "scan.json").write_text(json.dumps(meta))
    with pytest.raises(ScanError, match=f"intrinsics.{key} must be a number in"):
        load_scan(root)
