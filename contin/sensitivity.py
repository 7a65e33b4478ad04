"""A composed flow and its forward sensitivities, built from one compiled step.

A stepwise flow (:class:`contin.flow.IntegrationOptions`, ``form``) is ``steps`` calls of
one step function ``step(x, h, p) -> (x1, err)``.  Shooting needs every node's derivative
in the segment's start state ``x0``, its step length ``h`` and the free parameters ``q``:
``d = n + 1 + nf`` directions.  :func:`composed_flow` carries them through the steps
explicitly (the variational equations of the discrete map),

    S_{k+1} = d step / d(x, h, p) (x_k, h_k, p) . [S_k; w_k e_h; dp/dq],

with the step's forward derivative in blocks of directions.  A block is one ``SX`` function
(the step and its derivative in ``k`` directions), independent of the number of steps and
of the mesh, so it is compiled once per model and mode (:func:`contin.compiled.cached`,
keyed by its content) and serves every plan the continuation tries.  The composition
itself (a ``mapaccum`` over the steps, a ``map`` over the blocks) stays an ``MX`` function
evaluated by CasADi's virtual machine: its cost is one call per block and step, its code
never grows with the plan.

``k`` is the largest number of directions whose block stays within
:data:`BLOCK_INSTRUCTIONS` (its C code then compiles at ``-O1`` in seconds); the blocks
recompute the step's own values, which costs about one step per block.
"""
from __future__ import annotations

import hashlib
import math

import casadi as ca

from . import compiled

#: instructions of one block (the step with its derivative in k directions): C code of
#: about 23 bytes an instruction, below compiled.MAX_O1_BYTES
BLOCK_INSTRUCTIONS = 60_000
#: instructions of a step's derivative in k directions, about (1 + BLOCK_SLOPE k) steps
BLOCK_SLOPE = 1.9
#: the blocks this process has built or loaded, by (step content, k, compile mode, cache)
_BLOCKS: dict[tuple, ca.Function] = {}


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


def composed_flow(step: ca.Function, steps: int, weights: list[float] | None,
                  free: tuple[int, ...], name: str) -> ca.Function:
    """``(x0, h, q, P) -> (X, E, S)``: the nodes ``X`` (``n x steps``) of ``steps`` steps
    of length ``h * weights[j]`` (``h`` without weights) from ``x0`` with the parameters
    ``P`` whose entries ``free`` are replaced by ``q``; the steps' error estimates ``E``
    (``1 x steps``); ``S = d vec(X) / d(x0, h, q)`` (``n steps x (n + 1 + nf)``)."""
    n, m, nf = step.size1_in(0), step.size1_in(2), len(free)
    d = n + 1 + nf
    k = block_size(step.n_instructions(), d)
    blocks = math.ceil(d / k)
    pad = blocks * k - d
    block = sensitivity_block(step, k)
    # seeds that do not change along the flow: the step length's direction (times the
    # step's weight) and the parameters' (the free ones' unit columns)
    eh = ca.DM.zeros(1, d + pad)
    eh[0, n] = 1.0
    dp = ca.DM.zeros(m, d + pad)
    for j, i in enumerate(free):
        dp[i, n + 1 + j] = 1.0
    # one step: (x, S, [h_k, w_k], p) -> (x1, S1, err, S1^T)
    x, S, hw, p = ca.MX.sym("x", n), ca.MX.sym("S", n, d), ca.MX.sym("hw", 2), ca.MX.sym("p", m)
    Sp = ca.horzcat(S, ca.MX.zeros(n, pad)) if pad else S
    x1, err, S1 = block.map(blocks)(x, hw[0], p, Sp, hw[1] * eh, dp)
    S1 = S1[:, :d]
    one = ca.Function(f"{name}_step", [x, S, hw, p], [x1[:, 0], S1, err[:, 0], S1.T])
    acc = one.mapaccum(f"{name}_steps", steps, [0, 1], [0, 1])
    a, b, q, P = ca.MX.sym("x0", n), ca.MX.sym("h"), ca.MX.sym("q", nf), ca.MX.sym("p", m)
    slot = {i: j for j, i in enumerate(free)}
    pe = ca.vertcat(*[q[slot[i]] if i in slot else P[i] for i in range(m)])
    w = ca.DM.ones(1, steps) if weights is None else ca.DM(weights).T
    HW = ca.vertcat(b * w, w)
    S0 = ca.horzcat(ca.MX.eye(n), ca.MX.zeros(n, 1 + nf))      # d x0 / d(x0, h, q)
    X, _, E, ST = acc(a, S0, HW, ca.repmat(pe, 1, steps))
    return ca.Function(name, [a, b, q, P], [X, E, ST.T])
