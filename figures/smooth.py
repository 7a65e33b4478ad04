"""The smooth-friction drill-string's fold of cycles on its way to the Coulomb fold.

``drillstring-smooth`` (``models/drillstring_smooth.py``) has the friction law
``Tb(w) = (Tbd + (Tbs - Tbd) exp(-sqrt(w^2 + eps^2)/vs)) tanh(w/eps)``.  Its unstable cycle,
born at the subcritical Hopf point, meets the stable large oscillation at a fold of cycles;
as ``eps, vs -> 0`` that fold should tend to the Coulomb model's non-smooth fold, where the
stick-slip cycle meets the grazing orbit (Omega2* = 5.2262888049).  Two paths
(docs/smooth-friction.md):

* **A**, ``eps = vs^2``: contin's fold of cycles (``continuation.locate(...,
  label="cycle-fold")``, object ``oscillation``) for ``vs >= 0.131`` (``eps >= 0.017``; the
  planner's non-uniform step meshes carry the steep friction layers), scipy for all members;
* **B**, ``eps = vs^2/25``: the regularisation much narrower than the weakening part; contin
  for ``vs = 0.32, 0.2048`` (``eps = 0.0041, 0.0017``) with the object ``oscillation-creep``
  (the creep phase as a segment of its own, so its boundary layers sit at segment ends),
  scipy for all members (eps from 0.0041 down to 1.2e-4).

The scipy reference (not contin): DOP853/LSODA on the smooth ODE, its own Poincare section
``w = Omega2`` upwards, the fold as the root in Omega2 of ``max_psi (P(psi) - psi)`` (two
cycles while it is positive).  Its agreement with contin where both run is printed in the
report (``member_checks``).

``python -m figures smooth`` writes ``smooth.png``; ``numbers`` feeds the report.
"""
from __future__ import annotations

import hashlib
import inspect
import math

import matplotlib.pyplot as plt
import numpy as np

from .cache import cached
from .style import save

#: vs of the members (geometric, ratio 1.25 for contin's, 1.5625 for scipy's)
CONTIN_VS = (0.625, 0.5, 0.4, 0.32, 0.256, 0.2048, 0.131072)
#: IntegrationOptions.max_steps of a path-A member where the default (768) is not enough:
#: at vs = 0.131072 the slip segment's mesh needs 729 to 1058 steps along the search,
#: depending on where it starts (start values 1e-10 apart), so 768 is met or missed by chance
A_MAX_STEPS = {0.131072: 1536}
#: path B by contin (the object ``oscillation-creep``: the creep phase its own segment):
#: (vs, where the search starts: below the fold, where the large oscillation exists)
CONTIN_B = ((0.32, 7.0), (0.2048, 6.5))
#: integration tolerance of the path-B members (the creep phase's steps are semi-implicit;
#: the default 1e-11 costs about three times the steps)
B_TOLERANCE = 1e-10
QUICK_VS = (0.625, 0.5)
SCIPY_VS = (0.32, 0.2048, 0.131072, 0.08388608, 0.0536870912)
#: eps / vs^2 on the two paths
PATHS = {"A": 1.0, "B": 0.04}
#: where contin's search for the first member's fold starts (below it)
START = 4.2
#: first guesses (Omega2, psi on the section) of each path's first scipy member
GUESS = {"A": (5.03, 9.55), "B": (7.72, 12.85)}
BASE = {"J1": 374.0, "c1": 42.0, "k1": 473.0, "Tbs": 4000.0, "Tbd": 2000.0}


# ------------------------------------------------------------------ contin
@cached
def contin_member(vs: float, q: float, conv: str, start: float, source: str,
                  max_steps: int | None = None) -> dict:
    """contin's fold of cycles of the ``oscillation`` at ``eps = q vs^2``, sought upwards
    from ``Omega2 = start`` (below the fold: the large oscillation exists there); default
    integration options but ``max_steps`` if given."""
    from contin import IntegrationOptions, continuation
    from contin.models import drillstring_smooth
    eps = q * vs * vs
    m = drillstring_smooth.pendulum(conv, eps=eps, vs=vs, Omega2=start)
    integ = IntegrationOptions(max_steps=max_steps) if max_steps else None
    sp = continuation.locate(m, "Omega2", label="cycle-fold", obj="oscillation",
                             bounds=(start, 7.0), integration=integ)
    return {"vs": vs, "eps": eps, "Omega2": sp.value, "psi": float(sp.u[0]),
            "period": sp.summary["period"], "bit_speed_max": sp.summary["bit_speed_max"]}


