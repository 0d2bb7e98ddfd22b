"""One vehicle-track run, from validated inputs to an xarray result.

:func:`prepare` sizes the track, assembles the model and chooses the time step; the static
equilibrium of vehicle and track under gravity is solved here, :func:`start_run` is the start of
every driver, :func:`kernel_arrays` the Numba kernel's inputs and :class:`SimulationResult`
wraps the records (docs/design.md, section 5, results of one run). The fast kernel is marched by
:func:`railsweep.kernels.drive.march`; ``simulate`` (:mod:`railsweep.kernels.solve`) picks it or
the slow reference solver (:mod:`railsweep.kernels.reference`); both build on this module, which
imports neither.

Run geometry (a track sized here): the trailing wheel starts ``boundary`` metres from the left
end; the evaluation window starts ``run_in`` metres after the leading wheel's start and is
``evaluation_length`` long; the run ends when the trailing wheel leaves the window; a boundary
zone of ``boundary`` metres stays beyond the leading wheel. Wheel summaries use only the
instants when that wheel is inside the window; support summaries use the supports inside it.

Default time step (``dt=None``): dt = min(1 / (20 f_max), h / (4 v)) with
f_max = max(f_contact, f_track), f_contact = sqrt(k_H (1/m_u + 1/(m_r a))) / 2 pi
(contact stiffness k_H at the static load: linearised Hertz, or the ``spring`` law's own; unsprung
mass m_u per wheel, rail mass per
length m_r over one sleeper bay a), f_track = sqrt(k_pad / (m_r a)) / 2 pi (rail on pads) or
sqrt(k_w / m_r) / 2 pi (Winkler); 20 steps per period of the stiffest contact mode keep the
period error at 1.0 % with HHT alpha = -0.1 (algorithmic damping ratio 3e-4 there; 0.8 % with
average acceleration), and a wheel crosses an element in at least 4 steps. m_u is the vehicle's
``unsprung_mass``: on two rails half the wheelset per wheel, its mass per contact in bounce, so
a symmetric two-rail model has the dt of its one-rail equivalent (the wheelset's roll, mass
2 J / d^2 per contact, puts its contact mode 1.1 % higher for full_car_hs_3d and 1.7 % for
freight_wagon, about 19.7 steps per period: m_r a is far below m_u).
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:   # annotations only: SciPy and xarray are imported where they are used, so
    import scipy.sparse as sp   # importing the kernels loads neither (tests/test_imports.py)
    import xarray as xr

from . import contact as _contact
from . import integrate as _integrate
from .banded import band_factor
from .filters import butterworth_lowpass, welch
from .geometry import DEFAULT_GEOMETRY, RunGeometry
from .irregularity import RailProfile, WheelDefect
from .track import (GRAVITY, Track, TrackModel, assemble, dof_positions, half_bandwidth,
                    lower_band)
from .elements import element_damping_coupling as _track_element_damping_coupling
from .elements import element_inertia_coupling as _track_element_inertia_coupling
from .variables import (ANY_WHEEL_IN_WINDOW, DERIVATIONS, RAIL_NAMES, RAIL_SUMMARY_VARIABLES,
                        RUN_COORDINATES, RUN_VARIABLES, STEP_CHANNELS, SUMMARY_VARIABLES,
                        WHEEL_IN_WINDOW, WINDOW_SEATS_PER_RAIL, WINDOW_SUPPORTS, Reduction)
from .vehicle import Vehicle

from .names import DEFAULT_HHT_ALPHA, DEFAULT_INTEGRATOR, INTEGRATORS, LAWS_BY_NAME  # noqa: E402
CACHE_BUDGET_BYTES = 256e6


@dataclass
class RunSetup:
    """Everything a solver needs for one run (built by :func:`prepare`)."""

    track: Track
    model: TrackModel
    vehicle: Vehicle
    contact: str
    law: int
    integrator: str
    alpha: float
    speed: float
    dt: float
    n_steps: int
    x_start: np.ndarray
    window: tuple
    profile: RailProfile
    defects: list
    hertz_constant: float
    law_param: np.ndarray
    record_every: int
    probes: np.ndarray
    tolerance: float = 1e-12
    max_iter: int = 60
    cache_columns: int | None = None
    wheel_extras: dict = field(default_factory=dict)
    lowpass_cutoff: float = 100.0
    profile_right: RailProfile | None = None     # two rails: the right rail's profile
    moving_window: float | None = None           # tolerance of the moving window (None: off)
    # (n_steps + 1, n_wheels) [N]: a vertical force on each wheel at every step, in the sense
    # of gravity, beside the vehicle's weight (None: none; :func:`with_wheel_load`)
    wheel_load: np.ndarray | None = None

    @property
    def n_rails(self) -> int:
        return self.model.n_rails

    def rail_profiles(self) -> list:
        """The vertical profile of each rail (left first)."""
        return [self.profile] if self.n_rails == 1 else [self.profile, self.profile_right]

    @property
    def beta_gamma(self):
        return _integrate.newmark_coefficients(self.dt, self.alpha)

    @property
    def window_supports(self) -> np.ndarray:
        x = self.model.support_x
        return np.flatnonzero((x >= self.window[0]) & (x <= self.window[1]))

    def wheel_arrays(self) -> _integrate.WheelArrays:
        n_w = self.vehicle.n_wheels
        n_c = max([d.values.size for d in self.defects], default=2)
        defect = np.zeros((n_w, n_c))
        circ = np.ones(n_w)
        start = np.zeros(n_w)
        has = np.zeros(n_w, np.bool_)
        for d in self.defects:
            if d.values.size != n_c:
                # resample to the common length (periodic linear interpolation)
                s = np.arange(n_c) * d.circumference / n_c
                values = d(s - d.start)
            else:
                values = d.values
            defect[d.wheel] = values
            circ[d.wheel] = d.circumference
            start[d.wheel] = d.start
            has[d.wheel] = True
        extras = {
            "flat_length": np.zeros(n_w), "flat_depth": np.zeros(n_w),
            "flat_kind": np.zeros(n_w, np.int64), "flat_centre": np.zeros(n_w),
            "radial_stiffness": np.zeros(n_w),
            "radius": np.full(n_w, self.vehicle.wheel_radius),
        }
        extras.update(self.wheel_extras)
        return _integrate.WheelArrays(
            dof=self.vehicle.wheel_dofs.astype(np.int64),
            x_start=self.x_start.astype(float),
            law=self.law,
            param=self.law_param,
            profile_x0=float(self.profile.x0),
            profile_dx=float(self.profile.dx),
            profile=np.stack([p.values for p in self.rail_profiles()]),
            defect=defect,
            defect_circ=circ,
            defect_start=start,
            has_defect=has,
            **extras,
            rail=self.vehicle.wheel_rails.astype(np.int64),
            load=(np.zeros((0, n_w)) if self.wheel_load is None
                  else np.ascontiguousarray(self.wheel_load, dtype=float)),
        )

    def irregularity_at(self, t: float) -> np.ndarray:
        x = self.x_start + self.speed * t
        profiles = self.rail_profiles()
        r = np.array([profiles[rail](xx) for rail, xx in zip(self.vehicle.wheel_rails, x)],
                     float).reshape(x.shape) if self.n_rails == 2 else self.profile(x)
        for d in self.defects:
            r[d.wheel] += d(self.speed * t)
        return r

    def support_arrays(self) -> _integrate.SupportArrays:
        m, j = self.model, self.window_supports
        if m.support_x.size == 0:
            empty = np.zeros(0, np.int64)
            return _integrate.SupportArrays(empty, empty, empty, np.zeros(0), np.zeros(0),
                                            np.zeros(0), np.zeros(0))
        # two rails: one entry per rail seat, (support, rail) in C order
        def seats(values, dtype=float):
            return np.ascontiguousarray(values[j].reshape(-1), dtype=dtype)
        return _integrate.SupportArrays(
            seats(m.support_rail_dof, np.int64), seats(m.sleeper_dof, np.int64),
            seats(m.ballast_dof, np.int64), seats(m.pad_stiffness), seats(m.pad_damping),
            seats(m.ballast_stiffness), seats(m.ballast_damping),
        )

    def controls(self) -> _integrate.Controls:
        beta, gamma = self.beta_gamma
        return _integrate.Controls(
            speed=float(self.speed), dt=float(self.dt), n_steps=int(self.n_steps),
            alpha=float(self.alpha), beta=float(beta), gamma=float(gamma),
            window_start=float(self.window[0]), window_end=float(self.window[1]),
            record_every=int(self.record_every), tolerance=float(self.tolerance),
            max_iter=int(self.max_iter), energy_cap=self.energy_cap,
        )

    @property
    def energy_cap(self) -> float:
        """Divergence bound on the kinetic energy [J]: the weight of vehicle and track times 1 m
        (no vertical motion of a vehicle on a track can gain more than such a fall)."""
        weight = self.vehicle.weight + float(np.abs(self.model.gravity_load).sum())
        if not self.track.self_weight:
            weight += GRAVITY * float(self.model.mass.diagonal().sum())
        return weight * 1.0

    @property
    def n_records(self) -> int:
        """Rows of the histories recorded every record_every steps (and of ``time``)."""
        return self.n_steps // self.record_every + 1

    def history_widths(self) -> dict:
        """{Recorder history: columns}: per wheel, per vehicle DOF, per window support (on
        each rail) or per probe (on each rail)."""
        n_w, n_v = self.vehicle.n_wheels, self.vehicle.n_dof
        n_s = self.window_supports.size * self.n_rails if self.model.support_x.size else 0
        n_p = self.probes.size * self.n_rails
        widths = {name: n_w for name in ("contact_force", "wheel_displacement",
                                         "rail_displacement", "irregularity", "rail_moment")}
        widths.update({name: n_v for name in ("vehicle_displacement", "vehicle_velocity",
                                              "vehicle_acceleration")})
        widths.update(pad_force=n_s, sleeper_acceleration=n_s, probe_displacement=n_p,
                      probe_moment=n_p)
        return widths

    def history_rows(self, name: str) -> int:
        """Rows of a Recorder history: n_steps + 1 for the STEP_CHANNELS, :attr:`n_records`
        for the SAMPLED_CHANNELS."""
        return self.n_steps + 1 if name in STEP_CHANNELS else self.n_records

    def record_bytes(self) -> int:
        """Bytes of the histories :meth:`new_recorder` allocates (8-byte floats)."""
        return 8 * sum(self.history_rows(name) * width
                       for name, width in self.history_widths().items())

    def new_recorder(self) -> _integrate.Recorder:
        """A Recorder by the recording policy of :mod:`railsweep.kernels.variables`: the
        STEP_CHANNELS with a row per time step (n_steps + 1), the SAMPLED_CHANNELS with a row
        every record_every steps (:attr:`n_records`)."""
        n_w = self.vehicle.n_wheels
        n_s = self.window_supports.size * self.n_rails if self.model.support_x.size else 0
        element, xi = self.model.element_at(self.probes)
        if self.n_rails == 2:   # every probe on both rails: left ones first (rail-major)
            element = np.concatenate([element, element + self.model.n_elements])
            xi = np.concatenate([xi, xi])
        histories = {name: np.zeros((self.history_rows(name), width))
                     for name, width in self.history_widths().items()}
        return _integrate.Recorder(
            **histories, probe_element=element.astype(np.int64), probe_xi=xi.astype(float),
            max_contact=np.full(n_w, -np.inf), min_contact=np.full(n_w, np.inf),
            loss_time=np.zeros(n_w), time_in_window=np.zeros(n_w),
            max_pad=np.full(n_s, -np.inf), max_sleeper=np.full(n_s, -np.inf),
            max_ballast=np.full(n_s, -np.inf),
            max_sleeper_acceleration=np.full(n_s, -np.inf),
            loss_episodes=np.zeros(n_w, np.int64), in_contact=np.ones(n_w, np.bool_),
            wheel_x=np.zeros(n_w),
        )


def _check_positive(name, value, unit, allow_zero=False):
    value = float(value)
    ok = value >= 0 if allow_zero else value > 0
    if not (np.isfinite(value) and ok):
        raise ValueError(f"{name} must be {'>=' if allow_zero else '>'} 0 {unit}, got {value!r}")
    return value


MAX_SPEED = 600.0 / 3.6   # [m/s] 600 km/h, the study files' limit (a larger value is a unit slip)


def _check_speed(speed, limit: float | None = MAX_SPEED) -> float:
    """speed [m/s] in [0, limit]; the message gives km/h too (study files use km/h)."""
    if isinstance(speed, bool) or not isinstance(speed, (int, float, np.integer, np.floating)):
        raise ValueError(f"speed: expected a number in m/s, got {speed!r}")
    speed = float(speed)
    if not np.isfinite(speed) or speed < 0:
        raise ValueError(f"speed: {speed:g} m/s ({speed * 3.6:g} km/h) is outside "
                         f"[0, {MAX_SPEED:.6g}] m/s (0 to 600 km/h; simulate takes m/s)")
    if limit is not None and speed > limit * (1.0 + 1e-12):   # 600 * (1 / 3.6) > 600 / 3.6
        raise ValueError(f"speed: {speed:g} m/s ({speed * 3.6:g} km/h) is outside "
                         f"[0, {limit:.6g}] m/s (0 to {limit * 3.6:g} km/h; simulate takes "
                         f"m/s; speed_limit=None for a theoretical check beyond it)")
    return speed


def prepare(track: Track, vehicle: Vehicle, speed: float, contact: str = "hertz",
            irregularity: RailProfile | None = None,
            integrator: str = DEFAULT_INTEGRATOR, dt: float | None = None,
            alpha: float = DEFAULT_HHT_ALPHA, wheel_defects=(), wheel_flats=(),
            hertz_constant: float | None = None, law_parameters=None,
            evaluation_length: float = DEFAULT_GEOMETRY.evaluation_length,
            run_in: float = DEFAULT_GEOMETRY.run_in, boundary: float = DEFAULT_GEOMETRY.boundary,
            start: float | None = None,
            travel: float | None = None, duration: float | None = None,
            window: tuple | None = None, record_every: int = 1, probes=(),
            cache_columns: int | None = None, lowpass_cutoff: float = 100.0,
            speed_limit: float | None = MAX_SPEED, moving_window=None) -> RunSetup:
    """Validate the inputs of one run and build its :class:`RunSetup` (see :func:`simulate`).

    speed [m/s] must lie in [0, speed_limit]; the default limit is 600 km/h (a larger value
    is a km/h / m/s slip); ``speed_limit=None`` lifts it for theoretical checks (critical and
    supercritical speeds of a beam)."""
    if not isinstance(track, Track):
        raise ValueError(f"track must be a railsweep Track, got {type(track).__name__}")
    if not isinstance(vehicle, Vehicle):
        raise ValueError(f"vehicle must be a railsweep Vehicle, got {type(vehicle).__name__}")
    speed = _check_speed(speed, speed_limit)
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")
    alpha = float(alpha) if integrator == "hht" else 0.0
    if not -1.0 / 3.0 <= alpha <= 0.0:
        raise ValueError(f"alpha must be in [-1/3, 0] for HHT, got {alpha!r}")
    if vehicle.is_moving_force:
        contact = "force"
    law = _contact.law_code(contact)
    if law == _contact.LAWS["force"] and not vehicle.is_moving_force:
        raise ValueError("contact 'force' is only for the moving_force vehicle")
    if contact == "rigid" and alpha == 0.0:
        raise ValueError(
            "contact 'rigid' needs integrator 'hht' with alpha < 0: the average-acceleration rule "
            "leaves the constraint force of a rigid contact oscillating undamped (2 dt chatter)"
        )
    if int(record_every) != record_every or record_every < 1:
        raise ValueError(f"record_every must be an integer >= 1, got {record_every!r}")
    for name, value in (("evaluation_length", evaluation_length), ("run_in", run_in),
                        ("boundary", boundary)):
        _check_positive(name, value, "m", allow_zero=name != "evaluation_length")

    # --- geometry ----------------------------------------------------------------------------
    length_v = vehicle.length
    lead0 = boundary + length_v if start is None else float(start)
    if window is None:
        window = (lead0 + run_in, lead0 + run_in + evaluation_length)
    if speed > 0 and duration is not None:
        if travel is not None:
            raise ValueError("give travel [m] or duration [s] for a moving load, not both")
        travel = _check_positive("duration", duration, "s") * speed
    if speed > 0 and travel is None:
        travel = window[1] - (lead0 - length_v)
    if track.is_sized:
        sized = track
    else:
        sized = track.sized_for(lead0 + (travel or 0.0) + boundary)
    total = sized.total_length
    x_start = lead0 - vehicle.wheel_offsets
    if speed > 0:
        _check_positive("travel", travel, "m")
        t_end = travel / speed
    else:
        if duration is None:
            raise ValueError("duration must be given (> 0 s) when speed is 0")
        t_end = _check_positive("duration", duration, "s")
        travel = 0.0
    leaves = vehicle.is_moving_force and x_start.max() <= total + 1e-9
    if x_start.min() < -1e-9 or (x_start.max() + travel > total + 1e-9 and not leaves):
        raise ValueError(
            f"wheels must stay on the {total:.3f} m track: leading wheel starts at {lead0:.3f} m "
            f"and travels {travel:.3f} m (size the track with run_length() or give start/travel; "
            f"only a moving force may leave the track)"
        )
    run_window = (float(window[0]), float(window[1]))
    if not run_window[0] < run_window[1]:
        raise ValueError(f"window must be increasing, got {run_window!r}")

    model = assemble(sized)

    # --- contact parameters ------------------------------------------------------------------
    if hertz_constant is None:
        rail = sized.rail
        hertz_constant = _contact.hertz_constant(vehicle.wheel_radius, rail.head_radius,
                                                 rail.youngs_modulus, rail.poisson_ratio)
    hertz_constant = _check_positive("hertz_constant", hertz_constant, "N/m^1.5")
    loads = vehicle.wheel_loads
    param = np.zeros((vehicle.n_wheels, 2))
    param[:, 0] = _contact.law_constants(contact, hertz_constant, loads, law_parameters)
    extras = {}
    if contact == "adaptive":
        extras = _contact.adaptive_wheel_arrays(vehicle, hertz_constant, wheel_flats)
    flats = list(wheel_flats)
    for flat in flats:
        if not isinstance(flat, _contact.WheelFlat):
            raise ValueError("wheel_flats must be WheelFlat objects")
        if vehicle.is_moving_force:
            raise ValueError("wheel_flats need a vehicle with wheels (not a moving force)")

    # --- irregularity ------------------------------------------------------------------------
    defects = list(wheel_defects)
    if contact != "adaptive":    # model (a): the flat as a profile deviation under the spring
        defects += [flat.as_defect(vehicle.wheel_radius) for flat in flats]
    for d in defects:
        if not isinstance(d, WheelDefect):
            raise ValueError("wheel_defects must be WheelDefect objects")
        if not 0 <= d.wheel < vehicle.n_wheels:
            raise ValueError(f"wheel_defect.wheel must be in [0, {vehicle.n_wheels - 1}], got {d.wheel}")
    irregularity, profile_right = _rail_profiles(irregularity, sized, vehicle)
    if irregularity is None:
        irregularity = RailProfile(0.0, max(total, 1.0), np.zeros(2))
    elif not isinstance(irregularity, RailProfile):
        raise ValueError("irregularity must be a RailProfile or None")
    else:
        lo, hi = x_start.min(), min(x_start.max() + travel, total)
        grid = irregularity.x
        if lo < grid[0] - 1e-9 or hi > grid[-1] + 1e-9:
            raise ValueError(
                f"irregularity must cover the wheel path [{lo:.3f}, {hi:.3f}] m, "
                f"covers [{grid[0]:.3f}, {grid[-1]:.3f}] m"
            )

    # --- time step -----------------------------------------------------------------------------
    if dt is None:
        dt = default_time_step(model, vehicle, speed, hertz_constant,
                               _contact.static_stiffness(contact, param[:, 0], hertz_constant,
                                                         loads))
    dt = _check_positive("dt", dt, "s")
    n_steps = max(1, int(np.ceil(t_end / dt - 1e-9)))
    probes = np.asarray(probes, float).reshape(-1)
    if probes.size and (probes.min() < 0 or probes.max() > total):
        raise ValueError(f"probes must lie on the track [0, {total:.3f}] m")
    return RunSetup(
        track=sized, model=model, vehicle=vehicle, contact=contact, law=law,
        integrator=integrator, alpha=alpha, speed=speed, dt=float(dt), n_steps=n_steps,
        x_start=x_start, window=run_window, profile=irregularity, defects=defects,
        hertz_constant=float(hertz_constant), law_param=param, record_every=int(record_every),
        probes=probes, wheel_extras=extras, cache_columns=cache_columns,
        lowpass_cutoff=_check_positive("lowpass_cutoff", lowpass_cutoff, "Hz"),
        profile_right=(profile_right or irregularity) if sized.rails == 2 else None,
        moving_window=_moving_window(moving_window, sized, speed),
    )


def with_wheel_load(setup: RunSetup, load) -> RunSetup:
    """``setup`` with a vertical force on each wheel at every step: ``load`` (n_steps + 1,
    n_wheels) [N], in the sense of gravity (positive loads the wheel onto its rail), row k at
    step k; it acts on the wheel's DOF beside the vehicle's weight and, as every force of the
    step, at t_n + (1 + alpha) dt with HHT. The static start does not take it (row 0 acts from
    the first step on). None: no load. Checked: shape and finite values (ValueError)."""
    if load is None:
        return dataclasses.replace(setup, wheel_load=None)
    load = np.asarray(load, dtype=float)
    shape = (setup.n_steps + 1, setup.vehicle.n_wheels)
    if load.shape != shape:
        raise ValueError(f"wheel_load must be (n_steps + 1, n_wheels) = {shape}, got {load.shape}")
    if not np.all(np.isfinite(load)):
        raise ValueError("wheel_load must be finite")
    if setup.vehicle.is_moving_force:
        raise ValueError("wheel_load needs a vehicle with wheel DOFs (a moving force has none)")
    return dataclasses.replace(setup, wheel_load=np.ascontiguousarray(load))


def _moving_window(value, track: Track, speed: float) -> float | None:
    """The moving window's tolerance (None: off), checked against the run
    (:mod:`railsweep.kernels.window`)."""
    from .window_option import check_periodic, window_tolerance
    tolerance = window_tolerance(value)
    if tolerance is not None:
        if speed <= 0:
            raise ValueError("moving_window needs a moving train (speed > 0)")
        check_periodic(track)
    return tolerance


def _rail_profiles(irregularity, track: Track, vehicle: Vehicle):
    """(left or only profile, right profile or None) of a run, with the rail checks.

    One rail: a RailProfile or None. Two rails: None, one RailProfile (the same on both rails)
    or a pair (left, right) of RailProfiles on one grid (for instance
    :func:`railsweep.kernels.irregularity.sample_two_rails`)."""
    if vehicle.n_rails > track.rails:
        raise ValueError(f"vehicle {vehicle.name!r} runs on two rails but track {track.name!r} has "
                         f"rails = 1 (give the track rails=2)")
    if track.rails == 1:
        if isinstance(irregularity, (tuple, list)):
            raise ValueError("irregularity: a one-rail track takes one RailProfile, got a pair")
        return irregularity, None
    if vehicle.n_rails == 1 and not vehicle.is_moving_force:
        raise ValueError(f"vehicle {vehicle.name!r} is a one-rail-side model: on a two-rail track "
                         f"use a vehicle with roll (full_car_hs_3d, freight_wagon) or moving forces")
    if irregularity is None or isinstance(irregularity, RailProfile):
        return irregularity, irregularity
    if not isinstance(irregularity, (tuple, list)) or len(irregularity) != 2 or \
            not all(isinstance(p, RailProfile) for p in irregularity):
        raise ValueError("irregularity on two rails must be a RailProfile, a (left, right) pair of "
                         "RailProfiles or None")
    left, right = irregularity
    if left.values.size != right.values.size or left.x0 != right.x0 or left.dx != right.dx:
        raise ValueError("irregularity: the left and right RailProfiles must share one grid "
                         "(x0, dx, number of points)")
    return left, right


def evaluation_window(vehicle: Vehicle, evaluation_length: float = DEFAULT_GEOMETRY.evaluation_length,
                      run_in: float = DEFAULT_GEOMETRY.run_in,
                      boundary: float = DEFAULT_GEOMETRY.boundary) -> tuple[float, float]:
    """(start, end) [m] of the evaluation window on a track sized by :func:`prepare`
    (:meth:`RunGeometry.window`)."""
    return RunGeometry(evaluation_length, run_in, boundary).window(vehicle.length)


def run_length(vehicle: Vehicle, evaluation_length: float = DEFAULT_GEOMETRY.evaluation_length,
               run_in: float = DEFAULT_GEOMETRY.run_in,
               boundary: float = DEFAULT_GEOMETRY.boundary) -> float:
    """Rail length [m] that :func:`prepare` gives an unsized track for these run settings:
    boundary + vehicle + run-in + evaluation window + vehicle + boundary
    (:meth:`RunGeometry.track_length`)."""
    return RunGeometry(evaluation_length, run_in, boundary).track_length(vehicle.length)


def default_time_step(model: TrackModel, vehicle: Vehicle, speed: float, hertz_constant: float,
                      contact_stiffness=None) -> float:
    """The rule of the module docstring [s]; ``contact_stiffness`` [N/m]: each wheel's contact
    stiffness at its static load (default: the tangent of Hertz,
    :func:`railsweep.kernels.contact.static_stiffness`)."""
    track = model.track
    rail_mass = track.rail.mass_per_length * track.sleeper_spacing
    if track.foundation == "discrete":
        f_track = np.sqrt(track.layer("pad_stiffness").max() / rail_mass) / (2 * np.pi)
    else:
        f_track = np.sqrt(max(float(np.max(track.winkler_stiffness)), 1.0)
                          / track.rail.mass_per_length) / (2 * np.pi)
    f_max = f_track
    if not vehicle.is_moving_force:
        if contact_stiffness is None:
            contact_stiffness = _contact.linearised_stiffness(hertz_constant, vehicle.wheel_loads)
        k_h = np.max(contact_stiffness)
        m_u = max(vehicle.unsprung_mass.min(), 1.0)
        f_max = max(f_max, np.sqrt(k_h * (1 / m_u + 1 / rail_mass)) / (2 * np.pi))
    dt = 1.0 / (20.0 * f_max)
    if speed > 0:
        dt = min(dt, model.element_length / (4.0 * speed))
    return float(dt)


# --- static equilibrium ------------------------------------------------------------------------

def contact_vectors(setup: RunSetup, t: float) -> sp.csr_matrix:
    """U = [c_1 ... c_k] (n_track + n_vehicle, k): +1 at the wheel DOF, -N(xi) on the rail."""
    import scipy.sparse as sp
    model, vehicle = setup.model, setup.vehicle
    n_t, n_v = model.n_dof, vehicle.n_dof
    rows, cols, vals = [], [], []
    for i, x in enumerate(setup.x_start + setup.speed * t):
        if on_track(model, x):
            dofs, weights = model.point_vector(x, int(vehicle.wheel_rails[i]))
            rows += list(dofs); cols += [i] * dofs.size; vals += list(-weights)
        if vehicle.wheel_dofs[i] >= 0:
            rows.append(n_t + vehicle.wheel_dofs[i]); cols.append(i); vals.append(1.0)
    return sp.csr_matrix((vals, (rows, cols)), shape=(n_t + n_v, vehicle.n_wheels))


def field_inertia_vectors(setup: RunSetup, step: int) -> sp.csr_matrix:
    """W (n_track + n_vehicle, k): the inertia and foundation damping of the clamped-element
    field moving with each wheel, per unit contact force at t1 = step dt, as the nodal equations
    carry them: W_i = (m_i(t1 + dt) - 2 m_i(t1) + m_i(t1 - dt)) / dt^2
    + (d_i(t1 + dt) - d_i(t1 - dt)) / (2 dt) on the rail DOFs of the element under wheel i at
    each of the three times, m_i the kinetic coupling of wheel i's field with its element
    (:func:`railsweep.kernels.elements.element_inertia_coupling`), d_i the foundation damping
    times :func:`railsweep.kernels.elements.element_damping_coupling`. The step equation is
    K0 u1 + ((1 + alpha) U + W) p1 = F^ (the reference solver's form of
    :func:`railsweep.kernels.integrate.contact_force_weights` with average acceleration; with
    HHT see :func:`field_couplings`)."""
    dt = setup.dt
    (m2, d2), (m1, _), (m0, d0) = (field_couplings(setup, level * dt)
                                   for level in (step + 1, step, step - 1))
    return ((m2 - 2.0 * m1 + m0) / (dt * dt) + (d2 - d0) / (2.0 * dt)).tocsr()


def field_couplings(setup: RunSetup, t: float):
    """(m, d), each (n_track + n_vehicle, k) sparse: the kinetic coupling m_i of the
    clamped-element field moving with wheel i with the rail DOFs of the element under it at
    time t (:func:`railsweep.kernels.elements.element_inertia_coupling`), and its damping
    coupling d_i (the foundation damping times
    :func:`railsweep.kernels.elements.element_damping_coupling`). The nodal equations carry
    d^2/dt^2 (m p) + d/dt (d p), with HHT taken with the integrator's own discrete derivatives
    (:func:`railsweep.kernels.integrate.field_advance_and_load`)."""
    import scipy.sparse as sp
    model, vehicle, track = setup.model, setup.vehicle, setup.track
    inertia = rail_inertia(track)
    h = float(model.element_length)
    damping = model.element_winkler_damping          # c [N s/m^2] per element
    rows, cols, masses, dampings = [], [], [], []
    coupling = np.zeros(4)
    damping_coupling = np.zeros(4)
    ei, shear = float(track.rail.bending_stiffness), float(track.shear_flexibility)
    if inertia["mass_per_length"] > 0.0 or inertia["rotary_mass"] > 0.0 or np.any(damping > 0.0):
        for i, x in enumerate(setup.x_start + setup.speed * t):
            if not on_track(model, x):
                continue
            element = min(max(int(x / h), 0), model.n_elements - 1)
            xi = x / h - element
            table = model.element_table(element)
            _track_element_inertia_coupling(
                xi, h, float(model.phi), inertia["mass_per_length"], inertia["rotary_mass"],
                ei, shear, table, coupling)
            damping_coupling[:] = 0.0
            if damping[element] > 0.0:
                _track_element_damping_coupling(xi, h, float(model.phi), ei, shear, table,
                                                damping_coupling)
                damping_coupling *= damping[element]
            for dof, value, damped in zip(model.element_dofs(element, int(vehicle.wheel_rails[i])),
                                          coupling, damping_coupling):
                if dof >= 0:
                    rows.append(dof); cols.append(i); masses.append(value); dampings.append(damped)
    shape = (model.n_dof + vehicle.n_dof, vehicle.n_wheels)
    return (sp.csr_matrix((masses, (rows, cols)), shape=shape),
            sp.csr_matrix((dampings, (rows, cols)), shape=shape))


def on_track(model: TrackModel, x: float) -> bool:
    """Whether position x [m] lies on the modelled rail (a moving force may leave it)."""
    h = model.element_length
    return -1e-9 * h <= x <= (model.n_elements + 1e-9) * h


def contact_flexibility(setup: RunSetup, t: float) -> np.ndarray:
    """G (k x k) [m/N]: rail deflection under wheel i per unit force of wheel j beyond the
    nodal interpolation (the clamped element's own flexibility; nonzero only for wheels in the
    same element). The compression is delta = U^T u - G p - r."""
    model = setup.model
    x = setup.x_start + setup.speed * t
    element, xi = model.element_at(x)
    k = x.size
    flexibility = np.zeros((k, k))
    inside = [on_track(model, xx) for xx in x]
    rail = setup.vehicle.wheel_rails
    for i in range(k):
        for j in range(k):
            if element[i] == element[j] and rail[i] == rail[j] and inside[i] and inside[j]:
                flexibility[i, j] = model.element_response(float(xi[i]), float(xi[j]),
                                                           int(element[i]))[0]
    return flexibility


def law_force(setup: RunSetup, wheels, delta: np.ndarray, rolled: float = 0.0):
    """Contact forces and tangents of every wheel at compressions delta (Python side)."""
    p = np.empty(delta.size)
    dp = np.empty(delta.size)
    for i, d in enumerate(delta):
        p[i], dp[i] = _contact.contact_law(setup.law, float(d), wheels.param[i], rolled, wheels, i)
    return p, dp


def full_matrices(setup: RunSetup):
    import scipy.sparse as sp
    m, v = setup.model, setup.vehicle
    stiffness = sp.block_diag([m.stiffness, sp.csr_matrix(v.stiffness)], format="csc")
    mass = sp.block_diag([m.mass, sp.csr_matrix(v.mass)], format="csc")
    damping = sp.block_diag([m.damping, sp.csr_matrix(v.damping)], format="csc")
    gravity = np.concatenate([m.gravity_load, v.gravity_load])
    return stiffness, mass, damping, gravity


def static_equilibrium(setup: RunSetup, tolerance: float = 1e-13, max_iter: int = 100):
    """Displacements u (track then vehicle) and contact forces p of the static state at t = 0.

    Solves K u + U p(delta) = F_gravity with delta = U^T u - G p - r (G: the rail's own
    flexibility under the wheels, :func:`contact_flexibility`) by Newton on (u, delta) with the
    full sparse Jacobian, started from the rigid-rail load distribution; rigid contact solves the
    KKT system [[K, U], [U^T, -G]] (u, p) = (F, r) with every wheel in contact; a moving force
    loads the track directly.

    Convergence is scale-aware: the force residual must fall below ``tolerance`` times the
    largest load plus the round-off of the product K u (64 eps max_i sum_j |K_ij u_j|), and the
    compression residual below ``tolerance`` times the largest compression plus the same
    relative round-off; a stiff rail (Euler-Bernoulli, fine mesh) has K u terms many orders
    above the loads, so an absolute bound alone would be unreachable.
    """
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla
    from scipy.optimize import brentq
    stiffness, _, _, gravity = full_matrices(setup)
    u_mat = contact_vectors(setup, 0.0)
    flexibility = contact_flexibility(setup, 0.0)
    r = setup.irregularity_at(0.0)
    loads = setup.vehicle.wheel_loads
    n_t = setup.model.n_dof
    n = stiffness.shape[0]
    wheels = setup.wheel_arrays()
    solver = LAWS_BY_NAME[setup.contact].solver
    if solver == "prescribed":
        u = np.zeros(n)
        u[:n_t] = spla.spsolve(setup.model.stiffness.tocsc(), gravity[:n_t] - u_mat[:n_t] @ loads)
        return u, loads.copy()
    if solver == "complementarity":
        kkt = sp.bmat([[stiffness, u_mat], [u_mat.T, sp.csr_matrix(-flexibility)]], format="csc")
        sol = spla.spsolve(kkt, np.concatenate([gravity, r]))
        return sol[:n], sol[n:]
    # initial guess: track under the nominal loads, wheels compressed by law^-1(P0)
    u = np.zeros(n)
    u[:n_t] = spla.spsolve(setup.model.stiffness.tocsc(), gravity[:n_t] - u_mat[:n_t] @ loads)
    rail = -(u_mat[:n_t].T @ u[:n_t]) + flexibility @ loads
    compression = np.array([
        brentq(lambda d, i=i: law_force_one(setup, wheels, i, d) - loads[i], 1e-12, 0.05)
        for i in range(loads.size)
    ])
    v = setup.vehicle
    if v.n_dof:
        u_wheel = rail + r + compression
        others = np.setdiff1d(np.arange(v.n_dof), v.wheel_dofs)
        u_v = np.zeros(v.n_dof)
        u_v[v.wheel_dofs] = u_wheel
        if others.size:
            rhs = v.gravity_load[others] - v.stiffness[np.ix_(others, v.wheel_dofs)] @ u_wheel
            u_v[others] = np.linalg.solve(v.stiffness[np.ix_(others, others)], rhs)
        u[n_t:] = u_v
    delta = compression.copy()
    abs_k = abs(stiffness)
    eps = np.finfo(float).eps
    force_scale = np.abs(gravity).max()
    flex_sparse = sp.csr_matrix(flexibility)
    identity = sp.identity(loads.size, format="csr")

    def residuals(u, delta):
        p, dp = law_force(setup, wheels, delta)
        force = stiffness @ u + u_mat @ p - gravity
        gap = u_mat.T @ u - flexibility @ p - r - delta
        return p, dp, force, gap

    def sizes(force, gap, u):
        roundoff = 64 * eps * (abs_k @ np.abs(u)).max()
        delta_scale = max(np.abs(delta).max(), 1e-12)
        return (np.abs(force).max() / (tolerance * force_scale + roundoff),
                np.abs(gap).max() / ((tolerance + 64 * eps) * delta_scale
                                     + roundoff / max(stiffness.diagonal().max(), 1.0)))

    p, dp, force, gap = residuals(u, delta)
    for _ in range(max_iter):
        f_size, g_size = sizes(force, gap, u)
        if f_size <= 1.0 and g_size <= 1.0:
            return u, p
        jac = sp.bmat([[stiffness, u_mat @ sp.diags(dp)],
                       [u_mat.T, -(flex_sparse @ sp.diags(dp) + identity)]], format="csc")
        step = spla.spsolve(jac, -np.concatenate([force, gap]))
        merit = max(f_size, g_size)
        lam = 1.0
        for _ls in range(30):
            u_trial = u + lam * step[:n]
            d_trial = delta + lam * step[n:]
            trial = residuals(u_trial, d_trial)
            if max(sizes(trial[2], trial[3], u_trial)) < merit:
                break
            lam *= 0.5
        u, delta = u_trial, d_trial
        p, dp, force, gap = trial
    raise StaticEquilibriumError("static equilibrium: Newton iteration did not converge")


def law_force_one(setup, wheels, i, delta):
    return _contact.contact_law(setup.law, float(delta), wheels.param[i], 0.0, wheels, i)[0]


# --- results -------------------------------------------------------------------------------------

@dataclass
class SimulationResult:
    """Histories and summaries of one run; ``to_xarray()`` gives the results-contract Dataset.

    ``record`` holds the :data:`~railsweep.kernels.variables.STEP_CHANNELS` at every time step
    (rows 0 .. n_steps, at ``step_time``) and the
    :data:`~railsweep.kernels.variables.SAMPLED_CHANNELS` every ``record_every`` steps (at
    ``time``); the summaries are reduced from every step, the histories returned by
    ``to_xarray()`` are taken every ``record_every`` steps."""

    setup: RunSetup
    status: int
    time: np.ndarray
    record: _integrate.Recorder
    static_rail: np.ndarray
    solver: str
    window_plan: object = None      # railsweep.kernels.window.WindowPlan of a windowed run
    lateral: object = None          # lateral_run.LateralResult of simulate(..., lateral=...)

    @property
    def ok(self) -> bool:
        return self.status == _integrate.OK

    @property
    def reason(self) -> str:
        return _integrate.STATUS_REASONS.get(self.status, f"status {self.status}")

    @property
    def step_time(self) -> np.ndarray:
        """[s] the times of the record's every-step rows: step number x dt."""
        return np.arange(self.record.contact_force.shape[0]) * self.setup.dt

    def summaries(self) -> dict:
        """Every summary of :data:`~railsweep.kernels.variables.RUN_VARIABLES` (those with a
        :class:`~railsweep.kernels.variables.Reduction`), reduced as declared there from every
        time step (NaN when the run failed; the per-rail ones on two rails only)."""
        return dict(self._derived()["summaries"])

    def wheel_in_window(self) -> np.ndarray:
        """(step, wheel) mask of the record's every-step rows (``record.contact_force`` ...,
        at ``step_time``) at which each wheel is inside the window."""
        x = self.setup.x_start[None, :] + self.setup.speed * self.step_time[:, None]
        return (x >= self.setup.window[0]) & (x <= self.setup.window[1])

    def _history(self, name: str, step: bool) -> np.ndarray:
        """The history ``name`` of RUN_VARIABLES from its records (its ``derive`` applied to
        the whole history): at every step (``step``; every-step records only) or at the
        recorded rows of ``time``."""
        variable = RUN_VARIABLES[name]
        every = 1 if step else self.setup.record_every
        rows = self.record.contact_force.shape[0] if step else self.time.size
        records = []
        for field_name in variable.record:
            values = getattr(self.record, field_name)
            if field_name in STEP_CHANNELS:
                values = values if variable.derive == "lowpass" else values[::every][:rows]
            elif step:
                raise ValueError(f"{name} is recorded every record_every steps only")
            else:
                values = values[:rows]
            records.append(values)
        if not variable.derive:
            return records[0]
        values = _DERIVE[variable.derive](self, *records)
        return values[::every][:rows] if variable.derive == "lowpass" else values

    def _reduce(self, reduction: Reduction, histories: dict, inside: np.ndarray) -> np.ndarray:
        """One summary as its Reduction declares it."""
        rec, loads = self.record, self.setup.vehicle.wheel_loads
        if reduction.window in (WINDOW_SUPPORTS, WINDOW_SEATS_PER_RAIL):
            values = np.asarray(getattr(rec, reduction.of), float)
            if reduction.window == WINDOW_SEATS_PER_RAIL:   # entries are (support, rail)
                values = values.reshape(-1, 2)
                return values.max(axis=0) if (self.ok and values.size) else np.full(2, np.nan)
            return float(values.max()) if (self.ok and values.size) else np.nan
        if reduction.running:     # a running extreme of every wheel in the window
            values = getattr(rec, reduction.of)
            seen = rec.time_in_window > 0
            if values.dtype.kind in "iu":    # a count: 0 for a wheel never in the window
                return np.where(seen, values, 0).astype(np.int64)
            if not self.ok:
                return np.full(loads.size, np.nan)
            if reduction.relative == "static_wheel_load":
                return np.where(seen, values / loads, np.nan)
            values = np.where(seen, values, np.nan)
            return 1.0 - values / loads if reduction.relative == "unloading" else values
        values = histories[reduction.of]
        if reduction.statistic == "max_abs":
            values = np.abs(values)
        mask = inside if reduction.window == WHEEL_IN_WINDOW else inside.any(axis=1)
        extreme = np.nanmin if reduction.statistic == "min" else np.nanmax
        out = np.full(values.shape[1], np.nan)
        if self.ok:
            for j in range(values.shape[1]):
                m = mask[:, j] if mask.ndim == 2 else mask
                if m.any() and np.any(np.isfinite(values[m, j])):
                    out[j] = extreme(values[m, j])
        if reduction.relative == "static_wheel_load":
            out = out / loads
        elif reduction.relative == "unloading":
            out = 1.0 - out / loads
        return out

    def _derived(self) -> dict:
        """The summaries (reduced from every step) and the contact-force spectrum (cached).

        Spectrum: Welch estimate (Hann, 1 Hz segments or the whole stretch if shorter) of each
        wheel's contact force over its stretch in the window, from every step."""
        if getattr(self, "_derived_cache", None) is not None:
            return self._derived_cache
        setup = self.setup
        inside = self.wheel_in_window()
        reductions = {name: RUN_VARIABLES[name].reduce for name in SUMMARY_VARIABLES
                      if setup.n_rails == 2 or name not in RAIL_SUMMARY_VARIABLES}
        histories = {r.of: self._history(r.of, step=True) for r in reductions.values()
                     if not r.running and r.window in (WHEEL_IN_WINDOW, ANY_WHEEL_IN_WINDOW)}
        summaries = {name: self._reduce(r, histories, inside) for name, r in reductions.items()}
        del histories
        fs = 1.0 / setup.dt
        force = self.record.contact_force
        counts = inside.sum(axis=0)
        n_seg = int(counts[counts > 0].min()) if np.any(counts > 0) else 0
        frequency, spectrum = np.zeros(0), np.zeros((0, force.shape[1]))
        if n_seg >= 8:
            nperseg = min(n_seg, max(8, int(round(fs))))
            columns = []
            for w in range(force.shape[1]):
                rows = np.flatnonzero(inside[:, w])[:n_seg]
                if rows.size < n_seg:
                    columns.append(None)
                    continue
                frequency, values = welch(force[rows, w], fs, nperseg)
                columns.append(values)
            spectrum = np.array([v if v is not None else np.full(frequency.size, np.nan)
                                 for v in columns]).T
        self._derived_cache = {"frequency": frequency, "spectrum": spectrum,
                               "summaries": summaries}
        return self._derived_cache

    def to_xarray(self) -> xr.Dataset:
        import xarray as xr
        setup = self.setup
        n_rows = self.time.size
        wheel = np.arange(setup.vehicle.n_wheels)
        sup = setup.window_supports if setup.model.support_x.size else np.zeros(0, int)
        summaries = self.summaries()
        derived = self._derived()
        values = {}
        for name, variable in RUN_VARIABLES.items():
            if variable.record:
                values[name] = self._history(name, step=False)
            elif name in summaries:
                values[name] = summaries[name]
        values["static_rail_displacement"] = self.static_rail
        values["static_wheel_load"] = setup.vehicle.wheel_loads
        values["contact_force_psd"] = derived["spectrum"]
        context = {"cutoff": f"{setup.lowpass_cutoff:g} Hz"}
        data = {name: (RUN_VARIABLES[name].dims, values[name],
                       RUN_VARIABLES[name].attrs(**context))
                for name in RUN_VARIABLES if name in values}
        data["contact_force_lowpass"][2]["cutoff_frequency"] = setup.lowpass_cutoff
        coordinate_values = {
            "time": self.time,
            "wheel": wheel,
            "wheel_offset": setup.vehicle.wheel_offsets,
            "support": sup,
            "support_x": setup.model.support_x[sup] if sup.size else np.zeros(0),
            "probe": np.arange(setup.probes.size),
            "probe_x": setup.probes,
            "node_x": setup.model.node_x,
            "suspension": list(setup.vehicle.suspension_names),
            "body_point": list(setup.vehicle.acceleration_names),
            "frequency": derived["frequency"],
        }
        coords = {name: (RUN_COORDINATES[name].dims[0], value, RUN_COORDINATES[name].attrs())
                  for name, value in coordinate_values.items()}
        if setup.n_rails == 2:
            # two rails: the rail-seat histories and the static rail get a rail (left, right) dim
            for name in ("pad_force", "sleeper_acceleration"):
                dims, value, attrs = data[name]
                data[name] = (dims + ("rail",), value.reshape(n_rows, -1, 2), attrs)
            dims, value, attrs = data["static_rail_displacement"]
            data["static_rail_displacement"] = (dims + ("rail",), value, attrs)
            # probes: every probe on both rails (recorded left ones first)
            for name in ("probe_displacement", "probe_bending_moment", "probe_foot_stress"):
                dims, value, attrs = data[name]
                data[name] = (dims + ("rail",),
                              value.reshape(n_rows, 2, -1).transpose(0, 2, 1), attrs)
            coords["wheel_rail"] = ("wheel", [RAIL_NAMES[r] for r in setup.vehicle.wheel_rails],
                                    RUN_COORDINATES["wheel_rail"].attrs())
            coords["rail"] = ("rail", list(RAIL_NAMES), RUN_COORDINATES["rail"].attrs())
        return xr.Dataset(
            data, coords=coords,
            attrs={
                "status": self.reason, "solver": self.solver, "track": setup.track.name,
                "vehicle": setup.vehicle.name, "contact": setup.contact,
                "integrator": setup.integrator, "hht_alpha": setup.alpha, "dt": setup.dt,
                "speed": setup.speed, "window_start": setup.window[0],
                "window_end": setup.window[1], "hertz_constant": setup.hertz_constant,
                "lowpass_cutoff": setup.lowpass_cutoff,
                "point_load_compliance": "exact: nodal interpolation + clamped-element "
                                         "flexibility under each wheel",
                **({"rigid_contact_note": rigid_contact_note(setup.track)}
                   if setup.contact == "rigid" else {}),
                **({"moving_window": self.window_plan.describe()} if self.window_plan else {}),
                **({"wheel_load": "a prescribed vertical force on each wheel at every step "
                                  "(with_wheel_load; two-way lateral coupling: the roll load "
                                  "transfer of the lateral run)"}
                   if setup.wheel_load is not None else {}),
            },
        )


