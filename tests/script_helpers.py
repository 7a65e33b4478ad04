"""Helpers shared by the tests that run the installed ``contin`` script."""
from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

import pytest


def contin_script() -> str:
    """Path of the installed ``contin`` script (skips the test where there is none)."""
    exe = Path(sys.executable).with_name("contin")
    if exe.exists():
        return str(exe)
    found = shutil.which("contin")
    if not found:
        pytest.skip("the contin script is not installed (pip install -e .)")
    return found


def cpu_seconds(pid: int) -> float:
    """CPU time (user + system, s) used so far by process ``pid`` (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def signals_as_a_terminal_has_them() -> None:
    """``preexec_fn`` of a child that the test interrupts: Ctrl-C and SIGHUP delivered as in a
    terminal, even where this test run inherited them ignored (a suite started in the
    background by a non-interactive shell ignores SIGINT, and so would every child)."""
    import signal
    for s in (signal.SIGINT, signal.SIGHUP):
        signal.signal(s, signal.SIG_DFL)
