"""Basins of attraction of a hybrid model, by vectorised event-driven simulation.

Everything comes from the model declaration: the vector field of every mode
(``model.modes[...].field``), the guard and crossing direction of every
switching surface (``model.surfaces``) and the transitions with their reset
maps (``model.exits(mode)``: every exit of a mode is watched).  From these, one CasADi ``SX`` function per mode
is built -- a classical Runge-Kutta (RK4) step together with the exit guard and
its time derivative at both ends of the step -- and evaluated over all the
points of a grid at once.

Integration (:func:`integrate`): fixed steps ``h``; every point carries its own
mode.  After each step the exit guard of the point's mode is interpolated over
the step by the cubic Hermite polynomial built from its values and time
derivatives at the two ends; the first sign change in the surface's declared
direction (sampled on sub-intervals, so that a tangential dip below the surface
between the step ends is caught as well) is refined by bisection, the state is
interpolated to the crossing (cubic Hermite again, from the states and vector
fields at the step ends), the reset map is applied, the mode switches, and the
rest of the step is integrated in the new mode.

Classification (:func:`basins`): the caller says which attractor is which,
with :class:`Attractor` tests evaluated on the simulated batch -- for example
:func:`entered` (the trajectory entered a given mode) or :func:`near` (it ends
within a tolerance of a given state).  Attractors flagged ``absorbing`` let a
point stop as soon as its test holds.

Evaluation backends: ``"numpy"`` interprets the CasADi ``SX`` algorithm of each
function with numpy array operations (one vector operation per instruction, over
all points), ``"casadi"`` calls ``Function.map`` over the points; ``"auto"``
(default) uses numpy when every instruction is supported and checks it against
CasADi at a random point first.  Both give the same numbers to rounding.

Nothing here is specific to a model; see ``figures/`` for the drill-string basins.
"""
from __future__ import annotations

import dataclasses
import math
import sys
import time
from typing import Callable, Mapping, Sequence

import casadi as ca
import numpy as np

from .errors import ModelError, OptionError
from .model import HybridModel
from .simulate import Segment

__all__ = ["Vectorised", "Batch", "Attractor", "BasinMap", "integrate", "basins", "classify",
           "entered", "near", "never_entered"]


# =============================================================================== vectorised functions
class _Unsupported(Exception):
    pass


def _cmp(fun):
    return lambda a, b: np.asarray(fun(a, b), float) * 1.0


_UNARY = {
    ca.OP_ASSIGN: lambda a: a, ca.OP_NEG: np.negative, ca.OP_EXP: np.exp, ca.OP_LOG: np.log,
    ca.OP_SQRT: np.sqrt, ca.OP_SQ: np.square, ca.OP_TWICE: lambda a: 2.0 * a,
    ca.OP_SIN: np.sin, ca.OP_COS: np.cos, ca.OP_TAN: np.tan, ca.OP_ASIN: np.arcsin,
    ca.OP_ACOS: np.arccos, ca.OP_ATAN: np.arctan, ca.OP_SINH: np.sinh, ca.OP_COSH: np.cosh,
    ca.OP_TANH: np.tanh, ca.OP_ASINH: np.arcsinh, ca.OP_ACOSH: np.arccosh, ca.OP_ATANH: np.arctanh,
    ca.OP_FLOOR: np.floor, ca.OP_CEIL: np.ceil, ca.OP_FABS: np.abs, ca.OP_SIGN: np.sign,
    ca.OP_INV: lambda a: 1.0 / a, ca.OP_NOT: lambda a: np.asarray(np.logical_not(a), float) * 1.0,
    ca.OP_LOG1P: np.log1p, ca.OP_EXPM1: np.expm1,
}
_BINARY = {
    ca.OP_ADD: np.add, ca.OP_SUB: np.subtract, ca.OP_MUL: np.multiply, ca.OP_DIV: np.divide,
    ca.OP_POW: np.power, ca.OP_CONSTPOW: np.power, ca.OP_ATAN2: np.arctan2,
    ca.OP_FMIN: np.fmin, ca.OP_FMAX: np.fmax, ca.OP_FMOD: np.fmod, ca.OP_COPYSIGN: np.copysign,
    ca.OP_HYPOT: np.hypot,
    ca.OP_LT: _cmp(np.less), ca.OP_LE: _cmp(np.less_equal), ca.OP_EQ: _cmp(np.equal),
    ca.OP_NE: _cmp(np.not_equal), ca.OP_AND: _cmp(np.logical_and), ca.OP_OR: _cmp(np.logical_or),
    ca.OP_IF_ELSE_ZERO: lambda c, v: np.where(np.asarray(c) != 0, v, 0.0),
}


