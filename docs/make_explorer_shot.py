"""The documentation's picture of the explorer (docs/media/explorer.png): ``myometrium explore`` in
Debian's Chromium (Playwright), the preset "Control withdrawn at t = 300" (L = 64) with the closed
loop switched on at theta = 0.3 and 50 steps a frame, played until t > 3,000 (the sentinel's first
tau_K comes at t = 1,587.2; a few minutes on two cores), a site clicked on the way.

    python docs/make_explorer_shot.py
"""

from __future__ import annotations

import re
import socket
import subprocess
import sys
from pathlib import Path

OUT = Path(__file__).resolve().parent / "media" / "explorer.png"


def main() -> None:
    from playwright.sync_api import sync_playwright

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-m", "myometrium", "explore", "--port", str(port)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        url = re.search(r"http://\S+/", proc.stdout.readline()).group(0)
        with sync_playwright() as p:
            b = p.chromium.launch(executable_path="/usr/bin/chromium", args=["--no-sandbox"])
            page = b.new_page(viewport={"width": 1420, "height": 1080})
            page.goto(url)
            m = "Bokeh.documents[0].get_model_by_name"
            page.wait_for_function(f"() => window.Bokeh && Bokeh.documents.length > 0 && {m}('preset')")
            for js in ("preset').value = 'Control withdrawn at t = 300'", "theta').value = 0.3",
                       "steps_per_frame').value = 50", "closed_loop').active = true"):
                page.evaluate(f"() => {{ {m}('{js} }}")
                page.wait_for_timeout(1000)
            page.locator(".w-play button").click()
            last_t = f"() => {{ const t = {m}('traces').data.t; return t.length ? t[t.length - 1] : 0 }}"
            page.wait_for_function(f"() => ({last_t})() > 2500", timeout=1_200_000, polling=1000)
            page.locator(".w-lattice .bk-events").first.click(position={"x": 300, "y": 200})
            page.wait_for_function(f"() => ({last_t})() > 3000", timeout=600_000, polling=1000)
            page.locator(".w-play button").click()
            page.wait_for_timeout(1500)
            page.screenshot(path=str(OUT), full_page=True)
            b.close()
    finally:
        proc.terminate()
        proc.wait(timeout=30)


if __name__ == "__main__":
    main()
