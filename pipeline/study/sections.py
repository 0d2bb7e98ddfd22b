"""Study files: the sections after ``[model]`` -- ``[axes]`` (speed, stiffness ratio, PSD and
dotted model fields), ``[monte_carlo]`` (with the two-rail cross-level spectrum and the
lateral spectra), ``[sensitivity]``, ``[outputs]`` and ``[execution]`` -- each parsed into its
section of the study (``spec``'s dataclasses) with one-line errors."""

from __future__ import annotations

import dataclasses
import math

from ..model import SUPPORT_DEFECTS, build_track
from .model_sections import POSITIVE_MODEL_FIELDS, check_field_value, check_flat_kinds, field_target
from ..validation import (SECTION_DEFAULTS, StudyError, StudyWarning, boolean, check_known, kind_of,
                         known_table, number, number_list, section_number, show, string,
                         table_of)
from ..spec import (ExecutionSpec, FieldAxis, ModelSpec, MonteCarloSpec, OutputsSpec, PsdAxis,
                   SensitivitySpec, SpeedAxis, StiffnessAxis, UncertainParameter, UntilSpec,
                   frozen)
from ..variables import HISTORY_CHANNELS, LATERAL_HISTORY_CHANNELS, SCALAR_SUMMARIES

STIFFNESS_MODES = ("uniform", "transition")
SENSITIVITY_METHODS = ("sobol", "morris", "latin")
MORRIS_DISTRIBUTIONS = ("uniform", "truncated_normal")   # bounded: the Morris grid's end
                                                          # levels are the bounds
DISTRIBUTIONS = {
    "uniform": ("lower", "upper"),
    "normal": ("mean", "std"),
    "lognormal": ("log_mean", "log_std"),
    "truncated_normal": ("mean", "std", "lower", "upper"),
}
NO_PSD = "none"   # a smooth rail; other PSD names: railsweep.kernels.irregularity.PSD_NAMES
DEFAULT_LAYERS = ("ballast_stiffness", "subgrade_stiffness")

MS_LOOKALIKE_KMH = 100.0   # a high-speed vehicle's km/h list entirely below this looks like m/s
MAX_AXIS_VALUES = 10_000   # values of one axis (0 to 600 km/h in steps of 0.06 km/h)
# vehicle presets of high-speed service (the quarter bogie is a bogie of full_car_hs): for
# them a list of speeds all below 100 km/h fits m/s better (28-360 km/h); freight wagons and
# custom vehicles run at such speeds, so their lists are taken as written
HIGH_SPEED_VEHICLES = ("full_car_hs", "full_car_hs_3d", "train_hs", "quarter_bogie")


def warn_speeds(axes: tuple, model: ModelSpec) -> None:
    import warnings
    speeds = [v for a in axes if a.kind == "speed" for v in a.values]
    vehicle = model.vehicle.get("preset")
    if speeds and max(speeds) < MS_LOOKALIKE_KMH and vehicle in HIGH_SPEED_VEHICLES:
        shown = ", ".join(f"{v:g}" for v in speeds[:8]) + (", ..." if len(speeds) > 8 else "")
        warnings.warn(f"axes.speed_kmh: every value is below {MS_LOOKALIKE_KMH:g} km/h "
                      f"({shown}) for the high-speed vehicle {vehicle}; speed_kmh is in km/h: "
                      f"if these are m/s, multiply by 3.6", StudyWarning, stacklevel=3)


# --- axes -----------------------------------------------------------------------------------

