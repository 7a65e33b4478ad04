"""The integration planner: segment plans (steps, scheme, mesh) that meet the
integration tolerance at a point, verified by step doubling.

:func:`planned` is called where a trace stops on its accuracy check
(:func:`contin.pseudo_arclength.trace`, ``stop_kind="accuracy"``) and where a branch
starts: it returns the problem whose plans meet the tolerance there, or None.  The plan
the tableau's error estimate asks for is replaced by the coarsest trial whose global
error meets the target (:func:`_coarsest`), and the new problem's estimates are
calibrated against the measured error (:func:`_calibrated`).  See ``docs/design.md``,
"Verified plans".
"""
from __future__ import annotations

import math

import numpy as np

from .errors import NoSolution
from .flow import EXPLICIT, STIFF, SegmentPlan, _step_function
from .mesh import equidistributed, merged
from .problems.base import Problem
from .problems.registry import problem
from .problems.segments import (doubling_check, doubling_error, node_doubling_error,
                                numeric_nodes, segment_profile, step_decay_rates)


#: instructions of one macro step per (model, mode, integration options, scheme)
_STEP_COST: dict[tuple, int] = {}


def _step_cost(prob: Problem, mode: str, scheme: str) -> int:
    """Instructions of one macro step of ``mode`` with ``scheme`` (the kernel's cost per
    step and direction is about proportional to it, for either scheme)."""
    model, opts = prob._built, prob.opts
    key = (model.fingerprint(), mode, opts.key(), scheme)
    if key not in _STEP_COST:
        n, m = len(model.state_names), model.psym.shape[0]
        f = model.vector_field(mode)
        seq = opts.stiff_sequence if scheme == STIFF else opts.sequence
        _STEP_COST[key] = _step_function(lambda x, q: f(x, q), n, m, seq, scheme).n_instructions()
    return _STEP_COST[key]


def _estimate(prob: Problem, i: int, plan: SegmentPlan, u: np.ndarray, p: np.ndarray) -> float:
    """The error estimate segment ``i`` would have at ``(u, p)`` with ``plan`` (the sum of
    its steps' estimates, :func:`segment_profile`)."""
    n = len(prob.model.state_names)
    j = prob.segment_time_index[i]
    es = segment_profile(prob._built, prob.segment_modes[i], prob.opts, plan)(u[j - n: j], u[j], p)[0]
    return float(np.sum(np.array(es)))


def _beyond_stability(prob: Problem, i: int, pl: SegmentPlan, z: float, u: np.ndarray,
                      p: np.ndarray) -> SegmentPlan:
    """The plan of explicit segment ``i`` whose step is beyond the explicit rule's stability
    (``z``: step length times the fastest decay rate, above ``resolution``): the scheme
    whose least cost is lower, by the steps each needs at least times the instructions of
    its step function (the kernel's cost per step and direction is about proportional to
    them).  Explicit: the steps that would be stable (``steps * z / resolution``).
    Semi-implicit: the steps its own error estimate at ``(u, p)`` asks for by the
    estimate's order (an underestimate where the fast modes are in neither the resolved
    nor the stiff regime, so the choice leans to the semi-implicit scheme).  A segment
    stable only beyond ``max_steps`` is semi-implicit."""
    opts = prob.opts
    stable = math.ceil(z / (pl.largest * opts.resolution)) if np.isfinite(z) else math.inf
    stable = max(stable, math.ceil(1.5 * pl.steps))
    explicit = SegmentPlan(int(stable), EXPLICIT) if np.isfinite(stable) else None
    if pl.mesh is not None and explicit is not None:
        # a mesh keeps its shape: every step split until the longest is stable
        explicit = pl.refined(max(2, math.ceil(z / opts.resolution)))
        stable = explicit.steps
    if stable > opts.max_steps:
        return SegmentPlan(pl.steps, STIFF, pl.mesh)
    stiff = SegmentPlan(pl.steps, STIFF, pl.mesh)
    e = _estimate(prob, i, stiff, u, p)
    order = 2 * len(opts.stiff_sequence) - 2
    grow = max(1.0, (e / (opts.tolerance / 8)) ** (1.0 / order)) if np.isfinite(e) else 8.0
    mode = prob.segment_modes[i]
    if stable * _step_cost(prob, mode, EXPLICIT) < pl.steps * grow * _step_cost(prob, mode, STIFF):
        return explicit
    return stiff


