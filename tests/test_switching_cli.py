"""``contin switch MODEL --from-point FILE[:OBJECT]:INDEX --to B``: a Hopf point of a branch
file onto its cycles (checked against the normal form's closed form ``r = sqrt(-mu/a)``),
and bad input: exit 2, one line on stderr, no traceback."""
import math

import numpy as np
import pytest

from contin import cli, load_branches

MODEL = '''
import math
import numpy as np
from contin import CycleObject, FixedPointObject, HybridModel, Parameter


def hopf():
    m = HybridModel("hopf-nf", ["x", "y"], [Parameter("mu", -0.5, "", -10, 10),
                                            Parameter("a", -1.0), Parameter("b", 0.5),
                                            Parameter("w", 2.0, "", 0, 100, low_open=True)])
    x, y = m.x[0], m.x[1]
    mu, a, b, w = (m.p[k] for k in ("mu", "a", "b", "w"))
    r2 = x ** 2 + y ** 2
    m.add_mode("flow", [mu * x - w * y + (a * x - b * y) * r2,
                        w * x + mu * y + (b * x + a * y) * r2])
    m.add_section("section", y, +1)
    m.add_observable("x", x)
    m.add_object(FixedPointObject("origin", "flow", lambda v: np.zeros(2)))
    m.add_object(CycleObject("cycle", segments=[("flow", "section")],
                             guess=lambda v: np.array([math.sqrt(max(-v["mu"] / v["a"], 1e-9)), 0.0])))
    return m
'''


def run(capsys, *argv):
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def one_line(err: str) -> None:
    assert err.endswith("\n") and err.count("\n") == 1 and "Traceback" not in err, repr(err)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("switch")
    (d / "nf.py").write_text(MODEL)
    spec = f"{d / 'nf.py'}:hopf"
    code = cli.main(["branch", spec, "--param", "mu", "--from", "-0.5", "--to", "0.5",
                     "--object", "all", "--out", str(d / "both.json"), "--quiet"])
    assert code == 0
    code = cli.main(["branch", spec, "--param", "mu", "--from", "-0.5", "--to", "0.5",
                     "--object", "origin", "--out", str(d / "fp.json"), "--quiet"])
    assert code == 0
    (fp,) = load_branches(d / "fp.json")
    (h,) = fp.special_points("hopf")
    return d, spec, h.index


def test_switch_from_a_hopf_point_of_a_branch_file(files, capsys):
    d, spec, i = files
    out = d / "cycles.csv"
    code, text, err = run(capsys, "switch", spec, "--from-point", f"{d / 'fp.json'}:{i}",
                          "--to", "0.3", "--out", out, "--quiet")
    assert code == 0, err
    assert "switched from the hopf of origin at mu=0" in text and "stop reason" in text
    (c,) = load_branches(out)
    mu = c.values()
    assert c.object == "cycle" and abs(mu[-1] - 0.3) < 1e-12 and np.all(mu > 0)
    assert np.max(np.abs(c.U[:, 0] - np.sqrt(mu))) < 1e-9          # r = sqrt(-mu/a), a = -1
    assert np.max(np.abs(c.summary("x_max") - np.sqrt(mu))) < 1e-6
    # a file of several branches: FILE:OBJECT:INDEX
    code, text, err = run(capsys, "switch", spec, "--from-point", f"{d / 'both.json'}:origin:{i}",
                          "--to", "0.05", "--quiet")
    assert code == 0, err
    assert math.isclose(float(text.strip().splitlines()[-3].split()[2]), 0.05)


@pytest.mark.parametrize("point,extra,match", [
    ("{fp}:1", [], "not a special point (special points: {i} hopf"),
    ("{fp}:999", [], "has 11 points"),
    ("{fp}:x", [], "must be an integer"),
    ("{d}/missing.json:3", [], "does not exist"),
    ("{fp}", [], "FILE[:OBJECT]:INDEX"),
    ("{both}:{i}", [], "holds 2 branches"),
    ("{both}:nothing:{i}", [], "no branch of object 'nothing'"),
    ("{fp}:10", [], "cannot switch at the 'end' point"),
    ("{fp}:{i}", ["--to", "-0.3"], "other side of the point"),
    ("{fp}:{i}", ["--amplitude", "-1"], "amplitude must be a positive"),
    ("{fp}:{i}", ["--object", "origin"], "not a smooth cycle"),
])
def test_switch_bad_input(files, capsys, point, extra, match):
    d, spec, i = files
    fmt = dict(fp=d / "fp.json", both=d / "both.json", d=d, i=i)
    argv = ["switch", spec, "--from-point", point.format(**fmt)]
    argv += extra if "--to" in extra else ["--to", "0.3", *extra]
    code, out, err = run(capsys, *argv)
    assert code == 2, (out, err)
    one_line(err)
    assert match.format(**fmt) in err, err
