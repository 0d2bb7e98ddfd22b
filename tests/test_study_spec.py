"""The study (railsweep.pipeline.spec): the parsed study as frozen
dataclasses, the axes' apply, the run point, and one build of kernel inputs."""

import dataclasses
from pathlib import Path

import pytest

from railsweep.kernels.geometry import DEFAULT_GEOMETRY, RunGeometry
from railsweep.pipeline.space import RunSpace
from railsweep.pipeline.build import build
from railsweep.pipeline import spec as spec_module
from railsweep.pipeline.spec import (Axis, FieldAxis, LateralSpec, ModelSpec, MonteCarloSpec,
                                     PsdAxis, RunPoint, SensitivitySpec, SpeedAxis,
                                     StiffnessAxis, StudySpec, canonical_json)
from railsweep.pipeline.study import load_study

STUDIES = sorted((Path(__file__).resolve().parents[1] / "studies").glob("*.toml"))


@pytest.mark.parametrize("path", STUDIES, ids=lambda p: p.name)
def test_spec_of_a_shipped_study__gives_back_its_canonical_data(path):
    study = load_study(path)
    assert StudySpec.from_json(study.to_json()) == study
    assert canonical_json(StudySpec.from_data(study.to_data()).to_data()) == study.to_json()


@pytest.mark.parametrize("path", STUDIES, ids=lambda p: p.name)
def test_parser__builds_the_typed_study_without_a_dict_form(path, monkeypatch):
    """The file is parsed into the spec's dataclasses section by section: no step goes through
    the canonical dict (``from_data`` reads a store's JSON only), and each section of the
    parsed study is already its frozen type."""
    def refused(cls, data):
        raise AssertionError(f"the parser went through {cls.__name__}.from_data")

    for cls in (StudySpec, ModelSpec, MonteCarloSpec, SensitivitySpec, LateralSpec):
        monkeypatch.setattr(cls, "from_data", classmethod(refused))
    monkeypatch.setattr(spec_module, "axis_from_data", lambda data: refused(Axis, data))
    study = load_study(path)
    assert isinstance(study.model, ModelSpec) and isinstance(study.monte_carlo, MonteCarloSpec)
    assert all(isinstance(axis, Axis) for axis in study.axes)
    assert study.sensitivity is None or isinstance(study.sensitivity, SensitivitySpec)
    monkeypatch.undo()
    assert StudySpec.from_json(study.to_json()) == study


def test_spec__is_frozen_all_the_way_down():
    spec = load_study(STUDIES[0])
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.name = "other"
    with pytest.raises(TypeError):
        spec.model.track["preset"] = "freight_685"
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.model.geometry.run_in = 0.0


def test_axes__apply_sets_their_own_part_of_the_point():
    point = RunPoint()
    point = SpeedAxis("speed_kmh", (200.0, 300.0)).apply(point, 1)
    point = StiffnessAxis("stiffness_ratio", (0.5, 2.0), ("ballast_stiffness",)).apply(point, 0)
    point = PsdAxis("psd", ("german_low", "none")).apply(point, 1)
    point = FieldAxis("track.pad_stiffness", (6e7, 2e8)).apply(point, 1)
    assert (point.speed_kmh, point.stiffness_ratio, point.psd) == (300.0, 0.5, "none")
    assert dict(point.fields) == {"track.pad_stiffness": 2e8}
    assert point["speed_kmh"] == 300.0 and point.realisation == 0


def test_run_point_of_every_grid_index__matches_the_store_coordinates():
    study = load_study(next(p for p in STUDIES if p.name == "quick.toml"))
    space = RunSpace(study)
    speeds, ratios = study.axes[0].values, study.axes[1].values
    for index in [(0, 0, 0), (4, 2, 19), (2, 1, 7)]:
        point = space.point(index)
        assert point.speed_kmh == speeds[index[0]]
        assert point.stiffness_ratio == ratios[index[1]]
        assert point.realisation == index[2] and point.psd == "german_low"


def test_default_geometry__is_the_study_schemas_default(tmp_path):
    text = (next(p for p in STUDIES if p.name == "quick.toml")).read_text()
    for key in ("evaluation_length", "run_in", "boundary"):
        text = "\n".join(line for line in text.splitlines()
                         if not line.strip().startswith(f"{key} "))
    path = tmp_path / "defaults.toml"
    path.write_text(text)
    assert load_study(path).model.geometry == DEFAULT_GEOMETRY == RunGeometry(60, 20, 10)


def test_build__sizes_the_track_and_passes_the_geometry():
    study = load_study(next(p for p in STUDIES if p.name == "quick.toml"))
    spec = study
    point = RunSpace(study).point((1, 2, 3))
    inputs = build(spec, point)
    geometry = spec.model.geometry
    assert inputs.length == pytest.approx(geometry.track_length(inputs.vehicle.length))
    assert inputs.window_start == pytest.approx(geometry.window(inputs.vehicle.length)[0])
    assert inputs.kwargs["speed"] == pytest.approx(point.speed_kmh / 3.6)
    assert (inputs.kwargs["evaluation_length"], inputs.kwargs["run_in"],
            inputs.kwargs["boundary"]) == (geometry.evaluation_length, geometry.run_in,
                                           geometry.boundary)
    assert inputs.kwargs["irregularity"] is not None   # german_low, realisation 3


def test_build__the_nominal_model_is_built_once_per_process(tmp_path):
    """Runs without a swept vehicle or track field share the one track and vehicle built from
    the study's tables; a swept field builds its own, with the field applied."""
    study = load_study(next(p for p in STUDIES if p.name == "quick.toml"))
    space = RunSpace(study)
    a, b = build(study, space.point((0, 0, 0))), build(study, space.point((3, 2, 5)))
    assert a.vehicle is b.vehicle
    swept = RunPoint(speed_kmh=200.0, psd="none").with_field("vehicle.wheelset_mass", 1500.0)
    other = build(study, swept)
    assert other.vehicle is not a.vehicle
    assert other.vehicle.unsprung_mass.max() == pytest.approx(1500.0)
    assert a.vehicle.unsprung_mass.max() != pytest.approx(1500.0)
