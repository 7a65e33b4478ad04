"""(5) Cold start: ``contin fold drillstring --param Omega2 --json`` as a whole fresh process,
with an empty and with a warm compiled-function cache (``CONTIN_CACHE_DIR``), interleaved, and
the import floor (``python -c 'import contin.continuation, contin.models.drillstring'``)."""
from __future__ import annotations

import os
import shutil
import statistics
import sys
import tempfile
from pathlib import Path
from typing import Any

from bench.common import (TARGETS, Context, cache_state, contin_script, fmt_e, fmt_t, parse_value,
                          run_child, status, target, wait_for_compiles)

NAME = "cold_start"

FALLBACK_CODE = ("from contin.models import drillstring; from contin import continuation; "
                 "print(continuation.locate_fold(drillstring.pendulum(), 'Omega2').value)")


def run(ctx: Context) -> dict[str, Any]:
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
    if base_env.pop("PYTHONDONTWRITEBYTECODE", None):
        # a user's Python caches compiled bytecode; this machine's environment turns that off
        # (every run would compile contin's sources again, ~0.1 s)
        notes.append("PYTHONDONTWRITEBYTECODE unset for the timed runs (Python's default)")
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


def targets(r: dict[str, Any]) -> list[dict[str, Any]]:
    return [target("`contin fold ...` whole process, warm cache", r["warm"]["median_s"], TARGETS["cli_warm_s"],
                   "s", note="cold_start"),
            target("`contin fold ...` whole process, empty cache", r["empty"]["median_s"], TARGETS["cli_cold_s"],
                   "s", note="cold_start")]


def report(cs: dict[str, Any]) -> list[str]:
    L: list[str] = []
    t_warm, t_empty = targets(cs)
    L.append("")
    L.append(f"(5) cold start: fresh process `{cs['command']}` ({cs['how']}), CONTIN_COMPILE={cs['CONTIN_COMPILE']}")
    for note in cs["notes"]:
        L.append(f"   NOTE: {note}")
    e, w = cs["empty"], cs["warm"]
    L.append(f"{'':<22}{'median':>10}{'cpu':>10}{'runs':>6}{'ok':>4}{'peak RSS':>11}{'fold err':>10}{'target':>9}")
    L.append(f"{'empty cache':<22}{fmt_t(e['median_s']):>10}{fmt_t(e['cpu_median_s']):>10}{e['runs']:>6}{e['ok']:>4}"
             f"{e['rss_peak_mb']:>8.0f} MB{fmt_e(e['fold_error']):>10}{'<= 1 s':>9}  "
             f"{status(t_empty['met'])}")
    L.append(f"{'warm cache':<22}{fmt_t(w['median_s']):>10}{fmt_t(w['cpu_median_s']):>10}{w['runs']:>6}{w['ok']:>4}"
             f"{w['rss_peak_mb']:>8.0f} MB{fmt_e(w['fold_error']):>10}{'<= 0.3 s':>9}  "
             f"{status(t_warm['met'])}")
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
    return L
