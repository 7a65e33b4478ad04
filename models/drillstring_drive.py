"""Drill-string with the rotary table's dynamics: table speed, bit speed, twist (2 DOF, 3 states).

The string and the bit are those of the pendulum (:mod:`contin.models.drillstring`, both sign
conventions, spring torque ``T = k1 phi + k2 phi^3``, Coulomb friction ``Tbs``/``Tbd``); the
rotary table is no longer driven at an imposed speed but has inertia ``J2`` and a proportional
speed controller of gain ``km`` towards the reference speed ``Omega_ref``, a viscous loss ``c2``,
and feels the reaction of the string.  With ``s = +1`` (``printed``) or ``s = -1``
(``physical``), states ``phi`` (twist), ``w1`` (bit speed), ``w2`` (table speed)::

    slip   phi' = s (w1 - w2)
           J1 w1' = s (Tbd - T(phi)) - c1 w1
           J2 w2' = km (Omega_ref - w2) - c2 w2 + s T(phi)
    stick  phi' = -s w2,   w1' = 0,   J2 w2' as in slip

``printed``: ``J1 w1' = Tbd - c1 w1 - T``, the table feels ``+T`` (the reaction of the
``-T`` the printed equation applies to the bit); ``physical``: ``J1 w1' = T - c1 w1 - Tbd``,
the table feels ``-T``.  Release from stick where ``T`` has fallen (printed) or risen
(physical) to ``Tbs``, stick where the bit speed falls to zero (tangency: ``"fold"``).  The two
conventions are mirror images of each other only in the limit ``km -> inf`` (the pendulum with
``Omega2 = Omega_ref``); at finite ``km`` they are two different drives.

During stick the table and the twist still move, so the Poincaré map on the release surface is
2-D and its multipliers are non-trivial (the monodromy matrix has the trivial multiplier 1, a
zero one from the stuck bit, and one that the table's dynamics sets).

The drive's defaults (``J2 = 5000 kg m^2``, ``km = 2000 N m s``, ``c2 = 0``) are illustrative,
not taken from a rig: a soft controller (time constant ``J2/km = 2.5 s``, comparable to the
period), so that the table's dynamics shows in the cycle (multiplier about 0.13 at
``Omega_ref = 4.6``, physical).  As ``km`` grows the fold in ``Omega_ref`` tends to the pendulum's
``Omega2* = 5.2262888049`` rad/s (first order in ``1/km``; see ``docs/models.md``).
"""
from __future__ import annotations

import dataclasses
from typing import Mapping

import numpy as np

from contin import CycleObject, FixedPointObject, HybridModel, Parameter, ParameterError

from . import drillstring
from .drillstring import CONVENTIONS, _parameters, _root_near_linear, _twist, spring_torque

__all__ = ["CONVENTIONS", "model"]


def parameters(convention: str) -> list[Parameter]:
    """The pendulum's parameters (its ``Omega2`` renamed ``Omega_ref``) and the drive's."""
    out = []
    for q in _parameters(convention):
        if q.name == "Omega2":
            q = dataclasses.replace(q, name="Omega_ref", description="reference speed of the "
                                    "rotary table's speed controller")
        out.append(q)
    return out + [
        Parameter("J2", 5000.0, "kg m^2", 0.0, 1e7, low_open=True,
                  description="inertia of the rotary table and its drive (illustrative)"),
        Parameter("km", 2000.0, "N m s", 0.0, 1e9, low_open=True,
                  description="gain of the table's speed controller (illustrative)"),
        Parameter("c2", 0.0, "N m s", 0.0, 1e6, description="viscous loss of the table"),
    ]


def model(convention: str | None = None, **values: float) -> HybridModel:
    """The drill-string with its rotary table's dynamics (``convention``: ``"printed"``
    (default) or ``"physical"``; base values overridden by ``values``, e.g. ``km=1e5``)."""
    convention = "printed" if convention is None else convention
    if convention not in CONVENTIONS:
        raise ParameterError(f"parameter convention must be one of {', '.join(CONVENTIONS)}, "
                             f"got {convention!r}")
    s = 1.0 if convention == "printed" else -1.0
    m = HybridModel("drillstring-drive", ["phi", "w1", "w2"], parameters(convention),
                    variant=convention)
    phi, w1, w2 = m.x[0], m.x[1], m.x[2]
    J1, c1, k1, k2, Om, Tbs, Tbd, J2, km, c2 = (
        m.p[n] for n in ("J1", "c1", "k1", "k2", "Omega_ref", "Tbs", "Tbd", "J2", "km", "c2"))
    T = spring_torque(phi, k1, k2)
    table = (km * (Om - w2) - c2 * w2 + s * T) / J2
    m.add_mode("slip", [s * (w1 - w2), (s * (Tbd - T) - c1 * w1) / J1, table])
    m.add_mode("stick", [-s * w2, 0 * w1, table])
    m.add_surface("release", T - Tbs, direction=-1 if convention == "printed" else +1,
                  tangency_label="no-release",
                  description="spring torque has reached the static friction")
    m.add_surface("stick", w1, direction=-1, tangency_label="fold",
                  description="bit speed reaches zero")
    m.add_transition("slip", "stick", "stick")
    m.add_transition("stick", "release", "slip")
    m.add_observable("bit_speed", w1, "rad/s")
    m.add_observable("table_speed", w2, "rad/s")
    m.add_observable("twist", phi, "rad")
    m.add_observable("torque", T, "N m")

    for condition in drillstring.pendulum(convention).constraints:
        m.add_constraint(condition.check)      # Tbs/Tbd order, release point: the pendulum's

    def steady_speed(v: Mapping[str, float]) -> float:
        # bit: s (Tbd - T) = c1 W; table: km (Om - W) - c2 W + s T = 0  =>  s T = s Tbd - c1 W
        return (v["km"] * v["Omega_ref"] + s * v["Tbd"]) / (v["km"] + v["c1"] + v["c2"])

    def fixed_point(v: Mapping[str, float]) -> np.ndarray:
        W = steady_speed(v)
        return np.array([_root_near_linear(v["Tbd"] - s * v["c1"] * W, v["k1"], v["k2"]), W, W])

    def release(v: Mapping[str, float]) -> np.ndarray:
        # the release twist, the bit at rest, the table near its reference speed
        return np.array([_twist(v["Tbs"], v, "release point", "stick-slip cycle"), 0.0,
                         v["Omega_ref"]])

    m.add_object(FixedPointObject("fixed-point", "slip", fixed_point))
    m.add_object(CycleObject("stick-slip", segments=[("slip", "stick"), ("stick", "release")],
                             guess=release))
    return m.with_values(**values)
