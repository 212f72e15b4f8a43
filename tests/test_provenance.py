"""The commit and machine a reproduction records, and the report's header that prints them."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

import myometrium
from myometrium._provenance import machine_description, source_commit
from myometrium.report import render_markdown

PKG = Path(myometrium.__file__).resolve().parent


def _git(*args: str) -> str:
    return subprocess.run(["git", *args], cwd=PKG, capture_output=True, text=True, check=True).stdout.strip()


def test_source_commit_is_the_checkouts_head():
    try:
        head = _git("rev-parse", "HEAD")
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("the package is not imported from a git checkout")
    dirty = bool(_git("status", "--porcelain", "--untracked-files=no", "--", str(PKG)))
    assert source_commit() == head + ("+dirty" if dirty else "")


def test_report_header_names_each_commit_and_machine_of_its_records():
    recs = [{"id": "2a", "title": "t", "profile": "quick", "status": "ok", "wall_s": 1.0, "commit": "abc",
             "machine": "CPU X, 2 CPUs"},
            {"id": "2b", "title": "t", "profile": "quick", "status": "ok", "wall_s": 2.0, "commit": "def",
             "machine": "CPU X, 2 CPUs"}]
    md = render_markdown(recs)
    assert "- Code: commit abc, def" in md
    assert "- Machine: CPU X, 2 CPUs\n" in md
    assert str(machine_description()).count("CPUs") == 1