class Vectorised:
    """A CasADi function evaluated over many points at once.

    Call it with one array per input, each of shape ``(numel, N)`` (one column
    per point) or ``(numel,)`` (the same value for every point); it returns one
    ``(numel, N)`` array per output.

    Parameters
    ----------
    fn : casadi.Function
        Inputs and outputs are read as column vectors (column-major order).
    backend : {"auto", "numpy", "casadi"}
        ``"numpy"``: the function's ``SX`` algorithm replayed with numpy array
        operations, one per instruction.  ``"casadi"``: ``fn.map(N)``.
        ``"auto"``: numpy where possible (checked against CasADi once), else CasADi.
    """

    def __init__(self, fn: ca.Function, backend: str = "auto") -> None:
        if backend not in ("auto", "numpy", "casadi"):
            raise OptionError(f"backend must be 'auto', 'numpy' or 'casadi', got {backend!r}")
        self.fn = fn
        self.n_in = [fn.numel_in(i) for i in range(fn.n_in())]
        self.n_out = [fn.numel_out(i) for i in range(fn.n_out())]
        self._maps: dict[int, ca.Function] = {}
        self._program = None
        if backend in ("auto", "numpy"):
            try:
                self._program = self._compile()
                if backend == "auto" and not self._agrees():
                    self._program = None
            except _Unsupported as e:
                if backend == "numpy":
                    raise OptionError(f"function {fn.name()} cannot be evaluated with numpy: {e}") from None
                self._program = None
        self.backend = "numpy" if self._program is not None else "casadi"

    # ------------------------------------------------------------------ numpy program
    def _compile(self):
        fn = self.fn
        if not fn.is_a("SXFunction"):
            raise _Unsupported("not an SX function")
        rows_in = [np.asarray(fn.sparsity_in(i).find(), int) for i in range(fn.n_in())]
        rows_out = [np.asarray(fn.sparsity_out(i).find(), int) for i in range(fn.n_out())]
        prog = []
        for k in range(fn.n_instructions()):
            op = fn.instruction_id(k)
            o = fn.instruction_output(k)
            i = fn.instruction_input(k)
            if op == ca.OP_CONST:
                prog.append(("c", o[0], float(fn.instruction_constant(k))))
            elif op == ca.OP_INPUT:
                prog.append(("i", o[0], (i[0], int(rows_in[i[0]][i[1]]))))
            elif op == ca.OP_OUTPUT:
                prog.append(("o", (o[0], int(rows_out[o[0]][o[1]])), i[0]))
            elif op in _UNARY:
                prog.append(("u", o[0], (_UNARY[op], i[0])))
            elif op in _BINARY:
                prog.append(("b", o[0], (_BINARY[op], i[0], i[1])))
            else:
                raise _Unsupported(f"instruction {op} (see casadi.OP_*) has no numpy counterpart")
        return prog, fn.sz_w()

    def _agrees(self) -> bool:
        rng = np.random.default_rng(1)
        args = [rng.uniform(0.5, 1.5, n) for n in self.n_in]
        ref = [np.asarray(v, float).ravel(order="F") for v in self.fn(*[ca.DM(a) for a in args])] \
            if self.fn.n_out() > 1 else [np.asarray(self.fn(*[ca.DM(a) for a in args]), float).ravel(order="F")]
        got = self._run([a.reshape(-1, 1) for a in args], 1)
        return all(np.allclose(r, g[:, 0], rtol=1e-12, atol=1e-12, equal_nan=True) for r, g in zip(ref, got))

    def _run(self, args: list[np.ndarray], n: int) -> list[np.ndarray]:
        prog, nw = self._program
        w: list = [0.0] * max(nw, 1)
        out = [np.zeros((m, n)) for m in self.n_out]
        with np.errstate(all="ignore"):
            for kind, dst, a in prog:
                if kind == "b":
                    w[dst] = a[0](w[a[1]], w[a[2]])
                elif kind == "u":
                    w[dst] = a[0](w[a[1]])
                elif kind == "i":
                    w[dst] = args[a[0]][a[1]]
                elif kind == "c":
                    w[dst] = a
                else:
                    out[dst[0]][dst[1]] = w[a]
        return out

    # ------------------------------------------------------------------ call
    def __call__(self, *args) -> list[np.ndarray]:
        if len(args) != len(self.n_in):
            raise TypeError(f"{self.fn.name()} takes {len(self.n_in)} inputs, got {len(args)}")
        arrs, n = [], 1
        for a, m in zip(args, self.n_in):
            a = np.asarray(a, float)
            if a.ndim <= 1:
                a = a.reshape(m)
                arrs.append(a)
            else:
                if a.shape[0] != m:
                    raise ValueError(f"{self.fn.name()}: input has {a.shape[0]} rows, expected {m}")
                if a.shape[1] == 1:
                    a = a[:, 0]
                elif n not in (1, a.shape[1]):
                    raise ValueError(f"{self.fn.name()}: inputs with {n} and {a.shape[1]} points")
                else:
                    n = a.shape[1]
                arrs.append(a)
        if self._program is not None:
            # scalars stay Python floats: parameter-only subexpressions cost nothing per point
            rows = [[float(v) for v in a] if a.ndim == 1 else a for a in arrs]
            return self._run(rows, n)
        if n not in self._maps:
            if len(self._maps) > 16:
                self._maps.clear()
            self._maps[n] = self.fn.map(n)
        full = [np.broadcast_to(a[:, None], (a.shape[0], n)) if a.ndim == 1 else a for a in arrs]
        res = self._maps[n](*[ca.DM(np.ascontiguousarray(a)) for a in full])
        res = res if isinstance(res, (list, tuple)) else [res]
        return [np.asarray(r, float).reshape(m, n) for r, m in zip(res, self.n_out)]


