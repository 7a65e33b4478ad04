"""Sweeps: many independent computations on one core, many cores or a dask cluster.

>>> from contin import sweep
>>> spec = sweep.ModelSpec("contin.models.drillstring:pendulum", {"convention": "printed"})
>>> job = sweep.FoldJob(spec, "Omega2")                       # the fold in Omega2 ...
>>> res = sweep.run(job, [{"c1": c} for c in range(35, 50)])  # ... for 15 values of c1
>>> res.values("Omega2"), res.summary()

:func:`run` takes any :class:`concurrent.futures.Executor`: the default is a process
pool on the local cores, ``executor=None`` runs in this process, and a dask cluster
is used through ``distributed.Client(address).get_executor()``.  The tasks are split
into chunks of consecutive tasks; one chunk is one submitted call.  Results come back
in input order whatever the completion order.

What is sent to a worker is picklable and small: the *job* (a model factory named
``"module:function"`` with its keyword arguments, the parameter to locate, ...) and
the chunk's task inputs, never CasADi objects.  Each worker process builds the
problem once per job (:func:`job_state`) and reuses it for every chunk it runs.

Failures lose nothing: a task that raises is recorded with its input, the type of
the error and its message (:class:`Failure`); the sweep completes and
:meth:`SweepResult.summary` says how many failed and why.

With ``out=DIR`` every finished chunk is written to ``DIR/chunk-NNNNNN.json``
atomically (temporary file, then rename), next to ``DIR/sweep.json`` (what the sweep
is).  ``resume=True`` reads the chunks already there and computes only the others: a
killed sweep resumes without recomputing finished chunks, and the assembled result is
identical to an uninterrupted run (every result goes through the same JSON encoding
whether it was computed now or read back).

Warm starts (:class:`FoldJob`): the tasks of a chunk run in order in one process, and
each one starts from the nearest finished task of its chunk, or from the *seed* (the
point of the sweep's first task, located once by the process that runs the sweep and
sent with every chunk) -- Newton's method on the fold's defining system,
:mod:`contin.refine`.  Results therefore depend on the chunking (at round-off level,
about 1e-13), never on the executor or the completion order.
"""
from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import functools
import hashlib
import importlib
import json
import math
import multiprocessing
import os
import re
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from . import __version__
from .basins import _Progress as _Bar
from .branch import atomic_write
from .errors import FileFormatError, OptionError

__all__ = ["ModelSpec", "Job", "FunctionJob", "FoldJob", "Failure", "SweepResult", "run",
           "DEFAULT", "default_chunk_size", "encode", "decode", "job_state", "resolve"]

FORMAT = "contin-sweep/1"


class _Default:
    def __repr__(self) -> str:
        return "DEFAULT"


#: ``executor=DEFAULT``: a process pool on the local cores, created and shut down by :func:`run`
DEFAULT = _Default()


# =============================================================================== picklable specs
def resolve(name: str) -> Callable:
    """The object named ``"package.module:attribute"`` (attribute may be dotted)."""
    if not isinstance(name, str) or ":" not in name:
        raise OptionError(f"expected 'module:function', got {name!r}")
    mod, _, attr = name.partition(":")
    try:
        obj: Any = importlib.import_module(mod)
        for part in attr.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError) as e:
        raise OptionError(f"cannot import {name!r}: {e}") from None
    return obj


def qualified_name(fn: Callable) -> str:
    """``"module:qualname"`` of a top-level function (what a worker can import)."""
    mod = getattr(fn, "__module__", None)
    qn = getattr(fn, "__qualname__", None)
    if not mod or not qn or "<" in qn or mod == "__main__":
        raise OptionError(f"sweep tasks must be importable top-level functions (module:function); "
                          f"{fn!r} is not (a lambda, a nested function or defined in __main__)")
    return f"{mod}:{qn}"


