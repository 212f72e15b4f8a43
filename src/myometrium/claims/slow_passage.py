"""Claims of Fig. 3a-3d (slow passage, hysteresis, noise): report rows from the figure Datasets.

Each ``claims_<figure id>`` reads the Dataset of
:func:`myometrium.experiments.slow_passage.compute_<figure id>`.

References
----------
Ferro, Somazzi & Sornette, Sec. 3.2, Eqs. (6)-(8), Fig. 3.
"""

from __future__ import annotations

import math

import numpy as np
import xarray as xr

from ..analysis.slow_passage import site_medians
from .common import row

__all__ = ["claims_3a", "claims_3b", "claims_3c", "claims_3d"]


def claims_3a(ds: xr.Dataset) -> list[dict[str, str]]:
    ac = float(ds.attrs["alpha_c"])
    on, off = float(ds["onset_alpha"]), float(ds["offset_alpha"])
    delay = ac - on
    sens = ds["sens_onset_alpha"]
    spread = float(np.nanmax(np.abs(sens.where(sens["threshold"] < 0.05).values - on)))
    spread01 = float(np.nanmax(np.abs(sens.sel(threshold=0.1).values - on)))
    r = ds.attrs["rate"]
    rows = [
        row(
            "the onset is delayed past alpha_c (slow passage)",
            f"r={r:g}, alpha0={ds.attrs['alpha0']:g}: alpha_c={ac:.4f}, alpha_onset={on:.4f}, delay alpha_c-alpha_onset="
            f"{delay:.4f}; detector thresholds 1e-4..1e-2 and k = 1..10 move alpha_onset by <= {spread:.4f} "
            f"(threshold 0.1, near the cycle's own amplitude: by {spread01:.4f}); "
            f"Eq. (7) predicts {float(ds['alpha_onset_predicted']):.4f}",
            bool(np.isfinite(delay) and delay > 3 * spread and delay > 0)
            if np.isfinite(on)
            else None,
        )
    ]
    lag = off - ac
    rows.append(
        row(
            "delay is one-directional (offset ≈ alpha_c)",
            f"alpha_offset - alpha_c = {lag:+.4f} vs alpha_c - alpha_onset = {delay:.4f} (ratio {abs(lag) / delay:.2f}); "
            f"the offset lag shrinks like sqrt(r) (the limit cycle decays at rate |q| ~ |q'|(alpha - alpha_c))",
            bool(abs(lag) < 0.35 * delay) if np.isfinite(off) and np.isfinite(delay) else None,
        )
    )
    return rows


def claims_3b(ds: xr.Dataset) -> list[dict[str, str]]:
    ac = float(ds.attrs["alpha_c"])
    a0 = ds["alpha0"].values
    excess = a0 - ac
    parts = []
    dev_by_rate = {}
    for r in ds["rate"].values:
        on = ds["scan_onset_alpha"].sel(rate=r).values
        rel = (ac - on) / excess - 1.0
        dev_by_rate[float(r)] = float(np.nanmax(np.abs(rel))) if np.isfinite(rel).any() else np.nan
        parts.append(
            f"r={r:g}: (alpha_c-alpha_onset)/(alpha0-alpha_c) = "
            + ", ".join(f"{x:.2f}" for x in (ac - on) / excess)
        )
    ref = ds["ref_onset_alpha"]
    rmin = float(ds["rate"].min())
    ef = ds["decay_efolds"].sel(rate=rmin).values
    txt = (
        f"alpha0 = {', '.join(f'{x:g}' for x in a0)}; "
        + "; ".join(parts)
        + f". At r={rmin:g} the mode must decay by {ef.min():.0f}-{ef.max():.0f} e-folds before alpha_c, "
        f"below float64 round-off (~37 e-folds from O(1)): the delay is capped, not r-independent. "
        f"Reference integrator at alpha0={ds.attrs['alpha0_reference']:g}, r={rmin:g}: plain coordinates "
        f"alpha_onset={float(ref.sel(rate=rmin, formulation='plain')):.4f}, shifted to the moving equilibrium "
        f"(round-off ~1e-5 smaller) {float(ref.sel(rate=rmin, formulation='shifted')):.4f}, BER "
        f"{2 * ac - ds.attrs['alpha0_reference']:.4f}"
    )
    ok = dev_by_rate[rmin] < 0.15
    rows = [row("alpha_c − alpha_onset ≈ alpha0 − alpha_c as r → 0", txt, ok)]
    if "prec_onset_alpha" in ds:
        po = ds["prec_onset_alpha"]
        pred = float(ds.attrs["prec_predicted"])
        dg = po["digits"].values
        rows.append(
            row(
                "the float64 cap on the delay is round-off: with more digits the onset moves to Eq. (7)",
                f"alpha0={ds.attrs['prec_alpha0']:g}, r={ds.attrs['prec_rate']:g}, RK4 in decimal arithmetic: "
                + ", ".join(f"{d} digits: {v:.4f}" for d, v in zip(dg, po.values))
                + f"; Eq. (7): {pred:.4f}, BER: {2 * ac - ds.attrs['prec_alpha0']:.4f}",
                bool(abs(float(po.values[-1]) - pred) < 0.005)
                if np.isfinite(po.values[-1])
                else None,
            )
        )
    return rows


