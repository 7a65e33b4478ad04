"""Reference values of model.md against the engine and against independent references.

Every engine number is checked against a value computed here, in the test, by
``tests/reference.py`` (closed form for k2 = 0, brute-force event-driven simulation
otherwise), and the pasted numbers of model.md are checked against the same
references, so that neither a wrong engine nor a wrong table can pass alone.
"""

import numpy as np
import pytest

import reference as R
from contin import ContinuationOptions, continuation
from contin.models import drillstring

CONVS = R.CONVENTIONS


def rel(a, b):
    return abs(a - b) / max(abs(b), 1e-300)


@pytest.fixture(scope="module")
def cf():
    """Closed-form folds, cycles and grazing orbits (k2 = 0, base values)."""
    return {conv: R.ClosedForm(conv) for conv in CONVS}


# ============================================================= the references themselves
def test_closed_form_reproduces_model_md_table(cf):
    """The closed form (computed here) gives model.md's pasted values to their last digit,
    identically in both conventions, and solves w = w' = 0 to round-off."""
    for conv in CONVS:
        f = cf[conv].fold("Omega2")
        assert abs(f.value - R.OMEGA2_FOLD) < 1e-10
        assert abs(f.slip_time - R.SLIP_TIME_FOLD) < 1e-10
        assert max(map(abs, f.residual)) < 1e-12
        for prm, pasted, last_digit in (("c1", R.C1_FOLD, 1e-6), ("k1", R.K1_FOLD, 1e-5),
                                        ("J1", R.J1_FOLD, 1e-5)):
            fp = cf[conv].fold(prm)
            assert abs(fp.value - pasted) <= 0.5 * last_digit + 1e-12, (conv, prm, fp.value)
            assert max(map(abs, fp.residual)) < 1e-12
        g = cf[conv].grazing()
        torque = g.liftoff_torque if conv == "physical" else (
            R.parameters(conv)["Tbs"] + R.parameters(conv)["Tbd"] - g.liftoff_torque)
        assert abs(torque - R.LIFTOFF_TORQUE_46[conv]) <= 0.5e-4 + 1e-9
        # slip time of the grazing orbit: independent of Omega2 (linear scaling), = fold slip time
        for om in (3.0, 4.6, 5.0):
            assert abs(cf[conv].with_(Omega2=om).grazing().slip_time - f.slip_time) < 1e-11


@pytest.mark.parametrize("conv", CONVS)
@pytest.mark.parametrize("omega", [4.0, 4.6, 5.2])
def test_simulator_agrees_with_closed_form(conv, omega):
    """The two independent references agree (so either can serve as the reference):
    one stick-slip period and the backward-integrated grazing orbit, to 1e-10."""
    c = R.ClosedForm(conv, Omega2=omega)
    sim = R.Pendulum(conv, Omega2=omega)
    p = sim.p
    C = R.mirror_constant(p)
    mirror = (lambda x: C - x) if conv == "printed" else (lambda x: x)
    cy, per = c.cycle(), sim.period()
    assert rel(per.period, cy.period) < 1e-10
    assert rel(per.slip_time, cy.slip_time) < 1e-10
    assert rel(per.bit_speed_max, cy.bit_speed_max) < 1e-10
    assert abs(per.arrival_twist - mirror(cy.arrival_twist)) < 1e-9
    tw = sorted((mirror(cy.twist_min), mirror(cy.twist_max)))
    assert abs(per.twist_min - tw[0]) < 1e-9 and abs(per.twist_max - tw[1]) < 1e-9
    g, lo = c.grazing(), sim.liftoff()
    assert abs(lo.liftoff_twist - mirror(g.liftoff_twist)) < 1e-9
    assert rel(lo.slip_time, g.slip_time) < 1e-10
    assert np.allclose(sim.fixed_point(), [mirror(c.fixed_point()[0]), omega], rtol=0, atol=1e-12)


def test_bisection_fold_agrees_with_closed_form():
    """The brute-force fold bisection (used for k2 != 0) reproduces the closed form."""
    for conv in CONVS:
        v = R.Pendulum(conv).fold_bisect("Omega2", 4.6, 6.0, tol=1e-10)
        assert abs(v - R.ClosedForm(conv).fold("Omega2").value) < 1e-8


