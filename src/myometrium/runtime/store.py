"""The result store: one NetCDF file per task, keyed by the task's configuration and code.

A task's key has two parts, ``CONFIG-CODE``. ``CONFIG`` is the SHA-256 of its function's qualified
name, the canonical JSON of its arguments and the package version (:func:`task_key`); ``CODE`` is
the hash of the source the task can execute, its module and the package modules it reaches through
imports (:func:`myometrium.runtime.codehash.code_hash`). A rerun with the same configuration and
the same code finds the result; a change of any parameter, of the package version or of the code
the task runs computes it anew. A paper-scale run is stopped and resumed many times, so a result
made by other code must never be reused: a stored result with the same ``CONFIG`` and another
``CODE`` (or none, a key of ``CONFIG`` only) is *stale*; :meth:`ResultStore.load` refuses it
(:class:`StaleResult`), :meth:`ResultStore.stale` lists it, and saving the fresh result removes it.

Every write goes to a uniquely named temporary file in the destination directory and is moved into
place with :func:`os.replace`, which is atomic on POSIX file systems: a reader sees either no
result or a complete one, a run killed mid-write leaves only a temporary file (ignored, and removed
by :meth:`ResultStore.clean_tmp`), and two processes writing the same key each write their own
temporary file and the last rename wins -- the results are identical anyway, because a task is a
pure function of its arguments.

Results are xarray Datasets stored as NetCDF-4 through h5netcdf (no pickle). NetCDF cannot hold
boolean variables or attributes that are ``bool``, ``None``, dicts or nested lists: boolean
variables are encoded by xarray (int8 + ``dtype: bool``) and such attributes are written as JSON
strings listed in the file attribute ``_json_attrs`` and decoded on load, so what
:meth:`ResultStore.load` returns is what :meth:`ResultStore.save` was given, up to NumPy types of
attribute values.
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import json
import math
import os
import platform
import socket
import time
import uuid
from collections.abc import Callable
from datetime import UTC, datetime
from numbers import Number
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from .. import __version__

__all__ = [
    "ResultStore",
    "StaleResult",
    "canonical",
    "canonical_json",
    "fn_name",
    "read_netcdf",
    "task_key",
    "write_netcdf",
]

#: file attribute listing the attributes stored as JSON strings: a JSON list of [variable, name]
#: pairs, variable "" meaning the Dataset itself
JSON_ATTRS = "_json_attrs"


# --------------------------------------------------------------------------------------------
# keys


def fn_name(fn: Callable) -> str:
    """``module.qualname`` of a function, the part of the key that names the computation."""
    mod = getattr(fn, "__module__", None)
    qual = getattr(fn, "__qualname__", None) or getattr(fn, "__name__", None)
    if mod is None or qual is None:
        raise TypeError(f"task function must be a named module-level function; got {fn!r}")
    if "<locals>" in qual or "<lambda>" in qual:
        raise TypeError(
            f"task function must be defined at module level (picklable); got {mod}.{qual}"
        )
    return f"{mod}.{qual}"


def canonical(obj: Any) -> Any:
    """A JSON-able, order-independent image of ``obj`` (the arguments of a task).

    Parameter objects with ``to_dict`` (all of :mod:`myometrium.params`) use it; other dataclasses
    are taken field by field with their class name (two dataclasses with equal fields but different
    types get different keys); dicts, lists, tuples, NumPy scalars and arrays, paths and enums are
    converted. Floats keep their shortest round-trip repr, so equal floats give equal keys.
    Non-finite floats become the strings ``"nan"``, ``"inf"``, ``"-inf"``.
    """
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else repr(f)
    if hasattr(obj, "to_dict") and callable(obj.to_dict):
        return {"__type__": type(obj).__qualname__, **canonical(obj.to_dict())}
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        d = {f.name: canonical(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
        return {"__type__": type(obj).__qualname__, **d}
    if isinstance(obj, dict):
        return {str(k): canonical(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [canonical(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return {"__ndarray__": canonical(obj.tolist()), "dtype": str(obj.dtype)}
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, enum.Enum):
        return canonical(obj.value)
    raise TypeError(
        f"task arguments must be JSON-able values, dataclasses or parameter objects; "
        f"got {type(obj).__name__}"
    )


def canonical_json(obj: Any) -> str:
    """Canonical JSON text of ``obj`` (sorted keys, no spaces)."""
    return json.dumps(canonical(obj), sort_keys=True, separators=(",", ":"), allow_nan=False)


def task_key(fn: Callable, args: Any, version: str = __version__) -> str:
    """SHA-256 (hex) of the function's qualified name, its canonical arguments and the version."""
    blob = json.dumps(
        {"fn": fn_name(fn), "args": canonical(args), "version": version},
        sort_keys=True,
        separators=(",", ":"),
    )
    return hashlib.sha256(blob.encode()).hexdigest()


