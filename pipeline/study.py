"""Study files: the TOML schema, its validation, and the parsed study with a stable hash.

A study file names the model, the sweep axes, the Monte-Carlo axis, optional uncertain
parameters for a Sobol analysis, the outputs kept and the execution settings::

    [study]
    name = "quick"                      # letters, digits, '_' and '-'
    description = "..."                 # optional

    [model]
    contact = "hertz"                   # linear | hertz | rigid | adaptive (passed to simulate)
    integrator = "newmark"              # newmark | hht
    hht_alpha = -0.1                    # [-1/3, 0], only used by hht
    dt = 1e-4                           # [s]; omit for the kernel's default time-step rule
    hertz_constant = 1.0e11             # [N/m^1.5]; omit for Hertz theory from the geometry
    evaluation_length = 60.0            # [m] statistics window
    run_in = 20.0                       # [m] before the window
    boundary = 10.0                     # [m] free rail beyond the vehicle at both ends
    [model.track]
    preset = "ballasted_uic60"          # presets.TRACK_NAMES
    pad_stiffness = 1.2e8               # any Track field (rail_* for the rail section)
    [model.vehicle]
    preset = "full_car_hs"              # presets.VEHICLE_NAMES
    wheelset_mass = 1100.0              # any parameter of the preset's builder
    [model.wheel_flat]                  # optional: a flat on one wheel (contact.WheelFlat)
    wheel = 0                           # wheel index from the front (two rails: left, right
                                        #   per wheelset); or on a two-rail vehicle
    # wheelset = 0                      #   the wheelset from the front and
    # rail = "left"                     #   its wheel on the "left" | "right" rail
    length_m = 0.1                      # flat length [m]
    kind = "haversine"                  # chord (depth from the length) | haversine
    depth_m = 1.5e-3                    # haversine only: depth [m]
    position_m = 1.0                    # distance rolled before the flat first meets the rail
    [model.irregularity.sinusoid]       # optional deterministic defects (railsweep.pipeline.model);
    amplitude_mm = 0.5                  #   positions [m] from the evaluation window start, in
    wavelength_m = 2.0                  #   [-run_in, evaluation_length]
    start_m = -20.0                     # omit start_m / length_m: the whole rail
    length_m = 60.0
    taper_m = 5.0                       # Hann fade-in and fade-out [m]
    [model.irregularity.dipped_joint]
    total_angle_mrad = 10.0             # 2 alpha, (0, 200] mrad
    length_m = 1.0
    position_m = 10.0
    [model.irregularity.joint_step]
    height_mm = 1.0                     # > 0: the rail beyond is lower
    position_m = 10.0
    ramp_m = 0.01                       # the step rises over this length
    [model.irregularity.hanging_sleepers]   # discrete supports or a Winkler foundation
    position_m = 10.0                   # the first voided sleeper: the support nearest here;
    count = 1                           #   on a Winkler track the start of the hanging zone
    factor = 0.0                        # layers times factor, [0, 1]
    layers = ["ballast_stiffness"]      # Winkler: ["winkler_stiffness"] (default), winkler_damping
    # length_m = 1.2                    # Winkler only, instead of count: zone length [m]
                                        #   (default count sleeper spacings, >= one element)
    [model.irregularity.stiffness_transition]   # discrete supports or a Winkler foundation
    ratio = 4.0
    position_m = 30.0
    ramp_length_m = 5.0
    layers = ["ballast_stiffness", "subgrade_stiffness"]   # Winkler: ["winkler_stiffness"]
    # rail = "left"                     # any defect, two-rail tracks only: under this rail
                                        #   ("left" | "right"); omitted: under both rails

A custom track (no ``preset``) gives ``foundation`` and the fields
``railsweep.pipeline.model.CUSTOM_TRACK_REQUIRED`` names for it (the rail section as
``rail_*``; the other Track fields keep the class defaults). A custom vehicle (no ``preset``)
gives ``type`` = "full_car" | "quarter_bogie" | "moving_mass" | "moving_force" and every
parameter of that kernel builder (``full_car`` with ``cars`` and ``spacing`` for a train), or
``type = "matrices"`` with the Vehicle fields ``mass``, ``damping``, ``stiffness`` (n x n),
``gravity_load`` (n), ``wheel_dofs``, ``wheel_offsets`` and optionally ``wheel_radius``,
``wheel_loads``, ``unsprung_mass``, ``dof_names``.

    [axes]                              # the sweep; dims in this order, then `realisation`
    speed_kmh = { start = 200, stop = 360, step = 40 }      # or a list; required
    psd = ["german_low", "german_high"]                     # PSD names or "none"
    "track.pad_stiffness" = [6e7, 1e8, 2e8]                 # any model field by dotted name
    "model.contact" = ["hertz", "adaptive"]
    "wheel_flat.kind" = ["chord", "haversine"]              # length_m, depth_m, position_m too
    "irregularity.sinusoid.wavelength_m" = [0.5, 1, 2, 4, 8]   # any numeric defect field
    [axes.stiffness_ratio]
    values = [0.5, 1.0, 2.0]            # or start/stop/step
    layers = ["ballast_stiffness", "subgrade_stiffness"]   # Winkler: ["winkler_stiffness"]
    mode = "uniform"                    # uniform | transition
    position_m = 10.0                   # transition: x of the change from the window start [m]
    ramp_length_m = 0.0                 # transition: linear ramp length [m]

    [monte_carlo]
    realisations = 20                   # realisation index 0 .. n-1
    seed = 2024                         # study seed of numpy SeedSequence
    psd = "german_low"                  # default PSD when `psd` is not an axis; "none" = smooth
    band_m = [3.0, 25.0]                # wavelength band [m] (EN 13848 D1)
    dx_m = 0.05                         # profile sampling step [m]
    target_std_mm = 0.8                 # optional: scale each profile to this std [mm]
    cross_level_psd = "german_low"      # two rails only: cross-level spectrum (fra1..6,
                                        #   german_low/high, or {wavelength_m = [...],
                                        #   density = [...]} in m^2/(rad/m)); omitted: both
                                        #   rails carry the same profile
    cross_level_std_mm = 0.5            # optional: scale each cross-level to this std [mm]

    [sensitivity]                       # optional: Sobol indices with SALib
    method = "sobol"
    n = 64                              # base sample size N, a power of 2
    second_order = false
    seed = 1                            # scrambling seed of the Sobol sequence
    [sensitivity.parameters."track.pad_stiffness"]
    distribution = "uniform"            # uniform: lower, upper
    lower = 6e7                         # normal: mean, std; lognormal: log_mean, log_std (ln X)
    upper = 2e8                         # truncated_normal: mean, std, lower, upper

    [outputs]
    store = "../results/quick.zarr"     # relative to this file's directory
    histories = ["contact_force"]       # optional: contact_force, wheel_displacement,
    history_dt = 1e-3                   #   rail_displacement, irregularity; grid step [s]

    [execution]
    batch_size = 20                     # runs per Dask task (= one Zarr chunk)
    workers = 2                         # LocalCluster worker processes

Sobol samples and the realisation index: the realisation is **replication, not an input**.
Every Sobol sample point is run for every realisation index, with the same irregularity
profiles (common random numbers), so the store has dims ``(axes..., sample, realisation)``.
The Sobol indices then describe the parameters' share of the variance of a per-realisation
response (or of its mean over realisations); the irregularity's own share is not attributed.
A random profile is a field, not a scalar input, and SALib's estimators need scalar inputs.

Every field is validated; errors are one-line :class:`StudyError` naming the field, the value
and the accepted range. Unknown keys are errors. Track and vehicle fields (preset overrides,
axis values and the Sobol values actually sampled) are type-checked, built into the preset by
the kernel (its ValueError becomes a StudyError naming the field) and held to the sanity ranges
of ``FIELD_LIMITS``. Every kind of run the study makes (each contact law x integrator
combination, each swept or sampled field at its extremes) is then prepared by the kernel
(``railsweep.kernels.simulation.prepare``, no time stepping), so a combination the kernel
refuses is refused here, not in the middle of the study. A given ``dt`` (model, axis or
sampled) must lie within [MIN_DT_FACTOR, MAX_DT_FACTOR] x the kernel's time-step rule
(``default_time_step``) at the fastest speed: at most 10 x the rule keeps >= 2 steps per period
of the stiffest contact mode. Histories are limited to MAX_HISTORY_SAMPLES per run.

The parsed :class:`Study` is a plain dict (``Study.data``); its hash is the sha256 of the
canonical JSON of everything that determines the results, that is all but ``[execution]`` and
``outputs.store``.
"""

from __future__ import annotations

import functools
import hashlib
import itertools
import json
import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

from railsweep.kernels.geometry import DEFAULT_GEOMETRY
from railsweep.kernels.names import (CONTACT_LAWS, DEFAULT_CONTACT, DEFAULT_INTEGRATOR, FLAT_KINDS,
                                     INTEGRATORS)

from .variables import HISTORY_CHANNELS

SPEED_LIMIT_KMH = 600.0
STIFFNESS_MODES = ("uniform", "transition")
SENSITIVITY_METHODS = ("sobol",)
DISTRIBUTIONS = {
    "uniform": ("lower", "upper"),
    "normal": ("mean", "std"),
    "lognormal": ("log_mean", "log_std"),
    "truncated_normal": ("mean", "std", "lower", "upper"),
}
NO_PSD = "none"   # a smooth rail; other PSD names: railsweep.kernels.irregularity.PSD_NAMES
# model settings that may be swept or made uncertain by the dotted name "model.<key>"
MODEL_FIELDS = ("contact", "integrator", "hht_alpha", "dt", "hertz_constant")
# units of the [model] numbers that are not track / vehicle fields (those: FIELD_LIMITS)
MODEL_FIELD_UNITS = {"hht_alpha": "1", "dt": "s", "hertz_constant": "N/m^1.5"}
NUMERIC_MODEL_FIELDS = ("hht_alpha", "dt", "hertz_constant")
WHEEL_FLAT_FIELDS = ("length_m", "depth_m", "position_m", "kind")
WHEEL_FLAT_NUMBERS = ("length_m", "depth_m", "position_m")
DEFAULT_LAYERS = ("ballast_stiffness", "subgrade_stiffness")
MAX_RUNS = 10_000_000
MAX_HISTORY_SAMPLES = 1_000_000   # history samples per run and channel (one run's time grid)
# The time step: at most MAX_DT_FACTOR times the kernel's rule
# (railsweep.kernels.simulation.default_time_step: 20 steps per period of the stiffest contact or
# rail-on-pad mode, a wheel crossing a rail element in >= 4 steps), i.e. >= 2 steps per period of
# that mode (beyond it the mode is aliased, not integrated) and <= 2.5 elements per step; and at
# least MIN_DT_FACTOR times the rule (finer steps only add cost and round-off).
MAX_DT_FACTOR = 10.0
MIN_DT_FACTOR = 1e-3

