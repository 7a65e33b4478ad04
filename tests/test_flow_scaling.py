"""The stepwise flow form (``IntegrationOptions.form``) against the unrolled one, and the
lumped drill-string at a size the unrolled form cannot build.

* Equality: for the same plan the stepwise problem's kernel (residual, Jacobian, monitors,
  their Jacobian, extras = error estimates and watch data) and its point data equal the
  unrolled problem's to 1e-12 relative, on the pendulum drill-string (cycle, grazing orbit,
  a fold-curve kernel with a pinned monitor and two free parameters), the impact
  oscillator (watches of the stop inside the free flight), the belt (``holds`` conditions,
  ``where`` surfaces) and the smooth drill-string's oscillation (a section cycle whose
  monitors differentiate the flow, served by the call-node kernel).
* Size: the stepwise kernel's expression does not grow with the number of steps.
* Compiled code: the call-node kernel through ``compiled.cached``; the composed kernel
  with its step blocks compiled (once per mode, whatever the plan) against the virtual
  machine.
* The lumped drill-string: N = 2, the fold located with both forms agrees to 1e-10; N = 8
  (16 states), located in a child process whose peak memory is checked, against a
  brute-force check written here with scipy (``solve_ivp`` of the chain's own right-hand
  side from tests/test_lumped.py): the located orbit's slip arc, integrated independently,
  ends where the stick segment starts with the bit speed and its rate both zero (the
  tangential arrival that defines the fold), and the stick segment closes the orbit.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from contin import IntegrationOptions, OptionError, compiled, continuation
from contin.compiled import Evaluator
from contin.flow import SegmentPlan
from contin.models import belt, drillstring, drillstring_smooth, impact, lumped_drillstring
from contin.problems.cycle import Cycle

from test_lumped import chain_rhs

UNROLLED, STEPWISE = IntegrationOptions(form="unrolled"), IntegrationOptions(form="stepwise")
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b) / (1.0 + np.abs(b)), initial=0.0))


def _impact_plain():
    """The impact oscillator with its one-impact orbit declared without multiplier monitors
    (the shipped object tests them: its kernel is the call-node fallback, see below)."""
    from contin import CycleObject
    m = impact.model()
    m.add_object(CycleObject("one-impact-plain", segments=[("free", "impact"), ("free", "phase")],
                             guess=impact.one_impact_start, detect=False))
    return m


def both(model, obj, free, pinned=(), plan=None, composed=True):
    """Kernel outputs and point data of the unrolled and the stepwise problem at the
    object's initial guess (perturbed off the orbit, so that no residual is zero)."""
    a = continuation.problem(model, obj, UNROLLED, plan)
    b = continuation.problem(model, obj, STEPWISE, plan or a.plan)
    assert not a.stepwise and b.stepwise
    free = tuple(model.index(f) for f in free)
    ka, kb = a.kernel(free, pinned), b.kernel(free, pinned)
    assert ka.is_a("SXFunction")
    assert kb.is_a("MXFunction") == composed        # composed, or the call-node fallback
    u = a.guess(model.values) * (1 + 1e-3 * np.sin(np.arange(a.n)))
    p = model.pvec(model.values)
    ya, yb = Evaluator(ka)(u, p), Evaluator(kb)(u, p)
    assert ya.shape == yb.shape and np.all(np.isfinite(ya))
    pa = [np.array(x) for x in a.pointdata(u, p)]
    pb = [np.array(x) for x in b.pointdata(u, p)]
    return a, ya, yb, pa, pb


@pytest.mark.parametrize("model,obj,free,pinned", [
    (drillstring.pendulum(), "stick-slip", ["Omega2"], ()),
    (drillstring.pendulum(), "stick-slip", ["Omega2", "k2"], (0,)),
    (drillstring.pendulum(), "unstable", ["Omega2"], ()),
    (_impact_plain(), "one-impact-plain", ["A"], ()),
    (belt.model(), "stick-slip", ["v"], ()),
])
def test_stepwise_kernel_equals_unrolled(model, obj, free, pinned):
    prob, ya, yb, pa, pb = both(model, obj, free, pinned)
    assert rel(yb, ya) < 1e-12
    n_eq = prob.n + len(pinned)
    d = prob.n + len(free)
    assert np.any(ya[n_eq: n_eq + n_eq * d] != 0)                 # a Jacobian was compared
    assert prob.n_extra > len(prob.segment_modes) or not prob.watches
    for x, y in zip(pb, pa):
        assert x.shape == y.shape and rel(x, y) < 1e-12


