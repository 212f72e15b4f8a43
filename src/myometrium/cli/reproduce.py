"""``myometrium reproduce`` and ``myometrium figure``: every figure of the paper, and the report.

``reproduce`` runs the figures of :func:`myometrium.experiments.all_figures` (or those named by
``--only``, with what they depend on) in dependency order. For each figure it computes the
figure's Dataset through the result store (``DIR/store``; a rerun or a killed run resumes), writes
it to ``DIR/data/fig-ID.nc`` with a record ``DIR/data/fig-ID.json`` (profile, parameters, wall time,
task counts, claims), draws ``DIR/figures/fig-ID.png`` and ``.pdf``, and finally writes
``DIR/report.md`` and ``DIR/report.html``. A figure that fails is recorded as failed in the report
and the others go on; the exit status is then 1.

``figure ID`` does the same for one figure; ``figure ID --from DIR`` redraws it from
``DIR/data/fig-ID.nc`` without computing anything.
"""

from __future__ import annotations

import json
import os
import time
import traceback
from collections.abc import Iterable, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Annotated, Any

import typer

from ..errors import MyometriumError, ParameterError

Opt = typer.Option

__all__ = [
    "figure_paths",
    "plan_figures",
    "redraw_figure",
    "register",
    "reproduce",
    "run_figure",
    "save_figure_files",
]


def _registry() -> dict:
    from .. import experiments

    return experiments.all_figures()  # looked up at call time (tests swap the registry)


def figure_paths(out: Path, fig_id: str) -> dict[str, Path]:
    """Where a figure's files live under the output directory ``out``."""
    out = Path(out)
    return {
        "data": out / "data" / f"fig-{fig_id}.nc",
        "record": out / "data" / f"fig-{fig_id}.json",
        "png": out / "figures" / f"fig-{fig_id}.png",
        "pdf": out / "figures" / f"fig-{fig_id}.pdf",
    }


def _unknown(option: str, bad: Sequence[str], figs: dict) -> ParameterError:
    allowed = ", ".join(figs) if figs else "(none: no experiment module is installed)"
    return ParameterError(option, f"figure ids among: {allowed}", ",".join(bad))


def plan_figures(figs: dict, only: Iterable[str] | None = None) -> list[str]:
    """Figure ids to run, each after the figures it depends on.

    ``only`` selects figures (their dependencies are added); the order otherwise follows the
    registry. Unknown ids raise :class:`ParameterError` listing the allowed ones.
    """
    wanted = list(figs) if only is None else [s for s in (x.strip() for x in only) if s]
    bad = [f for f in wanted if f not in figs]
    if bad:
        raise _unknown("--only" if only is not None else "figure", bad, figs)
    order: list[str] = []
    state: dict[str, int] = {}  # 1 = visiting, 2 = done

    def visit(fid: str, chain: tuple[str, ...]) -> None:
        if state.get(fid) == 2:
            return
        if state.get(fid) == 1:
            raise MyometriumError(f"figure dependencies form a cycle: {' -> '.join(chain + (fid,))}")
        if fid not in figs:
            raise MyometriumError(
                f"figure {chain[-1]} depends on {fid!r}, which no experiment module provides"
            )
        state[fid] = 1
        for d in figs[fid].depends:
            visit(d, chain + (fid,))
        state[fid] = 2
        order.append(fid)

    for fid in [f for f in figs if f in set(wanted)]:
        visit(fid, ())
    return order


def save_figure_files(fig, figures_dir: Path, fig_id: str) -> tuple[Path, Path]:
    """Write a matplotlib Figure as ``fig-ID.png`` (300 dpi) and ``fig-ID.pdf``, atomically, and
    close it."""
    import logging

    import matplotlib.pyplot as plt

    logging.getLogger("fontTools").setLevel(logging.ERROR)  # font-subsetting chatter of the PDF backend
    try:
        from ..plotting.common import style
    except ImportError:  # pragma: no cover - plotting layer absent
        import contextlib

        style = contextlib.nullcontext
    figures_dir = Path(figures_dir)
    figures_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    try:
        with style():
            for ext in ("png", "pdf"):
                p = figures_dir / f"fig-{fig_id}.{ext}"
                tmp = figures_dir / f".fig-{fig_id}.{ext}.tmp-{os.getpid()}"
                try:
                    fig.savefig(tmp, format=ext, dpi=300 if ext == "png" else None)
                    os.replace(tmp, p)
                finally:
                    if tmp.exists():
                        tmp.unlink()
                paths.append(p)
    finally:
        plt.close(fig)
    return paths[0], paths[1]


