"""The kernels the engine can run a batch with, as objects in one registry.

Each backend says what it is called, which lattices it can run, when ``backend="auto"`` takes it,
what work space it needs and how it advances the batch by one chunk. The engine asks the registry
(:func:`select`); analysis and experiments never name a kernel. Every backend gives the same bits:
they evaluate the same per-site expressions (:mod:`myometrium.kernels.rk4`) in the same order.

Adding a kernel is one module under ``kernels/`` and one entry in :data:`REGISTRY`. A kernel is
called as ``advance(run, chunk, ...)`` with the run's arrays (:class:`.kernels.layout.RunArrays`,
built once) and the chunk's arguments (:class:`.kernels.layout.ChunkArgs`).
"""

from __future__ import annotations

import functools
import importlib.util
import os
from abc import ABC, abstractmethod

import numpy as np

from .errors import ParameterError, UnsupportedModelError
from .kernels import cell as C
from .kernels import lattice as K
from .kernels import sweep as SW
from .kernels.layout import S_GAIN, S_TREL, ChunkArgs, RunArrays

__all__ = [
    "CPU_ONLY",
    "CUDA_MIN_SITES",
    "REGISTRY",
    "ROWS_MIN_L",
    "AbstractBackend",
    "cuda_unavailable",
    "gpu_present",
    "names",
    "per_site_gain",
    "select",
]

#: Smallest L at which ``"auto"`` splits the rows of one member across threads ("sweep-rows").
#: Per step the bands pay two parallel-region launches and the copy of the rows they defer, which
#: small lattices do not repay: one member on two threads against the whole-member sweep on one
#: (Intel Skylake-SP, 512-bit code) measured 0.61x at L = 32, 0.80x at 48, 1.1-1.2x at 64 and
#: 1.3-1.7x from 128 to 512 (BENCHMARKS.md).
ROWS_MIN_L = 64

#: Fewest sites of a batch (members x L^2) for which ``"auto"`` takes the GPU, where one is present.
#: A step on the device is four kernel launches (~5 us each) whatever the batch, against ~5 ns per
#: site-step on one CPU core: below ~2**18 sites (64 members at L = 64) the launches cost as much
#: as the CPU's whole step, and the batch does not fill the device.
CUDA_MIN_SITES = 1 << 18


def per_site_gain(run: RunArrays) -> bool:
    """Whether a run's sites need the gain alpha s_i: a sensitivity other than 1 or a finite
    release time (which sets s_i to 0 during the run) at some site."""
    n = run.L * run.L
    return bool((run.P[:, S_GAIN, :n] != 1.0).any() or np.isfinite(run.P[:, S_TREL, :n]).any())


class AbstractBackend(ABC):
    """A way of advancing a batch: ``name``, :meth:`runs`, :meth:`chosen`, :meth:`workspace`,
    :meth:`advance`."""

    name: str = ""
    #: The optional model features it integrates (:data:`FEATURES`); a run that uses another is
    #: refused when the backend is named, and passed to the next backend by ``"auto"``.
    features: frozenset = frozenset()

    @abstractmethod
    def runs(self, L: int) -> bool:
        """Whether it can advance lattices of size L."""

    @abstractmethod
    def chosen(self, L: int, members: int, nthreads: int) -> bool:
        """Whether ``backend="auto"`` takes it for B = ``members`` members of size L on ``nthreads``
        threads (asked in registry order; the first that says yes runs)."""

    def workspace(self, run: RunArrays, nthreads: int) -> tuple:
        """Work space allocated once per run, passed to every :meth:`advance` (none by default)."""
        return ()

    @abstractmethod
    def advance(self, run: RunArrays, chunk: ChunkArgs, ws: tuple) -> None:
        """Advance every active member of ``run`` by one chunk, in place."""


#: The optional model features: a coupling schedule D(t), a noise-amplitude schedule sigma(t),
#: Ornstein-Uhlenbeck noise (tau_n > 0) and spatially correlated noise (ell_n > 0).
FEATURES = frozenset({"D(t)", "sigma(t)", "tau_n", "ell_n"})


class Cells(AbstractBackend):
    """Isolated cells (L = 1), each member's state in registers (:mod:`.kernels.cell`)."""

    name = "cells"

    def runs(self, L):
        return L == 1

    def chosen(self, L, members, nthreads):
        return L == 1

    def advance(self, run, chunk, ws):
        C.advance_cells(run, chunk)


class SweepRows(AbstractBackend):
    """The production sweep on bands of rows of one member, one band per thread
    (:func:`.kernels.sweep.advance_rows`): for fewer members than threads at L >= ROWS_MIN_L."""

    name = "sweep-rows"
    features = FEATURES

    def runs(self, L):
        return L >= SW.MIN_L

    def chosen(self, L, members, nthreads):
        return members < nthreads and L >= max(ROWS_MIN_L, SW.MIN_L)

    def workspace(self, run, nthreads):
        G = SW.bands(run.L, nthreads)
        return (SW.workspace(G, run.L), G, SW.deferred_space(G, run.L),
                SW.kernels_for(run.L, per_site_gain(run))[1])

    def advance(self, run, chunk, ws):
        rings, G, deferred, kernel = ws
        kernel(run, chunk, rings, G, deferred)


