"""Forced linear oscillator with a rigid stop (the impact example of COCO's hybrid toolbox).

Per unit mass, with the forcing phase as a third state::

    x1' = x2,   x2' = A cos(x3) - c x2 - k x1,   x3' = w          (one mode, ``free``)

Two surfaces leave the mode ``free`` (both back into ``free``):

``impact``  ``x1 = d`` reached with ``x1`` increasing; reset ``x2 -> -e x2`` (Newton's
            restitution law).  Its tangency label is ``"grazing"``: an orbit that touches
            the stop with zero velocity.
``phase``   ``x3 = pi`` reached with ``x3`` increasing; reset ``x3 -> x3 - 2 pi`` (the forcing
            phase lives in ``[-pi, pi)``).  Not a physical event: it closes a forced orbit
            after one forcing period.

Objects:

``one-impact``     one impact per forcing period: segments ``free -> impact``, ``free -> phase``
                   (the orbit starts just after the phase reset, at ``x3 = -pi``);
``non-impacting``  the linear forced response ``x1 = a cos(x3 - theta)``, one segment
                   ``free -> phase``; the stop is watched, and where the orbit's largest ``x1``
                   touches ``d`` the branch ends with the label ``"grazing"``.

Both meet at the grazing orbit.  In closed form the non-impacting orbit has amplitude
``a = A / sqrt((k - w^2)^2 + (c w)^2)`` and phase lag ``theta = atan2(c w, k - w^2)``; it
grazes where ``a = d``: ``A_g(w) = d sqrt((k - w^2)^2 + (c w)^2)`` (``A_g = 0.1`` at the
defaults).
"""
from __future__ import annotations

import math
from typing import Mapping

import casadi as ca
import numpy as np

from contin import CycleObject, HybridModel, NoSolution, Parameter, ParameterError

CONVENTIONS: tuple[str, ...] = ()

PARAMETERS = [
    Parameter("k", 1.0, "1/s^2", 0.0, 1e6, low_open=True, description="stiffness per unit mass"),
    Parameter("c", 0.1, "1/s", 0.0, 1e3, description="viscous damping per unit mass"),
    Parameter("A", 1.0, "m/s^2", 0.0, math.inf, description="forcing amplitude per unit mass"),
    Parameter("w", 1.0, "rad/s", 0.0, 1e3, low_open=True, description="forcing frequency"),
    Parameter("d", 1.0, "m", 0.0, 1e6, low_open=True, description="position of the stop"),
    Parameter("e", 0.8, "", 0.0, 1.0, description="coefficient of restitution"),
]


def expm(a):
    """scipy's matrix exponential, imported on first use (building the model needs no scipy)."""
    from scipy.linalg import expm as _expm
    return _expm(a)


def brentq(*args, **kw):
    """scipy's brentq, imported on first use."""
    from scipy.optimize import brentq as _brentq
    return _brentq(*args, **kw)


def linear_response(v: Mapping[str, float]) -> tuple[float, float]:
    """Amplitude ``a`` (m) and phase lag ``theta`` (rad) of the steady forced response
    ``x1 = a cos(x3 - theta)`` of ``x1'' + c x1' + k x1 = A cos(x3)``, ``x3' = w``."""
    k, c, A, w = v["k"], v["c"], v["A"], v["w"]
    return A / math.hypot(k - w * w, c * w), math.atan2(c * w, k - w * w)


def grazing_amplitude(v: Mapping[str, float]) -> float:
    """Forcing amplitude ``A_g = d sqrt((k - w^2)^2 + (c w)^2)`` at which the linear response
    touches the stop."""
    return v["d"] * math.hypot(v["k"] - v["w"] ** 2, v["c"] * v["w"])


def _steady(v: Mapping[str, float], x3: float) -> np.ndarray:
    """The linear steady state (x1, x2) at forcing phase ``x3``."""
    a, th = linear_response(v)
    return np.array([a * math.cos(x3 - th), -a * v["w"] * math.sin(x3 - th)])


def non_impacting_start(v: Mapping[str, float]) -> np.ndarray:
    """State of the non-impacting orbit at ``x3 = -pi`` (closed form)."""
    return np.concatenate([_steady(v, -math.pi), [-math.pi]])


