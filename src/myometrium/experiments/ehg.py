"""The paper's two EHG predictions put to the test with the virtual electrohysterogram.

**EHG1 -- undersampled clusters.** Noisy runs just above the phase boundary (the setting of
Fig. 2d: sigma = 0.05, alpha = alpha_c(n_c) + 0.01, D = 1) carry wave clusters whose sizes have
a heavy tail. The same runs are watched by n x n electrode grids covering the lattice (n = 4, 8,
16 where n <= L, and n = L: one electrode over every site, the full resolution), sampled at 20 Hz
(the term-preterm rate; one sample per model time unit at the default scale). From the electrode
signals alone, events are detected per electrode and joined into space-time clusters over the
grid (:func:`myometrium.analysis.ehg_features.electrode_event_clusters`); the power-law tail fit
of their sizes (:func:`myometrium.analysis.tails.fit_power_law_tail`) is set against the lattice's
own wave-cluster exponent (:class:`myometrium.analysis.wave_clusters.WaveClusterObserver`, the
paper's definition). The question: which electrode density recovers the exponent within its error?
Electrode cluster sizes count electrode-samples (one sample per 10 steps at 20 Hz), the lattice's
site-steps: the units differ, a power-law exponent does not depend on them.

**EHG2 -- structured control and fundal sentinels.** The controlled fraction varies along the
fundus-cervix axis (``TissueParams.nc_gradient``: n_c(y) from nc - g/2 at the fundal edge to
nc + g/2 at the cervical edge). The transition and null ensembles of Fig. 5 (ramps of alpha from
alpha_c + 0.2 to alpha_c, and from alpha_c + 0.6 to alpha_c + 0.4, alpha_c the uniform tissue's
boundary at the mean n_c) are recorded by the Icelandic 4 x 4 grid at 200 Hz (one sample a step,
so the sentinel's windows are Fig. 5's windows), with 10 uV of measurement noise and 16-bit
quantisation. The sentinel (rolling ``avgpower`` / ``maxpeak`` + Kendall tau_K) runs on every
electrode, and its AUC over the two ensembles is mapped over the grid, evaluated at the end of the
ramp and earlier (the sentinel run on the windows up to 50 % and 75 % of the ramp): do electrodes
over the weakly controlled (fundal) rows warn earlier and better? A second tissue has the
paper's uniform n_c and a mosaic of progesterone resistance instead: continuous gain
sensitivities alpha_i = alpha s_i, s_i lognormal with mean 1 and coefficient of variation
``mosaic_cv`` (:class:`~myometrium.params.ControlMapParams`), drawn per member; its AUC map
(``auc_mosaic``) asks whether continuous sensitivities without an axis single out any electrode.

Scale
-----
The tissue is a 96 mm square at every L (``mm_per_site = 96 / L``: 1.5 mm at L = 64, the default
scale), so the layouts keep their physical size and the lattice's resolution changes. Electrode
height 10 mm.

* ``tiny``: EHG1 at the tiny phase boundary's L = 8, one run of 3,000 steps; EHG2 at L = 8, 4
  members per class, the tiny EWS ramp. Seconds.
* ``quick``: EHG1 at L = 20 (the quick boundary), 4 runs of 16,000 steps (T_eq = 4,000); EHG2 at
  L = 16, 16 members per class, the quick EWS ramp (N_burn 500, N_ramp 10,000, N_win 1,024,
  stride 128). Measured on the shared 2-core machine under a load of ~8, phase boundary cached:
  EHG1 26 s with half its runs cached (from scratch ~35 s), EHG2 15 s with half its trajectories
  cached (~25 s from scratch).
* ``paper``: EHG1 at L = 64, 10 runs of 327,680 steps; EHG2 at L = 64 with the paper's ramp, 100
  members per class.

References
----------
Ferro, Somazzi & Sornette, Sec. 3.1 (Fig. 2d), Sec. 3.3 (Fig. 5), Eq. (2) remark and the
Discussion (4 x 4 EHG grids; fundal sentinels).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import xarray as xr

from ..analysis.tails import fit_power_law_tail
from .base import FigureSpec, Profile, RunContext, lazy

__all__ = ["FIGURES", "FundalSetup", "UndersamplingSetup", "compute_fundal", "compute_undersampling",
           "fundal_task", "undersampling_task"]

#: the physical side of the tissue at every L (mm)
TISSUE_MM = 96.0
Z_MM = 10.0


@dataclass(frozen=True)
class UndersamplingSetup:
    nc: float = 0.7
    M: int = 10
    steps: int = 327_680
    eq: int = 163_840
    threshold: float = 0.05
    fs: float = 20.0
    k: float = 3.0
    sigma: float = 0.05
    delta: float = 0.01


def undersampling_setup(profile: Profile) -> UndersamplingSetup:
    return profile.pick(UndersamplingSetup(M=1, steps=3000, eq=1000),
                        UndersamplingSetup(M=4, steps=16_000, eq=4000),
                        UndersamplingSetup())


def _grids(L: int) -> list[int]:
    return sorted({n for n in (4, 8, 16) if n < L} | {L})


def _hist(x: np.ndarray) -> tuple[list[int], list[int]]:
    u, c = np.unique(np.asarray(x, dtype=np.int64), return_counts=True)
    return u.tolist(), c.tolist()


def undersampling_task(a: dict) -> xr.Dataset:
    """One noisy run near the boundary: lattice wave clusters and electrode clusters per grid."""
    from ..analysis.ehg_features import electrode_event_clusters
    from ..analysis.wave_clusters import WaveClusterObserver
    from ..engine import simulate
    from ..instruments.ehg import EHGObserver, PhysicalScale, lattice_grid
    from ..params import ControlParams, IntegrationParams, NoiseParams, SimulationConfig, TissueParams

    L = int(a["L"])
    cfg = SimulationConfig(tissue=TissueParams(L=L, D=1.0, nc=float(a["nc"])),
                           control=ControlParams(alpha=float(a["alpha"])), noise=NoiseParams(sigma=float(a["sigma"])),
                           integration=IntegrationParams(steps=int(a["steps"]), equilibration=int(a["eq"])),
                           seed=int(a["seed"]))
    scale = PhysicalScale(mm_per_site=TISSUE_MM / L)
    grids = [int(n) for n in a["grids"]]
    obs = [EHGObserver(lattice_grid(n, L, scale, Z_MM), fs=float(a["fs"]), scale=scale, name=f"grid{n}")
           for n in grids]
    wc = WaveClusterObserver(float(a["threshold"]))
    ds = simulate(cfg, member_ids=[int(a["m"])], observers=[wc, *obs])
    lat = ds["wave_cluster_size"].values[0, 0, : int(ds["wave_n_clusters"].values[0, 0])]
    out = {"lattice": _hist(lat)}
    rates = []
    ext = {}
    for n, o in zip(grids, obs):
        steps = ds[f"grid{n}_sample_step"].values
        start = int(np.searchsorted(steps, int(a["eq"]), side="right"))
        ev = electrode_event_clusters(ds[f"grid{n}_potential"].values[0], (n, n), o.stride * cfg.integration.dt,
                                      k=float(a["k"]), start=start)
        out[f"grid{n}"] = _hist(ev["sizes"])
        ext[f"grid{n}"] = _hist(ev["extents"])
        dur_s = (steps.size - start) / float(a["fs"])
        rates.append(float(ev["events_per_electrode"].mean() / dur_s * 60.0))
    width = max(len(v[0]) for v in list(out.values()) + list(ext.values())) or 1
    names = list(out)
    SV = np.zeros((len(names), width), np.int64)
    SC = np.zeros_like(SV)
    EV = np.zeros((len(grids), width), np.int64)
    EC = np.zeros_like(EV)
    for i, k in enumerate(names):
        SV[i, : len(out[k][0])], SC[i, : len(out[k][1])] = out[k]
    for i, n in enumerate(grids):
        EV[i, : len(ext[f"grid{n}"][0])], EC[i, : len(ext[f"grid{n}"][1])] = ext[f"grid{n}"]
    return xr.Dataset(
        {"size_value": (("source", "k"), SV), "size_count": (("source", "k"), SC),
         "extent_value": (("grid", "k"), EV), "extent_count": (("grid", "k"), EC),
         "events_per_min": (("grid",), rates)},
        coords={"source": names, "grid": grids},
        attrs={"wall_s": float(ds.attrs["wall_s"])},
    )


def _pool(res: list[xr.Dataset], var_v: str, var_c: str, dim: str, key) -> np.ndarray:
    vals = []
    for r in res:
        v = r[var_v].sel({dim: key}).values
        c = r[var_c].sel({dim: key}).values
        vals.append(np.repeat(v[c > 0], c[c > 0]))
    return np.concatenate(vals) if vals else np.zeros(0, np.int64)


def compute_undersampling(profile: Profile, ctx: RunContext) -> xr.Dataset:
    """EHG1 data: tail exponents of the lattice's wave clusters and of the electrode clusters."""
    from ..runtime import Task, run_tasks
    from .noise import boundary_alpha, scale

    su = undersampling_setup(profile)
    sc = scale(profile)
    bd = boundary_alpha(profile, ctx)
    ncb = bd["nc_boundary"].values
    acm = bd["alpha_c_mean"].values
    ok = np.isfinite(acm)
    j = int(np.flatnonzero(ok)[np.argmin(np.abs(ncb[ok] - su.nc))])
    nc, alpha = float(ncb[j]), float(round(acm[j] + su.delta, 10))
    L = int(sc.L)
    grids = _grids(L)
    base = {"L": L, "nc": nc, "alpha": alpha, "sigma": su.sigma, "steps": su.steps, "eq": su.eq, "seed": sc.seed,
            "threshold": su.threshold, "fs": su.fs, "k": su.k, "grids": grids}
    res = run_tasks([Task(undersampling_task, dict(base, m=m), name=f"EHG1 run {m}") for m in range(su.M)], ctx,
                    label="EHG undersampling")
    sources = ["lattice"] + [f"grid{n}" for n in grids]
    fit = {k: np.full(len(sources), np.nan) for k in ("alpha", "sigma", "xmin", "n_tail", "n", "largest")}
    ccdf_x, ccdf_y = [], []
    for i, s in enumerate(sources):
        x = _pool(res, "size_value", "size_count", "source", s)
        f = fit_power_law_tail(x, rng=i)
        fit["alpha"][i], fit["sigma"][i], fit["xmin"][i] = f.alpha, f.sigma, f.xmin
        fit["n_tail"][i], fit["n"][i] = f.n_tail, f.n
        fit["largest"][i] = x.max() if x.size else 0
        u = np.unique(x)
        ccdf_x.append(u)
        ccdf_y.append(np.array([(x >= v).mean() for v in u]))
    width = max([u.size for u in ccdf_x] + [1])
    CX = np.full((len(sources), width), np.nan)
    CY = np.full_like(CX, np.nan)
    for i in range(len(sources)):
        CX[i, : ccdf_x[i].size], CY[i, : ccdf_y[i].size] = ccdf_x[i], ccdf_y[i]
    ext_mean = []
    for n in grids:
        e = _pool(res, "extent_value", "extent_count", "grid", n)
        ext_mean.append(float(e.mean()) if e.size else np.nan)
    rate = [float(np.mean([r["events_per_min"].sel(grid=n).values for r in res])) for n in grids]
    return xr.Dataset(
        {"tail_alpha": ("source", fit["alpha"], {"long_name": "power-law exponent of P(C) above x_min"}),
         "tail_sigma": ("source", fit["sigma"]), "tail_xmin": ("source", fit["xmin"]),
         "tail_n": ("source", fit["n_tail"]), "n_clusters": ("source", fit["n"]),
         "largest": ("source", fit["largest"], {"long_name": "largest cluster size"}),
         "ccdf_x": (("source", "rank"), CX), "ccdf_y": (("source", "rank"), CY),
         "mean_extent": ("grid", ext_mean, {"long_name": "mean number of electrodes a cluster covers"}),
         "events_per_min": ("grid", rate, {"long_name": "events per electrode per minute"})},
        coords={"source": sources, "grid": grids,
                "electrodes_per_side": ("source", [L] + grids)},
        attrs={"L": L, "nc": nc, "alpha": alpha, "sigma": su.sigma, "M": su.M, "steps": su.steps, "eq": su.eq,
               "threshold": su.threshold, "fs": su.fs, "k": su.k, "z_mm": Z_MM, "mm_per_site": TISSUE_MM / L,
               "profile": profile.name},
    )


