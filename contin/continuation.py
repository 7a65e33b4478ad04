"""The front door: follow branches, locate folds, trace folds in two parameters.

>>> from contin.models import drillstring
>>> from contin import continuation
>>> m = drillstring.pendulum(convention="printed")
>>> branches = continuation.follow(m, "Omega2", start=4.0, stop=7.0)
>>> branches["stick-slip"].special_points("fold")[0].parameters["Omega2"]   # 5.2262888049...

The algorithm is in :mod:`contin.pseudo_arclength`, the problems (one per
kind of object) in :mod:`contin.problems`, the flow maps in :mod:`contin.flow`.
"""
from __future__ import annotations

import dataclasses
import math
import numbers
from typing import Iterable, Mapping, Sequence

import casadi as ca
import numpy as np

from . import compiled
from . import pseudo_arclength as pal
from .branch import Branch, SpecialPoint
from .errors import (ConvergenceError, DegeneratePoint, ModelError, NoSolution, OptionError,
                     ParameterError)
from .flow import STIFF, IntegrationOptions, SegmentPlan
from .mesh import merged
from .model import CycleObject, HybridModel
from .options import ContinuationOptions
from .planning import _calibrated, planned
from .problems import Problem
from .problems.base import CHUNK, _Batched
from .problems.registry import PROBLEMS as _PROBLEMS, default as _default, problem  # noqa: F401
from .problems.segments import lower_bound_sx
from .summary import hermite_extrema
from .system import System

#: One computation at a time per process (:data:`contin.compiled.LOCK`), also for callers
#: that evaluate problems directly (e.g. :mod:`contin.refine`).
LOCK = _LOCK = compiled.LOCK
#: values tried between start and stop when the object exists at neither
SCAN = 8

# ---------------------------------------------------------------------- helpers
def _check_param(model: HybridModel, name: str) -> None:
    model.index(name)


def _interval(model: HybridModel, name: str, bounds: tuple[float, float] | None,
              caller: str) -> tuple[float, float]:
    """Checked ``(low, high)`` for ``name``: ``bounds``, or its whole allowed range."""
    q = model.parameters[name]
    if bounds is None:
        return q.closed_range()
    what = (f"{caller}: bounds of {name} must be two numbers (low, high), e.g. (4.0, 6.0); "
            f"got {bounds!r}")
    if isinstance(bounds, (str, bytes, dict)) or not hasattr(bounds, "__len__"):
        raise OptionError(what)
    try:
        if len(bounds) != 2:
            raise ValueError
        for b in bounds:
            if isinstance(b, (bool, np.bool_, str, bytes)) or not isinstance(b, numbers.Real):
                raise ValueError
        lo, hi = float(bounds[0]), float(bounds[1])
    except (TypeError, ValueError, IndexError):
        raise OptionError(what) from None
    if not lo < hi:
        raise OptionError(f"{caller}: bounds of {name} must satisfy low < high, got ({lo:g}, {hi:g})")
    return q.check(lo), q.check(hi)


def _bounds(model: HybridModel, name: str, start: float, stop: float) -> tuple[float, float]:
    """Both ends checked against the range and the model's conditions (ParameterError)."""
    for v in (start, stop):
        model.validate({name: v})
    return (min(float(start), float(stop)), max(float(start), float(stop)))


def _options(options, integration) -> tuple[ContinuationOptions, IntegrationOptions | None]:
    if options is not None and not isinstance(options, ContinuationOptions):
        raise OptionError(f"options must be a ContinuationOptions, got {type(options).__name__}")
    if integration is not None and not isinstance(integration, IntegrationOptions):
        raise OptionError(f"integration must be an IntegrationOptions, got {type(integration).__name__}")
    return options or _default(ContinuationOptions), integration




#: Most successive refinements of the integration at one point.
REFINEMENTS = 8

#: Points a re-planned trace may step back to re-solve under the new plan (the last accepted
#: point first) when Newton's method cannot meet its tolerance at the last one.
RESOLVE_BACK = 4


