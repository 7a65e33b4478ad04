"""Parts problems are composed from: one shooting segment of a mode, and what it watches.

A segment is the flow of one mode from ``x0`` over an unknown time ``T``,
integrated with its own :class:`~contin.flow.SegmentPlan`.  It provides

* its macro-step states (the last one is the end state) and its error estimate,
* its *watches*: every surface through which its mode can be left (the mode's
  exits, the segment's own exit among them) and every condition the mode declares
  must hold (``holds``).  Each is a signed value ``s`` that must stay positive in
  the segment's interior; its values and time derivatives at the macro-step nodes
  are returned to the continuation, which takes the minimum of their cubic Hermite
  interpolant after every step (:func:`interior_minimum`) and locates the first
  touching of zero (:func:`touching`).

Segment labels: the mode's name where the mode appears once in a signature, else
``mode.k`` for its k-th occurrence (:func:`segment_labels`).
"""
from __future__ import annotations

import dataclasses
import math
from collections import Counter
from typing import Sequence

import casadi as ca
import numpy as np

from .. import compiled
from ..errors import NoSolution
from ..flow import IntegrationOptions, SegmentPlan, _step_function, segment_flow, step_errors
from ..model import HybridModel
from ..summary import hermite_critical


#: operations whose result is not differentiable where an argument vanishes: one argument
#: (the kink where it is 0) or two (the kink where they are equal)
_KINK_1 = {ca.OP_FABS: "fabs", ca.OP_SIGN: "sign", ca.OP_SQRT: "sqrt"}
_KINK_2 = {ca.OP_FMIN: "fmin", ca.OP_FMAX: "fmax", ca.OP_LT: "<", ca.OP_LE: "<=",
           ca.OP_EQ: "==", ca.OP_NE: "!="}


def kinks(expr: ca.SX) -> list[tuple[str, ca.SX]]:
    """Where ``expr`` is not differentiable: ``(operation, argument)`` for every ``fabs``,
    ``sign``, ``sqrt`` (argument 0), ``fmin``, ``fmax`` and comparison (arguments equal:
    their difference) and the sign argument of ``copysign`` in its expression graph."""
    out, seen = [], set()
    stack = [expr[i] for i in range(expr.numel())]
    while stack:
        e = stack.pop()
        h = e.element_hash()
        if h in seen or e.n_dep() == 0:
            continue
        seen.add(h)
        op = e.op()
        if op in _KINK_1:
            out.append((_KINK_1[op], e.dep(0)))
        elif op in _KINK_2:
            out.append((_KINK_2[op], e.dep(0) - e.dep(1)))
        elif op == ca.OP_COPYSIGN:
            out.append(("copysign", e.dep(1)))
        stack.extend(e.dep(i) for i in range(e.n_dep()))
    return out


def segment_labels(modes: Sequence[str]) -> list[str]:
    """``["slip", "stick"]`` stays; ``["free", "free"]`` becomes ``["free.1", "free.2"]``."""
    count = Counter(modes)
    seen: Counter = Counter()
    out = []
    for m in modes:
        seen[m] += 1
        out.append(m if count[m] == 1 else f"{m}.{seen[m]}")
    return out


@dataclasses.dataclass(frozen=True)
class Watch:
    """A value that must stay positive inside segment ``segment``.

    ``kind`` is ``"surface"`` (``-direction * guard`` of an exit surface of the mode)
    or ``"condition"`` (a ``holds`` expression of the mode).  ``own_exit`` marks the
    segment's own exit surface, which the segment reaches at its end (its last
    interval is left to the exit's transversality monitor).
    """

    segment: int
    segment_label: str
    name: str
    label: str
    kind: str
    own_exit: bool

    @property
    def message(self) -> str:
        what = f"surface {self.name}" if self.kind == "surface" else f"condition {self.name}"
        return f"the orbit touches {what} inside segment {self.segment_label}"


@dataclasses.dataclass
class Segment:
    """The symbolic parts of one segment (see the module docstring)."""

    index: int
    label: str
    mode: str
    nodes: list[ca.SX]
    error: ca.SX
    watches: list[Watch]
    watch_values: list[tuple[ca.SX, ca.SX]]     # per watch: (values, rates) at the nodes, rows
    watch_exprs: list[ca.SX]                    # per watch: its signed value in the model's states

    @property
    def end(self) -> ca.SX:
        return self.nodes[-1]


