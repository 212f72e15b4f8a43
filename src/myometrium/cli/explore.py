"""``myometrium explore``: the browser explorer on a local Bokeh server."""

from __future__ import annotations

import sys
from typing import Annotated

import typer

Opt = typer.Option


def register(app: typer.Typer) -> None:
    @app.command("explore")
    def explore_cmd(
        host: Annotated[str, Opt("--host", help="address to bind; anything but loopback (127.0.0.1, ::1, localhost) needs --allow-remote")] = "127.0.0.1",
        port: Annotated[int, Opt("--port", help="TCP port (0: any free port)")] = 5006,
        allow_remote: Annotated[bool, Opt("--allow-remote", help="allow binding a non-loopback address: whoever reaches it can run simulations on this machine")] = False,
        L: Annotated[int | None, Opt("--L", help="initial lattice side")] = None,
        show: Annotated[bool, Opt("--show/--no-show", help="open the page in the default browser")] = False,
        threads: Annotated[int, Opt("--threads", help="Numba threads for the simulation (one lattice: 1 is fastest for short frames)")] = 1,
    ) -> None:
        """Start the explorer (a local web page) and print its URL; Ctrl-C stops it.

        Sliders and fields for D, n_c, alpha, sigma, f, L, seed, gamma, V_T, dt and a withdrawal
        time; the pathways (D(t) and sigma(t) ramps, the control released uniformly or as a
        front, the noise's correlation length); the closed loop (the sentinel's theta, kappa, w,
        refractory time, metric, subset); presets for the paper's cases and the pathways; the
        lattice's V live, play / pause / step; traces of f_o, mu_bar, the rolling power, D(t),
        sigma(t), the controlled fraction, alpha(t) with its pulses and tau_K; click a site for
        its V(t)."""
        from ..app.server import presets, serve

        initial = None
        if L is not None:
            initial = presets()["Fig. 2b: uncontrolled (alpha = 0)"].replace(L=L)

        def announce(url: str) -> None:
            print(f"myometrium explorer at {url} (Ctrl-C stops it)", flush=True)
            sys.stdout.flush()

        serve(host, port, allow_remote=allow_remote, initial=initial, announce=announce, show=show,
              threads=threads)
