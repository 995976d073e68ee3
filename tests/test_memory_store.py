"""Graph memory: round trip, atomic save, and one clear error for each kind of bad file."""

import json
import re
import os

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
    "NaN axis": (_set(["elements", 0, "articulation", "axis_point"], [float("nan"), 0, 0]), "axis point must be finite"),
    "zero direction": (_set(["elements", 0, "articulation", "axis_direction"], [0, 0, 0]), "zero length"),
    "bad joint type": (_set(["elements", 1, "articulation", "type"], "screw"), "'screw' is not one of"),
    "missing array": (_set(["objects", 0, "points"], "nope"), "array 'nope' is missing"),
    "duplicate id": (_set(["objects", 1, "id"], "cabinet_0"), "duplicate node id"),
    "missing key": (lambda s: s["objects"][0].pop("label"), "malformed structure"),
    "objects not a list": (_set(["objects"], {"a": 1}), "'objects' must be a JSON list"),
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
    with pytest.raises(MemoryFileError, match="corrupt"):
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
    with pytest.raises(MemoryFileError, match="corrupt or truncated"):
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
