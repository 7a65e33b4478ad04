"""Whole branches against brute-force event-driven simulation (tests/reference.py).

For each branch (Omega2 in both conventions and with cubic stiffness; k1, J1, c1, k2 over
the ranges of the paper's figures) several points are re-computed from scratch by the
scipy simulator at the point's parameters: one stick-slip period from the release point
for the stick-slip cycle, the backward integration from the grazing point for the
unstable cycle, the analytic equilibrium for the fixed point.  Then: the fold is labelled
on both cycle branches, every branch says why it stopped, and the unstable cycle is the
basin boundary between the fixed point and the stick-slip cycle.
"""
import numpy as np
import pytest

import reference as R
from contin import ContinuationOptions, NoSolution, continuation
from contin.models import drillstring

CONVS = R.CONVENTIONS
# Agreement required.  Times, periods and segment start states come from the shooting
# solution (measured: <= 1e-10 relative, 2.5e-9 absolute for the arrival twist next to the
# fold).  Orbit extrema (bit_speed_max, twist_max/min) are the engine's summaries,
# interpolated from 64 samples per segment: measured up to 1.0e-7 relative (bit speed) and
# 1.1e-7 of the twist amplitude (about 1e-6 rad absolute).
TOL_TIME = 1e-9        # relative: period, slip/stick times, lift-off torque
TOL_STATE = 1e-8       # absolute (rad): release, arrival and lift-off twists
TOL_EXTREMUM = 2e-7    # relative to the value (bit speed) or to the twist amplitude

# (parameter, start, stop, other values, fold expected inside the range)
CASES = [
    ("Omega2", 4.0, 7.0, {}, True),
    ("Omega2", 4.0, 7.0, {"k2": -0.2}, True),
    ("Omega2", 4.0, 7.0, {"k2": 0.9}, True),
    ("k1", 200.0, 1000.0, {}, True),             # Fig. 4 / 6 (Omega2 = 4.6)
    ("J1", 100.0, 2000.0, {}, True),             # Fig. 6
    ("c1", 20.0, 80.0, {}, True),                # Fig. 6
    ("k2", -0.5, 3.0, {"Omega2": 4.0}, False),   # Fig. 8, Omega2 = 4
]
IDS = [f"{c[0]}{''.join(f'-{k}={v}' for k, v in c[3].items())}" for c in CASES]


def _sample(b, n=6, drop_last=True):
    """About ``n`` indices spread over a branch (without its terminal point, where the
    cycle is tangential and the brute-force event location is ill-conditioned)."""
    last = len(b) - (2 if drop_last else 1)
    return sorted(set(np.linspace(0, last, n).round().astype(int)))


def rel(a, b):
    return abs(a - b) / max(abs(b), 1e-300)


