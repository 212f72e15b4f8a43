"""The explorer: its run (app/session.py) against one long simulate call, the loopback rule, and
the page in a real browser (Playwright driving Debian's Chromium)."""

from __future__ import annotations

import dataclasses
import math
import os
import re
import select
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from myometrium.analysis.sentinel import SentinelController, SentinelParams, pulse_offset
from myometrium.app.server import (
    PATHWAY_PRESETS,
    REFRACTORY_PRESET,
    check_host,
    pathways_group,
    presets,
)
from myometrium.app.session import LiveRun, Settings, Shifted, release_steps
from myometrium.cli import main
from myometrium.engine import simulate, tissues_for
from myometrium.errors import ParameterError, UnstableTimeStepError
from myometrium.params import (
    ControlMapParams,
    ControlParams,
    IntegrationParams,
    SimulationConfig,
    Tabulated,
    TissueParams,
)
from myometrium.tissue import member_rng, realise_tissue

CHROMIUM = "/usr/bin/chromium"


@pytest.mark.parametrize("ahead", [0, 1])
def test_streamed_frames_are_the_one_long_run(ahead):
    """Without noise, 12 frames of 7 steps are the frames of one 84-step simulate call (V and mu
    bit for bit at every frame); the final state after close() is that of one call to the step the
    producer reached (84, or one frame further when it computes one ahead)."""
    s = Settings(L=12, D=0.8, nc=0.6, alpha=0.05, f=0.9, seed=4, steps_per_frame=7)
    run = LiveRun(s, history=5, ahead=ahead)
    frames = [run.advance() for _ in range(12)]
    cfg = SimulationConfig(tissue=TissueParams(L=12, D=0.8, nc=0.6, f=0.9), control=ControlParams(alpha=0.05),
                           integration=IntegrationParams(steps=84), seed=4)
    ds = simulate(cfg)
    fr = frames[-1]
    assert fr["step"] == 84 and fr["t"] == pytest.approx(8.4)
    np.testing.assert_array_equal(fr["V"], ds.V.values[0])
    np.testing.assert_array_equal(fr["mu"], ds.mu.values[0])
    mid = simulate(dataclasses.replace(cfg, integration=IntegrationParams(steps=35)))
    np.testing.assert_array_equal(frames[4]["V"], mid.V.values[0])
    run.close()
    assert not run.streaming and run.run_step == 84 + 7 * ahead
    end = ds if ahead == 0 else simulate(dataclasses.replace(cfg, integration=IntegrationParams(steps=91)))
    for i, v in enumerate(("V", "g", "Vp", "mu")):
        np.testing.assert_array_equal(run.state[i], end[v].values[0])
    # the ring holds the last 5 frames, oldest first
    t, V = run.site_trace(3, 7)
    np.testing.assert_allclose(t, [5.6, 6.3, 7.0, 7.7, 8.4])
    assert V[-1] == np.float32(ds.V.values[0, 3, 7])


#: every model feature whose state lives inside one simulate call, and the pathways' inputs
NOISY = Settings(L=12, D=1.0, nc=0.6, alpha=0.2, f=0.9, seed=4, sigma=0.02, sigma_target=0.08, sigma_t0=0.5,
                 sigma_ramp=4.5, ell_n=1.5, tau_n=2.0, D_target=0.6, D_t0=2.0, D_ramp=4.0,
                 release="uniform", release_t0=1.0, release_t1=7.0, refractory_t=3.0, refractory_V=0.5,
                 steps_per_frame=6)


def test_streamed_noise_ou_and_refractory_are_one_simulate_call():
    """Noise (a sigma(t) ramp, correlated in space over ell_n = 1.5 and in time over tau_n = 2),
    a D(t) ramp, uniform release times and the refractory controller, played for 20 frames of 6
    steps: V and mu of every frame are bit for bit those of one simulate call of the same config
    over the same steps (the engine draws the tissue and the release times itself)."""
    run = LiveRun(NOISY, history=5)
    frames = [run.advance() for _ in range(20)]
    run.close()
    for n in (1, 7, 20):
        ds = simulate(NOISY.replace(steps_per_frame=6 * n).config(), backend="sweep")
        np.testing.assert_array_equal(frames[n - 1]["V"], ds.V.values[0])
        np.testing.assert_array_equal(frames[n - 1]["mu"], ds.mu.values[0])
    # each feature acts: without it the run is another one
    for off in ({"tau_n": 0.0}, {"refractory_t": 0.0}, {"ell_n": 0.0}, {"sigma": 0.0, "sigma_target": None}):
        other = simulate(NOISY.replace(steps_per_frame=120, **off).config(), backend="sweep")
        assert np.abs(other.V.values[0] - frames[-1]["V"]).max() > 1e-3, off


