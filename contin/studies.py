"""Studies built on :func:`contin.sweep.run`: fold surfaces, uncertainty, basins.

* :func:`fold_surface` -- a fold curve (the special point continued in a second
  parameter) for every value of a third parameter, e.g. the (k2, Omega2) fold curve
  for 50 values of c1; :func:`plot_fold_surface` draws the surface.
* :func:`uncertainty` -- the special point (e.g. Omega2*) for parameter sets drawn
  from given distributions (seeded: the same seed gives the same samples and the
  same answers); quantiles, and :func:`plot_uncertainty` draws the histogram.
* :func:`basin_map` -- basins of attraction on a grid of any resolution, split into
  blocks of rows, each block one task (:mod:`contin.basins` does the simulation).

Every function takes the keyword arguments of :func:`contin.sweep.run` (``executor``,
``workers``, ``chunk_size``, ``out``, ``resume``, ``progress``) and a
:class:`contin.sweep.ModelSpec` (a model is never sent to a worker, only its name).
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping, Sequence

import numpy as np

from . import continuation
from .basins import BasinMap
from .errors import ModelError, OptionError, ParameterError
from .sweep import FoldJob, Job, ModelSpec, SweepResult, atomic_save, fold_seed, run

__all__ = ["FoldCurveJob", "fold_surface", "FoldSurface", "plot_fold_surface", "sample",
           "parse_distribution", "uncertainty", "Uncertainty", "plot_uncertainty", "BasinJob",
           "basin_map", "BasinSweep", "plot_basins", "QUANTILES"]

QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)


# =============================================================================== fold surfaces
@dataclasses.dataclass(frozen=True)
class FoldCurveJob(Job):
    """Per task (a dict of parameter values, e.g. ``{"c1": 45.0}``): the special point in
    ``param`` (located as :class:`contin.sweep.FoldJob` does, ``warm`` too), continued in
    ``curve_param`` over ``curve_bounds``.

    Result: ``{curve_param: array, param: array, "fold": value at the base
    curve_param, "points": n, "stop_reason": str, "method": ...}``.
    """

    model: ModelSpec
    param: str
    curve_param: str
    curve_bounds: tuple[float, float]
    obj: str | None = None
    label: str | None = None
    warm: bool = False

    def identity(self) -> dict:
        return {"job": "fold-curve", "model": self.model.identity(), "param": self.param,
                "curve_param": self.curve_param, "curve_bounds": list(self.curve_bounds),
                "obj": self.obj, "label": self.label, "warm": self.warm}

    def setup(self):
        from .refine import Locator
        return Locator(self.model.build(), self.param, obj=self.obj, label=self.label)

    def seed(self, tasks):
        return fold_seed(self, tasks) if self.warm else []

    def solve(self, state, task, memory):
        found = state.find(dict(task), memory if self.warm else None)
        base = {k: v for k, v in dict(task).items() if k != self.param}
        model = state.model.with_values(**base)
        curve = continuation.fold_curve(model, found.point, self.curve_param,
                                        bounds=tuple(self.curve_bounds))
        return {self.curve_param: np.asarray(curve.values(self.curve_param), float),
                self.param: np.asarray(curve.values(self.param), float),
                "fold": found.value, "points": len(curve), "stop_reason": curve.stop_reason,
                "method": found.method}


@dataclasses.dataclass
class FoldSurface:
    """Fold curves ``curves[i]`` (dicts of arrays) at ``third = values[i]``."""

    third: str
    values: np.ndarray
    param: str
    curve_param: str
    curves: list
    sweep: SweepResult

    def grid(self, n: int = 101) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(X, Y, Z)`` on a common grid of ``curve_param`` (``n`` points over the range
        the curves cover), for plotting: ``Z[i, j]`` is ``param`` on curve ``i`` at ``X[j]``,
        linear between the curve's traced points (a chord can be off the curve by its
        spacing squared times its curvature: 1e-3 on a default-step fold curve; the curve
        itself at a given ``curve_param`` is :func:`contin.regions.crossings` of the traced
        curve), NaN where curve ``i`` does not reach ``X[j]`` or is not a graph over
        ``curve_param``."""
        xs = [c[self.curve_param] for c in self.curves if c is not None and len(c[self.curve_param])]
        if not xs:
            raise OptionError("fold surface: no curve was computed")
        lo = min(float(np.min(x)) for x in xs)
        hi = max(float(np.max(x)) for x in xs)
        X = np.linspace(lo, hi, n)
        Z = np.full((len(self.values), n), np.nan)
        for i, c in enumerate(self.curves):
            if c is None or len(c[self.curve_param]) < 2:
                continue
            x, z = c[self.curve_param], c[self.param]
            if not (np.all(np.diff(x) > 0) or np.all(np.diff(x) < 0)):
                continue
            o = np.argsort(x)
            inside = (X >= x[o][0]) & (X <= x[o][-1])
            Z[i, inside] = np.interp(X[inside], x[o], z[o])
        Y = np.asarray(self.values, float)
        return np.broadcast_to(X, Z.shape), np.broadcast_to(Y[:, None], Z.shape), Z


