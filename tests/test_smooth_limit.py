"""The smooth-friction drill-string on its way to the Coulomb model (issue 10, item 5).

``drillstring-smooth`` replaces Coulomb friction by
``Tb(w) = (Tbd + (Tbs - Tbd) exp(-sqrt(w^2 + eps^2)/vs)) tanh(w/eps)``.  Its unstable
cycle (born at the subcritical Hopf point) meets the stable large-amplitude oscillation at
a fold of cycles; the Coulomb model's counterpart is the non-smooth fold
``Omega2* = 5.2262888049`` where the stick-slip cycle meets the grazing orbit.

The path used here is ``eps = vs**2`` (docs/smooth-friction.md says why, and what the
brute-force computations below ``eps = 0.0625`` show about it).  The references are
independent of contin:

* the Coulomb values from the closed form of ``model.md`` (k2 = 0, physical convention):
  ``x = psi - psi*`` obeys ``x'' + 2 s x' + (k1/J1) x = 0`` from the release
  ``x(0) = (Tbs - Tbd - c1 Omega2)/k1``, ``x'(0) = Omega2``, and ``w = Omega2 - x'``;
  the fold solves ``w(t) = 0``, ``w'(t) = 0`` for ``(t, Omega2)``; the fold cycle's period
  is that slip time plus the stick time ``(Tbs - Tbd)/(k1 Omega2*)`` (the twist rises at
  ``Omega2`` from ``T = Tbd`` to ``T = Tbs``); its largest bit speed is the maximum of
  ``w(t)`` over the slip arc;
* the smooth model's fold of cycles by brute force: scipy's DOP853 on the smooth ODE
  (friction law written out here), a Poincare section ``w = Omega2`` crossed upwards with
  its own event, the return map ``P(psi)``; two cycles exist where
  ``max_psi (P(psi) - psi) > 0`` and none near the fold where it is negative, and the fold
  is the root of that maximum in ``Omega2`` (bracketed: ``brentq`` checks the existence on
  one side and the absence on the other);
* the Hopf point as the root of ``c1 + Tb'(Omega2) = 0`` (the trace of the fixed point's
  Jacobian), ``Tb'`` by a complex-step derivative of the law written out here.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq, fsolve, minimize_scalar

from contin import continuation
from contin.models import drillstring_smooth

#: base values of the physical convention (model.md)
J1, C1, K1, TBS, TBD = 374.0, 42.0, 473.0, 4000.0, 2000.0
#: coarse members of the path eps = vs^2 (the figure has the whole sequence)
MEMBERS = (0.7, 0.6, 0.5)


# ------------------------------------------------------------------ Coulomb references
def coulomb_fold() -> dict:
    """Omega2*, slip time, period and largest bit speed of the Coulomb fold cycle from
    the closed form of model.md (see the module docstring)."""
    s = C1 / (2 * J1)
    wd = math.sqrt(K1 / J1 - s * s)

    def xdot(t, om, der=0):
        a = (TBS - TBD - C1 * om) / K1
        b = (om + s * a) / wd
        # x(t) = e^{-st}(a cos + b sin); derivatives by the complex exponent r = -s + i wd
        z = complex(a, -b) * complex(-s, wd) ** (1 + der) * np.exp(complex(-s, wd) * t)
        return z.real

    def eqs(y):
        t, om = y
        return [om - xdot(t, om), -xdot(t, om, 1)]       # w = 0, w' = 0

    t, om = fsolve(eqs, [4.9, 5.2], xtol=1e-14)
    assert max(abs(e) for e in eqs([t, om])) < 1e-9
    r = minimize_scalar(lambda u: xdot(u, om), bounds=(0.0, t), method="bounded",
                        options={"xatol": 1e-10})
    return {"Omega2": om, "slip": t, "period": t + (TBS - TBD) / (K1 * om),
            "bit_speed_max": om - r.fun}


def test_coulomb_closed_form_matches_model_md():
    """The closed form reproduces model.md's reference values."""
    c = coulomb_fold()
    assert c["Omega2"] == pytest.approx(5.2262888049, abs=1e-9)
    assert c["slip"] == pytest.approx(4.9167089224, abs=1e-9)


# ------------------------------------------------------------------ brute force
def _friction(w, eps, vs):
    """The law, written out independently of the model file (numpy, complex-safe)."""
    return (TBD + (TBS - TBD) * np.exp(-np.sqrt(w * w + eps * eps) / vs)) * np.tanh(w / eps)


