"""EHG features used for preterm-birth prediction, per channel and per window, and the paper's
sentinel run on each channel.

Features (libraries named):

* RMS of the window (NumPy);
* peak and median frequency of the Welch power spectral density (``scipy.signal.welch``) within
  ``band`` (default 0.08-4 Hz, the widest TPEHG band): the frequency of the maximum, and the
  frequency below which half of the band's power lies;
* sample entropy, ``antropy.sample_entropy`` (order m = 2, tolerance r = 0.2 x standard deviation,
  Chebyshev distance: the Richman-Moorman definition used in the EHG literature); antropy is a
  maintained, numba-compiled implementation;
* inter-channel coherence: magnitude-squared coherence (``scipy.signal.coherence``) averaged over
  ``band``, per channel pair;
* propagation velocity: the lag of the cross-correlation maximum between two channels (within
  ``max_lag_s``), and distance / lag for pairs whose electrode distance is known.

:func:`sentinel` runs the paper's early-warning sentinel on every channel: the rolling-window
metrics of :mod:`myometrium.analysis.ews` (``avgpower``: time-domain power; ``maxpeak``: the
standardised periodogram peak) over windows of ``window`` samples every ``stride`` samples, with
the SI's preprocessing, and Kendall's tau_K of each metric curve over its last ``W`` windows.

References
----------
Ferro, Somazzi & Sornette, Sec. 3.3 (sentinel) and Discussion (EHG); Fele-Zorz et al., Med. Biol.
Eng. Comput. 46, 911 (2008) (TPEHG features); Richman & Moorman, Am. J. Physiol. 278, H2039 (2000).
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from ..errors import ParameterError
from .ews import Preprocessing, kendall_tau, window_cell_stats

__all__ = ["FEATURES", "channel_features", "electrode_event_clusters", "pair_features", "sentinel", "windows"]

FEATURES = ("rms", "peak_frequency", "median_frequency", "sample_entropy")


def windows(n: int, window: int, step: int) -> np.ndarray:
    """Start indices of the windows of ``window`` samples every ``step`` samples."""
    if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or window < 8:
        raise ParameterError("window", "an integer >= 8 samples", window)
    if isinstance(step, bool) or not isinstance(step, (int, np.integer)) or step < 1:
        raise ParameterError("step", "an integer >= 1 sample", step)
    if window > n:
        raise ParameterError("window", f"at most the record length ({n} samples)", window)
    return np.arange(0, n - window + 1, step)


def _spectral(x: np.ndarray, fs: float, band) -> tuple[float, float]:
    from scipy import signal

    f, p = signal.welch(x, fs=fs, nperseg=min(x.size, 256), detrend="constant")
    sel = (f >= band[0]) & (f <= band[1])
    if not sel.any() or not np.isfinite(p[sel]).all() or p[sel].sum() <= 0:
        return np.nan, np.nan
    fb, pb = f[sel], p[sel]
    c = np.cumsum(pb)
    return float(fb[np.argmax(pb)]), float(fb[np.searchsorted(c, 0.5 * c[-1])])


def channel_features(sig: np.ndarray, fs: float, window: int, step: int, band=(0.08, 4.0)) -> xr.Dataset:
    """RMS, peak and median frequency and sample entropy of every channel in every window.

    Parameters
    ----------
    sig : (channel, sample) array in mV
    fs : sampling rate (Hz)
    window, step : window length and step in samples
    band : (lo, hi) Hz for the spectral features

    Returns
    -------
    xarray.Dataset with one (channel, window) variable per feature and ``window_start_s``.
    """
    import antropy

    sig = np.asarray(sig, dtype=float)
    if sig.ndim != 2:
        raise ParameterError("signals", "a (channel, sample) array", sig.shape)
    starts = windows(sig.shape[1], window, step)
    out = {k: np.full((sig.shape[0], starts.size), np.nan) for k in FEATURES}
    for c in range(sig.shape[0]):
        for w, s0 in enumerate(starts):
            x = sig[c, s0: s0 + window]
            if not np.isfinite(x).all():
                continue
            x = x - x.mean()
            out["rms"][c, w] = float(np.sqrt(np.mean(x * x)))
            out["peak_frequency"][c, w], out["median_frequency"][c, w] = _spectral(x, fs, band)
            if x.std() > 0:
                with np.errstate(all="ignore"):
                    out["sample_entropy"][c, w] = float(antropy.sample_entropy(x, order=2, metric="chebyshev"))
    units = {"rms": "mV", "peak_frequency": "Hz", "median_frequency": "Hz", "sample_entropy": "1"}
    return xr.Dataset(
        {k: (("channel", "window"), v, {"units": units[k]}) for k, v in out.items()},
        coords={"window_start_s": ("window", starts / fs)},
        attrs={"fs": fs, "window_samples": int(window), "step_samples": int(step), "band": list(band),
               "sample_entropy": "antropy.sample_entropy(order=2, r=0.2 std, chebyshev)"},
    )


def pair_features(sig: np.ndarray, fs: float, window: int, step: int, band=(0.08, 4.0),
                  max_lag_s: float = 5.0, distance_mm: np.ndarray | None = None) -> xr.Dataset:
    """Coherence, cross-correlation lag and propagation velocity of every channel pair per window.

    The lag is the position of the maximum of the normalised cross-correlation
    (``scipy.signal.correlate``) within +-``max_lag_s``, positive when channel ``j`` lags ``i``;
    velocity = distance / |lag| in mm/s (``distance_mm`` (channel, channel); NaN when unknown or
    the lag is zero).
    """
    from scipy import signal

    sig = np.asarray(sig, dtype=float)
    n_c = sig.shape[0]
    pairs = [(i, j) for i in range(n_c) for j in range(i + 1, n_c)]
    starts = windows(sig.shape[1], window, step)
    coh = np.full((len(pairs), starts.size), np.nan)
    lag = np.full_like(coh, np.nan)
    vel = np.full_like(coh, np.nan)
    max_lag = int(round(max_lag_s * fs))
    for w, s0 in enumerate(starts):
        seg = sig[:, s0: s0 + window]
        seg = seg - seg.mean(axis=1, keepdims=True)
        for p, (i, j) in enumerate(pairs):
            a, b = seg[i], seg[j]
            if not (np.isfinite(a).all() and np.isfinite(b).all()) or a.std() == 0 or b.std() == 0:
                continue
            f, cxy = signal.coherence(a, b, fs=fs, nperseg=min(window, 128))
            sel = (f >= band[0]) & (f <= band[1])
            coh[p, w] = float(cxy[sel].mean()) if sel.any() else np.nan
            xc = signal.correlate(b, a, mode="full") / (window * a.std() * b.std())
            lags = signal.correlation_lags(b.size, a.size, mode="full")
            keep = np.abs(lags) <= max_lag
            k = int(np.argmax(xc[keep]))
            lag[p, w] = lags[keep][k] / fs
            if distance_mm is not None and lag[p, w] != 0:
                vel[p, w] = float(distance_mm[i, j]) / abs(lag[p, w])
    return xr.Dataset(
        {"coherence": (("pair", "window"), coh, {"units": "1", "band": list(band)}),
         "lag_s": (("pair", "window"), lag, {"units": "s"}),
         "velocity_mm_s": (("pair", "window"), vel, {"units": "mm/s"})},
        coords={"pair_i": ("pair", [p[0] for p in pairs]), "pair_j": ("pair", [p[1] for p in pairs]),
                "window_start_s": ("window", starts / fs)},
    )


def sentinel(sig: np.ndarray, window: int, stride: int, W: int | None = None,
             prep: Preprocessing = Preprocessing()) -> xr.Dataset:
    """The paper's sentinel on every channel: rolling ``avgpower`` and ``maxpeak`` and tau_K.

    Returns
    -------
    xarray.Dataset
        ``metric`` (channel, window, kind) and ``tau`` (channel, kind) over the last ``W`` windows
        (default all), kinds ``("avgpower", "maxpeak")``.
    """
    sig = np.asarray(sig, dtype=float)
    starts = windows(sig.shape[1], window, stride)
    if starts.size < 2:
        raise ParameterError("record length", f"at least two sentinel windows of {window} samples", sig.shape[1])
    W = starts.size if W is None else int(W)
    if not 2 <= W <= starts.size:
        raise ParameterError("W", f"in [2, {starts.size}] windows", W)
    met = np.full((sig.shape[0], starts.size, 2), np.nan)
    for w, s0 in enumerate(starts):
        seg = sig[:, s0: s0 + window]
        ok = np.isfinite(seg).all(axis=1)
        if ok.any():
            pw, pk = window_cell_stats(seg[ok], prep)
            met[ok, w, 0], met[ok, w, 1] = pw, pk
    tau = kendall_tau(met[:, -W:, :], axis=1)
    return xr.Dataset(
        {"metric": (("channel", "window", "kind"), met, {"long_name": "rolling EWS metric of the channel"}),
         "tau": (("channel", "kind"), tau, {"long_name": "Kendall tau_K of the metric over the last W windows",
                                            "W": W})},
        coords={"kind": ["avgpower", "maxpeak"], "window_start": ("window", starts)},
        attrs={"window_samples": int(window), "stride_samples": int(stride), "W": W},
    )


def electrode_event_clusters(potential: np.ndarray, grid: tuple[int, int], dt_sample: float, *,
                             k: float = 3.0, tau_mean: float = 200.0, start: int = 0) -> dict[str, np.ndarray]:
    """Events seen by a grid of electrodes and their space-time clusters (what the EHG can infer
    about the wave clusters of Sec. 3.1).

    An electrode is *active* at a sample when its amplitude ``|phi_e - m_e|`` (``m_e`` the causal
    exponential running mean with time constant ``tau_mean`` model units, the recursion of
    :func:`myometrium.analysis.wave_clusters.ema_amplitude`) exceeds ``k`` robust standard
    deviations (``1.4826 x`` the median absolute deviation of ``phi_e - m_e`` over the counted
    samples). Why
    this rule: the electrodes see a sum over many sites, whose scale depends on the layout and the
    height, so an absolute threshold (as 0.05 on V for the lattice) has no meaning there; a
    multiple of each channel's own robust spread is what a clinician's detector does, and
    ``k = 3`` keeps a Gaussian channel active ~0.3 % of the time, the order of the lattice's active
    fraction at the default threshold (0.02-0.4 %).

    Clusters are the 6-connected components (``scipy.ndimage.label``) of the active set in
    (sample, grid row, grid column), not periodic (a grid has edges); the size of a cluster is its
    number of electrode-samples and its extent the number of distinct electrodes it covers.

    Parameters
    ----------
    potential : (electrode, sample), electrodes row-major over ``grid``
    grid : (rows, columns)
    dt_sample : model time between samples
    start : first sample counted (the running mean runs from sample 0)

    Returns
    -------
    dict with ``sizes``, ``extents`` (per cluster), ``events_per_electrode`` (up-crossings of the
    threshold per electrode over the counted samples) and ``active_fraction``.
    """
    from scipy import ndimage

    from .wave_clusters import STRUCTURE

    P = np.asarray(potential, dtype=float)
    ny, nx = int(grid[0]), int(grid[1])
    if P.ndim != 2 or P.shape[0] != ny * nx:
        raise ParameterError("potential", f"an (electrode, sample) array with {ny * nx} electrodes", P.shape)
    if not 0 <= start < P.shape[1]:
        raise ParameterError("start", f"in [0, {P.shape[1] - 1}]", start)
    w = float(-np.expm1(-dt_sample / tau_mean))
    dev = np.empty_like(P)
    m = P[:, 0].copy()
    for t in range(P.shape[1]):  # signed deviation from the causal running mean
        dev[:, t] = P[:, t] - m
        m += w * dev[:, t]
    dev = dev[:, start:]
    mad = np.median(np.abs(dev - np.median(dev, axis=1, keepdims=True)), axis=1)
    th = k * 1.4826 * mad
    active = np.abs(dev) > th[:, None]
    active[th <= 0] = False
    vol = active.T.reshape(-1, ny, nx)
    lab, n = ndimage.label(vol, structure=STRUCTURE)
    sizes = np.bincount(lab.ravel(), minlength=n + 1)[1:]
    e_idx = np.broadcast_to(np.arange(ny * nx).reshape(1, ny, nx), vol.shape)
    on = lab > 0
    pairs = np.unique(np.stack([lab[on], e_idx[on]], axis=1), axis=0) if on.any() else np.zeros((0, 2), int)
    extents = np.bincount(pairs[:, 0], minlength=n + 1)[1:] if n else np.zeros(0, int)
    ups = (active[:, 1:] & ~active[:, :-1]).sum(axis=1) + active[:, 0]
    return {"sizes": sizes.astype(np.int64), "extents": extents.astype(np.int64),
            "events_per_electrode": ups.astype(np.int64), "active_fraction": float(active.mean())}
