"""The drill-string pendulum with a smooth, velocity-weakening friction law (one smooth mode).

The pendulum of :mod:`contin.models.drillstring` with the Coulomb friction (stick and slip
modes) replaced by a regularised law that has a velocity-weakening part:

    Tb(w) = (Tbd + (Tbs - Tbd) exp(-s(w)/vs)) tanh(w/eps),   s(w) = sqrt(w^2 + eps^2),

``s`` a smooth ``|w|``.  For ``w >> eps`` the torque falls from ``Tbs`` (static) at low
speed to ``Tbd`` (dynamic) at speeds well above ``vs``; ``tanh(w/eps)`` replaces the sign
of ``w`` (the stick phase becomes a steep, stiff branch of slow creep).  As ``eps, vs -> 0``
the law tends to Coulomb friction with static ``Tbs`` and dynamic ``Tbd``.

``physical`` (twist-up positive, ``Tbs > Tbd``, defaults 4000, 2000):
    ``psi' = Omega2 - w``,  ``J1 w' = T(psi) - c1 w - Tb(w)``.
``printed`` (the paper's printed convention, ``Tbd > Tbs``, defaults 2000, 4000):
    ``phi' = w - Omega2``,  ``J1 w' = Tbs + Tbd - Tb(w) - c1 w - T(phi)`` with
    ``Tb(w) = (Tbs + (Tbd - Tbs) exp(-s(w)/vs)) tanh(w/eps)``.  For ``k2 = 0`` this is the
    mirror image ``phi = (Tbs + Tbd)/k1 - psi`` of the physical model with the values of
    ``Tbs`` and ``Tbd`` exchanged -- exactly the relation between the two conventions of
    the Coulomb model (whose printed slip torque is ``+Tbd``, the limit of
    ``Tbs + Tbd - Tb(w)`` for ``w >> vs``).

``T(phi) = k1 phi + k2 phi^3``.  One mode, ``slip``.

Steady drilling (object ``fixed-point``): ``w = Omega2`` and ``T = c1 Omega2 + Tb(Omega2)``
(physical) or ``T = Tbs + Tbd - Tb(Omega2) - c1 Omega2`` (printed).  Linearisation (both
conventions): ``trace = -(c1 + Tb'(Omega2))/J1``, ``det = T'/J1 > 0`` for a stiffening or
linear spring; so the fixed point loses stability at a **Hopf point** where
``c1 + Tb'(Omega2) = 0`` (the friction law's negative slope balances the damping), with
frequency ``sqrt(T'/J1)``.  For ``w >> eps``, ``Tb'(w) ~ -(Tbs - Tbd)/vs exp(-w/vs)``: the Hopf
point is near ``Omega2 = vs ln((Tbs - Tbd)/(c1 vs))`` (physical values).

The periodic orbit (object ``oscillation``, declared once the engine has Poincare
sections): one segment of ``slip`` from the section ``w = Omega2`` (bit speed rising
through the table speed, ``direction=+1``) back to it.  Object ``oscillation-creep``: the same
orbit as three segments, its creep phase (bit speed below ``CREEP * eps``, the smooth law's
stick) one of them, between the sections ``creep_in`` (``w = CREEP eps`` falling) and
``creep_out`` (rising).  The steep boundary layers where the bit enters and leaves the creep
then sit at segment ends, where the segments' step meshes keep them as the parameters move:
the object for small ``eps`` (``docs/smooth-friction.md``; multipliers tested, so its fold of
cycles is detected).  It exists while the orbit's slowest bit speed is below ``CREEP * eps``
(on the unstable cycle, past the fold of cycles, the creep segment vanishes).
"""
from __future__ import annotations

import math
from typing import Mapping

import casadi as ca
import numpy as np

from contin import FixedPointObject, HybridModel, NoSolution, Parameter, ParameterError

CONVENTIONS = ("physical", "printed")
#: the creep phase of ``oscillation-creep``: bit speed below CREEP * eps
CREEP = 3.0


def _parameters(convention: str) -> list[Parameter]:
    tbs, tbd = (4000.0, 2000.0) if convention == "physical" else (2000.0, 4000.0)
    return [
        Parameter("J1", 374.0, "kg m^2", 0.0, 1e6, low_open=True,
                  description="equivalent inertia of string and bit"),
        Parameter("c1", 42.0, "N m s", 0.0, 1e5, low_open=True,
                  description="viscous damping on the absolute bit speed"),
        Parameter("k1", 473.0, "N m", 0.0, 1e6, low_open=True,
                  description="linear torsional stiffness"),
        Parameter("k2", 0.0, "N m", 0.0, 1e4,
                  description="cubic stiffness coefficient (hardening only: the Hopf analysis "
                              "assumes T' > 0)"),
        Parameter("Omega2", 4.6, "rad/s", 0.0, 1e3, low_open=True,
                  description="rotary-table speed"),
        Parameter("Tbs", tbs, "N m", 0.0, 1e7, low_open=True, description="static friction torque"),
        Parameter("Tbd", tbd, "N m", 0.0, 1e7, low_open=True, description="dynamic friction torque"),
        Parameter("vs", 1.0, "rad/s", 0.0, 1e3, low_open=True,
                  description="velocity scale of the weakening part"),
        Parameter("eps", 0.05, "rad/s", 0.0, 10.0, low_open=True,
                  description="regularisation width of sign(w) (and of |w|)"),
    ]


