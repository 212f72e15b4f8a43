"""The documentation: its tutorials run, its examples hold (doctests), the site builds with
``mkdocs build --strict``, and its committed media stay small."""

from __future__ import annotations

import doctest
import importlib
import os
import runpy
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
TUTORIALS = sorted((DOCS / "tutorials").glob("t*.py"))

#: modules whose docstring Examples are run
DOCTEST_MODULES = (
    "myometrium.tissue",
    "myometrium.live",
    "myometrium.plotting.animate",
    "myometrium.app.settings",
    "myometrium.app.session",
    "myometrium.app.server",
    "myometrium.analysis.meanfield",
    "myometrium.analysis.pathways",
)


def test_there_are_tutorials():
    assert len(TUTORIALS) >= 4


@pytest.mark.parametrize("script", TUTORIALS, ids=[p.stem for p in TUTORIALS])
def test_tutorial_runs(script, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    runpy.run_path(str(script), run_name="__main__")  # each asserts what it shows
    assert capsys.readouterr().out.strip()


@pytest.mark.parametrize("name", DOCTEST_MODULES)
def test_docstring_examples(name):
    mod = importlib.import_module(name)
    res = doctest.testmod(mod, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert res.attempted > 0 and res.failed == 0, res


def test_getting_started_examples():
    res = doctest.testfile(str(DOCS / "index.md"), module_relative=False,
                           optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert res.attempted >= 4 and res.failed == 0, res


@pytest.mark.slow
def test_mkdocs_build_strict(tmp_path):
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT / "src"), env.get("PYTHONPATH")]))
    out = tmp_path / "site"
    r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(ROOT / "mkdocs.yml"),
                        "-d", str(out)], cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    # the API reference is generated from the docstrings, the tutorials are included
    api = (out / "api" / "engine" / "index.html").read_text()
    assert "Integrate Eq. (1) for a batch of members" in api
    assert "critical_gain_bisection" in (out / "tutorials" / "index.html").read_text()
    for movie in ("uncontrolled", "near-boundary-noise", "withdrawn"):
        assert (out / "media" / f"{movie}.mp4").stat().st_size > 10_000


def test_committed_media_stay_small():
    files = [p for d in ("media", "gallery") for p in (DOCS / d).glob("*") if p.is_file()]
    assert files
    assert sum(p.stat().st_size for p in files) < 5 * 2**20