def _return(om, eps, vs, psi):
    """First return of the state (psi, w = Omega2) to the section w = Omega2 (upwards):
    (psi after one turn, return time, largest bit speed on the way)."""
    def f(t, y):
        return [om - y[1], (K1 * y[0] - C1 * y[1] - _friction(y[1], eps, vs)) / J1]

    up = lambda t, y: y[1] - om
    up.direction, up.terminal = 1, True
    top = lambda t, y: f(t, y)[1]
    top.direction = -1
    # leave the section for a quarter of the linear period, then stop on it
    t0 = 0.5 * math.pi * math.sqrt(J1 / K1)
    a = solve_ivp(f, (0, t0), [psi, om], method="DOP853", rtol=1e-12, atol=1e-12, events=top)
    b = solve_ivp(f, (t0, 100.0), a.y[:, -1], method="DOP853", rtol=1e-12, atol=1e-12,
                  events=[up, top])
    assert b.t_events[0].size, "no return to the section"
    tops = [y[1] for y in a.y_events[0]] + [y[1] for y in b.y_events[1]]
    return b.y_events[0][0][0], b.t_events[0][0], max(tops)


def _excess(om, eps, vs, lo, hi):
    """max over psi in [lo, hi] of P(psi) - psi, and where: positive while the two cycles
    exist (P has two fixed points there), negative past the fold."""
    r = minimize_scalar(lambda p: p - _return(om, eps, vs, p)[0], bounds=(lo, hi),
                        method="bounded", options={"xatol": 1e-9})
    return -r.fun, r.x


def brute_force_fold(eps, vs, om_lo, om_hi, psi_lo, psi_hi) -> dict:
    where = {}

    def g(om):
        e, where[om] = _excess(om, eps, vs, psi_lo, psi_hi)
        return e

    om = brentq(g, om_lo, om_hi, xtol=1e-11)
    psi = where[om] if om in where else _excess(om, eps, vs, psi_lo, psi_hi)[1]
    _, period, wmax = _return(om, eps, vs, psi)
    return {"Omega2": om, "psi": psi, "period": period, "bit_speed_max": wmax}


# ------------------------------------------------------------------ contin
def contin_fold(conv: str, vs: float):
    """contin's fold of cycles of the oscillation on the path eps = vs^2, sought upwards
    from a little below it (5.13 - 2.1 eps: where the large oscillation exists for these
    members; a start above the fold would end in an error, not in a wrong value)."""
    start = 5.13 - 2.1 * vs * vs
    m = drillstring_smooth.pendulum(conv, eps=vs * vs, vs=vs, Omega2=start)
    return continuation.locate(m, "Omega2", label="cycle-fold", obj="oscillation",
                               bounds=(start, 7.0))


def test_fold_of_cycles_towards_coulomb_against_brute_force():
    """On the coarse members vs = 0.7, 0.6, 0.5 (eps = vs^2):

    * contin's fold of cycles at vs = 0.6 (value, twist on the section, period, largest bit
      speed) against the scipy bisection on the existence of the two cycles;
    * the printed convention (the mirror image for k2 = 0) at vs = 0.7: the same fold and
      cycle, the twist on the section mirrored;
    * the fold, the fold cycle's period and its largest bit speed lie below the Coulomb fold
      cycle's, and their distances shrink monotonically.  No extrapolation is asserted: below
      eps = 0.0625 the fold's distance stalls near 0.148 before it shrinks again
      (docs/smooth-friction.md).

    One test, so that each member is computed once (nothing is kept across tests)."""
    sps = [contin_fold("physical", vs) for vs in MEMBERS]
    assert all(sp.label == "cycle-fold" for sp in sps)
    vs, sp = MEMBERS[1], sps[1]
    psi = sp.u[0]
    ref = brute_force_fold(vs * vs, vs, sp.value - 0.02, sp.value + 0.02, psi - 0.1, psi + 0.1)
    assert abs(sp.value - ref["Omega2"]) < 1e-8
    assert abs(psi - ref["psi"]) < 1e-4            # the maximum of P - psi is flat in psi
    assert sp.summary["period"] == pytest.approx(ref["period"], abs=1e-6)
    # the engine's maximum is taken over its dense samples: a few 1e-7 low
    assert sp.summary["bit_speed_max"] == pytest.approx(ref["bit_speed_max"], abs=1e-5)

    pr, ph = contin_fold("printed", MEMBERS[0]), sps[0]
    assert abs(pr.value - ph.value) < 1e-9
    assert pr.summary["period"] == pytest.approx(ph.summary["period"], abs=1e-8)
    assert pr.summary["bit_speed_max"] == pytest.approx(ph.summary["bit_speed_max"], abs=1e-6)
    assert pr.u[0] == pytest.approx((TBS + TBD) / K1 - ph.u[0], abs=1e-8)   # phi = psi mirrored

    c = coulomb_fold()
    d = np.array([[sp.value - c["Omega2"], sp.summary["period"] - c["period"],
                   sp.summary["bit_speed_max"] - c["bit_speed_max"]] for sp in sps])
    assert np.all(d < 0)
    assert np.all(np.diff(np.abs(d), axis=0) < 0)


