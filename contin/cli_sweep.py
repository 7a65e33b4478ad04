"""``contin sweep`` and ``contin basins``: many computations on local cores or a dask cluster.

Commands::

    contin sweep MODEL --locate P (--grid NAME=A:B:N ... | --sample NAME=DIST ... --samples N
                       [--seed S]) [--curve NAME=A:B] [--object OBJ] [--label L]
                       [--set NAME=VALUE ...] [--convention C] --out DIR [--resume]
                       [--workers N | --scheduler ADDRESS] [--chunk-size N] [--warm] [--no-figure]
    contin basins MODEL --x STATE=A:B --y STATE=A:B --attractor SPEC ... --t-end T --dt H
                        [--resolution N | NXxNY] [--mode0 M] [--otherwise NAME]
                        [--state NAME=VALUE ...] [--set ...] [--convention C] --out DIR
                        [--resume] [--workers N | --scheduler ADDRESS] [--rows N] [--no-figure]

``contin sweep`` locates the special point (default: the first terminal non-smooth one,
e.g. the fold) in ``P`` for every parameter set of a grid (``--grid``, several make a
product), or for ``--samples`` sets drawn from distributions (``--sample J1=normal:374:20``,
``uniform:LOW:HIGH``, ``lognormal:MEDIAN:SIGMA``, ``triangular:LOW:MODE:HIGH``: an
uncertainty study with quantiles and a histogram), or, with ``--curve NAME=A:B`` and one
``--grid``, a fold curve in ``(NAME, P)`` for every grid value (a fold surface).  Each
task's point is the one ``contin fold`` returns (nearest to the base value); ``--warm``
starts each task from its chunk's nearest finished one instead (much faster, but it follows
the neighbour's point, which can differ from ``contin fold``'s: docs/sweeps.md, section 7).

``contin basins`` classifies a grid of initial states by attractor.  Attractors:
``entered:MODE[:NAME]`` (the trajectory entered MODE), ``equilibrium:OBJECT:TOL[:NAME]``
(within TOL, max norm, of a fixed-point object's equilibrium), ``near:X1,X2,...:TOL[:NAME]``.

Both write their chunks to ``--out DIR`` as they finish; ``--resume`` continues a killed
or interrupted run from them.  ``--workers N`` (default: the local cores; 0: in this
process) or ``--scheduler ADDRESS`` (a dask scheduler, ``pip install contin[dask]``).
Results: ``DIR/folds.csv``, ``DIR/uncertainty.json`` + ``histogram.png``,
``DIR/surface.json`` + ``surface.png``, ``DIR/basins.npz`` + ``basins.png``; a summary
on stdout.  Exit codes as for the other commands; 1 also when every task failed.
"""
from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
from pathlib import Path

import numpy as np

from .cli import _number
from .errors import FileFormatError, OptionError

