"""contin.basins: vectorised event-driven simulation and basins of attraction.

The drill-string checks use the engine's unstable orbit (``Branch.orbit`` of the
``unstable`` branch): states just inside it must end at the fixed point, states just
outside it in stick-slip, and a coarse basin map must agree with it away from the orbit.
"""
import math

import casadi as ca
import numpy as np
import pytest
from matplotlib.path import Path

from contin import HybridModel, OptionError, ModelError, Parameter, basins, continuation
from contin.models import drillstring

CONVENTIONS = ("printed", "physical")


def _unstable(conv, **values):
    m = drillstring.pendulum(convention=conv, **values)
    om = m.values["Omega2"]
    b = continuation.branch(m, "unstable", "Omega2", om, om + 0.01)
    assert abs(b.values()[0] - om) < 1e-12
    (mode, t, X), = b.orbit(0)
    fp = continuation.branch(m, "fixed-point", "Omega2", om, om + 0.01).orbit(0)[0][2][:, 0]
    return m, X, fp


def _attractors(X, fp):
    tol = 0.5 * float(np.min(np.max(np.abs(X - fp[:, None]), axis=0)))
    return [basins.entered("stick", "stick-slip"), basins.near(fp, tol, "fixed point", absorbing=True)]


def _distance(X, x, y):
    a, b = X[:, :-1], X[:, 1:]
    d = b - a
    t = np.clip(((x - a[0]) * d[0] + (y - a[1]) * d[1]) / (d * d).sum(axis=0), 0, 1)
    return np.min(np.hypot(a[0] + t * d[0] - x, a[1] + t * d[1] - y))


@pytest.mark.parametrize("conv", CONVENTIONS)
def test_points_just_inside_and_outside_the_unstable_orbit(conv):
    """Offsets of 0.02 along the normal of the engine's unstable orbit, all along the arc."""
    m, X, fp = _unstable(conv)
    n = X.shape[1]
    poly = Path(X.T)          # closed along w = 0 between grazing and lift-off points
    inside, outside = [], []
    for i in range(int(0.08 * n), int(0.92 * n), 3):
        tx, ty = X[:, i + 1] - X[:, i - 1]
        nv = np.array([-ty, tx]) / math.hypot(tx, ty)
        p, q = X[:, i] + 0.02 * nv, X[:, i] - 0.02 * nv
        if not poly.contains_point(p):
            p, q = q, p
        assert poly.contains_point(p) and not poly.contains_point(q)
        if q[1] > 0:
            outside.append(q)
        inside.append(p)
    pts = np.array(inside + outside).T
    b = basins.integrate(m, pts, 80.0, 0.04, "slip")
    labels = basins.classify(b, _attractors(X, fp))
    k = len(inside)
    assert np.all(labels[:k] == 1), f"{np.count_nonzero(labels[:k] != 1)} inside points not at the fixed point"
    assert np.all(labels[k:] == 0), f"{np.count_nonzero(labels[k:] != 0)} outside points not in stick-slip"
    # inside points never touched the stick surface, outside ones did
    assert not b.entered[b.mode_index("stick"), :k].any()


@pytest.mark.parametrize("conv, values", [("printed", {}), ("physical", {}), ("printed", {"k2": 0.9}),
                                          ("physical", {"Omega2": 5.0})])
def test_coarse_basin_map_is_bounded_by_the_unstable_orbit(conv, values):
    m, X, fp = _unstable(conv, **values)
    lo, hi = X[0].min() - 2.0, X[0].max() + 2.0
    bm = basins.basins(m, ("phi", lo, hi), ("w", 0.0, X[1].max() + 2.0), _attractors(X, fp),
                       t_end=80.0, dt=0.04, mode0="slip", resolution=(41, 33), progress=False)
    assert bm.labels.shape == (33, 41) and bm.undecided == 0
    XX, YY = np.meshgrid(bm.x, bm.y)
    inside = Path(X.T).contains_points(np.c_[XX.ravel(), YY.ravel()]).reshape(XX.shape)
    far = np.array([[_distance(X, x, y) > 0.05 for x in bm.x] for y in bm.y])
    fpm = bm.mask("fixed point")
    assert np.array_equal(fpm[far], inside[far])
    assert 0.05 < bm.fraction("fixed point") < 0.95
    assert math.isclose(bm.fraction("fixed point") + bm.fraction("stick-slip"), 1.0)


def test_events_agree_with_solve_ivp_simulation():
    """Switching times and end states against the independent simulator of tests/reference.py
    (its own equations, not the model declaration)."""
    import reference as R
    m = drillstring.pendulum(convention="printed")
    x0 = np.array([[3.0, 0.5], [2.0, 9.0], [12.0, 1.0]]).T
    b = basins.integrate(m, x0, 25.0, 0.01, "slip", record=True)
    sim = R.Pendulum("printed")
    for i in range(x0.shape[1]):
        ref = sim.simulate(x0[:, i], t_end=25.0)
        mine = b.trajectories[i]
        ends = [float(s.t[-1]) for s in mine if s.ended_on is not None]
        switches = sorted(ref.sticks + ref.releases)
        assert len(ends) >= min(4, len(switches)) and len(switches) >= 1
        for a, r in zip(ends[:4], switches[:4]):
            assert abs(a - r) < 1e-6, (i, a, r)
        assert np.allclose(b.x[:, i], ref.state, atol=1e-5)


