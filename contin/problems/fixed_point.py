"""Equilibrium of one mode: ``f(x, p) = 0``.

Monitors, one per detector of :mod:`contin.bifurcations` (non-terminal, kind "smooth"):

* ``det``: ``det(f_x)``, whose sign change is a smooth fold (limit point) of the
  equilibrium branch (label ``"fold"``);
* ``hopf`` (two or more states): ``det(2 f_x (.) I) = prod_{i<j}(lambda_i + lambda_j)``,
  whose sign change is a Hopf point or a neutral saddle (label ``"hopf"``; the located
  point is classified by :meth:`FixedPoint.special_data`, which relabels neutral saddles
  and gives a Hopf point's frequency and first Lyapunov coefficient).

Terminal monitors (kind "non-smooth"): the equilibrium must lie in its mode's region,
on the inner side of each of the mode's exit surfaces (``inside[<surface>]``:
``-direction * guard``, label ``"boundary:<surface>"``) and where each condition the mode
holds is positive (``holds[<name>]``, label ``<name>``).  A zero is a boundary
equilibrium: the branch ends there, and a start outside the region is refused as
virtual.

Stability: eigenvalues of ``f_x``.
"""
from __future__ import annotations

import math
from typing import Mapping, Sequence

import casadi as ca
import numpy as np

from ..bifurcations import hopf, monitors
from ..errors import ConvergenceError
from ..model import FixedPointObject
from .base import Expressions, Monitor, Problem


#: a zero of det f_x where |w^T f_p| / |f_p| is below this is a branch point, not a fold
BRANCH_POINT = 1e-6


def region(model, mode: str) -> list[tuple[str, str, ca.SX, str]]:
    """Where an equilibrium of ``mode`` is one of the system: on the inner side of every
    exit surface of the mode (``-direction * guard > 0``, as a segment of the mode watches
    them) and where every condition the mode holds is positive.  ``(monitor, label,
    expression of the model's states, message)`` for each; a zero is a boundary
    equilibrium, beyond which the mode's equilibrium is virtual."""
    out = []
    for tr in model.exits(mode):
        s = model.surfaces[tr.surface]
        out.append((f"inside[{tr.surface}]", f"boundary:{tr.surface}", -s.direction * s.guard,
                    f"the equilibrium of mode {mode} reaches its exit surface {tr.surface} "
                    f"(a boundary equilibrium: beyond it the equilibrium is virtual)"))
    for name, expr in model.modes[mode].holds:
        out.append((f"holds[{name}]", name, expr,
                    f"condition {name} of mode {mode} reaches zero at the equilibrium (beyond "
                    f"it the equilibrium is virtual)"))
    return out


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
        found = monitors(self.kind, Fx)
        self.detectors = {d.monitor: d for d, _ in found}
        self.monitors = [Monitor(d.monitor, d.label, False, "smooth", d.message) for d, _ in found]
        values = [e for _, e in found]
        for name, label, expr, msg in region(m, obj.mode):
            values.append(ca.Function("region", [m.x, m.psym], [expr])(x, m.psym))
            self.monitors.append(Monitor(name, label, True, "non-smooth", msg))
        M = ca.vertcat(*values)
        ex = Expressions(F=F, M=M, orbit=[x], orbit_time=[ca.SX(0)],
                         orbit_modes=[obj.mode], stability=Fx)
        return x, ex

    def guess(self, values: Mapping[str, float]) -> np.ndarray:
        return self.declared_guess(values)

    def stabilities(self, S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # a non-finite Jacobian (extreme parameter values) has no eigenvalues: NaN, unstable
        good = np.all(np.isfinite(S), axis=(1, 2))
        ev = np.full(S.shape[:2], np.nan, complex)
        if np.any(good):
            e = np.linalg.eigvals(S[good])
            ev[good] = np.take_along_axis(e, np.lexsort((e.imag, e.real), axis=-1), axis=1)
        return good & np.all(ev.real < 0, axis=1), ev

    def special_data(self, monitor: str, u: np.ndarray, p: np.ndarray,
                     free: Sequence[str] = ()) -> dict:
        """Facts about a located zero of ``monitor`` at unknowns ``u`` and parameters ``p``
        (the model's order): a ``"label"`` entry renames the point (a neutral saddle is
        not a Hopf point), ``"message"`` replaces its message.

        Hopf point: ``frequency``, ``period``, ``lyapunov`` (first Lyapunov coefficient,
        ``<q, q> = 1``), ``criticality`` and, with ``free``, ``alpha1`` (the crossing speed
        ``Re d lambda / d free[0]``).  Fold: the smallest singular value of ``f_x`` and
        ``transversality`` ``|w^T f_p| / |f_p|`` (near 0: a branch point, not a fold).
        Nothing on curves of two or more free parameters.
        """
        det_ = self.detectors.get(monitor)
        if det_ is None or len(free) > 1:
            # on a curve in two parameters the other monitors' zeros are codimension-2
            # points (e.g. Bogdanov-Takens on a Hopf curve): see bifurcations.codim2
            return {}
        u = np.asarray(u, float)
        p = np.asarray(p, float)
        f = self.model.vector_field(self.decl.mode)
        x, ps = ca.SX.sym("x", u.size), ca.SX.sym("p", p.size)
        F = f(x, ps)
        fx = np.array(ca.Function("fx", [x, ps], [ca.jacobian(F, x)])(u, p))
        param = self.model.index(free[0]) if free else None
        if det_.label == "fold":
            fp = None
            if param is not None:
                fp = np.array(ca.Function("fp", [x, ps], [ca.jacobian(F, ps)])(u, p))[:, param]
            out = det_.classify(fx, fp=fp)
            if out.get("transversality", 1.0) < BRANCH_POINT:
                out.update(label="branch-point", message="branch point of the fixed point "
                           "(det f_x = 0 with f_p in the range of f_x: no fold)")
            return out
        out = det_.classify(fx)
        if out.get("label") != "hopf":
            return out
        try:
            nf = hopf.normal_form(f, u, p, param=param)
        except ConvergenceError as e:
            out["message"] = f"{det_.message}; no Lyapunov coefficient ({e})"
            return out
        out.update({"lyapunov": nf.l1, "criticality": nf.criticality})
        if param is not None and math.isfinite(nf.alpha1):
            out["alpha1"] = nf.alpha1
        out["message"] = (f"Hopf point ({nf.criticality}, first Lyapunov coefficient "
                          f"{nf.l1:.6g}, period {nf.period:.6g})")
        return out
