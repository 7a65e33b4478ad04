"""Draw one target in the current process (the unit of work of ``python -m figures``)."""
from __future__ import annotations

import time
import traceback
from pathlib import Path

from .cache import ROOT

DEFAULT_OUT = ROOT / "docs" / "figures"


def report_path(out: Path) -> Path:
    """docs/reproduction.md for the default output folder, else OUT/reproduction.md."""
    return ROOT / "docs" / "reproduction.md" if out.resolve() == DEFAULT_OUT.resolve() else out / "reproduction.md"


def run_target(name: str, out: str, quick: bool, formats: tuple, cache_dir: str, use_cache: bool):
    """Draw one figure (or write the report) in this process; returns (name, seconds, files, error)."""
    t0 = time.perf_counter()
    try:
        from . import cache
        cache.configure(cache_dir, use_cache)
        from .plots import FIGURES, Context
        ctx = Context(Path(out), quick, formats)
        if name == "report":
            from .report import write_report
            files = [write_report(ctx, report_path(Path(out)))]
        else:
            files = FIGURES[name](ctx)
        return name, time.perf_counter() - t0, files, None
    except Exception:
        return name, time.perf_counter() - t0, [], traceback.format_exc()


