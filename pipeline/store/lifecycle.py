"""A store's life: its path checked, created beside and installed, opened, checked against a
study's identity, grown (more realisations or speeds, existing runs kept), removed; its root
attributes, run log and the bookkeeping arrays.

Part of :mod:`railsweep.pipeline.store` (its docstring describes the store as a whole)."""

from __future__ import annotations

import json
import os
import re
import shutil
import uuid
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .. import faults
from ..errors import StoreError
from ..identity import describe_differences, growth, identity, identity_differences
from ..space import RunSpace
from ..spec import StudySpec, canonical_json
from .layout import (BATCH_DONE, BOOKKEEPING, LOG_ATTRS, bookkeeping, chunk_file_path,
                     describe_error, history_time, quiet_warnings, read_batch_done, store_encoding,
                     write_template_to)
from .lock import write_lock
from .repair import damaged_batches, repair_structure

if TYPE_CHECKING:   # annotations only: xarray is imported where a dataset is opened
    import xarray as xr


VIRTUAL_FILE_SYSTEMS = ("proc", "sys", "dev")   # kernel interfaces, not places for data


def check_store_path(text, study_file=None) -> Path:
    """The absolute store path of ``outputs.store``, or StoreError naming what is wrong with it
    (a NUL byte, a file system root, a path ending in '.' or '..', a path under /proc, /sys or
    /dev, the study file itself, a path inside another railsweep store)."""
    where = f"outputs.store {str(text)!r}"
    if "\0" in str(text):
        raise StoreError(f"{where}: contains a NUL byte; give a file system path")
    raw = Path(text)
    if raw.name in ("", ".", ".."):
        raise StoreError(f"{where}: names no directory of its own (a root, '.' or '..'); give "
                         f"a path such as results/NAME.zarr")
    path = raw.resolve()
    if path == Path(path.anchor) or path.name in ("", ".", ".."):
        raise StoreError(f"{where}: resolves to {path}, not a directory of its own")
    if len(path.parts) > 1 and path.parts[1] in VIRTUAL_FILE_SYSTEMS:
        raise StoreError(f"{where}: {path} is under /{path.parts[1]}, a kernel interface; cannot "
                         f"create a store there (give a path on a disk)")
    if study_file is not None and path == Path(study_file).resolve():
        raise StoreError(f"{where}: is the study file itself; give a path such as "
                         f"{path.with_suffix('.zarr').name}")
    for parent in path.parents:
        if is_railsweep_store(parent):
            raise StoreError(f"{where}: {path} is inside the railsweep store {parent}; give a "
                             f"path outside it")
    return path


def looks_like_store(path: Path) -> bool:
    """A Zarr store: a directory with root metadata, or of Zarr arrays whose root metadata is
    lost (:func:`root_metadata_problem`)."""
    return path.is_dir() and ((path / "zarr.json").exists() or (path / ".zgroup").exists()
                              or root_metadata_problem(path) is not None)


def _sibling(path: Path, kind: str, token: str) -> Path:
    """A hidden working directory next to the store: ``.NAME.KIND-TOKEN``."""
    return path.with_name(f".{path.name}.{kind}-{token}")


def leftovers(path) -> list:
    """Working directories of earlier runs next to the store (half-made templates, stores
    being replaced or deleted): ``.NAME.KIND-TOKEN`` with the 12 hex digits of a token, so a
    store of another name (``.NAME.partial-old``, say) is never taken for one."""
    path = Path(path)
    if not path.parent.is_dir():
        return []
    pattern = re.compile(re.escape(f".{path.name}.") + r"(partial|replaced|deleting)-"
                         r"[0-9a-f]{12}")
    return sorted(p for p in path.parent.iterdir() if pattern.fullmatch(p.name))


