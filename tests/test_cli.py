"""The ``contin`` command line: output, files, exit codes, one-line errors.

Most tests drive :func:`contin.cli.main` in-process; a few run the installed
``contin`` script to prove the entry point works.
"""
from __future__ import annotations

import csv
import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import contin
from contin import cli

import numpy as np

from script_helpers import contin_script, cpu_seconds, signals_as_a_terminal_has_them
import reference         # the independent closed form and simulator (tests/reference.py)

R = reference

OMEGA2_FOLD = 5.2262888049454          # closed form / AUTO-07p, k2 = 0 (docs: reference/model.md)
SLIP_TIME_FOLD = 4.9167089224
FOLD_KEYS = {"model", "convention", "param", "value", "parameters", "slip_time", "period",
             "object", "label", "segment_times", "passed"}
PARAMS = {"J1", "c1", "k1", "k2", "Omega2", "Tbs", "Tbd"}


def run(capsys, *argv):
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line(err: str) -> None:
    assert err.endswith("\n") and err.count("\n") == 1, repr(err)
    assert "Traceback" not in err


# ---------------------------------------------------------------------- fold
def fold_json(capsys, *extra):
    param = () if "--param" in extra else ("--param", "Omega2")
    code, out, err = run(capsys, "fold", "drillstring", *param, "--json", *extra)
    assert code == 0, err
    assert err == ""
    assert out.count("\n") == 1                      # exactly one JSON object, one line
    return json.loads(out)


def test_fold_json_value_and_keys(capsys):
    d = fold_json(capsys)
    assert set(d) == FOLD_KEYS
    assert d["model"] == "drillstring" and d["convention"] == "printed" and d["param"] == "Omega2"
    assert abs(d["value"] - OMEGA2_FOLD) < 1e-9
    assert set(d["parameters"]) == PARAMS
    assert d["parameters"]["Omega2"] == d["value"]
    assert d["parameters"]["Tbs"] == 2000.0 and d["parameters"]["Tbd"] == 4000.0
    assert abs(d["slip_time"] - SLIP_TIME_FOLD) < 1e-8
    assert math.isfinite(d["period"]) and d["period"] > d["slip_time"]
    assert all(isinstance(v, float) for v in (d["value"], d["slip_time"], d["period"]))
    assert d["object"] == "stick-slip" and d["label"] == "fold"
    assert set(d["segment_times"]) == {"slip", "stick"}
    assert d["segment_times"]["slip"] == d["slip_time"]
    assert d["segment_times"]["slip"] + d["segment_times"]["stick"] == pytest.approx(d["period"],
                                                                                     rel=1e-12)


def test_fold_json_physical_same_value(capsys):
    d = fold_json(capsys, "--convention", "physical")
    assert d["convention"] == "physical"
    assert (d["parameters"]["Tbs"], d["parameters"]["Tbd"]) == (4000.0, 2000.0)
    assert abs(d["value"] - OMEGA2_FOLD) < 1e-9
    assert abs(d["slip_time"] - SLIP_TIME_FOLD) < 1e-8


@pytest.mark.skipif(reference is None, reason="tests/reference.py (closed form) not available")
@pytest.mark.parametrize("convention", ["printed", "physical"])
@pytest.mark.parametrize("param", ["Omega2", "c1", "k1"])
def test_fold_json_matches_closed_form(capsys, convention, param):
    code, out, err = run(capsys, "fold", "drillstring", "--param", param, "--json",
                         "--convention", convention)
    assert code == 0, err
    d = json.loads(out)
    cf = reference.ClosedForm(convention).fold(param)
    assert abs(d["value"] - cf.value) < 1e-9 * max(1.0, abs(cf.value))
    assert abs(d["slip_time"] - cf.slip_time) < 1e-8


@pytest.mark.parametrize("convention, k2, expected", [
    ("printed", "0.9", 5.258), ("printed", "-0.2", 5.184), ("physical", "0.9", 4.873)])
def test_fold_set_k2_moves_the_fold(capsys, convention, k2, expected):
    d = fold_json(capsys, "--set", f"k2={k2}", "--convention", convention)
    assert d["parameters"]["k2"] == float(k2)
    assert abs(d["value"] - OMEGA2_FOLD) > 1e-2
    assert abs(d["value"] - expected) < 1.5e-3   # reference/model.md gives 3 decimals
    ref = R.Pendulum(convention, k2=float(k2)).fold_bisect("Omega2", 4.5, 6.0, tol=1e-11)
    assert abs(d["value"] - ref) < 1e-7          # and brute-force bisection many more


