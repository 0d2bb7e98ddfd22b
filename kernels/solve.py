"""``simulate``: prepare one vehicle-track run and solve it with the fast kernel or the
reference solver.

The front door above both solvers: :mod:`railsweep.kernels.simulation` prepares a run
(``prepare``, static equilibrium), :mod:`railsweep.kernels.drive` marches it with the Numba
kernel (on the whole track or a moving window) and
:mod:`railsweep.kernels.reference` solves it the slow way, each building on simulation; none
imports this module, so the kernels' import graph has no cycle.
"""

from __future__ import annotations

from .drive import march
from .irregularity import RailProfile
from .names import DEFAULT_INTEGRATOR
from .simulation import SimulationResult, prepare, warn_rigid_reimpacts
from .track import Track
from .vehicle import Vehicle

SOLVERS = ("smw", "reference")


def run_prepared(setup, solver: str = "smw") -> SimulationResult:
    """Solve a prepared run (:func:`railsweep.kernels.simulation.prepare`): the reference solver,
    the fast kernel on the moving window when ``setup.moving_window`` is set, else the fast
    kernel on the whole track."""
    if solver == "reference":
        from .reference import run_reference   # SciPy's sparse LU: loaded by this solver only
        return run_reference(setup)
    return march([setup])[0]


def simulate(track: Track, vehicle: Vehicle, speed: float, contact: str = "hertz",
             irregularity: RailProfile | None = None, integrator: str = DEFAULT_INTEGRATOR,
             dt: float | None = None, solver: str = "smw", **options) -> SimulationResult:
    """Run one vehicle over one track from static equilibrium.

    track, vehicle: presets or custom; speed [m/s] (>= 0; 0 needs ``duration`` [s]);
    contact: "hertz" (default), "linear", "rigid", "adaptive" or "spring" (a moving force uses
    "force"; the laws: :mod:`railsweep.kernels.contact`); law_parameters: the law's own
    parameter, e.g. ``{"contact_stiffness": 1.2e9}`` [N/m] for "spring";
    irregularity: a :class:`RailProfile` r(x) [m, downward] or None; integrator: "hht"
    (the default: HHT-alpha, ``alpha`` in [-1/3, 0], default -0.1, which damps the highest mode,
    see :mod:`railsweep.kernels.names`) or "newmark" (average acceleration); dt [s] or None for the
    rule in the module docstring; solver: "smw" (fast kernel) or "reference" (slow oracle).
    wheel_flats: :class:`~railsweep.kernels.contact.WheelFlat` list (with "hertz" a profile
    deviation under the spring, with "adaptive" the radial-spring patch geometry).
    Other options: see :func:`railsweep.kernels.simulation.prepare` (wheel_defects,
    hertz_constant, evaluation_length, run_in, boundary, start, travel [m] or duration [s] (a
    run ends after the leading wheel has travelled ``travel``, by default until the trailing
    wheel leaves the window, or at ``duration``; a moving force may then leave the track and the
    span vibrates freely, a vehicle's wheels must stay on it), window, record_every, probes,
    cache_columns: the number of K0^-1 columns kept, default enough for every rail DOF between
    the trailing and leading wheel within 256 MB, lowpass_cutoff [Hz]: cut-off of
    ``contact_force_lowpass``, default 100 Hz, speed_limit [m/s]: speeds above it are refused as
    a likely unit slip, default 600 km/h; None lifts it for theoretical checks such as a load
    near a beam's critical speed), moving_window: None (off, the default: the whole track every
    step), "auto" or a tolerance in [1e-12, 0.1]: solve each step on a window of the track that
    moves with the train, its length from the tolerance (:mod:`railsweep.kernels.window`;
    uniform tracks only, speed > 0).

    The contact compliance is exact for a static point load anywhere in an element: the
    compression is delta = c^T u - G p - r with G the clamped-element flexibility under the
    wheels (:func:`railsweep.kernels.simulation.contact_flexibility`), and the recorded rail
    displacement and bending moment under a wheel include it. The field that term adds under a
    moving wheel has mass: its inertia reaches the nodal equations
    (:func:`railsweep.kernels.simulation.field_inertia_vectors`), so the shear kink of a
    Timoshenko rail passes the nodes without a v/h artefact. Rigid contact: see
    ``RIGID_CONTACT_NOTE`` (a run with more than one loss of contact on a wheel warns).

    A run that fails numerically (non-finite state, contact Newton failure, ...) returns a result
    with ``ok == False``, its ``reason`` and NaN summaries instead of raising.

    lateral: a :class:`~railsweep.kernels.lateral_run.LateralOptions` or None. With it the
    lateral vehicle then runs over the lateral track under the vertical run's wheel forces
    (:func:`~railsweep.kernels.coupling.couple`). With its default one-way coupling the lateral
    motion does not feed back into the vertical run, whose results are those of a run without
    the option, and the lateral run's Q carries each wheelset's roll load transfer; with
    ``coupling="two_way"`` the transfer loads the vertical run's wheels, the two runs repeated
    until the transfer settles (two rails). Its :class:`~railsweep.kernels.lateral_run.LateralResult` is
    ``result.lateral`` (None without the option or when the vertical run failed).
    """
    if solver not in SOLVERS:
        raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
    lateral = options.pop("lateral", None)
    if lateral is not None:   # the lateral kernel and its SciPy parts: loaded by a lateral run
        from .lateral_run import LateralOptions
    if lateral is not None and not isinstance(lateral, LateralOptions):
        raise ValueError(f"lateral must be a lateral_run.LateralOptions or None, got {type(lateral).__name__}")
    setup = prepare(track, vehicle, speed, contact=contact, irregularity=irregularity,
                    integrator=integrator, dt=dt, **options)
    result = run_prepared(setup, solver)
    if lateral is not None and result.ok:
        from .coupling import couple
        result, = couple([setup], [result], [lateral],
                         lambda setups: [run_prepared(s, solver) for s in setups])
    warn_rigid_reimpacts(result)
    return result
