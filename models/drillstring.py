"""The rotating torsional pendulum with nonlinear stiffness (drill-string stick-slip).

One degree of freedom: twist and bit speed.  Spring torque
``T(phi) = k1*phi + k2*phi**3`` (k1 in N m/rad, k2 in N m/rad^3), viscous damping on the absolute bit speed,
Coulomb friction on the bit with static ``Tbs`` and dynamic ``Tbd`` torque.
Two sign conventions (see ``docs/model.md``):

``printed``
    The paper's equations as printed: ``phi = phi1 - phi2``; slip
    ``J1 w' = Tbd - c1 w - T(phi)``, ``phi' = w - Omega2``; stick ``phi' = -Omega2``
    until ``T`` has fallen to ``Tbs``.  Requires ``Tbd > Tbs`` (defaults 2000, 4000).
``physical``
    Twist-up positive: ``psi = phi2 - phi1``; slip ``J1 w' = T(psi) - c1 w - Tbd``,
    ``psi' = Omega2 - w``; stick ``psi' = Omega2`` until ``T`` has risen to ``Tbs``.
    Requires ``Tbs > Tbd`` (defaults 4000, 2000).

Both conventions require ``k2 >= -4 k1**3 / (27 Tbs**2)``: a softening spring must
still reach the static friction, else a stuck bit is never released (there is no
release point); a branch that gets there ends with that reason.

Objects: ``fixed-point`` (steady drilling), ``stick-slip`` (the stick-slip
limit cycle) and ``unstable`` (the grazing orbit bounding the fixed point's
basin).  Their meeting point is the non-smooth fold, labelled ``"fold"``.
"""
from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from contin import (CycleObject, FixedPointObject, GrazingObject, HybridModel, NoSolution,
                    Parameter, ParameterError)

CONVENTIONS = ("printed", "physical")


def _parameters(convention: str) -> list[Parameter]:
    tbs, tbd = (2000.0, 4000.0) if convention == "printed" else (4000.0, 2000.0)
    return [
        Parameter("J1", 374.0, "kg m^2", 0.0, 1e6, low_open=True,
                  description="equivalent inertia of string and bit"),
        Parameter("c1", 42.0, "N m s/rad", 0.0, 1e5, low_open=True,
                  description="viscous damping on the absolute bit speed"),
        Parameter("k1", 473.0, "N m/rad", 0.0, 1e6, low_open=True,
                  description="linear torsional stiffness"),
        Parameter("k2", 0.0, "N m/rad^3", -1e4, 1e4, description="cubic stiffness coefficient"),
        Parameter("Omega2", 4.6, "rad/s", 0.0, 1e3, low_open=True,
                  description="rotary-table speed"),
        Parameter("Tbs", tbs, "N m", 0.0, 1e7, low_open=True, description="static friction torque"),
        Parameter("Tbd", tbd, "N m", 0.0, 1e7, low_open=True, description="dynamic friction torque"),
    ]


def spring_torque(phi, k1, k2):
    """``T = k1*phi + k2*phi**3`` (N m) for twist ``phi`` (rad)."""
    return k1 * phi + k2 * phi ** 3


def peak_torque(k1: float, k2: float) -> float:
    """Largest spring torque over ``phi > 0`` (N m): ``inf`` unless the spring softens
    (``k2 < 0``), then ``(2/3) k1 sqrt(k1 / (-3 k2))`` at ``phi = sqrt(k1 / (-3 k2))``."""
    if k2 >= 0:
        return float("inf")
    return 2.0 / 3.0 * k1 * float(np.sqrt(k1 / (-3.0 * k2)))


def softening_limit(k1: float, torque: float) -> float:
    """Most negative ``k2`` for which ``k1*phi + k2*phi**3`` still reaches ``torque`` (> 0):
    ``-4 k1**3 / (27 torque**2)``.  Below it a stuck bit is never released."""
    return -4.0 * k1 ** 3 / (27.0 * torque ** 2)


