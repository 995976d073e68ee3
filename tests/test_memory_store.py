"""Graph memory: round trip, atomic save, and one clear error for each kind of bad file."""

import io
import json
import re
import os
import struct
import tracemalloc
import zipfile

import numpy as np
import pytest

from artisg.errors import ArtisgError, GraphError, MemoryFileError
from artisg.memory import Articulation, ElementNode, ObjectNode, SceneGraph, load_graph, save_graph
from artisg.memory import store

EXACT = 0.0  # round trip must be bit-exact


def test_round_trip_is_exact(graph, tmp_path):
    path = save_graph(graph, tmp_path / "g.npz")
    back = load_graph(path)
    assert list(back.objects) == list(graph.objects)
    assert list(back.elements) == list(graph.elements)
    assert back.edges == graph.edges
    assert back.meta == graph.meta
    for a, b in zip(graph.objects.values(), back.objects.values()):
        assert a.label == b.label
        np.testing.assert_array_equal(a.points, b.points)
        np.testing.assert_array_equal(a.feature, b.feature)
    for a, b in zip(graph.elements.values(), back.elements.values()):
        assert (a.label, a.parent_id, a.source, a.n_demonstrations) == (b.label, b.parent_id, b.source, b.n_demonstrations)
        np.testing.assert_array_equal(a.points, b.points)
        assert (a.articulation is None) == (b.articulation is None)
        if a.articulation is not None:
            assert a.articulation.type == b.articulation.type
            np.testing.assert_allclose(a.articulation.axis_point, b.articulation.axis_point, atol=EXACT)
            np.testing.assert_allclose(a.articulation.axis_direction, b.articulation.axis_direction, atol=EXACT)
            assert a.articulation.range == b.articulation.range
        assert (a.trajectory is None) == (b.trajectory is None)
        if a.trajectory is not None:
            np.testing.assert_array_equal(a.trajectory.poses, b.trajectory.poses)
            np.testing.assert_array_equal(a.trajectory.t, b.trajectory.t)
            np.testing.assert_array_equal(a.trajectory.quality, b.trajectory.quality)


def test_file_needs_no_pickle(graph, tmp_path):
    path = save_graph(graph, tmp_path / "g.npz")
    with np.load(path, allow_pickle=False) as archive:
        for key in archive.files:
            assert archive[key].dtype != object


def test_crash_during_save_keeps_previous_memory(graph, tmp_path, monkeypatch):
    path = save_graph(graph, tmp_path / "g.npz")
    before = path.read_bytes()

    def exploding_savez(f, **arrays):
        f.write(b"PK\x03\x04 half an archive")
        raise RuntimeError("power cut")

    monkeypatch.setattr(store.np, "savez_compressed", exploding_savez)
    graph.objects["cabinet_0"].label = "changed"
    with pytest.raises(RuntimeError, match="power cut"):
        save_graph(graph, path)
    assert path.read_bytes() == before
    assert os.listdir(tmp_path) == ["g.npz"], "no temporary file may be left behind"
    assert load_graph(path).objects["cabinet_0"].label == "cabinet"


def _rewrite(path, mutate_structure=None, mutate_arrays=None):
    """Rewrite a valid memory file with a mutated structure and/or arrays."""
    with np.load(path, allow_pickle=False) as archive:
        arrays = {k: archive[k] for k in archive.files}
    structure = json.loads(arrays["graph.json"].tobytes().decode())
    if mutate_structure:
        mutate_structure(structure)
    if mutate_arrays:
        mutate_arrays(arrays)
    arrays["graph.json"] = np.frombuffer(json.dumps(structure).encode(), dtype=np.uint8)
    with open(path, "wb") as f:
        np.savez(f, **arrays)


def _set(path_keys, value):
    def mutate(s):
        node = s
        for k in path_keys[:-1]:
            node = node[k]
        node[path_keys[-1]] = value
    return mutate


