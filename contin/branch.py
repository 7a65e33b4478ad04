"""The result type: a branch of solutions, its special points, and its files.

A :class:`Branch` holds, for every point, all parameter values, the
problem's unknowns (enough to rebuild the orbit), orbit summaries,
stability, and the special points with labels; and why it ended.  It
saves to and loads from JSON and CSV; floats are written with ``repr`` so a
round trip is exact.
"""
from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
import re
import tempfile
from pathlib import Path
from typing import Any, Callable

import numpy as np

from . import special as _special
from .errors import FileFormatError, ModelError

FORMAT = "contin-branch"
#: the format of a file of several branches; files written before 0.2 say "contin-branchs"
MULTI_FORMAT = "contin-branches"
MULTI_FORMATS = (MULTI_FORMAT, "contin-branchs")
META = ["model", "variant", "object", "kind", "free", "stop_reason", "meta", "special"]
#: CSV columns after META: on each branch's first row its number of rows, on the file's
#: first row the number of branches (a file cut at the end of a line is then detected)
COUNTS = ["rows", "branches"]
VERSION = 1
#: CSV column of a special point's data (JSON; absent from files written before it)
DATA = "special_data"
#: CSV cells of a row with several special points: ``special`` is a JSON array of
#: ``{"label", "kind", "monitor", "message"}`` objects (a single point's cell,
#: ``kind|monitor|message``, never starts with it: kinds are contin's words) and
#: ``special_data`` the JSON array of their data, in the same order
MANY = "["


@dataclasses.dataclass
class SpecialPoint:
    """A labelled point of a branch.

    Attributes
    ----------
    label : str
        ``"fold"``, ``"end"``, ... (the model names surface tangencies).
    kind : str
        ``"non-smooth"``, ``"smooth"``, ``"existence"``, ``"bound"``.
    index : int
        Row of the point in its branch.
    parameters : dict
        All parameter values at the point.
    summary : dict
        The point's summaries (period, segment times, observable extrema).
    message : str
        What happened there.
    object : str
        The branch's object (``"stick-slip"``, ...).
    free : list of str
        The branch's free parameters, primary first.
    monitor : str
        The test function that vanishes there (empty for bounds).
    u : ndarray
        The problem's unknowns at the point (segment start states and times).
    side : int
        For a point that ends its branch: on which side of it, in the primary
        parameter, the object exists (-1 below, +1 above, 0 unknown).
    data : dict
        Classification data (Lyapunov coefficient, multipliers, ...).
    passed : tuple of SpecialPoint
        For a point returned by :func:`contin.continuation.locate`: the other special
        points its branch met on the way from the start to it, in order (a smooth fold
        of the cycles, a segment vanishing, ... between the base value and the point
        asked for).  Not stored in branch files.
    """

    label: str
    kind: str
    index: int
    parameters: dict[str, float]
    summary: dict[str, float]
    message: str
    object: str = ""
    free: list[str] = dataclasses.field(default_factory=list)
    monitor: str = ""
    u: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    side: int = 0
    data: dict[str, Any] = dataclasses.field(default_factory=dict)
    passed: tuple["SpecialPoint", ...] = ()

    @property
    def value(self) -> float:
        """Value of the branch's primary free parameter at the point."""
        return self.parameters[self.free[0]] if self.free else math.nan

    @property
    def period(self) -> float:
        """Period (s) of the orbit at the point (NaN for equilibria)."""
        return self.summary.get("period", math.nan)

    @property
    def segment_times(self) -> dict[str, float]:
        """Duration (s) of each segment of the orbit, by segment label (the mode's name,
        or ``mode.k`` for a mode that appears several times)."""
        return {k[5:]: v for k, v in self.summary.items() if k.startswith("time:")}

    @property
    def slip_time(self) -> float:
        """Duration (s) of the segment labelled ``slip`` (the drill-string's slip phase);
        NaN for orbits without one (see :attr:`segment_times`)."""
        return self.summary.get("time:slip", math.nan)


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder and a rename.

    Whatever goes wrong (an error, Ctrl-C), ``path`` is either the complete new file or
    untouched, and no temporary file is left behind.  The new file gets the mode of the
    file it replaces, or the one ``open()`` would give it (``0o666`` less the umask).

    Raises
    ------
    OSError
        The folder does not exist or is not writable, the disk is full, ...; the
        exception names ``path`` (not the temporary file).
    """
    path = Path(path)
    try:
        mode = path.stat().st_mode & 0o7777 if path.is_file() else 0o666 & ~_umask()
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent or ".")
    except OSError as e:
        raise type(e)(e.errno, e.strerror, str(path)) from None
    try:
        with os.fdopen(fd, "w", newline="", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException as e:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(e, OSError) and e.errno is not None and e.filename != str(path):
            raise type(e)(e.errno, e.strerror, str(path)) from None
        raise


def _enc(v: float) -> Any:
    v = float(v)
    return v if math.isfinite(v) else repr(v)


def _rows(a: np.ndarray, n: int) -> np.ndarray:
    """``a`` as ``n`` rows (also for ``n = 0``, where ``reshape(0, -1)`` is ambiguous)."""
    if a.ndim == 2 and a.shape[0] == n:
        return a
    return a.reshape(n, -1) if n else a.reshape(0, 0)


def _dec(v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, str)):
        raise FileFormatError(f"branch file is corrupt: {v!r} is not a number")
    try:
        return float(v)
    except ValueError:
        raise FileFormatError(f"branch file is corrupt: {v!r} is not a number") from None


def _data(value: Any) -> dict | None:
    """A special point's data as read from a file (None where the file has none)."""
    if value is None:
        return None
    _expect(isinstance(value, dict), f"special point data must be an object, got {value!r}")
    try:
        return _special.decode(value)
    except (ValueError, TypeError, KeyError) as e:
        raise FileFormatError(f"branch file is corrupt: special point data ({e})") from None


def _expect(ok: bool, message: str) -> None:
    if not ok:
        raise FileFormatError(f"branch file is inconsistent: {message}")


