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
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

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


def _fns(model: HybridModel, mode: str):
    """Fast numerical callables of a mode: field, transition, reset; and per surface
    (cached on the model) its guard and the guard's rate along this mode's flow."""
    cache = model.__dict__.setdefault("_sim_cache", {})
    if mode not in cache:
        x, p = model.x, model.psym
        ev = lambda e: Evaluator(ca.Function("e", [x, p], [ca.densify(ca.vertcat(e))]))
        field = model.modes[mode].field
        tr = model.transitions.get(mode)
        reset = ev(tr.reset) if tr is not None else None
        guards = {name: (ev(s.guard), ev(ca.jtimes(s.guard, x, field)))
                  for name, s in model.surfaces.items()}
        rate = ev(ca.norm_fro(ca.jacobian(field, x)))
        cache[mode] = (ev(field), tr, reset, guards, rate)
    return cache[mode]


def segment(model: HybridModel, mode: str, x0: np.ndarray, values: Mapping[str, float],
            t_max: float, backward: bool = False, surface: str | None = None,
            rtol: float = 1e-11, atol: float = 1e-11, t0: float = 0.0,
            direction: int | None = None, settle: float = 0.0,
            periods: float = 0.0) -> Segment:
    """Integrate ``mode`` from ``x0`` until its exit surface (or ``surface``) is crossed.

    The crossing direction is the surface's declared one, in forward time
    (``direction`` overrides it: the sign of the guard's change in the
    integration time).  With ``settle > 0`` the integration also stops where the
    vector field has fallen below ``settle`` times its initial size (the orbit
    is coming to rest at an equilibrium).  Returns the segment; ``ended_on`` is None
    when ``t_max`` (s) passed without a crossing.
    """
    f, tr, _, guards, rate = _fns(model, mode)
    pv = model.pvec(values)
    if periods:
        # no more than `periods` natural periods 2 pi / |f_x|: an orbit still on its way
        # after that many oscillations is taken as never arriving
        r = float(rate(np.asarray(x0, float), pv)[0])
        if r > 0:
            t_max = min(t_max, periods * 2 * np.pi / r)
    if surface is None:
        surface = tr.surface if tr is not None else None
    sgn = -1.0 if backward else 1.0
    events = []
    rhs = lambda t, y: sgn * f(y, pv)
    d_eff = 0
    if surface is not None:
        s = model.surfaces[surface]
        g1, gdot1 = guards[surface]
        g = lambda y, q: g1(y, q)[0]
        gdot = lambda y, q: gdot1(y, q)[0]
        d_eff = s.direction * sgn if direction is None else direction
        ev = lambda t, y: float(g(y, pv))
        ev.terminal = True
        ev.direction = d_eff
        # a shallow crossing can fall inside one step (both step ends on the approach
        # side): the guard's turning points towards the surface are always seen
        turn = lambda t, y: sgn * float(gdot(y, pv))
        turn.terminal = False
        turn.direction = -d_eff
        events += [ev, turn]
    # an orbit that runs off to infinity never reaches the surface either
    big = 1e8 * (1.0 + float(np.max(np.abs(x0))))
    escape = lambda t, y: float(np.max(np.abs(y))) - big
    escape.terminal = True
    escape.direction = 1
    events.append(escape)
    if settle:
        # an orbit that comes to rest at an equilibrium never reaches the surface: stop there
        scale = 1.0 + float(np.max(np.abs(rhs(0.0, np.asarray(x0, float)))))
        rest = lambda t, y: float(np.max(np.abs(rhs(t, y)))) - settle * scale
        rest.terminal = True
        rest.direction = -1
        events.append(rest)
    sol = solve_ivp(rhs, (0.0, t_max), np.asarray(x0, float),
                    method="DOP853", rtol=rtol, atol=atol, events=events or None,
                    dense_output=surface is not None)
    t = sol.t.copy()
    x = sol.y.copy()
    hit = surface is not None and len(sol.t_events[0]) > 0
    t_hit = sol.t_events[0][0] if hit else np.inf
    if surface is not None:
        thr = 1e-9 * (1.0 + abs(float(g(x[:, 0], pv))))
        for te, ye in zip(sol.t_events[1], sol.y_events[1]):
            if te >= t_hit:
                break
            if te > 1e-9 and d_eff * float(g(ye, pv)) > thr:   # turning point beyond the surface
                k = max(int(np.searchsorted(t, te)) - 1, 0)
                h = lambda tt: float(g(sol.sol(tt), pv))
                t_hit = brentq(h, t[k], te, xtol=1e-14, rtol=1e-14)
                hit = True
                keep = t < t_hit
                t = np.append(t[keep], t_hit)
                x = np.hstack([x[:, keep], sol.sol(t_hit)[:, None]])
                break
        else:
            if hit:
                t[-1] = sol.t_events[0][0]
                x[:, -1] = sol.y_events[0][0]
    return Segment(mode, t0 + sgn * t, x, surface if hit else None)


#: Longest segment a guess may simulate, s; a surface not reached by then is never reached.
T_MAX = 1e3
#: Tolerance of the simulations that make initial guesses (Newton's method refines them).
GUESS_TOL = 1e-9
#: Natural periods a guess simulation may take to reach its surface.
GUESS_PERIODS = 300.0


def _where(model: HybridModel, values: Mapping[str, float]) -> str:
    changed = [n for n in model.parameters if values[n] != model.parameters[n].default]
    return ", ".join(f"{n}={values[n]:.10g}" for n in changed) or "the default parameters"


def cycle_guess(model: HybridModel, modes: Sequence[str], x: np.ndarray,
                values: Mapping[str, float], periods: int = 50, tol: float = 1e-7,
                name: str = "") -> np.ndarray:
    """Unknowns ``[x0_1, T_1, ..., x0_m, T_m]`` of a cycle, by simulating from ``x``.

    Repeats the mode sequence until the start state repeats to ``tol``.

    Raises
    ------
    NoSolution
        If a segment never reaches its exit surface.
    """
    t_max = T_MAX
    for _ in range(periods):
        u = []
        start = x.copy()
        for mode in modes:
            seg = segment(model, mode, x, values, t_max, rtol=GUESS_TOL, atol=GUESS_TOL,
                          settle=1e-4, periods=GUESS_PERIODS)
            if seg.ended_on is None:
                raise NoSolution(f"no {name} cycle at {_where(model, values)}: mode {mode} started at "
                                 f"{np.array2string(x, precision=6)} never reaches its exit surface")
            u += list(x) + [seg.t[-1] - seg.t[0]]
            reset = _fns(model, mode)[2]
            x = reset(seg.x[:, -1], model.pvec(values))
        if np.max(np.abs(x - start)) <= tol * (1 + np.max(np.abs(x))):
            break
    return np.array(u)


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
    through the declared transitions."""
    out: list[Segment] = []
    t = 0.0
    x = np.asarray(x0, float)
    pv = model.pvec(values)
    for _ in range(max_switches):
        seg = segment(model, mode, x, values, t_end - t, t0=t, **kw)
        out.append(seg)
        t = seg.t[-1]
        if seg.ended_on is None or t >= t_end:
            break
        _, tr, reset, _, _ = _fns(model, mode)
        x = reset(seg.x[:, -1], pv)
        mode = tr.target
    return out
