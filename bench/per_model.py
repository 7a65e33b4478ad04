"""(9) Cost per branch point of every shipped model (issue 9): one branch of each cycle
object over a range where it exists, warm (after an untimed first run), median of the
repeats; the pendulum's row is the reference the others are read against."""
from __future__ import annotations

from typing import Any

from bench.common import Context, repeat, timing, warm_up

NAME = "per_model"

#: (label, module, factory keywords, object, parameter, start, stop)
CASES = [
    ("drillstring", "drillstring", {}, "stick-slip", "Omega2", 4.0, 7.0),
    ("impact one-impact", "impact", {}, "one-impact", "A", 1.0, 0.02),
    ("impact non-impacting", "impact", {"A": 0.02}, "non-impacting", "A", 0.02, 1.0),
    ("belt", "belt", {}, "stick-slip", "v", 0.5, 2.0),
    ("drillstring-drive km=2000", "drillstring_drive", {"convention": "physical"}, "stick-slip",
     "Omega_ref", 4.0, 6.0),
    ("drillstring-drive km=1e6 (stiff)", "drillstring_drive", {"convention": "physical", "km": 1e6},
     "stick-slip", "Omega_ref", 4.0, 6.0),
]


def run(ctx: Context) -> dict[str, Any]:
    import importlib

    from contin import continuation
    rows = []
    for label, module, kw, obj, param, a, b in (CASES[:2] if ctx.quick else CASES):
        mod = importlib.import_module(f"contin.models.{module}")
        m = mod.model(**kw)
        call = lambda: continuation.branch(m, obj, param, a, b)
        try:
            warm_up(call, ctx.quick)
            ts, br = repeat(call, max(1, ctx.repeats))
        except Exception as e:           # a model that fails is reported, not fatal
            rows.append({"model": label, "error": f"{type(e).__name__}: {e}"})
            continue
        t = timing(ts)
        rows.append({"model": label, "object": obj, "param": param, "points": len(br),
                     "ms_per_point": 1e3 * t["median_s"] / len(br),
                     "cpu_ms_per_point": 1e3 * t.get("cpu_median_s", t["median_s"]) / len(br),
                     "plan": [str(p) for p in br._problem.plan], "stop": br.stop_reason[:80]})
    return {"rows": rows}


def targets(r: dict[str, Any]) -> list[dict[str, Any]]:
    return []


def report(r: dict[str, Any]) -> list[str]:
    out = ["Cost per branch point, shipped models (warm, median):"]
    for row in r["rows"]:
        if "error" in row:
            out.append(f"  {row['model']:34s} failed: {row['error']}")
        else:
            out.append(f"  {row['model']:34s} {row['points']:4d} points  {row['ms_per_point']:7.3f} ms/point "
                       f"(cpu {row['cpu_ms_per_point']:.3f})  plan {','.join(row['plan'])}")
    return out
