"""check_number: the one numeric border check of config dataclasses."""

import math

import pytest

from artisg.errors import InputError
from artisg.validation import check_number


@pytest.mark.parametrize("value", [-1, math.nan, True, "3", None])
def test_refused_everywhere(value):
    with pytest.raises(InputError, match=r"Cfg\.x must be a finite number >= 0"):
        check_number("Cfg", "x", value)


def test_finite_and_positive_options():
    assert check_number("Cfg", "x", math.inf, finite=False) == math.inf
    with pytest.raises(InputError, match="finite"):
        check_number("Cfg", "x", math.inf)
    with pytest.raises(InputError, match=r"must be a finite number > 0, got 0"):
        check_number("Cfg", "x", 0, positive=True)
    assert check_number("Cfg", "x", 0) == 0
