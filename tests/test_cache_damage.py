"""A damaged compiled cache never crashes a run and never changes an answer.

Each damage is applied to a library the cache really built (``CONTIN_COMPILE=sync``);
the next process must notice it before loading (checksum), say so in one line on
stderr, use the virtual-machine function (same numbers) and rebuild the entry.  The
loading runs in a child process, so that a regression (a damaged library loaded after
all) shows as a failed test, not a crashed test run.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from contin import compiled

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None,
                                reason="no C compiler")

#: builds the test function, fetches it through the cache and prints what was used
CHILD = textwrap.dedent("""
    import json, sys
    import casadi as ca, numpy as np
    from contin import compiled
    x = ca.SX.sym("x", 3)
    y = ca.vertcat(ca.sin(x[0]) * x[1], x[2] ** 3 - x[0])
    fn = ca.Function("small", [x], [y, ca.jacobian(y, x)])
    got = compiled.cached(fn, "test", "damage")
    v = [np.array(a).ravel().tolist() for a in got(np.array([0.3, -1.2, 2.0]))]
    ref = [np.array(a).ravel().tolist() for a in fn(np.array([0.3, -1.2, 2.0]))]
    print(json.dumps({"compiled": got is not fn, "same": v == ref}))
""")


def child(cache: Path, compile_mode: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "CONTIN_CACHE_DIR": str(cache), "CONTIN_COMPILE": compile_mode}
    return subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True,
                          text=True, timeout=120)


def libraries(cache: Path) -> list[Path]:
    return sorted(cache.glob("*.so"))


@pytest.fixture
def built(tmp_path):
    """A cache folder holding one library built and published by the worker."""
    p = child(tmp_path, "sync")
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout) == {"compiled": True, "same": True}
    assert p.stderr == ""
    (so,) = libraries(tmp_path)
    assert compiled.verified(so)
    return tmp_path, so


def _zero_4k(so: Path) -> None:
    data = bytearray(so.read_bytes())
    start = min(4096, len(data) // 2)
    data[start:start + 4096] = bytes(min(4096, len(data) - start))
    so.write_bytes(bytes(data))


def _truncate(so: Path) -> None:
    so.write_bytes(so.read_bytes()[: so.stat().st_size // 2])


def _other_library(so: Path) -> None:
    # a valid shared library of another function at this entry's name
    other = Path(shutil.which("true") or "/bin/true")
    libc = next((p for p in ("/lib/x86_64-linux-gnu/libm.so.6", "/usr/lib/libm.so.6",
                             "/lib/aarch64-linux-gnu/libm.so.6") if Path(p).exists()), str(other))
    shutil.copyfile(libc, so)


def _garbage(so: Path) -> None:
    so.write_bytes(os.urandom(so.stat().st_size))


def _empty(so: Path) -> None:
    so.write_bytes(b"")


def _no_checksum(so: Path) -> None:
    so.with_name(so.name + ".sha256").unlink()


def _bad_checksum_file(so: Path) -> None:
    so.with_name(so.name + ".sha256").write_bytes(b"\xff\xfe not a checksum")


def _flipped_byte(so: Path) -> None:
    data = bytearray(so.read_bytes())
    data[len(data) // 3] ^= 0x01
    so.write_bytes(bytes(data))


DAMAGE = [_zero_4k, _truncate, _other_library, _garbage, _empty, _no_checksum,
          _bad_checksum_file, _flipped_byte]


@pytest.mark.parametrize("damage", DAMAGE, ids=[d.__name__.strip("_") for d in DAMAGE])
def test_damaged_library_is_discarded_and_rebuilt(built, damage):
    cache, so = built
    damage(so)
    p = child(cache, "background")
    assert p.returncode == 0, p.stderr            # no crash (SIGBUS/SIGSEGV would be < 0)
    assert json.loads(p.stdout) == {"compiled": False, "same": True}   # the VM, same numbers
    assert p.stderr.count("\n") == 1 and "discarded damaged compiled-cache entry" in p.stderr
    assert compiled.wait_for_compiler(cache, timeout=120)
    # the background rebuild published a good library again: the next run loads it silently
    (again,) = libraries(cache)
    assert compiled.verified(again)
    p = child(cache, "background")
    assert p.returncode == 0 and p.stderr == ""
    assert json.loads(p.stdout) == {"compiled": True, "same": True}


def test_damaged_libraries_of_a_real_run_give_the_same_answer(tmp_path):
    """The engine end to end: a fixed-point branch computed with a compiled cache, then every
    library zeroed in the middle: the same table, one line on stderr, exit 0."""
    from script_helpers import contin_script
    exe = contin_script()
    argv = [exe, "branch", "drillstring", "--param", "Omega2", "--from", "4", "--to", "4.5",
            "--object", "fixed-point"]
    env = {**os.environ, "CONTIN_CACHE_DIR": str(tmp_path), "CONTIN_COMPILE": "sync"}
    clean = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=180)
    assert clean.returncode == 0, clean.stderr
    libs = libraries(tmp_path)
    assert len(libs) >= 2                          # the kernel and the point data
    for so in libs:
        _zero_4k(so)
    env["CONTIN_COMPILE"] = "background"
    damaged = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=180)
    assert damaged.returncode == 0, damaged.stderr
    assert damaged.stdout == clean.stdout
    assert damaged.stderr.count("\n") == 1 and "discarded damaged" in damaged.stderr
    assert compiled.wait_for_compiler(tmp_path, timeout=120)


# ---------------------------------------------------------------------- the compiler slot
HOLDER = textwrap.dedent("""
    import fcntl, os, sys, time
    fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT)
    fcntl.flock(fd, fcntl.LOCK_EX)
    os.pwrite(fd, f"{os.getpid()} x\\n".encode(), 0)
    print("held", flush=True)
    time.sleep(120)