def test_numpy_and_casadi_backends_agree():
    m = drillstring.pendulum(convention="physical", k2=-0.2)
    x0 = np.array([[4.0, 6.0, 9.0], [1.0, 3.0, 0.5]])
    a = basins.integrate(m, x0, 20.0, 0.02, "slip", backend="numpy")
    c = basins.integrate(m, x0, 20.0, 0.02, "slip", backend="casadi")
    assert np.allclose(a.x, c.x, rtol=1e-10, atol=1e-10)
    assert np.array_equal(a.events, c.events) and np.array_equal(a.mode, c.mode)


def test_vectorised_matches_casadi_function():
    x, p = ca.SX.sym("x", 2), ca.SX.sym("p", 2)
    f = ca.Function("f", [x, p], [ca.vertcat(ca.sin(x[0]) * p[0] + x[1] ** 3, ca.exp(-x[1]) / p[1]),
                                  ca.sqrt(x[0] ** 2 + 1) - ca.fmax(x[1], p[0])])
    v = basins.Vectorised(f)
    assert v.backend == "numpy"
    X = np.random.default_rng(0).uniform(-2, 2, (2, 50))
    out = v(X, np.array([0.7, 1.3]))
    ref = f.map(50)(X, np.array([0.7, 1.3]))
    assert np.allclose(out[0], np.asarray(ref[0]), rtol=1e-13, atol=1e-14)
    assert np.allclose(out[1], np.asarray(ref[1]), rtol=1e-13, atol=1e-14)


def test_tangential_dip_within_one_step_is_caught():
    """A slip arc that dips just below w = 0 between two step ends must still stick."""
    from scipy.integrate import solve_ivp
    m, X, fp = _unstable("printed")
    f, pv = m.vector_field("slip"), m.pvec(m.values)
    i = X.shape[1] // 2
    tx, ty = X[:, i + 1] - X[:, i - 1]
    nv = np.array([-ty, tx]) / math.hypot(tx, ty)
    p, q = X[:, i] + 1e-3 * nv, X[:, i] - 1e-3 * nv
    out, inn = (q, p) if Path(X.T).contains_point(p) else (p, q)
    fine = basins.integrate(m, np.c_[out, inn], 8.0, 0.002, "slip")
    k = fine.mode_index("stick")
    assert fine.entered[k, 0] and not fine.entered[k, 1]
    for dt in (0.25, 0.3):
        b = basins.integrate(m, np.c_[out, inn], 8.0, dt, "slip", record=True)
        assert b.entered[k, 0] and not b.entered[k, 1]
        assert abs(b.first_entry[k, 0] - fine.first_entry[k, 0]) < 1e-2   # a shallow crossing
        # the step that holds the crossing has w > 0 at both ends (a sign test would miss it)
        seg = b.trajectories[0][0]
        x_prev = seg.x[:, -2]
        end = solve_ivp(lambda t, y: np.array(f(y, pv)).ravel(), (0, dt), x_prev, rtol=1e-11,
                        atol=1e-12).y[:, -1]
        assert x_prev[1] > 0 and end[1] > 0


def test_generic_model_with_reset_and_self_transition():
    """A bouncing ball: one mode, a floor with a reset v -> -e v back into the same mode."""
    g, e = 9.81, 0.5
    m = HybridModel("ball", ["x", "v"], [Parameter("e", e, "", 0.0, 1.0)])
    x, v = m.x[0], m.x[1]
    m.add_mode("fly", [v, -g + 0 * x])
    m.add_surface("floor", x, direction=-1)
    m.add_transition("fly", "floor", "fly", reset=[x, -m.p["e"] * v])
    h0 = np.array([[1.0, 2.0], [0.0, 0.0]])
    b = basins.integrate(m, h0, 0.6, 0.01, "fly", record=True)
    for i, h in enumerate(h0[0]):
        t1 = math.sqrt(2 * h / g)
        segs = b.trajectories[i]
        if t1 < 0.6:
            assert segs[0].ended_on == "floor" and abs(segs[0].t[-1] - t1) < 1e-8
            assert abs(segs[1].x[1, 0] - e * g * t1) < 1e-7          # rebound speed
    assert b.events[0] == 1 and b.events[1] == 0


def test_progress_callback_and_errors():
    m = drillstring.pendulum()
    seen = []
    basins.integrate(m, np.array([8.0, 4.0]), 1.0, 0.1, "slip", progress=seen.append)
    assert seen and seen[-1] == 1.0 and all(0 < a <= b for a, b in zip(seen, seen[1:]))
    with pytest.raises(OptionError):
        basins.integrate(m, np.array([8.0, 4.0]), 1.0, 0.0, "slip")
    with pytest.raises(OptionError):
        basins.integrate(m, np.zeros((3, 2)), 1.0, 0.1, "slip")
    with pytest.raises(ModelError):
        basins.integrate(m, np.array([8.0, 4.0]), 1.0, 0.1, "glide")
    with pytest.raises(ModelError):
        basins.basins(m, ("theta", 0, 1), ("w", 0, 1), [basins.entered("stick")], t_end=1, dt=0.1)
    with pytest.raises(OptionError):
        basins.basins(m, ("phi", 1, 0), ("w", 0, 1), [basins.entered("stick")], t_end=1, dt=0.1)


def test_default_resolution_and_speed():
    """A 200 x 200 map (the default resolution) in well under 20 s."""
    import time
    m, X, fp = _unstable("printed")
    t0 = time.perf_counter()
    bm = basins.basins(m, ("phi", 1.5, 14.0), ("w", 0.0, 12.5), _attractors(X, fp), t_end=80.0,
                       dt=0.04, mode0="slip", progress=False)
    dt = time.perf_counter() - t0
    assert bm.labels.shape == (200, 200) and bm.undecided == 0
    assert dt < 20.0, f"200 x 200 basins took {dt:.1f} s"
