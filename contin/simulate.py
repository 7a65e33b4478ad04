"""Event-driven simulation of a hybrid model.

Used to build initial guesses for the shooting problems (Newton then refines
them) and for brute-force checks.  Vector fields, guards and resets come from
the model declaration, as CasADi functions.  Non-stiff segments are integrated
by contin's own adaptive explicit extrapolation (:func:`_explicit_ivp`: the
extrapolated midpoint rule of :mod:`contin.flow`, order 12, one CasADi call per
step), so that a guess needs no scipy; stiff ones by scipy's Radau (imported only
then).
"""
from __future__ import annotations

import dataclasses
from typing import Mapping, Sequence

import casadi as ca
import numpy as np

from .compiled import Evaluator
from .errors import NoSolution
from .flow import EXPLICIT, _step_function
from .roots import illinois, newton_bracketed
from .model import GrazingObject, HybridModel


@dataclasses.dataclass
class Segment:
    """One smooth piece of a simulated orbit."""

    mode: str
    t: np.ndarray          # times from the start of the simulation, s
    x: np.ndarray          # states, shape (n_states, len(t))
    ended_on: str | None   # surface that ended it, None if the time ran out


class _Exits:
    """Fast numerical callables of a mode's exits (cached on the model, per fingerprint):
    the field, and per watched surface its guard, the guard's rate along this flow, its
    ``where`` condition, the transition (None for a section) and its reset."""

    def __init__(self, model: HybridModel, mode: str) -> None:
        x, p = model.x, model.psym
        ev = lambda e: Evaluator(ca.Function("e", [x, p], [ca.densify(ca.vertcat(e))]))
        field = model.modes[mode].field
        self.field = ev(field)
        self.jac = Evaluator(ca.Function("J", [x, p], [ca.densify(ca.vec(ca.jacobian(field, x)))]))
        self.n = len(model.state_names)
        self.surfaces: dict[str, tuple] = {}
        for name, s in model.surfaces.items():
            tr = model.transitions.get((mode, name))
            self.surfaces[name] = (ev(s.guard), ev(ca.jtimes(s.guard, x, field)),
                                   ev(s.where) if s.where is not None else None, tr,
                                   ev(tr.reset) if tr is not None else None, s.direction)
        self.exits = [t.surface for t in model.exits(mode)]
        #: position of each surface in the stepper's probe (``Exits.stepper``)
        self.slot = {name: k for k, name in enumerate(model.surfaces)}
        #: the field does not depend on the state: a segment is a straight line in time
        self.constant = ca.jacobian(field, x).nnz() == 0
        self._field_sx = field
        self._model = model
        #: per integration sign (and, for a constant field, the watched surfaces)
        self._steppers: dict = {}

    def stepper(self, sign: float, watched: Sequence[str] = ()) -> Evaluator:
        """``([x; h], p) -> [x(h); error estimate; probe]``: one step of the extrapolated
        midpoint rule (sequence :data:`SIM_SEQUENCE`) of ``sign * field`` and, at the step's
        end, the probe: every surface's guard (in :attr:`slot` order), every guard's rate
        along the (unsigned) field, and ``max |field|`` (one call gives what the watched
        events of :func:`segment` read).

        A constant field's step is exact, so its own error estimate is zero whatever the
        step; a guard, though, can be any function of time along the straight line.  For a
        constant field the ``watched`` guards are therefore integrated along with the state
        (``g' = grad g . field``, from ``g`` at the step's start) and the error estimate is
        that of the extended system: the step length resolves the watched guards' variation
        as it resolves the state's in other modes (a guard linear along the line keeps an
        estimate of zero: long steps).  The state and the probe are the exact ones."""
        watched = tuple(watched) if self.constant else ()
        key = (sign, watched) if watched else sign
        if key not in self._steppers:
            m = self._model
            guards = [s.guard for s in m.surfaces.values()]
            rates = [ca.jtimes(g, m.x, self._field_sx) for g in guards]
            xh = ca.SX.sym("xh", self.n + 1)
            if watched:
                # the state and the watched guards: z = [x; g], z' = sign [field; g's rate]
                k = len(watched)
                fz = ca.Function("fz", [m.x, m.psym], [sign * ca.vertcat(
                    self._field_sx, *[rates[self.slot[name]] for name in watched])])
                g0 = ca.Function("g0", [m.x, m.psym],
                                 [ca.vertcat(*[guards[self.slot[name]] for name in watched])])
                step = _step_function(lambda z, q: fz(z[:self.n], q), self.n + k,
                                      m.psym.shape[0], SIM_SEQUENCE, EXPLICIT)
                x0, h = xh[:self.n], xh[self.n]
                _, err = step(ca.vertcat(x0, g0(x0, m.psym)), h, m.psym)
                v = fz(x0, m.psym)
                x1 = x0 + h * v[:self.n]                       # the exact straight line
                # a polynomial guard is integrated exactly (an estimate of zero) yet can
                # turn twice within a long step, which the turning-point events (a sign
                # change of the rate between the step's ends) would not see: the rates
                # sampled along the step may change sign once at most, else the step is
                # rejected.  A sample counts only where the rate's effect over the step
                # exceeds rounding (a rate that is zero but for rounding never rejects).
                samples = [fz(x0 + (c * h) * v[:self.n], m.psym)[self.n:]
                           for c in np.linspace(0.0, 1.0, TURN_SAMPLES + 1)]
                g_0 = g0(x0, m.psym)
                turns = ca.SX(0)
                for i in range(k):
                    r = [smp[i] for smp in samples]
                    big = 0 * r[0]
                    for ri in r:
                        big = ca.fmax(big, ca.fabs(ri))
                    floor = 1e-8 * big + 1e-12 * (1 + ca.fabs(g_0[i])) / ca.fabs(h)
                    sg = [ca.if_else(ca.fabs(ri) > floor, ca.sign(ri), 0) for ri in r]
                    # sign changes between the samples that count (a zero sample between
                    # two of opposite signs is a change too)
                    changes, last = ca.SX(0), sg[0]
                    for b in sg[1:]:
                        changes = changes + (last * b < 0)
                        last = ca.if_else(b != 0, b, last)
                    turns = ca.fmax(turns, changes)
                err = err + ca.if_else(turns > 1, 1e30, 0)
            else:
                fn = ca.Function("f", [m.x, m.psym], [sign * self._field_sx])
                step = _step_function(lambda x, q: fn(x, q), self.n, m.psym.shape[0],
                                      SIM_SEQUENCE, EXPLICIT)
                x1, err = step(xh[:self.n], xh[self.n], m.psym)
            probe = ca.Function("probe", [m.x, m.psym],
                                [ca.vertcat(*guards, *rates, ca.norm_inf(self._field_sx))])
            self._steppers[key] = Evaluator(ca.Function(
                "sim_step", [xh, m.psym], [ca.densify(ca.vertcat(x1, err, probe(x1, m.psym)))]))
        return self._steppers[key]


