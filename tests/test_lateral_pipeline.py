"""A study with [model.lateral]: the study file (its fields declared once, listed by the schema,
a lateral vehicle whose wheelsets miss the vertical vehicle's refused in one line), the
alignment of each realisation from its own stream, the run (zero alignment: zero lateral
summaries but Q's, and the vertical ones bit for bit those of the same study without the
table), the store's max and 99.85 % Y/Q and 99.85 % Q against those computed here from
``simulate``'s own ``result.lateral``, the per-wheelset forms on the store's wheelset dim, an
older lateral store repaired by ``railsweep run``, a failed lateral run's status, the report's
lateral section (99.85 % values and maxima against the limits), and the shipped
studies/hsr_lateral_envelope.toml in a 2-run version."""

import tomllib
from pathlib import Path

import numpy as np
import pytest

from railsweep.kernels import lateral_irregularity as li
from railsweep.pipeline.study.schema import schema_markdown, study_schema
from railsweep.pipeline.spec import LateralSpec
from railsweep.pipeline.study import StudyError, parse_study

REPO = Path(__file__).resolve().parents[1]
SHIPPED = REPO / "studies" / "hsr_lateral_envelope.toml"


def small(lateral: bool = True, alignment: bool = False, realisations: int = 2, speeds=(200.0,),
          store: str = "lateral.zarr") -> dict:
    """The shipped study, short: a 4 m window after 3 m of run-in, the given speeds and
    realisations; without [model.lateral] (and its alignment) when ``lateral`` is False."""
    raw = tomllib.loads(SHIPPED.read_text())
    raw["model"].update(evaluation_length=4.0, run_in=3.0, boundary=3.0)
    raw["axes"]["speed_kmh"] = list(speeds)
    raw["monte_carlo"]["realisations"] = realisations
    raw["outputs"]["store"] = store
    if not alignment or not lateral:
        raw["monte_carlo"].pop("alignment_psd", None)
    if not lateral:
        raw["model"].pop("lateral")
    return raw


# --- the study file ---------------------------------------------------------------------------

def test_lateral_table__parsed_into_its_spec_and_absent_from_studies_without_it():
    with_table = parse_study(small(alignment=True))
    assert with_table.model.lateral == LateralSpec("benchmark_car", 0.15, None)
    assert with_table.monte_carlo.alignment_psd == "fra6"
    without = parse_study(small(lateral=False))
    definition = without.definition()
    assert "lateral" not in definition["model"]
    assert not {"alignment_psd", "alignment_std_mm", "gauge_psd"} & set(definition["monte_carlo"])
    assert without.hash != with_table.hash
    # the canonical JSON a store keeps reads back as the same study
    assert type(with_table).from_json(with_table.to_json()) == with_table


def test_schema__lists_the_lateral_fields_with_units_and_ranges():
    model = study_schema()["properties"]["model"]["properties"]
    lateral = model["lateral"]
    from railsweep.kernels.fields import LATERAL_FIELDS
    assert set(lateral["properties"]) == {"vehicle", "conicity", "friction_coefficient", "stability",
                                          "profiles", "load_transfer", "coupling", "saturation", *LATERAL_FIELDS}
    assert lateral["properties"]["load_transfer"]["type"] == "boolean"
    assert lateral["properties"]["load_transfer"]["default"] is True
    assert lateral["properties"]["pad_lateral_stiffness"]["minimum"] == \
        LATERAL_FIELDS["pad_lateral_stiffness"].low
    assert "[N/m]" in lateral["properties"]["pad_lateral_stiffness"]["description"]
    assert lateral["required"] == ["vehicle"]
    assert lateral["oneOf"] == [{"required": ["conicity"]}, {"required": ["profiles"]}]
    profiles = lateral["properties"]["profiles"]
    assert profiles["required"] == ["wheel_lateral_m", "wheel_radius_m", "rail_lateral_m", "rail_height_m"]
    assert profiles["properties"]["half_gauge_m"]["default"] == 0.75
    assert lateral["properties"]["conicity"]["exclusiveMinimum"] == 0.0
    assert lateral["properties"]["conicity"]["exclusiveMaximum"] == 1.0
    assert lateral["properties"]["vehicle"]["enum"] == ["wheelset", "bogie", "benchmark_car"]
    monte_carlo = study_schema()["properties"]["monte_carlo"]["properties"]
    assert monte_carlo["alignment_psd"]["enum"] == list(li.ALIGNMENT_NAMES)
    assert monte_carlo["gauge_psd"]["enum"] == list(li.GAUGE_NAMES)
    page = schema_markdown()
    assert "## [model.lateral]" in page and "`alignment_psd`" in page
    assert (REPO / "docs" / "study-fields.md").read_text() == page


def test_store_identity__holds_the_lateral_vehicle_and_spectra_of_lateral_studies_only():
    from railsweep.kernels import lateral_vehicles
    from railsweep.pipeline.identity import resolved_model
    lateral = resolved_model(parse_study(small(alignment=True)))
    car = lateral_vehicles.lateral_vehicle("benchmark_car", 0.15)
    np.testing.assert_array_equal(lateral["lateral_vehicle"]["stiffness"], car.stiffness)
    assert lateral["lateral_vehicle"]["geometry"]["conicity"] == pytest.approx(0.15, rel=1e-12)
    assert "roll_moments" not in lateral["lateral_vehicle"]   # None: omitted, the identity as before
    assert lateral["alignment_psd"]["source"] == li.alignment_psd("fra6").source
    plain = resolved_model(parse_study(small(lateral=False)))
    assert not {"lateral_vehicle", "alignment_psd", "gauge_psd"} & set(plain)


def test_mismatched_lateral_vehicle__refused_in_one_line_naming_the_field():
    raw = small()
    raw["model"]["vehicle"]["preset"] = "full_car_hs_3d"   # wheelsets at 0, 2.5, 17.5, 20 m
    with pytest.raises(StudyError) as info:
        parse_study(raw)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith("model.lateral.vehicle: 'benchmark_car' has its wheelsets at "
                              "0, 2.56, 19, 21.56 m, model.vehicle at 0, 2.5, 17.5, 20 m")
    raw = small()
    raw["model"]["lateral"]["vehicle"] = "bogie"            # two wheelsets under a car of four
    with pytest.raises(StudyError, match=r"^model\.lateral\.vehicle: 'bogie' has its wheelsets"):
        parse_study(raw)


@pytest.mark.parametrize("edit, match", [
    (lambda raw: raw["model"]["lateral"].pop("conicity"),
     r"^model\.lateral: give conicity \(conical wheels\) or a \[model\.lateral\.profiles\] table "
     r"\(a profile pair\), one of them$"),
    (lambda raw: raw["model"]["lateral"].update(conicity=1.0),
     r"^model\.lateral\.conicity: 1 is outside \(0, 1\)"),
    (lambda raw: raw["model"]["lateral"].update(friction_coefficient=0.0),
     r"^model\.lateral\.friction_coefficient: 0 is outside \(0, 2\]"),
    (lambda raw: raw["model"]["lateral"].update(vehicle="tram"),
     r"^model\.lateral\.vehicle: 'tram' is not one of wheelset, bogie, benchmark_car"),
    (lambda raw: raw["model"].pop("lateral"), r"^monte_carlo\.alignment_psd: needs a \[model\.lateral\]"),
    (lambda raw: raw["monte_carlo"].update(alignment_psd="fra9"),
     r"^monte_carlo\.alignment_psd: 'fra9' is not one of"),
    (lambda raw: (raw["monte_carlo"].pop("alignment_psd"), raw["monte_carlo"].update(gauge_psd="german_low")),
     r"^monte_carlo\.gauge_psd: given without monte_carlo\.alignment_psd"),
    (lambda raw: raw["axes"].update({"lateral.yaw_damper": [1.0]}),
     r'^axes\."lateral\.yaw_damper": unknown lateral field'),
    (lambda raw: raw["axes"].update({"lateral.conicity": [0.1, 1.5]}),
     r'^axes\."lateral\.conicity"\[1\]: 1\.5 is outside \(0, 1\)'),
])
def test_bad_lateral_fields__refused_in_one_line(edit, match):
    raw = small(alignment=True)
    edit(raw)
    with pytest.raises(StudyError, match=match):
        parse_study(raw)


def test_conicity_as_a_sobol_parameter__sampled_within_its_range():
    from railsweep.pipeline.space import RunSpace
    raw = small(realisations=1)
    raw["sensitivity"] = {"n": 4, "parameters": {"lateral.conicity": {
        "distribution": "uniform", "lower": 0.1, "upper": 0.3}}}
    space = RunSpace(parse_study(raw))
    values = [space.point(index)["fields"]["lateral.conicity"] for index in np.ndindex(space.shape)]
    assert 0.1 <= min(values) and max(values) <= 0.3
    raw["sensitivity"]["parameters"]["lateral.conicity"]["upper"] = 1.2
    with pytest.raises(StudyError, match=r"lateral\.conicity.*1\.\d+ is outside \(0, 1\)"):
        parse_study(raw)


def test_conicity_axis__varies_the_lateral_vehicle_of_each_run():
    from railsweep.pipeline.build import build
    from railsweep.pipeline.space import RunSpace
    raw = small()
    raw["axes"]["lateral.conicity"] = [0.1, 0.3]
    space = RunSpace(parse_study(raw))
    assert "lateral_conicity" in space.names
    conicities = []
    for index in ((0, 0, 0), (0, 1, 0)):
        options = build(space.study, space.point(index)).kwargs["lateral"]
        conicities.append(options.vehicle.geometry.conicity)
    np.testing.assert_allclose(conicities, [0.1, 0.3], rtol=1e-12)


@pytest.mark.parametrize("given, expected", [(None, "auto"), ("off", None), (1e-4, 1e-4)])
def test_lateral_run__takes_the_vertical_runs_window_choice(given, expected):
    # the lateral window bounds its error by its tolerance (kernels/lateral_window.py), so a
    # study's lateral run follows [model] moving_window, or its default, as the vertical run does
    from railsweep.pipeline.build import build
    from railsweep.pipeline.execute.labels import window_note
    from railsweep.pipeline.space import RunSpace
    raw = small()
    if given is not None:
        raw["model"]["moving_window"] = given
    space = RunSpace(parse_study(raw))
    inputs = build(space.study, space.point((0, 0, 0)))
    assert inputs.kwargs.get("moving_window") == expected
    assert inputs.kwargs["lateral"].moving_window == expected
    assert ("the lateral run on a lateral window" in window_note(space)) == (expected is not None)


