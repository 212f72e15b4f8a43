"""Wave clusters (Sec. 3.1): streaming labelling against whole-volume references, hand-made volumes,
the neighbour condition, the running-mean amplitude, and the engine observer against the offline path."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest
from scipy import ndimage

from myometrium.analysis.wave_clusters import (
    STRUCTURE,
    CompiledClusterLabeller,
    StreamingClusterLabeller,
    WaveClusterObserver,
    activity_volume,
    cluster_sizes_from,
    ema_amplitude,
    label_cluster_sizes,
    neighbour_condition,
    wave_cluster_sizes,
)
from myometrium.errors import ParameterError


def _reference_networkx(b: np.ndarray) -> np.ndarray:
    """Independent reference: components of the active nodes of the periodic (t, y, x) grid graph."""
    _, Ly, Lx = b.shape
    g = nx.Graph()
    act = set(map(tuple, np.argwhere(b)))
    g.add_nodes_from(act)
    for t, y, x in act:
        for nb in ((t + 1, y, x), (t, (y + 1) % Ly, x), (t, y, (x + 1) % Lx)):
            if nb in act and nb != (t, y, x):
                g.add_edge((t, y, x), nb)
    return np.sort([len(c) for c in nx.connected_components(g)])[::-1]


def _reference_label_then_merge(b: np.ndarray) -> np.ndarray:
    """scipy.ndimage.label on the whole volume, then wrap-around labels merged with networkx."""
    lab, k = ndimage.label(b, structure=STRUCTURE)
    sizes = np.bincount(lab.ravel(), minlength=k + 1)
    g = nx.Graph()
    g.add_nodes_from(range(1, k + 1))
    for lo, hi in ((lab[:, 0, :], lab[:, -1, :]), (lab[:, :, 0], lab[:, :, -1])):
        both = (lo > 0) & (hi > 0)
        g.add_edges_from(zip(lo[both].tolist(), hi[both].tolist()))
    return np.sort([int(sizes[list(c)].sum()) for c in nx.connected_components(g)])[::-1]


@pytest.mark.parametrize("labeller", ["compiled", "scipy"])
@pytest.mark.parametrize("seed,density", [(0, 0.25), (1, 0.32), (2, 0.45)])
@pytest.mark.parametrize("chunk", [1, 3, 7, None])
def test_streaming_matches_whole_volume_references(seed, density, chunk, labeller):
    # densities straddle the 3-D site-percolation threshold (~0.31), so clusters span many chunks
    # and wrap around; the size multisets must agree exactly (integers, no tolerance)
    rng = np.random.default_rng(seed)
    b = rng.random((23, 9, 11)) < density
    ref = _reference_label_then_merge(b)
    np.testing.assert_array_equal(ref, _reference_networkx(b))
    got = label_cluster_sizes(b, chunk=chunk, labeller=labeller)
    np.testing.assert_array_equal(got, ref)
    assert got.sum() == b.sum()


@pytest.mark.parametrize("labeller", ["compiled", "scipy"])
def test_non_periodic_matches_ndimage_label(labeller):
    rng = np.random.default_rng(5)
    b = rng.random((30, 8, 8)) < 0.3
    lab, _ = ndimage.label(b, structure=STRUCTURE)
    ref = np.sort(np.bincount(lab.ravel())[1:])[::-1]
    np.testing.assert_array_equal(label_cluster_sizes(b, chunk=4, periodic=False, labeller=labeller), ref)


def test_hand_made_clusters_across_chunks_and_periodic_edge():
    b = np.zeros((10, 6, 6), dtype=bool)
    b[2:8, 1, 1] = True  # A: a time column of 6 points, cut by every chunk size below
    b[5, 2, 0] = True  # B: a row crossing the periodic x edge: x = 4, 5 | 0 -> one cluster of 3
    b[5, 2, 4:6] = True
    b[0, 0, 3] = True  # C and D: same site at t=0 and t=9 are NOT adjacent (no wrap in time)
    b[9, 0, 3] = True
    b[9, 5, 3] = True  # D joins the site at y=0 through the periodic y edge -> size 2
    # E: a V shape in time: two arms at t=6,7 (x=2 and x=4) joined at t=5 only -> 2 + 2 + 3 = 7
    b[6:8, 4, 2] = True
    b[6:8, 4, 4] = True
    b[5, 4, 2:5] = True
    expected = sorted([6, 3, 1, 2, 7], reverse=True)
    for chunk in (1, 2, 4, 6, None):
        for labeller in ("compiled", "scipy"):
            lab_sizes = label_cluster_sizes(b, chunk=chunk, labeller=labeller)
            np.testing.assert_array_equal(lab_sizes, expected)


@pytest.mark.parametrize("cls", [CompiledClusterLabeller, StreamingClusterLabeller])
def test_two_open_clusters_merged_later_and_finalised_once(cls):
    # two columns open at the end of chunk 1 that join in chunk 2: one cluster, reported once
    lab = cls((5, 5))
    c1 = np.zeros((3, 5, 5), dtype=bool)
    c1[:, 1, 1] = c1[:, 1, 3] = True
    assert lab.push(c1).size == 0 and lab.n_open == 2
    c2 = np.zeros((2, 5, 5), dtype=bool)
    c2[0, 1, 1:4] = True
    assert lab.push(c2).tolist() == [9]  # 3 + 3 + 3 points; not on the last slice -> final now
    assert lab.n_open == 0
    c3 = np.zeros((1, 5, 5), dtype=bool)
    c3[0, 4, 4] = True
    assert lab.push(c3).size == 0
    assert lab.flush().tolist() == [1]
    assert sorted(lab.all_sizes().tolist()) == [1, 9] and lab.active_points == 10


def test_neighbour_condition_against_loop_and_isolated_sites():
    rng = np.random.default_rng(3)
    a = rng.random((4, 7, 6)) < 0.7
    ref = np.zeros_like(a)
    T, Ly, Lx = a.shape
    for t in range(T):
        for y in range(Ly):
            for x in range(Lx):
                ref[t, y, x] = a[t, y, x] and a[t, (y + 1) % Ly, x] and a[t, (y - 1) % Ly, x] \
                    and a[t, y, (x + 1) % Lx] and a[t, y, (x - 1) % Lx]
    np.testing.assert_array_equal(neighbour_condition(a), ref)
    # an isolated active site and a plus sign: the isolated one disappears, the plus keeps its centre
    a = np.zeros((8, 8), dtype=bool)
    a[1, 1] = True
    a[5, 5] = a[4, 5] = a[6, 5] = a[5, 4] = a[5, 6] = True
    b = neighbour_condition(a)
    assert b.sum() == 1 and b[5, 5]
    # a 3x3 block at the periodic corner keeps only its centre (0, 0)
    a = np.zeros((8, 8), dtype=bool)
    a[np.ix_([7, 0, 1], [7, 0, 1])] = True
    assert np.argwhere(neighbour_condition(a)).tolist() == [[0, 0]]


def test_ema_amplitude_against_loop_and_chunking():
    rng = np.random.default_rng(4)
    V = rng.normal(size=(50, 3, 3))
    w = 0.07
    m = V[0].copy()
    ref = np.empty_like(V)
    for k in range(V.shape[0]):
        ref[k] = np.abs(V[k] - m)
        m = m + w * (V[k] - m)
    amp, _ = ema_amplitude(V, V[0], w)
    np.testing.assert_allclose(amp, ref, rtol=0, atol=1e-12)  # rounding of a 50-step recursion
    a1, m1 = ema_amplitude(V[:17], V[0], w)
    a2, m2 = ema_amplitude(V[17:], m1, w)
    np.testing.assert_allclose(np.concatenate([a1, a2]), ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(m2, m, rtol=0, atol=1e-12)


def test_activity_volume_sizes_of_synthetic_pulses():
    # flat V = 0.2 with two square pulses of height 0.5: a 4x4 block for 5 frames and a single site.
    # With the 4-neighbour condition the block keeps its 2x2 interior (4 sites x 5 frames = 20),
    # the single site disappears.
    V = np.full((40, 10, 10), 0.2)
    V[20:25, 2:6, 2:6] += 0.5
    V[30, 8, 8] += 0.5
    s = wave_cluster_sizes(V, 0.1, dt=0.1, tau_mean=200.0, start=10)
    assert s.tolist() == [20]
    s0 = wave_cluster_sizes(V, 0.1, dt=0.1, tau_mean=200.0, start=10, neighbours=False)
    assert s0.tolist() == [80, 1]
    sb = wave_cluster_sizes(V, 0.1, tau_mean=None, start=10, chunk=3)
    assert sb.tolist() == [20]
    with pytest.raises(ParameterError):
        activity_volume(V, 0.1, tau_mean=None, start=0)
    with pytest.raises(ParameterError):
        activity_volume(V, -1.0)


def test_observer_matches_offline_on_recorded_run():
    from myometrium.engine import simulate
    from myometrium.observers import MemoryRecorder
    from myometrium.params import (
        ControlParams,
        IntegrationParams,
        NoiseParams,
        SimulationConfig,
        TissueParams,
    )

    # L=10 near the noisy boundary, 1200 steps; chunk=256 forces clusters across engine chunks.
    cfg = SimulationConfig(
        tissue=TissueParams(L=10, D=1.0, nc=0.6), control=ControlParams(alpha=0.1),
        noise=NoiseParams(sigma=0.05), integration=IntegrationParams(steps=1200, equilibration=400),
        seed=3, members=2,
    )
    ths = (0.05, 0.1)
    obs = WaveClusterObserver(ths, tau_mean=20.0)
    rec = MemoryRecorder(("V",), stride=1)
    ds = simulate(cfg, observers=[obs, rec], chunk=256)
    assert ds.wave_cluster_size.dims == ("member", "activity_threshold", "wave_cluster")
    for b in range(2):
        V = ds.rec_V.values[b]  # frames after steps 1..1200; counted frames: steps > 400
        for th in ths:
            off = wave_cluster_sizes(V, th, dt=0.1, tau_mean=20.0, start=400)
            got = cluster_sizes_from(ds, threshold=th, member=b)
            np.testing.assert_array_equal(got, off)
            assert int(ds.wave_active_points.sel(member=b, activity_threshold=th)) == off.sum()
        assert int(ds.wave_window_frames[b]) == 800
    # a real run must produce clusters at the lower threshold, otherwise the comparison is vacuous
    assert cluster_sizes_from(ds, threshold=0.05).size > 5


def test_cli_clusters_and_effort_map_match_direct_runs(capsys):
    import json

    from myometrium.analysis.tails import fit_power_law_tail
    from myometrium.cli import main
    from myometrium.engine import simulate
    from myometrium.params import (
        ControlParams,
        IntegrationParams,
        NoiseParams,
        SimulationConfig,
        TissueParams,
    )

    # clusters: the JSON must describe the same run as a direct simulate + observer (steps/5 warm-up)
    assert main(["clusters", "--nc", "0.5", "--alpha", "0.1", "--sigma", "0.05", "--steps", "1500", "--L", "8",
                 "--threshold", "0.05", "--tau-mean", "20", "--seed", "4", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    cfg = SimulationConfig(tissue=TissueParams(L=8, nc=0.5), control=ControlParams(alpha=0.1),
                           noise=NoiseParams(sigma=0.05), integration=IntegrationParams(steps=1500, equilibration=300),
                           seed=4)
    ds = simulate(cfg, observers=[WaveClusterObserver(0.05, tau_mean=20.0)])
    s = cluster_sizes_from(ds)
    assert s.size > 5 and out["n_clusters"] == s.size
    assert out["sizes_summary"]["max"] == s.max() and out["sizes_summary"]["total_active"] == s.sum()
    f = fit_power_law_tail(s, giant=ds["wave_cluster_giant"].values[0, 0, : s.size])
    assert out["tail"]["n_giant"] == f.n_giant and out["tail"]["xmax"] == f.xmax
    assert out["tail"]["xmin"] == f.xmin and out["tail"]["alpha"] == pytest.approx(f.alpha, rel=1e-12)
    assert set(out["tail"]) >= {"alpha", "xmin", "vs_lognormal", "vs_exponential"}

    # effort-map: mu_bar of each grid point is the engine's Eq. (6) for member 0 of that config
    assert main(["effort-map", "--L", "8", "--nc-grid", "0.5,1.0", "--alpha-grid", "0.1", "--steps", "400",
                 "--seed", "2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for i, nc in enumerate((0.5, 1.0)):
        c = SimulationConfig(tissue=TissueParams(L=8, nc=nc), control=ControlParams(alpha=0.1),
                             noise=NoiseParams(sigma=0.05), integration=IntegrationParams(steps=400, equilibration=200),
                             seed=2)
        assert out["mu_bar"][i][0] == pytest.approx(float(simulate(c)["mu_bar"][0]), rel=1e-12)
    assert main(["clusters", "--nc", "1.3", "--json"]) == 2
    assert main(["effort-map", "--alpha-grid", "0.5:0.1:0.1", "--json"]) == 2