# =============================================================================== the integrator
@dataclasses.dataclass
class Batch:
    """State of many simulated points (one column each).

    Attributes
    ----------
    modes, state_names : tuple of str
        Mode names (``mode`` indexes them) and state names (rows of ``x``).
    x : ndarray (n_states, N)
        Final states (after the last reset).
    mode : ndarray (N,) of int
        Final modes.
    t : ndarray (N,)
        Time each point was integrated to (s); less than ``t_end`` where it stopped early.
    entered : ndarray (n_modes, N) of bool
        Whether the point entered each mode through a transition.
    first_entry : ndarray (n_modes, N)
        Time of that first entry (s; NaN where never entered).
    events : ndarray (N,) of int
        Number of transitions.
    stopped : ndarray (N,) of bool
        Stopped early by the ``stop`` test.
    trajectories : list or None
        With ``record=True``: per point, its segments (:class:`contin.simulate.Segment`).
    """

    modes: tuple[str, ...]
    state_names: tuple[str, ...]
    x: np.ndarray
    mode: np.ndarray
    t: np.ndarray
    entered: np.ndarray
    first_entry: np.ndarray
    events: np.ndarray
    stopped: np.ndarray
    truncated: int = 0
    trajectories: list[list[Segment]] | None = None

    def mode_index(self, name: str) -> int:
        try:
            return self.modes.index(name)
        except ValueError:
            raise ModelError(f"unknown mode {name!r}; modes: {', '.join(self.modes)}") from None

    def state_index(self, name: str) -> int:
        try:
            return self.state_names.index(name)
        except ValueError:
            raise ModelError(f"unknown state {name!r}; states: {', '.join(self.state_names)}") from None

    def __len__(self) -> int:
        return self.x.shape[1]


class _ModeStep:
    """RK4 step of one mode with the guards of all its exits, as vectorised CasADi
    functions (every exit of the mode is watched: ``model.exits``)."""

    def __init__(self, model: HybridModel, mode: str, backend: str):
        x, p = model.x, model.psym
        h = ca.SX.sym("h")
        f = model.vector_field(mode)
        k1 = f(x, p)
        k2 = f(x + h / 2 * k1, p)
        k3 = f(x + h / 2 * k2, p)
        k4 = f(x + h * k3, p)
        x1 = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        f1 = f(x1, p)
        outs = [x1, k1, f1]
        self.surfaces: list[str] = []
        self.targets: list[str] = []
        self.resets: list[Vectorised] = []
        for tr in model.exits(mode):
            surf = model.surfaces[tr.surface]
            if surf.where is not None:
                raise ModelError(f"basins: surface {surf.name} is restricted by a where-condition, "
                                 f"which the batch integrator does not handle; use "
                                 f"contin.simulate.hybrid for such models")
            # q > 0 before a crossing in the declared direction, q <= 0 after it
            q = -surf.direction * surf.guard
            gq = ca.Function("gq", [x, p], [q, ca.gradient(q, x)])
            q0, g0 = gq(x, p)
            q1, g1 = gq(x1, p)
            outs += [q0, ca.dot(g0, k1), q1, ca.dot(g1, f1)]
            self.surfaces.append(tr.surface)
            self.targets.append(tr.target)
            self.resets.append(Vectorised(ca.Function(f"reset_{mode}_{tr.surface}", [x, p],
                                                      [tr.reset]), backend))
        self.step = Vectorised(ca.Function(f"rk4_{mode}", [x, p, h], outs), backend)


