"""Symbolic declaration of a hybrid (piecewise-smooth) dynamical system.

A :class:`HybridModel` holds

* states and parameters (CasADi ``SX`` symbols; parameters carry a default,
  a unit and an allowed range),
* modes: one smooth vector field ``x' = f(x, p)`` each,
* switching surfaces: a guard ``h(x, p)`` whose zero is the surface, with the
  crossing direction that triggers it,
* transitions: (mode, surface) -> target mode, with a reset map (identity by
  default),
* observables: named scalar expressions summarised along orbits (max/min),
* objects: the solutions to follow (fixed point of a mode, periodic orbit
  through a sequence of modes, grazing orbit).

Nothing here knows about any particular application; see ``models/`` for
declarations that use this module.
"""
from __future__ import annotations

import dataclasses
import hashlib
import math
from typing import Callable, Mapping, Sequence

import casadi as ca
import numpy as np

from .errors import ModelError, ParameterError

Guess = Callable[[Mapping[str, float]], np.ndarray]


@dataclasses.dataclass(frozen=True)
class Parameter:
    """A model parameter.

    Parameters
    ----------
    name : str
        Name used in the API, the CLI and files.
    default : float
        Base value.
    unit : str
        Physical unit, for labels.
    low, high : float
        Allowed range.  ``low_open``/``high_open`` make the bound exclusive.
    """

    name: str
    default: float
    unit: str = ""
    low: float = -math.inf
    high: float = math.inf
    low_open: bool = False
    high_open: bool = False
    description: str = ""

    def range_text(self) -> str:
        lo = "(" if self.low_open else "["
        hi = ")" if self.high_open else "]"
        return f"{lo}{self.low:g}, {self.high:g}{hi}"

    def closed_range(self) -> tuple[float, float]:
        """Finite closed bounds inside the allowed range (open ends nudged inward)."""
        lo, hi = self.low, self.high
        span = max(1.0, abs(self.default))
        if self.low_open:
            lo = lo + 1e-9 * max(span, abs(lo))
        if self.high_open:
            hi = hi - 1e-9 * max(span, abs(hi))
        return lo, hi

    def contains(self, value: float) -> bool:
        if not math.isfinite(value):
            return False
        if value < self.low or (self.low_open and value == self.low):
            return False
        if value > self.high or (self.high_open and value == self.high):
            return False
        return True

    def check(self, value: float) -> float:
        # a string ("374") or a bool (True) is a mistake even where float() would accept it
        if isinstance(value, (str, bytes, bool, np.bool_)):
            raise ParameterError(
                f"parameter {self.name} must be a number, got {value!r}")
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ParameterError(
                f"parameter {self.name} must be a number, got {value!r}"
            ) from None
        if not self.contains(v):
            raise ParameterError(
                f"parameter {self.name} = {v!r} is outside its allowed range "
                f"{self.range_text()}{(' ' + self.unit) if self.unit else ''}"
            )
        return v


@dataclasses.dataclass(frozen=True)
class Mode:
    """A smooth vector field; ``holds`` maps a label to an expression that must stay
    ``>= 0`` throughout the mode (e.g. a sticking mode's sliding condition)."""

    name: str
    field: ca.SX
    holds: tuple[tuple[str, ca.SX], ...] = ()


@dataclasses.dataclass(frozen=True)
class Surface:
    """A switching surface ``guard(x, p) = 0``.

    ``direction`` is -1 when the surface is crossed with ``guard`` decreasing
    (positive before, negative after), +1 for increasing.  ``tangency_label``
    names the special point where an orbit reaches the surface tangentially
    (e.g. ``"fold"``).
    """

    name: str
    guard: ca.SX
    direction: int
    tangency_label: str
    description: str = ""
    where: ca.SX | None = None      # the surface is the part of guard = 0 where this is >= 0
    section: bool = False           # a Poincaré section: no transition, the mode goes on


@dataclasses.dataclass(frozen=True)
class Transition:
    source: str
    surface: str
    target: str
    reset: ca.SX


@dataclasses.dataclass(frozen=True)
class Constraint:
    """A parameter-dependent condition: ``check(values)`` returns a message or None."""

    check: Callable[[Mapping[str, float]], str | None]


@dataclasses.dataclass(frozen=True)
class FixedPointObject:
    """Equilibrium of one mode's vector field."""

    name: str
    mode: str
    guess: Guess


