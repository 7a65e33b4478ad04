"""(scaling) How the cost grows: with the number of points on a branch, and with the size of
the model.

* ``points``: the pendulum's stick-slip branch in Omega2 from 3 with a small step, capped at
  50, 200 and 800 points: per-point and marginal cost, memory.
* ``elements``: the lumped drill-string (``contin.models.lumped_drillstring``) with
  N = 1, 2, 4, 8, 16 elements (2N states): the time to build the model and the problem, the
  cost per branch point (12 points of Omega2 from 3) and per fold located (from Omega2 =
  3), all against N, with the exponent of a least-squares fit ``cost ~ N^a``; the target is
  ``a <= 2`` (no faster than the state dimension squared).  Variants
  (``CONTIN_BENCH_SCALING_VARIANTS``, default ``compiled,default,explicit``):

  - ``compiled``: what a user's second run gets.  A first child runs the jobs with
    ``CONTIN_COMPILE=sync`` in a cache folder of its own (every function it needs compiled
    in the foreground: its wall time is the cold cost), a second child measures them with
    that cache (compiled kernels and step blocks loaded, nothing left to compile);
  - ``default``, ``explicit``: ``CONTIN_COMPILE=off`` (CasADi's virtual machine for every
    function: a first run before its compilations are done), the engine's own integration
    and explicit steps throughout; also ``stiff`` (the semi-implicit scheme throughout) and
    either flow form forced (``explicit-stepwise``, ``explicit-unrolled``) on request.

  Each row names the kernel's form (unrolled SX, call-node SX, composed MX with compiled
  step blocks), times one kernel call at the last point, and is profiled (cProfile):
  kernel evaluations (the fused Newton corrector's CasADi call included), linear algebra,
  guess simulation, Python.  ``CONTIN_BENCH_CHILD_S`` and ``CONTIN_BENCH_SCALING_S`` bound a
  child and the section.
"""
from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench.common import (ROOT, TARGETS, Context, fit_exponent, fmt_ms, fmt_t, log, per_point, repeat,
                          rss_mb, run_child, target, timing, traced_peak_mb, warm_up)
from bench.profile import split_text

NAME = "scaling"
SCALING_STEP = 0.002                 # max_step of the long branch (stick-slip in Omega2 from 3)
ELEMENTS = tuple(int(n) for n in os.environ.get("CONTIN_BENCH_SCALING_N", "1,2,4,8,16").split(","))
ELEMENTS_QUICK = (1, 2)
START = 3.0                          # Omega2 where every N's branch and fold search start
ELEMENT_MAX_STEP = 0.04              # as the pendulum's branch row


def points(ctx: Context) -> dict[str, Any]:
    from contin import continuation
    from contin.options import ContinuationOptions
    m = ctx.model
    counts = [50, 200] if ctx.quick else [50, 200, 800]
    rows = []
    for N in counts:
        opts = ContinuationOptions(step=SCALING_STEP, max_step=SCALING_STEP, max_points=N)
        call = lambda opts=opts: continuation.branch(m, "stick-slip", "Omega2", 3.0, 7.0, options=opts)
        first, b, _ = warm_up(call, ctx.quick)
        ts, b = repeat(call, 1 if ctx.quick else 3)
        peak = traced_peak_mb(call)
        rows.append({"max_points": N, "points": len(b), "omega2_end": float(b.values()[-1]),
                     "first_call_s": first, **timing(ts), "ms_per_point": per_point(ts, len(b)),
                     "newton_per_point": float(np.sum(b.newton_iterations)) / len(b),
                     "tracemalloc_peak_mb": peak, **rss_mb(), "stop_reason": b.stop_reason})
    for a, b in zip(rows, rows[1:]):
        b["marginal_ms_per_point"] = (b["median_s"] - a["median_s"]) / max(b["points"] - a["points"], 1) * 1e3
    return {"object": "stick-slip", "parameter": "Omega2", "from": 3.0, "max_step": SCALING_STEP,
            "rows": rows, "per_point_ratio_last_first": rows[-1]["ms_per_point"] / rows[0]["ms_per_point"]}