def twist_at_torque(torque: float, k1: float, k2: float) -> float | None:
    """Smallest positive twist where ``k1*phi + k2*phi**3 = torque`` (> 0), or None.

    Bracketed root finding on the increasing part of the spring law (``k1 > 0``): exact
    to round-off for any ``k2``, also a tiny one (``np.roots`` overflows for
    ``|k2| < 1e-300`` and loses digits of the small root for ``|k2| << k1``); None exactly
    where :func:`peak_torque` is below ``torque``.
    """
    if not torque > 0:
        return None
    hi = torque / k1
    if k2 == 0:
        return hi
    T = lambda x: k1 * x + k2 * x ** 3 - torque
    if k2 > 0 and T(hi) < 0:               # T(torque/k1) = k2 (torque/k1)^3, but for round-off
        hi *= 1 + 1e-12
    if k2 < 0:
        if peak_torque(k1, k2) < torque:
            return None
        top = math.sqrt(k1 / (-3.0 * k2))  # the peak (inf for a negligible k2)
        for _ in range(64):                # T(torque/k1) < 0 here: widen up to the peak
            if T(hi) >= 0 or hi >= top:
                break
            hi = min(2.0 * hi, top)
        if T(hi) < 0:                      # the peak equals torque to round-off
            return hi
    if T(hi) == 0:
        return hi
    from scipy.optimize import brentq    # lazily: the model itself does not need scipy
    return brentq(T, 0.0, hi, xtol=1e-15 * hi, rtol=4 * np.finfo(float).eps, maxiter=200)


def _root_near_linear(torque: float, k1: float, k2: float) -> float:
    """The root of ``k1*phi + k2*phi**3 = torque`` on the increasing part of the spring law
    where there is one, else the real root nearest ``torque/k1``."""
    if torque == 0:
        return 0.0
    phi = twist_at_torque(abs(torque), k1, k2)
    if phi is not None:
        return math.copysign(phi, torque)
    roots = np.roots([k2, 0.0, k1, -torque])   # |torque| above a softening spring's peak
    real = [r.real for r in roots if abs(r.imag) < 1e-9 * (1 + abs(r))]
    if not real:                               # pragma: no cover - a real cubic has a real root
        raise NoSolution("no fixed point: k1*phi + k2*phi^3 = Tbd -/+ c1*Omega2 has no real root")
    return min(real, key=lambda r: abs(r - torque / k1))


def _twist(torque: float, v: Mapping[str, float], what: str, object_name: str) -> float:
    phi = twist_at_torque(torque, v["k1"], v["k2"])
    if phi is None:
        raise NoSolution(f"no {what}: k1*phi + k2*phi^3 = {torque:g} has no positive root "
                         f"(k1={v['k1']:g}, k2={v['k2']:g}); the {object_name} does not exist")
    return phi


