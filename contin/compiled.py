"""Disk cache of compiled CasADi functions.

The hot-path functions (Newton kernels, point data) are ``SX`` functions
that CasADi's virtual machine evaluates at once.  C code generated from
them and compiled with ``gcc -O1`` runs several times faster (measured: the
drill-string cycle's kernel 0.11 ms in the virtual machine, 0.017 ms compiled),
but compiling takes seconds, so it never happens in the foreground: on a cache
miss the virtual-machine function is used and a detached background worker
builds the shared library into the cache; later runs load it.

Safety rules of the cache (a damaged cache must never crash a run or change an
answer):

* every library ``KEY.so`` has a checksum file ``KEY.so.sha256``, verified before
  the library is loaded; a missing or wrong checksum discards the entry (one line
  on stderr) and the function is rebuilt;
* a new library is test-run in a child process (loaded and evaluated at fixed
  inputs, compared with the virtual-machine function) before it is published;
  one that crashes, hangs or gives other numbers is discarded and marked
  ``KEY.so.skip`` (never retried, the virtual machine serves);
* at most one compiler runs per cache folder: the worker holds an exclusive
  ``flock`` on ``compiler.flock`` for its whole life (the kernel releases it when
  the holder dies, so a dead holder's lock is taken over at once and a live one is
  never run beside); the file records the holder's pid and start time;
* ``gcc`` runs at low priority with bounded time (:data:`COMPILE_SECONDS`) and
  memory (:data:`COMPILE_MEMORY` address space, ``RLIMIT_AS``);
* generated code is kept small enough to compile in seconds: C files up to
  :data:`MAX_O1_BYTES` are compiled with ``-O1`` (measured: 1 MB in 10-12 s,
  300 MB), up to :data:`MAX_C_BYTES` with ``-O0`` (1 MB in 1.7 s), larger ones not
  at all (marked ``.skip``; the virtual machine serves).

Settings (environment):

``CONTIN_CACHE_DIR``
    Cache folder (default ``$XDG_CACHE_HOME/contin`` or ``~/.cache/contin``).
``CONTIN_COMPILE``
    ``background`` (default), ``sync`` (compile in the foreground and wait:
    benchmarks), ``off`` (never compile, never load).

The key of an entry hashes the model's symbolic content, the problem and
its options, the function's role, contin's own source and CasADi's version,
so a change of any of them misses the cache instead of loading stale code.

``contin cache info`` and ``contin cache clear`` show and empty the cache.
"""
from __future__ import annotations

import contextlib
import hashlib
import logging
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from typing import Callable

import casadi as ca
import numpy as np

#: One computation at a time per process: the problems' compiled functions evaluate into
#: shared buffers (threads calling the front door are serialised, not corrupted; callers
#: that evaluate problems directly hold it too)
LOCK = threading.RLock()

_SOURCE_HASH: str | None = None
_LOADED: dict[str, ca.Function] = {}
_WARNED: set[str] = set()
_DISCARDED: list[str] = []                # entries discarded by this process
_SPAWNED: list[subprocess.Popen] = []     # background workers this process started
CFLAGS = ["-shared", "-fPIC"]
#: C files up to this size are compiled with -O1, larger ones with -O0 (bytes)
MAX_O1_BYTES = 1_500_000
#: C files above this size are not compiled at all (bytes)
MAX_C_BYTES = 6_000_000
#: SX functions above this many instructions are not sent to the compiler at all: their C
#: code would exceed MAX_C_BYTES (at 20 bytes or more an instruction), and serialising them
#: for the worker costs seconds (a stiff segment's kernel with hundreds of steps)
MAX_INSTRUCTIONS = 400_000
#: wall-clock bound of one gcc run (s) and of the test run of its library
COMPILE_SECONDS = 120.0
CHECK_SECONDS = 60.0
#: address-space bound of one gcc run (bytes)
COMPILE_MEMORY = 2 * 1024 ** 3
#: the file the compiler's flock is held on (not ``*.lock``: it is never removed)
SLOT = "compiler.flock"
_log = logging.getLogger("contin")


def mode() -> str:
    m = os.environ.get("CONTIN_COMPILE", "background").strip().lower()
    return m if m in ("background", "sync", "off") else "background"


