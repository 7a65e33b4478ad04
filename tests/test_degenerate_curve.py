"""A curve whose start is a degenerate point: another test function vanishes together with
the pinned one (tester 7, finding (b) 1).

The two-way-slip orbit of the symmetric Coulomb oscillator (``coulomb_models``) ends where
its velocity reversal ``cross_neg`` reaches the static-friction boundary (the sliding
bifurcation, ``switch:cross_neg``); by the orbit's symmetry the other reversal
(``cross_pos``) reaches it at the same moment, all along the curve of that point in ``w``.
The curve must not stop at the rounding noise of ``where[pos->cross_pos]`` (it once
returned 3 points within 6e-6 of w = 0.6, ended by two spurious ``switch:cross_pos``
points), must say that the twin vanishes with it, and must agree with a brute-force
reference.  The same point reached from the stick-slip side (both stick durations vanish)
is refused as degenerate, not as virtual.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import fsolve

import coulomb_models
from contin import continuation
from contin.errors import DegeneratePoint, NoSolution

K, C, FD, FS = 1.0, 0.05, 0.2, 0.25


def _pos_half(x1, th1, F0, w):
    """The pos slip from the reversal (x1, u = 0) at phase th1 over half a forcing period."""
    rhs = lambda t, y: [y[1], -K * y[0] - C * y[1] + F0 * math.cos(th1 + w * t) - FD]
    return solve_ivp(rhs, (0.0, math.pi / w), [x1, 0.0], method="DOP853", rtol=1e-13,
                     atol=1e-15, dense_output=True)


def reference_F0(w: float, guess: tuple[float, float, float]) -> float:
    """Brute force, without contin: the symmetric two-way-slip orbit maps the reversal
    (x1, 0) at phase th1 onto (-x1, 0) at th1 + pi (the symmetry (x, u, th) -> (-x, -u,
    th + pi)); at the sliding bifurcation the force there is at the static-friction bound,
    F0 cos th1 - k x1 = Fs.  Three equations in (x1, th1, F0), solved by fsolve."""
    def eqs(v):
        x1, th1, F0 = v
        end = _pos_half(x1, th1, F0, w).y[:, -1]
        return [end[0] + x1, end[1], F0 * math.cos(th1) - K * x1 - FS]

    sol, info, ok, msg = fsolve(eqs, guess, xtol=1e-13, full_output=True)
    # converged (or no further improvement possible at this xtol) to a residual at rounding
    assert ok in (1, 3), msg
    assert max(abs(r) for r in eqs(sol)) < 1e-12, (sol, eqs(sol))
    x1, th1, F0 = sol
    # the pos half slips throughout (u > 0 inside), as the orbit's signature says
    half = _pos_half(x1, th1, F0, w)
    tt = np.linspace(0, math.pi / w, 2001)[1:-1]
    assert np.all(half.sol(tt)[1] > 0)
    return float(F0)


@pytest.fixture(scope="module")
def symmetric():
    m = coulomb_models.model()
    b = continuation.branch(m, "slip2", "F0", 1.0, 0.3)
    sp = b.special[-1]
    return m, sp, continuation.curve(m, sp, "w", bounds=(0.5, 0.7))


def test_symmetric_curve_covers_the_range(symmetric):
    _, _, c = symmetric
    w = c.values("w")
    assert len(c) >= 10
    assert w.min() == pytest.approx(0.5, abs=1e-12) and w.max() == pytest.approx(0.7, abs=1e-12)
    # no special points of rounding noise: only the two bounds
    assert [s.label for s in c.special] == ["end", "end"]
    assert "cross_pos does not apply" not in c.stop_reason


def test_symmetric_curve_names_the_coincident_monitor(symmetric):
    _, _, c = symmetric
    note = c.meta["untracked"]["where[pos->cross_pos]"]
    assert "switch:cross_pos" in note and "switch:cross_neg" in note and "vanishes" in note
    assert note in c.stop_reason


@pytest.mark.parametrize("target", [0.5, 0.7])
def test_symmetric_curve_against_brute_force(symmetric, target):
    """The curve's ends at the bounds of w (and its start, the located point at w = 0.6)
    against the brute-force reference."""
    _, sp, c = symmetric
    assert abs(sp.value - reference_F0(0.6, (-0.5, -2.6, 0.49))) < 1e-8
    w = c.values("w")
    i = int(np.argmin(np.abs(w - target)))
    assert abs(w[i] - target) < 1e-12
    F0 = float(c.values("F0")[i])
    names = list(c.unknown_names)
    u = c.U[i]
    guess = (round(u[names.index("x0[pos]")], 2), round(u[names.index("th0[pos]")], 2),
             round(F0, 2))
    assert abs(F0 - reference_F0(target, guess)) < 1e-8


def test_asymmetric_control_unchanged():
    """Regression guard (the same on the old engine): the asymmetric orbit's curve."""
    m = coulomb_models.model(Fa=0.05)
    b = continuation.branch(m, "slip2", "F0", 1.0, 0.3)
    sp = b.special[-1]
    assert sp.label == "switch:cross_pos"
    assert sp.value == pytest.approx(0.5232382726649224, abs=1e-10)
    c = continuation.curve(m, sp, "w", bounds=(0.5, 0.7))
    assert len(c) == 25
    assert [s.label for s in c.special] == ["end", "end"]
    assert "untracked" not in c.meta
    assert c.stop_reason == "low end: w reached its bound 0.5; high end: w reached its bound 0.7"
    F0 = c.values("F0")
    assert F0[0] == pytest.approx(0.866617147636282, abs=1e-10)
    assert F0[-1] == pytest.approx(0.34623987076152113, abs=1e-10)


def test_stick_slip_side_refused_as_degenerate():
    m = coulomb_models.model(F0=0.45)
    v = continuation.locate(m, "F0", label="vanishing:stick.2", obj="ss2")
    with pytest.raises(DegeneratePoint) as e:
        continuation.curve(m, v, "w", bounds=(0.5, 0.7))
    msg = str(e.value)
    assert isinstance(e.value, NoSolution)
    assert "degenerate" in msg and "virtual" not in msg.split("not virtual")[0]
    assert "T[stick.1]" in msg and "T[stick.2]" in msg
