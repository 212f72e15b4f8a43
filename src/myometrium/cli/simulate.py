"""``myometrium simulate`` and ``myometrium bench``."""

from __future__ import annotations

import json
import statistics
import sys
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from ..errors import ParameterError
from ..params import (
    BurnInRamp,
    CellParams,
    Constant,
    ControlParams,
    IntegrationParams,
    NoiseParams,
    RampDownUp,
    SimulationConfig,
    Tabulated,
    TissueParams,
)
from .common import emit_json, put_in_place, remove_path, scratch_path, write_dataset

Opt = typer.Option

#: Values of ``--device``: the engine's backend names that pick the hardware (myometrium.backends).
DEVICES = ("auto", "cpu", "cuda")


def build_config(
    config: Path | None,
    overrides: dict[str, dict[str, object]],
    seed: int | None,
    members: int | None,
) -> SimulationConfig:
    """A config from an optional TOML file with CLI overrides applied section by section."""
    cfg = SimulationConfig.from_toml(config) if config is not None else SimulationConfig()
    d = cfg.to_dict()
    for section, vals in overrides.items():
        for k, v in vals.items():
            if v is not None:
                d.setdefault(section, {})[k] = v
    if seed is not None:
        d["seed"] = seed
    if members is not None:
        d["members"] = members
    if overrides.get("control", {}).get("alpha") is not None and d["schedule"].get("kind") == "constant":
        d["schedule"] = {"kind": "constant", "value": overrides["control"]["alpha"]}
    return SimulationConfig.from_dict(d)


