"""The fundus-cervix gradient of the controlled fraction (TissueParams.nc_gradient)."""

from __future__ import annotations

import numpy as np
import pytest

from myometrium.errors import ParameterError
from myometrium.params import SimulationConfig, TissueParams, config_hash
from myometrium.tissue import controlled_fraction_profile, realise_tissue


def _uniform_draw(params, seed):
    """The paper's realisation written out (Sec. 3.1 (i)-(iii)): the reference for gradient 0."""
    rng = np.random.default_rng(seed)
    L = params.L
    ctrl = np.zeros(L * L)
    ctrl[rng.choice(L * L, size=int(round(params.nc * L * L)), replace=False)] = 1.0
    n_p = rng.poisson(params.f, size=L * L)
    init = rng.uniform(0.0, params.init_amplitude, size=(3, L, L))
    return ctrl.reshape(L, L), n_p.reshape(L, L), init


@pytest.mark.parametrize("L,nc", [(8, 0.7), (20, 0.35), (64, 0.9)])
def test_zero_gradient_is_the_uniform_draw_bit_for_bit_and_keeps_hashes(L, nc):
    p = TissueParams(L=L, nc=nc)
    t = realise_tissue(p, 123)
    ctrl, n_p, init = _uniform_draw(p, 123)
    np.testing.assert_array_equal(t.ctrl, ctrl)
    np.testing.assert_array_equal(t.n_p, n_p)
    np.testing.assert_array_equal(t.init[:3], init)
    assert "nc_gradient" not in p.to_dict()
    old = {"L": L, "D": 1.0, "f": 0.7, "nc": nc, "init_amplitude": 0.01}
    assert config_hash(p) == config_hash(old)
    cfg = SimulationConfig(tissue=p)
    assert SimulationConfig.from_dict(cfg.to_dict()).tissue == p


def test_gradient_rows_hold_their_controlled_fraction():
    p = TissueParams(L=32, nc=0.6, nc_gradient=0.6)
    prof = controlled_fraction_profile(p)
    np.testing.assert_allclose(prof[[0, -1]], [0.6 - 0.6 * (0.5 - 0.5 / 32), 0.6 + 0.6 * (0.5 - 0.5 / 32)])
    for seed in range(3):
        t = realise_tissue(p, seed)
        np.testing.assert_array_equal(t.controlled.sum(axis=1), np.round(prof * 32).astype(int))
    assert realise_tissue(p, 0).nc == pytest.approx(0.6, abs=1 / 32)
    assert p.to_dict()["nc_gradient"] == 0.6
    assert TissueParams.from_dict(p.to_dict()) == p
    with pytest.raises(ParameterError, match="nc_gradient"):
        TissueParams(nc=0.8, nc_gradient=0.5)
