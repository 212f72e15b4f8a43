"""Streaming observers: reductions over a run that never hold the whole trajectory.

The engine records the fields an observer asks for (``"V"``, ``"V_obs"`` = V plus observation
noise, ``"mu"``) at the observer's stride into a chunk buffer and calls :meth:`AbstractObserver.update`
once per chunk. Observers never see the engine (diffrax's ``SaveAt(fn=...)`` style); they get a
:class:`RunInfo` at start and arrays afterwards.

The window statistics of Eqs. (5)-(6) -- per-cell mean and power of V over [T_eq, T] and the window
mean of mu^2 -- are fused into the kernel (three additions per site-step) and always returned by
:func:`myometrium.engine.simulate`; the observers here cover everything else.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import xarray as xr

from ._io import consolidate_zarr
from .errors import ParameterError
from .kernels.reduce import block_sums

__all__ = [
    "AbstractObserver",
    "MemoryRecorder",
    "RollingPower",
    "RunInfo",
    "ZarrRecorder",
]

FIELDS = ("V", "V_obs", "mu")


@dataclass(frozen=True)
class RunInfo:
    """What an observer may know about a run before it starts."""

    n_members: int
    L: int
    dt: float
    steps: int
    t_eq: int
    controlled: np.ndarray  # (B, L, L) bool
    n_p: np.ndarray  # (B, L, L) int
    k_start: int = 0  # global step the run starts from (0, or a resumed step)
    member_ids: tuple[int, ...] | None = None  # global ids of the batch's members (None: 0 .. B-1)


class AbstractObserver(ABC):
    """Base of all streaming observers.

    Subclasses set ``fields`` (a subset of ``("V", "V_obs", "mu")``) and ``stride`` (record every
    ``stride`` steps), and implement :meth:`update` and :meth:`result`.
    """

    fields: tuple[str, ...] = ("V",)
    stride: int = 1

    def setup(self, info: RunInfo) -> None:
        """Called once before the first step."""
        self.info = info

    @abstractmethod
    def update(self, first_step: int, data: Mapping[str, np.ndarray], active: np.ndarray) -> None:
        """Consume one chunk.

        ``data[f]`` has shape (B, n, L, L): field ``f`` after global steps ``first_step``,
        ``first_step + stride``, ... ``active[b]`` is False for members already stopped (their slices
        hold stale values and must be ignored).
        """

    @abstractmethod
    def result(self) -> xr.Dataset:
        """The observer's output, dims starting with ``member``."""

    def finished(self) -> np.ndarray | None:
        """Members this observer has seen enough of (for early stopping); ``None``: no opinion."""
        return None


def _check_stride(stride: int) -> int:
    if isinstance(stride, bool) or not isinstance(stride, (int, np.integer)) or stride < 1:
        raise ParameterError("stride", "an integer >= 1", stride)
    return int(stride)


class RollingPower(AbstractObserver):
    """Per-cell power of mean-removed V on rolling windows (length ``window``, step ``step`` steps).

    Window w covers global steps (s_w, s_w + window] with s_w = k_start + w * step. The power is the
    mean square of V minus its window mean, accumulated from per-block sums of V - V_ref and
    (V - V_ref)^2 (V_ref: the first recorded value, which removes the cancellation of
    <V^2> - <V>^2), so memory is (window / step) blocks of L x L, whatever the run length.

    Output ``rolling_power`` (member, window, y, x) unless ``reduce`` is given; with
    ``reduce="subsets"`` only the subset means over controlled, uncontrolled and all cells are kept
    (member, window, subset).
    """

    fields = ("V",)

    def __init__(self, window: int = 4096, step: int = 512, field: str = "V", reduce: str | None = None):
        self.window = _check_stride(window)
        self.step = _check_stride(step)
        if self.window % self.step:
            raise ParameterError("window", f"a multiple of step={self.step}", window)
        if field not in ("V", "V_obs"):
            raise ParameterError("field", "'V' or 'V_obs'", field)
        if reduce not in (None, "subsets"):
            raise ParameterError("reduce", "None or 'subsets'", reduce)
        self.fields = (field,)
        self.field = field
        self.reduce = reduce
        self.stride = 1

    def setup(self, info: RunInfo) -> None:
        super().setup(info)
        B, L = info.n_members, info.L
        self.nb = self.window // self.step
        self._ref = None
        self._b1 = np.zeros((B, L, L))
        self._b2 = np.zeros((B, L, L))
        self._in_block = 0
        self._blocks1: list[np.ndarray] = []
        self._blocks2: list[np.ndarray] = []
        self._out: list[np.ndarray] = []
        self._ends: list[int] = []
        self._next = info.k_start

    def update(self, first_step, data, active):
        x = data[self.field]
        if self._ref is None:
            self._ref = x[:, 0].copy()
        n = x.shape[1]
        j = 0
        while j < n:
            take = min(self.step - self._in_block, n - j)
            block_sums(x, self._ref, j, take, self._b1, self._b2)
            self._in_block += take
            j += take
            if self._in_block == self.step:
                self._blocks1.append(self._b1.copy())
                self._blocks2.append(self._b2.copy())
                self._b1[:] = 0.0
                self._b2[:] = 0.0
                self._in_block = 0
                if len(self._blocks1) > self.nb:
                    self._blocks1.pop(0)
                    self._blocks2.pop(0)
                if len(self._blocks1) == self.nb:
                    s1 = np.sum(self._blocks1, axis=0) / self.window
                    s2 = np.sum(self._blocks2, axis=0) / self.window
                    p = np.maximum(s2 - s1 * s1, 0.0)
                    self._out.append(self._reduce(p))
                    self._ends.append(first_step + j - 1)

    def _reduce(self, p: np.ndarray) -> np.ndarray:
        if self.reduce is None:
            return p
        c = self.info.controlled
        out = np.empty((p.shape[0], 3))
        for b in range(p.shape[0]):
            pc, pu = p[b][c[b]], p[b][~c[b]]
            out[b] = [pc.mean() if pc.size else np.nan, pu.mean() if pu.size else np.nan, p[b].mean()]
        return out

    def result(self) -> xr.Dataset:
        ends = np.asarray(self._ends, dtype=np.int64)
        if self.reduce is None:
            L = self.info.L
            arr = np.stack(self._out, axis=1) if self._out else np.zeros((self.info.n_members, 0, L, L))
            da = xr.DataArray(arr, dims=("member", "window", "y", "x"))
        else:
            arr = np.stack(self._out, axis=1) if self._out else np.zeros((self.info.n_members, 0, 3))
            da = xr.DataArray(
                arr, dims=("member", "window", "subset"),
                coords={"subset": ["controlled", "uncontrolled", "all"]},
            )
        da.attrs = {"long_name": "power of mean-removed V on rolling windows", "units": "V^2",
                    "window_steps": self.window, "step_steps": self.step}
        return xr.Dataset(
            {"rolling_power": da},
            coords={"window_end_step": ("window", ends),
                    "window_end_time": ("window", ends * self.info.dt)},
        )


