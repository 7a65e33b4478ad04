"""``python -m figures report``: docs/reproduction.md, every number computed here.

The report compares each number and claim of the paper with what contin
computes, says which API call computed it, and embeds the figures.  An
independent closed form (model.md, k2 = 0) checks the engine's folds.
"""
from __future__ import annotations

import math
import os
import platform
from pathlib import Path

import numpy as np
from scipy.optimize import fsolve

import contin
from contin import Branch
from contin.models import drillstring

from . import data
from .cache import source_hash
from .plots import (BASIN_OMEGA, K2_RANGE, PAPER, Context, basin_data, fig6_curve, fig11_curve,
                    fig11_range, k2_branches, omega_branches, omega_k1)

BASE = {"J1": 374.0, "c1": 42.0, "k1": 473.0, "Omega2": 4.6}
#: model.md reference values (k2 = 0)
REF = {"Omega2": 5.2262888049, "slip_fold": 4.9167089224, "c1": 51.162850, "k1": 916.54773,
       "J1": 724.71216, "liftoff": {"physical": 3760.3313, "printed": 2239.6687}}
REF_K2 = {(-0.2, "printed"): 5.184, (-0.2, "physical"): 5.351, (0.9, "printed"): 5.258,
          (0.9, "physical"): 4.873}


# ====================================================================== closed form (k2 = 0)
def _closed_fold(param: str, guess_value: float, guess_t: float, **values) -> tuple[float, float]:
    """The fold of the k2 = 0 closed form of model.md (physical convention, Tbs = 4000,
    Tbd = 2000): solve w(t) = 0, w'(t) = 0 for (t, param); contin's values only seed fsolve."""
    p = dict(BASE, **values)

    def residual(z):
        t, v = z[0], z[1] * guess_value
        q = dict(p, **{param: v})
        J1, c1, k1, Om = q["J1"], q["c1"], q["k1"], q["Omega2"]
        s = c1 / (2 * J1)
        wd = math.sqrt(k1 / J1 - s * s)
        A = (4000.0 - 2000.0 - c1 * Om) / k1
        B = (Om + s * A) / wd
        K, lam = complex(A, -B), complex(-s, wd)
        e = np.exp(lam * t)
        w = Om - (K * lam * e).real           # w = Omega2 - x'
        wdot = -(K * lam * lam * e).real      # w' = -x''
        return [w, wdot]

    z, info, ier, msg = fsolve(residual, [guess_t, 1.0], xtol=1e-15, full_output=True)
    return float(z[1] * guess_value), float(z[0])


# ====================================================================== the numbers
def _first_fold(bs: dict) -> object | None:
    for b in bs.get("stick-slip", []):
        sp = b.special_points("fold")
        if sp:
            return sp[0]
    return None


def _unstable_fold(bs: dict) -> object | None:
    for b in bs.get("unstable", []):
        sp = b.special_points("fold")
        if sp:
            return sp[0]
    return None


def _at(bs: dict, obj: str, value: float):
    """Index and branch of the point of ``obj`` at parameter ``value`` (exactly a start point)."""
    for b in bs.get(obj, []):
        v = b.values()
        i = int(np.argmin(np.abs(v - value)))
        if abs(v[i] - value) < 1e-9 * max(1.0, abs(value)):
            return b, i
    return None, None


def _crossing(curve: Branch, level: float) -> list[float]:
    """Values of the curve's first free parameter where its second equals ``level``."""
    a, b = curve.values(curve.free[0]), curve.values(curve.free[1])
    out = []
    for i in range(len(a) - 1):
        if (b[i] - level) * (b[i + 1] - level) <= 0 and b[i] != b[i + 1]:
            s = (level - b[i]) / (b[i + 1] - b[i])
            out.append(float(a[i] + s * (a[i + 1] - a[i])))
    return out


def _polyline_distance(X: np.ndarray, x: float, y: float) -> float:
    """Distance from (x, y) to the polyline through the columns of X."""
    a, b = X[:, :-1], X[:, 1:]
    d = b - a
    L2 = np.maximum((d * d).sum(axis=0), 1e-300)
    t = np.clip(((x - a[0]) * d[0] + (y - a[1]) * d[1]) / L2, 0.0, 1.0)
    return float(np.min(np.hypot(a[0] + t * d[0] - x, a[1] + t * d[1] - y)))


def _intervals(pieces) -> str:
    """Union of the parameter intervals of branch pieces, as text."""
    iv = sorted((a, b) for a, b, _ in pieces)
    out = []
    for a, b in iv:
        if out and a <= out[-1][1] + 1e-12:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return ", ".join(f"[{a:.4f}, {b:.4f}]" for a, b in out)