def test_lateral_run__takes_the_whole_lateral_track_where_its_window_cannot_serve():
    # no pad damping: the rails' opposed mode is undamped, so its waves never decay
    from railsweep.kernels.lateral_window import window_refusal
    from railsweep.pipeline.build import build
    from railsweep.pipeline.space import RunSpace
    raw = small()
    raw["model"]["lateral"]["pad_lateral_damping"] = 0.0
    space = RunSpace(parse_study(raw))
    inputs = build(space.study, space.point((0, 0, 0)))
    assert inputs.kwargs["moving_window"] == "auto"
    assert inputs.kwargs["lateral"].moving_window is None
    assert "undamped" in window_refusal(inputs.kwargs["lateral"].track)


def test_alignment__sampled_from_its_own_stream_leaving_the_vertical_profiles_alone():
    from railsweep.pipeline.build import build
    with_alignment, without = parse_study(small(alignment=True)), parse_study(small())
    for realisation in (0, 1):
        point = with_alignment.point((0, realisation))
        a, b = build(with_alignment, point), build(without, point)
        for left, right in zip(a.kwargs["irregularity"], b.kwargs["irregularity"]):
            np.testing.assert_array_equal(left.values, right.values)
        assert b.kwargs["lateral"].rail_profiles == (None, None)
        mc = with_alignment.monte_carlo
        expected = li.sample_lateral(li.alignment_psd("fra6"), a.length, mc.seed, realisation,
                                     band=tuple(mc.band_m), dx=mc.dx_m)
        for got, want in zip(a.kwargs["lateral"].rail_profiles, expected):
            np.testing.assert_array_equal(got.values, want.values)


def test_shipped_study__parses_as_described_and_runs_below_the_cars_critical_speed():
    from railsweep.kernels import lateral_stability, lateral_vehicles
    from railsweep.pipeline.study import load_study
    study = load_study(SHIPPED)
    mc = study.monte_carlo
    assert (mc.psd, mc.cross_level_psd, mc.alignment_psd) == ("fra6", "fra6", "fra6")
    assert study.model.vehicle["preset"] == "benchmark_car_3d"
    assert study.model.lateral == LateralSpec("benchmark_car", 0.15, None)
    assert study.speeds_kmh == (120, 140, 160, 180, 200, 220)
    car = lateral_vehicles.lateral_vehicle("benchmark_car", 0.15)
    critical, _ = lateral_stability.rigid_critical_speed(
        car, lateral_vehicles.benchmark_axle_load(), 20.0, 150.0)
    assert max(study.speeds_kmh) / 3.6 < critical


# --- the run and the store --------------------------------------------------------------------

def _two_metre_mean_in_the_test(values, lateral):
    """(time, column) values through a 4th-order Butterworth low pass at 20 Hz forward and
    backward, then the mean of the 2 m of samples centred on each step (NaN where they do not
    fit), written out here from the store's long_names."""
    from scipy import signal
    sos = signal.butter(4, 20.0, fs=1.0 / (lateral.time[1] - lateral.time[0]), output="sos")
    filtered = signal.sosfiltfilt(sos, values, axis=0, padlen=min(values.shape[0] - 1, 27))
    count = int(round(2.0 / abs(lateral.wheel_x[1, 0] - lateral.wheel_x[0, 0])))
    means = np.full(values.shape, np.nan)
    start = (count - 1) // 2
    for column in range(values.shape[1]):
        means[start:start + values.shape[0] - count + 1, column] = np.convolve(
            filtered[:, column], np.ones(count) / count, mode="valid")
    return means


def _in_window(values, lateral, window, wheels):
    """|values| of each column over the steps at which its wheel (``wheels[column]``) is in
    the window, the NaN of a mean that does not fit left out (a list of arrays)."""
    inside = (lateral.wheel_x >= window[0]) & (lateral.wheel_x <= window[1])
    out = []
    for column, wheel in enumerate(wheels):
        column_values = np.abs(values[inside[:, wheel], column])
        out.append(column_values[np.isfinite(column_values)])
    return out


def _derailment_quotient_in_the_test(lateral, window):
    """|(Y/Q)_2m| per wheel in the window: Y/Q (0 where Q <= 0), low-passed and averaged."""
    y, q = lateral.lateral_force, lateral.vertical_force
    ratio = np.where(q > 0, y / np.where(q > 0, q, 1.0), 0.0)
    return _in_window(_two_metre_mean_in_the_test(ratio, lateral), lateral, window,
                      range(ratio.shape[1]))


def _estimated_maxima_in_the_test(means, lateral, window, wheels):
    """max(|F1|, |F2|) per column of 2 m means: their values at the track positions k 0.5 m in
    the window (linear between the steps in its wheel's position, ``wheels[column]``, where the
    mean fits), F1 and F2 numpy's linear 0.15 % and 99.85 % values."""
    grid = 0.5 * np.arange(np.ceil(window[0] / 0.5), np.floor(window[1] / 0.5) + 1)
    out = []
    for column, wheel in enumerate(wheels):
        fits = np.isfinite(means[:, column])
        x = lateral.wheel_x[fits, wheel]
        samples = np.interp(grid[(grid >= x[0]) & (grid <= x[-1])], x, means[fits, column])
        out.append(max(abs(np.percentile(samples, 0.15)), abs(np.percentile(samples, 99.85))))
    return np.array(out)


def _derailment_quotient_estimate_in_the_test(lateral, window):
    y, q = lateral.lateral_force, lateral.vertical_force
    ratio = np.where(q > 0, y / np.where(q > 0, q, 1.0), 0.0)
    return _estimated_maxima_in_the_test(_two_metre_mean_in_the_test(ratio, lateral), lateral, window,
                                         range(ratio.shape[1]))


def _track_shifting_estimate_in_the_test(lateral, window):
    y = lateral.lateral_force
    return _estimated_maxima_in_the_test(_two_metre_mean_in_the_test(y[:, 0::2] + y[:, 1::2], lateral),
                                         lateral, window, range(0, y.shape[1], 2))


def _track_shifting_force_in_the_test(lateral, window):
    """|(sum Y)_2m| per wheelset (left, right wheels 2k, 2k + 1) over the steps at which its
    left wheel is in the window: Y_left + Y_right low-passed and averaged as Y/Q."""
    y = lateral.lateral_force
    total = y[:, 0::2] + y[:, 1::2]
    return _in_window(_two_metre_mean_in_the_test(total, lateral), lateral, window,
                      range(0, y.shape[1], 2))


def _vertical_force_in_the_test(lateral, window):
    """Q per wheel low-passed at 20 Hz (4th-order Butterworth, zero phase) over the steps at
    which it is in the window (a list of arrays)."""
    from scipy import signal
    q = lateral.vertical_force
    sos = signal.butter(4, 20.0, fs=1.0 / (lateral.time[1] - lateral.time[0]), output="sos")
    filtered = signal.sosfiltfilt(sos, q, axis=0, padlen=min(q.shape[0] - 1, 27))
    inside = (lateral.wheel_x >= window[0]) & (lateral.wheel_x <= window[1])
    return [filtered[inside[:, w], w] for w in range(q.shape[1])]


def test_zero_alignment__zero_lateral_summaries_and_the_vertical_ones_bit_for_bit():
    from railsweep.pipeline.execute import run as pipeline_run
    from railsweep.pipeline.variables import LATERAL_STORED_FROM
    with_table, without = parse_study(small()), parse_study(small(lateral=False))
    points = [with_table.point((0, r)) for r in (0, 1)]
    for single in (True, False):   # the single-run path and the batched kernel of a cell
        if single:
            lateral = [pipeline_run.run_point(with_table, p) for p in points]
            vertical = [pipeline_run.run_point(without, p) for p in points]
        else:
            lateral = pipeline_run.run_points(with_table, points)
            vertical = pipeline_run.run_points(without, points)
        for a, b in zip(lateral, vertical):
            assert a.status == b.status == 0
            assert set(a.values) == set(b.values) | set(LATERAL_STORED_FROM)
            for name, value in b.values.items():
                np.testing.assert_array_equal(a.values[name], value, err_msg=name)
            for name in LATERAL_STORED_FROM:
                if name.startswith("vertical_force_p9985"):   # Q: the vertical run's force
                    assert np.all(np.asarray(a.values[name]) > 0.0), name
                    continue
                if name.startswith("track_shifting_force_rms"):   # needs 100 m: the window is 4 m
                    assert np.all(np.isnan(a.values[name])), name
                    continue
                assert np.all(np.asarray(a.values[name]) == 0.0), name


# the fixture store's histories: the vertical run's Q and the lateral run's, per wheel and
# per wheelset
STORED_HISTORIES = ("contact_force", "lateral_force", "derailment_quotient",
                    "track_shifting_force", "wheelset_yaw", "rail_lateral_displacement")


def store_study(store: Path) -> dict:
    """The fixture store's study: two realisations in one batch, with STORED_HISTORIES."""
    raw = small(alignment=True, store=store.as_posix())
    raw["execution"]["batch_size"] = 2
    raw["outputs"].update(histories=list(STORED_HISTORIES), history_dt=1e-3)
    return raw


@pytest.fixture(scope="module")
def lateral_store(tmp_path_factory):
    """The shipped study in a 2-run version (one speed, two realisations, one batch: run in
    this process) run by `railsweep run` into a store."""
    from railsweep.pipeline.cli import main
    root = tmp_path_factory.mktemp("lateral")
    raw = store_study(root / "lateral.zarr")
    path = root / "lateral.toml"
    path.write_text(_toml(raw))
    assert main(["run", str(path), "--no-progress"]) == 0
    return root / "lateral.zarr", parse_study(raw)


def _toml(raw: dict) -> str:
    """A study table as TOML (tables of scalars, lists and inline tables, as the studies use)."""
    import json

    def value(item):
        if isinstance(item, dict):
            return "{ " + ", ".join(f"{k} = {value(v)}" for k, v in item.items()) + " }"
        return json.dumps(item)
    lines = []

    def table(name, content):
        scalars = {k: v for k, v in content.items() if not isinstance(v, dict) or name == "axes"}
        lines.append(f"[{name}]")
        lines.extend(f'"{k}" = {value(v)}' for k, v in scalars.items())
        for key, sub in content.items():
            if isinstance(sub, dict) and name != "axes":
                table(f"{name}.{key}", sub)
    for name, content in raw.items():
        table(name, content)
    return "\n".join(lines) + "\n"


