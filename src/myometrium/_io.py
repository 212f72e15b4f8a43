"""Small I/O helpers shared by the observers and the command line."""

from __future__ import annotations

import contextlib
import warnings
from pathlib import Path


@contextlib.contextmanager
def quiet_zarr():
    """Silence zarr's notice that consolidated metadata is not part of the Zarr v3 specification.

    Stores are written with consolidated metadata on purpose: it is what ``xarray.open_zarr`` looks
    for first, so a plain ``xr.open_zarr(path)`` opens them fast and without a warning. zarr >= 3
    warns on every such write (``ZarrUserWarning``), which users of ``--out run.zarr`` would see on
    each run; only that message is filtered, any other warning still shows.
    """
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Consolidated metadata is currently not part", category=UserWarning)
        yield


def consolidate_zarr(path: str | Path) -> None:
    """Write the consolidated metadata of the Zarr store at ``path`` (after its last append)."""
    import zarr

    with quiet_zarr():
        zarr.consolidate_metadata(str(path))