@pytest.mark.parametrize("conv", CONVS)
@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_stick_slip_branch_vs_simulation(conv, case, branches, record_property):
    """Period, slip and stick times, max bit speed, twist extrema, release/arrival twists
    at points of the stick-slip branch, against one simulated period."""
    param, a, z, values, _ = case
    b = branches.follow(conv, param, a, z, **values)["stick-slip"]
    assert len(b) >= 5
    worst = {}
    for i in _sample(b):
        sim = R.Pendulum(conv, **b.parameters_at(i))
        per = sim.period()
        assert per is not None, f"simulation finds no stick-slip cycle at {b.parameters_at(i)}"
        amp = per.twist_max - per.twist_min
        checks = {   # name: (engine, reference, scale, tolerance)
            "period": (b.summary("period")[i], per.period, per.period, TOL_TIME),
            "time:slip": (b.summary("time:slip")[i], per.slip_time, per.period, TOL_TIME),
            "time:stick": (b.summary("time:stick")[i], per.stick_time, per.period, TOL_TIME),
            "U:T_slip": (b.U[i, 2], per.slip_time, per.period, TOL_TIME),
            "U:T_stick": (b.U[i, 5], per.stick_time, per.period, TOL_TIME),
            "torque_start": (b.summary("torque_start")[i], per.torque_start, per.torque_start, TOL_TIME),
            "U:release": (b.U[i, 0], per.release_twist, 1.0, TOL_STATE),
            "U:arrival": (b.U[i, 3], per.arrival_twist, 1.0, TOL_STATE),
            "bit_speed_max": (b.summary("bit_speed_max")[i], per.bit_speed_max, per.bit_speed_max,
                              TOL_EXTREMUM),
            "twist_max": (b.summary("twist_max")[i], per.twist_max, amp, TOL_EXTREMUM),
            "twist_min": (b.summary("twist_min")[i], per.twist_min, amp, TOL_EXTREMUM),
        }
        for name, (got, ref, scale, tol) in checks.items():
            e = abs(got - ref) / abs(scale)
            worst[name] = max(worst.get(name, 0.0), e)
            assert e < tol, (name, i, got, ref, e)
        assert abs(b.summary("bit_speed_min")[i]) < 1e-9
        assert abs(b.U[i, 1]) < 1e-12 and abs(b.U[i, 4]) < 1e-12
        # the orbit itself: slip samples against the dense simulated arc, stick samples linear
        (m1, t1, X1), (m2, t2, X2) = b.orbit(i)
        assert (m1, m2) == ("slip", "stick")
        e = np.max(np.abs(X1 - per.sol.sol(t1)))
        worst["orbit"] = max(worst.get("orbit", 0.0), e)
        assert e < TOL_STATE, ("orbit", i, e)
        rate = -sim.p["Omega2"] if conv == "printed" else sim.p["Omega2"]
        assert np.allclose(X2[0], per.arrival_twist + rate * (t2 - t2[0]), rtol=0, atol=TOL_STATE)
        assert np.max(np.abs(X2[1])) < 1e-12
    for name, e in worst.items():
        record_property(f"err:{name}", f"{e:.2e}")


@pytest.mark.parametrize("conv", CONVS)
@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_unstable_branch_vs_backward_integration(conv, case, branches, record_property):
    """Lift-off twist and torque, slip time and max bit speed of the unstable (grazing)
    orbit, against the backward integration from the grazing point;
    and the orbit is admissible: lift-off torque strictly between Tbd and Tbs."""
    param, a, z, values, _ = case
    b = branches.follow(conv, param, a, z, **values)["unstable"]
    assert len(b) >= 5
    worst = {}
    for i in _sample(b):
        sim = R.Pendulum(conv, **b.parameters_at(i))
        lo = sim.liftoff()
        amp = lo.twist_max - lo.twist_min
        checks = {   # name: (engine, reference, scale, tolerance)
            "U:T": (b.U[i, 2], lo.slip_time, lo.slip_time, TOL_TIME),
            "time:slip": (b.summary("time:slip")[i], lo.slip_time, lo.slip_time, TOL_TIME),
            "torque_start": (b.summary("torque_start")[i], lo.liftoff_torque, lo.liftoff_torque,
                             TOL_TIME),
            "U:liftoff": (b.U[i, 0], lo.liftoff_twist, 1.0, TOL_STATE),
            "bit_speed_max": (b.summary("bit_speed_max")[i], lo.bit_speed_max, lo.bit_speed_max,
                              TOL_EXTREMUM),
            "twist_max": (b.summary("twist_max")[i], lo.twist_max, amp, TOL_EXTREMUM),
            "twist_min": (b.summary("twist_min")[i], lo.twist_min, amp, TOL_EXTREMUM),
        }
        for name, (got, ref, scale, tol) in checks.items():
            e = abs(got - ref) / abs(scale)
            worst[name] = max(worst.get(name, 0.0), e)
            assert e < tol, (name, i, got, ref, e)
        lo_t, hi_t = sorted((sim.p["Tbs"], sim.p["Tbd"]))
        assert lo_t < b.summary("torque_start")[i] < hi_t
    for name, e in worst.items():
        record_property(f"err:{name}", f"{e:.2e}")


@pytest.mark.parametrize("conv", CONVS)
@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_fixed_point_branch(conv, case, branches):
    """Fixed-point branch: the analytic equilibrium at every point, covering the range."""
    param, a, z, values, _ = case
    b = branches.follow(conv, param, a, z, **values)["fixed-point"]
    v = b.values(param)
    assert v.min() == pytest.approx(min(a, z)) and v.max() == pytest.approx(max(a, z))
    for i in range(len(b)):
        fp = R.Pendulum(conv, **b.parameters_at(i)).fixed_point()
        assert np.allclose(b.U[i], fp, rtol=1e-11, atol=1e-11)
        assert b.summary("bit_speed_max")[i] == pytest.approx(fp[1], rel=1e-12)


