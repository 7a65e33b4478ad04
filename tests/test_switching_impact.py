"""Period doubling of the impact oscillator's one-impact orbit and the switched branch of
two-impact orbits, verified by brute-force simulation.

The simulator here is written in the test: scipy ``solve_ivp`` (DOP853) on
``x1'' + c x1' + k x1 = A cos(w t - pi)`` (the model's phase ``x3 = w t - pi`` starts at
``-pi``), with its own terminal event ``x1 = d`` crossed upwards and the restitution law
``x2 -> -e x2`` applied there; the stroboscopic map ``P`` samples ``(x1, x2)`` once per
forcing period ``2 pi / w``.  Its Jacobian is taken by central differences.

Where the one-impact orbit period-doubles was found by scanning: with little damping
(``c = 0.05``) and ``A = 0.5`` its two non-trivial multipliers (product ``e^2 exp(-c T)``,
the impact's ``e^2`` times the flight's damping) are a complex pair near ``w = 1`` that
splits on the negative real axis; going down in ``w`` one real multiplier passes -1 near
``w = 0.981`` (and returns above -1 near ``w = 0.716``).  The test establishes the crossing
independently by bisection (brentq) on ``min eigenvalue(P') + 1`` and compares.
"""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from contin import CycleObject, OptionError, continuation
from contin.models import impact
from contin.switching import switch

VALUES = dict(A=0.5, c=0.05)


def _rhs(v):
    k, c, A, w = v["k"], v["c"], v["A"], v["w"]
    return lambda t, s: [s[1], A * math.cos(w * t - math.pi) - c * s[1] - k * s[0]]


def simulate(v, s0, periods, impacts=None):
    """``(x1, x2)`` after ``periods`` forcing periods from ``s0`` at phase ``-pi``; every
    impact appended to ``impacts`` as ``(time, velocity before it)``."""
    d, e = v["d"], v["e"]
    rhs = _rhs(v)

    def hit(t, s):
        return s[0] - d
    hit.terminal, hit.direction = True, 1
    t, s, t1 = 0.0, np.array(s0, float), periods * 2 * math.pi / v["w"]
    impacts = [] if impacts is None else impacts
    while True:
        sol = solve_ivp(rhs, (t, t1), s, method="DOP853", rtol=1e-12, atol=1e-13, events=hit,
                        first_step=None if t == 0 else 1e-6)
        if sol.status != 1:
            return sol.y[:, -1]
        te, se = float(sol.t_events[0][0]), sol.y_events[0][0]
        impacts.append((te, float(se[1])))
        t, s = te, np.array([d, -e * se[1]])
        if t1 - t < 1e-12:
            return s


def map_jacobian(v, s, periods=1, h=1e-6):
    return np.column_stack([(simulate(v, s + h * u, periods) - simulate(v, s - h * u, periods))
                            / (2 * h) for u in np.eye(2)])


def fixed_point(v, s, periods=1):
    """Newton's method on ``P^periods(s) = s`` (finite-difference Jacobian)."""
    for _ in range(25):
        r = simulate(v, s, periods) - s
        step = np.linalg.solve(map_jacobian(v, s, periods) - np.eye(2), -r)
        s = s + step
        if np.max(np.abs(step)) < 1e-11:
            return s
    raise RuntimeError("no fixed point of the stroboscopic map")


def brute_force_period_doubling(lo=0.975, hi=0.985):
    base = impact.model(**VALUES).values
    state = {"s": np.array([-0.97, -0.15])}

    def g(w):
        v = dict(base, w=w)
        state["s"] = fixed_point(v, state["s"])
        return float(np.min(np.linalg.eigvals(map_jacobian(v, state["s"])).real) + 1)

    return brentq(g, lo, hi, xtol=1e-11)


@pytest.fixture(scope="module")
def switched():
    m = impact.model(**VALUES).with_values()
    # the shipped one-impact object does not test its multipliers (hybrid cycles: detect=False)
    m.add_object(CycleObject("one", segments=[("free", "impact"), ("free", "phase")],
                             guess=impact.one_impact_start, detect=True))
    b = continuation.branch(m, "one", "w", 1.0, 0.95)
    (pd,) = b.special_points("period-doubling")
    return m, b, pd, switch(m, pd, 0.99)


