"""Bad input, through the Python API and the command line.

Every case names the exact exception type (not a base class) or exit code, and words the
message must contain: the culprit (parameter, option, file) and, where there is one, the
allowed range.  On the command line a bad input exits 2 with exactly one line on stderr,
no traceback, nothing on stdout and no file written.

Nothing here computes a branch that takes more than a fraction of a second: bad input
must be refused before the computation starts.
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

import reference as R

import contin
from contin import (Branch, ContinuationOptions, FileFormatError, IntegrationOptions, ModelError,
                    OptionError, Parameter, ParameterError, cli, continuation, load_branches,
                    save_branches)
from contin.branch import check_model
from contin.models import drillstring

NAN, INF = math.nan, math.inf


def expect(exc_type, fn, *words):
    """``fn()`` raises exactly ``exc_type`` with every one of ``words`` in its message."""
    with pytest.raises(Exception) as info:
        fn()
    assert type(info.value) is exc_type, f"{type(info.value).__name__}: {info.value}"
    msg = str(info.value)
    for w in words:
        assert w in msg, (w, msg)
    assert "\n" not in msg
    return msg


@pytest.fixture(scope="module")
def model():
    return drillstring.pendulum("printed")


@pytest.fixture(scope="module")
def files(tmp_path_factory, model):
    """A short stick-slip branch and a fixed-point branch, saved as JSON and CSV."""
    d = tmp_path_factory.mktemp("files")
    ss = continuation.branch(model, "stick-slip", "Omega2", 4.0, 4.5)
    fp = continuation.branch(model, "fixed-point", "Omega2", 4.0, 4.5)
    ss.save(d / "ss.json")
    ss.save(d / "ss.csv")
    save_branches([ss, fp], d / "both.json")
    save_branches([ss, fp], d / "both.csv")
    return d, ss


# ====================================================================== model parameters
PARAMETER_CASES = [
    # (convention, overrides, words in the message)
    ("printed", {"J1": NAN}, ["J1 = nan", "(0, 1e+06]", "kg m^2"]),
    ("printed", {"J1": INF}, ["J1 = inf", "(0, 1e+06]"]),
    ("physical", {"c1": -INF}, ["c1 = -inf", "(0, 100000]"]),
    ("printed", {"J1": 0.0}, ["J1 = 0.0", "(0, 1e+06]"]),
    ("printed", {"J1": -374.0}, ["J1 = -374.0", "(0, 1e+06]"]),
    ("printed", {"k1": 0.0}, ["k1 = 0.0", "(0, 1e+06]"]),
    ("physical", {"k1": -473.0}, ["k1 = -473.0", "(0, 1e+06]"]),
    ("printed", {"c1": 0.0}, ["c1 = 0.0", "(0, 100000]"]),
    ("printed", {"Omega2": -1.0}, ["Omega2 = -1.0", "(0, 1000]", "rad/s"]),
    ("printed", {"Omega2": 2000.0}, ["Omega2 = 2000.0", "(0, 1000]"]),
    ("printed", {"Tbs": NAN}, ["Tbs = nan"]),
    ("printed", {"k2": 1e5}, ["k2 = 100000.0", "[-10000, 10000]"]),
    ("printed", {"J1": "374"}, ["J1 must be a number", "'374'"]),
    ("printed", {"J1": True}, ["J1 must be a number", "True"]),
    ("printed", {"J1": None}, ["J1 must be a number", "None"]),
    ("printed", {"k1": 1j}, ["k1 must be a number"]),
    ("printed", {"k3": 1.0}, ["unknown parameter 'k3'", "J1, c1, k1, k2, Omega2, Tbs, Tbd"]),
    # friction order of each convention
    ("printed", {"Tbd": 2000.0}, ["convention printed requires Tbd > Tbs", "Tbs=2000, Tbd=2000"]),
    ("printed", {"Tbs": 5000.0}, ["convention printed requires Tbd > Tbs", "Tbs=5000, Tbd=4000"]),
    ("physical", {"Tbs": 2000.0}, ["convention physical requires Tbs > Tbd", "Tbs=2000, Tbd=2000"]),
    ("physical", {"Tbd": 4500.0}, ["convention physical requires Tbs > Tbd", "Tbd=4500"]),
    # softening springs that never reach the static friction: no release point
    ("physical", {"k2": -1.0}, ["k2 = -1.0 admits no release point", "Tbs = 4000",
                                "k2 >= -0.97985"]),
    ("printed", {"k2": -4.0}, ["k2 = -4.0 admits no release point", "Tbs = 2000",
                               "k2 >= -3.9194 N m"]),
    ("physical", {"k1": 300.0, "k2": -0.3}, ["k2 = -0.3 admits no release point", "k1 = 300"]),
]


@pytest.mark.parametrize("convention, values, words", PARAMETER_CASES,
                         ids=[f"{c}-{v}" for c, v, _ in PARAMETER_CASES])
def test_bad_parameter_values(convention, values, words):
    expect(ParameterError, lambda: drillstring.pendulum(convention, **values), *words)


def test_release_limit_is_exact():
    """The no-release limit is where the softening spring's peak torque equals Tbs: just
    above it the model is accepted and the release point exists, just below it is refused."""
    k1, tbs = 473.0, 4000.0
    lim = drillstring.softening_limit(k1, tbs)
    assert drillstring.peak_torque(k1, lim) == pytest.approx(tbs, rel=1e-12)
    m = drillstring.pendulum("physical", k2=lim * (1 - 1e-6))
    assert drillstring.twist_at_torque(tbs, k1, m.values["k2"]) is not None
    # the independent root finder of tests/reference.py agrees on both sides of the limit
    assert R.smallest_positive_root(tbs, k1, lim * (1 - 1e-6)) is not None
    assert R.smallest_positive_root(tbs, k1, lim * (1 + 1e-6)) is None
    expect(ParameterError, lambda: drillstring.pendulum("physical", k2=lim * (1 + 1e-6)),
           "admits no release point")


def test_bad_convention_and_with_values(model):
    expect(ParameterError, lambda: drillstring.pendulum("mirror"),
           "convention must be one of printed, physical", "'mirror'")
    expect(ParameterError, lambda: model.with_values(k2=INF), "k2 = inf", "[-10000, 10000]")
    expect(ParameterError, lambda: model.validate([("k2", 1.0)]), "must be a mapping")


def test_bad_model_declarations():
    expect(ModelError, lambda: contin.HybridModel("m", ["x"], [Parameter("a", -1.0, "", 0.0, 1.0)]),
           "default of parameter a = -1.0", "[0, 1]")
    expect(ModelError, lambda: contin.HybridModel("m", ["x"], [Parameter("a", 1.0, "", 2.0, 1.0)]),
           "parameter a has an empty range")
    expect(ModelError, lambda: contin.HybridModel("m", ["x", "x"], []), "state names must be unique")


# ====================================================================== options
OPTION_CASES = [
    ({"step": 0.0}, ["step must be a positive finite number", "got 0.0"]),
    ({"step": -0.01}, ["step must be a positive finite number", "-0.01"]),
    ({"step": NAN}, ["step must be a positive finite number", "nan"]),
    ({"max_step": 0}, ["max_step must be a positive finite number"]),
    ({"max_step": INF}, ["max_step must be a positive finite number", "inf"]),
    ({"min_step": -1e-6}, ["min_step must be a positive finite number"]),
    ({"min_step": 0.5, "max_step": 0.1}, ["min_step (0.5) must not exceed max_step (0.1)"]),
    ({"step": 1.0}, ["step must lie in [min_step, max_step] = [1e-06, 0.25]", "got 1"]),
    ({"step": 1e-7}, ["step must lie in [min_step, max_step]", "got 1e-07"]),
    ({"max_points": 1}, ["max_points must be an integer >= 2", "got 1"]),
    ({"max_points": 2.5}, ["max_points must be an integer >= 2", "2.5"]),
    ({"max_points": True}, ["max_points must be an integer >= 2", "True"]),
    ({"max_newton": 0}, ["max_newton must be an integer >= 1"]),
    ({"newton_tol": 0.0}, ["newton_tol must be a positive finite number"]),
    ({"newton_tol": 1e-20}, ["newton_tol must lie in [1e-15, 0.001]", "cannot meet", "1e-20"]),
    ({"locate_tol": 0.5}, ["locate_tol must lie in [1e-15, 0.001]", "0.5"]),
    ({"max_angle": 4.0}, ["max_angle must lie in (0, pi)", "got 4"]),
    ({"max_angle": -0.1}, ["max_angle must be a positive finite number"]),
    ({"step": "0.1"}, ["step must be a positive finite number", "'0.1'"]),
]


@pytest.mark.parametrize("kw, words", OPTION_CASES, ids=[str(k) for k, _ in OPTION_CASES])
def test_bad_continuation_options(kw, words):
    expect(OptionError, lambda: ContinuationOptions(**kw), *words)


def test_default_step_respects_the_limits():
    assert ContinuationOptions(min_step=0.05).step == 0.05
    assert ContinuationOptions(max_step=0.001).step == 0.001
    assert ContinuationOptions(max_points=np.int64(7)).max_points == 7


@pytest.mark.parametrize("kw, words", [
    ({"steps": 0}, ["steps must be an integer in [1, 10000]", "got 0"]),
    ({"sequence": (4, 2)}, ["sequence must be increasing positive integers", "(4, 2)"]),
    ({"resolution": -1.0}, ["resolution must lie in (0, 100)", "-1.0"]),
    ({"max_steps": 0}, ["max_steps must be an integer in [1, 10000]"]),
])
def test_bad_integration_options(kw, words):
    expect(OptionError, lambda: IntegrationOptions(**kw), *words)


# ====================================================================== continuation calls
def test_bad_continuation_calls(model):
    br = continuation.branch
    expect(ParameterError, lambda: br(model, "stick-slip", "Omega3", 4.0, 5.0),
           "unknown parameter 'Omega3'", "known: J1, c1, k1, k2, Omega2, Tbs, Tbd")
    expect(ParameterError, lambda: br(model, "limit-cycle", "Omega2", 4.0, 5.0),
           "unknown object 'limit-cycle'", "fixed-point, stick-slip, unstable")
    expect(OptionError, lambda: br(model, "stick-slip", "Omega2", 4.0, None), "stop is required")
    expect(OptionError, lambda: br(model, "stick-slip", "Omega2", 4.0, 4.0),
           "start and stop of Omega2 are equal")
    expect(ParameterError, lambda: br(model, "stick-slip", "Omega2", NAN, 5.0),
           "Omega2 = nan", "(0, 1000]")
    expect(ParameterError, lambda: br(model, "stick-slip", "Omega2", 4.0, 2000.0),
           "Omega2 = 2000.0", "(0, 1000]")
    expect(ParameterError, lambda: br(model, "stick-slip", "Omega2", "4", 5.0),
           "Omega2 must be a number", "'4'")
    expect(ParameterError, lambda: continuation.follow(model, "Omega2", 4.0, 5.0, objects=["nope"]),
           "unknown object 'nope'")


def test_bad_fold_searches(model):
    lf = continuation.locate_fold
    expect(OptionError, lambda: lf(model, "Omega2", bounds=(6.0, 4.0)), "Omega2", "low < high", "(6, 4)")
    expect(OptionError, lambda: lf(model, "Omega2", bounds=(4.0, 4.0)), "low < high")
    expect(OptionError, lambda: lf(model, "Omega2", bounds=(NAN, 6.0)), "low < high")
    expect(ParameterError, lambda: lf(model, "Omega2", bounds=(-1.0, 6.0)), "Omega2 = -1.0", "(0, 1000]")
    expect(ParameterError, lambda: lf(model, "Omega9"), "unknown parameter 'Omega9'")
    expect(ParameterError, lambda: lf(model, "Omega2", obj="nope"), "unknown object 'nope'")


def test_bad_fold_curves(model):
    fold = continuation.locate_fold(model, "Omega2", bounds=(4.0, 7.0))
    fc = continuation.fold_curve
    expect(OptionError, lambda: fc(model, fold, "k2", bounds=(0.9, -0.2)), "k2", "low < high")
    expect(OptionError, lambda: fc(model, fold, "Omega2"), "located in Omega2", "another parameter")
    expect(ParameterError, lambda: fc(model, fold, "k9"), "unknown parameter 'k9'")
    expect(OptionError, lambda: fc(model, fold, "k2", direction=2), "direction must be -1, 0 or +1")
    end = continuation.branch(model, "fixed-point", "Omega2", 4.0, 4.5).special_points("end")[0]
    expect(OptionError, lambda: fc(model, end, "k2"), "'bound[Omega2]' is not a test function")


# ====================================================================== files
def _write(d: Path, name: str, text) -> Path:
    p = d / name
    if isinstance(text, bytes):
        p.write_bytes(text)
    else:
        p.write_text(text)
    return p


def _edited(d: Path, edit) -> str:
    """The stick-slip branch's JSON, changed by ``edit``."""
    data = json.loads((d / "ss.json").read_text())
    edit(data)
    return json.dumps(data)