@dataclasses.dataclass(frozen=True)
class ModelSpec:
    """A model named by its factory: ``resolve(factory)(*args, **kwargs)``.

    ``factory`` is ``"module:function"`` (e.g. ``"contin.models.drillstring:pendulum"``);
    ``args`` and ``kwargs`` hold JSON-able values (base parameter values, a convention).
    Built once per process and cached.
    """

    factory: str
    kwargs: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    args: tuple = ()

    def identity(self) -> dict:
        return {"factory": self.factory, "args": list(self.args),
                "kwargs": {k: self.kwargs[k] for k in sorted(self.kwargs)}}

    def build(self):
        key = json.dumps(self.identity(), sort_keys=True)
        if key not in _MODELS:
            _MODELS[key] = resolve(self.factory)(*self.args, **dict(self.kwargs))
        return _MODELS[key]


_MODELS: dict[str, Any] = {}
_STATES: dict[str, Any] = {}


class Job:
    """What every task of a sweep does.  Subclasses are picklable dataclasses.

    ``identity()`` describes the job (JSON-able; written to ``sweep.json`` and used to
    cache ``setup()`` per process); ``setup()`` builds what the tasks share (a model, a
    compiled problem) once per worker process; ``solve(state, task, memory)`` computes
    one task.  ``memory`` is a list shared by the tasks of one chunk, in order: a job
    appends what later tasks of the chunk may start from (warm starts).
    """

    def identity(self) -> dict:
        raise NotImplementedError

    def setup(self) -> Any:
        return None

    def solve(self, state: Any, task: Any, memory: list) -> Any:
        raise NotImplementedError

    def order(self, tasks: Sequence[Any]) -> list[int] | None:
        """An order in which to chunk the tasks (neighbours together), or None (input order)."""
        return None

    def seed(self, tasks: Sequence[Any]) -> list:
        """What every chunk's ``memory`` starts with (computed once, in the process that
        runs the sweep, from the tasks in chunk order; must be picklable and must depend
        on the tasks only, so that a resumed sweep gets the same): default nothing."""
        return []


@dataclasses.dataclass(frozen=True)
class FunctionJob(Job):
    """``resolve(function)(task, **kwargs)`` for every task (a plain function sweep)."""

    function: str
    kwargs: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    def identity(self) -> dict:
        return {"job": "function", "function": self.function,
                "kwargs": {k: self.kwargs[k] for k in sorted(self.kwargs)}}

    def setup(self) -> Callable:
        return resolve(self.function)

    def solve(self, state, task, memory):
        return state(task, **dict(self.kwargs))


def job_state(job: Job) -> Any:
    """``job.setup()``, once per process and job."""
    key = _digest(job.identity())
    if key not in _STATES:
        if len(_STATES) > 32:
            _STATES.clear()
        _STATES[key] = job.setup()
    return _STATES[key]


# =============================================================================== encoding
def _default(o):
    if isinstance(o, np.ndarray):
        if o.dtype == object:
            raise TypeError("object arrays cannot be stored")
        return {"__ndarray__": o.dtype.str, "shape": list(o.shape), "data": o.ravel().tolist()}
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, (set, frozenset)):
        return sorted(o)
    raise TypeError(f"cannot store a {type(o).__name__} in a sweep result (use numbers, strings, "
                    f"lists, dicts and numpy arrays)")


def _hook(d: dict):
    if "__ndarray__" in d and "shape" in d and "data" in d and len(d) == 3:
        return np.array(d["data"], dtype=np.dtype(d["__ndarray__"])).reshape(d["shape"])
    return d


def encode(obj: Any) -> str:
    """JSON text of ``obj`` (numbers, strings, lists, dicts, numpy arrays; floats exact)."""
    return json.dumps(obj, default=_default, allow_nan=True, separators=(",", ":"))


def decode(text: str) -> Any:
    return json.loads(text, object_hook=_hook)


def _digest(obj: Any) -> str:
    return hashlib.sha256(encode(obj).encode()).hexdigest()[:20]


