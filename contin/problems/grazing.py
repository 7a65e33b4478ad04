"""Grazing orbit: a segment of one mode that leaves surface ``start`` and
reaches surface ``end`` tangentially.

Unknowns: the initial state ``x0`` and the duration ``T``.  Equations
(planar systems, two states): ``h_start(x0) = 0``, ``h_end(x(T)) = 0`` and
``dh_end/dt(x(T)) = 0``.  With Coulomb friction this is the basin boundary
between an equilibrium and a stick-slip cycle (the limit of an unstable
periodic orbit of a regularised friction law).

Monitors (terminal, positive where the orbit exists): ``h_limit(x0)`` signed
so, whose zero is where the start point meets the surface ``limit`` (there the
grazing orbit coincides with a genuine orbit of the hybrid system: the model's
fold); and ``T``.  Inside the segment every exit surface of the mode is watched.
The orbit is unstable: its saltation matrix is singular at the tangency.
"""
from __future__ import annotations

from typing import Mapping

import casadi as ca
import numpy as np

from ..errors import ModelError
from ..flow import SegmentPlan, dense_flow, dense_plan
from ..model import GrazingObject
from .. import simulate
from .base import Expressions, Monitor, Problem
from .segments import build_segment, sampled


class Grazing(Problem):
    kind = "grazing"

    def _build(self):
        m = self.model
        obj = m.objects[self.obj_name]
        assert isinstance(obj, GrazingObject)
        self.decl = obj
        if len(m.state_names) != 2:
            raise ModelError(f"grazing orbit {obj.name}: defined for planar models only "
                             f"(2 states), model {m.name} has {len(m.state_names)}")
        self.segment_modes = [obj.mode]
        self.segment_labels = [obj.mode]
        self.segment_time_index = [2]
        if self._plan is None:
            self._plan = (SegmentPlan(self.opts.steps),)
        p = m.psym
        u = ca.SX.sym("u", 3)
        x0, T = u[0:2], u[2]
        self._x0 = x0
        seg = build_segment(m, obj.mode, obj.end, x0, T, p, self.opts, self._plan[0], 0, obj.mode)
        xe = seg.end
        hs = ca.Function("hs", [m.x, p], [m.surfaces[obj.start].guard])
        ge = m.surfaces[obj.end].guard
        he = ca.Function("he", [m.x, p], [ge])
        dhe = ca.Function("dhe", [m.x, p], [ca.jtimes(ge, m.x, m.modes[obj.mode].field)])
        hl = ca.Function("hl", [m.x, p], [m.surfaces[obj.limit].guard])
        F = ca.vertcat(hs(x0, p), he(xe, p), dhe(xe, p))
        # positive before the start point reaches `limit` (crossed in its declared direction)
        before = -m.surfaces[obj.limit].direction * hl(x0, p)
        M = [before, T]
        self.unknown_names = [f"{s}0[{obj.mode}]" for s in m.state_names] + [f"T[{obj.mode}]"]
        self.monitors = [
            Monitor(f"limit[{obj.limit}]", obj.limit_label, True, "non-smooth",
                    f"start point of the grazing orbit reached surface {obj.limit}"),
            Monitor(f"T[{obj.mode}]", f"vanishing:{obj.mode}", True, "existence",
                    f"duration of {obj.mode} reached zero"),
        ]
        # the modes that leave through `limit` (e.g. stick -> release): at the start point
        # their flow must cross `limit` in its declared direction, else meeting `limit`
        # there is no release (e.g. beyond the peak of a softening spring's torque)
        lim = m.surfaces[obj.limit]
        for (src, surf), tr in m.transitions.items():
            if surf == obj.limit:
                rate = ca.Function("rate", [m.x, p], [ca.jtimes(lim.guard, m.x, m.modes[src].field)])
                M.append(lim.direction * rate(x0, p))
                self.monitors.append(Monitor(
                    f"transversality[{src}->{obj.limit}]", lim.tangency_label, True, "existence",
                    f"the flow of {src} at the start point no longer crosses {obj.limit}"))
        M = ca.vertcat(*M)
        f = m.vector_field(obj.mode)
        pts = dense_flow(lambda x, q: f(x, q), x0, T, p, self.opts, self._plan[0])
        tt = ca.horzcat(*[T * c for c in dense_plan(self.opts, self._plan[0]).fractions])
        nodes_t = ca.horzcat(*[T * c for c in self._plan[0].fractions])
        self.watch_exprs = list(seg.watch_exprs)
        watch = [(w, v, r, nodes_t) for w, (v, r) in zip(seg.watches, seg.watch_values)]
        dense = [(w, *sampled(m, obj.mode, e, pts, p), tt) for w, e in zip(seg.watches, seg.watch_exprs)]
        ex = Expressions(F=F, M=M, orbit=[ca.horzcat(*pts)], orbit_time=[tt],
                         orbit_modes=[obj.mode], stability=ca.SX(1, 1), errors=seg.error,
                         watch=watch, dense_watch=dense)
        return u, ex

    def _segment_start(self, i: int) -> ca.SX:
        return self._x0

    def guess(self, values: Mapping[str, float]) -> np.ndarray:
        xg = self.declared_guess(values)
        return simulate.grazing_guess(self.model, self.decl, xg, values)

    def stability(self, S: np.ndarray) -> tuple[bool, np.ndarray]:
        return False, np.array([np.inf])

    def scalars(self, u: np.ndarray) -> dict[str, float]:
        return {f"time:{self.decl.mode}": float(u[2]), "period": float(u[2])}
