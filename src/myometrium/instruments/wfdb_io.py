"""WFDB records of EHG signals: written with the ``wfdb`` package, read back with validation.

A record is a header ``NAME.hea`` (sampling rate, length, and per signal its file, format, ADC gain
in adu/mV, baseline, units, checksum and name) and a data file ``NAME.dat`` (format 16: 16-bit
little-endian two's complement, signals interleaved), the layout of the public term-preterm
(20 Hz, 12 signals) and Icelandic (200 Hz, 16 signals) EHG databases; ``wfdb.rdrecord`` reads what
:func:`write_record` writes.

:func:`read_record` refuses, with a :class:`~myometrium.errors.ParameterError`, a header it cannot
parse, a data file shorter or longer than the header's signal length says (a truncated file), and
a signal whose checksum disagrees with its data.

References
----------
PhysioNet WFDB header format (``header(5)``) and signal formats (``signal(5)``); the ``wfdb``
Python package.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from pathlib import Path

import numpy as np
import xarray as xr

from ..errors import ParameterError

__all__ = ["read_record", "record_paths", "write_record"]

#: bytes per sample of the WFDB formats this reader sizes (212: 3 bytes per 2 samples)
_BYTES = {"16": 2.0, "61": 2.0, "80": 1.0, "212": 1.5, "24": 3.0, "32": 4.0}


def record_paths(path: str | Path) -> tuple[Path, str]:
    """(directory, record name) of ``path`` (with or without ``.hea``)."""
    p = Path(path)
    if p.suffix in (".hea", ".dat"):
        p = p.with_suffix("")
    name = p.name
    if not re.fullmatch(r"[-\w]+", name):
        raise ParameterError("record name", "letters, digits, '_' or '-' (WFDB record names)", name)
    return p.parent, name


def write_record(ds: xr.Dataset, path: str | Path, member=None, comments: list[str] | None = None) -> list[Path]:
    """Write one member of an :func:`myometrium.instruments.ehg.acquire` result as a WFDB record.

    The ADC codes ``ehg_digital`` are written as they are (format 16), with gain ``gain_adu_per_mV``,
    baseline 0 and units mV, so that ``wfdb.rdrecord(path).p_signal`` gives back ``ehg`` exactly.
    Both files are written in a scratch directory and moved into place only when complete.

    Returns the paths of the header and the data file.
    """
    import wfdb

    d, name = record_paths(path)
    dig = ds["ehg_digital"]
    if "member" in dig.dims:
        dig = dig.isel(member=0) if member is None else dig.sel(member=member)
    codes = np.ascontiguousarray(np.asarray(dig.transpose("sample", "signal").values, dtype=np.int64))
    if codes.shape[0] < 1:
        raise ParameterError("record", "at least one sample", codes.shape[0])
    gain = float(ds.attrs["gain_adu_per_mV"])
    fs = float(ds.attrs["fs"])
    names = [str(s) for s in ds["signal"].values]
    d.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{name}.tmp-", dir=d))
    try:
        wfdb.wrsamp(name, fs=fs, units=["mV"] * len(names), sig_name=names, d_signal=codes,
                    fmt=["16"] * len(names), adc_gain=[gain] * len(names), baseline=[0] * len(names),
                    comments=list(comments or []), write_dir=str(tmp))
        out = []
        for ext in (".hea", ".dat"):
            os.replace(tmp / f"{name}{ext}", d / f"{name}{ext}")
            out.append(d / f"{name}{ext}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out


def _checksum(col: np.ndarray) -> int:
    """The 16-bit sum of a signal's samples (written signed or unsigned: compared modulo 2^16)."""
    return int(np.asarray(col, dtype=np.int64).sum()) & 0xFFFF


