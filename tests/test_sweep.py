"""The production sweep (kernels/sweep.py), whole members and bands of rows, gives the bits of the
plain four-pass kernel (kernels/lattice.py, backend "members"); the backend registry's choices; and
the Numba cache guard (myometrium._jitcache) drops machine code compiled from other sources; the
generated sweep bodies (kernels/_sweep_bodies.py) are exactly their template's output.

The kernels evaluate the same per-site expressions on the same inputs, so the results must agree bit
for bit (assert_array_equal, no tolerance).
"""

import ast
import types

import numpy as np
import pytest

from myometrium import _jitcache, backends, engine
from myometrium.engine import simulate
from myometrium.errors import ParameterError, SimulationDiverged
from myometrium.kernels import _sweep_template as SWT
from myometrium.kernels import sweep as SW
from myometrium.observers import MemoryRecorder
from myometrium.params import (
    BurnInRamp,
    ControlParams,
    IntegrationParams,
    NoiseParams,
    SimulationConfig,
    TissueParams,
)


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
    """Make the engine see 3 threads whatever the real thread count (prange runs the bands on the
    threads there are), so the row kernel runs 3 bands even on one thread."""
    monkeypatch.setattr(engine, "numba", types.SimpleNamespace(get_num_threads=lambda: 3))


_CASES = pytest.mark.parametrize(
    ("sigma", "tau", "noisy"), [(0.0, 0.0, False), (0.05, 0.0, True), (0.05, 0.35, True)],
    ids=["deterministic", "noise+record", "noise+delay+record"])


@pytest.mark.parametrize("L", [4, 5, 8, 33])
@_CASES
def test_sweep_bit_identical(L, sigma, tau, noisy):
    """Final fields, window statistics and recorded V, V_obs, mu of backend "sweep" equal backend
    "members" exactly (two members with different gain ramps, chunks crossing T_eq, the periodic
    wrap of the ring buffers at every L, odd L for the vector-loop remainders). Without delay the
    sweep recomputes the site-local stage values (sweep._c1 .. _c3), with delay it carries them."""
    cfg = _cfg(L, sigma=sigma, tau=tau)
    ref = _run(cfg, "members", noisy)
    assert np.abs(ref["V"].values).max() > 0.05
    _assert_same(ref, _run(cfg, "sweep", noisy), noisy)


def test_sweep_is_the_auto_choice_for_whole_members():
    cfg = _cfg(8, sigma=0.05, tau=0.0)
    _assert_same(_run(cfg, "auto", False), _run(cfg, "sweep", False), False)


@pytest.mark.parametrize("L", [4, 7, 33])
@_CASES
def test_sweep_rows_bit_identical(L, sigma, tau, noisy, three_threads):
    """Backend "sweep-rows" (bands of rows of one member in parallel, in place, the rows the other
    bands read deferred to a side buffer) equals backend "sweep" exactly with 3 bands: of 1-2 rows
    at L = 4 (every band reads rows of the others and of the periodic wrap, and defers all its
    rows), of 2-3 at L = 7, and of 11 at L = 33 (some rows in place)."""
    cfg = _cfg(L, sigma=sigma, tau=tau)
    ref = _run(cfg, "sweep", noisy)
    assert np.abs(ref["V"].values).max() > 0.05
    _assert_same(ref, _run(cfg, "sweep-rows", noisy), noisy)


@pytest.mark.parametrize("G", [1, 2, 5])
def test_sweep_rows_any_band_count(G, monkeypatch):
    """One member, 1, 2 or 5 bands (20, 10 or 4 rows: every row deferred at G = 5): the same bits as
    the whole-member sweep."""
    cfg = _cfg(20, sigma=0.05, tau=0.0, members=1)
    ref = _run(cfg, "sweep", True)
    monkeypatch.setattr(SW, "bands", lambda L, nthreads: G)
    _assert_same(ref, _run(cfg, "sweep-rows", True), True)


def test_auto_takes_sweep_rows_for_one_large_member(monkeypatch):
    """With fewer members than threads at L >= ROWS_MIN_L, "auto" runs the bands."""
    monkeypatch.setattr(backends, "ROWS_MIN_L", 8)
    monkeypatch.setattr(engine, "numba", types.SimpleNamespace(get_num_threads=lambda: 2))
    calls = []
    real = SW.advance_rows
    monkeypatch.setattr(SW, "advance_rows", lambda *a: calls.append(a[-2]) or real(*a))
    cfg = _cfg(12, sigma=0.05, tau=0.0, members=1)
    _assert_same(_run(cfg, "sweep", False), _run(cfg, "auto", False), False)
    assert calls and set(calls) == {2}


