"""The ``contin`` command line.

Commands::

    contin branch MODEL --param NAME --from A --to B [--object OBJ|all] [--set NAME=VALUE ...]
                        [--convention C] [--out FILE.json|FILE.csv|-] [--plot FILE.png]
                        [--max-step H] [--max-points N] [--quiet]
    contin fold MODEL --param NAME [--from A --to B] [--object OBJ] [--label L] [--set ...]
                      [--convention C] [--json]
    contin fold-curve MODEL --params P1 P2 --from A --to B [--object OBJ] [--label L] [--set ...]
                            [--convention C] --out FILE.csv|- [--plot FILE.png]
                            [--max-step H] [--max-points N] [--quiet]
    contin locate ...     (the same as fold: any --label, e.g. fold, grazing, hopf, cycle-fold)
    contin curve ...      (the same as fold-curve)
    contin models
    contin cache info | clear
    contin --version

MODEL is a built-in model's name (``contin models`` lists them) or
``path/to/file.py:function``, a function of a Python file that returns a
:class:`contin.HybridModel` (``--set`` then overrides its base values; ``--convention C``
is passed to it as ``convention=C`` only when given).

Exit codes: 0 success; 1 no solution / no convergence (e.g. no fold in the
searched range); 2 bad input (unknown model or parameter, value out of range,
malformed option, unwritable file, command-line syntax, a model file that cannot be
used); 3 internal error (set ``CONTIN_DEBUG=1`` for the traceback); 130 interrupted
(Ctrl-C), 143 terminated (SIGTERM), 129 hung up (SIGHUP).  Every error is exactly one
line on stderr.

Ctrl-C (or SIGTERM, SIGHUP: what batch schedulers send) during ``branch`` or
``fold-curve`` writes what was computed so far to ``--out`` (the branches finished, and
the one cut short up to its last point) and exits 130 (143, 129) with
``interrupted: wrote N points to FILE``.  A second Ctrl-C is ignored (the partial result
is being prepared), a third aborts without writing; the file is written atomically in
any case.

On a terminal, long commands show what they are computing on one updating line of
stderr (``--quiet`` turns it off; nothing is shown when stderr is not a terminal).

Extra subcommands (``contin sweep``, ``contin basins``) are registered through
:data:`COMMANDS` (a module appends :class:`Command` entries) or by a module listed in
:data:`PLUGINS` (imported when the parser is built, skipped if absent), which defines
``register(subparsers)`` or ``COMMANDS``.

:func:`main` takes ``argv`` and returns the exit code, so the CLI can be
driven in-process (tests, scripts).
"""
from __future__ import annotations

import argparse
import contextlib
import dataclasses
import importlib
import importlib.util
import json
import math
import numbers
import os
import re
import signal
import sys
import threading
import time
import traceback
import warnings
from pathlib import Path
from collections.abc import Mapping
from typing import Callable, Sequence

from . import __version__, special
from .errors import (ContinError, ConvergenceError, FileFormatError, ModelError, NoSolution,
                     OptionError, ParameterError)

EXIT_OK, EXIT_NO_SOLUTION, EXIT_BAD_INPUT, EXIT_INTERNAL, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
#: Most points per branch the command line accepts: the engine keeps the point data of a
#: whole branch in memory (about 50 kB a point for a two-segment cycle)
MAX_POINTS = 100_000
#: the signals handled like Ctrl-C, and their names in messages
SIGNALS = {signal.SIGINT: "interrupted", signal.SIGTERM: "terminated (SIGTERM)"}
if hasattr(signal, "SIGHUP"):
    SIGNALS[signal.SIGHUP] = "hung up (SIGHUP)"


# ---------------------------------------------------------------------- extra commands
@dataclasses.dataclass(frozen=True)
class Command:
    """An extra subcommand: ``add_arguments(parser)`` declares its arguments (use
    :func:`add_model_arguments`, :func:`add_step_arguments`), ``run(args) -> exit code``
    does the work (raise contin's errors for bad input or no solution: :func:`main` turns
    them into one line on stderr and the exit code)."""

    name: str
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


#: extra subcommands registered in-process
COMMANDS: list[Command] = []
#: modules imported (if present) when the parser is built; each defines ``COMMANDS``
PLUGINS = ("contin.cli_sweep", "contin.cli_switch")


def _plugins() -> list:
    """The modules of :data:`PLUGINS` that are present (each defines ``register(subparsers)``
    or ``COMMANDS``)."""
    out = []
    for name in PLUGINS:
        try:
            out.append(importlib.import_module(name))
        except ModuleNotFoundError as e:
            if e.name != name:
                raise
    return out


def _extra_commands() -> list[Command]:
    """Every :class:`Command` registered in-process or by a plugin's ``COMMANDS``."""
    return list(COMMANDS) + [c for m in _plugins() for c in getattr(m, "COMMANDS", [])]


# ---------------------------------------------------------------------- models
class UsageError(ContinError):
    """A command-line usage problem (exit 2)."""


class _ArgumentError(UsageError):
    """An argparse error; its message starts with the (sub)command's name."""


def builtin_models() -> dict[str, str]:
    """CLI name -> module name of the built-in models (``contin.models.BUILTIN``)."""
    from .models import BUILTIN
    return dict(BUILTIN)


def _factory(name: str) -> Callable:
    from .models import factory
    return factory(name)


