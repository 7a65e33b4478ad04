"""The guess simulation's event location (contin.simulate) against closed forms.

The explicit integrator reads every watched guard, its rate and the field's size from one
call per step (the stepper's probe) and places a crossing by Newton's method on the guard
with its rate (``roots.newton_bracketed``); a state-independent field is a straight line.
The references here are closed forms derived in the tests, not the engine's simulator.
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from contin import HybridModel, Parameter
from contin import simulate
from contin.roots import newton_bracketed


# ---------------------------------------------------------------- the root finder
@pytest.mark.parametrize("f, df, a, b, root", [
    (lambda x: math.cos(x) - x, lambda x: -math.sin(x) - 1, 0.0, 1.0, 0.7390851332151607),
    (lambda x: x**3 - 2, lambda x: 3 * x**2, 0.0, 3.0, 2 ** (1 / 3)),
    (lambda x: math.exp(x) - 5, lambda x: math.exp(x), -10.0, 10.0, math.log(5)),
    # a zero derivative at an end: bisection first, then Newton
    (lambda x: (x - 1) * (x + 1), lambda x: 2 * x, 0.0, 4.0, 1.0),
])
def test_newton_bracketed_finds_the_closed_form_root(f, df, a, b, root):
    calls = [0]

    def fun(x):
        calls[0] += 1
        return f(x), df(x)
    x = newton_bracketed(fun, a, b, f(a), f(b), xtol=1e-14)
    assert abs(x - root) <= 1e-13 * (1 + abs(root))
    assert calls[0] < 60


def test_newton_bracketed_stays_in_the_bracket():
    # Newton from either end of [0.1, 3] on atan would overshoot far outside
    seen = []

    def fun(x):
        seen.append(x)
        return math.atan(x - 2.0), 1.0 / (1.0 + (x - 2.0) ** 2)
    x = newton_bracketed(fun, 0.1, 3.0, math.atan(-1.9), math.atan(1.0), xtol=1e-14)
    assert abs(x - 2.0) < 1e-13
    assert all(0.1 <= s <= 3.0 for s in seen)


def test_newton_bracketed_reversed_bracket_and_zero_ends():
    f = lambda x: (x - 0.3, 1.0)
    assert abs(newton_bracketed(f, 1.0, 0.0, 0.7, -0.3, xtol=1e-15) - 0.3) < 1e-15
    assert newton_bracketed(f, 0.3, 1.0, 0.0, 0.7, xtol=1e-15) == 0.3
    assert newton_bracketed(f, 0.0, 0.3, -0.3, 0.0, xtol=1e-15) == 0.3


# ---------------------------------------------------------------- segments against closed forms
def _oscillator() -> HybridModel:
    """x'' = -w^2 x in mode "swing" until x = a (rising); mode "drift" moves at constant
    velocity until x = b.  Closed forms: from (0, v0) x = (v0/w) sin(w t) reaches a at
    t = asin(a w / v0) / w; drift from x0 at speed u reaches b at t = (b - x0) / u."""
    m = HybridModel("osc", ["x", "v"], [Parameter("w", 2.0, "1/s", 0.0, 100.0, low_open=True),
                                         Parameter("a", 0.3, "m", -10.0, 10.0),
                                         Parameter("b", 2.0, "m", -10.0, 10.0),
                                         Parameter("u", 0.7, "m/s", -10.0, 10.0)])
    x, v = m.x[0], m.x[1]
    w, a, b, u = (m.p[n] for n in ("w", "a", "b", "u"))
    m.add_mode("swing", [v, -w * w * x])
    m.add_mode("drift", [u + 0 * x, 0 * v])
    m.add_surface("wall", x - a, direction=+1)
    m.add_surface("far", x - b, direction=+1)
    m.add_transition("swing", "wall", "drift")
    m.add_transition("drift", "far", "swing", reset=[0 * x, v])
    return m


@pytest.mark.parametrize("w, a, v0", [(2.0, 0.3, 1.0), (5.0, 0.19, 1.0), (0.5, 1.9, 1.0)])
def test_swing_reaches_the_wall_at_the_closed_form_time(w, a, v0):
    m = _oscillator()
    vals = dict(m.values, w=w, a=a)
    seg = simulate.segment(m, "swing", np.array([0.0, v0]), vals, 100.0, rtol=1e-12, atol=1e-12)
    t_exact = math.asin(a * w / v0) / w
    assert seg.ended_on == "wall"
    assert abs(seg.t[-1] - t_exact) < 1e-11
    assert abs(seg.x[0, -1] - a) < 1e-11
    assert abs(seg.x[1, -1] - v0 * math.cos(w * t_exact)) < 1e-10


def test_a_shallow_crossing_inside_one_step_is_seen():
    # the wall just below the swing's top: both ends of a long step are below it; the
    # guard's turning point (its rate's zero, from the probe) reveals the crossing
    w, v0 = 2.0, 1.0
    a = v0 / w * (1 - 1e-6)
    m = _oscillator()
    seg = simulate.segment(m, "swing", np.array([0.0, v0]), dict(m.values, w=w, a=a), 100.0,
                           rtol=1e-9, atol=1e-9)
    assert seg.ended_on == "wall"
    assert abs(seg.t[-1] - math.asin(a * w / v0) / w) < 1e-7


def test_constant_field_is_a_straight_line_to_the_surface():
    m = _oscillator()
    vals = dict(m.values, b=2.0, u=0.7)
    seg = simulate.segment(m, "drift", np.array([0.3, 0.25]), vals, 1e3, rtol=1e-9, atol=1e-9)
    assert seg.ended_on == "far"
    assert abs(seg.t[-1] - (2.0 - 0.3) / 0.7) < 1e-13
    assert np.allclose(seg.x[:, -1], [2.0, 0.25], rtol=0, atol=1e-13)
    # every sample on the line
    assert np.allclose(seg.x[0], 0.3 + 0.7 * seg.t, rtol=0, atol=1e-13)


def test_settling_orbit_stops_at_rest_not_at_the_state_scale():
    """With settle > 0 the integration stops where |field| falls below settle times the
    initial speed (1 + |f(x0)|), not below settle times the size of the state."""
    m = HybridModel("decay", ["x", "y"], [Parameter("k", 1.0, "1/s", 0.0, 10.0, low_open=True)])
    x, y = m.x[0], m.x[1]
    k = m.p["k"]
    # y stays at 100 (a large state), x decays: |f| = k |x|, initial speed 1
    m.add_mode("fall", [-k * x, 0 * y])
    m.add_surface("never", x + 1.0, direction=-1)
    x0, settle = 1.0, 1e-3
    seg = simulate.segment(m, "fall", np.array([x0, 100.0]), dict(m.values), 1e3,
                           surface="never", rtol=1e-10, atol=1e-10, settle=settle)
    assert seg.ended_on is None
    # closed form: |f| = x0 exp(-t) reaches settle * (1 + x0) at t = log(x0 / (settle (1 + x0)))
    t_rest = math.log(x0 / (settle * (1 + x0)))
    assert abs(seg.t[-1] - t_rest) < 1e-6      # (the state-scale threshold would stop at 2.3 s)


def test_newton_bracketed_with_rounding_noise_stays_fast():
    """A guard evaluated with rounding noise (values O(1), noise 2e-16): a Newton step
    below the tolerance ends the search (it does not bisect down to xtol)."""
    import random
    rng = random.Random(2)
    worst = 0
    for _ in range(500):
        t0, h = rng.uniform(0, 1000), rng.uniform(1e-3, 1.0)
        r = t0 + rng.uniform(0.01, 0.99) * h
        c = rng.uniform(0.5, 3)
        f = lambda t: math.sin(c * (t - r)) + rng.uniform(-1, 1) * 2e-16
        df = lambda t: c * math.cos(c * (t - r))
        calls = [0]

        def fun(x):
            calls[0] += 1
            return f(x), df(x)
        x = newton_bracketed(fun, t0, t0 + h, f(t0), f(t0 + h), xtol=1e-14 * (1 + t0 + h),
                             dfb=df(t0 + h))
        assert t0 <= x <= t0 + h and abs(x - r) <= 1e-11 * (1 + t0)
        worst = max(worst, calls[0])
    assert worst <= 10


def test_hermite_extrema_small_path_keeps_nan_like_the_masked_one():
    from contin import summary
    t = np.array([[0.0, 1.0, 2.0]])
    g = np.array([[0.0, np.nan, 0.0]])
    gd = np.array([[1.0, 0.0, -1.0]])
    small = summary.hermite_extrema(t, g, gd)
    old = summary.SMALL
    try:
        summary.SMALL = -1
        masked = summary.hermite_extrema(t, g, gd)
    finally:
        summary.SMALL = old
    assert np.isnan(small[0]).all() and np.isnan(small[1]).all()
    assert np.array_equal(small[0], masked[0], equal_nan=True)
    assert np.array_equal(small[1], masked[1], equal_nan=True)


@pytest.mark.parametrize("backward", [False, True])
def test_crossings_are_placed_by_newton_with_the_probed_rate(backward):
    """The crossing is placed from the probe's rate of the right guard (a wrong slot or
    sign would fall back to bisection: some 40 stepper calls to 1e-14); the model has a
    surface the mode does not watch, and the swing is run backwards too."""
    w, a, v0 = 2.0, 0.3, 1.0
    m = _oscillator()
    vals = dict(m.values, w=w, a=a)
    fx = simulate._fns(m, "swing")
    sgn = -1.0 if backward else 1.0
    real = fx.stepper(sgn)
    calls = []

    class Counting:
        def __call__(self, xh, p):
            calls.append(float(xh[-1]))
            return real(xh, p)
    fx._steppers[sgn] = Counting()
    try:
        t_exact = math.asin(a * w / v0) / w
        if backward:
            # backwards from (0, v0): x(s) = -(v0/w) sin(w s) in backward time s; x comes
            # back up through a (rising in the integration's time) at s = (pi + asin(a w/v0))/w
            seg = simulate.segment(m, "swing", np.array([0.0, v0]), vals, 100.0, backward=True,
                                   surface="wall", direction=+1, rtol=1e-12, atol=1e-12)
            assert seg.ended_on == "wall"
            assert abs(-seg.t[-1] - (math.pi + math.asin(a * w / v0)) / w) < 1e-11
        else:
            calls.clear()
            seg = simulate.segment(m, "swing", np.array([0.0, v0]), vals, 100.0,
                                   rtol=1e-12, atol=1e-12)
            assert seg.ended_on == "wall" and abs(seg.t[-1] - t_exact) < 1e-11
    finally:
        fx._steppers[sgn] = real
    # the steps, plus a handful for the crossing (bisection to 1e-14 alone would be ~40)
    accepted = len(seg.t) - 1
    assert len(calls) - accepted <= 8, (len(calls), accepted)
