"""Claims of Figs. 2c (control effort) and 2d (wave-cluster tails): report rows from the Datasets.

``claims_2c`` reads :func:`myometrium.experiments.noise.compute_2c`'s Dataset, ``claims_2d`` that of
:func:`~myometrium.experiments.noise.compute_2d`.

References
----------
Ferro, Somazzi & Sornette, Sec. 3.1, Fig. 2c-d.
"""

from __future__ import annotations

import math

import numpy as np
import xarray as xr
from scipy import stats

from ..experiments.noise import pooled_sizes
from .common import FAILS, HOLDS, NA, row

__all__ = ["claims_2c", "claims_2d"]




def _increments(z: np.ndarray, axis: int) -> tuple[int, int]:
    d = np.diff(z, axis=axis)
    ok = np.isfinite(d)
    return int(np.sum(d[ok] > 0)), int(ok.sum())


def claims_2c(ds: xr.Dataset) -> list[dict[str, str]]:
    rows = []
    z = ds["mu_bar_mean"].transpose("nc", "alpha").values
    al = ds["alpha"].values
    pos_a, n_a = _increments(z, axis=1)
    zz = z[:, al > 0]  # at alpha = 0 mu_bar = 0 for every n_c
    pos_n, n_n = _increments(zz, axis=0)
    if n_a and n_n:
        fa, fn = pos_a / n_a, pos_n / n_n
        lo = float(np.nanmin(z[:, al > 0])) if (al > 0).any() else math.nan
        verdict = HOLDS if min(fa, fn) >= 0.9 else (FAILS if min(fa, fn) < 0.6 else
                                                   f"{HOLDS} mostly ({min(fa, fn):.0%} of steps)")
        rows.append(row("mu_bar grows with alpha and n_c",
                         f"grid steps with mu_bar increasing: along alpha {pos_a}/{n_a} ({fa:.0%}), along n_c "
                         f"{pos_n}/{n_n} ({fn:.0%}); mu_bar from {lo:.2e} to {float(np.nanmax(z)):.2e}",
                         verdict))
    else:
        rows.append(row("mu_bar grows with alpha and n_c", "grid too small", NA))
    if "mu_bar_boundary" in ds:
        ncb = ds["nc_boundary"].values
        mb = ds["mu_bar_boundary"].values
        ac = ds["alpha_c_mean"].values
        ok = np.isfinite(mb)
        if ok.sum() >= 2:
            n_, m_, a_ = ncb[ok], mb[ok], ac[ok]
            rho = float(stats.spearmanr(n_, m_).statistic) if ok.sum() >= 3 else float(np.sign(m_[-1] - m_[0]))
            ratio = m_[-1] / m_[0]
            txt = ", ".join(f"n_c={n:g} (alpha={a:.3f}): {m:.2e}" for n, a, m in zip(n_, a_, m_))
            verdict = HOLDS if (ratio < 1 and rho < 0) else FAILS
            rows.append(row("near the boundary large n_c / low alpha costs less than small n_c / high alpha",
                             f"mu_bar at alpha_c(n_c)+{ds.attrs.get('delta', 0.01)}: {txt}; "
                             f"largest/smallest n_c ratio {ratio:.2f}, Spearman rho(n_c, mu_bar) = {rho:.2f}",
                             verdict))
        else:
            rows.append(row("near the boundary large n_c / low alpha costs less than small n_c / high alpha",
                             f"fewer than 2 n_c with a finite alpha_c (L={ds.attrs.get('L')})", NA))
    return rows


def _main_threshold(ds: xr.Dataset) -> float:
    th = float(ds.attrs.get("threshold", ds["activity_threshold"].values[0]))
    return float(ds["activity_threshold"].sel(activity_threshold=th, method="nearest"))


def _heavier_row(claim, nc, a, s, sizes, what, note) -> dict[str, str]:
    """Row for "tails heavier at smaller n_c": fitted exponent rising with n_c (Spearman rho > 0),
    the model-free P(C >= C*) (C* = 99th percentile of all curves pooled) falling with n_c, and the
    exponents of the smallest and largest n_c more than 2 standard errors apart."""
    ok = np.isfinite(a)
    if ok.sum() < 2:
        return row(claim, f"fewer than 2 fittable curves ({note})", NA)
    pooled = np.concatenate([sizes[float(n)] for n in nc])
    cstar = float(np.quantile(pooled, 0.99)) if pooled.size else math.nan
    pc = np.array([np.mean(sizes[float(n)] >= cstar) if sizes[float(n)].size else np.nan for n in nc])
    n_ok, a_ok, s_ok = nc[ok], a[ok], s[ok]
    rho = float(stats.spearmanr(n_ok, a_ok).statistic) if ok.sum() >= 3 else float(np.sign(a_ok[-1] - a_ok[0]))
    okp = np.isfinite(pc)
    rho_p = (float(stats.spearmanr(nc[okp], pc[okp]).statistic) if okp.sum() >= 3 else
             float(np.sign(pc[okp][-1] - pc[okp][0])) if okp.sum() == 2 else math.nan)
    gap = (a_ok[-1] - a_ok[0]) / math.hypot(s_ok[-1], s_ok[0]) if np.isfinite(s_ok[[0, -1]]).all() else math.nan
    txt = ", ".join(f"n_c={n:g}: {x:.2f}+-{e:.2f}" for n, x, e in zip(n_ok, a_ok, s_ok))
    txt_p = ", ".join(f"{n:g}: {p:.3g}" for n, p in zip(nc, pc))
    exps, free = bool(rho > 0 and gap > 2), bool(rho_p < 0)
    if exps and free:
        verdict = HOLDS
    elif exps:
        verdict = f"{HOLDS} for the fitted exponents only (P(C >= C*) is not ordered by n_c)"
    elif free:
        verdict = f"{FAILS} for the fitted exponents (only the model-free P(C >= C*) falls with n_c)"
    else:
        verdict = FAILS
    return row(claim, f"{what}: tail exponents {txt} (Spearman rho(n_c, alpha) = {rho:.2f}, largest vs smallest "
                       f"n_c {gap:.1f} sigma); P(C >= {cstar:.0f}) by n_c: {txt_p} (rho = {rho_p:.2f}); {note}",
                verdict)


