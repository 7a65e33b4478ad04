"""Command line: ``python -m figures all|fig2|...|fig11|basins|report [options]``."""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import multiprocessing as mp
import os
import sys
import time
from pathlib import Path

from . import NAMES
from .cache import ROOT, default_dir
from .runner import DEFAULT_OUT, run_target as _run

#: longest first, so that two workers finish together
ORDER = ("fig8", "smooth", "fig11", "fig6", "basins", "fig10", "fig9", "fig7", "fig4", "fig5", "fig3", "fig2")


def _show(f: str) -> str:
    r = os.path.relpath(f)
    return f if r.startswith("..") else r


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m figures",
                                 description="Draw the paper's figures with contin and write the reproduction report.")
    ap.add_argument("targets", nargs="+", metavar="TARGET",
                    help="all, report, basins, smooth or fig2 ... fig11 ('all' = every figure and the report)")
    ap.add_argument("--out", default=str(DEFAULT_OUT), help=f"output folder (default {DEFAULT_OUT.relative_to(ROOT)})")
    ap.add_argument("--quick", action="store_true", help="reduced resolution and ranges (tests)")
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1),
                    help="worker processes (default: 2, or 1 on a single core)")
    ap.add_argument("--pdf", action="store_true", help="write a PDF next to every PNG")
    ap.add_argument("--cache", default=None, help=f"cache folder (default {default_dir()})")
    ap.add_argument("--no-cache", action="store_true", help="recompute everything, store nothing")
    a = ap.parse_args(argv)
    valid = set(NAMES) | {"all", "report"}
    bad = [t for t in a.targets if t not in valid]
    if bad:
        ap.error(f"unknown target(s) {', '.join(bad)}; choose from all, report, {', '.join(NAMES)}")
    if a.jobs < 1:
        ap.error("--jobs must be at least 1")
    names = []
    for t in a.targets:
        for n in (list(ORDER) + ["report"] if t == "all" else [t]):
            if n not in names:
                names.append(n)
    figs = sorted([n for n in names if n != "report"], key=ORDER.index)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    formats = ("png", "pdf") if a.pdf else ("png",)
    cache_dir = a.cache or str(default_dir())
    args = (str(out), a.quick, formats, cache_dir, not a.no_cache)
    t0 = time.perf_counter()
    failed = []

    def done(res):
        name, dt, files, err = res
        shown = ", ".join(_show(f) for f in files) if files else "-"
        print(f"{name:8s} {dt:7.1f} s  {shown if not err else 'FAILED'}", flush=True)
        if err:
            failed.append(name)
            print(err, file=sys.stderr, flush=True)

    if a.jobs == 1 or len(figs) <= 1:
        for n in figs:
            done(_run(n, *args))
    else:
        ctx = mp.get_context("spawn")
        with cf.ProcessPoolExecutor(max_workers=min(a.jobs, len(figs)), mp_context=ctx) as pool:
            futs = [pool.submit(_run, n, *args) for n in figs]
            for f in cf.as_completed(futs):
                done(f.result())
    if "report" in names:
        done(_run("report", *args))
    print(f"{'total':8s} {time.perf_counter() - t0:7.1f} s  ({len(names) - len(failed)} of {len(names)} done"
          f"{', failed: ' + ', '.join(failed) if failed else ''})", flush=True)
    _wait_for_compiler()
    return 1 if failed else 0


def _wait_for_compiler() -> None:
    """Leave no background compiler running: wait for the one the run started (bounded by
    the compiler's own time limit); the functions it had no turn for compile next run."""
    from contin import compiled
    if compiled.mode() == "off":
        return
    d = compiled.cache_dir()
    if compiled.slot_holder(d) is None and not compiled.pending(d):
        return
    t0 = time.perf_counter()
    print("waiting for the background compiler ...", flush=True)
    ok = compiled.wait_for_compiler(d)
    print(f"{'compiler':8s} {time.perf_counter() - t0:7.1f} s  "
          f"({'done' if ok else 'still running: it ends at its time limit'})", flush=True)


if __name__ == "__main__":
    sys.exit(main())
