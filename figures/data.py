"""The figures' computations: every number comes from contin's public API.

Each function returns plain picklable values (``Branch.to_dict()`` dicts,
numpy arrays, floats) and is memoised on disk by :func:`figures.cache.cached`.
Branches are rebuilt for drawing with ``Branch.from_dict``.
"""
from __future__ import annotations

import math
import time

import numpy as np

from contin import (Branch, ContinuationOptions, IntegrationOptions, NoSolution, basins,
                    continuation)
from contin.models import drillstring

from .cache import cached

#: Friction torques of the two conventions (model.md)
FRICTION = {"printed": {"Tbs": 2000.0, "Tbd": 4000.0}, "physical": {"Tbs": 4000.0, "Tbd": 2000.0}}


def model(conv: str, **values):
    return drillstring.pendulum(convention=conv, **values)


def options(quick: bool) -> ContinuationOptions | None:
    """Coarser steps in quick mode (special points are located just as precisely)."""
    return ContinuationOptions(step=0.05, max_step=0.4) if quick else None


def admissible_unstable(b: Branch) -> np.ndarray:
    """Points of an ``unstable`` branch whose lift-off torque lies between Tbd and Tbs.

    Work-around: started beyond the fold, the engine returns grazing orbits whose
    lift-off point lies beyond the release point (virtual orbits, not orbits of the
    hybrid system; model.md: the object exists only while its lift-off torque lies
    between Tbd and Tbs)."""
    tbs, tbd = b.values("Tbs"), b.values("Tbd")
    lo, hi = np.minimum(tbs, tbd), np.maximum(tbs, tbd)
    tq = b.summary("torque_start")
    tol = 1e-9 * hi
    return (tq >= lo - tol) & (tq <= hi + tol)


def _trim(d: dict) -> dict:
    """An unstable branch cut to its admissible points (see :func:`admissible_unstable`)."""
    b = Branch.from_dict(d)
    ok = admissible_unstable(b)
    if ok.all():
        return d
    if not ok.any():
        return None
    # keep the admissible run containing the most points
    idx = np.flatnonzero(ok)
    runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
    keep = max(runs, key=len)
    lo, hi = int(keep[0]), int(keep[-1]) + 1
    pts = d["points"]
    out = dict(d)
    out["points"] = {k: v[lo:hi] for k, v in pts.items()}
    out["summaries"] = {k: v[lo:hi] for k, v in d["summaries"].items()}
    out["special_points"] = [dict(s, index=s["index"] - lo) for s in d["special_points"]
                             if lo <= s["index"] < hi]
    out["stop_reason"] = (d["stop_reason"] + " [figures: cut to the points whose lift-off torque "
                          "lies between Tbd and Tbs; the rest are virtual grazing orbits]")
    out["meta"] = dict(d.get("meta", {}), trimmed=int(len(ok) - (hi - lo)))
    return out


@cached
def follow(conv: str, param: str, start: float, stop: float, quick: bool = False,
           **values) -> dict:
    """``continuation.follow`` of all objects over ``[start, stop]``: name -> list of
    ``Branch.to_dict()`` pieces.

    The engine seeds a branch at ``start``, else at ``stop``, else at a few values in
    between; a branch seeded in between is traced towards ``stop`` only, so here it is
    also traced from its seed towards ``start``.

    Work-around: the branches are followed from the parameter's base value outwards
    (one piece each way).  Started at a value where a segment is already
    under-resolved, the engine's branch begins further in (e.g. ``unstable`` in k1 from
    k1 = 100 begins at k1 = 135.1); followed outwards it reaches the end."""
    t0 = time.perf_counter()
    m = model(conv, **values)
    base = m.values[param]
    lo, hi = min(start, stop), max(start, stop)
    legs = [(base, lo), (base, hi)] if lo < base < hi else [(start, stop)]
    res: dict[str, list] = {}
    for a, b in legs:
        out = continuation.follow(m, param, start=a, stop=b, options=options(quick))
        for name, br in out.items():
            pieces = [br]
            first = float(br.values()[0])
            if abs(first - a) > 1e-9 * max(1.0, abs(a)) and abs(first - b) > 1e-9 * max(1.0, abs(b)):
                # Work-around: found at an intermediate value (neither at a nor at b), the engine
                # traces the branch towards b only; trace it from there towards a as well
                try:
                    pieces.append(continuation.branch(m, name, param, start=first, stop=a,
                                                      options=options(quick)))
                except NoSolution:
                    pass
            for piece in pieces:
                d = piece.to_dict()
                if name == "unstable":
                    d = _trim(d)
                if d is not None:
                    res.setdefault(name, []).append(d)
    return {"branches": res, "elapsed": time.perf_counter() - t0}


@cached
def fold(conv: str, param: str, bounds: tuple | None = None, **values) -> dict:
    """``continuation.locate_fold``: the fold's value, parameters, summary and message."""
    t0 = time.perf_counter()
    m = model(conv, **values)
    try:
        sp = continuation.locate_fold(m, param, bounds=bounds)
    except NoSolution as e:
        return {"value": math.nan, "error": str(e), "elapsed": time.perf_counter() - t0}
    return {"value": sp.value, "parameters": sp.parameters, "summary": sp.summary,
            "message": sp.message, "side": sp.side, "elapsed": time.perf_counter() - t0}


