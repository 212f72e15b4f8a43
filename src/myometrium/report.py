"""The reproduction report: every figure, how it was computed, and each paper claim beside the
value measured here.

:func:`write_report` reads the per-figure records that ``myometrium reproduce`` (and
``myometrium figure``) leave in ``DIR/data/fig-ID.json`` and writes ``DIR/report.md`` and
``DIR/report.html``. Claims come from each :class:`~myometrium.experiments.base.FigureSpec`'s
``claims(ds)``; a claim that does not hold at the scale run is listed as such: the verdict is the
experiment's, never edited here.

References
----------
Ferro, Somazzi & Sornette, *Pregnancy as a dynamical paradox*: Figs. 2, 3, 5 and A1-A8.
"""

from __future__ import annotations

import html
import json
import os
import platform
import re
import uuid
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from . import __version__

__all__ = [
    "VERDICTS",
    "compare_scales",
    "figure_sort_key",
    "load_notes",
    "load_records",
    "normalise_claims",
    "render_html",
    "render_markdown",
    "write_report",
]

#: the three verdicts a claim can get
VERDICTS = ("holds", "does not hold", "not measurable at this scale")

_VERDICT_COLOURS = {"holds": "#1b7837", "does not hold": "#b2182b", "not measurable at this scale": "#777777"}


def figure_sort_key(fig_id: str) -> tuple:
    """Paper order: main-text figures (2a, 3b, 5d, ...) before appendix ones (A1, A2, ...)."""
    parts = re.split(r"(\d+)", fig_id)
    appendix = bool(re.match(r"^[A-Za-z]", fig_id))
    return (appendix, [int(p) if p.isdigit() else p.lower() for p in parts])


def _canonical_verdict(v: str) -> tuple[str | None, str]:
    """(canonical verdict, qualifier) of a verdict string: ``"holds mostly (75%)"`` gives
    ``("holds", "mostly (75%)")``; no match gives ``(None, v)``."""
    vl = " ".join(v.lower().split())
    for canon in ("not measurable at this scale", "not measurable", "does not hold", "holds"):
        if re.match(re.escape(canon) + r"(?![a-z])", vl):
            qual = v.strip()[len(canon):].strip(" :;,-")
            if qual.startswith("(") and qual.endswith(")"):
                qual = qual[1:-1].strip()
            full = "not measurable at this scale" if canon == "not measurable" else canon
            return full, qual
    return None, v


def normalise_claims(rows: Any) -> list[dict[str, str]]:
    """Claim rows as ``{"claim", "measured", "verdict", "qualifier"}`` strings.

    ``verdict`` is one of :data:`VERDICTS`, matched case-insensitively at the start of the
    experiment's verdict; what follows it (``"holds mostly (75% of steps)"``) is kept as
    ``qualifier`` and shown beside the verdict. A verdict that starts with none of the three is
    kept verbatim and marked ``(unrecognised verdict)``, so the report never hides it.
    """
    out = []
    for r in rows or []:
        if not isinstance(r, dict):
            out.append({"claim": str(r), "measured": "", "verdict": "not measurable at this scale",
                        "qualifier": "malformed claim row"})
            continue
        v = str(r.get("verdict", "")).strip()
        verdict, qual = _canonical_verdict(v)
        if verdict is None:
            verdict, qual = (f"{v} (unrecognised verdict)", "") if v else ("not measurable at this scale", "no verdict given")
        out.append({"claim": str(r.get("claim", "")), "measured": str(r.get("measured", "")),
                    "verdict": verdict, "qualifier": qual})
    return out


def _verdict_text(row: dict) -> str:
    q = row.get("qualifier")
    return f"{row['verdict']} ({q})" if q else row["verdict"]


def load_records(out_dir: str | Path) -> list[dict[str, Any]]:
    """The figure records in ``out_dir/data``, in paper order."""
    recs = []
    for p in sorted((Path(out_dir) / "data").glob("fig-*.json")):
        try:
            recs.append(json.loads(p.read_text()))
        except (OSError, json.JSONDecodeError):
            continue
    recs.sort(key=lambda r: figure_sort_key(str(r.get("id", ""))))
    return recs