def _lowpass(result, force):
    """4th-order Butterworth low pass applied forward and backward (zero phase) at
    ``lowpass_cutoff`` [Hz] (default 100 Hz: the P2-type force) to the every-step contact
    force (the whole history, before any reduction or decimation):
    :func:`railsweep.kernels.filters.butterworth_lowpass`."""
    return butterworth_lowpass(force, result.setup.dt, result.setup.lowpass_cutoff)


def _foot_stress(result, moment):
    """Rail-foot bending stress [Pa] = moment / foot section modulus (NaN without one)."""
    modulus = result.setup.track.rail.foot_section_modulus
    return moment / modulus if modulus else np.full(moment.shape, np.nan)


def _suspension(result, displacement, velocity):
    """Suspension spring + damper forces [N] (:meth:`Vehicle.suspension_forces`)."""
    return result.setup.vehicle.suspension_forces(displacement, velocity)


def _body(result, acceleration):
    """Car body / bogie point accelerations [m/s^2]: acceleration_map @ a."""
    return acceleration @ result.setup.vehicle.acceleration_map.T


# Variable.derive -> how (railsweep.kernels.variables.DERIVATIONS)
_DERIVE = {"lowpass": _lowpass, "foot_stress": _foot_stress, "suspension": _suspension,
           "body": _body}
