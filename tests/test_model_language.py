"""The model language: several exits per mode, segment signatures, watched surfaces and
conditions, sections (smooth orbits), adaptive integration, the generalised front door.

References are closed forms derived in each test's docstring (never the engine's own
simulator): the linear forced oscillator's steady response, the Hopf normal form's
limit cycle, a first-order filter driven by it.
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from contin import (ContinuationOptions, CycleObject, FixedPointObject, HybridModel, ModelError,
                    NoSolution, Parameter, continuation)


# ---------------------------------------------------------------------- fixtures
def oscillator(one_exit: bool = False, **values) -> HybridModel:
    """Forced linear oscillator with a stop at x1 = d: x1'' + c x1' + k x1 = A cos(x3),
    x3' = w; the forcing phase x3 is reset by 2 pi at x3 = pi."""
    m = HybridModel("osc", ["x1", "x2", "x3"], [
        Parameter("k", 1.0, "", 0, 1e3, low_open=True), Parameter("c", 0.1, "", 0, 1e3),
        Parameter("A", 0.05, "", 0, math.inf), Parameter("w", 0.8, "", 0, 1e3, low_open=True),
        Parameter("d", 1.0, "", 0, 1e3, low_open=True), Parameter("e", 0.8, "", 0, 1)])
    x1, x2, x3 = m.x[0], m.x[1], m.x[2]
    k, c, A, w, d, e = (m.p[n] for n in ("k", "c", "A", "w", "d", "e"))
    m.add_mode("free", [x2, A * ca.cos(x3) - c * x2 - k * x1, w])
    m.add_surface("impact", x1 - d, +1, tangency_label="grazing")
    m.add_surface("phase", x3 - math.pi, +1, tangency_label="phase-tangency")
    if not one_exit:
        m.add_transition("free", "impact", "free", [x1, -e * x2, x3])
    m.add_transition("free", "phase", "free", [x1, x2, x3 - 2 * math.pi])

    def steady(v):
        a, th = response(v)
        t = -math.pi / v["w"]
        return np.array([a * math.cos(v["w"] * t - th), -a * v["w"] * math.sin(v["w"] * t - th), -math.pi])

    m.add_object(CycleObject("non-impacting", segments=[("free", "phase")], guess=steady))
    return m.with_values(**values)


def response(v) -> tuple[float, float]:
    """Amplitude and phase lag of the linear steady state x1 = a cos(w t - theta):
    a = A / sqrt((k - w^2)^2 + (c w)^2), tan theta = c w / (k - w^2)."""
    k, c, A, w = v["k"], v["c"], v["A"], v["w"]
    return A / math.hypot(k - w * w, c * w), math.atan2(c * w, k - w * w)


def hopf(**values) -> HybridModel:
    """Hopf normal form r' = mu r - r^3, theta' = 1 + b r^2, in Cartesian coordinates, with a
    first-order filter q' = -L (q - x) of the first coordinate, closed on the section y = 0
    (y increasing).  Limit cycle: r = sqrt(mu), period 2 pi / (1 + b mu); non-trivial
    multipliers exp(-2 mu T) (radial) and exp(-L T) (filter)."""
    m = HybridModel("hopf", ["x", "y", "q"], [
        Parameter("mu", 0.5, "", -10, 10), Parameter("b", 0.3, "", -10, 10),
        Parameter("L", 5.0, "1/s", 0, 1e9, low_open=True), Parameter("xmax", 1.2, "", 0, 10)])
    x, y, q = m.x[0], m.x[1], m.x[2]
    mu, b, L, xmax = (m.p[n] for n in ("mu", "b", "L", "xmax"))
    r2 = x * x + y * y
    om = 1 + b * r2
    m.add_mode("flow", [mu * x - om * y - r2 * x, om * x + mu * y - r2 * y, -L * (q - x)],
               holds={"x-limit": xmax - x})
    m.add_section("sec", y, +1)
    m.add_section("secx", x, +1)
    m.add_object(CycleObject("orbit", segments=[("flow", "sec")],
                             guess=lambda v: np.array([math.sqrt(max(v["mu"], 1e-3)), 0.0, 0.0])))
    m.add_object(CycleObject("orbit-x", segments=[("flow", "secx")],
                             guess=lambda v: np.array([0.0, -math.sqrt(max(v["mu"], 1e-3)), 0.0])))
    m.add_object(FixedPointObject("origin", "flow", lambda v: np.zeros(3)))
    return m.with_values(**values)


def filter_start(mu: float, b: float, L: float) -> float:
    """q at the section (theta = 0) on the limit cycle: q' = -L (q - r cos(om t)) has the
    periodic solution q = r L (L cos(om t) + om sin(om t)) / (L^2 + om^2)."""
    r, om = math.sqrt(mu), 1 + b * mu
    return r * L * L / (L * L + om * om)


