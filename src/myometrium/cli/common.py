"""Helpers shared by the CLI command modules."""

from __future__ import annotations

import json
import math
import os
import shutil
import sys
import tempfile
from contextlib import contextmanager, nullcontext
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
    tmp = scratch_path(path)
    ds = ds.copy()
    for v in ds.variables.values():
        if v.dtype == bool:
            v.attrs["dtype_bool"] = 1
    if path.suffix == ".zarr":
        with quiet_zarr():
            ds.to_zarr(tmp, mode="w")
    else:
        ds.to_netcdf(tmp, engine="h5netcdf")
    put_in_place(tmp, path)


def scratch_path(path: Path) -> Path:
    """The temporary sibling a result is written to before :func:`put_in_place` (none left over)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    remove_path(tmp)
    return tmp


def remove_path(path: Path) -> None:
    """Remove the file or directory tree at ``path``, if there is one."""
    path = Path(path)
    if path.is_dir():
        shutil.rmtree(path)
    elif path.exists():
        path.unlink()


def put_in_place(tmp: Path, path: Path) -> None:
    """Replace ``path`` (a file or a Zarr directory) by the finished ``tmp``."""
    remove_path(path)
    os.replace(tmp, path)


@contextmanager
def run_context(out: Path | None, *, prefix: str = "myometrium-", **options):
    """A :class:`~myometrium.experiments.base.RunContext` whose result store lives under ``out``, or
    under a temporary folder removed afterwards when ``out`` is None; its executor is shut down at
    the end, also when the command fails. ``options`` go to ``RunContext`` (workers, progress, ...)."""
    from ..experiments.base import RunContext
    from ..runtime import shutdown

    with tempfile.TemporaryDirectory(prefix=prefix) if out is None else nullcontext(str(out)) as root:
        ctx = RunContext(out=Path(root), **options)
        try:
            yield ctx
        finally:
            shutdown(ctx)