def _start(prob: Problem, values: Mapping[str, float], free: Sequence[str],
           opts: ContinuationOptions, pinned: Sequence[int] = (),
           u0: np.ndarray | None = None,
           spans: Mapping[str, float] | None = None) -> tuple[System, np.ndarray]:
    """The object at ``values`` by Newton's method from its guess (or ``u0``), with the
    integration refined until every segment meets the tolerance.

    Raises NoSolution if Newton fails or the solution is virtual (a terminal monitor
    not positive, or a watched surface or condition crossed inside a segment)."""
    where = ", ".join(f"{n}={values[n]:.10g}" for n in free)
    u = prob.guess(values) if u0 is None else np.asarray(u0, float)
    solved = False
    for _ in range(2 * REFINEMENTS + 1):
        system = System(prob, values, free, pinned, spans)
        if solved:
            y0, X = system.pack(u), None
        else:
            # plan the integration at the guess first (a stiff segment would not even
            # evaluate with the default explicit steps), then at the solution
            y0 = system.pack(u)
            X = system.evaluate(y0)[4]
            finer = planned(prob, u, system.params(y0), X)
            if finer is not None:
                prob = finer
                continue
        try:
            y0, _, M, X = pal.solve_at(system, y0, opts)
        except ConvergenceError as e:
            raise NoSolution(f"no {prob.obj_name} found at {where} ({e})") from None
        solved = True
        finer = planned(prob, y0[: system.n_u], system.params(y0), X)
        if finer is None:
            break
        prob, u = finer, y0[: system.n_u]
    else:
        raise NoSolution(f"no {prob.obj_name} at {where}: the integration does not meet its "
                         f"tolerance after {REFINEMENTS} refinements (IntegrationOptions.tolerance)")
    kink = prob.kink_at_start(y0[: system.n_u], system.params(y0))
    if kink:
        raise ModelError(f"{prob.obj_name} at {where}: {kink}")
    zero = coincident(system, y0, opts) if pinned else {}
    durations = [k for k in zero if system.monitors[k].terminal
                 and system.monitors[k].kind == "existence"]
    if durations:
        raise DegeneratePoint(_degenerate(system, durations, where))
    for k, (mon, v) in enumerate(zip(system.monitors, M)):
        if mon.terminal and not v > 0 and k not in zero:
            raise NoSolution(f"no {prob.obj_name} at {where}: the solution found is virtual "
                             f"({mon.message})")
    for w, v in zip(prob.watches, pal.watch_values(system, X)):
        if not v > 0:
            raise NoSolution(f"no {prob.obj_name} at {where}: the solution found is virtual "
                             f"({w.message})")
    return system, y0


def coincident(system: System, y0: np.ndarray, opts: ContinuationOptions) -> dict[int, float]:
    """The tracked monitors (indices into ``system.monitors``) that vanish at ``y0`` to
    rounding (:func:`contin.pseudo_arclength.rounding`, relative to each monitor's gradient),
    with their values: on a curve (``system.pinned``), those that vanish together with the
    pinned monitor at its start, a point of codimension two or a degenerate (e.g.
    symmetric) one.  A terminal monitor among them is on its boundary there, not virtual."""
    _, _, M, Mj, _ = system.evaluate(y0)
    level = pal.rounding(system, y0, Mj, opts)
    return {k: float(v) for k, v in enumerate(M) if abs(v) <= level[k]}


def _pinned_names(system: System) -> str:
    mons = [system.problem.monitors[k] for k in system.pinned]
    return " and ".join(f"{m.label} ({m.name})" for m in mons)


def _degenerate(system: System, ks: Sequence[int], where: str) -> str:
    """Why a curve is not started where the durations ``ks`` vanish with the pinned monitor."""
    prob = system.problem
    names = " and ".join(f"{system.monitors[k].label} ({system.monitors[k].name})" for k in ks)
    return (f"degenerate point at {where}: {names} {'vanish' if len(ks) > 1 else 'vanishes'} "
            f"together with the pinned {_pinned_names(system)} (a symmetric or degenerate "
            f"point: two test functions vanish at once, the solution is on both boundaries, "
            f"not virtual); the curve of {prob.obj_name} is not continued from it (continue the "
            f"point located on an object without the vanishing segment, or start where only "
            f"one of them vanishes)")