@cached
def contin_creep_member(vs: float, q: float, start: float, tolerance: float, source: str) -> dict:
    """contin's fold of cycles of ``oscillation-creep`` (the same orbit with its creep phase
    as a segment of its own) at ``eps = q vs^2``, physical convention, sought upwards from
    ``Omega2 = start``."""
    from contin import IntegrationOptions, continuation
    from contin.models import drillstring_smooth
    eps = q * vs * vs
    m = drillstring_smooth.pendulum("physical", eps=eps, vs=vs, Omega2=start)
    sp = continuation.locate(m, "Omega2", label="cycle-fold", obj="oscillation-creep",
                             bounds=(start, 9.0), integration=IntegrationOptions(tolerance=tolerance))
    return {"vs": vs, "eps": eps, "Omega2": sp.value, "psi": float(sp.u[0]),
            "period": sp.summary["period"], "bit_speed_max": sp.summary["bit_speed_max"]}


@cached
def coulomb(source: str) -> dict:
    """The Coulomb model's non-smooth fold (contin, physical convention)."""
    from contin import continuation
    from contin.models import drillstring
    sp = continuation.locate_fold(drillstring.pendulum("physical"), "Omega2")
    return {"Omega2": sp.value, "period": sp.summary["period"],
            "bit_speed_max": sp.summary["bit_speed_max"]}


@cached
def hopf_member(vs: float, q: float, source: str) -> float:
    """contin's Hopf point of steady drilling (where the unstable cycle is born)."""
    from contin import continuation
    from contin.models import drillstring_smooth
    m = drillstring_smooth.pendulum("physical", eps=q * vs * vs, vs=vs,
                                    Omega2=vs * math.log(2000.0 / (42.0 * vs)) + 0.5)
    return continuation.locate(m, "Omega2", label="hopf", obj="fixed-point").value


# ------------------------------------------------------------------ scipy reference
def _first_return(v: dict, psi: float, method: str):
    from scipy.integrate import solve_ivp
    om, eps, vs = v["Omega2"], v["eps"], v["vs"]
    J1, c1, k1, hi, lo = (BASE[k] for k in ("J1", "c1", "k1", "Tbs", "Tbd"))

    def rhs(t, y):
        w = y[1]
        tb = (lo + (hi - lo) * math.exp(-math.sqrt(w * w + eps * eps) / vs)) * math.tanh(w / eps)
        return [om - w, (k1 * y[0] - c1 * w - tb) / J1]

    cross = lambda t, y: y[1] - om
    cross.direction, cross.terminal = 1, True
    peak = lambda t, y: rhs(t, y)[1]
    peak.direction = -1
    kw = dict(method=method, rtol=1e-12, atol=1e-12)
    t0 = 0.5 * math.pi * math.sqrt(J1 / k1)           # off the section first
    a = solve_ivp(rhs, (0.0, t0), [psi, om], events=peak, **kw)
    b = solve_ivp(rhs, (t0, 200.0), a.y[:, -1], events=[cross, peak], **kw)
    if not b.t_events[0].size:
        raise RuntimeError("no return to the section")
    top = max([om] + [y[1] for y in a.y_events[0]] + [y[1] for y in b.y_events[1]])
    return float(b.y_events[0][0][0]), float(b.t_events[0][0]), float(top)


