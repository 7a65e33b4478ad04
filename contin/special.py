"""Classification data of special points: what :attr:`SpecialPoint.data` holds, and how it
is written to branch files.

* Cycle special points (:func:`cycle_data`): at a zero of a multiplier test function
  (``cycle-fold``, ``period-doubling``, ``torus``) the detector's classification and
  switching data (the critical multiplier, its eigenvector, the torus angle) from the
  point's monodromy matrix and the flow direction at the orbit's start.
* The zero-amplitude end of a smooth cycle branch (:func:`hopf_end`): a one-segment
  cycle on a Poincare section whose orbit shrinks onto an equilibrium meets the section
  tangentially there (the flow at the start point vanishes), so the trace ends at the
  section's tangency monitor.  When the orbit has collapsed onto an equilibrium of its
  mode whose linearisation has a pair ``+-i omega`` with ``2 pi / omega`` equal to the
  period, the point is the Hopf point the branch emanates from: it is relabelled
  ``hopf``, and on a one-parameter branch it is refined by Newton's method on the Hopf
  point's defining system ``[f(x, p) = 0, det(2 f_x (.) I) = 0]`` (the located point of the
  trace is degenerate there: at zero amplitude any parameter value solves the shooting
  equations).
* :func:`encode` / :func:`decode`: data as JSON values (numbers, strings, lists,
  dicts; complex numbers and arrays tagged so that a round trip gives them back);
  values that are not data (e.g. a normal-form object) are left out.
"""
from __future__ import annotations

import math
import numbers
from typing import Any

import numpy as np

#: the orbit has collapsed onto an equilibrium where its extent is below this
#: (relative to 1 + |x0|)
COLLAPSED = 1e-6
#: ... and, at the last point before a tangency that could not be located, below this
SHRINKING = 0.05
#: and its period agrees with 2 pi / omega of the linearisation to this (relative: the
#: located end keeps the period of the last traced cycle, off by O(amplitude^2) there)
PERIOD_MATCH = 0.05


# ---------------------------------------------------------------------- file encoding
def encode(value: Any) -> Any:
    """``value`` as JSON data (tagged complex numbers and arrays, non-finite floats as
    strings); ``None`` for what is not data (dropped from dicts and lists by the caller)."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, str):
        return value
    if isinstance(value, (numbers.Integral,)) and not isinstance(value, bool):
        return int(value)
    if isinstance(value, numbers.Real):
        v = float(value)
        return v if math.isfinite(v) else {"__float__": repr(v)}
    if isinstance(value, numbers.Complex):
        z = complex(value)
        return {"__complex__": [encode(z.real), encode(z.imag)]}
    if isinstance(value, np.ndarray):
        if value.dtype.kind == "c":
            return {"__array__": "complex", "re": encode(value.real.tolist()),
                    "im": encode(value.imag.tolist()), "shape": list(value.shape)}
        if value.dtype.kind in "fiub":
            return {"__array__": "float", "values": encode(value.astype(float).tolist()),
                    "shape": list(value.shape)}
        return None
    if isinstance(value, (list, tuple)):
        out = [encode(v) for v in value]
        return [v for v in out if v is not None]
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            e = encode(v)
            if e is not None:
                out[str(k)] = e
        return out
    return None


def _float(v: Any) -> float:
    if isinstance(v, dict) and "__float__" in v:
        return float(v["__float__"])
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"{v!r} is not a number")
    return float(v)


def _nested(v: Any):
    return [_nested(x) for x in v] if isinstance(v, list) else _float(v)


def decode(value: Any) -> Any:
    """The inverse of :func:`encode` (ValueError for malformed tagged values)."""
    if isinstance(value, list):
        return [decode(v) for v in value]
    if isinstance(value, dict):
        if "__float__" in value:
            return _float(value)
        if "__complex__" in value:
            re_, im_ = value["__complex__"]
            return complex(_float(re_), _float(im_))
        if "__array__" in value:
            shape = tuple(int(s) for s in value["shape"])
            if value["__array__"] == "complex":
                a = np.array(_nested(value["re"]), float) + 1j * np.array(_nested(value["im"]), float)
            else:
                a = np.array(_nested(value["values"]), float)
            return a.reshape(shape)
        return {k: decode(v) for k, v in value.items()}
    if isinstance(value, (str, bool, int, float)) or value is None:
        return value
    raise ValueError(f"{value!r} is not special-point data")


def plain(value: Any) -> Any:
    """``value`` as plain JSON for people (the CLI's ``--json``): arrays as lists,
    complex numbers as ``{"re": .., "im": ..}``, non-finite floats as null."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, str):
        return value
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, numbers.Complex):
        return {"re": plain(complex(value).real), "im": plain(complex(value).imag)}
    if isinstance(value, np.ndarray):
        return [plain(v) for v in value.tolist()] if value.dtype.kind in "fiubc" else None
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items() if encode(v) is not None}
    return None


