"""contin: numerical continuation of non-smooth (hybrid) dynamical systems.

Declare a model (:class:`HybridModel`), then follow its objects with
:mod:`contin.continuation`::

    from contin.models import drillstring
    from contin import continuation
    m = drillstring.pendulum()
    branches = continuation.follow(m, "Omega2", start=4.0, stop=7.0)
"""
from .branch import Branch, SpecialPoint, load_branches, save_branches
from .errors import (ContinError, ConvergenceError, FileFormatError, ModelError, NoSolution,
                     OptionError, ParameterError)
from .flow import IntegrationOptions
from .model import CycleObject, FixedPointObject, GrazingObject, HybridModel, Parameter
from .options import ContinuationOptions

__version__ = "0.1.0"

__all__ = [
    "Branch", "SpecialPoint", "load_branches", "save_branches",
    "ContinError", "ConvergenceError", "FileFormatError", "ModelError", "NoSolution",
    "OptionError", "ParameterError", "IntegrationOptions", "ContinuationOptions",
    "CycleObject", "FixedPointObject", "GrazingObject", "HybridModel", "Parameter",
]
