"""The explorer: a Bokeh server application over :class:`myometrium.app.session.LiveRun`.

Why Bokeh (and not Panel): the page needs a handful of widgets, an image updated many times a
second and a few streaming line plots; Bokeh's server gives all of them, sends the image as a
binary buffer over its websocket and is one dependency. Panel is built on Bokeh and would add its
own layer (and dependencies) for no feature used here. The server is embedded
(:class:`bokeh.server.server.Server`), so ``myometrium explore`` is one process.

The server binds 127.0.0.1 by default; any other address is refused unless ``allow_remote`` is
given (:func:`check_host`), since the page runs simulations on the host's CPUs for whoever can
reach it.
"""

from __future__ import annotations

import html
import ipaddress
import math
import socket
import time
from collections import deque
from collections.abc import Callable

import numpy as np

from ..analysis.ews import METRICS, SUBSETS
from ..analysis.meanfield import alpha_c_two_cell
from ..analysis.sentinel import SentinelParams
from ..errors import MyometriumError, ParameterError
from ..model.stability import V_RANGE
from .session import LiveRun, Settings

__all__ = ["PATHWAY_PRESETS", "REFRACTORY_PRESET", "WidgetGroup", "check_host", "closed_loop_group", "make_document", "pathways_group",
           "presets", "serve"]

L_CHOICES = ("16", "32", "48", "64", "96", "128")
TRACE_POINTS = 2000  # points kept in each trace (rollover): the page's memory is bounded too
PULSE_POINTS = 500  # pulse marks kept
SENTINEL_PRESET = "Near the boundary, sentinel on"
#: the pathway presets (names in :func:`presets`)
PATHWAY_PRESETS = ("Pathway: coupling falls", "Pathway: control released uniformly",
                   "Pathway: control released as a front", "Pathway: noise grows")
#: the refractory controller near the boundary with noise (a name in :func:`presets`)
REFRACTORY_PRESET = "Controller fails to re-engage (refractory, noise)"


