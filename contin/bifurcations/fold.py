"""Fold (limit point, saddle-node) of equilibria.

Defining condition: ``f(x, p) = 0`` and a real eigenvalue of ``f_x`` is zero.

Test function: ``det(f_x)``, the product of the eigenvalues: a polynomial in the entries
of ``f_x``, smooth along the branch, with a simple zero where one real eigenvalue crosses
zero.  Located by Newton's method on ``[f; det f_x] = 0`` in ``(x, p)``: regular at a
fold with ``w^T f_p != 0`` (``w`` the left null vector) and a non-zero quadratic
coefficient.  Continued in two parameters by pinning the same monitor (the fold curve).

A zero of ``det(f_x)`` where ``w^T f_p = 0`` is a branch point (transcritical or
pitchfork), not a fold: :meth:`FoldDetector.classify` reports ``w^T f_p`` (scaled), and
its ``"label"`` says which.
"""
from __future__ import annotations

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
