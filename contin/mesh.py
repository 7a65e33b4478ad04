"""Non-uniform macro-step meshes: steps placed where a segment's error is.

A segment whose error estimate is concentrated in a few of its steps (the boundary layers of
a steep, regularised friction law, where the bit speed passes through the regularisation
width in milliseconds of a period of seconds) would need the shortest step everywhere with
equal steps.  :func:`equidistributed` turns the per-step error estimates of a plan into a
mesh on which every step carries about the same share of the tolerance (the classical
equidistribution of the local error, e.g. Ascher, Mattheij & Russell, *Numerical Solution
of Boundary Value Problems for ODEs*, 9.1, here for the shooting flow's macro steps).

The model of a step's error is ``e = C h^q`` (``q`` = the estimate's order + 1) with ``C``
constant on each step of the current plan.  For a target ``tau`` per new step the new step
length is ``(tau / C)^(1/q)``, kept between an eighth of the old step and twice it (the
estimate is trusted only that far; the planner repeats if the new plan still misses) and
within a factor of two of its neighbours; ``tau`` is chosen so that the predicted total
is ``target``.  The new mesh is stored as integers (relative step lengths, the shortest
step 16 units), so that a plan is exactly reproducible and prints and parses as text.
"""
from __future__ import annotations

import math

import numpy as np

from .flow import SegmentPlan

#: units of the shortest step of a mesh (relative step lengths are rounded to 1/UNITS)
UNITS = 16
#: how far one re-plan may shorten (REFINE) or lengthen (COARSEN) a step
REFINE, COARSEN = 8.0, 2.0
#: a plan counts as at least as fine as another where its steps are at most 1/SAME as long
SAME = 0.95
#: largest length ratio of neighbouring steps
NEIGHBOUR = 2.0


def _lengths(h: np.ndarray, C: np.ndarray, q: float, tau: float) -> np.ndarray:
    hn = (tau / C) ** (1.0 / q)
    hn = np.clip(hn, h / REFINE, h * COARSEN)
    return _neighbours(hn)


def _neighbours(hn: np.ndarray) -> np.ndarray:
    """``hn`` shortened so that neighbours stay within NEIGHBOUR of each other: the
    forward pass ``hn[j] = min(hn[j], NEIGHBOUR hn[j-1])``, then the backward one.  With
    NEIGHBOUR = 2 each pass is ``min_k 2^|j-k| hn[k]``, a running minimum of ``hn[k] 2^-k``
    (products by powers of two are exact, so the numbers are the loop's), in blocks of
    512 steps (2^-512 stays far from underflow)."""
    if NEIGHBOUR != 2.0 or len(hn) < 2:
        hn = hn.copy()
        for j in range(1, len(hn)):
            hn[j] = min(hn[j], NEIGHBOUR * hn[j - 1])
        for j in range(len(hn) - 2, -1, -1):
            hn[j] = min(hn[j], NEIGHBOUR * hn[j + 1])
        return hn

    def forward(v: np.ndarray) -> np.ndarray:
        out = np.empty_like(v)
        carry = np.inf                              # the bound the last block passes on
        for a in range(0, len(v), 512):
            blk = v[a: a + 512]
            k = np.arange(len(blk), dtype=float)
            w = np.minimum.accumulate(np.minimum(blk, carry * 2.0 ** (k + 1)) * 2.0 ** -k) * 2.0 ** k
            out[a: a + len(blk)] = w
            carry = w[-1]
        return out
    return forward(forward(hn)[::-1])[::-1]