BAD_STRUCTURES = {
    "wrong version": (_set(["version"], 99), "version 99 is not supported"),
    "wrong format": (_set(["format"], "something-else"), "format is 'something-else'"),
    "quaternion order": (_set(["quaternion_order"], "wxyz"), "quaternion order 'wxyz'"),
    "dangling edge": (_set(["edges", 0, "object"], "fridge_9"), "missing object 'fridge_9'"),
    "edge to missing element": (lambda s: s["edges"].append({"element": "ghost", "object": "cabinet_0"}), "missing element"),
    "element without edge": (lambda s: s["edges"].pop(1), "has no edge"),
    "two parents": (lambda s: s["edges"].append({"element": "cabinet_0/handle_0", "object": "microwave_0"}), "more than one edge"),
    "NaN axis": (_set(["elements", 0, "articulation", "axis_point"], [float("nan"), 0, 0]), "NaN is not allowed"),
    "zero direction": (_set(["elements", 0, "articulation", "axis_direction"], [0, 0, 0]), "zero length"),
    "bad joint type": (_set(["elements", 1, "articulation", "type"], "screw"), "'screw' is not one of"),
    "missing array": (_set(["objects", 0, "points"], "nope"), "array 'nope' is missing"),
    "duplicate id": (_set(["objects", 1, "id"], "cabinet_0"), "duplicate node id"),
    "missing key": (lambda s: s["objects"][0].pop("label"), "malformed structure"),
    "objects not a list": (_set(["objects"], {"a": 1}), "'objects' must be a JSON list"),
    "joint state beyond the range": (_set(["elements", 0, "joint_state"], 1.5), "joint_state 1.5 rad is outside [0, 1.2]"),
    "negative joint state": (_set(["elements", 1, "joint_state"], -0.01), "joint_state -0.01 m is outside [0, 0.3]"),
    "joint state a string": (_set(["elements", 0, "joint_state"], "0.5"), "joint_state must be a finite number"),
    "joint state a boolean": (_set(["elements", 0, "joint_state"], True), "joint_state must be a finite number"),
    "joint state null": (_set(["elements", 0, "joint_state"], None), "joint_state must be a finite number"),
}


@pytest.mark.parametrize("case", sorted(BAD_STRUCTURES))
def test_inconsistent_file_gives_one_clear_error(graph, tmp_path, case):
    mutate, expected = BAD_STRUCTURES[case]
    path = save_graph(graph, tmp_path / "g.npz")
    _rewrite(path, mutate_structure=mutate)
    with pytest.raises(MemoryFileError) as info:
        load_graph(path)
    message = str(info.value)
    assert message.startswith(str(path)), message
    assert expected in message, message
    assert "\n" not in message


BAD_ARRAYS = {
    "NaN points": (lambda a: a.__setitem__("o0.points", np.full((3, 3), np.nan, np.float32)), "NaN"),
    "wrong point shape": (lambda a: a.__setitem__("e0.points", np.zeros((4, 2), np.float32)), "shape (N, 3)"),
    "trajectory shape": (lambda a: a.__setitem__("e0.traj_poses", np.zeros((30, 6))), "shape (30, 7)"),
    "non-unit quaternion": (lambda a: a.__setitem__("e0.traj_poses", np.ones((30, 7))), "is not unit"),
    "time goes back": (lambda a: a.__setitem__("e0.traj_t", np.linspace(3.0, 0.0, 30)), "strictly increasing"),
    "feature dims differ": (lambda a: a.__setitem__("o1.feature", np.zeros(3, np.float32)), "dimension"),
}


@pytest.mark.parametrize("case", sorted(BAD_ARRAYS))
def test_bad_arrays_give_one_clear_error(graph, tmp_path, case):
    mutate, expected = BAD_ARRAYS[case]
    path = save_graph(graph, tmp_path / "g.npz")
    _rewrite(path, mutate_arrays=mutate)
    with pytest.raises(MemoryFileError, match=re.escape(expected)):
        load_graph(path)