def _fns(model: HybridModel, mode: str) -> _Exits:
    cache = model.__dict__.setdefault("_sim_cache", {})
    key = (model.fingerprint(), mode)
    if key not in cache:
        cache[key] = _Exits(model, mode)
    return cache[key]


#: Most vector-field evaluations one simulated segment may take (a liveness bound: an
#: orbit that needs more is taken as never arriving).
MAX_EVALUATIONS = 400_000
#: Evaluations the explicit method may take before the segment is retried as stiff.
EXPLICIT_EVALUATIONS = 100_000
#: A start whose fastest decay rate exceeds this many times its rotation rate (or its
#: slowest rate) is integrated with the implicit method (Radau) instead of DOP853.
STIFFNESS_RATIO = 100.0


class _Budget(Exception):
    pass


#: Step-number sequence of the simulations' explicit extrapolation (order 12; its error
#: estimate is that of the order-10 entry: long steps, few Python round trips).
SIM_SEQUENCE = (2, 4, 6, 8, 10, 12)
#: Points (after the start) at which a constant field's step samples the watched guards'
#: rates: more than one sign change among them rejects the step (see ``_Exits.stepper``).
TURN_SAMPLES = 12
#: Vector-field evaluations of one such step.
_STEP_EVALUATIONS = sum(SIM_SEQUENCE) - len(SIM_SEQUENCE) + 1