def _parameters(ds) -> dict[str, Any]:
    """The figure Dataset's attributes as JSON values (the report shows them)."""
    from ..runtime.store import canonical

    out = {}
    for k, v in ds.attrs.items():
        if isinstance(v, str) and v[:1] in "[{":
            try:
                v = json.loads(v)
            except json.JSONDecodeError:
                pass
        try:
            out[str(k)] = canonical(v.tolist() if hasattr(v, "tolist") else v)
        except TypeError:
            out[str(k)] = str(v)
    return out


def _write_record(path: Path, rec: dict) -> None:
    from ..runtime.store import _write_json_atomic

    path.parent.mkdir(parents=True, exist_ok=True)
    _write_json_atomic(rec, path)


def _claims(spec, ds, rec: dict) -> None:
    from ..report import normalise_claims

    rec.pop("claims_error", None)
    rec["claims"] = []
    if spec.claims is None:
        return
    try:
        rec["claims"] = normalise_claims(spec.claims(ds))
    except Exception as exc:  # noqa: BLE001 - a claim that cannot be evaluated is reported
        rec["claims_error"] = f"{type(exc).__name__}: {exc}"


def _draw(spec, ds, out: Path, rec: dict) -> None:
    paths = figure_paths(out, spec.id)
    fig = spec.plot(ds)
    png, pdf = save_figure_files(fig, paths["png"].parent, spec.id)
    rec["figure_png"] = str(png.relative_to(out))
    rec["figure_pdf"] = str(pdf.relative_to(out))


def run_figure(spec, profile, ctx) -> dict[str, Any]:
    """Compute, store, draw and evaluate one figure; returns its record (also written to disk).

    Exceptions of ``compute``, ``plot`` or ``claims`` are caught and recorded (``status`` is then
    ``"compute failed"`` or ``"plot failed"``), so that a reproduction goes on past one failure.
    """
    import xarray as xr

    from .._provenance import machine_description, source_commit
    from ..runtime import get_logger
    from ..runtime.store import write_netcdf

    out = Path(ctx.out)
    log = get_logger(out)
    paths = figure_paths(out, spec.id)
    stats = ctx.extra.setdefault("task_stats", {"computed": 0, "cached": 0, "task_wall_s": 0.0})
    before = dict(stats)
    rec: dict[str, Any] = {
        "id": spec.id,
        "title": spec.title,
        "profile": profile.name,
        "depends": list(spec.depends),
        "executor": "dask" if (ctx.scheduler or ctx.dask_local)
        else ("serial" if ctx.executor == "local" and ctx.workers <= 1 else ctx.executor),
        "workers": ctx.dask_local or ctx.workers,
        "version": _version(),
        "commit": source_commit(),
        "machine": machine_description(),
        "started": _now(),
    }
    log.info("figure %s (%s): compute, profile %s", spec.id, spec.title, profile.name)
    t0 = time.perf_counter()
    try:
        ds = spec.compute(profile, ctx)
        if not isinstance(ds, xr.Dataset):
            raise TypeError(f"compute of figure {spec.id} returned {type(ds).__name__}, not a Dataset")
    except Exception as exc:  # noqa: BLE001
        rec.update(status="compute failed", error=f"{type(exc).__name__}: {exc}",
                   wall_s=time.perf_counter() - t0, finished=_now())
        rec["tasks"] = _task_counts(stats, before)
        log.error("figure %s: compute failed\n%s", spec.id, traceback.format_exc())
        _write_record(paths["record"], rec)
        return rec
    rec["wall_s"] = time.perf_counter() - t0
    rec["tasks"] = _task_counts(stats, before)
    rec["finished"] = _now()
    rec["sizes"] = {str(k): int(v) for k, v in ds.sizes.items()}
    rec["parameters"] = _parameters(ds)
    ds = ds.assign_attrs(figure=spec.id, profile=profile.name, figure_wall_s=rec["wall_s"])
    write_netcdf(ds, paths["data"])
    rec["data"] = str(paths["data"].relative_to(out))
    _claims(spec, ds, rec)
    try:
        _draw(spec, ds, out, rec)
        rec["status"] = "ok"
    except Exception as exc:  # noqa: BLE001
        rec.update(status="plot failed", error=f"{type(exc).__name__}: {exc}")
        log.error("figure %s: plot failed\n%s", spec.id, traceback.format_exc())
    log.info("figure %s: %s in %.1f s (%d tasks computed, %d from store)", spec.id, rec["status"],
             rec["wall_s"], rec["tasks"]["computed"], rec["tasks"]["cached"])
    _write_record(paths["record"], rec)
    return rec