CHILD = r"""
import json, resource, sys, time
sys.path.insert(0, {root!r})
from bench.profile import split
from contin import IntegrationOptions, continuation
from contin.models import lumped_drillstring
from contin.options import ContinuationOptions
N, variant, points, start = {N!r}, {variant!r}, {points!r}, {start!r}
integ = IntegrationOptions(**{integ!r}) if {integ!r} else None
out = dict(N=N, states=2 * N, variant=variant)
def emit():
    out["rss_peak_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print("RESULT " + json.dumps(out), flush=True)
def timed(fn):
    t = time.perf_counter(); r = fn(); return time.perf_counter() - t, r
def warm(fn, k=3):
    # the median of k timed runs (a single run varied by 30 % on this machine)
    runs = [timed(fn) for _ in range(k)]
    return sorted(x for x, _ in runs)[k // 2], runs[-1][1]
def plans():
    key = m.fingerprint()
    ps = [p for k, p in continuation._PROBLEMS.items() if k[0] == key]
    if not ps or not hasattr(ps[-1], "plan"):
        return None
    big = max(ps, key=lambda p: sum(getattr(x, "steps", 0) for x in p.plan))
    fns = [f for f in getattr(big, "_kernels", {{}}).values()]
    ins = [f.n_instructions() for f in fns if f.is_a("SXFunction")]
    out["kernel_instructions"] = max(ins) if ins else None
    out["kernel_form"] = ",".join(sorted({{("composed (MX), compiled step blocks" if any(
                                              g.is_a("External") for g in f.find_functions()) else
                                           "composed (MX)") if f.is_a("MXFunction") else
                                          "compiled" if f.is_a("External") else
                                          "call nodes (SX)" if f.find_functions() else "unrolled (SX)"
                                          for f in fns}}))
    kern = big._kernels.get(((m.index("Omega2"),), ()))
    if kern is not None:
        from contin.compiled import Evaluator
        import numpy as np
        ev, u0, p0 = Evaluator(kern), np.asarray(f.u if "f" in globals() else b.U[-1]), m.pvec(m.values)
        ev(u0, p0)
        t = time.perf_counter()
        for _ in range(3):
            ev(u0, p0)
        out["kernel_ms"] = (time.perf_counter() - t) / 3 * 1e3
        from contin import compiled
        split = big.kernel_parts((m.index("Omega2"),), (), compiled.threads())
        if split is not None:
            pe = compiled.PartsEvaluator(kern, *split)
            pe.parts(u0, p0)
            t = time.perf_counter()
            for _ in range(3):
                pe.parts(u0, p0)
            out["kernel_parts_ms"] = (time.perf_counter() - t) / 3 * 1e3
    return [str(x) for x in big.plan]
try:
    out["build_model_s"], m = timed(lambda: lumped_drillstring.model(N=N, Omega2=start))
    out["build_problem_s"], _ = timed(lambda: continuation.problem(m, "stick-slip", integ))
    opts = ContinuationOptions(max_step={max_step!r}, max_points=points)
    call = lambda: continuation.branch(m, "stick-slip", "Omega2", start, 7.0, options=opts, integration=integ)
    out["first_branch_s"], b = timed(call)
    out["warm_branch_s"], b = warm(call)
    out["points"] = len(b)
    out["ms_per_point"] = out["warm_branch_s"] / len(b) * 1e3
    out["newton_per_point"] = float(sum(b.newton_iterations)) / len(b)
    out["plan"] = plans()
    emit()
    prof = split(call)
    # the fused Newton corrector (contin.system, one CasADi call running the kernel several
    # times) counts as Python in bench.profile's categories: move its own time to the kernel
    fused = sum(t["tottime_s"] for t in prof["top"] if "system.py" in t["function"] and "__call__" in t["function"])
    sec = prof["seconds"]
    sec["Python (contin and the interpreter)"] -= fused
    sec["kernel evaluations (CasADi)"] += fused
    prof["share"] = {{k: v / prof["total_s"] for k, v in sec.items()}} if prof["total_s"] else prof["share"]
    prof["fused_corrector_s"] = fused
    out["profile_branch"] = prof
    emit()
    fcall = lambda: continuation.locate_fold(m, "Omega2", integration=integ)
    # fused corrector steps (one CasADi call each, up to four Newton iterations) per fold
    from contin import system as _system
    _fused = [0]
    _plain_step = _system.System.step
    def _counted(self, *a, **k):
        _fused[0] += 1
        return _plain_step(self, *a, **k)
    _system.System.step = _counted
    out["first_fold_s"], f = timed(fcall)
    out["fold_value"], out["fold_points"] = f.value, f.index + 1
    out["fold_fused_steps"] = _fused[0]
    out["plan_at_fold"] = plans()
    emit()
    if out["first_fold_s"] < 60:
        out["fold_s"], f = warm(fcall)
        out["fold_ms"] = out["fold_s"] * 1e3
        emit()
        # where a fold's cost goes: the search upwards alone (the branch from the start to
        # the fold, the same work at every N), without locate's look downwards as far for
        # one nearer the start (which at N >= 2 passes the branch's smooth folds)
        ucall = lambda: continuation.locate_fold(m, "Omega2", bounds=(start, 7.0), integration=integ)
        ucall()
        _fused[0] = 0
        out["fold_up_s"], fu = warm(ucall)
        out["fold_up_ms"] = out["fold_up_s"] * 1e3
        out["fold_up_fused_steps"] = _fused[0] // 3     # a run's (warm: three runs)
        out["fold_up_same"] = abs(fu.value - f.value) <= 1e-9 * (1 + abs(f.value))
    emit()
except Exception as e:
    out["error"] = type(e).__name__ + ": " + " ".join(str(e).split())[:240]
    emit()
"""

