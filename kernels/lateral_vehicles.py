"""Lateral vehicle presets: the Manchester benchmark passenger vehicle's wheelset, bogie and car.

Parameters of vehicle 1 of the Manchester benchmarks [1] (a passenger coach on two two-axle
bogies, P8 wheels on BS110A rails) as far as the lateral subsystem needs them, SI units; per axle
box (primary) and per bogie side (secondary) as in [1]:

================================  ==============  ==========================================
parameter                         value           checked
================================  ==============  ==========================================
body mass                         32 000 kg       yes
bogie frame mass                  2 615 kg        yes
wheelset mass                     1 813 kg        yes
half wheelbase                    1.28 m          yes (wheelbase 2.56 m)
half bogie spacing                9.5 m           yes (bogie centres 19 m)
wheel rolling radius              0.46 m          as recalled, not checked
half distance of contact points   0.75 m          standard gauge, not from [1]
wheelset yaw inertia              1 120 kg m^2    as recalled, not checked
frame yaw inertia                 3 067 kg m^2    as recalled, not checked
primary longitudinal stiffness    31.391 MN/m     as recalled, not checked
primary lateral stiffness         3.884 MN/m      as recalled, not checked
primary lateral semi-spacing      1.0 m           as recalled, not checked
secondary lateral stiffness       0.160 MN/m      as recalled, not checked
secondary longitudinal stiffness  0.160 MN/m      as recalled, not checked
secondary lateral damping         32 kN s/m       as recalled, not checked
secondary semi-spacing            1.0 m           as recalled, not checked
body roll inertia                 56 800 kg m^2   as recalled, not checked
body yaw inertia                  1.97e6 kg m^2   as recalled, not checked (pitch: checked)
secondary vertical stiffness      0.430 MN/m      yes
secondary vertical damping        20 kN s/m       yes
body centre above the secondary   1.2 m           assumed, not from [1]
================================  ==============  ==========================================

"checked": agrees with an independent public transcription of [1]'s vertical data (a
simulation code's data of the benchmark vehicle: body, frame and wheelset masses, body pitch
inertia, wheelbase, bogie spacing, secondary vertical stiffness and damping), not with the paper
itself; every lateral value is as recalled from [1] and must be checked against the paper
before results are quoted as the benchmark's. The
benchmark's anti-roll bar is not included, nor are its yaw dampers in the presets;
:func:`with_yaw_dampers` adds a pair per bogie (series spring and damper, values assumed, not
from [1]). Derived: primary yaw stiffness per
wheelset 2 k_px d^2 (d the primary semi-spacing), primary lateral stiffness per wheelset 2 k_py,
secondary lateral stiffness and damping per bogie 2 k_sy, 2 c_sy, secondary yaw stiffness per
bogie 2 k_sx d_s^2; axle load W = (m_body / 4 + m_frame / 2 + m_wheelset) g.

The wheel profile is represented by conical wheels on knife-edge rails with the requested
equivalent conicity lambda (:func:`conical_geometry`; the benchmark's P8 / BS110A pair is
nonlinear and has no single conicity), creep coefficients from the Hertz ellipse of the run's
default curvatures (lateral_run).

[1] S. Iwnicki, The Manchester benchmarks for rail vehicle simulation, Vehicle System Dynamics
    30 (1998) 295-313; S. Iwnicki (ed.), The Manchester Benchmarks for Rail Vehicle Simulation,
    Supplement to Vehicle System Dynamics 31, Swets & Zeitlinger, Lisse, 1999.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .bogie import Bogie
from .creep import creep_coefficients
from .lateral_run import RAIL_CROWN_RADIUS_60E1, LateralVehicle, add_frame_roll
from .wheelrail_geometry import LinearGeometry, conical_on_knife_edge
from .wheelset import Wheelset

GRAVITY = 9.81   # [m/s^2]
MANCHESTER_BENCHMARK = dict(
    body_mass=32000.0, frame_mass=2615.0, wheelset_mass=1813.0, half_wheelbase=1.28,
    half_bogie_spacing=9.5, rolling_radius=0.46, half_gauge=0.75, wheelset_yaw_inertia=1120.0,
    frame_yaw_inertia=3067.0, primary_longitudinal_stiffness=31.391e6,
    primary_lateral_stiffness=3.884e6, primary_semi_spacing=1.0, secondary_lateral_stiffness=0.160e6,
    secondary_longitudinal_stiffness=0.160e6, secondary_lateral_damping=32e3, secondary_semi_spacing=1.0,
    body_roll_inertia=56800.0, body_yaw_inertia=1.97e6, secondary_vertical_stiffness=0.430e6,
    secondary_vertical_damping=20e3, body_height_above_secondary=1.2,
)


def conical_geometry(conicity: float, rolling_radius: float = 0.46, half_gauge: float = 0.75) -> LinearGeometry:
    """Conical wheels on knife-edge rails whose equivalent conicity is ``conicity`` lambda [-]:
    the cone slope tan(gamma) = lambda b / (b + r0 lambda) inverts
    wheelrail_geometry.conical_on_knife_edge's lambda = b tan(gamma) / (b - r0 tan(gamma))."""
    if not 0 < conicity < 1:
        raise ValueError(f"lateral_vehicles.conicity must be in (0, 1), got {conicity!r}")
    slope = conicity * half_gauge / (half_gauge + rolling_radius * conicity)
    return conical_on_knife_edge(rolling_radius, slope, half_gauge)


