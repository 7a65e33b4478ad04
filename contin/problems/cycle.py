"""Periodic orbit declared by its segment signature: multi-segment shooting.

The signature is a sequence of ``(mode, exit surface)`` pairs
(:meth:`contin.model.HybridModel.signature`).  Unknowns, per segment ``i``: its
initial state ``x0_i`` and duration ``T_i``.  Equations, per segment: the end state
lies on the segment's exit surface, ``h_i(phi_i(x0_i, T_i)) = 0``, and the next
segment starts at its image under the transition's reset map (the identity for a
Poincaré section), ``x0_{i+1} = R_i(phi_i(x0_i, T_i))``, cyclically, which closes the
orbit.  Each segment starts on a surface, which fixes the phase; a one-segment
signature on a section is a smooth periodic orbit.

Monitors (terminal: the orbit ceases to exist where one changes sign):

* transversality ``d_i * dh_i/dt`` at each segment end, positive for a proper
  crossing; its zero is a tangential arrival (the *non-smooth fold* when the
  model labels the surface ``"fold"``);
* each duration ``T_i`` (a segment that shrinks to nothing);
* for an exit surface restricted by ``where``: that condition at the end state.

Watches (see :mod:`contin.problems.segments`): every exit surface of each segment's
mode and every condition the mode must hold, inside the segment.

Stability: Floquet multipliers of the monodromy matrix
``M = S_m Phi_m ... S_1 Phi_1`` with segment fundamental matrices ``Phi_i``
and saltation matrices ``S_i = R_x + (f_+ - R_x f_-) h_x / (h_x f_-)``.  At a
tangential arrival (``h_x f_- = 0``, e.g. a grazing impact) with a jump
``f_+ - R_x f_- != 0`` the saltation matrix is singular and the computed monodromy is
round-off: where the jump term's gain ``|f_+ - R_x f_-| |h_x| / |h_x f_-|`` exceeds
``1 / TANGENTIAL`` the stability matrix is NaN (multipliers unknown, not stable).  The
multiplier test functions (``detect``) are declared undefined at the transversality
monitors' zeros (``Monitor.undefined_at``): not tracked on a curve of a tangential
arrival, and not reported at a branch's terminal tangency.
"""
from __future__ import annotations

import functools
from typing import Mapping

import casadi as ca
import numpy as np

from ..flow import SegmentPlan, dense_flow, dense_plan
from ..model import CycleObject
from .. import simulate
from .base import Expressions, Monitor, Problem
from .segments import build_segment, sampled, segment_labels

#: an arrival whose saltation jump term is amplified by more than 1 / TANGENTIAL (about
#: 1 / sqrt(eps)) is tangential to working precision: the monodromy there is not known
TANGENTIAL = 1e-8