#: integration variants: the engine's own choice, explicit steps throughout (the stiffness
#: switch moved out of reach: ``resolution`` near its upper limit), the semi-implicit scheme
#: throughout (``resolution`` 1e-6: every segment with any decay is beyond it and its stable
#: explicit steps beyond ``max_steps``), and either flow form forced
#: (``IntegrationOptions.form``: "stepwise" composes one step function over the steps,
#: "unrolled" inlines every step; the engine's choice is per flow, by ``flow.UNROLL_LIMIT``)
VARIANTS = {"compiled": {}, "default": {}, "explicit": {"resolution": 99.0}, "stiff": {"resolution": 1e-6},
            "explicit-stepwise": {"resolution": 99.0, "form": "stepwise"},
            "explicit-unrolled": {"resolution": 99.0, "form": "unrolled"}}
#: variants run with compiled functions (a priming child first, see the module's docstring);
#: the others with CONTIN_COMPILE=off
COMPILED = ("compiled",)
#: the variants a full run measures (the forced forms on request: CONTIN_BENCH_SCALING_VARIANTS)
RUN_VARIANTS = tuple(v for v in os.environ.get("CONTIN_BENCH_SCALING_VARIANTS", "compiled,default,explicit").split(",")
                     if v in VARIANTS)
POINTS = 12                           # points per measured branch (from Omega2 = 3)
CHILD_TIMEOUT = float(os.environ.get("CONTIN_BENCH_CHILD_S", 240.0))   # s per child (one N, one variant)
CHILD_MEMORY_MB = float(os.environ.get("CONTIN_BENCH_CHILD_MB", 4096))   # address space per child
BUDGET = float(os.environ.get("CONTIN_BENCH_SCALING_S", 900.0))   # s for the section; later children skipped


