"""Study files: schema, validation messages, the parsed study and its hash."""

import copy
import tomllib
from pathlib import Path

import pytest

from railsweep.pipeline.spec import ExecutionSpec, StudySpec, WheelFlatSpec
from railsweep.pipeline.study.sections import with_execution
from railsweep.pipeline.study import StudyError, load_study, parse_study

ROOT = Path(__file__).resolve().parent.parent
STUDIES = sorted((ROOT / "studies").glob("*.toml"))


def minimal():
    return {
        "study": {"name": "t"},
        "model": {"track": {"preset": "ballasted_uic60"},
                  "vehicle": {"preset": "quarter_bogie"},
                  "evaluation_length": 5.0, "run_in": 5.0, "boundary": 5.0},
        "axes": {"speed_kmh": [100, 200]},
        "monte_carlo": {"realisations": 2, "seed": 1, "psd": "german_low"},
        "outputs": {"store": "x.zarr"},
    }


def error_of(raw) -> str:
    with pytest.raises(StudyError) as info:
        parse_study(raw)
    message = str(info.value)
    assert "\n" not in message
    return message


@pytest.mark.parametrize("path", STUDIES, ids=[p.stem for p in STUDIES])
def test_shipped_study__parses(path):
    study = load_study(path)
    assert study.hash == load_study(path).hash
    assert study.store == str((ROOT / "results" / path.stem).with_suffix(".zarr"))


def test_shipped_studies__include_the_issue_list():
    names = {p.stem for p in STUDIES}
    assert {"quick", "hsr_envelope", "stiffness_transition", "sobol_track",
            "wheel_flat_speed"} <= names


def test_quick_study__matches_the_make_study_contract():
    study = load_study(Path(__file__).parent.parent / "studies" / "quick.toml")
    assert study.store == str(ROOT / "results" / "quick.zarr")   # the Makefile's store
    axes = {a.name: a for a in study.axes}
    assert min(axes["speed_kmh"].values) == 200 and max(axes["speed_kmh"].values) == 360
    assert axes["stiffness_ratio"].values == (0.5, 1.0, 2.0)
    assert axes["stiffness_ratio"].layers == ("ballast_stiffness", "subgrade_stiffness")
    assert study.monte_carlo.realisations >= 20
    assert study.monte_carlo.psd == "german_low"
    assert study.monte_carlo.band_m == (3.0, 25.0)
    assert study.model.vehicle["preset"] == "full_car_hs"


def test_speed_range__includes_stop_and_is_float():
    raw = minimal()
    raw["axes"]["speed_kmh"] = {"start": 200, "stop": 360, "step": 10}
    values = parse_study(raw).axes[0].values
    assert values[0] == 200.0 and values[-1] == 360.0 and len(values) == 17
    assert all(isinstance(v, float) for v in values)


def test_parsed_study__is_the_typed_spec_with_defaults_filled():
    study = parse_study(minimal())
    assert isinstance(study, StudySpec)
    assert StudySpec.from_json(study.to_json()) == study
    assert StudySpec.from_json(study.to_json()).hash == study.hash
    assert study.model.contact == "hertz" and study.model.dt is None
    assert study.monte_carlo.band_m == (3.0, 25.0)
    assert study.execution == ExecutionSpec(batch_size=None, workers=2)   # None: sized by the run
    assert [a.name for a in study.axes] == ["speed_kmh"]
    data = study.to_data()   # the canonical dict its JSON and hash are made of
    assert data["model"]["contact"] == "hertz" and data["execution"]["batch_size"] is None


def test_hash__ignores_execution_and_store_but_not_the_model():
    base = parse_study(minimal())
    other = minimal()
    other["execution"] = {"batch_size": 3, "workers": 1}
    other["outputs"]["store"] = "elsewhere.zarr"
    assert parse_study(other).hash == base.hash
    changed = minimal()
    changed["model"]["track"]["pad_stiffness"] = 1.2e8
    assert parse_study(changed).hash != base.hash
    assert with_execution(base, batch_size=5).hash == base.hash