def _run(system: System, y0: np.ndarray, direction: float, limits: list[tuple[float, float]],
         opts: ContinuationOptions, end_points: bool = True,
         growth: float = 1.5, kept=None) -> tuple[System, pal.Trace]:
    """Trace from ``y0``; where a segment's error estimate exceeds the tolerance, rebuild
    the problem with the segments re-planned and go on from that point (``end_points``,
    ``growth``: see :func:`pseudo_arclength._trace`; a faster growth applies only while every
    segment keeps the default plan: where the integration had to be refined, the solution's
    structure changes along the branch, and shorter steps keep each re-plan local).
    ``kept``: a test of the trace, for a caller that keeps it only where the test holds
    (locate's look for a nearer point): the points traced with a coarser plan are checked
    under the final plan (:func:`_consistent`) only then."""
    if any(pl != SegmentPlan(system.problem.opts.steps) for pl in system.problem.plan):
        growth = 1.5
    tr = pal.trace(system, y0, direction, limits, opts, end_points=end_points, growth=growth)
    coarse = 0          # points traced with a coarser plan than the last
    idle, points = 0, len(tr.Y)
    while tr.stop_kind == "accuracy":
        # a plan moved with the solution (a mesh) may need re-planning all along a branch;
        # re-plans that gain no point are bounded
        idle = idle + 1 if len(tr.Y) <= points else 0
        points = len(tr.Y)
        if idle > REFINEMENTS:
            break
        # re-plan where the estimate grew too large, go on from the last accepted point
        z = tr.refine_at
        X = system.extras(z)
        try:
            finer = planned(system.problem, z[: system.n_u], system.params(z), X, along=True)
        except NoSolution as e:
            tr.stop_reason = str(e)
            break
        # at least as fine as the plan so far (a mesh moved with the solution keeps its old
        # short steps): every point traced stays a solution under the final plan
        if finer is not None:
            merged_ = _merged(system.problem, finer)
            if merged_ is not finer:
                # the merged plans' calibration at this point (the re-planned segments'
                # factors were measured here, the others' are kept)
                merged_ = _calibrated(merged_, z[: system.n_u], system.params(z), finer,
                                      measure=True)
            finer = merged_
        else:
            finer = system.problem
        # the last accepted point re-solved with the new plan; where Newton's method cannot
        # meet its tolerance there (a badly conditioned point: a long arc near a saddle),
        # an earlier point, the trace going on from it
        y1 = None
        for back in range(min(RESOLVE_BACK, len(tr.Y))):
            last = tr.Y[-1 - back]
            new = System(finer, system.model.pdict(system.params(last)), system.free,
                         system.pinned, system.spans)
            new.scale = system.scale.copy()     # same arclength units as the coarse piece
            try:
                y1, _, _, _ = pal.solve_at(new, last, opts)
                break
            except ConvergenceError:
                continue
        if y1 is None:
            tr.stop_reason += " (re-planned integration did not converge there)"
            break
        if back:
            k = len(tr.Y) - back
            tr = pal.Trace(tr.Y[:k], tr.newton_iterations[:k], [e for e in tr.events if e.index < k],
                           tr.stop_reason, tr.tangent, tr.stop_kind, tr.refine_at)
        left = opts.max_points - len(tr.Y) + 1
        if left < 2:
            tr.stop_reason = f"maximum number of points ({opts.max_points}) reached"
            tr.stop_kind = "max_points"
            break
        # the step length that reached the re-planned point goes on (no new ramp from
        # ContinuationOptions.step), unless the trace went back to an earlier point
        ramp = {} if back or tr.step is None else {"step": min(opts.max_step, max(opts.min_step, tr.step))}
        rest = pal.trace(new, y1, direction, limits, dataclasses.replace(opts, max_points=left, **ramp),
                         along=tr.tangent, end_points=end_points)
        n = len(tr.Y) - 1            # rest starts at the last accepted point, re-solved
        events = [e for e in tr.events if e.index < n] + \
                 [dataclasses.replace(e, index=e.index + n) for e in rest.events]
        tr = pal.Trace(tr.Y[:n] + rest.Y, tr.newton_iterations[:n] + rest.newton_iterations,
                       events, rest.stop_reason, rest.tangent, rest.stop_kind, rest.refine_at,
                       rest.step)
        coarse = max(coarse, n)
        system = new
    if coarse and (kept is None or kept(tr)):
        tr = _consistent(system, tr, coarse)
    return system, tr


#: Largest distance (relative Newton update, :meth:`System.defect`) of a point from a solution
#: under the branch's final integration plan: the bound its branch file is checked against
#: when loaded (branch.RESIDUAL_TOL).
CONSISTENT = 1e-6


def _consistent(system: System, tr: pal.Trace, coarse: int) -> pal.Trace:
    """The trace up to the first of its first ``coarse`` points (traced with a coarser
    integration plan) that is not a solution under the final plan: there the coarse
    integration's error was larger than its estimate said (e.g. a long arc near a saddle,
    whose sensitivity amplifies local errors), and nothing beyond it is kept."""
    for i in range(coarse):
        r = system.defect(tr.Y[i])
        if not r <= CONSISTENT:
            if i == 0:
                break                       # the start itself: keep it, as solved before
            events = [e for e in tr.events if e.index < i]
            return pal.Trace(tr.Y[:i], tr.newton_iterations[:i], events,
                             f"the integration is not accurate enough beyond "
                             f"{pal.where(system, tr.Y[i - 1])}: under the re-planned "
                             f"integration the next point is off by {r:.3g} (relative; its "
                             f"error estimate did not see it: IntegrationOptions.tolerance)",
                             tr.tangent, "accuracy")
    return tr


def _was_interrupted(tr: pal.Trace) -> bool:
    return tr.stop_kind == "interrupted"


def _join(back: pal.Trace, ahead: pal.Trace) -> pal.Trace:
    """One trace from two traced from the same point in opposite directions:
    ``back`` reversed, then ``ahead``."""
    n = len(back.Y)
    events = [dataclasses.replace(e, index=n - 1 - e.index) for e in back.events] + \
             [dataclasses.replace(e, index=e.index + n - 1) for e in ahead.events]
    kind = "interrupted" if "interrupted" in (back.stop_kind, ahead.stop_kind) else ahead.stop_kind
    return pal.Trace(back.Y[::-1] + ahead.Y[1:],
                     back.newton_iterations[::-1] + ahead.newton_iterations[1:],
                     sorted(events, key=lambda e: e.index),
                     f"low end: {back.stop_reason}; high end: {ahead.stop_reason}", stop_kind=kind)


