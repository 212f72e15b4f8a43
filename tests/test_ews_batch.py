"""The EWS ensemble run as one batch per (n_c, class) (what ``--device cuda`` does, here on the CPU
backend) gives the per-trajectory tasks' numbers bit for bit."""

from __future__ import annotations

import numpy as np


def test_batched_ensemble_equals_per_trajectory_ensemble(tmp_path):
    from myometrium.experiments.base import RunContext
    from myometrium.experiments.ews import EwsSetup, batch_tasks, ensemble

    setup = EwsSetup(L=6, ncs=(0.5, 0.7), members=3, n_burn=50, n_ramp=400, window=128, stride=32)
    ac = {0.5: 0.2, 0.7: 0.12}
    one = ensemble(setup, ac, RunContext(out=tmp_path / "a", workers=1, executor="serial", progress=False))
    ctx = RunContext(out=tmp_path / "b", workers=1, executor="serial", progress=False,
                     extra={"ews_batch": True})
    many = ensemble(setup, ac, ctx)
    assert len(batch_tasks(setup, ac)) == 4  # 2 n_c x 2 classes
    assert np.isfinite(one["ews"].values).any()
    for v in ("ews", "alpha_end"):
        np.testing.assert_array_equal(many[v].values, one[v].values)
    assert many.attrs["site_steps_total"] == one.attrs["site_steps_total"] == 4 * 3 * 450 * 36