FILE_CASES = [
    # (name, how to make the file, words)
    ("missing.json", None, ["cannot read branch file", "missing.json", "No such file"]),
    ("notes.txt", "{}", ["unknown branch file type '.txt'", "notes.txt", "use .json or .csv"]),
    ("empty.json", "", ["empty.json", "is empty"]),
    ("blank.csv", "\n\n", ["blank.csv", "is empty"]),
    ("half.json", lambda d: (d / "ss.json").read_text()[:3000], ["half.json", "not valid JSON",
                                                                "truncated"]),
    # cut in the middle of a data row (not at a byte count: row lengths follow the digits)
    ("half.csv", lambda d: "".join((d / "ss.csv").read_text().splitlines(True)[:4])
     + (d / "ss.csv").read_text().splitlines(True)[4][:200], ["half.csv", "truncated or corrupt"]),
    ("lines.csv", lambda d: "".join((d / "ss.csv").read_text().splitlines(True)[:4]),
     ["lines.csv", "truncated", "should have", "rows, the file has 3"]),
    ("header.csv", lambda d: (d / "ss.csv").read_text().splitlines(True)[0],
     ["header.csv", "no data rows"]),
    ("other.json", '{"name": "not a branch"}', ["other.json", "not a contin branch file"]),
    ("list.json", "[1, 2, 3]", ["list.json", "not a contin branch file"]),
    ("other.csv", "a,b\n1,2\n", ["other.csv", "not a contin branch CSV", "missing columns"]),
    ("binary.json", b"\x89PNG\r\n\x1a\n\x00\x00", ["binary.json", "is not text"]),
    ("v99.json", lambda d: (d / "ss.json").read_text().replace('"version": 1', '"version": 99'),
     ["v99.json", "version 99 is not supported"]),
    ("several.json", lambda d: (d / "both.json").read_text(),
     ["several.json", "holds several branches", "load_branches"]),
    ("short.json", lambda d: _edited(d, lambda j: j["points"]["stable"].pop()),
     ["short.json", "points.stable must have", "entries"]),
    ("iters.json", lambda d: _edited(d, lambda j: j["points"]["newton_iterations"].pop()),
     ["iters.json", "points.newton_iterations"]),
    ("nan.json", lambda d: _edited(d, lambda j: j["points"]["parameters"][1].__setitem__(0, "nan")),
     ["nan.json", "non-finite parameter value at point 1"]),
    ("word.json", lambda d: _edited(d, lambda j: j["points"]["unknowns"][0].__setitem__(0, "abc")),
     ["word.json", "'abc' is not a number"]),
    ("special.json", lambda d: _edited(d, lambda j: j["special_points"].append(
        {"label": "fold", "kind": "non-smooth", "index": 99, "message": "m"})),
     ["special.json", "special point index 99 is not a point of the branch"]),
    ("free.json", lambda d: _edited(d, lambda j: j.__setitem__("free", ["Omega9"])),
     ["free.json", "free parameter(s) Omega9 not among parameter_names"]),
    ("summaries.json", lambda d: _edited(d, lambda j: j.__setitem__("summaries", [1, 2])),
     ["summaries.json", "summaries must be an object"]),
    ("nopoints.json", lambda d: _edited(d, lambda j: j.pop("points")),
     ["nopoints.json", "incomplete", "'points'"]),
]


