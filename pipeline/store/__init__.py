"""The study's Zarr store (through xarray): template, per-batch region writes, resume state.

Layout (``xr.open_zarr(path)`` opens it):

* dims: the run grid's dims (sweep axes in file order, ``sample`` for Sobol studies,
  ``realisation``), plus ``wheel``, on two rails ``rail``, in a ``[model.lateral]`` study
  ``wheelset`` and, with histories, ``time``: the results' own dims only
  (``ds.to_dataframe()`` of the per-run summaries has one row per run). Every dim has a
  coordinate with ``units`` and ``long_name``; ``speed_kmh`` also carries ``speed`` [m/s];
  ``sample`` carries one coordinate per uncertain parameter (its sampled values); ``wheel``
  carries ``wheel_offset`` [m]. No MultiIndex.
* per-run summaries (grid dims): ``dynamic_amplification``, ``min_contact_force``,
  ``unloading_ratio``, ``contact_loss_time`` (extreme over the wheels) and the same four with
  the ``wheel`` dim (``*_per_wheel``), ``static_wheel_load`` (grid, wheel), ``max_pad_force``,
  ``max_sleeper_displacement``, ``max_ballast_force``; on a two-rail track also the rail-seat
  maxima per rail (``RAIL_SUMMARIES``, dims grid + ``rail`` = left, right) and the ``wheel``
  dim's ``wheel_rail`` coordinate; a ``[model.lateral]`` study also has the lateral run's
  summaries (``LATERAL_SCALAR_SUMMARIES`` on the grid, ``LATERAL_WHEEL_SUMMARIES`` with
  ``wheel``, ``LATERAL_WHEELSET_SUMMARIES`` with a ``wheelset`` dim, its coordinates
  ``wheelset`` and ``wheelset_offset`` [m]); ``status`` (int8: 0 ok, > 0 failure code,
  -1 not run; codes in ``flag_values`` / ``flag_meanings`` (CF words) and, in words, in the
  ``failure_reasons`` attr).
* optional histories (grid dims, time, wheel), resampled to ``outputs.history_dt``.
* ``run_warnings`` (grid dims, int8 bit flags, 0 none): an ok run whose numbers are physically
  implausible (``WARNING_FLAGS``: a wheel out of contact for most of the window, a DAF above
  the sanity bound; computed by ``run.plausibility`` from the run's summaries).
* the ``bookkeeping`` group (not opened by ``xr.open_zarr(path)``, which reads the root group's
  arrays only): ``batch_done(batch)`` int8, 1 once a batch's data are written (written after
  the data); :func:`read_batch_done` reads it. A store written before the group existed (its
  ``batch_done`` and ``batch`` coordinate in the root) is read as it is and moved to this
  layout by the next ``railsweep run`` that takes it (:func:`move_bookkeeping`).
* attrs: ``study`` (canonical JSON of the parsed study), ``study_hash`` (of the definition),
  ``identity`` / ``identity_hash`` (JSON of what the results depend on: the definition, the
  resolved model - every value of the preset track, vehicle and PSDs after the overrides -,
  ``railsweep_version`` and ``kernel_version``; ``identity.identity``), ``study_name``,
  ``railsweep_version``, ``kernel_version`` (the deliberate
  ``railsweep.kernels.numerics.NUMERICS_VERSION``, not a hash of the sources: a docstring edit
  does not refuse a resume), ``batch_chunks`` / ``batch_dims`` (the batch = chunk shape),
  ``failure_reasons`` (JSON code table), ``realisation_role``,
  ``sobol_problem`` (JSON SALib problem, sensitivity studies only; ``sensitivity_method``
  sobol, morris or latin), ``Conventions``, and the run log
  (``LOG_ATTRS``, not data: never compared): ``history`` (CF: one line per ``railsweep run``
  invocation) and ``run_log`` (JSON list of {started, finished, wall_time_s, runs_computed,
  runs_total, railsweep_version, workers, scheduler, outcome, study_warnings}: the study
  file's warning lines, also counted on the history line).

Identity (:func:`growth_of`): a run on an existing store compares identities field by field.
Equal: resume. Only ``monte_carlo.realisations`` larger and/or the speed list extended after
its existing values: the store grows (:func:`grow`). Anything else: refused, naming every
differing field with its old and new value.

Whole or absent: a template is written to ``.NAME.partial-TOKEN`` beside the store and renamed
into place; a grown store is built beside the old one (the old chunks hard-linked), then
swapped in by two renames; ``--fresh`` renames the old store to ``.NAME.deleting-TOKEN`` before
deleting it. The next run (holding the lock) removes leftovers and puts back a store moved
aside by a killed growth (:func:`recover`). Every data chunk is zstd-compressed with its frame
checksum (``CHUNK_CHECKSUM``), so a flipped bit fails the decode instead of reading as a number.

Chunks: per-run variables are chunked exactly by the batch shape along the grid dims (whole
``wheel`` and ``time``), so each batch writes one chunk per variable and no two batches share a
chunk; ``bookkeeping/batch_done`` has one chunk per batch. Files: a variable whose batch
chunk is small (the summaries, ``status``, ``run_warnings``, ``batch_done``: bytes per batch) keeps the
chunks of many batches in one Zarr v3 shard (:func:`shard_shape`: whole batches up to
``SHARD_BYTES`` uncompressed, so a study of up to ~100 000 runs has one file per such
variable); histories, whose batch chunk is already large, are not sharded. A batch still
writes exactly its own chunks, every one of them, one that holds only fill values too (a summary
NaN by definition: zarr would leave it out, and :func:`damaged_batches` takes a missing chunk for
a lost one), but writing a chunk rewrites its shard, so writes take turns
under :func:`write_lock` (studies/quick.toml, 300 runs in 30 batches: 636 files, 135 kB of
data, 4.9 MB on disk in 4 kB blocks with one file per chunk; 56 files, 170 kB, 0.7 MB with
shards, the shards' chunk indexes being the extra bytes). A damaged shard file damages every batch with data in it: all of them are rerun. The
template is written once with ``compute=False`` (coordinates and metadata, consolidated);
batches only write data (``region=...``, no metadata change), so the consolidated metadata
stays valid. Stores written before sharding (one file per chunk) are read, resumed and grown
as they are.

Writer lock: one ``railsweep run`` writes a store at a time. It holds ``STORE.lock`` (a file
next to the store, holding pid, host and start time) with an exclusive ``flock`` for the whole
run, taken and released through ``filelock`` (which neither truncates nor writes the file: the
record is railsweep's, :mod:`.lock`); the kernel drops the flock when the process dies, so the
lock of a killed run is stale and the next run takes it over (with a note naming the dead pid).
A lock file naming another host is never taken over: flock is not shared by every network file
system.

Writes belong to one run: the lock file also holds the run's random ``token``. A batch writes
only while it holds the write lock (:func:`write_lock`) and has checked, under it, that the lock
file still holds its token and the store its study hash (:func:`_check_owner`); otherwise its
results are discarded (:class:`StaleBatch`). That check is the fence: a run taking the store
writes its own token and then takes the write lock once, waiting at most ``WRITE_DRAIN_S`` for
a write of an earlier run that still holds it (and refusing in one line, naming the pid, when
it is held longer: a stopped worker); a run ending (normally, interrupted or failing) revokes its
token and then waits, at most as long, for the write lock. So no batch of a finished run (still
running on an external cluster, stalled, stopped and resumed) can write into the store of the
next one. The lock files are opened without following symbolic links and must be regular files
of railsweep's own (:func:`check_own_file`).

Consistency (:func:`verify`): a batch marked done holds a status >= 0 for every run, finite
summaries for the ok runs and NaN for the failed ones; a batch not marked done holds nothing
(status -1, every value the NaN fill). A batch whose write fails removes what it wrote, so a
full disk or an unwritable chunk leaves the batch "not run", never half there and marked done.
Every variable the study needs must be present. Damage (:func:`damaged_batches`, checked by
every ``railsweep run`` before it computes anything): a done batch whose chunk files are missing
or do not decode is reset and rerun. ``verify`` and ``progress`` read around damaged chunks and
never raise.
"""

