"""Command-line input a user gets wrong, and output a user asks for: file names, numbers,
repeated and abbreviated options, standard output, plots, the progress line."""
from __future__ import annotations

import json
import os
import pty
import subprocess
from pathlib import Path

import pytest

import contin
from contin import cli
from script_helpers import contin_script

FP = ["branch", "drillstring", "--param", "Omega2", "--from", "4", "--to", "4.3",
      "--object", "fixed-point"]
FOLD = ["fold", "drillstring", "--param", "Omega2"]


def run(capsys, *argv):
    code = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def refused(capsys, tmp_path, monkeypatch, argv, words):
    monkeypatch.chdir(tmp_path)
    code, out, err = run(capsys, *argv)
    assert code == 2, err
    assert out == ""
    assert err.endswith("\n") and err.count("\n") == 1 and "Traceback" not in err, repr(err)
    assert words in err, err
    assert list(tmp_path.iterdir()) == []


BAD = [
    # file names
    (FP + ["--out", ""], "--out needs a file name (or - for standard output), got ''"),
    (FP + ["--out", "  "], "--out needs a file name"),
    (FP + ["--out", "x" * 300 + ".json"], "the file name is 305 characters"),
    (FP + ["--out", "x" * 250 + ".csv"], "at most 241 are possible"),
    (FP + ["--plot", ""], "--plot needs a file name"),
    (FP + ["--plot", "b.gif"], "unknown file type '.gif', use .png or .pdf or .svg"),
    (FP + ["--plot", "/nonexistent-dir/b.png"], "does not exist"),
    # repeated single-valued options
    (FOLD + ["--convention", "printed", "--convention", "physical"], "--convention given twice"),
    (FP + ["--out", "a.json", "--out", "b.json"], "--out given twice"),
    (FOLD + ["--param", "k2"], "--param given twice"),
    (FP + ["--from", "4.1"], "--from given twice"),
    (FP + ["--max-points", "10", "--max-points", "20"], "--max-points given twice"),
    (FOLD + ["--object", "stick-slip", "--object", "unstable"], "--object given twice"),
    # abbreviations
    (FOLD + ["--par", "k2"], "unrecognized arguments: --par k2"),
    (FOLD + ["--js"], "unrecognized arguments: --js"),
    (FP[:-2] + ["--obj", "fixed-point"], "unrecognized arguments: --obj"),
    # numbers
    (FOLD + ["--set", "J1=3_74"], "no digit separators"),
    (FOLD + ["--set", "J1=３７４"], "use the digits 0-9"),          # full-width
    (FOLD + ["--set", "J1=٣٧٤"], "use the digits 0-9"),            # Arabic-Indic
    (FOLD + ["--set", "J1=1e-400"], "'1e-400' underflows to 0"),
    (FOLD + ["--set", "J1=1e400"], "'1e400' overflows"),
    (FOLD + ["--set", "J1=0x10"], "'0x10' is not a number"),
    (["fold", "drillstring", "--param", "Omega2", "--from", "1_0", "--to", "6"], "no digit separators"),
    (["fold", "drillstring", "--param", "Omega2", "--from", "５", "--to", "6"], "use the digits 0-9"),
    (["fold", "drillstring", "--param", "Omega2", "--from", "1e-400", "--to", "6"], "underflows to 0"),
    (FP + ["--max-step", "1_0"], "no digit separators"),
    (FP + ["--max-points", "１０"], "is not an integer (digits 0-9)"),
    (FP + ["--max-points", "1_000"], "is not an integer"),
]


@pytest.mark.parametrize("argv, words", BAD, ids=[" ".join(a[-2:])[:40] for a, _ in BAD])
def test_refused_with_one_line(capsys, tmp_path, monkeypatch, argv, words):
    refused(capsys, tmp_path, monkeypatch, argv, words)


def test_numbers_that_are_accepted():
    assert cli.parse_number("1e-300") == 1e-300
    assert cli.parse_number("-.5") == -0.5
    assert cli.parse_number("+3.") == 3.0
    assert cli.parse_number("0e0") == 0.0 and cli.parse_number("0.000") == 0.0
    assert cli.parse_number("inf") == float("inf")
    assert cli.parse_number(" 374 ") == 374.0


def test_stdout_on_dev_full_exits_2_with_one_line():
    if not Path("/dev/full").exists():
        pytest.skip("no /dev/full")
    with open("/dev/full", "w") as full:
        p = subprocess.run([contin_script(), "models"], stdout=full, stderr=subprocess.PIPE,
                           text=True, timeout=120)
    assert p.returncode == 2
    assert p.stderr == "contin: cannot write to standard output: No space left on device\n"


