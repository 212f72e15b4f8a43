"""Movies of the lattice: V (and optionally mu) frame by frame, written as MP4 or GIF.

Each frame shows the field(s) on a fixed colour scale with a colour bar, the model time, and an
inset trace of alpha(t) and f_o(t) (f_o over an exponential window, :class:`myometrium.live.RunningStats`);
the controlled set can be outlined. Frames are streamed: from a Zarr recording
(``simulate --record``) the fields are read a block of frames at a time, and a fresh run hands its
frames to the movie through an observer (:class:`myometrium.live.FrameStream`) as they are
computed. Neither holds more than one block of frames, so memory does not grow with the run's
length (the inset traces are thinned to at most ``MAX_TRACE`` points).

Writer: imageio-ffmpeg's ffmpeg, fed one frame at a time: H.264 (yuv420p) for ``.mp4``, and for
``.gif`` one fixed palette (:func:`_palette`) without dithering.

References
----------
Ferro, Somazzi & Sornette, Eq. (1) (the fields), Eq. (5) (f_o), Fig. 2b (lattice snapshots).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ParameterError
from ..live import FrameStream, RunningStats
from ..model.stability import V_RANGE
from ..params import AbstractSchedule, SimulationConfig, schedule_from_dict
from .common import RC

__all__ = ["MAX_TRACE", "Movie", "controlled_edges", "default_limits", "movie_from_run", "movie_from_zarr"]

#: The inset traces keep at most this many points: beyond it every other point is dropped, so the
#: trace's memory is bounded whatever the number of frames.
MAX_TRACE = 1024
SUFFIXES = (".mp4", ".gif")


def default_limits(field: str, alpha_max: float = 0.0, VT: float = 0.0) -> tuple[float, float]:
    """The fixed colour scale of a field.

    V: the range the voltage visits, :data:`myometrium.model.stability.V_RANGE` (the step bound is
    taken over it too). mu: mu relaxes to alpha (V - V_T) (Eq. 1, last line), so its range is
    ``alpha_max * (V_RANGE - V_T)`` (or +-0.1 without control).
    """
    if field in ("V", "V_obs"):
        return (float(V_RANGE[0]), float(V_RANGE[1]))
    if field == "mu":
        if alpha_max <= 0:
            return (-0.1, 0.1)
        lo, hi = (alpha_max * (v - VT) for v in V_RANGE)
        return (float(min(lo, hi)), float(max(lo, hi)))
    raise ParameterError("field", "'V', 'V_obs' or 'mu'", field)


def controlled_edges(controlled: np.ndarray) -> np.ndarray:
    """Segments ``(n, 2, 2)`` of ((x0, y0), (x1, y1)) in pixel coordinates (site (y, x) centred on
    (x, y)) along every edge between a controlled and an uncontrolled site, the periodic wrap
    included at the lattice's border: the outline of the controlled set."""
    c = np.asarray(controlled, dtype=bool)
    segs = []
    # vertical edges: between (y, x) and (y, x + 1)
    ys, xs = np.nonzero(c != np.roll(c, -1, axis=1))
    for y, x in zip(ys, xs):
        segs.append(((x + 0.5, y - 0.5), (x + 0.5, y + 0.5)))
    ys, xs = np.nonzero(c != np.roll(c, -1, axis=0))
    for y, x in zip(ys, xs):
        segs.append(((x - 0.5, y + 0.5), (x + 0.5, y + 0.5)))
    return np.asarray(segs, dtype=float).reshape(-1, 2, 2)


def _palette(cmap: str) -> np.ndarray:
    """A 16 x 16 image of the GIF's 256 colours: 224 of the colour map, 16 greys, the house
    palette's 8 colours (the inset's lines) and 8 of their halves towards white (antialiasing)."""
    from matplotlib import colormaps
    from matplotlib.colors import to_rgb

    from .common import OKABE_ITO

    cm = np.asarray(colormaps[cmap](np.linspace(0.0, 1.0, 224)))[:, :3]
    grey = np.repeat(np.linspace(0.0, 1.0, 16)[:, None], 3, axis=1)
    house = np.array([to_rgb(c) for c in OKABE_ITO])
    return np.concatenate([cm, grey, house, 0.5 + 0.5 * house]).reshape(16, 16, 3)


