"""Pseudo-arclength continuation of ``G(y) = 0``, ``G: R^{d} -> R^{d-1}``.

Predictor: the unit tangent (null vector of ``G_y``) in scaled unknowns.
Corrector: Newton's method on ``G(y) = 0`` bordered by the arclength
condition ``t . (y - y_pred) = 0``.  Step size: grows after fast
convergence, shrinks after slow convergence, halves on failure down to the
minimum step.  Steps whose tangent turns by more than ``max_angle``, or whose
corrector lands far from the prediction, are refused as jumps to another
branch.

Special points: after every accepted step the monitors are compared with
the previous point; a sign change is located by Newton's method on ``G``
bordered by the monitor itself (``M_k(y) = 0``), to ``locate_tol``.  This is
where folds are detected and located.  A terminal monitor ends the branch
at its zero, as does a free parameter reaching its bound.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Callable

import numpy as np

from .errors import ConvergenceError
from .options import ContinuationOptions
from .system import System

Border = Callable[[np.ndarray, np.ndarray, np.ndarray], tuple[float, np.ndarray]]


@dataclasses.dataclass
class Event:
    """A located special point: index into the trace's points."""

    index: int
    label: str
    monitor: str
    kind: str
    terminal: bool
    message: str


@dataclasses.dataclass
class Trace:
    """What the algorithm returns: accepted points (rows of ``Y``) and what happened."""

    Y: list[np.ndarray]
    newton_iterations: list[int]
    events: list[Event]
    stop_reason: str
    tangent: np.ndarray | None = None   # scaled unit tangent at the last regular point


def newton(system: System, z: np.ndarray, border: Border, tol: float, max_iter: int):
    """Solve ``[G(z); b(z)] = 0`` from ``z``; ``border(z, M, M_y) -> (value, gradient)``.

    Returns ``(z, iterations, G_y, M)`` with ``G_y`` and the monitors ``M`` from the
    last evaluation (one update before ``z``: off by the order of that update,
    below the tolerance).  Convergence is judged on the scaled
    update.  Raises ConvergenceError.
    """
    s = system.scale
    prev = math.inf
    for it in range(1, max_iter + 1):
        G, J, M, Mj = system.evaluate(z)
        b, bg = border(z, M, Mj)
        A = np.vstack([J, bg])
        r = np.concatenate([G, [b]])
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(r))):
            raise ConvergenceError("non-finite residual")
        try:
            dz = np.linalg.solve(A, -r)
        except np.linalg.LinAlgError:
            raise ConvergenceError("singular Jacobian") from None
        z = z + dz
        step = float(np.max(np.abs(dz / s)))
        bound = tol * (1.0 + float(np.max(np.abs(z / s))))
        # converged: the update is below tolerance, or (Deuflhard's estimate) the error
        # left after it, theta/(1-theta) * |dz| with contraction theta = |dz|/|dz_prev|, is
        theta = step / prev
        if step <= bound or (it > 1 and theta < 0.5 and theta / (1 - theta) * step <= bound):
            return z, it, J, M
        prev = step
    raise ConvergenceError(f"no convergence in {max_iter} iterations")


def tangent(J: np.ndarray, scale: np.ndarray, previous: np.ndarray | None) -> np.ndarray:
    """Unit null vector of ``J`` in scaled unknowns, oriented along ``previous``."""
    Js = J * scale
    try:
        if previous is None:
            t = np.linalg.svd(Js)[2][-1]
        else:
            t = np.linalg.solve(np.vstack([Js, previous]),
                                np.concatenate([np.zeros(J.shape[0]), [1.0]]))
            t /= np.linalg.norm(t)
            if t @ previous < 0:
                t = -t
    except np.linalg.LinAlgError:
        raise ConvergenceError("no tangent (singular bordered Jacobian)") from None
    if not np.all(np.isfinite(t)):
        raise ConvergenceError("no tangent (non-finite)")
    return t


def _fix(k: int, value: float) -> Border:
    def border(z, M, Mj):
        g = np.zeros(z.size)
        g[k] = 1.0
        return z[k] - value, g
    return border


def _monitor(k: int) -> Border:
    return lambda z, M, Mj: (M[k], Mj[k])