def user_cache(name: str, variable: str) -> Path:
    """``$variable`` if set, else ``$XDG_CACHE_HOME/name`` (default ``~/.cache/name``)."""
    d = os.environ.get(variable)
    if d:
        return Path(d)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / name


def cache_dir() -> Path:
    return user_cache("contin", "CONTIN_CACHE_DIR")


def source_hash() -> str:
    """Hash of the source that shapes compiled functions (flow maps, problems, test
    functions of bifurcations, this module) and CasADi's version: a change there
    invalidates the cache (the cache key does not look at the built expressions, so that
    a compiled function is found before they are built)."""
    global _SOURCE_HASH
    if _SOURCE_HASH is None:
        h = hashlib.sha256(ca.__version__.encode())
        root = Path(__file__).parent
        files = [root / "flow.py", root / "model.py", root / "compiled.py", root / "sensitivity.py"] + \
            sorted((root / "problems").glob("*.py")) + sorted((root / "bifurcations").rglob("*.py"))
        for f in files:
            h.update(f.name.encode())
            h.update(f.read_bytes())
        _SOURCE_HASH = h.hexdigest()[:16]
    return _SOURCE_HASH


def key_of(*parts: str) -> str:
    h = hashlib.sha256(source_hash().encode())
    for p in parts:
        h.update(b"\0" + p.encode())
    return "f" + h.hexdigest()[:24]


# ---------------------------------------------------------------------- checksums
def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _checksum_path(so: Path) -> Path:
    return so.with_name(so.name + ".sha256")


def verified(so: Path) -> bool:
    """Whether ``so`` matches the checksum recorded when it was published."""
    try:
        want = _checksum_path(so).read_text(encoding="ascii").split()[0]
        return file_sha256(so) == want
    except (OSError, IndexError, UnicodeDecodeError):
        return False


def _say(line: str) -> None:
    """One line on stderr (at most once per message and process)."""
    if line in _WARNED:
        return
    _WARNED.add(line)
    try:
        print(f"contin: {line}", file=sys.stderr, flush=True)
    except (OSError, ValueError):
        pass


def discard(so: Path, why: str) -> None:
    """Remove a damaged entry (library and checksum), saying so on stderr (the first one
    of a process: one line, however many entries are damaged)."""
    for f in (so, _checksum_path(so)):
        with contextlib.suppress(OSError):
            f.unlink()
    _DISCARDED.append(so.name)
    if len(_DISCARDED) == 1:
        _say(f"discarded damaged compiled-cache entry {so.name} ({why}); rebuilding it "
             f"(uncompiled until then)")


