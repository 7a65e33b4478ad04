"""Flow maps of a mode, as CasADi ``SX`` expressions.

The flow ``phi(x0, T; p)`` of a smooth vector field over an unknown time ``T``
is built with a fixed number of macro steps of the extrapolated (Gragg-
Bulirsch-Stoer) midpoint rule.  The step is ``T / steps``, so the discrete map
is a smooth function of ``(x0, T, p)`` and its Jacobians, obtained by
algorithmic differentiation of the expression, are exact derivatives of the
map that is solved.  The expressions are evaluated by CasADi's ``SX`` virtual
machine, or as C code compiled in the background (``contin.compiled``; see
``docs/design.md``).

Accuracy is set by :class:`IntegrationOptions`.  The default (12 macro steps
of order 12) integrates a 5 s slip arc of the drill-string pendulum to about
3e-12, enough to place folds within about 1e-12 of their closed form.
"""
from __future__ import annotations

import dataclasses
from typing import Callable, Sequence

import casadi as ca

from .errors import OptionError

Field = Callable[[ca.SX, ca.SX], ca.SX]


@dataclasses.dataclass(frozen=True)
class IntegrationOptions:
    """Accuracy of the flow maps.

    Parameters
    ----------
    steps : int
        Macro steps per shooting segment (default 12).
    sequence : tuple of int
        Step-number sequence of the extrapolated midpoint rule; its length
        ``k`` gives order ``2k`` (default (2, 4, 6, 8, 10, 12): order 12).
    dense_steps : int
        Samples per segment for orbit summaries (max/min) and plotted orbits
        (default 64, order-8 steps).
    resolution : float
        Largest accepted ``(T/steps) * |f_x|_F`` (step length times the
        Frobenius norm of the vector field's Jacobian at the segment start,
        dimensionless; default 1.0).  Beyond it a branch is continued with
        twice the steps, up to ``max_steps``.
    max_steps : int
        Most macro steps per segment the refinement may reach (default 48).
    """

    steps: int = 12
    sequence: tuple[int, ...] = (2, 4, 6, 8, 10, 12)
    dense_steps: int = 64
    dense_sequence: tuple[int, ...] = (2, 4, 6, 8)
    resolution: float = 1.0
    max_steps: int = 48

    def __post_init__(self) -> None:
        if isinstance(self.resolution, bool) or not (isinstance(self.resolution, (int, float))
                                                     and 0 < self.resolution < 100):
            raise OptionError(f"integration option resolution must lie in (0, 100), "
                              f"got {self.resolution!r}")
        for name in ("steps", "dense_steps", "max_steps"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or not 1 <= v <= 10000:
                raise OptionError(f"integration option {name} must be an integer in [1, 10000], got {v!r}")
        if isinstance(self.steps, int) and isinstance(self.max_steps, int) and \
                not isinstance(self.max_steps, bool) and self.max_steps < self.steps:
            raise OptionError(f"integration option max_steps ({self.max_steps}) must not be below "
                              f"steps ({self.steps})")
        for name in ("sequence", "dense_sequence"):
            raw = getattr(self, name)
            try:
                seq = tuple(raw)
            except TypeError:
                raise OptionError(f"integration option {name} must be a sequence of increasing "
                                  f"positive integers, got {raw!r}") from None
            if not seq or any((not isinstance(n, int)) or isinstance(n, bool) or n < 1 for n in seq) or \
                    any(b <= a for a, b in zip(seq, seq[1:])):
                raise OptionError(f"integration option {name} must be increasing positive "
                                  f"integers, got {seq!r}")
            object.__setattr__(self, name, seq)

    def key(self) -> str:
        """Identity of the options: every field (a cached problem is reused only for equal keys)."""
        return repr(dataclasses.astuple(self))

    def refined(self) -> "IntegrationOptions | None":
        """Twice the steps (and dense samples), or None beyond ``max_steps``."""
        if 2 * self.steps > self.max_steps:
            return None
        return dataclasses.replace(self, steps=2 * self.steps,
                                   dense_steps=min(2 * self.dense_steps, 10000))


def resolution_monitor(jac: Field, x0: ca.SX, T: ca.SX, p: ca.SX,
                       opts: IntegrationOptions) -> ca.SX:
    """``resolution - (T/steps) * |f_x(x0)|_F``: positive while the segment is resolved."""
    return opts.resolution - T / opts.steps * ca.norm_fro(jac(x0, p))


def extrapolated_midpoint_step(f: Field, x: ca.SX, h: ca.SX, p: ca.SX,
                               sequence: Sequence[int]) -> ca.SX:
    """One step of length ``h`` of the extrapolated midpoint rule.

    Richardson extrapolation in ``(h/n)**2`` of Gragg's midpoint rule with
    ``n`` substeps for each ``n`` in ``sequence`` (Hairer, Norsett & Wanner,
    *Solving ODEs I*, II.9); order ``2 * len(sequence)``.
    """
    f0 = f(x, p)
    rows = []
    for n in sequence:
        hn = h / n
        z0, z1 = x, x + hn * f0
        for _ in range(n - 1):
            z0, z1 = z1, z0 + 2 * hn * f(z1, p)
        rows.append([z1])
    for i in range(1, len(sequence)):
        for j in range(1, i + 1):
            r = (sequence[i] / sequence[i - j]) ** 2
            prev = rows[i][j - 1]
            rows[i].append(prev + (prev - rows[i - 1][j - 1]) / (r - 1))
    return rows[-1][-1]


def flow_points(f: Field, x0: ca.SX, T: ca.SX, p: ca.SX, steps: int,
                sequence: Sequence[int]) -> list[ca.SX]:
    """States at the ``steps + 1`` equally spaced times ``0, T/steps, ..., T``.

    One step is built symbolically once, as a CasADi function, and called
    ``steps`` times (the calls inline in C++, which keeps building fast).
    """
    n, m = x0.shape[0], p.shape[0]
    xs_, hs_, ps_ = ca.SX.sym("x", n), ca.SX.sym("h"), ca.SX.sym("p", m)
    step = ca.Function("step", [xs_, hs_, ps_],
                       [extrapolated_midpoint_step(f, xs_, hs_, ps_, sequence)])
    h = T / steps
    xs = [x0]
    for _ in range(steps):
        xs.append(step(xs[-1], h, p))
    return xs


def is_constant(f: Field, n: int, m: int) -> bool:
    """True if the vector field does not depend on the state (its flow is exact: x0 + t f)."""
    x, p = ca.SX.sym("x", n), ca.SX.sym("p", m)
    return not ca.depends_on(f(x, p), x)


def _points(f: Field, x0: ca.SX, T: ca.SX, p: ca.SX, steps: int, seq: Sequence[int]) -> list[ca.SX]:
    if is_constant(f, x0.shape[0], p.shape[0]):
        v = f(x0, p)
        return [x0 + (T * j / steps) * v for j in range(steps + 1)]
    return flow_points(f, x0, T, p, steps, seq)


def flow(f: Field, x0: ca.SX, T: ca.SX, p: ca.SX, opts: IntegrationOptions) -> ca.SX:
    """The shooting flow map ``x(T)`` from ``x(0) = x0`` (an ``SX`` expression).

    A state-independent vector field (e.g. a stick phase) is integrated exactly.
    """
    if is_constant(f, x0.shape[0], p.shape[0]):
        return x0 + T * f(x0, p)
    return flow_points(f, x0, T, p, opts.steps, opts.sequence)[-1]


def dense_flow(f: Field, x0: ca.SX, T: ca.SX, p: ca.SX, opts: IntegrationOptions) -> list[ca.SX]:
    """Samples of the orbit for summaries and plots (``dense_steps + 1`` states)."""
    return _points(f, x0, T, p, opts.dense_steps, opts.dense_sequence)
