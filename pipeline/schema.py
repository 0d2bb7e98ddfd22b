"""A JSON Schema (draft 2020-12) of study files, for editors that check TOML as it is typed
(e.g. Taplo / Even Better TOML: ``#:schema ./study.schema.json`` on the file's first line).

    railsweep schema [-o study.schema.json]

It is generated from the tables the parser itself checks against, so the two cannot drift:
the section numbers and defaults (``study.SECTION_NUMBERS`` / ``SECTION_DEFAULTS``), the track
and vehicle field ranges (``study.FIELD_LIMITS``), the deterministic defects
(``model.IRREGULARITY_FIELDS``), the name tables (``railsweep.kernels.names``), the
distributions and the history channels. The schema checks the shape of a file (sections, keys,
types, ranges, choices); what depends on more than one key (a stiffness transition inside the
window, a time step against the kernel's rule, a flat's wheel index) is checked by
``railsweep run --dry-run`` with the same one-line messages as a run.
"""

from __future__ import annotations

import json

SCHEMA_ID = "https://railsweep.invalid/schemas/study.schema.json"


def _number(field: str, description: str = "") -> dict:
    from .study import SECTION_DEFAULTS, SECTION_NUMBERS
    low, high, unit, low_open, high_open, integer = SECTION_NUMBERS[field]
    out = {"type": "integer" if integer else "number"}
    if low is not None:
        out["exclusiveMinimum" if low_open else "minimum"] = low
    if high is not None:
        out["exclusiveMaximum" if high_open else "maximum"] = high
    text = " ".join(x for x in (description, f"[{unit}]" if unit and unit != "(-)" else "") if x)
    if text:
        out["description"] = text
    if field in SECTION_DEFAULTS:
        out["default"] = SECTION_DEFAULTS[field]
    return out


def _limited(low, high, unit: str, integer: bool = False) -> dict:
    out = {"type": "integer" if integer else "number"}
    if low is not None:
        out["minimum"] = low
    if high is not None:
        out["maximum"] = high
    if unit and unit not in ("(-)",):
        out["description"] = f"[{unit}]"
    return out


def _enum(values, description: str = "", default=None) -> dict:
    out = {"type": "string", "enum": list(values)}
    if description:
        out["description"] = description
    if default is not None:
        out["default"] = default
    return out


def _values(item: dict) -> dict:
    """A list of values or a {start, stop, step} range (numbers)."""
    return {"oneOf": [
        {"type": "array", "items": item, "minItems": 1, "uniqueItems": True},
        {"type": "object", "additionalProperties": False,
         "required": ["start", "stop", "step"],
         "properties": {"start": {"type": "number"}, "stop": {"type": "number"},
                        "step": {"type": "number", "exclusiveMinimum": 0}}},
    ]}


def _field_properties(names) -> dict:
    from .study import BOOLEAN_FIELDS, FIELD_LIMITS, INTEGER_FIELDS
    props = {}
    for name in names:
        if name in FIELD_LIMITS:
            low, high, unit = FIELD_LIMITS[name]
            props[name] = _limited(low, high, unit, integer=name in INTEGER_FIELDS)
        elif name in BOOLEAN_FIELDS:
            props[name] = {"type": "boolean"}
    return props


def _track() -> dict:
    from railsweep.kernels import names
    from .study import FIELD_LIMITS
    props = _field_properties(k for k in FIELD_LIMITS if k.startswith("rail_")
                              or k in ("sleeper_spacing", "elements_per_bay", "pad_stiffness",
                                       "pad_damping", "sleeper_mass", "ballast_stiffness",
                                       "ballast_damping", "ballast_mass", "subgrade_stiffness",
                                       "subgrade_damping", "winkler_stiffness",
                                       "winkler_damping", "rails", "rail_seat_distance",
                                       "sleeper_roll_inertia"))
    props.update({
        "preset": _enum(names.TRACK_PRESETS, "a named track (railsweep.kernels.presets); "
                        "omit for a custom track"),
        "beam": _enum(names.BEAMS), "foundation": _enum(names.FOUNDATIONS),
        "end_condition": _enum(names.END_CONDITIONS), "self_weight": {"type": "boolean"},
    })
    return {"type": "object", "description": "a track preset with overrides, or a custom track "
            "(any railsweep.kernels.track.Track field, the rail section as rail_*)",
            "properties": props}


def _vehicle() -> dict:
    from railsweep.kernels import names
    from .model import VEHICLE_TYPES
    from .study import FIELD_LIMITS
    vehicle_fields = [k for k in FIELD_LIMITS if not k.startswith("rail_") and k not in (
        "sleeper_spacing", "elements_per_bay", "pad_stiffness", "pad_damping", "sleeper_mass",
        "ballast_stiffness", "ballast_damping", "ballast_mass", "subgrade_stiffness",
        "subgrade_damping", "winkler_stiffness", "winkler_damping", "rails",
        "rail_seat_distance", "sleeper_roll_inertia")]
    props = _field_properties(vehicle_fields)
    props.update({
        "preset": _enum(names.VEHICLE_PRESETS + names.TWO_RAIL_VEHICLE_PRESETS,
                        "a named vehicle (railsweep.kernels.presets); "
                        "omit for a custom vehicle with a type"),
        "type": _enum(VEHICLE_TYPES, "custom vehicle: a kernel builder or the matrices"),
    })
    return {"type": "object", "description": "a vehicle preset with overrides, or a custom "
            "vehicle (type and every parameter of its builder, or the Vehicle matrices)",
            "properties": props}


