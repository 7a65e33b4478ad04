"""Bifurcations of equilibria (located by the engine) and the detectors' test functions.

References are independent of the code under test: closed forms derived in the
docstrings of ``bifurcation_models`` and here, the Guckenheimer-Holmes planar formula for
the Lyapunov coefficient (a different formula, with derivatives by finite differences),
and brute-force scipy simulation (variational equations, Poincare-map bisection).
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import brentq

import bifurcation_models as bm
from contin import continuation
from contin.bifurcations import (PointData, bialternate, codim2, compound2, cycle_fold, det,
                                 detector, hopf, nontrivial_multipliers, period_doubling, torus)
from contin.models import drillstring, drillstring_smooth

TOL = 1e-10


def _pair_products(ev, op):
    i, j = np.triu_indices(len(ev), 1)
    return np.real(np.prod(op(ev[i], ev[j])))


# ---------------------------------------------------------------------- test functions
@pytest.mark.parametrize("n", [2, 3, 4, 5, 7])
def test_equilibrium_test_functions_are_eigenvalue_products(n):
    """``hopf.test_function`` = prod (l_i + l_j) (bialternate up to n = 4, Orlando's formula
    beyond), ``fold.test_function`` = prod l_i, symbolically and numerically."""
    rng = np.random.default_rng(n)
    A = rng.normal(size=(n, n))
    ev = np.linalg.eigvals(A)
    S = ca.SX.sym("A", n, n)
    fn = ca.Function("t", [S], [ca.vertcat(hopf.test_function(S), det(S))])
    h, d = np.array(fn(A)).ravel()
    ref = _pair_products(ev, np.add)
    assert h == pytest.approx(ref, rel=1e-11)
    assert d == pytest.approx(np.real(np.prod(ev)), rel=1e-11)
    _same_values(np.linalg.eigvals(bialternate(A)), np.add(*[ev[k] for k in np.triu_indices(n, 1)]))
    assert np.linalg.det(compound2(A)) == pytest.approx(_pair_products(ev, np.multiply), rel=1e-9)
    assert hopf.orlando(A) == pytest.approx(ref, rel=1e-11)


def _same_values(a, b, tol=1e-9):
    """Equal as multisets (each value of ``b`` matched to its nearest unused one of ``a``)."""
    a = list(a)
    assert len(a) == len(b)
    for z in b:
        k = int(np.argmin([abs(z - y) for y in a]))
        assert abs(a.pop(k) - z) <= tol * max(1.0, abs(z))


def _monodromy_with(mu0, rest, rng):
    """A 4x4 matrix with eigenvector v for mu0 and non-trivial multipliers ``rest``
    (one real, one complex pair)."""
    V = rng.normal(size=(4, 4))
    D = np.zeros((4, 4))
    D[0, 0] = mu0
    D[1, 1] = rest[0].real
    D[2:, 2:] = [[rest[1].real, rest[1].imag], [-rest[1].imag, rest[1].real]]
    return V @ D @ np.linalg.inv(V), V[:, 0]


@pytest.mark.parametrize("mu0", [1.0, 0.0])
def test_cycle_test_functions_exclude_the_trivial_multiplier(mu0):
    """Deflation by the flow direction: the same values whether the trivial multiplier is
    1 (saltation monodromy) or 0 (projected on a section), symbolic = numeric = the closed
    products over the non-trivial multipliers."""
    rng = np.random.default_rng(7)
    rest = [complex(-0.5), 0.3 + 0.8j]
    mus = np.array([rest[0], rest[1], np.conj(rest[1])])
    M, v = _monodromy_with(mu0, rest, rng)
    S, f = ca.SX.sym("M", 4, 4), ca.SX.sym("f", 4)
    refs = {"cycle-fold": np.real(np.prod(mus - 1)), "period-doubling": np.real(np.prod(mus + 1)),
            "torus": np.real(np.prod([mus[i] * mus[j] - 1 for i, j in zip(*np.triu_indices(3, 1))]))}
    for mod in (cycle_fold, period_doubling, torus):
        d = mod.DETECTOR
        sym = float(ca.Function("t", [S, f], [mod.test_function(S, f)])(M, v))
        assert sym == pytest.approx(refs[d.label], rel=1e-10)
        assert d.values(PointData(M, v))[0] == pytest.approx(refs[d.label], rel=1e-10)
        assert detector(d.label) is d
    _same_values(nontrivial_multipliers(M, v), mus)


# ---------------------------------------------------------------------- Lyapunov coefficient
def _field(model):
    return model.vector_field("flow")


@pytest.mark.parametrize("a,b,w", [(-1.0, 0.5, 2.0), (0.3, -2.0, 0.7)])
def test_lyapunov_coefficient_of_the_hopf_normal_form(a, b, w):
    """l1 = 2 a / w with <q, q> = 1 and a / w with <q, q> = 1/2 (derivation in
    ``hopf``'s docstring); the predicted cycle is the exact circle r^2 = -mu / a."""
    m = bm.hopf_normal_form(a, b, w)
    p = m.pvec({**m.values, "mu": 0.0})
    assert hopf.lyapunov_coefficient(_field(m), [0, 0], p) == pytest.approx(2 * a / w, rel=1e-12)
    assert hopf.lyapunov_coefficient(_field(m), [0, 0], p, norm=0.5) == pytest.approx(a / w, rel=1e-12)
    nf = hopf.normal_form(_field(m), [0, 0], p, param=m.index("mu"))
    assert nf.omega == pytest.approx(w, rel=1e-14) and nf.alpha1 == pytest.approx(1.0, rel=1e-12)
    assert nf.criticality == ("supercritical" if a < 0 else "subcritical")
    dmu = -0.01 * np.sign(a)                  # the side where the cycle exists
    orbit = nf.cycle(dmu, np.linspace(0, 2 * np.pi, 7))
    assert np.hypot(*orbit) == pytest.approx(math.sqrt(-dmu / a), rel=1e-12)
    assert math.isnan(nf.amplitude(-dmu))


def test_lyapunov_coefficient_with_centre_manifold_and_coordinate_change():
    """Three states with quadratic coupling: l1 = 2 (a + 1/lam) / w (centre-manifold
    reduction in ``bifurcation_models.center_manifold``).  In coordinates x = T xi
    (T not orthogonal) the normalised eigenvector is T^-1 q / |T^-1 q|, so z scales by
    nu^(1/2), nu = |T^-1 q|^2, and l1 by 1/nu."""
    a, w, lam = -0.25, 1.5, 2.0
    m = bm.center_manifold(a, w, lam)
    p = m.pvec({**m.values, "mu": 0.0})
    f = _field(m)
    l1 = hopf.lyapunov_coefficient(f, np.zeros(3), p)
    assert l1 == pytest.approx(2 * (a + 1 / lam) / w, rel=1e-12)
    T = np.array([[1.0, 0.4, -0.3], [0.2, 2.0, 0.5], [-0.7, 0.1, 1.5]])
    Ti = np.linalg.inv(T)
    xi, ps = ca.SX.sym("xi", 3), ca.SX.sym("p", p.size)
    g = ca.Function("g", [xi, ps], [ca.mtimes(ca.DM(Ti), f(ca.mtimes(ca.DM(T), xi), ps))])
    q = np.array([1, -1j, 0]) / math.sqrt(2)
    nu = np.linalg.norm(Ti @ q) ** 2
    assert hopf.lyapunov_coefficient(g, np.zeros(3), p) == pytest.approx(l1 / nu, rel=1e-10)


def guckenheimer_holmes(F, x0, h=1e-2):
    """The planar formula (Guckenheimer & Holmes (3.4.11)) for a field ``F`` with a Hopf
    point at ``x0``: transform to Jordan form ``xi' = [[0, -w], [w, 0]] xi + (f, g)``
    with ``x = x0 + T xi``, then
    ``a = (f_xxx + f_xyy + g_xxy + g_yyy)/16 + (f_xy (f_xx + f_yy) - g_xy (g_xx + g_yy)
    - f_xx g_xx + f_yy g_yy) / (16 w)``, derivatives by central differences.
    Returns ``(a, w, nu)`` with ``nu = |T (1, -i)/2|^2``: then the normalised (<q, q> = 1)
    Lyapunov coefficient is ``a / (nu w)`` (``z`` of ``xi = z (1, -i)/2 + c.c.`` is
    ``nu^(-1/2)`` times the normalised one)."""
    J = np.column_stack([(F(x0 + e) - F(x0 - e)) / 2e-6 for e in 1e-6 * np.eye(2)])
    ev, V = np.linalg.eig(J)
    k = int(np.argmax(ev.imag))
    w = ev[k].imag
    T = np.column_stack([V[:, k].real, -V[:, k].imag])
    Ti = np.linalg.inv(T)
    G = lambda u, v: Ti @ F(x0 + T @ np.array([u, v]))
    d2 = lambda i, j: _mixed(G, i, j, h)
    d3 = lambda i, j, k: _mixed3(G, (i, j, k), h)
    fxx, fxy, fyy = d2(0, 0)[0], d2(0, 1)[0], d2(1, 1)[0]
    gxx, gxy, gyy = d2(0, 0)[1], d2(0, 1)[1], d2(1, 1)[1]
    a = ((d3(0, 0, 0)[0] + d3(0, 1, 1)[0] + d3(0, 0, 1)[1] + d3(1, 1, 1)[1]) / 16
         + (fxy * (fxx + fyy) - gxy * (gxx + gyy) - fxx * gxx + fyy * gyy) / (16 * w))
    nu = np.linalg.norm(T @ np.array([1, -1j]) / 2) ** 2
    return a, w, nu


def _mixed(G, i, j, h):
    e = np.eye(2) * h
    P = lambda s: G(*s)
    return (P(e[i] + e[j]) - P(e[i] - e[j]) - P(-e[i] + e[j]) + P(-e[i] - e[j])) / (4 * h * h)


def _mixed3(G, idx, h):
    # third derivative as a central difference of the mixed second derivative
    i, j, k = idx
    e = np.eye(2) * h
    shift = lambda s: (lambda u, v: G(u + s[0], v + s[1]))
    return (_mixed(shift(e[k]), i, j, h) - _mixed(shift(-e[k]), i, j, h)) / (2 * h)


@pytest.mark.parametrize("A", [0.7, 1.5])
def test_lyapunov_coefficient_of_the_brusselator_against_the_planar_formula(A):
    """Brusselator at its Hopf point B = 1 + A^2 (a cubic polynomial field: the central
    differences are exact up to round-off)."""
    m = bm.brusselator()
    v = {"A": A, "B": 1 + A * A}
    p = m.pvec(v)
    f = _field(m)
    F = lambda x: np.array(f(x, p)).ravel()
    x0 = np.array([A, (1 + A * A) / A])
    a, w, nu = guckenheimer_holmes(F, x0)
    assert w == pytest.approx(A, rel=1e-8)
    assert hopf.lyapunov_coefficient(f, x0, p) == pytest.approx(a / (nu * w), rel=1e-8)
    assert a < 0                                     # supercritical


# ---------------------------------------------------------------------- located by the engine
def _special(b, label):
    sp = b.special_points(label)
    assert len(sp) == 1, (label, b)
    return sp[0]


@pytest.mark.parametrize("a", [-1.0, 0.5])
def test_hopf_of_the_normal_form_located(a):
    m = bm.hopf_normal_form(a=a, b=0.5, w=2.0)
    b = continuation.branch(m, "origin", "mu", -1.0, 1.0)
    sp = _special(b, "hopf")
    assert abs(sp.value) < TOL
    assert sp.data["lyapunov"] == pytest.approx(2 * a / 2.0, rel=1e-9)
    assert sp.data["frequency"] == pytest.approx(2.0, rel=1e-10)
    assert sp.data["criticality"] == ("supercritical" if a < 0 else "subcritical")
    assert sp.data["alpha1"] == pytest.approx(1.0, rel=1e-9)
    assert b.labels[sp.index] == "hopf" and sp.kind == "smooth"
    assert b.stable[0] and not b.stable[-1]


def test_bautin_hopf_is_subcritical():
    """Bautin normal form: Hopf at mu = 0 with l1 = 4 (a = 2 in r' = mu r + 2 r^3 - r^5)."""
    b = continuation.branch(bm.bautin(), "origin", "mu", -0.5, 0.5)
    sp = _special(b, "hopf")
    assert abs(sp.value) < TOL
    assert sp.data["lyapunov"] == pytest.approx(4.0, rel=1e-9)
    assert sp.data["criticality"] == "subcritical"


@pytest.mark.parametrize("A", [0.7, 1.5])
def test_hopf_of_the_brusselator_located(A):
    m = bm.brusselator().with_values(A=A)
    b = continuation.branch(m, "equilibrium", "B", 0.5, 1 + A * A + 2)
    sp = _special(b, "hopf")
    assert abs(sp.value - (1 + A * A)) < TOL
    assert sp.data["frequency"] == pytest.approx(A, rel=1e-9)
    assert sp.data["period"] == pytest.approx(2 * math.pi / A, rel=1e-9)
    assert sp.parameters["A"] == A


def test_hopf_in_three_states_located():
    a, w, lam = -0.25, 1.5, 2.0
    b = continuation.branch(bm.center_manifold(a, w, lam), "origin", "mu", -0.3, 0.4)
    sp = _special(b, "hopf")
    assert abs(sp.value) < TOL
    assert sp.data["lyapunov"] == pytest.approx(2 * (a + 1 / lam) / w, rel=1e-9)


def test_fold_of_equilibria_located():
    """x' = p - x + x^3/3: fold at p = 2/3 (x = 1); one state, so no Hopf monitor."""
    m = bm.cubic_fold()
    prob = continuation.problem(m, "equilibrium")
    assert [mon.name for mon in prob.monitors] == ["det"]
    b = continuation.branch(m, "equilibrium", "p", 0.0, 1.0)
    sp = _special(b, "fold")
    assert abs(sp.value - 2 / 3) < TOL and abs(sp.u[0] - 1) < 1e-6
    assert sp.data["transversality"] == pytest.approx(1.0, rel=1e-6)   # w^T f_p / |f_p|


@pytest.mark.parametrize("beta2", [-1.0, -1.6])
def test_fold_and_hopf_of_the_bogdanov_takens_normal_form(beta2):
    """Fold at beta1 = beta2^2 / 4, Hopf at beta1 = 0 (beta2 < 0)."""
    m = bm.bogdanov_takens().with_values(beta2=beta2)
    b = continuation.branch(m, "equilibrium", "beta1", -0.5, 1.0)
    assert abs(_special(b, "fold").value - beta2 ** 2 / 4) < TOL
    h = _special(b, "hopf")
    assert abs(h.value) < TOL
    assert h.data["frequency"] == pytest.approx(math.sqrt(-beta2), rel=1e-9)


def test_neutral_saddle_is_not_a_hopf_point():
    """beta2 = 1: the Hopf test (trace = -x) vanishes at beta1 = 0 with eigenvalues +-1."""
    m = bm.bogdanov_takens().with_values(beta2=1.0)
    b = continuation.branch(m, "equilibrium", "beta1", -0.2, 0.2)
    assert not b.special_points("hopf") and "hopf" not in b.labels
    sp = _special(b, "neutral-saddle")
    assert abs(sp.value) < TOL and b.labels[sp.index] == "neutral-saddle"
    assert sp.data["eigenvalue"] == pytest.approx(1.0, rel=1e-9)


def test_hopf_curve_meets_the_fold_curve_at_bogdanov_takens():
    """The Hopf point continued in (beta2, beta1) stays on beta1 = 0; the fold monitor
    vanishes on it at the Bogdanov-Takens point (0, 0).  The fold curve is
    beta1 = beta2^2/4 and meets the Hopf monitor's zero there too."""
    m = bm.bogdanov_takens().with_values(beta2=-1.0)
    b = continuation.branch(m, "equilibrium", "beta1", -0.5, 1.0)
    hc = continuation.fold_curve(m, _special(b, "hopf"), "beta2", bounds=(-1.0, 1.0))
    assert np.max(np.abs(hc.values("beta1"))) < TOL
    bt = [s for s in hc.special if s.monitor == "det"]
    assert len(bt) == 1 and abs(bt[0].parameters["beta2"]) < 1e-9
    assert codim2.relabel(hc.meta["curve_of"], bt[0].label) == "bogdanov-takens"
    fc = continuation.fold_curve(m, _special(b, "fold"), "beta2", bounds=(-1.0, 1.0))
    b2 = fc.values("beta2")
    assert np.max(np.abs(fc.values("beta1") - b2 ** 2 / 4)) < TOL
    bt = [s for s in fc.special if s.monitor == "hopf"]
    assert len(bt) == 1 and abs(bt[0].parameters["beta2"]) < 1e-9
    assert codim2.relabel("fold", bt[0].label) == "bogdanov-takens"


@pytest.mark.parametrize("conv", drillstring.CONVENTIONS)
def test_drillstring_fixed_point_has_no_spurious_labels(conv):
    """The Coulomb pendulum's fixed point: trace f_x = -c1/J1 < 0 everywhere, det > 0:
    neither monitor changes sign."""
    b = continuation.branch(drillstring.pendulum(conv), "fixed-point", "Omega2", 0.5, 9.0)
    assert {s.label for s in b.special} == {"end"}
    assert set(b.labels) <= {"", "end"}


# ---------------------------------------------------------------------- smooth drill-string
def _tb_slope(w, v, conv):
    """d Tb / dw of ``Tb(w) = (lo + (hi - lo) e^{-s/vs}) tanh(w/eps)``, ``s = sqrt(w^2 +
    eps^2)`` (hi, lo: static, dynamic values of the convention), by hand."""
    hi, lo = (v["Tbs"], v["Tbd"]) if conv == "physical" else (v["Tbd"], v["Tbs"])
    eps, vs = v["eps"], v["vs"]
    s = math.hypot(w, eps)
    E = math.exp(-s / vs)
    th = math.tanh(w / eps)
    return -(hi - lo) * E * (w / s) / vs * th + (lo + (hi - lo) * E) * (1 - th * th) / eps


@pytest.mark.parametrize("conv", drillstring_smooth.CONVENTIONS)
@pytest.mark.parametrize("values", [{}, {"vs": 0.5, "eps": 0.02, "k2": 50.0}, {"c1": 80.0}])
def test_smooth_drillstring_hopf_against_the_linearisation(conv, values):
    """Hopf where c1 + Tb'(Omega2) = 0 (trace of the Jacobian), frequency sqrt(T'/J1)
    with T' = k1 + 3 k2 phi*^2 at the fixed point; subcritical (the unstable cycle is
    born there)."""
    m = drillstring_smooth.pendulum(conv, **values)
    v = m.values
    g = lambda om: v["c1"] + _tb_slope(om, v, conv)
    om_h = brentq(g, 0.5, 20.0, xtol=1e-14)
    b = continuation.branch(m, "fixed-point", "Omega2", 0.5, 20.0)
    sp = _special(b, "hopf")
    assert abs(sp.value - om_h) < TOL
    phi = sp.u[0]
    assert sp.data["frequency"] == pytest.approx(math.sqrt((v["k1"] + 3 * v["k2"] * phi ** 2) / v["J1"]),
                                                 rel=1e-9)
    assert sp.data["criticality"] == "subcritical"
    assert b.stable[-1] and not b.stable[0]
    # the normalised l1 against the planar formula (smooth but not polynomial: differences
    # with step 1e-3, accurate to about 1e-6)
    f = m.vector_field("slip")
    p = m.pvec(sp.parameters)
    a, w, nu = guckenheimer_holmes(lambda x: np.array(f(x, p)).ravel(), sp.u, h=1e-3)
    assert sp.data["lyapunov"] == pytest.approx(a / (nu * w), rel=1e-4)


def test_smooth_drillstring_conventions_agree_for_a_linear_spring():
    """For k2 = 0 the printed model is the mirror image of the physical one (values of
    Tbs and Tbd exchanged): the same Hopf point and Lyapunov coefficient."""
    out = []
    for conv in drillstring_smooth.CONVENTIONS:
        b = continuation.branch(drillstring_smooth.pendulum(conv), "fixed-point", "Omega2", 1.0, 8.0)
        out.append(_special(b, "hopf"))
    assert abs(out[0].value - out[1].value) < TOL
    assert out[0].data["lyapunov"] == pytest.approx(out[1].data["lyapunov"], rel=1e-8)


# ---------------------------------------------------------------------- cycles: detectors
@pytest.fixture(scope="module")
def rossler_pd():
    return bm.rossler_period_doubling(xtol=1e-11)


def test_period_doubling_detector_on_a_brute_force_monodromy(rossler_pd):
    """Rossler: the period-doubling value from Poincare-map bisection (``c_pd``), and the
    detector on the full 3x3 monodromy from scipy's variational equations: it changes sign
    there, and its zero agrees; the cycle-fold and torus tests do not vanish.  The same
    values for the monodromy projected on the section (trivial multiplier 0)."""
    c_pd = rossler_pd
    assert 2.8 < c_pd < 2.86
    rhs = lambda c: (lambda x: np.array(bm._rossler_rhs(c)(0.0, x)))
    state = {}

    def pd_value(c, det_=period_doubling.DETECTOR, project=False):
        x0, T, D, Phi = bm.rossler_cycle_point(c, start=state.get("xz"))
        state["xz"] = x0[[0, 2]]
        f0 = rhs(c)(x0)
        M = Phi
        if project:
            M = (np.eye(3) - np.outer(f0, [0, 1, 0]) / f0[1]) @ Phi
        return det_.values(PointData(M, f0))[0]

    c_det = brentq(pd_value, c_pd - 0.02, c_pd + 0.02, xtol=1e-11)
    assert abs(c_det - c_pd) < 1e-8
    for c in (c_pd - 0.02, c_pd + 0.02):
        assert pd_value(c) == pytest.approx(pd_value(c, project=True), rel=1e-8)
        assert pd_value(c, cycle_fold.DETECTOR) > 0 and pd_value(c, torus.DETECTOR) != 0
    assert pd_value(c_pd - 0.02) > 0 > pd_value(c_pd + 0.02)
    sw = period_doubling.DETECTOR.switching_data(bm.rossler_cycle_point(c_pd)[3])
    assert sw["multiplier"].real == pytest.approx(-1.0, abs=1e-7)


def test_cycle_fold_detector_on_the_bautin_cycles():
    """Bautin normal form: on the cycles s = r^2 (mu = s^2 - 2 s) the radial multiplier is
    exp(2 pi 4 s (1 - s)); the cycle-fold test from scipy's variational monodromy vanishes
    at s = 1, i.e. mu = -1."""
    m = bm.bautin()
    f = m.vector_field("flow")
    x, pp = ca.SX.sym("x", 2), ca.SX.sym("p", 1)
    fx = ca.Function("fx", [x, pp], [ca.jacobian(f(x, pp), x)])

    def value(s, want_mu=False):
        mu = s * s - 2 * s
        x0 = np.array([math.sqrt(s), 0.0])
        M = bm.monodromy(lambda z: np.array(f(z, [mu])).ravel(),
                         lambda z: np.array(fx(z, [mu])), x0, 2 * math.pi)
        flow = np.array(f(x0, [mu])).ravel()
        mult = nontrivial_multipliers(M, flow)
        assert mult[0].real == pytest.approx(math.exp(2 * math.pi * 4 * s * (1 - s)), rel=1e-8)
        return cycle_fold.DETECTOR.values(PointData(M, flow))[0]

    assert value(0.8) > 0 > value(1.2)
    s_fold = brentq(value, 0.8, 1.2, xtol=1e-12)
    assert abs(s_fold - 1) < 1e-8 and abs(s_fold ** 2 - 2 * s_fold + 1) < 1e-15


def test_every_detector_declares_its_defining_system():
    for label in ("fold", "hopf", "cycle-fold", "period-doubling", "torus"):
        d = detector(label)
        assert d.label == label and d.monitor and d.defining_system.equation
    assert all(detector(label).defining_system.wired
               for label in ("fold", "hopf", "cycle-fold", "period-doubling", "torus"))


def test_bautin_point_bracketed_on_the_hopf_curve():
    """On the Hopf curve mu = 0 of r' = mu r + beta r^3 - r^5, l1 = 2 beta: the sign change
    brackets beta = 0."""
    from contin.bifurcations.codim2 import bautin
    m = bm.bautin_family()
    b = continuation.branch(m, "origin", "mu", -0.5, 0.5)
    curve = continuation.fold_curve(m, _special(b, "hopf"), "beta", bounds=(-1.0, 1.0))
    beta = curve.values("beta")
    assert np.max(np.abs(curve.values("mu"))) < TOL
    assert bautin.lyapunov_along(curve, m, "flow") == pytest.approx(2 * beta, abs=1e-12)
    (i, j), = bautin.brackets(curve, m, "flow")
    assert beta[i] * beta[j] < 0 or 0 in (beta[i], beta[j])


def test_special_data_of_a_located_period_doubling(rossler_pd):
    """What the cycle problem will report at a located flip: the multiplier -1 and its
    eigenvector (an eigenvector of the scipy monodromy for -1)."""
    from contin.bifurcations import monitors, special_data
    x0, T, D, Phi = bm.rossler_cycle_point(rossler_pd)
    f0 = np.array(bm._rossler_rhs(rossler_pd)(0.0, x0))
    data = special_data("period-doubling", Phi, f0)
    v = data["eigenvector"]
    assert data["multiplier"].real == pytest.approx(-1.0, abs=1e-7)
    assert np.linalg.norm(Phi @ v + v) < 1e-6 and data["signature_repeats"] == 2
    S, f = ca.SX.sym("M", 3, 3), ca.SX.sym("f", 3)
    assert [d.label for d, _ in monitors("cycle", S, f)] == ["cycle-fold", "period-doubling", "torus"]
    assert [d.label for d, _ in monitors("cycle", S[:2, :2], f[:2])] == ["cycle-fold", "period-doubling"]


def test_smooth_drillstring_hopf_curve_in_damping():
    """``locate`` the Hopf point, ``curve`` it in (c1, Omega2): every point satisfies the
    closed-form condition c1 + Tb'(Omega2) = 0."""
    m = drillstring_smooth.pendulum("physical")
    sp = continuation.locate(m, "Omega2", label="hopf", obj="fixed-point")
    assert sp.label == "hopf" and sp.data["criticality"] == "subcritical"
    c = continuation.curve(m, sp, "c1", bounds=(30.0, 60.0))
    v = m.values
    res = [c1 + _tb_slope(om, v, "physical") for c1, om in zip(c.values("c1"), c.values("Omega2"))]
    assert len(c) > 5 and np.max(np.abs(res)) < 1e-8 * 60
    assert c.values("c1").min() == pytest.approx(30.0) and c.values("c1").max() == pytest.approx(60.0)
