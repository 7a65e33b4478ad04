"""The impact oscillator (models/impact.py) against closed forms and brute-force simulation.

Closed form (derivation).  Without impacts ``x1'' + c x1' + k x1 = A cos(x3)``, ``x3 = w t``,
has the steady response ``x1 = Re(A e^{i x3} / (k - w^2 + i c w)) = a cos(x3 - theta)`` with
``a = A / sqrt((k - w^2)^2 + (c w)^2)``, ``theta = atan2(c w, k - w^2)``; its largest ``x1`` is
``a``, so it touches the stop ``x1 = d`` (with zero velocity, at ``x3 = theta``) where
``a = d``: the grazing curve ``A_g(w) = d sqrt((k - w^2)^2 + (c w)^2)``, ``A_g(1) = c d = 0.1``
at the defaults.  The one-impact orbits meet the non-impacting one there (impact velocity 0).

Brute force.  A ``solve_ivp`` (DOP853, 1e-12) of the field with its own events: the stop
(``x1 - d`` increasing -> ``x2 := -e x2``) and the end of the forcing period (``x3 - pi``
increasing); the Poincaré map at ``x3 = -pi`` and its fixed point by Newton's method.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from hybrid_reference import newton_fixed_point, run_until

import casadi as ca
from contin import (CycleObject, HybridModel, ModelError, NoSolution, Parameter,
                    continuation)
from contin.models import impact

BASE = dict(k=1.0, c=0.1, A=1.0, w=1.0, d=1.0, e=0.8)


def grazing_A(w, k=1.0, c=0.1, d=1.0):
    return d * math.hypot(k - w * w, c * w)


def field(p):
    return lambda y: [y[1], p["A"] * math.cos(y[2]) - p["c"] * y[1] - p["k"] * y[0], p["w"]]


def period_map(p, x12):
    """One forcing period from ``x3 = -pi``: (state at the next ``x3 = -pi``, impact
    velocities met on the way, time)."""
    y = np.array([x12[0], x12[1], -math.pi])
    t_total, impacts = 0.0, []
    rhs = field(p)
    events = [(lambda y: y[0] - p["d"], +1), (lambda y: y[2] - math.pi, +1)]
    for _ in range(50):
        t, y, k, _ = run_until(rhs, y, events, 10 * 2 * math.pi / p["w"], max_step=0.05)
        t_total += t
        if k == 1:
            return y[:2], impacts, t_total
        impacts.append(y[1])
        y[1] = -p["e"] * y[1]            # leaving the stop: x1 - d = 0 and decreasing, no event
    raise RuntimeError("chattering: more than 50 impacts in one period")


def reference_orbit(p, x12):
    """Fixed point of the period map near ``x12``, its impact velocities and its period."""
    fp = newton_fixed_point(lambda z: period_map(p, z)[0], x12)
    _, impacts, T = period_map(p, fp)
    return fp, impacts, T


@pytest.fixture(scope="module")
def model():
    return impact.model()


@pytest.fixture(scope="module")
def one_impact_branch(model):
    return continuation.branch(model, "one-impact", "A", start=1.0, stop=0.02)


def max_x1(b, i):
    return max(float(np.max(X[0])) for _, _, X in b.orbit(i))


def test_one_impact_branch_ends_at_grazing(one_impact_branch):
    b = one_impact_branch
    sp = b.special_points("grazing")
    assert sp, b.stop_reason
    assert abs(sp[0].value - 0.1) < 1e-10
    for i in range(len(b)):
        assert max_x1(b, i) <= BASE["d"] + 1e-9


def test_one_impact_branch_against_simulation(one_impact_branch):
    b = one_impact_branch
    A = b.values("A")
    near = int(np.argmin(np.where(A > 0.1 + 1e-4, A, np.inf)))   # nearest to the grazing
    for i in sorted({0, len(b) // 3, 2 * len(b) // 3, near}):
        p = b.parameters_at(i)
        segs = b.orbit(i)
        assert [s[0] for s in segs] == ["free", "free"]
        x_start = segs[0][2][:, 0]
        v_impact = float(segs[0][2][1, -1])
        assert abs(x_start[2] + math.pi) < 1e-10
        fp, impacts, T = reference_orbit(p, x_start[:2])
        assert len(impacts) == 1, (p["A"], impacts)
        assert abs(impacts[0] - v_impact) < 1e-8, (p["A"], impacts[0], v_impact)
        assert np.max(np.abs(fp - x_start[:2])) < 1e-8
        assert abs(b.summary("period")[i] - T) < 1e-8
        assert abs(T - 2 * math.pi / p["w"]) < 1e-8


def test_grazing_located_from_both_objects(model):
    # without a label: the first terminal non-smooth point met, the grazing
    g1 = continuation.locate(model, "A", obj="one-impact")
    assert g1.label == "grazing" and abs(g1.value - 0.1) < 1e-10
    g2 = continuation.locate(model.with_values(A=0.05), "A", label="grazing", obj="non-impacting")
    assert abs(g2.value - 0.1) < 1e-10


def test_non_impacting_branch_closed_form(model):
    b = continuation.branch(model.with_values(A=0.02), "non-impacting", "A", start=0.02, stop=1.0)
    assert b.special_points("grazing"), b.stop_reason
    assert abs(b.values("A").max() - 0.1) < 1e-10
    a = b.values("A") / grazing_A(1.0)                # amplitude a = A / A_g * d, d = 1
    assert np.max(np.abs(b.summary("position_max") - a)) < 1e-9
    assert np.max(np.abs(b.summary("period") - 2 * math.pi)) < 1e-9
    for i in range(len(b)):
        assert max_x1(b, i) <= BASE["d"] + 1e-9


def test_grazing_curve_closed_form(model):
    g = continuation.locate(model, "A", label="grazing", obj="one-impact")
    curve = continuation.curve(model, g, "w", bounds=(0.5, 1.5))
    w, A = curve.values("w"), curve.values("A")
    assert w.min() <= 0.5 + 1e-9 and w.max() >= 1.5 - 1e-9, curve.stop_reason
    err = np.abs(A - np.array([grazing_A(x) for x in w]))
    assert err.max() < 1e-9, (w[np.argmax(err)], err.max())


# Above resonance the one-impact orbit near the grazing exists for A < A_g (its impact
# velocity grows like A_g - A).  At the grazing the second segment (impact -> phase)
# starts on the stop with zero velocity: its watch of the stop vanishes there together
# with the first segment's tangential arrival.  The point is the grazing (the arrival's
# monitor, located to 1e-12), not a touching inside free.2 located 1e-8 off on the side
# where the impact velocity is negative (w = 1.2: 7.1e-8 off; w = 1.3: not located).
@pytest.mark.parametrize("w", [1.2, 1.3, 1.4])
def test_grazing_where_the_next_segment_starts_on_the_stop(w):
    m = impact.model(w=w)
    g = continuation.locate(m, "A", obj="one-impact")
    assert g.label == "grazing" and g.monitor == "transversality[free.1->impact]", g.message
    assert g.message.startswith("arrival of free.1 on impact became tangential"), g.message
    assert abs(g.value - grazing_A(w)) < 1e-10, (g.value, grazing_A(w))
    assert g.summary["position_max"] <= BASE["d"] + 1e-10


def test_branch_in_w_ends_at_the_grazing():
    # A = 1, d = 0.5: A_g(w) = A where (1 - w^2)^2 + (0.1 w)^2 = 4, w^2 = (1.99 + sqrt(1.99^2 + 12)) / 2
    w_g = math.sqrt((1.99 + math.sqrt(1.99 ** 2 + 12)) / 2)
    b = continuation.branch(impact.model(w=1.3, d=0.5), "one-impact", "w", start=1.3, stop=2.5)
    sp = [s for s in b.special if s.label == "grazing"]
    assert sp and sp[0].monitor == "transversality[free.1->impact]", b.stop_reason
    assert abs(sp[0].value - w_g) < 1e-10, (sp[0].value, w_g)
    assert b.values("w")[-1] == sp[0].value


# ---------------------------------------------------------------------- the old way
def _declare(transitions, obj, phase_surface=True):
    """The impact oscillator declared by hand with the given transitions and cycle."""
    m = HybridModel("impact-old", ["x1", "x2", "x3"],
                    [Parameter(n, v) for n, v in BASE.items()])
    x1, x2, x3 = m.x[0], m.x[1], m.x[2]
    k, c, A, w, d, e = (m.p[n] for n in BASE)
    m.add_mode("free", [x2, A * ca.cos(x3) - c * x2 - k * x1, w])
    m.add_surface("impact", x1 - d, +1, tangency_label="grazing")
    if phase_surface:
        m.add_surface("phase", x3 - math.pi, +1)
    if "impact" in transitions:
        m.add_transition("free", "impact", "free", reset=[x1, -e * x2, x3])
    if "phase" in transitions:
        m.add_transition("free", "phase", "free", reset=[x1, x2, x3 - 2 * math.pi])
    m.add_object(obj)
    return m


OLD_WAYS = {
    # both transitions, the cycle given with the one-exit shorthand
    "shorthand": lambda: _declare(("impact", "phase"), CycleObject(
        "one-impact", modes=("free",), guess=impact.one_impact_start)),
    # one exit only: the impact, the forcing phase never reset
    "impact-only": lambda: _declare(("impact",), CycleObject(
        "one-impact", modes=("free",), guess=impact.one_impact_start), phase_surface=False),
    # a cycle that ignores the phase surface: impact to impact
    "ignores-phase": lambda: _declare(("impact", "phase"), CycleObject(
        "one-impact", segments=[("free", "impact")], guess=impact.one_impact_start)),
}


@pytest.mark.parametrize("way", list(OLD_WAYS))
def test_old_declaration_refused_or_right(way, one_impact_branch):
    """Never an orbit through the stop: either refused, or the one-impact orbit itself."""
    try:
        m = OLD_WAYS[way]()
        b = continuation.branch(m, "one-impact", "A", start=1.0, stop=0.5)
    except (ModelError, NoSolution):
        return
    ref = reference_orbit(dict(BASE), impact.one_impact_start(BASE)[:2])
    for i in range(len(b)):
        assert max_x1(b, i) <= BASE["d"] + 1e-9, f"{way}: orbit through the stop"
    i0 = int(np.argmin(np.abs(b.values("A") - 1.0)))
    assert b.values("A")[i0] == 1.0
    v = [float(X[1, -1]) for _, _, X in b.orbit(i0)]
    assert min(abs(x - ref[1][0]) for x in v) < 1e-8


# ---------------------------------------------------------------------- the fold of cycles
# Just below the grazing the one-impact orbit has a fold.  Closed form: the flight between
# impacts is linear, x = A p(x3) + y with the unit steady response p(x3) = a (cos(x3 - theta),
# -w sin(x3 - theta)) (a = 1 / sqrt((k - w^2)^2 + (c w)^2)) and y' = L y, L = [[0, 1], [-k, -c]].
# An impact at phase psi with velocity u leaves (d, -e u) and one period later (M = exp(L T),
# T = 2 pi / w) must arrive at (d, u): (M - I)((d, 0) - A p(psi)) = u (e1 + e M e1), e1 = (0, 1),
# i.e. [r(psi), q] (A, u) = g with r = (M - I) p(psi), q = e1 + e M e1, g = (M - I)(d, 0): linear
# in (A, u) for each psi.  Along psi, A(psi) decreases from A = 1 towards the grazing
# (u = 0, A = c d = 0.1) but turns first, at A = 0.09997075363 (u = 0.00411), where dA/dpsi = 0
# ([r, q] (A', u') = -A r'(psi)): stable orbits on (0.09997, 0.1].  A step of the branch from
# A = 1 landed beyond both the fold and the grazing (u < 0, virtual) with no monitor changing
# sign in between (the fold's multiplier +1 and the pole of the saltation matrix at u = 0),
# and ended at the grazing; asked to stop at 0.1001 it located the bound on the virtual side.
def _closed_form(p=BASE):
    from scipy.linalg import expm
    k, c, w, d, e = (p[n] for n in ("k", "c", "w", "d", "e"))
    a, th = 1.0 / math.hypot(k - w * w, c * w), math.atan2(c * w, k - w * w)
    M = expm(np.array([[0.0, 1.0], [-k, -c]]) * 2 * math.pi / w)
    I2 = np.eye(2)
    q = np.array([0.0, 1.0]) + e * M @ np.array([0.0, 1.0])
    g = (M - I2) @ np.array([d, 0.0])

    def Au(psi):
        r = (M - I2) @ (a * np.array([math.cos(psi - th), -w * math.sin(psi - th)]))
        dr = (M - I2) @ (a * np.array([-math.sin(psi - th), -w * math.cos(psi - th)]))
        B = np.column_stack([r, q])
        A, u = np.linalg.solve(B, g)
        dA, du = np.linalg.solve(B, -A * dr)
        return A, u, dA

    return Au


def _fold_reference():
    from scipy.optimize import brentq
    Au = _closed_form()
    # the orbits with A > 0 and u up to 0.02 (near the grazing, u = 0; A < 0 is the same
    # orbit half a period on): bracket dA/dpsi = 0
    psis = np.linspace(-math.pi, math.pi, 3601)
    vals = [Au(s) for s in psis]
    pieces = [(s0, s1) for s0, s1, v0, v1 in zip(psis[:-1], psis[1:], vals[:-1], vals[1:])
              if v0[0] > 0 and 0 < v0[1] < 0.02 and 0 < v1[1] < 0.02 and v0[2] * v1[2] < 0]
    assert len(pieces) == 1, pieces
    psi_f = brentq(lambda s: Au(s)[2], *pieces[0], xtol=1e-15)
    A_f, u_f, _ = Au(psi_f)
    return Au, psi_f, A_f, u_f


def test_closed_form_fold_reference():
    Au, psi_f, A_f, u_f = _fold_reference()
    assert abs(A_f - 0.0999707536283) < 1e-12 and 0.004 < u_f < 0.0042, (A_f, u_f)
    # the closed form against a numerical flight from the impact at phase psi_f, leaving
    # (d, -e u_f), over one forcing period: back at the stop with velocity u_f, never beyond
    # it (the brute-force period map's events, max_step 0.05, miss so shallow an impact)
    from scipy.integrate import solve_ivp
    p = dict(BASE, A=A_f)
    rhs = field(p)
    T = 2 * math.pi / p["w"]
    sol = solve_ivp(lambda t, y: rhs(y), (0.0, T), [p["d"], -p["e"] * u_f, psi_f],
                    method="DOP853", rtol=1e-13, atol=1e-14, dense_output=True)
    assert np.max(np.abs(sol.y[:2, -1] - [p["d"], u_f])) < 1e-10, (sol.y[:2, -1], u_f)
    assert np.max(sol.sol(np.linspace(0.0, T, 4001)[1:-1])[0]) < p["d"]


def test_one_impact_branch_passes_the_cycle_fold(one_impact_branch):
    b = one_impact_branch
    _, _, A_f, u_f = _fold_reference()
    folds = b.special_points("cycle-fold")
    located = [s for s in folds if "did not converge" not in s.message]
    assert len(located) == 1, (b, [s.message for s in folds])
    f = located[0]
    assert abs(f.value - A_f) < 1e-8, (f.value, A_f)
    assert abs(float(b.orbit(f.index)[0][2][1, -1]) - u_f) < 1e-6
    g = b.special_points("grazing")
    assert g and f.index < g[0].index and abs(g[0].value - 0.1) < 1e-10, b.stop_reason
    A = b.values("A")
    # between the fold and the grazing the branch comes back up (the unstable side), and
    # before the fold it has stable orbits below 0.1
    assert np.all(np.diff(A[f.index:g[0].index + 1]) >= -1e-12)
    assert any(A_f < A[i] < 0.1 and b.stable[i] for i in range(f.index))
    for i in range(len(b)):
        assert max_x1(b, i) <= BASE["d"] + 1e-9
        assert float(b.orbit(i)[0][2][1, -1]) >= -1e-12      # impact velocity: never virtual


def test_one_impact_branch_stops_at_its_bound_before_the_fold(model):
    from scipy.optimize import brentq
    Au, psi_f, _, _ = _fold_reference()
    b = continuation.branch(model, "one-impact", "A", start=1.0, stop=0.1001)
    assert b.stop_reason == "A reached its bound 0.1001", b.stop_reason
    assert abs(b.values("A")[-1] - 0.1001) < 1e-12
    # the real orbit at A = 0.1001: on the stable side of the fold (u about 0.01276)
    step = 1e-3 if Au(psi_f + 1e-3)[1] > Au(psi_f)[1] else -1e-3
    far = psi_f
    while Au(far)[0] < 0.1001:
        far += step
    psi = brentq(lambda s: Au(s)[0] - 0.1001, psi_f, far, xtol=1e-15)
    u = Au(psi)[1]
    assert abs(u - 0.01276) < 1e-4
    assert abs(float(b.orbit(len(b) - 1)[0][2][1, -1]) - u) < 1e-8
    assert b.stable[-1]


def test_locate_names_the_fold_of_cycles_it_passes(model):
    """The grazing sought from A = 1 is reached past the fold of cycles (closed form, above):
    locate returns the grazing with the fold in SpecialPoint.passed, and the CLI prints it
    (text and JSON); a search that meets nothing on the way passes nothing."""
    import json
    import subprocess
    import sys
    _, _, A_f, _ = _fold_reference()
    g = continuation.locate(model, "A", label="grazing", obj="one-impact")
    assert abs(g.value - 0.1) < 1e-10
    assert [o.label for o in g.passed] == ["cycle-fold"], g.passed
    f = g.passed[0]
    assert f.kind == "smooth" and abs(f.value - A_f) < 1e-8 and f.index < g.index
    assert f.value < g.value                  # met first on the way down from A = 1
    # the fold itself, asked for, passes nothing
    assert continuation.locate(model, "A", label="cycle-fold", obj="one-impact").passed == ()
    cmd = [sys.executable, "-m", "contin", "locate", "impact", "--param", "A", "--label", "grazing",
           "--object", "one-impact"]
    out = subprocess.run(cmd + ["--json"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    assert [o["label"] for o in d["passed"]] == ["cycle-fold"]
    assert abs(d["passed"][0]["value"] - A_f) < 1e-8 and d["passed"][0]["kind"] == "smooth"
    text = subprocess.run(cmd, capture_output=True, text=True, timeout=300).stdout
    assert "passed on the way: cycle-fold (smooth) at A = 0.09997075363" in text, text
