"""Branch switching: start the branch that emanates from a located special point.

One front door, :func:`switch` (also ``contin.continuation.switch`` and ``contin switch``),
for three kinds of points (``SpecialPoint.label``):

``hopf`` (a fixed point)
    onto the periodic orbits born there.  From the Hopf point's normal form
    (:func:`contin.bifurcations.hopf.switching_data`: frequency ``omega``, eigenvector ``q``,
    first Lyapunov coefficient ``l1``, crossing speed ``alpha1``) the first-order cycle
    ``x* + dx dmu + 2 Re(z q e^{i phi})`` with ``|z|^2 = -alpha1 dmu / (omega l1)`` at the
    distance ``dmu`` (on the side ``sign(-alpha1 l1)`` where the cycles exist) that gives the
    requested amplitude; its crossing of the cycle object's Poincare section and the period
    ``2 pi / omega`` start the shooting of the model's smooth cycle object (one segment in
    the fixed point's mode ending on a section), which is then continued.
``period-doubling`` (a cycle)
    onto the doubled cycle: the cycle object whose signature is the original's repeated
    twice (declared by the model, or derived: ``<object>-doubled``).  At the flip point the
    original orbit, run twice, solves the doubled shooting system, whose Jacobian there has a
    two-dimensional null space: the tangent of the original branch (the same in both copies)
    and the new direction (opposite in the two copies).  The new direction is the projection
    onto that null space of the eigenvector ``v`` of the monodromy's multiplier -1 (``+v`` in
    the first copy, ``-v`` in the second); the start state is perturbed along it, both signs,
    and solved with the distance along it fixed.  (Both signs give the same doubled orbit,
    its two halves exchanged; this is checked.)
``branch-point`` (a fixed point: ``det f_x = 0`` with ``f_p`` in the range of ``f_x``)
    onto the other branch of equilibria, by the algebraic branch-switching of Keller: with
    ``phi1, phi2`` a basis of the two-dimensional null space of ``G_y = [f_x f_p]`` and
    ``psi`` its left null vector, the tangents ``a phi1 + b phi2`` of the branches through the
    point solve the algebraic bifurcation equation ``c11 a^2 + 2 c12 a b + c22 b^2 = 0``,
    ``c_ij = psi^T G_yy[phi_i, phi_j]`` (exact second derivatives,
    :meth:`contin.problems.base.Problem.second_derivatives`); of its two roots, the one that
    is not the tangent of the branch the point was located on (``branch=``) is followed, on
    both sides of the point where the parameter interval allows.

The engine knows no particular model: everything comes from the model's declaration and
the problems' residuals.  Points of other kinds are refused (:class:`OptionError`) with the
kinds that can be switched at.
"""
from __future__ import annotations

import dataclasses
import math
import numbers

import casadi as ca
import numpy as np

from . import continuation as cont
from . import pseudo_arclength as pal
from .branch import Branch, SpecialPoint
from .bifurcations import fold as fold_mod
from .bifurcations import hopf as hopf_mod
from .bifurcations import period_doubling as pd_mod
from .errors import ConvergenceError, NoSolution, OptionError, ParameterError
from .flow import IntegrationOptions
from .model import CycleObject, FixedPointObject, HybridModel
from .options import ContinuationOptions
from .system import System

__all__ = ["switch", "SWITCHABLE", "doubled_object", "hopf_cycle_object"]

#: labels a branch can be switched at, and onto what
SWITCHABLE = {"hopf": "the periodic orbits born at a Hopf point of a fixed point",
              "period-doubling": "the doubled cycle (its signature run twice)",
              "branch-point": "the other branch of fixed points through a branch point"}
#: a null space is taken as two-dimensional where the smallest singular value of the
#: Jacobian is below this times the largest
NULL_TOL = 1e-6


def _refuse(point: SpecialPoint, why: str) -> OptionError:
    known = "; ".join(f"{k} (onto {v})" for k, v in SWITCHABLE.items())
    return OptionError(f"switch: cannot switch at the {point.label!r} point of "
                       f"{point.object or 'an unknown object'}: {why}; points that can be "
                       f"switched at: {known}")