def test_pickled_array_is_refused(graph, tmp_path):
    path = save_graph(graph, tmp_path / "g.npz")
    _rewrite(path, mutate_arrays=lambda a: a.__setitem__("o0.points", np.array([{"evil": 1}], dtype=object)))
    with pytest.raises(MemoryFileError, match=re.escape("pickled (object) data")):
        load_graph(path)


def test_truncated_file(graph, tmp_path):
    path = save_graph(graph, tmp_path / "g.npz")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(MemoryFileError, match="corrupt or truncated"):
        load_graph(path)


def test_not_an_archive(tmp_path):
    path = tmp_path / "g.npz"
    path.write_bytes(b"this is not a memory file")
    with pytest.raises(MemoryFileError, match=re.escape("not an .npz (zip) archive")):
        load_graph(path)


def test_invalid_json(graph, tmp_path):
    path = tmp_path / "g.npz"
    with open(path, "wb") as f:
        np.savez(f, **{"graph.json": np.frombuffer(b"{not json", dtype=np.uint8)})
    with pytest.raises(MemoryFileError, match="not valid JSON"):
        load_graph(path)


def test_plain_npz_without_structure(tmp_path):
    path = tmp_path / "g.npz"
    np.savez(path, x=np.zeros(3))
    with pytest.raises(MemoryFileError, match="not an ArtiSG memory file"):
        load_graph(path)


def test_missing_file(tmp_path):
    with pytest.raises(MemoryFileError, match="no such memory file"):
        load_graph(tmp_path / "absent.npz")


def test_errors_share_one_root():
    assert issubclass(MemoryFileError, ArtisgError)
    assert issubclass(GraphError, ArtisgError)


def test_graph_invariants_are_enforced_when_building():
    g = SceneGraph()
    g.add_object(ObjectNode("a", "cabinet"))
    with pytest.raises(GraphError, match="missing parent"):
        g.add_element(ElementNode("h", "handle", "b"))
    with pytest.raises(GraphError, match="duplicate"):
        g.add_object(ObjectNode("a", "drawer"))
    with pytest.raises(GraphError, match="zero length"):
        Articulation("revolute", [0, 0, 0], [0, 0, 0])
    with pytest.raises(GraphError, match="not allowed"):
        ObjectNode("bad id with spaces", "cabinet")
    direction = Articulation("prismatic", [0, 0, 0], [0, 3.0, 4.0]).axis_direction
    np.testing.assert_allclose(np.linalg.norm(direction), 1.0, atol=1e-12)


def test_summary_lists_objects_elements_and_articulations(graph):
    text = graph.summary()
    assert "2 objects, 3 elements (3 articulated, 1 discovered by interaction)" in text
    assert "cabinet_0/handle_0 [handle]" in text
    assert "revolute: axis point" in text
    assert "discovered by interaction" in text


def test_saved_files_get_ordinary_permissions(graph, tmp_path):
    mask = os.umask(0o022)
    try:
        path = save_graph(graph, tmp_path / "g.npz")
    finally:
        os.umask(mask)
    assert path.stat().st_mode & 0o777 == 0o644


# --- hostile files: each must give one MemoryFileError naming the file and the problem -------------------------

# A hostile file may make the loader allocate at most this much beyond the valid memory it refuses [bytes].
LOAD_PEAK_BYTES = 32 * 2**20
_CENTRAL = b"PK\x01\x02"  # signature of a zip central-directory entry


def _central_entries(data: bytes) -> dict[str, int]:
    """Offset of each member's central-directory entry in the archive's bytes."""
    out, at = {}, data.find(_CENTRAL)
    while at >= 0:
        n = struct.unpack_from("<H", data, at + 28)[0]
        out[data[at + 46:at + 46 + n].decode()] = at
        at = data.find(_CENTRAL, at + 46 + n)
    return out


