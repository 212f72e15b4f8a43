"""The wavefront kernels (kernels/fused.py) against the four-pass kernels (kernels/lattice.py).

Both evaluate the same per-site expressions on the same inputs, so the results must agree bit for
bit (assert_array_equal, no tolerance). The schedule itself is checked by replaying it against the
data dependencies of the in-place RK4 buffers, for every L up to 40.
"""

from __future__ import annotations

import types

import numpy as np
import pytest

from myometrium import engine
from myometrium.engine import simulate
from myometrium.errors import ParameterError, SimulationDiverged
from myometrium.kernels import fused as F
from myometrium.observers import MemoryRecorder
from myometrium.params import (
    BurnInRamp,
    ControlParams,
    IntegrationParams,
    NoiseParams,
    SimulationConfig,
    TissueParams,
)

# ----------------------------------------------------------------------------- schedule replay

# buffer state each item reads (per row) and writes, in the four-pass semantics of lattice._rk4_rows:
# V holds Y ("old") until stage 3 writes "new"; SA holds S1 (stage 0 output) then S3 (stage 2
# output); SB holds S2; OWN stands for the per-site chains SG/SVP/SMU and AV/AG/AVP/AMU of a row.
_STENCIL_IN = {0: ("V", "old"), 1: ("SA", "S1"), 2: ("SB", "S2"), 3: ("SA", "S3")}
_OWN_IN = {0: None, 1: "k1", 2: "k2", 3: "k3"}
_OUT = {0: ("SA", "S1"), 1: ("SB", "S2"), 2: ("SA", "S3"), 3: ("V", "new")}


def _replay(L, nblocks, rows):
    """Run plan(L, nblocks, rows) on a symbolic lattice; return the list of violated rules (empty if
    every item sees the values of the four-pass order and parallel groups touch disjoint data)."""
    sweep, n_sweep, epi, n_epi = F.plan(L, nblocks, rows)
    state = {("V", y): "old" for y in range(L)}
    state.update({("OWN", y): None for y in range(L)})
    done = {}  # (code, y) -> count
    errors = []
    for items, counts in ((sweep, n_sweep), (epi, n_epi)):
        reads, writes = [], []  # per parallel group: sets of (buffer, row)
        for g in range(len(counts)):
            rd, wr = set(), set()
            for code, y0, y1 in items[g, : counts[g]]:
                assert 0 <= y0 < y1 <= L, (code, y0, y1)
                # rows of one item are independent of each other in the four-pass order, so check
                # all reads of the item before applying its writes
                pending = []
                for y in range(y0, y1):
                    done[code, y] = done.get((code, y), 0) + 1
                    if code == F.FINISH:
                        if state["V", y] != "new":
                            errors.append(("finish before stage 3", y))
                        rd.add(("V", y))
                        continue
                    buf, want = _STENCIL_IN[code]
                    for yy in ((y - 1) % L, y, (y + 1) % L):
                        if state.get((buf, yy)) != want:
                            errors.append((f"stage {code} row {y} reads {buf}[{yy}]", state.get((buf, yy)), want))
                        rd.add((buf, yy))
                    if state["OWN", y] != _OWN_IN[code] or state["V", y] != "old":
                        errors.append((f"stage {code} row {y} own state", state["OWN", y], state["V", y]))
                    rd.add(("OWN", y))
                    pending.append((y, code))
                for y, code in pending:
                    buf, val = _OUT[code]
                    state[buf, y] = val
                    state["OWN", y] = f"k{code + 1}"
                    wr.update({(buf, y), ("OWN", y)})
            reads.append(rd)
            writes.append(wr)
        for g in range(len(counts)):  # groups of one phase run concurrently
            for h in range(len(counts)):
                if g != h and (writes[g] & (reads[h] | writes[h])):
                    errors.append(("parallel groups overlap", g, h))
    for code in range(5):
        for y in range(L):
            if done.get((code, y), 0) != 1:
                errors.append(("item count", code, y, done.get((code, y), 0)))
    return errors


