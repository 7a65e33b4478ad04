"""``python -m bench``: see :mod:`bench` for what is measured and why."""
from __future__ import annotations

import argparse
import cProfile
import datetime as _dt
import gc
import json
import math
import os
import platform
import pstats
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import traceback
import tracemalloc
from pathlib import Path
from typing import Any, Callable

import numpy as np

from bench.baseline import Pendulum
from bench.closed_form import ClosedForm

ROOT = Path(__file__).resolve().parent.parent
RESULTS = Path(__file__).resolve().parent / "results"

BRANCH_RANGE = (3.0, 7.0)            # Omega2: from 3 up to the fold (the branch ends there)
BRANCH_MAX_STEP = 0.04               # about 90 points, as many as AUTO-07p's branch
CURVE_BOUNDS = (-0.5, 3.0)           # k2
CURVE_MIN_POINTS = 100
CURVE_MAX_STEP = 0.05                # first try; shrunk until the curve has >= CURVE_MIN_POINTS
SCALING_STEP = 0.002                 # max_step of the long branch (stick-slip in Omega2 from 3)
TIGHT = dict(rtol=1e-12, atol=1e-12)
TIGHT_XTOL = 1e-13

TARGETS = {
    "branch_ms_per_point": 0.3,      # warm, Omega2 branch of the stick-slip cycle
    "fold_error": 1e-9,              # the branch's fold against the closed form
    "curve_ms_per_point": 1.0,       # warm, (k2, Omega2) fold curve
    "speedup_per_fold": 1000.0,      # scipy time per fold located / contin time
    "cold_empty_s": 2.0,
    "cold_warm_s": 1.0,
}

FALLBACK_CODE = ("from contin.models import drillstring; from contin import continuation; "
                 "print(continuation.locate_fold(drillstring.pendulum(), 'Omega2').value)")


def log(msg: str) -> None:
    print(f"[bench] {msg}", file=sys.stderr, flush=True)


# ---------------------------------------------------------------------- measuring
class Runs(list):
    """Wall times (s) of repeated runs; ``cpu`` holds this process's CPU time of each."""

    def __init__(self) -> None:
        super().__init__()
        self.cpu: list[float] = []


def once(fn: Callable[[], Any]) -> tuple[float, Any]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def repeat(fn: Callable[[], Any], n: int) -> tuple[Runs, Any]:
    ts, out = Runs(), None
    for _ in range(n):
        c0 = time.process_time()
        t, out = once(fn)
        ts.cpu.append(time.process_time() - c0)
        ts.append(t)
    return ts, out


def timing(ts: list[float]) -> dict[str, Any]:
    d = {"median_s": statistics.median(ts), "min_s": min(ts), "runs_s": list(ts), "runs": len(ts)}
    cpu = getattr(ts, "cpu", None)
    if cpu:
        d["cpu_median_s"] = statistics.median(cpu)
    return d


def traced_peak_mb(fn: Callable[[], Any]) -> float:
    """Peak of Python-level allocations during one call (tracemalloc; CasADi's C++ heap is not seen)."""
    gc.collect()
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        fn()
        return tracemalloc.get_traced_memory()[1] / 2 ** 20
    finally:
        tracemalloc.stop()