assert set(_DERIVE) == set(DERIVATIONS)


RIGID_CONTACT_NOTE = (
    "rigid contact matches the reference solver to ~1e-9 only while every wheel stays in "
    "contact; after a loss of contact the re-contact impact is resolved by the time step "
    "(peaks grow as dt falls) and repeated losses are chaotic: use Hertz contact for impacts"
)

RIGID_TIMOSHENKO_NOTE = (
    "on a Timoshenko rail on discrete supports each pad's point force puts a slope jump in the "
    "rail over its support, which a rigid wheel meets as a velocity jump: on a coarse mesh the "
    "peaks grow as dt falls below the default (DAF 1.041 / 1.077 / 1.106 at dt, dt/2, dt/4 at "
    "4 elements per bay, smooth track, 360 km/h), while 32-64 per bay give 1.032 at every dt: "
    "refine the mesh with dt"
)


def warn_rigid_reimpacts(result, stacklevel: int = 3) -> None:
    """A RuntimeWarning when an ok rigid-contact run lost contact more than once on a wheel
    (its re-contact impacts depend on dt and are chaotic: RIGID_CONTACT_NOTE)."""
    if result.setup.contact == "rigid" and result.ok and np.any(result.record.loss_episodes > 1):
        warnings.warn(
            f"rigid contact lost contact {int(result.record.loss_episodes.max())} times on one "
            f"wheel: the re-contact impacts depend on dt and are chaotic ({RIGID_CONTACT_NOTE})",
            RuntimeWarning, stacklevel=stacklevel)


