"""An equilibrium of a mode is an equilibrium of the system only inside the mode's region.

A mass on a spring that meets a second, stiffer spring at x = g: mode ``free`` for x < g,
mode ``contact`` for x > g.  In closed form the free mode's equilibrium x = F / k exists for
F < k g only, the contact mode's x = (F + k2 g) / (k + k2) for F > k g only: both reach the
surface x = g at F = k g (a boundary equilibrium).  Before the fixed-point problem watched its
mode's exits, both branches went on through F = k g with points of the wrong vector field.
"""
from __future__ import annotations

import numpy as np
import pytest

from contin import FixedPointObject, HybridModel, Parameter, continuation
from contin.errors import NoSolution, ParameterError


def spring(holds: bool = False, exits: bool = True, **values) -> HybridModel:
    m = HybridModel("pwl-spring", ["x", "v"], [
        Parameter("F", 0.5, "", -10, 10), Parameter("k", 1.25, "", 0, 10, low_open=True),
        Parameter("k2", 10.0, "", 0, 100), Parameter("g", 0.8, "", 0, 10),
        Parameter("c", 0.2, "", 0, 10)])
    x, v = m.x[0], m.x[1]
    F, k, k2, g, c = (m.p[n] for n in ("F", "k", "k2", "g", "c"))
    m.add_mode("free", [v, F - k * x - c * v], holds={"short": g - x} if holds else None)
    m.add_mode("contact", [v, F - k * x - k2 * (x - g) - c * v])
    if exits:
        m.add_surface("touch", x - g, +1)
        m.add_surface("leave", x - g, -1)
        m.add_transition("free", "touch", "contact")
        m.add_transition("contact", "leave", "free")
    m.add_observable("pos", x)
    m.add_object(FixedPointObject("eq-free", "free", lambda p: np.array([p["F"] / p["k"], 0.0])))
    m.add_object(FixedPointObject("eq-contact", "contact", lambda p: np.array(
        [(p["F"] + p["k2"] * p["g"]) / (p["k"] + p["k2"]), 0.0])))
    return m.with_values(**values) if values else m


K, G = 1.25, 0.8           # the boundary equilibrium at F = k g = 1


def test_free_equilibrium_ends_where_it_reaches_its_exit():
    m = spring()
    b = continuation.branch(m, "eq-free", "F", 0.5, 2.0)
    assert b.values()[-1] == pytest.approx(K * G, abs=1e-10)
    sp = [s for s in b.special if s.label == "boundary:touch"]
    assert len(sp) == 1 and sp[0].value == pytest.approx(K * G, abs=1e-10)
    # every point is the free mode's equilibrium inside the free region
    x = b.summary("pos_max")
    assert np.all(x <= G + 1e-10)
    assert np.allclose(x, b.values() / K, atol=1e-12)


def test_contact_equilibrium_ends_where_it_reaches_its_exit():
    m = spring(F=2.0)
    b = continuation.branch(m, "eq-contact", "F", 2.0, 0.0)
    assert b.values()[-1] == pytest.approx(K * G, abs=1e-10)
    assert [s.label for s in b.special if s.kind == "non-smooth"] == ["boundary:leave"]
    assert np.all(b.summary("pos_max") >= G - 1e-10)


def test_start_outside_the_region_is_refused_as_virtual():
    with pytest.raises(NoSolution, match="virtual.*touch"):
        continuation.branch(spring(F=1.5), "eq-free", "F", 1.5, 2.0)


def test_a_condition_the_mode_holds_bounds_its_equilibria_too():
    # no exits at all: the holds condition alone (g - x >= 0) ends the branch
    m = spring(holds=True, exits=False)
    b = continuation.branch(m, "eq-free", "F", 0.5, 2.0)
    assert b.values()[-1] == pytest.approx(K * G, abs=1e-10)
    assert [s.label for s in b.special if s.kind == "non-smooth"] == ["short"]


def test_located_boundary_equilibrium():
    sp = continuation.locate(spring(), "F", "boundary:touch", obj="eq-free")
    assert sp.value == pytest.approx(K * G, abs=1e-11)


def test_a_virtual_equilibrium_is_no_attractor():
    from contin import studies
    with pytest.raises(ParameterError, match="virtual"):
        studies._attractors(spring(F=1.5), [{"kind": "equilibrium", "object": "eq-free",
                                             "tol": 1e-3, "name": "rest"}], {**spring().values, "F": 1.5})
