"""Codimension-2 points met along curves of codimension-1 points (two free parameters).

A curve of a located point is its defining system (the object's residual plus the pinned
monitor, see each detector's ``defining_system``) continued in two parameters; the
object's other monitors stay active along it.  Their zeros on a curve are codimension-2
points, named here by the curve they lie on and the monitor that vanishes:

================  ==============  ======================  =========================
curve of          monitor         codim-2 point           wired
================  ==============  ======================  =========================
hopf              det (fold)      bogdanov-takens         yes (monitor active)
fold              hopf            bogdanov-takens         yes (monitor active)
hopf              l1              bautin (generalised     bracketed: l1 at the
                                  Hopf)                   curve's points (bautin.py)
fold              a (quadratic)   cusp                    no
cycle-fold        period-doubling fold-flip               no (cycle monitors)
period-doubling   cycle-fold      fold-flip               no
================  ==============  ======================  =========================

At a Bogdanov-Takens point ``f_x`` has a double zero eigenvalue: ``det f_x`` and the
bialternate determinant vanish together, and the Hopf curve ends there (it continues as
a curve of neutral saddles, where the Hopf monitor still vanishes).

:func:`relabel` gives the label of a zero met on a curve.  The engine's ``curve``
(``fold_curve`` today) labels such zeros with the monitor's own label; the lead's
front door should call :func:`relabel` (see docs/bifurcations.md).
"""
from __future__ import annotations

#: (curve of, label of the monitor that vanishes on it) -> codimension-2 label
CODIM2 = {
    ("hopf", "fold"): "bogdanov-takens",
    ("fold", "hopf"): "bogdanov-takens",
    ("cycle-fold", "period-doubling"): "fold-flip",
    ("period-doubling", "cycle-fold"): "fold-flip",
}


def relabel(curve_of: str, label: str) -> str:
    """Label of the zero of monitor ``label`` met on the curve of ``curve_of`` points
    (unchanged where it is not a codimension-2 point of that curve)."""
    return CODIM2.get((curve_of, label), label)