def _scipy_fold(v: dict, om: float, psi: float, method: str) -> dict:
    from scipy.optimize import brentq, minimize_scalar
    at = {}

    def excess(o, lo, hi):
        u = {**v, "Omega2": o}
        r = minimize_scalar(lambda p: p - _first_return(u, p, method)[0], bounds=(lo, hi),
                            method="bounded", options={"xatol": 1e-9})
        at[o] = r.x
        return -r.fun

    width = 0.1
    for _ in range(6):                                 # widen the bracket until it holds
        lo, hi = psi - 0.2 - 2 * width, psi + 0.2 + 2 * width
        try:
            o = brentq(lambda x: excess(x, lo, hi), om - width, om + width, xtol=1e-10)
            break
        except ValueError:
            width *= 2
    else:
        raise RuntimeError(f"no fold of cycles near Omega2 = {om} at eps = {v['eps']}, vs = {v['vs']}")
    p = at[o] if o in at else psi
    _, period, top = _first_return({**v, "Omega2": o}, p, method)
    return {"vs": v["vs"], "eps": v["eps"], "Omega2": o, "psi": p, "period": period,
            "bit_speed_max": top}


@cached(engine=False)          # scipy only: kept when contin changes
def scipy_path(q: float, vss: tuple, guess: tuple, source: str) -> list[dict]:
    """The scipy folds along ``eps = q vs^2``, each from the secant prediction (in log vs)
    of the two before (LSODA: the small eps are stiff)."""
    out = []
    om, psi = guess
    for vs in vss:
        if len(out) >= 2:
            a, b = out[-2], out[-1]
            s = math.log(vs / b["vs"]) / math.log(b["vs"] / a["vs"])
            om, psi = b["Omega2"] + s * (b["Omega2"] - a["Omega2"]), b["psi"] + s * (b["psi"] - a["psi"])
        elif out:
            om, psi = out[-1]["Omega2"], out[-1]["psi"]
        out.append(_scipy_fold({"eps": q * vs * vs, "vs": vs}, om, psi, "LSODA"))
    return out


#: the computations' source: part of every cache key (figures.cache hashes contin/, models/
#: and data.py, not this file); the drawing and the report text may change without it
SOURCE = hashlib.sha256("".join(
    [inspect.getsource(f) for f in (contin_member, contin_creep_member, coulomb, hopf_member, _first_return, _scipy_fold,
                                    scipy_path)] + [repr(BASE)]).encode()).hexdigest()[:16]


def hopf_root(vs: float, q: float) -> float:
    """The root of c1 + Tb'(Omega2) = 0 above the weakening's steepest part (Tb' by a
    complex step of the model's friction law)."""
    from scipy.optimize import brentq
    from contin.models import drillstring_smooth
    v = {**BASE, "eps": q * vs * vs, "vs": vs}
    slope = lambda w: drillstring_smooth.friction(complex(w, 1e-30), v).imag / 1e-30
    return brentq(lambda w: BASE["c1"] + slope(w), 2 * vs, 10 * vs + 3, xtol=1e-14)


# ------------------------------------------------------------------ numbers
def aitken(x: list[float]) -> float:
    """Limit of the last three terms of a sequence taken at geometric vs (F0 + a vs^p)."""
    f1, f2, f3 = x[-3:]
    d1, d2 = f2 - f1, f3 - f2
    return f3 - d2 * d2 / (d2 - d1) if d2 != d1 else math.nan


def log_fit(members: list[dict]) -> float:
    """The limit F0 of F = F0 + vs (a + b ln(1/vs)) through three members (the form path B's
    distances follow: d/vs grows linearly in ln(1/vs))."""
    v = np.array([m["vs"] for m in members])
    M = np.column_stack([np.ones(3), v, v * np.log(1 / v)])
    return float(np.linalg.solve(M, [m["Omega2"] for m in members])[0])


def orders(members: list[dict], key: str, ref: dict) -> list[float]:
    """Local orders in vs of the distances |m[key] - ref[key]| between successive members."""
    d = [abs(m[key] - ref[key]) for m in members]
    v = [m["vs"] for m in members]
    return [math.log(d[i] / d[i + 1]) / math.log(v[i] / v[i + 1]) for i in range(len(d) - 1)]


