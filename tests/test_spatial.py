"""Spatial statistics of the power map against independent references.

* Moran's I (rook neighbours on the torus) against the direct O(N^2) double sum over an explicit
  weight matrix built from neighbour lists;
* its exact expectation -1/(N - 1) under a random permutation of the field: the mean over all 9!
  permutations of a 3 x 3 map (exact enumeration, not sampling);
* closed forms: a checkerboard has I = -1, stripes alternating along one axis I = 0, one Fourier
  mode cos(k x) I = (1 + cos k) / 2;
* the spatial variance against numpy.var;
* the streaming observer against the offline computation on a recording of the same run.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from myometrium.analysis.ews import RollingEWS
from myometrium.analysis.spatial import (
    SPATIAL,
    RollingSpatialEWS,
    morans_i,
    rolling_spatial,
    spatial_variance,
)
from myometrium.engine import simulate
from myometrium.errors import ParameterError
from myometrium.observers import MemoryRecorder
from myometrium.params import (
    BurnInRamp,
    IntegrationParams,
    NoiseParams,
    SimulationConfig,
    TissueParams,
)


def _moran_direct(x: np.ndarray) -> float:
    """Moran's I = (N / S0) sum_ij w_ij z_i z_j / sum z_i^2 with an explicit N x N weight matrix."""
    L = x.shape[0]
    N = L * L
    w = np.zeros((N, N))
    for r in range(L):
        for c in range(L):
            i = r * L + c
            for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                w[i, ((r + dr) % L) * L + (c + dc) % L] = 1.0
    z = x.ravel() - x.mean()
    num = sum(w[i, j] * z[i] * z[j] for i in range(N) for j in range(N))
    return N / w.sum() * num / (z @ z)


@pytest.mark.parametrize("L", [3, 4, 7])
def test_moran_equals_the_direct_double_sum(L):
    rng = np.random.default_rng(L)
    for _ in range(3):
        x = rng.gamma(2.0, size=(L, L)) + np.add.outer(np.arange(L), np.arange(L)) * 0.3
        assert morans_i(x) == pytest.approx(_moran_direct(x), rel=1e-12, abs=1e-14)


def test_moran_permutation_expectation_is_exact():
    rng = np.random.default_rng(0)
    v = rng.standard_normal(9)
    perms = np.array(list(itertools.permutations(range(9))))  # all 362,880
    maps = v[perms].reshape(-1, 3, 3)
    # E[I] over the permutation distribution = -1 / (N - 1), exactly; summation error ~1e-15
    assert morans_i(maps).mean() == pytest.approx(-1.0 / 8.0, abs=1e-12)


def test_moran_closed_forms_and_batching():
    L = 6
    yy, xx = np.mgrid[0:L, 0:L]
    checker = ((yy + xx) % 2).astype(float)
    stripes = (yy % 2).astype(float)
    # one Fourier mode cos(k x): sum_j w_ij z_j = (2 cos k + 2) z_i, so I = (1 + cos k) / 2
    smooth = np.cos(2 * np.pi * xx / L)
    got = morans_i(np.stack([checker, stripes, smooth]))
    np.testing.assert_allclose(got, [-1.0, 0.0, 0.5 * (1 + np.cos(2 * np.pi / L))], rtol=0, atol=1e-14)
    assert np.isnan(morans_i(np.full((4, 4), 2.5)))


def test_spatial_variance_equals_numpy():
    x = np.random.default_rng(2).standard_normal((5, 4, 4))
    np.testing.assert_allclose(spatial_variance(x), x.reshape(5, -1).var(axis=1), rtol=1e-14)


@pytest.mark.parametrize("shape", [(2, 2), (4, 3), (5,)])
def test_bad_maps_refused(shape):
    with pytest.raises(ParameterError):
        morans_i(np.ones(shape))


def test_online_spatial_statistics_equal_the_offline_ones():
    sched = BurnInRamp(alpha_start=0.8, alpha_stop=0.0, t_burn=20.0, t_ramp=300.0)
    cfg = SimulationConfig(tissue=TissueParams(L=8, nc=0.5), noise=NoiseParams(sigma=0.05, sigma_obs=0.1),
                           integration=IntegrationParams(steps=1600, equilibration=0), members=2,
                           schedule=sched)
    ds = simulate(cfg, observers=[RollingSpatialEWS(window=256, stride=64), MemoryRecorder(("V_obs",))])
    plain = simulate(cfg, observers=[RollingEWS(window=256, stride=64)])
    np.testing.assert_array_equal(ds["ews"].values, plain["ews"].values)  # the parent's metrics unchanged
    assert list(ds["spatial"].values) == list(SPATIAL)
    for b in range(2):
        off = rolling_spatial(ds["rec_V_obs"].values[b], window=256, stride=64)
        np.testing.assert_array_equal(ds["spatial_ews"].values[b], off)
    # noise-driven fluctuations of neighbouring cells are coupled (D = 1): I above the null -1/(N-1)
    assert float(np.nanmean(ds["spatial_ews"].sel(spatial="moran").values)) > -1.0 / 63
