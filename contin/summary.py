"""Orbit summaries: extrema of observables from dense samples.

Between two samples the observable is the cubic Hermite interpolant of its
values and time derivatives (both exact at the samples), so an extremum is
located to O(h^4) without further integration.
"""
from __future__ import annotations

import numpy as np


def hermite_extrema(t: np.ndarray, g: np.ndarray, gd: np.ndarray) -> tuple[float, float]:
    """Max and min over ``[t[0], t[-1]]`` of the Hermite interpolant of ``(t, g, g')``."""
    best_hi = float(np.max(g))
    best_lo = float(np.min(g))
    h = np.diff(t)
    ok = h > 0
    if not np.any(ok):
        return best_hi, best_lo
    g0, g1, d0, d1, h = g[:-1][ok], g[1:][ok], gd[:-1][ok] , gd[1:][ok], h[ok]
    # g(s) on s in [0, 1]: Hermite basis; g'(s) = a s^2 + b s + c
    m0, m1 = d0 * h, d1 * h
    a = 6 * g0 + 3 * m0 - 6 * g1 + 3 * m1
    b = -6 * g0 - 4 * m0 + 6 * g1 - 2 * m1
    c = m0
    cand = []
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        disc = b * b - 4 * a * c
        sq = np.sqrt(np.where(disc >= 0, disc, np.nan))
        for s in ((-b + sq) / (2 * a), (-b - sq) / (2 * a), np.where(a == 0, -c / b, np.nan)):
            cand.append(s)
    for s in cand:
        with np.errstate(invalid="ignore"):
            sel = np.isfinite(s) & (s > 0) & (s < 1)
            sel = sel & np.isfinite(a) & np.isfinite(b)
        if not np.any(sel):
            continue
        ss = s[sel]
        h00 = 2 * ss**3 - 3 * ss**2 + 1
        h10 = ss**3 - 2 * ss**2 + ss
        h01 = -2 * ss**3 + 3 * ss**2
        h11 = ss**3 - ss**2
        val = h00 * g0[sel] + h10 * m0[sel] + h01 * g1[sel] + h11 * m1[sel]
        best_hi = max(best_hi, float(np.max(val)))
        best_lo = min(best_lo, float(np.min(val)))
    return best_hi, best_lo