def test_axis_order__follows_the_file():
    text = """
    [study]
    name = "t"
    [model]
    [model.track]
    preset = "ballasted_uic60"
    [model.vehicle]
    preset = "quarter_bogie"
    [axes]
    psd = ["german_low", "german_high"]
    speed_kmh = [100]
    "track.pad_stiffness" = [6e7, 1.2e8]
    [monte_carlo]
    realisations = 1
    [outputs]
    store = "x.zarr"
    """
    study = parse_study(tomllib.loads(text))
    assert [a.name for a in study.axes] == ["psd", "speed_kmh", "track.pad_stiffness"]


@pytest.mark.parametrize("change, expected", [
    (lambda r: r["axes"].update(speed_kmh=[700]),
     "axes.speed_kmh[0]: 700 is outside (0, 600] km/h"),
    (lambda r: r["axes"].update(speed_kmh=[-50]),
     "axes.speed_kmh[0]: -50 is outside (0, 600] km/h"),
    (lambda r: r["axes"].update(speed_kmh=[]), "axes.speed_kmh: empty"),
    (lambda r: r["axes"].update(speed_kmh="fast"), "axes.speed_kmh: expected a list"),
    (lambda r: r["axes"].update(speed_kmh=[100, 100]), "appears more than once"),
    (lambda r: r["model"].update(evaluation_length="long"),
     "model.evaluation_length: expected a number in m, got string 'long'"),
    (lambda r: r["model"].update(colour="red"), "model: unknown key 'colour'"),
    (lambda r: r.update(extras={}), "study file: unknown key 'extras'"),
    (lambda r: r["model"]["track"].update(pad_stifness=1e8), "unknown key 'pad_stifness'"),
    (lambda r: r["model"]["track"].update(pad_stiffness=-1e8), "model.track: track.pad_stiffness"),
    (lambda r: r["model"]["vehicle"].update(wheelset_mass=1000.0), "model.vehicle: unknown"),
    (lambda r: r["model"].update(contact="glue"), "model.contact: 'glue' is not one of"),
    (lambda r: r["monte_carlo"].update(realisations=0), "monte_carlo.realisations: 0 is outside"),
    (lambda r: r["monte_carlo"].update(realisations=2.5), "expected an integer"),
    (lambda r: r["monte_carlo"].update(psd="bumpy"), "monte_carlo.psd: 'bumpy' is not one of"),
    (lambda r: r["monte_carlo"].update(band_m=[3.0, 1000.0]), "monte_carlo: band_m"),
    (lambda r: r["monte_carlo"].update(psd="none"), "identical runs on a smooth rail"),
    (lambda r: r["axes"].update({"track.colour": [1]}), "unknown track field 'colour'"),
    (lambda r: r["axes"].update({"wheel.size": [1]}), "unknown axis 'wheel.size'"),
    (lambda r: r["outputs"].update(histories=["pad_force"]), "outputs.histories[0]"),
    (lambda r: r["outputs"].update(histories=["contact_force"]), "outputs.history_dt: missing"),
    (lambda r: r.pop("outputs"), "outputs: missing"),
    (lambda r: r.update(execution={"batch_size": 0}),
     "execution.batch_size: 0 is outside [1, 100000]"),
])
def test_invalid_field__one_line_error_naming_field_value_and_range(change, expected):
    raw = minimal()
    change(raw)
    assert expected in error_of(raw)


def test_stiffness_transition__needs_a_position_inside_the_window():
    raw = minimal()
    raw["axes"]["stiffness_ratio"] = {"values": [0.5, 2.0], "mode": "transition"}
    assert "position_m: missing" in error_of(raw)
    raw["axes"]["stiffness_ratio"]["position_m"] = 50.0
    assert "axes.stiffness_ratio.position_m: 50 is outside [0, 5] m" in error_of(raw)
    raw["axes"]["stiffness_ratio"]["position_m"] = 2.5
    axis = parse_study(raw).axes[1]
    assert axis.mode == "transition" and axis.layers == ("ballast_stiffness",
                                                         "subgrade_stiffness")


def sobol(**parameters):
    raw = minimal()
    raw["sensitivity"] = {"n": 8, "parameters": parameters}
    return raw


def test_sensitivity__n_must_be_a_power_of_two():
    raw = sobol(**{"track.pad_stiffness": {"distribution": "uniform", "lower": 6e7,
                                           "upper": 2e8}})
    raw["sensitivity"]["n"] = 12
    assert "sensitivity.n: 12 is not a power of 2" in error_of(raw)


