"""Fold (limit point, saddle-node) of equilibria.

Defining condition: ``f(x, p) = 0`` and a real eigenvalue of ``f_x`` is zero.

Test function: ``det(f_x)``, the product of the eigenvalues: a polynomial in the entries
of ``f_x``, smooth along the branch, with a simple zero where one real eigenvalue crosses
zero.  Located by Newton's method on ``[f; det f_x] = 0`` in ``(x, p)``: regular at a
fold with ``w^T f_p != 0`` (``w`` the left null vector) and a non-zero quadratic
coefficient.  Continued in two parameters by pinning the same monitor (the fold curve).

A zero of ``det(f_x)`` where ``w^T f_p = 0`` is a branch point (transcritical or
pitchfork), not a fold: :meth:`FoldDetector.classify` reports ``w^T f_p`` (scaled), and
its ``"label"`` says which.  At a branch point the Jacobian ``G_y = [f_x f_p]`` has a
two-dimensional null space; :func:`branch_tangents` gives the tangents of the two branches
that cross there (the algebraic bifurcation equation), what branch switching starts from.
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np

from . import DefiningSystem, PointData, det


def test_function(fx: ca.SX) -> ca.SX:
    """``det(f_x)`` as a CasADi expression."""
    return det(fx)


class FoldDetector:
    label = "fold"
    monitor = "det"
    message = "smooth fold of the fixed point (det f_x = 0)"
    object_kind = "fixed-point"
    min_states = 1
    defining_system = DefiningSystem(
        equation="f(x, p) = 0,  det f_x(x, p) = 0",
        monitor="det",
        regular="simple zero eigenvalue, w^T f_p != 0, w^T f_xx(q, q) != 0",
        wired=True)

    def expression(self, matrix: ca.SX, flow=None) -> ca.SX:
        return test_function(matrix)

    def values(self, data: PointData) -> np.ndarray:
        A, _ = data.stacked()
        return np.linalg.det(A)

    def classify(self, matrix: np.ndarray, flow=None, fp: np.ndarray | None = None) -> dict:
        """Null vectors at a located zero; with ``fp`` (``f_p`` in the continuation
        parameter) also ``w^T f_p / (|w| |f_p|)``: near 0 at a branch point."""
        A = np.asarray(matrix, float)
        U, s, Vt = np.linalg.svd(A)
        out = {"smallest_singular_value": float(s[-1])}
        if fp is not None:
            fp = np.asarray(fp, float).ravel()
            w = U[:, -1]
            scale = np.linalg.norm(fp) or 1.0
            out["transversality"] = float(abs(w @ fp) / scale)
        return out

    def switching_data(self, matrix: np.ndarray) -> dict:
        """Right and left null vectors (for a branch point: the second direction)."""
        U, _, Vt = np.linalg.svd(np.asarray(matrix, float))
        return {"null_vector": Vt[-1], "left_null_vector": U[:, -1]}


DETECTOR = FoldDetector()


def branch_tangents(J: np.ndarray, H: np.ndarray, null_tol: float = 1e-6
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The unit tangents of the two branches of ``G(y) = 0`` through a simple branch point.

    ``J``: the Jacobian ``G_y`` there (``m x (m + 1)``, rank ``m - 1``); ``H``: the second
    derivatives, ``H[i, j, k] = d2 G_i / dy_j dy_k``.  With ``phi_1, phi_2`` a basis of the
    null space of ``J`` and ``psi`` its left null vector, every branch through the point has
    a tangent ``a phi_1 + b phi_2`` with ``c11 a^2 + 2 c12 a b + c22 b^2 = 0``,
    ``c_ij = psi^T H[phi_i, phi_j]`` (the algebraic bifurcation equation, Keller 1977).  Its
    two real roots are the null directions of the indefinite symmetric form ``C``: with
    ``C = Q diag(l1, l2) Q^T``, ``l1 < 0 < l2``, the tangents are ``N Q (sqrt(l2), +-sqrt(-l1))``.

    Raises
    ------
    ValueError
        The null space is one-dimensional (smallest singular value above ``null_tol`` times
        the largest: a regular point or a fold), or the equation has no two real roots (not a
        simple branch point: an isolated solution or a degenerate point).
    """
    J = np.asarray(J, float)
    H = np.asarray(H, float)
    U, s, Vt = np.linalg.svd(J)
    smallest = float(s[-1] / s[0]) if s[0] > 0 else 0.0
    if not smallest <= null_tol:
        raise ValueError(f"the null space of the Jacobian is one-dimensional there (smallest "
                         f"singular value {smallest:.2g} of the largest): a fold or a regular "
                         f"point, not a branch point")
    N = Vt[-2:].T
    psi = U[:, -1]
    C = N.T @ np.einsum("i,ijk->jk", psi, H) @ N
    lam, Q = np.linalg.eigh((C + C.T) / 2)
    scale = float(np.max(np.abs(lam))) or 1.0
    if not (lam[0] < -1e-8 * scale and lam[1] > 1e-8 * scale):
        raise ValueError(f"the algebraic bifurcation equation has no two real roots "
                         f"(eigenvalues {lam[0]:.3g}, {lam[1]:.3g}): not a simple branch point")
    a, b = math.sqrt(lam[1]), math.sqrt(-lam[0])
    t1, t2 = N @ (Q @ np.array([a, b])), N @ (Q @ np.array([a, -b]))
    return t1 / np.linalg.norm(t1), t2 / np.linalg.norm(t2)
