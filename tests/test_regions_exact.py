"""Region maps classify points near the fold curve by the curve itself, not by the chords
between its traced points.

Reference: the fold at a given k2 by brute force (tests/reference.py's event-driven
simulator, scipy DOP853, which does not import contin): the Omega2 where the first
minimum of the bit speed on the slip arc from the release point is zero.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

from contin import Branch, ModelError, continuation, regions
from contin.models import drillstring

from reference import Pendulum


@pytest.fixture(scope="module")
def curve():
    m = drillstring.pendulum("printed")
    fold = continuation.locate_fold(m, "Omega2")
    return m, continuation.fold_curve(m, fold, "k2", bounds=(-0.5, 3.0))


def brute_fold(k2: float, near: float) -> float:
    w_min = lambda om: Pendulum("printed", k2=k2, Omega2=om).first_minimum()[1]
    return brentq(w_min, near - 0.02, near + 0.02, xtol=1e-12)


def test_points_just_off_the_curve_between_its_points(curve):
    m, c = curve
    A, B = c.values("k2"), c.values("Omega2")
    # between traced points, where the chords are farthest from the curve
    mids = [0.5 * (A[i] + A[i + 1]) for i in range(0, len(A) - 1, max(1, (len(A) - 1) // 4))][:4]
    chord_error = 0.0
    side = c.meta["exists_side"]
    for k2 in mids:
        om = brute_fold(k2, float(np.interp(k2, A[np.argsort(A)], B[np.argsort(A)])))
        chord_error = max(chord_error, abs(om - np.interp(k2, A[np.argsort(A)], B[np.argsort(A)])))
        (x,) = regions.crossings(c, k2)
        assert abs(x - om) < 1e-8, k2
        got = regions.classify(c, [k2, k2], [om - 1e-6, om + 1e-6])
        inside_below = side < 0
        assert got.tolist() == ([regions.INSIDE, regions.OUTSIDE] if inside_below else
                                [regions.OUTSIDE, regions.INSIDE]), k2
    # the chords alone would have misclassified points 1e-6 off the curve
    assert chord_error > 1e-5


def test_a_loaded_curve_needs_its_model(curve, tmp_path):
    m, c = curve
    c.save(tmp_path / "c.json")
    d = Branch.load(tmp_path / "c.json")
    k2 = 0.5 * (c.values("k2")[3] + c.values("k2")[4])
    with pytest.raises(ModelError, match="model="):
        regions.classify(d, k2, 5.0)
    assert np.array_equal(regions.crossings(d, k2, model=m), regions.crossings(c, k2))
    # at a traced point itself the crossing is that point (no solve, no model needed)
    assert regions.crossings(d, float(c.values("k2")[3]))[0] == c.values("Omega2")[3]


def _cusp_curve():
    """The fold curve of x' = mu + a x - x^3 in (a, mu), a in [-0.5, 1.5]: it turns back in
    a at the cusp a = 0, mu = +-2 (a/3)^1.5."""
    from contin import FixedPointObject, HybridModel, Parameter
    m = HybridModel("cusp", ["x"], [Parameter("mu", 0.0, "", -10, 10), Parameter("a", 1.0, "", -10, 10)])
    x = m.x[0]
    mu, a = m.p["mu"], m.p["a"]
    m.add_mode("flow", [mu + a * x - x ** 3])
    m.add_object(FixedPointObject("eq", "flow", lambda v: np.array([1.2])))
    fold = continuation.locate(m, "mu", "fold", obj="eq")
    c = continuation.fold_curve(m, fold, "a", bounds=(-0.5, 1.5))
    c.meta["exists_side"] = 1       # inside: an odd number of crossings below (for the test)
    return c


def test_near_a_turn_of_the_curve_unknown_never_wrong():
    """The fold curve of x' = mu + a x - x^3 turns back in a at the cusp: mu = +-2 (a/3)^1.5.
    Near the turn Newton's method with a held may reach the other arm's crossing; such a
    line is UNKNOWN, never classified wrongly; away from it both crossings are exact."""
    import math

    c = _cusp_curve()
    unknown = 0
    for av in np.concatenate([np.linspace(0.0009, 0.0115, 40), np.linspace(0.05, 1.4, 30)]):
        r = 2 * (av / 3) ** 1.5
        got = regions.crossings(c, float(av))
        if np.all(np.isfinite(got)):
            assert got.size == 2 and np.max(np.abs(got - [-r, r])) < 1e-9, av
        bs = np.array([0.0, 2 * r, -2 * r])
        cls = regions.classify(c, np.full(3, av), bs)
        if (cls == regions.UNKNOWN).any():
            unknown += 1
            assert (cls == regions.UNKNOWN).all()
        else:
            assert cls.tolist() == [regions.INSIDE, regions.OUTSIDE, regions.OUTSIDE], av
        if av >= 0.05:
            assert np.all(np.isfinite(got)), av       # away from the turn: solved
    assert unknown < 15


def test_a_line_just_beyond_a_traced_turn_is_unknown_not_empty():
    """Between the cusp's tip (a = 0) and the curve's traced point nearest to it no chord
    meets the line a = const, though the curve does (twice): crossings says so with a NaN
    (never an empty answer there), and the points of such a line are UNKNOWN."""
    c = _cusp_curve()
    tip = float(np.min(c.values("a")))
    assert tip > 0
    for av in np.linspace(0.02 * tip, 0.98 * tip, 7):
        got = regions.crossings(c, float(av))
        assert got.size and not np.all(np.isfinite(got)), (av, got)
        assert (regions.classify(c, np.full(2, av), np.array([0.0, 1.0])) == regions.UNKNOWN).all()
    # far beyond the turn the line meets nothing: no crossing, and nothing is made up
    assert regions.crossings(c, -0.4).size == 0
