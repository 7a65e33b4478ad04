"""(scaling) How the cost grows: with the number of points on a branch, and with the size of
the model.

* ``points``: the pendulum's stick-slip branch in Omega2 from 3 with a small step, capped at
  50, 200 and 800 points: per-point and marginal cost, memory.
* ``elements``: the lumped drill-string (``contin.models.lumped_drillstring``) with
  N = 1, 2, 4, 8, 16 elements (2N states): the time to build the model and the problem, the
  cost per branch point (Omega2 from 3 to the fold) and per fold located (from Omega2 = 3),
  all against N, with the exponent of a least-squares fit ``cost ~ N^a``; the target is
  ``a <= 2`` (no faster than the state dimension squared).  Every N runs with
  ``CONTIN_COMPILE=off`` (CasADi's virtual machine for all, so the sizes compare alike and
  no background compilation runs during the timings), and each is profiled (cProfile):
  kernel evaluations, linear algebra, guess simulation, Python.
"""
from __future__ import annotations

import dataclasses
import os
from typing import Any

import numpy as np

from bench.common import (TARGETS, Context, fit_exponent, fmt_ms, fmt_t, log, once, per_point, repeat,
                          rss_mb, target, timing, traced_peak_mb, warm_up)
from bench.profile import split, split_text

NAME = "scaling"
SCALING_STEP = 0.002                 # max_step of the long branch (stick-slip in Omega2 from 3)
ELEMENTS = (1, 2, 4, 8, 16)
ELEMENTS_QUICK = (1, 2)
START = 3.0                          # Omega2 where every N's branch and fold search start
ELEMENT_MAX_STEP = 0.04              # as the pendulum's branch row


def lumped_integration(N: int):
    """Integration options for the chain's fast internal modes.

    The engine before the model-language change picks macro steps from ``(T/steps) * |f_x|_F
    <= resolution`` with at most 48 steps; the chain's Jacobian norm grows like N^2 * sqrt(N)
    (stiffness over inertia), so N >= 2 needs a looser bound and more steps.  An engine whose
    IntegrationOptions has no ``resolution`` chooses its steps from an error estimate: its
    defaults are used."""
    from contin import IntegrationOptions
    names = {f.name for f in dataclasses.fields(IntegrationOptions)}
    if N == 1 or "resolution" not in names:
        return None
    return IntegrationOptions(steps=24, resolution=50.0, max_steps=2000)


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

def elements(ctx: Context) -> dict[str, Any]:
    from contin import continuation
    from contin.models import lumped_drillstring
    from contin.options import ContinuationOptions
    sizes = ELEMENTS_QUICK if ctx.quick else ELEMENTS
    saved = os.environ.get("CONTIN_COMPILE")
    os.environ["CONTIN_COMPILE"] = "off"
    rows = []
    try:
        for N in sizes:
            log(f"scaling: N = {N}")
            row: dict[str, Any] = {"N": N, "states": 2 * N}
            rows.append(row)
            try:
                integ = lumped_integration(N)
                row["integration"] = None if integ is None else repr(integ)
                row["build_model_s"], m = once(lambda: lumped_drillstring.model(N=N, Omega2=START))
                row["build_problem_s"], _ = once(lambda: continuation.problem(m, "stick-slip", integ))
                row["rss_after_build_mb"] = rss_mb().get("rss_mb")
                opts = ContinuationOptions(max_step=ELEMENT_MAX_STEP)
                call = lambda: continuation.branch(m, "stick-slip", "Omega2", START, 7.0, options=opts,
                                                   integration=integ)
                row["first_branch_s"], b, _ = warm_up(call, True)
                ts, b = repeat(call, 1 if ctx.quick else 3)
                folds = b.special_points("fold")
                row.update({"points": len(b), **timing(ts), "ms_per_point": per_point(ts, len(b)),
                            "newton_per_point": float(np.sum(b.newton_iterations)) / len(b),
                            "fold_omega2": folds[0].value if folds else None, "stop_reason": b.stop_reason})
                fcall = lambda: continuation.locate_fold(m, "Omega2", integration=integ)
                row["first_fold_s"], f = once(fcall)
                fts, f = repeat(fcall, 1 if ctx.quick else 3)
                row.update({"fold_ms": timing(fts)["median_s"] * 1e3, "fold_points": f.index + 1,
                            "fold_value": f.value})
                if not ctx.quick:
                    row["profile_branch"] = split(call)
                    row["profile_fold"] = split(fcall)
                row["tracemalloc_peak_mb"] = traced_peak_mb(call)
                row.update(rss_mb())
            except Exception as e:  # noqa: BLE001 - a size the engine cannot do is a result
                row["error"] = f"{type(e).__name__}: {' '.join(str(e).split())[:240]}"
                log(f"scaling: N = {N} failed: {row['error']}")
    finally:
        if saved is None:
            os.environ.pop("CONTIN_COMPILE", None)
        else:
            os.environ["CONTIN_COMPILE"] = saved
    ok = [r for r in rows if "error" not in r]
    fits = {}
    for key in ("ms_per_point", "fold_ms", "build_problem_s", "first_branch_s"):
        fits[key] = fit_exponent([r["N"] for r in ok], [r[key] for r in ok])
    return {"start": START, "max_step": ELEMENT_MAX_STEP, "CONTIN_COMPILE": "off", "rows": rows,
            "exponents": fits, "sizes_done": [r["N"] for r in ok], "sizes_failed": [r["N"] for r in rows if "error" in r]}