def _layer_names() -> tuple:
    """The layers a defect or the stiffness axis may scale: the support layers of a discrete
    track and the foundation's of a Winkler track (which of them fits the track is checked by
    the parser)."""
    from railsweep.kernels.track import SUPPORT_LAYERS, WINKLER_LAYERS
    return tuple(SUPPORT_LAYERS) + tuple(WINKLER_LAYERS)


def _irregularity() -> dict:
    from .model import IRREGULARITY_FIELDS, IRREGULARITY_REQUIRED
    sections = {}
    for section, fields in IRREGULARITY_FIELDS.items():
        props = {}
        for key, (low, high, unit, kind) in fields.items():
            if kind == "layers":
                props[key] = {"type": "array", "minItems": 1,
                              "items": _enum(_layer_names())}
            elif kind == "rail":
                from .model import RAILS
                props[key] = _enum(RAILS, "two-rail tracks: the rail the defect lies under "
                                          "(omit: both)")
            else:
                props[key] = _limited(low, high, unit, integer=kind == "integer")
        sections[section] = {"type": "object", "additionalProperties": False,
                             "required": list(IRREGULARITY_REQUIRED.get(section, ())),
                             "properties": props}
    return {"type": "object", "additionalProperties": False, "properties": sections,
            "description": "deterministic defects, positions [m] from the evaluation window "
                           "start"}


def _model() -> dict:
    from railsweep.kernels import names
    from .study import SECTION_DEFAULTS
    flat = {"type": "object", "additionalProperties": False,
            "required": ["length_m", "kind"],
            "properties": {
                "wheel": {"type": "integer", "minimum": 0, "description": "wheel index from "
                          "the front (two rails: left, right per wheelset); or wheelset and "
                          "rail"},
                "wheelset": {"type": "integer", "minimum": 0, "description": "two-rail "
                             "vehicles: wheelset from the front (with rail)"},
                "rail": _enum(("left", "right"), "two-rail vehicles: the flat wheel's rail "
                              "(with wheelset)"),
                "length_m": _number("model.wheel_flat.length_m", "flat length"),
                "kind": _enum(names.FLAT_KINDS),
                "depth_m": _number("model.wheel_flat.depth_m", "haversine flat depth"),
                "position_m": _number("model.wheel_flat.position_m", "distance rolled "
                                      "before the flat first meets the rail"),
            }}
    return {"type": "object", "additionalProperties": False, "required": ["track", "vehicle"],
            "properties": {
                "track": _track(), "vehicle": _vehicle(),
                "contact": _enum(names.CONTACT_LAWS, "contact law",
                                 SECTION_DEFAULTS["model.contact"]),
                "integrator": _enum(names.INTEGRATORS, "time integrator",
                                    SECTION_DEFAULTS["model.integrator"]),
                "hht_alpha": _number("model.hht_alpha", "HHT alpha (integrator hht)"),
                "dt": _number("model.dt", "time step; omit for the kernel's rule"),
                "hertz_constant": _number("model.hertz_constant", "omit for Hertz theory"),
                "evaluation_length": _number("model.evaluation_length", "statistics window"),
                "run_in": _number("model.run_in", "travel before the window"),
                "boundary": _number("model.boundary", "free rail beyond the vehicle"),
                "wheel_flat": flat,
                "irregularity": _irregularity(),
            }}


def _axes() -> dict:
    from railsweep.kernels import names
    from .study import NO_PSD, STIFFNESS_MODES
    ratio = {"type": "number", "exclusiveMinimum": 0, "maximum": 100}
    stiffness = {"oneOf": [
        {"type": "array", "items": ratio, "minItems": 1},
        {"type": "object", "additionalProperties": False, "properties": {
            "values": {"type": "array", "items": ratio, "minItems": 1},
            "start": {"type": "number"}, "stop": {"type": "number"},
            "step": {"type": "number", "exclusiveMinimum": 0},
            "layers": {"type": "array", "minItems": 1, "items": _enum(_layer_names())},
            "mode": _enum(STIFFNESS_MODES, default="uniform"),
            "position_m": {"type": "number", "minimum": 0,
                           "description": "transition: from the window start [m]"},
            "ramp_length_m": _number("axes.stiffness_ratio.ramp_length_m"),
        }},
    ]}
    return {"type": "object", "required": ["speed_kmh"], "properties": {
        "speed_kmh": _values(_number("axes.speed_kmh")),
        "psd": {"type": "array", "minItems": 1,
                "items": _enum(tuple(names.PSD_NAMES) + (NO_PSD,))},
        "stiffness_ratio": stiffness,
    }, "patternProperties": {
        r"^(track|vehicle|model|wheel_flat|irregularity)\.": {
            "description": "any model field by dotted name",
            "oneOf": [{"type": "array", "minItems": 1}, _values({"type": "number"})["oneOf"][1]],
        }}, "additionalProperties": False}


