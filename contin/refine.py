"""Newton refinement of a located special point at new parameter values (warm starts).

A special point that is the zero of a test function (the non-smooth fold: the cycle's
tangential arrival) solves the *defining system* ``[F(u, p); M_k(u, p)] = 0``: the
object's residual plus the pinned monitor, with the located parameter free -- as many
equations as unknowns ``(u, p_located)``.  From the point located at nearby parameter
values, Newton's method on this square system converges in two or three iterations
(about 0.3 ms for the drill-string cycle) instead of a new branch from scratch (a
``locate``, several milliseconds).

An orbit that touches a watched surface or condition *inside* a segment (e.g. the
grazing of an impact oscillator's non-impacting orbit, monitor ``watch[segment:name]``)
has the defining system ``[F; c(u, p, tau); dc/dt(u, p, tau)] = 0`` with the touching
time ``tau`` one more unknown; it is refined by :func:`contin.pseudo_arclength.touch`
from the neighbour's point and the interior minimum of the watch there.

For a monitor's zero the square system is a :class:`contin.system.System` with two free parameters --
``[held, located]`` -- and the held one fixed by the bordering equation
``p_held = value`` (exactly :func:`contin.pseudo_arclength.solve_at`), so the engine's
kernel, Jacobians and Newton solver are reused unchanged.

A refined point is accepted only if it is an actual point of the object: Newton must
converge, the integration must meet its tolerance (the problem is refined as the engine
does), the other terminal monitors (the remaining transversality conditions, the segment
durations) and the other watches must be positive, the parameters admissible and the
located value inside the bounds.  Otherwise :class:`Locator` falls
back to a full ``locate``.
"""
from __future__ import annotations

import dataclasses
from typing import Mapping, Sequence

import numpy as np

from . import continuation, planning
from . import pseudo_arclength as pal
from .errors import ConvergenceError, NoSolution, ParameterError
from .model import CycleObject, HybridModel
from .options import ContinuationOptions
from .system import System


def locate(model: HybridModel, param: str, label: str | None = None, obj: str | None = None,
           bounds=None, options: ContinuationOptions | None = None):
    """The engine's ``locate`` (cold): the first special point ``label`` from the base value."""
    fn = getattr(continuation, "locate", None)
    if fn is not None:
        return fn(model, param, label=label, obj=obj, bounds=bounds, options=options)
    return continuation.locate_fold(model, param, bounds=bounds, obj=obj, label=label or "fold",
                                    options=options)


def default_object(model: HybridModel) -> str:
    cycles = [n for n, d in model.objects.items() if isinstance(d, CycleObject)]
    if not cycles:
        raise ParameterError(f"model {model.name} declares no cycle object")
    return cycles[0]


