"""``myometrium reproduce`` / ``myometrium figure`` end to end, and the report.

Two registries: a small fake one injected with monkeypatch (two real engine sweeps, a dependency,
a claim that holds and one that does not, a failing figure), so the pipeline is tested whatever
experiments exist; and the package's own registry on the tiny profile, the CI end-to-end run.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pytest
import xarray as xr

from myometrium import experiments
from myometrium.cli import main
from myometrium.experiments.base import FigureSpec, Profile
from myometrium.params import ControlParams, IntegrationParams, SimulationConfig, TissueParams
from myometrium.report import (
    VERDICTS,
    figure_sort_key,
    load_records,
    normalise_claims,
    render_markdown,
)
from myometrium.runtime import Task, run_tasks
from myometrium.runtime.store import read_netcdf

CALLS: list[str] = []  # compute calls of the fake figures, in order


def fake_member(args: dict) -> xr.Dataset:
    """A real task: one member of an L=8, 200-step lattice (uncontrolled or fully controlled)."""
    from myometrium.engine import simulate

    cfg = SimulationConfig(
        tissue=TissueParams(L=8, nc=1.0),
        control=ControlParams(alpha=args["alpha"]),
        integration=IntegrationParams(steps=200),
        seed=11,
    )
    return simulate(cfg, member_ids=[args["member"]])[["f_o", "mu_bar"]]


def _sweep(alpha: float, profile: Profile, ctx) -> xr.Dataset:
    n = profile.pick(3, 6, 10)
    res = run_tasks([Task(fake_member, {"alpha": alpha, "member": k}) for k in range(n)], ctx,
                    label=f"fake alpha={alpha}")
    return xr.concat(res, dim="member")


def compute_free(profile, ctx):
    CALLS.append("FREE")
    ds = _sweep(0.0, profile, ctx)
    return ds.assign_attrs(alpha=0.0, L=8, steps=200, note={"what": "uncontrolled"})


def compute_ctrl(profile, ctx):
    CALLS.append("CTRL")
    free = compute_free(profile, ctx)  # a dependency: its tasks come from the store
    ctrl = _sweep(5.0, profile, ctx)
    return xr.Dataset({"f_o_free": free.f_o, "f_o_ctrl": ctrl.f_o}).assign_attrs(alpha=5.0)


def plot_bar(ds):
    fig, ax = plt.subplots(figsize=(2, 2))
    for i, v in enumerate(ds.data_vars):
        ax.bar(i, float(ds[v].mean()))
    return fig


def claims_free(ds):
    fo = float(ds.f_o.mean())
    return [
        {"claim": "without control the lattice oscillates (f_o > 0.5)", "measured": f"f_o = {fo:.2f}",
         "verdict": "holds" if fo > 0.5 else "does not hold"},
        # deliberately false, to check that a failing claim is reported as such
        {"claim": "without control the lattice is quiescent (f_o = 0)", "measured": f"f_o = {fo:.2f}",
         "verdict": "holds" if fo == 0 else "does not hold"},
    ]


def claims_ctrl(ds):
    fo = float(ds.f_o_ctrl.mean())
    return [{"claim": "strong control quenches it", "measured": f"f_o = {fo:.2f}",
             "verdict": "Holds" if fo < float(ds.f_o_free.mean()) else "does not hold"}]


def compute_broken(profile, ctx):
    raise RuntimeError("this figure is broken")


def fake_registry(broken: bool = False) -> dict[str, FigureSpec]:
    reg = {
        # CTRL first: the pipeline must still run FREE (its dependency) before it
        "CTRL": FigureSpec("CTRL", "controlled vs free", compute_ctrl, plot_bar, claims_ctrl, depends=("FREE",)),
        "FREE": FigureSpec("FREE", "free lattice", compute_free, plot_bar, claims_free),
    }
    if broken:
        reg["BROKEN"] = FigureSpec("BROKEN", "always fails", compute_broken, plot_bar)
    return reg


@pytest.fixture
def fake(monkeypatch):
    CALLS.clear()
    monkeypatch.setattr(experiments, "all_figures", lambda: fake_registry())
    return fake_registry()


def _is_png(p: Path) -> bool:
    return p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _is_pdf(p: Path) -> bool:
    return p.read_bytes()[:5] == b"%PDF-"


def test_reproduce_fake_registry_end_to_end(tmp_path, fake, capsys):
    out = tmp_path / "run"
    rc = main(["reproduce", "--profile", "tiny", "--out", str(out), "--workers", "1", "--no-progress"])
    assert rc == 0, capsys.readouterr().err
    assert CALLS == ["FREE", "CTRL", "FREE"]  # dependency first, then the dependent figure
    for fid in ("FREE", "CTRL"):
        assert _is_png(out / "figures" / f"fig-{fid}.png")
        assert _is_pdf(out / "figures" / f"fig-{fid}.pdf")
        assert (out / "data" / f"fig-{fid}.nc").is_file()
    recs = {r["id"]: r for r in load_records(out)}
    counts = {fid: {k: recs[fid]["tasks"][k] for k in ("computed", "cached")} for fid in recs}
    assert counts["FREE"] == {"computed": 3, "cached": 0}
    assert counts["CTRL"] == {"computed": 3, "cached": 3}  # FREE's tasks from the store
    task_s = {fid: recs[fid]["tasks"]["task_s"] for fid in recs}
    assert task_s["FREE"] > 0 and task_s["CTRL"] > task_s["FREE"]  # CTRL counts FREE's tasks too
    assert recs["FREE"]["parameters"]["note"] == {"what": "uncontrolled"}
    assert recs["FREE"]["profile"] == "tiny" and recs["FREE"]["wall_s"] > 0
    # the stored figure data are the engine's numbers (independent reference: one batched call)
    from myometrium.engine import simulate

    ref = simulate(SimulationConfig(tissue=TissueParams(L=8, nc=1.0), control=ControlParams(alpha=0.0),
                                    integration=IntegrationParams(steps=200), seed=11), member_ids=[0, 1, 2])
    np.testing.assert_array_equal(read_netcdf(out / "data" / "fig-FREE.nc").f_o.values, ref.f_o.values)
    # claims: the false one is reported as not holding, the verdict case is normalised
    free_claims = recs["FREE"]["claims"]
    assert [c["verdict"] for c in free_claims] == ["holds", "does not hold"]
    assert recs["CTRL"]["claims"][0]["verdict"] == "holds"
    md = (out / "report.md").read_text()
    html = (out / "report.html").read_text()
    assert "| FREE | without control the lattice is quiescent (f_o = 0) | f_o = 1.00 | **does not hold** |" in md
    assert "![Fig. CTRL](figures/fig-CTRL.png)" in md and "Profile: `tiny`" in md
    assert md.index("### Fig. CTRL") < md.index("### Fig. FREE")  # alphabetical = paper-like order
    assert '<img src="figures/fig-FREE.png"' in html and "does not hold" in html
    assert "2 hold, 1 do not hold, 0 not measurable" in md
    log = (out / "myometrium.log").read_text()
    assert "figure FREE: ok" in log and "figure CTRL: ok" in log

    # a rerun computes nothing and gives the same data
    first = read_netcdf(out / "data" / "fig-CTRL.nc")
    CALLS.clear()
    assert main(["reproduce", "--profile", "tiny", "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    recs2 = {r["id"]: r for r in load_records(out)}
    assert {k: recs2["FREE"]["tasks"][k] for k in ("computed", "cached")} == {"computed": 0, "cached": 3}
    assert {k: recs2["CTRL"]["tasks"][k] for k in ("computed", "cached")} == {"computed": 0, "cached": 6}
    # the resumed run reports the tasks' compute time from the store's sidecars: what the first
    # run measured, not the milliseconds of reading them back
    assert {fid: recs2[fid]["tasks"]["task_s"] for fid in recs2} == task_s
    assert "Task compute time:" in (out / "report.md").read_text()
    xr.testing.assert_equal(read_netcdf(out / "data" / "fig-CTRL.nc"), first)

    # figure --from redraws without computing, into another directory
    CALLS.clear()
    other = tmp_path / "redraw"
    capsys.readouterr()
    assert main(["figure", "CTRL", "--from", str(out), "--out", str(other), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert CALLS == [] and res["status"] == "ok"
    assert _is_png(other / "figures" / "fig-CTRL.png") and _is_pdf(other / "figures" / "fig-CTRL.pdf")
    assert not (other / "store").exists()  # nothing computed there
    assert "fig-CTRL.png" in (other / "report.md").read_text()
    assert res["claims"] == recs["CTRL"]["claims"]


def test_only_runs_dependencies_and_figure_command_computes(tmp_path, fake, capsys):
    out = tmp_path / "o"
    assert main(["reproduce", "--only", "CTRL", "--profile", "tiny", "--out", str(out), "--workers", "1",
                 "--no-progress", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["figures"] == ["FREE", "CTRL"] and summary["failed"] == []
    assert summary["claims"] == {"holds": 2, "does not hold": 1, "not measurable at this scale": 0}
    CALLS.clear()
    assert main(["figure", "FREE", "--out", str(tmp_path / "f"), "--profile", "tiny", "--workers", "1",
                 "--no-progress"]) == 0
    assert CALLS == ["FREE"] and _is_png(tmp_path / "f" / "figures" / "fig-FREE.png")


def test_unknown_figure_ids_exit_2_and_list_the_allowed(tmp_path, fake, capsys):
    assert main(["figure", "9z", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "9z" in err and "CTRL, FREE" in err
    assert main(["reproduce", "--only", "FREE,nope", "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "nope" in err and "CTRL, FREE" in err
    assert not (tmp_path / "r").exists()  # refused before any work
    assert main(["reproduce", "--profile", "huge", "--out", str(tmp_path / "r")]) == 2
    assert main(["figure", "FREE", "--from", str(tmp_path / "empty")]) == 2
    assert "data/fig-FREE.nc" in capsys.readouterr().err


def test_a_failing_figure_is_reported_and_the_others_go_on(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(experiments, "all_figures", lambda: fake_registry(broken=True))
    out = tmp_path / "b"
    assert main(["reproduce", "--profile", "tiny", "--out", str(out), "--workers", "1", "--no-progress"]) == 1
    recs = {r["id"]: r for r in load_records(out)}
    assert recs["BROKEN"]["status"] == "compute failed"
    assert "this figure is broken" in recs["BROKEN"]["error"]
    assert recs["FREE"]["status"] == recs["CTRL"]["status"] == "ok"
    md = (out / "report.md").read_text()
    assert "**Failed** (compute failed)" in md and "this figure is broken" in md


def test_report_helpers():
    assert sorted(["A2", "3a", "A10", "2d", "5", "2a", "A1"], key=figure_sort_key) == [
        "2a", "2d", "3a", "5", "A1", "A2", "A10"]
    rows = normalise_claims([{"claim": "c", "measured": 1.5, "verdict": "Does Not Hold"},
                             {"claim": "d", "measured": "x", "verdict": "maybe"}, "junk",
                             {"claim": "e", "measured": "y", "verdict": "holds mostly (75% of steps)"},
                             {"claim": "f", "measured": "z", "verdict": "not measurable: grid too coarse"}])
    assert rows[0] == {"claim": "c", "measured": "1.5", "verdict": "does not hold", "qualifier": ""}
    assert rows[1]["verdict"] == "maybe (unrecognised verdict)"
    assert rows[2]["verdict"] == "not measurable at this scale"
    assert (rows[3]["verdict"], rows[3]["qualifier"]) == ("holds", "mostly (75% of steps)")
    assert (rows[4]["verdict"], rows[4]["qualifier"]) == ("not measurable at this scale", "grid too coarse")
    md = render_markdown([{"id": "X", "title": "t", "status": "ok", "claims": rows}])
    assert "| X | e | y | **holds (mostly (75% of steps))** |" in md
    assert "1 hold, 1 do not hold, 2 not measurable at this scale, 1 with an unrecognised verdict" in md


@pytest.mark.slow
def test_reproduce_package_registry_tiny_profile(tmp_path, capsys):
    """The CI end-to-end run: every figure the package provides, at the tiny profile."""
    figs = experiments.all_figures()
    if not figs:
        pytest.skip("no experiment module provides figures yet")
    out = tmp_path / "tiny"
    rc = main(["reproduce", "--profile", "tiny", "--out", str(out), "--workers", "1", "--no-progress", "--json"])
    summary = json.loads(capsys.readouterr().out)
    recs = {r["id"]: r for r in load_records(out)}
    failed = {k: r.get("error") for k, r in recs.items() if r["status"] != "ok"}
    assert rc == 0 and not failed, failed
    assert set(summary["figures"]) == set(figs)
    md = (out / "report.md").read_text()
    for fid in figs:
        assert _is_png(out / "figures" / f"fig-{fid}.png"), fid
        assert _is_pdf(out / "figures" / f"fig-{fid}.pdf"), fid
        assert f"### Fig. {fid} " in md
        for c in recs[fid]["claims"]:
            assert c["verdict"] in VERDICTS, (fid, c)
