"""The benchmark instruments compute what they claim (their speed is measured by `myometrium bench`,
never asserted here)."""

from __future__ import annotations

import numba
import numpy as np
import pytest

from myometrium import bench
from myometrium.engine import simulate
from myometrium.kernels import bound
from myometrium.kernels.sweep import FIXED_L
from myometrium.model.equations import pack_params
from myometrium.params import (
    ControlParams,
    IntegrationParams,
    NoiseParams,
    SimulationConfig,
    TissueParams,
)
from myometrium.tissue import Tissue


def test_arithmetic_bound_probe_is_the_cell_kernels_arithmetic():
    """kernels.bound (the bench's arithmetic bound) advances each site exactly as the engine
    advances an isolated cell (L = 1, constant gain, no noise, no delay): the same bits, so the
    probe does the whole RK4 step's work and the compiler has removed none of it."""
    n, steps, alpha = 8, 60, 0.3
    rng = np.random.default_rng(3)
    n_p = rng.poisson(0.7, n)
    ctrl = (np.arange(n) % 2).astype(float)
    init = np.zeros((n, 4))
    init[:, 0] = rng.uniform(-0.3, 0.3, n)
    init[:, 1] = rng.uniform(-0.1, 0.1, n)
    init[:, 2] = rng.uniform(0.0, 0.5, n)
    tissues = [Tissue(n_p[k].reshape(1, 1), ctrl[k].reshape(1, 1), init[k].reshape(4, 1, 1))
               for k in range(n)]
    cfg = SimulationConfig(
        tissue=TissueParams(L=1, D=1.0, nc=0.5),
        control=ControlParams(alpha=alpha),
        noise=NoiseParams(sigma=0.0),
        integration=IntegrationParams(dt=0.1, steps=steps, equilibration=steps // 2),
        members=n,
    )
    ds = simulate(cfg, tissues=tissues)
    prm = pack_params(cfg.cell, cfg.tissue, cfg.control, cfg.noise, cfg.integration.dt,
                      cfg.integration.vmax)
    S = np.zeros((1, 6, n))
    S[0, :4] = init.T
    S[0, 4] = n_p * cfg.cell.Cr
    S[0, 5] = ctrl * cfg.control.gamma
    bound.advance_cells(S, alpha, prm, steps)
    assert np.abs(S[0, 0] - init[:, 0]).max() > 1e-3  # the state moved
    for i, v in enumerate(("V", "g", "Vp", "mu")):
        np.testing.assert_array_equal(S[0, i], ds[v].values.reshape(n), err_msg=v)


def test_arithmetic_bound_restores_the_thread_count():
    """The probe runs on the threads asked for and leaves Numba's thread count as it found it."""
    before = numba.get_num_threads()
    r = bench.arithmetic_bound(1, site_steps=1e5, repeats=1)
    assert numba.get_num_threads() == before
    assert np.isfinite(r) and r > 0


def test_numpy_calibration_times_numpy_sampler():
    """The machine calibration is a time per sample of NumPy's sampler: finite, and above what any
    sampler can reach (0.1 ns is a fraction of one clock cycle)."""
    ns = bench.numpy_normal_ns(n=4096, repeats=2)
    assert np.isfinite(ns) and 0.1 < ns < 1e4


def test_bench_rounds_interleave_and_take_the_best(monkeypatch):
    """run_benchmarks times every entry once a round, rounds one after the other, and reports for
    each case the best over the rounds, the per-round rates and the median of the per-round ratios;
    the batch-16 configuration's timings come in time order. Checked with fake timings that return a
    running counter, so each value says when it was taken."""
    clock = iter(range(1, 10_000))
    calls = []

    def fake_jobs(quick):
        jobs = []
        for name, *_ in bench.CASES:
            jobs.append(("engine", name, lambda: float(next(clock))))
            jobs.append(("reference", name, lambda: 0.5))
        for L in bench.SCALING:
            jobs.append(("scaling", str(L), lambda: float(next(clock))))
        jobs.append(("breakdown", "batch16_L64_deterministic", lambda: float(next(clock))))
        return jobs

    monkeypatch.setattr(bench, "_jobs", fake_jobs)
    monkeypatch.setattr(bench, "simulate", lambda cfg, **k: calls.append((cfg.tissue.L, cfg.members)))
    monkeypatch.setattr(bench, "arithmetic_bound", lambda threads: 100.0 * threads)
    monkeypatch.setattr(bench, "_generator_ns", lambda: 2.0)
    monkeypatch.setattr(bench, "numpy_normal_ns", lambda: 20.0)
    res = bench.run_benchmarks(rounds=3)
    n_timed = len(bench.CASES) + len(bench.SCALING) + 1  # counter values per round
    assert res["rounds"] == 3
    batch = res["cases"][2]
    assert batch["name"] == "L64_batch16"
    # case 2 is the third counter value of each round
    assert batch["engine_rates_by_round"] == [3.0, 3.0 + n_timed, 3.0 + 2 * n_timed]
    assert batch["engine_site_steps_per_s"] == 3.0 + 2 * n_timed
    assert batch["ratio"] == (3.0 + 2 * n_timed) / 0.5
    assert batch["ratio_median_of_rounds"] == (3.0 + n_timed) / 0.5
    i64 = len(bench.CASES) + bench.SCALING.index(64) + 1
    seq = []
    for r in range(3):
        seq += [3.0 + r * n_timed, i64 + r * n_timed, n_timed + r * n_timed]
    assert res["batch16_rates_in_time_order"] == seq
    assert res["batch16_spread_within_run"] == max(seq) / min(seq)
    assert res["batch16_median_in_run"] == sorted(seq)[4]
    assert res["batch16_fraction_of_arithmetic_bound"] == batch["engine_site_steps_per_s"] / (
        100.0 * numba.get_num_threads())
    # the targets: each measured value beside its bound, met or not by its own comparison
    scal = [p["engine_site_steps_per_s"] for p in res["scaling"]]
    tg = res["targets"]
    assert tg["batch16_deterministic_site_steps_per_s"]["measured"] == batch["engine_site_steps_per_s"]
    assert tg["batch16_deterministic_site_steps_per_s"]["met"] is False  # tiny fake rates
    assert tg["batch16_noise_ratio"]["measured"] == res["cases"][3]["ratio"]
    assert tg["batch16_noise_ratio"]["met"] is (res["cases"][3]["ratio"] >= 15)
    assert tg["cost_per_site_step_max_over_min_L32_512"]["measured"] == max(scal) / min(scal)
    assert tg["cost_per_site_step_max_over_min_L32_512"]["met"] is (max(scal) / min(scal) <= 2)
    assert res["paper_trajectory_s"] is not None and tg["paper_trajectory_s"]["met"] is True
    # the warm-up compiles, before any timing, every fixed-L copy of the sweep kernels, for whole
    # members and for one member; the last call is the paper trajectory
    warm = calls[:-1]
    for L in FIXED_L:
        assert (L, 2) in warm and (L, 1) in warm
    assert calls[-1] == (64, 1) and len(calls) == 3 + 2 * len(FIXED_L)


def test_bench_targets_are_judged_by_their_comparison():
    t = bench._targets({"batch16_deterministic_site_steps_per_s": 1.6e8, "batch16_noise_ratio": 14.9,
                        "cost_per_site_step_max_over_min_L32_512": 2.0, "paper_trajectory_s": 31.0})
    assert t["batch16_deterministic_site_steps_per_s"]["met"] is True
    assert t["batch16_noise_ratio"]["met"] is False
    assert t["cost_per_site_step_max_over_min_L32_512"]["met"] is True  # within 2x: <= 2
    assert t["paper_trajectory_s"]["met"] is False
    assert t["batch16_noise_site_steps_per_s"] == {"target": 1.2e8, "op": ">=", "measured": None,
                                                   "met": None}


def test_bench_refuses_rounds_below_one():
    import pytest

    from myometrium.errors import ParameterError

    with pytest.raises(ParameterError, match="rounds"):
        bench.run_benchmarks(rounds=0)


def test_closed_loop_bench_reports_both_ensembles():
    from myometrium.bench_closed_loop import TARGET_RATIO, run_closed_loop_bench
    from myometrium.errors import ParameterError

    r = run_closed_loop_bench(members=2, L=8, n_burn=200, n_ramp=1000, window=256, stride=64)
    assert len(r["open_s"]) == len(r["closed_s"]) == len(r["combined_s"]) == 2
    assert r["steps_open"] == r["steps_closed"] == 1200 and r["batch"] == 1
    assert r["ratio"] == sum(r["closed_s"]) / sum(r["open_s"]) and r["met"] == (r["ratio"] <= TARGET_RATIO)
    with pytest.raises(ParameterError, match="members"):
        run_closed_loop_bench(members=0)


def test_bench_closed_loop_bad_members_exit_2(capsys):
    from myometrium.cli import main

    assert main(["bench", "--closed-loop", "-1"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
