"""The built-in model registry (models/__init__.py) that the command line uses."""
from __future__ import annotations

import importlib

import pytest

from contin import HybridModel, ParameterError
from contin import models

EXPECTED = {"drillstring": "drillstring", "impact": "impact", "belt": "belt",
            "drillstring-drive": "drillstring_drive", "drillstring-smooth": "drillstring_smooth"}


def test_builtin_names():
    assert models.BUILTIN == EXPECTED


@pytest.mark.parametrize("name", list(EXPECTED))
def test_factory_builds_each_model(name):
    make = models.factory(name)
    module = importlib.import_module(f"contin.models.{EXPECTED[name]}")
    assert make is module.model
    assert isinstance(module.CONVENTIONS, tuple)
    assert module.__doc__.splitlines()[0].strip()          # the one-line description
    m = make()
    assert isinstance(m, HybridModel) and m.name == name
    assert m.objects
    for conv in module.CONVENTIONS:
        assert make(conv).variant == conv
    if not module.CONVENTIONS:
        with pytest.raises(ParameterError, match="convention"):
            make("printed")
    else:
        with pytest.raises(ParameterError, match="convention"):
            make("sideways")


def test_factory_values_and_unknown_name():
    assert models.factory("impact")(A=0.3).values["A"] == 0.3
    with pytest.raises(ParameterError, match="A"):
        models.factory("impact")(A=-1.0)
    with pytest.raises(KeyError, match="nope"):
        models.factory("nope")
