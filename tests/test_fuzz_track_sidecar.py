"""Fuzzing the two file borders: mutated track files end in a track or an InputError, mutated sidecars in a scene
or a SceneError, never in another exception, and every message is one short line naming the file."""

from __future__ import annotations

import copy
import json
import math
import shutil
import tempfile
from pathlib import Path

import artisg  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from artisg.articulation import track_file
from artisg.articulation.track_file import load_track
from artisg.errors import InputError, SceneError
from artisg.memory.nodes import NODE_ID_PATTERN
from artisg.sim import user_scene
from artisg.sim.user_scene import load_user_scene

# Examples per property: the six properties take about 20 s together on one core.
TRACK_EXAMPLES = 300
SIDECAR_EXAMPLES = 120
FUZZ = settings(derandomize=True, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
# A message is the file name plus one excerpt (at most EXCERPT_CHARS), an object id (<= 128 characters) and
# a short text of what is allowed.
MESSAGE_SLACK = 450  # [characters] beyond the file name

EXAMPLE = Path(artisg.__file__).parent / "sim" / "data" / "example_cabinet.xml"
_DATA_CANDIDATES = [Path(__file__).resolve().parents[2] / "shared" / "data" / "real-tracks",
                    Path("/work/shared/data/real-tracks")]
REAL = next((p for p in _DATA_CANDIDATES if p.is_dir()), None)
REAL_TRACKS = ([REAL / "door.txt", REAL / "drawer.txt", REAL / "mechanisms_iros_2010" / "drawer" / "004.log",
                REAL / "mechanisms_iros_2010" / "dishwasher" / "001.log"] if REAL else [])

POSITION_TRACK = "# x y z [m]\n0 0 0\n0.1 0 0  # moving\n\n0.2 0.01 0\n0.3 0.02 1e-3\n"
POSE_TRACK = "".join(f"{0.1 * i:.3f} 0 0.5 0 0 {math.sin(0.1 * i):.9f} {math.cos(0.1 * i):.9f} 0.5 0.56\n"
                     for i in range(6))
SEED_TRACKS = [POSITION_TRACK.encode(), POSE_TRACK.encode()] + [p.read_bytes() for p in REAL_TRACKS]
# Tokens a hostile or careless writer puts in a track, beside random bytes and text.
TOKENS = ["1e160", "-1e999", "nan", "inf", "1_0", "0x1p3", "1e-400", "1000.1", "-0", "+.5", "3.", "1e", "#", "\0",
          "\ufeff", "\u3000", "\u0661", "\r", "\t", "\n", "\x0b", "\x1c", "\u2028", " ", "0 0 0", "1,5", "١"]


def _check_message(msg: str, path: Path) -> None:
    assert "\n" not in msg and "\r" not in msg, msg[:200]
    assert str(path) in msg and len(msg) < len(str(path)) + MESSAGE_SLACK, msg[:600]


# ------------------------------------------------------------------------------------------------- track files
@st.composite
def _mutation(draw, data: bytes) -> bytes:
    """One edit of `data`: insert, delete or overwrite a span with random bytes, text or a hostile token."""
    at = draw(st.integers(0, len(data)))
    end = draw(st.integers(at, min(len(data), at + 40)))
    piece = draw(st.one_of(st.binary(max_size=20), st.text(max_size=20).map(lambda t: t.encode("utf-8")),
                           st.sampled_from(TOKENS).map(lambda t: t.encode("utf-8"))))
    how = draw(st.sampled_from(["insert", "delete", "replace"]))
    if how == "insert":
        return data[:at] + piece + data[at:]
    if how == "delete":
        return data[:at] + data[end:]
    return data[:at] + piece + data[end:]


@st.composite
def _mutated(draw, seeds: list[bytes]) -> bytes:
    data = draw(st.sampled_from(seeds))
    for _ in range(draw(st.integers(1, 4))):
        data = draw(_mutation(data))
    return data


def _check_track(data: bytes) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "track.txt"
        path.write_bytes(data)
        try:
            P, Q = load_track(path)
        except InputError as exc:
            _check_message(str(exc), path)
            return
    assert P.ndim == 2 and P.shape[1] == 3 and len(P) >= track_file.MIN_TRACK_POSES
    assert np.all(np.isfinite(P)) and np.abs(P).max() <= track_file.MAX_COORDINATE
    if Q is not None:
        assert Q.shape == (len(P), 4) and np.all(np.isfinite(Q))
        assert np.allclose(np.linalg.norm(Q, axis=1), 1.0)


@settings(FUZZ, max_examples=TRACK_EXAMPLES)
@given(_mutated([POSITION_TRACK.encode(), POSE_TRACK.encode()]))
def test_mutated_track_files_load_or_raise_input_error(data):
    _check_track(data)


@pytest.mark.skipif(not REAL_TRACKS, reason="real tracks not found")
@settings(FUZZ, max_examples=TRACK_EXAMPLES // 3)
@given(_mutated(SEED_TRACKS[2:] or [b""]))
def test_mutated_real_tracks_load_or_raise_input_error(data):
    _check_track(data)


@settings(FUZZ, max_examples=TRACK_EXAMPLES)
@given(st.one_of(st.binary(max_size=200), st.text(max_size=200).map(lambda t: t.encode("utf-8")),
                 st.lists(st.sampled_from(TOKENS + ["0.5", "1", "-2e-2"]), max_size=40)
                 .map(lambda ts: " ".join(ts).encode("utf-8"))))
def test_random_files_load_or_raise_input_error(data):
    _check_track(data)


# ----------------------------------------------------------------------------------------------------- sidecars
_JSON_SCALARS = st.one_of(st.none(), st.booleans(), st.integers(), st.integers(-10**500, 10**500),
                          st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=12),
                          st.sampled_from(["door_hinge", "drawer_slide", "cabinet", "door_handle_bar", "handle",
                                           "knob", "cabinet_0", "cabinet_0/handle_0", "a b", "x\n", "\0", "\ud800",
                                           "c" * 130]))
_JSON_VALUES = st.recursive(_JSON_SCALARS, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=8), inner, max_size=4)), max_leaves=10)
_KEYS = ["version", "objects", "anchor_pose_world", "id", "body", "label", "joints", "elements", "name", "closed",
         "open", "detail", "geoms", "visible", "joint", "colour"]