def _verdict_counts(recs: Sequence[dict]) -> dict[str, int]:
    c = {v: 0 for v in VERDICTS}
    c["other"] = 0
    for r in recs:
        for row in r.get("claims", []):
            v = row.get("verdict", "")
            c[v if v in VERDICTS else "other"] += 1
    return c


def _fmt_s(s: Any) -> str:
    if s is None:
        return "-"
    s = float(s)
    if s < 60:
        return f"{s:.1f} s"
    if s < 3600:
        return f"{s / 60:.1f} min ({s:.0f} s)"
    return f"{s / 3600:.2f} h ({s:.0f} s)"


def _short(v: Any, n: int = 240) -> str:
    t = v if isinstance(v, str) else json.dumps(v, default=str)
    t = " ".join(t.split())
    return t if len(t) <= n else t[: n - 1] + "…"


def _md_cell(t: Any) -> str:
    return str(t).replace("|", "\\|").replace("\n", " ")


def _header(recs: Sequence[dict]) -> dict[str, str]:
    profiles = sorted({str(r.get("profile", "?")) for r in recs})
    total = sum(float(r.get("wall_s") or 0.0) for r in recs)
    task_s = [float((r.get("tasks") or {})["task_s"]) for r in recs if "task_s" in (r.get("tasks") or {})]
    n_ok = sum(1 for r in recs if r.get("status") == "ok")
    return {
        "generated": datetime.now(UTC).isoformat(timespec="seconds"),
        "version": __version__,
        "profiles": ", ".join(profiles) or "-",
        "figures": f"{len(recs)} ({n_ok} ok, {len(recs) - n_ok} failed)",
        "wall": _fmt_s(total),
        "task": _fmt_s(sum(task_s)) if task_s else "not recorded",
        "commit": ", ".join(sorted({str(r["commit"]) for r in recs if r.get("commit")})) or "not recorded",
        "machine": ", ".join(sorted({str(r["machine"]) for r in recs if r.get("machine")}))
        or f"{platform.platform()}, {os.cpu_count()} CPUs, Python {platform.python_version()}",
    }