@pytest.mark.parametrize("name, make, words", FILE_CASES, ids=[c[0] for c in FILE_CASES])
def test_bad_branch_files(files, name, make, words):
    d, _ = files
    if make is not None:
        _write(d, name, make(d) if callable(make) else make)
    for load in (Branch.load, load_branches):
        if name == "several.json" and load is load_branches:
            continue                           # that one is fine for load_branches
        expect(FileFormatError, lambda: load(d / name), *words)


def test_directory_and_broken_multi_files(files):
    d, _ = files
    (d / "folder.json").mkdir(exist_ok=True)
    expect(FileFormatError, lambda: Branch.load(d / "folder.json"), "cannot read branch file",
           "folder.json")
    _write(d, "multi.json", '{"format": "contin-branchs", "version": 1, "branches": 5}')
    expect(FileFormatError, lambda: load_branches(d / "multi.json"), "multi.json",
           "branches must be a list")
    _write(d, "multi7.json", '{"format": "contin-branchs", "version": 7, "branches": []}')
    expect(FileFormatError, lambda: load_branches(d / "multi7.json"), "version 7")
    good = json.loads((d / "both.json").read_text())
    good["branches"][1]["points"]["label"].pop()
    _write(d, "multi-bad.json", json.dumps(good))
    expect(FileFormatError, lambda: load_branches(d / "multi-bad.json"), "branch 2 of 2",
           "points.label")


