"""``SpecialPoint.data``: classification and switching data of equilibria's and cycles'
special points, written to and read back from branch files (JSON and CSV, old files
without it still load); the zero-amplitude end of a smooth cycle branch is its Hopf point.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

import bifurcation_models as bm
from contin import CycleObject, FixedPointObject, HybridModel, Parameter, continuation
from contin.branch import Branch, load_branches, save_branches
from contin.errors import FileFormatError


@pytest.fixture(scope="module")
def rossler_branch():
    return continuation.branch(bm.rossler(), "cycle", "c", 2.7, 3.0)


def _same(a, b):
    assert set(a) == set(b)
    for k in a:
        if isinstance(a[k], np.ndarray):
            assert isinstance(b[k], np.ndarray) and a[k].dtype.kind == b[k].dtype.kind
            assert np.array_equal(a[k], b[k]), k
        else:
            assert type(a[k]) is type(b[k]) and a[k] == b[k], k


def test_period_doubling_data_of_a_cycle(rossler_branch):
    """The flip's multiplier -1 and its eigenvector: ``M v = -v`` for the monodromy of an
    independent scipy integration of the variational equations over the period."""
    sp = rossler_branch.special_points("period-doubling")[0]
    d = sp.data
    assert d["multiplier"].real == pytest.approx(-1.0, abs=1e-7) and d["signature_repeats"] == 2
    x0, T = sp.u[:3], sp.u[3]
    c = sp.parameters["c"]
    M = bm.monodromy(lambda s: np.array(bm._rossler_rhs(c)(0.0, s)),
                     lambda s: bm._rossler_jac(s, c), x0, T)
    v = d["eigenvector"]
    assert np.linalg.norm(M @ v + v) < 1e-6 and np.linalg.norm(v) == pytest.approx(1.0)
    assert np.min(np.abs(d["multipliers"] + 1)) < 1e-7


def test_cycle_fold_data_is_the_radial_direction():
    """Bautin normal form ``r' = mu r + 2 r^3 - r^5``: at the fold of cycles the multiplier
    +1 belongs to the radial direction, ``(1, 0)`` at the start on ``y = 0``."""
    b = continuation.branch(bm.bautin(), "cycle", "mu", -0.9, -1.1)
    sp = b.special_points("cycle-fold")[0]
    assert sp.data["multiplier"] == pytest.approx(1.0, abs=1e-8)
    assert abs(sp.data["eigenvector"][0]) == pytest.approx(1.0, abs=1e-8)


@pytest.mark.parametrize("ext", ["json", "csv"])
def test_data_round_trips_through_branch_files(tmp_path, rossler_branch, ext):
    hopf = continuation.branch(bm.brusselator(), "equilibrium", "B", 2.0, 4.0)
    for b in (rossler_branch, hopf):
        path = tmp_path / f"b.{ext}"
        b.save(path)
        c = Branch.load(path)
        assert [s.label for s in c.special] == [s.label for s in b.special]
        for s, t in zip(b.special, c.special):
            _same(s.data, t.data)
    assert hopf.special[0].data["lyapunov"] < 0 and "frequency" in hopf.special[0].data
    save_branches([rossler_branch, hopf], tmp_path / f"two.{ext}")
    two = load_branches(tmp_path / f"two.{ext}")
    _same(two[0].special_points("period-doubling")[0].data,
          rossler_branch.special_points("period-doubling")[0].data)


def test_files_without_data_still_load(tmp_path, rossler_branch):
    """Files written before special-point data existed: JSON without ``data`` entries, CSV
    without the ``special_data`` column."""
    d = rossler_branch.to_dict()
    for sp in d["special_points"]:
        del sp["data"]
    (tmp_path / "old.json").write_text(json.dumps(d))
    b = Branch.load(tmp_path / "old.json")
    assert b.special_points("period-doubling")[0].data == {}
    lines = rossler_branch.to_csv().splitlines()
    head = lines[0].split(",")
    k = head.index("special_data")
    import csv
    import io
    rows = list(csv.reader(io.StringIO(rossler_branch.to_csv())))
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows([r[:k] + r[k + 1:] for r in rows])
    (tmp_path / "old.csv").write_text(buf.getvalue())
    b = Branch.load(tmp_path / "old.csv")
    assert [s.label for s in b.special] == [s.label for s in rossler_branch.special]
    assert all(s.data == {} for s in b.special)


def test_corrupt_data_is_a_file_format_error(tmp_path, rossler_branch):
    d = rossler_branch.to_dict()
    d["special_points"][0]["data"] = {"multiplier": {"__complex__": ["x", 0.0]}}
    (tmp_path / "bad.json").write_text(json.dumps(d))
    with pytest.raises(FileFormatError, match="special point data"):
        Branch.load(tmp_path / "bad.json")
    d["special_points"][0]["data"] = [1, 2]
    (tmp_path / "bad.json").write_text(json.dumps(d))
    with pytest.raises(FileFormatError, match="must be an object"):
        Branch.load(tmp_path / "bad.json")


# ---------------------------------------------------------------------- Hopf end of a cycle branch
def moving_hopf(a: float = -1.0, w: float = 2.0) -> HybridModel:
    """The Hopf normal form about a moving equilibrium ``(X, Y) = (x - mu/2, y)``:
    ``X' = mu X - w Y + a X R^2``, ``Y' = w X + mu Y + a Y R^2``.  Cycles ``R^2 = -mu / a``
    (for ``a < 0``: ``mu > 0``) with period ``2 pi / w``; the Hopf point is ``mu = 0`` with
    the equilibrium at the origin and frequency ``w``.  The section ``y = 0`` upwards."""
    m = HybridModel("moving-hopf", ["x", "y"], [Parameter("mu", 0.3, "", -10, 10)])
    mu = m.p["mu"]
    X, Y = m.x[0] - mu / 2, m.x[1]
    R2 = X ** 2 + Y ** 2
    m.add_mode("flow", [mu * X - w * Y + a * X * R2, w * X + mu * Y + a * Y * R2])
    m.add_object(FixedPointObject("equilibrium", "flow", lambda v: np.array([v["mu"] / 2, 0.0])))
    m.add_section("section", m.x[1], +1)
    m.add_object(CycleObject("cycle", segments=[("flow", "section")],
                             guess=lambda v: np.array([v["mu"] / 2 + math.sqrt(max(-v["mu"] / a, 1e-12)), 0.0])))
    return m


def test_cycle_branch_shrinking_onto_a_hopf_point_ends_labelled_hopf(tmp_path):
    m = moving_hopf()
    b = continuation.branch(m, "cycle", "mu", 0.3, -0.1)
    sp = b.special[-1]
    assert sp.label == "hopf" and b.labels[-1] == "hopf" and sp.kind == "smooth"
    assert not b.special_points("section-tangency")
    # the Hopf point itself: mu = 0, the equilibrium at the origin, T = 2 pi / w
    assert abs(sp.value) < 1e-12 and np.max(np.abs(sp.u[:2])) < 1e-12
    assert sp.u[2] == pytest.approx(math.pi, rel=1e-12) == sp.period
    assert sp.data["frequency"] == pytest.approx(2.0, rel=1e-12)
    assert b.values()[-1] == sp.value and np.array_equal(b.U[-1], sp.u)
    assert np.allclose(np.abs(b.multipliers[-1]), 1.0, atol=1e-12)
    # it is a solution of the shooting equations (checked on reload by orbit())
    b.save(tmp_path / "h.json")
    c = Branch.load(tmp_path / "h.json", model=m)
    assert c.special[-1].label == "hopf" and c.orbit(len(c) - 1, model=m)
    # the same point found by the equilibrium's Hopf test
    eq = continuation.locate(m, "mu", label="hopf", obj="equilibrium")
    assert abs(eq.value - sp.value) < 1e-12
    # (locate traces with its own steps: the same point to the location's accuracy)
    assert abs(continuation.locate(m, "mu", label="hopf", obj="cycle",
                                   bounds=(-0.1, 0.3)).value - sp.value) < 1e-12


def test_a_genuine_section_tangency_is_not_relabelled():
    """A cycle that slides off its section at finite amplitude keeps ``section-tangency``:
    the Hopf normal-form circle ``r^2 = mu`` on the section ``y = 0.5`` (upwards) meets it
    tangentially where ``r = 0.5``, ``mu = 0.25``."""
    m = HybridModel("offset-section", ["x", "y"], [Parameter("mu", 1.0, "", -10, 10)])
    x, y = m.x[0], m.x[1]
    mu = m.p["mu"]
    r2 = x ** 2 + y ** 2
    m.add_mode("flow", [mu * x - y - x * r2, x + mu * y - y * r2])
    m.add_section("section", y - 0.5, +1)
    m.add_object(CycleObject("cycle", segments=[("flow", "section")],
                             guess=lambda v: np.array([math.sqrt(max(v["mu"] - 0.25, 0.0)), 0.5])))
    b = continuation.branch(m, "cycle", "mu", 1.0, 0.1)
    sp = b.special[-1]
    assert sp.label == "section-tangency" and sp.value == pytest.approx(0.25, abs=1e-9)