# Track and vehicle fields (overrides, axis values, sampled values): type and sanity range
# [low, high] (closed). The bounds lie 100x or more outside the presets and any track or car in
# service; a value beyond them is a unit slip or a typo. Sign rules (> 0 or >= 0), choices and
# consistency are the kernel's, checked by building the preset with the value.
STRING_FIELDS = ("beam", "foundation", "end_condition")
BOOLEAN_FIELDS = ("self_weight",)
INTEGER_FIELDS = ("elements_per_bay", "cars")
FIELD_LIMITS = {
    # track (per support, one rail)
    "sleeper_spacing": (0.1, 5.0, "m"),
    "elements_per_bay": (1, 32, "elements"),
    "pad_stiffness": (1e4, 1e11, "N/m"),
    "pad_damping": (0.0, 1e8, "N s/m"),
    "sleeper_mass": (1.0, 1e4, "kg"),
    "ballast_stiffness": (1e4, 1e11, "N/m"),
    "ballast_damping": (0.0, 1e8, "N s/m"),
    "ballast_mass": (0.0, 1e5, "kg"),
    "subgrade_stiffness": (0.0, 1e11, "N/m"),
    "subgrade_damping": (0.0, 1e8, "N s/m"),
    "winkler_stiffness": (0.0, 1e11, "N/m^2"),
    "winkler_damping": (0.0, 1e8, "N s/m^2"),
    # rail section
    "rail_youngs_modulus": (1e9, 1e13, "Pa"),
    "rail_second_moment": (1e-7, 1e-2, "m^4"),
    "rail_area": (1e-4, 1.0, "m^2"),
    "rail_mass_per_length": (1.0, 1e4, "kg/m"),
    "rail_shear_modulus": (1e8, 1e13, "Pa"),
    "rail_shear_coefficient": (1e-3, 1.0, "(-)"),
    "rail_head_radius": (0.01, 100.0, "m"),
    "rail_poisson_ratio": (0.0, 0.5, "(-)"),
    # vehicles (one rail side)
    "body_mass": (1.0, 1e6, "kg"),
    "bogie_mass": (1.0, 1e6, "kg"),
    "wheelset_mass": (1.0, 1e6, "kg"),
    "wheel_mass": (1.0, 1e6, "kg"),
    "body_pitch_inertia": (1.0, 1e9, "kg m^2"),
    "bogie_pitch_inertia": (1.0, 1e9, "kg m^2"),
    "primary_stiffness": (1e2, 1e10, "N/m"),
    "primary_damping": (0.0, 1e8, "N s/m"),
    "secondary_stiffness": (1e2, 1e10, "N/m"),
    "secondary_damping": (0.0, 1e8, "N s/m"),
    "bogie_half_spacing": (0.5, 50.0, "m"),
    "wheelbase_half": (0.2, 10.0, "m"),
    "wheel_radius": (0.1, 2.0, "m"),
    "extra_load": (0.0, 1e7, "N"),
    "load": (1.0, 1e7, "N"),
    "mass": (1.0, 1e6, "kg"),
    "cars": (1, 20, "cars"),
    "spacing": (0.0, 100.0, "m"),
}
_NAME = re.compile(r"^[A-Za-z0-9_-]+$")
_NUMPY_SCALAR = re.compile(r"\bnp\.(?:float|int|uint)\d*\(([^()]*)\)")


class StudyError(ValueError):
    """A study definition that cannot be run; the message is one line naming the field."""


class StudyWarning(UserWarning):
    """A study that runs but probably not as meant (e.g. a km/h speed list that looks like
    m/s); the message is one line naming the field."""


MS_LOOKALIKE_KMH = 100.0   # a km/h speed list entirely below this looks like m/s


def _warn_speeds(axes: list) -> None:
    import warnings
    speeds = [v for a in axes if a["kind"] == "speed" for v in a["values"]]
    if speeds and max(speeds) < MS_LOOKALIKE_KMH:
        shown = ", ".join(f"{v:g}" for v in speeds[:8]) + (", ..." if len(speeds) > 8 else "")
        warnings.warn(f"axes.speed_kmh: every value is below {MS_LOOKALIKE_KMH:g} km/h "
                      f"({shown}); speed_kmh is in km/h: if these are m/s, multiply by 3.6",
                      StudyWarning, stacklevel=3)


# --- small validators ---------------------------------------------------------------------------

def _kind(value) -> str:
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, (int, float)):
        return "number"
    if isinstance(value, str):
        return "string"
    if isinstance(value, list):
        return "list"
    if isinstance(value, dict):
        return "table"
    return type(value).__name__


def _show(value) -> str:
    return repr(value) if isinstance(value, str) else json.dumps(value, default=str)


def _table(where: str, value) -> dict:
    if not isinstance(value, dict):
        raise StudyError(f"{where}: expected a table, got {_kind(value)} {_show(value)}")
    return value


def _known(where: str, table: dict, allowed) -> None:
    unknown = [k for k in table if k not in allowed]
    if unknown:
        raise StudyError(
            f"{where}: unknown key {unknown[0]!r}; accepted keys: {', '.join(allowed)}"
        )