from __future__ import annotations

from .. import package_version
from ..errors import StoreError
from ..variables import (LATERAL_SCALAR_SUMMARIES, LATERAL_WHEEL_SUMMARIES,
                         LATERAL_WHEELSET_SUMMARIES, RAIL_SUMMARIES, SCALAR_SUMMARIES,
                         WHEEL_SUMMARIES)
from . import layout, lifecycle, lock, repair, writes  # the submodules (verify: the function)
from .layout import (BATCH_DONE, BOOKKEEPING, CHUNK_CHECKSUM, DAF_ABOVE_BOUND, INVALID_PARAMETERS,
                     LATERAL_FAILED, LOG_ATTRS, NOT_RUN, OK, OUT_OF_CONTACT, PIPELINE_REASONS, RUN_EXCEPTION,
                     SHARD_BYTES, WARNING_FLAGS, batch_done_path, bookkeeping, cf_flag_meanings,
                     chunk_file_path, describe_error, has_foot_section, history_time, nominal_rails,
                     nominal_vehicle, nominal_wheelsets, quiet_warnings, read_batch_done,
                     shard_shape, status_reasons, store_encoding, summaries_of, template,
                     write_template_to)
from .lock import (LOCK_KEYS, StoreLock, WRITE_DRAIN_S, check_own_file, lock_holder, lock_path,
                   read_lock_info, write_lock, write_lock_path)
