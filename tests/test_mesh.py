"""Non-uniform macro-step meshes (contin/mesh.py, SegmentPlan.mesh).

References: closed-form flows of linear fields (value and derivative in the duration),
the error model the equidistribution is built on, and scipy's Radau on the smooth-friction
drill-string for the planner's meshes (written out here, not contin's simulator).
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from contin import IntegrationOptions, continuation
from contin.branch import Branch
from contin.errors import FileFormatError
from contin.flow import EXPLICIT, STIFF, SegmentPlan, flow_points
from contin.mesh import equidistributed, merged
from contin.models import drillstring_smooth


def test_plan_text_round_trip_and_validation():
    pl = SegmentPlan(6, STIFF, (16, 16, 16, 40, 17, 16))
    assert str(pl) == "6s:16*3,40,17,16"
    assert SegmentPlan.parse(str(pl)) == pl
    assert SegmentPlan.parse("24e") == SegmentPlan(24)
    assert SegmentPlan(3, EXPLICIT, (5, 5, 5)) == SegmentPlan(3)       # equal steps: uniform
    assert pl.fractions[0] == 0.0 and pl.fractions[-1] == 1.0
    assert np.allclose(np.diff(pl.fractions), np.array(pl.mesh) / sum(pl.mesh))
    with pytest.raises(ValueError, match="needs 3 positive integers"):
        SegmentPlan(3, EXPLICIT, (1, 2))
    for bad in ("x", "12q", "0e", "3e:1,2", "3e:a,b,c"):
        with pytest.raises(ValueError):
            SegmentPlan.parse(bad)
    b = Branch.__new__(Branch)
    b.meta = {"plan": ["3e:1,2"]}
    with pytest.raises(FileFormatError, match="branch meta plan"):
        b._stored_plan(None)


@pytest.mark.parametrize("scheme", [EXPLICIT, STIFF])
def test_mesh_flow_is_the_exact_flow_of_its_duration(scheme):
    """x' = A x with A = [[-1, 2], [-2, -1]]: phi(x0, T) = expm(A T) x0; on a strongly
    graded mesh the discrete map and its derivative in T (by AD) match the closed form,
    d phi / dT = A phi."""
    A = np.array([[-1.0, 2.0], [-2.0, -1.0]])
    f = lambda x, p: ca.mtimes(ca.DM(A), x) * p[0]
    x0, T, p = ca.SX.sym("x0", 2), ca.SX.sym("T"), ca.SX.sym("p", 1)
    seq = (2, 4, 6, 8, 10, 12) if scheme == EXPLICIT else (2, 6, 10, 14, 22)
    mesh = (1, 2, 4, 8, 16, 16, 8, 4, 2, 1, 1, 9)
    xs, err = flow_points(f, x0, T, p, len(mesh), seq, scheme, mesh=mesh)
    F = ca.Function("F", [x0, T, p], [xs[-1], ca.jacobian(xs[-1], T), err])
    start, dur = np.array([1.0, -0.5]), 1.7
    end, dend, e = (np.array(v).ravel() for v in F(start, dur, 1.0))
    w, V = np.linalg.eig(A)
    exact = (V @ np.diag(np.exp(w * dur)) @ np.linalg.solve(V, start)).real
    tol = 1e-9 if scheme == EXPLICIT else 1e-6      # a wrong node time would be O(0.1)
    assert np.max(np.abs(end - exact)) < tol
    assert np.max(np.abs(dend - A @ exact)) < 20 * tol
    # the nodes are at the mesh's times
    mid = ca.Function("m", [x0, T, p], [xs[5]])(start, dur, 1.0)
    t5 = dur * sum(mesh[:5]) / sum(mesh)
    exact5 = (V @ np.diag(np.exp(w * t5)) @ np.linalg.solve(V, start)).real
    assert np.max(np.abs(np.array(mid).ravel() - exact5)) < tol


def test_equidistribution_meets_its_error_model():
    """Errors e_j = C(t_j) h_j^q with C concentrated in a narrow layer: the new mesh puts
    its short steps in the layer, and the error predicted by the same model on the new
    mesh is at most the target (and not far below it)."""
    q = 11
    pl = SegmentPlan(40)
    c = np.asarray(pl.fractions)
    h = np.diff(c)
    mid = 0.5 * (c[:-1] + c[1:])
    C = 1e-3 + 1e9 * np.exp(-((mid - 0.6) / 0.01) ** 2)
    new = equidistributed(pl, C * h ** q, q - 1, 1e-12)
    hn = np.diff(new.fractions)
    mn = 0.5 * (np.asarray(new.fractions)[:-1] + np.asarray(new.fractions)[1:])
    Cn = 1e-3 + 1e9 * np.exp(-((mn - 0.6) / 0.01) ** 2)
    predicted = np.sum(Cn * hn ** q)
    assert predicted < 3e-12                    # rounding of the units, C varying in a step
    assert predicted > 1e-15
    assert hn[np.argmin(np.abs(mn - 0.6))] < 0.5 * np.median(hn)
    assert max(np.max(hn[1:] / hn[:-1]), np.max(hn[:-1] / hn[1:])) < 4.0


def test_merged_plan_is_as_fine_as_both():
    a = SegmentPlan(8, EXPLICIT, (1, 1, 1, 1, 8, 8, 8, 8))
    b = SegmentPlan(8, EXPLICIT, (8, 8, 8, 8, 1, 1, 1, 1))
    m = merged(a, b)
    assert merged(m, a) == m
    for t in np.linspace(0.001, 0.999, 997):
        step = lambda pl: float(np.diff(pl.fractions)[np.searchsorted(pl.fractions, t) - 1])
        assert step(m) <= min(step(a), step(b)) * 1.1 + 1e-12
    assert merged(SegmentPlan(12), SegmentPlan(20)) == SegmentPlan(20)
    # different schemes are not merged: the one with more work
    assert merged(SegmentPlan(12, STIFF), SegmentPlan(20)) == SegmentPlan(12, STIFF)


def test_planner_mesh_on_a_steep_friction_law_against_radau(tmp_path):
    """drillstring-smooth at eps = 0.0655, vs = 0.256 (path A of docs/smooth-friction.md):
    with equal steps the default tolerance needed more than 768 macro steps; the planner's
    mesh meets it with far fewer, and the cycle found returns onto itself under scipy's
    Radau at rtol 1e-13 (friction law written out here)."""
    from scipy.integrate import solve_ivp
    eps, vs, om = 0.0655, 0.256, 5.0
    m = drillstring_smooth.pendulum("physical", eps=eps, vs=vs, Omega2=om)
    b = continuation.branch(m, "oscillation", "Omega2", om, om + 0.01)
    plan = SegmentPlan.parse(b.meta["plan"][0])
    assert plan.mesh is not None and plan.steps < 200
    assert np.all(b.summary("error:slip") <= 1e-11)
    J1, c1, k1, tbs, tbd = 374.0, 42.0, 473.0, 4000.0, 2000.0

    def f(t, y):
        s = math.sqrt(y[1] ** 2 + eps ** 2)
        tb = (tbd + (tbs - tbd) * math.exp(-s / vs)) * math.tanh(y[1] / eps)
        return [om_ - y[1], (k1 * y[0] - c1 * y[1] - tb) / J1]

    for i in (0, len(b) - 1):
        om_ = float(b.values()[i])
        phi0, w0, T = b.U[i]
        r = solve_ivp(f, (0, T), [phi0, w0], method="Radau", rtol=1e-13, atol=1e-13)
        assert np.max(np.abs(r.y[:, -1] - [phi0, w0])) < 1e-9
    # the branch's files keep the mesh: a loaded branch re-checks its points with it (and a
    # point moved off the solution is refused under it)
    for ext in ("json", "csv"):
        b.save(tmp_path / f"s.{ext}")
        c = Branch.load(tmp_path / f"s.{ext}", model=m)
        assert c.meta["plan"] == b.meta["plan"]
        assert c.orbit(len(c) - 1, model=m)
    c.U[-1, 0] *= 1 + 1e-4
    with pytest.raises(FileFormatError, match="residual"):
        c.orbit(len(c) - 1, model=m)
