"""One function per figure of the paper (Figs. 2-11) plus the basins of attraction.

Every function takes a :class:`Context` and returns the files it wrote.  The
numbers come from :mod:`figures.data` (contin's public API, memoised on disk).
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import ListedColormap
from matplotlib.patches import Patch
from matplotlib.ticker import MultipleLocator

from contin import Branch, regions
from contin.models import drillstring

from . import data
from .smooth import smooth_figure
from .style import (FOLD, LS, PARAM_LABEL, SPEED_LABEL, STABLE, SURFACE, SYMBOL, TRAJ,
                    UNSTABLE, WIDTH, legend_handles, mark_folds, plot_branch, save, twist_label)

#: the paper's values, used to pick the table speed of Figs. 4b and 5 (see docs/reproduction.md)
PAPER = {"Omega2": 5.227, "c1": 42.48, "k1": 510.84, "J1": 380.0}


@dataclasses.dataclass
class Context:
    out: Path
    quick: bool = False
    formats: tuple[str, ...] = ("png",)


def _branches(res: dict) -> dict[str, list[Branch]]:
    return {k: [Branch.from_dict(v) for v in pieces] for k, pieces in res["branches"].items()}


def _bif(ax, bs: dict[str, list[Branch]], obs: str, fold_text: str | None = None, text_xy=None):
    """Max and min of observable ``obs`` of every branch piece; the fold marked."""
    names = (f"{obs}_max", f"{obs}_min")
    for o in ("fixed-point", "unstable", "stick-slip"):
        for b in bs.get(o, []):
            plot_branch(ax, b, names if o != "fixed-point" else (f"{obs}_max",))
    for b in bs.get("stick-slip", []):
        mark_folds(ax, b, (f"{obs}_max",), fold_text, text_xy)


def _folds(bs: dict[str, list[Branch]]) -> list:
    return [sp for b in bs.get("stick-slip", []) for sp in b.special_points("fold")]


def _bottom_legend(fig, handles, ncol=None):
    fig.legend(handles=handles, loc="outside lower center", ncol=ncol or min(len(handles), 4),
               frameon=False, fontsize=8.5)


def _panel_title(ax, letter: str, text: str):
    ax.set_title(f"({letter}) {text}", loc="left")


def omega_k1() -> float:
    """Table speed at which the fold in k1 lies at the paper's k1* = 510.84 N m."""
    return data.fold("printed", "Omega2", k1=PAPER["k1"])["value"]


# ------------------------------------------------------------------ the data of each figure
# (figures.report calls the same functions, so both share the cached results)
def omega_branches(ctx: Context, conv: str = "printed", k2: float = 0.0) -> dict:
    """Figs. 3 and 7: all objects in Omega2 over [1, 7]."""
    extra = {"k2": k2} if k2 else {}
    return _branches(data.follow(conv, "Omega2", 1.0, 7.0, quick=ctx.quick, **extra))


def k1_branches(ctx: Context, om: float) -> dict:
    """Fig. 4: all objects in k1 over [100, 1500]."""
    return _branches(data.follow("printed", "k1", 100.0, 1500.0, quick=ctx.quick, Omega2=om))


def fig6_curve(ctx: Context, p: str) -> dict:
    """Fig. 6: the fold in p (c1 or k1) traced over J1."""
    lo = 100.0 if ctx.quick else 1.0
    return data.fold_curve("printed", p, "J1", (lo, 2000.0), quick=ctx.quick, max_steps=192)


def fig11_range(ctx: Context, conv: str) -> tuple[float, float]:
    """k2 range of Fig. 11 (as Fig. 8's low ends: see K2_RANGE)."""
    return (-0.5, 1.5) if ctx.quick else (K2_RANGE[conv][0], 2.0)


def fig11_curve(ctx: Context, conv: str) -> dict:
    """Fig. 11: the fold in Omega2 traced over k2."""
    return data.fold_curve(conv, "Omega2", "k2", fig11_range(ctx, conv), quick=ctx.quick)


def k2_branches(ctx: Context, conv: str, om: float) -> dict:
    """Fig. 8: all objects in k2 at table speed om."""
    lo, hi = K2_RANGE[conv]
    return _branches(data.follow(conv, "k2", lo, hi, quick=ctx.quick, Omega2=om))


def basin_data(ctx: Context, om: float) -> dict:
    """The basins figure: a (twist, bit speed) grid at table speed om."""
    n = 60 if ctx.quick else 200
    return data.basin_map("printed", (1.5, 14.0), (0.0, 12.5), n, 80.0, 0.04, Omega2=om)


