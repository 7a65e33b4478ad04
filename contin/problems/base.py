"""The contract every problem (one kind of solution object) fulfils.

A problem is a residual ``F(u, p) = 0`` in the unknowns ``u`` (states,
segment times) for parameters ``p``, with

* monitors ``M(u, p)``: test functions whose sign changes mark special points
  (tangential arrival on a surface, a smooth fold, ...);
* point data: orbit samples, stability and summaries of an accepted point.

Subclasses set ``unknown_names``, ``monitors`` and build the ``SX``
expressions in ``_build``; this class turns them into one CasADi function
that returns the residual, the monitors and all their first derivatives in a
single call (the hot path of Newton's method), and a second one for point
data that is evaluated once per accepted point, in batch.
"""
from __future__ import annotations

import dataclasses
import hashlib
from typing import Mapping, Sequence

import casadi as ca
import numpy as np

from .. import compiled
from ..errors import ContinError, ModelError
from ..flow import IntegrationOptions, SegmentPlan, differentiates_lifted, lifting
from ..model import HybridModel
from ..sensitivity import composed_flow, composed_parts
from .segments import Watch, interior_minimum, kinks, lower_bound_sx, touching


@dataclasses.dataclass(frozen=True)
class Monitor:
    """A test function evaluated along every branch.

    ``label`` names the special point at its zero; ``terminal`` ends the branch
    there (the object ceases to exist beyond it); ``kind`` is a free-form
    description ("non-smooth", "smooth", "existence").  A terminal monitor is
    positive where the object exists: a starting point where one is not is
    refused as virtual.

    ``undefined_at`` names the monitors at whose zero this one has no meaning (a
    multiplier test function at a tangential arrival, where the saltation matrix divides
    by the arrival rate, monitor ``transversality[...]``): it is not tracked on a curve
    that pins one of them (:meth:`Problem.tracked`), and its sign change reported at the
    terminal zero of one of them is dropped (:func:`contin.continuation._meaningless`).
    """

    name: str
    label: str
    terminal: bool
    kind: str
    message: str
    undefined_at: tuple[str, ...] = ()


@dataclasses.dataclass
class Expressions:
    """What a subclass builds: residual, monitors and point data as ``SX``."""

    F: ca.SX
    M: ca.SX
    orbit: list[ca.SX]              # per segment: (n_states x samples) matrix
    orbit_time: list[ca.SX]         # per segment: (1 x samples) times from the segment start
    orbit_modes: list[str]          # per segment: its mode
    stability: ca.SX                # matrix whose eigenvalues decide stability (or empty)
    errors: ca.SX = None            # integration error estimate per segment (column)
    watch: list = None              # per watch: (Watch, values, rates, times) at the macro-step nodes
    dense_watch: list = None        # the same at the dense samples (for the final check of a branch)


def observables_function(model: HybridModel, mode: str) -> ca.Function:
    """``(x, p) -> (g, dg/dt)``: the observables and their rates along the flow of ``mode``."""
    exprs = [e for e, _ in model.observables.values()]
    g = ca.vertcat(*exprs) if exprs else ca.SX(0, 1)
    gd = ca.jtimes(g, model.x, model.modes[mode].field) if exprs else ca.SX(0, 1)
    return ca.Function(f"obs_{mode}", [model.x, model.psym], [g, gd])


#: Points per batched evaluation of point data (a branch of any length reuses one function).
CHUNK = 64

#: A kink argument of a mode's field within this of 0 (relative to ``1 + |x0|``) at a
#: segment's start counts as a kink there (:meth:`Problem.kink_at_start`): a solution's
#: start state lies on its surface to the corrector's tolerance, on either side
KINK_TOLERANCE = 1e-8


class _Batched:
    """Zero-copy evaluation of a mapped point-data function: inputs one point per row,
    outputs dense numpy matrices with the points along columns."""

    def __init__(self, fn: ca.Function) -> None:
        ins = [ca.MX.sym(f"i{k}", fn.sparsity_in(k)) for k in range(fn.n_in())]
        outs = [ca.densify(o) for o in fn(*ins)]
        dense = ca.Function("dense_" + fn.name(), ins, outs)
        self._buf, self._eval = dense.buffer()
        self._args = [np.zeros(dense.nnz_in(k)) for k in range(dense.n_in())]
        self._shapes = [dense.size_out(k) for k in range(dense.n_out())]
        self._res = [np.zeros(r * c) for r, c in self._shapes]
        for k, a in enumerate(self._args):
            self._buf.set_arg(k, memoryview(a))
        for k, r in enumerate(self._res):
            self._buf.set_res(k, memoryview(r))

    def __call__(self, *rows: np.ndarray) -> list[np.ndarray]:
        for a, x in zip(self._args, rows):
            a[:] = np.ascontiguousarray(x, float).ravel()   # (points, n) row-major = (n, points) column-major
        self._eval()
        return [r.reshape(shape, order="F").copy() for r, shape in zip(self._res, self._shapes)]


