"""Reliability in hard parameter regions and under failure: step-size independence of the
fold, corrector failures that end a branch without losing it, branches that stay on their
object with large steps, atomic writes, Ctrl-C, and byte-identical output.

References are independent of contin (``tests/reference.py``): the k2 = 0 closed form
and the brute-force event-driven simulator.
"""
from __future__ import annotations

import contextlib
import io
import os
import signal
import stat
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from script_helpers import contin_script, cpu_seconds, signals_as_a_terminal_has_them
import reference as R
from contin import (Branch, ContinuationOptions, ConvergenceError, cli, continuation,
                    load_branches, pseudo_arclength as pal, save_branches)
import contin.branch as branch_module
from contin.models import drillstring
from contin.system import System

CONVS = R.CONVENTIONS
OMEGA2_FOLD = 5.226288804945475          # closed form, k2 = 0 (reference/model.md)
LOCATE = 1e-9                            # the fold to this, whatever the step size


def rel(a, b):
    return abs(a - b) / abs(b)


@pytest.fixture(scope="module")
def c1_fold():
    return {conv: R.ClosedForm(conv).fold("c1").value for conv in CONVS}


def run_cli(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()


# ====================================================================== step-size sweep
STEPS = [float(s) for s in np.geomspace(1e-4, 0.25, 8)]          # initial steps
FIXED = [float(s) for s in np.geomspace(1e-3, 0.25, 6)]          # step = max_step


def _the_fold(b, value, tol=LOCATE):
    """Exactly one fold on the branch, it ends it, and it is at ``value``."""
    folds = b.special_points("fold")
    assert len(folds) == 1, (b.stop_reason, [s.label for s in b.special])
    f = folds[0]
    assert f.index == len(b) - 1 and b.labels[-1] == "fold"
    assert abs(f.value - value) < tol, (f.value, value, f.value - value)
    return f


@pytest.mark.parametrize("conv", CONVS)
@pytest.mark.parametrize("step", STEPS, ids=[f"{s:.1e}" for s in STEPS])
def test_fold_found_for_every_initial_step(conv, step, c1_fold):
    """Initial step from 1e-4 to the maximum step: the Omega2 fold (and the c1 fold at
    Omega2 = 4.6) is found, once, and located to 1e-9 of the closed form."""
    m = drillstring.pendulum(conv)
    opts = ContinuationOptions(step=step)
    b = continuation.branch(m, "stick-slip", "Omega2", 4.0, 7.0, options=opts)
    f = _the_fold(b, OMEGA2_FOLD)
    assert abs(f.slip_time - R.SLIP_TIME_FOLD) < 1e-8
    assert np.all(np.diff(b.values()) > 0)           # straight to the fold, no backtracking
    b = continuation.branch(m, "stick-slip", "c1", 42.0, 80.0, options=opts)
    _the_fold(b, c1_fold[conv])
    sp = continuation.locate_fold(m, "Omega2", bounds=(4.0, 7.0), options=opts)
    assert abs(sp.value - OMEGA2_FOLD) < LOCATE


@pytest.mark.parametrize("conv", CONVS)
@pytest.mark.parametrize("step", FIXED, ids=[f"{s:.1e}" for s in FIXED])
def test_fold_found_with_constant_steps(conv, step, c1_fold):
    """No step-size adaptation at all (step = max_step): still one fold, to 1e-9."""
    m = drillstring.pendulum(conv)
    opts = ContinuationOptions(step=step, max_step=step, max_points=10 ** 6)
    _the_fold(continuation.branch(m, "stick-slip", "Omega2", 4.0, 7.0, options=opts), OMEGA2_FOLD)
    _the_fold(continuation.branch(m, "stick-slip", "c1", 42.0, 80.0, options=opts), c1_fold[conv])


# ====================================================================== corrector failures
SMALL = ContinuationOptions(max_step=0.01)     # enough points (and Newton calls) to cut into
class FailingNewton:
    """``pseudo_arclength.newton`` (and the fused step ``System.step``) that, once armed, lets ``ok`` more calls through and then
    fails every call (ConvergenceError), or raises KeyboardInterrupt once (one Ctrl-C)."""

    def __init__(self, ok: int, interrupt: bool = False):
        self.real = pal.newton
        self.real_step = System.step
        self.ok = ok
        self.interrupt = interrupt
        self.armed = False
        self.calls = 0
        self.fired = 0

    def _gate(self):
        if self.armed:
            self.calls += 1
            if self.calls > self.ok and not (self.interrupt and self.fired):
                self.fired += 1
                if self.interrupt:
                    raise KeyboardInterrupt
                raise ConvergenceError("forced failure")

    def __call__(self, *a, **k):
        self._gate()
        return self.real(*a, **k)

    def step(self, system, *a, **k):
        """The fused pseudo-arclength step (System.step), the other seam of the corrector."""
        self._gate()
        return self.real_step(system, *a, **k)


@pytest.fixture
def failing(monkeypatch):
    """Factory: patch newton; arm it when ``arm_in`` (a continuation function) is entered
    (the ``nth`` time), so that starting points elsewhere are unaffected."""
    def make(ok, interrupt=False, arm_in="branch", nth=1):
        fn = FailingNewton(ok, interrupt)
        monkeypatch.setattr(pal, "newton", fn)
        monkeypatch.setattr(System, "step", lambda self, *a, **k: fn.step(self, *a, **k))
        real = getattr(continuation, arm_in)
        seen = [0]

        def armed(*a, **k):
            seen[0] += 1
            if seen[0] == nth:
                fn.armed = True
            return real(*a, **k)
        monkeypatch.setattr(continuation, arm_in, armed)
        return fn
    return make


def _check_on_cycle(b, conv, rows):
    """The points are genuine stick-slip cycles (period against brute-force simulation)."""
    for i in rows:
        per = R.Pendulum(conv, **b.parameters_at(i)).period()
        assert per is not None and rel(b.summary("period")[i], per.period) < 1e-8, i


def test_corrector_failure_keeps_the_branch(failing):
    """Newton fails for good after a few steps: the step is halved down to the minimum,
    then the branch ends there with what was computed, and says where."""
    fn = failing(ok=40)
    m = drillstring.pendulum("printed")
    b = continuation.branch(m, "stick-slip", "Omega2", 4.0, 7.0, options=SMALL)
    assert fn.fired > 10                                     # halved many times before giving up
    v = b.values()
    assert b.stop_reason == f"corrector failed at Omega2={v[-1]:.10g}"
    assert len(b) >= 5 and np.all(np.diff(v) > 0) and v[-1] < OMEGA2_FOLD
    assert not b.special_points("fold") and not b.interrupted
    _check_on_cycle(b, "printed", [0, len(b) // 2, len(b) - 1])


@pytest.mark.parametrize("kw", [dict(max_angle=0.05, min_step=0.05, step=0.05),
                                dict(max_newton=2, min_step=0.02, step=0.02, max_step=0.02)],
                         ids=["large-min-step", "tiny-max-newton"])
def test_corrector_failure_from_options(kw):
    """A real failure: a large minimum step with a small turning angle, or two Newton
    iterations at a fixed step, cannot follow the stick-slip branch in k2 towards its
    fold (printed convention); the branch ends at the last good point."""
    m = drillstring.pendulum("printed")
    opts = ContinuationOptions(**kw)
    b = continuation.branch(m, "stick-slip", "k2", 0.0, -1.0, options=opts)
    k2 = b.values()
    assert b.stop_reason == f"corrector failed at k2={k2[-1]:.10g}", b.stop_reason
    assert len(b) > 10 and np.all(np.diff(k2) < 0)
    _check_on_cycle(b, "printed", [1, len(b) - 1])
    # the default options go on to the fold, through the points kept here
    full = continuation.branch(m, "stick-slip", "k2", 0.0, -1.0)
    assert full.special_points("fold") and full.values()[-1] < k2[-1]


def test_cli_writes_branch_ended_by_corrector_failure(failing, tmp_path):
    fn = failing(ok=30)
    out = tmp_path / "partial.json"
    code, stdout, err = run_cli(["branch", "drillstring", "--param", "Omega2", "--from", 4,
                                 "--to", 7, "--object", "stick-slip", "--max-step", 0.01,
                                 "--out", out])
    assert code == 0 and err == "", err
    (b,) = load_branches(out)
    assert fn.fired and b.stop_reason.startswith("corrector failed at Omega2=")
    assert f"stick-slip: {b.stop_reason} ({len(b)} points)" in stdout
    assert f"wrote 1 branch to {out}" in stdout


# ====================================================================== staying on the branch
@pytest.mark.parametrize("conv", CONVS)
@pytest.mark.parametrize("param, start, stop", [("Omega2", 1.0, 7.0), ("k1", 473.0, 150.0),
                                                ("J1", 374.0, 2000.0)])
@pytest.mark.parametrize("step", [1.0, 3.0])
def test_large_steps_stay_on_the_stick_slip_cycle(conv, param, start, stop, step):
    """Steps far larger than the default: every accepted point is the stick-slip cycle
    (period against brute-force simulation: no jump to another solution), and the
    parameter moves one way."""
    m = drillstring.pendulum(conv)
    opts = ContinuationOptions(step=step, max_step=step, max_angle=min(3.0, 0.5 * step + 0.5))
    b = continuation.branch(m, "stick-slip", param, start, stop, options=opts)
    v = b.values()
    assert len(b) >= 3
    d = np.sign(stop - start)
    assert np.all(np.diff(v) * d > 0)
    rows = [i for i in range(len(b)) if b.labels[i] != "fold"]
    _check_on_cycle(b, conv, rows)


@pytest.mark.parametrize("conv", CONVS)
@pytest.mark.parametrize("param, start, stop", [("Omega2", 1.0, 7.0), ("k1", 473.0, 150.0),
                                                ("J1", 374.0, 2000.0), ("k2", -0.5, 1.5)])
def test_summaries_continuous_along_branches(conv, param, start, stop):
    """No sudden jump in any summary of any object: each step changes it by a fraction of
    its range over the branch (a constant summary only by round-off)."""
    bs = continuation.follow(drillstring.pendulum(conv), param, start, stop)
    assert set(bs) == {"fixed-point", "stick-slip", "unstable"}
    for name, b in bs.items():
        assert len(b) >= 5, name
        for key in ("period", "time:slip", "bit_speed_max", "twist_max", "twist_min", "torque_start"):
            if key in b.summaries:
                y = b.summary(key)
                jump = np.max(np.abs(np.diff(y)))
                assert jump <= 0.25 * np.ptp(y) + 1e-8 * max(1.0, np.max(np.abs(y))), (name, key)


@pytest.mark.parametrize("conv", CONVS)
def test_large_steps_stay_on_the_unstable_cycle(conv):
    m = drillstring.pendulum(conv)
    b = continuation.branch(m, "unstable", "Omega2", 1.0, 7.0,
                            options=ContinuationOptions(step=2.0, max_step=2.0, max_angle=1.5))
    assert b.special_points("fold") and abs(b.special_points("fold")[0].value - OMEGA2_FOLD) < 1e-9
    for i in range(len(b) - 1):
        lo = R.Pendulum(conv, **b.parameters_at(i)).liftoff()
        assert rel(b.summary("torque_start")[i], lo.liftoff_torque) < 1e-8
        assert rel(b.summary("time:slip")[i], lo.slip_time) < 1e-8


# ====================================================================== atomic writes
@pytest.fixture(scope="module")
def short_branch():
    return continuation.branch(drillstring.pendulum(), "stick-slip", "Omega2", 4.0, 4.4)


def _listing(d: Path) -> list[str]:
    return sorted(os.listdir(d))


@pytest.mark.parametrize("ext", ["json", "csv"])
def test_failed_rename_leaves_old_file(short_branch, tmp_path, monkeypatch, ext):
    path = tmp_path / f"b.{ext}"
    path.write_text("old content\n")

    def refuse(src, dst):
        raise PermissionError(13, "Permission denied", str(src))
    monkeypatch.setattr(branch_module.os, "replace", refuse)
    for write in (short_branch.save, lambda p: save_branches([short_branch], p)):
        with pytest.raises(PermissionError) as info:
            write(path)
        assert info.value.filename == str(path)                 # the culprit, not the temp file
        assert path.read_text() == "old content\n"
        assert _listing(tmp_path) == [f"b.{ext}"]               # no temporary file left


@pytest.mark.parametrize("ext", ["json", "csv"])
def test_failed_serialisation_writes_nothing(short_branch, tmp_path, monkeypatch, ext):
    def boom(*a, **k):
        raise RuntimeError("serializer failed")
    monkeypatch.setattr(branch_module.json, "dumps", boom)
    monkeypatch.setattr(branch_module, "branches_to_csv", boom)
    path = tmp_path / f"b.{ext}"
    with pytest.raises(RuntimeError, match="serializer failed"):
        short_branch.save(path)
    assert _listing(tmp_path) == []
    path.write_text("old\n")
    with pytest.raises(RuntimeError, match="serializer failed"):
        save_branches([short_branch], path)
    assert path.read_text() == "old\n" and _listing(tmp_path) == [f"b.{ext}"]


@pytest.mark.parametrize("failure", [OSError(28, "No space left on device"), KeyboardInterrupt()])
def test_failure_while_writing_leaves_no_partial_file(short_branch, tmp_path, monkeypatch, failure):
    """The disk fills up (or Ctrl-C) after part of the text was written."""
    real_fdopen = os.fdopen

    class Half:
        def __init__(self, fh):
            self.fh = fh

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.fh.close()
            return False

        def write(self, text):
            self.fh.write(text[: len(text) // 2])
            self.fh.flush()
            raise failure

        def __getattr__(self, name):
            return getattr(self.fh, name)

    monkeypatch.setattr(branch_module.os, "fdopen", lambda *a, **k: Half(real_fdopen(*a, **k)))
    path = tmp_path / "b.json"
    path.write_text("old\n")
    with pytest.raises(type(failure)):
        short_branch.save(path)
    assert path.read_text() == "old\n"
    assert _listing(tmp_path) == ["b.json"]
    path.unlink()
    with pytest.raises(type(failure)):
        short_branch.save(path)
    assert _listing(tmp_path) == []


def test_written_file_mode(short_branch, tmp_path):
    """A new file gets the usual mode (0o666 less the umask), a replaced one keeps its own
    (the temporary file alone would be 0o600)."""
    mask = os.umask(0o022)
    os.umask(mask)
    new = tmp_path / "new.json"
    short_branch.save(new)
    assert stat.S_IMODE(new.stat().st_mode) == 0o666 & ~mask
    kept = tmp_path / "kept.csv"
    kept.write_text("x\n")
    kept.chmod(0o640)
    short_branch.save(kept)
    assert stat.S_IMODE(kept.stat().st_mode) == 0o640
    assert len(Branch.load(kept)) == len(short_branch)


def test_cli_write_failure_keeps_old_file(tmp_path, monkeypatch):
    out = tmp_path / "b.csv"
    out.write_text("old\n")

    def refuse(src, dst):
        raise OSError(28, "No space left on device", str(src))
    monkeypatch.setattr(branch_module.os, "replace", refuse)
    code, stdout, err = run_cli(["branch", "drillstring", "--param", "Omega2", "--from", 4,
                                 "--to", 4.3, "--object", "fixed-point", "--out", out])
    assert code == 2
    assert err == f"contin: cannot write {out}: No space left on device\n"
    assert out.read_text() == "old\n" and _listing(tmp_path) == ["b.csv"]


def test_csv_without_row_counts_still_loads(short_branch, tmp_path):
    """Files written before the ``rows``/``branches`` columns existed load as before."""
    import csv
    fp = continuation.branch(drillstring.pendulum(), "fixed-point", "Omega2", 4.0, 4.4)
    new = tmp_path / "new.csv"
    save_branches([short_branch, fp], new)
    rows = list(csv.reader(io.StringIO(new.read_text())))
    assert rows[0][-2:] == ["rows", "branches"]
    old = tmp_path / "old.csv"
    with open(old, "w", newline="") as fh:
        csv.writer(fh, lineterminator="\n").writerows([r[:-2] for r in rows])
    a, b = load_branches(new), load_branches(old)
    assert [len(x) for x in a] == [len(x) for x in b] == [len(short_branch), len(fp)]
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.P, y.P)
        assert x.stop_reason == y.stop_reason


def test_empty_branch_round_trip(short_branch, tmp_path):
    """A branch without points (e.g. cut before its first) survives JSON; CSV refuses it."""
    d = short_branch.to_dict()
    for key in ("parameters", "unknowns", "stable", "multipliers_re", "multipliers_im",
                "newton_iterations", "label"):
        d["points"][key] = []
    d["summaries"] = {k: [] for k in d["summaries"]}
    d["special_points"] = []
    empty = Branch.from_dict(d)
    assert len(empty) == 0 and empty.U.shape[0] == 0
    empty.save(tmp_path / "e.json")
    assert len(Branch.load(tmp_path / "e.json")) == 0
    with pytest.raises(branch_module.FileFormatError, match="has no points"):
        empty.save(tmp_path / "e.csv")
    assert _listing(tmp_path) == ["e.json"]


# ====================================================================== Ctrl-C
def test_interrupted_property():
    def b(reason):
        return Branch(model="m", variant="", object="o", kind="k", free=["a"], parameter_names=["a"],
                      unknown_names=[], P=np.zeros((1, 1)), U=np.zeros((1, 0)), summaries={},
                      stable=[True], multipliers=np.zeros((1, 0)), newton_iterations=[0],
                      labels=[""], special=[], stop_reason=reason)
    assert b("interrupted at a=1").interrupted
    assert b("low end: interrupted at a=1; high end: a reached its bound 2").interrupted
    assert b("low end: a reached its bound 0; high end: interrupted at a=1").interrupted
    assert not b("a reached its bound 2").interrupted
    assert not b("low end: a reached its bound 0; high end: a reached its bound 2").interrupted
    assert b("towards a=1: interrupted at a=0.5; towards a=2: a reached its bound 2").interrupted
    assert b("towards a=1: a reached its bound 1; towards a=2: interrupted at a=1.5").interrupted


def test_ctrl_c_in_branch_returns_partial(failing):
    fn = failing(ok=25, interrupt=True)
    m = drillstring.pendulum("printed")
    b = continuation.branch(m, "stick-slip", "Omega2", 4.0, 7.0, options=SMALL)
    assert fn.fired == 1 and b.interrupted
    assert b.stop_reason == f"interrupted at Omega2={b.values()[-1]:.10g}"
    assert len(b) >= 3
    _check_on_cycle(b, "printed", [len(b) - 1])


@pytest.mark.parametrize("ext", ["json", "csv"])
def test_cli_branch_ctrl_c_writes_partial(failing, tmp_path, ext):
    """Ctrl-C during the second object: the first branch and the cut one are written,
    the third object is not started; exit 130 and one line on stderr."""
    failing(ok=20, interrupt=True, arm_in="branch", nth=2)
    out = tmp_path / f"b.{ext}"
    code, stdout, err = run_cli(["branch", "drillstring", "--param", "Omega2", "--from", 4,
                                 "--to", 7, "--max-step", 0.01, "--out", out])
    assert code == 130 and stdout == ""
    bs = load_branches(out)
    n = sum(len(b) for b in bs)
    assert err == f"interrupted: wrote {n} points to {out}\n"
    assert [b.object for b in bs] == ["fixed-point", "stick-slip"]
    assert not bs[0].interrupted and bs[1].interrupted
    assert bs[1].stop_reason.startswith("interrupted at Omega2=")
    assert _listing(tmp_path) == [out.name]


def test_cli_branch_ctrl_c_without_out(failing, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    failing(ok=20, interrupt=True)
    code, stdout, err = run_cli(["branch", "drillstring", "--param", "Omega2", "--from", 4,
                                 "--to", 7, "--object", "stick-slip", "--max-step", 0.01])
    assert (code, stdout, err) == (130, "", "interrupted\n")
    assert _listing(tmp_path) == []


def test_cli_fold_curve_ctrl_c_writes_partial(failing, tmp_path):
    failing(ok=30, interrupt=True, arm_in="fold_curve")
    out = tmp_path / "curve.csv"
    code, stdout, err = run_cli(["fold-curve", "drillstring", "--params", "k2", "Omega2",
                                 "--from", 0, "--to", 0.9, "--max-step", 0.01, "--out", out])
    assert code == 130 and stdout == ""
    (b,) = load_branches(out)
    assert err == f"interrupted: wrote {len(b)} points to {out}\n"
    assert b.interrupted and b.free == ["k2", "Omega2"] and len(b) >= 3
    k2 = b.values("k2")
    assert k2[0] == 0.0 and np.all(np.diff(k2) > 0) and k2[-1] < 0.9


def test_fold_curve_stops_after_ctrl_c_in_first_direction(failing):
    """Ctrl-C while the low end is traced: the high end is not started."""
    m = drillstring.pendulum("printed")
    fold = continuation.locate_fold(m, "Omega2", bounds=(4.0, 7.0))
    fn = failing(ok=30, interrupt=True, arm_in="fold_curve")
    curve = continuation.fold_curve(m, fold, "k2", bounds=(-0.2, 0.9), options=SMALL)
    assert fn.fired == 1 and curve.interrupted
    assert curve.stop_reason.startswith("low end: interrupted at k2=")
    assert curve.values("k2").max() <= 0.0, curve.stop_reason     # nothing traced above k2 = 0


def test_locate_fold_stops_after_ctrl_c(failing):
    """Ctrl-C in the first search direction: the other one is not searched."""
    m = drillstring.pendulum("printed", Omega2=4.0)
    fn = failing(ok=5, interrupt=True, arm_in="locate_fold")
    with pytest.raises(KeyboardInterrupt):
        continuation.locate_fold(m, "Omega2", bounds=(1.0, 7.0))
    assert fn.calls <= 6


def test_branch_seeded_between_stops_after_ctrl_c(failing):
    """A branch seeded between start and stop is traced both ways: after Ctrl-C in the
    first direction the second is not started."""
    m = drillstring.pendulum("printed")
    fn = failing(ok=30, interrupt=True)
    b = continuation.branch(m, "stick-slip", "Omega2", 1e-6, 6.0, options=SMALL)
    assert fn.fired == 1 and b.interrupted
    assert fn.calls - fn.ok <= 5, b.stop_reason       # the other direction was not traced


def _interrupt(argv, cpu: float, presses: int = 1, sig=signal.SIGINT):
    """Run the script; once it has used ``cpu`` CPU seconds press Ctrl-C ``presses`` times
    (0.2 s apart).  If it is still running 60 s later (CasADi has been seen to swallow a
    SIGINT that lands inside its calls), press twice more: the third Ctrl-C stops it."""
    env = dict(os.environ, CONTIN_COMPILE=os.environ.get("CONTIN_COMPILE", "off"))
    p = subprocess.Popen([contin_script()] + [str(a) for a in argv], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=env,
                         preexec_fn=signals_as_a_terminal_has_them)
    deadline = time.monotonic() + 60
    while p.poll() is None and cpu_seconds(p.pid) < cpu and time.monotonic() < deadline:
        time.sleep(0.02)
    for k in range(presses):
        if p.poll() is None:
            p.send_signal(sig)
            time.sleep(0.2)
    try:
        p.wait(timeout=60)
    except subprocess.TimeoutExpired:
        for _ in range(2):
            p.send_signal(sig)
            time.sleep(0.5)
        try:
            p.wait(timeout=60)
        except subprocess.TimeoutExpired:     # pragma: no cover - never seen
            p.kill()
    out, err = p.communicate(timeout=60)
    return p.returncode, out, err


SCRIPT_CASES = [
    (["branch", "drillstring", "--param", "Omega2", "--from", 4, "--to", 5, "--object", "stick-slip"],
     "json", 1),
    (["fold-curve", "drillstring", "--params", "k2", "Omega2", "--from", 0, "--to", 0.9], "csv", 1),
    (["branch", "drillstring", "--param", "k1", "--from", 473, "--to", 300, "--object", "stick-slip"],
     "csv", 2),
]


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc to time the interrupt")
@pytest.mark.parametrize("command, ext, presses", SCRIPT_CASES,
                         ids=["branch", "fold-curve", "branch-pressed-twice"])
def test_script_ctrl_c_writes_partial_and_exits_130(tmp_path, command, ext, presses):
    """A real SIGINT to the installed script during a long continuation (tiny steps):
    the points computed so far are written, exit 130, one line on stderr.  Pressing twice
    does not lose them."""
    out = tmp_path / f"partial.{ext}"
    argv = command + ["--max-step", "1e-6", "--max-points", "100000", "--out", out]
    for cpu in (2.0, 3.0):
        code, stdout, err = _interrupt(argv, cpu, presses)
        if err != "interrupted\n":           # not too early, before the continuation started
            break
    assert code == 130, err
    assert stdout == ""
    bs = load_branches(out)
    n = sum(len(b) for b in bs)
    assert err == f"interrupted: wrote {n} points to {out}\n"
    assert n >= 10 and bs[-1].interrupted and "interrupted at" in bs[-1].stop_reason
    assert _listing(tmp_path) == [out.name]


SIGNAL_CASES = [(signal.SIGTERM, 143, "terminated (SIGTERM)", "json", 0),
                (signal.SIGHUP, 129, "hung up (SIGHUP)", "csv", 0),
                (signal.SIGTERM, 143, "terminated (SIGTERM)", "csv", 1)]


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc to time the signal")
@pytest.mark.parametrize("sig, code, word, ext, case", SIGNAL_CASES,
                         ids=["SIGTERM-branch", "SIGHUP-branch", "SIGTERM-fold-curve"])
def test_script_sigterm_sighup_write_partial(tmp_path, sig, code, word, ext, case):
    """What batch schedulers send (SIGTERM at the time limit, SIGHUP when the session
    ends) is handled like Ctrl-C: the partial result written, one line, exit 128 + signal."""
    out = tmp_path / f"partial.{ext}"
    argv = SCRIPT_CASES[case][0] + ["--max-step", "1e-6", "--max-points", "100000", "--out", out]
    for cpu in (2.0, 3.0):
        got, stdout, err = _interrupt(argv, cpu, 1, sig)
        if err != f"{word}\n":
            break
    assert got == code, err
    assert stdout == ""
    bs = load_branches(out)
    n = sum(len(b) for b in bs)
    assert err == f"{word}: wrote {n} points to {out}\n"
    assert n >= 10 and bs[-1].interrupted
    assert _listing(tmp_path) == [out.name]


def test_signal_before_the_computation_exits_with_its_code(tmp_path):
    """A SIGTERM during start-up (nothing computed yet): one line, exit 143, no file."""
    from contin import cli
    import threading

    def later():
        time.sleep(0.3)
        os.kill(os.getpid(), signal.SIGTERM)

    t = threading.Thread(target=later)
    t.start()
    try:
        code = cli.main(["branch", "drillstring", "--param", "Omega2", "--from", "4", "--to", "5",
                         "--object", "stick-slip", "--max-step", "1e-6", "--max-points", "100000"])
    finally:
        t.join()
    assert code == 143
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL     # restored after main


# ====================================================================== determinism
@pytest.mark.parametrize("ext", ["json", "csv"])
def test_same_command_same_bytes(tmp_path, ext):
    """The same command twice, in this process (warm caches) and in a fresh one, writes
    byte-identical files."""
    cmd = ["branch", "drillstring", "--param", "Omega2", "--from", 4, "--to", 5.5,
           "--set", "k2=0.3", "--convention", "physical"]
    files = [tmp_path / f"run{k}.{ext}" for k in range(3)]
    for f in files[:2]:
        code, _, err = run_cli(cmd + ["--out", f])
        assert code == 0, err
    env = dict(os.environ, CONTIN_COMPILE=os.environ.get("CONTIN_COMPILE", "off"))
    p = subprocess.run([contin_script()] + [str(a) for a in cmd] + ["--out", str(files[2])],
                       capture_output=True, text=True, timeout=120, env=env)
    assert p.returncode == 0, p.stderr
    data = [f.read_bytes() for f in files]
    assert data[0] == data[1] == data[2]
    assert len(load_branches(files[0])) == 3


def test_fold_curve_same_bytes(tmp_path):
    cmd = ["fold-curve", "drillstring", "--params", "c1", "Omega2", "--from", 30, "--to", 60]
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    assert run_cli(cmd + ["--out", a])[0] == 0
    assert run_cli(cmd + ["--out", b])[0] == 0
    assert a.read_bytes() == b.read_bytes()
