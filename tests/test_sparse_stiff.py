"""The semi-implicit (stiff) scheme's sparse linear solves, against independent references.

* ``flow.sparse_solver`` (CasADi's sparse Householder QR on the matrix's pattern) against
  numpy's dense LU solve on random banded, block-tridiagonal (the chain's pattern, in its
  natural non-banded state order) and dense nonsymmetric systems, values and derivatives
  (the derivative of ``A^{-1} b`` in a parameter of ``A`` and ``b``: ``A^{-1}(b' - A' x)``,
  written out with numpy), including the degenerate ``A = I`` (a zero step) and matrices
  whose unpivoted elimination breaks down (a zero leading entry).
* Its size grows linearly with the dimension on a banded pattern (the dense QR's cubically).
* The stiff flow of the lumped drill-string (N = 4, 8, 16) over a slip arc against scipy's
  Radau at tight tolerance, from the release state, with 48 steps for every N.
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from contin import IntegrationOptions, flow
from contin.flow import STIFF, SegmentPlan
from contin.models import lumped_drillstring

from test_lumped import chain_rhs


def _pattern(kind: str, n: int, rng) -> np.ndarray:
    """A random matrix with a structure: banded, the chain's block pattern, or dense."""
    if kind == "banded":
        A = np.zeros((n, n))
        for k in range(-2, 3):
            A += np.diag(rng.standard_normal(n - abs(k)), k)
        return A
    if kind == "chain":
        # [[0, D], [K, C]] with D lower bidiagonal, K upper bidiagonal, C tridiagonal (the
        # lumped chain's f_x in its order phi_1..phi_N, w_1..w_N)
        m = n // 2
        D = np.diag(rng.standard_normal(m)) + np.diag(rng.standard_normal(m - 1), -1)
        K = np.diag(rng.standard_normal(m)) + np.diag(rng.standard_normal(m - 1), 1)
        C = sum(np.diag(rng.standard_normal(m - abs(k)), k) for k in (-1, 0, 1))
        return np.block([[np.zeros((m, m)), D], [K, C]])
    return rng.standard_normal((n, n))


def _symbolic(P: np.ndarray, dP: np.ndarray, s: ca.SX) -> ca.SX:
    """``P + s dP`` as an SX matrix with P's (and dP's) sparsity pattern."""
    rows, cols = np.nonzero((P != 0) | (dP != 0))
    sp = ca.Sparsity.triplet(P.shape[0], P.shape[1], rows.tolist(), cols.tolist())
    A = ca.SX(sp, 0)
    for i, j in zip(rows, cols):
        A[int(i), int(j)] = P[i, j] + s * dP[i, j]
    return A


@pytest.mark.parametrize("kind,n", [("banded", 12), ("chain", 16), ("chain", 32), ("dense", 7)])
def test_sparse_solver_against_numpy(kind, n):
    rng = np.random.default_rng(n)
    s = ca.SX.sym("s")
    for trial in range(3):
        M = _pattern(kind, n, rng)
        h = 0.3 * 10.0 ** trial                  # I - h M, from moderate to stiff steps
        P = np.eye(n) - h * M
        dP = -h * np.where(M != 0, rng.standard_normal((n, n)), 0.0)
        b0, db = rng.standard_normal(n), rng.standard_normal(n)
        A = _symbolic(P, dP, s)
        x = flow.sparse_solver(A)(ca.DM(b0) + s * ca.DM(db))
        fn = ca.Function("x", [s], [x, ca.jacobian(x, s)])
        got, dgot = (np.array(v).ravel() for v in fn(0.0))
        ref = np.linalg.solve(P, b0)
        dref = np.linalg.solve(P, db - dP @ ref)
        scale = np.linalg.cond(P)
        assert np.max(np.abs(got - ref)) <= 1e-14 * scale * (1 + np.max(np.abs(ref)))
        assert np.max(np.abs(dgot - dref)) <= 1e-13 * scale ** 2 * (1 + np.max(np.abs(dref)))


def test_sparse_solver_degenerate_patterns():
    """The identity (a zero step: every reflection trivial) with derivatives, and a matrix
    whose first pivot is zero (elimination without pivoting breaks down, QR does not)."""
    n, s = 6, ca.SX.sym("s")
    rng = np.random.default_rng(0)
    M = _pattern("chain", n, rng)
    A = ca.SX.eye(n) - s * _symbolic(M, np.zeros_like(M), ca.SX(0))
    b = ca.DM(rng.standard_normal(n))
    x = flow.sparse_solver(A)(b)
    val, der = (np.array(v).ravel() for v in ca.Function("x", [s], [x, ca.jacobian(x, s)])(0.0))
    assert np.allclose(val, np.array(b).ravel(), rtol=0, atol=1e-15)
    assert np.allclose(der, M @ np.array(b).ravel(), rtol=0, atol=1e-14)   # d/ds (I - sM)^{-1} b
    P = np.array([[0.0, 2.0, 0.0], [1.0, 0.0, 3.0], [0.0, 4.0, 5.0]])
    x = flow.sparse_solver(_symbolic(P, np.zeros_like(P), ca.SX(0)))(ca.DM([1.0, 2.0, 3.0]))
    assert np.allclose(np.array(ca.evalf(x)).ravel(), np.linalg.solve(P, [1.0, 2.0, 3.0]), atol=1e-15)