def test_csv_cut_between_branches_is_detected(files):
    d, _ = files
    lines = (d / "both.csv").read_text().splitlines(True)
    n_first = len(load_branches(d / "both.csv")[0])
    _write(d, "first-only.csv", "".join(lines[:1 + n_first]))
    expect(FileFormatError, lambda: load_branches(d / "first-only.csv"), "should hold 2 branches",
           "found 1")


def test_branch_of_another_model_is_refused(files, model):
    d, ss = files
    physical = drillstring.pendulum("physical")
    for b in (Branch.load(d / "ss.json"), Branch.load(d / "ss.csv"), ss):
        expect(FileFormatError, lambda: b.orbit(0, model=physical),
               "computed with model drillstring (printed), not drillstring (physical)")
        expect(FileFormatError, lambda: check_model(b, physical), "printed", "physical")
        assert len(b.orbit(0, model=model)) == 2        # the right model is accepted
    other = contin.HybridModel("osc", ["x", "v"], [Parameter("k", 1.0, "N/m", 0.0, 10.0, True)])
    expect(FileFormatError, lambda: check_model(ss, other), "model drillstring", "not osc")
    expect(ModelError, lambda: Branch.load(d / "ss.json").orbit(0), "pass model=")
    expect(IndexError, lambda: ss.orbit(len(ss)), f"point {len(ss)} does not exist",
           f"{len(ss)} points")


