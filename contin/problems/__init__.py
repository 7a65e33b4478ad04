"""One module per kind of solution object (the discretisations of the engine)."""
from .base import Monitor, Problem
from .cycle import Cycle
from .fixed_point import FixedPoint
from .grazing import Grazing

__all__ = ["Monitor", "Problem", "Cycle", "FixedPoint", "Grazing"]
