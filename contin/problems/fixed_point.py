"""Equilibrium of one mode: ``f(x, p) = 0``.

Monitor: ``det(f_x)``, whose sign change is a smooth fold (limit point) of
the equilibrium branch.  Stability: eigenvalues of ``f_x``.
"""
from __future__ import annotations

from typing import Mapping

import casadi as ca
import numpy as np

from ..model import FixedPointObject
from .base import Expressions, Monitor, Problem


class FixedPoint(Problem):
    kind = "fixed-point"

    def _build(self):
        m = self.model
        obj = m.objects[self.obj_name]
        assert isinstance(obj, FixedPointObject)
        self.decl = obj
        self.segment_modes = [obj.mode]
        x = ca.SX.sym("x", len(m.state_names))
        f = m.vector_field(obj.mode)
        F = f(x, m.psym)
        Fx = ca.jacobian(F, x)
        self.unknown_names = list(m.state_names)
        self.monitors = [Monitor("det", "fold", False, "smooth",
                                 "smooth fold of the fixed point (det f_x = 0)")]
        ex = Expressions(F=F, M=ca.det(Fx), orbit=[x], orbit_time=[ca.SX(0)],
                         orbit_modes=[obj.mode], stability=Fx)
        return x, ex

    def guess(self, values: Mapping[str, float]) -> np.ndarray:
        return np.asarray(self.decl.guess(values), dtype=float)

    def stabilities(self, S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ev = np.linalg.eigvals(S)
        ev = np.take_along_axis(ev, np.lexsort((ev.imag, ev.real), axis=-1), axis=1)
        return np.all(ev.real < 0, axis=1), ev

