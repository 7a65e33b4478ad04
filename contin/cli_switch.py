"""``contin switch``: follow the branch that emanates from a special point of a branch file.

Command::

    contin switch MODEL --from-point FILE[:OBJECT]:INDEX --to B [--from A] [--object O]
                  [--amplitude H] [--out F.json|F.csv] [--plot F.png] [--set NAME=VALUE ...]
                  [--convention C] [--max-step H] [--max-points N] [--quiet]

``FILE`` is a branch file written by ``contin branch --out`` (JSON or CSV); ``INDEX`` the
row of the point in its branch (the ``point`` column of ``contin branch``'s table), which
must be a special point labelled ``hopf``, ``period-doubling`` or ``branch-point``;
``OBJECT`` picks the branch where the file holds several.  The new branch is followed to
``--to B`` (with ``--from A``: over ``[A, B]``, e.g. through a fold of cycles); ``--object``
names the object to switch onto (default: see :func:`contin.switching.switch`).  Prints
the branch as ``contin branch`` does; exit codes as for the other commands.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from . import cli
from .cli import Command, UsageError, _number, _Once
from .errors import FileFormatError

__all__ = ["COMMANDS"]


def _arguments(p: argparse.ArgumentParser) -> None:
    cli.add_model_arguments(p)
    p.add_argument("--from-point", dest="point", required=True, metavar="FILE[:OBJECT]:INDEX",
                   action=_Once, help="the special point: a branch file, the branch's object "
                                      "(where the file holds several) and the point's row")
    p.add_argument("--to", dest="stop", type=_number, required=True, metavar="B", action=_Once,
                   help="where the new branch ends (value of the point's parameter)")
    p.add_argument("--from", dest="start", type=_number, default=None, metavar="A", action=_Once,
                   help="with --to: follow the new branch over [A, B] (default: from the point)")
    p.add_argument("--object", default=None, action=_Once,
                   help="the object to switch onto (default: the cycle object of a Hopf point, "
                        "the doubled signature of a period doubling)")
    p.add_argument("--amplitude", type=_number, default=None, metavar="H", action=_Once,
                   help="distance of the new branch's first point from the special point")
    cli._add_output_args(p, False, "the new branch")
    cli.add_step_arguments(p)


def _point_spec(text: str) -> tuple[Path, str | None, int]:
    """``FILE[:OBJECT]:INDEX`` split (a file name may itself hold ``:``)."""
    head, sep, index = text.rpartition(":")
    if not sep or not head:
        raise UsageError(f"--from-point must be FILE[:OBJECT]:INDEX (e.g. branch.json:12), "
                         f"got {text!r}")
    try:
        i = int(index)
    except ValueError:
        raise UsageError(f"--from-point: the point's row must be an integer, got {index!r} "
                         f"in {text!r}") from None
    if i < 0:
        raise UsageError(f"--from-point: the point's row must be >= 0, got {i}")
    if Path(head).is_file():
        return Path(head), None, i
    path, sep, obj = head.rpartition(":")
    if sep and path and Path(path).is_file():
        return Path(path), obj, i
    raise FileFormatError(f"--from-point: branch file {head} does not exist")


def _find(branches: list, obj: str | None, index: int, path: Path):
    if obj is not None:
        chosen = [b for b in branches if b.object == obj]
        if not chosen:
            raise UsageError(f"--from-point: {path} holds no branch of object {obj!r} (it holds: "
                             f"{', '.join(b.object for b in branches)})")
    else:
        chosen = branches
        if len(branches) > 1:
            raise UsageError(f"--from-point: {path} holds {len(branches)} branches "
                             f"({', '.join(b.object for b in branches)}); give FILE:OBJECT:INDEX")
    b = chosen[0]
    if index >= len(b):
        raise UsageError(f"--from-point: the branch of {b.object} in {path} has {len(b)} points "
                         f"(rows 0..{len(b) - 1}), got row {index}")
    sp = [s for s in b.special if s.index == index]
    if not sp:
        there = ", ".join(f"{s.index} {s.label}" for s in b.special) or "none"
        raise UsageError(f"--from-point: row {index} of the branch of {b.object} in {path} is "
                         f"not a special point (special points: {there})")
    return b, sp[0]


def run(args) -> int:
    from . import switching
    from .branch import load_branches
    model, sets = cli.model_from_args(args)
    path, obj, index = _point_spec(args.point)
    out = cli._check_out(args.out)
    plot = cli._check_plot(args.plot)
    opts = cli._options(args)
    branches = load_branches(path, model=model)
    b, point = _find(branches, obj, index, path)
    param = point.free[0] if point.free else "?"
    bounds = None
    if args.start is not None:
        cli._check_range(param, args.start, args.stop)
        bounds = (min(args.start, args.stop), max(args.start, args.stop))
    with cli._Progress(not args.quiet) as progress:
        progress.set(f"contin: switching at the {point.label} of {point.object}")
        new = switching.switch(model, point, args.stop, branch=b, obj=args.object,
                               amplitude=args.amplitude, bounds=bounds, options=opts)
    if new.interrupted or cli._SIGNAL.seen:
        return cli._interrupted_exit(out, [new], single=True)
    if out is not None:
        cli._emit(out, [new], single=True, stdout_format="json")
    if plot is not None:
        cli._plot(plot, [new], f"{model.name}: {new.object} from the {point.label} "
                               f"{param}={cli._fmt(point.value)}")
    if out is not None and str(out) == cli.STDOUT:
        return cli.EXIT_OK
    obs = cli._observable(new)
    vmax, vmin = new.summaries.get(f"{obs}_max"), new.summaries.get(f"{obs}_min")
    rows = [[new.object, str(i), cli._fmt(p), cli._fmt(vmax[i], 8) if vmax is not None else "",
             cli._fmt(vmin[i], 8) if vmin is not None else "",
             "stable" if new.stable[i] else "unstable", new.labels[i]]
            for i, p in enumerate(new.values(param))]
    print(f"model {model.name} ({model.variant or 'default'}): {new.object} switched from the "
          f"{point.label} of {point.object} at {param}={cli._fmt(point.value)}"
          + "".join(f", {k}={cli._fmt(v)}" for k, v in sets.items()))
    print(cli._table(["object", "point", param, f"{obs or 'observable'}_max",
                      f"{obs or 'observable'}_min", "stability", "label"], rows))
    print()
    print(f"stop reason: {new.stop_reason} ({len(new)} points)")
    if out is not None:
        print(f"wrote {out}")
    if plot is not None:
        print(f"drew {plot}")
    return cli.EXIT_OK


COMMANDS = [Command("switch", "follow the branch emanating from a Hopf point, period doubling "
                              "or branch point of a branch file", _arguments, run)]
