"""Property-based tests: random physical parameter sets against brute-force simulation.

Parameters are drawn from modest ranges around the paper's base values where the model
makes sense (J1 200..800 kg m^2, c1 25..70 N m s, k1 300..900 N m, k2 -0.2..1 N m,
Omega2 2..6 rad/s; friction torques 1500..2500 and 3500..4500 N m in each convention's
order).  The reference is ``tests/reference.Pendulum`` (event-driven ``solve_ivp``,
tolerances 1e-12), which does not import contin.

* Where the simulation says the stick-slip cycle exists (the slip arc from the release
  point comes back to w = 0), contin finds it at that Omega2 with the same period to
  1e-6 relative; where it says none exists, contin raises NoSolution or starts its branch
  elsewhere; where there is no release point at all, the parameters are refused
  (ParameterError).
* The fold in Omega2 located by contin agrees with a bisection of the simulation's
  "does it stick again" to 1e-7.

Examples are deterministic (``derandomize=True``, no example database).  The default
numbers keep the module well under a minute; ``CONTIN_PROPERTY_EXAMPLES=200`` runs 200
examples of each property (per convention).
"""
from __future__ import annotations

import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, note, settings
from hypothesis import strategies as st

import reference as R
from contin import ContinuationOptions, NoSolution, ParameterError, continuation
from contin.models import drillstring

CONVS = R.CONVENTIONS
_N = os.environ.get("CONTIN_PROPERTY_EXAMPLES")


def examples(default: int) -> int:
    return int(_N) if _N else default