def planned(prob: Problem, u: np.ndarray, p: np.ndarray, X: np.ndarray,
            along: bool = False) -> Problem | None:
    """A problem whose segment plans meet the integration tolerance at ``(u, p)``
    (``X``: the kernel's extra outputs there), or None if ``prob`` already does.

    A segment above the tolerance gets more steps, by the estimate's order
    (at least 1.5 times, at most 8 times as many); an explicit segment whose step is
    beyond the explicit rule's stability (``IntegrationOptions.resolution``) switches to
    the semi-implicit scheme, unless the explicit steps that would be stable cost less
    (:func:`_beyond_stability`).  Raises NoSolution where a segment would need more than
    ``IntegrationOptions.max_steps``.

    The plan the estimate asks for is then replaced by the coarsest one whose global error,
    measured by step doubling, meets the target (:func:`_coarsest`), and the new problem's
    estimates are calibrated against that error (:func:`_calibrated`).  ``along``: a re-plan
    along a branch (the trace goes on from ``(u, p)``), where a segment's plan grows by half
    at least, so that the error's growth along the branch asks for fewer re-plans.
    """
    opts = prob.opts
    err = np.array(prob.errors(X), float)
    for i, pl in enumerate(prob.plan):
        if pl.scheme == STIFF and err[i] <= opts.tolerance:
            # the tableau's estimate may be optimistic for stiff segments: step doubling
            j = prob.segment_time_index[i]
            x0 = u[j - len(prob.model.state_names): j]
            err[i] = max(err[i], doubling_error(prob._built, prob.segment_modes[i], opts, pl,
                                                x0, u[j], p))
    if np.all(err <= opts.tolerance):
        return None
    z = prob.stiffness(u, p)
    plans = list(prob.plan)
    checked: dict = {}          # (doubling error, estimate) measured here, by (segment, plan)
    for i, e in enumerate(err):
        if e <= opts.tolerance:
            continue
        pl = plans[i]
        if pl.scheme == EXPLICIT and not z[i] <= opts.resolution:
            plans[i] = _beyond_stability(prob, i, pl, z[i], u, p)
            continue
        es = None
        if np.isfinite(e):
            # the error and the stiffness step by step along the segment
            n = len(prob.model.state_names)
            j = prob.segment_time_index[i]
            es, Js = segment_profile(prob._built, prob.segment_modes[i], opts, pl)(
                u[j - n: j], u[j], p)
            es = np.array(es).ravel()
            steplen = u[j] * np.diff(np.asarray(pl.fractions))
            decay = step_decay_rates(np.array(Js), n)
            if pl.scheme == EXPLICIT and not np.max(steplen * decay) <= opts.resolution:
                # stiff inside the segment (not at its start); z as Problem.stiffness
                # measures it (the longest step times the fastest decay)
                plans[i] = _beyond_stability(prob, i, pl, float(u[j] * pl.largest * np.max(decay)),
                                             u, p)
                continue
        order = opts.order if pl.scheme == EXPLICIT else 2 * len(opts.stiff_sequence) - 2
        grow = (e / (opts.tolerance / 8)) ** (1.0 / order) if np.isfinite(e) else 8.0
        steps = int(math.ceil(pl.steps * min(8.0, max(1.5, grow))))
        new = SegmentPlan(steps, pl.scheme) if pl.mesh is None else pl
        if es is not None:
            # steps where the error is: a mesh, if it needs clearly fewer steps than equal
            # ones (or the plan has one already)
            if np.all(np.isfinite(es)) and np.sum(es) > 0:
                mp = equidistributed(pl, es * (e / np.sum(es)), order, opts.tolerance / 8)
                if pl.mesh is not None or MESH_GAIN * mp.steps <= steps:
                    new = mp
        if new is pl:
            new = pl.refined(2)
        if pl.mesh is not None:
            # a mesh that misses the tolerance: its successor is nowhere coarser (the error
            # model that made it was wrong somewhere), and has more steps
            new = merged(new, pl)
            if new.steps <= pl.steps:
                new = pl.refined(2)
        if es is not None and pl.scheme == EXPLICIT:
            # a segment re-planned along a branch grows by half at least (a re-plan costs a
            # new problem and a restart)
            least = int(math.ceil(1.5 * pl.steps)) if along else opts.steps
            if new.steps < least:
                new = _grown(pl, new, least, es * (e / np.sum(es)) if np.sum(es) > 0 else None,
                             order, opts.tolerance / 8)
            new = _coarsest(prob, i, new, least, (np.asarray(pl.fractions, float), decay), order,
                            u, p, checked)
        steps = new.steps
        if steps > opts.max_steps:
            if pl.scheme == EXPLICIT:
                plans[i] = SegmentPlan(pl.steps, STIFF, pl.mesh)
                continue
            raise NoSolution(
                f"segment {prob.segment_labels[i]} of {prob.obj_name} needs more than "
                f"IntegrationOptions.max_steps={opts.max_steps} steps for the tolerance "
                f"{opts.tolerance:g} (error estimate {e:.3g} with {pl.steps}); raise max_steps "
                f"or the tolerance (or, for a steep layer that moves through the segment as the "
                f"parameters change, end a segment at it: a section in the cycle's signature)")
        plans[i] = new
    return _calibrated(problem(prob.model, prob.obj_name, opts, tuple(plans)), u, p, prob, checked)