def read_record(path: str | Path) -> xr.Dataset:
    """Read a WFDB record and check it against its header.

    Returns
    -------
    xarray.Dataset
        ``ehg`` (signal, sample) in the header's physical units, ``ehg_digital`` the stored codes;
        coords ``signal`` (names), ``sample_time_s``; attrs ``fs``, ``units``, ``record``,
        ``comments``.
    """
    import wfdb

    d, name = record_paths(path)
    stem = str(d / name)
    hea = d / f"{name}.hea"
    if not hea.is_file():
        raise ParameterError("WFDB record", "a record with a header file NAME.hea", str(hea))
    try:
        h = wfdb.rdheader(stem)
    except Exception as exc:  # wfdb raises plain Exceptions on malformed headers
        raise ParameterError("WFDB header", "a header wfdb can parse", str(hea), str(exc).splitlines()[0][:200]) from None
    if not h.n_sig:
        raise ParameterError("WFDB header", "a record with at least one signal", h.n_sig)
    if h.sig_len is None:
        raise ParameterError("WFDB header", "a header that states the number of samples", str(hea))
    # size of every data file against the header (a truncated file, or one the header misdescribes)
    files: dict[str, list[int]] = {}
    for k, f in enumerate(h.file_name):
        files.setdefault(f, []).append(k)
    for f, ks in files.items():
        fmt = str(h.fmt[ks[0]])
        if fmt not in _BYTES:
            raise ParameterError(f"WFDB format of {f}", "one of " + ", ".join(_BYTES), fmt)
        p = d / f
        if not p.is_file():
            raise ParameterError("WFDB data file", f"present beside the header ({f})", str(p))
        offset = int(h.byte_offset[ks[0]] or 0) if getattr(h, "byte_offset", None) else 0
        want = offset + int(np.ceil(h.sig_len * len(ks) * _BYTES[fmt]))
        have = p.stat().st_size
        if have != want:
            raise ParameterError(
                f"WFDB data file {f}", f"{want} bytes ({h.sig_len} samples x {len(ks)} signals, format {fmt}) as "
                "its header states", f"{have} bytes", "truncated" if have < want else "the header disagrees with the data")
    try:
        rec = wfdb.rdrecord(stem, physical=False)
    except Exception as exc:
        raise ParameterError("WFDB record", "readable by wfdb.rdrecord", str(hea), str(exc).splitlines()[0][:200]) from None
    dig = np.asarray(rec.d_signal, dtype=np.int64)
    if dig.shape != (h.sig_len, h.n_sig):
        raise ParameterError("WFDB record", f"{h.sig_len} x {h.n_sig} samples as its header states", dig.shape)
    for k in range(h.n_sig):
        want = h.checksum[k] if h.checksum is not None else None
        if want is not None and _checksum(dig[:, k]) != int(want) & 0xFFFF:
            raise ParameterError(f"checksum of signal {k} ({h.sig_name[k]})", f"{want} as the header states",
                                 _checksum(dig[:, k]), "the header disagrees with the data")
    gain = np.array([g if g else 200.0 for g in rec.adc_gain], dtype=float)  # WFDB: gain 0 means 200
    base = np.array(rec.baseline, dtype=float)
    invalid = dig == -32768 if all(str(f) == "16" for f in h.fmt) else np.zeros_like(dig, dtype=bool)
    phys = (dig - base) / gain
    phys[invalid] = np.nan
    fs = float(h.fs)
    n = h.sig_len
    names = [str(s) for s in h.sig_name]
    if len(set(names)) != len(names):
        names = [f"{s}#{k}" for k, s in enumerate(names)]
    return xr.Dataset(
        {"ehg": (("signal", "sample"), phys.T, {"units": ",".join(sorted(set(map(str, h.units))))}),
         "ehg_digital": (("signal", "sample"), dig.T)},
        coords={"signal": names, "sample_time_s": ("sample", np.arange(n) / fs),
                "signal_units": ("signal", [str(u) for u in h.units]), "signal_gain": ("signal", gain)},
        attrs={"fs": fs, "record": name, "comments": "\n".join(h.comments or [])},
    )
