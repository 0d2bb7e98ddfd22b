"""The dry run's plan is the run's: the same batches (an existing store's own, or a new store's
sized from the measured cost by the run's rule)."""

import math
import re
from pathlib import Path

import xarray as xr
import zarr

from railsweep.pipeline.execute import plan
from railsweep.pipeline.execute import run as pipeline_run
from railsweep.pipeline import store
from railsweep.pipeline.cli import main
from railsweep.pipeline.space import RunSpace, batch_runs, batch_shape
from railsweep.pipeline.study import load_study
from conftest import TINY_STUDY

NO_BATCH_SIZE = TINY_STUDY.replace("batch_size = {batch_size}\n", "")


def planned_batches(out: str) -> tuple[int, int, int]:
    """(runs, batches, runs per batch) of the dry run's ``runs:`` line."""
    found = re.search(r"^runs: (\d+) in (\d+) batches of up to (\d+)", out, re.MULTILINE)
    assert found, out
    return tuple(int(g) for g in found.groups())


def test_dry_run_of_a_grown_store__shows_the_batches_the_run_then_uses(write_study, capsys):
    """The issue: a grown store's dry run said 6 batches and the run did 8. A store keeps its
    batch shape when it grows (here 2 x 2 x 8 runs in one batch, grown to 20 realisations:
    3 batches of the old shape, where the study's batch size alone would give 4)."""
    path = write_study("grown", batch_size=32)
    assert main(["run", str(path), "-q"]) == 0
    path.write_text(path.read_text().replace("realisations = 8", "realisations = 20"))
    study = load_study(path)
    assert RunSpace(study).n_batches != math.prod(
        math.ceil(s / c) for s, c in zip(RunSpace(study).shape, (2, 2, 8)))
    capsys.readouterr()
    assert main(["run", str(path), "--dry-run"]) == 0
    runs, batches, per_batch = planned_batches(capsys.readouterr().out)
    assert main(["run", str(path), "-q"]) == 0
    ds = xr.open_zarr(study.store)
    done = zarr.open_array(Path(study.store) / store.BATCH_DONE, mode="r")
    assert (runs, batches, per_batch) == (80, done.shape[0], math.prod(ds.attrs["batch_chunks"]))
    assert done[:].all()


def test_dry_run_of_a_new_store_without_batch_size__sizes_batches_as_the_run_does(
        write_study, capsys, monkeypatch):
    """A measured cost of 1.5 s a run: batches of max(round_down_125(4 / 1.5) = 2, the cell's
    8 realisations) = 8 runs, in the dry run's plan and in the store the run makes."""
    monkeypatch.setattr(pipeline_run, "measure_run_seconds", lambda study, space=None: [1.5])
    monkeypatch.setattr(plan, "measure_run_seconds", lambda study, space=None: [1.5])
    path = write_study("auto", NO_BATCH_SIZE)
    study = load_study(path)
    shape = RunSpace(study).shape
    assert shape[-1] == 8
    expected = batch_shape(shape, batch_runs(32, 2, 1.5, realisations=shape[-1]))
    assert math.prod(expected) == 8
    assert main(["run", str(path), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert planned_batches(out) == (32, 4, 8)
    assert "batch size 8: sized from the cost per run" in out
    assert main(["run", str(path), "-q"]) == 0
    ds = xr.open_zarr(study.store)
    assert tuple(ds.attrs["batch_chunks"]) == expected
    assert zarr.open_array(Path(study.store) / store.BATCH_DONE, mode="r").shape == (4,)


def test_estimate__scales_a_run_alone_by_what_its_cells_realisations_cost_together(
        write_study, capsys, monkeypatch):
    """The wall-time estimate takes the cost of a run alone times the ratio measured on the
    first probe cell's realisations stepped together (the batch's 8), and the dry run says so;
    a study of one realisation a cell has no ratio (its runs go one by one)."""
    monkeypatch.setattr(plan, "measure_run_seconds", lambda study, space=None: [1.5])
    measured = []

    def ratio(study, realisations, space=None):
        measured.append((realisations, pipeline_run.measure_cell_ratio(study, realisations, space)))
        return measured[-1][1]
    monkeypatch.setattr(plan, "measure_cell_ratio", ratio)
    study = load_study(write_study("auto", NO_BATCH_SIZE))
    result = plan.estimate(study)
    [(runs, value)] = measured
    assert runs == 8 and value is not None and 0.0 < value <= 1.0
    assert result["cell_ratio"] == value and result["cell_runs"] == 8
    assert result["wall_seconds"] == plan.FIXED_COST_S + 32 * 1.5 * value / result["workers"]
    assert main(["run", str(write_study("auto", NO_BATCH_SIZE)), "--dry-run"]) == 0
    assert "a cell's 8 realisations run together at " in capsys.readouterr().out
    single = load_study(write_study("single", NO_BATCH_SIZE.replace("realisations = 8", "realisations = 1")))
    assert pipeline_run.measure_cell_ratio(single, 8) is None
    assert pipeline_run.measure_cell_ratio(study, 1) is None


def test_dry_run_of_a_grown_store__counts_the_runs_of_a_partial_batch_it_reruns(
        write_study, capsys):
    """Batches of 5 realisations over 8 (blocks 0:5 and 5:8), grown to 12: the batch 5:8
    becomes 5:10 and is rerun whole, so the run computes 4 x (5 + 2) = 28 runs in 8 batches,
    not the 48 - 32 = 16 new ones the dry run used to say (and time)."""
    import io
    path = write_study("partial", batch_size=5)
    assert main(["run", str(path), "-q"]) == 0
    path.write_text(path.read_text().replace("realisations = 8", "realisations = 12"))
    capsys.readouterr()
    assert main(["run", str(path), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert planned_batches(out) == (48, 12, 5)
    found = re.search(r"^runs: .*; (\d+) still to run in (\d+) batches", out, re.MULTILINE)
    assert found, out
    summary = pipeline_run.run_study(load_study(path), progress=False, out=io.StringIO())
    assert summary.runs_this_session == 28
    assert (int(found.group(1)), int(found.group(2))) == (28, 8)