def _base_doc() -> dict:
    doc = json.loads(EXAMPLE.with_name("example_cabinet.artisg.json").read_text())
    doc["anchor_pose_world"] = [[1, 0, 0, 0], [0, 0, -1, 0.5], [0, 1, 0, 1.3], [0, 0, 0, 1]]
    return doc


def _containers(doc) -> list:
    """Every dict and list in `doc` (the document itself first)."""
    out, stack = [], [doc]
    while stack:
        node = stack.pop()
        if isinstance(node, (dict, list)):
            out.append(node)
            stack.extend(node.values() if isinstance(node, dict) else node)
    return out


@st.composite
def _mutated_doc(draw) -> dict:
    """The example sidecar with 1-3 edits: a value replaced by random JSON, a key deleted or added, an item
    duplicated or removed."""
    doc = _base_doc()
    for _ in range(draw(st.integers(1, 3))):
        nodes = _containers(doc)
        node = draw(st.sampled_from(nodes))
        if isinstance(node, dict):
            key = draw(st.sampled_from(sorted(node) + _KEYS) if node else st.sampled_from(_KEYS))
            if draw(st.booleans()) and key in node:
                del node[key]
            else:
                node[key] = draw(_JSON_VALUES)
        elif node:
            i = draw(st.integers(0, len(node) - 1))
            how = draw(st.sampled_from(["replace", "delete", "duplicate"]))
            if how == "replace":
                node[i] = draw(_JSON_VALUES)
            elif how == "delete":
                del node[i]
            else:
                node.append(copy.deepcopy(node[i]))
        else:
            node.append(draw(_JSON_VALUES))
    return doc


@pytest.fixture(scope="module")
def scene_dir():
    with tempfile.TemporaryDirectory() as tmp:
        xml = Path(tmp) / "cab.xml"
        shutil.copy(EXAMPLE, xml)
        yield xml


def _check_sidecar(xml: Path, data: bytes) -> None:
    side = user_scene.sidecar_path(xml)
    side.write_bytes(data)
    try:
        scene = load_user_scene(xml)
    except SceneError as exc:
        _check_message(str(exc), side)
        return
    ids = [o.id for o in scene.truth.objects] + [e.id for o in scene.truth.objects for e in o.elements]
    assert ids and len(set(ids)) == len(ids) and all(NODE_ID_PATTERN.fullmatch(i) for i in ids)
    for o in scene.truth.objects:
        for j in o.joints:
            assert all(math.isfinite(v) and abs(v) <= user_scene.MAX_SIDECAR_NUMBER for v in j.range)


def _dumps(doc) -> bytes:
    return json.dumps(doc).encode("utf-8", "surrogatepass")


@settings(FUZZ, max_examples=SIDECAR_EXAMPLES)
@given(doc=_mutated_doc())
def test_mutated_sidecars_load_or_raise_scene_error(scene_dir, doc):
    _check_sidecar(scene_dir, _dumps(doc))


@settings(FUZZ, max_examples=SIDECAR_EXAMPLES)
@given(data=_mutated([_dumps(_base_doc())]))
def test_byte_mutated_sidecars_load_or_raise_scene_error(scene_dir, data):
    _check_sidecar(scene_dir, data)


@settings(FUZZ, max_examples=SIDECAR_EXAMPLES // 2)
@given(doc=_JSON_VALUES)
def test_random_json_sidecars_raise_scene_error(scene_dir, doc):
    _check_sidecar(scene_dir, _dumps(doc))
