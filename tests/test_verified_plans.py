"""The planner's verified plans (contin.planning._coarsest, _calibrated).

The tableau's error estimate overestimates a segment's error; the planner replaces the
plan it asks for by the coarsest trial whose global error, measured by step doubling at
every node (states, and the flow's derivative at the end), meets its target, and scales
the segment's estimate by the measured ratio.  Checked here against references written
in the test: scipy's DOP853 at rtol 1e-13 on the lumped chain's right-hand side (from
tests/test_lumped.py, numpy only), at every node of the verified plan and over one
period of the cycle found.
"""
from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from contin import IntegrationOptions, continuation
from contin.flow import SegmentPlan
from contin.models import lumped_drillstring
from contin.problems.segments import numeric_nodes

from test_lumped import chain_rhs

N = 8


def _start(N=N):
    m = lumped_drillstring.model(N=N, Omega2=3.0)
    b = continuation.branch(m, "stick-slip", "Omega2", 3.0, 3.01)
    return m, b


def test_verified_plan_is_coarser_and_accurate_at_every_node():
    m, b = _start()
    prob = b._problem
    plans = [SegmentPlan.parse(s) for s in b.meta["plan"]]
    assert tuple(plans) == tuple(prob.plan)
    # the slip arc: its plan verified (a calibration below 1), with far fewer steps than
    # the 192 equal steps the tableau's estimate asked for (the plan before verification)
    assert prob.calibration is not None and prob.calibration[0] < 0.5
    assert plans[0].steps <= 120
    v = dict(m.values)
    u, p = np.asarray(b.U[0]), m.pvec(m.values)
    n = 2 * N
    for i, (mode, stick) in enumerate((("slip", False), ("stick", True))):
        j = prob.segment_time_index[i]
        x0, T = u[j - n: j], float(u[j])
        X = numeric_nodes(prob._built, mode, prob.opts, plans[i], x0, T, p)[0]
        t = T * np.asarray(plans[i].fractions)
        ref = solve_ivp(chain_rhs(v, N, stick), (0.0, T), x0, method="DOP853", rtol=1e-13,
                        atol=1e-13, t_eval=t).y
        err = np.max(np.abs(X - ref), axis=0) / (1 + np.max(np.abs(ref), axis=0))
        assert err.max() <= 1e-11, (mode, err.max())


def test_cycle_on_a_verified_plan_returns_onto_itself_under_scipy():
    m, b = _start()
    prob = b._problem
    v = dict(m.values)
    u = np.asarray(b.U[0])
    n = 2 * N
    kw = dict(method="DOP853", rtol=1e-13, atol=1e-13)
    j0, j1 = prob.segment_time_index
    x0 = u[j0 - n: j0]
    slip = solve_ivp(chain_rhs(v, N, False), (0.0, u[j0]), x0, **kw).y[:, -1]
    assert abs(slip[2 * N - 1]) <= 1e-10                 # the bit stops at the slip's end
    slip[2 * N - 1] = 0.0
    back = solve_ivp(chain_rhs(v, N, True), (0.0, u[j1]), slip, **kw).y[:, -1]
    assert np.max(np.abs(back - x0)) <= 1e-10 * (1 + np.max(np.abs(x0)))


def test_an_unstable_coarse_mesh_is_refused():
    """With the explicit scheme forced (resolution near its limit) and a loose tolerance,
    a mesh whose long steps are beyond the scheme's stability for the chain's fast modes
    keeps the states at the planning point accurate (the orbit hardly excites those
    modes) but not the flow's derivative: the doubling of the derivative refuses it (it
    was taken before, and the fold's location did not converge)."""
    m = lumped_drillstring.model(N=N)
    integ = IntegrationOptions(tolerance=1e-7, resolution=99.0)
    f = continuation.locate_fold(m, "Omega2", integration=integ)
    # the fold is the slip arc's tangential arrival: from the located start state, scipy's
    # slip arc ends with the bit's speed and acceleration both zero
    v = dict(m.values, Omega2=f.value)
    j = continuation.problem(m, "stick-slip", integ).segment_time_index[0]
    u = np.asarray(f.u)
    rhs = chain_rhs(v, N, False)
    end = solve_ivp(rhs, (0.0, u[j]), u[j - 2 * N: j], method="DOP853", rtol=1e-12,
                    atol=1e-12).y[:, -1]
    assert abs(end[2 * N - 1]) < 1e-6
    assert abs(rhs(0.0, end)[2 * N - 1]) < 1e-6


