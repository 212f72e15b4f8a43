"""``myometrium ehg record`` and ``myometrium ehg features``: the virtual EHG on the command line."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from ..errors import ParameterError
from .common import emit_json, write_dataset

Opt = typer.Option
Arg = typer.Argument


def _bands(text: str | None, layout: str):
    if text is None:
        return (None, (0.08, 4.0), (0.3, 3.0), (0.3, 4.0)) if layout == "tpehg" else (None,)
    out = []
    for part in text.split(","):
        part = part.strip()
        if part in ("none", "raw"):
            out.append(None)
            continue
        try:
            lo, hi = (float(v) for v in part.split("-"))
        except ValueError:
            raise ParameterError("--bands", "comma-separated 'none' or 'LO-HI' (Hz)", text) from None
        out.append((lo, hi))
    return tuple(out)


def register(app: typer.Typer) -> None:
    ehg = typer.Typer(help="Virtual electrohysterogram: electrodes over a recorded run, WFDB records, features.",
                      no_args_is_help=True)
    app.add_typer(ehg, name="ehg")

    @ehg.command("record")
    def record_cmd(
        run: Annotated[Path, Opt("--from", help="Zarr recording of V (simulate --record V --record-out RUN.zarr)")],
        out: Annotated[Path, Opt("--out", help="WFDB record path (REC -> REC.hea + REC.dat), or .nc / .zarr")],
        layout: Annotated[str, Opt("--layout", help="icelandic-4x4, tpehg, hd-8x8, hd-16x16, grid:NxN:MM, "
                                   "coords:X,Y;..., lattice:N")] = "icelandic-4x4",
        fs: Annotated[float | None, Opt("--fs", help="sampling rate in Hz (default 20 for tpehg, else 200)")] = None,
        bands: Annotated[str | None, Opt("--bands", help="filtered copies: 'none,0.08-4,...' (default: tpehg's "
                                         "four for tpehg, unfiltered otherwise)")] = None,
        noise_mV: Annotated[float, Opt("--noise-mV", help="measurement noise std per electrode (mV)")] = 0.0,
        gain: Annotated[float, Opt("--gain", help="ADC gain (adu/mV), 16 bits")] = 3276.7,
        z_mm: Annotated[float, Opt("--z-mm", help="electrode height above the tissue (mm)")] = 10.0,
        mm_per_site: Annotated[float, Opt("--mm-per-site", help="lattice spacing (mm)")] = 1.5,
        seconds_per_unit: Annotated[float, Opt("--seconds-per-unit", help="seconds per model time unit")] = 0.05,
        member: Annotated[int, Opt("--member", help="which member of the recording")] = 0,
        seed: Annotated[int, Opt("--seed", help="seed of the measurement noise")] = 0,
        as_json: Annotated[bool, Opt("--json", help="print one JSON object")] = False,
    ) -> None:
        """Put electrodes over a recorded run and write what they record (WFDB, NetCDF or Zarr).

        Nothing is written unless every step succeeded."""
        import xarray as xr

        from ..instruments.ehg import Acquisition, PhysicalScale, acquire, make_layout, potentials_from_recording
        from ..instruments.wfdb_io import record_paths, write_record

        if not (run.is_dir() and (run / "rec_V").exists()):
            raise ParameterError("--from", "a Zarr recording holding V (simulate --record V --record-out RUN.zarr)",
                                 str(run))
        wfdb_out = out.suffix not in (".nc", ".zarr")
        if wfdb_out:
            record_paths(out)
        scale = PhysicalScale(mm_per_site=mm_per_site, seconds_per_unit=seconds_per_unit)
        src = xr.open_zarr(run, consolidated=None)
        L = int(src.sizes["y"])
        lay = make_layout(layout, L, scale, z_mm=z_mm)
        if fs is None:
            fs = 20.0 if layout == "tpehg" else 200.0
        acq = Acquisition(bands=_bands(bands, layout), noise_mV=noise_mV, gain=gain, seed=seed)
        members = list(np.asarray(src["member"].values)) if "member" in src.coords else list(range(src.sizes["member"]))
        if member not in members:
            raise ParameterError("--member", f"one of the recording's members {members}", member)
        sub = src.isel(member=[members.index(member)])
        pot = potentials_from_recording(sub, lay, fs=fs, scale=scale)
        sig = acquire(pot, acq, lay)
        n_clip = int(sig["ehg_clipped"].sum())
        if wfdb_out:
            comments = [f"myometrium virtual EHG: layout {lay.name}, z {lay.z_mm:g} mm, "
                        f"{scale.mm_per_site:g} mm/site, {scale.seconds_per_unit:g} s/unit, member {member}"]
            paths = write_record(sig, out, comments=comments)
        else:
            write_dataset(sig, out)
            paths = [out]
        res = {"out": [str(p) for p in paths], "layout": lay.name, "signals": list(map(str, sig["signal"].values)),
               "fs": fs, "samples": int(sig.sizes["sample"]), "clipped_samples": n_clip}
        if as_json:
            emit_json(res)
        else:
            for k, v in res.items():
                typer.echo(f"{k}: {v}")

    @ehg.command("features")
    def features_cmd(
        record: Annotated[Path, Arg(help="WFDB record (REC or REC.hea)")],
        window_s: Annotated[float, Opt("--window-s", help="feature window (s)")] = 60.0,
        step_s: Annotated[float | None, Opt("--step-s", help="feature window step (s; default the window)")] = None,
        sentinel_window_s: Annotated[float | None, Opt("--sentinel-window-s", help="sentinel window (s; "
                                                       "default a tenth of the record)")] = None,
        signals: Annotated[str | None, Opt("--signals", help="comma-separated signal names (default all)")] = None,
        out: Annotated[Path | None, Opt("--out", help="write the features (.nc or .zarr)")] = None,
        as_json: Annotated[bool, Opt("--json", help="print one JSON object")] = False,
    ) -> None:
        """EHG features per channel and window, and the paper's sentinel on every channel."""
        import xarray as xr

        from ..analysis.ehg_features import channel_features, pair_features, sentinel
        from ..instruments.wfdb_io import read_record

        if out is not None and out.suffix not in (".nc", ".zarr"):
            raise ParameterError("--out", "a path ending in .nc or .zarr", str(out))
        rec = read_record(record)
        if signals:
            names = [s.strip() for s in signals.split(",")]
            missing = [s for s in names if s not in list(rec["signal"].values)]
            if missing:
                raise ParameterError("--signals", f"names from {list(map(str, rec['signal'].values))}", missing)
            rec = rec.sel(signal=names)
        fs = float(rec.attrs["fs"])
        n = int(rec.sizes["sample"])
        win = int(round(window_s * fs))
        step = int(round((step_s if step_s is not None else window_s) * fs))
        sig = rec["ehg"].values
        feats = channel_features(sig, fs, win, step)
        pairs = pair_features(sig, fs, win, step)
        swin = int(round(sentinel_window_s * fs)) if sentinel_window_s else max(8, n // 10)
        sen = sentinel(sig, swin, max(1, swin // 8))
        names = list(map(str, rec["signal"].values))
        ds = xr.merge([feats, pairs, sen.rename({"metric": "sentinel_metric", "tau": "sentinel_tau",
                                                  "window": "sentinel_window"})], compat="override")
        ds = ds.assign_coords(channel=names)
        ds.attrs.update(record=str(record), fs=fs)
        if out is not None:
            write_dataset(ds, out)
        res = {
            "record": str(record), "fs": fs, "signals": names, "samples": n, "windows": int(feats.sizes["window"]),
            "features": {c: {k: float(np.nanmean(feats[k].values[i])) for k in feats.data_vars}
                         for i, c in enumerate(names)},
            "coherence_mean": float(np.nanmean(pairs["coherence"].values)) if pairs.sizes["pair"] else None,
            "sentinel_tau": {c: {k: float(sen["tau"].values[i, j]) for j, k in enumerate(sen["kind"].values)}
                             for i, c in enumerate(names)},
            "sentinel_W": int(sen.attrs["W"]),
        }
        if out is not None:
            res["out"] = str(out)
        if as_json:
            emit_json(res)
        else:
            typer.echo(json.dumps(res, indent=1, default=float))