def test_stored_max_derailment_quotient__is_the_one_of_simulates_own_lateral_result(lateral_store):
    import xarray as xr

    from railsweep.kernels import simulate
    from railsweep.pipeline.build import build
    path, study = lateral_store
    ds = xr.open_zarr(path)
    assert (ds["status"].values == 0).all()
    for name in ("max_derailment_quotient", "max_derailment_quotient_per_wheel",
                 "max_track_shifting_force", "track_shifting_force_ratio", "max_lateral_force",
                 "max_wheelset_lateral", "max_body_lateral_acceleration", "max_wheelset_yaw",
                 "max_rail_lateral_displacement", "max_rail_lateral_displacement_per_wheel",
                 "derailment_quotient_p9985", "derailment_quotient_p9985_per_wheel",
                 "vertical_force_p9985", "vertical_force_p9985_per_wheel",
                 "track_shifting_force_p9985", "track_shifting_force_ratio_p9985"):
        assert ds[name].attrs["units"] and ds[name].attrs["long_name"], name
    assert "20 Hz" in ds["max_derailment_quotient"].attrs["long_name"]
    assert "2 m sliding mean" in ds["max_derailment_quotient"].attrs["long_name"]
    for name in ("derailment_quotient_p9985", "vertical_force_p9985", "track_shifting_force_p9985",
                 "track_shifting_force_ratio_p9985"):
        assert "99.85 %" in ds[name].attrs["long_name"], name
        assert "numpy.percentile, method linear" in ds[name].attrs["long_name"], name
    assert ds["vertical_force_p9985"].attrs["units"] == "N"
    assert ds["derailment_quotient_p9985_per_wheel"].dims[-1] == "wheel"
    # the per-wheelset forms on a wheelset dim: the car's four wheelsets, at its wheels' offsets
    for name in ("max_track_shifting_force_per_wheelset", "track_shifting_force_p9985_per_wheelset",
                 "track_shifting_force_ratio_per_wheelset",
                 "track_shifting_force_ratio_p9985_per_wheelset",
                 "max_wheelset_lateral_per_wheelset", "max_wheelset_yaw_per_wheelset"):
        assert ds[name].dims == ("speed_kmh", "realisation", "wheelset"), name
        assert ds[name].attrs["units"] and "per wheelset" in ds[name].attrs["long_name"], name
    assert ds.sizes["wheelset"] == ds.sizes["wheel"] // 2 == 4
    np.testing.assert_array_equal(ds["wheelset_offset"].values, ds["wheel_offset"].values[0::2])
    assert ds["wheelset_offset"].attrs["units"] == "m"
    np.testing.assert_array_equal(ds["max_wheelset_lateral"].values,
                                  ds["max_wheelset_lateral_per_wheelset"].max("wheelset").values)
    for realisation in (0, 1):
        track, vehicle, kwargs = build(study, study.point((0, realisation)))
        result = simulate(track, vehicle, **kwargs)
        assert result.ok and result.lateral.ok
        quotients = _derailment_quotient_in_the_test(result.lateral, result.setup.window)
        expected = np.array([values.max() for values in quotients])
        assert np.all(expected > 0)
        run = {"speed_kmh": 0, "realisation": realisation}
        stored = ds["max_derailment_quotient_per_wheel"].isel(run)
        np.testing.assert_allclose(stored.values, expected, rtol=1e-10)
        assert float(ds["max_derailment_quotient"].isel(run)) \
            == pytest.approx(expected.max(), rel=1e-10)
        # the estimated maxima: max(|F1|, |F2|) of the 2 m means every 0.5 m, per wheel and the
        # largest over wheels; below the maxima
        expected = _derailment_quotient_estimate_in_the_test(result.lateral, result.setup.window)
        stored = ds["derailment_quotient_p9985_per_wheel"].isel(run).values
        np.testing.assert_allclose(stored, expected, rtol=1e-10)
        largest = ds["max_derailment_quotient_per_wheel"].isel(run).values
        assert np.all((0 < stored) & (stored <= largest))
        assert float(ds["derailment_quotient_p9985"].isel(run)) == pytest.approx(expected.max(),
                                                                                rel=1e-10)
        expected = np.array([np.percentile(values, 99.85, method="linear")
                             for values in _vertical_force_in_the_test(result.lateral,
                                                                       result.setup.window)])
        np.testing.assert_allclose(ds["vertical_force_p9985_per_wheel"].isel(run).values,
                                   expected, rtol=1e-10)
        assert float(ds["track_shifting_force_ratio_p9985"].isel(run)) <= float(
            ds["track_shifting_force_ratio"].isel(run))
        # per wheelset on the store's wheelset dim, the scalar its largest
        shifting = _track_shifting_force_in_the_test(result.lateral, result.setup.window)
        expected = _track_shifting_estimate_in_the_test(result.lateral, result.setup.window)
        per_wheelset = ds["track_shifting_force_p9985_per_wheelset"].isel(run)
        np.testing.assert_allclose(per_wheelset.values, expected, rtol=1e-10)
        assert float(ds["track_shifting_force_p9985"].isel(run)) == pytest.approx(
            expected.max(), rel=1e-10)
        np.testing.assert_allclose(ds["max_track_shifting_force_per_wheelset"].isel(run).values,
                                   [values.max() for values in shifting], rtol=1e-10)
        axle = result.setup.vehicle.wheel_loads.reshape(-1, 2).sum(axis=1)
        np.testing.assert_allclose(
            ds["track_shifting_force_ratio_p9985_per_wheelset"].isel(run).values,
            expected / (10e3 + axle / 3.0), rtol=1e-10)
        # wheelset yaw and the rail's lateral displacement at the wheel: their peaks in the window
        lateral = result.lateral
        x = lateral.wheel_x
        inside = (x >= result.setup.window[0]) & (x <= result.setup.window[1])
        yaw = lateral.vehicle_state[:, 0, lateral.vehicle.wheelset_dofs[:, 1]]
        np.testing.assert_allclose(ds["max_wheelset_yaw_per_wheelset"].isel(run).values,
                                   [np.abs(yaw[inside[:, 2 * k], k]).max() for k in range(yaw.shape[1])],
                                   rtol=1e-10)
        np.testing.assert_allclose(
            ds["max_rail_lateral_displacement_per_wheel"].isel(run).values,
            [np.abs(lateral.rail_displacement[inside[:, j], j]).max() for j in range(x.shape[1])],
            rtol=1e-10)
        # the frame and body lateral accelerations band-passed 0.4-10 Hz (4th-order Butterworth,
        # zero phase) while a wheel is in the window: r.m.s. and max(|F1|, |F2|), the largest
        # over the frames and the body
        from scipy import signal
        vehicle = lateral.vehicle
        bodies = [d for d in range(vehicle.n_dof) if vehicle.dof_kinds[d] == "lateral"
                  and d not in set(vehicle.wheelset_dofs[:, 0].tolist())]
        sos = signal.butter(4, [0.4, 10.0], btype="bandpass", fs=1.0 / (lateral.time[1] - lateral.time[0]),
                            output="sos")
        band = signal.sosfiltfilt(sos, lateral.vehicle_state[:, 2, bodies], axis=0, padlen=27)
        band = band[inside.any(axis=1)]
        # scipy's filter and the kernels' differ by rounding of the sections, which their poles
        # 1 - |p| = d from the unit circle amplify to ~ eps / d^2 (tests/test_filters.py)
        within = np.finfo(float).eps / (1.0 - np.sqrt(sos[:, 5].max())) ** 2
        assert float(ds["body_lateral_acceleration_rms"].isel(run)) == pytest.approx(
            np.sqrt(np.mean(band**2, axis=0)).max(), rel=within)
        tails = np.abs(np.percentile(band, [0.15, 99.85], axis=0)).max(axis=0)
        assert float(ds["body_lateral_acceleration_p9985"].isel(run)) == pytest.approx(tails.max(), rel=within)
        np.testing.assert_array_equal(
            ds["max_contact_force_per_wheel"].isel(speed_kmh=0, realisation=realisation).values,
            result.summaries()["max_contact_force"])


def test_stored_lateral_histories__are_simulates_own_lateral_result_resampled(lateral_store):
    """Each stored history is the run's own (``simulate``'s ``result.lateral.to_xarray()``,
    the vertical ones ``result.to_xarray()``) linearly interpolated here onto the store's time
    grid (NaN after the run ends), on the wheel or the wheelset dim, with its units and long
    name; the batch ran both realisations through the batched kernel, bit-identical to these
    single runs."""
    import xarray as xr

    from railsweep.kernels import simulate
    from railsweep.kernels.variables import LATERAL_HISTORIES
    from railsweep.pipeline.build import build
    path, study = lateral_store
    ds = xr.open_zarr(path)
    time = ds["time"].values
    np.testing.assert_allclose(np.diff(time), 1e-3, rtol=1e-9)
    for name in STORED_HISTORIES[1:]:
        variable = LATERAL_HISTORIES[name]
        assert ds[name].dims == ("speed_kmh", "realisation") + variable.dims, name
        assert ds[name].attrs["units"] == variable.units, name
        assert ds[name].attrs["long_name"].startswith(variable.long_name), name
    for realisation in (0, 1):
        track, vehicle, kwargs = build(study, study.point((0, realisation)))
        result = simulate(track, vehicle, **kwargs)
        runs = {"vertical": result.to_xarray(), "lateral": result.lateral.to_xarray()}
        for name in STORED_HISTORIES:
            run = runs["vertical" if name == "contact_force" else "lateral"]
            t, values = run["time"].values, run[name].values
            expected = np.full((time.size, values.shape[1]), np.nan)
            inside = time <= t[-1] + 1e-12
            for j in range(values.shape[1]):
                expected[inside, j] = np.interp(time[inside], t, values[:, j])
            stored = ds[name].isel(speed_kmh=0, realisation=realisation).values
            np.testing.assert_array_equal(stored, expected, err_msg=name)
        assert np.nanmax(np.abs(ds["lateral_force"].isel(realisation=realisation).values)) > 0


