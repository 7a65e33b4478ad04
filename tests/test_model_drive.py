"""The drill-string with the rotary table's dynamics (models/drillstring_drive.py).

References:

* Floquet multipliers: the Poincaré map on the release surface (``T(phi) = Tbs``), in the
  coordinates ``(w1, w2)``, computed by a brute-force ``solve_ivp`` (DOP853, 1e-12) of the
  equations of the module docstring with its own events (slip until ``w1`` falls through 0,
  stick until ``T - Tbs`` crosses zero in the convention's direction); its fixed point by
  Newton's method and its Jacobian by central differences.  The monodromy matrix of the
  cycle has the eigenvalues of that Jacobian and the trivial 1.
* The fold in ``Omega_ref``: as ``km -> inf`` the table speed is held at ``Omega_ref``
  (``J2 w2' = km (Omega_ref - w2) + ...`` forces ``w2 - Omega_ref = O(1/km)``), so the fold
  tends to the pendulum's ``Omega2*`` of the closed form (``reference.ClosedForm``), with the
  error ``O(1/km)``: the observed order ``log10(e(km) / e(10 km))`` is close to 1.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

import reference
from hybrid_reference import jacobian, newton_fixed_point, run_until

from contin import continuation
from contin.models import drillstring_drive

OMEGA2_STAR = reference.ClosedForm("physical").fold("Omega2").value     # 5.2262888049...


def fields(p, convention):
    s = 1.0 if convention == "printed" else -1.0
    T = lambda phi: p["k1"] * phi + p["k2"] * phi ** 3
    table = lambda y: (p["km"] * (p["Omega_ref"] - y[2]) - p["c2"] * y[2] + s * T(y[0])) / p["J2"]
    slip = lambda y: [s * (y[1] - y[2]), (s * (p["Tbd"] - T(y[0])) - p["c1"] * y[1]) / p["J1"],
                      table(y)]
    stick = lambda y: [-s * y[2], 0.0, table(y)]
    release = (lambda y: T(y[0]) - p["Tbs"], -1 if convention == "printed" else +1)
    return slip, stick, release


def release_map(p, convention, method="DOP853"):
    """The Poincaré map on the release surface: ``(w1, w2) -> (w1, w2)`` at the next release."""
    slip, stick, release = fields(p, convention)
    phi_r = p["Tbs"] / p["k1"]                     # k2 = 0 here

    def P(z):
        _, y, _, _ = run_until(slip, [phi_r, z[0], z[1]], [(lambda y: y[1], -1)], 200.0,
                               method=method, max_step=0.05)
        y[1] = 0.0
        _, y, _, _ = run_until(stick, y, [release], 200.0, method=method)
        return y[1:]
    return P


@pytest.mark.parametrize("convention, start", [("physical", 4.6), ("printed", 1.0)])
def test_multipliers_against_poincare_map(convention, start):
    """At the defaults (in printed the string drives the table: the cycle exists at lower
    reference speeds)."""
    m = drillstring_drive.model(convention)
    b = continuation.branch(m, "stick-slip", "Omega_ref", start=start, stop=0.9 * start)
    p = b.parameters_at(0)
    P = release_map(p, convention)
    segs = b.orbit(0)
    z0 = segs[0][2][1:, 0]                          # (w1, w2) at the release
    assert abs(z0[0]) < 1e-12
    z = newton_fixed_point(P, z0)
    assert np.max(np.abs(z - z0)) < 1e-8
    ev = np.linalg.eigvals(jacobian(P, z, 1e-5))
    ev = ev[np.argsort(-np.abs(ev))]
    mu = b.multipliers[0]
    assert abs(mu[0] - 1) < 1e-8                     # the trivial multiplier first
    assert np.max(np.abs(mu[1:] - ev)) < 1e-6, (mu, ev)
    assert abs(ev[0]) > 1e-3                         # non-trivial: the table's dynamics


def fold(km, convention="physical"):
    """The fold met following the stick-slip cycle upwards in Omega_ref from 4.0."""
    m = drillstring_drive.model(convention, km=km)
    b = continuation.branch(m, "stick-slip", "Omega_ref", start=4.0, stop=6.0)
    (sp,) = b.special_points("fold")
    assert b.values()[-1] == sp.value                # the branch ends there
    return sp.value


KMS = [1e5, 1e6, 1e7]


def docs_table():
    """The km-convergence table of docs/models.md: km -> fold value shown there."""
    text = (Path(__file__).resolve().parent.parent / "docs" / "models.md").read_text()
    rows = re.findall(r"^\| ([0-9.e+]+) \| ([0-9.]+) \|", text, re.M)
    return {float(k): float(v) for k, v in rows}


@pytest.mark.parametrize("km", [1e4, 1e5])
def test_fold_against_brute_force(km):
    p = dict(drillstring_drive.model("physical", km=km).values)
    assert abs(fold(km) - reference_fold(p, "physical", [5.0, 5.0])) < 1e-8


def test_fold_converges_to_pendulum_first_order():
    folds = np.array([fold(km) for km in KMS])
    err = np.abs(folds - OMEGA2_STAR)
    order = np.log10(err[:-1] / err[1:])
    assert np.all(np.abs(order - 1) < 0.05), (err, order)
    assert err[-1] < 2e-3
    table = docs_table()
    for km, f in zip(KMS, folds):
        assert abs(table[km] - f) < 1e-9, (km, table.get(km), f)


def test_stiff_drive_default_options():
    """km = 1e6 (table time constant J2/km = 5e-3 s against a period of seconds): default
    options; the cycle's period against a stiff (Radau) brute-force simulation."""
    m = drillstring_drive.model("physical", km=1e6)
    b = continuation.branch(m, "stick-slip", "Omega_ref", start=4.6, stop=5.0)
    assert len(b) > 2
    p = b.parameters_at(0)
    P = release_map(p, "physical", method="Radau")
    z0 = b.orbit(0)[0][2][1:, 0]
    assert np.max(np.abs(P(z0) - z0)) < 1e-7
    q = dict(drillstring_drive.model("printed", km=1e6).values)
    assert abs(fold(1e6, "printed") - reference_fold(q, "printed", [5.2, 5.2])) < 1e-8


