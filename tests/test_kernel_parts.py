"""A composed kernel evaluated in parts on threads (contin.sensitivity.composed_parts,
Problem.kernel_parts, contin.compiled.PartsEvaluator).

A composed flow's sensitivities are blocks of directions carried through the steps; the
blocks are independent of each other, so a flow splits into parts, each taking the steps
once more with its share of the blocks.  The parts run side by side on threads.  Checked
here: the parts' columns make the whole flow's sensitivities bit for bit (explicit and
semi-implicit steps, two and three parts, shares of unequal size); the kernel from its
parts is the whole kernel bit for bit; the evaluator keeps the faster way after its timed
calls, with the same numbers either way; and a fold located with one thread is the one
located with two, bit for bit (the answer does not depend on the machine's processors).
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from contin import compiled, continuation, sensitivity
from contin.flow import _step_function, _weights
from contin.models import lumped_drillstring


def _field(x, p):
    return ca.vertcat(x[1] * p[0], -ca.sin(x[0]) - p[2] * x[1] ** 3 + x[3],
                      x[0] * x[1] - ca.exp(-x[2]) * p[0], -x[3] * p[1] + x[2])


@pytest.mark.parametrize("scheme", ["explicit", "semi-implicit"])
@pytest.mark.parametrize("parts", [2, 3])
def test_parts_make_the_whole_flow(monkeypatch, scheme, parts):
    monkeypatch.setenv("CONTIN_COMPILE", "off")
    seq, free, steps = (2, 4, 6), (0, 2), 5
    if scheme == "explicit":
        # blocks of one direction of the start state: 4 blocks to share
        _, spx, spq = sensitivity.tangent_parts(_field, 4, 3, seq, free)
        per = sensitivity.tangent_size(spx, spq, 4, 2, seq, seeds=False)
        monkeypatch.setattr(sensitivity, "BLOCK_INSTRUCTIONS", per + 1)
        step = _step_function(_field, 4, 3, seq, "explicit")
        field, sequence = _field, seq
    else:
        step = _step_function(_field, 4, 3, seq, "semi-implicit")
        # blocks of two of the 7 directions (4 states, time, 2 parameters): 4 blocks, the
        # last padded
        cost = step.n_instructions()
        monkeypatch.setattr(sensitivity, "BLOCK_INSTRUCTIONS",
                            int(cost * (1 + sensitivity.BLOCK_SLOPE * 2)) + 1)
        assert sensitivity.block_size(cost, 7) == 2
        field = sequence = None
    w = _weights(steps, (1, 3, 2, 5, 2))
    whole = sensitivity.composed_flow(step, steps, w, free, "t", field, sequence)
    split = sensitivity.composed_parts(step, steps, w, free, "t", field, sequence, parts)
    assert len(split) == parts
    cols = [c for _, cs in split for c in cs]
    assert cols == list(range(4 + 1 + len(free)))
    args = (np.array([0.3, -0.5, 0.1, 0.2]), 0.06, np.array([1.2, 0.7]), np.array([0.0, 0.4, 0.0]))
    X, E, S = (np.array(o) for o in whole(*args))
    assert np.any(S != 0)
    got = []
    for fn, cs in split:
        Xj, Ej, Sj = (np.array(o) for o in fn(*args))
        assert np.array_equal(Xj, X) and np.array_equal(Ej, E)
        assert Sj.shape == (S.shape[0], len(cs))
        got.append(Sj)
    assert np.array_equal(np.hstack(got), S)


def test_shares_are_even():
    assert sensitivity._shares(8, 2) == [(0, 4), (4, 8)]
    assert sensitivity._shares(5, 2) == [(0, 3), (3, 5)]
    assert sensitivity._shares(1, 2) == [(0, 1)]
    assert sensitivity._shares(7, 3) == [(0, 3), (3, 5), (5, 7)]


@pytest.fixture
def small_blocks(monkeypatch):
    """The N = 4 chain's start-state directions in blocks of two (its kernel then splits;
    with the default blocks it is one block, evaluated whole)."""
    monkeypatch.setenv("CONTIN_COMPILE", "off")
    continuation._PROBLEMS.clear()          # problems built with the default blocks
    m = lumped_drillstring.model(N=4, Omega2=3.0)
    prob = continuation.problem(m, "stick-slip")
    fl = prob._lifted_twin(False)[1][0]
    n, mp = 8, m.psym.shape[0]
    _, spx, spq = sensitivity.tangent_parts(fl.field, n, mp, fl.sequence, (m.index("Omega2"),))
    per = sensitivity.tangent_size(spx, spq, n, 1, fl.sequence, seeds=False)
    monkeypatch.setattr(sensitivity, "BLOCK_INSTRUCTIONS", 2 * per + 1)
    continuation._PROBLEMS.clear()
    yield m
    continuation._PROBLEMS.clear()


@pytest.mark.parametrize("parts", [2, 3])
def test_kernel_from_its_parts_is_the_kernel(small_blocks, parts):
    m = small_blocks
    prob = continuation.problem(m, "stick-slip")
    free = (m.index("Omega2"),)
    split = prob.kernel_parts(free, (), parts)
    assert split is not None
    pre, groups, post = split
    assert len(groups) == parts
    u = prob.guess(m.values) * (1 + 1e-3 * np.sin(np.arange(prob.n)))
    p = m.pvec(m.values)
    whole = compiled.Evaluator(prob.kernel(free))(u, p)
    ev = compiled.PartsEvaluator(prob.kernel(free), *split)
    assert np.any(whole != 0)
    assert np.array_equal(ev.parts(u, p), whole)
    # the timed calls, either way, then the way kept: the same numbers each call
    for _ in range(2 * (ev.TRIALS + 1) + 2):
        assert np.array_equal(ev(u, p), whole)
    assert ev.split in (True, False)


def test_a_kernel_in_one_block_is_not_split():
    continuation._PROBLEMS.clear()
    m = lumped_drillstring.model(N=2, Omega2=3.0)
    prob = continuation.problem(m, "stick-slip")
    assert prob.kernel_parts((m.index("Omega2"),), (), 2) is None
    pend = lumped_drillstring.model(N=1, Omega2=3.0)
    assert continuation.problem(pend, "stick-slip").kernel_parts((pend.index("Omega2"),), (), 2) is None


def test_the_fold_does_not_depend_on_the_threads(small_blocks, monkeypatch):
    m = small_blocks
    folds, ways = [], []
    for threads in ("1", "2"):
        monkeypatch.setenv("CONTIN_THREADS", threads)
        continuation._PROBLEMS.clear()      # new problems: new evaluators
        f = continuation.locate_fold(m, "Omega2", bounds=(3.0, 6.0))
        folds.append((f.value, np.asarray(f.u).copy()))
        ev = [e for e in continuation.problem(m, "stick-slip")._steppers.values()
              if isinstance(e, compiled.PartsEvaluator)]
        ways.append(bool(ev))
    assert ways == [False, True]        # one thread: the whole kernel; two: in parts
    assert folds[0][0] == folds[1][0]
    assert np.array_equal(folds[0][1], folds[1][1])
    assert 4.5 < folds[0][0] < 5.0


def test_threads_setting(monkeypatch):
    monkeypatch.setenv("CONTIN_THREADS", "3")
    assert compiled.threads() == 3
    for bad in ("0", "two", "-1", ""):
        monkeypatch.setenv("CONTIN_THREADS", bad)
        assert 1 <= compiled.threads() <= compiled.DEFAULT_THREADS
    monkeypatch.delenv("CONTIN_THREADS")
    assert 1 <= compiled.threads() <= compiled.DEFAULT_THREADS


def test_a_forked_child_gets_its_own_pool(monkeypatch):
    import os
    pool = compiled._pool(1)
    assert compiled._pool(1) is pool
    pid = os.getpid()
    monkeypatch.setattr(os, "getpid", lambda: pid + 1)
    assert compiled._pool(1) is not pool


def test_local_sweep_workers_use_one_thread(monkeypatch):
    import os
    from contin import sweep
    env = {k: v for k, v in os.environ.items() if k != "CONTIN_THREADS"}
    monkeypatch.setattr(os, "environ", env)
    sweep._one_thread()
    assert compiled.threads() == 1
    env["CONTIN_THREADS"] = "2"
    sweep._one_thread()                     # the user's setting stays
    assert compiled.threads() == 2
