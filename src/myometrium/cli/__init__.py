"""Command-line interface: a thin typer app over the package.

Each command group lives in its own module of this package and is registered below. Errors of the
package (:class:`myometrium.errors.MyometriumError`) and bad options become one line on stderr and
exit status 2, with no partial result written.
"""

from __future__ import annotations

import sys

import typer

try:  # typer >= 0.20 vendors click as typer._click
    from typer._click import exceptions as _cexc
except ImportError:  # pragma: no cover - older typer
    from click import exceptions as _cexc

from ..errors import MyometriumError

app = typer.Typer(
    name="myometrium",
    help="Simulate and analyse the pregnant uterus as a lattice of excitable cells under sparse control.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _register() -> None:
    # one line per command module; each module defines `register(app)`
    from . import simulate as _simulate

    _simulate.register(app)
    from . import slow_passage as _slow_passage

    _slow_passage.register(app)
    from . import phase_boundary as _phase_boundary

    _phase_boundary.register(app)
    from . import reproduce as _reproduce

    _reproduce.register(app)
    from . import ews as _ews

    _ews.register(app)
    from . import cell as _cell

    _cell.register(app)
    from . import noise as _noise

    _noise.register(app)
    from . import ehg as _ehg

    _ehg.register(app)
    from . import animate as _animate

    _animate.register(app)
    from . import explore as _explore

    _explore.register(app)
    from . import stability as _stability

    _stability.register(app)
    from . import closed_loop as _closed_loop

    _closed_loop.register(app)
    from . import optimal_gain as _optimal_gain

    _optimal_gain.register(app)
    from . import pathway as _pathway

    _pathway.register(app)
    from . import store as _store

    _store.register(app)


_register()


def _notice(msg: str) -> None:
    print(f"myometrium: {msg}", file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    """Console-script entry point."""
    from ..runtime.jitnotice import announce_compilation

    announce_compilation(_notice)  # one line on stderr if the kernels must be compiled, not loaded
    try:
        rv = app(args=argv, standalone_mode=False)
    except typer.Abort:
        print("aborted", file=sys.stderr)
        return 130
    except _cexc.ClickException as exc:  # unknown option, bad value, ...
        print(f"error: {exc.format_message()}", file=sys.stderr)
        return 2
    except MyometriumError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except typer.Exit as exc:
        return int(getattr(exc, "exit_code", 0) or 0)
    return rv if isinstance(rv, int) else 0
