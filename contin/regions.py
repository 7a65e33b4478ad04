"""Region maps from a fold curve: where in a parameter plane the object exists.

A fold curve ``b*(a)`` traced by :func:`contin.continuation.fold_curve` bounds
the region where the object (e.g. the stick-slip cycle) exists.  On which
side is known from the one-parameter branch the fold was found on
(``curve.meta["exists_side"]``: -1 below the curve in the fold parameter,
+1 above).  Where the curve is not a graph (it turns back in ``a``), a
point is inside when the number of curve crossings on the inside side of it
along the line ``a = const`` is odd.
"""
from __future__ import annotations

import numpy as np

from .branch import Branch

INSIDE, OUTSIDE, UNKNOWN = 1, 0, -1


def crossings(curve: Branch, a: float) -> np.ndarray:
    """Values of the fold parameter where the curve meets the line ``first free = a``."""
    A = curve.values(curve.free[0])
    B = curve.values(curve.free[1])
    out = []
    for i in range(len(A) - 1):
        a0, a1 = A[i], A[i + 1]
        if a0 == a1:
            if a0 == a:
                out.append(B[i])
            continue
        if (a0 - a) * (a1 - a) <= 0 and not (a1 == a and i + 1 < len(A) - 1):
            s = (a - a0) / (a1 - a0)
            out.append(B[i] + s * (B[i + 1] - B[i]))
    return np.array(sorted(set(out)))


def classify(curve: Branch, a, b) -> np.ndarray:
    """Classify points ``(a, b)`` of the plane (first free parameter, fold parameter).

    Returns an integer array of the broadcast shape of ``a`` and ``b``:
    ``INSIDE`` (1, the object exists), ``OUTSIDE`` (0) or ``UNKNOWN`` (-1, the
    line ``a = const`` does not meet the traced curve).
    """
    side = int(curve.meta.get("exists_side", 0))
    if side not in (-1, 1):
        raise ValueError("curve.meta['exists_side'] must be -1 or +1 (trace it with fold_curve "
                         "from a fold located on a one-parameter branch)")
    a, b = np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float))
    out = np.full(a.shape, UNKNOWN, int)
    for ai in np.unique(a):
        c = crossings(curve, float(ai))
        if c.size == 0:
            continue
        sel = a == ai
        below = np.searchsorted(c, b[sel], side="left")      # crossings below each b
        n = below if side > 0 else c.size - np.searchsorted(c, b[sel], side="right")
        out[sel] = np.where(n % 2 == 1, INSIDE, OUTSIDE)
    return out
