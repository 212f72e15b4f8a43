"""S_max on the torus, its diameter and lambda_2, against networkx and hand-checked values."""

from __future__ import annotations

import math

import networkx as nx
import numpy as np
import pytest
from scipy import stats

from myometrium.analysis.cluster_graph import (
    algebraic_connectivity,
    cluster_stats,
    graph_diameter,
    largest_cluster,
    oscillator_mask,
    periodic_label,
    regression_stats,
)


def _nx_torus(mask: np.ndarray) -> nx.Graph:
    """Induced subgraph of the periodic 4-neighbour grid on the sites of ``mask`` (reference)."""
    L = mask.shape[0]
    G = nx.grid_2d_graph(L, L, periodic=True)
    return G.subgraph([(int(y), int(x)) for y, x in zip(*np.nonzero(mask))]).copy()


def _mask(L, sites):
    m = np.zeros((L, L), dtype=bool)
    for y, x in sites:
        m[y, x] = True
    return m


# ----------------------------------------------------------------------------- hand-checked


def test_wrapping_strip_is_one_cluster():
    # (0,3),(0,4),(0,0) touch across the right edge: one path of 3 sites, not two clusters
    m = _mask(5, [(0, 3), (0, 4), (0, 0), (3, 1)])
    lab, n = periodic_label(m)
    assert n == 2
    assert lab[0, 3] == lab[0, 4] == lab[0, 0] != lab[3, 1]
    s = largest_cluster(m)
    assert s.sum() == 3
    assert graph_diameter(s) == 2.0  # path P3: diameter 2
    assert algebraic_connectivity(s) == pytest.approx(1.0, abs=1e-12)  # P3 spectrum {0, 1, 3}


def test_vertical_wrap_and_corners():
    # the four corners of a 4x4 torus are mutually adjacent in a 4-cycle via both wraps
    m = _mask(4, [(0, 0), (0, 3), (3, 0), (3, 3)])
    _, n = periodic_label(m)
    assert n == 1
    assert graph_diameter(m) == 2.0  # C4: diameter 2
    assert algebraic_connectivity(m) == pytest.approx(2.0, abs=1e-12)  # C4: 2 - 2 cos(pi/2) = 2


def test_full_row_is_a_cycle():
    # a whole row of the L=5 torus is the cycle C5 (diameter 2, lambda_2 = 2 - 2 cos(2 pi / 5)),
    # whereas without the wrap it would be the path P5 (diameter 4)
    m = _mask(5, [(2, x) for x in range(5)])
    assert graph_diameter(m) == 2.0
    assert algebraic_connectivity(m) == pytest.approx(2 - 2 * math.cos(2 * math.pi / 5), abs=1e-12)


def test_single_site_and_empty():
    m = _mask(6, [(2, 2)])
    assert graph_diameter(m) == 0.0
    assert algebraic_connectivity(m) == 0.0
    e = np.zeros((6, 6), dtype=bool)
    assert periodic_label(e)[1] == 0
    assert math.isnan(graph_diameter(e))
    assert not largest_cluster(e).any()


def test_disconnected_set_has_zero_lambda2_and_infinite_diameter():
    m = _mask(6, [(0, 0), (3, 3)])
    assert algebraic_connectivity(m) == pytest.approx(0.0, abs=1e-12)
    assert graph_diameter(m) == math.inf


def test_L2_torus_is_a_simple_4_cycle():
    # L = 2: each site's left and right wrap neighbours coincide; the graph stays simple (C4)
    m = np.ones((2, 2), dtype=bool)
    G = _nx_torus(m)
    assert G.number_of_edges() == 4
    assert graph_diameter(m) == 2.0
    assert algebraic_connectivity(m) == pytest.approx(2.0, abs=1e-12)


def test_oscillator_mask():
    ctrl = np.array([[1, 0], [0, 0]], dtype=bool)
    n_p = np.array([[1, 1], [2, 1]])
    assert oscillator_mask(ctrl, n_p).tolist() == [[False, True], [False, True]]


# ----------------------------------------------------------------------------- vs networkx


@pytest.mark.parametrize("seed", range(6))
def test_against_networkx_on_random_masks(seed):
    rng = np.random.default_rng(seed)
    L = int(rng.integers(3, 11))
    m = rng.random((L, L)) < rng.uniform(0.3, 0.7)
    G = _nx_torus(m)
    lab, n = periodic_label(m)
    comps = list(nx.connected_components(G))
    assert n == len(comps)
    ours = {frozenset(zip(*np.nonzero(lab == k))) for k in range(1, n + 1)}
    ref = {frozenset((int(y), int(x)) for y, x in c) for c in comps}
    assert {frozenset((int(y), int(x)) for y, x in c) for c in ours} == ref
    s = largest_cluster(m)
    if not s.any():
        return
    assert s.sum() == max(len(c) for c in comps)
    H = _nx_torus(s)
    assert graph_diameter(s) == nx.diameter(H)
    ref_l2 = 0.0 if H.number_of_nodes() == 1 else float(np.sort(nx.laplacian_spectrum(H))[1])
    # both are dense symmetric eigensolvers on the same small Laplacian: agree to round-off
    assert algebraic_connectivity(s) == pytest.approx(ref_l2, abs=1e-9)


def test_cluster_stats_on_a_realisation():
    from myometrium.params import TissueParams
    from myometrium.tissue import member_rng, realise_tissue

    t = realise_tissue(TissueParams(L=16, nc=0.2), member_rng(3, 0))
    st = cluster_stats(t.controlled, t.n_p)
    u = oscillator_mask(t.controlled, t.n_p)
    H = _nx_torus(u)
    big = max(nx.connected_components(H), key=len)
    assert st["size"] == len(big)
    assert st["diameter"] == nx.diameter(H.subgraph(big))
    assert st["u_fraction"] == pytest.approx(u.mean())


# ----------------------------------------------------------------------------- regression


def test_regression_stats_against_references():
    rng = np.random.default_rng(0)
    x = rng.normal(size=30)
    y = 0.7 * x + 0.2 + rng.normal(scale=0.3, size=30)
    r = regression_stats(x, y)
    slope, intercept = np.polyfit(x, y, 1)
    assert r["slope"] == pytest.approx(slope, rel=1e-10)
    assert r["intercept"] == pytest.approx(intercept, rel=1e-10)
    assert r["r2"] == pytest.approx(np.corrcoef(x, y)[0, 1] ** 2, rel=1e-10)
    # Spearman = Pearson correlation of the ranks (no ties in continuous data)
    rho = np.corrcoef(stats.rankdata(x), stats.rankdata(y))[0, 1]
    assert r["spearman_rho"] == pytest.approx(rho, rel=1e-10)
    assert math.isnan(regression_stats([1, 1, 1], [1, 2, 3])["slope"])