@dataclass(frozen=True)
class _Panel:
    field: str
    limits: tuple[float, float]


class Movie:
    """A movie writer: :meth:`add` one frame at a time, :meth:`close` at the end.

    Parameters
    ----------
    path : path
        ``.mp4`` or ``.gif``; the file is written in full or not at all (a scratch sibling is put
        in place by :meth:`close`; :meth:`abort` removes it).
    L : int
        Lattice side.
    fields : sequence of str
        ``("V",)`` or ``("V", "mu")``.
    limits : dict, optional
        Colour scale per field (default :func:`default_limits`).
    controlled : (L, L) bool array, optional
        Outline this set on every panel.
    t_end : float
        The run's last time (x range of the inset).
    alpha_max : float
        Upper y limit of the inset (with 1 for f_o).
    fps : int
        Frames per second of the movie.
    title : str
        Shown above the panels.
    cmap : str
        Matplotlib colour map.
    """

    def __init__(
        self,
        path: str | Path,
        L: int,
        *,
        fields: Sequence[str] = ("V",),
        limits: dict[str, tuple[float, float]] | None = None,
        controlled: np.ndarray | None = None,
        t_end: float = 1.0,
        alpha_max: float = 1.0,
        fps: int = 15,
        title: str = "",
        cmap: str = "viridis",
    ) -> None:
        import matplotlib

        matplotlib.use("Agg", force=False)
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.collections import LineCollection
        from matplotlib.figure import Figure

        path = Path(path)
        if path.suffix not in SUFFIXES:
            raise ParameterError("--out", "a path ending in .mp4 or .gif", str(path))
        fields = tuple(fields)
        if fields not in (("V",), ("V", "mu"), ("V_obs",), ("V_obs", "mu")):
            raise ParameterError("--fields", "'V' or 'V,mu'", ",".join(fields))
        if isinstance(fps, bool) or not isinstance(fps, (int, np.integer)) or not 1 <= fps <= 60:
            raise ParameterError("--fps", "an integer in [1, 60]", fps)
        limits = dict(limits or {})
        self.panels = [_Panel(f, tuple(limits.get(f, default_limits(f, alpha_max)))) for f in fields]
        self.path = path
        self.L = int(L)
        self.fps = int(fps)
        self.frames = 0
        self._t: list[float] = []
        self._a: list[float] = []
        self._f: list[float] = []
        self._keep = 1  # keep every _keep-th point of the trace
        self._seen = 0

        # pixel sizes multiples of 16 (H.264's macro block: no resampling by the writer)
        width = 5.12 if len(fields) == 1 else 9.6
        with matplotlib.rc_context({**RC, "savefig.bbox": None}):
            fig = Figure(figsize=(width, 6.4), dpi=100)
            FigureCanvasAgg(fig)
            self.fig = fig
            n = len(fields)
            self.images = []
            for i, p in enumerate(self.panels):
                ax = fig.add_axes((0.06 + i / n * 0.98, 0.34, 0.98 / n - 0.2 / n - 0.06, 0.58))
                im = ax.imshow(np.zeros((self.L, self.L)), cmap=cmap, vmin=p.limits[0], vmax=p.limits[1],
                               interpolation="nearest", origin="upper")
                ax.set_xticks([])
                ax.set_yticks([])
                for s in ax.spines.values():
                    s.set_visible(True)
                name = {"V": "V", "V_obs": "V (observed)", "mu": r"$\mu$"}[p.field]
                ax.set_title(name)
                cb = fig.colorbar(im, ax=ax, fraction=0.05, pad=0.02)
                cb.ax.tick_params(labelsize=7)
                if controlled is not None:
                    segs = controlled_edges(controlled)
                    ax.add_collection(LineCollection(segs, colors="white", linewidths=0.6, alpha=0.8))
                self.images.append(im)
            self.time_text = fig.text(0.5, 0.955, "", ha="center", va="center", fontsize=10)
            if title:
                fig.text(0.5, 0.985, title, ha="center", va="center", fontsize=8)
            ax = fig.add_axes((0.12, 0.07, 0.8, 0.2))
            ax.set_xlim(0.0, max(float(t_end), 1e-9))
            ax.set_ylim(0.0, max(1.05, 1.05 * float(alpha_max)))
            ax.set_xlabel("t")
            (self.l_alpha,) = ax.plot([], [], color="#D55E00", label=r"$\alpha(t)$")
            (self.l_fo,) = ax.plot([], [], color="#0072B2", label=r"$f_o(t)$")
            ax.legend(loc="upper right", ncol=2)
            self.trace_ax = ax
        self.cmap = cmap
        self._scratch = path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")
        self._palette = path.with_name(f".{path.stem}.tmp-{os.getpid()}-palette.png")
        self._scratch.unlink(missing_ok=True)
        path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = None

    def _open(self):
        import imageio_ffmpeg

        size = self.fig.canvas.get_width_height()
        if self.path.suffix == ".mp4":
            gen = imageio_ffmpeg.write_frames(str(self._scratch), size, fps=self.fps, codec="libx264",
                                              pix_fmt_out="yuv420p", quality=7, macro_block_size=16,
                                              ffmpeg_log_level="error")
        else:
            # GIF: ffmpeg maps each frame onto one fixed palette (the colour map and the figure's
            # few other colours) as it arrives; Pillow's GIF writer would hold every frame until
            # the file is closed. The "-vcodec png" written before ffmpeg's second input decodes
            # the palette image; the output's codec is set after it.
            from matplotlib.image import imsave

            imsave(self._palette, _palette(self.cmap))
            gen = imageio_ffmpeg.write_frames(
                str(self._scratch), size, fps=self.fps, codec="png", pix_fmt_out="rgb24", quality=None,
                macro_block_size=1, ffmpeg_log_level="error",
                output_params=["-i", str(self._palette), "-lavfi", "[0:v][1:v]paletteuse=dither=none",
                               "-c:v", "gif", "-loop", "0", "-f", "gif"])
        gen.send(None)
        return gen

    def render(self, t: float, fields: dict[str, np.ndarray], alpha: float, f_o: float) -> np.ndarray:
        """Draw one frame and return it as an (H, W, 3) uint8 array."""
        for im, p in zip(self.images, self.panels):
            im.set_data(np.asarray(fields[p.field], dtype=float))
        self.time_text.set_text(f"t = {t:.1f}")
        if self._seen % self._keep == 0:
            self._t.append(t)
            self._a.append(alpha)
            self._f.append(f_o)
            if len(self._t) > MAX_TRACE:
                self._t, self._a, self._f = self._t[::2], self._a[::2], self._f[::2]
                self._keep *= 2
        self._seen += 1
        self.l_alpha.set_data(self._t, self._a)
        self.l_fo.set_data(self._t, self._f)
        self.fig.canvas.draw()
        return np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()

    def add(self, t: float, fields: dict[str, np.ndarray], alpha: float, f_o: float) -> None:
        """Render one frame and append it to the movie."""
        img = self.render(t, fields, alpha, f_o)
        if self._writer is None:
            self._writer = self._open()
        self._writer.send(np.ascontiguousarray(img).tobytes())
        self.frames += 1

    def close(self) -> Path:
        """Finish the file and put it in place; return its path."""
        if self._writer is None:
            raise ParameterError("frames", ">= 1 (the movie has no frame)", 0)
        self._writer.close()
        self._writer = None
        self._palette.unlink(missing_ok=True)
        if self.path.is_dir():
            raise ParameterError("--out", "a file path (it names a directory)", str(self.path))
        os.replace(self._scratch, self.path)
        return self.path

    def abort(self) -> None:
        """Drop the unfinished movie."""
        if self._writer is not None:
            try:
                self._writer.close()
            except Exception:  # noqa: BLE001 - the scratch file goes anyway
                pass
            self._writer = None
        self._scratch.unlink(missing_ok=True)
        self._palette.unlink(missing_ok=True)


