"""A composed flow and its forward sensitivities, built from compiled step functions.

A stepwise flow (:class:`contin.flow.IntegrationOptions`, ``form``) is ``steps`` calls of
one step function ``step(x, h, p) -> (x1, err)``.  Shooting needs every node's derivative
in the segment's start state ``x0``, its step length ``h`` and the free parameters ``q``:
``d = n + 1 + nf`` directions.  :func:`composed_flow` carries them through the steps
explicitly (the variational equations of the discrete map),

    S_{k+1} = d step / d(x, h, p) (x_k, h_k, p) . [S_k; w_k e_h; dp/dq],

in blocks of ``k`` directions, two ways:

* an explicit (extrapolated midpoint) step: a *stage function* computes the step and, at
  every state where the step evaluates the field, the nonzeros of ``f_x`` and ``f_q`` and
  ``f`` itself (its stage data, once per step); a *tangent block* applies the midpoint
  rule's variational recurrence and the extrapolation tableau to ``k`` directions from
  those data (:func:`tangent_block`): sparse products and vector operations only, without
  the field's own operations, and without recomputing the step per block.  The block
  depends on the sparsities and sizes only, so models of one shape share it;
* a semi-implicit step: a block is the step and its forward derivative in ``k``
  directions (:func:`sensitivity_block`), which recomputes the step's own values, about
  one step per block.

Both are ``SX`` functions independent of the number of steps and of the mesh, compiled
once (:func:`contin.compiled.cached`, keyed by their content) and shared by every plan
the continuation tries.  The composition itself (a ``mapaccum`` over the steps, a
``map`` over the blocks) stays an ``MX`` function evaluated by CasADi's virtual machine:
its cost is a few calls per step, its code never grows with the plan.  ``k`` is the
largest number of directions whose block stays within :data:`BLOCK_INSTRUCTIONS` (its C
code then compiles at ``-O1`` in seconds), evened out over the blocks.

Measured (lumped chain, compiled, one macro step with all its directions): N = 16, 34
directions, 234 us against 397 us for the forward-derivative blocks; N = 8, a kernel
call 11.8 ms against 20.2 ms.
"""
from __future__ import annotations

import hashlib
import math

import casadi as ca

from . import compiled
from .flow import _tableau

#: instructions of one block (the step with its derivative in k directions): C code of
#: about 23 bytes an instruction, below compiled.MAX_O1_BYTES
BLOCK_INSTRUCTIONS = 60_000
#: instructions of a step's derivative in k directions, about (1 + BLOCK_SLOPE k) steps
BLOCK_SLOPE = 1.9
#: the blocks this process has built or loaded, by (step content, k, compile mode, cache)
_BLOCKS: dict[tuple, ca.Function] = {}
#: explicit steps' sensitivities from their stage data (:func:`tangent_block`) instead of
#: the step's forward derivative (:func:`sensitivity_block`)
TANGENT_STEPS = True


def block_size(step_instructions: int, directions: int) -> int:
    """Directions per block: as many as fit :data:`BLOCK_INSTRUCTIONS` (at least one),
    then evened out over the blocks needed."""
    fit = int((BLOCK_INSTRUCTIONS / max(step_instructions, 1) - 1) / BLOCK_SLOPE)
    k = max(1, min(directions, fit))
    blocks = math.ceil(directions / k)
    return math.ceil(directions / blocks)


def sensitivity_block(step: ca.Function, k: int) -> ca.Function:
    """``(x, h, p, dx, dh, dp) -> (x1, err, dx1)``: the step and its forward derivative
    in the ``k`` directions ``(dx, dh, dp)`` (columns), compiled through the disk cache
    (the key is the step's content and ``k``)."""
    name = f"sens{k}_{step.name()}"

    def build() -> ca.Function:
        x, h, p = step.sx_in()
        dx = ca.SX.sym("dx", x.shape[0], k)
        dh = ca.SX.sym("dh", 1, k)
        dp = ca.SX.sym("dp", p.shape[0], k)
        x1, err = step(x, h, p)
        dx1 = step.forward(k)(x, h, p, x1, err, dx, dh, dp)[0]
        return ca.Function(name, [x, h, p, dx, dh, dp], [x1, err, dx1])

    content = hashlib.sha256(step.serialize().encode()).hexdigest()
    key = (content, k, compiled.mode(), str(compiled.cache_dir()))
    if key not in _BLOCKS:
        # once per process: every plan's kernel of the mode calls the same block
        _BLOCKS[key] = compiled.cached(build, "sensitivity-block", content, str(k), name=name)
    return _BLOCKS[key]