__all__ = ["register", "run"]


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", help="model name (see `contin models`)")
    p.add_argument("--set", dest="sets", action="append", nargs="+", metavar="NAME=VALUE",
                   help="override a base parameter value (repeatable)")
    p.add_argument("--convention", default=None, help="sign convention of the model")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="folder for the chunk files and the results")
    p.add_argument("--resume", action="store_true",
                   help="continue the sweep in DIR (finished chunks are not computed again)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local worker processes (default: the local cores; 0: in this process)")
    g.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="a dask scheduler, e.g. tcp://10.0.0.5:8786 (needs contin[dask])")
    p.add_argument("--no-figure", dest="figure", action="store_false", help="write no figure")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def register(subparsers) -> None:
    """Add the ``sweep`` and ``basins`` subcommands to ``subparsers`` (of ``contin``)."""
    p = subparsers.add_parser("sweep", help="locate a special point for many parameter sets "
                                            "(grids, samples, fold surfaces)")
    _common(p)
    p.add_argument("--locate", required=True, metavar="P", help="the parameter the point is located in")
    p.add_argument("--grid", action="append", default=[], metavar="NAME=A:B:N",
                   help="N values of NAME from A to B (repeatable: a product grid)")
    p.add_argument("--sample", action="append", default=[], metavar="NAME=DIST",
                   help="NAME drawn from DIST: normal:MEAN:SD, uniform:LOW:HIGH, "
                        "lognormal:MEDIAN:SIGMA, triangular:LOW:MODE:HIGH (repeatable)")
    p.add_argument("--samples", type=int, default=None, metavar="N", help="number of samples")
    p.add_argument("--seed", type=int, default=0, help="random seed of the samples (default 0)")
    p.add_argument("--curve", default=None, metavar="NAME=A:B",
                   help="with one --grid: a fold curve in (NAME, P) over [A, B] per grid value")
    p.add_argument("--object", default=None, help="the object (default: the first cycle)")
    p.add_argument("--label", default=None, help="the special point (default: the first terminal "
                                                 "non-smooth one, e.g. fold)")
    p.add_argument("--chunk-size", dest="chunk_size", type=int, default=None, metavar="N",
                   help="tasks per chunk (--warm starts act within a chunk)")
    p.add_argument("--warm", action="store_true",
                   help="start each task from its chunk's nearest finished one (much faster; "
                        "follows the neighbour's point, which can differ from locate's)")
    p.set_defaults(func=run)

    p = subparsers.add_parser("basins", help="basins of attraction on a grid of initial states")
    _common(p)
    p.add_argument("--x", required=True, metavar="STATE=A:B", help="horizontal axis")
    p.add_argument("--y", required=True, metavar="STATE=A:B", help="vertical axis")
    p.add_argument("--resolution", default="200", metavar="N|NXxNY", help="grid size (default 200)")
    p.add_argument("--attractor", action="append", required=True, metavar="SPEC",
                   help="entered:MODE[:NAME], equilibrium:OBJECT:TOL[:NAME] or "
                        "near:X1,X2,...:TOL[:NAME] (repeatable; tried in order)")
    p.add_argument("--t-end", dest="t_end", type=_number, required=True, metavar="T",
                   help="simulated time (s)")
    p.add_argument("--dt", type=_number, required=True, metavar="H", help="time step (s)")
    p.add_argument("--mode0", default=None, help="mode of every initial state (default: the first)")
    p.add_argument("--otherwise", default=None, metavar="NAME",
                   help="name for states no attractor claims (default: undecided)")
    p.add_argument("--state", action="append", nargs="+", metavar="NAME=VALUE",
                   help="values of the states that are not gridded")
    p.add_argument("--rows", type=int, default=None, metavar="N", help="grid rows per task")
    p.set_defaults(func=run)


# ---------------------------------------------------------------------- parsing
def _pairs(items) -> dict[str, float]:
    from .cli import _parse_sets
    return _parse_sets(items)


def _split(text: str, what: str) -> tuple[str, list[str]]:
    name, sep, rest = str(text).partition("=")
    if not sep or not name.strip() or not rest.strip():
        raise OptionError(f"malformed {what} {text!r}: expected NAME=...")
    return name.strip(), [r.strip() for r in rest.split(":")]


def _range(text: str, what: str, count: bool) -> tuple:
    name, parts = _split(text, what)
    need = 3 if count else 2
    form = "NAME=A:B:N" if count else "NAME=A:B"
    if len(parts) != need:
        raise OptionError(f"malformed {what} {text!r}: expected {form}")
    try:
        a, b = float(parts[0]), float(parts[1])
    except ValueError:
        raise OptionError(f"malformed {what} {text!r}: {form} with numbers A, B") from None
    if not (math.isfinite(a) and math.isfinite(b)) or (not count and not a < b):
        raise OptionError(f"malformed {what} {text!r}: A and B must be finite"
                          + ("" if count else " with A < B"))
    if not count:
        return name, a, b
    try:
        n = int(parts[2])
    except ValueError:
        raise OptionError(f"malformed {what} {text!r}: N must be an integer") from None
    if n < 1 or (n > 1 and a == b):
        raise OptionError(f"malformed {what} {text!r}: N >= 1 (and A != B for N > 1)")
    return name, a, b, n


