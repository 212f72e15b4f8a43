"""One module per paper figure group: profile -> tasks -> xarray results.

Nothing in the library imports this package; the CLI and the report do. Every module exposes
``FIGURES: dict[str, FigureSpec]``; :func:`all_figures` collects them.
"""

from __future__ import annotations

import importlib

from .base import FigureSpec, Profile, RunContext

#: experiment modules, in the order the reproduction runs them
MODULES = (
    "single_cell",
    "phase_boundary",
    "noise",
    "slow_passage",
    "ews",
    "ehg",
    "bistable",
    "closed_loop",
    "optimal_gain",
    "combined",
)


def all_figures() -> dict[str, FigureSpec]:
    """Figure id -> spec, over every experiment module that is present."""
    out: dict[str, FigureSpec] = {}
    for name in MODULES:
        try:
            mod = importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"{__name__}.{name}":
                continue
            raise
        out.update(mod.FIGURES)
    return out


__all__ = ["FigureSpec", "Profile", "RunContext", "all_figures", "MODULES"]