def _stages(f, x: ca.SX, h: ca.SX, p: ca.SX, sequence) -> tuple[ca.SX, ca.SX, list]:
    """One extrapolated midpoint step (the operations of
    :func:`contin.flow.extrapolated_midpoint_step`, so the same numbers) and the states at
    which it evaluates the field, with the field there, in the order of evaluation."""
    f0 = f(x, p)
    stages = [(x, f0)]
    rows = []
    for nn in sequence:
        hn = h / nn
        z0, z1 = x, x + hn * f0
        for _ in range(nn - 1):
            fz = f(z1, p)
            stages.append((z1, fz))
            z0, z1 = z1, z0 + 2 * hn * fz
        rows.append([z1])
    best, err = _tableau(rows, list(sequence))
    return best, err, stages


def tangent_parts(f, n: int, m: int, sequence, free: tuple[int, ...]):
    """``(stage, sparsities)``: ``stage(x, h, p) -> (x1, err, D)``, the explicit step and
    its stage data ``D`` (at each state where the step evaluates the field: the nonzeros
    of ``f_x`` and of ``f_q`` (``q`` the free parameters), and ``f``), and the sparsities
    of ``f_x`` and ``f_q``."""
    xs, hs, ps = ca.SX.sym("x", n), ca.SX.sym("h"), ca.SX.sym("p", m)
    q = ca.vertcat(*[ps[i] for i in free]) if free else ca.SX(0, 1)
    fx = ca.jacobian(f(xs, ps), xs)
    fq = ca.jacobian(f(xs, ps), q) if free else ca.SX(n, 0)
    parts = ca.Function("parts", [xs, ps], [ca.vertcat(*fx.nonzeros(), *fq.nonzeros())])
    x1, err, stages = _stages(f, xs, hs, ps, sequence)
    data = [ca.vertcat(parts(z, ps), fz) for z, fz in stages]
    stage = ca.Function("stage", [xs, hs, ps], [x1, err, ca.vertcat(*data)])
    return stage, fx.sparsity(), fq.sparsity()


def tangent_block(spx: ca.Sparsity, spq: ca.Sparsity, n: int, nf: int, sequence,
                  k: int, seeds: bool = True) -> ca.Function:
    """``(D, h, dx, dh, dq) -> dx1``: the forward derivative of one explicit step in ``k``
    directions from its stage data ``D`` (see :func:`tangent_parts`): the variational
    recurrence of the midpoint rule, ``dz_{j+1} = dz_{j-1} + 2 (h/n) (f_x dz_j + f_q dq)
    + 2 (dh/n) f``, and the extrapolation tableau, with sparse ``f_x``, ``f_q``: linear in
    the seeds, without the field's own operations.  Without ``seeds``: ``(D, h, dx) ->
    dx1``, directions of the start state only (``dh = dq = 0``), fewer operations."""
    per = spx.nnz() + spq.nnz() + n
    stages = 1 + sum(nn - 1 for nn in sequence)
    D, h = ca.SX.sym("D", per * stages), ca.SX.sym("h")
    dx, dh, dq = ca.SX.sym("dx", n, k), ca.SX.sym("dh", 1, k), ca.SX.sym("dq", nf, k)

    def at(j):
        o = j * per
        Jx = ca.SX(spx, D[o: o + spx.nnz()])
        Jq = ca.SX(spq, D[o + spx.nnz(): o + spx.nnz() + spq.nnz()])
        return Jx, Jq, D[o + spx.nnz() + spq.nnz(): o + per]

    def rate(j, dz):
        Jx, Jq, fz = at(j)
        g = ca.mtimes(Jx, dz)
        return (g + ca.mtimes(Jq, dq)) if nf and seeds else g, fz

    g0, f0 = rate(0, dx)
    rows, c = [], 1
    for nn in sequence:
        hn, dhn = h / nn, dh / nn
        z0, z1 = dx, (dx + hn * g0 + ca.mtimes(f0, dhn)) if seeds else dx + hn * g0
        for _ in range(nn - 1):
            g, fz = rate(c, z1)
            c += 1
            z0, z1 = z1, (z0 + 2 * hn * g + 2 * ca.mtimes(fz, dhn)) if seeds else z0 + 2 * hn * g
        rows.append([z1])
    best, _ = _tableau(rows, list(sequence))
    if seeds:
        return ca.Function(f"tangent{k}", [D, h, dx, dh, dq], [best])
    return ca.Function(f"tangent{k}x", [D, h, dx], [best])


def tangent_size(spx: ca.Sparsity, spq: ca.Sparsity, n: int, nf: int, sequence,
                 seeds: bool = True) -> int:
    """Instructions of one direction of :func:`tangent_block`, about: per stage the sparse
    products and the recurrence's vector operations."""
    stages = 1 + sum(nn - 1 for nn in sequence)
    per = 2 * (spx.nnz() + spq.nnz()) + 5 * n if seeds else 2 * spx.nnz() + 2 * n
    return stages * per + 3 * n * len(sequence) ** 2