# =============================================================================== results
@dataclasses.dataclass
class Failure:
    """A task that raised: its position in the input, the input, the error."""

    index: int
    task: Any
    error: str            # the exception's type name
    message: str

    def __str__(self) -> str:
        return f"task {self.index} ({_short(self.task)}): {self.error}: {self.message}"


def _short(task: Any, width: int = 60) -> str:
    text = encode(task) if not isinstance(task, str) else task
    return text if len(text) <= width else text[: width - 3] + "..."


@dataclasses.dataclass
class SweepResult:
    """The assembled sweep: ``results[i]`` belongs to ``tasks[i]`` (None where it failed).

    Attributes
    ----------
    tasks, results : list
        In input order.
    failures : list of Failure
        In input order.
    chunks : list of (start, stop)
        Task positions (in the job's order, see ``order``) of each chunk.
    order : list of int
        ``order[k]``: the input index of the k-th task in chunk order.
    computed, reused : int
        Chunks computed in this run, and read back from ``out`` (resume).
    elapsed : float
        Wall time of this run (s).
    out : Path or None
    """

    tasks: list
    results: list
    failures: list[Failure]
    chunks: list[tuple[int, int]]
    order: list[int]
    computed: int = 0
    reused: int = 0
    elapsed: float = 0.0
    out: Path | None = None
    workers: int = 1
    cpu: float = 0.0          # cpu seconds the workers spent on the chunks computed in this run

    @property
    def ok(self) -> np.ndarray:
        bad = {f.index for f in self.failures}
        return np.array([i not in bad for i in range(len(self.tasks))], bool)

    @property
    def n_failed(self) -> int:
        return len(self.failures)

    def values(self, key: str, default: float = math.nan) -> np.ndarray:
        """``results[i][key]`` as a float array (``default`` where the task failed)."""
        return np.array([default if r is None else float(r[key]) for r in self.results])

    def summary(self) -> str:
        """How many tasks succeeded and failed, and why (grouped by error)."""
        n = len(self.tasks)
        head = (f"{n - self.n_failed} of {n} tasks succeeded, {self.n_failed} failed "
                f"({len(self.chunks)} chunks: {self.computed} computed, {self.reused} reused; "
                f"{self.elapsed:.3g} s)")
        if not self.failures:
            return head
        groups: dict[tuple[str, str], list[Failure]] = {}
        for f in self.failures:       # the same error with other numbers is the same reason
            groups.setdefault((f.error, _NUMBER.sub("#", _first_line(f.message))), []).append(f)
        lines = [head]
        for (err, _), fs in sorted(groups.items(), key=lambda kv: (-len(kv[1]), kv[0])):
            lines.append(f"  {len(fs)} x {err}: {_first_line(fs[0].message)} (first: task "
                         f"{fs[0].index}, {_short(fs[0].task)})")
        return "\n".join(lines)

    def to_json(self) -> dict:
        return {"n_tasks": len(self.tasks), "n_failed": self.n_failed, "chunks": len(self.chunks),
                "computed": self.computed, "reused": self.reused, "elapsed": self.elapsed,
                "failures": [dataclasses.asdict(f) for f in self.failures]}


_NUMBER = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?")


def _first_line(text: str, width: int = 160) -> str:
    line = " ".join(str(text).split())
    return line if len(line) <= width else line[: width - 3] + "..."


# =============================================================================== the worker side
def run_chunk(job: Job, sweep_id: str, chunk: int, indices: Sequence[int],
              tasks: Sequence[Any], seed: Sequence[Any] = ()) -> str:
    """Compute one chunk (in a worker): the JSON text of its chunk file.

    Every task's exception is caught and recorded; only a failure of ``job.setup()``
    (or of the worker itself) fails the whole chunk, which is then not written and is
    computed again on resume.
    """
    t0, c0 = time.perf_counter(), time.process_time()
    state = job_state(job)
    memory: list = list(seed)
    results, failures = [], []
    for i, task in zip(indices, tasks):
        try:
            r = job.solve(state, task, memory)
            encode(r)                     # a result that cannot be stored is this task's failure
        except KeyboardInterrupt:
            raise
        except Exception as e:            # recorded: the sweep goes on
            r = None
            failures.append({"index": int(i), "error": type(e).__name__,
                             "message": _first_line(str(e) or repr(e), 2000)})
        results.append(r)
    return encode({"format": FORMAT, "sweep": sweep_id, "chunk": chunk,
                   "indices": [int(i) for i in indices], "results": results,
                   "failures": failures, "elapsed": time.perf_counter() - t0,
                   "cpu": time.process_time() - c0})