def _matrix(rows: Any, n: int, width: int, what: str) -> np.ndarray:
    """``n`` rows of ``width`` numbers as an array (n, width)."""
    _expect(isinstance(rows, list) and len(rows) == n
            and all(isinstance(r, list) and len(r) == width for r in rows),
            f"{what} must be {n} rows of {width} numbers")
    return np.array([[_dec(v) for v in r] for r in rows], float).reshape(n, width)


def _column(values: Any, n: int, what: str, types: tuple) -> list:
    _expect(isinstance(values, list) and len(values) == n,
            f"{what} must have {n} entries (one per point)")
    ok = all(isinstance(v, types) and (bool in types or not isinstance(v, bool)) for v in values)
    _expect(ok, f"{what} has entries of the wrong type (expected {types[0].__name__})")
    return values


class Branch:
    """A branch of one object in one or more free parameters.

    Use :meth:`values` for parameter values, :meth:`summary` for summaries,
    :meth:`special_points` for labelled points, :meth:`orbit` for a point's orbit.
    """

    def __init__(self, *, model: str, variant: str, object: str, kind: str, free: list[str],
                 parameter_names: list[str], unknown_names: list[str], P: np.ndarray,
                 U: np.ndarray, summaries: dict[str, np.ndarray] | None,
                 stable: np.ndarray | None, multipliers: np.ndarray | None,
                 newton_iterations: np.ndarray, labels: list[str],
                 special: list[SpecialPoint], stop_reason: str, problem=None,
                 meta: dict[str, Any] | None = None,
                 pointdata: Callable[[Any], tuple] | None = None) -> None:
        self.model = model
        self.variant = variant
        self.object = object
        self.kind = kind
        self.free = list(free)
        self.parameter_names = list(parameter_names)
        self.unknown_names = list(unknown_names)
        self.P = np.asarray(P, float).reshape(-1, len(parameter_names))
        self.U = _rows(np.asarray(U, float), len(self.P))
        # the summaries, stability and multipliers of every point: given, or computed on
        # first use by ``pointdata(rows, stability=True)`` -> (summaries, stable,
        # multipliers) of those rows (all rows for None; without stability, the summaries
        # alone), so that a caller who reads only the special points (locate) does not pay
        # for the point data of the whole branch
        self._pointdata = pointdata
        self._summaries: dict[str, np.ndarray] | None = None
        self._stable: np.ndarray | None = None
        self._multipliers: np.ndarray | None = None
        if pointdata is None:
            self._set_pointdata(summaries, stable, multipliers)
        self.newton_iterations = np.asarray(newton_iterations, int)
        self.labels = list(labels)
        self.special = list(special)
        self.stop_reason = stop_reason
        self._problem = problem
        #: free-form facts about the branch (JSON-serialisable), e.g. on which side of a
        #: fold curve the object exists: ``meta["exists_side"]``
        self.meta: dict[str, Any] = dict(meta or {})

    # ------------------------------------------------------------------ point data
    def _set_pointdata(self, summaries, stable, multipliers) -> None:
        self._summaries = {k: np.asarray(v, float) for k, v in summaries.items()}
        self._stable = np.asarray(stable, bool)
        self._multipliers = _rows(np.asarray(multipliers, complex), len(self.P))

    def _materialise(self) -> None:
        """Compute the point data of every point now (where it was left for first use)."""
        fn = self._pointdata
        if fn is not None:
            self._set_pointdata(*fn(None))
            self._pointdata = None

    @property
    def summaries(self) -> dict[str, np.ndarray]:
        """Every summary at every point, by name (see :meth:`summary`)."""
        self._materialise()
        return self._summaries

    @summaries.setter
    def summaries(self, value: dict[str, np.ndarray]) -> None:
        self._materialise()
        self._summaries = value

    @property
    def stable(self) -> np.ndarray:
        """Stability of every point (bool)."""
        self._materialise()
        return self._stable

    @stable.setter
    def stable(self, value: np.ndarray) -> None:
        self._materialise()
        self._stable = value

    @property
    def multipliers(self) -> np.ndarray:
        """Floquet multipliers (cycles) or eigenvalues (equilibria), one row per point."""
        self._materialise()
        return self._multipliers

    @multipliers.setter
    def multipliers(self, value: np.ndarray) -> None:
        self._materialise()
        self._multipliers = value

    # ------------------------------------------------------------------ access
    def __len__(self) -> int:
        return len(self.P)

    def __repr__(self) -> str:
        sp = ", ".join(f"{s.label}@{s.parameters[self.free[0]]:.10g}" for s in self.special)
        return (f"Branch({self.object!r} in {'/'.join(self.free)}, {len(self)} points, "
                f"special=[{sp}], stop={self.stop_reason!r})")

    @property
    def interrupted(self) -> bool:
        """True if Ctrl-C ended the branch (it holds what was computed until then)."""
        # "interrupted at ...", or one part of a joined reason ("low end: interrupted at ...;
        # high end: ...", "towards a=1: ...; towards a=2: interrupted at ...")
        return bool(re.search(r"(?:^|; )(?:[^;:]*: )?interrupted\b", self.stop_reason))

    def values(self, name: str | None = None) -> np.ndarray:
        """Values of parameter ``name`` (default: the primary free parameter) at every point."""
        name = name or self.free[0]
        try:
            return self.P[:, self.parameter_names.index(name)]
        except ValueError:
            raise KeyError(f"unknown parameter {name!r}; known: {', '.join(self.parameter_names)}") from None

    def summary(self, name: str) -> np.ndarray:
        """A summary at every point (``bit_speed_max``, ``period``, ``time:slip``, ...)."""
        try:
            return self.summaries[name]
        except KeyError:
            raise KeyError(f"unknown summary {name!r}; known: {', '.join(self.summaries)}") from None

    def special_points(self, label: str | None = None) -> list[SpecialPoint]:
        """Special points, all or those with ``label``."""
        return [s for s in self.special if label is None or s.label == label]

    def _special(self, i: int, label: str, kind: str, message: str, monitor: str,
                 data: dict | None = None, located: bool = True,
                 guess: tuple | None = None) -> SpecialPoint:
        """The special point at row ``i``; ``data`` as read from a file, else computed
        from the branch's problem (a ``"label"``, ``"kind"`` or ``"message"`` entry of
        the computed data renames the point)."""
        k = self.parameter_names.index(self.free[0])
        side = 0
        if len(self) > 1 and i in (0, len(self) - 1):      # an end: the object lies inwards
            j = 1 if i == 0 else i - 1
            side = int(np.sign(self.P[j, k] - self.P[i, k]))
        if data is None:
            data = self._special_data(i, monitor, located, guess)
            label = data.pop("label", label)
            kind = data.pop("kind", kind)
            message = data.pop("message", message)
            self.labels[i] = label
        return SpecialPoint(label, kind, i, self.parameters_at(i), self.point_summary(i), message,
                            self.object, list(self.free), monitor, self.U[i].copy(), side, dict(data))

    def _special_data(self, i: int, monitor: str, located: bool = True,
                      guess: tuple | None = None) -> dict:
        """Facts about the point at row ``i`` from its problem: e.g. a Hopf point's Lyapunov
        coefficient, a cycle's critical multiplier and its eigenvector; the zero-amplitude
        end of a smooth cycle branch is a Hopf point (see :mod:`contin.special`)."""
        from . import special
        prob = self._problem
        if prob is None or not monitor:
            return {}
        p = prob.model.pvec(self.parameters_at(i))
        if hasattr(prob, "special_data"):
            data = dict(prob.special_data(monitor, self.U[i], p, self.free))
        elif prob.kind == "cycle":
            data = special.cycle_data(prob, monitor, self.U[i], p)
        else:
            data = {}
        if prob.kind == "cycle" and monitor.startswith("transversality[") and "label" not in data:
            # an unlocated tangency is reported at the last point before it: a cycle
            # shrinking onto a Hopf point is recognised there too (and refined)
            if located:
                hopf = special.hopf_end(prob, self.U[i], p, self.free)
            elif guess is not None:
                # the interpolated unknowns between the last point and the step's end (where
                # the cycle collapsed) as the start of the Hopf point's refinement
                hopf = special.hopf_end(prob, guess[0], guess[1], self.free, loose=True)
            else:
                hopf = None
            if hopf is not None:
                row = hopf.pop("_row", None)
                if row is not None:
                    self._hopf_row(i, *row)
                elif not located and len(self.free) == 1:
                    return data             # not refined: stays the unlocated tangency
                # (on a curve the caller refines it: contin.curves._bautin_end)
                data.update(hopf)
                data["located"] = True
        return data

    def _hopf_row(self, i: int, u: np.ndarray, p: np.ndarray) -> None:
        """Row ``i`` replaced by the zero-amplitude cycle at a Hopf point: unknowns ``u``
        (the equilibrium and ``T = 2 pi / omega``), parameters ``p`` (the model's order);
        its summaries, multipliers (``exp(lambda T)``) and stability from them."""
        from . import special
        from .problems.base import observables_function
        prob = self._problem
        model = prob.model
        names = list(model.parameters)
        self.P[i] = [p[names.index(n)] for n in self.parameter_names]
        self.U[i] = u
        n = len(model.state_names)
        x, T = u[:n], float(sum(u[j] for j in prob.segment_time_index))
        for key, v in prob.scalars(u).items():
            if key in self.summaries:
                self.summaries[key][i] = v
        if prob.observable_names:
            g = np.array(observables_function(model, prob.segment_modes[0])(x, p)[0], float).ravel()
            for name, v in zip(prob.observable_names, g):
                for end in ("max", "min", "start"):
                    if f"{name}_{end}" in self.summaries:
                        self.summaries[f"{name}_{end}"][i] = v
        mu = np.exp(np.linalg.eigvals(special._jacobian(prob, x, p)) * T)
        t = int(np.argmin(np.abs(mu - 1.0)))
        rest = np.delete(mu, t)
        rest = rest[np.argsort(-np.abs(rest))]
        row = np.concatenate([[mu[t]], rest])
        if self.multipliers.shape[1] == len(row):
            self.multipliers[i] = row
        self.stable[i] = False           # a multiplier pair on the unit circle

    def parameters_at(self, i: int) -> dict[str, float]:
        return {n: float(v) for n, v in zip(self.parameter_names, self.P[i])}

    def point_summary(self, i: int) -> dict[str, float]:
        if self._pointdata is not None:
            # one point's summaries (the same numbers as the whole branch's, computed alone,
            # without the stability the flows' derivatives would cost)
            summaries = self._pointdata([i], False)[0]
            return {k: float(v[0]) for k, v in summaries.items()}
        return {k: float(v[i]) for k, v in self.summaries.items()}

    def plot(self, y: str | None = None, ax=None, **style):
        """Draw the branch with matplotlib and return the axes.

        A one-parameter branch is drawn as summary ``y`` (default: the first
        ``*_max`` summary, e.g. ``bit_speed_max``) against its parameter, solid where
        stable and dashed where unstable; a curve in two parameters (a fold curve)
        as its second free parameter against the first.  Special points are marked
        and labelled.  ``style`` goes to ``ax.plot``.
        """
        import matplotlib.pyplot as plt

        if ax is None:
            ax = plt.gca()
        x = self.values(self.free[0])
        if len(self.free) > 1 and y is None:
            yv, ylabel = self.values(self.free[1]), self.free[1]
        else:
            if y is None:
                y = next((k for k in self.summaries if k.endswith("_max")), next(iter(self.summaries)))
            yv, ylabel = (self.values(y), y) if y in self.parameter_names else (self.summary(y), y)
        line = None
        runs = np.split(np.arange(len(self)), np.nonzero(np.diff(self.stable.astype(int)))[0] + 1)
        for run in runs:
            if not len(run):
                continue
            idx = np.arange(max(run[0] - 1, 0), run[-1] + 1)    # overlap so the line is joined
            kw = dict(style)
            kw.setdefault("linestyle", "-" if self.stable[run[0]] else "--")
            if line is not None:
                kw.setdefault("color", line.get_color())
            else:
                kw.setdefault("label", f"{self.object} ({self.variant})" if self.variant else self.object)
            (line,) = ax.plot(x[idx], yv[idx], **kw)
        for sp in self.special:
            ax.plot(x[sp.index], yv[sp.index], "o", mfc="white", color=line.get_color() if line else None)
            ax.annotate(sp.label, (x[sp.index], yv[sp.index]), textcoords="offset points", xytext=(4, 4))
        ax.set_xlabel(self.free[0])
        ax.set_ylabel(ylabel)
        return ax

    def _stored_plan(self, integration) -> tuple | None:
        """The integration plan the branch was computed with (``meta["plan"]``, e.g.
        ``["24e", "12e"]``: steps and scheme per segment), unless the caller gives other
        integration options."""
        from .flow import SegmentPlan
        raw = self.meta.get("plan")
        if raw is None or integration is not None:
            return None
        try:
            if isinstance(raw, str):
                raise TypeError
            plan = tuple(SegmentPlan.parse(s) for s in raw)
        except (TypeError, ValueError):
            raise FileFormatError(f"branch meta plan must be a list like ['24e', '12s', "
                                  f"'3s:16,40,16'], got {raw!r}") from None
        return plan

    def orbit(self, i: int, model=None, integration=None) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """The orbit of point ``i``: per segment ``(mode, t, X)`` with ``X`` of shape
        (n_states, samples) and ``t`` the time from the orbit's start (s).

        A loaded branch needs the ``model`` it was computed with.
        """
        n = len(self)
        if isinstance(i, (bool, np.bool_)) or not isinstance(i, (int, np.integer)):
            raise TypeError(f"orbit: point index must be an integer, got {i!r}")
        if not -n <= i < n:
            raise IndexError(f"orbit: point {i} does not exist (the branch has {n} points)")
        i = int(i) % n
        if model is not None:
            check_model(self, model, points=[i])
        prob = self._problem
        if prob is None or integration is not None or (model is not None and prob.model is not model):
            if model is None:
                raise ModelError("this branch was loaded from a file: pass model= to rebuild orbits")
            from .problems.registry import problem as make_problem
            prob = make_problem(model, self.object, integration, self._stored_plan(integration))
            if list(prob.unknown_names) != self.unknown_names:
                raise FileFormatError(
                    f"branch has unknowns {', '.join(self.unknown_names)}, object {self.object} of "
                    f"model {model.name} has {', '.join(prob.unknown_names)}: another version of the model")
        # the problem takes the parameters in the model's order (a CSV stores the free ones first)
        order = [self.parameter_names.index(n) for n in prob.model.parameters]
        from .compiled import LOCK      # compiled functions evaluate into shared buffers
        with LOCK:
            check_solution(self, i, prob)
            X, t, *_ = prob.batch_pointdata(self.U[i:i + 1], self.P[i:i + 1][:, order])
        out = []
        c = 0
        t0 = 0.0
        for mode, k in zip(prob.segment_modes, prob.segment_samples):
            out.append((mode, t0 + t[0, c:c + k], X[:, c:c + k]))
            t0 += float(t[0, c + k - 1])
            c += k
        return out

    # ------------------------------------------------------------------ files
    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT, "version": VERSION, "model": self.model, "variant": self.variant,
            "object": self.object, "kind": self.kind, "free": self.free,
            "parameter_names": self.parameter_names, "unknown_names": self.unknown_names,
            "stop_reason": self.stop_reason, "meta": self.meta,
            "points": {
                "parameters": [[_enc(v) for v in row] for row in self.P],
                "unknowns": [[_enc(v) for v in row] for row in self.U],
                "stable": [bool(s) for s in self.stable],
                "multipliers_re": [[_enc(v) for v in row.real] for row in self.multipliers],
                "multipliers_im": [[_enc(v) for v in row.imag] for row in self.multipliers],
                "newton_iterations": [int(k) for k in self.newton_iterations],
                "label": self.labels,
            },
            "summaries": {k: [_enc(v) for v in a] for k, a in self.summaries.items()},
            "special_points": [{"label": s.label, "kind": s.kind, "index": s.index,
                                "message": s.message, "monitor": s.monitor,
                                "data": _special.encode(s.data)} for s in self.special],
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Branch":
        """The branch of a :meth:`to_dict` dictionary, checked for completeness and consistency.

        Raises
        ------
        FileFormatError
            Not a branch dictionary, another version, or incomplete or inconsistent content
            (the message names the field).
        """
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            if isinstance(d, dict) and d.get("format") in MULTI_FORMATS:
                raise FileFormatError(f"this file holds several branches (format {d['format']}): "
                                      f"read it with contin.load_branches")
            raise FileFormatError("not a contin branch file (missing format: contin-branch)")
        if d.get("version") != VERSION:
            raise FileFormatError(f"branch file version {d.get('version')!r} is not supported "
                                  f"(this contin reads version {VERSION})")
        try:
            names = {}
            for key in ("model", "variant", "object", "kind", "stop_reason"):
                _expect(isinstance(d[key], str), f"{key} must be a string, got {d[key]!r}")
            for key in ("free", "parameter_names", "unknown_names"):
                v = d[key]
                _expect(isinstance(v, list) and all(isinstance(x, str) for x in v),
                        f"{key} must be a list of names, got {v!r}")
                names[key] = v
            pnames, free = names["parameter_names"], names["free"]
            _expect(len(set(pnames)) == len(pnames), f"parameter_names repeat a name: {pnames}")
            _expect(bool(free), "free lists no parameter")
            bad = [f for f in free if f not in pnames]
            _expect(not bad, f"free parameter(s) {', '.join(bad)} not among parameter_names "
                             f"({', '.join(pnames)})")
            pts = d["points"]
            _expect(isinstance(pts, dict), "points must be an object")
            rows = pts["parameters"]
            _expect(isinstance(rows, list), "points.parameters must be a list of rows")
            n = len(rows)
            P = _matrix(rows, n, len(pnames), "points.parameters")
            U = _matrix(pts["unknowns"], n, len(names["unknown_names"]), "points.unknowns")
            re_, im_ = pts["multipliers_re"], pts["multipliers_im"]
            width = len(re_[0]) if n and isinstance(re_, list) and isinstance(re_[0], list) else 0
            mu = (_matrix(re_, n, width, "points.multipliers_re")
                  + 1j * _matrix(im_, n, width, "points.multipliers_im"))
            for what, a in (("parameter", P), ("unknown", U)):
                bad_rows = np.flatnonzero(~np.all(np.isfinite(a), axis=1))
                if bad_rows.size:
                    _expect(False, f"non-finite {what} value at point {int(bad_rows[0])}")
            stable = _column(pts["stable"], n, "points.stable", (bool,))
            iters = _column(pts["newton_iterations"], n, "points.newton_iterations", (int,))
            labels = _column(pts["label"], n, "points.label", (str,))
            summ = d["summaries"]
            _expect(isinstance(summ, dict), "summaries must be an object")
            summaries = {}
            for k, a in summ.items():
                _expect(isinstance(a, list) and len(a) == n,
                        f"summary {k!r} must have {n} values (one per point)")
                summaries[k] = np.array([_dec(v) for v in a], float)
            meta = d.get("meta", {})
            _expect(isinstance(meta, dict), "meta must be an object")
            specials = d["special_points"]
            _expect(isinstance(specials, list), "special_points must be a list")
            b = cls(model=d["model"], variant=d["variant"], object=d["object"], kind=d["kind"],
                    free=free, parameter_names=pnames, unknown_names=names["unknown_names"],
                    P=P, U=U, summaries=summaries, stable=stable, multipliers=mu,
                    newton_iterations=iters, labels=labels, special=[],
                    stop_reason=d["stop_reason"], meta=meta)
            for sp in specials:
                _expect(isinstance(sp, dict), "special_points must be a list of objects")
                i = sp["index"]
                _expect(isinstance(i, int) and not isinstance(i, bool) and 0 <= i < n,
                        f"special point index {i!r} is not a point of the branch (0..{n - 1})")
                for key in ("label", "kind", "message"):
                    _expect(isinstance(sp[key], str), f"special point {key} must be a string")
                b.special.append(b._special(i, sp["label"], sp["kind"], sp["message"],
                                            str(sp.get("monitor", "")), _data(sp.get("data"))))
        except KeyError as e:
            raise FileFormatError(f"branch file is incomplete (missing {e})") from None
        except (TypeError, ValueError, IndexError, AttributeError) as e:
            if isinstance(e, FileFormatError):
                raise
            raise FileFormatError(f"branch file is incomplete or corrupt ({type(e).__name__}: {e})") from None
        return b

    def csv_columns(self) -> tuple[list[str], list[dict[str, str]]]:
        """Header and rows: free parameters first, then the others, summaries,
        stability, label, unknowns, multipliers and the branch's identity."""
        others = [n for n in self.parameter_names if n not in self.free]
        pcols = self.free + others
        mcols = []
        for j in range(self.multipliers.shape[1]):
            mcols += [f"multiplier{j + 1}_re", f"multiplier{j + 1}_im"]
        header = (pcols + [f"s:{k}" for k in self.summaries] + ["stable", "label", "newton_iterations"]
                  + [f"u:{n}" for n in self.unknown_names] + mcols + [DATA] + META)
        special: dict[int, list[SpecialPoint]] = {}
        for s in self.special:
            special.setdefault(s.index, []).append(s)
        rows = []
        for i in range(len(self)):
            sps = special.get(i, [])
            r = {n: repr(float(self.P[i, self.parameter_names.index(n)])) for n in pcols}
            r.update({f"s:{k}": repr(float(a[i])) for k, a in self.summaries.items()})
            r.update({"stable": str(int(self.stable[i])), "label": self.labels[i],
                      "newton_iterations": str(int(self.newton_iterations[i]))})
            r.update({f"u:{n}": repr(float(v)) for n, v in zip(self.unknown_names, self.U[i])})
            for j, z in enumerate(self.multipliers[i]):
                r[f"multiplier{j + 1}_re"] = repr(float(z.real))
                r[f"multiplier{j + 1}_im"] = repr(float(z.imag))
            r.update({"model": self.model, "variant": self.variant, "object": self.object,
                      "kind": self.kind, "free": " ".join(self.free),
                      "stop_reason": self.stop_reason if i == 0 else "",
                      "meta": json.dumps(self.meta, sort_keys=True) if i == 0 else "",
                      **_special_cells(sps, self.labels[i])})
            rows.append(r)
        return header, rows

    def to_csv(self) -> str:
        return branches_to_csv([self])

    @classmethod
    def _from_rows(cls, head: list[str], body: list[dict[str, str]]) -> "Branch":
        r0 = body[0]
        free = r0["free"].split()
        present = [h for h in head if all(r.get(h, "") != "" for r in body)]
        keep = set(present)
        pnames = [h for h in head[: head.index("stable")] if h in keep and not h.startswith("s:")]
        snames = [h for h in present if h.startswith("s:")]
        iu = [h for h in present if h.startswith("u:")]
        nm = len([h for h in present if h.startswith("multiplier") and h.endswith("_re")])
        f = float
        P = np.array([[f(r[n]) for n in pnames] for r in body])
        U = np.array([[f(r[h]) for h in iu] for r in body]).reshape(len(body), -1)
        mu = np.array([[f(r[f"multiplier{j + 1}_re"]) + 1j * f(r[f"multiplier{j + 1}_im"])
                        for j in range(nm)] for r in body]).reshape(len(body), -1)
        b = cls(model=r0["model"], variant=r0["variant"], object=r0["object"], kind=r0["kind"],
                free=free, parameter_names=pnames, unknown_names=[h[2:] for h in iu], P=P, U=U,
                summaries={s[2:]: np.array([f(r[s]) for r in body]) for s in snames},
                stable=[r["stable"] == "1" for r in body], multipliers=mu,
                newton_iterations=[int(r["newton_iterations"]) for r in body],
                labels=[r["label"] for r in body], special=[], stop_reason=r0["stop_reason"],
                meta=json.loads(r0["meta"] or "{}"))
        for i, r in enumerate(body):
            for label, kind, monitor, msg, data in _special_entries(r, i):
                b.special.append(b._special(i, label, kind, msg, monitor, data))
        return b

    @classmethod
    def from_csv(cls, text: str) -> list["Branch"]:
        """All branches in a CSV written by :func:`branches_to_csv`."""
        try:
            rows = list(csv.reader(io.StringIO(text)))
        except csv.Error as e:
            raise FileFormatError(f"branch CSV is corrupt ({e})") from None
        if not rows or not set(META) <= set(rows[0]):
            missing = sorted(set(META) - set(rows[0] if rows else []))
            raise FileFormatError(f"not a contin branch CSV (missing columns {', '.join(missing)})")
        if len(rows) < 2:
            raise FileFormatError("branch CSV has no data rows (truncated after the header?)")
        head, body = rows[0], rows[1:]
        if any(len(r) != len(head) for r in body):
            raise FileFormatError("branch CSV is truncated or corrupt (rows of different lengths)")
        dicts = [dict(zip(head, r)) for r in body]
        groups: list[list[dict[str, str]]] = []
        if COUNTS[0] in head:
            # written with row counts: each branch's first row says how many rows it has,
            # the file's first row how many branches, so a cut at a line end is seen
            k = 0
            while k < len(dicts):
                text_n = dicts[k][COUNTS[0]]
                if not text_n.isdigit() or int(text_n) < 1:
                    raise FileFormatError(f"branch CSV is corrupt: row {k + 2} should start a branch "
                                          f"and give its number of rows, got {text_n!r}")
                n = int(text_n)
                if k + n > len(dicts):
                    raise FileFormatError(f"branch CSV is truncated: branch {len(groups) + 1} should "
                                          f"have {n} rows, the file has {len(dicts) - k}")
                groups.append(dicts[k:k + n])
                k += n
            expected = dicts[0][COUNTS[1]]
            if not expected.isdigit() or int(expected) != len(groups):
                raise FileFormatError(f"branch CSV is truncated or corrupt: it should hold "
                                      f"{expected or '?'} branches, found {len(groups)}")
        else:   # written before row counts existed
            for r in dicts:
                if r["stop_reason"] or not groups:
                    groups.append([])
                groups[-1].append(r)
        try:
            return [cls._from_rows(head, g) for g in groups]
        except (KeyError, ValueError, IndexError, TypeError) as e:
            if isinstance(e, FileFormatError):
                raise
            raise FileFormatError(f"branch CSV is corrupt ({type(e).__name__}: {e})") from None

    def save(self, path: str | os.PathLike) -> None:
        """Write to ``path`` (``.json`` or ``.csv``), atomically."""
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix == ".json":
            text = json.dumps(self.to_dict(), indent=1) + "\n"
        elif suffix == ".csv":
            _csv_writable([self], path)
            text = self.to_csv()
        else:
            raise FileFormatError(f"unknown branch file type {path.suffix!r} for {path}: use .json or .csv")
        atomic_write(path, text)

    @classmethod
    def load(cls, path: str | os.PathLike, model=None) -> "Branch":
        """Read a branch written by :meth:`save` (of a CSV holding several: the first).

        The branch is checked against its model: ``model`` if given, else the built-in
        model of its name (``contin.models``) where there is one: the name, the variant
        (convention), the parameter names, and every point's parameter values against
        the allowed ranges and the model's conditions.  The stored solution itself is
        re-evaluated (its residual) by :meth:`orbit`.

        Raises
        ------
        FileFormatError
            The file is missing or unreadable, not a branch file, truncated or corrupt,
            or inconsistent with its model (the message starts with the file's name).
        """
        path = Path(path)
        suffix, text = _read(path)
        with _naming(path):
            if suffix == ".json":
                b = cls.from_dict(_json(path, text))
            else:
                b = cls.from_csv(text)[0]
            _check_loaded(b, model)
            return b