def benchmark_axle_load(parameters: dict = MANCHESTER_BENCHMARK) -> float:
    """W = (m_body / 4 + m_frame / 2 + m_wheelset) g [N]: the static axle load."""
    p = parameters
    return (p["body_mass"] / 4 + p["frame_mass"] / 2 + p["wheelset_mass"]) * GRAVITY


def benchmark_wheelset(conicity: float | None, axle_load: float | None = None, geometry=None,
                       **overrides) -> Wheelset:
    """The benchmark's wheelset on its primary suspension to a frame running straight at the speed
    (the frame held: no bogie dynamics); overrides replace entries of MANCHESTER_BENCHMARK.
    geometry: the wheel-rail geometry (e.g. a profile pair's TabulatedGeometry,
    railsweep.kernels.contact_geometry) instead of :func:`conical_geometry` at ``conicity``
    (then None); its rolling radius sets the wheel's curvature of the Hertz ellipse."""
    p = _parameters(overrides)
    load = benchmark_axle_load(p) if axle_load is None else axle_load
    if geometry is None:
        geometry = conical_geometry(conicity, p["rolling_radius"], p["half_gauge"])
    elif conicity is not None:
        raise ValueError("lateral_vehicles: give the conicity or the geometry, not both")
    coefficients = creep_coefficients(0.5 * load, 0.5 / geometry.rolling_radius, 0.5 / RAIL_CROWN_RADIUS_60E1)
    return Wheelset(p["wheelset_mass"], p["wheelset_yaw_inertia"], load, geometry, coefficients,
                    lateral_stiffness=2 * p["primary_lateral_stiffness"],
                    yaw_stiffness=2 * p["primary_longitudinal_stiffness"] * p["primary_semi_spacing"] ** 2)


def benchmark_bogie(conicity: float | None, axle_load: float | None = None, geometry=None,
                    **overrides) -> Bogie:
    """The benchmark's bogie: two wheelsets on the primary suspension in the frame, the frame on
    the secondary suspension to a body running straight at the speed (the body held); geometry
    as :func:`benchmark_wheelset`."""
    p = _parameters(overrides)
    return Bogie(benchmark_wheelset(conicity, axle_load, geometry, **overrides), p["frame_mass"], p["frame_yaw_inertia"],
                 p["half_wheelbase"], secondary_lateral_stiffness=2 * p["secondary_lateral_stiffness"],
                 secondary_lateral_damping=2 * p["secondary_lateral_damping"],
                 secondary_yaw_stiffness=2 * p["secondary_longitudinal_stiffness"] * p["secondary_semi_spacing"] ** 2)


def _parameters(overrides: dict) -> dict:
    unknown = sorted(set(overrides) - set(MANCHESTER_BENCHMARK))
    if unknown:
        raise ValueError(f"lateral_vehicles: unknown parameter(s) {unknown}; accepted: {sorted(MANCHESTER_BENCHMARK)}")
    p = dict(MANCHESTER_BENCHMARK)
    p.update(overrides)
    return p