def _hermite_basis(th):
    th2 = th * th
    th3 = th2 * th
    return 2 * th3 - 3 * th2 + 1, th3 - 2 * th2 + th, -2 * th3 + 3 * th2, th3 - th2


_SAMPLES = np.linspace(0.0, 1.0, 9)[:, None]
_BASIS = _hermite_basis(_SAMPLES)


def _crossings(q0, qd0, q1, qd1, h, bisections: int = 40):
    """First crossing (q from > 0 to <= 0) of the Hermite cubic over the step.

    Returns ``(hit, theta)``: a boolean per point and the fraction of the step
    (meaningful where ``hit``)."""
    a, b = h * qd0, h * qd1
    Q = _BASIS[0] * q0 + _BASIS[1] * a + _BASIS[2] * q1 + _BASIS[3] * b       # (9, n)
    c = (Q[:-1] > 0) & (Q[1:] <= 0)
    c[0] |= (q0 == 0) & (qd0 < 0)
    hit = c.any(axis=0)
    theta = np.zeros(q0.shape)
    if not hit.any():
        return hit, theta
    j = np.argmax(c[:, hit], axis=0)
    lo = _SAMPLES[j, 0].copy()
    hi = _SAMPLES[j + 1, 0].copy()
    qa, aa, qb, bb = q0[hit], a[hit], q1[hit], b[hit]
    immediate = (qa == 0) & (qd0[hit] < 0) & (j == 0)
    for _ in range(bisections):
        mid = 0.5 * (lo + hi)
        h00, h10, h01, h11 = _hermite_basis(mid)
        v = h00 * qa + h10 * aa + h01 * qb + h11 * bb
        pos = v > 0
        lo = np.where(pos, mid, lo)
        hi = np.where(pos, hi, mid)
    th = np.where(immediate, 0.0, hi)
    theta[hit] = th
    return hit, theta


class _Progress:
    def __init__(self, progress, label: str):
        self.cb = progress if callable(progress) else None
        self.bar = progress is None and sys.stderr.isatty() or progress is True
        self.label = label
        self.last = -1.0
        self.t0 = time.perf_counter()

    def __call__(self, frac: float, done: bool = False) -> None:
        if self.cb is not None:
            self.cb(frac)
            return
        if not self.bar:
            return
        now = time.perf_counter()
        if not done and now - self.last < 0.1:
            return
        self.last = now
        n = 30
        k = int(round(frac * n))
        sys.stderr.write(f"\r{self.label} [{'#' * k}{' ' * (n - k)}] {100 * frac:5.1f}% "
                         f"{now - self.t0:6.1f} s")
        if done:
            sys.stderr.write("\n")
        sys.stderr.flush()


_STEPS: dict[tuple, dict[str, _ModeStep]] = {}


def _mode_steps(model: HybridModel, backend: str) -> dict[str, _ModeStep]:
    key = (model.fingerprint(), backend)
    if key not in _STEPS:
        _STEPS[key] = {m: _ModeStep(model, m, backend) for m in model.modes}
    return _STEPS[key]


