"""The ``contin`` command line.

Commands::

    contin branch drillstring --param NAME --from A --to B [--object OBJ|all] [--set NAME=VALUE ...]
                              [--convention printed|physical] [--out FILE.json|FILE.csv]
                              [--max-step H] [--max-points N]
    contin fold drillstring --param NAME [--from A --to B] [--set ...] [--convention ...] [--json]
    contin fold-curve drillstring --params P1 P2 --from A --to B [--set ...] [--convention ...]
                                  --out FILE.csv [--max-step H] [--max-points N]
    contin models
    contin --version

Exit codes: 0 success; 1 no solution / no convergence (e.g. no fold in the
searched range); 2 bad input (unknown model or parameter, value out of range,
malformed option, unwritable file, command-line syntax); 3 internal error
(set ``CONTIN_DEBUG=1`` for the traceback); 130 interrupted.  Every error is
exactly one line on stderr.

Ctrl-C during ``branch`` or ``fold-curve`` writes what was computed so far to
``--out`` (the branches finished, and the one cut short up to its last point) and
exits 130 with ``interrupted: wrote N points to FILE``.  A second Ctrl-C is ignored
(the partial result is being prepared), a third aborts without writing; the file is
written atomically in any case.

:func:`main` takes ``argv`` and returns the exit code, so the CLI can be
driven in-process (tests, scripts).
"""
from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import re
import signal
import sys
import threading
from pathlib import Path
from typing import Callable, Sequence

from . import __version__
from .errors import (ContinError, ConvergenceError, FileFormatError, ModelError, NoSolution,
                     OptionError, ParameterError)

EXIT_OK, EXIT_NO_SOLUTION, EXIT_BAD_INPUT, EXIT_INTERNAL, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
#: Most points per branch the command line accepts: the engine keeps the point data of a
#: whole branch in memory (about 50 kB a point for the drill-string cycle)
MAX_POINTS = 100_000


# ---------------------------------------------------------------------- models by name
def _drillstring(convention: str | None = None, **values: float):
    from .models import drillstring
    if convention is None:
        return drillstring.pendulum(**values)
    return drillstring.pendulum(convention=convention, **values)


def _drillstring_doc() -> str:
    from .models import drillstring
    return (drillstring.__doc__ or "").strip().splitlines()[0]


#: name -> factory(convention=None, **parameter overrides) -> HybridModel
MODELS: dict[str, Callable] = {"drillstring": _drillstring}
_DESCRIPTIONS: dict[str, Callable[[], str]] = {"drillstring": _drillstring_doc}


class UsageError(ContinError):
    """A command-line usage problem (exit 2)."""


class _ArgumentError(UsageError):
    """An argparse error; its message starts with the (sub)command's name."""


def make_model(name: str, convention: str | None, sets: dict[str, float]):
    try:
        factory = MODELS[name]
    except KeyError:
        raise ModelError(f"unknown model {name!r}; known: {', '.join(MODELS)}") from None
    return factory(convention=convention, **sets)


# ---------------------------------------------------------------------- argument parsing
_NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|infinity|nan)$",
                              re.IGNORECASE)