def _task_counts(stats: dict, before: dict) -> dict[str, Any]:
    """Tasks computed and read from the store during one figure; ``stale`` (when any): stored
    results made by other code, computed again (counted among ``computed``); ``task_s``: the
    compute time of those tasks, in worker seconds, whichever run made them."""
    out: dict[str, Any] = {k: stats.get(k, 0) - before.get(k, 0) for k in ("computed", "cached")}
    # CPU time of the figure's tasks: computed now plus read from the store (its sidecars' wall_s)
    out["task_s"] = round(sum(stats.get(k, 0.0) - before.get(k, 0.0) for k in ("task_wall_s", "stored_wall_s")), 3)
    stale = stats.get("stale", 0) - before.get("stale", 0)
    if stale:
        out["stale"] = stale
    return out


def redraw_figure(spec, src: Path, out: Path) -> dict[str, Any]:
    """Draw a figure from ``src/data/fig-ID.nc`` into ``out/figures`` without computing.

    The claims are evaluated again on the stored Dataset; the record (wall time, parameters) is
    carried over from ``src``. Raises :class:`ParameterError` if the stored Dataset is missing.
    """
    from ..runtime import get_logger
    from ..runtime.store import read_netcdf, write_netcdf

    src, out = Path(src), Path(out)
    sp, op = figure_paths(src, spec.id), figure_paths(out, spec.id)
    if not sp["data"].is_file():
        raise ParameterError(
            "--from", f"a directory holding data/fig-{spec.id}.nc", str(src),
            hint=f"run `myometrium figure {spec.id} --out {src}` or `myometrium reproduce --out {src}` first",
        )
    ds = read_netcdf(sp["data"])
    rec = json.loads(sp["record"].read_text()) if sp["record"].is_file() else {
        "id": spec.id, "title": spec.title, "profile": ds.attrs.get("profile", "?"),
        "wall_s": ds.attrs.get("figure_wall_s"), "status": "ok",
        "sizes": {str(k): int(v) for k, v in ds.sizes.items()}, "parameters": _parameters(ds),
    }
    if out.resolve() != src.resolve():
        write_netcdf(ds, op["data"])
    rec["data"] = str(op["data"].relative_to(out))
    rec["redrawn"] = _now()
    get_logger(out).info("figure %s: redraw from %s", spec.id, sp["data"])
    _claims(spec, ds, rec)
    _draw(spec, ds, out, rec)
    if rec.get("status") == "plot failed":
        rec["status"] = "ok"
        rec.pop("error", None)
    _write_record(op["record"], rec)
    return rec


def reproduce(
    figure_ids: Sequence[str] | None,
    profile,
    ctx,
    *,
    echo=None,
) -> list[dict[str, Any]]:
    """Run the figures ``figure_ids`` (all if None) and their dependencies; write the report.

    Returns the records of the figures run, in the order run.
    """
    from ..report import write_report
    from ..runtime import get_logger, shutdown

    figs = _registry()
    order = plan_figures(figs, figure_ids)
    out = Path(ctx.out)
    out.mkdir(parents=True, exist_ok=True)
    log = get_logger(out)
    log.info("reproduce: profile %s, figures %s, executor %s, workers %s, scheduler %s, dask-local %s",
             profile.name, ",".join(order), ctx.executor, ctx.workers, ctx.scheduler, ctx.dask_local)
    recs = []
    try:
        for i, fid in enumerate(order, 1):
            if echo:
                echo(f"[{i}/{len(order)}] fig {fid}: {figs[fid].title}")
            rec = run_figure(figs[fid], profile, ctx)
            recs.append(rec)
            if echo:
                extra = f" ({rec['error']})" if rec["status"] != "ok" else ""
                stale = rec["tasks"].get("stale", 0)
                echo(f"[{i}/{len(order)}] fig {fid}: {rec['status']} in {rec.get('wall_s', 0):.1f} s"
                     f", {rec['tasks']['computed']} tasks computed"
                     + (f" ({stale} of them stale: stored results made by other code)" if stale else "")
                     + f", {rec['tasks']['cached']} from store{extra}")
    finally:
        shutdown(ctx)
        write_report(out)
    log.info("reproduce: done, report in %s", out / "report.md")
    return recs


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def _version() -> str:
    from .. import __version__

    return __version__