# =============================================================================== the driver
def default_chunk_size(n_tasks: int, workers: int) -> int:
    """About four chunks per worker (load balance), at most 256 tasks each."""
    return max(1, min(256, math.ceil(n_tasks / max(1, 4 * workers))))


def _workers_of(executor) -> int:
    n = getattr(executor, "_max_workers", None)
    if isinstance(n, int) and n > 0:
        return n
    client = getattr(executor, "_client", None)       # distributed.cfexecutor.ClientExecutor
    if client is not None:
        try:
            return max(1, sum(client.nthreads().values()))
        except Exception:                              # pragma: no cover - a closed client
            return 1
    return os.cpu_count() or 1


def local_pool(workers: int | None = None) -> cf.ProcessPoolExecutor:
    """A process pool on the local cores (``spawn``: safe with threads in the parent)."""
    n = workers or os.cpu_count() or 1
    if not isinstance(n, int) or n < 1:
        raise OptionError(f"workers must be a positive integer, got {workers!r}")
    return cf.ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("spawn"),
                                  initializer=_one_thread)


def _one_thread() -> None:
    """A local worker's kernels on one thread (the workers already use the cores), unless
    ``CONTIN_THREADS`` says otherwise."""
    os.environ.setdefault("CONTIN_THREADS", "1")


class _Progress(_Bar):
    """The bar of :mod:`contin.basins` on stderr when it is a terminal (``progress=None``),
    forced on (True), off (False); or a callable ``progress(done, total)``."""

    def __init__(self, progress, total: int, label: str) -> None:
        super().__init__(progress, label)
        self.total = total

    def __call__(self, done: int, final: bool = False) -> None:
        if self.cb is not None:
            self.cb(done, self.total)
        else:
            super().__call__(done / self.total if self.total else 1.0, done=final)


def _atomic_write(path: Path, text: str) -> None:
    try:
        atomic_write(path, text)
    except OSError as e:
        raise FileFormatError(f"cannot write {path}: {e.strerror or e}") from None


def atomic_save(path, save: Callable[[str], None]) -> str:
    """Write a file through ``save(temporary_path)`` (same folder, same suffix) and a rename:
    ``path`` is the complete new file or untouched (figures, ``.npz`` files)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        save(tmp)
        os.replace(tmp, path)
    except OSError as e:
        _unlink(tmp)
        raise FileFormatError(f"cannot write {path}: {e.strerror or e}") from None
    except BaseException:
        _unlink(tmp)
        raise
    return str(path)


def _unlink(path: str) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass


def chunk_path(out: Path, k: int) -> Path:
    return out / f"chunk-{k:06d}.json"


def _prepare_out(out, manifest: dict, resume: bool) -> Path:
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise FileFormatError(f"sweep output {out} exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise FileFormatError(f"cannot create sweep output folder {out}: {e.strerror or e}") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise FileFormatError(f"sweep output folder {out} is not writable")
    mpath = out / "sweep.json"
    if mpath.exists():
        try:
            old = json.loads(mpath.read_text())
        except (OSError, ValueError) as e:
            raise FileFormatError(f"{mpath} is not a sweep description ({e})") from None
        if not resume:
            raise OptionError(f"{out} already holds a sweep: resume it (resume=True, --resume) "
                              f"or choose another folder")
        if old.get("id") != manifest["id"]:
            diff = [k for k in ("job", "n_tasks", "chunk_size", "tasks", "contin")
                    if old.get(k) != manifest.get(k)]
            raise OptionError(f"{out} holds a different sweep (its {', '.join(diff) or 'identity'} "
                              f"differ): resume needs the same job, tasks and chunk size")
    elif any(out.glob("chunk-*.json")):
        raise OptionError(f"{out} holds chunk files but no sweep.json: choose another folder")
    _atomic_write(mpath, json.dumps(manifest, indent=1, default=_default))
    return out


def _previous_chunk_size(out: Path) -> int | None:
    try:
        size = json.loads((out / "sweep.json").read_text()).get("chunk_size")
    except (OSError, ValueError, AttributeError):
        return None
    return size if isinstance(size, int) and size >= 1 else None


def _read_chunk(path: Path, sweep_id: str, k: int, indices: list[int]):
    """The decoded chunk file, or None when it is missing or not this sweep's chunk k."""
    try:
        text = path.read_text()
        data = decode(text)
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("format") != FORMAT or data.get("sweep") != sweep_id \
            or data.get("chunk") != k or data.get("indices") != indices:
        return None
    return data


