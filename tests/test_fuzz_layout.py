"""Fuzzing the tracking-sphere layout file and the anchor-marker description: every input either loads or raises
its own error class (MarkerLayoutError, AnchorMarkerError) with a one-line message, never anything else."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from artisg.registration import AnchorMarker, AnchorMarkerError
from robots.tracking_sphere import (
    DEFAULT_LAYOUT_PATH,
    NORMAL_NORM_TOL,
    MarkerLayout,
    MarkerLayoutError,
    load_layout,
    save_layout,
)

SHIPPED = DEFAULT_LAYOUT_PATH.read_bytes()
SHIPPED_DOC = json.loads(SHIPPED)
ANCHOR = AnchorMarker("DICT_4X4_50", 40, 0.16)
# A refusal is one line; the longest legitimate one lists the ArUco dictionaries (~600 characters) after the path.
MAX_MESSAGE_CHARS = 2000
FUZZ = settings(derandomize=True, deadline=None, max_examples=300,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
DEEP, HUGE = "__deep__", "__huge__"  # placeholders swapped for raw JSON text after json.dumps


def _paths(value, prefix=()):
    """Every path (tuple of keys and indices) to a node of a JSON tree, the root's children first."""
    out = []
    items = value.items() if isinstance(value, dict) else enumerate(value) if isinstance(value, list) else ()
    for key, child in items:
        out.append(prefix + (key,))
        out.extend(_paths(child, prefix + (key,)))
    return out


LAYOUT_PATHS = _paths(SHIPPED_DOC)
KEYS = sorted({p[-1] for p in LAYOUT_PATHS if isinstance(p[-1], str)} | {"colour", "x", ""})

odd_values = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(),
    st.sampled_from([10**400, -(10**400), 2**63, 2**1023, -1, 0, 1, 25, 26, 49, 50, 51]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-2.0, 2.0),
    st.sampled_from(["0.05", "1", "", "m", "mm", "DICT_4X4_50", "DICT_5X5_1000", "top_left", "\ud800", "x" * 1000,
                     DEEP, HUGE]),
    st.text(max_size=12),
    st.lists(st.floats(-0.1, 0.1), max_size=5),
    st.lists(st.lists(st.floats(-0.1, 0.1), min_size=3, max_size=3), min_size=4, max_size=4),
    st.dictionaries(st.sampled_from(KEYS), st.integers(-2, 60), max_size=3),
)


def _node(doc, path):
    for key in path:
        doc = doc[key]
    return doc


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _mutate(doc, op: str, path: tuple, value, key: str) -> None:
    """One change at ``path``; a path an earlier change removed is skipped."""
    try:
        parent = _node(doc, path[:-1])
        here = path[-1]
        parent[here]
    except (KeyError, IndexError, TypeError):
        return
    if op == "replace":
        parent[here] = value
    elif op == "delete":
        del parent[here]
    elif op == "scale" and _is_number(parent[here]) and _is_number(value):
        try:
            parent[here] = parent[here] * value
        except OverflowError:  # a float times a 400-digit integer
            parent[here] = value
    elif op == "nudge" and _is_number(parent[here]) and _is_number(value) and abs(value) <= 2.0:
        parent[here] = parent[here] + 0.01 * value  # up to 2 cm: reaches the geometry checks
    elif op == "add" and isinstance(parent[here], dict):
        parent[here][key] = value
    elif op == "duplicate" and isinstance(parent, list):
        parent.insert(here, json.loads(json.dumps(parent[here])))
    elif op == "wrap":
        parent[here] = [parent[here]]


def _text(doc, deep: int, huge: int) -> str:
    text = json.dumps(doc)  # NaN and Infinity come out as the non-standard tokens json.loads accepts
    return text.replace(json.dumps(DEEP), "[" * deep + "]" * deep).replace(json.dumps(HUGE), "7" * huge)


mutations = st.lists(st.tuples(st.sampled_from(["replace", "delete", "scale", "nudge", "add", "duplicate", "wrap"]),
                               st.sampled_from(LAYOUT_PATHS), odd_values, st.sampled_from(KEYS)),
                     min_size=1, max_size=4)


@pytest.fixture(scope="module")
def workdir():
    with tempfile.TemporaryDirectory(prefix="fuzz-layout-") as d:
        yield Path(d)


def _load_or_refuse(path: Path, workdir: Path) -> MarkerLayout | None:
    """load_layout's result, checked, or None after a MarkerLayoutError; any other exception fails the test."""
    try:
        layout = load_layout(path)
    except MarkerLayoutError as exc:
        message = str(exc)
        assert "\n" not in message and len(message) <= MAX_MESSAGE_CHARS, message[:MAX_MESSAGE_CHARS]
        return None
    assert isinstance(layout, MarkerLayout)
    assert len(set(layout.ids.tolist())) == len(layout.ids)
    assert np.all(np.isfinite(layout.corners_sphere))
    assert np.all(np.abs(np.linalg.norm(layout.normals_sphere, axis=1) - 1.0) <= NORMAL_NORM_TOL)
    again = workdir / "saved.json"
    save_layout(layout, again)  # what it loaded, it writes back loadable and equal
    assert load_layout(again) == layout
    return layout


def test_the_shipped_layout_loads(workdir):
    assert _load_or_refuse(DEFAULT_LAYOUT_PATH, workdir) is not None


@FUZZ
@given(changes=mutations, deep=st.sampled_from([1, 10, 900, 5000, 200_000]), huge=st.sampled_from([1, 400, 4300, 5000]))
def test_mutated_layout_documents_load_or_raise_layout_errors(workdir, changes, deep, huge):
    doc = json.loads(SHIPPED)
    for change in changes:
        _mutate(doc, *change)
    path = workdir / "layout.json"
    path.write_text(_text(doc, deep, huge))
    _load_or_refuse(path, workdir)


