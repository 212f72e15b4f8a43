"""`myometrium simulate`: values, files, and one clear error with exit status 2 for bad input."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest
import xarray as xr

from myometrium.cli import main
from myometrium.engine import simulate
from myometrium.observers import MemoryRecorder, ZarrRecorder
from myometrium.params import IntegrationParams, SimulationConfig, TissueParams


def _run(args, capsys):
    rc = main(args)
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_simulate_json_and_netcdf_output(tmp_path, capsys):
    out = tmp_path / "run.nc"
    rc, stdout, _ = _run(
        ["simulate", "--L", "8", "--steps", "300", "--members", "2", "--alpha", "0.4", "--seed", "4",
         "--out", str(out), "--json"], capsys)
    assert rc == 0
    res = json.loads(stdout)
    assert res["steps"] == 300 and len(res["f_o"]) == 2 and res["site_steps_per_s"] > 0
    ds = xr.open_dataset(out, engine="h5netcdf")
    cfg = json.loads(ds.attrs["config"])
    assert cfg["tissue"]["L"] == 8 and cfg["seed"] == 4 and ds.attrs["version"]
    # the file holds the same numbers as the library call with the same config
    direct = simulate(SimulationConfig.from_dict(cfg))
    np.testing.assert_array_equal(ds.V.values, direct.V.values)
    assert res["mu_bar"] == pytest.approx(list(direct.mu_bar.values))


def test_config_file_and_cli_override(tmp_path, capsys):
    cfg = SimulationConfig(tissue=TissueParams(L=6, nc=0.3), integration=IntegrationParams(steps=120))
    path = tmp_path / "c.toml"
    path.write_text(cfg.to_toml())
    assert SimulationConfig.from_toml(path).to_dict() == cfg.to_dict()
    rc, stdout, _ = _run(["simulate", "--config", str(path), "--nc", "0.9", "--json"], capsys)
    assert rc == 0
    assert json.loads(stdout)["L"] == 6


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--nc", "1.3"], "n_c must be in [0, 1]; got 1.3"),
        (["--L", "-4"], "L must be an integer in [1, 4096]; got -4"),
        (["--dt", "0"], "dt must be in (0, 10]; got 0.0"),
        (["--dt", "0.5"], "dt must be <="),
        (["--bogus", "1"], "No such option: --bogus"),
        (["--steps", "x"], "Invalid value for '--steps'"),
        (["--tau", "0.01"], "tau must be 0 or >= dt"),
        (["--record", "W", "--record-out", "REC"],
         "--record must be comma-separated names from V, V_obs, mu; got 'W'"),
        (["--record", "V,V", "--record-out", "REC"], "--record must be each field once; got 'V,V'"),
        (["--record", "V"], "--record-out must be a path ending in .zarr (required with --record); got None"),
        (["--record", "V", "--record-out", "REC.nc"], "--record-out must be a path ending in .zarr"),
        (["--record-out", "REC"], "--record-out must be given only with --record"),
        (["--record", "mu", "--record-stride", "0", "--record-out", "REC"],
         "--record-stride must be an integer >= 1; got 0"),
        (["--record", "V", "--record-stride", "51", "--record-out", "REC"],
         "--record-stride must be an integer in [1, steps = 50]; got 51"),
    ],
)
def test_bad_input_exit_2_and_nothing_written(tmp_path, capsys, args, needle):
    out = tmp_path / "never.nc"
    args = [str(tmp_path / "rec.zarr") if a == "REC" else str(tmp_path / "rec.nc") if a == "REC.nc" else a
            for a in args]
    rc, stdout, stderr = _run(["simulate", "--L", "8", "--steps", "50", *args, "--out", str(out)], capsys)
    assert rc == 2
    assert needle in stderr
    assert stderr.count("\n") == 1  # one line
    assert not out.exists() and not list(tmp_path.iterdir())


def test_malformed_and_unknown_toml(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[tissue\nL = 3\n")
    rc, _, err = _run(["simulate", "--config", str(bad)], capsys)
    assert rc == 2 and "malformed TOML" in err
    unk = tmp_path / "unk.toml"
    unk.write_text("[tissue]\nLL = 3\n")
    rc, _, err = _run(["simulate", "--config", str(unk)], capsys)
    assert rc == 2 and "unknown key(s) ['LL']" in err


def test_console_script_exit_status():
    """The installed entry point (python -m myometrium) returns 2 on bad input."""
    p = subprocess.run([sys.executable, "-m", "myometrium", "simulate", "--nc", "2"], capture_output=True, text=True)
    assert p.returncode == 2 and "n_c must be in [0, 1]" in p.stderr


def test_zarr_recorder_streams_what_memory_recorder_holds(tmp_path):
    cfg = SimulationConfig(tissue=TissueParams(L=6), integration=IntegrationParams(steps=500), members=2)
    mem = MemoryRecorder(fields=("V", "mu"), stride=7)
    zr = ZarrRecorder(tmp_path / "rec.zarr", fields=("V", "mu"), stride=7)
    simulate(cfg, observers=[mem, zr], chunk=64)
    memds = mem.result()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # consolidated at the end: a plain open_zarr does not warn
        z = xr.open_zarr(tmp_path / "rec.zarr")
    np.testing.assert_array_equal(z.rec_V.values, memds.rec_V.values)
    np.testing.assert_array_equal(z.step.values, np.arange(7, 501, 7))


def test_simulate_record_streams_the_fields_of_the_run(tmp_path, capsys):
    """`simulate --record V,mu --record-stride 7 --record-out rec.zarr`: the store holds what a
    MemoryRecorder of the same run holds, bit for bit, with the run's attributes; --out names it."""
    rec, out = tmp_path / "rec.zarr", tmp_path / "run.nc"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rc, stdout, _ = _run(["simulate", "--L", "6", "--steps", "2500", "--members", "2", "--sigma",
                              "0.05", "--seed", "5", "--record", "V,mu", "--record-stride", "7",
                              "--record-out", str(rec), "--out", str(out), "--json"], capsys)
        assert rc == 0
        z = xr.open_zarr(rec)  # consolidated: no warning
    res = json.loads(stdout)
    assert res["record_out"] == str(rec)
    ds = xr.open_dataset(out, engine="h5netcdf")
    assert ds.attrs["zarr_recording"] == str(rec)
    assert z.attrs["config"] == ds.attrs["config"] and z.attrs["seed"] == 5 and z.attrs["version"]
    mem = MemoryRecorder(fields=("V", "mu"), stride=7)
    simulate(SimulationConfig.from_dict(json.loads(ds.attrs["config"])), observers=[mem])
    m = mem.result()
    np.testing.assert_array_equal(z.rec_V.values, m.rec_V.values)
    np.testing.assert_array_equal(z.rec_mu.values, m.rec_mu.values)
    np.testing.assert_array_equal(z.step.values, np.arange(7, 2501, 7))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec.zarr", "run.nc"]  # no scratch left


