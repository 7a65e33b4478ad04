"""Options of the continuation algorithm (the integration options live in ``flow``)."""
from __future__ import annotations

import dataclasses
import math

from .errors import OptionError


@dataclasses.dataclass(frozen=True)
class ContinuationOptions:
    """Pseudo-arclength continuation settings.

    Step sizes are arclengths in scaled unknowns: states and times as they
    are, the free parameters divided by their scale (the larger of 1 and the
    absolute start value), so the same defaults serve ``Omega2`` and ``J1``.

    Parameters
    ----------
    step : float, optional
        Initial step (default: 0.02, or ``max_step`` if that is smaller).
    min_step, max_step : float
        Step-size limits (defaults 1e-6 and 0.25).
    max_points : int
        Largest number of points on a branch, special points included (default 2000).
    newton_tol : float
        Corrector tolerance on the residual and the update, sup norm (default 1e-11).
    max_newton : int
        Corrector iterations before a step is refused (default 8).
    locate_tol : float
        Tolerance of special-point location (default 1e-12).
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
            mx = self.max_step if isinstance(self.max_step, (int, float)) else 0.02
            object.__setattr__(self, "step", min(0.02, mx) if mx > 0 else 0.02)
        for name in ("step", "min_step", "max_step", "newton_tol", "locate_tol", "max_angle"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v <= 0:
                raise OptionError(f"continuation option {name} must be a positive finite number, got {v!r}")
        if self.min_step > self.max_step:
            raise OptionError(f"continuation options: min_step ({self.min_step:g}) must not exceed "
                              f"max_step ({self.max_step:g})")
        if not self.min_step <= self.step <= self.max_step:
            raise OptionError(f"continuation option step must lie in [min_step, max_step] = "
                              f"[{self.min_step:g}, {self.max_step:g}], got {self.step:g}")
        for name, lo in (("max_points", 2), ("max_newton", 1)):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < lo:
                raise OptionError(f"continuation option {name} must be an integer >= {lo}, got {v!r}")
        if self.max_angle >= math.pi:
            raise OptionError(f"continuation option max_angle must lie in (0, pi), got {self.max_angle:g}")