def _work(system: System) -> int:
    """Total macro steps of a system's problem (the most finely integrated serves point data)."""
    return sum(pl.steps * (2 if pl.scheme == STIFF else 1) for pl in system.problem.plan)


def _merged(a: Problem, b: Problem) -> Problem:
    """The problem whose every segment plan is at least as fine as ``a``'s and ``b``'s
    (:func:`contin.mesh.merged`); ``a`` or ``b`` itself where that one already is."""
    plans = tuple(merged(x, y) for x, y in zip(a.plan, b.plan))
    if plans == tuple(b.plan):
        return b
    if plans == tuple(a.plan):
        return a
    return problem(a.model, a.obj_name, a.opts, plans)


def _finest(*systems: System) -> System:
    """A system for the point data of points traced by ``systems`` (the same problem with
    different integration plans): their finest, or one with their plans merged."""
    best = max(systems, key=_work)
    prob = best.problem
    for s in systems:
        prob = _merged(prob, s.problem)
    if prob is best.problem:
        return best
    if any(s.problem.calibration is not None for s in systems):
        # a segment keeps the calibration of a system whose plan it has, a merged one the
        # largest of theirs (finer than each: its error is not above theirs)
        own = [s.problem.calibration or (1.0,) * len(prob.plan) for s in systems]
        factors = []
        for i, pl in enumerate(prob.plan):
            same = [k[i] for k, s in zip(own, systems) if s.problem.plan[i] == pl]
            factors.append(max(same) if same else max(k[i] for k in own))
        prob = prob.calibrated(factors)
    new = System(prob, best.model.pdict(best.p), best.free, best.pinned, best.spans)
    new.scale = best.scale.copy()
    return new


#: Below this lower bound of a watch at the dense samples the exact interior minimum is
#: computed (a point is virtual where that is below -1e-8; the margin keeps every decision
#: near the threshold on the exact minimum)
_DENSE_BOUND = -0.5e-8


def _dense_watch_function(prob: Problem) -> dict:
    """The problem's dense watch values ``H`` (a pruned twin of its point data) and a lower
    bound of each watch's interior minimum from them (:func:`lower_bound_sx`), as one
    function (compiled like the point data), with its mapped twins by size."""
    fns = prob._dense_watch
    if fns is None:
        def build() -> ca.Function:
            pd = prob.pointdata
            ins = pd.sx_in()
            H = pd.call(ins)[pd.index_out("H")]
            bounds, c = [], 0
            for w, n in zip(prob.watches, prob.dense_watch_nodes):
                v, r, t = H[c:c + n].T, H[c + n:c + 2 * n].T, H[c + 2 * n:c + 3 * n].T
                bounds.append(lower_bound_sx(t, v, r, w.own_exit))
                c += 3 * n
            return ca.Function(prob.point_name + "_dense_watch", ins, [H, ca.vertcat(*bounds)],
                               ["u", "p"], ["H", "bounds"])
        # the key names what the function is made of (its builder's source is not hashed)
        fns = prob._dense_watch = {"fn": compiled.cached(
            build, *prob._identity(), "dense watch values and their lower bounds, v1",
            name=prob.point_name + "_dense_watch")}
    return fns


def _dense_minima(prob: Problem, U: np.ndarray, P: np.ndarray) -> np.ndarray:
    """A value per point (rows of ``U``, ``P``) that is below -1e-8 exactly where the
    smallest interior value of a watch (surfaces, conditions) inside a segment at the dense
    orbit samples is: a virtual point (the orbit crosses a surface inside a segment).
    Exact minima are computed only where the watches' lower bounds come near zero."""
    npts = len(U)
    if not prob.watches:
        return np.ones(npts)
    fns = _dense_watch_function(prob)
    out = []
    for a0 in range(0, npts, 4 * CHUNK):       # memory bounded on long branches
        b0 = min(npts, a0 + 4 * CHUNK)
        # calls of CHUNK points, the rest in powers of two (as Problem.batch_pointdata)
        Hs, Ls, a = [], [], a0
        while a < b0:
            size = min(CHUNK, 1 << ((b0 - a).bit_length() - 1))
            if size not in fns:
                fns[size] = _Batched(fns["fn"].map(size))
            H, L = fns[size](U[a:a + size], P[a:a + size])
            Hs.append(H)
            Ls.append(L)
            a += size
        L = Ls[0] if len(Ls) == 1 else np.hstack(Ls)
        low = L.min(axis=0)
        near = ~(low > _DENSE_BOUND)          # NaN too
        if np.any(near):
            H = Hs[0] if len(Hs) == 1 else np.hstack(Hs)
            low[near] = prob.watch_minima(H[:, near], dense=True)[0].min(axis=0)
        out.append(low)
    return np.concatenate(out)