def _check_point(model: HybridModel, point) -> None:
    if not isinstance(point, SpecialPoint):
        raise OptionError(f"switch: point must be a SpecialPoint (from Branch.special_points() "
                          f"or continuation.locate), got {type(point).__name__}")
    if point.label not in SWITCHABLE:
        raise _refuse(point, "no branch switching data for this kind of point")
    if point.object not in model.objects:
        raise ParameterError(f"switch: the point's object {point.object!r} is not an object of "
                             f"model {model.name} (known: {', '.join(model.objects)})")
    if not point.free or point.free[0] not in model.parameters:
        raise OptionError(f"switch: the point has no continuation parameter of model "
                          f"{model.name} (free: {point.free})")
    if len(point.free) > 1:
        raise _refuse(point, f"it lies on a curve in {', '.join(point.free)}; switch at a point "
                             f"of a one-parameter branch")
    n = _unknowns(model, point.object)
    u = np.asarray(point.u, float)
    if u.size != n or not np.all(np.isfinite(u)):
        raise OptionError(f"switch: the point's unknowns (size {u.size}) do not fit object "
                          f"{point.object} of model {model.name} ({n} unknowns)")


def _unknowns(model: HybridModel, obj: str) -> int:
    decl = model.objects[obj]
    n = len(model.state_names)
    if isinstance(decl, FixedPointObject):
        return n
    if isinstance(decl, CycleObject):
        return len(model.signature(decl)) * (n + 1)
    return -1


def _interval(model: HybridModel, point: SpecialPoint, start: float, stop, bounds, side: int,
              what: str) -> tuple[float, float]:
    """The interval ``[lo, hi]`` of the point's parameter the switched branch is followed
    over: ``bounds``, else from the start value ``start`` to ``stop``, which must lie on the
    side ``side`` (0: either)."""
    param = point.free[0]
    q = model.parameters[param]
    if bounds is not None:
        lo, hi = cont._interval(model, param, bounds, "switch")
        if not lo - 1e-12 * max(1, abs(lo)) <= start <= hi + 1e-12 * max(1, abs(hi)):
            raise OptionError(f"switch: bounds of {param} ({lo:.10g}, {hi:.10g}) must contain the "
                              f"start of the switched branch, {param}={start:.10g}")
        return lo, hi
    if stop is None:
        raise OptionError(f"switch: stop is required (the value of {param} where the switched "
                          f"branch ends), or bounds=(low, high)")
    if isinstance(stop, (bool, np.bool_)) or not isinstance(stop, numbers.Real):
        raise OptionError(f"switch: stop must be a number (a value of {param}), got {stop!r}")
    stop = q.check(float(stop))
    _values(model, point, **{param: stop})
    if stop == start:
        raise OptionError(f"switch: stop={stop:.10g} is where the switched branch starts")
    if side and (stop - start) * side <= 0:
        raise OptionError(f"switch: {what} exists at {'higher' if side > 0 else 'lower'} "
                          f"{param} (its first point: {param}={start:.10g}); stop={stop:.10g} "
                          f"lies on the other side of the point (give bounds=(low, high), on the "
                          f"command line --from A, to follow it through a turning point)")
    return min(start, stop), max(start, stop)


def _values(model: HybridModel, point: SpecialPoint, **change: float) -> dict[str, float]:
    vals = {k: v for k, v in point.parameters.items() if k in model.parameters}
    vals.update(change)
    return model.validate(vals)


def _amplitude(amplitude, default: float) -> float:
    if amplitude is None:
        return default
    if isinstance(amplitude, bool) or not isinstance(amplitude, (int, float)) \
            or not math.isfinite(amplitude) or amplitude <= 0:
        raise OptionError(f"switch: amplitude must be a positive finite number, got {amplitude!r}")
    return float(amplitude)