def test_csv_orbit_uses_the_right_parameter_order(files, model):
    """A CSV stores the free parameters first; the orbit must still get each value in its place."""
    d, ss = files
    loaded = Branch.load(d / "ss.csv")
    assert loaded.parameter_names[0] == "Omega2"
    for (m1, t1, x1), (m2, t2, x2) in zip(ss.orbit(3), loaded.orbit(3, model=model)):
        assert m1 == m2
        np.testing.assert_array_equal(t1, t2)
        np.testing.assert_array_equal(x1, x2)


def test_bad_writes(files, tmp_path):
    _, ss = files
    expect(FileFormatError, lambda: ss.save(tmp_path / "b.txt"), "b.txt", "use .json or .csv")
    expect(FileFormatError, lambda: save_branches([], tmp_path / "none.csv"), "none.csv",
           "no branches", "use .json")
    # a missing folder: the error names the file asked for, not the temporary file
    msg = expect(FileNotFoundError, lambda: ss.save(tmp_path / "no-such-dir" / "b.json"))
    assert "no-such-dir/b.json" in msg and ".tmp" not in msg
    assert sorted(os.listdir(tmp_path)) == []


# ====================================================================== command line
def run_cli(capsys, argv):
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


B = ["branch", "drillstring", "--param", "Omega2", "--from", "4", "--to", "5"]
FC = ["fold-curve", "drillstring", "--params", "k2", "Omega2", "--from", "0", "--to", "0.5",
      "--out", "curve.csv"]
F = ["fold", "drillstring", "--param", "Omega2"]