def test_calibrated_problems_share_what_is_built():
    m, b = _start(N=2)
    prob = b._problem
    twin = prob.calibrated([0.5] * len(prob.plan))
    assert twin.calibration == (0.5,) * len(prob.plan) and prob.calibration != twin.calibration
    assert twin.pointdata is prob.pointdata               # built once, for both
    X = np.arange(1.0, 1.0 + prob.n_extra)
    assert np.allclose(twin.errors(X), 0.5 * X[: len(prob.plan)])
    assert np.allclose(continuation.problem(m, "stick-slip").errors(X), X[: len(prob.plan)])


def test_a_replanned_trace_goes_on_with_its_step(monkeypatch):
    """After a re-plan along a branch the trace goes on with the step length that reached
    the re-planned point, not a new ramp from ContinuationOptions.step."""
    from contin import pseudo_arclength as pal
    calls = []
    plain = pal.trace

    def traced(system, y0, direction, bounds, opts, *a, **k):
        tr = plain(system, y0, direction, bounds, opts, *a, **k)
        calls.append((opts.step, tr.stop_kind, tr.step))
        return tr
    monkeypatch.setattr(pal, "trace", traced)
    m = lumped_drillstring.model(N=2, Omega2=3.0)
    continuation.branch(m, "stick-slip", "Omega2", 3.0, 1.6)
    replans = [(a, b) for a, b in zip(calls, calls[1:]) if a[1] == "accuracy"]
    assert replans, calls
    for (_, _, step), (start, _, _) in replans:
        assert start == step


def test_the_step_after_a_sharp_turn_is_sized_by_the_turn(monkeypatch):
    """The step after an accepted one that turned the tangent by more than TURN_AIM of the
    largest angle is shortened in proportion (it grew by 1.5 into a rejection before)."""
    from contin import pseudo_arclength as pal
    from contin import system as system_mod
    from contin.options import ContinuationOptions
    seen = []
    plain = system_mod.System.step

    def step(self, y, t, ds, *a, **k):
        out = plain(self, y, t, ds, *a, **k)
        seen.append((ds, out[3], out[7]))
        return out
    monkeypatch.setattr(system_mod.System, "step", step)
    m = lumped_drillstring.model(N=2, Omega2=3.0)
    opts = ContinuationOptions()
    continuation.branch(m, "stick-slip", "Omega2", 3.0, 1.6, options=opts)
    aim = pal.TURN_AIM * opts.max_angle
    sharp = [(a, b) for a, b in zip(seen, seen[1:])
             if a[2] == 1 and aim < a[1] <= opts.max_angle and a[0] > 0 and b[0] > 0]
    assert sharp
    for (ds, turn, _), (nxt, _, _) in sharp:
        assert nxt <= ds * aim / turn * (1 + 1e-12)


def test_reported_errors_are_the_ones_compared_with_the_tolerance():
    """A branch's error:<segment> columns are the calibrated estimates the trace checks (an
    independent tester found the raw tableau's 1.7e-11 reported on N = 8, cs = 10, against
    the tolerance 1e-11, where the measured error was 2e-13)."""
    m = lumped_drillstring.model(N=8, cs=10.0, Omega2=4.6)
    b = continuation.branch(m, "stick-slip", "Omega2", 4.6, 4.65)
    tol = IntegrationOptions().tolerance
    for label in b._problem.segment_labels:
        assert np.all(b.summary(f"error:{label}") <= tol), label