class _Dense:
    """The solution between steps: the step function restarted at the preceding node
    (exact to the integration's accuracy, unlike an interpolant)."""

    def __init__(self, step, p: np.ndarray, t: list[float], y: list[np.ndarray]) -> None:
        self._step, self._p, self._t, self._y = step, p, np.array(t), y

    def __call__(self, tt: float) -> np.ndarray:
        k = int(np.clip(np.searchsorted(self._t, tt, side="right") - 1, 0, len(self._t) - 1))
        h = tt - self._t[k]
        if h == 0:
            return self._y[k].copy()
        return self._step(np.append(self._y[k], h), self._p)[:len(self._y[k])]


@dataclasses.dataclass
class _Solution:
    """What :func:`segment` reads of an integration (the subset of scipy's OdeResult)."""

    t: np.ndarray
    y: np.ndarray
    t_events: list[np.ndarray]
    y_events: list[np.ndarray]
    sol: _Dense


def _explicit_ivp(step, p: np.ndarray, t0: float, t1: float, x0: np.ndarray, rtol: float,
                  events: list, max_evaluations: int, h0: float = 0.0) -> _Solution:
    """Integrate ``x' = field`` (the one ``step`` advances) from ``t0`` to ``t1`` with adaptive
    steps (error estimate per step at most ``rtol``, relative to ``1 + |x|``), watching
    ``events`` (callables ``(t, x)`` with ``terminal`` and ``direction`` as scipy's
    ``solve_ivp`` reads them): a terminal one ends the integration at its zero.

    ``step`` returns ``[x(h); error estimate; probe]``; an event with a ``probe`` attribute
    is evaluated as ``e.probe(t, q, x)`` from the step's probe values ``q`` (no call of its
    own), any other as ``e(t, x)``.

    Raises :class:`_Budget` after ``max_evaluations`` field evaluations and ValueError
    where the states stop being finite.
    """
    x = np.asarray(x0, float)
    n = len(x)
    t = t0
    ts, xs = [t], [x]
    vals = [float(e(t, x)) for e in events]
    probed = all(hasattr(e, "probe") for e in events)

    def values(tt: float, out: np.ndarray) -> list[float]:
        xx = out[:n]
        if probed:
            q = out[n + 1:].tolist()
            return [e.probe(tt, q, xx) for e in events]
        return [float(e(tt, xx)) for e in events]
    t_events = [[] for _ in events]
    y_events = [[] for _ in events]
    span = t1 - t0
    h = span if span > 0 else 0.0
    h = min(h, h0) if h0 > 0 else h
    if not np.isfinite(h):
        h = 1.0
    used = 0
    order = 2 * len(SIM_SEQUENCE) - 1        # the estimate's exponent in h
    dense = _Dense(step, p, ts, xs)
    while t < t1:
        h = min(h, t1 - t)
        out = step(np.append(x, h), p)
        used += _STEP_EVALUATIONS
        if used > max_evaluations:
            raise _Budget
        err = out[n]
        if not np.isfinite(err) or not np.all(np.isfinite(out[:n])):
            if h < 1e-12 * (1.0 + abs(t)):
                raise ValueError("non-finite states")
            h *= 0.25
            continue
        if err > rtol:
            h *= max(0.2, 0.9 * (rtol / err) ** (1.0 / order))
            if h < 1e-14 * (1.0 + abs(t)):
                raise ValueError("step size underflow")
            continue
        x_new, t_new = out[:n], t + h
        new_vals = values(t_new, out)
        hit = None
        for k, e in enumerate(events):
            a, b = vals[k], new_vals[k]
            up, down = a <= 0 <= b, a >= 0 >= b
            d = e.direction
            if a == b == 0 or not ((up and d > 0) or (down and d < 0) or ((up or down) and d == 0)):
                continue
            if a == 0:                       # left the zero at the step's start: not a crossing
                continue
            x_k = x
            xtol = 1e-14 * (1.0 + abs(t_new))
            if probed and hasattr(e, "rate"):
                # the event's rate along the flow comes with its value: Newton's method
                last = {}

                def fun(tt, e=e, x_k=x_k, t_k=t):
                    o = step(np.append(x_k, tt - t_k), p)
                    q = o[n + 1:].tolist()
                    last[tt] = o[:n]
                    return e.probe(tt, q, o[:n]), e.rate(tt, q)
                te = newton_bracketed(fun, t, t_new, a, b, xtol=xtol,
                                      dfb=e.rate(t_new, out[n + 1:].tolist()))
                ye = last.get(te)
            else:
                ye = None
                if probed:
                    fun = lambda tt, e=e, x_k=x_k, t_k=t: e.probe(
                        tt, (o := step(np.append(x_k, tt - t_k), p))[n + 1:].tolist(), o[:n])
                else:
                    fun = lambda tt, e=e, x_k=x_k, t_k=t: float(e(tt, step(np.append(x_k, tt - t_k), p)[:n]))
                te = illinois(fun, t, t_new, a, b, xtol=xtol)
            if ye is None:
                ye = step(np.append(x, te - t), p)[:n]
            t_events[k].append(te)
            y_events[k].append(ye)
            if e.terminal and (hit is None or te < hit[0]):
                hit = (te, ye)
        if hit is not None:
            # events after the terminal one did not happen
            for k in range(len(events)):
                while t_events[k] and t_events[k][-1] > hit[0]:
                    t_events[k].pop()
                    y_events[k].pop()
            ts.append(hit[0])
            xs.append(hit[1])
            break
        ts.append(t_new)
        xs.append(x_new)
        t, x, vals = t_new, x_new, new_vals
        grow = 0.9 * (rtol / err) ** (1.0 / order) if err > 0 else 4.0
        h *= min(4.0, max(0.2, grow))
    dense._t = np.array(ts)
    return _Solution(np.array(ts), np.array(xs).T, [np.array(v) for v in t_events],
                     [np.array(v).reshape(-1, len(x)) for v in y_events], dense)