class _Models(Mapping):
    """CLI name -> factory of every built-in model (``MODELS["drillstring"](convention=...,
    **values)``); a view of ``contin.models`` (kept under its former name for plugins)."""

    def __getitem__(self, name: str) -> Callable:
        if name not in builtin_models():
            raise KeyError(name)
        return _factory(name)

    def __iter__(self):
        return iter(builtin_models())

    def __len__(self) -> int:
        return len(builtin_models())


MODELS = _Models()


def _module(name: str):
    return importlib.import_module(f"contin.models.{builtin_models()[name]}")


def _is_file_spec(spec: str) -> bool:
    path, sep, func = spec.rpartition(":")
    return bool(sep) and (path.endswith(".py") or os.sep in path or "/" in path)


def make_model(spec: str, convention: str | None, sets: dict[str, float]):
    """The model ``spec`` (a built-in name or ``file.py:function``) with base values ``sets``."""
    if _is_file_spec(spec):
        model = _model_from_file(spec, convention)
        return model.with_values(**sets) if sets else model
    known = builtin_models()
    if spec not in known:
        raise ModelError(f"unknown model {spec!r}; known: {', '.join(known)} "
                         f"(or give path/to/file.py:function)")
    fn = _factory(spec)
    kw = {} if convention is None else {"convention": convention}
    return fn(**kw, **sets)


def load_model(spec: str, convention: str | None = None, **values: float):
    """The model ``spec`` (a built-in name or ``path/to/file.py:function``) with base
    ``values``: an importable top-level function, so that worker processes (``contin sweep``)
    can rebuild a user's model from ``("contin.cli:load_model", {"spec": ..., ...})``."""
    return make_model(spec, convention, values)


def _line_in(exc: BaseException, path: Path) -> int | None:
    """The line of ``path`` nearest to where ``exc`` was raised."""
    if isinstance(exc, SyntaxError) and exc.filename and Path(exc.filename) == path:
        return exc.lineno
    line = None
    for frame in traceback.extract_tb(exc.__traceback__):
        with contextlib.suppress(OSError, ValueError):
            if Path(frame.filename).resolve() == path:
                line = frame.lineno
    return line


def _model_from_file(spec: str, convention: str | None):
    from .model import HybridModel
    text, _, func = spec.rpartition(":")
    path = Path(text).expanduser()
    if not func.isidentifier():
        raise ModelError(f"model {spec!r}: {func!r} is not a function name (give file.py:function)")
    if not path.is_file():
        raise ModelError(f"model file {text} does not exist" if not path.exists()
                         else f"model file {text} is not a file")
    path = path.resolve()
    name = "contin_user_model_" + re.sub(r"\W", "_", str(path))
    try:
        spec_ = importlib.util.spec_from_file_location(name, path)
        if spec_ is None or spec_.loader is None:
            raise ModelError(f"model file {text} cannot be imported (not a Python file?)")
        module = importlib.util.module_from_spec(spec_)
        sys.modules[name] = module
        try:
            spec_.loader.exec_module(module)
        except BaseException:
            sys.modules.pop(name, None)
            raise
    except (ModelError, KeyboardInterrupt):
        raise
    except BaseException as e:          # anything the file does while it is imported
        if isinstance(e, SystemExit):
            e = RuntimeError(f"SystemExit({e.code!r})")
        line = _line_in(e, path)
        msg = e.msg if isinstance(e, SyntaxError) else str(e)
        raise ModelError(f"model file {text}{f' line {line}' if line else ''}: "
                         f"{type(e).__name__}: {msg}") from None
    fn = getattr(module, func, None)
    if fn is None:
        defined = sorted(k for k, v in vars(module).items()
                         if callable(v) and not k.startswith("_")
                         and getattr(v, "__module__", None) == name)
        raise ModelError(f"model file {text} has no function {func!r}"
                         + (f" (it defines {', '.join(defined)})" if defined else ""))
    if not callable(fn):
        raise ModelError(f"model {spec}: {func} is a {type(fn).__name__}, not a function")
    kw = {} if convention is None else {"convention": convention}
    try:
        model = fn(**kw)
    except ContinError as e:            # contin's own checks (a bad declaration, a bad value)
        line = _line_in(e, path)
        raise type(e)(f"model {spec}{f' (line {line})' if line else ''}: {e}") from None
    except KeyboardInterrupt:
        raise
    except BaseException as e:
        if isinstance(e, TypeError) and convention is not None and "convention" in str(e):
            raise ModelError(f"model {spec} does not take a convention "
                             f"(--convention {convention} was given): {e}") from None
        line = _line_in(e, path)
        raise ModelError(f"model {spec} raised {type(e).__name__}"
                         f"{f' at line {line}' if line else ''}: {e}") from None
    if not isinstance(model, HybridModel):
        raise ModelError(f"model {spec} returned {type(model).__name__}, not a contin.HybridModel")
    return model


# ---------------------------------------------------------------------- argument parsing
_NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|infinity|nan)$",
                              re.IGNORECASE)
#: the numbers the command line takes: ASCII digits, an optional exponent, inf, nan
_NUMBER = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^[-+]?(inf|infinity|nan)$",
                     re.IGNORECASE)
_INTEGER = re.compile(r"^[-+]?\d+$")