# --------------------------------------------------------------------------------------------
# NetCDF encoding


def _netcdf_ok(v: Any) -> bool:
    if isinstance(v, (bool, np.bool_)) or v is None:
        return False
    if isinstance(v, (str, bytes)):
        return True
    if isinstance(v, Number):
        return True
    if isinstance(v, np.ndarray):
        return v.dtype.kind in "iufSU" and v.ndim <= 1
    if isinstance(v, (list, tuple)):
        if not v:
            return False
        if all(isinstance(x, str) for x in v):
            return True
        return all(isinstance(x, Number) and not isinstance(x, (bool, np.bool_)) for x in v)
    return False


def _json_attr(v: Any) -> str:
    return json.dumps(canonical(v), sort_keys=True)


def encode_for_netcdf(ds: xr.Dataset) -> xr.Dataset:
    """A shallow copy of ``ds`` whose attributes NetCDF can hold (see module docstring)."""
    out = ds.copy(deep=False)
    out.attrs = dict(ds.attrs)
    marked: list[list[str]] = []
    for name, a in [("", out.attrs)] + [(str(k), v.attrs) for k, v in out.variables.items()]:
        for k in list(a):
            if not _netcdf_ok(a[k]):
                a[k] = _json_attr(a[k])
                marked.append([name, str(k)])
    out.attrs.pop(JSON_ATTRS, None)
    if marked:
        out.attrs[JSON_ATTRS] = json.dumps(marked)
    return out


def decode_from_netcdf(ds: xr.Dataset) -> xr.Dataset:
    """Undo :func:`encode_for_netcdf` on a loaded Dataset (in place; returns it)."""
    marked = ds.attrs.pop(JSON_ATTRS, None)
    if marked:
        for name, k in json.loads(marked):
            a = ds.attrs if name == "" else ds[name].attrs
            if k in a:
                a[k] = json.loads(a[k])
    return ds


def write_netcdf(ds: xr.Dataset, path: str | Path) -> Path:
    """Write ``ds`` to ``path`` atomically (temporary sibling + :func:`os.replace`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}")
    try:
        enc = encode_for_netcdf(ds)
        encoding = {
            k: {"zlib": True, "complevel": 4}
            for k, v in enc.data_vars.items()
            if v.ndim >= 1 and v.dtype.kind in "iuf" and v.size >= 64
        }
        enc.to_netcdf(tmp, engine="h5netcdf", encoding=encoding)
        with open(tmp, "rb") as fh:  # make the data durable before the rename publishes it
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def read_netcdf(path: str | Path) -> xr.Dataset:
    """Load a Dataset written by :func:`write_netcdf` fully into memory (the file is closed)."""
    with xr.open_dataset(path, engine="h5netcdf") as f:
        ds = f.load()
    for v in ds.variables.values():
        v.encoding.pop("source", None)
    return decode_from_netcdf(ds)


def _write_json_atomic(obj: Any, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}")
    try:
        tmp.write_text(json.dumps(obj, indent=1, sort_keys=True, default=str))
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


# --------------------------------------------------------------------------------------------
# the store


class StaleResult(KeyError):
    """A result is stored for the task's configuration but was made by other code."""

    def __init__(self, key: str, stale: list[str]) -> None:
        self.key, self.stale = key, stale
        super().__init__(f"result {key[:12]} is stored only as made by other code ({', '.join(stale)}); "
                         f"it must be computed again")