def _hidden_before_stop(t: np.ndarray, X: np.ndarray, dense, events: list, dirs: list,
                        names: list, found: list, t_max: float,
                        t_now: float) -> list[tuple[float, int, str]]:
    """Crossings (``(time, index, name)``) before the integration's stop (the first of the
    ``found`` crossings, else its last time) which it could not see: it compared the guards
    at the full steps' ends, and the stop (a terminal event inside a step) came earlier.  A
    guard on its approach side at the start of the stop's step and past the surface at the
    stop crossed in between (placed by bisection on the dense solution)."""
    stop = min(found)[0] if found else t[-1]
    if dense is None or not names or len(t) < 2 or not (found or stop < t_max):
        return []
    tol = 1e-12 * (1.0 + abs(stop))
    at_stop = {k for te, k, _ in found if te <= stop + tol}
    j = max(int(np.searchsorted(t, stop, side="left")) - 1, 0)
    ta, xa = t[j], X[:, j]
    if not ta < stop:
        return []
    xb = dense(stop)
    out = []
    for k, name in enumerate(names):
        if k in at_stop:
            continue                    # its own crossing is the stop
        e, d = events[k], dirs[k]
        ga, gb = float(e(ta, xa)), float(e(stop, xb))
        if not ((d > 0 and ga < 0 <= gb) or (d < 0 and ga > 0 >= gb) or
                (d == 0 and ga * gb < 0)):
            continue
        fun = lambda tt, e=e: float(e(tt, dense(tt)))
        te = illinois(fun, ta, stop, ga, gb, xtol=1e-14 * (1.0 + abs(stop)))
        if t_now < te < stop - tol:
            out.append((te, k, name))
    return out


