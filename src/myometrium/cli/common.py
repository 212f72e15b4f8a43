"""Helpers shared by the CLI command modules."""

from __future__ import annotations

import json
import math
import os
import shutil
import sys
from pathlib import Path

import numpy as np
import xarray as xr

from .._io import quiet_zarr


def _clean(o):
    if isinstance(o, dict):
        return {str(k): _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, np.ndarray):
        return _clean(o.tolist())
    if isinstance(o, (np.floating, float)):
        f = float(o)
        return None if not math.isfinite(f) else f
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, np.bool_):
        return bool(o)
    return o


def emit_json(obj) -> None:
    """Print one JSON object on stdout (NaN/Inf become null, NumPy types plain numbers)."""
    sys.stdout.write(json.dumps(_clean(obj)) + "\n")
    sys.stdout.flush()


def write_dataset(ds: xr.Dataset, path: Path) -> None:
    """Write ``ds`` to ``path`` (.nc via h5netcdf, or .zarr) atomically: a temporary sibling is
    written first and renamed into place, so an interrupted write leaves no partial result."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    if tmp.exists():
        shutil.rmtree(tmp) if tmp.is_dir() else tmp.unlink()
    ds = ds.copy()
    for v in ds.variables.values():
        if v.dtype == bool:
            v.attrs["dtype_bool"] = 1
    if path.suffix == ".zarr":
        with quiet_zarr():
            ds.to_zarr(tmp, mode="w")
    else:
        ds.to_netcdf(tmp, engine="h5netcdf")
    if path.exists():
        shutil.rmtree(path) if path.is_dir() else path.unlink()
    os.replace(tmp, path)
