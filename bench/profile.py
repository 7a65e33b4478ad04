"""(profile) cProfile of the warm branch and fold curve: where the time goes, by own time and,
for contin's functions, by cumulative time; and :func:`split`, the share of kernel
evaluations (CasADi), linear algebra, the guess simulation (scipy) and Python."""
from __future__ import annotations

import cProfile
import pstats
from pathlib import Path
from typing import Any, Callable

from bench.common import CURVE_BOUNDS, CURVE_MAX_STEP, BRANCH_RANGE, ROOT, Context, fmt_t

NAME = "profile"

#: categories of :func:`split`, tested in order on "file:function" of each profiled function
CATEGORIES = (
    # contin.compiled.Evaluator.__call__ runs the kernel through CasADi's buffer interface (a
    # C call cProfile does not list separately): its own time is the kernel evaluation
    ("kernel evaluations (CasADi)", ("casadi", "compiled.py:__call__")),
    ("linear algebra (numpy/scipy linalg)", ("linalg", "lapack")),
    ("guess simulation (scipy.integrate, optimize)", ("scipy/integrate", "scipy/optimize")),
    ("numpy (other)", ("numpy",)),
)


def split(fn: Callable[[], Any]) -> dict[str, Any]:
    """Run ``fn`` once under cProfile; own time by category (CATEGORIES, then "Python")."""
    pr = cProfile.Profile()
    pr.enable()
    fn()
    pr.disable()
    st = pstats.Stats(pr)
    top = sorted(st.stats.items(), key=lambda kv: kv[1][2], reverse=True)[:8]
    return {**categorise(st),
            "top": [{"function": _fname(k), "ncalls": v[1], "tottime_s": v[2]} for k, v in top]}


def categorise(st: pstats.Stats) -> dict[str, Any]:
    total = st.total_tt
    out = {name: 0.0 for name, _ in CATEGORIES}
    out["Python (contin and the interpreter)"] = 0.0
    for (file, line, name), v in st.stats.items():
        key = f"{file}:{name}".lower()
        for cat, marks in CATEGORIES:
            if any(mk in key for mk in marks):
                out[cat] += v[2]
                break
        else:
            out["Python (contin and the interpreter)"] += v[2]
    return {"total_s": total, "seconds": out,
            "share": {k: (v / total if total else None) for k, v in out.items()}}


def split_text(sp: dict[str, Any]) -> str:
    return ", ".join(f"{k} {100 * v:.0f}%" for k, v in sp["share"].items() if v)


def run(ctx: Context) -> dict[str, Any]:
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
        out[name] = {"total_s": total, "split": categorise(st), "top": [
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


def targets(r: dict[str, Any]) -> list[dict[str, Any]]:
    return []


def report(prof: dict[str, Any]) -> list[str]:
    L: list[str] = []
    for name, p in prof.items():
        L.append("")
        L.append(f"(profile) warm {name}: {fmt_t(p['total_s'])} under cProfile, top by own time")
        for r in p["top"][:10]:
            L.append(f"   {r['tottime_s'] * 1e3:8.1f} ms {100 * r['share']:5.1f}%  "
                     f"{r['ncalls']:>7}  {r['function']}")
        if "split" in p:
            L.append(f"   own time by kind: {split_text(p['split'])}")
        L.append("   contin's own functions by cumulative time (where the time goes):")
        for r in p["contin_cumulative"][:12]:
            L.append(f"   {r['cumtime_s'] * 1e3:8.1f} ms {100 * r['share']:5.1f}%  "
                     f"{r['ncalls']:>7}  {r['function']}")
    return L
