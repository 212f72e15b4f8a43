"""The registry of the experiment modules: which modules hold figures, in the order the
reproduction runs them, and :func:`all_figures` that collects their ``FIGURES``.

It lives apart from the package's ``__init__`` because its module list changes whenever a figure is
added: every stored result is keyed by the code its task can run (:mod:`myometrium.runtime.codehash`,
which counts the ``__init__`` of every package above a module), and no task calls the registry.
``myometrium.experiments.all_figures`` loads it by name.
"""

from __future__ import annotations

import importlib

from .base import FigureSpec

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
    "pathways",
)


def all_figures() -> dict[str, FigureSpec]:
    """Figure id -> spec, over every experiment module that is present."""
    out: dict[str, FigureSpec] = {}
    for name in MODULES:
        try:
            mod = importlib.import_module(f"{__package__}.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"{__package__}.{name}":
                continue
            raise
        out.update(mod.FIGURES)
    return out


__all__ = ["MODULES", "all_figures"]
