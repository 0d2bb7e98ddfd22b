"""Damage and repair: the template's metadata compared with the store's, shards that do not
decode rewritten whole, damaged batches found and marked not done, a batch's region reset.

Part of :mod:`railsweep.pipeline.store` (its docstring describes the store as a whole)."""

from __future__ import annotations

import contextlib
import json
import os
import uuid
from pathlib import Path

import numpy as np

from ..space import RunSpace
from ..spec import StudySpec
from ..variables import (HISTORY_ATTRS, HISTORY_DIMS, LATERAL_WHEEL_SUMMARIES,
                         LATERAL_WHEELSET_SUMMARIES, RAIL_SUMMARIES, WHEEL_SUMMARIES)
from .layout import (BATCH_DONE, BOOKKEEPING, NOT_RUN, OK, batch_done_path, chunk_file_path,
                     describe_error, quiet_warnings, status_reasons, summaries_of,
                     write_template_to)
from .lock import write_lock


def template_store(space: RunSpace):
    """The template of a run space written to memory (zarr MemoryStore): the metadata of every
    array and the coordinates' values a store of this run space must hold."""
    import zarr
    memory = zarr.storage.MemoryStore()
    ds = write_template_to(memory, space, {"kernel_version": "", "definition": {}})
    return memory, ds


def _template_json(memory, key: str) -> dict:
    return json.loads(memory._store_dict[key].to_bytes())


def _node_json(path: Path, name: str) -> dict | None:
    """An array's or group's metadata file, None when it is missing or not the JSON object of
    a Zarr node."""
    try:
        meta = json.loads((path / name / "zarr.json").read_text())
    except (OSError, ValueError):
        return None
    return meta if isinstance(meta, dict) and meta.get("node_type") in ("array", "group") \
        else None


def _values_equal(a: np.ndarray, b: np.ndarray) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape:
        return False
    if a.dtype.kind == "f" and b.dtype.kind == "f":
        return bool(np.array_equal(a, b, equal_nan=True))
    return bool(np.array_equal(a.astype(object), b.astype(object)))


def coordinate_problems(path, space: RunSpace, memory=None) -> dict:
    """{coordinate: what is wrong} for every coordinate whose stored values differ from the
    study definition's (the template's) or cannot be read. Coordinates carry no checksum: this
    comparison is what catches a changed byte in them."""
    import zarr
    path = Path(path)
    memory, ds = template_store(space) if memory is None else memory
    expected = zarr.open_group(memory, mode="r")
    problems = {}
    for name in ds.coords:
        try:
            stored = np.asarray(zarr.open_array(path / name, mode="r")[...])
        except Exception as error:   # noqa: BLE001
            problems[name] = f"cannot be read ({describe_error(error)})"
            continue
        wanted = np.asarray(expected[name][...])
        if not _values_equal(stored, wanted):
            differ = (np.flatnonzero(np.asarray(stored != wanted).reshape(-1)) if
                      stored.shape == wanted.shape else [])
            at = f" (index {int(differ[0])}: {stored.reshape(-1)[differ[0]].tolist()!r}, " \
                 f"expected {wanted.reshape(-1)[differ[0]].tolist()!r})" if len(differ) else ""
            problems[name] = f"values differ from the study definition{at}"
    return problems


def missing_metadata(path, space: RunSpace, memory=None) -> list:
    """Arrays of the template whose metadata file is missing or unreadable in the store, and
    (as "consolidated metadata") a root whose consolidated metadata lacks one of them."""
    path = Path(path)
    memory, ds = template_store(space) if memory is None else memory
    names = [k[:-len("/zarr.json")] for k in memory._store_dict if k.endswith("/zarr.json")]
    if batch_done_path(path) != path / BATCH_DONE:   # the layout before the bookkeeping group
        names = [n for n in names if n.split("/")[0] != BOOKKEEPING]
    missing = sorted(n for n in names if _node_json(path, n) is None or
                     _node_json(path, n)["node_type"] != _template_json(
                         memory, f"{n}/zarr.json")["node_type"])
    try:
        consolidated = json.loads((path / "zarr.json").read_text())[
            "consolidated_metadata"]["metadata"]
    except (OSError, ValueError, KeyError, TypeError):
        consolidated = {}
    if any(n not in consolidated for n in names):
        missing.append("consolidated metadata")
    return missing


def _grid_kind(space: RunSpace, dims: tuple) -> str | None:
    """"grid" for a per-run array (grid dims first), "batch" for batch_done, else None."""
    if dims[:len(space.names)] == space.names:
        return "grid"
    if dims == ("batch",):
        return "batch"
    return None


