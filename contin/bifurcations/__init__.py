"""Bifurcations of equilibria and periodic orbits: one module per kind, one detector each.

The layout follows BifurcationKit.jl: a file per kind of special point (``fold``,
``hopf`` for equilibria; ``cycle_fold``, ``period_doubling``, ``torus`` for periodic
orbits), codimension-2 points in :mod:`contin.bifurcations.codim2`.

A **detector** is an object, not a branch of the continuation loop.  It has

``label``
    the special point's label (``"hopf"``, ``"cycle-fold"``, ...);
``monitor``, ``message``
    the name and text of the monitor the problem declares for it;
``expression(matrix, flow=None) -> ca.SX``
    its test function as a CasADi expression of the point's matrix (``f_x`` of an
    equilibrium, the monodromy matrix of a cycle) -- smooth along a branch, with a
    simple zero at the bifurcation.  A problem adds it to its monitors; the
    continuation's generic machinery then locates the zero by Newton's method on the
    residual bordered by the monitor (``pseudo_arclength._monitor``), exactly as for
    any other monitor.  Nothing in the continuation loop knows about bifurcations;
``values(data) -> ndarray``
    the same test function evaluated numerically on point data (one value per point),
    e.g. to classify the points of a branch after the fact;
``defining_system``
    a :class:`DefiningSystem`: the extra equation that, appended to the object's
    residual, makes the point a regular solution (located by one Newton solve, and
    continued in two parameters by the same machinery as the non-smooth fold);
``classify(matrix, flow=None) -> dict``
    facts about a located zero (e.g. a Hopf point versus a neutral saddle: both zero
    the bialternate test function); a ``"label"`` entry renames the point;
``switching_data(...)``
    where a new branch emanates: what is needed to start it (Hopf: eigenvector and
    frequency of the emerging cycle; period doubling: the eigenvector of -1).

Periodic orbits: the trivial multiplier (the flow direction ``v = f(x0)`` is an
eigenvector of the monodromy matrix ``M``) is excluded by *deflation*: with an
orthonormal basis ``Q`` of the complement of ``v`` (a Householder reflection),
``B = Q^T M Q`` carries exactly the non-trivial multipliers whenever ``M v = mu0 v``,
whatever ``mu0`` is (1 for the monodromy of a smooth or hybrid cycle with saltation
matrices, 0 for a monodromy projected on a Poincare section).  The test functions
are determinants of ``B`` and are independent of the choice of ``Q``, hence smooth.
Without ``v`` the trivial multiplier is taken as the eigenvalue nearest 1
(numerical values only).
"""
from __future__ import annotations

import dataclasses
import itertools
from typing import Protocol

import casadi as ca
import numpy as np

__all__ = ["DefiningSystem", "Detector", "PointData", "bialternate", "compound2", "deflate",
           "det", "nontrivial_multipliers", "detectors_for", "detector", "monitors",
           "special_data"]


@dataclasses.dataclass(frozen=True)
class DefiningSystem:
    """The extra equation that makes a special point a regular solution.

    ``equation``: the condition in words and symbols; ``monitor``: the monitor of the
    object's problem that is pinned to zero (the bordering equation of Newton's method
    and of the two-parameter curve); ``regular``: the non-degeneracy conditions under
    which the extended system is regular; ``wired``: True where the engine already
    declares the monitor (False: a builder exists here, the problem does not use it yet).
    """

    equation: str
    monitor: str
    regular: str
    wired: bool


@dataclasses.dataclass
class PointData:
    """What a detector evaluates: ``matrix`` (``(n, n)`` or ``(k, n, n)``): ``f_x`` of an
    equilibrium or the monodromy of a cycle; ``flow`` (``(n,)`` or ``(k, n)``, cycles
    only): the vector field at the orbit's start (the trivial eigenvector)."""

    matrix: np.ndarray
    flow: np.ndarray | None = None

    def stacked(self) -> tuple[np.ndarray, np.ndarray | None]:
        A = np.asarray(self.matrix, dtype=float)
        A = A[None] if A.ndim == 2 else A
        v = None if self.flow is None else np.asarray(self.flow, dtype=float)
        if v is not None and v.ndim == 1:
            v = v[None]
        return A, v


class Detector(Protocol):
    label: str
    monitor: str
    message: str
    object_kind: str
    min_states: int
    defining_system: DefiningSystem

    def expression(self, matrix: ca.SX, flow: ca.SX | None = None) -> ca.SX: ...

    def values(self, data: PointData) -> np.ndarray: ...

    def classify(self, matrix: np.ndarray, flow: np.ndarray | None = None) -> dict: ...


# ---------------------------------------------------------------------- linear algebra
#: largest matrix whose determinant is expanded symbolically by CasADi (cofactors:
#: 6x6 has about 2000 operations, 10x10 ten million); larger ones use Faddeev-LeVerrier
_EXPAND = 6