def _atomic_bytes(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


# ---------------------------------------------------------------------- the compiler slot
def _start_time(pid: int) -> str:
    """The start time of process ``pid`` (clock ticks since boot; '' where unknown)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[19]
    except (OSError, IndexError):
        return ""


def _open_slot(d: Path) -> int:
    return os.open(d / SLOT, os.O_RDWR | os.O_CREAT, 0o644)


def take_slot(d: Path, wait: float = 0.0) -> int | None:
    """The file descriptor holding the compiler slot of folder ``d``, or None if another
    live process holds it (after waiting up to ``wait`` seconds).  The lock lives as long
    as the descriptor (and the children that inherit it): the kernel releases it when its
    holder dies."""
    import fcntl
    fd = _open_slot(d)
    deadline = time.monotonic() + wait
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            break
        except BlockingIOError:
            if time.monotonic() >= deadline:
                os.close(fd)
                return None
            time.sleep(0.1)
    pid = os.getpid()
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{pid} {_start_time(pid)}\n".encode(), 0)
    return fd


def slot_holder(d: Path) -> tuple[int, str] | None:
    """(pid, start time) of the live process compiling in folder ``d``, or None."""
    import fcntl
    try:
        fd = os.open(d / SLOT, os.O_RDONLY)
    except OSError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            text = os.pread(fd, 100, 0).decode("ascii", "replace").split()
            try:
                return int(text[0]), text[1] if len(text) > 1 else ""
            except (IndexError, ValueError):
                return -1, ""
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


# ---------------------------------------------------------------------- loading
def _load(key: str, so: Path) -> ca.Function | None:
    """The verified library ``so``, or None (a damaged entry is discarded)."""
    if not verified(so):
        discard(so, "checksum mismatch" if _checksum_path(so).exists() else "no checksum")
        return None
    try:
        f = ca.external(key, str(so))
    except RuntimeError as e:
        discard(so, f"cannot be loaded: {str(e).splitlines()[0] if str(e) else 'error'}")
        return None
    _LOADED[key] = f
    return f


def cached(fn: ca.Function | Callable[[], ca.Function], *key_parts: str,
           name: str | None = None) -> ca.Function:
    """``fn`` itself, or its compiled twin from the disk cache when there is one.

    ``fn`` may be a function without arguments that builds the function (with ``name``
    given): then it is built only where no compiled twin is found (building the
    expressions of a large function costs more than loading its library).  The key
    parts must identify the function (the model's fingerprint, the problem, the
    options); contin's source hash is added.

    On a miss, starts (``background``) or runs (``sync``) the compilation for
    the next call; the result is numerically the same function.
    """
    m = mode()
    build = fn if not isinstance(fn, ca.Function) else (lambda: fn)
    if m == "off":
        return build()
    key = key_of(*key_parts, name if name is not None else fn.name())
    if key in _LOADED:
        return _LOADED[key]
    d = cache_dir()
    so = d / f"{key}.so"
    if so.exists():
        f = _load(key, so)
        if f is not None:
            return f
    fn = build()
    if so.with_name(so.name + ".skip").exists() or (
            fn.is_a("SXFunction") and fn.n_instructions() > MAX_INSTRUCTIONS):
        return fn
    try:
        d.mkdir(parents=True, exist_ok=True)
        ins = fn.mx_in() if fn.is_a("MXFunction") else fn.sx_in()    # composed kernels are MX
        serialised = lambda: ca.Function(key, ins, fn.call(ins)).serialize().encode()
        if m == "background" and (any(p.poll() is None for p in _SPAWNED)
                                  or slot_holder(d) is not None):
            # one compiler at a time: queued for the running worker (or the next one), so
            # that every function a command needs is compiled after its first run
            queued = d / f"{QUEUE_PREFIX}{key}.casadi"
            if not queued.exists():
                _atomic_bytes(queued, serialised())
            return fn
        src = d / f".{key}.{os.getpid()}.casadi"
        _atomic_bytes(src, serialised())
        proc = _spawn(d, key, src, wait=m == "sync")
        if proc is None:
            src.unlink(missing_ok=True)
            return fn
        # a build is pending: the mark names the worker (which rewrites and removes it;
        # it needs far longer to start than this takes)
        _marker(so).write_text(f"{proc.pid} {_start_time(proc.pid)}\n")
        _SPAWNED[:] = [p for p in _SPAWNED if p.poll() is None] + [proc]
        if m == "sync":
            proc.wait()
            if so.exists():
                f = _load(key, so)
                if f is not None:
                    return f
    except (OSError, RuntimeError) as e:  # a read-only or full cache, a broken library
        _log.info("cache unavailable (%s); continuing uncompiled", e)
    return fn


def _compiler() -> str | None:
    return shutil.which(os.environ.get("CC", "gcc")) or shutil.which("cc")


def _spawn(d: Path, key: str, src: Path, wait: bool) -> subprocess.Popen | None:
    """Start the worker that builds ``key`` from the serialised function ``src``."""
    if _compiler() is None:
        return None
    return subprocess.Popen(
        [sys.executable, "-m", "contin.compiled", "build", str(d), key, str(src),
         "wait" if wait else "nowait"],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        start_new_session=True, env={**os.environ, "CONTIN_COMPILE": "off"})


def _marker(so: Path) -> Path:
    return so.with_name(so.name + ".lock")


def _alive(pid: int, start: str) -> bool:
    if not Path(f"/proc/{pid}").exists():
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        except OSError:
            return True
        return True
    return not start or _start_time(pid) == start


#: Serialised functions waiting for a compiler (taken by the worker after its own build).
QUEUE_PREFIX = ".queue-"


def queued(d: Path) -> list[Path]:
    """Functions waiting in the queue of cache folder ``d``."""
    return sorted(d.glob(f"{QUEUE_PREFIX}*.casadi")) if d.is_dir() else []


def build_queue(d: Path) -> int:
    """Build every queued function of ``d`` (each claimed by renaming it first, so that two
    workers never build the same one)."""
    for q in queued(d):
        key = q.name[len(QUEUE_PREFIX):-len(".casadi")]
        mine = d / f".{key}.{os.getpid()}.casadi"
        try:
            os.rename(q, mine)
        except OSError:
            continue                # another worker took it
        build(d, key, mine, wait=True)
    return 0


def pending(d: Path) -> list[Path]:
    """Marks of builds started or running whose process is alive (with the queue while a
    worker runs that will take it)."""
    out = []
    for f in d.glob("*.so.lock") if d.is_dir() else []:
        try:
            pid, start = (f.read_text().split() + [""])[:2]
            if _alive(int(pid), start):
                out.append(f)
        except (OSError, ValueError):
            continue
    if out:
        out += queued(d)
    return out


def wait_for_compiler(d: Path | None = None, timeout: float = COMPILE_SECONDS + CHECK_SECONDS) -> bool:
    """Block until no compiler runs or is about to start in the cache folder (at most
    ``timeout`` s); True if none."""
    d = d or cache_dir()
    deadline = time.monotonic() + timeout
    while slot_holder(d) is not None or pending(d):
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.2)
    return True


# ---------------------------------------------------------------------- the worker
def _limits() -> None:                      # pragma: no cover - runs in the gcc child
    import resource
    with contextlib.suppress(OSError):
        os.nice(19)
    with contextlib.suppress(ValueError, OSError):
        resource.setrlimit(resource.RLIMIT_AS, (COMPILE_MEMORY, COMPILE_MEMORY))
    cpu = int(COMPILE_SECONDS) + 5
    with contextlib.suppress(ValueError, OSError):
        resource.setrlimit(resource.RLIMIT_CPU, (cpu, cpu))


def flags_for(size: int) -> list[str] | None:
    """gcc optimisation flags for a C file of ``size`` bytes (None: do not compile)."""
    if size <= MAX_O1_BYTES:
        return ["-O1"]
    if size <= MAX_C_BYTES:
        return ["-O0"]
    return None


def _run(cmd: list[str], timeout: float, limits: bool) -> tuple[bool, str]:
    """Run ``cmd`` in its own process group; kill the group after ``timeout`` s."""
    p = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, start_new_session=True,
                         preexec_fn=_limits if limits else None)
    try:
        _, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(OSError):
            os.killpg(p.pid, 9)
        p.wait()
        return False, f"timed out after {timeout:g} s"
    if p.returncode != 0:
        tail = err.decode("utf-8", "replace").strip().splitlines()[-1:] if err else []
        return False, f"exit {p.returncode}" + (f": {tail[0]}" if tail else "")
    return True, ""


def build(d: Path, key: str, src: Path, wait: bool) -> int:
    """Compile, test-run and publish ``key`` (the worker's job; see the module doc)."""
    so = d / f"{key}.so"
    skip = so.with_name(so.name + ".skip")
    marker = _marker(so)                    # visible sign of a build in progress
    with contextlib.suppress(OSError):
        marker.write_text(f"{os.getpid()} {_start_time(os.getpid())}\n")
    slot = take_slot(d, wait=COMPILE_SECONDS + CHECK_SECONDS if wait else 0.0)
    if slot is None:
        src.unlink(missing_ok=True)
        marker.unlink(missing_ok=True)
        return 0
    tmpdir = Path(tempfile.mkdtemp(prefix=f".build-{key}-", dir=d))
    try:
        if (so.exists() and verified(so)) or skip.exists():
            return 0
        fn = ca.Function.deserialize(src.read_text())
        cname = f"{key}_{os.getpid()}"
        cg = ca.CodeGenerator(cname, {"with_header": False})
        cg.add(fn)
        cg.generate(str(tmpdir) + os.sep)
        c_file = tmpdir / f"{cname}.c"
        size = c_file.stat().st_size
        flags = flags_for(size)
        if flags is None:
            skip.write_text(f"generated C code of {size} bytes is above {MAX_C_BYTES}\n")
            return 0
        tmp_so = tmpdir / f"{key}.so"
        ok, why = _run(["nice", "-n", "19", _compiler() or "gcc", *flags, *CFLAGS, str(c_file),
                        "-o", str(tmp_so), "-lm"], COMPILE_SECONDS, limits=True)
        if not ok:
            skip.write_text(f"gcc {' '.join(flags)} on {size} bytes: {why}\n")
            return 0
        ok, why = _run([sys.executable, "-m", "contin.compiled", "check", str(tmp_so), key,
                        str(src)], CHECK_SECONDS, limits=False)
        if not ok:
            skip.write_text(f"test run of the library failed: {why}\n")
            return 0
        digest = file_sha256(tmp_so)
        _atomic_bytes(_checksum_path(so), f"{digest}  {so.name}\n".encode())
        os.replace(tmp_so, so)
        return 0
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)
        src.unlink(missing_ok=True)
        marker.unlink(missing_ok=True)
        os.close(slot)


def check(so: Path, key: str, src: Path) -> int:
    """Load library ``so`` and compare it with the serialised function at fixed inputs
    (run in a child process: a library that crashes kills only the child)."""
    fn = ca.Function.deserialize(src.read_text())
    lib = ca.external(key, str(so))
    rng = np.random.default_rng(12345)
    for trial in range(3):
        args = [rng.uniform(0.5, 1.5, fn.size_in(i)) for i in range(fn.n_in())]
        for a, b in zip(lib(*args) if fn.n_out() > 1 else [lib(*args)],
                        fn(*args) if fn.n_out() > 1 else [fn(*args)]):
            a, b = np.array(a, float), np.array(b, float)
            if a.shape != b.shape:
                return 1
            same = (a == b) | (np.isnan(a) & np.isnan(b)) | \
                np.isclose(a, b, rtol=1e-9, atol=1e-12 * (1 + np.nanmax(np.abs(b), initial=0)))
            if not same.all():
                return 1
    return 0


# ---------------------------------------------------------------------- cache info / clear
def info(d: Path | None = None) -> dict:
    """What the cache folder holds: libraries, their size, skipped and damaged entries,
    the running compiler."""
    d = d or cache_dir()
    libs = sorted(d.glob("*.so")) if d.is_dir() else []
    damaged = [p.name for p in libs if not verified(p)]
    return {"folder": str(d), "libraries": len(libs),
            "bytes": sum(p.stat().st_size for p in libs),
            "skipped": len(list(d.glob("*.so.skip"))) if d.is_dir() else 0,
            "damaged": damaged, "compiler": slot_holder(d) if d.is_dir() else None}


def clear(d: Path | None = None) -> int:
    """Remove every entry (libraries, checksums, skip marks, leftovers); the number of
    files removed.  A compiler at work finishes its one library."""
    d = d or cache_dir()
    if not d.is_dir():
        return 0
    n = 0
    busy = {f.name for f in pending(d)}
    for pattern in ("*.so", "*.so.sha256", "*.so.skip", ".*.casadi", ".*.tmp", "*.c", "*.so.lock"):
        for f in d.glob(pattern):
            if f.name in busy:
                continue
            with contextlib.suppress(OSError):
                f.unlink()
                n += 1
    for f in d.glob(".build-*"):
        if slot_holder(d) is None:
            shutil.rmtree(f, ignore_errors=True)
    return n


class Evaluator:
    """Zero-copy evaluation of a function ``(u, p) -> one column`` (CasADi's buffer
    interface): about five times less call overhead than ``fn(u, p)``, which matters
    on the Newton hot path.  Returns a new dense numpy vector each call."""

    def __init__(self, fn: ca.Function) -> None:
        self._fn = fn
        self._buf, self._eval = fn.buffer()
        self._u = np.zeros(fn.nnz_in(0))
        self._p = np.zeros(fn.nnz_in(1))
        self._res = np.zeros(fn.nnz_out(0))
        self._rows = np.array(fn.sparsity_out(0).row(), dtype=np.intp)
        self._n = fn.size1_out(0)
        self._buf.set_arg(0, memoryview(self._u))
        self._buf.set_arg(1, memoryview(self._p))
        self._buf.set_res(0, memoryview(self._res))

    def __call__(self, u: np.ndarray, p: np.ndarray) -> np.ndarray:
        self._u[:] = u
        self._p[:] = p
        self._eval()
        out = np.zeros(self._n)
        out[self._rows] = self._res
        return out


def threads() -> int:
    """Threads a composed kernel's evaluation may use (:class:`PartsEvaluator`):
    ``CONTIN_THREADS`` if set to a positive integer, else the processors this process may
    run on, at most :data:`DEFAULT_THREADS` (a sweep's local workers run with one each)."""
    v = os.environ.get("CONTIN_THREADS", "").strip()
    if v.isdigit() and int(v) > 0:
        return int(v)
    try:
        cpus = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):           # pragma: no cover - not Linux
        cpus = os.cpu_count() or 1
    return max(1, min(DEFAULT_THREADS, cpus))