def _context(out: Path, profile: str, workers: int | None, scheduler: str | None,
             dask_local: int | None, progress: bool, device: str = "auto"):
    import matplotlib

    matplotlib.use("Agg")  # figures only go to files

    from ..experiments.base import Profile, RunContext

    prof = Profile(profile)
    if workers is not None and workers < 1:
        raise ParameterError("--workers", "an integer >= 1", workers)
    if dask_local is not None and dask_local < 1:
        raise ParameterError("--dask-local", "an integer >= 1", dask_local)
    if scheduler and dask_local:
        raise ParameterError("--scheduler/--dask-local", "at most one of the two", "both")
    w = workers if workers is not None else (os.cpu_count() or 1)
    executor = "dask" if (scheduler or dask_local) else "local"
    if device not in ("auto", "cpu", "cuda"):
        raise ParameterError("--device", "one of auto, cpu, cuda", device)
    if device == "cuda":
        from ..backends import cuda_unavailable

        why = cuda_unavailable()
        if why is not None:
            raise ParameterError("--device", f"'cuda' only where it can run: {why}", device)
    ctx = RunContext(out=Path(out), workers=w, executor=executor, scheduler=scheduler,
                     dask_local=dask_local, progress=progress,
                     extra={} if device == "auto" else {"device": device})
    return prof, ctx