def reference_fold(p, convention, guess):
    """The fold in Omega_ref by brute force: the release state ``(phi_r, 0, w2)`` and
    ``Omega_ref`` such that the slip arc's first speed minimum is ``w1 = 0`` and the stick
    from there returns to the release with the same ``w2`` (``fsolve`` on the two)."""
    from scipy.optimize import fsolve

    def residual(z):
        q = dict(p, Omega_ref=z[1])
        slip, stick, release = fields(q, convention)
        acc = lambda y: slip(y)[1]
        _, y, _, _ = run_until(slip, [q["Tbs"] / q["k1"], 0.0, z[0]], [(acc, +1)], 200.0,
                               max_step=0.05)
        w1_min = y[1]
        y[1] = 0.0
        _, y, _, _ = run_until(stick, y, [release], 200.0)
        return [w1_min, y[2] - z[0]]

    z, info, ok, msg = fsolve(residual, guess, xtol=1e-13, full_output=True)
    assert ok == 1, msg
    return z[1]


def test_branch_stops_at_its_bound_when_the_integration_is_replanned():
    from contin import ContinuationOptions, IntegrationOptions
    m = drillstring_drive.model("physical", km=1e5)
    b = continuation.branch(m, "stick-slip", "Omega_ref", start=4.3, stop=4.15,
                            options=ContinuationOptions(max_points=8),
                            integration=IntegrationOptions(tolerance=1e-10))
    assert b.values().min() >= 4.15 - 1e-12, (b, b.values().min())
    assert len(b) <= 8
