"""The two-scale claims table: claims matched by (figure, claim), changed verdicts counted and
annotated from the notes file, and the command's bad input refused."""

from __future__ import annotations

import json

from myometrium.cli import main
from myometrium.report import compare_scales, load_notes


def _rec(fid, claims, wall, task_s=None):
    r = {"id": fid, "status": "ok", "wall_s": wall, "commit": "abc", "profile": "x",
         "claims": [{"claim": c, "measured": m, "verdict": v} for c, m, v in claims]}
    if task_s is not None:
        r["tasks"] = {"computed": 0, "cached": 3, "task_s": task_s}
    return r


A = [_rec("2a", [("alpha_c falls with n_c", "0.9 -> 0.1", "holds"),
                 ("CV rises as n_c falls", "4 realisations", "not measurable at this scale")], 70.0),
     _rec("3b", [("delay margin", "tau* = 2", "holds")], 5.0)]
B = [_rec("2a", [("alpha_c falls with n_c", "0.8 -> 0.1", "holds"),
                 ("CV rises as n_c falls", "slope -0.4", "does not hold (flat)")], 7200.0, 36000.0),
     _rec("5", [("AUC above 0.5", "0.8", "holds")], 600.0)]


def test_changed_verdicts_are_counted_and_annotated(tmp_path):
    notes = tmp_path / "why.md"
    notes.write_text("Some text.\n\n- **2a** | CV rises as n_c falls | M = 10 shows the trend is flat\n")
    text = compare_scales(A, B, load_notes(notes))
    lines = [ln for ln in text.splitlines() if ln.startswith("| 2a") or ln.startswith("| 3b") or ln.startswith("| 5 ")]
    cv = next(ln for ln in lines if "CV rises" in ln)
    assert "not measurable at this scale" in cv and "does not hold" in cv and "M = 10 shows" in cv
    same = next(ln for ln in lines if "alpha_c falls" in ln)
    assert same.rstrip().endswith("|  |")  # unchanged verdict: no note needed
    assert "| 3b | delay margin | tau* = 2 | holds | - | - |" in text  # only at the first scale
    assert "1 of 4 claims change verdict" in text
    # wall time of the reporting run beside the tasks' compute time (here: resumed from a store)
    assert "| 2a | 1.2 min (70 s) | - | 2.00 h (7200 s) | 10.00 h (36000 s) |" in text


def test_a_changed_verdict_without_a_note_says_so():
    assert "no note" in compare_scales(A, B, {})


def test_cli_writes_the_table_and_refuses_a_directory_without_records(tmp_path, capsys):
    for name, recs in (("q", A), ("p", B)):
        d = tmp_path / name / "data"
        d.mkdir(parents=True)
        for r in recs:
            (d / f"fig-{r['id']}.json").write_text(json.dumps(r))
    out = tmp_path / "cmp.md"
    assert main(["compare-scales", str(tmp_path / "q"), str(tmp_path / "p"), "--out", str(out)]) == 0
    assert "Claims at two scales: quick and paper" in out.read_text()
    (tmp_path / "empty").mkdir()
    assert main(["compare-scales", str(tmp_path / "q"), str(tmp_path / "empty"), "--out", str(tmp_path / "x.md")]) == 2
    assert not (tmp_path / "x.md").exists()
    assert "A, B" in capsys.readouterr().err