# ---------------------------------------------------------------------- declarations
def test_declaration_errors_name_the_culprit():
    m = HybridModel("m", ["x", "v"], [Parameter("k", 1.0)])
    m.add_mode("a", [m.x[1], -m.x[0]])
    m.add_mode("b", [m.x[1], -m.x[0]])
    m.add_surface("s", m.x[0], -1)
    m.add_transition("a", "s", "b")
    with pytest.raises(ModelError, match="already leaves through surface s"):
        m.add_transition("a", "s", "a")
    with pytest.raises(ModelError, match="'slip\\+' is not a valid identifier"):
        m.add_mode("slip+", [m.x[1], -m.x[0]])
    with pytest.raises(ModelError, match="unknown surface 'nope'"):
        m.add_transition("a", "nope", "b")
    with pytest.raises(ModelError, match="unknown mode 'c'"):
        m.add_transition("a", "s", "c")
    with pytest.raises(ModelError, match="declared twice"):
        m.add_surface("s", m.x[1], 1)
    with pytest.raises(ModelError, match="not a valid identifier"):
        HybridModel("m", ["x-1"], [])
    m.add_section("sec", m.x[1], 1)
    with pytest.raises(ModelError, match="section"):
        m.add_transition("b", "sec", "a")
    m.add_surface("t", m.x[1], 1)
    m.add_transition("a", "t", "a")
    # two exits: the modes shorthand cannot say which; the signature can
    with pytest.raises(ModelError, match="mode a has 2 exits"):
        m.add_object(CycleObject("c1", ("a", "b"), lambda v: np.zeros(2)))
    with pytest.raises(ModelError, match="into b, but the next segment is in mode a"):
        m.add_object(CycleObject("c2", segments=[("a", "s")], guess=lambda v: np.zeros(2)))
    with pytest.raises(ModelError, match="no exit through surface t"):
        m.add_object(CycleObject("c3", segments=[("b", "t")], guess=lambda v: np.zeros(2)))
    with pytest.raises(ModelError, match="guess"):
        CycleObject("c4", segments=[("a", "s")])


def test_with_values_copies_do_not_share_declarations():
    m = oscillator()
    m2 = m.with_values(A=0.06)
    m2.add_observable("x1", m2.x[0])
    assert "x1" not in m.observables and "x1" in m2.observables
    assert m.values["A"] == 0.05 and m2.values["A"] == 0.06


# ---------------------------------------------------------------------- watched surfaces
def test_stop_watched_inside_the_non_impacting_orbit():
    """The non-impacting orbit's amplitude a = A / sqrt((k - w^2)^2 + (c w)^2) reaches the
    stop d at A = d sqrt((k - w^2)^2 + (c w)^2): the branch ends there, located to 1e-10,
    with the stop's tangency label, and no returned orbit goes beyond the stop."""
    m = oscillator()
    v = m.values
    A_graze = v["d"] * math.hypot(v["k"] - v["w"] ** 2, v["c"] * v["w"])
    b = continuation.branch(m, "non-impacting", "A", 0.05, 1.0)
    sp = b.special_points("grazing")
    assert len(sp) == 1 and sp[0].monitor == "watch[free:impact]"
    assert abs(sp[0].value - A_graze) < 1e-10
    assert b.values("A").max() <= A_graze + 1e-10
    for i in range(len(b)):
        X = np.hstack([X for _, _, X in b.orbit(i)])
        assert X[0].max() <= v["d"] + 1e-9
        a, _ = response(b.parameters_at(i))
        assert a * (1 - 2e-3) <= X[0].max() <= a + 1e-9     # 64 samples a period
    # beyond the grazing the orbit through the stop is refused, not returned
    with pytest.raises(NoSolution, match="leaves through surface impact"):
        continuation.branch(m.with_values(A=0.5), "non-impacting", "A", 0.5, 0.6)


def test_one_exit_declaration_never_runs_through_the_stop():
    """Declared the old way (no impact transition), the stop is no exit of the mode: the
    orbit is the linear one and it is followed as such (never mistaken for an impacting
    orbit); with the transition, the same orbit ends where it reaches the stop."""
    m = oscillator(one_exit=True)
    b = continuation.branch(m, "non-impacting", "A", 0.05, 0.5)
    a = [response(b.parameters_at(i))[0] for i in range(len(b))]
    x1max = [np.hstack([X for _, _, X in b.orbit(i)])[0].max() for i in range(len(b))]
    assert np.allclose(x1max, a, rtol=2e-3)
    assert b.values("A")[-1] == pytest.approx(0.5) and max(x1max) > 1.2    # beyond d = 1: no stop
    assert continuation.branch(oscillator(), "non-impacting", "A", 0.05, 0.5).values("A").max() \
        == pytest.approx(math.hypot(1 - 0.64, 0.08), abs=1e-10)