def _monte_carlo() -> dict:
    from railsweep.kernels import names
    from .study import NO_PSD, SECTION_DEFAULTS
    band = _number("monte_carlo.band_m")
    return {"type": "object", "additionalProperties": False, "properties": {
        "realisations": _number("monte_carlo.realisations", "realisation index 0 .. n-1"),
        "seed": _number("monte_carlo.seed", "study seed of numpy SeedSequence"),
        "psd": _enum(tuple(names.PSD_NAMES) + (NO_PSD,), "irregularity PSD",
                     SECTION_DEFAULTS["monte_carlo.psd"]),
        "band_m": {"type": "array", "minItems": 2, "maxItems": 2,
                   "items": {k: v for k, v in band.items() if k != "default"},
                   "default": SECTION_DEFAULTS["monte_carlo.band_m"],
                   "description": "[shortest, longest] wavelength [m]"},
        "dx_m": _number("monte_carlo.dx_m", "profile step"),
        "target_std_mm": _number("monte_carlo.target_std_mm", "scale each profile to this std"),
        "cross_level_psd": {"description": "two-rail tracks: cross-level spectrum of the left "
                                           "and right profiles (omit: both rails alike)",
                            "oneOf": [
                                _enum(names.CROSS_LEVEL_PSD_NAMES),
                                {"type": "object", "additionalProperties": False,
                                 "required": ["wavelength_m", "density"],
                                 "description": "a user table: S [m^2/(rad/m)] against "
                                                "wavelength [m], log-log interpolation",
                                 "properties": {
                                     "wavelength_m": {"type": "array", "minItems": 2,
                                                      "uniqueItems": True, "items": {
                                                          "type": "number",
                                                          "exclusiveMinimum": 0}},
                                     "density": {"type": "array", "minItems": 2, "items": {
                                         "type": "number", "exclusiveMinimum": 0}}}}]},
        "cross_level_std_mm": _number("monte_carlo.cross_level_std_mm",
                                      "scale each cross-level to this std"),
    }}


def _sensitivity() -> dict:
    from .study import DISTRIBUTIONS, SECTION_DEFAULTS, SENSITIVITY_METHODS
    parameter = {"oneOf": [
        {"type": "object", "additionalProperties": False,
         "required": ["distribution", *needed],
         "properties": {"distribution": {"const": name},
                        **{key: {"type": "number"} for key in needed}}}
        for name, needed in DISTRIBUTIONS.items()]}
    return {"type": "object", "additionalProperties": False, "required": ["n", "parameters"],
            "properties": {
                "method": _enum(SENSITIVITY_METHODS, default=SECTION_DEFAULTS[
                    "sensitivity.method"]),
                "n": _number("sensitivity.n", "base sample size N, a power of 2"),
                "second_order": {"type": "boolean",
                                 "default": SECTION_DEFAULTS["sensitivity.second_order"]},
                "seed": _number("sensitivity.seed", "scrambling seed of the Sobol sequence"),
                "parameters": {"type": "object", "minProperties": 1,
                               "additionalProperties": parameter,
                               "description": "uncertain model fields by dotted name"},
            }}


def _outputs() -> dict:
    from .variables import HISTORY_CHANNELS
    return {"type": "object", "additionalProperties": False, "required": ["store"],
            "properties": {
                "store": {"type": "string", "minLength": 1,
                          "description": "Zarr store path, relative to the study file"},
                "histories": {"type": "array", "uniqueItems": True,
                              "items": _enum(HISTORY_CHANNELS)},
                "history_dt": _number("outputs.history_dt", "history grid step"),
            }}


def _execution() -> dict:
    return {"type": "object", "additionalProperties": False, "properties": {
        "batch_size": _number("execution.batch_size", "runs per Dask task (one Zarr chunk)"),
        "workers": _number("execution.workers", "LocalCluster worker processes"),
    }}


def study_schema() -> dict:
    """The JSON Schema of a study file (as a dict)."""
    from . import package_version
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": SCHEMA_ID,
        "title": "railsweep study file",
        "description": f"railsweep {package_version()} study file (TOML): model, sweep axes, "
                       "Monte-Carlo axis, sensitivity, outputs, execution",
        "type": "object",
        "additionalProperties": False,
        "required": ["study", "model", "axes", "outputs"],
        "properties": {
            "study": {"type": "object", "additionalProperties": False, "required": ["name"],
                      "properties": {"name": {"type": "string",
                                              "pattern": "^[A-Za-z0-9_-]+$"},
                                     "description": {"type": "string"}}},
            "model": _model(),
            "axes": _axes(),
            "monte_carlo": _monte_carlo(),
            "sensitivity": _sensitivity(),
            "outputs": _outputs(),
            "execution": _execution(),
        },
    }


def schema_json() -> str:
    return json.dumps(study_schema(), indent=2, sort_keys=False) + "\n"
