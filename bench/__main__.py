"""``python -m bench`` (``make bench``): every job of the benchmark in one process and one run.

See :mod:`bench` for what is measured.  The jobs are modules of this package, each with
``run(ctx) -> dict``, ``report(result) -> lines`` and ``targets(result) -> [target]``:
branch, fold, fold_curve, scaling, profile, models (start-up), cold, auto; and ``bench/sweep.py``
when present (a module with ``run()`` -- or ``run(ctx)`` -- returning rows: a list of dicts,
printed as a table and stored under ``"sweep"``).
"""
from __future__ import annotations

import argparse
import importlib
import importlib.util
import inspect
import os
import sys
import time
import traceback
from pathlib import Path
from typing import Any

from bench.common import (BRANCH_RANGE, CURVE_BOUNDS, CURVE_MAX_STEP, RESULTS, Context, _clean, engine_hash,
                          kernel_kinds, log, measured_text, meta, rss_mb, run_child, status, target_text,
                          write_json)

#: job modules, in the order they run (cold start before auto: auto reuses its warm CLI time)
JOBS = ("branch", "fold", "fold_curve", "per_model", "scaling", "profile", "models", "cold", "auto")
SKIPPABLE = {"cold": "--no-cold", "profile": "--no-profile", "auto": "--no-auto", "scaling": "--no-scaling"}

PRIME_CODE = f"""
from contin.models import drillstring
from contin import continuation
from contin.options import ContinuationOptions
m = drillstring.pendulum()
continuation.branch(m, "stick-slip", "Omega2", {BRANCH_RANGE[0]!r}, {BRANCH_RANGE[1]!r})
f = continuation.locate_fold(m, "Omega2")
continuation.fold_curve(m, f, "k2", bounds={CURVE_BOUNDS!r}, options=ContinuationOptions(max_step={CURVE_MAX_STEP!r}))
"""

#: what would close a missed target (the closing note adds the measured profile)
CLOSE = {
    "branch": "the step is one CasADi call already (System.step; compiling it as a whole with the "
              "kernel measured no faster: two kernel evaluations and the solve are the step); per "
              "point left: ~25-40 us of Python per step, the start (guess simulation, Newton); the "
              "point data are computed when first read",
    "fold": "~16 fused steps of ~50 us (10 up to the fold, 6 for the look downwards as far: "
            "nearest-point semantics; the kernel with its Jacobian is ~14 us compiled, 2-3 a step), "
            "the guess simulation ~0.4 ms (14 stepper calls in a Python loop), the located point's "
            "summaries ~0.26 ms (numpy on one row), the dense watch check ~11 us a point",
    "fold_curve": "the same per-step costs as the branch (three Newton iterations a point on the "
                  "first part of the curve)",
    "cold_start": "the floor (Python, numpy, casadi, contin's imports) is most of it; the rest is "
                  "building the problem's expressions (~60-80 ms: the point-data part could be built "
                  "lazily, or the problem's metadata cached beside its libraries)",
    "startup": "see bench/README.md (lean start): what `import contin` pulls in and which imports to defer",
    "scaling": "the fit is set by the N = 1 -> 2 jump: N = 1 is the pendulum, without an "
               "internal mode (12 unrolled steps a segment, a kernel call 15 us, Newton's method), "
               "N = 2 the first composed kernel (104 macro steps, a kernel call 0.34 ms); over "
               "N >= 2 the fold grows as N^1.4.  At N = 16 a fold's 85 chord steps are most of "
               "it: one in four ends on a kernel evaluation (a step costs ~N^2, the flow's "
               "derivative in 2N + 2 directions, and the steps grow ~N with the chain's fastest "
               "internal mode; from N = 8 the kernel runs in parts on two threads), the others "
               "on residuals only (Broyden steps, about half of the fold now); locate's look "
               "downwards, for a nearer fold, is about half of it.  Below N^2 over 1..16 needs "
               "large-N folds about 1.2 times cheaper again, i.e. cheaper residuals: "
               "bench/README.md, sessions 9 and 10",
}


def prime(quick: bool) -> dict[str, Any]:
    """Fill the compiled-function cache (CONTIN_COMPILE=sync in a child) so that the
    in-process runs measure the warm code path, not a cache miss plus background compiles."""
    mode = os.environ.get("CONTIN_COMPILE", "background").strip().lower()
    if mode == "off":
        return {"skipped": "CONTIN_COMPILE=off"}
    try:
        import contin.compiled  # noqa: F401
    except ImportError:
        return {"skipped": "contin has no compiled-function cache"}
    h0 = engine_hash()
    r = run_child([sys.executable, "-c", PRIME_CODE], {**os.environ, "CONTIN_COMPILE": "sync"},
                  timeout=90.0 if quick else 240.0)
    return {"wall_s": r["wall_s"], "rc": r["rc"], "stderr": r["stderr"].strip()[-300:],
            "engine_changed": engine_hash() != h0}