def parse_number(text: str, what: str = "value") -> float:
    """``text`` as a float: plain ASCII decimal notation only (no ``3_74``, no full-width or
    Arabic-Indic digits, which Python's ``float`` would take), and no value that
    under- or overflows (``1e-400`` is not 0)."""
    t = text.strip()
    if not t.isascii() or not _NUMBER.match(t):
        hint = ""
        if "_" in t:
            hint = " (no digit separators: write 374, not 3_74)"
        elif not t.isascii():
            hint = " (use the digits 0-9)"
        raise UsageError(f"{what} {text!r} is not a number{hint}")
    v = float(t)
    mant = re.sub(r"[eE].*$", "", t)
    if v == 0 and re.search(r"[1-9]", mant):
        raise UsageError(f"{what} {text!r} underflows to 0: give a value of magnitude at "
                         f"least 1e-308")
    if math.isinf(v) and not re.search(r"inf", t, re.IGNORECASE):
        raise UsageError(f"{what} {text!r} overflows: give a value of magnitude below 1e308")
    return v


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line on stderr (exit 2), that accepts no
    abbreviated options, and which takes ``-1e3``, ``-inf`` or ``-nan`` for values
    (argparse alone only knows ``-1`` and ``-1.5``)."""

    def __init__(self, *a, **k) -> None:
        k["allow_abbrev"] = False
        super().__init__(*a, **k)
        self._negative_number_matcher = _NEGATIVE_NUMBER

    def error(self, message: str):  # noqa: D401 - argparse API
        raise _ArgumentError(f"{self.prog}: {message}")


class _Once(argparse.Action):
    """Store the value; a second occurrence of the option is an error."""

    def __call__(self, parser, namespace, values, option_string=None):
        if getattr(namespace, f"_seen_{self.dest}", False):
            raise _ArgumentError(f"{parser.prog}: {option_string} given twice: give it once")
        setattr(namespace, f"_seen_{self.dest}", True)
        setattr(namespace, self.dest, values)


def _parse_sets(items: Sequence[Sequence[str]] | None) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in (x for group in (items or []) for x in group):
        name, sep, text = item.partition("=")
        name, text = name.strip(), text.strip()
        if not sep or not name or not text:
            raise UsageError(f"malformed --set {item!r}: expected NAME=VALUE, e.g. --set k2=0.9")
        try:
            value = parse_number(text)
        except UsageError as e:
            raise UsageError(f"malformed --set {item!r}: {str(e).replace('value ', '', 1)}") from None
        if name in out and out[name] != value:
            raise UsageError(f"--set {name} given twice ({out[name]:g} and {value:g}): give it once")
        out[name] = value
    return out


def _number(text: str) -> float:
    try:
        return parse_number(text, "")
    except UsageError as e:
        raise argparse.ArgumentTypeError(str(e).strip()) from None


def _integer(text: str) -> int:
    t = text.strip()
    if not t.isascii() or not _INTEGER.match(t):
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer (digits 0-9)")
    return int(t)


def add_model_arguments(p: argparse.ArgumentParser) -> None:
    """MODEL, ``--set`` and ``--convention`` (for extra subcommands too)."""
    p.add_argument("model", metavar="MODEL",
                   help="a built-in model (contin models lists them) or path/to/file.py:function")
    p.add_argument("--set", dest="sets", action="append", nargs="+", metavar="NAME=VALUE",
                   help="override a base parameter value (repeatable)")
    p.add_argument("--convention", default=None, action=_Once,
                   help="the model's sign convention (its variant; contin models lists them)")


def add_step_arguments(p: argparse.ArgumentParser) -> None:
    """``--max-step`` and ``--max-points``."""
    p.add_argument("--max-step", dest="max_step", type=_number, default=None, metavar="H",
                   action=_Once, help="largest continuation step, an arclength in scaled "
                                      "unknowns (default 0.25; at least 1e-06)")
    p.add_argument("--max-points", dest="max_points", type=_integer, default=None, metavar="N",
                   action=_Once,
                   help=f"largest number of points per branch (default 2000; 2 to {MAX_POINTS})")


def model_from_args(args):
    """(model, base values given with --set) of a command's arguments."""
    sets = _parse_sets(args.sets)
    return make_model(args.model, args.convention, sets), sets


def _add_object_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--object", default=None, action=_Once,
                   help="the object whose special point is sought (default: the model's first "
                        "cycle object)")
    p.add_argument("--label", default=None, action=_Once,
                   help="the special point's label (default: the engine's, the first terminal "
                        "non-smooth point met, e.g. fold or grazing)")