def render_markdown(recs: Sequence[dict]) -> str:
    """The Markdown report of ``recs`` (image paths relative to the output directory)."""
    h = _header(recs)
    c = _verdict_counts(recs)
    L = [
        f"# Reproduction report — myometrium {h['version']}",
        "",
        "Ferro, Somazzi & Sornette, *Pregnancy as a dynamical paradox: robustness, control and birth onset*.",
        "",
        f"- Generated: {h['generated']}",
        f"- Profile(s): {h['profiles']}",
        f"- Figures: {h['figures']}",
        f"- Compute wall time (sum over figures): {h['wall']}",
        f"- Task compute time (worker seconds of the figures' tasks, whichever run made them; "
        f"a task shared by figures counts in each): {h['task']}",
        f"- Code: commit {h['commit']}",
        f"- Machine: {h['machine']}",
        f"- Claims: {c['holds']} hold, {c['does not hold']} do not hold, "
        f"{c['not measurable at this scale']} not measurable at this scale"
        + (f", {c['other']} with an unrecognised verdict" if c["other"] else ""),
        "",
        "## Claims of the paper and what was measured here",
        "",
    ]
    rows = [(r["id"], row) for r in recs for row in r.get("claims", [])]
    if rows:
        L += ["| Fig. | Claim | Measured here | Verdict |", "| --- | --- | --- | --- |"]
        for fid, row in rows:
            L.append(f"| {_md_cell(fid)} | {_md_cell(row['claim'])} | {_md_cell(row['measured'])} | "
                     f"**{_md_cell(_verdict_text(row))}** |")
    else:
        L.append("No figure reported claims.")
    L += ["", "## Figures", ""]
    for r in recs:
        L += [f"### Fig. {r['id']} — {r.get('title', '')}", ""]
        if r.get("figure_png"):
            L += [f"![Fig. {r['id']}]({r['figure_png']})", ""]
            if r.get("figure_pdf"):
                L += [f"[PDF]({r['figure_pdf']}) · data: `{r.get('data', '')}`", ""]
        if r.get("status") != "ok":
            L += [f"**Failed** ({r.get('status')}): `{_md_cell(_short(r.get('error', ''), 600))}`", ""]
        t = r.get("tasks") or {}
        L += [
            f"- Profile: `{r.get('profile', '?')}`",
            f"- Wall time: {_fmt_s(r.get('wall_s'))}"
            + (f" (tasks: {t.get('computed', 0)} computed, {t.get('cached', 0)} read from the store)" if t else ""),
            *([f"- Task compute time: {_fmt_s(t['task_s'])} (worker seconds, whichever run made them)"]
              if "task_s" in t else []),
            f"- Computed: {r.get('finished', '-')} with executor `{r.get('executor', '-')}`"
            + (f", {r['workers']} workers" if r.get("workers") else ""),
        ]
        if r.get("sizes"):
            L.append("- Scale: " + ", ".join(f"{k}={v}" for k, v in r["sizes"].items()))
        params = r.get("parameters") or {}
        if params:
            L += ["- Parameters:", ""]
            L += ["  | name | value |", "  | --- | --- |"]
            for k, v in params.items():
                L.append(f"  | {_md_cell(k)} | {_md_cell(_short(v))} |")
        if r.get("claims"):
            L += ["", "  | Claim | Measured | Verdict |", "  | --- | --- | --- |"]
            for row in r["claims"]:
                L.append(f"  | {_md_cell(row['claim'])} | {_md_cell(row['measured'])} | {_md_cell(_verdict_text(row))} |")
        if r.get("claims_error"):
            L.append(f"- Claims could not be evaluated: `{_md_cell(_short(r['claims_error'], 400))}`")
        L.append("")
    return "\n".join(L) + "\n"


def load_notes(path: str | Path | None) -> dict[tuple[str, str], str]:
    """Why a claim's verdict differs between two scales, one note per claim, read from a Markdown
    file of lines ``- **FIG** | CLAIM | NOTE`` (the format :func:`compare_scales` asks for)."""
    if path is None:
        return {}
    from .errors import ParameterError

    p = Path(path)
    if not p.is_file():
        raise ParameterError("--notes", "an existing Markdown file", str(p))
    notes = {}
    for line in p.read_text().splitlines():
        t = line.strip()
        if not t.startswith("- **"):
            continue
        parts = [x.strip() for x in t[2:].split(" | ", 2)]
        if len(parts) == 3:
            notes[(parts[0].strip("*"), parts[1])] = parts[2]
    return notes