# ======================================================================== Fig. 2
def fig2(ctx: Context) -> list[str]:
    """Potential and spring torque for linear, hardening and softening springs."""
    k1 = 473.0
    phi = np.linspace(-12, 12, 481)
    fig, axs = plt.subplots(1, 2, figsize=(8.2, 3.4), layout="constrained")
    styles = [(0.0, "-", "linear, $k_2 = 0$"), (0.9, (0, (5, 2.5)), "hardening, $k_2 = 0.9$ N m/rad$^3$"),
              (-0.2, (0, (6, 2, 1.5, 2)), "softening, $k_2 = -0.2$ N m/rad$^3$")]
    for k2, ls, lab in styles:
        T = drillstring.spring_torque(phi, k1, k2)
        V = k1 * phi ** 2 / 2 + k2 * phi ** 4 / 4
        axs[0].plot(phi, V / 1e3, ls=ls, color="k", lw=1.6, label=lab)
        axs[1].plot(phi, T / 1e3, ls=ls, color="k", lw=1.6, label=lab)
    for tb, name in ((2.0, r"$T_{b,s}$ = 2000 N m (printed)"), (4.0, r"$T_{b,d}$ = 4000 N m (printed)")):
        axs[1].axhline(tb, color="0.55", lw=0.8, ls=":")
        axs[1].text(-11.5, tb + 0.15, name, fontsize=7.5, color="0.35")
    axs[0].set_ylabel(r"elastic potential $V$ (kJ)")
    axs[1].set_ylabel(r"elastic torque $T$ (kN m)")
    for ax in axs:
        ax.set_xlabel(r"twist $\phi$ (rad)")
        ax.set_xlim(phi[0], phi[-1])
    _panel_title(axs[0], "a", r"$V = k_1\phi^2/2 + k_2\phi^4/4$, $k_1$ = 473 N m/rad")
    _panel_title(axs[1], "b", r"$T = k_1\phi + k_2\phi^3$")
    axs[0].legend(loc="upper center")
    return save(fig, ctx.out, "fig2", ctx.formats)


# ======================================================================== Fig. 3
def fig3(ctx: Context) -> list[str]:
    """Bifurcation diagram in the table speed, base parameters."""
    bs = omega_branches(ctx)
    fig, axs = plt.subplots(1, 2, figsize=(8.6, 3.9), layout="constrained")
    _bif(axs[0], bs, "bit_speed", r"non-smooth fold" "\n" r"$\Omega_2^*$ = {value:.4f} rad/s", (12, -14))
    _bif(axs[1], bs, "twist")
    axs[0].set_ylabel(SPEED_LABEL + "\nmax and min over the orbit")
    axs[1].set_ylabel(twist_label("printed") + "\nmax and min over the orbit")
    for ax in axs:
        ax.set_xlabel(PARAM_LABEL["Omega2"])
        ax.set_xlim(1, 7)
    _panel_title(axs[0], "a", "bit speed")
    _panel_title(axs[1], "b", "twist")
    _bottom_legend(fig, legend_handles())
    fig.suptitle(r"Fig. 3 - bifurcation diagram in $\Omega_2$ ($J_1$ = 374, $c_1$ = 42, "
                 r"$k_1$ = 473, $k_2$ = 0; printed convention)", fontsize=10)
    return save(fig, ctx.out, "fig3", ctx.formats)


# ======================================================================== Fig. 4
def fig4(ctx: Context) -> list[str]:
    """Bit-speed bifurcation diagram in the linear stiffness k1."""
    om_k = omega_k1()
    fig, axs = plt.subplots(1, 2, figsize=(8.6, 3.9), layout="constrained", sharey=True)
    for ax, om, L in zip(axs, (4.6, om_k), "ab"):
        bs = k1_branches(ctx, om)
        _bif(ax, bs, "bit_speed", r"fold $k_1^*$ = {value:.2f} N m/rad", (36, -44))
        for k1 in (405.0, 600.0):
            ax.axvline(k1, color="0.5", lw=0.8, ls=(0, (1, 2)))
            ax.text(k1, 0.97, f" {k1:g}", transform=ax.get_xaxis_transform(), fontsize=7.5,
                    color="0.35", va="top")
        ax.set_xlabel(PARAM_LABEL["k1"])
        ax.set_xlim(100, 1500)
        note = "base value" if om == 4.6 else r"where $k_1^*$ = 510.84 N m as in the paper"
        _panel_title(ax, L, rf"$\Omega_2$ = {om:.4f} rad/s, {note}")
    axs[0].set_ylabel(SPEED_LABEL + "\nmax and min over the orbit")
    _bottom_legend(fig, legend_handles())
    fig.suptitle(r"Fig. 4 - bit speed vs $k_1$ (dotted: $k_1$ = 405 and 600 N m of Fig. 5; "
                 r"$J_1$ = 374, $c_1$ = 42, $k_2$ = 0; printed)", fontsize=10)
    return save(fig, ctx.out, "fig4", ctx.formats)


