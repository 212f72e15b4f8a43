"""The virtual electrohysterogram: surface electrodes over the lattice of Eq. (1).

Four parts, each usable on its own:

1. **Physical scale** (:class:`PhysicalScale`): millimetres per lattice site, seconds per model
   time unit and millivolts per model voltage unit.
2. **Layouts** (:func:`make_layout`, :class:`Layout`): electrode positions (mm) over the tissue, at
   a height ``z`` above it, and the channels recorded from them (monopolar, or bipolar differences).
3. **The electrode** (:func:`lead_field`, :class:`EHGObserver`): the potential of a point electrode
   in a volume conductor from the transmembrane currents of the sites (the pseudo-ECG of cardiac
   simulators), computed as one matrix-vector product per recorded frame.
4. **Acquisition** (:class:`Acquisition`, :func:`acquire`): sampling rate, the term-preterm
   database's zero-phase band-pass filters, additive measurement noise and 16-bit quantisation.

The electrode model
-------------------
A point electrode at ``x_e`` (height ``z`` above the sheet) in an infinite homogeneous volume
conductor of conductivity ``sigma_e`` sees

    phi(x_e) = 1 / (4 pi sigma_e) * integral I_v(x) / |x - x_e| dV,

with ``I_v`` the transmembrane current density. By charge conservation (monodomain) the
transmembrane current of a site is the net intracellular current it hands to its neighbours,
``I_v = sigma_i lap(V)``; the local currents of Eq. (1) (the cubic kinetics, the passive cells'
exchange, the control) balance the capacitive current and are no net source. On the lattice the
diffusive term of Eq. (1) is ``D * Delta V_i`` with ``Delta V_i = sum_nbr V_j - 4 V_i`` (periodic
5-point stencil, lattice units), and ``lap(V) = Delta V / h^2``; a site is a volume ``h^2 d`` of a
sheet of thickness ``d``. Hence (units: mV, mm)

    phi_e = kappa * sum_i Delta V_i / r_ie,     kappa = rho * D * d * v / (4 pi),
    r_ie = sqrt(|x_i - x_e|^2 + z^2),

with ``v`` mV per model voltage unit and ``rho * D = sigma_i / sigma_e`` (the intracellular
conductance is what the coupling D stands for; ``rho`` is the ratio at D = 1). Equivalently
``phi_e = -kappa h^2 sum grad V . grad(1/r)`` (summation by parts on the torus). Because the
periodic Laplacian is symmetric, ``phi = M V`` with the lead-field matrix
``M[e] = kappa * Delta(1/r_e)``, precomputed once (n_electrodes x L^2): a recorded frame costs
one matrix-vector product, and nothing but the samples is kept, so memory is flat in the number of
steps. The sheet is flat and finite (no periodic images of the sources): the electrodes sit over
one copy of the torus, as a surface patch over the uterine wall.

Default scale (all three are parameters)
-----------------------------------------
* ``seconds_per_unit = 0.05``: an uncontrolled myocyte of Eq. (1) oscillates with period 33-35
  model time units (n_p = 1-2), which maps to 1.65-1.75 s, i.e. 0.57-0.61 Hz, inside the 0.3-1 Hz
  band where the EHG bursts carry their power (the "fast wave low" band of the EHG literature).
  With the paper's dt = 0.1 the simulation then advances at exactly 200 Hz, so both clinical rates
  (200 Hz, Icelandic database; 20 Hz, term-preterm database) are integer strides.
* ``mm_per_site = 1.5``: a 64-site lattice spans 96 mm, so the term-preterm database's 70 mm
  square of electrodes fits with 13 mm margins and the Icelandic 4 x 4 grid (52.5 mm) covers its
  central 55 %. A site is a coarse-grained patch of myometrium (many myocytes), as in Eq. (1).
* ``mV_per_unit = 60``: V of the cell spans ~1 model unit (-0.07 to 0.93 in an oscillation), and
  a uterine smooth-muscle action potential ~60 mV.
* electrode height ``z = 10`` mm (abdominal wall between skin and myometrium, 1-2 cm), wall
  thickness ``d = 5`` mm, ``rho = 1``.

References
----------
Ferro, Somazzi & Sornette, Eq. (1) and the Discussion (surface EHG, 4 x 4 grids, fundal
sentinels); the pseudo-ECG: Gima & Rudy, Circ. Res. 90, 889 (2002); Plonsey & Barr,
*Bioelectricity* (volume-conductor source formula); the TPEHG and Icelandic 16-electrode EHG
databases (PhysioNet) for layouts, rates and filters.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import xarray as xr

from ..errors import ParameterError
from ..observers import AbstractObserver, RunInfo

__all__ = [
    "LAYOUTS",
    "PRESETS",
    "Acquisition",
    "EHGObserver",
    "Layout",
    "PhysicalScale",
    "VolumeConductor",
    "acquire",
    "channel_signals",
    "grid_layout",
    "lattice_grid",
    "lead_field",
    "make_layout",
    "periodic_laplacian",
    "potentials_from_recording",
    "sampling_stride",
]


def _pos(name: str, v, lo_open: bool = True) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v):
        raise ParameterError(name, "a finite number", v)
    if v < 0 or (lo_open and v == 0):
        raise ParameterError(name, "> 0" if lo_open else ">= 0", v)
    return float(v)


@dataclass(frozen=True)
class PhysicalScale:
    """Lattice units to physical units (module docstring for the defaults).

    Attributes
    ----------
    mm_per_site : lattice spacing h in mm.
    seconds_per_unit : seconds per model time unit.
    mV_per_unit : millivolts per model voltage unit (transmembrane V of Eq. 1).
    """

    mm_per_site: float = 1.5
    seconds_per_unit: float = 0.05
    mV_per_unit: float = 60.0

    def __post_init__(self) -> None:
        _pos("mm_per_site", self.mm_per_site)
        _pos("seconds_per_unit", self.seconds_per_unit)
        _pos("mV_per_unit", self.mV_per_unit)

    def simulation_rate(self, dt: float) -> float:
        """Steps per second of a run with time step ``dt`` (Hz)."""
        return 1.0 / (float(dt) * self.seconds_per_unit)

    def extent_mm(self, L: int) -> float:
        """Side of the tissue in mm (L sites)."""
        return int(L) * self.mm_per_site

    def to_dict(self) -> dict:
        return {"mm_per_site": self.mm_per_site, "seconds_per_unit": self.seconds_per_unit,
                "mV_per_unit": self.mV_per_unit}


@dataclass(frozen=True)
class VolumeConductor:
    """The medium between tissue and electrode (module docstring).

    Attributes
    ----------
    thickness_mm : thickness d of the myometrial sheet a site stands for.
    conductivity_ratio : rho = sigma_i / sigma_e at D = 1 (scales linearly with D).
    """

    thickness_mm: float = 5.0
    conductivity_ratio: float = 1.0

    def __post_init__(self) -> None:
        _pos("thickness_mm", self.thickness_mm)
        _pos("conductivity_ratio", self.conductivity_ratio)

    def kappa(self, scale: PhysicalScale, D: float) -> float:
        """kappa = rho D d v / (4 pi) in mV mm: phi_e = kappa sum_i Delta V_i / r_ie."""
        _pos("D", D, lo_open=False)
        return self.conductivity_ratio * float(D) * self.thickness_mm * scale.mV_per_unit / (4.0 * math.pi)


@dataclass(frozen=True, eq=False)
class Layout:
    """Electrodes over the tissue and the channels recorded from them.

    Attributes
    ----------
    name : layout name.
    xy_mm : (n, 2) electrode positions (x along lattice columns, y along rows; y = 0 is the
        fundal edge, y = L h the cervical edge), in mm from the tissue corner.
    z_mm : electrode height above the sheet (> 0).
    electrodes : electrode names.
    channels : (name, plus, minus) per channel: the potential of electrode ``plus`` minus that of
        ``minus`` (``minus = -1``: monopolar, referred to the far reference).
    """

    name: str
    xy_mm: np.ndarray
    z_mm: float = 10.0
    electrodes: tuple[str, ...] = ()
    channels: tuple[tuple[str, int, int], ...] = ()

    def __post_init__(self) -> None:
        xy = np.asarray(self.xy_mm, dtype=float)
        if xy.ndim != 2 or xy.shape[1] != 2 or xy.shape[0] < 1:
            raise ParameterError("electrode coordinates", "an (n, 2) array of (x, y) in mm, n >= 1", xy.shape)
        if not np.isfinite(xy).all():
            raise ParameterError("electrode coordinates", "finite", "non-finite entries")
        if isinstance(self.z_mm, bool) or not isinstance(self.z_mm, (int, float, np.integer, np.floating)) \
                or not math.isfinite(self.z_mm) or self.z_mm <= 0:
            raise ParameterError("z", "> 0 mm (the electrode lies above the tissue)", self.z_mm)
        n = xy.shape[0]
        names = tuple(self.electrodes) or tuple(f"E{k + 1}" for k in range(n))
        if len(names) != n:
            raise ParameterError("electrodes", f"{n} names", len(names))
        chans = tuple(self.channels) or tuple((names[k], k, -1) for k in range(n))
        for c in chans:
            if not (0 <= c[1] < n and -1 <= c[2] < n and c[1] != c[2]):
                raise ParameterError("channels", f"(name, plus, minus) with electrode indices in [0, {n})", c)
        xy.setflags(write=False)
        object.__setattr__(self, "xy_mm", xy)
        object.__setattr__(self, "z_mm", float(self.z_mm))
        object.__setattr__(self, "electrodes", names)
        object.__setattr__(self, "channels", tuple((str(a), int(b), int(c)) for a, b, c in chans))

    @property
    def n_electrodes(self) -> int:
        return int(self.xy_mm.shape[0])

    @property
    def channel_names(self) -> tuple[str, ...]:
        return tuple(c[0] for c in self.channels)

    def check(self, L: int, scale: PhysicalScale) -> None:
        """Refuse electrodes outside the tissue [0, L h] x [0, L h] (mm)."""
        ext = scale.extent_mm(L)
        bad = np.flatnonzero(((self.xy_mm < -1e-9) | (self.xy_mm > ext + 1e-9)).any(axis=1))
        if bad.size:
            k = int(bad[0])
            raise ParameterError(
                f"electrode {self.electrodes[k]} of layout {self.name!r}",
                f"inside the tissue [0, {ext:g}] x [0, {ext:g}] mm (L = {L} sites of {scale.mm_per_site:g} mm)",
                tuple(float(v) for v in self.xy_mm[k]),
                "use a larger --mm-per-site or another layout",
            )

    def to_dict(self) -> dict:
        return {"name": self.name, "xy_mm": self.xy_mm.tolist(), "z_mm": self.z_mm,
                "electrodes": list(self.electrodes), "channels": [list(c) for c in self.channels]}

    @classmethod
    def from_coordinates(cls, xy_mm, z_mm: float = 10.0, names: Sequence[str] | None = None,
                         name: str = "custom") -> Layout:
        """Monopolar electrodes at the given (x, y) positions in mm."""
        return cls(name, np.asarray(xy_mm, dtype=float), z_mm, tuple(names or ()))


def grid_layout(n: int, spacing_mm: float, centre_mm: tuple[float, float], z_mm: float = 10.0,
                name: str | None = None, ny: int | None = None) -> Layout:
    """An ``ny x n`` monopolar grid with ``spacing_mm`` pitch centred at ``centre_mm``, row-major
    from the fundal (small y) edge."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ParameterError("grid size", "an integer >= 1", n)
    ny = n if ny is None else ny
    _pos("spacing", spacing_mm)
    xs = (np.arange(n) - 0.5 * (n - 1)) * spacing_mm + centre_mm[0]
    ys = (np.arange(ny) - 0.5 * (ny - 1)) * spacing_mm + centre_mm[1]
    X, Y = np.meshgrid(xs, ys)
    xy = np.stack([X.ravel(), Y.ravel()], axis=1)
    return Layout(name or f"grid-{ny}x{n}", xy, z_mm)


