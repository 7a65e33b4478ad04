"""Branch switching (``contin.switching.switch``) at Hopf points and branch points of
equilibria, against closed forms of small normal forms; refusals of points that cannot be
switched at.

The period doubling of the impact oscillator is in ``test_switching_impact.py``.
"""
import math

import numpy as np
import pytest

import bifurcation_models as bm
from contin import FixedPointObject, HybridModel, OptionError, Parameter, continuation
from contin.switching import switch


def _hopf(model):
    b = continuation.branch(model, "origin", "mu", -0.5, 0.5)
    (h,) = b.special_points("hopf")
    return b, h


@pytest.mark.parametrize("a", [-1.0, 1.0])
def test_hopf_to_cycles_of_the_normal_form_against_the_closed_form(a):
    """``Z' = (mu + i w) Z + (a + i b)|Z|^2 Z`` (``Z = x + i y``): in polar coordinates
    ``r' = mu r + a r^3``, ``theta' = w + b r^2``, so the cycles are the circles
    ``r(mu) = sqrt(-mu / a)`` (for ``mu a < 0``: above the Hopf point ``mu = 0`` if
    supercritical, ``a < 0``, below if subcritical) with period ``2 pi / (w + b r^2)``, which
    is ``2 pi / w`` to first order.  The section ``y = 0`` (upwards) cuts them at ``(r, 0)``.
    The switched branch must be that family, on the right side, starting at the requested
    amplitude."""
    b_, w = 0.5, 2.0
    m = bm.hopf_normal_form(a=a, b=b_, w=w)
    _, h = _hopf(m)
    stop = 0.4 * (-a)
    c = switch(m, h, stop, amplitude=0.01)
    assert c.object == "cycle" and len(c) > 5
    mu, x0, y0 = c.values(), c.U[:, 0], c.U[:, 1]
    assert np.all(mu * a < 0)                                  # the side where cycles exist
    assert abs(mu[-1] - stop) < 1e-12 and "bound" in c.stop_reason
    r = np.sqrt(-mu / a)
    assert np.max(np.abs(x0 - r)) < 1e-9
    assert np.max(np.abs(y0)) < 1e-12
    assert np.max(np.abs(c.summary("period") - 2 * math.pi / (w + b_ * r ** 2))) < 1e-9
    # the first cycle: amplitude 0.01 from the equilibrium, period 2 pi / w to first order
    assert abs(x0[0] - 0.01) < 1e-4
    assert abs(c.summary("period")[0] - 2 * math.pi / w) < 1e-3
    info = c.meta["switched_from"]
    assert info["label"] == "hopf" and info["to"] == "cycle"
    assert info["criticality"] == ("supercritical" if a < 0 else "subcritical")
    assert abs(info["l1"] - 2 * a / w) < 1e-12
    # stability: supercritical cycles are stable, subcritical ones unstable
    assert np.all(c.stable[1:] == (a < 0))


def test_hopf_to_cycles_of_the_bautin_normal_form_through_the_fold_of_cycles():
    """Bautin ``r' = mu r + 2 r^3 - r^5``: subcritical Hopf at ``mu = 0`` (cycles for
    ``mu < 0``), the small cycles ``s = r^2 = 1 - sqrt(1 + mu)`` grow to the fold of cycles at
    ``mu = -1`` (``s = 1``) and return as the large ones ``s = 1 + sqrt(1 + mu)``.  A stop on
    the other side of the Hopf point is refused without bounds; with bounds the branch runs
    through the fold of cycles (located at -1) onto the large cycles."""
    m = bm.bautin()
    _, h = _hopf(m)
    with pytest.raises(OptionError, match="other side"):
        switch(m, h, 0.5)
    c = switch(m, h, bounds=(-2.0, 0.3))
    (f,) = c.special_points("cycle-fold")
    assert abs(f.value + 1) < 1e-9
    s = c.U[:, 0] ** 2
    mu = c.values()
    assert np.max(np.abs(mu - (s ** 2 - 2 * s))) < 1e-9        # mu + 2 s - s^2 = 0
    assert abs(mu[-1] - 0.3) < 1e-12 and s[-1] > 1             # ends on the large cycles


def _transcritical():
    """``x' = x (mu - x - y)``, ``y' = -y + x^2``: the trivial branch ``x = y = 0`` and the
    branch ``y = x^2``, ``mu = x + x^2`` cross at the branch point ``mu = 0`` (there
    ``f_x = diag(mu, -1)`` is singular and ``f_mu = (x, 0) = 0``).  The second branch has a
    fold at ``x = -1/2``, ``mu = -1/4`` (``dmu/dx = 1 + 2x = 0``)."""
    m = HybridModel("transcritical", ["x", "y"], [Parameter("mu", -0.5, "", -10, 10)])
    x, y = m.x[0], m.x[1]
    mu = m.p["mu"]
    m.add_mode("flow", [x * (mu - x - y), -y + x ** 2])
    m.add_object(FixedPointObject("eq", "flow", lambda v: np.zeros(2)))
    return m


