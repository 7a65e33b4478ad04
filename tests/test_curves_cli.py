"""``contin locate --label L`` and ``contin curve --label L`` for the labels of equilibria
and cycles, on small normal forms in a user's model file (closed forms in the docstrings
of the functions written here), and bad input: exit non-zero, one line on stderr."""
from __future__ import annotations

import json
import textwrap

import numpy as np
import pytest

from contin import cli, load_branches

MODELS = textwrap.dedent('''
    """Normal forms for the command line."""
    import math
    import numpy as np
    from contin import CycleObject, FixedPointObject, HybridModel, Parameter


    def bautin(convention=None):
        """r' = mu r + b r^3 - r^5: Hopf of the origin at mu = 0 (l1 = 2 b), fold of cycles
        at mu = -b^2/4."""
        m = HybridModel("bautin-cli", ["x", "y"], [Parameter("mu", -0.2, "", -1, 1),
                                                   Parameter("b", 1.0, "", -1, 2)])
        x, y = m.x[0], m.x[1]
        mu, b = m.p["mu"], m.p["b"]
        r2 = x ** 2 + y ** 2
        g = b * r2 - r2 ** 2
        m.add_mode("flow", [mu * x - y + g * x, x + mu * y + g * y])
        m.add_object(FixedPointObject("origin", "flow", lambda v: np.zeros(2)))
        m.add_section("section", y, +1)

        def guess(v):
            s = v["b"] / 2 + math.sqrt(max(v["b"] ** 2 / 4 + v["mu"], 0.0))
            return np.array([math.sqrt(max(s, 1e-12)), 0.0])
        m.add_object(CycleObject("cycle", segments=[("flow", "section")], guess=guess))
        return m


    def bt(convention=None):
        """x' = y, y' = beta1 + beta2 x + x^2 - x y: fold curve beta1 = beta2^2/4."""
        m = HybridModel("bt-cli", ["x", "y"], [Parameter("beta1", -0.1, "", -1, 1),
                                               Parameter("beta2", 1.0, "", -2, 2)])
        x, y = m.x[0], m.x[1]
        m.add_mode("flow", [y, m.p["beta1"] + m.p["beta2"] * x + x ** 2 - x * y])

        def near(v):
            r = np.roots([1.0, v["beta2"], v["beta1"]])
            r = r[np.abs(r.imag) < 1e-12].real
            return np.array([r.max() if r.size else -v["beta2"] / 2, 0.0])
        m.add_object(FixedPointObject("equilibrium", "flow", near))
        return m
''')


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
    code, out, err = run(capsys, "locate", f"{models}:bautin", "--param", "mu", "--label", "hopf",
                         "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["object"] == "origin" and abs(d["value"]) < 1e-12      # the fixed point by default
    assert d["data"]["lyapunov"] == pytest.approx(2.0, rel=1e-9)    # l1 = 2 b, b = 1
    assert d["data"]["criticality"] == "subcritical" and d["label"] == "hopf"
    code, out, err = run(capsys, "locate", f"{models}:bautin", "--param", "mu", "--label",
                         "cycle-fold", "--from", "-0.3", "--to", "-0.2", "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["object"] == "cycle" and abs(d["value"] + 0.25) < 1e-10
    assert d["data"]["multiplier"]["re"] == pytest.approx(1.0, abs=1e-8)
    assert len(d["data"]["eigenvector"]) == 2
    code, out, err = run(capsys, "locate", f"{models}:bt", "--param", "beta1", "--label", "fold")
    assert code == 0, err
    assert "fold of equilibrium in beta1" in out and "data: " in out
    assert "beta1 = 0.25" in out or "beta1 = 0.2499999" in out


def test_curve_of_a_fold_of_cycles_and_of_a_fold_of_equilibria(capsys, models, tmp_path):
    out_file = tmp_path / "cf.csv"
    code, out, err = run(capsys, "curve", f"{models}:bautin", "--label", "cycle-fold",
                         "--params", "b", "mu", "--from", "0.5", "--to", "1.5", "--out", out_file)
    assert code == 0, err
    (c,) = load_branches(out_file)
    b, mu = c.values("b"), c.values("mu")
    assert b.min() == pytest.approx(0.5) and b.max() == pytest.approx(1.5)
    assert np.max(np.abs(mu + b ** 2 / 4)) < 1e-9 and c.meta["curve_of"] == "cycle-fold"
    out_file = tmp_path / "f.json"
    code, out, err = run(capsys, "curve", f"{models}:bt", "--label", "fold", "--params", "beta2",
                         "beta1", "--from", "-1", "--to", "2", "--out", out_file)
    assert code == 0, err
    assert "bogdanov-takens at beta2=" in out
    (c,) = load_branches(out_file)
    assert np.max(np.abs(c.values("beta1") - c.values("beta2") ** 2 / 4)) < 1e-10
    (bt,) = c.special_points("bogdanov-takens")
    assert abs(bt.parameters["beta2"]) < 1e-9


@pytest.mark.parametrize("argv, code, words", [
    (["curve", "{m}:bautin", "--label", "hopf", "--params", "mu", "mu", "--from", "0", "--to", "1",
      "--out", "{d}/x.csv"], 2, "two different parameters"),
    (["curve", "{m}:bautin", "--label", "hopf", "--params", "b", "mu", "--from", "1", "--to", "1",
      "--out", "{d}/x.csv"], 2, "b"),
    (["curve", "{m}:bautin", "--label", "hopf", "--params", "b", "nope", "--from", "0", "--to", "1",
      "--out", "{d}/x.csv"], 2, "nope"),
    (["locate", "{m}:bautin", "--param", "mu", "--label", "period-doubling", "--from", "-0.5",
      "--to", "0.5"], 1, "no period-doubling"),
    (["locate", "{m}:bt", "--param", "beta1", "--label", "hopf", "--object", "cycle"], 2,
     "unknown object"),
])
def test_bad_input_exits_non_zero_with_one_line(capsys, models, tmp_path, argv, code, words):
    got, out, err = run(capsys, *[a.format(m=models, d=tmp_path) for a in argv])
    assert got == code, err
    one_line(err)
    assert words in err
