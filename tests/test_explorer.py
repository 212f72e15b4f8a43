"""The explorer: its run (app/session.py) against one long simulate call, the loopback rule, and
the page in a real browser (Playwright driving Debian's Chromium)."""

from __future__ import annotations

import os
import re
import select
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from myometrium.analysis.sentinel import SentinelController, SentinelParams, pulse_offset
from myometrium.app.server import check_host, presets
from myometrium.app.session import LiveRun, Settings, Shifted
from myometrium.cli import main
from myometrium.engine import simulate
from myometrium.errors import ParameterError, UnstableTimeStepError
from myometrium.params import (
    ControlParams,
    IntegrationParams,
    SimulationConfig,
    Tabulated,
    TissueParams,
)
from myometrium.tissue import member_rng, realise_tissue

CHROMIUM = "/usr/bin/chromium"


def test_chained_frames_are_the_one_long_run():
    """Without noise and delay, 12 calls of 7 steps give the bits of one 84-step simulate call."""
    s = Settings(L=12, D=0.8, nc=0.6, alpha=0.05, f=0.9, seed=4, steps_per_frame=7)
    run = LiveRun(s, history=5)
    for _ in range(12):
        fr = run.advance()
    cfg = SimulationConfig(tissue=TissueParams(L=12, D=0.8, nc=0.6, f=0.9), control=ControlParams(alpha=0.05),
                           integration=IntegrationParams(steps=84), seed=4)
    ds = simulate(cfg)
    assert fr["step"] == 84 and fr["t"] == pytest.approx(8.4)
    for i, v in enumerate(("V", "g", "Vp", "mu")):
        np.testing.assert_array_equal(run.state[i], ds[v].values[0])
    # the ring holds the last 5 frames, oldest first
    t, V = run.site_trace(3, 7)
    np.testing.assert_allclose(t, [5.6, 6.3, 7.0, 7.7, 8.4])
    assert V[-1] == np.float32(ds.V.values[0, 3, 7])


def test_noise_keys_differ_between_calls_and_repeat_with_the_seed():
    s = Settings(L=8, sigma=0.05, seed=2, steps_per_frame=5)
    a, b = LiveRun(s), LiveRun(s)
    fa = [a.advance()["V"].copy() for _ in range(3)]
    fb = [b.advance()["V"].copy() for _ in range(3)]
    for x, y in zip(fa, fb):
        np.testing.assert_array_equal(x, y)  # same seed, same bits
    # each call gets its own key: a call's increments are not the previous call's
    k = {LiveRun(s)._noise_key()}
    r = LiveRun(s)
    r.advance()
    k.add(r._noise_key())
    assert len(k) == 2


def test_shifted_schedule_and_withdrawal():
    base = Tabulated((10.0, 11.0), (0.3, 0.0))
    sh = Shifted(base, 9.5)
    np.testing.assert_allclose(sh.alpha(np.array([0.0, 0.5, 1.0, 1.5, 2.0])), [0.3, 0.3, 0.15, 0.0, 0.0])
    assert sh.to_dict()["base"]["kind"] == "tabulated"
    s = Settings(L=8, alpha=0.3, t_withdraw=1.0, t_fall=0.5, steps_per_frame=5)
    run = LiveRun(s)
    alphas = [run.advance()["alpha"] for _ in range(4)]  # t = 0.5, 1.0, 1.5, 2.0
    assert alphas == [0.3, 0.3, 0.0, 0.0]


def test_realisation_keys_redraw_others_keep_the_state():
    run = LiveRun(Settings(L=8, nc=0.5, seed=1, steps_per_frame=3))
    run.advance()
    V = run.state[0].copy()
    assert run.update(run.settings.replace(alpha=0.2, D=0.5)) is False
    np.testing.assert_array_equal(run.state[0], V)
    assert run.step == 3
    for change in ({"nc": 0.6}, {"seed": 2}, {"f": 1.0}, {"L": 10}):
        assert run.update(run.settings.replace(**change)) is True
        assert run.step == 0
        s = run.settings
        want = realise_tissue(TissueParams(L=s.L, nc=s.nc, f=s.f), member_rng(s.seed, 0, 0))
        np.testing.assert_array_equal(run.tissue.ctrl, want.ctrl)
        np.testing.assert_array_equal(run.state, want.init)


def test_unstable_step_raises_the_engines_error_and_keeps_the_state():
    run = LiveRun(Settings(L=8, steps_per_frame=2))
    run.advance()
    before = run.state.copy()
    run.update(run.settings.replace(dt=1.0))
    with pytest.raises(UnstableTimeStepError, match=r"dt must be <= .*RK4 stability bound"):
        run.advance()
    np.testing.assert_array_equal(run.state, before)
    run.update(run.settings.replace(dt=0.1))
    assert run.advance()["step"] == 4