def test_period_doubling_of_the_one_impact_orbit_against_brute_force(switched):
    _, b, pd, _ = switched
    w_bf = brute_force_period_doubling()
    assert abs(pd.value - w_bf) < 1e-7, (pd.value, w_bf)
    # on the branch: multiplier above -1 for w > w*, below for w < w*
    i = pd.index
    real = lambda k: np.min(b.multipliers[k, 1:].real)      # noqa: E731
    assert real(i - 1) > -1 > real(i + 1)


def test_two_impact_orbits_of_the_switched_branch_by_simulation(switched):
    m, b, pd, c = switched
    e = m.values["e"]
    assert c.object == "one-doubled" and c.labels[0] == "period-doubling"
    assert c.values()[0] == pd.value
    assert np.all(c.values()[1:] > pd.value)       # subcritical: beside the stable one-impact orbits
    assert c.special[-1].label == "grazing" and "tangential" in c.stop_reason
    n = len(c)
    assert n >= 8
    assert c.meta["switched_from"]["halves_exchanged"] < 1e-9
    for i in sorted({1, n // 3, n // 2, (2 * n) // 3, n - 3}):
        v = dict(m.values, w=float(c.values()[i]))
        u = c.U[i]
        seg = u.reshape(4, 4)                          # per segment: x1, x2, x3, duration
        s0 = seg[0, :2]
        assert seg[0, 2] == pytest.approx(-math.pi, abs=1e-12)
        hits = []
        s2 = simulate(v, s0, 2, hits)
        assert np.max(np.abs(s2 - s0)) < 1e-8              # period 2 T
        assert len(hits) == 2                              # two impacts ...
        times = [seg[0, 3], seg[0, 3] + seg[1, 3] + seg[2, 3]]
        vel = [-seg[1, 1] / e, -seg[3, 1] / e]             # ... with the branch's velocities
        assert np.max(np.abs(np.array([t for t, _ in hits]) - times)) < 1e-8
        assert np.max(np.abs(np.array([u_ for _, u_ in hits]) - vel)) < 1e-8
        gap = np.max(np.abs(simulate(v, s0, 1) - s0))      # not the one-impact orbit
        assert gap > (1e-3 if i >= n // 3 else 1e-4)
        assert abs(vel[0] - vel[1]) > 1e-3
        # the multipliers of the doubled orbit: those of the simulated P^2
        mu = np.sort(np.linalg.eigvals(map_jacobian(v, s0, 2)).real)
        got = np.sort(c.multipliers[i, 1:].real)
        assert np.allclose(got, mu, rtol=1e-5, atol=1e-5)
    # at the end one impact grazes: its velocity goes to zero
    last = c.U[-1].reshape(4, 4)
    assert min(abs(last[1, 1]), abs(last[3, 1])) < 1e-9


def test_stop_on_the_wrong_side_of_the_flip_is_refused(switched):
    m, _, pd, _ = switched
    with pytest.raises(OptionError, match="other side"):
        switch(m, pd, 0.95)


def test_the_doubled_branch_file_loads_with_the_derived_model(switched, tmp_path):
    """The switched branch is of a derived object (``one-doubled``): its file is refused by
    the original model and loads with ``doubled_object``'s, stored solutions re-checked."""
    from contin import FileFormatError, load_branches
    from contin.switching import doubled_object
    m, _, _, c = switched
    path = tmp_path / "doubled.json"
    c.save(path)
    with pytest.raises(FileFormatError, match="one-doubled"):
        load_branches(path, model=m)
    m2, name = doubled_object(m, "one")
    assert name == "one-doubled" and "one-doubled" not in m.objects
    (back,) = load_branches(path, model=m2)
    assert np.array_equal(back.U, c.U) and back.meta["switched_from"]["to"] == "one-doubled"
    segments = back.orbit(len(back) // 2, model=m2)
    assert [mode for mode, _, _ in segments] == ["free"] * 4