class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line on stderr (exit 2), and which takes
    ``-1e3``, ``-inf`` or ``-nan`` for values (argparse alone only knows ``-1`` and
    ``-1.5``; anything else starting with ``-`` looks like an option to it)."""

    def __init__(self, *a, **k) -> None:
        super().__init__(*a, **k)
        self._negative_number_matcher = _NEGATIVE_NUMBER

    def error(self, message: str):  # noqa: D401 - argparse API
        raise _ArgumentError(f"{self.prog}: {message}")


def _parse_sets(items: Sequence[Sequence[str]] | None) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in (x for group in (items or []) for x in group):
        name, sep, text = item.partition("=")
        name, text = name.strip(), text.strip()
        if not sep or not name or not text:
            raise UsageError(f"malformed --set {item!r}: expected NAME=VALUE, e.g. --set k2=0.9")
        try:
            value = float(text)
        except ValueError:
            raise UsageError(f"malformed --set {item!r}: {text!r} is not a number") from None
        if name in out and out[name] != value:
            raise UsageError(f"--set {name} given twice ({out[name]:g} and {value:g}): give it once")
        out[name] = value
    return out


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None


def _add_model_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", help=f"model name ({', '.join(MODELS)})")
    p.add_argument("--set", dest="sets", action="append", nargs="+", metavar="NAME=VALUE",
                   help="override a base parameter value (repeatable)")
    p.add_argument("--convention", default=None,
                   help="sign convention of the model (drillstring: printed (default) or physical)")


def _add_step_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--max-step", dest="max_step", type=_number, default=None, metavar="H",
                   help="largest continuation step, an arclength in scaled unknowns "
                        "(default 0.25; at least 1e-06)")
    p.add_argument("--max-points", dest="max_points", type=int, default=None, metavar="N",
                   help=f"largest number of points per branch (default 2000; 2 to {MAX_POINTS})")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="contin",
                     description="Numerical continuation of non-smooth dynamical systems.")
    parser.add_argument("--version", action="version", version=f"contin {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("branch", help="follow branches of a model's objects in one parameter")
    _add_model_args(p)
    p.add_argument("--param", required=True, help="the continuation parameter")
    p.add_argument("--from", dest="start", type=_number, required=True, metavar="A",
                   help="start value of the parameter")
    p.add_argument("--to", dest="stop", type=_number, required=True, metavar="B",
                   help="end value of the parameter")
    p.add_argument("--object", default="all",
                   help="object to follow (drillstring: fixed-point, stick-slip, unstable) or all "
                        "(default)")
    p.add_argument("--out", default=None, metavar="FILE",
                   help="write the branches to FILE.json or FILE.csv")
    _add_step_args(p)
    p.set_defaults(func=cmd_branch)

    p = sub.add_parser("fold", help="locate the non-smooth fold in one parameter")
    _add_model_args(p)
    p.add_argument("--param", required=True, help="the parameter to vary")
    p.add_argument("--from", dest="start", type=_number, default=None, metavar="A",
                   help="lower end of the searched range (default: the allowed range)")
    p.add_argument("--to", dest="stop", type=_number, default=None, metavar="B",
                   help="upper end of the searched range")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_fold)

    p = sub.add_parser("fold-curve", help="trace the fold in two parameters")
    _add_model_args(p)
    p.add_argument("--params", nargs=2, required=True, metavar=("P1", "P2"),
                   help="P1: the parameter swept from A to B; P2: the parameter the fold is "
                        "located in at the base value of P1")
    p.add_argument("--from", dest="start", type=_number, required=True, metavar="A")
    p.add_argument("--to", dest="stop", type=_number, required=True, metavar="B")
    p.add_argument("--out", required=True, metavar="FILE.csv", help="write the fold curve here")
    _add_step_args(p)
    p.set_defaults(func=cmd_fold_curve)

    p = sub.add_parser("models", help="list the models")
    p.set_defaults(func=cmd_models)
    from . import cli_sweep             # contin sweep, contin basins
    cli_sweep.register(sub)
    return parser


# ---------------------------------------------------------------------- checks
def _check_param(model, name: str, *values: float | None):
    """The parameter ``name``; each value must be in its range and satisfy the model's
    constraints with the other parameters at their base values (e.g. Tbd > Tbs)."""
    model.index(name)  # ParameterError for an unknown name
    q = model.parameters[name]
    for v in values:
        if v is not None:
            q.check(v)
            model.validate({name: v})
    return q


def _options(args):
    """Continuation options from ``--max-step`` and ``--max-points`` (defaults otherwise)."""
    from .options import ContinuationOptions
    defaults = ContinuationOptions()
    kw = {}
    if args.max_step is not None:
        h = args.max_step
        if not (math.isfinite(h) and h >= defaults.min_step):
            raise OptionError(f"--max-step must be a finite number >= {defaults.min_step:g} "
                              f"(the smallest step), got {_fmt(h)}")
        kw["max_step"] = h
    if args.max_points is not None:
        if not 2 <= args.max_points <= MAX_POINTS:
            raise OptionError(f"--max-points must be an integer in [2, {MAX_POINTS}], "
                              f"got {args.max_points}")
        kw["max_points"] = args.max_points
    return ContinuationOptions(**kw)


def _check_range(name: str, start: float, stop: float) -> None:
    if start == stop:
        raise UsageError(f"--from and --to of {name} are equal ({start:g}): give a range")


def _check_out(path: str) -> Path:
    """Refuse an output file that cannot be written, before computing anything."""
    out = Path(path)
    if out.is_dir():
        raise FileFormatError(f"cannot write {path}: it is a directory")
    if out.suffix.lower() not in (".json", ".csv"):
        what = f"unknown file type {out.suffix!r}" if out.suffix else "no file type"
        raise FileFormatError(f"cannot write {path}: {what}, use .json or .csv")
    parent = out.parent
    if not parent.is_dir():
        raise FileFormatError(f"cannot write {path}: folder {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise FileFormatError(f"cannot write {path}: folder {parent} is not writable")
    return out


def _write(path: Path, save: Callable[[Path], None]) -> None:
    try:
        save(path)
    except OSError as e:
        raise FileFormatError(f"cannot write {path}: {e.strerror or e}") from None


def _fmt(v: float, digits: int = 10) -> str:
    return f"{v:.{digits}g}" if math.isfinite(v) else str(v)


def _table(header: list[str], rows: list[list[str]]) -> str:
    widths = [max(len(h), *(len(r[j]) for r in rows)) if rows else len(h)
              for j, h in enumerate(header)]
    lines = ["  ".join(h.rjust(w) for h, w in zip(header, widths)).rstrip()]
    lines += ["  ".join(c.rjust(w) for c, w in zip(r, widths)).rstrip() for r in rows]
    return "\n".join(lines)


def _side_text(side, param: str) -> str:
    return {-1: f"at lower {param}", 1: f"at higher {param}"}.get(side, "")


def _observable(branch) -> str:
    """The observable shown in tables: the bit speed where there is one."""
    if "bit_speed_max" in branch.summaries:
        return "bit_speed"
    names = [k[:-4] for k in branch.summaries if k.endswith("_max")]
    return names[0] if names else ""


# ---------------------------------------------------------------------- commands
def cmd_branch(args) -> int:
    from . import continuation
    from .branch import save_branches
    sets = _parse_sets(args.sets)
    model = make_model(args.model, args.convention, sets)
    _check_param(model, args.param, args.start, args.stop)
    _check_range(args.param, args.start, args.stop)
    out = _check_out(args.out) if args.out else None
    opts = _options(args)
    if args.object == "all":
        names = list(model.objects)
    elif args.object in model.objects:
        names = [args.object]
    else:
        raise ParameterError(f"unknown object {args.object!r} for model {model.name}; "
                             f"known: {', '.join(model.objects)}, all")
    branches, missing = [], {}
    for name in names:
        try:
            b = continuation.branch(model, name, args.param, args.start, args.stop, options=opts)
        except NoSolution as e:
            if _SIGINT.seen:            # the search was cut short by Ctrl-C
                return _interrupted_exit(out, branches)
            if len(names) == 1:
                raise
            missing[name] = str(e)
            continue
        except BaseException as e:
            if not _interrupted(e):
                raise
            return _interrupted_exit(out, branches)
        branches.append(b)
        if b.interrupted or _SIGINT.seen:
            return _interrupted_exit(out, branches)
    if not branches:
        raise NoSolution(f"no object of model {model.name} exists for {args.param} in "
                         f"[{args.start:g}, {args.stop:g}]: "
                         + "; ".join(f"{k}: {v}" for k, v in missing.items()))
    if out is not None:                 # first, so that a Ctrl-C while printing loses nothing
        with _SIGINT.deferred():
            _write(out, lambda p: save_branches(branches, p))
    rows = []
    for b in branches:
        obs = _observable(b)
        vmax = b.summaries.get(f"{obs}_max")
        vmin = b.summaries.get(f"{obs}_min")
        for i, p in enumerate(b.values(args.param)):
            rows.append([b.object, str(i), _fmt(p),
                         _fmt(vmax[i], 8) if vmax is not None else "",
                         _fmt(vmin[i], 8) if vmin is not None else "",
                         "stable" if b.stable[i] else "unstable", b.labels[i]])
    obs = _observable(branches[0]) or "observable"
    print(f"model {model.name} ({model.variant or 'default'}), {args.param} from "
          f"{_fmt(args.start)} to {_fmt(args.stop)}"
          + ("".join(f", {k}={_fmt(v)}" for k, v in sets.items())))
    print(_table(["object", "point", args.param, f"{obs}_max", f"{obs}_min", "stability", "label"],
                 rows))
    print()
    print("stop reasons:")
    for b in branches:
        print(f"  {b.object}: {b.stop_reason} ({len(b)} points)")
    for name, why in missing.items():
        print(f"  {name}: not found ({why})")
    if out is not None:
        print(f"wrote {len(branches)} branch{'es' if len(branches) != 1 else ''} to {out}")
    return EXIT_OK


def cmd_fold(args) -> int:
    from . import continuation
    sets = _parse_sets(args.sets)
    model = make_model(args.model, args.convention, sets)
    _check_param(model, args.param, args.start, args.stop)
    bounds = None
    if (args.start is None) != (args.stop is None):
        raise UsageError("--from and --to must be given together (or neither: the allowed range)")
    if args.start is not None:
        _check_range(args.param, args.start, args.stop)
        bounds = (min(args.start, args.stop), max(args.start, args.stop))
    fold = continuation.locate_fold(model, args.param, bounds=bounds)
    if _SIGINT.seen:        # Ctrl-C ended a search direction early: the result may be another
        raise KeyboardInterrupt
    if args.json:
        print(json.dumps({
            "model": model.name, "convention": model.variant, "param": args.param,
            "value": float(fold.parameters[args.param]),
            "parameters": {k: float(v) for k, v in fold.parameters.items()},
            "slip_time": float(fold.slip_time), "period": float(fold.period)}))
        return EXIT_OK
    others = ", ".join(f"{k}={_fmt(v)}" for k, v in fold.parameters.items() if k != args.param)
    print(f"{fold.kind} {fold.label} of {fold.object} in {args.param} "
          f"(model {model.name}, convention {model.variant})")
    print(f"  {args.param} = {fold.parameters[args.param]!r}")
    print(f"  slip time = {_fmt(fold.slip_time)} s, period = {_fmt(fold.period)} s")
    print(f"  at {others}")
    side = _side_text(getattr(fold, "side", 0), args.param)
    print(f"  {fold.message}" + (f"; the {fold.object} cycle exists {side}" if side else ""))
    return EXIT_OK


def cmd_fold_curve(args) -> int:
    from . import continuation
    p1, p2 = args.params
    sets = _parse_sets(args.sets)
    model = make_model(args.model, args.convention, sets)
    _check_param(model, p1, args.start, args.stop)
    _check_param(model, p2)
    if p1 == p2:
        raise UsageError(f"--params needs two different parameters, got {p1} twice")
    _check_range(p1, args.start, args.stop)
    out = _check_out(args.out)
    opts = _options(args)
    bounds = (min(args.start, args.stop), max(args.start, args.stop))
    try:
        fold = continuation.locate_fold(model, p2)
    except NoSolution:
        if _SIGINT.seen:                # the search was cut short by Ctrl-C: nothing to write
            raise KeyboardInterrupt from None
        raise
    if _SIGINT.seen:
        raise KeyboardInterrupt
    try:
        curve = continuation.fold_curve(model, fold, p1, bounds=bounds, options=opts)
    except NoSolution:
        if _SIGINT.seen:
            raise KeyboardInterrupt from None
        raise
    if curve.interrupted or _SIGINT.seen:
        return _interrupted_exit(out, [curve], single=True)
    with _SIGINT.deferred():
        _write(out, curve.save)
    a, b = curve.values(p1), curve.values(p2)
    print(f"fold curve of {fold.object} in ({p1}, {p2}) (model {model.name}, convention "
          f"{model.variant}), from the fold {p2}={_fmt(fold.parameters[p2])} at "
          f"{p1}={_fmt(fold.parameters[p1])}")
    print(f"  points: {len(curve)}")
    if len(curve):
        print(f"  {p1}: {_fmt(float(a.min()))} .. {_fmt(float(a.max()))}")
        print(f"  {p2}: {_fmt(float(b.min()))} .. {_fmt(float(b.max()))}")
    side = getattr(curve, "meta", {}).get("exists_side", 0)
    if side in (-1, 1):
        print(f"  the {fold.object} cycle exists {'below' if side < 0 else 'above'} the curve "
              f"({_side_text(side, p2)})")
    print(f"  stop reason: {curve.stop_reason}")
    print(f"wrote {out}")
    return EXIT_OK


def _interrupted_exit(out: Path | None, branches: list, single: bool = False) -> int:
    """Ctrl-C: write what was computed to ``out`` (if given) as the command would have
    (``single``: one branch with ``Branch.save``, else ``save_branches``), one line on
    stderr, exit 130."""
    from .branch import save_branches
    kept = [b for b in branches if len(b)]
    if out is None or not kept:
        return _fail("interrupted", EXIT_INTERRUPTED)
    with _SIGINT.deferred():            # a second Ctrl-C must not cut this write short
        if single:
            _write(out, kept[0].save)
        else:
            _write(out, lambda p: save_branches(kept, p))
    n = sum(len(b) for b in kept)
    return _fail(f"interrupted: wrote {n} point{'s' if n != 1 else ''} to {out}", EXIT_INTERRUPTED)


def cmd_models(args) -> int:
    for name in MODELS:
        model = make_model(name, None, {})
        print(f"{name}: {_DESCRIPTIONS[name]() if name in _DESCRIPTIONS else ''}")
        print(f"  objects: {', '.join(model.objects)}")
        print("  parameters: " + ", ".join(
            f"{q.name}={_fmt(model.values[q.name])} {q.range_text()}" for q in model.parameters.values()))
    return EXIT_OK


# ---------------------------------------------------------------------- entry point
class _SigintGuard:
    """Ctrl-C policy of the command line.

    The first Ctrl-C raises KeyboardInterrupt (the engine then ends the branch with what
    it has, which is written); a second one is only recorded, so that pressing twice does
    not lose the partial result while it is prepared; a third one raises again (e.g. when
    CasADi swallowed the first).  While a result file is written none raises.  ``seen``
    tells a computation that ended early, or a KeyboardInterrupt lost inside a CasADi
    call, from a normal end.
    """

    def __init__(self) -> None:
        self.count = 0
        self._defer = False

    @property
    def seen(self) -> bool:
        return self.count > 0

    def handler(self, signum, frame):
        self.count += 1
        if not self._defer and self.count != 2:
            raise KeyboardInterrupt

    @contextlib.contextmanager
    def deferred(self):
        self._defer = True
        try:
            yield
        finally:
            self._defer = False

    @contextlib.contextmanager
    def installed(self):
        """Handle SIGINT for the duration of one :func:`main` call (main thread only, and
        only where Python's default handler is in place)."""
        self.count = 0
        self._defer = False
        old = None
        if threading.current_thread() is threading.main_thread():
            try:
                if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
                    old = signal.signal(signal.SIGINT, self.handler)
            except (ValueError, OSError):   # pragma: no cover - no signals here
                old = None
        try:
            yield self
        finally:
            if old is not None:
                signal.signal(signal.SIGINT, old)


_SIGINT = _SigintGuard()


def _fail(message: str, code: int) -> int:
    line = " ".join(str(message).split())  # exactly one line
    print(line, file=sys.stderr)
    return code


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI on ``argv`` (default ``sys.argv[1:]``); return the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    with _SIGINT.installed():
        return _main(argv)


def _main(argv: list[str]) -> int:
    try:
        try:
            args = build_parser().parse_args(argv)
        except SystemExit as e:  # --help, --version
            return e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
        return args.func(args)
    except KeyboardInterrupt:
        return _fail("interrupted", EXIT_INTERRUPTED)
    except _ArgumentError as e:
        return _fail(f"{e}", EXIT_BAD_INPUT)
    except (NoSolution, ConvergenceError) as e:
        if _SIGINT.seen:                # no solution because Ctrl-C cut the search short
            return _fail("interrupted", EXIT_INTERRUPTED)
        return _fail(f"contin: {e}", EXIT_NO_SOLUTION)
    except (ParameterError, OptionError, FileFormatError, ModelError, ContinError) as e:
        return _fail(f"contin: {e}", EXIT_BAD_INPUT)
    except BrokenPipeError:
        # the reader of stdout went away (e.g. `| head`): not an error of ours
        try:
            sys.stdout = open(os.devnull, "w")
        except OSError:
            pass
        return 141  # 128 + SIGPIPE, as a shell reports it
    except Exception as e:
        if _interrupted(e):
            return _fail("interrupted", EXIT_INTERRUPTED)
        if os.environ.get("CONTIN_DEBUG") == "1":
            raise
        return _fail(f"internal error: {type(e).__name__}: {e}", EXIT_INTERNAL)


def _interrupted(exc: BaseException) -> bool:
    """Whether ``exc`` was caused by a Ctrl-C (also when CasADi wrapped it in a SystemError)."""
    from .pseudo_arclength import interrupted
    return interrupted(exc)


if __name__ == "__main__":
    sys.exit(main())