def _model_spec(args):
    from .cli import make_model
    from .sweep import ModelSpec
    sets = _pairs(args.sets)
    model = make_model(args.model, args.convention, sets)     # checks name, convention, values
    kwargs = dict(sets)
    if args.convention is not None:
        kwargs["convention"] = args.convention
    # a built-in name or a user's file.py:function, rebuilt the same way in every worker
    return ModelSpec("contin.cli:load_model", {"spec": args.model, **kwargs}), model


def _executor(args):
    """(executor, closer): a local pool, None (serial) or a dask client's executor."""
    from .sweep import DEFAULT
    if args.scheduler:
        try:
            from distributed import Client
        except ImportError:
            raise OptionError("--scheduler needs dask.distributed: pip install 'contin[dask]'") from None
        try:
            client = Client(args.scheduler, timeout="10s")
        except (OSError, TimeoutError, ValueError) as e:
            raise OptionError(f"--scheduler {args.scheduler}: cannot connect ({e})") from None
        return client.get_executor(), client.close
    if args.workers is None:
        return DEFAULT, None
    if args.workers < 0:
        raise OptionError(f"--workers must be >= 0 (0: in this process), got {args.workers}")
    return (None if args.workers == 0 else DEFAULT), None


def _out(path: str) -> Path:
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise FileFormatError(f"--out {path}: exists and is not a folder")
    if not out.parent.is_dir():
        raise FileFormatError(f"--out {path}: folder {out.parent} does not exist")
    return out


def _write(path: Path, text: str) -> None:
    from .branch import atomic_write
    try:
        atomic_write(path, text)
    except OSError as e:
        raise FileFormatError(f"cannot write {path}: {e.strerror or e}") from None


def _fmt(v) -> str:
    return f"{v:.12g}" if isinstance(v, float) else str(v)


# ---------------------------------------------------------------------- commands
def run(args) -> int:
    """Run ``contin sweep`` or ``contin basins`` from parsed ``args``; the exit code."""
    out = _out(args.out)
    executor, close = _executor(args)
    kw = {"executor": executor, "out": out, "resume": args.resume,
          "progress": False if args.quiet else None}
    if executor is not None and args.workers:
        kw["workers"] = args.workers
    try:
        if args.command == "basins":
            return _basins(args, kw)
        return _sweep(args, kw)
    except KeyboardInterrupt:
        done = len(list(out.glob("chunk-*.json"))) if out.is_dir() else 0
        print(f"interrupted: {done} chunk{'s' if done != 1 else ''} in {out}; continue with --resume",
              file=sys.stderr)
        return 130
    finally:
        if close is not None:
            close()


def _finish(res, what: str) -> int:
    print(res.summary())
    if res.n_failed == len(res.tasks) and res.tasks:
        f = res.failures[0]
        print(f"contin: every {what} failed; first: {f}", file=sys.stderr)
        return 1
    return 0


