"""The chord corrector of composed kernels (contin.system.System.step, Problem.residual)
and its Broyden steps (Problem.values).

Where a problem's kernel is composed (its flows stepwise: the lumped drill-string from
N = 2), a step's corrector iterates with the bordered Jacobian of the point it starts from
and residuals only.  At the solution, one step in ``BROYDEN_STEPS + 1`` evaluates the
kernel; the others keep the Jacobian Broyden's updates left, corrected along the tangent,
and evaluate values only.  Checked here: the residual is the kernel's, bit for bit; the
kernel is evaluated once in every ``BROYDEN_STEPS + 1`` steps, and at every step where a
monitor changes sign; a Broyden step's tangent is the kernel's; the points solve the
problem and the fold is the one Newton's method gives, and both are checked against scipy
(DOP853 at rtol 1e-13 on the chain's right-hand side written in tests/test_lumped.py); the
step control reads about Newton's iteration counts (about the same number of steps over the
same stretch of branch).
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from contin import continuation
from contin import system as system_mod
from contin.models import lumped_drillstring
from contin.options import ContinuationOptions
from contin.problems import Problem

from test_lumped import chain_rhs

N = 4


@pytest.fixture(scope="module")
def chain():
    return lumped_drillstring.model(N=N, Omega2=3.0)


def _newton_only(monkeypatch):
    """The engine with the chord corrector off (every problem without a residual)."""
    monkeypatch.setattr(Problem, "residual", lambda self, free, pinned=(): None)


def test_residual_is_the_kernels(chain):
    b = continuation.branch(chain, "stick-slip", "Omega2", 3.0, 3.01)
    prob = b._problem
    free = (chain.index("Omega2"),)
    R = prob.residual(free)
    assert R is not None, "the lumped chain's kernel is composed"
    u, p = np.asarray(b.U[-1]), chain.pvec(dict(chain.values, Omega2=b.values()[-1]))
    K = np.asarray(prob.kernel(free)(u, p)).ravel()
    r = np.asarray(R(u, p)).ravel()
    assert np.array_equal(r, K[: r.size])
    # the pendulum's kernel is one unrolled function: no residual, Newton's method
    pend = lumped_drillstring.model(N=1, Omega2=3.0)
    assert continuation.problem(pend, "stick-slip").residual(free) is None


def _recorded(monkeypatch, record):
    """System.step wrapped: ``record(system, args, out, kernel evaluations)`` per call."""
    plain = system_mod.System.step

    def step(self, *a, **k):
        e0 = self.evaluations
        out = plain(self, *a, **k)
        record(self, a, out, self.evaluations - e0)
        return out
    monkeypatch.setattr(system_mod.System, "step", step)


def test_the_kernel_once_in_broyden_steps(chain, monkeypatch):
    counts = {"steps": 0, "kernel": 0, "residual": 0}

    def record(system, a, out, kernel):
        counts["steps"] += 1
        counts["kernel"] += kernel
    r0 = {}
    _recorded(monkeypatch, record)
    opts = ContinuationOptions(max_step=0.04, max_points=12)
    b = continuation.branch(chain, "stick-slip", "Omega2", 3.0, 7.0, options=opts)
    assert len(b) == 12 and counts["steps"] >= 11
    # no monitor changes sign on this stretch: the kernel at every (BROYDEN_STEPS + 1)-th
    # step only (the first step's start point is a kernel evaluation too)
    every = system_mod.BROYDEN_STEPS + 1
    assert 1 <= counts["kernel"] <= -(-counts["steps"] // every) + 1, counts


def test_broyden_tangents_are_the_kernels(chain, monkeypatch):
    """Where a step kept Broyden's Jacobian, its tangent (corrected along itself by the
    residual's differences) is the null vector of the kernel's Jacobian at its solution."""
    angles = []

    def record(system, a, out, kernel):
        y, t, ds = a[:3]
        z, t_new, state = out[0], out[2], out[7]
        if kernel == 0 and state == 1 and ds > 0:
            _, J, *_ = system._split(system._kernel(z[: system.n_u], system.params(z)))
            exact, _, _ = system._tangent(J, t, ds)
            angles.append(float(np.arccos(min(1.0, abs(exact @ t_new)))))
    _recorded(monkeypatch, record)
    opts = ContinuationOptions(max_step=0.04, max_points=12)
    continuation.branch(chain, "stick-slip", "Omega2", 3.0, 7.0, options=opts)
    assert len(angles) >= 6
    assert max(angles) < 2e-5, angles


def test_a_sign_change_evaluates_the_kernel(chain, monkeypatch):
    """A step over which a monitor changes sign ends on the kernel's exact Jacobian (the
    trace checks and locates the special point from there)."""
    changed = []
    plain = system_mod.System.step

    def step(self, *a, **k):
        # the monitors at the step's start, as the system knows them (a step's, a
        # kernel evaluation's, Newton's)
        y = a[0]
        My = next((e[3] for e in self._jac if e[0] == y.tobytes()), None)
        e0 = self.evaluations
        out = plain(self, *a, **k)
        M, state = out[5], out[7]
        if state == 1 and M is not None and My is not None and \
                np.any((np.asarray(M) > 0) != (np.asarray(My) > 0)):
            changed.append(self.evaluations - e0)
        return out
    monkeypatch.setattr(system_mod.System, "step", step)
    continuation._PROBLEMS.clear()
    # a branch through the fold (a fold search from 3 reaches it, with this engine, by a
    # chord that stops contracting and Newton's iterations: no step of the chord there)
    b = continuation.branch(chain, "stick-slip", "Omega2", 3.0, 7.0)
    continuation._PROBLEMS.clear()
    assert [sp.label for sp in b.special] == ["fold"]
    assert abs(b.special[0].value - 4.7277157467) < 1e-9
    assert changed and all(k >= 1 for k in changed), changed


def test_chord_points_and_fold_against_newton_and_scipy(chain, monkeypatch):
    opts = ContinuationOptions(max_step=0.04, max_points=12)
    b = continuation.branch(chain, "stick-slip", "Omega2", 3.0, 7.0, options=opts)
    f = continuation.locate_fold(chain, "Omega2")
    with monkeypatch.context() as mp:
        _newton_only(mp)
        continuation._PROBLEMS.clear()      # fresh problems: their steppers are built anew
        bn = continuation.branch(chain, "stick-slip", "Omega2", 3.0, 7.0, options=opts)
        fn = continuation.locate_fold(chain, "Omega2")
    continuation._PROBLEMS.clear()
    # the same equations solved to the same tolerance: about the same points (the step
    # control read the same counts here; their places along the branch depend on the
    # tangents, a Broyden step's within 2e-5 rad), each a solution, and the same fold
    assert len(b) == len(bn)
    assert np.allclose(b.values(), bn.values(), rtol=0, atol=1e-6)
    for i in range(len(b)):
        sys_i = system_mod.System(b._problem, b.parameters_at(i), ["Omega2"])
        assert sys_i.defect(sys_i.pack(np.asarray(b.U[i]))) < 1e-10, i
    assert abs(f.value - fn.value) < 1e-10, (f.value, fn.value)
    assert abs(f.value - 4.7277157467) < 1e-9
    # the last point is a cycle under scipy: slip to the bit's stop, stick back to the start
    prob = b._problem
    v = dict(chain.values, Omega2=float(b.values()[-1]))
    u = np.asarray(b.U[-1])
    n = 2 * N
    kw = dict(method="DOP853", rtol=1e-13, atol=1e-13)
    j0, j1 = prob.segment_time_index
    x0 = u[j0 - n: j0]
    slip = solve_ivp(chain_rhs(v, N, False), (0.0, u[j0]), x0, **kw).y[:, -1]
    assert abs(slip[n - 1]) <= 1e-10
    slip[n - 1] = 0.0
    back = solve_ivp(chain_rhs(v, N, True), (0.0, u[j1]), slip, **kw).y[:, -1]
    assert np.max(np.abs(back - x0)) <= 1e-10 * (1 + np.max(np.abs(x0)))
    # the fold: the slip arc from the located start ends with the bit's speed and
    # acceleration zero (a tangential arrival)
    vf = dict(chain.values, Omega2=f.value)
    uf = np.asarray(f.u)
    rhs = chain_rhs(vf, N, False)
    end = solve_ivp(rhs, (0.0, uf[j0]), uf[j0 - n: j0], **kw).y[:, -1]
    assert abs(end[n - 1]) < 1e-9 and abs(rhs(0.0, end)[n - 1]) < 1e-6


def test_step_control_reads_about_newtons_counts(chain, monkeypatch):
    """The chord's iterations are reported as the count Newton's method would take
    (estimated from the chord's contraction): over the fold search, the step control takes
    about as many steps as with Newton's method."""
    steps = {}
    for name in ("chord", "newton"):
        seen = [0]
        plain = system_mod.System.step

        def step(self, *a, seen=seen, plain=plain, **k):
            seen[0] += 1
            return plain(self, *a, **k)
        with monkeypatch.context() as mp:
            if name == "newton":
                _newton_only(mp)
            mp.setattr(system_mod.System, "step", step)
            continuation._PROBLEMS.clear()
            continuation.locate_fold(chain, "Omega2")
        steps[name] = seen[0]
    continuation._PROBLEMS.clear()
    assert abs(steps["chord"] - steps["newton"]) <= 0.1 * steps["newton"], steps


def test_fold_curve_with_the_chord(monkeypatch):
    """A curve pins a monitor (the tangency) as an equation: the residual carries it.  The
    fold curve of the N = 2 chain in k2 is Newton's, and its last point is a tangential
    arrival under scipy (with the chain's cubic stiffness)."""
    n2 = lumped_drillstring.model(N=2)
    opts = ContinuationOptions(max_step=0.1)
    f = continuation.locate_fold(n2, "Omega2")
    c = continuation.fold_curve(n2, f, "k2", bounds=(0.0, 0.3), options=opts)
    # the curve was traced with the chord (its problem's fused step is a chord step)
    assert any(getattr(s, "chord", False) for s in c._problem._steppers.values())
    with monkeypatch.context() as mp:
        _newton_only(mp)
        continuation._PROBLEMS.clear()
        fn = continuation.locate_fold(n2, "Omega2")
        cn = continuation.fold_curve(n2, fn, "k2", bounds=(0.0, 0.3), options=opts)
    continuation._PROBLEMS.clear()
    assert len(c) == len(cn) and abs(c.values("k2")[-1] - 0.3) < 1e-12
    assert abs(c.values("Omega2")[-1] - cn.values("Omega2")[-1]) < 1e-10
    v = dict(n2.values, k2=0.3, Omega2=float(c.values("Omega2")[-1]))
    u = np.asarray(c.U[-1])
    j0 = c._problem.segment_time_index[0]
    rhs = chain_rhs(v, 2, False)
    end = solve_ivp(rhs, (0.0, u[j0]), u[j0 - 4: j0], method="DOP853", rtol=1e-13,
                    atol=1e-13).y[:, -1]
    assert abs(end[3]) < 1e-9 and abs(rhs(0.0, end)[3]) < 1e-6, (end[3], rhs(0.0, end)[3])


def test_a_summary_alone_is_the_point_datas(chain):
    """A special point's summary is computed without the stability matrix (the flows'
    derivatives pruned): the same numbers as the whole point data's."""
    opts = ContinuationOptions(max_step=0.04, max_points=4)
    b = continuation.branch(chain, "stick-slip", "Omega2", 3.0, 7.0, options=opts)
    prob = b._problem
    full, stable, M = continuation._point_data(prob, b.U, b.P)
    alone, none, none2 = continuation._point_data(prob, b.U, b.P, stability=False)
    assert none is None and none2 is None and stable.shape == (len(b),)
    assert full.keys() == alone.keys()
    for k in full:
        assert np.array_equal(full[k], alone[k], equal_nan=True), k
    assert b.point_summary(2) == {k: float(v[2]) for k, v in full.items()}


def test_extras_from_the_values_are_the_kernels(chain):
    """System.extras (a re-plan's error estimates and watches, from the values without
    derivatives) is the kernel's extra outputs, bit for bit."""
    b = continuation.branch(chain, "stick-slip", "Omega2", 3.0, 3.01)
    s = system_mod.System(b._problem, chain.values, ["Omega2"])
    y = np.concatenate([np.asarray(b.U[-1]), [b.values()[-1]]])
    X = s.extras(y)
    assert X.size == b._problem.n_extra and np.any(X != 0)
    assert np.array_equal(X, s.evaluate(y)[4])
