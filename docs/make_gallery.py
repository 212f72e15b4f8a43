"""Fill the documentation's gallery from a reproduction's figures.

    python docs/make_gallery.py RESULTS_DIR

copies ``RESULTS_DIR/figures/fig-ID.png`` (written by ``myometrium reproduce --out RESULTS_DIR``)
for every figure the package defines, scaled to 640 pixels wide and reduced to a 128-colour palette (the committed media stay
small: ~30-60 kB a figure),
into ``docs/gallery/`` and writes ``docs/gallery/figures.md``, which the gallery page includes:
one section per figure with the figure's title (its links relative to the gallery page), in the order of the reproduction. Figures not
in ``RESULTS_DIR`` are listed as such.
"""

from __future__ import annotations

import sys
from pathlib import Path

from PIL import Image

from myometrium.experiments import all_figures

WIDTH = 640


def main(results: Path) -> int:
    here = Path(__file__).resolve().parent / "gallery"
    here.mkdir(exist_ok=True)
    for old in here.glob("fig-*.png"):
        old.unlink()
    lines, missing = [], []
    for fid, spec in all_figures().items():
        src = results / "figures" / f"fig-{fid}.png"
        if not src.exists():
            missing.append(fid)
            continue
        im = Image.open(src).convert("RGB")
        if im.width > WIDTH:
            im = im.resize((WIDTH, round(im.height * WIDTH / im.width)), Image.LANCZOS)
        im.quantize(colors=128).save(here / f"fig-{fid}.png", optimize=True)
        lines += [f"### Fig. {fid}", "", spec.title + ".", "", f"![Fig. {fid}](gallery/fig-{fid}.png)", ""]
    if missing:
        lines += ["### Not in this build", "",
                  "Not drawn by the reproduction the gallery was made from: "
                  + ", ".join(f"Fig. {m}" for m in missing) + ".", ""]
    (here / "figures.md").write_text("\n".join(lines))
    print(f"{len(all_figures()) - len(missing)} figures, missing: {missing or 'none'}")
    return 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1])))
