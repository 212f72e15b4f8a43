"""The largest uncontrolled cluster S_max on the torus and its graph descriptors (SI A2).

U = {i : i not in C, n_p,i = 1} are the uncontrolled sites carrying one passive cell (an isolated
n_p = 1 unit oscillates). S_max is U's largest 4-connected component on the L x L torus. Its graph
diameter (longest shortest path inside S_max) and the algebraic connectivity lambda_2 of its induced
subgraph (second-smallest eigenvalue of the combinatorial -- "Neumann" -- graph Laplacian) are the
geometric predictors of alpha_c in Fig. A4.

Labelling uses :func:`scipy.ndimage.label` and then merges labels that touch across the periodic
edges (union-find); the graph quantities use :mod:`scipy.sparse.csgraph` and a dense eigensolver,
and the tests check both against networkx.

References
----------
Ferro, Somazzi & Sornette, SI A2, "Largest cluster dominance at low n_c" and Fig. A4.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..errors import ParameterError

__all__ = [
    "algebraic_connectivity",
    "cluster_stats",
    "graph_diameter",
    "largest_cluster",
    "oscillator_mask",
    "periodic_label",
    "regression_stats",
    "torus_adjacency",
]


def _check_mask(mask) -> np.ndarray:
    m = np.asarray(mask)
    if m.ndim != 2 or m.shape[0] != m.shape[1]:
        raise ParameterError("mask", "a square (L, L) array", m.shape)
    return m.astype(bool)


def oscillator_mask(controlled: np.ndarray, n_p: np.ndarray) -> np.ndarray:
    """U = uncontrolled sites with exactly one passive cell (bool (L, L))."""
    c = _check_mask(controlled)
    n_p = np.asarray(n_p)
    if n_p.shape != c.shape:
        raise ParameterError("n_p", f"of shape {c.shape}", n_p.shape)
    return (~c) & (n_p == 1)


def periodic_label(mask: np.ndarray) -> tuple[np.ndarray, int]:
    """4-connected components of ``mask`` on the torus.

    Returns ``(labels, n)``: labels 1..n numbered in raster order of each component's first site
    (0 outside the mask).
    """
    from scipy import ndimage

    m = _check_mask(mask)
    lab, n = ndimage.label(m)  # default structure = 4-connectivity
    if n == 0:
        return lab, 0
    parent = np.arange(n + 1)

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for a_edge, b_edge in ((lab[0, :], lab[-1, :]), (lab[:, 0], lab[:, -1])):
        for a, b in zip(a_edge, b_edge):
            if a and b:
                ra, rb = find(int(a)), find(int(b))
                if ra != rb:
                    parent[max(ra, rb)] = min(ra, rb)
    roots = np.array([find(i) for i in range(n + 1)])
    merged = roots[lab]
    # renumber in raster order of first appearance
    flat = merged.ravel()
    _, first = np.unique(flat, return_index=True)
    order = [v for v in flat[np.sort(first)] if v != 0]
    remap = np.zeros(n + 1, dtype=np.int64)
    remap[order] = np.arange(1, len(order) + 1)
    return remap[merged], len(order)


def largest_cluster(mask: np.ndarray) -> np.ndarray:
    """Bool mask of the largest component of ``mask`` on the torus (ties: the first in raster order)."""
    lab, n = periodic_label(mask)
    out = np.zeros(lab.shape, dtype=bool)
    if n == 0:
        return out
    sizes = np.bincount(lab.ravel(), minlength=n + 1)
    sizes[0] = 0
    return lab == int(np.argmax(sizes))


def torus_adjacency(mask: np.ndarray):
    """Sparse adjacency (CSR, symmetric, 0/1) of the sites of ``mask`` under 4-neighbour periodic
    adjacency, and the flat indices of those sites (the node order)."""
    from scipy import sparse

    m = _check_mask(mask)
    L = m.shape[0]
    nodes = np.flatnonzero(m.ravel())
    index = -np.ones(L * L, dtype=np.int64)
    index[nodes] = np.arange(nodes.size)
    y, x = np.divmod(nodes, L)
    rows, cols = [], []
    for dy, dx in ((0, 1), (1, 0)):
        nb = ((y + dy) % L) * L + (x + dx) % L
        j = index[nb]
        ok = (j >= 0) & (j != np.arange(nodes.size))  # no self-loops (L = 1)
        rows.append(np.arange(nodes.size)[ok])
        cols.append(j[ok])
    r = np.concatenate(rows) if rows else np.zeros(0, dtype=np.int64)
    c = np.concatenate(cols) if cols else np.zeros(0, dtype=np.int64)
    A = sparse.coo_matrix((np.ones(r.size), (r, c)), shape=(nodes.size, nodes.size)).tocsr()
    A = A + A.T
    A.data[:] = 1.0  # L = 2: a site's two wrap neighbours coincide; the graph is simple
    return A.tocsr(), nodes


def graph_diameter(mask: np.ndarray) -> float:
    """Graph diameter of the sites of ``mask`` (unweighted hop count on the torus).

    0 for a single site, NaN for an empty mask, inf if ``mask`` is not connected.
    """
    from scipy.sparse.csgraph import shortest_path

    A, nodes = torus_adjacency(mask)
    if nodes.size == 0:
        return math.nan
    d = shortest_path(A, method="D", unweighted=True, directed=False)
    return float(d.max())


def algebraic_connectivity(mask: np.ndarray) -> float:
    """lambda_2 of the combinatorial Laplacian of the induced subgraph of ``mask`` (Fiedler value).

    0 for a single site or a disconnected set, NaN for an empty mask.
    """
    A, nodes = torus_adjacency(mask)
    if nodes.size == 0:
        return math.nan
    if nodes.size == 1:
        return 0.0
    Ad = A.toarray()
    lap = np.diag(Ad.sum(axis=1)) - Ad
    ev = np.linalg.eigvalsh(lap)
    return float(max(ev[1], 0.0))


def cluster_stats(controlled: np.ndarray, n_p: np.ndarray) -> dict[str, float]:
    """Size, diameter and lambda_2 of S_max, the largest component of U (see module docstring).

    Returns ``{"size", "diameter", "lambda2", "n_clusters", "u_fraction"}``.
    """
    u = oscillator_mask(controlled, n_p)
    _, n = periodic_label(u)
    s = largest_cluster(u)
    size = int(s.sum())
    return {
        "size": float(size),
        "diameter": graph_diameter(s) if size else math.nan,
        "lambda2": algebraic_connectivity(s) if size else math.nan,
        "n_clusters": float(n),
        "u_fraction": float(u.mean()),
    }


def regression_stats(x: Sequence[float], y: Sequence[float]) -> dict[str, float]:
    """OLS line y = a + b x with R^2, and Spearman's rho (scipy.stats), over finite pairs.

    Returns ``{"slope", "intercept", "r2", "p_slope", "spearman_rho", "spearman_p", "n"}``; NaN
    entries when fewer than 3 pairs or x is constant.
    """
    from scipy import stats

    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    nan = math.nan
    out = {"slope": nan, "intercept": nan, "r2": nan, "p_slope": nan, "spearman_rho": nan,
           "spearman_p": nan, "n": float(x.size)}
    if x.size < 3 or np.ptp(x) == 0:
        return out
    lr = stats.linregress(x, y)
    out.update(slope=float(lr.slope), intercept=float(lr.intercept), r2=float(lr.rvalue**2),
               p_slope=float(lr.pvalue))
    if np.ptp(y) > 0:
        sp = stats.spearmanr(x, y)
        out.update(spearman_rho=float(sp.statistic), spearman_p=float(sp.pvalue))
    return out