def claims_3c(ds: xr.Dataset) -> list[dict[str, str]]:
    a = ds.attrs
    sig = ds["sigma"].values[ds["in_fit"].values]
    rows = [
        row(
            "(Delta alpha)^2 is linear in log sigma",
            f"sigma = {sig.min():.0e}..{sig.max():.0e} ({np.log10(sig.max() / sig.min()):.0f} decades), "
            f"{int(ds['n_onset'].max())} realisations per sigma, r={a['rate']:g}: fitted slope d(Delta alpha)^2/d ln sigma = "
            f"{a['fit_slope']:.3e}, R^2 = {a['fit_r2']:.3f}; Berglund-Gentz -2r/|q'(alpha_c)| = {a['bg_slope']:.3e} "
            f"(ratio {a['fit_slope'] / a['bg_slope']:.2f})",
            bool(a["fit_r2"] >= 0.9) if np.isfinite(a["fit_r2"]) else None,
        )
    ]
    rows.append(
        row(
            "slope of (Delta alpha)^2 against ln sigma equals the stochastic-Hopf prediction -2r/|q'(alpha_c)|",
            f"fit {a['fit_slope']:.3e} vs predicted {a['bg_slope']:.3e}",
            bool(abs(a["fit_slope"] / a["bg_slope"] - 1) < 0.3)
            if np.isfinite(a["fit_slope"])
            else None,
        )
    )
    if np.isfinite(a.get("delta2_deterministic", np.nan)):
        rows.append(
            row(
                "without noise the delay is set by Eq. (7) (deterministic slow passage)",
                f"sigma=0: (Delta alpha)^2 = {a['delta2_deterministic']:.3e}, i.e. alpha_onset = "
                f"{a['alpha_c'] - math.sqrt(a['delta2_deterministic']):.4f} vs Eq. (7) {a['alpha_onset_predicted']:.4f}; "
                f"the fitted noise law meets it at sigma_eff = {a['sigma_eff']:.1e} (float64 round-off acting as noise); "
                f"in shifted coordinates the delay grows to (Delta alpha)^2 = {float(ds['ref_delta2'][1]):.3e} "
                f"(sigma_eff = {a['sigma_eff_shifted']:.1e})",
                bool(
                    abs(
                        a["alpha_c"]
                        - math.sqrt(a["delta2_deterministic"])
                        - a["alpha_onset_predicted"]
                    )
                    < 0.01
                ),
            )
        )
    return rows


def claims_3d(ds: xr.Dataset) -> list[dict[str, str]]:
    import warnings

    ac = ds["alpha_c_static"].values
    med_on, med_off = site_medians(ds)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        delay = np.nanmean(ac[None, :] - med_on, axis=1)
        width = np.nanmean(med_off - med_on, axis=1)
        n_ok = np.isfinite(med_on).sum(axis=1)
    s = ds["sigma"].values
    txt = (
        f"L={ds.attrs['L']}, r={ds.attrs['rate']:g}, alpha0={ds.attrs['alpha0']:g}, "
        f"{ds.sizes['realisation']} realisations; static alpha_c (bisection, same tissues) = "
        f"{np.nanmean(ac):.3f} +- {np.nanstd(ac):.3f}; median-site onset delay alpha_c - alpha_onset: "
        f"sigma=0: {delay[0]:.3f} ({n_ok[0]} realisations with an onset), sigma={s[1]:g}: {delay[1]:.3f} "
        f"({n_ok[1]}); hysteresis width alpha_offset - alpha_onset: {width[0]:.3f} vs {width[1]:.3f}. "
        f"Without noise the onsets sit at the bottom of the ramp (alpha_min = {ds.attrs['alpha_min']:g}, "
        f"held {ds.attrs.get('t_hold', 0):g}) or never come, so the noiseless delay is a lower bound; the "
        f"residual delay with noise is the finite-rate stochastic delay ~ sqrt(2 r ln(1/sigma)/|q'|) of "
        f"Fig. 3c, which vanishes only as r -> 0"
    )
    ok = (
        bool(delay[1] < 0.3 * delay[0] and width[1] < 0.5 * width[0])
        if np.all(np.isfinite(delay)) and np.all(np.isfinite(width))
        else None
    )
    return [row("noise removes the hysteresis on the lattice", txt, ok)]
