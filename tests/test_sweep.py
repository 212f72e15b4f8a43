"""The single-sweep kernel (kernels/sweep.py) gives the four-pass kernel's bits, and the Numba cache
guard (myometrium._jitcache) drops machine code compiled from other sources."""

import types

import numpy as np
import pytest
from test_fused import _assert_same, _cfg, _run, three_threads  # noqa: F401 (a fixture)

from myometrium import _jitcache, engine
from myometrium.kernels import sweep as SW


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
    """Backend "sweep-rows" (bands of rows of one member in parallel, old and new state in two
    buffers) equals backend "sweep" exactly with 3 bands (of 1-2 rows at L = 4: every band reads
    rows of the others and of the periodic wrap) and chunks of 9 steps (odd: the copy back)."""
    cfg = _cfg(L, sigma=sigma, tau=tau)
    ref = _run(cfg, "sweep", noisy)
    assert np.abs(ref["V"].values).max() > 0.05
    _assert_same(ref, _run(cfg, "sweep-rows", noisy), noisy)


@pytest.mark.parametrize("G", [1, 2, 5])
def test_sweep_rows_any_band_count(G, monkeypatch):
    """One member, 1, 2 or 5 bands: the same bits as the whole-member sweep."""
    cfg = _cfg(20, sigma=0.05, tau=0.0, members=1)
    ref = _run(cfg, "sweep", True)
    monkeypatch.setattr(SW, "bands", lambda L, nthreads: G)
    _assert_same(ref, _run(cfg, "sweep-rows", True), True)


def test_auto_takes_sweep_rows_for_one_large_member(monkeypatch):
    """With fewer members than threads at L >= ROWS_MIN_L, "auto" runs the bands."""
    monkeypatch.setattr(engine, "ROWS_MIN_L", 8)
    monkeypatch.setattr(engine, "numba", types.SimpleNamespace(get_num_threads=lambda: 2))
    calls = []
    real = SW.advance_rows
    monkeypatch.setattr(SW, "advance_rows", lambda *a: calls.append(a[-1]) or real(*a))
    cfg = _cfg(12, sigma=0.05, tau=0.0, members=1)
    _assert_same(_run(cfg, "sweep", False), _run(cfg, "auto", False), False)
    assert calls and set(calls) == {2}


def test_jitcache_deletes_stale_machine_code(tmp_path):
    pkg = tmp_path / "pkg"
    (pkg / "sub" / "__pycache__").mkdir(parents=True)
    (pkg / "a.py").write_text("x = 1\n")
    (pkg / "sub" / "b.py").write_text("y = 2\n")
    stale = [pkg / "sub" / "__pycache__" / "b.f-1.py311.nbi", pkg / "sub" / "__pycache__" / "b.f-1.py311.1.nbc"]
    keep = pkg / "sub" / "__pycache__" / "b.cpython-311.pyc"
    for f in (*stale, keep):
        f.write_bytes(b"0")
    stamp = pkg / "__pycache__" / "numba-sources.sha1"
    assert _jitcache.ensure_fresh(pkg, stamp)  # first import: no stamp, caches dropped
    assert not any(f.exists() for f in stale) and keep.exists()
    for f in stale:
        f.write_bytes(b"0")
    assert not _jitcache.ensure_fresh(pkg, stamp)  # unchanged sources: caches kept
    assert all(f.exists() for f in stale)
    (pkg / "a.py").write_text("x = 3\n")  # an edit anywhere in the package
    assert _jitcache.ensure_fresh(pkg, stamp)
    assert not any(f.exists() for f in stale)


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

