"""monte_carlo.until: a study grown until its quantile intervals are narrow enough."""

import math

import pytest
import xarray as xr

from railsweep.pipeline.execute import adaptive
from railsweep.pipeline import statistics as report_stats
from railsweep.pipeline.cli import main
from railsweep.pipeline.spec import UntilSpec
from railsweep.pipeline.study import StudyError, load_study
from conftest import TINY_STUDY

# the tiny study on one cell (160 km/h, one stiffness ratio), 10 realisations, batches of 10
ONE_CELL = TINY_STUDY.replace("speed_kmh = [160, 320]", "speed_kmh = [160]").replace(
    "values = [0.5, 2.0]", "values = [1.0]")


def until_study(until: str, realisations: int = 10) -> str:
    return ONE_CELL.replace("realisations = 8", f"realisations = {realisations}\n"
                            f"until = {{{{ {until} }}}}")


def test_next_realisations__the_widest_cells_need_from_one_over_sqrt_n_rounded_to_batches():
    until = UntilSpec(quantile=0.95, half_width=0.02, output="dynamic_amplification",
                      max_realisations=2000)
    # not bounded yet: the realisations a P95 interval needs (72), in batches of 10
    assert report_stats.realisations_to_bound(0.95) == 72
    assert adaptive.next_realisations(math.nan, 20, until, 10) == 80
    # twice too wide at 100: 4 x 100
    assert adaptive.next_realisations(0.04, 100, until, 10) == 400
    # a little too wide: at least 25 % more
    assert adaptive.next_realisations(0.021, 100, until, 10) == 130
    assert adaptive.next_realisations(0.4, 100, until, 10) == 2000      # capped


def test_until__grows_the_store_to_max_realisations_and_says_it_was_not_reached(
        write_study, capsys):
    """A half-width no 30 realisations reach: the run grows 10 -> 30 (the cap), keeps the 10
    runs it had and says the target was not reached; running the file again resumes the grown
    store (30 realisations, nothing to run) instead of refusing it as a shrink."""
    path = write_study("until_cap", until_study(
        "quantile = 0.5, half_width = 1e-6, max_realisations = 30"))
    assert main(["run", str(path), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "growing to 30" in out
    assert ("until: median of dynamic_amplification within +-0.0001 % not reached: widest "
            "cell") in out and "at 30 realisations" in out
    study = load_study(path)
    ds = xr.open_zarr(study.store)
    assert ds.sizes["realisation"] == 30 and (ds["status"].values == 0).all()
    assert main(["run", str(path), "--no-progress"]) == 0
    again = capsys.readouterr().out
    assert "runs: 30/30 done (0 this session)" in again
    assert "growing" not in again


def test_until__stops_once_every_cell_is_narrow_enough(write_study, capsys):
    """A half-width the first 10 realisations already give (the median's interval over 10
    DAFs, computed here from the store): no growth."""
    path = write_study("until_met", until_study("quantile = 0.5, half_width = 0.5"))
    assert main(["run", str(path), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "until: median of dynamic_amplification within +-50 % reached" in out
    assert "growing" not in out
    ds = xr.open_zarr(load_study(path).store)
    daf = ds["dynamic_amplification"].values.reshape(-1)
    estimate, low, high, _ = report_stats.quantile_interval(daf[None, :], 0.5)
    width, n = adaptive.widest_cell(load_study(path).store, UntilSpec(
        quantile=0.5, half_width=0.5, output="dynamic_amplification", max_realisations=10))
    assert n == 10 and width == pytest.approx(float((high - low)[0] / 2 / abs(estimate[0])))
    assert width <= 0.5


@pytest.mark.parametrize("until, expected", [
    ("quantile = 0.95", "monte_carlo.until.half_width: missing"),
    ("quantile = 1.0, half_width = 0.02", "monte_carlo.until.quantile: 1 is outside (0, 1)"),
    ("quantile = 0.95, half_width = 0", "monte_carlo.until.half_width: 0 is outside (0, 1)"),
    ("quantile = 0.95, half_width = 0.02, output = \"daf\"",
     "monte_carlo.until.output: 'daf' is not one of dynamic_amplification,"),
    ("quantile = 0.95, half_width = 0.02, max_realisations = 5",
     "monte_carlo.until.max_realisations: 5 is outside [10, 1e+06]"),
    ("quantile = 0.95, width = 0.02", "monte_carlo.until: unknown key 'width'"),
])
def test_until__bad_values_are_one_line_naming_the_field(until, expected, write_study):
    with pytest.raises(StudyError) as info:
        load_study(write_study("until_bad", until_study(until)))
    assert str(info.value).startswith(expected), str(info.value)


def test_until__absent_keeps_the_definition_hash(write_study):
    plain = load_study(write_study("plain", ONE_CELL))
    assert "until" not in plain.to_data()["monte_carlo"]
    assert adaptive.grown_study(plain) is plain