def _patch_central(path, member, field_offset, fmt, value):
    """Overwrite one field of `member`'s central-directory entry (flags +8, method +10, file size +24)."""
    data = bytearray(path.read_bytes())
    struct.pack_into(fmt, data, _central_entries(bytes(data))[member] + field_offset, value)
    path.write_bytes(bytes(data))


def _flip_in_member(path, member, where=0.5):
    """Flip one byte of `member`'s stored (compressed) data."""
    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as z:
        info = z.getinfo(member)
    n, m = struct.unpack_from("<HH", data, info.header_offset + 26)
    data[info.header_offset + 30 + n + m + int(info.compress_size * where)] ^= 0xFF
    path.write_bytes(bytes(data))


def _rewrite_text(path, edit):
    """Rewrite graph.json of a valid memory file as edit(text)."""
    with np.load(path, allow_pickle=False) as archive:
        arrays = {k: archive[k] for k in archive.files}
    text = edit(arrays["graph.json"].tobytes().decode())
    arrays["graph.json"] = np.frombuffer(text.encode(), dtype=np.uint8)
    with open(path, "wb") as f:
        np.savez_compressed(f, **arrays)


def _replace_member(path, member, write):
    """Rewrite the archive with `member` replaced by what write(f) streams into it."""
    src = path.read_bytes()
    with zipfile.ZipFile(io.BytesIO(src)) as zin, \
            zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as zout:
        for info in zin.infolist():
            if info.filename == member:
                with zout.open(member, "w", force_zip64=True) as f:
                    write(f)
            else:
                zout.writestr(info, zin.read(info))


def _npy_header(shape, descr="<f4", fortran_order=False) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": descr, "fortran_order": fortran_order, "shape": shape})
    return buf.getvalue()


