"""Dask worker preload of ``railsweep run``'s LocalCluster: Ctrl-C silences the workers.

Ctrl-C in a terminal reaches every process of its group. The ``railsweep run`` process
handles it (keeps the completed batches, closes the cluster, prints one line), so a worker
must neither die of it with a traceback nor log the closing cluster (lost heartbeats,
cancelled tasks) while the nanny shuts it down: on SIGINT it only turns its logging off.
"""

import logging
import signal
import threading

QUIET_LOGGERS = ("distributed", "tornado", "asyncio")


def _silence(signum, frame) -> None:
    for name in QUIET_LOGGERS:
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)


def dask_setup(worker) -> None:
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, _silence)
    # tasks cancelled when the cluster closes after Ctrl-C: not news for the user
    logging.getLogger("distributed.worker.state_machine").setLevel(logging.ERROR)