def numbers(ctx: Context) -> dict:
    N: dict = {}
    # ---- Omega2*: both conventions, both characterisations, closed form
    for conv in ("printed", "physical"):
        bs = omega_branches(ctx, conv)
        sp, su = _first_fold(bs), _unstable_fold(bs)
        N[f"om_{conv}"] = sp.value
        N[f"om_{conv}_unstable"] = su.value if su else math.nan
        N[f"slip_fold_{conv}"] = sp.slip_time
        N[f"period_fold_{conv}"] = sp.period
        N[f"om_stop_{conv}"] = [b.stop_reason for b in bs["stick-slip"]]
        b, i = _at(bs, "stick-slip", 4.6)
        N[f"mult_{conv}"] = b.multipliers[i] if b is not None else None
        b, i = _at(bs, "stick-slip", 4.6)
        N[f"twist_{conv}"] = ((float(b.summary("twist_min")[i]), float(b.summary("twist_max")[i]))
                              if b is not None else (math.nan, math.nan))
        b, i = _at(bs, "unstable", 4.6)
        N[f"liftoff_{conv}"] = float(b.summary("torque_start")[i]) if b is not None else math.nan
        fp = bs["fixed-point"]
        N[f"fp_stable_{conv}"] = all(bool(np.all(p.stable)) for p in fp)
        b, i = _at(bs, "fixed-point", 4.6)
        N[f"fp_eig_{conv}"] = b.multipliers[i] if b is not None else None
    N["om_closed"], N["slip_closed"] = _closed_fold("Omega2", N["om_printed"], N["slip_fold_printed"])
    # ---- c1*, k1*, J1* at Omega2 = 4.6
    for p in ("c1", "k1", "J1"):
        f = data.fold("printed", p)
        N[p] = f["value"]
        N[f"{p}_physical"] = data.fold("physical", p)["value"]
        N[f"{p}_closed"], _ = _closed_fold(p, f["value"], f["summary"]["time:slip"])
        # the table speed at which the paper's value would be the fold
        N[f"om_for_{p}"] = data.fold("printed", "Omega2", **{p: PAPER[p]})["value"]
        # and the value of p at the fold through the paper's Omega2* = 5.227
        # (bounds next to the base value: the cycle does not exist at the base value there, and
        # without bounds locate_fold returns a fold far away, e.g. k1* = 7.3, J1* = 5.8)
        N[f"{p}_at_5227"] = data.fold("printed", p, bounds=(0.8 * BASE[p], BASE[p]),
                                      Omega2=PAPER["Omega2"])["value"]
    N["om_k1_405"] = data.fold("printed", "Omega2", k1=405.0)["value"]
    N["om_k1_600"] = data.fold("printed", "Omega2", k1=600.0)["value"]
    N["om_k1"] = omega_k1()
    # ---- k2
    for conv in ("printed", "physical"):
        for k2 in (-0.2, 0.9):
            N[f"om_{conv}_{k2}"] = data.fold(conv, "Omega2", k2=k2)["value"]
        curve = Branch.from_dict(fig11_curve(ctx, conv)["curve"])
        om = curve.values("Omega2")
        N[f"curve_{conv}"] = {"k2": (float(curve.values("k2").min()), float(curve.values("k2").max())),
                              "max": float(om.max()), "k2_at_max": float(curve.values("k2")[int(np.argmax(om))]),
                              "min": float(om.min()), "k2_at_6": _crossing(curve, 6.0),
                              "k2_at_4": _crossing(curve, 4.0), "stop": curve.stop_reason,
                              "side": curve.meta.get("exists_side"), "points": len(curve)}
        for om_ in (4.0, 6.0):
            bs = k2_branches(ctx, conv, om_)
            f = _first_fold(bs)
            N[f"k2fold_{conv}_{om_}"] = f.value if f else None
            N[f"k2ss_{conv}_{om_}"] = [(float(b.values().min()), float(b.values().max()), b.stop_reason)
                                       for b in bs.get("stick-slip", [])]
        e = data.exists(conv, "stick-slip", "Omega2", 6.0, k2=0.9)
        N[f"cycle_0.9_6_{conv}"] = e["exists"]
        N[f"cycle_0.9_6_{conv}_msg"] = e["message"]
    # ---- Fig. 6 curves
    for p in ("c1", "k1"):
        curve = Branch.from_dict(fig6_curve(ctx, p)["curve"])
        J, v = curve.values("J1"), curve.values(p)
        d = np.diff(v)
        N[f"fig6_{p}"] = {"J1": (float(J.min()), float(J.max())), "v": (float(v[0]), float(v[-1])),
                          "max": float(v.max()), "J1_at_max": float(J[int(np.argmax(v))]),
                          "monotone_decreasing": bool(np.all(d <= 0)), "stop": curve.stop_reason,
                          "points": len(curve),
                          "at_374": float(np.interp(374.0, J, v)), "at_2000": float(v[-1])}
        # curvature of the curve in the plotted axes (J1/2000, p/top)
        top = 80.0 if p == "c1" else 2500.0
        sel = v <= top
        x, y = J[sel] / 2000.0, v[sel] / top
        if len(x) > 5:
            s_ = np.r_[0, np.cumsum(np.hypot(np.diff(x), np.diff(y)))]
            dx, dy = np.gradient(x, s_), np.gradient(y, s_)
            ddx, ddy = np.gradient(dx, s_), np.gradient(dy, s_)
            kappa = np.abs(dx * ddy - dy * ddx) / np.maximum((dx * dx + dy * dy) ** 1.5, 1e-300)
            i = int(np.argmax(kappa))
            N[f"fig6_{p}"]["knee"] = (float(J[sel][i]), float(v[sel][i]))
            j = int(np.argmin(np.abs(v[sel] - 400.0)))
            N[f"fig6_{p}"]["J1_at_400"] = float(J[sel][j])
            N[f"fig6_{p}"]["curv_400"] = float(kappa[j] / kappa[i])
    # ---- basins against the engine's unstable orbit
    from matplotlib.path import Path as MPath
    for om in BASIN_OMEGA:
        res = basin_data(ctx, om)
        X = res["orbits"]["orbits"]["unstable"]["segments"][0][2]
        XX, YY = np.meshgrid(res["x"], res["y"])
        inside = MPath(X.T).contains_points(np.c_[XX.ravel(), YY.ravel()]).reshape(XX.shape)
        fpm = res["labels"] == res["names"].index("fixed point")
        bad = np.argwhere(inside != fpm)
        dist = [_polyline_distance(X, res["x"][j], res["y"][i]) for i, j in bad]
        cell = float(res["x"][1] - res["x"][0])
        N[f"basin_{om}"] = {"n": res["labels"].shape[0], "fp": float(fpm.mean()), "undecided": res["undecided"],
                           "disagree": len(bad), "max_dist": max(dist) if dist else 0.0, "cell": cell,
                           "tol": res["tol"]}
    # ---- printed softening: the cycle ends at the saddle (Omega2 = 4)
    bs = k2_branches(ctx, "printed", 4.0)
    N["sat"] = None
    from contin import continuation
    m = drillstring.pendulum(convention="printed", Omega2=4.0)
    try:
        b = continuation.branch(m, "stick-slip", "k2", -0.7, -0.9)
        k2e = float(b.values()[-1])
        r = np.roots([k2e, 0.0, 473.0, -(4000.0 - 42.0 * 4.0)])
        saddle = float(max(x.real for x in r if abs(x.imag) < 1e-9 and x.real > 0))
        N["sat"] = {"k2": k2e, "twist_max": float(b.summary("twist_max")[-1]), "saddle": saddle,
                    "period": float(b.summary("period")[-1]), "stop": b.stop_reason}
    except contin.NoSolution:
        pass
    return N


