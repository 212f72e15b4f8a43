"""Per-site control (ControlMapParams): gain sensitivities s_i, release times t_i and the refractory
controller, on every CPU backend, against stored runs, analytic solutions, the Newton fixed point and
the NumPy reference."""

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from myometrium import reference
from myometrium.engine import simulate, tissues_for
from myometrium.errors import ParameterError, UnsupportedModelError
from myometrium.model.equations import rest_polynomial
from myometrium.model.lattice_fixed_point import lattice_fixed_point
from myometrium.observers import MemoryRecorder
from myometrium.params import (
    CellParams,
    Constant,
    ControlMapParams,
    ControlParams,
    IntegrationParams,
    NoiseParams,
    SimulationConfig,
    TissueParams,
    config_hash,
)
from myometrium.tissue import Tissue, realise_control_map

DATA = Path(__file__).with_name("data")


def _cases():
    spec = importlib.util.spec_from_file_location("make_control_defaults", DATA / "make_control_defaults.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


# ----------------------------------------------------------------------------- defaults: same bits
@pytest.mark.parametrize("name", ["sweep_noise", "sweep_delay", "members_noise", "rows_noise",
                                  "cells_delay_noise", "sweep_flat32"])
def test_defaults_are_the_stored_bits(name):
    """With every feature at its default the final state and window sums are the bits stored from
    the engine without the control slots (tests/data/make_control_defaults.py), on each CPU backend
    (generic sweep, delayed sweep, oracle, bands, cells, the flat fixed-L sweep)."""
    mod = _cases()
    stored = np.load(DATA / "control_defaults.npz")[name]
    np.testing.assert_array_equal(mod.run(name), stored)


def test_defaults_leave_config_and_hash_unchanged():
    """The default control map is absent from the provenance record, so result-store keys stay."""
    cfg = SimulationConfig(tissue=TissueParams(L=8))
    d = cfg.to_dict()
    assert "control_map" not in d
    assert config_hash(cfg) == config_hash(SimulationConfig.from_dict(d))
    cm = SimulationConfig(tissue=TissueParams(L=8), control_map=ControlMapParams(refractory_t=2.0))
    assert cm.to_dict()["control_map"]["refractory_t"] == 2.0
    back = SimulationConfig.from_dict(cm.to_dict())
    assert back.control_map == cm.control_map and config_hash(back) == config_hash(cm)


# ----------------------------------------------------------------------------- validation
@pytest.mark.parametrize("kwargs, name", [
    ({"refractory_t": -1.0}, "refractory_t"),
    ({"refractory_V": float("nan")}, "refractory_V"),
    ({"sensitivity": "gamma"}, "sensitivity"),
    ({"release": "sometimes"}, "release"),
    ({"sensitivity_cv": -0.1}, "sensitivity_cv"),
    ({"sensitivity_gradient": 3.0}, "sensitivity_gradient"),
    ({"release": "uniform", "release_t0": 5.0, "release_t1": 2.0}, "release_t1"),
    ({"release_speed": 0.0}, "release_speed"),
    ({"sensitivity": "map"}, "sensitivity_map"),
    ({"sensitivity": "map", "sensitivity_map": [[1.0, float("nan")], [1.0, 1.0]]}, "sensitivity_map"),
    ({"sensitivity": "map", "sensitivity_map": [[1.0, -2.0], [1.0, 1.0]]}, "sensitivity_map"),
    ({"release": "map", "release_map": [[1.0, 2.0, 3.0]]}, "release_map"),
    ({"release": "map", "release_map": [[1.0, -1.0], [1.0, 1.0]]}, "release_map"),
])
def test_bad_control_map_names_the_parameter(kwargs, name):
    with pytest.raises(ParameterError) as e:
        ControlMapParams(**kwargs)
    assert e.value.name == name


def test_map_of_the_wrong_size_is_refused():
    cm = ControlMapParams(sensitivity="map", sensitivity_map=np.ones((4, 4)))
    with pytest.raises(ParameterError, match=r"of shape \(8, 8\)"):
        SimulationConfig(tissue=TissueParams(L=8), control_map=cm)
    with pytest.raises(ParameterError, match="gain"):
        Tissue(np.ones((3, 3), int), np.ones((3, 3)), np.zeros((4, 3, 3)), gain=np.ones((2, 2)))


def test_drawn_maps_with_given_tissues_are_refused():
    cfg = SimulationConfig(tissue=TissueParams(L=4), control_map=ControlMapParams(sensitivity="lognormal",
                                                                                  sensitivity_cv=0.3),
                           integration=IntegrationParams(steps=2))
    with pytest.raises(ParameterError, match="control_map"):
        simulate(cfg, tissues=Tissue.homogeneous(4))


def test_cuda_refuses_the_per_site_control():
    from myometrium import backends

    cfg = SimulationConfig(tissue=TissueParams(L=4), control_map=ControlMapParams(refractory_t=1.0),
                           integration=IntegrationParams(steps=2))
    with pytest.raises(UnsupportedModelError, match="cuda"):
        simulate(cfg, backend="cuda")
    assert "cuda" in backends.REGISTRY


# ----------------------------------------------------------------------------- the draws
def test_lognormal_sensitivity_has_mean_one_and_the_cv():
    """s_i lognormal with mean 1 and CV 0.4: the sample moments of 256^2 draws (standard errors
    ~0.0016 for the mean, ~0.004 for the CV; tolerances 5 SE)."""
    s, t = realise_control_map(ControlMapParams(sensitivity="lognormal", sensitivity_cv=0.4), 256, 7)
    assert abs(s.mean() - 1.0) < 0.008
    assert abs(s.std() / s.mean() - 0.4) < 0.02
    assert np.isinf(t).all()


def test_release_draws_and_front():
    s, t = realise_control_map(ControlMapParams(release="uniform", release_t0=10.0, release_t1=30.0), 64, 3)
    assert (s == 1.0).all() and t.min() >= 10.0 and t.max() <= 30.0
    # uniform on [10, 30]: mean 20, sd 20/sqrt(12) / 64 per mean of 4096 draws ~ 0.09
    assert abs(t.mean() - 20.0) < 0.5
    _, tf = realise_control_map(ControlMapParams(release="front", release_t0=5.0, release_speed=2.0), 8, 0)
    np.testing.assert_allclose(tf[:, 3], 5.0 + (np.arange(8) + 0.5) / 2.0)


def test_maps_are_fixed_by_seed_and_member():
    cfg = SimulationConfig(tissue=TissueParams(L=8), seed=5,
                           control_map=ControlMapParams(sensitivity="lognormal", sensitivity_cv=0.5,
                                                        release="uniform", release_t0=1.0, release_t1=2.0))
    a = tissues_for(cfg, [0, 1, 2])
    b = tissues_for(cfg, [2])
    np.testing.assert_array_equal(a[2].gain, b[0].gain)
    np.testing.assert_array_equal(a[2].release, b[0].release)
    assert not np.array_equal(a[0].gain, a[1].gain)
    # the tissue's own draws do not move
    plain = tissues_for(cfg.replace(control_map=ControlMapParams()), [2])[0]
    np.testing.assert_array_equal(plain.n_p, b[0].n_p)
    np.testing.assert_array_equal(plain.init, b[0].init)


# ----------------------------------------------------------------------------- s_i: fixed point
def test_single_cell_fixed_point_with_sensitivity():
    """One controlled cell with s = 0.6 at alpha = 1.5 settles at a root of the Eq. (4) polynomial
    at alpha_eff = alpha s (hand-derived: G(V) - alpha s V = 0), not at one of the polynomial at
    alpha, and mu* = alpha s V*."""
    alpha, s = 1.5, 0.6
    cell = CellParams()
    t = Tissue.homogeneous(1, n_p=1, init=(0.1, 0.1, 0.5, 0.0)).with_control(gain=np.full((1, 1), s))
    cfg = SimulationConfig(tissue=TissueParams(L=1), control=ControlParams(alpha=alpha),
                           integration=IntegrationParams(steps=8000))
    ds = simulate(cfg, tissues=t)
    v = float(ds.V[0, 0, 0])
    # the fixed point is a stable focus: 800 time units leave far less than 1e-10
    assert abs(np.polyval(rest_polynomial(alpha * s, cell, 1.0)[::-1], v)) < 1e-10
    assert abs(np.polyval(rest_polynomial(alpha, cell, 1.0)[::-1], v)) > 1e-3
    assert abs(float(ds.mu[0, 0, 0]) - alpha * s * v) < 1e-10


def test_lattice_fixed_point_with_a_mosaic():
    """A coupled L = 8 lattice with a lognormal mosaic settles at the Newton fixed point of
    model/lattice_fixed_point.py with the per-site gain alpha s_i."""
    cm = ControlMapParams(sensitivity="lognormal", sensitivity_cv=0.3)
    cfg = SimulationConfig(tissue=TissueParams(L=8, nc=0.8), control=ControlParams(alpha=2.0),
                           integration=IntegrationParams(steps=6000), control_map=cm, seed=2)
    tissue = tissues_for(cfg, [0])[0]
    assert tissue.gain.std() > 0.1
    fp = lattice_fixed_point(tissue, 1.0, 2.0)
    assert fp.converged
    ds = simulate(cfg)
    np.testing.assert_allclose(ds.V[0].values, fp.V, atol=1e-9)
    # and the mosaic matters: the uniform-gain fixed point is elsewhere
    fp1 = lattice_fixed_point(tissue.with_control(gain=np.ones((8, 8))), 1.0, 2.0)
    assert np.abs(fp1.V - fp.V).max() > 1e-4


# ----------------------------------------------------------------------------- release
@pytest.mark.parametrize("L, backend", [(1, "cells"), (8, "sweep"), (8, "members"), (8, "sweep-rows")])
def test_released_mu_decays_exponentially(L, backend):
    """Release at t = 5 (step 50): after it d mu/dt = -gamma mu exactly, whatever V does, so
    mu(t) = mu(5) R^n with R the RK4 factor of -gamma dt (to round-off), and within RK4's
    truncation of the analytic exp(-gamma (t - 5)) (|R - e^{-gamma dt}| ~ (gamma dt)^5/120, 1e-6
    relative a step, 2.3e-6 after 150 steps)."""
    gamma, dt = 0.7, 0.1
    rel = np.full((L, L), 5.0)
    if L > 1:
        rel[0, 0] = np.inf  # one site never released keeps its control
    tissue = tissues_for(SimulationConfig(tissue=TissueParams(L=L, nc=1.0, init_amplitude=0.3)), [0])[0]
    tissue = tissue.with_control(release=rel)

    def run(steps):
        cfg = SimulationConfig(tissue=TissueParams(L=L), control=ControlParams(alpha=1.2, gamma=gamma),
                               integration=IntegrationParams(steps=steps, dt=dt))
        return simulate(cfg, tissues=tissue, backend=backend)

    m50 = run(50).mu[0].values
    m200 = run(200).mu[0].values
    z = -gamma * dt
    R = 1 + z + z * z / 2 + z**3 / 6 + z**4 / 24
    released = np.isfinite(rel)
    assert np.abs(m50[released]).min() > 1e-6
    np.testing.assert_allclose(m200[released], m50[released] * R**150, rtol=1e-12)
    np.testing.assert_allclose(m200[released], m50[released] * math.exp(-gamma * 15.0), rtol=5e-6)
    if L > 1:
        assert abs(m200[0, 0] / m50[0, 0] - R**150) > 1e-3


# ----------------------------------------------------------------------------- refractory
def test_refractory_holds_mu_constant():
    """A single oscillating cell (weak gain) with V_r = 0.5 and t_r = 3: from each crossing found at
    a step end, mu stays bit-for-bit constant over the next ceil(t_r/dt) = 30 steps, and moves
    otherwise."""
    dt, tr, vr = 0.1, 3.0, 0.5
    cfg = SimulationConfig(tissue=TissueParams(L=1), control=ControlParams(alpha=0.05),
                           integration=IntegrationParams(steps=3000, dt=dt),
                           control_map=ControlMapParams(refractory_V=vr, refractory_t=tr))
    t = Tissue.homogeneous(1, n_p=1, init=(0.6, 0.0, 0.5, 0.0))
    ds = simulate(cfg, tissues=t, observers=[MemoryRecorder(("V", "mu"), stride=1)])
    V = np.concatenate([[0.6], ds.rec_V[0, :, 0, 0].values])  # V after step j at index j
    mu = np.concatenate([[0.0], ds.rec_mu[0, :, 0, 0].values])
    ups = [j for j in range(1, len(V) - 1) if V[j - 1] < vr <= V[j]]
    assert len(ups) >= 3  # the cell oscillates through V_r
    n = math.ceil(tr / dt)
    frozen = np.zeros(len(V), bool)  # steps j + 1 .. j + n hold mu after a crossing seen after step j
    for j in ups:
        seg = mu[j:j + n + 1]
        np.testing.assert_array_equal(seg, np.full(seg.shape, mu[j]))
        frozen[j + 1:j + n + 1] = True
    moving = ~frozen[1:] & (np.arange(1, len(V)) > 1)
    assert (mu[1:][moving] != mu[:-1][moving]).mean() > 0.99
    # without the refractory interval the same cell moves mu on those steps
    ds0 = simulate(cfg.replace(control_map=ControlMapParams()), tissues=t,
                   observers=[MemoryRecorder(("mu",), stride=1)])
    mu0 = np.concatenate([[0.0], ds0.rec_mu[0, :, 0, 0].values])
    assert not np.array_equal(mu0, mu)


# ----------------------------------------------------------------------------- kernels agree
def _all_features(L, steps=400, members=2, sigma=0.0):
    return SimulationConfig(
        tissue=TissueParams(L=L, nc=0.7, init_amplitude=0.5), control=ControlParams(alpha=0.4),
        noise=NoiseParams(sigma=sigma), integration=IntegrationParams(steps=steps, equilibration=100),
        control_map=ControlMapParams(sensitivity="lognormal", sensitivity_cv=0.5, release="uniform",
                                     release_t0=10.0, release_t1=30.0, refractory_V=0.4, refractory_t=2.0),
        seed=4, members=members)


@pytest.mark.parametrize("L", [8, 32])
def test_backends_agree_bit_for_bit_with_every_feature(L):
    """The sweep (generic at L = 8, the flat fixed-L copy at 32), the bands and the four-pass oracle
    give the same bits with a mosaic, release times and refractory intervals, with noise."""
    cfg = _all_features(L, steps=300 if L == 8 else 120, sigma=0.03)
    out = {b: simulate(cfg, backend=b) for b in ("sweep", "members", "sweep-rows")}
    for b in ("members", "sweep-rows"):
        for v in ("V", "g", "Vp", "mu", "power", "mu2_mean"):
            np.testing.assert_array_equal(out[b][v].values, out["sweep"][v].values, err_msg=f"{b} {v}")


def test_sweep_matches_the_numpy_reference_with_every_feature():
    """Sweep against reference.integrate (textbook order, array operations): < 1e-10 after 400
    steps (the two differ only by the fused multiply-adds' round-off, ~1e-15 a step)."""
    cfg = _all_features(8, members=1)
    ds = simulate(cfg)
    t = tissues_for(cfg, [0])[0]
    assert (t.gain != 1).all() and np.isfinite(t.release).all()
    y = reference.integrate(t, Constant(0.4), 400, 0.1, cfg.cell, cfg.control, 1.0,
                            control_map=cfg.control_map)
    for i, v in enumerate(("V", "g", "Vp", "mu")):
        np.testing.assert_allclose(ds[v][0].values, y[i], rtol=0, atol=1e-10, err_msg=v)
    # the features were exercised: without them the reference ends elsewhere
    y0 = reference.integrate(t.with_control(gain=np.ones((8, 8)), release=np.full((8, 8), np.inf)),
                             Constant(0.4), 400, 0.1, cfg.cell, cfg.control, 1.0)
    assert np.abs(y0[3] - y[3]).max() > 1e-3


def test_same_bits_whatever_the_batch_split():
    cfg = _all_features(8, steps=200, members=3, sigma=0.05)
    whole = simulate(cfg)
    parts = [simulate(cfg, member_ids=[0]), simulate(cfg, member_ids=[1, 2])]
    for v in ("V", "mu", "power"):
        np.testing.assert_array_equal(whole[v].values,
                                      np.concatenate([p[v].values for p in parts]), err_msg=v)


# ----------------------------------------------------------------------------- Fig. EHG2's mosaic
def _ehg2(auc_mosaic_rows, members=16):
    import xarray as xr

    rows = np.repeat(np.arange(4), 4)
    def auc(vals):
        a = np.asarray(vals, float)[rows]
        return xr.DataArray(np.broadcast_to(a[None, :, None], (1, 16, 3)).copy(),
                            dims=("kind", "electrode", "fraction"),
                            coords={"kind": ["avgpower"], "fraction": [0.5, 0.75, 1.0]})
    return xr.Dataset({"auc": auc([0.8, 0.7, 0.7, 0.6]), "auc_mosaic": auc(auc_mosaic_rows),
                       "grid_row": ("electrode", rows), "nc_under": ("electrode", np.full(16, 0.7))},
                      attrs={"members": members, "mosaic_cv": 0.5})


def test_mosaic_claims_follow_the_hanley_mcneil_errors():
    """Hand-made AUC maps: equal rows at 0.9 (2 s.e. of the row difference 0.16 at 16 members per
    class, below the 0.2 the claim must resolve) hold both claims; a fundal row at 0.95 against a cervical row at 0.5 (difference 0.45)
    breaks the first; a grid at chance (0.5) leaves the second not measurable."""
    from myometrium.claims.ehg import claims_EHG2

    same = claims_EHG2(_ehg2([0.9, 0.9, 0.9, 0.9]))
    assert len(same) == 5 and [r["verdict"] for r in same[3:]] == ["holds", "holds"]
    apart = claims_EHG2(_ehg2([0.95, 0.8, 0.7, 0.5]))
    assert apart[3]["verdict"] == "does not hold"
    chance = claims_EHG2(_ehg2([0.5, 0.5, 0.5, 0.5]))
    assert chance[4]["verdict"] == "not measurable at this scale"
    # 4 members per class: 2 s.e. of the row difference ~0.4 cannot resolve 0.2, equal rows prove nothing
    assert claims_EHG2(_ehg2([0.9, 0.9, 0.9, 0.9], members=4))[3]["verdict"] == "not measurable at this scale"


def test_fundal_task_runs_the_mosaic():
    """The mosaic trajectory is the uniform tissue's with the lognormal gains: its sentinel metrics
    differ from the same member's at CV 0 (s = 1, the uniform tissue, same seed and noise)."""
    from myometrium.experiments.ehg import fundal_task

    a = {"L": 8, "nc": 0.7, "gradient": 0.4, "dt": 0.1, "n_burn": 100, "n_ramp": 400, "window": 128,
         "stride": 64, "sigma": 0.05, "noise_mV": 0.01, "fs": 200.0, "alpha_start": 0.9, "alpha_stop": 0.5,
         "seed": 3, "m": 0, "cls": "transition", "tissue": "mosaic", "mosaic_cv": 0.5}
    mos = fundal_task(a)["metric"].values
    flat = fundal_task({**a, "mosaic_cv": 0.0})["metric"].values
    assert np.isfinite(mos).all() and mos.shape == flat.shape
    assert not np.allclose(mos, flat)


# ----------------------------------------------------------------------------- the CLI
def test_cli_simulate_takes_the_control_map(tmp_path, capsys):
    import json

    from myometrium.cli import main

    out = tmp_path / "run.nc"
    args = ["simulate", "--L", "8", "--steps", "200", "--alpha", "0.5", "--seed", "3", "--sensitivity", "lognormal",
            "--sensitivity-cv", "0.4", "--release", "uniform", "--release-t0", "5", "--release-t1", "15",
            "--refractory-t", "2", "--refractory-V", "0.4", "--out", str(out), "--json"]
    assert main(args) == 0
    res = json.loads(capsys.readouterr().out)
    import xarray as xr

    ds = xr.open_dataset(out, engine="h5netcdf")
    cfg = SimulationConfig.from_dict(json.loads(ds.attrs["config"]))
    assert cfg.control_map == ControlMapParams(sensitivity="lognormal", sensitivity_cv=0.4, release="uniform",
                                               release_t0=5.0, release_t1=15.0, refractory_V=0.4,
                                               refractory_t=2.0)
    direct = simulate(cfg)
    np.testing.assert_array_equal(ds.V.values, direct.V.values)
    assert res["mu_bar"] == pytest.approx(float(direct.mu_bar.values[0]))


@pytest.mark.parametrize("args, needle", [
    (["--refractory-t", "-1"], "refractory_t must be in [0, inf]; got -1.0"),
    (["--sensitivity", "gamma"], "sensitivity must be one of uniform, lognormal, gradient, map; got 'gamma'"),
    (["--release", "uniform", "--release-t0", "5", "--release-t1", "1"], "release_t1 must be in [5, inf]"),
])
def test_cli_bad_control_map_exit_2(tmp_path, capsys, args, needle):
    from myometrium.cli import main

    out = tmp_path / "never.nc"
    assert main(["simulate", "--L", "8", "--steps", "20", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1
    assert not out.exists()


def test_toml_round_trip_of_a_map(tmp_path):
    rel = np.full((4, 4), np.inf)
    rel[0] = 3.0
    cfg = SimulationConfig(tissue=TissueParams(L=4),
                           control_map=ControlMapParams(release="map", release_map=rel))
    path = tmp_path / "c.toml"
    path.write_text(cfg.to_toml())
    back = SimulationConfig.from_toml(path)
    assert back.control_map == cfg.control_map
    np.testing.assert_array_equal(tissues_for(back, [0])[0].release, rel)


def test_gain_kernels_at_unit_sensitivity_give_the_default_bits():
    """A release time after the end of the run (finite, so the sweep runs its copies compiled for the
    per-site gain alpha s_i) with s_i = 1 gives the bits of the default kernels, which never read
    the sensitivity slot."""
    from myometrium import backends

    base = _all_features(8, steps=150, sigma=0.05).replace(control_map=ControlMapParams())
    late = base.replace(control_map=ControlMapParams(release="map", release_map=np.full((8, 8), 1e9)))
    for b in ("sweep", "sweep-rows"):
        d0, d1 = simulate(base, backend=b), simulate(late, backend=b)
        for v in ("V", "mu", "power"):
            np.testing.assert_array_equal(d0[v].values, d1[v].values, err_msg=f"{b} {v}")
    assert backends.per_site_gain(_run_arrays(late)) and not backends.per_site_gain(_run_arrays(base))


def _run_arrays(cfg):
    from myometrium import engine

    batch = engine._resolve(cfg, None, None, None, None)
    B = len(batch.member_ids)
    drive = engine._drive(cfg, [cfg.coupling_schedule] * B, [cfg.noise_schedule] * B, batch.L)
    return engine._allocate(cfg, batch, _NoFeed(), drive)


class _NoFeed:
    stride = 0
    recV = np.zeros((1, 1, 1, 1))
    recMu = np.zeros((1, 1, 1, 1))
    mu_on = False
