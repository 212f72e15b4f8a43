"""The combined sentinel as the closed loop's trigger: a frozen classifier's score crossing a threshold.

:class:`CombinedSentinelController` is the closed-loop sentinel of
:class:`~myometrium.analysis.sentinel.SentinelController` (same windows, decisions, refractory time
and pulse laws) whose trigger statistic is not one tau_K but the score of a trained, frozen
combined classifier (:class:`~myometrium.analysis.combined.CombinedModel`): at every window end
it updates the 14 features of :data:`~myometrium.analysis.combined.FEATURES` -- Kendall's tau_K
over the last W windows of each of the 12 metric x subset curves and of Moran's I and the spatial
variance of the power map (:class:`~myometrium.analysis.spatial.RollingSpatialEWS`) -- and at a
decision a member whose score exceeds ``threshold`` (and whose last pulse is at least
``refractory`` old) fires a pulse.

The model is fitted elsewhere (on open-loop ensembles: :func:`~myometrium.analysis.combined.fit_combined`)
and passed in; nothing is learnt during a run, so a member's pulses depend on its own observations
only and give the same bits in any batch.

Default threshold 0: the score is the logistic regression's log-odds, so the pulse fires where
"transition" is the more likely class under the training ensembles' balanced priors. It is a
parameter (a stricter one trades protection for fewer false alarms, as theta does for tau_K).

References
----------
Ferro, Somazzi & Sornette, Sec. 3.3 (sentinel), Sec. 4 (actuation channel; "a single aggregated
metric ... might be overly simple").
"""

from __future__ import annotations

import json
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import xarray as xr

from ..errors import ParameterError
from ..observers import RunInfo
from ..params import AbstractSchedule
from .combined import FEATURES, CombinedModel
from .ews import SUBSETS, Preprocessing, kendall_tau
from .sentinel import SentinelController, SentinelParams
from .spatial import SPATIAL, RollingSpatialEWS

__all__ = ["CombinedParams", "CombinedSentinelController"]


@dataclass(frozen=True)
class CombinedParams:
    """Parameters of the combined-sentinel trigger.

    Attributes
    ----------
    model : the frozen classifier (its features a subset of :data:`~.combined.FEATURES`).
    threshold : the pulse fires when the score exceeds it (finite).
    sentinel : windows, look-back W, decision stride, refractory time and pulse law (its ``theta``,
        ``metric`` and ``subset`` are not used).
    """

    model: CombinedModel
    threshold: float = 0.0
    sentinel: SentinelParams = SentinelParams()

    def __post_init__(self) -> None:
        if not isinstance(self.model, CombinedModel):
            raise ParameterError("model", "a CombinedModel", type(self.model).__name__)
        if not isinstance(self.sentinel, SentinelParams):
            raise ParameterError("sentinel", "a SentinelParams", type(self.sentinel).__name__)
        t = self.threshold
        if isinstance(t, bool) or not isinstance(t, (int, float, np.integer, np.floating)) or not math.isfinite(t):
            raise ParameterError("threshold", "a finite number", t)

    def to_dict(self) -> dict:
        return {"model": self.model.to_dict(), "threshold": float(self.threshold),
                "sentinel": self.sentinel.to_dict()}


