"""An edited branch file never gives a wrong orbit.

A loaded branch is checked against its model on load (name, variant, parameter names,
every point's values against the ranges and the model's conditions) and again before an
orbit is returned (the stored solution's residual re-evaluated with the problem's kernel).
Each edit below once loaded and produced an orbit without complaint (issue 13)."""
from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np
import pytest

import contin
from contin import Branch, FileFormatError, continuation, load_branches, save_branches
from contin.models import drillstring


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    d = tmp_path_factory.mktemp("tamper")
    m = drillstring.pendulum()
    bs = continuation.follow(m, "Omega2", 4.0, 5.0)
    ss = bs["stick-slip"]
    ss.save(d / "ss.json")
    ss.save(d / "ss.csv")
    save_branches(list(bs.values()), d / "all.json")
    save_branches(list(bs.values()), d / "all.csv")
    return d, m, ss


def _edit_json(src: Path, dst: Path, edit) -> Path:
    d = json.loads(src.read_text())
    edit(d)
    dst.write_text(json.dumps(d))
    return dst


def _edit_csv(src: Path, dst: Path, edit) -> Path:
    rows = list(csv.DictReader(io.StringIO(src.read_text())))
    head = list(rows[0])
    edit(rows)
    buf = io.StringIO()
    w = csv.DictWriter(buf, head, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    dst.write_text(buf.getvalue())
    return dst


def _set_row(name, i, value):
    def edit(d):
        k = d["parameter_names"].index(name)
        d["points"]["parameters"][i][k] = value
    return edit


def _swap_names(a, b):
    def edit(d):
        names = d["parameter_names"]
        i, j = names.index(a), names.index(b)
        names[i], names[j] = names[j], names[i]
    return edit


def _variant(v):
    def edit(d):
        d["variant"] = v
    return edit


def _unknown(i, k, delta):
    def edit(d):
        d["points"]["unknowns"][i][k] += delta
    return edit


# ---------------------------------------------------------------------- refused on load
LOAD_REFUSED = [
    ("J1 negative", _set_row("J1", 2, -374.0), "parameter J1 = -374.0 is outside its allowed range"),
    ("Tbs above Tbd (printed)", _set_row("Tbs", 0, 4500.0), "requires Tbd > Tbs"),
    ("k2 with no release", _set_row("k2", 1, -5.0), "admits no release point"),
    ("Omega2 above its range", _set_row("Omega2", 3, 2000.0), "Omega2 = 2000.0 is outside"),
    ("Tbs underflowing", _set_row("Tbs", 0, 1e-200), "too small to compute with"),
    ("variant physical", _variant("physical"), "requires Tbs > Tbd"),
    ("variant unknown", _variant("mirror"), "variant 'mirror' of model drillstring"),
    ("parameter names swapped (k1, Tbd)", _swap_names("k1", "Tbd"), "requires Tbd > Tbs"),
]


@pytest.mark.parametrize("edit, words", [c[1:] for c in LOAD_REFUSED], ids=[c[0] for c in LOAD_REFUSED])
def test_edited_json_refused_on_load(saved, tmp_path, edit, words):
    d, m, ss = saved
    path = _edit_json(d / "ss.json", tmp_path / "edited.json", edit)
    with pytest.raises(FileFormatError, match="edited.json") as e:
        Branch.load(path)
    assert words in str(e.value)
    with pytest.raises(FileFormatError):
        load_branches(path)


def test_edited_csv_refused_on_load(saved, tmp_path):
    d, m, ss = saved

    def edit(rows):
        rows[1]["J1"] = "-374.0"
    path = _edit_csv(d / "ss.csv", tmp_path / "edited.csv", edit)
    with pytest.raises(FileFormatError, match="point 1 of the branch is not admissible"):
        Branch.load(path)


def test_edited_multi_file_names_the_branch(saved, tmp_path):
    d, m, ss = saved
    data = json.loads((d / "all.json").read_text())
    data["branches"][1]["points"]["parameters"][0][0] = -1.0
    path = tmp_path / "all.json"
    path.write_text(json.dumps(data))
    with pytest.raises(FileFormatError, match="branch 2 of 3: point 0"):
        load_branches(path)


# ---------------------------------------------------------------------- refused by orbit()
ORBIT_REFUSED = [
    ("Omega2 of a point moved", _set_row("Omega2", 2, 4.3)),
    ("c1 of a point moved", _set_row("c1", 2, 45.0)),
    ("slip time edited", _unknown(2, 2, 0.01)),
    ("start twist edited", _unknown(2, 0, 1e-3)),
]


@pytest.mark.parametrize("edit", [c[1] for c in ORBIT_REFUSED], ids=[c[0] for c in ORBIT_REFUSED])
def test_edited_solution_refused_by_orbit(saved, tmp_path, edit):
    d, m, ss = saved
    path = _edit_json(d / "ss.json", tmp_path / "edited.json", edit)
    b = Branch.load(path)            # admissible values: the file loads ...
    with pytest.raises(FileFormatError, match="is not a solution of stick-slip"):
        b.orbit(2, model=m)          # ... but the orbit is not rebuilt from a non-solution
    b.orbit(0, model=m)              # an untouched point still is


def test_swapped_parameter_names_refused_by_orbit(saved, tmp_path):
    """J1 and c1 swapped: both values stay in range (the file loads), no point is a solution."""
    d, m, ss = saved
    b = Branch.load(_edit_json(d / "ss.json", tmp_path / "edited.json", _swap_names("J1", "c1")))
    for i in (0, len(b) - 1):
        with pytest.raises(FileFormatError, match="is not a solution of stick-slip"):
            b.orbit(i, model=m)


def test_variant_edit_with_the_other_model_refused(saved, tmp_path):
    """The case of issue 13: variant changed to physical, orbit(model=physical) was off by
    12.5.  Now refused on load (the printed values break physical's Tbs > Tbd), and even a
    branch object edited in memory is refused by the residual."""
    d, m, ss = saved
    physical = drillstring.pendulum("physical", Tbs=4000.0, Tbd=2000.0)
    b = Branch.load(d / "ss.json")
    b.variant = "physical"
    b.P[:, b.parameter_names.index("Tbs")] = 4000.0
    b.P[:, b.parameter_names.index("Tbd")] = 2000.0
    with pytest.raises(FileFormatError, match="not a solution"):
        b.orbit(1, model=physical)


def test_edited_unknown_in_csv_refused_by_orbit(saved, tmp_path):
    d, m, ss = saved
    col = f"u:{ss.unknown_names[-1]}"

    def edit(rows):
        rows[2][col] = repr(float(rows[2][col]) * 1.01)
    b = Branch.load(_edit_csv(d / "ss.csv", tmp_path / "edited.csv", edit))
    with pytest.raises(FileFormatError, match="residual"):
        b.orbit(2, model=m)


def test_untouched_files_give_the_same_orbits(saved):
    d, m, ss = saved
    for path in (d / "ss.json", d / "ss.csv"):
        b = Branch.load(path)
        for (m1, t1, x1), (m2, t2, x2) in zip(ss.orbit(3), b.orbit(3, model=m)):
            assert m1 == m2
            np.testing.assert_array_equal(x1, x2)
    assert [len(b) for b in load_branches(d / "all.csv")] == [len(b) for b in load_branches(d / "all.json")]


def test_load_with_an_explicit_model(saved):
    d, m, ss = saved
    assert len(Branch.load(d / "ss.json", model=m)) == len(ss)
    with pytest.raises(FileFormatError, match="not drillstring \\(physical\\)"):
        Branch.load(d / "ss.json", model=drillstring.pendulum("physical"))


# ---------------------------------------------------------------------- file formats
def test_csv_with_a_byte_order_mark_loads(saved, tmp_path):
    d, m, ss = saved
    path = tmp_path / "excel.csv"
    path.write_bytes(b"\xef\xbb\xbf" + (d / "ss.csv").read_bytes())
    b = Branch.load(path)
    assert b.parameter_names == Branch.load(d / "ss.csv").parameter_names
    assert len(load_branches(path)) == 1


def test_json_with_a_byte_order_mark_loads(saved, tmp_path):
    d, m, ss = saved
    path = tmp_path / "bom.json"
    path.write_bytes(b"\xef\xbb\xbf" + (d / "ss.json").read_bytes())
    assert len(Branch.load(path)) == len(ss)


@pytest.mark.parametrize("depth", [10_000, 200_000])
def test_deeply_nested_json_is_a_file_format_error(tmp_path, depth):
    path = tmp_path / "deep.json"
    path.write_text("[" * depth + "]" * depth)
    with pytest.raises(FileFormatError, match="nested too deeply"):
        Branch.load(path)
    with pytest.raises(FileFormatError, match="nested too deeply"):
        load_branches(path)


def test_multi_file_format_name_and_the_old_spelling(saved, tmp_path):
    d, m, ss = saved
    data = json.loads((d / "all.json").read_text())
    assert data["format"] == "contin-branches"
    data["format"] = "contin-branchs"            # written by contin before the fix
    old = tmp_path / "old.json"
    old.write_text(json.dumps(data))
    assert [b.object for b in load_branches(old)] == [b.object for b in load_branches(d / "all.json")]


# ---------------------------------------------------------------------- API misuse
def test_save_branches_misuse_says_what_to_pass(saved, tmp_path):
    d, m, ss = saved
    out = tmp_path / "x.json"
    with pytest.raises(TypeError, match=r"got a dict \(as follow\(\) returns\): pass list\(branches.values\(\)\)"):
        save_branches({"stick-slip": ss}, out)
    with pytest.raises(TypeError, match=r"got one Branch: pass \[branch\]"):
        save_branches(ss, out)
    with pytest.raises(TypeError, match="the branches come first"):
        save_branches(str(out), [ss])
    with pytest.raises(TypeError, match="holding int"):
        save_branches([ss, 3], out)
    with pytest.raises(TypeError, match="path must be a file name"):
        save_branches([ss], 5)
    with pytest.raises(TypeError, match="got one Branch"):
        contin.branch.branches_to_csv(ss)
    assert not out.exists()


def test_replanning_steps_back_from_a_badly_conditioned_point():
    """From k2 = -0.71 the slip segment's plan is refined at a point so badly conditioned
    that Newton's method cannot meet its tolerance there under the finer plan; the trace
    re-solves an earlier point instead and goes on into the connection (it used to end
    there: "re-planned integration did not converge", period 23.7 s)."""
    m = drillstring.pendulum("printed", Omega2=4.0)
    b = continuation.branch(m, "stick-slip", "k2", -0.71, -0.9)
    assert "re-planned integration did not converge" not in b.stop_reason
    assert b.summary("period")[-1] > 30
    assert b.meta["plan"][0] != "12e"
    # every point a solution under the final plan (re-checked as a loaded branch would)
    for i in range(0, len(b), 10):
        assert b.orbit(i) is not None


def test_badly_conditioned_points_are_not_refused_for_their_residual(tmp_path):
    """The softening branch (printed, Omega2 = 4) runs into a saddle connection: its slip arcs
    grow long and the shooting Jacobian's norm huge, so a converged point's residual is large
    (up to 3e-4) although the Newton correction it needs is tiny.  Its last points pass
    orbit()'s check; the same points with one start state moved by
    1e-4 relative are refused.  The branch file keeps the refined integration plan the
    points were computed with (``meta["plan"]``), so a loaded branch checks them with it."""
    m = drillstring.pendulum("printed", Omega2=4.0)
    b = continuation.branch(m, "stick-slip", "k2", -0.7, -0.9)
    assert b.summary("period")[-1] > 30                  # deep into the connection
    assert b.meta["plan"][0] != "12e"                    # the long slip arc needed more steps
    for i in range(len(b) - 5, len(b)):
        assert b.orbit(i)
    for ext in ("json", "csv"):
        b.save(tmp_path / f"s.{ext}")
        c = Branch.load(tmp_path / f"s.{ext}")
        assert c.meta["plan"] == b.meta["plan"]
        for i in range(len(c) - 5, len(c)):
            assert c.orbit(i, model=m)
    b.U[-1, 0] *= 1 + 1e-4
    with pytest.raises(FileFormatError, match="residual"):
        b.orbit(len(b) - 1)
    c.meta["plan"] = ["x"]
    with pytest.raises(FileFormatError, match="plan"):
        c.orbit(0, model=m)
