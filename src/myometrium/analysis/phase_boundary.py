"""The static phase boundary: f_o, the critical gain alpha_c, f_o(alpha) curves and alpha_50.

Everything here works on the noiseless lattice of Eq. (1) at constant gain. The three pieces:

* **Metrics** (Eqs. 3-4): :func:`power_metrics` reads p_i, f_o(p_th) and mu_bar from a
  :func:`myometrium.engine.simulate` Dataset; :func:`classify` also honours the verdict of the
  early-stop observer below.
* **Early stopping**: :class:`SettleOrOscillate` is a stop criterion (``simulate(..., until=obs)``)
  that ends a member as soon as its full-length classification is decided (see its docstring for
  the two bounds it uses).
* **Critical gain**: :func:`critical_gain_bisection` finds alpha_c = the smallest alpha with f_o = 0 by a
  k-section that evaluates k gains of the bracket in one batched ``simulate`` call on the same
  :class:`~myometrium.tissue.Tissue`; :func:`fo_curve` evaluates f_o on an alpha grid and
  :func:`fit_logistic` fits f = 1 / (1 + exp(s (alpha - alpha_50))).

References
----------
Ferro, Somazzi & Sornette, Sec. 3.1 (Eqs. 3-4, Fig. 2a-b) and SI A2 (alpha_50, Figs. A5-A7).
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import xarray as xr

from ..engine import DEFAULT_P_TH, fraction_oscillating, simulate
from ..errors import ParameterError
from ..observers import AbstractObserver, RunInfo
from ..params import Constant, SimulationConfig
from ..tissue import Tissue
from ..validate import finite_real, int_at_least

__all__ = [
    "DEFAULT_P_TH",
    "VERDICT_NONE",
    "VERDICT_OSCILLATING",
    "VERDICT_SETTLED",
    "BisectionResult",
    "Evaluator",
    "Request",
    "SettleOrOscillate",
    "alpha50_per_realisation",
    "alpha50_pooled",
    "bisection_plan",
    "classify",
    "critical_gain_bisection",
    "critical_gain_from_linear",
    "drive",
    "fit_logistic",
    "fo_curve",
    "from_linear_plan",
    "logistic",
    "power_metrics",
    "run_gains",
    "run_gains_batched",
]

#: early-stop verdicts stored in ``es_verdict``
VERDICT_NONE = 0  # ran to the end (or stopped by something else): the engine's f_o is authoritative
VERDICT_SETTLED = 1  # every site provably below p_th over the full window: f_o = 0
VERDICT_OSCILLATING = 2  # at least one site provably above p_th ("any" mode) / all sites decided ("all")


# ----------------------------------------------------------------------------------- metrics


def power_metrics(ds: xr.Dataset, p_th: float = DEFAULT_P_TH) -> xr.Dataset:
    """p_i, f_o(p_th) and mu_bar of a simulate() Dataset (Eqs. 3-4), recomputed for any p_th.

    Parameters
    ----------
    ds : xarray.Dataset
        Output of :func:`myometrium.engine.simulate` (uses ``power`` and ``mu2_mean``, which hold
        the per-cell power of mean-removed V and the mean of mu^2 over the window (T_eq, T]).
    p_th : float
        Threshold on p_i above which a site counts as oscillating (default
        :data:`myometrium.engine.DEFAULT_P_TH` = 1e-5).

    Returns
    -------
    xarray.Dataset
        ``p`` (member, y, x), ``f_o`` (member) and ``mu_bar`` (member). Members whose window is empty
        (stopped before T_eq) get NaN.

    References
    ----------
    Paper, Eq. (3) (f_o = L^-2 sum_i H(p_i - p_th)) and Eq. (4) (mu_bar).
    """
    _check_pth(p_th)
    p = ds["power"].values
    empty = ~np.isfinite(p).all(axis=(-2, -1))
    f_o = np.where(empty, np.nan, fraction_oscillating(np.nan_to_num(p), p_th))
    mu_bar = ds["mu2_mean"].mean(dim=("y", "x")).values
    return xr.Dataset(
        {
            "p": (("member", "y", "x"), p, {"long_name": "per-cell power p_i over (T_eq, T]"}),
            "f_o": (("member",), f_o, {"long_name": "fraction of oscillating sites (Eq. 3)", "p_th": p_th}),
            "mu_bar": (("member",), mu_bar, {"long_name": "control effort (Eq. 4)"}),
        },
        coords={"member": ds["member"].values},
    )


def classify(ds: xr.Dataset, p_th: float = DEFAULT_P_TH) -> xr.Dataset:
    """Final f_o and oscillating flag per member, using the early-stop verdict where one was taken.

    A member stopped as *settled* by :class:`SettleOrOscillate` has f_o = 0; one stopped as
    *oscillating* gets the fraction of sites proven oscillating (exact in ``mode="all"``, a lower
    bound that is > 0 in ``mode="any"``); a member that ran to the end gets the engine's f_o.

    Returns
    -------
    xarray.Dataset
        ``f_o`` (member), ``oscillating`` (member, bool: f_o > 0), ``verdict`` (member, int).
    """
    f = power_metrics(ds, p_th)["f_o"].values.copy()
    verdict = np.zeros(f.shape, dtype=np.int64)
    if "es_verdict" in ds:
        verdict = ds["es_verdict"].values.astype(np.int64)
        if float(ds["es_verdict"].attrs.get("p_th", p_th)) != float(p_th):
            raise ParameterError("p_th", f"the p_th the stop criterion used ({ds['es_verdict'].attrs['p_th']:g})", p_th,
                                 "rerun with that p_th or without early stopping")
        f = np.where(verdict == VERDICT_SETTLED, 0.0, f)
        f = np.where(verdict == VERDICT_OSCILLATING, ds["es_f_o"].values, f)
    return xr.Dataset(
        {
            "f_o": (("member",), f, {"long_name": "fraction of oscillating sites (Eq. 3)", "p_th": p_th}),
            "oscillating": (("member",), f > 0),
            "verdict": (("member",), verdict),
        },
        coords={"member": ds["member"].values},
    )


def _check_pth(p_th: float) -> None:
    finite_real("p_th", p_th, lo=0.0, strict=True, allowed="a finite number > 0")


# ----------------------------------------------------------------------------- early stopping


class SettleOrOscillate(AbstractObserver):
    """Stop a member once its full-length classification (f_o = 0 or f_o > 0) is decided.

    V is sampled every ``stride`` steps and cut into blocks of ``block`` steps. Let N be the number of
    samples in the analysis window (T_eq, T], n1 <= N the number seen so far, and for site i let
    var1_i be the variance of its n1 window samples.

    *Oscillation is established* (a lower bound, rigorous): the window variance satisfies
    ``var_full >= (n1/N) var1`` (law of total variance: the between-part term is >= 0 and the
    unseen part's variance is >= 0). So once ``(n1/N) var1_i > safety * p_th`` site i will end
    with ``p_i > p_th`` whatever happens later.

    *Convergence to a fixed point* (an upper bound, valid while the observed geometric
    contraction persists -- exact asymptotically for a linearly stable fixed point): let r_ij be
    the range (max - min) of site i's samples in block j, the block's start sample included. If
    ``r_ij <= q_max r_i,j-1`` (or ``r_ij <= e_floor``, round-off level) for the last ``k`` blocks,
    and this contraction continues, every later sample stays within
    ``delta_i = max(r_ib, e_floor) q_max / (1 - q_max)`` of the current value c_i (geometric series).
    Because a variance is at most the mean square about any point,
    ``p_i <= [sum_past (V - c_i)^2 + (N - n1) delta_i^2] / N`` =: U_i. Site i is settled when it is
    contracting and ``U_i < p_th / safety``.

    ``mode="any"`` (enough for the bisection): a member stops as soon as one site is proven
    oscillating (f_o > 0) or every site is settled (f_o = 0). ``mode="all"`` (for f_o(alpha)
    curves): a member stops when every site is either proven oscillating or settled; its f_o is
    then the fraction of proven-oscillating sites.

    The sampling makes var1 and U_i estimates of the every-step quantities the engine uses; the
    factor ``safety`` (default 2) covers that. Choices: ``stride = 10`` steps (1 time unit, 1/40 of
    the oscillation period ~40 time units at the paper's parameters), ``block = 1000`` steps
    (2.5 periods, so the block range sees a whole cycle), ``k = 3``, ``q_max = 0.9``.

    Output variables: ``es_verdict`` (0 undecided, 1 settled, 2 oscillating), ``es_step`` (step of
    the decision, -1 if none) and ``es_f_o`` (fraction of sites proven oscillating at the decision).

    References
    ----------
    Paper, Sec. 3.1: p_i over [T_eq, T] and f_o (Eq. 3); this criterion only shortens runs whose
    f_o classification is already decided.
    """

    fields = ("V",)

    def __init__(
        self,
        p_th: float = DEFAULT_P_TH,
        mode: str = "any",
        stride: int = 10,
        block: int = 1000,
        k: int = 3,
        q_max: float = 0.9,
        safety: float = 2.0,
        e_floor: float = 1e-12,
    ):
        _check_pth(p_th)
        if mode not in ("any", "all"):
            raise ParameterError("mode", "'any' or 'all'", mode)
        for name, v in (("stride", stride), ("block", block), ("k", k)):
            int_at_least(name, v, 1)
        if block % stride:
            raise ParameterError("block", f"a multiple of stride={stride}", block)
        if not 0.0 < q_max < 1.0:
            raise ParameterError("q_max", "in (0, 1)", q_max)
        if not safety >= 1.0:
            raise ParameterError("safety", ">= 1", safety)
        if not e_floor >= 0.0:
            raise ParameterError("e_floor", ">= 0", e_floor)
        self.p_th, self.mode = float(p_th), mode
        self.stride, self.block, self.k = int(stride), int(block), int(k)
        self.q_max, self.safety, self.e_floor = float(q_max), float(safety), float(e_floor)

    def setup(self, info: RunInfo) -> None:
        super().setup(info)
        B, L = info.n_members, info.L
        s = self.stride
        self.N = info.steps // s - info.t_eq // s  # samples in (t_eq, steps]
        self._last = None  # (B, L, L) last sample seen
        self._bmin = np.zeros((B, L, L))
        self._bmax = np.zeros((B, L, L))
        self._ranges: list[np.ndarray] = []
        self._vref = None
        self._s1 = np.zeros((B, L, L))
        self._s2 = np.zeros((B, L, L))
        self._n1 = 0
        self.verdict = np.zeros(B, dtype=np.int64)
        self.step = np.full(B, -1, dtype=np.int64)
        self.fo = np.zeros(B)

    def update(self, first_step, data, active):
        x = data["V"]
        n = x.shape[1]
        steps = first_step + self.stride * np.arange(n)
        if self._last is None:
            self._last = x[:, 0].copy()
            self._bmin[:] = self._last
            self._bmax[:] = self._last
        j = 0
        while j < n:
            # samples up to and including the next block end
            nxt = (steps[j] // self.block + (steps[j] % self.block != 0)) * self.block
            stop = j + int(np.searchsorted(steps[j:], nxt, side="right"))
            seg, st = x[:, j:stop], steps[j:stop]
            np.minimum(self._bmin, seg.min(axis=1), out=self._bmin)
            np.maximum(self._bmax, seg.max(axis=1), out=self._bmax)
            w = st > self.info.t_eq
            if w.any():
                ws = seg[:, w]
                if self._vref is None:
                    self._vref = ws[:, 0].copy()
                d = ws - self._vref[:, None]
                self._s1 += d.sum(axis=1)
                self._s2 += (d * d).sum(axis=1)
                self._n1 += int(w.sum())
            self._last = seg[:, -1].copy()
            if st[-1] == nxt:
                self._end_block(int(nxt), active)
            j = stop

    def _end_block(self, step: int, active: np.ndarray) -> None:
        self._ranges.append(self._bmax - self._bmin)
        if len(self._ranges) > self.k + 1:
            self._ranges.pop(0)
        self._bmin[:] = self._last
        self._bmax[:] = self._last
        N, n1 = self.N, self._n1
        if N <= 0:
            return
        B = self.verdict.shape[0]
        lo_thr = self.safety * self.p_th
        hi_thr = self.p_th / self.safety
        if n1 > 0:
            m1 = self._s1 / n1
            var1 = np.maximum(self._s2 / n1 - m1 * m1, 0.0)
            osc = (n1 / N) * var1 > lo_thr
        else:
            osc = np.zeros((B,) + self._last.shape[1:], dtype=bool)
        settled = np.zeros_like(osc)
        if len(self._ranges) == self.k + 1:
            r = self._ranges
            contracting = np.ones_like(osc)
            for a, b in itertools.pairwise(r):
                contracting &= (b <= self.q_max * a) | (b <= self.e_floor)
            delta = np.maximum(r[-1], self.e_floor) * self.q_max / (1.0 - self.q_max)
            if n1 > 0:
                c = self._last - self._vref
                past = np.maximum(self._s2 - 2.0 * c * self._s1 + n1 * c * c, 0.0)
            else:
                past = 0.0
            upper = (past + (N - n1) * delta * delta) / N
            settled = contracting & (upper < hi_thr)
        for b in range(B):
            if self.verdict[b] != VERDICT_NONE or not active[b]:
                continue
            all_settled = bool(settled[b].all())
            if all_settled:
                self.verdict[b], self.fo[b] = VERDICT_SETTLED, 0.0
            elif self.mode == "any" and osc[b].any() or self.mode == "all" and (osc[b] | settled[b]).all():
                self.verdict[b], self.fo[b] = VERDICT_OSCILLATING, float(osc[b].mean())
            else:
                continue
            self.step[b] = step

    def finished(self) -> np.ndarray:
        return self.verdict != VERDICT_NONE

    def result(self) -> xr.Dataset:
        attrs = {"p_th": self.p_th, "mode": self.mode, "stride": self.stride, "block": self.block,
                 "k": self.k, "q_max": self.q_max, "safety": self.safety}
        return xr.Dataset(
            {
                "es_verdict": (("member",), self.verdict.copy(),
                               {"long_name": "early-stop verdict (0 none, 1 settled, 2 oscillating)", **attrs}),
                "es_step": (("member",), self.step.copy(), {"long_name": "step of the early-stop decision"}),
                "es_f_o": (("member",), self.fo.copy(),
                           {"long_name": "fraction of sites proven oscillating at the decision"}),
            }
        )


# ------------------------------------------------------------------------------ gain scans


def run_gains(
    tissue: Tissue,
    config: SimulationConfig,
    alphas: Sequence[float],
    *,
    p_th: float = DEFAULT_P_TH,
    early_stop: str | None = "any",
    stop_kw: dict | None = None,
    chunk: int = 1000,
) -> xr.Dataset:
    """Run one realisation at several constant gains in ONE batched simulate call.

    All members share ``tissue`` (same controlled set, n_p and initial state); member j has the
    schedule ``Constant(alphas[j])``. ``early_stop`` is the :class:`SettleOrOscillate` mode
    (``None`` runs every member to the end).

    Returns
    -------
    xarray.Dataset
        dims (alpha): ``f_o``, ``oscillating``, ``verdict``, ``mu_bar``, ``steps_done``; attrs
        ``wall_s`` and ``site_steps`` of the call.
    """
    a = np.asarray(alphas, dtype=float)
    if a.ndim != 1 or a.size == 0:
        raise ParameterError("alphas", "a non-empty 1-D sequence", a.shape)
    until = SettleOrOscillate(p_th=p_th, mode=early_stop, **(stop_kw or {})) if early_stop else None
    ds = simulate(config, tissues=tissue, schedules=[Constant(float(v)) for v in a],
                  member_ids=list(range(a.size)), until=until, chunk=chunk, p_th=p_th)
    return _gains_dataset(ds, a, p_th, config)


def _gains_dataset(ds: xr.Dataset, a: np.ndarray, p_th: float, config: SimulationConfig) -> xr.Dataset:
    """The :func:`run_gains` Dataset of a simulate Dataset whose members ran the gains ``a``."""
    c = classify(ds, p_th)
    mu = power_metrics(ds, p_th)["mu_bar"].values
    return xr.Dataset(
        {
            "f_o": (("alpha",), c["f_o"].values, c["f_o"].attrs),
            "oscillating": (("alpha",), c["oscillating"].values),
            "verdict": (("alpha",), c["verdict"].values),
            "mu_bar": (("alpha",), mu, {"long_name": "control effort (Eq. 4), NaN if stopped before T_eq"}),
            "steps_done": (("alpha",), ds["steps_done"].values),
        },
        coords={"alpha": a},
        attrs={"wall_s": float(ds.attrs["wall_s"]), "site_steps": int(ds.attrs["site_steps"]),
               "p_th": p_th, "steps": config.integration.steps},
    )


def run_gains_batched(
    items: Sequence[tuple[Tissue, float]],
    config: SimulationConfig,
    *,
    p_th: float = DEFAULT_P_TH,
    early_stop: str | None = "any",
    stop_kw: dict | None = None,
    chunk: int = 1000,
    max_members: int = 64,
    backend: str = "auto",
) -> xr.Dataset:
    """:func:`run_gains` for many (tissue, gain) pairs of different realisations, as few batched
    simulate calls as ``max_members`` allows (member j: tissue j at gain j). Returns the
    :func:`run_gains` Dataset of all pairs, in their order along ``alpha``. A member's run does not depend on the others in its batch
    (no noise, per-member early stopping), so each result is the same bits as its own
    :func:`run_gains` call on the CPU backends. This is how many realisations fill a GPU
    (``backend="cuda"``)."""
    if not items:
        raise ParameterError("items", "a non-empty sequence of (tissue, gain)", len(items))
    int_at_least("max_members", max_members, 1)
    out = []
    for i in range(0, len(items), int(max_members)):
        part = items[i:i + int(max_members)]
        a = np.array([float(g) for _, g in part])
        until = SettleOrOscillate(p_th=p_th, mode=early_stop, **(stop_kw or {})) if early_stop else None
        ds = simulate(config, tissues=[t for t, _ in part], schedules=[Constant(float(v)) for v in a],
                      member_ids=list(range(a.size)), until=until, chunk=chunk, p_th=p_th, backend=backend)
        out.append(_gains_dataset(ds, a, p_th, config))
    return out[0] if len(out) == 1 else xr.concat(out, dim="alpha")


@dataclass
class BisectionResult:
    """Outcome of :func:`critical_gain_bisection`.

    ``alpha_c`` is the smallest evaluated gain with f_o = 0 whose left neighbour in the final bracket
    oscillates, so the true transition lies in ``(bracket[0], bracket[1]]`` and
    ``bracket[1] - bracket[0] <= tol``. ``status``: ``"ok"``; ``"none"`` (f_o > 0 even at ``hi``:
    no gain up to hi suppresses oscillation, alpha_c = NaN); ``"below"`` (f_o = 0 already at ``lo``,
    alpha_c = lo).
    """

    alpha_c: float
    bracket: tuple[float, float]
    status: str
    evaluations: list[tuple] = field(default_factory=list)  # (alpha, f_o, verdict, steps_done)
    rounds: int = 0
    site_steps: int = 0
    wall_s: float = 0.0

    def to_dict(self) -> dict:
        return {"alpha_c": self.alpha_c, "bracket": list(self.bracket), "status": self.status,
                "rounds": self.rounds, "site_steps": self.site_steps, "wall_s": self.wall_s,
                "evaluations": [list(e) for e in self.evaluations]}


def critical_gain_bisection(
    tissue: Tissue,
    config: SimulationConfig,
    lo: float = 0.0,
    hi: float = 2.0,
    tol: float = 5e-3,
    *,
    k: int = 3,
    p_th: float = DEFAULT_P_TH,
    early_stop: bool = True,
    stop_kw: dict | None = None,
    lo_oscillates: bool = False,
) -> BisectionResult:
    """alpha_c = the smallest alpha with f_o = 0, by k-section to tolerance ``tol``.

    Round 0 evaluates ``lo``, ``hi`` and ``k`` equally spaced interior gains in one batched
    ``simulate`` call (k + 2 members sharing ``tissue``); each later round evaluates ``k`` interior
    gains of the current bracket [a, b] (f_o(a) > 0, f_o(b) = 0) and keeps the sub-interval between
    the last oscillating gain and the first settled one, so the bracket shrinks by k + 1 per round.
    Rounds: ceil(log((hi - lo)/tol) / log(k + 1)). Choosing the FIRST settled gain makes the result
    the smallest alpha with f_o = 0 seen from below even if f_o(alpha) were not monotone.

    Parameters
    ----------
    tissue : Tissue
        The realisation (reused for every gain).
    config : SimulationConfig
        Physics and integration (its schedule is ignored; the noise should be zero).
    lo, hi : float
        Initial bracket; ``hi`` plays the role of alpha_max.
    tol : float
        Final bracket width (default 5e-3; the paper's Fig. 2c uses alpha_c + 0.01).
    k : int
        Gains per round (members per batched call after round 0). k = 1 is plain bisection; on P
        threads, k = P gives the most bracket shrinkage per wall second.
    p_th : float
        Oscillation threshold of Eq. (3).
    early_stop : bool
        Use :class:`SettleOrOscillate` (``mode="any"``) to stop decided members.
    lo_oscillates : bool
        ``lo`` is already known to oscillate (an earlier evaluation of the same deterministic run):
        round 0 does not run it again.

    Returns
    -------
    BisectionResult

    References
    ----------
    Paper, Sec. 3.1: "the realization-level critical gain alpha_c^(m) is defined as the smallest
    alpha for which f_o(alpha) = 0" (bisection).
    """
    if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo < hi):
        raise ParameterError("lo, hi", "finite with 0 <= lo < hi", (lo, hi))
    finite_real("tol", tol, lo=0.0, strict=True, allowed="a finite number > 0")
    int_at_least("k", k, 1)
    t0 = time.perf_counter()
    ev = Evaluator(tissue, config, p_th, early_stop, stop_kw)
    r = drive(bisection_plan(lo, hi, tol, k, lo_oscillates), ev)
    return r.finish(ev, t0)


# ----------------------------------------------------------------------- plans and their drivers
# A search over gains is written once, as a *plan*: a generator that yields a Request (gains to
# run, early-stop mode) and receives their run_gains Dataset, and returns its result. `drive` runs
# a plan on one tissue; a batched driver (experiments.phase_boundary) runs many plans in lockstep,
# one simulate call per round for all of them, with the same requests and so the same bits.


@dataclass(frozen=True)
class Request:
    """Gains a plan asks to run on its tissue, and the early-stop mode ("any" or "all")."""

    alphas: np.ndarray
    mode: str


@dataclass
class PlanResult:
    """What a bisection plan returns: alpha_c, the final bracket, status and rounds."""

    alpha_c: float
    bracket: tuple[float, float]
    status: str
    rounds: int

    def finish(self, ev: Evaluator, t0: float) -> BisectionResult:
        return BisectionResult(self.alpha_c, self.bracket, self.status, list(ev.evals), self.rounds,
                               ev.site_steps, time.perf_counter() - t0)


class Evaluator:
    """Runs a plan's requests on one tissue (:func:`run_gains`) and keeps the evaluations
    (alpha, f_o, verdict, steps done) and the site-steps; :meth:`record` takes results obtained
    elsewhere (a batched driver)."""

    def __init__(self, tissue, config, p_th, early_stop=True, stop_kw=None):
        self.tissue, self.config, self.p_th = tissue, config, p_th
        self.early_stop, self.stop_kw = early_stop, stop_kw
        self.evals: list[tuple] = []
        self.site_steps = 0

    def __call__(self, req: Request) -> xr.Dataset:
        r = run_gains(self.tissue, self.config, req.alphas, p_th=self.p_th,
                      early_stop=req.mode if self.early_stop else None, stop_kw=self.stop_kw)
        self.record(req, r)
        return r

    def record(self, req: Request, r: xr.Dataset) -> None:
        self.site_steps += int(r["steps_done"].values.sum()) * self.config.tissue.L ** 2
        self.evals.extend(zip(map(float, req.alphas), map(float, r["f_o"].values), map(int, r["verdict"].values),
                              map(int, r["steps_done"].values)))


def drive(plan, evaluate):
    """Run ``plan`` to its end, answering each :class:`Request` with ``evaluate(request)``."""
    try:
        req = next(plan)
        while True:
            req = plan.send(evaluate(req))
    except StopIteration as stop:
        return stop.value


def bisection_plan(lo: float, hi: float, tol: float, k: int = 3, lo_oscillates: bool = False):
    """The k-section of :func:`critical_gain_bisection` as a plan (returns a :class:`PlanResult`)."""
    a, b = float(lo), float(hi)
    pts = np.linspace(a, b, k + 2)
    if lo_oscillates:
        osc = np.concatenate([[True], (yield Request(pts[1:], "any"))["oscillating"].values])
    else:
        osc = (yield Request(pts, "any"))["oscillating"].values
    rounds = 1
    if osc.all():
        return PlanResult(math.nan, (a, b), "none", rounds)
    if not osc[0]:
        return PlanResult(a, (a, a), "below", rounds)
    first = int(np.argmax(~osc))  # first settled gain (exists: osc not all True)
    a, b = float(pts[first - 1]), float(pts[first])
    while b - a > tol:
        pts = np.linspace(a, b, k + 2)
        osc_in = (yield Request(pts[1:-1], "any"))["oscillating"].values
        rounds += 1
        osc = np.concatenate([[True], osc_in, [False]])
        first = int(np.argmax(~osc))
        a, b = float(pts[first - 1]), float(pts[first])
    return PlanResult(b, (a, b), "ok", rounds)


def from_linear_plan(alpha_lin: float, hi: float = 2.0, tol: float = 5e-3, k: int = 3, growth: float = 4.0):
    """The search of :func:`critical_gain_from_linear` as a plan (returns a :class:`PlanResult`)."""
    a = max(0.0, alpha_lin - 0.5 * tol)
    b = min(hi, alpha_lin + 0.5 * tol)
    osc = (yield Request(np.array([a, b]), "any"))["oscillating"].values
    if not osc[0]:
        if a == 0.0:
            return PlanResult(0.0, (0.0, 0.0), "below", 1)
        r = yield from bisection_plan(0.0, a, tol, k)
        return PlanResult(r.alpha_c, r.bracket, r.status, r.rounds + 1)
    if not osc[1]:
        return PlanResult(b, (a, b), "ok", 1)
    r, w, rounds = PlanResult(math.nan, (a, b), "none", 1), tol, 0
    while r.status == "none" and b < hi:
        rounds += r.rounds
        a, b = b, min(hi, b + w)
        w *= growth
        r = yield from bisection_plan(a, b, tol, k, lo_oscillates=True)
    return PlanResult(r.alpha_c, r.bracket, r.status, r.rounds + rounds)


def critical_gain_from_linear(
    tissue: Tissue,
    config: SimulationConfig,
    alpha_lin: float,
    hi: float = 2.0,
    tol: float = 5e-3,
    *,
    k: int = 3,
    p_th: float = DEFAULT_P_TH,
    growth: float = 4.0,
    early_stop: bool = True,
    stop_kw: dict | None = None,
) -> BisectionResult:
    """alpha_c (as :func:`critical_gain_bisection`) in a bracket that starts at alpha_lin.

    Below alpha_lin (:func:`myometrium.analysis.linear_stability.linear_critical_gain`) the
    quiescent state is linearly unstable, so where the onset is continuous alpha_c lies within a
    tolerance of alpha_lin, and where an oscillation coexists with the stable quiescent state it
    lies above. The search therefore runs, in order:

    1. the two gains alpha_lin -/+ tol / 2 in one batched call (a bracket of width ``tol``, no
       interior gain: a run at alpha_lin itself is marginal and relaxes too slowly to be stopped
       early);
    2. while the top of the bracket still oscillates, the bracket moves up: [b, b + w] with w = tol,
       then ``growth`` times wider each time, up to ``hi`` (status ``"none"`` if ``hi`` oscillates);
       the first bracket whose top settles is k-sectioned to ``tol``, its bottom not run again;
    3. if the bottom gain alpha_lin - tol / 2 already settles (the small-amplitude oscillation of a
       supercritical onset can stay below p_th), the plain k-section on [0, alpha_lin - tol / 2].

    The result is the smallest gain with f_o = 0 of the final bracket, which oscillates at its lower
    end, exactly as the k-section from [0, hi] defines it, at a fraction of its cost: on the paper's
    lattices alpha_c - alpha_lin is a few tolerances at most, while the plain k-section spends
    ~log(hi / tol) / log(k + 1) rounds narrowing [0, hi] to the same place.

    Parameters
    ----------
    alpha_lin : float
        The linear-stability boundary of ``tissue`` (finite, in [0, hi)).
    growth : float
        Factor by which the upward bracket widens (step 2).
    hi, tol, k, p_th, early_stop, stop_kw
        As in :func:`critical_gain_bisection`.
    """
    finite_real("alpha_lin", alpha_lin, lo=0.0, allowed="a finite number >= 0")
    finite_real("tol", tol, lo=0.0, strict=True, allowed="a finite number > 0")
    if not alpha_lin < hi:
        raise ParameterError("alpha_lin", f"< hi = {hi}", alpha_lin)
    finite_real("growth", growth, lo=1.0, allowed="a finite number >= 1")
    t0 = time.perf_counter()
    ev = Evaluator(tissue, config, p_th, early_stop, stop_kw)
    return drive(from_linear_plan(alpha_lin, hi, tol, k, growth), ev).finish(ev, t0)


def fo_curve(
    tissue: Tissue,
    config: SimulationConfig,
    alphas: Sequence[float],
    *,
    p_th: float = DEFAULT_P_TH,
    early_stop: bool = True,
    batch: int | None = None,
    stop_kw: dict | None = None,
) -> xr.Dataset:
    """f_o(alpha) of one realisation on a grid (batched; early stopping in ``mode="all"``).

    Parameters
    ----------
    alphas : sequence of float
        The grid. ``batch`` members per simulate call (default: all at once).

    Returns
    -------
    xarray.Dataset
        As :func:`run_gains`, over the whole grid.

    References
    ----------
    SI A2, "Robust control onset estimator": f_osc(alpha) on a grid of alpha in [0, alpha_c].
    """
    a = np.asarray(alphas, dtype=float)
    if a.ndim != 1 or a.size == 0:
        raise ParameterError("alphas", "a non-empty 1-D sequence", a.shape)
    n = a.size if batch is None else int(batch)
    parts = [run_gains(tissue, config, a[i:i + n], p_th=p_th, early_stop="all" if early_stop else None,
                       stop_kw=stop_kw) for i in range(0, a.size, n)]
    out = xr.concat(parts, dim="alpha")
    out.attrs = dict(parts[0].attrs)
    out.attrs["wall_s"] = float(sum(p.attrs["wall_s"] for p in parts))
    out.attrs["site_steps"] = int(sum(p.attrs["site_steps"] for p in parts))
    return out


# ------------------------------------------------------------------------------ logistic fit


def logistic(alpha, alpha_50: float, s: float):
    """f(alpha) = 1 / (1 + exp(s (alpha - alpha_50))) (SI A2)."""
    z = np.clip(s * (np.asarray(alpha, dtype=float) - alpha_50), -700.0, 700.0)
    return 1.0 / (1.0 + np.exp(z))


def _logistic_jac(alpha, alpha_50: float, s: float) -> np.ndarray:
    f = logistic(alpha, alpha_50, s)
    g = f * (1.0 - f)  # -df/dz with z = s (alpha - alpha_50)
    return np.stack([s * g, -(np.asarray(alpha, dtype=float) - alpha_50) * g], axis=-1)


def fit_logistic(alpha: Sequence[float], f: Sequence[float]) -> tuple[float, float, float, float]:
    """Least-squares fit of the two-parameter logistic to f_o(alpha) (scipy.optimize.curve_fit).

    Returns ``(alpha_50, s, se_alpha_50, se_s)``; all NaN when the data cannot determine a
    transition (fewer than 3 finite points, or f_o does not take values on both sides of 1/2 --
    e.g. all 0 or all 1). The slope is constrained to s > 0 and alpha_50 to
    [min(alpha) - span, max(alpha) + span].

    References
    ----------
    SI A2: f_osc(alpha) = 1 / (1 + exp(s (alpha - alpha_50))), s > 0; alpha_50 is its inflection.
    """
    from scipy.optimize import curve_fit

    x = np.asarray(alpha, dtype=float)
    y = np.asarray(f, dtype=float)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    nan4 = (math.nan,) * 4
    if x.size < 3 or not (y.max() > 0.5 and y.min() < 0.5):
        return nan4
    order = np.argsort(x)
    x, y = x[order], y[order]
    span = float(x[-1] - x[0])
    if span <= 0:
        return nan4
    # initial guess: last crossing of 1/2 from above, width ~ span/10
    i = int(np.flatnonzero((y[:-1] >= 0.5) & (y[1:] < 0.5))[-1]) if ((y[:-1] >= 0.5) & (y[1:] < 0.5)).any() else 0
    x0 = x[i] + (y[i] - 0.5) / max(y[i] - y[i + 1], 1e-12) * (x[i + 1] - x[i]) if i + 1 < x.size else x[i]
    # s is capped at 50 / (smallest grid spacing): beyond that the logistic is a step between two
    # grid points and the data cannot tell slopes apart (a sharp step would otherwise drive s -> inf)
    s_max = 50.0 / float(np.min(np.diff(np.unique(x))))
    p0 = (float(x0), min(10.0 / span, 0.5 * s_max))
    try:
        popt, pcov = curve_fit(logistic, x, y, p0=p0, jac=_logistic_jac, x_scale=(span, s_max),
                               bounds=([x[0] - span, 1e-9 / span], [x[-1] + span, s_max]), max_nfev=400)
    except (RuntimeError, ValueError):
        return nan4
    se = np.sqrt(np.clip(np.diag(pcov), 0, np.inf)) if np.all(np.isfinite(pcov)) else (math.nan, math.nan)
    return float(popt[0]), float(popt[1]), float(se[0]), float(se[1])


def alpha50_per_realisation(curves: xr.DataArray) -> xr.Dataset:
    """Logistic fit of each realisation's f_o(alpha) (dims (..., alpha)).

    Returns ``alpha_50`` and ``s`` with the leading dims of ``curves``.
    """
    alpha = curves["alpha"].values
    arr = curves.transpose(..., "alpha").values
    lead = arr.shape[:-1]
    flat = arr.reshape(-1, alpha.size)
    fits = np.array([fit_logistic(alpha, row)[:2] for row in flat]).reshape(lead + (2,))
    dims = tuple(d for d in curves.transpose(..., "alpha").dims if d != "alpha")
    coords = {d: curves[d] for d in dims if d in curves.coords}
    return xr.Dataset({"alpha_50": (dims, fits[..., 0]), "s": (dims, fits[..., 1])}, coords=coords)


def alpha50_pooled(curves: xr.DataArray, dim: str = "realisation") -> xr.Dataset:
    """Fit the logistic to the ensemble mean of f_o(alpha) over ``dim`` (alpha_50^pool, SI A2)."""
    mean = curves.mean(dim=dim)
    return alpha50_per_realisation(mean).assign(f_mean=mean, f_sd=curves.std(dim=dim, ddof=1))