def _point_data(prob: Problem, U: np.ndarray, P: np.ndarray, rows=None,
                stability: bool = True) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
    """Summaries (segment times, error estimates, observables' extrema and start values),
    stability and multipliers of the points ``rows`` (default: all) of ``U``, ``P``; without
    ``stability``, the summaries alone (stability and multipliers None)."""
    with _LOCK:
        if rows is not None:
            U, P = U[rows], P[rows]
        npts = len(U)
        nobs = len(prob.observable_names)
        hi, lo, start, stable, M, E = [], [], [], [], [], []
        # point data in blocks, so that memory does not grow with the samples of long branches
        for a in range(0, npts, 4 * CHUNK):
            X, t, G, Gd, S, H, Ek = prob.batch_pointdata(U[a:a + 4 * CHUNK], P[a:a + 4 * CHUNK],
                                                         stability)
            n = min(npts - a, 4 * CHUNK)
            ncol = X.shape[1] // n
            nS = S.shape[1] // n
            # observables' extrema over the whole orbit, all points at once: arrays
            # (n_obs, points, samples), the segments' samples one after another.  Each
            # segment's times start from 0, so the step from one segment's last sample to
            # the next one's first is never positive: hermite_extrema takes no interval
            # across a segment boundary (a jump at a reset)
            G3 = G.reshape(nobs, n, ncol)
            Gd3 = Gd.reshape(nobs, n, ncol)
            h, l = hermite_extrema(np.broadcast_to(t.reshape(1, n, ncol), G3.shape), G3, Gd3)
            hi.append(h)
            lo.append(l)
            start.append(G3[:, :, 0])
            if stability:
                st, mu = prob.stabilities(S.reshape(S.shape[0], n, nS).transpose(1, 0, 2))
                stable.append(st)
                M.append(mu)
            E.append(Ek.reshape(Ek.shape[0], n))
        hi, lo, start = np.hstack(hi), np.hstack(lo), np.hstack(start)
        stable, M = (np.concatenate(stable), np.vstack(M)) if stability else (None, None)
        E = np.hstack(E)
        summaries = dict(prob.scalar_columns(U))
        calib = prob.calibration or (1.0,) * len(prob.segment_labels)
        for j, label in enumerate(prob.segment_labels):
            # the estimate the tolerance is compared with (Problem.errors: calibrated)
            summaries[f"error:{label}"] = E[j] * calib[j]
        for j, name in enumerate(prob.observable_names):
            summaries[f"{name}_max"] = hi[j]
            summaries[f"{name}_min"] = lo[j]
            summaries[f"{name}_start"] = start[j]
        return summaries, stable, M


def _meaningless(prob, events: list) -> list:
    """``events`` without the sign changes of monitors reported where they have no meaning:
    at the point of a terminal event of a monitor they are undefined at
    (``Monitor.undefined_at``), e.g. a multiplier test function at the tangential arrival
    that ends a branch, where the saltation matrix divides by the arrival rate (its
    multipliers there are round-off, and their blow-up next to it changes the test
    function's sign).  A zero located at a point before it stays."""
    undefined = {mon.name: set(mon.undefined_at) for mon in prob.monitors if mon.undefined_at}
    if not undefined:
        return list(events)
    ends = {}
    for ev in events:
        if ev.terminal:
            ends.setdefault(ev.index, set()).add(ev.monitor)
    return [ev for ev in events
            if not (ev.monitor in undefined and undefined[ev.monitor] & ends.get(ev.index, set()))]


def _make_branch(system: System, tr: pal.Trace, seed: int = 0) -> Branch:
    prob = system.problem
    model = system.model
    Y = np.array(tr.Y)
    U = Y[:, : system.n_u]
    P = np.tile(system.p, (len(Y), 1))
    P[:, system.free_idx] = Y[:, system.n_u:]
    npts = len(Y)
    # every watch (surfaces, conditions) inside every segment, at the dense samples
    Hmin = _dense_minima(prob, U, P)
    stop_reason = tr.stop_reason
    # virtual points (a guard crossed inside a segment): keep the run around the seed
    bad = np.nonzero(Hmin < -1e-8)[0]
    first = int(bad[bad < seed].max()) + 1 if np.any(bad < seed) else 0
    keep = int(bad[bad >= seed].min()) if np.any(bad >= seed) else npts
    events = _meaningless(prob, tr.events)
    labels = [""] * npts
    for ev in events:
        labels[ev.index] = ev.label
    for where in ([first - 1] if first > 0 else []) + ([keep] if keep < npts else []):
        p = P[where]
        stop_reason = ("orbit crosses a switching surface inside a segment (virtual beyond here) at "
                       + ", ".join(f"{n}={p[i]:.10g}" for n, i in zip(system.free, system.free_idx))
                       + "; " + stop_reason)
    sl = slice(first, keep)
    Uk, Pk = U[sl].copy(), P[sl].copy()
    if keep > first:
        # the summaries, stability and multipliers are computed on first use (only the
        # special points' summaries now): Branch.summaries, .stable, .multipliers
        lazy, data = (lambda rows, stability=True: _point_data(prob, Uk, Pk, rows, stability)), \
            (None, None, None)
    else:
        summaries, stable, M = _point_data(prob, U, P)
        lazy, data = None, ({k: v[sl] for k, v in summaries.items()}, stable[sl], M[sl])
    b = Branch(model=model.name, variant=model.variant, object=prob.obj_name, kind=prob.kind,
               free=system.free, parameter_names=list(model.parameters),
               unknown_names=prob.unknown_names, P=P[sl], U=U[sl],
               summaries=data[0], stable=data[1], multipliers=data[2],
               newton_iterations=tr.newton_iterations[sl], labels=labels[sl], special=[],
               stop_reason=stop_reason, problem=prob, pointdata=lazy)
    if any(pl != SegmentPlan(prob.opts.steps) for pl in prob.plan):
        # a refined integration: kept with the branch (and its files), so that a loaded
        # branch re-checks and draws its points with the plan they were computed with
        b.meta["plan"] = [str(pl) for pl in prob.plan]
    for ev in events:
        if first <= ev.index < keep:
            guess = None
            if ev.guess is not None:
                gp = system.p.copy()
                gp[system.free_idx] = ev.guess[system.n_u:]
                guess = (ev.guess[:system.n_u], gp)
            sp = b._special(ev.index - first, ev.label, ev.kind, ev.message, ev.monitor,
                            located=ev.located, guess=guess)
            if not ev.located and sp.data.get("located") is not True:
                sp.data["located"] = False          # found between two points, not located
            b.special.append(sp)
    return b


