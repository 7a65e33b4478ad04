"""A harmonically forced mass-spring with Coulomb friction on a fixed floor, slipping both
ways (modes ``pos``/``neg``/``stick``; the velocity reversals ``cross_pos``/``cross_neg``
apply where the spring and forcing overcome static friction, ``|f| > Fs``).  ``Fa`` makes
the kinetic friction asymmetric (``Fa = 0``: the orbit ``slip2`` is symmetric under
``(x, u, th) -> (-x, -u, th + pi)``).  From tester 7's findings (coulomb.py, coulomba.py)."""
import math

import casadi as ca
import numpy as np

from contin import CycleObject, HybridModel, Parameter


def model(Fa: float = 0.0, **values) -> HybridModel:
    m = HybridModel("coulomb" if Fa == 0 else "coulomba", ["x", "u", "th"], [
        Parameter("k", 1.0, "", 0.0, 1e6, low_open=True),
        Parameter("c", 0.05, "", 0.0, 1e3),
        Parameter("F0", 1.0, "", 0.0, 1e3),
        Parameter("w", 0.6, "", 0.0, 1e3, low_open=True),
        Parameter("Fd", 0.2, "", 0.0, 1e3, low_open=True),
        Parameter("Fs", 0.25, "", 0.0, 1e3, low_open=True),
        Parameter("Fa", Fa, "", -1e3, 1e3),
    ])
    x, u, th = m.x[0], m.x[1], m.x[2]
    k, c, F0, w, Fd, Fs, Fa_ = (m.p[n] for n in ("k", "c", "F0", "w", "Fd", "Fs", "Fa"))
    f = F0 * ca.cos(th) - k * x
    sliding = Fs - ca.fabs(f)
    m.add_mode("pos", [u, -k * x - c * u + F0 * ca.cos(th) - Fd, w])
    m.add_mode("neg", [u, -k * x - c * u + F0 * ca.cos(th) + Fd - Fa_, w])
    m.add_mode("stick", [0 * x, 0 * u, w], holds={"sliding": sliding})
    m.add_surface("lock_pos", u, direction=-1, tangency_label="fold-pos", where=sliding)
    m.add_surface("cross_pos", u, direction=-1, tangency_label="rev-tangency-pos", where=-sliding)
    m.add_surface("lock_neg", u, direction=+1, tangency_label="fold-neg", where=sliding)
    m.add_surface("cross_neg", u, direction=+1, tangency_label="rev-tangency-neg", where=-sliding)
    m.add_surface("release_pos", f - Fs, direction=+1, tangency_label="no-release-pos")
    m.add_surface("release_neg", f + Fs, direction=-1, tangency_label="no-release-neg")
    m.add_surface("phase", th - math.pi, direction=+1)
    stuck = [x, 0 * u, th]
    m.add_transition("pos", "lock_pos", "stick", reset=stuck)
    m.add_transition("pos", "cross_pos", "neg")
    m.add_transition("neg", "lock_neg", "stick", reset=stuck)
    m.add_transition("neg", "cross_neg", "pos")
    m.add_transition("stick", "release_pos", "pos")
    m.add_transition("stick", "release_neg", "neg")
    for mode in ("pos", "neg", "stick"):
        m.add_transition(mode, "phase", mode, reset=[x, u, th - 2 * math.pi])
    m.add_object(CycleObject("slip2", segments=[("neg", "cross_neg"), ("pos", "cross_pos"),
                                                ("neg", "phase")],
                             guess=lambda v: np.array([-1.49917593, -0.20652584, -math.pi]),
                             detect=True))
    m.add_object(CycleObject("ss2", segments=[("neg", "lock_neg"), ("stick", "release_pos"),
                                              ("pos", "lock_pos"), ("stick", "release_neg"),
                                              ("neg", "phase")],
                             guess=lambda v: np.array([-0.60218789, -0.2117602, -math.pi]),
                             detect=True))
    return m.with_values(**values)
