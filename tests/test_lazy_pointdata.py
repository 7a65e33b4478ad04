"""A branch's point data is computed when first read: the same numbers as computed at once."""
import numpy as np

from contin import continuation
from contin.models import drillstring


def test_point_data_on_first_use_matches_the_special_points():
    m = drillstring.pendulum()
    b = continuation.branch(m, "stick-slip", "Omega2", 4.8, 6.0)
    assert b._pointdata is not None                     # nothing read yet
    fold = b.special_points("fold")[0]
    alone = b.point_summary(fold.index)                 # one point, computed alone
    assert b._pointdata is not None
    assert alone == fold.summary
    assert len(b.stable) == len(b) and b.multipliers.shape[0] == len(b)
    assert b._pointdata is None                         # computed once, for every point
    assert b.point_summary(fold.index) == fold.summary
    assert set(b.summaries) == set(fold.summary)
    assert all(np.all(np.isfinite(v)) for v in b.summaries.values())
    again = continuation.branch(m, "stick-slip", "Omega2", 4.8, 6.0)
    d1, d2 = b.to_dict(), again.to_dict()
    assert d1 == d2