from .repair import (attr_repairs, broken_shards, coordinate_problems, damaged_batches,
                     mark_not_done, missing_metadata, repair_structure, reset_region,
                     structure_damage, template_store, variable_dims)
from .lifecycle import (VIRTUAL_FILE_SYSTEMS, append_run_log, check_compatible, check_store_path,
                        create, create_aside, grow, growth_of, install, is_railsweep_store,
                        kept_batches, leftovers, looks_like_store, move_bookkeeping, open_store,
                        recover, remove, root_attrs, root_metadata_problem, stored_space,
                        update_attrs)
from .writes import (BatchWriteError, StaleBatch, completed_batches, write_batch)
from .verify import (IN_MEMORY_VALUES, expected_variables, progress, quick_status, verify)

# the store's API: what its modules define, and the names its callers read from it
__all__ = [
    "package_version", "StoreError", "RAIL_SUMMARIES", "SCALAR_SUMMARIES", "WHEEL_SUMMARIES",
    "LATERAL_SCALAR_SUMMARIES", "LATERAL_WHEEL_SUMMARIES", "LATERAL_WHEELSET_SUMMARIES",
    "LATERAL_FAILED", "summaries_of", "nominal_wheelsets",
    "layout", "lifecycle", "lock", "repair", "writes", "BATCH_DONE", "BOOKKEEPING",
    "CHUNK_CHECKSUM", "DAF_ABOVE_BOUND", "INVALID_PARAMETERS", "LOG_ATTRS", "NOT_RUN", "OK",
    "OUT_OF_CONTACT", "PIPELINE_REASONS", "RUN_EXCEPTION", "SHARD_BYTES", "WARNING_FLAGS",
    "batch_done_path", "bookkeeping", "cf_flag_meanings", "chunk_file_path", "describe_error",
    "has_foot_section", "history_time", "nominal_rails", "nominal_vehicle", "quiet_warnings",
    "read_batch_done", "shard_shape", "status_reasons", "store_encoding", "template",
    "write_template_to", "LOCK_KEYS", "StoreLock", "WRITE_DRAIN_S", "lock_holder", "lock_path",
    "check_own_file", "read_lock_info", "write_lock", "write_lock_path", "attr_repairs",
    "broken_shards", "coordinate_problems", "damaged_batches", "mark_not_done", "missing_metadata",
    "repair_structure", "reset_region", "structure_damage", "template_store", "variable_dims",
    "VIRTUAL_FILE_SYSTEMS", "append_run_log", "check_compatible", "check_store_path", "create",
    "create_aside", "grow", "growth_of", "install", "is_railsweep_store", "kept_batches",
    "leftovers", "looks_like_store", "move_bookkeeping", "open_store", "recover", "remove",
    "root_attrs", "root_metadata_problem", "stored_space", "update_attrs", "BatchWriteError",
    "StaleBatch", "completed_batches", "write_batch", "IN_MEMORY_VALUES", "expected_variables",
    "progress", "quick_status", "verify",
]