# ----------------------------------------------------------------------------- EHG2


@dataclass(frozen=True)
class FundalSetup:
    L: int = 64
    nc: float = 0.7
    gradient: float = 0.4
    members: int = 100
    dt: float = 0.1
    n_burn: int = 2_000
    n_ramp: int = 40_000
    window: int = 4_096
    stride: int = 512
    sigma: float = 0.05
    noise_mV: float = 0.01
    fs: float = 200.0
    fractions: tuple[float, ...] = (0.5, 0.75, 1.0)
    mosaic_cv: float = 0.5


def fundal_setup(profile: Profile) -> FundalSetup:
    return profile.pick(
        FundalSetup(L=8, members=4, n_burn=500, n_ramp=1_500, window=256, stride=64),
        FundalSetup(L=16, members=16, n_burn=500, n_ramp=10_000, window=1_024, stride=128),
        FundalSetup(),
    )


def fundal_task(a: dict) -> xr.Dataset:
    """One ramped trajectory of the gradient tissue (or, with ``a["tissue"] == "mosaic"``, of the
    uniform tissue with lognormal gain sensitivities of CV ``a["mosaic_cv"]``) recorded by the
    Icelandic grid: the sentinel's metric curves per electrode."""
    from ..analysis.ehg_features import sentinel
    from ..engine import simulate
    from ..instruments.ehg import Acquisition, EHGObserver, PhysicalScale, acquire, make_layout
    from ..params import (BurnInRamp, ControlMapParams, IntegrationParams, NoiseParams, SimulationConfig,
                          TissueParams)

    L = int(a["L"])
    sched = BurnInRamp(alpha_start=float(a["alpha_start"]), alpha_stop=float(a["alpha_stop"]),
                       t_burn=int(a["n_burn"]) * float(a["dt"]), t_ramp=int(a["n_ramp"]) * float(a["dt"]))
    mosaic = a.get("tissue", "gradient") == "mosaic"
    cmap = (ControlMapParams(sensitivity="lognormal", sensitivity_cv=float(a["mosaic_cv"])) if mosaic
            else ControlMapParams())
    cfg = SimulationConfig(tissue=TissueParams(L=L, D=1.0, nc=float(a["nc"]),
                                               nc_gradient=0.0 if mosaic else float(a["gradient"])),
                           noise=NoiseParams(sigma=float(a["sigma"])),
                           integration=IntegrationParams(dt=float(a["dt"]), steps=int(a["n_burn"]) + int(a["n_ramp"])),
                           schedule=sched, seed=int(a["seed"]), control_map=cmap)
    scale = PhysicalScale(mm_per_site=TISSUE_MM / L)
    lay = make_layout("icelandic-4x4", L, scale, z_mm=Z_MM)
    obs = EHGObserver(lay, fs=float(a["fs"]), scale=scale)
    ds = simulate(cfg, member_ids=[int(a["m"])], observers=[obs])
    sig = acquire(obs.result().assign_coords(member=[int(a["m"])]),
                  Acquisition(noise_mV=float(a["noise_mV"]), seed=int(a["seed"])), lay)
    k = obs.stride
    sen = sentinel(sig["ehg"].values[0], int(a["window"]) // k, int(a["stride"]) // k)
    ends = (sen["window_start"].values + int(a["window"]) // k) * k  # last step of each window, +1
    return xr.Dataset({"metric": (("electrode", "window", "kind"), sen["metric"].values)},
                      coords={"kind": sen["kind"].values, "window_end_step": ("window", ends)},
                      attrs={"wall_s": float(ds.attrs["wall_s"])})


def _fundal_auc(res: list[xr.Dataset], fs_: FundalSetup, electrodes: list[str]):
    """The metrics, Kendall tau (cls, member, electrode, kind, fraction) and the classifier's
    evaluation of one tissue's trajectories (``res`` in class-major order)."""
    from ..analysis.ews import evaluate_classifier, kendall_tau
    from .ews import CLASSES

    met = np.stack([r["metric"].values for r in res]).reshape((2, fs_.members) + res[0]["metric"].shape)
    ends = res[0]["window_end_step"].values
    starts = ends - fs_.window
    ramp = np.flatnonzero(starts >= fs_.n_burn)
    taus = []
    for f in fs_.fractions:
        last = fs_.n_burn + f * fs_.n_ramp
        sel = ramp[ends[ramp] <= last + 1e-9]
        taus.append(kendall_tau(met[:, :, :, sel, :], axis=3) if sel.size >= 2 else
                    np.full(met.shape[:3] + met.shape[4:], np.nan))
    tau = np.stack(taus, axis=-1)  # cls, member, electrode, kind, fraction
    da = xr.DataArray(tau, dims=("cls", "member", "electrode", "kind", "fraction"),
                      coords={"cls": list(CLASSES), "member": np.arange(fs_.members),
                              "electrode": electrodes, "kind": list(res[0]["kind"].values),
                              "fraction": list(fs_.fractions)})
    return met, ends, da, evaluate_classifier(da)


def compute_fundal(profile: Profile, ctx: RunContext) -> xr.Dataset:
    """EHG2 data: sentinel AUC per electrode of the 4 x 4 grid over a fundus-cervix gradient of n_c
    (``auc``) and over a uniform tissue with a lognormal mosaic of gain sensitivities
    (``auc_mosaic``)."""
    from ..instruments.ehg import PhysicalScale, make_layout
    from ..params import TissueParams
    from ..runtime import Task, run_tasks
    from ..tissue import controlled_fraction_profile
    from .ews import CLASSES, OFFSETS, resolve_alpha_c

    fs_ = fundal_setup(profile)
    ac = resolve_alpha_c(profile, ctx, (fs_.nc,))[fs_.nc]
    tasks = []
    for tissue in ("gradient", "mosaic"):
        for ci, cls in enumerate(CLASSES):
            a0, a1 = OFFSETS[cls]
            for m in range(fs_.members):
                args = {k: v for k, v in asdict(fs_).items() if k not in ("members", "fractions", "mosaic_cv")}
                args.update(alpha_start=round(ac + a0, 12), alpha_stop=round(ac + a1, 12), seed=7_000 + ci, m=m, cls=cls)
                if tissue == "mosaic":  # the gradient tissue's task arguments (its store keys) stay as they were
                    args.update(tissue="mosaic", mosaic_cv=fs_.mosaic_cv)
                tasks.append(Task(fundal_task, args, name=f"EHG2 {tissue} {cls} #{m}"))
    res = run_tasks(tasks, ctx, label="EHG fundal sentinels")
    half = len(res) // 2
    lay = make_layout("icelandic-4x4", fs_.L, PhysicalScale(mm_per_site=TISSUE_MM / fs_.L), z_mm=Z_MM)
    met, ends, da, ev = _fundal_auc(res[:half], fs_, list(lay.electrodes))
    met_m, _, da_m, ev_m = _fundal_auc(res[half:], fs_, list(lay.electrodes))
    prof = controlled_fraction_profile(TissueParams(L=fs_.L, nc=fs_.nc, nc_gradient=fs_.gradient))
    row_of_site = np.minimum((lay.xy_mm[:, 1] / (TISSUE_MM / fs_.L)).astype(int), fs_.L - 1)
    mosaic = {"long_name": f"mosaic tissue: uniform n_c, lognormal gain sensitivities (CV {fs_.mosaic_cv:g})"}
    return xr.Dataset(
        {"auc": ev["auc"], "fnr_at_fpr": ev["fnr_at_fpr"], "tau": da,
         "auc_mosaic": ev_m["auc"].assign_attrs(mosaic), "fnr_at_fpr_mosaic": ev_m["fnr_at_fpr"],
         "tau_mosaic": da_m,
         "nc_under": ("electrode", prof[row_of_site], {"long_name": "n_c(y) of the row under the electrode"}),
         "grid_row": ("electrode", np.repeat(np.arange(4), 4)), "grid_col": ("electrode", np.tile(np.arange(4), 4)),
         "metric": (("cls", "member", "electrode", "window", "kind"), met),
         "metric_mosaic": (("cls", "member", "electrode", "window", "kind"), met_m)},
        coords={"window_end_step": ("window", ends)},
        attrs={"L": fs_.L, "nc": fs_.nc, "gradient": fs_.gradient, "alpha_c": ac, "members": fs_.members,
               "n_burn": fs_.n_burn, "n_ramp": fs_.n_ramp, "window_steps": fs_.window, "stride_steps": fs_.stride,
               "sigma": fs_.sigma, "noise_mV": fs_.noise_mV, "fs": fs_.fs, "z_mm": Z_MM,
               "mm_per_site": TISSUE_MM / fs_.L, "mosaic_cv": fs_.mosaic_cv, "profile": profile.name},
    )


FIGURES = {
    "EHG1": FigureSpec("EHG1", "Virtual EHG: cluster-size exponent from 4x4 ... full-resolution electrode grids "
                       "against the lattice's (noisy runs at alpha_c + 0.01)", compute_undersampling,
                       lazy("plotting.ehg", "plot_undersampling"),
                       lazy("claims.ehg", "claims_EHG1"), depends=("2a",)),
    "EHG2": FigureSpec("EHG2", "Virtual EHG: sentinel AUC per electrode of the 4x4 grid over a fundus-cervix "
                       "gradient of n_c and over a mosaic of gain sensitivities", compute_fundal,
                       lazy("plotting.ehg", "plot_fundal"), lazy("claims.ehg", "claims_EHG2"), depends=("2a",)),
}