#: A segment gets a non-uniform mesh unchecked only if equal steps would need this many
#: times more steps: a mesh equidistributes the *local* error estimate, which can let the
#: global error grow on long slow arcs near a saddle (where local errors are small but
#: amplified); where the error is spread out, equal steps are the safer choice.  The
#: planner's coarser trials (:func:`_coarsest`) are checked by the global error itself.
MESH_GAIN = 2.0
#: A verified trial replaces the estimate's plan only where it saves at least this factor.
VERIFIED_GAIN = 1.15


def _grown(pl: SegmentPlan, new: SegmentPlan, least: int, es: np.ndarray | None, order: int,
           target: float) -> SegmentPlan:
    """A plan of ``new``'s kind with at least ``least`` steps: a mesh equidistributed from
    ``pl``'s step errors ``es`` for a smaller target (halved until it has them), else
    ``least`` equal steps, or ``pl`` refined where neither reaches it."""
    if new.mesh is not None and es is not None and np.all(np.isfinite(es)):
        for k in range(1, 24):
            mp = merged(equidistributed(pl, es, order, target / 2.0 ** k), pl)
            if mp.steps >= least:
                return mp
    if new.mesh is None:
        return SegmentPlan(least, new.scheme)
    return pl.refined(2)


def _stability(plan: SegmentPlan, T: float, profile: tuple[np.ndarray, np.ndarray]) -> float:
    """The largest step length times the fastest decay rate on that step for ``plan`` of a
    segment of duration ``T`` (:meth:`Problem.stiffness` per step), from the rates
    ``profile = (nodes, rates)`` measured at the steps of another plan of the segment (the
    fastest of those a step of ``plan`` overlaps)."""
    c_old, rates = profile
    c = np.asarray(plan.fractions, float)
    lo = np.clip(np.searchsorted(c_old, c[:-1], side="right") - 1, 0, len(rates) - 1)
    hi = np.clip(np.searchsorted(c_old, c[1:], side="left") - 1, 0, len(rates) - 1)
    worst = np.array([np.max(rates[a: max(a, b) + 1]) for a, b in zip(lo, hi)])
    return float(np.max(T * np.diff(c) * worst))