CLI_CASES = [
    (F + ["--set", "J1=nan"], "J1 = nan"),
    (F + ["--set", "J1=inf"], "J1 = inf is outside its allowed range (0, 1e+06]"),
    (F + ["--set", "k1=0"], "k1 = 0.0 is outside its allowed range (0, 1e+06]"),
    (F + ["--set", "c1=-42"], "c1 = -42.0 is outside its allowed range (0, 100000]"),
    (F + ["--set", "k2=-5"], "k2 = -5.0 admits no release point"),
    (F + ["--convention", "physical", "--set", "k2=-1"], "allowed range is k2 >= -0.97985"),
    (F + ["--convention", "physical", "--set", "Tbs=2000"], "convention physical requires Tbs > Tbd"),
    (F + ["--set", "Tbd=1000"], "convention printed requires Tbd > Tbs"),
    (F + ["--set", "k2=0.9", "--set", "k2=-0.2"], "--set k2 given twice"),
    (F + ["--set", "k2=0.9", "J1==3"], "malformed --set 'J1==3'"),
    (["fold", "drillstring", "--param", "k2", "--from", "-10", "--to", "1"],
     "k2 = -10.0 admits no release point"),
    (["fold", "drillstring", "--param", "Tbs", "--from", "1000", "--to", "5000"],
     "convention printed requires Tbd > Tbs (the paper's printed values), got Tbs=5000"),
    (["branch", "drillstring", "--param", "Tbs", "--from", "1000", "--to", "5000"],
     "requires Tbd > Tbs (the paper's printed values), got Tbs=5000, Tbd=4000"),
    (["branch", "drillstring", "--param", "Omega2", "--from", "-inf", "--to", "5"],
     "Omega2 = -inf is outside its allowed range (0, 1000]"),
    (B + ["--max-step", "0"], "--max-step must be a finite number >= 1e-06"),
    (B + ["--max-step", "-0.1"], "--max-step must be a finite number >= 1e-06"),
    (B + ["--max-step", "nan"], "--max-step must be a finite number >= 1e-06 (the smallest step), got nan"),
    (B + ["--max-step", "1e-9"], "got 1e-09"),
    (B + ["--max-step", "big"], "'big' is not a number"),
    (B + ["--max-points", "1"], "--max-points must be an integer in [2, 100000], got 1"),
    (B + ["--max-points", "2.5"], "--max-points: '2.5' is not an integer"),
    (B + ["--max-points", "1000000000"], "--max-points must be an integer in [2, 100000]"),
    (FC + ["--max-step", "0"], "--max-step must be a finite number >= 1e-06"),
    (FC + ["--max-points", "0"], "--max-points must be an integer in [2, 100000]"),
    (["fold-curve", "drillstring", "--params", "k2", "Omega2", "--from", "-10", "--to", "0",
      "--out", "curve.csv"], "k2 = -10.0 admits no release point"),
    (["fold-curve", "drillstring", "--params", "Tbs", "Omega2", "--from", "1000", "--to", "4500",
      "--out", "curve.csv"], "got Tbs=4500, Tbd=4000"),
    (["fold-curve", "drillstring", "--params", "k2", "Omega2", "--from", "0", "--to", "1",
      "--out", "curve.txt"], "use .json or .csv"),
    (B + ["--convention", "Printed"], "convention must be one of printed, physical, got 'Printed'"),
]


@pytest.mark.parametrize("argv, words", CLI_CASES, ids=[" ".join(a[4:]) for a, _ in CLI_CASES])
def test_cli_bad_input_exits_2(capsys, tmp_path, monkeypatch, argv, words):
    monkeypatch.chdir(tmp_path)
    code, out, err = run_cli(capsys, argv)
    assert code == 2, err
    assert out == ""
    assert err.endswith("\n") and err.count("\n") == 1 and "Traceback" not in err, repr(err)
    assert words in err, err
    assert list(tmp_path.iterdir()) == []


def test_enough_distinct_bad_inputs():
    """The issue asks for at least 30 distinct bad inputs through the API and the CLI."""
    api = len(PARAMETER_CASES) + len(OPTION_CASES) + len(FILE_CASES)
    assert api >= 30 and len(CLI_CASES) >= 20
