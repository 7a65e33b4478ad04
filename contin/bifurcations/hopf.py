"""Hopf (Andronov-Hopf) bifurcation of equilibria.

Defining condition: ``f(x, p) = 0`` and ``f_x`` has a pair of eigenvalues ``+-i omega``,
``omega > 0``.

Test function: the determinant of the bialternate product,
``psi = det(2 f_x (.) I) = prod_{i<j} (lambda_i + lambda_j)``, a polynomial in the
entries of ``f_x`` (smooth along any branch).  A complex pair ``alpha +- i omega``
contributes the factor ``2 alpha``: ``psi`` has a simple zero where the pair crosses the
imaginary axis.  Other pairs contribute conjugate products or real factors that do not
vanish generically.  ``psi`` also vanishes at a **neutral saddle**: two real eigenvalues
``+-kappa`` (``lambda_i + lambda_j = 0`` with ``lambda_i lambda_j < 0``).  That is not a
bifurcation; :meth:`HopfDetector.classify` tells the two apart by the critical pair (a
complex pair at a Hopf point, ``lambda_i lambda_j = omega^2 > 0``; a real pair at a neutral
saddle, ``lambda_i lambda_j = -kappa^2 < 0``) and relabels the latter ``"neutral-saddle"``.
For ``n = 2``, ``psi = trace f_x``; for ``n = 1`` there is no Hopf point (no monitor).
For ``n >= 5`` the same product is computed by Orlando's formula from the Hurwitz
determinant ``Delta_{n-1}`` of the characteristic polynomial (no symbolic 10x10
determinant): ``prod_{i<j}(lambda_i + lambda_j) = (-1)^{n(n-1)/2} Delta_{n-1}``.

Located by Newton's method on ``[f; psi] = 0`` in ``(x, p)``: regular where the pair
crosses with non-zero speed (``Re d lambda / dp != 0``) and ``omega > 0``.  Continued in
two parameters by pinning the same monitor (the Hopf curve); on it, the fold monitor
``det f_x`` vanishes at a Bogdanov-Takens point (see :mod:`.codim2`).

First Lyapunov coefficient (Kuznetsov, *Elements of Applied Bifurcation Theory*,
3rd ed., eq. (3.20) and Sec. 5.4): with ``A q = i omega q``, ``A^T p = -i omega p``,
``<p, q> = conj(p)^T q = 1`` and ``<q, q> = 1``,

    l1 = 1/(2 omega) Re[ <p, C(q, q, conj q)> - 2 <p, B(q, A^-1 B(q, conj q))>
                         + <p, B(conj q, (2 i omega I - A)^-1 B(q, q))> ],

``B``, ``C`` the second and third derivatives of ``f`` (by CasADi's algorithmic
differentiation).  ``l1`` is ``Re c1 / omega`` for the complex coordinate ``z`` of
``x = x0 + z q + conj(z q) + ...``; it is proportional to the normalisation ``<q, q>``
(parameter ``norm``), its sign is not: ``l1 < 0`` supercritical (a stable cycle on the
side where the equilibrium is unstable), ``l1 > 0`` subcritical.

Normal form ``x' = mu x - w y + (a x - b y)(x^2 + y^2)``, ``y' = w x + mu y + (b x + a y)
(x^2 + y^2)``: in ``Z = x + i y``, ``Z' = (mu + i w) Z + (a + i b)|Z|^2 Z``.  The
eigenvector with ``<q, q> = 1`` is ``q = (1, -i)/sqrt 2``, so ``Z = sqrt 2 z`` and
``c1 = 2 (a + i b)``: **l1 = 2 a / w** (``norm=1``, the default, MatCont's convention);
with ``norm=0.5`` (``q = (1, -i)/2``, ``z = Z``) ``l1 = a / w``; ``a`` itself is the
coefficient of ``r' = mu r + a r^3`` in the polar form of the original coordinates.
"""
from __future__ import annotations

import dataclasses
import itertools
import math

import casadi as ca
import numpy as np

from . import DefiningSystem, PointData, _is_sx, bialternate, charpoly, det
from ..errors import ConvergenceError

#: symbolic bialternate determinants up to this state dimension (the product is 6x6)
_BIALTERNATE_MAX = 4


