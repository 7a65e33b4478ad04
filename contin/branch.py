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
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from .errors import FileFormatError

FORMAT = "contin-branch"
META = ["model", "variant", "object", "kind", "free", "stop_reason", "meta", "special"]
VERSION = 1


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

    @property
    def value(self) -> float:
        """Value of the branch's primary free parameter at the point."""
        return self.parameters[self.free[0]] if self.free else math.nan

    @property
    def period(self) -> float:
        """Period (s) of the orbit at the point (NaN for equilibria)."""
        return self.summary.get("period", math.nan)

    @property
    def slip_time(self) -> float:
        """Duration of the first segment (s)."""
        keys = [k for k in self.summary if k.startswith("time:")]
        return self.summary[keys[0]] if keys else math.nan


def atomic_write(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder and a rename."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent or ".")
    try:
        with os.fdopen(fd, "w", newline="") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def _enc(v: float) -> Any:
    v = float(v)
    return v if math.isfinite(v) else repr(v)


def _dec(v: Any) -> float:
    return float(v)


class Branch:
    """A branch of one object in one or more free parameters.

    Use :meth:`values` for parameter values, :meth:`summary` for summaries,
    :meth:`special_points` for labelled points, :meth:`orbit` for a point's orbit.
    """

    def __init__(self, *, model: str, variant: str, object: str, kind: str, free: list[str],
                 parameter_names: list[str], unknown_names: list[str], P: np.ndarray,
                 U: np.ndarray, summaries: dict[str, np.ndarray], stable: np.ndarray,
                 multipliers: np.ndarray, newton_iterations: np.ndarray, labels: list[str],
                 special: list[SpecialPoint], stop_reason: str, problem=None,
                 meta: dict[str, Any] | None = None) -> None:
        self.model = model
        self.variant = variant
        self.object = object
        self.kind = kind
        self.free = list(free)
        self.parameter_names = list(parameter_names)
        self.unknown_names = list(unknown_names)
        self.P = np.asarray(P, float).reshape(-1, len(parameter_names))
        self.U = np.asarray(U, float).reshape(len(self.P), -1)
        self.summaries = {k: np.asarray(v, float) for k, v in summaries.items()}
        self.stable = np.asarray(stable, bool)
        self.multipliers = np.asarray(multipliers, complex).reshape(len(self.P), -1)
        self.newton_iterations = np.asarray(newton_iterations, int)
        self.labels = list(labels)
        self.special = list(special)
        self.stop_reason = stop_reason
        self._problem = problem
        #: free-form facts about the branch (JSON-serialisable), e.g. on which side of a
        #: fold curve the object exists: ``meta["exists_side"]``
        self.meta: dict[str, Any] = dict(meta or {})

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
        return self.stop_reason.startswith("interrupted") or "; high end: interrupted" in self.stop_reason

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

    def _special(self, i: int, label: str, kind: str, message: str, monitor: str) -> SpecialPoint:
        k = self.parameter_names.index(self.free[0])
        side = int(np.sign(self.P[0, k] - self.P[i, k])) if i == len(self) - 1 and i > 0 else 0
        return SpecialPoint(label, kind, i, self.parameters_at(i), self.point_summary(i), message,
                            self.object, list(self.free), monitor, self.U[i].copy(), side)

    def parameters_at(self, i: int) -> dict[str, float]:
        return {n: float(v) for n, v in zip(self.parameter_names, self.P[i])}

    def point_summary(self, i: int) -> dict[str, float]:
        return {k: float(v[i]) for k, v in self.summaries.items()}

    def orbit(self, i: int, model=None, integration=None) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """The orbit of point ``i``: per segment ``(mode, t, X)`` with ``X`` of shape
        (n_states, samples) and ``t`` the time from the orbit's start (s).

        A loaded branch needs the ``model`` it was computed with.
        """
        prob = self._problem
        if prob is None or integration is not None:
            if model is None:
                raise ValueError("this branch was loaded from a file: pass model= to rebuild orbits")
            from .continuation import problem as make_problem
            check_model(self, model)
            prob = make_problem(model, self.object, integration)
        X, t, *_ = prob.batch_pointdata(self.U[i:i + 1], self.P[i:i + 1])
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
                                "message": s.message, "monitor": s.monitor} for s in self.special],
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Branch":
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            raise FileFormatError("not a contin branch file (missing format: contin-branch)")
        if d.get("version") != VERSION:
            raise FileFormatError(f"branch file version {d.get('version')!r} is not supported "
                                  f"(this contin reads version {VERSION})")
        try:
            pts = d["points"]
            dec = lambda rows: np.array([[_dec(v) for v in r] for r in rows], float)
            P = dec(pts["parameters"])
            n = len(P)
            U = dec(pts["unknowns"]).reshape(n, -1)
            mu = dec(pts["multipliers_re"]).reshape(n, -1) + 1j * dec(pts["multipliers_im"]).reshape(n, -1)
            summaries = {k: np.array([_dec(v) for v in a]) for k, a in d["summaries"].items()}
            b = cls(model=d["model"], variant=d["variant"], object=d["object"], kind=d["kind"],
                    free=d["free"], parameter_names=d["parameter_names"],
                    unknown_names=d["unknown_names"], P=P, U=U, summaries=summaries,
                    stable=pts["stable"], multipliers=mu, newton_iterations=pts["newton_iterations"],
                    labels=pts["label"], special=[], stop_reason=d["stop_reason"],
                    meta=d.get("meta", {}))
            for s in d["special_points"]:
                i = int(s["index"])
                b.special.append(b._special(i, s["label"], s["kind"], s["message"],
                                            s.get("monitor", "")))
        except (KeyError, TypeError, ValueError, IndexError) as e:
            raise FileFormatError(f"branch file is incomplete or corrupt ({type(e).__name__}: {e})") from None
        if any(len(a) != n for a in summaries.values()) or len(b.stable) != n or len(b.labels) != n:
            raise FileFormatError("branch file is inconsistent: columns of different lengths")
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
                  + [f"u:{n}" for n in self.unknown_names] + mcols + META)
        special = {s.index: s for s in self.special}
        rows = []
        for i in range(len(self)):
            sp = special.get(i)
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
                      "special": f"{sp.kind}|{sp.monitor}|{sp.message}" if sp else ""})
            rows.append(r)
        return header, rows

    def to_csv(self) -> str:
        return branches_to_csv([self])

    @classmethod
    def _from_rows(cls, head: list[str], body: list[dict[str, str]]) -> "Branch":
        r0 = body[0]
        free = r0["free"].split()
        present = [h for h in head if all(r.get(h, "") != "" for r in body)]
        pnames = [h for h in present[: head.index("stable")] if not h.startswith("s:")]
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
            if r["special"]:
                kind, monitor, msg = r["special"].split("|", 2)
                b.special.append(b._special(i, r["label"], kind, msg, monitor))
        return b

    @classmethod
    def from_csv(cls, text: str) -> list["Branch"]:
        """All branches in a CSV written by :func:`branches_to_csv`."""
        rows = list(csv.reader(io.StringIO(text)))
        if len(rows) < 2:
            raise FileFormatError("branch CSV has no data rows")
        head, body = rows[0], rows[1:]
        if not set(META) <= set(head):
            raise FileFormatError(f"not a contin branch CSV (missing columns "
                                  f"{', '.join(sorted(set(META) - set(head)))})")
        if any(len(r) != len(head) for r in body):
            raise FileFormatError("branch CSV is truncated or corrupt (rows of different lengths)")
        dicts = [dict(zip(head, r)) for r in body]
        groups: list[list[dict[str, str]]] = []
        for r in dicts:
            if r["stop_reason"] or not groups:
                groups.append([])
            groups[-1].append(r)
        try:
            return [cls._from_rows(head, g) for g in groups]
        except (KeyError, ValueError, IndexError) as e:
            raise FileFormatError(f"branch CSV is corrupt ({type(e).__name__}: {e})") from None

    def save(self, path: str | os.PathLike) -> None:
        """Write to ``path`` (``.json`` or ``.csv``), atomically."""
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix == ".json":
            text = json.dumps(self.to_dict(), indent=1) + "\n"
        elif suffix == ".csv":
            text = self.to_csv()
        else:
            raise FileFormatError(f"unknown branch file type {path.suffix!r} for {path}: use .json or .csv")
        atomic_write(path, text)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Branch":
        """Read a branch written by :meth:`save`."""
        path = Path(path)
        try:
            text = path.read_text()
        except OSError as e:
            raise FileFormatError(f"cannot read branch file {path}: {e.strerror or e}") from None
        suffix = path.suffix.lower()
        if suffix == ".json":
            try:
                d = json.loads(text)
            except json.JSONDecodeError as e:
                raise FileFormatError(f"branch file {path} is not valid JSON ({e.msg} at line {e.lineno})") from None
            return cls.from_dict(d)
        if suffix == ".csv":
            return cls.from_csv(text)[0]
        raise FileFormatError(f"unknown branch file type {path.suffix!r} for {path}: use .json or .csv")


