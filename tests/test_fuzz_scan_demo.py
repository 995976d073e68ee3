"""Hostile scan and demonstration folders: whatever is done to a small valid folder (its JSON files' values
retyped, deleted or nested, its paths pointed outside, its images damaged, before or after loading), the
reader and decoding every frame either succeed, reading nothing outside the folder, or raise the module's
own error class (ScanError, DemoError); nothing else, and nothing on stderr."""

import json
import os
import shutil
import struct
import tempfile
import zlib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from artisg.demo import DemoError, DemoWriter, load_demo
from artisg.demo import folder as demo_folder
from artisg.registration.anchor_marker import AnchorMarker
from artisg.scan import ScanWriter, load_scan
from artisg.scan.folder import ScanError
from robots.camera import PinholeIntrinsics
from robots.tracking_sphere import generate_layout, layout_to_dict
from robots.umi import T_SPHERE_TIP

K = PinholeIntrinsics(16, 12, 14.0, 14.0, 7.5, 5.5)  # tiny frames: the fuzz's cost is per file, not per pixel
N_FRAMES = 3
FPS = 10.0
ANCHOR = AnchorMarker("DICT_4X4_50", 40, 0.16)
FUZZ = settings(derandomize=True, deadline=None, max_examples=1000,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def _frames(rng):
    for i in range(N_FRAMES):
        T = np.eye(4)
        T[:3, 3] = [0.1 * i, 0.0, 1.0]
        yield i, rng.integers(0, 255, (12, 16, 3), dtype=np.uint8), rng.uniform(0.5, 3.0, (12, 16)), T


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """A valid scan folder (with instances and an anchor) and a valid demonstration folder."""
    root = tmp_path_factory.mktemp("fuzz_base")
    rng = np.random.default_rng(0)
    with ScanWriter(root / "scan", K, with_instances=True, source={"note": "fuzz"}, anchor=ANCHOR) as w:
        w.instance_labels = {1: "cabinet", 2: "drawer"}
        for i, color, depth, T in _frames(rng):
            w.add(color, depth, T, 0.1 * i, instances=np.full((12, 16), 1 + i % 2, np.int32))
    with DemoWriter(root / "demo", K, fps=FPS, registration="anchor", anchor=ANCHOR, sphere_layout=generate_layout(),
                    T_sphere_tip=T_SPHERE_TIP, recording={"view": "static"}) as w:
        for i, color, depth, T in _frames(rng):
            w.add(color, depth, T, index=2 * i, grasped=i > 0)
    assert len(load_scan(root / "scan")) == N_FRAMES and len(load_demo(root / "demo")) == N_FRAMES
    return root


# ------------------------------------------------------------------------------------------ mutations

class Raw:
    """JSON text spliced in where json.dumps cannot write it."""

    def __init__(self, text):
        self.text = text


RAW_TOKENS = ["NaN", "Infinity", "-Infinity", "1e400", "-0", "9" * 5000, "[" * 3000 + "]" * 3000,
              "[" * 40 + "1" + "]" * 40, '"\\ud800"', '"\\u0000"', "1.0000000000000002"]
ESCAPES = ["/etc/hostname", "../outside.png", "color/../../outside.png", "link_out.png", "dir_out/outside.png",
           "loop.png", "color", ".", "", "color/000000.png\x00", "\\..\\outside.png", "depth/000000.png"]
JSON_VALUES = st.one_of(
    st.none(), st.booleans(), st.integers(-2**70, 2**70), st.integers(-3, 3),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=6), st.sampled_from(ESCAPES),
    st.just([]), st.just({}), st.lists(st.integers(-2, 2), max_size=17),
    st.lists(st.floats(allow_nan=False, width=16), min_size=16, max_size=16),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
    st.sampled_from(RAW_TOKENS).map(Raw),
)


def _dump(doc) -> bytes:
    raws = []

    def default(obj):
        raws.append(obj.text)
        return f"@@RAW{len(raws) - 1}@@"

    text = json.dumps(doc, default=default)
    for k, raw in enumerate(raws):
        text = text.replace(f'"@@RAW{k}@@"', raw)
    return text.encode("utf-8", "surrogatepass")


