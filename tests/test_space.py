"""The run space's batches: sized from a run's cost when the study gives no batch_size."""

import math

import numpy as np
import pytest

from railsweep.pipeline.space import (BATCH_SECONDS, MAX_BATCH_RUNS, RunSpace, batch_runs,
                                      batch_shape, round_down_125)
from railsweep.pipeline.study import load_study
from conftest import TINY_STUDY

NO_BATCH_SIZE = TINY_STUDY.replace("batch_size = {batch_size}\n", "")


def n_batches(shape: tuple, runs: int) -> int:
    chunks = batch_shape(shape, runs)
    return math.prod(math.ceil(s / c) for s, c in zip(shape, chunks))


@pytest.mark.parametrize("count", [0.3, 1.0, 1.9, 2.0, 4.99, 7.3, 10.0, 19.0, 20.0, 49.0, 123.0])
def test_round_down_125__is_the_largest_1_2_5_step_not_above_the_count(count):
    steps = [step * 10 ** k for k in range(4) for step in (1, 2, 5)]
    assert round_down_125(count) == max([s for s in steps if s <= count], default=1)


def test_six_runs_at_19_s_a_run__one_run_a_batch():
    """The reported study: 6 runs of 19 s on 2 workers was one batch of 6 in one process."""
    assert batch_runs(6, 2, 19.0) == 1
    assert n_batches((6,), batch_runs(6, 2, 19.0)) == 6


@pytest.mark.parametrize("seconds", np.geomspace(1e-3, 100.0, 41))
def test_batch_runs__hold_about_batch_seconds_of_work(seconds):
    runs = batch_runs(10**6, 2, seconds)
    assert 1 <= runs <= MAX_BATCH_RUNS
    if seconds <= BATCH_SECONDS:   # a batch never holds more than BATCH_SECONDS of work
        assert runs * seconds <= BATCH_SECONDS
    # rounding down to 1, 2, 5 x 10^k keeps at least 1 / 2.5 of it, unless capped
    assert runs == MAX_BATCH_RUNS or runs == 1 or runs * seconds > BATCH_SECONDS / 2.5


@pytest.mark.parametrize("realisations", [1, 3, 20, 50])
@pytest.mark.parametrize("seconds", [0.01, 0.5, 8.2, 60.0])
def test_batch_runs__keep_a_cells_realisations_together(seconds, realisations):
    # the batched kernels step a cell's realisations together, so a costly study's batch is a
    # cell (at most MAX_BATCH_RUNS, at least one batch per worker), a cheap one's as before
    runs = batch_runs(10**6, 2, seconds, realisations=realisations)
    alone = batch_runs(10**6, 2, seconds)
    assert runs == max(alone, min(realisations, MAX_BATCH_RUNS))
    assert batch_runs(120, 2, 8.2, realisations=20) == 20      # hsr_lateral_envelope: 6 cells of 20
    assert batch_runs(20, 2, 8.2, realisations=20) == 10       # one cell, two workers
    assert batch_runs(10**6, 2, None, realisations=realisations) == MAX_BATCH_RUNS


@pytest.mark.parametrize("seconds", [None, 1e-3, 0.05, 1.0, 19.0, math.nan, 0.0])
@pytest.mark.parametrize("workers", [1, 2, 3, 4])
def test_batch_runs__never_fewer_batches_than_workers(seconds, workers):
    for shape in [(n,) for n in range(1, 61)] + [(2, 2, 8), (2, 1, 3), (3, 5, 7), (1, 1, 2)]:
        size = math.prod(shape)
        runs = batch_runs(size, workers, seconds)
        assert n_batches(shape, runs) >= min(size, workers), (shape, runs)


def test_study_without_batch_size__unmeasured_batches_share_the_runs_over_the_workers(
        write_study):
    study = load_study(write_study("auto", NO_BATCH_SIZE))
    assert study.execution.batch_size is None
    space = RunSpace(study)
    runs = min(MAX_BATCH_RUNS, space.size // study.execution.workers)
    assert space.chunks == batch_shape(space.shape, runs)
    assert space.n_batches >= study.execution.workers


def test_study_with_batch_size__keeps_it(write_study):
    study = load_study(write_study("given", batch_size=32))
    assert study.execution.batch_size == 32
    assert RunSpace(study).chunks == batch_shape(RunSpace(study).shape, 32)
