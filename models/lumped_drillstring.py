"""A lumped drill-string of ``N`` elements: the pendulum's bit behind a chain of springs.

The rotary table turns at the fixed speed ``Omega2``.  Between the table and the bit hang
``N`` torsional springs in series with ``N - 1`` pipe inertias between them; the last inertia
is the bit, with the pendulum's friction law (static ``Tbs``, dynamic ``Tbd``) and its
viscous damping ``c1`` on the absolute bit speed.  ``2N`` states: the twist of each spring
``phi1 .. phiN`` (``phiN`` is the bit's spring) and the speed of each inertia
``w1 .. wN`` (``wN`` is the bit speed).

Element laws, chosen so that the chain's static behaviour is the pendulum's:

* spring ``i`` carries ``T_e(theta) = N k1 theta + N**3 k2 theta**3``: ``N`` such springs
  in series, each twisted by ``phi/N``, carry ``k1 phi + k2 phi**3``, the pendulum's law
  (and the softening limit ``k2 >= -4 k1**3 / (27 Tbs**2)`` is the pendulum's);
* the bit has inertia ``J1`` and damping ``c1`` (the pendulum's values); the pipe has total
  inertia ``Jp`` split evenly over the ``N - 1`` interior inertias, no absolute damping;
* a dashpot ``N cs`` in parallel with each spring between two inertias (``N - 1`` of them;
  none between the table and the first inertia), on the relative speed.  It damps the
  pipe's internal modes so that the stick-slip cycle is attracting for every ``N``.

For ``N = 1`` there is no pipe inertia and no dashpot: the model *is* the pendulum of
:mod:`contin.models.drillstring` (same equations term by term, states ``[phi1, w1]`` =
``[phi, w]``; ``Jp`` and ``cs`` are declared but do not appear).

Sign conventions, as in :mod:`contin.models.drillstring` (``docs/model.md``):

``printed`` (default)
    Twist ``phi_i = theta_i - theta_{i-1}`` (inertia angle minus the angle of the one
    above, ``theta_0`` the table): ``phi_i' = w_i - w_{i-1}`` with ``w_0 = Omega2``.  Spring
    ``i`` pushes inertia ``i`` with ``-T_e(phi_i)`` and inertia ``i-1`` with ``+T_e(phi_i)``.
    Bit in slip: ``J1 wN' = Tbd - c1 wN - T_e(phiN) - D_N`` (``D_N`` its dashpot's torque);
    stick: ``wN' = 0``, ``phiN' = -w_{N-1}`` until ``T_e(phiN)`` has fallen to ``Tbs``.
    Requires ``Tbd > Tbs`` (defaults 2000, 4000).
``physical``
    Twist-up positive, ``psi_i = theta_{i-1} - theta_i``: every twist mirrored; bit in slip
    ``J1 wN' = T_e(psiN) - c1 wN - Tbd - D_N``; stick ``psiN' = w_{N-1}`` until
    ``T_e(psiN)`` has risen to ``Tbs``.  Requires ``Tbs > Tbd`` (defaults 4000, 2000).

For ``N = 1`` these are exactly the pendulum's two conventions (stick ``phi' = -Omega2`` /
``psi' = Omega2``).  The speeds ``w_i`` are the same physical speeds in both.

Objects: ``fixed-point`` (steady drilling: every speed ``Omega2``, every spring at the
bit's steady torque) and ``stick-slip`` (the cycle slip -> stick, started at the release
point); their meeting point is the non-smooth fold, labelled ``"fold"``.
"""
from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from contin import CycleObject, FixedPointObject, HybridModel, NoSolution, Parameter, ParameterError
from contin.models import drillstring
from contin.models.drillstring import CONVENTIONS, twist_at_torque

#: largest number of elements accepted (2 * N_MAX states)
N_MAX = 64


def _parameters(convention: str) -> list[Parameter]:
    tbs, tbd = (2000.0, 4000.0) if convention == "printed" else (4000.0, 2000.0)
    return [
        Parameter("J1", 374.0, "kg m^2", 0.0, 1e6, low_open=True, description="bit inertia"),
        Parameter("c1", 42.0, "N m s", 0.0, 1e5, low_open=True,
                  description="viscous damping on the absolute bit speed"),
        Parameter("k1", 473.0, "N m", 0.0, 1e6, low_open=True,
                  description="linear torsional stiffness of the whole string"),
        Parameter("k2", 0.0, "N m", -1e4, 1e4, description="cubic stiffness of the whole string"),
        Parameter("Omega2", 4.6, "rad/s", 0.0, 1e3, low_open=True, description="rotary-table speed"),
        Parameter("Tbs", tbs, "N m", 0.0, 1e7, low_open=True, description="static friction torque"),
        Parameter("Tbd", tbd, "N m", 0.0, 1e7, low_open=True, description="dynamic friction torque"),
        Parameter("Jp", 93.5, "kg m^2", 0.0, 1e6, low_open=True,
                  description="pipe inertia, split over the N-1 interior inertias (unused for N=1)"),
        Parameter("cs", 10.0, "N m s", 0.0, 1e5,
                  description="internal damping of the string: N*cs per dashpot (unused for N=1)"),
    ]


def _elements(N) -> int:
    if isinstance(N, (bool, np.bool_)) or not isinstance(N, (int, np.integer)):
        raise ParameterError(f"N (number of elements) must be an integer in [1, {N_MAX}], got {N!r}")
    if not 1 <= int(N) <= N_MAX:
        raise ParameterError(f"N (number of elements) = {N} is outside its allowed range [1, {N_MAX}]")
    return int(N)


