"""One home and one name for every figure's claims; the comparison script of two reproductions."""

from __future__ import annotations

import importlib
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from myometrium.experiments import all_figures


def test_every_figure_names_its_claims_in_the_claims_package():
    figs = all_figures()
    assert figs, "no figures registered"
    for fid, spec in figs.items():
        if spec.claims is None:
            continue
        target = getattr(spec.claims, "target", None)
        assert target is not None, f"fig {fid}: claims not registered through experiments.base.lazy"
        mod, name = target.rsplit(".", 1)
        assert mod.startswith("myometrium.claims.") and name == f"claims_{fid}", (fid, target)
        assert callable(getattr(importlib.import_module(mod), name)), target


def test_plotting_modules_define_no_claims():
    import myometrium.plotting as P

    for path in Path(P.__file__).parent.glob("*.py"):
        mod = importlib.import_module(f"myometrium.plotting.{path.stem}")
        assert not [n for n in vars(mod) if n.startswith("claim")], path.name


def _compare_module():
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "compare_results.py"
    spec = importlib.util.spec_from_file_location("compare_results", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _fake_run(root: Path, v: np.ndarray, key: str, wall: float) -> None:
    (root / "data").mkdir(parents=True)
    ds = xr.Dataset({"x": (("i",), v), "wall_s": ((), wall)}, attrs={"figure_wall_s": wall, "L": 16})
    ds.to_netcdf(root / "data" / "fig-9z.nc", engine="h5netcdf")
    (root / "data" / "fig-9z.json").write_text(json.dumps({"claims": [{"claim": "c", "verdict": "holds"}]}))
    d = root / "store" / key[:2]
    d.mkdir(parents=True)
    ds.to_netcdf(d / f"{key}.nc", engine="h5netcdf")
    (d / f"{key}.json").write_text(json.dumps({"label": "fig 9z", "name": "task 0", "wall_s": wall}))
    (root / "report.md").write_text("# r\n\n## Claims of the paper\n\n| Fig. | Claim |\n| --- | --- |\n| 9z | c |\n\n## Fig\n")


def test_compare_results_pairs_by_task_name_and_ignores_wall_clock(tmp_path, capsys):
    cr = _compare_module()
    v = np.array([1.0, np.nan, 3.0])
    _fake_run(tmp_path / "a", v, "ab" + "0" * 62, 1.0)
    # another store key (a moved task function) and another wall time: still identical
    _fake_run(tmp_path / "b", v.copy(), "cd" + "1" * 62, 7.0)
    assert cr.main([str(tmp_path / "a"), str(tmp_path / "b")]) == 0
    w = v.copy()
    w[2] = np.nextafter(3.0, 4.0)  # one ulp
    _fake_run(tmp_path / "c", w, "ef" + "2" * 62, 1.0)
    assert cr.main([str(tmp_path / "a"), str(tmp_path / "c")]) == 1
    out = capsys.readouterr().out
    assert "data/fig-9z.nc: variable x differs" in out and "store fig 9z / task 0: variable x differs" in out


@pytest.mark.parametrize("what", ["claims", "report"])
def test_compare_results_sees_claims_text(tmp_path, what):
    cr = _compare_module()
    v = np.arange(3.0)
    _fake_run(tmp_path / "a", v, "ab" + "0" * 62, 1.0)
    _fake_run(tmp_path / "b", v, "ab" + "0" * 62, 1.0)
    if what == "claims":
        (tmp_path / "b" / "data" / "fig-9z.json").write_text(json.dumps({"claims": [{"claim": "c", "verdict": "no"}]}))
    else:
        p = tmp_path / "b" / "report.md"
        p.write_text(p.read_text().replace("| 9z | c |", "| 9z | d |"))
    assert cr.compare(tmp_path / "a", tmp_path / "b")