def _values(where: str, raw, check) -> list:
    """A list of values, or {start, stop, step} (stop included) for numbers."""
    if isinstance(raw, dict):
        check_known(where, raw, ("start", "stop", "step"))
        for key in ("start", "stop", "step"):
            if key not in raw:
                raise StudyError(f"{where}.{key}: missing (a range needs start, stop and step)")
        start = number(f"{where}.start", raw["start"])
        stop = number(f"{where}.stop", raw["stop"])
        step = number(f"{where}.step", raw["step"], 0.0)
        if stop < start:
            raise StudyError(f"{where}: stop {stop:g} is below start {start:g}")
        span = (stop - start) / step   # inf when stop - start overflows
        if not span < MAX_AXIS_VALUES:
            raise StudyError(f"{where}: {span + 1:.3g} values is outside [1, {MAX_AXIS_VALUES}]")
        count = int(math.floor(span + 1e-9)) + 1
        values = [round(start + i * step, 10) for i in range(count)]
    elif isinstance(raw, list):
        values = list(raw)
        if len(values) > MAX_AXIS_VALUES:
            raise StudyError(f"{where}: {len(values)} values is outside [1, {MAX_AXIS_VALUES}] "
                             f"(an axis this long is a generated grid gone wrong; a Sobol study "
                             f"samples a range instead)")
    else:
        raise StudyError(f"{where}: expected a list or a {{start, stop, step}} table, "
                         f"got {kind_of(raw)} {show(raw)}")
    if not values:
        raise StudyError(f"{where}: empty; give at least one value")
    checked = [check(f"{where}[{i}]", v) for i, v in enumerate(values)]
    if len(set(checked)) != len(checked):
        duplicate = next(v for v in checked if checked.count(v) > 1)
        raise StudyError(f"{where}: value {show(duplicate)} appears more than once")
    return checked


def _speed(where, value):
    return section_number("axes.speed_kmh", value, where)


def _ratio(where, value):
    return section_number("axes.stiffness_ratio", value, where)


def _psd(where, value):
    from railsweep.kernels import irregularity
    return string(where, value, tuple(irregularity.PSD_NAMES) + (NO_PSD,))


def _parse_stiffness_axis(raw, model: ModelSpec) -> StiffnessAxis:
    where = "axes.stiffness_ratio"
    if isinstance(raw, list):
        raw = {"values": raw}
    raw = table_of(where, raw)
    check_known(where, raw, ("values", "start", "stop", "step", "layers", "mode", "position_m",
                        "ramp_length_m"))
    if "values" in raw:
        if any(k in raw for k in ("start", "stop", "step")):
            raise StudyError(f"{where}: give either values or start/stop/step, not both")
        values = _values(f"{where}.values", raw["values"], _ratio)
    else:
        values = _values(where, {k: raw[k] for k in ("start", "stop", "step") if k in raw},
                         _ratio)
    from railsweep.kernels.track import SUPPORT_LAYERS, WINKLER_LAYERS

    winkler = build_track(model.track).foundation == "winkler"
    layers = raw.get("layers", ["winkler_stiffness"] if winkler else list(DEFAULT_LAYERS))
    if not isinstance(layers, list) or not layers:
        raise StudyError(f"{where}.layers: expected a non-empty list of layer names, "
                         f"got {show(layers)}")
    names = WINKLER_LAYERS if winkler else SUPPORT_LAYERS
    layers = [string(f"{where}.layers[{i}]", v, names) for i, v in enumerate(layers)]
    mode = string(f"{where}.mode", raw.get("mode", "uniform"), STIFFNESS_MODES)
    position, ramp = None, 0.0
    if mode == "transition":
        if "position_m" not in raw:
            raise StudyError(f"{where}.position_m: missing; a transition needs the position of "
                             f"the change from the start of the evaluation window [m]")
        length = model.geometry.evaluation_length
        position = number(f"{where}.position_m", raw["position_m"], 0.0, length, "m",
                          low_open=False)
        ramp = section_number(f"{where}.ramp_length_m", raw.get("ramp_length_m", 0.0))
    elif "position_m" in raw or "ramp_length_m" in raw:
        raise StudyError(f"{where}: position_m and ramp_length_m need mode = \"transition\"")
    return StiffnessAxis(name="stiffness_ratio", values=frozen(values), layers=frozen(layers),
                         mode=mode, position_m=position, ramp_length_m=ramp)


