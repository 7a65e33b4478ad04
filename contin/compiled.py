"""Disk cache of compiled CasADi functions.

The hot-path functions (Newton kernels, point data) are ``SX`` functions
that CasADi's virtual machine evaluates at once.  C code generated from
them and compiled with ``gcc -O1`` runs several times faster, but compiling
takes seconds, so it never happens in the foreground: on a cache miss the
virtual-machine function is used and a detached background ``gcc`` writes
the shared library into the cache; later runs load it.

Settings (environment):

``CONTIN_CACHE_DIR``
    Cache folder (default ``$XDG_CACHE_HOME/contin`` or ``~/.cache/contin``).
``CONTIN_COMPILE``
    ``background`` (default), ``sync`` (compile in the foreground and wait:
    benchmarks), ``off`` (never compile, never load).

The key of an entry hashes the model's symbolic content, the problem and
its options, the function's role, contin's own source and CasADi's version,
so a change of any of them misses the cache instead of loading stale code.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import logging
import time
from pathlib import Path

import casadi as ca
import numpy as np

_SOURCE_HASH: str | None = None
_LOADED: dict[str, ca.Function] = {}
CFLAGS = ["-O1", "-shared", "-fPIC"]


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
    """Hash of the source that shapes compiled functions (flow maps, problems, this
    module) and CasADi's version: a change there invalidates the cache."""
    global _SOURCE_HASH
    if _SOURCE_HASH is None:
        h = hashlib.sha256(ca.__version__.encode())
        root = Path(__file__).parent
        files = [root / "flow.py", root / "model.py", root / "compiled.py"] + \
            sorted((root / "problems").glob("*.py"))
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


def _compile(c_file: Path, so_file: Path, slot: Path) -> subprocess.Popen | None:
    cc = shutil.which(os.environ.get("CC", "gcc")) or shutil.which("cc")
    if cc is None:
        return None
    tmp = so_file.with_name(f".{so_file.name}.{os.getpid()}.tmp")
    # compile to a temporary name, then rename: a reader never sees a partial library;
    # at low priority, and releasing the machine-wide compile slot at the end
    script = (f'nice -n 19 "{cc}" {" ".join(CFLAGS)} "{c_file}" -o "{tmp}" -lm && '
              f'mv -f "{tmp}" "{so_file}"; rm -f "{c_file}" "{tmp}" "{so_file}.lock" "{slot}"')
    return subprocess.Popen(["sh", "-c", script], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)


def _take(lock: Path, stale: float = 600.0) -> bool:
    """Create ``lock`` exclusively; a lock older than ``stale`` seconds is broken."""
    try:
        os.close(os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
        return True
    except FileExistsError:
        try:
            if time.time() - lock.stat().st_mtime > stale:
                lock.unlink()
        except OSError:
            pass
        return False


def cached(fn: ca.Function, *key_parts: str) -> ca.Function:
    """``fn`` itself, or its compiled twin from the disk cache when there is one.

    On a miss, starts (``background``) or runs (``sync``) the compilation for
    the next call; the result is numerically the same function.
    """
    m = mode()
    if m == "off":
        return fn
    key = key_of(*key_parts, fn.name(), str(fn.n_instructions()))
    if key in _LOADED:
        return _LOADED[key]
    d = cache_dir()
    so = d / f"{key}.so"
    if so.exists():
        try:
            f = ca.external(key, str(so))
            _LOADED[key] = f
            return f
        except RuntimeError:
            try:
                so.unlink()
            except OSError:
                pass
    taken: list[Path] = []           # locks this call holds until the compiler owns them
    try:
        d.mkdir(parents=True, exist_ok=True)
        lock = d / f"{key}.so.lock"
        slot = d / "compiling.lock"      # one compilation at a time per cache folder
        if m == "background":
            if not _take(slot):
                return fn
            taken.append(slot)
        if not _take(lock):
            return fn
        taken.append(lock)
        renamed = ca.Function(key, fn.sx_in(), fn.call(fn.sx_in()))
        cname = f"{key}_{os.getpid()}"      # a C identifier; the file is cname.c
        c_path = Path(d / f"{cname}.c")
        taken.append(c_path)
        cg = ca.CodeGenerator(cname, {"with_header": False})
        cg.add(renamed)
        cg.generate(str(d) + os.sep)
        # the shell script removes the C file and the locks it is given when it ends
        proc = _compile(c_path, so, slot if m == "background" else lock)
        if proc is None:
            return fn
        taken.clear()
        if m == "sync":
            proc.wait()
            lock.unlink(missing_ok=True)
            if so.exists():
                f = ca.external(key, str(so))
                _LOADED[key] = f
                return f
    except (OSError, RuntimeError) as e:  # a read-only or full cache, a broken library
        logging.getLogger("contin").info("cache unavailable (%s); continuing uncompiled", e)
    finally:
        for f in taken:
            try:
                f.unlink()
            except OSError:
                pass
    return fn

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
