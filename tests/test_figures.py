"""The figure pipeline: every figure drawn at reduced resolution into a temporary folder.

One quick run of ``python -m figures all`` (its ``main``) with an empty cache, shared by
the checks below; then a check that a second run reuses the cache.
"""
import re
import struct
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from figures import NAMES  # noqa: E402
from figures.__main__ import main  # noqa: E402

#: files each target writes (the physical convention where it differs)
FILES = {n: [n] for n in NAMES}
FILES.update({n: [n, f"{n}_physical"] for n in ("fig7", "fig8", "fig9", "fig10")})


def _png_size(path: Path) -> tuple[int, int]:
    with open(path, "rb") as fh:
        head = fh.read(24)
    assert head[:8] == b"\x89PNG\r\n\x1a\n", f"{path.name} is not a PNG"
    return struct.unpack(">II", head[16:24])


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("figures")
    cache = tmp_path_factory.mktemp("cache")
    t0 = time.perf_counter()
    import io
    from contextlib import redirect_stdout
    buf = io.StringIO()
    with redirect_stdout(buf):
        code = main(["all", "--quick", "--out", str(out), "--cache", str(cache), "--jobs", "2"])
    return {"out": out, "cache": cache, "code": code, "stdout": buf.getvalue(),
            "elapsed": time.perf_counter() - t0}


def test_all_targets_succeed(quick_run):
    assert quick_run["code"] == 0, quick_run["stdout"]
    lines = quick_run["stdout"].splitlines()
    # one progress line per figure and the report, each with its time, then the total
    for name in list(NAMES) + ["report"]:
        assert any(re.match(rf"^{name}\s+\d+\.\d s\s+\S", ln) for ln in lines), (name, lines)
    assert lines[-1].startswith("total")


@pytest.mark.parametrize("name", NAMES)
def test_figure_file_is_a_nontrivial_png(quick_run, name):
    for stem in FILES[name]:
        p = quick_run["out"] / f"{stem}.png"
        assert p.exists(), f"{p} missing"
        assert p.stat().st_size > 30_000, f"{p.name} is only {p.stat().st_size} bytes"
        w, h = _png_size(p)
        assert w >= 800 and h >= 400, (p.name, w, h)


def test_report_embeds_existing_figures_and_numbers(quick_run):
    rep = quick_run["out"] / "reproduction.md"
    text = rep.read_text()
    for stem in sum(FILES.values(), []):
        assert f"({stem}.png)" in text, f"{stem} not embedded"
    for link in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text):
        assert (rep.parent / link).exists(), link
    assert "5.2262888" in text            # Omega2*, computed
    assert "916.5477" in text and "51.16285" in text and "724.712" in text
    assert "quick mode" in text


def test_second_run_uses_the_cache(quick_run):
    from figures import cache
    from figures.runner import run_target
    before = cache.stats()
    t0 = time.perf_counter()
    name, dt, files, err = run_target("fig3", str(quick_run["out"]), True, ("png",),
                                      str(quick_run["cache"]), True)
    assert err is None, err
    after = cache.stats()
    assert after["misses"] == before["misses"] and after["hits"] > before["hits"]
    assert time.perf_counter() - t0 < 20


def test_command_line_errors(capsys):
    with pytest.raises(SystemExit) as e:
        main(["fig99"])
    assert e.value.code == 2
    assert "unknown target" in capsys.readouterr().err