def one_impact_start(v: Mapping[str, float]) -> np.ndarray:
    """State at ``x3 = -pi`` of a one-impact orbit of period ``2 pi / w``, from the exact
    solution of the linear flight between impacts.

    Between impacts ``x = x_p + y`` with the steady response ``x_p`` and ``y`` free:
    ``y(t) = exp(L t) y(0)``, ``L = [[0, 1], [-k, -c]]``.  An impact at phase ``psi`` with
    impact velocity ``u > 0`` leaves ``(d, -e u)`` and, one period ``T = 2 pi / w`` later,
    must arrive at ``(d, u)``; with ``b = (d, 0) - x_p(psi)`` that is
    ``(M - I) b = u (e1 + e M e1)`` (``M = exp(L T)``, ``e1 = (0, 1)``): two equations for
    ``(psi, u)``.  The determinant condition is solved for ``psi`` on a grid plus
    bracketing; of the solutions with ``u > 0`` whose flight stays at ``x1 <= d``, the one
    with the largest ``u``.  Raises NoSolution if there is none.
    """
    k, c, w, d, e = v["k"], v["c"], v["w"], v["d"], v["e"]
    L = np.array([[0.0, 1.0], [-k, -c]])
    T = 2 * math.pi / w
    M = expm(L * T)
    e1 = np.array([0.0, 1.0])
    q = e1 + e * M @ e1

    def parts(psi: float) -> tuple[np.ndarray, np.ndarray]:
        b = np.array([d, 0.0]) - _steady(v, psi)
        return (M - np.eye(2)) @ b, b

    def det(psi: float) -> float:
        r, _ = parts(psi)
        return float(r[0] * q[1] - r[1] * q[0])

    grid = np.linspace(-math.pi, math.pi, 721)
    vals = [det(s) for s in grid]
    best = None
    ts = np.linspace(0.0, T, 401)
    Ls = [expm(L * t) for t in ts]
    for a, b_, fa, fb in zip(grid[:-1], grid[1:], vals[:-1], vals[1:]):
        if fa == 0 or fa * fb < 0:
            psi = a if fa == 0 else brentq(det, a, b_, xtol=1e-14)
            r, b = parts(psi)
            u = float(r @ q / (q @ q))
            if not u > 0:
                continue
            y0 = np.array([d, -e * u]) - _steady(v, psi)
            x1 = [(_steady(v, psi + w * t) + Lt @ y0)[0] for t, Lt in zip(ts, Ls)]
            if max(x1[1:-1]) > d * (1 + 1e-9):
                continue
            if best is None or u > best[1]:
                best = (psi, u, y0)
    if best is None:
        raise NoSolution(f"no one-impact orbit of period 2 pi / w at "
                         + ", ".join(f"{n}={v[n]:g}" for n in ("k", "c", "A", "w", "d", "e")))
    psi, u, y0 = best
    tau = (math.pi - psi) / w                       # from the impact to x3 = pi (= -pi after reset)
    x12 = _steady(v, math.pi) + expm(L * tau) @ y0
    return np.array([x12[0], x12[1], -math.pi])


def model(convention: str | None = None, **values: float) -> HybridModel:
    """The impact oscillator as a :class:`contin.HybridModel` (base values overridden by
    ``values``, e.g. ``A=0.2``).  It has no sign conventions: ``convention`` must be None."""
    if convention is not None:
        raise ParameterError(f"parameter convention: model impact has no conventions, "
                             f"got {convention!r} (allowed: none)")
    m = HybridModel("impact", ["x1", "x2", "x3"], PARAMETERS)
    x1, x2, x3 = m.x[0], m.x[1], m.x[2]
    k, c, A, w, d, e = (m.p[n] for n in ("k", "c", "A", "w", "d", "e"))
    m.add_mode("free", [x2, A * ca.cos(x3) - c * x2 - k * x1, w])
    m.add_surface("impact", x1 - d, direction=+1, tangency_label="grazing",
                  description="the mass reaches the stop")
    m.add_surface("phase", x3 - math.pi, direction=+1, tangency_label="phase-tangency",
                  description="the forcing phase completes a period")
    m.add_transition("free", "impact", "free", reset=[x1, -e * x2, x3])
    m.add_transition("free", "phase", "free", reset=[x1, x2, x3 - 2 * math.pi])
    m.add_observable("position", x1, "m")
    m.add_observable("velocity", x2, "m/s")
    # detect: the one-impact orbit's multipliers are tested along its branches (it
    # period-doubles, e.g. at A = 0.5, c = 0.05, w = 0.98118934537)
    m.add_object(CycleObject("one-impact", segments=[("free", "impact"), ("free", "phase")],
                             guess=one_impact_start, detect=True))
    m.add_object(CycleObject("non-impacting", segments=[("free", "phase")],
                             guess=non_impacting_start))
    return m.with_values(**values)