def _pitchfork():
    """``x' = mu x - x^3 + x y``, ``y' = -y + 2 x^2``: symmetric under ``x -> -x``; the second
    branch is ``y = 2 x^2``, ``mu = x^2 - y = -x^2`` (two halves, both at ``mu < 0``: a
    subcritical pitchfork at ``mu = 0``)."""
    m = HybridModel("pitchfork", ["x", "y"], [Parameter("mu", 0.5, "", -10, 10)])
    x, y = m.x[0], m.x[1]
    mu = m.p["mu"]
    m.add_mode("flow", [mu * x - x ** 3 + x * y, -y + 2 * x ** 2])
    m.add_object(FixedPointObject("eq", "flow", lambda v: np.zeros(2)))
    return m


def test_branch_point_transcritical_onto_the_other_branch():
    m = _transcritical()
    b = continuation.branch(m, "eq", "mu", -0.5, 0.5)
    (bp,) = b.special_points("branch-point")
    assert abs(bp.value) < 1e-12
    with pytest.raises(OptionError, match="branch="):
        switch(m, bp, 0.5)
    c = switch(m, bp, bounds=(-0.5, 0.5), branch=b)
    x, y, mu = c.U[:, 0], c.U[:, 1], c.values()
    assert np.max(np.abs(y - x ** 2)) < 1e-10 and np.max(np.abs(mu - x - x ** 2)) < 1e-10
    assert x.min() < -0.9 and x.max() > 0.3                    # both sides of the point
    (f,) = c.special_points("fold")
    assert abs(f.value + 0.25) < 1e-10 and abs(f.u[0] + 0.5) < 1e-8
    (cross,) = c.special_points("branch-point")
    assert np.max(np.abs(cross.u)) < 1e-14 and cross.value == bp.value
    # with a stop above the point: only the half x > 0
    up = switch(m, bp, 0.5, branch=b)
    assert np.all(up.U[:, 0] >= 0) and abs(up.values().max() - 0.5) < 1e-12


def test_branch_point_pitchfork_onto_both_halves():
    m = _pitchfork()
    b = continuation.branch(m, "eq", "mu", 0.5, -0.5)
    (bp,) = b.special_points("branch-point")
    c = switch(m, bp, -0.5, branch=b)
    x, y, mu = c.U[:, 0], c.U[:, 1], c.values()
    assert np.max(np.abs(y - 2 * x ** 2)) < 1e-10 and np.max(np.abs(mu + x ** 2)) < 1e-10
    assert x.min() < -0.6 and x.max() > 0.6                    # both halves, to mu = -0.5
    assert np.all(mu <= 1e-15)
    assert np.sum(np.isclose(mu, -0.5, atol=1e-12)) == 2


def test_points_that_cannot_be_switched_at_are_refused():
    m = bm.cubic_fold()
    b = continuation.branch(m, "equilibrium", "p", 0.0, 1.0)
    (fold,) = b.special_points("fold")
    with pytest.raises(OptionError, match="cannot switch at the 'fold' point"):
        switch(m, fold, 0.5)
    (end,) = b.special_points("end")
    with pytest.raises(OptionError, match="'end'"):
        switch(m, end, 0.5)
    with pytest.raises(OptionError, match="SpecialPoint"):
        switch(m, {"label": "hopf"}, 0.5)
    # a Hopf point of a model without a smooth cycle object to switch onto
    br = bm.brusselator()
    h = continuation.branch(br, "equilibrium", "B", 2.0, 4.0).special_points("hopf")[0]
    with pytest.raises(OptionError, match="no smooth cycle object"):
        switch(br, h, 4.0)
    # a Hopf point with no stop, or the point of another model
    m2 = bm.hopf_normal_form()
    _, h2 = _hopf(m2)
    with pytest.raises(OptionError, match="stop is required"):
        switch(m2, h2)
    with pytest.raises(Exception, match="not an object of model"):
        switch(m, h2, 0.5)
    with pytest.raises(OptionError, match="amplitude"):
        switch(m2, h2, 0.3, amplitude=-1.0)


def test_a_fold_relabelled_by_hand_is_not_taken_for_a_branch_point():
    """A real fold given the label ``branch-point``: the Jacobian ``[f_x f_p]`` has a
    one-dimensional null space there, and the switch is refused instead of returning a
    made-up branch."""
    m = bm.cubic_fold()
    b = continuation.branch(m, "equilibrium", "p", 0.0, 1.0)
    (fold,) = b.special_points("fold")
    import dataclasses
    fake = dataclasses.replace(fold, label="branch-point")
    with pytest.raises(OptionError, match="one-dimensional"):
        switch(m, fake, 0.0, branch=b)


def test_front_door_in_continuation():
    m = bm.hopf_normal_form(a=-1.0)
    _, h = _hopf(m)
    c = continuation.switch(m, h, 0.1)
    assert c.object == "cycle" and abs(c.values()[-1] - 0.1) < 1e-12
    assert np.max(np.abs(c.U[:, 0] - np.sqrt(c.values()))) < 1e-9