def run(job: Job | Callable, tasks: Iterable[Any], *, executor=DEFAULT, workers: int | None = None,
        chunk_size: int | None = None, out: str | os.PathLike | None = None, resume: bool = False,
        progress=None, label: str = "sweep") -> SweepResult:
    """Run ``job`` on every task; results in input order.

    Parameters
    ----------
    job : Job or function
        A :class:`Job`, or an importable top-level function ``f(task) -> result``
        (wrapped in a :class:`FunctionJob`).
    tasks : iterable
        Task inputs: JSON-able values (typically dicts of parameter values).
    executor : concurrent.futures.Executor, DEFAULT or None
        Where chunks run: ``DEFAULT`` a process pool of ``workers`` processes (default:
        the local cores), created and shut down here; ``None`` in this process, one
        chunk after the other; any executor (a ``ProcessPoolExecutor``, dask's
        ``Client.get_executor()``) is used as given and left open.
    chunk_size : int, optional
        Tasks per chunk (default :func:`default_chunk_size`; on resume, that of the run
        resumed).  Warm starts act within a
        chunk: larger chunks are faster per task, smaller ones balance the load.
    out : path, optional
        Folder for the chunk files (written as chunks finish).
    resume : bool
        Reuse the chunk files in ``out`` of the same sweep; without it an ``out`` that
        already holds a sweep is refused.
    progress : None, bool or callable
        None: a bar on stderr if it is a terminal; True/False; or ``progress(done, total)``.

    Raises
    ------
    OptionError
        Bad arguments, an ``out`` holding another sweep.  Errors of single tasks are not
        raised: they are in ``SweepResult.failures``.
    """
    t0 = time.perf_counter()
    if not isinstance(job, Job):
        if not callable(job):
            raise OptionError(f"sweep: job must be a contin.sweep.Job or a function, got {type(job).__name__}")
        job = FunctionJob(qualified_name(job))
    tasks = list(tasks)
    n = len(tasks)
    encoded = [encode(t) for t in tasks]           # TypeError for tasks that cannot be stored
    own = executor is DEFAULT
    if own:
        executor = local_pool(workers) if n else None
    elif executor is not None and not callable(getattr(executor, "submit", None)):
        raise OptionError(f"sweep: executor must be a concurrent.futures.Executor, DEFAULT or None, "
                          f"got {type(executor).__name__}")
    nw = 1 if executor is None else _workers_of(executor)
    if chunk_size is None and resume and out is not None:
        chunk_size = _previous_chunk_size(Path(out))     # resume with any number of workers
    if chunk_size is None:
        chunk_size = default_chunk_size(n, nw)
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, (int, np.integer)) or chunk_size < 1:
        raise OptionError(f"sweep: chunk_size must be a positive integer, got {chunk_size!r}")
    chunk_size = int(chunk_size)
    order = job.order(tasks)
    order = list(range(n)) if order is None else [int(i) for i in order]
    if sorted(order) != list(range(n)):
        raise OptionError("sweep: job.order must return a permutation of the task indices")
    chunks = [(a, min(a + chunk_size, n)) for a in range(0, n, chunk_size)]
    identity = job.identity()
    tasks_hash = hashlib.sha256("\n".join(encoded).encode()).hexdigest()[:20]
    # contin's version is part of the identity: chunks of another engine are not mixed in
    sweep_id = _digest({"job": identity, "tasks": tasks_hash, "chunk_size": chunk_size,
                        "order": order, "contin": __version__})
    manifest = {"format": FORMAT, "id": sweep_id, "job": identity, "n_tasks": n,
                "chunk_size": chunk_size, "tasks": tasks_hash, "contin": __version__}
    outdir = _prepare_out(out, manifest, resume) if out is not None else None
    found: dict[int, dict] = {}
    if outdir is not None and resume:
        for k, (a, b) in enumerate(chunks):
            data = _read_chunk(chunk_path(outdir, k), sweep_id, k, order[a:b])
            if data is not None:
                found[k] = data
    results: list = [None] * n
    fails: dict[int, Failure] = {}

    cpu = {"computed": 0.0}

    def take(data: dict) -> None:
        for i, r in zip(data["indices"], data["results"]):
            results[i] = r
        for f in data["failures"]:
            fails[f["index"]] = Failure(f["index"], tasks[f["index"]], f["error"], f["message"])

    for data in found.values():
        take(data)
    todo = [k for k in range(len(chunks)) if k not in found]
    bar = _Progress(progress, n, label)
    done = sum(b - a for k, (a, b) in enumerate(chunks) if k in found)
    bar(done)

    def finish(k: int, text: str) -> None:
        nonlocal done
        if outdir is not None:
            _atomic_write(chunk_path(outdir, k), text)
        data = decode(text)
        take(data)
        cpu["computed"] += float(data.get("cpu", 0.0))
        a, b = chunks[k]
        done += b - a
        bar(done)

    def lost(k: int, e: BaseException) -> None:
        """A chunk that failed as a whole (setup error, dead worker): every task failed,
        nothing written (computed again on resume)."""
        nonlocal done
        a, b = chunks[k]
        for i in order[a:b]:
            fails[i] = Failure(i, tasks[i], type(e).__name__, _first_line(str(e) or repr(e), 2000))
        done += b - a
        bar(done)

    def args(k: int):
        a, b = chunks[k]
        idx = order[a:b]
        return job, sweep_id, k, idx, [tasks[i] for i in idx], seed

    futures: dict = {}
    seed = job.seed([tasks[i] for i in order]) if todo else []
    try:
        if executor is None:        # one chunk after the other, here
            outcomes = ((k, functools.partial(run_chunk, *args(k))) for k in todo)
        else:                       # all submitted, taken in completion order
            futures.update((executor.submit(run_chunk, *args(k)), k) for k in todo)
            outcomes = ((futures[f], f.result) for f in cf.as_completed(futures))
        for k, get in outcomes:
            try:
                text = get()
            except KeyboardInterrupt:
                raise
            except Exception as e:
                lost(k, e)
                continue
            finish(k, text)
    except BaseException:
        for fut in futures:
            fut.cancel()
        raise
    finally:
        if own and executor is not None:
            executor.shutdown(wait=True, cancel_futures=True)
    bar(done, final=True)
    res = SweepResult(tasks, results, [fails[i] for i in sorted(fails)], chunks, order,
                      computed=len(todo), reused=len(found), elapsed=time.perf_counter() - t0,
                      out=outdir, workers=nw, cpu=cpu["computed"])
    if outdir is not None:
        _atomic_write(outdir / "summary.json", json.dumps(
            dict(res.to_json(), summary=res.summary()), indent=1, default=_default))
    return res


