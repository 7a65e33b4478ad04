"""(AUTO-07p) contin and AUTO-07p side by side on the same work, in one run, when AUTO is here.

The pendulum's stick-slip cycle written as an AUTO-07p boundary-value problem (the slip arc
on [0, 1] with its duration as a parameter, the stick phase explicit; NTST=50, NCOL=4,
analytic Jacobians) lives outside this repository, with its driver ``autorun.py``, in
``CONTIN_AUTO_PEER`` (default ``/work/shared/peers/auto-07p``).  ``CONTIN_AUTO_DIR`` names an
AUTO-07p build (``./configure && make`` in AUTO's source; its ``lib/*.o`` are linked) or a
folder that already holds ``drill.exe``.  Unset or incomplete: the section is skipped with a
note.  Nothing of AUTO is part of this repository; ``drill.exe`` is built in a temporary
folder (``gfortran -O``).

Jobs (medians of interleaved repetitions; AUTO's own reported "Total Time" for the in-process
rows, contin's warm in-process time):

* the Omega2 branch from 4 to the fold, ~90 points (AUTO DSMAX = 0.025; contin max_step 0.027);
* one fold located (AUTO with large steps, DS = 0.1, DSMAX = 0.5; contin ``locate_fold``);
* the (k2, Omega2) fold curve over k2 in [-0.5, 3] (AUTO: LP continuation both ways from the
  branch's LP; contin ``fold_curve`` with max_step 0.04);
* the whole process: AUTO's executable (branch run) against ``contin fold drillstring
  --param Omega2 --json`` with a warm cache (from the cold-start section when it ran).
"""
from __future__ import annotations

import importlib.util
import os
import shutil
import statistics
import subprocess
import tempfile
from pathlib import Path
from typing import Any

from bench.common import Context, Table, fmt_e, fmt_ms, fmt_t, fmt_x, log, once, warm_up

NAME = "auto"
PEER_DEFAULT = "/work/shared/peers/auto-07p"
REPEATS = 3
BRANCH_MAX_STEP = 0.027
CURVE_MAX_STEP = 0.04


class Skip(Exception):
    """AUTO is not available: the reason is the note."""


def _driver(peer: Path):
    f = peer / "autorun.py"
    if not f.exists():
        raise Skip(f"no AUTO problem folder at {peer} (set CONTIN_AUTO_PEER)")
    spec = importlib.util.spec_from_file_location("contin_bench_autorun", f)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def executable(work: Path) -> Path:
    """``drill.exe``: the one in CONTIN_AUTO_DIR, or built there from CONTIN_AUTO_PEER's drill.f90."""
    auto = os.environ.get("CONTIN_AUTO_DIR")
    if not auto:
        raise Skip("CONTIN_AUTO_DIR is not set (an AUTO-07p build folder, or one holding drill.exe)")
    auto_dir = Path(auto)
    if (auto_dir / "drill.exe").exists():
        return auto_dir / "drill.exe"
    objs = sorted((auto_dir / "lib").glob("*.o"))
    if not objs:
        raise Skip(f"CONTIN_AUTO_DIR={auto_dir} has neither drill.exe nor an AUTO build (lib/*.o)")
    fc = shutil.which("gfortran")
    if not fc:
        raise Skip("gfortran not found: cannot build the AUTO problem")
    peer = Path(os.environ.get("CONTIN_AUTO_PEER", PEER_DEFAULT))
    src = peer / "drill.f90"
    if not src.exists():
        raise Skip(f"no drill.f90 in {peer}")
    shutil.copyfile(src, work / "drill.f90")
    flags = ["-g", "-fopenmp", "-O"]
    for cmd in ([fc, *flags, "-c", "drill.f90", "-o", "drill.o"],
                [fc, *flags, "drill.o", "-o", "drill.exe", *map(str, objs)]):
        p = subprocess.run(cmd, cwd=work, capture_output=True, text=True, timeout=300)
        if p.returncode != 0:
            raise Skip(f"building drill.exe failed: {p.stderr.strip()[-300:]}")
    return work / "drill.exe"


def _lp_omega2(ar, workdir: Path) -> float | None:
    sols = ar.solutions(Path(workdir) / "fort.8")
    lp = [s for s in sols if s["type"] in (2, 5)]     # LP: 2 (equilibria), 5 (BVPs)
    return lp[0]["par"][0] if lp else None


def run(ctx: Context) -> dict[str, Any]:
    try:
        peer = Path(os.environ.get("CONTIN_AUTO_PEER", PEER_DEFAULT))
        ar = _driver(peer)
        work = Path(tempfile.mkdtemp(prefix="contin-bench-auto-"))
        try:
            exe = executable(work)
            return _compare(ctx, ar, exe, work)
        finally:
            shutil.rmtree(work, ignore_errors=True)
    except Skip as e:
        log(f"auto: skipped ({e})")
        return {"skipped": str(e)}