class Refiner:
    """Newton's method on the defining system of the special point whose test function
    is ``monitor``, with ``param`` free.

    Two kinds of points: the zero of a monitor (a name of ``problem.monitors``, e.g. the
    tangential arrival at a segment's end: the residual plus the pinned monitor, the
    located parameter free, the other one held by a bordering equation), and an orbit
    touching a watched surface or condition inside a segment (``"watch[segment:name]"``:
    the residual plus the watch's value and rate at the touching time, the located
    parameter and the touching time free, :func:`contin.pseudo_arclength.touch`).

    The integration follows the engine's rule: where a segment's error estimate at the
    refined point exceeds the tolerance, the problem is rebuilt with the plan
    :func:`contin.planning.planned` gives and Newton's method runs again from there;
    the finer plan is kept for the next points (neighbours need about the same)."""

    def __init__(self, model: HybridModel, obj: str, monitor: str, param: str,
                 options: ContinuationOptions | None = None, integration=None) -> None:
        self.model = model
        self.param = param
        self.options = options or ContinuationOptions()
        self.problem = continuation.problem(model, obj, integration)
        names = [mon.name for mon in self.problem.monitors]
        watches = [f"watch[{w.segment_label}:{w.name}]" for w in self.problem.watches]
        if monitor in names:
            self.pinned, self.watch = names.index(monitor), None
            self.free = [next(n for n in model.parameters if n != param), param]
        elif monitor in watches:
            self.pinned, self.watch = None, watches.index(monitor)
            self.free = [param]
        else:
            raise ParameterError(f"{monitor!r} is not a test function of {obj}; known: "
                                 f"{', '.join(names + watches)}")
        self.monitor = monitor
        self._systems: dict[int, System] = {}

    def system(self, prob) -> System:
        """The square system of ``prob`` (one per integration plan, built once)."""
        if id(prob) not in self._systems:
            self._systems[id(prob)] = System(prob, self.model.values, self.free,
                                             pinned=[] if self.pinned is None else [self.pinned])
        return self._systems[id(prob)]

    def _newton(self, s: System, y0: np.ndarray):
        """``(z, iterations, M, X)``: the defining system solved from ``y0``."""
        opts = self.options
        k = s.n_u
        if self.watch is None:
            held = y0[k]

            def border(z, M, Mj):
                g = np.zeros(z.size)
                g[k] = 1.0
                return z[k] - held, g

            z, it, _, M, X = pal.newton(s, y0, border, opts.locate_tol, 2 * opts.max_newton)
            return z, it, M, X
        prob = s.problem
        tau0 = _minimum_time(prob, s.evaluate(y0)[4], self.watch)
        if not np.isfinite(tau0):
            raise ConvergenceError("no interior minimum of the watch to start from")
        z, tau, it = pal.touch(s, self.watch, y0, tau0, opts.locate_tol, 2 * opts.max_newton)
        if not 0 < tau < z[prob.segment_time_index[prob.watches[self.watch].segment]]:
            raise NoSolution("touching located outside its segment")
        _, _, M, _, X = s.evaluate(z)
        return z, it, M, X

    def _check_real(self, s: System, M: np.ndarray, X: np.ndarray) -> None:
        """NoSolution unless the terminal monitors and the other watches are positive."""
        for mon, m in zip(s.monitors, M):
            if mon.terminal and not m > 0:
                raise NoSolution(f"refined point is virtual ({mon.message})")
        for j, (w, m) in enumerate(zip(s.problem.watches, pal.watch_values(s, X))):
            if j != self.watch and not m > 0:
                raise NoSolution(f"refined point is virtual ({w.message})")

    def refine(self, values: Mapping[str, float], u: np.ndarray, value: float,
               bounds: tuple[float, float] | None = None) -> tuple[np.ndarray, float, int]:
        """``(u, located value, Newton iterations)`` at ``values`` (all parameters; the
        located one is the start value ``value``), from the unknowns ``u``.

        Raises ConvergenceError (Newton failed) or NoSolution (the point is virtual --
        a terminal monitor not positive or another watched surface or condition crossed
        inside a segment --, the integration cannot meet its tolerance, the parameters are
        not admissible, or the value is outside ``bounds``)."""
        its = 0
        y = np.asarray(u, float)
        v = float(value)
        for _ in range(continuation.REFINEMENTS + 1):
            s = self.system(self.problem)
            s.p = self.model.pvec(values)
            y0 = s.pack(y)
            y0[-1] = v
            z, it, M, X = self._newton(s, y0)
            its += it
            y, v = z[: s.n_u].copy(), float(z[-1])
            # a virtual point is refused before any (costly) refinement of the integration
            self._check_real(s, M, X)
            finer = planning.planned(s.problem, y, s.params(z), X)
            if finer is None:
                break
            self.problem = finer
        else:
            raise NoSolution("the integration does not meet its tolerance at the refined point")
        if bounds is not None and not bounds[0] <= v <= bounds[1]:
            raise NoSolution(f"refined {self.param}={v:.10g} outside [{bounds[0]:g}, {bounds[1]:g}]")
        self.model.validate(dict(values, **{self.param: v}))
        return y, v, its


def _minimum_time(prob, X: np.ndarray, k: int) -> float:
    """Time of the interior minimum of watch ``k`` in its segment, from a kernel's extras."""
    return float(prob.watch_minima(X, exact=True)[1][k])


@dataclasses.dataclass
class Found:
    """A special point found by :class:`Locator`: ``point`` is a ``SpecialPoint`` (the
    located one, or a copy of its neighbour's with the refined values)."""

    p: np.ndarray          # all parameter values (model order)
    u: np.ndarray
    value: float
    method: str            # "newton" (warm start) or "locate"
    iterations: int        # Newton iterations (-1: a full locate)
    point: object

    @property
    def monitor(self) -> str:
        return self.point.monitor