def _extras(ex: Expressions) -> ca.SX:
    """The kernel's extra outputs: error estimate per segment, each watch's lower bound,
    each watch's values, rates and times at the macro-step nodes."""
    errors = ex.errors if ex.errors is not None else ca.SX(0, 1)
    bounds = [lower_bound_sx(t, v, r, w.own_exit) for w, v, r, t in (ex.watch or [])]
    return ca.vertcat(errors, *bounds, *[ca.vertcat(v.T, r.T, t.T) for _, v, r, t in (ex.watch or [])])


def _rows(F: ca.SX, M: ca.SX, pinned: tuple[int, ...],
          active: list[int]) -> tuple[ca.SX, ca.SX]:
    """``G = [F; M[pinned]]`` and the tracked monitors ``M[active]``."""
    G = ca.vertcat(F, *[M[k] for k in pinned])
    return G, (ca.vertcat(*[M[k] for k in active]) if active else ca.SX(0, 1))


def _joined(U, P, st, flows, direct, ng: int, nf: int) -> ca.MX:
    """The composed kernel's output column from the flows' ``(X, E, S)``: the direct
    part's values and derivatives, with the nodes' sensitivities joined by the chain rule
    (``st``: the start states' and step lengths' values and derivatives, per flow)."""
    nodes, sens = [], []
    for k, (Xk, Ek, Sk) in enumerate(flows):
        dxh = st[3 * k + 2]
        nodes += [Xk, Ek]
        # d(x0, h, free p)/dy: the start's derivatives, and the identity on the free p
        dy = ca.vertcat(dxh, ca.horzcat(ca.MX(nf, U.shape[0]), ca.MX.eye(nf)))
        sens.append((Sk, dy))
    Gm, Jd, Xm, *Jz = direct(U, P, *nodes)
    J = Jd
    for Jk, (Sk, dy) in zip(Jz, sens):
        # the nodes' sensitivities where the outputs depend on them (Jk is sparse)
        J = J + ca.mtimes(ca.mtimes(Jk, Sk), dy)
    return ca.vertcat(Gm[:ng], ca.vec(J[:ng, :]), Gm[ng:], ca.vec(J[ng:, :]), Xm)


class _Shared:
    """A lazily built attribute of a problem kept in its ``_lazy`` dict, which its clones
    (another instance of an identical model, a calibration: :meth:`Problem.calibrated`)
    share, so that what one builds the others use."""

    def __set_name__(self, owner, name: str) -> None:
        self.name = name

    def __get__(self, obj, owner=None):
        if obj is None:
            return self
        return obj.__dict__["_lazy"].get(self.name)

    def __set__(self, obj, value) -> None:
        obj.__dict__["_lazy"][self.name] = value


