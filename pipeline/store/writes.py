"""Fenced writes: one batch's results written into its region while the run's lock token still
holds the store, its batch_done entry set last.

Part of :mod:`railsweep.pipeline.store` (its docstring describes the store as a whole)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import StoreError
from ..space import RunSpace
from ..spec import StudySpec
from .layout import BATCH_DONE, describe_error, read_batch_done
from .lifecycle import open_store, root_attrs, stored_space
from .lock import lock_path, read_lock_info, write_lock
from .repair import reset_region, variable_dims


class BatchWriteError(RuntimeError):
    """A batch could not be written; its region was reset to "not run" (one-line message)."""


def completed_batches(path) -> np.ndarray:
    """Boolean mask of the batches whose data are written."""
    ds = open_store(path)
    return read_batch_done(path, stored_space(ds, StudySpec.from_json(ds.attrs["study"])).n_batches)


class StaleBatch(RuntimeError):
    """A batch of a run that no longer owns the store: its results are discarded, not written."""


def _check_owner(path: Path, batch: int, study_hash: str, token: str) -> None:
    """The fence of a batch write, checked under :func:`write_lock` right before the write:
    the lock file still carries the run's token and the store the study's hash; otherwise
    StaleBatch and nothing is written. A run taking the store over writes its own token first
    and then takes the write lock once (:meth:`StoreLock.acquire`), and a run ending revokes
    its token before it takes the write lock (:meth:`StoreLock.release`): a batch of a run
    that no longer owns the store either sees that (and discards its results) or is still
    writing, and then holds the write lock those steps wait for."""
    info = read_lock_info(lock_path(path))
    reason = None
    if info.get("token") != token:
        reason = "the run that made it is over (another run or none holds the store)"
    elif root_attrs(path).get("study_hash") != study_hash:
        reason = "the store belongs to another study now"
    if reason is not None:
        raise StaleBatch(f"batch {batch}: not written to {path}: {reason}; its results are "
                         f"discarded")


def write_batch(path, space: RunSpace, batch: int, values: dict, study_hash: str | None = None,
                token: str | None = None) -> None:
    """Write one batch's arrays into its own region, then mark the batch done.

    values: variable name -> array of the batch block's shape (plus wheel / time dims).
    With ``token`` (the run's, from its :class:`StoreLock`) and ``study_hash``, the write only
    happens while that run holds the store and the store is that study's, checked under the
    write lock right before the write (:func:`_check_owner`); otherwise :class:`StaleBatch`
    and nothing is written.
    If any write fails (full disk, unwritable chunk, ...), the region is reset to "not run"
    (under the same hold of the write lock) and :class:`BatchWriteError` says why;
    ``batch_done`` stays 0.
    """
    import xarray as xr
    import zarr
    path = Path(path)
    region = space.batch_region(batch)
    data = {name: (variable_dims(space, name), array) for name, array in values.items()}
    if token is not None:   # a batch of a run that is over leaves not even a write-lock file
        _check_owner(path, batch, study_hash, token)
    try:
        lock = write_lock(path)
        lock.__enter__()
    except (OSError, StoreError) as error:   # e.g. a full disk: the batch cannot be written
        cause = str(error) if isinstance(error, StoreError) else describe_error(error)
        raise BatchWriteError(f"batch {batch}: cannot write to {path}: {cause}; the batch is "
                              f"not marked done (nothing was written)") from None
    try:
        if token is not None:
            _check_owner(path, batch, study_hash, token)
        try:
            # every chunk of the batch written, one of fill values too (a summary that is NaN by
            # definition): damaged_batches takes a missing chunk for a lost one
            xr.Dataset(data).to_zarr(path, region=region, consolidated=False, write_empty_chunks=True)
            zarr.open_array(path / BATCH_DONE, mode="r+")[batch] = 1
        except Exception as error:   # noqa: BLE001 - any failed write: undo, then say why
            cause = describe_error(error)
            try:
                reset_region(path, space, batch, locked=True)
                undone = "its partial data removed"
            except Exception as undo_error:   # noqa: BLE001
                undone = (f"its partial data could not be removed "
                          f"({describe_error(undo_error)}); rerun `railsweep run` to rewrite it")
            raise BatchWriteError(f"batch {batch}: cannot write to {path}: {cause}; the batch "
                                  f"is not marked done, {undone}") from None
    finally:
        lock.__exit__(None, None, None)