# ---------------------------------------------------------------------- cycle points
def _pointdata(prob, u: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The orbit samples ``(n, samples)`` and the monodromy matrix of one cycle point."""
    from .compiled import LOCK
    with LOCK:
        X, _, _, _, S, *_ = prob.batch_pointdata(u[None, :], p[None, :])
    n = len(prob.model.state_names)
    return np.asarray(X, float), np.asarray(S, float).reshape(n, n)


def _flow_at_start(prob, u: np.ndarray, p: np.ndarray) -> np.ndarray:
    n = len(prob.model.state_names)
    f = prob.model.vector_field(prob.segment_modes[0])
    return np.array(f(u[:n], p), float).ravel()


def cycle_data(prob, monitor: str, u: np.ndarray, p: np.ndarray) -> dict:
    """Classification and switching data of a cycle special point at a zero of a
    multiplier test function, with the non-trivial multipliers (empty for other monitors)."""
    from .bifurcations import detectors_for, nontrivial_multipliers, special_data
    if monitor not in {d.monitor for d in detectors_for("cycle")}:
        return {}
    u, p = np.asarray(u, float), np.asarray(p, float)
    _, M = _pointdata(prob, u, p)
    if not np.all(np.isfinite(M)):
        return {}
    flow = _flow_at_start(prob, u, p)
    flow = flow if np.linalg.norm(flow) > 0 else None
    out = special_data(monitor, M, flow)
    out.setdefault("multipliers", nontrivial_multipliers(M, flow))
    return out


def _jacobian(prob, x: np.ndarray, p: np.ndarray) -> np.ndarray:
    import casadi as ca
    m = prob.model
    f = m.vector_field(prob.segment_modes[0])
    xs = ca.SX.sym("x", x.size)
    return np.array(ca.Function("fx", [xs, m.psym], [ca.jacobian(f(xs, m.psym), xs)])(x, p), float)


def _hopf_system(f, n: int, npar: int, k: int):
    """``(x, p) -> (G, G_y)`` for ``G = [f(x, p); hopf test of f_x]``, ``y = (x, p_k)``."""
    import casadi as ca
    from .bifurcations import hopf
    x, p = ca.SX.sym("x", n), ca.SX.sym("p", npar)
    F = f(x, p)
    G = ca.vertcat(F, hopf.test_function(ca.jacobian(F, x)))
    y = ca.vertcat(x, p[k])
    return ca.Function("hopf_system", [x, p], [G, ca.jacobian(G, y)])


def refine_hopf(f, x: np.ndarray, p: np.ndarray, k: int, tol: float = 1e-13,
                max_iter: int = 30) -> tuple[np.ndarray, np.ndarray]:
    """The Hopf point of ``x' = f(x, p)`` near ``(x, p)`` with parameter ``k`` free: Newton's
    method on ``[f; det(2 f_x (.) I)] = 0``.  Raises ConvergenceError."""
    from .errors import ConvergenceError
    x, p = np.array(x, float), np.array(p, float)
    fn = _hopf_system(f, x.size, p.size, k)
    for _ in range(max_iter):
        G, J = (np.array(a, float) for a in fn(x, p))
        try:
            dy = -np.linalg.solve(J, G.ravel())
        except np.linalg.LinAlgError:
            raise ConvergenceError("singular Hopf system (a Bogdanov-Takens point?)") from None
        if not np.all(np.isfinite(dy)):
            break
        x += dy[:-1]
        p[k] += dy[-1]
        if np.max(np.abs(dy)) <= tol * (1 + np.max(np.abs(np.r_[x, p[k]]))):
            return x, p
    raise ConvergenceError("Newton's method on the Hopf system did not converge")


def hopf_end(prob, u: np.ndarray, p: np.ndarray, free: list[str],
             loose: bool = False) -> dict | None:
    """Facts about a cycle point at its section's tangency: ``None`` unless the orbit (one
    segment on a section) has collapsed onto an equilibrium whose linearisation has a pair
    ``+-i omega`` with ``2 pi / omega`` equal to the period.  Then ``{"label": "hopf", ...}``
    with the frequency and, on a one-parameter branch, ``"_row": (u, p)``: the Hopf point
    refined by Newton's method (unknowns ``x*`` and ``T = 2 pi / omega``).  With ``loose``
    (the last point before a tangency whose location did not converge) an orbit within
    ``SHRINKING`` of the equilibrium counts as collapsing onto it."""
    if getattr(prob, "kind", "") != "cycle" or len(prob.segment_modes) != 1:
        return None
    if not prob.model.surfaces[prob.signature[0][1]].section:
        return None
    u, p = np.asarray(u, float), np.asarray(p, float)
    n = len(prob.model.state_names)
    x0 = u[:n]
    X, _ = _pointdata(prob, u, p)
    extent = float(np.max(np.abs(X - x0[:, None]), initial=0.0)) if np.all(np.isfinite(X)) else math.inf
    if not extent <= (SHRINKING if loose else COLLAPSED) * (1 + np.max(np.abs(x0))):
        return None
    ev = np.linalg.eigvals(_jacobian(prob, x0, p))
    T = float(sum(u[j] for j in prob.segment_time_index))
    pair = [lam for lam in ev if lam.imag > 0 and abs(2 * math.pi / lam.imag - T) <= PERIOD_MATCH * T]
    if not pair:
        return None
    om = float(pair[0].imag)
    out = {"label": "hopf", "kind": "smooth", "frequency": om, "period": 2 * math.pi / om,
           "amplitude": extent,
           "message": "the cycle shrinks onto a Hopf point of the equilibrium (zero amplitude)"}
    if len(free) == 1:
        from .errors import ConvergenceError
        k = prob.model.index(free[0])
        f = prob.model.vector_field(prob.segment_modes[0])
        try:
            xs, ps = refine_hopf(f, x0, p, k)
        except ConvergenceError as e:
            out["message"] += f" (not refined: {e})"
            return out
        ev = np.linalg.eigvals(_jacobian(prob, xs, ps))
        lam = ev[np.argmin(np.abs(ev.real) + (ev.imag <= 0) * 1e300)]
        if lam.imag > 0:
            om = float(lam.imag)
            T = 2 * math.pi / om
            row = np.concatenate([xs, [T]])
            out.update(frequency=om, period=T, eigenvalues=ev, _row=(row, ps))
    return out


def refine_bautin(f, x: np.ndarray, p: np.ndarray, k: int, j: int, other: float,
                  tol: float = 1e-12, max_iter: int = 40) -> tuple[np.ndarray, np.ndarray, float]:
    """The Bautin point of ``x' = f(x, p)`` near ``(x, p)``: on the Hopf curve (each point
    the Hopf point with parameter ``k`` free, :func:`refine_hopf`) as a function of
    parameter ``j``, the zero of the first Lyapunov coefficient, by the secant method in
    ``p[j]`` from ``p[j]`` and ``other``.  Returns ``(x, p, l1)``; raises ConvergenceError."""
    from .bifurcations import hopf
    from .errors import ConvergenceError

    def at(v):
        q = np.array(p, float)
        q[j] = v
        xs, ps = refine_hopf(f, x, q, k)
        return hopf.normal_form(f, xs, ps).l1, xs, ps

    v0, v1 = float(p[j]), float(other)
    g0, _, _ = at(v0)
    for _ in range(max_iter):
        g1, xs, ps = at(v1)
        if g1 == 0 or abs(v1 - v0) <= tol * (1 + abs(v1)):
            return xs, ps, g1
        if g1 == g0:
            break
        v0, v1, g0 = v1, v1 - g1 * (v1 - v0) / (g1 - g0), g1
        if not math.isfinite(v1):
            break
    raise ConvergenceError("the secant method on the first Lyapunov coefficient did not converge")
