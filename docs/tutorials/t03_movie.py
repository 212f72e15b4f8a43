"""Tutorial 3: record a run and make a movie of it.

``simulate`` streams recorded fields to a Zarr store through an observer
(:class:`myometrium.observers.ZarrRecorder`, the same as ``simulate --record``); the movie is
then made from the recording a block of frames at a time. A fresh run can be filmed directly too
(:func:`myometrium.plotting.animate.movie_from_run`, ``myometrium animate`` without ``--from``).
Files go to a temporary directory.
"""

import json
import tempfile
from pathlib import Path

import xarray as xr
import zarr

from myometrium.engine import simulate
from myometrium.observers import ZarrRecorder
from myometrium.params import BurnInRamp, IntegrationParams, SimulationConfig, TissueParams
from myometrium.plotting.animate import movie_from_zarr

# control at 0.3 for t < 10, withdrawn over one time unit, then 10 more time units
cfg = SimulationConfig(tissue=TissueParams(L=16), integration=IntegrationParams(steps=300),
                       schedule=BurnInRamp(alpha_start=0.3, alpha_stop=0.0, t_burn=10.0, t_ramp=1.0), seed=2)
with tempfile.TemporaryDirectory() as d:
    rec = Path(d) / "run.zarr"
    ds = simulate(cfg, observers=[ZarrRecorder(rec, ("V", "mu"), stride=10)])
    # the command line adds the run's parameters to the recording; here by hand, so that the
    # movie knows alpha(t) and the controlled set
    zarr.open_group(str(rec), mode="r+").attrs.update(
        {"config": json.dumps(cfg.to_dict()), "schedules": json.dumps([cfg.alpha_schedule.to_dict()])})
    print(xr.open_zarr(rec).rec_V.sizes)  # member, time, y, x
    res = movie_from_zarr(rec, Path(d) / "run.gif", fields=("V", "mu"), outline=True, t_window=5.0)
    print(res)
    assert res["frames"] == 30 and Path(res["out"]).stat().st_size > 0