def fold_surface(spec: ModelSpec, param: str, curve_param: str, curve_bounds: tuple[float, float],
                 third: str, values: Sequence[float], obj: str | None = None,
                 label: str | None = None, warm: bool = False, **sweep_kw) -> FoldSurface:
    """A fold curve in ``(curve_param, param)`` for each value of ``third``.

    Example: ``fold_surface(spec, "Omega2", "k2", (-0.5, 3), "c1", np.linspace(30, 60, 50))``.
    """
    if len({param, curve_param, third}) != 3:
        raise OptionError(f"fold_surface: param, curve_param and third must be three different "
                          f"parameters, got {param}, {curve_param}, {third}")
    if len(values) < 1:
        raise OptionError(f"fold_surface: give at least one value of {third}")
    job = FoldCurveJob(spec, param, curve_param, (float(curve_bounds[0]), float(curve_bounds[1])),
                       obj=obj, label=label, warm=warm)
    res = run(job, [{third: float(v)} for v in values], label=f"fold curves ({third})", **sweep_kw)
    return FoldSurface(third, np.asarray(values, float), param, curve_param, res.results, res)


def _save(fig, path) -> str:
    return atomic_save(path, lambda tmp: fig.savefig(tmp, dpi=130, bbox_inches="tight"))


def _figure(*size):
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    return plt, plt.figure(figsize=size)


def plot_fold_surface(surf: FoldSurface, path) -> str:
    """The surface ``param(curve_param, third)`` in 3-D (left) and its curves coloured by
    ``third`` (right), saved to ``path`` (.png, .pdf, .svg)."""
    plt, fig = _figure(12, 5)
    X, Y, Z = surf.grid()
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    if np.isfinite(Z).any():
        ax.plot_surface(X, Y, np.ma.masked_invalid(Z), cmap="viridis", alpha=0.85, linewidth=0)
    for v, c in zip(surf.values, surf.curves):
        if c is not None:
            ax.plot(c[surf.curve_param], np.full(len(c[surf.param]), v), c[surf.param], "k-", lw=0.4)
    ax.set_xlabel(surf.curve_param)
    ax.set_ylabel(surf.third)
    ax.set_zlabel(surf.param)
    ax2 = fig.add_subplot(1, 2, 2)
    cmap = plt.get_cmap("viridis")
    lo, hi = float(np.min(surf.values)), float(np.max(surf.values))
    for v, c in zip(surf.values, surf.curves):
        if c is not None:
            ax2.plot(c[surf.curve_param], c[surf.param], color=cmap((v - lo) / (hi - lo) if hi > lo else 0.5),
                     lw=1)
    sm = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(lo, hi))
    fig.colorbar(sm, ax=ax2, label=surf.third)
    ax2.set_xlabel(surf.curve_param)
    ax2.set_ylabel(surf.param)
    n_bad = surf.sweep.n_failed
    ax2.set_title(f"fold curves for {len(surf.values)} values of {surf.third}"
                  + (f" ({n_bad} failed)" if n_bad else ""), fontsize=10)
    out = _save(fig, path)
    plt.close(fig)
    return out


# =============================================================================== uncertainty
_DISTS = {"normal": 2, "uniform": 2, "lognormal": 2, "triangular": 3, "fixed": 1}


