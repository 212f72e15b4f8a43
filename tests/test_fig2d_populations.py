"""Fig. 2d's pooling: realisations below their own deterministic alpha_c (oscillating) and giant
clusters are set apart from the avalanche histograms that the tails are fitted on. The simulation
tasks are replaced by synthetic cluster histograms (the pooling, not the engine, is under test);
the tail fits run through the real runtime."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from myometrium.experiments import noise
from myometrium.experiments.base import Profile, RunContext

NCB = np.array([0.5, 0.9])
#: alpha_c^(m) of the 4 realisations at n_c = 0.5 and 0.9; the runs go at the mean + 0.01, so at
#: n_c = 0.5 realisation 1 (0.40 > 0.2725 + 0.01) and realisation 3 (NaN: never suppressed) are
#: below their own boundary; at n_c = 0.9 realisation 2 (0.20 > 0.155 + 0.01)
ALPHA_C = np.array([[0.20, 0.10], [0.40, 0.12], [0.22, 0.20], [np.nan, 0.15]])


def _fake_boundary(profile, ctx):
    mean = np.array([np.nanmean(ALPHA_C[:3, 0]), np.nanmean(ALPHA_C[:, 1])])
    return xr.Dataset({"alpha_c_mean": ("nc_boundary", mean), "alpha_c_sd": ("nc_boundary", [0.1, 0.1]),
                       "alpha_c_real": (("realisation_boundary", "nc_boundary"), ALPHA_C)},
                      coords={"nc_boundary": NCB})


def _histogram(sizes: np.ndarray, n_ths: int, n_giant: int) -> xr.Dataset:
    u, c = np.unique(sizes, return_counts=True)
    V, C = np.tile(u, (n_ths, 1)), np.tile(c, (n_ths, 1))
    return xr.Dataset({"size_value": (("activity_threshold", "k"), V), "size_count": (("activity_threshold", "k"), C),
                       "n_clusters": (("activity_threshold",), np.full(n_ths, sizes.size + n_giant)),
                       "n_giant": (("activity_threshold",), np.full(n_ths, n_giant)),
                       "mu_bar": ((), 1e-3), "f_o": ((), 1.0)})


def _fake_run(real_run):
    def run(tasks, ctx, label):
        if label != "wave clusters":
            return real_run(tasks, ctx, label)
        out = []
        for t in tasks:
            a = t.args
            i = int(np.argmin(np.abs(NCB - a["nc"])))
            rng = np.random.default_rng(100 * i + a["m"])
            if not a["alpha"] >= ALPHA_C[a["m"], i]:  # oscillating: the recurring cycles of a patch
                sizes = rng.integers(3000, 6000, size=300)
            else:  # avalanches: a discrete power law, alpha = 2.2 from 1
                sizes = rng.zipf(2.2, size=1500)
            out.append(_histogram(sizes, len(a["thresholds"]), n_giant=a["m"]))
        return out
    return run


@pytest.mark.parametrize("separate", [True, False])
def test_oscillating_realisations_are_set_apart(tmp_path, monkeypatch, separate):
    monkeypatch.setattr(noise, "boundary_alpha", _fake_boundary)
    monkeypatch.setattr(noise, "run", _fake_run(noise.run))
    ctx = RunContext(out=Path(tmp_path), executor="serial", progress=False)
    ds = noise.clusters_near_boundary(Profile("quick"), ctx, thresholds=(0.05,), separate_oscillating=separate)
    expect = np.array([[False, True, False, True], [False, False, True, False]])
    np.testing.assert_array_equal(ds["oscillating"].values, expect & separate)
    d = ds.sel(activity_threshold=0.05)
    for i in range(2):
        kept = [m for m in range(4) if not (expect[i, m] and separate)]
        n_kept = sum(300 if expect[i, m] else 1500 for m in kept)
        assert int(d["size_count"].values[i].sum()) == n_kept  # exactly the kept realisations pooled
        # every cluster of an oscillating realisation (its giant ones too) is counted apart
        assert int(d["n_oscillating"].values[i]) == (sum(300 + m for m in range(4) if expect[i, m]) if separate else 0)
        assert int(d["n_giant"].values[i]) == sum(kept)  # giant counts of the kept realisations only
        assert int(d["n_clusters"].values[i]) == sum(300 if expect[i, m] else 1500 for m in range(4)) + 6
        if separate:  # the avalanches alone: the exponent within 3 standard errors
            assert abs(float(d["tail_alpha"].values[i]) - 2.2) < 3 * float(d["tail_sigma"].values[i])
            assert float(d["tail_xmax"].values[i]) == float(d["size_value"].values[i].max())  # fitted range
        else:  # with the oscillating cycles pooled in, the plateau drags the fit off
            assert abs(float(d["tail_alpha"].values[i]) - 2.2) > 3 * float(d["tail_sigma"].values[i])
