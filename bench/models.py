"""(start-up) Where a fresh process's time goes before the first answer, measured inside fresh
interpreters (warm compiled-function cache): ``import contin``, ``import contin.cli``, the
model, the first problem, the first and second ``locate_fold``; plus the heaviest imports
of ``import contin.cli`` from ``python -X importtime``.  The issue-11 target of
``import contin`` (<= 0.15 s) is checked here."""
from __future__ import annotations

import os
import re
import subprocess
import sys
from typing import Any

from bench.common import TARGETS, Context, child_seconds, fmt_t, target

NAME = "startup"

STAGES = ("import contin", "import contin.cli", "import contin.continuation + models.drillstring",
          "model built", "first problem", "first locate_fold", "second locate_fold")

CODE = """
import time
t0 = time.perf_counter()
import contin
t1 = time.perf_counter()
import contin.cli
t2 = time.perf_counter()
from contin import continuation
from contin.models import drillstring
t3 = time.perf_counter()
m = drillstring.pendulum()
t4 = time.perf_counter()
continuation.problem(m, "stick-slip")
t5 = time.perf_counter()
continuation.locate_fold(m, "Omega2")
t6 = time.perf_counter()
continuation.locate_fold(m, "Omega2")
t7 = time.perf_counter()
for a, b in ((t0, t1), (t1, t2), (t2, t3), (t3, t4), (t4, t5), (t5, t6), (t6, t7)):
    print(b - a)
"""

IMPORT_ONLY = """
import time
t0 = time.perf_counter()
import contin
print(time.perf_counter() - t0)
"""


def importtime(module: str, top: int = 12) -> list[dict[str, Any]]:
    """The heaviest imports (cumulative, us) of ``import module`` in a fresh interpreter."""
    rows = []
    for line in _importtime_lines(module):
        m = re.match(r"import time:\s+(\d+)\s+\|\s+(\d+)\s+\|(\s*)(\S+)", line)
        if m:
            rows.append({"self_us": int(m.group(1)), "cumulative_us": int(m.group(2)),
                         "depth": len(m.group(3)) // 2, "module": m.group(4)})
    # top-level-ish packages by cumulative time (depth <= 2 keeps the report readable)
    rows = [x for x in rows if x["depth"] <= 2]
    return sorted(rows, key=lambda x: -x["cumulative_us"])[:top]


def _importtime_lines(module: str) -> list[str]:
    p = subprocess.run([sys.executable, "-X", "importtime", "-c", f"import {module}"],
                       capture_output=True, text=True, env=dict(os.environ), timeout=120)
    return p.stderr.splitlines()


def run(ctx: Context) -> dict[str, Any]:
    n = 2 if ctx.quick else 5
    imp = child_seconds(IMPORT_ONLY, repeats=n)
    stages = child_seconds(CODE, repeats=1 if ctx.quick else 3)
    return {"import_contin_s": imp["median_s"][0], "import_runs_s": [r[0] for r in imp["runs_s"]],
            "stages": dict(zip(STAGES, stages["median_s"])), "stage_runs_s": stages["runs_s"],
            "importtime_contin_cli": importtime("contin.cli"),
            "importtime_contin": importtime("contin")}


def targets(r: dict[str, Any]) -> list[dict[str, Any]]:
    return [target("`import contin` in a fresh interpreter", r["import_contin_s"], TARGETS["import_s"], "s",
                   note="startup")]


def report(r: dict[str, Any]) -> list[str]:
    t = targets(r)[0]
    L = ["", "(start-up) inside a fresh interpreter, warm cache (medians)"]
    L.append(f"   {'import contin':<52}{fmt_t(r['import_contin_s']):>10}   target <= {TARGETS['import_s']:g} s  "
             f"{'ok' if t['met'] else 'MISSED'}")
    total = 0.0
    for k, v in r["stages"].items():
        total += v
        L.append(f"   {k:<52}{fmt_t(v):>10}   (cumulative {fmt_t(total)})")
    L.append("   heaviest imports of `import contin.cli` (python -X importtime, cumulative):")
    for x in r["importtime_contin_cli"][:10]:
        L.append(f"   {'  ' * x['depth']}{x['module']:<50}{fmt_t(x['cumulative_us'] * 1e-6):>10}")
    return L
