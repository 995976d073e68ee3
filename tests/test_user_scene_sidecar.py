"""The user-scene sidecar loader at its border: a bad sidecar ends in a one-line SceneError naming file and field."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import artisg  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
import pytest

from artisg.errors import SceneError
from artisg.memory.nodes import NODE_ID_PATTERN
from artisg.sim import user_scene
from artisg.sim.user_scene import load_user_scene

EXAMPLE = Path(artisg.__file__).parent / "sim" / "data" / "example_cabinet.xml"
# A message quotes a value cut to EXCERPT_CHARS and may name an object by its id (<= 128 characters); the rest
# (field, what is allowed) is short.
MESSAGE_SLACK = 450  # [characters] beyond the sidecar path


def _example_doc() -> dict:
    return json.loads(EXAMPLE.with_name("example_cabinet.artisg.json").read_text())


def _scene(tmp_path, text: str | bytes | dict, xml_text: str | None = None) -> Path:
    """An MJCF (the example's, or `xml_text`) with the sidecar `text` beside it; returns the MJCF path."""
    xml = tmp_path / "cab.xml"
    if xml_text is None:
        shutil.copy(EXAMPLE, xml)
    else:
        xml.write_text(xml_text)
    side = tmp_path / "cab.artisg.json"
    if isinstance(text, dict):
        text = json.dumps(text)
    side.write_bytes(text if isinstance(text, bytes) else text.encode("utf-8", "surrogatepass"))
    return xml


def _refused(xml: Path, match: str) -> str:
    """load_user_scene(xml) raises a one-line, short SceneError naming the sidecar and matching `match`."""
    side = str(xml.with_name(xml.stem + ".artisg.json"))
    with pytest.raises(SceneError, match=match) as err:
        load_user_scene(xml)
    msg = str(err.value)
    assert side in msg and "\n" not in msg and len(msg) < len(side) + MESSAGE_SLACK, msg
    return msg


def _edit(path: list, value) -> dict:
    doc = _example_doc()
    node = doc
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return doc


J0, E0, O0 = ["objects", 0, "joints", 0], ["objects", 0, "elements", 0], ["objects", 0]
BAD_NUMBERS = ["0", None, True, [0.0], {"v": 0}, float("nan"), float("inf"), 1e300, 10**400]


def _short_id(value) -> str:
    """A test id: repr cut to 24 characters."""
    r = repr(value)
    return r if len(r) <= 24 else r[:21] + "..."


@pytest.mark.parametrize("value", BAD_NUMBERS, ids=_short_id)
@pytest.mark.parametrize("field", ["closed", "open"])
def test_joint_values_must_be_bounded_numbers(tmp_path, field, value):
    # 10**400 raised TypeError in np.isfinite; 1e300 was taken for a joint without a range.
    _refused(_scene(tmp_path, _edit(J0 + [field], value)), rf"joints\[0\]: {field} must be a number within")


def test_unlimited_joint_value_within_the_bound_loads_and_beyond_it_is_refused(tmp_path):
    doc = _example_doc()
    xml_text = EXAMPLE.read_text().replace('range="0 0.35"', 'limited="false"')
    assert xml_text != EXAMPLE.read_text()
    doc["objects"][0]["joints"][1].update(closed=0.0, open=user_scene.MAX_SIDECAR_NUMBER)
    scene = load_user_scene(_scene(tmp_path, doc, xml_text))
    assert scene.truth.objects[0].joints[1].range == (0.0, user_scene.MAX_SIDECAR_NUMBER)
    doc["objects"][0]["joints"][1]["open"] = 1e300
    _refused(_scene(tmp_path, doc, xml_text), r"joints\[1\]: open must be a number within \+-1000")


@pytest.mark.parametrize("value", [[["a"] * 4] * 4, [[1, 0, 0, 1e300], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
                                   [[1, 0, 0, 0], [0, 1, 0], [0, 0, 1, 0], [0, 0, 0, 1]], [[True] * 4] * 4,
                                   {"T": 1}, "eye", [[[1]] * 4] * 4, [[1, 0, 0, 10**400]] * 4], ids=_short_id)
def test_anchor_pose_must_be_a_4x4_matrix_of_bounded_numbers(tmp_path, value):
    # Strings, ragged rows and huge integers raised ValueError / OverflowError from np.asarray.
    _refused(_scene(tmp_path, _edit(["anchor_pose_world"], value)), r"anchor_pose_world: (must be a 4x4|entry)")


@pytest.mark.parametrize("path, value, match", [
    (O0 + ["body"], 5, "body must be a non-empty string"),
    (O0 + ["label"], None, "label must be a non-empty string"),
    (O0 + ["label"], "", "label must be a non-empty string"),
    (O0 + ["joints"], {"name": "door_hinge"}, "'joints' must be a list, got a JSON object"),
    (O0 + ["elements"], "handle", "'elements' must be a list, got a string"),
    (J0 + ["name"], ["door_hinge"], r"joints\[0\]: name must be a non-empty string"),
    (E0 + ["label"], ["handle"], r"elements\[0\]: label \['handle'\] not allowed"),
    (E0 + ["label"], {"handle": 1}, r"elements\[0\]: label \{'handle': 1\} not allowed"),
    (E0 + ["geoms"], "door_handle_bar", "'geoms' must be a non-empty list of geom names"),
    (E0 + ["geoms"], [None], "geom name must be a non-empty string"),
    (E0 + ["geoms"], [["door_handle_bar"]], "geom name must be a non-empty string"),
    (E0 + ["visible"], 1, "'visible' must be true or false"),
    (E0 + ["visible"], "true", "'visible' must be true or false"),
    (E0 + ["joint"], ["door_hinge"], r"joint \['door_hinge'\] is not one of the object's joints"),
    (E0 + ["joint"], 0, "joint 0 is not one of the object's joints"),
    (E0 + ["detail"], 7, "detail must be a non-empty string"),
    (["version"], True, "unsupported version True"),
    (["version"], 1.0, "unsupported version 1.0"),
    (["version"], "1", "unsupported version '1'"),
    (["objects"], {"cabinet": {}}, "objects: must be a non-empty list"),
    (["objects", 0], ["cabinet"], r"objects\[0\]: expected a JSON object, got a JSON array"),
], ids=lambda v: v if isinstance(v, str) else None)
def test_every_field_refuses_values_of_the_wrong_type(tmp_path, path, value, match):
    # version True and 1.0 passed as 1; a label list or a joint list passed the membership test unnamed.
    _refused(_scene(tmp_path, _edit(path, value)), match)


@pytest.mark.parametrize("text, match", [("[]", "top level: expected a JSON object, got a JSON array"),
                                         ("null", "top level: expected a JSON object, got null"),
                                         ("", "not valid JSON"),
                                         ('{"objects": NaN}', "objects: must be a non-empty list")])
def test_the_top_level_must_be_an_object(tmp_path, text, match):
    _refused(_scene(tmp_path, text), match)


@pytest.mark.parametrize("depth", [50, 100_000])
def test_deep_nesting_is_refused(tmp_path, depth):
    # 100 000 brackets raised RecursionError in json.loads.
    text = '{"objects": ' + "[" * depth + "]" * depth + "}"
    _refused(_scene(tmp_path, text), f"JSON nested deeper than {user_scene.MAX_SIDECAR_DEPTH}")


def test_an_integer_of_thousands_of_digits_is_refused(tmp_path):
    # json.loads raised ValueError (Python's integer string limit), not JSONDecodeError.
    _refused(_scene(tmp_path, '{"objects": [1' + "0" * 5000 + "]}"), "an integer of 5001 digits")


def test_a_key_given_twice_is_refused(tmp_path):
    # JSON keeps the last one silently: the first "objects" was lost.
    text = json.dumps(_example_doc())[:-1] + ', "objects": []}'
    _refused(_scene(tmp_path, text), "duplicate key 'objects' in one JSON object")


def test_binary_and_oversized_sidecars_are_refused(tmp_path, monkeypatch):
    # Non-UTF-8 bytes raised UnicodeDecodeError.
    _refused(_scene(tmp_path, b"\xff\xfe{}"), r"not UTF-8 text \(byte 0xff at offset 0\)")
    text = json.dumps(_example_doc())
    xml = _scene(tmp_path, text)
    monkeypatch.setattr(user_scene, "MAX_SIDECAR_BYTES", len(text.encode()) - 1)
    _refused(xml, "sidecar larger than")
    monkeypatch.setattr(user_scene, "MAX_SIDECAR_BYTES", len(text.encode()))
    assert load_user_scene(xml).records[0].id == "cabinet_0"


@pytest.mark.parametrize("where, value", [
    (O0 + ["id"], "cab inet"), (O0 + ["id"], "cabinet\n"), (O0 + ["id"], "a" * 129), (O0 + ["id"], ""),
    (O0 + ["id"], "kitchen#1"), (O0 + ["id"], "caf\u00e9"), (O0 + ["id"], 7),
    (E0 + ["id"], "door handle"), (E0 + ["id"], "h\t1"), (E0 + ["id"], "x" * 200),
], ids=_short_id)
def test_ids_must_obey_the_node_id_rule(tmp_path, where, value):
    # The sidecar took them; the graph refused them later (GraphError) or, "cabinet\n", not at all
    # (check_node_id used NODE_ID_PATTERN.match, whose "$" matches before a final newline).
    _refused(_scene(tmp_path, _edit(where, value)), r"id .* is not a node id: use 1-128 characters")


def test_default_ids_must_obey_the_node_id_rule(tmp_path):
    # A 127-character object id is a node id; its element's default id "<id>/handle_0" is not.
    _refused(_scene(tmp_path, _edit(O0 + ["id"], "c" * 127)), r"elements\[0\]: element id 'ccc.*is not a node id")
    # Without an 'id' the body name is the id: an MJCF name with a space is no node id.
    doc = _edit(O0 + ["body"], "cab inet")
    del doc["objects"][0]["id"]
    xml_text = EXAMPLE.read_text().replace('"cabinet"', '"cab inet"')
    assert xml_text != EXAMPLE.read_text()
    _refused(_scene(tmp_path, doc, xml_text), r"body 'cab inet' is not a node id: .*give the object an 'id'")


def test_an_id_may_not_name_both_an_object_and_an_element(tmp_path):
    # Objects and elements are nodes of one graph: the graph raised GraphError("duplicate node id").
    _refused(_scene(tmp_path, _edit(E0 + ["id"], "cabinet_0")), "'cabinet_0' name both an object and an element")


def test_an_mjcf_error_is_one_line(tmp_path):
    # MuJoCo's message spans two lines ("... not found in bodypair 0\nElement name '', id 0, line 50").
    xml_text = EXAMPLE.read_text().replace('name="cabinet"', 'name="cab inet"')
    with pytest.raises(SceneError, match=r"cab.xml: MJCF does not load: .*bodypair") as err:
        load_user_scene(_scene(tmp_path, _example_doc(), xml_text))
    assert "\n" not in str(err.value)


def test_loaded_ids_are_node_ids(tmp_path):
    scene = load_user_scene(_scene(tmp_path, _example_doc()))
    ids = [o.id for o in scene.truth.objects] + [e.id for o in scene.truth.objects for e in o.elements]
    assert ids and all(NODE_ID_PATTERN.fullmatch(i) for i in ids)


@pytest.mark.parametrize("path, key, allowed", [
    ([], "objcts", "allowed: anchor_pose_world, objects, version"),
    (O0, "colour", "allowed: body, elements, id, joints, label"),
    (J0, "range", "allowed: closed, name, open"),
    (E0, "lable", "allowed: detail, geoms, id, joint, label, visible"),
])
def test_unknown_keys_are_refused_with_the_allowed_keys(tmp_path, path, key, allowed):
    doc = _example_doc()
    node = doc
    for k in path:
        node = node[k]
    node[key] = 1
    _refused(_scene(tmp_path, doc), rf"unknown key\(s\) '{key}'; {allowed}")


def test_a_long_unknown_key_is_quoted_cut(tmp_path):
    # The whole key was echoed.
    msg = _refused(_scene(tmp_path, _edit(O0 + ["k" * 100_000], 1)), r"unknown key\(s\) 'kkk.*\.\.\.; allowed")
    assert len(msg) < 400


@pytest.mark.parametrize("name, match", [
    ("lid_hinge", "unknown joint 'lid_hinge' in the MJCF"),
    ("door_hinge\x00junk", "name must be a non-empty string of printable characters"),  # MuJoCo read "door_hinge"
    ("\ud800", "name must be a non-empty string of printable characters"),  # TypeError in mj_name2id
    ("cabinet", "unknown joint 'cabinet' in the MJCF"),  # a body's name, not a joint's
])
def test_joint_names_must_name_a_joint_of_the_mjcf(tmp_path, name, match):
    _refused(_scene(tmp_path, _edit(J0 + ["name"], name)), rf"joints\[0\]: {match}")


def test_a_joint_listed_twice_is_refused(tmp_path):
    _refused(_scene(tmp_path, _edit(J0[:-1] + [1], {"name": "door_hinge"})), r"joints\[1\]: joint 'door_hinge' is "
                                                                            "listed twice")


def test_long_string_values_are_quoted_cut(tmp_path):
    msg = _refused(_scene(tmp_path, _edit(E0 + ["label"], "x" * 1_000_000)), r"label 'xxx.*\.\.\. not allowed")
    assert len(msg) < 300
