"""API misuse gets a message that says what to pass (issue 13): ``"47"`` was read as (4, 7),
``b"47"`` as (52, 55), a ``Decimal`` or a ``bool`` converted silently."""
from __future__ import annotations

from decimal import Decimal
from fractions import Fraction

import numpy as np
import pytest

from contin import OptionError, continuation
from contin.models import drillstring

@pytest.fixture(scope="module")
def model():
    return drillstring.pendulum()


@pytest.mark.parametrize("bounds", [
    pytest.param("47", id="str"),
    pytest.param(b"47", id="bytes"),
    pytest.param((Decimal(4), Decimal(6)), id="Decimal"),
    pytest.param((True, 6.0), id="bool"),
    pytest.param((4.0,), id="one number"),
    pytest.param(47, id="int"),
    pytest.param({"low": 4, "high": 6}, id="dict"),
])
def test_bad_bounds_say_what_to_pass(model, bounds):
    with pytest.raises(OptionError, match="bounds of Omega2 must be two"):
        continuation.locate(model, "Omega2", bounds=bounds)


@pytest.mark.parametrize("bounds", [(4, 6), (4.0, 6.0), [4.0, 6.0], np.array([4.0, 6.0]),
                                    (np.float64(4), np.int64(6)), (Fraction(4), 6.0)])
def test_good_bounds_are_accepted(model, bounds):
    assert abs(continuation.locate(model, "Omega2", bounds=bounds).value - 5.226288804945) < 1e-9
