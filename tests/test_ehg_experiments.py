"""Electrode event clusters on a hand-labelled signal, and the EHG experiments' tasks."""

from __future__ import annotations

import numpy as np
import pytest

from myometrium.analysis.ehg_features import electrode_event_clusters
from myometrium.errors import ParameterError


def test_electrode_event_clusters_hand_labelled():
    """Pulses placed by hand on a 4x4 grid (row-major electrodes) over faint noise; k = 8 robust
    standard deviations keeps the noise silent (P(|z| > 8) ~ 1e-15), so the clusters are the pulses:
    electrodes 0 and 1 (row neighbours) together over samples 100-104 -> one cluster, size 10,
    extent 2; electrode 5 alone over 200-202 -> size 3; electrodes 10 and 15 (diagonal, not
    6-connected) at the same samples 300-301 -> two clusters of size 2."""
    rng = np.random.default_rng(0)
    P = 1e-3 * rng.standard_normal((16, 600))
    for e in (0, 1):
        P[e, 100:105] += 1.0
    P[5, 200:203] += 1.0
    for e in (10, 15):
        P[e, 300:302] += 1.0
    ev = electrode_event_clusters(P, (4, 4), dt_sample=1.0, k=8.0, start=20)
    order = np.argsort(ev["sizes"])[::-1]
    np.testing.assert_array_equal(ev["sizes"][order], [10, 3, 2, 2])
    np.testing.assert_array_equal(ev["extents"][order], [2, 1, 1, 1])
    want = np.zeros(16, int)
    want[[0, 1, 5, 10, 15]] = 1
    np.testing.assert_array_equal(ev["events_per_electrode"], want)
    assert ev["active_fraction"] == pytest.approx(17 / (16 * 580))
    with pytest.raises(ParameterError):
        electrode_event_clusters(P, (3, 3), dt_sample=1.0)


def test_several_layouts_watch_one_run_side_by_side():
    from myometrium.engine import simulate
    from myometrium.instruments.ehg import EHGObserver, PhysicalScale, lattice_grid
    from myometrium.params import IntegrationParams, NoiseParams, SimulationConfig, TissueParams

    cfg = SimulationConfig(tissue=TissueParams(L=8), noise=NoiseParams(sigma=0.05),
                           integration=IntegrationParams(steps=200), seed=1)
    sc = PhysicalScale(mm_per_site=12.0)
    a = EHGObserver(lattice_grid(4, 8, sc), fs=20.0, scale=sc, name="g4")
    b = EHGObserver(lattice_grid(8, 8, sc), fs=20.0, scale=sc, name="g8")
    one = EHGObserver(lattice_grid(4, 8, sc), fs=20.0, scale=sc)
    ds = simulate(cfg, observers=[a, b])
    ref = simulate(cfg, observers=[one])
    assert ds["g4_potential"].shape == (1, 16, 20) and ds["g8_potential"].shape == (1, 64, 20)
    np.testing.assert_array_equal(ds["g4_potential"].values, ref["ehg_potential"].values)


@pytest.mark.parametrize("n1,n2", [(16, 16), (8, 20), (100, 100)])
def test_auc_standard_error_at_chance_is_the_mann_whitney_null_variance(n1, n2):
    """At AUC = 1/2 Hanley-McNeil's Q1 = Q2 = 1/3 give (n1 + n2 + 1) / (12 n1 n2), the exact
    variance of U / (n1 n2) under the null (no ties)."""
    from myometrium.claims.ews import auc_se as auc_standard_error

    assert auc_standard_error(0.5, n1, n2) ** 2 == pytest.approx((n1 + n2 + 1) / (12 * n1 * n2), rel=1e-12)
    assert auc_standard_error(1.0, n1, n2) == 0.0