# ======================================================================== phase portraits
def _starts(orb: dict) -> list[tuple[float, float]]:
    """Initial states for the trajectories of a phase portrait: just inside and just
    outside the unstable cycle (on the vertical through the fixed point), and outside the
    stick-slip cycle; without cycles, one state above and one below the fixed point."""
    fp = orb["orbits"]["fixed-point"]["segments"][0][2][:, 0]
    starts = []
    if "unstable" in orb["orbits"]:
        X = orb["orbits"]["unstable"]["segments"][0][2]
        # the upper crossing of the arc with the vertical through the fixed point
        s = np.sign(X[0] - fp[0])
        k = np.flatnonzero((s[:-1] != s[1:]) & (X[1, :-1] > fp[1]))
        if k.size:
            i = k[0]
            a = (fp[0] - X[0, i]) / (X[0, i + 1] - X[0, i])
            wu = X[1, i] + a * (X[1, i + 1] - X[1, i])
            starts += [(fp[0], fp[1] + 0.85 * (wu - fp[1])), (fp[0], fp[1] + 1.1 * (wu - fp[1]))]
    if "stick-slip" in orb["orbits"]:
        wmax = orb["orbits"]["stick-slip"]["summary"]["bit_speed_max"]
        starts.append((fp[0], 1.12 * wmax))
    if not starts:
        starts = [(fp[0], 2.1 * fp[1]), (fp[0], 0.25 * fp[1])]
    return starts


def _phase(ax, conv: str, orb: dict, trajs: list, t_show: float = 30.0):
    """A phase portrait: trajectories, the stick surface, the cycles and the fixed point."""
    o = orb["orbits"]
    for segs in trajs:
        for mode, t, x in segs:
            keep = t <= t_show
            if keep.sum() > 1:
                ax.plot(x[0, keep], x[1, keep], color=TRAJ, lw=0.7, zorder=2)
        ax.plot([segs[0][2][0, 0]], [segs[0][2][1, 0]], "o", color=TRAJ, ms=3.5, zorder=3)
    if "stick-slip" in o:
        for mode, t, X in o["stick-slip"]["segments"]:
            ax.plot(X[0], X[1], color=STABLE, lw=WIDTH[True], ls=LS["stick-slip"], zorder=4)
    if "unstable" in o:
        X = o["unstable"]["segments"][0][2]
        ax.plot(X[0], X[1], color=UNSTABLE, lw=WIDTH[False] + 0.2, ls=LS["unstable"], zorder=5)
        ax.plot(X[0, [0, -1]], X[1, [0, -1]], "o", color=UNSTABLE, ms=3.5, zorder=5)
    fp = o["fixed-point"]["segments"][0][2][:, 0]
    st = o["fixed-point"]["stable"]
    ax.plot([fp[0]], [fp[1]], "o", color=STABLE if st else UNSTABLE, ms=6.5,
            mfc=STABLE if st else "white", zorder=6)
    ax.axhline(0.0, color=SURFACE, lw=3.0, alpha=0.35, zorder=1)
    ax.set_xlabel(twist_label(conv))


def _phase_limits(axs):
    x0 = min(ax.get_xlim()[0] for ax in axs)
    x1 = max(ax.get_xlim()[1] for ax in axs)
    y1 = max(ax.get_ylim()[1] for ax in axs)
    for ax in axs:
        ax.set_xlim(x0, x1)
        ax.set_ylim(-0.6, 1.12 * y1)


def _note(ax, text: str, loc: str = "lower right"):
    x, ha = (0.97, "right") if "right" in loc else (0.03, "left")
    y, va = (0.04, "bottom") if "lower" in loc else (0.97, "top")
    ax.text(x, y, text, transform=ax.transAxes, va=va, ha=ha, fontsize=8, zorder=10,
            bbox=dict(boxstyle="round,pad=0.3", fc="white", ec="0.6", lw=0.6, alpha=0.92))