def numbers(quick: bool = False) -> dict:
    """Every number of the figure and of its report section."""
    N = {"coulomb": coulomb(SOURCE)}
    vss = QUICK_VS if quick else CONTIN_VS
    N["contin_A"], start = [], START
    for vs in vss:                    # the fold rises as vs falls: start below the last one
        N["contin_A"].append(contin_member(vs, PATHS["A"], "physical", start, SOURCE,
                                           A_MAX_STEPS.get(vs)))
        start = N["contin_A"][-1]["Omega2"] - 0.1
    pr = contin_member(vss[0], PATHS["A"], "printed", START, SOURCE)
    N["printed_check"] = {"vs": vss[0], "physical": N["contin_A"][0]["Omega2"], "printed": pr["Omega2"]}
    N["hopf_A"] = [(vs, hopf_member(vs, PATHS["A"], SOURCE), hopf_root(vs, PATHS["A"])) for vs in vss]
    if not quick:
        for name, q in PATHS.items():
            N[f"scipy_{name}"] = scipy_path(q, SCIPY_VS, GUESS[name], SOURCE)
        N["contin_B"] = [contin_creep_member(vs, PATHS["B"], start, B_TOLERANCE, SOURCE)
                         for vs, start in CONTIN_B]
        # where contin and scipy both run
        N["member_checks"] = [
            {"path": name, "vs": c["vs"], "contin": c["Omega2"], "scipy": sc["Omega2"]}
            for name in PATHS for c in N[f"contin_{name}"] for sc in N[f"scipy_{name}"]
            if c["vs"] == sc["vs"]]
        for name in PATHS:
            ms = N[f"scipy_{name}"]
            N[f"aitken_{name}"] = aitken([m["Omega2"] for m in ms][-3:])
            N[f"logfit_{name}"] = [log_fit(ms[i:i + 3]) for i in range(len(ms) - 2)]
    return N


# ------------------------------------------------------------------ the figure
def _diff(members: list[dict], key: str, ref: dict) -> np.ndarray:
    return np.array([m[key] - ref[key] for m in members])