@pytest.mark.parametrize("conv", CONVS)
@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_fold_labelled_on_both_cycle_branches(conv, case, branches):
    """The non-smooth fold ends both cycle branches at the same parameter value (1e-9,
    relative above 1), where the brute-force bisection puts it; without a fold in the range, both
    branches run to the bound."""
    param, a, z, values, has_fold = case
    br = branches.follow(conv, param, a, z, **values)
    ss, un = br["stick-slip"], br["unstable"]
    f1, f2 = ss.special_points("fold"), un.special_points("fold")
    if not has_fold:
        assert not f1 and not f2
        for b in (ss, un):
            assert "bound" in b.stop_reason
            assert b.values(param).max() == pytest.approx(max(a, z))
            assert b.values(param).min() == pytest.approx(min(a, z))
        return
    assert len(f1) == 1 and len(f2) == 1
    assert f1[0].index == len(ss) - 1 and f2[0].index == len(un) - 1
    assert f1[0].kind == f2[0].kind == "non-smooth"
    assert abs(f1[0].value - f2[0].value) < 1e-9 * max(1.0, abs(f1[0].value))
    # the cycle's arrival at the fold is tangential; the unstable orbit lifts off at Tbs
    p = f1[0].parameters
    assert rel(f2[0].summary["torque_start"], p["Tbs"]) < 1e-9
    # brute force: bisection of "the slip arc from the release point sticks again"
    lo, hi = sorted((a, z))
    ref = R.Pendulum(conv, **{k: v for k, v in p.items()}).fold_bisect(
        param, max(lo, 0.8 * f1[0].value), min(hi, 1.2 * f1[0].value), tol=1e-10)
    assert rel(f1[0].value, ref) < 1e-7
    if not values.get("k2"):          # k2 = 0: closed form, scanned from the branch's start
        start = {k: p[k] for k in ("J1", "c1", "k1", "Omega2")}
        start[param] = ss.values(param)[0]
        assert rel(f1[0].value, R.ClosedForm(conv, **start).fold(param).value) < 1e-9


@pytest.mark.parametrize("conv", CONVS)
@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_branches_stop_with_a_reason(conv, case, branches):
    """Every branch says why it ended (naming the parameter): at the bound, or at the
    terminal fold, which is then its last point."""
    param, a, z, values, has_fold = case
    br = branches.follow(conv, param, a, z, **values)
    assert set(br) == {"fixed-point", "stick-slip", "unstable"}
    lo, hi = sorted((a, z))
    for name, b in br.items():
        assert isinstance(b.stop_reason, str) and b.stop_reason.strip(), name
        assert param in b.stop_reason, (name, b.stop_reason)
        end = b.values(param)[-1]
        if name == "fixed-point" or not has_fold:
            assert end == pytest.approx(hi) or end == pytest.approx(lo), (name, b.stop_reason)
            assert "bound" in b.stop_reason, (name, b.stop_reason)
        else:     # ended by the terminal fold, which is the last point
            sp = b.special_points("fold")
            assert sp and sp[-1].index == len(b) - 1 and lo < end < hi, (name, b.stop_reason)


# ============================================================= basins
BASIN_CASES = [("physical", {}), ("printed", {}), ("physical", {"k2": 0.9}),
               ("printed", {"k2": -0.2})]


@pytest.mark.parametrize("eps", [1e-2, 1e-4])
@pytest.mark.parametrize("conv,values", BASIN_CASES,
                         ids=[f"{c}{''.join(f'-{k}={v}' for k, v in d.items())}" for c, d in BASIN_CASES])
