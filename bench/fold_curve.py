"""(3) The (k2, Omega2) fold curve over k2 in [-0.5, 3] (>= 100 points), against the brentq
fold of the scipy baseline at 50 k2 values, in the same process.  Errors: k2 = 0 against the
closed form, other points against a tight scipy fold (rtol = atol = 1e-12, xtol = 1e-13)."""
from __future__ import annotations

import math
import statistics
from typing import Any

import numpy as np

from bench.baseline import Pendulum
from bench.common import (CURVE_BOUNDS, CURVE_MAX_STEP, CURVE_MIN_POINTS, TARGETS, Context, Table, fmt_e,
                          fmt_ms, fmt_t, fmt_x, per_point, repeat, rss_mb, target, timing, traced_peak_mb,
                          warm_up)

NAME = "fold_curve"


def run(ctx: Context) -> dict[str, Any]:
    from contin import continuation
    from contin.options import ContinuationOptions
    m = ctx.model
    fold = ctx.fold or continuation.locate_fold(m, "Omega2")
    ms = CURVE_MAX_STEP
    tries = []
    for _ in range(8):
        opts = ContinuationOptions(step=min(0.02, ms), max_step=ms)
        call = lambda opts=opts: continuation.fold_curve(m, fold, "k2", bounds=CURVE_BOUNDS, options=opts)
        first, c, waited = warm_up(call, ctx.quick)
        tries.append({"max_step": ms, "points": len(c), "s": first})
        if len(c) >= CURVE_MIN_POINTS:
            break
        ms *= 0.7
    first = tries[0]["s"]
    ctx.curve_max_step = ms
    ts, c = repeat(call, ctx.repeats)
    peak = traced_peak_mb(call)
    n = len(c)
    k2s, oms = c.values("k2"), c.values("Omega2")
    idx = list(range(n)) if not ctx.quick else sorted(set(np.linspace(0, n - 1, 5).astype(int)))
    zero = [i for i in range(n) if abs(k2s[i]) < 1e-14]
    cmp_rows = []
    for i in sorted(set(idx) | set(zero)):
        k2 = float(k2s[i])
        if i in zero:
            ref, kind = ctx.om_star, "closed form"
        else:
            ref, kind = ctx.tight_fold(k2), "scipy tight"
        cmp_rows.append({"k2": k2, "contin": float(oms[i]), "reference": ref, "ref": kind,
                         "error": abs(float(oms[i]) - ref)})
    nz = [r for r in cmp_rows if r["ref"] != "closed form"]
    worst = max(nz, key=lambda r: r["error"]) if nz else None
    cres = {
        "max_step": ms, "tries": tries, "points": n,
        "k2_range": [float(k2s.min()), float(k2s.max())], "stop_reason": c.stop_reason,
        "first_call_s": first, "compile_wait_s": waited, **timing(ts), "ms_per_point": per_point(ts, n),
        "newton_per_point": float(np.sum(c.newton_iterations)) / n,
        "error_k2_0": next((r["error"] for r in cmp_rows if r["ref"] == "closed form"), None),
        "max_error_k2_nonzero": worst["error"] if worst else None,
        "median_error_k2_nonzero": statistics.median(r["error"] for r in nz) if nz else None,
        "worst_k2": worst["k2"] if worst else None, "compared_points": len(cmp_rows),
        "reference_error_at_k2_0": abs(ctx.tight_fold(0.0) - ctx.om_star), "comparison": cmp_rows,
        "tracemalloc_peak_mb": peak, "rss_after": rss_mb(),
    }
    nk = 5 if ctx.quick else 50
    grid = [0.0 if abs(k) < 1e-12 else float(k) for k in np.linspace(*CURVE_BOUNDS, nk)]
    state: dict[str, Any] = {}

    def base():
        p = Pendulum(ctx.values)
        state["p"], state["oms"] = p, [p.fold(k) for k in grid]
    bts, _ = repeat(base, 1 if ctx.quick else 3)
    bpeak = traced_peak_mb(base) if not ctx.quick else None
    berr = []
    for k, om in zip(grid, state["oms"]):
        ref = ctx.om_star if k == 0.0 else ctx.tight_fold(k)
        berr.append({"k2": k, "scipy": om, "reference": ref, "error": abs(om - ref)})
    p = state["p"]
    s = {
        "what": f"brentq fold (as in the fold row) at each of {nk} k2 values in [-0.5, 3]",
        "points": nk, **timing(bts), "ms_per_point": per_point(bts, nk),
        "brentq_iterations_per_point": statistics.mean(p.count.brentq_iterations),
        "rhs_evaluations_per_point": p.count.nfev / nk,
        "max_error": max(r["error"] for r in berr),
        "error_k2_0": next((r["error"] for r in berr if r["k2"] == 0.0), None),
        "tracemalloc_peak_mb": bpeak,
    }
    return {"contin": cres, "scipy": s, "ratio_time_per_point": cres["ms_per_point"] / s["ms_per_point"],
            "speedup_per_point": s["ms_per_point"] / cres["ms_per_point"]}


