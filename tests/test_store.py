"""Run space, batches and the Zarr store layout (no cluster)."""

import json
import os

import numpy as np
import pytest
import xarray as xr
import zarr

from railsweep.pipeline import store
from railsweep.pipeline.space import RunSpace, batch_shape
from railsweep.pipeline.study import load_study
from two_rail_studies import two_rail_study


@pytest.mark.parametrize("shape, size, expected", [
    ((5, 3, 20), 10, (1, 1, 10)),
    ((5, 3, 20), 20, (1, 1, 20)),
    ((5, 3, 20), 45, (1, 2, 20)),
    ((5, 3, 20), 1000, (5, 3, 20)),
    ((2, 2, 3), 4, (1, 1, 3)),
    ((7,), 3, (3,)),
])
def test_batch_shape__whole_trailing_dims_then_part_of_one(shape, size, expected):
    assert batch_shape(shape, size) == expected
    assert np.prod(expected) <= size


@pytest.mark.parametrize("batch_size", [1, 3, 8, 16, 100])
def test_batches__cover_every_run_exactly_once(write_study, batch_size):
    space = RunSpace(load_study(write_study("tiny", batch_size=batch_size)))
    seen = np.zeros(space.shape, int)
    for b in range(space.n_batches):
        for index in space.batch_indices(b):
            seen[index] += 1
        region = space.batch_region(b)
        assert space.batch_runs(b) == len(space.batch_indices(b))
        for name, s in region.items():
            chunk = space.chunks[space.names.index(name)]
            assert s.start % chunk == 0     # chunk-aligned
    assert (seen == 1).all()


def test_point__labels_every_axis_and_the_realisation(write_study):
    space = RunSpace(load_study(write_study("tiny")))
    assert space.names == ("speed_kmh", "stiffness_ratio", "realisation")
    point = space.point((1, 0, 5))
    assert point["speed_kmh"] == 320.0 and point["stiffness_ratio"] == 0.5
    assert point["realisation"] == 5 and point["psd"] == "german_low"


def test_sobol_space__adds_sample_dim_with_parameter_coordinates(tmp_path):
    study = load_study(os.path.join(os.path.dirname(__file__), "..", "studies",
                                    "sobol_track.toml"))
    space = RunSpace(study)
    assert space.names == ("speed_kmh", "sample", "realisation")
    n_params = len(study.sensitivity.parameters)
    assert space.shape[1] == study.sensitivity.n * (n_params + 2)
    sample_dim = space.dims[1]
    masses = sample_dim.extra["track.sleeper_mass"][0]
    assert masses.min() >= 120.0 and masses.max() <= 200.0
    point = space.point((0, 3, 1))
    assert point["fields"]["track.sleeper_mass"] == masses[3]
    assert RunSpace(study).dims[1].extra["track.sleeper_mass"][0].tolist() == masses.tolist()


def test_template__opens_with_open_zarr_alone_with_units_and_long_names(write_study, tmp_path):
    study = load_study(write_study("tiny", batch_size=4))
    space = RunSpace(study)
    path = tmp_path / "template.zarr"
    store.create(path, space)
    ds = xr.open_zarr(path)
    assert dict(ds.sizes) == {"speed_kmh": 2, "stiffness_ratio": 2, "realisation": 8,
                              "wheel": 1, "time": ds.sizes["time"]}
    for name in list(ds.coords) + list(ds.data_vars):
        assert "units" in ds[name].attrs and "long_name" in ds[name].attrs, name
    assert ds["speed_kmh"].attrs["units"] == "km/h"
    np.testing.assert_allclose(ds["speed"].values, [160 / 3.6, 320 / 3.6])
    assert ds["dynamic_amplification_per_wheel"].dims == space.names + ("wheel",)
    assert ds["contact_force"].dims == space.names + ("time", "wheel")
    assert (ds["status"].values == store.NOT_RUN).all()
    assert not store.read_batch_done(path, space.n_batches).any()
    assert np.isnan(ds["dynamic_amplification"].values).all()
    assert ds["dynamic_amplification"].encoding["chunks"] == space.chunks
    assert ds.attrs["study_hash"] == study.hash
    assert json.loads(ds.attrs["study"]) == study.to_data()
    assert ds.attrs["railsweep_version"]
    assert not any(isinstance(ds.indexes[k], __import__("pandas").MultiIndex) for k in ds.indexes)


