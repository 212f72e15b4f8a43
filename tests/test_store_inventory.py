"""The store's inventory (``myometrium store``): results counted per task function, split into
those the installed code reuses and those made by other code, with the sidecars' compute times."""

from __future__ import annotations

import json

import pytest

from myometrium.cli import main
from myometrium.experiments import noise
from myometrium.experiments.base import RunContext
from myometrium.runtime import ResultStore, Task, run_tasks, task_key
from myometrium.runtime.inventory import inventory, store_root

FN = "myometrium.experiments.noise.tail_fit_task"


def _args(seed: int) -> dict:
    return {"values": list(range(1, 30)), "counts": [max(1, int(3000 * k ** -2.1)) for k in range(1, 30)],
            "max_points": 20_000, "seed": seed}


@pytest.fixture
def store(tmp_path):
    """Two results made by the installed code, one by other code, one of a function that is gone."""
    out = tmp_path / "run"
    ctx = RunContext(out=out, executor="serial", progress=False)
    ds = run_tasks([Task(noise.tail_fit_task, _args(s)) for s in (1, 2)], ctx, "tails")
    st = ResultStore(out / "store")
    st.save(f"{task_key(noise.tail_fit_task, _args(3))}-{'0' * 32}", ds[0],
            {"fn": FN, "wall_s": 100.0, "host": "elsewhere"})
    st.save(f"{'ab' * 32}-{'1' * 32}", ds[0], {"fn": "myometrium.gone.task", "wall_s": 7.5})
    return out, st


def test_inventory_counts_current_and_other_code(store):
    out, st = store
    assert store_root(out) == st.root and store_root(st.root) == st.root
    rows = {r["fn"]: r for r in inventory(out)}
    assert set(rows) == {FN, "myometrium.gone.task"}
    r = rows[FN]
    assert (r["results"], r["current"], r["other_code"], r["unknown"]) == (3, 2, 1, 0)
    # the compute time is the sidecars' wall_s: the two measured runs plus the 100 s written above
    measured = sum(st.meta(k)["wall_s"] for k in st.keys() if st.meta(k).get("host") != "elsewhere"
                   and st.meta(k)["fn"] == FN)
    assert r["task_s"] == pytest.approx(measured + 100.0, abs=1e-3)
    assert "elsewhere" in r["hosts"] and r["first_saved"] <= r["last_saved"]
    gone = rows["myometrium.gone.task"]
    assert (gone["results"], gone["current"], gone["unknown"], gone["task_s"]) == (1, 0, 1, 7.5)


def test_cli_prints_the_inventory_and_refuses_an_empty_directory(store, tmp_path, capsys):
    out, _ = store
    assert main(["store", str(out), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["total"]["results"] == 4 and res["total"]["current"] == 2
    assert res["total"]["other_code"] == 1 and res["total"]["unknown"] == 1
    assert main(["store", str(out)]) == 0
    text = capsys.readouterr().out
    line = next(ln for ln in text.splitlines() if ln.startswith(FN))
    assert line.split()[1:4] == ["3", "2", "1"]
    (tmp_path / "empty").mkdir()
    assert main(["store", str(tmp_path / "empty")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "PATH" in err and "empty" in err