def test_simulate_record_of_a_failed_run_leaves_nothing(tmp_path, capsys):
    """A run that diverges after chunks of it were recorded leaves neither --record-out nor
    --out, nor a scratch store."""
    rc, _, err = _run(["simulate", "--L", "4", "--steps", "20000", "--sigma", "1.5", "--seed", "3",
                       "--record", "V", "--record-out", str(tmp_path / "rec.zarr"), "--out",
                       str(tmp_path / "run.nc")], capsys)
    assert rc == 2 and "simulation diverged" in err
    step = int(err.split("step ")[1].split(",")[0])
    assert step > 1024  # past the first chunk (1024 steps): the recording had been written to
    assert not list(tmp_path.iterdir())


def test_simulate_out_zarr_writes_and_reads_back_without_warnings(tmp_path, capsys):
    """`simulate --out run.zarr`: no warning on writing, and xr.open_zarr reads it back silently
    with the values of the JSON summary."""
    out = tmp_path / "run.zarr"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rc, stdout, _ = _run(["simulate", "--L", "6", "--steps", "300", "--members", "2", "--alpha",
                              "0.3", "--out", str(out), "--json"], capsys)
        assert rc == 0
        ds = xr.open_zarr(out)
        mu_bar = ds.mu_bar.values
    assert mu_bar.tolist() == pytest.approx(json.loads(stdout)["mu_bar"], rel=1e-12)
    assert not any(p.name.startswith(".run.zarr.tmp") for p in tmp_path.iterdir())


def test_bench_bad_rounds_exit_2(capsys):
    """`myometrium bench --rounds 0` is refused before anything is timed: one line, exit 2."""
    rc, stdout, stderr = _run(["bench", "--rounds", "0", "--json"], capsys)
    assert rc == 2
    assert "rounds must be an integer >= 1; got 0" in stderr
    assert stderr.count("\n") == 1 and stdout == ""


def test_help_names_the_toml_tables():
    """The --config help lists the TOML tables (rich markup would take "[cell]" for a style tag and
    drop it unless escaped)."""
    p = subprocess.run([sys.executable, "-m", "myometrium", "simulate", "--help"], capture_output=True,
                       text=True, env={**os.environ, "COLUMNS": "200"})
    assert p.returncode == 0
    for table in ("cell", "tissue", "control", "noise", "integration", "schedule"):
        assert f"[{table}]" in p.stdout
    assert "\\[" not in p.stdout