def _meta(b: Branch, point: SpecialPoint, **facts) -> Branch:
    """``b.meta["switched_from"]``: the point and the facts of the switch (JSON: numbers as
    floats, a non-finite one as None)."""
    def plain(v):
        if isinstance(v, (bool, str)) or v is None:
            return v
        v = float(v)
        return v if math.isfinite(v) else None

    b.meta["switched_from"] = {"label": point.label, "object": point.object,
                               "param": point.free[0], "value": float(point.value),
                               **{k: plain(v) for k, v in facts.items()}}
    return b


# ---------------------------------------------------------------------- Hopf -> cycles
def hopf_cycle_object(model: HybridModel, mode: str, obj: str | None = None) -> str:
    """The smooth cycle object a Hopf point of a fixed point in ``mode`` switches onto:
    ``obj`` (checked), else the model's only cycle object with one segment in ``mode``
    ending on a Poincare section."""
    def smooth(name: str) -> bool:
        d = model.objects[name]
        if not isinstance(d, CycleObject):
            return False
        sig = model.signature(d)
        return len(sig) == 1 and sig[0][0] == mode and model.surfaces[sig[0][1]].section

    if obj is not None:
        if obj not in model.objects:
            raise ParameterError(f"switch: unknown object {obj!r} for model {model.name}; "
                                 f"known: {', '.join(model.objects)}")
        if not smooth(obj):
            raise OptionError(f"switch: object {obj!r} is not a smooth cycle of mode {mode} (a "
                              f"CycleObject with segments=[({mode!r}, section)], the section "
                              f"declared by HybridModel.add_section)")
        return obj
    found = [n for n in model.objects if smooth(n)]
    if not found:
        raise OptionError(f"switch: model {model.name} declares no smooth cycle object of mode "
                          f"{mode} to switch onto at a Hopf point: declare one as "
                          f"CycleObject(name, segments=[({mode!r}, section)]) with a Poincare "
                          f"section (HybridModel.add_section) the orbits cross")
    if len(found) > 1:
        raise OptionError(f"switch: model {model.name} declares several smooth cycle objects of "
                          f"mode {mode} ({', '.join(found)}); choose one with obj=")
    return found[0]