def test_lateral_history__needs_the_lateral_table():
    raw = small(lateral=False)
    raw["outputs"].update(histories=["contact_force", "track_shifting_force"], history_dt=1e-3)
    with pytest.raises(StudyError, match=r"^outputs\.histories\[1\]: 'track_shifting_force' "
                                         r"is a lateral run's history; it needs a "
                                         r"\[model\.lateral\] table") as error:
        parse_study(raw)
    assert "\n" not in str(error.value)
    raw = small()
    raw["outputs"].update(histories=["wheelset_lateral"], history_dt=1e-3)
    assert parse_study(raw).outputs.histories == ("wheelset_lateral",)


def test_cell__lateral_runs_stepped_together_are_each_runs_own(monkeypatch):
    # the realisations of one cell go through the lateral kernel as one batch (not one by one
    # after a refused batch), and each stored value is that of the run alone
    from railsweep.kernels import lateral_run
    from railsweep.pipeline.execute import run as pipeline_run
    study = parse_study(small(alignment=True, realisations=3))
    points = [study.point((0, r)) for r in range(3)]
    sizes, original = [], lateral_run.run_lateral_batch

    def counted(setups, moving_window=None):
        sizes.append(len(setups))
        return original(setups, moving_window)
    monkeypatch.setattr(lateral_run, "run_lateral_batch", counted)
    together = pipeline_run.run_points(study, points)
    assert sizes == [3]
    alone = [pipeline_run.run_point(study, point) for point in points]
    assert sizes == [3, 1, 1, 1]
    for a, b in zip(together, alone):
        assert a.status == b.status == 0
        for name, value in b.values.items():
            np.testing.assert_array_equal(a.values[name], value, err_msg=name)
    assert together[0].values["max_lateral_force"] != together[1].values["max_lateral_force"]


def test_failed_lateral_run__has_the_status_the_store_knows(monkeypatch):
    from railsweep.kernels import lateral_run
    from railsweep.pipeline.execute import run as pipeline_run
    from railsweep.pipeline import store
    original = lateral_run.run_lateral_batch

    def failing(setups, moving_window=None):   # what one run and a cell's batch both call
        laterals = original(setups, moving_window)
        for lateral in laterals:
            lateral.status = lateral_run.NON_FINITE
        return laterals
    monkeypatch.setattr(lateral_run, "run_lateral_batch", failing)
    study = parse_study(small())
    outcome = pipeline_run.run_point(study, study.point((0, 0)))
    assert outcome.status == store.LATERAL_FAILED
    assert outcome.message == "lateral run: non-finite state"
    assert store.status_reasons()[store.LATERAL_FAILED] == "lateral run failed"
    batched = pipeline_run.run_points(study, [study.point((0, r)) for r in (0, 1)])
    assert [o.status for o in batched] == [store.LATERAL_FAILED] * 2


def test_verify__finds_the_lateral_store_whole_and_a_lost_lateral_value(lateral_store, tmp_path):
    import shutil

    import zarr

    from railsweep.pipeline import store
    from railsweep.pipeline.variables import INSTABILITY_SUMMARIES
    path, study = lateral_store
    # the sum-Y instability criterion needs 100 m of track: NaN in this store's short window
    assert study.model.geometry.evaluation_length < 100.0
    assert not store.summaries_of(study) & set(INSTABILITY_SUMMARIES)
    assert store.summaries_of(study) >= set(store.LATERAL_SCALAR_SUMMARIES) - set(INSTABILITY_SUMMARIES)
    assert store.verify(path) == []
    damaged = tmp_path / "damaged.zarr"
    shutil.copytree(path, damaged)
    array = zarr.open_array(damaged / "max_derailment_quotient", mode="r+")
    array[0, 0] = np.nan       # an ok run without its lateral summary
    assert any("max_derailment_quotient" in line for line in store.verify(damaged))


def test_complete_store__not_damaged_where_a_summary_is_nan_by_definition(lateral_store):
    # the instability criterion is NaN in every run of this short window, so its chunks hold
    # nothing but the fill value; they are written all the same, or a resume would take the
    # missing chunk for a lost one and run the whole study again
    from railsweep.pipeline import store
    from railsweep.pipeline.space import RunSpace
    from railsweep.pipeline.variables import INSTABILITY_SUMMARIES
    path, study = lateral_store
    space = RunSpace(study)
    done = store.read_batch_done(path, space.n_batches)
    assert done.all()
    import xarray as xr
    ds = xr.open_zarr(path)
    assert all(np.isnan(ds[name].values).all() for name in INSTABILITY_SUMMARIES)
    assert store.damaged_batches(path, space, done) == {}


def test_instability_criterion__expected_finite_in_a_window_of_100_m_or_more():
    from railsweep.pipeline import store
    from railsweep.pipeline.variables import INSTABILITY_SUMMARIES
    raw = small()
    raw["model"]["evaluation_length"] = 100.0
    assert set(INSTABILITY_SUMMARIES) <= store.summaries_of(parse_study(raw))
    raw["model"]["evaluation_length"] = 99.0
    assert not set(INSTABILITY_SUMMARIES) & store.summaries_of(parse_study(raw))


def test_lateral_store_without_the_99_85_percent_values__repaired_by_run(lateral_store, tmp_path):
    # a store written before the 99.85 % values and the wheelset dim (same kernel version):
    # verify calls it half-made, `railsweep run` writes the variables and reruns its batch
    import shutil

    import xarray as xr
    import zarr

    from railsweep.pipeline import store
    from railsweep.pipeline.cli import main
    path, study = lateral_store
    old = tmp_path / "old.zarr"
    shutil.copytree(path, old)
    original = xr.open_zarr(path)
    newer = [name for name in original.variables
             if "p9985" in name or "wheelset" in original[name].dims]
    assert "wheelset" in newer and "derailment_quotient_p9985" in newer
    for name in newer:
        shutil.rmtree(old / name)
    with store.quiet_warnings():
        zarr.consolidate_metadata(str(old))
    assert any("half-made" in line for line in store.verify(old))
    (tmp_path / "old.toml").write_text(_toml(store_study(old)))
    assert main(["run", str(tmp_path / "old.toml"), "--no-progress"]) == 0
    assert store.verify(old) == []
    repaired = xr.open_zarr(old)
    for name in newer:
        np.testing.assert_array_equal(repaired[name].values, original[name].values, err_msg=name)


# --- the report -------------------------------------------------------------------------------

def test_report__lateral_section_for_lateral_studies_only(lateral_store, tmp_path):
    import re

    import pandas as pd
    import xarray as xr

    from railsweep.kernels.running_safety import prudhomme_limit
    from railsweep.pipeline.report import write as report
    from test_report import _write_synthetic
    path, _ = lateral_store
    # the lateral section and the histories alone (test_report__writes_only_the_sections_asked_for:
    # the others are left out, not changed)
    index = report.write_report(path, tmp_path / "lateral", sections=["lateral", "histories"])
    page = index.read_text()
    assert re.findall(r'<section id="([^"]+)"', page) == ["header", "histories", "lateral"]
    assert (tmp_path / "lateral" / "lateral_vs_speed.png").exists()
    for name in STORED_HISTORIES:   # the stored histories drawn, per wheel and per wheelset
        assert (tmp_path / "lateral" / f"history_{name}.png").exists(), name
    rows = pd.read_csv(tmp_path / "lateral" / "time_histories.csv")
    shifting = rows[rows["quantity"] == "track-shifting force sum Y"]
    assert set(shifting["wheelset"].dropna().astype(int)) == {0, 1, 2, 3}
    assert "Nadal" in page and ("Prud&#39;homme" in page or "Prud'homme" in page)
    assert "Q(t) from the vertical run, plus each wheelset" in page
    table = pd.read_csv(tmp_path / "lateral" / "lateral.csv")
    ds = xr.open_zarr(path)
    for statistic, quotient_name, shifting_name in (
            ("max", "max_derailment_quotient", "max_track_shifting_force"),
            ("99.85 %", "derailment_quotient_p9985", "track_shifting_force_p9985")):
        rows = table[table["statistic"] == statistic]
        quotient = rows[rows["quantity"].str.startswith("Y/Q")]["value"]
        assert float(quotient.max()) == pytest.approx(float(ds[quotient_name].max()), rel=1e-12)
        shifting = rows[rows["quantity"].str.startswith("sum Y")]["value"]
        assert float(shifting.max()) == pytest.approx(float(ds[shifting_name].max()) / 1e3,
                                                      rel=1e-12)
    # the key-results paragraph names the 99.85 % values beside the maxima
    key = re.search(r"Key results[^<]*", page).group(0)
    assert "Y/Q, 99.85 %" in key and "sum Y 99.85 % / Prud" in key
    assert "their 0.15 % and 99.85 % values, sampled every 0.5 m of track" in page
    axle = float(ds["static_wheel_load"].values.reshape(-1, 2).sum(axis=1).max())
    assert f"{prudhomme_limit(axle) / 1e3:.1f} kN" in page
    # a store without [model.lateral] has no lateral section to ask for
    plain, _ = _write_synthetic(tmp_path / "plain.zarr", "plain", "speed_kmh = [100, 200]", 4)
    with pytest.raises(ValueError, match="lateral"):
        report.write_report(plain, tmp_path / "plain", sections=["lateral"])
    assert not (tmp_path / "plain").exists()


def _synthetic_store(raw, path, seed):
    """(space, path, values, rng): the store of study ``raw`` created at ``path`` (one batch of
    every run) and uniform random values in [0.5, 1.5) for each of its variables, the static
    wheel load 54 kN, for a report test to adjust and write."""
    import xarray as xr

    from railsweep.pipeline import store
    from railsweep.pipeline.space import RunSpace
    raw["execution"]["batch_size"] = 100
    space = RunSpace(parse_study(raw))
    store.create(path, space)
    ds = xr.open_zarr(path)
    rng = np.random.default_rng(seed)
    block = space.shape
    values = {name: rng.uniform(0.5, 1.5, block + ds[name].shape[len(block):])
              for name in ds.data_vars if name not in ("status", "run_warnings")}
    values["static_wheel_load"] = np.full(block + (ds.sizes["wheel"],), 54e3)
    return space, path, values, rng


