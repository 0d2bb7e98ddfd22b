"""Study files: the kernel probes of the parse -- every kind of run a study makes is prepared
by the kernel (``railsweep.kernels.simulation.prepare``, no time stepping) and its defects
built on the study's geometry, the time steps are held to the kernel's rule, the Sobol samples
checked like axis values, and the irregularity sampling, the profile size and the history grid
checked against their limits, so that a study the kernel would refuse is refused here, before
anything is written."""

from __future__ import annotations

import dataclasses
import itertools
import math

from ..model import build_vehicle, cross_level_spectrum, law_parameters
from .model_sections import (LAW_FIELDS, check_defect_geometry, check_field_value,
                             check_flat_geometry)
from .sections import NO_PSD
from ..space import sobol_samples
from ..build import build
from ..spec import ModelSpec, MonteCarloSpec, OutputsSpec, RunPoint, StudySpec, thawed
from ..validation import StudyError, StudyWarning, one_line, show

MAX_HISTORY_SAMPLES = 1_000_000   # history samples per run and channel (one run's time grid)
# The time step: at most MAX_DT_FACTOR times the kernel's rule
# (railsweep.kernels.simulation.default_time_step: 20 steps per period of the stiffest contact or
# rail-on-pad mode, a wheel crossing a rail element in >= 4 steps), i.e. >= 2 steps per period of
# that mode (beyond it the mode is aliased, not integrated) and <= 2.5 elements per step; and at
# least MIN_DT_FACTOR times the rule (finer steps only add cost and round-off).
MAX_DT_FACTOR = 10.0
MIN_DT_FACTOR = 1e-3
MAX_PROFILE_SAMPLES = 2**25   # FFT length of one run's profile (~1 GB of working arrays)


def check_sampling(psd_names, monte_carlo: MonteCarloSpec) -> None:
    """Let the kernel check band and dx against each PSD (a 1 m profile costs microseconds)."""
    from railsweep.kernels import irregularity
    for name in psd_names:
        if name == NO_PSD:
            continue
        try:
            irregularity.sample(irregularity.psd(name), 1.0, 0, 0,
                                band=monte_carlo.band_m, dx=monte_carlo.dx_m)
        except ValueError as error:
            raise StudyError(f"monte_carlo: band_m {list(monte_carlo.band_m)} / dx_m "
                             f"{monte_carlo.dx_m:g} with psd {name!r}: "
                             f"{one_line(error)}") from None


def check_cross_level_sampling(monte_carlo: MonteCarloSpec) -> None:
    """Let the kernel check the cross-level spectrum (a user table's validity range) against
    the band and dx."""
    if monte_carlo.cross_level_psd is None:
        return
    from railsweep.kernels import irregularity
    where = "monte_carlo.cross_level_psd"
    try:
        spectrum = cross_level_spectrum(monte_carlo.cross_level_psd)
        irregularity.sample(spectrum, 1.0, 0, 0, band=monte_carlo.band_m, dx=monte_carlo.dx_m)
    except ValueError as error:
        raise StudyError(f"{where}: with band_m {list(monte_carlo.band_m)} / dx_m "
                         f"{monte_carlo.dx_m:g}: {one_line(error)}") from None


def check_lateral_sampling(monte_carlo: MonteCarloSpec) -> None:
    """Let the kernel check the alignment and gauge spectra against the band and dx."""
    if monte_carlo.alignment_psd is None:
        return
    from railsweep.kernels import lateral_irregularity
    gauge = monte_carlo.gauge_psd
    try:
        lateral_irregularity.sample_lateral(
            lateral_irregularity.alignment_psd(monte_carlo.alignment_psd), 1.0, 0, 0,
            gauge=None if gauge is None else lateral_irregularity.gauge_psd(gauge),
            band=monte_carlo.band_m, dx=monte_carlo.dx_m)
    except ValueError as error:
        raise StudyError(f"monte_carlo.alignment_psd: with band_m {list(monte_carlo.band_m)} / "
                         f"dx_m {monte_carlo.dx_m:g}: {one_line(error)}") from None


def check_profile_size(psd_names, monte_carlo: MonteCarloSpec, model: ModelSpec) -> None:
    """Refuse, with the estimate, a profile step that makes one run's irregularity FFT too large
    to allocate (before anything is sampled): the FFT length of ``irregularity.sampling_grid``
    over the run's rail length must stay within MAX_PROFILE_SAMPLES."""
    if all(name == NO_PSD for name in psd_names):
        return
    from railsweep.kernels import irregularity
    vehicle = build_vehicle(model.vehicle)
    length = model.geometry.track_length(vehicle.length)
    dx, longest = monte_carlo.dx_m, monte_carlo.band_m[1]
    estimate = max(length, 2.0 * longest) / dx   # lower bound of the FFT length, no allocation
    if estimate > MAX_PROFILE_SAMPLES:
        smallest = max(length, 2.0 * longest) / MAX_PROFILE_SAMPLES
        raise StudyError(f"monte_carlo.dx_m: {dx:g} m gives >= {estimate:.3g} profile samples "
                         f"per run (~{32 * estimate / 1e9:.3g} GB for a {length:.3g} m rail); "
                         f"accepted: >= {smallest:.3g} m (at most {MAX_PROFILE_SAMPLES} samples)")
    _, n_period = irregularity.sampling_grid(length, monte_carlo.band_m, dx)
    if n_period > MAX_PROFILE_SAMPLES:
        raise StudyError(f"monte_carlo.dx_m: {dx:g} m gives {n_period:.3g} profile samples per "
                         f"run (~{32 * n_period / 1e9:.3g} GB); accepted: at most "
                         f"{MAX_PROFILE_SAMPLES} samples")