@cached
def fold_curve(conv: str, fold_param: str, curve_param: str, bounds: tuple,
               quick: bool = False, max_steps: int | None = None, **values) -> dict:
    """Locate the fold in ``fold_param`` at the base values, then ``continuation.fold_curve``
    in ``curve_param`` over ``bounds``."""
    t0 = time.perf_counter()
    m = model(conv, **values)
    # long slip arcs towards small J1: allow more refinement, and more plotting samples
    integ = IntegrationOptions(max_steps=max_steps, dense_steps=80) if max_steps else None
    sp = continuation.locate_fold(m, fold_param, integration=integ)
    curve = continuation.fold_curve(m, sp, curve_param, bounds=bounds, options=options(quick),
                                    integration=integ)
    return {"curve": curve.to_dict(), "start": sp.value, "elapsed": time.perf_counter() - t0}


@cached
def orbits(conv: str, param: str, value: float, **values) -> dict:
    """The orbits of the fixed point, the stick-slip cycle and the unstable cycle at
    ``param = value`` (``continuation.branch`` started there, then ``Branch.orbit(0)``);
    an object that does not exist there is absent, with the reason."""
    m = model(conv, **dict(values, **{param: value}))
    out, why = {}, {}
    step = 1e-3 * max(1.0, abs(value))
    # the cycles end at the non-smooth fold in `param` (located from the base value); beyond
    # it they do not exist, and asking the engine for them costs seconds of failed simulation
    f = fold(conv, param, **values)
    beyond = (math.isfinite(f["value"]) and f.get("side", 0) != 0
              and (value - f["value"]) * f["side"] < 0)
    for obj in ("fixed-point", "stick-slip", "unstable"):
        if beyond and obj != "fixed-point":
            why[obj] = (f"beyond the non-smooth fold at {param}* = {f['value']:.10g} "
                        f"(the cycles exist {'above' if f['side'] > 0 else 'below'} it)")
            continue
        try:
            b = continuation.branch(m, obj, param, start=value, stop=value + step)
        except NoSolution as e:
            why[obj] = str(e)
            continue
        if abs(b.values()[0] - value) > 1e-9 * max(1.0, abs(value)):
            why[obj] = f"exists only beyond {param}={value:g}"
            continue
        if obj == "unstable" and not admissible_unstable(b)[0]:
            why[obj] = ("the grazing orbit is virtual here (lift-off beyond the release point): "
                        "no unstable cycle")
            continue
        out[obj] = {"segments": [(mode, np.asarray(t), np.asarray(X)) for mode, t, X in b.orbit(0)],
                    "stable": bool(b.stable[0]), "multipliers": b.multipliers[0],
                    "summary": b.point_summary(0)}
    return {"orbits": out, "absent": why}


@cached
def exists(conv: str, obj: str, param: str, value: float, **values) -> dict:
    """Ask the engine directly whether ``obj`` exists at ``param = value``
    (``continuation.branch`` started there); the answer and the engine's message."""
    m = model(conv, **dict(values, **{param: value}))
    step = 1e-3 * max(1.0, abs(value))
    try:
        b = continuation.branch(m, obj, param, start=value, stop=value + step)
    except NoSolution as e:
        return {"exists": False, "message": str(e)}
    ok = abs(b.values()[0] - value) <= 1e-9 * max(1.0, abs(value))
    return {"exists": bool(ok), "message": "" if ok else f"found only at {param}={b.values()[0]:.10g}"}


@cached
def trajectories(conv: str, starts: tuple, t_end: float, dt: float = 0.01, **values) -> list:
    """Trajectories from ``starts`` (twist, bit speed), all in slip, by the basins integrator."""
    m = model(conv, **values)
    x0 = np.array(starts, float).T
    b = basins.integrate(m, x0, t_end, dt, "slip", record=True, progress=False)
    return [[(s.mode, s.t, s.x) for s in segs] for segs in b.trajectories]


@cached
def basin_map(conv: str, phi: tuple, w: tuple, resolution: int, t_end: float, dt: float,
              **values) -> dict:
    """Basins of the fixed point and the stick-slip cycle on a (twist, bit speed) grid.

    Stick-slip: the trajectory entered the stick mode.  Fixed point: it came within
    half the distance between the fixed point and the unstable cycle (max norm), a
    ball inside the fixed point's basin."""
    m = model(conv, **values)
    orb = orbits(conv, "Omega2", m.values["Omega2"], **{k: v for k, v in values.items() if k != "Omega2"})
    fp = orb["orbits"]["fixed-point"]["segments"][0][2][:, 0]
    tol = 0.5
    if "unstable" in orb["orbits"]:
        X = orb["orbits"]["unstable"]["segments"][0][2]
        tol = 0.5 * float(np.min(np.max(np.abs(X - fp[:, None]), axis=0)))
    bm = basins.basins(m, ("phi",) + tuple(phi), ("w",) + tuple(w),
                       [basins.entered("stick", "stick-slip cycle"),
                        basins.near(fp, tol, "fixed point", absorbing=True)],
                       t_end=t_end, dt=dt, mode0="slip", resolution=resolution, progress=False)
    return {"x": bm.x, "y": bm.y, "extent": bm.extent, "labels": bm.labels, "names": bm.names,
            "elapsed": bm.elapsed, "undecided": bm.undecided, "tol": tol, "fixed_point": fp,
            "t_end": t_end, "dt": dt, "orbits": orb}