def rigid_contact_note(track) -> str:
    """What a rigid-contact run's results can be trusted for on this track (the run's attrs)."""
    if track.beam == "timoshenko" and track.foundation == "discrete":
        return f"{RIGID_CONTACT_NOTE}; {RIGID_TIMOSHENKO_NOTE}"
    return RIGID_CONTACT_NOTE


class StaticEquilibriumError(RuntimeError):
    """The static equilibrium of vehicle and track under gravity was not found."""


def initial_state(setup: RunSetup):
    u, p = static_equilibrium(setup)
    n_t = setup.model.n_dof
    return u[:n_t].copy(), u[n_t:].copy(), p


@dataclass(frozen=True)
class RunStart:
    """The static state a run marches from: track and vehicle displacements u_t, u_v [m, rad],
    contact forces p [N], the compression delta [m] consistent with them (the Newton start of
    the first step) and the static rail displacement of the full track [m] at the nodes."""

    u_t: np.ndarray
    u_v: np.ndarray
    p: np.ndarray
    delta: np.ndarray
    static_rail: np.ndarray


def start_run(setup: RunSetup, window=None, offset_bays: int = 0) -> RunStart | None:
    """The :class:`RunStart` of a prepared run, the one start-up of every driver (the kernel's
    one run and batch, on the full track or the moving window, and the reference solver);
    None when the static equilibrium is not found (the driver then returns
    ``failed_result(setup, STATIC_FAILED, solver)``).

    window: the run's :class:`railsweep.kernels.window.WindowModel`, placed ``offset_bays``
    bays along the track: the state is the window's, and the static rail is the full track's
    own-weight state plus the train's part from the window."""
    start = setup if window is None else window.run_setup(setup, offset_bays * window.plan.bay)
    try:
        u_t, u_v, p = initial_state(start)
    except (StaticEquilibriumError, ValueError, np.linalg.LinAlgError):
        return None
    delta = (contact_vectors(start, 0.0).T @ np.concatenate([u_t, u_v])
             - contact_flexibility(start, 0.0) @ p - start.irregularity_at(0.0))
    if window is None:
        static = u_t
    else:
        static = window.gravity_full.copy()
        to_full = window.to_full(offset_bays)
        ok = to_full >= 0
        static[to_full[ok]] += u_t[ok] - window.gravity_window[ok]
    return RunStart(u_t, u_v, p, delta, setup.model.rail_displacement(static))