def test_unstable_cycle_is_the_basin_boundary(conv, values, eps):
    """Starts just inside the engine's unstable orbit end at the fixed point, starts just
    outside end in the stick-slip cycle (brute-force simulation, Omega2 = 4.6), for
    perturbations of 1% and of 0.01%.

    Starts: the lift-off point moved ``eps`` of its distance to the fixed point's twist
    along w = 0 (inwards / outwards; integrated in slip, as the orbit itself leaves w = 0),
    and the engine's orbit samples at about 25/50/75% of its slip time moved ``eps`` of their
    distance to the fixed point towards / away from it in the (twist, w) plane.  Outside
    starts must settle on the stick-slip cycle (period between the last releases equal to
    the simulated cycle's, 1e-8)."""
    m = drillstring.pendulum(convention=conv, **values)
    b = continuation.branch(m, "unstable", "Omega2", 4.6, 4.0,
                            options=ContinuationOptions(max_points=2))
    assert b.values()[0] == 4.6
    sim = R.Pendulum(conv, **b.parameters_at(0))
    fp = sim.fixed_point()
    cycle_period = sim.period().period
    lift = b.U[0, :2]
    (mode, t, X), = b.orbit(0)
    assert mode == "slip" and np.allclose(X[:, 0], lift, atol=1e-12)
    starts = [("inside", [lift[0] + eps * (fp[0] - lift[0]), 0.0]),
              ("outside", [lift[0] - eps * (fp[0] - lift[0]), 0.0])]
    n = X.shape[1] - 1
    for k in (n // 4, n // 2, (3 * n) // 4):
        x = X[:, k]
        starts += [("inside", x + eps * (fp - x)), ("outside", x - eps * (fp - x))]
    for side, x0 in starts:
        assert x0[1] >= 0
        tr = sim.simulate(x0, t_end=250.0, stop_after_releases=4)
        if side == "inside":
            assert tr.ends == "fixed-point", (side, x0, tr.sticks[:3])
        else:
            assert tr.ends == "stick-slip", (side, x0, tr.t_end)
            assert abs(tr.last_period() - cycle_period) < 1e-8 * cycle_period


# ============================================================= virtual orbits, starts near the fold
@pytest.mark.parametrize("conv", CONVS)
def test_unstable_branch_not_returned_beyond_fold(conv):
    """Beyond the fold (Omega2 = 6 > 5.2263) the grazing orbit lifts off outside (Tbd, Tbs):
    it is virtual, and branch() must not return it (regression: an earlier engine followed
    it from Omega2 = 6 to the bound, and follow() reported an 'unstable' cycle at Omega2 = 6
    for every k2)."""
    lo = R.Pendulum(conv, Omega2=6.0).liftoff()
    p = R.parameters(conv)
    lo_t, hi_t = sorted((p["Tbs"], p["Tbd"]))
    assert not lo_t < lo.liftoff_torque < hi_t          # brute force: virtual there
    m = drillstring.pendulum(convention=conv)
    with pytest.raises(NoSolution, match="virtual"):
        continuation.branch(m, "unstable", "Omega2", 6.0, 7.0)



@pytest.mark.parametrize("conv", CONVS)
def test_unstable_branch_found_when_started_beyond_fold(conv):
    """branch(m, 'unstable', 'Omega2', 7.0, 4.0) must return the physical unstable cycle on
    [4, 5.2263] (regression: an earlier engine followed the virtual orbit from 7 down to the
    fold and returned only that)."""
    m = drillstring.pendulum(convention=conv)
    b = continuation.branch(m, "unstable", "Omega2", 7.0, 4.0)
    lo_t, hi_t = sorted((m.values["Tbs"], m.values["Tbd"]))
    torque = b.summary("torque_start")
    assert b.values().min() == pytest.approx(4.0)
    assert np.all((torque > lo_t - 1e-9) & (torque < hi_t + 1e-9))


@pytest.mark.parametrize("conv", CONVS)
def test_stick_slip_can_be_started_near_the_fold(conv):
    """The stick-slip cycle can be started at Omega2 = 5.1, 5.2, 5.22, where it exists but
    its slip arc dips only briefly below w = 0 (to -0.061, -0.013, -0.003 rad/s).
    Regression: at 2726ce6 the initial-guess simulation (rtol = atol = 1e-9, 0.34 s steps)
    stepped over the short w < 0 interval, missed the crossing, and branch() raised
    NoSolution ("mode slip ... never reaches its exit surface")."""
    for om in (5.1, 5.2, 5.22):
        ref = R.Pendulum(conv, Omega2=om).period()
        assert ref is not None                       # brute force: the cycle exists
        m = drillstring.pendulum(convention=conv)
        b = continuation.branch(m, "stick-slip", "Omega2", om, 4.0,
                                options=ContinuationOptions(max_points=2))
        assert b.values()[0] == om
        assert rel(b.summary("period")[0], ref.period) < TOL_TIME
