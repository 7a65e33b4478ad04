"""Closed form of the drill-string pendulum for k2 = 0 (docs: shared/reference/model.md).

Physical convention (the printed one is its mirror image and has the same
bifurcation values): ``x = psi - psi*``, ``v = w - Omega2``; slip obeys
``x'' + (c1/J1) x' + (k1/J1) x = 0`` with ``x(0) = (Tbs - Tbd - c1*Omega2)/k1``
(physical friction values, static above dynamic), ``x'(0) = Omega2`` and
``w = Omega2 - x'``.  With ``s = c1/(2 J1)``, ``wd = sqrt(k1/J1 - s^2)``:
``x(t) = exp(-s t) (A cos(wd t) + B sin(wd t))``.

Every derivative has the same form, ``x^(n)(t) = exp(-s t) (P_n cos + Q_n sin)``
with ``(P_{n+1}, Q_{n+1}) = (-s P_n + wd Q_n, -s Q_n - wd P_n)``, and is linear
in ``Omega2``.  The fold solves ``w(t) = 0, w'(t) = 0`` for ``(t, Omega2)``:
``w' = -x'' = 0`` gives ``Omega2(t)`` in closed form (linear), leaving one
scalar equation in ``t``, solved by bracketing to full double precision.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np
from scipy.optimize import brentq

EPS = float(np.finfo(float).eps)


@dataclass(frozen=True)
class ClosedForm:
    J1: float
    c1: float
    k1: float
    dT: float          # static minus dynamic friction (physical), > 0

    @classmethod
    def from_values(cls, v: Mapping[str, float]) -> "ClosedForm":
        if v.get("k2", 0.0) != 0.0:
            raise ValueError("the closed form holds for k2 = 0 only")
        return cls(v["J1"], v["c1"], v["k1"], abs(v["Tbs"] - v["Tbd"]))

    @property
    def s(self) -> float:
        return self.c1 / (2.0 * self.J1)

    @property
    def wd(self) -> float:
        return math.sqrt(self.k1 / self.J1 - self.s ** 2)

    def _pq(self, om: float, n: int) -> tuple[float, float]:
        s, wd = self.s, self.wd
        P = (self.dT - self.c1 * om) / self.k1
        Q = (om + s * P) / wd
        for _ in range(n):
            P, Q = -s * P + wd * Q, -s * Q - wd * P
        return P, Q

    def xn(self, t: float, om: float, n: int) -> float:
        """``n``-th time derivative of ``x`` at ``t``."""
        P, Q = self._pq(om, n)
        return math.exp(-self.s * t) * (P * math.cos(self.wd * t) + Q * math.sin(self.wd * t))

    def w(self, t: float, om: float) -> float:
        return om - self.xn(t, om, 1)

    def dw(self, t: float, om: float) -> float:
        return -self.xn(t, om, 2)

    def extrema_times(self, om: float) -> tuple[float, float]:
        """Times of the first maximum and the first minimum of ``w`` on the slip arc
        (the first two positive zeros of ``x''``)."""
        P, Q = self._pq(om, 2)            # x'' ~ R cos(wd t - delta)
        delta = math.atan2(Q, P)
        th = delta + math.pi / 2
        while th <= 0:
            th += math.pi
        while th - math.pi > 0:
            th -= math.pi
        return th / self.wd, (th + math.pi) / self.wd

    def slip_time(self, om: float) -> float | None:
        """Duration of the slip arc from release to arrival at ``w = 0`` (None: no arrival)."""
        t1, t2 = self.extrema_times(om)
        if self.w(t2, om) >= 0:
            return None
        return brentq(lambda t: self.w(t, om), t1, t2, xtol=1e-15, rtol=4 * EPS, maxiter=200)

    def _om_of_t(self, t: float) -> float:
        a = self.xn(t, 0.0, 2)
        b = self.xn(t, 1.0, 2) - a
        return -a / b if b != 0 else math.inf

    def fold(self) -> tuple[float, float]:
        """``(Omega2*, slip time at the fold)``: the tangential arrival ``w = w' = 0``."""
        def g(t: float) -> float:
            om = self._om_of_t(t)
            return self.w(t, om) if math.isfinite(om) else math.nan
        period = 2 * math.pi / self.wd
        ts = np.linspace(1e-3, 1.5 * period, 3001)
        gs = [g(t) for t in ts]
        for a, b, ga, gb in zip(ts, ts[1:], gs, gs[1:]):
            if not (np.isfinite(ga) and np.isfinite(gb)) or np.sign(ga) == np.sign(gb):
                continue
            try:
                t = brentq(g, a, b, xtol=1e-15, rtol=4 * EPS, maxiter=200)
            except ValueError:            # NaN at a pole of Omega2(t)
                continue
            om = self._om_of_t(t)
            if not 0 < om < 1e6:
                continue                  # a pole of Omega2(t), not a root
            # the root must be the first minimum of w on the arc at that Omega2
            if abs(self.extrema_times(om)[1] - t) <= 1e-8 * t and abs(g(t)) < 1e-8 * max(1.0, om):
                return om, t
        raise RuntimeError("closed form: no fold found")
