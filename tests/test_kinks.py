"""A mode's vector field that is not differentiable where a segment starts is refused.

A friction law written with ``fabs(w)`` in a slip mode entered at ``w = 0`` has the value of
the one-sided law there, but algorithmic differentiation takes ``d fabs(w)/dw = 0`` at
``w = 0`` where the slip mode needs ``+1``: the flow's first stage then has a wrong Jacobian
and so do the fundamental matrices and multipliers (an independent check measured the
non-trivial multipliers of a two-way friction oscillator off by about 1e-3).  Such a
declaration is refused with a message naming the mode, the operation and the remedy; the
same model written with the branch that holds inside the mode is solved.
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from contin import CycleObject, HybridModel, Parameter, continuation
from contin.errors import ModelError
from contin.problems.segments import kinks


def test_kinks_are_found_in_the_expression_graph():
    x = ca.SX.sym("x", 2)
    e = ca.vertcat(ca.exp(-ca.fabs(x[1])) * x[0] + ca.fmin(x[0], x[1]),
                   ca.if_else(x[0] < 1, x[1], 2) + ca.sqrt(x[0]) + ca.sign(x[1] - 3),
                   ca.copysign(x[0], x[1] + 2))
    found = {(op, str(a)) for op, a in kinks(e)}
    assert ("fabs", "x_1") in found and ("fmin", "(x_0-x_1)") in found
    assert ("<", "(x_0-1)") in found and ("sqrt", "x_0") in found
    assert ("sign", "(x_1-3)") in found and ("copysign", "(x_1+2)") in found
    assert kinks(ca.vertcat(x[0] ** 2, ca.sin(x[1]) * ca.exp(x[0]))) == []


def stribeck(law: str) -> HybridModel:
    """The drill-string pendulum (printed convention) with a Stribeck bit torque
    ``Tbd + (Tbs - Tbd) exp(-s/vs)``, ``s`` the bit speed written as ``law``."""
    m = HybridModel("stribeck", ["phi", "w"], [
        Parameter("Omega2", 4.0, "rad/s", 0, 100, low_open=True), Parameter("k1", 1.0, "", 0, 10, low_open=True),
        Parameter("c1", 0.05, "", 0, 10), Parameter("Tbs", 1.0, "", 0, 10, low_open=True),
        Parameter("Tbd", 1.5, "", 0, 10, low_open=True), Parameter("vs", 2.0, "", 0, 10, low_open=True)])
    phi, w = m.x[0], m.x[1]
    Om, k1, c1, Tbs, Tbd, vs = (m.p[n] for n in ("Omega2", "k1", "c1", "Tbs", "Tbd", "vs"))
    s = {"fabs": ca.fabs(w), "one-sided": w, "offset": ca.fabs(w + 10) - 10}[law]
    Tb = Tbd + (Tbs - Tbd) * ca.exp(-s / vs)
    m.add_mode("slip", [w - Om, (Tb - c1 * w - k1 * phi) / 1.0])
    m.add_mode("stick", [-Om, 0 * w])
    m.add_surface("release", k1 * phi - Tbs, direction=-1)
    m.add_surface("stick", w, direction=-1, tangency_label="fold")
    m.add_transition("slip", "stick", "stick")
    m.add_transition("stick", "release", "slip")
    m.add_observable("bit_speed", w)
    m.add_object(CycleObject("stick-slip", ["slip", "stick"],
                             lambda v: np.array([v["Tbs"] / v["k1"], 0.0])))
    return m


def test_fabs_at_a_segment_start_is_refused():
    with pytest.raises(ModelError, match=r"mode slip is not differentiable where segment slip "
                                         r"of stick-slip starts \(fabs of w"):
        continuation.branch(stribeck("fabs"), "stick-slip", "Omega2", 4.0, 4.1)


def test_the_one_sided_law_is_solved():
    b = continuation.branch(stribeck("one-sided"), "stick-slip", "Omega2", 4.0, 4.1)
    assert len(b) >= 2
    mu = np.sort(np.abs(b.multipliers[0]))
    assert mu[-1] == pytest.approx(1.0, abs=1e-9)       # the trivial multiplier


def test_a_kink_away_from_the_start_is_no_reason_to_refuse():
    # fabs(w + 10) - 10 equals w for w > -10: its kink is far from every state on the orbit
    a = continuation.branch(stribeck("offset"), "stick-slip", "Omega2", 4.0, 4.1)
    b = continuation.branch(stribeck("one-sided"), "stick-slip", "Omega2", 4.0, 4.1)
    assert np.allclose(a.U[0], b.U[0], rtol=0, atol=1e-10)