def test_jitcache_deletes_stale_machine_code(tmp_path):
    """The cached machine code goes when a source that compiled code depends on changes: a module
    that defines compiled code, or one it imports; an edit elsewhere keeps it."""
    pkg = tmp_path / "pkg"
    (pkg / "sub" / "__pycache__").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from .sub import b\n\n@njit\ndef f():\n    return b.y\n")
    (pkg / "sub" / "b.py").write_text("y = 2\n")
    (pkg / "c.py").write_text("from .sub import b\nz = 1\n")  # imports, but defines no compiled code
    stale = [pkg / "sub" / "__pycache__" / "b.f-1.py311.nbi", pkg / "sub" / "__pycache__" / "b.f-1.py311.1.nbc"]
    keep = pkg / "sub" / "__pycache__" / "b.cpython-311.pyc"
    for f in (*stale, keep):
        f.write_bytes(b"0")
    assert [p.relative_to(pkg.resolve()).as_posix() for p in _jitcache.compiled_sources(pkg)] == [
        "a.py", "sub/__init__.py", "sub/b.py"]
    stamp = pkg / "__pycache__" / "numba-sources.sha1"
    assert _jitcache.ensure_fresh(pkg, stamp)  # first import: no stamp, caches dropped
    assert not any(f.exists() for f in stale) and keep.exists()
    for f in stale:
        f.write_bytes(b"0")
    assert not _jitcache.ensure_fresh(pkg, stamp)  # unchanged sources: caches kept
    (pkg / "c.py").write_text("from .sub import b\nz = 3\n")  # compiled code does not depend on it
    assert not _jitcache.ensure_fresh(pkg, stamp)
    assert all(f.exists() for f in stale)
    for edit, text in (("sub/b.py", "y = 3\n"), ("a.py", "from .sub import b\n\n@njit\ndef f():\n"
                                                          "    return 2 * b.y\n")):
        (pkg / edit).write_text(text)  # a module imported by compiled code, then the compiled one
        assert _jitcache.ensure_fresh(pkg, stamp), edit
        assert not any(f.exists() for f in stale)
        for f in stale:
            f.write_bytes(b"0")


def test_jitcache_hashes_the_modules_compiled_code_is_built_from():
    """On the package itself: the kernels, the equations they inline and what those import are
    hashed; the plotting, CLI and analysis layers are not."""
    root = _jitcache._ROOT.resolve()
    names = {p.relative_to(root).as_posix() for p in _jitcache.compiled_sources()}
    assert {"kernels/sweep.py", "kernels/lattice.py", "kernels/rk4.py", "kernels/rng.py",
            "model/equations.py", "_numerics.py", "params.py"} <= names
    assert not any(n.startswith(("plotting/", "cli/", "experiments/")) for n in names)
    assert "bench.py" not in names and "engine.py" not in names


@_CASES
def test_fixed_L_copies_bit_identical(sigma, tau, noisy, three_threads, monkeypatch):
    """The kernels compiled with L = 64 fixed (sweep.FIXED_L, the paper's lattice) give the generic
    kernels' bits, for whole members and for bands of rows."""
    assert 64 in SW.FIXED_L and SW.kernels_for(64)[0] is not SW.advance_members
    cfg = _cfg(64, sigma=sigma, tau=tau)
    fixed = {b: _run(cfg, b, noisy) for b in ("sweep", "sweep-rows")}
    monkeypatch.setattr(SW, "FIXED_L", ())
    assert SW.kernels_for(64) == (SW.advance_members, SW.advance_rows)
    ref = _run(cfg, "sweep", noisy)
    assert np.abs(ref["V"].values).max() > 0.05
    for ds in fixed.values():
        _assert_same(ref, ds, noisy)



def test_auto_at_default_bands_matches_members(three_threads):
    """One member of L = 96 in 3 bands of 32 rows (the default band layout, "auto"'s choice there)
    equals the plain kernel bit for bit."""
    cfg = _cfg(96, sigma=0.05, tau=0.0, members=1, steps=6, equilibration=3)
    _assert_same(simulate(cfg, backend="members", chunk=4), simulate(cfg, backend="auto", chunk=4), False)


@pytest.mark.parametrize("L", [16, 64])  # 64: the kernels compiled for L = 64 (sweep.FIXED_L)
@pytest.mark.parametrize("backend", ["sweep", "sweep-rows"])
def test_divergence_reported_like_members(backend, L, three_threads):
    """A runaway voltage (vmax below the oscillation amplitude) is reported with the same member,
    step and site as by the plain kernel."""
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


