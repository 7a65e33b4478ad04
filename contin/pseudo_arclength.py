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
at its zero, as does a free parameter reaching its bound.  Watches (values that
must stay positive inside segments: other surfaces, a mode's conditions) are
compared the same way; their zero is located with the touching time as one more
unknown (:func:`touch`).  A sign change between values at rounding level (both sides and
the monitor's rate along the step below :func:`rounding` times the monitor's size: a test
function that vanishes identically along the branch, e.g. at a symmetric orbit) is no
special point (:func:`_noise`).
"""
from __future__ import annotations

import dataclasses
import math
from typing import Callable

import numpy as np

from .errors import ConvergenceError
from .options import ContinuationOptions
from .roots import illinois
from .system import System, curvature, tangent  # noqa: F401 (part of this module's API)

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
    located: bool = True      # False: found in a step but its location did not converge
    guess: np.ndarray | None = None   # then: the interpolated unknowns (never a branch point)


#: Why a trace ended (``Trace.stop_kind``); ``Trace.stop_reason`` says it in words.
STOPS = ("terminal", "bound", "corrector", "max_points", "unbounded", "inadmissible",
         "accuracy", "interrupted")


@dataclasses.dataclass
class Trace:
    """What the algorithm returns: accepted points (rows of ``Y``) and what happened."""

    Y: list[np.ndarray]
    newton_iterations: list[int]
    events: list[Event]
    stop_reason: str
    tangent: np.ndarray | None = None   # scaled unit tangent at the last regular point
    stop_kind: str = ""
    refine_at: np.ndarray | None = None  # accuracy stop: the point whose error estimate was too large
    step: float | None = None           # accuracy stop: the step length that led to refine_at


def newton(system: System, z: np.ndarray, border: Border, tol: float, max_iter: int,
           prev: float = math.inf):
    """Solve ``[G(z); b(z)] = 0`` from ``z``; ``border(z, M, M_y) -> (value, gradient)``.
    ``prev`` is the scaled size of the update that led to ``z`` when these iterations go
    on from earlier ones (for the contraction estimate of the convergence test).

    Returns ``(z, iterations, G_y, M, X)`` with ``G_y``, the monitors ``M`` and the extra
    outputs ``X`` from the last evaluation (one update before ``z``: off by the order of
    that update, below the tolerance).  Convergence is judged on the scaled
    update.  Raises ConvergenceError.
    """
    last = {}

    def linear(z):
        G, J, M, Mj, X = system.evaluate(z)
        b, bg = border(z, M, Mj)
        last.update(J=J, M=M, X=X)
        return np.vstack([J, bg]), np.concatenate([G, [b]])

    z, it = _iterate(linear, z, system.scale, tol, max_iter, prev)
    return z, it, last["J"], last["M"], last["X"]


def _iterate(linear, z: np.ndarray, s: np.ndarray, tol: float, max_iter: int,
             prev: float = math.inf):
    """Newton's method ``z <- z - A^-1 r`` with ``(A, r) = linear(z)``, converged on the
    update scaled by ``s`` (or Deuflhard's estimate of the error left after it,
    ``theta/(1-theta) |dz|`` with contraction ``theta = |dz|/|dz_prev|``).  Returns
    ``(z, iterations)``; raises ConvergenceError."""
    for it in range(1, max_iter + 1):
        A, r = linear(z)
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(r))):
            raise ConvergenceError("non-finite residual")
        try:
            dz = np.linalg.solve(A, -r)
        except np.linalg.LinAlgError:
            raise ConvergenceError("singular Jacobian") from None
        z = z + dz
        step = float(np.max(np.abs(dz / s)))
        bound = tol * (1.0 + float(np.max(np.abs(z / s))))
        theta = step / prev if prev > 0 else math.inf
        if step <= bound or (prev < math.inf and theta < 0.5 and theta / (1 - theta) * step <= bound):
            return z, it
        prev = step
    raise ConvergenceError(f"no convergence in {max_iter} iterations")


def touch(system: System, k: int, z: np.ndarray, tau: float, tol: float,
          max_iter: int) -> tuple[np.ndarray, float, int]:
    """Locate where watch ``k`` touches zero inside its segment: Newton's method on
    ``[G(z); c(z, tau); dc/dt(z, tau)] = 0`` in ``(z, tau)`` (a square system: the
    touching time ``tau`` is one more unknown, the rate one more equation)."""
    prob = system.problem
    fn = prob.touching_function(k)
    s = np.append(system.scale, 1.0 + abs(tau))
    free = system.free_idx
    n_u = system.n_u

    def linear(w):
        G, J, _, _, _ = system.evaluate(w[:-1])
        c, cu, cp, ct = (np.array(a) for a in fn(w[:n_u], system.params(w[:-1]), w[-1]))
        A = np.vstack([np.hstack([J, np.zeros((J.shape[0], 1))]), np.hstack([cu, cp[:, free], ct])])
        return A, np.concatenate([G, c.ravel()])

    w, it = _iterate(linear, np.append(z, tau), s, tol, max_iter)
    return w[:-1], float(w[-1]), it


def along_step(system: System, y: np.ndarray, z: np.ndarray, t: np.ndarray, k: int,
               Ma: float, Mb: float, opts: ContinuationOptions):
    """The zero of monitor ``k`` on the branch between the points ``y`` and ``z`` (where it
    has the signs of ``Ma`` and ``Mb``): the Illinois variant of regula falsi in the
    arclength along the step, each trial point a solution at its arclength (regular where
    the monitor's bordered system is not, e.g. at a branch point).  Returns
    ``(z, iterations, M, X)``; raises ConvergenceError."""
    s = system.scale
    L = float(t @ ((z - y) / s))
    if not L > 0:
        raise ConvergenceError("no arclength between the points")

    def at(f):
        w0 = y + f * (z - y)
        border = lambda w, M, Mj: (float(t @ ((w - y) / s)) - f * L, t / s)
        try:
            w, it, _, M, X = newton(system, w0, border, opts.newton_tol, 4 * opts.max_newton)
        except ConvergenceError:
            # singular there (the branch point itself): the interpolated point counts only
            # where it solves the equations (a straight branch)
            G, _, M, _, X = system.evaluate(w0)
            if not np.max(np.abs(G), initial=0.0) <= opts.newton_tol * (1.0 + float(np.max(np.abs(w0 / s)))):
                raise
            return w0, 1, M, X
        return w, it, M, X

    seen: dict[float, tuple] = {}
    total = [0]

    def monitor(f):
        seen[f] = at(f)
        total[0] += seen[f][1]
        return float(seen[f][2][k])

    f = illinois(monitor, 0.0, 1.0, float(Ma), float(Mb), xtol=1e-14,
                 ftol=opts.locate_tol * (1.0 + abs(Ma) + abs(Mb)), max_iter=60, strict=True)
    if f not in seen:
        monitor(f)
    w, _, M, X = seen[f]
    return w, total[0], M, X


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


def where(system: System, y: np.ndarray) -> str:
    """``name=value, ...`` of the free parameters at ``y``."""
    p = system.params(y)
    return ", ".join(f"{n}={p[i]:.10g}" for n, i in zip(system.free, system.free_idx))


def trace(system: System, y0: np.ndarray, direction: float, bounds: list[tuple[float, float]],
          opts: ContinuationOptions, along: np.ndarray | None = None,
          end_points: bool = True, growth: float = 1.5) -> Trace:
    """Follow the branch through ``y0``; see :func:`_trace`.  Ctrl-C ends the branch
    with what was computed so far (stop reason ``"interrupted ..."``)."""
    partial = Trace([y0], [0], [], "interrupted before the first step", stop_kind="interrupted")
    try:
        return _trace(system, y0, direction, bounds, opts, along, partial, end_points, growth)
    except (KeyboardInterrupt, SystemError) as e:
        if not interrupted(e):
            raise
        partial.stop_reason = "interrupted at " + where(system, partial.Y[-1])
        partial.stop_kind = "interrupted"
        return partial


def watch_values(system: System, X: np.ndarray) -> np.ndarray:
    """Interior minimum of each watch of the problem at a point (from the kernel's extras)."""
    prob = system.problem
    if not prob.watches:
        return _NONE
    c = len(prob.segment_modes)
    lb = X[c:c + len(prob.watches)]
    if all(v > 0 for v in lb.tolist()):     # the kernel's lower bounds decide (NaN does not)
        return lb
    return prob.watch_minima(X)[0]


_NONE = np.zeros(0)


def _sign(x: float) -> float:
    """``np.sign`` of a Python float (NaN for NaN)."""
    return 1.0 if x > 0 else -1.0 if x < 0 else 0.0 if x == 0 else math.nan


def _inside(system: System, z: np.ndarray, bounds: list[tuple[float, float]]) -> int | None:
    """Index of a free parameter of ``z`` outside its bounds, or None."""
    n_u = system.n_u
    for j, (lo, hi) in enumerate(bounds):
        v = z[n_u + j]
        slack = 1e-12 * max(1.0, abs(lo), abs(hi))
        if v < lo - slack or v > hi + slack:
            return j
    return None


def _start(system: System, y0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                   np.ndarray]:
    """Monitors, extra outputs, unoriented unit tangent and the monitors' Jacobian at the
    start ``y0`` of a trace; the last start of a system is kept,
    so that two traces from one point (both directions, e.g.
    :func:`contin.continuation.locate`) evaluate it once."""
    y0 = np.asarray(y0, float)
    key = (y0.tobytes(), system.scale.tobytes())
    memo = system.__dict__.get("_trace_start")
    if memo is None or memo[0] != key:
        _, J, M, Mj, X = system.evaluate(y0)
        memo = system._trace_start = (key, M, X, tangent(J, system.scale, None), Mj, J)
    elif system._composed:
        # the chord's first step from y0 reads the Jacobian there (System._jacobian_at),
        # which later steps may have pushed out since
        system._keep_jacobian(y0, memo[5], 0, memo[1], memo[2])
    return memo[1].copy(), memo[2].copy(), memo[3].copy(), memo[4].copy()


#: How far a computed point's monitor values may be off, in units of the corrector's
#: tolerance (relative, scaled unknowns) times the monitor's gradient (:func:`rounding`): a
#: point is solved to that tolerance (Deuflhard's estimate of the error left), so a monitor
#: that vanishes identically along a branch takes values of about that size, of either sign
ROUNDING_FACTOR = 10.0
#: The least relative inaccuracy assumed of a computed point (the tolerances may be set down
#: to 1e-15, below what a monitor's evaluation resolves)
ROUNDING_FLOOR = 1e-13


def rounding(system: System, y: np.ndarray, Mj: np.ndarray,
             opts: ContinuationOptions) -> np.ndarray:
    """Per monitor, the size of its value that the point ``y`` does not resolve:
    ``ROUNDING_FACTOR * tol * (1 + |y/s|)`` times the monitor's gradient in scaled unknowns
    (``Mj`` at ``y``, 1-norm), with ``tol`` the larger of the corrector's and the location's
    tolerances (at least ``ROUNDING_FLOOR``).  A monitor that vanishes identically along a
    branch (e.g. the symmetric twin of the pinned monitor on a curve of a symmetric orbit)
    takes values of this size, of either sign."""
    s = system.scale
    tol = max(opts.newton_tol, opts.locate_tol, ROUNDING_FLOOR)
    size = np.sum(np.abs(Mj * s), axis=1) if Mj.size else np.zeros(len(Mj))
    return ROUNDING_FACTOR * tol * (1.0 + float(np.max(np.abs(y / s)))) * size


def _noise(system: System, z: np.ndarray, t_new: np.ndarray, ds: float, changed: list,
           stale: float, opts: ContinuationOptions) -> set:
    """The monitors among ``changed`` (``(k, a, b)``: monitor ``k`` changed sign from ``a``
    to ``b`` in the step of length ``ds`` that ended at ``z``, tangent ``t_new``) whose sign
    change is rounding noise: both values, and the monitor's rate along the branch at ``z``
    times the step, within its rounding level there (:func:`rounding`), plus what the
    compared values are off by: a step's monitors are evaluated one corrector update before
    its point (:meth:`contin.system.System.step`), which Deuflhard's convergence test lets be
    larger than the tolerance; ``b`` is off by its difference from the monitor evaluated at
    ``z``, ``a`` by up to its gradient times ``stale``, the scaled size of the last update
    of the point it was taken at.  A crossing changes
    the monitor by its rate times the step, so a genuine zero passes for noise only where
    the monitor is nearly constant along the branch over a step of the order of what the
    points resolve; and the caller keeps the monitor's last value before the noise for the
    next comparison, so that a zero passed there is still reported (where the monitor
    leaves rounding level on its other side).  One evaluation at ``z``, only where a sign
    change is small enough to be in question."""
    # values above 1e-6 are no rounding noise at the default tolerances unless the
    # monitor's gradient (times 1 + |y/s|) exceeds about 1e4: such a monitor keeps the
    # plain rule (and a sign change of ordinary size costs no evaluation)
    small = [(k, a, b) for k, a, b in changed if max(abs(a), abs(b)) <= 1e-6]
    if not small:
        return set()
    _, _, M, Mj, _ = system.evaluate(z)
    level = rounding(system, z, Mj, opts)
    off = np.sum(np.abs(Mj * system.scale), axis=1) * stale
    rate = np.abs(Mj @ (t_new * system.scale)) * ds
    return {k for k, a, b in small
            if max(abs(a), abs(b)) <= level[k] + off[k] + abs(M[k] - b) and rate[k] <= level[k]}


def _locate_monitor(system: System, y: np.ndarray, z: np.ndarray, t: np.ndarray, k: int,
                    z0: np.ndarray, Ma: float, Mb: float, opts: ContinuationOptions):
    """The zero of monitor ``k`` found between the points ``y`` and ``z`` (values ``Ma``,
    ``Mb``), from ``z0``: Newton's method on the monitor's bordered system, or, where that
    is singular (e.g. at a branch point), regula falsi along the step.  Returns
    ``(z, iterations, M, X)``; raises ConvergenceError."""
    try:
        zl, itl, _, Ml, Xl = newton(system, z0, _monitor(k), opts.locate_tol, 4 * opts.max_newton)
    except ConvergenceError:
        zl, itl, Ml, Xl = along_step(system, y, z, t, k, Ma, Mb, opts)
    return zl, itl, Ml, Xl


def _locate_kept(system: System, y: np.ndarray, z: np.ndarray, t: np.ndarray, ds: float, k: int,
                 z0: np.ndarray, Ma: float, Mb: float, opts: ContinuationOptions,
                 located: dict) -> tuple:
    """Monitor ``k``'s zero in the step from ``y`` to ``z`` (:func:`_locate_monitor`), checked
    to lie within the step, with the Jacobian, monitors and extra outputs at the point
    itself; kept in ``located`` as ``(z, iterations, M, X)``.  Returns ``(z, iterations,
    J, M, X)``; raises ConvergenceError."""
    zl, itl, _, _ = _locate_monitor(system, y, z, t, k, z0, Ma, Mb, opts)
    if not _within_step(system, y, t, ds, z0, zl, opts.locate_tol):
        raise ConvergenceError("located outside the step")
    _, J, Ml, _, Xl = system.evaluate(zl)
    located[k] = (zl, itl, Ml, Xl)
    return zl, itl, J, Ml, Xl


def _within_step(system: System, y: np.ndarray, t: np.ndarray, ds: float, z0: np.ndarray,
                 zl: np.ndarray, tol: float) -> bool:
    """Whether a point located from ``z0`` lies within the step from ``y`` it was found in
    (not on another zero or another branch): ahead of ``y`` along the step (to the
    location tolerance ``tol``, relative: a zero behind the step's start is not the one
    crossed in the step, e.g. a fold already located, found again from a step where the
    monitor changes sign through a pole), not far beyond its end."""
    s = system.scale
    along_ = float(t @ ((zl - y) / s))
    behind = tol * (1.0 + float(np.max(np.abs(y / s))))
    return (-behind <= along_ <= 1.1 * ds
            and bool(np.linalg.norm((zl - z0) / s) <= 2 * ds))


def _coincident(system: System, y: np.ndarray, z: np.ndarray, t: np.ndarray, ds: float,
                found: list, located: dict, watch_a: list, watch_b: list, Ma: np.ndarray,
                Mb: np.ndarray, opts: ContinuationOptions) -> list:
    """``found`` (sign changes in the step from ``y`` to ``z``, in order) without the
    watches that vanish together with a terminal monitor of the same step.

    Where a segment's arrival on a surface becomes tangential and the next segment starts
    on that surface (a reset that keeps the guard, e.g. an impact), the next segment's
    watch of the surface touches zero at the segment's start just as the arrival's
    transversality monitor vanishes.  That touching is no interior one, and :func:`touch`
    cannot locate it: at ``tau = 0`` the watch vanishes wherever ``G = 0`` and its rate
    there is the vanishing arrival rate, so the row of ``s(tau)`` in the touching system's
    Jacobian is a combination of the rows of ``G``: singular, a double zero, which Newton's
    method reaches only linearly and only to about the square root of the rounding error
    (1e-8 off, on the virtual side), or not at all.  So a watch is first checked at the zero
    of each terminal monitor of the step (located as usual, to ``locate_tol``, and kept in
    ``located``: ``(z, iterations, M, X)``, with iterations -1 where it did not converge):
    where the watch is not negative there, its
    touching is not before that point, which is the event (the monitor's; the watch is
    dropped).  A touching inside the segment before the monitor's zero leaves the watch
    negative there and is located as before."""
    watches = [(i, k) for i, (_, what, k) in enumerate(found) if what == "watch"]
    terminal = [(frac, k) for frac, what, k in found
                if what == "monitor" and system.monitors[k].terminal]
    if not watches or not terminal:
        return found
    drop = set()
    for i, kw in watches:
        for frac, km in terminal:
            if km not in located:
                z0 = y + frac * (z - y)
                try:
                    _locate_kept(system, y, z, t, ds, km, z0, Ma[km], Mb[km], opts, located)
                except ConvergenceError:
                    located[km] = (z0, -1, None, None)
            zl, itl, Ml, Xl = located[km]
            if itl < 0:
                continue
            wl = float(watch_values(system, Xl)[kw])
            # not negative beyond the tolerance times the watch's size along the step
            size = sum(abs(v) for v in (watch_a[kw], watch_b[kw]) if math.isfinite(v))
            if wl >= -opts.locate_tol * (1.0 + size):
                drop.add(i)
                break
    return [f for i, f in enumerate(found) if i not in drop]


def _touching(system: System, k: int, z0: np.ndarray, Xz: np.ndarray, X: np.ndarray,
              opts: ContinuationOptions) -> tuple[np.ndarray, float, int]:
    """Where watch ``k``, which turned non-positive in a step ending at a point with extra
    outputs ``Xz`` (``X`` at its start), touches zero: :func:`touch` from ``z0`` and the
    watch's interior minimum.  Raises ConvergenceError, also where the touching lies
    outside its segment."""
    prob = system.problem
    tau0 = float(prob.watch_minima(Xz)[1][k])
    if not np.isfinite(tau0):
        tau0 = float(prob.watch_minima(X)[1][k])
    zl, tau, itl = touch(system, k, z0, tau0, opts.locate_tol, 4 * opts.max_newton)
    T_seg = zl[prob.segment_time_index[prob.watches[k].segment]]
    if not 0 < tau < T_seg:
        raise ConvergenceError("touching located outside its segment")
    return zl, tau, itl


#: The turn of the tangent (a fraction of ContinuationOptions.max_angle) the step after an
#: accepted one is sized for: about 1.4 times the last step where that one turned by half the
#: largest angle, shorter where it turned by more than 70 % of it (a step turning by more than
#: the largest angle is rejected and halved; growing by 1.5 into that, as the corrector's
#: iterations alone would have it, rejected a quarter of the steps along the lumped
#: drill-string's curved branch).
TURN_AIM = 0.7

#: How far the primary parameter's tangent component at a step's terminal event may be
#: reversed, relative to its size at the step's start, and still count as a turning point
#: at the event itself (a non-smooth fold: about 1e-9 and less, the location's error).
TURN_AT_EVENT = 1e-3


#: How far from the prediction (a fraction of the step) the last iterate of a chord that
#: stopped contracting may lie for Newton's iterations to go on from it; beyond, the step is
#: halved first.  Measured on the lumped chain's fold searches (N = 2 to 16, 18 such steps):
#: the 5 whose Newton iterations gave an accepted point had stopped within 0.1 of the step,
#: the 13 refused (turned by more than the largest angle, or not converged) at 0.14 and more.
CHORD_JUMP = 0.12


def _turned_before_end(system: System, y: np.ndarray, z: np.ndarray, t: np.ndarray,
                       t_new: np.ndarray, ds: float, found: list, located: dict,
                       X: np.ndarray, Xz: np.ndarray, Ma: np.ndarray, Mb: np.ndarray,
                       opts: ContinuationOptions) -> bool:
    """Whether a step whose end is virtual (a terminal monitor or watch changed sign in
    it) turned in the primary parameter before its terminal event: a fold between the
    last point and the event that the step jumped.

    The monitors of such a step are compared beyond the event, where the solution is not
    the branch's, and on the way they may change sign twice (a fold and a pole at the
    event: a saltation matrix at a grazing), so a fold of the real part goes unseen and a
    point located in the step (the event, a bound) may lie on the far side of the fold,
    not connected to the last point along the branch.  Checked only where the primary
    parameter's tangent component changed sign over the step: the first terminal event
    (a monitor before a watch) is located (a monitor's location kept in ``located``, as
    :func:`_coincident` keeps it) and the tangent there compared with the step's start.
    Where the parameter's direction is reversed there too (by more than ``TURN_AT_EVENT``
    times its size at the start: a fold *at* the event, e.g. a non-smooth fold where an
    arrival becomes tangential, is no jump), the step is to be re-tried shorter.  An event
    not located within the step is left as it was (reported unlocated, its failed location
    kept in ``located``, not repeated).  The shorter step ends before the event (its points
    and monitors those of the branch, the fold located as any) or contains no turn."""
    k0 = system.n_u
    if not t[k0] * t_new[k0] < 0:
        return False
    monitors = system.monitors
    terminal = [(frac, what, k) for frac, what, k in found
                if (what == "monitor" and monitors[k].terminal) or what == "watch"]
    if not terminal:
        return False
    frac, what, k = min(terminal, key=lambda f: (f[1] != "monitor", f[0]))
    z0 = y + frac * (z - y)
    try:
        if what == "monitor":
            if k in located:
                zl, itl, _, _ = located[k]
                if itl < 0:
                    raise ConvergenceError("not located")
                J = system.evaluate(zl)[1]
            else:
                zl, itl, J, Ml, Xl = _locate_kept(system, y, z, t, ds, k, z0, Ma[k], Mb[k], opts,
                                                  located)
        else:
            zl, _, _ = _touching(system, k, z0, Xz, X, opts)
            if not _within_step(system, y, t, ds, z0, zl, opts.locate_tol):
                raise ConvergenceError("located outside the step")
            J = system.evaluate(zl)[1]
        t_l = tangent(J, system.scale, t)
    except ConvergenceError:
        # not located (reported so, as before) or no tangent there: no sign of a jump
        if what == "monitor":
            located.setdefault(k, (z0, -1, None, None))
        return False
    return bool(t_l[k0] * math.copysign(1.0, t[k0]) < -TURN_AT_EVENT * abs(t[k0]))


def _trace(system: System, y0: np.ndarray, direction: float, bounds: list[tuple[float, float]],
           opts: ContinuationOptions, along: np.ndarray | None, partial: Trace,
           end_points: bool = True, growth: float = 1.5) -> Trace:
    """Follow the branch through ``y0`` (a solution).

    Parameters
    ----------
    direction : float
        Sign of the initial change of the primary (first free) parameter.
    along : ndarray, optional
        A previous tangent to continue along (overrides ``direction``).
    bounds : list of (low, high)
        For each free parameter; the branch ends where one is reached.  A special
        point located beyond a bound is not reported: the branch ends at the bound.
    end_points : bool
        Locate the point on the bound where the branch ends there (default); without,
        the trace ends at its last point inside (for a caller that only asks whether a
        special point lies before the bound).
    growth : float
        Factor the step grows by after a corrector that converged in at most two
        iterations (default 1.5; after three: 1.5; after five or more the step shrinks to
        0.6 times).  A caller that keeps none of the points but the special ones
        (:func:`contin.continuation.locate`) may let the step grow faster.

    After every accepted step: the segments' integration error estimates are checked
    (above the tolerance the trace stops with ``stop_kind="accuracy"`` so that the
    caller refines the integration), then sign changes of the monitors, of the watches
    (an orbit touching a surface or condition inside a segment) and bound crossings are
    located, in order along the step.
    """
    s = system.scale
    n_u = system.n_u
    k0 = n_u
    prob = system.problem
    tol_err = prob.opts.tolerance
    n_seg = prob.n_errors
    # the planner's calibration of the segments' error estimates (Problem.errors)
    calib = None if prob.calibration is None else np.asarray(prob.calibration, float)[:n_seg]
    M, X, t, Mj0 = _start(system, y0)
    level0 = rounding(system, y0, Mj0, opts)
    if along is not None:
        t = t if t @ along >= 0 else -t
    elif t[k0] * direction < 0 or (t[k0] == 0 and direction < 0):
        t = -t
    Y, iters, events = partial.Y, partial.newton_iterations, partial.events
    mons = [M]
    watch = [watch_values(system, X)]
    mon_prev, watch_prev = M.tolist(), watch[0].tolist()     # the last point's, as floats
    monitors = system.monitors
    for k, v in enumerate(mon_prev):
        if monitors[k].terminal and not v > 0 and abs(v) <= level0[k]:
            # a terminal monitor zero to rounding at the start (a curve whose pinned monitor
            # vanishes together with it, accepted by continuation._start): on its boundary,
            # the side where the object exists; leaving it is a sign change
            mon_prev[k] = math.ulp(0.0)
    stale = 0.0     # the scaled size of the last corrector update of the point y (see _noise)
    ds = opts.step
    y = y0
    bend: np.ndarray | None = None      # the branch's curvature, known after the first step
    watches = prob.watches
    refused = b""       # the point whose step was halved after its chord stopped contracting

    later: list[Event] = []     # special points not located in this step: reported at its end

    def done(kind: str, reason: str, **kw) -> Trace:
        events.extend(dataclasses.replace(e, index=len(Y) - 1) for e in later)
        later.clear()
        return Trace(Y, iters, events, reason, tangent=t, stop_kind=kind, **kw)

    while True:
        if len(Y) >= opts.max_points:
            return done("max_points", f"maximum number of points ({opts.max_points}) reached")
        try:
            # the whole step (prediction, fused Newton iterations, new tangent) in one call;
            # a step that does not converge there is redone by Python Newton iterations
            z, it, t_new, turn, moved, Mz, Xz, state, last, zmax = system.step(
                y, t, ds, opts.newton_tol, opts.max_newton, bend)
            if state == 0 and system.chord and moved > CHORD_JUMP * ds and ds > opts.min_step \
                    and refused != y.tobytes():
                # a chord that stopped contracting far from the prediction: a step too long
                # (it would turn too far and be refused after Newton's iterations, each a
                # kernel evaluation), so first the step is halved; from the same point
                # again, Newton's iterations decide
                refused = y.tobytes()
                raise ConvergenceError("the chord did not contract")
            if state != 1:
                y_pred = predicted(y, t, ds, bend, s)
                arclength = lambda z, M, Mj, y_pred=y_pred, t=t: (float(t @ ((z - y_pred) / s)), t / s)
                if state == 0 and it >= opts.max_newton:
                    raise ConvergenceError(f"no convergence in {opts.max_newton} iterations")
                if state == 0:
                    # not converged in the fused iterations: go on from their last iterate
                    z, more, Jz, Mz, Xz = newton(system, z, arclength, opts.newton_tol,
                                                 opts.max_newton - it, prev=last)
                    it += more
                else:
                    # non-finite: Python iterations from the prediction decide
                    z, it, Jz, Mz, Xz = newton(system, y_pred, arclength, opts.newton_tol,
                                               opts.max_newton)
                t_new = tangent(Jz, s, t)
                turn = math.acos(max(-1.0, min(1.0, float(t_new @ t))))
                moved = np.linalg.norm((z - y_pred) / s)
                zmax = float(np.max(np.abs(z / s)))
            if turn > opts.max_angle or moved > ds:
                raise ConvergenceError(f"step left the branch (turn {turn:.3g} rad)")
        except ConvergenceError:
            if ds <= opts.min_step:
                return done("corrector", f"corrector failed at {where(system, y)}")
            ds = max(opts.min_step, ds / 2)
            continue
        err = Xz[:n_seg] if calib is None else Xz[:n_seg] * calib
        if n_seg and not err.max() <= tol_err:
            i = int(np.argmax(np.where(np.isfinite(err), err, np.inf)))
            return done("accuracy", f"integration error estimate {err[i]:.3g} of segment "
                        f"{prob.segment_labels[i]} above the tolerance {tol_err:g} at "
                        f"{where(system, z)}", refine_at=z, step=ds)
        Wz = watch_values(system, Xz)
        # special points between y and z, in order along the step (compared as Python
        # floats: the same numbers, without numpy's per-scalar cost)
        found = []
        mz, wz = Mz.tolist(), Wz.tolist()
        changed = [(k, a, b) for k, (a, b) in enumerate(zip(mon_prev, mz))
                   if a != 0 and _sign(a) != _sign(b)]
        noise = _noise(system, z, t_new, ds, changed, stale, opts) if changed else ()
        for k, a, b in changed:
            if k not in noise:
                found.append((a / (a - b), "monitor", k))
        for k, (a, b) in enumerate(zip(watch_prev, wz)):
            if a > 0 and not b > 0:
                found.append((a / (a - b) if math.isfinite(b) else 0.5, "watch", k))
        for j, (lo, hi) in enumerate(bounds):
            v0, v1 = float(y[n_u + j]), float(z[n_u + j])
            for bd in (lo, hi):
                if (v0 - bd) * (v1 - bd) < 0 or (v1 == bd != v0):
                    found.append(((v0 - bd) / (v0 - v1), "bound", j))
        if found:
            found.sort()
        later.clear()
        located: dict[int, tuple] = {}     # monitors located ahead of their turn
        if found and _turned_before_end(system, y, z, t, t_new, ds, found, located, X, Xz,
                                        mons[-1], Mz, opts) and ds > opts.min_step:
            # a fold jumped on the way to a virtual end: re-tried shorter, as a jump is
            ds = max(opts.min_step, ds / 2)
            continue
        if found:
            found = _coincident(system, y, z, t, ds, found, located, watch_prev, wz, mons[-1],
                                Mz, opts)
        for frac, what, k in found:
            z0 = y + frac * (z - y)
            itl = -1
            try:
                if what == "monitor":
                    if k in located:
                        zl, itl, Ml, Xl = located[k]
                        if itl < 0:
                            raise ConvergenceError("not located")
                    else:
                        zl, itl, Ml, Xl = _locate_monitor(system, y, z, t, k, z0, mons[-1][k],
                                                          Mz[k], opts)
                elif what == "watch":
                    zl, tau, itl = _touching(system, k, z0, Xz, X, opts)
                    _, _, Ml, _, Xl = system.evaluate(zl)
                else:
                    lo, hi = bounds[k]
                    bd = lo if abs(z0[n_u + k] - lo) < abs(z0[n_u + k] - hi) else hi
                    if not end_points:
                        name = system.free[k]
                        return done("bound", f"{name} reaches its bound {bd:.10g} after "
                                    f"{where(system, y)}")
                    zl, itl, _, Ml, Xl = newton(system, z0, _fix(n_u + k, bd), opts.locate_tol,
                                                4 * opts.max_newton)
                # the located point must lie within the step it was found in (not on
                # another zero or another branch)
                if not _within_step(system, y, t, ds, z0, zl, opts.locate_tol):
                    raise ConvergenceError("located outside the step")
            except ConvergenceError:
                # not located: no point is made up (an interpolated point solves nothing);
                # the special point is reported at a computed point, saying so
                itl = -1
            if what == "monitor":
                mon = monitors[k]
                name, label, kind, terminal, msg = mon.name, mon.label, mon.kind, mon.terminal, mon.message
            elif what == "watch":
                w = watches[k]
                name, label, kind, terminal, msg = (f"watch[{w.segment_label}:{w.name}]", w.label,
                                                    "non-smooth", True, w.message)
            if itl < 0:
                if what == "bound":
                    name = system.free[k]
                    events.append(Event(len(Y) - 1, "end", f"bound[{name}]", "bound", True,
                                        f"{name} reached its bound"))
                    return done("bound", f"{name} reached its bound near {where(system, y)} "
                                f"(location on the bound did not converge)")
                if terminal:
                    # the object exists up to here: the branch ends at its last point
                    events.append(Event(len(Y) - 1, label, name, kind, terminal,
                                        msg + " (location did not converge: reported at the "
                                              "last point before it)", located=False,
                                        guess=z0))
                    return done("terminal", f"{msg} between {where(system, y)} and "
                                f"{where(system, z)} (location did not converge)")
                later.append(Event(-1, label, name, kind, terminal,
                                   msg + " (location did not converge: reported at the end of "
                                         "the step it was found in)", located=False,
                                   guess=z0))
                continue
            if what != "bound":
                j = _inside(system, zl, bounds)
                if j is not None:
                    # beyond the user's range: the branch ends at the bound, not there
                    lo, hi = bounds[j]
                    v0 = y[n_u + j]
                    bd = lo if zl[n_u + j] < lo else hi
                    frac_b = (v0 - bd) / (v0 - zl[n_u + j]) if zl[n_u + j] != v0 else 1.0
                    try:
                        zb, itb, _, Mb, _ = newton(system, y + frac_b * (zl - y), _fix(n_u + j, bd),
                                                   opts.locate_tol, 4 * opts.max_newton)
                    except ConvergenceError:
                        zb, itb, Mb = y + frac_b * (zl - y), -1, Ml
                    Y.append(zb)
                    iters.append(itb)
                    mons.append(Mb)
                    name = system.free[j]
                    events.append(Event(len(Y) - 1, "end", f"bound[{name}]", "bound", True,
                                        f"{name} reached its bound"))
                    return done("bound", f"{name} reached its bound {bd:.10g}")
            Y.append(zl)
            iters.append(itl)
            mons.append(Ml)
            idx = len(Y) - 1
            if what == "bound":
                name = system.free[k]
                events.append(Event(idx, "end", f"bound[{name}]", "bound", True,
                                    f"{name} reached its bound"))
                return done("bound", f"{name} reached its bound {zl[n_u + k]:.10g}")
            events.append(Event(idx, label, name, kind, terminal, msg))
            if terminal:
                return done("terminal", f"{msg} at {where(system, zl)}")
        if zmax > 1e9:
            return done("unbounded", f"unknowns grow without bound at {where(system, z)}")
        bad = system.admissible(z)
        if bad:
            return done("inadmissible", f"left the admissible parameters: {bad}")
        Y.append(z)
        iters.append(it)
        mons.append(Mz)
        if noise:
            # rounding noise: the last value before it stays the one compared with
            mz = [mon_prev[k] if k in noise else v for k, v in enumerate(mz)]
        mon_prev = mz
        stale = last if state == 1 and math.isfinite(last) else 0.0
        if later:
            events.extend(dataclasses.replace(e, index=len(Y) - 1) for e in later)
            later.clear()
        watch.append(Wz)
        watch_prev = wz
        X = Xz
        # the curvature over the step just taken (its own ds, before the step control
        # changes it): the fused step computed it; Python's iterations (state != 1) did not
        bend = system.last_bend if state == 1 else curvature(t, t_new, ds)
        taken = ds
        if it <= 2:
            ds = min(opts.max_step, ds * growth)
        elif it <= 3:
            ds = min(opts.max_step, ds * 1.5)
        elif it >= 5:
            ds = max(opts.min_step, ds * 0.6)
        if turn > 0 and ds * turn > TURN_AIM * opts.max_angle * taken:
            # the tangent turns about in proportion to the step: the next step is sized to
            # turn by TURN_AIM of the largest angle (instead of growing into a rejection)
            ds = max(opts.min_step, min(ds, taken * TURN_AIM * opts.max_angle / turn))
        y, t = z, t_new


def predicted(y: np.ndarray, t: np.ndarray, ds: float, bend: np.ndarray | None,
              s: np.ndarray) -> np.ndarray:
    """The prediction of a step: ``y + (ds t + ds^2 bend / 2) s``, second order along the
    branch where its curvature ``bend`` is known (:func:`curvature`), else the tangent's."""
    if bend is None:
        return y + ds * t * s
    return y + (ds * t + 0.5 * ds * ds * bend) * s


def solve_at(system: System, y0: np.ndarray,
             opts: ContinuationOptions) -> tuple[np.ndarray, int, np.ndarray, np.ndarray]:
    """Newton's method with the free parameters held at their values in ``y0``.
    Returns the solution, the iterations, the monitors and the extra outputs (see
    :func:`newton`)."""
    k = system.n_u
    if system.dim - system.n_eq != 1:
        raise ValueError("solve_at needs exactly one free unknown more than equations")
    y0 = np.asarray(y0, float)
    max_iter = 4 * opts.max_newton
    # the first iterations in one call of the fused step: a step of length 0 along the
    # parameter's axis borders the system with exactly that parameter held
    axis = np.zeros(system.dim)
    axis[k] = 1.0
    z, it, _, _, _, M, X, state, last, _ = system.step(y0, axis, 0.0, opts.newton_tol, max_iter)
    if state >= 0:
        z[k] = y0[k]            # held exactly (the bordered solve leaves rounding in its update)
    if state == 1:
        return z, it, M, X
    if state == 0:
        if it >= max_iter:
            raise ConvergenceError(f"no convergence in {max_iter} iterations")
        z, more, _, M, X = newton(system, z, _fix(k, y0[k]), opts.newton_tol, max_iter - it,
                                  prev=last)
        return z, it + more, M, X
    # non-finite or singular in the fused iterations: Python's iterations from the start decide
    z, it, _, M, X = newton(system, y0, _fix(k, y0[k]), opts.newton_tol, max_iter)
    return z, it, M, X
