"""Movies (plotting/animate.py, cli/animate.py) and the running statistics behind their inset
(live.py)."""

from __future__ import annotations

import tracemalloc

import imageio.v2 as iio
import matplotlib
import numpy as np
import pandas as pd
import pytest

from myometrium.cli import main
from myometrium.engine import simulate
from myometrium.live import FrameStream, RunningStats
from myometrium.observers import ZarrRecorder
from myometrium.params import (
    BurnInRamp,
    ControlParams,
    IntegrationParams,
    SimulationConfig,
    TissueParams,
)
from myometrium.plotting.animate import (
    Movie,
    controlled_edges,
    default_limits,
    movie_from_run,
    movie_from_zarr,
)


def test_running_stats_match_pandas_ewm():
    """The exponentially weighted variance against pandas' ewm(adjust=False).var(bias=True) on a
    random stream, site by site (same weight a = 1 - exp(-dt / t_window))."""
    rng = np.random.default_rng(3)
    frames = rng.normal(size=(300, 3, 3)) + np.linspace(0, 2, 300)[:, None, None]
    mu = rng.normal(size=(300, 3, 3))
    st = RunningStats(L=3, t_window=7.0, p_th=1.0)
    for V, m in zip(frames, mu):
        st.push(V, m, dt_frame=0.5)
    a = 1 - np.exp(-0.5 / 7.0)
    ref = pd.DataFrame(frames.reshape(300, 9)).ewm(alpha=a, adjust=False).var(bias=True).to_numpy()[-1]
    # West's recurrence and pandas' sums differ by round-off only (values O(1), 300 terms)
    np.testing.assert_allclose(st.power.ravel(), ref, rtol=1e-10, atol=1e-12)
    assert st.f_o == pytest.approx(float((ref > 1.0).mean()))
    mu_ref = pd.Series((mu**2).mean(axis=(1, 2))).ewm(alpha=a, adjust=False).mean().iloc[-1]
    assert st.mu_bar == pytest.approx(mu_ref, rel=1e-12)


def test_running_stats_rejects_bad_window():
    from myometrium.errors import ParameterError

    with pytest.raises(ParameterError, match="t_window"):
        RunningStats(4, t_window=0.0)


def test_controlled_edges_hand_made():
    """One controlled site: its four sides. A full row on the periodic lattice: two horizontal
    lines of L edges each, no vertical edge (the wrap joins the row's ends)."""
    c = np.zeros((4, 4), bool)
    c[1, 2] = True
    segs = {tuple(map(tuple, s)) for s in controlled_edges(c)}
    assert segs == {
        ((1.5, 0.5), (1.5, 1.5)), ((2.5, 0.5), (2.5, 1.5)),  # left, right
        ((1.5, 0.5), (2.5, 0.5)), ((1.5, 1.5), (2.5, 1.5)),  # top, bottom
    }
    c = np.zeros((5, 5), bool)
    c[2] = True
    s = controlled_edges(c)
    assert len(s) == 10
    assert np.all(s[:, 0, 1] == s[:, 1, 1])  # all horizontal
    assert sorted(set(s[:, 0, 1])) == [1.5, 2.5]


def test_movie_pixels_are_the_colour_map_of_the_field(tmp_path):
    """At the centre of each site the frame's pixel is the colour map of V on the fixed scale."""
    L = 6
    mv = Movie(tmp_path / "x.gif", L, fields=("V",), t_end=10.0)
    V = np.linspace(-0.2, 1.2, L * L).reshape(L, L)
    img = mv.render(1.0, {"V": V}, 0.5, 0.25)
    lo, hi = default_limits("V")
    cmap = matplotlib.colormaps["viridis"]
    ax = mv.images[0].axes
    H = img.shape[0]
    for (y, x) in [(0, 0), (2, 3), (5, 5), (4, 1)]:
        px, py = ax.transData.transform((x, y))
        got = img[int(H - py), int(px)].astype(int)
        want = np.round(np.asarray(cmap((V[y, x] - lo) / (hi - lo))[:3]) * 255).astype(int)
        assert np.abs(got - want).max() <= 1, (y, x, got, want)
    mv.abort()
    assert not list(tmp_path.iterdir())


def _cfg(**kw):
    return SimulationConfig(
        tissue=TissueParams(L=12, nc=0.5), control=ControlParams(alpha=0.3),
        integration=IntegrationParams(steps=kw.pop("steps", 200)), seed=5, **kw)


