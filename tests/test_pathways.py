"""Pathways to loss of quiescence (analysis.pathways, experiments.pathways, `myometrium pathway`):
tissue onset and the released fraction against brute-force counts, the crossing search against
analytic boundaries and against alpha_lin evaluated beside it, the runs' determinism, and the CLI's
bad input."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from myometrium.analysis.pathways import (
    crossing_along,
    released_fraction,
    tissue_onset,
)
from myometrium.cli import main


def _brute_onset(on, off, f_on):
    """Scan every event time: the fraction of sites with onset <= t < offset."""
    times = np.unique(np.concatenate([on[np.isfinite(on)], off[np.isfinite(off)]]))
    need = math.ceil(f_on * on.size - 1e-12)
    state = [(t, int(((on <= t) & ~(np.isfinite(off) & (off <= t))).sum())) for t in times]
    t_on = next((t for t, c in state if c >= need), math.nan)
    if not math.isfinite(t_on):
        return math.nan, math.nan
    t_off = next((t for t, c in state if t > t_on and c < need), math.nan)
    return t_on, t_off


@pytest.mark.parametrize("seed", range(20))
def test_tissue_onset_matches_a_brute_force_scan(seed):
    rng = np.random.default_rng(seed)
    n = 30
    on = np.where(rng.random(n) < 0.7, rng.uniform(0, 100, n), np.nan)
    off = np.where(np.isfinite(on) & (rng.random(n) < 0.6), on + rng.uniform(1, 80, n), np.nan)
    f_on = float(rng.choice([0.1, 0.3, 0.5]))
    got = tissue_onset(on, off, f_on)
    want = _brute_onset(on, off, f_on)
    np.testing.assert_equal(got, want)


def test_released_fraction_counts_controlled_sites_not_yet_released():
    rng = np.random.default_rng(1)
    c = rng.random((9, 9)) < 0.6
    rel = rng.uniform(0, 10, (9, 9))
    t = np.array([-1.0, 0.0, 3.3, 7.0, 11.0])
    want = [(c & (rel > x)).sum() / 81 for x in t]
    np.testing.assert_allclose(released_fraction(c, rel, t), want, rtol=0, atol=0)


class _B:
    def __init__(self, a, kind="hopf", omega=0.2):
        self.alpha_lin, self.crossing, self.omega = a, kind, omega


def test_crossing_along_finds_the_analytic_crossing():
    # alpha_lin(p) = p^2 on [0, 2] against alpha = 1.21: the crossing is at p = 1.1
    cr = crossing_along(lambda p: _B(p * p), lambda p: 1.21, 0.0, 2.0, tol=1e-6)
    assert cr.kind == "hopf" and abs(cr.position - 1.1) < 1e-6 and cr.position >= 1.1
    # decreasing path coordinate (D falling): alpha_lin(D) = 1 / D, alpha = 2 -> D = 0.5
    cr = crossing_along(lambda D: _B(1.0 / D), lambda D: 2.0, 1.0, 0.1, tol=1e-6)
    assert abs(cr.position - 0.5) < 1e-6 and cr.position <= 0.5
    # no crossing, and unstable from the start
    assert crossing_along(lambda p: _B(0.1), lambda p: 1.0, 0.0, 1.0, tol=1e-3).kind == "none"
    assert crossing_along(lambda p: _B(2.0), lambda p: 1.0, 0.0, 1.0, tol=1e-3).kind == "start"
    # not stabilised (NaN alpha_lin) counts as unstable
    cr = crossing_along(lambda p: _B(math.nan if p > 0.3 else 0.0), lambda p: 1.0, 0.0, 1.0, tol=1e-6)
    assert abs(cr.position - 0.3) < 1e-6


def test_crossing_along_integer_path_is_the_first_unstable_index():
    vals = np.cumsum(np.random.default_rng(3).uniform(0, 0.01, 200))
    alpha = float(vals[137]) - 1e-9
    cr = crossing_along(lambda j: _B(float(vals[int(j)])), lambda j: alpha, 0, 199, tol=1, integer=True)
    assert cr.position == 137 and cr.evaluations <= 12


# ----------------------------------------------------------------------------- the experiment

from myometrium.experiments import pathways as pw
from myometrium.experiments.base import Profile


def _tiny(name):
    s = pw.setup_for(Profile("tiny"))
    return s, next(p for p in s.pathways if p.name == name)


def test_schedules_follow_the_pathway():
    s, p = _tiny("D down")
    a = pw._args(s, 0, p, "transition", 0, reverse=True)
    cfg = pw._config(a, s.n_burn + 2 * s.n_ramp, a_lin=0.1)
    tb, tr = s.n_burn * s.dt, s.n_ramp * s.dt
    np.testing.assert_allclose(cfg.coupling_schedule.alpha(np.array([0, tb, tb + tr / 2, tb + tr, tb + 2 * tr])),
                               [1.0, 1.0, 0.6, 0.2, 1.0])
    assert float(cfg.alpha_schedule.alpha(tb + tr)) == pytest.approx(0.12)
    null = pw._config(pw._args(s, 0, p, "null", 0), s.steps, a_lin=0.1)
    assert float(null.alpha_schedule.alpha(0.0)) == pytest.approx(0.12 + s.null_offset)
    s, p = _tiny("no re-engagement")
    cfg = pw._config(pw._args(s, 0, p, "transition", 0), s.steps, a_lin=0.1)
    np.testing.assert_allclose(cfg.alpha_schedule.alpha(np.array([0.0, tb + tr])), [0.3, 0.12])
    assert cfg.control_map.refractory_t == p.refractory_t
    s, p = _tiny("n_c released")
    cfg = pw._config(pw._args(s, 0, p, "transition", 0), s.steps, a_lin=0.1)
    # release times uniform on [t_b, t_b + t_r / fraction]: the fraction released by the ramp's end
    assert cfg.control_map.release_t1 == pytest.approx(tb + tr / p.release_fraction)


def test_pathway_runs_repeat_bit_for_bit():
    s, p = _tiny("n_c released")
    for rev in (False, True):
        a = pw._args(s, 0, p, "transition", 0, reverse=rev)
        x, y = pw.pathway_task(a), pw.pathway_task(a)
        for v in x.data_vars:
            np.testing.assert_array_equal(x[v].values, y[v].values)


def test_nc_crossing_is_where_alpha_lin_passes_the_gain():
    """The crossing of the n_c pathway against alpha_lin evaluated beside it: with the released
    sites of the crossing unstable, with one fewer stable."""
    from myometrium.analysis.linear_stability import linear_critical_gain
    from myometrium.engine import tissues_for
    from myometrium.tissue import Tissue

    s, p = _tiny("n_c released")
    a = pw._args(s, 0, p, "transition", 0, reverse=True)
    res = pw.linear_path_task(a)
    tis = tissues_for(pw._config(a, s.steps), [0])[0]
    alpha = float(res["alpha_path"])
    if str(res["cross_kind"].values) not in ("hopf", "fold"):
        pytest.skip("this tiny member does not cross")
    t_x = float(res["cross_time"])
    c = tis.controlled

    def alin(t):
        ctrl = np.where(c & (tis.release <= t), 0.0, tis.ctrl)
        return linear_critical_gain(Tissue(tis.n_p, ctrl, tis.init), a.D, tol=1e-6).alpha_lin

    before = np.max(tis.release[c & (tis.release < t_x)], initial=0.0)
    assert alin(t_x) >= alpha - 1e-4 and alin(before) < alpha + 1e-4
    assert float(res["cross_position"]) == pytest.approx(released_fraction(c, tis.release, np.array([t_x]))[0])


# ----------------------------------------------------------------------------- the CLI


@pytest.mark.parametrize("args, name", [
    (["--kind", "pressure"], "--kind"),
    (["--kind", "D", "--direction", "sideways"], "--direction"),
    (["--kind", "D", "--direction", "up", "--D-end", "0.5"], "--D-end"),
    (["--kind", "nc", "--release-fraction", "0"], "release_fraction"),
    (["--kind", "nc", "--release", "spiral"], "release"),
    (["--kind", "noise", "--ell-n", "-1"], "ell_n"),
    (["--kind", "noise", "--tau-n", "-2"], "tau_n"),
    (["--kind", "noise", "--sigma-end", "-0.1"], "sigma_end"),
    (["--kind", "reengage", "--refractory-t", "-5"], "refractory_t"),
    (["--kind", "reengage", "--members", "0"], "--members"),
])
def test_pathway_cli_bad_input_one_line_exit_2_nothing_written(args, name, tmp_path, capsys):
    out = tmp_path / "o"
    rc = main(["pathway", "--profile", "tiny", "--out", str(out), *args])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and name in err[0], err
    assert not out.exists()


def test_pathway_cli_json_and_outputs(tmp_path, capsys):
    out = tmp_path / "o"
    rc = main(["pathway", "--kind", "nc", "--profile", "tiny", "--members", "2", "--members-det", "1",
               "--out", str(out), "--json"])
    res = json.loads(capsys.readouterr().out)
    assert rc == 0 and res["kind"] == "nc" and res["coordinate"] == "n_c"
    assert len(res["onset_time_noise_on"]) == 2 and set(res["auc"]) == {"avgpower", "maxpower", "avgpeak", "maxpeak"}
    assert (out / "pathway.nc").exists() and (out / "fig-PW1.png").exists() and (out / "fig-PW2.png").exists()


@pytest.mark.parametrize("args, name", [
    (["--ell-n", "-1"], "ell_n"),
    (["--tau-n", "-0.5"], "tau_n"),
    (["--D-schedule", "0:1,10:-0.5"], "D"),
    (["--sigma-schedule", "0:0.05,10:-0.01"], "sigma"),
])
def test_simulate_refuses_the_pathways_bad_model_input(args, name, tmp_path, capsys):
    out = tmp_path / "run.nc"
    rc = main(["simulate", "--L", "8", "--steps", "200", *args, "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and name in err[0], err
    assert not out.exists()


def test_simulate_refuses_a_release_map_of_the_wrong_shape(tmp_path, capsys):
    cfg = tmp_path / "run.toml"
    cfg.write_text('[tissue]\nL = 8\n[integration]\nsteps = 50\n[control_map]\nrelease = "map"\n'
                   'release_map = [[1.0, 2.0], [3.0, 4.0]]\n')
    out = tmp_path / "run.nc"
    rc = main(["simulate", "--config", str(cfg), "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and ("release_map" in err[0] or "control_map" in err[0]), err
    assert not out.exists()
