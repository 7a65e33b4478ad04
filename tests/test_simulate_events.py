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


def _first_crossing(g, t_end, direction, n=200_001):
    """First crossing of ``g`` (a numpy-vectorised function of time) in ``direction`` on
    [0, t_end]: the first sign change on a fine grid, then bisection to rounding."""
    tt = np.linspace(0.0, t_end, n)
    gg = g(tt)
    crossed = (gg[:-1] > 0) & (gg[1:] <= 0) if direction < 0 else (gg[:-1] < 0) & (gg[1:] >= 0)
    if not crossed.any():
        return None
    j = int(np.argmax(crossed))
    a, b = tt[j], tt[j + 1]
    ga = g(np.array([a]))[0]
    for _ in range(200):
        mid = 0.5 * (a + b)
        if mid in (a, b):
            break
        gm = g(np.array([mid]))[0]
        if (gm > 0) == (ga > 0):
            a, ga = mid, gm
        else:
            b = mid
    return 0.5 * (a + b)


def _forced_stick(A: float = 0.879, w: float = 0.7, Fs: float = 0.4) -> HybridModel:
    """A sticking mass under harmonic forcing: in "stick" the forcing phase advances at a
    constant rate and the position stays (th' = w, x' = 0: a constant field); it releases
    where the friction needed, A cos(th) - x, falls to -Fs."""
    m = HybridModel("forced-stick", ["th", "x"], [Parameter("A", A), Parameter("w", w),
                                                  Parameter("Fs", Fs)])
    th, x = m.x[0], m.x[1]
    m.add_mode("stick", [m.p["w"] + 0 * th, 0 * x])
    m.add_mode("slip", [m.p["w"] + 0 * th, 0 * x])
    m.add_surface("release", m.p["A"] * ca.cos(th) - x + m.p["Fs"], -1)
    m.add_transition("stick", "release", "slip")
    return m


def _old_first_step_hides_two_crossings(g, rate, h):
    """The guard has the same sign and the same sign of rate at both ends of [0, h] (the
    step a constant field used to take first: the state's size over its speed) while
    crossing zero twice inside it."""
    tt = np.linspace(0.0, h, 100_001)
    changes = int(np.count_nonzero(np.diff(np.sign(g(tt)))))
    return g(np.array([0.0]))[0] * g(np.array([h]))[0] > 0 and \
        rate(0.0) * rate(h) > 0 and changes == 2


@pytest.mark.parametrize("A, w, Fs, th0, x0", [
    (0.879, 0.7, 0.4, -0.571, 0.7),         # the tester's start: the dip spanned by a step
    (0.879, 0.7, 0.4, 5.0, 0.1),
    (0.879, 1.9, 0.4, -4.0, -0.399),        # a shallow release (the guard dips to -0.08)
    (0.879, 0.3, 0.25, 7.5, -0.3),
    (10.8, 0.7, 0.4, -1.0, -5.0),           # both crossings inside the old first step
])
def test_sticking_mass_releases_at_the_closed_form_time(A, w, Fs, th0, x0):
    """In stick x stays and th = th0 + w t: the release is the first downward root of
    A cos(th0 + w t) - x0 + Fs (found here on a fine grid and by bisection).  Steps along
    the constant field used to grow without bound (their own error is zero), so a step
    could span the guard's whole dip below zero and the release was missed."""
    m = _forced_stick(A, w, Fs)
    g = lambda t: A * np.cos(th0 + w * t) - x0 + Fs
    t_end = 40.0
    t_ref = _first_crossing(g, t_end, -1)
    assert t_ref is not None and g(np.array([0.0]))[0] > 0
    segs = simulate.hybrid(m, "stick", np.array([th0, x0]), m.values, t_end)
    assert segs[0].ended_on == "release", [(s.t[-1], s.ended_on) for s in segs]
    assert abs(segs[0].t[-1] - t_ref) < 1e-9
    assert np.allclose(segs[0].x[:, -1], [th0 + w * t_ref, x0], rtol=0, atol=1e-9)
    if A > 10:
        # the case is what it says: the old first step hid both crossings
        assert _old_first_step_hides_two_crossings(
            g, lambda t: -A * w * math.sin(th0 + w * t), (1 + max(abs(th0), abs(x0))) / w)
        # closed form: cos(th) = (x0 - Fs) / A = -1/2 first at th = 2 pi / 3
        assert abs(segs[0].t[-1] - (2 * math.pi / 3 - th0) / w) < 1e-9