# ====================================================================== the text
def _f(v, d=10):
    return "n/a" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{d}g}"


def _img(report: Path, out: Path, name: str) -> str:
    rel = os.path.relpath(out / f"{name}.png", report.parent)
    return f"![{name}]({rel})"


def write_report(ctx: Context, path: Path) -> str:
    N = numbers(ctx)
    out = ctx.out
    img = lambda n: _img(path, out, n)
    r = []
    w = r.append
    q = " (quick mode: reduced resolution and ranges)" if ctx.quick else ""
    w("# Reproduction of the paper's numbers and figures with contin\n")
    w(f"*Generated by `python -m figures report`{q} with contin "
      f"{contin.__version__} (source hash {source_hash()}), Python {platform.python_version()}. "
      "Every number below is computed by the code in `figures/` through contin's public API "
      "(`continuation.follow/branch/locate_fold/fold_curve`, `Branch.summary/special_points/orbit/multipliers`, "
      "`regions.classify`, `contin.basins`); nothing is typed in by hand except the paper's values and "
      "the reference values of `model.md`, which are quoted for comparison.*\n")
    w("Paper: *Influence of nonlinear stiffness on the dynamics of a slender elastic beam under torsional "
      "oscillations* (the rotating torsional pendulum with cubic stiffness). Model, conventions and reference "
      "values: `model.md`. Base parameters J1 = 374 kg m², c1 = 42 N m s, k1 = 473 N m, k2 = 0, "
      "Omega2 = 4.6 rad/s; friction (Tbs, Tbd) = (2000, 4000) N m in the `printed` convention (the paper's "
      "equations and values as printed) and (4000, 2000) N m in the `physical` one (twist-up positive, "
      "static friction above dynamic).\n")
    w("Accuracy: the engine solves with Newton tolerance 1e-11 and locates special points to 1e-12 "
      "(`ContinuationOptions`); its folds agree with the closed form of `model.md` to the digits shown in "
      "the differences below (about 10 significant digits). Numbers are printed with 10 significant digits "
      "unless said otherwise.\n")

    # ------------------------------------------------------------------ summary table
    w("## The paper's numbers and claims\n")
    w("| paper | contin | how | agreement |")
    w("|---|---|---|---|")
    w(f"| Omega2* = 5.227 rad/s | printed {_f(N['om_printed'])}, physical {_f(N['om_physical'])}; closed form "
      f"{_f(N['om_closed'])} | `locate_fold(m, 'Omega2')` / fold on `follow(m, 'Omega2', 1, 7)` | "
      f"paper is {PAPER['Omega2'] - N['om_printed']:+.4f} off (5.2263 rounds to 5.226, not 5.227) |")
    for p, unit in (("c1", "N m s"), ("k1", "N m"), ("J1", "kg m²")):
        approx = "≈ " if p != "J1" else "~ "
        w(f"| {p}* {approx}{PAPER[p]:g} {unit} | {_f(N[p], 8)} at Omega2 = 4.6 (closed form {_f(N[p + '_closed'], 8)}) | "
          f"`locate_fold(m, '{p}')` | not at the base Omega2: the paper's value is the fold at Omega2 = "
          f"{_f(N['om_for_' + p], 6)} |")
    w(f"| softening moves the fold left, hardening right | printed: {_f(N['om_printed_-0.2'], 6)} (k2 = -0.2) < "
      f"{_f(N['om_printed'], 6)} < {_f(N['om_printed_0.9'], 6)} (k2 = 0.9); physical: {_f(N['om_physical_-0.2'], 6)} > "
      f"{_f(N['om_physical'], 6)} > {_f(N['om_physical_0.9'], 6)} | `locate_fold(pendulum(conv, k2=...), 'Omega2')`, "
      f"`fold_curve(m, fold, 'k2')` | printed: as the paper says; physical: the opposite |")
    w(f"| with k2 = 0.9 a stick-slip cycle survives at Omega2 = 6 (Figs. 8b, 10c) | no: the fold is at "
      f"{_f(N['om_printed_0.9'], 6)} (printed) / {_f(N['om_physical_0.9'], 6)} (physical) < 6; at Omega2 = 6, "
      f"k2 = 0.9 the engine finds only the fixed point | `branch(m, 'stick-slip', ...)`, `fold_curve` | "
      f"**disagrees** in both conventions |")
    w(f"| Fig. 5: coexistence at k1 = 405, only the fixed point at k1 = 600 | true for {_f(N['om_k1_600'], 6)} < "
      f"Omega2 < {_f(N['om_k1_405'], 6)}; at the base Omega2 = 4.6 both k1 values coexist (k1* = {_f(N['k1'], 6)}) | "
      f"`locate_fold(pendulum(k1=...), 'Omega2')` | holds only at a higher table speed than stated |")
    w("")

    # ------------------------------------------------------------------ Omega2*
    w("## 1. The fold in the table speed, Omega2* (paper: 5.227 rad/s; Fig. 3)\n")
    w(f"- **Stick-slip branch** (characterisation (a) of `model.md`: the slip arc's arrival at w = 0 becomes "
      f"tangential), `continuation.follow(pendulum(conv), 'Omega2', start, stop)` followed from 4.6 to 1 and "
      f"to 7, fold = `Branch.special_points('fold')[0].value`: printed **{_f(N['om_printed'], 12)}**, physical "
      f"**{_f(N['om_physical'], 12)}**.")
    w(f"- **Unstable branch** (characterisation (b): the lift-off torque of the grazing orbit reaches Tbs): "
      f"printed {_f(N['om_printed_unstable'], 12)}, physical {_f(N['om_physical_unstable'], 12)}; "
      f"|(a) - (b)| = {abs(N['om_printed'] - N['om_printed_unstable']):.1e} (printed).")
    w(f"- **Closed form** (`model.md`, solved here with `scipy.optimize.fsolve` on w(t) = 0, w'(t) = 0, "
      f"independently of the engine): {_f(N['om_closed'], 12)}; engine - closed form = "
      f"{N['om_printed'] - N['om_closed']:.1e}. Slip time at the fold {_f(N['slip_fold_printed'], 11)} s "
      f"(closed form {_f(N['slip_closed'], 11)} s, `model.md` {REF['slip_fold']}); period "
      f"{_f(N['period_fold_printed'], 10)} s. `model.md` reference: {REF['Omega2']} (AUTO-07p gives the same).")
    w(f"- The paper's 5.227 is {PAPER['Omega2'] - N['om_printed']:.2e} above the model's value: 5.2263 "
      "rounds to 5.226. The paper found the fold from brute-force RK4 bifurcation diagrams, which can only "
      "bracket it to their parameter step; the last digit is off by one.")
    w(f"- For k2 = 0 the two conventions are mirror images (`model.md`); they agree to "
      f"{abs(N['om_printed'] - N['om_physical']):.1e}.")
    mp = N["mult_printed"]
    if mp is not None:
        w(f"- Stability at Omega2 = 4.6 (`Branch.multipliers`): stick-slip cycle multipliers "
          f"{', '.join(f'{abs(z):.2e}' for z in mp)} (moduli; the trivial one 1, the non-trivial one 0: "
          "superstable, as the stick phase maps every arrival to the same release point). Fixed point "
          f"eigenvalues {', '.join(f'{z.real:.5f}{z.imag:+.5f}i' for z in N['fp_eig_printed'])} (a stable focus); "
          f"the fixed point is stable on the whole branch, Omega2 in [1, 7]: {N['fp_stable_printed']}.")
    w(f"- Lift-off torque of the unstable cycle at Omega2 = 4.6 (`Branch.summary('torque_start')` of the "
      f"`unstable` branch): printed {_f(N['liftoff_printed'], 10)} N m (`model.md`: {REF['liftoff']['printed']}), "
      f"physical {_f(N['liftoff_physical'], 10)} N m (`model.md`: {REF['liftoff']['physical']}).")
    w("- The paper's text says that below Omega2* there is a stick-slip cycle and above it a fixed point. "
      "The model says more: the fixed point exists and is stable at every Omega2 shown, so below Omega2* the "
      "two attractors coexist, separated by the unstable cycle (see the basins).\n")
    w(img("fig3"))
    w("\n*Fig. 3: maximum and minimum bit speed (a) and twist (b) over each orbit against Omega2: the stick-slip "
      "cycle and the unstable cycle meet and vanish at the non-smooth fold; the fixed point (w = Omega2) "
      "continues, stable, on both sides.*\n")

    # ------------------------------------------------------------------ c1 k1 J1
    w("## 2. The folds in c1, k1 and J1 (paper: c1* ≈ 42.48 N m s, k1* ≈ 510.84 N m, J1* ~ 380 kg m²)\n")
    w("`continuation.locate_fold(pendulum('printed'), p)` follows the stick-slip cycle from the base value "
      "of p and returns the first fold; the closed form is solved independently.\n")
    w("| p | contin (printed) | contin (physical) | closed form | model.md | paper | Omega2 at which the paper's value is the fold | p* at the paper's Omega2* = 5.227 |")
    w("|---|---|---|---|---|---|---|---|")
    for p in ("c1", "k1", "J1"):
        w(f"| {p} | {_f(N[p], 10)} | {_f(N[p + '_physical'], 10)} | {_f(N[p + '_closed'], 10)} | {REF[p]} | "
          f"{PAPER[p]:g} | {_f(N['om_for_' + p], 8)} | {_f(N[p + '_at_5227'], 7)} |")
    w("")
    w("The paper does not say at which table speed these were computed. At the base Omega2 = 4.6 the model's "
      f"folds are far from the paper's values (c1* = {N['c1']:.2f}, k1* = {N['k1']:.1f}, J1* = {N['J1']:.1f}). "
      "Each paper value is the fold at some table speed near 5.2 (column 7, from "
      "`locate_fold(pendulum(p=paper value), 'Omega2')`), but the three table speeds differ "
      f"({N['om_for_c1']:.4f}, {N['om_for_k1']:.4f}, {N['om_for_J1']:.4f}), so no single Omega2 reproduces all "
      "three. That is expected: the base point (c1, k1, J1) = (42, 473, 374) lies on the fold curve at "
      f"Omega2* = {N['om_printed']:.4f}, so near that speed the folds in c1, k1 and J1 are close to the base "
      "values, which the paper's values are. Our Fig. 4b and Fig. 5 use the table speed at which k1* = 510.84, "
      f"Omega2 = {N['om_k1']:.6f} rad/s, so that they show what the paper describes.\n")
    w(img("fig4"))
    w("\n*Fig. 4: bit speed of the three objects against k1, (a) at the base Omega2 = 4.6 (fold at k1* = "
      f"{N['k1']:.2f}) and (b) at Omega2 = {N['om_k1']:.4f}, where the fold is at the paper's 510.84; the dotted "
      "lines are the k1 of Fig. 5.*\n")
    w(f"Fig. 5: at Omega2 = {N['om_k1']:.4f} the k1 = 405 portrait shows the stick-slip cycle, the unstable cycle "
      "and the fixed point, the k1 = 600 one only the fixed point, as the paper's caption says. This holds "
      f"for {N['om_k1_600']:.4f} < Omega2 < {N['om_k1_405']:.4f} (the folds in Omega2 at k1 = 600 and 405); at "
      "the base Omega2 = 4.6 both portraits would show coexistence.\n")
    w(img("fig5"))
    w(f"\n*Fig. 5: phase planes (twist, bit speed) at Omega2 = {N['om_k1']:.4f}: orbits from `Branch.orbit`, "
      "trajectories from `contin.basins.integrate`, the stick surface w = 0; at k1 = 405 a trajectory started "
      "just inside the unstable cycle spirals into the fixed point, one just outside ends on the stick-slip "
      "cycle.*\n")

    # ------------------------------------------------------------------ Fig 6
    c, k = N["fig6_c1"], N["fig6_k1"]
    w("## 3. Parameter planes (c1, J1) and (k1, J1) at Omega2 = 4.6 (Fig. 6)\n")
    w("The fold located in c1 (resp. k1) at the base point is traced in J1 with "
      "`continuation.fold_curve(m, fold, 'J1', bounds=(1, 2000))` (J1 must be > 0, so the paper's "
      "'from 0' starts at 1); the plane is shaded with `regions.classify(curve, J1, c1)` on a 300 x 300 grid "
      "(the side where the cycle exists comes from `curve.meta['exists_side']`).\n")
    w(f"- c1*(J1): {c['points']} points for J1 in [{c['J1'][0]:.4g}, {c['J1'][1]:.4g}]; c1* = {c['at_374']:.4f} at "
      f"J1 = 374 and {c['at_2000']:.4f} at J1 = 2000. It is not monotone: it rises to a maximum "
      f"{c['max']:.3f} at J1 = {c['J1_at_max']:.1f} and decreases beyond. Stop: {c['stop']}.")
    w(f"- k1*(J1): {k['points']} points for J1 in [{k['J1'][0]:.4g}, {k['J1'][1]:.4g}]; k1* = {k['at_374']:.3f} "
      f"at J1 = 374, {k['at_2000']:.3f} at J1 = 2000; monotone decreasing: {k['monotone_decreasing']}. "
      f"Stop: {k['stop']}. Below J1 = {k['J1'][0]:.3g} (where k1* > {k['v'][0]:.0f} N m, far above the plot) "
      "the curve is not traced and the plane is left grey ('not covered').")
    w("- The paper: 'the bifurcation values of c1 and k1 decrease for higher values of J1' — true for k1 on "
      f"the whole range and for c1 above J1 = {c['J1_at_max']:.0f}; 'the slope of Fig. 6-b changes more abruptly "
      "close to k1 = 400 N m' — in the axes of Fig. 6b (J1 up to 2000, k1 up to 2500) the traced curve "
      f"bends most sharply at J1 = {k['knee'][0]:.0f}, k1* = {k['knee'][1]:.0f} N m; at k1* = 400 "
      f"(J1 = {k['J1_at_400']:.0f}) its curvature is {k['curv_400']:.2f} of that maximum. The statement "
      "cannot be checked more precisely without the paper's figure.\n")
    w(img("fig6"))
    w("\n*Fig. 6: where the stick-slip cycle exists (green; it coexists with the fixed point) and where only "
      "the fixed point exists (purple), bounded by the non-smooth fold traced with `fold_curve`.*\n")

    # ------------------------------------------------------------------ k2
    w("## 4. The cubic stiffness k2 (Figs. 7, 8, 11)\n")
    w("| k2 | Omega2* printed | Omega2* physical | model.md (printed / physical) |")
    w("|---|---|---|---|")
    for k2 in (-0.2, 0.0, 0.9):
        pr = N["om_printed"] if k2 == 0 else N[f"om_printed_{k2}"]
        ph = N["om_physical"] if k2 == 0 else N[f"om_physical_{k2}"]
        ref = "5.2262888049" if k2 == 0 else f"{REF_K2[(k2, 'printed')]} / {REF_K2[(k2, 'physical')]}"
        w(f"| {k2:g} | {_f(pr)} | {_f(ph)} | {ref} |")
    w("")
    w("(`locate_fold(pendulum(conv, k2=k2), 'Omega2')`.) The paper: 'a softening spring tends to bring the "
      "bifurcation point to the left of the diagram, while a hardening spring tends to push this point to "
      f"the right'. **Printed**: yes, but the shifts are small ({N['om_printed_-0.2'] - N['om_printed']:+.3f} and "
      f"{N['om_printed_0.9'] - N['om_printed']:+.3f} rad/s). **Physical**: the other way round, and larger "
      f"({N['om_physical_-0.2'] - N['om_physical']:+.3f} and {N['om_physical_0.9'] - N['om_physical']:+.3f}). The cubic term acts around the twist at which the "
      "cycle lives, which differs between the conventions (at the base point the cycle's twist spans "
      f"[{N['twist_printed'][0]:.2f}, {N['twist_printed'][1]:.2f}] rad printed and "
      f"[{N['twist_physical'][0]:.2f}, {N['twist_physical'][1]:.2f}] rad physical), so the sign of k2's effect is a "
      "matter of the convention, which the paper does not resolve.\n")
    for conv in ("printed", "physical"):
        cv = N[f"curve_{conv}"]
        at6 = ", ".join(f"{v:.4f}" for v in cv["k2_at_6"]) or "none"
        w(f"- Fold curve in (k2, Omega2), {conv} (`fold_curve(m, fold, 'k2', bounds={fig11_range(ctx, conv)})`, "
          f"{cv['points']} points): Omega2* ranges over [{cv['min']:.4f}, {cv['max']:.4f}], maximum at "
          f"k2 = {cv['k2_at_max']:.3f}; Omega2* = 6 at k2 = {at6}. Stop: {cv['stop']}.")
    w("")
    w(img("fig7"))
    w("\n*Fig. 7 (printed): bifurcation diagrams in Omega2 for k2 = -0.2 and 0.9, with the fold "
      "neighbourhood enlarged against k2 = 0 (grey): the softening fold lies left of the linear one, the "
      "hardening fold right of it.*\n")
    w(img("fig7_physical"))
    w("\n*Fig. 7, physical convention: the same diagrams; here softening moves the fold right and hardening "
      "left.*\n")
    w("### Fig. 8 and the claim about Omega2 = 6\n")
    for conv in ("printed", "physical"):
        lo, hi = K2_RANGE[conv]
        for om in (4.0, 6.0):
            f = N[f"k2fold_{conv}_{om}"]
            ss = N[f"k2ss_{conv}_{om}"]
            if f is not None:
                txt = f"fold in k2 at **{f:.6f}**; the cycle exists for k2 < {f:.4f}"
            elif ss:
                txt = "no fold; the stick-slip cycle exists on " + _intervals(ss)
            else:
                txt = "no stick-slip cycle for any k2 in the range"
            w(f"- {conv}, Omega2 = {om:g}, k2 in [{lo:g}, {hi:g}] (`follow(pendulum(conv, Omega2={om:g}), 'k2', ...)`): {txt}.")
    w("")
    w("The paper says Fig. 8 shows the bifurcation point moving to the right as Omega2 increases, and that at "
      "Omega2 = 6 with k2 = 0.9 the stick-slip cycle is still present (Fig. 10c), although with the linear "
      "spring it is gone. In the model, with either convention, **there is no stick-slip cycle at "
      f"Omega2 = 6, k2 = 0.9** (`continuation.branch(pendulum(conv, k2=0.9), 'stick-slip', 'Omega2', 6, 6.006)`: "
      f"printed: {'found' if N['cycle_0.9_6_printed'] else 'NoSolution, ' + repr(N['cycle_0.9_6_printed_msg'])}; "
      f"physical: {'found' if N['cycle_0.9_6_physical'] else 'NoSolution, ' + repr(N['cycle_0.9_6_physical_msg'])}): the fold at k2 = 0.9 is at {N['om_printed_0.9']:.4f} (printed) and "
      f"{N['om_physical_0.9']:.4f} (physical). Under `printed` no k2 in [{N['curve_printed']['k2'][0]:g}, "
      f"{N['curve_printed']['k2'][1]:g}] brings the fold up to 6 (its maximum is {N['curve_printed']['max']:.4f}); "
      f"under `physical` only strong *softening* does: the fold in k2 at Omega2 = 6 is at "
      f"{_f(N['k2fold_physical_6.0'], 8)} (fold on the k2 branch; {', '.join(f'{v:.4f}' for v in N['curve_physical']['k2_at_6']) or 'n/a'} "
      "by linear interpolation on the traced fold curve), not hardening. "
      "The figures show what the model computes; the paper's text and its model disagree here.\n")
    sat = N["sat"]
    if sat:
        at_saddle = abs(sat["twist_max"] - sat["saddle"]) <= 1e-3 * abs(sat["saddle"])
        relation = ("equals the twist of the saddle of the slip field" if at_saddle else
                    "is NOT the twist of the saddle of the slip field (the last accepted point lies "
                    "past the connection; the claim below is then not confirmed by this run)")
        w(f"Strong softening, printed convention, Omega2 = 4: the stick-slip branch ends at k2 = {sat['k2']:.6f} "
          f"with the engine's stop reason '{sat['stop'][:120]}...'. The cycle's maximal twist there, "
          f"{sat['twist_max']:.6f} rad, {relation} ({sat['saddle']:.6f} rad, "
          f"second root of T = Tbd - c1 Omega2) and its period has grown to {sat['period']:.2f} s: the cycle ends "
          "in a connection with that saddle, not at a non-smooth fold. Beyond it the slip arc from the release "
          "point runs past the saddle and the twist grows without bound. Fig. 8 (printed) therefore stops at "
          "k2 = -0.75; the physical diagrams go down to -0.95 (release ceases at k2 ≈ -0.98).\n")
    w(img("fig8"))
    w("\n*Fig. 8 (printed): bit speed and twist against k2 at Omega2 = 4 (the cycle exists for every k2 "
      "shown) and Omega2 = 6 (only the fixed point).*\n")
    w(img("fig8_physical"))
    w("\n*Fig. 8, physical convention: at Omega2 = 6 the stick-slip cycle exists only for strong softening, "
      "left of the non-smooth fold in k2.*\n")
    w(img("fig9"))
    w("\n*Fig. 9 (printed): phase portraits at Omega2 = 4 for k2 = -0.2, 0, 0.9: the same picture in all "
      "three, as the paper says — stick-slip cycle, unstable cycle, fixed point.*\n")
    w(img("fig9_physical"))
    w("\n*Fig. 9, physical convention (mirrored twist).*\n")
    w(img("fig10"))
    w("\n*Fig. 10 (printed): at Omega2 = 6 only the fixed point exists for all three k2; in particular "
      "not the stick-slip cycle the paper reports for k2 = 0.9 (panel c).*\n")
    w(img("fig10_physical"))
    w("\n*Fig. 10, physical convention: the same.*\n")
    w(img("fig11"))
    w("\n*Fig. 11: the non-smooth fold in (k2, Omega2) for both conventions; above the curve there is no "
      "stick-slip. The cross marks the paper's claim at (0.9, 6), which lies in the no-stick-slip region in "
      "both.*\n")

    # ------------------------------------------------------------------ basins
    w("## 5. Basins of attraction (abstract; ref. [4])\n")
    w("`contin.basins.basins` integrates a grid of initial states (all in slip) at once, with the model's own "
      "vector fields, guards and resets (fixed-step RK4, dt = 0.04 s, up to 80 s; crossings found on the "
      "cubic Hermite interpolant of the guard, so that tangential dips are caught). A point belongs to the "
      "stick-slip cycle when its trajectory enters the stick mode, to the fixed point when it comes within "
      "half the distance between the fixed point and the unstable cycle. Check against the engine: the grid "
      "cells inside the engine's unstable orbit (`Branch.orbit` of the `unstable` branch, closed along "
      "w = 0) must be the fixed point's basin, the others the stick-slip cycle's.\n")
    w("| Omega2 | grid | fixed-point basin | undecided | cells where basins and unstable orbit disagree | their largest distance from the orbit | cell size |")
    w("|---|---|---|---|---|---|---|")
    for om in BASIN_OMEGA:
        b = N[f"basin_{om}"]
        w(f"| {om:g} | {b['n']} x {b['n']} | {100 * b['fp']:.2f} % | {b['undecided']} | {b['disagree']} | "
          f"{b['max_dist']:.2g} | {b['cell']:.3g} |")
    w("")
    w("The cells that disagree (if any) are cells whose centre lies within the distance shown of the orbit "
      "(to the polyline through the orbit's samples, which is itself accurate to a few thousandths): the "
      "basin boundary is the unstable cycle, as `model.md` says. `tests/test_basins.py` checks the same "
      "on a coarse grid and at points just inside and just outside the engine's unstable orbit.\n")
    w(img("basins"))
    w("\n*Basins: the grid coloured by attractor, with the stick-slip cycle (solid), the unstable cycle "
      "(dashed) and the fixed point on top; closer to the fold (b) the unstable cycle approaches the "
      "stick-slip cycle and the fixed point's basin grows.*\n")

    # ------------------------------------------------------------------ Fig 2 and inconsistencies
    w("## 6. Fig. 2 and the paper's inconsistencies\n")
    w(img("fig2"))
    w("\n*Fig. 2: potential V = k1 phi²/2 + k2 phi⁴/4 and torque T = k1 phi + k2 phi³ for k2 = 0, 0.9, -0.2 "
      "(solid, dashed, dash-dot as in the paper), with the printed friction torques for scale.*\n")
    w("Where the paper is inconsistent and what the figures do about it:\n")
    w("1. **Friction values.** The paper prints Tbd = 4000 > Tbs = 2000 (dynamic friction above static), "
      "contrary to its own text ('a lower value for dynamic friction'). With the printed signs of eq. (4) "
      "this is what makes a stick-slip cycle possible; with physical signs the values must be swapped. "
      "Both are computed (`printed` by default, `physical` where they differ).")
    w("2. **Sign conventions.** phi = phi1 - phi2 with the printed equation makes the twist decrease while "
      "the bit sticks; for k2 = 0 the conventions are mirror images with identical bifurcation values "
      f"(agreement {abs(N['om_printed'] - N['om_physical']):.0e}), for k2 != 0 they are not (Section 4).")
    w("3. **Line styles.** Fig. 3's caption: stick-slip solid, unstable dashed, fixed point dash-dot; "
      "Section 3.1 and the captions of Figs. 7 and 8: fixed point solid, stick-slip dashed (and calls the "
      "stick-slip cycle 'stable' while drawing it dashed). All our diagrams use Fig. 3's convention, with "
      "colour for stability (blue stable, red unstable).")
    w("4. **Unstated table speed** of c1* = 42.48, k1* = 510.84, J1* ~ 380 and of Figs. 4 and 5 (Section 2).")
    w("5. **J1 'from 0 to 2000'**: J1 must be > 0; Fig. 6 starts at 1.")
    w("6. **Omega2* = 5.227**: the model gives 5.22629 (Section 1).")
    w("7. **Direction of the k2 effect**: as stated only in the printed convention (Section 4).")
    w("8. **k2 = 0.9 at Omega2 = 6** (Figs. 8b, 10c): no stick-slip cycle in either convention (Section 4).")
    w("9. **'The system presents a fixed point for Omega2 > Omega2*'**: the fixed point exists and is stable "
      "on both sides of the fold; below it, it coexists with the stick-slip cycle (Section 1, basins).\n")

    # ------------------------------------------------------------------ workarounds
    w("## 7. How the figures are made, and engine behaviour worked around\n")
    w("`python -m figures all` draws every figure into `docs/figures/` and writes this report; "
      "`python -m figures fig3 basins ...` draws some; `--out DIR` elsewhere, `--quick` at reduced "
      "resolution, `--pdf` adds PDFs, `--jobs N` worker processes (default 2), `--no-cache`. Results are "
      "cached in `~/.cache/contin-figures` keyed by the source of `contin/`, `models/` and "
      "`figures/data.py`, so a second run only draws. The figures call only contin's public API. Work-arounds, "
      "all inside `figures/data.py`:\n")
    w("- Branches are followed from the parameter's base value outwards (two pieces): started at a value "
      "where a segment is under-resolved, `continuation.branch` began further in (the unstable branch in k1 "
      "from k1 = 100 began at k1 = 135.1).")
    w("- Points of `unstable` branches whose lift-off torque is outside [Tbd, Tbs] are dropped (virtual "
      "grazing orbits).")
    w("- Fig. 6 passes `IntegrationOptions(max_steps=192, dense_steps=80)`, so that the slip arcs, which "
      "grow long towards small J1, stay resolved further along the curve.")
    w("- Phase portraits do not ask for cycles beyond the fold located in the same parameter (a failed search "
      "costs seconds of simulation).\n")
    from .smooth import report_lines          # section 8: the smooth-friction model (figures/smooth.py)
    r.extend(report_lines(ctx, img("smooth")))
    # no dates or timings: the committed report is exactly what `make figures` writes at HEAD
    text = "\n".join(r) + "\n"
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
    return str(path)