def recover(path) -> list:
    """Under the writer lock: put back a store that a killed growth had moved aside (it is whole:
    growth builds the new store beside it) and delete every other leftover. Returns notes."""
    path = Path(path)
    notes = []
    for leftover in leftovers(path):
        kind = leftover.name[len(path.name) + 2:].split("-", 1)[0]
        if kind == "replaced" and not path.exists():
            os.rename(leftover, path)
            notes.append(f"note: restored {path} from {leftover.name} (a growth of the store was "
                         f"interrupted)")
            continue
        shutil.rmtree(leftover, ignore_errors=True)
        notes.append(f"note: removed {leftover.name} left by an interrupted run")
    return notes


def _write_template(target: Path, space: RunSpace, ident: dict | None) -> None:
    write_template_to(target, space, ident)


def create(path, space: RunSpace, ident: dict | None = None) -> None:
    """Write the template (metadata and coordinates) at ``path``, whole or not at all: it is
    written to a hidden sibling directory and renamed into place (an atomic rename on POSIX),
    so a killed creation leaves no store at ``path``."""
    install(create_aside(path, space, ident), path)


def create_aside(path, space: RunSpace, ident: dict | None = None) -> Path:
    """Write the template of the store ``path`` into a hidden sibling directory
    (``.NAME.partial-TOKEN``) and return that directory; :func:`install` renames it into
    place. Nothing is left behind when the write fails; a killed process's directory is removed
    by the next run's :func:`recover`. ``railsweep run`` writes it while the cluster starts."""
    path = Path(path)
    partial = _sibling(path, "partial", uuid.uuid4().hex[:12])
    try:
        _write_template(partial, space, ident)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    return partial


def install(partial: Path, path) -> None:
    """Rename a template written by :func:`create_aside` into place at ``path`` (which must not
    exist); on failure the template is removed."""
    try:
        faults.kill_at("template-written")
        os.rename(partial, Path(path))
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    faults.kill_at("store-renamed")


def is_railsweep_store(path) -> bool:
    """A Zarr store whose root attributes name a railsweep study."""
    return "study_hash" in root_attrs(path)


def root_attrs(path) -> dict:
    """The root group's attributes, read from its metadata file ({} if unreadable)."""
    path = Path(path)
    for name in ("zarr.json", ".zattrs"):
        try:
            meta = json.loads((path / name).read_text())
        except (OSError, ValueError):
            continue
        if isinstance(meta, dict):
            return meta.get("attributes", meta) if name == "zarr.json" else meta
    return {}


def remove(path, foreign: bool = False) -> None:
    """Delete a store: a railsweep study store, or with ``foreign`` any Zarr store. It is first
    renamed to a hidden sibling, so a killed delete leaves no half store at ``path``."""
    path = Path(path)
    if not path.exists():
        return
    if not looks_like_store(path):
        raise StoreError(f"{path}: exists and is not a Zarr store; not deleting it")
    if not foreign and not is_railsweep_store(path):
        raise StoreError(f"{path}: a Zarr store that railsweep did not write; not deleting it "
                         f"(choose another outputs.store, or add --force to --fresh to delete it)")
    doomed = _sibling(path, "deleting", uuid.uuid4().hex[:12])
    os.rename(path, doomed)
    faults.kill_at("old-store-renamed-for-deletion")
    shutil.rmtree(doomed, ignore_errors=True)


def root_metadata_problem(path) -> str | None:
    """What is wrong with the root metadata file of a directory holding Zarr arrays (missing,
    unreadable, not a group), or None when it reads (or the directory holds no arrays)."""
    path = Path(path)
    if not path.is_dir() or not any((child / "zarr.json").is_file() for child in path.iterdir()
                                    if child.is_dir()):
        return None
    try:
        meta = json.loads((path / "zarr.json").read_text())
    except FileNotFoundError:
        return "missing"
    except (OSError, ValueError) as error:
        return f"unreadable ({describe_error(error)})"
    if not isinstance(meta, dict) or meta.get("node_type") != "group":
        return "not the metadata of a Zarr group"
    return None


