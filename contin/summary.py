"""Orbit summaries: extrema of observables from dense samples.

Between two samples the observable is the cubic Hermite interpolant of its
values and time derivatives (both exact at the samples), so an extremum is
located to O(h^4) without further integration.  Everything is vectorised:
the last axis is time, the others (observables, points) are batched.
"""
from __future__ import annotations

import numpy as np


#: Intervals up to which :func:`hermite_extrema` evaluates every interval's critical points
#: (beyond, only those of the intervals where the rate changes sign).
SMALL = 4096


def hermite_extrema(t: np.ndarray, g: np.ndarray, gd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Max and min over the last axis of the Hermite interpolant of ``(t, g, g')``.

    ``t``, ``g`` and ``gd`` broadcast together; the last axis holds the samples.
    """
    t, g, gd = (np.asarray(a, float) for a in (t, g, gd))
    if not t.shape == g.shape == gd.shape:
        t, g, gd = np.broadcast_arrays(t, g, gd)
    hi = g.max(axis=-1)
    lo = g.min(axis=-1)
    if g.shape[-1] < 2:
        return hi, lo
    h = t[..., 1:] - t[..., :-1]
    g0, g1, d0, d1 = g[..., :-1], g[..., 1:], gd[..., :-1], gd[..., 1:]
    # interior extrema lie where the rate changes sign between two samples (not where it
    # is zero at both: the cubic is then monotone between the samples)
    cand = (d0 * d1 <= 0) & (h > 0) & ((d0 != 0) | (d1 != 0))
    if g0.size <= SMALL:
        # few intervals: every one at once (masking costs more than it saves)
        _, ok, val = hermite_critical(g0, g1, d0 * h, d1 * h)
        val = np.where(ok & cand, val, np.nan)
        with np.errstate(invalid="ignore"):
            v_hi = np.fmax.reduce(np.fmax.reduce(val, axis=0), axis=-1)
            v_lo = np.fmin.reduce(np.fmin.reduce(val, axis=0), axis=-1)
        return np.fmax(hi, v_hi), np.fmin(lo, v_lo)
    if not cand.any():
        return hi, lo
    # the critical points of the candidate intervals only, scattered back by the mask
    _, ok, val = hermite_critical(g0[cand], g1[cand], d0[cand] * h[cand], d1[cand] * h[cand])
    full = np.full((3,) + cand.shape, np.nan)
    full[:, cand] = np.where(ok, val, np.nan)
    with np.errstate(invalid="ignore"):
        best_hi = np.fmax.reduce(np.fmax.reduce(full, axis=0), axis=-1)
        best_lo = np.fmin.reduce(np.fmin.reduce(full, axis=0), axis=-1)
    return np.fmax(hi, best_hi), np.fmin(lo, best_lo)


def hermite_critical(g0: np.ndarray, g1: np.ndarray, m0: np.ndarray,
                     m1: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Critical points of the cubic Hermite interpolant on intervals (end values ``g0``,
    ``g1``, slopes times the interval length ``m0``, ``m1``): the three candidate roots
    ``r`` of its derivative in the unit interval (stacked on a new first axis), which of
    them lie strictly inside ``(0, 1)``, and the interpolant's values there."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        # g(s), s in [0, 1], in the Hermite basis; g'(s) = a s^2 + b s + c
        a = 6 * g0 + 3 * m0 - 6 * g1 + 3 * m1
        b = -6 * g0 - 4 * m0 + 6 * g1 - 2 * m1
        c = m0
        disc = b * b - 4 * a * c
        sq = np.sqrt(np.where(disc >= 0, disc, np.nan))
        r = np.stack(np.broadcast_arrays((-b + sq) / (2 * a), (-b - sq) / (2 * a),
                                         np.where(a == 0, -c / b, np.nan)))
        ok = np.isfinite(r) & (r > 1e-9) & (r < 1 - 1e-9)
        r = np.where(ok, r, 0.5)
        v = ((2 * r**3 - 3 * r**2 + 1) * g0 + (r**3 - 2 * r**2 + r) * m0
             + (-2 * r**3 + 3 * r**2) * g1 + (r**3 - r**2) * m1)
    return r, ok, v