def watched(model: HybridModel, mode: str, exit: str | None, index: int,
            label: str) -> list[tuple[Watch, ca.SX]]:
    """The watches of a segment of ``mode`` ending on ``exit`` and their signed values
    as expressions of the model's states."""
    out = []
    for tr in model.exits(mode):
        s = model.surfaces[tr.surface]
        out.append((Watch(index, label, s.name, s.tangency_label, "surface", tr.surface == exit),
                    -s.direction * s.guard))
    for name, expr in model.modes[mode].holds:
        out.append((Watch(index, label, name, name, "condition", False), expr))
    return out


def build_segment(model: HybridModel, mode: str, exit: str | None, x0: ca.SX, T: ca.SX,
                  p: ca.SX, opts: IntegrationOptions, plan: SegmentPlan, index: int,
                  label: str) -> Segment:
    """Flow, error estimate and watches of one segment."""
    f = model.vector_field(mode)
    field = lambda x, q, f=f: f(x, q)
    nodes, err = segment_flow(field, x0, T, p, opts, plan)
    values, watches, exprs = [], [], []
    for w, expr in watched(model, mode, exit, index, label):
        watches.append(w)
        exprs.append(expr)
        values.append(sampled(model, mode, expr, nodes, p))
    return Segment(index, label, mode, nodes, err, watches, values, exprs)


def sampled(model: HybridModel, mode: str, expr: ca.SX, states: list[ca.SX],
            p: ca.SX) -> tuple[ca.SX, ca.SX]:
    """Rows of ``expr`` and its rate along the flow of ``mode`` at ``states``."""
    fn = ca.Function("w", [model.x, model.psym],
                     [expr, ca.jtimes(expr, model.x, model.modes[mode].field)])
    vals, rates = zip(*[fn(q, p) for q in states])
    return ca.horzcat(*vals), ca.horzcat(*rates)


def interior_minimum(t: np.ndarray, s: np.ndarray, sd: np.ndarray,
                     own_exit: bool) -> tuple[np.ndarray, np.ndarray]:
    """Minimum over the interior of a segment of the cubic Hermite interpolant of the
    node values ``s`` and rates ``sd`` (last axis: nodes at times ``t``), and where it is.

    The end nodes are excluded (a segment starts or ends on its surfaces); for the
    segment's own exit the last interval is too (a tangential arrival there is the
    exit's transversality monitor, not an interior touching).
    """
    t, s, sd = (np.asarray(a, float) for a in np.broadcast_arrays(t, s, sd))
    n = s.shape[-1]
    best = np.full(s.shape[:-1], np.inf)
    where = np.full(s.shape[:-1], np.nan)
    if n > 2:
        inner = s[..., 1:-1]
        j = np.argmin(inner, axis=-1)
        best = np.take_along_axis(inner, j[..., None], -1)[..., 0]
        where = np.take_along_axis(t[..., 1:-1], j[..., None], -1)[..., 0]
    last = n - 2 if own_exit else n - 1          # intervals [0, last)
    if last <= 0:
        return best, where
    t0, t1 = t[..., :last], t[..., 1:last + 1]
    h = t1 - t0
    g0, g1 = s[..., :last], s[..., 1:last + 1]
    m0, m1 = sd[..., :last] * h, sd[..., 1:last + 1] * h
    # on [0, 1] the Hermite cubic is at least min(g0, g1) - 4/27 (|m0| + |m1|): only the
    # intervals where that bound is below the nodes' minimum can hold the minimum
    lb = np.minimum(g0, g1) - (4.0 / 27.0) * (np.abs(m0) + np.abs(m1))
    cand = (h > 0) & (lb < (best[..., None] if n > 2 else np.inf))
    if np.any(cand):
        r, ok, v = hermite_critical(g0[cand], g1[cand], m0[cand], m1[cand])
        tt = t0[cand] + r * h[cand]
        v = np.where(ok, v, np.inf)
        full_v = np.full((3,) + cand.shape, np.inf)
        full_t = np.full((3,) + cand.shape, np.nan)
        full_v[:, cand] = v
        full_t[:, cand] = tt
        v = np.moveaxis(full_v, 0, -2).reshape(*cand.shape[:-1], -1)       # (..., 3 * intervals)
        tt = np.moveaxis(full_t, 0, -2).reshape(v.shape)
        j = np.argmin(v, axis=-1)
        vm = np.take_along_axis(v, j[..., None], -1)[..., 0]
        tm = np.take_along_axis(tt, j[..., None], -1)[..., 0]
        better = vm < best
        best = np.where(better, vm, best)
        where = np.where(better, tm, where)
    return best, where


