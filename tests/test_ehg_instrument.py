"""The virtual EHG instrument: lead field against analytic volume-conductor solutions, sampling,
layouts, acquisition (filters against their frequency response, quantisation, noise) and the
observer against the same electrodes applied to a stored recording."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import xarray as xr

from myometrium.errors import ParameterError
from myometrium.instruments.ehg import (
    Acquisition,
    EHGObserver,
    Layout,
    PhysicalScale,
    VolumeConductor,
    acquire,
    lead_field,
    make_layout,
    periodic_laplacian,
    potential_of_sources,
    potentials_dataset,
    potentials_from_recording,
    sampling_stride,
)
from myometrium.observers import RunInfo

SCALE = PhysicalScale(mm_per_site=1.0)
COND = VolumeConductor()


def _info(L, dt=0.1, B=1):
    return RunInfo(n_members=B, L=L, dt=dt, steps=0, t_eq=0, controlled=np.zeros((B, L, L), bool),
                   n_p=np.zeros((B, L, L), np.int64))


def test_single_source_gives_the_analytic_inverse_distance_profile():
    """One current source at site j: phi_e = kappa I / sqrt(d^2 + z^2) at every electrode, kappa =
    rho D d v / (4 pi) written out by hand (the point-source solution of the volume conductor)."""
    L, z = 40, 3.0
    I = np.zeros((L, L))
    I[20, 10] = 2.5
    xs = np.array([10.5, 12.5, 15.5, 20.5, 30.5, 39.0])  # along the source's row, mm
    lay = Layout.from_coordinates(np.stack([xs, np.full(xs.size, 20.5)], 1), z_mm=z)
    phi = potential_of_sources(I, lay, SCALE, COND, D=1.0)
    kappa = 1.0 * 1.0 * 5.0 * 60.0 / (4 * math.pi)
    d = xs - 10.5  # the source sits at (10.5, 20.5) mm: site centres at (i + 1/2) h
    np.testing.assert_allclose(phi, kappa * 2.5 / np.sqrt(d**2 + z**2), rtol=1e-13)
    # far from the source (d >> z) the profile falls as 1/r: log-log slope -> -1
    slope = np.polyfit(np.log(np.hypot(d[-3:], z)), np.log(phi[-3:]), 1)[0]
    assert slope == pytest.approx(-1.0, abs=1e-9)


def test_lead_field_of_a_potential_whose_laplacian_is_one_source():
    """Summation by parts on the torus: V solving Delta V = delta_j - 1/L^2 (periodic Green's function,
    by FFT) gives through the lead-field matrix exactly kappa (1/r_j - mean over sites of 1/r)."""
    L, z = 32, 4.0
    src = np.zeros((L, L))
    src[9, 14] = 1.0
    rhs = src - 1.0 / L**2
    k = 2 * np.pi * np.fft.fftfreq(L)
    lam = (2 * np.cos(k)[None, :] - 2) + (2 * np.cos(k)[:, None] - 2)
    lam[0, 0] = 1.0
    Vh = np.fft.fft2(rhs) / lam
    Vh[0, 0] = 0.0
    V = np.real(np.fft.ifft2(Vh))
    np.testing.assert_allclose(periodic_laplacian(V), rhs, atol=1e-12)
    lay = make_layout("grid:3x3:6", L, SCALE, z_mm=z)
    M = lead_field(lay, L, SCALE, COND, D=2.0)
    phi = M @ V.ravel()
    kappa = COND.kappa(SCALE, 2.0)
    X, Y = np.meshgrid(np.arange(L) + 0.5, np.arange(L) + 0.5)
    want = []
    for xe, ye in lay.xy_mm:
        inv = 1.0 / np.sqrt((X - xe) ** 2 + (Y - ye) ** 2 + z**2)
        want.append(kappa * (inv[9, 14] - inv.mean()))
    np.testing.assert_allclose(phi, want, rtol=1e-9, atol=1e-12)


def test_plane_wave_gives_a_biphasic_deflection_and_arrival_times_along_a_row():
    """A depolarisation front V = (1 + tanh((x_f(t) - x)/w)) / 2 crossing the sheet at speed c:
    each electrode of a row sees a positive deflection while the front approaches and a negative
    one after it passed (the unipolar electrogram), crossing zero when the front is under it
    (antisymmetry of V'' about the front against the symmetric kernel); arrival times x_e / c.
    The band's back edge, 70 mm behind, adds a small share of the opposite sign that moves with the
    front: it shifts every crossing by the same fraction of a time unit and leaves the speed."""
    L, w, c, z = 160, 4.0, 0.8, 3.0
    dt = 0.1
    xe = np.array([95.0, 105.0, 115.0, 125.0, 135.0])
    lay = Layout.from_coordinates(np.stack([xe, np.full(xe.size, 80.0)], 1), z_mm=z)
    scale = PhysicalScale(mm_per_site=1.0, seconds_per_unit=0.05)
    obs = EHGObserver(lay, fs=200.0, scale=scale, conductor=COND, D=1.0)
    obs.setup(_info(L, dt))
    x = np.arange(L) + 0.5
    nsteps = 900
    t = (np.arange(nsteps) + 1) * dt
    # the band's back edge sits 70 mm behind the front, far from the row while the front crosses it
    for j0 in range(0, nsteps, 200):
        tt = t[j0: j0 + 200]
        xf = 80.0 + c * tt
        prof = 0.5 * (np.tanh((xf[:, None] - x[None]) / w) - np.tanh((xf[:, None] - 70 - x[None]) / w))
        frames = np.broadcast_to(prof[:, None, :], (tt.size, L, L))[None]
        obs.update(j0 + 1, {"V": frames}, np.ones(1, bool))
    phi = obs.result()["ehg_potential"].values[0]
    arrivals = []
    for e in range(xe.size):
        t_arr = (xe[e] - 80.0) / c
        before = (t > t_arr - 12) & (t < t_arr - 1)
        after = (t > t_arr + 1) & (t < t_arr + 12)
        assert phi[e, before].max() > 0 and phi[e, before].min() > -1e-3 * phi[e, before].max()
        assert phi[e, after].max() < 1e-3 * abs(phi[e, after].min())
        win = (t > t_arr - 3) & (t < t_arr + 3)
        tw, pw = t[win], phi[e, win]
        k = np.flatnonzero((pw[:-1] > 0) & (pw[1:] <= 0))[0]
        arrivals.append(tw[k] + pw[k] / (pw[k] - pw[k + 1]) * dt)
    arrivals = np.array(arrivals)
    offset = arrivals - (xe - 80.0) / c
    assert np.abs(offset).max() < 0.6  # under one time unit (0.8 mm of travel)
    np.testing.assert_allclose(offset, offset.mean(), atol=0.02)  # the same shift at every electrode
    speed = 1.0 / np.polyfit(xe, arrivals, 1)[0]
    assert speed == pytest.approx(c, rel=2e-3)
    # the whole deflection against the continuum source formula over the same 160 mm sheet:
    # kappa * int V_xx(x) K(x - x_e) dx, K = int_0^160 dy / r done analytically (asinh), the x
    # integral by scipy.integrate.quad; the lattice differs by the 5-point stencil's O(h^2 / w^2)
    from scipy.integrate import quad

    def vxx(xx, xf):
        f = lambda u: -np.tanh(u) / np.cosh(u) ** 2 / w**2  # d2/dx2 of tanh((xf - x)/w) / 2 ... times 2
        return f((xf - xx) / w) - f((xf - 70 - xx) / w)

    kappa = COND.kappa(scale, 1.0)
    e = 2
    for k in range(200, 900, 50):
        xf = 80.0 + c * t[k]

        def integrand(xx):
            a = np.hypot(xx - xe[e], z)
            return vxx(xx, xf) * (np.arcsinh((160 - 80.0) / a) + np.arcsinh(80.0 / a))

        ref = kappa * quad(integrand, 0.0, 160.0, points=[xf, xf - 70, xe[e]], limit=400)[0]
        assert phi[e, k] == pytest.approx(ref, abs=0.01 * np.abs(phi[e]).max())


@pytest.mark.parametrize("fs,stride", [(200.0, 1), (20.0, 10), (100.0, 2)])
def test_sampling_stride_follows_dt_and_the_time_unit(fs, stride):
    assert sampling_stride(fs, 0.1, PhysicalScale()) == stride
    assert PhysicalScale().simulation_rate(0.1) == pytest.approx(200.0)


@pytest.mark.parametrize("fs", [300.0, 30.0, 0.0, -5.0])
def test_sampling_rate_above_the_simulation_or_not_a_divisor_is_refused(fs):
    with pytest.raises(ParameterError, match="sampling rate"):
        sampling_stride(fs, 0.1, PhysicalScale())


def test_layouts_geometry_and_bad_input():
    ice = make_layout("icelandic-4x4", 64)
    assert ice.n_electrodes == 16 and len(ice.channels) == 16
    d = np.diff(np.unique(ice.xy_mm[:, 0]))
    np.testing.assert_allclose(d, 17.5)
    np.testing.assert_allclose(ice.xy_mm.mean(axis=0), [48.0, 48.0])  # centred on 96 mm
    tp = make_layout("tpehg", 64)
    assert tp.channel_names == ("S1", "S2", "S3")
    # S1 = E2 - E1 horizontal above the navel, S2 = E2 - E3 vertical, S3 = E4 - E3 horizontal below
    np.testing.assert_allclose(tp.xy_mm[1] - tp.xy_mm[0], [70.0, 0.0])
    np.testing.assert_allclose(tp.xy_mm[2] - tp.xy_mm[1], [0.0, 70.0])
    hd = make_layout("hd-16x16", 64)
    assert hd.n_electrodes == 256 and np.ptp(hd.xy_mm[:, 0]) == pytest.approx(52.5)
    assert make_layout("lattice:full", 8).n_electrodes == 64
    with pytest.raises(ParameterError, match="inside the tissue"):
        make_layout("tpehg", 32)  # 48 mm of tissue under a 70 mm square
    with pytest.raises(ParameterError, match="inside the tissue"):
        make_layout("coords:10,10;200,5", 64)
    with pytest.raises(ParameterError, match="z must be"):
        make_layout("icelandic-4x4", 64, z_mm=0.0)
    with pytest.raises(ParameterError, match="layout must be one of"):
        make_layout("icelandic-5x5", 64)


def test_tpehg_bipolar_channels_are_electrode_differences():
    lay = make_layout("tpehg", 64)
    P = np.arange(4 * 5, dtype=float).reshape(1, 4, 5) ** 1.5
    ds = potentials_dataset(P, np.arange(1, 6) * 10, 0.1, lay, 20.0, PhysicalScale(), COND, 1.0)
    ds = ds.assign_coords(member=[0])
    out = acquire(ds, Acquisition(gain=1e3), lay)
    s = out["ehg"].values[0]
    np.testing.assert_allclose(s[0], P[0, 1] - P[0, 0], atol=0.5e-3)
    np.testing.assert_allclose(s[1], P[0, 1] - P[0, 2], atol=0.5e-3)
    np.testing.assert_allclose(s[2], P[0, 3] - P[0, 2], atol=0.5e-3)


def _tone_dataset(freqs, fs=20.0, n=4000, amp=0.5):
    lay = Layout.from_coordinates([[1.0 + k, 1.0] for k in range(len(freqs))])
    t = np.arange(n) / fs
    P = np.stack([amp * np.sin(2 * np.pi * f * t) for f in freqs])[None]
    ds = potentials_dataset(P, np.arange(n), 1.0 / (fs * 0.05), lay, fs, PhysicalScale(), COND, 1.0)
    return ds.assign_coords(member=[3]), lay, t


def test_tpehg_filters_are_zero_phase_with_the_butterworth_response():
    """A tone inside the 0.3-3 Hz band keeps its phase (zero-phase filtering) and the forward-backward
    gain |H(f)|^2 of the 4-pole Butterworth band-pass from scipy.signal.sosfreqz; tones outside are
    attenuated."""
    from scipy import signal

    freqs = [0.05, 1.0, 6.0]
    ds, lay, t = _tone_dataset(freqs)
    acq = Acquisition(bands=((0.3, 3.0),), gain=5e4)
    out = acquire(ds, acq, lay)["ehg"].values[0]
    sos = signal.butter(2, [0.3, 3.0], btype="bandpass", fs=20.0, output="sos")
    mid = slice(1000, 3000)  # away from the ends, where the padding matters
    for k, f in enumerate(freqs):
        _, h = signal.sosfreqz(sos, worN=[f], fs=20.0)
        want = abs(h[0]) ** 2 * 0.5 * np.sin(2 * np.pi * f * t)
        np.testing.assert_allclose(out[k, mid], want[mid], atol=1e-3)  # 0.2 % of the tone
    assert np.abs(out[0, mid]).max() < 0.05 and np.abs(out[2, mid]).max() < 0.1
    peaks_in = np.flatnonzero((out[1, 1:-1] > out[1, :-2]) & (out[1, 1:-1] > out[1, 2:]))[5:10] + 1
    np.testing.assert_allclose(t[peaks_in] % 1.0, 0.25, atol=0.5 / 20.0)  # peaks where the sine peaks


def test_quantisation_noise_and_member_seeding():
    ds, lay, _ = _tone_dataset([1.0], n=20000, amp=0.2)
    clean = acquire(ds, Acquisition(gain=1000.0), lay)
    codes = clean["ehg_digital"].values[0, 0]
    x = ds["ehg_potential"].values[0, 0]
    np.testing.assert_array_equal(codes, np.rint(x * 1000.0).astype(np.int16))
    assert np.abs(clean["ehg"].values[0, 0] - x).max() <= 0.5 / 1000.0 + 1e-15
    sat = acquire(ds, Acquisition(gain=2e5), lay)  # 0.2 mV * 2e5 > 32767: clipped
    assert int(sat["ehg_clipped"].values[0, 0]) > 0 and sat["ehg_digital"].values.max() == 32767
    noisy = acquire(ds, Acquisition(gain=1e4, noise_mV=0.01, seed=7), lay)
    resid = noisy["ehg"].values[0, 0] - x
    assert resid.std() == pytest.approx(0.01, rel=0.03)  # 20,000 samples: 1 % standard error
    # member label 3's noise is its own whatever the batch: the same stream standalone
    rng = np.random.default_rng(np.random.SeedSequence(7, spawn_key=(3,)))
    np.testing.assert_allclose(noisy["ehg"].values[0, 0], np.rint((x + rng.normal(0, 0.01, x.size)) * 1e4) / 1e4)


def test_observer_during_the_run_equals_the_stored_recording(tmp_path):
    """The same electrodes fed live by the engine and afterwards from a Zarr recording of V."""
    from myometrium.engine import simulate
    from myometrium.observers import ZarrRecorder
    from myometrium.params import ControlParams, IntegrationParams, NoiseParams, SimulationConfig, TissueParams

    cfg = SimulationConfig(tissue=TissueParams(L=16, nc=0.5), control=ControlParams(alpha=0.3),
                           noise=NoiseParams(sigma=0.05), integration=IntegrationParams(steps=400), seed=3,
                           members=2)
    scale = PhysicalScale(mm_per_site=6.0)
    lay = make_layout("icelandic-4x4", 16, scale)
    rec = tmp_path / "run.zarr"
    obs = EHGObserver(lay, fs=20.0, scale=scale)
    ds = simulate(cfg, observers=[obs, ZarrRecorder(rec, ("V",), 5)], chunk=128)
    store = xr.open_zarr(rec, consolidated=False).assign_attrs(config=ds.attrs["config"])
    off = potentials_from_recording(store, lay, fs=20.0, scale=scale, frames_per_chunk=7)
    live = ds["ehg_potential"].values
    assert live.shape == (2, 16, 40) and np.isfinite(live).all()
    np.testing.assert_array_equal(off["sample_step"].values, np.arange(1, 41) * 10)
    np.testing.assert_allclose(off["ehg_potential"].values, live, rtol=1e-12, atol=1e-14)
    assert json.loads(ds["ehg_potential"].attrs["ehg_layout"])["name"] == "icelandic-4x4"
    with pytest.raises(ParameterError, match="sampling rate"):
        potentials_from_recording(store, lay, fs=200.0, scale=scale)  # recording stride 5 > 1


def test_observer_holds_samples_only_not_frames():
    """Memory flat in the number of steps apart from the samples themselves: after a run the
    observer holds exactly n_electrodes x n_samples doubles per member (no recorded frames), and
    the lead field is one (L^2, n_electrodes) matrix."""
    from myometrium.engine import simulate
    from myometrium.params import IntegrationParams, SimulationConfig, TissueParams

    scale = PhysicalScale(mm_per_site=6.0)
    lay = make_layout("icelandic-4x4", 16, scale)
    for steps in (500, 2000):
        obs = EHGObserver(lay, fs=20.0, scale=scale)
        simulate(SimulationConfig(tissue=TissueParams(L=16), integration=IntegrationParams(steps=steps)),
                 observers=[obs])
        held = sum(c.nbytes for c in obs._chunks)
        assert held == 16 * (steps // 10) * 8
        assert obs._MT.shape == (256, 16)