def parse_axes(raw, model: ModelSpec) -> tuple:
    raw = table_of("axes", raw)
    if "speed_kmh" not in raw:
        raise StudyError("axes.speed_kmh: missing; every study needs a speed axis "
                         "(a list with one value is fine)")
    axes = []
    for name, value in raw.items():
        where = f"axes.{name}" if "." not in name else f'axes."{name}"'
        if name == "speed_kmh":
            axes.append(SpeedAxis(name=name, values=frozen(_values(where, value, _speed))))
        elif name == "stiffness_ratio":
            axes.append(_parse_stiffness_axis(value, model))
        elif name == "psd":
            axes.append(PsdAxis(name=name, values=frozen(_values(where, value, _psd))))
        else:
            root, key = field_target(where, name, model, numeric=False)
            values = _values(where, value, lambda w, v: check_field_value(
                w, root, key, v, model))
            axes.append(FieldAxis(name=name, values=frozen(values)))
    axes = tuple(axes)
    check_flat_kinds(model, axes)
    _check_foundation_axis(model, axes)
    if model.moving_window not in (None, "off"):
        transitions = [a.name for a in axes if getattr(a, "mode", None) == "transition"]
        if transitions:
            raise StudyError(f"model.moving_window: needs a uniform track; axes.{transitions[0]} "
                             f"makes a stiffness transition (run without the window)")
    return axes


def _check_foundation_axis(model: ModelSpec, axes: tuple) -> None:
    """Support defects and the stiffness-ratio axis scale the layers of one foundation
    (support layers or the Winkler foundation's), so a "track.foundation" axis reaching another
    foundation is refused with them."""
    foundations = next((a.values for a in axes if a.name == "track.foundation"), None)
    if foundations is None:
        return
    users = [f"model.irregularity.{s}" for s in SUPPORT_DEFECTS
             if s in (model.irregularity or {})]
    users += ["axes.stiffness_ratio"] * any(a.kind == "stiffness_ratio" for a in axes)
    nominal = build_track(model.track).foundation
    other = [f for f in foundations if f != nominal]
    if users and other:
        raise StudyError(f'axes."track.foundation": {other[0]!r} differs from model.track\'s '
                         f'{nominal!r}, whose layers {" and ".join(users)} scale; accepted: '
                         f'[{nominal!r}] (one foundation per study)')


# --- Monte Carlo, sensitivity, outputs, execution ---------------------------------------------

def parse_monte_carlo(raw, model: ModelSpec, axes: tuple) -> MonteCarloSpec:
    """``[monte_carlo]`` with its two-rail cross-level spectrum (:func:`parse_cross_level`) and
    its lateral spectra (:func:`parse_lateral_irregularity`)."""
    raw = table_of("monte_carlo", raw)
    check_known("monte_carlo", raw, ("realisations", "seed", "psd", "band_m", "dx_m", "target_std_mm",
                                "cross_level_psd", "cross_level_std_mm", *LATERAL_IRREGULARITY_KEYS,
                                "until"))
    band = raw.get("band_m", SECTION_DEFAULTS["monte_carlo.band_m"])
    if not (isinstance(band, list) and len(band) == 2):
        raise StudyError(f"monte_carlo.band_m: expected [shortest, longest] wavelength in m, "
                         f"got {show(band)}")
    shortest = section_number("monte_carlo.band_m", band[0], "monte_carlo.band_m[0]")
    longest = section_number("monte_carlo.band_m", band[1], "monte_carlo.band_m[1]",
                              low=shortest)
    target = raw.get("target_std_mm")
    parsed = {
        **{key: section_number(f"monte_carlo.{key}", raw.get(
            key, SECTION_DEFAULTS[f"monte_carlo.{key}"])) for key in ("realisations", "seed")},
        "psd": _psd("monte_carlo.psd", raw.get("psd", SECTION_DEFAULTS["monte_carlo.psd"])),
        "band_m": (shortest, longest),
        "dx_m": section_number("monte_carlo.dx_m", raw.get(
            "dx_m", SECTION_DEFAULTS["monte_carlo.dx_m"])),
        "target_std_mm": None if target is None else section_number(
            "monte_carlo.target_std_mm", target),
    }
    if "until" in raw:   # only when given: studies without it keep their definition hash
        parsed["until"] = parse_until(raw["until"], parsed["realisations"])
    psd_values = next((a.values for a in axes if a.kind == "psd"), [parsed["psd"]])
    parsed.update(parse_cross_level(raw, model, psd_values))
    parsed.update(parse_lateral_irregularity(raw, model))
    if parsed["realisations"] > 1 and all(v == NO_PSD for v in psd_values) \
            and "alignment_psd" not in parsed:
        raise StudyError(f"monte_carlo.realisations: {parsed['realisations']} identical "
                         f"runs on a smooth rail (psd \"none\"); use 1 or name a PSD")
    return MonteCarloSpec(**parsed)


