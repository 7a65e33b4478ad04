"""Region maps from a fold curve: where in a parameter plane the object exists.

A fold curve ``b*(a)`` traced by :func:`contin.continuation.fold_curve` bounds
the region where the object (e.g. the stick-slip cycle) exists.  On which
side is known from the one-parameter branch the fold was found on
(``curve.meta["exists_side"]``: -1 below the curve in the fold parameter,
+1 above).  Where the curve is not a graph (it turns back in ``a``), a
point is inside when the number of curve crossings on the inside side of it
along the line ``a = const`` is odd.

The crossings are solutions of the curve's defining system with ``a`` held
(Newton's method from the curve's points on either side), not the chords between
the traced points: those are off the curve by up to the square of the point spacing
times its curvature (1.5e-3 in ``Omega2`` on the default (k2, Omega2) fold curve), and a
point of the plane that near the curve would be classified wrongly without an error.
"""
from __future__ import annotations

import numpy as np

from .branch import Branch
from .errors import ContinError, ModelError

INSIDE, OUTSIDE, UNKNOWN = 1, 0, -1

#: A crossing solved from a chord must project onto that chord within this fraction of its
#: length beyond either end (else it belongs to another piece of the curve: UNKNOWN).
CHORD_SLACK = 0.25


class _Solver:
    """The curve's defining system with its first free parameter held: the fold
    parameter's value on the curve at a given ``a`` from a nearby point of the curve."""

    def __init__(self, curve: Branch, model=None) -> None:
        from . import pseudo_arclength as pal
        from .compiled import LOCK
        from .problems.registry import problem as make_problem
        from .options import ContinuationOptions
        prob = curve._problem
        if model is not None and (prob is None or prob.model is not model):
            prob = make_problem(model, curve.object, None, curve._stored_plan(None))
        if prob is None:
            raise ModelError("regions: this curve was loaded from a file: pass model= (its "
                             "crossings are solved with the curve's defining system)")
        monitor = curve.meta.get("monitor")
        names = [mon.name for mon in prob.monitors]
        if monitor not in names or len(curve.free) != 2:
            raise ValueError("regions: the curve has no defining monitor of its object "
                             "(trace it with fold_curve or curve)")
        if list(prob.unknown_names) != list(curve.unknown_names):
            raise ModelError(f"regions: the curve has unknowns {', '.join(curve.unknown_names)}, "
                             f"object {curve.object} has {', '.join(prob.unknown_names)}")
        self.prob, self.curve, self.pinned = prob, curve, [names.index(monitor)]
        # the curve's parameters in the problem's order, and the two free ones' places
        order = [curve.parameter_names.index(n) for n in prob.model.parameters]
        self.P = curve.P[:, order]
        self.names = list(prob.model.parameters)
        self.ka, self.kb = self.names.index(curve.free[0]), self.names.index(curve.free[1])
        self.pal, self.lock, self.opts = pal, LOCK, ContinuationOptions()

    def at(self, i: int, s: float, a: float) -> float:
        """The fold parameter on the curve at first parameter ``a``, from the point a
        fraction ``s`` of the way from point ``i`` to point ``i + 1``; NaN where Newton's
        method does not converge or lands farther from that start than the two points are
        from each other (another part of the curve)."""
        from .system import System
        c, P, names, ka, kb = self.curve, self.P, self.names, self.ka, self.kb
        u0 = (1 - s) * c.U[i] + s * c.U[i + 1]
        p0 = (1 - s) * P[i] + s * P[i + 1]
        p0[ka] = a
        values = dict(zip(names, map(float, p0)))
        y0 = np.concatenate([u0, [a, p0[kb]]])
        try:
            with self.lock:
                system = System(self.prob, values, c.free, self.pinned)
                z, _, _, _ = self.pal.solve_at(system, y0, self.opts)
        except (ContinError, ValueError, ArithmeticError, RuntimeError):
            return np.nan
        yi = np.concatenate([c.U[i], P[i, [ka, kb]]])
        yj = np.concatenate([c.U[i + 1], P[i + 1, [ka, kb]]])
        if not np.all(np.isfinite(z)):
            return np.nan
        # on this piece of the curve, not on another arm (near a turn back in `a` the held
        # system is nearly singular and Newton's method may jump): close to the start and
        # projecting onto the chord between the two points
        d = yj - yi
        frac = float((z - yi) @ d / (d @ d)) if d @ d > 0 else np.nan
        if not (np.max(np.abs(z - y0)) <= np.max(np.abs(d)) and -CHORD_SLACK <= frac <= 1 + CHORD_SLACK):
            return np.nan
        return float(z[-1])


