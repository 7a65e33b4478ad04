"""The lumped drill-string (models/lumped_drillstring.py) against independent references.

* N = 1 is the pendulum: its non-smooth fold in Omega2 is the closed form of the pendulum,
  Omega2* = 5.226288804945475 (tests/reference.py derives it; here it is a number), in both
  sign conventions.
* N = 2: the stick-slip cycle's segment durations against a brute-force simulation written
  here with numpy and scipy's ``solve_ivp`` (its own right-hand side and its own event
  logic; nothing from contin): slip until the bit speed falls through zero, stick (bit
  held, the rest of the chain moving) until the bit spring's torque has fallen to the
  static friction, repeated until the release state repeats.  The simulator is first
  checked on N = 1 against the closed form of the slip arc.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from contin import IntegrationOptions, ParameterError, continuation
from contin.models import lumped_drillstring

import reference

OMEGA2_FOLD_PENDULUM = 5.226288804945475


def integration(N: int) -> IntegrationOptions | None:
    """The engine's defaults for every N: the chain is not stiff (its Jacobian's largest
    decay rate is small against its rotation), so every segment is planned explicit, its
    steps from the error estimate."""
    return None


# ---------------------------------------------------------------- independent simulator
def chain_rhs(v: dict, N: int, stick: bool):
    """Printed convention of the chain, written out with numpy (module docstring)."""
    J1, c1, k1, k2, Om, Tbd, Jp, cs = (v[k] for k in ("J1", "c1", "k1", "k2", "Omega2", "Tbd", "Jp", "cs"))
    m = np.full(N, Jp / max(N - 1, 1))
    m[-1] = J1
    damping = np.zeros(N)
    damping[-1] = c1

    def f(t, y):
        phi, w = y[:N], y[N:]
        up = np.concatenate([[Om], w[:-1]])
        rel = w - up
        T = N * k1 * phi + N ** 3 * k2 * phi ** 3
        D = N * cs * rel
        D[0] = 0.0                                   # no dashpot next to the table
        below_T = np.concatenate([T[1:], [0.0]])
        below_D = np.concatenate([D[1:], [0.0]])
        dw = (below_T - T + below_D - D - damping * w) / m
        dw[-1] += Tbd / J1
        dphi = rel.copy()
        if stick:
            dw[-1] = 0.0
            dphi[-1] = -up[-1]
        return np.concatenate([dphi, dw])
    return f


def simulate_cycle(v: dict, N: int, tol: float = 1e-12, periods: int = 400):
    """Slip and stick durations of the attracting stick-slip cycle, by brute force."""
    k1, k2, Tbs, Om = v["k1"], v["k2"], v["Tbs"], v["Omega2"]
    theta = Tbs / k1 / N                              # k2 = 0 here: the release twist
    assert k2 == 0.0
    y = np.concatenate([np.full(N, theta), Om * (N - 1 - np.arange(N)) / N])

    def stop(t, y):
        return y[2 * N - 1]                           # bit speed
    stop.terminal, stop.direction = True, -1

    def release(t, y):
        th = y[N - 1]
        return N * k1 * th + N ** 3 * k2 * th ** 3 - Tbs
    release.terminal, release.direction = True, -1
    kw = dict(method="DOP853", rtol=1e-13, atol=1e-13)
    for _ in range(periods):
        s1 = solve_ivp(chain_rhs(v, N, False), (0.0, 100.0), y, events=stop, **kw)
        assert len(s1.t_events[0]), "the slip arc never stops"
        y1 = s1.y_events[0][0].copy()
        y1[2 * N - 1] = 0.0
        s2 = solve_ivp(chain_rhs(v, N, True), (0.0, 100.0), y1, events=release, **kw)
        assert len(s2.t_events[0]), "the bit is never released"
        y2 = s2.y_events[0][0]
        done = np.max(np.abs(y2 - y)) <= tol * (1 + np.max(np.abs(y)))
        y = y2
        if done:
            return float(s1.t_events[0][0]), float(s2.t_events[0][0])
    raise AssertionError("the simulated cycle did not settle")


def contin_cycle(m, integration=None):
    """(slip, stick, period) of contin's cycle at the model's base Omega2."""
    om = m.values["Omega2"]
    b = continuation.branch(m, "stick-slip", "Omega2", om, om + 0.01, integration=integration)
    assert b.values()[0] == om
    return (float(b.summary("time:slip")[0]), float(b.summary("time:stick")[0]),
            float(b.summary("period")[0]))


# ---------------------------------------------------------------- tests
@pytest.mark.parametrize("convention", ["printed", "physical"])
def test_one_element_fold_is_the_pendulum_closed_form(convention):
    f = continuation.locate_fold(lumped_drillstring.model(convention, N=1), "Omega2")
    assert f.label == "fold"
    assert abs(f.value - OMEGA2_FOLD_PENDULUM) <= 1e-10


def test_simulator_on_one_element_matches_closed_form():
    """The brute-force simulator is right where the answer is known: N = 1 (the pendulum),
    k2 = 0, against the closed form's slip and stick times (tests/reference.py)."""
    v = dict(lumped_drillstring.model(N=1).values)
    cf = reference.ClosedForm("printed", **{k: v[k] for k in ("J1", "c1", "k1", "k2", "Omega2")}).cycle()
    slip, stick = simulate_cycle(v, 1)
    assert abs(slip - cf.slip_time) <= 1e-9
    assert abs(stick - cf.stick_time) <= 1e-9


def test_two_elements_cycle_against_brute_force_simulation():
    m = lumped_drillstring.model(N=2)
    slip, stick, period = contin_cycle(m, integration(2))
    s_slip, s_stick = simulate_cycle(dict(m.values), 2)
    assert abs(slip - s_slip) <= 1e-8
    assert abs(stick - s_stick) <= 1e-8
    assert abs(period - (s_slip + s_stick)) <= 1e-8
    # the pipe changes the cycle: it is not the pendulum's
    p_slip, p_stick, _ = contin_cycle(lumped_drillstring.model(N=1))
    assert abs(slip - p_slip) > 1e-3


def test_bad_number_of_elements_is_refused():
    for bad in (0, -1, 2.0, True, lumped_drillstring.N_MAX + 1):
        with pytest.raises(ParameterError, match="N"):
            lumped_drillstring.model(N=bad)
    with pytest.raises(ParameterError, match="convention"):
        lumped_drillstring.model("upside-down", N=2)
    with pytest.raises(ParameterError, match="Tbd > Tbs"):
        lumped_drillstring.model("printed", N=3, Tbs=5000.0)