def test_fold_in_friction_torque(capsys):
    """The fold in Tbd (printed) over its default range, across the Tbd > Tbs condition."""
    d = fold_json(capsys, "--param", "Tbd")
    ref = R.Pendulum("printed").fold_bisect("Tbd", 3000, 5000, tol=1e-12)
    assert d["value"] == pytest.approx(ref, rel=1e-9)


def test_fold_report_and_range(capsys):
    code, out, err = run(capsys, "fold", "drillstring", "--param", "Omega2", "--from", "7", "--to", "5")
    assert code == 0 and err == ""
    assert "Omega2 = 5.22628880494" in out and "segment times: slip 4.91670892" in out
    assert "period" in out


@pytest.mark.parametrize("lo, hi", [("6", "7"), ("4", "5")])
def test_fold_not_in_range_exits_1(capsys, lo, hi):
    code, out, err = run(capsys, "fold", "drillstring", "--param", "Omega2", "--from", lo, "--to", hi,
                         "--json")
    assert code == 1
    assert out == ""
    assert_one_line(err)
    assert f"special point of stick-slip in Omega2 within [{lo}, {hi}]" in err


# ---------------------------------------------------------------------- branch
@pytest.fixture(scope="module")
def branch_files(tmp_path_factory):
    """One `contin branch` run per file type (in-process), the outputs kept."""
    d = tmp_path_factory.mktemp("branch")
    results = {}
    for ext in ("json", "csv"):
        path = d / f"branches.{ext}"
        import io
        from contextlib import redirect_stderr, redirect_stdout
        out, err = io.StringIO(), io.StringIO()
        with redirect_stdout(out), redirect_stderr(err):
            code = cli.main(["branch", "drillstring", "--param", "Omega2", "--from", "4", "--to", "7",
                             "--out", str(path)])
        results[ext] = (code, out.getvalue(), err.getvalue(), path)
    return results


def test_branch_table(branch_files):
    code, out, err, path = branch_files["json"]
    assert code == 0 and err == ""
    lines = out.splitlines()
    header = lines[1].split()
    assert header == ["object", "point", "Omega2", "bit_speed_max", "bit_speed_min", "stability", "label"]
    rows = [l.split() for l in lines[2:lines.index("")]]
    objects = [r[0] for r in rows]
    assert set(objects) == {"fixed-point", "stick-slip", "unstable"}
    folds = [r for r in rows if r[-1] == "fold"]
    assert {r[0] for r in folds} == {"stick-slip", "unstable"}
    for r in folds:
        assert abs(float(r[2]) - OMEGA2_FOLD) < 1e-8
    assert all(r[5] == "stable" for r in rows if r[0] in ("fixed-point", "stick-slip"))
    assert all(r[5] == "unstable" for r in rows if r[0] == "unstable")
    # after the table, one stop reason per branch
    tail = lines[lines.index("stop reasons:") + 1:]
    for name in ("fixed-point", "stick-slip", "unstable"):
        assert any(l.strip().startswith(f"{name}: ") for l in tail)
    assert "arrival of slip on stick became tangential" in out
    assert f"wrote 3 branches to {path}" in out
    # the table has one row per point of the saved branches
    assert len(rows) == sum(len(b) for b in contin.load_branches(path))


@pytest.mark.parametrize("ext", ["json", "csv"])
def test_branch_out_files_load(branch_files, ext):
    code, out, err, path = branch_files[ext]
    assert code == 0 and err == ""
    branches = contin.load_branches(path)
    assert [b.object for b in branches] == ["fixed-point", "stick-slip", "unstable"]
    for b in branches:
        assert b.free == ["Omega2"] and b.model == "drillstring" and b.variant == "printed"
        assert b.stop_reason
    ss = branches[1]
    fold = ss.special_points("fold")[0]
    assert abs(fold.parameters["Omega2"] - OMEGA2_FOLD) < 1e-9
    assert ss.values()[0] == 4.0


def test_branch_single_object(capsys, tmp_path):
    out_file = tmp_path / "fp.csv"
    code, out, err = run(capsys, "branch", "drillstring", "--param", "Omega2", "--from", "5",
                         "--to", "4", "--object", "fixed-point", "--set", "k2=0.9", "--out", str(out_file))
    assert code == 0 and err == ""
    (b,) = contin.load_branches(out_file)
    assert b.object == "fixed-point" and b.values()[0] == 5.0 and b.values()[-1] == 4.0
    assert b.parameters_at(0)["k2"] == 0.9
    assert "stick-slip" not in out


