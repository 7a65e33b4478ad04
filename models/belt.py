"""Mass on a moving belt: spring, Coulomb friction (static Fs > dynamic Fd), slip both ways, stick.

A mass ``m`` (position ``x``, velocity ``u``) is tied to a wall by a spring ``k`` and lies on a
belt that moves at speed ``v > 0``; an optional dashpot ``c`` acts on the absolute velocity.
Friction is Coulomb's: ``Fd`` while the mass slips on the belt, anything up to ``Fs`` while it
sticks.  Three modes::

    slip_neg  (u < v, the belt drags the mass forward)   m u' = -k x - c u + Fd,  x' = u
    slip_pos  (u > v, the mass runs ahead of the belt)   m u' = -k x - c u - Fd,  x' = u
    stick     (u = v)                                    x' = v,  u' = 0

``stick`` holds while the friction needed to hold the mass, ``|k x + c v|``, is at most
``Fs`` (declared with ``holds``).  Surfaces (guard ``u - v`` split by ``where``):

``lock_up``      slip_neg reaches belt speed where ``|k x + c v| <= Fs``: -> stick;
``cross_up``     slip_neg reaches belt speed where ``|k x + c v| > Fs``: -> slip_pos;
``lock_down``    slip_pos falls to belt speed where ``|k x + c v| <= Fs``: -> stick;
``cross_down``   slip_pos falls to belt speed where ``|k x + c v| > Fs``: -> slip_neg;
``release_back`` in stick ``k x + c v`` rises to ``Fs``: the spring pulls the mass back, -> slip_neg;
``release_fwd``  in stick ``k x + c v`` falls to ``-Fs``: -> slip_pos (reached only if the
                 mass sticks on the far side of the wall; with ``v > 0`` it never does).

A slip arc that touches belt speed tangentially is labelled ``"fold"`` (the stick-slip cycle
ends there); a stick that fails inside the mode ``"sliding"``.

Objects: ``stick-slip`` (segments ``slip_neg -> lock_up``, ``stick -> release_back``; it starts
at the release point ``k x = Fs - c v``, ``u = v``) and ``steady-slip`` (the mass at rest,
``x = Fd / k``, with the belt sliding under it).

No periodic orbit crosses into reverse slip (a slip arc from the release ends at
``k x = 2 Fd - Fs >= -Fs`` and sticks; a double slip loses ``4 Fd / k`` of amplitude), so no
such object is declared; the ``cross_*`` surfaces serve transients and are watched.

Undamped closed form (``c = 0``, ``omega = sqrt(k/m)``, ``D = (Fs - Fd)/k``): during slip
``x = Fd/k + D cos(omega t) + (v/omega) sin(omega t)``; the mass is back at belt speed after
``t_slip = (pi + 2 atan2(v/omega, D)) / omega`` at ``x = (2 Fd - Fs)/k`` (where it sticks,
since ``|2 Fd - Fs| <= Fs``), then rides the belt to ``x = Fs/k``:
``t_stick = 2 (Fs - Fd) / (k v)``.
"""
from __future__ import annotations

import math
from typing import Mapping

import casadi as ca
import numpy as np

from contin import CycleObject, FixedPointObject, HybridModel, Parameter, ParameterError

CONVENTIONS: tuple[str, ...] = ()

PARAMETERS = [
    Parameter("m", 1.0, "kg", 0.0, 1e6, low_open=True, description="mass"),
    Parameter("k", 1.0, "N/m", 0.0, 1e6, low_open=True, description="spring stiffness"),
    Parameter("c", 0.0, "N s/m", 0.0, 1e6, description="viscous damping on the absolute velocity"),
    Parameter("v", 0.5, "m/s", 0.0, 1e3, low_open=True, description="belt speed"),
    Parameter("Fs", 1.0, "N", 0.0, 1e6, low_open=True, description="static friction force"),
    Parameter("Fd", 0.5, "N", 0.0, 1e6, low_open=True, description="dynamic friction force"),
]