def test_long_output_file_name_through_the_script(tmp_path):
    p = subprocess.run([contin_script(), *FP, "--out", str(tmp_path / ("y" * 300 + ".csv"))],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and p.stdout == ""
    assert p.stderr.count("\n") == 1 and "file name is 304 characters" in p.stderr


# ---------------------------------------------------------------------- output
def test_out_dash_writes_the_branches_to_stdout(capsys, tmp_path):
    code, out, err = run(capsys, *FP, "--out", "-")
    assert code == 0, err
    path = tmp_path / "b.json"
    path.write_text(out)
    (b,) = contin.load_branches(path)
    assert b.object == "fixed-point" and len(b) >= 2
    assert json.loads(out)["format"] == "contin-branches"


def test_out_dash_writes_the_fold_curve_as_csv(capsys, tmp_path):
    code, out, err = run(capsys, "fold-curve", "drillstring", "--params", "k2", "Omega2",
                         "--from", "0", "--to", "0.2", "--out", "-")
    assert code == 0, err
    path = tmp_path / "c.csv"
    path.write_text(out)
    c = contin.Branch.load(path)
    assert c.free == ["k2", "Omega2"] and len(c) >= 2


@pytest.mark.parametrize("command", [
    FP + ["--to", "7"][:0],
    ["fold-curve", "drillstring", "--params", "k2", "Omega2", "--from", "0", "--to", "0.3",
     "--out", "{tmp}/c.csv"],
], ids=["branch", "fold-curve"])
def test_plot_draws_a_png(capsys, tmp_path, command):
    png = tmp_path / "diagram.png"
    argv = [a.replace("{tmp}", str(tmp_path)) for a in command] + ["--plot", png]
    code, out, err = run(capsys, *argv)
    assert code == 0, err
    assert f"drew {png}" in out
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]   # no temporary left


def test_plot_marks_the_special_points(tmp_path, monkeypatch):
    """The branches drawn are the computed ones, with their special points annotated."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    drawn = {}
    real = plt.Figure.savefig

    def keep(fig, *a, **k):
        ax = fig.axes[0]
        drawn["labels"] = [t.get_text() for t in ax.texts]
        drawn["lines"] = len(ax.lines)
        return real(fig, *a, **k)

    monkeypatch.setattr(plt.Figure, "savefig", keep)
    code = cli.main(["branch", "drillstring", "--param", "Omega2", "--from", "4", "--to", "6",
                     "--object", "stick-slip", "--plot", str(tmp_path / "b.png")])
    assert code == 0
    assert "fold" in drawn["labels"]


# ---------------------------------------------------------------------- progress
def _run_on_a_terminal(argv, tmp_path):
    """Run the script with stderr on a pseudo-terminal; (exit code, stdout, stderr bytes)."""
    master, slave = pty.openpty()
    out_file = tmp_path / "stdout.txt"
    try:
        with open(out_file, "wb") as out:
            p = subprocess.Popen([contin_script(), *argv], stdout=out, stderr=slave,
                                 stdin=subprocess.DEVNULL,
                                 env={**os.environ, "CONTIN_COMPILE": "off"})
        os.close(slave)
        chunks = []
        while True:
            try:
                data = os.read(master, 4096)
            except OSError:              # EIO: the child closed the terminal
                break
            if not data:
                break
            chunks.append(data)
        p.wait(timeout=120)
    finally:
        os.close(master)
    return p.returncode, out_file.read_bytes(), b"".join(chunks)


LONG = ["branch", "drillstring", "--param", "Omega2", "--from", "4", "--to", "5.5",
        "--object", "stick-slip", "--max-step", "0.002"]


def test_progress_line_on_a_terminal(tmp_path):
    code, out, err = _run_on_a_terminal(LONG, tmp_path)
    assert code == 0
    assert b"\r\x1b[Kcontin: stick-slip in Omega2 ... " in err
    assert err.endswith(b"\r\x1b[K")                 # the line is cleared at the end
    assert b"\n" not in err                            # one updating line
    assert b"stop reasons:" in out


def test_no_progress_with_quiet_or_without_a_terminal(tmp_path):
    code, out, err = _run_on_a_terminal(LONG + ["--quiet"], tmp_path)
    assert code == 0 and err == b""
    p = subprocess.run([contin_script(), *LONG], capture_output=True, timeout=120)
    assert p.returncode == 0 and p.stderr == b""