def test_function(fx: ca.SX) -> ca.SX:
    """``prod_{i<j}(lambda_i + lambda_j)`` of ``f_x`` as a CasADi expression: the
    bialternate determinant ``det(2 f_x (.) I)`` for ``n <= 4``, Orlando's formula
    (Hurwitz determinant of the characteristic polynomial) beyond; ``1`` for ``n = 1``."""
    n = fx.shape[0]
    if n <= _BIALTERNATE_MAX:
        return det(bialternate(fx))
    return orlando(fx)


def orlando(A):
    """``prod_{i<j}(lambda_i + lambda_j)`` from the characteristic polynomial
    ``lambda^n + a1 lambda^(n-1) + ... + an`` of ``A``: ``(-1)^{n(n-1)/2}`` times the Hurwitz
    determinant ``Delta_{n-1} = det[a_{2j-i}]`` (i, j = 1..n-1; ``a_0 = 1``, ``a_k = 0``
    outside ``0..n``)."""
    n = A.shape[0]
    if n < 2:
        return ca.SX(1.0) if _is_sx(A) else 1.0
    a = charpoly(A)
    coef = lambda k: a[k] if 0 <= k <= n else 0.0
    m = n - 1
    H = ca.SX(m, m) if _is_sx(A) else np.zeros((m, m))
    for i in range(1, m + 1):
        for j in range(1, m + 1):
            H[i - 1, j - 1] = coef(2 * j - i)
    return (-1) ** (n * (n - 1) // 2) * det(H)


def _pair_sums(ev: np.ndarray) -> np.ndarray:
    i, j = np.triu_indices(ev.shape[-1], 1)
    return ev[..., i] + ev[..., j]


def critical_pair(A: np.ndarray) -> tuple[complex, complex]:
    """The two eigenvalues of ``A`` whose sum is nearest zero."""
    ev = np.linalg.eigvals(np.asarray(A, float))
    i, j = np.triu_indices(len(ev), 1)
    k = int(np.argmin(np.abs(ev[i] + ev[j])))
    return complex(ev[i[k]]), complex(ev[j[k]])


class HopfDetector:
    label = "hopf"
    monitor = "hopf"
    message = "Hopf point of the fixed point (a complex pair of f_x crosses the imaginary axis)"
    object_kind = "fixed-point"
    min_states = 2
    defining_system = DefiningSystem(
        equation="f(x, p) = 0,  det(2 f_x (.) I) = prod_{i<j}(lambda_i + lambda_j) = 0",
        monitor="hopf",
        regular="omega > 0, Re d(lambda)/dp != 0 (zero also at neutral saddles: classify)",
        wired=True)

    def expression(self, matrix: ca.SX, flow=None) -> ca.SX:
        return test_function(matrix)

    def values(self, data: PointData) -> np.ndarray:
        A, _ = data.stacked()
        if A.shape[-1] < 2:
            return np.ones(len(A))
        return np.real(np.prod(_pair_sums(np.linalg.eigvals(A)), axis=-1))

    def classify(self, matrix: np.ndarray, flow=None) -> dict:
        """``{"label": "hopf", "frequency": omega, "period": 2 pi / omega}`` at a Hopf
        point, ``{"label": "neutral-saddle", "eigenvalue": kappa, "message": ...}`` where
        the critical pair is real (``lambda_1 lambda_2 < 0``)."""
        l1, l2 = critical_pair(matrix)
        prod = (l1 * l2).real
        if prod > 0:
            om = math.sqrt(prod)
            return {"label": "hopf", "frequency": om, "period": 2 * math.pi / om}
        return {"label": "neutral-saddle", "eigenvalue": math.sqrt(-prod),
                "message": "neutral saddle of the fixed point (real eigenvalues +-kappa: "
                           "the Hopf test function vanishes, no bifurcation)"}


DETECTOR = HopfDetector()


# ---------------------------------------------------------------------- normal form
@dataclasses.dataclass
class HopfNormalForm:
    """Critical data of a Hopf point: ``omega``, eigenvectors ``q`` (``A q = i omega q``,
    ``<q, q> = norm``) and ``p`` (``A^T p = -i omega p``, ``<p, q> = 1``), the first
    Lyapunov coefficient ``l1`` (same normalisation) and, where a parameter was given,
    ``alpha1 = Re d lambda / d p_k`` along the equilibrium branch."""

    omega: float
    q: np.ndarray
    p: np.ndarray
    l1: float
    norm: float
    alpha1: float = math.nan
    x: np.ndarray | None = None
    dx: np.ndarray | None = None      # d x / d p_k along the equilibrium branch

    @property
    def period(self) -> float:
        return 2 * math.pi / self.omega

    @property
    def criticality(self) -> str:
        if not math.isfinite(self.l1) or self.l1 == 0:
            return "degenerate"
        return "supercritical" if self.l1 < 0 else "subcritical"

    def amplitude(self, dmu: float) -> float:
        """``|z|`` of the emerging cycle at ``p_k = p_k* + dmu`` (normal form
        ``z' = (alpha1 dmu + i omega) z + c1 |z|^2 z``: ``|z|^2 = -alpha1 dmu / (omega l1)``),
        NaN on the side without cycles."""
        r2 = -self.alpha1 * dmu / (self.omega * self.l1)
        return math.sqrt(r2) if r2 > 0 else math.nan

    def cycle(self, dmu: float, phases: np.ndarray) -> np.ndarray:
        """First-order approximation of the emerging cycle at ``p_k* + dmu``:
        ``x* + dx dmu + 2 Re(z q e^{i phase})`` (one column per phase)."""
        r = self.amplitude(dmu)
        if self.x is None or not math.isfinite(r):
            raise ValueError("no cycle on this side of the Hopf point (or no parameter given)")
        base = self.x + (self.dx * dmu if self.dx is not None else 0.0)
        return base[:, None] + 2 * r * np.real(np.outer(self.q, np.exp(1j * np.asarray(phases))))


def cycle_start(nf: HopfNormalForm, dmu: float, guard, direction: int,
                samples: int = 720) -> tuple[np.ndarray, float]:
    """A start on a Poincare section for the cycle emerging at a Hopf point: the point of
    the first-order cycle :meth:`HopfNormalForm.cycle` at ``p_k* + dmu`` where
    ``guard(x)`` (a numpy function of the state) crosses zero in ``direction`` (+1 or -1),
    and the period estimate ``2 pi / omega``.  What a cycle branch switched from a Hopf
    point starts from (as ``x0`` of its first segment and ``T``).

    Raises
    ------
    ValueError
        No cycle on this side, or the section does not cut the first-order cycle.
    """
    phases = np.linspace(0.0, 2 * np.pi, samples + 1)
    X = nf.cycle(dmu, phases)
    g = np.array([guard(X[:, j]) for j in range(X.shape[1])], float)
    for j in range(samples):
        a, b = g[j], g[j + 1]
        if a != b and direction * (b - a) > 0 and a * b <= 0:
            t = a / (a - b)
            phase = phases[j] + t * (phases[j + 1] - phases[j])
            return nf.cycle(dmu, np.array([phase]))[:, 0], nf.period
    raise ValueError("the section does not cut the cycle emerging at this Hopf point")


class _Derivatives:
    """Multilinear forms of ``f`` at ``(x, p)`` (second and third derivatives by AD),
    extended to complex arguments by multilinearity."""

    def __init__(self, f: ca.Function, n: int, npar: int) -> None:
        xs, ps = ca.SX.sym("x", n), ca.SX.sym("p", npar)
        u, v, w = (ca.SX.sym(s, n) for s in "uvw")
        e = ca.SX.sym("e", npar)
        F = f(xs, ps)
        Fu = ca.jtimes(F, xs, u)
        Buv = ca.jtimes(Fu, xs, v)
        self.A = ca.Function("A", [xs, ps], [ca.jacobian(F, xs)])
        self.fp = ca.Function("fp", [xs, ps], [ca.jacobian(F, ps)])
        self._B = ca.Function("B", [xs, ps, u, v], [Buv])
        self._C = ca.Function("C", [xs, ps, u, v, w], [ca.jtimes(Buv, xs, w)])
        self._Ap = ca.Function("Ap", [xs, ps, u, e], [ca.jtimes(Fu, ps, e)])

    @staticmethod
    def _complex(fn, fixed, vecs):
        total = np.zeros(len(fixed[0]), complex)
        for parts in itertools.product((0, 1), repeat=len(vecs)):
            args = [np.real(z) if k == 0 else np.imag(z) for z, k in zip(vecs, parts)]
            if any(not np.any(a) for a in args):
                continue
            val = np.array(fn(*fixed, *args)).ravel()
            total = total + (1j ** sum(parts)) * val
        return total

    def B(self, x, p, a, b):
        return self._complex(self._B, (x, p), (a, b))

    def C(self, x, p, a, b, c):
        return self._complex(self._C, (x, p), (a, b, c))

    def Ap(self, x, p, a, e):
        """``(d f_x / d p . e) a``."""
        return self._complex(lambda x_, p_, a_: self._Ap(x_, p_, a_, e), (x, p), (a,))


def normal_form(f: ca.Function, x, p, param: int | None = None, norm: float = 1.0) -> HopfNormalForm:
    """Critical data and first Lyapunov coefficient of the Hopf point ``(x, p)`` of
    ``x' = f(x, p)`` (a CasADi function of state and parameter vectors).

    ``param``: index of the parameter the Hopf point was located in (gives ``alpha1``,
    ``dx`` and the cycle approximation).  ``norm``: the value of ``<q, q>`` (1: Kuznetsov
    and MatCont).

    Raises
    ------
    ConvergenceError
        ``f_x`` has no complex pair near the imaginary axis, or is singular (a
        Bogdanov-Takens point: ``omega = 0``).
    """
    if not norm > 0:
        raise ValueError(f"normal_form: norm must be > 0, got {norm!r}")
    x = np.asarray(x, float).ravel()
    p = np.asarray(p, float).ravel()
    n = x.size
    d = _Derivatives(f, n, p.size)
    A = np.array(d.A(x, p))
    ev, V = np.linalg.eig(A)
    cand = [k for k in range(n) if ev[k].imag > 1e-12 * max(1.0, abs(ev[k]))]
    if not cand:
        raise ConvergenceError("no Hopf point here: f_x has no complex pair of eigenvalues")
    k = min(cand, key=lambda k: abs(ev[k].real) / abs(ev[k]))
    omega = float(ev[k].imag)
    q = V[:, k] / np.linalg.norm(V[:, k]) * math.sqrt(norm)
    evT, W = np.linalg.eig(A.T)
    j = int(np.argmin(np.abs(evT - np.conj(ev[k]))))
    pv = W[:, j]
    pv = pv / np.conj(np.vdot(pv, q))          # <p, q> = conj(p)^T q = 1
    if np.linalg.cond(A) > 1e12:
        raise ConvergenceError("f_x is singular at this Hopf point (Bogdanov-Takens point)")
    qb = np.conj(q)
    h11 = np.linalg.solve(A.astype(complex), d.B(x, p, q, qb))
    h20 = np.linalg.solve(2j * omega * np.eye(n) - A, d.B(x, p, q, q))
    c = (np.vdot(pv, d.C(x, p, q, q, qb)) - 2 * np.vdot(pv, d.B(x, p, q, h11))
         + np.vdot(pv, d.B(x, p, qb, h20)))
    l1 = float(c.real / (2 * omega))
    out = HopfNormalForm(omega=omega, q=q, p=pv, l1=l1, norm=norm, x=x)
    if param is not None:
        e = np.zeros(p.size)
        e[param] = 1.0
        fp = np.array(d.fp(x, p))[:, param]
        dx = -np.linalg.solve(A, fp)
        dA_q = d.Ap(x, p, q, e) + d.B(x, p, q, dx)
        out.alpha1 = float(np.vdot(pv, dA_q).real)
        out.dx = dx
    return out


def lyapunov_coefficient(f: ca.Function, x, p, norm: float = 1.0) -> float:
    """First Lyapunov coefficient ``l1`` at the Hopf point ``(x, p)`` of ``x' = f(x, p)``
    (``<q, q> = norm``; negative: supercritical).  See :func:`normal_form`."""
    return normal_form(f, x, p, norm=norm).l1


def switching_data(f: ca.Function, x, p, param: int) -> dict:
    """What starts the cycle branch at a Hopf point: frequency, period, eigenvector
    ``q``, ``l1``, ``alpha1`` and ``side`` (the sign of ``p_k - p_k*`` where the cycle
    exists, from the normal form), and ``normal_form`` (its :meth:`HopfNormalForm.cycle`
    gives a first-order orbit at any distance ``dmu`` on that side)."""
    nf = normal_form(f, x, p, param=param)
    side = -int(np.sign(nf.alpha1 * nf.l1)) if nf.l1 != 0 else 0
    return {"frequency": nf.omega, "period": nf.period, "eigenvector": nf.q, "l1": nf.l1,
            "alpha1": nf.alpha1, "side": side, "normal_form": nf}