UNTIL_KEYS = tuple(f.name for f in dataclasses.fields(UntilSpec))


def parse_until(raw, realisations: int) -> UntilSpec:
    """``monte_carlo.until`` (``spec.UntilSpec``: its fields, ranges and defaults declared
    there); ``max_realisations`` at least the study's realisations."""
    where = "monte_carlo.until"
    raw = known_table(where, raw, UNTIL_KEYS, ("quantile", "half_width"),
                      "e.g. until = { quantile = 0.95, half_width = 0.02 }")
    output = string(f"{where}.output", raw.get("output", SECTION_DEFAULTS[f"{where}.output"]),
                    tuple(SCALAR_SUMMARIES))
    return UntilSpec(
        quantile=section_number(f"{where}.quantile", raw["quantile"]),
        half_width=section_number(f"{where}.half_width", raw["half_width"]),
        output=output,
        max_realisations=section_number(f"{where}.max_realisations", raw.get(
            "max_realisations", max(SECTION_DEFAULTS[f"{where}.max_realisations"],
                                    realisations)), low=realisations))


CROSS_LEVEL_TABLE_KEYS = ("wavelength_m", "density")
MAX_PSD_TABLE_ROWS = 10_000


def parse_cross_level(raw: dict, model: ModelSpec, psd_values) -> dict:
    """``monte_carlo.cross_level_psd`` (a cross-level family name, or a user table
    ``{wavelength_m = [...], density = [...]}`` of S [m^2/(rad/m)] against wavelength [m]) and
    ``monte_carlo.cross_level_std_mm``: the keys to add to the parsed ``monte_carlo`` (none when
    the file gives neither, so studies without them keep their definition hash).

    Two-rail tracks only (``model.track rails = 2``) and with a random vertical profile; a run
    then rolls over r_left = r_v - c/2, r_right = r_v + c/2 (``irregularity.sample_two_rails``).
    Without a cross-level PSD both rails of a two-rail track carry the same profile."""
    from railsweep.kernels.names import CROSS_LEVEL_PSD_NAMES
    raw = table_of("monte_carlo", raw)
    if "cross_level_psd" not in raw:
        if "cross_level_std_mm" in raw:
            raise StudyError("monte_carlo.cross_level_std_mm: given without "
                             "monte_carlo.cross_level_psd; name the cross-level spectrum")
        return {}
    where = "monte_carlo.cross_level_psd"
    value = raw["cross_level_psd"]
    if isinstance(value, dict):
        check_known(where, value, CROSS_LEVEL_TABLE_KEYS)
        for key in CROSS_LEVEL_TABLE_KEYS:
            if key not in value:
                raise StudyError(f"{where}.{key}: missing; a cross-level table needs "
                                 f"wavelength_m [m] and density [m^2/(rad/m)] lists")
        columns = {}
        for key in CROSS_LEVEL_TABLE_KEYS:
            numbers = number_list(f"{where}.{key}", value[key])
            if not 2 <= len(numbers) <= MAX_PSD_TABLE_ROWS:
                raise StudyError(f"{where}.{key}: {len(numbers)} values is outside "
                                 f"[2, {MAX_PSD_TABLE_ROWS}]")
            for i, v in enumerate(numbers):
                number(f"{where}.{key}[{i}]", v, 0.0,
                        unit="m" if key == "wavelength_m" else "m^2/(rad/m)")
            columns[key] = numbers
        if len(columns["wavelength_m"]) != len(columns["density"]):
            raise StudyError(f"{where}.density: {len(columns['density'])} values for "
                             f"{len(columns['wavelength_m'])} wavelengths; give one per "
                             f"wavelength")
        if len(set(columns["wavelength_m"])) != len(columns["wavelength_m"]):
            raise StudyError(f"{where}.wavelength_m: a wavelength appears more than once")
        value = columns
    else:
        names = tuple(CROSS_LEVEL_PSD_NAMES)
        if not isinstance(value, str):
            raise StudyError(f"{where}: expected a cross-level spectrum name ({', '.join(names)}) "
                             f"or a table {{wavelength_m = [...], density = [...]}}, got "
                             f"{kind_of(value)} {show(value)}")
        string(where, value, names)
    rails = build_track(model.track).rails
    if rails != 2:
        raise StudyError(f"{where}: needs a two-rail track; model.track has rails = {rails} "
                         f"(accepted: rails = 2)")
    if all(name == NO_PSD for name in psd_values):
        raise StudyError(f"{where}: needs a random vertical profile; monte_carlo.psd (or "
                         f"axes.psd) is \"none\" (accepted: a PSD name)")
    out = {"cross_level_psd": frozen(value)}
    if "cross_level_std_mm" in raw:
        out["cross_level_std_mm"] = section_number("monte_carlo.cross_level_std_mm",
                                                    raw["cross_level_std_mm"])
    return out