def _sweep(args, kw) -> int:
    from . import studies
    from .sweep import FoldJob, run as run_sweep
    spec, model = _model_spec(args)
    model.index(args.locate)
    if args.chunk_size is not None:
        if args.chunk_size < 1:
            raise OptionError(f"--chunk-size must be >= 1, got {args.chunk_size}")
        kw["chunk_size"] = args.chunk_size
    if bool(args.grid) == bool(args.sample):
        raise OptionError("give either --grid (a grid of parameter values) or --sample with "
                          "--samples (an uncertainty study)")
    out: Path = kw["out"]
    if args.sample:
        if args.samples is None:
            raise OptionError("--sample needs --samples N (how many parameter sets to draw)")
        dists = {}
        for s in args.sample:
            name, _ = _split(s, "--sample")
            model.index(name)
            dists[name] = studies.parse_distribution(s.partition("=")[2])
        u = studies.uncertainty(spec, args.locate, dists, args.samples, seed=args.seed,
                                obj=args.object, label=args.label, warm=args.warm, **kw)
        _write(out / "uncertainty.json", json.dumps(dict(
            u.to_json(), samples=u.samples,
            values=[None if not math.isfinite(v) else v for v in u.values]), indent=1) + "\n")
        q = ", ".join(f"{100 * k:g}%: {_fmt(v)}" for k, v in u.quantiles.items())
        print(f"{args.locate}* over {len(u.samples)} samples (seed {u.seed}): mean {_fmt(u.mean)}, "
              f"std {_fmt(u.std)}; quantiles {q}")
        if args.figure and np.isfinite(u.values).any():
            print(f"wrote {studies.plot_uncertainty(u, out / 'histogram.png')}")
        print(f"wrote {out / 'uncertainty.json'}")
        return _finish(u.sweep, "sample")
    grids = [_range(g, "--grid", True) for g in args.grid]
    for g in grids:
        model.index(g[0])
    names = [g[0] for g in grids]
    if len(set(names)) != len(names) or args.locate in names:
        raise OptionError("--grid parameters must differ from each other and from --locate")
    axes = [np.linspace(a, b, n) for _, a, b, n in grids]
    if args.curve:
        cname, lo, hi = _range(args.curve, "--curve", False)
        model.index(cname)
        if len(grids) != 1:
            raise OptionError("--curve takes exactly one --grid (the third parameter)")
        if cname in (args.locate, names[0]):
            raise OptionError("--curve parameter must differ from --locate and --grid")
        s = studies.fold_surface(spec, args.locate, cname, (lo, hi), names[0], axes[0],
                                 obj=args.object, label=args.label, warm=args.warm, **kw)
        _write(out / "surface.json", json.dumps({
            "third": names[0], "param": args.locate, "curve_param": cname,
            "curves": [None if c is None else {names[0]: float(v), cname: c[cname].tolist(),
                                               args.locate: c[args.locate].tolist(),
                                               "stop_reason": c["stop_reason"]}
                       for v, c in zip(s.values, s.curves)]}, indent=1) + "\n")
        print(f"fold surface: {sum(c is not None for c in s.curves)} curves in ({cname}, "
              f"{args.locate}) for {len(s.values)} values of {names[0]}")
        if args.figure and any(c is not None for c in s.curves):
            print(f"wrote {studies.plot_fold_surface(s, out / 'surface.png')}")
        print(f"wrote {out / 'surface.json'}")
        return _finish(s.sweep, "curve")
    tasks = [dict(zip(names, map(float, combo))) for combo in itertools.product(*axes)]
    res = run_sweep(FoldJob(spec, args.locate, obj=args.object, label=args.label, warm=args.warm), tasks,
                    label=f"{args.locate} folds", **kw)
    head = names + [args.locate, "period", "method", "iterations", "error"]
    lines = [",".join(head)]
    bad = {f.index: f for f in res.failures}
    for i, (t, r) in enumerate(zip(tasks, res.results)):
        row = [repr(t[n]) for n in names]
        if r is None:
            msg = f"{bad[i].error}: {bad[i].message}".replace('"', "'") if i in bad else ""
            row += ["", "", "", "", f'"{msg}"']
        else:
            row += [repr(float(r[args.locate])), repr(float(r.get("period", math.nan))),
                    r["method"], str(r["iterations"]), ""]
        lines.append(",".join(row))
    _write(out / "folds.csv", "\n".join(lines) + "\n")
    vals = res.values(args.locate)
    if np.isfinite(vals).any():
        print(f"{args.locate}*: {_fmt(float(np.nanmin(vals)))} .. {_fmt(float(np.nanmax(vals)))} "
              f"over {len(tasks)} parameter sets")
    print(f"wrote {out / 'folds.csv'}")
    return _finish(res, "task")


