"""The disk cache of compiled functions (contin.compiled)."""
from __future__ import annotations

import shutil

import casadi as ca
import numpy as np
import pytest

from contin import compiled

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None,
                                reason="no C compiler")


def small_function() -> ca.Function:
    x = ca.SX.sym("x", 3)
    y = ca.vertcat(ca.sin(x[0]) * x[1], x[2] ** 3 - x[0])
    return ca.Function("small", [x], [y, ca.jacobian(y, x)])


def test_sync_compile_then_load(tmp_path, monkeypatch):
    monkeypatch.setenv("CONTIN_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("CONTIN_COMPILE", "sync")
    compiled._LOADED.clear()
    fn = small_function()
    out = compiled.cached(fn, "test", "small")
    assert out is not fn                       # the compiled twin
    assert len(list(tmp_path.glob("*.so"))) == 1
    assert not list(tmp_path.glob("*.c")) and not list(tmp_path.glob("*.lock"))
    x = np.array([0.3, -1.2, 2.0])
    for a, b in zip(out(x), fn(x)):
        assert np.array_equal(np.array(a), np.array(b))
    compiled._LOADED.clear()
    monkeypatch.setenv("CONTIN_COMPILE", "background")
    again = compiled.cached(fn, "test", "small")   # a new process would load the library
    assert again is not fn


def test_off_and_other_keys_miss(tmp_path, monkeypatch):
    monkeypatch.setenv("CONTIN_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("CONTIN_COMPILE", "off")
    fn = small_function()
    assert compiled.cached(fn, "test", "small") is fn
    assert compiled.key_of("a", "b") != compiled.key_of("a", "c")


def test_unwritable_cache_falls_back(tmp_path, monkeypatch, caplog):
    target = tmp_path / "file"
    target.write_text("not a folder")
    monkeypatch.setenv("CONTIN_CACHE_DIR", str(target / "sub"))
    monkeypatch.setenv("CONTIN_COMPILE", "background")
    compiled._LOADED.clear()
    fn = small_function()
    with caplog.at_level("INFO", logger="contin"):
        assert compiled.cached(fn, "test", "small2") is fn
    assert "cache unavailable" in caplog.text


def test_second_derivatives_match_finite_differences():
    from contin import continuation
    from contin.models import drillstring
    m = drillstring.pendulum()
    prob = continuation.problem(m, "stick-slip")
    i = m.index("Omega2")
    u = prob.guess(m.values)
    p = m.pvec(m.values)
    H = np.array(prob.second_derivatives((i,))(u, p))
    kern = prob.kernel((i,))
    n, d = prob.n, prob.n + 1

    def jac(y):
        q = p.copy()
        q[i] = y[-1]
        out = np.array(kern(y[:-1], q)).ravel()
        return out[n:n + n * d].reshape((n, d), order="F")

    y = np.concatenate([u, [p[i]]])
    for k in range(d):
        e = np.zeros(d)
        e[k] = 1e-6 * max(1.0, abs(y[k]))
        fd = (jac(y + e) - jac(y - e)) / (2 * e[k])
        for r in range(n):
            assert np.allclose(H[r].reshape(d, d)[:, k], fd[r], rtol=1e-5, atol=1e-6)


@pytest.mark.skipif(compiled._compiler() is None, reason="no C compiler")
def test_point_data_is_built_only_on_a_cache_miss(tmp_path, monkeypatch):
    """A problem builds its point-data function when first used; with its compiled twin in
    the cache, evaluating point data loads the library and never builds the expression (the
    CLI's warm path), and the numbers equal the virtual machine's."""
    from contin.models import drillstring
    from contin import IntegrationOptions
    from contin.problems.cycle import Cycle
    monkeypatch.setenv("CONTIN_CACHE_DIR", str(tmp_path))
    m = drillstring.pendulum()
    monkeypatch.setenv("CONTIN_COMPILE", "off")
    vm = Cycle(m, "stick-slip", IntegrationOptions())
    assert vm._pointdata is None                       # not built with the problem
    u = vm.guess(m.values)
    p = m.pvec(m.values)
    want = vm.batch_pointdata(u[None, :], p[None, :])
    assert vm._pointdata is not None and vm.pointdata is vm.pointdata   # built once
    monkeypatch.setenv("CONTIN_COMPILE", "sync")
    compiled._LOADED.clear()
    Cycle(m, "stick-slip", IntegrationOptions()).batch_pointdata(u[None, :], p[None, :])    # compiles it
    compiled._LOADED.clear()
    warm = Cycle(m, "stick-slip", IntegrationOptions())
    got = warm.batch_pointdata(u[None, :], p[None, :])
    assert warm._pointdata is None                     # loaded by name, not built
    for a, b in zip(got, want):
        assert np.allclose(a, b, rtol=1e-12, atol=1e-14)
