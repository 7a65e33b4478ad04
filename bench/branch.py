"""(1) The Omega2 branch of the stick-slip cycle from 3 to the fold, against a plain scipy
baseline (one simulated period at each of contin's points), in the same process."""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from bench.baseline import Pendulum
from bench.common import (BRANCH_MAX_STEP, BRANCH_RANGE, TARGETS, Context, Table, fmt_e, fmt_ms,
                          fmt_t, fmt_x, once, per_point, repeat, rss_mb, target, timing,
                          traced_peak_mb, warm_up)

NAME = "branch"


def run(ctx: Context) -> dict[str, Any]:
    from contin import continuation
    from contin.options import ContinuationOptions
    m = ctx.model
    opts = ContinuationOptions(max_step=BRANCH_MAX_STEP)
    call = lambda: continuation.branch(m, "stick-slip", "Omega2", *BRANCH_RANGE, options=opts)
    rss0 = rss_mb()
    first, b, waited = warm_up(call, ctx.quick)       # the untimed warm-up run
    ts, b = repeat(call, ctx.repeats)
    peak = traced_peak_mb(call)
    n = len(b)
    folds = b.special_points("fold")
    oms = b.values()
    slip = b.summary("time:slip")
    errs = []
    for i, (om, ts_) in enumerate(zip(oms, slip)):
        ref = ctx.t_star if b.labels[i] == "fold" else ctx.cf.slip_time(float(om))
        if ref is not None:
            errs.append(abs(ts_ - ref))
    c = {
        "points": n, "omega2_range": [float(oms.min()), float(oms.max())],
        "stop_reason": b.stop_reason, "first_call_s": first, "compile_wait_s": waited, **timing(ts),
        "ms_per_point": per_point(ts, n),
        "newton_per_point": float(np.sum(b.newton_iterations)) / n,
        "newton_iterations": [int(k) for k in b.newton_iterations],
        "fold_found": bool(folds),
        "fold_omega2": folds[0].value if folds else None,
        "fold_error": abs(folds[0].value - ctx.om_star) if folds else None,
        "fold_slip_time_error": abs(folds[0].slip_time - ctx.t_star) if folds else None,
        "max_slip_time_error": max(errs) if errs else None,
        "tracemalloc_peak_mb": peak, "rss_before": rss0, "rss_after": rss_mb(),
    }
    # scipy: one simulated period at each regular point of contin's branch
    pts = [float(om) for om, lab in zip(oms, b.labels) if lab != "fold"]
    state: dict[str, Any] = {}

    def base():
        p = Pendulum(ctx.values)
        state["p"], state["out"] = p, [p.period(om) for om in pts]
    bfirst, _ = once(base)
    bts, _ = repeat(base, max(1, ctx.repeats - 2))
    bpeak = traced_peak_mb(base)
    berrs, missed = [], 0
    for om, res in zip(pts, state["out"]):
        ref = ctx.cf.slip_time(om)
        if res is None or ref is None:
            missed += 1
        else:
            berrs.append(abs(res[0] - ref))
    s = {
        "points": len(pts), "what": "one stick-slip period per point (solve_ivp DOP853, "
                                    "rtol=atol=1e-10, events), at contin's Omega2 values",
        "first_call_s": bfirst, **timing(bts), "ms_per_point": per_point(bts, len(pts)),
        "rhs_evaluations_per_point": state["p"].count.nfev / max(len(pts), 1),
        "missed_arrivals": missed, "max_slip_time_error": max(berrs) if berrs else None,
        "tracemalloc_peak_mb": bpeak,
    }
    return {"contin": c, "scipy": s, "ratio_time_per_point": c["ms_per_point"] / s["ms_per_point"]}


def targets(r: dict[str, Any]) -> list[dict[str, Any]]:
    c = r["contin"]
    return [target("per point on the Omega2 branch (warm)", c["ms_per_point"], TARGETS["branch_ms_per_point"],
                   "ms", note="branch"),
            target("branch fold error vs closed form", c["fold_error"], TARGETS["fold_error"], "")]


def report(r: dict[str, Any]) -> list[str]:
    c, s = r["contin"], r["scipy"]
    t_pt, t_err = targets(r)
    T = Table(f"(1) stick-slip branch in Omega2 from 3 to the fold: {c['points']} points "
              f"(scipy: {s['points']} periods)")
    T.row("wall, warm median", fmt_t(c["median_s"]), fmt_t(s["median_s"]), "", "", "")
    T.row("cpu, warm median", fmt_t(c.get("cpu_median_s")), fmt_t(s.get("cpu_median_s")), "", "", "")
    T.row("wall, first call in process", fmt_t(c["first_call_s"]), fmt_t(s["first_call_s"]), "", "", "")
    T.target_row("time per point", fmt_ms(c["ms_per_point"]), fmt_ms(s["ms_per_point"]),
                 fmt_x(r["ratio_time_per_point"]), t_pt)
    T.row("cpu time per point", fmt_t(c.get("cpu_median_s", math.nan) / c["points"]),
          fmt_t(s.get("cpu_median_s", math.nan) / s["points"]), "", "", "")
    T.row("Newton iterations / point (scipy: RHS evals)", f"{c['newton_per_point']:.2f}",
          f"{s['rhs_evaluations_per_point']:.0f}", "", "", "")
    T.target_row("fold error (Omega2) vs closed form", fmt_e(c["fold_error"]), "", "", t_err)
    T.row("max slip-time error over points", fmt_e(c["max_slip_time_error"]),
          fmt_e(s["max_slip_time_error"]), "", "", "")
    T.row("memory: tracemalloc peak", f"{c['tracemalloc_peak_mb']:.2f} MB", f"{s['tracemalloc_peak_mb']:.2f} MB",
          "", "", "")
    return T.lines