def pendulum(convention: str = "printed", **values: float) -> HybridModel:
    """The drill-string pendulum as a :class:`contin.HybridModel`.

    Parameters
    ----------
    convention : {"printed", "physical"}
        Sign convention (see the module docstring).
    **values : float
        Base values overriding the defaults, e.g. ``k2=0.9``.
    """
    if convention not in CONVENTIONS:
        raise ParameterError(f"convention must be one of {', '.join(CONVENTIONS)}, got {convention!r}")
    m = HybridModel("drillstring", ["phi", "w"], _parameters(convention), variant=convention)
    phi, w = m.x[0], m.x[1]
    J1, c1, k1, k2, Om, Tbs, Tbd = (m.p[n] for n in ("J1", "c1", "k1", "k2", "Omega2", "Tbs", "Tbd"))
    T = spring_torque(phi, k1, k2)
    s = 1.0 if convention == "printed" else -1.0   # printed: phi' = w - Om; physical: psi' = Om - w
    if convention == "printed":
        m.add_mode("slip", [w - Om, (Tbd - c1 * w - T) / J1])
        m.add_mode("stick", [-Om, 0 * w])
        m.add_surface("release", T - Tbs, direction=-1, tangency_label="no-release",
                      description="spring torque has fallen to the static friction")
    else:
        m.add_mode("slip", [Om - w, (T - c1 * w - Tbd) / J1])
        m.add_mode("stick", [Om + 0 * w, 0 * w])
        m.add_surface("release", T - Tbs, direction=+1, tangency_label="no-release",
                      description="spring torque has risen to the static friction")
    m.add_surface("stick", w, direction=-1, tangency_label="fold",
                  description="bit speed reaches zero")
    m.add_transition("slip", "stick", "stick")
    m.add_transition("stick", "release", "slip")
    m.add_observable("bit_speed", w, "rad/s")
    m.add_observable("twist", phi, "rad")
    m.add_observable("torque", T, "N m")

    def check(v: Mapping[str, float]) -> str | None:
        for name in ("Tbs", "Tbd"):            # the release limit divides by Tbs^2
            if v[name] ** 2 == 0.0:
                return (f"parameter {name} = {v[name]!r} is too small to compute with "
                        f"({name}^2 underflows to 0); give {name} >= 1e-150 N m")
            if not math.isfinite(v[name] / v["k1"]):
                return (f"parameter k1 = {v['k1']!r} is too small for {name} = {v[name]:g}: "
                        f"the twist {name}/k1 overflows; give k1 >= {v[name] / 1e300:.3g} N m/rad")
        if convention == "printed" and not v["Tbd"] > v["Tbs"]:
            return (f"convention printed requires Tbd > Tbs (the paper's printed values), "
                    f"got Tbs={v['Tbs']:g}, Tbd={v['Tbd']:g}")
        if convention == "physical" and not v["Tbs"] > v["Tbd"]:
            return (f"convention physical requires Tbs > Tbd (static friction above dynamic), "
                    f"got Tbs={v['Tbs']:g}, Tbd={v['Tbd']:g}")
        k2_min = softening_limit(v["k1"], v["Tbs"])
        if v["k2"] < k2_min:
            return (f"parameter k2 = {v['k2']!r} admits no release point: the softening spring "
                    f"torque k1*phi + k2*phi^3 never reaches Tbs = {v['Tbs']:g} N m "
                    f"(it peaks at {peak_torque(v['k1'], v['k2']):.6g} N m); with k1 = {v['k1']:g}, "
                    f"Tbs = {v['Tbs']:g} the allowed range is k2 >= {k2_min:.6g} N m/rad^3")
        return None

    m.add_constraint(check)

    def fixed_point(v: Mapping[str, float]) -> np.ndarray:
        torque = v["Tbd"] - s * v["c1"] * v["Omega2"]
        if v["k2"] == 0:
            return np.array([torque / v["k1"], v["Omega2"]])
        return np.array([_root_near_linear(torque, v["k1"], v["k2"]), v["Omega2"]])

    def release(v: Mapping[str, float]) -> np.ndarray:
        return np.array([_twist(v["Tbs"], v, "release point", "stick-slip cycle"), 0.0])

    def tangency(v: Mapping[str, float]) -> np.ndarray:
        return np.array([_twist(v["Tbd"], v, "grazing point", "unstable cycle"), 0.0])

    m.add_object(FixedPointObject("fixed-point", "slip", fixed_point))
    m.add_object(CycleObject("stick-slip", ("slip", "stick"), release))
    m.add_object(GrazingObject("unstable", "slip", start="stick", end="stick", limit="release",
                               limit_label="fold", guess=tangency))
    return m.with_values(**values)


def model(convention: str | None = None, **values: float) -> HybridModel:
    """The registry's entry point (``contin.models.factory``): :func:`pendulum`, convention
    ``printed`` unless given."""
    return pendulum("printed" if convention is None else convention, **values)
