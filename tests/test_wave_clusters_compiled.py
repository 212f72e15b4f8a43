"""The compiled wave-cluster labeller against the scipy one (its independent second
implementation): random binary volumes around 3-D percolation on every small shape, both
adjacencies and every chunk split; several thresholds with the neighbour condition at once; the
fused running mean to the same bits; and the engine observer's Dataset with either labeller."""

from __future__ import annotations

import numpy as np
import pytest

from myometrium.analysis.wave_clusters import (
    CompiledClusterLabeller,
    StreamingClusterLabeller,
    ThresholdLabeller,
    WaveClusterObserver,
    _ema_weight,
    ema_amplitude,
    label_cluster_sizes,
    neighbour_condition,
)
from myometrium.errors import ParameterError

#: 1 x 1, 1 x L, L x 1, 2 x 2, L = 3 .. 17 and two oblong lattices
SHAPES = [(1, 1), (1, 6), (5, 1), (2, 2), *[(n, n) for n in range(3, 18)], (4, 9), (13, 6)]
#: around the 3-D site-percolation threshold (~0.31): from small clusters to ones that wrap
#: around the torus and live through every chunk
DENSITIES = (0.2, 0.31, 0.45)


def _stream(cls, b: np.ndarray, chunk: int, periodic: bool):
    """Everything a labeller reports: per push, the multiset of sizes it finalised and the number
    of open clusters; at the end, every (size, spans, first, last, giant) record, sorted; active
    points and frames."""
    lab = cls(b.shape[1:], periodic=periodic)
    pushes = []
    for t0 in range(0, b.shape[0], chunk):
        done = lab.push(b[t0 : t0 + chunk])
        pushes.append((sorted(done.tolist()), lab.n_open))
    pushes.append((sorted(lab.flush().tolist()), lab.n_open))
    spans, first, last = lab.all_extents()
    recs = sorted(zip(lab.all_sizes().tolist(), spans.tolist(), first.tolist(), last.tolist(),
                      lab.giant().tolist()))
    return pushes, recs, lab.active_points, lab.frames


@pytest.mark.parametrize("periodic", [True, False])
@pytest.mark.parametrize("shape", SHAPES, ids=lambda s: f"{s[0]}x{s[1]}")
def test_compiled_equals_scipy_on_random_volumes_and_every_chunk_split(shape, periodic):
    # exact integers: the same clusters finalised by the same pushes, with the same extents
    rng = np.random.default_rng(1000 * shape[0] + shape[1] + periodic)
    n_frames = 10
    for density in DENSITIES:
        b = rng.random((n_frames, *shape)) < density
        for chunk in range(1, n_frames + 1):
            ref = _stream(StreamingClusterLabeller, b, chunk, periodic)
            got = _stream(CompiledClusterLabeller, b, chunk, periodic)
            assert got == ref, (density, chunk)
            assert ref[2] == int(b.sum()) and ref[3] == n_frames


def test_random_volumes_exercise_spanning_and_wrapping():
    # the comparisons above are not vacuous: at density 0.45 on 9 x 9 clusters span the lattice and
    # merge across the periodic edges (fewer clusters with wrap-around than without)
    b = np.random.default_rng(7).random((10, 9, 9)) < 0.45
    _, recs_p, _, _ = _stream(CompiledClusterLabeller, b, 3, True)
    _, recs_o, _, _ = _stream(CompiledClusterLabeller, b, 3, False)
    assert any(r[1] for r in recs_p) and len(recs_p) < len(recs_o)


def test_open_clusters_survive_many_pushes_and_a_flush_then_restart():
    # one column of 7 frames pushed frame by frame stays open, then is finalised once; a push after
    # the flush starts new clusters (both labellers count frames on)
    for cls in (StreamingClusterLabeller, CompiledClusterLabeller):
        lab = cls((4, 4))
        one = np.zeros((1, 4, 4), dtype=bool)
        one[0, 2, 1] = True
        for _ in range(7):
            assert lab.push(one).size == 0
        assert lab.n_open == 1
        assert lab.flush().tolist() == [7]
        assert lab.push(one).size == 0 and lab.flush().tolist() == [1]
        assert lab.all_extents()[1].tolist() == [0, 7] and lab.all_extents()[2].tolist() == [6, 7]


def _records(r) -> list:
    return sorted(zip(r.all_sizes().tolist(), r.giant().tolist(), *[a.tolist() for a in r.all_extents()]))


