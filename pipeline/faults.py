"""Fault injection for railsweep's own tests, in one place. Without these environment variables
nothing here does anything; a user never sets them.

- ``RAILSWEEP_FAULT=kill-at:POINT``: :func:`kill_at` SIGKILLs the process when it reaches POINT,
  one of :data:`KILL_POINTS` (steps of store creation, replacement and growth in
  :mod:`.store`), so a test can show that a run killed there leaves no half-made store.
- ``RAILSWEEP_TEST_HOLD_DIR=DIR``: :func:`hold_batch` makes a batch of study NAME wait before it
  writes while the file DIR/NAME exists (at most :data:`HOLD_MAX_S`), and leaves
  DIR/NAME.BATCH.STAGE files so a test can see where each batch is (interruptions, orphaned
  batches, a second run on a store being written).
"""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

FAULT_ENV = "RAILSWEEP_FAULT"
HOLD_ENV = "RAILSWEEP_TEST_HOLD_DIR"
HOLD_MAX_S = 120.0
KILL_POINTS = ("template-written", "store-renamed", "old-store-renamed-for-deletion",
               "grown-template-written", "old-store-moved")


def kill_at(point: str) -> None:
    """SIGKILL this process if ``RAILSWEEP_FAULT`` is ``kill-at:POINT``."""
    if point not in KILL_POINTS:
        raise ValueError(f"fault point {point!r}: accepted: {', '.join(KILL_POINTS)}")
    if os.environ.get(FAULT_ENV, "") == f"kill-at:{point}":
        os.kill(os.getpid(), signal.SIGKILL)


def hold_batch(study_name: str, batch: int, stage: str) -> None:
    """Mark ``DIR/NAME.BATCH.STAGE``; at the stage "waiting", wait while ``DIR/NAME`` exists."""
    directory = os.environ.get(HOLD_ENV)
    if not directory:
        return
    hold = Path(directory) / study_name
    (Path(directory) / f"{study_name}.{batch}.{stage}").touch()
    deadline = time.monotonic() + HOLD_MAX_S
    while stage == "waiting" and hold.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
