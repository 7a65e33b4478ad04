"""Two threads calling the front door on the same model: serialised, never corrupted
(the compiled functions evaluate into shared buffers)."""
from __future__ import annotations

import threading

import numpy as np

from contin import continuation
from contin.models import drillstring


def test_two_threads_branch_the_same_model():
    m = drillstring.pendulum()
    ref = continuation.branch(m, "stick-slip", "Omega2", 4.0, 7.0)
    out, errors = {}, []

    def run(k):
        try:
            out[k] = continuation.branch(m, "stick-slip", "Omega2", 4.0, 7.0)
        except Exception as e:          # pragma: no cover - the failure this test catches
            errors.append(e)

    for _trial in range(3):
        threads = [threading.Thread(target=run, args=(k,)) for k in range(2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert not errors, errors
        for b in out.values():
            assert np.array_equal(b.P, ref.P) and np.array_equal(b.U, ref.U)
            assert b.special_points("fold")[0].value == ref.special_points("fold")[0].value
