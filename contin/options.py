"""Options of the continuation algorithm (the integration options live in ``flow``)."""
from __future__ import annotations

import dataclasses
import math
import numbers

import numpy as np

from .errors import OptionError


#: Allowed range of the corrector and location tolerances (relative, sup norm): below
#: the lower end Newton's method cannot meet them in double precision.
TOL_RANGE = (1e-15, 1e-3)


def _real(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))


@dataclasses.dataclass(frozen=True)
class ContinuationOptions:
    """Pseudo-arclength continuation settings.

    Step sizes are arclengths in scaled unknowns: states and times as they
    are, the free parameters divided by their scale (the largest of 1, the
    absolute start value and a tenth of the interval followed), so the same
    defaults serve ``Omega2`` and ``J1``.

    Parameters
    ----------
    step : float, optional
        Initial step (default: 0.02, or ``max_step`` if that is smaller).
    min_step, max_step : float
        Step-size limits (defaults 1e-6 and 0.25).
    max_points : int
        Largest number of points on a branch, special points included (default 2000).
    newton_tol : float
        Corrector tolerance on the scaled update (or Deuflhard's estimate of the error left
        after it), sup norm, relative (default 1e-11;
        allowed 1e-15 to 1e-3).
    max_newton : int
        Corrector iterations before a step is refused (default 8).
    locate_tol : float
        Tolerance of special-point location (default 1e-12; allowed 1e-15 to 1e-3).
    max_angle : float
        Largest angle between successive tangents, radians (default 0.5); a
        larger turn is taken as a jump to another branch and the step is retried smaller.
    """

    step: float | None = None
    min_step: float = 1e-6
    max_step: float = 0.25
    max_points: int = 2000
    newton_tol: float = 1e-11
    max_newton: int = 8
    locate_tol: float = 1e-12
    max_angle: float = 0.5

    def __post_init__(self) -> None:
        if self.step is None:
            # the default 0.02, inside [min_step, max_step] (those are checked below)
            mx, mn = self.max_step, self.min_step
            step = 0.02
            if _real(mx) and mx > 0:
                step = min(step, mx)
            if _real(mn) and mn > 0:
                step = max(step, mn)
            object.__setattr__(self, "step", step)
        for name in ("step", "min_step", "max_step", "newton_tol", "locate_tol", "max_angle"):
            v = getattr(self, name)
            if not _real(v) or not math.isfinite(v) or v <= 0:
                raise OptionError(f"continuation option {name} must be a positive finite number, got {v!r}")
        for name in ("newton_tol", "locate_tol"):
            v = getattr(self, name)
            if not TOL_RANGE[0] <= v <= TOL_RANGE[1]:
                why = " (double precision cannot meet less)" if v < TOL_RANGE[0] else ""
                raise OptionError(f"continuation option {name} must lie in [{TOL_RANGE[0]:g}, "
                                  f"{TOL_RANGE[1]:g}]{why}, got {v:g}")
        if self.min_step > self.max_step:
            raise OptionError(f"continuation options: min_step ({self.min_step:g}) must not exceed "
                              f"max_step ({self.max_step:g})")
        if not self.min_step <= self.step <= self.max_step:
            raise OptionError(f"continuation option step must lie in [min_step, max_step] = "
                              f"[{self.min_step:g}, {self.max_step:g}], got {self.step:g}")
        for name, lo in (("max_points", 2), ("max_newton", 1)):
            v = getattr(self, name)
            if not isinstance(v, numbers.Integral) or isinstance(v, (bool, np.bool_)) or v < lo:
                raise OptionError(f"continuation option {name} must be an integer >= {lo}, got {v!r}")
            object.__setattr__(self, name, int(v))
        if self.max_angle >= math.pi:
            raise OptionError(f"continuation option max_angle must lie in (0, pi), got {self.max_angle:g}")
