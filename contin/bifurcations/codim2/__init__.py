"""Codimension-2 points met along curves of codimension-1 points (two free parameters).

A curve of a located point is its defining system (the object's residual plus the pinned
monitor, see each detector's ``defining_system``) continued in two parameters by
:func:`contin.curves.curve`; the object's other monitors stay active along it.  Their
zeros on a curve are codimension-2 points, named here by the curve they lie on and the
monitor that vanishes, and told apart by the point's eigenvalues or multipliers
(:func:`classify`):

=================  =======================  ========================  =========================
curve of           zero of                  codim-2 point             how
=================  =======================  ========================  =========================
hopf               det (fold)               bogdanov-takens           monitor; double zero eigenvalue
hopf               det (fold)               zero-hopf                 monitor; 0 and +-i omega (n >= 3)
fold               hopf                     bogdanov-takens           monitor; double zero eigenvalue
fold               hopf                     zero-hopf                 monitor; 0 and +-i omega (n >= 3)
hopf               l1                       bautin                    l1 along the curve, bracketed and
                                                                      refined on the curve (bautin.py)
cycle-fold         amplitude -> 0 (hopf)    bautin                    the curve's end where the cycle
                                                                      shrinks onto a Hopf point, refined
                                                                      on the Hopf curve (secant on l1)
cycle-fold         period-doubling          fold-flip                 monitor
period-doubling    cycle-fold               fold-flip                 monitor
cycle-fold         torus                    fold-torus                monitor; a complex pair on |mu| = 1
period-doubling    torus                    flip-torus                monitor; a complex pair on |mu| = 1
torus              angle = 2 pi / q         resonance-1:q (q = 3, 4)  the pair's angle along the curve,
                                                                      bracketed and refined on the curve
cycle-fold /       torus, double +1 / -1    resonance-1:1 / 1:2       monitor (a real pair with product 1)
period-doubling
=================  =======================  ========================  =========================

At a Bogdanov-Takens point ``f_x`` has a double zero eigenvalue: ``det f_x`` and the
bialternate determinant vanish together, and the Hopf curve ends there (it continues as
a curve of neutral saddles, where the Hopf monitor still vanishes).  On a fold curve the
Hopf monitor also vanishes where the other eigenvalues hold a real pair ``+-kappa`` (a
neutral saddle: no bifurcation), labelled ``neutral-saddle``.

:func:`relabel` gives the label of a zero met on a curve from the labels alone.
"""
from __future__ import annotations

import math

import numpy as np

#: (curve of, label of the monitor that vanishes on it) -> codimension-2 label
CODIM2 = {
    ("hopf", "fold"): "bogdanov-takens",
    ("fold", "hopf"): "bogdanov-takens",
    ("hopf", "l1"): "bautin",
    ("cycle-fold", "hopf"): "bautin",
    ("cycle-fold", "period-doubling"): "fold-flip",
    ("period-doubling", "cycle-fold"): "fold-flip",
    ("cycle-fold", "torus"): "fold-torus",
    ("period-doubling", "torus"): "flip-torus",
}

#: every codimension-2 label (a point with one of them has no curve in two parameters)
LABELS = frozenset(CODIM2.values()) | {"zero-hopf"} | {f"resonance-1:{q}" for q in (1, 2, 3, 4)}

#: a multiplier pair counts as the double +1 / -1 of a strong resonance within this
RESONANT = 1e-6
#: an eigenvalue counts as zero below this (relative to the largest eigenvalue, or 1)
ZERO = 1e-6


def relabel(curve_of: str, label: str) -> str:
    """Label of the zero of monitor ``label`` met on the curve of ``curve_of`` points
    (unchanged where it is not a codimension-2 point of that curve)."""
    return CODIM2.get((curve_of, label), label)


def classify_equilibrium(curve_of: str, label: str, fx: np.ndarray) -> dict:
    """The codimension-2 point at a zero of monitor ``label`` (``fold`` or ``hopf``) on the
    curve of ``curve_of`` points of an equilibrium with Jacobian ``fx``: ``{"label": ...,
    "eigenvalues": ..., ...}``; empty where the zero is not on such a curve."""
    if (curve_of, label) not in (("hopf", "fold"), ("fold", "hopf")):
        return {}
    ev = np.linalg.eigvals(np.asarray(fx, float))
    scale = max(1.0, float(np.max(np.abs(ev), initial=0.0)))
    small = np.abs(ev) <= ZERO * scale
    out = {"eigenvalues": ev}
    if np.count_nonzero(small) >= 2:
        out.update(label="bogdanov-takens",
                   message="Bogdanov-Takens point (double zero eigenvalue): the Hopf curve "
                           "meets the fold curve and ends (beyond it: neutral saddles)")
        return out
    rest = ev[~small] if np.any(small) else ev
    if not np.any(small):
        # the fold is the pinned condition (curve of folds) or the zero is a real
        # eigenvalue crossing 0 on a Hopf curve: the smallest eigenvalue is the zero one
        k = int(np.argmin(np.abs(ev)))
        rest = np.delete(ev, k)
    i, j = np.triu_indices(len(rest), 1)
    if len(i):
        k = int(np.argmin(np.abs(rest[i] + rest[j])))
        a, b = rest[i[k]], rest[j[k]]
        prod = float((a * b).real)
        if prod > 0:
            om = math.sqrt(prod)
            out.update(label="zero-hopf", frequency=om,
                       message=f"zero-Hopf (fold-Hopf) point: a zero eigenvalue and +-i {om:.6g}")
            return out
        out.update(label="neutral-saddle",
                   message="zero eigenvalue with a real pair +-kappa (a neutral saddle on the "
                           "fold curve: no bifurcation)")
        return out
    return out


def classify_cycle(curve_of: str, label: str, multipliers: np.ndarray) -> dict:
    """The codimension-2 point at a zero of cycle monitor ``label`` on the curve of
    ``curve_of`` points, from the non-trivial multipliers."""
    name = CODIM2.get((curve_of, label))
    if name is None:
        return {}
    mu = np.asarray(multipliers, complex)
    out = {"label": name, "multipliers": mu}
    if label == "torus":
        cplx = mu[np.abs(mu.imag) > 1e-9]
        if len(cplx) == 0:
            # a real pair with product 1: a double +1 or -1 is a strong resonance, a pair
            # (kappa, 1/kappa) a neutral saddle cycle (no bifurcation)
            i, j = np.triu_indices(len(mu), 1)
            if not len(i):
                return {}
            k = int(np.argmin(np.abs(mu[i] * mu[j] - 1)))
            a, b = mu[i[k]].real, mu[j[k]].real
            for q, one in (("1:1", 1.0), ("1:2", -1.0)):
                if abs(a - one) <= RESONANT and abs(b - one) <= RESONANT:
                    out.update(label=f"resonance-{q}",
                               message=f"strong resonance {q} (a double multiplier {one:+g})")
                    return out
            return {}
        z = cplx[np.argmin(np.abs(np.abs(cplx) - 1))]
        out["angle"] = abs(math.atan2(z.imag, z.real))
    out["message"] = f"{name} point on the {curve_of} curve"
    return out