def _interval_minimum_sx(h, g0, g1, d0, d1) -> ca.SX:
    """Smallest value of the cubic Hermite interpolant at its interior critical points on
    an interval of length ``h`` (inf if it has none there), as a CasADi expression
    (evaluated with the kernel, never differentiated)."""
    m0, m1 = d0 * h, d1 * h
    a = 6 * g0 + 3 * m0 - 6 * g1 + 3 * m1
    b = -6 * g0 - 4 * m0 + 6 * g1 - 2 * m1
    c = m0
    disc = b * b - 4 * a * c
    sq = ca.sqrt(ca.fmax(disc, 0))
    nz = ca.fabs(a) > 0
    a_ = ca.if_else(nz, a, 1)
    b_ = ca.if_else(ca.fabs(b) > 0, b, 1)
    best = ca.SX(np.inf)
    for r, ok in (((-b + sq) / (2 * a_), ca.logic_and(nz, disc >= 0)),
                  ((-b - sq) / (2 * a_), ca.logic_and(nz, disc >= 0)),
                  (-c / b_, ca.logic_and(ca.logic_not(nz), ca.fabs(b) > 0))):
        valid = ca.logic_and(ok, ca.logic_and(r > 1e-9, r < 1 - 1e-9))
        rs = ca.if_else(valid, r, 0.5)
        v = ((2 * rs**3 - 3 * rs**2 + 1) * g0 + (rs**3 - 2 * rs**2 + rs) * m0
             + (-2 * rs**3 + 3 * rs**2) * g1 + (rs**3 - rs**2) * m1)
        best = ca.if_else(valid, ca.fmin(best, v), best)
    return best


def lower_bound_sx(t: ca.SX, s: ca.SX, sd: ca.SX, own_exit: bool) -> ca.SX:
    """A lower bound of :func:`interior_minimum` from node rows, cheap where the watch is
    far from zero: the interior nodes' values, the exact minimum on the intervals next to
    an end node (where a segment starts or ends on the surface), and on the other intervals
    ``min(s0, s1) - 4/27 h (|s0'| + |s1'|)``, below which the cubic Hermite interpolant
    never falls.  Computed with the kernel, so that the continuation's Python loop only
    compares numbers."""
    n = s.shape[1]
    last = n - 2 if own_exit else n - 1
    if last <= 0:
        return ca.SX(np.inf)
    terms = [s[j] for j in range(1, n - 1)]
    ends = {0} | ({last - 1} if not own_exit else set())
    for k in range(last):
        h = t[k + 1] - t[k]
        if k in ends:
            terms.append(_interval_minimum_sx(h, s[k], s[k + 1], sd[k], sd[k + 1]))
        else:
            terms.append(ca.fmin(s[k], s[k + 1]) - (4.0 / 27.0) * h * (ca.fabs(sd[k]) + ca.fabs(sd[k + 1])))
    return ca.mmin(ca.vertcat(*terms))


_ENDS: dict[tuple, ca.Function] = {}


def end_function(model: HybridModel, mode: str, opts: IntegrationOptions,
                 plan: SegmentPlan) -> ca.Function:
    """``(x0, T, p) -> x(T)`` of one segment integrated as ``plan`` says (cached)."""
    key = (model.fingerprint(), mode, opts.key(), plan)
    if key not in _ENDS:
        x0, T = ca.SX.sym("x0", len(model.state_names)), ca.SX.sym("T")
        f = model.vector_field(mode)
        xs, _ = segment_flow(lambda x, q: f(x, q), x0, T, model.psym, opts, plan)
        _ENDS[key] = ca.Function("end", [x0, T, model.psym], [xs[-1]])
    return _ENDS[key]


_PROFILES: dict[tuple, ca.Function] = {}