class Locator:
    """Special points of ``obj`` in ``param`` at many parameter sets, each warm-started
    from the nearest one already found (see the module docstring)."""

    def __init__(self, model: HybridModel, param: str, obj: str | None = None,
                 label: str | None = None, bounds: Sequence[float] | None = None,
                 options: ContinuationOptions | None = None) -> None:
        model.index(param)
        self.model = model
        self.param = param
        self.obj = obj or default_object(model)
        self.label = label
        self.bounds = None if bounds is None else (float(bounds[0]), float(bounds[1]))
        self.options = options
        self.scale = np.array([max(1.0, abs(v)) for v in model.values.values()])
        self._refiners: dict[str, Refiner] = {}
        self._memory: Sequence[Found] | None = None
        self._n = 0
        self._P = np.empty((0, len(self.scale)))
        self.problem = continuation.problem(model, self.obj)

    def refiner(self, monitor: str) -> Refiner:
        if monitor not in self._refiners:
            self._refiners[monitor] = Refiner(self.model, self.obj, monitor, self.param, self.options)
        return self._refiners[monitor]

    def nearest(self, p: np.ndarray, memory: Sequence[Found]) -> Found | None:
        """The entry of ``memory`` nearest to ``p`` (distance relative to the base values)."""
        if not memory:
            return None
        n = len(memory)
        if self._memory is not memory or self._n > n:       # another chunk's memory
            self._memory, self._n = memory, 0
            self._P = np.empty((max(64, n), p.size))
        if n > len(self._P):                                # grow (append-only list)
            self._P = np.vstack([self._P, np.empty((len(self._P) + n, p.size))])
        for i in range(self._n, n):
            self._P[i] = memory[i].p / self.scale
        self._n = n
        d = np.sum((self._P[:n] - p / self.scale) ** 2, axis=1)
        return memory[int(np.argmin(d))]

    def cold(self, values: Mapping[str, float]):
        base = {k: v for k, v in values.items() if k != self.param}
        return locate(self.model.with_values(**base), self.param, label=self.label, obj=self.obj,
                      bounds=self.bounds, options=self.options)

    def find(self, values: Mapping[str, float], memory: list | None = None) -> Found:
        """The point at ``values`` (overrides of the base values), warm-started from the
        nearest entry of ``memory`` (a list of :class:`Found`, appended to).

        Holds the engine's lock (``continuation.LOCK``: compiled functions evaluate into
        shared buffers), so threads of one process (dask workers with several threads)
        take turns."""
        with continuation.LOCK:
            return self._find(values, memory)

    def _find(self, values: Mapping[str, float], memory: list | None) -> Found:
        full = self.model.validate(values)
        p = self.model.pvec(full)
        near = self.nearest(p, memory or [])
        found = None
        if near is not None:
            start = dict(full, **{self.param: near.value})
            try:
                u, v, it = self.refiner(near.monitor).refine(start, near.u, near.value, self.bounds)
            except (ConvergenceError, NoSolution, ParameterError):
                pass
            else:
                found = Found(p, u, v, "newton", it, self._moved(near.point, full, u, v))
        if found is None:
            sp = self.cold(full)
            found = Found(p, np.asarray(sp.u, float), float(sp.value), "locate", -1, sp)
        if memory is not None:
            memory.append(found)
        return found

    def _moved(self, point, values: Mapping[str, float], u: np.ndarray, v: float):
        """A copy of the special point ``point`` at ``values`` with the refined ``u`` and
        located value ``v``; of its summaries only those read off ``u`` (segment times,
        period) are kept (the neighbour's observable extrema do not hold here)."""
        scalars = self.problem.scalars(u)
        fields = {f.name for f in dataclasses.fields(point)}
        change = {"parameters": dict(values, **{self.param: v}), "u": u}
        if "summary" in fields:
            change["summary"] = scalars
        if "segment_times" in fields:
            change["segment_times"] = {k[5:]: x for k, x in scalars.items() if k.startswith("time:")}
        if "period" in fields and "period" in scalars:
            change["period"] = scalars["period"]
        return dataclasses.replace(point, **change)

    def solve(self, values: Mapping[str, float], memory: list | None = None) -> dict:
        """:meth:`find` as a result dict: the located value, the point's segment times
        and period, how it was found."""
        f = self.find(values, memory)
        out = {self.param: f.value}
        out.update(self.problem.scalars(f.u))
        out.update({"method": f.method, "iterations": int(f.iterations), "monitor": f.monitor})
        return out
