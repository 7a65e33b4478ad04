"""Two-parameter curves of located special points: one API for every label.

A special point located on a one-parameter branch is the zero of one of its object's
monitors.  Its **defining system** is the object's residual plus that monitor pinned to
zero (:class:`contin.system.System` with ``pinned``); with a second parameter freed the
system has one unknown more than equations, and the same pseudo-arclength algorithm
traces it (:func:`curve`):

===================  ==================  ===============================================
label                object              pinned monitor (defining condition)
===================  ==================  ===============================================
fold                 fixed point         ``det f_x = 0``
hopf                 fixed point         ``det(2 f_x (.) I) = 0`` (also neutral saddles)
cycle-fold           cycle               ``det(Q^T M Q - I) = 0``
period-doubling      cycle               ``det(Q^T M Q + I) = 0``
torus                cycle               ``det(C2(Q^T M Q) - I) = 0``
fold (non-smooth),   cycle, grazing      the tangency monitor (``transversality[...]``,
grazing, ...                             ``limit[...]``): tangential arrival
===================  ==================  ===============================================

The object's other monitors stay active along the curve (but those undefined at the
pinned monitor's zero, :meth:`contin.problems.base.Problem.tracked`: on a curve of a
tangential arrival, e.g. a grazing, the multiplier test functions are round-off and not
tracked); their zeros are codimension-two points, named by :mod:`contin.bifurcations.codim2` from the curve and
the point's eigenvalues or multipliers (Bogdanov-Takens and zero-Hopf on Hopf and fold
curves, fold-flip, fold-torus, flip-torus).  Two codimension-two points are not zeros of
a monitor and are found along the computed curve: the **Bautin** point of a Hopf curve
(the first Lyapunov coefficient changes sign between two points: located by Brent's
method on the curve, each trial point solved on the curve's defining system) and the
**strong resonances** 1:3 and 1:4 of a torus curve (the multipliers' angle passes
``2 pi / q``, located the same way).  A fold-of-cycles curve that ends where its cycle
shrinks onto a Hopf point (zero amplitude) ends at a Bautin point, refined on the
equilibrium's Hopf curve (:func:`contin.special.refine_bautin`).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from . import continuation as cont
from . import pseudo_arclength as pal
from .bifurcations import codim2, detectors_for, nontrivial_multipliers
from .branch import Branch, SpecialPoint
from .errors import ConvergenceError, DegeneratePoint, NoSolution, OptionError
from .options import ContinuationOptions
from .flow import IntegrationOptions
from .model import HybridModel
from .system import System

#: sign changes of a function along a curve between values below this are rounding noise
#: (e.g. a first Lyapunov coefficient that vanishes identically)
NOISE = 1e-12
#: labels whose curve is the zero set of a smooth detector's test function
SMOOTH = {d.label: d for kind in ("fixed-point", "cycle") for d in detectors_for(kind)}


def curve(model: HybridModel, point: SpecialPoint, param: str,
          bounds: tuple[float, float] | None = None, direction: int = 0,
          options: ContinuationOptions | None = None,
          integration: IntegrationOptions | None = None) -> Branch:
    """Continue a located special point in a second parameter (see the module's table).

    Parameters
    ----------
    point : SpecialPoint
        From a one-parameter branch (:func:`contin.continuation.locate`,
        :meth:`Branch.special_points`): a fold, Hopf point, fold of cycles, period
        doubling, torus bifurcation, or a non-smooth fold / grazing.
    param : str
        The second parameter, traced over ``bounds`` (default: its allowed range).
    direction : int
        +1 or -1 traces one way from the point; 0 (default) both ways, joined into one
        branch that runs from the low end to the high end.

    Returns
    -------
    Branch
        Free parameters ``[param, the point's parameter]``; ``kind`` is
        ``"<object kind>:<label>-curve"``; ``meta`` says what the curve is
        (``curve_of``, ``monitor``, ``defining_system``, ``located_in``, ``exists_side``);
        codimension-two points met are its special points.

    Raises
    ------
    OptionError
        Not a point with a curve (a bound, a codimension-two point, a touching inside a
        segment, the zero-amplitude end of a cycle branch), or a bad argument.
    NoSolution
        The point cannot be refined on its defining system.
    """
    with cont.LOCK:
        return _curve(model, point, param, bounds, direction, options, integration)


def _pinned_monitor(point: SpecialPoint, prob) -> str:
    """The monitor whose zero defines ``point`` (checked), or an OptionError saying why the
    point has no curve."""
    if not isinstance(point, SpecialPoint):
        raise OptionError(f"curve: point must be a SpecialPoint (from locate or a branch's "
                          f"special_points), got {type(point).__name__}")
    if point.label in codim2.LABELS:
        raise OptionError(f"curve: the {point.label} point is of codimension two: it has no "
                          f"curve in two parameters (continue one of the curves through it)")
    if point.kind == "bound" and point.monitor:
        raise OptionError(f"curve: {point.monitor!r} is not a test function of {point.object} "
                          f"(the {point.label!r} point is where the branch reached a bound)")
    if not point.free or not point.monitor:
        raise OptionError("curve: the special point is not the zero of a test function "
                          f"(label {point.label!r}, kind {point.kind!r})")
    if point.monitor.startswith("watch["):
        raise OptionError(f"curve: the {point.label} of {point.object} is an orbit touching a "
                          f"surface inside a segment ({point.monitor}); its curve is continued from "
                          f"the object that reaches that surface at a segment end (e.g. the cycle "
                          f"with one more segment), whose tangency is a test function")
    if point.label == "hopf" and point.monitor.startswith("transversality["):
        raise OptionError(f"curve: this Hopf point is the zero-amplitude end of the {point.object} "
                          f"branch; continue the Hopf point of the equilibrium instead "
                          f"(locate(model, param, 'hopf', obj=<the fixed-point object>))")
    names = [mon.name for mon in prob.monitors]
    if point.monitor not in names:
        raise OptionError(f"curve: {point.monitor!r} is not a test function of {point.object}")
    d = SMOOTH.get(point.label)
    if d is not None and point.monitor == d.defining_system.monitor and d.object_kind != prob.kind:
        raise OptionError(f"curve: a {point.label} point of a {d.object_kind}, not of a {prob.kind}")
    return point.monitor


def _defining_equation(point: SpecialPoint, prob) -> str:
    d = SMOOTH.get(point.label)
    if d is not None and point.monitor == d.defining_system.monitor:
        return d.defining_system.equation
    return f"{prob.kind} residual = 0,  {point.monitor} = 0"


def _curve(model, point, param, bounds, direction, options, integration) -> Branch:
    options, integration = cont._options(options, integration)
    prob = cont.problem(model, getattr(point, "object", ""), integration) \
        if isinstance(point, SpecialPoint) else None
    monitor = _pinned_monitor(point, prob)
    second = point.free[0]
    cont._check_param(model, param)
    if param == second:
        raise OptionError(f"curve: the {point.label} was located in {param}; choose another parameter")
    if direction not in (-1, 0, 1):
        raise OptionError(f"curve: direction must be -1, 0 or +1, got {direction!r}")
    names = [mon.name for mon in prob.monitors]
    values = model.validate(point.parameters)
    base = values[param]
    lo, hi = cont._interval(model, param, bounds, "curve")
    try:
        system, y0 = cont._start(prob, values, [param, second], options,
                                 pinned=[names.index(monitor)], u0=point.u, spans={param: hi - lo})
    except DegeneratePoint as e:
        raise DegeneratePoint(f"curve: the {point.label} at {second}={point.value:.10g} is a "
                              f"{e}") from None
    except NoSolution as e:
        raise NoSolution(f"curve: could not refine the {point.label} at {second}="
                         f"{point.value:.10g} ({e})") from None
    zero = cont.coincident(system, y0, options)     # vanishing with the pinned monitor there
    span = (min(lo, base), max(hi, base))
    limits = [span, model.parameters[second].closed_range()]
    dirs = [direction] if direction else [-1, 1]
    parts = []
    finest = system
    for d in dirs:
        if (d < 0 and base <= span[0]) or (d > 0 and base >= span[1]):
            parts.append(pal.Trace([y0], [0], [], f"{param} starts at its bound"))
            continue
        final, tr = cont._run(system, y0, float(d), limits, options)
        parts.append(tr)
        finest = cont._finest(finest, final)
        if cont._was_interrupted(tr):
            break                      # Ctrl-C: keep what was traced, do not start the other way
    if len(parts) == 1 and len(dirs) == 2:
        parts.append(pal.Trace([y0], [0], [], "not traced (interrupted)"))
    tr = cont._join(*parts) if len(parts) == 2 else parts[0]
    seed = len(parts[0].Y) - 1 if len(parts) == 2 else 0
    # keep [lo, hi] only (the trace may have started outside it)
    k = system.n_u
    keep = [i for i, y in enumerate(tr.Y)
            if lo - 1e-12 * max(1, abs(lo)) <= y[k] <= hi + 1e-12 * max(1, abs(hi))]
    if len(keep) < len(tr.Y):
        remap = {old: new for new, old in enumerate(keep)}
        tr = pal.Trace([tr.Y[i] for i in keep], [tr.newton_iterations[i] for i in keep],
                       [dataclasses.replace(e, index=remap[e.index]) for e in tr.events
                        if e.index in remap], tr.stop_reason, stop_kind=tr.stop_kind)
        seed = remap.get(seed, 0)
    curve_of = point.label
    if not cont._was_interrupted(tr):
        for phi, label, mon, message in _along(curve_of, finest):
            tr, seed = _insert_zeros(finest, tr, seed, phi, label, mon, message, options)
    notes = _coincident_notes(finest, system, tr, seed, zero, options)
    if notes:
        tr.stop_reason += "".join(f" (note: {n})" for n in notes.values())
    b = cont._make_branch(finest, tr, seed=seed)
    if notes:
        b.meta["untracked"] = notes
    b.kind = f"{prob.kind}:{point.label}-curve"
    b.meta.update({"curve_of": curve_of, "monitor": monitor, "located_in": second,
                   "exists_side": point.side, "defining_system": _defining_equation(point, prob)})
    _relabel(b, curve_of, monitor)
    return b


def _coincident_notes(system: System, start: System, tr: pal.Trace, seed: int, zero: dict,
                      options: ContinuationOptions) -> dict[str, str]:
    """What the curve says of the monitors that vanished together with the pinned one at its
    start (``zero``: indices into ``start.monitors``, :func:`contin.continuation.coincident`):
    one that stays zero to rounding (:func:`contin.pseudo_arclength.rounding`) at every point
    of the curve vanishes identically along it (the symmetric twin of the pinned monitor
    on a curve of a symmetric orbit), one that does so on a stretch through the start only
    there; their sign changes there are rounding noise, not special points
    (:func:`contin.pseudo_arclength._noise`).  A monitor that leaves zero at once crossed
    it at the start (a codimension-two point) and gets no note.  Returns
    ``{monitor name: note}``."""
    if not zero or len(tr.Y) < 2:
        return {}
    names = [m.name for m in system.monitors]
    keys = {start.monitors[k].name: k for k in zero}
    keys = {name: names.index(name) for name in keys if name in names}
    if not keys:
        return {}
    flat = {name: [] for name in keys}
    for y in tr.Y:
        _, _, M, Mj, _ = system.evaluate(y)
        level = pal.rounding(system, y, Mj, options)
        for name, k in keys.items():
            flat[name].append(bool(abs(M[k]) <= level[k]))
    pinned = cont._pinned_names(system)
    notes = {}
    for name, ok in flat.items():
        mon = system.monitors[keys[name]]
        if all(ok):
            notes[name] = (f"{mon.label} ({name}) vanishes together with {pinned} along this "
                           f"curve (a symmetric or degenerate point): not tracked")
            continue
        i, j = seed, seed
        while i > 0 and ok[i - 1]:
            i -= 1
        while j < len(ok) - 1 and ok[j + 1]:
            j += 1
        if ok[seed] and j - i >= 2:
            notes[name] = (f"{mon.label} ({name}) vanishes together with {pinned} from "
                           f"{pal.where(system, tr.Y[i])} to {pal.where(system, tr.Y[j])} "
                           f"(a degenerate stretch of the curve): not tracked there")
    return notes


# ---------------------------------------------------------------------- codim 2 along a curve
def _along(curve_of: str, system: System):
    """``(phi, label, monitor, message)`` for the scalar functions of a curve's points whose
    sign changes are codimension-two points that no monitor marks."""
    prob = system.problem
    if curve_of == "hopf" and prob.kind == "fixed-point":
        from .bifurcations import hopf
        f = prob.model.vector_field(prob.decl.mode)

        def l1(U, P):
            out = np.full(len(U), np.nan)
            for i, (u, p) in enumerate(zip(U, P)):
                try:
                    out[i] = hopf.normal_form(f, u, p).l1
                except (ConvergenceError, np.linalg.LinAlgError):
                    pass                  # a neutral saddle (beyond Bogdanov-Takens)
            return out
        yield l1, "bautin", "l1", ("Bautin (generalised Hopf) point: the first Lyapunov "
                                   "coefficient vanishes on the Hopf curve")
    if curve_of == "torus" and prob.kind == "cycle":
        for q in (3, 4):
            def angle(U, P, q=q):
                return _angles(prob, U, P) - 2 * math.pi / q
            yield angle, f"resonance-1:{q}", f"angle-2pi/{q}", (
                f"strong resonance 1:{q} on the torus curve (the multipliers exp(+-i theta) "
                f"with theta = 2 pi / {q})")


def _angles(prob, U: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Angle of the complex pair of non-trivial multipliers nearest the unit circle (NaN
    where there is none)."""
    S = prob.batch_pointdata(np.atleast_2d(U), np.atleast_2d(P))[4]
    n = len(prob.model.state_names)
    S = np.asarray(S, float).reshape(n, len(U), n).transpose(1, 0, 2)
    f = prob.model.vector_field(prob.segment_modes[0])
    out = np.full(len(U), np.nan)
    for i, (u, p) in enumerate(zip(U, P)):
        if not np.all(np.isfinite(S[i])):
            continue
        flow = np.array(f(u[:n], p), float).ravel()
        mu = nontrivial_multipliers(S[i], flow)
        cplx = mu[mu.imag > 1e-9]
        if len(cplx):
            z = cplx[np.argmin(np.abs(np.abs(cplx) - 1))]
            out[i] = math.atan2(z.imag, z.real)
    return out


def _insert_zeros(system: System, tr: pal.Trace, seed: int, phi, label: str, monitor: str,
                  message: str, options: ContinuationOptions) -> tuple[pal.Trace, int]:
    """Sign changes of ``phi`` between consecutive points of ``tr``, each located by Brent's
    method in the primary parameter (every trial point solved on the curve's defining
    system) and inserted into the trace as an event."""
    from scipy.optimize import brentq
    Y = np.array(tr.Y)
    k = system.n_u
    U = Y[:, :k]
    P = np.array([system.params(y) for y in Y])
    v = phi(U, P)
    found = []
    for i in range(len(Y) - 1):
        a, b = v[i], v[i + 1]
        if not (np.isfinite(a) and np.isfinite(b)) or a == 0 or np.sign(a) == np.sign(b):
            continue
        if max(abs(a), abs(b)) <= NOISE:
            continue              # rounding noise about an identically vanishing function
        if Y[i, k] == Y[i + 1, k]:
            continue
        ya, yb = Y[i], Y[i + 1]

        def g(val, ya=ya, yb=yb):
            s = (val - ya[k]) / (yb[k] - ya[k])
            y = ya + s * (yb - ya)
            y[k] = val
            z, _, _, _ = pal.solve_at(system, y, options)
            return float(phi(z[None, :k], system.params(z)[None, :])[0])

        try:
            lo_, hi_ = sorted((ya[k], yb[k]))
            at = brentq(g, lo_, hi_, xtol=options.locate_tol * max(1.0, abs(ya[k])), rtol=1e-14)
            y = ya + (at - ya[k]) / (yb[k] - ya[k]) * (yb - ya)
            y[k] = at
            found.append((i, pal.solve_at(system, y, options)[0], 1))
        except (ConvergenceError, ValueError, RuntimeError):
            s = a / (a - b)
            found.append((i, ya + s * (yb - ya), -1))      # interpolated, reported as such
    for i, z, it in reversed(found):
        at = i + 1
        Yl = tr.Y[:at] + [z] + tr.Y[at:]
        iters = tr.newton_iterations[:at] + [it] + tr.newton_iterations[at:]
        events = [dataclasses.replace(e, index=e.index + (e.index >= at)) for e in tr.events]
        events.append(pal.Event(at, label, monitor, "smooth", False,
                                message + ("" if it >= 0 else " (location did not converge)")))
        tr = pal.Trace(Yl, iters, sorted(events, key=lambda e: e.index), tr.stop_reason,
                       tr.tangent, tr.stop_kind, tr.refine_at)
        seed += seed >= at
    return tr, seed


def _relabel(b: Branch, curve_of: str, pinned: str) -> None:
    """Name the codimension-two points met on the curve (see :mod:`contin.bifurcations.codim2`)."""
    prob = b._problem
    for j, sp in enumerate(b.special):
        if sp.kind == "bound" or sp.monitor == pinned:
            continue
        new: dict = {}
        if prob.kind == "fixed-point" and sp.monitor in ("det", "hopf"):
            import casadi as ca
            f = prob.model.vector_field(prob.decl.mode)
            x = ca.SX.sym("x", len(prob.model.state_names))
            fx = np.array(ca.Function("fx", [x, prob.model.psym], [ca.jacobian(f(x, prob.model.psym), x)])(
                sp.u, prob.model.pvec(sp.parameters)), float)
            new = codim2.classify_equilibrium(curve_of, sp.label, fx)
        elif prob.kind == "cycle" and sp.monitor in ("cycle-fold", "period-doubling", "torus"):
            mu = b.multipliers[sp.index, 1:]
            new = codim2.classify_cycle(curve_of, sp.monitor, mu[np.isfinite(mu)])
        elif sp.label == "hopf" and curve_of == "cycle-fold":
            new = _bautin_end(b, sp)
            sp = b.special[j] = dataclasses.replace(
                sp, parameters=b.parameters_at(sp.index), u=b.U[sp.index].copy(),
                summary=b.point_summary(sp.index))
        elif sp.monitor == "l1":
            new = {"lyapunov": float(_l1(prob, sp))}
        if not new:
            continue
        label = new.pop("label", sp.label)
        message = new.pop("message", sp.message)
        data = {**sp.data, **new}
        b.special[j] = dataclasses.replace(sp, label=label, message=message, data=data)
        b.labels[sp.index] = label


def _bautin_end(b: Branch, sp: SpecialPoint) -> dict:
    """The end of a fold-of-cycles curve where its cycle has shrunk onto a Hopf point: the
    Bautin point, refined on the equilibrium's Hopf curve (the zero of ``l1``, see
    :func:`contin.special.refine_bautin`); the end row becomes the zero-amplitude cycle
    there."""
    from . import special
    prob = b._problem
    model = prob.model
    i = sp.index
    first, second = model.index(b.free[0]), model.index(b.free[1])
    n = len(model.state_names)
    x, p = b.U[i, :n], model.pvec(b.parameters_at(i))
    near = i + 1 if i + 1 < len(b) else i - 1
    other = b.parameters_at(near)[b.free[0]] if near >= 0 else p[first] * 1.01 + 1e-3
    out = {"label": "bautin", "message": "Bautin point: the fold-of-cycles curve ends where its "
                                         "cycle shrinks onto a Hopf point with l1 = 0"}
    f = model.vector_field(prob.segment_modes[0])
    try:
        xs, ps, l1 = special.refine_bautin(f, x, p, second, first, other)
    except ConvergenceError as e:
        out["message"] += f" (located only as the curve's end: {e})"
        return out
    ev = np.linalg.eigvals(special._jacobian(prob, xs, ps))
    lam = ev[np.argmax(ev.imag)]
    if not lam.imag > 0:
        out["message"] += " (located only as the curve's end: no pair +-i omega there)"
        return out
    T = 2 * math.pi / float(lam.imag)
    b._hopf_row(i, np.concatenate([xs, [T]]), ps)
    out.update(lyapunov=float(l1), frequency=float(lam.imag), period=T)
    return out


def _l1(prob, sp: SpecialPoint) -> float:
    from .bifurcations import hopf
    f = prob.model.vector_field(prob.decl.mode)
    try:
        return hopf.normal_form(f, sp.u, prob.model.pvec(sp.parameters)).l1
    except ConvergenceError:
        return math.nan
