"""Fold (saddle-node) of periodic orbits: a non-trivial Floquet multiplier through +1.

Defining condition: the cycle's residual (shooting equations) and a non-trivial
multiplier ``mu = 1``.

Test function: ``det(B - I) = prod (mu_j - 1)`` over the non-trivial multipliers, ``B``
the monodromy deflated by its trivial eigenvector (the flow direction at the orbit's
start, see :mod:`contin.bifurcations`).  ``det(M - I)`` itself is identically zero on a
cycle branch and useless; the deflation removes exactly that factor, also for hybrid
cycles whose trivial multiplier is not 1.  A real multiplier passing +1 changes the
sign; a complex pair cannot reach +1 without first becoming real.

Located by Newton's method on the shooting system bordered by ``det(B - I)`` (regular at
a fold with a simple multiplier 1 and a non-zero quadratic normal-form coefficient).  At
a fold the branch turns: the cycle branch's parameter has a turning point there, as for
the fold of equilibria.  A zero where the branch does not turn is a branch point of
cycles (e.g. a symmetry-breaking pitchfork).  Continued in two parameters by pinning the
monitor.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from . import CycleDetector, DefiningSystem, _householder_complement, deflate


def test_function(monodromy: ca.SX, flow: ca.SX) -> ca.SX:
    """``det(B - I)``, ``B = Q^T M Q`` (``Q``: complement of ``flow``)."""
    return DETECTOR.expression(monodromy, flow)


class CycleFoldDetector(CycleDetector):
    label = "cycle-fold"
    monitor = "cycle-fold"
    message = "fold of cycles (a non-trivial multiplier crosses +1)"
    defining_system = DefiningSystem(
        equation="cycle residual = 0,  det(Q^T M Q - I) = 0",
        monitor="cycle-fold",
        regular="simple multiplier +1, non-zero quadratic coefficient (turning point)",
        wired=True)

    def _matrix(self, B):
        eye = ca.SX.eye(B.shape[0]) if isinstance(B, ca.SX) else np.eye(B.shape[0])
        return B - eye

    def _factors(self, mu):
        return mu - 1.0

    def classify(self, matrix, flow=None) -> dict:
        mu = self.critical(matrix, flow)
        return {"multiplier": complex(mu[0]) if len(mu) else complex("nan")}

    def switching_data(self, matrix, flow) -> dict:
        """The eigenvector of the multiplier +1 (in state space)."""
        B = deflate(np.asarray(matrix, float), flow)
        ev, V = np.linalg.eig(B)
        k = int(np.argmin(np.abs(ev - 1.0)))
        v = np.real(_householder_complement(flow) @ V[:, k])
        return {"multiplier": complex(ev[k]), "eigenvector": v / np.linalg.norm(v)}


DETECTOR = CycleFoldDetector()