# ============================================================= folds
@pytest.mark.parametrize("conv", CONVS)
def test_fold_in_omega2(conv, cf, branches):
    """Fold in Omega2 on the stick-slip branch, and from locate_fold: within 1e-9 of the
    closed form computed here and of model.md's 5.2262888049."""
    exact = cf[conv].fold("Omega2")
    br = branches.follow(conv, "Omega2", 4.0, 7.0)
    sps = br["stick-slip"].special_points("fold")
    assert len(sps) == 1
    sp = sps[0]
    assert sp.label == "fold" and sp.kind == "non-smooth"
    assert sp.parameters["Omega2"] == sp.value
    assert abs(sp.value - exact.value) < 1e-9
    assert abs(sp.value - R.OMEGA2_FOLD) < 1e-9
    loc = branches.fold(conv, "Omega2")
    assert abs(loc.value - exact.value) < 1e-9
    assert loc.label == "fold"


@pytest.mark.parametrize("conv", CONVS)
def test_slip_time_and_period_at_fold(conv, cf, branches):
    """Slip time of the cycle at the fold (4.9167089224 s) and the stick time that closes it."""
    exact = cf[conv].fold("Omega2")
    sp = branches.fold(conv, "Omega2")
    assert abs(sp.slip_time - exact.slip_time) < 1e-9
    assert abs(sp.slip_time - R.SLIP_TIME_FOLD) < 1e-9
    c = cf[conv].with_(Omega2=exact.value)
    arc = c.release_arc()
    psi_arr = c.psi_star() + float(arc.d(exact.slip_time))
    stick = (c.p["Tbs"] / c.p["k1"] - psi_arr) / exact.value
    assert abs(sp.summary["time:stick"] - stick) < 1e-8
    assert abs(sp.period - (exact.slip_time + stick)) < 1e-8


@pytest.mark.parametrize("conv", CONVS)
@pytest.mark.parametrize("param", ["c1", "k1", "J1"])
def test_fold_in_other_parameters(conv, param, cf, branches):
    """Folds in c1, k1, J1 at Omega2 = 4.6 within 1e-7 relative of the closed form."""
    exact = cf[conv].fold(param)
    sp = branches.fold(conv, param)
    assert sp.label == "fold" and sp.free[0] == param
    assert sp.parameters["Omega2"] == 4.6
    assert rel(sp.value, exact.value) < 1e-7
    assert rel(sp.slip_time, exact.slip_time) < 1e-7
    pasted = {"c1": R.C1_FOLD, "k1": R.K1_FOLD, "J1": R.J1_FOLD}[param]
    assert rel(sp.value, pasted) < 1e-7


@pytest.mark.parametrize("conv", CONVS)
@pytest.mark.parametrize("param", ["Omega2", "c1", "k1", "J1"])
def test_fold_on_unstable_branch_equals_fold_on_stick_slip(conv, param, branches):
    """(a) tangential arrival of the stick-slip cycle and (b) lift-off torque of the unstable
    cycle reaching Tbs are the same point, to 1e-9 (absolute for Omega2, relative for the
    others)."""
    a = branches.fold(conv, param)
    b = branches.fold(conv, param, obj="unstable")
    assert a.object == "stick-slip" and b.object == "unstable"
    assert b.label == "fold"
    assert abs(b.value - a.value) < 1e-9 * max(1.0, abs(a.value))
    assert abs(b.slip_time - a.slip_time) < 1e-9
    # at (b) the unstable orbit lifts off at the release torque Tbs
    tbs = R.parameters(conv)["Tbs"]
    assert rel(b.summary["torque_start"], tbs) < 1e-9
    # and the stick-slip cycle at (a) is that same orbit: same release twist
    assert abs(b.u[0] - a.u[0]) < 1e-8


