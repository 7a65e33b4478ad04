"""Shared helpers of the numerical verification tests.

``reference`` (the independent closed form and brute-force simulator) lives next to the
tests and does not import contin; it is put on the path here so that the test modules
can ``import reference`` whatever pytest's import mode.
"""
import os
import sys

import pytest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from contin import continuation  # noqa: E402
from contin.models import drillstring  # noqa: E402


class BranchCache:
    """Compute every (convention, object, parameter, range, overrides) branch once per session."""

    def __init__(self):
        self._store = {}

    @staticmethod
    def _model(convention, values):
        m = drillstring.pendulum(convention=convention, **values)
        return m, (convention,) + tuple(sorted((k, float(v)) for k, v in m.values.items()))

    def follow(self, convention, param, start, stop, **values):
        m, mk = self._model(convention, values)
        key = ("follow", mk, param, start, stop)
        if key not in self._store:
            self._store[key] = continuation.follow(m, param, start=start, stop=stop)
        return self._store[key]

    def fold(self, convention, param, obj=None, **values):
        m, mk = self._model(convention, values)
        key = ("fold", mk, param, obj)
        if key not in self._store:
            self._store[key] = continuation.locate_fold(m, param, obj=obj)
        return self._store[key]


@pytest.fixture(scope="session")
def branches():
    """Session-wide cache of engine branches and located folds (each computed once)."""
    return BranchCache()
