"""Branch CSV files keep every special point of a row (JSON always did).

A row with one special point is written as before (``special`` = ``kind|monitor|message``,
its label the row's ``label``, ``special_data`` one JSON object); a row with several holds
JSON arrays in both cells (docs/usage.md, column reference).
"""
from __future__ import annotations

import csv
import dataclasses
import io

import numpy as np
import pytest

from contin import Branch, FixedPointObject, HybridModel, Parameter, continuation, load_branches
from contin.errors import FileFormatError


def cubic():
    m = HybridModel("cubic", ["x"], [Parameter("p", 0.0, "", -10, 10)])
    m.add_mode("flow", [m.p["p"] - m.x[0] + m.x[0] ** 3 / 3])
    m.add_object(FixedPointObject("eq", "flow", lambda v: np.array([v["p"]])))
    return m


@pytest.fixture(scope="module")
def shared():
    """A branch whose fold row carries a second special point (with pipes in its message and
    complex / array data) and whose last row carries two."""
    m = cubic()
    b = continuation.branch(m, "eq", "p", 0.0, 1.0)
    fold = b.special_points("fold")[0]
    extra = dataclasses.replace(fold, label="extra", kind="smooth", monitor="det",
                                message="a second | point, \"quoted\"; here",
                                data={"multiplier": 1 - 2j, "eigenvector": np.array([0.5, -1.5]),
                                      "n": 3})
    last = len(b) - 1
    end = [s for s in b.special if s.index == last]
    assert end
    other = dataclasses.replace(end[0], label="other-end", kind="existence", monitor="T[x]",
                                message="ends twice", data={"why": "test"})
    b.special = sorted(b.special + [extra, other], key=lambda s: s.index)
    return m, b


def _same(a, b):
    assert [(s.label, s.kind, s.index, s.monitor, s.message) for s in a.special] == \
           [(s.label, s.kind, s.index, s.monitor, s.message) for s in b.special]
    for s, t in zip(a.special, b.special):
        assert s.value == t.value and s.parameters == t.parameters
        assert np.array_equal(s.u, t.u)
        assert s.data.keys() == t.data.keys()
        for k in s.data:
            assert np.array_equal(np.asarray(s.data[k]), np.asarray(t.data[k])), k
    assert list(a.labels) == list(b.labels)


def test_two_special_points_on_one_row_survive_a_csv_round_trip(shared, tmp_path):
    m, b = shared
    rows = {}
    for s in b.special:
        rows.setdefault(s.index, []).append(s.label)
    assert max(len(v) for v in rows.values()) == 2
    for ext in ("json", "csv"):
        b.save(tmp_path / f"b.{ext}")
        c = Branch.load(tmp_path / f"b.{ext}", model=m)
        _same(b, c)
        _same(b, load_branches(tmp_path / f"b.{ext}", model=m)[0])
    # saved again from the loaded branch: the same file
    c.save(tmp_path / "c.csv")
    assert (tmp_path / "c.csv").read_text() == (tmp_path / "b.csv").read_text()


def test_rows_with_one_special_point_keep_the_old_cells(shared):
    m, b = shared
    text = b.to_csv()
    rows = list(csv.DictReader(io.StringIO(text)))
    shared_rows = {s.index for s in b.special if sum(t.index == s.index for t in b.special) > 1}
    for i, r in enumerate(rows):
        if i in shared_rows:
            assert r["special"].startswith("[") and r["special_data"].startswith("[")
        elif r["special"]:
            kind, monitor, _ = r["special"].split("|", 2)
            sp = [s for s in b.special if s.index == i][0]
            assert (kind, monitor) == (sp.kind, sp.monitor) and r["label"] == sp.label
            assert r["special_data"].startswith("{")
    # a file written before several points per row (one per row) reads as it did
    old = [dict(r) for r in rows]
    for r in old:
        if r["special"].startswith("["):
            r["special"], r["special_data"] = "", ""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0].keys()), lineterminator="\n")
    w.writeheader()
    w.writerows(old)
    c = Branch.from_csv(buf.getvalue())[0]
    assert np.array_equal(c.P, b.P) and np.array_equal(c.U, b.U)
    assert [s.label for s in c.special] == [s.label for s in b.special
                                             if s.index not in shared_rows]


def test_corrupt_arrays_are_refused(shared):
    m, b = shared
    text = b.to_csv()
    rows = list(csv.DictReader(io.StringIO(text)))
    k = next(i for i, r in enumerate(rows) if r["special"].startswith("["))
    for cell, data in (("[not json", None), ("[]", None), ('[{"label": 1}]', None),
                       (None, "[{}]"), (None, "{}")):
        bad = [dict(r) for r in rows]
        if cell is not None:
            bad[k]["special"] = cell
        if data is not None:
            bad[k]["special_data"] = data
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=list(rows[0].keys()), lineterminator="\n")
        w.writeheader()
        w.writerows(bad)
        with pytest.raises(FileFormatError):
            Branch.from_csv(buf.getvalue())
