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
    monkeypatch.setattr(engine, "ROWS_MIN_L", 8)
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

