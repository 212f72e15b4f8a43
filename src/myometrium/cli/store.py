"""``myometrium store``: what a result store holds, and how much of it the installed code reuses.

Reads only; see :mod:`myometrium.runtime.inventory`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from .common import emit_json

Opt = typer.Option

__all__ = ["register"]


def _hours(s: float) -> str:
    return f"{s / 3600:.2f} h" if s >= 3600 else f"{s:.0f} s"


def register(app: typer.Typer) -> None:
    @app.command("store")
    def store_cmd(
        path: Annotated[Path, typer.Argument(help="a `reproduce` output directory (its store/) or a store itself")],
        as_json: Annotated[bool, Opt("--json", help="print one JSON line")] = False,
    ) -> None:
        """Per task function: results stored, how many the installed code reuses (the rest were made
        by other code and would be computed again), their compute time and when they were made."""
        from ..errors import ParameterError
        from ..runtime.inventory import inventory, store_root

        root = store_root(path)
        if not root.is_dir() or not any(root.glob("??/*.nc")):
            raise ParameterError("PATH", "a result store with at least one result (or a directory holding store/)",
                                 str(path))
        rows = inventory(root)
        total = {k: sum(r[k] for r in rows) for k in ("results", "current", "other_code", "unknown", "task_s")}
        if as_json:
            emit_json({"store": str(root), "functions": rows, "total": total})
            return
        w = max(len(r["fn"]) for r in rows)
        typer.echo(f"{'task function':<{w}}  results  current  other code  compute    last saved")
        for r in rows:
            other = r["other_code"] + r["unknown"]
            typer.echo(f"{r['fn']:<{w}}  {r['results']:>7}  {r['current']:>7}  {other:>10}  "
                       f"{_hours(r['task_s']):>9}  {r['last_saved'] or '-'}")
        typer.echo(f"{'total':<{w}}  {total['results']:>7}  {total['current']:>7}  "
                   f"{total['other_code'] + total['unknown']:>10}  {_hours(total['task_s']):>9}")
