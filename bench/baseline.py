"""The plain-scipy baseline: what a user would write without contin.

The printed convention of the drill-string pendulum, written out by hand:
slip ``phi' = w - Omega2``, ``J1 w' = Tbd - c1 w - T(phi)`` from the release
point ``T(phi) = Tbs``, ``w = 0``; stick ``phi' = -Omega2``, ``w = 0`` until
``T(phi)`` has fallen to ``Tbs``.  ``solve_ivp`` (DOP853: at rtol = 1e-10
the default RK45 needs several times more steps) with event location.

* A branch point: one simulated stick-slip period at a given Omega2
  (slip until ``w = 0`` from above, then stick until release).
* The fold in Omega2: the largest Omega2 for which the slip arc started at
  the release point reaches ``w = 0`` from above.  The arc reaches it iff the
  first minimum of ``w`` on the arc (event ``w' = 0`` from below) is <= 0, so
  ``brentq`` finds the zero of that minimum in Omega2 (a smooth function, so
  brentq converges superlinearly instead of bisecting a yes/no answer).
* The fold curve: that brentq fold at each of many k2 values.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

T_MAX = 100.0          # longest slip arc looked at (s); the fixed point's focus is far faster


@dataclass
class Counter:
    nfev: int = 0          # right-hand-side evaluations
    solves: int = 0        # solve_ivp calls
    brentq_iterations: list[int] = field(default_factory=list)


class Pendulum:
    def __init__(self, values: Mapping[str, float], rtol: float = 1e-10, atol: float = 1e-10,
                 method: str = "DOP853") -> None:
        self.J1, self.c1, self.k1 = values["J1"], values["c1"], values["k1"]
        self.Tbs, self.Tbd = values["Tbs"], values["Tbd"]
        if not self.Tbd > self.Tbs:
            raise ValueError("baseline: printed convention needs Tbd > Tbs")
        self.rtol, self.atol, self.method = rtol, atol, method
        self.count = Counter()

    def release_twist(self, k2: float) -> float:
        """Smallest positive root of ``k1 phi + k2 phi^3 = Tbs``."""
        r = np.roots([k2, 0.0, self.k1, -self.Tbs]) if k2 != 0 else np.array([self.Tbs / self.k1])
        real = [x.real for x in np.atleast_1d(r) if abs(x.imag) <= 1e-9 * (1 + abs(x)) and x.real > 0]
        if not real:
            raise ValueError(f"no release point at k2={k2:g}")
        return min(real)

    def _slip(self, om: float, k2: float):
        J1, c1, k1, Tbd = self.J1, self.c1, self.k1, self.Tbd

        def f(t, y):
            phi, w = y
            return [w - om, (Tbd - c1 * w - k1 * phi - k2 * phi ** 3) / J1]
        return f

    def _solve(self, f, y0, events):
        sol = solve_ivp(f, (0.0, T_MAX), y0, method=self.method, rtol=self.rtol, atol=self.atol,
                        events=events)
        self.count.nfev += sol.nfev
        self.count.solves += 1
        return sol

    def period(self, om: float, k2: float = 0.0) -> tuple[float, float] | None:
        """``(slip time, stick time)`` of one simulated stick-slip period, or None
        when the slip arc does not come back to ``w = 0``."""
        phi_r = self.release_twist(k2)
        f = self._slip(om, k2)

        def stick(t, y):
            return y[1]
        stick.terminal, stick.direction = True, -1
        s1 = self._solve(f, [phi_r, 0.0], stick)
        if not len(s1.t_events[0]):
            return None
        t_slip = float(s1.t_events[0][0])
        phi_a = float(s1.y_events[0][0][0])
        k1, Tbs = self.k1, self.Tbs

        def g(t, y):
            return [-om, 0.0]

        def release(t, y):
            return k1 * y[0] + k2 * y[0] ** 3 - Tbs
        release.terminal, release.direction = True, -1
        s2 = self._solve(g, [phi_a, 0.0], release)
        if not len(s2.t_events[0]):
            return None
        return t_slip, float(s2.t_events[0][0])

    def w_min(self, om: float, k2: float = 0.0) -> float:
        """Bit speed at its first minimum on the slip arc from the release point."""
        f = self._slip(om, k2)

        def minimum(t, y):
            return f(t, y)[1]
        minimum.terminal, minimum.direction = True, +1
        s = self._solve(f, [self.release_twist(k2), 0.0], minimum)
        if not len(s.t_events[0]):
            return float(np.min(s.y[1]))
        return float(s.y_events[0][0][1])

    def fold(self, k2: float = 0.0, xtol: float = 2e-12, bracket: tuple[float, float] = (3.0, 7.0)) -> float:
        """The fold in Omega2 at ``k2`` (brentq on the first minimum of ``w``)."""
        lo, hi = bracket
        h = lambda om: self.w_min(om, k2)
        flo, fhi = h(lo), h(hi)
        while flo >= 0 and lo > 1e-3:          # widen the bracket if needed (a user would)
            lo /= 2
            flo = h(lo)
        while fhi < 0 and hi < 1e3:
            hi *= 2
            fhi = h(hi)
        om, info = brentq(h, lo, hi, xtol=xtol, full_output=True, maxiter=200)
        self.count.brentq_iterations.append(info.iterations)
        return float(om)