def test_presets_are_the_papers_cases():
    from myometrium.analysis.meanfield import alpha_c_two_cell

    ac = alpha_c_two_cell(1.0, 0.7, 0.7)
    p = presets()
    gains = sorted(s.alpha for k, s in p.items() if k.startswith("Fig. 2b"))
    assert gains == pytest.approx([0.0, 0.9 * ac, 1.5 * ac], abs=1e-4)
    noisy = [s for s in p.values() if s.sigma > 0]
    assert len(noisy) == 2 and all(s.alpha == pytest.approx(ac + 0.01, abs=1e-4) and s.sigma == 0.05 for s in noisy)
    assert any(s.t_withdraw is not None for s in p.values())
    # the closed loop: near the boundary, the sentinel on with the paper's defaults
    (loop,) = [s for s in p.values() if s.closed_loop]
    assert loop.sigma == 0.05 and loop.sentinel == SentinelParams()


#: a sentinel small enough to fire within a short run: windows of 64 steps every 16, tau_K over 6
SMALL = SentinelParams(window=64, ews_stride=16, stride=16, W=6, theta=0.3, kappa=0.005, width=3.2,
                       refractory=6.4, field="V")


def test_chained_closed_loop_is_the_one_long_run():
    """The sentinel kept alive across 144 calls of 7 steps (a frame that spans one of its decisions
    run as two calls) gives the bits of one 1008-step ``simulate(controller=SentinelController)``
    call: the V field, every window's tau_K, every pulse time and alpha(t) at every frame. alpha(t)
    is also the open-loop withdrawal plus kappa clip(t - t*, 0, w) summed over the pulses (Sec. 4)."""
    s = Settings(L=12, D=0.8, nc=0.6, alpha=0.3, f=0.9, seed=4, steps_per_frame=7, t_withdraw=30.0,
                 t_fall=60.0, closed_loop=True, sentinel=SMALL)
    run = LiveRun(s, history=5)
    frames = [run.advance() for _ in range(144)]
    ref_ctrl = SentinelController(SMALL)
    ds = simulate(s.replace(steps_per_frame=1008).config(), tissues=[run.tissue], schedules=[s.schedule()],
                  member_ids=[0], controller=ref_ctrl, backend="sweep")
    for i, v in enumerate(("V", "g", "Vp", "mu")):
        np.testing.assert_array_equal(run.state[i], ds[v].values[0])
    tau_t = np.concatenate([f["tau_t"] for f in frames])
    tau = np.concatenate([f["tau"] for f in frames])
    np.testing.assert_array_equal(tau_t, ds.ctrl_window_end_step.values * s.dt)
    np.testing.assert_array_equal(tau, ds.ctrl_tau.values[0])
    pulses = np.concatenate([f["pulses"] for f in frames])
    assert pulses.size >= 3  # the withdrawal raises the power: the sentinel fires
    np.testing.assert_array_equal(pulses, ds.pulse_step.values * s.dt)
    steps = np.array([f["step"] for f in frames])
    alpha = np.array([f["alpha"] for f in frames])
    np.testing.assert_array_equal(alpha, [ref_ctrl.table(int(k), 0)[0, 0] for k in steps])
    t = steps * s.dt
    want = s.schedule().alpha(t) + sum(pulse_offset(t - ts, SMALL) for ts in pulses)
    np.testing.assert_allclose(alpha, want, rtol=0, atol=1e-12)
    assert alpha.max() > s.schedule().alpha(t).max() - 1e-12 and (alpha > s.schedule().alpha(t) + 1e-9).any()
    # the run hands its records to the page frame by frame and keeps none of them
    assert run.chain.sentinel.result().sizes.get("ctrl_window", 0) == 0
    assert run.chain.sentinel.observers[0].result().sizes["window"] == 0
    assert frames[-1]["tau_K"] == tau[-1]