def test_hopf_of_the_smooth_drillstring_onto_its_unstable_cycle_and_fold_of_cycles():
    """``drillstring-smooth`` (physical, ``eps = 0.5``, ``vs = 1``): steady drilling gains
    stability at a subcritical Hopf point (``alpha1 < 0``, ``l1 > 0``), so the unstable cycle
    born there exists above it and grows until it meets the stable large oscillation at the
    fold of cycles.  The switched branch must reach that fold where the scipy Poincare map
    on ``w = Omega2`` has a double fixed point (``P(psi) = psi``, ``P'(psi) = 1``, Newton's
    method in ``bifurcation_models``), with the first cycles unstable and of period
    ``2 pi / omega`` to first order."""
    from contin import ContinuationOptions
    from contin.models import drillstring_smooth
    m = drillstring_smooth.pendulum("physical", eps=0.5, vs=1.0)
    b = continuation.branch(m, "fixed-point", "Omega2", 1.0, 8.0)
    (h,) = b.special_points("hopf")
    assert h.data["criticality"] == "subcritical"
    # (a first cycle of amplitude 0.3 and few points past the fold: a lean test)
    c = switch(m, h, 6.2, amplitude=0.3, options=ContinuationOptions(max_step=1.0, max_points=45))
    assert np.all(c.values() > h.value) and not c.stable[0]
    assert abs(c.summary("period")[0] - h.data["period"]) < 2e-2 * h.data["period"]
    (f,) = c.special_points("cycle-fold")
    om, psi = bm.smooth_drillstring_cycle_fold(dict(m.values), f.u[0] + 0.01, f.value + 0.001)
    assert abs(f.value - om) < 1e-8 and abs(f.u[0] - psi) < 1e-6


def test_branch_tangents_of_the_algebraic_bifurcation_equation():
    """``G(x, mu) = mu x - x^2`` at the origin: ``G_y = [0, 0]``, ``G_yy = [[-2, 1], [1, 0]]``;
    the branches are ``x = 0`` (tangent ``(0, 1)``) and ``x = mu`` (tangent ``(1, 1)/sqrt 2``).
    Under the linear change of unknowns ``y = T z`` the tangents map as ``T^-1 t`` (checked
    with a random ``T``).  A regular Jacobian is refused, and so is an isolated point
    (``G = x^2 + mu^2``: no real root)."""
    from contin.bifurcations.fold import branch_tangents

    def same(a, b):
        return min(np.linalg.norm(a - b), np.linalg.norm(a + b)) < 1e-12

    J = np.zeros((1, 2))
    H = np.array([[[-2.0, 1.0], [1.0, 0.0]]])
    t1, t2 = branch_tangents(J, H)
    want = [np.array([0.0, 1.0]), np.array([1.0, 1.0]) / math.sqrt(2)]
    assert (same(t1, want[0]) and same(t2, want[1])) or (same(t1, want[1]) and same(t2, want[0]))
    T = np.random.default_rng(1).normal(size=(2, 2))
    s1, s2 = branch_tangents(J @ T, np.einsum("ijk,jl,km->ilm", H, T, T))
    for s in (s1, s2):
        back = T @ s
        back /= np.linalg.norm(back)
        assert same(back, want[0]) or same(back, want[1])
    with pytest.raises(ValueError, match="one-dimensional"):
        branch_tangents(np.array([[1.0, 0.0]]), H)
    with pytest.raises(ValueError, match="no two real roots"):
        branch_tangents(J, np.array([[[2.0, 0.0], [0.0, 2.0]]]))


def test_period_doubling_of_the_rossler_cycle_onto_the_doubled_orbit():
    """Rossler (``a = b = 0.2``): the period-1 orbit flips near ``c = 2.8324``; the switched
    branch (the smooth signature ``[(flow, section)]`` run twice) is checked by scipy at three
    points: from the branch's start on the section ``y = 0`` (upwards) the orbit's second
    crossing returns to it after the branch's period, its first crossing does not, and near
    the flip the period is twice the period-1 orbit's."""
    from scipy.integrate import solve_ivp
    m = bm.rossler(2.5)
    b = continuation.branch(m, "cycle", "c", 2.5, 3.0)
    (pd,) = b.special_points("period-doubling")
    c = switch(m, pd, 3.5)
    assert c.object == "cycle-doubled" and c.labels[0] == "period-doubling"
    assert np.all(c.values()[1:] > pd.value) and abs(c.values()[-1] - 3.5) < 1e-12
    assert abs(c.summary("period")[1] - 2 * pd.period) < 1e-3
    for i in (1, len(c) // 2, len(c) - 1):
        cv = float(c.values()[i])
        x0, T = c.U[i, :3], c.summary("period")[i]
        ev = lambda t, s: s[1] if t > 1e-3 else 1.0      # noqa: E731 (not the start itself)
        ev.direction = 1
        sol = solve_ivp(bm._rossler_rhs(cv), (0, 1.5 * T), x0, method="DOP853", rtol=1e-12,
                        atol=1e-13, events=ev)
        t_cross, x_cross = sol.t_events[0], sol.y_events[0]
        assert len(t_cross) >= 2
        assert abs(t_cross[1] - T) < 1e-7 and np.max(np.abs(x_cross[1] - x0)) < 1e-7
        assert np.max(np.abs(x_cross[0] - x0)) > 1e-2
