"""Sweep benchmark: ``python -m bench.sweep [--quick] [--out FILE]`` from the repository root.

Measures on the drill-string pendulum (printed convention, k2 = 0, so that every fold has
the closed form of :mod:`bench.closed_form`), in one run:

1. baseline: a cold ``locate_fold`` per parameter set (a new branch from the base value),
   per fold, and its largest error against the closed form;
2. warm starts: the same folds inside a sweep (:class:`contin.sweep.FoldJob`, ``warm=True``, one chunk, in
   this process): per fold, the error against the closed form, the share of folds found by
   Newton's method from a neighbour and the mean number of Newton iterations; the ratio to
   the baseline;
3. throughput: folds per second on a (c1, k1) grid with 1 and 2 worker processes (a local
   pool, started and warmed before the clock starts; best of 3 runs), and the speed-up;
4. basins: initial states per second of a basin map (blocks of rows) on 1 and 2 workers
   (best of 2).

Per-fold costs are cpu times of this process (steadier than wall time on a shared
machine); throughputs are wall times (the load average is in the header: with other jobs
on the cores the speed-up is not the machine's; "worker cpu / wall" says how many cores the
workers actually got: about 2 on an idle 2-core machine, about 1 when other jobs hold one).

Before the timed runs a child process fills the compiled-function cache
(``CONTIN_COMPILE=sync``) unless ``CONTIN_COMPILE=off``; the header says which code ran.
Targets are printed, never asserted (target: at most 1 ms per fold inside a sweep, error
unchanged).  Results: a table on stdout and ``bench/results/sweep.json`` (atomic).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "bench" / "results"
FACTORY = "contin.models.drillstring:pendulum"
KWARGS = {"convention": "printed"}
TARGET_MS = 1.0

PRIME = f"""
import numpy as np
from contin import sweep, continuation
from contin.models import drillstring
spec = sweep.ModelSpec({FACTORY!r}, {KWARGS!r})
sweep.run(sweep.FoldJob(spec, "Omega2", warm=True), [{{"c1": c}} for c in np.linspace(40, 44, 4)], executor=None)
continuation.locate_fold(drillstring.pendulum(convention="printed", c1=41.0), "Omega2")
"""


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def grid(n1: int, n2: int) -> list[dict[str, float]]:
    return [{"c1": float(c), "k1": float(k)}
            for c in np.linspace(32.0, 52.0, n1) for k in np.linspace(420.0, 540.0, n2)]


def closed_form(task: dict[str, float]) -> float:
    from bench.closed_form import ClosedForm
    from contin.models import drillstring
    v = drillstring.pendulum(**KWARGS, **task).values
    return ClosedForm(v["J1"], v["c1"], v["k1"], abs(v["Tbs"] - v["Tbd"])).fold()[0]


def baseline(tasks) -> dict:
    from contin import continuation
    from contin.models import drillstring
    continuation.locate_fold(drillstring.pendulum(**KWARGS, **tasks[0]), "Omega2")   # untimed
    vals = []
    t0, c0 = time.perf_counter(), time.process_time()
    for t in tasks:
        vals.append(continuation.locate_fold(drillstring.pendulum(**KWARGS, **t), "Omega2").value)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    err = max(abs(v - closed_form(t)) for v, t in zip(vals, tasks))
    return {"n": len(tasks), "ms_per_fold": 1e3 * wall / len(tasks),
            "cpu_ms_per_fold": 1e3 * cpu / len(tasks), "max_error": err}


def base_locate(repeat: int) -> dict:
    """``locate_fold`` at the base values (the README's "one fold located" row), median."""
    from contin import continuation
    from contin.models import drillstring
    m = drillstring.pendulum(**KWARGS)
    continuation.locate_fold(m, "Omega2")
    times = []
    for _ in range(repeat):
        c0 = time.process_time()
        continuation.locate_fold(m, "Omega2")
        times.append(time.process_time() - c0)
    return {"repeat": repeat, "cpu_ms": 1e3 * float(np.median(times))}


def warm(tasks) -> dict:
    from contin import sweep
    job = sweep.FoldJob(sweep.ModelSpec(FACTORY, KWARGS), "Omega2", warm=True)
    # untimed: builds the problem and the refiner (one chunk: a locate, then Newton)
    sweep.run(job, tasks[:3], executor=None, chunk_size=3, progress=False)
    t0, c0 = time.perf_counter(), time.process_time()
    res = sweep.run(job, tasks, executor=None, chunk_size=len(tasks), progress=False)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    vals = res.values("Omega2")
    err = max(abs(v - closed_form(t)) for v, t in zip(vals, tasks))
    newton = [r for r in res.results if r and r["method"] == "newton"]
    return {"n": len(tasks), "ms_per_fold": 1e3 * wall / len(tasks),
            "cpu_ms_per_fold": 1e3 * cpu / len(tasks), "max_error": err,
            "failed": res.n_failed, "newton_share": len(newton) / len(tasks),
            "mean_newton_iterations": float(np.mean([r["iterations"] for r in newton])) if newton else None}


def _pool(workers: int):
    from contin import sweep
    pool = sweep.local_pool(workers)
    # start every worker and build its problem before the clock starts
    job = sweep.FoldJob(sweep.ModelSpec(FACTORY, KWARGS), "Omega2", warm=True)
    sweep.run(job, [{"c1": 40.0 + 0.1 * i} for i in range(4 * workers)], executor=pool,
              chunk_size=1, progress=False)
    return pool


def throughput(tasks, workers: int, repeat: int) -> dict:
    """Best of ``repeat`` runs (the machine may be shared: the fastest is the least disturbed)."""
    from contin import sweep
    job = sweep.FoldJob(sweep.ModelSpec(FACTORY, KWARGS), "Omega2", warm=True)
    pool = _pool(workers)
    walls = []
    try:
        for _ in range(repeat):
            t0 = time.perf_counter()
            res = sweep.run(job, tasks, executor=pool, progress=False)
            walls.append(time.perf_counter() - t0)
    finally:
        pool.shutdown()
    wall = min(walls)
    return {"workers": workers, "n": len(tasks), "chunks": len(res.chunks), "wall_s": wall,
            "walls_s": walls, "folds_per_s": len(tasks) / wall, "failed": res.n_failed,
            "cores_used": res.cpu / res.elapsed}


def basin_rate(n: int, workers: int, repeat: int) -> dict:
    """Best of ``repeat`` runs."""
    from contin import studies, sweep
    spec = sweep.ModelSpec(FACTORY, KWARGS)
    att = [{"kind": "entered", "mode": "stick", "name": "stick-slip"},
           {"kind": "equilibrium", "object": "fixed-point", "tol": 0.3, "name": "fixed point"}]
    kw = dict(t_end=60.0, dt=0.02, mode0="slip", values={"Omega2": 4.0})
    pool = sweep.local_pool(workers)
    try:
        studies.basin_map(spec, ("phi", -2.0, 12.0), ("w", -3.0, 8.0), att, resolution=4 * workers,
                          rows_per_task=1, executor=pool, progress=False, **kw)      # warm the workers
        walls = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            bs = studies.basin_map(spec, ("phi", -2.0, 12.0), ("w", -3.0, 8.0), att, resolution=n,
                                   executor=pool, progress=False, **kw)
            walls.append(time.perf_counter() - t0)
    finally:
        pool.shutdown()
    wall = min(walls)
    return {"workers": workers, "states": n * n, "blocks": len(bs.sweep.tasks), "wall_s": wall,
            "walls_s": walls, "states_per_s": n * n / wall, "failed": bs.sweep.n_failed,
            "cores_used": bs.sweep.cpu / bs.sweep.elapsed}


def prime() -> dict:
    mode = os.environ.get("CONTIN_COMPILE", "background").strip().lower()
    if mode == "off":
        return {"skipped": "CONTIN_COMPILE=off", "code": "CasADi virtual machine"}
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-c", PRIME], env={**os.environ, "CONTIN_COMPILE": "sync"},
                       capture_output=True, text=True, timeout=300, cwd=ROOT)
    return {"wall_s": time.perf_counter() - t0, "rc": r.returncode, "stderr": r.stderr[-300:],
            "code": "compiled (cache primed)" if r.returncode == 0 else "virtual machine (priming failed)"}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.sweep", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a smoke run of a few seconds")
    ap.add_argument("--out", default=None, help="JSON results file (default bench/results/sweep.json)")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    q = args.quick
    if q and "CONTIN_COMPILE" not in os.environ:
        os.environ["CONTIN_COMPILE"] = "off"
    t_start = time.perf_counter()
    log("priming the compiled-function cache" if not q else "quick run")
    meta = {"prime": prime() if not q else {"skipped": "--quick"}, "cpus": os.cpu_count(),
            "CONTIN_COMPILE": os.environ.get("CONTIN_COMPILE", "(unset: background)")}
    folds = grid(6, 5) if q else grid(20, 20)
    many = grid(10, 10) if q else grid(40, 30)
    res: dict = {"meta": meta}
    log(f"baseline: cold locate_fold on {len(folds[::4])} parameter sets")
    res["baseline"] = baseline(folds[::4])
    res["base_locate"] = base_locate(5 if q else 20)
    log(f"warm starts: {len(folds)} folds in one sweep chunk")
    res["warm"] = warm(folds)
    res["warm"]["ratio_to_baseline"] = res["warm"]["cpu_ms_per_fold"] / res["baseline"]["cpu_ms_per_fold"]
    res["warm"]["ratio_to_base_locate"] = res["warm"]["cpu_ms_per_fold"] / res["base_locate"]["cpu_ms"]
    res["throughput"] = []
    for w in (1, 2):
        log(f"throughput: {len(many)} folds on {w} worker(s)")
        res["throughput"].append(throughput(many, w, 1 if q else 3))
    res["throughput_speedup"] = res["throughput"][1]["folds_per_s"] / res["throughput"][0]["folds_per_s"]
    res["basins"] = []
    nb = 40 if q else 100
    for w in (1, 2):
        log(f"basins: {nb} x {nb} states on {w} worker(s)")
        res["basins"].append(basin_rate(nb, w, 1 if q else 2))
    res["basins_speedup"] = res["basins"][1]["states_per_s"] / res["basins"][0]["states_per_s"]
    meta["total_s"] = time.perf_counter() - t_start
    meta["load_average"] = [round(v, 2) for v in os.getloadavg()]
    out = Path(args.out) if args.out else RESULTS / ("sweep-quick.json" if q else "sweep.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    from contin.branch import atomic_write
    atomic_write(out, json.dumps(res, indent=1) + "\n")
    print(report(res, out))
    return 0


def report(res: dict, out: Path) -> str:
    b, w = res["baseline"], res["warm"]
    t1, t2 = res["throughput"]
    s1, s2 = res["basins"]
    ok = "meets" if w["cpu_ms_per_fold"] <= TARGET_MS else "MISSES"
    # the target in the units of the same run: 1 ms where one locate_fold at the base values takes 7 ms
    ok_ratio = "meets" if w["ratio_to_base_locate"] <= TARGET_MS / 7.0 else "MISSES"
    lines = [
        f"sweep benchmark ({res['meta']['cpus']} cpus, load average {res['meta']['load_average']}, "
        f"CONTIN_COMPILE={res['meta']['CONTIN_COMPILE']}, "
        f"code: {res['meta']['prime'].get('code', 'see prime')})",
        f"  baseline, cold locate_fold per task : {b['ms_per_fold']:8.3f} ms/fold  (cpu {b['cpu_ms_per_fold']:.3f}), "
        f"max error vs closed form {b['max_error']:.1e}  [{b['n']} folds]",
        f"  warm starts inside a sweep          : {w['ms_per_fold']:8.3f} ms/fold  (cpu {w['cpu_ms_per_fold']:.3f}), "
        f"max error vs closed form {w['max_error']:.1e}  [{w['n']} folds, {100 * w['newton_share']:.0f}% by Newton, "
        f"{w['mean_newton_iterations'] or 0:.2f} iterations]",
        f"  locate_fold at the base values      : {res['base_locate']['cpu_ms']:8.3f} ms cpu (median of {res['base_locate']['repeat']})",
        f"  warm / cold per fold (cpu)          : {w['ratio_to_baseline']:8.3f}",
        f"  warm / base locate_fold (cpu)       : {w['ratio_to_base_locate']:8.3f}   (target 1 ms where locate_fold takes 7: "
        f"<= {TARGET_MS / 7:.3f}: {ok_ratio}; absolute <= {TARGET_MS:g} ms cpu: {ok})",
        f"  folds per second, 1 worker          : {t1['folds_per_s']:8.0f}   [{t1['n']} folds, {t1['chunks']} chunks; "
        f"worker cpu / wall {t1['cores_used']:.2f}]",
        f"  folds per second, 2 workers         : {t2['folds_per_s']:8.0f}   speed-up {res['throughput_speedup']:.2f} "
        f"[worker cpu / wall {t2['cores_used']:.2f}]",
        f"  basin states per second, 1 worker   : {s1['states_per_s']:8.0f}   [{s1['states']} states, {s1['blocks']} blocks; "
        f"worker cpu / wall {s1['cores_used']:.2f}]",
        f"  basin states per second, 2 workers  : {s2['states_per_s']:8.0f}   speed-up {res['basins_speedup']:.2f} "
        f"[worker cpu / wall {s2['cores_used']:.2f}]",
        f"total {res['meta']['total_s']:.1f} s; results in {out}",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
