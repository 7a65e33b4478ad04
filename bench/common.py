"""Shared measuring and reporting helpers of the benchmark (every job module uses them).

Timing: :func:`once`, :func:`repeat` (wall and cpu), :func:`warm_up` (the untimed first run,
then waiting for the background compilations it started), :func:`run_child` (a fresh process,
its wall, cpu and peak RSS).  Reporting: :func:`target` (a figure against its target),
:class:`Table` (the aligned rows every section prints), :func:`write_json` (atomic).
"""
from __future__ import annotations

import datetime as _dt
import gc
import json
import math
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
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
TIGHT = dict(rtol=1e-12, atol=1e-12)
TIGHT_XTOL = 1e-13

#: issue 11's targets (printed beside each figure, never asserted)
TARGETS = {
    "branch_ms_per_point": 0.1,      # warm, Omega2 branch of the stick-slip cycle
    "fold_ms": 3.0,                  # one fold located in process, warm
    "curve_ms_per_point": 0.15,      # warm, (k2, Omega2) fold curve
    "cli_warm_s": 0.3,               # `contin fold drillstring --param Omega2 --json`, warm cache
    "cli_cold_s": 1.0,               # the same with an empty cache
    "import_s": 0.15,                # `import contin` in a fresh interpreter
    "fold_error": 1e-9,              # the branch's fold against the closed form
    "scaling_exponent": 2.0,         # cost ~ N^a over N = 1..16 with a <= 2 (state dimension squared)
}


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
        self.results: dict[str, Any] = {}             # every finished section, by name

    def tight_fold(self, k2: float) -> float:
        if k2 not in self._tight_cache:
            self._tight_cache[k2] = self.tight.fold(k2, xtol=TIGHT_XTOL)
        return self._tight_cache[k2]


# ---------------------------------------------------------------------- child processes
def contin_script() -> str | None:
    cand = Path(sys.executable).with_name("contin")
    if cand.exists() and os.access(cand, os.X_OK):
        return str(cand)
    return shutil.which("contin")


def _address_space_limit(mb: float | None):
    if not mb:
        return None

    def limit() -> None:
        import resource
        b = int(mb * 2 ** 20)
        resource.setrlimit(resource.RLIMIT_AS, (b, b))
    return limit


def run_child(cmd: list[str], env: dict[str, str], timeout: float = 120.0,
              limit_mb: float | None = None) -> dict[str, Any]:
    """Run ``cmd`` once; wall time, exit code, output, peak RSS of the child (os.wait4).
    ``limit_mb`` caps the child's address space (a model too big for the machine fails in
    its own process instead of making the kernel's OOM killer pick a victim)."""
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        p = subprocess.Popen(cmd, stdout=out, stderr=err, stdin=subprocess.DEVNULL, env=env, cwd=ROOT,
                             preexec_fn=_address_space_limit(limit_mb))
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




# ---------------------------------------------------------------------- targets and tables
def target(name: str, measured: float | None, limit: float, unit: str, higher_is_better: bool = False,
           note: str = "") -> dict[str, Any]:
    """One figure against its target: ``met`` is None when it was not measured."""
    met = None
    if measured is not None and not (isinstance(measured, float) and math.isnan(measured)):
        met = bool(measured >= limit) if higher_is_better else bool(measured <= limit)
    return {"name": name, "measured": measured, "target": limit, "unit": unit,
            "direction": ">=" if higher_is_better else "<=", "met": met, "note": note}


def target_text(t: dict[str, Any]) -> str:
    """``<= 0.1 ms`` style text of a target."""
    lim = t["target"]
    if t["unit"] == "power":
        return f"{t['direction']} N^{lim:g}"
    val = fmt_e(lim) if t["unit"] == "" else f"{lim:g} {t['unit']}"
    return f"{t['direction']} {val}"


def measured_text(t: dict[str, Any]) -> str:
    v = t["measured"]
    if v is None:
        return "-"
    if t["unit"] == "":
        return fmt_e(v)
    if t["unit"] == "x":
        return f"{fmt_x(v)}x"
    if t["unit"] == "power":
        return f"N^{v:.2f}"
    return f"{v:.3g} {t['unit']}"


class Table:
    """Rows of a section: a label, then right-aligned cells (contin, baseline, ratio, target)."""

    W = (44, 14, 14, 12, 14, 7)

    def __init__(self, title: str, columns=("contin", "scipy", "contin/scipy", "target", "")) -> None:
        self.lines = ["", title]
        self.row("", *columns)
        self.lines.append("-" * (sum(self.W) + 2 * (len(self.W) - 1)))

    def row(self, *cells: Any) -> None:
        self.lines.append("  ".join(str(c).ljust(w) if i == 0 else str(c).rjust(w)
                                    for i, (c, w) in enumerate(zip(cells, self.W))).rstrip())

    def target_row(self, label: str, contin: str, base: str, ratio: str, t: dict[str, Any]) -> None:
        self.row(label, contin, base, ratio, target_text(t), status(t["met"]))

    def note(self, text: str) -> None:
        self.lines.append(f"   {text}")


def fit_exponent(xs: list[float], ys: list[float]) -> float | None:
    """Least-squares slope of log y against log x (the ``a`` of ``y ~ x^a``)."""
    pts = [(math.log(x), math.log(y)) for x, y in zip(xs, ys) if x and y and x > 0 and y > 0]
    if len(pts) < 2:
        return None
    a = np.polyfit([p[0] for p in pts], [p[1] for p in pts], 1)
    return float(a[0])


def child_seconds(code: str, env: dict[str, str] | None = None, repeats: int = 3,
                  flags: tuple[str, ...] = ()) -> dict[str, Any]:
    """Run ``code`` in fresh interpreters; it prints one float per line (seconds, measured
    inside the child).  Returns the per-line medians and the runs."""
    runs = []
    for _ in range(repeats):
        r = run_child([sys.executable, *flags, "-c", code], {**os.environ, **(env or {})})
        if r["rc"] != 0:
            raise RuntimeError(f"child failed (rc={r['rc']}): {r['stderr'].strip()[-400:]}")
        runs.append([float(x) for x in r["stdout"].split()])
    cols = list(zip(*runs))
    return {"median_s": [statistics.median(c) for c in cols], "runs_s": runs}