def _absent_note(ax, orb: dict, extra: str = ""):
    if "stick-slip" not in orb["orbits"] and "unstable" not in orb["orbits"]:
        _note(ax, "only the fixed point: no stick-slip\ncycle, no unstable cycle" + extra, loc="upper right")


PHASE_LEGEND = dict(fold=False, traj=True, surface=True, fp_marker=True)


def fig5(ctx: Context) -> list[str]:
    """Phase planes at k1 = 405 and 600 N m."""
    om = omega_k1()
    fig, axs = plt.subplots(1, 2, figsize=(8.6, 4.2), layout="constrained", sharey=True)
    for ax, k1, L in zip(axs, (405.0, 600.0), "ab"):
        orb = data.orbits("printed", "k1", k1, Omega2=om)
        tr = data.trajectories("printed", tuple(_starts(orb)), 40.0, 0.01, k1=k1, Omega2=om)
        _phase(ax, "printed", orb, tr)
        _absent_note(ax, orb)
        _panel_title(ax, L, rf"$k_1$ = {k1:g} N m")
    _phase_limits(axs)
    axs[0].set_ylabel(SPEED_LABEL)
    _bottom_legend(fig, legend_handles(**PHASE_LEGEND), ncol=3)
    fig.suptitle(rf"Fig. 5 - phase planes at $\Omega_2$ = {om:.4f} rad/s (where $k_1^*$ = 510.84 N m); "
                 r"$J_1$ = 374, $c_1$ = 42, $k_2$ = 0; printed", fontsize=10)
    return save(fig, ctx.out, "fig5", ctx.formats)


def _portraits(ctx: Context, conv: str, om: float, number: int) -> list[str]:
    fig, axs = plt.subplots(1, 3, figsize=(11.0, 4.2), layout="constrained", sharey=True)
    for ax, k2, L in zip(axs, (-0.2, 0.0, 0.9), "abc"):
        orb = data.orbits(conv, "Omega2", om, k2=k2)
        tr = data.trajectories(conv, tuple(_starts(orb)), 40.0, 0.01, k2=k2, Omega2=om)
        _phase(ax, conv, orb, tr, t_show=30.0 if "stick-slip" in orb["orbits"] else 25.0)
        extra = "\n(the paper reports a stick-slip\ncycle here, Fig. 10c)" if (om == 6.0 and k2 == 0.9) else ""
        _absent_note(ax, orb, extra)
        f = data.fold(conv, "Omega2", k2=k2)["value"]
        _panel_title(ax, L, rf"$k_2$ = {k2:g} N m (fold at $\Omega_2^*$ = {f:.3f})")
    _phase_limits(axs)
    axs[0].set_ylabel(SPEED_LABEL)
    _bottom_legend(fig, legend_handles(**PHASE_LEGEND), ncol=5)
    fig.suptitle(rf"Fig. {number} - phase portraits at $\Omega_2$ = {om:g} rad/s ({conv} convention; "
                 r"$J_1$ = 374, $c_1$ = 42, $k_1$ = 473)", fontsize=10)
    return save(fig, ctx.out, f"fig{number}" + ("" if conv == "printed" else "_physical"), ctx.formats)


def fig9(ctx: Context) -> list[str]:
    """Phase portraits at Omega2 = 4 for k2 = -0.2, 0, 0.9 (both conventions)."""
    return _portraits(ctx, "printed", 4.0, 9) + _portraits(ctx, "physical", 4.0, 9)


def fig10(ctx: Context) -> list[str]:
    """Phase portraits at Omega2 = 6 for k2 = -0.2, 0, 0.9 (both conventions)."""
    return _portraits(ctx, "printed", 6.0, 10) + _portraits(ctx, "physical", 6.0, 10)


# ======================================================================== Fig. 6 and 11: regions
REGION_CMAP = ListedColormap(["#d0d0d0", "#b9a3d6", "#bfe3b0"])   # unknown, no stick-slip, stick-slip


def _region(ax, curve: Branch, a_grid, b_grid, model):
    """Shade the plane by regions.classify and draw the fold curve on top (the curve comes
    from the figure cache: its crossings are solved with ``model``'s equations)."""
    A, B = np.meshgrid(a_grid, b_grid)
    cls = regions.classify(curve, A, B, model=model)   # 1 inside (cycle exists), 0 outside, -1 unknown
    ax.pcolormesh(A, B, cls + 1, cmap=REGION_CMAP, vmin=0, vmax=2, shading="auto", rasterized=True)
    ax.plot(curve.values(curve.free[0]), curve.values(curve.free[1]), color="k", lw=1.8)
    return cls


