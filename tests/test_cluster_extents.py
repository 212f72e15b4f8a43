"""Cluster extents of the streaming labeller (spanning the periodic lattice, first and last frame)
against an independent networkx reference, and the giant-cluster flag on hand-made volumes."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest

from myometrium.analysis.wave_clusters import CompiledClusterLabeller, StreamingClusterLabeller


def _reference(b: np.ndarray) -> list[tuple[int, bool, int, int]]:
    """(size, spans, first, last) of every component of the periodic (t, y, x) grid graph, sorted."""
    _, Ly, Lx = b.shape
    g = nx.Graph()
    act = set(map(tuple, np.argwhere(b).tolist()))
    g.add_nodes_from(act)
    for t, y, x in act:
        for nb in ((t + 1, y, x), (t, (y + 1) % Ly, x), (t, y, (x + 1) % Lx)):
            if nb in act and nb != (t, y, x):
                g.add_edge((t, y, x), nb)
    out = []
    for c in nx.connected_components(g):
        ts = [p[0] for p in c]
        spans = len({p[1] for p in c}) == Ly or len({p[2] for p in c}) == Lx
        out.append((len(c), spans, min(ts), max(ts)))
    return sorted(out)


def _streamed(b: np.ndarray, chunk: int, cls=StreamingClusterLabeller):
    lab = cls(b.shape[1:])
    for t0 in range(0, b.shape[0], chunk):
        lab.push(b[t0 : t0 + chunk])
    lab.flush()
    spans, t0, t1 = lab.all_extents()
    return sorted(zip(lab.all_sizes().tolist(), spans.tolist(), t0.tolist(), t1.tolist())), lab


@pytest.mark.parametrize("cls", [CompiledClusterLabeller, StreamingClusterLabeller])
@pytest.mark.parametrize("seed,density", [(0, 0.2), (1, 0.3), (2, 0.4)])
@pytest.mark.parametrize("chunk", [1, 4, 50])
def test_extents_match_networkx(seed, density, chunk, cls):
    # densities around 3-D site percolation (~0.31): clusters from single points to ones that wrap
    # around the torus and cross many chunks; every (size, spans, first, last) tuple must agree
    b = np.random.default_rng(seed).random((19, 7, 9)) < density
    got, lab = _streamed(b, chunk, cls)
    ref = _reference(b)
    assert got == ref
    assert not all(r[1] for r in ref)
    if density >= 0.3:  # above percolation some cluster spans: both kinds are exercised
        assert any(r[1] for r in ref)
    giant = lab.giant()
    spans, t0, t1 = lab.all_extents()
    np.testing.assert_array_equal(giant, spans | ((t0 == 0) & (t1 == b.shape[0] - 1)))


def test_hand_made_spanning_and_whole_window():
    b = np.zeros((12, 8, 10), dtype=bool)
    b[3, 2, :] = True  # a row across all 10 columns at one step: spans (wraps around in x)
    b[5, :, 4] = True  # a column over all 8 rows: spans in y
    b[8:11, 0, 1:6] = True  # 5 of 10 columns, 3 steps: an avalanche
    b[7, 1:5, 8] = True  # 4 of 8 rows: an avalanche
    b[:, 5, 7] = True  # one site active over the whole window: not spanning, lasts the window
    b[0:11, 6, 1] = True  # active from the first frame but ends before the last: an avalanche
    got, lab = _streamed(b, 5, CompiledClusterLabeller)
    assert got == _reference(b)
    assert got == _streamed(b, 5)[0]
    by_size = {s: (g, sp) for s, g, sp in zip(lab.all_sizes(), lab.giant(), lab.all_extents()[0])}
    assert by_size == {10: (True, True), 8: (True, True), 15: (False, False), 4: (False, False),
                       12: (True, False), 11: (False, False)}


def test_observer_giant_flags_match_reference_on_a_run():
    # the engine observer's (size, giant) pairs, streamed through engine chunks of 256 steps, equal
    # the networkx reference on the offline activity volume of the same recorded run; both gains
    # are below this tissue's alpha_c, so the lattice still oscillates: 4-5 giant clusters of
    # thousands of site-steps beside 70-270 small avalanches
    from myometrium.analysis.wave_clusters import WaveClusterObserver, activity_volume
    from myometrium.engine import simulate
    from myometrium.observers import MemoryRecorder
    from myometrium.params import ControlParams, IntegrationParams, NoiseParams, SimulationConfig, TissueParams

    for alpha in (0.0, 0.1):
        cfg = SimulationConfig(tissue=TissueParams(L=10, D=1.0, nc=0.6), control=ControlParams(alpha=alpha),
                               noise=NoiseParams(sigma=0.05),
                               integration=IntegrationParams(steps=900, equilibration=300), seed=3)
        obs = WaveClusterObserver((0.05,), tau_mean=20.0)
        ds = simulate(cfg, observers=[obs, MemoryRecorder(("V",), stride=1)], chunk=256)
        n = int(ds.wave_n_clusters.values[0, 0])
        got = sorted(zip(ds.wave_cluster_size.values[0, 0, :n].tolist(),
                         ds.wave_cluster_giant.values[0, 0, :n].tolist()))
        b = activity_volume(ds.rec_V.values[0], 0.05, dt=0.1, tau_mean=20.0, start=300)
        ref = sorted((s, bool(sp or (t0 == 0 and t1 == b.shape[0] - 1))) for s, sp, t0, t1 in _reference(b))
        assert got == ref
        assert 0 < sum(g for _, g in got) < n - 5  # both populations are there