def elements(ctx: Context) -> dict[str, Any]:
    """Every (N, variant) in a fresh child process (CONTIN_COMPILE=off, its memory returned, a
    size the machine cannot do ends as a timeout instead of taking the bench down)."""
    sizes = ELEMENTS_QUICK if ctx.quick else ELEMENTS
    variants = ["explicit"] if ctx.quick else list(RUN_VARIANTS)   # quick: the affordable one
    rows = []
    t_start = time.perf_counter()
    for variant in variants:
        for N in sizes:
            row: dict[str, Any] = {"N": N, "states": 2 * N, "variant": variant}
            if time.perf_counter() - t_start > BUDGET:
                row["error"] = f"skipped: the section's budget of {BUDGET:.0f} s is spent"
                rows.append(row)
                continue
            if any(r["variant"] == variant and "error" in r and "fold_value" not in r for r in rows):
                row["error"] = "skipped: a smaller N of this variant did not finish"
                rows.append(row)
                continue
            log(f"scaling: N = {N}, {variant}")
            code = CHILD.format(root=str(ROOT), N=N, variant=variant, points=POINTS, start=START,
                                integ=VARIANTS[variant], max_step=ELEMENT_MAX_STEP)
            env = {**os.environ, "CONTIN_COMPILE": "off", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
            if variant in COMPILED:
                # a cache folder of this row's own: the priming child compiles what the jobs
                # need (its wall time is the cold cost), the measuring child loads it
                cache = tempfile.mkdtemp(prefix=f"contin-scaling-{N}-")
                env.update(CONTIN_CACHE_DIR=cache, CONTIN_COMPILE="sync")
                pr = run_child([sys.executable, "-c", code], env, timeout=CHILD_TIMEOUT * 2,
                               limit_mb=CHILD_MEMORY_MB)
                row["prime_wall_s"] = pr["wall_s"]
                row["prime_rc"] = pr["rc"]
                env["CONTIN_COMPILE"] = "background"
            r = run_child([sys.executable, "-c", code], env, timeout=CHILD_TIMEOUT, limit_mb=CHILD_MEMORY_MB)
            if variant in COMPILED:
                row["compiled_libraries"] = len(list(Path(cache).glob("*.so")))
                shutil.rmtree(cache, ignore_errors=True)
            got = [ln[7:] for ln in r["stdout"].splitlines() if ln.startswith("RESULT ")]
            if got:
                row.update(json.loads(got[-1]))
            row["child_wall_s"] = r["wall_s"]
            row["child_rss_peak_mb"] = r["rss_peak_mb"]
            if r["rc"] != 0 and "error" not in row:
                killed = r["wall_s"] >= CHILD_TIMEOUT
                row["timed_out"] = killed
                what = f"timed out after {CHILD_TIMEOUT:.0f} s" if killed else f"child ended with rc {r['rc']}"
                row["error"] = f"{what} ({'; '.join(k for k in ('points', 'profile_branch', 'fold_value') if k in row) or 'nothing'} done)" \
                    + (f": {' '.join(r['stderr'].split())[-200:]}" if not killed else "")
            if "error" in row:
                log(f"scaling: N = {N} ({variant}): {row['error']}")
            rows.append(row)
    fits = {}
    for variant in variants:
        ok = [r for r in rows if r["variant"] == variant and "ms_per_point" in r]
        fits[variant] = {key: fit_exponent([r["N"] for r in ok if key in r], [r[key] for r in ok if key in r])
                         for key in ("ms_per_point", "fold_ms", "fold_up_ms", "build_problem_s", "first_branch_s",
                                     "kernel_ms", "rss_peak_mb", "prime_wall_s")}
        # without N = 1 (the pendulum itself: no internal mode, 12 unrolled steps a segment)
        fits[variant]["from N=2"] = {key: fit_exponent([r["N"] for r in ok if key in r and r["N"] > 1],
                                                       [r[key] for r in ok if key in r and r["N"] > 1])
                                     for key in ("ms_per_point", "fold_ms", "fold_up_ms")}
    return {"start": START, "max_step": ELEMENT_MAX_STEP, "points": POINTS,
            "CONTIN_COMPILE": {v: ("sync, then loaded" if v in COMPILED else "off") for v in variants},
            "rows": rows, "exponents": fits, "variants": variants}


def run(ctx: Context) -> dict[str, Any]:
    return {"points": points(ctx), "elements": elements(ctx)}


def targets(r: dict[str, Any]) -> list[dict[str, Any]]:
    el = r.get("elements", {})
    out = []
    for variant in el.get("variants", []):
        ex = el["exponents"].get(variant, {})
        rows = [x for x in el.get("rows", []) if x["variant"] == variant]
        done = [x["N"] for x in rows if "ms_per_point" in x]
        dfold = [x["N"] for x in rows if "fold_ms" in x]
        out += [target(f"cost per branch point against N, {variant} ({', '.join(map(str, done)) or '-'})",
                       ex.get("ms_per_point"), TARGETS["scaling_exponent"], "power", note="scaling"),
                target(f"cost per fold against N, {variant} ({', '.join(map(str, dfold)) or '-'})",
                       ex.get("fold_ms"), TARGETS["scaling_exponent"], "power", note="scaling")]
    return out


def plan_steps(plan: list[str] | None) -> int | None:
    """Macro steps of a problem's plan (``["85e", "98e:1,2,..."]`` -> 183)."""
    if not plan:
        return None
    total = 0
    for seg in plan:
        digits = ""
        for c in seg:
            if not c.isdigit():
                break
            digits += c
        if not digits:
            return None
        total += int(digits)
    return total


def decomposition(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """One kernel call = steps x cost of a step: the fit of each against N (the rows'
    plans at the fold and the kernel timed there)."""
    ok = [(x["N"], plan_steps(x.get("plan_at_fold") or x.get("plan")), x.get("kernel_ms"), x.get("fold_fused_steps"))
          for x in rows if x.get("kernel_ms")]
    ok = [(N, st, k, f) for N, st, k, f in ok if st]
    if len(ok) < 2:
        return {}
    Ns = [r[0] for r in ok]
    per_step = [r[2] / r[1] * 1e3 for r in ok]          # us a macro step (all directions)
    out = {"N": Ns, "steps": [r[1] for r in ok], "us_per_step": per_step,
           "fold_fused_steps": [r[3] for r in ok],
           "steps_a": fit_exponent(Ns, [r[1] for r in ok]), "us_per_step_a": fit_exponent(Ns, per_step)}
    more = [(N, f) for N, _, _, f in ok if f]
    out["fold_fused_steps_a"] = fit_exponent([m[0] for m in more], [m[1] for m in more]) if len(more) > 1 else None
    return out


def kernel_size(x: dict[str, Any]) -> str:
    n, form, ms = x.get("kernel_instructions"), x.get("kernel_form"), x.get("kernel_ms")
    pm = x.get("kernel_parts_ms")
    parts = ([f"largest SX kernel {n:,} instructions"] if n else []) + ([form] if form else []) + \
        ([f"one kernel call {fmt_ms(ms)}"] if ms is not None else []) + \
        ([f"in parts on threads {fmt_ms(pm)}"] if pm is not None else [])
    return f" ({'; '.join(parts)})" if parts else ""


def report(r: dict[str, Any]) -> list[str]:
    L: list[str] = []
    if "points" in r:
        sc = r["points"]
        L.append("")
        L.append(f"(scaling) stick-slip branch in Omega2 from 3, max_step={sc['max_step']}, capped by max_points")
        L.append(f"{'max_points':>10} {'points':>7} {'Omega2 end':>11} {'wall warm':>11} {'per point':>10} "
                 f"{'marginal':>9} {'Newton/pt':>9} {'tracemalloc':>12} {'RSS':>9}")
        for x in sc["rows"]:
            L.append(f"{x['max_points']:>10} {x['points']:>7} {x['omega2_end']:>11.5f} {fmt_t(x['median_s']):>11} "
                     f"{fmt_ms(x['ms_per_point']):>10} {fmt_ms(x.get('marginal_ms_per_point')):>9} "
                     f"{x['newton_per_point']:>9.2f} "
                     f"{x['tracemalloc_peak_mb']:>9.2f} MB {x.get('rss_mb', float('nan')):>6.0f} MB")
        L.append(f"   per-point cost at {sc['rows'][-1]['max_points']} / at {sc['rows'][0]['max_points']} "
                 f"points: {sc['per_point_ratio_last_first']:.2f} (1 = linear; marginal = extra time per extra point)")
    el = r.get("elements")
    if el:
        L.append("")
        L.append(f"(scaling) lumped drill-string, N elements (2N states): {el['points']} branch points from Omega2 = "
                 f"{el['start']:g} (max_step {el['max_step']}), one fold located from there (warm: the "
                 f"median of three runs); one child process per row; compiled: the jobs run once with CONTIN_COMPILE=sync in a cache of the row's own (prime), "
                 f"then measured with that cache; the other variants CONTIN_COMPILE=off (virtual machine)")
        L.append(f"{'N':>3} {'integration':<9} {'model':>8} {'problem':>8} {'1st branch':>10} {'per point':>10} "
                 f"{'Newton':>6} {'1st fold':>9} {'fold':>9} {'steps':>5} {'fold Omega2':>14} {'RSS':>8}  plan at the fold")
        for x in el["rows"]:
            head = f"{x['N']:>3} {x['variant']:<9}"
            if "points" not in x:
                L.append(f"{head}  FAILED: {x.get('error')}")
                continue
            fv = x.get("fold_value")
            g = lambda k, f=fmt_t: f(x[k]) if x.get(k) is not None else "-"
            L.append(f"{head} {g('build_model_s'):>8} {g('build_problem_s'):>8} {g('first_branch_s'):>10} "
                     f"{g('ms_per_point', fmt_ms):>10} {x['newton_per_point']:>6.2f} {g('first_fold_s'):>9} "
                     f"{g('fold_ms', fmt_ms):>9} {x.get('fold_fused_steps', '-'):>5} "
                     f"{'-' if fv is None else f'{fv:.11f}':>14} {x.get('child_rss_peak_mb', 0):>5.0f} MB  "
                     f"{','.join(x.get('plan_at_fold') or x.get('plan') or [])}{kernel_size(x)}")
            if x.get("prime_wall_s") is not None:
                L.append(f"      prime (cold: build and compile, then the same jobs) {fmt_t(x['prime_wall_s'])}, "
                         f"{x.get('compiled_libraries', 0)} libraries")
            if "error" in x:
                L.append(f"      ({x['error']})")
        fmt_a = lambda a: "-" if a is None else f"{a:.2f}"
        for variant, ex in el["exponents"].items():
            L.append(f"   {variant}: fit cost ~ N^a: per branch point a = {fmt_a(ex.get('ms_per_point'))}, per fold "
                     f"a = {fmt_a(ex.get('fold_ms'))}, problem build a = {fmt_a(ex.get('build_problem_s'))}, "
                     f"first branch (kernels built) a = {fmt_a(ex.get('first_branch_s'))}, one kernel call "
                     f"a = {fmt_a(ex.get('kernel_ms'))}, peak memory a = {fmt_a(ex.get('rss_peak_mb'))}; target a <= 2")
            two = ex.get("from N=2", {})
            L.append(f"   {variant}: the same fit over N >= 2 (N = 1 is the pendulum: no internal mode): per branch "
                     f"point a = {fmt_a(two.get('ms_per_point'))}, per fold a = {fmt_a(two.get('fold_ms'))}"
                     + (f"; cold start (prime) a = {fmt_a(ex.get('prime_wall_s'))}" if ex.get("prime_wall_s") else ""))
            ups = [x for x in el["rows"] if x["variant"] == variant and x.get("fold_up_ms") is not None]
            if ups:
                L.append(f"   {variant}: where a fold's cost goes: the search upwards alone (the branch from Omega2 = "
                         f"{el['start']:g} to the fold) "
                         + ", ".join(f"N={x['N']} {fmt_ms(x['fold_up_ms'])} ({x['fold_up_fused_steps']} steps, "
                                     f"{x['fold_up_ms'] / x['fold_ms']:.0%} of the fold"
                                     f"{'' if x.get('fold_up_same') else ', another fold'})" for x in ups)
                         + f"; fit a = {fmt_a(ex.get('fold_up_ms'))} (N >= 2: "
                         f"{fmt_a(two.get('fold_up_ms'))}); the rest is locate's look downwards as far, for "
                         f"one nearer the start")
        for variant in el.get("variants", []):
            dec = decomposition([x for x in el["rows"] if x["variant"] == variant])
            if dec:
                fa = lambda a: "-" if a is None else f"{a:.2f}"
                L.append(f"   {variant}: one kernel call = macro steps x cost of a step: steps "
                         f"{', '.join(map(str, dec['steps']))} (N^{fa(dec['steps_a'])}), a step "
                         f"{', '.join(f'{v:.3g}' for v in dec['us_per_step'])} us (N^{fa(dec['us_per_step_a'])}); "
                         f"fused corrector steps per fold {', '.join(str(v) for v in dec['fold_fused_steps'])}"
                         f" (N^{fa(dec.get('fold_fused_steps_a'))})")
        for x in el["rows"]:
            if "profile_branch" in x:
                L.append(f"   N={x['N']:<2} {x['variant']:<9} warm branch {fmt_t(x['profile_branch']['total_s']):>9} "
                         f"under cProfile: {split_text(x['profile_branch'])}")
    return L
