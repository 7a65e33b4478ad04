"""Bifurcations of periodic orbits with the engine's cycles (sections, segment signatures).

The cycle problem does not declare the multiplier monitors yet.  ``with_detectors``
installs, for the duration of a test, the wiring proposed for ``problems/cycle.py``: the
detectors' test functions of the monodromy matrix, deflated by the flow direction at the
orbit's start, appended to the cycle's monitors (non-terminal, kind "smooth").  The
location is then the engine's generic one (Newton on the shooting system bordered by the
monitor).  References: closed forms, and brute-force scipy simulation in
``bifurcation_models`` (Poincare-map bisection for the Rossler flip).
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import bifurcation_models as bm
from contin import CycleObject, continuation
from contin.bifurcations import cycle_fold, monitors
from contin.models import drillstring_smooth
from contin.problems.base import Monitor
from contin.problems.cycle import Cycle

TOL = 1e-10


class CycleWithDetectors(Cycle):
    """The cycle problem plus the multiplier monitors (the proposed lines of cycle.py)."""

    def _build(self):
        u, ex = super()._build()
        m = self.model
        flow = m.vector_field(self.segment_modes[0])(self._x0[0], m.psym)
        found = monitors("cycle", ex.stability, flow)
        ex.M = ca.vertcat(ex.M, *[e for _, e in found])
        self.monitors += [Monitor(d.monitor, d.label, False, "smooth", d.message) for d, _ in found]
        return u, ex


@pytest.fixture
def with_detectors(monkeypatch):
    monkeypatch.setitem(continuation._KINDS, CycleObject, CycleWithDetectors)
    monkeypatch.setattr(continuation, "_PROBLEMS", {})


def test_fold_of_cycles_of_the_bautin_normal_form_located(with_detectors):
    """r' = mu r + 2 r^3 - r^5: the outer cycle (s = r^2 = 1 + sqrt(1 + mu)) turns at
    mu = -1 into the inner one; the cycle-fold monitor locates the turning point."""
    b = continuation.branch(bm.bautin(), "cycle", "mu", -0.9, -1.1)
    sp = b.special_points("cycle-fold")
    assert len(sp) == 1 and abs(sp[0].value + 1) < TOL
    assert sp[0].summary["period"] == pytest.approx(2 * math.pi, rel=1e-9)
    r2 = b.U[:, 0] ** 2 + b.U[:, 1] ** 2                  # start on y = 0: s = x0^2
    assert np.allclose(b.values() + 2 * r2 - r2 ** 2, 0, atol=1e-9)   # mu + 2 s - s^2 = 0
    assert not b.special_points("period-doubling") and not b.special_points("torus")


def test_period_doubling_of_the_rossler_cycle_located(with_detectors):
    """Against Poincare-map bisection with scipy (``rossler_period_doubling``)."""
    c_pd = bm.rossler_period_doubling(xtol=1e-12)
    b = continuation.branch(bm.rossler(), "cycle", "c", 2.5, 3.2)
    sp = b.special_points("period-doubling")
    assert len(sp) == 1 and abs(sp[0].value - c_pd) < 1e-8
    assert not b.special_points("cycle-fold") and not b.special_points("torus")
    mu = b.multipliers[sp[0].index]
    assert np.min(np.abs(mu + 1)) < 1e-6


def test_hopf_normal_form_cycle_against_its_closed_form():
    """The cycle r^2 = -mu/a with period 2 pi / (w + b r^2) (no detectors needed)."""
    a, b_, w = -1.0, 0.5, 2.0
    br = continuation.branch(bm.hopf_normal_form(a, b_, w), "cycle", "mu", 0.5, 0.1)
    mu = br.values()
    r2 = -mu / a
    assert np.allclose(br.U[:, 0] ** 2, r2, rtol=1e-9)
    assert np.allclose(br.summary("period"), 2 * math.pi / (w + b_ * r2), rtol=1e-9)
    # the non-trivial multiplier exp(2 pi R'(r) / omega), R' = mu + 3 a r^2 = -2 mu
    assert np.allclose(br.multipliers[:, 1].real, np.exp(-2 * mu * 2 * math.pi / (w + b_ * r2)),
                       rtol=1e-7)
    assert np.all(cycle_fold.DETECTOR.values_from_multipliers(br.multipliers[:, 1:]) < 0)


@pytest.mark.parametrize("conv", drillstring_smooth.CONVENTIONS)
def test_smooth_drillstring_oscillation_against_simulation(conv):
    """The large oscillation (eps = 0.5): the engine's orbit is periodic under scipy's
    Radau with its own section event, with the same period; both conventions agree."""
    m = drillstring_smooth.pendulum(conv, eps=0.5)
    b = continuation.branch(m, "oscillation", "Omega2", 4.6, 4.7)
    v = {**m.values, **b.parameters_at(0)}
    om = v["Omega2"]
    J1, c1, k1 = v["J1"], v["c1"], v["k1"]
    Tb = lambda w: float(drillstring_smooth.friction(w, v, conv))
    if conv == "physical":
        rhs = lambda t, s: [om - s[1], (k1 * s[0] - c1 * s[1] - Tb(s[1])) / J1]
    else:
        rhs = lambda t, s: [s[1] - om, (v["Tbs"] + v["Tbd"] - Tb(s[1]) - c1 * s[1] - k1 * s[0]) / J1]
    ev = lambda t, s: s[1] - om
    ev.direction, ev.terminal = 1, True
    x0, T = b.U[0, :2], b.U[0, 2]
    # half a period without events (the start lies on the section), then to the section
    half = solve_ivp(rhs, (0, T / 2), x0, method="Radau", rtol=1e-12, atol=1e-12)
    sol = solve_ivp(rhs, (T / 2, 3 * T), half.y[:, -1], method="Radau", rtol=1e-12, atol=1e-12,
                    events=ev)
    assert sol.t_events[0][0] == pytest.approx(T, rel=1e-8)
    assert np.allclose(sol.y_events[0][0], x0, rtol=1e-7, atol=1e-8)
    assert T == pytest.approx(5.61913403, rel=1e-7)       # the same for both conventions


def test_smooth_drillstring_fold_of_cycles_against_simulation(with_detectors):
    """eps = 0.5, vs = 1: the large oscillation folds with the unstable cycle born at the
    subcritical Hopf point.  Reference: a double fixed point of the scipy Poincare map
    (P(psi) = psi, P'(psi) = 1) by Newton's method."""
    m = drillstring_smooth.pendulum("physical", eps=0.5, vs=1.0)
    b = continuation.branch(m, "oscillation", "Omega2", 5.9, 6.3)
    sp = b.special_points("cycle-fold")
    assert len(sp) == 1
    om, psi = bm.smooth_drillstring_cycle_fold(dict(m.values), sp[0].u[0] + 0.01, sp[0].value + 0.001)
    assert abs(sp[0].value - om) < 1e-9 and abs(sp[0].u[0] - psi) < 1e-7
    assert b.stable[0] and not b.stable[-1]             # from the stable cycle to the unstable one


@pytest.mark.parametrize("model,label,dmu", [("hopf_normal_form", "supercritical", 0.02),
                                              ("bautin", "subcritical", -0.02)])
def test_hopf_cycle_start_on_the_section(model, label, dmu):
    """From a located Hopf point: the first-order cycle's point on the section y = 0 (upwards)
    against the exact circles (r^2 = -mu/a; Bautin's inner cycle s = 1 - sqrt(1 + mu)),
    to the first-order accuracy O(dmu)."""
    from contin.bifurcations import hopf
    m = getattr(bm, model)()
    b = continuation.branch(m, "origin", "mu", -0.5, 0.5)
    sp = b.special_points("hopf")[0]
    nf = hopf.normal_form(m.vector_field("flow"), sp.u, m.pvec(sp.parameters), param=m.index("mu"))
    assert nf.criticality == label
    with pytest.raises(ValueError):
        hopf.cycle_start(nf, -dmu, lambda x: x[1], +1)       # no cycle on that side
    x0, T = hopf.cycle_start(nf, dmu, lambda x: x[1], +1)
    r2 = -dmu / m.values["a"] if model == "hopf_normal_form" else 1 - math.sqrt(1 + dmu)
    assert abs(x0[1]) < 1e-12 and x0[0] > 0
    assert x0[0] == pytest.approx(math.sqrt(r2), rel=abs(dmu))
    assert T == pytest.approx(2 * math.pi / nf.omega)