def open_store(path) -> xr.Dataset:
    import xarray as xr
    path = Path(path)
    problem = root_metadata_problem(path)
    if problem is not None:
        raise StoreError(f"{path}: the root metadata {path / 'zarr.json'} is {problem}; it holds "
                         f"the study definition, so the chunks left cannot be proven to be "
                         f"any study's: `railsweep run --fresh --force STUDY.toml` rewrites the "
                         f"store (or put back zarr.json from a backup)")
    if not looks_like_store(path):
        raise StoreError(f"{path}: not a Zarr store")
    try:
        return xr.open_zarr(path)
    except Exception as error:   # noqa: BLE001 - any reader failure: the store is unusable
        raise StoreError(f"{path}: cannot open the store ({type(error).__name__}: "
                         f"{' '.join(str(error).split())})") from None


def check_compatible(path, study: StudySpec, ident: dict | None = None) -> xr.Dataset:
    """Open an existing store and refuse it unless it was made by this study (same identity:
    definition, resolved model, railsweep and kernel versions) or by the same study with fewer
    runs (see :func:`growth_of`); the refusal names every field that differs, old and new."""
    ds = open_store(path)
    growth_of(path, ds, study, ident)
    return ds


def growth_of(path, ds: xr.Dataset, study: StudySpec, ident: dict | None = None) -> list:
    """[(field, old, new)] by which the study grows the store ([] when it is the same study);
    StoreError when the store is another study's."""
    if ds.attrs.get("study_hash") is None:
        raise StoreError(f"{path}: a Zarr store that railsweep did not write; choose another "
                         f"outputs.store (or add --force to --fresh to delete it)")
    ident = identity(study) if ident is None else ident
    stored = ds.attrs.get("identity")
    if stored is None:   # a store of an earlier railsweep: only its definition hash is known
        if ds.attrs["study_hash"] != study.hash:
            raise StoreError(f"{path}: made by a different study definition (hash "
                             f"{ds.attrs['study_hash'][:12]} != {study.hash[:12]}); use --fresh "
                             f"to delete and rewrite it")
        raise StoreError(f"{path}: written by railsweep {ds.attrs.get('railsweep_version', '?')}, "
                         f"which did not record the resolved model and kernel version; results "
                         f"cannot be proven comparable: use --fresh to rewrite it")
    try:
        old = json.loads(stored)
    except ValueError:
        raise StoreError(f"{path}: the stored study identity is unreadable; use --fresh to "
                         f"rewrite the store") from None
    if not identity_differences(old, ident):
        return []
    grows, others = growth(old, ident)
    if others:
        raise StoreError(f"{path}: made by a different study definition; differs in "
                         f"{describe_differences(others + grows)}; use --fresh to delete and "
                         f"rewrite it, or another outputs.store")
    return grows


def stored_space(ds: xr.Dataset, study: StudySpec) -> RunSpace:
    """The run space with the store's batch shape (the batch size it was created with)."""
    return RunSpace(study, batch_chunks=tuple(ds.attrs["batch_chunks"]))


def _grid_variables(group, grid: tuple) -> list:
    """Names of the per-run arrays (first dims = the run grid) of an open zarr group."""
    names = []
    for name, array in group.arrays():
        dims = tuple(array.metadata.dimension_names or ()) if hasattr(
            array.metadata, "dimension_names") else tuple(array.attrs.get("_ARRAY_DIMENSIONS", ()))
        if dims[:len(grid)] == grid and len(dims) >= len(grid):
            names.append(name)
    return names


def _same_layout(old_array, new_array) -> bool:
    """Chunk files can be hard-linked from one array to the other: both unsharded, same
    chunks."""
    return (getattr(old_array, "shards", None) is None
            and getattr(new_array, "shards", None) is None
            and tuple(old_array.chunks) == tuple(new_array.chunks))