def register(app: typer.Typer) -> None:
    @app.command("simulate")
    def simulate_cmd(
        config: Annotated[Path | None, Opt("--config", help=r"TOML file with \[cell], \[tissue], \[control], \[noise], \[integration], \[schedule], \[control_map] tables")] = None,
        L: Annotated[int | None, Opt("--L", help="lattice side")] = None,
        D: Annotated[float | None, Opt("--D", help="diffusive coupling")] = None,
        f: Annotated[float | None, Opt("--f", help="mean number of passive cells (Poisson)")] = None,
        nc: Annotated[float | None, Opt("--nc", help="fraction of controlled cells n_c")] = None,
        alpha: Annotated[float | None, Opt("--alpha", help="constant control gain")] = None,
        gamma: Annotated[float | None, Opt("--gamma", help="control rate gamma")] = None,
        tau: Annotated[float | None, Opt("--tau", help="feedback delay tau (0 or >= dt)")] = None,
        VT: Annotated[float | None, Opt("--VT", help="target voltage V_T")] = None,
        Cr: Annotated[float | None, Opt("--Cr", help="active-passive coupling C_r")] = None,
        sigma: Annotated[float | None, Opt("--sigma", help="process noise on V")] = None,
        sigma_obs: Annotated[float | None, Opt("--sigma-obs", help="observation noise on recorded V")] = None,
        D_schedule: Annotated[str | None, Opt("--D-schedule", help="coupling D(t), piecewise linear through 'T0:D0,T1:D1,...' (held outside)")] = None,
        sigma_schedule: Annotated[str | None, Opt("--sigma-schedule", help="noise amplitude sigma(t), piecewise linear through 'T0:S0,T1:S1,...'")] = None,
        tau_n: Annotated[float | None, Opt("--tau-n", help="correlation time of Ornstein-Uhlenbeck process noise (0: white)")] = None,
        ell_n: Annotated[float | None, Opt("--ell-n", help="correlation length of the process noise on the lattice (0: independent sites)")] = None,
        dt: Annotated[float | None, Opt("--dt", help="RK4 time step")] = None,
        steps: Annotated[int | None, Opt("--steps", help="number of steps")] = None,
        equilibration: Annotated[int | None, Opt("--equilibration", help="steps discarded before the analysis window (default steps/2)")] = None,
        seed: Annotated[int | None, Opt("--seed", help="master seed")] = None,
        members: Annotated[int | None, Opt("--members", help="independent members (realisations)")] = None,
        ramp: Annotated[str | None, Opt("--ramp", help="'ALPHA_START:ALPHA_STOP:T_BURN:T_RAMP' burn-in then linear ramp")] = None,
        downup: Annotated[str | None, Opt("--downup", help="'ALPHA0:RATE:ALPHA_MIN' ramp down then back up")] = None,
        p_th: Annotated[float, Opt("--p-th", help="oscillation threshold on p_i")] = 1e-5,
        out: Annotated[Path | None, Opt("--out", help="write the Dataset (.nc or .zarr)")] = None,
        record: Annotated[str | None, Opt("--record", help="fields to stream to --record-out while the run goes, comma-separated, from V, V_obs (V with --sigma-obs), mu")] = None,
        record_stride: Annotated[int, Opt("--record-stride", help="record every N-th step (>= 1)")] = 1,
        record_out: Annotated[Path | None, Opt("--record-out", help="Zarr store (.zarr) of the recorded fields (member, time, y, x)")] = None,
        device: Annotated[str, Opt("--device", help="auto (the GPU only where present and the batch is large), cpu, or cuda (numba-cuda and a CUDA GPU)")] = "auto",
        sensitivity: Annotated[str | None, Opt("--sensitivity", help=r"per-site gain sensitivity s_i (alpha_i = alpha s_i): uniform, lognormal (mean 1, --sensitivity-cv) or gradient (along the fundus-cervix axis, --sensitivity-gradient); a map via the TOML \[control_map] table")] = None,
        sensitivity_cv: Annotated[float | None, Opt("--sensitivity-cv", help="coefficient of variation of the lognormal s_i")] = None,
        sensitivity_gradient: Annotated[float | None, Opt("--sensitivity-gradient", help="s(y) = 1 + G ((y + 1/2)/L - 1/2), |G| <= 2")] = None,
        release: Annotated[str | None, Opt("--release", help="release times t_i (gain 0 from t_i on): none, uniform (in [--release-t0, --release-t1]) or front (from the fundal edge at --release-t0, --release-speed sites per unit time)")] = None,
        release_t0: Annotated[float | None, Opt("--release-t0", help="earliest release time")] = None,
        release_t1: Annotated[float | None, Opt("--release-t1", help="latest release time (uniform)")] = None,
        release_speed: Annotated[float | None, Opt("--release-speed", help="speed of the release front (sites per unit time)")] = None,
        refractory_V: Annotated[float | None, Opt("--refractory-V", help="level V_r whose upward crossing disables a site's controller")] = None,
        refractory_t: Annotated[float | None, Opt("--refractory-t", help="how long the controller stays disabled after a crossing (0: never)")] = None,
        as_json: Annotated[bool, Opt("--json", help="print one JSON object")] = False,
    ) -> None:
        """Simulate the lattice of Eq. (1) and report f_o and the control effort.

        With --record the chosen fields stream to a Zarr store at a stride (it grows with the run;
        nothing else does). Like --out it appears only when the run has succeeded."""
        from ..engine import simulate
        from ..observers import ZarrRecorder

        overrides = {
            "tissue": {"L": L, "D": D, "f": f, "nc": nc},
            "control": {"alpha": alpha, "gamma": gamma, "tau": tau, "VT": VT},
            "cell": {"Cr": Cr},
            "noise": {"sigma": sigma, "sigma_obs": sigma_obs, "tau_n": tau_n, "ell_n": ell_n},
            "integration": {"dt": dt, "steps": steps, "equilibration": equilibration},
            "control_map": {"sensitivity": sensitivity, "sensitivity_cv": sensitivity_cv,
                            "sensitivity_gradient": sensitivity_gradient, "release": release,
                            "release_t0": release_t0, "release_t1": release_t1,
                            "release_speed": release_speed, "refractory_V": refractory_V,
                            "refractory_t": refractory_t},
        }
        cfg = build_config(config, overrides, seed, members)
        if device not in DEVICES:
            raise ParameterError("--device", "one of " + ", ".join(DEVICES), device)
        if ramp and downup:
            raise ParameterError("--ramp/--downup", "given at most one of the two", "both")
        if ramp:
            parts = _floats("--ramp", ramp, 4)
            cfg = cfg.replace(schedule=BurnInRamp(*parts))
        if downup:
            a0, r, amin = _floats("--downup", downup, 3)
            cfg = cfg.replace(schedule=RampDownUp(alpha0=a0, rate=r, alpha_min=amin))
        if D_schedule is not None:
            cfg = cfg.replace(D_schedule=_points("--D-schedule", D_schedule))
        if sigma_schedule is not None:
            cfg = cfg.replace(sigma_schedule=_points("--sigma-schedule", sigma_schedule))
        if out is not None and out.suffix not in (".nc", ".zarr"):
            raise ParameterError("--out", "a path ending in .nc or .zarr", str(out))
        fields = _record_fields(record, record_stride, record_out)
        if fields and record_stride > cfg.integration.steps:  # not one frame would be recorded
            raise ParameterError("--record-stride", f"an integer in [1, steps = {cfg.integration.steps}]",
                                 record_stride)
        observers, scratch = [], None
        if fields:
            # written beside its destination and put in place once the run has succeeded, as --out
            scratch = scratch_path(record_out)
            observers.append(ZarrRecorder(scratch, fields, record_stride))
        try:
            ds = simulate(cfg, observers=observers, progress=not as_json and sys.stderr.isatty(),
                          p_th=p_th, backend=device)
            if scratch is not None:
                _finish_recording(scratch, record_out, ds)
        finally:
            if scratch is not None:
                remove_path(scratch)  # a failed run leaves no partial recording
        wall = float(ds.attrs["wall_s"])
        res = {
            "f_o": _one_or_list(ds.f_o.values),
            "mu_bar": _one_or_list(ds.mu_bar.values),
            "steps": int(cfg.integration.steps),
            "members": int(cfg.members),
            "L": int(cfg.tissue.L),
            "wall_s": wall,
            "site_steps_per_s": float(ds.attrs["site_steps"]) / max(wall, 1e-12),
        }
        if fields:
            res["record_out"] = str(record_out)
        if out is not None:
            write_dataset(ds, out)
            res["out"] = str(out)
        if as_json:
            emit_json(res)
        else:
            for k, v in res.items():
                typer.echo(f"{k}: {v}")

    @app.command("bench")
    def bench_cmd(
        as_json: Annotated[bool, Opt("--json", help="print one JSON object")] = False,
        quick: Annotated[bool, Opt("--quick", help="fewer steps per case (smoke test)")] = False,
        rounds: Annotated[int, Opt("--rounds", help="rounds of timings; each rate is the best over "
                                   "them (>= 1)")] = 3,
        device: Annotated[str, Opt("--device", help="cpu (the engine beside the NumPy reference) or cuda (the GPU backend beside the CPU backend and the device's bandwidth bound)")] = "cpu",
        closed_loop: Annotated[int, Opt("--closed-loop", help="instead: N members of the closed-loop ensemble beside Fig. 5's open-loop ensemble (L = 64, SI steps; 0: off)")] = 0,
    ) -> None:
        """Measure site-steps per second of the engine and of the NumPy reference, side by side.

        Every case, scaling point and breakdown entry is timed once a round, the rounds one after
        the other, so that the repeats of one case are spread over the run. With --device cuda:
        the GPU backend at L = 64 (16, 256, 1,024 members) and L = 256 beside the CPU backend, and
        the device's memory-bandwidth bound for the kernel's bytes per site-step."""
        from ..bench import run_benchmarks

        if closed_loop:
            _bench_closed_loop(closed_loop, as_json)
            return
        if device not in ("cpu", "cuda"):
            raise ParameterError("--device", "cpu or cuda", device)
        if device == "cuda":
            _bench_cuda(quick, rounds, as_json)
            return

        res = run_benchmarks(quick=quick, rounds=rounds, progress=not as_json)
        if as_json:
            emit_json(res)
        else:
            for c in res["cases"]:
                typer.echo(
                    f"{c['name']:<28} engine {c['engine_site_steps_per_s']:.3g}  "
                    f"reference {c['reference_site_steps_per_s']:.3g}  ratio {c['ratio']:.1f}  "
                    f"(median of rounds: engine {statistics.median(c['engine_rates_by_round']):.3g}, "
                    f"ratio {c['ratio_median_of_rounds']:.1f})"
                )
            b = res["arithmetic_bound_site_steps_per_s"]
            typer.echo(
                "arithmetic bound (the site-step's FP work alone) "
                + ", ".join(f"{k.replace('_', ' ')} {v:.3g}" for k, v in b.items())
                + f"; batch 16 at {res['batch16_fraction_of_arithmetic_bound']:.2f} of it"
            )
            seq = res["batch16_rates_in_time_order"]
            typer.echo(f"batch 16 timed {len(seq)} times in this run: "
                       + ", ".join(f"{v:.3g}" for v in seq)
                       + f" (median {res['batch16_median_in_run']:.3g}, "
                       f"max/min {res['batch16_spread_within_run']:.2f})")
            typer.echo(f"NumPy's Gaussian sampler (machine calibration) "
                       f"{res['numpy_normal_ns_per_sample']:.3g} ns a sample")
            typer.echo("performance targets (set for a two-core machine; BENCHMARKS.md):")
            for key, t in res["targets"].items():
                verdict = "not measured" if t["met"] is None else ("met" if t["met"] else "NOT met")
                value = "-" if t["measured"] is None else f"{t['measured']:.3g}"
                typer.echo(f"  {key:<42} {value:>9} {t['op']} {t['target']:.3g}: {verdict}")
            typer.echo(json.dumps(res["machine"]))