def _read(path: Path) -> tuple[str, str]:
    """The file's type (``.json``/``.csv``) and text; FileFormatError for anything else."""
    suffix = path.suffix.lower()
    if suffix not in (".json", ".csv"):
        raise FileFormatError(f"unknown branch file type {path.suffix!r} for {path}: use .json or .csv")
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise FileFormatError(f"cannot read branch file {path}: {e.strerror or e}") from None
    except UnicodeDecodeError as e:
        raise FileFormatError(f"branch file {path} is not text (byte {e.start} is not UTF-8): "
                              f"not a contin branch file") from None
    text = text.removeprefix("\ufeff")    # a byte-order mark, as spreadsheets write one
    if not text.strip():
        raise FileFormatError(f"branch file {path} is empty")
    return suffix, text


def _json(path: Path, text: str) -> Any:
    try:
        return json.loads(text)
    except RecursionError:
        raise FileFormatError(f"branch file {path} is not a contin branch file (its JSON is "
                              f"nested too deeply)") from None
    except json.JSONDecodeError as e:
        raise FileFormatError(f"branch file {path} is not valid JSON ({e.msg} at line {e.lineno}"
                              f"{', the file may be truncated' if _cut(text, e) else ''})") from None


def _cut(text: str, e: json.JSONDecodeError) -> bool:
    """Whether a JSON error looks like a cut-off file (a branch file ends with its closing
    brace)."""
    end = text.rstrip()
    return e.pos >= len(end) or not end.endswith(("}", "]"))