def targets(r: dict[str, Any]) -> list[dict[str, Any]]:
    return [target("per point on the fold curve (warm)", r["contin"]["ms_per_point"],
                   TARGETS["curve_ms_per_point"], "ms", note="fold_curve")]


def report(r: dict[str, Any]) -> list[str]:
    c, s = r["contin"], r["scipy"]
    T = Table(f"(3) (k2, Omega2) fold curve, k2 in [-0.5, 3]: {c['points']} points (max_step={c['max_step']:.3g}); "
              f"scipy: {s['points']} k2 values")
    T.row("wall, warm median", fmt_t(c["median_s"]), fmt_t(s["median_s"]), "", "", "")
    T.row("cpu, warm median", fmt_t(c.get("cpu_median_s")), fmt_t(s.get("cpu_median_s")), "", "", "")
    T.row("wall, first call in process", fmt_t(c["first_call_s"]), "", "", "", "")
    T.target_row("time per point", fmt_ms(c["ms_per_point"]), fmt_ms(s["ms_per_point"]),
                 fmt_x(r["ratio_time_per_point"]), targets(r)[0])
    T.row("cpu time per point", fmt_t(c.get("cpu_median_s", math.nan) / c["points"]),
          fmt_t(s.get("cpu_median_s", math.nan) / s["points"]), "", "", "")
    T.row("speedup per point (scipy/contin)", f"{fmt_x(r['speedup_per_point'])}x", "", "", "", "")
    T.row("Newton iter. / point (scipy: brentq iter.)", f"{c['newton_per_point']:.2f}",
          f"{s['brentq_iterations_per_point']:.1f}", "", "", "")
    T.row("error at k2 = 0 vs closed form", fmt_e(c["error_k2_0"]), fmt_e(s["error_k2_0"]), "", "", "")
    T.row(f"max error k2 != 0 vs tight ({c['compared_points'] - 1} pts)", fmt_e(c["max_error_k2_nonzero"]),
          fmt_e(s["max_error"]), "", "", "")
    T.row("median error k2 != 0 vs tight", fmt_e(c["median_error_k2_nonzero"]), "", "", "", "")
    T.row("  (tight reference's own error at k2 = 0)", fmt_e(c["reference_error_at_k2_0"]), "", "", "", "")
    T.row("memory: tracemalloc peak", f"{c['tracemalloc_peak_mb']:.2f} MB",
          "-" if s["tracemalloc_peak_mb"] is None else f"{s['tracemalloc_peak_mb']:.2f} MB", "", "", "")
    T.note(f"contin curve: k2 {c['k2_range'][0]:g}..{c['k2_range'][1]:g}, {c['stop_reason']}; "
           f"worst k2 = {c['worst_k2']}")
    T.note(f"scipy: {s['points']} k2 values (50 in a full run, 5 with --quick; "
           f"{s['rhs_evaluations_per_point']:.0f} RHS evaluations per fold)")
    return T.lines