def compare_scales(a: Sequence[dict], b: Sequence[dict], notes: dict[tuple[str, str], str] | None = None,
                   names: tuple[str, str] = ("quick", "paper")) -> str:
    """The claims of two reproductions side by side (Markdown): for each claim its measured value and
    verdict at scale ``a`` and at scale ``b``; where the verdicts differ, the note that says why
    (``notes``, keyed by (figure id, claim); "no note" when missing), and the wall time per figure.

    Claims are matched by (figure id, claim text); a claim present at one scale only is listed with
    "-" for the other."""
    notes = notes or {}

    def rows(recs):
        out = {}
        for r in recs:
            for row in r.get("claims", []):
                out[(str(r["id"]), row["claim"])] = row
        return out

    ra, rb = rows(a), rows(b)
    keys = sorted(set(ra) | set(rb), key=lambda k: (figure_sort_key(k[0]), list(ra).index(k) if k in ra else 10**6))
    ha, hb = _header(a), _header(b)
    n_changed = 0
    L = [
        f"# Claims at two scales: {names[0]} and {names[1]}",
        "",
        f"- {names[0]}: commit {ha['commit']}; {ha['figures']} figures; compute {ha['wall']}; {ha['machine']}",
        f"- {names[1]}: commit {hb['commit']}; {hb['figures']} figures; compute {hb['wall']}; {hb['machine']}",
        "",
        f"| Fig. | Claim | {names[0]}: measured | {names[0]} | {names[1]}: measured | {names[1]} | Why the verdict changes |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for k in keys:
        x, y = ra.get(k), rb.get(k)
        va = _canonical_verdict(x["verdict"])[0] if x else None
        vb = _canonical_verdict(y["verdict"])[0] if y else None
        why = ""
        if x and y and va != vb:
            n_changed += 1
            why = notes.get(k, "no note")
        elif k in notes:
            why = notes[k]
        L.append("| " + " | ".join(_md_cell(t) for t in (
            k[0], k[1], x["measured"] if x else "-", _verdict_text(x) if x else "-",
            y["measured"] if y else "-", _verdict_text(y) if y else "-", why)) + " |")
    L += ["", f"{n_changed} of {len(keys)} claims change verdict between the scales.", "",
          "## Wall time per figure", "",
          "Wall time of the run that wrote the report, and the compute time of the figure's tasks in "
          "worker seconds, whichever run made them (a run resumed from its store has a short wall "
          "time and the whole task time).", "",
          f"| Fig. | {names[0]} wall | {names[0]} tasks | {names[1]} wall | {names[1]} tasks |",
          "| --- | --- | --- | --- | --- |"]
    wa = {str(r["id"]): r for r in a}
    wb = {str(r["id"]): r for r in b}

    def cells(r):
        if r is None:
            return _fmt_s(None), _fmt_s(None)
        return _fmt_s(r.get("wall_s")), _fmt_s((r.get("tasks") or {}).get("task_s"))

    for fid in sorted(set(wa) | set(wb), key=figure_sort_key):
        L.append("| " + " | ".join((fid, *cells(wa.get(fid)), *cells(wb.get(fid)))) + " |")
    return "\n".join(L) + "\n"


_STYLE = (
    "<style>body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;"
    "line-height:1.4}table{border-collapse:collapse;margin:.6em 0}td,th{border:1px solid #ccc;"
    "padding:.25em .5em;vertical-align:top;text-align:left}th{background:#f3f3f3}"
    "img{max-width:100%;border:1px solid #eee}.verdict{font-weight:bold}.failed{color:#b2182b}"
    "code{font-size:90%}</style></head><body>"
)
_CITATION_HTML = (
    "<p>Ferro, Somazzi &amp; Sornette, <em>Pregnancy as a dynamical paradox: robustness, control "
    "and birth onset</em>.</p>"
)


def _verdict_html(row: dict) -> str:
    col = _VERDICT_COLOURS.get(row["verdict"], "#b35806")
    return f'<span class="verdict" style="color:{col}">{html.escape(_verdict_text(row))}</span>'


def render_html(recs: Sequence[dict]) -> str:
    """A self-contained HTML page of the same content as :func:`render_markdown`."""
    e = html.escape
    h = _header(recs)
    c = _verdict_counts(recs)
    P = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>myometrium {e(h['version'])} reproduction report</title>",
        _STYLE,
        f"<h1>Reproduction report — myometrium {e(h['version'])}</h1>",
        _CITATION_HTML,
        "<ul>",
        f"<li>Generated: {e(h['generated'])}</li>",
        f"<li>Profile(s): {e(h['profiles'])}</li>",
        f"<li>Figures: {e(h['figures'])}</li>",
        f"<li>Compute wall time (sum over figures): {e(h['wall'])}</li>",
        f"<li>Task compute time (worker seconds of the figures' tasks, whichever run made them; "
        f"a task shared by figures counts in each): {e(h['task'])}</li>",
        f"<li>Code: commit {e(h['commit'])}</li>",
        f"<li>Machine: {e(h['machine'])}</li>",
        f"<li>Claims: {c['holds']} hold, {c['does not hold']} do not hold, "
        f"{c['not measurable at this scale']} not measurable at this scale"
        + (f", {c['other']} with an unrecognised verdict" if c["other"] else "") + "</li>",
        "</ul>",
        "<h2>Claims of the paper and what was measured here</h2>",
    ]
    rows = [(r["id"], row) for r in recs for row in r.get("claims", [])]
    if rows:
        P.append("<table><tr><th>Fig.</th><th>Claim</th><th>Measured here</th><th>Verdict</th></tr>")
        for fid, row in rows:
            P.append(f'<tr><td><a href="#fig-{e(fid)}">{e(fid)}</a></td><td>{e(row["claim"])}</td>'
                     f"<td>{e(row['measured'])}</td><td>{_verdict_html(row)}</td></tr>")
        P.append("</table>")
    else:
        P.append("<p>No figure reported claims.</p>")
    P.append("<h2>Figures</h2>")
    for r in recs:
        fid = str(r["id"])
        P.append(f'<h3 id="fig-{e(fid)}">Fig. {e(fid)} — {e(str(r.get("title", "")))}</h3>')
        if r.get("figure_png"):
            P.append(f'<p><img src="{e(r["figure_png"])}" alt="Fig. {e(fid)}"></p>')
            if r.get("figure_pdf"):
                P.append(f'<p><a href="{e(r["figure_pdf"])}">PDF</a> · data: <code>{e(r.get("data", ""))}</code></p>')
        if r.get("status") != "ok":
            P.append(f'<p class="failed"><b>Failed</b> ({e(str(r.get("status")))}): '
                     f"<code>{e(_short(r.get('error', ''), 600))}</code></p>")
        t = r.get("tasks") or {}
        P.append("<ul>")
        P.append(f"<li>Profile: <code>{e(str(r.get('profile', '?')))}</code></li>")
        P.append(f"<li>Wall time: {e(_fmt_s(r.get('wall_s')))}"
                 + (f" (tasks: {t.get('computed', 0)} computed, {t.get('cached', 0)} read from the store)" if t else "")
                 + "</li>")
        if "task_s" in t:
            P.append(f"<li>Task compute time: {e(_fmt_s(t['task_s']))} (worker seconds, whichever run made them)</li>")
        P.append(f"<li>Computed: {e(str(r.get('finished', '-')))} with executor "
                 f"<code>{e(str(r.get('executor', '-')))}</code>"
                 + (f", {e(str(r['workers']))} workers" if r.get("workers") else "") + "</li>")
        if r.get("sizes"):
            P.append("<li>Scale: " + e(", ".join(f"{k}={v}" for k, v in r["sizes"].items())) + "</li>")
        P.append("</ul>")
        params = r.get("parameters") or {}
        if params:
            P.append("<table><tr><th>parameter</th><th>value</th></tr>")
            for k, v in params.items():
                P.append(f"<tr><td><code>{e(str(k))}</code></td><td><code>{e(_short(v))}</code></td></tr>")
            P.append("</table>")
        if r.get("claims"):
            P.append("<table><tr><th>Claim</th><th>Measured</th><th>Verdict</th></tr>")
            for row in r["claims"]:
                P.append(f"<tr><td>{e(row['claim'])}</td><td>{e(row['measured'])}</td>"
                         f"<td>{_verdict_html(row)}</td></tr>")
            P.append("</table>")
        if r.get("claims_error"):
            P.append(f'<p class="failed">Claims could not be evaluated: <code>{e(_short(r["claims_error"], 400))}</code></p>')
    P.append("</body></html>")
    return "\n".join(P) + "\n"


def _write_text_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}")
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_report(out_dir: str | Path) -> tuple[Path, Path]:
    """Write ``out_dir/report.md`` and ``out_dir/report.html`` from the records in ``out_dir/data``.

    Returns the two paths.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    recs = load_records(out)
    md, ht = out / "report.md", out / "report.html"
    _write_text_atomic(md, render_markdown(recs))
    _write_text_atomic(ht, render_html(recs))
    return md, ht
