"""A small disk cache for the figures' computations.

Every expensive result (branches, fold curves, orbits, basin maps) is a plain
picklable value computed by a function of :mod:`figures.data`.  Its key hashes
the function's name and arguments together with the source of ``contin/``,
``models/`` and ``figures/data.py``, so any change of the engine, the model or
the computations misses the cache instead of reusing stale numbers.

Location: ``--cache DIR``, else ``$CONTIN_FIGURES_CACHE``, else
``$XDG_CACHE_HOME/contin-figures`` (``~/.cache/contin-figures``).

Each file starts with a format line and the SHA-256 of the pickle that follows; a file
whose checksum does not match (truncated, overwritten, zeroed) is never unpickled: it
is removed with one line on stderr and recomputed.
"""
from __future__ import annotations

import functools
import hashlib
import os
import pickle
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
_SOURCES = None
_STATE = {"dir": None, "enabled": True, "hits": 0, "misses": 0}


def default_dir() -> Path:
    from contin.compiled import user_cache
    return user_cache("contin-figures", "CONTIN_FIGURES_CACHE")


def configure(directory: str | os.PathLike | None = None, enabled: bool = True) -> None:
    _STATE["dir"] = Path(directory) if directory else default_dir()
    _STATE["enabled"] = enabled


def settings() -> tuple[Path, bool]:
    if _STATE["dir"] is None:
        configure()
    return _STATE["dir"], _STATE["enabled"]


def source_hash() -> str:
    """Hash of the engine, the model and the figures' computations."""
    global _SOURCES
    if _SOURCES is None:
        h = hashlib.sha256()
        files = sorted((ROOT / "contin").rglob("*.py")) + sorted((ROOT / "models").rglob("*.py"))
        files.append(ROOT / "figures" / "data.py")
        for f in files:
            if f.name == "cli.py":
                continue
            h.update(str(f.relative_to(ROOT)).encode())
            h.update(f.read_bytes())
        _SOURCES = h.hexdigest()[:16]
    return _SOURCES


def cached(fn=None, *, engine: bool = True):
    """Memoise ``fn`` on disk, keyed by its name, its arguments and :func:`source_hash`
    (``engine=False``: a computation that does not use contin, e.g. a scipy reference,
    keyed without it; its own source must then be among its arguments)."""
    if fn is None:
        return lambda f: cached(f, engine=engine)

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        directory, enabled = settings()
        if not enabled:
            return fn(*args, **kwargs)
        text = repr((fn.__name__, args, sorted(kwargs.items()), source_hash() if engine else "no engine"))
        key = hashlib.sha256(text.encode()).hexdigest()[:24]
        path = directory / f"{fn.__name__}-{key}.pkl"
        found = _read(path)
        if found is not None:
            _STATE["hits"] += 1
            return found[0]
        value = fn(*args, **kwargs)
        _STATE["misses"] += 1
        try:
            directory.mkdir(parents=True, exist_ok=True)
            payload = pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL)
            fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=directory)
            with os.fdopen(fd, "wb") as fh:
                fh.write(MAGIC + hashlib.sha256(payload).hexdigest().encode() + b"\n" + payload)
            os.replace(tmp, path)
        except OSError:
            pass          # a read-only cache must not stop the figures
        return value
    return wrapper


#: first line of a cached result; the second is the SHA-256 of the pickle that follows
MAGIC = b"contin-figures-cache 1\n"


def _read(path: Path):
    """``(value,)`` of a cached result whose checksum matches, else None; a damaged file
    (wrong checksum, truncated, another format) is removed with one line on stderr and
    recomputed by the caller."""
    try:
        data = path.read_bytes()
    except OSError:
        return None
    head, digest, payload = data[:len(MAGIC)], data[len(MAGIC):len(MAGIC) + 64], data[len(MAGIC) + 65:]
    if head == MAGIC and hashlib.sha256(payload).hexdigest().encode() == digest:
        try:
            return (pickle.loads(payload),)
        except Exception:             # a pickle of classes that changed: recompute
            pass
    try:
        path.unlink()
    except OSError:
        pass
    if not _STATE.get("warned"):
        _STATE["warned"] = True
        print(f"figures: discarded damaged cached result {path.name}; recomputing it",
              file=sys.stderr, flush=True)
    return None


def stats() -> dict[str, int]:
    return {"hits": _STATE["hits"], "misses": _STATE["misses"]}
