"""``contin locate --label L`` and ``contin curve --label L`` for the labels of equilibria
and cycles, on small normal forms in a user's model file (closed forms in the docstrings
of the functions written here), and bad input: exit non-zero, one line on stderr."""
from __future__ import annotations

import inspect
import json

import numpy as np
import pytest

import bifurcation_models as bm
import test_curves
from contin import cli, load_branches

#: a user's model file: the normal forms of the API tests, written out with their imports
MODELS = "\n".join([
    "import math", "import numpy as np",
    "from contin import CycleObject, FixedPointObject, HybridModel, Parameter", "", "",
    inspect.getsource(test_curves.bautin_cycles), "",
    inspect.getsource(bm.bogdanov_takens), "",
    inspect.getsource(test_curves.torus_cycle), "",
    "def _cycle(m, guard, direction, guess):",
    "    m.add_section('section', guard, direction)",
    "    m.add_object(CycleObject('cycle', segments=[('flow', 'section')], guess=guess))", "",
    inspect.getsource(bm.rossler)])


def run(capsys, *argv):
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def one_line(err: str) -> None:
    assert err.endswith("\n") and err.count("\n") == 1, repr(err)
    assert "Traceback" not in err


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    path = tmp_path_factory.mktemp("m") / "normal_forms.py"
    path.write_text(MODELS)
    return path


def test_locate_hopf_cycle_fold_and_fold_with_their_data(capsys, models):
    code, out, err = run(capsys, "locate", f"{models}:bautin_cycles", "--param", "mu", "--label", "hopf",
                         "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["object"] == "origin" and abs(d["value"]) < 1e-12      # the fixed point by default
    assert d["data"]["lyapunov"] == pytest.approx(2.0, rel=1e-9)    # l1 = 2 b, b = 1
    assert d["data"]["criticality"] == "subcritical" and d["label"] == "hopf"
    code, out, err = run(capsys, "locate", f"{models}:bautin_cycles", "--param", "mu", "--label",
                         "cycle-fold", "--from", "-0.3", "--to", "-0.2", "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["object"] == "cycle" and abs(d["value"] + 0.25) < 1e-10
    assert d["data"]["multiplier"]["re"] == pytest.approx(1.0, abs=1e-8)
    assert len(d["data"]["eigenvector"]) == 2
    code, out, err = run(capsys, "locate", f"{models}:bogdanov_takens", "--param", "beta1", "--label", "fold")
    assert code == 0, err
    assert "fold of equilibrium in beta1" in out and "data: " in out
    assert "beta1 = 0.25" in out or "beta1 = 0.2499999" in out


@pytest.mark.parametrize("func, param, lo, hi, label, value", [
    ("rossler", "c", 2.7, 3.0, "period-doubling", 2.8324450278621),   # Poincare-map bisection
    ("torus_cycle", "nu", -0.1, 0.1, "torus", 0.0),                   # nu = eta^2, eta = 0
])
def test_locate_period_doubling_and_torus(capsys, models, func, param, lo, hi, label, value):
    code, out, err = run(capsys, "locate", f"{models}:{func}", "--param", param, "--label", label,
                         "--from", lo, "--to", hi, "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["label"] == label and abs(d["value"] - value) < 1e-9
    mu = d["data"]["multiplier"]
    assert abs(complex(mu["re"], mu["im"])) == pytest.approx(1.0, abs=1e-7)


def test_curve_of_a_fold_of_cycles_and_of_a_fold_of_equilibria(capsys, models, tmp_path):
    out_file = tmp_path / "cf.csv"
    code, out, err = run(capsys, "curve", f"{models}:bautin_cycles", "--label", "cycle-fold",
                         "--params", "b", "mu", "--from", "0.5", "--to", "1.5", "--out", out_file)
    assert code == 0, err
    (c,) = load_branches(out_file)
    b, mu = c.values("b"), c.values("mu")
    assert b.min() == pytest.approx(0.5) and b.max() == pytest.approx(1.5)
    assert np.max(np.abs(mu + b ** 2 / 4)) < 1e-9 and c.meta["curve_of"] == "cycle-fold"
    out_file = tmp_path / "f.json"
    code, out, err = run(capsys, "curve", f"{models}:bogdanov_takens", "--label", "fold", "--params", "beta2",
                         "beta1", "--from", "-1", "--to", "2", "--out", out_file)
    assert code == 0, err
    assert "bogdanov-takens at beta2=" in out
    (c,) = load_branches(out_file)
    assert np.max(np.abs(c.values("beta1") - c.values("beta2") ** 2 / 4)) < 1e-10
    (bt,) = c.special_points("bogdanov-takens")
    assert abs(bt.parameters["beta2"]) < 1e-9


@pytest.mark.parametrize("argv, code, words", [
    (["curve", "{m}:bautin_cycles", "--label", "hopf", "--params", "mu", "mu", "--from", "0", "--to", "1",
      "--out", "{d}/x.csv"], 2, "two different parameters"),
    (["curve", "{m}:bautin_cycles", "--label", "hopf", "--params", "b", "mu", "--from", "1", "--to", "1",
      "--out", "{d}/x.csv"], 2, "b"),
    (["curve", "{m}:bautin_cycles", "--label", "hopf", "--params", "b", "nope", "--from", "0", "--to", "1",
      "--out", "{d}/x.csv"], 2, "nope"),
    (["locate", "{m}:bautin_cycles", "--param", "mu", "--label", "period-doubling", "--from", "-0.5",
      "--to", "0.5"], 1, "no period-doubling"),
    (["locate", "{m}:bogdanov_takens", "--param", "beta1", "--label", "hopf", "--object", "cycle"], 2,
     "unknown object"),
])
def test_bad_input_exits_non_zero_with_one_line(capsys, models, tmp_path, argv, code, words):
    got, out, err = run(capsys, *[a.format(m=models, d=tmp_path) for a in argv])
    assert got == code, err
    one_line(err)
    assert words in err
