"""MODEL on the command line: built-in names, ``path/to/file.py:function`` user models,
``contin models``, ``--object``/``--label``, and the hook for extra subcommands."""
from __future__ import annotations

import json
import subprocess
import textwrap

import pytest

from contin import cli
from script_helpers import contin_script

#: closed form of the fold in Omega2 of the drill-string pendulum (docs/model.md)
OMEGA2_FOLD = 5.226288804945475

#: a user's model file: the stick-slip oscillator of the paper declared from scratch with
#: the public API (printed convention), so its fold must be the closed form above
USER_MODEL = textwrap.dedent('''
    """A friction oscillator written by a user."""
    import numpy as np
    from contin import CycleObject, HybridModel, Parameter


    def oscillator(convention=None):
        if convention not in (None, "plain"):
            raise ValueError(f"unknown convention {convention!r}")
        m = HybridModel("user-oscillator", ["phi", "w"], [
            Parameter("J1", 374.0, "kg m^2", 0.0, 1e6, low_open=True),
            Parameter("c1", 42.0, "N m s/rad", 0.0, 1e5, low_open=True),
            Parameter("k1", 473.0, "N m/rad", 0.0, 1e6, low_open=True),
            Parameter("Omega2", 4.6, "rad/s", 0.0, 1e3, low_open=True),
            Parameter("Tbs", 2000.0, "N m", 0.0, 1e7, low_open=True),
            Parameter("Tbd", 4000.0, "N m", 0.0, 1e7, low_open=True),
        ], variant=convention or "")
        phi, w = m.x[0], m.x[1]
        p = m.p
        T = p["k1"] * phi
        m.add_mode("slip", [w - p["Omega2"], (p["Tbd"] - p["c1"] * w - T) / p["J1"]])
        m.add_mode("stick", [-p["Omega2"], 0 * w])
        m.add_surface("release", T - p["Tbs"], direction=-1, tangency_label="no-release")
        m.add_surface("stop", w, direction=-1, tangency_label="fold")
        m.add_transition("slip", "stop", "stick")
        m.add_transition("stick", "release", "slip")
        m.add_observable("speed", w, "rad/s")
        m.add_object(CycleObject("cycle", ("slip", "stick"),
                                 lambda v: np.array([v["Tbs"] / v["k1"], 0.0])))
        return m


    def not_a_model():
        return 42


    def broken():
        x = 1
        raise ValueError("the user's mistake")


    NUMBER = 7
''')


def run(capsys, *argv):
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def one_line(err: str) -> None:
    assert err.endswith("\n") and err.count("\n") == 1 and "Traceback" not in err, repr(err)


@pytest.fixture
def user_file(tmp_path):
    path = tmp_path / "mymodel.py"
    path.write_text(USER_MODEL)
    return path