def test_report__draws_the_lateral_estimates_against_conicity_when_it_is_an_axis(tmp_path):
    import re

    import pandas as pd

    from railsweep.pipeline import store
    from railsweep.pipeline.report import write as report
    raw = small(speeds=(160.0, 200.0), store=(tmp_path / "synthetic.zarr").as_posix())
    raw["axes"]["lateral.conicity"] = [0.1, 0.2, 0.3]
    space, path, values, rng = _synthetic_store(raw, tmp_path / "synthetic.zarr", seed=3)
    block = space.shape
    values["max_derailment_quotient"] = rng.uniform(0.05, 0.4, block)
    values["max_track_shifting_force"] = rng.uniform(5e3, 30e3, block)
    values["derailment_quotient_p9985"] = 0.9 * values["max_derailment_quotient"]
    values["status"] = np.zeros(block, dtype="int8")
    store.write_batch(path, space, 0, values)
    index = report.write_report(path, tmp_path / "report", sections=["lateral"])
    assert "lateral" in set(re.findall(r'<section id="([^"]+)"', index.read_text()))
    assert (tmp_path / "report" / "lateral_vs_speed.png").exists()
    assert (tmp_path / "report" / "lateral_vs_conicity.png").exists()
    table = pd.read_csv(tmp_path / "report" / "lateral.csv")
    against = table[(table["against"] == "lateral_conicity") & table["quantity"].str.startswith("Y/Q")]
    for statistic, name in (("max", "max_derailment_quotient"),
                            ("99.85 %", "derailment_quotient_p9985")):
        largest = values[name].max(axis=-1)     # over the realisations
        rows = against[against["statistic"] == statistic]
        for s, speed in enumerate((160.0, 200.0)):
            for c, conicity in enumerate((0.1, 0.2, 0.3)):
                row = rows[np.isclose(rows["speed_kmh"].astype(float), speed)
                           & np.isclose(rows["lateral_conicity"].astype(float), conicity)]
                assert len(row) == 1
                assert float(row["value"].iloc[0]) == pytest.approx(largest[s, c], rel=1e-12)
    assert "conical wheels of each run&#39;s equivalent conicity (an axis)" in index.read_text()


def test_report__draws_the_lateral_estimates_of_each_creep_law_of_an_axis(tmp_path):
    import pandas as pd

    from railsweep.pipeline import store
    from railsweep.pipeline.report import write as report
    raw = small(speeds=(160.0, 200.0), store=(tmp_path / "laws.zarr").as_posix())
    raw["model"]["lateral"]["friction_coefficient"] = 0.3
    raw["axes"]["lateral.saturation"] = ["shen_hedrick_elkins", "polach"]
    space, path, values, rng = _synthetic_store(raw, tmp_path / "laws.zarr", seed=11)
    values["max_derailment_quotient"] = rng.uniform(0.05, 0.4, space.shape)
    values["status"] = np.zeros(space.shape, dtype="int8")
    store.write_batch(path, space, 0, values)
    page = report.write_report(path, tmp_path / "report", sections=["lateral"]).read_text()
    assert "each run&#39;s law (an axis: Shen, Hedrick and Elkins&#39; law or Polach&#39;s law)" in page.replace(
        "'", "&#39;")
    table = pd.read_csv(tmp_path / "report" / "lateral.csv")
    rows = table[(table["against"] == "speed_kmh") & (table["statistic"] == "max")
                 & table["quantity"].str.startswith("Y/Q")]
    largest = values["max_derailment_quotient"].max(axis=-1)   # over the realisations
    for s, speed in enumerate((160.0, 200.0)):
        for k, law in enumerate(("shen_hedrick_elkins", "polach")):
            row = rows[np.isclose(rows["speed_kmh"], speed) & (rows["lateral_saturation"] == law)]
            assert len(row) == 1 and float(row["value"].iloc[0]) == pytest.approx(largest[s, k], rel=1e-12)


def test_report__says_the_conicity_is_sampled_in_a_sensitivity_study(tmp_path):
    # the lateral section's words: the conicity of each run, drawn by the samples, not the
    # study's nominal value; the axle load and the Prud'homme limit it gives, both named
    import re

    from railsweep.kernels.running_safety import prudhomme_limit
    from railsweep.pipeline import store
    from railsweep.pipeline.report import write as report
    raw = small(realisations=1, store=(tmp_path / "sobol.zarr").as_posix())
    raw["sensitivity"] = {"n": 4, "parameters": {"lateral.conicity": {
        "distribution": "uniform", "lower": 0.1, "upper": 0.3}}}
    space, path, values, _ = _synthetic_store(raw, tmp_path / "sobol.zarr", seed=5)
    values["status"] = np.zeros(space.shape, dtype="int8")
    store.write_batch(path, space, 0, values)
    page = report.write_report(path, tmp_path / "report", sections=["lateral"]).read_text()
    lateral = page[page.index('<section id="lateral"'):]
    text = re.sub(r"\s+", " ", lateral)
    assert ("conical wheels of each run&#39;s equivalent conicity, a parameter the Sobol sensitivity "
            "study&#39;s samples draw from its uniform distribution") in text
    assert f"conicity {raw['model']['lateral']['conicity']:g}" not in text
    axle = 2 * 54e3   # _synthetic_store's static wheel loads
    assert f"P0 the static axle load ({axle / 1e3:.1f} kN here: a limit of {prudhomme_limit(axle) / 1e3:.1f} kN)" in text
    # and the estimates are drawn against each sample's conicity
    import pandas as pd
    import xarray as xr
    assert (tmp_path / "report" / "lateral_vs_sampled_conicity.png").exists()
    table = pd.read_csv(tmp_path / "report" / "lateral.csv")
    sampled = table[(table["against"] == "lateral.conicity") & table["quantity"].str.startswith("Y/Q")
                    & (table["statistic"] == "99.85 %")]
    ds = xr.open_zarr(path)
    conicity = ds["lateral.conicity"].values
    assert len(sampled) == ds.sizes["sample"]
    for _, row in sampled.iterrows():
        sample = int(row["sample"])
        assert float(row["lateral.conicity"]) == conicity[sample]
        largest = values["derailment_quotient_p9985"][0, sample].max()   # speed 0, over realisations
        assert float(row["value"]) == pytest.approx(largest, rel=1e-12)


# --- deterministic lateral defects ------------------------------------------------------------

def _kink(x, position, amplitude, length):
    """The triangular alignment kink written out: amplitude at position, 0 at +/- length / 2."""
    return amplitude * np.clip(1.0 - np.abs(x - position) / (0.5 * length), 0.0, None)


def test_lateral_defect__needs_the_lateral_run_and_a_known_rail():
    raw = small(lateral=False)
    raw["model"]["irregularity"] = {"alignment_kink": {"amplitude_mm": 5.0, "length_m": 2.0,
                                                       "position_m": 1.0}}
    with pytest.raises(StudyError, match=r"^model\.irregularity\.alignment_kink: a lateral defect "
                                         r"needs the lateral run"):
        parse_study(raw)
    raw = small()
    raw["model"]["irregularity"] = {"alignment_sinusoid": {"amplitude_mm": 2.0, "wavelength_m": 20.0,
                                                           "rail": "middle"}}
    with pytest.raises(StudyError, match=r"^model\.irregularity\.alignment_sinusoid\.rail: "):
        parse_study(raw)
    raw["model"]["irregularity"]["alignment_sinusoid"].update(rail="left", amplitude_mm=0.0)
    with pytest.raises(StudyError, match=r"alignment_sinusoid\.amplitude_mm"):
        parse_study(raw)


def test_lateral_defects__are_the_runs_lateral_rail_positions_at_the_wheels():
    # a kink on the right rail only and a tapered alignment sinusoid under both, no random
    # alignment: each wheel's lateral rail position in the run is the closed form at its x
    from railsweep.kernels import simulate
    from railsweep.pipeline.build import build
    raw = small(realisations=1)
    raw["monte_carlo"]["psd"] = "none"
    raw["monte_carlo"].pop("cross_level_psd", None)
    raw["model"]["irregularity"] = {
        "alignment_kink": {"amplitude_mm": 6.0, "length_m": 2.0, "position_m": 1.5, "rail": "right"},
        "alignment_sinusoid": {"amplitude_mm": 1.5, "wavelength_m": 4.0, "start_m": -2.0,
                               "length_m": 8.0, "taper_m": 1.0}}
    study = parse_study(raw)
    track, vehicle, kwargs = build(study, study.point((0, 0)))
    result = simulate(track, vehicle, **kwargs)
    assert result.ok and result.lateral.ok
    start = result.setup.window[0]
    x = result.lateral.wheel_x
    s0, s1 = start - 2.0, start + 6.0
    phase = 2 * np.pi * (x - s0) / 4.0
    taper = np.ones_like(x)
    rise, fall = (x >= s0) & (x < s0 + 1.0), (x > s1 - 1.0) & (x <= s1)
    taper[rise] = np.sin(0.5 * np.pi * (x[rise] - s0) / 1.0) ** 2
    taper[fall] = np.sin(0.5 * np.pi * (s1 - x[fall]) / 1.0) ** 2
    sinusoid = np.where((x >= s0) & (x <= s1), 1.5e-3 * np.sin(phase) * taper, 0.0)
    kink = _kink(x, start + 1.5, 6e-3, 2.0)
    expected = sinusoid + np.where(np.arange(x.shape[1]) % 2 == 1, kink, 0.0)
    # r_y in the kernel's left-positive axis; the sinusoid on its 100-per-wavelength grid
    # interpolated linearly: (pi / 100)^2 / 8 of its amplitude
    np.testing.assert_allclose(-result.lateral.rail_lateral, expected, rtol=0,
                               atol=1.5e-3 * (np.pi / 100) ** 2 / 8 + 1e-12)
    assert np.abs(kink).max() > 5e-3 and np.abs(result.lateral.lateral_force).max() > 100.0


# --- lateral track and suspension fields --------------------------------------------------------