def segment(model: HybridModel, mode: str, x0: np.ndarray, values: Mapping[str, float],
            t_max: float, backward: bool = False, surface: str | Sequence[str] | None = None,
            rtol: float = 1e-11, atol: float = 1e-11, t0: float = 0.0,
            direction: int | None = None, settle: float = 0.0,
            periods: float = 0.0) -> Segment:
    """Integrate ``mode`` from ``x0`` until one of its exits (or ``surface``: a name or
    names, e.g. a section) is crossed.

    The crossing direction is each surface's declared one, in forward time
    (``direction`` overrides it: the sign of the guard's change in the
    integration time).  A surface restricted by ``where`` counts only where that
    condition holds at the crossing.  With ``settle > 0`` the integration also stops
    where the vector field has fallen below ``settle`` times its initial size (the orbit
    is coming to rest at an equilibrium).  Returns the segment; ``ended_on`` is the
    surface crossed, None when ``t_max`` (s) passed without a crossing.
    """
    fx = _fns(model, mode)
    pv = model.pvec(values)
    x0 = np.asarray(x0, float)
    rot = 0.0       # the fastest rotation rate |Im lambda| of the linearisation at the start
    stiff = False
    J = fx.jac(x0, pv).reshape((fx.n, fx.n), order="F")
    if not fx.constant and np.all(np.isfinite(J)):
        lam = np.linalg.eigvals(J)
        rot = float(np.max(np.abs(lam.imag), initial=0.0))
        decay = float(np.max(-lam.real, initial=0.0))
        size = np.abs(lam)
        slow = float(np.min(size[size > 1e-12 * max(1.0, size.max())], initial=np.inf))
        stiff = decay > STIFFNESS_RATIO * (rot if rot > 0 else slow)
    # no more than `periods` natural periods 2 pi / |Im lambda| of the linearisation at the
    # start: an orbit still on its way after that many is taken as never arriving (a flow
    # that does not rotate is bounded by MAX_EVALUATIONS only)
    if periods and rot > 0:
        t_max = min(t_max, periods * 2 * np.pi / rot)
    if surface is None:
        names = list(fx.exits)
    else:
        names = [surface] if isinstance(surface, str) else list(surface)
    sgn = -1.0 if backward else 1.0
    count = [0]

    def rhs(t, y):
        count[0] += 1
        if count[0] > (MAX_EVALUATIONS if method == "Radau" else EXPLICIT_EVALUATIONS):
            raise _Budget
        return sgn * fx.field(y, pv)

    def jac(t, y):
        return sgn * fx.jac(y, pv).reshape((fx.n, fx.n), order="F")

    method = "Radau" if stiff else "DOP853"

    big = 1e8 * (1.0 + float(np.max(np.abs(x0))))
    ts, xs = [np.array([0.0])], [x0[:, None]]
    x, t_now = x0, 0.0
    skip: dict[str, float] = {}          # surfaces crossed where they do not apply: ignored until
    for name in names:
        # a segment that starts on a surface, moving through it (a section just crossed),
        # has not crossed it yet
        g1, gd1, *_ , d = fx.surfaces[name]
        d_eff = d * sgn if direction is None else direction
        if abs(float(g1(x0, pv)[0])) <= 1e-12 * (1.0 + float(np.max(np.abs(x0)))) and \
                d_eff * sgn * float(gd1(x0, pv)[0]) > 0:
            skip[name] = 0.0
    hit_name = None
    for _restart in range(1000):
        events, turns, dirs = [], [], []
        for name in names:
            g1, gd1, _, _, _, d = fx.surfaces[name]
            d_eff = d * sgn if direction is None else direction
            dirs.append(d_eff)
            t_skip = skip.get(name, -1.0)

            def ev(t, y, g1=g1, d_eff=d_eff, t_skip=t_skip):
                v = float(g1(y, pv)[0])
                return d_eff * max(abs(v), 1e-300) if t <= t_skip else v
            # the same from the explicit stepper's probe (guards, then their rates)
            j = fx.slot[name]
            ev.probe = lambda t, q, y, j=j, d_eff=d_eff, t_skip=t_skip: \
                d_eff * max(abs(q[j]), 1e-300) if t <= t_skip else q[j]
            # its rate in the integration's time (for Newton's method at a crossing)
            ev.rate = lambda t, q, j=j + len(fx.slot), t_skip=t_skip: \
                sgn * q[j] if t > t_skip else 0.0
            ev.terminal = True
            ev.direction = d_eff
            # a shallow crossing can fall inside one step (both step ends on the approach
            # side): the guard's turning points towards the surface are always seen
            turn = lambda t, y, gd1=gd1: sgn * float(gd1(y, pv)[0])
            turn.probe = lambda t, q, y, j=j + len(fx.slot): sgn * q[j]
            turn.terminal = False
            turn.direction = -d_eff
            events.append(ev)
            turns.append(turn)
        escape = lambda t, y: float(np.max(np.abs(y))) - big
        escape.probe = lambda t, q, y: float(np.max(np.abs(y))) - big
        escape.terminal = True
        escape.direction = 1
        extra = [escape]
        if settle:
            # an orbit that comes to rest at an equilibrium never reaches the surface: stop
            # there (the scale: the initial speed, or for a fast (stiff) start the slow
            # rotation's speed)
            speed = float(np.max(np.abs(fx.field(x0, pv))))
            if rot > 0:
                speed = min(speed, (1.0 + float(np.max(np.abs(x0)))) * rot)
            rest_at = settle * (1.0 + speed)
            rest = lambda t, y: float(np.max(np.abs(fx.field(y, pv)))) - rest_at
            rest.probe = lambda t, q, y: q[-1] - rest_at
            rest.terminal = True
            rest.direction = -1
            extra.append(rest)
        try:
            if method == "Radau":
                from scipy.integrate import solve_ivp       # scipy only for stiff segments
                sol = solve_ivp(rhs, (t_now, t_max), x, method=method, rtol=rtol, atol=atol,
                                events=events + turns + extra, dense_output=bool(names), jac=jac)
            else:
                f0 = float(np.max(np.abs(fx.field(x, pv))))
                scale = 1.0 + float(np.max(np.abs(x)))
                # a constant field's state is exact: the first step as long as the state's
                # size, then as long as the watched guards' variation along the line allows
                # (the stepper's error estimate is theirs, see _Exits.stepper)
                h0 = (1.0 if fx.constant else 0.05) * scale / f0 if f0 > 0 else np.inf
                if rot > 0:
                    h0 = min(h0, 0.5 / rot)
                sol = _explicit_ivp(fx.stepper(sgn, names), pv, t_now, t_max, x, min(rtol, atol),
                                    events + turns + extra, EXPLICIT_EVALUATIONS, h0)
        except _Budget:
            if method == "Radau":
                break
            # the explicit method exhausted its evaluations: stiff after all
            method, count[0] = "Radau", 0
            continue
        except (ValueError, ZeroDivisionError, FloatingPointError, np.linalg.LinAlgError):
            break                               # non-finite states: the orbit escapes
        t, X = sol.t, sol.y
        m = len(names)
        # the first crossing of each surface: a terminal event, or a turning point beyond it
        found: list[tuple[float, int, str]] = []
        for k, name in enumerate(names):
            first = sol.t_events[k][0] if len(sol.t_events[k]) else np.inf
            g1 = fx.surfaces[name][0]
            thr = 1e-9 * (1.0 + abs(float(g1(x, pv)[0])))
            for te, ye in zip(sol.t_events[m + k], sol.y_events[m + k]):
                if te >= first:
                    break
                if te > t_now + 1e-9 and te > skip.get(name, -1.0) and \
                        dirs[k] * float(g1(ye, pv)[0]) > thr:
                    j = max(int(np.searchsorted(t, te)) - 1, 0)
                    h = lambda tt: float(g1(sol.sol(tt), pv)[0])
                    fa, fb = h(t[j]), h(te)
                    if fa * fb > 0:
                        continue
                    first = min(first, illinois(h, t[j], te, fa, fb, xtol=1e-14 * (1.0 + abs(te))))
                    break
            if np.isfinite(first):
                found.append((first, k, name))
        # the integration stopped inside its last step (a terminal event there): a guard
        # that crossed before that point and came back by the full step's end (e.g. with its
        # turning point at or past the stop) was not seen; its sign at the stop shows it
        found += _hidden_before_stop(t, X, sol.sol, events, dirs, names, found, t_max, t_now)
        if not found:
            ts.append(t[1:])
            xs.append(X[:, 1:])
            break
        found.sort()
        best = found[0][0]
        # surfaces crossed at the same time (e.g. one guard split by `where` conditions):
        # the first that applies there
        same = [name for te, _, name in found if te <= best + 1e-12 * (1.0 + abs(best))]
        xh = sol.sol(best) if sol.sol is not None else X[:, -1]
        keep = (t > t_now) & (t < best)
        ts.append(np.append(t[keep], best))
        xs.append(np.hstack([X[:, keep], xh[:, None]]))
        applies = [name for name in same if fx.surfaces[name][2] is None
                   or float(fx.surfaces[name][2](xh, pv)[0]) >= 0]
        if not applies:
            # none of these surfaces here: go on from the crossing, ignoring them for a moment
            x, t_now = xh, best
            for name in same:
                skip[name] = best + 1e-9 * (1.0 + abs(best))
            continue
        hit_name = applies[0]
        break
    t = np.concatenate(ts)
    x = np.hstack(xs)
    return Segment(mode, t0 + sgn * t, x, hit_name)