def smooth_figure(ctx) -> list[str]:
    """(a) the fold of cycles along the two paths against the Coulomb fold; (b) the
    distances of the fold, the fold cycle's period and its largest bit speed."""
    N = numbers(ctx.quick)
    ref = N["coulomb"]
    fig, axs = plt.subplots(1, 2, figsize=(10.0, 4.0), layout="constrained")
    ax = axs[0]
    ax.axhline(ref["Omega2"], color="k", lw=1.0, ls=":")
    ax.text(0.2, ref["Omega2"] + 0.04, rf"Coulomb fold $\Omega_2^*$ = {ref['Omega2']:.6f}",
            fontsize=8, ha="left", va="bottom")
    # scipy's hollow markers first, contin's smaller filled ones on top (both show where
    # both run)
    series = [("scipy_A", "o", "#1d4f91", False, r"A: $\varepsilon = v_s^2$, scipy"),
              ("contin_A", "o", "#1d4f91", True, r"A: $\varepsilon = v_s^2$, contin"),
              ("scipy_B", "s", "#c8372d", False, r"B: $\varepsilon = v_s^2/25$, scipy"),
              ("contin_B", "s", "#c8372d", True, r"B: $\varepsilon = v_s^2/25$, contin")]
    for key, mk, col, filled, lab in series:
        if key not in N:
            continue
        ms = N[key]
        vs = [m["vs"] for m in ms]
        ax.plot(vs, [m["Omega2"] for m in ms], marker=mk, color=col, ls="-", lw=1.0,
                mfc=col if filled else "white", ms=4 if filled else 7, label=lab)
        for key2, ls_ in (("period", "-"), ("bit_speed_max", "--")):
            d = np.abs(_diff(ms, key2, ref))
            axs[1].plot(vs, d, marker=mk, color=col, ls=ls_, lw=0.9, ms=2.5 if filled else 4.5,
                        mfc=col if filled else "white")
        axs[1].plot(vs, np.abs(_diff(ms, "Omega2", ref)), marker=mk, color=col, ls=":", lw=1.4,
                    mfc=col if filled else "white", ms=4 if filled else 7)
    from matplotlib.ticker import FixedLocator, NullFormatter, NullLocator
    for a in axs:
        a.set_xscale("log")
        a.set_xlim(0.044, 0.75)
        a.xaxis.set_major_locator(FixedLocator([0.05, 0.07, 0.1, 0.15, 0.2, 0.3, 0.4, 0.6]))
        a.xaxis.set_major_formatter(lambda x, pos: f"{x:g}")
        a.xaxis.set_minor_locator(NullLocator())
        a.xaxis.set_minor_formatter(NullFormatter())
    if "logfit_B" in N:
        ax.annotate(rf"B extrapolated to $v_s \to 0$ by $F_0 + v_s(a + b\ln(1/v_s))$: {N['logfit_B'][-1]:.4f}",
                    xy=(0.046, N["logfit_B"][-1]), xytext=(0.06, 5.6), fontsize=8, color="#c8372d",
                    arrowprops=dict(arrowstyle="->", color="#c8372d", lw=0.8))
        ax.plot([0.046], [N["logfit_B"][-1]], marker="*", color="#c8372d", ms=9, clip_on=False)
    ax.set_xlabel(r"velocity scale $v_s$ (rad/s)")
    ax.set_ylabel(r"fold of cycles $\Omega_2$ (rad/s)")
    ax.set_title(r"(a) fold of cycles of the smooth model", loc="left")
    ax.legend(loc="upper left", fontsize=8)
    b = axs[1]
    b.set_yscale("log")
    x = np.array([0.05, 0.7])
    b.plot(x, 2.0 * x, color="0.5", lw=0.8)
    b.text(0.6, 1.3, r"$\propto v_s$", fontsize=8, color="0.4")
    from matplotlib.lines import Line2D
    b.legend(handles=[Line2D([], [], color="k", ls=":", lw=1.4, label=r"$|\Omega_2 - \Omega_2^*|$"),
                      Line2D([], [], color="k", ls="-", lw=0.9, label="|period - 5.7258 s|"),
                      Line2D([], [], color="k", ls="--", lw=0.9, label="|max bit speed - 11.341|")],
             loc="lower right", fontsize=8)
    b.set_ylim(0.004, 10.0)
    b.set_xlabel(r"velocity scale $v_s$ (rad/s)")
    b.set_ylabel("distance to the Coulomb fold cycle")
    b.set_title("(b) distances (blue: path A, red: path B)", loc="left")
    fig.suptitle(r"Smooth friction $T_b = (T_{bd} + (T_{bs} - T_{bd})e^{-\sqrt{w^2+\varepsilon^2}/v_s})"
                 r"\tanh(w/\varepsilon)$ towards Coulomb ($J_1$ = 374, $c_1$ = 42, $k_1$ = 473, "
                 r"$k_2$ = 0, physical)" + (" [quick]" if ctx.quick else ""), fontsize=9.5)
    return save(fig, ctx.out, "smooth", ctx.formats)