@pytest.mark.parametrize("spec, expected", [
    ({"distribution": "weibull", "shape": 2}, "'weibull' is not one of"),
    ({"distribution": "uniform", "lower": 2e8, "upper": 6e7}, "must be > lower"),
    ({"distribution": "uniform", "lower": 6e7}, ".upper: missing"),
    ({"distribution": "normal", "mean": 1e8, "std": 1e7}, "must stay > 0"),
    ({"distribution": "lognormal", "log_mean": 18.4, "log_std": -1}, ".log_std: -1 is outside"),
    ({"distribution": "truncated_normal", "mean": 1e8, "std": 1e7, "lower": 6e7,
      "upper": 2e8, "median": 1}, "unknown key 'median'"),
    ({"distribution": "uniform", "lower": -1e7, "upper": 2e8}, "must stay > 0"),
])
def test_sensitivity__bad_distribution_is_refused(spec, expected):
    assert expected in error_of(sobol(**{"track.pad_stiffness": spec}))


def test_sensitivity_morris__any_number_of_trajectories_and_bounded_distributions_only():
    raw = sobol(**{"track.pad_stiffness": {"distribution": "uniform", "lower": 6e7,
                                           "upper": 2e8},
                   "track.sleeper_mass": {"distribution": "truncated_normal", "mean": 160.0,
                                          "std": 10.0, "lower": 130.0, "upper": 190.0}})
    raw["sensitivity"].update(method="morris", n=12)   # trajectories: no power of 2 needed
    sensitivity = parse_study(raw).sensitivity
    assert sensitivity.method == "morris" and sensitivity.n == 12
    raw["sensitivity"]["second_order"] = True
    assert error_of(raw).startswith("sensitivity.second_order: true is for method sobol")
    del raw["sensitivity"]["second_order"]
    raw["sensitivity"]["parameters"]["vehicle.wheel_mass"] = {
        "distribution": "normal", "mean": 1100.0, "std": 30.0}
    assert error_of(raw) == ('sensitivity.parameters."vehicle.wheel_mass": method morris '
                             "needs a bounded distribution (uniform, truncated_normal), got "
                             "'normal'")
    raw["sensitivity"]["method"] = "fast"
    assert "sensitivity.method: 'fast' is not one of sobol, morris, latin" in error_of(raw)


def test_sensitivity_latin__any_number_of_samples_and_every_distribution():
    raw = sobol(**{"track.pad_stiffness": {"distribution": "lognormal", "log_mean": 18.42,
                                           "log_std": 0.3},
                   "model.hht_alpha": {"distribution": "normal", "mean": -0.1,
                                       "std": 0.01}})
    raw["sensitivity"].update(method="latin", n=25)
    assert parse_study(raw).sensitivity.method == "latin"
    raw["sensitivity"]["second_order"] = True
    assert error_of(raw).startswith("sensitivity.second_order: true is for method sobol; "
                                    "latin has")


def test_sensitivity__parameter_cannot_also_be_an_axis():
    raw = sobol(**{"track.pad_stiffness": {"distribution": "uniform", "lower": 6e7,
                                           "upper": 2e8}})
    raw["axes"]["track.pad_stiffness"] = [1e8]
    assert "is also a sweep axis" in error_of(raw)


def test_sensitivity__all_four_distributions_parse():
    raw = sobol(**{
        "track.pad_stiffness": {"distribution": "lognormal", "log_mean": 18.42, "log_std": 0.3},
        "track.sleeper_mass": {"distribution": "truncated_normal", "mean": 160.0, "std": 10.0,
                               "lower": 130.0, "upper": 190.0},
        "vehicle.wheel_mass": {"distribution": "uniform", "lower": 1000.0, "upper": 1200.0},
        "model.hht_alpha": {"distribution": "normal", "mean": -0.1, "std": 0.01},
    })
    params = parse_study(raw).sensitivity.parameters
    assert [p.distribution for p in params] == ["lognormal", "truncated_normal", "uniform",
                                                "normal"]