def failed_result(setup: RunSetup, status: int, solver: str) -> SimulationResult:
    """A result with no history (one zero row) for a run that could not start."""
    record = dataclasses.replace(setup, n_steps=0).new_recorder()
    static_shape = (setup.model.node_x.size,) + ((2,) if setup.n_rails == 2 else ())
    return SimulationResult(setup, int(status), np.zeros(1), record,
                            np.full(static_shape, np.nan), solver)


def track_step_factor(setup: RunSetup) -> tuple[np.ndarray, int]:
    """(banded Cholesky factor, half bandwidth) of the constant track step matrix
    K0 = c0 M + (1 + alpha) c3 C + (1 + alpha) K, c0 = 1 / (beta dt^2), c3 = gamma / (beta dt),
    in the layout of ``banded.band_factor`` (reciprocal pivots on the diagonal)."""
    model = setup.model
    beta, gamma = setup.beta_gamma
    c0, c3 = 1.0 / (beta * setup.dt**2), gamma / (beta * setup.dt)
    one_a = 1.0 + setup.alpha
    k_hat = (c0 * model.mass + one_a * c3 * model.damping + one_a * model.stiffness).tocsr()
    bandwidth = max(half_bandwidth(k_hat), 1)
    factor, ok = band_factor(lower_band(k_hat, bandwidth))
    if not ok:
        raise RuntimeError("the track step matrix is not positive definite")
    return factor, bandwidth


