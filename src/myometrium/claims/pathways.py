"""Claims of Figs. PW1 and PW2 (other pathways to preterm loss of quiescence): report rows from
the Dataset of :mod:`myometrium.experiments.pathways`.

The paper states these pathways as open questions (Sec. 4); the rows test the statements it makes
or implies about them: that rising coupling and changing noise are routes to loss of quiescence,
that a controller which fails to re-engage loses it although its boundary is right, and that the
sentinel of Fig. 5 would warn of them.

References
----------
Ferro, Somazzi & Sornette, Sec. 3.3 (the sentinel), Sec. 4 (outlook: other pathways).
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from .common import row

__all__ = ["claims_PW1", "claims_PW2"]

#: AUC at or above which a pathway counts as detected (the paper's Fig. 5 reads 0.8 and above as
#: a working sentinel at n_c >= 0.5)
DETECTED = 0.8


def _rows_of(ds: xr.Dataset, kind: str) -> list[str]:
    return [str(p) for p, k in zip(ds["pathway"].values, ds["kind"].values) if str(k) == kind]


def _frac(x: np.ndarray) -> str:
    return f"{int(np.isfinite(x).sum())}/{x.size}"


def _hyst_tol(ds: xr.Dataset, kind: str, span: float) -> float:
    """How far past its reference an offset may lie and still count as no hysteresis, as a fraction
    of the path's span: one quasi-static step of the n_c way back, else one onset block's motion
    along the path (the onset criterion's time resolution)."""
    if kind == "nc":
        return 1.0 / float(ds.attrs.get("back_segments", 8))
    t_r = float(ds.attrs["n_ramp"]) * float(ds.attrs["dt"])
    return float(ds.attrs.get("onset_window", 30.0)) * float(ds.attrs.get("onset_k", 3)) / t_r


def claims_PW1(ds: xr.Dataset) -> list[dict[str, str]]:
    """Linear crossings, onsets and hysteresis per pathway."""
    rows = []
    t_end = float(ds.attrs["t_ramp_end"])
    for p in _rows_of(ds, "D"):
        s = ds.sel(pathway=p)
        up = float(s["end"]) > float(s["start"])
        on = s["t_on"].sel(cls="transition").values
        kinds = [str(k) for k in s["cross_kind"].values]
        crossed = sum(k in ("hopf", "fold") for k in kinds)
        meas = (f"D {float(s['start']):g} -> {float(s['end']):g} at alpha_lin + {float(s['margin']):g}: "
                f"linear crossings {crossed}/{len(kinds)} ({', '.join(kinds)}); onset with noise in {_frac(on)} members; "
                f"alpha_lin(D) over the grid {', '.join(f'{d:g}: {v:.3f}' for d, v in zip(ds['b_D'].values, ds['boundary_D'].values))}")
        if up:
            rows.append(row("rising coupling D makes the quiescent tissue lose quiescence (Sec. 4: 'rapid increases "
                            "in intercellular coupling')", meas, crossed > len(kinds) / 2 and np.isfinite(on).mean() > 0.5))
        else:
            rows.append(row("falling coupling (uncoupling) crosses the boundary through a Hopf bifurcation", meas,
                            crossed == len(kinds) and all(k == "hopf" for k in kinds)))
    for p in _rows_of(ds, "nc"):
        s = ds.sel(pathway=p)
        kinds = [str(k) for k in s["cross_kind"].values]
        x = s["cross_position"].values
        om = s["cross_omega"].values
        rows.append(row(f"losing control ({p}) crosses the boundary through a Hopf bifurcation",
                        f"crossings {', '.join(kinds)} at n_c = {', '.join(f'{v:.3f}' for v in x)} "
                        f"(omega {', '.join(f'{v:.3f}' for v in om)})",
                        all(k == "hopf" for k in kinds)))
    # no simulated onset before the linear crossing (noise off): the quiescent state is stable there
    lag = []
    for p in ds["pathway"].values:
        s = ds.sel(pathway=p)
        t_on = s["det_t_on"].sel(noise="off").values
        t_x = s["cross_time"].values
        ok = np.isfinite(t_on) & np.isfinite(t_x)
        lag += list((t_on - t_x)[ok])
        # a member with an onset but no crossing before it breaks the claim as well
        lag += [-np.inf for t0, tx in zip(t_on, t_x) if np.isfinite(t0) and not np.isfinite(tx)]
    lag = np.array(lag)
    win = float(ds.attrs.get("onset_window", 30.0))
    rows.append(row("noise off, no pathway starts to oscillate before its linear crossing (linear stability "
                    "predicts the onset's earliest time)",
                    f"onset - crossing over {lag.size} deterministic members with an onset: "
                    + (f"min {lag.min():.0f}, median {np.median(lag):.0f} time units (one onset block {win:g})"
                       if lag.size else "none"),
                    bool((lag >= -win).all()) if lag.size else None))
    # noise advances the onset (slow-passage delay, Fig. 3, removed by noise)
    adv = []
    for p in ds["pathway"].values:
        s = ds.sel(pathway=p)
        a_on, a_off = s["det_t_on"].sel(noise="on").values, s["det_t_on"].sel(noise="off").values
        for x, y in zip(a_on, a_off):
            if np.isfinite(x):
                adv.append((y if np.isfinite(y) else np.inf) - x)
    adv = np.array(adv)
    rows.append(row("noise advances the onset along every pathway (the slow-passage delay of Fig. 3 is removed "
                    "by noise)",
                    f"onset without noise - with noise over {adv.size} members with a noisy onset: "
                    + (f"{int((adv > 0).sum())} later or never without noise, median "
                       f"{np.median(np.where(np.isfinite(adv), adv, t_end)):.0f}" if adv.size else "none"),
                    bool((adv > 0).mean() > 0.5) if adv.size else None))
    for p in _rows_of(ds, "reengage"):
        s = ds.sel(pathway=p)
        on = s["t_on"].sel(cls="transition").values
        kinds = [str(k) for k in s["cross_kind"].values]
        off = s["det_t_on"].sel(noise="off").values
        rows.append(row("a controller that fails to re-engage after an excursion loses quiescence above its "
                        "linear boundary (finite-amplitude failure, noise needed)",
                        f"onset with noise in {_frac(on)} members (linear crossings: {', '.join(kinds)}); "
                        f"noise off: onset in {_frac(off)}",
                        bool(np.isfinite(on).mean() > 0.5 and all(k == "none" for k in kinds)
                             and not np.isfinite(off).any())))
    for p in _rows_of(ds, "noise"):
        s = ds.sel(pathway=p)
        on = s["t_on"].sel(cls="transition").values
        rows.append(row(f"{p}: noise alone, at a fixed stable gain, makes the tissue lose quiescence (Sec. 4: "
                        "'changes in noise structure')",
                        f"onset in {_frac(on)} members by t = {t_end:g} (sigma {float(s['start']):g} -> "
                        f"{float(s['end']):g}); the deterministic boundary does not move",
                        bool(np.isfinite(on).mean() > 0.5)))
    # hysteresis: on the way back the oscillation outlives the return of linear stability
    parts, persist, n = [], 0, 0
    for p in ds["pathway"].values:
        s = ds.sel(pathway=p)
        k = str(s["kind"].values)
        d = s.sel(noise="on")
        on, off = d["det_p_on"].values, d["det_p_off"].values
        ok = np.isfinite(on)
        if not ok.any():
            continue
        span = float(s["end"]) - float(s["start"])
        if k in ("D", "nc"):  # against the member's linear crossing
            ref, what = s["cross_position"].values, "crossing"
        else:  # no linear crossing: against the onset
            ref, what = on, "onset"
        tol = _hyst_tol(ds, k, span)
        beyond = (ref - off) / span  # > 0: the oscillation still runs on the stable side of ref
        hyst = ok & (~np.isfinite(off) | (beyond > tol))
        n += int(ok.sum())
        persist += int(hyst.sum())
        fin = ok & np.isfinite(off)
        parts.append(f"{p}: {int(hyst.sum())}/{int(ok.sum())} oscillate past their {what} on the way back"
                     + (f" (offset - {what} {', '.join(f'{v:+.3g}' for v in (off - ref)[fin])} in "
                        f"{s['coordinate'].values}; tolerance {abs(tol * span):.3g})" if fin.any() else "")
                     + (f", {int((ok & ~np.isfinite(off)).sum())} never stop" if (ok & ~np.isfinite(off)).any() else ""))
    rows.append(row("reversing a pathway restores quiescence where linear stability returns (no hysteresis: "
                    "the onset is continuous, Sec. 3.1)",
                    "; ".join(parts) if parts else "no member with an onset", (persist == 0) if n else None))
    return rows


def claims_PW2(ds: xr.Dataset) -> list[dict[str, str]]:
    """Which pathways the sentinel of Fig. 5 detects."""
    rows = []
    auc = ds["auc"].sel(metric="avgpower")
    best = ds["auc"].max(dim=("metric", "subset"))
    det = [str(p) for p in ds["pathway"].values if float(auc.sel(pathway=p, subset="all")) >= DETECTED]
    meas = "; ".join(f"{p}: {float(auc.sel(pathway=p, subset='all')):.2f} (best metric/subset "
                     f"{float(best.sel(pathway=p)):.2f}, FNR {float(ds['fnr_at_fpr'].sel(pathway=p, metric='avgpower', subset='all')):.2f}, "
                     f"null onsets {_frac(ds['t_on'].sel(pathway=p, cls='null').values)})"
                     for p in ds["pathway"].values)
    rows.append(row(f"the paper's sentinel (avgpower, all sites) detects every pathway to loss of quiescence "
                    f"(AUC >= {DETECTED})", meas, len(det) == ds.sizes["pathway"]))
    early = ds["tau"].sel(cls="transition").values
    missed = int((early == -1).all(axis=(-1, -2)).sum())
    rows.append(row("the sentinel has time to warn: members oscillating before 8 of the ramp's windows are seen "
                    "are few (under 10%)", f"{missed}/{early.shape[0] * early.shape[1]} transition members",
                    missed < 0.1 * early.shape[0] * early.shape[1]))
    return rows