def _tangent_flow(field, sequence, n: int, m: int, free: tuple[int, ...]):
    """``(stage, block_x, k, block_hq)`` for a composed explicit flow: the stage function,
    a tangent block for ``k`` directions of the start state and one for the step length's
    and the free parameters' directions, compiled through the disk cache (the stage
    function keyed by the field's content, the blocks by their sparsities and sizes only),
    memoised per process."""
    nf = len(free)
    xs, ps = ca.SX.sym("x", n), ca.SX.sym("p", m)
    content = hashlib.sha256(ca.Function("field", [xs, ps], [field(xs, ps)]).serialize()
                             .encode()).hexdigest()
    key = ("stage", content, tuple(sequence), free, compiled.mode(), str(compiled.cache_dir()))
    if key not in _BLOCKS:
        stage, spx, spq = tangent_parts(field, n, m, sequence, free)
        stage = compiled.cached(stage, "tangent-stage", content, repr(tuple(sequence)),
                                repr(free), name=f"stage_{content[:8]}")
        _BLOCKS[key] = (stage, spx, spq)
    stage, spx, spq = _BLOCKS[key]
    per = tangent_size(spx, spq, n, nf, sequence, seeds=False)
    k = max(1, min(n, int(BLOCK_INSTRUCTIONS // max(per, 1))))
    k = math.ceil(n / math.ceil(n / k))
    shape = hashlib.sha256((spx.serialize() + spq.serialize()).encode()).hexdigest()
    out = []
    for seeds, kk in ((False, k), (True, 1 + nf)):
        bkey = ("tangent", shape, n, nf, tuple(sequence), kk, seeds, compiled.mode(),
                str(compiled.cache_dir()))
        if bkey not in _BLOCKS:
            _BLOCKS[bkey] = compiled.cached(
                lambda seeds=seeds, kk=kk: tangent_block(spx, spq, n, nf, sequence, kk, seeds),
                "tangent-block", shape, str(n), str(nf), repr(tuple(sequence)), str(kk),
                str(seeds), name=f"tangent{kk}{'' if seeds else 'x'}_{shape[:8]}")
        out.append(_BLOCKS[bkey])
    return stage, out[0], k, out[1]


def composed_flow(step: ca.Function, steps: int, weights: list[float] | None,
                  free: tuple[int, ...], name: str, field=None,
                  sequence=None) -> ca.Function:
    """``(x0, h, q, P) -> (X, E, S)``: the nodes ``X`` (``n x steps``) of ``steps`` steps
    of length ``h * weights[j]`` (``h`` without weights) from ``x0`` with the parameters
    ``P`` whose entries ``free`` are replaced by ``q``; the steps' error estimates ``E``
    (``1 x steps``); ``S = d vec(X) / d(x0, h, q)`` (``n steps x (n + 1 + nf)``)."""
    return composed_parts(step, steps, weights, free, name, field, sequence, 1)[0][0]


def composed_parts(step: ca.Function, steps: int, weights: list[float] | None,
                   free: tuple[int, ...], name: str, field=None, sequence=None,
                   parts: int = 1) -> list[tuple[ca.Function, list[int]]]:
    """:func:`composed_flow` in up to ``parts`` parts that split its blocks of directions
    between them, each ``(fn, columns)``: ``fn(x0, h, q, P) -> (X, E, S_j)`` with ``S_j``
    the ``columns`` of ``S`` (the parts' columns in order make all of ``S``), each part
    taking the steps once more (the nodes and errors are every part's).  The parts are
    independent of each other: run side by side on threads
    (:class:`contin.compiled.PartsEvaluator`), they give ``S`` bit for bit."""
    n, m, nf = step.size1_in(0), step.size1_in(2), len(free)
    d = n + 1 + nf
    if field is not None and sequence is not None and TANGENT_STEPS:
        return _tangent_parts(field, sequence, n, m, steps, weights, free, name, parts)
    k = block_size(step.n_instructions(), d)
    blocks = math.ceil(d / k)
    block = sensitivity_block(step, k)
    out = []
    for j, (b0, b1) in enumerate(_shares(blocks, parts)):
        cols = list(range(b0 * k, min(b1 * k, d)))
        nb, nc = b1 - b0, len(cols)
        pad = nb * k - nc
        # seeds that do not change along the flow: the step length's direction (times the
        # step's weight) and the parameters' (the free ones' unit columns)
        eh = ca.DM.zeros(1, nb * k)
        dp = ca.DM.zeros(m, nb * k)
        for c, col in enumerate(cols):
            if col == n:
                eh[0, c] = 1.0
            elif col > n:
                dp[free[col - n - 1], c] = 1.0
        # one step: (x, S, [h_k, w_k], p) -> (x1, S1, err, S1^T)
        x, S, hw, p = ca.MX.sym("x", n), ca.MX.sym("S", n, nc), ca.MX.sym("hw", 2), ca.MX.sym("p", m)
        Sp = ca.horzcat(S, ca.MX.zeros(n, pad)) if pad else S
        x1, err, S1 = block.map(nb)(x, hw[0], p, Sp, hw[1] * eh, dp)
        S1 = S1[:, :nc]
        tag = name if parts == 1 else f"{name}_part{j}"
        one = ca.Function(f"{tag}_step", [x, S, hw, p], [x1[:, 0], S1, err[:, 0], S1.T])
        out.append((_over_steps(one, n, m, steps, weights, free, tag, _start_seeds(n, nf, cols)),
                    cols))
    return out


def _shares(blocks: int, parts: int) -> list[tuple[int, int]]:
    """``blocks`` split into at most ``parts`` consecutive ranges ``[b0, b1)`` of sizes
    differing by at most one."""
    parts = max(1, min(parts, blocks))
    q, r = divmod(blocks, parts)
    bounds = [0]
    for j in range(parts):
        bounds.append(bounds[-1] + q + (j < r))
    return list(zip(bounds[:-1], bounds[1:]))


def _start_seeds(n: int, nf: int, cols: list[int]) -> ca.DM:
    """The columns ``cols`` of ``d(x0)/d(x0, h, q) = [I, 0]``."""
    S0 = ca.DM.zeros(n, len(cols))
    for c, col in enumerate(cols):
        if col < n:
            S0[col, c] = 1.0
    return S0


def _over_steps(one: ca.Function, n: int, m: int, steps: int, weights: list[float] | None,
                free: tuple[int, ...], name: str, S0: ca.DM) -> ca.Function:
    """The composed flow ``(x0, h, q, P) -> (X, E, S)`` from one step's
    ``(x, S, [h_k, w_k], p) -> (x1, S1, err, S1^T)``: a ``mapaccum`` over the steps from
    the seeds ``S0``."""
    nf = len(free)
    acc = one.mapaccum(f"{name}_steps", steps, [0, 1], [0, 1])
    a, b, q, P = ca.MX.sym("x0", n), ca.MX.sym("h"), ca.MX.sym("q", nf), ca.MX.sym("p", m)
    slot = {i: j for j, i in enumerate(free)}
    pe = ca.vertcat(*[q[slot[i]] if i in slot else P[i] for i in range(m)])
    w = ca.DM.ones(1, steps) if weights is None else ca.DM(weights).T
    HW = ca.vertcat(b * w, w)
    X, _, E, ST = acc(a, S0, HW, ca.repmat(pe, 1, steps))
    return ca.Function(name, [a, b, q, P], [X, E, ST.T])


def _tangent_parts(field, sequence, n: int, m: int, steps: int,
                   weights: list[float] | None, free: tuple[int, ...],
                   name: str, parts: int) -> list[tuple[ca.Function, list[int]]]:
    """:func:`composed_parts` for an explicit step: per step one call of the stage
    function, the start state's tangent blocks (mapped over the part's share of its
    directions) and, in the last part, one block for the step length's and the free
    parameters' directions, on its stage data."""
    nf = len(free)
    stage, block_x, k, block_hq = _tangent_flow(field, sequence, n, m, free)
    eh = ca.DM.zeros(1, 1 + nf)
    eh[0, 0] = 1.0
    dq = ca.DM.zeros(nf, 1 + nf)
    for j in range(nf):
        dq[j, 1 + j] = 1.0
    shares = _shares(math.ceil(n / k), parts)
    out = []
    for j, (b0, b1) in enumerate(shares):
        last = j == len(shares) - 1
        xcols = list(range(b0 * k, min(b1 * k, n)))
        cols = xcols + (list(range(n, n + 1 + nf)) if last else [])
        nb, nx = b1 - b0, len(xcols)
        pad = nb * k - nx
        x, S, hw, p = ca.MX.sym("x", n), ca.MX.sym("S", n, len(cols)), ca.MX.sym("hw", 2), ca.MX.sym("p", m)
        Sx = ca.horzcat(S[:, :nx], ca.MX.zeros(n, pad)) if pad else S[:, :nx]
        x1, err, D = stage(x, hw[0], p)
        S1x = block_x.map(nb)(D, hw[0], Sx)
        S1x = S1x[:, :nx] if pad else S1x
        S1 = ca.horzcat(S1x, block_hq(D, hw[0], S[:, nx:], hw[1] * eh, dq)) if last else S1x
        tag = name if parts == 1 else f"{name}_part{j}"
        one = ca.Function(f"{tag}_step", [x, S, hw, p], [x1, S1, err, S1.T])
        out.append((_over_steps(one, n, m, steps, weights, free, tag, _start_seeds(n, nf, cols)),
                    cols))
    return out
