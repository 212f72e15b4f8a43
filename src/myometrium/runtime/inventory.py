"""What a result store holds: per task function, how many results, how many the installed code can
reuse, and what they cost to compute.

A long reproduction is resumed many times, often on other machines and with other code; before
resuming, a user wants to know how much of the store is still good. A stored result is *current*
when the code part of its key equals :func:`~myometrium.runtime.codehash.code_hash` of its task
function as installed now (the test :meth:`~myometrium.runtime.store.ResultStore.load` applies
when the result is asked for), *other code* when it does not, and *unknown* when the function can
no longer be imported by the name the sidecar records. The compute times are the sidecars'
``wall_s``: the worker seconds of the run that made each result.

This module only reads the store; no task imports it, so it is outside every task's code hash.
"""

from __future__ import annotations

import importlib
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .codehash import code_hash
from .executors import CODE_DIGITS
from .store import split_key

__all__ = ["inventory", "store_root"]


def store_root(path: str | Path) -> Path:
    """The store of ``path``: ``path/store`` when ``path`` is the output directory of
    ``reproduce``, else ``path`` itself."""
    p = Path(path)
    return p / "store" if (p / "store").is_dir() else p


def _function(name: str) -> Callable | None:
    """The function ``module.qualname`` as installed now, or None if it cannot be imported."""
    mod, _, qual = name.rpartition(".")
    while mod:
        try:
            obj: Any = importlib.import_module(mod)
        except ImportError:
            qual = f"{mod.rpartition('.')[2]}.{qual}"
            mod = mod.rpartition(".")[0]
            continue
        try:
            for part in qual.split("."):
                obj = getattr(obj, part)
        except AttributeError:
            return None
        return obj if callable(obj) else None
    return None


def inventory(root: str | Path) -> list[dict[str, Any]]:
    """One row per task function found in the store at ``root`` (see :func:`store_root`), sorted
    by name: ``fn``, ``results``, ``current``, ``other_code``, ``unknown``, ``task_s`` (sum of the
    sidecars' compute times), ``first_saved`` and ``last_saved`` (ISO times), ``hosts``.

    A result without a readable sidecar is counted under the function name ``?``."""
    root = store_root(root)
    rows: dict[str, dict[str, Any]] = {}
    current: dict[str, str | None] = {}
    for nc in sorted(root.glob("??/*.nc")):
        try:
            meta = json.loads(nc.with_suffix(".json").read_text())
        except (OSError, ValueError):
            meta = {}
        fn = str(meta.get("fn") or "?")
        r = rows.setdefault(fn, {"fn": fn, "results": 0, "current": 0, "other_code": 0, "unknown": 0,
                                 "task_s": 0.0, "first_saved": None, "last_saved": None, "hosts": []})
        r["results"] += 1
        r["task_s"] += float(meta.get("wall_s") or 0.0)
        saved = meta.get("saved")
        if saved:
            r["first_saved"] = min(filter(None, (r["first_saved"], saved)))
            r["last_saved"] = max(filter(None, (r["last_saved"], saved)))
        host = meta.get("host")
        if host and host not in r["hosts"]:
            r["hosts"].append(host)
        if fn not in current:
            f = _function(fn) if fn != "?" else None
            current[fn] = code_hash(f)[:CODE_DIGITS] if f is not None else None
        code = split_key(nc.stem)[1]
        if current[fn] is None:
            r["unknown"] += 1
        elif code == current[fn]:
            r["current"] += 1
        else:
            r["other_code"] += 1
    for r in rows.values():
        r["task_s"] = round(r["task_s"], 3)
    return [rows[k] for k in sorted(rows)]