def _from_hopf(model, point, stop, obj, amplitude, bounds, options, integration) -> Branch:
    decl = model.objects[point.object]
    if not isinstance(decl, FixedPointObject):
        raise _refuse(point, f"its object {point.object} is not a fixed point")
    cyc = hopf_cycle_object(model, decl.mode, obj)
    param = point.free[0]
    k = model.index(param)
    p0 = model.pvec(_values(model, point))
    x0 = np.asarray(point.u, float)
    f = model.vector_field(decl.mode)
    try:
        sw = hopf_mod.switching_data(f, x0, p0, k)
    except ConvergenceError as e:
        raise _refuse(point, f"no Hopf normal form there ({e})") from None
    nf = sw["normal_form"]
    if not (math.isfinite(nf.l1) and math.isfinite(nf.alpha1)) or nf.alpha1 == 0 \
            or abs(nf.l1) < 1e-10 * max(1.0, float(np.max(np.abs(x0)))):
        raise _refuse(point, f"the Hopf point is degenerate (first Lyapunov coefficient "
                             f"{nf.l1:.3g}, crossing speed {nf.alpha1:.3g}): the cycles' side is "
                             f"not decided at first order")
    side = int(sw["side"])
    # amplitude h of the first cycle (largest distance from the equilibrium, first order):
    # 2 |z| max_phi |Re(q e^{i phi})| = h
    phases = np.linspace(0, 2 * np.pi, 721)
    reach = float(np.max(np.linalg.norm(np.real(np.outer(nf.q, np.exp(1j * phases))), axis=0)))
    h = _amplitude(amplitude, 1e-2 * max(1.0, float(np.max(np.abs(x0)))))
    z2 = (h / (2 * reach)) ** 2
    dmu = -nf.omega * nf.l1 * z2 / nf.alpha1
    pstart = point.value + dmu
    lo, hi = _interval(model, point, pstart, stop, bounds, side,
                       f"the cycle branch of {cyc} born at the Hopf point {param}={point.value:.10g}")
    values = _values(model, point, **{param: pstart})
    surf = model.surfaces[model.signature(model.objects[cyc])[0][1]]
    g = ca.Function("g", [model.x, model.psym], [surf.guard])
    pv = model.pvec(values)
    try:
        xs, T = hopf_mod.cycle_start(nf, dmu, lambda x: float(g(x, pv)), surf.direction)
    except ValueError as e:
        raise NoSolution(f"switch: the cycle of amplitude {h:g} born at the Hopf point "
                         f"{param}={point.value:.10g} does not cross section {surf.name} of "
                         f"{cyc} ({e})") from None
    prob = cont.problem(model, cyc, integration)
    try:
        system, y0 = cont._start(prob, values, [param], options, u0=np.append(xs, T),
                                 spans={param: hi - lo})
    except NoSolution as e:
        raise NoSolution(f"switch: no cycle of {cyc} near the first-order cycle of amplitude "
                         f"{h:g} at {param}={pstart:.10g} ({e}); try another amplitude") from None
    # the solution must be the cycle born here: its section point about as far from the
    # equilibrium as the first-order cycle's, its period near 2 pi / omega
    base = nf.x + nf.dx * dmu
    want = float(np.linalg.norm(xs - base))
    got = float(np.linalg.norm(y0[: len(xs)] - base))
    Tgot = float(y0[len(xs)])
    if not (0.3 * want <= got <= 3 * want and abs(Tgot - T) <= 0.3 * T):
        raise NoSolution(f"switch: Newton's method left the cycle born at the Hopf point "
                         f"(its point on the section at distance {got:.3g} from the equilibrium "
                         f"for {want:.3g} at first order, period {Tgot:.6g} for {T:.6g}); try a "
                         f"smaller amplitude")
    final, tr = cont._run(system, y0, float(side), [(lo, hi)], options)
    b = cont._make_branch(final, tr)
    return _meta(b, point, to=cyc, amplitude=h, start=pstart, l1=nf.l1, alpha1=nf.alpha1,
                 frequency=nf.omega, criticality=nf.criticality)


# ---------------------------------------------------------------------- doubling

def _accept(system: System, z: np.ndarray, border, options: ContinuationOptions,
            what: str) -> tuple[System, np.ndarray]:
    """A first point ``z`` of a switched branch (solved with ``border``), its integration
    re-planned until it meets the tolerance (re-solved with the same border) and refused if
    virtual (a terminal monitor or a watch not positive), as the start of any branch is."""
    for _ in range(2 * cont.REFINEMENTS + 1):
        _, _, M, _, X = system.evaluate(z)
        prob = system.problem
        finer = cont.planned(prob, z[: system.n_u], system.params(z), X)
        if finer is None:
            break
        system = System(finer, system.model.pdict(system.params(z)), system.free,
                        system.pinned, system.spans)
        try:
            z, *_ = pal.newton(system, z, border, options.newton_tol, 4 * options.max_newton)
        except ConvergenceError as e:
            raise NoSolution(f"switch: {what} is lost when its integration is refined ({e})") \
                from None
    else:
        raise NoSolution(f"switch: the integration of {what} does not meet its tolerance after "
                         f"{cont.REFINEMENTS} refinements (IntegrationOptions.tolerance)")
    for mon, v in zip(system.monitors, M):
        if mon.terminal and not v > 0:
            raise NoSolution(f"switch: {what} is virtual ({mon.message})")
    for w, v in zip(system.problem.watches, pal.watch_values(system, X)):
        if not v > 0:
            raise NoSolution(f"switch: {what} is virtual ({w.message})")
    return system, z


def _direction(system: System, z: np.ndarray, away: np.ndarray) -> float:
    """The sign of the parameter's change along the branch through ``z`` leaving the special
    point in the direction ``away`` (the continuation's own tangent at ``z``, oriented)."""
    _, J, _, _, _ = system.evaluate(z)
    t = pal.tangent(J, system.scale, None)
    if t @ (away / system.scale) < 0:
        t = -t
    k = system.n_u
    if t[k] == 0:
        raise NoSolution("switch: the switched branch leaves the point at a constant parameter "
                         "value (it cannot be oriented by the parameter)")
    return float(np.sign(t[k]))