LATERAL_IRREGULARITY_KEYS = ("alignment_psd", "alignment_std_mm", "gauge_psd")


def parse_lateral_irregularity(raw: dict, model: ModelSpec) -> dict:
    """``monte_carlo.alignment_psd`` (``lateral_irregularity.ALIGNMENT_NAMES``), its optional
    ``alignment_std_mm`` and ``gauge_psd`` (``GAUGE_NAMES``): the keys to add to the parsed
    ``monte_carlo`` (none when the file gives none, so other studies keep their hash). They need
    ``[model.lateral]``; each realisation's (left, right) lateral rail positions are then
    ``lateral_irregularity.sample_lateral`` of them, from the realisation's alignment and gauge
    streams (its vertical profiles are those of the same study without them)."""
    raw = table_of("monte_carlo", raw)
    given = [key for key in LATERAL_IRREGULARITY_KEYS if key in raw]
    if not given:
        return {}
    if model.lateral is None:
        raise StudyError(f"monte_carlo.{given[0]}: needs a [model.lateral] table (the lateral "
                         f"run it excites)")
    if "alignment_psd" not in raw:
        raise StudyError(f"monte_carlo.{given[0]}: given without monte_carlo.alignment_psd; "
                         f"name the alignment spectrum")
    from railsweep.kernels.lateral_irregularity import ALIGNMENT_NAMES, GAUGE_NAMES
    out = {"alignment_psd": string("monte_carlo.alignment_psd", raw["alignment_psd"],
                                   ALIGNMENT_NAMES)}
    if "alignment_std_mm" in raw:
        out["alignment_std_mm"] = section_number("monte_carlo.alignment_std_mm",
                                                  raw["alignment_std_mm"])
    if "gauge_psd" in raw:
        out["gauge_psd"] = string("monte_carlo.gauge_psd", raw["gauge_psd"], GAUGE_NAMES)
    return out