def _add_output_args(p: argparse.ArgumentParser, required: bool, what: str) -> None:
    p.add_argument("--out", required=required, default=None, metavar="FILE", action=_Once,
                   help=f"write {what} to FILE.json or FILE.csv, or to standard output with -")
    p.add_argument("--plot", default=None, metavar="FILE.png", action=_Once,
                   help="draw the result (special points marked) into an image file")
    p.add_argument("--quiet", action="store_true", help="no progress line on a terminal")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="contin",
                     description="Numerical continuation of non-smooth dynamical systems.")
    parser.add_argument("--version", action="version", version=f"contin {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True,
                                parser_class=_Parser)

    p = sub.add_parser("branch", help="follow branches of a model's objects in one parameter")
    add_model_arguments(p)
    p.add_argument("--param", required=True, action=_Once, help="the continuation parameter")
    p.add_argument("--from", dest="start", type=_number, required=True, metavar="A", action=_Once,
                   help="start value of the parameter")
    p.add_argument("--to", dest="stop", type=_number, required=True, metavar="B", action=_Once,
                   help="end value of the parameter")
    p.add_argument("--object", default="all", action=_Once,
                   help="object to follow (contin models lists them) or all (default)")
    _add_output_args(p, False, "the branches")
    add_step_arguments(p)
    p.set_defaults(func=cmd_branch)

    # `locate` and `curve` are the general names (any label: fold, grazing, hopf,
    # cycle-fold, period-doubling, torus, ...); `fold` and `fold-curve` stay
    for name in ("fold", "locate"):
        p = sub.add_parser(name, help="locate a special point (the non-smooth fold, a grazing, "
                                      "a Hopf point, ...; --label) in one parameter")
        add_model_arguments(p)
        p.add_argument("--param", required=True, action=_Once, help="the parameter to vary")
        p.add_argument("--from", dest="start", type=_number, default=None, metavar="A", action=_Once,
                       help="lower end of the searched range (default: the allowed range)")
        p.add_argument("--to", dest="stop", type=_number, default=None, metavar="B", action=_Once,
                       help="upper end of the searched range")
        _add_object_args(p)
        p.add_argument("--json", action="store_true", help="print one JSON object")
        p.set_defaults(func=cmd_fold)

    for name in ("fold-curve", "curve"):
        p = sub.add_parser(name, help="trace a special point in two parameters")
        add_model_arguments(p)
        p.add_argument("--params", nargs=2, required=True, metavar=("P1", "P2"), action=_Once,
                       help="P1: the parameter swept from A to B; P2: the parameter the point is "
                            "located in at the base value of P1")
        p.add_argument("--from", dest="start", type=_number, required=True, metavar="A", action=_Once)
        p.add_argument("--to", dest="stop", type=_number, required=True, metavar="B", action=_Once)
        _add_object_args(p)
        _add_output_args(p, True, "the curve")
        add_step_arguments(p)
        p.set_defaults(func=cmd_fold_curve)

    p = sub.add_parser("models", help="list the built-in models")
    p.set_defaults(func=cmd_models)

    p = sub.add_parser("cache", help="show or empty the compiled-function cache")
    p.add_argument("action", choices=("info", "clear"))
    p.set_defaults(func=cmd_cache)

    for c in COMMANDS:
        p = sub.add_parser(c.name, help=c.help)
        c.add_arguments(p)
        p.set_defaults(func=c.run)
    for module in _plugins():           # contin sweep, contin basins (contin.cli_sweep)
        if hasattr(module, "register"):
            module.register(sub)
        for c in getattr(module, "COMMANDS", []):
            p = sub.add_parser(c.name, help=c.help)
            c.add_arguments(p)
            p.set_defaults(func=c.run)
    return parser


# ---------------------------------------------------------------------- checks
def _check_param(model, name: str, *values: float | None):
    """The parameter ``name``; each value must be in its range and satisfy the model's
    constraints with the other parameters at their base values."""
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


STDOUT = "-"


def _check_path(path: str, option: str, suffixes: tuple[str, ...]) -> Path:
    """Refuse an output file that cannot be written, before computing anything."""
    if not path.strip():
        raise UsageError(f"{option} needs a file name (or - for standard output), got {path!r}")
    out = Path(path)
    try:
        try:
            limit = os.pathconf(out.parent if out.parent.name else ".", "PC_NAME_MAX")
        except (OSError, ValueError):
            limit = 255
        # the file is written through a temporary ".NAME.xxxxxxxx.tmp" next to it
        if len(os.fsencode(out.name)) + 14 > limit:
            raise FileFormatError(f"cannot write {_shown(path)}: the file name is "
                                  f"{len(out.name)} characters, at most {limit - 14} are possible")
        if out.is_dir():
            raise FileFormatError(f"cannot write {path}: it is a directory")
        if out.suffix.lower() not in suffixes:
            what = f"unknown file type {out.suffix!r}" if out.suffix else "no file type"
            raise FileFormatError(f"cannot write {path}: {what}, use {' or '.join(suffixes)}")
        parent = out.parent
        if not parent.is_dir():
            raise FileFormatError(f"cannot write {path}: folder {parent} does not exist")
        if not os.access(parent, os.W_OK | os.X_OK):
            raise FileFormatError(f"cannot write {path}: folder {parent} is not writable")
    except OSError as e:
        raise FileFormatError(f"cannot write {_shown(path)}: {e.strerror or e}") from None
    return out


def _check_out(path: str | None) -> Path | None:
    if path is None or path == STDOUT:
        return None if path is None else Path(STDOUT)
    return _check_path(path, "--out", (".json", ".csv"))


def _check_plot(path: str | None) -> Path | None:
    if path is None:
        return None
    return _check_path(path, "--plot", (".png", ".pdf", ".svg"))


def _shown(path) -> str:
    """A file name for a message (a very long one shortened)."""
    text = str(path)
    return text if len(text) <= 120 else f"{text[:60]}...{text[-40:]}"


def _write(path: Path, save: Callable[[Path], None]) -> None:
    try:
        save(path)
    except OSError as e:
        raise FileFormatError(f"cannot write {_shown(path)}: {e.strerror or e}") from None


