"""Bautin (generalised Hopf) points: the first Lyapunov coefficient vanishes on a Hopf curve.

Defining condition: a Hopf point (``f = 0``, eigenvalues ``+-i omega``) with ``l1 = 0``.
On a Hopf curve (a Hopf point continued in two parameters) ``l1`` changes sign there: the
Hopf bifurcation turns from super- to subcritical and a fold of cycles emanates.

Not a monitor yet: ``l1`` needs the eigenvectors, which are not a smooth CasADi
expression of ``(x, p)`` in this engine.  :func:`lyapunov_along` evaluates it at the points
of a computed Hopf curve and :func:`brackets` returns the consecutive points between which
it changes sign (the Bautin point lies between them; its accuracy is the curve's spacing).
"""
from __future__ import annotations

import numpy as np

from .. import hopf


def lyapunov_along(curve, model, mode: str) -> np.ndarray:
    """``l1`` (``<q, q> = 1``) at every point of ``curve`` (a branch of Hopf points of an
    equilibrium of ``mode``)."""
    f = model.vector_field(mode)
    out = np.empty(len(curve))
    for i in range(len(curve)):
        p = model.pvec(curve.parameters_at(i))
        out[i] = hopf.normal_form(f, curve.U[i], p).l1
    return out


def brackets(curve, model, mode: str) -> list[tuple[int, int]]:
    """Index pairs ``(i, i + 1)`` of consecutive curve points where ``l1`` changes sign."""
    l1 = lyapunov_along(curve, model, mode)
    s = np.sign(l1)
    return [(i, i + 1) for i in range(len(l1) - 1) if s[i] != 0 and s[i] != s[i + 1]]
