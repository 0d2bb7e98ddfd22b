"""Ctrl-C and a quiet shutdown of ``railsweep run``.

One Ctrl-C ends a run with one line (:func:`interrupted_line`): the SIGINT handler
(:func:`interrupt_quietly`) silences Dask's shutdown warnings and sets :data:`INTERRUPTED`,
which the run's waits also look at; the LocalCluster's workers ignore SIGINT through their
preload (:data:`WORKER_PRELOAD`). The cluster's close is quiet too (:func:`quiet_close`).
Imports no Dask at module level: a run that starts no cluster never loads it.
"""

from __future__ import annotations

import contextlib
import logging
import threading
from pathlib import Path
from typing import TYPE_CHECKING

from .. import store as _store
from ..space import RunSpace

if TYPE_CHECKING:
    from ..spec import StudySpec

QUIET_LOGGERS = ("distributed", "tornado", "asyncio", "bokeh")


WORKER_PRELOAD = "railsweep.pipeline.execute.workerinit"


class _DropStillAlive:
    """Logging filter: the nanny's "Worker process still alive after ... killing" when a
    busy worker takes a few seconds to close (the study's results are already stored)."""

    @staticmethod
    def filter(record) -> bool:
        return not str(record.msg).startswith("Worker process still alive")


@contextlib.contextmanager
def quiet_worker_config():
    """Context of ``railsweep run``: the nanny's "still alive" warning is dropped. (The
    LocalCluster's workers ignore SIGINT through their preload WORKER_PRELOAD, which
    ``run.local_cluster`` gives them.) Loads no Dask: a run that starts no cluster never
    does."""
    nanny = logging.getLogger("distributed.nanny")
    nanny.addFilter(_DropStillAlive)
    try:
        yield
    finally:
        nanny.removeFilter(_DropStillAlive)


@contextlib.contextmanager
def quiet_close():
    """Context of the cluster's close (``run.close_cluster``): the QUIET_LOGGERS of this
    process log nothing (a comm broken by the close is not news: the results are stored),
    and get their levels back after it."""
    loggers = [logging.getLogger(name) for name in QUIET_LOGGERS]
    levels = [logger.level for logger in loggers]
    for logger in loggers:
        logger.setLevel(logging.CRITICAL + 1)
    try:
        yield
    finally:
        for logger, level in zip(loggers, levels):
            logger.setLevel(level)


# Set by the SIGINT handler. The interpreter drops an exception raised inside a gc callback
# (it prints "Exception ignored in: gc callback"), and Dask runs gc callbacks in the main
# thread: a KeyboardInterrupt raised there is lost. The run's waits look at this flag too
# (run.wait_for, the batch loop, the worker watchdog), so one Ctrl-C always ends it.
INTERRUPTED = threading.Event()


def interrupt_quietly(signum, frame):
    """SIGINT handler of ``railsweep run``: silence Dask's shutdown warnings (workers "still
    alive", lost connections), set :data:`INTERRUPTED` and unwind as KeyboardInterrupt."""
    INTERRUPTED.set()
    for name in QUIET_LOGGERS:
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)
    raise KeyboardInterrupt


def interrupted_line(study: StudySpec) -> str:
    """``interrupted: N of M runs kept in STORE; run again to resume``."""
    path = Path(study.store)
    total = RunSpace(study).size
    import dask
    try:
        with dask.config.set(scheduler="synchronous"):   # the study's client is closed
            info = _store.progress(_store.open_store(path), path)
    except Exception:   # noqa: BLE001 - no store yet, or one being replaced
        return f"interrupted: 0 of {total} runs kept (no store at {path}); run again to start"
    return (f"interrupted: {info['runs_done']} of {info['runs_total']} runs kept in {path}; "
            f"run again to resume")