# ---------------------------------------------------------------------- public API
def branch(model: HybridModel, obj: str, param: str, start: float | None = None,
           stop: float | None = None, options: ContinuationOptions | None = None,
           integration: IntegrationOptions | None = None) -> Branch:
    """Follow object ``obj`` in parameter ``param`` from ``start`` towards ``stop``
    (see :func:`_branch`)."""
    with _LOCK:
        return _branch(model, obj, param, start, stop, options, integration)


def _branch(model: HybridModel, obj: str, param: str, start: float | None = None,
            stop: float | None = None, options: ContinuationOptions | None = None,
            integration: IntegrationOptions | None = None,
            until: str | None = None, strict_ends: bool = True,
            starts: dict | None = None, growth: float = 1.5) -> Branch:
    """Follow object ``obj`` in parameter ``param`` from ``start`` towards ``stop``.

    ``starts`` (optional) keeps the solution found at ``start`` for another call from the
    same start (``locate`` traces both ways from one solution).

    The other parameters keep the model's base values.  Where the object
    does not exist at ``start`` the branch is sought from ``stop`` instead
    (traced towards ``start``), then at ``SCAN`` values in between (traced
    towards ``stop``).  The branch ends at ``stop``, at a terminal
    special point (e.g. the non-smooth fold), where the corrector fails, or
    after ``options.max_points``; ``Branch.stop_reason`` says which.

    Raises
    ------
    ParameterError
        Unknown parameter, or ``start``/``stop`` outside its allowed range.
    NoSolution
        The object exists at neither end.
    """
    options, integration = _options(options, integration)
    _check_param(model, param)
    start = model.values[param] if start is None else start
    if stop is None:
        raise OptionError("branch: stop is required (the value of the parameter where to end)")
    if strict_ends:
        lo, hi = _bounds(model, param, start, stop)
    else:       # an end beyond the model's conditions: the branch stops where it leaves them
        q = model.parameters[param]
        lo, hi = sorted((q.check(start), q.check(stop)))
    if lo == hi:
        raise OptionError(f"branch: start and stop of {param} are equal ({start:g})")
    prob = problem(model, obj, integration)
    # the object at start; else at stop (traced back); else at the first of a few values
    # in between where it exists (traced both ways)
    if start > 0 and stop > 0 and max(start, stop) / min(start, stop) > 10:
        between = np.geomspace(start, stop, SCAN + 2)[1:-1]
    else:
        between = np.linspace(start, stop, SCAN + 2)[1:-1]
    near = [start + f * (stop - start) for f in (1e-3, 1e-2)]     # just off start first
    seeds = [(start, stop), (stop, start)] + [(float(v), stop) for v in [*near, *between]]
    first: NoSolution | None = None
    for k, (seed, towards) in enumerate(seeds):
        try:
            values = model.validate({param: seed})
            if k == 0 and starts is not None and seed in starts:
                system, y0 = starts[seed]
            else:
                system, y0 = _start(prob, values, [param], options, spans={param: hi - lo})
                if k == 0 and starts is not None:
                    starts[seed] = (system, y0)
        except (NoSolution, ParameterError) as e:
            first = first or (e if isinstance(e, NoSolution) else None)
            continue
        direction = 1.0 if towards > seed else -1.0
        break
    else:
        raise first or NoSolution(f"no {obj} between {param}={start:g} and {stop:g}")
    if k < 2:
        return _make_branch(*_run(system, y0, direction, [(lo, hi)], options, growth=growth))
    back_system, back = _run(system, y0, -direction, [(lo, hi)], options, growth=growth)
    if _was_interrupted(back) or (until and any(
            e.label == until or (until == _DEFAULT_UNTIL and _is_default_label(e.label, e.kind))
            for e in back.events)):
        # Ctrl-C, or the caller wants the special point `until`, found between start and seed
        tr = _join(back, pal.Trace([y0], [0], [], "not traced"))
        tr.stop_reason = f"towards {param}={start:g}: {back.stop_reason}; towards {param}={stop:g}: not traced"
        return _make_branch(back_system, tr, seed=len(back.Y) - 1)
    ahead_system, ahead = _run(system, y0, direction, [(lo, hi)], options, growth=growth)
    finest = _finest(ahead_system, back_system)
    tr = _join(back, ahead)
    tr.stop_reason = (f"towards {param}={start:g}: {back.stop_reason}; "
                      f"towards {param}={stop:g}: {ahead.stop_reason}")
    return _make_branch(finest, tr, seed=len(back.Y) - 1)