""")


def test_live_holder_is_never_run_beside_and_dead_one_is_taken_over(tmp_path, monkeypatch):
    monkeypatch.setenv("CONTIN_CACHE_DIR", str(tmp_path))
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(tmp_path / compiled.SLOT)],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline() == "held\n"
        assert compiled.slot_holder(tmp_path)[0] == holder.pid
        assert compiled.take_slot(tmp_path) is None          # never a second compiler
        # a worker started now gives up without compiling
        src = tmp_path / ".k.casadi"
        src.write_text("unused")
        assert compiled.build(tmp_path, "k", src, wait=False) == 0
        assert not libraries(tmp_path) and not src.exists()
        monkeypatch.setenv("CONTIN_COMPILE", "background")
        compiled._LOADED.clear()
        compiled._SPAWNED.clear()
        fn = _small()
        assert compiled.cached(fn, "test", "live-holder") is fn
        # no second compiler: the function waits in the queue for the running one
        assert not compiled._SPAWNED
        assert [q.name for q in tmp_path.glob(".*.casadi")] == [q.name for q in compiled.queued(tmp_path)]
        assert len(compiled.queued(tmp_path)) == 1
        assert compiled.cached(fn, "test", "live-holder") is fn     # queued once
        assert len(compiled.queued(tmp_path)) == 1
    finally:
        holder.kill()
        holder.wait()
    # the holder died (SIGKILL, no clean-up): its lock file is still there but not held
    assert (tmp_path / compiled.SLOT).read_text().startswith(f"{holder.pid} ")
    assert compiled.slot_holder(tmp_path) is None
    fd = compiled.take_slot(tmp_path)
    assert fd is not None
    assert compiled.slot_holder(tmp_path)[0] == os.getpid()     # taken over, held by us now
    os.close(fd)


def test_queued_functions_are_built_by_the_next_worker(tmp_path, monkeypatch):
    """Functions missed while a compiler runs are queued; a worker builds its own function,
    then the queue (each entry claimed by a rename), and leaves nothing behind."""
    monkeypatch.setenv("CONTIN_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("CONTIN_COMPILE", "background")
    compiled._LOADED.clear()
    compiled._SPAWNED.clear()
    import casadi as ca
    x = ca.SX.sym("x", 2)
    fns = [ca.Function(f"tiny{k}", [x], [ca.vertcat(x[0] * x[1] + k, ca.exp(x[0]))]) for k in range(2)]
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(tmp_path / compiled.SLOT)],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline() == "held\n"
        for k, f in enumerate(fns):
            assert compiled.cached(f, "test", f"queue{k}") is f
        assert len(compiled.queued(tmp_path)) == 2
    finally:
        holder.kill()
        holder.wait()
    assert compiled.build_queue(tmp_path) == 0
    assert len(libraries(tmp_path)) == 2 and not compiled.queued(tmp_path)
    compiled._LOADED.clear()
    for k, f in enumerate(fns):
        lib = compiled.cached(f, "test", f"queue{k}")
        assert lib is not f and float(lib([0.5, 2.0])[0]) == 1.0 + k


def test_sync_build_leaves_no_compiler_and_no_leftovers(tmp_path, monkeypatch):
    monkeypatch.setenv("CONTIN_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("CONTIN_COMPILE", "sync")
    compiled._LOADED.clear()
    fn = _small()
    assert compiled.cached(fn, "test", "leftovers") is not fn
    assert compiled.slot_holder(tmp_path) is None
    names = sorted(p.name for p in tmp_path.iterdir())
    assert [n for n in names if not (n.endswith(".so") or n.endswith(".so.sha256")
                                     or n == compiled.SLOT)] == []


def _small():
    import casadi as ca
    x = ca.SX.sym("x", 2)
    return ca.Function("tiny", [x], [ca.vertcat(x[0] * x[1], ca.exp(x[0]))])


def test_compiler_time_is_bounded():
    t0 = time.monotonic()
    ok, why = compiled._run(["sh", "-c", "sleep 30 & sleep 30"], timeout=1.0, limits=True)
    assert not ok and "timed out" in why
    assert time.monotonic() - t0 < 20


def test_compiler_memory_is_bounded():
    code = f"bytearray({compiled.COMPILE_MEMORY + 2**30})"
    ok, why = compiled._run([sys.executable, "-c", code], timeout=60, limits=True)
    assert not ok and why.startswith("exit 1")


def test_optimisation_by_size():
    assert compiled.flags_for(1000) == ["-O1"]
    assert compiled.flags_for(compiled.MAX_O1_BYTES + 1) == ["-O0"]
    assert compiled.flags_for(compiled.MAX_C_BYTES + 1) is None


def test_oversized_code_is_not_compiled(tmp_path, monkeypatch):
    monkeypatch.setattr(compiled, "MAX_C_BYTES", 10)
    monkeypatch.setattr(compiled, "MAX_O1_BYTES", 5)
    src = tmp_path / ".big.casadi"
    src.write_text(_small().serialize())
    assert compiled.build(tmp_path, "big", src, wait=False) == 0
    assert not libraries(tmp_path)
    assert "above 10" in (tmp_path / "big.so.skip").read_text()


def test_test_run_refuses_a_library_with_other_numbers(tmp_path, monkeypatch):
    """A library that loads but computes something else is never published."""
    import casadi as ca
    monkeypatch.setenv("CONTIN_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("CONTIN_COMPILE", "sync")
    compiled._LOADED.clear()
    x = ca.SX.sym("x", 2)
    a = compiled.cached(ca.Function("tiny", [x], [x[0] * x[1]]), "test", "a")
    (so,) = libraries(tmp_path)
    key = so.stem
    other = tmp_path / ".other.casadi"
    other.write_text(ca.Function(key, [x], [x[0] + x[1]]).serialize())
    assert compiled.check(so, key, other) == 1
    same = tmp_path / ".same.casadi"
    same.write_text(ca.Function(key, [x], [x[0] * x[1]]).serialize())
    assert compiled.check(so, key, same) == 0
    assert a is not None


def test_cache_info_and_clear(built, capsys, monkeypatch):
    from contin import cli
    cache, so = built
    monkeypatch.setenv("CONTIN_CACHE_DIR", str(cache))
    monkeypatch.setenv("CONTIN_FIGURES_CACHE", str(cache / "figs"))
    assert cli.main(["cache", "info"]) == 0
    out = capsys.readouterr().out
    assert str(cache) in out and "1 compiled librar" in out and "no compiler running" in out
    _zero_4k(so)
    assert cli.main(["cache", "info"]) == 0
    assert "1 without a valid checksum" in capsys.readouterr().out
    assert cli.main(["cache", "clear"]) == 0
    out = capsys.readouterr().out
    assert "removed" in out
    assert not libraries(cache) and not list(cache.glob("*.sha256"))
