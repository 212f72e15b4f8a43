"""WFDB records in and out, ``myometrium ehg record`` / ``ehg features``, and the EHG features
against closed forms, a second implementation and scipy."""

from __future__ import annotations

import math

import numpy as np
import pytest
import xarray as xr

from myometrium.analysis.ehg_features import channel_features, pair_features, sentinel
from myometrium.cli import main
from myometrium.errors import ParameterError
from myometrium.instruments.wfdb_io import read_record


@pytest.fixture(scope="module")
def run_zarr(tmp_path_factory):
    d = tmp_path_factory.mktemp("ehgrun")
    p = d / "run.zarr"
    rc = main(["simulate", "--L", "16", "--nc", "0.6", "--alpha", "0.3", "--sigma", "0.05", "--steps", "4000",
               "--seed", "2", "--record", "V", "--record-stride", "10", "--record-out", str(p), "--json"])
    assert rc == 0
    return p


def test_record_writes_wfdb_that_wfdb_rdrecord_reads(run_zarr, tmp_path, capsys):
    import wfdb

    out = tmp_path / "rec"
    rc = main(["ehg", "record", "--from", str(run_zarr), "--layout", "tpehg", "--mm-per-site", "6", "--out", str(out),
               "--noise-mV", "0.005", "--json"])
    assert rc == 0
    capsys.readouterr()
    rec = wfdb.rdrecord(str(out))
    assert rec.fs == 20 and rec.n_sig == 12 and rec.sig_len == 400
    assert rec.sig_name[:4] == ["S1", "S1_0.08-4Hz", "S1_0.3-3Hz", "S1_0.3-4Hz"]
    assert set(rec.units) == {"mV"} and set(rec.adc_gain) == {3276.7}
    # the same electrodes computed here, through the library, give the same samples
    from myometrium.instruments.ehg import Acquisition, PRESETS, PhysicalScale, acquire, make_layout, \
        potentials_from_recording

    scale = PhysicalScale(mm_per_site=6.0)
    lay = make_layout("tpehg", 16, scale)
    src = xr.open_zarr(run_zarr)
    pot = potentials_from_recording(src, lay, fs=20.0, scale=scale)
    acq = Acquisition(bands=PRESETS["tpehg"][2].bands, noise_mV=0.005)
    want = acquire(pot, acq, lay)["ehg"].values[0]
    np.testing.assert_allclose(rec.p_signal.T, want, atol=1e-9)
    back = read_record(out)
    np.testing.assert_array_equal(back["ehg_digital"].values, wfdb.rdrecord(str(out), physical=False).d_signal.T)
    # NetCDF out as well
    nc = tmp_path / "rec.nc"
    assert main(["ehg", "record", "--from", str(run_zarr), "--layout", "icelandic-4x4", "--mm-per-site", "6",
                 "--fs", "20", "--out", str(nc)]) == 0
    ds = xr.open_dataset(nc)
    assert ds["ehg"].shape == (1, 16, 4000 // 10) and ds.attrs["fs"] == 20.0  # stride 10 of the recording


def _hand_record(d, name, n_sig, fs, n, gain=13107.0, names=None, seed=0):
    """A record written byte by byte (no wfdb): header lines as the public EHG databases lay them out."""
    rng = np.random.default_rng(seed)
    codes = rng.integers(-3000, 3000, size=(n, n_sig)).astype("<i2")
    codes.tofile(d / f"{name}.dat")
    names = names or [f"S{k + 1}" for k in range(n_sig)]
    lines = [f"{name} {n_sig} {fs:g} {n}"]
    for k in range(n_sig):
        cs = int(codes[:, k].astype(np.int64).sum()) & 0xFFFF
        cs = cs - 0x10000 if cs >= 0x8000 else cs  # signed, as older writers put it
        lines.append(f"{name}.dat 16 {gain:g}/mV 16 0 {int(codes[0, k])} {cs} 0 {names[k]}")
    lines.append("#Comments: hand-made record")
    (d / f"{name}.hea").write_text("\n".join(lines) + "\n")
    return codes


@pytest.mark.parametrize("n_sig,fs,n", [(12, 20, 2400), (16, 200, 6000)])
def test_hand_made_records_of_the_public_layouts_read_and_give_features(tmp_path, capsys, n_sig, fs, n):
    codes = _hand_record(tmp_path, "pub1", n_sig, fs, n)
    ds = read_record(tmp_path / "pub1")
    np.testing.assert_allclose(ds["ehg"].values, codes.T / 13107.0)
    assert ds.attrs["fs"] == fs and ds.sizes["signal"] == n_sig
    out = tmp_path / "feat.nc"
    rc = main(["ehg", "features", str(tmp_path / "pub1.hea"), "--window-s", "20", "--json", "--out", str(out)])
    assert rc == 0
    import json

    res = json.loads(capsys.readouterr().out)
    assert len(res["signals"]) == n_sig and set(res["sentinel_tau"]["S1"]) == {"avgpower", "maxpeak"}
    f = xr.open_dataset(out)
    x = codes[: 20 * fs, 0] / 13107.0
    assert f["rms"].values[0, 0] == pytest.approx(x.std(), rel=1e-12)


def test_truncated_or_inconsistent_records_exit_2_and_write_nothing(tmp_path, capsys):
    _hand_record(tmp_path, "bad", 12, 20, 1200)
    raw = (tmp_path / "bad.dat").read_bytes()
    (tmp_path / "bad.dat").write_bytes(raw[:-100])
    out = tmp_path / "f.nc"
    assert main(["ehg", "features", str(tmp_path / "bad"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "truncated" in err[0] and not out.exists()
    _hand_record(tmp_path, "bad", 12, 20, 1200)
    hea = (tmp_path / "bad.hea").read_text().splitlines()
    parts = hea[3].split()
    parts[6] = str(int(parts[6]) + 1)  # the checksum of signal 3
    hea[3] = " ".join(parts)
    (tmp_path / "bad.hea").write_text("\n".join(hea) + "\n")
    assert main(["ehg", "features", str(tmp_path / "bad"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "checksum" in err[0] and not out.exists()
    hea[0] = "bad 12 20 1300"  # more samples than the data file holds
    (tmp_path / "bad.hea").write_text("\n".join(hea) + "\n")
    with pytest.raises(ParameterError, match="truncated"):
        read_record(tmp_path / "bad")


@pytest.mark.parametrize("args,msg", [
    (["--layout", "icelandic-5x5"], "layout must be one of"),
    (["--layout", "tpehg"], "inside the tissue"),  # 16 sites of 1.5 mm under a 70 mm square
    (["--z-mm", "0"], "z must be"),
    (["--fs", "400", "--mm-per-site", "6"], "sampling rate"),
    (["--fs", "200", "--mm-per-site", "6"], "sampling rate"),  # the recording holds every 10th step
])
def test_record_bad_input_exit_2_nothing_written(run_zarr, tmp_path, capsys, args, msg):
    out = tmp_path / "r"
    assert main(["ehg", "record", "--from", str(run_zarr), "--out", str(out), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and msg in err[0], err
    assert not any(tmp_path.iterdir())


def _sampen_reference(x, m=2, r=None):
    """Sample entropy by its definition (Richman & Moorman): -log(A / B), templates of length m and
    m + 1 over the same N - m starts, Chebyshev distance <= r, self-matches excluded."""
    x = np.asarray(x, float)
    r = 0.2 * x.std() if r is None else r
    N = x.size

    def count(mm):
        t = np.array([x[i: i + mm] for i in range(N - m)])
        d = np.abs(t[:, None, :] - t[None, :, :]).max(axis=2)
        return (np.sum(d <= r) - t.shape[0]) / 2

    return -math.log(count(m + 1) / count(m))


def test_channel_features_against_closed_forms_and_a_second_implementation():
    fs, n = 20.0, 1200
    t = np.arange(n) / fs
    rng = np.random.default_rng(4)
    sig = np.stack([0.3 * np.sin(2 * np.pi * 0.5 * t), 0.1 * rng.standard_normal(n)])
    f = channel_features(sig, fs, window=600, step=300)
    assert f.sizes["window"] == 3
    np.testing.assert_allclose(f["rms"].values[0], 0.3 / math.sqrt(2), rtol=1e-3)
    # Welch bins of 20/256 Hz: the tone's peak and median both in the bin holding 0.5 Hz
    assert np.all(np.abs(f["peak_frequency"].values[0] - 0.5) <= fs / 256)
    assert np.all(np.abs(f["median_frequency"].values[0] - 0.5) <= fs / 256)
    x = sig[1, :600] - sig[1, :600].mean()
    assert f["sample_entropy"].values[1, 0] == pytest.approx(_sampen_reference(x), rel=1e-6)


def test_pair_features_coherence_lag_and_velocity():
    fs, n = 20.0, 2000
    rng = np.random.default_rng(1)
    from scipy.signal import butter, sosfiltfilt

    base = sosfiltfilt(butter(2, [0.2, 2.0], "bandpass", fs=fs, output="sos"), rng.standard_normal(n + 50))
    # an event at base[E] shows in `lead` at sample E - 50 and in `lag` 10 samples (0.5 s) later
    lead, lag = base[50:], base[40:-10]
    c = rng.standard_normal(n)
    dist = np.array([[0, 35.0, 0], [35.0, 0, 0], [0, 0, 0]])
    p = pair_features(np.stack([lead, lag, c]), fs, window=1000, step=1000, band=(0.3, 1.5), distance_mm=dist)
    i01 = int(np.flatnonzero((p.pair_i.values == 0) & (p.pair_j.values == 1))[0])
    np.testing.assert_allclose(p["lag_s"].values[i01], 0.5)
    np.testing.assert_allclose(p["velocity_mm_s"].values[i01], 70.0)
    # a delayed copy: Welch segments of 128 samples share 118 of them, coherence >= (118/128)^2 = 0.85
    assert np.all(p["coherence"].values[i01] > 0.85)
    i02 = int(np.flatnonzero((p.pair_i.values == 0) & (p.pair_j.values == 2))[0])
    assert np.all(p["coherence"].values[i02] < 0.3)


def test_sentinel_on_channels_matches_scipy_kendall():
    from scipy.stats import kendalltau

    rng = np.random.default_rng(2)
    n = 4000
    grow = np.linspace(0.2, 1.0, n) * rng.standard_normal(n)  # variance rising in time
    flat = rng.standard_normal(n)
    s = sentinel(np.stack([grow, flat]), window=400, stride=200)
    met = s["metric"].values
    for c in range(2):
        for k in range(2):
            want = kendalltau(np.arange(met.shape[1]), met[c, :, k]).statistic
            assert s["tau"].values[c, k] == pytest.approx(want, abs=1e-12)
    assert s["tau"].values[0, 0] > 0.8 and abs(s["tau"].values[1, 0]) < 0.5
