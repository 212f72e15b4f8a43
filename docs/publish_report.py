"""Copy a reproduction's report into the documentation, unedited.

    python docs/publish_report.py RESULTS_DIR docs/reproduction/NAME

copies what ``myometrium reproduce --out RESULTS_DIR`` wrote for readers -- ``report.md``,
``report.html``, ``figures/fig-*.png`` and ``.pdf`` -- and the figure records ``data/fig-*.json``
(small; ``myometrium compare-scales`` reads them), not the result store nor the figures' NetCDF
data. The destination is emptied first, so it holds one reproduction only. It refuses (exit 2,
nothing copied) a directory without a report, a report with a failed figure, and a copy that
would exceed ``--max-mb`` (default 15).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path


def _files(src: Path) -> list[Path]:
    out = [src / "report.md", src / "report.html"]
    out += sorted((src / "figures").glob("fig-*.png")) + sorted((src / "figures").glob("fig-*.pdf"))
    out += sorted((src / "data").glob("fig-*.json"))
    return [p for p in out if p.is_file()]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", type=Path)
    ap.add_argument("dest", type=Path)
    ap.add_argument("--max-mb", type=float, default=15.0)
    a = ap.parse_args(argv)
    src, dest = a.results, a.dest
    if not (src / "report.md").is_file():
        print(f"error: RESULTS must be an output directory of `myometrium reproduce` (with report.md); got {str(src)!r}",
              file=sys.stderr)
        return 2
    failed = [json.loads(p.read_text()).get("id") for p in sorted((src / "data").glob("fig-*.json"))
              if json.loads(p.read_text()).get("status") != "ok"]
    if failed:
        print(f"error: RESULTS must hold no failed figure; got {failed}", file=sys.stderr)
        return 2
    files = _files(src)
    mb = sum(p.stat().st_size for p in files) / 2**20
    if mb > a.max_mb:
        print(f"error: the copy must be at most --max-mb = {a.max_mb:g} MB; got {mb:.1f} MB", file=sys.stderr)
        return 2
    if dest.exists():
        shutil.rmtree(dest)
    for p in files:
        q = dest / p.relative_to(src)
        q.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(p, q)
    print(f"{len(files)} files, {mb:.1f} MB -> {dest}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