def _region_legend(unknown: bool):
    h = [Patch(color=REGION_CMAP(2), label="stick-slip cycle exists (coexists with the fixed point)"),
         Patch(color=REGION_CMAP(1), label="no stick-slip (only the fixed point)"),
         plt.Line2D([], [], color="k", lw=1.8, label="non-smooth fold (continuation.fold_curve)")]
    if unknown:
        h.append(Patch(color=REGION_CMAP(0), label="not covered by the traced curve"))
    return h


def fig6(ctx: Context) -> list[str]:
    """Parameter planes (J1, c1) and (J1, k1) at Omega2 = 4.6."""
    lo = 100.0 if ctx.quick else 1.0
    fig, axs = plt.subplots(1, 2, figsize=(8.6, 4.3), layout="constrained")
    J = np.linspace(lo, 2000.0, 300 if not ctx.quick else 80)
    unknown = False
    folds = {p: data.fold("printed", p)["value"] for p in ("c1", "k1", "J1")}
    for ax, p, top, L in zip(axs, ("c1", "k1"), (80.0, 2500.0), "ab"):
        res = fig6_curve(ctx, p)
        curve = Branch.from_dict(res["curve"])
        grid = np.linspace(top / 400, top, 300 if not ctx.quick else 80)
        cls = _region(ax, curve, J, grid, data.model("printed"))
        unknown |= bool((cls < 0).any())
        base = 42.0 if p == "c1" else 473.0
        ax.plot([374.0], [base], "k*", ms=10, zorder=5)
        ax.annotate("base", (374.0, base), xytext=(7, -12), textcoords="offset points", fontsize=8)
        ax.plot([374.0], [folds[p]], "D", color=FOLD, mfc="white", mew=1.4, ms=5.5, zorder=5)
        ax.annotate(rf"${SYMBOL[p]}^*$ = {folds[p]:.2f}", (374.0, folds[p]), xytext=(7, 4),
                    textcoords="offset points", fontsize=8)
        ax.plot([folds["J1"]], [base], "D", color=FOLD, mfc="white", mew=1.4, ms=5.5, zorder=5)
        ax.annotate(rf"$J_1^*$ = {folds['J1']:.1f}", (folds["J1"], base), xytext=(6, 5),
                    textcoords="offset points", fontsize=8)
        _note(ax, rf"paper: ${SYMBOL[p]}^* \approx$ {PAPER[p]:g}" "\n"
                  rf"model at $J_1$ = 374: ${SYMBOL[p]}^*$ = {folds[p]:.2f}", loc="upper right")
        ax.set_xlim(0, 2000)
        ax.set_ylim(0, top)
        ax.set_xlabel(PARAM_LABEL["J1"])
        ax.set_ylabel(PARAM_LABEL[p])
        jmin = curve.values("J1").min()
        _panel_title(ax, L, rf"$({SYMBOL[p]}, J_1)$, curve traced for $J_1$ in [{jmin:.3g}, 2000]")
    h = _region_legend(unknown) + [plt.Line2D([], [], color=FOLD, marker="D", mfc="white", mew=1.4,
                                              ls="none", ms=5.5, label="fold through the base point (locate_fold)")]
    _bottom_legend(fig, h, ncol=3)
    fig.suptitle(r"Fig. 6 - where the stick-slip cycle exists ($\Omega_2$ = 4.6 rad/s, $k_2$ = 0; "
                 r"printed = physical here)", fontsize=10)
    return save(fig, ctx.out, "fig6", ctx.formats)