def test_closed_loop_settings_act_on_or_restart_the_sentinel():
    s = Settings(L=8, nc=0.5, seed=1, steps_per_frame=5, alpha=0.1, closed_loop=True, sentinel=SMALL)
    run = LiveRun(s)
    run.advance()
    chain = run.chain
    assert chain.k == 5
    run.update(run.settings.replace(sentinel=SentinelParams(**{**SMALL.to_dict(), "theta": 0.6}), alpha=0.2))
    assert run.chain is chain and chain.sentinel.params.theta == 0.6  # the running sentinel
    assert run.advance()["alpha"] == 0.2
    run.update(run.settings.replace(sentinel=SentinelParams(**{**SMALL.to_dict(), "kappa": 0.01})))
    assert run.chain is not chain and run.chain.k == 10  # a new sentinel from the current step
    run.update(run.settings.replace(closed_loop=False))
    assert run.chain is None and run.advance()["step"] == 15
    with pytest.raises(ParameterError, match=r"theta must be <= 1; got 1\.5"):
        SentinelParams(theta=1.5)


@pytest.mark.parametrize(("name", "value", "message"), [
    ("theta", 1.5, r"theta must be <= 1; got 1\.5"),
    ("theta", -1.2, r"theta must be >= -1; got -1\.2"),
    ("kappa", -0.001, r"kappa must be >= 0; got -0\.001"),
    ("width", 0.0, r"width must be > 0; got 0\.0"),
    ("theta", None, r"theta must be a finite number; got None"),
])
def test_closed_loop_widgets_refuse_bad_values(name, value, message):
    """The page's closed-loop block reads its widgets into SentinelParams, whose one-line message
    the page shows; a preset sets the widgets."""
    from myometrium.app.server import SENTINEL_PRESET, closed_loop_group

    g = closed_loop_group(Settings())
    assert g.read(Settings()) == Settings()  # the widgets start at the defaults
    g.widgets[name].value = value
    with pytest.raises(ParameterError, match=message):
        g.read(Settings())
    g.load(presets()[SENTINEL_PRESET])
    s = g.read(Settings())
    assert s.closed_loop and s.sentinel == SentinelParams()
    g.widgets["metric"].value, g.widgets["refractory"].value = "maxpeak", 100.0
    assert g.read(Settings()).sentinel == SentinelParams(metric="maxpeak", refractory=100.0)


@pytest.mark.parametrize("host", ["127.0.0.1", "127.5.0.1", "::1", "localhost"])
def test_loopback_hosts_allowed(host):
    assert check_host(host) == host


@pytest.mark.parametrize("host", ["0.0.0.0", "192.168.1.4", "::", "example.org"])
def test_other_hosts_refused_unless_asked(host):
    with pytest.raises(ParameterError, match="--allow-remote"):
        check_host(host)
    assert check_host(host, allow_remote=True) == host


def test_cli_refuses_non_loopback_before_binding(capsys):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    assert main(["explore", "--host", "0.0.0.0", "--port", str(port)]) == 2
    err = capsys.readouterr().err
    assert "--host must be a loopback address" in err and len(err.strip().splitlines()) == 1
    with socket.socket() as s:  # nothing was bound
        s.bind(("0.0.0.0", port))


# ------------------------------------------------------------------------------- the browser


def _shadow_text(page, css: str) -> str:
    # a Bokeh widget draws its text inside its shadow root, after its <style> elements
    return page.locator(css).first.evaluate(
        "e => e.shadowRoot ? Array.from(e.shadowRoot.children).filter(c => c.tagName !== 'STYLE' "
        "&& c.tagName !== 'LINK').map(c => c.textContent).join('') : e.textContent")


def _wait_text(page, css: str, pattern: str, timeout: float) -> str:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        txt = _shadow_text(page, css)
        if re.search(pattern, txt):
            return txt
        page.wait_for_timeout(200)
    raise AssertionError(f"{css} never matched {pattern!r}; last: {txt!r}")