@dataclasses.dataclass(frozen=True)
class CycleObject:
    """Periodic orbit declared by its segment signature.

    ``segments`` is the sequence of ``(mode, exit surface)`` pairs the orbit runs
    through, in order (as COCO's hybrid periodic-orbit toolbox declares modes, events
    and resets); the same mode may appear several times.  A segment that ends on a
    switching surface continues in that transition's target mode, through its reset; one
    that ends on a section (:meth:`HybridModel.add_section`) continues in the same mode,
    state unchanged.  A one-segment signature ending on a section is a smooth periodic
    orbit.  ``modes=(...)`` is shorthand where every mode of the sequence has exactly one
    exit (resolved against the model when the object is added).

    ``guess(values)`` returns a state where the first segment starts (just after the
    last segment's exit); the engine simulates the signature from there to build the
    initial segments.
    """

    name: str
    modes: tuple[str, ...] | None = None
    guess: Guess | None = None
    segments: tuple[tuple[str, str], ...] | None = None

    def __post_init__(self) -> None:
        if self.modes is None and self.segments is None:
            raise ModelError(f"cycle {self.name}: give its segments [(mode, exit surface), ...] "
                             f"(or modes=(...) where each mode has one exit)")
        if self.modes is not None and self.segments is not None:
            raise ModelError(f"cycle {self.name}: give segments or modes, not both")
        if self.guess is None or not callable(self.guess):
            raise ModelError(f"cycle {self.name}: guess must be a function of the parameter "
                             f"values returning a state, got {self.guess!r}")
        if self.modes is not None:
            if isinstance(self.modes, str) or not all(isinstance(m, str) for m in self.modes) \
                    or not len(self.modes):
                raise ModelError(f"cycle {self.name}: modes must be a non-empty sequence of mode "
                                 f"names, got {self.modes!r}")
            object.__setattr__(self, "modes", tuple(self.modes))
        if self.segments is not None:
            try:
                segs = tuple((str(a), str(b)) for a, b in self.segments)
            except (TypeError, ValueError):
                raise ModelError(f"cycle {self.name}: segments must be (mode, exit surface) pairs, "
                                 f"got {self.segments!r}") from None
            if not segs or any(not isinstance(a, str) or not isinstance(b, str)
                               for a, b in self.segments):
                raise ModelError(f"cycle {self.name}: segments must be a non-empty sequence of "
                                 f"(mode, exit surface) name pairs, got {self.segments!r}")
            object.__setattr__(self, "segments", segs)


@dataclasses.dataclass(frozen=True)
class GrazingObject:
    """Orbit segment of ``mode`` that starts on surface ``start`` and reaches
    surface ``end`` tangentially.

    ``guess(values)`` returns the tangency point.  The branch ends where the
    start point meets surface ``limit`` (guard of ``limit`` at the start point
    crosses zero); that point is labelled ``limit_label``.
    """

    name: str
    mode: str
    start: str
    end: str
    limit: str
    limit_label: str
    guess: Guess


ObjectDecl = FixedPointObject | CycleObject | GrazingObject