def _load_error(path) -> str:
    with pytest.raises(MemoryFileError) as info:
        load_graph(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ") and "\n" not in message, message
    return message


ARCHIVE_DAMAGE = {
    "flipped byte early in graph.json": (lambda p: _flip_in_member(p, "graph.json.npy", 0.1), "corrupt"),  # zlib.error
    "flipped byte mid graph.json": (lambda p: _flip_in_member(p, "graph.json.npy", 0.5), "corrupt"),  # bad CRC
    "flipped byte in compressed points": (lambda p: _flip_in_member(p, "o0.points.npy", 0.3), "corrupt"),
    "unknown compression method": (lambda p: _patch_central(p, "graph.json.npy", 10, "<H", 99),
                                   "compression method 99"),
    "lzma compression method": (lambda p: _patch_central(p, "o0.points.npy", 10, "<H", 14), "compression method 14"),
    "encrypted flag": (lambda p: _patch_central(p, "graph.json.npy", 8, "<H", 1), "encrypted"),
    "patched-data flag": (lambda p: _patch_central(p, "graph.json.npy", 8, "<H", 0x20), "corrupt"),
    "size smaller than the data": (lambda p: _patch_central(p, "graph.json.npy", 24, "<L", 100), "corrupt"),
}


@pytest.mark.parametrize("case", sorted(ARCHIVE_DAMAGE))
def test_damaged_archive_gives_one_clear_error(graph, tmp_path, case):
    damage, expected = ARCHIVE_DAMAGE[case]
    path = save_graph(graph, tmp_path / "g.npz")
    damage(path)
    assert expected in _load_error(path)


def _text_sub(old, new, count=1):
    def edit(text):
        assert old in text, old
        return text.replace(old, new, count)
    return edit


BAD_JSON_VALUES = {
    "string n_demonstrations": (_set(["elements", 0, "n_demonstrations"], "x"), "n_demonstrations must be an integer"),
    "string range": (_set(["elements", 0, "articulation", "range"], "abc"), "range must be a finite number"),
    "string axis point": (_set(["elements", 0, "articulation", "axis_point"], ["a", "b", "c"]), "axis_point must be"),
    "list range": (_set(["elements", 0, "articulation", "range"], [1.0]), "range must be a finite number"),
    "axis of 2": (_set(["elements", 0, "articulation", "axis_direction"], [0, 1]), "list of 3 numbers"),
    "articulation not an object": (_set(["elements", 0, "articulation"], "revolute"), "must be a JSON object"),
    "edge not an object": (_set(["edges", 0], ["a", "b"]), "edges[0] must be a JSON object"),
    "array name not a string": (_set(["objects", 0, "points"], 7), "points must be a string"),
    "meta a list": (_set(["meta"], [1, 2]), "meta must be a JSON object"),
}
BAD_JSON_TEXT = {
    "NaN": (_text_sub('"range": 1.2', '"range": NaN'), "NaN is not allowed; numbers must be finite"),
    "Infinity": (_text_sub('"range": 1.2', '"range": -Infinity'), "-Infinity is not allowed"),
    "1e400": (_text_sub('"range": 1.2', '"range": 1e400'), "beyond a 64-bit float"),
    "huge integer": (_text_sub('"n_demonstrations": 1', '"n_demonstrations": 1' + "0" * 30),
                     "integers are allowed up to"),
    "integer past Python's digit limit": (_text_sub('"n_demonstrations": 1', '"n_demonstrations": 1' + "0" * 5000),
                                          "integers are allowed up to"),
    "100k-deep nesting": (_text_sub('"seed": 0', '"seed": ' + "[" * 100_000 + "]" * 100_000), "nested deeper than"),
    "meta nested 100 deep": (_text_sub('"seed": 0', '"seed": ' + "[" * 100 + "]" * 100), "nested deeper than"),
    "lone surrogate": (_text_sub('"label": "cabinet"', '"label": "\\ud800"'), "not valid Unicode"),
    "not UTF-8": (lambda text: text, "not UTF-8"),  # replaced below: bytes that are not UTF-8
}


@pytest.mark.parametrize("case", sorted(BAD_JSON_VALUES))
def test_wrong_json_types_give_one_clear_error(graph, tmp_path, case):
    mutate, expected = BAD_JSON_VALUES[case]
    path = save_graph(graph, tmp_path / "g.npz")
    _rewrite(path, mutate_structure=mutate)
    assert expected in _load_error(path)


@pytest.mark.parametrize("case", sorted(BAD_JSON_TEXT))
def test_json_numbers_and_nesting_are_refused(graph, tmp_path, case):
    edit, expected = BAD_JSON_TEXT[case]
    path = save_graph(graph, tmp_path / "g.npz")
    if case == "not UTF-8":
        with open(path, "wb") as f:
            np.savez(f, **{"graph.json": np.frombuffer(b'{"format": "\xff"}', dtype=np.uint8)})
    else:
        _rewrite_text(path, edit)
    assert expected in _load_error(path)


def test_forged_npy_header_and_zip_bomb_allocate_nothing_big(graph, tmp_path):
    """A header claiming 10.9 TiB, a member declared 770 MB, and a real 260 MiB bomb (a ~260 kB file)."""
    def forged_header(f):
        f.write(_npy_header((10**12, 3)))  # 10**12 x 3 float32 = 10.9 TiB
        f.write(np.zeros((4, 3), np.float32).tobytes())

    def bomb(f):
        rows = (store.MAX_MEMBER_BYTES + 4 * 2**20) // 12
        f.write(_npy_header((rows, 3)))
        chunk = bytes(12 * 2**16)
        for _ in range(rows // 2**16):
            f.write(chunk)
        f.write(bytes(12 * (rows % 2**16)))

    cases = {
        "forged header": (lambda p: _replace_member(p, "o0.points.npy", forged_header), "header declares shape"),
        "declared 770 MB": (lambda p: _patch_central(p, "o0.points.npy", 24, "<L", 770 * 10**6), "declare"),
        "three members of 200 MB": (
            lambda p: [_patch_central(p, m, 24, "<L", 200 * 10**6) for m in ("o0.points.npy", "o1.points.npy",
                                                                             "e0.points.npy")], "declare"),
        "real bomb": (lambda p: _replace_member(p, "o1.points.npy", bomb), "over the limit"),
    }
    for name, (forge, expected) in cases.items():
        path = save_graph(graph, tmp_path / f"{name}.npz")
        forge(path)
        assert path.stat().st_size < 2 * 2**20, name
        tracemalloc.start()
        try:
            message = _load_error(path)
            _, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
        assert expected in message, (name, message)
        assert peak < LOAD_PEAK_BYTES, (name, peak)


def test_a_json_naming_one_member_many_times_is_refused(graph, tmp_path, monkeypatch):
    """Every read counts against the total: four reads of a 0.4 MiB member exceed a 1 MiB limit."""
    monkeypatch.setattr(store, "MAX_TOTAL_BYTES", 2**20)
    path = save_graph(graph, tmp_path / "g.npz")
    _rewrite(path, mutate_arrays=lambda a: a.__setitem__("o0.points", np.zeros((2**15, 3), np.float32)))
    _rewrite(path, mutate_structure=lambda s: [e.__setitem__("points", "o0.points") for e in s["elements"]])
    assert "over the limit" in _load_error(path)


BAD_META = {
    "scan_source a string": ({"scan_source": "kitchen"}, "meta 'scan_source' must be an object"),
    "scan_source seed a string": ({"scan_source": {"scene": "kitchen", "seed": "3"}}, "'seed' must be an integer"),
    "scan_source scene a number": ({"scan_source": {"scene": 4}}, "'scene' must be a string"),
    "feature_encoder a number": ({"feature_encoder": 5}, "'feature_encoder' must be a string"),
    "image_encoder a list": ({"image_encoder": ["clip"]}, "'image_encoder' must be a string"),
    "selected_frames of strings": ({"selected_frames": {"cabinet_0": ["x"]}}, "list of integer frame indices"),
    "anchor a list": ({"anchor": [1, 2]}, "'anchor' must be an object"),
    "anchor pose of 3": ({"anchor": {"T_world_anchor": [1, 2, 3]}}, "T_world_anchor"),
}


@pytest.mark.parametrize("case", sorted(BAD_META))
def test_meta_keys_the_pipeline_reads_are_type_checked(graph, tmp_path, case):
    meta, expected = BAD_META[case]
    path = save_graph(graph, tmp_path / "g.npz")
    _rewrite(path, mutate_structure=lambda s: s["meta"].update(meta))
    assert expected in _load_error(path)


def _rename_object(old, new):
    def mutate(s):
        for o in s["objects"]:
            o["id"] = new if o["id"] == old else o["id"]
        for e in s["edges"]:
            e["object"] = new if e["object"] == old else e["object"]
    return mutate


LOOSE_VALUES = {
    "version true": (_set(["version"], True), "version True is not supported"),
    "version 1.0": (_set(["version"], 1.0), "version 1.0 is not supported"),
    "range as string 1.5": (_set(["elements", 0, "articulation", "range"], "1.5"), "range must be a finite number"),
    "2.7 demonstrations": (_set(["elements", 0, "n_demonstrations"], 2.7), "n_demonstrations must be an integer"),
    "true demonstrations": (_set(["elements", 0, "n_demonstrations"], True), "n_demonstrations must be an integer"),
    "id with a final newline": (_rename_object("cabinet_0", "cabinet_0\n"), "is not allowed"),
    "id with a space": (_rename_object("cabinet_0", "cabinet 0"), "is not allowed"),
    "id of 129 characters": (_rename_object("cabinet_0", "c" * 129), "is not allowed"),
    "source a list": (_set(["elements", 0, "source"], ["seen"]), "source must be a string"),
}


@pytest.mark.parametrize("case", sorted(LOOSE_VALUES))
def test_loose_values_are_refused(graph, tmp_path, case):
    mutate, expected = LOOSE_VALUES[case]
    path = save_graph(graph, tmp_path / "g.npz")
    _rewrite(path, mutate_structure=mutate)
    assert expected in _load_error(path)


@pytest.mark.parametrize("dtype", [bool, np.int32, np.int64, np.uint8, np.complex64, "datetime64[s]",
                                   "timedelta64[ms]", "U4", "S4", [("x", "<f4"), ("y", "<f4"), ("z", "<f4")],
                                   np.longdouble])
@pytest.mark.parametrize("member", ["o0.points", "o0.feature", "e0.traj_poses"])
def test_arrays_must_be_real_floating_point(graph, tmp_path, member, dtype):
    path = save_graph(graph, tmp_path / "g.npz")

    def mutate(arrays):
        arrays[member] = np.zeros(arrays[member].shape[:1] if np.dtype(dtype).names else arrays[member].shape,
                                  dtype=dtype)

    _rewrite(path, mutate_arrays=mutate)
    assert "allowed: real floating point" in _load_error(path)


def test_in_memory_nodes_refuse_non_real_values():
    with pytest.raises(GraphError, match="must hold real numbers"):
        ObjectNode("a", "cabinet", points=np.array([["1", "2", "3"]]))
    with pytest.raises(GraphError, match="must hold real numbers"):
        ObjectNode("a", "cabinet", points=np.ones((2, 3), dtype=bool))
    with pytest.raises(GraphError, match="must hold real numbers"):
        Articulation("revolute", ["1", "2", "3"], [0, 0, 1])
    with pytest.raises(GraphError, match="range must be a real number"):
        Articulation("revolute", [0, 0, 0], [0, 0, 1], range="1.5")
    with pytest.raises(GraphError, match="n_demonstrations must be an integer"):
        ElementNode("h", "handle", "a", n_demonstrations=2.7)
    assert ElementNode("h", "handle", "a", n_demonstrations=np.int64(2)).n_demonstrations == 2
    huge = Articulation("revolute", [0, 0, 0], [1e300, 1e300, 0]).axis_direction  # its norm overflows
    np.testing.assert_allclose(huge, [0.5**0.5, 0.5**0.5, 0], atol=1e-12)


def test_float16_and_fortran_order_and_npy_version_2_members_load(graph, tmp_path):
    path = save_graph(graph, tmp_path / "g.npz")
    points = graph.objects["cabinet_0"].points

    def write(f):
        np.lib.format.write_array(f, np.asfortranarray(points.astype(np.float64)), version=(2, 0))

    _replace_member(path, "o0.points.npy", write)
    _rewrite(path, mutate_arrays=lambda a: a.__setitem__("o1.feature", a["o1.feature"].astype(np.float16)))
    back = load_graph(path)
    np.testing.assert_array_equal(back.objects["cabinet_0"].points, points)
    np.testing.assert_array_equal(back.objects["microwave_0"].feature,
                                  graph.objects["microwave_0"].feature.astype(np.float16).astype(np.float32))
    back.objects["cabinet_0"].points[0, 0] = 1.0  # loaded arrays are writable, as np.load's were


@pytest.mark.parametrize("content, expected", [
    (b"", "0 bytes, shorter than the smallest zip archive"),
    (b"\x00", "1 bytes, shorter than the smallest zip archive"),
    (bytes(4096), "not an .npz (zip) archive: no zip signature"),
    (b"\x93NUMPY\x01\x00" + bytes(100), "a bare .npy array"),
    (b"PK\x03\x04" + bytes(100), "corrupt or truncated archive"),
])
def test_short_or_zero_file_is_not_a_zip_archive(tmp_path, content, expected):
    path = tmp_path / "g.npz"
    path.write_bytes(content)
    assert expected in _load_error(path)


def test_directory_is_named_a_directory(tmp_path):
    (tmp_path / "g.npz").mkdir()
    assert "is a directory" in _load_error(tmp_path / "g.npz")


@pytest.mark.parametrize("meta", [{"x": float("nan")}, {"x": [float("inf")]}, {"seed": np.int64(3)},
                                  {"x": np.zeros(3)}, {"x": 10**30}, {"x": "\ud800"}])
def test_save_refuses_meta_that_is_not_finite_plain_json(graph, tmp_path, meta):
    graph.meta.update(meta)
    with pytest.raises(GraphError):
        save_graph(graph, tmp_path / "g.npz")
    assert not (tmp_path / "g.npz").exists()


def test_save_refuses_arrays_changed_to_non_finite_or_non_float(graph, tmp_path):
    graph.objects["cabinet_0"].points = np.full((2, 3), np.nan, np.float32)
    with pytest.raises(GraphError, match="NaN or inf"):
        save_graph(graph, tmp_path / "g.npz")
    graph.objects["cabinet_0"].points = np.zeros((2, 3), np.int64)
    with pytest.raises(GraphError, match="dtype int64"):
        save_graph(graph, tmp_path / "g.npz")
    assert not (tmp_path / "g.npz").exists()


def test_save_onto_a_directory_is_a_memory_file_error(graph, tmp_path):
    (tmp_path / "g.npz").mkdir()
    with pytest.raises(MemoryFileError, match="g.npz"):
        save_graph(graph, tmp_path / "g.npz")


def test_joint_state_round_trip(graph, tmp_path):
    """An element's joint state (how far it stands open, as the robot left it) is saved and loaded exactly; a closed
    element writes no key, so a memory nothing was opened in is written as before."""
    graph.elements["cabinet_0/handle_0"].joint_state = 0.7312
    graph.elements["cabinet_0/handle_1"].joint_state = 0.3  # at its range
    path = save_graph(graph, tmp_path / "g.npz")
    back = load_graph(path)
    assert {k: e.joint_state for k, e in back.elements.items()} == {
        "cabinet_0/handle_0": 0.7312, "cabinet_0/handle_1": 0.3, "microwave_0/edge_0": 0.0}
    with np.load(path, allow_pickle=False) as archive:
        entries = json.loads(archive["graph.json"].tobytes().decode())["elements"]
    assert [("joint_state" in e) for e in entries] == [True, True, False]


def test_memory_without_joint_states_loads_closed(graph, tmp_path):
    """A file written before joint states (no key) loads with every element closed."""
    path = save_graph(graph, tmp_path / "g.npz")
    _rewrite(path, mutate_structure=lambda s: [e.pop("joint_state", None) for e in s["elements"]])
    assert all(e.joint_state == 0.0 for e in load_graph(path).elements.values())


@pytest.mark.parametrize("value, expected", [
    (float("nan"), "must be finite"), (float("inf"), "must be finite"), (-1e-3, "outside [0, 1.2] rad"),
    (1.3, "outside [0, 1.2] rad"), ("0.5", "must be a real number"), (True, "must be a real number"),
])
def test_element_refuses_a_bad_joint_state(value, expected):
    art = Articulation("revolute", [0.0, 0.0, 0.9], [0, 0, 1.0], range=1.2)
    with pytest.raises(GraphError, match=re.escape(expected)):
        ElementNode("cabinet_0/handle_0", "handle", "cabinet_0", articulation=art, joint_state=value)
    assert ElementNode("cabinet_0/handle_0", "handle", "cabinet_0", articulation=art, joint_state=1.2 * 1.005).joint_state


def test_joint_state_needs_an_articulation():
    with pytest.raises(GraphError, match="needs an articulation"):
        ElementNode("cabinet_0/handle_0", "handle", "cabinet_0", joint_state=0.2)
    assert ElementNode("cabinet_0/handle_0", "handle", "cabinet_0", joint_state=0).joint_state == 0.0


def test_save_refuses_a_joint_state_set_out_of_range(graph, tmp_path):
    """A joint state written onto a node after construction is checked when the memory is saved."""
    graph.elements["cabinet_0/handle_0"].joint_state = 2.0
    with pytest.raises(GraphError, match="outside"):
        save_graph(graph, tmp_path / "g.npz")
    assert not (tmp_path / "g.npz").exists()