def benchmark_car(conicity: float | None, axle_load: float | None = None, geometry=None,
                  secondary_height: float | None = None, frame_height: float | None = None,
                  **overrides) -> LateralVehicle:
    """The benchmark vehicle's lateral subsystem, 15 DOFs: body lateral y_c, roll phi_c (left side
    up), yaw psi_c; each bogie frame's lateral y_t and yaw psi_t (front bogie first, at +l_c);
    each wheelset's y and psi (front first: +l_c + l_t, +l_c - l_t, -l_c + l_t, -l_c - l_t).

    Connections [1], [2] (K += k r r^T for each spring's relative-displacement vector r, the
    dampers alike): per bogie the secondary lateral spring and damper (2 k_sy, 2 c_sy) between
    the body at the secondary's height, y_c + x psi_c + h phi_c (h: the body's centre above the
    secondary, x = +/- l_c), and the frame, y_t; the secondary longitudinal springs in yaw,
    2 k_sx d_s^2 (psi_c - psi_t); the secondary vertical springs and dampers in the body's roll,
    2 k_sz d_s^2 phi_c and 2 c_sz d_s^2 phi_c' (frame roll left out, the frame taken level), less
    the weight's overturning moment on the sprung body, -m_c g h phi_c (the vertical spring forces
    stay vertical while their seats move by h phi_c); the primary suspension as
    railsweep.kernels.bogie (lateral k_py (y_w - y_t - x_w psi_t), yaw k_ppsi (psi_w - psi_t)).
    Left out: the bogie frames' roll and the wheelsets' roll (the roll coefficient's kinematics
    is in the creepages), the yaw dampers (:func:`with_yaw_dampers` adds them) and anti-roll bar
    of [1], the body's flexibility.

    geometry as :func:`benchmark_wheelset`. secondary_height, frame_height [m] above the rail
    (both or neither; not in [1]'s data as held here): each frame's roll moment, from the
    secondary's lateral force at its height, the frame's inertia at its centre and the body's
    roll on the secondary vertical springs, passes to its wheelsets' loads
    (lateral_run.add_frame_roll).

    [2] V.K. Garg, R.V. Dukkipati, Dynamics of Railway Vehicle Systems, Academic Press, 1984.
    """
    p = _parameters(overrides)
    wheelset = benchmark_wheelset(conicity, axle_load, geometry, **overrides)
    n = 15
    mass, damping, stiffness = (np.zeros((n, n)) for _ in range(3))
    body_y, body_roll, body_yaw = 0, 1, 2
    frames = ((3, 4), (5, 6))
    wheelsets = ((7, 8), (9, 10), (11, 12), (13, 14))
    mass[body_y, body_y], mass[body_roll, body_roll] = p["body_mass"], p["body_roll_inertia"]
    mass[body_yaw, body_yaw] = p["body_yaw_inertia"]
    for lateral, yaw in frames:
        mass[lateral, lateral], mass[yaw, yaw] = p["frame_mass"], p["frame_yaw_inertia"]
    for lateral, yaw in wheelsets:
        mass[lateral, lateral], mass[yaw, yaw] = p["wheelset_mass"], p["wheelset_yaw_inertia"]

    def connect(entries, spring, damper=0.0):
        """K += k r r^T, C += c r r^T for the spring's relative displacement r (returned)."""
        r = np.zeros(n)
        for dof, weight in entries:
            r[dof] += weight
        stiffness[:] += spring * np.outer(r, r)
        damping[:] += damper * np.outer(r, r)
        return r

    height, spacing = p["body_height_above_secondary"], p["secondary_semi_spacing"]
    half_spacing, half_base = p["half_bogie_spacing"], p["half_wheelbase"]
    roll_stiffness = 2 * p["secondary_vertical_stiffness"] * spacing**2   # per bogie, in the body's roll
    roll_damping = 2 * p["secondary_vertical_damping"] * spacing**2
    with_roll = secondary_height is not None or frame_height is not None
    roll = np.zeros((3, 4, n)) if with_roll else None
    for b, (frame, position) in enumerate(zip(frames, (half_spacing, -half_spacing))):
        lateral, yaw = frame
        extension = connect([(body_y, 1.0), (body_yaw, position), (body_roll, height), (lateral, -1.0)],
                            2 * p["secondary_lateral_stiffness"], 2 * p["secondary_lateral_damping"])
        if with_roll:   # the frame's roll moment from that secondary spring
            add_frame_roll(roll, (2 * b, 2 * b + 1), extension, 2 * p["secondary_lateral_stiffness"],
                           2 * p["secondary_lateral_damping"], lateral, p["frame_mass"], secondary_height,
                           frame_height, wheelset.geometry.rolling_radius, body_roll, roll_stiffness,
                           roll_damping)
        connect([(body_yaw, 1.0), (yaw, -1.0)], 2 * p["secondary_longitudinal_stiffness"] * spacing**2)
        connect([(body_roll, 1.0)], roll_stiffness, roll_damping)
        for a, ahead in enumerate((half_base, -half_base)):
            ws_lateral, ws_yaw = wheelsets[2 * b + a]
            connect([(ws_lateral, 1.0), (lateral, -1.0), (yaw, -ahead)], wheelset.lateral_stiffness,
                    wheelset.lateral_damping)
            connect([(ws_yaw, 1.0), (yaw, -1.0)], wheelset.yaw_stiffness, wheelset.yaw_damping)
    stiffness[body_roll, body_roll] -= p["body_mass"] * GRAVITY * height
    offsets = [0.0, 2 * half_base, 2 * half_spacing, 2 * half_spacing + 2 * half_base]
    names = ("body", "body_roll", "body_yaw", "frame_1", "frame_1_yaw", "frame_2", "frame_2_yaw") + tuple(
        f"wheelset_{w + 1}{suffix}" for w in range(4) for suffix in ("", "_yaw"))
    kinds = ("lateral", "roll", "yaw") + ("lateral", "yaw") * 6
    return LateralVehicle("benchmark_car", mass, damping, stiffness, wheelsets, offsets, names, kinds,
                          wheelset.geometry, roll_moments=roll)


