"""Line conventions and drawing helpers shared by the figures.

* stick-slip cycle: solid; unstable cycle: dashed; fixed point: dash-dot
  (Fig. 3 of the paper; the paper's later captions swap these, we do not);
* stable: thick dark blue; unstable: thin red;
* the non-smooth fold: a black diamond with a dotted vertical line.
"""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from contin import Branch  # noqa: E402

STABLE = "#1d4f91"
UNSTABLE = "#c8372d"
TRAJ = "#7a7a7a"
SURFACE = "#444444"
FOLD = "black"
LS = {"stick-slip": "-", "unstable": (0, (5, 2.5)), "fixed-point": (0, (6, 2, 1.5, 2))}
NAME = {"stick-slip": "stick-slip cycle", "unstable": "unstable cycle",
        "fixed-point": "fixed point"}
WIDTH = {True: 2.0, False: 1.3}
ORDER = ("stick-slip", "unstable", "fixed-point")

PARAM_LABEL = {
    "Omega2": r"table speed $\Omega_2$ (rad/s)",
    "k1": r"linear stiffness $k_1$ (N m/rad)",
    "k2": r"cubic stiffness $k_2$ (N m/rad$^3$)",
    "c1": r"damping $c_1$ (N m s/rad)",
    "J1": r"inertia $J_1$ (kg m$^2$)",
}
SYMBOL = {"Omega2": r"\Omega_2", "k1": "k_1", "k2": "k_2", "c1": "c_1", "J1": "J_1"}
UNIT = {"Omega2": "rad/s", "k1": "N m/rad", "k2": r"N m/rad$^3$", "c1": "N m s/rad",
        "J1": r"kg m$^2$"}


def twist_label(conv: str) -> str:
    if conv == "printed":
        return r"twist $\phi = \phi_1 - \phi_2$ (rad)"
    return r"twist $\psi = \phi_2 - \phi_1$ (rad)"


SPEED_LABEL = r"bit speed $\dot\phi_1$ (rad/s)"

plt.rcParams.update({
    "font.size": 10, "axes.titlesize": 10.5, "axes.labelsize": 10, "legend.fontsize": 8.5,
    "xtick.labelsize": 9, "ytick.labelsize": 9, "figure.dpi": 100, "savefig.dpi": 200,
    "axes.grid": True, "grid.alpha": 0.25, "grid.linewidth": 0.6, "lines.solid_capstyle": "butt",
})


def runs(mask: np.ndarray):
    """(start, stop) index ranges of the runs of equal values of ``mask``, each with its value;
    neighbouring runs share their boundary point so the line is continuous."""
    mask = np.asarray(mask, bool)
    if mask.size == 0:
        return []
    cut = np.flatnonzero(np.diff(mask.astype(int))) + 1
    starts = np.r_[0, cut]
    stops = np.r_[cut, mask.size]
    return [(int(a), int(min(b + 1, mask.size)), bool(mask[a])) for a, b in zip(starts, stops)]


def plot_branch(ax, b: Branch, names: tuple[str, ...], x: str | None = None, zorder: int = 3):
    """Draw summaries ``names`` (e.g. max and min) of branch ``b`` against its primary
    parameter, split into stable (thick blue) and unstable (thin red) runs."""
    xv = b.values(x)
    for name in names:
        y = b.summary(name)
        for a, c, st in runs(b.stable):
            ax.plot(xv[a:c], y[a:c], color=STABLE if st else UNSTABLE, lw=WIDTH[st],
                    ls=LS.get(b.object, "-"), zorder=zorder)


def mark_folds(ax, b: Branch, names: tuple[str, ...], annotate: str | None = None,
               text_xy=None):
    """Black diamonds at the branch's non-smooth fold(s), a dotted line, and a label."""
    for sp in b.special_points("fold"):
        for n in names:
            ax.plot([sp.value], [sp.summary[n]], "D", color=FOLD, ms=6, zorder=6, mfc="white",
                    mew=1.6)
        ax.axvline(sp.value, color=FOLD, lw=0.8, ls=":", zorder=1)
        if annotate:
            ax.annotate(annotate.format(value=sp.value), xy=(sp.value, sp.summary[names[0]]),
                        xytext=text_xy or (10, -28), textcoords="offset points", fontsize=8.5,
                        ha="left", va="top",
                        bbox=dict(boxstyle="round,pad=0.25", fc="white", ec="0.6", lw=0.6),
                        arrowprops=dict(arrowstyle="-", color="0.4", lw=0.6))


def legend_handles(objects=ORDER, fold: bool = True, stable_unstable: bool = True,
                   traj: bool = False, surface: bool = False, fp_marker: bool = False):
    """Legend entries for the line conventions."""
    h = []
    st = {"stick-slip": True, "unstable": False, "fixed-point": True}
    for o in objects:
        if o == "fixed-point" and fp_marker:
            h.append(Line2D([], [], color=STABLE, marker="o", ls="none", ms=6, label="fixed point (stable focus)"))
            continue
        s = st[o]
        word = "stable" if s else "unstable"
        # "unstable cycle (unstable)" says it twice: the state only where the name lacks it
        label = NAME[o] if word in NAME[o].split() else f"{NAME[o]} ({word})"
        h.append(Line2D([], [], color=STABLE if s else UNSTABLE, lw=WIDTH[s], ls=LS[o],
                        label=label))
    if fold:
        h.append(Line2D([], [], color=FOLD, marker="D", mfc="white", mew=1.6, ls="none", ms=6,
                        label="non-smooth fold"))
    if traj:
        h.append(Line2D([], [], color=TRAJ, lw=0.8, label="trajectories (simulated)"))
    if surface:
        h.append(Line2D([], [], color=SURFACE, lw=3.0, alpha=0.35, label=r"stick surface $\dot\phi_1 = 0$"))
    return h


def save(fig, out, name: str, formats=("png",)) -> list[str]:
    files = []
    for ext in formats:
        p = out / f"{name}.{ext}"
        fig.savefig(p, bbox_inches="tight")
        files.append(str(p))
    plt.close(fig)
    return files