def _emit(out: Path, branches: list, single: bool, stdout_format: str) -> None:
    """Write the result to ``out`` (``-``: standard output, as ``stdout_format``)."""
    from .branch import branches_to_csv, branches_to_json, save_branches
    if str(out) == STDOUT:
        if stdout_format == "csv":
            text = branches_to_csv(branches)
        elif single:
            text = json.dumps(branches[0].to_dict(), indent=1) + "\n"
        else:
            text = branches_to_json(branches)
        sys.stdout.write(text)
        return
    with _SIGNAL.deferred():
        if single:
            _write(out, branches[0].save)
        else:
            _write(out, lambda p: save_branches(branches, p))


def _plot(path: Path, branches: list, title: str) -> None:
    """Draw the branches (special points marked) into ``path``, atomically."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import tempfile
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    try:
        for b in branches:
            b.plot(ax=ax)
        ax.set_title(title, fontsize=9)
        if len(branches) > 1:
            ax.legend(fontsize=8)
        fig.tight_layout()
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent)
        os.close(fd)
        try:
            fig.savefig(tmp, dpi=120)
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise
    except OSError as e:
        raise FileFormatError(f"cannot write {path}: {e.strerror or e}") from None
    finally:
        plt.close(fig)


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
    """The observable shown in tables: the model's first one with a summary."""
    names = [k[:-4] for k in branch.summaries if k.endswith("_max")]
    return names[0] if names else ""


def _segment_times(point) -> dict[str, float]:
    times = getattr(point, "segment_times", None)
    if isinstance(times, dict):
        return {k: float(v) for k, v in times.items()}
    return {k[5:]: float(v) for k, v in point.summary.items() if k.startswith("time:")}