# =============================================================================== warm-started folds
def morton_order(points: np.ndarray, bits: int = 10) -> list[int]:
    """Indices of ``points`` (rows) along a Z-order curve of their normalised coordinates:
    consecutive indices are near each other, so a chunk holds neighbours."""
    P = np.asarray(points, float)
    if P.ndim != 2 or len(P) == 0 or P.shape[1] == 0:
        return list(range(len(P)))
    lo, hi = np.nanmin(P, axis=0), np.nanmax(P, axis=0)
    span = np.where(hi > lo, hi - lo, 1.0)
    q = np.clip(np.nan_to_num((P - lo) / span) * ((1 << bits) - 1), 0, (1 << bits) - 1).astype(np.int64)
    codes = []
    for row in q:
        c = 0
        for b in range(bits - 1, -1, -1):
            for v in row:
                c = (c << 1) | ((int(v) >> b) & 1)
        codes.append(c)
    return sorted(range(len(P)), key=lambda i: (codes[i], i))


@dataclasses.dataclass(frozen=True)
class FoldJob(Job):
    """The special point ``label`` (default the model's terminal non-smooth point, e.g.
    the fold) of object ``obj`` in parameter ``param``, for each task: a dict of
    parameter values overriding the model's base values.

    By default every task is a full ``locate`` from the base value: the point ``locate``
    returns (the one nearest to the base value), whatever the chunks.  With ``warm``: a task
    starts from the nearest finished task of its chunk (relative distance of the parameter
    values) by Newton's method on the point's defining system
    (:class:`contin.refine.Refiner`); where that fails, or gives a virtual point, or no
    task of the chunk has finished yet, by a full ``locate``.  Much faster (the
    drill-string's fold: 3.3 ms a task against 95 ms), but it follows the neighbour's point:
    where another point of the label becomes the nearest one over the grid (an impact
    oscillator's grazing and a touching inside a segment), a warm task keeps the
    neighbour's, so results depend on the chunks and differ from ``locate``.

    Result per task: ``{param: value, "period": ..., "time:<segment>": ...,
    "method": "newton" | "locate", "iterations": ...}``.
    """

    model: ModelSpec
    param: str
    obj: str | None = None
    label: str | None = None
    bounds: tuple[float, float] | None = None
    warm: bool = False

    def identity(self) -> dict:
        return {"job": "fold", "model": self.model.identity(), "param": self.param, "obj": self.obj,
                "label": self.label, "bounds": list(self.bounds) if self.bounds else None,
                "warm": self.warm}

    def setup(self):
        from .refine import Locator
        return Locator(self.model.build(), self.param, obj=self.obj, label=self.label,
                       bounds=self.bounds)

    def order(self, tasks):
        keys = sorted({k for t in tasks if isinstance(t, Mapping) for k in t})
        if not keys or not self.warm:
            return None
        return morton_order([[_num(t.get(k)) if isinstance(t, Mapping) else math.nan for k in keys]
                             for t in tasks])

    def seed(self, tasks):
        return fold_seed(self, tasks) if self.warm else []

    def solve(self, state, task, memory):
        return state.solve(_values(task), memory if self.warm else None)


def fold_seed(job: Job, tasks: Sequence[Any]) -> list:
    """The special point of the first task (in chunk order) that can be located, located
    here once: every chunk starts from it (Newton's method from the seed instead of a full
    ``locate`` for each chunk's first task).  Empty if none of the first few is found."""
    try:
        state = job_state(job)
    except Exception:                # the chunks fail with this error, recorded there
        return []
    for task in tasks[:4]:
        try:
            return [state.find(_values(task))]
        except Exception:            # that task will fail in its chunk, recorded there
            continue
    return []


def _num(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _values(task) -> dict:
    if not isinstance(task, Mapping):
        raise OptionError(f"a fold task must be a dict of parameter values, got {_short(task)}")
    return dict(task)