def friction(w, v: Mapping, convention: str = "physical"):
    """The regularised friction torque ``Tb(w)`` (N m): numpy or CasADi ``w``; ``v`` holds
    ``Tbs, Tbd, vs, eps`` (numbers or symbols)."""
    lib = ca if isinstance(w, (ca.SX, ca.MX)) else np
    hi, lo = (v["Tbs"], v["Tbd"]) if convention == "physical" else (v["Tbd"], v["Tbs"])
    s = lib.sqrt(w ** 2 + v["eps"] ** 2)
    return (lo + (hi - lo) * lib.exp(-s / v["vs"])) * lib.tanh(w / v["eps"])


def _twist(torque: float, k1: float, k2: float) -> float:
    """The real root of ``k1 phi + k2 phi^3 = torque`` (unique for ``k1 > 0, k2 >= 0``)."""
    if k2 == 0:
        return torque / k1
    roots = np.roots([k2, 0.0, k1, -torque])
    real = [r.real for r in roots if abs(r.imag) <= 1e-9 * (1 + abs(r))]
    if not real:                               # pragma: no cover - a real cubic has one
        raise NoSolution("no steady drilling: the spring law has no real root")
    return min(real, key=lambda r: abs(r - torque / k1))


def pendulum(convention: str = "physical", **values: float) -> HybridModel:
    """The smooth-friction drill-string as a :class:`contin.HybridModel`.

    Parameters
    ----------
    convention : {"physical", "printed"}
        Sign convention (see the module docstring).
    **values : float
        Base values overriding the defaults, e.g. ``vs=0.5``.
    """
    if convention not in CONVENTIONS:
        raise ParameterError(f"convention must be one of {', '.join(CONVENTIONS)}, got {convention!r}")
    m = HybridModel("drillstring-smooth", ["phi", "w"], _parameters(convention), variant=convention)
    phi, w = m.x[0], m.x[1]
    J1, c1, k1, k2, Om = (m.p[n] for n in ("J1", "c1", "k1", "k2", "Omega2"))
    T = k1 * phi + k2 * phi ** 3
    Tb = friction(w, m.p, convention)
    if convention == "physical":
        m.add_mode("slip", [Om - w, (T - c1 * w - Tb) / J1])
    else:
        m.add_mode("slip", [w - Om, (m.p["Tbs"] + m.p["Tbd"] - Tb - c1 * w - T) / J1])
    m.add_observable("bit_speed", w, "rad/s")
    m.add_observable("twist", phi, "rad")
    m.add_observable("torque", T, "N m")

    def check(v: Mapping[str, float]) -> str | None:
        if convention == "physical" and not v["Tbs"] > v["Tbd"]:
            return (f"convention physical requires Tbs > Tbd (velocity weakening), "
                    f"got Tbs={v['Tbs']:g}, Tbd={v['Tbd']:g}")
        if convention == "printed" and not v["Tbd"] > v["Tbs"]:
            return (f"convention printed requires Tbd > Tbs (the paper's printed values), "
                    f"got Tbs={v['Tbs']:g}, Tbd={v['Tbd']:g}")
        return None

    m.add_constraint(check)

    def fixed_point(v: Mapping[str, float]) -> np.ndarray:
        om = v["Omega2"]
        tb = float(friction(om, v, convention))
        torque = v["c1"] * om + tb if convention == "physical" else \
            v["Tbs"] + v["Tbd"] - tb - v["c1"] * om
        return np.array([_twist(torque, v["k1"], v["k2"]), om])

    m.add_object(FixedPointObject("fixed-point", "slip", fixed_point))
    if hasattr(m, "add_section"):          # the engine of the model-language issue
        from contin import CycleObject
        m.add_section("section", w - Om, +1)

        def on_section(v: Mapping[str, float]) -> np.ndarray:
            # the large (stick-slip-like) oscillation crosses w = Omega2 upwards at its
            # twist extremum.  Estimate from the Coulomb model, linear spring, no damping
            # of the oscillation: after release (T = static torque, w = 0) the twist
            # oscillates about psi* = (dynamic + c1 Omega2)/k1 with frequency
            # nu = sqrt(k1/J1), so at w = Omega2 it is psi* + sqrt(A^2 + (Omega2/nu)^2),
            # A = (static - dynamic - c1 Omega2)/k1 (physical; printed: the mirror image)
            om, k1 = v["Omega2"], v["k1"]
            static, dynamic = (v["Tbs"], v["Tbd"]) if convention == "physical" else (v["Tbd"], v["Tbs"])
            reach = math.hypot((static - dynamic - v["c1"] * om) / k1, om / math.sqrt(k1 / v["J1"]))
            if convention == "physical":
                return np.array([(dynamic + v["c1"] * om) / k1 + reach, om])
            return np.array([(static - v["c1"] * om) / k1 - reach, om])

        m.add_object(CycleObject("oscillation", segments=[("slip", "section")], guess=on_section))
        # the same orbit with its creep phase (bit speed below CREEP * eps, the smooth
        # law's stick) as a segment of its own: the steep boundary layers where the bit
        # enters and leaves the creep then sit at segment ends, where a segment's step mesh
        # keeps them as the parameters move (for small eps; see docs/smooth-friction.md)
        m.add_section("creep_in", w - CREEP * m.p["eps"], -1)
        m.add_section("creep_out", w - CREEP * m.p["eps"], +1)
        m.add_object(CycleObject("oscillation-creep", segments=[
            ("slip", "creep_in"), ("slip", "creep_out"), ("slip", "section")], guess=on_section,
            detect=True))
    return m.with_values(**values)


def model(convention: str | None = None, **values: float) -> HybridModel:
    """The built-in registry's entry point: :func:`pendulum` (``physical`` by default)."""
    return pendulum(convention or "physical", **values)
