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
from .errors import ConvergenceError
from .model import HybridModel
from .problems.base import Monitor, Problem


#: Most Newton iterations fused into one call of the step function (each after the first
#: only where the previous did not converge: short-circuited); a step that needs more goes
#: on with Python iterations from there.
CORRECTOR_ITERATIONS = 4
#: Most chord iterations fused into one step (System.step); more go on as Python's Newton
#: iterations
CHORD_ITERATIONS = 12
#: Most chord steps in a row that end on Broyden's Jacobian instead of the kernel's
#: (System.step): the next one evaluates the kernel at its solution
BROYDEN_STEPS = 3
#: (A Broyden step is refreshed by the kernel at its solution where a monitor changed sign
#: in it or a watch's lower bound is not positive there: what the trace then checks or
#: locates reads the exact tangent.)
#: Corrections of a Broyden step's tangent (each one residual evaluation) and the relative
#: difference step of the residual's derivative along it
TANGENT_CORRECTIONS = 3
DIFFERENCE = 1e-7


class _Buffered:
    """Zero-copy evaluation of a function of dense column inputs with one dense column
    output (CasADi's buffer interface)."""

    #: as a fused step of System.step: whether its corrector is the chord method, and the
    #: Broyden variant of the same step (None where there is none)
    chord: bool = False
    broyden: "_Buffered | None" = None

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
        # a composed kernel (Problem._composed_kernel): its steps may use the chord
        self._composed = problem.stepwise and self._kernel_fn.is_a("MXFunction")
        # one evaluator per kernel, shared by the problem's systems (as the fused steps are;
        # the API's calls hold one lock)
        key = ("kernel", tuple(self.free_idx), tuple(self.pinned), len(self.p))
        ev = problem._steppers.get(key)
        if ev is None or ev._fn is not self._kernel_fn:
            # a composed kernel whose flows split: evaluated in parts on threads
            split = (problem.kernel_parts(tuple(self.free_idx), tuple(self.pinned),
                                          compiled.threads())
                     if self._composed and compiled.threads() > 1 else None)
            ev = problem._steppers[key] = (compiled.Evaluator(self._kernel_fn) if split is None
                                           else compiled.PartsEvaluator(self._kernel_fn, *split))
        self._kernel = ev
        self._n_active = len(self.active)
        self._stepper: _Buffered | None = None
        #: whether the steps' corrector is the chord method (known after the first step)
        self.chord = False
        #: residual evaluations of the chord corrector (``evaluations`` counts the kernel's)
        self.residuals = 0
        # the last four (y's bytes, G_y at y, its age, M and the watches' lower bounds at y),
        # for the chord corrector (see _jacobian_at)
        self._jac: list[tuple] = []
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
        normal to ``t``, or zero: :func:`pseudo_arclength.predicted`); corrector
        iterations on ``[G(z); t.(z - y_pred)/s] = 0``, each after the first only where the
        test of :func:`pseudo_arclength._iterate` (the scaled update, or Deuflhard's
        estimate of the error left after it, below ``tol`` relative) has not yet been met;
        the new unit tangent, the tangent's turn and the corrector's distance from the
        prediction.

        The corrector is Newton's method (up to ``CORRECTOR_ITERATIONS``, no more than
        ``max_iter``; the tangent and monitors from the last Jacobian), or, where the
        problem has a residual much cheaper than its kernel (:meth:`Problem.residual`, a
        composed kernel), the chord method: the bordered Jacobian at ``y`` (known from the
        step that reached ``y``), corrected by Broyden's rank-one updates along the
        prediction and along each update, residuals only, up to
        ``CHORD_ITERATIONS`` (no more than ``2 max_iter``), then one kernel evaluation at
        the solution for its tangent and monitors (exact there; after the fused call, so
        that a kernel in parts runs on threads: :class:`contin.compiled.PartsEvaluator`).
        Up to ``BROYDEN_STEPS``
        chord steps in a row end instead on a Broyden step: the Jacobian the updates left,
        its tangent corrected ``TANGENT_CORRECTIONS`` times by the residual's differences
        along it, and the values without derivatives (:meth:`Problem.values`: residual,
        monitors and extras exact); where a monitor changed sign over such a step, or a
        watch's lower bound is not positive at its end, the kernel is evaluated at its
        solution after all (the tangent, turn and curvature then the kernel's).  The iterations reported
        (which the step control and ``max_iter`` read) are those Newton's method would have
        taken, estimated from the chord's first update and contraction; a chord that does
        not contract (or has used its iterations) leaves the step to Python's Newton
        iterations from its last iterate (``state`` 0).

        Returns ``(z, iterations, t_new, turn, moved, M, X, state, last, zmax)``: ``state``
        is 1 where the iterations converged, 0 where they did not (``z`` is then the last
        iterate and ``last`` the scaled size of its update, to go on from), -1 where they
        gave non-finite numbers; ``zmax`` is ``max |z / s|``.
        """
        if self._stepper is None:
            # one per problem and free-parameter set (building it costs more than a step)
            cache = self.problem._steppers
            key = ("step", tuple(self.free_idx), tuple(self.pinned), len(self.p))
            if key not in cache:
                residual = self.problem.residual(tuple(self.free_idx), tuple(self.pinned))
                values = None if residual is None else self.problem.values(
                    tuple(self.free_idx), tuple(self.pinned))
                # the chord's steps end on the values; the kernel at a step's solution is
                # evaluated after it (evaluate: in parts, on threads), where it is due
                cache[key] = (_Buffered(self._step_function(CORRECTOR_ITERATIONS)) if residual is None
                              else _Buffered(self._chord_function(residual, CHORD_ITERATIONS,
                                                                  values, corrections=0)))
                cache[key].chord = residual is not None
                cache[key].broyden = None if values is None else _Buffered(
                    self._chord_function(residual, CHORD_ITERATIONS, values))
            self._stepper = cache[key]
            self.chord = self._stepper.chord
        chord = self.chord
        c = self._no_bend if bend is None else bend
        broyden = False
        try:
            if chord:
                Jy, age, My, By = self._jacobian_at(y)
                broyden = self._stepper.broyden is not None and age < BROYDEN_STEPS
                out = (self._stepper.broyden if broyden else self._stepper)(
                    y, t, ds, c, self.scale, self.p, tol, 2 * max_iter, Jy.ravel(order="F"))
            else:
                out = self._stepper(y, t, ds, c, self.scale, self.p, tol, max_iter)
        except RuntimeError:            # a singular bordered matrix: Python's iterations decide
            return (y, 0, t, 0.0, 0.0, None, None, -1, np.inf, np.inf)
        head = out[:6].tolist()
        it = int(head[1])
        d, m, n = self.dim, self._n_active, self.n_eq
        o = 6 + 2 * d
        end = len(out) - d
        state = 1 if head[0] > 0 else (0 if head[0] == 0 else -1)
        z, t_new, turn, M, bend = out[6:6 + d], out[6 + d:o], head[3], out[o:o + m], out[len(out) - d:]
        if chord:
            self.residuals += it + 1 + (TANGENT_CORRECTIONS if broyden else 0)
            J = out[end - 1 - n * d:end - 1].reshape((n, d), order="F")
            # in Newton's units (see _chord_function); a step not converged has used its
            # share of max_iter
            it = int(out[end - 1]) if state == 1 else min(max_iter - 1, (it + 1) // 2)
            end -= n * d + 1
            X = out[o + m:end]
            if state == 1 and (not broyden or self._changed(M, My, X, By)):
                # the kernel at z: its exact Jacobian, tangent, turn and curvature
                _, J, M, _, X = self.evaluate(z)
                t_new, turn, bend = self._tangent(J, t, ds)
            elif state == 1:
                self._keep_jacobian(z, J, age + 1, M, X)
        else:
            self.evaluations += it
            X = out[o + m:end]
        # the branch's curvature over this step (pseudo_arclength.curvature, computed in
        # the step function): the next step's bend
        self.last_bend = bend
        return (z, it, t_new, turn, head[4], M, X, state, head[5], head[2])

    def _changed(self, M: np.ndarray, My: np.ndarray | None, X: np.ndarray,
                 By: np.ndarray | None) -> bool:
        """Whether a monitor (``M`` against ``My`` at the step's start) changed sign, or a
        watch's lower bound (in the extras ``X``) is not positive (a watch near its surface,
        which may have touched it in the step), or either is unknown at the start."""
        if My is None or By is None:
            return True
        return bool(np.any((M > 0) != (My > 0)) or np.any(~(self._bounds(X) > 0)))

    def _bounds(self, X: np.ndarray) -> np.ndarray:
        c = self.problem.n_errors
        return X[c:c + len(self.problem.watches)]

    def _tangent(self, J: np.ndarray, t: np.ndarray, ds: float):
        """``(t_new, turn, bend)`` of :meth:`_step_outputs` from an exact Jacobian
        (:func:`tangent`, :func:`curvature`; a singular bordered Jacobian raises
        ConvergenceError, and the trace shortens the step)."""
        tn = tangent(J, self.scale, t)
        turn = math.acos(max(-1.0, min(1.0, float(tn @ t))))
        bend = curvature(t, tn, ds)
        return tn, turn, self._no_bend if bend is None else bend

    def _jacobian_at(self, y: np.ndarray):
        """``(G_y, age, M, B)`` at ``y``: the Jacobian that one of the last four kernel
        evaluations or chord steps left there (a step refused is retried from the same
        ``y``), or a kernel evaluation's; ``age``: the Broyden steps since the kernel's
        (0: the kernel's own); ``M``, ``B``: the monitors and the watches' lower bounds
        there (None where not known)."""
        key = y.tobytes()
        for k, *rest in self._jac:
            if k == key:
                return rest
        self.evaluate(y)
        return self._jac[-1][1:]

    def _keep_jacobian(self, y: np.ndarray, J: np.ndarray, age: int = 0,
                       M: np.ndarray | None = None, X: np.ndarray | None = None) -> None:
        B = None if X is None else self._bounds(X)
        self._jac = (self._jac + [(np.asarray(y, float).tobytes(), J, age, M, B)])[-4:]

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
        d = self.dim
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
        head, extra, _, bend = self._step_outputs(z, last, out, conv, count, y_pred, t, s, ds)
        return ca.Function("step", [y, t, ds, c, s, p, tol, kmax],
                           [ca.densify(ca.vertcat(head, extra, bend))])

    def _step_outputs(self, z, last, out, conv, count, y_pred, t, s, ds):
        """What a fused step returns, from its solution ``z`` (``last``: the size of its
        last update, ``conv``: whether it converged, ``count``: its iterations) and the
        kernel's output ``out`` there: ``(head, extra, J, bend)`` with ``head = [state;
        count; zmax; turn; moved; last; z; t_new; monitors]`` (see :meth:`step`)."""
        d, n = self.dim, self.n_eq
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
        return ca.vertcat(state, count, zmax, body), extra, J, bend

    def _chord_function(self, residual: ca.Function, iterations: int, values: ca.Function,
                        corrections: int = TANGENT_CORRECTIONS) -> ca.Function:
        """The fused step of :meth:`step` with the chord corrector: ``(y, t, ds, c, s, p,
        tol, max_iter, J) -> `` the outputs of :meth:`_step_function` with ``vec(G_y)`` at
        the solution before the curvature: the values there (``values``) and the Jacobian
        the updates left, its tangent corrected ``corrections`` times."""
        d, n, n_u = self.dim, self.n_eq, self.n_u
        y, t, c, s = (ca.MX.sym(name, d) for name in ("y", "t", "c", "s"))
        ds, tol, kmax = ca.MX.sym("ds"), ca.MX.sym("tol"), ca.MX.sym("max_iter")
        p = ca.MX.sym("p", len(self.p))
        Jy = ca.MX.sym("J", n, d)
        y_pred = y + (ds * t + 0.5 * ds * ds * c) * s
        slot = {i: j for j, i in enumerate(self.free_idx)}
        with_free = lambda z, p: ca.vertcat(*[z[n_u + slot[i]] if i in slot else p[i]
                                              for i in range(len(self.p))])
        R = lambda z, p: residual(z[:n_u], with_free(z, p))
        # one iteration: (v = [z; |dz/s|_inf; r(z); vec(A)], y_pred, t, s, p) -> v_new, with
        # Broyden's update of the bordered matrix A (in scaled unknowns: the secant
        # condition along the update, nothing changed across it)
        vs = [ca.MX.sym("v", 2 * d + 1 + d * d), *(ca.MX.sym(nm, d) for nm in ("y_pred", "t", "s")),
              ca.MX.sym("p", len(self.p))]
        v, yp, ts, ss, ps = vs
        z, r, A = v[:d], v[d + 1:2 * d + 1], ca.reshape(v[2 * d + 1:], d, d)
        dz = -ca.solve(A, r, "qr")
        z1 = z + dz
        r1 = ca.vertcat(R(z1, ps), ca.dot(ts, (z1 - yp) / ss))
        w = dz / ss
        A1 = A + ca.mtimes(r1, (w / ss).T) / ca.fmax(ca.dot(w, w), 1e-300)
        again = ca.Function("again", vs, [ca.vertcat(z1, ca.mmax(ca.fabs(w)), r1, ca.vec(A1))])
        keep = ca.Function("keep", vs, [v])
        choose = ca.Function.if_else("next_iteration", keep, again)
        # the start: the Jacobian at y, updated along the prediction (where the branch's
        # curvature changes it most), and the residual there
        Ay = ca.vertcat(Jy, (t / s).T)
        r0 = ca.vertcat(R(y_pred, p), 0)
        w0 = (y_pred - y) / s
        A0 = Ay + ca.mtimes(r0 - ca.mtimes(Ay, y_pred - y) * ca.vertcat(ca.DM.ones(n), 0),
                            (w0 / s).T) / ca.fmax(ca.dot(w0, w0), 1e-300)
        v = again(ca.vertcat(y_pred, 0, r0, ca.vec(A0)), y_pred, t, s, p)
        bound = lambda z: tol * (1 + ca.mmax(ca.fabs(z / s)))
        conv = v[d] <= bound(v[:d])
        failed = ca.MX(0)
        count = ca.MX(1)
        first, second = v[d], None
        for _ in range(iterations - 1):
            prev = v[d]
            stop = ca.logic_or(ca.logic_or(conv, failed), count >= kmax)
            v = choose(stop, v, y_pred, t, s, p)
            st = v[d]
            theta = st / prev
            done = ca.logic_or(st <= bound(v[:d]), ca.logic_and(
                theta < 0.5, theta / (1 - theta) * st <= bound(v[:d])))
            fresh = ca.logic_not(stop)
            count = count + fresh
            conv = ca.logic_or(conv, ca.logic_and(fresh, done))
            # not contracting: Newton's iterations (Python) from here
            failed = ca.logic_or(failed, ca.logic_and(fresh, ca.logic_and(
                ca.logic_not(done), theta >= 0.9)))
            if second is None:
                second = st
        z, last = v[:d], v[d]
        # the iterations Newton's method would have taken (what the step control reads):
        # its errors e_{k+1} = kappa e_k^2 from the prediction's (the first update), with
        # kappa from the chord's contraction, theta = kappa |z - y| (scaled)
        kappa = second / ca.fmax(first, 1e-300) / ca.fmax(2 * ca.mmax(ca.fabs((z - y) / s)), 1e-300)
        # (with the test of the iterations: the update below the bound, or Deuflhard's
        # estimate of the error left after it; measured on the lumped chain, N = 4: the
        # count Newton's method took in 22 of 24 steps, one more in the others)
        e, pe, newton, going = first, ca.MX(0), ca.MX(1), ca.MX(1)
        for k in range(CORRECTOR_ITERATIONS + 4):
            theta = e / ca.fmax(pe, 1e-300)
            met = ca.logic_or(e <= bound(z), ca.logic_and(
                k > 0, ca.logic_and(theta < 0.5, theta / (1 - theta) * e <= bound(z))))
            going = ca.logic_and(going, ca.logic_not(met))
            newton = newton + going
            pe = ca.if_else(going, e, pe)
            e = ca.if_else(going, kappa * e * e, e)
        newton = ca.if_else(count > 1, newton, 1)
        # the values at the solution, and the Jacobian the updates left there (the
        # secant condition along the last update holds): no derivatives evaluated
        V = values(z[:n_u], with_free(z, p))
        # the scaled Jacobian the updates left, corrected along the tangent by the
        # residual's derivative there (differences of the exact residual), and the
        # tangent of the corrected one, TANGENT_CORRECTIONS times
        Js = ca.reshape(v[2 * d + 1:], d, d)[:n, :] * ca.repmat(s.T, n, 1)
        e = ca.vertcat(ca.DM.zeros(n), 1.0)
        tn = ca.solve(ca.vertcat(Js, t.T), e, "qr")
        tn = tn / ca.norm_2(tn)
        G0 = V[:n]
        eps = DIFFERENCE * (1 + ca.mmax(ca.fabs(z / s)))
        for _ in range(corrections):
            Jt = (R(z + eps * tn * s, p) - G0) / eps
            Js = Js + ca.mtimes(Jt - ca.mtimes(Js, tn), tn.T)
            tn = ca.solve(ca.vertcat(Js, t.T), e, "qr")
            tn = tn / ca.norm_2(tn)
        Jb = Js / ca.repmat(s.T, n, 1)
        m = self._n_active
        out = ca.vertcat(V[:n], ca.vec(Jb), V[n:n + m], ca.MX(m * d, 1), V[n + m:])
        head, extra, J, bend = self._step_outputs(z, last, out, conv, count, y_pred, t, s, ds)
        return ca.Function("chord_step", [y, t, ds, c, s, p, tol, kmax, Jy],
                           [ca.densify(ca.vertcat(head, extra, ca.vec(J), newton, bend))])

    def defect(self, y: np.ndarray) -> float:
        """How far ``y`` is from a solution, as the size of the smallest Newton update that
        would correct it (relative to ``1 + |y|``): meaningful also where the residual is
        amplified by ill-conditioning (a long arc near a saddle)."""
        G, J, _, _, _ = self.evaluate(y)
        return newton_defect(G, J, y)

    def extras(self, y: np.ndarray) -> np.ndarray:
        """The extra outputs ``X`` of :meth:`evaluate` at ``y``: from the values without
        derivatives where the kernel is composed (:meth:`Problem.values`), else from the
        kernel."""
        values = self.problem.values(tuple(self.free_idx), tuple(self.pinned)) if self._composed else None
        if values is None:
            return self.evaluate(y)[4]
        out = np.asarray(values(y[: self.n_u], self.params(y))).ravel()
        return out[self.n_eq + self._n_active:]

    def evaluate(self, y: np.ndarray):
        """``(G, G_y, M, M_y, X)`` at ``y`` for the active monitors (one CasADi call);
        ``X`` holds the problem's extra outputs (segment error estimates and watch values,
        see :meth:`Problem.errors` and :meth:`Problem.watch_minima`)."""
        self.evaluations += 1
        parts = self._split(self._kernel(y[: self.n_u], self.params(y)))
        if self._composed:      # only a composed kernel's steps use it (the chord)
            self._keep_jacobian(y, np.array(parts[1]), 0, parts[2], parts[4])
        return parts


def tangent(J: np.ndarray, scale: np.ndarray, previous: np.ndarray | None) -> np.ndarray:
    """Unit null vector of ``J`` in scaled unknowns, oriented along ``previous``."""
    Js = J * scale
    try:
        if previous is None:
            t = np.linalg.svd(Js)[2][-1]
        else:
            t = np.linalg.solve(np.vstack([Js, previous]),
                                np.concatenate([np.zeros(J.shape[0]), [1.0]]))
            t /= np.linalg.norm(t)
            if t @ previous < 0:
                t = -t
    except np.linalg.LinAlgError:
        raise ConvergenceError("no tangent (singular bordered Jacobian)") from None
    if not np.all(np.isfinite(t)):
        raise ConvergenceError("no tangent (non-finite)")
    return t


def curvature(t: np.ndarray, t_new: np.ndarray, ds: float) -> np.ndarray | None:
    """The branch's curvature vector after a step of length ``ds`` that turned the unit
    tangent from ``t`` to ``t_new`` (scaled unknowns): ``(t_new - t) / ds`` without its
    component along ``t_new`` (so that the next prediction's offset is normal to the
    arclength condition's direction and the points solved for are those of the tangent
    predictor), or None after a step of length 0."""
    if not ds > 0:
        return None
    c = (t_new - t) / ds
    return c - float(c @ t_new) * t_new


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