def rail_inertia(track: Track) -> dict:
    """rho A [kg/m] and rho I [kg m] (0 without rotary inertia) of the rail: the mass of the
    clamped-element field under the wheels (``TrackArrays.mass_per_length``, ``rotary_mass``)."""
    rail = track.rail
    return {"mass_per_length": float(rail.mass_per_length),
            "rotary_mass": float(rail.rotary_inertia_per_length if track.has_rotary_inertia
                                 else 0.0)}


def kernel_arrays(setup: RunSetup):
    """(TrackArrays, VehicleArrays) of a prepared run for the SMW kernels: the banded
    factor of the step matrix K0, the banded / sparse track matrices and the vehicle's
    dense step-matrix inverse (shared by every run with the same K0)."""
    model, vehicle = setup.model, setup.vehicle
    beta, gamma = setup.beta_gamma
    c0, c3 = 1.0 / (beta * setup.dt**2), gamma / (beta * setup.dt)
    one_a = 1.0 + setup.alpha
    factor, bandwidth = track_step_factor(setup)
    mass_band = lower_band(model.mass, bandwidth)
    track_arrays = _integrate.TrackArrays(
        factor=factor,
        mass=mass_band,
        mass_diagonals=np.ascontiguousarray(mass_band.T),
        stiffness=lower_band(model.stiffness, bandwidth),
        **_lower_entries(model.damping),
        gravity=model.gravity_load.copy(),
        node_w_dof=model.node_w_dof.astype(np.int64),
        node_theta_dof=model.node_theta_dof.astype(np.int64),
        dof_x=dof_positions(model),
        h=float(model.element_length),
        phi=float(model.phi),
        bending_stiffness=float(setup.track.rail.bending_stiffness),
        shear_flexibility=float(setup.track.shear_flexibility),
        winkler_tables=model.winkler_tables,
        winkler_element_table=model.winkler_element_table,
        **rail_inertia(setup.track),
        foundation_damping=model.element_winkler_damping.copy(),
        n_rails=int(model.n_rails),
    )
    n_v = vehicle.n_dof
    if n_v:
        k_hat_v = c0 * vehicle.mass + one_a * c3 * vehicle.damping + one_a * vehicle.stiffness
        inverse = np.linalg.inv(k_hat_v)
    else:
        inverse = np.zeros((1, 1))
    vehicle_arrays = _integrate.VehicleArrays(
        inverse=np.ascontiguousarray(inverse),
        mass=np.ascontiguousarray(vehicle.mass), stiffness=np.ascontiguousarray(vehicle.stiffness),
        damping=np.ascontiguousarray(vehicle.damping), gravity=vehicle.gravity_load.copy(),
    )
    return track_arrays, vehicle_arrays


def _lower_entries(matrix) -> dict:
    """Lower-triangle nonzeros (rows, cols, values) of a symmetric sparse matrix."""
    import scipy.sparse as sp
    coo = sp.tril(matrix).tocoo()
    keep = coo.data != 0.0
    return {"damping_rows": coo.row[keep].astype(np.int64),
            "damping_cols": coo.col[keep].astype(np.int64),
            "damping_values": coo.data[keep].astype(float)}


def pool_slots(setup: RunSetup) -> int:
    """Columns kept: the rail DOFs spanned by the vehicle plus margin, within the memory budget;
    at least the ``integrate.COLUMNS_PER_WHEEL`` per wheel one step may load, plus one."""
    columns = _integrate.COLUMNS_PER_WHEEL * setup.vehicle.n_wheels
    if setup.cache_columns is not None:
        return max(int(setup.cache_columns), columns + 1)
    h = setup.model.element_length
    # (w, theta) of every node spanned by the vehicle, on each rail
    needed = 2 * setup.n_rails * (int(setup.vehicle.length / h) + 8) + 8 * setup.vehicle.n_wheels
    budget = int(CACHE_BUDGET_BYTES / (8 * setup.model.n_dof))
    return int(max(columns + 8, min(needed, budget)))
