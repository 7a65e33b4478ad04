"""Flow maps of a mode, as CasADi ``SX`` expressions.

The flow ``phi(x0, T; p)`` of a smooth vector field over an unknown time ``T``
is built with a fixed number of macro steps of the extrapolated (Gragg-
Bulirsch-Stoer) midpoint rule.  The step is ``T / steps``, so the discrete map
is a smooth function of ``(x0, T, p)`` and its Jacobians, obtained by
algorithmic differentiation of the expression, are exact derivatives of the
map that is solved.  The expressions are evaluated by CasADi's ``SX`` virtual
machine, or as C code compiled in the background (``contin.compiled``; see
``docs/design.md``).

Accuracy is set by :class:`IntegrationOptions`.  The default (12 macro steps
of order 12) integrates a 5 s slip arc of the drill-string pendulum to about
3e-12, enough to place folds within about 1e-12 of their closed form.
"""
from __future__ import annotations

import contextlib
import dataclasses
from typing import Callable, Iterator, Sequence

import casadi as ca

from .errors import OptionError

Field = Callable[[ca.SX, ca.SX], ca.SX]


@dataclasses.dataclass(frozen=True)
class IntegrationOptions:
    """Accuracy of the flow maps.

    Each shooting segment gets its own number of macro steps: it starts at ``steps``
    and grows until the segment's error estimate (from the extrapolation tableau: the
    difference of its last two diagonal entries, summed over the steps, relative to
    ``1 + |x|``) is below ``tolerance``.  A segment whose explicit steps would be
    limited by stability rather than accuracy (a stiff segment) is integrated with the
    linearly implicit (semi-implicit midpoint) extrapolation instead.  The estimate of
    every segment is reported per point (``error:<segment>`` summaries).

    Parameters
    ----------
    steps : int
        Macro steps per segment to start from (default 12).
    sequence : tuple of int
        Step-number sequence of the explicit extrapolated midpoint rule; its length
        ``k`` gives order ``2k`` (default (2, 4, 6, 8, 10, 12): order 12).
    stiff_sequence : tuple of int
        Sequence of the semi-implicit midpoint rule for stiff segments (default
        (2, 6, 10, 14, 22), Bader & Deuflhard).
    dense_steps : int
        Samples per segment for orbit summaries (max/min) and plotted orbits
        (default 64, order-8 steps); never fewer than twice the segment's steps.
    tolerance : float
        Largest accepted error estimate of a segment (default 1e-11, allowed 1e-14 to 1e-3).
    max_steps : int
        Most macro steps a segment may get (default 768).  A segment that needs more is
        refused with a message naming this option.
    resolution : float
        Largest ``(T/steps) * max(-Re lambda(f_x))`` (step length times the fastest decay rate of the
        vector field's Jacobian) for which the explicit scheme is used (default 2.0);
        beyond it a segment counts as stiff.
    form : {"auto", "unrolled", "stepwise"}
        How a segment's macro steps enter the problem's expressions (default ``"auto"``).
        ``"unrolled"``: every step inlined, one flat ``SX`` expression (fastest to evaluate,
        but its size, and the memory and time to build it and its Jacobian, grow with steps x
        the size of one step).  ``"stepwise"``: one CasADi function for one macro step, called
        once per step (``SX`` call nodes, ``never_inline``): the expression holds one step
        plus ``steps`` calls, and its Jacobians come from CasADi's AD of the calls (about 3 to
        5 times the unrolled form's evaluation cost, same numbers).  ``"auto"``: stepwise
        where the unrolled Jacobian's estimated size (:func:`unrolled_size`) exceeds
        :data:`UNROLL_LIMIT`, else unrolled; decided per flow (segment, dense samples).
    """

    steps: int = 12
    sequence: tuple[int, ...] = (2, 4, 6, 8, 10, 12)
    dense_steps: int = 64
    dense_sequence: tuple[int, ...] = (2, 4, 6, 8)
    resolution: float = 2.0
    max_steps: int = 768
    tolerance: float = 1e-11
    stiff_sequence: tuple[int, ...] = (2, 6, 10, 14, 22)
    form: str = "auto"

    def __post_init__(self) -> None:
        if not isinstance(self.form, str) or self.form not in FORMS:
            raise OptionError(f"integration option form must be one of {', '.join(FORMS)}, "
                              f"got {self.form!r}")
        if isinstance(self.resolution, bool) or not (isinstance(self.resolution, (int, float))
                                                     and 0 < self.resolution < 100):
            raise OptionError(f"integration option resolution must lie in (0, 100), "
                              f"got {self.resolution!r}")
        if isinstance(self.tolerance, bool) or not (isinstance(self.tolerance, (int, float))
                                                    and 1e-14 <= self.tolerance <= 1e-3):
            raise OptionError(f"integration option tolerance must lie in [1e-14, 1e-3], "
                              f"got {self.tolerance!r}")
        for name in ("steps", "dense_steps", "max_steps"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or not 1 <= v <= 10000:
                raise OptionError(f"integration option {name} must be an integer in [1, 10000], got {v!r}")
        if isinstance(self.steps, int) and isinstance(self.max_steps, int) and \
                not isinstance(self.max_steps, bool) and self.max_steps < self.steps:
            raise OptionError(f"integration option max_steps ({self.max_steps}) must not be below "
                              f"steps ({self.steps})")
        for name in ("sequence", "dense_sequence", "stiff_sequence"):
            raw = getattr(self, name)
            try:
                seq = tuple(raw)
            except TypeError:
                raise OptionError(f"integration option {name} must be a sequence of increasing "
                                  f"positive integers, got {raw!r}") from None
            if not seq or any((not isinstance(n, int)) or isinstance(n, bool) or n < 1 for n in seq) or \
                    any(b <= a for a, b in zip(seq, seq[1:])):
                raise OptionError(f"integration option {name} must be increasing positive "
                                  f"integers, got {seq!r}")
            if name != "dense_sequence" and len(seq) < 2:
                raise OptionError(f"integration option {name} needs at least two entries (the "
                                  f"error estimate compares the last two), got {seq!r}")
            object.__setattr__(self, name, seq)

    def key(self) -> str:
        """Identity of the options: every field (a cached problem is reused only for equal keys)."""
        k = self.__dict__.get("_key")
        if k is None:           # frozen: computed once (looked up at every problem request)
            k = repr(tuple(getattr(self, f.name) for f in dataclasses.fields(self)))
            object.__setattr__(self, "_key", k)
        return k

    @property
    def order(self) -> int:
        """Order of the error estimate's lower-order solution (its exponent in the step)."""
        return 2 * len(self.sequence) - 2


EXPLICIT, STIFF = "explicit", "stiff"
AUTO, UNROLLED, STEPWISE = "auto", "unrolled", "stepwise"
FORMS = (AUTO, UNROLLED, STEPWISE)
#: ``form="auto"``: a flow whose unrolled Jacobian would hold more than this many
#: instructions (:func:`unrolled_size`: steps x instructions of one step x (states + 2)) is
#: built stepwise.  Measured (CasADi's virtual machine): the unrolled kernel of the lumped
#: drill-string with N = 4 (8 states, 12 steps per segment, about 4,000 instructions per
#: step: size 0.47 million per segment) holds 0.9 million instructions and takes 0.5 s and
#: 0.1 GB to build (about 200 bytes per instruction); with its planned 85 + 43 steps it
#: would take 2.7 GB.  The composed stepwise kernel (``Problem.kernel``) costs about the
#: same per call above the limit and far less to build; below it the unrolled one is
#: faster (the pendulum's: 0.1 against 0.2 ms).  The built-in models' segments stay
#: unrolled (the pendulum's up to about 140 steps).
UNROLL_LIMIT = 400_000


@dataclasses.dataclass(frozen=True)
class SegmentPlan:
    """How one segment is integrated: ``steps`` macro steps of ``scheme``.

    ``mesh`` (optional): the steps' relative lengths as positive integers, one per step;
    step ``j`` of a segment of duration ``T`` is ``T * mesh[j] / sum(mesh)``.  Without it
    the steps are equal.  A mesh is a fixed partition of the segment's (unknown) duration,
    so the flow stays a smooth function of ``(x0, T, p)`` and its derivatives stay exact;
    the planner (``planning.planned``) puts short steps where the segment's error
    estimate is concentrated (a boundary layer of a stiff friction law, say).
    """

    steps: int
    scheme: str = EXPLICIT
    mesh: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        if self.mesh is not None:
            mesh = tuple(int(u) for u in self.mesh)
            if len(mesh) != self.steps or any(u < 1 for u in mesh):
                raise ValueError(f"a segment plan's mesh needs {self.steps} positive integers, "
                                 f"got {len(mesh)}")
            if len(set(mesh)) == 1:
                mesh = None                         # equal steps: the uniform plan itself
            object.__setattr__(self, "mesh", mesh)

    def __str__(self) -> str:
        text = f"{self.steps}{self.scheme[0]}"
        if self.mesh is None:
            return text
        runs, prev, count = [], self.mesh[0], 0
        for u in self.mesh:
            if u == prev:
                count += 1
                continue
            runs.append(f"{prev}*{count}" if count > 1 else str(prev))
            prev, count = u, 1
        runs.append(f"{prev}*{count}" if count > 1 else str(prev))
        return f"{text}:{','.join(runs)}"

    @classmethod
    def parse(cls, text: str) -> "SegmentPlan":
        """The plan written by ``str(plan)``, e.g. ``"24e"`` or ``"5s:16*3,40,16"``
        (ValueError if it is not one)."""
        head, _, tail = str(text).partition(":")
        schemes = {EXPLICIT[0]: EXPLICIT, STIFF[0]: STIFF}
        if len(head) < 2 or head[-1] not in schemes:
            raise ValueError(f"not a segment plan: {text!r}")
        steps = int(head[:-1])
        if not 1 <= steps <= 100000:
            raise ValueError(f"a segment plan has an impossible number of steps: {text!r}")
        mesh = None
        if tail:
            mesh = []
            for run in tail.split(","):
                u, _, n = run.partition("*")
                mesh += [int(u)] * (int(n) if n else 1)
        return cls(steps, schemes[head[-1]], tuple(mesh) if mesh is not None else None)

    @property
    def fractions(self) -> tuple[float, ...]:
        """Times of the ``steps + 1`` nodes as fractions of the segment's duration."""
        if self.mesh is None:
            return tuple(j / self.steps for j in range(self.steps + 1))
        total, acc, out = sum(self.mesh), 0, [0.0]
        for u in self.mesh:
            acc += u
            out.append(acc / total)
        return tuple(out)

    @property
    def largest(self) -> float:
        """The longest step as a fraction of the segment's duration."""
        return 1.0 / self.steps if self.mesh is None else max(self.mesh) / sum(self.mesh)

    def refined(self, factor: int) -> "SegmentPlan":
        """Every step split into ``factor`` equal parts."""
        mesh = None if self.mesh is None else tuple(u for u in self.mesh for _ in range(factor))
        return SegmentPlan(self.steps * factor, self.scheme, mesh)


def _tableau(rows: list[list[ca.SX]], sequence: Sequence[int]) -> tuple[ca.SX, ca.SX]:
    """Aitken-Neville extrapolation in ``(h/n)**2``; returns the last diagonal entry and
    the error estimate ``|T_kk - T_k,k-1|_inf / (1 + |T_kk|_inf)``."""
    for i in range(1, len(sequence)):
        for j in range(1, i + 1):
            r = (sequence[i] / sequence[i - j]) ** 2
            prev = rows[i][j - 1]
            rows[i].append(prev + (prev - rows[i - 1][j - 1]) / (r - 1))
    best = rows[-1][-1]
    err = ca.norm_inf(best - rows[-1][-2]) / (1 + ca.norm_inf(best)) if len(sequence) > 1 else ca.SX(0)
    return best, err


def extrapolated_midpoint_step(f: Field, x: ca.SX, h: ca.SX, p: ca.SX,
                               sequence: Sequence[int]) -> tuple[ca.SX, ca.SX]:
    """One step of length ``h`` of the extrapolated midpoint rule and its error estimate.

    Richardson extrapolation in ``(h/n)**2`` of Gragg's midpoint rule with
    ``n`` substeps for each ``n`` in ``sequence`` (Hairer, Norsett & Wanner,
    *Solving ODEs I*, II.9); order ``2 * len(sequence)``.
    """
    f0 = f(x, p)
    rows = []
    for n in sequence:
        hn = h / n
        z0, z1 = x, x + hn * f0
        for _ in range(n - 1):
            z0, z1 = z1, z0 + 2 * hn * f(z1, p)
        rows.append([z1])
    return _tableau(rows, sequence)


def sparse_solver(A: ca.SX) -> Callable[[ca.SX], ca.SX]:
    """``b -> A^{-1} b`` from one factorisation of the square ``A``: a sparse Householder QR
    on ``A``'s sparsity pattern, reused for every right-hand side.

    The structure (the fill-in of ``V``, the Householder vectors, and of ``R``, an
    approximate-minimum-degree column ordering and the row permutation) is CasADi's symbolic
    analysis (``Sparsity.qr_sparse``, after T. Davis's CSparse); the numerical factorisation
    follows CSparse's column-by-column algorithm, written here on ``SX`` scalars so that
    only the pattern's nonzeros appear.  On a banded or otherwise sparse pattern (a chain's
    block-tridiagonal ``I - h f_x``) a factorisation then costs about ``O(n)`` instructions
    instead of the ``O(n^3)`` of a dense one (``ca.qr``: Gram-Schmidt, whose ``Q`` is dense
    for any pattern); on a dense pattern about the same as the dense QR.

    Householder QR is backward stable without pivoting for any nonsingular ``A`` (unlike an
    elimination without pivoting).  Each reflection uses LAPACK's sign choice,
    ``v = x + sign(x_0) |x| e_0``, which never cancels, so every branch of the sign's
    ``if_else`` is a smooth function of the entries near any point where the column is not
    zero: derivatives by AD are those of ``A^{-1} b`` everywhere, including ``A = I`` (a
    zero step) and columns that vanish below the diagonal.  (``ca.qr_sparse`` itself uses
    CSparse's positive-diagonal choice: its AD derivatives are wrong where a column vanishes
    below a positive diagonal, e.g. at ``A = I``, and lose digits near there.)
    """
    n = A.shape[0]
    sp = A.sparsity()
    fns = _sparse_qr(sp) if A.shape[1] == n else None
    if fns is None:                                  # structurally singular: no sparse factors
        return lambda b: ca.solve(A, b)
    factor, apply = fns
    V, beta, R = factor(ca.vertcat(*A.nonzeros()))
    return lambda b: apply(V, beta, R, ca.SX(b))


#: the factorisation and the solve of sparse_solver, as SX functions, per sparsity pattern
#: (built once: a semi-implicit step factors one pattern for every substep length and solves
#: with it n + 1 times, and calling a function inlines in C++ instead of in Python)
_SPARSE_QR: dict[tuple, tuple[ca.Function, ca.Function] | None] = {}


def _sparse_qr(sp: ca.Sparsity) -> tuple[ca.Function, ca.Function] | None:
    """``(factor, apply)`` for the pattern ``sp``: ``factor(nz) -> (V, beta, R)`` from the
    matrix's nonzeros, ``apply(V, beta, R, b) -> A^{-1} b``; None if ``sp`` is structurally
    singular."""
    key = (sp.size1(), sp.size2(), tuple(sp.colind()), tuple(sp.row()))
    if key in _SPARSE_QR:
        return _SPARSE_QR[key]
    n = sp.size1()
    sp_v, sp_r, prinv, pc = sp.qr_sparse(True)
    if sp_v.size1() != n:
        _SPARSE_QR[key] = None
        return None
    a = ca.SX.sym("a", sp.nnz())
    a_ci, a_row, nz_a = sp.colind(), sp.row(), [a[k] for k in range(sp.nnz())]
    v_ci, v_row = sp_v.colind(), sp_v.row()
    r_ci, r_row = sp_r.colind(), sp_r.row()
    V: list = [None] * sp_v.nnz()
    R: list = []
    beta: list = [None] * n
    x: list = [0] * n
    for c in range(n):
        col = pc[c]
        for k in range(a_ci[col], a_ci[col + 1]):
            x[prinv[a_row[k]]] = nz_a[k]
        for k in range(r_ci[c], r_ci[c + 1]):       # apply the earlier reflections: R's column
            r = r_row[k]
            if r >= c:
                break
            vs = range(v_ci[r], v_ci[r + 1])
            alpha = beta[r] * _dot([V[j] for j in vs], [x[v_row[j]] for j in vs])
            for j in vs:
                x[v_row[j]] = x[v_row[j]] - alpha * V[j]
            R.append(x[r])
            x[r] = 0
        first = v_ci[c]
        assert v_row[first] == c
        for k in range(first, v_ci[c + 1]):
            V[k] = x[v_row[k]]
            x[v_row[k]] = 0
        v0 = V[first]
        s = ca.sqrt(v0 * v0 + _dot(V[first + 1: v_ci[c + 1]], V[first + 1: v_ci[c + 1]]))
        sg = ca.if_else(v0 >= 0, 1, -1)
        V[first] = v0 + sg * s
        beta[c] = 1 / (s * (s + sg * v0))              # 2 / |v|^2
        R.append(-sg * s)                              # H x = -sign(x_0) |x| e_0
    col = lambda xs: ca.vertcat(*[ca.SX(e) for e in xs]) if xs else ca.SX(0, 1)
    factor = ca.Function("sparse_qr", [a], [col(V), col(beta), col(R)])
    Vs, Bs, Rs, b = (ca.SX.sym(nm, k) for nm, k in (("V", len(V)), ("beta", n), ("R", len(R)), ("b", n)))
    V = [Vs[k] for k in range(len(V))]
    beta = [Bs[k] for k in range(n)]
    R = [Rs[k] for k in range(len(R))]
    w: list = [0] * n
    for c in range(n):
        w[prinv[c]] = b[c]
    for c in range(n):                                 # Q^T b
        vs = range(v_ci[c], v_ci[c + 1])
        alpha = beta[c] * _dot([V[j] for j in vs], [w[v_row[j]] for j in vs])
        for j in vs:
            w[v_row[j]] = w[v_row[j]] - alpha * V[j]
    for c in range(n - 1, -1, -1):                     # R^{-1} (diagonal last in each column)
        last = r_ci[c + 1] - 1
        w[c] = w[c] / R[last]
        for k in range(r_ci[c], last):
            w[r_row[k]] = w[r_row[k]] - R[k] * w[c]
    out: list = [0] * n
    for c in range(n):
        out[pc[c]] = w[c]
    apply = ca.Function("sparse_qr_solve", [Vs, Bs, Rs, b], [col(out)])
    _SPARSE_QR[key] = (factor, apply)
    return factor, apply


def _dot(a: list, b: list):
    """Sum of products of SX scalars (structural zeros, Python 0, skipped)."""
    terms = [p * q for p, q in zip(a, b) if not (_zero(p) or _zero(q))]
    return ca.SX(0) if not terms else terms[0] if len(terms) == 1 else sum(terms[1:], terms[0])


def _zero(e) -> bool:
    return (isinstance(e, (int, float)) and e == 0) or (isinstance(e, ca.SX) and e.is_zero())


def semi_implicit_step(f: Field, fx: Field, x: ca.SX, h: ca.SX, p: ca.SX,
                       sequence: Sequence[int]) -> tuple[ca.SX, ca.SX]:
    """One step of the linearly implicit (semi-implicit) midpoint rule of Bader and
    Deuflhard, extrapolated in ``(h/n)**2``, and its error estimate (Hairer & Wanner,
    *Solving ODEs II*, IV.9).  The Jacobian is taken at the step's start; stable for
    stiff segments with steps far beyond the explicit rule's stability limit."""
    n_x = x.shape[0]
    J = fx(x, p)
    I = ca.SX.eye(n_x)
    rows = []
    for n in sequence:
        hn = h / n
        A = I - hn * J
        if n_x > 2:
            # factored once per substep length for the n + 1 solves, by sparse Householder
            # QR on A's sparsity pattern (sparse_solver; stable without pivoting)
            solve = sparse_solver(A)
        else:
            solve = lambda b, A=A: ca.solve(A, b)
        d = solve(hn * f(x, p))
        y = x + d
        for _ in range(1, n):
            d = d + 2 * solve(hn * f(y, p) - d)
            y = y + d
        d = solve(hn * f(y, p) - d)
        rows.append([y + d])
    return _tableau(rows, sequence)


def stepwise(form: str, steps: int, step: ca.Function, jacobian: bool = True) -> bool:
    """Whether a flow of ``steps`` calls of ``step`` is built stepwise (see
    :class:`IntegrationOptions`, ``form``); ``jacobian``: whether the flow is differentiated
    (a shooting segment) or only evaluated (dense samples)."""
    if form == AUTO:
        return unrolled_size(steps, step, jacobian) > UNROLL_LIMIT
    return form == STEPWISE


def unrolled_size(steps: int, step: ca.Function, jacobian: bool = True) -> int:
    """Estimated instructions of the unrolled flow (``steps * instructions(step)``) and,
    for a differentiated one, of its Jacobian in its start state, time and a free parameter
    (times ``states + 2``)."""
    return steps * step.n_instructions() * ((step.size1_in(0) + 2) if jacobian else 1)


@dataclasses.dataclass
class LiftedFlow:
    """A flow built as free symbols (see :func:`lifting`): its nodes ``Z`` (states x steps)
    and step errors ``E`` (1 x steps) stand for ``steps`` calls of ``step`` from ``x0``
    with step ``h`` and parameters ``p`` (expressions of the problem's symbols)."""

    step: ca.Function
    steps: int
    x0: ca.SX
    h: ca.SX
    p: ca.SX
    Z: ca.SX
    E: ca.SX
    #: step lengths in units of ``h`` (a mesh), or None for ``steps`` steps of ``h``
    weights: list[float] | None = None
    #: the vector field and the explicit scheme's step sequence the step was built from
    #: (for :func:`contin.sensitivity.composed_flow`'s tangent steps), or None
    field: Field | None = None
    sequence: tuple[int, ...] | None = None


_LIFTED: list[LiftedFlow] | None = None
_MARKED = True


@contextlib.contextmanager
def lifting(marked: bool = True) -> Iterator[list[LiftedFlow]]:
    """While active, every (non-constant) flow is built *lifted*: its nodes are fresh
    symbols, recorded in the yielded list, so that a problem's expressions become functions
    of its unknowns and those symbols (``Problem.kernel`` then composes the flows over the
    steps with ``mapaccum``).  The symbols pass through one ``never_inline`` call of a
    function whose derivative in ``(x0, h, p)`` is zero: a derivative of a lifted flow
    (which would be wrong) shows in the expression as a call of that function's derivative
    (:func:`differentiates_lifted`), and the caller falls back to the direct form.  With
    ``marked`` false the nodes are the bare symbols (for a build already checked so)."""
    global _LIFTED, _MARKED
    saved, _LIFTED, _MARKED = (_LIFTED, _MARKED), [], marked
    try:
        yield _LIFTED
    finally:
        _LIFTED, _MARKED = saved


LIFT = "lifted_flow"


def differentiates_lifted(fn: ca.Function) -> bool:
    """Whether ``fn`` calls a derivative of a lifted flow's marker (see :func:`lifting`)."""
    return any(LIFT in g.name() and g.name() != LIFT for g in fn.find_functions())


def _lifted(step: ca.Function, steps: int, x0: ca.SX, h: ca.SX, p: ca.SX,
            weights: list[float] | None = None, field: Field | None = None,
            sequence: Sequence[int] | None = None) -> tuple[list[ca.SX], ca.SX]:
    n, m = x0.shape[0], p.shape[0]
    Z, E = ca.SX.sym("z", n, steps), ca.SX.sym("e", 1, steps)
    _LIFTED.append(LiftedFlow(step, steps, x0, h, p, Z, E, weights, field,
                              None if sequence is None else tuple(sequence)))
    if not _MARKED:
        return [x0] + [Z[:, j] for j in range(steps)], ca.sum2(E)
    xs, hs, ps, zs, es, c = (ca.SX.sym("x", n), ca.SX.sym("h"), ca.SX.sym("p", m),
                             ca.SX.sym("z", n, steps), ca.SX.sym("e", 1, steps), ca.SX.sym("c"))
    # value Z, E (c = 0); structurally dependent on (x0, h, p), so a derivative shows
    dep = c * (ca.sum1(xs) + hs + ca.sum1(ps))
    mark = ca.Function(LIFT, [xs, hs, ps, zs, es, c], [zs + dep, es + dep], {"never_inline": True})
    Zl, El = mark(x0, h, p, Z, E, 0)
    return [x0] + [Zl[:, j] for j in range(steps)], ca.sum2(El)


def _step_function(f: Field, n: int, m: int, sequence: Sequence[int], scheme: str) -> ca.Function:
    xs_, hs_, ps_ = ca.SX.sym("x", n), ca.SX.sym("h"), ca.SX.sym("p", m)
    if scheme == STIFF:
        J = ca.Function("fx", [xs_, ps_], [ca.jacobian(f(xs_, ps_), xs_)])
        x1, err = semi_implicit_step(f, J, xs_, hs_, ps_, sequence)
    else:
        x1, err = extrapolated_midpoint_step(f, xs_, hs_, ps_, sequence)
    return ca.Function("step", [xs_, hs_, ps_], [x1, err])


def _weights(steps: int, mesh: Sequence[int] | None) -> list[float] | None:
    """Step lengths in units of ``T / steps`` (mean one), or None for equal steps."""
    if mesh is None:
        return None
    total = sum(mesh)
    return [steps * u / total for u in mesh]


def flow_points(f: Field, x0: ca.SX, T: ca.SX, p: ca.SX, steps: int,
                sequence: Sequence[int], scheme: str = EXPLICIT,
                form: str = UNROLLED, jacobian: bool = True,
                mesh: Sequence[int] | None = None,
                per_step: bool = False) -> tuple[list[ca.SX], ca.SX]:
    """States at the ``steps + 1`` times ``0, T/steps, ..., T`` (or at the nodes of
    ``mesh``, see :class:`SegmentPlan`) and the summed error estimate of the steps (with
    ``per_step``: the list of the steps' estimates).

    One step is built symbolically once, as a CasADi function, and called
    ``steps`` times: inlined (``form`` unrolled; the calls inline in C++, which keeps
    building fast) or kept as call nodes (stepwise; see :class:`IntegrationOptions`);
    within :func:`lifting`, the nodes are free symbols.
    """
    n, m = x0.shape[0], p.shape[0]
    w = _weights(steps, mesh)
    if is_constant(f, n, m):
        v = f(x0, p)
        frac = SegmentPlan(steps, mesh=tuple(mesh) if mesh is not None else None).fractions
        return [x0 + (T * c) * v for c in frac], ([ca.SX(0)] * steps if per_step else ca.SX(0))
    step = _step_function(f, n, m, sequence, scheme)
    h = T / steps
    if _LIFTED is not None and not per_step:
        explicit = scheme != STIFF
        return _lifted(step, steps, x0, h, p, w, f if explicit else None,
                       sequence if explicit else None)
    if stepwise(form, steps, step, jacobian):
        step = ca.Function(f"step_{scheme}", step.sx_in(), step.call(step.sx_in()),
                           {"never_inline": True})
    xs, es = [x0], []
    for j in range(steps):
        x1, e = step(xs[-1], h if w is None else h * w[j], p)
        xs.append(x1)
        es.append(e)
    if per_step:
        return xs, es
    err = ca.SX(0)
    for e in es:
        err = err + e
    return xs, err


def is_constant(f: Field, n: int, m: int) -> bool:
    """True if the vector field does not depend on the state (its flow is exact: x0 + t f)."""
    x, p = ca.SX.sym("x", n), ca.SX.sym("p", m)
    return not ca.depends_on(f(x, p), x)


def segment_flow(f: Field, x0: ca.SX, T: ca.SX, p: ca.SX, opts: IntegrationOptions,
                 plan: SegmentPlan) -> tuple[list[ca.SX], ca.SX]:
    """Macro-step states ``[x0, ..., x(T)]`` of one segment and its error estimate."""
    seq = opts.stiff_sequence if plan.scheme == STIFF else opts.sequence
    return flow_points(f, x0, T, p, plan.steps, seq, plan.scheme, opts.form, mesh=plan.mesh)


def step_errors(f: Field, x0: ca.SX, T: ca.SX, p: ca.SX, opts: IntegrationOptions,
                plan: SegmentPlan) -> list[ca.SX]:
    """The error estimate of each macro step of one segment (for the planner's mesh)."""
    seq = opts.stiff_sequence if plan.scheme == STIFF else opts.sequence
    return flow_points(f, x0, T, p, plan.steps, seq, plan.scheme, opts.form, mesh=plan.mesh,
                       per_step=True)[1]


def flow(f: Field, x0: ca.SX, T: ca.SX, p: ca.SX, opts: IntegrationOptions,
         plan: SegmentPlan | None = None) -> ca.SX:
    """The shooting flow map ``x(T)`` from ``x(0) = x0`` (an ``SX`` expression).

    A state-independent vector field (e.g. a stick phase) is integrated exactly.
    """
    return segment_flow(f, x0, T, p, opts, plan or SegmentPlan(opts.steps))[0][-1]


def dense_plan(opts: IntegrationOptions, plan: SegmentPlan | None = None) -> SegmentPlan:
    """The steps of a segment's orbit samples: at least ``dense_steps``, and never fewer than
    twice the segment's macro steps (a mesh's steps each split alike)."""
    plan = plan or SegmentPlan(opts.steps)
    if plan.mesh is None:
        return SegmentPlan(max(opts.dense_steps, 2 * plan.steps), plan.scheme)
    return plan.refined(max(2, -(-opts.dense_steps // plan.steps)))


def dense_flow(f: Field, x0: ca.SX, T: ca.SX, p: ca.SX, opts: IntegrationOptions,
               plan: SegmentPlan | None = None) -> list[ca.SX]:
    """Samples of the orbit for summaries and plots, at the nodes of :func:`dense_plan`."""
    d = dense_plan(opts, plan)
    if d.scheme == STIFF:
        return flow_points(f, x0, T, p, d.steps, opts.stiff_sequence[:3], STIFF, opts.form, False,
                           mesh=d.mesh)[0]
    return flow_points(f, x0, T, p, d.steps, opts.dense_sequence, EXPLICIT, opts.form, False,
                       mesh=d.mesh)[0]