class Sweep(AbstractBackend):
    """The production sweep, whole members on separate threads: all four RK4 stages in one pass
    over the rows with ring buffers of rows (:func:`.kernels.sweep.advance_members`)."""

    name = "sweep"
    features = FEATURES

    def runs(self, L):
        return L >= SW.MIN_L

    def chosen(self, L, members, nthreads):
        return L >= SW.MIN_L

    def workspace(self, run, nthreads):
        return SW.workspace(run.P.shape[0], run.L), SW.kernels_for(run.L, per_site_gain(run))[0]

    def advance(self, run, chunk, ws):
        rings, kernel = ws
        kernel(run, chunk, rings)


@functools.cache
def cuda_unavailable() -> str | None:
    """Why the ``"cuda"`` backend cannot run here (None where it can): the optional ``numba-cuda``
    package (``pip install 'myometrium[cuda]'``) and a CUDA GPU, or Numba's CUDA simulator
    (``NUMBA_ENABLE_CUDASIM=1``). ``numba.cuda`` is imported only where the package is installed."""
    if importlib.util.find_spec("numba_cuda") is None:
        return "the numba-cuda package is not installed (pip install 'myometrium[cuda]')"
    from numba import cuda

    if os.environ.get("NUMBA_ENABLE_CUDASIM", "0") not in ("", "0"):
        return None
    try:
        ok = cuda.is_available()
    except Exception as e:  # a driver that fails to load  # noqa: BLE001
        return f"no usable CUDA driver ({type(e).__name__}: {e})"
    return None if ok else "no CUDA GPU or driver found"


@functools.cache
def gpu_present() -> bool:
    """A CUDA GPU is present (not the simulator): asked only of ``"auto"`` (cheap where numba-cuda is
    absent)."""
    if os.environ.get("NUMBA_ENABLE_CUDASIM", "0") not in ("", "0"):
        return False
    return cuda_unavailable() is None


class Cuda(AbstractBackend):
    """One GPU thread per site and member (:mod:`.kernels.cuda`, Numba-CUDA): the same RK4 stages,
    drift, delay buffer and noise as the CPU kernels, state and window sums on the device, results
    copied back at chunk ends. ``"auto"`` takes it only with a real GPU and a batch of at least
    :data:`CUDA_MIN_SITES` sites; named without numba-cuda or a GPU it raises ParameterError."""

    name = "cuda"

    def runs(self, L):
        return True

    def chosen(self, L, members, nthreads):
        return members * L * L >= CUDA_MIN_SITES and gpu_present()

    def workspace(self, run, nthreads):
        if run.events or per_site_gain(run):
            raise UnsupportedModelError(
                "the 'cuda' backend does not run the per-site control (gain sensitivities other than "
                "1, release times, refractory intervals: ControlMapParams); use a CPU backend "
                "(backend='cpu')")
        why = cuda_unavailable()
        if why is not None:
            raise ParameterError("backend", f"'cuda' only where it can run: {why}", "cuda")
        from .kernels.cuda import MAX_MEMBERS, DeviceRun

        if run.P.shape[0] > MAX_MEMBERS:
            raise ParameterError("members", f"<= {MAX_MEMBERS} in one batch on the GPU", run.P.shape[0])
        return (DeviceRun(run),)

    def advance(self, run, chunk, ws):
        ws[0].advance(run, chunk)


class Members(AbstractBackend):
    """The plain four-pass kernel (:func:`.kernels.lattice.advance_members`): runs every L, the
    compiled oracle of the sweep and the kernel of L = 2, 3."""

    name = "members"
    features = FEATURES

    def runs(self, L):
        return True

    def chosen(self, L, members, nthreads):
        return True

    def advance(self, run, chunk, ws):
        K.advance_members(run, chunk)


#: The backends in the order ``"auto"`` asks them (:meth:`AbstractBackend.chosen`).
REGISTRY: dict[str, AbstractBackend] = {
    b.name: b for b in (Cells(), Cuda(), SweepRows(), Sweep(), Members())}
_FALLBACK = "members"


#: ``"cpu"``: ``"auto"``'s rules among the CPU backends only (``--device cpu``).
CPU_ONLY = "cpu"


def names() -> tuple[str, ...]:
    """The values ``simulate(backend=...)`` accepts: ``"auto"``, ``"cpu"`` and every registered name."""
    return ("auto", CPU_ONLY, *REGISTRY)


def select(name: str, L: int, members: int, nthreads: int,
           features: frozenset = frozenset()) -> AbstractBackend:
    """The backend that runs a batch: by ``"auto"``'s rules, or the one named. A named backend that
    cannot run size L (the sweep below MIN_L, the cell kernel beyond L = 1) gives way to the plain
    kernel, which runs every L: the results are the same bits either way. ``name`` must be one of
    :func:`names` (the engine validates it). ``features`` (from :data:`FEATURES`) are the optional
    model features the run uses: ``"auto"`` takes the first backend that has them all; a named
    backend that lacks one raises UnsupportedModelError."""
    features = frozenset(features)
    if name in ("auto", CPU_ONLY):
        return next(b for b in REGISTRY.values()
                    if not (name == CPU_ONLY and b.name == "cuda") and b.chosen(L, members, nthreads)
                    and features <= b.features)
    b = REGISTRY[name]
    b = b if b.runs(L) else REGISTRY[_FALLBACK]
    missing = sorted(features - b.features)
    if missing:
        raise UnsupportedModelError(
            f"backend {b.name!r} does not integrate {', '.join(missing)}; use backend 'sweep', "
            f"'sweep-rows', 'members' or 'auto' (device cpu)")
    return b