def follow(model: HybridModel, param: str, start: float | None = None, stop: float | None = None,
           objects: Iterable[str] | None = None, options: ContinuationOptions | None = None,
           integration: IntegrationOptions | None = None) -> dict[str, Branch]:
    """Branches of several objects (default: all the model declares) in ``param``.

    Objects that exist nowhere on the interval are left out of the result;
    :func:`branch` raises for them instead.
    """
    if isinstance(objects, str):
        objects = [objects]
    names = list(model.objects) if objects is None else list(objects)
    out: dict[str, Branch] = {}
    for name in names:
        try:
            out[name] = branch(model, name, param, start, stop, options, integration)
        except NoSolution:
            if objects is not None and len(names) == 1:
                raise
            continue
        if out[name].interrupted:
            break                      # Ctrl-C: return what was computed
    return out


def _default_object(model: HybridModel) -> str:
    cycles = [n for n, d in model.objects.items() if isinstance(d, CycleObject)]
    if not cycles:
        raise ParameterError(f"model {model.name} declares no cycle object; pass obj= "
                             f"(objects: {', '.join(model.objects) or 'none'})")
    return cycles[0]


def _search_interval(model: HybridModel, param: str, bounds, caller: str) -> tuple[float, float, bool]:
    """``(low, high, strict)``: the user's bounds, or the allowed range with an infinite end
    replaced by a finite one far out from the base value (searched outward)."""
    if bounds is not None:
        lo, hi = _interval(model, param, bounds, caller)
        return lo, hi, True
    q = model.parameters[param]
    lo, hi = q.closed_range()
    base = model.values[param]
    reach = 1e3 * max(1.0, abs(base))
    if not math.isfinite(hi):
        hi = base + reach
    if not math.isfinite(lo):
        lo = base - reach
    return lo, hi, False


def _is_default_label(label: str, kind: str) -> bool:
    return kind == "non-smooth"


def locate(model: HybridModel, param: str, label: str | None = None, obj: str | None = None,
           bounds: tuple[float, float] | None = None,
           options: ContinuationOptions | None = None,
           integration: IntegrationOptions | None = None) -> SpecialPoint:
    """The special point ``label`` nearest to the base value of ``param`` on the branch of
    ``obj`` through it (sought upwards, then downwards as far), within ``bounds`` (default: the allowed range,
    searched outward from the base value, also where it is infinite).  Where the object
    does not exist at the base value, the one nearest to it (the object is sought just
    off the base value first).

    ``obj`` defaults to the model's first cycle object; ``label`` to the first
    non-smooth special point met (the tangency of a surface, e.g. ``"fold"`` for the
    drill-string or ``"grazing"`` for an impact oscillator, or the touching of a
    surface inside a segment).  The point returned lies inside ``bounds``.

    Raises
    ------
    NoSolution
        No such point in the range (the message says how each direction ended).
    """
    with _LOCK:
        return _locate(model, param, label, obj, bounds, options, integration)


