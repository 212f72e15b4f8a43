"""The combined-sentinel controller against the offline analysis of the same trajectory.

* its online features (tau_K over the last W windows of the 12 metric curves and of Moran's I and
  the spatial variance) equal, bit for bit, the offline features computed from a recording of the
  same run's observed V (rolling_metrics_from_recording, rolling_spatial, sentinel_features), which
  in turn equal scipy.stats.kendalltau (test_combined);
* its score is the frozen model's formula, and its pulses the offline rule replayed (score >
  threshold, refractory time);
* same bits whatever the batch split; bad input refused.
"""

from __future__ import annotations

import numpy as np
import pytest

from myometrium.analysis.combined import FEATURES, CombinedModel, sentinel_features
from myometrium.analysis.combined_sentinel import CombinedParams, CombinedSentinelController
from myometrium.analysis.ews import rolling_metrics_from_recording
from myometrium.analysis.sentinel import SentinelParams
from myometrium.analysis.spatial import rolling_spatial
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

SCHED = BurnInRamp(alpha_start=1.0, alpha_stop=0.0, t_burn=20.0, t_ramp=400.0)
SP = SentinelParams(window=256, ews_stride=64, stride=64, W=6, kappa=0.01, width=6.4, refractory=25.6)
MODEL = CombinedModel(features=("avgpower/controlled", "maxpeak/uncontrolled", "moran/all", "spatial_var/all"),
                      mean=(0.1, 0.0, 0.2, 0.0), scale=(0.5, 1.0, 0.4, 0.8), coef=(1.0, -0.3, 0.6, 0.8),
                      intercept=-0.5)
CP = CombinedParams(model=MODEL, threshold=0.2, sentinel=SP)


def _cfg(members=3, steps=5120, nc=0.5):
    return SimulationConfig(tissue=TissueParams(L=8, nc=nc), noise=NoiseParams(sigma=0.05, sigma_obs=0.1),
                            integration=IntegrationParams(steps=steps, equilibration=0), members=members,
                            schedule=SCHED)


@pytest.fixture(scope="module")
def closed():
    return simulate(_cfg(), controller=CombinedSentinelController(CP), observers=[MemoryRecorder(("V_obs",))])


def test_online_features_equal_the_offline_features(closed):
    off = rolling_metrics_from_recording(closed, "rec_V_obs", window=SP.window, stride=SP.ews_stride)
    assert np.array_equal(off["window_end_step"].values, closed["ctrl_window_end_step"].values)
    ews = off["ews"].values  # (member, window, metric, subset)
    W = SP.W
    dt = 0.1
    for b in range(closed.sizes["member"]):
        sp = rolling_spatial(closed["rec_V_obs"].values[b], window=SP.window, stride=SP.ews_stride)
        np.testing.assert_array_equal(closed["ctrl_spatial"].values[b], sp)
        nw = sp.shape[0]
        feats = np.full((nw, len(FEATURES)), np.nan)
        for w in range(W - 1, nw):
            feats[w] = sentinel_features(ews[b, w - W + 1: w + 1], sp[w - W + 1: w + 1])
        np.testing.assert_array_equal(closed["ctrl_features"].values[b], feats)
        score = MODEL.score(feats[:, MODEL.index])
        np.testing.assert_array_equal(closed["ctrl_tau"].values[b], score)
        # the pulses: the rule replayed offline at every decision (a window ends on each decision)
        last, expected = -np.inf, []
        for e, k in enumerate(closed["ctrl_window_end_step"].values):
            if score[e] > CP.threshold and k * dt - last >= SP.refractory - 1e-12:
                expected.append(int(k))
                last = k * dt
        got = closed["pulse_step"].values[closed["pulse_member"].values == b]
        assert got.tolist() == expected
    assert int(closed["n_pulses"].sum()) > 0  # the test exercises pulses
    assert np.isfinite(closed["ctrl_tau"].values[:, W - 1:]).all()


def test_same_bits_whatever_the_batch_split(closed):
    parts = [simulate(_cfg(), member_ids=ids, controller=CombinedSentinelController(CP)) for ids in ([0], [1, 2])]
    for b, (part, i) in enumerate([(parts[0], 0), (parts[1], 0), (parts[1], 1)]):
        for v in ("V", "mu", "ctrl_tau", "ctrl_features", "ctrl_alpha"):
            assert np.array_equal(part[v].values[i], closed[v].values[b], equal_nan=True), v
        assert part["pulse_step"].values[part["pulse_member"].values == b].tolist() == \
            closed["pulse_step"].values[closed["pulse_member"].values == b].tolist()


@pytest.mark.parametrize("kw", [{"threshold": float("nan")}, {"model": "lr"}, {"sentinel": {"W": 6}}])
def test_bad_parameters(kw):
    with pytest.raises(ParameterError):
        CombinedParams(**{"model": MODEL, **kw})


def test_bad_model():
    with pytest.raises(ParameterError, match="features"):
        CombinedModel(features=("variance/all",), mean=(0.0,), scale=(1.0,), coef=(1.0,), intercept=0.0)
    with pytest.raises(ParameterError, match="scale"):
        CombinedModel(features=("moran/all",), mean=(0.0,), scale=(0.0,), coef=(1.0,), intercept=0.0)


def test_empty_subset_refused_only_where_the_model_uses_it():
    with pytest.raises(ParameterError, match="subset"):
        simulate(_cfg(members=1, steps=600, nc=0.0), controller=CombinedSentinelController(CP))
    only_all = CombinedModel(features=("avgpower/all", "moran/all"), mean=(0.0, 0.0), scale=(1.0, 1.0),
                             coef=(1.0, 1.0), intercept=0.0)
    ds = simulate(_cfg(members=1, steps=600, nc=0.0),
                  controller=CombinedSentinelController(CombinedParams(model=only_all, sentinel=SP)))
    assert ds.sizes["ctrl_window"] == (600 - 256) // 64 + 1