def _parse_distribution(where: str, raw) -> dict:
    raw = table_of(where, raw)
    if "distribution" not in raw:
        raise StudyError(f"{where}.distribution: missing; one of {', '.join(DISTRIBUTIONS)}")
    dist = string(f"{where}.distribution", raw["distribution"], tuple(DISTRIBUTIONS))
    needed = DISTRIBUTIONS[dist]
    check_known(where, raw, ("distribution",) + needed)
    for key in needed:
        if key not in raw:
            raise StudyError(f"{where}.{key}: missing; a {dist} distribution needs "
                             f"{', '.join(needed)}")
    params = {key: number(f"{where}.{key}", raw[key]) for key in needed}
    if dist in ("uniform", "truncated_normal") and not params["lower"] < params["upper"]:
        raise StudyError(f"{where}.upper: {params['upper']:g} must be > lower "
                         f"{params['lower']:g}")
    for key in ("std", "log_std"):
        if key in params:
            number(f"{where}.{key}", params[key], 0.0)
    if dist == "truncated_normal" and not params["lower"] <= params["mean"] <= params["upper"]:
        raise StudyError(f"{where}.mean: {params['mean']:g} is outside "
                         f"[{params['lower']:g}, {params['upper']:g}]")
    return {"distribution": dist, **params}


def _support(dist: dict) -> tuple:
    """Smallest and largest value the distribution can give (inf for unbounded tails)."""
    kind = dist["distribution"]
    if kind in ("uniform", "truncated_normal"):
        return dist["lower"], dist["upper"]
    if kind == "lognormal":
        return 0.0, math.inf
    return -math.inf, math.inf


def parse_sensitivity(raw, model: ModelSpec, axes: tuple) -> SensitivitySpec:
    raw = table_of("sensitivity", raw)
    check_known("sensitivity", raw, ("method", "n", "second_order", "seed", "parameters"))
    method = string("sensitivity.method", raw.get(
        "method", SECTION_DEFAULTS["sensitivity.method"]), SENSITIVITY_METHODS)
    if "n" not in raw:
        raise StudyError("sensitivity.n: missing; the Sobol base sample size N, a power of 2 "
                         "(method morris: the number of trajectories; latin: of samples)")
    n = section_number("sensitivity.n", raw["n"])
    if method == "sobol" and n & (n - 1):
        raise StudyError(f"sensitivity.n: {n} is not a power of 2 (2, 4, 8, ..., 1048576)")
    if method != "sobol" and raw.get("second_order"):
        raise StudyError(f"sensitivity.second_order: true is for method sobol; {method} has "
                         f"no second-order indices")
    params = table_of("sensitivity.parameters", raw.get("parameters", {}))
    if not params:
        raise StudyError("sensitivity.parameters: empty; give at least one uncertain parameter")
    axis_names = {a.name for a in axes}
    parsed = []
    for name, spec in params.items():
        where = f'sensitivity.parameters."{name}"'
        if name in axis_names:
            raise StudyError(f"{where}: {name!r} is also a sweep axis; it can be one or the other")
        root, key = field_target(where, name, model, numeric=True)
        dist = _parse_distribution(where, spec)
        if method == "morris" and dist["distribution"] not in MORRIS_DISTRIBUTIONS:
            raise StudyError(f"{where}: method morris needs a bounded distribution "
                             f"({', '.join(MORRIS_DISTRIBUTIONS)}), got "
                             f"{dist['distribution']!r}")
        if root == "irregularity":
            for probe in _support(dist):
                if math.isfinite(probe):
                    check_field_value(where, root, key, probe, model)
        elif root in ("track", "vehicle", "wheel_flat") or key in POSITIVE_MODEL_FIELDS:
            low, high = _support(dist)
            if low < 0 or (low == 0 and dist["distribution"] != "lognormal"):
                raise StudyError(f"{where}: the {dist['distribution']} distribution reaches "
                                 f"{low:g}; {name} must stay > 0 (use lognormal or "
                                 f"truncated_normal)")
            for probe in (low, high):
                if math.isfinite(probe) and probe > 0:
                    check_field_value(where, root, key, probe, model)
        kind = dist.pop("distribution")
        parsed.append(UncertainParameter(name, kind, frozen(dist)))
    return SensitivitySpec(
        method=method, n=n,
        second_order=boolean("sensitivity.second_order", raw.get(
            "second_order", SECTION_DEFAULTS["sensitivity.second_order"])),
        seed=section_number("sensitivity.seed", raw.get(
            "seed", SECTION_DEFAULTS["sensitivity.seed"])),
        parameters=tuple(parsed))