def slip_time(v: Mapping[str, float]) -> float:
    """Undamped (``c = 0``) duration of the slip arc from release to belt speed (s)."""
    om = math.sqrt(v["k"] / v["m"])
    return (math.pi + 2.0 * math.atan2(v["v"] / om, (v["Fs"] - v["Fd"]) / v["k"])) / om


def stick_time(v: Mapping[str, float]) -> float:
    """Undamped (``c = 0``) duration of the stick phase (s)."""
    return 2.0 * (v["Fs"] - v["Fd"]) / (v["k"] * v["v"])


def model(convention: str | None = None, **values: float) -> HybridModel:
    """The mass on the belt as a :class:`contin.HybridModel` (base values overridden by
    ``values``, e.g. ``v=1.2``).  It has no sign conventions: ``convention`` must be None."""
    if convention is not None:
        raise ParameterError(f"parameter convention: model belt has no conventions, "
                             f"got {convention!r} (allowed: none)")
    mdl = HybridModel("belt", ["x", "u"], PARAMETERS)
    x, u = mdl.x[0], mdl.x[1]
    m, k, c, v, Fs, Fd = (mdl.p[n] for n in ("m", "k", "c", "v", "Fs", "Fd"))
    hold = k * x + c * v                     # friction needed to hold the mass on the belt
    sliding = Fs - ca.fabs(hold)             # >= 0 where static friction can hold it
    mdl.add_mode("slip_neg", [u, (-k * x - c * u + Fd) / m])
    mdl.add_mode("slip_pos", [u, (-k * x - c * u - Fd) / m])
    mdl.add_mode("stick", [v + 0 * x, 0 * u], holds={"sliding": sliding})
    mdl.add_surface("lock_up", u - v, direction=+1, tangency_label="fold", where=sliding,
                    description="belt speed reached from below, static friction holds")
    mdl.add_surface("cross_up", u - v, direction=+1, tangency_label="reverse-tangency",
                    where=-sliding,
                    description="belt speed reached from below, static friction cannot hold")
    mdl.add_surface("lock_down", u - v, direction=-1, tangency_label="fold", where=sliding,
                    description="belt speed reached from above, static friction holds")
    mdl.add_surface("cross_down", u - v, direction=-1, tangency_label="reverse-tangency",
                    where=-sliding,
                    description="belt speed reached from above, static friction cannot hold")
    mdl.add_surface("release_back", hold - Fs, direction=+1, tangency_label="no-release",
                    description="spring force has risen to the static friction")
    mdl.add_surface("release_fwd", hold + Fs, direction=-1, tangency_label="no-release",
                    description="spring force has fallen to minus the static friction")
    stuck = [x, v + 0 * u]                   # on locking the mass moves exactly with the belt
    mdl.add_transition("slip_neg", "lock_up", "stick", reset=stuck)
    mdl.add_transition("slip_neg", "cross_up", "slip_pos")
    mdl.add_transition("slip_pos", "lock_down", "stick", reset=stuck)
    mdl.add_transition("slip_pos", "cross_down", "slip_neg")
    mdl.add_transition("stick", "release_back", "slip_neg")
    mdl.add_transition("stick", "release_fwd", "slip_pos")
    mdl.add_observable("position", x, "m")
    mdl.add_observable("velocity", u, "m/s")
    mdl.add_observable("spring_force", k * x, "N")

    def check(vals: Mapping[str, float]) -> str | None:
        if not vals["Fs"] > vals["Fd"]:
            return (f"parameter Fs = {vals['Fs']:g} must exceed Fd = {vals['Fd']:g} "
                    f"(static friction above dynamic)")
        return None

    mdl.add_constraint(check)

    def release(vals: Mapping[str, float]) -> np.ndarray:
        return np.array([(vals["Fs"] - vals["c"] * vals["v"]) / vals["k"], vals["v"]])

    def at_rest(vals: Mapping[str, float]) -> np.ndarray:
        return np.array([vals["Fd"] / vals["k"], 0.0])

    mdl.add_object(CycleObject("stick-slip", segments=[("slip_neg", "lock_up"),
                                                       ("stick", "release_back")], guess=release))
    mdl.add_object(FixedPointObject("steady-slip", "slip_neg", at_rest))
    return mdl.with_values(**values)
