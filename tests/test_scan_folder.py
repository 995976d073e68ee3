"""Scan folder format: round trip, all-or-nothing writes, one clear error per bad input."""

import json
import shutil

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