def integrate(model: HybridModel, x0, t_end: float, dt: float, mode0: str | Sequence = None, *,
              values: Mapping[str, float] | None = None,
              stop: Callable[[Batch], np.ndarray] | None = None, stop_every: int = 10,
              stop_on_entry: Sequence[str] = (), record: bool = False, max_events: int = 4,
              progress=None, backend: str = "auto") -> Batch:
    """Simulate many initial states of the hybrid model at once.

    Parameters
    ----------
    model : HybridModel
        Its declared modes, surfaces and transitions drive everything.
    x0 : array (n_states, N) or (n_states,)
        Initial states, one column per point.
    t_end, dt : float
        Final time and (largest) step, s; the step actually used is
        ``t_end / ceil(t_end / dt)``.
    mode0 : str or sequence
        Initial mode: one name for all points, or one name/index per point
        (default: the model's first mode).
    values : mapping, optional
        Parameter values (default: the model's base values); validated.
    stop : callable, optional
        ``stop(batch) -> bool array``: points where it holds stop being integrated
        (checked every ``stop_every`` steps).
    stop_on_entry : sequence of str
        Modes whose entry stops a point at once (right after the reset).
    record : bool
        Keep every point's trajectory (for a few points: plots).
    max_events : int
        Most transitions a point may take within one step (a guard against
        zero-time loops); the rest of such a step is dropped and counted in
        ``Batch.truncated``.
    progress : callable, bool or None
        ``progress(fraction)`` is called as the integration proceeds; ``True``
        draws a bar on stderr, ``None`` (default) draws it only when stderr is a
        terminal, ``False`` is quiet.
    backend : {"auto", "numpy", "casadi"}
        How the CasADi functions are evaluated (see :class:`Vectorised`).
    """
    if not (isinstance(dt, (int, float)) and dt > 0 and math.isfinite(dt)):
        raise OptionError(f"integrate: dt must be a positive number, got {dt!r}")
    if not (isinstance(t_end, (int, float)) and t_end >= 0 and math.isfinite(t_end)):
        raise OptionError(f"integrate: t_end must be a non-negative number, got {t_end!r}")
    if max_events < 1:
        raise OptionError(f"integrate: max_events must be at least 1, got {max_events!r}")
    vals = model.validate(dict(values or {}))
    pv = model.pvec(vals)
    modes = tuple(model.modes)
    ns = len(model.state_names)
    X = np.array(x0, float)
    if X.ndim == 1:
        X = X.reshape(ns, 1)
    if X.shape[0] != ns:
        raise OptionError(f"integrate: x0 must have {ns} rows (states {', '.join(model.state_names)}), "
                          f"got shape {X.shape}")
    N = X.shape[1]
    X = np.ascontiguousarray(X)
    if mode0 is None:
        mode0 = modes[0]
    if isinstance(mode0, str):
        if mode0 not in modes:
            raise ModelError(f"unknown mode {mode0!r}; modes: {', '.join(modes)}")
        M = np.full(N, modes.index(mode0), int)
    else:
        M = np.array([modes.index(m) if isinstance(m, str) else int(m) for m in mode0], int)
        if M.shape != (N,) or M.min(initial=0) < 0 or M.max(initial=0) >= len(modes):
            raise OptionError(f"integrate: mode0 must name one mode per point ({N} points)")
    steps = _mode_steps(model, backend)
    info = [steps[m] for m in modes]
    targets = [[modes.index(t) for t in s.targets] for s in info]
    for name in stop_on_entry:
        if name not in modes:
            raise ModelError(f"unknown mode {name!r} in stop_on_entry; modes: {', '.join(modes)}")
    halt = np.array([m in stop_on_entry for m in modes], bool)
    T = np.zeros(N)
    entered = np.zeros((len(modes), N), bool)
    first = np.full((len(modes), N), np.nan)
    events = np.zeros(N, int)
    stopped = np.zeros(N, bool)
    truncated = 0
    n_steps = max(1, int(math.ceil(t_end / dt - 1e-9))) if t_end > 0 else 0
    h = t_end / n_steps if n_steps else 0.0
    rec = None
    if record:
        rec = [[(0.0, int(M[i]), X[:, i].copy(), None)] for i in range(N)]
    bar = _Progress(progress, "integrate")

    def batch() -> Batch:
        return Batch(modes, tuple(model.state_names), X, M, T, entered, first, events, stopped, truncated)

    # the active points, compacted: their states, modes, times and global indices
    ia = np.arange(N)
    Xa, Ma, Ta = X.copy(), M.copy(), T.copy()

    def sync() -> None:
        X[:, ia] = Xa
        M[ia] = Ma
        T[ia] = Ta

    for step in range(n_steps):
        if ia.size == 0:
            break
        rem = np.full(ia.size, h)
        done = None
        for _sub in range(max_events + 1):
            live = rem > 0
            nlive = int(np.count_nonzero(live))
            if nlive == 0:
                break
            for k in range(len(modes)):
                inmode = Ma == k
                if nlive == ia.size and inmode.all():
                    pos = slice(None)
                else:
                    pos = np.flatnonzero(live & inmode)
                    if pos.size == 0:
                        continue
                xs = Xa[:, pos]
                hs = rem[pos]
                st = info[k]
                out = st.step(xs, pv, hs[None, :])
                x1, f0, f1 = out[0], out[1], out[2]
                n_here = x1.shape[1]
                hit = np.zeros(n_here, bool)
                th = None
                exit_of = None
                for e in range(len(st.surfaces)):
                    q0, a0, q1, a1 = (out[3 + 4 * e + j][0] for j in range(4))
                    # the cubic stays above min(q0, q1) - 4/27 (|h q0'| + |h q1'|): only
                    # points below that bound can cross within the step
                    cand = np.flatnonzero(np.minimum(q0, q1) - (4.0 / 27.0) * hs *
                                          (np.abs(a0) + np.abs(a1)) <= 0)
                    if cand.size:
                        hc, tc = _crossings(q0[cand], a0[cand], q1[cand], a1[cand], hs[cand])
                        if th is None:
                            th = np.full(n_here, np.inf)
                            exit_of = np.full(n_here, -1)
                        first_here = hc & (tc < th[cand])     # the earliest exit wins
                        sel = cand[first_here]
                        th[sel] = tc[first_here]
                        exit_of[sel] = e
                        hit[sel] = True
                if isinstance(pos, slice):
                    if not hit.any():          # every active point, no crossing: the common case
                        Xa = x1
                        Ta += hs
                        rem[:] = 0.0
                        if rec is not None:
                            for i in range(ia.size):
                                rec[ia[i]].append((Ta[i], k, x1[:, i].copy(), None))
                        nlive = 0
                        break
                    pos = np.arange(ia.size)
                nh = ~hit
                pn = pos[nh]
                Xa[:, pn] = x1[:, nh]
                Ta[pn] += hs[nh]
                rem[pn] = 0.0
                if rec is not None:
                    for c in np.flatnonzero(nh):
                        i = pos[c]
                        rec[ia[i]].append((Ta[i], k, x1[:, c].copy(), None))
                if hit.any():
                    ph = pos[hit]
                    jj = ia[ph]
                    t_ = th[hit]
                    hh = hs[hit]
                    b00, b10, b01, b11 = _hermite_basis(t_)
                    xc = b00 * xs[:, hit] + b10 * hh * f0[:, hit] + b01 * x1[:, hit] + b11 * hh * f1[:, hit]
                    ex = exit_of[hit]
                    xr = np.empty_like(xc)
                    tgt = np.empty(ex.size, int)
                    for e in np.unique(ex):
                        sel = ex == e
                        xr[:, sel] = st.resets[e](xc[:, sel], pv)[0]
                        tgt[sel] = targets[k][e]
                    Ta[ph] += t_ * hh
                    Xa[:, ph] = xr
                    Ma[ph] = tgt
                    newly = ~entered[tgt, jj]
                    first[tgt[newly], jj[newly]] = Ta[ph][newly]
                    entered[tgt, jj] = True
                    events[jj] += 1
                    r = (1.0 - t_) * hh
                    r[r <= 1e-12 * h] = 0.0
                    stop_now = halt[tgt]
                    if stop_now.any():
                        r[stop_now] = 0.0
                        if done is None:
                            done = np.zeros(ia.size, bool)
                        done[ph[stop_now]] = True
                    rem[ph] = r
                    if rec is not None:
                        for c, i in enumerate(ph):
                            rec[ia[i]].append((Ta[i], k, xc[:, c].copy(), st.surfaces[ex[c]]))
                            rec[ia[i]].append((Ta[i], int(tgt[c]), xr[:, c].copy(), None))
                live = rem > 0
                nlive = int(np.count_nonzero(live))
        left = rem > 0
        if left.any():
            truncated += int(left.sum())
            Ta[left] += rem[left]
        if done is not None:
            sync()
            stopped[ia[done]] = True
            keep = ~done
            ia, Xa, Ma, Ta = ia[keep], Xa[:, keep], Ma[keep], Ta[keep]
        if stop is not None and ((step + 1) % stop_every == 0 or step == n_steps - 1):
            sync()
            s = np.asarray(stop(batch()), bool)[ia]
            if s.any():
                stopped[ia[s]] = True
                keep = ~s
                ia, Xa, Ma, Ta = ia[keep], Xa[:, keep], Ma[keep], Ta[keep]
        bar((step + 1) / n_steps)
    sync()
    bar(1.0, done=True)
    out = batch()
    out.truncated = truncated
    if rec is not None:
        out.trajectories = [_segments(r, modes) for r in rec]
    return out


