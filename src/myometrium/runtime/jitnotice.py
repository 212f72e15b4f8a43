"""A one-line notice when the package's compiled kernels are being compiled, not loaded.

The kernels are compiled by Numba on their first use after an install, an upgrade or an edit of the
physics, and cached on disk afterwards (``_jitcache``). That first compilation takes from ~50 s (one
``simulate`` on the development VM) to a few minutes, during which a run shows no progress; without
a word it looks like a hang. So the command line installs :func:`announce_compilation`, which
listens for Numba's ``numba:compile`` event. Numba fires that event only on a cache miss, just before it compiles (a kernel loaded from
the cache fires nothing), so the notice appears exactly when compiling starts, once per process.

Worker processes of the local pool (``runtime.executors``) install a listener of their own that
sends the notice to the parent, which passes it on with :func:`forward`: one line for the run,
whether the parent or a worker compiles first. Dask workers do the same through a worker plugin and
Dask's event topics (``runtime.daskworker``).
"""

from __future__ import annotations

from collections.abc import Callable

from numba.core import event as _event

__all__ = ["MESSAGE", "announce_compilation", "forward"]

MESSAGE = ("compiling the simulation kernels for this machine (first use after an install or an edit "
           "of the physics; up to a few minutes, cached on disk afterwards)")


class _Notice(_event.Listener):
    def __init__(self, emit: Callable[[str], None], package: str):
        self.emit = emit
        self.package = package
        self.said = False

    def say(self, message: str) -> bool:
        """Emit ``message`` unless this process has already given its notice."""
        if self.said:
            return False
        self.said = True
        self.emit(message)
        return True

    def on_start(self, event):
        if self.said:
            return
        d = event.data.get("dispatcher") if isinstance(event.data, dict) else None
        module = getattr(getattr(d, "py_func", None), "__module__", "") or ""
        if module.split(".")[0] == self.package:
            self.say(MESSAGE)

    def on_end(self, event):
        pass


_installed: _Notice | None = None


def announce_compilation(emit: Callable[[str], None], package: str = "myometrium") -> None:
    """Call ``emit(MESSAGE)`` once, when Numba starts compiling a function of ``package`` (its
    top-level module name) in this process. A later call replaces the emitter and the package (one
    listener per process)."""
    global _installed
    if _installed is not None:
        _installed.emit, _installed.package = emit, package
        return
    _installed = _Notice(emit, package)
    _event.register("numba:compile", _installed)


def forward(message: str) -> bool:
    """Emit ``message`` (a notice from a worker process) through this process's notice, if one is
    installed and has not spoken yet; return whether it was emitted."""
    return _installed is not None and _installed.say(message)