# --- whole-study checks: sampled values, every kind of run, time steps, histories --------------

def sampled_ranges(sensitivity, model: ModelSpec) -> dict:
    """{parameter: (min, max)} of the Sobol samples the study will run (``sensitivity``: the
    study's :class:`~railsweep.pipeline.spec.SensitivitySpec`), each checked like an
    axis value (the samples are deterministic in the seed, so these are the values run)."""
    samples = sobol_samples(sensitivity)
    ranges = {}
    for j, p in enumerate(sensitivity.parameters):
        where = f'sensitivity.parameters."{p.name}"'
        root, _, key = p.name.partition(".")
        low, high = float(samples[:, j].min()), float(samples[:, j].max())
        for value in (low, high):
            try:
                check_field_value(where, root, key, value, model)
            except StudyError as error:
                raise StudyError(f"{one_line(error)} (a sampled value of the "
                                 f"{p.distribution} distribution)") from None
        ranges[p.name] = (low, high)
    return ranges


def _probe_runs(model: ModelSpec, axes: tuple, sampled: dict) -> list:
    """(where, fields) of the runs to build at parse time: every combination of the contact
    law and integrator axes, then each other swept or sampled field at its smallest and largest
    value (one at a time, the rest nominal). A contact law's own parameter that only an axis or
    a sensitivity parameter gives (model.contact_stiffness) takes its first value in the
    runs that do not vary it."""
    choices = {}
    numeric = []
    for axis in axes:
        if axis.kind == "field" and axis.name in ("model.contact", "model.integrator"):
            choices[axis.name] = axis.values
        elif axis.kind == "field":
            values = axis.values
            if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
                values = sorted({min(values), max(values)})
            numeric += [(f'axes."{axis.name}" = {show(v)}', {axis.name: v}) for v in values]
        elif axis.kind == "stiffness_ratio":
            numeric += [(f"axes.stiffness_ratio = {v:g}", {"stiffness_ratio": v})
                        for v in sorted({min(axis.values), max(axis.values)})]
    for name, (low, high) in sampled.items():
        numeric += [(f'sensitivity.parameters."{name}" = {v:g} (sampled)', {name: v})
                    for v in sorted({low, high})]
    probes = []
    names = list(choices)
    for combo in itertools.product(*(choices[n] for n in names)):
        fields = dict(zip(names, combo))
        setting = {"contact": model.contact, "integrator": model.integrator,
                   **{n.partition(".")[2]: v for n, v in fields.items()}}
        where = (f"model.contact = {setting['contact']!r} with model.integrator = "
                 f"{setting['integrator']!r}")
        if setting["integrator"] == "hht":
            where += f" (hht_alpha {model.hht_alpha:g})"
        where += f", vehicle {_vehicle_label(model)}"
        if model.wheel_flat is not None:
            where += " and model.wheel_flat"
        probes.append((where, fields))
    given = {}
    for key in LAW_FIELDS:
        name = f"model.{key}"
        if model.law_parameters.get(key) is None:
            axis = next((a.values for a in axes if a.name == name), None)
            if axis is not None or name in sampled:
                given[name] = axis[0] if axis is not None else sampled[name][0]
    return [(where, {**given, **fields}) for where, fields in probes + numeric]


def _vehicle_label(model: ModelSpec) -> str:
    vehicle = model.vehicle
    if vehicle["preset"] is not None:
        return repr(vehicle["preset"])
    return f"custom {vehicle['type']!r}"


def _probe_point(fields: dict, speed: float):
    """The RunPoint of a probe run: ``fields`` (a ``stiffness_ratio`` key is the ratio) on a
    smooth rail at ``speed`` [m/s]."""
    from types import MappingProxyType

    fields = dict(fields)
    ratio = fields.pop("stiffness_ratio", None)
    return RunPoint(speed_kmh=speed * 3.6, psd=NO_PSD, stiffness_ratio=ratio,
                    fields=MappingProxyType(fields))


def _build_probe(spec, fields: dict, speed: float):
    """The kernel's RunSetup of one probe run (``build.build`` on a short window without
    defects; the time step from the rule). The defects are built on the study's own geometry
    (``_check_defects``), not here."""
    from railsweep.kernels import simulation
    from railsweep.kernels.geometry import RunGeometry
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
        law_parameters=law_parameters(settings), evaluation_length=geometry.evaluation_length, run_in=geometry.run_in,
        boundary=geometry.boundary)


def _check_defects(spec, fields: dict) -> None:
    """Build the support defects and the rail profile of one run on its real geometry."""
    build(spec, _probe_point(fields, 1.0), irregularity=False)


