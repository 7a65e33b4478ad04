"""The non-smooth fold traced in two parameters (issue: fold curves, Figs. 6 and 11).

Checked against independent references (tests/reference.py, which does not
import contin): the k2 = 0 closed form, brute-force simulation, and the
one-parameter fold solved at fixed second parameter.
"""
from __future__ import annotations

import numpy as np
import pytest

from contin import Branch, ContinuationOptions, continuation, regions
from contin.models import drillstring

from reference import ClosedForm, Pendulum

CONVENTIONS = ["printed", "physical"]


def spread(n: int, k: int) -> list[int]:
    return sorted(set(np.linspace(0, n - 1, k).round().astype(int).tolist()))


@pytest.fixture(scope="module", params=CONVENTIONS)
def k2_curve(request) -> Branch:
    m = drillstring.pendulum(convention=request.param)
    fold = continuation.locate_fold(m, "Omega2")
    return continuation.fold_curve(m, fold, "k2", bounds=(-0.5, 3.0))


@pytest.fixture(scope="module", params=[(c, p) for c in CONVENTIONS for p in ("c1", "k1")])
def j1_curve(request) -> Branch:
    conv, p = request.param
    m = drillstring.pendulum(convention=conv, Omega2=4.6)
    fold = continuation.locate_fold(m, p)
    return continuation.fold_curve(m, fold, "J1", bounds=(100.0, 2000.0))


def test_k2_curve_spans_range_and_ends_at_bounds(k2_curve):
    k2 = k2_curve.values("k2")
    assert k2_curve.free == ["k2", "Omega2"]
    assert k2.min() == pytest.approx(-0.5, abs=1e-12) and k2.max() == pytest.approx(3.0, abs=1e-12)
    assert "reached its bound" in k2_curve.stop_reason
    assert len(k2_curve) > 10


def test_k2_curve_points_are_folds_by_simulation(k2_curve):
    """Every sampled point: the slip arc from the release point touches w = 0 tangentially."""
    conv = k2_curve.variant
    for i in spread(len(k2_curve), 8):
        p = k2_curve.parameters_at(i)
        sim = Pendulum(conv, **p)
        t_min, w_min = sim.first_minimum()
        assert abs(w_min) < 1e-9, (i, p["k2"], w_min)
        assert t_min == pytest.approx(k2_curve.summary("time:slip")[i], rel=1e-8)


def test_k2_curve_agrees_with_one_parameter_fold(k2_curve):
    conv = k2_curve.variant
    for i in spread(len(k2_curve), 4):
        k2, om = k2_curve.values("k2")[i], k2_curve.values("Omega2")[i]
        one = continuation.locate_fold(drillstring.pendulum(convention=conv, k2=k2), "Omega2",
                                       bounds=(om - 0.05, om + 0.05))
        assert one.value == pytest.approx(om, abs=1e-9)


def test_k2_effect_direction_per_convention(k2_curve):
    """printed: softening lowers the fold, hardening raises it; physical: the other way round."""
    k2, om = k2_curve.values("k2"), k2_curve.values("Omega2")
    at = lambda v: float(np.interp(v, k2, om))
    ref = {"printed": (5.184, 5.258), "physical": (5.351, 4.873)}[k2_curve.variant]
    assert at(-0.2) == pytest.approx(ref[0], abs=2e-3)      # model.md's three decimals
    assert at(0.9) == pytest.approx(ref[1], abs=2e-3)
    bisect = lambda v: Pendulum(k2_curve.variant, k2=v).fold_bisect("Omega2", 4.5, 6.0, tol=1e-11)
    assert (at(-0.2) - at(0.0)) * (bisect(-0.2) - bisect(0.0)) > 0          # same direction
    assert (at(0.9) - at(0.0)) * (bisect(0.9) - bisect(0.0)) > 0


def test_j1_curves_match_closed_form(j1_curve):
    """k2 = 0: the one-parameter fold of the closed form at each sampled J1."""
    conv = j1_curve.variant
    p2 = j1_curve.free[1]
    for i in spread(len(j1_curve), 6):
        p = j1_curve.parameters_at(i)
        cf = ClosedForm(conv, **p).fold(p2)
        assert p[p2] == pytest.approx(cf.value, rel=1e-9), (p["J1"], p[p2], cf.value)
        assert j1_curve.summary("time:slip")[i] == pytest.approx(cf.slip_time, rel=1e-8)


def test_j1_curve_satisfies_fold_conditions_to_1e10(j1_curve):
    """Closed-form w(T) and w'(T) at every point of the curve (k2 = 0)."""
    conv = j1_curve.variant
    worst = 0.0
    for i in range(len(j1_curve)):
        p = j1_curve.parameters_at(i)
        cf = ClosedForm(conv, **p)
        arc = cf.release_arc()
        T = j1_curve.summary("time:slip")[i]
        worst = max(worst, abs(cf.w(arc, T)), abs(cf.wdot(arc, T)))
    assert worst < 1e-10


def test_k1_j1_invariant_of_the_linear_model(j1_curve):
    if j1_curve.free[1] != "k1":
        pytest.skip("the invariant is of the (J1, k1) curve")
    inv = j1_curve.values("k1") * j1_curve.values("J1")
    assert np.ptp(inv) / inv.mean() < 1e-8