class _naming:
    """Prefix the messages of FileFormatErrors raised inside with the file's name."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __enter__(self):
        return self

    def __exit__(self, typ, exc, tb):
        if isinstance(exc, FileFormatError) and str(self.path) not in str(exc):
            raise FileFormatError(f"{self.path}: {exc}") from None
        return False


def _special_cells(sps: list[SpecialPoint], row_label: str) -> dict[str, str]:
    """The ``special`` and ``special_data`` cells of a row with the special points ``sps``:
    empty, one point as ``kind|monitor|message`` (its label is the row's), or several as
    JSON arrays (see ``MANY``)."""
    if not sps:
        return {"special": "", DATA: ""}
    if len(sps) == 1 and sps[0].label == row_label and not sps[0].kind.startswith(MANY):
        sp = sps[0]
        return {"special": f"{sp.kind}|{sp.monitor}|{sp.message}",
                DATA: json.dumps(_special.encode(sp.data), sort_keys=True)}
    return {"special": json.dumps([{"label": sp.label, "kind": sp.kind, "monitor": sp.monitor,
                                    "message": sp.message} for sp in sps], sort_keys=True),
            DATA: json.dumps([_special.encode(sp.data) for sp in sps], sort_keys=True)}


def _special_entries(r: dict[str, str], i: int) -> list[tuple]:
    """``(label, kind, monitor, message, data)`` of every special point of CSV row ``r``
    (the ``i``-th of its branch), from the cells :func:`_special_cells` wrote."""
    cell, text = r["special"], r.get(DATA, "")
    if not cell:
        return []
    try:
        data = json.loads(text) if text else None
    except json.JSONDecodeError as e:
        raise FileFormatError(f"special-point data of row {i + 1} is not JSON ({e.msg})") from None
    if not cell.startswith(MANY):
        kind, monitor, msg = cell.split("|", 2)
        return [(r["label"], kind, monitor, msg, _data(data))]
    try:
        entries = json.loads(cell)
    except json.JSONDecodeError as e:
        raise FileFormatError(f"special points of row {i + 1} are not JSON ({e.msg})") from None
    _expect(isinstance(entries, list) and entries and all(isinstance(e, dict) for e in entries),
            f"special points of row {i + 1} must be a list of objects")
    if data is None:
        data = [None] * len(entries)
    _expect(isinstance(data, list) and len(data) == len(entries),
            f"special-point data of row {i + 1} must be a list of {len(entries)} objects")
    out = []
    for e, d in zip(entries, data):
        for key in ("label", "kind", "monitor", "message"):
            _expect(isinstance(e.get(key), str), f"special point {key} of row {i + 1} must be a string")
        out.append((e["label"], e["kind"], e["monitor"], e["message"], _data(d)))
    return out


def branches_to_csv(branches: list[Branch]) -> str:
    """Several branches in one CSV: the union of their columns, blank where a column
    does not apply; each branch's first row carries its stop reason."""
    branches = _branch_list(branches, "branches_to_csv")
    header: list[str] = []
    allrows: list[dict[str, str]] = []
    params: list[str] = []
    summaries: list[str] = []
    for b in branches:
        h, rows = b.csv_columns()
        # parameters before summaries before the rest, whatever the branches' models (the
        # reader takes the parameters from the columns before "stable")
        k = h.index("stable")
        params += [c for c in h[:k] if not c.startswith("s:") and c not in params]
        summaries += [c for c in h[:k] if c.startswith("s:") and c not in summaries]
        header += [c for c in h[k:] if c not in header]
        for r in rows:
            if not r["stop_reason"] and r is rows[0]:
                r["stop_reason"] = "-"
        allrows += rows
    # identity columns last, whatever the union order, then the row counts
    header = params + summaries + [c for c in header if c not in META] + META + COUNTS
    k = 0
    for b in branches:
        if len(b):
            allrows[k][COUNTS[0]] = str(len(b))
            k += len(b)
    if allrows:
        allrows[0][COUNTS[1]] = str(sum(1 for b in branches if len(b)))
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in allrows:
        w.writerow([r.get(c, "") for c in header])
    return buf.getvalue()


def load_branches(path: str | os.PathLike, model=None) -> list[Branch]:
    """All branches in a file written by :func:`save_branches` or :meth:`Branch.save`,
    each checked against its model as :meth:`Branch.load` does.

    Raises
    ------
    FileFormatError
        The file is missing or unreadable, not a branch file, truncated or corrupt
        (the message starts with the file's name).
    """
    path = Path(path)
    with _naming(path):
        out = _load_all(path)
        for k, b in enumerate(out):
            try:
                _check_loaded(b, model)
            except FileFormatError as e:
                raise FileFormatError(f"branch {k + 1} of {len(out)}: {e}" if len(out) > 1
                                      else str(e)) from None
        return out


def _load_all(path: Path) -> list[Branch]:
    suffix, text = _read(path)
    with _naming(path):
        if suffix == ".csv":
            return Branch.from_csv(text)
        d = _json(path, text)
        if isinstance(d, dict) and d.get("format") in MULTI_FORMATS:
            if d.get("version") != VERSION:
                raise FileFormatError(f"branch file version {d.get('version')!r} is not supported "
                                      f"(this contin reads version {VERSION})")
            if not isinstance(d.get("branches"), list):
                raise FileFormatError("branch file is incomplete or corrupt (branches must be a list)")
            out = []
            for k, b in enumerate(d["branches"]):
                try:
                    out.append(Branch.from_dict(b))
                except FileFormatError as e:
                    raise FileFormatError(f"branch {k + 1} of {len(d['branches'])}: {e}") from None
            return out
        return [Branch.from_dict(d)]


def branches_to_json(branches: list[Branch]) -> str:
    """Several branches as the text of a JSON file (format ``contin-branches``)."""
    branches = _branch_list(branches, "branches_to_json")
    return json.dumps({"format": MULTI_FORMAT, "version": VERSION,
                       "branches": [b.to_dict() for b in branches]}, indent=1) + "\n"


def _branch_list(branches: Any, caller: str) -> list[Branch]:
    """``branches`` as a list of Branch, or a TypeError that says what to pass."""
    if isinstance(branches, Branch):
        raise TypeError(f"{caller} takes a list of branches, got one Branch: pass [branch] "
                        f"(or use branch.save(path))")
    if isinstance(branches, dict):
        raise TypeError(f"{caller} takes a list of branches, got a dict (as follow() returns): "
                        f"pass list(branches.values())")
    if isinstance(branches, (str, bytes, os.PathLike)):
        raise TypeError(f"{caller}(branches, path): the branches come first, got "
                        f"{type(branches).__name__} {branches!r}")
    try:
        out = list(branches)
    except TypeError:
        raise TypeError(f"{caller} takes a list of branches, got {type(branches).__name__}") from None
    bad = [type(b).__name__ for b in out if not isinstance(b, Branch)]
    if bad:
        raise TypeError(f"{caller} takes a list of Branch objects, got a list holding {bad[0]}")
    return out


def save_branches(branches: list[Branch], path: str | os.PathLike) -> None:
    """Write several branches to one file (JSON: a list; CSV: stacked rows), atomically."""
    branches = _branch_list(branches, "save_branches")
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"save_branches: path must be a file name (str or Path), got "
                        f"{type(path).__name__}")
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".json":
        text = branches_to_json(branches)
    elif suffix == ".csv":
        _csv_writable(branches, path)
        text = branches_to_csv(branches)
    else:
        raise FileFormatError(f"unknown branch file type {path.suffix!r} for {path}: use .json or .csv")
    atomic_write(path, text)