def test_results__hold_one_row_per_run_without_the_runs_bookkeeping(write_study, tiny_study_text,
                                                                   tmp_path):
    """#27 item 10: the store's results have the run grid's dims and the outputs' own (wheel,
    time) only: which batches are written is kept in the ``bookkeeping`` group, so
    ``to_dataframe()`` of the per-run summaries has one row per run, not one per (run, batch)."""
    text = tiny_study_text.replace('histories = ["contact_force"]\nhistory_dt = 0.002', "")
    study = load_study(write_study("tiny", text, batch_size=4))
    space = RunSpace(study)
    path = tmp_path / "rows.zarr"
    store.create(path, space)
    ds = xr.open_zarr(path)
    assert set(ds.dims) == set(space.names) | {"wheel"}
    assert "batch_done" not in ds and "batch" not in ds.coords
    per_run = [name for name, var in ds.data_vars.items() if var.dims == space.names]
    assert len(ds[per_run].to_dataframe()) == space.size
    assert zarr.open_group(path, mode="r")["bookkeeping/batch_done"].shape == (space.n_batches,)


def test_write_batch__writes_only_its_own_chunks_then_marks_it_done(write_study, tmp_path):
    study = load_study(write_study("tiny", batch_size=4))
    space = RunSpace(study)
    path = tmp_path / "one.zarr"
    store.create(path, space)
    batch = 3
    region = space.batch_region(batch)
    block = tuple(s.stop - s.start for s in region.values())
    values = {name: np.full(block, 1.5) for name in store.SCALAR_SUMMARIES}
    values["status"] = np.zeros(block, "int8")
    store.write_batch(path, space, batch, values)
    for name in ("dynamic_amplification", "status"):
        chunk_files = [f for _, _, files in os.walk(path / name / "c") for f in files]
        assert len(chunk_files) == 1, name   # zarr v3 keeps one file per written chunk
    assert zarr.open_group(path, mode="r")["status"].chunks == space.chunks
    ds = xr.open_zarr(path)
    assert store.read_batch_done(path, space.n_batches).tolist() == [
        b == batch for b in range(space.n_batches)]
    daf_values = ds["dynamic_amplification"].values
    assert (daf_values[tuple(region.values())] == 1.5).all()
    assert np.isnan(daf_values).sum() == daf_values.size - np.prod(block)
    assert store.completed_batches(path).sum() == 1
    info = store.progress(ds, path)
    assert info["runs_done"] == np.prod(block) and info["runs_total"] == space.size


def test_store_of_other_study__is_refused(write_study, tiny_study_text, tmp_path):
    study = load_study(write_study("tiny"))
    path = tmp_path / "tiny.zarr"
    store.create(path, RunSpace(study))
    other_text = tiny_study_text.replace("seed = 11", "seed = 12")
    other = load_study(write_study("tiny", text=other_text))
    assert store.check_compatible(path, study).attrs["study_hash"] == study.hash
    with pytest.raises(store.StoreError, match="different study definition.*--fresh"):
        store.check_compatible(path, other)


def test_remove__refuses_a_directory_that_is_not_a_store(tmp_path):
    (tmp_path / "precious").mkdir()
    (tmp_path / "precious" / "notes.txt").write_text("keep")
    with pytest.raises(store.StoreError, match="not a Zarr store"):
        store.remove(tmp_path / "precious")
    assert (tmp_path / "precious" / "notes.txt").exists()


TWO_RAIL_STUDY = two_rail_study("two_rail_store", """
[model.wheel_flat]
wheelset = 0
rail = "left"
length_m = 0.1
kind = "chord"
position_m = 1.2
[axes]
speed_kmh = [100, 140]
[monte_carlo]
psd = "none"
[outputs]
store = "{store}"
histories = ["contact_force"]
history_dt = 1e-3
[execution]
batch_size = 1
workers = 1
""")


def test_two_rail_store__rail_dim_for_seat_maxima_and_wheel_rail_coordinate(tmp_path):
    """A two-rail study's store: the rail-seat maxima per rail on (grid, rail), the wheel dim
    with wheel_rail, CF attributes on everything; the batch writer fills them from the runs
    (max over rails = the scalar maxima) and verify finds the store consistent."""
    from railsweep.pipeline.execute import run as pipeline_run
    path = tmp_path / "two.toml"
    path.write_text(TWO_RAIL_STUDY.format(store=(tmp_path / "two.zarr").as_posix()))
    study = load_study(path)
    space = RunSpace(study)
    store.create(study.store, space)
    for batch in range(space.n_batches):
        arrays, report = pipeline_run.compute_batch(study, space, batch)
        assert not report["failures"]
        store.write_batch(study.store, space, batch, arrays)
    ds = xr.open_zarr(study.store)
    assert list(ds["rail"].values) == ["left", "right"]
    assert list(ds["wheel_rail"].values) == ["left", "right"]
    for name in store.RAIL_SUMMARIES:
        assert ds[name].dims == space.names + ("rail",)
    for name, variable in ds.variables.items():   # text coordinates (rail names): no units
        assert variable.attrs.get("long_name"), name
        assert ("units" in variable.attrs) == np.issubdtype(variable.dtype, np.number), name
    np.testing.assert_array_equal(ds["max_pad_force_per_rail"].max("rail").values,
                                  ds["max_pad_force"].values)
    np.testing.assert_array_equal(ds["max_ballast_force_per_rail"].max("rail").values,
                                  ds["max_ballast_force"].values)
    pad = ds["max_pad_force_per_rail"].values
    assert np.all(pad[..., 0] > pad[..., 1])     # the flat is on the left wheel
    assert store.verify(study.store) == []