def next_state(model: HybridModel, mode: str, surface: str, x: np.ndarray,
               values: Mapping[str, float]) -> tuple[str, np.ndarray]:
    """Mode and state after leaving ``mode`` through ``surface`` at ``x`` (a section:
    the same mode and state)."""
    _, _, _, tr, reset, _ = _fns(model, mode).surfaces[surface]
    if tr is None:
        return mode, np.asarray(x, float)
    return tr.target, reset(np.asarray(x, float), model.pvec(values))


#: Longest segment a guess may simulate, s; a surface not reached by then is never reached.
T_MAX = 1e3
#: Tolerance of the simulations that make initial guesses (Newton's method refines them).
GUESS_TOL = 1e-9
#: Natural periods a guess simulation may take to reach its surface.
GUESS_PERIODS = 300.0
#: Relative distance from the orbit at which a cycle guess stops repeating the signature
#: (Newton's method converges from there in one or two more iterations, while each further
#: pass costs a simulated period).  The distance is estimated from the gap between a pass's
#: start and end and the ratio rho of successive gaps, gap / (1 - rho) (a slowly attracting
#: orbit is farther than its gap says); the first pass, with no ratio yet, stops only at a
#: gap of GUESS_FIRST (or of a smaller tolerance asked for).  On the lumped drill-string with N = 2 (rho about 0.3) this takes 12
#: passes where a gap of 1e-7 took 15.
GUESS_SETTLED = 1e-5
GUESS_FIRST = 1e-7


