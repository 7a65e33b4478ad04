"""Two-parameter curves of every located point (``continuation.curve``) and the
codimension-two points met on them, against closed forms of small normal forms and
brute-force Poincare-map bisection with scipy (written out here).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

import bifurcation_models as bm
from contin import CycleObject, FixedPointObject, HybridModel, Parameter, continuation
from contin.errors import OptionError

TOL = 1e-10


def _one(b, label):
    sp = b.special_points(label)
    assert len(sp) == 1, (label, b)
    return sp[0]


def _inner(c):
    """The points of a curve that are not its ends."""
    return slice(1, len(c) - 1)


# ---------------------------------------------------------------------- models
def zero_hopf() -> HybridModel:
    """``x' = (b2 + z) x - om y - x r^2``, ``y' = om x + (b2 + z) y - y r^2``, ``z' = b1 + z^2``.

    Equilibria ``x = y = 0``, ``z^2 = -b1``; Jacobian ``diag-block(b2 + z +- i om, 2 z)``.
    Fold: ``z = 0``, i.e. ``b1 = 0``.  Hopf: ``b2 + z = 0``, i.e. ``z = -b2`` and
    ``b1 = -b2^2`` (for every ``b2``; ``-l1`` from ``-x r^2``, non-degenerate).  Both
    curves meet at ``b1 = b2 = 0``, where ``f_x`` has eigenvalues ``0, +-i om``: the
    zero-Hopf point.  On the fold curve the Hopf monitor is ``(b2^2 + om^2) 2 b2``: zero
    only there; on the Hopf curve ``det f_x = 2 z om^2``: zero only there."""
    m = HybridModel("zero-hopf", ["x", "y", "z"],
                    [Parameter("b1", -0.25, "", -10, 10), Parameter("b2", 0.3, "", -10, 10),
                     Parameter("om", 1.5, "", 0, 10, low_open=True)])
    x, y, z = (m.x[i] for i in range(3))
    b1, b2, om = m.p["b1"], m.p["b2"], m.p["om"]
    r2 = x ** 2 + y ** 2
    m.add_mode("flow", [(b2 + z) * x - om * y - x * r2, om * x + (b2 + z) * y - y * r2, b1 + z ** 2])
    m.add_object(FixedPointObject("eq", "flow",
                                  lambda v: np.array([0.0, 0.0, -math.sqrt(max(-v["b1"], 0.0))])))
    return m


def bautin_cycles() -> HybridModel:
    """``r' = mu r + b r^3 - r^5``, ``theta' = 1`` (Cartesian), cycles on the section ``y = 0``.

    Cycles: ``R(s) = mu + b s - s^2 = 0`` with ``s = r^2``; a fold of cycles where the root
    is double, ``b - 2 s = 0``: ``s = b / 2`` and **mu = -b^2 / 4** (``b > 0``).  The radial
    multiplier is ``exp(2 pi s R'(s) ...)``: 1 exactly there.  As ``b -> 0`` the folding
    cycle shrinks onto the origin: the Bautin point ``mu = b = 0`` (``l1 = 2 b``)."""
    m = HybridModel("bautin-cycles", ["x", "y"], [Parameter("mu", -0.2, "", -1, 1),
                                                  Parameter("b", 1.0, "", -1, 2)])
    x, y = m.x[0], m.x[1]
    mu, b = m.p["mu"], m.p["b"]
    r2 = x ** 2 + y ** 2
    g = b * r2 - r2 ** 2
    m.add_mode("flow", [mu * x - y + g * x, x + mu * y + g * y])
    m.add_object(FixedPointObject("origin", "flow", lambda v: np.zeros(2)))
    m.add_section("section", y, +1)

    def guess(v):
        s = v["b"] / 2 + math.sqrt(max(v["b"] ** 2 / 4 + v["mu"], 0.0))
        return np.array([math.sqrt(max(s, 1e-12)), 0.0])
    m.add_object(CycleObject("cycle", segments=[("flow", "section")], guess=guess))
    return m


def torus_cycle(om: float = 1.3) -> HybridModel:
    """A cycle ``r = 1`` of ``x' = -y + x (1 - r^2)``, ``y' = x + y (1 - r^2)`` (period 2 pi)
    with a rotating transverse pair ``(u, v)``: ``u' = g u - om v``, ``v' = om u + g v``,
    ``g = nu - eta^2``.  Non-trivial multipliers: ``exp(-4 pi)`` (radial) and
    ``exp(2 pi (g +- i om))``: a torus bifurcation where ``g = 0``, **nu = eta^2**, with angle
    ``theta = 2 pi om`` (mod 2 pi): strong resonances 1:q at ``om = 1 / q``."""
    m = HybridModel("torus-cycle", ["x", "y", "u", "v"],
                    [Parameter("nu", -0.1, "", -10, 10), Parameter("eta", 0.0, "", -10, 10),
                     Parameter("om", om, "", -10, 10)])
    x, y, u, v = (m.x[i] for i in range(4))
    nu, eta, om_ = m.p["nu"], m.p["eta"], m.p["om"]
    r2 = x ** 2 + y ** 2
    g = nu - eta ** 2
    m.add_mode("flow", [-y + x * (1 - r2), x + y * (1 - r2), g * u - om_ * v, om_ * u + g * v])
    m.add_section("section", y, +1)
    m.add_object(CycleObject("cycle", segments=[("flow", "section")],
                             guess=lambda v: np.array([1.0, 0.0, 0.0, 0.0])))
    return m


def fold_flip() -> HybridModel:
    """The cycles of :func:`bautin_cycles` (radius ``r``, ``s = r^2``) with a transverse pair
    ``(u, v)`` that turns by a half twist per period: ``(u, v)' = (J/2 + c I + D) (u, v)``,
    ``J`` the rotation generator, ``D = [[x, y], [y, -x]]``.  Along the cycle, in the frame
    turning with ``theta / 2``, ``D`` is ``r diag(1, -1)``, so the transverse multipliers are
    ``-exp(2 pi (c +- r))``: a **period doubling where c = -r**.  With the fold of cycles at
    ``s = b / 2``, ``mu = -b^2/4``: the fold-flip points are ``c = -sqrt(b / 2)``, e.g.
    ``b = 1/2, mu = -1/16`` at ``c = -1/2``, and ``mu = -1/4, c = -sqrt(1/2)`` at ``b = 1``."""
    m = HybridModel("fold-flip", ["x", "y", "u", "v"],
                    [Parameter("mu", -0.2, "", -1, 1), Parameter("b", 1.0, "", -1, 2),
                     Parameter("c", -0.5, "", -2, 2)])
    x, y, u, v = (m.x[i] for i in range(4))
    mu, b, c = m.p["mu"], m.p["b"], m.p["c"]
    r2 = x ** 2 + y ** 2
    g = b * r2 - r2 ** 2
    m.add_mode("flow", [mu * x - y + g * x, x + mu * y + g * y,
                        -v / 2 + c * u + (x * u + y * v), u / 2 + c * v + (y * u - x * v)])
    m.add_section("section", y, +1)

    def guess(p):
        s = p["b"] / 2 + math.sqrt(max(p["b"] ** 2 / 4 + p["mu"], 0.0))
        return np.array([math.sqrt(max(s, 1e-12)), 0.0, 0.0, 0.0])
    m.add_object(CycleObject("cycle", segments=[("flow", "section")], guess=guess))
    return m


# ---------------------------------------------------------------------- equilibria
def test_hopf_curve_of_the_brusselator_is_b_equals_1_plus_a_squared():
    """Hopf points of the Brusselator: trace ``B - 1 - A^2 = 0``."""
    m = bm.brusselator()
    sp = _one(continuation.branch(m, "equilibrium", "B", 2.0, 4.0), "hopf")
    c = continuation.curve(m, sp, "A", bounds=(0.5, 2.5))
    A, B = c.values("A"), c.values("B")
    assert len(c) > 5 and A.min() == pytest.approx(0.5) and A.max() == pytest.approx(2.5)
    assert np.max(np.abs(B - 1 - A ** 2)) < 1e-9
    assert c.kind == "fixed-point:hopf-curve" and c.meta["curve_of"] == "hopf"
    assert "det(2 f_x (.) I)" in c.meta["defining_system"]
    assert [s.kind for s in c.special] == ["bound", "bound"]     # nothing codim-2 on it


def test_bogdanov_takens_on_the_hopf_and_the_fold_curve():
    """``x' = y``, ``y' = beta1 + beta2 x + x^2 - x y``: Hopf curve ``beta1 = 0`` (for
    ``beta2 < 0``), fold curve ``beta1 = beta2^2 / 4``; both meet at the Bogdanov-Takens
    point ``(0, 0)`` (double zero eigenvalue), labelled so on both curves."""
    m = bm.bogdanov_takens().with_values(beta2=-0.5)
    b = continuation.branch(m, "equilibrium", "beta1", -0.5, 1.0)
    hc = continuation.curve(m, _one(b, "hopf"), "beta2", bounds=(-1.0, 1.0))
    fc = continuation.curve(m, _one(b, "fold"), "beta2", bounds=(-1.0, 1.0))
    for c, meets in ((hc, "det"), (fc, "hopf")):
        bt = _one(c, "bogdanov-takens")
        assert bt.monitor == meets and c.labels[bt.index] == "bogdanov-takens"
        assert abs(bt.parameters["beta1"]) < 1e-9 and abs(bt.parameters["beta2"]) < 1e-9
        assert np.max(np.abs(bt.data["eigenvalues"])) < 1e-6
    assert np.max(np.abs(hc.values("beta1"))) < TOL
    assert np.max(np.abs(fc.values("beta1") - fc.values("beta2") ** 2 / 4)) < TOL


def test_zero_hopf_where_the_hopf_curve_meets_the_fold_curve():
    """Hopf curve ``b1 = -b2^2``, fold curve ``b1 = 0``; the zero-Hopf point at (0, 0)
    with frequency ``om`` (see :func:`zero_hopf`)."""
    m = zero_hopf()
    b = continuation.branch(m, "eq", "b1", -0.25, 0.5)
    hc = continuation.curve(m, _one(b, "hopf"), "b2", bounds=(-1.0, 1.0))
    assert np.max(np.abs(hc.values("b1") + hc.values("b2") ** 2)) < TOL
    fc = continuation.curve(m, _one(b, "fold"), "b2", bounds=(-1.0, 1.0))
    assert np.max(np.abs(fc.values("b1"))) < TOL
    for c in (hc, fc):
        zh = _one(c, "zero-hopf")
        assert abs(zh.parameters["b1"]) < TOL and abs(zh.parameters["b2"]) < TOL
        assert zh.data["frequency"] == pytest.approx(1.5, rel=1e-9)
        assert not c.special_points("bautin") and not c.special_points("bogdanov-takens")


def test_bautin_point_located_on_the_hopf_curve():
    """``r' = mu r + beta r^3 - r^5``: Hopf curve ``mu = 0`` with ``l1 = 2 beta``, Bautin at
    ``beta = 0``; located on the curve, not only bracketed."""
    m = bm.bautin_family()
    sp = _one(continuation.branch(m, "origin", "mu", -0.5, 0.5), "hopf")
    c = continuation.curve(m, sp, "beta", bounds=(-1.0, 1.0))
    gh = _one(c, "bautin")
    assert abs(gh.parameters["beta"]) < TOL and abs(gh.parameters["mu"]) < TOL
    assert abs(gh.data["lyapunov"]) < TOL and c.labels[gh.index] == "bautin"
    assert np.max(np.abs(c.values("mu"))) < TOL


# ---------------------------------------------------------------------- cycles
def test_fold_of_cycles_curve_of_the_bautin_normal_form():
    """``mu = -b^2 / 4`` along the curve; it ends where the cycle shrinks onto the origin,
    at the Bautin point ``mu = b = 0`` (refined on the origin's Hopf curve, where
    ``l1 = 2 b``: the traced end itself is only as good as the vanishing amplitude allows)."""
    m = bautin_cycles()
    sp = _one(continuation.branch(m, "cycle", "mu", -0.2, -0.3), "cycle-fold")
    assert sp.value == pytest.approx(-0.25, abs=TOL) and sp.data["multiplier"].real == pytest.approx(1, abs=1e-8)
    c = continuation.curve(m, sp, "b", bounds=(-1.0, 2.0))
    b, mu = c.values("b"), c.values("mu")
    inner = _inner(c)
    assert np.max(np.abs(mu[inner] + b[inner] ** 2 / 4)) < 1e-9
    s = c.U[inner, 0] ** 2                      # the start on y = 0: s = x0^2 = b / 2
    assert np.max(np.abs(s - b[inner] / 2)) < 1e-9
    gh = _one(c, "bautin")
    assert gh.index == 0 and abs(gh.parameters["b"]) < TOL and abs(gh.parameters["mu"]) < TOL
    assert abs(gh.data["lyapunov"]) < TOL and gh.data["frequency"] == pytest.approx(1.0, rel=1e-12)
    assert np.array_equal(c.U[0], gh.u) and np.max(np.abs(gh.u[:2])) < TOL       # the origin,
    assert gh.u[2] == pytest.approx(2 * math.pi, rel=1e-12)                     # T = 2 pi
    assert c.values("b").max() == pytest.approx(2.0)


def test_fold_flip_on_the_fold_of_cycles_and_the_period_doubling_curve():
    """See :func:`fold_flip`: on the fold-of-cycles curve (c = -1/2) the period-doubling
    monitor vanishes at b = 1/2, mu = -1/16; on the period-doubling curve (b = 1) the
    fold-of-cycles monitor at mu = -1/4, c = -sqrt(1/2)."""
    m = fold_flip()
    fold = _one(continuation.branch(m, "cycle", "mu", -0.2, -0.3), "cycle-fold")
    c = continuation.curve(m, fold, "b", bounds=(0.3, 0.8))
    ff = _one(c, "fold-flip")
    assert ff.parameters["b"] == pytest.approx(0.5, abs=1e-9)
    assert ff.parameters["mu"] == pytest.approx(-1 / 16, abs=1e-9)
    assert np.min(np.abs(ff.data["multipliers"] + 1)) < 1e-8 and np.min(np.abs(ff.data["multipliers"] - 1)) < 1e-8
    pd = _one(continuation.branch(m, "cycle", "c", -0.5, -1.0), "period-doubling")
    assert pd.value == pytest.approx(-math.sqrt(0.5 + math.sqrt(0.05)), abs=1e-9)   # -r, s = 1/2 + sqrt(1/20)
    c = continuation.curve(m, pd, "mu", bounds=(-0.26, -0.2))
    ff = _one(c, "fold-flip")
    assert ff.parameters["mu"] == pytest.approx(-0.25, abs=1e-9)
    assert ff.parameters["c"] == pytest.approx(-math.sqrt(0.5), abs=1e-9)


def _rossler_pd(b: float, lo: float, hi: float, start, a: float = 0.2) -> float:
    """``c`` where the Rossler period-1 orbit's Poincare map (section ``y = 0`` upwards) has
    the multiplier -1: brentq on ``min eig + 1`` of the map Jacobian at its fixed point
    (Newton's method on the map), the map and its Jacobian from the state and variational
    equations (scipy DOP853, its own event location, the fundamental matrix projected
    along the flow onto the section).  ``start``: ``(x, z)`` where Newton's method starts."""
    def ret(c, xz):
        def var(t, s):
            x, y, z = s[:3]
            J = np.array([[0.0, -1.0, -1.0], [1.0, a, 0.0], [z, 0.0, x - c]])
            return np.concatenate([[-y - z, x + a * y, b + z * (x - c)],
                                   (J @ s[3:].reshape(3, 3)).ravel()])
        ev = lambda t, s: s[1] if t > 1e-3 else 1.0
        ev.direction, ev.terminal = 1, True
        sol = solve_ivp(var, (0, 50), np.r_[xz[0], 0.0, xz[1], np.eye(3).ravel()],
                        method="DOP853", rtol=1e-12, atol=1e-13, events=ev)
        e = sol.y_events[0][0]
        f = np.array([-e[1] - e[2], e[0] + a * e[1], b + e[2] * (e[0] - c)])
        proj = np.eye(3) - np.outer(f, [0.0, 1.0, 0.0]) / f[1]
        D = (proj @ e[3:].reshape(3, 3))[np.ix_([0, 2], [0, 2])]
        return np.array([e[0], e[2]]), D

    state = {"xz": np.asarray(start, float)}

    def g(c):
        xz = state["xz"]
        for _ in range(30):
            P, D = ret(c, xz)
            step = np.linalg.solve(D - np.eye(2), -(P - xz))
            xz = xz + step
            if np.max(np.abs(step)) < 1e-11:
                break
        state["xz"] = xz
        return float(np.min(np.linalg.eigvals(ret(c, xz)[1]).real) + 1.0)

    return brentq(g, lo, hi, xtol=1e-11)


def test_period_doubling_curve_of_the_rossler_cycle_against_poincare_bisection():
    m = bm.rossler()
    sp = _one(continuation.branch(m, "cycle", "c", 2.7, 3.0), "period-doubling")
    c = continuation.curve(m, sp, "b", bounds=(0.15, 0.3))
    assert c.values("b").min() == pytest.approx(0.15) and c.values("b").max() == pytest.approx(0.3)
    for i in (0, len(c) - 1):
        b = c.values("b")[i]
        ref = _rossler_pd(b, c.values("c")[i] - 0.01, c.values("c")[i] + 0.01, c.U[i, [0, 2]])
        assert abs(c.values("c")[i] - ref) < 1e-8, (b, c.values("c")[i], ref)
        assert np.min(np.abs(c.multipliers[i] + 1)) < 1e-6


def test_torus_curve_and_its_strong_resonances():
    """``nu = eta^2`` along the torus curve in eta; in om (at nu = eta = 0) the pair's angle
    ``2 pi om`` passes ``2 pi / 4`` and ``2 pi / 3`` at ``om = 1/4`` and ``1/3``."""
    m = torus_cycle()
    sp = _one(continuation.branch(m, "cycle", "nu", -0.1, 0.1), "torus")
    assert abs(sp.value) < TOL and sp.data["angle"] == pytest.approx(2 * math.pi * 1.3 - 2 * math.pi, rel=1e-9)
    c = continuation.curve(m, sp, "eta", bounds=(-0.5, 0.5))
    assert np.max(np.abs(c.values("nu") - c.values("eta") ** 2)) < TOL
    m = torus_cycle(om=0.2)
    sp = _one(continuation.branch(m, "cycle", "nu", -0.1, 0.1), "torus")
    c = continuation.curve(m, sp, "om", bounds=(0.2, 0.45))
    for q in (4, 3):
        r = _one(c, f"resonance-1:{q}")
        assert r.parameters["om"] == pytest.approx(1 / q, abs=1e-9)
    assert np.max(np.abs(c.values("nu"))) < TOL


# ---------------------------------------------------------------------- refusals, files
def test_curve_refuses_points_without_a_curve():
    m = bm.bautin_family()
    sp = _one(continuation.branch(m, "origin", "mu", -0.5, 0.5), "hopf")
    with pytest.raises(OptionError, match="located in mu"):
        continuation.curve(m, sp, "mu")
    with pytest.raises(OptionError, match="direction"):
        continuation.curve(m, sp, "beta", direction=2)
    c = continuation.curve(m, sp, "beta", bounds=(-1.0, 1.0))
    with pytest.raises(OptionError, match="codimension two"):
        continuation.curve(m, _one(c, "bautin"), "mu")
    with pytest.raises(OptionError, match="'bound.beta.' is not a test function"):
        continuation.curve(m, c.special_points("end")[0], "mu")
    with pytest.raises(OptionError, match="SpecialPoint"):
        continuation.curve(m, {"label": "hopf"}, "beta")
    hnf = bm.hopf_normal_form()
    end = _one(continuation.branch(hnf, "cycle", "mu", 0.5, -0.1), "hopf")
    with pytest.raises(OptionError, match="zero-amplitude end"):
        continuation.curve(hnf, end, "a")


def test_curve_with_codim2_points_round_trips_through_files(tmp_path):
    from contin.branch import Branch
    m = zero_hopf()
    b = continuation.branch(m, "eq", "b1", -0.25, 0.5)
    c = continuation.curve(m, _one(b, "hopf"), "b2", bounds=(-1.0, 1.0))
    for ext in ("json", "csv"):
        c.save(tmp_path / f"c.{ext}")
        d = Branch.load(tmp_path / f"c.{ext}", model=m)
        zh = _one(d, "zero-hopf")
        assert zh.data["frequency"] == _one(c, "zero-hopf").data["frequency"]
        assert np.array_equal(zh.data["eigenvalues"], _one(c, "zero-hopf").data["eigenvalues"])
        assert d.meta["curve_of"] == "hopf" and d.labels == c.labels