def kept_batches(old_space: RunSpace, new_space: RunSpace,
                 done_old: np.ndarray) -> tuple[np.ndarray, list]:
    """(done mask of the grown space, [(old batch, new batch, block coords)]): a completed
    batch of the old space is kept when its block has the same region in the grown space (same
    batch shape); one that gains runs (a partial block along a grown dim) is not, and is
    rerun whole. Read-only: :func:`grow` and the dry run of a grown store use it."""
    kept = np.zeros(new_space.n_batches, bool)
    moves = []
    for b in np.flatnonzero(done_old):
        block = np.unravel_index(int(b), old_space.batch_grid)
        nb = int(np.ravel_multi_index(block, new_space.batch_grid))
        if old_space.batch_region(int(b)) == new_space.batch_region(nb):
            kept[nb] = True
            moves.append((int(b), nb, tuple(int(c) for c in block)))
    return kept, moves


def grow(path, study: StudySpec, ident: dict, grows: list) -> tuple[RunSpace, np.ndarray, list]:
    """Grow a store to a study with more realisations or speeds (``growth_of``): a new store
    with the new grid is built beside it (template, then every chunk of each kept batch
    hard-linked from the old store: the existing runs stay bit-identical), then swapped in by
    two renames. A kept batch is one whose region is unchanged; a batch that gains runs (a
    partial block along a grown dim) is rerun whole. Returns (new space, done mask, notes)."""
    import zarr
    path = Path(path)
    ds = open_store(path)
    old_study = StudySpec.from_json(ds.attrs["study"])
    old_space = stored_space(ds, old_study)
    new_space = RunSpace(study, batch_chunks=old_space.chunks)
    old_time, new_time = history_time(old_study), history_time(study)
    if (old_time is None) != (new_time is None) or (
            old_time is not None and not np.array_equal(old_time, new_time)):
        speeds = [list(st.speeds_kmh) for st in (old_study, study)]
        raise StoreError(f"{path}: axes.speed_kmh.values {canonical_json(speeds[0])} -> "
                         f"{canonical_json(speeds[1])} adds a speed below the slowest, which "
                         f"lengthens the history time grid of every run; use --fresh")
    done_old = read_batch_done(path, old_space.n_batches)
    damaged = damaged_batches(path, old_space, done_old)
    repair_notes, lost = repair_structure(path, old_space)   # so every kept chunk decodes
    done_old[list(damaged) + list(lost)] = False   # not carried over: rerun in the grown store
    kept, moves = kept_batches(old_space, new_space, done_old)
    token = uuid.uuid4().hex[:12]
    partial = _sibling(path, "partial", token)
    try:
        _write_template(partial, new_space, ident)
        old_group = zarr.open_group(path, mode="r")
        new_group = zarr.open_group(partial, mode="r+")
        grid = old_space.names
        for name in _grid_variables(old_group, grid):
            if name not in new_group:
                continue
            old_array, new_array = old_group[name], new_group[name]
            if not _same_layout(old_array, new_array):
                _copy_batches(old_array, new_array, old_space, new_space, moves)
                continue
            trailing = (0,) * (old_array.ndim - len(grid))
            for _, _, block in moves:
                source = chunk_file_path(path, old_array, block + trailing)
                if not source.exists():
                    continue   # a batch whose runs all failed (or an older store's chunk of fill values)
                target = chunk_file_path(partial, new_array, block + trailing)
                target.parent.mkdir(parents=True, exist_ok=True)
                try:
                    os.link(source, target)
                except OSError:
                    shutil.copy2(source, target)
        new_group[BATCH_DONE][:] = kept.astype("int8")
        attrs = root_attrs(path)
        update_attrs(partial, {k: attrs[k] for k in LOG_ATTRS if k in attrs})
        faults.kill_at("grown-template-written")
        replaced = _sibling(path, "replaced", token)
        os.rename(path, replaced)
        faults.kill_at("old-store-moved")
        os.rename(partial, path)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    shutil.rmtree(replaced, ignore_errors=True)
    what = ", ".join(f"{k} {canonical_json(o)} -> {canonical_json(n)}" for k, o, n in grows)
    notes = repair_notes + [
        f"growing the study ({what}): {int(kept.sum())} of {new_space.n_batches} batches "
        f"kept, {new_space.n_batches - int(kept.sum())} to run"]
    if damaged:
        notes.append(f"repairing: {len(damaged)} damaged batch(es) of the old store not kept: "
                     + ", ".join(f"{b} ({why})" for b, why in list(damaged.items())[:5]))
    return new_space, kept, notes


