"""A study store's results for readers who do not use xarray (``railsweep export``): one row
per run in a CSV table, or the results in one NetCDF file.

Both hold the results only: ``railsweep run``'s bookkeeping is in the store's ``bookkeeping``
group, which ``xr.open_zarr`` does not open (a store written before that group holds the
``batch`` dim and ``batch_done`` in its root until the next run moves them; :func:`results`
leaves them out). The table's rows are
the run grid (sweep axes in file order, ``sample`` for Sobol studies, ``realisation``), its
columns the grid coordinates and the coordinates along them (``speed`` [m/s], a Sobol sample's
parameter values), ``status`` and its reason in words, ``run_warnings`` and every per-run
summary; a summary per wheel or per rail gives one column per wheel / rail
(``dynamic_amplification_per_wheel[wheel=2]``). Each column name ends in its units
(``max_pad_force [N]``); a run not done yet has empty cells. Histories (with a ``time`` dim) go
to NetCDF only.
"""

from __future__ import annotations

import json
import math
import os
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import xarray as xr

PER_RUN_EXTRA_DIMS = ("wheel", "rail", "wheelset")   # dims a per-run summary may carry besides
                                                    # the grid


def results(ds: xr.Dataset) -> xr.Dataset:
    """The store's results without the batch bookkeeping of a store written before the
    bookkeeping group (every variable on ``batch``)."""
    return ds.drop_vars([name for name, variable in ds.variables.items()
                         if "batch" in variable.dims])


def grid_dims(ds: xr.Dataset) -> list:
    """The run grid's dims, in the store's order."""
    dims = ds.attrs.get("batch_dims")
    if isinstance(dims, str):
        dims = json.loads(dims)
    return list(dims)


def _header(name: str, variable) -> str:
    units = variable.attrs.get("units", "")
    return f"{name} [{units}]" if units else name


def run_table(ds: xr.Dataset) -> pd.DataFrame:
    """One row per run of the grid (module docstring); the store's values unchanged."""
    ds = results(ds)
    dims = grid_dims(ds)
    shape = tuple(int(ds.sizes[d]) for d in dims)
    columns = {}
    for name in [*dims, *(n for n in ds.coords if n not in dims)]:   # the grid's first
        coord = ds[name]
        if coord.dims and set(coord.dims) <= set(dims):
            values = coord.transpose(*[d for d in dims if d in coord.dims]).values
            columns[_header(name, coord)] = _broadcast(values, coord.dims, dims, shape)
    reasons = json.loads(ds.attrs.get("failure_reasons", "{}"))
    status = ds["status"].values.reshape(-1) if "status" in ds else np.zeros(math.prod(shape))
    undone = status < 0          # a run not done yet: empty cells, not the store's fill values
    for name in sorted(ds.data_vars, key=lambda n: (n not in ("status", "run_warnings"), n)):
        variable = ds[name]
        extra = [d for d in variable.dims if d not in dims]
        if not set(dims) <= set(variable.dims) or len(extra) > 1 or (
                extra and extra[0] not in PER_RUN_EXTRA_DIMS):
            continue   # a history (time) or another layout: NetCDF only
        values = variable.transpose(*dims, *extra).values.reshape(len(status), -1)
        if name == "status":
            columns[_header(name, variable)] = status
            columns["status_reason"] = [reasons.get(str(int(code)), f"status {int(code)}")
                                        for code in status]
            continue
        integer = np.issubdtype(variable.dtype, np.integer)
        labels = [None] if not extra else np.asarray(ds[extra[0]].values)
        for k, label in enumerate(labels):
            title = name if label is None else f"{name}[{extra[0]}={label}]"
            if integer:   # flags and counts stay integers, empty where not run
                column = pd.array(values[:, k], dtype="Int64")
                column[undone] = pd.NA
            else:
                column = np.where(undone, np.nan, values[:, k].astype(float))
            columns[_header(title, variable)] = column
    return pd.DataFrame(columns)


def _broadcast(values, coord_dims, dims, shape):
    """A coordinate along some of the grid dims, repeated over the others, flattened."""
    expand = tuple(slice(None) if d in coord_dims else None for d in dims)
    return np.broadcast_to(np.asarray(values)[expand], shape).reshape(-1)


def write(ds: xr.Dataset, out: Path, kind: str) -> int:
    """Write the run table (``kind`` "csv") or the results (``kind`` "netcdf") to ``out``
    under a hidden temporary name renamed into place (a failed write leaves nothing there);
    returns the number of runs written."""
    temp = out.with_name(f".{out.name}.partial-{os.getpid()}")
    try:
        if kind == "csv":
            table = run_table(ds)
            table.to_csv(temp, index=False)
            count = len(table)
        else:
            data = results(ds).load()
            data.to_netcdf(temp, encoding={name: {"zlib": True, "complevel": 4}
                                           for name in data.data_vars})
            count = int(np.prod([data.sizes[d] for d in grid_dims(ds)]))
        os.replace(temp, out)
    except BaseException:
        if temp.is_dir():
            shutil.rmtree(temp, ignore_errors=True)
        else:
            temp.unlink(missing_ok=True)
        raise
    return count
