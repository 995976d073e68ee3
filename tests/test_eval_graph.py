"""`artisg eval graph`: the report's keys and their meaning on one small seeded scene."""

import json
import subprocess
import sys

import pytest

FRACTION_KEYS = ("recall", "precision", "f1")


@pytest.fixture(scope="module")
def report():
    out = subprocess.run(
        [sys.executable, "-m", "artisg", "eval", "graph", "--scenes", "tabletop", "--seeds", "0", "--frames", "24",
         "--variants", "artisg", "--encoder", "hashing", "--json"],
        capture_output=True, text=True, timeout=600,
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def test_report_has_the_documented_keys(report):
    for group in ("elements", "elements_visible"):
        assert set(FRACTION_KEYS) <= set(report[group])
        assert all(0.0 <= report[group][k] <= 1.0 for k in FRACTION_KEYS)
    assert 0.0 <= report["queries"]["r_at_1"] <= report["queries"]["r_at_5"] <= 1.0
    assert report["settings"]["element_voxel_m"] == pytest.approx(0.01)
    assert list(report["variants"]) == ["artisg"]


def test_inconspicuous_elements_count_against_the_static_build(report):
    v = report["variants"]["artisg"]
    # tabletop always has a microwave whose door edge no static view reveals
    assert v["elements"]["n_true"] > v["elements_visible"]["n_true"]
    assert v["elements"]["recall"] < 1.0


def test_bad_variant_is_one_line_exit_2():
    out = subprocess.run([sys.executable, "-m", "artisg", "eval", "graph", "--variants", "magic"],
                         capture_output=True, text=True)
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "magic" in out.stderr