@pytest.fixture
def server():
    """``myometrium explore`` on a free loopback port, as a user starts it; yields its URL."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = dict(os.environ)
    proc = subprocess.Popen([sys.executable, "-m", "myometrium", "explore", "--port", str(port), "--L", "32"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    try:
        url, lines, t0 = None, [], time.monotonic()
        while url is None and time.monotonic() - t0 < 300:
            r, _, _ = select.select([proc.stdout], [], [], 1.0)
            if r:
                line = proc.stdout.readline()
                if not line and proc.poll() is not None:
                    break
                lines.append(line)
                m = re.search(r"explorer at (http://127\.0\.0\.1:\d+/)", line)
                url = m.group(1) if m else None
        assert url is not None, "".join(lines)
        yield url
    finally:
        proc.terminate()
        proc.wait(timeout=30)


@pytest.mark.slow
@pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="Debian's Chromium (/usr/bin/chromium) is not installed; "
                    ".ci/run installs it (apt-get install chromium)")
def test_page_in_chromium(server, tmp_path):
    """The page loads without console errors; Step advances the clock; a click plots a site's V(t);
    moving the n_c slider draws
    a new realisation (the picture changes); an unstable dt shows the engine's message and the
    page keeps working once dt is fixed."""
    from playwright.sync_api import sync_playwright

    errors: list[str] = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(server)
            _wait_text(page, ".w-status", r"t = 0\.0", 120)
            # the first Step may compile the kernels for this lattice size (minutes on a fresh install)
            page.locator(".w-step button").click()
            _wait_text(page, ".w-status", r"t = 1\.0\s", 600)
            canvas = page.locator(".w-lattice").first
            # a click on a site plots its V(t) (the frames in the ring so far: one)
            page.locator(".w-lattice .bk-events").first.click(position={"x": 250, "y": 250})
            page.wait_for_function("() => Bokeh.documents[0].get_model_by_name('site_trace').data.t.length == 1",
                                   timeout=30_000)
            before = canvas.screenshot()
            handle = page.locator(".w-nc .noUi-handle").first
            handle.focus()
            for _ in range(10):
                handle.press("ArrowLeft")  # n_c 0.70 -> 0.60 in steps of 0.01
            _wait_text(page, ".w-status", r"new realisation: L = 32, n_c = 0\.6,", 60)
            page.wait_for_timeout(500)
            after = canvas.screenshot()
            assert before != after
            (tmp_path / "before.png").write_bytes(before)
            (tmp_path / "after.png").write_bytes(after)
            # an unstable time step: the engine's message in the page
            dt = page.locator(".w-dt input").first
            dt.fill("1")
            dt.press("Enter")
            page.wait_for_timeout(500)
            page.locator(".w-step button").click()
            txt = _wait_text(page, ".w-message", r"dt must be <=", 60)
            assert "RK4 stability bound" in txt
            # ... and the app is alive: fix dt, step again
            dt.fill("0.1")
            dt.press("Enter")
            page.wait_for_timeout(500)
            page.locator(".w-step button").click()
            _wait_text(page, ".w-status", r"t = 1\.0\s", 60)
            assert _shadow_text(page, ".w-message").strip() == ""
            page.screenshot(path=str(tmp_path / "page.png"))
        finally:
            browser.close()
    assert errors == []


@pytest.mark.slow
@pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="Debian's Chromium (/usr/bin/chromium) is not installed; "
                    ".ci/run installs it (apt-get install chromium)")
def test_closed_loop_in_chromium(server, tmp_path):
    """The closed loop switched on: Step and Play update the page (the status line's tau_K, the
    alpha(t) trace) without console errors; theta = 1.5 shows SentinelParams' one-line message and
    the page keeps working once theta is fixed."""
    from playwright.sync_api import sync_playwright

    errors: list[str] = []
    n_alpha = "() => Bokeh.documents[0].get_model_by_name('traces').data.alpha.length"
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 1100})
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(server)
            _wait_text(page, ".w-status", r"t = 0\.0", 120)
            page.locator(".w-closed_loop button").click()
            page.wait_for_timeout(500)
            page.locator(".w-step button").click()
            # the first tau_K comes after N_win + (W - 1) Delta = 15,872 steps
            _wait_text(page, ".w-status", r"t = 1\.0\s.*closed loop: tau_K from t = 1587\.2, pulses = 0", 600)
            assert "Closed loop: on" in _shadow_text(page, ".w-closed_loop")
            assert page.evaluate(n_alpha) == 1
            page.locator(".w-play button").click()
            page.wait_for_function(f"() => ({n_alpha})() >= 10", timeout=60_000)
            page.locator(".w-play button").click()
            page.wait_for_timeout(500)
            alpha = page.evaluate("() => Array.from(Bokeh.documents[0].get_model_by_name('traces').data.alpha)")
            assert len(alpha) >= 10 and all(a == 0.0 for a in alpha)  # alpha = 0 and no pulse yet
            # a theta outside [-1, 1]: SentinelParams' message, on one line
            theta = page.locator(".w-theta input").first
            theta.fill("1.5")
            theta.press("Enter")
            txt = _wait_text(page, ".w-message", r"theta must be <= 1; got 1\.5", 60)
            assert "\n" not in txt.strip()
            theta.fill("0.5")
            theta.press("Enter")
            page.wait_for_timeout(500)
            assert _shadow_text(page, ".w-message").strip() == ""
            before = page.evaluate(n_alpha)
            page.locator(".w-step button").click()
            page.wait_for_function(f"() => ({n_alpha})() == {before + 1}", timeout=60_000)
            page.screenshot(path=str(tmp_path / "closed_loop.png"))
        finally:
            browser.close()
    assert errors == []