def test_section_cycle_with_monodromy_monitors_uses_the_call_node_kernel():
    """The smooth drill-string's oscillation (one segment on a section) has monitors built
    from its monodromy matrix: a derivative of the flow inside the problem, which the
    lifted (composed) kernel refuses; the call-node kernel gives the unrolled numbers."""
    m = drillstring_smooth.pendulum("physical", eps=0.5)
    prob, ya, yb, pa, pb = both(m, "oscillation", ["Omega2"], composed=False)
    assert any(mon.kind == "smooth" for mon in prob.monitors)      # multiplier monitors
    assert rel(yb, ya) < 1e-12
    for x, y in zip(pb, pa):
        assert rel(x, y) < 1e-12


def test_hybrid_cycle_with_multiplier_monitors_uses_the_call_node_kernel():
    """The shipped one-impact orbit tests its multipliers (saltation matrices included):
    the call-node kernel, with the unrolled numbers."""
    prob, ya, yb, pa, pb = both(impact.model(), "one-impact", ["A"], composed=False)
    assert any(mon.kind == "smooth" for mon in prob.monitors)
    assert rel(yb, ya) < 1e-12
    for x, y in zip(pb, pa):
        assert rel(x, y) < 1e-12


def test_meshed_plans_compose_as_they_unroll():
    """Non-uniform step meshes (SegmentPlan.mesh) enter the composed kernel as per-step
    lengths of mapaccum: the same numbers as the unrolled expression, point data too (the
    node and sample times of a mesh included)."""
    plan = (SegmentPlan(14, mesh=(1, 2, 3, 5, 8, 8, 8, 8, 5, 3, 2, 1, 1, 4)), SegmentPlan(9))
    prob, ya, yb, pa, pb = both(drillstring.pendulum(), "stick-slip", ["Omega2"], plan=plan)
    assert prob.plan == plan
    assert rel(yb, ya) < 1e-12
    for x, y in zip(pb, pa):
        assert rel(x, y) < 1e-12


@pytest.mark.parametrize("path", ["tangent", "forward"])
@pytest.mark.parametrize("per_block", [1, 2])
def test_sensitivity_blocks_of_fewer_directions_give_the_same_kernel(monkeypatch, per_block, path):
    """The nodes' sensitivities in blocks of fewer directions than the segment has (the
    pendulum's fold-curve kernel: 2 states + time + 2 free parameters = 5 directions; blocks
    of 1, and of 2 with a padded third block) equal the unrolled kernel's: from the stage
    data of an explicit step (``tangent``, the default) and from the step's own forward
    derivative (``forward``, the semi-implicit scheme's)."""
    from contin import sensitivity
    monkeypatch.setenv("CONTIN_COMPILE", "off")      # blocks of these sizes are not for a cache
    m = drillstring.pendulum()
    plan = (SegmentPlan(12), SegmentPlan(12))
    free, pinned = (m.index("Omega2"), m.index("k2")), (0,)
    fl = continuation.problem(m, "stick-slip", STEPWISE, plan)._lifted_twin(False)[1][0]
    if path == "forward":
        monkeypatch.setattr(sensitivity, "TANGENT_STEPS", False)
        step_cost = fl.step.n_instructions()
        monkeypatch.setattr(sensitivity, "BLOCK_INSTRUCTIONS", int(step_cost * (1 + sensitivity.BLOCK_SLOPE * per_block)) + 1)
        assert sensitivity.block_size(step_cost, 5) == per_block
        prefix = f"sens{per_block}_"
    else:
        n, mp = len(m.state_names), m.psym.shape[0]
        _, spx, spq = sensitivity.tangent_parts(fl.field, n, mp, fl.sequence, free)
        per = sensitivity.tangent_size(spx, spq, n, len(free), fl.sequence, seeds=False)
        monkeypatch.setattr(sensitivity, "BLOCK_INSTRUCTIONS", per * per_block + 1)
        prefix = f"tangent{per_block}x"
    a = Cycle(m, "stick-slip", UNROLLED, plan).kernel(free, pinned)
    b = Cycle(m, "stick-slip", STEPWISE, plan).kernel(free, pinned)
    blocks = [g for g in b.find_functions() if g.name().startswith(prefix)]
    assert b.is_a("MXFunction") and blocks
    prob = continuation.problem(m, "stick-slip", UNROLLED, plan)
    u = prob.guess(m.values) * (1 + 1e-3 * np.sin(np.arange(prob.n)))
    pv = m.pvec(m.values)
    ya, yb = Evaluator(a)(u, pv), Evaluator(b)(u, pv)
    assert np.any(ya != 0) and rel(yb, ya) < 1e-12