def branches_to_csv(branches: list[Branch]) -> str:
    """Several branches in one CSV: the union of their columns, blank where a column
    does not apply; each branch's first row carries its stop reason."""
    header: list[str] = []
    allrows: list[dict[str, str]] = []
    for b in branches:
        h, rows = b.csv_columns()
        header += [c for c in h if c not in header]
        for r in rows:
            if not r["stop_reason"] and r is rows[0]:
                r["stop_reason"] = "-"
        allrows += rows
    # identity columns last, whatever the union order
    header = [c for c in header if c not in META] + META
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in allrows:
        w.writerow([r.get(c, "") for c in header])
    return buf.getvalue()


def load_branches(path: str | os.PathLike) -> list[Branch]:
    """All branches in a file written by :func:`save_branches` or :meth:`Branch.save`."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise FileFormatError(f"cannot read branch file {path}: {e.strerror or e}") from None
    if path.suffix.lower() == ".csv":
        return Branch.from_csv(text)
    if path.suffix.lower() == ".json":
        try:
            d = json.loads(text)
        except json.JSONDecodeError as e:
            raise FileFormatError(f"branch file {path} is not valid JSON ({e.msg} at line {e.lineno})") from None
        if isinstance(d, dict) and d.get("format") == FORMAT + "s":
            return [Branch.from_dict(b) for b in d.get("branches", [])]
        return [Branch.from_dict(d)]
    raise FileFormatError(f"unknown branch file type {path.suffix!r} for {path}: use .json or .csv")


def save_branches(branches: list[Branch], path: str | os.PathLike) -> None:
    """Write several branches to one file (JSON: a list; CSV: stacked rows), atomically."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".json":
        text = json.dumps({"format": FORMAT + "s", "version": VERSION,
                           "branches": [b.to_dict() for b in branches]}, indent=1) + "\n"
    elif suffix == ".csv":
        text = branches_to_csv(branches)
    else:
        raise FileFormatError(f"unknown branch file type {path.suffix!r} for {path}: use .json or .csv")
    atomic_write(path, text)


def check_model(branch: Branch, model) -> None:
    """Refuse to rebuild a branch with a model other than the one that computed it."""
    if branch.model != model.name or branch.variant != model.variant:
        raise FileFormatError(
            f"branch was computed with model {branch.model} ({branch.variant or 'default'}), "
            f"not {model.name} ({model.variant or 'default'})")
