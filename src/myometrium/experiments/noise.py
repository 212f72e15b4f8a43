"""Fig. 2c (control effort over the (n_c, alpha) plane) and Fig. 2d (wave-cluster CCDFs near the
phase boundary), the stochastic results of Sec. 3.1, at D = 1 and sigma = 0.05.

What each figure dataset holds
------------------------------
* **2c** ``mu_bar`` (nc, alpha, realisation): the control effort of Eq. (6) over the window
  (T_eq, T] of noisy runs on a grid; ``mu_bar_mean`` its mean over realisations, ``f_o_mean`` the
  fraction of sites whose power exceeds p_th (with noise every site fluctuates, so f_o is ~1
  everywhere and is kept only as a diagnostic). The deterministic boundary ``alpha_c_mean``
  (nc_boundary) comes from :func:`myometrium.experiments.phase_boundary.boundary` (same L, same
  tissues); ``mu_bar_boundary`` (nc_boundary) is the effort measured *on* the boundary, at
  alpha = alpha_c(n_c) + delta, which is what "a strategy with large n_c and low alpha costs less"
  compares.
* **2d** for every n_c of the boundary that some alpha suppresses, M noisy runs at
  alpha = alpha_c(n_c; D = 1) + delta (delta = 0.01 as in the paper; alpha_c is the realisation
  mean, as the paper's curve), wave clusters counted over (T_eq, T] by
  :class:`~myometrium.analysis.wave_clusters.WaveClusterObserver` for several activity thresholds
  at once; pooled size histograms ``size_count`` (nc, activity_threshold, size) of the avalanches
  -- clusters that neither span the lattice nor last the whole window (those, ``n_giant``, are
  counted apart: :mod:`myometrium.analysis.tails`, "Two populations"), in realisations that do not
  run below their own deterministic alpha_c (those oscillate; their clusters, ``n_oscillating``,
  are counted apart too: :func:`clusters_near_boundary`) -- and per-curve power-law
  tail fits over [``tail_xmin``, ``tail_xmax``] (``tail_alpha``, ``tail_sigma``, ``tail_n``,
  normalised likelihood ratios ``R_truncated``/``p_truncated``, ``R_lognormal``/``p_lognormal``,
  ``R_exponential``/``p_exponential``, and ``bic_<law>`` for the four laws). Sizes C are numbers
  of site-time points at the integration step (dt = 0.1). ``alpha_c_own`` holds each realisation's
  own deterministic alpha_c, so one can see which runs sit below their own boundary.

Scales (``Profile``). L is the phase boundary's L for the same profile
(``phase_boundary.scale(profile).L``: 8 / 20 / 64 at the time of writing), so that alpha_c belongs to the
same lattice and the same tissue realisations (same seed).
--------------------------------------------------------------------------------------------------
* ``tiny``: 2c on n_c in {0.3, 0.7, 1.0} x alpha in {0, 0.2, 0.4}, 1,000 steps; 2d with 1
  realisation of 3,000 steps, thresholds {0.04, 0.05, 0.06} -- seconds of simulation.
* ``quick``: 2c on n_c = 0.1 .. 1.0 (step 0.1) x alpha = 0 .. 0.8 (step 0.05), 170 points,
  1 realisation each, T = 4,000 steps (400 time units, T_eq = 200), plus 2 realisations on the
  boundary per n_c; 2d with M = 4 realisations of 20,000 steps (T_eq = 4,000: 1,600 time units of
  clusters per run) per boundary n_c, thresholds {0.03, 0.04, 0.05, 0.06, 0.08}, and the
  own-boundary variant at threshold 0.05. At L = 20: 2.7e8 site-steps for 2c, 2 x 1.5e8 for 2d,
  plus 36 tail fits (1-4 s each). Labelling the wave clusters at 5 thresholds
  (:class:`~myometrium.analysis.wave_clusters.WaveClusterObserver`, compiled labeller) adds
  0.5-1.1 times the kernel's time to a task, the scipy labeller 6.5-8 times (L = 64, one thread,
  CPU time of 12,000 steps with T_eq = 4,000: 0.51 s of simulation alone; with the compiled
  observer 0.77 s for a realisation past its own boundary, 1.07 s for one still oscillating; with
  the scipy one 3.82 s and 4.60 s; ``benchmarks/wave_clusters.py``, BENCHMARKS.md; 2-core AMD
  EPYC, shared and loaded). Measured on that machine under a load of ~10
  (so 4-5 times slower than idle cores), with the scipy labeller: 2c 90 s, 2d 240 s. The
  boundary itself (shared with Fig. 2a, cached in the store) is not counted.
* ``paper``: L = 64 and the paper's window, T = 2^15 time units = 327,680 steps (T_eq = T/2);
  2c on the same (n_c, alpha) grid, 1 realisation per point (the paper does not state its number);
  2d with M = 10 realisations per n_c (as the boundary), all thresholds: about 0.3-0.6 CPU-hours
  of labelling for ~180 runs with the compiled labeller (3.4-4.3 with the scipy one).

References
----------
Ferro, Somazzi & Sornette, Sec. 3.1, Eq. (6), Fig. 2c-d.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import xarray as xr

from ..analysis.tails import CANDIDATES, fit_power_law_tail
from ..analysis.wave_clusters import DEFAULT_TAU_MEAN, DEFAULT_THRESHOLD, WaveClusterObserver
from ..errors import ParameterError
from ..params import ControlParams, IntegrationParams, NoiseParams, SimulationConfig, TissueParams
from .base import FigureSpec, Profile, RunContext, lazy, run

__all__ = [
    "FIGURES",
    "FIT_MAX_POINTS",
    "Scale",
    "boundary_alpha",
    "cluster_task",
    "clusters_near_boundary",
    "compute_2c",
    "compute_2d",
    "effort_map",
    "effort_task",
    "scale",
    "scale_dict",
    "tail_fit_task",
]


@dataclass(frozen=True)
class Scale:
    """Sizes of one profile (all of it enters the task keys)."""

    L: int
    nc_grid: tuple[float, ...]
    alpha_grid: tuple[float, ...]
    M_effort: int
    steps_effort: int
    eq_effort: int
    M_clusters: int
    steps_clusters: int
    eq_clusters: int
    thresholds: tuple[float, ...] = (0.03, 0.04, 0.05, 0.06, 0.08)
    threshold: float = DEFAULT_THRESHOLD
    tau_mean: float = DEFAULT_TAU_MEAN
    sigma: float = 0.05
    D: float = 1.0
    dt: float = 0.1
    delta: float = 0.01
    seed: int = 20260101  # the phase boundary's seed: realisation m is the same tissue in both


def _grid(lo: float, hi: float, step: float) -> tuple[float, ...]:
    return tuple(float(x) for x in np.round(np.arange(lo, hi + 0.5 * step, step), 10))


def scale(profile: Profile) -> Scale:
    """The :class:`Scale` of ``profile`` (see the module docstring)."""
    from . import phase_boundary as pb

    pbs = pb.scale(profile)
    return profile.pick(
        Scale(L=pbs.L, nc_grid=(0.3, 0.7, 1.0), alpha_grid=(0.0, 0.2, 0.4), M_effort=1, steps_effort=1000,
              eq_effort=500, M_clusters=1, steps_clusters=3000, eq_clusters=1000,
              thresholds=(0.04, 0.05, 0.06), seed=pbs.seed),
        Scale(L=pbs.L, nc_grid=_grid(0.1, 1.0, 0.1), alpha_grid=_grid(0.0, 0.8, 0.05), M_effort=1,
              steps_effort=4000, eq_effort=2000, M_clusters=4, steps_clusters=16_000, eq_clusters=4000,
              seed=pbs.seed),
        Scale(L=pbs.L, nc_grid=_grid(0.1, 1.0, 0.1), alpha_grid=_grid(0.0, 0.8, 0.05), M_effort=1,
              steps_effort=327_680, eq_effort=163_840, M_clusters=10, steps_clusters=327_680,
              eq_clusters=163_840, seed=pbs.seed),
    )


def _config(a: dict) -> SimulationConfig:
    return SimulationConfig(
        tissue=TissueParams(L=int(a["L"]), D=float(a["D"]), nc=float(a["nc"])),
        control=ControlParams(alpha=float(a["alpha"])),
        noise=NoiseParams(sigma=float(a["sigma"])),
        integration=IntegrationParams(dt=float(a["dt"]), steps=int(a["steps"]), equilibration=int(a["eq"])),
        seed=int(a["seed"]),
        members=int(a["M"]),
    )


# ----------------------------------------------------------------------------- tasks


def effort_task(a: dict) -> xr.Dataset:
    """mu_bar (Eq. 6) and f_o of M noisy realisations at one (n_c, alpha) (one runtime task).

    ``a``: L, D, nc, alpha, sigma, dt, steps, eq, seed, M. Realisation k is member k of the run:
    tissue from ``(seed, k)`` (the phase boundary's realisation k) and noise key ``(seed, k)``, the
    same at every grid point (common random numbers: the map is smooth in alpha and n_c).
    """
    from ..engine import simulate

    cfg = _config(a)
    ds = simulate(cfg)
    return xr.Dataset(
        {
            "mu_bar": (("realisation",), ds["mu_bar"].values, {"long_name": "control effort (Eq. 6)"}),
            "f_o": (("realisation",), ds["f_o"].values, {"long_name": "fraction of sites with p_i > p_th"}),
        },
        coords={"realisation": np.arange(cfg.members)},
        attrs={"wall_s": float(ds.attrs["wall_s"]), "site_steps": int(ds.attrs["site_steps"])},
    )


def cluster_task(a: dict) -> xr.Dataset:
    """Wave-cluster size histograms of realisation ``m`` at (n_c, alpha) (one runtime task).

    ``a``: L, D, nc, alpha, sigma, dt, steps, eq, seed, m, thresholds, tau_mean. Returns
    ``size_value``/``size_count`` (activity_threshold, k): the distinct avalanche sizes and their
    counts (0-padded), ``n_clusters`` (all clusters), ``n_giant`` (those spanning the lattice or
    lasting the whole window, not in the histogram) and ``active_points`` per threshold, ``mu_bar``
    and ``f_o``.
    """
    from ..engine import simulate

    b = dict(a, M=1)
    cfg = _config(b)
    m = int(a["m"])
    obs = WaveClusterObserver(tuple(float(t) for t in a["thresholds"]), tau_mean=float(a["tau_mean"]))
    ds = simulate(cfg, member_ids=[m], observers=[obs])
    ths = ds["activity_threshold"].values
    vals, cnts, n_giant = [], [], []
    for k in range(ths.size):
        n = int(ds["wave_n_clusters"].values[0, k])
        aval = ~ds["wave_cluster_giant"].values[0, k, :n]
        n_giant.append(int(n - aval.sum()))
        u, c = np.unique(ds["wave_cluster_size"].values[0, k, :n][aval], return_counts=True)
        vals.append(u)
        cnts.append(c)
    width = max([v.size for v in vals] + [1])
    V = np.zeros((ths.size, width), dtype=np.int64)
    C = np.zeros((ths.size, width), dtype=np.int64)
    for k in range(ths.size):
        V[k, : vals[k].size] = vals[k]
        C[k, : cnts[k].size] = cnts[k]
    return xr.Dataset(
        {
            "size_value": (("activity_threshold", "k"), V),
            "size_count": (("activity_threshold", "k"), C),
            "n_clusters": (("activity_threshold",), ds["wave_n_clusters"].values[0]),
            "n_giant": (("activity_threshold",), np.asarray(n_giant, dtype=np.int64)),
            "active_points": (("activity_threshold",), ds["wave_active_points"].values[0]),
            "mu_bar": ((), float(ds["mu_bar"].values[0])),
            "f_o": ((), float(ds["f_o"].values[0])),
            "window_frames": ((), int(ds["wave_window_frames"].values[0])),
        },
        coords={"activity_threshold": ths},
        attrs={"wall_s": float(ds.attrs["wall_s"]), "site_steps": int(ds.attrs["site_steps"])},
    )


#: Largest number of pooled sizes given to one tail fit: above it a fixed-seed random subsample is
#: fitted. The lognormal comparison in ``powerlaw`` costs ~0.1 ms per point; 5e4 points keep a fit
#: under ~5 s while the exponent's standard error, (alpha - 1)/sqrt(n) ~ 0.006, stays far below the
#: differences between thresholds and n_c that Fig. 2d is about.
FIT_MAX_POINTS = 50_000


def tail_fit_task(a: dict) -> xr.Dataset:
    """Power-law tail fit of one pooled size histogram (one runtime task, so fits are cached and run
    in parallel). ``a``: values, counts (the histogram), max_points, seed."""
    x = np.repeat(np.asarray(a["values"], dtype=np.int64), np.asarray(a["counts"], dtype=np.int64))
    f = fit_power_law_tail(x, max_points=int(a["max_points"]), rng=int(a["seed"]))
    vals = {"tail_alpha": f.alpha, "tail_sigma": f.sigma, "tail_xmin": f.xmin, "tail_xmax": f.xmax,
            "tail_n": float(f.n_tail) if f.ok else np.nan, "tail_ks": f.ks,
            "R_truncated": f.vs_truncated[0], "p_truncated": f.vs_truncated[1],
            "R_lognormal": f.vs_lognormal[0], "p_lognormal": f.vs_lognormal[1],
            "R_exponential": f.vs_exponential[0], "p_exponential": f.vs_exponential[1],
            **{f"bic_{law}": b for law, b in zip(CANDIDATES, f.bic)}}
    return xr.Dataset({k: ((), float(v)) for k, v in vals.items()}, attrs={"n": f.n})


# ----------------------------------------------------------------------------- sweeps


def _common(sc: Scale) -> dict:
    return {"L": sc.L, "D": sc.D, "sigma": sc.sigma, "dt": sc.dt, "seed": sc.seed}


def effort_map(
    profile: Profile,
    ctx: RunContext,
    *,
    nc_grid=None,
    alpha_grid=None,
    sigma: float | None = None,
    L: int | None = None,
    M: int | None = None,
    steps: int | None = None,
) -> xr.Dataset:
    """mu_bar over the (n_c, alpha) grid (one task per grid point, M realisations in each).

    Returns ``mu_bar`` (nc, alpha, realisation), ``mu_bar_mean``, ``mu_bar_sd``, ``f_o_mean``.
    Overrides default to the profile's :class:`Scale`.
    """
    from ..runtime import Task

    sc = scale(profile)
    ncs = tuple(float(x) for x in (sc.nc_grid if nc_grid is None else nc_grid))
    als = tuple(float(x) for x in (sc.alpha_grid if alpha_grid is None else alpha_grid))
    if not ncs or not als:
        raise ParameterError("grid", "non-empty n_c and alpha grids", (len(ncs), len(als)))
    base = _common(sc)
    if sigma is not None:
        base["sigma"] = float(sigma)
    if L is not None:
        base["L"] = int(L)
    steps = sc.steps_effort if steps is None else int(steps)
    eq = sc.eq_effort if steps == sc.steps_effort else steps // 2
    M = sc.M_effort if M is None else int(M)
    tasks = [Task(effort_task, dict(base, nc=nc, alpha=al, steps=steps, eq=eq, M=M), name=f"effort nc={nc} a={al}")
             for nc in ncs for al in als]
    res = run(tasks, ctx, "effort map")
    it = iter(res)
    ds = xr.concat([xr.concat([next(it) for _ in als], dim="alpha") for _ in ncs], dim="nc")
    ds = ds.assign_coords(nc=list(ncs), alpha=list(als))
    ds = ds.assign(
        mu_bar_mean=ds["mu_bar"].mean("realisation"),
        mu_bar_sd=ds["mu_bar"].std("realisation", ddof=1) if M > 1 else ds["mu_bar"].mean("realisation") * np.nan,
        f_o_mean=ds["f_o"].mean("realisation"),
    )
    ds["mu_bar_mean"].attrs = {"long_name": "control effort mu_bar (Eq. 6), mean over realisations"}
    ds.attrs = {"L": base["L"], "D": sc.D, "sigma": base["sigma"], "steps": steps, "equilibration": eq, "M": M,
                "dt": sc.dt, "seed": sc.seed, "profile": profile.name}
    return ds


def boundary_alpha(profile: Profile, ctx: RunContext) -> xr.Dataset:
    """alpha_c(n_c; D = 1) of the phase-boundary experiment, renamed onto ``nc_boundary``."""
    from . import phase_boundary as pb

    b = pb.boundary(profile, ctx, D=1.0)
    out = xr.Dataset(
        {"alpha_c_mean": ("nc_boundary", b["alpha_c_mean"].values,
                          {"long_name": "deterministic phase boundary alpha_c(n_c; D=1), realisation mean"}),
         "alpha_c_sd": ("nc_boundary", b["alpha_c_sd"].values),
         "alpha_c_real": (("realisation_boundary", "nc_boundary"), b["alpha_c"].values)},
        coords={"nc_boundary": b["nc"].values.astype(float)},
        attrs={"boundary_L": int(b.attrs["L"]), "boundary_steps": int(b.attrs["steps"])},
    )
    return out


def compute_2c(profile: Profile, ctx: RunContext) -> xr.Dataset:
    """Fig. 2c: the effort map, the deterministic boundary, and mu_bar on the boundary."""
    from ..runtime import Task

    sc = scale(profile)
    ds = effort_map(profile, ctx)
    bd = boundary_alpha(profile, ctx)
    ok = np.isfinite(bd["alpha_c_mean"].values)
    ncs_b = bd["nc_boundary"].values[ok]
    acs = bd["alpha_c_mean"].values[ok]
    base = _common(sc)
    tasks = [Task(effort_task, dict(base, nc=float(nc), alpha=float(round(ac + sc.delta, 10)), steps=sc.steps_effort,
                                    eq=sc.eq_effort, M=max(sc.M_effort, 2)), name=f"effort on boundary nc={nc}")
             for nc, ac in zip(ncs_b, acs)]
    res = run(tasks, ctx, "effort on the boundary") if tasks else []
    mb = np.full(bd.sizes["nc_boundary"], np.nan)
    mb_sd = np.full(bd.sizes["nc_boundary"], np.nan)
    idx = np.flatnonzero(ok)
    for i, r in zip(idx, res):
        mb[i] = float(r["mu_bar"].mean())
        mb_sd[i] = float(r["mu_bar"].std(ddof=1)) if r.sizes["realisation"] > 1 else np.nan
    out = ds.merge(bd).assign(
        mu_bar_boundary=("nc_boundary", mb, {"long_name": "mu_bar at alpha = alpha_c(n_c) + delta"}),
        mu_bar_boundary_sd=("nc_boundary", mb_sd),
    )
    out.attrs.update(delta=sc.delta, M_boundary_effort=max(sc.M_effort, 2))
    return out


def clusters_near_boundary(
    profile: Profile,
    ctx: RunContext,
    *,
    nc_values=None,
    thresholds=None,
    alpha_ref: str = "mean",
    separate_oscillating: bool = True,
) -> xr.Dataset:
    """Fig. 2d data: pooled wave-cluster size histograms and tail fits per (n_c, threshold).

    Parameters
    ----------
    nc_values : sequence, optional
        Subset of the boundary's n_c grid (default: all n_c with a finite alpha_c).
    thresholds : sequence, optional
        Activity thresholds (default the profile's).
    alpha_ref : {"mean", "realisation"}
        ``"mean"`` (paper): alpha = mean alpha_c(n_c) + delta for every realisation;
        ``"realisation"``: each realisation at its own alpha_c^(m) + delta (only for m < M of the
        boundary).
    separate_oscillating : bool
        Set apart the realisations that run below their own deterministic boundary, alpha <
        alpha_c^(m) (or whose tissue no alpha of the boundary scan suppresses): their limit cycle
        is stable, so they oscillate whatever the noise, and their clusters are the recurring
        cycles of an oscillating patch -- at L = 20 ~5e3 site-steps each, on a quarter of the
        lattice, neither spanning it nor lasting the window -- which pooled with the avalanches
        make the CCDF's plateau from ~10 to ~1e4. Their clusters are counted in ``n_oscillating``
        and left out of the histograms and fits (default True; the paper does not say; only
        realisations with a known alpha_c^(m), m < M of the boundary, can be judged). With
        ``alpha_ref="realisation"`` no realisation is below its own boundary.
    """
    from ..runtime import Task

    if alpha_ref not in ("mean", "realisation"):
        raise ParameterError("alpha_ref", "'mean' or 'realisation'", alpha_ref)
    sc = scale(profile)
    ths = tuple(float(t) for t in (sc.thresholds if thresholds is None else thresholds))
    if sc.threshold not in ths:
        ths = tuple(sorted(ths + (sc.threshold,)))
    bd = boundary_alpha(profile, ctx)
    ncb = bd["nc_boundary"].values
    acm = bd["alpha_c_mean"].values
    finite = [float(n) for n, a in zip(ncb, acm) if math.isfinite(a)]
    ncs = finite if nc_values is None else [float(n) for n in nc_values]
    for n in ncs:
        if not any(abs(n - f) < 1e-9 for f in finite):
            raise ParameterError("nc_values", f"values of the boundary grid with a finite alpha_c: {finite}", n)
    if not ncs:
        raise ParameterError("nc", "at least one n_c of the boundary that some alpha suppresses", finite)
    Mb = bd.sizes["realisation_boundary"]
    M = sc.M_clusters if alpha_ref == "mean" else min(sc.M_clusters, Mb)
    base = _common(sc)
    tasks, where = [], []
    alphas, own = np.full((len(ncs), M), np.nan), np.full((len(ncs), M), np.nan)
    for i, nc in enumerate(ncs):
        j = int(np.argmin(np.abs(ncb - nc)))
        for m in range(M):
            own[i, m] = bd["alpha_c_real"].values[m, j] if m < Mb else np.nan
            ref = acm[j] if alpha_ref == "mean" else own[i, m]
            if not math.isfinite(ref):  # "realisation": this tissue is not suppressible, no boundary
                continue
            al = float(round(ref + sc.delta, 10))
            alphas[i, m] = al
            where.append((i, m))
            tasks.append(Task(cluster_task, dict(base, nc=nc, alpha=al, steps=sc.steps_clusters, eq=sc.eq_clusters,
                                                 m=m, thresholds=list(ths), tau_mean=sc.tau_mean),
                              name=f"clusters nc={nc} m={m}"))
    res = run(tasks, ctx, "wave clusters")
    osc = np.zeros((len(ncs), M), dtype=bool)  # below its own deterministic boundary (docstring)
    if separate_oscillating:
        for i, m in where:
            osc[i, m] = m < Mb and not alphas[i, m] >= own[i, m]  # a NaN alpha_c^(m): never suppressed
    per: list[list[xr.Dataset]] = [[] for _ in ncs]  # pooled into the avalanche histograms
    rest: list[list[xr.Dataset]] = [[] for _ in ncs]  # oscillating realisations, set apart
    mu_bar, f_o = np.full((len(ncs), M), np.nan), np.full((len(ncs), M), np.nan)
    for (i, m), r in zip(where, res):
        (rest if osc[i, m] else per)[i].append(r)
        mu_bar[i, m], f_o[i, m] = float(r["mu_bar"]), float(r["f_o"])

    # pool realisations: one histogram per (nc, threshold) on a common padded axis
    pooled_v, pooled_c = {}, {}
    for i in range(len(ncs)):
        for k, th in enumerate(ths):
            vs = np.concatenate([r["size_value"].values[k] for r in per[i]] + [np.zeros(0, np.int64)])
            cs = np.concatenate([r["size_count"].values[k] for r in per[i]] + [np.zeros(0, np.int64)])
            keep = cs > 0
            u, inv = np.unique(vs[keep], return_inverse=True)
            pooled_v[i, k] = u
            pooled_c[i, k] = np.bincount(inv, weights=cs[keep], minlength=u.size).astype(np.int64)
    width = max([v.size for v in pooled_v.values()] + [1])
    SV = np.zeros((len(ncs), len(ths), width), dtype=np.int64)
    SC = np.zeros_like(SV)
    fits = {k: np.full((len(ncs), len(ths)), np.nan) for k in
            ("tail_alpha", "tail_sigma", "tail_xmin", "tail_xmax", "tail_n", "tail_ks", "R_truncated", "p_truncated",
             "R_lognormal", "p_lognormal", "R_exponential", "p_exponential", *(f"bic_{c}" for c in CANDIDATES))}
    fit_tasks, fit_where = [], []
    for (i, k), u in pooled_v.items():
        SV[i, k, : u.size] = u
        SC[i, k, : u.size] = pooled_c[i, k]
        if u.size:
            fit_where.append((i, k))
            fit_tasks.append(Task(tail_fit_task, {"values": u.tolist(), "counts": pooled_c[i, k].tolist(),
                                                  "max_points": FIT_MAX_POINTS, "seed": 1000 * i + k},
                                  name=f"tail fit nc={ncs[i]} th={ths[k]}"))
    for (i, k), f in zip(fit_where, run(fit_tasks, ctx, "tail fits") if fit_tasks else []):
        for name, arr in fits.items():
            arr[i, k] = float(f[name])
    dims2 = ("nc", "activity_threshold")
    data = {
        "size_value": (("nc", "activity_threshold", "size"), SV,
                       {"long_name": "distinct avalanche sizes C (site-time points), 0-padded"}),
        "size_count": (("nc", "activity_threshold", "size"), SC, {"long_name": "number of clusters of that size"}),
        "n_clusters": (dims2, np.array([[sum(int(r["n_clusters"].values[k]) for r in per[i] + rest[i])
                                         for k in range(len(ths))] for i in range(len(ncs))])),
        "n_oscillating": (dims2, np.array([[sum(int(r["n_clusters"].values[k]) for r in rest[i])
                                            for k in range(len(ths))] for i in range(len(ncs))],
                                          dtype=np.int64).reshape(len(ncs), len(ths)),
                          {"long_name": "clusters of realisations below their own alpha_c (not in size_count)"}),
        "oscillating": (("nc", "realisation"), osc,
                        {"long_name": "realisation below its own deterministic alpha_c, set apart"}),
        "n_giant": (dims2, np.array([[sum(int(r["n_giant"].values[k]) for r in per[i]) for k in range(len(ths))]
                                     for i in range(len(ncs))], dtype=np.int64).reshape(len(ncs), len(ths)),
                    {"long_name": "clusters spanning the lattice or lasting the whole window (not in size_count)"}),
        "alpha": (("nc", "realisation"), alphas, {"long_name": "control gain of the run"}),
        "alpha_c_own": (("nc", "realisation"), own,
                        {"long_name": "deterministic alpha_c of the realisation's own tissue"}),
        "mu_bar": (("nc", "realisation"), mu_bar, {"long_name": "control effort (Eq. 6) of the run"}),
        "f_o": (("nc", "realisation"), f_o),
        "alpha_c_mean": ("nc", [float(acm[int(np.argmin(np.abs(ncb - n)))]) for n in ncs]),
    }
    for name, arr in fits.items():
        data[name] = (dims2, arr)
    ds = xr.Dataset(data, coords={"nc": ncs, "activity_threshold": list(ths), "realisation": np.arange(M)})
    ds.attrs = {"L": sc.L, "D": sc.D, "sigma": sc.sigma, "delta": sc.delta, "steps": sc.steps_clusters,
                "equilibration": sc.eq_clusters, "dt": sc.dt, "tau_mean": sc.tau_mean, "threshold": sc.threshold,
                "alpha_ref": alpha_ref, "M": M, "seed": sc.seed, "profile": profile.name,
                "window_frames": sc.steps_clusters - sc.eq_clusters}
    return ds


#: variables of the own-boundary variant copied into the Fig. 2d Dataset (suffix ``_own``)
_OWN_VARS = ("size_value", "size_count", "n_clusters", "n_giant", "n_oscillating", "alpha", "mu_bar", "tail_alpha",
             "tail_sigma",
             "tail_xmin", "tail_xmax", "tail_n", "R_lognormal", "p_lognormal", "R_exponential", "p_exponential")


def compute_2d(profile: Profile, ctx: RunContext) -> xr.Dataset:
    """Fig. 2d: CCDFs of wave-cluster sizes at alpha_c(n_c) + 0.01 with tail fits and thresholds.

    The paper's curve (every realisation at the *mean* alpha_c(n_c) + 0.01, all thresholds) plus,
    at the main threshold only, the variant with each realisation at its *own* alpha_c^(m) + 0.01
    (variables suffixed ``_own``, dims ``nc``, ``size_own``, ``realisation_own``): where alpha_c
    varies a lot between realisations (small n_c), the mean puts some tissues below their own
    deterministic boundary (oscillating) and others far above it, and the variant separates that
    effect from the n_c dependence.
    """
    sc = scale(profile)
    ds = clusters_near_boundary(profile, ctx)
    own = clusters_near_boundary(profile, ctx, thresholds=(sc.threshold,), alpha_ref="realisation")
    own = own.sel(activity_threshold=sc.threshold).drop_vars("activity_threshold")
    own = own[list(_OWN_VARS)].rename({"size": "size_own", "realisation": "realisation_own"})
    own = own.rename({v: f"{v}_own" for v in _OWN_VARS})
    own = own.reindex(nc=ds["nc"].values)
    return ds.merge(own).assign_attrs(M_own=int(own.sizes["realisation_own"]))


# ----------------------------------------------------------------------------- registry


def pooled_sizes(ds: xr.Dataset, nc: float, threshold: float | None, suffix: str = "") -> np.ndarray:
    """All wave-cluster sizes of one Fig. 2d curve (expanded from the stored histogram).

    ``suffix="_own"`` reads the own-boundary variant (one threshold; ``threshold`` ignored)."""
    d = ds.sel(nc=nc, method="nearest")
    if not suffix:
        d = d.sel(activity_threshold=threshold, method="nearest")
    v, c = d[f"size_value{suffix}"].values, d[f"size_count{suffix}"].values
    keep = c > 0
    return np.repeat(v[keep], c[keep])



FIGURES = {
    "2c": FigureSpec("2c", "Control effort mu_bar over (n_c, alpha) at D = 1, sigma = 0.05, with alpha_c(n_c)",
                     compute_2c, lazy("plotting.noise", "plot_2c"), lazy("claims.noise", "claims_2c"), depends=("2a",)),
    "2d": FigureSpec("2d", "CCDF of wave-cluster sizes at alpha_c(n_c) + 0.01, sigma = 0.05, with tail fits",
                     compute_2d, lazy("plotting.noise", "plot_2d"), lazy("claims.noise", "claims_2d"), depends=("2a",)),
}


def scale_dict(profile: Profile) -> dict:
    """The profile's scale as a plain dict (for reports)."""
    return asdict(scale(profile))