def _number(where: str, value, low=None, high=None, unit="", low_open=True, high_open=False,
            integer=False):
    """A number inside (low, high] (bounds open/closed as asked); ints stay ints if integer."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        expected = "an integer" if integer else "a number"
        raise StudyError(f"{where}: expected {expected}{' in ' + unit if unit else ''}, "
                         f"got {_kind(value)} {_show(value)}")
    if integer and (not isinstance(value, int)):
        raise StudyError(f"{where}: expected an integer, got {_show(value)}")
    if not math.isfinite(value):
        raise StudyError(f"{where}: {value} is not finite")
    bad_low = low is not None and (value <= low if low_open else value < low)
    bad_high = high is not None and (value >= high if high_open else value > high)
    if bad_low or bad_high:
        left = "(" if low_open else "["
        right = ")" if high_open else "]"
        lo = "-inf" if low is None else f"{low:g}"
        hi = "inf" if high is None else f"{high:g}"
        raise StudyError(f"{where}: {value:g} is outside {left}{lo}, {hi}{right}"
                         f"{' ' + unit if unit else ''}")
    return int(value) if integer else float(value)


# The numbers of the sections, by dotted field: (low, high, unit, low_open, high_open, integer)
# (None: unbounded). The parsers check against them and `railsweep schema` exports them.
SECTION_NUMBERS = {
    "model.hht_alpha": (-1.0 / 3.0, 0.0, "", False, False, False),
    "model.dt": (0.0, 0.01, "s", True, False, False),
    "model.hertz_constant": (0.0, 1e14, "N/m^1.5", True, False, False),
    "model.evaluation_length": (0.0, 10_000.0, "m", True, False, False),
    "model.run_in": (0.0, 10_000.0, "m", False, False, False),
    "model.boundary": (0.0, 1_000.0, "m", False, False, False),
    "model.wheel_flat.length_m": (0.0, 0.5, "m", True, False, False),
    "model.wheel_flat.depth_m": (0.0, 0.05, "m", True, False, False),
    "model.wheel_flat.position_m": (0.0, 1000.0, "m", False, False, False),
    "axes.speed_kmh": (0.0, SPEED_LIMIT_KMH, "km/h", True, False, False),
    "axes.stiffness_ratio": (0.0, 100.0, "(-)", True, False, False),
    "axes.stiffness_ratio.ramp_length_m": (0.0, 1000.0, "m", False, False, False),
    "monte_carlo.realisations": (1, 1_000_000, "", False, False, True),
    "monte_carlo.seed": (0, 2**63 - 1, "", False, False, True),
    "monte_carlo.band_m": (0.0, 1000.0, "m", True, False, False),
    "monte_carlo.dx_m": (0.0, 1.0, "m", True, False, False),
    "monte_carlo.target_std_mm": (0.0, 100.0, "mm", True, False, False),
    "monte_carlo.cross_level_std_mm": (0.0, 100.0, "mm", True, False, False),
    "sensitivity.n": (2, 2**20, "", False, False, True),
    "sensitivity.seed": (0, 2**32 - 1, "", False, False, True),
    "outputs.history_dt": (0.0, 1.0, "s", True, False, False),
    "execution.batch_size": (1, 100_000, "", False, False, True),
    "execution.workers": (1, 256, "", False, False, True),
}
SECTION_DEFAULTS = {   # what an omitted key means
    "model.contact": DEFAULT_CONTACT, "model.integrator": DEFAULT_INTEGRATOR,
    "model.hht_alpha": -0.1, "model.evaluation_length": DEFAULT_GEOMETRY.evaluation_length,
    "model.run_in": DEFAULT_GEOMETRY.run_in, "model.boundary": DEFAULT_GEOMETRY.boundary,
    "model.wheel_flat.position_m": 1.0, "monte_carlo.realisations": 1, "monte_carlo.seed": 0,
    "monte_carlo.psd": "none", "monte_carlo.band_m": [3.0, 25.0], "monte_carlo.dx_m": 0.05,
    "sensitivity.method": "sobol", "sensitivity.second_order": False, "sensitivity.seed": 0,
    "execution.batch_size": 20, "execution.workers": 2,
}


def _section_number(field: str, value, where: str | None = None, low=None):
    """``value`` checked against SECTION_NUMBERS[field] (``low`` replaces its lower bound)."""
    lo, hi, unit, low_open, high_open, integer = SECTION_NUMBERS[field]
    return _number(where or field, value, lo if low is None else low, hi, unit,
                   low_open=low_open, high_open=high_open, integer=integer)


def _string(where: str, value, choices=None) -> str:
    if not isinstance(value, str):
        raise StudyError(f"{where}: expected a string, got {_kind(value)} {_show(value)}")
    if choices is not None and value not in choices:
        raise StudyError(f"{where}: {value!r} is not one of {', '.join(choices)}")
    return value


def _bool(where: str, value) -> bool:
    if not isinstance(value, bool):
        raise StudyError(f"{where}: expected true or false, got {_kind(value)} {_show(value)}")
    return value


def _one_line(error: Exception) -> str:
    """The message on one line, numpy scalar reprs (``np.float64(-1.0)``) shown as numbers."""
    return _NUMPY_SCALAR.sub(r"\1", " ".join(str(error).split()))


# --- model ----------------------------------------------------------------------------------------

def _presets():
    from railsweep.kernels import presets
    return presets


def _track_fields() -> tuple:
    """Track fields a study may set (the run sizes the track itself)."""
    import dataclasses

    from railsweep.kernels.track import RailSection, Track
    track = [f.name for f in dataclasses.fields(Track)
             if f.name not in ("rail", "name", "n_supports", "length")]
    rail = ["rail_" + f.name for f in dataclasses.fields(RailSection) if f.name != "name"]
    return tuple(track + rail)


def _check_track(where: str, spec: dict, changes: dict | None = None):
    from .model import build_track
    try:
        return build_track(spec, changes)
    except (ValueError, TypeError) as error:
        raise StudyError(f"{where}: {_one_line(error)}") from None


def _check_vehicle(where: str, spec: dict, changes: dict | None = None):
    from .model import build_vehicle
    try:
        return build_vehicle(spec, changes)
    except (ValueError, TypeError) as error:
        raise StudyError(f"{where}: {_one_line(error)}") from None


def _field_value(where: str, value):
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise StudyError(f"{where}: expected a number or a string, got {_kind(value)} "
                         f"{_show(value)}")
    if isinstance(value, float) and not math.isfinite(value):
        raise StudyError(f"{where}: {value} is not finite")
    return value


def _field_type(where: str, key: str, value):
    """Type of one track or vehicle field: a string, a boolean, an integer or a number."""
    if key in STRING_FIELDS:
        return _string(where, value)
    if key in BOOLEAN_FIELDS:
        return _bool(where, value)
    if key in FIELD_LIMITS:
        unit = FIELD_LIMITS[key][2]
        _number(where, value, unit=unit, integer=key in INTEGER_FIELDS)
        return value
    return _field_value(where, value)


def _field_range(where: str, key: str, value) -> None:
    """Sanity range (FIELD_LIMITS) of one track or vehicle field, once the kernel has built the
    model with it (the kernel's own checks, sign and choices, come first)."""
    if key in FIELD_LIMITS:
        low, high, unit = FIELD_LIMITS[key]
        _number(where, value, low, high, unit, low_open=False, integer=key in INTEGER_FIELDS)


def _parse_preset_table(where: str, raw, names, fields=None) -> dict:
    raw = dict(_table(where, raw))
    if "preset" not in raw:
        raise StudyError(f"{where}.preset: missing; one of {', '.join(names)}")
    preset = _string(f"{where}.preset", raw.pop("preset"), names)
    overrides = {}
    for key, value in raw.items():
        if fields is not None and key not in fields:
            raise StudyError(f"{where}: unknown key {key!r}; accepted: preset, "
                             f"{', '.join(fields)}")
        overrides[key] = _field_type(f"{where}.{key}", key, value)
    return {"preset": preset, "overrides": overrides}


def _parse_custom_track(where: str, raw) -> dict:
    """A track given in full (no preset): its foundation and the fields it needs."""
    from .model import CUSTOM_TRACK_REQUIRED
    raw = dict(raw)
    fields = _track_fields()
    for key in raw:
        if key not in fields:
            raise StudyError(f"{where}: unknown key {key!r}; accepted: preset, "
                             f"{', '.join(fields)}")
    if "foundation" not in raw:
        raise StudyError(f"{where}.preset: missing; give a preset ({', '.join(_presets().TRACK_NAMES)}) "
                         f"or a custom track with foundation = "
                         f"{' | '.join(repr(f) for f in CUSTOM_TRACK_REQUIRED)}")
    foundation = _string(f"{where}.foundation", raw["foundation"], tuple(CUSTOM_TRACK_REQUIRED))
    missing = [k for k in CUSTOM_TRACK_REQUIRED[foundation] if k not in raw]
    if missing:
        raise StudyError(f"{where}.{missing[0]}: missing; a custom {foundation} track (no "
                         f"preset) needs {', '.join(CUSTOM_TRACK_REQUIRED[foundation])}")
    fields = {key: _field_type(f"{where}.{key}", key, value) for key, value in raw.items()}
    return {"preset": None, "overrides": fields}


def _parse_custom_vehicle(where: str, raw) -> dict:
    """A vehicle given in full (no preset): a kernel builder ``type`` and its parameters, or
    ``type = "matrices"`` and the Vehicle fields."""
    from .model import VEHICLE_TYPES, builder_parameters
    raw = dict(raw)
    if "type" not in raw:
        raise StudyError(f"{where}.preset: missing; give a preset "
                         f"({', '.join(_presets().VEHICLE_NAMES)}) or a custom vehicle with "
                         f"type = {' | '.join(repr(t) for t in VEHICLE_TYPES)}")
    kind = _string(f"{where}.type", raw.pop("type"), VEHICLE_TYPES)
    required, optional = builder_parameters(kind)
    _known(where, raw, required + optional)
    missing = [k for k in required if k not in raw]
    if missing:
        raise StudyError(f"{where}.{missing[0]}: missing; a custom {kind} vehicle needs "
                         f"{', '.join(required)}")
    if kind == "matrices":
        fields = _parse_vehicle_matrices(where, raw)
    else:
        fields = {key: _field_type(f"{where}.{key}", key, value) for key, value in raw.items()}
    return {"preset": None, "type": kind, "overrides": fields}


def _number_list(where: str, value) -> list:
    if not isinstance(value, list) or not value:
        raise StudyError(f"{where}: expected a non-empty list of numbers, got {_kind(value)} "
                         f"{_show(value)}")
    return [_number(f"{where}[{i}]", v) for i, v in enumerate(value)]


def _parse_vehicle_matrices(where: str, raw: dict) -> dict:
    """The Vehicle fields of a ``type = "matrices"`` vehicle, shapes checked (n DOFs)."""
    fields = {}
    n = None
    for key in ("mass", "damping", "stiffness"):
        rows = raw[key]
        if not isinstance(rows, list) or not rows:
            raise StudyError(f"{where}.{key}: expected a square matrix (a list of rows) "
                             f"[SI], got {_kind(rows)} {_show(rows)}")
        n = len(rows) if n is None else n
        matrix = [_number_list(f"{where}.{key}[{i}]", row) for i, row in enumerate(rows)]
        if len(matrix) != n or any(len(row) != n for row in matrix):
            raise StudyError(f"{where}.{key}: expected {n} x {n} (as mass), got "
                             f"{len(matrix)} rows of {sorted({len(r) for r in matrix})} values")
        fields[key] = matrix
    fields["gravity_load"] = _number_list(f"{where}.gravity_load", raw["gravity_load"])
    if len(fields["gravity_load"]) != n:
        raise StudyError(f"{where}.gravity_load: expected {n} values (one per DOF) [N], got "
                         f"{len(fields['gravity_load'])}")
    dofs = raw["wheel_dofs"]
    if not isinstance(dofs, list) or not dofs:
        raise StudyError(f"{where}.wheel_dofs: expected a list of DOF indices, got {_show(dofs)}")
    fields["wheel_dofs"] = [_number(f"{where}.wheel_dofs[{i}]", d, -1, n - 1, low_open=False,
                                    integer=True) for i, d in enumerate(dofs)]
    n_wheels = len(dofs)
    for key in ("wheel_offsets", "wheel_loads", "unsprung_mass"):
        if key in raw:
            fields[key] = _number_list(f"{where}.{key}", raw[key])
            if len(fields[key]) != n_wheels:
                raise StudyError(f"{where}.{key}: expected {n_wheels} values (one per wheel), "
                                 f"got {len(fields[key])}")
    if "wheel_radius" in raw:
        fields["wheel_radius"] = _field_type(f"{where}.wheel_radius", "wheel_radius",
                                             raw["wheel_radius"])
        _field_range(f"{where}.wheel_radius", "wheel_radius", fields["wheel_radius"])
    if "dof_names" in raw:
        names = raw["dof_names"]
        if not isinstance(names, list) or len(names) != n:
            raise StudyError(f"{where}.dof_names: expected {n} names (one per DOF), got "
                             f"{_show(names)}")
        fields["dof_names"] = [_string(f"{where}.dof_names[{i}]", v)
                               for i, v in enumerate(names)]
    return fields


def _parse_track_table(where: str, raw) -> dict:
    raw = _table(where, raw)
    if "preset" in raw:
        return _parse_preset_table(where, raw, _presets().TRACK_NAMES, _track_fields())
    return _parse_custom_track(where, raw)


def _parse_vehicle_table(where: str, raw) -> dict:
    raw = _table(where, raw)
    if "preset" in raw:
        if "type" in raw:
            raise StudyError(f"{where}.type: give a preset or a custom type, not both")
        return _parse_preset_table(where, raw, _presets().VEHICLE_NAMES
                                   + _presets().TWO_RAIL_VEHICLE_NAMES)
    return _parse_custom_vehicle(where, raw)


def _parse_irregularity(where: str, raw, model: dict, track) -> dict:
    """[model.irregularity]: the deterministic defects (see railsweep.pipeline.model)."""
    from railsweep.kernels.irregularity import SUPPORT_SPRING_LAYERS
    from railsweep.kernels.track import WINKLER_LAYERS

    from .model import (IRREGULARITY_DEFAULTS, IRREGULARITY_FIELDS, IRREGULARITY_REQUIRED,
                        SUPPORT_DEFECTS, WINKLER_DEFECT_LAYERS)
    raw = _table(where, raw)
    _known(where, raw, tuple(IRREGULARITY_FIELDS))
    if not raw:
        raise StudyError(f"{where}: empty; give one or more of "
                         f"{', '.join(IRREGULARITY_FIELDS)}")
    sections = {}
    for section, table in raw.items():
        at = f"{where}.{section}"
        table = _table(at, table)
        _known(at, table, tuple(IRREGULARITY_FIELDS[section]))
        for key in IRREGULARITY_REQUIRED[section]:
            if key not in table:
                raise StudyError(f"{at}.{key}: missing; {section} needs "
                                 f"{', '.join(IRREGULARITY_REQUIRED[section])}")
        winkler = section in SUPPORT_DEFECTS and track.foundation == "winkler"
        if section in SUPPORT_DEFECTS and track.foundation not in ("discrete", "winkler"):
            raise StudyError(f"{at}: needs a discrete-support or Winkler track, model.track "
                             f"has foundation {track.foundation!r}")
        values = dict(IRREGULARITY_DEFAULTS[section])
        layer_names = SUPPORT_SPRING_LAYERS
        if winkler:
            values["layers"] = list(WINKLER_DEFECT_LAYERS[section])
            layer_names = WINKLER_LAYERS
        if section == "hanging_sleepers":
            if winkler:
                values["length_m"] = None          # None: count sleeper spacings
                if "count" in table and "length_m" in table:
                    raise StudyError(f"{at}: give count or length_m for a hanging zone on a "
                                     f"Winkler track, not both")
            elif "length_m" in table:
                raise StudyError(f"{at}.length_m: the length of a hanging zone on a Winkler "
                                 f"track; on discrete supports give count (sleepers)")
        for key, value in table.items():
            if IRREGULARITY_FIELDS[section][key][3] == "rail":
                values[key] = _defect_rail(f"{at}.{key}", value, track, winkler and
                                           section == "hanging_sleepers")
            elif IRREGULARITY_FIELDS[section][key][3] == "layers":
                if not isinstance(value, list) or not value:
                    raise StudyError(f"{at}.{key}: expected a non-empty list of layer names "
                                     f"({', '.join(layer_names)}), got {_show(value)}")
                values[key] = [_string(f"{at}.{key}[{i}]", v, layer_names)
                               for i, v in enumerate(value)]
            else:
                values[key] = irregularity_value(f"{at}.{key}", section, key, value, model)
        sections[section] = values
    if "sinusoid" in sections:
        s = sections["sinusoid"]
        if s["length_m"] is not None and 2 * s["taper_m"] > s["length_m"]:
            raise StudyError(f"{where}.sinusoid.taper_m: {s['taper_m']:g} m is outside "
                             f"[0, {s['length_m'] / 2:g}] m (half of length_m)")
    return sections


def _defect_rail(where: str, value, track, winkler_zone: bool = False) -> str:
    """``rail`` of a defect: "left" or "right", on a two-rail track only."""
    from .model import RAILS
    rail = _string(where, value, RAILS)
    if track.rails != 2:
        raise StudyError(f"{where}: {rail!r} needs a two-rail track; model.track has rails = "
                         f"{track.rails} (accepted: omit rail, or rails = 2)")
    if winkler_zone:
        raise StudyError(f"{where}: a hanging zone of a Winkler foundation lies under both "
                         f"rails; accepted: omit rail")
    return rail


def irregularity_value(where: str, section: str, key: str, value, model: dict):
    """Type and range of one deterministic-defect field (file value, axis value or sample).

    Positions must lie where the wheels roll in the window or its run-in:
    [-run_in, evaluation_length] m from the window start."""
    from .model import IRREGULARITY_FIELDS, IRREGULARITY_OPEN_LOW
    low, high, unit, kind = IRREGULARITY_FIELDS[section][key]
    if kind in ("layers", "rail"):
        raise StudyError(f"{where}: the {'layer list' if kind == 'layers' else 'rail'} cannot "
                         f"vary; sweep the numeric fields")
    if key in ("position_m", "start_m"):
        low, high = -model["run_in"], model["evaluation_length"]
    if (section, key) == ("hanging_sleepers", "length_m"):   # at least one rail element
        from .model import build_track
        low = max(low, build_track(model["track"]).element_length)
    value = _number(where, value, low, high, unit, low_open=(section, key) in
                    IRREGULARITY_OPEN_LOW, integer=kind == "integer")
    if section == "joint_step" and key == "height_mm" and value == 0:
        raise StudyError(f"{where}: 0 mm is no step; accepted: [-50, 0) or (0, 50] mm")
    return value


def _override_ranges(where: str, table: dict) -> None:
    for key, value in table["overrides"].items():
        _field_range(f"{where}.{key}", key, value)


def _flat_wheel(where: str, raw: dict, vehicle) -> int:
    """The flat's wheel index: ``wheel`` (from the front; on two rails the wheels are numbered
    left, right per wheelset), or on a two-rail vehicle ``wheelset`` (from the front) and
    ``rail`` ("left" | "right"), stored as the wheel index they name."""
    from .model import RAILS
    n_wheels = vehicle.n_wheels
    if "rail" not in raw and "wheelset" not in raw:
        if "wheel" not in raw:
            raise StudyError(f"{where}.wheel: missing; give wheel (index from the front) or, on "
                             f"two rails, wheelset and rail")
        return _number(f"{where}.wheel", raw["wheel"], 0, n_wheels - 1, low_open=False,
                       integer=True)
    if "wheel" in raw:
        raise StudyError(f"{where}.wheel: give wheel or wheelset and rail, not both")
    for key in ("wheelset", "rail"):
        if key not in raw:
            raise StudyError(f"{where}.{key}: missing; a flat by wheelset and rail needs both")
    rail = _string(f"{where}.rail", raw["rail"], RAILS)
    if vehicle.n_rails != 2:
        raise StudyError(f"{where}.rail: {rail!r} needs a two-rail vehicle; model.vehicle runs on "
                         f"one rail (accepted: wheel = 0 .. {n_wheels - 1})")
    on_rail = [i for i, r in enumerate(vehicle.wheel_rails) if r == RAILS.index(rail)]
    wheelset = _number(f"{where}.wheelset", raw["wheelset"], 0, len(on_rail) - 1,
                       low_open=False, integer=True)
    return int(on_rail[wheelset])


def _parse_wheel_flat(where: str, raw, vehicle) -> dict:
    raw = _table(where, raw)
    _known(where, raw, ("wheel", "wheelset", "rail", "length_m", "kind", "depth_m",
                        "position_m"))
    wheel = _flat_wheel(where, raw, vehicle)
    for key in ("length_m", "kind"):
        if key not in raw:
            raise StudyError(f"{where}.{key}: missing")
    length = _section_number("model.wheel_flat.length_m", raw["length_m"], f"{where}.length_m")
    kind = _string(f"{where}.kind", raw["kind"], FLAT_KINDS)
    depth = None   # required / refused by _check_flat_kinds once the kind axis is known
    if "depth_m" in raw:
        depth = _section_number("model.wheel_flat.depth_m", raw["depth_m"], f"{where}.depth_m")
    position = _section_number("model.wheel_flat.position_m", raw.get(
        "position_m", SECTION_DEFAULTS["model.wheel_flat.position_m"]), f"{where}.position_m")
    return {"wheel": wheel, "length_m": length, "kind": kind, "depth_m": depth,
            "position_m": position}


def _parse_model(raw) -> dict:
    raw = _table("model", raw)
    _known("model", raw, ("track", "vehicle", "contact", "integrator", "hht_alpha", "dt",
                          "hertz_constant", "evaluation_length", "run_in", "boundary",
                          "wheel_flat", "irregularity"))
    for key in ("track", "vehicle"):
        if key not in raw:
            raise StudyError(f"model.{key}: missing; give a [model.{key}] table with a preset "
                             f"(or a custom {key})")
    track = _parse_track_table("model.track", raw["track"])
    built_track = _check_track("model.track", track)
    _override_ranges("model.track", track)
    vehicle = _parse_vehicle_table("model.vehicle", raw["vehicle"])
    built = _check_vehicle("model.vehicle", vehicle)
    if vehicle.get("type") != "matrices":   # matrices: shapes checked by the parser
        _override_ranges("model.vehicle", vehicle)
    model = {
        "track": track,
        "vehicle": vehicle,
        "contact": _string("model.contact", raw.get("contact", DEFAULT_CONTACT), CONTACT_LAWS),
        "integrator": _string("model.integrator", raw.get("integrator", DEFAULT_INTEGRATOR), INTEGRATORS),
        "hht_alpha": _section_number("model.hht_alpha", raw.get(
            "hht_alpha", SECTION_DEFAULTS["model.hht_alpha"])),
        "dt": None if "dt" not in raw else _section_number("model.dt", raw["dt"]),
        "hertz_constant": None if "hertz_constant" not in raw else _section_number(
            "model.hertz_constant", raw["hertz_constant"]),
        **{key: _section_number(f"model.{key}", raw.get(key, SECTION_DEFAULTS[f"model.{key}"]))
           for key in ("evaluation_length", "run_in", "boundary")},
        "wheel_flat": None,
    }
    if "wheel_flat" in raw:
        model["wheel_flat"] = _parse_wheel_flat("model.wheel_flat", raw["wheel_flat"], built)
    if "irregularity" in raw:   # only present when given: older studies keep their hash
        model["irregularity"] = _parse_irregularity("model.irregularity", raw["irregularity"],
                                                    model, built_track)
    return model


# --- axes -----------------------------------------------------------------------------------

def _values(where: str, raw, check) -> list:
    """A list of values, or {start, stop, step} (stop included) for numbers."""
    if isinstance(raw, dict):
        _known(where, raw, ("start", "stop", "step"))
        for key in ("start", "stop", "step"):
            if key not in raw:
                raise StudyError(f"{where}.{key}: missing (a range needs start, stop and step)")
        start = _number(f"{where}.start", raw["start"])
        stop = _number(f"{where}.stop", raw["stop"])
        step = _number(f"{where}.step", raw["step"], 0.0)
        if stop < start:
            raise StudyError(f"{where}: stop {stop:g} is below start {start:g}")
        span = (stop - start) / step   # inf when stop - start overflows
        if not span < 100_000:
            raise StudyError(f"{where}: {span + 1:.3g} values is outside [1, 100000]")
        count = int(math.floor(span + 1e-9)) + 1
        values = [round(start + i * step, 10) for i in range(count)]
    elif isinstance(raw, list):
        values = list(raw)
    else:
        raise StudyError(f"{where}: expected a list or a {{start, stop, step}} table, "
                         f"got {_kind(raw)} {_show(raw)}")
    if not values:
        raise StudyError(f"{where}: empty; give at least one value")
    checked = [check(f"{where}[{i}]", v) for i, v in enumerate(values)]
    if len(set(checked)) != len(checked):
        duplicate = next(v for v in checked if checked.count(v) > 1)
        raise StudyError(f"{where}: value {_show(duplicate)} appears more than once")
    return checked


def _speed(where, value):
    return _section_number("axes.speed_kmh", value, where)


def _ratio(where, value):
    return _section_number("axes.stiffness_ratio", value, where)


def _psd(where, value):
    from railsweep.kernels import irregularity
    return _string(where, value, tuple(irregularity.PSD_NAMES) + (NO_PSD,))


def _check_sampling(psd_names, monte_carlo: dict) -> None:
    """Let the kernel check band and dx against each PSD (a 1 m profile costs microseconds)."""
    from railsweep.kernels import irregularity
    for name in psd_names:
        if name == NO_PSD:
            continue
        try:
            irregularity.sample(irregularity.psd(name), 1.0, 0, 0,
                                band=tuple(monte_carlo["band_m"]), dx=monte_carlo["dx_m"])
        except ValueError as error:
            raise StudyError(f"monte_carlo: band_m {monte_carlo['band_m']} / dx_m "
                             f"{monte_carlo['dx_m']:g} with psd {name!r}: "
                             f"{_one_line(error)}") from None


MAX_PROFILE_SAMPLES = 2**25   # FFT length of one run's profile (~1 GB of working arrays)


def _check_profile_size(psd_names, monte_carlo: dict, model: dict) -> None:
    """Refuse, with the estimate, a profile step that makes one run's irregularity FFT too large
    to allocate (before anything is sampled): the FFT length of ``irregularity.sampling_grid``
    over the run's rail length must stay within MAX_PROFILE_SAMPLES."""
    if all(name == NO_PSD for name in psd_names):
        return
    from railsweep.kernels import irregularity
    from .model import build_vehicle, run_geometry
    vehicle = build_vehicle(model["vehicle"])
    length = run_geometry(model).track_length(vehicle.length)
    dx, longest = monte_carlo["dx_m"], monte_carlo["band_m"][1]
    estimate = max(length, 2.0 * longest) / dx   # lower bound of the FFT length, no allocation
    if estimate > MAX_PROFILE_SAMPLES:
        smallest = max(length, 2.0 * longest) / MAX_PROFILE_SAMPLES
        raise StudyError(f"monte_carlo.dx_m: {dx:g} m gives >= {estimate:.3g} profile samples "
                         f"per run (~{32 * estimate / 1e9:.3g} GB for a {length:.3g} m rail); "
                         f"accepted: >= {smallest:.3g} m (at most {MAX_PROFILE_SAMPLES} samples)")
    _, n_period = irregularity.sampling_grid(length, tuple(monte_carlo["band_m"]), dx)
    if n_period > MAX_PROFILE_SAMPLES:
        raise StudyError(f"monte_carlo.dx_m: {dx:g} m gives {n_period:.3g} profile samples per "
                         f"run (~{32 * n_period / 1e9:.3g} GB); accepted: at most "
                         f"{MAX_PROFILE_SAMPLES} samples")


def _parse_stiffness_axis(raw, model) -> dict:
    where = "axes.stiffness_ratio"
    if isinstance(raw, list):
        raw = {"values": raw}
    raw = _table(where, raw)
    _known(where, raw, ("values", "start", "stop", "step", "layers", "mode", "position_m",
                        "ramp_length_m"))
    if "values" in raw:
        if any(k in raw for k in ("start", "stop", "step")):
            raise StudyError(f"{where}: give either values or start/stop/step, not both")
        values = _values(f"{where}.values", raw["values"], _ratio)
    else:
        values = _values(where, {k: raw[k] for k in ("start", "stop", "step") if k in raw},
                         _ratio)
    from railsweep.kernels.track import SUPPORT_LAYERS, WINKLER_LAYERS

    from .model import build_track
    winkler = build_track(model["track"]).foundation == "winkler"
    layers = raw.get("layers", ["winkler_stiffness"] if winkler else list(DEFAULT_LAYERS))
    if not isinstance(layers, list) or not layers:
        raise StudyError(f"{where}.layers: expected a non-empty list of layer names, "
                         f"got {_show(layers)}")
    names = WINKLER_LAYERS if winkler else SUPPORT_LAYERS
    layers = [_string(f"{where}.layers[{i}]", v, names) for i, v in enumerate(layers)]
    mode = _string(f"{where}.mode", raw.get("mode", "uniform"), STIFFNESS_MODES)
    axis = {"name": "stiffness_ratio", "kind": "stiffness_ratio", "values": values,
            "layers": layers, "mode": mode, "position_m": None, "ramp_length_m": 0.0}
    if mode == "transition":
        if "position_m" not in raw:
            raise StudyError(f"{where}.position_m: missing; a transition needs the position of "
                             f"the change from the start of the evaluation window [m]")
        length = model["evaluation_length"]
        axis["position_m"] = _number(f"{where}.position_m", raw["position_m"], 0.0, length, "m",
                                     low_open=False)
        axis["ramp_length_m"] = _section_number(f"{where}.ramp_length_m",
                                                raw.get("ramp_length_m", 0.0))
    elif "position_m" in raw or "ramp_length_m" in raw:
        raise StudyError(f"{where}: position_m and ramp_length_m need mode = \"transition\"")
    return axis


def _field_target(where: str, name: str, model: dict, numeric: bool):
    """Check a dotted model field name; return (root, key)."""
    root, _, key = name.partition(".")
    if root == "track":
        if key not in _track_fields():
            raise StudyError(f"{where}: unknown track field {key!r}; known: "
                             f"{', '.join(_track_fields())}")
    elif root == "vehicle":
        if not key:
            raise StudyError(f"{where}: give a vehicle parameter after 'vehicle.'")
    elif root == "model":
        allowed = NUMERIC_MODEL_FIELDS if numeric else MODEL_FIELDS
        if key not in allowed:
            raise StudyError(f"{where}: {name!r} cannot vary; model fields: "
                             f"{', '.join('model.' + f for f in allowed)}")
    elif root == "wheel_flat":
        if model["wheel_flat"] is None:
            raise StudyError(f"{where}: needs a [model.wheel_flat] table")
        allowed = WHEEL_FLAT_NUMBERS if numeric else WHEEL_FLAT_FIELDS
        if key not in allowed:
            raise StudyError(f"{where}: unknown {'numeric ' if numeric else ''}wheel_flat field "
                             f"{key!r}; known: {', '.join(allowed)}")
    elif root == "irregularity":
        from .model import IRREGULARITY_FIELDS
        section, _, field = key.partition(".")
        given = model.get("irregularity", {})
        if section not in given:
            known = ", ".join(IRREGULARITY_FIELDS)
            raise StudyError(f"{where}: needs a [model.irregularity.{section}] table"
                             if section in IRREGULARITY_FIELDS else
                             f"{where}: unknown defect {section!r}; known: {known}")
        fields = IRREGULARITY_FIELDS[section]
        allowed = [f for f, spec in fields.items() if spec[3] == "number"
                   or (spec[3] == "integer" and not numeric)]
        if section == "hanging_sleepers":   # a Winkler zone has a length, sleepers a count
            if "length_m" not in given[section]:                  # discrete supports
                allowed = [f for f in allowed if f != "length_m"]
            elif given[section]["length_m"] is not None:          # a zone of given length
                allowed = [f for f in allowed if f != "count"]
        if field not in allowed:
            raise StudyError(f"{where}: {section} field {field!r} cannot vary"
                             f"{' as a continuous parameter' if numeric else ''}; accepted: "
                             f"{', '.join(f'irregularity.{section}.' + f for f in allowed)}")
    else:
        raise StudyError(f"{where}: unknown axis {name!r}; axes are speed_kmh, "
                         f"stiffness_ratio, psd or a dotted field name track.*, vehicle.*, "
                         f"model.*, wheel_flat.*, irregularity.*")
    return root, key


def _check_field_value(where: str, root: str, key: str, value, model: dict):
    """Check type and range of one value, then build the model with it to validate it."""
    if root == "track":
        _field_type(where, key, value)
        _check_track(where, model["track"], {key: value})
        _field_range(where, key, value)
    elif root == "vehicle":
        _field_type(where, key, value)
        _check_vehicle(where, model["vehicle"], {key: value})
        _field_range(where, key, value)
    elif root == "model":
        if key == "contact":
            _string(where, value, CONTACT_LAWS)
        elif key == "integrator":
            _string(where, value, INTEGRATORS)
        elif key == "hht_alpha":
            _number(where, value, -1.0 / 3.0, 0.0, low_open=False)
        elif key == "dt":
            _number(where, value, 0.0, 0.01, "s")
        elif key == "hertz_constant":
            _number(where, value, 0.0, 1e14, "N/m^1.5")
    elif root == "wheel_flat":
        if key == "length_m":
            _number(where, value, 0.0, 0.5, "m")
        elif key == "depth_m":
            _number(where, value, 0.0, 0.05, "m")
        elif key == "kind":
            _string(where, value, FLAT_KINDS)
        else:
            _number(where, value, 0.0, 1000.0, "m", low_open=False)
    elif root == "irregularity":
        section, _, field = key.partition(".")
        value = irregularity_value(where, section, field, value, model)
    return value


def _check_flat_kinds(model: dict, axes: list) -> None:
    """A haversine run needs a depth (table or axis); chord-only studies take none."""
    flat = model["wheel_flat"]
    if flat is None:
        return
    names = {a["name"]: a["values"] for a in axes}
    kinds = names.get("wheel_flat.kind", [flat["kind"]])
    where = "model.wheel_flat"
    if "haversine" in kinds:
        if flat["depth_m"] is None and "wheel_flat.depth_m" not in names:
            raise StudyError(f"{where}.depth_m: missing; a haversine flat needs its depth [m]")
    elif flat["depth_m"] is not None or "wheel_flat.depth_m" in names:
        at = f"{where}.depth_m" if flat["depth_m"] is not None else 'axes."wheel_flat.depth_m"'
        raise StudyError(f"{at}: a chord flat's depth follows from its length; "
                         f"give depth_m only with kind = \"haversine\"")


def _parse_axes(raw, model) -> list:
    raw = _table("axes", raw)
    if "speed_kmh" not in raw:
        raise StudyError("axes.speed_kmh: missing; every study needs a speed axis "
                         "(a list with one value is fine)")
    axes = []
    for name, value in raw.items():
        where = f"axes.{name}" if "." not in name else f'axes."{name}"'
        if name == "speed_kmh":
            axes.append({"name": name, "kind": "speed", "values": _values(where, value, _speed)})
        elif name == "stiffness_ratio":
            axes.append(_parse_stiffness_axis(value, model))
        elif name == "psd":
            axes.append({"name": name, "kind": "psd", "values": _values(where, value, _psd)})
        else:
            root, key = _field_target(where, name, model, numeric=False)
            values = _values(where, value, lambda w, v: _check_field_value(
                w, root, key, v, model))
            axes.append({"name": name, "kind": "field", "values": values})
    _check_flat_kinds(model, axes)
    _check_foundation_axis(model, axes)
    return axes


def _check_foundation_axis(model: dict, axes: list) -> None:
    """Support defects and the stiffness-ratio axis scale the layers of one foundation
    (support layers or the Winkler foundation's), so a "track.foundation" axis reaching another
    foundation is refused with them."""
    from .model import SUPPORT_DEFECTS, build_track
    foundations = next((a["values"] for a in axes if a["name"] == "track.foundation"), None)
    if foundations is None:
        return
    users = [f"model.irregularity.{s}" for s in SUPPORT_DEFECTS
             if s in model.get("irregularity", {})]
    users += ["axes.stiffness_ratio"] * any(a["kind"] == "stiffness_ratio" for a in axes)
    nominal = build_track(model["track"]).foundation
    other = [f for f in foundations if f != nominal]
    if users and other:
        raise StudyError(f'axes."track.foundation": {other[0]!r} differs from model.track\'s '
                         f'{nominal!r}, whose layers {" and ".join(users)} scale; accepted: '
                         f'[{nominal!r}] (one foundation per study)')


# --- Monte Carlo, sensitivity, outputs, execution ---------------------------------------------

def _parse_monte_carlo(raw) -> dict:
    raw = _table("monte_carlo", raw)
    _known("monte_carlo", raw, ("realisations", "seed", "psd", "band_m", "dx_m", "target_std_mm",
                                "cross_level_psd", "cross_level_std_mm"))
    band = raw.get("band_m", SECTION_DEFAULTS["monte_carlo.band_m"])
    if not (isinstance(band, list) and len(band) == 2):
        raise StudyError(f"monte_carlo.band_m: expected [shortest, longest] wavelength in m, "
                         f"got {_show(band)}")
    shortest = _section_number("monte_carlo.band_m", band[0], "monte_carlo.band_m[0]")
    longest = _section_number("monte_carlo.band_m", band[1], "monte_carlo.band_m[1]",
                              low=shortest)
    target = raw.get("target_std_mm")
    return {
        **{key: _section_number(f"monte_carlo.{key}", raw.get(
            key, SECTION_DEFAULTS[f"monte_carlo.{key}"])) for key in ("realisations", "seed")},
        "psd": _psd("monte_carlo.psd", raw.get("psd", SECTION_DEFAULTS["monte_carlo.psd"])),
        "band_m": [shortest, longest],
        "dx_m": _section_number("monte_carlo.dx_m", raw.get(
            "dx_m", SECTION_DEFAULTS["monte_carlo.dx_m"])),
        "target_std_mm": None if target is None else _section_number(
            "monte_carlo.target_std_mm", target),
    }


CROSS_LEVEL_TABLE_KEYS = ("wavelength_m", "density")
MAX_PSD_TABLE_ROWS = 10_000


def _parse_cross_level(raw: dict, model: dict, psd_values) -> dict:
    """``monte_carlo.cross_level_psd`` (a cross-level family name, or a user table
    ``{wavelength_m = [...], density = [...]}`` of S [m^2/(rad/m)] against wavelength [m]) and
    ``monte_carlo.cross_level_std_mm``: the keys to add to the parsed ``monte_carlo`` (none when
    the file gives neither, so studies without them keep their definition hash).

    Two-rail tracks only (``model.track rails = 2``) and with a random vertical profile; a run
    then rolls over r_left = r_v - c/2, r_right = r_v + c/2 (``irregularity.sample_two_rails``).
    Without a cross-level PSD both rails of a two-rail track carry the same profile."""
    from railsweep.kernels.names import CROSS_LEVEL_PSD_NAMES
    from .model import build_track
    raw = _table("monte_carlo", raw)
    if "cross_level_psd" not in raw:
        if "cross_level_std_mm" in raw:
            raise StudyError("monte_carlo.cross_level_std_mm: given without "
                             "monte_carlo.cross_level_psd; name the cross-level spectrum")
        return {}
    where = "monte_carlo.cross_level_psd"
    value = raw["cross_level_psd"]
    if isinstance(value, dict):
        _known(where, value, CROSS_LEVEL_TABLE_KEYS)
        for key in CROSS_LEVEL_TABLE_KEYS:
            if key not in value:
                raise StudyError(f"{where}.{key}: missing; a cross-level table needs "
                                 f"wavelength_m [m] and density [m^2/(rad/m)] lists")
        columns = {}
        for key in CROSS_LEVEL_TABLE_KEYS:
            numbers = _number_list(f"{where}.{key}", value[key])
            if not 2 <= len(numbers) <= MAX_PSD_TABLE_ROWS:
                raise StudyError(f"{where}.{key}: {len(numbers)} values is outside "
                                 f"[2, {MAX_PSD_TABLE_ROWS}]")
            for i, v in enumerate(numbers):
                _number(f"{where}.{key}[{i}]", v, 0.0,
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
                             f"{_kind(value)} {_show(value)}")
        _string(where, value, names)
    rails = build_track(model["track"]).rails
    if rails != 2:
        raise StudyError(f"{where}: needs a two-rail track; model.track has rails = {rails} "
                         f"(accepted: rails = 2)")
    if all(name == NO_PSD for name in psd_values):
        raise StudyError(f"{where}: needs a random vertical profile; monte_carlo.psd (or "
                         f"axes.psd) is \"none\" (accepted: a PSD name)")
    out = {"cross_level_psd": value}
    if "cross_level_std_mm" in raw:
        out["cross_level_std_mm"] = _section_number("monte_carlo.cross_level_std_mm",
                                                    raw["cross_level_std_mm"])
    return out


def _check_cross_level_sampling(monte_carlo: dict) -> None:
    """Let the kernel check the cross-level spectrum (a user table's validity range) against
    the band and dx."""
    if "cross_level_psd" not in monte_carlo:
        return
    from railsweep.kernels import irregularity
    from .model import cross_level_spectrum
    where = "monte_carlo.cross_level_psd"
    try:
        spectrum = cross_level_spectrum(monte_carlo["cross_level_psd"])
        irregularity.sample(spectrum, 1.0, 0, 0, band=tuple(monte_carlo["band_m"]),
                            dx=monte_carlo["dx_m"])
    except ValueError as error:
        raise StudyError(f"{where}: with band_m {monte_carlo['band_m']} / dx_m "
                         f"{monte_carlo['dx_m']:g}: {_one_line(error)}") from None


def _parse_distribution(where: str, raw) -> dict:
    raw = _table(where, raw)
    if "distribution" not in raw:
        raise StudyError(f"{where}.distribution: missing; one of {', '.join(DISTRIBUTIONS)}")
    dist = _string(f"{where}.distribution", raw["distribution"], tuple(DISTRIBUTIONS))
    needed = DISTRIBUTIONS[dist]
    _known(where, raw, ("distribution",) + needed)
    for key in needed:
        if key not in raw:
            raise StudyError(f"{where}.{key}: missing; a {dist} distribution needs "
                             f"{', '.join(needed)}")
    params = {key: _number(f"{where}.{key}", raw[key]) for key in needed}
    if dist in ("uniform", "truncated_normal") and not params["lower"] < params["upper"]:
        raise StudyError(f"{where}.upper: {params['upper']:g} must be > lower "
                         f"{params['lower']:g}")
    for key in ("std", "log_std"):
        if key in params:
            _number(f"{where}.{key}", params[key], 0.0)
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


def _parse_sensitivity(raw, model, axes) -> dict:
    raw = _table("sensitivity", raw)
    _known("sensitivity", raw, ("method", "n", "second_order", "seed", "parameters"))
    method = _string("sensitivity.method", raw.get(
        "method", SECTION_DEFAULTS["sensitivity.method"]), SENSITIVITY_METHODS)
    if "n" not in raw:
        raise StudyError("sensitivity.n: missing; the Sobol base sample size N, a power of 2")
    n = _section_number("sensitivity.n", raw["n"])
    if n & (n - 1):
        raise StudyError(f"sensitivity.n: {n} is not a power of 2 (2, 4, 8, ..., 1048576)")
    params = _table("sensitivity.parameters", raw.get("parameters", {}))
    if not params:
        raise StudyError("sensitivity.parameters: empty; give at least one uncertain parameter")
    axis_names = {a["name"] for a in axes}
    parsed = []
    for name, spec in params.items():
        where = f'sensitivity.parameters."{name}"'
        if name in axis_names:
            raise StudyError(f"{where}: {name!r} is also a sweep axis; it can be one or the other")
        root, key = _field_target(where, name, model, numeric=True)
        dist = _parse_distribution(where, spec)
        if root == "irregularity":
            for probe in _support(dist):
                if math.isfinite(probe):
                    _check_field_value(where, root, key, probe, model)
        elif root in ("track", "vehicle", "wheel_flat") or key in ("dt", "hertz_constant"):
            low, high = _support(dist)
            if low < 0 or (low == 0 and dist["distribution"] != "lognormal"):
                raise StudyError(f"{where}: the {dist['distribution']} distribution reaches "
                                 f"{low:g}; {name} must stay > 0 (use lognormal or "
                                 f"truncated_normal)")
            for probe in (low, high):
                if math.isfinite(probe) and probe > 0:
                    _check_field_value(where, root, key, probe, model)
        parsed.append({"name": name, **dist})
    return {
        "method": method,
        "n": n,
        "second_order": _bool("sensitivity.second_order", raw.get(
            "second_order", SECTION_DEFAULTS["sensitivity.second_order"])),
        "seed": _section_number("sensitivity.seed", raw.get(
            "seed", SECTION_DEFAULTS["sensitivity.seed"])),
        "parameters": parsed,
    }


def _parse_outputs(raw) -> dict:
    raw = _table("outputs", raw)
    _known("outputs", raw, ("store", "histories", "history_dt"))
    if "store" not in raw:
        raise StudyError("outputs.store: missing; the path of the Zarr store to write")
    store = _string("outputs.store", raw["store"])
    if not store.strip():
        raise StudyError("outputs.store: empty path")
    histories = raw.get("histories", [])
    if not isinstance(histories, list):
        raise StudyError(f"outputs.histories: expected a list of channel names, "
                         f"got {_kind(histories)} {_show(histories)}")
    histories = [_string(f"outputs.histories[{i}]", v, HISTORY_CHANNELS)
                 for i, v in enumerate(histories)]
    if len(set(histories)) != len(histories):
        raise StudyError(f"outputs.histories: {histories} repeats a channel")
    history_dt = None
    if histories:
        if "history_dt" not in raw:
            raise StudyError("outputs.history_dt: missing; the time step [s] histories are "
                             "resampled to")
        history_dt = _section_number("outputs.history_dt", raw["history_dt"])
    elif "history_dt" in raw:
        raise StudyError("outputs.history_dt: given but outputs.histories is empty")
    return {"store": store, "histories": histories, "history_dt": history_dt}


def _parse_execution(raw) -> dict:
    raw = _table("execution", raw)
    _known("execution", raw, ("batch_size", "workers"))
    return {key: _section_number(f"execution.{key}", raw.get(
        key, SECTION_DEFAULTS[f"execution.{key}"])) for key in ("batch_size", "workers")}


# --- whole-study checks: sampled values, every kind of run, time steps, histories --------------

def _sampled_ranges(sensitivity: dict, model: dict) -> dict:
    """{parameter: (min, max)} of the Sobol samples the study will run, each checked like an
    axis value (the samples are deterministic in the seed, so these are the values run)."""
    from .space import sobol_samples
    samples = sobol_samples(Study({"sensitivity": sensitivity}))
    ranges = {}
    for j, p in enumerate(sensitivity["parameters"]):
        where = f'sensitivity.parameters."{p["name"]}"'
        root, _, key = p["name"].partition(".")
        low, high = float(samples[:, j].min()), float(samples[:, j].max())
        for value in (low, high):
            try:
                _check_field_value(where, root, key, value, model)
            except StudyError as error:
                raise StudyError(f"{_one_line(error)} (a sampled value of the "
                                 f"{p['distribution']} distribution)") from None
        ranges[p["name"]] = (low, high)
    return ranges


def _probe_runs(model: dict, axes: list, sampled: dict) -> list:
    """(where, fields) of the runs to build at parse time: every combination of the contact
    law and integrator axes, then each other swept or sampled field at its smallest and largest
    value (one at a time, the rest nominal)."""
    choices = {}
    numeric = []
    for axis in axes:
        if axis["kind"] == "field" and axis["name"] in ("model.contact", "model.integrator"):
            choices[axis["name"]] = axis["values"]
        elif axis["kind"] == "field":
            values = axis["values"]
            if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
                values = sorted({min(values), max(values)})
            numeric += [(f'axes."{axis["name"]}" = {_show(v)}', {axis["name"]: v})
                        for v in values]
        elif axis["kind"] == "stiffness_ratio":
            numeric += [(f"axes.stiffness_ratio = {v:g}", {"stiffness_ratio": v})
                        for v in sorted({min(axis["values"]), max(axis["values"])})]
    for name, (low, high) in sampled.items():
        numeric += [(f'sensitivity.parameters."{name}" = {v:g} (sampled)', {name: v})
                    for v in sorted({low, high})]
    probes = []
    names = list(choices)
    for combo in itertools.product(*(choices[n] for n in names)):
        fields = dict(zip(names, combo))
        setting = {"contact": model["contact"], "integrator": model["integrator"],
                   **{n.partition(".")[2]: v for n, v in fields.items()}}
        where = (f"model.contact = {setting['contact']!r} with model.integrator = "
                 f"{setting['integrator']!r}")
        if setting["integrator"] == "hht":
            where += f" (hht_alpha {model['hht_alpha']:g})"
        where += f", vehicle {_vehicle_label(model)}"
        if model["wheel_flat"] is not None:
            where += " and model.wheel_flat"
        probes.append((where, fields))
    return probes + numeric


def _vehicle_label(model: dict) -> str:
    vehicle = model["vehicle"]
    if vehicle["preset"] is not None:
        return repr(vehicle["preset"])
    return f"custom {vehicle['type']!r}"


def _probe_point(fields: dict, speed: float):
    """The RunPoint of a probe run: ``fields`` (a ``stiffness_ratio`` key is the ratio) on a
    smooth rail at ``speed`` [m/s]."""
    from types import MappingProxyType

    from .spec import RunPoint
    fields = dict(fields)
    ratio = fields.pop("stiffness_ratio", None)
    return RunPoint(speed_kmh=speed * 3.6, psd=NO_PSD, stiffness_ratio=ratio,
                    fields=MappingProxyType(fields))


def _build_probe(spec, fields: dict, speed: float):
    """The kernel's RunSetup of one probe run (``spec.build`` on a short window without
    defects; the time step from the rule). The defects are built on the study's own geometry
    (``_check_defects``), not here."""
    from railsweep.kernels import simulation
    from railsweep.kernels.geometry import RunGeometry
    from .spec import build
    geometry = RunGeometry(min(spec.model.geometry.evaluation_length, 1.0), 0.0,
                           spec.model.geometry.boundary)
    inputs = build(spec, _probe_point(fields, speed), geometry=geometry, defects=False,
                   irregularity=False)
    settings = inputs.settings
    flats = () if settings["wheel_flat"] is None else (settings["wheel_flat"],)
    return simulation.prepare(
        inputs.track, inputs.vehicle, speed=speed, contact=settings["contact"],
        integrator=settings["integrator"], alpha=settings["hht_alpha"], dt=None,
        wheel_flats=flats, hertz_constant=settings["hertz_constant"],
        evaluation_length=geometry.evaluation_length, run_in=geometry.run_in,
        boundary=geometry.boundary)


def _check_defects(spec, fields: dict) -> None:
    """Build the support defects and the rail profile of one run on its real geometry."""
    from .spec import build
    build(spec, _probe_point(fields, 1.0), irregularity=False)


def _check_runs(model: dict, axes: list, sampled: dict, spec) -> None:
    """Let the kernel validate every kind of run the study makes (its ``prepare``: contact law
    against integrator and vehicle, wheel flats, geometry), and check each time step against
    the kernel's rule at the fastest speed: dt in [MIN_DT_FACTOR, MAX_DT_FACTOR] x the rule."""
    speed = max(v for a in axes if a["kind"] == "speed" for v in a["values"]) / 3.6
    rule, rule_where = math.inf, ""
    for i, (where, fields) in enumerate(_probe_runs(model, axes, sampled)):
        try:
            setup = _build_probe(spec, fields, speed)
        except (ValueError, TypeError) as error:
            raise StudyError(f"{where}: the kernel refuses the run: {_one_line(error)}") from None
        if "irregularity" in model:
            try:
                _check_defects(spec, fields)
            except (ValueError, TypeError) as error:
                raise StudyError(f"model.irregularity with {where}: the kernel refuses the "
                                 f"defect: {_one_line(error)}") from None
        if setup.dt < rule:
            rule, rule_where = setup.dt, ("" if i == 0 else f" with {where}")
    steps = []
    if model["dt"] is not None:
        steps.append(("model.dt", model["dt"]))
    for axis in axes:
        if axis["name"] == "model.dt":
            steps += [(f'axes."model.dt"[{i}]', v) for i, v in enumerate(axis["values"])]
    if "model.dt" in sampled:
        steps += [('sensitivity.parameters."model.dt" (sampled)', v) for v in sampled["model.dt"]]
    low, high = MIN_DT_FACTOR * rule, MAX_DT_FACTOR * rule
    for where, dt in steps:
        if not low <= dt <= high:
            raise StudyError(
                f"{where}: {dt:g} s is outside [{low:.3g}, {high:.3g}] s, {MIN_DT_FACTOR:g} to "
                f"{MAX_DT_FACTOR:g} x the kernel's time-step rule {rule:.3g} s "
                f"(railsweep.kernels.simulation.default_time_step at {speed * 3.6:g} km/h"
                f"{rule_where}); omit dt to use the rule")


def _check_histories(model: dict, axes: list, outputs: dict) -> None:
    """The history time grid (0 .. the slowest run) must stay within MAX_HISTORY_SAMPLES."""
    if not outputs["histories"]:
        return
    from .model import build_vehicle, run_geometry
    vehicle = build_vehicle(model["vehicle"])
    slowest = min(v for a in axes if a["kind"] == "speed" for v in a["values"]) / 3.6
    duration = run_geometry(model).duration(vehicle.length, slowest)
    samples = duration / outputs["history_dt"]
    if samples > MAX_HISTORY_SAMPLES:
        raise StudyError(
            f"outputs.history_dt: {outputs['history_dt']:g} s gives {samples:.3g} samples per "
            f"run ({duration:.3g} s at {slowest * 3.6:g} km/h); accepted: >= "
            f"{duration / MAX_HISTORY_SAMPLES:.3g} s (at most {MAX_HISTORY_SAMPLES} samples)")


# --- the study ------------------------------------------------------------------------------------

def canonical_json(data) -> str:
    """JSON with sorted keys and no whitespace: the same study gives the same text."""
    return json.dumps(data, sort_keys=True, separators=(",", ":"), ensure_ascii=True,
                      allow_nan=False)


@dataclass(frozen=True)
class Study:
    """A parsed, validated study: ``data`` is a plain JSON-able dict (see module docstring)."""

    data: dict

    @functools.cached_property
    def spec(self):
        """The typed :class:`~railsweep.pipeline.spec.StudySpec` of ``data``."""
        from .spec import StudySpec
        return StudySpec.from_data(self.data)

    @property
    def name(self) -> str:
        return self.data["study"]["name"]

    @property
    def model(self) -> dict:
        return self.data["model"]

    @property
    def axes(self) -> list:
        return self.data["axes"]

    @property
    def monte_carlo(self) -> dict:
        return self.data["monte_carlo"]

    @property
    def sensitivity(self) -> dict | None:
        return self.data["sensitivity"]

    @property
    def outputs(self) -> dict:
        return self.data["outputs"]

    @property
    def execution(self) -> dict:
        return self.data["execution"]

    @property
    def store(self) -> str:
        return self.data["outputs"]["store"]

    def to_dict(self) -> dict:
        return json.loads(canonical_json(self.data))

    def to_json(self) -> str:
        return canonical_json(self.data)

    def definition(self) -> dict:
        """Everything that determines the results: no execution settings, no store path and
        no ``study.description`` (free text; changing it keeps the study the same)."""
        data = self.to_dict()
        data.pop("execution")
        data["outputs"].pop("store")
        data["study"].pop("description", None)
        return data

    @property
    def hash(self) -> str:
        """sha256 of the canonical JSON of :meth:`definition`."""
        return hashlib.sha256(canonical_json(self.definition()).encode()).hexdigest()

    def with_execution(self, batch_size: int | None = None, workers: int | None = None) -> "Study":
        """A copy with execution settings changed (validated like the file's)."""
        execution = dict(self.execution)
        if batch_size is not None:
            execution["batch_size"] = batch_size
        if workers is not None:
            execution["workers"] = workers
        data = self.to_dict()
        data["execution"] = _parse_execution(execution)
        return Study(data)

    @classmethod
    def from_json(cls, text: str) -> "Study":
        return cls(json.loads(text))


# --- identity: what a store's results depend on --------------------------------------------------

GROWABLE = ("monte_carlo.realisations", "axes.speed_kmh.values")
PSD_PROBE_POINTS = 16   # wavenumbers at which each PSD's density enters the identity


def _plain(value):
    """A JSON-able copy of a kernel object's value: dataclasses by field, arrays as lists,
    numpy scalars as Python numbers; callables (e.g. a PSD's density) are left out."""
    import dataclasses

    import numpy as np
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        out = {}
        for f in dataclasses.fields(value):
            item = getattr(value, f.name)
            if callable(item) and not dataclasses.is_dataclass(item):
                continue
            out[f.name] = _plain(item)
        return out
    if isinstance(value, np.ndarray):
        return [_plain(v) for v in value.tolist()] if value.ndim else _plain(value.item())
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    return value


def kernel_version() -> str:
    """sha256 (first 16 hex digits) of the source of ``railsweep.kernels``: any change to the
    physics or numerics code changes it (the same hash stamps Numba's kernel cache)."""
    from railsweep.kernels.cache import source_hash
    return source_hash()


def resolved_model(study: Study) -> dict:
    """Every value of the nominal model that reaches the kernel: the track and the vehicle as
    built from their presets (or custom tables) with the overrides (all fields, matrices
    included), and each PSD
    the study samples (its density at PSD_PROBE_POINTS log-spaced wavenumbers of its valid band
    and its source). Axis and sampled values are in the definition itself."""
    import numpy as np

    from railsweep.kernels import irregularity
    from .model import build_track, build_vehicle
    model = study.model
    out = {
        "track": _plain(build_track(model["track"])),        # preset or custom
        "vehicle": _plain(build_vehicle(model["vehicle"])),
    }
    names = next((a["values"] for a in study.axes if a["kind"] == "psd"),
                 [study.monte_carlo["psd"]])
    psds = {}
    for name in names:
        if name == NO_PSD:
            continue
        spectrum = irregularity.psd(name)
        low, high = spectrum.valid_band
        omega = np.geomspace(low, high, PSD_PROBE_POINTS)
        psds[name] = {"valid_band": [low, high], "source": spectrum.source,
                      "density_at_probe_points": _plain(np.asarray(spectrum(omega), float))}
    out["psd"] = psds
    if "cross_level_psd" in study.monte_carlo:   # two rails (absent otherwise: hashes kept)
        from .model import cross_level_spectrum
        spectrum = cross_level_spectrum(study.monte_carlo["cross_level_psd"])
        low, high = spectrum.valid_band
        omega = np.geomspace(low, high, PSD_PROBE_POINTS)
        out["cross_level_psd"] = {
            "valid_band": [low, high], "source": spectrum.source,
            "density_at_probe_points": _plain(np.asarray(spectrum(omega), float))}
    return out


def identity(study: Study) -> dict:
    """What a store's results depend on: the definition, the resolved model, the railsweep
    version and the kernel version (see :func:`identity_differences`)."""
    from . import package_version
    return json.loads(canonical_json({
        "definition": study.definition(),
        "resolved": resolved_model(study),
        "railsweep_version": package_version(),
        "kernel_version": kernel_version(),
    }))


def identity_hash(ident: dict) -> str:
    return hashlib.sha256(canonical_json(ident).encode()).hexdigest()


def _flatten(value, prefix: str, out: dict) -> None:
    if isinstance(value, dict):
        for key, item in value.items():
            _flatten(item, f"{prefix}.{key}" if prefix else str(key), out)
    elif (isinstance(value, list) and value and all(isinstance(v, dict) for v in value)
          and all("name" in v for v in value)):
        for item in value:   # axes and uncertain parameters: by name
            _flatten({k: v for k, v in item.items() if k != "name"},
                     f"{prefix}.{item['name']}", out)
    else:
        out[prefix] = value


def flat_identity(ident: dict) -> dict:
    """{dotted field: value} of an identity; the definition's fields keep their study-file
    names (``monte_carlo.seed``, ``axes.speed_kmh.values``), the rest are ``resolved.*``,
    ``railsweep_version`` and ``kernel_version``."""
    out = {}
    _flatten(ident.get("definition", {}), "", out)
    rest = {k: v for k, v in ident.items() if k != "definition"}
    _flatten(rest, "", out)
    return out


def _short(value, limit: int = 60) -> str:
    text = "(absent)" if value is _ABSENT else canonical_json(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."


_ABSENT = object()


def identity_differences(old: dict, new: dict) -> list:
    """[(field, old value, new value)] of every field that differs, in field order."""
    a, b = flat_identity(old), flat_identity(new)
    return [(key, a.get(key, _ABSENT), b.get(key, _ABSENT)) for key in sorted(set(a) | set(b))
            if a.get(key, _ABSENT) != b.get(key, _ABSENT)]


def describe_differences(differences: list) -> str:
    """One line: ``field old -> new; field old -> new``."""
    return "; ".join(f"{key} {_short(old)} -> {_short(new)}" for key, old, new in differences)


def growth(old: dict, new: dict) -> tuple[list, list]:
    """(growable differences, other differences) between two identities. A difference is
    growable when ``monte_carlo.realisations`` grows or the speed list gains values after its
    existing ones (the old values a prefix of the new); both keep every existing run."""
    grows, others = [], []
    for key, before, after in identity_differences(old, new):
        ok = False
        if key == "monte_carlo.realisations":
            ok = isinstance(before, int) and isinstance(after, int) and after > before
        elif key == "axes.speed_kmh.values":
            ok = (isinstance(before, list) and isinstance(after, list)
                  and len(after) > len(before) and after[:len(before)] == before)
        (grows if ok else others).append((key, before, after))
    return grows, others


def parse_study(raw: dict) -> Study:
    """Validate a study table (as read from TOML) and return the parsed :class:`Study`."""
    raw = _table("study file", raw)
    _known("study file", raw, ("study", "model", "axes", "monte_carlo", "sensitivity",
                               "outputs", "execution"))
    for key in ("study", "model", "axes", "outputs"):
        if key not in raw:
            raise StudyError(f"{key}: missing; a study file needs [study], [model], [axes] "
                             f"and [outputs]")
    header = _table("study", raw["study"])
    _known("study", header, ("name", "description"))
    if "name" not in header:
        raise StudyError("study.name: missing")
    name = _string("study.name", header["name"])
    if not _NAME.fullmatch(name):
        raise StudyError(f"study.name: {name!r} may only hold letters, digits, '_' and '-'")
    description = _string("study.description", header.get("description", ""))
    model = _parse_model(raw["model"])
    axes = _parse_axes(raw["axes"], model)
    monte_carlo = _parse_monte_carlo(raw.get("monte_carlo", {}))
    psd_values = next((a["values"] for a in axes if a["kind"] == "psd"), [monte_carlo["psd"]])
    monte_carlo.update(_parse_cross_level(raw.get("monte_carlo", {}), model, psd_values))
    if monte_carlo["realisations"] > 1 and all(v == NO_PSD for v in psd_values):
        raise StudyError(f"monte_carlo.realisations: {monte_carlo['realisations']} identical "
                         f"runs on a smooth rail (psd \"none\"); use 1 or name a PSD")
    _check_profile_size(psd_values, monte_carlo, model)   # before anything is sampled
    _check_sampling(psd_values, monte_carlo)
    _check_cross_level_sampling(monte_carlo)
    sensitivity = None
    if "sensitivity" in raw:
        sensitivity = _parse_sensitivity(raw["sensitivity"], model, axes)
    data = {
        "study": {"name": name, "description": description},
        "model": model,
        "axes": axes,
        "monte_carlo": monte_carlo,
        "sensitivity": sensitivity,
        "outputs": _parse_outputs(raw["outputs"]),
        "execution": _parse_execution(raw.get("execution", {})),
    }
    study = Study(data)
    n_runs = math.prod(len(a["values"]) for a in axes) * monte_carlo["realisations"]
    if sensitivity is not None:
        d = len(sensitivity["parameters"])
        n_runs *= sensitivity["n"] * ((2 * d + 2) if sensitivity["second_order"] else (d + 2))
    if n_runs > MAX_RUNS:
        raise StudyError(f"study: {n_runs} runs is outside [1, {MAX_RUNS}]")
    sampled = {} if sensitivity is None else _sampled_ranges(sensitivity, model)
    _check_runs(model, axes, sampled, study.spec)
    _check_histories(model, axes, data["outputs"])
    _warn_speeds(axes)
    return study


MAX_STUDY_FILE_BYTES = 10_000_000   # a study file is a page of TOML; 10 MB is not one
MAX_NESTING = 32                     # tables / arrays inside each other (the schema needs <= 4)


def _nesting_depth(text: str) -> int:
    """Upper bound of the nesting of inline tables / arrays, counted on the text before the
    TOML parser recurses into them (brackets inside strings and comments count too, which only
    errs on the safe side for the bound MAX_NESTING)."""
    depth = deepest = 0
    for char in text:
        if char in "[{":
            depth += 1
            if depth > deepest:
                deepest = depth
                if deepest > MAX_NESTING:
                    return deepest
        elif char in "]}":
            depth = max(depth - 1, 0)
    return deepest


def _nested_too_deep(value, limit: int = MAX_NESTING) -> bool:
    stack = [(value, 0)]
    while stack:
        item, depth = stack.pop()
        if depth > limit:
            return True
        if isinstance(item, dict):
            stack += [(v, depth + 1) for v in item.values()]
        elif isinstance(item, list):
            stack += [(v, depth + 1) for v in item]
    return False


def _check_store_text(text: str) -> None:
    """``outputs.store`` must name a directory of its own: no NUL byte, not a file system root,
    not '.' or '..' (the study's own directory or its parent)."""
    where = f"outputs.store {text!r}"
    if "\0" in text:
        raise StudyError(f"{where}: contains a NUL byte; give a file system path")
    if Path(text).name in ("", ".", ".."):
        raise StudyError(f"{where}: names no directory of its own (a root, '.' or '..'); give "
                         f"a path such as results/NAME.zarr")


def load_study(path) -> Study:
    """Read and validate a study file (TOML, UTF-8).

    Every failure to read it (missing, unreadable, too large, not UTF-8, not TOML, nested
    beyond MAX_NESTING) is a one-line :class:`StudyError`."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > MAX_STUDY_FILE_BYTES:
            raise StudyError(f"{path}: {size} bytes is outside [0, {MAX_STUDY_FILE_BYTES}] for a "
                             f"study file")
        data = path.read_bytes()
    except OSError as error:
        raise StudyError(f"{path}: cannot read the study file "
                         f"({error.strerror or type(error).__name__})") from None
    except ValueError as error:   # e.g. an embedded NUL byte in the path
        raise StudyError(f"study file path {str(path)!r}: {_one_line(error)}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as error:
        line = data[:error.start].count(b"\n") + 1
        raise StudyError(f"{path}: not UTF-8 text (byte 0x{data[error.start]:02x} at offset "
                         f"{error.start}, line {line}); save the study file as UTF-8") from None
    if _nesting_depth(text) > MAX_NESTING:
        raise StudyError(f"{path}: tables or arrays nested deeper than {MAX_NESTING} levels; a "
                         f"study file needs at most 4")
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise StudyError(f"{path}: not valid TOML: {_one_line(error)}") from None
    except RecursionError:
        raise StudyError(f"{path}: tables or arrays nested too deeply") from None
    if _nested_too_deep(raw):
        raise StudyError(f"{path}: tables nested deeper than {MAX_NESTING} levels; a study "
                         f"file needs at most 4")
    from .plan import resolve_store
    study = parse_study(raw)
    _check_store_text(study.outputs["store"])
    return resolve_store(study, path)   # a relative store: from the file's directory
