"""CLI fuzz smoke (issue 18): the cheap subset of bench/fuzz_cli.py's corpus, every case judged by the CLI's
error contract (no traceback, exit 0/1/2, one stderr line for exit 2, previous outputs intact, no temp junk).

Find it with `pytest -k fuzz`. The whole corpus (560 cases, ~15 min): `python bench/fuzz_cli.py`; docs/fuzzing.md.
"""

import importlib.util
import sys
from pathlib import Path

import pytest

FUZZ_SCRIPT = Path(__file__).resolve().parents[1] / "bench" / "fuzz_cli.py"
SMOKE_TIMEOUT_S = 30.0  # per case; the smoke cases finish in ~1-3 s


def _fuzz_module():
    spec = importlib.util.spec_from_file_location("artisg_fuzz_cli", FUZZ_SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while the class is made
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def fuzz():
    return _fuzz_module()


def test_fuzz_smoke_corpus_covers_every_category_cheaply(fuzz):
    cases = fuzz.smoke_corpus()
    assert 25 <= len(cases) <= 45
    assert {c.category for c in cases} >= {"memory", "track", "scan", "saving", "args"}
    assert len({c.id for c in cases}) == len(cases)


def test_fuzz_corpus_is_seeded_and_large_enough(fuzz):
    cases = fuzz.corpus(fuzz.DEFAULT_SEED, fuzz.DEFAULT_CASES, list(fuzz.CATEGORIES))
    assert len(cases) >= 500
    assert {c.category for c in cases} == set(fuzz.CATEGORIES)
    again = fuzz.corpus(fuzz.DEFAULT_SEED, fuzz.DEFAULT_CASES, list(fuzz.CATEGORIES))
    assert [(c.id, c.kind) for c in cases] == [(c.id, c.kind) for c in again]


def test_fuzz_judge_flags_a_traceback_and_a_multi_line_exit_2(fuzz, tmp_path):
    prep = fuzz.Prepared(["graph", "show", "x"])
    before = {"protect": {}, "devnodes": {}, "watch": {}, "tmpdir": tmp_path, "logs": tmp_path / "logs"}
    tb = (b'Traceback (most recent call last):\n  File "/r/artisg/memory/store.py", line 9, in load_graph\n'
          b"ValueError: bad\n")
    causes = [c for c, _ in fuzz.judge(prep, 1, tb, 0.5, False, before)]
    assert causes == ["traceback ValueError at artisg/memory/store.py:load_graph"]
    causes = [c for c, _ in fuzz.judge(prep, 2, b"artisg: error: a\nb\n", 0.5, False, before)]
    assert causes == ["exit 2 without exactly one stderr line"]
    causes = [c for c, _ in fuzz.judge(prep, 2, b"artisg: error: \x1b[31mred\n", 0.5, False, before)]
    assert causes == ["raw control characters on stderr"]
    assert fuzz.judge(prep, 2, b"artisg: error: x: no such memory file\n", 0.5, False, before) == []


def test_fuzz_smoke_has_no_failures(fuzz, tmp_path):
    """Every smoke case keeps the contract; the assertion lists each failure with its command and stderr."""
    ctx = fuzz.Context(tmp_path / "fuzz", fuzz.DEFAULT_REAL_TRACKS)
    results = fuzz.execute(fuzz.smoke_corpus(), ctx, SMOKE_TIMEOUT_S)
    failed = [r for r in results if not r.ok]
    lines = [f"{r.case.id} [{r.case.kind}] {r.note}: {r.command}\n    exit {r.exit}: "
             + "; ".join(c + (f" ({d})" if d else "") for c, d in r.problems)
             + f"\n    stderr: {fuzz.first_line(r.stderr)}" for r in failed]
    assert not failed, f"{len(failed)} of {len(results)} fuzz cases failed:\n" + "\n".join(lines)
