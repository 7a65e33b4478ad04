"""A problem with some parameters freed: the zero problem the continuation solves.

``y = [u, p_free]``; the equations are the problem's residual plus, for
continuation of special points in more parameters, some of its monitors
turned into equations (a fold continued in two parameters is the cycle's
shooting system plus its tangency monitor).  One CasADi call gives the
residual, the Jacobian and the remaining monitors with their Jacobians.
"""
from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from . import compiled
from .model import HybridModel
from .problems.base import Monitor, Problem


class System:
    """``G(y) = 0`` with ``y = [u, p[free]]`` and the other parameters fixed.

    Parameters
    ----------
    problem : Problem
        The solution object's residual.
    values : mapping
        All parameter values; those in ``free`` are the starting values.
    free : sequence of str
        Names of the free parameters, primary (continuation) parameter first.
    pinned : sequence of int
        Indices of problem monitors added as equations ``M_k = 0``.
    spans : mapping, optional
        Width of the interval each free parameter is followed over; a parameter's
        arclength scale is the largest of 1, its start value and a tenth of its span.
    """

    def __init__(self, problem: Problem, values: Mapping[str, float], free: Sequence[str],
                 pinned: Sequence[int] = (), spans: Mapping[str, float] | None = None) -> None:
        self.problem = problem
        self.model: HybridModel = problem.model
        self.free = list(free)
        self.free_idx = [self.model.index(n) for n in free]
        self.pinned = list(pinned)
        self.active = [k for k in range(problem.n_monitors) if k not in self.pinned]
        self.p = self.model.pvec(values)
        self.n_u = problem.n
        self.dim = self.n_u + len(free)
        self.n_eq = self.n_u + len(self.pinned)
        if self.n_eq + 1 != self.dim:
            raise ValueError(f"system has {self.n_eq} equations for {self.dim} unknowns "
                             f"(continuation needs one unknown more)")
        self.spans = dict(spans or {})
        self.scale = np.ones(self.dim)
        for j, (name, i) in enumerate(zip(self.free, self.free_idx)):
            self.scale[self.n_u + j] = max(1.0, abs(self.p[i]), abs(self.spans.get(name, 0.0)) / 10)
        self.evaluations = 0
        self._kernel = compiled.Evaluator(problem.kernel(tuple(self.free_idx), tuple(self.pinned)))
        self._n_active = len(self.active)

    @property
    def monitors(self) -> list[Monitor]:
        return [self.problem.monitors[k] for k in self.active]

    def pack(self, u: np.ndarray, p: np.ndarray | None = None) -> np.ndarray:
        p = self.p if p is None else p
        return np.concatenate([u, p[self.free_idx]])

    def params(self, y: np.ndarray) -> np.ndarray:
        p = self.p.copy()
        p[self.free_idx] = y[self.n_u:]
        return p

    def admissible(self, y: np.ndarray) -> str | None:
        """None if the parameters at ``y`` are allowed, else the reason they are not."""
        try:
            self.model.validate(self.model.pdict(self.params(y)))
        except ValueError as e:
            return str(e)
        return None

    def evaluate(self, y: np.ndarray):
        """``(G, G_y, M, M_y, X)`` at ``y`` for the active monitors (one CasADi call);
        ``X`` holds the problem's extra outputs (segment error estimates and watch values,
        see :meth:`Problem.errors` and :meth:`Problem.watch_minima`)."""
        self.evaluations += 1
        out = self._kernel(y[: self.n_u], self.params(y))
        n, d, m = self.n_eq, self.dim, self._n_active
        G = out[:n]
        J = out[n: n + n * d].reshape((n, d), order="F")
        o = n + n * d
        e = o + m + m * d
        return G, J, out[o: o + m], out[o + m: e].reshape((m, d), order="F"), out[e:]