def interrupted(exc: BaseException) -> bool:
    """True for Ctrl-C, also when CasADi's Python layer wrapped it in a SystemError."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


def trace(system: System, y0: np.ndarray, direction: float, bounds: list[tuple[float, float]],
          opts: ContinuationOptions, along: np.ndarray | None = None) -> Trace:
    """Follow the branch through ``y0``; see :func:`_trace`.  Ctrl-C ends the branch
    with what was computed so far (stop reason ``"interrupted ..."``)."""
    partial = Trace([y0], [0], [], "interrupted before the first step")
    try:
        return _trace(system, y0, direction, bounds, opts, along, partial)
    except (KeyboardInterrupt, SystemError) as e:
        if not interrupted(e):
            raise
        p = system.params(partial.Y[-1])
        partial.stop_reason = "interrupted at " + ", ".join(
            f"{n}={p[i]:.10g}" for n, i in zip(system.free, system.free_idx))
        return partial


def _trace(system: System, y0: np.ndarray, direction: float, bounds: list[tuple[float, float]],
           opts: ContinuationOptions, along: np.ndarray | None, partial: Trace) -> Trace:
    """Follow the branch through ``y0`` (a solution).

    Parameters
    ----------
    direction : float
        Sign of the initial change of the primary (first free) parameter.
    along : ndarray, optional
        A previous tangent to continue along (overrides ``direction``).
    bounds : list of (low, high)
        For each free parameter; the branch ends where one is reached.
    """
    s = system.scale
    n_u = system.n_u
    k0 = n_u
    G, J, M, _ = system.evaluate(y0)
    t = tangent(J, s, None)
    if along is not None:
        t = t if t @ along >= 0 else -t
    elif t[k0] * direction < 0 or (t[k0] == 0 and direction < 0):
        t = -t
    Y, iters, events = partial.Y, partial.newton_iterations, partial.events
    mons = [M]
    ds = opts.step
    y = y0
    monitors = system.monitors
    while True:
        if len(Y) >= opts.max_points:
            return Trace(Y, iters, events, tangent=t, stop_reason=f"maximum number of points ({opts.max_points}) reached")
        y_pred = y + ds * t * s
        arclength = lambda z, M, Mj, y_pred=y_pred, t=t: (float(t @ ((z - y_pred) / s)), t / s)
        try:
            z, it, Jz, Mz = newton(system, y_pred, arclength, opts.newton_tol, opts.max_newton)
            t_new = tangent(Jz, s, t)
            turn = math.acos(max(-1.0, min(1.0, float(t_new @ t))))
            moved = np.linalg.norm((z - y_pred) / s)
            if turn > opts.max_angle or moved > ds:
                raise ConvergenceError(f"step left the branch (turn {turn:.3g} rad)")
        except ConvergenceError:
            if ds <= opts.min_step:
                p = system.params(y)
                name = system.free[0]
                return Trace(Y, iters, events, tangent=t,
                             stop_reason=f"corrector failed at {name}={p[system.free_idx[0]]:.10g}")
            ds = max(opts.min_step, ds / 2)
            continue
        # special points between y and z, in order along the step
        found = []
        for k, mon in enumerate(monitors):
            a, b = mons[-1][k], Mz[k]
            if a != 0 and np.sign(a) != np.sign(b):
                found.append((a / (a - b), k))
        for j in range(len(bounds)):
            lo, hi = bounds[j]
            v0, v1 = y[n_u + j], z[n_u + j]
            for bd in (lo, hi):
                if (v0 - bd) * (v1 - bd) < 0 or (v1 == bd != v0):
                    found.append(((v0 - bd) / (v0 - v1), -1 - j))
        found.sort()
        for frac, k in found:
            z0 = y + frac * (z - y)
            if k >= 0:
                border = _monitor(k)
            else:
                j = -1 - k
                lo, hi = bounds[j]
                bd = lo if abs(z0[n_u + j] - lo) < abs(z0[n_u + j] - hi) else hi
                border = _fix(n_u + j, bd)
            try:
                zl, itl, _, Ml = newton(system, z0, border, opts.locate_tol, 4 * opts.max_newton)
                # the located point must lie within the step it was found in (not on
                # another zero or another branch)
                along = float(t @ ((zl - y) / s))
                if not (-0.1 * ds <= along <= 1.1 * ds and np.linalg.norm((zl - z0) / s) <= 2 * ds):
                    raise ConvergenceError("located outside the step")
            except ConvergenceError:
                zl, itl = z0, -1  # the interpolated point, reported as such
                Ml = mons[-1] + frac * (Mz - mons[-1])
            Y.append(zl)
            iters.append(itl)
            mons.append(Ml)
            idx = len(Y) - 1
            if k >= 0:
                mon = monitors[k]
                msg = mon.message + ("" if itl >= 0 else " (location did not converge)")
                events.append(Event(idx, mon.label, mon.name, mon.kind, mon.terminal, msg))
                if mon.terminal:
                    p = system.params(zl)
                    return Trace(Y, iters, events, tangent=t, stop_reason=f"{msg} at " + ", ".join(
                        f"{n}={p[i]:.10g}" for n, i in zip(system.free, system.free_idx)))
            else:
                name = system.free[-1 - k]
                events.append(Event(idx, "end", f"bound[{name}]", "bound", True,
                                    f"{name} reached its bound"))
                return Trace(Y, iters, events, tangent=t, stop_reason=f"{name} reached its bound {zl[n_u - 1 - k]:.10g}"
                             + ("" if itl >= 0 else " (location did not converge)"))
        if np.max(np.abs(z / s)) > 1e9:
            return Trace(Y, iters, events, tangent=t, stop_reason="unknowns grow without bound at "
                         + ", ".join(f"{n}={system.params(z)[i]:.10g}"
                                     for n, i in zip(system.free, system.free_idx)))
        bad = system.admissible(z)
        if bad:
            return Trace(Y, iters, events, tangent=t, stop_reason=f"left the admissible parameters: {bad}")
        Y.append(z)
        iters.append(it)
        mons.append(Mz)
        if it <= 3:
            ds = min(opts.max_step, ds * 1.5)
        elif it >= 5:
            ds = max(opts.min_step, ds * 0.6)
        y, t = z, t_new


def solve_at(system: System, y0: np.ndarray,
             opts: ContinuationOptions) -> tuple[np.ndarray, int, np.ndarray]:
    """Newton's method with the free parameters held at their values in ``y0``.
    Returns the solution, the iterations and the monitors (see :func:`newton`)."""
    k = system.n_u
    if system.dim - system.n_eq != 1:
        raise ValueError("solve_at needs exactly one free unknown more than equations")
    z, it, _, M = newton(system, y0, _fix(k, y0[k]), opts.newton_tol, 4 * opts.max_newton)
    return z, it, M