def segment_profile(model: HybridModel, mode: str, opts: IntegrationOptions,
                    plan: SegmentPlan) -> ca.Function:
    """``(x0, T, p) -> (e, d)``: the error estimate of each macro step of one segment
    integrated as ``plan`` says (1 x steps) and the fastest decay rate ``max(-Re lambda)``
    of the vector field's Jacobian at each step's start (1 x steps; the eigenvalues of a
    2 x 2 Jacobian in closed form, else the Gershgorin bound of its diagonal dominance is
    not used: the rates are computed by numpy from ``J``).  Cached; the planner's mesh
    and its choice of scheme are made from it."""
    key = (model.fingerprint(), mode, opts.key(), plan)
    if key not in _PROFILES:
        x0, T = ca.SX.sym("x0", len(model.state_names)), ca.SX.sym("T")
        f = model.vector_field(mode)
        field = lambda x, q: f(x, q)
        es = step_errors(field, x0, T, model.psym, opts, plan)
        xs = segment_flow(field, x0, T, model.psym, opts, plan)[0]
        jf = ca.Function("fx", [model.x, model.psym],
                         [ca.densify(ca.jacobian(model.modes[mode].field, model.x))])
        Js = [ca.vec(jf(x, model.psym)) for x in xs[:-1]]
        _PROFILES[key] = ca.Function("profile", [x0, T, model.psym],
                                     [ca.horzcat(*es), ca.horzcat(*Js)])
    return _PROFILES[key]


def step_decay_rates(J: np.ndarray, n: int) -> np.ndarray:
    """``max(-Re lambda)`` (at least 0) of each column of ``J`` (``n x n`` Jacobians,
    column-major, side by side), as :meth:`Problem.stiffness` measures one."""
    J = np.asarray(J, float).reshape(n * n, -1)
    out = np.empty(J.shape[1])
    for j in range(J.shape[1]):
        A = J[:, j].reshape((n, n), order="F")
        out[j] = float(np.max(-np.linalg.eigvals(A).real, initial=0.0)) if np.all(np.isfinite(A)) else np.inf
    return out


def doubling_error(model: HybridModel, mode: str, opts: IntegrationOptions, plan: SegmentPlan,
                   x0: np.ndarray, T: float, p: np.ndarray) -> float:
    """``|x_N(T) - x_2N(T)|_inf / (1 + |x|_inf)``: the error of the segment with ``N`` steps,
    measured by step doubling (a check of the tableau's estimate where that may be
    optimistic: stiff segments, whose Jacobian varies within a step)."""
    a = np.array(end_function(model, mode, opts, plan)(x0, T, p)).ravel()
    b = np.array(end_function(model, mode, opts, plan.refined(2))(x0, T, p)).ravel()
    return float(np.max(np.abs(a - b)) / (1.0 + np.max(np.abs(b))))


_STEPS: dict[tuple, ca.Function] = {}


def _tangent_step(model: HybridModel, mode: str, opts: IntegrationOptions, scheme: str) -> ca.Function:
    """``(x, dx, h, p) -> (x1, dx1, err)``: one step of ``scheme`` with its forward
    derivative in the direction ``dx`` (memoised; compiled through the disk cache, keyed
    by the model, the mode and the options)."""
    key = (model.fingerprint(), mode, opts.key(), scheme, compiled.mode(), str(compiled.cache_dir()))
    if key not in _STEPS:
        n, m = len(model.state_names), model.psym.shape[0]
        seq = opts.stiff_sequence if scheme != "explicit" else opts.sequence

        def build() -> ca.Function:
            f = model.vector_field(mode)
            step = _step_function(lambda x, q: f(x, q), n, m, seq, scheme)
            x, dx, h, p = ca.SX.sym("x", n), ca.SX.sym("dx", n), ca.SX.sym("h"), ca.SX.sym("p", m)
            x1, err = step(x, h, p)
            return ca.Function("tangent_step", [x, dx, h, p], [x1, ca.jtimes(x1, x, dx), err])
        tag = "".join(c if c.isalnum() else "_" for c in mode)
        _STEPS[key] = compiled.cached(build, model.fingerprint(), "tangent step", mode, opts.key(),
                                      scheme, name=f"tangent_step_{tag}_{scheme}")
    return _STEPS[key]


def _seed(n: int) -> np.ndarray:
    """A fixed direction with every component (the same on every machine)."""
    v = np.cos(1.0 + 2.399963 * np.arange(n))        # golden-angle phases: no component 0
    return v / np.linalg.norm(v)