def split_key(key: str) -> tuple[str, str]:
    """``(CONFIG, CODE)`` of a store key (``CODE`` is ``""`` for a key of ``CONFIG`` only)."""
    config, _, code = key.partition("-")
    return config, code


class ResultStore:
    """Task results on disk, one NetCDF file (plus a JSON provenance sidecar) per key.

    Layout: ``ROOT/<key[:2]>/<key>.nc`` and ``ROOT/<key[:2]>/<key>.json``. The sidecar (written
    first) records the function, arguments, version, host and wall time; the NetCDF file (written
    last) is what marks the key as done.

    Parameters
    ----------
    root : path
        Directory of the store; created if missing.
    """

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)

    def __repr__(self) -> str:
        return f"ResultStore({str(self.root)!r})"

    def path(self, key: str) -> Path:
        """The NetCDF file of ``key``."""
        config, code = split_key(key)
        if (not config or any(c not in "0123456789abcdef" for c in config + code)
                or key.count("-") > 1 or key.endswith("-")):
            raise ValueError(f"store key must be a lowercase hex digest, or two joined by '-'; got {key!r}")
        return self.root / key[:2] / f"{key}.nc"

    def stale(self, key: str) -> list[str]:
        """Keys stored for the configuration of ``key`` with other code (or with no code hash)."""
        config, _ = split_key(key)
        d = self.path(key).parent
        if not d.is_dir():
            return []
        out = [p.stem for p in d.glob(f"{config}*.nc") if p.stem != key and split_key(p.stem)[0] == config]
        return sorted(out)

    def meta_path(self, key: str) -> Path:
        """The JSON provenance sidecar of ``key``."""
        return self.path(key).with_suffix(".json")

    def has(self, key: str) -> bool:
        """Whether a complete result is stored under ``key``."""
        return self.path(key).is_file()

    def load(self, key: str) -> xr.Dataset:
        """The stored Dataset of ``key``, loaded into memory.

        Raises :class:`StaleResult` (a ``KeyError``) if only results of the same configuration made
        by other code are stored, ``KeyError`` if none is."""
        p = self.path(key)
        if not p.is_file():
            stale = self.stale(key)
            if stale:
                raise StaleResult(key, stale)
            raise KeyError(key)
        return read_netcdf(p)

    def meta(self, key: str) -> dict[str, Any]:
        """The provenance sidecar of ``key`` (empty dict if absent)."""
        p = self.meta_path(key)
        return json.loads(p.read_text()) if p.is_file() else {}

    def save(self, key: str, ds: xr.Dataset, meta: dict[str, Any] | None = None) -> Path:
        """Store ``ds`` under ``key`` atomically; ``meta`` goes to the JSON sidecar."""
        if not isinstance(ds, xr.Dataset):
            raise TypeError(f"a task must return an xarray.Dataset; got {type(ds).__name__}")
        p = self.path(key)
        p.parent.mkdir(parents=True, exist_ok=True)
        record = {
            "key": key,
            "saved": datetime.now(UTC).isoformat(timespec="seconds"),
            "host": socket.gethostname(),
            "pid": os.getpid(),
            "python": platform.python_version(),
            "package_version": __version__,
            **(meta or {}),
        }
        _write_json_atomic(record, self.meta_path(key))
        out = write_netcdf(ds, p)
        for old in self.stale(key):  # the fresh result replaces those made by other code
            for q in (self.path(old), self.meta_path(old)):
                try:
                    q.unlink()
                except FileNotFoundError:  # another process removed it first
                    pass
        return out

    def keys(self) -> list[str]:
        """All keys with a complete result."""
        return sorted(p.stem for p in self.root.glob("??/*.nc"))

    def clean_tmp(self, older_than_s: float = 3600.0) -> int:
        """Remove temporary files left by killed writers (older than ``older_than_s``)."""
        now = time.time()
        n = 0
        for p in self.root.glob("??/.*.tmp-*"):
            try:
                if now - p.stat().st_mtime > older_than_s:
                    p.unlink()
                    n += 1
            except FileNotFoundError:
                pass
        return n