def parse_distribution(text: str) -> tuple:
    """``"normal:MEAN:SD"``, ``"uniform:LOW:HIGH"``, ``"lognormal:MEDIAN:SIGMA"`` (sigma of
    the log), ``"triangular:LOW:MODE:HIGH"`` or ``"fixed:VALUE"`` -> a tuple."""
    parts = [p.strip() for p in str(text).split(":")]
    kind = parts[0].lower()
    if kind not in _DISTS:
        raise OptionError(f"unknown distribution {parts[0]!r} in {text!r}; known: "
                          f"{', '.join(f'{k}:' + ':'.join(['A'] * n) for k, n in _DISTS.items())}")
    if len(parts) != 1 + _DISTS[kind]:
        raise OptionError(f"distribution {text!r}: {kind} takes {_DISTS[kind]} numbers")
    try:
        nums = tuple(float(p) for p in parts[1:])
    except ValueError:
        raise OptionError(f"distribution {text!r}: not numbers") from None
    return (kind,) + nums


def _check_distribution(name: str, d) -> tuple:
    d = parse_distribution(d) if isinstance(d, str) else tuple(d)
    if not d or d[0] not in _DISTS or len(d) != 1 + _DISTS[d[0]]:
        raise OptionError(f"distribution of {name}: expected e.g. ('normal', mean, sd), got {d!r}")
    kind, *a = d
    if not all(math.isfinite(float(x)) for x in a):
        raise OptionError(f"distribution of {name}: numbers must be finite, got {d!r}")
    if kind in ("normal", "lognormal") and not a[1] >= 0:
        raise OptionError(f"distribution of {name}: the spread must be >= 0, got {a[1]:g}")
    if kind == "lognormal" and not a[0] > 0:
        raise OptionError(f"distribution of {name}: the median of a lognormal must be > 0, got {a[0]:g}")
    if kind == "uniform" and not a[0] <= a[1]:
        raise OptionError(f"distribution of {name}: uniform needs LOW <= HIGH, got {a[0]:g}, {a[1]:g}")
    if kind == "triangular" and not a[0] <= a[1] <= a[2] or kind == "triangular" and a[0] == a[2]:
        raise OptionError(f"distribution of {name}: triangular needs LOW <= MODE <= HIGH, LOW < HIGH")
    return (kind, *map(float, a))