# ---------------------------------------------------------------------- progress
class _Progress:
    """One updating line on stderr while a command computes (a terminal only)."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled and _isatty(sys.stderr)
        self._text = ""
        self._t0 = time.monotonic()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._shown = False

    def __enter__(self):
        if self.enabled:
            self._thread = threading.Thread(target=self._run, daemon=True)
            self._thread.start()
        return self

    def set(self, text: str) -> None:
        self._text = text
        if self.enabled:
            self._show()

    def _show(self) -> None:
        with contextlib.suppress(OSError, ValueError):
            sys.stderr.write(f"\r\033[K{self._text} ... {time.monotonic() - self._t0:.0f} s")
            sys.stderr.flush()
            self._shown = True

    def _run(self) -> None:
        while not self._stop.wait(0.5):
            self._show()

    def __exit__(self, *exc):
        self._stop.set()
        if self._thread is not None:
            self._thread.join(1.0)
        if self._shown:
            with contextlib.suppress(OSError, ValueError):
                sys.stderr.write("\r\033[K")
                sys.stderr.flush()
        return False


def _isatty(stream) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError, OSError):
        return False


# ---------------------------------------------------------------------- commands
def cmd_branch(args) -> int:
    from . import continuation
    model, sets = model_from_args(args)
    _check_param(model, args.param, args.start, args.stop)
    _check_range(args.param, args.start, args.stop)
    out = _check_out(args.out)
    plot = _check_plot(args.plot)
    opts = _options(args)
    if args.object == "all":
        names = list(model.objects)
    elif args.object in model.objects:
        names = [args.object]
    else:
        raise ParameterError(f"unknown object {args.object!r} for model {model.name}; "
                             f"known: {', '.join(model.objects)}, all")
    branches, missing = [], {}
    with _Progress(not args.quiet) as progress:
        for name in names:
            progress.set(f"contin: {name} in {args.param}")
            try:
                b = continuation.branch(model, name, args.param, args.start, args.stop,
                                        options=opts)
            except NoSolution as e:
                if _SIGNAL.seen:            # the search was cut short by a signal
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
            if b.interrupted or _SIGNAL.seen:
                return _interrupted_exit(out, branches)
    if not branches:
        raise NoSolution(f"no object of model {model.name} exists for {args.param} in "
                         f"[{args.start:g}, {args.stop:g}]: "
                         + "; ".join(f"{k}: {v}" for k, v in missing.items()))
    if out is not None:                 # first, so that a Ctrl-C while printing loses nothing
        _emit(out, branches, single=False, stdout_format="json")
    if plot is not None:
        _plot(plot, branches, f"{model.name} ({model.variant or 'default'}): {args.param}")
    if out is not None and str(out) == STDOUT:
        return EXIT_OK                  # standard output holds the data: no table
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
    if plot is not None:
        print(f"drew {plot}")
    return EXIT_OK


def _check_object(model, name: str | None) -> None:
    if name is not None and name not in model.objects:
        raise ParameterError(f"unknown object {name!r} for model {model.name}; "
                             f"known: {', '.join(model.objects)}")


def _locate(model, param: str, label: str | None, obj: str | None, bounds):
    """The special point (``continuation.locate``, or ``locate_fold`` before it existed)."""
    from . import continuation
    if hasattr(continuation, "locate"):
        return continuation.locate(model, param, label=label, obj=obj, bounds=bounds)
    kw = {} if label is None else {"label": label}
    return continuation.locate_fold(model, param, bounds=bounds, obj=obj, **kw)


def _curve(model, point, param: str, bounds, options, command: str = "curve"):
    """``continuation.curve`` (``fold_curve`` for the ``fold-curve`` command: the same)."""
    from . import continuation
    fn = continuation.fold_curve if command == "fold-curve" else continuation.curve
    return fn(model, point, param, bounds=bounds, options=options)


def _strict(obj):
    """``obj`` with every non-finite number replaced by None (strict JSON: a fixed point's
    period is ``null``, not ``NaN``)."""
    if isinstance(obj, dict):
        return {k: _strict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_strict(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def cmd_fold(args) -> int:
    model, sets = model_from_args(args)
    _check_param(model, args.param, args.start, args.stop)
    _check_object(model, args.object)
    bounds = None
    if (args.start is None) != (args.stop is None):
        raise UsageError("--from and --to must be given together (or neither: the allowed range)")
    if args.start is not None:
        _check_range(args.param, args.start, args.stop)
        bounds = (min(args.start, args.stop), max(args.start, args.stop))
    obj = _object_for(model, args.label, args.object)
    with _Progress(not getattr(args, "quiet", False)) as progress:
        progress.set(f"contin: locating in {args.param}")
        point = _locate(model, args.param, args.label, obj, bounds)
    if _SIGNAL.seen:        # a signal ended a search direction early: the result may be another
        raise KeyboardInterrupt
    times = _segment_times(point)
    if args.json:
        d = {"model": model.name, "convention": model.variant, "param": args.param,
             "value": float(point.parameters[args.param]),
             "parameters": {k: float(v) for k, v in point.parameters.items()}}
        kept = float(getattr(point, "slip_time", math.nan))
        if math.isfinite(kept):         # a field of the first model's files, where it applies
            d["slip_time"] = kept
        d.update({"period": float(point.period), "object": point.object,
                  "label": point.label, "segment_times": times})
        data = getattr(point, "data", {})
        if data:                        # classification data (Lyapunov coefficient, multipliers, ...)
            d["data"] = special.plain(data)
        # the other special points met on the way from the base value (SpecialPoint.passed)
        d["passed"] = [{"label": o.label, "kind": o.kind, "value": float(o.value)}
                       for o in getattr(point, "passed", ())]
        print(json.dumps(_strict(d), allow_nan=False))
        return EXIT_OK
    others = ", ".join(f"{k}={_fmt(v)}" for k, v in point.parameters.items() if k != args.param)
    print(f"{point.kind} {point.label} of {point.object} in {args.param} "
          f"(model {model.name}, convention {model.variant or 'default'})")
    print(f"  {args.param} = {point.parameters[args.param]!r}")
    if times:
        print("  segment times: " + ", ".join(f"{k} {_fmt(v)} s" for k, v in times.items())
              + f"; period = {_fmt(point.period)} s")
    print(f"  at {others}")
    side = _side_text(getattr(point, "side", 0), args.param)
    print(f"  {point.message}" + (f"; {point.object} exists {side}" if side else ""))
    facts = _data_text(getattr(point, "data", {}))
    if facts:
        print(f"  data: {facts}")
    passed = getattr(point, "passed", ())
    if passed:
        print("  passed on the way: " + ", ".join(
            f"{o.label} ({o.kind}) at {args.param} = {_fmt(o.value)}" for o in passed))
    return EXIT_OK


def _object_for(model, label: str | None, obj: str | None) -> str | None:
    """The object searched: ``obj``; else for a label of equilibria (``hopf``), or a model
    without cycles, the model's first fixed-point object; else the engine's default (the
    first cycle)."""
    from .model import CycleObject, FixedPointObject
    if obj is not None:
        return obj
    cycles = [n for n, d in model.objects.items() if isinstance(d, CycleObject)]
    if label not in EQUILIBRIUM_LABELS and cycles:
        return None
    fixed = [n for n, d in model.objects.items() if isinstance(d, FixedPointObject)]
    # without a fixed point: the engine's default (a cycle's zero-amplitude end is a Hopf point)
    return fixed[0] if fixed else None


#: labels of special points of equilibria only (their default object is a fixed point)
EQUILIBRIUM_LABELS = ("hopf", "neutral-saddle")


def _data_text(data: dict) -> str:
    """A special point's scalar data in one line (``l1=..., frequency=...``)."""
    parts = []
    for k, v in (data or {}).items():
        if isinstance(v, bool) or isinstance(v, str):
            parts.append(f"{k}={v}")
        elif isinstance(v, numbers.Real):
            parts.append(f"{k}={_fmt(float(v))}")
        elif isinstance(v, numbers.Complex):
            parts.append(f"{k}={_fmt(v.real)}{v.imag:+.10g}i")
    return ", ".join(parts)