def doubled_object(model: HybridModel, obj: str) -> tuple[HybridModel, str]:
    """The model and the name of the cycle object whose signature is ``obj``'s run twice:
    the model's own where it declares one, else a copy of the model with a derived
    ``CycleObject(f"{obj}-doubled", segments=signature * 2)`` (same guess and ``detect``)."""
    decl = model.objects[obj]
    sig = model.signature(decl)
    for name, d in model.objects.items():
        if isinstance(d, CycleObject) and model.signature(d) == sig * 2:
            return model, name
    name = f"{obj}-doubled"
    while name in model.objects:
        name += "'"
    new = model.with_values(**model.values)
    new.add_object(CycleObject(name, segments=list(sig * 2), guess=decl.guess, detect=decl.detect))
    return new, name


def _perturbed(system, ystar: np.ndarray, direction: np.ndarray, eps: float, options,
               accept) -> list:
    """The solutions at distance ``+eps`` and ``-eps`` from ``ystar`` along ``direction``
    (Newton's method bordered by that distance), each None where Newton fails or
    ``accept(z, sign)`` refuses it."""
    out = []
    for sign in (1.0, -1.0):
        try:
            z, *_ = pal.newton(system, ystar + sign * eps * direction,
                               _border(direction, ystar, sign * eps), options.newton_tol,
                               4 * options.max_newton)
        except ConvergenceError:
            out.append(None)
            continue
        out.append(z if accept(z, sign) else None)
    return out


def _border(direction: np.ndarray, y0: np.ndarray, eps: float):
    """Border ``direction . (y - y0) = eps`` for :func:`pseudo_arclength.newton`."""
    return lambda z, M, Mj: (float(direction @ (z - y0)) - eps, direction)


