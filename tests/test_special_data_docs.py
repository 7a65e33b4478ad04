"""Every code block of docs/special-points.md runs, by the rules of tests/test_docs_models.py
(a ``<!-- file: NAME -->`` block is written to a scratch folder; Python blocks are exec'd
in order in one namespace there, their ``assert`` lines checking the closed forms the page
states; each ``$ contin ...`` line runs in-process and exits 0, its shown JSON keys present
and numbers written in full equal)."""
from __future__ import annotations

import json
import re
import shlex
import sys
from pathlib import Path

import pytest

import test_docs_models as rules
from contin import cli

PAGE = Path(__file__).resolve().parent.parent / "docs" / "special-points.md"


def _on_page(fn):
    """``fn`` of tests/test_docs_models.py (``blocks``, ``commands``) on this page."""
    saved, rules.PAGE = rules.PAGE, PAGE
    try:
        return fn()
    finally:
        rules.PAGE = saved


def blocks():
    return _on_page(rules.blocks)


def commands():
    return _on_page(rules.commands)


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    folder = tmp_path_factory.mktemp("special-points-page")
    for lang, body, name in blocks():
        if name:
            (folder / name).write_text(body)
    return folder


def test_page_has_a_runnable_example_for_each_special_point():
    kinds = [b[0] for b in blocks()]
    assert kinds.count("python") >= 8 and kinds.count("console") >= 1
    text = PAGE.read_text()
    for label in ("fold", "hopf", "cycle-fold", "period-doubling", "torus", "grazing"):
        assert f"— `{label}`" in text, label


def test_python_blocks(scratch, monkeypatch):
    monkeypatch.chdir(scratch)
    monkeypatch.syspath_prepend(str(scratch))
    ns: dict = {"__name__": "docs_special_points"}
    try:
        for k, (lang, body, name) in enumerate(blocks()):
            if lang == "python" and not name:
                exec(compile(body, f"docs/special-points.md block {k}", "exec"), ns)
    finally:
        sys.modules.pop("normal_forms", None)


@pytest.mark.parametrize("cmd, shown", commands(), ids=[c for c, _ in commands()])
def test_console_command(cmd, shown, scratch, monkeypatch, capsys):
    monkeypatch.chdir(scratch)
    monkeypatch.syspath_prepend(str(scratch))
    code = cli.main(shlex.split(cmd)[1:])
    out, err = capsys.readouterr()
    assert code == 0, err
    if shown.startswith("{"):
        got = json.loads(out)
        for key in re.findall(r'"(\w+)":', shown):
            assert key in got, key
        for key, v in rules._number_fields(shown).items():
            assert got[key] == pytest.approx(v, rel=1e-9, abs=1e-12), key
    for target in re.findall(r"--out (\S+)", cmd):
        assert (scratch / target).stat().st_size > 0
