"""Independent references for the drill-string pendulum (does NOT import contin).

Everything here is written from the equations of /work/shared/reference/model.md only:

* :class:`ClosedForm` -- the k2 = 0 closed form (physical convention; the printed
  convention is its mirror image ``phi = (Tbs_p + Tbd_p)/k1 - psi`` and has the same
  times, bit speeds and bifurcation values), with the stick-slip cycle, the grazing
  (unstable) orbit and a solver for the non-smooth fold in any one of Omega2, c1, k1, J1
  (``w(t) = 0, w'(t) = 0`` solved for ``(t, p)``);
* :class:`Pendulum` -- a brute-force, event-driven ``solve_ivp`` (DOP853, rtol = atol =
  1e-12) simulator of the hybrid system in either convention and for any k2: one
  stick-slip period from the release point, long simulations from an arbitrary state
  (where does it end?), backward integration from the grazing point to the lift-off
  point of the unstable orbit, and a bisection for the fold on "does the slip arc from
  the release point reach w = 0 with w' < 0".

Conventions (model.md):

``printed``  (Tbs, Tbd) = (2000, 4000); slip ``J1 w' = Tbd - c1 w - T(phi)``,
             ``phi' = w - Omega2``; stick ``phi' = -Omega2`` until T has fallen to Tbs.
``physical`` (Tbs, Tbd) = (4000, 2000); slip ``J1 w' = T(psi) - c1 w - Tbd``,
             ``psi' = Omega2 - w``; stick ``psi' = Omega2`` until T has risen to Tbs.

``T(phi) = k1 phi + k2 phi**3``.  The release twist is the smallest positive root of
``T = Tbs``, the grazing twist the smallest positive root of ``T = Tbd``.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq, fsolve

BASE = {"J1": 374.0, "c1": 42.0, "k1": 473.0, "k2": 0.0, "Omega2": 4.6}
FRICTION = {"printed": {"Tbs": 2000.0, "Tbd": 4000.0},
            "physical": {"Tbs": 4000.0, "Tbd": 2000.0}}
CONVENTIONS = ("printed", "physical")
RTOL = ATOL = 1e-12

# reference values of model.md (k2 = 0, base parameters)
OMEGA2_FOLD = 5.2262888049
SLIP_TIME_FOLD = 4.9167089224
C1_FOLD, K1_FOLD, J1_FOLD = 51.162850, 916.54773, 724.71216      # at Omega2 = 4.6
LIFTOFF_TORQUE_46 = {"physical": 3760.3313, "printed": 2239.6687}
K2_FOLDS = {(-0.2, "printed"): 5.184, (-0.2, "physical"): 5.351,
            (0.9, "printed"): 5.258, (0.9, "physical"): 4.873}


def parameters(convention: str = "physical", **values: float) -> dict[str, float]:
    """All seven parameter values of a convention, base values overridden by ``values``."""
    if convention not in CONVENTIONS:
        raise ValueError(convention)
    p = dict(BASE)
    p.update(FRICTION[convention])
    for k, v in values.items():
        if k not in p:
            raise KeyError(k)
        p[k] = float(v)
    return p


def mirror_constant(p: dict[str, float]) -> float:
    """``C`` of the k2 = 0 mirror map ``psi = C - phi`` (``(Tbs + Tbd)/k1``, either convention)."""
    return (p["Tbs"] + p["Tbd"]) / p["k1"]


def smallest_positive_root(torque: float, k1: float, k2: float) -> float | None:
    """Smallest ``phi > 0`` with ``k1 phi + k2 phi**3 = torque`` (torque > 0), or None."""
    if torque <= 0:
        return None
    T = lambda x: k1 * x + k2 * x ** 3 - torque
    if k2 == 0:
        return torque / k1
    if k2 > 0:                       # monotone, root below torque/k1
        hi = torque / k1
    else:                            # increasing up to phi_c, then decreasing
        hi = math.sqrt(k1 / (-3.0 * k2))
        if T(hi) < 0:
            return None
    return brentq(T, 0.0, hi, xtol=1e-15, rtol=4 * np.finfo(float).eps, maxiter=500)


# =============================================================================== closed form
class _Arc:
    """Damped linear oscillator ``x'' + 2 s x' + k1/J1 x = 0`` from ``(x0, v0)`` at t = 0.

    ``x(t) = Re(K exp(lam t))`` with ``lam = -s + i wd``, ``K = A - i B``.
    """

    def __init__(self, x0: float, v0: float, c1: float, k1: float, J1: float):
        self.s = c1 / (2.0 * J1)
        disc = k1 / J1 - self.s ** 2
        if disc <= 0:
            raise ValueError("closed form: slip oscillator is not underdamped")
        self.wd = math.sqrt(disc)
        A = x0
        B = (v0 + self.s * x0) / self.wd
        self.K = complex(A, -B)
        self.lam = complex(-self.s, self.wd)

    def d(self, t, n: int = 0):
        """n-th derivative of x at t (scalar or array)."""
        return np.real(self.K * self.lam ** n * np.exp(self.lam * np.asarray(t, float)))

    def zeros(self, n: int, count: int, sign: int = +1) -> np.ndarray:
        """The first ``count`` zeros of the n-th derivative with ``sign*t > 0`` (in |t| order)."""
        theta = np.angle(self.K * self.lam ** n)        # x^(n) ~ cos(wd t + theta)
        base = (math.pi / 2 - theta) / self.wd
        per = math.pi / self.wd
        ks = np.arange(-count - 3, count + 4)
        t = base + ks * per
        t = t[sign * t > 1e-14]
        t = t[np.argsort(np.abs(t))]
        return t[:count]


@dataclasses.dataclass
class CFCycle:
    """Stick-slip cycle of the closed form (physical twist)."""

    slip_time: float
    stick_time: float
    period: float
    release_twist: float
    arrival_twist: float
    bit_speed_max: float
    twist_min: float
    twist_max: float


@dataclasses.dataclass
class CFGrazing:
    """Unstable (grazing) orbit of the closed form (physical twist)."""

    slip_time: float
    liftoff_twist: float
    liftoff_torque: float
    grazing_twist: float


@dataclasses.dataclass
class CFFold:
    """Non-smooth fold of the closed form."""

    param: str
    value: float
    slip_time: float
    residual: tuple[float, float]   # (w, w') at the fold, from the final fsolve


class ClosedForm:
    """The k2 = 0 closed form of model.md, physical convention.

    ``x = psi - psi*``, ``psi* = (Tbd + c1 Omega2)/k1``, ``v = w - Omega2 = -x'``.
    Give printed parameter values with ``convention="printed"``: they are mapped
    (friction torques swapped) and the results are those of the mirror image.
    """

    def __init__(self, convention: str = "physical", **values: float):
        p = parameters(convention, **values)
        if p["k2"] != 0:
            raise ValueError("closed form needs k2 = 0")
        if convention == "printed":      # mirror: Tbs_phys = Tbd_printed, Tbd_phys = Tbs_printed
            p["Tbs"], p["Tbd"] = p["Tbd"], p["Tbs"]
        self.p = p

    def with_(self, **values: float) -> "ClosedForm":
        q = dict(self.p)
        q.update(values)
        out = ClosedForm.__new__(ClosedForm)
        out.p = q
        return out

    # ---------------------------------------------------------------- arcs
    def psi_star(self, p=None) -> float:
        p = p or self.p
        return (p["Tbd"] + p["c1"] * p["Omega2"]) / p["k1"]

    def release_arc(self, p=None) -> _Arc:
        p = p or self.p
        x0 = (p["Tbs"] - p["Tbd"] - p["c1"] * p["Omega2"]) / p["k1"]
        return _Arc(x0, p["Omega2"], p["c1"], p["k1"], p["J1"])

    def w(self, arc: _Arc, t, p=None):
        p = p or self.p
        return p["Omega2"] - arc.d(t, 1)

    def wdot(self, arc: _Arc, t):
        return -arc.d(t, 2)

    def first_minimum(self, p=None) -> tuple[float, float]:
        """(t, w) at the first local minimum of the (virtual) slip arc from the release point."""
        p = p or self.p
        arc = self.release_arc(p)
        tz = arc.zeros(2, 2)            # zeros of w' = -x'': the maximum, then the minimum
        return float(tz[1]), float(self.w(arc, tz[1], p))

    # ---------------------------------------------------------------- objects
    def fixed_point(self) -> tuple[float, float]:
        return self.psi_star(), self.p["Omega2"]

    def cycle(self) -> CFCycle | None:
        """The stick-slip cycle, or None where the slip arc does not return to w = 0."""
        p = self.p
        arc = self.release_arc()
        tz = arc.zeros(2, 2)
        t_max, t_min = float(tz[0]), float(tz[1])
        if self.w(arc, t_min) >= 0:
            return None
        ts = brentq(lambda t: self.w(arc, t), t_max, t_min, xtol=1e-15, rtol=4 * np.finfo(float).eps)
        psi_rel = p["Tbs"] / p["k1"]
        psi_arr = self.psi_star() + float(arc.d(ts))
        t_stick = (psi_rel - psi_arr) / p["Omega2"]
        # twist extrema: zeros of psi' = x' inside the slip arc, plus the ends
        cand = [psi_rel, psi_arr]
        for t in arc.zeros(1, 4):
            if 0 < t < ts:
                cand.append(self.psi_star() + float(arc.d(t)))
        return CFCycle(ts, t_stick, ts + t_stick, psi_rel, psi_arr, float(self.w(arc, t_max)),
                       min(cand), max(cand))

    def grazing(self) -> CFGrazing:
        """The unstable orbit: backward from the grazing point (w = 0 = w') to lift-off."""
        p = self.p
        psi_g = p["Tbd"] / p["k1"]
        arc = _Arc(psi_g - self.psi_star(), p["Omega2"], p["c1"], p["k1"], p["J1"])
        tz = arc.zeros(2, 3, sign=-1)   # backward critical points of w (t = 0 is one: excluded)
        prev = 0.0
        for t in tz:
            if self.w(arc, t) < 0:
                tl = brentq(lambda u: self.w(arc, u), t, prev, xtol=1e-15,
                            rtol=4 * np.finfo(float).eps)
                psi_l = self.psi_star() + float(arc.d(tl))
                return CFGrazing(-tl, psi_l, p["k1"] * psi_l, psi_g)
            prev = t
        raise RuntimeError("closed form: grazing orbit does not lift off")

    # ---------------------------------------------------------------- fold
    def fold(self, param: str, factor: float = 1.05, max_scan: int = 400) -> CFFold:
        """The non-smooth fold in ``param`` (one of Omega2, c1, k1, J1), found from the
        current value by scanning for a sign change of the first virtual minimum of w
        (brentq), then polished by fsolve on ``w(t) = 0, w'(t) = 0`` in ``(t, p)``."""
        p0 = dict(self.p)

        def g(v):
            q = dict(p0)
            q[param] = v
            return self.first_minimum(q)[1]

        v0 = p0[param]
        s0 = np.sign(g(v0))
        if s0 == 0:
            lo = hi = v0
        else:
            lo = hi = None
            for direction in (factor, 1.0 / factor):
                a = v0
                for _ in range(max_scan):
                    b = a * direction
                    try:
                        sb = np.sign(g(b))
                    except ValueError:        # left the underdamped region
                        break
                    if sb != s0:
                        lo, hi = sorted((a, b))
                        break
                    a = b
                if lo is not None:
                    break
            if lo is None:
                raise RuntimeError(f"closed form: no fold in {param} near {v0:g}")
        v = lo if lo == hi else brentq(g, lo, hi, xtol=1e-15 * abs(lo), rtol=4 * np.finfo(float).eps,
                                       maxiter=500)
        q = dict(p0)
        q[param] = v
        t = self.first_minimum(q)[0]
        scale = abs(v)

        def R(z):
            qq = dict(p0)
            qq[param] = z[1] * scale
            arc = self.release_arc(qq)
            return [self.w(arc, z[0], qq), self.wdot(arc, z[0])]

        z, info, ier, msg = fsolve(R, [t, v / scale], xtol=1e-15, full_output=True)
        if ier != 1 and max(abs(np.asarray(info["fvec"]))) > 1e-12:
            raise RuntimeError(f"closed form fold: fsolve failed ({msg})")
        res = tuple(float(r) for r in R(z))
        return CFFold(param, float(z[1] * scale), float(z[0]), res)


# =============================================================================== simulator
@dataclasses.dataclass
class Period:
    """One stick-slip period from the release point (brute-force simulation)."""

    period: float
    slip_time: float
    stick_time: float
    release_twist: float
    arrival_twist: float
    bit_speed_max: float
    bit_speed_min: float
    twist_max: float
    twist_min: float
    torque_start: float
    sol: object = None   # dense solve_ivp solution of the slip arc (t from the release)


@dataclasses.dataclass
class Liftoff:
    """The unstable orbit, integrated backward from the grazing point."""

    grazing_twist: float
    liftoff_twist: float
    liftoff_torque: float
    slip_time: float
    sol: object          # dense solution in backward time s in [0, slip_time]: state at t = slip_time - s
    bit_speed_max: float
    twist_max: float
    twist_min: float

    def state(self, t: float) -> np.ndarray:
        """State on the orbit ``t`` seconds after lift-off (0 <= t <= slip_time)."""
        return self.sol.sol(self.slip_time - t)


@dataclasses.dataclass
class Trajectory:
    """A long simulation: switching history and where it ended."""

    t_end: float
    state: np.ndarray          # final (twist, w)
    mode: str                  # final mode
    sticks: list[float]        # times of arrival on w = 0
    releases: list[float]      # times of release
    fixed_point: np.ndarray

    @property
    def ends(self) -> str:
        """``"fixed-point"``, ``"stick-slip"`` or ``"undecided"``."""
        if not self.sticks:
            d = np.abs(self.state - self.fixed_point) / np.maximum(1.0, np.abs(self.fixed_point))
            return "fixed-point" if d.max() < 1e-4 else "undecided"
        if len(self.releases) >= 3:
            return "stick-slip"
        return "undecided"

    def last_period(self) -> float:
        return self.releases[-1] - self.releases[-2]


class Pendulum:
    """Brute-force event-driven simulator of the drill-string pendulum (any convention, any k2)."""

    def __init__(self, convention: str = "physical", **values: float):
        self.convention = convention
        self.p = parameters(convention, **values)
        self.sigma = 1.0 if convention == "printed" else -1.0   # printed phi' = w - Om; physical psi' = Om - w

    # ---------------------------------------------------------------- model
    def torque(self, phi):
        return self.p["k1"] * phi + self.p["k2"] * phi ** 3

    def dtorque(self, phi):
        return self.p["k1"] + 3 * self.p["k2"] * phi ** 2

    def rhs(self, t, y):
        p = self.p
        phi, w = y
        T = self.torque(phi)
        if self.convention == "printed":
            return [w - p["Omega2"], (p["Tbd"] - p["c1"] * w - T) / p["J1"]]
        return [p["Omega2"] - w, (T - p["c1"] * w - p["Tbd"]) / p["J1"]]

    def jacobian(self, phi) -> np.ndarray:
        """Jacobian of the slip field at twist ``phi``."""
        p = self.p
        if self.convention == "printed":
            return np.array([[0.0, 1.0], [-self.dtorque(phi) / p["J1"], -p["c1"] / p["J1"]]])
        return np.array([[0.0, -1.0], [self.dtorque(phi) / p["J1"], -p["c1"] / p["J1"]]])

    def release_twist(self) -> float | None:
        return smallest_positive_root(self.p["Tbs"], self.p["k1"], self.p["k2"])

    def grazing_twist(self) -> float | None:
        return smallest_positive_root(self.p["Tbd"], self.p["k1"], self.p["k2"])

    def fixed_point(self) -> np.ndarray:
        p = self.p
        torque = p["Tbd"] - self.sigma * p["c1"] * p["Omega2"]
        return np.array([smallest_positive_root(torque, p["k1"], p["k2"]), p["Omega2"]])

    # ---------------------------------------------------------------- events
    def _ev_stick(self):
        ev = lambda t, y: y[1]
        ev.terminal, ev.direction = True, -1
        return ev

    def _ev_wdot(self, direction, terminal=False):
        ev = lambda t, y: self.rhs(t, y)[1]
        ev.terminal, ev.direction = terminal, direction
        return ev

    def _ev_twistdot(self):
        ev = lambda t, y: self.rhs(t, y)[0]
        ev.terminal, ev.direction = False, 0
        return ev

    def _slip(self, y0, t_max, extra=()):
        return solve_ivp(self.rhs, (0.0, t_max), np.asarray(y0, float), method="DOP853",
                         rtol=RTOL, atol=ATOL, events=list(extra), dense_output=True)

    def slip_to_stick(self, y0, t_max: float = 200.0):
        """Slip from ``y0`` until w reaches 0 from above (within ``t_max`` s).

        Returns ``(sol, ts, ys)``: the dense solve_ivp result, the arrival time and state, or
        ``(sol, None, None)`` without arrival.  A shallow dip below w = 0 that falls inside
        one integration step (missed by the sign test of the w = 0 event) is caught through
        the local minima of w (w' = 0 crossed upwards), which are always detected, and
        located on the dense output."""
        sol = self._slip(y0, t_max, [self._ev_stick(), self._ev_wdot(+1), self._ev_wdot(-1),
                                     self._ev_twistdot()])
        ts = float(sol.t_events[0][0]) if sol.t_events[0].size else math.inf
        for tm, ym in zip(sol.t_events[1], sol.y_events[1]):
            if tm >= ts:
                break
            if ym[1] < 0:
                maxima = sol.t_events[2][sol.t_events[2] < tm]
                a = float(maxima[-1]) if maxima.size else 0.0
                ts = brentq(lambda t: sol.sol(t)[1], a, tm, xtol=1e-15, rtol=4 * np.finfo(float).eps)
                break
        if not math.isfinite(ts):
            return sol, None, None
        ys = sol.y_events[0][0] if sol.t_events[0].size and ts == sol.t_events[0][0] else sol.sol(ts)
        return sol, ts, np.asarray(ys, float)

    def stick_to_release(self, phi0: float, t_max: float = 1e4) -> tuple[float, float]:
        """Stick from twist ``phi0`` (w = 0) until the spring torque reaches Tbs.
        Returns (stick time, release twist)."""
        p = self.p
        rate = -p["Omega2"] if self.convention == "printed" else p["Omega2"]
        ev = lambda t, y: self.torque(y[0]) - p["Tbs"]
        ev.terminal = True
        ev.direction = -1 if self.convention == "printed" else +1
        sol = solve_ivp(lambda t, y: [rate], (0.0, t_max), [phi0], method="DOP853", rtol=RTOL,
                        atol=ATOL, events=[ev], max_step=0.02)
        if not sol.t_events[0].size:
            raise RuntimeError("stick: no release")
        return float(sol.t_events[0][0]), float(sol.y_events[0][0][0])

    # ---------------------------------------------------------------- objects
    def period(self, t_max: float = 200.0) -> Period | None:
        """One stick-slip period from the release point, None if the slip arc does not return
        to w = 0 (no stick-slip cycle)."""
        phi_r = self.release_twist()
        if phi_r is None:
            return None
        sol, ts, ys = self.slip_to_stick([phi_r, 0.0], t_max)
        if ts is None:
            return None
        if np.any(sol.t_events[1] < ts):
            raise RuntimeError("slip arc from the release point had a local minimum above w = 0 "
                               "before arriving (spiral): not a simple stick-slip cycle")
        t_stick, phi_rel2 = self.stick_to_release(ys[0])
        # extrema over the slip arc: local maxima of w (w' = 0, + to -), twist turning points
        wmax = [y[1] for t, y in zip(sol.t_events[2], sol.y_events[2]) if t < ts]
        tw = [y[0] for t, y in zip(sol.t_events[3], sol.y_events[3]) if t < ts]
        tw += [phi_r, ys[0], phi_rel2]
        return Period(ts + t_stick, ts, t_stick, phi_r, float(ys[0]), max(wmax + [0.0]), 0.0,
                      max(tw), min(tw), float(self.torque(phi_r)), sol)

    def first_minimum(self, t_max: float = 200.0) -> tuple[float, float] | None:
        """(t, w) at the first local minimum of w on the virtual slip arc from the release
        point (slip continued through w = 0)."""
        phi_r = self.release_twist()
        if phi_r is None:
            return None
        sol = self._slip([phi_r, 0.0], t_max, [self._ev_wdot(+1, terminal=True)])
        if not sol.t_events[0].size:
            return None
        return float(sol.t_events[0][0]), float(sol.y_events[0][0][1])

    def sticks_again(self) -> bool:
        """Does the slip arc from the release point reach w = 0 with w' < 0?"""
        m = self.first_minimum()
        return m is not None and m[1] < 0

    def liftoff(self, t_max: float = 200.0) -> Liftoff:
        """Backward integration of slip from the grazing point (w = 0, w' = 0) to the
        point where the orbit left w = 0 (lift-off), with the orbit's extrema."""
        phi_g = self.grazing_twist()
        if phi_g is None:
            raise RuntimeError("no grazing point")
        back = lambda t, y: [-v for v in self.rhs(t, y)]
        ev = lambda t, y: y[1]
        ev.terminal, ev.direction = True, -1
        sol = solve_ivp(back, (0.0, t_max), [phi_g, 0.0], method="DOP853", rtol=RTOL, atol=ATOL,
                        events=[ev, self._ev_wdot(0), self._ev_twistdot()], dense_output=True)
        if not sol.t_events[0].size:
            raise RuntimeError("grazing orbit does not lift off within t_max")
        tl = float(sol.t_events[0][0])
        phi_l = float(sol.y_events[0][0][0])
        inner = lambda k: [y for t, y in zip(sol.t_events[k], sol.y_events[k]) if 1e-9 < t < tl]
        wext = [y[1] for y in inner(1)] + [0.0]
        twist = [y[0] for y in inner(2)] + [phi_g, phi_l]
        return Liftoff(phi_g, phi_l, float(self.torque(phi_l)), tl, sol, max(wext), max(twist),
                       min(twist))

    def simulate(self, state, t_end: float = 300.0, mode: str = "slip",
                 stop_after_releases: int | None = None) -> Trajectory:
        """Simulate the hybrid system from ``state = (twist, w)`` in ``mode`` for ``t_end`` s
        (or until ``stop_after_releases`` releases have happened)."""
        t = 0.0
        y = np.asarray(state, float)
        sticks, releases = [], []
        while t < t_end and (stop_after_releases is None or len(releases) < stop_after_releases):
            if mode == "slip":
                sol, ts, ys = self.slip_to_stick(y, t_end - t)
                if ts is None:
                    y = sol.y[:, -1]
                    t = t_end
                    break
                t += ts
                y = np.array([ys[0], 0.0])
                sticks.append(t)
                mode = "stick"
            else:
                dt, phi = self.stick_to_release(y[0])
                t += dt
                y = np.array([phi, 0.0])
                releases.append(t)
                mode = "slip"
        return Trajectory(t, y, mode, sticks, releases, self.fixed_point())

    # ---------------------------------------------------------------- fold by bisection
    def fold_bisect(self, param: str, lo: float, hi: float, tol: float = 1e-9) -> float:
        """Bisection on ``param`` of :meth:`sticks_again` (True at one end, False at the other)."""
        def pred(v):
            q = dict(self.p)
            q[param] = v
            sim = Pendulum.__new__(Pendulum)
            sim.convention, sim.p, sim.sigma = self.convention, q, self.sigma
            return sim.sticks_again()

        a, b = float(lo), float(hi)
        fa, fb = pred(a), pred(b)
        if fa == fb:
            raise RuntimeError(f"fold_bisect: no change of {param} predicate on [{a}, {b}]")
        while abs(b - a) > tol * max(1.0, abs(a)):
            m = 0.5 * (a + b)
            if pred(m) == fa:
                a = m
            else:
                b = m
        return 0.5 * (a + b)
