"""Brute-force references for the shipped models' tests (does NOT import contin).

A plain event-driven ``solve_ivp`` (DOP853 or Radau, tolerances 1e-12) that runs one smooth
vector field until the first of several scalar events, written from the models' equations
as stated in their docstrings; the hybrid logic (which event, which reset, which next field)
is in each test.  Plus a Newton solve of a Poincaré map's fixed point and a central-difference
Jacobian, both on maps built from :func:`run_until`.
"""
from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
from scipy.integrate import solve_ivp

RTOL = ATOL = 1e-12


def run_until(rhs: Callable[[np.ndarray], Sequence[float]], y0, events, t_max: float,
              method: str = "DOP853", max_step: float = np.inf):
    """Integrate ``y' = rhs(y)`` from ``y0`` until the first event fires.

    ``events``: a list of ``(g, direction)``; event ``g(y) = 0`` fires when ``g`` crosses zero
    with the sign of its change equal to ``direction`` (+1 increasing, -1 decreasing).
    Returns ``(t, y, k, sol)``: time, state at the event, index of the event that fired and
    the dense solution.  Raises RuntimeError if none fires before ``t_max``.
    """
    fns = []
    for g, direction in events:
        ev = (lambda t, y, g=g: g(y))
        ev.terminal = True
        ev.direction = direction
        fns.append(ev)
    sol = solve_ivp(lambda t, y: rhs(y), (0.0, t_max), np.asarray(y0, float), method=method,
                    rtol=RTOL, atol=ATOL, events=fns, dense_output=True, max_step=max_step)
    hits = [(te[0], k) for k, te in enumerate(sol.t_events) if len(te)]
    if not hits:
        raise RuntimeError(f"no event within t = {t_max} from {y0}")
    t, k = min(hits)
    return t, sol.y_events[k][0].copy(), k, sol


def newton_fixed_point(P: Callable[[np.ndarray], np.ndarray], x0, h: float = 1e-6,
                       tol: float = 1e-12, iterations: int = 20) -> np.ndarray:
    """Fixed point of the map ``P`` by Newton's method with a central-difference Jacobian."""
    x = np.asarray(x0, float).copy()
    for _ in range(iterations):
        r = P(x) - x
        if np.max(np.abs(r)) < tol * (1 + np.max(np.abs(x))):
            return x
        J = jacobian(P, x, h) - np.eye(len(x))
        x = x - np.linalg.solve(J, r)
    raise RuntimeError(f"Newton on the Poincaré map did not converge (residual {np.max(np.abs(r)):.3g})")


def jacobian(P: Callable[[np.ndarray], np.ndarray], x, h: float) -> np.ndarray:
    """Central-difference Jacobian of ``P`` at ``x`` (step ``h`` times ``1 + |x_j|``)."""
    x = np.asarray(x, float)
    cols = []
    for j in range(len(x)):
        dx = np.zeros_like(x)
        dx[j] = h * (1 + abs(x[j]))
        cols.append((np.asarray(P(x + dx)) - np.asarray(P(x - dx))) / (2 * dx[j]))
    return np.array(cols).T