def _csv_writable(branches: list[Branch], path: Path) -> None:
    """A CSV has one row per point: it cannot hold no branch, or a branch without points."""
    if not branches:
        raise FileFormatError(f"cannot write {path}: no branches (a CSV cannot hold an empty "
                              f"list; use .json)")
    for k, b in enumerate(branches):
        if not len(b):
            raise FileFormatError(f"cannot write {path}: branch {k + 1} ({b.object}) has no points "
                                  f"(a CSV cannot hold it; use .json)")


def check_model(branch: Branch, model, points=None) -> None:
    """Refuse to rebuild a branch with a model other than the one that computed it.

    ``points``: the rows whose parameter values are checked against the model's ranges
    and conditions (default: all).

    Raises
    ------
    FileFormatError
        Another model name or variant (e.g. the other sign convention), other parameters,
        no object of the branch's name, or a point outside the model's ranges or conditions.
    """
    if branch.model != model.name or branch.variant != model.variant:
        raise FileFormatError(
            f"branch was computed with model {branch.model} ({branch.variant or 'default'}), "
            f"not {model.name} ({model.variant or 'default'})")
    if sorted(branch.parameter_names) != sorted(model.parameters):
        raise FileFormatError(
            f"branch was computed with parameters {', '.join(branch.parameter_names)}, model "
            f"{model.name} has {', '.join(model.parameters)}: another version of the model")
    if branch.object not in model.objects:
        raise FileFormatError(f"branch is of object {branch.object!r}, which model {model.name} "
                              f"does not declare (known: {', '.join(model.objects)})")
    from .errors import ParameterError
    rows = range(len(branch)) if points is None else points
    for i in rows:
        try:
            model.validate(branch.parameters_at(i))
        except ParameterError as e:
            raise FileFormatError(f"point {i} of the branch is not admissible for model "
                                  f"{model.name} ({model.variant or 'default'}): {e}") from None