def presets() -> dict[str, Settings]:
    """The paper's cases at D = 1, n_c = 0.7, f = 0.7, L = 64.

    Gains are set relative to the two-cell mean-field threshold alpha_c^(2cell)(D, n_c)
    (:func:`myometrium.analysis.meanfield.alpha_c_two_cell`, SI Eq. A8), which the lattice's own
    alpha_c matches on average (Fig. 2a): Fig. 2b's three lattices (uncontrolled; just below
    alpha_c, 0.9 alpha_c; above it, 1.5 alpha_c as in the package's Fig. 2b), the lattice near the
    boundary with noise (alpha_c + 0.01 and sigma = 0.05, as Fig. 2d) and control withdrawn at
    term (4 alpha_c until t = 300, then 0: at that gain the initial transient has died out
    before the withdrawal; f_o = 0 from t ~ 205 in the documentation's L = 32 movie,
    docs/make_movies.sh), and the noisy lattice near the boundary again with the closed loop on
    (the sentinel of Sec. 3.3 with its defaults, :class:`~myometrium.analysis.sentinel.SentinelParams`).

    The pathways (:data:`PATHWAY_PRESETS`) start at alpha = 2 alpha_c, 20 steps a frame: there the
    initial transient dies out by t ~ 500 at L = 64 (f_o 0.05 at t = 400, 0.01 at 500; at
    1.2 alpha_c or 1.5 alpha_c a random start keeps f_o ~ 0.6 or ~ 0.4 past t = 800, which hides
    a pathway). From t = 500 each moves the lattice across the mean-field boundary within 200
    time units (a minute of play or less): the coupling falls from D = 1 to 0.1 (alpha_c^(2cell)
    passes 2 alpha_c(1) = 0.188 near D = 0.18); the control of every site is released, at
    uniform times in [500, 700] or as a front leaving the fundal edge at 0.5 rows per time unit
    (alpha_c^(2cell)(D = 1, n_c) passes 0.188 near n_c = 0.39); the noise amplitude grows from 0
    to 0.1, correlated over ell_n = 2 sites. Measured (L = 64, f_o at t = 500, 550, 600):
    0.01, 0.60, 0.89 as D falls; 0.01, 0.41, 0.69 for the uniform release; 0.01, 0.51, 0.88
    for the front; 0.01, 0.77, 0.97 as the noise grows (its f_o counts the noise-driven
    fluctuations of V above the power threshold).

    :data:`REFRACTORY_PRESET`: the noisy lattice near the boundary (alpha_c + 0.01, sigma = 0.05)
    with the refractory controller, refractory_t = 100 at the level refractory_V = 0.5: a site
    whose V crosses 0.5 upward loses its control for 100 time units, longer than a cell's
    period, so an excursion that the noise starts is not braked when it comes round again.
    """
    base = Settings(L=64, D=1.0, nc=0.7, f=0.7)
    ac = alpha_c_two_cell(base.D, base.nc, base.f)
    path = base.replace(alpha=round(2 * ac, 4), steps_per_frame=20)
    return {
        "Fig. 2b: uncontrolled (alpha = 0)": base.replace(alpha=0.0),
        "Fig. 2b: just below alpha_c": base.replace(alpha=round(0.9 * ac, 4)),
        "Fig. 2b: above alpha_c": base.replace(alpha=round(1.5 * ac, 4)),
        "Near the boundary with noise (sigma = 0.05)": base.replace(alpha=round(ac + 0.01, 4), sigma=0.05),
        "Control withdrawn at t = 300": base.replace(alpha=round(4 * ac, 4), t_withdraw=300.0),
        SENTINEL_PRESET: base.replace(alpha=round(ac + 0.01, 4), sigma=0.05, closed_loop=True,
                                      sentinel=SentinelParams()),
        PATHWAY_PRESETS[0]: path.replace(D_target=0.1, D_t0=500.0, D_ramp=200.0),
        PATHWAY_PRESETS[1]: path.replace(release="uniform", release_t0=500.0, release_t1=700.0),
        PATHWAY_PRESETS[2]: path.replace(release="front", release_t0=500.0, release_speed=0.5),
        PATHWAY_PRESETS[3]: path.replace(sigma_target=0.1, sigma_t0=500.0, sigma_ramp=200.0, ell_n=2.0),
        REFRACTORY_PRESET: base.replace(alpha=round(ac + 0.01, 4), sigma=0.05, refractory_t=100.0,
                                        refractory_V=0.5),
    }


def check_host(host: str, allow_remote: bool = False) -> str:
    """``host`` if the server may bind it: a loopback address (127.0.0.0/8, ::1, ``localhost``),
    or any address when ``allow_remote`` is given.

    Examples
    --------
    >>> check_host("127.0.0.1")
    '127.0.0.1'
    >>> check_host("0.0.0.0")
    Traceback (most recent call last):
    ...
    myometrium.errors.ParameterError: --host must be a loopback address (127.0.0.1, ::1 or localhost) unless --allow-remote is given; got '0.0.0.0' (the explorer runs simulations for whoever reaches it)
    >>> check_host("0.0.0.0", allow_remote=True)
    '0.0.0.0'
    """
    if host == "localhost":
        return host
    try:
        loop = ipaddress.ip_address(host).is_loopback
    except ValueError:
        loop = False
    if not loop and not allow_remote:
        raise ParameterError("--host", "a loopback address (127.0.0.1, ::1 or localhost) unless --allow-remote is given",
                             host, "the explorer runs simulations for whoever reaches it")
    return host