def test_lateral_fields__given_or_swept_reach_the_lateral_track_and_vehicle():
    from railsweep.kernels import lateral_vehicles as lv
    from railsweep.pipeline.build import build
    from railsweep.pipeline.space import field_units
    raw = small(realisations=1)
    raw["model"]["lateral"].update(pad_lateral_stiffness=60e6, ballast_lateral_damping=8e4)
    raw["axes"]["lateral.primary_longitudinal_stiffness"] = [10e6, 40e6]
    study = parse_study(raw)
    assert dict(study.model.lateral.fields) == {"pad_lateral_stiffness": 60e6,
                                                "ballast_lateral_damping": 8e4}
    assert field_units("lateral.primary_longitudinal_stiffness") == "N/m"
    assert field_units("lateral.secondary_lateral_damping") == "N s/m"
    p = lv.MANCHESTER_BENCHMARK
    for index, k_px in enumerate((10e6, 40e6)):
        _, _, kwargs = build(study, study.point((0, index, 0)))
        options = kwargs["lateral"]
        assert options.track.pad_lateral_stiffness == 60e6
        assert options.track.ballast_lateral_damping == 8e4
        assert options.track.ballast_lateral_stiffness == 50e6     # LateralTrack's default
        vehicle = options.vehicle
        yaw = vehicle.wheelset_dofs[0, 1]
        frame_yaw = [d for d in range(vehicle.n_dof) if vehicle.dof_kinds[d] == "yaw"
                     and d not in vehicle.wheelset_dofs[:, 1]][1]   # [body, front frame, ...]
        # the wheelset's yaw stiffness to its frame: 2 k_px d^2 (d the primary semi-spacing)
        assert vehicle.stiffness[yaw, frame_yaw] == pytest.approx(
            -2 * k_px * p["primary_semi_spacing"] ** 2, rel=1e-12)
    # a study without the fields keeps its table (and its hash) as before
    plain = parse_study(small()).definition()["model"]["lateral"]
    assert set(plain) == {"vehicle", "conicity", "friction_coefficient"}


def test_lateral_field__out_of_range_or_unknown_is_refused_in_one_line():
    raw = small()
    raw["model"]["lateral"]["pad_lateral_stiffness"] = 1.0
    with pytest.raises(StudyError, match=r"^model\.lateral\.pad_lateral_stiffness: 1 is outside "
                                         r"\[10000, 1e\+11\] N/m$"):
        parse_study(raw)
    raw = small()
    raw["model"]["lateral"].update(vehicle="wheelset", yaw_damper_stiffness=6e6)
    raw["model"]["vehicle"] = {"preset": "benchmark_car_3d"}
    with pytest.raises(StudyError, match=r"yaw_damper_\*: the wheelset has no bogie frame"):
        parse_study(raw)
    raw = small()
    raw["axes"]["lateral.yaw_damping"] = [1.0, 2.0]
    with pytest.raises(StudyError, match=r"unknown lateral field 'yaw_damping'; known: "
                                         r"lateral\.conicity, "):
        parse_study(raw)


def test_lateral_fields__are_sobol_parameters_whose_samples_reach_the_run():
    from railsweep.pipeline.build import build
    raw = small(realisations=1)
    raw["sensitivity"] = {"method": "sobol", "n": 4, "second_order": False, "seed": 1,
                          "parameters": {
                              "lateral.pad_lateral_stiffness": {"distribution": "uniform",
                                                                "lower": 20e6, "upper": 60e6},
                              "lateral.secondary_lateral_damping": {"distribution": "uniform",
                                                                    "lower": 1e4, "upper": 5e4}}}
    from railsweep.pipeline.space import sobol_samples
    study = parse_study(raw)
    samples = sobol_samples(study.sensitivity)
    point = study.point((0, 3, 0), samples)
    assert point.fields["lateral.pad_lateral_stiffness"] == samples[3, 0]
    _, _, kwargs = build(study, point)
    assert kwargs["lateral"].track.pad_lateral_stiffness == point.fields["lateral.pad_lateral_stiffness"]
    assert 20e6 <= point.fields["lateral.pad_lateral_stiffness"] <= 60e6


# --- the linear critical speed in the store ([model.lateral] stability) -----------------------

STABILITY = REPO / "studies" / "lateral_stability.toml"


def test_shipped_stability_study__stores_each_cells_critical_speed(tmp_path):
    # the shipped study on 2 conicities x 2 yaw-damper stiffnesses: each cell's stored critical
    # speed and hunting frequency are the eigenvalue search's for that cell's lateral car (its
    # yaw dampers added as with_yaw_dampers adds them) at the vertical car's axle load, and the
    # run's speed over it
    from railsweep.kernels import lateral_stability, lateral_vehicles
    from railsweep.pipeline.cli import main
    import xarray as xr
    raw = tomllib.loads(STABILITY.read_text())
    raw["axes"]["lateral.conicity"] = [0.1, 0.3]
    raw["axes"]["lateral.yaw_damper_stiffness"] = [2e6, 20e6]
    raw["model"].update(evaluation_length=2.0, run_in=2.0, boundary=3.0)
    raw["outputs"]["store"] = (tmp_path / "stability.zarr").as_posix()
    raw["execution"].update(batch_size=4, workers=1)   # one batch: run in this process
    path = tmp_path / "stability.toml"
    path.write_text(_toml(raw))
    assert main(["run", str(path), "--no-progress"]) == 0
    ds = xr.open_zarr(tmp_path / "stability.zarr")
    assert (ds["status"].values == 0).all()
    assert ds["critical_speed"].attrs["units"] == "m/s"
    assert ds["hunting_frequency"].attrs["units"] == "Hz"
    from railsweep.kernels import presets
    axle_load = float(np.mean(presets.vehicle("benchmark_car_3d").wheel_loads.reshape(-1, 2)
                              .sum(axis=1)))
    for i, conicity in enumerate((0.1, 0.3)):
        for j, k_y in enumerate((2e6, 20e6)):
            car = lateral_vehicles.with_yaw_dampers(
                lateral_vehicles.benchmark_car(conicity), [4, 6], body_yaw_dof=2,
                damping=250e3, stiffness=k_y)
            (v_c, f_c), _ = lateral_stability.search_critical_speeds(car, axle_load)
            cell = ds.isel(speed_kmh=0, lateral_conicity=i, lateral_yaw_damper_stiffness=j,
                           realisation=0)
            assert float(cell["critical_speed"]) == pytest.approx(v_c, rel=1e-12)
            assert float(cell["hunting_frequency"]) == pytest.approx(f_c, rel=1e-12)
            assert float(cell["speed_over_critical"]) == pytest.approx(160 / 3.6 / v_c, rel=1e-12)
    speeds = ds["critical_speed"].isel(speed_kmh=0, realisation=0).values
    # yaw dampers delay the car's hunting at both conicities
    for i, conicity in enumerate((0.1, 0.3)):
        (plain, _), _ = lateral_stability.search_critical_speeds(
            lateral_vehicles.benchmark_car(conicity), axle_load)
        assert np.all(speeds[i] > plain)
    # the report draws them against the conicity and tables them in km/h
    import pandas as pd

    from railsweep.pipeline.report import write as report
    index = report.write_report(tmp_path / "stability.zarr", tmp_path / "report", sections=["lateral"])
    assert (index.parent / "critical_speed.png").exists()
    # one speed: the values section draws against the other swept axis, one line per conicity
    from railsweep.pipeline.report import data as rd
    from railsweep.pipeline.report.figures import Figures
    figures = Figures(tmp_path, ds, rd.design(ds))
    assert figures.values_axis() == "lateral_yaw_damper_stiffness"
    assert figures.hue == "lateral_conicity"
    output = next(o for o in rd.outputs(ds) if o.name == "critical_speed")
    values = figures.values(rd.value_table(ds, output), output, "values.png")
    assert values["title"].endswith("vs lateral yaw damper stiffness")
    assert "lateral yaw damper stiffness [N/m]" in values["texts"]
    table = pd.read_csv(index.parent / "critical_speed.csv")
    np.testing.assert_allclose(np.sort(table["critical speed [km/h]"].values),
                               np.sort(speeds.ravel() * 3.6), rtol=1e-12)


def test_stability__refused_outside_its_tracks_and_absent_from_studies_without_it():
    raw = small()
    raw["model"]["lateral"]["stability"] = "stiff"
    with pytest.raises(StudyError, match=r"^model\.lateral\.stability: "):
        parse_study(raw)
    assert "stability" not in parse_study(small()).definition()["model"]["lateral"]


def test_load_transfer__on_by_default_off_when_asked_and_refused_unless_a_boolean():
    from railsweep.pipeline.build import build
    default = parse_study(small(realisations=1))
    assert default.model.lateral.load_transfer is True
    assert "load_transfer" not in default.definition()["model"]["lateral"]   # the hash as before
    raw = small(realisations=1)
    raw["model"]["lateral"]["load_transfer"] = True
    assert parse_study(raw).hash == default.hash
    raw["model"]["lateral"]["load_transfer"] = False
    off = parse_study(raw)
    assert off.hash != default.hash and off.model.lateral.load_transfer is False
    assert type(off).from_json(off.to_json()) == off
    for study, expected in ((default, True), (off, False)):
        _, _, kwargs = build(study, study.point((0, 0)))
        assert kwargs["lateral"].load_transfer is expected
    raw["model"]["lateral"]["load_transfer"] = "yes"
    with pytest.raises(StudyError, match=r"^model\.lateral\.load_transfer: expected true or false"):
        parse_study(raw)


def _check_lateral_choice(raw, key, default, other):
    """(plain, asked) of the [model.lateral] choice ``key`` of study ``raw`` (one run per speed):
    ``default`` when omitted, and then absent from the definition (the hash as before), the same
    hash when given as the default, ``other`` when asked (its own hash, kept through JSON); each
    reaching the run's LateralOptions, and the schema listing both with the default. ``raw``
    is left with ``other``."""
    from railsweep.pipeline.build import build
    plain = parse_study(raw)
    assert getattr(plain.model.lateral, key) == default
    assert key not in plain.definition()["model"]["lateral"]
    raw["model"]["lateral"][key] = default
    assert parse_study(raw).hash == plain.hash
    raw["model"]["lateral"][key] = other
    asked = parse_study(raw)
    assert asked.hash != plain.hash and getattr(asked.model.lateral, key) == other
    assert type(asked).from_json(asked.to_json()) == asked
    for study, expected in ((plain, default), (asked, other)):
        assert getattr(build(study, study.point((0, 0))).kwargs["lateral"], key) == expected
    schema = study_schema()["properties"]["model"]["properties"]["lateral"]["properties"][key]
    assert schema["enum"] == [default, other] and schema["default"] == default
    return plain, asked


