"""The source distribution holds what its tests and docs need; the licence and metadata exist."""
from __future__ import annotations

import shutil
import subprocess
import sys
import tarfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def sdist(tmp_path_factory):
    """Build the sdist from a copy of the tree (the build writes egg-info next to the sources)."""
    tmp = tmp_path_factory.mktemp("sdist")
    src = tmp / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(".venv", "__pycache__", "*.egg-info",
                                                             ".git", "build", "*.so"))
    code = "import sys; from setuptools import build_meta; print(build_meta.build_sdist(sys.argv[1]))"
    p = subprocess.run([sys.executable, "-c", code, str(tmp / "dist")], cwd=src,
                       capture_output=True, text=True, timeout=300)
    if p.returncode != 0 and "No module named 'setuptools'" in p.stderr:
        pytest.skip("setuptools is not installed")
    assert p.returncode == 0, p.stderr[-2000:]
    name = p.stdout.strip().splitlines()[-1]
    with tarfile.open(tmp / "dist" / name) as tar:
        members = tar.getnames()
        top = members[0].split("/")[0]
        pkg_info = tar.extractfile(f"{top}/PKG-INFO").read().decode()
    return {m.split("/", 1)[1] for m in members if "/" in m}, pkg_info


def test_sdist_has_the_tests_their_helpers_and_the_docs(sdist):
    files, _ = sdist
    for f in ("LICENSE", "README.md", "Makefile", "tests/conftest.py", "tests/script_helpers.py",
              "tests/reference.py", "docs/usage.md", "docs/model.md", "docs/design.md",
              "figures/__main__.py", "bench/__main__.py"):
        assert f in files, f
    tests_here = {f"tests/{p.name}" for p in (ROOT / "tests").glob("*.py")}
    assert tests_here <= files


def test_licence_and_metadata(sdist):
    _, info = sdist
    assert "License: MIT" in info or "License-Expression: MIT" in info
    assert "Project-URL: Homepage, " in info
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("MIT License") and "contin developers" in text