def run(ctx: Context) -> dict[str, Any]:
    return {"points": points(ctx), "elements": elements(ctx)}


def targets(r: dict[str, Any]) -> list[dict[str, Any]]:
    el = r.get("elements", {})
    ex = el.get("exponents", {})
    failed = el.get("sizes_failed") or []
    suffix = f" (N = {', '.join(map(str, el.get('sizes_done', [])))}; failed: {failed})" if failed else ""
    return [target("cost per branch point against N (2N states)" + suffix, ex.get("ms_per_point"), TARGETS["scaling_exponent"],
                   "power", note="scaling"),
            target("cost per fold against N" + suffix, ex.get("fold_ms"), TARGETS["scaling_exponent"], "power",
                   note="scaling")]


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
        L.append(f"(scaling) lumped drill-string, N elements (2N states), Omega2 from {el['start']:g} to the fold, "
                 f"max_step={el['max_step']}, CONTIN_COMPILE=off (virtual machine for every N)")
        L.append(f"{'N':>3} {'states':>6} {'model':>9} {'problem':>9} {'1st branch':>10} {'points':>6} "
                 f"{'per point':>10} {'Newton/pt':>9} {'fold':>9} {'fold pts':>8} {'fold Omega2':>12}")
        for x in el["rows"]:
            if "error" in x:
                L.append(f"{x['N']:>3} {x['states']:>6}  FAILED: {x['error']}")
                continue
            fv = x.get("fold_value")
            L.append(f"{x['N']:>3} {x['states']:>6} {fmt_t(x['build_model_s']):>9} {fmt_t(x['build_problem_s']):>9} "
                     f"{fmt_t(x['first_branch_s']):>10} {x['points']:>6} {fmt_ms(x['ms_per_point']):>10} "
                     f"{x['newton_per_point']:>9.2f} {fmt_ms(x['fold_ms']):>9} {x['fold_points']:>8} "
                     f"{'-' if fv is None else f'{fv:.10f}':>12}")
        ex = el["exponents"]
        fmt_a = lambda a: "-" if a is None else f"{a:.2f}"
        L.append(f"   fit cost ~ N^a: per branch point a = {fmt_a(ex.get('ms_per_point'))}, per fold "
                 f"a = {fmt_a(ex.get('fold_ms'))}, problem build a = {fmt_a(ex.get('build_problem_s'))}, "
                 f"first branch (build + kernels) a = {fmt_a(ex.get('first_branch_s'))}; target a <= 2 "
                 f"(state dimension squared)")
        for x in el["rows"]:
            for what in ("profile_branch", "profile_fold"):
                if what in x:
                    L.append(f"   N={x['N']:<2} {what[8:]:<6} {fmt_t(x[what]['total_s']):>9} under cProfile: "
                             f"{split_text(x[what])}")
    return L
