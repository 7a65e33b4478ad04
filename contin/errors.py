"""Exception types raised by contin.

Every error a user can provoke is one of these, with a message that names the
culprit (parameter, option, file) and, where there is one, the allowed range.
"""
from __future__ import annotations


class ContinError(Exception):
    """Base class of all contin errors."""


class ParameterError(ContinError, ValueError):
    """A model parameter is unknown, not finite or outside its allowed range."""


class OptionError(ContinError, ValueError):
    """A continuation or integration option is invalid."""


class ModelError(ContinError, ValueError):
    """A model declaration is inconsistent, or a model name is unknown."""


class FileFormatError(ContinError, ValueError):
    """A branch file is missing, truncated, of the wrong format or of another model."""


class NoSolution(ContinError, RuntimeError):
    """The requested object does not exist at the given parameters."""


class DegeneratePoint(NoSolution):
    """A curve's start where another test function vanishes together with the pinned one
    (a symmetric or degenerate point) in a way the curve cannot be continued from."""


class ConvergenceError(ContinError, RuntimeError):
    """Newton's method did not converge."""