def test_wheel_flat_table__parses_and_rejects_a_missing_wheel():
    raw = minimal()
    raw["model"]["wheel_flat"] = {"wheel": 0, "length_m": 0.1, "kind": "haversine"}
    raw["axes"]["model.contact"] = ["hertz", "adaptive"]
    raw["monte_carlo"].update(psd="none", realisations=1)
    assert "model.wheel_flat.depth_m: missing" in error_of(raw)
    raw["model"]["wheel_flat"]["depth_m"] = 1.5e-3
    study = parse_study(raw)
    assert study.model.wheel_flat == WheelFlatSpec(wheel=0, length_m=0.1, kind="haversine",
                                                   depth_m=1.5e-3, position_m=1.0)
    bad = copy.deepcopy(raw)
    bad["model"]["wheel_flat"]["wheel"] = 3
    assert "model.wheel_flat.wheel: 3 is outside [0, 0]" in error_of(bad)
    bad["model"]["wheel_flat"].update(wheel=0, kind="chord")
    assert "a chord flat's depth follows from its length" in error_of(bad)
    bad["model"]["wheel_flat"].update(kind="square")
    assert "model.wheel_flat.kind: 'square' is not one of chord, haversine" in error_of(bad)


def test_load_study__reports_toml_syntax_errors_in_one_line(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("[study\nname = 1\n")
    with pytest.raises(StudyError, match="not valid TOML") as info:
        load_study(path)
    assert "\n" not in str(info.value)


# --- a contact law with a parameter of its own (the law table's "spring") -----------------------

def test_contact_spring__its_stiffness_is_a_model_setting_with_unit_and_range():
    from railsweep.kernels.names import LAW_PARAMETERS
    from railsweep.pipeline.study.model_sections import MODEL_FIELD_UNITS
    raw = minimal()
    raw["model"].update(contact="spring", contact_stiffness=1.2e9)
    study = parse_study(raw)
    assert study.model.law_parameters == {"contact_stiffness": 1.2e9}
    assert study.model.to_data()["contact_stiffness"] == 1.2e9
    assert MODEL_FIELD_UNITS["contact_stiffness"] == LAW_PARAMETERS["contact_stiffness"].unit
    low, high = LAW_PARAMETERS["contact_stiffness"].low, LAW_PARAMETERS["contact_stiffness"].high
    raw["model"]["contact_stiffness"] = high * 10
    assert (f"model.contact_stiffness: {high * 10:g} is outside [{low:g}, {high:g}] N/m"
            in error_of(raw))


def test_contact_spring__without_its_stiffness_is_refused_naming_the_field():
    raw = minimal()
    raw["model"]["contact"] = "spring"
    assert error_of(raw).startswith("model.contact_stiffness: missing; contact 'spring' needs")
    # a contact axis that reaches the spring needs it too; an axis of the stiffness gives it
    raw = minimal()
    raw["axes"]["model.contact"] = ["hertz", "spring"]
    assert error_of(raw).startswith("model.contact_stiffness: missing")
    raw["axes"]["model.contact_stiffness"] = [5e8, 2e9]
    study = parse_study(raw)
    assert [a.name for a in study.axes][-1] == "model.contact_stiffness"


def test_contact_spring__older_studies_keep_their_hash():
    # a law parameter is stored only when given: a study without one hashes as before
    raw = minimal()
    study = parse_study(copy.deepcopy(raw))
    assert "contact_stiffness" not in study.model.law_parameters
    assert "contact_stiffness" not in study.model.to_data()
    raw["model"]["contact_stiffness"] = 1e9      # given (hertz ignores it): part of the model
    assert parse_study(raw).hash != study.hash


def test_contact_spring__its_stiffness_may_be_a_sensitivity_parameter_kept_positive():
    raw = sobol(**{"model.contact_stiffness": {"distribution": "uniform", "lower": 5e8,
                                               "upper": 2e9}})
    raw["model"]["contact"] = "spring"
    params = parse_study(raw).sensitivity.parameters
    assert [p.name for p in params] == ["model.contact_stiffness"]
    raw["sensitivity"]["parameters"]["model.contact_stiffness"] = {
        "distribution": "normal", "mean": 1e9, "std": 1e9}
    assert "model.contact_stiffness must stay > 0" in error_of(raw)
