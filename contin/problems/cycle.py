"""Periodic orbit through a fixed sequence of modes: multi-segment shooting.

Unknowns, per segment ``i``: its initial state ``x0_i`` and duration ``T_i``.
Equations, per segment: the end state lies on the segment's exit surface,
``h_i(phi_i(x0_i, T_i)) = 0``, and the next segment starts at its image under
the reset map, ``x0_{i+1} = R_i(phi_i(x0_i, T_i))`` (cyclically, which closes
the orbit).  Each segment starts on a surface, which fixes the phase.

Monitors (terminal: the orbit ceases to exist where one changes sign):

* transversality ``d_i * dh_i/dt`` at each segment end, positive for a proper
  crossing; its zero is a tangential arrival (the *non-smooth fold* when the
  model labels the surface ``"fold"``);
* each duration ``T_i`` (a segment that shrinks to nothing).

Stability: Floquet multipliers of the monodromy matrix
``M = S_m Phi_m ... S_1 Phi_1`` with segment fundamental matrices ``Phi_i``
and saltation matrices ``S_i = R_x + (f_+ - R_x f_-) h_x / (h_x f_-)``.
"""
from __future__ import annotations

from typing import Mapping

import casadi as ca
import numpy as np

from ..errors import ModelError
from ..flow import dense_flow, flow, resolution_monitor
from ..model import CycleObject
from .. import simulate
from .base import Expressions, Monitor, Problem


class Cycle(Problem):
    kind = "cycle"

    def _build(self):
        m = self.model
        obj = m.objects[self.obj_name]
        assert isinstance(obj, CycleObject)
        self.decl = obj
        modes = list(obj.modes)
        self.segment_modes = modes
        n = len(m.state_names)
        k = len(modes)
        for i, mode in enumerate(modes):
            tr = m.transitions.get(mode)
            nxt = modes[(i + 1) % k]
            if tr is None or tr.target != nxt:
                raise ModelError(f"cycle {obj.name}: mode {mode} has no transition into {nxt}")
        p = m.psym
        u = ca.SX.sym("u", k * (n + 1))
        x0 = [u[i * (n + 1): i * (n + 1) + n] for i in range(k)]
        T = [u[i * (n + 1) + n] for i in range(k)]
        F, M, orbit, times, inside = [], [], [], [], []
        Mono = ca.SX.eye(n)
        self.unknown_names = []
        for i, mode in enumerate(modes):
            self.unknown_names += [f"{s}0[{mode}]" for s in m.state_names] + [f"T[{mode}]"]
            f = m.vector_field(mode)
            field = lambda x, q, f=f: f(x, q)
            tr = m.transitions[mode]
            surf = m.surfaces[tr.surface]
            h = ca.Function("h", [m.x, p], [surf.guard])
            hx = ca.Function("hx", [m.x, p], [ca.jacobian(surf.guard, m.x)])
            R = ca.Function("R", [m.x, p], [tr.reset])
            Rx = ca.Function("Rx", [m.x, p], [ca.jacobian(tr.reset, m.x)])
            xe = flow(field, x0[i], T[i], p, self.opts)
            xplus = R(xe, p)
            F.append(h(xe, p))
            F.append(x0[(i + 1) % k] - xplus)
            fminus = f(xe, p)
            gx = hx(xe, p)
            M.append(surf.direction * ca.mtimes(gx, fminus))
            M.append(T[i])
            self.monitors.append(Monitor(
                f"transversality[{mode}->{surf.name}]", surf.tangency_label, True, "non-smooth",
                f"arrival of {mode} on {surf.name} became tangential"))
            self.monitors.append(Monitor(f"T[{mode}]", f"vanishing:{mode}", True, "existence",
                                         f"duration of {mode} reached zero"))
            jac = ca.Function("fx", [m.x, p], [ca.jacobian(m.modes[mode].field, m.x)])
            M.append(resolution_monitor(jac, x0[i], T[i], p, self.opts))
            self.monitors.append(Monitor(f"resolution[{mode}]", "resolution", True, "numerical",
                                         f"segment {mode} too long for {self.opts.steps} steps"))
            Phi = ca.jacobian(xe, x0[i])
            fnext = m.vector_field(modes[(i + 1) % k])(xplus, p)
            Rxe = Rx(xe, p)
            S = Rxe + ca.mtimes(fnext - ca.mtimes(Rxe, fminus), gx) / ca.mtimes(gx, fminus)
            Mono = ca.mtimes(ca.mtimes(S, Phi), Mono)
            pts = dense_flow(field, x0[i], T[i], p, self.opts)
            orbit.append(ca.horzcat(*pts))
            inside += [-surf.direction * h(q, p) for q in pts[1:-1]]
            nd = len(pts) - 1
            times.append(ca.horzcat(*[T[i] * j / nd for j in range(nd + 1)]))
        ex = Expressions(F=ca.vertcat(*F), M=ca.vertcat(*M), orbit=orbit, orbit_time=times,
                         orbit_modes=modes, stability=Mono, interior=ca.vertcat(*inside))
        return u, ex

    def guess(self, values: Mapping[str, float]) -> np.ndarray:
        x = np.asarray(self.decl.guess(values), dtype=float)
        return simulate.cycle_guess(self.model, self.decl.modes, x, values, name=self.obj_name)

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
        n = len(self.model.state_names)
        k = len(self.segment_modes)
        out = {f"time:{mode}": float(u[i * (n + 1) + n]) for i, mode in enumerate(self.segment_modes)}
        out["period"] = float(sum(u[i * (n + 1) + n] for i in range(k)))
        return out