def _is_sx(A) -> bool:
    return isinstance(A, (ca.SX, ca.MX, ca.DM))


def charpoly(A) -> list:
    """Coefficients ``[1, a1, ..., an]`` of ``det(lambda I - A) = lambda^n + a1 lambda^(n-1)
    + ... + an`` by the Faddeev-LeVerrier recursion (polynomial in the entries: exact and
    smooth, ``O(n^4)`` operations; numpy arrays or CasADi matrices)."""
    n = A.shape[0]
    sym = _is_sx(A)
    eye = ca.SX.eye(n) if sym else np.eye(n)
    mul = ca.mtimes if sym else np.matmul
    tr = ca.trace if sym else np.trace
    coeffs = [1.0]
    Mk = 0 * eye
    for k in range(1, n + 1):
        Mk = mul(A, Mk) + coeffs[-1] * eye
        coeffs.append(-tr(mul(A, Mk)) / k)
    return coeffs


def det(A):
    """Determinant of a square numpy or CasADi matrix (symbolic: cofactor expansion up
    to 6x6, Faddeev-LeVerrier beyond; 0x0 -> 1)."""
    n = A.shape[0]
    if n == 0:
        return ca.SX(1.0) if _is_sx(A) else 1.0
    if not _is_sx(A):
        return float(np.linalg.det(A))
    if n <= _EXPAND:
        return ca.det(A)
    return (-1) ** n * charpoly(A)[-1]


def _pairs(n: int) -> list[tuple[int, int]]:
    return list(itertools.combinations(range(n), 2))


def bialternate(A):
    """The bialternate product ``2 A (.) I`` (size ``n(n-1)/2``): the matrix of
    ``A^(2)`` acting on ``e_r ^ e_s`` by ``A e_r ^ e_s + e_r ^ A e_s``.  Its eigenvalues are
    ``lambda_i + lambda_j`` (i < j).  Entries are entries of ``A`` (numpy or CasADi)."""
    n = A.shape[0]
    pairs = _pairs(n)
    index = {pq: k for k, pq in enumerate(pairs)}
    m = len(pairs)
    out = ca.SX(m, m) if _is_sx(A) else np.zeros((m, m), dtype=np.result_type(A, float))
    for col, (r, s) in enumerate(pairs):
        # A e_r ^ e_s = sum_k a_kr e_k ^ e_s ; e_r ^ A e_s = sum_k a_ks e_r ^ e_k
        for k in range(n):
            for (a, b, coef) in ((k, s, A[k, r]), (r, k, A[k, s])):
                if a == b:
                    continue
                sign = 1.0 if a < b else -1.0
                row = index[(min(a, b), max(a, b))]
                out[row, col] = out[row, col] + sign * coef
    return out


def compound2(A):
    """The second compound matrix ``A^(2)`` (2x2 minors, size ``n(n-1)/2``): eigenvalues
    ``mu_i mu_j`` (i < j).  Numpy or CasADi."""
    pairs = _pairs(A.shape[0])
    m = len(pairs)
    out = ca.SX(m, m) if _is_sx(A) else np.zeros((m, m), dtype=np.result_type(A, float))
    for i, (a, b) in enumerate(pairs):
        for j, (c, d) in enumerate(pairs):
            out[i, j] = A[a, c] * A[b, d] - A[a, d] * A[b, c]
    return out


def _householder_complement(v):
    """An orthonormal basis ``Q`` (n x (n-1)) of the complement of ``v`` (numpy or CasADi):
    the last n-1 columns of the Householder reflection that maps ``v/|v|`` to ``-+e_1``."""
    n = v.shape[0]
    if _is_sx(v):
        vh = v / ca.norm_2(v)
        sgn = ca.if_else(vh[0] >= 0, 1.0, -1.0)
        e1 = ca.DM.zeros(n, 1)
        e1[0] = 1.0
        w = vh + sgn * e1
        H = ca.SX.eye(n) - 2 * ca.mtimes(w, w.T) / ca.dot(w, w)
        return H[:, 1:]
    v = np.asarray(v, float).ravel()
    vh = v / np.linalg.norm(v)
    w = vh.copy()
    w[0] += 1.0 if vh[0] >= 0 else -1.0
    H = np.eye(n) - 2 * np.outer(w, w) / (w @ w)
    return H[:, 1:]


def deflate(M, v):
    """``Q^T M Q`` with ``Q`` an orthonormal basis of the complement of ``v``: the
    monodromy without its trivial multiplier (exact when ``M v = mu0 v``)."""
    Q = _householder_complement(v)
    if _is_sx(M) or _is_sx(Q):
        return ca.mtimes(ca.mtimes(Q.T, M), Q)
    return Q.T @ np.asarray(M, float) @ Q