#: threads of a composed kernel's evaluation without CONTIN_THREADS (its parts each take
#: the steps once more: beyond two, the gain is smaller than the work added)
DEFAULT_THREADS = 2
_POOL: tuple | None = None


def _pool(workers: int):
    """This process's pool of kernel threads (a new one in a forked child, where the
    parent's threads do not exist)."""
    import concurrent.futures as cf
    global _POOL
    if _POOL is None or _POOL[0] != os.getpid() or _POOL[1]._max_workers < workers:
        _POOL = (os.getpid(), cf.ThreadPoolExecutor(max_workers=workers,
                                                    thread_name_prefix="contin-kernel"))
    return _POOL[1]


class PartsEvaluator:
    """:class:`Evaluator` of a composed kernel from its parts
    (:meth:`contin.problems.base.Problem.kernel_parts`): the flows' parts run side by side,
    one group of parts per thread (CasADi's calls release the interpreter's lock), and give
    the kernel's output bit for bit.  Whether that is faster than one call of the whole
    kernel depends on the kernel's size and on the machine (each part takes the steps once
    more; a thread's start costs): the first :data:`TRIALS` calls each way are timed, and
    the faster way serves from then on (the same numbers either way)."""

    #: timed calls of each way (after one untimed call of each)
    TRIALS = 2

    def __init__(self, fn: ca.Function, pre: ca.Function, groups: list, post: ca.Function) -> None:
        self._fn = fn               # the kernel it evaluates (System's cache checks it)
        self._pre, self._groups, self._post = pre, groups, post
        self._flows = 1 + max(k for g in groups for k, _ in g)
        self._whole = Evaluator(fn)
        self._calls = 0
        self._spent = [0.0, 0.0]    # the timed calls: whole, in parts
        self.split: bool | None = None      # the way chosen (None: still timing)

    def _run(self, group: list, st: list, p: ca.DM) -> list:
        q = st[-1]
        return [(k, fn(st[2 * k], st[2 * k + 1], q, p)) for k, fn in group]

    def parts(self, u: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The kernel's output from its parts, on threads."""
        u, p = ca.DM(u), ca.DM(p)
        st = self._pre(u, p)
        st = [st] if not isinstance(st, (list, tuple)) else st
        pool = _pool(len(self._groups) - 1)
        later = [pool.submit(self._run, g, st, p) for g in self._groups[1:]]
        done = [self._run(self._groups[0], st, p)] + [f.result() for f in later]
        parts: list[list] = [[] for _ in range(self._flows)]
        for group in done:
            for k, out in group:
                parts[k].append(out)
        args = [u, p]
        for outs in parts:
            args += [outs[0][0], outs[0][1], *[o[2] for o in outs]]
        return np.asarray(ca.densify(self._post(*args))).ravel()

    def __call__(self, u: np.ndarray, p: np.ndarray) -> np.ndarray:
        if self.split is not None:
            return self.parts(u, p) if self.split else self._whole(u, p)
        way = self._calls % 2
        t = time.perf_counter()
        out = self.parts(u, p) if way else self._whole(u, p)
        if self._calls >= 2:
            self._spent[way] += time.perf_counter() - t
        self._calls += 1
        if self._calls >= 2 * (self.TRIALS + 1):
            self.split = self._spent[1] < self._spent[0]
        return out


def _worker(argv: list[str]) -> int:        # pragma: no cover - runs in a child process
    if argv[:1] == ["build"] and len(argv) == 5:
        rc = build(Path(argv[1]), argv[2], Path(argv[3]), argv[4] == "wait")
        return rc or build_queue(Path(argv[1]))
    if argv[:1] == ["check"] and len(argv) == 4:
        return check(Path(argv[1]), argv[2], Path(argv[3]))
    print("usage: python -m contin.compiled build DIR KEY SRC wait|nowait | check SO KEY SRC",
          file=sys.stderr)
    return 2


if __name__ == "__main__":                  # pragma: no cover
    sys.exit(_worker(sys.argv[1:]))
