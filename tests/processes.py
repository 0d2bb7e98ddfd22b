"""Helpers of the tests that start and stop real processes (CLI runs, Dask schedulers and
workers): start with the output to a log, stop a process group, a free local port, waiting."""

import os
import signal
import socket
import subprocess
import time
from pathlib import Path


def start(args, log_path: Path, env=None):
    """Start ``args`` in its own session with stdout and stderr to ``log_path``."""
    log = open(log_path, "w")
    proc = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
                            env=env)
    log.close()
    return proc


def stop(proc, sig=signal.SIGKILL):
    """Send ``sig`` to the process group of ``proc`` if it still runs, and reap it."""
    if proc.poll() is None:
        os.killpg(proc.pid, sig)
    proc.wait(timeout=60)


def free_port() -> int:
    """A TCP port on 127.0.0.1 that is free now."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def wait_for(condition, timeout: float, proc=None, what: str = "condition"):
    """Poll ``condition()`` until it is true (returned) or ``timeout`` [s] passes; fail early
    when ``proc`` ends first."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"process ended (rc {proc.returncode}) before {what}")
        time.sleep(0.01)
    raise AssertionError(f"timed out waiting for {what}")