def _coarsest(prob: Problem, i: int, plan: SegmentPlan, least: int,
              decay: tuple[np.ndarray, np.ndarray], order: int, u: np.ndarray, p: np.ndarray,
              checked: dict) -> SegmentPlan:
    """The coarsest *verified* plan for explicit segment ``i`` at ``(u, p)`` with at least
    ``least`` steps, or ``plan`` (the one the error estimate asks for) where none is.

    The tableau's estimate sums the steps' local error estimates of the lower-order
    solution: it overestimates the segment's error, by 5 to 20 times on the lumped
    drill-string, and the planner's growth (at most 8 times a step) overshoots.  Trials, in
    families: equal steps, 40 to 90 % of ``plan``'s; meshes equidistributed for targets of
    1 to 16 times the planner's (``tolerance / 8``) from the step errors of half as many
    equal steps, and of ``plan`` itself where it is a mesh.  A trial is verified where it
    has at least :data:`VERIFIED_GAIN` fewer steps than ``plan``, its longest step stays
    within the explicit rule's stability (``decay``: the steps' fastest decay rates, as
    nodes and rates, :func:`_stability`) and its global error, measured by step doubling at
    every node
    (:func:`node_doubling_error`; kept in ``checked`` by ``(segment, plan)`` with the
    tableau's estimate, :func:`doubling_check`), is below the
    planner's target.  Each family is searched by bisection in its number of steps (the
    error grows as steps are removed); only a checked trial is taken.  ``plan``'s own error
    is measured first: where it is not ``VERIFIED_GAIN ** order`` times below the target,
    no trial is tried.  (It does not calibrate ``plan``: a calibrated estimate delays the
    next re-plan, which then asks for more steps where the error grows fast along the
    branch; measured on the lumped chain's fold search, N = 16: the stick segment's plan
    at the fold grew to 201 steps instead of 134.)"""
    opts = prob.opts
    n = len(prob.model.state_names)
    j = prob.segment_time_index[i]
    x0, T, mode = u[j - n: j], float(u[j]), prob.segment_modes[i]
    target = opts.tolerance / 8
    S = plan.steps
    c_old, rates = decay
    if np.sum(T * np.diff(c_old) * rates) / opts.resolution * VERIFIED_GAIN > S:
        # every plan whose steps keep within the explicit rule's stability has about
        # as many steps as ``plan`` (the segment's steps are set by its stability): no trial
        return plan
    # the plan itself first: where its measured error is within the gain's reach of the
    # target (by the estimate's order: VERIFIED_GAIN**order times below it at least), no
    # trial with fewer steps meets it either (one check instead of a search)
    own = node_doubling_error(prob._built, mode, opts, plan, x0, T, p)
    if not own * VERIFIED_GAIN ** order <= target:
        return plan
    # each family from coarse to fine (made when first looked at)
    families = [[lambda r=r: SegmentPlan(max(opts.steps, int(math.ceil(S * r))))
                 for r in (0.4, 0.5, 0.6, 0.7, 0.8, 0.9)]]
    bases = [SegmentPlan(max(opts.steps, int(math.ceil(S / 2))))] + ([plan] if plan.mesh is not None else [])
    for base in bases:
        def meshes(base=base):
            es = numeric_nodes(prob._built, mode, opts, base, x0, T, p)[2]
            return es if np.all(np.isfinite(es)) and np.sum(es) > 0 else None
        memo: dict = {}

        def profile(meshes=meshes, memo=memo):
            if "es" not in memo:
                memo["es"] = meshes()
            return memo["es"]
        families.append([lambda k=k, base=base, profile=profile:
                         None if profile() is None else equidistributed(base, profile(), order, target * 2.0 ** k)
                         for k in range(4, -1, -1)])

    def verified(t: SegmentPlan) -> bool:
        if (i, t) not in checked:
            checked[(i, t)] = doubling_check(prob._built, mode, opts, t, x0, T, p)
        return checked[(i, t)][0] <= target

    best = plan
    for family in families:
        made: dict[int, SegmentPlan | None] = {}

        def trial(k: int) -> SegmentPlan | None:
            if k not in made:
                made[k] = family[k]()
            return made[k]

        def judge(t: SegmentPlan) -> int:
            """-1: finer than needed (a coarser one of the family), +1: too coarse or
            not verified (a finer one), 0: verified."""
            if VERIFIED_GAIN * t.steps > S or t.steps > opts.max_steps or \
                    (t.steps, str(t)) >= (best.steps, str(best)):
                return -1
            if t.steps < max(least, opts.steps) or _stability(t, T, decay) > opts.resolution \
                    or not verified(t):
                return 1
            return 0
        # the finest member that saves enough first: where it is not verified, no coarser
        # one is (one check for a family that cannot help)
        hi = len(family)
        while hi > 0 and trial(hi - 1) is not None and judge(trial(hi - 1)) < 0:
            hi -= 1
        if hi == 0 or trial(hi - 1) is None or judge(trial(hi - 1)) > 0:
            continue
        best, hi = trial(hi - 1), hi - 1
        lo = 0
        while lo < hi:
            mid = (lo + hi) // 2
            t = trial(mid)
            if t is None:
                break
            verdict = judge(t)
            if verdict < 0:
                hi = mid
            elif verdict > 0:
                lo = mid + 1
            else:
                best, hi = t, mid
    return best