def crossings(curve: Branch, a: float, model=None) -> np.ndarray:
    """Values of the fold parameter where the curve meets the line ``first free = a``
    (sorted); a NaN at the end where a crossing could not be solved (Newton's method did
    not converge, or reached a crossing another piece of the curve gives as well: one of
    the two is then unaccounted for), or where the line lies just beyond a turn of the
    curve in ``a`` (:func:`_beyond_a_turn`: the curve may meet it there though no traced
    chord does)."""
    return _crossings(curve, a, lambda: _Solver(curve, model))


def _crossings(curve: Branch, a: float, make_solver) -> np.ndarray:
    A = curve.values(curve.free[0])
    B = curve.values(curve.free[1])
    solver = None
    traced, solved = [], []
    for i in range(len(A) - 1):
        a0, a1 = A[i], A[i + 1]
        if a0 == a1:
            if a0 == a:
                traced.append(B[i])
            continue
        if (a0 - a) * (a1 - a) <= 0 and not (a1 == a and i + 1 < len(A) - 1):
            s = (a - a0) / (a1 - a0)
            if s == 0.0 or s == 1.0:
                traced.append(B[i] if s == 0.0 else B[i + 1])   # a traced point: a solution
                continue
            if solver is None:
                solver = make_solver()
            solved.append(solver.at(i, s, float(a)))
    values = np.unique(np.array(traced, float))        # a flat piece meets the line twice
    solved = np.array(solved, float)
    lost = not np.all(np.isfinite(solved))
    solved = np.sort(solved[np.isfinite(solved)])
    both = np.sort(np.concatenate([values, solved]))
    if both.size > 1 and solved.size:
        near = np.diff(both) <= 1e-10 * (1.0 + np.abs(both[1:]))
        lost |= bool(np.any(near))
    lost |= _beyond_a_turn(A, B, float(a))
    return np.append(both, np.nan) if lost else both


def _beyond_a_turn(A: np.ndarray, B: np.ndarray, a: float) -> bool:
    """Whether the line ``a`` lies just beyond a traced point where the curve turns back
    in ``a`` (a local extremum of ``A`` along the curve), within the reach of the true turn:
    the curve turns between that point's neighbours and may reach beyond the traced
    extreme, where no chord meets the line although the curve does (twice).  The reach:
    twice the overshoot of the parabola through the three points (parametrised by their
    chord length, scaled by the curve's extent), at least a tenth of the smaller step in
    ``a`` to a neighbour."""
    if len(A) < 3:
        return False
    sa = max(float(np.ptp(A)), 1e-300)
    sb = max(float(np.ptp(B)), 1e-300)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(A) / sa, np.diff(B) / sb))])
    for i in range(1, len(A) - 1):
        d0, d1 = A[i] - A[i - 1], A[i + 1] - A[i]
        if not d0 * d1 < 0:
            continue
        sign = 1.0 if d0 < 0 else -1.0           # +1: a minimum of A (the curve reaches below)
        if not 0 < sign * (A[i] - a):
            continue
        # the parabola through the three points, in the chord length s
        x = s[i - 1: i + 2] - s[i]
        try:
            c2, c1, _ = np.polyfit(x, A[i - 1: i + 2], 2)
        except (np.linalg.LinAlgError, ValueError):
            c2 = c1 = 0.0
        over = c1 * c1 / (4 * c2) if sign * c2 > 0 else 0.0      # how far the vertex lies beyond
        reach = max(2.0 * abs(over), 0.1 * min(abs(d0), abs(d1)))
        if sign * (A[i] - a) <= reach:
            return True
    return False


def classify(curve: Branch, a, b, model=None) -> np.ndarray:
    """Classify points ``(a, b)`` of the plane (first free parameter, fold parameter).

    Returns an integer array of the broadcast shape of ``a`` and ``b``:
    ``INSIDE`` (1, the object exists), ``OUTSIDE`` (0) or ``UNKNOWN`` (-1: the line
    ``a = const`` does not meet the traced curve, or a crossing of it could not be
    solved).  A curve loaded from a file needs the ``model`` it was computed with.
    """
    side = int(curve.meta.get("exists_side", 0))
    if side not in (-1, 1):
        raise ValueError("curve.meta['exists_side'] must be -1 or +1 (trace it with fold_curve "
                         "from a fold located on a one-parameter branch)")
    a, b = np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float))
    out = np.full(a.shape, UNKNOWN, int)
    solver = []                             # one for every line, built when first needed

    def make_solver() -> _Solver:
        if not solver:
            solver.append(_Solver(curve, model))
        return solver[0]
    for ai in np.unique(a):
        c = _crossings(curve, float(ai), make_solver)
        if c.size == 0 or not np.all(np.isfinite(c)):
            continue
        sel = a == ai
        below = np.searchsorted(c, b[sel], side="left")      # crossings below each b
        n = below if side > 0 else c.size - np.searchsorted(c, b[sel], side="right")
        out[sel] = np.where(n % 2 == 1, INSIDE, OUTSIDE)
    return out
