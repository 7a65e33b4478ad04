"""The figure pipeline of contin: the paper's Figs. 2-11, the basins of attraction,
the smooth-friction model's approach to the Coulomb fold (``smooth``), and the reproduction report.

Run from the repository root::

    python -m figures all                 # every figure and docs/reproduction.md
    python -m figures fig3 fig7 basins    # some of them
    python -m figures report              # only the report
    python -m figures all --quick --out /tmp/figs   # reduced resolution elsewhere

See ``python -m figures --help``.
"""
from __future__ import annotations

NAMES = ("fig2", "fig3", "fig4", "fig5", "fig6", "fig7", "fig8", "fig9", "fig10", "fig11", "basins", "smooth")

__all__ = ["NAMES"]