def report_lines(ctx, image: str | None = None) -> list[str]:
    """The report's section on the smooth model (for ``figures.report.write_report``:
    ``r.extend(report_lines(ctx, img("smooth")))``); ``image``: the figure's Markdown."""
    N = numbers(ctx.quick)
    ref = N["coulomb"]
    f = lambda x, d=10: f"{x:.{d}g}"
    r = ["## 8. The smooth-friction drill-string towards the Coulomb fold (issue 10; docs/smooth-friction.md)\n"]
    if image:
        r += [image + "\n", "*The fold of cycles of `drillstring-smooth` along eps = vs² (A) and eps = vs²/25 (B), "
              "and its distances to the Coulomb fold cycle.*\n"]
    r += [f"Coulomb fold (contin, `locate_fold`): Omega2* = {f(ref['Omega2'])}, period "
          f"{f(ref['period'])} s, largest bit speed {f(ref['bit_speed_max'])} rad/s. Fold of cycles of "
          "`drillstring-smooth` (physical; printed gives the same for k2 = 0: at vs = "
          f"{N['printed_check']['vs']:g} {f(N['printed_check']['printed'])} against "
          f"{f(N['printed_check']['physical'])}):\n",
          "| path | vs | eps | source | Omega2 (fold of cycles) | - Omega2* | period - Coulomb | max speed - Coulomb |",
          "|---|---|---|---|---|---|---|---|"]
    rows = []
    for name in PATHS:
        rows += [(name, "contin", m) for m in N.get(f"contin_{name}", [])]
        rows += [(name, "scipy", m) for m in N.get(f"scipy_{name}", [])]
    for name, src, m in rows:
        r.append(f"| {name} | {m['vs']:.6g} | {m['eps']:.4g} | {src} | {f(m['Omega2'])} | "
                 f"{m['Omega2'] - ref['Omega2']:+.4f} | {m['period'] - ref['period']:+.4f} | "
                 f"{m['bit_speed_max'] - ref['bit_speed_max']:+.4f} |")
    r.append("")
    r.append("Hopf points on path A, contin / root of c1 + Tb'(Omega2) = 0: " +
             ", ".join(f"vs = {vs:g}: {f(h, 12)} / {f(z, 12)}" for vs, h, z in N["hopf_A"]) + ".")
    if "member_checks" in N:
        A, B = ([m["Omega2"] for m in N[f"scipy_{k}"]] for k in ("A", "B"))
        r.append("contin against scipy where both run: " + "; ".join(
            f"path {c['path']}, vs = {c['vs']:g}: {f(c['contin'], 12)} / {f(c['scipy'], 12)} "
            f"({c['contin'] - c['scipy']:+.1e})" for c in N["member_checks"]) +
            f". Path B by contin with the object `oscillation-creep` (the creep phase, bit speed below "
            f"3 eps, a segment of its own) at integration tolerance {B_TOLERANCE:g}.")
        r.append("")
        r.append("Observed local orders in vs of the distances, ln(d_i/d_i+1)/ln(vs_i/vs_i+1), between successive "
                 "scipy members: " + "; ".join(
                     f"{name} {lab} " + ", ".join(f"{o:.2f}" for o in orders(N[f'scipy_{name}'], key, ref))
                     for name in PATHS for key, lab in (("Omega2", "fold"), ("period", "period"),
                                                        ("bit_speed_max", "max speed"))) + ".")
        r.append("")
        fits = N["logfit_B"]
        b1, b2 = fits[-2], fits[-1]
        r.append(f"**Limit.** The two paths bracket Omega2* = {f(ref['Omega2'], 6)} from both sides, and both "
                 f"distances shrink as vs falls: {f(A[-1], 6)} (A) < Omega2* < {f(B[-1], 6)} (B) at vs = "
                 f"{SCIPY_VS[-1]:.4g}. Path B's distances follow d = vs (a + b ln(1/vs)) (d/vs grows linearly in "
                 "ln(1/vs)); that form through successive triples of its members extrapolates to " +
                 ", ".join(f"{f(x, 6)} ({x - ref['Omega2']:+.4f})" for x in fits) +
                 f". Extrapolated limit: {f(b2, 5)} ± {abs(b2 - b1):.3f} (the change between the last two fits as "
                 f"the tolerance), {'which contains' if abs(b2 - ref['Omega2']) <= abs(b2 - b1) else 'which does NOT contain'} "
                 f"Omega2* (distance {abs(b2 - ref['Omega2']):.4f}). (A power law, Aitken, gives {f(aitken(B[:3]), 4)} "
                 f"from the first three and {f(N['aitken_B'], 4)} from the last three: it misses the logarithm.) Path A "
                 "is not in its asymptotic regime: its distance stalls near 0.148 for 0.13 <= vs <= 0.2 before it "
                 f"shrinks again, and no extrapolation of it is claimed (Aitken: {f(N['aitken_A'], 4)}; the log form: "
                 f"{f(N['logfit_A'][-1], 4)}).")
    r.append("")
    return r
