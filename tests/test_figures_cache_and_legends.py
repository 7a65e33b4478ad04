"""Figures: the results cache survives damage, the report is the same every run, Fig. 8's
legend and ticks, units on the axes."""
from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from figures import cache  # noqa: E402


# ---------------------------------------------------------------------- the results cache
@pytest.fixture
def square(tmp_path):
    calls = []

    @cache.cached
    def square_of(x):
        calls.append(x)
        return {"x": x, "square": x * x}

    cache.configure(tmp_path)
    cache._STATE["warned"] = False
    yield square_of, calls, tmp_path
    cache.configure(None)


def _zero_middle(p: Path):
    data = bytearray(p.read_bytes())
    n = len(data)
    data[n // 3: n // 3 + 16] = bytes(16)
    p.write_bytes(bytes(data))


def _truncate(p: Path):
    p.write_bytes(p.read_bytes()[:-5])


def _garbage(p: Path):
    p.write_bytes(os.urandom(200))


def _old_format(p: Path):
    import pickle
    p.write_bytes(pickle.dumps({"x": 3, "square": -1}))     # a bare pickle with a wrong value


def _flip_payload(p: Path):
    data = bytearray(p.read_bytes())
    data[-3] ^= 0x01
    p.write_bytes(bytes(data))


def _empty(p: Path):
    p.write_bytes(b"")


DAMAGE = [_zero_middle, _truncate, _garbage, _old_format, _flip_payload, _empty]


@pytest.mark.parametrize("damage", DAMAGE, ids=[d.__name__.strip("_") for d in DAMAGE])
def test_damaged_cached_result_is_recomputed(square, capsys, damage):
    fn, calls, d = square
    assert fn(3) == {"x": 3, "square": 9} and calls == [3]
    assert fn(3) == {"x": 3, "square": 9} and calls == [3]          # from the cache
    (p,) = d.glob("square_of-*.pkl")
    damage(p)
    assert fn(3) == {"x": 3, "square": 9} and calls == [3, 3]       # recomputed, right value
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "discarded damaged cached result" in err
    assert fn(3) == {"x": 3, "square": 9} and calls == [3, 3]       # stored again, intact


# ---------------------------------------------------------------------- Fig. 8 and labels
def test_legend_does_not_repeat_the_stability():
    from figures.style import legend_handles
    labels = [h.get_label() for h in legend_handles()]
    assert "unstable cycle" in labels and "unstable cycle (unstable)" not in labels
    assert "stick-slip cycle (stable)" in labels


def test_k2_unit_everywhere():
    from contin.models import drillstring
    from figures.style import PARAM_LABEL, UNIT
    m = drillstring.pendulum()
    assert m.parameters["k2"].unit == "N m/rad^3"
    assert m.parameters["k1"].unit == "N m/rad"
    assert "N m/rad$^3$" in PARAM_LABEL["k2"] and UNIT["k2"] == r"N m/rad$^3$"


@pytest.fixture(scope="module")
def fig8_figures(tmp_path_factory):
    """Fig. 8 (quick) in both conventions, the matplotlib figures kept for inspection."""
    import matplotlib
    matplotlib.use("Agg")
    from figures import plots
    kept = []
    real = plots.save

    def keep(fig, out, name, formats=("png",)):
        fig.canvas.draw()
        kept.append((name, fig, _legend(fig), _overlapping_ticks(fig)))
        return real(fig, out, name, formats)

    cache.configure(tmp_path_factory.mktemp("fig8cache"))
    plots.save = keep
    try:
        plots.fig8(plots.Context(tmp_path_factory.mktemp("fig8"), True, ("png",)))
    finally:
        plots.save = real
        cache.configure(None)
    return {name: (legend, overlaps) for name, fig, legend, overlaps in kept}


def _legend(fig):
    return [t.get_text() for lg in fig.legends for t in lg.get_texts()]


def _overlapping_ticks(fig):
    """Pairs of visible x tick labels whose boxes overlap, on any axes."""
    r = fig.canvas.get_renderer()
    out = []
    for ax in fig.axes:
        boxes = [(t.get_text(), t.get_window_extent(r)) for t in ax.get_xticklabels()
                 if t.get_visible() and t.get_text()]
        for (a, ba), (b, bb) in zip(boxes, boxes[1:]):
            if ba.x1 > bb.x0:
                out.append((a, b))
    return out


def test_fig8_legend_shows_a_fold_only_where_a_panel_has_one(fig8_figures):
    printed, _ = fig8_figures["fig8"]
    physical, _ = fig8_figures["fig8_physical"]
    assert "non-smooth fold" not in printed          # no panel of the printed figure has one
    assert "non-smooth fold" in physical             # (c), (d) of the physical one do
    assert "unstable cycle" in printed


def test_fig8_tick_labels_do_not_overlap(fig8_figures):
    for name, (_, overlaps) in fig8_figures.items():
        assert overlaps == [], (name, overlaps)


# ---------------------------------------------------------------------- the report
def test_report_is_the_same_every_run(tmp_path):
    """Two runs of the report (quick, same cache) write the same bytes: no dates, no timings."""
    from figures.runner import run_target
    c = tmp_path / "cache"
    texts = []
    for k in range(2):
        out = tmp_path / f"out{k}"
        out.mkdir()
        name, dt, files, err = run_target("report", str(out), True, ("png",), str(c), True)
        assert err is None, err
        texts.append(Path(files[0]).read_text())
    assert texts[0] == texts[1]
    import re
    assert not re.search(r"\b20\d\d-\d\d-\d\d\b", texts[0])