@pytest.mark.parametrize("conv", CONVS)
def test_liftoff_torque_at_4_6(conv, cf):
    """Lift-off torque of the unstable cycle at Omega2 = 4.6 against the backward
    integration from the grazing point (and model.md's 3760.3313 / 2239.6687)."""
    m = drillstring.pendulum(convention=conv)
    b = continuation.branch(m, "unstable", "Omega2", 4.6, 4.0)
    assert b.values()[0] == 4.6
    lo = R.Pendulum(conv).liftoff()
    torque = b.summary("torque_start")[0]
    assert rel(torque, lo.liftoff_torque) < 1e-9
    assert abs(torque - R.LIFTOFF_TORQUE_46[conv]) <= 0.5e-4 + 1e-9
    assert abs(b.U[0, 0] - lo.liftoff_twist) < 1e-9
    assert b.U[0, 1] == pytest.approx(0.0, abs=1e-12)
    assert abs(b.U[0, 2] - lo.slip_time) < 1e-9


@pytest.mark.parametrize("conv", CONVS)
def test_unstable_slip_time_independent_of_omega2(conv, cf, branches):
    """k2 = 0: the unstable orbit's slip time is 4.9167089224 s for every Omega2."""
    b = branches.follow(conv, "Omega2", 4.0, 7.0)["unstable"]
    exact = cf[conv].fold("Omega2").slip_time
    assert len(b) > 5
    assert np.max(np.abs(b.summary("time:slip") - exact)) < 1e-9
    assert np.max(np.abs(b.U[:, 2] - exact)) < 1e-9


# ============================================================= stability
@pytest.mark.parametrize("k2", [0.0, -0.2, 0.9])
@pytest.mark.parametrize("conv", CONVS)
def test_stick_slip_floquet_multipliers(conv, k2, branches):
    """Stick-slip cycle: multipliers {1, 0} to 1e-9 at every point of its Omega2 branch."""
    b = branches.follow(conv, "Omega2", 4.0, 7.0, k2=k2)["stick-slip"]
    assert len(b) > 5
    mu = b.multipliers
    assert mu.shape[1] == 2
    assert np.max(np.abs(mu[:, 0] - 1.0)) < 1e-9
    assert np.max(np.abs(mu[:, 1])) < 1e-9
    assert b.stable.all()


@pytest.mark.parametrize("k2", [0.0, -0.2, 0.9])
@pytest.mark.parametrize("conv", CONVS)
def test_fixed_point_and_eigenvalues(conv, k2, branches):
    """Fixed point (w = Omega2, T = Tbd -/+ c1 Omega2) and its eigenvalues against the
    analytic 2x2 Jacobian of the slip field, at every point of the Omega2 branch."""
    b = branches.follow(conv, "Omega2", 4.0, 7.0, k2=k2)["fixed-point"]
    assert len(b) > 5
    for i in range(len(b)):
        sim = R.Pendulum(conv, **b.parameters_at(i))
        fp = sim.fixed_point()
        assert np.allclose(b.U[i], fp, rtol=1e-12, atol=1e-12)
        ev = np.linalg.eigvals(sim.jacobian(fp[0]))
        got = b.multipliers[i]
        assert np.allclose(np.sort_complex(got), np.sort_complex(ev), rtol=1e-10, atol=1e-12)
        # characteristic polynomial l^2 + c1/J1 l + T'/J1 (same in both conventions)
        p = sim.p
        assert np.real(np.sum(got)) == pytest.approx(-p["c1"] / p["J1"], rel=1e-12)
        assert np.real(np.prod(got)) == pytest.approx(sim.dtorque(fp[0]) / p["J1"], rel=1e-12)
        assert b.stable[i] == bool(np.all(ev.real < 0))