def lattice_grid(n: int, L: int, scale: PhysicalScale, z_mm: float = 10.0) -> Layout:
    """``n x n`` electrodes covering the whole lattice, one over the centre of each block of
    ``L / n`` sites (``n = L``: one electrode over every site, the full resolution)."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= L:
        raise ParameterError("grid size", f"an integer in [1, L = {L}]", n)
    ext = scale.extent_mm(L)
    return grid_layout(n, ext / n, (0.5 * ext, 0.5 * ext), z_mm, name=f"lattice-{n}x{n}")


#: Named layouts (see :func:`make_layout`).
LAYOUTS = ("icelandic-4x4", "tpehg", "hd-8x8", "hd-16x16")

#: TPEHG: electrodes on the corners of a 70 mm square around the navel (two rows above and below
#: it, 7 cm apart); E1 upper left, E2 upper right, E3 lower right, E4 lower left (upper: towards
#: the fundus). Channels S1 = E2 - E1, S2 = E2 - E3, S3 = E4 - E3.
TPEHG_SIDE_MM = 70.0
ICELANDIC_SPACING_MM = 17.5


def make_layout(name: str, L: int, scale: PhysicalScale = PhysicalScale(), z_mm: float = 10.0,
                centre_mm: tuple[float, float] | None = None) -> Layout:
    """A named layout placed over an L x L lattice (centred unless ``centre_mm`` is given), checked
    to lie inside the tissue.

    ``name``: ``"icelandic-4x4"`` (16 monopolar, 17.5 mm pitch), ``"tpehg"`` (4 electrodes, 3
    bipolar channels), ``"hd-8x8"`` / ``"hd-16x16"`` (high-density grids over the same 52.5 mm
    square as the Icelandic grid: 7.5 mm and 3.5 mm pitch), ``"grid:NxN:SPACING"`` (any square
    grid, mm), ``"coords:X,Y;X,Y;..."`` (monopolar electrodes at given positions, mm) or
    ``"lattice:N"`` (:func:`lattice_grid`; ``"lattice:full"`` is N = L).
    """
    if not isinstance(name, str):
        raise ParameterError("layout", "a layout name", name)
    ext = scale.extent_mm(L)
    c = (0.5 * ext, 0.5 * ext) if centre_mm is None else tuple(float(v) for v in centre_mm)
    allowed = ", ".join(LAYOUTS) + ", grid:NxN:SPACING, coords:X,Y;X,Y;..., lattice:N, lattice:full"
    if name == "icelandic-4x4":
        lay = grid_layout(4, ICELANDIC_SPACING_MM, c, z_mm, name=name)
    elif name in ("hd-8x8", "hd-16x16"):
        n = 8 if name == "hd-8x8" else 16
        span = 3 * ICELANDIC_SPACING_MM
        lay = grid_layout(n, span / (n - 1), c, z_mm, name=name)
    elif name == "tpehg":
        s = 0.5 * TPEHG_SIDE_MM
        xy = np.array([[c[0] - s, c[1] - s], [c[0] + s, c[1] - s], [c[0] + s, c[1] + s], [c[0] - s, c[1] + s]])
        lay = Layout(name, xy, z_mm, ("E1", "E2", "E3", "E4"), (("S1", 1, 0), ("S2", 1, 2), ("S3", 3, 2)))
    elif m := re.fullmatch(r"grid:(\d+)x(\d+):([0-9.eE+-]+)", name):
        try:
            sp = float(m.group(3))
        except ValueError:
            raise ParameterError("layout", "one of " + allowed, name) from None
        lay = grid_layout(int(m.group(2)), sp, c, z_mm, name=name, ny=int(m.group(1)))
    elif name.startswith("coords:"):
        try:
            xy = [[float(v) for v in p.split(",")] for p in name[len("coords:"):].split(";") if p.strip()]
            arr = np.asarray(xy, dtype=float)
        except ValueError:
            raise ParameterError("layout", "coords:X,Y;X,Y;... with numbers in mm", name) from None
        lay = Layout.from_coordinates(arr, z_mm)
    elif m := re.fullmatch(r"lattice:(\d+|full)", name):
        n = L if m.group(1) == "full" else int(m.group(1))
        lay = lattice_grid(n, L, scale, z_mm)
    else:
        raise ParameterError("layout", "one of " + allowed, name)
    lay.check(L, scale)
    return lay


# ----------------------------------------------------------------------------- lead field


def periodic_laplacian(V: np.ndarray) -> np.ndarray:
    """``Delta V_i = sum_nbr V_j - 4 V_i`` over the last two axes (periodic 5-point stencil, the
    coupling of Eq. 1 divided by D)."""
    V = np.asarray(V, dtype=float)
    return (np.roll(V, 1, -1) + np.roll(V, -1, -1) + np.roll(V, 1, -2) + np.roll(V, -1, -2) - 4.0 * V)


def site_positions(L: int, scale: PhysicalScale) -> tuple[np.ndarray, np.ndarray]:
    """(x, y) of site centres in mm, each (L, L): site (row y, column x) at ((x + 1/2) h, (y + 1/2) h)."""
    c = (np.arange(L) + 0.5) * scale.mm_per_site
    X, Y = np.meshgrid(c, c)
    return X, Y


def inverse_distance(layout: Layout, L: int, scale: PhysicalScale) -> np.ndarray:
    """``1 / r_ie`` (n_electrodes, L, L) in 1/mm."""
    X, Y = site_positions(L, scale)
    dx = X[None] - layout.xy_mm[:, 0, None, None]
    dy = Y[None] - layout.xy_mm[:, 1, None, None]
    return 1.0 / np.sqrt(dx * dx + dy * dy + layout.z_mm**2)


def lead_field(layout: Layout, L: int, scale: PhysicalScale = PhysicalScale(),
               conductor: VolumeConductor = VolumeConductor(), D: float = 1.0) -> np.ndarray:
    """The lead-field matrix M (n_electrodes, L^2): ``phi_e = M[e] . V`` in mV for V in model units.

    ``M[e] = kappa * Delta(1/r_e)`` (module docstring): the pseudo-ECG of the diffusive
    transmembrane currents, with the symmetric periodic Laplacian moved onto the lead field.
    """
    layout.check(L, scale)
    g = inverse_distance(layout, L, scale)
    M = conductor.kappa(scale, D) * periodic_laplacian(g)
    return np.ascontiguousarray(M.reshape(layout.n_electrodes, L * L))


def potential_of_sources(I: np.ndarray, layout: Layout, scale: PhysicalScale = PhysicalScale(),
                         conductor: VolumeConductor = VolumeConductor(), D: float = 1.0) -> np.ndarray:
    """``phi_e = kappa * sum_i I_i / r_ie`` for a map of site source strengths ``I`` (L, L) in model
    units of ``Delta V`` (so that ``I = Delta V`` reproduces :func:`lead_field`)."""
    I = np.asarray(I, dtype=float)
    L = I.shape[-1]
    g = inverse_distance(layout, L, scale)
    return conductor.kappa(scale, D) * np.tensordot(g, I, axes=([1, 2], [-2, -1]))


def sampling_stride(fs: float, dt: float, scale: PhysicalScale) -> int:
    """Steps between samples at ``fs`` Hz: the simulation's rate ``1 / (dt s)`` over ``fs``, which
    must be an integer (samples are taken, never interpolated)."""
    fs = _pos("sampling rate", fs)
    rate = scale.simulation_rate(dt)
    if fs > rate * (1 + 1e-9):
        raise ParameterError("sampling rate", f"<= the simulation's rate 1/(dt * seconds_per_unit) = {rate:g} Hz",
                             fs, "lower the rate, or a smaller dt / seconds_per_unit")
    k = rate / fs
    s = int(round(k))
    if abs(k - s) > 1e-9 * k:
        raise ParameterError("sampling rate", f"the simulation's rate {rate:g} Hz divided by an integer", fs)
    return s


class EHGObserver(AbstractObserver):
    """Electrode potentials sampled while the simulation runs (memory: the samples only).

    Parameters
    ----------
    layout : Layout
        Electrodes (checked against the lattice at setup).
    fs : float
        Sampling rate in Hz; the simulation's rate ``1 / (dt * seconds_per_unit)`` must be an
        integer multiple of it (:func:`sampling_stride`).
    scale, conductor : PhysicalScale, VolumeConductor
    D : float
        The run's coupling (the intracellular conductance, module docstring); the engine does not
        pass it to observers, so it is given here (paper: 1).
    field : {"V", "V_obs"}
        Which recorded field drives the electrodes.
    start_step : int
        Samples are kept for global steps > ``start_step`` (default 0: the whole run).
    name : str
        Prefix of the output's variable and dimensions (default ``"ehg"``: ``ehg_potential``,
        ``electrode``, ``sample``); another name (``NAME_potential``, ``NAME_electrode``,
        ``NAME_sample``) lets several layouts watch one run side by side.

    Output
    ------
    ``ehg_potential`` (member, electrode, sample) in mV, ``sample_step`` / ``sample_time_s``
    (sample); attrs: layout (JSON), fs, scale. Samples of members stopped early are NaN.
    Acquisition (filters, noise, quantisation) is :func:`acquire`, applied to this output.

    References
    ----------
    Ferro, Somazzi & Sornette, Eq. (1); the pseudo-ECG (module docstring).
    """

    def __init__(self, layout: Layout, fs: float = 20.0, scale: PhysicalScale = PhysicalScale(),
                 conductor: VolumeConductor = VolumeConductor(), D: float = 1.0, field: str = "V",
                 start_step: int = 0, name: str = "ehg"):
        if not isinstance(name, str) or not name.isidentifier():
            raise ParameterError("name", "an identifier", name)
        self.name = name
        if not isinstance(layout, Layout):
            raise ParameterError("layout", "a Layout", type(layout).__name__)
        if field not in ("V", "V_obs"):
            raise ParameterError("field", "'V' or 'V_obs'", field)
        self.layout, self.scale, self.conductor = layout, scale, conductor
        self.fs = _pos("sampling rate", fs)
        self.D = _pos("D", D, lo_open=False)
        self.field = field
        self.fields = (field,)
        if isinstance(start_step, bool) or not isinstance(start_step, (int, np.integer)) or start_step < 0:
            raise ParameterError("start_step", "an integer >= 0", start_step)
        self.start_step = int(start_step)
        self.stride = 1

    def setup(self, info: RunInfo) -> None:
        super().setup(info)
        self.stride = sampling_stride(self.fs, info.dt, self.scale)
        self._MT = np.ascontiguousarray(lead_field(self.layout, info.L, self.scale, self.conductor, self.D).T)
        self._chunks: list[np.ndarray] = []
        self._steps: list[np.ndarray] = []

    def update(self, first_step: int, data: Mapping[str, np.ndarray], active: np.ndarray) -> None:
        x = np.asarray(data[self.field], dtype=float)
        B, n = x.shape[:2]
        steps = first_step + self.stride * np.arange(n)
        keep = steps > self.start_step
        if not keep.any():
            return
        x = x[:, keep]
        phi = (x.reshape(B * x.shape[1], -1) @ self._MT).reshape(B, x.shape[1], -1)
        phi[~np.asarray(active, dtype=bool)] = np.nan
        self._chunks.append(np.ascontiguousarray(phi.transpose(0, 2, 1)))
        self._steps.append(steps[keep])

    def result(self) -> xr.Dataset:
        B, n_e = self.info.n_members, self.layout.n_electrodes
        arr = np.concatenate(self._chunks, axis=2) if self._chunks else np.zeros((B, n_e, 0))
        steps = np.concatenate(self._steps) if self._steps else np.zeros(0, dtype=np.int64)
        ds = potentials_dataset(arr, steps, self.info.dt, self.layout, self.fs, self.scale, self.conductor, self.D)
        if self.name != "ehg":
            n = self.name
            ds = ds.rename({"ehg_potential": f"{n}_potential", "electrode": f"{n}_electrode", "sample": f"{n}_sample",
                            "sample_step": f"{n}_sample_step", "sample_time_s": f"{n}_sample_time_s"})
        return ds


def potentials_dataset(arr, steps, dt, layout, fs, scale, conductor, D) -> xr.Dataset:
    import json

    # the metadata rides on the variable too: simulate() keeps the run's own Dataset attributes
    meta = {"ehg_layout": json.dumps(layout.to_dict()), "ehg_fs": float(fs),
            "ehg_scale": json.dumps(scale.to_dict()),
            "ehg_conductor": json.dumps({"thickness_mm": conductor.thickness_mm,
                                         "conductivity_ratio": conductor.conductivity_ratio}),
            "ehg_D": float(D)}
    return xr.Dataset(
        {"ehg_potential": (("member", "electrode", "sample"), arr,
                           {"long_name": "electrode potential (pseudo-ECG of the transmembrane currents)",
                            "units": "mV", **meta})},
        coords={"electrode": list(layout.electrodes), "sample_step": ("sample", np.asarray(steps, dtype=np.int64)),
                "sample_time_s": ("sample", np.asarray(steps) * dt * scale.seconds_per_unit)},
        attrs=meta,
    )


def potentials_from_recording(source, layout: Layout, fs: float = 20.0, scale: PhysicalScale = PhysicalScale(),
                              conductor: VolumeConductor = VolumeConductor(), D: float | None = None,
                              field: str = "V", frames_per_chunk: int = 256) -> xr.Dataset:
    """Electrode potentials from a stored recording (``simulate --record V --record-out x.zarr``).

    The recorded frames are fed through :class:`EHGObserver` chunk by chunk (a chunk in memory at
    a time); the samples are those the observer would have taken during the run (identical up to
    the round-off of the grouping of the matrix products). ``D`` defaults to the run's coupling
    from the recording's ``config`` attribute; dt is read from it too (or from the time and step
    coordinates).
    """
    import json

    ds = xr.open_zarr(source, consolidated=None) if not isinstance(source, xr.Dataset) else source
    var = f"rec_{field}"
    if var not in ds:
        raise ParameterError("recording", f"a Zarr recording holding {var} (simulate --record {field})",
                             sorted(ds.data_vars))
    cfg = json.loads(ds.attrs["config"]) if "config" in ds.attrs else {}
    steps = np.asarray(ds["step"].values, dtype=np.int64)
    if "integration" in cfg:
        dt = float(cfg["integration"]["dt"])
    elif steps.size > 1:
        dt = float((ds["time"].values[-1] - ds["time"].values[0]) / (steps[-1] - steps[0]))
    else:
        raise ParameterError("recording", "a recording with its config attribute or >= 2 frames", str(source))
    if D is None:
        D = float(cfg.get("tissue", {}).get("D", 1.0))
    V = ds[var]
    B, _, L, L2 = V.shape
    obs = EHGObserver(layout, fs, scale, conductor, D, field=field)
    info = RunInfo(n_members=B, L=L, dt=dt, steps=int(steps[-1]) if steps.size else 0, t_eq=0,
                   controlled=np.zeros((B, L, L), bool), n_p=np.zeros((B, L, L), np.int64))
    obs.setup(info)
    rec_stride = int(np.min(np.diff(steps))) if steps.size > 1 else obs.stride
    if obs.stride % rec_stride or np.any(np.diff(steps) != rec_stride):
        raise ParameterError("sampling rate", f"a rate whose stride ({obs.stride} steps) is a multiple of the "
                             f"recording's stride ({rec_stride} steps)", fs)
    take = np.flatnonzero(steps % obs.stride == 0)
    active = np.ones(B, dtype=bool)
    for j0 in range(0, take.size, frames_per_chunk):
        idx = take[j0: j0 + frames_per_chunk]
        frames = np.asarray(V.isel(time=idx).values, dtype=float)
        obs.update(int(steps[idx[0]]), {field: frames}, active)
    out = obs.result()
    if "member" in ds.coords:
        out = out.assign_coords(member=ds["member"].values)
    return out


# ----------------------------------------------------------------------------- acquisition


@dataclass(frozen=True)
class Acquisition:
    """What the recorder does to the electrode potentials.

    Attributes
    ----------
    bands : per filtered copy of every channel, ``None`` (unfiltered) or ``(lo, hi)`` Hz: a
        Butterworth band-pass of ``filter_poles`` poles run forwards and backwards
        (``scipy.signal.sosfiltfilt``: zero phase), as the term-preterm database filters.
    filter_poles : poles of the band-pass (TPEHG: 4, i.e. ``butter(2, ..., "bandpass")``).
    noise_mV : standard deviation of white Gaussian measurement noise added to every electrode
        before the channels are formed (a bipolar channel carries sqrt(2) times it).
    gain : ADC gain in adu per mV; samples are rounded to integers and clipped to
        [-(2^(bits-1) - 1), 2^(bits-1) - 1] (the most negative code is WFDB's "no sample").
        Default 3276.7 adu/mV: a full scale of +-10 mV at 16 bits (0.31 uV a code); the largest
        deflections of an uncontrolled 64 x 64 lattice under the Icelandic grid reach ~4 mV at the
        default scale, noisy runs near the phase boundary ~1 mV.
    bits : ADC resolution (16).
    seed : the noise of member k is drawn from ``SeedSequence(seed, spawn_key=(k,))``.
    """

    bands: tuple[tuple[float, float] | None, ...] = (None,)
    filter_poles: int = 4
    noise_mV: float = 0.0
    gain: float = 3276.7
    bits: int = 16
    seed: int = 0

    def __post_init__(self) -> None:
        bands = []
        for b in self.bands:
            if b is None:
                bands.append(None)
                continue
            try:
                lo, hi = (float(v) for v in b)
            except (TypeError, ValueError):
                raise ParameterError("band", "None or (lo, hi) in Hz", b) from None
            if not (0 < lo < hi and math.isfinite(hi)):
                raise ParameterError("band", "0 < lo < hi (Hz)", b)
            bands.append((lo, hi))
        if not bands:
            raise ParameterError("bands", "at least one entry (None for unfiltered)", self.bands)
        object.__setattr__(self, "bands", tuple(bands))
        if isinstance(self.filter_poles, bool) or self.filter_poles not in (2, 4, 6, 8):
            raise ParameterError("filter_poles", "2, 4, 6 or 8", self.filter_poles)
        _pos("noise_mV", self.noise_mV, lo_open=False)
        _pos("gain", self.gain)
        if isinstance(self.bits, bool) or self.bits not in (8, 12, 16):
            raise ParameterError("bits", "8, 12 or 16", self.bits)

    @property
    def max_code(self) -> int:
        return 2 ** (self.bits - 1) - 1

    def signal_names(self, channels: Sequence[str]) -> list[str]:
        return [c if b is None else f"{c}_{b[0]:g}-{b[1]:g}Hz" for c in channels for b in self.bands]


#: Presets of the public databases: the term-preterm one (20 Hz, 3 bipolar channels, each
#: unfiltered and band-passed 0.08-4, 0.3-3, 0.3-4 Hz: 12 signals) and the Icelandic one (200 Hz,
#: 16 unfiltered monopolar signals).
PRESETS: dict[str, tuple[str, float, Acquisition]] = {
    "tpehg": ("tpehg", 20.0, Acquisition(bands=(None, (0.08, 4.0), (0.3, 3.0), (0.3, 4.0)))),
    "icelandic": ("icelandic-4x4", 200.0, Acquisition(bands=(None,))),
}


def channel_signals(potential: np.ndarray, layout: Layout) -> np.ndarray:
    """Channels (..., channel, sample) from electrode potentials (..., electrode, sample)."""
    p = np.asarray(potential, dtype=float)
    out = np.empty(p.shape[:-2] + (len(layout.channels), p.shape[-1]))
    for k, (_, a, b) in enumerate(layout.channels):
        out[..., k, :] = p[..., a, :] - (p[..., b, :] if b >= 0 else 0.0)
    return out


def _bandpass(x: np.ndarray, band, fs: float, poles: int) -> np.ndarray:
    from scipy import signal

    lo, hi = band
    if hi >= 0.5 * fs:
        raise ParameterError("band", f"with its upper edge below the Nyquist frequency {0.5 * fs:g} Hz", band)
    sos = signal.butter(poles // 2, [lo, hi], btype="bandpass", fs=fs, output="sos")
    try:
        return signal.sosfiltfilt(sos, x, axis=-1)
    except ValueError as exc:  # record shorter than the filter's padding
        raise ParameterError("record length", f"long enough for the {lo:g}-{hi:g} Hz zero-phase filter",
                             x.shape[-1], str(exc)) from None


def acquire(potentials: xr.Dataset, acquisition: Acquisition = Acquisition(), layout: Layout | None = None
            ) -> xr.Dataset:
    """Measurement noise, channels, band-pass filters and quantisation of :class:`EHGObserver` output.

    Returns
    -------
    xarray.Dataset
        ``ehg`` (member, signal, sample) in mV (the quantised values times 1/gain), ``ehg_digital``
        (member, signal, sample) int16/int32 ADC codes, ``ehg_clipped`` (member, signal) number of
        samples clipped at full scale; attrs: fs, gain, bits, units, bands. Member k's noise comes
        from ``SeedSequence(seed, spawn_key=(k,))`` with k the member label, so the record of a
        member does not depend on the batch it ran in.
    """
    import json

    meta = potentials["ehg_potential"].attrs
    if layout is None:
        d = json.loads(meta["ehg_layout"])
        layout = Layout(d["name"], np.asarray(d["xy_mm"]), d["z_mm"], tuple(d["electrodes"]),
                        tuple(tuple(c) for c in d["channels"]))
    fs = float(meta["ehg_fs"])
    P = np.asarray(potentials["ehg_potential"].values, dtype=float)
    members = potentials["member"].values if "member" in potentials.coords else np.arange(P.shape[0])
    if acquisition.noise_mV > 0:
        P = P.copy()
        for i, k in enumerate(members):
            rng = np.random.default_rng(np.random.SeedSequence(int(acquisition.seed), spawn_key=(int(k),)))
            P[i] += rng.normal(0.0, acquisition.noise_mV, size=P[i].shape)
    ch = channel_signals(P, layout)
    parts = [ch if b is None else _bandpass(ch, b, fs, acquisition.filter_poles) for b in acquisition.bands]
    # signal order: channel-major (S1, S1 filtered ..., S2, ...), as the term-preterm records
    sig = np.stack(parts, axis=-2).reshape(P.shape[0], -1, P.shape[-1])
    m = acquisition.max_code
    with np.errstate(invalid="ignore"):
        codes = np.rint(sig * acquisition.gain)
    clipped = (np.abs(codes) > m).sum(axis=-1)
    codes = np.clip(np.nan_to_num(codes, nan=0.0), -m, m)
    dtype = np.int16 if acquisition.bits <= 16 else np.int32
    digital = codes.astype(dtype)
    names = acquisition.signal_names(layout.channel_names)
    return xr.Dataset(
        {"ehg": (("member", "signal", "sample"), digital / acquisition.gain,
                 {"long_name": "acquired EHG signal (quantised)", "units": "mV"}),
         "ehg_digital": (("member", "signal", "sample"), digital,
                         {"long_name": "ADC codes", "units": "adu", "gain_adu_per_mV": acquisition.gain}),
         "ehg_clipped": (("member", "signal"), clipped, {"long_name": "samples clipped at full scale"})},
        coords={"member": members, "signal": names,
                "sample_time_s": ("sample", potentials["sample_time_s"].values)},
        attrs={**{k: v for k, v in meta.items() if k.startswith("ehg_")}, "fs": fs, "gain_adu_per_mV": acquisition.gain, "bits": acquisition.bits,
               "units": "mV", "noise_mV": acquisition.noise_mV,
               "bands": json.dumps([None if b is None else list(b) for b in acquisition.bands]),
               "filter": f"Butterworth band-pass, {acquisition.filter_poles} poles, forward-backward (zero phase)"},
    )
