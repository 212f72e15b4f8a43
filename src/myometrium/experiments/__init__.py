"""One module per paper figure group: profile -> tasks -> xarray results.

Nothing in the library imports this package; the CLI and the report do. Every module exposes
``FIGURES: dict[str, FigureSpec]``; :func:`all_figures` collects them.
"""

from __future__ import annotations

import importlib

from .base import FigureSpec, Profile, RunContext


def all_figures() -> dict[str, FigureSpec]:
    """Figure id -> spec, over every experiment module that is present
    (:func:`myometrium.experiments.registry.all_figures`). The registry is loaded by name, not
    imported here, so that adding a figure to it does not change the code hash of every stored
    result (:mod:`myometrium.runtime.codehash` reads this ``__init__`` for every task)."""
    return importlib.import_module(f"{__name__}.registry").all_figures()


__all__ = ["FigureSpec", "Profile", "RunContext", "all_figures"]
