"""(2) One fold located in Omega2 (``locate_fold`` from the base value 4.6), against brentq on
the first minimum of the bit speed along a scipy-simulated slip arc, in the same process."""
from __future__ import annotations

from typing import Any

from bench.baseline import Pendulum
from bench.common import (TARGETS, Context, Table, fmt_e, fmt_t, fmt_x, once, repeat, rss_mb, target,
                          timing, traced_peak_mb, warm_up)

NAME = "fold"
#: timed calls of the fold (after the untimed first one)
FOLD_REPEATS = 21


def run(ctx: Context) -> dict[str, Any]:
    from contin import continuation
    m = ctx.model
    call = lambda: continuation.locate_fold(m, "Omega2")
    first, f, waited = warm_up(call, ctx.quick)
    # a fold takes ~3 ms: the first calls after the first one are 10-30 % slower (a median
    # of 5 moved by 0.4 ms between runs minutes apart), so the median is over FOLD_REPEATS
    ts, f = repeat(call, ctx.repeats if ctx.quick else max(ctx.repeats, FOLD_REPEATS))
    peak = traced_peak_mb(call)
    ctx.fold = f
    c = {
        "omega2": f.value, "slip_time": f.slip_time, "first_call_s": first, "compile_wait_s": waited,
        **timing(ts), "ms": timing(ts)["median_s"] * 1e3,
        "points_traced": f.index + 1,
        "fold_error": abs(f.value - ctx.om_star), "slip_time_error": abs(f.slip_time - ctx.t_star),
        "tracemalloc_peak_mb": peak, "rss_after": rss_mb(),
    }
    state: dict[str, Any] = {}

    def base():
        p = Pendulum(ctx.values)
        state["p"], state["om"] = p, p.fold(0.0)
    bfirst, _ = once(base)
    bts, _ = repeat(base, ctx.repeats)
    bpeak = traced_peak_mb(base)
    p = state["p"]
    s = {
        "what": "brentq on the first minimum of w along the slip arc (solve_ivp DOP853, "
                "rtol=atol=1e-10, brentq default xtol), bracket Omega2 in [3, 7]",
        "omega2": state["om"], "first_call_s": bfirst, **timing(bts),
        "fold_error": abs(state["om"] - ctx.om_star),
        "brentq_iterations": p.count.brentq_iterations[-1], "ivp_solves": p.count.solves,
        "rhs_evaluations": p.count.nfev, "tracemalloc_peak_mb": bpeak,
    }
    return {"contin": c, "scipy": s, "ratio_time": c["median_s"] / s["median_s"],
            "speedup": s["median_s"] / c["median_s"]}


def targets(r: dict[str, Any]) -> list[dict[str, Any]]:
    return [target("one fold located in process (warm)", r["contin"]["ms"], TARGETS["fold_ms"], "ms",
                   note="fold")]


def report(r: dict[str, Any]) -> list[str]:
    c, s = r["contin"], r["scipy"]
    T = Table(f"(2) fold in Omega2 (locate_fold; contin traces {c['points_traced']} points from 4.6; "
              f"scipy: {s['brentq_iterations']} brentq iterations, {s['ivp_solves']} solve_ivp)")
    T.target_row("wall per fold, warm median", fmt_t(c["median_s"]), fmt_t(s["median_s"]),
                 fmt_x(r["ratio_time"]), targets(r)[0])
    T.row("speedup (scipy/contin)", f"{fmt_x(r['speedup'])}x", "", "", "", "")
    T.row("cpu per fold, warm median", fmt_t(c.get("cpu_median_s")), fmt_t(s.get("cpu_median_s")), "", "", "")
    T.row("wall, first call in process", fmt_t(c["first_call_s"]), fmt_t(s["first_call_s"]), "", "", "")
    T.row("fold error (Omega2) vs closed form", fmt_e(c["fold_error"]), fmt_e(s["fold_error"]), "", "", "")
    T.row("slip-time error at the fold", fmt_e(c["slip_time_error"]), "", "", "", "")
    T.row("memory: tracemalloc peak", f"{c['tracemalloc_peak_mb']:.2f} MB", f"{s['tracemalloc_peak_mb']:.2f} MB",
          "", "", "")
    return T.lines
