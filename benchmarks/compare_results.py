"""Compare two reproductions bit for bit: ``python benchmarks/compare_results.py A B``.

``A`` and ``B`` are output folders of ``myometrium reproduce`` (each with ``data/``, ``store/`` and
``report.md``). Compared:

* every figure Dataset ``data/fig-*.nc``: each data variable and coordinate with
  ``numpy.array_equal`` (NaN equal to NaN), and the attributes; variables and attributes that
  record wall-clock time (a name containing ``wall_s``, or ``saved``/``created``) are skipped;
* every stored task result ``store/??/*.nc``, paired by the ``(label, name)`` its JSON sidecar
  records (the store key also hashes the task function's module path and argument types, so a
  result computed by a moved or retyped task still pairs with its counterpart); same checks;
* the claims of every figure (``data/fig-*.json``) and the claims table of ``report.md``.

Prints one line per difference and a summary; exit status 1 if anything differs or is missing on
one side, 0 otherwise.
"""

from __future__ import annotations

import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import xarray as xr

#: Names (of variables or attributes) that record when something ran, not what was computed; any
#: name containing "wall_s" (wall_s, figure_wall_s, task_sim_wall_s_total, ...) is one too.
WALL_CLOCK = ("saved", "created")


def _is_wall(name) -> bool:
    return str(name) in WALL_CLOCK or "wall_s" in str(name)


def _open(path: Path) -> xr.Dataset:
    with xr.open_dataset(path, engine="h5netcdf") as f:
        return f.load()


def _equal(a: np.ndarray, b: np.ndarray) -> bool:
    if a.shape != b.shape or a.dtype.kind != b.dtype.kind:
        return False
    if a.dtype.kind in "fc":
        return bool(np.array_equal(a, b, equal_nan=True))
    return bool(np.array_equal(a, b))


def _attrs_equal(x, y) -> bool:
    try:
        return _equal(np.asarray(x), np.asarray(y))
    except TypeError:
        return x == y


def compare_datasets(a: xr.Dataset, b: xr.Dataset, where: str) -> list[str]:
    """Differences between two Datasets (variables, coordinates, non-wall-clock attributes)."""
    out = []
    for kind, va, vb in (("variable", a.data_vars, b.data_vars), ("coordinate", a.coords, b.coords)):
        for k in sorted(set(va) | set(vb), key=str):
            if _is_wall(k):
                continue
            if k not in va or k not in vb:
                out.append(f"{where}: {kind} {k!s} only in {'A' if k in va else 'B'}")
            elif not _equal(va[k].values, vb[k].values):
                out.append(f"{where}: {kind} {k!s} differs")
            elif va[k].dims != vb[k].dims:
                out.append(f"{where}: {kind} {k!s} dims {va[k].dims} != {vb[k].dims}")
    for k in sorted(set(a.attrs) | set(b.attrs)):
        if _is_wall(k):
            continue
        if k not in a.attrs or k not in b.attrs:
            out.append(f"{where}: attribute {k} only in {'A' if k in a.attrs else 'B'}")
        elif not _attrs_equal(a.attrs[k], b.attrs[k]):
            out.append(f"{where}: attribute {k} differs: {a.attrs[k]!r} != {b.attrs[k]!r}")
    return out


def _store_index(root: Path) -> dict[tuple[str, str], list[Path]]:
    idx: dict[tuple[str, str], list[Path]] = defaultdict(list)
    for nc in sorted((root / "store").glob("??/*.nc")):
        meta = json.loads(nc.with_suffix(".json").read_text()) if nc.with_suffix(".json").is_file() else {}
        idx[(str(meta.get("label", "")), str(meta.get("name", nc.stem)))].append(nc)
    return idx


def _claims_rows(report: Path) -> list[str]:
    """The rows of the report's claims table (the first table after the "## Claims" heading)."""
    if not report.is_file():
        return []
    rows: list[str] = []
    inside = False
    for ln in report.read_text().splitlines():
        if ln.startswith("## "):
            if inside:
                break
            inside = ln.startswith("## Claims")
        elif inside and ln.startswith("|"):
            rows.append(ln.rstrip())
        elif inside and rows and not ln.strip():
            break
    return rows


def compare(a: Path, b: Path) -> list[str]:
    diffs: list[str] = []
    n_ds = 0
    fa = {p.name: p for p in (a / "data").glob("fig-*.nc")}
    fb = {p.name: p for p in (b / "data").glob("fig-*.nc")}
    for name in sorted(set(fa) | set(fb)):
        if name not in fa or name not in fb:
            diffs.append(f"data/{name}: only in {'A' if name in fa else 'B'}")
            continue
        diffs += compare_datasets(_open(fa[name]), _open(fb[name]), f"data/{name}")
        n_ds += 1
    for name in sorted(p.name for p in (a / "data").glob("fig-*.json")):
        pb = b / "data" / name
        if not pb.is_file():
            diffs.append(f"data/{name}: only in A")
            continue
        ca = json.loads((a / "data" / name).read_text()).get("claims")
        cb = json.loads(pb.read_text()).get("claims")
        if ca != cb:
            diffs.append(f"data/{name}: claims differ")
    ia, ib = _store_index(a), _store_index(b)
    n_store = 0
    for key in sorted(set(ia) | set(ib)):
        pa, pb_ = ia.get(key, []), ib.get(key, [])
        if len(pa) != len(pb_):
            diffs.append(f"store {key}: {len(pa)} result(s) in A, {len(pb_)} in B")
            continue
        for x, y in zip(pa, pb_):
            diffs += compare_datasets(_open(x), _open(y), f"store {key[0]} / {key[1]}")
            n_store += 1
    ra, rb = _claims_rows(a / "report.md"), _claims_rows(b / "report.md")
    if ra != rb:
        for i in range(max(len(ra), len(rb))):
            x = ra[i] if i < len(ra) else "<none>"
            y = rb[i] if i < len(rb) else "<none>"
            if x != y:
                diffs.append(f"report.md claims row {i}: A {x[:100]!r} | B {y[:100]!r}")
    print(f"compared {n_ds} figure datasets, {n_store} stored results, {len(ra)} claims table rows")
    return diffs


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__.strip().splitlines()[0], file=sys.stderr)
        return 2
    diffs = compare(Path(argv[0]), Path(argv[1]))
    for d in diffs:
        print(d)
    print("identical" if not diffs else f"{len(diffs)} difference(s)")
    return 1 if diffs else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
