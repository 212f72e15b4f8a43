"""Claims of the virtual-EHG figures EHG1 (undersampled clusters) and EHG2 (fundal sentinels).

Each ``claims_<figure id>`` reads the Dataset of :mod:`myometrium.experiments.ehg`.

References
----------
Ferro, Somazzi & Sornette, Discussion (4 x 4 EHG grids undersample the cluster-size power law;
weakly controlled fundal regions carry the earliest warnings); Eq. (2) remark (alpha_i = alpha s_i).
"""

from __future__ import annotations

import math

import xarray as xr

from .ews import auc_se

__all__ = ["claims_EHG1", "claims_EHG2"]


def claims_EHG1(ds: xr.Dataset) -> list[dict[str, str]]:
    a = ds["tail_alpha"].values
    s = ds["tail_sigma"].values
    src = list(ds["source"].values)
    lat, sl = a[0], s[0]
    desc = ", ".join(f"{k}: {v:.2f}+-{e:.2f}" for k, v, e in zip(src, a, s))
    grids = [k for k in src[1:]]
    if not math.isfinite(lat):
        return [{"claim": "4x4 EHG grids undersample the power law of cluster sizes (the exponent seen by a "
                          "4x4 grid differs from the lattice's)",
                 "measured": f"no lattice tail fit at this scale ({desc})", "verdict": "not measurable at this scale"}]
    within = [k for k, v, e in zip(src[1:], a[1:], s[1:]) if math.isfinite(v) and abs(v - lat) <= 2 * math.hypot(e, sl)]
    first = within[0] if within else "none"
    g4 = src.index("grid4") if "grid4" in src else None
    rows = []
    if g4 is None or not math.isfinite(a[g4]):
        rows.append({"claim": "4x4 EHG grids undersample the power law of cluster sizes",
                     "measured": desc, "verdict": "not measurable at this scale"})
    else:
        differs = abs(a[g4] - lat) > 2 * math.hypot(s[g4], sl)
        rows.append({"claim": "4x4 EHG grids undersample the power law of cluster sizes (exponent differs from the "
                              "lattice's by more than twice the combined error)",
                     "measured": desc, "verdict": "holds" if differs else "does not hold"})
    big = ", ".join(f"{k}: {int(v)}" for k, v in zip(src, ds["largest"].values))
    rows[0]["measured"] += f"; largest cluster {big}"
    rows.append({"claim": "an electrode density recovers the lattice exponent within its error (2 sigma)",
                 "measured": f"coarsest grid within 2 sigma: {first}; grids: {', '.join(grids)}",
                 "verdict": "holds" if within else "does not hold"})
    return rows


def claims_EHG2(ds: xr.Dataset) -> list[dict[str, str]]:
    """The fundal row against the cervical row; a difference within two standard errors (Hanley-McNeil
    of a single AUC, for each row, combined in quadrature: the rows' mean AUC is no more precise
    than that, its electrodes seeing overlapping tissue) is not measurable at this ensemble size."""
    auc = ds["auc"].sel(kind="avgpower")
    rows = []
    top = auc.where(ds["grid_row"] == 0, drop=True).mean("electrode")
    bot = auc.where(ds["grid_row"] == 3, drop=True).mean("electrode")
    M = int(ds.attrs["members"])
    for f in ds["fraction"].values:
        t, b = float(top.sel(fraction=f)), float(bot.sel(fraction=f))
        ok = math.isfinite(t) and math.isfinite(b)
        se = math.hypot(auc_se(t, M, M), auc_se(b, M, M)) if ok else math.nan
        if not ok or abs(t - b) <= 2 * se:
            verdict = "not measurable at this scale"
        else:
            verdict = "holds" if t > b else "does not hold"
        rows.append({"claim": f"electrodes over the weakly controlled (fundal) rows warn better: sentinel AUC "
                              f"(avgpower) of the fundal row above the cervical row, evaluated at {f:.0%} of the ramp",
                     "measured": f"AUC fundal row {t:.2f}, cervical row {b:.2f}, difference {t - b:+.2f} +- "
                                 f"{2 * se:.2f} (2 s.e.) (n_c under them "
                                 f"{float(ds['nc_under'].where(ds['grid_row'] == 0, drop=True).mean()):.2f} / "
                                 f"{float(ds['nc_under'].where(ds['grid_row'] == 3, drop=True).mean()):.2f}; "
                                 f"{int(ds.attrs['members'])} members per class)",
                     "verdict": verdict})
    if "auc_mosaic" in ds:
        rows += _claims_mosaic(ds)
    return rows


#: The smallest AUC difference between two rows that the mosaic's "no row warns better" claim must be
#: able to resolve (its two standard errors at most this) before an absence of difference counts.
RESOLVE = 0.2


def _claims_mosaic(ds: xr.Dataset) -> list[dict[str, str]]:
    """The mosaic tissue (uniform n_c, lognormal gain sensitivities alpha_i = alpha s_i) at the end
    of the ramp: with no axis in the control, the fundal row should warn no better than the cervical
    row (their difference within two standard errors, as in :func:`claims_EHG2`), and the grid as a
    whole should still tell the transition from the null ensemble (mean AUC above 0.5 by more than
    two standard errors of one AUC: the electrodes see overlapping tissue, so their mean is no more
    precise than one). "No difference" holds only where the ensemble resolves one of
    :data:`RESOLVE` (two standard errors at most that); a smaller ensemble is not measurable."""
    auc = ds["auc_mosaic"].sel(kind="avgpower").isel(fraction=-1)
    M = int(ds.attrs["members"])
    cv = float(ds.attrs["mosaic_cv"])
    t = float(auc.where(ds["grid_row"] == 0, drop=True).mean("electrode"))
    b = float(auc.where(ds["grid_row"] == 3, drop=True).mean("electrode"))
    mean = float(auc.mean("electrode"))
    rows = []
    ok = math.isfinite(t) and math.isfinite(b)
    se = math.hypot(auc_se(t, M, M), auc_se(b, M, M)) if ok else math.nan
    rows.append({"claim": f"with a mosaic of gain sensitivities (lognormal, CV {cv:g}) and uniform n_c, no row of "
                          "electrodes warns better: sentinel AUC (avgpower, end of ramp) of the fundal row within "
                          "2 s.e. of the cervical row",
                 "measured": f"AUC fundal row {t:.2f}, cervical row {b:.2f}, difference {t - b:+.2f} +- "
                             f"{2 * se:.2f} (2 s.e.; {M} members per class)",
                 "verdict": ("not measurable at this scale" if not ok or (abs(t - b) <= 2 * se and 2 * se > RESOLVE)
                             else "holds" if abs(t - b) <= 2 * se else "does not hold")})
    se1 = auc_se(mean, M, M) if math.isfinite(mean) else math.nan
    if not math.isfinite(mean) or abs(mean - 0.5) <= 2 * se1:
        verdict = "not measurable at this scale"
    else:
        verdict = "holds" if mean > 0.5 else "does not hold"
    rows.append({"claim": f"the sentinel still detects the transition over a mosaic of gain sensitivities (CV {cv:g}): "
                          "mean AUC of the grid above 0.5",
                 "measured": f"mean AUC {mean:.2f} +- {2 * se1:.2f} (2 s.e. of one AUC); gradient tissue "
                             f"{float(ds['auc'].sel(kind='avgpower').isel(fraction=-1).mean('electrode')):.2f}",
                 "verdict": verdict})
    return rows