#: the smallest step-doubling error a calibration counts (relative to 1 + |x|: rounding)
ROUNDING_FLOOR = 16 * np.finfo(float).eps


def _calibrated(prob: Problem, u: np.ndarray, p: np.ndarray, old: Problem | None = None,
                checked: dict | None = None, measure: bool = False) -> Problem:
    """``prob`` with the :attr:`Problem.calibration` of its explicit segments' error
    estimates at ``(u, p)``: the global error measured by step doubling at every node
    (:func:`node_doubling_error`) over the tableau's estimate, at most 1.  A segment with
    the default plan keeps 1 (its estimate meets the tolerance as it is); one whose plan
    is ``old``'s keeps ``old``'s factor; one whose error ``checked`` holds (by ``(segment,
    plan)``: a plan the planner verified) gets its factor; the others (the plans the
    estimate asked for) keep 1, unless ``measure`` (a merge of verified plans with others,
    whose estimate may exceed the tolerance where the verified one did): then measured."""
    opts = prob.opts
    n = len(prob.model.state_names)
    default = SegmentPlan(opts.steps)
    factors = []
    for i, pl in enumerate(prob.plan):
        if pl.scheme != EXPLICIT or pl == default:
            factors.append(1.0)
            continue
        if old is not None and i < len(old.plan) and old.plan[i] == pl:
            factors.append(old.calibration[i] if old.calibration is not None else 1.0)
            continue
        known = (checked or {}).get((i, pl))
        if known is None and not measure:
            factors.append(1.0)
            continue
        j = prob.segment_time_index[i]
        x0, T, mode = u[j - n: j], float(u[j]), prob.segment_modes[i]
        d, tab = known if known is not None else doubling_check(prob._built, mode, opts, pl, x0, T, p)
        factors.append(min(1.0, max(d, ROUNDING_FLOOR) / tab) if tab > 0 and math.isfinite(d) else 1.0)
    if all(k == 1.0 for k in factors):
        return prob if prob.calibration is None else prob.calibrated(factors)
    return prob.calibrated(factors)