def numeric_nodes(model: HybridModel, mode: str, opts: IntegrationOptions, plan: SegmentPlan,
                  x0: np.ndarray, T: float, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(X, D, e)``: the states at the ``steps + 1`` nodes of one segment integrated as
    ``plan`` says (n x (steps + 1)), the flow's derivative there in a fixed direction of
    the start state (:func:`_seed`; n x (steps + 1)) and each step's error estimate
    (``steps``), evaluated numerically: one step accumulated over the steps
    (``mapaccum``), nothing built per plan (the planner's trials of other plans)."""
    h = float(T) * np.diff(np.asarray(plan.fractions, float))
    d0 = _seed(len(x0))
    xs, ds, es = _tangent_step(model, mode, opts, plan.scheme).mapaccum("nodes", plan.steps, 2)(
        x0, d0, h.reshape(1, -1), p)
    col = lambda v: np.reshape(v, (-1, 1))
    return (np.hstack([col(x0), np.array(xs)]), np.hstack([col(d0), np.array(ds)]),
            np.array(es).ravel())


def node_doubling_error(model: HybridModel, mode: str, opts: IntegrationOptions,
                        plan: SegmentPlan, x0: np.ndarray, T: float, p: np.ndarray) -> float:
    """The global error of one segment integrated as ``plan`` says, measured by step
    doubling at every node ``t_j``: the largest of ``|x_N(t_j) - x_2N(t_j)|_inf / (1 +
    |x_2N(t_j)|_inf)`` and the same of the flow's derivative in a fixed direction
    (:func:`numeric_nodes`).  Every node, not only the end: a transient at the segment's
    start that decays leaves an accurate end state behind inaccurate interior states, which
    the watches and the touching of surfaces read.  The derivative: a step beyond the
    explicit rule's stability for a fast mode that the orbit hardly excites leaves the
    states accurate but amplifies that mode in the Jacobians (the multipliers, Newton's
    method).  The planner's check of the plans its error model proposes
    (:func:`contin.planning.planned`)."""
    return doubling_check(model, mode, opts, plan, x0, T, p)[0]


def doubling_check(model: HybridModel, mode: str, opts: IntegrationOptions, plan: SegmentPlan,
                   x0: np.ndarray, T: float, p: np.ndarray) -> tuple[float, float]:
    """``(error, estimate)``: :func:`node_doubling_error` and the tableau's estimate of the
    segment under ``plan`` (the sum of its steps' estimates), from the same integration."""
    a, da, es = numeric_nodes(model, mode, opts, plan, x0, T, p)
    b, db, _ = numeric_nodes(model, mode, opts, plan.refined(2), x0, T, p)
    b, db = b[:, ::2], db[:, ::2]
    tab = float(np.sum(es))
    if not all(np.all(np.isfinite(v)) for v in (a, b, da, db)):
        return math.inf, tab
    rel = lambda u, v: float(np.max(np.max(np.abs(u - v), axis=0) / (1.0 + np.max(np.abs(v), axis=0))))
    return max(rel(a, b), rel(da[:, -1:], db[:, -1:])), tab


def touching(model: HybridModel, seg_mode: str, expr: ca.SX, x0: ca.SX, tau: ca.SX, p: ca.SX,
             opts: IntegrationOptions, plan: SegmentPlan) -> ca.SX:
    """``[s, ds/dt]`` at time ``tau`` of a segment from ``x0`` (integrated with the
    segment's plan over ``[0, tau]``): both vanish where the orbit touches ``s = 0``.

    A meshed plan's short steps sit at fractions of the whole segment, not of ``[0, tau]``:
    there the interval is integrated with equal steps no longer than the mesh's shortest
    (finer everywhere), or refused where that needs more than ``max_steps``."""
    if plan.mesh is not None:
        steps = int(math.ceil(1.0 / float(np.min(np.diff(plan.fractions))) - 1e-9))
        if steps > opts.max_steps:
            raise NoSolution(f"an interior touching inside a segment of mode {seg_mode} cannot "
                             f"be located: its meshed plan ({plan.steps} steps) would need "
                             f"{steps} equal steps, more than IntegrationOptions.max_steps="
                             f"{opts.max_steps}")
        plan = SegmentPlan(steps, plan.scheme)
    f = model.vector_field(seg_mode)
    xs, _ = segment_flow(lambda x, q: f(x, q), x0, tau, p, opts, plan)
    fn = ca.Function("s", [model.x, model.psym],
                     [ca.vertcat(expr, ca.jtimes(expr, model.x, model.modes[seg_mode].field))])
    return fn(xs[-1], p)
