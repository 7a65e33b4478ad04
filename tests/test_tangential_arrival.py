"""Multipliers where an arrival is tangential (a grazing impact): not known, not tested.

At zero impact velocity the saltation matrix ``S = R_x + (f_+ - R_x f_-) h_x / (h_x f_-)``
divides by the arrival rate ``h_x f_- = 0``: the computed monodromy is round-off (multipliers
of 1e11-1e14 with random signs).  The stability there is NaN, the multiplier test functions
(cycle-fold, period-doubling, torus) are not tracked on the grazing's curve, and a sign
change of one reported at the grazing that ends a branch is not a bifurcation
(``docs/special-points.md``, "Tangential arrivals").

Closed form (models/impact.py): the one-impact orbit grazes where the linear response's
amplitude reaches the stop, ``A_g = d sqrt((k - w^2)^2 + (c w)^2)``, whatever ``e``.
"""
from __future__ import annotations

import numpy as np
import pytest

from contin import continuation
from contin.models import impact
from contin.problems.cycle import TANGENTIAL

SMOOTH = {"cycle-fold", "period-doubling", "torus", "neutral-saddle-cycle"}


@pytest.fixture(scope="module")
def grazing():
    m = impact.model()
    return m, continuation.locate(m, "A", label="grazing", obj="one-impact")


@pytest.mark.parametrize("param, bounds", [("e", (0.3, 0.95)), ("d", (0.5, 2.0))])
def test_grazing_curve_has_no_multiplier_points(grazing, param, bounds):
    m, g = grazing
    c = continuation.curve(m, g, param, bounds=bounds)
    v = {n: c.values(n) for n in ("k", "c", "d", "w")}
    A_g = v["d"] * np.hypot(v["k"] - v["w"] ** 2, v["c"] * v["w"])
    assert np.max(np.abs(c.values("A") - A_g)) < 1e-10
    assert c.values(param).min() <= bounds[0] + 1e-9 and c.values(param).max() >= bounds[1] - 1e-9
    assert [s.kind for s in c.special] == ["bound", "bound"], c.special
    assert not SMOOTH & set(c.labels)
    # the multiplier test functions are not even evaluated on the curve
    sysm = [mon.name for mon in c._problem.monitors]
    pinned = (sysm.index(c.meta["monitor"]),)
    tracked = {c._problem.monitors[k].name for k in c._problem.tracked(pinned)}
    assert not tracked & {"cycle-fold", "period-doubling", "torus"}
    assert "transversality[free.2->phase]" in tracked
    # every point grazes: the multipliers are unknown there (not round-off)
    assert np.all(np.isnan(c.multipliers)) and not np.any(c.stable)


def test_branch_to_the_grazing_reports_no_period_doubling():
    m = impact.model()
    b = continuation.branch(m, "one-impact", "A", 1.0, 0.02)
    # the fold of cycles just before the grazing (tests/test_model_impact.py checks it
    # against the closed form), then the grazing: no multiplier point at the grazing
    assert [s.label for s in b.special] == ["cycle-fold", "grazing"], b.special
    assert abs(b.special[0].value - 0.09997075362831) < 1e-10
    assert b.labels[-1] == "grazing" and SMOOTH & set(b.labels) == {"cycle-fold"}
    assert abs(b.values("A")[-1] - 0.1) < 1e-10
    # the multipliers: known up to the grazing, where they are NaN
    mu = b.multipliers
    assert np.all(np.isnan(mu[-1])) and not b.stable[-1]
    assert np.all(np.isfinite(mu[:-1]))
    # the non-trivial pair is complex with |mu|^2 = e^2 exp(-c T) = det of the flight's
    # linear part times the restitution's, up to the last point before the grazing
    T = b.summary("period")[:-1]
    # (the product of the non-trivial pair: complex away from the fold, real near it)
    assert np.allclose(np.abs(mu[:-1, 1] * mu[:-1, 2]), 0.64 * np.exp(-0.1 * T), rtol=1e-8)
    # the detectors stay on the cycle: a period doubling elsewhere is still found
    # (tests/test_switching_impact.py); and the threshold is about 1 / sqrt(eps)
    assert 1e-10 < TANGENTIAL < 1e-6
