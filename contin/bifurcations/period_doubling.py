"""Period doubling (flip) of periodic orbits: a non-trivial Floquet multiplier through -1.

Defining condition: the cycle's residual and a multiplier ``mu = -1``.

Test function: ``det(B + I) = prod (mu_j + 1)`` over the non-trivial multipliers (``B``:
the deflated monodromy).  The trivial multiplier needs no deflation here in principle
(``1 + 1 != 0``), but the deflated form is used for all cycle tests so that a trivial
multiplier that is 0 or 1 makes no difference.

Located by Newton's method on the shooting system bordered by ``det(B + I)``.  At the
flip a cycle of twice the period branches off: :meth:`PeriodDoublingDetector.switching_data`
gives the eigenvector ``v`` of ``-1``; the doubled orbit starts near ``x0 +- eps v`` and,
for a hybrid cycle, runs through the segment signature twice.  Continued in two
parameters by pinning the monitor.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from . import CycleDetector, DefiningSystem


def test_function(monodromy: ca.SX, flow: ca.SX) -> ca.SX:
    """``det(B + I)``, ``B = Q^T M Q`` (``Q``: complement of ``flow``)."""
    return DETECTOR.expression(monodromy, flow)


class PeriodDoublingDetector(CycleDetector):
    label = "period-doubling"
    monitor = "period-doubling"
    message = "period doubling (a multiplier crosses -1)"
    defining_system = DefiningSystem(
        equation="cycle residual = 0,  det(Q^T M Q + I) = 0",
        monitor="period-doubling",
        regular="simple multiplier -1, transversal crossing",
        wired=True)

    def _matrix(self, B):
        eye = ca.SX.eye(B.shape[0]) if isinstance(B, ca.SX) else np.eye(B.shape[0])
        return B + eye

    def _factors(self, mu):
        return mu + 1.0

    def classify(self, matrix, flow=None) -> dict:
        mu = self.critical(matrix, flow)
        return {"multiplier": complex(mu[0]) if len(mu) else complex("nan")}

    def switching_data(self, matrix, flow=None) -> dict:
        """The (real, unit) eigenvector ``v`` of the monodromy for the multiplier nearest -1:
        the doubled cycle starts near ``x0 +- eps v``, through the signature twice."""
        M = np.asarray(matrix, float)
        ev, V = np.linalg.eig(M)
        k = int(np.argmin(np.abs(ev + 1.0)))
        v = np.real(V[:, k])
        return {"multiplier": complex(ev[k]), "eigenvector": v / np.linalg.norm(v),
                "signature_repeats": 2}


DETECTOR = PeriodDoublingDetector()