def register(app: typer.Typer) -> None:
    @app.command("reproduce")
    def reproduce_cmd(
        profile: Annotated[str, Opt("--profile", help="scale: tiny (seconds), quick (< 15 min on 2 cores), paper")] = "quick",
        only: Annotated[str | None, Opt("--only", help="comma-separated figure ids, e.g. 2a,2c,A3 (their dependencies run too)")] = None,
        out: Annotated[Path, Opt("--out", help="output directory: store/, data/, figures/, report.md, report.html, myometrium.log")] = Path("myometrium-results"),
        workers: Annotated[int | None, Opt("--workers", help="local worker processes (default: all CPUs; 1 runs in this process)")] = None,
        scheduler: Annotated[str | None, Opt("--scheduler", help="address of an existing Dask scheduler, e.g. tcp://host:8786")] = None,
        dask_local: Annotated[int | None, Opt("--dask-local", help="start a local Dask cluster with N worker processes")] = None,
        progress: Annotated[bool, Opt("--progress/--no-progress", help="progress bars on stderr")] = True,
        as_json: Annotated[bool, Opt("--json", help="print one JSON summary line")] = False,
        device: Annotated[str, Opt("--device", help="auto, cpu, or cuda: the EWS ensembles run one batch per (n_c, class) on the GPU")] = "auto",
    ) -> int:
        """Compute every figure of the paper, draw it (PNG + PDF) and write the claims report."""
        prof, ctx = _context(out, profile, workers, scheduler, dask_local, progress and not as_json,
                             device)
        figure_ids = None if only is None else only.split(",")
        plan_figures(_registry(), figure_ids)  # refuse unknown ids before any work
        echo = None if as_json else (lambda m: typer.echo(m, err=True))
        t0 = time.perf_counter()
        recs = reproduce(figure_ids, prof, ctx, echo=echo)
        wall = time.perf_counter() - t0
        summary = _summary(recs, Path(out), wall, prof.name)
        if as_json:
            from .common import emit_json

            emit_json(summary)
        else:
            for k in ("figures", "failed", "claims", "wall_s", "report"):
                typer.echo(f"{k}: {summary[k]}")
        return 0 if not summary["failed"] else 1

    @app.command("compare-scales")
    def compare_scales_cmd(
        a: Annotated[Path, typer.Argument(help="output directory of the first reproduction (e.g. the quick one)")],
        b: Annotated[Path, typer.Argument(help="output directory of the second (e.g. the paper-scale one)")],
        out: Annotated[Path, Opt("--out", help="Markdown file to write")],
        notes: Annotated[Path | None, Opt("--notes", help="Markdown lines '- **FIG** | CLAIM | why' for the verdicts that change")] = None,
        names: Annotated[str, Opt("--names", help="the two scales' names, comma-separated")] = "quick,paper",
    ) -> None:
        """The claims of two reproductions side by side, with a note for each verdict that changes."""
        from ..report import _write_text_atomic, compare_scales, load_notes, load_records

        recs = []
        for d in (a, b):
            r = load_records(d)
            if not r:
                raise ParameterError("A, B", "output directories of `reproduce` (with data/fig-*.json)", str(d))
            recs.append(r)
        nm = tuple(x.strip() for x in names.split(","))
        if len(nm) != 2 or not all(nm):
            raise ParameterError("--names", "two comma-separated names", names)
        text = compare_scales(recs[0], recs[1], load_notes(notes), names=nm)
        out.parent.mkdir(parents=True, exist_ok=True)
        _write_text_atomic(out, text)
        typer.echo(str(out))

    @app.command("figure")
    def figure_cmd(
        fig_id: Annotated[str, typer.Argument(help="figure id, e.g. 2a, 3c, A5")],
        out: Annotated[Path | None, Opt("--out", help="output directory (default: the --from directory)")] = None,
        from_: Annotated[Path | None, Opt("--from", help="redraw from DIR/data/fig-ID.nc without recomputing")] = None,
        profile: Annotated[str, Opt("--profile", help="scale when computing: tiny, quick, paper")] = "quick",
        workers: Annotated[int | None, Opt("--workers", help="local worker processes (default: all CPUs)")] = None,
        scheduler: Annotated[str | None, Opt("--scheduler", help="address of an existing Dask scheduler")] = None,
        dask_local: Annotated[int | None, Opt("--dask-local", help="start a local Dask cluster with N workers")] = None,
        progress: Annotated[bool, Opt("--progress/--no-progress", help="progress bars on stderr")] = True,
        as_json: Annotated[bool, Opt("--json", help="print one JSON line")] = False,
        device: Annotated[str, Opt("--device", help="auto, cpu, or cuda: the EWS ensembles run one batch per (n_c, class) on the GPU")] = "auto",
    ) -> int:
        """Compute (through the result store) and draw one figure, or redraw it with --from."""
        from ..report import write_report

        if out is None and from_ is None:
            raise ParameterError("--out", "given (or --from DIR to redraw in place)", None)
        out_dir = Path(out if out is not None else from_)
        prof, ctx = _context(out_dir, profile, workers, scheduler, dask_local, progress and not as_json,
                             device)
        figs = _registry()
        if fig_id not in figs:
            raise _unknown("figure", [fig_id], figs)
        if from_ is not None:
            rec = redraw_figure(figs[fig_id], Path(from_), out_dir)
            write_report(out_dir)
        else:
            recs = reproduce([fig_id], prof, ctx, echo=None if as_json else (lambda m: typer.echo(m, err=True)))
            rec = recs[-1]
        res = {k: rec.get(k) for k in ("id", "status", "profile", "wall_s", "figure_png", "figure_pdf", "data", "error")}
        res["claims"] = rec.get("claims", [])
        if as_json:
            from .common import emit_json

            emit_json(res)
        else:
            for k, v in res.items():
                if v is not None and k != "claims":
                    typer.echo(f"{k}: {v}")
            for c in res["claims"]:
                q = f" ({c['qualifier']})" if c.get("qualifier") else ""
                typer.echo(f"claim: {c['claim']} | {c['measured']} | {c['verdict']}{q}")
        return 0 if rec.get("status") == "ok" else 1


def _summary(recs: list[dict], out: Path, wall: float, profile: str) -> dict[str, Any]:
    from ..report import VERDICTS

    counts = {v: 0 for v in VERDICTS}
    for r in recs:
        for c in r.get("claims", []):
            if c["verdict"] in counts:
                counts[c["verdict"]] += 1
    return {
        "profile": profile,
        "figures": [r["id"] for r in recs],
        "failed": [r["id"] for r in recs if r.get("status") != "ok"],
        "claims": counts,
        "wall_s": round(wall, 2),
        "report": str(out / "report.md"),
        "per_figure_s": {r["id"]: r.get("wall_s") for r in recs},
    }

