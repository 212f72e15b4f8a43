"""``myometrium slow-passage``: delayed Hopf onset of one isolated cell on a slow ramp (Sec. 3.2)."""

from __future__ import annotations

from typing import Annotated

import typer

Opt = typer.Option


def register(app: typer.Typer) -> None:
    @app.command("slow-passage")
    def slow_passage_cmd(
        alpha0: Annotated[float, Opt("--alpha0", help="start of the ramp (> alpha_c)")] = 0.30,
        rate: Annotated[float, Opt("--rate", help="ramp rate r in alpha(t) = alpha0 - r t")] = 1e-4,
        sigma: Annotated[float, Opt("--sigma", help="additive noise sigma on dV/dt")] = 0.0,
        realizations: Annotated[
            int, Opt("--realizations", help="independent noise realisations")
        ] = 1,
        alpha_min: Annotated[
            float | None,
            Opt("--alpha-min", help="bottom of the ramp (default: below the predicted onset)"),
        ] = None,
        seed: Annotated[
            int, Opt("--seed", help="master seed (realisation k uses stream (seed, k))")
        ] = 0,
        threshold: Annotated[
            float, Opt("--threshold", help="block-amplitude threshold of the onset criterion")
        ] = 1e-2,
        window: Annotated[
            float, Opt("--window", help="block length (time units) of the onset criterion")
        ] = 30.0,
        k: Annotated[
            int, Opt("--k", help="consecutive blocks that make an oscillation sustained")
        ] = 3,
        as_json: Annotated[bool, Opt("--json", help="print one JSON object")] = False,
    ) -> None:
        """Ramp alpha down from alpha0 at rate r and back up (RampDownUp), starting at the fixed point;
        report alpha_c, the observed onset per realisation, the Eq. (7) prediction and the offset."""
        from ..analysis.onset import OnsetCriterion
        from ..experiments.slow_passage import run_slow_passage
        from ..params import NoiseParams
        from .common import emit_json

        NoiseParams(sigma=sigma)  # validates sigma
        crit = OnsetCriterion(window=window, threshold=threshold, k=k)
        out = run_slow_passage(
            alpha0, rate, sigma, realizations, alpha_min=alpha_min, seed=seed, criterion=crit
        )
        if as_json:
            emit_json(out)
        else:
            typer.echo(
                f"alpha_c = {out['alpha_c']:.6f}; alpha_onset = {out['alpha_onset']}; "
                f"Eq. (7) predicts {out['alpha_onset_predicted']:.6f}; alpha_offset = {out['alpha_offset']:.6f}"
            )