def sweep_module():
    """``bench/sweep.py`` when it exists and has ``run()`` returning rows.  A sweep module
    without ``run()`` is a program of its own (``make bench`` runs ``python -m bench.sweep``
    after this one): it is left to that."""
    if importlib.util.find_spec("bench.sweep") is None:
        return None
    mod = importlib.import_module("bench.sweep")
    if not callable(getattr(mod, "run", None)):
        log("bench/sweep.py has no run(): not included here (make bench runs `python -m bench.sweep`)")
        return None
    return mod


def run_sweep(mod, ctx: Context) -> dict[str, Any]:
    fn = mod.run
    rows = fn(ctx) if len(inspect.signature(fn).parameters) >= 1 else fn()
    return {"rows": list(rows)}


def sweep_report(r: dict[str, Any]) -> list[str]:
    rows = r["rows"]
    L = ["", f"(sweep) bench/sweep.py: {len(rows)} rows"]
    if not rows:
        return L
    cols = list(dict.fromkeys(k for row in rows if isinstance(row, dict) for k in row))

    def cell(v):
        if isinstance(v, float):
            return f"{v:.4g}"
        return str(v)
    widths = {c: max(len(c), *(len(cell(row.get(c, ""))) for row in rows if isinstance(row, dict))) for c in cols}
    L.append("   " + "  ".join(c.rjust(widths[c]) for c in cols))
    for row in rows:
        if isinstance(row, dict):
            L.append("   " + "  ".join(cell(row.get(c, "")).rjust(widths[c]) for c in cols))
        else:
            L.append(f"   {row}")
    return L


def header(res: dict[str, Any]) -> list[str]:
    meta_ = res["meta"]
    L = [f"contin benchmark  {meta_['date']}  {'QUICK ' if meta_['quick'] else ''}"
         f"python {meta_['python']}  casadi {meta_['casadi']}  scipy {meta_['scipy']}  "
         f"cpus {meta_['cpus']}  load {meta_['loadavg_start']}"]
    kinds = meta_.get("kernel_kinds") or {}
    n_ext = sum(v for k, v in kinds.items() if k.lower() != "sxfunction")
    n_vm = kinds.get("SXFunction", 0)
    pr = meta_.get("prime") or {}
    prs = pr.get("skipped") or f"{pr.get('wall_s', 0):.1f} s, rc {pr.get('rc')}"
    L.append(f"git {meta_['git_head']}  engine {meta_['engine_hash_start']}  CONTIN_COMPILE={meta_['CONTIN_COMPILE']}  "
             f"cache {meta_['cache_dir']}  cache priming: {prs}")
    L.append(f"in-process CasADi functions used: {n_ext} compiled, {n_vm} virtual machine (SX)")
    if pr.get("engine_changed"):
        L.append("WARNING: the engine's source changed while the cache was primed: the in-process runs "
                 "may use uncompiled functions (see the line above)")
    if meta_.get("engine_changed_during_run"):
        L.append("WARNING: the engine's source changed during the run (someone is editing contin): the "
                 "in-process numbers are of the version imported at the start, the cold-start ones may be later")
    L.append("warm = median of repeated runs after one untimed run in this process; contin/scipy and "
             "contin/AUTO are ratios measured in this run; errors: k2=0 vs closed form, k2!=0 vs scipy "
             "at rtol=atol=1e-12, xtol=1e-13")
    load = max(meta_["loadavg_start"][0], meta_.get("loadavg_end", [0])[0])
    if load > (meta_["cpus"] or 1):
        L.append(f"WARNING: load average {load:.1f} on {meta_['cpus']} cpus around the run: the machine is "
                 f"busy, wall times may be inflated (compare the cpu rows)")
    return L


def closing(res: dict[str, Any]) -> list[str]:
    L = ["", "issue-11 targets (printed, never asserted):"]
    for t in res["targets"]:
        L.append(f"   {t['name']:<62}{measured_text(t):>14}   target {target_text(t):<10} {status(t['met'])}")
    missed = [t for t in res["targets"] if t["met"] is False]
    unmeasured = [t for t in res["targets"] if t["met"] is None]
    met = [t for t in res["targets"] if t["met"]]
    L.append(f"   met {len(met)}, missed {len(missed)}, not measured {len(unmeasured)}")
    if missed:
        L.append("")
        L.append("closing note: where the missed ones lose their time and what would close them")
        prof = res.get("profile") or {}
        from bench.profile import split_text
        said: set[str] = set()
        for t in missed:
            key = t.get("note") or ""
            text = CLOSE.get(key, "see the section above") if key not in said else "as above"
            said.add(key)
            L.append(f" - {t['name']}: {text}")
            p = prof.get({"branch": "branch", "fold": "branch", "fold_curve": "fold_curve"}.get(key, ""), {})
            if p.get("split"):
                L.append(f"     profile ({'warm branch' if key != 'fold_curve' else 'warm fold curve'}): "
                         f"{split_text(p['split'])}")
    return L


