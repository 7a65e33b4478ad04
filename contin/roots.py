"""One bracketing root finder for the engine (event times in simulations, special points
along a continuation step)."""
from __future__ import annotations

from typing import Callable

from .errors import ConvergenceError


def illinois(fun: Callable[[float], float], a: float, b: float, fa: float, fb: float,
             xtol: float, ftol: float = 0.0, max_iter: int = 200, strict: bool = False) -> float:
    """A zero of ``fun`` in ``[a, b]`` (``fa``, ``fb`` of opposite signs or one zero) by the
    Illinois variant of regula falsi, bisecting where it stalls (every eighth step): done
    where ``|fun| <= ftol`` or the bracket is shorter than ``xtol``.  After ``max_iter``
    steps the bracket's midpoint, or with ``strict`` a ConvergenceError."""
    if fa == 0:
        return a
    if fb == 0:
        return b
    side = 0
    for it in range(max_iter):
        c = b - fb * (b - a) / (fb - fa)
        if not a < c < b and not b < c < a or it % 8 == 7:
            c = 0.5 * (a + b)
        fc = fun(c)
        if abs(fc) <= ftol or abs(b - a) <= xtol:
            return c
        if (fc > 0) == (fb > 0):
            b, fb = c, fc
            if side == -1:
                fa *= 0.5
            side = -1
        else:
            a, fa = c, fc
            if side == 1:
                fb *= 0.5
            side = 1
        if abs(b - a) <= xtol:
            return 0.5 * (a + b) if fa and fb else (a if fa == 0 else b)
    if strict:
        raise ConvergenceError(f"regula falsi did not converge in {max_iter} steps")
    return 0.5 * (a + b)


def newton_bracketed(fun: Callable[[float], tuple[float, float]], a: float, b: float,
                     fa: float, fb: float, xtol: float, max_iter: int = 100,
                     dfb: float | None = None) -> float:
    """A zero of ``fun`` in ``[a, b]`` (``fa``, ``fb`` of opposite signs or one zero), where
    ``fun(x)`` returns the value and its derivative: Newton's method kept inside the
    bracket, bisecting where a Newton step would leave it or would not halve the bracket's
    uncertainty; done where a step is shorter than ``xtol`` (the zero then lies within
    about ``xtol`` squared of it, on a simple root) or the bracket is.  ``dfb``: the
    derivative at ``b`` if known (the first step starts there, no evaluation).  After
    ``max_iter`` steps the bracket's midpoint."""
    if fa == 0:
        return a
    if fb == 0:
        return b
    if dfb is not None:
        x, fx, dfx = b, fb, dfb
    else:
        x = a if abs(fa) < abs(fb) else b
        fx, dfx = fun(x)
    if a > b:
        a, b, fa, fb = b, a, fb, fa
    prev = b - a
    for _ in range(max_iter):
        if fx == 0:
            return x
        if (fx > 0) == (fa > 0):
            a, fa = x, fx
        else:
            b, fb = x, fx
        step = fx / dfx if dfx != 0 else float("inf")
        nx = x - step
        if abs(step) <= xtol and a <= nx <= b:
            return nx               # a Newton step below the tolerance (or below rounding)
        if not a < nx < b or abs(step) > 0.5 * prev:
            nx = 0.5 * (a + b)              # bisection: Newton would leave the bracket or stall
            step = x - nx
        prev = abs(step)
        x = nx
        if abs(step) <= xtol or b - a <= xtol:
            return x
        fx, dfx = fun(x)
    return 0.5 * (a + b)