def cmd_fold_curve(args) -> int:
    p1, p2 = args.params
    model, sets = model_from_args(args)
    _check_param(model, p1, args.start, args.stop)
    _check_param(model, p2)
    _check_object(model, args.object)
    if p1 == p2:
        raise UsageError(f"--params needs two different parameters, got {p1} twice")
    _check_range(p1, args.start, args.stop)
    out = _check_out(args.out)
    plot = _check_plot(args.plot)
    opts = _options(args)
    bounds = (min(args.start, args.stop), max(args.start, args.stop))
    with _Progress(not args.quiet) as progress:
        progress.set(f"contin: locating in {p2}")
        try:
            point = _locate(model, p2, args.label, _object_for(model, args.label, args.object), None)
        except NoSolution:
            if _SIGNAL.seen:            # the search was cut short: nothing to write
                raise KeyboardInterrupt from None
            raise
        if _SIGNAL.seen:
            raise KeyboardInterrupt
        progress.set(f"contin: tracing the {point.label} in ({p1}, {p2})")
        try:
            curve = _curve(model, point, p1, bounds, opts, args.command)
        except NoSolution:
            if _SIGNAL.seen:
                raise KeyboardInterrupt from None
            raise
    if curve.interrupted or _SIGNAL.seen:
        return _interrupted_exit(out, [curve], single=True)
    _emit(out, [curve], single=True, stdout_format="csv")
    if plot is not None:
        _plot(plot, [curve], f"{model.name} ({model.variant or 'default'}): {point.label} of "
                             f"{point.object} in ({p1}, {p2})")
    if str(out) == STDOUT:
        return EXIT_OK
    a, b = curve.values(p1), curve.values(p2)
    print(f"{point.label} curve of {point.object} in ({p1}, {p2}) (model {model.name}, "
          f"convention {model.variant or 'default'}), from the {point.label} "
          f"{p2}={_fmt(point.parameters[p2])} at {p1}={_fmt(point.parameters[p1])}")
    print(f"  points: {len(curve)}")
    if len(curve):
        print(f"  {p1}: {_fmt(float(a.min()))} .. {_fmt(float(a.max()))}")
        print(f"  {p2}: {_fmt(float(b.min()))} .. {_fmt(float(b.max()))}")
    side = getattr(curve, "meta", {}).get("exists_side", 0)
    if side in (-1, 1):
        print(f"  {point.object} exists {'below' if side < 0 else 'above'} the curve "
              f"({_side_text(side, p2)})")
    for sp in curve.special:
        if sp.kind != "bound":
            print(f"  {sp.label} at {p1}={_fmt(sp.parameters[p1])}, {p2}={_fmt(sp.parameters[p2])}: "
                  f"{sp.message}")
    print(f"  stop reason: {curve.stop_reason}")
    print(f"wrote {out}")
    if plot is not None:
        print(f"drew {plot}")
    return EXIT_OK


def _interrupted_exit(out: Path | None, branches: list, single: bool = False) -> int:
    """A signal: write what was computed to ``out`` (if given) as the command would have
    (``single``: one branch, else several), one line on stderr, exit 128 + the signal."""
    kept = [b for b in branches if len(b)]
    word, code = _SIGNAL.word(), _SIGNAL.code()
    if out is None or not kept:
        return _fail(word, code)
    with _SIGNAL.deferred():            # a second signal must not cut this write short
        _emit(out, kept, single, stdout_format="csv" if single else "json")
    n = sum(len(b) for b in kept)
    where = "standard output" if str(out) == STDOUT else str(out)
    return _fail(f"{word}: wrote {n} point{'s' if n != 1 else ''} to {where}", code)


def cmd_models(args) -> int:
    for name in builtin_models():
        model = make_model(name, None, {})
        try:
            module = _module(name)
            doc = (module.__doc__ or "").strip().splitlines()
            conventions = tuple(getattr(module, "CONVENTIONS", ()))
        except (ImportError, KeyError):
            doc, conventions = [], ()
        print(f"{name}: {doc[0] if doc else ''}")
        if conventions:
            print(f"  conventions (--convention, the model's variant): {conventions[0]} (default)"
                  + "".join(f", {c}" for c in conventions[1:]))
        print(f"  states: {', '.join(model.state_names)}")
        print(f"  objects: {', '.join(model.objects)}")
        print("  parameters (base value, unit, allowed range):")
        width = max(len(q.name) for q in model.parameters.values())
        for q in model.parameters.values():
            unit = f" {q.unit}" if q.unit else ""
            desc = f": {q.description}" if q.description else ""
            print(f"    {q.name.ljust(width)} = {_fmt(model.values[q.name])}{unit}, "
                  f"in {q.range_text()}{desc}")
    return EXIT_OK


def cmd_cache(args) -> int:
    from . import compiled
    d = compiled.cache_dir()
    figures = compiled.user_cache("contin-figures", "CONTIN_FIGURES_CACHE")
    if args.action == "clear":
        n = compiled.clear(d)
        m = 0
        if figures.is_dir():
            for f in list(figures.glob("*.pkl")) + list(figures.glob(".*.pkl.*")):
                with contextlib.suppress(OSError):
                    f.unlink()
                    m += 1
        print(f"removed {n} file{'s' if n != 1 else ''} from {d} and {m} from {figures}")
        return EXIT_OK
    i = compiled.info(d)
    print(f"compiled functions: {i['folder']}")
    print(f"  {i['libraries']} compiled librar{'ies' if i['libraries'] != 1 else 'y'}, "
          f"{i['bytes'] / 1e6:.1f} MB; {i['skipped']} not compiled (too large or failed); "
          f"{len(i['damaged'])} without a valid checksum (stale or damaged: never loaded, "
          f"removed when next used)")
    holder = i["compiler"]
    print(f"  compiler running: pid {holder[0]}" if holder else "  no compiler running")
    print(f"  mode: CONTIN_COMPILE={compiled.mode()}")
    n = len(list(figures.glob("*.pkl"))) if figures.is_dir() else 0
    print(f"figures' results: {figures} ({n} cached result{'s' if n != 1 else ''})")
    return EXIT_OK