def main(argv: list[str] | None = None) -> int:
    import bench
    ap = argparse.ArgumentParser(prog="python -m bench", description=bench.__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="fast smoke run (fewer repeats and baseline points)")
    ap.add_argument("--out", type=Path, default=None,
                    help="JSON results file (default bench/results/latest.json, quick: bench/results/quick.json)")
    ap.add_argument("--prime", action=argparse.BooleanOptionalAction, default=None,
                    help="fill the compiled-function cache (CONTIN_COMPILE=sync, in a child) before the "
                         "in-process runs (default: on, off with --quick)")
    ap.add_argument("--only", default=None, help=f"comma-separated jobs to run (of {', '.join(JOBS)}, sweep)")
    for job, flag in SKIPPABLE.items():
        ap.add_argument(flag, action="store_true", help=f"skip the {job} job")
    args = ap.parse_args(argv)
    out = args.out or RESULTS / ("quick.json" if args.quick else "latest.json")
    t_start = time.perf_counter()
    res: dict[str, Any] = {"meta": meta(args.quick, out), "failures": []}
    if args.quick and "CONTIN_COMPILE" not in os.environ:
        # a smoke run leaves no background compilations behind (children inherit this)
        os.environ["CONTIN_COMPILE"] = "off"
        res["meta"]["CONTIN_COMPILE"] = "off (set by --quick)"
    do_prime = (not args.quick) if args.prime is None else args.prime
    if do_prime:
        log("priming the compiled-function cache (CONTIN_COMPILE=sync, in a child process)")
        res["meta"]["prime"] = prime(args.quick)
    else:
        res["meta"]["prime"] = {"skipped": "not asked for"}
    log("imports and closed form")
    ctx = Context(args.quick)
    res["meta"]["closed_form"] = {"omega2_fold": ctx.om_star, "slip_time_fold": ctx.t_star}
    only = None if args.only is None else {s.strip() for s in args.only.split(",") if s.strip()}
    jobs = [j for j in JOBS if (only is None or j in only)
            and not getattr(args, SKIPPABLE.get(j, "--none").lstrip("-").replace("-", "_"), False)]
    if args.quick and only is None:
        jobs = [j for j in jobs if j != "profile"]
    sweep = sweep_module() if (only is None or "sweep" in only) else None
    lines: list[str] = []
    res["targets"] = []
    res["sections"] = []
    for job in jobs + (["sweep"] if sweep else []):
        mod = None if job == "sweep" else importlib.import_module(f"bench.{job}")
        name = "sweep" if job == "sweep" else mod.NAME
        log(f"{name} ...")
        t0 = time.perf_counter()
        try:
            r = run_sweep(sweep, ctx) if job == "sweep" else mod.run(ctx)
            res[name] = ctx.results[name] = r
            res["sections"].append(name)
            if job == "sweep":
                lines += sweep_report(r)
            else:
                lines += mod.report(r)
                res["targets"] += mod.targets(r)
        except Exception as e:  # noqa: BLE001 - a failed part must not hide the others
            tb = traceback.format_exc(limit=6)
            res["failures"].append({"section": name, "error": f"{type(e).__name__}: {e}", "traceback": tb})
            log(f"{name} FAILED: {type(e).__name__}: {e}")
        log(f"{name} done in {time.perf_counter() - t0:.1f} s")
    res["meta"]["kernel_kinds"] = kernel_kinds()
    res["meta"]["engine_hash_end"] = engine_hash()
    res["meta"]["engine_changed_during_run"] = res["meta"]["engine_hash_end"] != res["meta"]["engine_hash_start"]
    res["meta"]["loadavg_end"] = [round(x, 2) for x in os.getloadavg()]
    res["meta"]["rss"] = rss_mb()
    res["meta"]["total_s"] = time.perf_counter() - t_start
    text = header(res) + lines
    if res["failures"]:
        text += ["", "FAILED PARTS:"] + [f"   {f['section']}: {f['error']}" for f in res["failures"]]
    text += closing(res)
    text.append(f"total bench time {res['meta']['total_s']:.1f} s; results in {out}")
    write_json(out, _clean(res))
    print("\n".join(text), flush=True)
    return 1 if res["failures"] else 0


if __name__ == "__main__":
    sys.exit(main())
