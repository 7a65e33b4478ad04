"""Event-driven simulation of a hybrid model with scipy's ``solve_ivp``.

Used to build initial guesses for the shooting problems (Newton then refines
them) and for brute-force checks such as basins of attraction.  Vector
fields, guards and resets come from the model declaration, as CasADi
functions.
"""
from __future__ import annotations

import dataclasses
from typing import Mapping, Sequence

import casadi as ca
import numpy as np

from .compiled import Evaluator
from .errors import NoSolution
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
    from scipy.integrate import solve_ivp       # scipy only where a simulation runs
    from scipy.optimize import brentq

    fx = _fns(model, mode)
    pv = model.pvec(values)
    x0 = np.asarray(x0, float)
    rot = 0.0       # the fastest rotation rate |Im lambda| of the linearisation at the start
    stiff = False
    J = fx.jac(x0, pv).reshape((fx.n, fx.n), order="F")
    if np.all(np.isfinite(J)):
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
            ev.terminal = True
            ev.direction = d_eff
            # a shallow crossing can fall inside one step (both step ends on the approach
            # side): the guard's turning points towards the surface are always seen
            turn = lambda t, y, gd1=gd1: sgn * float(gd1(y, pv)[0])
            turn.terminal = False
            turn.direction = -d_eff
            events.append(ev)
            turns.append(turn)
        escape = lambda t, y: float(np.max(np.abs(y))) - big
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
            scale = 1.0 + speed
            rest = lambda t, y: float(np.max(np.abs(fx.field(y, pv)))) - settle * scale
            rest.terminal = True
            rest.direction = -1
            extra.append(rest)
        try:
            kw = {"jac": jac} if method == "Radau" else {}
            sol = solve_ivp(rhs, (t_now, t_max), x, method=method, rtol=rtol, atol=atol,
                            events=events + turns + extra, dense_output=bool(names), **kw)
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
        # the first crossing: a terminal event, or a turning point beyond a surface
        best, best_name = np.inf, None
        for k, name in enumerate(names):
            if len(sol.t_events[k]) and sol.t_events[k][0] < best:
                best, best_name = sol.t_events[k][0], name
            g1 = fx.surfaces[name][0]
            thr = 1e-9 * (1.0 + abs(float(g1(x, pv)[0])))
            for te, ye in zip(sol.t_events[m + k], sol.y_events[m + k]):
                if te >= best:
                    break
                if te > t_now + 1e-9 and te > skip.get(name, -1.0) and \
                        dirs[k] * float(g1(ye, pv)[0]) > thr:
                    j = max(int(np.searchsorted(t, te)) - 1, 0)
                    h = lambda tt: float(g1(sol.sol(tt), pv)[0])
                    try:
                        tc = brentq(h, t[j], te, xtol=1e-14, rtol=1e-14)
                    except ValueError:
                        continue
                    if tc < best:
                        best, best_name = tc, name
                    break
        if best_name is None:
            ts.append(t[1:])
            xs.append(X[:, 1:])
            break
        xh = sol.sol(best) if sol.sol is not None else X[:, -1]
        keep = (t > t_now) & (t < best)
        ts.append(np.append(t[keep], best))
        xs.append(np.hstack([X[:, keep], xh[:, None]]))
        where_fn = fx.surfaces[best_name][2]
        if where_fn is not None and float(where_fn(xh, pv)[0]) < 0:
            # not this surface here: go on from the crossing, ignoring it for a moment
            x, t_now = xh, best
            skip[best_name] = best + 1e-9 * (1.0 + abs(best))
            continue
        hit_name = best_name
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


def _where(model: HybridModel, values: Mapping[str, float]) -> str:
    changed = [n for n in model.parameters if values[n] != model.parameters[n].default]
    return ", ".join(f"{n}={values[n]:.10g}" for n in changed) or "the default parameters"


def cycle_guess(model: HybridModel, segments: Sequence[tuple[str, str]], x: np.ndarray,
                values: Mapping[str, float], periods: int = 50, tol: float = 1e-7,
                name: str = "") -> np.ndarray:
    """Unknowns ``[x0_1, T_1, ..., x0_m, T_m]`` of a cycle with signature ``segments``,
    by simulating from ``x``.

    Repeats the signature until the start state repeats to ``tol`` (a stable orbit is
    approached; an unstable one is left to Newton's method from the first pass).

    Raises
    ------
    NoSolution
        If a segment never reaches its exit surface, or leaves through another one.
    """
    x = np.asarray(x, float)
    if x.shape != (len(model.state_names),) or not np.all(np.isfinite(x)):
        raise NoSolution(f"no {name} cycle at {_where(model, values)}: its guess must be a finite "
                         f"state of {len(model.state_names)} components, got {x!r}")
    first = None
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
        if first is None:
            first, gap0 = np.array(u), gap
        if gap <= tol * (1 + np.max(np.abs(x))):
            return np.array(u)          # a stable orbit, approached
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
