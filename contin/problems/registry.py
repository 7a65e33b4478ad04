"""The problems of a process, one per (model's equations, object, integration, plan):
made once, shared by every call that asks for the same (:func:`problem`), so that their
compiled functions and lazily built parts are reused.  Used by the front door
(:mod:`contin.continuation`) and the integration planner (:mod:`contin.planning`)."""
from __future__ import annotations

from ..errors import ParameterError
from ..flow import IntegrationOptions, SegmentPlan
from ..model import CycleObject, FixedPointObject, GrazingObject, HybridModel
from .base import Problem
from .cycle import Cycle
from .fixed_point import FixedPoint
from .grazing import Grazing

_KINDS = {FixedPointObject: FixedPoint, CycleObject: Cycle, GrazingObject: Grazing}
#: every problem made in this process, by (model fingerprint, object, integration key, plan)
PROBLEMS: dict[tuple, Problem] = {}


DEFAULTS: dict[type, object] = {}


def default(cls):
    """``cls()`` of a frozen options class, made once (an integration's key is computed
    once with it: looked up at every problem request)."""
    if cls not in DEFAULTS:
        DEFAULTS[cls] = cls()
    return DEFAULTS[cls]


def problem(model: HybridModel, obj: str, integration: IntegrationOptions | None = None,
            plan: tuple[SegmentPlan, ...] | None = None) -> Problem:
    """The (cached) problem of object ``obj`` of ``model`` (with the segments integrated
    as ``plan`` says; default: ``integration.steps`` explicit steps each)."""
    integration = integration or default(IntegrationOptions)
    if not isinstance(obj, str) or obj not in model.objects:
        raise ParameterError(f"unknown object {obj!r} for model {model.name}; "
                             f"known: {', '.join(model.objects)}")
    key = (model.fingerprint(), obj, integration.key(), plan)
    if key not in PROBLEMS:
        decl = model.objects[obj]
        PROBLEMS[key] = _KINDS[type(decl)](model, obj, integration, plan)
    prob = PROBLEMS[key]
    if prob.model is not model:
        # same equations, other base values: share the compiled functions
        clone = object.__new__(type(prob))
        clone.__dict__.update(prob.__dict__)
        clone.model = model
        clone.decl = model.objects[obj]
        prob = clone
    return prob