def _from_doubling(model, point, stop, obj, amplitude, bounds, options, integration) -> Branch:
    decl = model.objects[point.object]
    if not isinstance(decl, CycleObject):
        raise _refuse(point, f"its object {point.object} is not a cycle")
    param = point.free[0]
    values = _values(model, point)
    # the flip point refined on the original problem (regular there: the multiplier is -1)
    prob1 = cont.problem(model, point.object, integration)
    try:
        sys1, y1 = cont._start(prob1, values, [param], options, u0=np.asarray(point.u, float))
    except NoSolution as e:
        raise NoSolution(f"switch: could not refine the period doubling at {param}="
                         f"{point.value:.10g} ({e})") from None
    prob1 = sys1.problem
    u1 = y1[: sys1.n_u]
    p1 = sys1.params(y1)
    # the eigenvector of the multiplier -1 (full monodromy, at the orbit's start)
    S = np.array(prob1.pointdata(u1, p1)[4])
    flow = np.array(model.vector_field(prob1.segment_modes[0])(u1[: len(model.state_names)], p1)).ravel()
    data = pd_mod.DETECTOR.switching_data(S, flow)
    mu = data["multiplier"]
    if abs(mu + 1) > 1e-4:
        raise _refuse(point, f"its multiplier nearest -1 is {mu:.6g}")
    v = data["eigenvector"]
    if obj is None:
        model2, obj2 = doubled_object(model, point.object)
    else:
        if obj not in model.objects or model.signature(model.objects[obj]) != \
                model.signature(decl) * 2:
            raise OptionError(f"switch: object {obj!r} is not a cycle of model {model.name} whose "
                              f"segments are those of {point.object} twice")
        model2, obj2 = model, obj
    prob2 = cont.problem(model2, obj2, integration, plan=tuple(prob1.plan) * 2)
    pstar = float(p1[model.index(param)])
    sys2 = System(prob2, values, [param], spans={param: 1.0})
    ystar = sys2.pack(np.concatenate([u1, u1]), p1)
    _, J, _, _, _ = sys2.evaluate(ystar)
    _, s, Vt = np.linalg.svd(J)
    if not s[-1] <= NULL_TOL * s[0]:
        raise _refuse(point, f"the doubled shooting system is regular there (smallest singular "
                             f"value {s[-1] / s[0]:.2g} of the largest): not a flip point")
    N = Vt[-2:].T                                   # basis of the two-dimensional null space
    nu = len(u1)
    n = len(model.state_names)
    e = np.zeros(sys2.dim)
    e[:n], e[nu:nu + n] = v, -v                      # +v in the first copy, -v in the second
    phi = N @ (N.T @ e)
    if np.linalg.norm(phi) < 1e-3 * np.linalg.norm(e):
        raise NoSolution("switch: the eigenvector of the multiplier -1 is not a direction of "
                         "the doubled orbit's null space (the flip point is degenerate)")
    phi /= np.linalg.norm(phi)
    eps = _amplitude(amplitude, 0.02 * max(1.0, float(np.max(np.abs(u1)))))
    # a doubled orbit whose two copies differ (not the original orbit run twice)
    sols = _perturbed(sys2, ystar, phi, eps, options,
                      lambda z, sign: float(np.linalg.norm(z[:nu] - z[nu:2 * nu])) > 0.25 * math.sqrt(2) * eps)
    sign = 1.0
    if sols[0] is None:
        sols, sign = sols[::-1], -1.0
    z = sols[0]
    if z is None:
        raise NoSolution(f"switch: no doubled orbit of {obj2} at distance {eps:g} from the period "
                         f"doubling at {param}={pstar:.10g} (the corrector returned to the "
                         f"original cycle or failed); try another amplitude")
    swap = math.nan
    if sols[1] is not None:       # the other sign: the same orbit, its halves exchanged
        w = sols[1]
        swap = float(np.max(np.abs(np.concatenate([w[nu:2 * nu], w[:nu]]) - z[:2 * nu])))
    pz = float(sys2.params(z)[model.index(param)])
    side = int(np.sign(pz - pstar))
    lo, hi = _interval(model, point, pz, stop, bounds, side,
                       f"the doubled cycle {obj2} born at the period doubling {param}={pstar:.10g}")
    system, y0 = _accept(sys2, z, _border(phi, ystar, float(phi @ (z - ystar))), options,
                         f"the first doubled orbit of {obj2}")
    direction = _direction(system, y0, sign * phi)
    final, tr = cont._run(system, y0, direction, [(lo, hi)], options)
    # the branch starts at the flip point: the original orbit run twice
    start = np.append(np.concatenate([u1, u1]), pstar)
    tr = pal.Trace([start] + tr.Y, [0] + tr.newton_iterations,
                   [pal.Event(0, "period-doubling", "", "smooth", False,
                              f"period doubling of {point.object}: the doubled orbit branches "
                              f"off here")]
                   + [dataclasses.replace(ev, index=ev.index + 1) for ev in tr.events],
                   tr.stop_reason, tr.tangent, tr.stop_kind)
    b = cont._make_branch(final, tr)
    return _meta(b, point, to=obj2, amplitude=eps, multiplier=float(mu.real), start=pz,
                 halves_exchanged=swap)


# ---------------------------------------------------------------------- branch points
def _known_tangent(branch: Branch, point: SpecialPoint, param: str) -> np.ndarray:
    i = point.index
    if not 0 <= i < len(branch) or branch.object != point.object:
        raise OptionError(f"switch: point {i} of object {point.object} is not a point of the "
                          f"branch given (object {branch.object}, {len(branch)} points)")
    Y = np.hstack([branch.U, branch.values(param)[:, None]])
    if not np.allclose(Y[i], np.append(point.u, point.value), rtol=1e-9, atol=1e-12):
        raise OptionError(f"switch: the branch given does not hold the point at row {i}")
    a, b = max(i - 1, 0), min(i + 1, len(branch) - 1)
    t = Y[b] - Y[a]
    if not np.linalg.norm(t) > 0:
        raise OptionError("switch: the branch given has no neighbours of the point")
    return t / np.linalg.norm(t)