def _segments(entries, modes) -> list[Segment]:
    segs: list[Segment] = []
    cur_mode, ts, xs = None, [], []
    for t, k, x, ended in entries:
        if k != cur_mode and ts:
            segs.append(Segment(modes[cur_mode], np.array(ts), np.array(xs).T, None))
            ts, xs = [], []
        cur_mode = k
        ts.append(t)
        xs.append(x)
        if ended is not None:
            segs.append(Segment(modes[cur_mode], np.array(ts), np.array(xs).T, ended))
            ts, xs, cur_mode = [], [], None
    if ts:
        segs.append(Segment(modes[cur_mode], np.array(ts), np.array(xs).T, None))
    return segs


# =============================================================================== attractors and basins
@dataclasses.dataclass(frozen=True)
class Attractor:
    """How to recognise an attractor in a simulated :class:`Batch`.

    ``test(batch)`` returns a boolean per point.  ``absorbing=True`` declares
    that once the test holds it holds for good, so a point may stop early.
    """

    name: str
    test: Callable[[Batch], np.ndarray]
    absorbing: bool = False
    #: for :func:`entered`: the mode whose entry decides (points stop right there)
    enters: str | None = None


def entered(mode: str, name: str | None = None) -> Attractor:
    """Points whose trajectory entered ``mode`` through a transition (absorbing)."""
    def test(b: Batch) -> np.ndarray:
        return b.entered[b.mode_index(mode)].copy()
    return Attractor(name or f"entered {mode}", test, absorbing=True, enters=mode)


