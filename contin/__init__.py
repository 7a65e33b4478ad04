"""contin: numerical continuation of non-smooth (hybrid) dynamical systems.

Declare a model (:class:`HybridModel`), then follow its objects with
:mod:`contin.continuation`::

    from contin.models import drillstring
    from contin import continuation
    m = drillstring.pendulum()
    branches = continuation.follow(m, "Omega2", start=4.0, stop=7.0)
"""
import importlib

from .errors import (ContinError, ConvergenceError, DegeneratePoint, FileFormatError, ModelError,
                     NoSolution, OptionError, ParameterError)

__version__ = "0.1.0"

#: public names and the module that defines them, imported on first use (``import contin``
#: stays light: the command line loads only what a command needs)
_LAZY = {
    "Branch": "branch", "SpecialPoint": "branch", "load_branches": "branch",
    "save_branches": "branch", "IntegrationOptions": "flow", "ContinuationOptions": "options",
    "CycleObject": "model", "FixedPointObject": "model", "GrazingObject": "model",
    "HybridModel": "model", "Parameter": "model",
}


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'contin' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))


__all__ = [
    "Branch", "SpecialPoint", "load_branches", "save_branches",
    "ContinError", "ConvergenceError", "DegeneratePoint", "FileFormatError", "ModelError",
    "NoSolution", "OptionError", "ParameterError", "IntegrationOptions", "ContinuationOptions",
    "CycleObject", "FixedPointObject", "GrazingObject", "HybridModel", "Parameter",
]