def _abe_tangents(system: System, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The two tangents (unit, unscaled) of the branches through the branch point ``y``
    (:func:`contin.bifurcations.fold.branch_tangents` with the problem's exact second
    derivatives)."""
    _, J, _, _, _ = system.evaluate(y)
    d = system.dim
    H = np.array(system.problem.second_derivatives(tuple(system.free_idx))(
        y[: system.n_u], system.params(y))).reshape(system.n_eq, d, d)
    try:
        return fold_mod.branch_tangents(J, H, NULL_TOL)
    except ValueError as e:
        raise OptionError(f"switch: {e}") from None


def _join_halves(back: pal.Trace | None, middle: np.ndarray, ahead: pal.Trace | None,
                 event: pal.Event) -> tuple[pal.Trace, int]:
    parts_Y, its, events, reasons = [], [], [], []
    nb = 0
    if back is not None:
        nb = len(back.Y)
        parts_Y += back.Y[::-1]
        its += back.newton_iterations[::-1]
        events += [dataclasses.replace(e, index=nb - 1 - e.index) for e in back.events]
        reasons.append(f"one side: {back.stop_reason}")
    parts_Y.append(middle)
    its.append(0)
    events.append(dataclasses.replace(event, index=nb))
    if ahead is not None:
        parts_Y += ahead.Y
        its += ahead.newton_iterations
        events += [dataclasses.replace(e, index=e.index + nb + 1) for e in ahead.events]
        reasons.append(f"other side: {ahead.stop_reason}")
    kind = "interrupted" if any(t is not None and t.stop_kind == "interrupted"
                                for t in (back, ahead)) else ""
    return pal.Trace(parts_Y, its, sorted(events, key=lambda e: e.index), "; ".join(reasons),
                     stop_kind=kind), nb


def _from_branch_point(model, point, stop, branch, amplitude, bounds, options,
                       integration) -> Branch:
    decl = model.objects[point.object]
    if not isinstance(decl, FixedPointObject):
        raise _refuse(point, "branch points of cycles are not switched at yet")
    if branch is None:
        raise OptionError("switch: at a branch point two branches cross; pass branch= (the "
                          "Branch the point was located on) so that the other one is followed")
    param = point.free[0]
    prob = cont.problem(model, point.object, integration)
    values = _values(model, point)
    system = System(prob, values, [param], spans={param: 1.0})
    ystar = system.pack(np.asarray(point.u, float))
    t1, t2 = _abe_tangents(system, ystar)
    known = _known_tangent(branch, point, param)
    c1, c2 = abs(t1 @ known), abs(t2 @ known)
    if max(c1, c2) < 0.8:
        raise NoSolution(f"switch: neither tangent of the branch point at {param}="
                         f"{point.value:.10g} is that of the branch given (cosines {c1:.3f}, "
                         f"{c2:.3f})")
    new = t2 if c1 >= c2 else t1
    eps = _amplitude(amplitude, 0.02 * max(1.0, float(np.max(np.abs(ystar)))))
    pstar = point.value
    # on the new branch, not fallen back onto the old one
    starts = _perturbed(system, ystar, new, eps, options,
                        lambda z, sign: np.linalg.norm(z - (ystar + sign * eps * new)) <= 0.5 * eps)
    pz = [None if z is None else float(z[-1]) for z in starts]
    lo, hi = _interval(model, point, pstar, stop, bounds, 0,
                       f"the other branch through the branch point {param}={pstar:.10g}")
    halves = []
    for z, p in zip(starts, pz):
        slack = 1e-12 * max(1.0, abs(lo), abs(hi))
        if z is None or not lo - slack <= p <= hi + slack or p == pstar:
            halves.append(None)
            continue
        away = np.sign(float(new @ (z - ystar))) * new
        sysz, y0 = _accept(system, z, _border(new, ystar, float(new @ (z - ystar))), options,
                           "the first point of the other branch")
        halves.append(cont._run(sysz, y0, _direction(sysz, y0, away), [(lo, hi)], options)[1])
    if all(h is None for h in halves):
        raise NoSolution(f"switch: the other branch through the branch point at {param}="
                         f"{pstar:.10g} does not enter [{lo:.10g}, {hi:.10g}] at distance "
                         f"{eps:g} (starts at {', '.join(f'{p:.6g}' for p in pz if p is not None)})")
    ev = pal.Event(0, "branch-point", "", "smooth", False,
                   f"branch point of {point.object}: the branch switched from crosses here")
    tr, seed = _join_halves(halves[1], ystar, halves[0], ev)
    b = cont._make_branch(system, tr, seed=seed)
    return _meta(b, point, amplitude=eps)


# ---------------------------------------------------------------------- front door
def switch(model: HybridModel, point: SpecialPoint, stop: float | None = None, *,
           branch: Branch | None = None, obj: str | None = None,
           amplitude: float | None = None, bounds: tuple[float, float] | None = None,
           options: ContinuationOptions | None = None,
           integration: IntegrationOptions | None = None) -> Branch:
    """The branch that emanates from a located special point, followed in the point's
    parameter up to ``stop``.

    Parameters
    ----------
    point : SpecialPoint
        A ``hopf`` point of a fixed point (onto the cycles born there), a
        ``period-doubling`` of a cycle (onto the doubled cycle) or a ``branch-point`` of a
        fixed point (onto the other branch).  From :meth:`Branch.special_points`,
        :func:`contin.continuation.locate` or a loaded branch file.
    stop : float
        The value of the point's parameter where the switched branch ends.  It must lie on
        the side the new branch leaves the point to (the message says which), unless
        ``bounds=(low, high)`` is given (e.g. to follow a subcritical cycle branch through
        its fold of cycles).
    branch : Branch
        Required at a branch point: the branch the point was located on (its tangent tells
        which of the two crossing branches is new).
    obj : str
        The object to switch onto (default: Hopf: the model's one smooth cycle object of the
        fixed point's mode; period doubling: the model's cycle with the signature run twice,
        else one derived from it, named ``<object>-doubled``).
    amplitude : float
        Distance of the first point of the new branch from the special point: a Hopf
        cycle's largest distance from the equilibrium (default ``1e-2 max(1, |x*|)``); for a
        period doubling or a branch point, the distance along the new direction in the
        unknowns (default ``0.02 max(1, |u*|)``).

    Returns
    -------
    Branch
        The new branch (of a derived doubled object: ``Branch.object`` names it; rebuild
        its model with :func:`doubled_object` to reload the file); ``meta["switched_from"]``
        says from where.  A doubled cycle's branch starts at the flip point (the original
        orbit run twice, label ``period-doubling``); the other branch at a branch point runs
        through the point (label ``branch-point``); a Hopf cycle branch starts at the first
        cycle (amplitude ``amplitude``).

    Raises
    ------
    OptionError
        A point that cannot be switched at (its label, object kind, a degenerate point), a
        missing ``stop`` or one on the wrong side, a bad option.
    NoSolution
        The first point of the new branch was not found.
    """
    options, integration = cont._options(options, integration)
    if not isinstance(model, HybridModel):
        raise OptionError(f"switch: model must be a HybridModel, got {type(model).__name__}")
    _check_point(model, point)
    if branch is not None and not isinstance(branch, Branch):
        raise OptionError(f"switch: branch must be a Branch, got {type(branch).__name__}")
    with cont.LOCK:
        if point.label == "hopf":
            return _from_hopf(model, point, stop, obj, amplitude, bounds, options, integration)
        if point.label == "period-doubling":
            return _from_doubling(model, point, stop, obj, amplitude, bounds, options, integration)
        if obj is not None:
            raise OptionError("switch: obj= does not apply at a branch point (the other branch "
                              "is of the same object)")
        return _from_branch_point(model, point, stop, branch, amplitude, bounds, options,
                                  integration)