def test_locate_on_an_infinite_range_without_bounds():
    """A has the range [0, inf): locate searches outward from the base value."""
    m = oscillator()
    sp = continuation.locate(m, "A", obj="non-impacting")
    v = m.values
    assert sp.label == "grazing"
    assert abs(sp.value - v["d"] * math.hypot(v["k"] - v["w"] ** 2, v["c"] * v["w"])) < 1e-10
    assert set(sp.segment_times) == {"free"}
    assert abs(sp.segment_times["free"] - 2 * math.pi / v["w"]) < 1e-10


# ---------------------------------------------------------------------- smooth orbits, conditions
def test_smooth_cycle_on_a_section_against_the_normal_form():
    m = hopf()
    b = continuation.branch(m, "orbit", "mu", 0.5, 1.2)
    mu, T = b.values("mu"), b.summary("period")
    assert np.max(np.abs(T - 2 * np.pi / (1 + 0.3 * mu))) < 1e-9
    assert np.max(np.abs(b.U[:, 0] - np.sqrt(mu))) < 1e-9
    q = [filter_start(x, 0.3, 5.0) for x in mu]
    assert np.max(np.abs(b.U[:, 2] - q)) < 1e-9
    mult = np.sort(np.abs(b.multipliers), axis=1)
    expect = np.sort(np.stack([np.ones_like(mu), np.exp(-2 * mu * T), np.exp(-5.0 * T)], 1), axis=1)
    assert np.max(np.abs(mult - expect)) < 1e-8
    assert b.stable.all()
    assert all(np.all(b.summary(f"error:{s}") <= 1e-10) for s in ("flow",))


def test_a_condition_of_the_mode_ends_the_branch_where_it_is_touched():
    """holds={"x-limit": xmax - x}: the orbit's largest x is sqrt(mu), so the branch ends
    at mu = xmax^2 with label "x-limit" (the orbit is closed on x = 0, so that the largest x
    lies inside the segment)."""
    m = hopf(xmax=1.1)
    b = continuation.branch(m, "orbit-x", "mu", 0.5, 2.0)
    sp = b.special_points("x-limit")
    assert len(sp) == 1 and abs(sp[0].value - 1.21) < 1e-10
    assert b.values("mu").max() <= 1.21 + 1e-10


def test_a_stiff_segment_with_default_options():
    """The filter with L = 1e4 is stiff (explicit steps would need h < 2e-4); with the
    default options the segment is re-planned and the filter state on the cycle agrees
    with its closed form."""
    m = hopf(L=1e4, xmax=5.0)
    b = continuation.branch(m, "orbit", "mu", 0.5, 0.6,
                            options=ContinuationOptions(max_step=0.1))
    prob = b._problem
    assert prob.plan[0].scheme == "stiff"
    mu = b.values("mu")
    q = [filter_start(x, 0.3, 1e4) for x in mu]
    assert np.max(np.abs(b.U[:, 2] - q)) < 1e-9
    assert np.max(np.abs(b.summary("period") - 2 * np.pi / (1 + 0.3 * mu))) < 1e-9


# ---------------------------------------------------------------------- front door, bounds
def test_located_points_lie_inside_the_asked_range():
    from contin.models import drillstring
    m = drillstring.pendulum()
    with pytest.raises(NoSolution):
        continuation.locate_fold(m, "Omega2", bounds=(1.0, 5.22628))
    b = continuation.branch(m, "stick-slip", "Omega2", 5.0, 5.22628)
    assert not b.special_points("fold")
    assert b.values("Omega2").max() <= 5.22628 + 1e-12
    sp = continuation.locate(m, "Omega2")
    assert sp.label == "fold" and abs(sp.value - 5.226288804945475) < 1e-10
    assert set(sp.segment_times) == {"slip", "stick"}
    assert sp.slip_time == sp.segment_times["slip"]


def test_watch_lower_bound_never_above_the_interior_minimum():
    """The kernel's cheap bound (lower_bound_sx) against the exact Hermite minimum
    (interior_minimum) on random node data: never above it, and exact where the minimum
    lies on an interval next to an end node."""
    from contin.problems.segments import interior_minimum, lower_bound_sx
    rng = np.random.default_rng(7)
    fns = {}
    for _ in range(400):
        n = int(rng.integers(3, 14))
        own = bool(rng.integers(2))
        if (n, own) not in fns:
            T, S, D = (ca.SX.sym(c, 1, n) for c in "tsd")
            fns[n, own] = ca.Function("lb", [T, S, D], [lower_bound_sx(T, S, D, own)])
        t = np.concatenate([[0.0], np.sort(rng.uniform(0, 5, n - 1))])
        s = rng.normal(size=n) + rng.uniform(0, 3)
        sd = 3 * rng.normal(size=n)
        if rng.random() < 0.5:
            s[0] = 0.0                      # a segment starting on its surface
        lb = float(fns[n, own](t, s, sd))
        exact = float(interior_minimum(t, s, sd, own)[0])
        assert lb <= exact + 1e-12 * (1 + abs(exact))