def _where(model: HybridModel, values: Mapping[str, float]) -> str:
    changed = [n for n in model.parameters if values[n] != model.parameters[n].default]
    return ", ".join(f"{n}={values[n]:.10g}" for n in changed) or "the default parameters"


def cycle_guess(model: HybridModel, segments: Sequence[tuple[str, str]], x: np.ndarray,
                values: Mapping[str, float], periods: int = 50, tol: float = GUESS_SETTLED,
                name: str = "") -> np.ndarray:
    """Unknowns ``[x0_1, T_1, ..., x0_m, T_m]`` of a cycle with signature ``segments``,
    by simulating from ``x``.

    Repeats the signature until the start state's estimated distance from the orbit is
    below ``tol`` relative (see :data:`GUESS_SETTLED`: a stable orbit is approached; an
    unstable one is left to Newton's method from the first pass).

    Raises
    ------
    NoSolution
        If a segment never reaches its exit surface, or leaves through another one.
    """
    x = np.asarray(x, float)
    if x.shape != (len(model.state_names),) or not np.all(np.isfinite(x)):
        raise NoSolution(f"no {name} cycle at {_where(model, values)}: its guess must be a finite "
                         f"state of {len(model.state_names)} components, got {x!r}")
    first, prev = None, None
    for _ in range(periods):
        u = []
        start = x.copy()
        for i, (mode, exit) in enumerate(segments):
            watch = list(_fns(model, mode).exits)
            if exit not in watch:
                watch.append(exit)          # a section ends this segment
            seg = segment(model, mode, x, values, T_MAX, surface=watch, rtol=GUESS_TOL,
                          atol=GUESS_TOL, settle=1e-4, periods=GUESS_PERIODS)
            if seg.ended_on is None:
                raise NoSolution(f"no {name} cycle at {_where(model, values)}: segment {i} (mode "
                                 f"{mode}) started at {np.array2string(x, precision=6)} never "
                                 f"reaches its exit surface {exit}")
            if seg.ended_on != exit:
                raise NoSolution(f"no {name} cycle at {_where(model, values)}: segment {i} (mode "
                                 f"{mode}) leaves through surface {seg.ended_on}, not through its "
                                 f"declared exit {exit}")
            u += list(x) + [seg.t[-1] - seg.t[0]]
            _, x = next_state(model, mode, exit, seg.x[:, -1], values)
        gap = float(np.max(np.abs(x - start)))
        scale = 1 + np.max(np.abs(x))
        if first is None:
            first, gap0 = np.array(u), gap
        if gap <= min(GUESS_FIRST, tol) * scale:
            return np.array(u)          # a stable orbit, approached
        if prev is not None and prev > 0 and gap < prev:
            rho = gap / prev
            if gap / (1 - rho) <= tol * scale:
                return np.array(u)      # approached to tol (the passes' contraction rho)
        prev = gap
    # not approached: the last pass if the passes drew nearer (a slowly attracting orbit),
    # else the one that started at the guess (an unstable orbit: the nearest to it)
    return np.array(u) if gap < gap0 else first


