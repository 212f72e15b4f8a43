"""Setting up the workers of a Dask cluster: Numba's settings, and the compile notice.

:func:`install` registers :class:`WorkerSetup` on the client's cluster (on the workers there are
and on any that join) and subscribes the client to the workers' compile notices.

Numba's settings
    A worker process started by a nanny imports its parent's main module first (``spawn``): for
    the ``myometrium`` command that script imports Numba, which reads its ``NUMBA_*`` settings then,
    before the nanny has put the worker's environment in place (the LocalCluster's one thread a
    worker, ``runtime.executors``). Numba reads the environment again at its next compilation and
    refuses a ``NUMBA_NUM_THREADS`` that differs from the thread pool it has started ("Cannot set
    NUMBA_NUM_THREADS to a different value once the threads have been launched"), so with a cold
    cache every task failed. The plugin has Numba read its settings again when the worker starts,
    before any task, as the local pool's initializer does.

The compile notice (:mod:`.jitnotice`)
    The plugin installs the notice's listener in the worker; there the notice is logged as a Dask
    event on :data:`TOPIC` (``Worker.log_event``, safe from the task's thread), which the scheduler
    passes to every client subscribed to it. The client's handler hands it to
    :func:`.jitnotice.forward`: one line for the run, as for the local pool, whichever worker
    compiles first. Events travel worker -> scheduler -> client beside the tasks' results, so the
    notice arrives within a moment of the compilation's start, not at an exact point of the run.

On a cluster the plugin stays registered until the cluster closes; its listener only reacts to the
compilation of this package's functions.

Imported only when the Dask executor is used (it imports ``distributed``).
"""

from __future__ import annotations

from distributed import WorkerPlugin

from .jitnotice import announce_compilation, forward

__all__ = ["TOPIC", "WorkerSetup", "install"]

#: The Dask event topic the workers' compile notices are logged on.
TOPIC = "myometrium-compile-notice"


class WorkerSetup(WorkerPlugin):
    """Run in each worker at its start: Numba re-reads its settings; the compile notice is logged on
    :data:`TOPIC`."""

    name = "myometrium-worker-setup"
    idempotent = True  # registered once per cluster, however many clients install it

    def setup(self, worker) -> None:
        from numba.core import config

        try:
            config.reload_config()
        except RuntimeError:  # the worker's thread pool is already running: leave its settings
            pass
        announce_compilation(lambda message: worker.log_event(TOPIC, message))


def _on_event(event) -> None:
    _, message = event  # (timestamp, message)
    forward(message)


def install(client) -> None:
    """Register :class:`WorkerSetup` on ``client``'s cluster and pass the workers' compile notices
    on to this process (:func:`.jitnotice.forward`)."""
    client.subscribe_topic(TOPIC, _on_event)
    client.register_plugin(WorkerSetup())