def _free_port(host: str) -> int:
    fam = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(fam, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


class WidgetGroup:
    """A block of the page's controls: its widgets, how they set the run's :class:`Settings`
    (``read``: Settings -> Settings, raising ParameterError for a bad value) and how a preset sets
    them (``load``: Settings -> None). The page shows its groups below the model's sliders, reads
    them in order and connects every widget to the same update; a new block of options is one
    more group.
    """

    def __init__(self, title: str, widgets: dict, read: Callable[[Settings], Settings],
                 load: Callable[[Settings], None], events: dict[str, str] | None = None) -> None:
        self.title = title
        self.widgets = widgets
        self.read = read
        self.load = load
        #: the property each widget's change is read from ("value" unless named here)
        self.events = events or {}

    def layout(self):
        from bokeh.layouts import column
        from bokeh.models import Div

        return column(Div(text=f"<b>{html.escape(self.title)}</b>"), *self.widgets.values())


def _loop_label(on: bool) -> str:
    return "Closed loop: on (sentinel fires hormonal pulses)" if on else "Closed loop: off (press to switch on)"


def closed_loop_group(s0: Settings) -> WidgetGroup:
    """The sentinel's controls (Sec. 3.3): on / off, theta, kappa, w, the refractory time, the
    metric and the subset; the other :class:`~myometrium.analysis.sentinel.SentinelParams` fields
    keep the run's values (the paper's N_win, Delta; W = 24). Free number fields, so that a value
    outside its range reaches :class:`SentinelParams` and its message reaches the page."""
    from bokeh.models import NumericInput, Select, Toggle

    p0 = s0.sentinel
    w = {
        "closed_loop": Toggle(label=_loop_label(s0.closed_loop), active=s0.closed_loop,
                              button_type="primary", name="closed_loop", css_classes=["w-closed_loop"], width=280),
        "theta": NumericInput(title="theta (threshold on tau_K, in [-1, 1])", value=p0.theta, mode="float",
                              name="theta", css_classes=["w-theta"], width=280),
        "kappa": NumericInput(title="kappa (pulse height, per time unit, >= 0)", value=p0.kappa, mode="float",
                              name="kappa", css_classes=["w-kappa"], width=280),
        "width": NumericInput(title="w (pulse width, time units, > 0)", value=p0.width, mode="float",
                              name="width", css_classes=["w-width"], width=280),
        "refractory": NumericInput(title="refractory time (time units, >= 0)", value=p0.refractory,
                                   mode="float", name="refractory", css_classes=["w-refractory"], width=280),
        "metric": Select(title="metric", value=p0.metric, options=list(METRICS), name="metric",
                         css_classes=["w-metric"], width=135),
        "subset": Select(title="subset (cells averaged)", value=p0.subset, options=list(SUBSETS), name="subset",
                         css_classes=["w-subset"], width=135),
    }

    def relabel(attr, old, new) -> None:
        w["closed_loop"].label = _loop_label(new)

    w["closed_loop"].on_change("active", relabel)

    def read(s: Settings) -> Settings:
        kw = {k: w[k].value for k in ("theta", "kappa", "width", "refractory", "metric", "subset")}
        return s.replace(closed_loop=bool(w["closed_loop"].active),
                         sentinel=SentinelParams(**{**s.sentinel.to_dict(), **kw}))

    def load(s: Settings) -> None:
        w["closed_loop"].active = s.closed_loop
        for k in ("theta", "kappa", "width", "refractory", "metric", "subset"):
            w[k].value = getattr(s.sentinel, k)

    return WidgetGroup("Closed loop (sentinel, Sec. 3.3)", w, read, load, events={"closed_loop": "active"})


#: the pathway block's number fields: Settings field -> title
_PATHWAY_FIELDS = {
    "D_target": "D target (empty: D constant)",
    "D_t0": "D ramp starts at t",
    "D_ramp": "D ramp duration (time units, > 0)",
    "release_t0": "release from t (t0)",
    "release_t1": "uniform release: until t (t1 >= t0)",
    "release_speed": "front: speed (rows per time unit, > 0)",
    "sigma_target": "sigma target (empty: sigma constant)",
    "sigma_t0": "sigma ramp starts at t",
    "sigma_ramp": "sigma ramp duration (time units, > 0)",
    "ell_n": "noise correlation length ell_n (sites, >= 0)",
    "tau_n": "noise correlation time tau_n (time units, >= 0; 0: white)",
    "refractory_t": "refractory controller: off for t after a crossing (>= 0; 0: never)",
    "refractory_V": "refractory controller: crossing level V",
}


def pathways_group(s0: Settings) -> WidgetGroup:
    """The pathways' controls: the coupling D(t) as a ramp (target, start, duration), the release
    of the control (none, uniform in [t0, t1], a front from the fundal edge at t0 with a speed),
    the noise sigma(t) as a ramp, its correlation length ell_n and its correlation time tau_n
    (an Ornstein-Uhlenbeck forcing, normalised by intensity: tau_n -> 0 is the white noise of the
    same sigma), and the refractory controller (refractory_t, refractory_V). Free number fields,
    so that a bad value reaches :class:`~myometrium.app.session.Settings` (or the
    :class:`~myometrium.params.ControlMapParams` and :class:`~myometrium.params.NoiseParams` it
    builds) and its one-line message reaches the page.
    """
    from bokeh.models import NumericInput, Select

    w: dict = {}
    for k, title in _PATHWAY_FIELDS.items():
        w[k] = NumericInput(title=title, value=getattr(s0, k), mode="float", name=k, css_classes=[f"w-{k}"],
                            width=280)
    w["release"] = Select(title="control released", value=s0.release, options=["none", "uniform", "front"],
                          name="release", css_classes=["w-release"], width=280)
    order = ["D_target", "D_t0", "D_ramp", "release", "release_t0", "release_t1", "release_speed",
             "sigma_target", "sigma_t0", "sigma_ramp", "ell_n", "tau_n", "refractory_t", "refractory_V"]
    w = {k: w[k] for k in order}

    def read(s: Settings) -> Settings:
        # a number field sends an integer for a whole number: read every one as float
        kw = {k: (w[k].value if k == "release" or w[k].value is None else float(w[k].value)) for k in order}
        for k in ("D_t0", "D_ramp", "release_t0", "release_t1", "release_speed", "sigma_t0", "sigma_ramp", "ell_n",
                  "tau_n", "refractory_t", "refractory_V"):
            if kw[k] is None:
                raise ParameterError(_PATHWAY_FIELDS[k].split(" (")[0], "a number", None)
        return s.replace(**kw)

    def load(s: Settings) -> None:
        for k in order:
            w[k].value = getattr(s, k)

    return WidgetGroup("Pathways (D(t), release of the control, sigma(t), noise in time, refractory control)",
                       w, read, load)


def make_document(doc, initial: Settings | None = None, period_ms: int = 33) -> None:
    """Build the explorer's page in the Bokeh document ``doc`` (one :class:`LiveRun` per page)."""
    from bokeh.events import Tap
    from bokeh.layouts import column, row
    from bokeh.models import (
        Button,
        ColorBar,
        ColumnDataSource,
        Div,
        LinearColorMapper,
        NumericInput,
        Select,
        Slider,
        Span,
        Spinner,
        Toggle,
    )
    from bokeh.plotting import figure

    pre = presets()
    s0 = initial if initial is not None else pre["Fig. 2b: uncontrolled (alpha = 0)"]
    run = LiveRun(s0)
    L = s0.L

    # ------------------------------------------------------------------ widgets
    w_preset = Select(title="Preset (the paper's cases)", value="(custom)", options=["(custom)", *pre],
                      name="preset", css_classes=["w-preset"], width=280)
    sl = {
        "D": Slider(title="D (coupling; where a D(t) ramp starts)", start=0.0, end=3.0, step=0.05, value=s0.D, name="D", css_classes=["w-D"]),
        "nc": Slider(title="n_c (controlled fraction)", start=0.0, end=1.0, step=0.01, value=s0.nc, name="nc", css_classes=["w-nc"]),
        "alpha": Slider(title="alpha (control gain)", start=0.0, end=1.0, step=0.002, value=s0.alpha,
                        name="alpha", css_classes=["w-alpha"]),
        "sigma": Slider(title="sigma (noise; where a sigma(t) ramp starts)", start=0.0, end=0.2, step=0.005, value=s0.sigma, name="sigma", css_classes=["w-sigma"]),
        "f": Slider(title="f (mean passive cells)", start=0.0, end=3.0, step=0.05, value=s0.f, name="f", css_classes=["w-f"]),
        "gamma": Slider(title="gamma (control rate)", start=0.1, end=5.0, step=0.1, value=s0.gamma, name="gamma", css_classes=["w-gamma"]),
        "VT": Slider(title="V_T (control target)", start=-0.5, end=0.5, step=0.01, value=s0.VT, name="VT", css_classes=["w-VT"]),
        "steps_per_frame": Slider(title="steps per frame", start=1, end=50, step=1, value=s0.steps_per_frame,
                                  name="steps_per_frame", css_classes=["w-steps_per_frame"]),
    }
    for w in sl.values():
        w.width = 280
    w_L = Select(title="L (lattice side)", value=str(L), options=list(L_CHOICES), name="L", css_classes=["w-L"], width=135)
    w_seed = Spinner(title="seed", low=0, step=1, value=s0.seed, mode="int", name="seed", css_classes=["w-seed"], width=135)
    w_dt = NumericInput(title="dt (RK4 step)", value=s0.dt, mode="float", name="dt", css_classes=["w-dt"], width=135)
    w_tw = NumericInput(title="withdraw control at t (empty: never)", value=s0.t_withdraw, mode="float",
                        name="t_withdraw", css_classes=["w-t_withdraw"], width=280)
    w_play = Toggle(label="Play / pause", active=False, button_type="success", name="play", css_classes=["w-play"], width=90)
    w_step = Button(label="Step", name="step", css_classes=["w-step"], width=90)
    w_reset = Button(label="Restart", name="reset", css_classes=["w-reset"], width=90)
    # option groups below the model's sliders (WidgetGroup): the closed loop
    groups = [pathways_group(s0), closed_loop_group(s0)]
    msg = Div(text="", name="message", css_classes=["w-message"], width=560, styles={"color": "#b2182b", "font-weight": "bold"})
    status = Div(text="", name="status", css_classes=["w-status"], width=560)

    # ------------------------------------------------------------------ plots
    cmap = LinearColorMapper(palette="Viridis256", low=V_RANGE[0], high=V_RANGE[1])
    img_src = ColumnDataSource({"image": [run.V.astype(np.float32)]}, name="lattice_source")
    p_img = figure(width=560, height=520, x_range=(0, L), y_range=(0, L), tools="tap,reset",
                   title="V (click a site for its V(t))", match_aspect=True, name="lattice", css_classes=["w-lattice"])
    glyph = p_img.image(image="image", x=0, y=0, dw=L, dh=L, color_mapper=cmap, source=img_src)
    p_img.add_layout(ColorBar(color_mapper=cmap, width=12), "right")
    p_img.axis.visible = False
    p_img.grid.visible = False
    mark_src = ColumnDataSource({"x": [], "y": []})
    p_img.scatter("x", "y", source=mark_src, size=12, marker="square", fill_alpha=0, line_color="red",
                  line_width=2)

    tr_src = ColumnDataSource({"t": [], "f_o": [], "alpha": [], "mu_bar": [], "power": [], "D": [], "sigma": [],
                               "n_ctrl": []}, name="traces")
    opts = dict(width=420, height=150, tools="", toolbar_location=None)
    p_fo = figure(title="f_o (Eq. 5, exponential window) and alpha(t)", y_range=(0, 1.05), **opts)
    p_fo.line("t", "f_o", source=tr_src, color="#0072B2", legend_label="f_o")
    p_fo.line("t", "alpha", source=tr_src, color="#D55E00", line_dash="dashed", legend_label="alpha")
    p_fo.legend.location = "top_left"
    p_mu = figure(title="mu_bar (mean mu^2, Eq. 6)", x_range=p_fo.x_range, **opts)
    p_mu.line("t", "mu_bar", source=tr_src, color="#009E73")
    p_pw = figure(title="rolling power (site mean of p_i)", x_range=p_fo.x_range, **opts)
    p_pw.line("t", "power", source=tr_src, color="#CC79A7")
    site_src = ColumnDataSource({"t": [], "V": []}, name="site_trace")
    p_site = figure(title="V(t) of the clicked site", x_range=p_fo.x_range, **opts)
    p_site.line("t", "V", source=site_src, color="#000000")
    # the closed loop: alpha(t) with the pulses marked, and the sentinel's tau_K against theta
    p_alpha = figure(title="alpha(t) (triangles: hormonal pulses)", x_range=p_fo.x_range, name="alpha_plot", **opts)
    p_alpha.line("t", "alpha", source=tr_src, color="#D55E00")
    pulse_src = ColumnDataSource({"t": [], "alpha": []}, name="pulses")
    p_alpha.scatter("t", "alpha", source=pulse_src, marker="triangle", size=9, color="#000000")
    tau_src = ColumnDataSource({"t": [], "tau": []}, name="tau_trace")
    p_tau = figure(title="sentinel tau_K (at each window's end; line: theta)", x_range=p_fo.x_range,
                   y_range=(-1.05, 1.05), name="tau_plot", **opts)
    p_tau.line("t", "tau", source=tau_src, color="#56B4E9")
    # the pathways: D(t), sigma(t) and the controlled fraction (sites of C not yet released)
    popts = {"width": 560, "height": 120, "tools": "", "toolbar_location": None, "x_range": p_fo.x_range}
    p_D = figure(title="coupling D(t)", name="D_plot", **popts)
    p_D.line("t", "D", source=tr_src, color="#0072B2")
    p_sig = figure(title="noise amplitude sigma(t)", name="sigma_plot", **popts)
    p_sig.line("t", "sigma", source=tr_src, color="#E69F00")
    p_nc = figure(title="controlled fraction n_c(t) (sites in C not yet released, of all sites)", y_range=(0, 1.05),
                  name="nctrl_plot", **popts)
    p_nc.line("t", "n_ctrl", source=tr_src, color="#009E73")
    theta_line = Span(location=s0.sentinel.theta, dimension="width", line_color="#b2182b", line_dash="dashed")
    p_tau.add_layout(theta_line)

    state = {"site": None, "applying": False, "times": deque(maxlen=30), "cb": None, "pulses": 0}

    # ------------------------------------------------------------------ behaviour
    def settings_from_widgets() -> Settings:
        def num(w, name):
            if w.value is None or (isinstance(w.value, float) and not math.isfinite(w.value)):
                raise ParameterError(name, "a number", w.value)
            return w.value

        s = run.settings.replace(
            L=int(w_L.value), D=float(sl["D"].value), nc=float(sl["nc"].value), alpha=float(sl["alpha"].value),
            sigma=float(sl["sigma"].value), f=float(sl["f"].value), gamma=float(sl["gamma"].value),
            VT=float(sl["VT"].value), steps_per_frame=int(sl["steps_per_frame"].value),
            seed=int(num(w_seed, "seed")), dt=float(num(w_dt, "dt")),
            t_withdraw=None if w_tw.value is None else float(w_tw.value),
        )
        for g in groups:
            s = g.read(s)
        return s

    def show_error(exc: Exception) -> None:
        msg.text = html.escape(str(exc))
        w_play.active = False

    def redraw(new_L: bool) -> None:
        Lr = run.settings.L
        if new_L:
            glyph.glyph.dw = Lr
            glyph.glyph.dh = Lr
            p_img.x_range.end = Lr
            p_img.y_range.end = Lr
        img_src.data = {"image": [run.V.astype(np.float32)]}
        tr_src.data = {k: [] for k in tr_src.data}
        tau_src.data = {"t": [], "tau": []}
        pulse_src.data = {"t": [], "alpha": []}
        state["pulses"] = 0
        site_src.data = {"t": [], "V": []}
        mark_src.data = {"x": [], "y": []}
        state["site"] = None
        status.text = f"t = {run.t:.1f} (new realisation: L = {Lr}, n_c = {run.settings.nc:g}, " \
                      f"f = {run.settings.f:g}, seed = {run.settings.seed})"

    def apply(attr, old, new) -> None:
        if state["applying"]:
            return
        try:
            s = settings_from_widgets()
            oldL = run.settings.L
            if run.update(s):
                redraw(s.L != oldL)
            theta_line.location = s.sentinel.theta
            msg.text = ""
        except MyometriumError as exc:
            show_error(exc)

    def one_frame() -> bool:
        try:
            fr = run.advance()
        except MyometriumError as exc:
            show_error(exc)
            return False
        msg.text = ""
        img_src.data = {"image": [fr["V"].astype(np.float32)]}
        tr_src.stream({"t": [fr["t"]], "f_o": [fr["f_o"]], "alpha": [fr["alpha"]], "mu_bar": [fr["mu_bar"]],
                       "power": [fr["power"]], "D": [fr["D"]], "sigma": [fr["sigma"]], "n_ctrl": [fr["n_ctrl"]]},
                      rollover=TRACE_POINTS)
        if "tau" in fr:  # the closed loop's records of this frame
            if fr["tau"]:
                tau_src.stream({"t": fr["tau_t"], "tau": fr["tau"]}, rollover=TRACE_POINTS)
            if fr["pulses"]:
                state["pulses"] += len(fr["pulses"])
                pulse_src.stream({"t": fr["pulses"], "alpha": [fr["alpha"]] * len(fr["pulses"])},
                                 rollover=PULSE_POINTS)
        if state["site"] is not None:
            y, x = state["site"]
            site_src.stream({"t": [fr["t"]], "V": [float(fr["V"][y, x])]}, rollover=run.history)
        now = time.perf_counter()
        state["times"].append(now)
        ts = state["times"]
        playing = bool(w_play.active)
        if not playing or len(ts) % 3 == 0:  # the status line: every third frame while playing
            rate = (len(ts) - 1) / (ts[-1] - ts[0]) if len(ts) > 1 and ts[-1] > ts[0] else float("nan")
            loop = ""
            if "tau" in fr:
                tk = (f"tau_K = {fr['tau_K']:.3f}" if math.isfinite(fr["tau_K"])
                      else f"tau_K from t = {fr['tau_first_t']:.1f}")
                loop = f" &nbsp; closed loop: {tk}, pulses = {state['pulses']}"
            status.text = (f"t = {fr['t']:.1f} &nbsp; alpha = {fr['alpha']:.4g} &nbsp; f_o = {fr['f_o']:.3f}"
                           f" &nbsp; D = {fr['D']:.4g} &nbsp; sigma = {fr['sigma']:.4g}"
                           f" &nbsp; controlled = {fr['n_ctrl']:.3f}" + loop
                           + (f" &nbsp; frames/s (server, last 30) = {rate:.1f}" if playing else ""))
        return True

    def play_tick() -> None:
        # Each frame schedules the next (after at most period_ms in all): a periodic callback
        # whose work overruns its period skips to the next multiple of it (a frame of 40 ms at a
        # period of 33 ms would give 15 frames a second, not 25). Between frames the server's
        # loop sends the page its updates.
        state["cb"] = None
        if not w_play.active:
            return
        t0 = time.perf_counter()
        if one_frame() and w_play.active:
            wait_ms = max(0.0, period_ms - 1e3 * (time.perf_counter() - t0))
            state["cb"] = doc.add_timeout_callback(play_tick, int(wait_ms))

    def toggle(attr, old, new) -> None:
        if new and state["cb"] is None:
            state["times"].clear()
            state["cb"] = doc.add_timeout_callback(play_tick, 0)
        elif not new and state["cb"] is not None:
            doc.remove_timeout_callback(state["cb"])
            state["cb"] = None

    def restart() -> None:
        try:
            run.reset(settings_from_widgets())
            redraw(True)
            theta_line.location = run.settings.sentinel.theta
            msg.text = ""
        except MyometriumError as exc:
            show_error(exc)

    def choose_preset(attr, old, new) -> None:
        if new not in pre:
            return
        s = pre[new]
        state["applying"] = True
        try:
            for k, w in sl.items():
                w.value = getattr(s, k)
            w_L.value = str(s.L)
            w_seed.value = s.seed
            w_dt.value = s.dt
            w_tw.value = s.t_withdraw
            for g in groups:
                g.load(s)
        finally:
            state["applying"] = False
        restart()

    def tap(event) -> None:
        Lr = run.settings.L
        if event.x is None or event.y is None:
            return
        x, y = int(math.floor(event.x)), int(math.floor(event.y))
        if not (0 <= x < Lr and 0 <= y < Lr):
            return
        state["site"] = (y, x)
        t, v = run.site_trace(y, x)
        site_src.data = {"t": list(t), "V": list(v)}
        mark_src.data = {"x": [x + 0.5], "y": [y + 0.5]}
        p_site.title.text = f"V(t) of site (y = {y}, x = {x})"

    for w in [*sl.values(), w_L, w_seed, w_dt, w_tw]:
        w.on_change("value", apply)
    for g in groups:
        for k, w in g.widgets.items():
            w.on_change(g.events.get(k, "value"), apply)
    w_preset.on_change("value", choose_preset)
    w_play.on_change("active", toggle)
    w_step.on_click(one_frame)
    w_reset.on_click(restart)
    p_img.on_event(Tap, tap)

    controls = column(
        Div(text="<b>myometrium explorer</b> &mdash; Eq. (1) on an L&times;L lattice"),
        w_preset, *sl.values(), row(w_L, w_seed), row(w_dt), w_tw,
        row(w_play, w_step, w_reset),
        *(g.layout() for g in groups),
    )
    doc.add_root(row(controls, column(p_img, status, msg, p_D, p_sig, p_nc),
                     column(p_fo, p_mu, p_pw, p_site, p_alpha, p_tau)))
    doc.title = "myometrium explorer"
    # the run's producer thread ends with the page's Bokeh session (a closed tab, a stopped server)
    doc.on_session_destroyed(lambda ctx: run.close())
    status.text = (f"t = 0.0 (press Play or Step; L = {L}. The first frame after an install compiles the "
                   "simulation kernels: a few minutes, once)")


def serve(
    host: str = "127.0.0.1",
    port: int = 5006,
    *,
    allow_remote: bool = False,
    initial: Settings | None = None,
    announce: Callable[[str], None] = print,
    show: bool = False,
    threads: int = 1,
) -> None:
    """Start the explorer and serve until interrupted; ``announce`` gets the page's URL.

    ``threads``: Numba threads of this process (default 1; the run's producer thread uses the
    same number). A frame is one short kernel call (one chunk of the run), and each call opens
    the kernels' parallel region once: with two threads on a loaded two-core machine waiting for
    the second thread to be scheduled cost ~8 ms a frame (BENCHMARKS.md), more than the lattice's
    ten steps themselves.

    Raises :class:`myometrium.errors.ParameterError` for a non-loopback ``host`` without
    ``allow_remote``, before anything is bound.
    """
    from bokeh.application import Application
    from bokeh.application.handlers.function import FunctionHandler
    from bokeh.server.server import Server

    host = check_host(host, allow_remote)
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise ParameterError("--threads", "an integer >= 1", threads)
    import numba

    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise ParameterError("--port", "an integer in [0, 65535] (0: any free port)", port)
    if initial is not None:
        initial.config()
        LiveRun(initial, history=1).close()  # a bad initial setting fails here, not in the page
    port = port or _free_port(host)
    origins = ["*"] if allow_remote else [f"127.0.0.1:{port}", f"localhost:{port}"]
    app = Application(FunctionHandler(lambda doc: make_document(doc, initial)))
    try:
        server = Server({"/": app}, address=host, port=port, allow_websocket_origin=origins, num_procs=1)
    except OSError as exc:  # in use, or an address this machine does not have
        raise ParameterError("--host/--port", "an address and port this machine can bind", f"{host}:{port}",
                             exc.strerror or str(exc)) from None
    server.start()
    shown = f"[{host}]" if ":" in host else host
    url = f"http://{shown}:{port}/"
    announce(url)
    if show:
        server.io_loop.add_callback(server.show, "/")
    try:
        server.io_loop.start()
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