#: the residual a stored solution may have, relative to its size (accepted points have
#: 1e-11 or less; an edited value leaves O(1))
RESIDUAL_TOL = 1e-6


def check_solution(branch: Branch, i: int, prob) -> None:
    """Re-evaluate the residual of point ``i`` with the problem's kernel: a stored solution
    that is not one (an edited file: a changed value, variant or parameter order) is refused.

    Raises
    ------
    FileFormatError
        The residual is above :data:`RESIDUAL_TOL` times the size of the unknowns.
    """
    from .compiled import Evaluator
    model = prob.model
    order = [branch.parameter_names.index(n) for n in model.parameters]
    free = tuple(model.index(f) for f in branch.free[:1])
    u, p = branch.U[i], branch.P[i][order]
    from .system import newton_defect
    n = prob.n
    try:
        out = Evaluator(prob.kernel(free))(u, p)
    except (RuntimeError, ValueError) as e:
        raise FileFormatError(f"point {i} of the branch cannot be evaluated with model "
                              f"{model.name}: {e}") from None
    d = n + len(free)
    r, J = out[:n], out[n:n + n * d].reshape((n, d), order="F")
    # the Newton update that would correct the point (its residual alone is amplified by
    # ill-conditioning, e.g. on a long arc near a saddle)
    err = newton_defect(r, J, np.concatenate([u, p[list(free)]]))
    if not err <= RESIDUAL_TOL:
        raise FileFormatError(
            f"point {i} of the branch is not a solution of {branch.object} for model "
            f"{model.name} ({model.variant or 'default'}): its residual needs a correction of "
            f"{err:.3g} (relative; at most {RESIDUAL_TOL:g}); the file was edited or belongs to "
            f"another version of the model")


_BUILTIN_NAMES: dict[str, str] | None = None


def _builtin_for(name: str):
    """The factory of the built-in model whose models are named ``name`` (None if none)."""
    global _BUILTIN_NAMES
    from .models import BUILTIN, factory
    if _BUILTIN_NAMES is None:
        names = {}
        for cli_name in BUILTIN:
            try:
                names[factory(cli_name)().name] = cli_name
            except Exception:                 # a model that cannot be built is not used
                continue
        _BUILTIN_NAMES = names
    return factory(_BUILTIN_NAMES[name]) if name in _BUILTIN_NAMES else None


def _check_loaded(branch: Branch, model) -> None:
    """On load: the branch against ``model``, or against the built-in model of its name."""
    from .errors import ParameterError
    if model is None:
        make = _builtin_for(branch.model)
        if make is None:
            return
        try:
            model = make(convention=branch.variant) if branch.variant else make()
        except ParameterError as e:
            raise FileFormatError(f"branch names variant {branch.variant!r} of model "
                                  f"{branch.model}, which it does not have ({e})") from None
    check_model(branch, model)