@pytest.fixture
def no_stick_slip(monkeypatch):
    """The engine's branch(), except that the stick-slip cycle exists nowhere (finding that
    out for real costs seconds; the fold test above does it once)."""
    from contin import continuation
    real = continuation.branch

    def branch(model, obj, *a, **k):
        if obj == "stick-slip":
            raise contin.NoSolution("no stick-slip cycle here")
        return real(model, obj, *a, **k)

    monkeypatch.setattr(continuation, "branch", branch)


def test_branch_object_absent_exits_1_and_writes_nothing(capsys, tmp_path, no_stick_slip):
    out_file = tmp_path / "none.json"
    code, out, err = run(capsys, "branch", "drillstring", "--param", "Omega2", "--from", "6",
                         "--to", "7", "--object", "stick-slip", "--out", str(out_file))
    assert code == 1 and out == ""
    assert_one_line(err)
    assert "no stick-slip cycle here" in err
    assert not out_file.exists()


def test_branch_all_reports_absent_objects(capsys, tmp_path, no_stick_slip):
    out_file = tmp_path / "some.csv"
    code, out, err = run(capsys, "branch", "drillstring", "--param", "Omega2", "--from", "4.5",
                         "--to", "5", "--out", str(out_file))
    assert code == 0 and err == ""
    assert "  stick-slip: not found (no stick-slip cycle here)" in out
    assert [b.object for b in contin.load_branches(out_file)] == ["fixed-point", "unstable"]