@pytest.mark.parametrize("neighbours", [True, False])
def test_threshold_labeller_equals_scipy_per_threshold(neighbours):
    # several thresholds in one pass against one scipy labeller per threshold on
    # neighbour_condition(amp > th); NaN amplitudes (a diverged site) are never active
    rng = np.random.default_rng(11)
    shape = (12, 10)
    amp = rng.gamma(2.0, 0.02, size=(60, *shape))
    amp[rng.random(amp.shape) < 0.01] = np.nan
    ths = (0.03, 0.05, 0.07, 0.1)
    lab = ThresholdLabeller(shape, ths, neighbours=neighbours)
    refs = [StreamingClusterLabeller(shape) for _ in ths]
    for t0, t1 in ((0, 1), (1, 17), (17, 18), (18, 60)):
        lab.push_amplitude(amp[t0:t1])
        with np.errstate(invalid="ignore"):
            for th, ref in zip(ths, refs):
                above = amp[t0:t1] > th
                ref.push(neighbour_condition(above) if neighbours else above)
    lab.flush()
    for rec, ref in zip(lab.records, refs):
        ref.flush()
        assert _records(rec) == _records(ref)
        assert rec.active_points == ref.active_points and rec.frames == ref.frames == 60
    assert len(refs[0].all_sizes()) > 20  # the lowest threshold has many clusters


def test_fused_running_mean_is_ema_amplitude_to_the_bit():
    # push_field computes |V - m| and m += w (V - m) in the labeller; the mean it leaves and the
    # clusters it finds equal ema_amplitude's, exactly, across calls and with skipped frames
    rng = np.random.default_rng(12)
    V = 0.3 + rng.normal(0.0, 0.04, size=(90, 8, 8)).cumsum(axis=0) * 0.2
    w = _ema_weight(20.0, 0.1)
    skip = 25
    amp, m_ref = ema_amplitude(V, V[0], w)
    lab = ThresholdLabeller((8, 8), (0.02, 0.05))
    ref = ThresholdLabeller((8, 8), (0.02, 0.05))
    m = V[0].copy()
    lab.push_field(V[:40], m, w, skip=skip)
    lab.push_field(V[40:], m, w)
    ref.push_amplitude(amp[skip:])
    lab.flush()
    ref.flush()
    np.testing.assert_array_equal(m, m_ref)
    for a, b in zip(lab.records, ref.records):
        np.testing.assert_array_equal(a.all_sizes(), b.all_sizes())
        assert a.active_points == b.active_points > 0 and a.frames == b.frames == 90 - skip


def test_label_cluster_sizes_same_with_either_labeller():
    b = np.random.default_rng(13).random((30, 11, 11)) < 0.31
    ref = label_cluster_sizes(b, chunk=4, labeller="scipy")
    np.testing.assert_array_equal(label_cluster_sizes(b, chunk=7), ref)
    assert ref.sum() == b.sum()
    with pytest.raises(ParameterError):
        label_cluster_sizes(b, labeller="networkx")


@pytest.mark.parametrize("tau_mean", [20.0, None])
def test_observer_gives_the_same_dataset_with_either_labeller(tau_mean):
    from myometrium.engine import simulate
    from myometrium.params import (
        ControlParams,
        IntegrationParams,
        NoiseParams,
        SimulationConfig,
        TissueParams,
    )

    # a small noisy lattice near its boundary, two members, three thresholds; the two runs use
    # different engine chunks too, so the Dataset's layout must not depend on where chunks end
    cfg = SimulationConfig(tissue=TissueParams(L=10, D=1.0, nc=0.6), control=ControlParams(alpha=0.1),
                           noise=NoiseParams(sigma=0.05), integration=IntegrationParams(steps=2000, equilibration=400),
                           seed=3, members=2)
    ths = (0.03, 0.05, 0.1)
    start = None if tau_mean is not None else 600
    res = {}
    for labeller, chunk in (("compiled", 256), ("scipy", 300)):
        obs = WaveClusterObserver(ths, tau_mean=tau_mean, start=start, labeller=labeller)
        simulate(cfg, observers=[obs], chunk=chunk)
        res[labeller] = obs.result()
    assert res["compiled"].identical(res["scipy"])
    ds = res["compiled"]
    assert int(ds.wave_n_clusters.min()) > 20 and 0 < int(ds.wave_cluster_giant.sum())  # not vacuous
    with pytest.raises(ParameterError):
        WaveClusterObserver(ths, labeller="ndimage")


def test_bad_frames_are_refused():
    lab = ThresholdLabeller((4, 5), (0.1,))
    with pytest.raises(ParameterError):
        lab.push_amplitude(np.zeros((3, 5, 4)))
    with pytest.raises(ParameterError):
        lab.push_field(np.zeros((3, 4, 5)), np.zeros((4, 5), dtype=np.float32), 0.1)
    with pytest.raises(ParameterError):
        CompiledClusterLabeller((4, 5)).push(np.zeros((4, 5), dtype=bool))
    with pytest.raises(ParameterError):
        ThresholdLabeller((4, 5), ())
    with pytest.raises(ParameterError):
        ThresholdLabeller((0, 5), (0.1,))