def nontrivial_multipliers(M: np.ndarray, flow: np.ndarray | None = None) -> np.ndarray:
    """The non-trivial Floquet multipliers of one monodromy matrix, by deflation of the
    flow direction where it is given, else by removing the eigenvalue nearest 1."""
    M = np.asarray(M, float)
    if flow is not None and np.linalg.norm(flow) > 0:
        return np.linalg.eigvals(deflate(M, flow))
    ev = np.linalg.eigvals(M)
    return np.delete(ev, int(np.argmin(np.abs(ev - 1.0))))


def _real_product(z: np.ndarray) -> float:
    """Product of values that come in complex-conjugate pairs: real by construction."""
    return float(np.real(np.prod(z))) if len(z) else 1.0


def detectors_for(object_kind: str, n_states: int | None = None) -> list:
    """The detectors of an object kind (``"fixed-point"`` or ``"cycle"``), in monitor order;
    with ``n_states``, only those that can occur in that dimension (a Hopf point needs two
    states, a torus bifurcation two non-trivial multipliers)."""
    from . import cycle_fold, fold, hopf, period_doubling, torus
    table = {"fixed-point": [fold.DETECTOR, hopf.DETECTOR],
             "cycle": [cycle_fold.DETECTOR, period_doubling.DETECTOR, torus.DETECTOR]}
    try:
        out = table[object_kind]
    except KeyError:
        raise ValueError(f"no detectors for object kind {object_kind!r}; "
                         f"known: {', '.join(table)}") from None
    return [d for d in out if n_states is None or n_states >= d.min_states]


def monitors(object_kind: str, matrix: ca.SX, flow: ca.SX | None = None) -> list[tuple]:
    """``(detector, expression)`` for every detector that applies to ``matrix`` (``f_x``
    or the monodromy, ``n x n``): what a problem appends to its monitors, with
    ``Monitor(d.monitor, d.label, False, "smooth", d.message)``."""
    n = matrix.shape[0]
    return [(d, d.expression(matrix, flow)) for d in detectors_for(object_kind, n)]


def special_data(monitor: str, matrix: np.ndarray, flow: np.ndarray | None = None) -> dict:
    """Classification of a located zero of a detector's ``monitor`` from the point's
    matrix (and flow direction for cycles): the detector's ``classify`` plus, where a
    branch emanates, its ``switching_data``; empty for other monitors."""
    for kind in ("fixed-point", "cycle"):
        for d in detectors_for(kind):
            if d.monitor == monitor:
                out = d.classify(matrix, flow)
                switch = getattr(d, "switching_data", None)
                if switch is not None and kind == "cycle" and flow is not None:
                    out.update({k: v for k, v in switch(matrix, flow).items() if k not in out})
                return out
    return {}


def detector(label: str):
    """The detector with special-point label ``label``."""
    for kind in ("fixed-point", "cycle"):
        for d in detectors_for(kind):
            if d.label == label:
                return d
    raise ValueError(f"no detector for label {label!r}")


class CycleDetector:
    """Base of the periodic-orbit detectors: a test function of the non-trivial
    multipliers, symbolically a determinant of the deflated monodromy ``B = Q^T M Q``.
    Subclasses set the class attributes and ``_matrix(B)`` / ``_factors(mu)``."""

    label = monitor = message = ""
    object_kind = "cycle"
    min_states = 2
    defining_system: DefiningSystem

    def _matrix(self, B):                       # pragma: no cover - abstract
        raise NotImplementedError

    def _factors(self, mu: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def expression(self, matrix: ca.SX, flow: ca.SX | None = None) -> ca.SX:
        """The test function of the monodromy ``matrix`` with the trivial eigenvector
        ``flow`` (the vector field at the orbit's start) deflated."""
        if flow is None:
            raise ValueError(f"{self.label}: the symbolic test function needs the flow "
                             f"direction at the orbit's start (the trivial eigenvector)")
        return det(self._matrix(deflate(matrix, flow)))

    def values(self, data: PointData) -> np.ndarray:
        M, V = data.stacked()
        out = np.empty(len(M))
        for k in range(len(M)):
            mu = nontrivial_multipliers(M[k], None if V is None else V[k])
            out[k] = _real_product(self._factors(mu))
        return out

    def values_from_multipliers(self, mu: np.ndarray) -> np.ndarray:
        """Test values from rows of non-trivial multipliers (e.g. ``Branch.multipliers[:, 1:]``)."""
        mu = np.atleast_2d(np.asarray(mu, complex))
        return np.array([_real_product(self._factors(row[np.isfinite(row)])) for row in mu])

    def critical(self, matrix: np.ndarray, flow: np.ndarray | None = None) -> np.ndarray:
        """The non-trivial multipliers, nearest to this bifurcation first."""
        mu = nontrivial_multipliers(matrix, flow)
        return mu[np.argsort(np.abs(self._factors(mu)))]