def _attractor(text: str) -> dict:
    parts = str(text).split(":")
    kind = parts[0].strip()
    try:
        if kind == "entered" and len(parts) in (2, 3):
            return {"kind": "entered", "mode": parts[1], "name": parts[2] if len(parts) == 3 else None}
        if kind == "equilibrium" and len(parts) in (3, 4):
            return {"kind": "equilibrium", "object": parts[1], "tol": float(parts[2]),
                    "name": parts[3] if len(parts) == 4 else None}
        if kind == "near" and len(parts) in (3, 4):
            return {"kind": "near", "state": [float(v) for v in parts[1].split(",")],
                    "tol": float(parts[2]), "name": parts[3] if len(parts) == 4 else "near",
                    "absorbing": False}
    except ValueError:
        pass
    raise OptionError(f"malformed --attractor {text!r}: expected entered:MODE[:NAME], "
                      f"equilibrium:OBJECT:TOL[:NAME] or near:X1,X2,...:TOL[:NAME]")


def _basins(args, kw) -> int:
    from . import studies
    spec, model = _model_spec(args)
    x = _range(args.x, "--x", False)
    y = _range(args.y, "--y", False)
    for ax in (x, y):
        if ax[0] not in model.state_names:
            raise OptionError(f"unknown state {ax[0]!r}; states: {', '.join(model.state_names)}")
    text = str(args.resolution).lower()
    try:
        res = tuple(int(v) for v in text.split("x")) if "x" in text else int(text)
    except ValueError:
        raise OptionError(f"--resolution must be N or NXxNY, got {args.resolution!r}") from None
    if (min(res) if isinstance(res, tuple) else res) < 1 or (isinstance(res, tuple) and len(res) != 2):
        raise OptionError(f"--resolution must be positive (N or NXxNY), got {args.resolution!r}")
    if not (math.isfinite(args.t_end) and args.t_end > 0 and math.isfinite(args.dt) and args.dt > 0):
        raise OptionError("--t-end and --dt must be positive numbers")
    if args.mode0 is not None and args.mode0 not in model.modes:
        raise OptionError(f"unknown mode {args.mode0!r}; modes: {', '.join(model.modes)}")
    if args.rows is not None and args.rows < 1:
        raise OptionError(f"--rows must be >= 1, got {args.rows}")
    atts = [_attractor(a) for a in args.attractor]
    for a in atts:
        if a["kind"] == "entered" and a["mode"] not in model.modes:
            raise OptionError(f"--attractor {a['mode']!r}: unknown mode; modes: {', '.join(model.modes)}")
        if a["kind"] == "equilibrium" and a["object"] not in model.objects:
            raise OptionError(f"--attractor {a['object']!r}: unknown object; objects: "
                              f"{', '.join(model.objects)}")
        if a["kind"] == "near" and len(a["state"]) != len(model.state_names):
            raise OptionError(f"--attractor near: give {len(model.state_names)} state values")
    bs = studies.basin_map(spec, x, y, atts, t_end=args.t_end, dt=args.dt, resolution=res,
                           mode0=args.mode0, otherwise=args.otherwise, state=_pairs(args.state),
                           rows_per_task=args.rows, **kw)
    out: Path = kw["out"]
    from .sweep import atomic_save
    atomic_save(out / "basins.npz", lambda tmp: np.savez_compressed(
        tmp, labels=bs.labels, x=bs.x, y=bs.y, extent=np.array(bs.extent),
        names=np.array(bs.names), axes=np.array(bs.axes)))
    ny, nx = bs.labels.shape
    print(f"basins on {nx} x {ny} states: " + ", ".join(
        f"{n} {100 * bs.fraction(n):.2f}%" for n in bs.names)
        + f", undecided {100 * float(np.mean(bs.labels == -1)):.2f}%")
    if args.figure and bs.names:
        print(f"wrote {studies.plot_basins(bs, out / 'basins.png')}")
    print(f"wrote {out / 'basins.npz'}")
    return _finish(bs.sweep, "block")