def fig11(ctx: Context) -> list[str]:
    """The fold in the (k2, Omega2) plane, both conventions."""
    fig, axs = plt.subplots(1, 2, figsize=(8.6, 4.3), layout="constrained", sharey=True)
    Om = np.linspace(3.5, 7.0, 300 if not ctx.quick else 80)
    unknown = False
    for ax, conv, L in zip(axs, ("printed", "physical"), "ab"):
        lo, hi = fig11_range(ctx, conv)
        K = np.linspace(lo, hi, 300 if not ctx.quick else 80)
        res = fig11_curve(ctx, conv)
        curve = Branch.from_dict(res["curve"])
        cls = _region(ax, curve, K, Om, data.model(conv))
        unknown |= bool((cls < 0).any())
        ax.text(0.5, 0.93, "no stick-slip", transform=ax.transAxes, ha="center", va="top",
                fontsize=10, fontweight="bold", color="#4b2d7f")
        ax.text(0.5, 0.06, "stick-slip cycle exists (with the fixed point)", transform=ax.transAxes,
                ha="center", fontsize=8.5, color="#2d6b1f")
        for om in (4.0, 6.0):
            ax.axhline(om, color="0.3", lw=0.7, ls=":")
        for k2 in (-0.2, 0.0, 0.9):
            f = data.fold(conv, "Omega2", k2=k2)["value"]
            ax.plot([k2], [f], "D", color=FOLD, mfc="white", mew=1.4, ms=5, zorder=5)
            # label on the side away from the curve: above-left where it rises, else above-right
            slope = np.interp(k2 + 0.05, curve.values("k2"), curve.values("Omega2")) - f
            left = k2 < 0 and slope > 0.005
            ax.annotate(f"{f:.3f}", (k2, f), xytext=(-3, 7) if left else (3, 7), ha="right" if left else "left",
                        textcoords="offset points", fontsize=7.5)
        ax.plot([0.9], [6.0], "X", color="#b8860b", ms=8, zorder=6)
        ax.annotate("paper: stick-slip\nat $k_2$ = 0.9, $\\Omega_2$ = 6", (0.9, 6.0), xytext=(8, 4),
                    textcoords="offset points", fontsize=7.5, color="#8a6508")
        ax.set_xlabel(PARAM_LABEL["k2"])
        ax.set_xlim(lo, hi)
        ax.set_ylim(Om[0], Om[-1])
        _panel_title(ax, L, f"{conv} convention")
    axs[0].set_ylabel(PARAM_LABEL["Omega2"])
    _bottom_legend(fig, _region_legend(unknown), ncol=2)
    fig.suptitle(r"Fig. 11 - non-smooth fold in $(k_2, \Omega_2)$ (dotted: $\Omega_2$ = 4 and 6 of "
                 r"Figs. 8-10; diamonds: folds at $k_2$ = -0.2, 0, 0.9)", fontsize=10)
    return save(fig, ctx.out, "fig11", ctx.formats)


# ======================================================================== Figs. 7 and 8
def _zoom(ins, bs: dict, ref: dict, x0: float, x1: float, k2: float):
    """The fold neighbourhood, with the k2 = 0 branches in grey for reference."""
    for o in ("unstable", "stick-slip"):
        for b in ref.get(o, []):
            ins.plot(b.values(), b.summary("bit_speed_max"), color="0.62", lw=1.2, ls=LS[o])
        for b in bs.get(o, []):
            plot_branch(ins, b, ("bit_speed_max",))
    f_ref = [sp.value for sp in _folds(ref)]
    f_k2 = [sp.value for sp in _folds(bs)]
    k2_right = bool(f_ref and f_k2 and f_k2[0] > f_ref[0])
    below_right = dict(xytext=(7, -26), ha="left")
    above_left = dict(xytext=(-8, 8), ha="right")
    for sp in _folds(ref):
        ins.plot([sp.value], [sp.summary["bit_speed_max"]], "D", color="0.55", mfc="white", ms=5, mew=1.3)
        ins.annotate(f"$k_2$ = 0\n{sp.value:.4f}", (sp.value, sp.summary["bit_speed_max"]),
                     textcoords="offset points", fontsize=7.5, color="0.4",
                     **(above_left if k2_right else below_right))
    for sp in _folds(bs):
        ins.plot([sp.value], [sp.summary["bit_speed_max"]], "D", color=FOLD, mfc="white", ms=6, mew=1.6)
        ins.annotate(f"$k_2$ = {k2:g}\n{sp.value:.4f}", (sp.value, sp.summary["bit_speed_max"]),
                     textcoords="offset points", fontsize=7.5,
                     **(below_right if k2_right else above_left))
    ins.set_xlim(x0, x1)
    ys = [sp.summary["bit_speed_max"] for sp in _folds(bs) + _folds(ref)]
    if ys:
        ins.set_ylim(min(ys) - 0.8, max(ys) + 0.3)