def _copy_batches(old_array, new_array, old_space: RunSpace, new_space: RunSpace,
                  moves: list) -> None:
    """Copy the kept batches' values of one variable into the grown store's array (sharded
    arrays: a shard of the new grid holds other batches than the old one's): the new array is
    assembled in memory (fill values elsewhere) and written once. Values are copied, not
    recomputed, so kept runs stay bit-identical."""
    if not moves:
        return
    values = np.full(new_array.shape, new_array.fill_value, dtype=new_array.dtype)
    new_array = new_array.with_config({"write_empty_chunks": True})   # as write_batch writes them
    old_values = np.asarray(old_array[...])
    trailing = (slice(None),) * (old_array.ndim - len(old_space.names))
    for old_batch, new_batch, _ in moves:
        source = tuple(old_space.batch_region(old_batch).values()) + trailing
        target = tuple(new_space.batch_region(new_batch).values()) + trailing
        values[target] = old_values[source]
    new_array[...] = values


def update_attrs(path, attrs: dict) -> None:
    """Set root attributes of a store in place: the root metadata file is rewritten to a
    temporary file and renamed over the old one (atomic), so a kill leaves either version."""
    path = Path(path)
    meta_path = path / "zarr.json"
    meta = json.loads(meta_path.read_text())
    meta.setdefault("attributes", {}).update(attrs)
    temp = meta_path.with_name(f".zarr.json.{uuid.uuid4().hex[:8]}")
    temp.write_text(json.dumps(meta, indent=2))
    os.replace(temp, meta_path)


def append_run_log(path, entry: dict, line: str) -> None:
    """Append one invocation to the store's run log: ``history`` (CF: one line per invocation,
    newest last) and ``run_log`` (JSON list of entries)."""
    attrs = root_attrs(path)
    history = attrs.get("history") or ""
    try:
        log = json.loads(attrs.get("run_log") or "[]")
    except ValueError:
        log = []
    log.append(entry)
    update_attrs(path, {"history": (history + "\n" if history else "") + line,
                        "run_log": canonical_json(log)})


def move_bookkeeping(path) -> list:
    """Move the bookkeeping of a store written before the ``bookkeeping`` group (``batch_done``
    and the ``batch`` coordinate in the root, where they made every results view a product of
    the runs and the batches) into that group; returns a note, or [] when there is nothing to
    move. The done flags are copied first and the old arrays removed after, so an interruption
    in between leaves the flags in the group (read from there) and the next call finishes the
    move. Runs under the writer lock (``railsweep run`` resuming or growing the store)."""
    import zarr
    path = Path(path)
    old = [name for name in ("batch_done", "batch") if (path / name).exists()]
    try:
        consolidated = json.loads((path / "zarr.json").read_text())[
            "consolidated_metadata"]["metadata"]
    except (OSError, ValueError, KeyError, TypeError):
        consolidated = {}
    if not old and "batch" not in consolidated:
        return []
    if not (path / BATCH_DONE / "zarr.json").exists():
        ds = open_store(path)
        space = stored_space(ds, StudySpec.from_json(ds.attrs["study"]))
        done = read_batch_done(path, space.n_batches)
        with quiet_warnings():
            bookkeeping(space).to_zarr(path, group=BOOKKEEPING, mode="w", compute=False,
                                       consolidated=False, encoding=store_encoding(bookkeeping(space)),
                                       safe_chunks=False)
        with write_lock(path):
            zarr.open_array(path / BATCH_DONE, mode="r+")[:] = done.astype("int8")
    for name in old:
        shutil.rmtree(path / name)
    with quiet_warnings():
        zarr.consolidate_metadata(str(path))
    return [f"note: {path.name}: batch_done moved to the store's {BOOKKEEPING} group (the "
            f"results no longer carry a batch dim)"]