def test_coupling__one_way_by_default_two_way_when_asked_refused_unless_it_can_be():
    raw = small(realisations=1)
    _check_lateral_choice(raw, "coupling", "one_way", "two_way")
    raw["model"]["lateral"]["coupling"] = "both"
    with pytest.raises(StudyError, match=r"^model\.lateral\.coupling: "):
        parse_study(raw)
    raw["model"]["lateral"].update(coupling="two_way", load_transfer=False)
    with pytest.raises(StudyError, match=r"^model\.lateral\.coupling: 'two_way' passes the load transfer "
                                         r"to the vertical run; it needs load_transfer = true$"):
        parse_study(raw)
    raw["model"]["lateral"]["load_transfer"] = True
    raw["model"]["track"]["rails"] = 1
    with pytest.raises(StudyError, match=r"^model\.lateral\.coupling: 'two_way' needs the vertical run on two "
                                         r"rails \(model\.track rails = 2\), got rails = 1$"):
        parse_study(raw)


def test_saturation__shen_hedrick_elkins_by_default_polach_when_asked_and_only_with_a_friction_coefficient():
    from railsweep.pipeline.build import build
    from railsweep.pipeline.execute.labels import creep_words
    raw = small(realisations=1)
    raw["model"]["lateral"]["friction_coefficient"] = 0.3
    _, polach = _check_lateral_choice(raw, "saturation", "shen_hedrick_elkins", "polach")
    assert creep_words(polach) == "creep forces by Kalker's linear law saturated at mu Q by Polach's law (mu 0.3)"
    raw["model"]["lateral"]["saturation"] = "fastsim"
    with pytest.raises(StudyError, match=r"^model\.lateral\.saturation: "):
        parse_study(raw)
    # without mu the creep law is linear: Polach's law would go unused, so it is refused
    raw["model"]["lateral"].update(saturation="polach")
    del raw["model"]["lateral"]["friction_coefficient"]
    with pytest.raises(StudyError, match=r"^model\.lateral\.saturation: 'polach' saturates the creep forces at "
                                         r"mu Q and needs friction_coefficient \(in \[model\.lateral\], an axis "
                                         r"or a sensitivity parameter\), accepted \(0, 2\]$"):
        parse_study(raw)
    assert creep_words(parse_study(small(realisations=1))) == (
        "creep forces by Kalker's linear law (no friction coefficient given)")
    # mu an axis (or a sensitivity parameter): each run saturates at its own
    raw["axes"]["lateral.friction_coefficient"] = [0.2, 0.4]
    swept = parse_study(raw)
    assert [build(swept, swept.point((0, k, 0))).kwargs["lateral"].friction_coefficient
            for k in (0, 1)] == [0.2, 0.4]
    assert creep_words(swept).endswith("by Polach's law (mu each run's own (an axis))")
    # the law an axis: each run's own, compared in one study
    raw = small(realisations=1)
    raw["axes"]["lateral.saturation"] = ["shen_hedrick_elkins", "polach"]
    with pytest.raises(StudyError, match=r"^axes\.\"lateral\.saturation\": 'polach' saturates the creep forces"):
        parse_study(raw)
    raw["model"]["lateral"]["friction_coefficient"] = 0.3
    laws = parse_study(raw)
    assert [build(laws, laws.point((0, k, 0))).kwargs["lateral"].saturation
            for k in (0, 1)] == ["shen_hedrick_elkins", "polach"]
    assert creep_words(laws).endswith("by each run's law (an axis: Shen, Hedrick and Elkins' law or "
                                      "Polach's law) (mu 0.3)")
    raw["axes"]["lateral.saturation"] = ["polach", "fastsim"]
    with pytest.raises(StudyError, match=r"^axes\.\"lateral\.saturation\"\[1\]: "):
        parse_study(raw)
    del raw["axes"]["lateral.saturation"]
    raw["sensitivity"] = {"n": 4, "parameters": {"lateral.saturation": {
        "distribution": "uniform", "lower": 0.0, "upper": 1.0}}}
    with pytest.raises(StudyError, match=r"unknown numeric lateral field 'saturation'"):
        parse_study(raw)


def test_run_header__says_how_the_load_transfer_reaches_the_track_and_which_creep_law_acts():
    # `railsweep run` names the coupling (a one-way study's track forces leave the transfer out)
    # and the creep law
    from railsweep.pipeline.execute.labels import header_lines
    raw = small(realisations=1)
    assert header_lines(parse_study(raw))[-1].startswith(
        "lateral: one-way: each wheelset's roll load transfer in the lateral run's Q only, the "
        "vertical run's track forces without it")
    raw["model"]["lateral"]["coupling"] = "two_way"
    assert header_lines(parse_study(raw))[-1].startswith(
        "lateral: two-way coupled: the vertical run's wheels take each wheelset's roll load transfer")
    raw["model"]["lateral"].update(coupling="one_way", load_transfer=False)
    assert header_lines(parse_study(raw))[-1].endswith(
        "no load transfer ([model.lateral] load_transfer); creep forces by Kalker's linear law (no friction "
        "coefficient given)")
    raw["model"]["lateral"].update(friction_coefficient=0.3, saturation="polach")
    assert header_lines(parse_study(raw))[-1].endswith(
        "; creep forces by Kalker's linear law saturated at mu Q by Polach's law (mu 0.3)")
    assert not any(line.startswith("lateral:") for line in header_lines(parse_study(small(lateral=False))))


def test_cell__two_way_coupled_runs_stepped_together_are_each_runs_own():
    # the cell's runs go through coupling.couple together (vertical and lateral batches, each run
    # settling on its own) and each stored value is that of the run alone; the vertical run's own
    # summaries now differ from the one-way study's (its rails take the transfer)
    from railsweep.pipeline.execute import run as pipeline_run
    raw = small(alignment=True, realisations=2)
    one_way = parse_study(raw)
    raw["model"]["lateral"]["coupling"] = "two_way"
    study = parse_study(raw)
    points = [study.point((0, r)) for r in range(2)]
    together = pipeline_run.run_points(study, points)
    alone = [pipeline_run.run_point(study, point) for point in points]
    for a, b in zip(together, alone):
        assert a.status == b.status == 0, (a.message, b.message)
        for name, value in b.values.items():
            np.testing.assert_array_equal(a.values[name], value, err_msg=name)
    assert all(2 <= o.values["coupling_passes"] <= 8 for o in together)
    plain = pipeline_run.run_point(one_way, one_way.point((0, 0)))
    assert "coupling_passes" not in plain.values
    seats = "max_pad_force_per_rail"
    assert seats in plain.values
    assert not np.array_equal(plain.values[seats], together[0].values[seats])
    quotient = "max_derailment_quotient"
    assert not np.array_equal(plain.values[quotient], together[0].values[quotient])


def test_two_way_store__keeps_each_runs_passes_and_the_report_says_them(tmp_path):
    # `railsweep run` of a two-way study: the store has coupling_passes (units, long_name) beside
    # the lateral summaries and verifies clean; the report's lateral section counts the passes
    import re

    import xarray as xr

    from railsweep.kernels import coupling
    from railsweep.pipeline import store
    from railsweep.pipeline.cli import main
    from railsweep.pipeline.report import write as report
    raw = small(alignment=True, store=(tmp_path / "two.zarr").as_posix())
    raw["execution"]["batch_size"] = 2
    raw["model"]["lateral"]["coupling"] = "two_way"
    (tmp_path / "two.toml").write_text(_toml(raw))
    assert main(["run", str(tmp_path / "two.toml"), "--no-progress"]) == 0
    ds = xr.open_zarr(tmp_path / "two.zarr")
    passes = ds["coupling_passes"]
    assert passes.attrs["units"] == "1" and "until the load transfer settled" in passes.attrs["long_name"]
    values = passes.values.astype(int).ravel()
    assert np.all((values >= 2) & (values <= coupling.MAX_PASSES))
    assert store.verify(tmp_path / "two.zarr") == []
    page = report.write_report(tmp_path / "two.zarr", tmp_path / "report", sections=["lateral"]).read_text()
    counts = ", ".join(f"{n} passes {k} run{'s' if k > 1 else ''}"
                       for n, k in zip(*np.unique(values, return_counts=True)))
    assert f"of the largest static wheel load ({counts})" in page
    assert "coupling_passes" not in set(re.findall(r"envelope_(\w+)\.png", page))


def test_frame_heights__both_give_the_lateral_vehicle_its_frames_roll_moments_one_alone_refused():
    from railsweep.pipeline.build import build
    plain = parse_study(small(realisations=1))
    assert build(plain, plain.point((0, 0))).kwargs["lateral"].vehicle.roll_moments is None
    raw = small(realisations=1)
    raw["model"]["lateral"].update(secondary_height=0.9, frame_height=0.6)
    study = parse_study(raw)
    assert study.hash != plain.hash
    vehicle = build(study, study.point((0, 0))).kwargs["lateral"].vehicle
    assert vehicle.roll_moments.shape == (3, 4, vehicle.n_dof)
    raw["model"]["lateral"].pop("frame_height")
    with pytest.raises(StudyError, match=r"lateral\.secondary_height, lateral\.frame_height: both"):
        parse_study(raw)


def test_stability_values__nan_when_the_search_fails_or_finds_none(monkeypatch):
    # a search that raises (the flexible track's Newton iteration) or finds no critical speed
    # in the range gives NaN, and the run stays a run
    from types import SimpleNamespace

    from railsweep.kernels import lateral_stability, lateral_vehicles, presets
    from railsweep.pipeline.execute import run
    car = presets.vehicle("benchmark_car_3d")
    options = SimpleNamespace(vehicle=lateral_vehicles.benchmark_car(0.37), track=None)

    def fails(*args):
        raise ValueError("lateral_stability: Newton's method did not converge")
    for search in (fails, lambda *args: ("stable up to 1000.0 km/h", None)):
        run._stability_cache.clear()
        monkeypatch.setattr(lateral_stability, "search_critical_speeds", search)
        values = run.stability_values(options, car, 50.0, "rigid", None)
        assert all(np.isnan(v) for v in values.values())
    run._stability_cache.clear()


# --- a profile pair instead of a conicity ----------------------------------------------------

def _cone_profiles(conicity=0.15):
    """[model.lateral.profiles] of conical wheels on knife-edge rails whose equivalent conicity
    is ``conicity`` (the cone of lateral_vehicles.conical_geometry: tan(gamma) = lambda b /
    (b + r0 lambda)), r0 = 0.46 m, b = 0.75 m."""
    slope = conicity * 0.75 / (0.75 + 0.46 * conicity)
    lateral = [round(-0.03 + 0.005 * k, 6) for k in range(15)]
    return {"wheel_lateral_m": lateral, "wheel_radius_m": [0.46 - slope * s for s in lateral],
            "rail_lateral_m": [0.0], "rail_height_m": [0.0]}