def _bench_closed_loop(members: int, as_json: bool) -> None:
    from ..bench_closed_loop import run_closed_loop_bench

    if members < 1:
        raise ParameterError("--closed-loop", "a number of members >= 1", members)
    res = run_closed_loop_bench(members=members, progress=not as_json)
    if as_json:
        emit_json(res)
        return
    typer.echo(f"closed / open ensemble wall time {res['ratio']:.3f} (target <= {res['target']}; "
               f"open {res['open_total_s']:.1f} s, closed {res['closed_total_s']:.1f} s, {members} members, "
               f"L = {res['L']}); combined-sentinel controller {res['ratio_combined']:.3f}")


def _bench_cuda(quick: bool, rounds: int, as_json: bool) -> None:
    from ..bench_cuda import run_cuda_benchmarks

    res = run_cuda_benchmarks(quick=quick, rounds=rounds)
    if as_json:
        emit_json(res)
        return
    for c in res["cases"]:
        frac = c.get("fraction_of_bandwidth_bound")
        typer.echo(f"{c['name']:<12} (L={c['L']}, {c['members']} members) cuda {c['cuda_site_steps_per_s']:.3g}"
                   f" (one launch a stage {c['cuda_stages_site_steps_per_s']:.3g})  cpu {c['cpu_site_steps_per_s']:.3g}"
                   f"  speedup {c['speedup']:.2f}"
                   + ("" if frac is None else f"  ({frac:.2f} of the bandwidth bound)"))
    typer.echo(f"kernel bytes per site-step: {res['bytes_per_site_step']}")
    if "device" in res:
        d = res["device"]
        typer.echo(f"{d['name']}: copy bandwidth {d['copy_bytes_per_s']:.3g} B/s -> bound "
                   f"{res['bandwidth_bound_site_steps_per_s']:.3g} site-steps/s")
    else:
        typer.echo("Numba's CUDA simulator: rates say nothing about a GPU")


