"""The contract between experiments, the runtime, the CLI and the report."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import xarray as xr

#: Scales: "tiny" runs every figure in seconds (CI end-to-end test), "quick" all figures together
#: in under 15 minutes on a 2-core laptop, "paper" the paper's own scales.
PROFILES = ("tiny", "quick", "paper")


@dataclass(frozen=True)
class Profile:
    name: str = "quick"

    def __post_init__(self) -> None:
        from ..errors import ParameterError

        if self.name not in PROFILES:
            raise ParameterError("profile", f"one of {PROFILES}", self.name)

    def pick(self, tiny: Any, quick: Any, paper: Any) -> Any:
        """The value for this profile."""
        return {"tiny": tiny, "quick": quick, "paper": paper}[self.name]


@dataclass
class RunContext:
    """Where and how an experiment runs: result store, executor choice, progress."""

    out: Path
    workers: int = 2
    executor: str = "local"  # "local" (process pool) | "dask" | "serial"
    scheduler: str | None = None  # address of an existing Dask scheduler
    dask_local: int | None = None  # start a LocalCluster with this many workers
    progress: bool = True
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def store_dir(self) -> Path:
        return Path(self.out) / "store"


@dataclass(frozen=True)
class FigureSpec:
    """One paper figure: ``compute(profile, ctx) -> Dataset`` and ``plot(ds) -> matplotlib Figure``.

    ``compute`` must be deterministic given the profile (seeds fixed) and go through the runtime's
    result store so that a rerun resumes. ``plot`` only reads the Dataset, so figures can be redrawn
    without recomputing. ``claims(ds)`` returns report rows
    ``{"claim": str, "measured": str, "verdict": "holds"|"does not hold"|"not measurable at this scale"}``.
    """

    id: str
    title: str
    compute: Callable[[Profile, RunContext], xr.Dataset]
    plot: Callable[[xr.Dataset], Any]
    claims: Callable[[xr.Dataset], list[dict[str, str]]] | None = None
    depends: tuple[str, ...] = ()


def lazy(module: str, name: str) -> Callable[[xr.Dataset], Any]:
    """``myometrium.<module>.<name>`` as a function that imports it on first call.

    The figure registry names its plotting and claims functions this way, so that listing or
    computing figures imports neither matplotlib nor the claims modules (which read results and so
    sit above the experiments).
    """

    def call(ds: xr.Dataset) -> Any:
        import importlib

        return getattr(importlib.import_module(f"myometrium.{module}"), name)(ds)

    call.__name__ = name
    call.__qualname__ = name
    call.target = f"myometrium.{module}.{name}"  # what it resolves to (read by the registry's tests)
    return call


def run(tasks: list, ctx: RunContext, label: str) -> list[xr.Dataset]:
    """:func:`myometrium.runtime.run_tasks` (imported on call: the runtime sits above experiments)."""
    from ..runtime import run_tasks

    return run_tasks(tasks, ctx, label=label)


def realisation(tissue: Any, seed: int, m: int) -> Any:
    """Realisation ``m`` of the tissue parameters ``tissue`` under master ``seed``: the same (seed,
    m) gives the same tissue in every task and figure that asks (common random numbers across D,
    noise levels and ramps)."""
    from ..tissue import member_rng, realise_tissue

    return realise_tissue(tissue, member_rng(int(seed), int(m)))


def run_groups(ctx: RunContext, label: str, groups: list[list], extra: list | None = None):
    """Run several groups of tasks in ONE ``run_tasks`` call (so the executor parallelises across
    groups); each group's results are concatenated over ``member``.

    Returns (list of group Datasets, list of the ``extra`` tasks' Datasets, in order).
    """
    extra = list(extra or [])
    res = run([t for g in groups for t in g] + extra, ctx, label)
    out, i = [], 0
    for g in groups:
        out.append(xr.concat(res[i : i + len(g)], dim="member"))
        i += len(g)
    return out, res[i:]
