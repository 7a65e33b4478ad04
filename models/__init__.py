"""Model definitions built with contin's public API (installed as ``contin.models``).

``BUILTIN`` maps each built-in model's command-line name to its module; :func:`factory` gives
the module's ``model(convention=None, **values)`` function.  Every model module defines
``model`` and ``CONVENTIONS`` (the names ``convention`` accepts, empty if none), and the first
line of its docstring describes it.
"""
from __future__ import annotations

import importlib
from typing import Callable

BUILTIN: dict[str, str] = {
    "drillstring": "drillstring",
    "impact": "impact",
    "belt": "belt",
    "drillstring-drive": "drillstring_drive",
    "drillstring-smooth": "drillstring_smooth",
}


def factory(name: str) -> Callable[..., "HybridModel"]:  # noqa: F821 - contin.HybridModel
    """The ``model`` function of built-in model ``name`` (its module is imported now).

    Raises
    ------
    KeyError
        ``name`` is not a built-in model (the message lists them).
    """
    if name not in BUILTIN:
        raise KeyError(f"unknown model {name!r}; built-in: {', '.join(BUILTIN)}")
    return importlib.import_module(f"{__name__}.{BUILTIN[name]}").model