def never_entered(mode: str, name: str | None = None) -> Attractor:
    """Points whose trajectory never entered ``mode`` (judged at the end; not absorbing)."""
    def test(b: Batch) -> np.ndarray:
        return ~b.entered[b.mode_index(mode)]
    return Attractor(name or f"never entered {mode}", test, absorbing=False)


def near(state, tol: float, name: str, scale=None, mode: str | None = None,
         absorbing: bool = False) -> Attractor:
    """Points within ``tol`` of ``state``: ``max_i |x_i - state_i| / scale_i <= tol``
    (``scale`` default 1), optionally only while in ``mode``.

    Set ``absorbing=True`` only where the ball lies inside the basin of a stable
    attractor (then a point that reaches it may stop)."""
    s = np.asarray(state, float).reshape(-1, 1)
    sc = np.ones_like(s) if scale is None else np.asarray(scale, float).reshape(-1, 1)

    def test(b: Batch) -> np.ndarray:
        ok = np.max(np.abs(b.x - s) / sc, axis=0) <= tol
        if mode is not None:
            ok &= b.mode == b.mode_index(mode)
        return ok
    return Attractor(name, test, absorbing)


def classify(batch: Batch, attractors: Sequence[Attractor], otherwise: str | None = None):
    """Label every point: the index of the first attractor whose test holds,
    ``len(attractors)`` for ``otherwise`` (when given), else -1 (undecided)."""
    labels = np.full(len(batch), -1, int)
    for i, a in enumerate(attractors):
        ok = np.asarray(a.test(batch), bool) & (labels < 0)
        labels[ok] = i
    if otherwise is not None:
        labels[labels < 0] = len(attractors)
    return labels


@dataclasses.dataclass
class BasinMap:
    """A basin map on a grid of initial states.

    ``labels[i, j]`` is the attractor of the point ``(x[j], y[i])`` (an index
    into ``names``; -1: undecided within ``t_end``).  Grid values are cell
    centres; ``extent`` is ``(x_lo, x_hi, y_lo, y_hi)`` for ``imshow``.
    """

    axes: tuple[str, str]
    x: np.ndarray
    y: np.ndarray
    extent: tuple[float, float, float, float]
    labels: np.ndarray
    names: tuple[str, ...]
    values: dict[str, float]
    mode0: str
    t_end: float
    dt: float
    elapsed: float
    batch: Batch

    def mask(self, name: str) -> np.ndarray:
        return self.labels == self.names.index(name)

    def fraction(self, name: str) -> float:
        return float(np.mean(self.mask(name)))

    @property
    def undecided(self) -> int:
        return int(np.count_nonzero(self.labels < 0))