def _mutate_json(data, path: Path) -> None:
    try:
        doc = json.loads(path.read_bytes())
    except (ValueError, RecursionError):  # an earlier mutation broke the file already
        return
    action = data.draw(st.sampled_from(["replace", "replace", "replace", "delete", "wrap", "stringify", "text"]))
    if action == "text":  # the file itself: cut, garbage, not UTF-8
        raw = path.read_bytes()
        path.write_bytes(data.draw(st.sampled_from([raw[:len(raw) // 2], b"", b"\xff\xfe garbage", b"null",
                                                    raw.replace(b'"', b"'", 1)])))
        return
    parent, key, node = None, None, doc
    for _ in range(data.draw(st.integers(0, 5))):
        if not isinstance(node, (dict, list)) or not node:
            break
        parent = node
        key = data.draw(st.sampled_from(sorted(node) if isinstance(node, dict) else range(len(node))))
        node = node[key]
    if parent is None:
        doc = data.draw(JSON_VALUES) if action != "wrap" else [doc]
    elif action == "delete":
        del parent[key]
    elif action == "wrap":
        parent[key] = [node]
    elif action == "stringify":
        parent[key] = str(node)
    else:
        parent[key] = data.draw(JSON_VALUES)
    path.write_bytes(_dump(doc))


def _fix_crc(png: bytearray, pos: int) -> None:
    """Recompute the CRC of the chunk starting at byte `pos`."""
    length = struct.unpack(">I", png[pos:pos + 4])[0]
    png[pos + 8 + length:pos + 12 + length] = struct.pack(">I", zlib.crc32(png[pos + 4:pos + 8 + length]))


def _mutate_image(data, path: Path, outside: Path) -> None:
    if path.is_symlink() or not path.is_file():  # an earlier mutation replaced it
        return
    raw = bytearray(path.read_bytes())
    action = data.draw(st.sampled_from(["flip", "flip_fix_crc", "truncate", "folder", "empty", "append", "symlink",
                                        "swap"]))
    if action in ("folder", "symlink"):
        path.unlink()
        path.mkdir() if action == "folder" else path.symlink_to(outside)
        return
    if not raw and action in ("flip", "flip_fix_crc", "truncate"):  # emptied by an earlier mutation
        return
    if action == "flip":
        for _ in range(data.draw(st.integers(1, 3))):
            raw[data.draw(st.integers(0, len(raw) - 1))] ^= data.draw(st.integers(1, 255))
    elif action == "flip_fix_crc":  # damage that only decoding can find: any chunk, its CRC made right again
        starts, pos = [], 8
        while pos + 12 <= len(raw):
            starts.append(pos)
            pos += 12 + struct.unpack(">I", raw[pos:pos + 4])[0]
        pos = data.draw(st.sampled_from(starts)) if starts else 0
        length = struct.unpack(">I", raw[pos:pos + 4])[0] if starts else 0
        if length and pos + 12 + length <= len(raw):
            raw[pos + 8 + data.draw(st.integers(0, length - 1))] ^= data.draw(st.integers(1, 255))
            _fix_crc(raw, pos)
    elif action == "truncate":
        raw = raw[:data.draw(st.integers(0, len(raw) - 1))]
    elif action == "empty":
        raw = bytearray()
    elif action == "append":
        raw += data.draw(st.binary(min_size=1, max_size=16))
    else:  # another kind of frame (colour for depth, or the reverse): valid PNG, wrong format
        other = path.parent.parent / ("depth" if path.parent.name == "color" else "color") / path.name
        if other.is_file():
            raw = bytearray(other.read_bytes())
    path.write_bytes(bytes(raw))


def _prepare(work: Path, src: Path) -> tuple[Path, Path]:
    root = shutil.copytree(src, work / "folder", symlinks=True)
    outside = work / "outside.png"
    shutil.copy(root / "depth" / "000000.png", outside)  # a valid frame, outside the folder
    (root / "link_out.png").symlink_to(outside)
    (root / "dir_out").symlink_to(work)
    (root / "loop.png").symlink_to(root / "loop.png")
    return root, outside


def _decode_all(frames) -> None:
    for frame in frames:
        frame.color()
        frame.depth_m()
        if frame.instances_path is not None:
            frame.instances()


def _assert_inside(root: Path, frames) -> None:
    real = os.path.realpath(root)
    for f in frames:
        for p in (f.color_path, f.depth_path, f.instances_path):
            assert p is None or os.path.realpath(p).startswith(real + os.sep), p


def _fuzz(data, src: Path, jsons: list[str], load, error) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        root, outside = _prepare(Path(tmp), src)
        images = sorted(str(p.relative_to(root)) for kind in ("color", "depth", "instances")
                        for p in (root / kind).glob("*.png"))
        after = []
        for _ in range(data.draw(st.integers(1, 3))):
            if data.draw(st.booleans()):
                _mutate_json(data, root / data.draw(st.sampled_from(jsons)))
            elif data.draw(st.integers(0, 3)) == 0:  # damage a frame after the folder was loaded
                after.append(data.draw(st.sampled_from(images)))
            else:
                _mutate_image(data, root / data.draw(st.sampled_from(images)), outside)
        try:
            loaded = load(root)
            _assert_inside(root, loaded.frames)
            for rel in after:
                _mutate_image(data, root / rel, outside)
            _decode_all(loaded.frames)
        except error:
            pass


@pytest.mark.filterwarnings("error")  # a warning is printed on stderr outside pytest: it fails too
@FUZZ
@given(data=st.data())
def test_scan_reader_raises_only_scan_errors(base, capfd, data):
    _fuzz(data, base / "scan", ["scan.json"], load_scan, ScanError)
    assert capfd.readouterr().err == ""


@pytest.mark.filterwarnings("error")
@FUZZ
@given(data=st.data())
def test_demo_reader_raises_only_demo_errors(base, capfd, data):
    _fuzz(data, base / "demo", [demo_folder.DEMO_JSON, "scan.json", demo_folder.LAYOUT_JSON], load_demo, DemoError)
    assert capfd.readouterr().err == ""


# ------------------------------------------------------------------------------------------ the demo reader

def _demo_copy(base, tmp_path):
    return shutil.copytree(base / "demo", tmp_path / "demo")


DEMO_JSON_CASES = {  # demo.json change -> what the error says; each crashed or was silently accepted before
    "anchor dictionary a number": (lambda m: m["anchor"].update(dictionary=5), "anchor: dictionary must be"),
    "anchor side huge": (lambda m: m["anchor"].update(side_m=10**400), "anchor: side_m must be"),
    "tip pose as strings": (lambda m: m["gripper"].update(T_sphere_tip=[str(x) for x in m["gripper"]["T_sphere_tip"]]),
                            "gripper.T_sphere_tip must be a list of 16 numbers"),
    "huge stream index": (lambda m: m["frames"][1].update(index=10**400), "frame 1 needs an integer index"),
    "version true": (lambda m: m.update(version=True), "version True is not supported"),
    "fps huge": (lambda m: m.update(fps=10**400), "fps must be a number"),
    "recording a list": (lambda m: m.update(recording=[]), "recording must be an object or null"),
    "other layout file": (lambda m: m["gripper"].update(sphere_layout="/etc/hostname"), "sphere_layout must be"),
}


@pytest.mark.parametrize("case", sorted(DEMO_JSON_CASES))
def test_demo_json_types_are_checked(base, tmp_path, case):
    change, match = DEMO_JSON_CASES[case]
    root = _demo_copy(base, tmp_path)
    path = root / demo_folder.DEMO_JSON
    meta = json.loads(path.read_text())
    change(meta)
    path.write_text(json.dumps(meta))
    with pytest.raises(DemoError, match=match):
        load_demo(root)


def test_demo_files_outside_the_folder_and_hostile_layouts_are_demo_errors(base, tmp_path):
    root = _demo_copy(base, tmp_path)
    layout = root / demo_folder.LAYOUT_JSON
    good = layout.read_text()
    shutil.copy(layout, tmp_path / "layout.json")
    layout.unlink()
    layout.symlink_to(tmp_path / "layout.json")
    with pytest.raises(DemoError, match="sphere_layout.json: resolves to .* outside the folder"):
        load_demo(root)
    layout.unlink()
    for text, match in (("[" * 100_000 + "]" * 100_000, "nested deeper than"),
                        (good.replace('"units"', '"x": ' + "[" * 900 + "]" * 900 + ', "units"'), "nested deeper than"),
                        (json.dumps({**layout_to_dict(generate_layout()), "markers": [
                            {"id": 0, "corners": [[10**400, 0, 0]] * 4, "normal": [0, 0, 1]}]}), "corners/normal")):
        layout.write_text(text)
        with pytest.raises(DemoError, match=match):
            load_demo(root)


def test_demo_frame_decode_failure_is_a_demo_error(base, tmp_path, capfd):
    root = _demo_copy(base, tmp_path)
    demo = load_demo(root)
    path = root / "depth" / "000001.png"
    raw = bytearray(path.read_bytes())
    raw[8 + 25 + 8 + 2] ^= 0xFF  # inside the first IDAT chunk after IHDR (8 signature + 25 IHDR + 8 head)
    _fix_crc(raw, 8 + 25)
    path.write_bytes(bytes(raw))
    with pytest.raises(DemoError, match=r"depth/000001\.png: cannot decode"):
        demo.frames[1].depth_m()
    assert capfd.readouterr().err == ""