def _alpha_max(schedule: AbstractSchedule, t_end: float) -> float:
    return float(np.max(schedule.alpha(np.linspace(0.0, t_end, 2049))))


def movie_from_run(
    config: SimulationConfig,
    out: str | Path,
    *,
    fields: Sequence[str] = ("V",),
    stride: int = 10,
    member: int = 0,
    outline: bool = False,
    t_window: float = 100.0,
    fps: int = 15,
    limits: dict[str, tuple[float, float]] | None = None,
    title: str = "",
) -> dict:
    """Run ``config`` (one member, ``member``) and stream every ``stride``-th step's frame to a movie.

    Parameters
    ----------
    config : SimulationConfig
        What to run; only member ``member`` of it is run (its own tissue and noise).
    out : path
        ``.mp4`` or ``.gif``.
    fields, stride, member, outline, t_window, fps, limits, title
        See :class:`Movie` and :class:`myometrium.live.RunningStats` (``t_window``: f_o's window).

    Returns
    -------
    dict
        ``frames``, ``out``, ``f_o_last`` (the inset's last f_o) and the run's ``f_o`` (Eq. 5 over
        the engine's window).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from myometrium.params import SimulationConfig, TissueParams, IntegrationParams
    >>> cfg = SimulationConfig(tissue=TissueParams(L=8), integration=IntegrationParams(steps=40))
    >>> with tempfile.TemporaryDirectory() as d:
    ...     res = movie_from_run(cfg, pathlib.Path(d) / "m.gif", stride=10)
    >>> res["frames"]
    4
    """
    from ..engine import simulate
    from ..tissue import member_rng, realise_tissue

    stride = int(stride)
    if stride < 1 or stride > config.integration.steps:
        raise ParameterError("--stride", f"an integer in [1, steps = {config.integration.steps}]", stride)
    fields = tuple(fields)
    dt = config.integration.dt
    t_end = config.integration.steps * dt
    sched = config.alpha_schedule
    a_max = _alpha_max(sched, t_end)
    tissue = realise_tissue(config.tissue, member_rng(config.seed, member, 0))
    lim = {f: default_limits(f, a_max, config.control.VT) for f in fields}
    lim.update(limits or {})
    stats = RunningStats(config.tissue.L, t_window)
    movie = Movie(out, config.tissue.L, fields=fields, limits=lim,
                  controlled=tissue.controlled if outline else None, t_end=t_end,
                  alpha_max=a_max, fps=fps, title=title)

    def on_frame(step, frame):
        stats.push(frame[fields[0]], frame.get("mu"), dt_frame=stride * dt)
        t = step * dt
        movie.add(t, frame, float(sched.alpha(np.array([t]))[0]), stats.f_o)

    try:
        ds = simulate(config, tissues=[tissue], member_ids=[member], schedules=[sched],
                      observers=[FrameStream(on_frame, fields, stride)])
        path = movie.close()
    except BaseException:
        movie.abort()
        raise
    return {"frames": movie.frames, "out": str(path), "f_o_last": stats.f_o, "f_o": float(ds.f_o.values[0])}


