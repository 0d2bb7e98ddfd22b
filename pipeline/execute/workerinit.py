"""Dask worker preload of ``railsweep run``'s LocalCluster: Ctrl-C silences the workers, and
each worker imports what a batch needs while the cluster starts.

Ctrl-C in a terminal reaches every process of its group. The ``railsweep run`` process
handles it (keeps the completed batches, closes the cluster, prints one line), so a worker
must neither die of it with a traceback nor log the closing cluster (lost heartbeats,
cancelled tasks) while the nanny shuts it down: on SIGINT it only turns its logging off, as
:func:`silence` does when the command closes the cluster after a run.

Imports (``BATCH_MODULES``: the pipeline task, the kernels with NumPy, SciPy, Numba and
xarray, Zarr) take seconds per worker process. Made here, at worker start, they overlap the
``railsweep run`` process's own warm-up and store creation instead of delaying the first
batch. Nothing is compiled or loaded from Numba's cache here (the command warms the cache
first; a worker runs a kernel only in a task).

Exit: a worker process that closed normally (the nanny asked it to: ``dask_teardown`` ran) ends
with ``os._exit(0)`` as soon as the interpreter starts to exit, skipping the teardown of the
interpreter (with NumPy, SciPy, Numba and xarray loaded it takes seconds on a busy machine,
and the cluster's close waits for it). A worker that dies otherwise exits as before.
"""

import atexit
import importlib
import logging
import os
import signal
import sys
import threading

_closed = False

BATCH_MODULES = ("railsweep.pipeline.execute.run", "railsweep.pipeline.build",
                 "railsweep.kernels.simulation", "railsweep.kernels.batched", "xarray", "zarr")

QUIET_LOGGERS = ("distributed", "tornado", "asyncio")


def silence() -> None:
    """Turn this worker's distributed logging off: ``railsweep run`` calls it on every worker of
    its LocalCluster (``Client.run``) right before closing the cluster, so the comms the close
    breaks (a heartbeat to the closing scheduler) log no traceback."""
    for name in QUIET_LOGGERS:
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)


def _silence(signum, frame) -> None:
    silence()


def dask_setup(worker) -> None:
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, _silence)
    # tasks cancelled when the cluster closes after Ctrl-C: not news for the user
    logging.getLogger("distributed.worker.state_machine").setLevel(logging.ERROR)
    for name in BATCH_MODULES:
        try:
            importlib.import_module(name)
        except Exception:   # noqa: BLE001 - the task then imports it and reports what fails
            pass


def _exit_at_once() -> None:
    if _closed:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except Exception:   # noqa: BLE001 - a closed stream: nothing to flush
                pass
        logging.shutdown()
        os._exit(0)


def dask_teardown(worker) -> None:
    """The worker is closing normally: end its process without the interpreter's teardown
    (registered last, so it runs before the other exit handlers)."""
    global _closed
    _closed = True
    atexit.register(_exit_at_once)