def equidistributed(plan: SegmentPlan, errors: np.ndarray, order: int,
                    target: float) -> SegmentPlan:
    """A plan of the same scheme whose steps share ``target`` (the summed error estimate
    sought) about equally, from the per-step ``errors`` of ``plan``."""
    h = np.diff(np.asarray(plan.fractions, float))
    e = np.asarray(errors, float).ravel()
    if e.shape != h.shape:
        raise ValueError(f"{len(e)} step errors for a plan of {plan.steps} steps")
    e = np.where(np.isfinite(e), e, np.inf)
    floor = max(float(np.max(e[np.isfinite(e)], initial=0.0)), target) * 1e-12
    e = np.maximum(np.where(np.isfinite(e), e, 1e300), floor)
    q = order + 1.0
    C = e / h ** q

    def predicted(tau: float) -> tuple[float, np.ndarray]:
        hn = _lengths(h, C, q, tau)
        n = h / hn
        return float(np.sum(n * C * hn ** q)), n

    lo, hi = -700.0, 700.0                       # bisection in ln(tau): the total grows with tau
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if predicted(math.exp(mid))[0] > target:
            hi = mid
        else:
            lo = mid
        if hi - lo < 1e-6:
            break
    _, n = predicted(math.exp(lo))
    K = np.concatenate([[0.0], np.cumsum(n)])
    steps = max(1, int(math.ceil(K[-1] - 1e-9)))
    nodes = np.interp(np.arange(steps + 1) * (K[-1] / steps), K, np.asarray(plan.fractions, float))
    lengths = np.diff(nodes)
    units = np.maximum(1, np.rint(UNITS * lengths / np.min(lengths))).astype(int)
    return SegmentPlan(steps, plan.scheme, tuple(int(u) for u in units))


def _density(plan: SegmentPlan) -> tuple[np.ndarray, np.ndarray]:
    c = np.asarray(plan.fractions, float)
    return c, 1.0 / np.diff(c)


def merged(a: SegmentPlan, b: SegmentPlan) -> SegmentPlan:
    """A plan at least as fine as both ``a`` and ``b`` everywhere: on every part of the
    segment its step is the shorter of theirs (so every solution accurate under either is
    accurate under it).  Plans of different schemes are not merged: the one with more steps
    (the semi-implicit counted twice) is returned."""
    if a.scheme != b.scheme:
        return max((a, b), key=lambda pl: pl.steps * (2 if pl.scheme != "explicit" else 1))
    if a.mesh is None and b.mesh is None:
        return a if a.steps >= b.steps else b
    ca_, ra = _density(a)
    cb_, rb = _density(b)
    cuts = np.union1d(ca_, cb_)
    mid = 0.5 * (cuts[:-1] + cuts[1:])
    ia = np.clip(np.searchsorted(ca_, mid, side="right") - 1, 0, len(ra) - 1)
    ib = np.clip(np.searchsorted(cb_, mid, side="right") - 1, 0, len(rb) - 1)
    # one already as fine as the other (within the units' rounding): itself
    if np.all(ra[ia] >= SAME * rb[ib]):
        return a
    if np.all(rb[ib] >= SAME * ra[ia]):
        return b
    rho = np.maximum(ra[ia], rb[ib])
    K = np.concatenate([[0.0], np.cumsum(rho * np.diff(cuts))])
    steps = max(a.steps, b.steps, int(math.ceil(K[-1] - 1e-9)))
    nodes = np.interp(np.arange(steps + 1) * (K[-1] / steps), K, cuts)
    # a step across a jump of the density would be as long as the coarse side's: split
    # every step into as many parts as the shortest step required anywhere on it asks
    need = 1.0 / rho
    lengths = []
    for t0, t1 in zip(nodes[:-1], nodes[1:]):
        on = (cuts[1:] > t0 + 1e-15) & (cuts[:-1] < t1 - 1e-15)
        k = max(1, int(math.ceil((t1 - t0) / np.min(need[on], initial=t1 - t0) - 1e-9)))
        lengths += [(t1 - t0) / k] * k
    lengths = np.array(lengths)
    steps = len(lengths)
    units = np.maximum(1, np.rint(UNITS * lengths / np.min(lengths))).astype(int)
    return SegmentPlan(steps, a.scheme, tuple(int(u) for u in units))