def test_pause_and_ahead_do_not_change_the_bits():
    """Frames asked for with pauses between them (the producer waits), or computed one ahead, are
    the frames played without a pause; the same seed gives the same bits."""
    a = LiveRun(NOISY, history=5)
    b = LiveRun(NOISY, history=5, ahead=1)
    fa = []
    for k in range(10):
        fa.append(a.advance())
        if k in (2, 6):
            time.sleep(0.3)
    fb = [b.advance() for _ in range(10)]
    for x, y in zip(fa, fb):
        np.testing.assert_array_equal(x["V"], y["V"])
        np.testing.assert_array_equal(x["mu"], y["mu"])
        assert x["step"] == y["step"]
    a.close()
    b.close()


@pytest.mark.parametrize("ahead", [0, 1])
def test_a_change_restarts_from_the_current_state(ahead):
    """A change of alpha after 5 frames ends the run at the last frame computed (frame 5, or 6
    with one frame computed ahead, which is still handed out); the frames before are those of one
    call of the old settings, and the run after starts from that call's final state (V, g, Vp,
    mu), on the lattice's clock (the ramps and the release times read at K dt on), with its own
    noise key and the OU variable and the refractory clock afresh: the frames of simulate from
    that state."""
    from myometrium.app.session import _noise_key
    from myometrium.tissue import Tissue

    s = NOISY
    run = LiveRun(s, history=5, ahead=ahead)
    before = [run.advance() for _ in range(5)]
    new = s.replace(alpha=0.35)
    assert run.update(new) is False
    K = 30 + 6 * ahead
    assert run.run_step == K and run.runs == 1
    old = simulate(s.replace(steps_per_frame=K).config(), backend="sweep")
    for i, v in enumerate(("V", "g", "Vp", "mu")):
        np.testing.assert_array_equal(run.state[i], old[v].values[0])  # the state the new run starts from
    after = [run.advance() for _ in range(4 + ahead)]
    run.close()
    handed = before + after
    assert [f["step"] for f in handed] == [6 * (k + 1) for k in range(9 + ahead)]
    np.testing.assert_array_equal(handed[K // 6 - 1]["V"], old.V.values[0])
    # the new run: simulate from the old call's final state, K steps on
    tissue = tissues_for(s.config(), [0])[0]
    k_rel = release_steps(tissue.release, s.dt)
    rel = np.where(np.isfinite(k_rel), np.maximum(k_rel - K, 0.0) * s.dt, np.inf)
    start = np.stack([old[v].values[0] for v in ("V", "g", "Vp", "mu")])
    cfg = dataclasses.replace(new.replace(steps_per_frame=24).config(), D_schedule=None, sigma_schedule=None,
                              control_map=ControlMapParams(refractory_t=3.0, refractory_V=0.5))
    t0 = K * s.dt
    ref = simulate(cfg, tissues=[Tissue(tissue.n_p, tissue.ctrl, start, tissue.gain, rel)],
                   schedules=[Shifted(new.schedule(), t0, s.dt)], member_ids=[0],
                   noise_keys=[_noise_key(s.seed, 1)], D_schedules=[Shifted(new.D_schedule(), t0, s.dt)],
                   sigma_schedules=[Shifted(new.sigma_schedule(), t0, s.dt)], backend="sweep")
    np.testing.assert_array_equal(handed[-1]["V"], ref.V.values[0])
    np.testing.assert_array_equal(handed[-1]["mu"], ref.mu.values[0])
    assert handed[-1]["alpha"] == 0.35 and handed[K // 6 - 1]["alpha"] == 0.2
    # the new run's key is its own: not the first run's
    assert _noise_key(s.seed, 1) != _noise_key(s.seed, 2)
    other = simulate(cfg, tissues=[Tissue(tissue.n_p, tissue.ctrl, start, tissue.gain, rel)],
                     schedules=[Shifted(new.schedule(), t0, s.dt)], member_ids=[0],
                     D_schedules=[Shifted(new.D_schedule(), t0, s.dt)],
                     sigma_schedules=[Shifted(new.sigma_schedule(), t0, s.dt)], backend="sweep")
    assert np.abs(other.V.values[0] - handed[-1]["V"]).max() > 1e-4


def test_a_run_that_reaches_its_horizon_goes_on(monkeypatch):
    """A run of bounded length (HORIZON_FRAMES frames) is followed by the next one from its final
    state: without noise the frames across the boundary are one long call's."""
    from myometrium.app import session

    monkeypatch.setattr(session, "HORIZON_FRAMES", 4)
    s = Settings(L=12, D=0.8, nc=0.6, alpha=0.05, f=0.9, seed=4, steps_per_frame=7, D_target=0.3, D_t0=1.0,
                 D_ramp=5.0, release="front", release_t0=0.5, release_speed=1.0)
    run = LiveRun(s, history=5)
    frames = [run.advance() for _ in range(11)]
    run.close()
    assert run.runs == 3
    ds = simulate(s.replace(steps_per_frame=77).config(), backend="sweep")
    np.testing.assert_array_equal(frames[-1]["V"], ds.V.values[0])
    np.testing.assert_array_equal(frames[-1]["mu"], ds.mu.values[0])


def test_the_producer_thread_ends():
    """close(), a reset, the LiveRun's collection and the page's Bokeh session end each stop and join
    the producer thread: no thread is left behind."""
    import gc

    def streams():
        return [t for t in threading.enumerate() if t.name == "myometrium-stream"]

    assert streams() == []
    run = LiveRun(Settings(L=8, steps_per_frame=3))
    run.advance()
    assert run.streaming and len(streams()) == 1
    run.close()
    assert streams() == [] and not run.streaming
    assert run.advance()["step"] == 6  # and it plays on
    run.reset()
    assert streams() == []
    run.advance()
    th = streams()
    del run
    gc.collect()
    th[0].join(timeout=10)
    assert streams() == []
    # the page: its Bokeh session's end closes its run
    from bokeh.document import Document
    from bokeh.events import ButtonClick

    from myometrium.app.server import make_document

    doc = Document()
    make_document(doc, Settings(L=8, steps_per_frame=3))
    step = doc.select_one({"name": "step"})
    doc.callbacks.trigger_event(ButtonClick(step))
    assert "t = 0.3" in doc.select_one({"name": "status"}).text
    assert len(streams()) == 1
    for cb in list(doc.session_destroyed_callbacks):
        cb(None)
    assert streams() == []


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
    V = run.V.copy()
    assert run.update(run.settings.replace(alpha=0.2, D=0.5)) is False
    np.testing.assert_array_equal(run.state[0], V)  # the next run starts from the frame shown
    assert run.step == run.run_step == 3
    for change in ({"nc": 0.6}, {"seed": 2}, {"f": 1.0}, {"L": 10}):
        assert run.update(run.settings.replace(**change)) is True
        assert run.step == 0 and not run.streaming
        s = run.settings
        want = realise_tissue(TissueParams(L=s.L, nc=s.nc, f=s.f), member_rng(s.seed, 0, 0))
        np.testing.assert_array_equal(run.tissue.ctrl, want.ctrl)
        np.testing.assert_array_equal(run.state, want.init)
        np.testing.assert_array_equal(run.V, want.init[0])


def test_unstable_step_raises_the_engines_error_and_keeps_the_state():
    run = LiveRun(Settings(L=8, steps_per_frame=2))
    run.advance()
    run.update(run.settings.replace(dt=1.0))
    before = run.state.copy()
    with pytest.raises(UnstableTimeStepError, match=r"dt must be <= .*RK4 stability bound"):
        run.advance()
    assert not run.streaming and run.step == run.run_step == 2
    np.testing.assert_array_equal(run.state, before)
    run.update(run.settings.replace(dt=0.1))
    assert run.advance()["step"] == 4
    run.close()


def test_presets_are_the_papers_cases():
    from myometrium.analysis.meanfield import alpha_c_two_cell

    ac = alpha_c_two_cell(1.0, 0.7, 0.7)
    p = presets()
    gains = sorted(s.alpha for k, s in p.items() if k.startswith("Fig. 2b"))
    assert gains == pytest.approx([0.0, 0.9 * ac, 1.5 * ac], abs=1e-4)
    noisy = [s for s in p.values() if s.sigma > 0]
    assert len(noisy) == 3 and all(s.alpha == pytest.approx(ac + 0.01, abs=1e-4) and s.sigma == 0.05 for s in noisy)
    # the controller that fails to re-engage: near the boundary with noise, off for 100 after a crossing
    r = p[REFRACTORY_PRESET]
    assert r.refractory_t == 100.0 and r.refractory_V == 0.5 and r.sigma == 0.05 and not r.closed_loop
    assert any(s.t_withdraw is not None for s in p.values())
    # the closed loop: near the boundary, the sentinel on with the paper's defaults
    (loop,) = [s for s in p.values() if s.closed_loop]
    assert loop.sigma == 0.05 and loop.sentinel == SentinelParams()


#: a sentinel small enough to fire within a short run: windows of 64 steps every 16, tau_K over 6
SMALL = SentinelParams(window=64, ews_stride=16, stride=16, W=6, theta=0.3, kappa=0.005, width=3.2,
                       refractory=6.4, field="V")


@pytest.mark.parametrize("ahead", [0, 1])
def test_streamed_closed_loop_is_the_one_long_run(ahead):
    """The sentinel in one streamed run of 144 frames of 7 steps (the sentinel's decisions every 16
    steps fall inside frames) gives the bits of one 1008-step
    ``simulate(controller=SentinelController)`` call: the V field, every window's tau_K, every
    pulse time and alpha(t) at every frame. alpha(t) is also the open-loop withdrawal plus
    kappa clip(t - t*, 0, w) summed over the pulses (Sec. 4)."""
    s = Settings(L=12, D=0.8, nc=0.6, alpha=0.3, f=0.9, seed=4, steps_per_frame=7, t_withdraw=30.0,
                 t_fall=60.0, closed_loop=True, sentinel=SMALL)
    run = LiveRun(s, history=5, ahead=ahead)
    frames = [run.advance() for _ in range(144)]
    run.close()
    ref_ctrl = SentinelController(SMALL)
    ds = simulate(s.replace(steps_per_frame=1008).config(), tissues=[run.tissue], schedules=[s.schedule()],
                  member_ids=[0], controller=ref_ctrl, backend="sweep")
    np.testing.assert_array_equal(frames[-1]["V"], ds.V.values[0])
    np.testing.assert_array_equal(frames[-1]["mu"], ds.mu.values[0])
    if ahead == 0:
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
    if ahead == 0:
        assert run.chain.sentinel.result().sizes.get("ctrl_window", 0) == 0
        assert run.chain.sentinel.observers[0].result().sizes["window"] == 0
    assert frames[-1]["tau_K"] == tau[-1]


def test_closed_loop_across_restarts_is_the_one_long_run():
    """The sentinel lives on through runs that start off its decision grid (a restart after 9
    frames of 7 steps; a D(t) ramp and a front release on the lattice's clock): the frames are one
    simulate(controller=...) call's."""
    s = Settings(L=12, D=0.8, nc=0.6, alpha=0.3, f=0.9, seed=4, steps_per_frame=7, closed_loop=True, sentinel=SMALL,
                 D_target=0.4, D_t0=2.0, D_ramp=20.0, release="front", release_t0=5.0, release_speed=0.5)
    run = LiveRun(s, history=5)
    frames = [run.advance() for _ in range(9)]
    chain = run.chain
    # a new open-loop alpha(t) (a withdrawal long after the run: the same gains) starts a new run
    # at step 63 with the same sentinel
    run.update(s.replace(t_withdraw=1000.0))
    assert run.chain is chain
    frames += [run.advance() for _ in range(31)]
    assert chain.origin == 63 and chain.stride == 1  # gcd(16, 63 mod 16)
    run.close()
    cfg = s.replace(steps_per_frame=280).config()
    ds = simulate(cfg, schedules=[s.schedule()], member_ids=[0], controller=SentinelController(SMALL), backend="sweep")
    np.testing.assert_array_equal(frames[-1]["V"], ds.V.values[0])
    np.testing.assert_array_equal(frames[-1]["mu"], ds.mu.values[0])
    assert [f["step"] for f in frames] == list(range(7, 281, 7))


def test_closed_loop_settings_act_on_or_restart_the_sentinel():
    s = Settings(L=8, nc=0.5, seed=1, steps_per_frame=5, alpha=0.1, closed_loop=True, sentinel=SMALL)
    run = LiveRun(s)
    run.advance()
    chain = run.chain
    assert chain.origin == 0
    run.update(run.settings.replace(sentinel=SentinelParams(**{**SMALL.to_dict(), "theta": 0.6}), alpha=0.2))
    assert run.chain is chain and chain.sentinel.params.theta == 0.6  # the running sentinel
    assert run.advance()["alpha"] == 0.2 and chain.origin == 5
    run.update(run.settings.replace(sentinel=SentinelParams(**{**SMALL.to_dict(), "kappa": 0.01})))
    assert run.chain is not chain and run.chain.k0 == 10  # a new sentinel from the current step
    run.update(run.settings.replace(closed_loop=False))
    assert run.chain is None and run.advance()["step"] == 15
    run.close()
    with pytest.raises(ParameterError, match=r"theta must be <= 1; got 1\.5"):
        SentinelParams(theta=1.5)
    # a frame is one chunk of the engine's, whose buffer holds 128 MiB of one field
    with pytest.raises(ParameterError, match=r"steps per frame must be <= 1024 with the closed loop on at L = 128"):
        s.replace(L=128, steps_per_frame=1025).config()
    s.replace(L=128, steps_per_frame=1024).config()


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


# ------------------------------------------------------------------------------- the pathways
def _play(run: LiveRun, frames: list[int]) -> list[dict]:
    """Advance ``run`` by frames of the given lengths (steps per frame changed between them: each
    change starts a new run), then close it (its state is then the one at the last frame)."""
    out = []
    for n in frames:
        run.update(run.settings.replace(steps_per_frame=n))
        out.append(run.advance())
    run.close()
    return out


#: frame lengths that put run boundaries everywhere but at round numbers: 84 steps in 14 runs
FRAMES = [7, 5, 3, 9, 1, 8, 6, 7, 2, 11, 4, 6, 5, 10]


def test_shifted_on_the_step_grid_gives_the_long_runs_values():
    """On a ramp, t + t0 differs from the engine's stamp (k0 + j/2) dt at round-off; with dt the
    shifted schedule returns the one long call's values exactly, and elsewhere it is t + t0."""
    from myometrium.params import BurnInRamp

    ramp = BurnInRamp(1.0, 0.3, t_burn=0.0, t_ramp=7.3)
    dt, K = 0.1, 37
    j = 0.5 * np.arange(41)
    want = ramp.alpha((K + j) * dt)
    np.testing.assert_array_equal(Shifted(ramp, K * dt, dt).alpha(j * dt), want)
    assert (Shifted(ramp, K * dt).alpha(j * dt) != want).any()  # the plain shift: not the same bits
    np.testing.assert_allclose(Shifted(ramp, K * dt).alpha(j * dt), want, rtol=0, atol=1e-14)
    assert Shifted(ramp, 3.7, 0.1).alpha(np.array([0.123]))[0] == ramp.alpha(np.array([0.123 + 3.7]))[0]


def test_release_steps_are_the_kernels_comparison():
    """k_i is the first k with k dt >= t_i, compared in floating point as the kernels do (3 dt
    rounds to 0.30000000000000004 > 0.3; t_i on a step is released at that step)."""
    dt = 0.1
    t = np.array([0.0, 0.3, 0.30000000000000004, 0.31, 1.0, 2.9, 123.4, np.inf])
    k = release_steps(t, dt)
    brute = [next(kk for kk in range(10_000) if kk * dt >= ti) if np.isfinite(ti) else np.inf for ti in t]
    np.testing.assert_array_equal(k, brute)


def test_chained_D_ramp_is_the_one_long_run():
    """A D(t) ramp (1 -> 0.3 over t in [1, 6]) played in 14 runs of uneven length gives the bits
    of one 84-step simulate call of the same config (``Settings.config``: ``D_schedule`` the ramp),
    and each frame reports D(t) of the ramp at its time."""
    s = Settings(L=12, D=1.0, nc=0.6, alpha=0.05, f=0.9, seed=4, D_target=0.3, D_t0=1.0, D_ramp=5.0)
    run = LiveRun(s, history=5)
    frames = _play(run, FRAMES)
    ds = simulate(s.replace(steps_per_frame=sum(FRAMES)).config(), backend="sweep")
    assert ds.attrs["D_schedules"]  # the one long call ran the ramp
    for i, v in enumerate(("V", "g", "Vp", "mu")):
        np.testing.assert_array_equal(run.state[i], ds[v].values[0])
    t = np.array([f["t"] for f in frames])
    np.testing.assert_allclose([f["D"] for f in frames], np.interp(t, [1.0, 6.0], [1.0, 0.3]), rtol=0, atol=1e-12)
    # the ramp matters: a constant D gives other bits
    other = simulate(s.replace(steps_per_frame=sum(FRAMES), D_target=None).config(), backend="sweep")
    assert np.abs(other.V.values[0] - run.state[0]).max() > 1e-3


@pytest.mark.parametrize("release", [
    {"release": "uniform", "release_t0": 0.5, "release_t1": 6.0},
    # t_i = row + 1 for speed 1 from t0 = 0.5: release times on the step grid (1.0 = 10 dt ...)
    {"release": "front", "release_t0": 0.5, "release_speed": 1.0},
])
def test_chained_release_is_the_one_long_run(release):
    """Released control played in 14 runs gives the bits of one 84-step simulate call whose
    tissue the engine draws itself (``tissues_for``: the release times from stream 2), and each
    frame's controlled fraction is the share of sites of C with t_i > t (the rule k dt >= t_i)."""
    s = Settings(L=12, D=0.8, nc=0.6, alpha=0.3, f=0.9, seed=4, **release)
    run = LiveRun(s, history=5)
    at_start = run.controlled_fraction()
    frames = _play(run, FRAMES)
    cfg = s.replace(steps_per_frame=sum(FRAMES)).config()
    ds = simulate(cfg, backend="sweep")
    for i, v in enumerate(("V", "g", "Vp", "mu")):
        np.testing.assert_array_equal(run.state[i], ds[v].values[0])
    tissue = tissues_for(cfg, [0])[0]
    ctrl = np.array([f["n_ctrl"] for f in frames])
    want = [np.mean(tissue.controlled & ~(f["step"] * s.dt >= tissue.release)) for f in frames]
    np.testing.assert_array_equal(ctrl, want)
    assert at_start == tissue.nc and ctrl[-1] < 0.5 * at_start  # released during the run
    # the release matters: without it the run is another one
    other = simulate(s.replace(steps_per_frame=sum(FRAMES), release="none").config(), backend="sweep")
    assert np.abs(other.mu.values[0] - run.state[3]).max() > 1e-3


@pytest.mark.parametrize(("change", "message"), [
    ({"D_target": 0.5, "D_ramp": -5.0}, r"^D ramp duration must be > 0 \(time units\); got -5\.0$"),
    ({"sigma_target": 0.1, "sigma_ramp": 0.0}, r"^sigma ramp duration must be > 0 \(time units\); got 0\.0$"),
    ({"D_target": -0.5}, r"^D target must be >= 0; got -0\.5$"),
    ({"D_target": 5.0}, r"^D target must be in \[0, \d\.\d+\] \(RK4 stability bound at dt = 0\.1\); got 5\.0 "),
    ({"sigma_target": 150.0}, r"^sigma target must be in \[0, 100\]; got 150\.0$"),
    ({"release": "uniform", "release_t0": 10.0, "release_t1": 5.0}, r"^release_t1 must be in \[10, inf\]; got 5\.0$"),
    ({"release": "front", "release_speed": 0.0}, r"^release_speed must be in \(0, inf\]; got 0\.0$"),
    ({"release": "map"}, r"^release must be one of none, uniform, front; got 'map'$"),
    ({"ell_n": -1.0}, r"^ell_n must be in \[0, 1000\]; got -1\.0$"),
    ({"tau_n": -2.0}, r"^tau_n must be in \[0, 1e\+06\]; got -2\.0$"),
    ({"refractory_t": -1.0}, r"^refractory_t must be in \[0, inf\]; got -1\.0$"),
    ({"refractory_V": math.nan}, r"^refractory_V must be finite; got nan$"),
])
def test_bad_pathway_values_are_refused(change, message):
    """Each bad value raises ParameterError with its one-line message, in a new run and in a
    running one (which keeps its state and settings)."""
    base = Settings(L=8, nc=0.5, seed=1, steps_per_frame=3)
    with pytest.raises(ParameterError, match=message):
        LiveRun(base.replace(**change))
    run = LiveRun(base)
    run.advance()
    before = run.state.copy()
    with pytest.raises(ParameterError, match=message) as info:
        run.update(run.settings.replace(**change))
    assert "\n" not in str(info.value)
    assert run.settings == base.replace(steps_per_frame=3) and run.step == 3
    np.testing.assert_array_equal(run.state, before)


def test_D_bound_is_the_engines():
    """The D target refused is the first the engine refuses: just below the printed bound a
    constant D runs, just above it the engine's own step check fails."""
    s = Settings(L=8, nc=0.5, seed=1, steps_per_frame=3)
    with pytest.raises(ParameterError) as info:
        LiveRun(s.replace(D_target=5.0))
    hi = float(re.search(r"in \[0, ([0-9.]+)\]", str(info.value)).group(1))
    LiveRun(s.replace(D=hi * 0.999)).advance()
    with pytest.raises(UnstableTimeStepError):
        LiveRun(s.replace(D=hi * 1.001)).advance()
    LiveRun(s.replace(D_target=hi * 0.999))  # accepted


def test_release_settings_redraw_the_times_and_keep_the_state():
    """A change of the release (kind or times) redraws the release times from stream 2, as the
    engine draws them, without a new realisation; a site whose new time is past is released at
    the next step."""
    run = LiveRun(Settings(L=8, nc=0.5, seed=1, steps_per_frame=20, alpha=0.3))
    run.advance()
    assert run.controlled_fraction() == run.tissue.nc
    new = run.settings.replace(release="uniform", release_t0=0.0, release_t1=4.0)
    assert run.update(new) is False and run.step == 20
    want = tissues_for(new.config(), [0])[0].release
    np.testing.assert_array_equal(run.tissue.release, want)
    np.testing.assert_array_equal(run.controlled_fraction(), np.mean(run.tissue.controlled & (want > 2.0)))
    run.advance()  # t = 4: every site released
    assert run.controlled_fraction() == 0.0


def test_pathway_presets_and_widgets():
    """One preset per pathway, from the quiescent side (alpha = 2 alpha_c at D = 1), each crossing
    into the mean-field oscillating region (alpha_c^(2cell) of its end point above its alpha);
    the pathway block's widgets load a preset and read it back, and pass bad values through."""
    from myometrium.analysis.meanfield import alpha_c_two_cell

    p = presets()
    ac = alpha_c_two_cell(1.0, 0.7, 0.7)
    got = [p[k] for k in PATHWAY_PRESETS]
    assert all(s.alpha == pytest.approx(2 * ac, abs=1e-4) and s.D == 1.0 for s in got)
    cd, ru, rf, ng = got
    assert alpha_c_two_cell(cd.D_target, 0.7, 0.7) > cd.alpha > alpha_c_two_cell(1.0, 0.7, 0.7)
    assert ru.release == "uniform" and rf.release == "front"
    # the release empties C; the mean-field boundary is crossed on the way (n_c = 0.3)
    assert alpha_c_two_cell(1.0, 0.3, 0.7) > ru.alpha and ru.release_t1 > ru.release_t0 >= 400
    assert ng.sigma_target > 0 and ng.ell_n > 0
    g = pathways_group(Settings())
    assert g.read(Settings()) == Settings()
    for s in got:
        g.load(s)
        assert g.read(Settings()).replace(alpha=s.alpha, steps_per_frame=s.steps_per_frame) == s
        LiveRun(s.replace(L=8), history=1)  # valid
    # the refractory preset and tau_n: loaded, read back, and their bad values reach the params
    r = p[REFRACTORY_PRESET]
    g.load(r)
    assert g.read(Settings()).replace(alpha=r.alpha, sigma=r.sigma) == r
    g.widgets["tau_n"].value = 5
    assert g.read(Settings()).tau_n == 5.0 and isinstance(g.read(Settings()).tau_n, float)
    g.widgets["tau_n"].value = -1.0
    with pytest.raises(ParameterError, match=r"tau_n must be in \[0, 1e\+06\]; got -1\.0"):
        g.read(Settings()).config()
    g.widgets["tau_n"].value, g.widgets["refractory_t"].value = 0.0, -3.0
    with pytest.raises(ParameterError, match=r"refractory_t must be in \[0, inf\]; got -3\.0"):
        g.read(Settings()).config()
    g.load(Settings())
    g.widgets["release_t0"].value, g.widgets["release_t1"].value = 100.0, 50.0
    g.widgets["release"].value = "uniform"
    with pytest.raises(ParameterError, match=r"release_t1 must be in \[100, inf\]; got 50\.0"):
        g.read(Settings()).config()
    g.widgets["D_ramp"].value = None
    with pytest.raises(ParameterError, match=r"D ramp duration must be a number; got None"):
        g.read(Settings())


@pytest.mark.slow
@pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="Debian's Chromium (/usr/bin/chromium) is not installed; "
                    ".ci/run installs it (apt-get install chromium)")
def test_pathways_in_chromium(server, tmp_path):
    """A pathway preset chosen and played: the picture and the traces (D, sigma, the controlled
    fraction) update without console errors; the release moved to t0 = 0 empties the controlled
    fraction at once; a negative ramp duration shows its one-line message and the page keeps
    working once it is fixed."""
    from playwright.sync_api import sync_playwright

    errors: list[str] = []
    traces = "() => Bokeh.documents[0].get_model_by_name('traces').data"
    n_pts = f"() => ({traces})().t.length"
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        try:
            page = browser.new_page(viewport={"width": 1600, "height": 1400})
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(server)
            _wait_text(page, ".w-status", r"t = 0\.0", 120)
            page.locator(".w-preset select").first.select_option("Pathway: control released as a front")
            _wait_text(page, ".w-status", r"new realisation: L = 64, n_c = 0\.7,", 60)
            assert page.locator(".w-release select").first.input_value() == "front"
            canvas = page.locator(".w-lattice").first
            before = canvas.screenshot()
            # the first frames at L = 64 may compile the kernels for this lattice size
            page.locator(".w-play button").click()
            page.wait_for_function(f"() => ({n_pts})() >= 10", timeout=600_000)
            page.locator(".w-play button").click()
            page.wait_for_timeout(500)
            assert canvas.screenshot() != before
            d = page.evaluate(traces)
            assert all(x == 1.0 for x in d["D"]) and all(x == 0.0 for x in d["sigma"])
            assert d["n_ctrl"][-1] == pytest.approx(0.7, abs=0.03)  # the front leaves at t = 500
            assert d["t"][-1] == pytest.approx(2.0 * len(d["t"]))  # 20 steps a frame
            # the front from t0 = 0 at 0.5 rows per time unit: rows with t_i < t are released now
            t0 = page.locator(".w-release_t0 input").first
            t0.fill("0")
            t0.press("Enter")
            page.wait_for_timeout(500)
            page.locator(".w-step button").click()
            page.wait_for_function(f"() => ({n_pts})() == {len(d['t']) + 1}", timeout=60_000)
            d2 = page.evaluate(traces)
            t_now = d2["t"][-1]
            assert d2["n_ctrl"][-1] < d["n_ctrl"][-1] - 0.2  # ~ 0.7 (1 - 0.5 t / 64) of the sites
            assert d2["n_ctrl"][-1] == pytest.approx(0.7 * max(0.0, 1 - 0.5 * t_now / 64), abs=0.05)
            assert re.search(r"controlled = 0\.\d{3}", _shadow_text(page, ".w-status"))
            # a bad value: the package's one-line message, and the page keeps working
            page.locator(".w-preset select").first.select_option("Pathway: coupling falls")
            _wait_text(page, ".w-status", r"new realisation", 60)
            ramp = page.locator(".w-D_ramp input").first
            ramp.fill("-5")
            ramp.press("Enter")
            txt = _wait_text(page, ".w-message", r"D ramp duration must be > 0 \(time units\); got -5\.0", 60)
            assert "\n" not in txt.strip()
            ramp.fill("200")
            ramp.press("Enter")
            page.wait_for_timeout(500)
            assert _shadow_text(page, ".w-message").strip() == ""
            page.locator(".w-step button").click()
            _wait_text(page, ".w-status", r"t = 2\.0\s.*D = 1\s", 60)
            page.screenshot(path=str(tmp_path / "pathways.png"))
        finally:
            browser.close()
    assert errors == []


@pytest.mark.slow
@pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="Debian's Chromium (/usr/bin/chromium) is not installed; "
                    ".ci/run installs it (apt-get install chromium)")
def test_refractory_preset_in_chromium(server, tmp_path):
    """The preset with the refractory controller (and tau_n set on the page) plays without
    console errors: the picture and the traces update, the fields show the preset's values, and
    a negative tau_n shows its one-line message."""
    from playwright.sync_api import sync_playwright

    errors: list[str] = []
    n_pts = "() => Bokeh.documents[0].get_model_by_name('traces').data.t.length"
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        try:
            page = browser.new_page(viewport={"width": 1600, "height": 1400})
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(server)
            _wait_text(page, ".w-status", r"t = 0\.0", 120)
            page.locator(".w-preset select").first.select_option(REFRACTORY_PRESET)
            _wait_text(page, ".w-status", r"new realisation: L = 64, n_c = 0\.7,", 60)
            assert float(page.locator(".w-refractory_t input").first.input_value()) == 100.0
            tau = page.locator(".w-tau_n input").first
            tau.fill("2")
            tau.press("Enter")
            page.wait_for_timeout(500)
            canvas = page.locator(".w-lattice").first
            before = canvas.screenshot()
            page.locator(".w-play button").click()
            page.wait_for_function(f"() => ({n_pts})() >= 15", timeout=600_000)
            page.locator(".w-play button").click()
            page.wait_for_timeout(500)
            assert canvas.screenshot() != before
            n = page.evaluate(n_pts)
            d = page.evaluate("() => Bokeh.documents[0].get_model_by_name('traces').data")
            assert d["t"][-1] == pytest.approx(n * 1.0)  # 10 steps a frame, one continuous clock
            assert all(x == 0.05 for x in d["sigma"])
            tau.fill("-1")
            tau.press("Enter")
            txt = _wait_text(page, ".w-message", r"tau_n must be in \[0, 1e\+06\]; got -1\.0", 60)
            assert "\n" not in txt.strip()
            tau.fill("2")
            tau.press("Enter")
            page.wait_for_timeout(500)
            page.locator(".w-step button").click()
            page.wait_for_function(f"() => ({n_pts})() == {n + 1}", timeout=60_000)
            assert _shadow_text(page, ".w-message").strip() == ""
            page.screenshot(path=str(tmp_path / "refractory.png"))
        finally:
            browser.close()
    assert errors == []


@pytest.mark.slow
@pytest.mark.parametrize("name", PATHWAY_PRESETS)
def test_pathway_presets_cross_within_the_ramp(name):
    """Each pathway preset as played (L = 64, 20 steps a frame): quiescent when its pathway starts
    at t = 500 (f_o < 0.05) and oscillating 100 time units later (f_o > 0.3), the numbers the
    presets' docstring and docs/see.md quote; D, sigma and the controlled fraction move as set."""
    s = presets()[name]
    run = LiveRun(s.replace(steps_per_frame=500), history=1)
    fr = {}
    for _ in range(12):
        f = run.advance()
        fr[round(f["t"])] = f
    assert fr[500]["f_o"] < 0.05 and fr[600]["f_o"] > 0.3
    if s.D_target is not None:
        assert fr[600]["D"] == pytest.approx(0.55) and fr[500]["D"] == 1.0
    if s.release == "uniform":
        assert fr[600]["n_ctrl"] == pytest.approx(0.35, abs=0.03)  # half the controlled sites released
    if s.release == "front":
        assert fr[600]["n_ctrl"] == pytest.approx(fr[500]["n_ctrl"] * (1 - 50 / 64), abs=0.03)
    if s.sigma_target is not None:
        assert fr[600]["sigma"] == pytest.approx(0.05) and fr[500]["sigma"] == 0.0