GEOMETRY_PATHS = [p for p in LAYOUT_PATHS if len(p) >= 4 and p[2] in ("corners", "normal") and _is_number(_node(SHIPPED_DOC, p))]


@FUZZ
@given(nudges=st.lists(st.tuples(st.sampled_from(GEOMETRY_PATHS), st.floats(-0.03, 0.03)), min_size=1, max_size=6),
       swap=st.one_of(st.none(), st.tuples(st.integers(0, 25), st.permutations(range(4)))))
def test_perturbed_marker_geometry_loads_or_raises_layout_errors(workdir, nudges, swap):
    doc = json.loads(SHIPPED)
    for path, delta in nudges:  # coordinates moved by up to 3 cm, normals tilted: the geometry checks
        _node(doc, path[:-1])[path[-1]] += delta
    if swap is not None:
        corners = doc["markers"][swap[0]]["corners"]
        doc["markers"][swap[0]]["corners"] = [corners[j] for j in swap[1]]
    path = workdir / "layout.json"
    path.write_text(json.dumps(doc))
    _load_or_refuse(path, workdir)


@FUZZ
@given(edits=st.lists(st.tuples(st.integers(0, len(SHIPPED) - 1), st.sampled_from(["flip", "set", "insert", "cut"]),
                                st.integers(0, 255)), min_size=1, max_size=8),
       truncate=st.one_of(st.none(), st.integers(0, len(SHIPPED))))
def test_byte_edited_layout_files_load_or_raise_layout_errors(workdir, edits, truncate):
    raw = bytearray(SHIPPED)
    for pos, op, byte in edits:
        pos = min(pos, len(raw) - 1)
        if op == "flip":
            raw[pos] ^= 1 << (byte % 8)
        elif op == "set":
            raw[pos] = byte
        elif op == "insert":
            raw.insert(pos, byte)
        elif len(raw) > 1:
            del raw[pos]
    path = workdir / "layout.json"
    path.write_bytes(bytes(raw[:truncate]))
    _load_or_refuse(path, workdir)


@FUZZ
@given(key=st.sampled_from(KEYS), value=odd_values, where=st.integers(0, SHIPPED.count(b"{") - 1),
       deep=st.sampled_from([3, 2000]), huge=st.sampled_from([20, 5000]))
def test_injected_and_duplicate_keys_load_or_raise_layout_errors(workdir, key, value, where, deep, huge):
    text = SHIPPED.decode()
    at = [i for i, ch in enumerate(text) if ch == "{"][where] + 1
    entry = _text({key: value}, deep, huge)[1:-1]
    path = workdir / "layout.json"
    path.write_text(text[:at] + entry + ", " + text[at:])
    _load_or_refuse(path, workdir)


json_values = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(), st.floats(allow_nan=True), st.text(max_size=8)),
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(st.sampled_from(KEYS), inner, max_size=4)),
    max_leaves=20,
)


@FUZZ
@given(doc=json_values)
def test_arbitrary_json_documents_load_or_raise_layout_errors(workdir, doc):
    path = workdir / "layout.json"
    path.write_text(json.dumps(doc))
    _load_or_refuse(path, workdir)


def _anchor_or_refuse(make):
    try:
        marker = make()
    except AnchorMarkerError as exc:
        assert "\n" not in str(exc) and len(str(exc)) <= MAX_MESSAGE_CHARS
        return None
    assert isinstance(marker, AnchorMarker) and AnchorMarker.from_dict(marker.as_dict()) == marker
    return marker


anchor_values = st.one_of(odd_values, st.sampled_from([np.int64(40), np.bool_(True), np.float32(0.1),
                                                       np.float64("nan"), np.uint8(3), 0.01, 2.0, 1e-300]))
ANCHOR_KEYS = ["dictionary", "id", "side_m", "frame", "corner_order", "size", ""]


@settings(derandomize=True, deadline=None, max_examples=1000)
@given(changes=st.lists(st.tuples(st.sampled_from(["replace", "delete", "add"]), st.sampled_from(ANCHOR_KEYS),
                                  anchor_values), min_size=1, max_size=4))
def test_mutated_anchor_descriptions_load_or_raise_anchor_errors(changes):
    doc = ANCHOR.as_dict()
    for op, key, value in changes:
        if op == "delete":
            doc.pop(key, None)
        else:
            doc[key] = value
    _anchor_or_refuse(lambda: AnchorMarker.from_dict(doc))
    if _jsonable(doc):  # as a scan.json would hold it: placeholders made 500-deep lists and 400-digit integers
        parsed = json.loads(_text(doc, 500, 400))
        _anchor_or_refuse(lambda: AnchorMarker.from_dict(parsed))


def _jsonable(doc) -> bool:
    try:
        json.dumps(doc)
    except (TypeError, ValueError):  # numpy scalars
        return False
    return True


@settings(derandomize=True, deadline=None, max_examples=1000)
@given(dictionary=st.one_of(anchor_values, st.sampled_from(["DICT_4X4_50", "DICT_ARUCO_ORIGINAL", "DICT_4X4_50 "])),
       marker_id=anchor_values, side_m=anchor_values, doc=json_values)
def test_arbitrary_anchor_fields_construct_or_raise_anchor_errors(dictionary, marker_id, side_m, doc):
    _anchor_or_refuse(lambda: AnchorMarker(dictionary, marker_id, side_m))
    _anchor_or_refuse(lambda: AnchorMarker.from_dict(doc))