def parse_outputs(raw, model: ModelSpec) -> OutputsSpec:
    """``[outputs]``: the store path and the history channels (the lateral run's too in a
    ``[model.lateral]`` study) with their time step."""
    raw = table_of("outputs", raw)
    check_known("outputs", raw, ("store", "histories", "history_dt"))
    if "store" not in raw:
        raise StudyError("outputs.store: missing; the path of the Zarr store to write")
    store = string("outputs.store", raw["store"])
    if not store.strip():
        raise StudyError("outputs.store: empty path")
    histories = raw.get("histories", [])
    if not isinstance(histories, list):
        raise StudyError(f"outputs.histories: expected a list of channel names, "
                         f"got {kind_of(histories)} {show(histories)}")
    channels = HISTORY_CHANNELS + LATERAL_HISTORY_CHANNELS
    histories = [string(f"outputs.histories[{i}]", v, channels) for i, v in enumerate(histories)]
    lateral = [(i, v) for i, v in enumerate(histories) if v in LATERAL_HISTORY_CHANNELS]
    if lateral and model.lateral is None:
        i, name = lateral[0]
        raise StudyError(f"outputs.histories[{i}]: {name!r} is a lateral run's history; it "
                         f"needs a [model.lateral] table (accepted without it: "
                         f"{', '.join(HISTORY_CHANNELS)})")
    if len(set(histories)) != len(histories):
        raise StudyError(f"outputs.histories: {histories} repeats a channel")
    history_dt = None
    if histories:
        if "history_dt" not in raw:
            raise StudyError("outputs.history_dt: missing; the time step [s] histories are "
                             "resampled to")
        history_dt = section_number("outputs.history_dt", raw["history_dt"])
    elif "history_dt" in raw:
        raise StudyError("outputs.history_dt: given but outputs.histories is empty")
    return OutputsSpec(store=store, histories=tuple(histories), history_dt=history_dt)


def parse_execution(raw) -> ExecutionSpec:
    """``[execution]``; an omitted (or None) ``batch_size`` stays None: the run sizes the
    batches from the measured cost of a run (``railsweep.pipeline.space.batch_runs``)."""
    raw = table_of("execution", raw)
    check_known("execution", raw, ("batch_size", "workers"))
    batch_size = raw.get("batch_size")
    return ExecutionSpec(
        batch_size=None if batch_size is None else section_number("execution.batch_size",
                                                                  batch_size),
        workers=section_number("execution.workers", raw.get(
            "workers", SECTION_DEFAULTS["execution.workers"])))


def with_execution(study, batch_size: int | None = None, workers: int | None = None):
    """A copy of a :class:`~railsweep.pipeline.spec.StudySpec` with its execution settings
    changed (the command line's ``--batch-size`` / ``--workers``), validated like the file's."""
    execution = dataclasses.asdict(study.execution)
    if batch_size is not None:
        execution["batch_size"] = batch_size
    if workers is not None:
        execution["workers"] = workers
    return dataclasses.replace(study, execution=parse_execution(execution))