def _compare(ctx: Context, ar, exe: Path, work: Path) -> dict[str, Any]:
    from contin import continuation
    from contin.options import ContinuationOptions
    m = ctx.model
    bopts = ContinuationOptions(max_step=BRANCH_MAX_STEP)
    copts = ContinuationOptions(step=0.02, max_step=CURVE_MAX_STEP)
    c_branch = lambda: continuation.branch(m, "stick-slip", "Omega2", 4.0, 7.0, options=bopts)
    c_fold = lambda: continuation.locate_fold(m, "Omega2")
    fold0 = c_fold()
    c_curve = lambda: continuation.fold_curve(m, fold0, "k2", bounds=(-0.5, 3.0), options=copts)
    for fn in (c_branch, c_fold, c_curve):
        warm_up(fn, ctx.quick)
    fold_consts = dict(ar.BRANCH, DS=0.1, DSMAX=0.5)
    rows: dict[str, dict[str, list]] = {k: {"auto": [], "contin": [], "auto_points": [], "contin_points": [],
                                            "auto_wall": []} for k in ("branch", "fold", "curve")}
    acc: dict[str, Any] = {}
    for rep in range(1 if ctx.quick else REPEATS):
        # AUTO: branch (also the restart of the LP curve), fold, LP curve
        br = ar.run(exe, ar.BRANCH, work / "br")
        rows["branch"]["auto"].append(br["auto_time"])
        rows["branch"]["auto_points"].append(br["points"])
        rows["branch"]["auto_wall"].append(br["wall"])
        fo = ar.run(exe, fold_consts, work / "fold")
        rows["fold"]["auto"].append(fo["auto_time"])
        rows["fold"]["auto_points"].append(fo["points"])
        rows["fold"]["auto_wall"].append(fo["wall"])
        lp0 = ar.run(exe, ar.LP_START, work / "lp0", restart=work / "br" / "fort.8")
        fw = ar.run(exe, ar.LP_FWD, work / "fwd", restart=work / "lp0" / "fort.8")
        bw = ar.run(exe, ar.LP_BWD, work / "bwd", restart=work / "lp0" / "fort.8")
        rows["curve"]["auto"].append(fw["auto_time"] + bw["auto_time"])
        rows["curve"]["auto_points"].append(fw["points"] + bw["points"])
        rows["curve"]["auto_wall"].append(lp0["wall"] + fw["wall"] + bw["wall"])
        acc["auto_lp_start_s"] = lp0["auto_time"]
        # contin, the same jobs
        t, b = once(c_branch)
        rows["branch"]["contin"].append(t)
        rows["branch"]["contin_points"].append(len(b))
        t, f = once(c_fold)
        rows["fold"]["contin"].append(t)
        rows["fold"]["contin_points"].append(f.index + 1)
        t, c = once(c_curve)
        rows["curve"]["contin"].append(t)
        rows["curve"]["contin_points"].append(len(c))
    acc["auto_fold_omega2"] = _lp_omega2(ar, work / "br")
    acc["auto_fold_error"] = None if acc["auto_fold_omega2"] is None else abs(acc["auto_fold_omega2"] - ctx.om_star)
    acc["contin_fold_error"] = abs(fold0.value - ctx.om_star)
    out: dict[str, Any] = {"executable": str(exe), "accuracy": acc, "jobs": {}}
    for job, r in rows.items():
        a, c = statistics.median(r["auto"]), statistics.median(r["contin"])
        ap, cp = statistics.median(r["auto_points"]), statistics.median(r["contin_points"])
        per = job != "fold"
        a_v = a / ap * 1e3 if per else a * 1e3
        c_v = c / cp * 1e3 if per else c * 1e3
        out["jobs"][job] = {"auto_s": a, "contin_s": c, "auto_points": ap, "contin_points": cp,
                            "auto_ms" + ("_per_point" if per else ""): a_v,
                            "contin_ms" + ("_per_point" if per else ""): c_v,
                            "ratio_contin_over_auto": c_v / a_v if a_v else None,
                            "auto_process_wall_s": statistics.median(r["auto_wall"]), "runs": r}
    cli = (ctx.results.get("cold_start") or {}).get("warm", {}).get("median_s")
    out["process"] = {"auto_branch_process_s": out["jobs"]["branch"]["auto_process_wall_s"],
                      "contin_cli_warm_s": cli,
                      "ratio": cli / out["jobs"]["branch"]["auto_process_wall_s"] if cli else None}
    return out


def targets(r: dict[str, Any]) -> list[dict[str, Any]]:
    return []


def report(r: dict[str, Any]) -> list[str]:
    if "skipped" in r:
        return ["", f"(AUTO-07p) skipped: {r['skipped']}"]
    T = Table("(AUTO-07p) same work side by side in this run (AUTO: its own Total Time; contin: warm, in process)",
              columns=("contin", "AUTO-07p", "contin/AUTO", "", ""))
    j = r["jobs"]
    b, f, c = j["branch"], j["fold"], j["curve"]
    T.row(f"Omega2 branch to the fold, per point ({b['contin_points']:.0f} / {b['auto_points']:.0f} pts)",
          fmt_ms(b["contin_ms_per_point"]), fmt_ms(b["auto_ms_per_point"]), fmt_x(b["ratio_contin_over_auto"]))
    T.row(f"one fold located ({f['contin_points']:.0f} / {f['auto_points']:.0f} pts)",
          fmt_ms(f["contin_ms"]), fmt_ms(f["auto_ms"]), fmt_x(f["ratio_contin_over_auto"]))
    T.row(f"(k2, Omega2) fold curve, per point ({c['contin_points']:.0f} / {c['auto_points']:.0f} pts)",
          fmt_ms(c["contin_ms_per_point"]), fmt_ms(c["auto_ms_per_point"]), fmt_x(c["ratio_contin_over_auto"]))
    p = r["process"]
    T.row("whole process (contin CLI warm / AUTO exe branch)", fmt_t(p["contin_cli_warm_s"]),
          fmt_t(p["auto_branch_process_s"]), fmt_x(p["ratio"]))
    a = r["accuracy"]
    T.row("fold Omega2 error vs closed form", fmt_e(a["contin_fold_error"]), fmt_e(a["auto_fold_error"]), "")
    T.note(f"AUTO: {r['executable']} (NTST=50, NCOL=4, analytic Jacobians, OMP_NUM_THREADS=1); "
           f"LP-curve start run (null vector) {fmt_t(a.get('auto_lp_start_s'))} not counted")
    return T.lines