def _settings(default: int):
    return settings(max_examples=examples(default), derandomize=True, database=None,
                    deadline=None, print_blob=False,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


def _f(lo, hi):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


LOW, HIGH = (1500.0, 2500.0), (3500.0, 4500.0)     # friction torques, N m


@st.composite
def physical_parameters(draw, convention: str, omega2: bool = True):
    """One parameter set of ``convention`` (Tbs < Tbd printed, Tbs > Tbd physical)."""
    k2 = draw(_f(-0.2, 1.0))
    # the reference brackets the release twist below sqrt(k1 / (-3 k2)): a |k2| of 1e-308
    # overflows it (contin's own tiny-k2 handling is tested below, against k2 = 0)
    k2 = 0.0 if abs(k2) < 1e-9 else k2
    p = {"J1": draw(_f(200.0, 800.0)), "c1": draw(_f(25.0, 70.0)), "k1": draw(_f(300.0, 900.0)),
         "k2": k2}
    if omega2:
        p["Omega2"] = draw(_f(2.0, 6.0))
    low, high = draw(_f(*LOW)), draw(_f(*HIGH))
    p["Tbs"], p["Tbd"] = (low, high) if convention == "printed" else (high, low)
    return p


def _no_release(conv: str, p: dict) -> bool:
    return R.Pendulum(conv, **p).release_twist() is None


# ====================================================================== existence and period
def check_cycle(conv: str, p: dict) -> None:
    note(f"{conv} {p}")
    if _no_release(conv, p):
        # a softening spring that never reaches the static friction: refused up front
        with pytest.raises(ParameterError, match="admits no release point"):
            drillstring.pendulum(conv, **p)
        return
    sim = R.Pendulum(conv, **p)
    first = sim.first_minimum()
    # the fold itself (w touching 0): existence is decided by round-off there
    assume(first is None or abs(first[1]) > 1e-6)
    try:
        ref = sim.period() if sim.sticks_again() else None
    except RuntimeError:            # a slip arc that spirals before sticking: no simple cycle
        assume(False)
    m = drillstring.pendulum(conv, **p)
    om = p["Omega2"]
    try:
        b = continuation.branch(m, "stick-slip", "Omega2", om, om * 1.001,
                                options=ContinuationOptions(max_points=3))
        found = b.values()[0] == om
    except NoSolution:
        b, found = None, False
    if ref is None:
        assert not found, f"contin finds a cycle the simulation does not: period {b.summary('period')[0]}"
        return
    assert found, "the simulation finds a stick-slip cycle, contin does not"
    got = b.summary("period")[0]
    assert abs(got - ref.period) <= 1e-6 * ref.period, (got, ref.period)
    assert abs(b.summary("time:slip")[0] - ref.slip_time) <= 1e-6 * ref.period


@pytest.mark.parametrize("conv", CONVS)
def test_stick_slip_cycle_exists_where_simulation_says(conv):
    @_settings(40)
    @given(physical_parameters(conv))
    def prop(p):
        check_cycle(conv, p)
    prop()


# ====================================================================== the fold
GRID = np.linspace(1.0, 10.0, 19)         # Omega2 values where the simulation is asked


def check_fold(conv: str, p: dict, where: float) -> None:
    note(f"{conv} {p}")
    assume(not _no_release(conv, p))
    sticks = [R.Pendulum(conv, **p, Omega2=float(g)).sticks_again() for g in GRID]
    changes = [i for i in range(len(GRID) - 1) if sticks[i] != sticks[i + 1]]
    assume(len(changes) == 1)              # one fold in [1, 10]
    lo, hi = float(GRID[changes[0]]), float(GRID[changes[0] + 1])
    ref = R.Pendulum(conv, **p).fold_bisect("Omega2", lo, hi, tol=1e-12)
    note(f"bracket [{lo}, {hi}], simulation fold {ref!r}")
    # start the search anywhere in the bracket, on either side of the fold
    m = drillstring.pendulum(conv, **p, Omega2=lo + where * (hi - lo))
    fold = continuation.locate_fold(m, "Omega2", bounds=(lo, hi))
    assert abs(fold.value - ref) < 1e-7, (fold.value, ref)
    # the cycle exists on the side the simulation says, and stops existing at the fold
    side = -1 if sticks[changes[0]] else 1
    assert fold.side == side


@pytest.mark.parametrize("conv", CONVS)
def test_fold_agrees_with_simulation_bisection(conv):
    @_settings(10)
    @given(physical_parameters(conv, omega2=False), st.sampled_from([0.1, 0.5, 0.9]))
    def prop(p, where):
        check_fold(conv, p, where)
    prop()


@pytest.mark.parametrize("conv", CONVS)
def test_negligible_k2_is_k2_zero(conv):
    """A cubic coefficient of 1e-300 or a subnormal one is k2 = 0 to round-off (found by the
    properties above: np.roots overflowed on it)."""
    m0 = drillstring.pendulum(conv)
    f0 = continuation.locate_fold(m0, "Omega2", bounds=(4.0, 7.0))
    b0 = continuation.follow(m0, "Omega2", 4.0, 4.5)
    for k2 in (5e-324, -5e-324, 1e-300, -1e-300, 1e-14):
        m = drillstring.pendulum(conv, k2=k2)
        assert abs(continuation.locate_fold(m, "Omega2", bounds=(4.0, 7.0)).value - f0.value) < 1e-9
        b = continuation.follow(m, "Omega2", 4.0, 4.5, objects=["fixed-point", "stick-slip"])
        for name, br in b.items():
            assert abs(br.summary("bit_speed_max")[0] - b0[name].summary("bit_speed_max")[0]) < 1e-9


def test_property_ranges_make_sense():
    """The ranges above are inside the model's allowed ranges, and the base values of both
    conventions are inside the ranges."""
    for conv in CONVS:
        m = drillstring.pendulum(conv)
        for name, (lo, hi) in {"J1": (200, 800), "c1": (25, 70), "k1": (300, 900),
                               "k2": (-0.2, 1.0), "Omega2": (2, 6)}.items():
            q = m.parameters[name]
            assert q.contains(lo) and q.contains(hi)
            assert lo <= m.values[name] <= hi
        low, high = (m.values["Tbs"], m.values["Tbd"])[:: 1 if conv == "printed" else -1]
        assert LOW[0] <= low <= LOW[1] and HIGH[0] <= high <= HIGH[1]
    assert math.isclose(drillstring.softening_limit(300.0, 4500.0), -4 * 300.0 ** 3 / (27 * 4500.0 ** 2))
