"""Liveness: every command over every parameter at the ends of its allowed range and at
extreme magnitudes finishes promptly with a result, "no solution" (exit 1) or "bad input"
(exit 2), never a crash (exit 3, a signal) or a hang.

The grid (drill-string, printed convention), per parameter X:

* ``fold --param X`` over X's whole allowed range (both ends searched);
* ``branch --param X`` from the low end of the range to the base value;
* ``fold-curve --params X Omega2`` over X's whole range (at most 30 points);
* ``fold --param Omega2 --from 1 --to 20`` or ``branch --param Omega2 --from 4 --to 5``
  (in turn) with ``--set X=v`` for v the low end of the range (the smallest double above
  an open end at 0) and a magnitude drawn log-uniformly over the range (fixed seed: the
  same grid every run; the high ends are reached by the whole-range commands).

Each case runs the installed script in a subprocess with a generous bound
(:data:`BOUND` s); the cases run three at a time so that the grid stays under a minute.
A case that hangs because of the engine is marked ``xfail(run=False)`` with the reason;
the fix removes the mark.
"""
from __future__ import annotations

import concurrent.futures as cf
import math
import os
import random
import subprocess

import pytest

from contin.models import drillstring
from script_helpers import contin_script

#: per-case bound (s): ten times the slowest case measured on an idle machine (the grid
#: shares the cpus with whatever else runs)
BOUND = 120.0
SMALLEST = 5e-324


def _ends(q) -> list[float]:
    lo = SMALLEST if (q.low == 0 and q.low_open) else q.low
    return [lo, q.high]


def _magnitudes(q, rng: random.Random, n: int = 2) -> list[float]:
    """``n`` values log-uniform in magnitude over the parameter's range (sign random where
    the range holds both signs)."""
    top = max(abs(q.low), abs(q.high))
    out = []
    for _ in range(n):
        v = 10 ** rng.uniform(-300, math.log10(top))
        if q.low < 0 and rng.random() < 0.5:
            v = -v
        out.append(float(f"{v:.3g}"))
    return out


def _cases() -> list[tuple[str, list[str]]]:
    m = drillstring.pendulum()
    rng = random.Random(13)
    cases = []
    for k, (name, q) in enumerate(m.parameters.items()):
        lo, hi = _ends(q)
        base = m.values[name]
        cases.append((f"fold {name} whole range", ["fold", "drillstring", "--param", name]))
        cases.append((f"branch {name} from low end", [
            "branch", "drillstring", "--param", name, "--from", repr(lo), "--to", repr(base),
            "--max-points", "100"]))
        if name != "Omega2":
            cases.append((f"fold-curve {name} whole range", [
                "fold-curve", "drillstring", "--params", name, "Omega2", "--from", repr(lo),
                "--to", repr(hi), "--max-points", "30", "--out", "{tmp}/curve.csv"]))
        # the low end and one magnitude as base values, fold and branch in turn
        for j, v in enumerate([lo] + _magnitudes(q, rng, 1)):
            if (j + k) % 2 == 0:
                cases.append((f"fold --set {name}={v!r}", [
                    "fold", "drillstring", "--param", "Omega2", "--from", "1", "--to", "20",
                    "--set", f"{name}={v!r}"]))
            else:
                cases.append((f"branch --set {name}={v!r}", [
                    "branch", "drillstring", "--param", "Omega2", "--from", "4", "--to", "5",
                    "--set", f"{name}={v!r}", "--max-points", "100"]))
    return cases


#: the cases of issue 13, as reported
REPORTED = [
    ("fold --set k1=1e-200 (issue 13)", ["fold", "drillstring", "--param", "Omega2",
                                         "--set", "k1=1e-200"]),
    ("fold --set Tbs=1e-200 (issue 13)", ["fold", "drillstring", "--param", "Omega2",
                                          "--set", "Tbs=1e-200"]),
]
CASES = _cases() + REPORTED
#: cases that fail today because of the engine, with the reason; the fix removes them
#: from here.  A case that hangs gets run=False (it would cost the whole bound): the
#: reported k1=1e-200 hang had that mark until the engine's stiff fallback fixed it.
ENGINE: dict = {}        # none left (J1 = 5e-324's non-finite Jacobian is now unstable/NaN)
#: the slowest cases (about 30 s alone) start first, so that the grid ends together
FIRST = ("branch --set c1=5e-324", "fold --set k1=1e-200 (issue 13)", "fold Tbd whole range", "branch --set k1=2.13e-91",
         "fold k2 whole range")


def _run(argv: list[str], tmp: str) -> tuple[int | str, str, str]:
    argv = [a.replace("{tmp}", tmp) for a in argv]
    env = {**os.environ, "CONTIN_COMPILE": "off"}
    try:
        p = subprocess.run([contin_script(), *argv], capture_output=True, text=True,
                           timeout=BOUND, env=env, cwd=tmp)
    except subprocess.TimeoutExpired:
        return "timeout", "", ""
    return p.returncode, p.stdout, p.stderr


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    """Every runnable case, three at a time (the work is in the subprocesses)."""
    runnable = [(cid, argv) for cid, argv in CASES
                if not (cid in ENGINE and ENGINE[cid].kwargs.get("run") is False)]
    runnable.sort(key=lambda c: c[0] not in FIRST)
    out = {}
    with cf.ThreadPoolExecutor(3) as ex:
        futures = {cid: ex.submit(_run, argv, str(tmp_path_factory.mktemp("case")))
                   for cid, argv in runnable}
        for cid, f in futures.items():
            out[cid] = f.result()
    return out


def _params():
    for cid, argv in CASES:
        marks = [ENGINE[cid]] if cid in ENGINE else []
        yield pytest.param(cid, id=cid, marks=marks)


@pytest.mark.parametrize("cid", list(_params()))
def test_finishes_with_a_result_or_a_clear_refusal(results, cid):
    code, out, err = results[cid]
    assert code != "timeout", f"{cid}: no answer within {BOUND:g} s"
    assert code in (0, 1, 2), f"{cid}: exit {code}: {err}"
    if code == 0:
        assert out.strip(), cid
    else:
        assert err.endswith("\n") and err.count("\n") == 1, (cid, err)
        assert "Traceback" not in err and "internal error" not in err, (cid, err)


def test_the_grid_covers_every_parameter_and_command():
    assert all(cid in dict(CASES) for cid in ENGINE) and all(cid in dict(CASES) for cid in FIRST)
    names = set(drillstring.pendulum().parameters)
    for name in names:
        ids = [cid for cid, _ in CASES if f" {name}" in cid or f"{name}=" in cid]
        for command in ("fold ", "branch ", "fold-curve "):
            if command == "fold-curve " and name == "Omega2":
                continue
            assert any(cid.startswith(command) for cid in ids), (name, command)


@pytest.mark.parametrize("name, value", [("Tbs", 1e-200), ("Tbs", 5e-324), ("Tbd", 1e-170),
                                         ("k1", 5e-324), ("k1", 1e-310)])
def test_api_refuses_values_too_small_to_compute_with(name, value):
    """The API raises ParameterError naming the parameter (it raised ZeroDivisionError for
    Tbs = 1e-200), for the model's base values and for a continuation's start alike."""
    from contin import ParameterError, continuation
    with pytest.raises(ParameterError, match=name if name != "k1" else "k1 = "):
        drillstring.pendulum(**{name: value})
    with pytest.raises(ParameterError):
        continuation.branch(drillstring.pendulum(), "stick-slip", name, value, 2 * value + 1e-300)