@pytest.mark.parametrize("nblocks", [1, 2, 3, 4])
def test_schedule_respects_dependencies(nblocks):
    """Every stage of every row runs exactly once, reads what the four-pass order gives it, and the
    bands' sweeps (and the cut epilogues) write nothing another one of them reads or writes."""
    for L in range(1, 41):
        for rows in sorted({1, 2, 3, 5, max(1, F.BLOCK_SITES // L)}):
            assert _replay(L, nblocks, rows) == [], (L, nblocks, rows)


def test_replay_detects_a_broken_schedule(monkeypatch):
    """The checker can fail: swapping the stage-1 and stage-2 sweep items of one row breaks it."""
    real = F.plan

    def broken(L, nblocks, rows):
        sweep, n_sweep, epi, n_epi = real(L, nblocks, rows)
        sweep = sweep.copy()
        codes = sweep[0, : n_sweep[0], 0]
        i1, i2 = int(np.flatnonzero(codes == 1)[2]), int(np.flatnonzero(codes == 2)[2])
        sweep[0, [i1, i2]] = sweep[0, [i2, i1]]
        return sweep, n_sweep, epi, n_epi

    monkeypatch.setattr(F, "plan", broken)
    assert _replay(20, 1, 1) != []


# ----------------------------------------------------------------------------- bit-identity


def _cfg(L, sigma, tau, members=2, steps=30, equilibration=12):
    return SimulationConfig(
        tissue=TissueParams(L=L, D=1.0, nc=0.5, init_amplitude=0.3),
        control=ControlParams(alpha=0.6, tau=tau),
        noise=NoiseParams(sigma=sigma, sigma_obs=0.01),
        integration=IntegrationParams(dt=0.1, steps=steps, equilibration=equilibration),
        seed=11,
        members=members,
    )


_FIELDS = ("V", "g", "Vp", "mu", "power", "V_mean", "mu2_mean", "f_o", "mu_bar", "steps_done")


def _run(cfg, backend, record):
    sched = [BurnInRamp(alpha_start=0.9, alpha_stop=0.3, t_burn=1.0, t_ramp=2.0),
             BurnInRamp(alpha_start=0.2, alpha_stop=0.8, t_burn=0.5, t_ramp=1.5)][: cfg.members]
    obs = [MemoryRecorder(("V", "V_obs", "mu"), stride=3)] if record else []
    # chunk 9: several kernel calls, one of them starting the window at T_eq = 12
    return simulate(cfg, schedules=sched, observers=obs, chunk=9, backend=backend)


def _assert_same(a, b, record):
    for v in _FIELDS:
        np.testing.assert_array_equal(a[v].values, b[v].values, err_msg=v)
    if record:
        for v in set(a.data_vars) - set(_FIELDS) - {"controlled", "n_p", "window_steps"}:
            np.testing.assert_array_equal(a[v].values, b[v].values, err_msg=v)


@pytest.fixture
def three_threads(monkeypatch):
    """Make the engine pass nblocks=3 to the row kernels whatever the real thread count (prange runs
    the bands on the threads there are), so the multi-band schedule runs even on one thread."""
    monkeypatch.setattr(engine, "numba", types.SimpleNamespace(get_num_threads=lambda: 3))


@pytest.mark.parametrize("L", [1, 2, 3, 8, 33])
@pytest.mark.parametrize("noisy", [False, True], ids=["deterministic", "noise+delay+record"])
def test_fused_bit_identical(L, noisy, three_threads, monkeypatch):
    """Final fields, window statistics and recorded V, V_obs, mu of backends "fused" and
    "fused-rows" equal backend "members" exactly (two members with different gain ramps)."""
    cfg = _cfg(L, sigma=0.05 if noisy else 0.0, tau=0.35 if noisy else 0.0)
    ref = _run(cfg, "members", noisy)
    assert np.abs(ref["V"].values).max() > 0.05  # a non-trivial state
    if L >= 8:
        assert np.isfinite(ref["power"].values).all() and ref["power"].values.max() > 0
    # sweeps of 1 row, 3 rows and the default; the row-parallel kernel (whose every parallel region
    # waits for all threads: slow on a loaded machine) with 3-row sweeps in 3 bands of >= 8 rows
    for backend, block_sites in [("fused", 1), ("fused", 3 * L), ("fused", F.BLOCK_SITES), ("fused-rows", 3 * L)]:
        monkeypatch.setattr(F, "BLOCK_SITES", block_sites)
        _assert_same(ref, _run(cfg, backend, noisy), noisy)


def test_fused_rows_matches_rows_one_member(three_threads):
    """One large member: the row-parallel wavefront equals the row-parallel four-pass kernel."""
    cfg = _cfg(24, sigma=0.05, tau=0.25, members=1)
    _assert_same(_run(cfg, "rows", True), _run(cfg, "fused-rows", True), True)


def test_row_layouts_match_members_at_default_blocks(three_threads):
    """One member of L = 96 in 3 bands of 32 rows: the row-parallel wavefront (default sweep blocks)
    and backend="auto" (which takes the banded single sweep there) equal the member kernel bit for bit."""
    cfg = _cfg(96, sigma=0.05, tau=0.0, members=1, steps=6, equilibration=3)
    ref = simulate(cfg, backend="members", chunk=4)
    for backend in ("fused-rows", "auto"):
        _assert_same(ref, simulate(cfg, backend=backend, chunk=4), False)


@pytest.mark.parametrize("L", [16, 64])  # 64: the kernels compiled for L = 64 (sweep.FIXED_L)
@pytest.mark.parametrize("backend", ["fused", "fused-rows", "sweep", "sweep-rows"])
def test_fused_divergence_reported_like_members(backend, L, three_threads):
    """A runaway voltage (vmax below the oscillation amplitude) is reported with the same member,
    step and site as by the four-pass kernel."""
    cfg = SimulationConfig(
        tissue=TissueParams(L=L, D=1.0, nc=0.2, init_amplitude=0.3),
        control=ControlParams(alpha=0.1),
        integration=IntegrationParams(dt=0.1, steps=400, vmax=0.6),
        seed=5,
        members=2,
    )
    with pytest.raises(SimulationDiverged) as ref:
        simulate(cfg, backend="members")
    with pytest.raises(SimulationDiverged) as got:
        simulate(cfg, backend=backend)
    assert ref.value.step < 400
    assert (got.value.member, got.value.step, got.value.site, got.value.value) == (
        ref.value.member, ref.value.step, ref.value.site, ref.value.value)


def test_unknown_backend_refused():
    with pytest.raises(ParameterError):
        simulate(_cfg(4, 0.0, 0.0), backend="wavefront")