@pytest.mark.parametrize("per_block", [1, 2, 3])
def test_composed_tangent_flow_equals_the_unrolled_jacobian(monkeypatch, per_block):
    """The composed flow's node sensitivities (blocks of 1, 2 with a padded second block,
    and 3 directions of a 3-state field, a mesh of unequal steps, two free parameters)
    against the Jacobian of the unrolled nodes."""
    from contin import sensitivity
    from contin.flow import _step_function, _weights
    monkeypatch.setenv("CONTIN_COMPILE", "off")
    x, p = ca.SX.sym("x", 3), ca.SX.sym("p", 3)
    field = lambda x, p: ca.vertcat(x[1] * p[0], -ca.sin(x[0]) - p[2] * x[1] ** 3,
                                    x[0] * x[1] - ca.exp(-x[2]) * p[0])
    seq, free, steps = (2, 4, 6), (0, 2), 5
    _, spx, spq = sensitivity.tangent_parts(field, 3, 3, seq, free)
    per = sensitivity.tangent_size(spx, spq, 3, 2, seq, seeds=False)
    monkeypatch.setattr(sensitivity, "BLOCK_INSTRUCTIONS", per * per_block + 1)
    w = _weights(steps, (1, 3, 2, 5, 2))
    step = _step_function(field, 3, 3, seq, "explicit")
    fl = sensitivity.composed_flow(step, steps, w, free, "t", field, seq)
    assert any(g.name().startswith(f"tangent{per_block}x") for g in fl.find_functions())
    x0, h = ca.SX.sym("x0", 3), ca.SX.sym("h")
    q = ca.SX.sym("q", 2)
    pe = ca.vertcat(q[0], p[1], q[1])
    xs, nodes = x0, []
    for j in range(steps):
        xs = step(xs, h * w[j], pe)[0]
        nodes.append(xs)
    Z = ca.vertcat(*nodes)
    ref = ca.Function("ref", [x0, h, q, p], [Z, ca.jacobian(Z, ca.vertcat(x0, h, q))])
    args = (np.array([0.3, -0.5, 0.1]), 0.06, np.array([1.2, 0.7]), np.array([0.0, 0.4, 0.0]))
    X, _, S = fl(*args)
    Zr, Sr = ref(*args)
    assert np.max(np.abs(np.array(X).ravel(order="F") - np.array(Zr).ravel())) < 1e-14
    assert np.max(np.abs(np.array(S) - np.array(Sr))) < 1e-13


def test_tangent_block_is_the_steps_forward_derivative():
    """The variational recurrence on a step's stage data equals CasADi's forward derivative
    of the step itself, for a field with state- and parameter-dependent Jacobian, in
    directions of the state, the step length and a parameter."""
    from contin import sensitivity
    from contin.flow import _step_function
    x, p = ca.SX.sym("x", 3), ca.SX.sym("p", 2)
    field = lambda x, p: ca.vertcat(x[1] * p[0], -ca.sin(x[0]) - p[1] * x[1] ** 3,
                                    x[0] * x[1] - ca.exp(-x[2]) * p[0])
    seq = (2, 4, 6, 8)
    stage, spx, spq = sensitivity.tangent_parts(field, 3, 2, seq, (1,))
    block = sensitivity.tangent_block(spx, spq, 3, 1, seq, 5)
    step = _step_function(field, 3, 2, seq, "explicit")
    x0, h, pv = np.array([0.3, -0.7, 0.2]), 0.37, np.array([1.3, 0.4])
    rng = np.random.default_rng(3)
    dx, dh, dq = rng.normal(size=(3, 5)), rng.normal(size=(1, 5)), rng.normal(size=(1, 5))
    dp = np.vstack([np.zeros((1, 5)), dq])
    x1, err, D = stage(x0, h, pv)
    got = np.array(block(D, h, dx, dh, dq))
    ref = np.array(step.forward(5)(x0, h, pv, *step(x0, h, pv), dx, dh, dp)[0])
    s1, e1 = step(x0, h, pv)
    assert np.array_equal(np.array(x1), np.array(s1)) and float(err) == float(e1)
    assert np.max(np.abs(got - ref)) < 1e-13 * (1 + np.max(np.abs(ref)))


