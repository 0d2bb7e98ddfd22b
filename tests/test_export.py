"""`railsweep export`: a store's results as a CSV run table or one NetCDF file."""

import numpy as np
import pandas as pd
import pytest
import xarray as xr

from railsweep.pipeline.report import export
from railsweep.pipeline.cli import main
from test_report import _write_synthetic


@pytest.fixture(scope="module")
def partial_store(tmp_path_factory):
    """A synthetic store of 3 speeds x 2 pad stiffnesses x 4 realisations (24 runs, batches of
    4) with batch 1 (one grid cell: 4 runs) not run."""
    root = tmp_path_factory.mktemp("export")
    path, space = _write_synthetic(root / "grid.zarr", "grid",
                                   'speed_kmh = [100, 200, 300]\n'
                                   '"track.pad_stiffness" = [1e8, 3e8]', 4, batch_size=4,
                                   skip_batches=(1,))
    return path


def test_csv__one_row_per_run_with_the_stores_values_units_and_empty_cells_where_not_run(
        partial_store, tmp_path, capsys):
    out = tmp_path / "runs.csv"
    assert main(["export", str(partial_store), "--csv", str(out)]) == 0
    assert capsys.readouterr().out.strip() == f"wrote {out}: 24 runs (20 done)"
    table = pd.read_csv(out)
    ds = xr.open_zarr(partial_store)
    assert len(table) == 24                      # the runs, not runs x batches
    assert "batch" not in " ".join(table.columns)
    for column in ("speed_kmh [km/h]", "track_pad_stiffness [N/m]", "speed [m/s]",
                   "status [1]", "status_reason", "max_pad_force [N]",
                   "dynamic_amplification_per_wheel[wheel=0] [1]"):
        assert column in table.columns, column
    grid = ["speed_kmh [km/h]", "track_pad_stiffness [N/m]", "realisation [1]"]
    assert not table.duplicated(grid).any()
    for _, row in table.iterrows():
        run = ds.sel(speed_kmh=row["speed_kmh [km/h]"],
                     track_pad_stiffness=row["track_pad_stiffness [N/m]"],
                     realisation=int(row["realisation [1]"]))
        assert row["status [1]"] == int(run["status"])
        assert row["speed [m/s]"] == float(run["speed"])
        if int(run["status"]) < 0:               # not run: empty cells and the words
            assert row["status_reason"] == "not run"
            assert np.isnan(row["max_pad_force [N]"])
            assert np.isnan(row["dynamic_amplification_per_wheel[wheel=0] [1]"])
        else:                                    # the stored numbers, unrounded
            assert row["status_reason"] == "ok"
            assert row["max_pad_force [N]"] == float(run["max_pad_force"])
            assert row["dynamic_amplification_per_wheel[wheel=0] [1]"] == float(
                run["dynamic_amplification_per_wheel"].sel(wheel=0))
    assert (table["status [1]"] < 0).sum() == 4


def test_netcdf__the_results_without_the_batch_bookkeeping(partial_store, tmp_path):
    out = tmp_path / "runs.nc"
    assert main(["export", str(partial_store), "--netcdf", str(out)]) == 0
    written = xr.open_dataset(out)
    assert "batch" not in written.dims and "batch_done" not in written
    expected = export.results(xr.open_zarr(partial_store)).load()
    xr.testing.assert_identical(written.load(), expected)
    for name, variable in written.variables.items():
        assert {"units", "long_name"} <= set(variable.attrs), name


@pytest.mark.parametrize("argv, message", [
    (["--csv", "{tmp}/x.txt"], "--csv: '{tmp}/x.txt' must end in .csv"),
    (["--netcdf", "{tmp}/x.csv"], "--netcdf: '{tmp}/x.csv' must end in .nc"),
    (["--csv", "{tmp}/missing/x.csv"], "--csv: directory {tmp}/missing does not exist"),
    (["--csv", "{tmp}/exists.csv"], "--csv: {tmp}/exists.csv exists"),
])
def test_bad_output__one_line_error_and_nothing_written(partial_store, tmp_path, capsys, argv,
                                                        message):
    (tmp_path / "exists.csv").write_text("keep\n")
    argv = [a.format(tmp=tmp_path) for a in argv]
    assert main(["export", str(partial_store), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert message.format(tmp=tmp_path) in err and "\n" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["exists.csv"]
    assert (tmp_path / "exists.csv").read_text() == "keep\n"
