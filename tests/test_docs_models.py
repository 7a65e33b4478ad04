"""Every code block of docs/models.md runs.

* A block preceded by ``<!-- file: NAME -->`` is written to ``NAME`` in a scratch folder (the
  page's user model file).
* Python blocks are exec'd in order, in one namespace, with the scratch folder as the
  working directory and on ``sys.path`` (their ``assert`` lines check the numbers the page
  states).
* Console blocks: each ``$ contin ...`` line is run through the command line (in-process,
  ``contin.cli.main``) in the scratch folder, after the Python blocks; it must exit 0.  Where
  the page shows a JSON line under the command, the printed object must have the shown keys,
  and equal numbers where the page shows them in full (an abbreviated ``...`` is skipped).
"""
from __future__ import annotations

import json
import re
import shlex
import sys
from pathlib import Path

import pytest

from contin import cli

PAGE = Path(__file__).resolve().parent.parent / "docs" / "models.md"
FENCE = re.compile(r"(?:<!-- file: (?P<file>[\w./-]+) -->\s*\n)?```(?P<lang>\w+)\n(?P<body>.*?)```",
                   re.S)

#: commands the command line does not support yet (strict: they fail loudly once it does)
NOT_YET: dict[str, str] = {}


def blocks():
    return [(m["lang"], m["body"], m["file"]) for m in FENCE.finditer(PAGE.read_text())]


def commands():
    out = []
    for lang, body, _ in blocks():
        if lang != "console":
            continue
        lines = body.splitlines()
        for i, line in enumerate(lines):
            if line.startswith("$ contin "):
                shown = lines[i + 1] if i + 1 < len(lines) and not lines[i + 1].startswith("$") else ""
                out.append((line[2:], shown))
    return out


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    """The page's files written and its Python blocks run, in a scratch folder."""
    folder = tmp_path_factory.mktemp("models-page")
    for lang, body, name in blocks():
        if name:
            (folder / name).write_text(body)
    return folder


def test_page_has_blocks():
    kinds = [b[0] for b in blocks()]
    assert kinds.count("python") >= 3 and kinds.count("console") >= 1


def test_python_blocks(scratch, monkeypatch):
    monkeypatch.chdir(scratch)
    monkeypatch.syspath_prepend(str(scratch))
    ns: dict = {"__name__": "docs_models"}
    for k, (lang, body, name) in enumerate(blocks()):
        if lang == "python" and not name:
            exec(compile(body, f"docs/models.md block {k}", "exec"), ns)
    sys.modules.pop("my_impact", None)


def _number_fields(text: str) -> dict[str, float]:
    """The ``"key": number`` pairs of a shown JSON line whose number is written in full."""
    out = {}
    for k, v in re.findall(r'"(\w+)": (-?[0-9][0-9.e+-]*)(?=[,}])', text):
        try:
            out[k] = float(v)
        except ValueError:          # abbreviated (0.1000...)
            pass
    return out


def _case(cmd, shown):
    reason = next((r for key, r in NOT_YET.items() if key in cmd), None)
    marks = [pytest.mark.xfail(strict=True, reason=reason)] if reason else []
    return pytest.param(cmd, shown, id=cmd, marks=marks)


@pytest.mark.parametrize("cmd, shown", [_case(c, s) for c, s in commands()])
def test_console_command(cmd, shown, scratch, monkeypatch, capsys):
    monkeypatch.chdir(scratch)
    monkeypatch.syspath_prepend(str(scratch))
    argv = shlex.split(cmd)[1:]
    code = cli.main(argv)
    out, err = capsys.readouterr()
    assert code == 0, err
    if shown.startswith("{"):
        got = json.loads(out)
        for key in re.findall(r'"(\w+)":', shown):
            assert key in got, key
        for key, v in _number_fields(shown).items():
            assert got[key] == pytest.approx(v, rel=1e-9, abs=1e-12), key
    for target in re.findall(r"--out (\S+)", cmd):
        assert (scratch / target).stat().st_size > 0