# ---------------------------------------------------------------------- entry point
class _SignalGuard:
    """Ctrl-C (SIGINT), SIGTERM and SIGHUP policy of the command line.

    The first signal raises KeyboardInterrupt (the engine then ends the branch with what
    it has, which is written); a second one is only recorded, so that pressing twice does
    not lose the partial result while it is prepared; a third one raises again (e.g. when
    CasADi swallowed the first).  While a result file is written none raises.  ``seen``
    tells a computation that ended early, or a KeyboardInterrupt lost inside a CasADi
    call, from a normal end; :meth:`code` is 128 + the first signal's number.
    """

    def __init__(self) -> None:
        self.count = 0
        self.signum = signal.SIGINT
        self._defer = False

    @property
    def seen(self) -> bool:
        return self.count > 0

    def word(self) -> str:
        return SIGNALS.get(self.signum, "interrupted")

    def code(self) -> int:
        return 128 + int(self.signum)

    def handler(self, signum, frame):
        if self.count == 0:
            self.signum = signum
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
        """Handle the signals for the duration of one :func:`main` call (main thread only,
        and only where Python's default handler is in place)."""
        self.count = 0
        self.signum = signal.SIGINT
        self._defer = False
        old = {}
        if threading.current_thread() is threading.main_thread():
            for s in SIGNALS:
                default = signal.default_int_handler if s == signal.SIGINT else signal.SIG_DFL
                try:
                    if signal.getsignal(s) is default:
                        old[s] = signal.signal(s, self.handler)
                except (ValueError, OSError):   # pragma: no cover - no signals here
                    pass
        try:
            yield self
        finally:
            for s, h in old.items():
                signal.signal(s, h)


_SIGNAL = _SignalGuard()
_SIGINT = _SIGNAL          # the former name


def _fail(message: str, code: int) -> int:
    line = " ".join(str(message).split())  # exactly one line
    with contextlib.suppress(OSError, ValueError):
        print(line, file=sys.stderr, flush=True)
    return code


class _StdoutError(OSError):
    """Writing to standard output failed (a full disk, a closed reader)."""


class _GuardedStdout:
    """Standard output whose write errors are told apart from every other OSError."""

    def __init__(self, stream) -> None:
        self._stream = stream

    def write(self, text):
        try:
            return self._stream.write(text)
        except BrokenPipeError:
            raise
        except OSError as e:
            raise _StdoutError(e.errno, e.strerror) from None

    def flush(self):
        try:
            return self._stream.flush()
        except BrokenPipeError:
            raise
        except OSError as e:
            raise _StdoutError(e.errno, e.strerror) from None

    def __getattr__(self, name):
        return getattr(self._stream, name)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI on ``argv`` (default ``sys.argv[1:]``); return the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    real = sys.stdout
    sys.stdout = _GuardedStdout(real)
    try:
        # a numerical warning of numpy or scipy (an overflow in a trial step of a simulation
        # at an extreme value) is not an error: the answer, or the one error line, says it all
        with _SIGNAL.installed(), warnings.catch_warnings():
            if not sys.warnoptions:
                warnings.simplefilter("ignore", RuntimeWarning)
            code = _main(argv, flush=True)
    finally:
        if isinstance(sys.stdout, _GuardedStdout):
            sys.stdout = real
    return code


def _silence_stdout() -> None:
    # the interpreter flushes stdout again at exit: give it somewhere harmless to write
    if getattr(sys.stdout, "_stream", sys.stdout) is not sys.__stdout__:
        return                          # driven in-process with another stdout: leave it
    with contextlib.suppress(OSError, ValueError, AttributeError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.__stdout__.fileno())
        os.close(devnull)


def _main(argv: list[str], flush: bool = False) -> int:
    try:
        try:
            args = build_parser().parse_args(argv)
        except SystemExit as e:  # --help, --version
            code = e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
        else:
            code = args.func(args)
        if flush:
            sys.stdout.flush()
        return code
    except _StdoutError as e:
        _silence_stdout()
        return _fail(f"contin: cannot write to standard output: {e.strerror or e}",
                     EXIT_BAD_INPUT)
    except KeyboardInterrupt:
        return _fail(_SIGNAL.word(), _SIGNAL.code())
    except _ArgumentError as e:
        return _fail(f"{e}", EXIT_BAD_INPUT)
    except (NoSolution, ConvergenceError) as e:
        if _SIGNAL.seen:                # no solution because a signal cut the search short
            return _fail(_SIGNAL.word(), _SIGNAL.code())
        return _fail(f"contin: {e}", EXIT_NO_SOLUTION)
    except (ParameterError, OptionError, FileFormatError, ModelError, ContinError) as e:
        return _fail(f"contin: {e}", EXIT_BAD_INPUT)
    except BrokenPipeError:
        # the reader of stdout went away (e.g. `| head`): not an error of ours
        _silence_stdout()
        return 141  # 128 + SIGPIPE, as a shell reports it
    except Exception as e:
        return _internal(e)


def _internal(e: Exception) -> int:
    if _interrupted(e):
        return _fail(_SIGNAL.word(), _SIGNAL.code())
    if os.environ.get("CONTIN_DEBUG") == "1":
        raise e
    return _fail(f"internal error: {type(e).__name__}: {e}", EXIT_INTERNAL)


def _interrupted(exc: BaseException) -> bool:
    """Whether ``exc`` was caused by a signal (also when CasADi wrapped it in a SystemError)."""
    from .pseudo_arclength import interrupted
    return interrupted(exc)


if __name__ == "__main__":
    sys.exit(main())