def test_sparse_solve_grows_linearly_on_a_band():
    """Instructions of a factorisation and a solve on a tridiagonal pattern: linear in n
    (the dense Gram-Schmidt QR is cubic)."""
    def size(n: int) -> int:
        A = ca.SX(ca.Sparsity.band(n, -1) + ca.Sparsity.band(n, 0) + ca.Sparsity.band(n, 1), 0)
        sym = ca.SX.sym("a", A.nnz())
        A = ca.SX(A.sparsity(), sym)
        b = ca.SX.sym("b", n)
        return ca.Function("s", [sym, b], [flow.sparse_solver(A)(b)]).n_instructions()
    assert size(64) / size(16) < 6.0


def _release(m, N):
    v = m.values
    theta = v["Tbs"] / v["k1"] / N
    return np.concatenate([np.full(N, theta), v["Omega2"] * (N - 1 - np.arange(N)) / N]), dict(v)


@pytest.mark.parametrize("N", [4, 8, 16])
def test_stiff_flow_of_the_chain_against_radau(N):
    """x(T) of the slip mode (a 4.2 s arc from the release state) by the semi-implicit
    scheme with its sparse solves, 48 steps, against scipy's Radau at rtol = atol = 1e-13
    (checked against DOP853): within the default tolerance 1e-11 for every N, and below the
    step-summed tableau estimate the engine reports (which is conservative: measured 7e-10,
    2e-8, 2e-7 for N = 4, 8, 16 while the error stays about 5e-12)."""
    m = lumped_drillstring.model(N=N, Omega2=3.0)
    x0, v = _release(m, N)
    T = 4.2
    f = m.vector_field("slip")
    xs, ps, Ts = ca.SX.sym("x", 2 * N), m.psym, ca.SX.sym("T")
    opts = IntegrationOptions()
    pts, err = flow.segment_flow(lambda x, q: f(x, q), xs, Ts, ps, opts, SegmentPlan(48, STIFF))
    end, est = ca.Function("end", [xs, Ts, ps], [pts[-1], err])(x0, T, m.pvec(m.values))
    end, est = np.array(end).ravel(), float(est)
    kw = dict(rtol=1e-13, atol=1e-13)
    ref = solve_ivp(chain_rhs(v, N, False), (0.0, T), x0, method="Radau", **kw).y[:, -1]
    dop = solve_ivp(chain_rhs(v, N, False), (0.0, T), x0, method="DOP853", **kw).y[:, -1]
    scale = 1.0 + np.max(np.abs(ref))
    assert np.max(np.abs(ref - dop)) / scale < 3e-12           # the two references agree
    error = np.max(np.abs(end - ref)) / scale
    assert error < opts.tolerance and error < est


def test_planner_keeps_a_resolvable_chain_explicit():
    """At the initial guess (12 steps per segment) the chain of N = 8 is beyond the
    explicit rule's stability (step x decay rate about 4 > resolution 2), but explicit steps
    twice as many are stable and cost less than the semi-implicit ones (its step has about
    four times the instructions and needs as many steps): the planner stays explicit.  A
    segment stable only beyond max_steps still goes semi-implicit."""
    from contin import continuation, planning
    from contin.system import System
    m = lumped_drillstring.model(N=8, Omega2=3.0)
    prob = continuation.problem(m, "stick-slip")
    u = prob.guess(dict(m.values))
    system = System(prob, dict(m.values), ["Omega2"], ())
    y0 = system.pack(u)
    p = system.params(y0)
    z = prob.stiffness(u, p)
    assert np.all(z > prob.opts.resolution)
    new = planning.planned(prob, u, p, system.evaluate(y0)[4])
    assert [pl.scheme for pl in new.plan] == ["explicit", "explicit"]
    assert all(pl.steps >= 12 * zi / prob.opts.resolution for pl, zi in zip(new.plan, z))
    tight = continuation.problem(m, "stick-slip", IntegrationOptions(max_steps=20))
    system = System(tight, dict(m.values), ["Omega2"], ())
    new = planning.planned(tight, u, p, system.evaluate(y0)[4])
    assert new.plan[0].scheme == STIFF
