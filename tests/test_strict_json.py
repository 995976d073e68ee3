"""artisg.strict_json: each refusal of loads_strict, its options, brief, and any bytes -> a document or JSONRefused."""

import json

import pytest
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

from artisg.strict_json import INT64_MAX, JSONRefused, brief, loads_strict

DEPTH = 8


def _nested(n: int) -> str:
    return "[" * n + "]" * n


def test_plain_documents_parse_from_bytes_and_text():
    doc = {"a": [1, -2.5, "x", None, True], "b": {"c": "\u00e9"}}
    assert loads_strict(json.dumps(doc).encode(), max_depth=DEPTH) == doc
    assert loads_strict(json.dumps(doc), max_depth=DEPTH) == doc
    assert loads_strict(_nested(DEPTH), max_depth=DEPTH) == json.loads(_nested(DEPTH))


@pytest.mark.parametrize("raw, match", [
    (b'{"a": "\xff"}', r"not valid JSON: not UTF-8 text \(byte 0xff at offset 7\)"),
    (b"{not json", "not valid JSON: Expecting property name"),
    (b"", "not valid JSON: Expecting value at line 1 column 1"),
    (b"[NaN]", "NaN is not allowed; numbers must be finite"),
    (b"[-Infinity]", "-Infinity is not allowed"),
    (b"[1e400]", "the number '1e400' is beyond a 64-bit float"),
    (b'{"a": 1, "a": 2}', "duplicate key 'a' in one JSON object"),
    (b"[1" + b"0" * 1000 + b"]", "an integer of 1001 digits; at most 1000"),
    (b"[-1" + b"0" * 1000 + b"]", "an integer of 1001 digits"),
    (_nested(DEPTH + 1).encode(), f"JSON nested deeper than {DEPTH} levels"),
    (_nested(100_000).encode(), f"JSON nested deeper than {DEPTH} levels"),  # RecursionError in json.loads
    (b'["\\ud800"]', "the string '\\\\ud800' is not valid Unicode"),
    (b'{"\\udc00": 1}', "not valid Unicode"),
])
def test_each_refusal_says_what_was_wrong(raw, match):
    with pytest.raises(JSONRefused, match=match) as err:
        loads_strict(raw, max_depth=DEPTH)
    assert "\n" not in str(err.value) and len(str(err.value)) < 200
    assert isinstance(err.value, ValueError)


def test_the_depth_check_is_iterative_below_the_recursion_limit():
    with pytest.raises(JSONRefused, match="nested deeper than 32"):
        loads_strict('{"a": ' + _nested(900) + "}", max_depth=32)


def test_options_let_through_what_a_reader_checks_itself():
    assert loads_strict(b'{"a": 1, "a": 2}', max_depth=DEPTH, allow_duplicate_keys=True) == {"a": 2}
    doc = loads_strict(b"[NaN, -Infinity, 1e400]", max_depth=DEPTH, allow_nan=True)
    assert doc[0] != doc[0] and doc[1] == doc[2] * -1 == float("-inf")
    assert loads_strict(b'["\\ud800"]', max_depth=DEPTH, allow_lone_surrogates=True) == ["\ud800"]
    assert loads_strict(b"[1" + b"0" * 1500 + b"]", max_depth=DEPTH, max_int_digits=2000)[0] == 10**1500
    with pytest.raises(JSONRefused, match="what.json nested deeper than 1 levels"):
        loads_strict(b"[[]]", max_depth=1, what="what.json")


def test_int64_is_refused_when_asked():
    assert loads_strict(f"[{INT64_MAX}, {-INT64_MAX}]", max_depth=DEPTH, int64=True) == [INT64_MAX, -INT64_MAX]
    for text in (str(INT64_MAX + 1), str(-INT64_MAX - 1), "9" * 5000):
        with pytest.raises(JSONRefused, match=f"integers are allowed up to {INT64_MAX} in size"):
            loads_strict(f"[{text}]", max_depth=DEPTH, int64=True)
    assert loads_strict(f"[{INT64_MAX + 1}]", max_depth=DEPTH) == [INT64_MAX + 1]


def test_brief_is_short_and_one_line():
    assert brief("abc") == "'abc'" and brief(1.5) == "1.5" and brief(None) == "None" and brief(True) == "True"
    assert brief(["handle"]) == "['handle']" and brief({"x": 1.0}) == "{'x': 1.0}"
    assert brief(10**5000) == "an integer of 16610 bits"
    assert brief(list(range(1000))) == "[0, 1, 2, 3, 4, 5, ...]"
    assert brief([[1] * 50] * 50, limit=20) == "a list of 50 items"
    long = brief("x" * 10**6)
    assert len(long) == 80 and long.endswith("...")
    assert brief("a\nb") == "'a\\nb'"
    assert len(brief("\x01" * 1000, limit=40)) == 40
    import numpy as np
    assert "\n" not in brief(np.eye(4))
    assert brief([10**5000]) == "a list"  # its repr raises past Python's digit limit


@seed(20240611)
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(raw=st.one_of(st.binary(max_size=200),
                     st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
                                  lambda kids: st.lists(kids, max_size=3) | st.dictionaries(st.text(max_size=3), kids,
                                                                                            max_size=3),
                                  max_leaves=12).map(lambda d: json.dumps(d).encode()),
                     st.lists(st.sampled_from([b"[", b"]", b"{", b"}", b'"a"', b":", b",", b"NaN", b"1e999", b"-",
                                               b"9" * 1200, b'"\\ud800"', b"\xff", b"0", b" "]),
                              max_size=40).map(b"".join)),
       max_depth=st.integers(1, 10), int64=st.booleans(), allow_nan=st.booleans())
def test_any_bytes_give_a_document_or_json_refused(raw, max_depth, int64, allow_nan):
    try:
        loads_strict(raw, max_depth=max_depth, int64=int64, allow_nan=allow_nan)
    except JSONRefused as exc:
        assert "\n" not in str(exc)