def _fig7(ctx: Context, conv: str) -> list[str]:
    f0 = data.fold(conv, "Omega2")["value"]
    ref = omega_branches(ctx, conv)
    fig, axs = plt.subplots(2, 3, figsize=(11.5, 6.6), layout="constrained",
                            gridspec_kw=dict(width_ratios=[1, 1, 0.8]))
    for row, k2, L in zip(axs, (-0.2, 0.9), ("abc", "def")):
        bs = omega_branches(ctx, conv, k2)
        _bif(row[0], bs, "bit_speed")
        _bif(row[1], bs, "twist")
        folds = [sp.value for sp in _folds(bs)]
        lo_, hi_ = min(folds + [f0]), max(folds + [f0])
        pad = max(0.06, 0.6 * (hi_ - lo_))
        _zoom(row[2], bs, ref, lo_ - 2 * pad, hi_ + pad, k2)
        for ax in row[:2]:
            ax.set_xlim(1, 7)
            ax.set_xlabel(PARAM_LABEL["Omega2"])
        row[2].set_xlabel(PARAM_LABEL["Omega2"])
        kind = "softening" if k2 < 0 else "hardening"
        _panel_title(row[0], L[0], rf"$k_2$ = {k2:g} N m/rad$^3$ ({kind}): bit speed")
        _panel_title(row[1], L[1], rf"$k_2$ = {k2:g} N m/rad$^3$: twist")
        _panel_title(row[2], L[2], r"near the fold (grey: $k_2$ = 0)")
        row[0].set_ylabel(SPEED_LABEL)
        row[2].set_ylabel("max " + SPEED_LABEL)
        row[1].set_ylabel(twist_label(conv))
    h = legend_handles() + [plt.Line2D([], [], color="0.62", lw=1.2, label="$k_2$ = 0 (reference)")]
    _bottom_legend(fig, h, ncol=5)
    fig.suptitle(rf"Fig. 7 - bifurcation diagrams in $\Omega_2$ with cubic stiffness ({conv} convention; "
                 rf"$J_1$ = 374, $c_1$ = 42, $k_1$ = 473)", fontsize=10)
    return save(fig, ctx.out, "fig7" + ("" if conv == "printed" else "_physical"), ctx.formats)


def fig7(ctx: Context) -> list[str]:
    """Bifurcation diagrams in Omega2 for k2 = -0.2 and 0.9 (both conventions)."""
    return _fig7(ctx, "printed") + _fig7(ctx, "physical")


#: k2 ranges of Fig. 8.  Printed: below k2 = -0.757 the spring softens so much that the slip arc
#: from the release point passes the saddle of the slip field and runs away (the stick-slip
#: cycle ends in that saddle at k2 = -0.757 for Omega2 = 4).  Physical: down to -0.95, so
#: that the fold in k2 at Omega2 = 6 (about -0.8) is inside; release ceases at k2 = -0.98.
K2_RANGE = {"printed": (-0.75, 1.5), "physical": (-0.95, 1.5)}


#: the branches each row of Fig. 8 draws (by convention), for its legend
FIG8_BRANCHES: dict[str, list] = {}