def _axis(spec, n: int) -> tuple[str, np.ndarray, float, float]:
    name = spec[0]
    if len(spec) == 2:
        v = np.asarray(spec[1], float)
        if v.ndim != 1 or v.size < 1:
            raise OptionError(f"basins: values of axis {name} must be a 1-D array")
        d = (v[-1] - v[0]) / (2 * (v.size - 1)) if v.size > 1 else 0.5
        return name, v, float(v[0] - d), float(v[-1] + d)
    lo, hi = float(spec[1]), float(spec[2])
    if not lo < hi:
        raise OptionError(f"basins: axis {name} needs low < high, got ({lo:g}, {hi:g})")
    edges = np.linspace(lo, hi, n + 1)
    return name, 0.5 * (edges[:-1] + edges[1:]), lo, hi


def basins(model: HybridModel, x: tuple, y: tuple, attractors: Sequence[Attractor], *,
           t_end: float, dt: float, mode0: str | None = None,
           values: Mapping[str, float] | None = None, resolution: int | tuple[int, int] = 200,
           state: Mapping[str, float] | None = None, otherwise: str | None = None,
           progress=None, backend: str = "auto", stop_every: int = 10) -> BasinMap:
    """Basins of attraction on a grid of initial states.

    Parameters
    ----------
    x, y : tuple
        The two gridded states: ``(state_name, low, high)`` (a grid of
        ``resolution`` cell centres) or ``(state_name, values)``.
    attractors : sequence of Attractor
        Tried in order; e.g. ``[entered("stick", "stick-slip"), near(x_star, 0.1, "fixed point")]``.
        Absorbing ones let points stop as soon as they are decided.
    t_end, dt : float
        Simulated time and step (s).
    mode0 : str
        Mode every grid point starts in (default: the model's first mode).
    values : mapping, optional
        Parameter values (default: base values).
    resolution : int or (nx, ny)
        Grid size for axes given by bounds (default 200 x 200).
    state : mapping, optional
        Values of the states that are not gridded (models with more than two states).
    otherwise : str, optional
        Name for points no attractor test claims (default: they stay undecided, -1).
    progress : callable, bool or None
        As in :func:`integrate`; default: a bar on stderr when it is a terminal.
    """
    nx, ny = (resolution, resolution) if isinstance(resolution, int) else resolution
    if min(nx, ny) < 1:
        raise OptionError(f"basins: resolution must be positive, got {resolution!r}")
    xn, xv, xlo, xhi = _axis(x, nx)
    yn, yv, ylo, yhi = _axis(y, ny)
    names = list(model.state_names)
    for n in (xn, yn):
        if n not in names:
            raise ModelError(f"unknown state {n!r}; states: {', '.join(names)}")
    if xn == yn:
        raise OptionError("basins: the two axes must be different states")
    state = dict(state or {})
    rest = [n for n in names if n not in (xn, yn)]
    missing = [n for n in rest if n not in state]
    if missing:
        raise OptionError(f"basins: give the values of the other states: {', '.join(missing)}")
    XX, YY = np.meshgrid(xv, yv)
    X0 = np.zeros((len(names), XX.size))
    X0[names.index(xn)] = XX.ravel()
    X0[names.index(yn)] = YY.ravel()
    for n in rest:
        X0[names.index(n)] = float(state[n])
    absorbing = [a for a in attractors if a.absorbing and a.enters is None]
    on_entry = [a.enters for a in attractors if a.enters is not None]

    def stop(b: Batch) -> np.ndarray:
        s = np.zeros(len(b), bool)
        for a in absorbing:
            s |= np.asarray(a.test(b), bool)
        return s

    t0 = time.perf_counter()
    mode0 = mode0 or next(iter(model.modes))
    b = integrate(model, X0, t_end, dt, mode0, values=values, stop=stop if absorbing else None,
                  stop_every=stop_every, stop_on_entry=on_entry, progress=progress,
                  backend=backend)
    labels = classify(b, attractors, otherwise).reshape(XX.shape)
    nm = tuple(a.name for a in attractors) + ((otherwise,) if otherwise is not None else ())
    return BasinMap((xn, yn), xv, yv, (xlo, xhi, ylo, yhi), labels, nm,
                    model.validate(dict(values or {})), mode0, float(t_end), float(dt),
                    time.perf_counter() - t0, b)