class CombinedSentinelController(SentinelController):
    """Closed-loop sentinel triggered by a frozen combined classifier (module docstring).

    Parameters
    ----------
    params : CombinedParams
    prep : Preprocessing
        The rolling windows' preprocessing (SI: all steps on).

    Notes
    -----
    :meth:`result` holds what :class:`~.sentinel.SentinelController` records, with ``ctrl_tau``
    (member, ctrl_window) the trigger statistic -- the score -- and, besides, ``ctrl_features``
    (member, ctrl_window, feature: the online features, NaN before W windows) and ``ctrl_spatial``
    (member, ctrl_window, spatial: Moran's I and the spatial variance of each window).
    """

    def __init__(self, params: CombinedParams, prep: Preprocessing = Preprocessing()):
        if not isinstance(params, CombinedParams):
            raise ParameterError("params", "a CombinedParams instance", type(params).__name__)
        super().__init__(params.sentinel, prep)
        self.combined = params
        sp = params.sentinel
        self._ews = RollingSpatialEWS(window=sp.window, stride=sp.ews_stride, prep=prep, field=sp.field)

    def start(self, schedules: Sequence[AbstractSchedule], dt: float, info: RunInfo) -> None:
        import dataclasses

        # the parent's subset check covers one subset; here: every subset a feature of the model uses
        used = {f.split("/")[1] for f in self.combined.model.features}
        B = info.n_members
        ctrl = info.controlled.reshape(B, -1).astype(bool)
        n_sub = {"controlled": ctrl.sum(1), "uncontrolled": (~ctrl).sum(1), "all": np.full(B, ctrl.shape[1])}
        for s in used & set(SUBSETS):
            if (n_sub[s] == 0).any():
                raise ParameterError("subset", "a set of cells that is not empty in every member (the model "
                                     f"uses {s} features and a member has no {s} cells)", s)
        self.params = dataclasses.replace(self.params, subset="all")
        super().start(schedules, dt, info)
        self.params = self.combined.sentinel
        self._rows: deque[np.ndarray] = deque(maxlen=self.params.W)  # last W feature-source rows (B, 14)
        self._features: list[np.ndarray] = []
        self._spatial_rows: list[np.ndarray] = []

    def decide(self, k: int, active: np.ndarray) -> None:
        p = self.params
        ews = self._ews
        model = self.combined.model
        idx = model.index
        score = np.full(self.B, np.nan)
        while self._seen < len(ews._out):
            m = np.asarray(ews._out[self._seen], dtype=float)
            sp = np.asarray(ews._spatial[self._seen], dtype=float)
            self._rows.append(np.concatenate([m.reshape(self.B, -1), sp], axis=1))
            if len(self._rows) == p.W:
                feats = kendall_tau(np.stack(self._rows, axis=1), axis=1)  # (B, 14), as sentinel_features
            else:
                feats = np.full((self.B, len(FEATURES)), np.nan)
            score = model.score(feats[:, idx])
            self._features.append(feats)
            self._spatial_rows.append(sp.copy())
            self._metric.append(score)
            self._all.append(m.copy())
            self._tau.append(score)
            self._wend.append(int(ews._ends[self._seen]))
            self._seen += 1
        t = k * self.dt
        with np.errstate(invalid="ignore"):
            fire = active & (score > self.combined.threshold) & \
                (t - self._last >= p.refractory - 1e-9 * self.dt)
        for b in np.flatnonzero(fire):
            self._pulses[b].append(t)
            self._last[b] = t
            self._pulse_rows.append((int(k), int(b)))
        self._alpha.append(self._alpha_at(np.array([t]))[:, 0])
        self._dsteps.append(int(k))

    def result(self) -> xr.Dataset:
        ds = super().result()
        B = self.B
        nw = len(self._features)
        feats = np.stack(self._features, axis=1) if nw else np.zeros((B, 0, len(FEATURES)))
        sp = np.stack(self._spatial_rows, axis=1) if nw else np.zeros((B, 0, len(SPATIAL)))
        ds["ctrl_metric"].attrs["long_name"] = "online combined score"
        ds["ctrl_tau"].attrs = {"long_name": "online trigger statistic: the combined classifier's score",
                                "W": self.params.W, "threshold": float(self.combined.threshold)}
        ds["ctrl_features"] = (("member", "ctrl_window", "feature"), feats,
                               {"long_name": "online features: tau_K over the last W windows"})
        ds["ctrl_spatial"] = (("member", "ctrl_window", "spatial"), sp,
                              {"long_name": "online spatial statistics of the power map"})
        ds["n_pulses"].attrs["combined"] = json.dumps(self.combined.to_dict())
        return ds.assign_coords(feature=list(FEATURES), spatial=list(SPATIAL))