# Yaw dampers: not in this module's table of [1]; typical of passenger coaches, assumed (not from
# [1], not checked): per damper, series (end-mounting) stiffness and damping, one each side of
# the bogie at the lateral semi-spacing
YAW_DAMPER = dict(yaw_damper_damping=250e3, yaw_damper_stiffness=6e6, yaw_damper_semi_spacing=1.3)
YAW_DAMPER_NODE_INERTIA = 1.0   # [kg m^2] of the node between a damper and its end stiffness
# the heights above the rail [m] that give the frames' roll moments (benchmark_car; not in [1]'s
# data as held here, so no default: without them only the wheelsets' own sum Y moves load)
FRAME_ROLL_FIELDS = ("secondary_height", "frame_height")


def with_yaw_dampers(vehicle: LateralVehicle, frame_yaw_dofs, body_yaw_dof: int | None = None,
                     damping: float = YAW_DAMPER["yaw_damper_damping"],
                     stiffness: float = YAW_DAMPER["yaw_damper_stiffness"],
                     semi_spacing: float = YAW_DAMPER["yaw_damper_semi_spacing"],
                     node_inertia: float = YAW_DAMPER_NODE_INERTIA) -> LateralVehicle:
    """``vehicle`` with a pair of longitudinal yaw dampers between each bogie frame (its yaw DOF
    in ``frame_yaw_dofs``) and the body (``body_yaw_dof``; None: a body running straight), one
    each side at the lateral semi-spacing d [m]: each a damper c [N s/m] in series with its end
    stiffness k [N/m] (a Maxwell element, [2]). In yaw the pair is K = 2 k d^2 [N m/rad] in
    series with C = 2 c d^2 [N m s/rad], meeting at one more yaw DOF theta per frame
    ("<frame>_yaw_damper"): K (psi_frame - theta) and C (theta' - psi_body'). theta carries the
    small inertia J [kg m^2] (default 1 kg m^2) that keeps the mass matrix positive definite;
    the node's own mode, near sqrt(K / J) (some 4000 rad/s), and its relaxation time J / C are
    far from the hunting's. The frame's yaw now sees the Maxwell element's dynamic stiffness
    K - K^2 / (K + i omega C - J omega^2)."""
    for name, value in (("damping", damping), ("stiffness", stiffness), ("semi_spacing", semi_spacing),
                        ("node_inertia", node_inertia)):
        if not value > 0:
            raise ValueError(f"lateral_vehicles.yaw_damper {name} must be > 0, got {value!r}")
    frames = [int(dof) for dof in frame_yaw_dofs]
    n, m = vehicle.n_dof, len(frames)
    if any(vehicle.dof_kinds[dof] != "yaw" for dof in frames + ([] if body_yaw_dof is None else [body_yaw_dof])):
        raise ValueError("lateral_vehicles.yaw_damper: frame_yaw_dofs and body_yaw_dof must be yaw DOFs")
    grown = []
    for matrix in (vehicle.mass, vehicle.damping, vehicle.stiffness):
        out = np.zeros((n + m, n + m))
        out[:n, :n] = matrix
        grown.append(out)
    mass, damping_matrix, stiffness_matrix = grown
    yaw_stiffness, yaw_damping = 2 * stiffness * semi_spacing**2, 2 * damping * semi_spacing**2
    for j, frame in enumerate(frames):
        node = n + j
        mass[node, node] = node_inertia
        spring = np.zeros(n + m)
        spring[frame], spring[node] = 1.0, -1.0
        stiffness_matrix += yaw_stiffness * np.outer(spring, spring)
        dashpot = np.zeros(n + m)
        dashpot[node] = 1.0
        if body_yaw_dof is not None:
            dashpot[body_yaw_dof] = -1.0
        damping_matrix += yaw_damping * np.outer(dashpot, dashpot)
    names = vehicle.dof_names + tuple(f"{vehicle.dof_names[frame].removesuffix('_yaw')}_yaw_damper" for frame in frames)
    roll = None
    if vehicle.roll_moments is not None:   # the damper nodes pass no roll moment
        roll = np.zeros(vehicle.roll_moments.shape[:2] + (n + m,))
        roll[:, :, :n] = vehicle.roll_moments
    return replace(vehicle, name=f"{vehicle.name}_yaw_dampers", mass=mass, damping=damping_matrix,
                   stiffness=stiffness_matrix, dof_names=names, dof_kinds=vehicle.dof_kinds + ("yaw",) * m,
                   roll_moments=roll)