class Cycle(Problem):
    kind = "cycle"

    def _build(self):
        m = self.model
        obj = m.objects[self.obj_name]
        assert isinstance(obj, CycleObject)
        self.decl = obj
        self.signature = m.signature(obj)
        modes = [mode for mode, _ in self.signature]
        self.segment_modes = modes
        labels = segment_labels(modes)
        self.segment_labels = labels
        n = len(m.state_names)
        k = len(modes)
        if self._plan is None:
            self._plan = tuple(SegmentPlan(self.opts.steps) for _ in modes)
        p = m.psym
        u = ca.SX.sym("u", k * (n + 1))
        self._x0 = x0 = [u[i * (n + 1): i * (n + 1) + n] for i in range(k)]
        T = [u[i * (n + 1) + n] for i in range(k)]
        self.segment_time_index = [i * (n + 1) + n for i in range(k)]
        F, M, orbit, times, errors, watch, dense_watch = [], [], [], [], [], [], []
        Mono = ca.SX.eye(n)
        tangential = []            # per arrival: its saltation matrix is round-off
        self.unknown_names = []
        for i, ((mode, exit), label) in enumerate(zip(self.signature, labels)):
            self.unknown_names += [f"{s}0[{label}]" for s in m.state_names] + [f"T[{label}]"]
            surf = m.surfaces[exit]
            nxt = modes[(i + 1) % k]
            if surf.section:
                reset = m.x
            else:
                reset = m.transition(mode, exit).reset
            f = m.vector_field(mode)
            h = ca.Function("h", [m.x, p], [surf.guard])
            hx = ca.Function("hx", [m.x, p], [ca.jacobian(surf.guard, m.x)])
            R = ca.Function("R", [m.x, p], [reset])
            Rx = ca.Function("Rx", [m.x, p], [ca.jacobian(reset, m.x)])
            seg = build_segment(m, mode, exit, x0[i], T[i], p, self.opts, self._plan[i], i, label)
            xe = seg.end
            xplus = R(xe, p)
            F.append(h(xe, p))
            F.append(x0[(i + 1) % k] - xplus)
            errors.append(seg.error)
            fminus = f(xe, p)
            gx = hx(xe, p)
            M.append(surf.direction * ca.mtimes(gx, fminus))
            self.monitors.append(Monitor(
                f"transversality[{label}->{exit}]", surf.tangency_label, True, "non-smooth",
                f"arrival of {label} on {exit} became tangential"))
            M.append(T[i])
            self.monitors.append(Monitor(f"T[{label}]", f"vanishing:{label}", True, "existence",
                                         f"duration of segment {label} reached zero"))
            if surf.where is not None:
                wfn = ca.Function("where", [m.x, p], [surf.where])
                M.append(wfn(xe, p))
                self.monitors.append(Monitor(
                    f"where[{label}->{exit}]", f"switch:{exit}", True, "non-smooth",
                    f"segment {label} arrives on the part of {exit}'s guard where {exit} "
                    f"does not apply"))
            Phi = ca.jacobian(xe, x0[i])
            fnext = m.vector_field(nxt)(xplus, p)
            Rxe = Rx(xe, p)
            jump = fnext - ca.mtimes(Rxe, fminus)
            rate = ca.mtimes(gx, fminus)
            S = Rxe + ca.mtimes(jump, gx) / rate
            tangential.append(ca.fabs(rate) < TANGENTIAL * ca.norm_2(jump) * ca.norm_2(gx))
            Mono = ca.mtimes(ca.mtimes(S, Phi), Mono)
            nodes_t = ca.horzcat(*[T[i] * c for c in self._plan[i].fractions])
            for w, (vals, rates), expr in zip(seg.watches, seg.watch_values, seg.watch_exprs):
                watch.append((w, vals, rates, nodes_t))
                self.watch_exprs.append(expr)
            field = lambda x, q, f=f: f(x, q)
            pts = dense_flow(field, x0[i], T[i], p, self.opts, self._plan[i])
            orbit.append(ca.horzcat(*pts))
            tt = ca.horzcat(*[T[i] * c for c in dense_plan(self.opts, self._plan[i]).fractions])
            times.append(tt)
            for w, expr in zip(seg.watches, seg.watch_exprs):
                dense_watch.append((w, *sampled(m, mode, expr, pts, p), tt))
        detect = obj.detect if obj.detect is not None else (
            k == 1 and m.surfaces[self.signature[0][1]].section)
        if detect:
            # multiplier test functions of the monodromy (trivial multiplier deflated along
            # the flow direction at the orbit's start)
            from ..bifurcations import monitors
            self._flow0 = m.vector_field(modes[0])(x0[0], p)
            # undefined where an arrival is tangential (the saltation matrix divides by
            # its rate): not tracked on such a point's curve, not reported at its zero
            arrivals = tuple(mon.name for mon in self.monitors
                             if mon.name.startswith("transversality["))
            for d, e in monitors("cycle", Mono, self._flow0):
                M.append(e)
                self.monitors.append(Monitor(d.monitor, d.label, False, "smooth", d.message,
                                             undefined_at=arrivals))
        # the multipliers are unknown where an arrival is tangential (see the module docstring)
        stability = ca.if_else(functools.reduce(ca.logic_or, tangential), ca.DM.nan(n, n), Mono)
        ex = Expressions(F=ca.vertcat(*F), M=ca.vertcat(*M), orbit=orbit, orbit_time=times,
                         orbit_modes=modes, stability=stability, errors=ca.vertcat(*errors),
                         watch=watch, dense_watch=dense_watch)
        return u, ex

    def _segment_start(self, i: int) -> ca.SX:
        return self._x0[i]

    def guess(self, values: Mapping[str, float]) -> np.ndarray:
        x = self.declared_guess(values)
        return simulate.cycle_guess(self.model, self.signature, x, values, name=self.obj_name)

    def stabilities(self, S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        good = np.all(np.isfinite(S), axis=(1, 2))
        mu = np.full(S.shape[:2], np.nan, complex)
        stable = np.zeros(len(S), bool)
        if np.any(good):
            ev = np.linalg.eigvals(S[good])
            trivial = np.argmin(np.abs(ev - 1.0), axis=1)
            rows = np.arange(len(ev))
            first = ev[rows, trivial]
            mask = np.ones(ev.shape, bool)
            mask[rows, trivial] = False
            rest = ev[mask].reshape(len(ev), -1)
            order = np.argsort(-np.abs(rest), axis=1)
            rest = np.take_along_axis(rest, order, axis=1)
            mu[good] = np.concatenate([first[:, None], rest], axis=1)
            stable[good] = np.all(np.abs(rest) < 1.0, axis=1)
        return stable, mu

    def scalars(self, u: np.ndarray) -> dict[str, float]:
        out = {f"time:{label}": float(u[j]) for label, j in
               zip(self.segment_labels, self.segment_time_index)}
        out["period"] = float(sum(u[j] for j in self.segment_time_index))
        return out

    def scalar_columns(self, U: np.ndarray) -> dict[str, np.ndarray]:
        U = np.atleast_2d(U)
        out = {f"time:{label}": U[:, j].copy() for label, j in
               zip(self.segment_labels, self.segment_time_index)}
        out["period"] = U[:, self.segment_time_index].sum(axis=1)
        return out