def rss_mb() -> dict[str, float]:
    """Current and peak resident set size of this process (MB)."""
    out = {}
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(("VmRSS:", "VmHWM:")):
                k, v = line.split(":")
                out["rss_mb" if k == "VmRSS" else "rss_peak_mb"] = int(v.split()[0]) / 1024
    except OSError:
        import resource
        out["rss_peak_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return out


def per_point(ts: list[float], n: int) -> float:
    return statistics.median(ts) / max(n, 1) * 1e3


def kernel_kinds() -> dict[str, int]:
    """Which kind of CasADi function the in-process problems evaluate (compiled or VM)."""
    from contin import continuation
    kinds: dict[str, int] = {}
    for prob in list(getattr(continuation, "_PROBLEMS", {}).values()):
        fns = list(getattr(prob, "_kernels", {}).values())
        if getattr(prob, "_point_fn", None) is not None:
            fns.append(prob._point_fn)
        for f in fns:
            try:
                k = f.class_name()
            except Exception:  # noqa: BLE001 - diagnostics only
                k = type(f).__name__
            kinds[k] = kinds.get(k, 0) + 1
    return kinds


def engine_hash() -> str:
    """Hash of the engine's source (contin/ and models/), to notice edits during a run."""
    import hashlib
    h = hashlib.sha256()
    for sub in ("contin", "models"):
        for f in sorted((ROOT / sub).rglob("*.py")):
            try:
                h.update(str(f.relative_to(ROOT)).encode() + b"\0" + f.read_bytes())
            except OSError:
                pass
    return h.hexdigest()[:12]


def _cache_locks() -> set[Path]:
    """Live compile locks in the in-process cache folder (empty when nothing is compiled)."""
    if os.environ.get("CONTIN_COMPILE", "background").strip().lower() == "off":
        return set()
    try:
        from contin import compiled
    except ImportError:
        return set()
    return set(live_locks(compiled.cache_dir()))


def warm_up(fn: Callable[[], Any], quick: bool) -> tuple[float, Any, float]:
    """The untimed first run; then wait until the compilations it started (background
    ``gcc``, only those: the cache folder may be shared) are done, so that they do not
    share the cpus with the timed runs.  Returns (time of the run, its result, wait)."""
    before = _cache_locks()
    first, out = once(fn)
    mine = _cache_locks() - before
    t0 = time.perf_counter()
    while mine and not quick and time.perf_counter() - t0 < 90.0:
        time.sleep(0.25)
        mine = {f for f in mine if f.exists()}
    return first, out, time.perf_counter() - t0


# ---------------------------------------------------------------------- context
class Context:
    def __init__(self, quick: bool) -> None:
        from contin.models import drillstring
        self.quick = quick
        self.repeats = 2 if quick else 5
        self.model = drillstring.pendulum()           # printed convention, base values
        self.values = dict(self.model.values)
        self.cf = ClosedForm.from_values(self.values)
        self.om_star, self.t_star = self.cf.fold()
        self.fold = None                              # from the fold section
        self.tight = Pendulum(self.values, **TIGHT)
        self._tight_cache: dict[float, float] = {}

    def tight_fold(self, k2: float) -> float:
        if k2 not in self._tight_cache:
            self._tight_cache[k2] = self.tight.fold(k2, xtol=TIGHT_XTOL)
        return self._tight_cache[k2]


# ---------------------------------------------------------------------- sections
def sec_branch(ctx: Context) -> dict[str, Any]:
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
        if b.labels[i] == "fold":
            ref = ctx.t_star
        else:
            ref = ctx.cf.slip_time(float(om))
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


def sec_fold(ctx: Context) -> dict[str, Any]:
    from contin import continuation
    m = ctx.model
    call = lambda: continuation.locate_fold(m, "Omega2")
    first, f, waited = warm_up(call, ctx.quick)
    ts, f = repeat(call, ctx.repeats)
    peak = traced_peak_mb(call)
    ctx.fold = f
    c = {
        "omega2": f.value, "slip_time": f.slip_time, "first_call_s": first, "compile_wait_s": waited,
        **timing(ts),
        "points_traced": f.index + 1,
        "newton_per_point": None,    # a SpecialPoint carries no iteration counts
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


def sec_curve(ctx: Context) -> dict[str, Any]:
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
    # errors: k2 = 0 against the closed form, other points against the tight scipy fold at their k2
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
    ref_err0 = abs(ctx.tight_fold(0.0) - ctx.om_star)
    cres = {
        "max_step": ms, "tries": tries, "points": n,
        "k2_range": [float(k2s.min()), float(k2s.max())], "stop_reason": c.stop_reason,
        "first_call_s": first, "compile_wait_s": waited, **timing(ts), "ms_per_point": per_point(ts, n),
        "newton_per_point": float(np.sum(c.newton_iterations)) / n,
        "error_k2_0": next((r["error"] for r in cmp_rows if r["ref"] == "closed form"), None),
        "max_error_k2_nonzero": worst["error"] if worst else None,
        "median_error_k2_nonzero": statistics.median(r["error"] for r in nz) if nz else None,
        "worst_k2": worst["k2"] if worst else None, "compared_points": len(cmp_rows),
        "reference_error_at_k2_0": ref_err0, "comparison": cmp_rows,
        "tracemalloc_peak_mb": peak, "rss_after": rss_mb(),
    }
    # scipy: brentq fold at each of nk k2 values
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


def sec_scaling(ctx: Context) -> dict[str, Any]:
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


# ---------------------------------------------------------------------- cold start
def contin_script() -> str | None:
    cand = Path(sys.executable).with_name("contin")
    if cand.exists() and os.access(cand, os.X_OK):
        return str(cand)
    return shutil.which("contin")


def run_child(cmd: list[str], env: dict[str, str], timeout: float = 120.0) -> dict[str, Any]:
    """Run ``cmd`` once; wall time, exit code, output, peak RSS of the child (os.wait4)."""
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        p = subprocess.Popen(cmd, stdout=out, stderr=err, stdin=subprocess.DEVNULL, env=env, cwd=ROOT)
        deadline = t0 + timeout
        status, ru = None, None
        while True:
            pid, status, ru = os.wait4(p.pid, os.WNOHANG)
            if pid:
                break
            if time.perf_counter() > deadline:
                p.kill()
                pid, status, ru = os.wait4(p.pid, 0)
                break
            time.sleep(0.002)
        wall = time.perf_counter() - t0
        p.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        return {"wall_s": wall, "rc": p.returncode, "stdout": out.read().decode(errors="replace"),
                "stderr": err.read().decode(errors="replace")[-2000:], "rss_peak_mb": ru.ru_maxrss / 1024,
                "cpu_s": ru.ru_utime + ru.ru_stime}


def cache_state(d: Path) -> dict[str, Any]:
    files = [f for f in d.iterdir()] if d.exists() else []
    return {"files": len(files), "so": sum(f.suffix == ".so" for f in files),
            "locks": len(live_locks(d)),
            "bytes": sum(f.stat().st_size for f in files if f.is_file())}


def live_locks(d: Path, stale: float = 600.0) -> list[Path]:
    """Lock files of compilations in progress (contin breaks locks older than 10 minutes)."""
    out = []
    try:
        for f in d.iterdir():
            if f.name.endswith(".lock"):
                try:
                    if time.time() - f.stat().st_mtime < stale:
                        out.append(f)
                except FileNotFoundError:
                    pass
    except FileNotFoundError:
        pass
    return out


def wait_for_compiles(d: Path, timeout: float) -> tuple[float, bool]:
    """Wait until the cache folder holds no live lock file (no compilation in progress)."""
    t0 = time.perf_counter()
    while True:
        if not live_locks(d):
            return time.perf_counter() - t0, True
        if time.perf_counter() - t0 >= timeout:
            return time.perf_counter() - t0, False
        time.sleep(0.25)


def parse_value(how: str, stdout: str) -> float | None:
    try:
        if how == "cli":
            return float(json.loads(stdout)["value"])
        return float(stdout.strip().splitlines()[-1])
    except (ValueError, KeyError, IndexError, TypeError):
        return None


def sec_cold(ctx: Context) -> dict[str, Any]:
    n_pairs = 1 if ctx.quick else 3     # empty-cache runs: n_pairs, warm runs: n_pairs
    compile_timeout = 30.0 if ctx.quick else 180.0
    script = contin_script()
    notes = []
    if script:
        how, cmd = "cli", [script, "fold", "drillstring", "--param", "Omega2", "--json"]
    else:
        how, cmd = "fallback", [sys.executable, "-c", FALLBACK_CODE]
        notes.append("the `contin` script is missing: timed `python -c \"...locate_fold(...)\"` instead")
    base_env = dict(os.environ)
    if base_env.get("CONTIN_COMPILE", "").strip().lower() == "off":
        notes.append("CONTIN_COMPILE=off: nothing is compiled, so 'empty' and 'warm' run the same code")
    tmp_dirs: list[Path] = []

    def fresh() -> Path:
        d = Path(tempfile.mkdtemp(prefix="contin-bench-cache-"))
        tmp_dirs.append(d)
        return d

    empty, warm, floor = [], [], []
    floor_cmd = [sys.executable, "-c", "import contin.continuation, contin.models.drillstring"]

    def run_empty() -> dict[str, Any]:
        nonlocal how, cmd
        d = fresh()
        r = run_child(cmd, {**base_env, "CONTIN_CACHE_DIR": str(d)})
        if how == "cli" and not empty and (r["rc"] != 0 or parse_value("cli", r["stdout"]) is None):
            notes.append(f"`contin fold` failed (rc={r['rc']}: {r['stderr'].strip()[-300:]}); "
                         f"timed `python -c \"...locate_fold(...)\"` instead")
            how, cmd = "fallback", [sys.executable, "-c", FALLBACK_CODE]
            r = run_child(cmd, {**base_env, "CONTIN_CACHE_DIR": str(d)})
        # let its background compilation finish before anything else is timed
        waited, done = wait_for_compiles(d, compile_timeout)
        r.update({"value": parse_value(how, r["stdout"]), "compile_wait_s": waited,
                  "compiles_finished": done, "cache": cache_state(d), "dir": d})
        empty.append(r)
        return r

    try:
        first = run_empty()
        warm_dir = first["dir"]
        if not first["compiles_finished"]:
            notes.append(f"background compilation not finished after {compile_timeout:.0f} s: "
                         "the 'warm' cache is incomplete")
        env = {**base_env, "CONTIN_CACHE_DIR": str(warm_dir)}
        # background mode compiles one function per process: rerun (untimed) until a run
        # adds nothing to the cache, so that 'warm' means every function is compiled
        untimed, rounds = [], 0
        while True:
            before = cache_state(warm_dir)["so"]
            untimed.append(run_child(cmd, env)["wall_s"])
            rounds += 1
            wait_for_compiles(warm_dir, compile_timeout)
            if cache_state(warm_dir)["so"] == before or rounds >= 8:
                break
        if rounds >= 8:
            notes.append("the warm cache still grew after 8 untimed runs")
        # then empty, warm and import-only runs interleaved, so that a change of the machine's
        # load during the section does not favour one of them
        for i in range(n_pairs):
            if i:
                r = run_empty()
                if r["compiles_finished"]:
                    shutil.rmtree(r["dir"], ignore_errors=True)
            r = run_child(cmd, env)
            r["value"] = parse_value(how, r["stdout"])
            warm.append(r)
            floor.append(run_child(floor_cmd, env)["wall_s"])
        warm_state = cache_state(warm_dir)
    finally:
        for d in tmp_dirs:
            if not d.exists():
                continue
            if wait_for_compiles(d, compile_timeout)[1]:
                shutil.rmtree(d, ignore_errors=True)
            else:
                notes.append(f"left {d} in place (a compilation was still running)")

    def summary(rs: list[dict[str, Any]]) -> dict[str, Any]:
        ok = [r for r in rs if r["rc"] == 0]
        vals = [r["value"] for r in ok if r.get("value") is not None]
        return {"runs": len(rs), "ok": len(ok), "median_s": statistics.median(r["wall_s"] for r in rs),
                "cpu_median_s": statistics.median(r["cpu_s"] for r in rs),
                "runs_s": [r["wall_s"] for r in rs],
                "rss_peak_mb": max(r["rss_peak_mb"] for r in rs),
                "fold_error": max(abs(v - ctx.om_star) for v in vals) if vals else None,
                "rc": sorted({r["rc"] for r in rs}),
                "stderr": next((r["stderr"].strip()[-300:] for r in rs if r["rc"] != 0), "")}
    return {
        "how": how, "command": " ".join(cmd if how == "cli" else [Path(cmd[0]).name, "-c", "'...'"]),
        "notes": notes, "CONTIN_COMPILE": base_env.get("CONTIN_COMPILE", "(unset: background)"),
        "empty": {**summary(empty), "compile_wait_s": [r["compile_wait_s"] for r in empty],
                  "compiles_finished": all(r["compiles_finished"] for r in empty),
                  "cache_after": empty[0]["cache"]},
        "warm": {**summary(warm), "untimed_runs_s": untimed, "cache": warm_state},
        "import_floor_s": statistics.median(floor),
    }


# ---------------------------------------------------------------------- priming and profile
PRIME_CODE = f"""
from contin.models import drillstring
from contin import continuation
from contin.options import ContinuationOptions
m = drillstring.pendulum()
continuation.branch(m, "stick-slip", "Omega2", {BRANCH_RANGE[0]!r}, {BRANCH_RANGE[1]!r})
f = continuation.locate_fold(m, "Omega2")
continuation.fold_curve(m, f, "k2", bounds={CURVE_BOUNDS!r}, options=ContinuationOptions(max_step={CURVE_MAX_STEP!r}))
"""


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


def profile(ctx: Context) -> dict[str, Any]:
    from contin import continuation
    from contin.options import ContinuationOptions
    m = ctx.model
    fold = ctx.fold or continuation.locate_fold(m, "Omega2")
    curve_step = getattr(ctx, "curve_max_step", CURVE_MAX_STEP)
    jobs = {
        "branch": lambda: continuation.branch(m, "stick-slip", "Omega2", *BRANCH_RANGE),
        "fold_curve": lambda: continuation.fold_curve(
            m, fold, "k2", bounds=CURVE_BOUNDS,
            options=ContinuationOptions(step=min(0.02, curve_step), max_step=curve_step)),
    }
    out = {}
    for name, job in jobs.items():
        job()                                        # warm
        pr = cProfile.Profile()
        pr.enable()
        job()
        pr.disable()
        st = pstats.Stats(pr)
        total = st.total_tt
        rows = sorted(st.stats.items(), key=lambda kv: kv[1][2], reverse=True)[:12]
        ours = [kv for kv in st.stats.items() if _ours(kv[0][0])]
        cum = sorted(ours, key=lambda kv: kv[1][3], reverse=True)[:14]
        out[name] = {"total_s": total, "top": [
            {"function": _fname(k), "ncalls": v[1], "tottime_s": v[2], "cumtime_s": v[3],
             "share": v[2] / total if total else None} for k, v in rows],
            "contin_cumulative": [
            {"function": _fname(k), "ncalls": v[1], "tottime_s": v[2], "cumtime_s": v[3],
             "share": v[3] / total if total else None} for k, v in cum]}
    return out


def _ours(file: str) -> bool:
    try:
        rel = Path(file).resolve().relative_to(ROOT)
    except (ValueError, OSError):
        return False
    return rel.parts[0] in ("contin", "models")


def _fname(key: tuple[str, int, str]) -> str:
    file, line, name = key
    if file == "~":
        return name
    p = file
    for marker in ("site-packages/",):
        if marker in p:
            p = p.split(marker, 1)[1]
    try:
        p = str(Path(file).resolve().relative_to(ROOT))
    except ValueError:
        pass
    return f"{p}:{line}({name})"


# ---------------------------------------------------------------------- report
def fmt_t(s: float | None) -> str:
    if s is None:
        return "-"
    if s < 1e-3:
        return f"{s * 1e6:.0f} us"
    if s < 1:
        return f"{s * 1e3:.3g} ms"
    return f"{s:.3g} s"


def fmt_ms(ms: float | None) -> str:
    return "-" if ms is None else fmt_t(ms / 1e3)


def fmt_e(e: float | None) -> str:
    return "-" if e is None else f"{e:.1e}"


def fmt_x(x: float | None) -> str:
    return "-" if x is None else (f"{x:.3g}" if x < 1000 else f"{x:,.0f}")


def status(ok: bool | None) -> str:
    return "" if ok is None else ("ok" if ok else "MISSED")


def targets(res: dict[str, Any]) -> list[dict[str, Any]]:
    t = []

    def add(name, measured, target, unit, ok):
        t.append({"name": name, "measured": measured, "target": target, "unit": unit,
                  "met": None if measured is None else bool(ok(measured, target))})
    le, ge = (lambda a, b: a <= b), (lambda a, b: a >= b)
    b = res.get("branch", {}).get("contin", {})
    add("branch time per point (warm)", b.get("ms_per_point"), TARGETS["branch_ms_per_point"], "ms", le)
    add("branch fold error vs closed form", b.get("fold_error"), TARGETS["fold_error"], "", le)
    c = res.get("fold_curve", {}).get("contin", {})
    add("fold curve time per point (warm)", c.get("ms_per_point"), TARGETS["curve_ms_per_point"], "ms", le)
    add("speedup per fold located (locate_fold)", res.get("fold", {}).get("speedup"),
        TARGETS["speedup_per_fold"], "x", ge)
    add("speedup per fold located (fold-curve point)", res.get("fold_curve", {}).get("speedup_per_point"),
        TARGETS["speedup_per_fold"], "x", ge)
    cs = res.get("cold_start", {})
    add("cold start, empty cache", cs.get("empty", {}).get("median_s"), TARGETS["cold_empty_s"], "s", le)
    add("cold start, warm cache", cs.get("warm", {}).get("median_s"), TARGETS["cold_warm_s"], "s", le)
    return t


def table(res: dict[str, Any]) -> str:
    L: list[str] = []
    W = (44, 14, 14, 12, 14, 7)

    def row(*cells):
        L.append("  ".join(str(c).ljust(w) if i == 0 else str(c).rjust(w)
                           for i, (c, w) in enumerate(zip(cells, W))).rstrip())

    def head(title):
        L.append("")
        L.append(title)
        row("", "contin", "scipy", "contin/scipy", "target", "")
        L.append("-" * (sum(W) + 2 * (len(W) - 1)))

    meta = res["meta"]
    L.append(f"contin benchmark  {meta['date']}  {'QUICK ' if meta['quick'] else ''}"
             f"python {meta['python']}  casadi {meta['casadi']}  scipy {meta['scipy']}  "
             f"cpus {meta['cpus']}  load {meta['loadavg_start']}")
    kinds = meta.get("kernel_kinds") or {}
    n_ext = sum(v for k, v in kinds.items() if k.lower() != "sxfunction")
    n_vm = kinds.get("SXFunction", 0)
    pr = meta.get("prime") or {}
    prs = pr.get("skipped") or f"{pr.get('wall_s', 0):.1f} s, rc {pr.get('rc')}"
    L.append(f"git {meta['git_head']}  engine {meta['engine_hash_start']}  CONTIN_COMPILE={meta['CONTIN_COMPILE']}  "
             f"cache {meta['cache_dir']}  cache priming: {prs}")
    L.append(f"in-process CasADi functions used: {n_ext} compiled, {n_vm} virtual machine (SX)")
    if pr.get("engine_changed"):
        L.append("WARNING: the engine's source changed while the cache was primed: the in-process runs "
                 "may use uncompiled functions (see the line above)")
    if meta.get("engine_changed_during_run"):
        L.append("WARNING: the engine's source changed during the run (someone is editing contin): the "
                 "in-process numbers are of the version imported at the start, the cold-start ones may be later")
    L.append("warm = median of repeated runs after one untimed run in this process; "
             "errors: k2=0 vs closed form, k2!=0 vs scipy at rtol=atol=1e-12, xtol=1e-13")
    load = max(meta["loadavg_start"][0], meta.get("loadavg_end", [0])[0])
    if load > (meta["cpus"] or 1):
        L.append(f"WARNING: load average {load:.1f} on {meta['cpus']} cpus around the run: the machine is "
                 f"busy, wall times may be inflated (compare the cpu rows)")

    if "branch" in res:
        b, c, s = res["branch"], res["branch"]["contin"], res["branch"]["scipy"]
        head(f"(1) stick-slip branch in Omega2 from 3 to the fold: {c['points']} points "
             f"(scipy: {s['points']} periods)")
        row("wall, warm median", fmt_t(c["median_s"]), fmt_t(s["median_s"]), "", "", "")
        row("cpu, warm median", fmt_t(c.get("cpu_median_s")), fmt_t(s.get("cpu_median_s")), "", "", "")
        row("wall, first call in process", fmt_t(c["first_call_s"]), fmt_t(s["first_call_s"]), "", "", "")
        row("time per point", fmt_ms(c["ms_per_point"]), fmt_ms(s["ms_per_point"]),
            fmt_x(b["ratio_time_per_point"]), "<= 0.3 ms", status(c["ms_per_point"] <= 0.3))
        row("cpu time per point", fmt_t(c.get("cpu_median_s", math.nan) / c["points"]),
            fmt_t(s.get("cpu_median_s", math.nan) / s["points"]), "", "", "")
        row("Newton iterations / point (scipy: RHS evals)", f"{c['newton_per_point']:.2f}",
            f"{s['rhs_evaluations_per_point']:.0f}", "", "", "")
        ok = c["fold_error"] is not None and c["fold_error"] <= TARGETS["fold_error"]
        row("fold error (Omega2) vs closed form", fmt_e(c["fold_error"]), "", "", "<= 1e-9", status(ok))
        row("max slip-time error over points", fmt_e(c["max_slip_time_error"]),
            fmt_e(s["max_slip_time_error"]), "", "", "")
        row("memory: tracemalloc peak", f"{c['tracemalloc_peak_mb']:.2f} MB", f"{s['tracemalloc_peak_mb']:.2f} MB",
            "", "", "")
    if "fold" in res:
        f, c, s = res["fold"], res["fold"]["contin"], res["fold"]["scipy"]
        head(f"(2) fold in Omega2 (locate_fold; contin traces {c['points_traced']} points from 4.6; "
             f"scipy: {s['brentq_iterations']} brentq iterations, {s['ivp_solves']} solve_ivp)")
        row("wall per fold, warm median", fmt_t(c["median_s"]), fmt_t(s["median_s"]), fmt_x(f["ratio_time"]),
            ">= 1000x", status(f["speedup"] >= TARGETS["speedup_per_fold"]))
        row("speedup (scipy/contin)", f"{fmt_x(f['speedup'])}x", "", "", "", "")
        row("cpu per fold, warm median", fmt_t(c.get("cpu_median_s")), fmt_t(s.get("cpu_median_s")), "", "", "")
        row("wall, first call in process", fmt_t(c["first_call_s"]), fmt_t(s["first_call_s"]), "", "", "")
        row("fold error (Omega2) vs closed form", fmt_e(c["fold_error"]), fmt_e(s["fold_error"]), "", "", "")
        row("slip-time error at the fold", fmt_e(c["slip_time_error"]), "", "", "", "")
        row("memory: tracemalloc peak", f"{c['tracemalloc_peak_mb']:.2f} MB", f"{s['tracemalloc_peak_mb']:.2f} MB",
            "", "", "")
    if "fold_curve" in res:
        f, c, s = res["fold_curve"], res["fold_curve"]["contin"], res["fold_curve"]["scipy"]
        head(f"(3) (k2, Omega2) fold curve, k2 in [-0.5, 3]: {c['points']} points (max_step={c['max_step']:.3g}); "
             f"scipy: {s['points']} k2 values")
        row("wall, warm median", fmt_t(c["median_s"]), fmt_t(s["median_s"]), "", "", "")
        row("cpu, warm median", fmt_t(c.get("cpu_median_s")), fmt_t(s.get("cpu_median_s")), "", "", "")
        row("wall, first call in process", fmt_t(c["first_call_s"]), "", "", "", "")
        row("time per point", fmt_ms(c["ms_per_point"]), fmt_ms(s["ms_per_point"]),
            fmt_x(f["ratio_time_per_point"]), "<= 1 ms", status(c["ms_per_point"] <= 1.0))
        row("cpu time per point", fmt_t(c.get("cpu_median_s", math.nan) / c["points"]),
            fmt_t(s.get("cpu_median_s", math.nan) / s["points"]), "", "", "")
        row("speedup per point (scipy/contin)", f"{fmt_x(f['speedup_per_point'])}x", "", "", ">= 1000x",
            status(f["speedup_per_point"] >= 1000))
        row("Newton iter. / point (scipy: brentq iter.)", f"{c['newton_per_point']:.2f}",
            f"{s['brentq_iterations_per_point']:.1f}", "", "", "")
        row("error at k2 = 0 vs closed form", fmt_e(c["error_k2_0"]), fmt_e(s["error_k2_0"]), "", "", "")
        row(f"max error k2 != 0 vs tight ({c['compared_points'] - 1} pts)", fmt_e(c["max_error_k2_nonzero"]),
            fmt_e(s["max_error"]), "", "", "")
        row("median error k2 != 0 vs tight", fmt_e(c["median_error_k2_nonzero"]), "", "", "", "")
        row("  (tight reference's own error at k2 = 0)", fmt_e(c["reference_error_at_k2_0"]), "", "", "", "")
        row("memory: tracemalloc peak", f"{c['tracemalloc_peak_mb']:.2f} MB",
            "-" if s["tracemalloc_peak_mb"] is None else f"{s['tracemalloc_peak_mb']:.2f} MB", "", "", "")
        L.append(f"   contin curve: k2 {c['k2_range'][0]:g}..{c['k2_range'][1]:g}, {c['stop_reason']}; "
                 f"worst k2 = {c['worst_k2']}")
        L.append(f"   scipy: {s['points']} k2 values (50 in a full run, {5} with --quick, to keep the bench short; "
                 f"{s['rhs_evaluations_per_point']:.0f} RHS evaluations per fold)")
    if "scaling" in res:
        sc = res["scaling"]
        L.append("")
        L.append(f"(scaling) stick-slip branch in Omega2 from 3, max_step={sc['max_step']}, capped by max_points")
        L.append(f"{'max_points':>10} {'points':>7} {'Omega2 end':>11} {'wall warm':>11} {'per point':>10} "
                 f"{'marginal':>9} {'Newton/pt':>9} {'tracemalloc':>12} {'RSS':>9}")
        for r in sc["rows"]:
            L.append(f"{r['max_points']:>10} {r['points']:>7} {r['omega2_end']:>11.5f} {fmt_t(r['median_s']):>11} "
                     f"{fmt_ms(r['ms_per_point']):>10} {fmt_ms(r.get('marginal_ms_per_point')):>9} "
                     f"{r['newton_per_point']:>9.2f} "
                     f"{r['tracemalloc_peak_mb']:>9.2f} MB {r.get('rss_mb', float('nan')):>6.0f} MB")
        L.append(f"   per-point cost at {sc['rows'][-1]['max_points']} / at {sc['rows'][0]['max_points']} "
                 f"points: {sc['per_point_ratio_last_first']:.2f} (1 = linear; marginal = extra time per extra point)")
    if "cold_start" in res:
        cs = res["cold_start"]
        L.append("")
        L.append(f"(5) cold start: fresh process `{cs['command']}` ({cs['how']}), CONTIN_COMPILE={cs['CONTIN_COMPILE']}")
        for note in cs["notes"]:
            L.append(f"   NOTE: {note}")
        e, w = cs["empty"], cs["warm"]
        L.append(f"{'':<22}{'median':>10}{'cpu':>10}{'runs':>6}{'ok':>4}{'peak RSS':>11}{'fold err':>10}{'target':>9}")
        L.append(f"{'empty cache':<22}{fmt_t(e['median_s']):>10}{fmt_t(e['cpu_median_s']):>10}{e['runs']:>6}{e['ok']:>4}"
                 f"{e['rss_peak_mb']:>8.0f} MB{fmt_e(e['fold_error']):>10}{'< 2 s':>9}  "
                 f"{status(e['median_s'] < TARGETS['cold_empty_s'])}")
        L.append(f"{'warm cache':<22}{fmt_t(w['median_s']):>10}{fmt_t(w['cpu_median_s']):>10}{w['runs']:>6}{w['ok']:>4}"
                 f"{w['rss_peak_mb']:>8.0f} MB{fmt_e(w['fold_error']):>10}{'< 1 s':>9}  "
                 f"{status(w['median_s'] < TARGETS['cold_warm_s'])}")
        L.append(f"   background compile after an empty-cache run: {', '.join(fmt_t(x) for x in e['compile_wait_s'])}"
                 f" (finished: {e['compiles_finished']}); cache then: {e['cache_after']['so']} .so, "
                 f"{e['cache_after']['bytes'] / 2**20:.1f} MB")
        L.append(f"   warm cache: {len(w['untimed_runs_s'])} untimed run(s) "
                 f"({', '.join(fmt_t(x) for x in w['untimed_runs_s'])}) until nothing new was compiled; "
                 f"{w['cache']['so']} .so, {w['cache']['bytes'] / 2**20:.1f} MB")
        L.append(f"   floor: `python -c 'import contin.continuation, contin.models.drillstring'` "
                 f"{fmt_t(cs['import_floor_s'])}")
        for k in ("empty", "warm"):
            if cs[k]["stderr"]:
                L.append(f"   {k} stderr: {cs[k]['stderr']}")
    if "profile" in res:
        for name, p in res["profile"].items():
            L.append("")
            L.append(f"(profile) warm {name}: {fmt_t(p['total_s'])} under cProfile, top by own time")
            for r in p["top"][:10]:
                L.append(f"   {r['tottime_s'] * 1e3:8.1f} ms {100 * r['share']:5.1f}%  "
                         f"{r['ncalls']:>7}  {r['function']}")
            L.append(f"   contin's own functions by cumulative time (where the time goes):")
            for r in p["contin_cumulative"][:12]:
                L.append(f"   {r['cumtime_s'] * 1e3:8.1f} ms {100 * r['share']:5.1f}%  "
                         f"{r['ncalls']:>7}  {r['function']}")
    if res["failures"]:
        L.append("")
        L.append("FAILED PARTS:")
        for f in res["failures"]:
            L.append(f"   {f['section']}: {f['error']}")
    L.append("")
    L.append("targets (printed, not asserted):")
    for t in res["targets"]:
        v = t["measured"]
        vs = "-" if v is None else (fmt_e(v) if t["unit"] == "" else
                                   (f"{fmt_x(v)}x" if t["unit"] == "x" else f"{v:.3g} {t['unit']}"))
        tg = fmt_e(t["target"]) if t["unit"] == "" else f"{t['target']:g} {t['unit']}"
        L.append(f"   {t['name']:<46}{vs:>14}   target {'>=' if t['unit'] == 'x' else '<='} {tg:<10}"
                 f" {status(t['met'])}")
    L.append(f"total bench time {res['meta']['total_s']:.1f} s; results in {res['meta']['out']}")
    return "\n".join(L)


def write_json(path: Path, data: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(data, fh, indent=1, default=_json_default)
            fh.write("\n")
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def _clean(o: Any) -> Any:
    """NaN/inf are not JSON: write them as strings."""
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, float) and not math.isfinite(o):
        return repr(o)
    return o


def meta(quick: bool, out: Path) -> dict[str, Any]:
    import casadi
    import scipy
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                              text=True, timeout=10).stdout.strip() or "?"
    except (OSError, subprocess.SubprocessError):
        head = "?"
    try:
        from contin import compiled
        cache = str(compiled.cache_dir())
    except ImportError:
        cache = "(contin has no compiled cache)"
    import contin
    return {"date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"), "quick": quick,
            "python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__,
            "casadi": casadi.__version__, "contin": contin.__version__, "platform": platform.platform(),
            "cpus": os.cpu_count(), "loadavg_start": [round(x, 2) for x in os.getloadavg()],
            "git_head": head, "CONTIN_COMPILE": os.environ.get("CONTIN_COMPILE", "(unset)"),
            "cache_dir": cache, "out": str(out), "targets": TARGETS, "engine_hash_start": engine_hash()}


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
    ap.add_argument("--no-cold", action="store_true", help="skip the cold-start subprocesses")
    ap.add_argument("--profile", action=argparse.BooleanOptionalAction, default=None,
                    help="cProfile the warm branch and fold curve (default: on, off with --quick)")
    args = ap.parse_args(argv)
    out = args.out or RESULTS / ("quick.json" if args.quick else "latest.json")
    do_profile = (not args.quick) if args.profile is None else args.profile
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
    sections = [("branch", sec_branch), ("fold", sec_fold), ("fold_curve", sec_curve),
                ("scaling", sec_scaling)]
    if do_profile:
        sections.append(("profile", profile))
    if not args.no_cold:
        sections.append(("cold_start", sec_cold))
    for name, fn in sections:
        log(f"{name} ...")
        t0 = time.perf_counter()
        try:
            res[name] = fn(ctx)
        except Exception as e:  # noqa: BLE001 - a failed part must not hide the others
            tb = traceback.format_exc(limit=4)
            res["failures"].append({"section": name, "error": f"{type(e).__name__}: {e}", "traceback": tb})
            log(f"{name} FAILED: {type(e).__name__}: {e}")
        log(f"{name} done in {time.perf_counter() - t0:.1f} s")
    res["meta"]["kernel_kinds"] = kernel_kinds()
    res["meta"]["engine_hash_end"] = engine_hash()
    res["meta"]["engine_changed_during_run"] = res["meta"]["engine_hash_end"] != res["meta"]["engine_hash_start"]
    res["meta"]["loadavg_end"] = [round(x, 2) for x in os.getloadavg()]
    res["meta"]["rss"] = rss_mb()
    res["meta"]["total_s"] = time.perf_counter() - t_start
    res["targets"] = targets(res)
    try:
        text = table(res)
    except Exception as e:  # noqa: BLE001 - the JSON is still written
        text = f"(table failed: {type(e).__name__}: {e})"
        res["failures"].append({"section": "table", "error": text, "traceback": traceback.format_exc(limit=4)})
    write_json(out, _clean(res))
    print(text, flush=True)
    return 1 if res["failures"] else 0