# ---------------------------------------------------------------------- fold-curve
def test_fold_curve_csv(capsys, tmp_path):
    out_file = tmp_path / "fold.csv"
    code, out, err = run(capsys, "fold-curve", "drillstring", "--params", "k2", "Omega2",
                         "--from", "-0.2", "--to", "0.9", "--out", str(out_file))
    assert code == 0, err
    assert err == ""
    with open(out_file, newline="") as fh:
        header = next(csv.reader(fh))
    assert header[:2] == ["k2", "Omega2"]
    (b,) = contin.load_branches(out_file)
    assert b.free == ["k2", "Omega2"]
    k2, om = b.values("k2"), b.values("Omega2")
    assert k2.min() == pytest.approx(-0.2) and k2.max() == pytest.approx(0.9)
    # every sampled point is a fold by brute-force bisection at its own k2
    for i in sorted({0, len(b) // 2, len(b) - 1}):
        ref = R.Pendulum("printed", k2=float(k2[i])).fold_bisect("Omega2", 4.5, 6.0, tol=1e-11)
        assert abs(om[i] - ref) < 1e-7, (k2[i], om[i], ref)
    assert np.interp(0.0, k2, om) == pytest.approx(OMEGA2_FOLD, abs=1e-6)
    for word in ("points: ", "k2: ", "Omega2: ", "stop reason: "):
        assert word in out
    assert f"points: {len(b)}" in out


# ---------------------------------------------------------------------- bad input
BAD = [
    (["fold", "drillstring", "--param", "Omega3"], "unknown parameter 'Omega3'"),
    (["fold", "pendulum", "--param", "Omega2"], "unknown model 'pendulum'"),
    (["branch", "nomodel", "--param", "Omega2", "--from", "4", "--to", "5"], "unknown model"),
    (["fold", "drillstring", "--param", "Omega2", "--from", "-1", "--to", "5"], "Omega2 = -1.0 is outside"),
    (["branch", "drillstring", "--param", "Omega2", "--from", "4", "--to", "2000"], "Omega2 = 2000.0 is outside"),
    (["fold", "drillstring", "--param", "Omega2", "--from", "nan", "--to", "5"], "Omega2 = nan"),
    (["fold", "drillstring", "--param", "Omega2", "--set", "k2"], "malformed --set 'k2'"),
    (["fold", "drillstring", "--param", "Omega2", "--set", "k2=abc"], "malformed --set 'k2=abc'"),
    (["fold", "drillstring", "--param", "Omega2", "--set", "=1"], "malformed --set '=1'"),
    (["fold", "drillstring", "--param", "Omega2", "--set", "k9=1"], "unknown parameter 'k9'"),
    (["fold", "drillstring", "--param", "Omega2", "--set", "J1=-5"], "J1 = -5.0 is outside"),
    (["fold", "drillstring", "--param", "Omega2", "--set", "Tbs=5000"], "requires Tbd > Tbs"),
    (["fold", "drillstring", "--param", "Omega2", "--convention", "physical", "--set", "Tbd=5000"],
     "requires Tbs > Tbd"),
    (["fold", "drillstring", "--param", "Omega2", "--convention", "mirror"], "convention must be one of"),
    (["fold", "drillstring", "--param", "Omega2", "--from", "5", "--to", "5"], "are equal"),
    (["branch", "drillstring", "--param", "Omega2", "--from", "5", "--to", "5.0"], "are equal"),
    (["fold", "drillstring", "--param", "Omega2", "--from", "5"], "together"),
    (["fold", "drillstring", "--param", "Omega2", "--from", "five", "--to", "6"], "'five' is not a number"),
    (["branch", "drillstring", "--param", "Omega2", "--from", "4", "--to", "5", "--object", "limit"],
     "unknown object 'limit'"),
    (["branch", "drillstring", "--param", "Omega2", "--from", "4", "--to", "5", "--out", "b.txt"],
     "use .json or .csv"),
    (["branch", "drillstring", "--param", "Omega2", "--from", "4", "--to", "5", "--out",
      "/nonexistent-dir/b.json"], "does not exist"),
    (["branch", "drillstring", "--param", "Omega2", "--from", "4", "--to", "5", "--out", "{tmp}"],
     "is a directory"),
    (["branch", "drillstring", "--param", "Omega2", "--from", "4", "--to", "5", "--out",
      "{tmp}/file.txt/b.csv"], "does not exist"),
    (["branch", "drillstring", "--param", "Omega2", "--from", "4"], "required: --to"),
    (["fold", "drillstring"], "required: --param"),
    (["fold-curve", "drillstring", "--params", "k2", "k2", "--from", "0", "--to", "1", "--out", "f.csv"],
     "two different parameters"),
    (["fold-curve", "drillstring", "--params", "k2", "Omega9", "--from", "0", "--to", "1",
      "--out", "f.csv"], "unknown parameter 'Omega9'"),
    (["fold-curve", "drillstring", "--params", "k2", "Omega2", "--from", "0", "--to", "1"],
     "required: --out"),
    (["fold-curve", "drillstring", "--params", "k2", "--from", "0", "--to", "1", "--out", "f.csv"],
     "--params"),
    (["bogus"], "invalid choice: 'bogus'"),
    ([], "required"),
]


@pytest.mark.parametrize("argv, names", BAD, ids=[" ".join(a) or "(none)" for a, _ in BAD])
def test_bad_input_exits_2_one_line(capsys, tmp_path, monkeypatch, argv, names):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "file.txt").write_text("x")
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    code, out, err = run(capsys, *argv)
    assert code == 2, err
    assert out == ""
    assert_one_line(err)
    assert names in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file.txt"]   # nothing written


def test_write_failure_exits_2(capsys, tmp_path, monkeypatch):
    import contin.branch

    def refuse(branches, path):
        raise PermissionError(13, "Permission denied", str(path))

    monkeypatch.setattr(contin.branch, "save_branches", refuse)
    code, out, err = run(capsys, "branch", "drillstring", "--param", "Omega2", "--from", "4",
                         "--to", "4.5", "--object", "fixed-point", "--out", str(tmp_path / "b.json"))
    assert code == 2
    assert_one_line(err)
    assert "cannot write" in err and "Permission denied" in err


# ---------------------------------------------------------------------- error classes
def _raiser(exc):
    def f(*a, **k):
        raise exc
    return f


def _interrupt_inside_casadi():
    # what a SIGINT inside a CasADi call looks like from Python
    try:
        raise KeyboardInterrupt
    except KeyboardInterrupt as k:
        err = SystemError("<function DM.__array__> returned a result with an exception set")
        err.__cause__ = k
        return err


@pytest.mark.parametrize("exc, code, text", [
    (RuntimeError("boom\nsecond line"), 3, "internal error: RuntimeError: boom second line"),
    (KeyboardInterrupt(), 130, "interrupted"),
    (_interrupt_inside_casadi(), 130, "interrupted"),
    (contin.ConvergenceError("Newton did not converge"), 1, "Newton did not converge"),
    (contin.NoSolution("nothing here"), 1, "nothing here"),
])
def test_error_classes(capsys, monkeypatch, exc, code, text):
    from contin import continuation
    monkeypatch.delenv("CONTIN_DEBUG", raising=False)
    monkeypatch.setattr(continuation, "locate", _raiser(exc))
    got, out, err = run(capsys, "fold", "drillstring", "--param", "Omega2")
    assert got == code
    assert_one_line(err)
    assert text in err
    if code == 130:
        assert err == "interrupted\n"


def test_debug_reraises(capsys, monkeypatch):
    from contin import continuation
    monkeypatch.setenv("CONTIN_DEBUG", "1")
    monkeypatch.setattr(continuation, "locate", _raiser(RuntimeError("boom")))
    with pytest.raises(RuntimeError, match="boom"):
        cli.main(["fold", "drillstring", "--param", "Omega2"])


# ---------------------------------------------------------------------- models, version
def test_models_and_version(capsys):
    code, out, err = run(capsys, "models")
    assert code == 0 and err == ""
    assert out.startswith("drillstring: ")
    assert "objects: fixed-point, stick-slip, unstable" in out
    assert "Omega2 = 4.6 rad/s, in (0, 1000]" in out          # value, unit, allowed range
    assert "conventions (--convention, the model's variant): printed (default), physical" in out
    code, out, err = run(capsys, "--version")
    assert code == 0 and out.strip() == f"contin {contin.__version__}"


# ---------------------------------------------------------------------- the installed script
def test_script_fold_json_and_bad_input():
    exe = contin_script()
    p = subprocess.run([exe, "fold", "drillstring", "--param", "Omega2", "--json"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stderr == ""
    d = json.loads(p.stdout)
    assert set(d) == FOLD_KEYS and abs(d["value"] - OMEGA2_FOLD) < 1e-9
    p = subprocess.run([exe, "branch", "drillstring", "--param", "Omega2", "--from", "4", "--to", "4",
                        "--set", "k2=x"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and p.stdout == ""
    assert_one_line(p.stderr)
    p = subprocess.run([exe, "--version"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0 and p.stdout.strip() == f"contin {contin.__version__}"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc to time the interrupt")
def test_script_ctrl_c_exits_130(tmp_path):
    exe = contin_script()
    # A fold curve with tiny steps (minutes), interrupted once the process is past its
    # imports (measured in CPU time, so a loaded machine does not move the moment).  CasADi has
    # been seen to swallow a SIGINT that lands inside one of its calls (the run then
    # completes): one retry, at another moment, tells that apart from a CLI that ignores Ctrl-C.
    out_file = tmp_path / "partial.csv"
    for cpu in (1.0, 0.8):
        p = subprocess.Popen([exe, "fold-curve", "drillstring", "--params", "k2", "Omega2",
                              "--from", "0", "--to", "0.9", "--max-step", "1e-6",
                              "--max-points", "100000", "--out", str(out_file)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             preexec_fn=signals_as_a_terminal_has_them)
        deadline = time.monotonic() + 60
        while p.poll() is None and cpu_seconds(p.pid) < cpu and time.monotonic() < deadline:
            time.sleep(0.02)
        if p.poll() is not None:
            p.communicate()
            pytest.skip("the computation ended before it could be interrupted")
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=60)
        if p.returncode != 0:
            break
    assert p.returncode == 130, err
    assert err in ("interrupted\n", f"interrupted: wrote {len(contin.load_branches(out_file)[0]) if out_file.exists() else 0} points to {out_file}\n"), err
    assert out == ""


def test_startup_does_not_import_matplotlib():
    code = "import sys, contin.cli; sys.exit('matplotlib' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], timeout=60).returncode == 0


# ---------------------------------------------------------------------- a located point is inside the range
@pytest.mark.parametrize("lo, hi", [("1", "5.22628"), ("5.2262889", "7"), ("5.22628880495", "6")])
def test_fold_just_outside_the_range_is_not_returned(capsys, lo, hi):
    """The fold is at 5.2262888049455: a range that ends just before it (or starts just after
    it) holds no fold, exit 1 (it was returned, beyond --to, before issue 13)."""
    code, out, err = run(capsys, "fold", "drillstring", "--param", "Omega2", "--from", lo, "--to", hi,
                         "--json")
    assert code == 1, out
    assert_one_line(err)


@pytest.mark.parametrize("lo, hi", [("5.2262", "5.2263"), ("5.2262888", "5.2262889")])
def test_fold_in_a_narrow_range_lies_inside_it(capsys, lo, hi):
    d = fold_json(capsys, "--from", lo, "--to", hi)
    assert float(lo) <= d["value"] <= float(hi)
    assert abs(d["value"] - OMEGA2_FOLD) < 1e-9


def test_branch_ending_before_the_fold_has_no_fold(capsys):
    code, out, err = run(capsys, "branch", "drillstring", "--param", "Omega2", "--from", "5",
                         "--to", "5.22628", "--object", "stick-slip")
    assert code == 0, err
    assert " fold" not in out.split("stop reasons:")[0]
    assert "Omega2 reached its bound 5.22628" in out