def test_j1_fold_decreases_with_inertia(j1_curve):
    """Fig. 6: the fold values of c1 and k1 decrease for higher J1."""
    J1 = j1_curve.values("J1")
    v = j1_curve.values(j1_curve.free[1])
    order = np.argsort(J1)
    assert np.all(np.diff(v[order]) < 0)


def test_region_map_against_brute_force_grid(k2_curve):
    """Classify a coarse (k2, Omega2) grid from the curve and by simulation."""
    conv = k2_curve.variant
    k2s = np.linspace(-0.4, 2.8, 5)
    oms = np.linspace(4.9, 5.6, 6)
    A, B = np.meshgrid(k2s, oms, indexing="ij")
    cls = regions.classify(k2_curve, A, B)
    assert set(np.unique(cls)) <= {regions.INSIDE, regions.OUTSIDE}
    for idx in np.ndindex(A.shape):
        sim = Pendulum(conv, k2=A[idx], Omega2=B[idx])
        # skip points within 1e-4 of the curve, where the classification is a coin toss
        om_star = np.interp(A[idx], k2_curve.values("k2"), k2_curve.values("Omega2"))
        if abs(B[idx] - om_star) < 1e-4:
            continue
        assert (cls[idx] == regions.INSIDE) == sim.sticks_again(), (A[idx], B[idx])


def test_fold_curve_round_trip(tmp_path, k2_curve):
    f = tmp_path / "curve.csv"
    k2_curve.save(f)
    header = f.read_text().splitlines()[0].split(",")
    assert header[:2] == ["k2", "Omega2"]
    back = Branch.load(f)
    assert np.array_equal(back.values("k2"), k2_curve.values("k2"))
    assert np.array_equal(back.values("Omega2"), k2_curve.values("Omega2"))
    assert back.meta == k2_curve.meta


def test_curve_ends_where_the_fold_ceases_to_exist():
    """Strong softening: the slip time grows without bound (the arc approaches the saddle
    of the softening spring); the curve ends with a reason, near k2 = -0.98 (physical)."""
    m = drillstring.pendulum(convention="physical")
    fold = continuation.locate_fold(m, "Omega2")
    c = continuation.fold_curve(m, fold, "k2", bounds=(-2.0, 0.0), direction=-1,
                                options=ContinuationOptions(max_points=600))
    assert "maximum number of points" not in c.stop_reason
    assert c.values("k2").min() == pytest.approx(-0.977, abs=5e-3)
    assert c.summary("time:slip").max() > 3 * c.summary("time:slip")[0]


def test_fold_curve_passes_turning_points():
    """printed: Omega2*(k2) has a maximum near k2 = 1.5 (about 5.2615), so the fold traced
    with Omega2 as primary parameter turns there and comes back down on the other side."""
    m = drillstring.pendulum(convention="printed", Omega2=5.25, k2=0.9)
    fold = continuation.locate_fold(m, "k2")
    c = continuation.fold_curve(m, fold, "Omega2", bounds=(5.0, 5.3))
    om, k2 = c.values("Omega2"), c.values("k2")
    assert np.count_nonzero(np.diff(np.sign(np.diff(om))) != 0) == 1      # one turning point
    assert om[0] == pytest.approx(5.0) and om[-1] == pytest.approx(5.0)
    # the turn is a fold point and the maximum of Omega2*(k2): brute-force bisection there
    # and on either side
    i = int(np.argmax(om))
    bisect = lambda v: Pendulum("printed", k2=v).fold_bisect("Omega2", 5.0, 5.4, tol=1e-10)
    assert bisect(k2[i]) == pytest.approx(om[i], abs=1e-7)
    assert bisect(k2[i] - 0.2) < om[i] and bisect(k2[i] + 0.2) < om[i]
    # both ends are one-parameter folds in k2 at Omega2 = 5 (on either side of the turn)
    for i in (0, len(c) - 1):
        sim = Pendulum("printed", k2=k2[i], Omega2=5.0)
        assert abs(sim.first_minimum()[1]) < 1e-9
    assert k2[0] * k2[-1] < 0 or abs(k2[0] - k2[-1]) > 1.0


def test_branches_and_curves_plot(tmp_path, k2_curve):
    """Branch.plot draws one-parameter branches (stable solid, unstable dashed) and curves."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    m = drillstring.pendulum(convention=k2_curve.variant)
    br = continuation.follow(m, "Omega2", 4.0, 6.0)
    fig, (a, b) = plt.subplots(1, 2)
    for name in ("fixed-point", "stick-slip", "unstable"):
        br[name].plot(ax=a)
    styles = {ln.get_label(): ln.get_linestyle() for ln in a.get_lines() if not ln.get_label().startswith("_")}
    assert styles[f"stick-slip ({k2_curve.variant})"] == "-"
    assert styles[f"unstable ({k2_curve.variant})"] == "--"
    k2_curve.plot(ax=b)
    xs = np.concatenate([ln.get_xdata() for ln in b.get_lines()])
    assert xs.min() == pytest.approx(-0.5) and xs.max() == pytest.approx(3.0)
    assert b.get_ylabel() == "Omega2"
    fig.savefig(tmp_path / "plot.png")
    plt.close(fig)
    assert (tmp_path / "plot.png").stat().st_size > 1000
