"""Neimark-Sacker (torus) bifurcation of periodic orbits: a complex pair of non-trivial
multipliers ``exp(+-i theta)`` crosses the unit circle.

Defining condition: the cycle's residual and ``mu_i mu_j = 1`` for a complex pair.

Test function: ``det(B^(2) - I) = prod_{i<j} (mu_i mu_j - 1)``, ``B^(2)`` the second
compound matrix (2x2 minors) of the deflated monodromy ``B``: the multiplicative analogue
of the bialternate product of the Hopf test.  A complex pair ``r e^{+-i theta}``
contributes ``r^2 - 1``: a simple zero where it crosses the circle.  Like the Hopf test it
also vanishes at a *neutral saddle cycle* (real multipliers ``mu`` and ``1/mu``);
:meth:`TorusDetector.classify` tells them apart and flags the strong resonances
``theta = 2 pi / k``, k = 1..4.  Needs at least two non-trivial multipliers (three
states); for planar systems the test is the constant 1.

Located by Newton's method on the shooting system bordered by the test function.
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np

from . import CycleDetector, DefiningSystem, compound2, nontrivial_multipliers


def test_function(monodromy: ca.SX, flow: ca.SX) -> ca.SX:
    """``det(B^(2) - I)``, ``B = Q^T M Q`` (``Q``: complement of ``flow``)."""
    return DETECTOR.expression(monodromy, flow)


class TorusDetector(CycleDetector):
    label = "torus"
    monitor = "torus"
    message = "Neimark-Sacker (torus) bifurcation (a complex pair of multipliers crosses |mu| = 1)"
    min_states = 3
    defining_system = DefiningSystem(
        equation="cycle residual = 0,  det(C2(Q^T M Q) - I) = 0",
        monitor="torus",
        regular="simple pair e^{+-i theta}, theta not 0, pi (and away from 2 pi/3, pi/2)",
        wired=True)

    def _matrix(self, B):
        C = compound2(B)
        eye = ca.SX.eye(C.shape[0]) if isinstance(C, ca.SX) else np.eye(C.shape[0])
        return C - eye

    def _factors(self, mu):
        i, j = np.triu_indices(len(mu), 1)
        return mu[i] * mu[j] - 1.0

    def classify(self, matrix, flow=None) -> dict:
        mu = nontrivial_multipliers(matrix, flow)
        if len(mu) < 2:
            return {}
        i, j = np.triu_indices(len(mu), 1)
        k = int(np.argmin(np.abs(mu[i] * mu[j] - 1.0)))
        a, b = mu[i[k]], mu[j[k]]
        if abs(a.imag) > 1e-9 and abs(a - np.conj(b)) < 1e-6 * max(1.0, abs(a)):
            theta = abs(math.atan2(a.imag, a.real))
            out = {"label": "torus", "angle": theta, "multiplier": complex(a)}
            for q in (1, 2, 3, 4):
                if abs(theta - 2 * math.pi / q) < 1e-6:
                    out["resonance"] = f"1:{q}"
            return out
        return {"label": "neutral-saddle-cycle", "multipliers": [complex(a), complex(b)],
                "message": "neutral saddle cycle (real multipliers mu, 1/mu: the torus test "
                           "function vanishes, no bifurcation)"}


DETECTOR = TorusDetector()