def test_one_rail_store__no_rail_dim(write_study):
    ds = store.template(RunSpace(load_study(write_study("tiny"))))
    assert "rail" not in ds.dims and "wheel_rail" not in ds.coords
    assert not set(store.RAIL_SUMMARIES) & set(ds.data_vars)


def test_fault_points__are_those_the_store_reaches_and_others_are_refused(monkeypatch):
    """faults.KILL_POINTS is the list of the store's kill_at calls (the SIGKILL tests of
    tests/test_reliability_store.py pick from it); without RAILSWEEP_FAULT nothing happens."""
    import re
    from pathlib import Path

    from railsweep.pipeline import faults
    source = "".join(file.read_text() for file in Path(store.__file__).parent.glob("*.py"))
    assert set(re.findall(r'faults\.kill_at\("([^"]+)"\)', source)) == set(faults.KILL_POINTS)
    with pytest.raises(ValueError, match="accepted: template-written"):
        faults.kill_at("no-such-point")
    monkeypatch.delenv(faults.FAULT_ENV, raising=False)
    monkeypatch.delenv(faults.HOLD_ENV, raising=False)
    faults.kill_at("store-renamed")                 # not asked for: returns
    faults.hold_batch("tiny", 0, "waiting")         # no hold directory: returns at once


def test_axis_long_names__say_the_fields_in_their_declared_words(write_study, tiny_study_text,
                                                                  tmp_path):
    """#27 item 10: a swept field's coordinate is named by its declared words (not 'model field
    track.pad_stiffness'), the stiffness ratio by the words of the layers it multiplies."""
    from railsweep.kernels.fields import FIELDS
    text = tiny_study_text.replace('speed_kmh = [160, 320]',
                                   'speed_kmh = [160, 320]\n"track.pad_stiffness" = [6e7, 1.2e8]')
    space = RunSpace(load_study(write_study("named", text, batch_size=8)))
    path = tmp_path / "named.zarr"
    store.create(path, space)
    ds = xr.open_zarr(path)
    pad = ds["track_pad_stiffness"].attrs
    assert pad["long_name"] == f"{FIELDS['pad_stiffness'].words} (study field track.pad_stiffness)"
    assert pad["units"] == FIELDS["pad_stiffness"].unit and pad["field"] == "track.pad_stiffness"
    layers = " and ".join(FIELDS[name].words.removesuffix(" per rail seat")
                          for name in ("ballast_stiffness", "subgrade_stiffness"))
    assert ds["stiffness_ratio"].attrs["long_name"] == (f"factor on {layers} (uniform along "
                                                        f"the track)")


def test_coordinates__numbers_carry_units_and_text_carries_none(write_study, tiny_study_text,
                                                                tmp_path):
    """#27 item 10: a text coordinate (a PSD name, a contact law, a rail) has a long_name and no
    ``units`` (CF: units are for quantities; '1' said 'a pure number' of a name); every number
    has both."""
    text = tiny_study_text.replace(
        'speed_kmh = [160, 320]',
        'speed_kmh = [160, 320]\npsd = ["german_low", "fra5"]\n"model.contact" = ["hertz", '
        '"linear"]')
    space = RunSpace(load_study(write_study("texts", text, batch_size=8)))
    path = tmp_path / "texts.zarr"
    store.create(path, space)
    ds = xr.open_zarr(path)
    assert {"psd", "contact"} <= set(ds.coords)
    text_coords = [name for name in ds.coords if not np.issubdtype(ds[name].dtype, np.number)]
    assert set(text_coords) == {"psd", "contact"}
    for name in ds.coords:
        attrs = ds[name].attrs
        assert attrs.get("long_name"), name
        if name in text_coords:
            assert "units" not in attrs, (name, attrs)
        else:
            assert attrs.get("units"), name