def _record_fields(record: str | None, stride: int, path: Path | None) -> tuple[str, ...]:
    """The fields of --record, checked with --record-stride and --record-out (none: no recording)."""
    from ..observers import FIELDS

    if record is None:
        if path is not None:
            raise ParameterError("--record-out", "given only with --record", str(path))
        return ()
    fields = tuple(f.strip() for f in record.split(","))
    for f in fields:
        if f not in FIELDS:
            raise ParameterError("--record", f"comma-separated names from {', '.join(FIELDS)}", record)
    if len(set(fields)) != len(fields):
        raise ParameterError("--record", "each field once", record)
    if isinstance(stride, bool) or stride < 1:
        raise ParameterError("--record-stride", "an integer >= 1", stride)
    if path is None or path.suffix != ".zarr":
        raise ParameterError("--record-out", "a path ending in .zarr (required with --record)",
                             None if path is None else str(path))
    return fields


def _finish_recording(scratch: Path, path: Path, ds) -> None:
    """Give the finished recording the run's attributes (parameters, seed, version) and its
    consolidated metadata, and put it at ``path``; ``ds`` then names ``path`` as its recording."""
    import zarr

    from .._io import consolidate_zarr

    ds.attrs["zarr_recording"] = str(path)
    group = zarr.open_group(str(scratch), mode="r+")
    group.attrs.update({k: v for k, v in ds.attrs.items() if k != "zarr_recording"})
    consolidate_zarr(scratch)
    put_in_place(scratch, path)


def _floats(name: str, text: str, n: int) -> list[float]:
    try:
        vals = [float(x) for x in text.split(":")]
    except ValueError:
        raise ParameterError(name, f"{n} numbers separated by ':'", text) from None
    if len(vals) != n:
        raise ParameterError(name, f"{n} numbers separated by ':'", text)
    return vals


def _points(name: str, text: str) -> Tabulated:
    """A piecewise-linear schedule from 'T0:V0,T1:V1,...' (times increasing, values >= 0)."""
    rule = "'T0:V0,T1:V1,...' with increasing times and values >= 0"
    try:
        pts = [tuple(float(x) for x in p.split(":")) for p in text.split(",")]
    except ValueError:
        raise ParameterError(name, rule, text) from None
    if not pts or any(len(p) != 2 for p in pts):
        raise ParameterError(name, rule, text)
    try:
        return Tabulated(tuple(p[0] for p in pts), tuple(p[1] for p in pts))
    except ParameterError:
        raise ParameterError(name, rule, text) from None


def _one_or_list(arr):
    vals = [None if np.isnan(v) else float(v) for v in arr]
    return vals[0] if len(vals) == 1 else vals


__all__ = [
    "CellParams",
    "Constant",
    "ControlParams",
    "IntegrationParams",
    "NoiseParams",
    "TissueParams",
    "build_config",
    "register",
]
