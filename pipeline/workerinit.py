"""Dask worker preload of ``railsweep run``'s LocalCluster: workers ignore SIGINT.

Ctrl-C in a terminal reaches every process of its group; the ``railsweep run`` process
handles it (keeps the completed batches, closes the cluster, prints one line), so the
workers must not die of it on their own with a traceback each.
"""

import logging
import signal
import threading


def dask_setup(worker) -> None:
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    # tasks cancelled when the cluster closes after Ctrl-C: not news for the user
    logging.getLogger("distributed.worker.state_machine").setLevel(logging.ERROR)
