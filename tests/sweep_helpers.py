"""Jobs for tests/test_sweep.py that must be importable by worker and child processes
(the kill-and-resume test runs a sweep in a subprocess with this folder on its path)."""
from __future__ import annotations

import dataclasses
import time

from contin.sweep import FoldJob


@dataclasses.dataclass(frozen=True)
class SlowFoldJob(FoldJob):
    """A FoldJob that sleeps ``delay`` seconds before each task (so that a sweep can be
    killed while it runs); its results are those of FoldJob."""

    delay: float = 0.0

    def solve(self, state, task, memory):
        time.sleep(self.delay)
        return super().solve(state, task, memory)


def broken_factory(**kwargs):
    raise RuntimeError("this model cannot be built")


def impact_oscillator(**values):
    """The forced oscillator with a stop of tests/test_model_language.py (a second model:
    its grazing is an orbit touching the impact surface inside a segment)."""
    from test_model_language import oscillator
    return oscillator(**values)