def _blocks(n: int, size: int) -> Iterator[tuple[int, int]]:
    for a in range(0, n, size):
        yield a, min(n, a + size)


def movie_from_zarr(
    path: str | Path,
    out: str | Path,
    *,
    fields: Sequence[str] = ("V",),
    every: int = 1,
    member: int = 0,
    outline: bool = False,
    t_window: float = 100.0,
    fps: int = 15,
    limits: dict[str, tuple[float, float]] | None = None,
    title: str = "",
    block: int = 64,
) -> dict:
    """A movie of a Zarr recording (``simulate --record ... --record-out PATH``), read ``block``
    frames at a time.

    alpha(t) is the recording's schedule (its ``schedules`` attribute); the controlled set (for
    ``outline``) is the member's tissue drawn again from the recorded seed and parameters
    (:func:`myometrium.engine.tissues_for`: the realisation ``simulate`` used).

    Returns
    -------
    dict
        ``frames``, ``out``, ``f_o_last``.
    """
    import xarray as xr

    from .._io import quiet_zarr
    from ..engine import tissues_for

    path = Path(path)
    if not path.exists():
        raise ParameterError("--from", "an existing Zarr recording (simulate --record-out)", str(path))
    every = int(every)
    if every < 1:
        raise ParameterError("--every", "an integer >= 1", every)
    fields = tuple(fields)
    with quiet_zarr():
        try:
            ds = xr.open_zarr(path)
        except Exception as exc:  # noqa: BLE001 - any failure to open is the user's path
            raise ParameterError("--from", "a Zarr recording written by simulate --record-out",
                                 str(path), str(exc).splitlines()[0] if str(exc) else "") from None
    for f in fields:
        if f"rec_{f}" not in ds:
            have = sorted(k[4:] for k in ds.data_vars if k.startswith("rec_"))
            raise ParameterError("--fields", f"recorded fields ({', '.join(have)})", ",".join(fields))
    var0 = ds[f"rec_{fields[0]}"]
    B, T, L = var0.sizes["member"], var0.sizes["time"], var0.sizes["y"]
    if not 0 <= member < B:
        raise ParameterError("--member", f"in [0, {B - 1}]", member)
    steps = np.asarray(ds["step"].values, dtype=np.int64)
    times = np.asarray(ds["time"].values, dtype=float)
    if "config" in ds.attrs:
        cfg = SimulationConfig.from_dict(json.loads(ds.attrs["config"]))
        times = steps * cfg.integration.dt  # as the run's own frames: t = step dt
        sched = schedule_from_dict(json.loads(ds.attrs["schedules"])[member]) if "schedules" in ds.attrs \
            else cfg.alpha_schedule
        t_end, VT, dt = cfg.integration.steps * cfg.integration.dt, cfg.control.VT, cfg.integration.dt
    else:  # a bare recording (no run attributes): alpha unknown
        if outline:
            raise ParameterError("--outline", "used with a recording that holds its run's parameters", str(path))
        cfg, sched, VT = None, None, 0.0
        dt = float(times[1] - times[0]) / max(int(steps[1] - steps[0]), 1) if T > 1 else 1.0
        t_end = float(times[-1]) if T else 1.0
    a_max = _alpha_max(sched, t_end) if sched is not None else 1.0
    controlled = tissues_for(cfg, [member])[0].controlled if outline else None
    lim = {f: default_limits(f, a_max, VT) for f in fields}
    lim.update(limits or {})
    stats = RunningStats(L, t_window)
    movie = Movie(out, L, fields=fields, limits=lim, controlled=controlled, t_end=t_end,
                  alpha_max=a_max, fps=fps, title=title)
    idx = np.arange(0, T, every)
    try:
        for a, b in _blocks(len(idx), max(1, block)):
            sel = idx[a:b]
            chunk = {f: np.asarray(ds[f"rec_{f}"].isel(member=member, time=slice(sel[0], sel[-1] + 1, every)).values)
                     for f in fields}
            for j, k in enumerate(sel):
                frame = {f: chunk[f][j] for f in fields}
                gap = steps[k] - steps[k - every] if k >= every else (steps[1] - steps[0] if T > 1 else 1)
                stats.push(frame[fields[0]], frame.get("mu"), dt_frame=float(gap) * dt)
                alpha = float(sched.alpha(np.array([times[k]]))[0]) if sched is not None else math.nan
                movie.add(float(times[k]), frame, alpha, stats.f_o)
        out_path = movie.close()
    except BaseException:
        movie.abort()
        raise
    return {"frames": movie.frames, "out": str(out_path), "f_o_last": stats.f_o}