# ============================================================= mirror symmetry
@pytest.mark.parametrize("obj", ["fixed-point", "stick-slip", "unstable"])
def test_mirror_symmetry_of_conventions(obj, branches):
    """k2 = 0: printed and physical give the same bifurcation values and times, and
    mirrored twists psi = (Tbs_p + Tbd_p)/k1 - phi (checked at fixed Omega2 values)."""
    C = R.mirror_constant(R.parameters("printed"))
    fold = {}
    for conv in CONVS:
        b = branches.follow(conv, "Omega2", 4.0, 7.0)[obj]
        sp = b.special_points("fold")
        fold[conv] = sp[0].value if sp else None
    if obj != "fixed-point":
        assert abs(fold["printed"] - fold["physical"]) < 1e-9
    twist_idx = {"fixed-point": [0], "stick-slip": [0, 3], "unstable": [0]}[obj]
    other_idx = {"fixed-point": [1], "stick-slip": [1, 2, 4, 5], "unstable": [1, 2]}[obj]
    opts = ContinuationOptions(max_points=2)
    for om in (4.0, 4.6, 5.0):
        pts = {}
        for conv in CONVS:
            m = drillstring.pendulum(convention=conv)
            pts[conv] = continuation.branch(m, obj, "Omega2", om, om + 0.05, options=opts)
            assert pts[conv].values()[0] == om
        p, q = pts["printed"], pts["physical"]
        for j in twist_idx:
            assert abs(q.U[0, j] - (C - p.U[0, j])) < 1e-10
        for j in other_idx:
            assert abs(q.U[0, j] - p.U[0, j]) < 1e-10
        for name in p.summaries:
            a = p.summary(name)[0]
            if name.startswith("twist_"):
                mirrored = {"twist_max": "twist_min", "twist_min": "twist_max",
                            "twist_start": "twist_start"}[name]
                assert abs(q.summary(mirrored)[0] - (C - a)) < 1e-9, name
            elif name.startswith("torque_"):
                tsum = R.parameters("printed")["Tbs"] + R.parameters("printed")["Tbd"]
                mirrored = {"torque_max": "torque_min", "torque_min": "torque_max",
                            "torque_start": "torque_start"}[name]
                assert abs(q.summary(mirrored)[0] - (tsum - a)) < 1e-6, name
            else:
                assert abs(q.summary(name)[0] - a) < 1e-9, name


# ============================================================= k2 != 0
@pytest.mark.parametrize("conv", CONVS)
@pytest.mark.parametrize("k2", [-0.2, 0.9])
def test_fold_with_cubic_stiffness(conv, k2, branches):
    """model.md's k2 != 0 fold values against a brute-force bisection on Omega2 of "does the
    slip arc from the release point reach w = 0 with w' < 0" (agreement 1e-6), and the
    engine's fold against both."""
    v = R.Pendulum(conv, k2=k2).fold_bisect("Omega2", 4.0, 6.5, tol=1e-9)
    assert abs(v - R.K2_FOLDS[(k2, conv)]) < 5e-4 + 1e-9      # model.md gives 3 decimals
    sp = branches.fold(conv, "Omega2", k2=k2)
    assert sp.label == "fold" and sp.parameters["k2"] == k2
    assert abs(sp.value - v) < 1e-6
    sp2 = branches.follow(conv, "Omega2", 4.0, 7.0, k2=k2)["stick-slip"].special_points("fold")
    assert len(sp2) == 1 and abs(sp2[0].value - v) < 1e-6


def test_cubic_stiffness_moves_fold_as_model_md_says(branches):
    """printed: softening lowers the fold, hardening raises it; physical: the other way round."""
    f = {(conv, k2): branches.fold(conv, "Omega2", **({"k2": k2} if k2 else {})).value
         for conv in CONVS for k2 in (-0.2, 0.0, 0.9)}
    assert f[("printed", -0.2)] < f[("printed", 0.0)] < f[("printed", 0.9)]
    assert f[("physical", -0.2)] > f[("physical", 0.0)] > f[("physical", 0.9)]


@pytest.mark.parametrize("param", ["Omega2", "c1", "k1", "J1"])
def test_mirror_same_bifurcation_values(param, branches):
    """k2 = 0: the fold in each parameter is the same in both conventions (1e-9, relative
    above 1),
    on the stick-slip and on the unstable branch."""
    for obj in (None, "unstable"):
        a = branches.fold("printed", param, obj=obj)
        b = branches.fold("physical", param, obj=obj)
        assert abs(a.value - b.value) < 1e-9 * max(1.0, abs(a.value))
        assert abs(a.slip_time - b.slip_time) < 1e-9
