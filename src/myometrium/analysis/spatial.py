"""Spatial early-warning statistics of the windowed power map: Moran's I and the spatial variance.

Near a loss of stability fluctuations grow and become correlated in space as well as in time
(Sec. 3.3: "increased variance, rising spatial and temporal correlations"). The Fig. 5 sentinel
reduces every analysis window to per-cell powers p_i (Eq. 5 on the window, the SI's time-domain
power) and then to subset means and maxima; here the same power *map* p_i over the L x L lattice
is reduced to two spatial statistics:

* **Moran's I** with rook (von Neumann) neighbours on the torus, the lattice's own boundary
  conditions, and binary weights w_ij = 1 for the four nearest neighbours:
  ``I = (N / S_0) sum_ij w_ij z_i z_j / sum_i z_i^2``, ``z_i = p_i - mean(p)``, ``S_0 = sum_ij w_ij
  = 4 N``. Under a random permutation of any non-constant map E[I] = -1 / (N - 1).
* the **spatial variance** ``(1/N) sum_i z_i^2`` (population variance over the cells).

:class:`RollingSpatialEWS` is :class:`~myometrium.analysis.ews.RollingEWS` that also reduces every
window's power map to these two numbers; :func:`rolling_spatial` does the same offline on a
recording, with the same bits.

Choices the paper leaves open: the map is the raw power (no log), over all cells (Moran's I of a
subset of a lattice has no neighbour structure of its own); L >= 3 (below, a cell's rook
neighbours on the torus are not four distinct cells).

References
----------
Ferro, Somazzi & Sornette, Sec. 3.3 (EWS: rising spatial correlations), Eq. 5; SI, "Rolling windows
and preprocessing", "Time-domain power metrics". Moran, Biometrika 37 (1950) 17; Cliff & Ord,
*Spatial Processes* (1981), Ch. 1 (the permutation moments).
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from ..errors import ParameterError
from ..observers import RunInfo
from .ews import (
    DEFAULT_BLOCK,
    DEFAULT_STRIDE,
    DEFAULT_WINDOW,
    Preprocessing,
    RollingEWS,
    _check_window,
    n_windows,
    window_cell_stats,
)

__all__ = ["SPATIAL", "RollingSpatialEWS", "morans_i", "rolling_spatial", "spatial_stats", "spatial_variance"]

#: the spatial statistics of a power map, in the order of the ``spatial`` dimension
SPATIAL = ("moran", "spatial_var")


def _as_maps(x) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.ndim < 2 or x.shape[-1] != x.shape[-2]:
        raise ParameterError("x", "an array (..., L, L) of square maps", x.shape)
    if x.shape[-1] < 3:
        raise ParameterError("L", ">= 3 (four distinct rook neighbours on the torus)", x.shape[-1])
    return x


def morans_i(x) -> np.ndarray:
    """Moran's I of (..., L, L) maps, rook neighbours on the torus, binary weights.

    ``sum_ij w_ij z_i z_j = 2 sum_i z_i (z_{i+e_x} + z_{i+e_y})`` (each neighbour pair counted from
    both ends), so ``I = sum_i z_i (z_{i+e_x} + z_{i+e_y}) / (2 sum_i z_i^2)``: O(N). A constant map
    has no defined I (NaN).

    References
    ----------
    Moran (1950); Sec. 3.3 (spatial correlations as an EWS).
    """
    x = _as_maps(x)
    z = x - x.mean(axis=(-2, -1), keepdims=True)
    num = (z * (np.roll(z, 1, axis=-1) + np.roll(z, 1, axis=-2))).sum(axis=(-2, -1))
    den = 2.0 * (z * z).sum(axis=(-2, -1))
    # a map constant to round-off (a fully settled lattice without observation noise): undefined
    scale = (x * x).sum(axis=(-2, -1))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(den > 1e-24 * scale, num / np.where(den > 0, den, 1.0), np.nan)


def spatial_variance(x) -> np.ndarray:
    """Population variance over the cells of (..., L, L) maps."""
    x = _as_maps(x)
    return x.var(axis=(-2, -1))


def spatial_stats(x) -> np.ndarray:
    """(..., len(SPATIAL)) array: Moran's I and the spatial variance of (..., L, L) maps."""
    return np.stack([morans_i(x), spatial_variance(x)], axis=-1)


class RollingSpatialEWS(RollingEWS):
    """:class:`~myometrium.analysis.ews.RollingEWS` plus Moran's I and the spatial variance of each
    window's per-cell power map.

    Same parameters, windows and memory as the parent (the power map of a window is computed there
    anyway; the two reductions are O(N)). :meth:`result` adds ``spatial_ews`` (member, window, spatial),
    coordinate ``spatial`` = :data:`SPATIAL`.

    References
    ----------
    Sec. 3.3; SI "Rolling windows and preprocessing".
    """

    def setup(self, info: RunInfo) -> None:
        if info.L < 3:
            raise ParameterError("L", ">= 3 for the spatial statistics", info.L)
        super().setup(info)
        self._spatial: list[np.ndarray] = []

    def _emit(self, end_step: int, active: np.ndarray) -> None:
        self._window = np.full((self._buf.shape[0], len(SPATIAL)), np.nan)
        super()._emit(end_step, active)
        self._spatial.append(self._window)

    def _member_window(self, b: int, power: np.ndarray) -> None:
        L = self.info.L
        self._window[b] = spatial_stats(power.reshape(L, L))

    def result(self) -> xr.Dataset:
        ds = super().result()
        B = self.info.n_members
        arr = np.stack(self._spatial, axis=1) if self._spatial else np.zeros((B, 0, len(SPATIAL)))
        ds["spatial_ews"] = xr.DataArray(arr, dims=("member", "window", "spatial"),
                                     attrs={"long_name": "spatial statistics of the window's power map"})
        return ds.assign_coords(spatial=list(SPATIAL))


def rolling_spatial(
    traj,
    *,
    window: int = DEFAULT_WINDOW,
    stride: int = DEFAULT_STRIDE,
    prep: Preprocessing = Preprocessing(),
    block: int = DEFAULT_BLOCK,
) -> np.ndarray:
    """Moran's I and spatial variance of the power map of every rolling window of one recording
    (offline; :class:`RollingSpatialEWS` gives the same numbers online).

    Parameters
    ----------
    traj : (time, L, L) array
        One member's recorded V (e.g. ``rec_V_obs``).

    Returns
    -------
    (windows, len(SPATIAL)) array
    """
    window, stride = _check_window(window, stride)
    arr = _as_maps(np.asarray(traj))
    if arr.ndim != 3:
        raise ParameterError("traj", "a (time, L, L) array", arr.shape)
    T, L = arr.shape[0], arr.shape[1]
    X = arr.reshape(T, -1)
    nw = n_windows(T, window, stride)
    out = np.full((nw, len(SPATIAL)), np.nan)
    for w in range(nw):
        power, _ = window_cell_stats(X[w * stride : w * stride + window].T, prep, block=block)
        out[w] = spatial_stats(power.reshape(L, L))
    return out