def lateral_vehicle(name: str, conicity: float | None, geometry=None, axle_load: float | None = None,
                    **overrides) -> LateralVehicle:
    """The lateral vehicle a study names (``names.LATERAL_VEHICLES``) at the equivalent conicity
    lambda [-]: ``"wheelset"`` (:func:`benchmark_wheelset` on its primary suspension to a frame
    running straight, one wheelset at offset 0), ``"bogie"`` (:func:`benchmark_bogie`, wheelsets
    at 0 and 2.56 m) or ``"benchmark_car"`` (:func:`benchmark_car`, wheelsets at 0, 2.56, 19 and
    21.56 m). ``overrides``: parameters of MANCHESTER_BENCHMARK (a wheelset or bogie takes
    those of its own suspension), the flange fields of LateralVehicle (flange_clearance [m],
    flange_stiffness [N/m]) and the yaw dampers' yaw_damper_damping [N s/m] and
    yaw_damper_stiffness [N/m]: either given, each bogie frame gets its pair of yaw dampers to
    the body (:func:`with_yaw_dampers`, the other value and the semi-spacing from YAW_DAMPER;
    a lone wheelset has no frame for them); secondary_height and frame_height [m] above the
    rail, both given: the frames' roll moments pass to the wheel loads (:func:`benchmark_car`;
    a lone wheelset has no frame). geometry: a wheel-rail geometry instead of the
    conical one at ``conicity`` (then None), as :func:`benchmark_wheelset`; axle_load [N]: the
    static axle load the creep coefficients are taken at (default the benchmark's masses)."""
    from .lateral_run import FLANGE_FIELDS, bogie_vehicle, wheelset_vehicle
    from .names import LATERAL_VEHICLES
    flange = {key: overrides.pop(key) for key in FLANGE_FIELDS if key in overrides}
    dampers = {key: overrides.pop(key) for key in ("yaw_damper_damping", "yaw_damper_stiffness")
               if key in overrides}
    if dampers and name == "wheelset":
        raise ValueError("lateral.yaw_damper_*: the wheelset has no bogie frame for yaw dampers "
                         "(accepted: vehicle bogie or benchmark_car)")
    heights = {key: overrides.pop(key) for key in FRAME_ROLL_FIELDS if key in overrides}
    if heights and (name == "wheelset" or len(heights) != len(FRAME_ROLL_FIELDS)):
        raise ValueError("lateral.secondary_height, lateral.frame_height: both, for a vehicle with a bogie "
                         f"frame (bogie or benchmark_car), got {sorted(heights)} for {name!r}")
    if name == "wheelset":
        vehicle = wheelset_vehicle(benchmark_wheelset(conicity, axle_load, geometry, **overrides))
    elif name == "bogie":
        vehicle = bogie_vehicle(benchmark_bogie(conicity, axle_load, geometry, **overrides), **heights)
    elif name == "benchmark_car":
        vehicle = benchmark_car(conicity, axle_load, geometry, **heights, **overrides)
    else:
        raise ValueError(f"lateral.vehicle must be one of {LATERAL_VEHICLES}, got {name!r}")
    if dampers:
        names = list(vehicle.dof_names)
        frames = [i for i, dof in enumerate(names) if dof.startswith("frame") and dof.endswith("_yaw")]
        body = names.index("body_yaw") if "body_yaw" in names else None
        parts = {**YAW_DAMPER, **dampers}
        vehicle = with_yaw_dampers(vehicle, frames, body, damping=parts["yaw_damper_damping"],
                                   stiffness=parts["yaw_damper_stiffness"],
                                   semi_spacing=parts["yaw_damper_semi_spacing"])
    return replace(vehicle, **flange) if flange else vehicle