def _fig8(ctx: Context, conv: str) -> list[str]:
    lo, hi = K2_RANGE[conv]
    fig, axs = plt.subplots(2, 2, figsize=(8.6, 6.8), layout="constrained", sharex=True)
    FIG8_BRANCHES[conv] = []
    for row, om, L in zip(axs, (4.0, 6.0), ("ab", "cd")):
        bs = k2_branches(ctx, conv, om)
        FIG8_BRANCHES[conv].append([b for bl in bs.values() for b in bl])
        _bif(row[0], bs, "bit_speed", r"fold $k_2^*$ = {value:.4f}", (10, -26))
        _bif(row[1], bs, "twist")
        for ax in row:
            ax.set_xlim(lo, hi)
            for k2 in (-0.2, 0.9):
                ax.axvline(k2, color="0.6", lw=0.7, ls=(0, (1, 2)))
        for b in bs.get("stick-slip", []):
            v = b.values()[-1]
            if "equilibrium" in b.stop_reason and lo < v < hi:
                row[0].annotate(f"cycle ends at $k_2$ = {v:.3f}:\nits slip arc reaches the\nsaddle "
                                "of the softening spring", (v, b.summary("bit_speed_max")[-1]),
                                xytext=(18, -64), textcoords="offset points", fontsize=7.5,
                                arrowprops=dict(arrowstyle="-", color="0.4", lw=0.6),
                                bbox=dict(boxstyle="round,pad=0.25", fc="white", ec="0.6", lw=0.6))
        if "stick-slip" not in bs and "unstable" not in bs:
            _note(row[0], "no stick-slip cycle and no unstable cycle\n"
                          rf"for any $k_2$ in [{lo:g}, {hi:g}] at $\Omega_2$ = {om:g}", loc="lower right")
        _panel_title(row[0], L[0], rf"$\Omega_2$ = {om:g} rad/s: bit speed")
        _panel_title(row[1], L[1], rf"$\Omega_2$ = {om:g} rad/s: twist")
        row[0].set_ylabel(SPEED_LABEL)
        row[1].set_ylabel(twist_label(conv))
    for col in (0, 1):
        y0 = min(axs[r, col].get_ylim()[0] for r in (0, 1))
        y1 = max(axs[r, col].get_ylim()[1] for r in (0, 1))
        for r in (0, 1):
            axs[r, col].set_ylim(y0, y1)
    for ax in axs[1]:
        ax.set_xlabel(PARAM_LABEL["k2"])
        ax.xaxis.set_major_locator(MultipleLocator(0.5))     # labels that do not overlap
    # the fold marker in the legend only where a panel shows one
    drawn = any(b.special_points("fold") for r in (0, 1) for b in FIG8_BRANCHES[conv][r])
    _bottom_legend(fig, legend_handles(fold=drawn))
    fig.suptitle(rf"Fig. 8 - bifurcation diagrams in $k_2$ ({conv} convention; dotted: $k_2$ = -0.2, 0.9)",
                 fontsize=10)
    return save(fig, ctx.out, "fig8" + ("" if conv == "printed" else "_physical"), ctx.formats)


def fig8(ctx: Context) -> list[str]:
    """Bifurcation diagrams in k2 at Omega2 = 4 and 6 (both conventions)."""
    return _fig8(ctx, "printed") + _fig8(ctx, "physical")


# ======================================================================== basins
BASIN_CMAP = ListedColormap(["#e6e6e6", "#cfe0f5", "#f7d9b9"])   # undecided, fixed point, stick-slip
BASIN_OMEGA = (4.6, 5.1)


def basins_figure(ctx: Context) -> list[str]:
    """Basins of attraction (fixed point vs stick-slip cycle) with the cycles on top."""
    n = 60 if ctx.quick else 200
    fig, axs = plt.subplots(1, 2, figsize=(9.4, 4.5), layout="constrained", sharey=True)
    undecided = 0
    for ax, om, L in zip(axs, BASIN_OMEGA, "ab"):
        res = basin_data(ctx, om)
        lab = res["labels"]
        img = np.where(lab == res["names"].index("fixed point"), 1,
                       np.where(lab == res["names"].index("stick-slip cycle"), 2, 0))
        undecided += int((img == 0).sum())
        ax.imshow(img, origin="lower", extent=res["extent"], cmap=BASIN_CMAP, vmin=0, vmax=2,
                  aspect="auto", interpolation="nearest", zorder=0)
        _phase(ax, "printed", res["orbits"], [])
        ax.set_xlim(res["extent"][0], res["extent"][1])
        ax.set_ylim(-0.4, res["extent"][3])
        fpf = float(np.mean(lab == res["names"].index("fixed point")))
        _panel_title(ax, L, rf"$\Omega_2$ = {om:g} rad/s: fixed-point basin {100 * fpf:.1f}% of the grid")
    axs[0].set_ylabel(SPEED_LABEL)
    h = [Patch(color=BASIN_CMAP(1), label="basin of the fixed point"),
         Patch(color=BASIN_CMAP(2), label="basin of the stick-slip cycle")]
    if undecided:
        h.append(Patch(color=BASIN_CMAP(0), label="undecided within 80 s"))
    h += legend_handles(fold=False, surface=True, fp_marker=True)
    _bottom_legend(fig, h, ncol=3)
    fig.suptitle(rf"Basins of attraction on a {n}$\times${n} grid of initial states in slip "
                 r"(contin.basins; $J_1$ = 374, $c_1$ = 42, $k_1$ = 473, $k_2$ = 0, printed)", fontsize=10)
    return save(fig, ctx.out, "basins", ctx.formats)


FIGURES = {
    "fig2": fig2, "fig3": fig3, "fig4": fig4, "fig5": fig5, "fig6": fig6, "fig7": fig7,
    "fig8": fig8, "fig9": fig9, "fig10": fig10, "fig11": fig11, "basins": basins_figure,
    "smooth": smooth_figure,
}