def test_random_stick_starts_release_at_the_closed_form_time():
    m = _forced_stick()
    A, w, Fs = 0.879, 0.7, 0.4
    rng = np.random.default_rng(3)
    seen = 0
    while seen < 12:
        th0, x0 = rng.uniform(-10, 10), rng.uniform(Fs - A, Fs + A)
        g = lambda t: A * np.cos(th0 + w * t) - x0 + Fs
        if g(np.array([0.0]))[0] <= 1e-6:
            continue                    # released already
        seen += 1
        t_ref = _first_crossing(g, 30.0, -1, n=60_001)
        seg = simulate.segment(m, "stick", np.array([th0, x0]), m.values, 30.0,
                               rtol=1e-9, atol=1e-9)        # the cycle guesses' tolerance
        assert seg.ended_on == "release" and abs(seg.t[-1] - t_ref) < 1e-8, (th0, x0)


def test_a_crossing_before_a_terminal_event_inside_the_step_is_seen():
    """The release guard dips below zero and back within one (resolved) step, its turning
    point exactly where a terminal section (th = pi, a phase reset) stops the step: the
    guard's sign at the stop shows the release before it (it was found one forcing period
    late)."""
    A, w, Fs, th0, x0 = 0.49, 0.7, 0.4, 2.385, -0.0166
    m = _forced_stick(A, w, Fs)
    th = m.x[0]
    m.add_surface("phase", th - math.pi, +1)
    m.add_transition("stick", "phase", "stick", reset=[th - 2 * math.pi, m.x[1]])
    g = lambda t: A * np.cos(th0 + w * t) - x0 + Fs
    t_ref = _first_crossing(g, 10.0, -1)
    assert t_ref < (math.pi - th0) / w
    segs = simulate.hybrid(m, "stick", np.array([th0, x0]), m.values, 10.0)
    assert segs[0].ended_on == "release", [(s.t[-1], s.ended_on) for s in segs]
    assert abs(segs[0].t[-1] - t_ref) < 1e-9


def test_polynomial_guard_turning_twice_in_one_step_is_seen():
    """A guard polynomial along a constant field is integrated exactly (an error estimate
    of zero): the rates sampled along the step reject a step in which it turns twice.
    Drift s' = 1 from s = 2 with the guard (s - 2.5)(s - 3)(s - 5.5)(s - 6), falling: the
    old first step [2, 5] has the guard positive and falling at both ends and missed the
    crossing at s = 2.5 (the next step found s = 5.5)."""
    m = HybridModel("quartic", ["s", "y"], [Parameter("u", 1.0)])
    s, y = m.x[0], m.x[1]
    m.add_mode("drift", [m.p["u"] + 0 * s, 0 * y])
    m.add_mode("after", [0 * s, 0 * y])
    m.add_surface("q", (s - 2.5) * (s - 3) * (s - 5.5) * (s - 6) + y, -1)
    m.add_transition("drift", "q", "after")
    q = lambda t: (2 + t - 2.5) * (2 + t - 3) * (2 + t - 5.5) * (2 + t - 6)
    dq = lambda t, e=1e-7: (q(t + e) - q(t - e)) / (2 * e)
    assert _old_first_step_hides_two_crossings(q, dq, 3.0)
    seg = simulate.segment(m, "drift", np.array([2.0, 0.0]), m.values, 20.0)
    assert seg.ended_on == "q" and abs(seg.t[-1] - 0.5) < 1e-12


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
