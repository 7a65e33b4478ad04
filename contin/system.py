"""A problem with some parameters freed: the zero problem the continuation solves.

``y = [u, p_free]``; the equations are the problem's residual plus, for
continuation of special points in more parameters, some of its monitors
turned into equations (a fold continued in two parameters is the cycle's
shooting system plus its tangency monitor).  One CasADi call gives the
residual, the Jacobian and the remaining monitors with their Jacobians.
"""
from __future__ import annotations

import math
from typing import Mapping, Sequence

import numpy as np

import casadi as ca

from . import compiled
from .model import HybridModel
from .problems.base import Monitor, Problem


#: Most Newton iterations fused into one call of the step function (each after the first
#: only where the previous did not converge: short-circuited); a step that needs more goes
#: on with Python iterations from there.
CORRECTOR_ITERATIONS = 4


class _Buffered:
    """Zero-copy evaluation of a function of dense column inputs with one dense column
    output (CasADi's buffer interface)."""

    def __init__(self, fn: ca.Function) -> None:
        self._buf, self._eval = fn.buffer()
        self._args = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self._res = np.zeros(fn.nnz_out(0))
        for i, a in enumerate(self._args):
            self._buf.set_arg(i, memoryview(a))
        self._buf.set_res(0, memoryview(self._res))

    def __call__(self, *args: np.ndarray) -> np.ndarray:
        for a, v in zip(self._args, args):
            a[:] = v
        self._eval()
        return self._res.copy()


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
        # the monitors the kernel returns: not the pinned ones, nor those that have no
        # meaning where a pinned one vanishes (Problem.tracked)
        self.active = problem.tracked(tuple(self.pinned))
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
        self._kernel_fn = problem.kernel(tuple(self.free_idx), tuple(self.pinned))
        # one evaluator per kernel, shared by the problem's systems (as the fused steps are;
        # the API's calls hold one lock)
        key = ("kernel", tuple(self.free_idx), tuple(self.pinned), len(self.p))
        ev = problem._steppers.get(key)
        if ev is None or ev._fn is not self._kernel_fn:
            ev = problem._steppers[key] = compiled.Evaluator(self._kernel_fn)
        self._kernel = ev
        self._n_active = len(self.active)
        self._stepper: _Buffered | None = None
        self._no_bend = np.zeros(self.dim)
        #: the curvature over the last fused step (set by :meth:`step`)
        self.last_bend = self._no_bend
        self._free_params = [self.model.parameters[n] for n in self.free]
        self._values = self.model.pdict(self.p)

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
        if all(q.contains(float(v)) for q, v in zip(self._free_params, y[self.n_u:])):
            # the fixed parameters were checked when the system was made: only the model's
            # constraints remain
            if not self.model.constraints:
                return None
            values = dict(self._values)
            values.update(zip(self.free, map(float, y[self.n_u:])))
            for c in self.model.constraints:
                msg = c.check(values)
                if msg:
                    return msg
            return None
        try:
            self.model.validate(self.model.pdict(self.params(y)))
        except ValueError as e:
            return str(e)
        return None

    def _split(self, out: np.ndarray):
        n, d, m = self.n_eq, self.dim, self._n_active
        G = out[:n]
        J = out[n: n + n * d].reshape((n, d), order="F")
        o = n + n * d
        e = o + m + m * d
        return G, J, out[o: o + m], out[o + m: e].reshape((m, d), order="F"), out[e:]

    def step(self, y: np.ndarray, t: np.ndarray, ds: float, tol: float, max_iter: int,
             bend: np.ndarray | None = None):
        """One pseudo-arclength step from the point ``y`` with unit tangent ``t`` (scaled
        unknowns) and step ``ds``, in one call of one CasADi function: the prediction
        ``y + (ds t + ds^2 bend / 2) s`` (``bend``: the branch's curvature vector, scaled and
        normal to ``t``, or zero: :func:`pseudo_arclength.predicted`); up to
        ``CORRECTOR_ITERATIONS`` Newton iterations on
        ``[G(z); t.(z - y_pred)/s] = 0`` (no more than ``max_iter``), each after the first
        only where the test of
        :func:`pseudo_arclength._iterate` (the scaled update, or Deuflhard's estimate of
        the error left after it, below ``tol`` relative) has not yet been met; the new unit
        tangent (from the last Jacobian, oriented along ``t``), the tangent's turn and the
        corrector's distance from the prediction.

        Returns ``(z, iterations, t_new, turn, moved, M, X, state, last, zmax)``: ``state``
        is 1 where the iterations converged, 0 where they did not (``z`` is then the last
        iterate and ``last`` the scaled size of its update, to go on from), -1 where they
        gave non-finite numbers; ``zmax`` is ``max |z / s|``.
        """
        if self._stepper is None:
            # one per problem and free-parameter set (building it costs more than a step)
            cache = self.problem._steppers
            key = (tuple(self.free_idx), tuple(self.pinned), len(self.p))
            if key not in cache:
                cache[key] = _Buffered(self._step_function(CORRECTOR_ITERATIONS))
            self._stepper = cache[key]
        try:
            c = self._no_bend if bend is None else bend
            out = self._stepper(y, t, ds, c, self.scale, self.p, tol, max_iter)
        except RuntimeError:            # a singular bordered matrix: Python's iterations decide
            return (y, 0, t, 0.0, 0.0, None, None, -1, np.inf, np.inf)
        head = out[:6].tolist()
        it = int(head[1])
        self.evaluations += it
        d, m = self.dim, self._n_active
        o = 6 + 2 * d
        state = 1 if head[0] > 0 else (0 if head[0] == 0 else -1)
        # the branch's curvature over this step (pseudo_arclength.curvature, computed in
        # the step function): the next step's bend
        self.last_bend = out[len(out) - d:]
        return (out[6:6 + d], it, out[6 + d:o], head[3], head[4], out[o:o + m],
                out[o + m:len(out) - d], state, head[5], head[2])

    def _iteration_function(self) -> ca.Function:
        """``(z, y_pred, t, s, p) -> [z_new; |dz/s|_inf; kernel(z)]``: one Newton iteration on
        the bordered system, as an MX function around the kernel."""
        d, n_u, n = self.dim, self.n_u, self.n_eq
        z, y_pred, t, s = (ca.MX.sym(name, d) for name in ("z", "y_pred", "t", "s"))
        p = ca.MX.sym("p", len(self.p))
        slot = {i: j for j, i in enumerate(self.free_idx)}
        pf = ca.vertcat(*[z[n_u + slot[i]] if i in slot else p[i] for i in range(len(self.p))])
        out = ca.densify(self._kernel_fn(z[:n_u], pf))
        J = ca.reshape(out[n: n + n * d], n, d)
        A = ca.vertcat(J, (t / s).T)
        r = ca.vertcat(out[:n], ca.dot(t, (z - y_pred) / s))
        dz = -ca.solve(A, r, "qr")
        return ca.Function("newton_iteration", [z, y_pred, t, s, p],
                           [ca.vertcat(z + dz, ca.mmax(ca.fabs(dz / s)), out)])

    def _step_function(self, iterations: int) -> ca.Function:
        d, n = self.dim, self.n_eq
        y, t, c, s = (ca.MX.sym(name, d) for name in ("y", "t", "c", "s"))
        ds, tol, kmax = ca.MX.sym("ds"), ca.MX.sym("tol"), ca.MX.sym("max_iter")
        p = ca.MX.sym("p", len(self.p))
        y_pred = y + (ds * t + 0.5 * ds * ds * c) * s
        newton = self._iteration_function()
        v = newton(y_pred, y_pred, t, s, p)
        # the next iteration, or the last one's result unchanged: a switch between two
        # functions of the last result (so that neither branch repeats the earlier ones)
        vs = [ca.MX.sym(name, v.shape[0]) if name == "v" else ca.MX.sym(name, a.shape[0])
              for name, a in (("v", v), ("y_pred", y), ("t", t), ("s", s), ("p", p))]
        keep = ca.Function("keep", vs, [vs[0]])
        again = ca.Function("again", vs, [newton(vs[0][:d], *vs[1:])])
        choose = ca.Function.if_else("next_iteration", keep, again)    # (cond, if true, if false)
        bound = lambda z: tol * (1 + ca.mmax(ca.fabs(z / s)))
        conv = v[d] <= bound(v[:d])
        count = ca.MX(1)
        for _ in range(iterations - 1):
            prev = v[d]
            # the next iteration only where the last did not converge and more are allowed
            stop = ca.logic_or(conv, count >= kmax)
            v = choose(stop, v, y_pred, t, s, p)
            st = v[d]
            theta = st / prev
            done = ca.logic_or(st <= bound(v[:d]), ca.logic_and(
                theta < 0.5, theta / (1 - theta) * st <= bound(v[:d])))
            count = count + ca.logic_not(stop)
            conv = ca.logic_or(conv, ca.logic_and(ca.logic_not(stop), done))
        z, last, out = v[:d], v[d], v[d + 1:]
        J = ca.reshape(out[n: n + n * d], n, d)
        # the unit null vector of J (scaled), the last row fixing its component along t
        A = ca.vertcat(J * ca.repmat(s.T, n, 1), t.T)
        tn = ca.solve(A, ca.vertcat(ca.DM.zeros(n), 1.0), "qr")
        tn = tn / ca.norm_2(tn)
        turn = ca.acos(ca.fmax(-1.0, ca.fmin(1.0, ca.dot(tn, t))))
        moved = ca.norm_2((z - y_pred) / s)
        m = self._n_active
        o = n + n * d
        rest = out[o:o + m] if m else ca.MX(0, 1)
        extra = out[o + m + m * d:]
        body = ca.vertcat(turn, moved, last, z, tn, rest)
        total = ca.sum1(ca.fabs(body))
        # (not `total - total == 0`: CasADi simplifies that to true; mmax skips NaN, so the
        # convergence test alone can pass on a non-finite iterate)
        finite = total < ca.inf
        state = ca.if_else(finite, ca.if_else(conv, 1, 0), -1)
        zmax = ca.mmax(ca.fabs(z / s))
        # the curvature over the step, normal to the new tangent (0 for a step of length 0)
        dt = (tn - t) / ca.if_else(ds > 0, ds, 1)
        bend = ca.if_else(ds > 0, dt - ca.dot(dt, tn) * tn, ca.DM.zeros(d))
        return ca.Function("step", [y, t, ds, c, s, p, tol, kmax],
                           [ca.densify(ca.vertcat(state, count, zmax, body, extra, bend))])

    def defect(self, y: np.ndarray) -> float:
        """How far ``y`` is from a solution, as the size of the smallest Newton update that
        would correct it (relative to ``1 + |y|``): meaningful also where the residual is
        amplified by ill-conditioning (a long arc near a saddle)."""
        G, J, _, _, _ = self.evaluate(y)
        return newton_defect(G, J, y)

    def evaluate(self, y: np.ndarray):
        """``(G, G_y, M, M_y, X)`` at ``y`` for the active monitors (one CasADi call);
        ``X`` holds the problem's extra outputs (segment error estimates and watch values,
        see :meth:`Problem.errors` and :meth:`Problem.watch_minima`)."""
        self.evaluations += 1
        return self._split(self._kernel(y[: self.n_u], self.params(y)))


def newton_defect(G: np.ndarray, J: np.ndarray, y: np.ndarray) -> float:
    """``|du| / (1 + |y|)`` for the smallest update ``du`` with ``G + J du = 0`` (the
    distance to the solution set to first order, whatever the branch's direction: a branch
    that is vertical in its parameter is no harder than another); the residual's size
    where the numbers are not finite."""
    size = 1.0 + float(np.max(np.abs(y), initial=0.0))
    if not (np.all(np.isfinite(G)) and np.all(np.isfinite(J))):
        return math.inf
    try:
        du = np.linalg.lstsq(J, -G, rcond=None)[0]
    except np.linalg.LinAlgError:
        return float(np.max(np.abs(G), initial=0.0)) / size
    return float(np.max(np.abs(du), initial=0.0)) / size
