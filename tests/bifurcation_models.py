"""Small normal forms for the bifurcation tests, declared with contin's public API, and
independent references (closed forms derived in the docstrings; brute-force simulation
with scipy only, never contin's own simulator).

Periodic-orbit objects are declared only where the engine has Poincare sections
(``HybridModel.add_section``, the model-language issue).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from contin import FixedPointObject, HybridModel, Parameter


def _cycle(m: HybridModel, guard, direction: int, guess) -> None:
    if hasattr(m, "add_section"):
        from contin import CycleObject
        m.add_section("section", guard, direction)
        m.add_object(CycleObject("cycle", segments=[("flow", "section")], guess=guess))


def hopf_normal_form(a: float = -1.0, b: float = 0.5, w: float = 2.0) -> HybridModel:
    """``x' = mu x - w y + (a x - b y) r^2``, ``y' = w x + mu y + (b x + a y) r^2``.

    In ``Z = x + i y``: ``Z' = (mu + i w) Z + (a + i b)|Z|^2 Z``.  Hopf point at ``mu = 0``
    (eigenvalues ``mu +- i w``), first Lyapunov coefficient ``2 a / w`` with ``<q, q> = 1``
    (``a / w`` with ``<q, q> = 1/2``); the cycle is the circle ``r^2 = -mu / a``."""
    m = HybridModel("hopf-nf", ["x", "y"], [Parameter("mu", -0.5, "", -10, 10),
                                            Parameter("a", a), Parameter("b", b),
                                            Parameter("w", w, "", 0, 100, low_open=True)])
    x, y = m.x[0], m.x[1]
    mu, a_, b_, w_ = (m.p[k] for k in ("mu", "a", "b", "w"))
    r2 = x ** 2 + y ** 2
    m.add_mode("flow", [mu * x - w_ * y + (a_ * x - b_ * y) * r2,
                        w_ * x + mu * y + (b_ * x + a_ * y) * r2])
    m.add_object(FixedPointObject("origin", "flow", lambda v: np.zeros(2)))
    _cycle(m, y, +1, lambda v: np.array([math.sqrt(max(-v["mu"] / v["a"], 1e-12)), 0.0]))
    return m


def bautin() -> HybridModel:
    """The Bautin normal form ``r' = mu r + 2 r^3 - r^5``, ``theta' = 1`` in Cartesian
    coordinates: ``x' = mu x - y + (2 r^2 - r^4) x``, ``y' = x + mu y + (2 r^2 - r^4) y``.

    Hopf point of the origin at ``mu = 0``, subcritical: ``a = 2`` in the polar form, so
    ``l1 = 2 a / 1 = 4`` (``<q, q> = 1``).  Cycles: ``mu + 2 s - s^2 = 0``, ``s = r^2``, i.e.
    ``s = 1 +- sqrt(1 + mu)``; they meet at the fold of cycles ``mu = -1`` (``s = 1``).  The
    radial multiplier is ``exp(2 pi R'(r))`` with ``R'(r) = mu + 6 s - 5 s^2 = 4 s (1 - s)``:
    +1 exactly at the fold."""
    m = HybridModel("bautin", ["x", "y"], [Parameter("mu", -0.5, "", -10, 10)])
    x, y = m.x[0], m.x[1]
    mu = m.p["mu"]
    r2 = x ** 2 + y ** 2
    g = 2 * r2 - r2 ** 2
    m.add_mode("flow", [mu * x - y + g * x, x + mu * y + g * y])
    m.add_object(FixedPointObject("origin", "flow", lambda v: np.zeros(2)))
    _cycle(m, y, +1, lambda v: np.array([math.sqrt(1 + math.sqrt(max(1 + v["mu"], 0.0))), 0.0]))
    return m


def brusselator() -> HybridModel:
    """``x' = A - (B + 1) x + x^2 y``, ``y' = B x - x^2 y``.  Equilibrium ``(A, B/A)``,
    Jacobian ``[[B - 1, A^2], [-B, -A^2]]``: trace ``B - 1 - A^2``, det ``A^2 > 0``, so a Hopf
    point at ``B = 1 + A^2`` with frequency ``A``."""
    m = HybridModel("brusselator", ["x", "y"], [Parameter("A", 1.5, "", 0, 10, low_open=True),
                                                Parameter("B", 2.0, "", 0, 50)])
    x, y = m.x[0], m.x[1]
    A, B = m.p["A"], m.p["B"]
    m.add_mode("flow", [A - (B + 1) * x + x ** 2 * y, B * x - x ** 2 * y])
    m.add_object(FixedPointObject("equilibrium", "flow", lambda v: np.array([v["A"], v["B"] / v["A"]])))
    return m


def bogdanov_takens() -> HybridModel:
    """``x' = y``, ``y' = beta1 + beta2 x + x^2 - x y``.  Equilibria ``y = 0``,
    ``x^2 + beta2 x + beta1 = 0``; Jacobian ``[[0, 1], [beta2 + 2 x, -x]]``.
    Fold: ``det = -(beta2 + 2x) = 0`` -> ``beta1 = beta2^2 / 4``.  Hopf test ``trace = -x``
    vanishes at ``x = 0``, ``beta1 = 0``: a Hopf point for ``beta2 < 0`` (``det = -beta2 > 0``)
    and a neutral saddle for ``beta2 > 0``.  Bogdanov-Takens point at ``beta1 = beta2 = 0``."""
    m = HybridModel("bt-nf", ["x", "y"], [Parameter("beta1", 0.0, "", -10, 10),
                                          Parameter("beta2", -1.0, "", -10, 10)])
    x, y = m.x[0], m.x[1]
    b1, b2 = m.p["beta1"], m.p["beta2"]
    m.add_mode("flow", [y, b1 + b2 * x + x ** 2 - x * y])

    def near_zero(v):
        r = np.roots([1.0, v["beta2"], v["beta1"]])
        r = r[np.abs(r.imag) < 1e-12].real
        return np.array([r[np.argmin(np.abs(r))] if r.size else -v["beta2"] / 2, 0.0])

    m.add_object(FixedPointObject("equilibrium", "flow", near_zero))
    return m


def cubic_fold() -> HybridModel:
    """``x' = p - x + x^3 / 3`` (one state): folds where ``f_x = x^2 - 1 = 0``, at ``x = +-1``,
    ``p = x - x^3/3 = +-2/3``.  (No Hopf monitor for one state.)"""
    m = HybridModel("cubic-fold", ["x"], [Parameter("p", 0.0, "", -10, 10)])
    m.add_mode("flow", [m.p["p"] - m.x[0] + m.x[0] ** 3 / 3])
    m.add_object(FixedPointObject("equilibrium", "flow", lambda v: np.array([v["p"]])))
    return m


def center_manifold(a: float = -0.25, w: float = 1.5, lam: float = 2.0) -> HybridModel:
    """Three states: ``x' = mu x - w y + x z + a r^2 x``, ``y' = w x + mu y + y z + a r^2 y``,
    ``z' = -lam z + r^2``.  At ``mu = 0`` the centre manifold is ``z = r^2/lam + O(r^4)``
    (the rotation preserves ``r^2``, so ``0 = -lam c r^2 + r^2``), and on it
    ``r' = (a + 1/lam) r^3``: ``l1 = 2 (a + 1/lam) / w`` with ``<q, q> = 1`` -- the quadratic
    coupling enters through the ``B(q, A^-1 B(q, conj q))`` term of the formula."""
    m = HybridModel("centre-manifold", ["x", "y", "z"],
                    [Parameter("mu", -0.2, "", -10, 10), Parameter("a", a),
                     Parameter("w", w, "", 0, 100, low_open=True),
                     Parameter("lam", lam, "", 0, 100, low_open=True)])
    x, y, z = m.x[0], m.x[1], m.x[2]
    mu, a_, w_, l_ = (m.p[k] for k in ("mu", "a", "w", "lam"))
    r2 = x ** 2 + y ** 2
    m.add_mode("flow", [mu * x - w_ * y + x * z + a_ * r2 * x,
                        w_ * x + mu * y + y * z + a_ * r2 * y, -l_ * z + r2])
    m.add_object(FixedPointObject("origin", "flow", lambda v: np.zeros(3)))
    return m


def rossler(c: float = 2.5) -> HybridModel:
    """Rossler: ``x' = -y - z``, ``y' = x + a y``, ``z' = b + z (x - c)`` (a = b = 0.2); the
    periodic orbit period-doubles near ``c = 2.83`` (established by
    :func:`rossler_period_doubling`).  Section ``y = 0`` crossed upwards (there ``x > 0``)."""
    m = HybridModel("rossler", ["x", "y", "z"], [Parameter("a", 0.2), Parameter("b", 0.2),
                                                 Parameter("c", c, "", 0, 20, low_open=True)])
    x, y, z = m.x[0], m.x[1], m.x[2]
    a, b, c_ = m.p["a"], m.p["b"], m.p["c"]
    m.add_mode("flow", [-y - z, x + a * y, b + z * (x - c_)])
    _cycle(m, y, +1, lambda v: np.array([4.0, 0.0, 0.02]))
    return m


# ---------------------------------------------------------------------- brute force
def _rossler_rhs(c, a=0.2, b=0.2):
    return lambda t, s: [-s[1] - s[2], s[0] + a * s[1], b + s[2] * (s[0] - c)]


def _rossler_jac(s, c, a=0.2):
    return np.array([[0.0, -1.0, -1.0], [1.0, a, 0.0], [s[2], 0.0, s[0] - c]])


def _section(t, s):
    return s[1]


_section.direction = 1


def rossler_return(c: float, xz: np.ndarray, rtol: float = 1e-12
                   ) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
    """One return to the section ``y = 0`` (upwards) from ``(x, 0, z)``, with the
    variational equations (scipy DOP853 and its own event location): the point ``(x, z)``
    reached, the return time, the fundamental matrix and the state there."""
    rhs = _rossler_rhs(c)

    def var(t, s):
        Phi = s[3:].reshape(3, 3)
        return np.concatenate([rhs(t, s[:3]), (_rossler_jac(s[:3], c) @ Phi).ravel()])

    ev = lambda t, s: s[1] if t > 1e-3 else 1.0       # not the start itself
    ev.direction = 1
    ev.terminal = True
    s0 = np.concatenate([[xz[0], 0.0, xz[1]], np.eye(3).ravel()])
    sol = solve_ivp(var, (0, 50), s0, method="DOP853", rtol=rtol, atol=1e-13, events=ev)
    if not sol.t_events[0].size:
        raise RuntimeError("no return to the section")
    sT = sol.y_events[0][0]
    return sT[[0, 2]], float(sol.t_events[0][0]), sT[3:].reshape(3, 3), sT[:3]


def rossler_map_jacobian(c: float, Phi: np.ndarray, sT: np.ndarray) -> np.ndarray:
    """Jacobian of the Poincare map ``(x, z) -> (x, z)``: the fundamental matrix followed by
    the projection along the flow onto the section, ``(I - f e_y^T / f_y) Phi``, restricted
    to the section's coordinates."""
    f = np.array(_rossler_rhs(c)(0.0, sT))
    P = np.eye(3) - np.outer(f, [0.0, 1.0, 0.0]) / f[1]
    return (P @ Phi)[np.ix_([0, 2], [0, 2])]


def rossler_cycle_point(c: float, rtol: float = 1e-12, start: np.ndarray | None = None
                        ) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
    """The period-1 orbit's point on the section, its period, the 2x2 Jacobian of the
    Poincare map and the monodromy matrix (Newton's method on the map, from ``start`` =
    ``(x, z)`` or from a simulated transient)."""
    if start is None:
        sol = solve_ivp(_rossler_rhs(c), (0, 300), [1.0, 0.0, 0.0], method="DOP853", rtol=1e-9,
                        atol=1e-12, events=_section)
        start = np.array([sol.y_events[0][-1][0], sol.y_events[0][-1][2]])
    xz = np.asarray(start, float)
    for _ in range(20):
        P, T, Phi, sT = rossler_return(c, xz, rtol)
        D = rossler_map_jacobian(c, Phi, sT)
        step = np.linalg.solve(D - np.eye(2), -(P - xz))
        xz = xz + step
        if np.max(np.abs(step)) < 1e-11:
            break
    else:
        raise RuntimeError(f"no period-1 orbit found at c={c}")
    P, T, Phi, sT = rossler_return(c, xz, rtol)
    return np.array([xz[0], 0.0, xz[1]]), T, rossler_map_jacobian(c, Phi, sT), Phi


def rossler_period_doubling(lo: float = 2.7, hi: float = 3.0, xtol: float = 1e-8) -> float:
    """``c`` where the Poincare map's real multiplier passes -1: bisection (brentq) on
    ``min eigenvalue + 1`` of the map Jacobian at its fixed point, each Newton solve started
    from the previous one."""
    state = {"xz": None}

    def g(c):
        x0, _, D, _ = rossler_cycle_point(c, start=state["xz"])
        state["xz"] = x0[[0, 2]]
        return float(np.min(np.linalg.eigvals(D).real) + 1.0)

    return brentq(g, lo, hi, xtol=xtol)


def monodromy(rhs, jac, x0: np.ndarray, T: float, rtol: float = 1e-12) -> np.ndarray:
    """Monodromy matrix of ``x' = rhs(x)`` over ``[0, T]`` from the variational equations
    (scipy DOP853)."""
    n = len(x0)

    def var(t, s):
        x, Phi = s[:n], s[n:].reshape(n, n)
        return np.concatenate([rhs(x), (jac(x) @ Phi).ravel()])

    sol = solve_ivp(var, (0, T), np.concatenate([x0, np.eye(n).ravel()]), method="DOP853",
                    rtol=rtol, atol=1e-13)
    return sol.y[n:, -1].reshape(n, n)


def bautin_family() -> HybridModel:
    """``r' = mu r + beta r^3 - r^5``, ``theta' = 1`` in Cartesian coordinates: the Hopf curve
    is ``mu = 0`` for every ``beta``, with ``l1 = 2 beta`` (``<q, q> = 1``); the Bautin point
    is ``mu = beta = 0``."""
    m = HybridModel("bautin-family", ["x", "y"], [Parameter("mu", -0.5, "", -10, 10),
                                                  Parameter("beta", -1.0, "", -10, 10)])
    x, y = m.x[0], m.x[1]
    mu, beta = m.p["mu"], m.p["beta"]
    r2 = x ** 2 + y ** 2
    g = beta * r2 - r2 ** 2
    m.add_mode("flow", [mu * x - y + g * x, x + mu * y + g * y])
    m.add_object(FixedPointObject("origin", "flow", lambda v: np.zeros(2)))
    return m


def smooth_drillstring_map(v: dict, psi: float, rtol: float = 1e-12) -> tuple[float, float]:
    """Poincare map of the smooth drill-string (physical convention) on the section
    ``w = Omega2`` crossed upwards, ``psi -> P(psi)``, and ``P'(psi)`` (the non-trivial
    multiplier): scipy DOP853 (for eps ~ 0.5, not stiff) on the state and variational
    equations, its own event location,
    the fundamental matrix projected along the flow onto the section.  The friction law is
    written out here, independently of the model file."""
    om, J1, c1, k1, k2 = v["Omega2"], v["J1"], v["c1"], v["k1"], v["k2"]
    hi, lo, vs, eps = v["Tbs"], v["Tbd"], v["vs"], v["eps"]

    def field(s):
        w = s[1]
        r = math.sqrt(w * w + eps * eps)
        E = math.exp(-r / vs)
        th = math.tanh(w / eps)
        tb = (lo + (hi - lo) * E) * th
        dtb = -(hi - lo) * E * (w / r) / vs * th + (lo + (hi - lo) * E) * (1 - th * th) / eps
        f = np.array([om - w, (k1 * s[0] + k2 * s[0] ** 3 - c1 * w - tb) / J1])
        A = np.array([[0.0, -1.0], [(k1 + 3 * k2 * s[0] ** 2) / J1, -(c1 + dtb) / J1]])
        return f, A

    def var(t, s):
        f, A = field(s[:2])
        return np.concatenate([f, (A @ s[2:].reshape(2, 2)).ravel()])

    ev = lambda t, s: s[1] - om
    ev.direction, ev.terminal = 1, True
    s0 = np.concatenate([[psi, om], np.eye(2).ravel()])
    # leave the section first (a quarter of the linear period), then stop on it
    away = solve_ivp(var, (0, 0.25 * 2 * math.pi * math.sqrt(J1 / k1)), s0, method="DOP853",
                     rtol=rtol, atol=1e-13)
    sol = solve_ivp(var, (away.t[-1], 200.0), away.y[:, -1], method="DOP853", rtol=rtol,
                    atol=1e-13, events=ev)
    if not sol.t_events[0].size:
        raise RuntimeError("no return to the section")
    sT = sol.y_events[0][0]
    f, _ = field(sT[:2])
    proj = np.eye(2) - np.outer(f, [0.0, 1.0]) / f[1]
    return float(sT[0]), float((proj @ sT[2:].reshape(2, 2))[0, 0])


def smooth_drillstring_cycle_fold(v: dict, psi: float, omega: float) -> tuple[float, float]:
    """``(Omega2, psi)`` of the fold of cycles: Newton's method on ``P(psi) - psi = 0``,
    ``P'(psi) - 1 = 0`` (a double fixed point of the Poincare map) from ``(psi, omega)``,
    with a central-difference Jacobian of the scipy map."""
    z = np.array([psi, omega])

    def G(z):
        P, dP = smooth_drillstring_map({**v, "Omega2": z[1]}, z[0])
        return np.array([P - z[0], dP - 1.0])

    for _ in range(15):
        g = G(z)
        J = np.column_stack([(G(z + e) - G(z - e)) / (2 * e.sum()) for e in np.diag([1e-5, 1e-5])])
        step = np.linalg.solve(J, -g)
        z = z + step
        if np.max(np.abs(step)) < 1e-10:
            return float(z[1]), float(z[0])
    raise RuntimeError("no fold of cycles found")