def sample(distributions: Mapping[str, Any], n: int, seed: int = 0) -> list[dict[str, float]]:
    """``n`` parameter sets drawn from independent ``distributions`` (name -> spec, see
    :func:`parse_distribution`), reproducibly: one ``numpy.random.default_rng(seed)``,
    parameters drawn in sorted name order, ``n`` values each."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise OptionError(f"uncertainty: the number of samples must be a positive integer, got {n!r}")
    if not distributions:
        raise OptionError("uncertainty: give at least one distribution")
    rng = np.random.default_rng(seed)
    cols = {}
    for name in sorted(distributions):
        kind, *a = _check_distribution(name, distributions[name])
        if kind == "normal":
            cols[name] = rng.normal(a[0], a[1], n)
        elif kind == "uniform":
            cols[name] = rng.uniform(a[0], a[1], n)
        elif kind == "lognormal":
            cols[name] = a[0] * np.exp(rng.normal(0.0, a[1], n))
        elif kind == "triangular":
            cols[name] = rng.triangular(a[0], a[1], a[2], n)
        else:
            cols[name] = np.full(n, a[0])
    return [{k: float(cols[k][i]) for k in cols} for i in range(int(n))]


@dataclasses.dataclass
class Uncertainty:
    """The located value per sample (NaN where the task failed) and its statistics."""

    param: str
    samples: list[dict[str, float]]
    values: np.ndarray
    quantiles: dict[float, float]
    mean: float
    std: float
    sweep: SweepResult
    seed: int
    distributions: dict

    def to_json(self) -> dict:
        return {"param": self.param, "seed": self.seed,
                "distributions": {k: list(v) for k, v in self.distributions.items()},
                "n": len(self.samples), "n_failed": self.sweep.n_failed,
                "quantiles": {f"{q:g}": v for q, v in self.quantiles.items()},
                "mean": self.mean, "std": self.std}


def uncertainty(spec: ModelSpec, param: str, distributions: Mapping[str, Any], n: int,
                seed: int = 0, obj: str | None = None, label: str | None = None,
                quantiles: Sequence[float] = QUANTILES, warm: bool = False,
                **sweep_kw) -> Uncertainty:
    """The special point in ``param`` (e.g. Omega2*) for ``n`` parameter sets drawn from
    ``distributions`` (see :func:`sample`).  Samples outside a parameter's allowed
    range are failures (recorded, left out of the statistics)."""
    if param in distributions:
        raise OptionError(f"uncertainty: {param} is the located parameter; it cannot also be drawn")
    dists = {k: _check_distribution(k, v) for k, v in distributions.items()}
    samples = sample(dists, n, seed)
    res = run(FoldJob(spec, param, obj=obj, label=label, warm=warm), samples,
              label=f"{param} samples", **sweep_kw)
    vals = res.values(param)
    good = vals[np.isfinite(vals)]
    qs = {float(q): float(np.quantile(good, q)) if good.size else math.nan for q in quantiles}
    return Uncertainty(param, samples, vals, qs, float(np.mean(good)) if good.size else math.nan,
                       float(np.std(good)) if good.size else math.nan, res, int(seed), dists)


def plot_uncertainty(u: Uncertainty, path, bins: int | None = None) -> str:
    """Histogram of the located values with the quantiles marked, saved to ``path``."""
    plt, fig = _figure(7, 4.5)
    ax = fig.add_subplot(1, 1, 1)
    good = u.values[np.isfinite(u.values)]
    if good.size:
        ax.hist(good, bins=bins or max(10, min(80, int(np.sqrt(good.size)))), color="#4477aa",
                alpha=0.85)
    for q, v in u.quantiles.items():
        if math.isfinite(v):
            ax.axvline(v, color="k", lw=1.2 if q == 0.5 else 0.7, ls="-" if q == 0.5 else "--")
            ax.text(v, ax.get_ylim()[1] * 0.97, f" {100 * q:g}%", fontsize=8, va="top")
    ax.set_xlabel(f"{u.param}* (special point)")
    ax.set_ylabel("samples")
    spread = ", ".join(f"{k} {':'.join(f'{x:g}' if not isinstance(x, str) else x for x in v)}"
                       for k, v in u.distributions.items())
    ax.set_title(f"{len(u.samples)} samples (seed {u.seed}; {spread})"
                 + (f", {u.sweep.n_failed} failed" if u.sweep.n_failed else ""), fontsize=9)
    out = _save(fig, path)
    plt.close(fig)
    return out


# =============================================================================== basins
def _attractors(model, spec: Sequence[Mapping[str, Any]], values: Mapping[str, float]):
    """Attractor tests of :mod:`contin.basins` from picklable descriptions::

        {"kind": "entered", "mode": M, "name": N}
        {"kind": "never_entered", "mode": M, "name": N}
        {"kind": "near", "state": [...], "tol": T, "name": N, "scale": None, "mode": None,
         "absorbing": False}
        {"kind": "equilibrium", "object": FIXED_POINT_OBJECT, "tol": T, "name": N}
            near the equilibrium of a fixed-point object (Newton's method on its mode's
            vector field from the object's guess), absorbing
    """
    from . import basins
    from .model import FixedPointObject
    out = []
    for a in spec:
        kind = a.get("kind")
        name = a.get("name")
        if kind == "entered":
            out.append(basins.entered(a["mode"], name))
        elif kind == "never_entered":
            out.append(basins.never_entered(a["mode"], name))
        elif kind == "near":
            out.append(basins.near(a["state"], float(a["tol"]), name or "near", a.get("scale"),
                                   a.get("mode"), bool(a.get("absorbing", False))))
        elif kind == "equilibrium":
            obj = model.objects.get(a["object"])
            if not isinstance(obj, FixedPointObject):
                raise ModelError(f"{a['object']!r} is not a fixed-point object of {model.name}; "
                                 f"known: {', '.join(n for n, o in model.objects.items() if isinstance(o, FixedPointObject))}")
            x = _equilibrium(model, obj, values)
            out.append(basins.near(x, float(a["tol"]), name or a["object"], a.get("scale"), obj.mode,
                                   absorbing=True))
        else:
            raise OptionError(f"unknown attractor kind {kind!r} (entered, never_entered, near, "
                              f"equilibrium)")
    return out


def _equilibrium(model, obj, values) -> np.ndarray:
    import casadi as ca
    f = model.vector_field(obj.mode)
    J = ca.Function("J", [model.x, model.psym], [ca.jacobian(model.modes[obj.mode].field, model.x)])
    p = model.pvec(values)
    x = np.asarray(obj.guess(values), float)
    for _ in range(50):
        F = np.asarray(f(x, p), float).ravel()
        dx = np.linalg.solve(np.asarray(J(x, p), float), -F)
        x = x + dx
        if np.max(np.abs(dx)) <= 1e-13 * (1 + np.max(np.abs(x))):
            from .problems.fixed_point import region
            for _, _, expr, msg in region(model, obj.mode):
                v = float(ca.Function("r", [model.x, model.psym], [expr])(x, p))
                if not v > 0:
                    raise ParameterError(f"the equilibrium of {obj.name} is virtual at these "
                                         f"parameters ({msg}): it cannot be an attractor")
            return x
    raise ParameterError(f"no equilibrium of {obj.name} near its guess")


def _cells(lo: float, hi: float, n: int) -> np.ndarray:
    edges = np.linspace(lo, hi, n + 1)
    return 0.5 * (edges[:-1] + edges[1:])


@dataclasses.dataclass(frozen=True)
class BasinJob(Job):
    """Rows ``[a, b)`` of a basin map per task (``{"rows": [a, b]}``): a block of the
    grid of cell centres of ``x = (state, low, high, nx)`` by ``y = (state, low, high, ny)``,
    simulated by :func:`contin.basins.basins`.  Result: ``{"rows": [a, b], "labels":
    int8 array (b - a, nx)}``."""

    model: ModelSpec
    x: tuple
    y: tuple
    attractors: tuple
    t_end: float
    dt: float
    mode0: str | None = None
    values: Mapping[str, float] = dataclasses.field(default_factory=dict)
    otherwise: str | None = None
    state: Mapping[str, float] = dataclasses.field(default_factory=dict)

    def identity(self) -> dict:
        return {"job": "basins", "model": self.model.identity(), "x": list(self.x), "y": list(self.y),
                "attractors": [dict(a) for a in self.attractors], "t_end": self.t_end, "dt": self.dt,
                "mode0": self.mode0, "values": dict(sorted(self.values.items())),
                "otherwise": self.otherwise, "state": dict(sorted(self.state.items()))}

    def setup(self):
        model = self.model.build()
        values = model.validate(dict(self.values))
        return model, values, _attractors(model, self.attractors, values)

    def solve(self, state, task, memory):
        from . import basins
        model, values, attractors = state
        a, b = (int(v) for v in task["rows"])
        xv = _cells(*map(float, self.x[1:3]), int(self.x[3]))
        yv = _cells(*map(float, self.y[1:3]), int(self.y[3]))[a:b]
        bm = basins.basins(model, (self.x[0], xv), (self.y[0], yv), attractors, t_end=self.t_end,
                           dt=self.dt, mode0=self.mode0, values=values, otherwise=self.otherwise,
                           state=dict(self.state), progress=False)
        return {"rows": [a, b], "labels": bm.labels.astype(np.int8), "names": list(bm.names)}


@dataclasses.dataclass
class BasinSweep(BasinMap):
    """A :class:`contin.basins.BasinMap` assembled from blocks: ``labels[i, j]`` for
    ``(x[j], y[i])``, index into ``names`` (-1 undecided, -2 a block that failed);
    ``batch`` is None (the simulated states stay with the workers), ``elapsed`` the wall
    time of the sweep, ``sweep`` its :class:`contin.sweep.SweepResult`."""

    sweep: SweepResult | None = None


def basin_map(spec: ModelSpec, x: tuple, y: tuple, attractors: Sequence[Mapping[str, Any]], *,
              t_end: float, dt: float, resolution: int | tuple[int, int] = 200,
              mode0: str | None = None, values: Mapping[str, float] | None = None,
              otherwise: str | None = None, state: Mapping[str, float] | None = None,
              rows_per_task: int | None = None, **sweep_kw) -> BasinSweep:
    """Basins of attraction on an ``nx x ny`` grid (cell centres of ``x = (state, low,
    high)`` and ``y``), one block of rows per task (default: at most 20 000 states per
    block, and at least 8 blocks where the grid has 8 rows).  Attractors as in :func:`_attractors`.  Labels are those of a single
    :func:`contin.basins.basins` call on the whole grid (every state is simulated
    independently)."""
    nx, ny = (resolution, resolution) if isinstance(resolution, (int, np.integer)) else resolution
    if isinstance(nx, bool) or int(nx) != nx or int(ny) != ny or min(nx, ny) < 1:
        raise OptionError(f"basins: resolution must be a positive integer or two, got {resolution!r}")
    nx, ny = int(nx), int(ny)
    for ax in (x, y):
        if len(ax) != 3 or not float(ax[1]) < float(ax[2]):
            raise OptionError(f"basins: an axis is (state, low, high) with low < high, got {ax!r}")
    # blocks of at most 20 000 states, at least 8 blocks where the grid allows (load balance)
    rows = rows_per_task or max(1, min(20000 // nx, math.ceil(ny / 8)))
    if isinstance(rows, bool) or int(rows) != rows or rows < 1:
        raise OptionError(f"basins: rows_per_task must be a positive integer, got {rows_per_task!r}")
    rows = int(rows)
    job = BasinJob(spec, (x[0], float(x[1]), float(x[2]), nx), (y[0], float(y[1]), float(y[2]), ny),
                   tuple(dict(a) for a in attractors), float(t_end), float(dt), mode0,
                   dict(values or {}), otherwise, dict(state or {}))
    tasks = [{"rows": [a, min(a + rows, ny)]} for a in range(0, ny, rows)]
    sweep_kw.setdefault("chunk_size", 1)
    res = run(job, tasks, label=f"basins {nx}x{ny}", **sweep_kw)
    labels = np.full((ny, nx), -2, np.int8)
    names: tuple = ()
    for r in res.results:
        if r is not None:
            a, b = r["rows"]
            labels[a:b] = r["labels"]
            names = tuple(r["names"])
    if not names and res.failures:
        names = tuple(a.get("name") or a.get("kind") for a in attractors)
    model = spec.build()
    return BasinSweep((x[0], y[0]), _cells(float(x[1]), float(x[2]), nx),
                      _cells(float(y[1]), float(y[2]), ny),
                      (float(x[1]), float(x[2]), float(y[1]), float(y[2])), labels, names,
                      model.validate(dict(values or {})), mode0 or next(iter(model.modes)),
                      float(t_end), float(dt), res.elapsed, None, sweep=res)


def plot_basins(bs: BasinSweep, path) -> str:
    """The basin map as an image (one colour per attractor; undecided white, failed grey)."""
    from matplotlib.colors import ListedColormap
    plt, fig = _figure(6.5, 5)
    ax = fig.add_subplot(1, 1, 1)
    palette = ["#cc6677", "#4477aa", "#ddcc77", "#117733", "#88ccee", "#aa4499"]
    colors = ["#bbbbbb", "#ffffff"] + [palette[i % len(palette)] for i in range(len(bs.names))]
    cmap = ListedColormap(colors)
    ax.imshow(bs.labels + 2, origin="lower", extent=bs.extent, aspect="auto", cmap=cmap,
              vmin=-0.5, vmax=len(colors) - 0.5, interpolation="nearest")
    from matplotlib.patches import Patch
    handles = [Patch(color=colors[i + 2], label=f"{n} ({100 * bs.fraction(n):.1f}%)")
               for i, n in enumerate(bs.names)]
    ax.legend(handles=handles, loc="upper right", fontsize=8)
    ax.set_xlabel(bs.axes[0])
    ax.set_ylabel(bs.axes[1])
    ax.set_title(f"basins of attraction, {bs.labels.shape[1]} x {bs.labels.shape[0]} states", fontsize=10)
    out = _save(fig, path)
    plt.close(fig)
    return out
