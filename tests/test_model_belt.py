"""The mass on a belt (models/belt.py) against its closed form and brute-force simulation.

Closed form (undamped, derivation).  From the release point ``k x = Fs``, ``u = v`` the mass
slips (``u < v``): ``m x'' = -k x + Fd``, so ``y = x - Fd/k`` is harmonic with
``omega = sqrt(k/m)``: ``y = D cos(omega t) + (v/omega) sin(omega t)``, ``D = (Fs - Fd)/k``.
Write ``y = R cos(omega t - beta)``, ``tan beta = v / (omega D)``; then
``u = -R omega sin(omega t - beta)`` equals ``v`` again first at ``omega t - beta = pi + beta``:
``t_slip = (pi + 2 beta) / omega``, where ``y = -R cos beta = -D``, i.e. ``k x = 2 Fd - Fs``
(and ``u' = omega^2 D > 0``: belt speed is reached from below).  Since ``|2 Fd - Fs| <= Fs``
the mass sticks and rides the belt (``x' = v``) back to ``k x = Fs``:
``t_stick = (Fs - (2 Fd - Fs)) / (k v) = 2 (Fs - Fd) / (k v)``.

Brute force.  ``solve_ivp`` (DOP853, 1e-12) with its own events: the slip arc until
``u - v`` rises through 0 (then the stick condition ``|k x + c v| <= Fs`` is checked), the
stick until ``k x + c v`` rises through ``Fs``.  The fold of the damped cycle in ``v``: the
slip arc's velocity maximum (``u'`` falling through 0) just reaches ``v``, by ``brentq``.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from hybrid_reference import run_until

from contin import continuation
from contin.models import belt


def closed_times(p):
    om = math.sqrt(p["k"] / p["m"])
    beta = math.atan2(p["v"] / om, (p["Fs"] - p["Fd"]) / p["k"])
    return (math.pi + 2 * beta) / om, 2 * (p["Fs"] - p["Fd"]) / (p["k"] * p["v"])


def simulated_times(p):
    m, k, c, v, Fs, Fd = (p[n] for n in ("m", "k", "c", "v", "Fs", "Fd"))
    slip = lambda y: [y[1], (-k * y[0] - c * y[1] + Fd) / m]
    t1, y1, _, _ = run_until(slip, [(Fs - c * v) / k, v], [(lambda y: y[1] - v, +1)],
                             100 * math.sqrt(m / k), max_step=0.02 * math.sqrt(m / k))
    assert abs(k * y1[0] + c * v) <= Fs            # it sticks
    t2, _, _, _ = run_until(lambda y: [v, 0.0], [y1[0], v],
                            [(lambda y: k * y[0] + c * v - Fs, +1)], 1e6)
    return t1, t2


def velocity_peak_gap(p):
    """Largest velocity of the slip arc after its minimum, minus the belt speed."""
    m, k, c, v, Fs, Fd = (p[n] for n in ("m", "k", "c", "v", "Fs", "Fd"))
    acc = lambda y: (-k * y[0] - c * y[1] + Fd) / m
    _, y, _, _ = run_until(lambda y: [y[1], acc(y)], [(Fs - c * v) / k, v],
                           [(acc, -1)], 100 * math.sqrt(m / k), max_step=0.02 * math.sqrt(m / k))
    return y[1] - v


def check_times(b, reference, tol):
    for i in range(len(b)):
        p = b.parameters_at(i)
        ts, tk = reference(p)
        assert abs(b.summary("time:slip_neg")[i] - ts) < tol, (p, b.summary("time:slip_neg")[i], ts)
        assert abs(b.summary("time:stick")[i] - tk) < tol, (p, b.summary("time:stick")[i], tk)


@pytest.mark.parametrize("param, stop", [("v", 2.0), ("Fs", 2.0), ("Fd", 0.9)])
def test_undamped_segment_times_closed_form(param, stop):
    b = continuation.branch(belt.model(), "stick-slip", param, stop=stop)
    assert len(b) > 3 and abs(b.values(param)[-1] - stop) < 1e-12, b.stop_reason
    check_times(b, closed_times, 1e-10)


def test_undamped_times_against_simulation():
    b = continuation.branch(belt.model(), "stick-slip", "v", stop=2.0)
    for i in (0, len(b) // 2, len(b) - 1):
        p = b.parameters_at(i)
        ts, tk = simulated_times(p)
        assert abs(b.summary("time:slip_neg")[i] - ts) < 1e-9
        assert abs(b.summary("time:stick")[i] - tk) < 1e-9


def test_damped_cycle_and_its_fold_against_simulation():
    m = belt.model(c=0.1)
    b = continuation.branch(m, "stick-slip", "v", start=0.2, stop=2.0)
    fold = b.special_points("fold")
    assert fold, b.stop_reason
    p = dict(m.values)
    v_star = brentq(lambda v: velocity_peak_gap({**p, "v": v}), 0.5, 1.0, xtol=1e-13)
    assert abs(fold[0].value - v_star) < 1e-8, (fold[0].value, v_star)
    pick = [i for i in (0, len(b) // 2, len(b) - 2) if b.values()[i] < v_star - 1e-3]
    for i in pick:
        ts, tk = simulated_times(b.parameters_at(i))
        assert abs(b.summary("time:slip_neg")[i] - ts) < 1e-8
        assert abs(b.summary("time:stick")[i] - tk) < 1e-8
    for i in range(len(b)):                          # the mass never outruns the belt
        for mode, _, X in b.orbit(i):
            assert np.max(X[1]) <= b.values()[i] + 1e-9


def test_friction_order_enforced():
    from contin import ParameterError
    with pytest.raises(ParameterError, match="Fs"):
        belt.model(Fs=0.4)


def test_where_split_reverse_slip_then_stick():
    """A transient from far out: slip crosses into reverse slip while |k x| > Fs at belt
    speed, sticks once |k x| <= Fs.  Closed form (undamped): a slip arc between two
    belt-speed points is symmetric about its centre (``+Fd/k`` in slip_neg, ``-Fd/k`` in
    slip_pos), so each arrival is ``x' = 2 centre - x``."""
    from contin import simulate
    m = belt.model()
    p = m.values
    segs = simulate.hybrid(m, "slip_neg", [-5.0, 0.0], p, 25.0)
    x = float(segs[0].x[0, -1])                       # the first arrival at belt speed
    expected = []
    for mode in ("slip_pos", "slip_neg", "slip_pos", "slip_neg"):
        centre = -p["Fd"] / p["k"] if mode == "slip_pos" else p["Fd"] / p["k"]
        x = 2 * centre - x
        expected.append((mode, x))
    ends = [s.ended_on for s in segs[:6]]
    assert ends == ["cross_up", "cross_down", "cross_up", "cross_down", "lock_up", "release_back"]
    for (mode, xe), seg in zip(expected, segs[1:5]):
        assert seg.mode == mode and abs(float(seg.x[0, -1]) - xe) < 1e-9
        assert abs(float(seg.x[1, -1]) - p["v"]) < 1e-9
    assert abs(p["k"] * expected[-1][1]) <= p["Fs"] < abs(p["k"] * expected[-2][1])
