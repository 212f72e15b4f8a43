"""docs/publish_report.py: a reproduction's report copied unedited into the documentation, the
store and NetCDF data left behind, and a report with a failed figure or too large refused."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "docs" / "publish_report.py"


@pytest.fixture(scope="module")
def publish():
    spec = importlib.util.spec_from_file_location("publish_report", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.main


def _results(root: Path, status: str = "ok") -> Path:
    (root / "figures").mkdir(parents=True)
    (root / "data").mkdir()
    (root / "store" / "ab").mkdir(parents=True)
    (root / "report.md").write_text("# report\n![Fig. 2a](figures/fig-2a.png)\n")
    (root / "report.html").write_text("<html></html>")
    (root / "figures" / "fig-2a.png").write_bytes(b"\x89PNG" + bytes(2000))
    (root / "figures" / "fig-2a.pdf").write_bytes(b"%PDF-" + bytes(100))
    (root / "data" / "fig-2a.json").write_text(json.dumps({"id": "2a", "status": "ok"}))
    (root / "data" / "fig-3a.json").write_text(json.dumps({"id": "3a", "status": status}))
    (root / "data" / "fig-2a.nc").write_bytes(bytes(50))
    (root / "store" / "ab" / "ab-cd.nc").write_bytes(bytes(50))
    return root


def test_copies_the_report_figures_and_records_only(tmp_path, publish):
    src = _results(tmp_path / "run")
    dest = tmp_path / "docs" / "paper"
    (dest / "figures").mkdir(parents=True)
    (dest / "figures" / "fig-old.png").write_bytes(b"stale")  # from an earlier reproduction
    assert publish([str(src), str(dest)]) == 0
    got = sorted(str(p.relative_to(dest)) for p in dest.rglob("*") if p.is_file())
    assert got == ["data/fig-2a.json", "data/fig-3a.json", "figures/fig-2a.pdf", "figures/fig-2a.png",
                   "report.html", "report.md"]
    assert (dest / "report.md").read_bytes() == (src / "report.md").read_bytes()


@pytest.mark.parametrize("case", ["failed", "too large", "no report"])
def test_refuses_and_copies_nothing(tmp_path, publish, capsys, case):
    src = _results(tmp_path / "run", status="compute failed" if case == "failed" else "ok")
    if case == "no report":
        (src / "report.md").unlink()
    dest = tmp_path / "docs" / "paper"
    argv = [str(src), str(dest)] + (["--max-mb", "0.001"] if case == "too large" else [])
    assert publish(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ")
    assert not dest.exists()