def test_user_model_fold_is_the_closed_form(capsys, user_file):
    code, out, err = run(capsys, "fold", f"{user_file}:oscillator", "--param", "Omega2", "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["model"] == "user-oscillator" and d["object"] == "cycle" and d["label"] == "fold"
    assert abs(d["value"] - OMEGA2_FOLD) < 1e-9
    assert set(d["segment_times"]) == {"slip", "stick"}
    assert d["slip_time"] == d["segment_times"]["slip"]


def test_user_model_set_and_convention(capsys, user_file):
    """--set moves the user's base values exactly as the built-in's (same equations);
    --convention is passed to the function only when given."""
    code, out, err = run(capsys, "fold", f"{user_file}:oscillator", "--param", "Omega2",
                         "--set", "c1=45", "--convention", "plain", "--json")
    assert code == 0, err
    user = json.loads(out)
    assert user["convention"] == "plain" and user["parameters"]["c1"] == 45.0
    code, out, err = run(capsys, "fold", "drillstring", "--param", "Omega2", "--set", "c1=45",
                         "--json")
    assert code == 0, err
    assert user["value"] == pytest.approx(json.loads(out)["value"], rel=1e-10)
    assert user["value"] != pytest.approx(OMEGA2_FOLD, rel=1e-6)


def test_user_model_branch_and_fold_curve(capsys, user_file, tmp_path):
    code, out, err = run(capsys, "branch", f"{user_file}:oscillator", "--param", "Omega2",
                         "--from", "4", "--to", "6", "--out", tmp_path / "b.json")
    assert code == 0, err
    assert "speed_max" in out and "cycle" in out
    code, out, err = run(capsys, "fold-curve", f"{user_file}:oscillator", "--params", "c1",
                         "Omega2", "--from", "40", "--to", "44", "--object", "cycle",
                         "--label", "fold", "--out", tmp_path / "c.csv")
    assert code == 0, err
    assert "fold curve of cycle in (c1, Omega2)" in out


@pytest.mark.parametrize("spec, words", [
    ("{dir}/absent.py:oscillator", "model file {dir}/absent.py does not exist"),
    ("{dir}:oscillator", "is not a file"),
    ("{file}:nothing", "has no function 'nothing' (it defines broken, not_a_model, oscillator)"),
    ("{file}:not_a_model", "returned int, not a contin.HybridModel"),
    ("{file}:NUMBER", "NUMBER is a int, not a function"),
    ("{file}:broken", "raised ValueError at line {line}: the user's mistake"),
    ("{file}:2bad", "'2bad' is not a function name"),
    ("{syntax}:f", "line 3: SyntaxError"),
    ("{importerr}:f", "line 2: ZeroDivisionError: division by zero"),
    ("{exits}:f", "SystemExit"),
    ("nomodel", "unknown model 'nomodel'; known: drillstring"),
])
def test_bad_model_files_exit_2_with_one_line(capsys, tmp_path, user_file, spec, words):
    (tmp_path / "syntax.py").write_text("def f():\n    return 1\ndef (:\n")
    (tmp_path / "importerr.py").write_text("import math\nx = 1 / 0\n")
    (tmp_path / "exits.py").write_text("import sys\nsys.exit(3)\n")
    fill = {"dir": str(tmp_path), "file": str(user_file), "syntax": str(tmp_path / "syntax.py"),
            "importerr": str(tmp_path / "importerr.py"), "exits": str(tmp_path / "exits.py"),
            "line": USER_MODEL.splitlines().index('    raise ValueError("the user\'s mistake")') + 1}
    code, out, err = run(capsys, "fold", spec.format(**fill), "--param", "Omega2")
    assert code == 2, err
    assert out == ""
    one_line(err)
    assert words.format(**fill) in err, err


def test_convention_to_a_function_that_takes_none(capsys, tmp_path, user_file):
    path = tmp_path / "plain.py"
    path.write_text(f"import sys\nsys.path.insert(0, {str(tmp_path)!r})\n"
                    "from mymodel import oscillator\n\ndef model():\n    return oscillator()\n")
    code, out, err = run(capsys, "fold", f"{path}:model", "--param", "Omega2",
                         "--convention", "x")
    assert code == 2
    one_line(err)
    assert "does not take a convention (--convention x was given)" in err


def test_user_model_bad_set_names_the_parameter(capsys, user_file):
    code, out, err = run(capsys, "fold", f"{user_file}:oscillator", "--param", "Omega2",
                         "--set", "k2=1")
    assert code == 2
    one_line(err)
    assert "unknown parameter 'k2' for model user-oscillator" in err


def test_load_model_rebuilds_a_user_model_by_name(user_file):
    """What a worker process gets: the spec string and the values, nothing unpicklable."""
    m = cli.load_model(f"{user_file}:oscillator", c1=45.0)
    assert m.name == "user-oscillator" and m.values["c1"] == 45.0
    assert cli.load_model("drillstring", convention="physical").variant == "physical"


def test_script_with_a_user_model(user_file):
    p = subprocess.run([contin_script(), "fold", f"{user_file}:oscillator", "--param", "Omega2",
                        "--json"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert abs(json.loads(p.stdout)["value"] - OMEGA2_FOLD) < 1e-9


# ---------------------------------------------------------------------- --object, --label
def test_fold_object_and_label(capsys):
    code, out, err = run(capsys, "fold", "drillstring", "--param", "Omega2", "--object",
                         "unstable", "--label", "fold", "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["object"] == "unstable" and d["label"] == "fold"
    assert abs(d["value"] - OMEGA2_FOLD) < 1e-9          # the same fold, met from the other side
    assert set(d["segment_times"]) == {"slip"}


def test_unknown_object_exits_2(capsys):
    code, out, err = run(capsys, "fold", "drillstring", "--param", "Omega2", "--object", "limit")
    assert code == 2
    one_line(err)
    assert "unknown object 'limit' for model drillstring; known: fixed-point, stick-slip, unstable" in err


def test_label_never_met_exits_1(capsys):
    code, out, err = run(capsys, "fold", "drillstring", "--param", "Omega2", "--label", "bogus")
    assert code == 1
    one_line(err)
    assert "no bogus of stick-slip in Omega2" in err


# ---------------------------------------------------------------------- contin models
def test_models_lists_objects_parameters_units_ranges(capsys):
    code, out, err = run(capsys, "models")
    assert code == 0 and err == ""
    for line in ("J1     = 374 kg m^2, in (0, 1e+06]", "k1     = 473 N m/rad, in (0, 1e+06]",
                 "k2     = 0 N m/rad^3, in [-10000, 10000]", "c1     = 42 N m s/rad"):
        assert line in out, out


# ---------------------------------------------------------------------- extra commands
def test_extra_commands_are_registered(capsys, monkeypatch):
    seen = {}

    def add(p):
        cli.add_model_arguments(p)
        p.add_argument("--param", required=True)

    def work(args):
        model, sets = cli.model_from_args(args)
        seen.update(model=model.name, sets=sets, param=args.param)
        print("swept")
        return 0

    monkeypatch.setattr(cli, "COMMANDS", [cli.Command("demo", "a test command", add, work)])
    code, out, err = run(capsys, "demo", "drillstring", "--param", "Omega2", "--set", "k2=0.5")
    assert code == 0 and out == "swept\n", err
    assert seen == {"model": "drillstring", "sets": {"k2": 0.5}, "param": "Omega2"}
    code, out, err = run(capsys, "demo", "drillstring")
    assert code == 2 and "the following arguments are required: --param" in err


def test_plugin_module_is_optional(monkeypatch, capsys):
    monkeypatch.setattr(cli, "PLUGINS", ("contin.no_such_module",))
    assert cli._plugins() == []
    code, out, err = run(capsys, "sweep", "drillstring")
    assert code == 2 and "invalid choice: 'sweep'" in err


def test_the_sweep_plugin_registers_its_commands(capsys):
    code, out, err = run(capsys, "--help")
    assert code == 0 and "sweep" in out and "basins" in out


# ---------------------------------------------------------------------- issue 9's commands
def _grazing_amplitude(w, k=1.0, c=0.1, d=1.0):
    """Closed form of the grazing of the impact oscillator: the non-impacting orbit of
    x'' + c x' + k x = A cos(w t) is x = A / |k - w^2 + i c w| cos(w t - delta); it grazes the
    stop x = d when its amplitude equals d, A = d sqrt((k - w^2)^2 + (c w)^2)."""
    return d * ((k - w * w) ** 2 + (c * w) ** 2) ** 0.5


@pytest.mark.parametrize("model", ["impact", "{root}/models/impact.py:model"])
def test_impact_fold_and_curve_on_the_command_line(capsys, tmp_path, model):
    from pathlib import Path
    if "impact" not in cli.builtin_models():
        pytest.skip("no impact model in contin.models yet")
    model = model.format(root=Path(__file__).resolve().parent.parent)
    code, out, err = run(capsys, "fold", model, "--param", "A", "--object", "one-impact", "--json")
    assert code == 0, err
    d = json.loads(out)
    assert d["object"] == "one-impact" and d["label"] == "grazing"
    assert abs(d["value"] - _grazing_amplitude(1.0)) < 1e-10
    assert "slip_time" not in d and set(d["segment_times"]) == {"free.1", "free.2"}
    path = tmp_path / "g.csv"
    code, out, err = run(capsys, "fold-curve", model, "--params", "w", "A", "--from", "0.5",
                         "--to", "1.5", "--object", "one-impact", "--out", path)
    assert code == 0, err
    import contin
    c = contin.Branch.load(path)
    w, A = c.values("w"), c.values("A")
    assert w.min() == pytest.approx(0.5) and w.max() == pytest.approx(1.5)
    assert max(abs(a - _grazing_amplitude(x)) for x, a in zip(w, A)) < 1e-9


def test_locate_and_curve_commands(capsys, tmp_path):
    """`contin locate` / `contin curve`, the general names of `fold` / `fold-curve`: the
    smooth drill-string's Hopf point against the root of c1 + Tb'(Omega2) = 0 (the trace of
    the linearisation at steady sliding w = Omega2, derived from the friction law written out
    here), and the impact oscillator's grazing curve against its closed form."""
    import math

    import numpy as np
    from scipy.optimize import brentq

    v = {"Tbs": 4000.0, "Tbd": 2000.0, "vs": 1.0, "eps": 0.05, "c1": 42.0}

    def tb(w):          # physical convention: static 4000 above dynamic 2000
        s = math.sqrt(w * w + v["eps"] ** 2)
        return (v["Tbd"] + (v["Tbs"] - v["Tbd"]) * math.exp(-s / v["vs"])) * math.tanh(w / v["eps"])

    slope = lambda w, h=1e-6: (tb(w + h) - tb(w - h)) / (2 * h)
    hopf = brentq(lambda w: v["c1"] + slope(w), 1.0, 10.0, xtol=1e-13)
    code, out, err = run(capsys, "locate", "drillstring-smooth", "--param", "Omega2",
                         "--label", "hopf", "--object", "fixed-point", "--json")
    assert code == 0 and err == ""
    d = json.loads(out)
    assert d["label"] == "hopf" and abs(d["value"] - hopf) < 1e-7
    g = tmp_path / "g.csv"
    code, out, err = run(capsys, "curve", "impact", "--label", "grazing", "--params", "w", "A",
                         "--from", "0.5", "--to", "1.5", "--object", "one-impact", "--out", str(g))
    assert code == 0, err
    from contin import load_branches
    (b,) = load_branches(g)
    w, A = b.values("w"), b.values("A")
    assert w.min() == pytest.approx(0.5) and w.max() == pytest.approx(1.5)
    assert np.max(np.abs(A - np.hypot(1 - w ** 2, 0.1 * w))) < 1e-9


@pytest.mark.parametrize("guess, words", [
    ("lambda v: 1 / 0", "raised ZeroDivisionError"),
    ("lambda v: np.array([1.0, 2.0, 3.0])", "returned shape (3,), not (2,)"),
    ("lambda v: np.array([np.nan, 0.0])", "non-finite"),
])
def test_a_bad_guess_function_exits_2_naming_the_object(capsys, tmp_path, user_file, guess, words):
    """A user's guess function that raises or returns the wrong shape is bad input (exit 2,
    one line naming the object), not an internal error."""
    (tmp_path / "badguess.py").write_text(
        "import numpy as np\nfrom mymodel import oscillator\nfrom contin import CycleObject\n\n"
        "def model():\n    m = oscillator()\n"
        f"    m.add_object(CycleObject('bad', ('slip', 'stick'), {guess}))\n    return m\n")
    import sys
    sys.path.insert(0, str(tmp_path))
    try:
        code, out, err = run(capsys, "branch", f"{tmp_path / 'badguess.py'}:model", "--object", "bad",
                             "--param", "Omega2", "--from", "4.6", "--to", "4.7")
    finally:
        sys.path.remove(str(tmp_path))
        sys.modules.pop("mymodel", None)
    assert code == 2, err
    one_line(err)
    assert "guess function of object bad" in err and words in err, err


def test_fold_json_is_strict_json_for_a_fixed_point(capsys, tmp_path):
    """`contin fold --json` of a fixed point's special point (a spring's equilibrium
    reaching the stop at F = k g = 1): its period does not exist and is null (not NaN,
    which strict JSON parsers refuse)."""
    import json
    (tmp_path / "spring.py").write_text(textwrap.dedent('''
        import numpy as np
        from contin import FixedPointObject, HybridModel, Parameter

        def model():
            m = HybridModel("spring", ["x", "v"], [Parameter("F", 0.5, "", -10, 10)])
            x, v = m.x[0], m.x[1]
            m.add_mode("free", [v, m.p["F"] - x - 0.2 * v])
            m.add_mode("contact", [v, m.p["F"] - x - 10 * (x - 1) - 0.2 * v])
            m.add_surface("touch", x - 1, +1)
            m.add_surface("leave", x - 1, -1)
            m.add_transition("free", "touch", "contact")
            m.add_transition("contact", "leave", "free")
            m.add_object(FixedPointObject("eq", "free", lambda p: np.array([p["F"], 0.0])))
            return m
    '''))
    code, out, err = run(capsys, "fold", f"{tmp_path / 'spring.py'}:model", "--param", "F",
                         "--object", "eq", "--label", "boundary:touch", "--json")
    assert code == 0, err
    d = json.loads(out, parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}"))
    assert d["period"] is None and abs(d["value"] - 1.0) < 1e-10


def test_python_m_contin_runs_the_command_line(capsys):
    """``python -m contin`` is the same command line as the ``contin`` script (it failed with
    "No module named contin.__main__")."""
    import sys
    p = subprocess.run([sys.executable, "-m", "contin", "fold", "drillstring", "--param", "Omega2",
                        "--json"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    code, out, _ = run(capsys, "fold", "drillstring", "--param", "Omega2", "--json")
    assert code == 0 and json.loads(p.stdout) == json.loads(out)
    bad = subprocess.run([sys.executable, "-m", "contin", "fold", "drillstring", "--param", "nosuch"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1
