"""``railsweep diff STORE_A STORE_B``: two study stores side by side.

- **Definitions**: every field of the two stores' identities (``identity.flat_identity``: the
  study definition by its study-file names, ``axes.speed_kmh.values``,
  ``monte_carlo.realisations``, ..., the resolved track and vehicle values ``resolved.*`` and
  the railsweep and kernel versions) that differs, with both values.
- **Results**: over the grid cells the two stores share (on every dim both have, the
  coordinate values both hold, e.g. the common speeds and the first min(n_A, n_B)
  realisations, which have the same profiles under the same seed; dims of one store only are
  pooled), per summary variable both store (not ``status``, ``run_warnings``, histories): the
  median and the maximum (minimum for a ``min_*`` variable) over the ok runs of those cells,
  every wheel and rail pooled, in the stored units, and B's change against A in per cent.

Reads the stores only (``xr.open_zarr``); nothing is written.
"""

from __future__ import annotations

import json
import math

import numpy as np
import xarray as xr

from ..identity import flat_identity

NOT_COMPARED = ("status", "run_warnings")
_ABSENT = object()


def grid_dims(ds: xr.Dataset) -> list:
    dims = ds.attrs.get("batch_dims", [])
    return list(json.loads(dims) if isinstance(dims, str) else dims)


def definition_differences(ds_a: xr.Dataset, ds_b: xr.Dataset) -> list:
    """[(field, value in A, value in B)] of every identity field that differs (absent:
    :data:`_ABSENT`), in field order."""
    a = flat_identity(json.loads(ds_a.attrs.get("identity", "{}")))
    b = flat_identity(json.loads(ds_b.attrs.get("identity", "{}")))
    return [(key, a.get(key, _ABSENT), b.get(key, _ABSENT)) for key in sorted(set(a) | set(b))
            if a.get(key, _ABSENT) != b.get(key, _ABSENT)]


def common_cells(ds_a: xr.Dataset, ds_b: xr.Dataset) -> dict:
    """{dim both grids have: the coordinate values both hold, in A's order}."""
    dims_b = set(grid_dims(ds_b))
    common = {}
    for dim in grid_dims(ds_a):
        if dim not in dims_b:
            continue
        values_b = set(np.asarray(ds_b[dim].values).tolist())
        common[dim] = [v for v in np.asarray(ds_a[dim].values).tolist() if v in values_b]
    return common


def summary_variables(ds_a: xr.Dataset, ds_b: xr.Dataset) -> list:
    """The per-run summaries both stores hold (grid dims first, no time dim), in A's order."""
    names = []
    for name, variable in ds_a.data_vars.items():
        grid = grid_dims(ds_a)
        if (name in NOT_COMPARED or name not in ds_b.data_vars or "time" in variable.dims
                or tuple(variable.dims[:len(grid)]) != tuple(grid)):
            continue
        if np.issubdtype(variable.dtype, np.floating):
            names.append(name)
    return names


def _pooled(ds: xr.Dataset, name: str, cells: dict) -> np.ndarray:
    """Values of ``name`` at the ok runs of the common cells, every other dim pooled."""
    selection = {dim: values for dim, values in cells.items()}
    ok = ds["status"].sel(selection) == 0
    values = ds[name].sel(selection).where(ok)
    values = np.asarray(values.values, float).reshape(-1)
    return values[np.isfinite(values)]


def result_rows(ds_a: xr.Dataset, ds_b: xr.Dataset, cells: dict) -> list:
    """[(variable, units, statistic, median A, median B, extreme A, extreme B)] (NaN where a
    store has no ok run there)."""
    rows = []
    for name in summary_variables(ds_a, ds_b):
        extreme = np.min if name.startswith("min_") else np.max
        stats = []
        for ds in (ds_a, ds_b):
            values = _pooled(ds, name, cells)
            stats.append((float(np.median(values)), float(extreme(values))) if values.size
                         else (math.nan, math.nan))
        units = str(ds_a[name].attrs.get("units", ""))
        rows.append((name, units, "min" if extreme is np.min else "max",
                     stats[0][0], stats[1][0], stats[0][1], stats[1][1]))
    return rows


RESOLVED_SHOWN = 3   # resolved fields of one part (track, vehicle) listed one by one