class MemoryRecorder(AbstractObserver):
    """Record fields at a stride in memory, optionally only at chosen sites (flat indices).

    Memory grows with the run: use it only when a trajectory is wanted (e.g. Fig. 2b, Fig. 3a).
    """

    def __init__(self, fields: Sequence[str] = ("V",), stride: int = 1, sites: Sequence[int] | None = None):
        for f in fields:
            if f not in FIELDS:
                raise ParameterError("fields", f"a subset of {FIELDS}", f)
        self.fields = tuple(fields)
        self.stride = _check_stride(stride)
        self.sites = None if sites is None else np.asarray(sites, dtype=np.int64)

    def setup(self, info):
        super().setup(info)
        self._data = {f: [] for f in self.fields}
        self._steps: list[np.ndarray] = []

    def update(self, first_step, data, active):
        n = None
        for f in self.fields:
            x = data[f]
            n = x.shape[1]
            if self.sites is not None:
                x = x.reshape(x.shape[0], n, -1)[:, :, self.sites]
            self._data[f].append(np.array(x, copy=True))
        self._steps.append(first_step + self.stride * np.arange(n))

    def result(self):
        steps = np.concatenate(self._steps) if self._steps else np.zeros(0, dtype=np.int64)
        out = {}
        for f in self.fields:
            arr = np.concatenate(self._data[f], axis=1)
            dims = ("member", "time", "site") if self.sites is not None else ("member", "time", "y", "x")
            out[f"rec_{f}"] = xr.DataArray(arr, dims=dims, attrs={"long_name": f"recorded {f}"})
        coords = {"time": steps * self.info.dt, "step": ("time", steps)}
        if self.sites is not None:
            coords["site"] = self.sites
        return xr.Dataset(out, coords=coords)


class ZarrRecorder(AbstractObserver):
    """Stream fields at a stride to a Zarr store on disk, appending along ``time`` chunk by chunk."""

    def __init__(self, path: str | Path, fields: Sequence[str] = ("V",), stride: int = 1):
        for f in fields:
            if f not in FIELDS:
                raise ParameterError("fields", f"a subset of {FIELDS}", f)
        self.path = Path(path)
        self.fields = tuple(fields)
        self.stride = _check_stride(stride)

    def setup(self, info):
        super().setup(info)
        self._started = False

    def update(self, first_step, data, active):
        n = data[self.fields[0]].shape[1]
        if n == 0:
            return
        steps = first_step + self.stride * np.arange(n)
        ds = xr.Dataset(
            {f"rec_{f}": (("member", "time", "y", "x"), np.asarray(data[f])) for f in self.fields},
            coords={"time": steps * self.info.dt, "step": ("time", steps)},
        )
        if not self._started:
            ds.to_zarr(self.path, mode="w", consolidated=False)
            self._started = True
        else:
            ds.to_zarr(self.path, append_dim="time", consolidated=False)

    def result(self):
        # The appends wrote no consolidated metadata (each would rewrite it); written once here, at
        # the end, so that a plain xr.open_zarr(path) opens the recording without a warning. A run
        # that stopped early leaves a store that opens with consolidated=False.
        if self._started:
            consolidate_zarr(self.path)
        return xr.Dataset(attrs={"zarr_recording": str(self.path)})
