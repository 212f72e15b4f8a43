"""Frames per second of the explorer at L = 64, simulation included.

Two numbers:

* ``sim_only_1_thread`` / ``sim_only_2_threads``: :meth:`myometrium.app.session.LiveRun.advance` in a loop (the
  next frame of the one long ``simulate`` run, computed in its producer thread, plus
  the running statistics), no server;
* ``browser``: ``myometrium explore`` served to Debian's Chromium (headless, through Playwright),
  Play pressed, and the image updates that reach the page counted in the page for ``--seconds``
  (a listener on the image's data source in BokehJS).

With ``--closed-loop`` the sentinel is on (its defaults: rolling windows of N_win = 4,096 steps
every Delta = 512 steps); both measurements then start once the first window is full (t > N_win
dt), so that they include the window metrics computed every Delta steps.

    python benchmarks/explorer_fps.py [--L 64] [--seconds 15] [--steps-per-frame 10] [--closed-loop]
"""

from __future__ import annotations

import argparse
import json
import re
import socket
import subprocess
import sys
import time


def sim_only(L: int, spf: int, seconds: float, threads: int, closed_loop: bool = False) -> dict:
    import numba

    from myometrium.app.session import LiveRun, Settings

    numba.set_num_threads(threads)
    run = LiveRun(Settings(L=L, steps_per_frame=spf, closed_loop=closed_loop))
    warm = run.settings.sentinel.window + 1 if closed_loop else 5 * spf
    while run.step < warm:
        run.advance()
    ews = run.chain.sentinel.observers[0] if closed_loop else None
    wall0 = ews.metric_wall_s if closed_loop else 0.0
    n, windows, t0, per = 0, 0, time.perf_counter(), []
    while time.perf_counter() - t0 < seconds:
        a = time.perf_counter()
        fr = run.advance()
        per.append(time.perf_counter() - a)
        n += 1
        windows += len(fr.get("tau", ()))
    run.close()
    per.sort()
    out = {"fps": n / (time.perf_counter() - t0), "advance_ms_median": 1e3 * per[len(per) // 2],
           "advance_ms_p90": 1e3 * per[int(0.9 * len(per))], "advance_ms_max": 1e3 * per[-1], "frames": n}
    if closed_loop:  # the window metrics (every Delta steps): their share of the time
        out["windows"] = windows
        out["window_metrics_ms_each"] = 1e3 * (ews.metric_wall_s - wall0) / max(windows, 1)
    return out


def browser(L: int, spf: int, seconds: float, closed_loop: bool = False) -> dict:
    from playwright.sync_api import sync_playwright

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-m", "myometrium", "explore", "--port", str(port), "--L", str(L)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        url = re.search(r"http://\S+/", proc.stdout.readline()).group(0)
        with sync_playwright() as p:
            b = p.chromium.launch(executable_path="/usr/bin/chromium", args=["--no-sandbox"])
            page = b.new_page(viewport={"width": 1400, "height": 1000})
            page.goto(url)
            page.wait_for_function("() => window.Bokeh && Bokeh.documents.length > 0 && "
                                   "Bokeh.documents[0].get_model_by_name('lattice_source')")
            if spf != 10:
                page.evaluate(f"() => {{ Bokeh.documents[0].get_model_by_name('steps_per_frame').value = {spf} }}")
            page.evaluate("""() => { window.__frames = 0;
                const s = Bokeh.documents[0].get_model_by_name('lattice_source');
                s.change.connect(() => { window.__frames += 1 }); }""")
            if closed_loop:
                page.locator(".w-closed_loop button").click()
                page.wait_for_timeout(500)
            page.locator(".w-play button").click()
            page.wait_for_timeout(3000)  # warm-up (the first frame may load the kernels)
            if closed_loop:  # until the sentinel's first window is full (N_win = 4096 steps, dt = 0.1)
                page.wait_for_function("() => { const t = Bokeh.documents[0].get_model_by_name('traces').data.t;"
                                       " return t.length > 0 && t[t.length - 1] > 410.0 }", timeout=600_000,
                                       polling=500)
            n0, t0 = page.evaluate("() => window.__frames"), time.perf_counter()
            page.wait_for_timeout(int(seconds * 1000))
            n1, t1 = page.evaluate("() => window.__frames"), time.perf_counter()
            b.close()
        return {"fps": (n1 - n0) / (t1 - t0), "frames": n1 - n0}
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--L", type=int, default=64)
    ap.add_argument("--seconds", type=float, default=15.0)
    ap.add_argument("--steps-per-frame", type=int, default=10)
    ap.add_argument("--closed-loop", action="store_true", help="the sentinel on (its defaults)")
    a = ap.parse_args()
    cl = a.closed_loop
    with open("/proc/loadavg") as fh:
        load0 = fh.read().split()[:3]
    out = {"L": a.L, "steps_per_frame": a.steps_per_frame, "closed_loop": cl,
           "sim_only_1_thread": sim_only(a.L, a.steps_per_frame, a.seconds, 1, cl),
           "sim_only_2_threads": sim_only(a.L, a.steps_per_frame, a.seconds, 2, cl),
           "browser": browser(a.L, a.steps_per_frame, a.seconds, cl)}
    with open("/proc/loadavg") as fh:
        out["loadavg_start_end"] = [load0, fh.read().split()[:3]]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
