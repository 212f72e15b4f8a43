"""The store never reuses a result made by other code: the code hash of a task (what it covers,
its independence of paths and processes), and a task rerun from an edited copy of the package."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import xarray as xr

import myometrium
from myometrium.experiments import noise
from myometrium.runtime import ResultStore, StaleResult, Task, code_hash
from myometrium.runtime.codehash import code_files
from myometrium.runtime.store import task_key

PKG = Path(myometrium.__file__).resolve().parent

#: A small pure task of the package (a tail fit of a fixed histogram: no compiled kernel, so a copy
#: of the package needs no compilation) and its arguments.
ARGS = {"values": list(range(1, 40)), "counts": [max(1, int(4000 * k ** -2.2)) for k in range(1, 40)],
        "max_points": 50_000, "seed": 3}


def test_code_files_cover_the_task_module_and_what_it_imports_only():
    files = code_files(noise.tail_fit_task)
    assert "myometrium/experiments/noise.py" in files  # the task's module
    assert "myometrium/analysis/tails.py" in files  # the code it calls (module-level import)
    assert "myometrium/experiments/__init__.py" in files  # run by importing the task's module
    # the figure's drawing is imported only inside the function that draws, not by any task
    assert "myometrium/plotting/noise.py" not in files
    # the simulation task imports the engine inside its body, and the engine reaches the kernels
    sim = code_files(noise.cluster_task)
    assert {"myometrium/engine.py", "myometrium/kernels/sweep.py", "myometrium/model/equations.py"} <= set(sim)
    assert all((PKG.parent / f).is_file() for f in sim)


_HASH_SCRIPT = ("import json; from myometrium.experiments import noise; from myometrium.runtime import code_hash; "
                "print(json.dumps([code_hash(noise.tail_fit_task), code_hash(noise.cluster_task)]))")


def _python(code_or_script, pythonpath: Path, *args, cwd=None):
    env = dict(os.environ, PYTHONPATH=str(pythonpath), NUMBA_NUM_THREADS="1")
    cmd = [sys.executable, *(["-c", code_or_script] if isinstance(code_or_script, str) else [str(code_or_script)]),
           *map(str, args)]
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300, cwd=cwd)


def _copy_package(dst: Path) -> Path:
    shutil.copytree(PKG, dst / "myometrium", ignore=shutil.ignore_patterns("__pycache__"))
    return dst / "myometrium"


def test_code_hash_is_the_same_in_another_process_and_another_folder(tmp_path):
    # file contents and package-relative paths only: a second process, and a copy of the package
    # in another folder, give the hashes of this process
    here = [code_hash(noise.tail_fit_task), code_hash(noise.cluster_task)]
    assert here[0] != here[1]
    r = _python(_HASH_SCRIPT, PKG.parent)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout) == here
    _copy_package(tmp_path)
    r = _python(_HASH_SCRIPT, tmp_path, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout) == here


_DRIVER = textwrap.dedent(
    """
    import json, sys
    from pathlib import Path
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import myometrium
    from myometrium import experiments
    from myometrium.cli.reproduce import reproduce
    from myometrium.experiments import noise
    from myometrium.experiments.base import FigureSpec, Profile, RunContext
    from myometrium.runtime import Task, run_tasks

    ARGS = json.loads(sys.argv[2])

    def compute(profile, ctx):
        (ds,) = run_tasks([Task(noise.tail_fit_task, ARGS, name="fit")], ctx, label="tail fit")
        return ds

    def plot(ds):
        fig, ax = plt.subplots()
        ax.plot([0, 1], [0, float(ds["tail_alpha"])])
        return fig

    if __name__ == "__main__":
        experiments.all_figures = lambda: {"T": FigureSpec("T", "one tail fit", compute, plot)}
        ctx = RunContext(out=Path(sys.argv[1]), executor="serial", progress=False)
        (rec,) = reproduce(["T"], Profile("tiny"), ctx, echo=lambda m: print(m, file=sys.stderr))
        print(json.dumps({"key": Task(noise.tail_fit_task, ARGS).key, "tasks": {k: v for k, v in rec["tasks"].items() if k != "task_s"},
                          "package": myometrium.__file__}))
    """
)


def test_store_refuses_a_result_made_by_other_code(tmp_path):
    """A result is made with a copy of the package; the copy is edited (a change of code, not of a
    comment) and the same task run again in a fresh process: an edit of the task's module or of
    a module it calls makes the stored result stale (reported, recomputed, replaced); an edit of a
    module it does not reach, and an unchanged rerun, reuse it. The result made by the edited code
    is then refused to this process, whose code differs from it."""
    pkg = _copy_package(tmp_path / "copy")
    driver = tmp_path / "driver.py"
    driver.write_text(_DRIVER)
    out = tmp_path / "run"
    store = ResultStore(out / "store")

    def run():
        r = _python(driver, tmp_path / "copy", out, json.dumps(ARGS), cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        res = json.loads(r.stdout.strip().splitlines()[-1])
        assert Path(res["package"]).resolve().parent == pkg  # the copy ran, not the worktree
        return res, r.stderr

    def edit(rel: str, old: str, new: str) -> None:
        p = pkg / rel
        text = p.read_text()
        assert text.count(old) == 1
        p.write_text(text.replace(old, new))

    first, err = run()
    assert first["tasks"] == {"computed": 1, "cached": 0} and "stale" not in err
    # the copy is this package: the same key here (code hashes do not depend on the folder)
    mine = Task(noise.tail_fit_task, ARGS).key
    assert first["key"] == mine and store.keys() == [mine]
    made_here = store.load(mine)

    again, _ = run()  # unchanged: reused
    assert again["tasks"] == {"computed": 0, "cached": 1} and again["key"] == mine

    # a module the task does not reach (the figure's drawing): reused
    edit("plotting/noise.py", "\ndef plot_2d(", "\n_UNUSED = 0\n\n\ndef plot_2d(")
    plot_edit, _ = run()
    assert plot_edit["tasks"] == {"computed": 0, "cached": 1} and plot_edit["key"] == mine

    # the package code the task calls: stale, recomputed, and the old result removed
    edit("analysis/tails.py", "DEFAULT_MIN_TAIL = 50\n", "DEFAULT_MIN_TAIL = 50\n_UNUSED = 0\n")
    lib_edit, err = run()
    assert lib_edit["key"] != mine and lib_edit["key"].split("-")[0] == mine.split("-")[0]
    assert lib_edit["tasks"] == {"computed": 1, "cached": 0, "stale": 1}
    assert "1 stored results are stale (made by other code); recomputing" in err
    assert "(1 of them stale: stored results made by other code)" in err
    assert store.keys() == [lib_edit["key"]]

    # the task's own module
    edit("experiments/noise.py", '    x = np.repeat(np.asarray(a["values"]',
         '    _unused = 0\n    x = np.repeat(np.asarray(a["values"]')
    task_edit, err = run()
    assert task_edit["key"] not in (mine, lib_edit["key"])
    assert task_edit["tasks"] == {"computed": 1, "cached": 0, "stale": 1}
    assert store.keys() == [task_edit["key"]]

    # this process runs the unedited code: the stored result (made by the edited copy) is refused
    assert not store.has(mine) and store.stale(mine) == [task_edit["key"]]
    with pytest.raises(StaleResult, match="made by other code"):
        store.load(mine)
    # the recomputed values are those of the first run: the edits changed no number
    xr.testing.assert_identical(store.load(task_edit["key"]), made_here)


def test_a_result_stored_without_code_hash_is_stale(tmp_path):
    # a store key of the configuration only (no code part) cannot say what code made it
    store = ResultStore(tmp_path)
    key = Task(noise.tail_fit_task, ARGS).key
    config = task_key(noise.tail_fit_task, ARGS)
    assert key.startswith(config + "-")
    ds = noise.tail_fit_task(ARGS)
    store.save(config, ds)
    assert store.stale(key) == [config] and not store.has(key)
    with pytest.raises(StaleResult):
        store.load(key)
    store.save(key, ds)  # the fresh result replaces it
    assert store.keys() == [key] and store.stale(key) == []
    with pytest.raises(ValueError, match="hex digest"):
        store.path("abc-")


def test_the_figure_registry_is_not_part_of_any_tasks_code():
    """Adding a figure edits the registry's module list; no task runs the registry, so it must not
    enter a task's code hash (else every stored result would go stale with each new figure),
    while the package __init__ above the task's module does."""
    from myometrium.experiments.ews import run_trajectory
    from myometrium.experiments.phase_boundary import realisation_task
    from myometrium.runtime.codehash import code_files

    for fn in (realisation_task, run_trajectory):
        files = {str(f) for f in code_files(fn)}
        assert "myometrium/experiments/__init__.py" in files
        assert "myometrium/experiments/registry.py" not in files