def _chunk_batch(space: RunSpace, kind: str, coords: tuple) -> int:
    if kind == "batch":
        return int(coords[0])
    return int(np.ravel_multi_index(tuple(coords[:len(space.names)]), space.batch_grid))


def broken_shards(path, space: RunSpace) -> list:
    """[(variable, shard coords, [batches with a chunk in it], short)] of every shard file that
    does not decode whole: ``short`` when it is shorter than its chunk index (zero-length,
    truncated: nothing in it can be found), else some of its chunks fail (a bad index: all of
    them; a chunk's checksum: that one). Read-only."""
    path = Path(path)
    broken = []
    for name, array in _arrays(path):
        shards = getattr(array, "shards", None)
        kind = _grid_kind(space, tuple(array.metadata.dimension_names or ()))
        if shards is None or kind is None:
            continue
        per_shard = tuple(s // c for s, c in zip(shards, array.chunks))
        shard_grid = tuple(-(-n // s) for n, s in zip(array.shape, shards))
        index_bytes = 16 * int(np.prod(per_shard)) + 4   # (offset, length) uint64s + crc32c
        whole = True
        try:
            array[...]
        except Exception:   # noqa: BLE001 - look at the shards one by one
            whole = False
        for shard in np.ndindex(*shard_grid):
            file = path / array.path / array.metadata.chunk_key_encoding.encode_chunk_key(shard)
            try:
                short = file.stat().st_size < index_bytes
            except FileNotFoundError:
                continue   # no shard: all fill (a missing chunk is found per batch)
            bad = short
            if not bad and not whole:
                region = tuple(slice(s * n, min((s + 1) * n, size))
                               for s, n, size in zip(shard, shards, array.shape))
                try:
                    array[region]
                except Exception:   # noqa: BLE001
                    bad = True
            if bad:
                chunk_grid = tuple(-(-n // c) for n, c in zip(array.shape, array.chunks))
                ranges = [range(s * p, min((s + 1) * p, g))
                          for s, p, g in zip(shard, per_shard, chunk_grid)]
                batches = sorted({_chunk_batch(space, kind, c) for c in np.ndindex(
                    *[len(r) for r in ranges]) for c in [tuple(r[i] for r, i in zip(ranges, c))]})
                broken.append((name, tuple(int(s) for s in shard), batches, short))
    return broken


def _arrays(path: Path) -> list:
    """[(path inside the store, array)] of the root group's arrays and the bookkeeping
    group's."""
    import zarr
    group = zarr.open_group(path, mode="r")
    found = list(group.arrays())
    if BOOKKEEPING in group:
        found += [(f"{BOOKKEEPING}/{name}", array)
                  for name, array in group[BOOKKEEPING].arrays()]
    return found


def _rewrite_shard(path: Path, space: RunSpace, name: str, shard: tuple) -> list:
    """Rewrite one shard file whole: the values of every chunk of it that still decodes are
    kept, the file is deleted and those values written again (zarr writes a new shard). A file
    shorter than its chunk index keeps nothing. Returns the batches whose chunk is not kept
    (their values are lost: rerun them)."""
    import zarr
    # a kept chunk of fill values is written again, as write_batch writes it
    array = zarr.open_array(path / name, mode="r+").with_config({"write_empty_chunks": True})
    kind = _grid_kind(space, tuple(array.metadata.dimension_names or ()))
    per_shard = tuple(s // c for s, c in zip(array.shards, array.chunks))
    chunk_grid = tuple(-(-n // c) for n, c in zip(array.shape, array.chunks))
    file = path / name / array.metadata.chunk_key_encoding.encode_chunk_key(shard)
    try:
        short = file.stat().st_size < 16 * int(np.prod(per_shard)) + 4
    except FileNotFoundError:
        short = False
    kept, lost = [], set()
    for local in np.ndindex(*per_shard):
        coords = tuple(s * p + i for s, p, i in zip(shard, per_shard, local))
        if any(c >= g for c, g in zip(coords, chunk_grid)):
            continue
        region = tuple(slice(c * n, min((c + 1) * n, size))
                       for c, n, size in zip(coords, array.chunks, array.shape))
        try:
            if short:
                raise ValueError("shard shorter than its chunk index")
            kept.append((region, np.asarray(array[region])))
        except Exception:   # noqa: BLE001 - this chunk is lost
            lost.add(_chunk_batch(space, kind, coords))
    file.unlink(missing_ok=True)
    for region, values in kept:
        array[region] = values
    return sorted(lost)


def structure_damage(path, space: RunSpace) -> list:
    """What :func:`repair_structure` would repair, one phrase each (empty: nothing). Read-only."""
    memory = template_store(space)
    found = [f"{name} metadata lost" for name in missing_metadata(path, space, memory)]
    found += [f"coordinate {name} {why}"
              for name, why in coordinate_problems(path, space, memory).items()]
    found += [f"shard {name}/c/{'/'.join(map(str, shard))} does not decode"
              for name, shard, _, _ in broken_shards(path, space)]
    return found


def attr_repairs(attrs: dict, study: StudySpec) -> dict:
    """Root attributes to write again, from ``study`` (a study whose identity equals the
    store's, so its definition is the store's): ``study`` when missing or not the stored
    study's JSON, ``failure_reasons`` when not the JSON code table. Read-only."""
    repairs = {}
    try:
        stored = StudySpec.from_json(attrs["study"])
        if stored.hash != attrs.get("study_hash"):
            raise ValueError("hash differs")
    except Exception:   # noqa: BLE001 - missing or garbage: the study's own JSON
        repairs["study"] = study.to_json()
    try:
        table = json.loads(attrs["failure_reasons"])
        if not isinstance(table, dict):
            raise ValueError("not a table")
        {int(k): str(v) for k, v in table.items()}
    except Exception:   # noqa: BLE001
        repairs["failure_reasons"] = json.dumps({str(k): v for k, v in status_reasons().items()})
    return repairs


def repair_structure(path, space: RunSpace) -> tuple[list, list]:
    """Give the store back what the template knows (see above): the metadata of every array
    whose metadata is lost (and the root's consolidated metadata), the coordinates' values,
    and every shard file that does not decode (rewritten whole). Returns (notes, batches whose
    values were lost and must be rerun). Runs under the writer lock, before any batch."""
    import zarr
    path = Path(path)
    memory = template_store(space)
    notes, lost = [], set()
    missing = missing_metadata(path, space, memory)
    arrays = [n for n in missing if n != "consolidated metadata"]
    for name in arrays:   # parents (the bookkeeping group) first: sorted
        (path / name).mkdir(parents=True, exist_ok=True)
        temp = path / name / f".zarr.json.{uuid.uuid4().hex[:8]}"
        temp.write_text(json.dumps(_template_json(memory[0], f"{name}/zarr.json"), indent=2))
        os.replace(temp, path / name / "zarr.json")
    if missing:
        with quiet_warnings():
            zarr.consolidate_metadata(str(path))
        notes.append(f"repairing: metadata of {', '.join(missing)} written again from the "
                     f"study definition")
    wrong = coordinate_problems(path, space, memory)
    if wrong:
        expected = zarr.open_group(memory[0], mode="r")
        for name in wrong:
            zarr.open_array(path / name, mode="r+")[...] = expected[name][...]
        notes.append(f"repairing: coordinate(s) {', '.join(wrong)} written again from the "
                     f"study definition")
    for name, shard, _, _ in broken_shards(path, space):
        with write_lock(path):
            batches = _rewrite_shard(path, space, name, shard)
        lost.update(batches)
        notes.append(f"repairing: shard {name}/c/{'/'.join(map(str, shard))} did not decode; "
                     f"rewritten whole, {len(batches)} batch(es) with values lost in it rerun")
    return notes, sorted(lost)


def damaged_batches(path, space: RunSpace, done: np.ndarray) -> dict:
    """{batch: reason} of the batches marked done whose values are not all there: a chunk
    missing or not decoding, a shard file that does not decode whole (every batch with a chunk
    in it: :func:`broken_shards`), an array's metadata lost (:func:`missing_metadata`), or an
    ok run whose summaries are not finite (as :func:`verify` requires). A cheap check: the
    file of every chunk the batch must have, then one decode of each array, chunk by chunk
    only where that fails. Read-only."""
    import zarr
    path = Path(path)
    group = zarr.open_group(path, mode="r")
    grid = space.names
    damaged = {}
    batches = [int(b) for b in np.flatnonzero(done)]
    blocks = {b: tuple(int(c) for c in np.unravel_index(b, space.batch_grid)) for b in batches}
    memory = template_store(space)
    lost_metadata = set(missing_metadata(path, space, memory))
    for name, shard, in_shard, short in broken_shards(path, space):
        for b in in_shard if short else ():   # else the chunks that fail are found below
            if b in blocks:
                damaged.setdefault(b, f"{name} shard truncated")

    def read_blocks(array, wanted):
        """{batch: block values} for the wanted batches, None where the chunk does not read."""
        trailing = (slice(None),) * (array.ndim - len(grid))
        try:
            whole = np.asarray(array[...])
            return {b: whole[tuple(space.batch_region(b).values()) + trailing] for b in wanted}
        except Exception:   # noqa: BLE001 - chunk by chunk
            out = {}
            for b in wanted:
                try:
                    out[b] = np.asarray(array[tuple(space.batch_region(b).values()) + trailing])
                except Exception:   # noqa: BLE001
                    out[b] = None
            return out

    if {"status", BATCH_DONE, BOOKKEEPING} & lost_metadata:
        return {b: "status / batch_done metadata lost" for b in batches}
    status_array = group["status"]
    statuses = read_blocks(status_array, batches)
    done_array = group[BATCH_DONE]
    for b in batches:
        if b in damaged:
            continue
        if not chunk_file_path(path, done_array, (b,)).exists():
            damaged[b] = "batch_done chunk missing"
        elif not chunk_file_path(path, status_array, blocks[b]).exists():
            damaged[b] = "status chunk missing"
        elif statuses[b] is None:
            damaged[b] = "status chunk unreadable"
        elif (statuses[b] < 0).any():
            damaged[b] = "status says not run"
    with_ok = [b for b in batches if b not in damaged and (statuses[b] == OK).any()]
    _, ds = memory
    summaries = summaries_of(space.study)   # without the NaN-by-definition ones
    if "run_warnings" in group:   # no chunk in stores written before every chunk was: only a decode can fail
        for b, values in read_blocks(group["run_warnings"], with_ok).items():
            if values is None:
                damaged.setdefault(b, "run_warnings chunk unreadable")
    for name in ds.data_vars:
        if name in ("status", "run_warnings") or ds[name].dims[:len(grid)] != grid:
            continue
        if name in lost_metadata or name not in group:
            for b in with_ok:
                damaged.setdefault(b, f"{name} metadata lost")
            continue
        array = group[name]
        trailing = (0,) * (array.ndim - len(grid))
        wanted = []
        for b in with_ok:
            if b in damaged:
                continue
            if not chunk_file_path(path, array, blocks[b] + trailing).exists():
                damaged[b] = f"{name} chunk missing"
            else:
                wanted.append(b)
        for b, values in read_blocks(array, wanted).items():
            if values is None:
                damaged.setdefault(b, f"{name} chunk unreadable")
                continue
            ok = statuses[b] == OK
            finite = np.isfinite(values).reshape(ok.shape + (-1,))
            if name in summaries and not finite[ok].all():
                damaged.setdefault(b, f"{name} values missing")
            elif name in HISTORY_ATTRS and not finite[ok].any(axis=-1).all():
                damaged.setdefault(b, f"{name} values missing")
    return dict(sorted(damaged.items()))


def mark_not_done(path, space: RunSpace, batches) -> list:
    """Repair the store's structure (:func:`repair_structure`: lost metadata, coordinates,
    shard files that do not decode), then reset the regions of the given batches and of the
    batches whose values the repair lost to "not run" and clear their done flags. Returns the
    repair's notes."""
    import zarr
    notes, lost = repair_structure(path, space)
    array = zarr.open_array(Path(path) / BATCH_DONE, mode="r+")
    for b in sorted(set(int(b) for b in batches) | set(lost)):
        with write_lock(path):
            array[b] = 0
        reset_region(path, space, b)
    return notes


def variable_dims(space: RunSpace, name: str) -> tuple:
    if name in WHEEL_SUMMARIES or name in LATERAL_WHEEL_SUMMARIES:
        return space.names + ("wheel",)
    if name in RAIL_SUMMARIES:
        return space.names + ("rail",)
    if name in LATERAL_WHEELSET_SUMMARIES:
        return space.names + ("wheelset",)
    if name in HISTORY_ATTRS:
        return space.names + ("time", HISTORY_DIMS[name])
    return space.names


def reset_region(path, space: RunSpace, batch: int, locked: bool = False) -> None:
    """Write the fill values (NaN, status -1) over every per-run variable of one batch's region;
    zarr then drops the chunks (``write_empty_chunks`` is off), which needs no space.
    ``locked``: the caller holds :func:`write_lock` already."""
    import xarray as xr
    region = space.batch_region(batch)
    block = tuple(s.stop - s.start for s in region.values())
    ds = xr.open_zarr(path, consolidated=True)
    data = {}
    for name in ds.data_vars:
        dims = ds[name].dims
        if dims[:len(space.names)] != space.names:
            continue
        shape = block + tuple(ds.sizes[d] for d in dims[len(space.names):])
        if name == "status":
            fill = np.full(shape, NOT_RUN, "int8")
        elif name == "run_warnings":
            fill = np.zeros(shape, "int8")
        else:
            fill = np.full(shape, np.nan)
        data[name] = (dims, fill)
    with contextlib.nullcontext() if locked else write_lock(path):
        xr.Dataset(data).to_zarr(path, region=region, consolidated=False)