def model(convention: str | None = None, N: int = 1, **values: float) -> HybridModel:
    """The lumped drill-string of ``N`` elements as a :class:`contin.HybridModel`.

    Parameters
    ----------
    convention : {"printed", "physical"} or None
        Sign convention (module docstring); None means ``"printed"``, the pendulum's default.
    N : int
        Number of elements (springs; ``N - 1`` pipe inertias plus the bit), 1 to ``N_MAX``.
    **values : float
        Base values overriding the defaults, e.g. ``k2=0.9``.
    """
    convention = "printed" if convention is None else convention
    if convention not in CONVENTIONS:
        raise ParameterError(f"convention must be one of {', '.join(CONVENTIONS)}, got {convention!r}")
    N = _elements(N)
    states = [f"phi{i}" for i in range(1, N + 1)] + [f"w{i}" for i in range(1, N + 1)]
    m = HybridModel("lumped_drillstring", states, _parameters(convention), variant=f"{convention},N={N}")
    phi = [m.x[i] for i in range(N)]
    w = [m.x[N + i] for i in range(N)]
    J1, c1, k1, k2, Om, Tbs, Tbd, Jp, cs = (
        m.p[n] for n in ("J1", "c1", "k1", "k2", "Omega2", "Tbs", "Tbd", "Jp", "cs"))
    printed = convention == "printed"
    s = 1.0 if printed else -1.0          # printed twist = s * (physical twist)

    def T_e(theta):
        return N * k1 * theta + N ** 3 * k2 * theta ** 3

    above = [Om] + w[:-1]                  # speed of what is above inertia i
    rel = [w[i] - above[i] for i in range(N)]
    # torque on inertia i from spring i (above it) and spring i+1 (below it); printed: spring
    # i pushes inertia i with -T_e(phi_i); physical: with +T_e(psi_i)
    spring = [-s * T_e(phi[i]) + (s * T_e(phi[i + 1]) if i + 1 < N else 0) for i in range(N)]
    # dashpots in parallel with springs 2..N (between inertias), torque on inertia i
    dash = [(-N * cs * rel[i] if i > 0 else 0) + (N * cs * rel[i + 1] if i + 1 < N else 0)
            for i in range(N)]
    inertia = [Jp / (N - 1)] * (N - 1) + [J1]
    dphi = [s * r for r in rel]            # printed phi' = w_i - w_{i-1}; physical mirrored
    dw = [(spring[i] + dash[i]) / inertia[i] for i in range(N - 1)]
    friction = Tbd if printed else -Tbd
    slip = dphi + dw + [(spring[-1] + dash[-1] + friction - c1 * w[-1]) / J1]
    stick = dphi[:-1] + [s * (0 * w[-1] - above[-1])] + dw + [0 * w[-1]]
    m.add_mode("slip", slip)
    m.add_mode("stick", stick)
    T_bit = T_e(phi[-1])
    if printed:
        m.add_surface("release", T_bit - Tbs, direction=-1, tangency_label="no-release",
                      description="bit spring torque has fallen to the static friction")
    else:
        m.add_surface("release", T_bit - Tbs, direction=+1, tangency_label="no-release",
                      description="bit spring torque has risen to the static friction")
    m.add_surface("stick", w[-1], direction=-1, tangency_label="fold", description="bit speed reaches zero")
    m.add_transition("slip", "stick", "stick")
    m.add_transition("stick", "release", "slip")
    m.add_observable("bit_speed", w[-1], "rad/s")
    m.add_observable("twist", phi[-1] * N, "rad")       # the bit spring's twist, as a whole string's
    m.add_observable("torque", T_bit, "N m")

    for condition in drillstring.pendulum("printed" if printed else "physical").constraints:
        m.add_constraint(condition.check)     # friction order, release point, extremes: the pendulum's

    def string_twist(torque: float, v: Mapping[str, float], what: str) -> float:
        """Twist of one element carrying ``torque`` (> 0): the string's twist over N."""
        t = twist_at_torque(torque, v["k1"], v["k2"])
        if t is None:
            raise NoSolution(f"no {what}: k1*phi + k2*phi^3 = {torque:g} has no positive root "
                             f"(k1={v['k1']:g}, k2={v['k2']:g})")
        return t / N

    def fixed_point(v: Mapping[str, float]) -> np.ndarray:
        # every inertia at Omega2; no absolute damping above the bit, so every spring carries
        # the bit's steady torque Tbd - c1 Omega2 (printed) / Tbd + c1 Omega2 (physical)
        torque = v["Tbd"] - s * v["c1"] * v["Omega2"]
        theta = math.copysign(string_twist(abs(torque), v, "steady state"), torque) if torque else 0.0
        return np.array([theta] * N + [v["Omega2"]] * N)

    def release(v: Mapping[str, float]) -> np.ndarray:
        # quasi-static stick: every spring at the release torque, the pipe's speeds falling
        # linearly from the table's to the stuck bit's; the engine simulates on from here
        theta = string_twist(v["Tbs"], v, "release point (stick-slip cycle)")
        speeds = [v["Omega2"] * (N - i) / N for i in range(1, N)] + [0.0]
        return np.array([theta] * N + speeds)

    m.add_object(FixedPointObject("fixed-point", "slip", fixed_point))
    m.add_object(CycleObject("stick-slip", ("slip", "stick"), release))
    return m.with_values(**values)