def _locate(model, param, label, obj, bounds, options, integration) -> SpecialPoint:
    _check_param(model, param)
    if label is not None and (not isinstance(label, str) or not label):
        raise OptionError(f"locate: label must be a non-empty string, got {label!r}")
    obj = _default_object(model) if obj is None else obj
    problem(model, obj, integration)            # unknown object: ParameterError now
    base = model.values[param]
    lo, hi, strict = _search_interval(model, param, bounds, "locate")
    reasons = []
    found: list[SpecialPoint] = []
    start = min(max(base, lo), hi)
    what = label or "non-smooth special point"

    def wanted(b: Branch) -> list[SpecialPoint]:
        pts = [sp for sp in b.special if (sp.label == label if label else
                                          _is_default_label(sp.label, sp.kind))]
        lost = [sp for sp in pts if sp.data.get("located") is False]
        if lost:
            reasons.append(f"a {lost[0].label} was found near {param}={lost[0].value:.10g} but "
                           f"its location did not converge")
        pts = [sp for sp in pts if sp.data.get("located") is not False]
        inside = [sp for sp in pts if lo - 1e-12 * max(1, abs(lo)) <= sp.value
                  <= hi + 1e-12 * max(1, abs(hi))]
        # each with the special points met on the way to it (SpecialPoint.passed): those
        # before it in the branch's order
        order = {id(o): k for k, o in enumerate(b.special)}
        return [dataclasses.replace(sp, passed=tuple(
            o for o in b.special if order[id(o)] < order[id(sp)] and o.index <= sp.index
            and o.kind != "bound")) for sp in inside]

    upwards: SpecialPoint | None = None       # met upwards from a base where the object exists
    starts: dict = {}                         # the solution at the base, for both directions
    for stop in (hi, lo):
        if upwards is not None and stop < start:
            # downwards only as far, for one nearer the base
            stop = max(lo, start - abs(upwards.value - start))
        if stop == start:
            continue
        if upwards is not None and start in starts:
            # a look downwards from the same solution: the branch is made only if the
            # trace meets such a point (point data is most of a short branch's cost)
            system, y0 = starts[start]
            met = lambda tr: any(e.label == label if label else _is_default_label(e.label, e.kind)
                                 for e in tr.events)
            final, tr = _run(system, y0, -1.0, [(stop, start)], options or _default(ContinuationOptions),
                             end_points=False, growth=LOCATE_GROWTH, kept=met)
            if _was_interrupted(tr):
                raise KeyboardInterrupt(tr.stop_reason)
            if not met(tr):
                continue
            b = _make_branch(final, tr)
            found.extend(wanted(b)[:1])
            continue
        try:
            b = _branch(model, obj, param, start, stop, options, integration,
                        until=label or _DEFAULT_UNTIL, strict_ends=strict, starts=starts,
                        growth=LOCATE_GROWTH)
        except NoSolution as e:
            reasons.append(str(e))
            continue
        if b.interrupted:
            raise KeyboardInterrupt(b.stop_reason)
        sp = wanted(b)
        if sp:
            nearest = min(sp, key=lambda s: abs(s.value - start))
            if b.values()[0] == start and stop > start:
                upwards = nearest
            found.append(nearest)
        else:
            reasons.append(f"towards {param}={stop:g}: {b.stop_reason}")
    if found:
        return min(found, key=lambda s: abs(s.value - start))
    raise NoSolution(f"no {what} of {obj} in {param} within [{lo:.10g}, {hi:.10g}]: " + "; ".join(reasons))


#: Step growth of locate's traces after an easy corrector (a branch's own: 1.5): locate keeps
#: only the special point, not the points on the way to it
LOCATE_GROWTH = 2.0

#: ``until`` marker of _branch: stop at the first non-smooth special point, whatever its label
_DEFAULT_UNTIL = "\0non-smooth"


def locate_fold(model: HybridModel, param: str, bounds: tuple[float, float] | None = None,
                obj: str | None = None, label: str = "fold",
                options: ContinuationOptions | None = None,
                integration: IntegrationOptions | None = None) -> SpecialPoint:
    """:func:`locate` with ``label="fold"`` (the drill-string's non-smooth fold) by default."""
    return locate(model, param, label, obj, bounds, options, integration)


def curve(model: HybridModel, point: SpecialPoint, param: str,
          bounds: tuple[float, float] | None = None, direction: int = 0,
          options: ContinuationOptions | None = None,
          integration: IntegrationOptions | None = None) -> Branch:
    """A located special point (fold, Hopf, fold of cycles, period doubling, torus,
    grazing or non-smooth fold) continued in a second parameter by its defining system,
    with the codimension-two points met on it: see :func:`contin.curves.curve`."""
    from . import curves
    return curves.curve(model, point, param, bounds, direction, options, integration)


def fold_curve(model: HybridModel, fold: SpecialPoint, param: str,
               bounds: tuple[float, float] | None = None, direction: int = 0,
               options: ContinuationOptions | None = None,
               integration: IntegrationOptions | None = None) -> Branch:
    """Continue a located special point (e.g. the non-smooth fold) in a second parameter:
    :func:`curve` (the name of the first release).

    Returns
    -------
    Branch
        Free parameters ``[param, fold parameter]``; ``meta["exists_side"]`` says
        on which side of the curve (in the fold parameter) the object exists.
    """
    return curve(model, fold, param, bounds, direction, options, integration)


def switch(model: HybridModel, point: SpecialPoint, stop: float | None = None, **kw) -> Branch:
    """The branch that emanates from a located special point (a Hopf point: the cycles born
    there; a period doubling: the doubled cycle; a branch point: the other branch), followed
    to ``stop``: see :func:`contin.switching.switch` for the keywords."""
    from .switching import switch as _switch
    return _switch(model, point, stop, **kw)