def claims_2d(ds: xr.Dataset) -> list[dict[str, str]]:
    rows = []
    th = _main_threshold(ds)
    nc = ds["nc"].values
    d = ds.sel(activity_threshold=th)
    a, s = d["tail_alpha"].values, d["tail_sigma"].values
    ok = np.isfinite(a)
    note = f"L={ds.attrs.get('L')}, M={ds.sizes.get('realisation')}, T={ds.attrs.get('steps')} steps"
    below = ""
    if "alpha_c_own" in ds:
        own, alp = ds["alpha_c_own"].values, ds["alpha"].values
        k = int(np.sum(np.isfinite(own) & (alp < own)))
        if k:
            below = f"; {k} of {int(np.isfinite(own).sum())} runs sit below their own deterministic alpha_c"
    # heavier tails for smaller n_c: exponent increases with n_c, and a model-free CCDF value
    claim = "CCDF tails are heavier for smaller n_c"
    sizes = {float(n): pooled_sizes(ds, n, th) for n in nc}
    rows.append(_heavier_row(claim, nc, a, s, sizes, f"threshold {th:g}", f"{note}{below}"))
    if "tail_alpha_own" in ds:
        sz = {float(n): pooled_sizes(ds, n, None, suffix="_own") for n in nc}
        rows.append(_heavier_row(
            claim + " (variant: each realisation at its own alpha_c^(m) + 0.01)", nc,
            ds["tail_alpha_own"].values, ds["tail_sigma_own"].values, sz, f"threshold {th:g}",
            f"L={ds.attrs.get('L')}, M={ds.attrs.get('M_own')}, T={ds.attrs.get('steps')} steps"))
    # approximately power law
    claim = "tails approximately power law"
    if ok.any():
        Re, pe, Rl, pl = (d[v].values for v in ("R_exponential", "p_exponential", "R_lognormal", "p_lognormal"))
        good = (Re > 0) & (pe < 0.1) & ~((Rl < 0) & (pl < 0.1))
        beats_exp = (Re > 0) & (pe < 0.1)
        ln_better = (Rl < 0) & (pl < 0.1)
        txt = "; ".join(f"n_c={n:g}: xmin={xm:g}, n_tail={nt:.0f}, vs exp R={re:.1f} (p={p1:.1g}), "
                        f"vs lognormal R={rl:.1f} (p={p2:.2g})"
                        for n, xm, nt, re, p1, rl, p2, o in zip(nc, d["tail_xmin"].values, d["tail_n"].values,
                                                                 Re, pe, Rl, pl, ok) if o)
        k, n = int(good[ok].sum()), int(ok.sum())
        if k == n:
            verdict = HOLDS
        elif k >= n / 2:
            verdict = f"{HOLDS} at {k}/{n} n_c (a lognormal fits significantly better at the others)"
        elif beats_exp[ok].all():
            verdict = (f"{FAILS} strictly: heavy-tailed (exponential rejected at every n_c) but a lognormal fits "
                       f"significantly better at {int(ln_better[ok].sum())}/{n} n_c")
        else:
            verdict = FAILS
        rows.append(row(claim, f"threshold {th:g}: {txt}", verdict))
    else:
        rows.append(row(claim, f"no fittable curve ({note})", NA))
    # threshold dependence
    ths = ds["activity_threshold"].values
    if ths.size >= 2:
        A = ds["tail_alpha"].transpose("nc", "activity_threshold").values
        txt = "; ".join(f"n_c={n:g}: " + ", ".join(f"{x:.2f}" for x in A[i]) for i, n in enumerate(nc))
        orders = []
        for k in range(ths.size):
            okk = np.isfinite(A[:, k])
            if okk.sum() >= 3:
                orders.append(float(stats.spearmanr(nc[okk], A[okk, k]).statistic))
            elif okk.sum() == 2:
                orders.append(float(np.sign(A[okk, k][-1] - A[okk, k][0])))
        kept = sum(r > 0 for r in orders)
        verdict = (NA if not orders else HOLDS if kept == len(orders) else
                   f"{HOLDS} at {kept}/{len(orders)} thresholds" if kept > len(orders) / 2 else
                   f"{FAILS} (ordering at {kept}/{len(orders)} thresholds)")
        rows.append(row("heavier tails at smaller n_c persist across activity thresholds (the exponents "
                         "themselves move with the threshold)",
                         f"tail exponent at thresholds {', '.join(f'{t:g}' for t in ths)}: {txt}; mean over n_c "
                         f"{np.nanmean(A[:, 0]):.2f} at {ths[0]:g} -> {np.nanmean(A[:, -1]):.2f} at {ths[-1]:g}",
                         verdict))
    return rows