def grazing_guess(model: HybridModel, decl: GrazingObject, xg: np.ndarray,
                  values: Mapping[str, float]) -> np.ndarray:
    """Unknowns ``[x0, T]`` of a grazing orbit: integrate back from the tangency point ``xg``."""
    # backward in time the orbit returns to where it left `start`: the guard changes
    # as in the surface's declared (entering) direction
    seg = segment(model, decl.mode, xg, values, T_MAX, backward=True, rtol=GUESS_TOL,
                  atol=GUESS_TOL, surface=decl.start, direction=model.surfaces[decl.start].direction,
                  periods=GUESS_PERIODS)
    if seg.ended_on is None:
        raise NoSolution(f"no {decl.name} orbit at {_where(model, values)}: the orbit through the "
                         f"tangency point never left surface {decl.start}")
    return np.concatenate([seg.x[:, -1], [-seg.t[-1]]])


def hybrid(model: HybridModel, mode: str, x0: np.ndarray, values: Mapping[str, float],
           t_end: float, max_switches: int = 10000, **kw) -> list[Segment]:
    """Simulate the hybrid system from ``(mode, x0)`` for ``t_end`` seconds, switching modes
    through the declared transitions (every exit of each mode is watched)."""
    out: list[Segment] = []
    t = 0.0
    x = np.asarray(x0, float)
    for _ in range(max_switches):
        seg = segment(model, mode, x, values, t_end - t, t0=t, **kw)
        out.append(seg)
        t = seg.t[-1]
        if seg.ended_on is None or t >= t_end:
            break
        mode, x = next_state(model, mode, seg.ended_on, seg.x[:, -1], values)
    return out