def test_fresh_run_and_recording_give_the_same_movie(tmp_path):
    """A movie of a run streamed as it goes equals the movie of the same run's Zarr recording
    (same frames, same f_o), and its frames are steps stride, 2 stride, ..."""
    cfg = _cfg(schedule=BurnInRamp(alpha_start=0.5, alpha_stop=0.0, t_burn=5.0, t_ramp=5.0))
    res = movie_from_run(cfg, tmp_path / "a.gif", fields=("V", "mu"), stride=20, outline=True, t_window=5.0)
    assert res["frames"] == 10
    simulate(cfg, observers=[ZarrRecorder(tmp_path / "r.zarr", ("V", "mu"), 20)])
    # the CLI adds the run's attributes to a recording; the same here
    import json

    import zarr

    g = zarr.open_group(str(tmp_path / "r.zarr"), mode="r+")
    g.attrs.update({"config": json.dumps(cfg.to_dict()), "schedules": json.dumps([cfg.alpha_schedule.to_dict()])})
    res2 = movie_from_zarr(tmp_path / "r.zarr", tmp_path / "b.gif", fields=("V", "mu"), outline=True,
                           t_window=5.0, block=3)
    assert res2["frames"] == 10 and res2["f_o_last"] == res["f_o_last"]
    a = [np.asarray(f) for f in iio.get_reader(tmp_path / "a.gif")]
    b = [np.asarray(f) for f in iio.get_reader(tmp_path / "b.gif")]
    assert len(a) == len(b) == 10
    for fa, fb in zip(a, b):
        np.testing.assert_array_equal(fa, fb)
    assert not np.array_equal(a[0], a[-1])  # the lattice (and the time) moved


def test_frame_stream_sees_every_stride():
    seen = []
    cfg = _cfg(steps=100)
    simulate(cfg, observers=[FrameStream(lambda k, fr: seen.append((k, fr["V"].copy())), ("V",), 25)])
    assert [k for k, _ in seen] == [25, 50, 75, 100]
    ds = simulate(cfg)
    np.testing.assert_array_equal(seen[-1][1], ds.V.values[0])  # the last frame is the final state


def test_mp4_written(tmp_path):
    res = movie_from_run(_cfg(steps=60), tmp_path / "m.mp4", stride=20, fps=10)
    r = iio.get_reader(tmp_path / "m.mp4")
    assert res["frames"] == 3 and r.count_frames() == 3
    assert r.get_meta_data()["size"] == (512, 640)


def test_memory_flat_in_run_length(tmp_path):
    """Peak traced memory of a streamed movie does not move when the run is 5x longer: nothing
    holds the frames. A warm-up movie first takes the one-time allocations (imports, compiled
    kernels, font caches: ~90 MB in a fresh process) out of the comparison; after it the peak
    varies by ~0.3 MB from run to run whatever the length. At L = 64 a recorded V frame is 32 kB,
    so holding the 64 extra frames of the longer run (16 -> 80) would add 2.1 MB, and holding the
    rendered frames far more: the bound, 1 MB, fails either."""
    cfg = lambda steps: SimulationConfig(  # noqa: E731
        tissue=TissueParams(L=64, nc=0.5), control=ControlParams(alpha=0.3),
        integration=IntegrationParams(steps=steps), seed=5)
    movie_from_run(cfg(80), tmp_path / "warm.gif", stride=40)
    peaks = []
    for steps in (640, 3200):
        tracemalloc.start()
        movie_from_run(cfg(steps), tmp_path / f"m{steps}.gif", stride=40)
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
    assert peaks[1] - peaks[0] < 1_000_000, peaks


@pytest.mark.parametrize("argv, what", [
    (["--L", "8", "--out", "m.avi"], "--out must be a path ending in .mp4 or .gif"),
    (["--out", "m.gif", "--from", "nowhere.zarr"], "--from must be an existing Zarr recording"),
    (["--L", "8", "--out", "m.gif", "--fields", "g"], "--fields must be 'V' or 'V,mu'"),
    (["--L", "8", "--out", "m.gif", "--vlim", "1:0"], "--vlim must be 'LOW:HIGH' with LOW < HIGH"),
    (["--L", "8", "--out", "m.gif", "--stride", "500", "--steps", "100"], "--stride must be an integer in [1, steps = 100]"),
    (["--L", "8", "--out", "sub/m.gif", "--window", "0"], "t_window must be a finite number > 0"),
])
def test_cli_bad_options_exit_2_and_write_nothing(tmp_path, monkeypatch, capsys, argv, what):
    monkeypatch.chdir(tmp_path)
    assert main(["animate", *argv]) == 2
    err = capsys.readouterr().err
    assert what in err and len(err.strip().splitlines()) == 1
    assert not list(tmp_path.iterdir())


def test_cli_from_recording(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", "--L", "8", "--steps", "60", "--record", "V", "--record-stride", "10",
                 "--record-out", "t.zarr", "--json"]) == 0
    capsys.readouterr()
    assert main(["animate", "--from", "t.zarr", "--out", "m.gif", "--every", "2", "--outline", "--json"]) == 0
    assert '"frames": 3' in capsys.readouterr().out
    assert len(list(iio.get_reader(tmp_path / "m.gif"))) == 3
    assert main(["animate", "--from", "t.zarr", "--L", "8", "--out", "n.gif"]) == 2
    assert not (tmp_path / "n.gif").exists()