class Problem:
    """Base class: see the module docstring for the contract."""

    kind: str = "problem"
    # built when first used, shared by clones
    _twin = _Shared()
    _pointdata = _Shared()
    _stiffness = _Shared()
    _kinks = _Shared()
    _point_fn = _Shared()
    _point_values_fn = _Shared()
    _dense_watch = _Shared()

    def __init__(self, model: HybridModel, obj_name: str, opts: IntegrationOptions,
                 plan: tuple[SegmentPlan, ...] | None = None) -> None:
        self._lazy: dict[str, object] = {}      # the _Shared attributes (clones share it)
        self.model = model
        self._built = model          # whose symbols the expressions use (a clone shares them)
        self.obj_name = obj_name
        self.opts = opts
        self.unknown_names: list[str] = []
        self.monitors: list[Monitor] = []
        self.segment_modes: list[str] = []
        self.segment_labels: list[str] = []
        self.segment_time_index: list[int] = []     # index of each segment's duration in u
        self._plan = plan
        self.watch_exprs: list[ca.SX] = []          # per watch: its signed value (model states)
        u, ex = self._build()
        self.plan = tuple(self._plan or ())
        errors = ex.errors if ex.errors is not None else ca.SX(0, 1)
        self.n_errors = int(errors.shape[0])        # the first extra outputs
        self.watches: list[Watch] = [w for w, *_ in (ex.watch or [])]
        self.watch_nodes = [int(v.shape[1]) for _, v, _, _ in (ex.watch or [])]
        self._extra = _extras(ex)
        self.n_extra = int(self._extra.shape[0])
        self._touch: dict[int, ca.Function] = {}
        self._steppers: dict[tuple, object] = {}     # System's fused step functions (shared by clones)
        p = model.psym
        self.n = u.shape[0]
        F, M = ex.F, ex.M
        self.n_monitors = M.shape[0]
        ins = [u, p]
        tag = "".join(c if c.isalnum() else "_" for c in obj_name).strip("_").replace("__", "_")
        # the symbols the expressions were built with (a cached problem may serve another
        # instance of an identical model, whose symbols differ)
        self._u, self._p, self._F, self._M = u, p, F, M
        self._kernels: dict[tuple, ca.Function] = {}
        self._kernel_parts: dict[tuple, tuple | None] = {}      # Problem.kernel_parts'
        self._residuals: dict[tuple, ca.Function | None] = {}     # Problem.residual's
        # a flow built stepwise (flow.IntegrationOptions.form): the kernel composes the
        # lifted flows with mapaccum (see kernel)
        self.stepwise = any(g.name().startswith("step_") for g in
                            ca.Function("probe", [u, p], [F, M, self._extra]).find_functions())
        self._twin: tuple | None = None
        self.segment_samples = [o.shape[1] for o in ex.orbit]
        self.observable_names = list(model.observables)
        dense = ex.dense_watch or []
        self.dense_watch_nodes = [int(v.shape[1]) for _, v, _, _ in dense]
        # the point-data function is built when first used (pointdata): on a warm cache its
        # compiled twin is found by name without it
        self.point_name = f"point_{tag}"
        self._point_parts = (ins, ex.orbit, ex.orbit_time, ex.orbit_modes, ex.stability, dense, errors)
        self._pointdata: ca.Function | None = None
        self._stiffness: ca.Function | None = None
        self._kinks: tuple[ca.Function, list] | None = None
        self._batched: dict[int, ca.Function] = {}
        self._point_fn: ca.Function | None = None
        self._point_values_fn: ca.Function | None = None

    @property
    def pointdata(self) -> ca.Function:
        """``(u, p) -> (X, t, G, Gd, S, H, E)``: orbit samples and their times, observables
        and their time derivatives at the samples, the stability matrix, the dense watch
        values, the segments' error estimates (an SX function, built on first use)."""
        if self._pointdata is None:
            ins, orbits, orbit_times, modes, stability, dense, errors = self._point_parts
            model, p = self._built, ins[1]
            orbit = ca.horzcat(*orbits) if orbits else ca.SX(len(model.state_names), 0)
            times = ca.horzcat(*orbit_times) if orbit_times else ca.SX(1, 0)
            G, Gd = [], []
            for X, mode in zip(orbits, modes):
                obs = observables_function(model, mode)
                for j in range(X.shape[1]):
                    g, gd = obs(X[:, j], p)
                    G.append(g)
                    Gd.append(gd)
            nobs = len(self.observable_names)
            Gm = ca.horzcat(*G) if G and nobs else ca.SX(nobs, orbit.shape[1])
            Gdm = ca.horzcat(*Gd) if Gd and nobs else ca.SX(nobs, orbit.shape[1])
            interior = ca.vertcat(*[ca.vertcat(v.T, r.T, t.T) for _, v, r, t in dense]) if dense \
                else ca.SX(0, 1)
            self._pointdata = ca.Function(self.point_name, ins,
                                          [orbit, times, Gm, Gdm, stability, interior, errors],
                                          ["u", "p"], ["X", "t", "G", "Gd", "S", "H", "E"])
        return self._pointdata

    # -- to be provided by subclasses ---------------------------------------------
    def _build(self) -> tuple[ca.SX, Expressions]:
        raise NotImplementedError

    def guess(self, values: Mapping[str, float]) -> np.ndarray:
        """An initial approximation of ``u`` at the parameter values (not yet Newton-refined)."""
        raise NotImplementedError

    def declared_guess(self, values: Mapping[str, float]) -> np.ndarray:
        """The object's own guess function at ``values``: a finite state of the model's
        dimension, or a ModelError naming the object (a user's function that raises or
        returns something else is bad input, not an internal error)."""
        n = len(self.model.state_names)
        try:
            x = self.decl.guess(values)
        except ContinError:
            raise
        except Exception as e:
            raise ModelError(f"the guess function of object {self.obj_name} raised "
                             f"{type(e).__name__}: {' '.join(str(e).split())[:200]}") from None
        try:
            x = np.asarray(x, dtype=float)
        except (TypeError, ValueError):
            raise ModelError(f"the guess function of object {self.obj_name} returned "
                             f"{type(x).__name__}, not {n} numbers") from None
        if x.shape != (n,):
            raise ModelError(f"the guess function of object {self.obj_name} returned shape "
                             f"{x.shape}, not ({n},) (one value per state: "
                             f"{', '.join(self.model.state_names)})")
        if not np.all(np.isfinite(x)):
            raise ModelError(f"the guess function of object {self.obj_name} returned a "
                             f"non-finite state {x.tolist()}")
        return x

    def stability(self, S: np.ndarray) -> tuple[bool, np.ndarray]:
        """Stability flag and eigenvalues/multipliers from the point data matrix ``S``."""
        raise NotImplementedError

    def stabilities(self, S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`stability` for a stack of matrices ``S[k]``: flags and one row of
        eigenvalues/multipliers per point (subclasses may vectorise)."""
        res = [self.stability(Sk) for Sk in S]
        return np.array([r[0] for r in res], bool), np.array([r[1] for r in res])

    def scalars(self, u: np.ndarray) -> dict[str, float]:
        """Summaries read directly off ``u`` (period, segment times)."""
        return {}

    def scalar_columns(self, U: np.ndarray) -> dict[str, np.ndarray]:
        """:meth:`scalars` of many points (rows of ``U``): one array per summary."""
        out: dict[str, list[float]] = {}
        for u in U:
            for k, v in self.scalars(u).items():
                out.setdefault(k, []).append(v)
        return {k: np.array(v, float) for k, v in out.items()}

    # -- shared machinery ----------------------------------------------------------
    def tracked(self, pinned: tuple[int, ...] = ()) -> list[int]:
        """The monitors evaluated (and compared along a trace) when ``pinned`` are equations:
        all others but those undefined at the zero of a pinned one (``Monitor.undefined_at``:
        on a curve of a tangential arrival the multiplier test functions are round-off)."""
        names = {self.monitors[k].name for k in pinned}
        return [k for k, mon in enumerate(self.monitors)
                if k not in pinned and not names.intersection(mon.undefined_at)]

    def kernel(self, free: tuple[int, ...], pinned: tuple[int, ...] = ()) -> ca.Function:
        """The hot-path function for free parameters ``free`` (indices) with monitors
        ``pinned`` added as equations.

        ``kernel(u, p)`` returns one column ``[G; vec(G_y); M; vec(M_y)]``
        (column-major), with ``y = [u, p[free]]``, ``G = [F; M[pinned]]`` and
        ``M`` the other monitors (those of :meth:`tracked`): one call, one conversion
        per Newton step.  Derivatives are taken only in the directions that are solved for.  A problem
        with stepwise flows (``IntegrationOptions.form``) gets the same outputs from a
        composed ``MX`` function (:meth:`_composed_kernel`, its step blocks compiled);
        the others an ``SX`` function, compiled through :func:`contin.compiled.cached`.
        """
        key = (tuple(free), tuple(pinned))
        if key not in self._kernels:
            name = "kernel_f" + "_".join(map(str, free)) + ("_p" + "_".join(map(str, pinned)) if pinned else "")
            composed = self._composed_kernel(name, tuple(free), tuple(pinned)) if self.stepwise else None
            if composed is not None:
                # its step blocks are compiled (contin.sensitivity); the composition is not
                self._kernels[key] = composed
            else:
                def build() -> ca.Function:
                    p = self._p
                    y = ca.vertcat(self._u, *[p[i] for i in free])
                    G, M = _rows(self._F, self._M, pinned, self.tracked(pinned))
                    # one Jacobian of the stacked outputs: the forward sweeps through the flow
                    # are shared
                    GM = ca.vertcat(G, M)
                    JGM = ca.jacobian(GM, y)
                    ng = G.shape[0]
                    out = ca.vertcat(G, ca.vec(JGM[:ng, :]), M, ca.vec(JGM[ng:, :]), self._extra)
                    return ca.Function(name, [self._u, p], [out])
                # the compiled kernel is looked up before its Jacobian is built (a stepwise
                # problem's lifted twin was built above, to find it needs this fallback)
                self._kernels[key] = compiled.cached(build, *self._identity(), f"kernel{key}",
                                                     name=name)
        return self._kernels[key]

    def _lifted_twin(self, marked: bool) -> tuple:
        """The problem's expressions built once more with every flow lifted
        (:func:`contin.flow.lifting`): ``(u, flows, F, M, extra)``."""
        twin = object.__new__(type(self))
        # the instance's state (copies: _build may append to lists), its build outputs reset
        twin.__dict__.update({k: (list(v) if isinstance(v, list) else dict(v) if isinstance(v, dict)
                                  else v) for k, v in self.__dict__.items()})
        twin.__dict__.update(model=self._built, unknown_names=[], monitors=[], segment_modes=[],
                             segment_labels=[], segment_time_index=[], _plan=self.plan,
                             watch_exprs=[])
        with lifting(marked) as flows:
            u, ex = twin._build()
        return u, list(flows), ex.F, ex.M, _extras(ex)

    def _composed_kernel(self, name: str, free: tuple[int, ...],
                         pinned: tuple[int, ...]) -> ca.Function | None:
        """The kernel of :meth:`kernel` for stepwise flows, as an ``MX`` function.

        Each segment's macro steps are composed with ``mapaccum`` of one step function
        (expression size one step, whatever the number of steps); its nodes'
        sensitivities are carried through the steps in exactly the directions the segment
        depends on (its start state, its time, the free parameters), by the step's forward
        derivative in blocks compiled once per mode (:mod:`contin.sensitivity`), so that
        a new plan needs no compilation.  The rest of the problem is an ``SX``
        function of the unknowns and the lifted nodes, differentiated directly; the chain
        rule joins the two.  None where the problem's expressions differentiate a flow
        themselves (e.g. a monodromy matrix in a monitor), which the lifted form cannot
        represent: the direct (``SX`` call-node) kernel serves there."""
        pieces = self._pieces(tuple(free), tuple(pinned))
        if pieces is None:
            return None
        used, starts, direct, ng = pieces
        U, P = ca.MX.sym("u", self.n), ca.MX.sym("p", self._built.psym.shape[0])
        st = starts(U, P) if used else []
        st = [st] if not isinstance(st, (list, tuple)) else st
        q = ca.vertcat(*[P[i] for i in free])
        flows = []
        for k, fl in enumerate(used):
            flow = composed_flow(fl.step, fl.steps, fl.weights, free, f"flow{k}", fl.field,
                                 fl.sequence)
            flows.append(flow(st[3 * k], st[3 * k + 1], q, P))
        return ca.Function(name, [U, P], [_joined(U, P, st, flows, direct, ng, len(free))])

    def _pieces(self, free: tuple[int, ...], pinned: tuple[int, ...]):
        """``(used, starts, direct, ng)`` of :meth:`_composed_kernel` (the flows the
        outputs use; their start states and step lengths with derivatives in ``y``; the
        direct part; the rows of ``G``), or None where the kernel is not composed."""
        if self._twin is None:
            u, flows, F, M, extra = self._lifted_twin(marked=True)
            probe = ca.Function("probe", [u, self._built.psym, *[a for fl in flows for a in (fl.Z, fl.E)]],
                                [F, M])
            self._twin = False if differentiates_lifted(probe) else self._lifted_twin(marked=False)
        if self._twin is False:
            return None
        u, flows, F, M, extra = self._twin
        p = self._built.psym
        G, Mact = _rows(F, M, pinned, self.tracked(pinned))
        GM = ca.vertcat(G, Mact)
        outs = ca.vertcat(GM, extra)
        used = [fl for fl in flows if ca.depends_on(outs, ca.vertcat(ca.vec(fl.Z), ca.vec(fl.E)))]
        zs = [a for fl in used for a in (fl.Z, fl.E)]
        zall = ca.vertcat(*[ca.vec(z) for z in zs]) if zs else ca.SX(0, 1)
        if any(not (fl.p.is_symbolic() and ca.is_equal(fl.p, p)) or ca.depends_on(
                ca.vertcat(fl.x0, fl.h), zall) for fl in used):
            return None
        y = ca.vertcat(u, *[p[i] for i in free])
        # the direct part: values, derivatives in y and in every flow's nodes (sparse)
        direct = ca.Function("direct", [u, p, *zs], [GM, ca.jacobian(GM, y), extra] +
                             [ca.jacobian(GM, ca.vec(fl.Z)) for fl in used])
        # each flow's start state and step length, with their derivatives in y
        starts = ca.Function("starts", [u, p], [a for fl in used for a in
                                                (fl.x0, fl.h, ca.jacobian(ca.vertcat(fl.x0, fl.h), y))])
        return used, starts, direct, G.shape[0]

    def kernel_parts(self, free: tuple[int, ...], pinned: tuple[int, ...],
                     parts: int) -> tuple | None:
        """:meth:`kernel` of a composed problem split for evaluation on ``parts`` threads
        (:class:`contin.compiled.PartsEvaluator`): ``(pre, groups, post)`` with
        ``pre(u, p) -> [x0_k, h_k for each flow k; q]``, ``groups[j]``, the ``j``-th parts of
        the flows, as ``(k, fn)`` with ``fn(x0_k, h_k, q, p) -> (X, E, S_kj)``
        (:func:`contin.sensitivity.composed_parts`), and
        ``post(u, p, [X_k, E_k, S_k0, S_k1, ...] for each k) -> kernel(u, p)``, bit for bit;
        None where the kernel is not composed or no flow splits."""
        key = (tuple(free), tuple(pinned), parts)
        if key in self._kernel_parts:
            return self._kernel_parts[key]
        pieces = self._pieces(tuple(free), tuple(pinned)) if self.stepwise else None
        if pieces is None or not pieces[0]:
            self._kernel_parts[key] = None
            return None
        used, starts, direct, ng = pieces
        split = [composed_parts(fl.step, fl.steps, fl.weights, free, f"flow{k}", fl.field,
                                fl.sequence, parts) for k, fl in enumerate(used)]
        if all(len(sp) == 1 for sp in split):
            self._kernel_parts[key] = None
            return None
        U, P = ca.MX.sym("u", self.n), ca.MX.sym("p", self._built.psym.shape[0])
        st = starts(U, P)
        st = [st] if not isinstance(st, (list, tuple)) else st
        q = ca.vertcat(*[P[i] for i in free])
        pre = ca.Function("kernel_pre", [U, P], [a for k in range(len(used))
                                                 for a in (st[3 * k], st[3 * k + 1])] + [q])
        groups = [[(k, sp[j][0]) for k, sp in enumerate(split) if j < len(sp)]
                  for j in range(max(len(sp) for sp in split))]
        ins, flows = [U, P], []
        for k, sp in enumerate(split):
            n = used[k].x0.shape[0]
            X, E = ca.MX.sym(f"X{k}", n, used[k].steps), ca.MX.sym(f"E{k}", 1, used[k].steps)
            Ss = [ca.MX.sym(f"S{k}_{j}", n * used[k].steps, len(cols)) for j, (_, cols) in enumerate(sp)]
            ins += [X, E, *Ss]
            flows.append((X, E, ca.horzcat(*Ss)))
        post = ca.Function("kernel_post", ins, [_joined(U, P, st, flows, direct, ng, len(free))])
        self._kernel_parts[key] = (pre, groups, post)
        return self._kernel_parts[key]

    def residual(self, free: tuple[int, ...], pinned: tuple[int, ...] = ()) -> ca.Function | None:
        """``(u, p) -> G`` (the first rows of :meth:`kernel`'s output, no derivatives) for a
        problem whose kernel is composed (:meth:`_composed_kernel`), else None.  Its flows
        are the same steps without their sensitivities (one compiled step function
        ``mapaccum``'d per flow): the same numbers as the kernel's ``G``, at a fraction of
        its cost (1/7 at 4 states, 1/16 at 16, measured in the virtual machine), for the
        chord corrector (:meth:`contin.system.System.step`)."""
        return self._underived(free, pinned, False)

    def values(self, free: tuple[int, ...], pinned: tuple[int, ...] = ()) -> ca.Function | None:
        """``(u, p) -> [G; M; X]``: :meth:`kernel`'s values without their derivatives (the
        residual, the tracked monitors, the extra outputs), composed as :meth:`residual`
        is, or None where that is None: for the steps whose Jacobian is Broyden's
        (:meth:`contin.system.System.step`)."""
        return self._underived(free, pinned, True)

    def _underived(self, free: tuple[int, ...], pinned: tuple[int, ...],
                   rest: bool) -> ca.Function | None:
        key = (tuple(free), tuple(pinned), rest)
        if key in self._residuals:
            return self._residuals[key]
        if not (self.stepwise and self.kernel(free, pinned).is_a("MXFunction") and self._twin):
            self._residuals[key] = None
            return None
        u, flows, F, M, extra = self._twin
        p = self._built.psym
        G, Mact = _rows(F, M, pinned, self.tracked(pinned) if rest else [])
        outs = ca.vertcat(G, Mact, extra) if rest else G
        used = [fl for fl in flows if ca.depends_on(outs, ca.vertcat(ca.vec(fl.Z), ca.vec(fl.E)))]
        zs = [a for fl in used for a in (fl.Z, fl.E)]
        tag = "values" if rest else "residual"
        direct = ca.Function(f"{tag}_direct", [u, p, *zs], [outs])
        starts = ca.Function(f"{tag}_starts", [u, p], [a for fl in used for a in (fl.x0, fl.h)])
        U, P = ca.MX.sym("u", u.shape[0]), ca.MX.sym("p", p.shape[0])
        st = starts(U, P) if used else []
        st = [st] if not isinstance(st, (list, tuple)) else st
        nodes = []
        for k, fl in enumerate(used):
            content = hashlib.sha256(fl.step.serialize().encode()).hexdigest()
            step = compiled.cached(fl.step, "flow-step", content, name=f"flowstep_{content[:8]}")
            w = ca.DM.ones(1, fl.steps) if fl.weights is None else ca.DM(fl.weights).T
            X, E = step.mapaccum(f"{tag}_flow{k}", fl.steps, [0], [0])(
                st[2 * k], st[2 * k + 1] * w, ca.repmat(P, 1, fl.steps))
            nodes += [X, E]
        name = f"{tag}_f" + "_".join(map(str, free)) + ("_p" + "_".join(map(str, pinned)) if pinned else "")
        self._residuals[key] = ca.Function(name, [U, P], [ca.densify(direct(U, P, *nodes))])
        return self._residuals[key]

    def second_derivatives(self, free: tuple[int, ...]) -> ca.Function:
        """``(u, p) -> H`` with ``H[i, j*d + k] = d2 F_i / dy_j dy_k``, ``y = [u, p[free]]``,
        ``d = len(y)``: the residual's second derivatives, exact by algorithmic
        differentiation (for Newton's method on extended systems, e.g. two-parameter
        continuation with second-order conditions)."""
        p = self._p
        y = ca.vertcat(self._u, *[p[i] for i in free])
        J = ca.jacobian(self._F, y)
        rows = [ca.jacobian(J[i, :].T, y) for i in range(J.shape[0])]
        H = ca.vertcat(*[ca.reshape(r, 1, -1) for r in rows])
        return ca.Function("second_derivatives", [self._u, p], [H])

    def _identity(self) -> tuple[str, ...]:
        return (self.model.fingerprint(), self.kind, self.obj_name, self.opts.key(),
                ",".join(map(str, self.plan)))

    # -- watches and accuracy ------------------------------------------------------
    #: per segment, the factor its error estimate (the extrapolation tableau's, in the
    #: kernel's extra outputs) is multiplied by before it is compared with the tolerance:
    #: the ratio of the segment's global error, measured by step doubling at every node
    #: where the planner chose its plan, to that estimate there (at most 1; None: all 1;
    #: ``contin.planning._calibrated``)
    calibration: tuple[float, ...] | None = None

    def errors(self, extra: np.ndarray) -> np.ndarray:
        """Integration error of each segment, from a kernel's extra outputs: the tableau's
        estimate times :attr:`calibration`."""
        e = extra[: len(self.segment_modes)] if len(extra) else np.zeros(0)
        if self.calibration is not None and len(e):
            e = e * np.asarray(self.calibration, float)
        return e

    def calibrated(self, factors: Sequence[float]) -> "Problem":
        """This problem with :attr:`calibration` ``factors`` (a clone sharing its built
        functions, kernels and fused steps: the factors enter no expression)."""
        clone = object.__new__(type(self))
        clone.__dict__.update(self.__dict__)
        clone.calibration = tuple(float(k) for k in factors)
        return clone

    def watch_minima(self, extra: np.ndarray, dense: bool = False,
                     exact: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Interior minimum of every watch and its time in the segment, from a kernel's
        extra outputs (the watches' values and rates at the macro-step nodes), or, with
        ``dense``, from point data ``H`` with points along the last axis (arrays of shape
        (watches, points)).

        From the kernel, a watch whose cubic Hermite interpolant is bounded away from zero
        gets that positive lower bound (and time NaN) instead of its exact minimum: only
        the sign matters there, and the exact minimum is computed where it is near zero
        (everywhere with ``exact``).
        """
        nw = len(self.watches)
        if dense:
            sizes, c, lb = self.dense_watch_nodes, 0, None
        else:
            c = len(self.segment_modes)
            sizes, lb = self.watch_nodes, (None if exact else extra[c:c + nw])
            c += nw
            if lb is not None and np.all(lb > 0):
                return lb, np.full(nw, np.nan)
        mins, times = [], []
        for k, (w, n) in enumerate(zip(self.watches, sizes)):
            v, r, t = extra[c:c + n], extra[c + n:c + 2 * n], extra[c + 2 * n:c + 3 * n]
            c += 3 * n
            if lb is not None and lb[k] > 0:
                mins.append(lb[k])
                times.append(np.nan)
                continue
            lo, at = interior_minimum(np.moveaxis(t, 0, -1), np.moveaxis(v, 0, -1),
                                      np.moveaxis(r, 0, -1), w.own_exit)
            mins.append(lo)
            times.append(at)
        return np.array(mins), np.array(times)

    def touching_function(self, k: int) -> ca.Function:
        """``(u, p, tau) -> (c, c_u, c_p, c_tau)`` for watch ``k``: its value and rate at
        time ``tau`` of its segment (both zero where the orbit touches it), with
        derivatives (for locating an interior touching by Newton's method)."""
        if k not in self._touch:
            w = self.watches[k]
            tau = ca.SX.sym("tau")
            c = touching(self._built, self.segment_modes[w.segment], self.watch_exprs[k],
                         self._segment_start(w.segment), tau, self._p, self.opts,
                         self.plan[w.segment])
            self._touch[k] = ca.Function(f"touch{k}", [self._u, self._p, tau],
                                         [c, ca.jacobian(c, self._u), ca.jacobian(c, self._p),
                                          ca.jacobian(c, tau)])
        return self._touch[k]

    def _segment_start(self, i: int) -> ca.SX:
        """The start state of segment ``i`` as a slice of the unknowns."""
        raise NotImplementedError

    def kink_at_start(self, u: np.ndarray, p: np.ndarray) -> str | None:
        """Why the problem's Jacobian would be wrong at ``(u, p)``, or None: a segment whose
        mode's vector field is not differentiable at the segment's start state (an argument
        of ``fabs``, ``sign``, ``sqrt``, ``fmin``/``fmax``, a comparison or ``copysign`` in the
        field vanishes there, e.g. ``fabs(u)`` in a mode entered at ``u = 0``).  The flow's
        first stage is evaluated there, and algorithmic differentiation takes one side's
        derivative (``d fabs(a)/da = 0`` at ``a = 0``) where the mode needs the inner side's:
        the fundamental matrices, multipliers and fold monitors' derivatives would be off by
        the first stage's share of the flow."""
        if not self.segment_time_index:
            return None             # no segments (an equilibrium)
        if self._kinks is None:
            m = self._built
            rows, what = [], []
            for i, mode in enumerate(self.segment_modes):
                found = kinks(m.modes[mode].field)
                if not found:
                    continue
                fn = ca.Function("kinks", [m.x, m.psym], [ca.vertcat(*[a for _, a in found])])
                rows.append(fn(self._segment_start(i), self._p))
                what += [(i, mode, op, a) for op, a in found]
            self._kinks = (ca.Function("kinks", [self._u, self._p],
                                       [ca.vertcat(*rows) if rows else ca.SX(0, 1)]), what)
        fn, what = self._kinks
        if not what:
            return None
        vals = np.array(fn(u, p)).ravel()
        for (i, mode, op, arg), v in zip(what, vals):
            j = self.segment_time_index[i]
            size = 1.0 + float(np.max(np.abs(u[j - len(self.model.state_names): j]), initial=0.0))
            if abs(v) <= KINK_TOLERANCE * size:
                m = self._built
                names = ca.vertcat(*[ca.SX.sym(n) for n in self.model.state_names],
                                   *[ca.SX.sym(n) for n in self.model.parameters])
                text = str(ca.substitute(arg, ca.vertcat(m.x, m.psym), names))
                text = text if len(text) <= 60 else text[:57] + "..."
                return (f"the vector field of mode {mode} is not differentiable where segment "
                        f"{self.segment_labels[i]} of {self.obj_name} starts ({op} of {text} = "
                        f"{v:.3g} there): its derivatives, and the orbit's multipliers, would be "
                        f"wrong; declare the field with the expression that holds inside the "
                        f"mode (e.g. u instead of fabs(u) where u > 0 throughout the mode)")
        return None

    def stiffness(self, u: np.ndarray, p: np.ndarray) -> np.ndarray:
        """``(longest step of segment i) * max(-Re lambda)`` per segment, ``lambda`` the eigenvalues of
        ``f_x`` at the segment's start: a step length in units of the fastest decay
        (explicit steps are limited by stability, not accuracy, beyond about 2).  Fast
        rotation does not count: it must be resolved by any scheme."""
        if self._stiffness is None:
            m = self._built
            outs = []
            for i, mode in enumerate(self.segment_modes):
                jf = ca.Function("fx", [m.x, m.psym], [ca.densify(ca.jacobian(m.modes[mode].field, m.x))])
                outs.append(ca.vertcat(self._u[self.segment_time_index[i]],
                                       ca.vec(jf(self._segment_start(i), self._p))))
            self._stiffness = ca.Function("stiffness", [self._u, self._p],
                                          [ca.vertcat(*outs) if outs else ca.SX(0, 1)])
        n = len(self.model.state_names)
        out = np.array(self._stiffness(u, p)).ravel()
        z = []
        for i, pl in enumerate(self.plan):
            T, J = out[i * (n * n + 1)], out[i * (n * n + 1) + 1:(i + 1) * (n * n + 1)]
            J = J.reshape((n, n), order="F")
            decay = float(np.max(-np.linalg.eigvals(J).real, initial=0.0)) if np.all(np.isfinite(J)) else np.inf
            z.append(T * pl.largest * decay)
        return np.array(z)

    def batch_pointdata(self, U: np.ndarray, P: np.ndarray,
                        stability: bool = True) -> list[np.ndarray]:
        """Orbit samples, observables, their time derivatives, stability matrices and
        interior values for many points in one call; each output has the points
        stacked along columns.  Without ``stability`` the stability matrices are left out
        (an empty output): the derivatives of the flows are not evaluated (for the
        summaries alone, e.g. a located special point's)."""
        if self._point_fn is None:
            self._point_fn = compiled.cached(lambda: self.pointdata, *self._identity(), "pointdata",
                                             name=self.point_name)
        if not stability and self._point_values_fn is None:
            def build() -> ca.Function:
                pd = self.pointdata
                ins = pd.sx_in()
                outs = pd.call(ins)
                outs[pd.index_out("S")] = ca.SX(0, 1)     # its expressions are pruned
                return ca.Function(self.point_name + "_values", ins, outs, pd.name_in(),
                                   pd.name_out())
            self._point_values_fn = compiled.cached(build, *self._identity(), "pointdata values",
                                                    name=self.point_name + "_values")
        fn = self._point_fn if stability else self._point_values_fn
        n = U.shape[0]
        # chunks of CHUNK points, the rest in powers of two (a handful of mapped functions
        # serves every branch length, none is evaluated on padding, memory stays bounded)
        parts, a = [], 0
        while a < n:
            size = min(CHUNK, 1 << ((n - a).bit_length() - 1))
            if (size, stability) not in self._batched:
                self._batched[size, stability] = _Batched(fn.map(size))
            parts.append(self._batched[size, stability](U[a:a + size], P[a:a + size]))
            a += size
        if len(parts) == 1:
            return parts[0]
        return [np.hstack([q[i] for q in parts]) for i in range(len(parts[0]))]