@pytest.mark.parametrize("conv", drillstring_smooth.CONVENTIONS)
@pytest.mark.parametrize("vs", [0.7, 0.3])
def test_hopf_point_on_the_path(conv, vs):
    """Where the unstable cycle is born: c1 + Tb'(Omega2) = 0 on the path eps = vs^2
    (Tb' by complex step of the law written out above; the printed law has the same
    slope for k2 = 0 with Tbs, Tbd exchanged: its torque is Tbs + Tbd - Tb)."""
    eps, h = vs * vs, 1e-30
    slope = lambda om: _friction(complex(om, h), eps, vs).imag / h
    # the root above the weakening's steepest part (below 2 vs the tanh step's slope wins)
    om_h = brentq(lambda om: C1 + slope(om), 2 * vs, 10 * vs + 3, xtol=1e-14)
    m = drillstring_smooth.pendulum(conv, eps=eps, vs=vs, Omega2=om_h + 0.5)
    sp = continuation.locate(m, "Omega2", label="hopf", obj="fixed-point")
    assert abs(sp.value - om_h) < 1e-10
    assert sp.data["criticality"] == "subcritical"


def test_the_figures_extrapolations_are_exact_on_their_forms():
    """figures/smooth.py's extrapolations of the scipy sequences (reported in section 8 of
    the reproduction report): ``log_fit`` recovers F0 of F0 + vs (a + b ln(1/vs)) from three
    members exactly, ``aitken`` that of F0 + a vs^p at geometric vs; the local orders of
    a power law are its exponent."""
    import sys
    from pathlib import Path
    root = str(Path(__file__).resolve().parent.parent)
    if root not in sys.path:
        sys.path.insert(0, root)
    from figures import smooth
    vs = [0.32, 0.2048, 0.131072]
    F = lambda v: 5.2 + v * (0.7 + 2.0 * math.log(1 / v))
    assert smooth.log_fit([{"vs": v, "Omega2": F(v)} for v in vs]) == pytest.approx(5.2, abs=1e-12)
    G = lambda v: 5.2 - 3.0 * v ** 0.75
    assert smooth.aitken([G(v) for v in vs]) == pytest.approx(5.2, abs=1e-12)
    ms = [{"vs": v, "Omega2": G(v)} for v in vs]
    assert smooth.orders(ms, "Omega2", {"Omega2": 5.2}) == pytest.approx([0.75, 0.75], abs=1e-12)


def test_path_b_fold_of_cycles_by_contin_against_the_existence_bracket():
    """Path B (eps = vs^2/25) at vs = 0.32, eps = 0.004096: the friction law's tanh step is
    1e-3 of the slip speeds wide, its creep phase stiff.  contin's fold of cycles of the
    ``oscillation-creep`` object (the creep phase, bit speed below 3 eps, a segment of its
    own; its steps meshed by the planner) at integration tolerance 1e-10 lies inside the
    brute-force bracket: just below it the return map (scipy, written out here) still has
    two fixed points (max (P(psi) - psi) > 0), just above it none; and the fold cycle's
    period is the scipy return time from contin's start state."""
    from contin import IntegrationOptions
    vs = 0.32
    eps = vs * vs / 25
    m = drillstring_smooth.pendulum("physical", eps=eps, vs=vs, Omega2=7.0)
    sp = continuation.locate(m, "Omega2", label="cycle-fold", obj="oscillation-creep",
                             bounds=(7.0, 9.0), integration=IntegrationOptions(tolerance=1e-10))
    assert sp.label == "cycle-fold"
    om, psi = sp.value, sp.u[0]
    delta = 2e-8
    below, _ = _excess(om - delta, eps, vs, psi - 0.05, psi + 0.05)
    above, _ = _excess(om + delta, eps, vs, psi - 0.05, psi + 0.05)
    assert below > 0 > above
    _, period, _ = _return(om, eps, vs, psi)
    assert sp.summary["period"] == pytest.approx(period, abs=1e-6)
    # the Coulomb fold lies below it (path B approaches from above)
    assert om > coulomb_fold()["Omega2"]