def test_registry_selection():
    """"auto" asks the registry in order; a named backend that cannot run L gives way to the plain
    kernel; a name outside the registry is refused."""
    pick = lambda name, L, B, nt: backends.select(name, L, B, nt).name  # noqa: E731
    assert engine.BACKENDS == ("auto", "cpu", "cells", "cuda", "sweep-rows", "sweep", "members")
    assert pick("cpu", 64, 4096, 2) == "sweep"  # "auto" among the CPU backends
    assert pick("auto", 1, 4, 2) == "cells"
    assert pick("auto", 3, 1, 2) == "members"
    assert pick("auto", 64, 1, 2) == "sweep-rows" and pick("auto", 32, 1, 2) == "sweep"
    assert pick("auto", 64, 2, 2) == "sweep" and pick("auto", 4, 16, 2) == "sweep"
    assert pick("sweep", 3, 2, 2) == "members" and pick("cells", 8, 2, 2) == "members"
    assert pick("sweep-rows", 8, 16, 2) == "sweep-rows"
    with pytest.raises(ParameterError):
        simulate(_cfg(4, 0.0, 0.0), backend="wavefront")
    with pytest.raises(ParameterError):
        simulate(_cfg(4, 0.0, 0.0), backend="fused")


def test_gain_table_is_the_schedules_at_half_steps():
    """ScheduleGains: row b is member b's alpha(t) at t = (k0 + j/2) dt; equal schedules share one
    evaluation; the maximum is the schedules' largest sampled value."""
    ramp = BurnInRamp(alpha_start=0.9, alpha_stop=0.3, t_burn=1.0, t_ramp=2.0)
    other = BurnInRamp(alpha_start=0.2, alpha_stop=0.8, t_burn=0.5, t_ramp=1.5)
    gains = engine.ScheduleGains([ramp, other, BurnInRamp(0.9, 0.3, 1.0, 2.0)], dt=0.1)
    tab = gains.table(7, 5)
    t = (7 + 0.5 * np.arange(11)) * 0.1
    np.testing.assert_array_equal(tab, np.stack([ramp.alpha(t), other.alpha(t), ramp.alpha(t)]))
    assert tab.flags.c_contiguous and len(gains._unique) == 2
    assert gains.maximum(100) == pytest.approx(0.9)


def test_sweep_bodies_are_the_template_output():
    """kernels/_sweep_bodies.py is exactly what kernels/_sweep_template.py renders, so it is never
    edited by hand (edit the template, run ``python -m myometrium.kernels._sweep_template``), and
    says so in its first line. The bodies are the ones ``sweep`` runs."""
    text = SWT.TARGET.read_text()
    assert text == SWT.render(), "regenerate: python -m myometrium.kernels._sweep_template"
    assert text.startswith("# GENERATED FILE, DO NOT EDIT: written by myometrium/kernels/_sweep_template.py")
    assert SWT.main(["--check"]) == 0
    for name in ("_sweep_step", "_sweep_step_flat", "_band_step"):
        assert getattr(SW, name).py_func.__code__.co_filename == str(SWT.TARGET)


def test_template_line_wrapping_changes_no_statement(monkeypatch):
    """The generator breaks long lines only between a call's arguments: the rendered module parses
    to the same syntax tree as the template's output with every line left whole, and every line
    fits the line length."""
    wrapped = SWT.render()
    assert SWT.wrap("    f(aaaa, bbbb, cccc)", width=12) == "    f(aaaa,\n      bbbb,\n      cccc)"
    monkeypatch.setattr(SWT, "wrap", lambda line, width=SWT.LINE: line)
    whole = SWT.render()
    assert wrapped != whole and max(len(s) for s in wrapped.splitlines()) <= SWT.LINE
    assert ast.dump(ast.parse(wrapped)) == ast.dump(ast.parse(whole))


def test_bytecode_comparison_sees_statements_not_docstrings():
    """The generator's --compare check: a docstring or comment edit keeps every body's bytecode, an
    arithmetic edit (h/6 as h*(1/6), not the same double) changes all three."""
    text = SWT.render()
    ref = SWT.bytecode(text)
    assert set(ref) == set(SWT.NAMES)
    same = text.replace("# ---- stage 2 on", "# ---- the second stage on").replace(
        "One RK4 step (stages", "An RK4 step (stages")
    assert same != text and SWT.bytecode(same) == ref
    changed = SWT.bytecode(text.replace("h6 = h / 6.0", "h6 = h * (1.0 / 6.0)"))
    assert all(changed[n] != ref[n] for n in SWT.NAMES)
