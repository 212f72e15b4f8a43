"""Claims of Fig. 5 (avgpower sentinel) and Fig. A8 (maxpeak sentinel): report rows from the Datasets.

Each ``claims_<figure id>`` reads the Dataset of :mod:`myometrium.experiments.ews`;
:func:`claims_sec33` lists all three claims of Sec. 3.3 on early-warning signals.

References
----------
Ferro, Somazzi & Sornette, Sec. 3.3, Fig. 5a-d; SI "Alternative metrics", Fig. A8a-d.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

__all__ = [
    "auc_se",
    "claim_auc_grows",
    "claim_maxpeak_interior_max",
    "claim_uncontrolled_more_informative",
    "claims_5",
    "claims_A8",
    "claims_sec33",
]


def auc_se(a: float, n_pos: int, n_neg: int) -> float:
    """Hanley & McNeil (1982) standard error of an AUC estimate from n_pos positives, n_neg negatives."""
    if not np.isfinite(a):
        return float("nan")
    q1 = a / (2 - a)
    q2 = 2 * a * a / (1 + a)
    v = (a * (1 - a) + (n_pos - 1) * (q1 - a * a) + (n_neg - 1) * (q2 - a * a)) / (n_pos * n_neg)
    return float(np.sqrt(max(v, 0.0)))


def _n(ds: xr.Dataset) -> int:
    return int(ds.sizes["member"])


def _fmt(v) -> str:
    return "nan" if not np.isfinite(v) else f"{v:.3f}"


def _auc_table(ds, metric, s) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(ds["auc"].sel(metric=metric, subset=s).values, float)
    se = np.array([auc_se(x, _n(ds), _n(ds)) for x in a])
    return a, se


def _left_out(ds: xr.Dataset) -> str:
    """The n_c of the grid that have no alpha_c at this scale (no ensemble run there), as text."""
    miss = np.atleast_1d(np.asarray(ds.attrs.get("nc_without_alpha_c", []), dtype=float))  # NetCDF: 1 value -> scalar
    if not miss.size:
        return ""
    return "; n_c without alpha_c at this scale, not run: " + ", ".join(f"{x:g}" for x in miss)


def claim_auc_grows(ds: xr.Dataset, metric: str = "avgpower") -> dict[str, str]:
    """"Performance increases with n_c": AUC(n_c) rises for every subset.

    Holds when, for each subset with AUCs at >= 2 n_c values, the AUC at the largest n_c exceeds
    that at the smallest by more than twice their combined Hanley-McNeil error and the Kendall tau
    of AUC against n_c is positive.
    """
    ncs = np.asarray(ds["nc"].values, float)
    claim = f"AUC of the {metric} sentinel grows with n_c (Sec. 3.3 (i))"
    if ncs.size < 2:
        return {"claim": claim, "measured": "one n_c only" + _left_out(ds), "verdict": "not measurable at this scale"}
    from ..analysis.ews import kendall_tau

    parts, ok_all, n_tested = [], True, 0
    for s in ("controlled", "uncontrolled", "all"):
        a, se = _auc_table(ds, metric, s)
        good = np.isfinite(a)
        if good.sum() < 2:
            parts.append(f"{s}: n/a")
            continue
        n_tested += 1
        aa, ss, xx = a[good], se[good], ncs[good]
        rise = aa[-1] - aa[0]
        err = np.hypot(ss[-1], ss[0])
        tau = float(kendall_tau(aa))
        ok = rise > 2 * err and tau > 0
        ok_all &= ok
        parts.append(f"{s}: " + ", ".join(f"{x:g}->{_fmt(v)}" for x, v in zip(xx, aa))
                     + f" (rise {rise:+.3f} +- {err:.3f}, tau {tau:+.2f})")
    measured = "; ".join(parts) + _left_out(ds)
    if n_tested == 0:
        return {"claim": claim, "measured": measured, "verdict": "not measurable at this scale"}
    return {"claim": claim, "measured": measured, "verdict": "holds" if ok_all else "does not hold"}


def claim_uncontrolled_more_informative(ds: xr.Dataset, metric: str = "avgpower") -> dict[str, str]:
    """"Uncontrolled cells are more informative than controlled ones": AUC_U >= AUC_C at every n_c
    and AUC_U > AUC_C beyond twice the Hanley-McNeil error at one n_c at least. If both saturate at 1
    everywhere, the separation of the median tau_K between the classes decides."""
    claim = f"uncontrolled cells are more informative than controlled ones ({metric}; Sec. 3.3 (ii))"
    ncs = np.asarray(ds["nc"].values, float)
    aU, sU = _auc_table(ds, metric, "uncontrolled")
    aC, sC = _auc_table(ds, metric, "controlled")
    good = np.isfinite(aU) & np.isfinite(aC)
    if not good.any():
        return {"claim": claim, "measured": "no n_c with both subsets", "verdict": "not measurable at this scale"}
    d = aU[good] - aC[good]
    err = np.hypot(sU[good], sC[good])
    med = lambda s, c: ds["tau"].sel(metric=metric, subset=s, cls=c).median("member").values[good]
    sepU = med("uncontrolled", "transition") - med("uncontrolled", "null")
    sepC = med("controlled", "transition") - med("controlled", "null")
    measured = "; ".join(
        f"n_c={x:g}: AUC_U {_fmt(u)} vs AUC_C {_fmt(c)}, median tau gap U {gu:+.2f} vs C {gc:+.2f}"
        for x, u, c, gu, gc in zip(ncs[good], aU[good], aC[good], sepU, sepC))
    if np.all(np.abs(d) < 1e-12) and np.all(aU[good] > 0.999):
        verdict = "holds" if np.all(sepU > sepC) else "does not hold"
        measured += " (AUC saturated at 1: decided on the median tau_K gap)"
    else:
        verdict = "holds" if (np.all(d >= -2 * err) and np.any(d > 2 * err) and d.mean() > 0) else "does not hold"
    return {"claim": claim, "measured": measured, "verdict": verdict}


def claim_maxpeak_interior_max(ds: xr.Dataset, target: float = 0.8, tol: float = 0.1) -> dict[str, str]:
    """"maxpeak AUC has an interior maximum near n_c ~ 0.8" (SI, Fig. A8a).

    Holds when, for every subset with defined AUCs, the maximising n_c is interior to the grid,
    within ``tol`` of ``target``, and the maximum exceeds both end values by more than twice the
    Hanley-McNeil error.
    """
    claim = "maxpeak AUC has an interior maximum near n_c = 0.8 (SI, Fig. A8a)"
    ncs = np.asarray(ds["nc"].values, float)
    if ncs.size < 3 or not (ncs.min() < target - 1e-9 and ncs.max() > target + 1e-9):
        return {"claim": claim, "measured": f"n_c grid {ncs.tolist()} does not bracket {target}",
                "verdict": "not measurable at this scale"}
    parts, ok_all, n_tested = [], True, 0
    for s in ("controlled", "uncontrolled", "all"):
        a, se = _auc_table(ds, "maxpeak", s)
        good = np.isfinite(a)
        if good.sum() < 3:
            parts.append(f"{s}: n/a")
            continue
        n_tested += 1
        aa, ss, xx = a[good], se[good], ncs[good]
        i = int(np.argmax(aa))
        interior = 0 < i < aa.size - 1
        margin = min(aa[i] - aa[0] - 2 * np.hypot(ss[i], ss[0]), aa[i] - aa[-1] - 2 * np.hypot(ss[i], ss[-1]))
        ok = interior and abs(xx[i] - target) <= tol + 1e-9 and margin > 0
        ok_all &= ok
        parts.append(f"{s}: max AUC {_fmt(aa[i])} at n_c={xx[i]:g} ("
                     + ", ".join(f"{x:g}->{_fmt(v)}" for x, v in zip(xx, aa)) + ")")
    measured = "; ".join(parts) + _left_out(ds)
    if n_tested == 0:
        return {"claim": claim, "measured": measured, "verdict": "not measurable at this scale"}
    return {"claim": claim, "measured": measured, "verdict": "holds" if ok_all else "does not hold"}


def claims_5(ds: xr.Dataset) -> list[dict[str, str]]:
    """Claims of Fig. 5 (avgpower)."""
    return [claim_auc_grows(ds, "avgpower"), claim_uncontrolled_more_informative(ds, "avgpower")]


def claims_A8(ds: xr.Dataset) -> list[dict[str, str]]:
    """Claims of Fig. A8 (maxpeak)."""
    return [claim_uncontrolled_more_informative(ds, "maxpeak"), claim_maxpeak_interior_max(ds)]


def claims_sec33(ds: xr.Dataset) -> list[dict[str, str]]:
    """All three claims of Sec. 3.3 / SI on EWS: AUC grows with n_c (avgpower), uncontrolled cells
    are more informative (avgpower), maxpeak AUC has an interior maximum near n_c = 0.8."""
    return [claim_auc_grows(ds, "avgpower"), claim_uncontrolled_more_informative(ds, "avgpower"),
            claim_maxpeak_interior_max(ds)]