def _with_profiles(raw, profiles):
    raw["model"]["lateral"].pop("conicity")
    raw["model"]["lateral"]["profiles"] = profiles
    return raw


def test_profiles__parsed_built_into_the_run_and_held_by_the_store_identity():
    from railsweep.kernels import contact_geometry as cg
    from railsweep.pipeline.build import build
    from railsweep.pipeline.identity import resolved_model
    profiles = _cone_profiles()
    study = parse_study(_with_profiles(small(), profiles))
    lateral = study.model.lateral
    assert lateral.conicity is None and lateral.profiles.half_gauge_m == 0.75
    assert lateral.profiles.max_displacement_m == 0.015 and lateral.profiles.displacement_step_m == 0.0005
    assert type(study).from_json(study.to_json()) == study
    assert study.hash != parse_study(small()).hash
    # the run's lateral vehicle rides on the pair's contact-point table, rows every 0.5 mm
    expected = cg.profile_table(cg.WheelProfile(profiles["wheel_lateral_m"], profiles["wheel_radius_m"]),
                                cg.RailHead([0.0], [0.0]), 0.0005 * np.arange(-30, 31), 0.75)
    geometry = build(study, study.point((0, 0))).kwargs["lateral"].vehicle.geometry
    for name in ("displacement", "rolling_radius_difference", "contact_angle_difference", "roll_angle",
                 "gravitational_force"):
        np.testing.assert_array_equal(getattr(geometry, name), getattr(expected, name))
    assert geometry.conicity == pytest.approx(0.15, rel=1e-4)
    identity = resolved_model(study)["lateral_vehicle"]["geometry"]
    np.testing.assert_array_equal(identity["rolling_radius_difference"], expected.rolling_radius_difference)


def test_profiles_of_a_cone_on_knife_edges__run_as_the_conicity_study():
    # a cone on knife edges is linear geometry to first order: the pair's table gives the
    # lateral forces and wheelset displacements of the conicity study of the same cone within
    # 1e-3 of their peaks (the wheelsets' displacements, a few mm over b = 0.75 m, leave
    # second-order terms of some 1e-3 and below)
    from railsweep.kernels import simulate
    from railsweep.pipeline.build import build
    runs = []
    for raw in (small(alignment=True, realisations=1), _with_profiles(small(alignment=True, realisations=1),
                                                                       _cone_profiles())):
        study = parse_study(raw)
        track, vehicle, kwargs = build(study, study.point((0, 0)))
        result = simulate(track, vehicle, **kwargs)
        assert result.ok and result.lateral.ok
        runs.append(result.lateral)
    conical, tabled = runs
    peak = np.abs(conical.lateral_force).max()
    assert peak > 1e3
    assert np.abs(tabled.lateral_force - conical.lateral_force).max() <= 1e-3 * peak
    y = conical.vehicle_state[:, 0]
    assert np.abs(tabled.vehicle_state[:, 0] - y).max() <= 1e-3 * np.abs(y).max()


@pytest.mark.parametrize("edit, match", [
    (lambda raw: raw["model"]["lateral"].update(profiles=_cone_profiles()),
     r"^model\.lateral: give conicity \(conical wheels\) or a \[model\.lateral\.profiles\] table "
     r"\(a profile pair\), not both$"),
    (lambda raw: _with_profiles(raw, {**_cone_profiles(), "wheel_radius_m": [0.46] * 3}),
     r"^model\.lateral\.profiles\.wheel_radius_m: 3 values for 15 wheel_lateral_m; accepted: one per "
     r"wheel_lateral_m$"),
    (lambda raw: _with_profiles(raw, {k: v for k, v in _cone_profiles().items() if k != "rail_height_m"}),
     r"^model\.lateral\.profiles\.rail_height_m: missing"),
    (lambda raw: _with_profiles(raw, {**_cone_profiles(), "wheel_lateral_m": [0.0, 0.01, 0.005] + [0.02] * 12}),
     r"^model\.lateral\.profiles: wheel_profile: lateral must be strictly increasing \[m\]$"),
    (lambda raw: _with_profiles(raw, {**_cone_profiles(), "rail_lateral_m": [0.0, 0.01], "rail_height_m": [0, 0]}),
     r"^model\.lateral\.profiles: rail_head: one point \(a knife edge\) or at least 4$"),
    (lambda raw: _with_profiles(raw, {**_cone_profiles(), "rail_lateral_m": [0.2]}),
     r"^model\.lateral\.profiles: the wheel profile does not reach over the knife edge"),
    (lambda raw: _with_profiles(raw, {**_cone_profiles(), "displacement_step_m": 0.01}),
     r"^model\.lateral\.profiles\.displacement_step_m: 0\.01 is outside \(0, 0\.005\] m$"),
    (lambda raw: (_with_profiles(raw, _cone_profiles()), raw["axes"].update({"lateral.conicity": [0.1, 0.2]})),
     r'^axes\."lateral\.conicity": lateral\.conicity cannot vary: the geometry is the '
     r'\[model\.lateral\.profiles\] table'),
])
def test_bad_profiles__refused_in_one_line_naming_the_field(edit, match):
    raw = small()
    edit(raw)
    with pytest.raises(StudyError, match=match) as info:
        parse_study(raw)
    assert "\n" not in str(info.value)


def test_report__names_the_profile_pairs_centre_conicity(tmp_path):
    import re

    from railsweep.pipeline import store
    from railsweep.pipeline.model import profile_geometry
    from railsweep.pipeline.report import write as report
    raw = _with_profiles(small(store=(tmp_path / "profiles.zarr").as_posix()), _cone_profiles())
    space, path, values, _ = _synthetic_store(raw, tmp_path / "profiles.zarr", seed=5)
    values["status"] = np.zeros(space.shape, dtype="int8")
    store.write_batch(path, space, 0, values)
    page = report.write_report(path, tmp_path / "report", sections=["lateral"]).read_text()
    assert "lateral" in set(re.findall(r'<section id="([^"]+)"', page))
    conicity = profile_geometry(space.study.model.lateral.profiles).conicity
    assert conicity == pytest.approx(0.15, rel=1e-4)
    assert (f"wheel-rail geometry the contact-point table of the study&#39;s wheel and rail profiles "
            f"(equivalent conicity {conicity:.3g} at the centre)") in page.replace("'", "&#39;")



@pytest.mark.parametrize("lateral, words", [
    ({}, "plus each wheelset's roll load transfer of its lateral forces (the vertical run's rail seat "
         "and ballast forces without it)"),
    ({"load_transfer": False}, "no load transfer"),
    ({"secondary_height": 0.9, "frame_height": 0.6}, "and of its bogie frame's roll moment (the "
                                                      "vertical run's rail seat and ballast forces without it)"),
    ({"coupling": "two_way"}, "with each wheelset's roll load transfer of its lateral forces on its "
                              "wheels, the two runs repeated until the transfer settled (the rails and "
                              "sleepers take it)"),
])
def test_report__says_which_load_transfer_the_lateral_run_had(lateral, words):
    # the lateral section's words (test_report__lateral_section_for_lateral_studies_only: on its page)
    from railsweep.pipeline.report.write import load_transfer_words
    raw = small()
    raw["model"]["lateral"].update(lateral)
    assert load_transfer_words(parse_study(raw)).endswith(words)


@pytest.mark.slow
def test_analysis_notebook__draws_the_lateral_views_of_a_lateral_store(tmp_path, monkeypatch):
    # studies/analysis.ipynb on a lateral study's store (two speeds, two conicities, the rigid
    # track's critical speed): no error; its Prud'homme line is the limit the store's own ratio
    # implies (sum Y over its ratio), and its critical speeds are the store's in km/h
    import xarray as xr
    from notebooks import run_analysis_notebook

    from railsweep.pipeline.cli import main
    raw = small(alignment=True, realisations=2, speeds=(160.0, 200.0), store=(tmp_path / "l.zarr").as_posix())
    raw["axes"]["lateral.conicity"] = [0.1, 0.2]
    raw["model"]["lateral"]["stability"] = "rigid"
    (tmp_path / "l.toml").write_text(_toml(raw))
    assert main(["run", str(tmp_path / "l.toml"), "--no-progress", "--workers", "1"]) == 0
    outputs, printed, _ = run_analysis_notebook(
        tmp_path / "l.zarr", monkeypatch,
        "print('LIMITS', limits['track_shifting_force_p9985'][2], frame['critical speed [km/h]'].max())")
    assert not [o for o in outputs if o.get("output_type") == "error"]
    assert sum("image/png" in o.get("data", {}) for o in outputs) >= 4   # envelope, effects, lateral, stability
    prudhomme_kn, critical_kmh = map(float, printed.split("LIMITS")[1].split())
    ds = xr.open_zarr(tmp_path / "l.zarr")
    implied = (ds["track_shifting_force_p9985"] / ds["track_shifting_force_ratio_p9985"]).values / 1e3
    np.testing.assert_allclose(implied, prudhomme_kn, rtol=1e-12)
    assert critical_kmh == pytest.approx(float(ds["critical_speed"].max()) * 3.6, rel=1e-12)


@pytest.mark.slow
def test_analysis_notebook__draws_the_lateral_view_against_a_named_axis(tmp_path, monkeypatch):
    # a lateral store whose only axis besides speed holds names (the creep saturation laws): the
    # notebook's lateral view takes it as its hue and labels each line with the law's name
    from notebooks import run_analysis_notebook

    from railsweep.pipeline import store
    raw = small(speeds=(160.0, 200.0), store=(tmp_path / "laws.zarr").as_posix())
    raw["model"]["lateral"]["friction_coefficient"] = 0.3
    raw["axes"]["lateral.saturation"] = ["shen_hedrick_elkins", "polach"]
    space, path, values, rng = _synthetic_store(raw, tmp_path / "laws.zarr", seed=7)
    values["status"] = np.zeros(space.shape, dtype="int8")
    store.write_batch(path, space, 0, values)
    outputs, printed, _ = run_analysis_notebook(path, monkeypatch, (
        "print('LABELS', *[line.get_label() for line in axes[1].get_lines() if not line.get_label().startswith('_')],"
        " sep='|')"))
    assert not [o for o in outputs if o.get("output_type") == "error"]
    labels = printed.split("LABELS|")[1].strip().split("|")
    assert {label.split(", ")[0] for label in labels} == {"shen_hedrick_elkins", "polach"}