class HybridModel:
    """A hybrid dynamical system declared with CasADi symbols.

    Parameters
    ----------
    name : str
        Model name (appears in files; branch files of another model are refused).
    states : sequence of str
        State names.
    parameters : sequence of Parameter
        Parameters with defaults and ranges.
    variant : str
        A label of the model's variant (e.g. a sign convention), part of its identity.

    Examples
    --------
    >>> m = HybridModel("osc", ["x", "v"], [Parameter("k", 1.0, "N/m", 0, 10, True)])
    >>> x, v = m.x[0], m.x[1]
    >>> m.add_mode("free", [v, -m.p["k"] * x])
    """

    def __init__(self, name: str, states: Sequence[str], parameters: Sequence[Parameter],
                 variant: str = "") -> None:
        if len(set(states)) != len(states):
            raise ModelError(f"model {name}: state names must be unique, got {list(states)}")
        names = [q.name for q in parameters]
        if len(set(names)) != len(names):
            raise ModelError(f"model {name}: parameter names must be unique, got {names}")
        for q in parameters:
            if not q.low <= q.high:
                raise ModelError(f"model {name}: parameter {q.name} has an empty range "
                                 f"{q.range_text()}")
            if not q.contains(q.default):
                raise ModelError(f"model {name}: default of parameter {q.name} = {q.default!r} "
                                 f"is outside its allowed range {q.range_text()}")
        for kind, names_ in (("state", states), ("parameter", names)):
            for n_ in names_:
                if not isinstance(n_, str) or not n_.isidentifier():
                    raise ModelError(f"model {name}: {kind} name {n_!r} is not a valid identifier")
        self.name = name
        self.variant = variant
        self.state_names = tuple(states)
        self.parameters: dict[str, Parameter] = {q.name: q for q in parameters}
        self.x = ca.SX.sym("x", len(states))
        self._psym = ca.SX.sym("p", len(parameters))
        self.p: dict[str, ca.SX] = {n: self._psym[i] for i, n in enumerate(names)}
        self.modes: dict[str, Mode] = {}
        self.surfaces: dict[str, Surface] = {}
        self.transitions: dict[tuple[str, str], Transition] = {}  # keyed by (mode, surface)
        self.observables: dict[str, tuple[ca.SX, str]] = {}
        self.objects: dict[str, ObjectDecl] = {}
        self.constraints: list[Constraint] = []
        self.values: dict[str, float] = {n: q.default for n, q in self.parameters.items()}

    # ------------------------------------------------------------------ declaration
    @property
    def parameter_names(self) -> tuple[str, ...]:
        return tuple(self.parameters)

    @property
    def psym(self) -> ca.SX:
        """All parameters as one ``SX`` column, in declaration order."""
        return self._psym

    def _vec(self, expr, what: str) -> ca.SX:
        e = ca.vertcat(*expr) if isinstance(expr, (list, tuple)) else ca.SX(expr)
        if e.shape != (len(self.state_names), 1):
            raise ModelError(f"model {self.name}: {what} must have {len(self.state_names)} "
                             f"components, got shape {e.shape}")
        return e

    def _name(self, kind: str, name) -> str:
        if not isinstance(name, str) or not name.isidentifier():
            raise ModelError(f"model {self.name}: {kind} name {name!r} is not a valid identifier "
                             f"(letters, digits and underscores, not starting with a digit)")
        return name

    def _scalar(self, expr, what: str) -> ca.SX:
        try:
            g = ca.SX(expr)
        except (NotImplementedError, TypeError, RuntimeError):
            raise ModelError(f"model {self.name}: {what} must be a scalar CasADi expression, "
                             f"got {expr!r}") from None
        if g.shape != (1, 1):
            raise ModelError(f"model {self.name}: {what} must be scalar, got shape {g.shape}")
        return g

    def add_mode(self, name: str, field, holds: Mapping[str, object] | None = None) -> None:
        """Declare a mode with vector field ``field`` (one expression per state).

        ``holds`` maps labels to expressions that must stay ``>= 0`` throughout the mode
        (e.g. a sticking mode's sliding condition ``Fs - |k x|``): inside every segment of
        the mode they are watched like its exit surfaces, and where one first touches zero
        a branch ends (a special point with that label).
        """
        self._fingerprint = None
        self._name("mode", name)
        if name in self.modes:
            raise ModelError(f"model {self.name}: mode {name!r} declared twice")
        conds = []
        for label, expr in (holds or {}).items():
            if not isinstance(label, str) or not label:
                raise ModelError(f"mode {name}: holds labels must be non-empty strings, got {label!r}")
            conds.append((label, self._scalar(expr, f"condition {label!r} of mode {name}")))
        self.modes[name] = Mode(name, self._vec(field, f"vector field of mode {name}"), tuple(conds))

    def add_surface(self, name: str, guard, direction: int, tangency_label: str | None = None,
                    description: str = "", where=None) -> None:
        """Declare a switching surface ``guard = 0`` crossed in ``direction`` (-1 or +1).

        ``where`` (optional) restricts the surface to the part of ``guard = 0`` where
        ``where >= 0``: two surfaces with the same guard and opposite ``where`` split one
        hypersurface between two transitions (e.g. a slip that ends in stick where the
        spring force is below static friction, and crosses into reverse slip elsewhere).
        """
        self._declare_surface(name, guard, direction, tangency_label, description, where, False)

    def add_section(self, name: str, guard, direction: int = 1,
                    tangency_label: str = "section-tangency", description: str = "") -> None:
        """Declare a Poincaré section ``guard = 0`` (crossed in ``direction``): not a switching
        surface (no transition, simulation ignores it); a cycle segment may end on it, the
        next segment continuing in the same mode with the state unchanged."""
        self._declare_surface(name, guard, direction, tangency_label, description, None, True)

    def _declare_surface(self, name, guard, direction, tangency_label, description, where,
                         section) -> None:
        self._fingerprint = None
        self._name("surface", name)
        if name in self.surfaces:
            raise ModelError(f"model {self.name}: surface {name!r} declared twice")
        if isinstance(direction, bool) or direction not in (-1, 1):
            raise ModelError(f"surface {name}: direction must be -1 or +1, got {direction!r}")
        g = self._scalar(guard, f"guard of surface {name}")
        w = None if where is None else self._scalar(where, f"where-condition of surface {name}")
        self.surfaces[name] = Surface(name, g, int(direction), tangency_label or f"grazing:{name}",
                                      description, w, section)

    def add_transition(self, source: str, surface: str, target: str, reset=None) -> None:
        """Leave mode ``source`` through ``surface`` into mode ``target`` with ``reset``
        (identity by default).  A mode may have any number of exits, one per surface."""
        self._fingerprint = None
        for mname in (source, target):
            if mname not in self.modes:
                raise ModelError(f"model {self.name}: transition {source} -> {target}: unknown "
                                 f"mode {mname!r}; known: {', '.join(self.modes) or 'none'}")
        if surface not in self.surfaces:
            raise ModelError(f"model {self.name}: transition {source} -> {target}: unknown surface "
                             f"{surface!r}; known: {', '.join(self.surfaces) or 'none'}")
        if self.surfaces[surface].section:
            raise ModelError(f"model {self.name}: {surface!r} is a section, not a switching "
                             f"surface: it has no transitions")
        if (source, surface) in self.transitions:
            old = self.transitions[(source, surface)]
            raise ModelError(f"model {self.name}: mode {source} already leaves through surface "
                             f"{surface} (into {old.target}); declare each (mode, surface) once")
        r = self.x if reset is None else self._vec(reset, f"reset {source}->{target}")
        self.transitions[(source, surface)] = Transition(source, surface, target, r)

    def exits(self, mode: str) -> tuple[Transition, ...]:
        """Every way out of ``mode``: its transitions, in declaration order.  Shooting,
        simulation and basins all watch exactly these surfaces."""
        if mode not in self.modes:
            raise ModelError(f"model {self.name}: unknown mode {mode!r}; known: {', '.join(self.modes)}")
        return tuple(t for (src, _), t in self.transitions.items() if src == mode)

    def transition(self, mode: str, surface: str) -> Transition:
        try:
            return self.transitions[(mode, surface)]
        except KeyError:
            raise ModelError(f"model {self.name}: mode {mode} has no exit through surface {surface}; "
                             f"its exits: {', '.join(t.surface for t in self.exits(mode)) or 'none'}"
                             ) from None

    def signature(self, obj: "CycleObject") -> tuple[tuple[str, str], ...]:
        """The segment signature of a cycle object, checked against the model."""
        if obj.segments is not None:
            segs = obj.segments
        else:
            segs = []
            for mode in obj.modes:
                if mode not in self.modes:
                    raise ModelError(f"cycle {obj.name}: unknown mode {mode!r}")
                ex = self.exits(mode)
                if len(ex) != 1:
                    raise ModelError(
                        f"cycle {obj.name}: mode {mode} has {len(ex)} exits "
                        f"({', '.join(t.surface for t in ex) or 'none'}); declare the cycle by its "
                        f"segments=[(mode, exit surface), ...]")
                segs.append((mode, ex[0].surface))
            segs = tuple(segs)
        k = len(segs)
        for i, (mode, surf) in enumerate(segs):
            if mode not in self.modes:
                raise ModelError(f"cycle {obj.name}: unknown mode {mode!r} in segment {i}")
            if surf not in self.surfaces:
                raise ModelError(f"cycle {obj.name}: unknown surface {surf!r} in segment {i}")
            nxt = segs[(i + 1) % k][0]
            if self.surfaces[surf].section:
                target = mode
            else:
                target = self.transition(mode, surf).target
            if target != nxt:
                raise ModelError(f"cycle {obj.name}: segment {i} leaves {mode} through {surf} into "
                                 f"{target}, but the next segment is in mode {nxt}")
        return segs

    def add_observable(self, name: str, expr, unit: str = "") -> None:
        """A scalar quantity summarised along orbits (its max and min are recorded)."""
        self._fingerprint = None
        self._name("observable", name)
        self.observables[name] = (self._scalar(expr, f"observable {name}"), unit)

    def add_constraint(self, check: Callable[[Mapping[str, float]], str | None]) -> None:
        """A condition on the parameter values; ``check`` returns an error message or None."""
        self.constraints.append(Constraint(check))

    def add_object(self, obj: ObjectDecl) -> None:
        """Declare a solution object to follow (checked against the modes and surfaces)."""
        if not isinstance(obj, (FixedPointObject, CycleObject, GrazingObject)):
            raise ModelError(f"model {self.name}: add_object takes a FixedPointObject, CycleObject "
                             f"or GrazingObject, got {type(obj).__name__}")
        if not isinstance(obj.name, str) or not obj.name.strip():
            raise ModelError(f"model {self.name}: object names must be non-empty strings")
        if obj.name in self.objects:
            raise ModelError(f"model {self.name}: object {obj.name!r} declared twice")
        if isinstance(obj, CycleObject):
            self.signature(obj)
        elif isinstance(obj, FixedPointObject) and obj.mode not in self.modes:
            raise ModelError(f"fixed point {obj.name}: unknown mode {obj.mode!r}")
        elif isinstance(obj, GrazingObject):
            if obj.mode not in self.modes:
                raise ModelError(f"grazing orbit {obj.name}: unknown mode {obj.mode!r}")
            for s in (obj.start, obj.end, obj.limit):
                if s not in self.surfaces:
                    raise ModelError(f"grazing orbit {obj.name}: unknown surface {s!r}")
        self._fingerprint = None
        self.objects[obj.name] = obj

    # ------------------------------------------------------------------ values
    def validate(self, values: Mapping[str, float]) -> dict[str, float]:
        """Check a full or partial parameter assignment; return the full, checked one.

        Raises
        ------
        ParameterError
            Unknown name, non-finite value, value out of range, or a violated constraint.
        """
        if not isinstance(values, Mapping):
            raise ParameterError(f"parameter values of model {self.name} must be a mapping "
                                 f"name -> value, got {type(values).__name__}")
        out = dict(self.values)
        for k, v in values.items():
            if k not in self.parameters:
                raise ParameterError(
                    f"unknown parameter {k!r} for model {self.name}; "
                    f"known: {', '.join(self.parameters)}")
            out[k] = self.parameters[k].check(v)
        for c in self.constraints:
            msg = c.check(out)
            if msg:
                raise ParameterError(msg)
        return out

    def with_values(self, **values: float) -> "HybridModel":
        """A copy of the model with other base parameter values (validated)."""
        new = object.__new__(HybridModel)
        new.__dict__.update(self.__dict__)
        # own containers: declaring on the copy leaves the original as it was
        for k in ("modes", "surfaces", "transitions", "observables", "objects"):
            new.__dict__[k] = dict(self.__dict__[k])
        new.constraints = list(self.constraints)
        new.values = self.validate(values)
        return new

    def pvec(self, values: Mapping[str, float]) -> np.ndarray:
        return np.array([values[n] for n in self.parameters], dtype=float)

    def pdict(self, vec: Sequence[float]) -> dict[str, float]:
        return {n: float(v) for n, v in zip(self.parameters, vec)}

    def index(self, name: str) -> int:
        try:
            return list(self.parameters).index(name)
        except ValueError:
            raise ParameterError(
                f"unknown parameter {name!r} for model {self.name}; "
                f"known: {', '.join(self.parameters)}") from None

    # ------------------------------------------------------------------ identity
    def fingerprint(self) -> str:
        """A hash of the symbolic content: changes whenever the model's equations do
        (computed once; the declaration methods reset it)."""
        if self.__dict__.get("_fingerprint"):
            return self._fingerprint
        h = hashlib.sha256()
        h.update(f"{self.name}|{self.variant}|{self.state_names}|{list(self.parameters)}".encode())
        for m in self.modes.values():
            h.update(f"mode {m.name} {m.field} {m.holds}".encode())
        for s in self.surfaces.values():
            h.update(f"surface {s.name} {s.guard} {s.direction} {s.tangency_label} {s.where} "
                     f"{s.section}".encode())
        for t in self.transitions.values():
            h.update(f"tr {t.source} {t.surface} {t.target} {t.reset}".encode())
        for k, (e, _) in self.observables.items():
            h.update(f"obs {k} {e}".encode())
        for o in self.objects.values():          # declarations, without their guess functions
            fields = {f.name: getattr(o, f.name) for f in dataclasses.fields(o) if f.name != "guess"}
            h.update(f"object {type(o).__name__} {sorted(fields.items())}".encode())
        self._fingerprint = h.hexdigest()[:16]
        return self._fingerprint

    def vector_field(self, mode: str) -> ca.Function:
        """``f(x, p)`` of a mode as a CasADi function."""
        return ca.Function(f"f_{mode}", [self.x, self._psym], [self.modes[mode].field])

    def __repr__(self) -> str:
        v = f", variant={self.variant!r}" if self.variant else ""
        return f"HybridModel({self.name!r}{v}, modes={list(self.modes)}, objects={list(self.objects)})"