def check_runs(spec: StudySpec, sampled: dict) -> None:
    """Let the kernel validate every kind of run the study makes (its ``prepare``: contact law
    against integrator and vehicle, wheel flats, geometry), and check each time step against
    the kernel's rule at the fastest speed: dt in [MIN_DT_FACTOR, MAX_DT_FACTOR] x the rule."""
    model, axes = spec.model, spec.axes
    speed = max(spec.speeds_kmh) / 3.6
    rule, rule_where = math.inf, ""
    for i, (where, fields) in enumerate(_probe_runs(model, axes, sampled)):
        try:
            setup = _build_probe(spec, fields, speed)
        except (ValueError, TypeError) as error:
            raise StudyError(f"{where}: the kernel refuses the run: {one_line(error)}") from None
        if model.irregularity is not None:
            try:
                _check_defects(spec, fields)
            except (ValueError, TypeError) as error:
                raise StudyError(f"model.irregularity with {where}: the kernel refuses the "
                                 f"defect: {one_line(error)}") from None
        if setup.dt < rule:
            rule, rule_where = setup.dt, ("" if i == 0 else f" with {where}")
    steps = []
    if model.dt is not None:
        steps.append(("model.dt", model.dt))
    for axis in axes:
        if axis.name == "model.dt":
            steps += [(f'axes."model.dt"[{i}]', v) for i, v in enumerate(axis.values)]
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


GEOMETRY_ROOTS = ("irregularity", "wheel_flat")   # fields the geometry rules read


def check_varied_geometry(model: ModelSpec, axes: tuple, sampled: dict) -> None:
    """The defect and flat geometry rules (``check_defect_geometry``, ``check_flat_geometry``:
    slopes, trough curvature, a flat against its wheel) at every corner of the swept and
    sampled values of their fields and of ``vehicle.wheel_radius`` (each at its smallest and
    largest value; the rules are monotonic in each field, so the corners hold the extremes).
    A refused corner is named with the values that make it; a warning is given once, and only
    when the file's own values do not already give it."""
    import warnings

    varied = {}
    for axis in axes:
        if axis.kind == "field" and (axis.root in GEOMETRY_ROOTS
                                     or axis.name == "vehicle.wheel_radius"):
            values = [v for v in axis.values if isinstance(v, (int, float))
                      and not isinstance(v, bool)]
            if values:
                varied[axis.name] = (f'axes."{axis.name}"', sorted({min(values), max(values)}))
    for name, (low, high) in sampled.items():
        if name.partition(".")[0] in GEOMETRY_ROOTS or name == "vehicle.wheel_radius":
            varied[name] = (f'sensitivity.parameters."{name}" (sampled)', sorted({low, high}))
    if not varied:
        return
    radius = build_vehicle(model.vehicle).wheel_radius
    flat = model.wheel_flat

    def messages(fields: dict) -> list:
        geometry = {"irregularity": thawed(model.irregularity),
                    "wheel_flat": None if flat is None else dataclasses.asdict(flat)}
        wheel_radius = fields.get("vehicle.wheel_radius", radius)
        for name, value in fields.items():
            root, _, rest = name.partition(".")
            if root == "irregularity":
                section, _, key = rest.partition(".")
                geometry["irregularity"][section][key] = value
            elif root == "wheel_flat":
                geometry["wheel_flat"][rest] = value
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            if geometry["irregularity"] is not None:
                check_defect_geometry(geometry["irregularity"], wheel_radius)
            check_flat_geometry(geometry["wheel_flat"], wheel_radius)
        return [str(w.message) for w in caught]

    nominal = set(messages({}))
    given = set()
    names = list(varied)
    for corner in itertools.product(*(varied[n][1] for n in names)):
        fields = dict(zip(names, corner))
        label = " and ".join(f"{varied[n][0]} = {v:g}" for n, v in fields.items())
        try:
            found = messages(fields)
        except StudyError as error:
            raise StudyError(f"{label}: {one_line(error)}") from None
        for message in found:
            if message not in nominal and message not in given:
                given.add(message)
                warnings.warn(f"{label}: {message}", StudyWarning, stacklevel=2)


def check_histories(model: ModelSpec, axes: tuple, outputs: OutputsSpec) -> None:
    """The history time grid (0 .. the slowest run) must stay within MAX_HISTORY_SAMPLES."""
    if not outputs.histories:
        return
    vehicle = build_vehicle(model.vehicle)
    slowest = min(v for a in axes if a.kind == "speed" for v in a.values) / 3.6
    duration = model.geometry.duration(vehicle.length, slowest)
    samples = duration / outputs.history_dt
    if samples > MAX_HISTORY_SAMPLES:
        raise StudyError(
            f"outputs.history_dt: {outputs.history_dt:g} s gives {samples:.3g} samples per "
            f"run ({duration:.3g} s at {slowest * 3.6:g} km/h); accepted: >= "
            f"{duration / MAX_HISTORY_SAMPLES:.3g} s (at most {MAX_HISTORY_SAMPLES} samples)")