def test_block_size_evens_out_the_blocks():
    from contin.sensitivity import BLOCK_INSTRUCTIONS, block_size
    assert block_size(100, 6) == 6                    # small steps: all directions at once
    assert block_size(BLOCK_INSTRUCTIONS * 2, 34) == 1   # a step above the budget: one at a time
    k = block_size(8_800, 18)                         # the lumped chain at N = 8
    assert 1 <= k <= 18 and 8_800 * (1 + 1.9 * k) <= BLOCK_INSTRUCTIONS * 1.01
    assert -(-18 // k) * k - 18 < -(-18 // k)         # padding below one direction a block
    # room for 8 directions, 9 wanted: two blocks of 5 (one padded), not 8 + 1 (7 padded)
    assert block_size(int(BLOCK_INSTRUCTIONS / (1 + 1.9 * 8.5)), 9) == 5


def test_stepwise_expression_does_not_grow_with_the_steps():
    m = drillstring.pendulum()
    sizes = []
    for steps in (12, 96):
        prob = continuation.problem(m, "stick-slip", STEPWISE, (SegmentPlan(steps), SegmentPlan(steps)))
        sizes.append(prob.kernel((m.index("Omega2"),)).n_nodes())
    assert sizes[0] == sizes[1]
    unrolled = [continuation.problem(m, "stick-slip", UNROLLED, (SegmentPlan(s), SegmentPlan(s)))
                .kernel((m.index("Omega2"),)).n_instructions() for s in (12, 24)]
    assert unrolled[1] > 1.8 * unrolled[0]                      # the unrolled one does grow


def test_form_option_is_checked_and_keyed():
    with pytest.raises(OptionError, match="form"):
        IntegrationOptions(form="inline")
    assert len({IntegrationOptions(form=f).key() for f in ("auto", "unrolled", "stepwise")}) == 3


def test_lumped_fold_n2_stepwise_equals_unrolled():
    m = lumped_drillstring.model(N=2)
    folds = [continuation.locate_fold(m, "Omega2", integration=IntegrationOptions(form=f, tolerance=1e-9))
             for f in ("unrolled", "stepwise")]
    assert abs(folds[0].value - folds[1].value) < 1e-10
    assert np.max(np.abs(folds[0].u - folds[1].u)) < 1e-9


CHILD = r"""
import json, resource, sys
sys.path.insert(0, {root!r})


def peak_mb():
    # this process's own peak (ru_maxrss survives exec: a child of a large pytest process
    # would report its parent's peak)
    try:
        for line in open("/proc/self/status"):
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


from contin import IntegrationOptions, continuation
from contin.models import lumped_drillstring
m = lumped_drillstring.model(N={N})
integ = IntegrationOptions(tolerance={tol!r}, resolution=99.0)
f = continuation.locate_fold(m, "Omega2", integration=integ)
stepwise = any(p.stepwise for k, p in continuation._PROBLEMS.items() if k[0] == m.fingerprint())
print("RESULT " + json.dumps(dict(value=f.value, u=[float(x) for x in f.u], values=dict(m.values),
      stepwise=stepwise, rss_mb=peak_mb())))
"""

#: peak memory allowed to the N = 8 fold (the unrolled form needs well over 10 GB)
BUDGET_MB = 1500


def test_lumped_fold_n8_within_memory_against_scipy():
    N, tol = 8, 1e-7
    r = subprocess.run([sys.executable, "-c", CHILD.format(root=ROOT, N=N, tol=tol)],
                       capture_output=True, text=True, env={**os.environ, "CONTIN_COMPILE": "off"},
                       timeout=600)
    lines = [ln[7:] for ln in r.stdout.splitlines() if ln.startswith("RESULT ")]
    assert lines, r.stderr[-2000:]
    out = json.loads(lines[-1])
    assert out["stepwise"] and out["rss_mb"] < BUDGET_MB
    v = {**out["values"], "Omega2": out["value"]}
    u = np.array(out["u"])
    n = 2 * N
    x_slip, T_slip, x_stick, T_stick = u[:n], u[n], u[n + 1: 2 * n + 1], u[2 * n + 1]
    kw = dict(method="DOP853", rtol=1e-12, atol=1e-12)
    slip = solve_ivp(chain_rhs(v, N, False), (0.0, T_slip), x_slip, **kw)
    end = slip.y[:, -1]
    scale = 1.0 + np.max(np.abs(end))
    assert np.max(np.abs(end - x_stick)) / scale < 1e-6
    accel = chain_rhs(v, N, False)(0.0, end)[n - 1]
    typical = np.max(np.abs([chain_rhs(v, N, False)(0.0, y)[n - 1] for y in slip.y.T]))
    assert abs(end[n - 1]) < 1e-6 and abs(accel) < 1e-4 * typical   # tangential arrival
    assert np.min(slip.y[n - 1]) > -1e-6                            # no dip below w = 0
    stick = solve_ivp(chain_rhs(v, N, True), (0.0, T_stick), x_stick, **kw)
    assert np.max(np.abs(stick.y[:, -1] - x_slip)) / scale < 1e-6
    # the fold moves down with N from the pendulum's closed form (N = 1: 5.2262888)
    assert 4.0 < out["value"] < 5.226288804945475


needs_cc = pytest.mark.skipif(compiled._compiler() is None, reason="no C compiler")


@needs_cc
def test_call_node_kernel_compiles_through_the_cache(tmp_path, monkeypatch):
    """The call-node (SX) kernel goes through ``compiled.cached`` as any SX kernel: compiled
    (CONTIN_COMPILE=sync), loaded, and equal to the virtual machine's numbers."""
    monkeypatch.setenv("CONTIN_CACHE_DIR", str(tmp_path))
    m = drillstring_smooth.pendulum("physical", eps=0.5)
    monkeypatch.setenv("CONTIN_COMPILE", "off")
    vm = Cycle(m, "oscillation", STEPWISE).kernel((m.index("Omega2"),))
    monkeypatch.setenv("CONTIN_COMPILE", "sync")
    compiled._LOADED.clear()
    lib = Cycle(m, "oscillation", STEPWISE).kernel((m.index("Omega2"),))
    assert vm.is_a("SXFunction") and vm.find_functions() and lib is not vm
    assert len(list(tmp_path.glob("*.so"))) == 1
    prob = continuation.problem(m, "oscillation", STEPWISE)
    u, p = prob.guess(m.values), m.pvec(m.values)
    a, b = Evaluator(vm)(u, p), Evaluator(lib)(u, p)
    assert np.all(np.isfinite(a)) and rel(b, a) < 1e-12


@needs_cc
def test_composed_kernel_runs_compiled_step_blocks(tmp_path, monkeypatch):
    """The composed (MX) kernel is never compiled as a whole: its step blocks (the step and
    its forward derivative, contin.sensitivity) are, once per mode, keyed by their content,
    so that another plan of the same model loads them instead of compiling again; with
    them loaded the kernel gives the virtual machine's numbers."""
    monkeypatch.setenv("CONTIN_CACHE_DIR", str(tmp_path))
    m = lumped_drillstring.model(N=2, Omega2=3.0)
    plans = [(SegmentPlan(36), SegmentPlan(20)), (SegmentPlan(40), SegmentPlan(24))]
    monkeypatch.setenv("CONTIN_COMPILE", "off")
    free = (m.index("Omega2"),)
    vm = [Cycle(m, "stick-slip", STEPWISE, pl).kernel(free) for pl in plans]
    monkeypatch.setenv("CONTIN_COMPILE", "sync")
    compiled._LOADED.clear()
    lib = Cycle(m, "stick-slip", STEPWISE, plans[0]).kernel(free)
    libs = sorted(tmp_path.glob("*.so"))
    # per mode a stage function and two tangent blocks (the start state's directions, the
    # step length's and parameter's); blocks of equal sparsity would be shared
    assert lib.is_a("MXFunction") and 4 <= len(libs) <= 6
    assert any(g.is_a("External") for g in lib.find_functions())
    compiled._LOADED.clear()
    lib2 = Cycle(m, "stick-slip", STEPWISE, plans[1]).kernel(free)
    assert sorted(tmp_path.glob("*.so")) == libs                # the other plan compiled nothing
    prob = continuation.problem(m, "stick-slip", STEPWISE, plans[0])
    u = prob.guess(m.values) * (1 + 1e-3 * np.sin(np.arange(prob.n)))
    p = m.pvec(m.values)
    for a, b in zip(vm, [lib, lib2]):
        ya, yb = Evaluator(a)(u, p), Evaluator(b)(u, p)
        assert np.all(np.isfinite(ya)) and rel(yb, ya) < 1e-12