def _definition_rows(differences: list) -> list:
    """Table rows of the differing fields; the resolved fields of a part (``resolved.vehicle``)
    that differ in more than RESOLVED_SHOWN fields (another preset) in one row naming them."""
    parts = {}
    for key, _, _ in differences:
        if key.startswith("resolved."):
            part = ".".join(key.split(".")[:2])
            parts.setdefault(part, []).append(key.split(".", 2)[-1])
    rows, said = [], set()
    for key, a, b in differences:
        part = ".".join(key.split(".")[:2])
        if key.startswith("resolved.") and len(parts[part]) > RESOLVED_SHOWN:
            if part not in said:
                said.add(part)
                names = ", ".join(parts[part])
                rows.append((f"{part}.*", f"{len(parts[part])} resolved fields differ:",
                             names if len(names) <= 60 else names[:57] + "..."))
            continue
        rows.append((key, _value(a), _value(b)))
    return rows


def _value(value) -> str:
    if value is _ABSENT:
        return "(not set)"
    if isinstance(value, float):
        return f"{value:.6g}"
    text = json.dumps(value)
    return text if len(text) <= 48 else text[:45] + "..."


def _number(value: float) -> str:
    return "-" if not math.isfinite(value) else f"{value:.4g}"


def _change(a: float, b: float) -> str:
    if not (math.isfinite(a) and math.isfinite(b)) or a == 0:
        return "-"
    return f"{100.0 * (b - a) / abs(a):+.1f} %"


def _table(rows: list) -> list:
    widths = [max(len(str(r[i])) for r in rows) for i in range(len(rows[0]))]
    return ["  " + "  ".join(str(c).ljust(w) for c, w in zip(row, widths)).rstrip()
            for row in rows]


def _describe(label: str, path, ds: xr.Dataset) -> str:
    status = np.asarray(ds["status"].values)
    return (f"{label}: {path} (study {ds.attrs.get('study_name', '?')}, hash "
            f"{str(ds.attrs.get('study_hash', '?'))[:12]}, {int((status >= 0).sum())} of "
            f"{status.size} runs done, {int((status == 0).sum())} ok)")


def diff_lines(path_a, path_b, ds_a: xr.Dataset, ds_b: xr.Dataset) -> tuple[list, bool]:
    """(the lines ``railsweep diff`` prints, whether the definitions differ)."""
    lines = [_describe("A", path_a, ds_a), _describe("B", path_b, ds_b)]
    differences = definition_differences(ds_a, ds_b)
    if differences:
        lines.append(f"definitions: {len(differences)} field(s) differ")
        lines += _table([("field", "A", "B")] + _definition_rows(differences))
    else:
        lines.append("definitions: the same (definition, resolved model, versions)")
    cells = common_cells(ds_a, ds_b)
    empty = [dim for dim, values in cells.items() if not values]
    if empty:
        lines.append(f"results: no common grid cells (no common value of "
                     f"{', '.join(empty)}); nothing to compare")
        return lines, bool(differences)
    only = sorted((set(grid_dims(ds_a)) ^ set(grid_dims(ds_b))))
    where = ", ".join(f"{dim} {len(values)} of {ds_a.sizes[dim]} / {ds_b.sizes[dim]}"
                      for dim, values in cells.items())
    runs = [int((ds["status"].sel(cells) == 0).sum()) for ds in (ds_a, ds_b)]
    lines.append(f"results over the common cells ({where}"
                 + (f"; pooled over {', '.join(only)}, a dim of one store only" if only else "")
                 + f"): {runs[0]} ok runs in A, {runs[1]} in B; median and max (min for "
                   f"min_*) over those runs, wheels and rails pooled")
    rows = result_rows(ds_a, ds_b, cells)
    if not rows:
        lines.append("  no summary variable in both stores")
        return lines, bool(differences)
    table = [("variable [units]", "median A", "median B", "change", "extreme A", "extreme B",
              "change")]
    for name, units, extreme, med_a, med_b, ext_a, ext_b in rows:
        table.append((f"{name} [{units}]", _number(med_a), _number(med_b), _change(med_a, med_b),
                      f"{extreme} {_number(ext_a)}", f"{extreme} {_number(ext_b)}",
                      _change(ext_a, ext_b)))
    lines += _table(table)
    return lines, bool(differences)
