"""The track and vehicle fields a study may set, sweep or sample: unit, sanity range and words,
each declared once (:data:`FIELD_TABLE`).

The study parser's ranges (``railsweep.pipeline.study.model_sections.FIELD_LIMITS``), the units in the
track's own messages (:mod:`railsweep.kernels.track`), ``railsweep schema`` and
docs/study-fields.md, and the long names of the store's coordinates (a swept or sampled field)
are read from these rows. Importable without NumPy.

A range [low, high] (closed) lies 100x or more outside the presets and any track or car in
service: a value beyond it is a unit slip or a typo. Sign rules (> 0 or >= 0), choices and
consistency are the kernel's, checked by building the preset with the value. ``unit`` is the
SI unit (UDUNITS text; a count or a pure number says what it counts, "(-)" for a ratio).
Track values are per support and one rail unless said; vehicle values as the vehicle builders
of :mod:`railsweep.kernels.vehicle` take them.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Field:
    """One track or vehicle field: ``name`` as the study file and the kernel spell it,
    ``unit``, the sanity range ``low``..``high`` and ``words`` (its meaning, for long names and
    the schema)."""

    name: str
    low: float
    high: float
    unit: str
    words: str


FIELD_TABLE = (
    # track (per support, one rail)
    Field("sleeper_spacing", 0.1, 5.0, "m", "sleeper spacing"),
    Field("elements_per_bay", 1, 32, "elements", "rail elements per sleeper bay"),
    Field("pad_stiffness", 1e4, 1e11, "N/m", "rail pad stiffness per rail seat"),
    Field("pad_damping", 0.0, 1e8, "N s/m", "rail pad damping per rail seat"),
    Field("sleeper_mass", 1.0, 1e4, "kg", "sleeper mass per rail seat"),
    Field("ballast_stiffness", 1e4, 1e11, "N/m", "ballast stiffness per rail seat"),
    Field("ballast_damping", 0.0, 1e8, "N s/m", "ballast damping per rail seat"),
    Field("ballast_mass", 0.0, 1e5, "kg", "vibrating ballast mass per rail seat"),
    Field("subgrade_stiffness", 0.0, 1e11, "N/m", "subgrade stiffness per rail seat"),
    Field("subgrade_damping", 0.0, 1e8, "N s/m", "subgrade damping per rail seat"),
    Field("winkler_stiffness", 0.0, 1e11, "N/m^2", "continuous foundation stiffness per metre"),
    Field("winkler_damping", 0.0, 1e8, "N s/m^2", "continuous foundation damping per metre"),
    # two rails (track.rails = 2): the kernel takes 1 or 2 rails
    Field("rails", 1, 2, "rails", "rails of the track"),
    Field("rail_seat_distance", 0.1, 10.0, "m", "distance between the two rail seats"),
    Field("sleeper_roll_inertia", 0.1, 1e5, "kg m^2", "sleeper roll inertia"),
    # rail section
    Field("rail_youngs_modulus", 1e9, 1e13, "Pa", "rail Young's modulus"),
    Field("rail_second_moment", 1e-7, 1e-2, "m^4", "rail second moment of area (vertical "
                                                     "bending)"),
    Field("rail_area", 1e-4, 1.0, "m^2", "rail cross-section area"),
    Field("rail_mass_per_length", 1.0, 1e4, "kg/m", "rail mass per metre"),
    Field("rail_shear_modulus", 1e8, 1e13, "Pa", "rail shear modulus"),
    Field("rail_shear_coefficient", 1e-3, 1.0, "(-)", "rail shear coefficient (Timoshenko)"),
    Field("rail_head_radius", 0.01, 100.0, "m", "rail head transverse radius (Hertz contact)"),
    Field("rail_poisson_ratio", 0.0, 0.5, "(-)", "rail Poisson's ratio"),
    Field("rail_foot_section_modulus", 1e-6, 1e-1, "m^3", "rail foot section modulus"),
    # vehicles (one rail side)
    Field("body_mass", 1.0, 1e6, "kg", "car body mass"),
    Field("bogie_mass", 1.0, 1e6, "kg", "bogie frame mass"),
    Field("wheelset_mass", 1.0, 1e6, "kg", "wheelset mass"),
    Field("wheel_mass", 1.0, 1e6, "kg", "wheel (half wheelset) mass"),
    Field("body_pitch_inertia", 1.0, 1e9, "kg m^2", "car body pitch inertia"),
    Field("bogie_pitch_inertia", 1.0, 1e9, "kg m^2", "bogie pitch inertia"),
    Field("primary_stiffness", 1e2, 1e10, "N/m", "primary suspension stiffness per axle box"),
    Field("primary_damping", 0.0, 1e8, "N s/m", "primary suspension damping per axle box"),
    Field("secondary_stiffness", 1e2, 1e10, "N/m", "secondary suspension stiffness per bogie "
                                                   "side"),
    Field("secondary_damping", 0.0, 1e8, "N s/m", "secondary suspension damping per bogie side"),
    Field("bogie_half_spacing", 0.5, 50.0, "m", "half the distance between bogie centres"),
    Field("wheelbase_half", 0.2, 10.0, "m", "half the bogie wheelbase"),
    Field("wheel_radius", 0.1, 2.0, "m", "wheel rolling radius"),
    Field("extra_load", 0.0, 1e7, "N", "static load on the bogie mass (the car body's share)"),
    Field("load", 1.0, 1e7, "N", "moving force"),
    Field("mass", 1.0, 1e6, "kg", "moving mass"),
    Field("cars", 1, 20, "cars", "cars of the train"),
    Field("spacing", 0.0, 100.0, "m", "distance from a car's last wheel to the next car's "
                                      "first"),
    # vehicles with roll (two rails): full_car_hs_3d, freight_wagon, benchmark_car_3d
    Field("body_roll_inertia", 1.0, 1e9, "kg m^2", "car body roll inertia"),
    Field("bogie_roll_inertia", 1.0, 1e9, "kg m^2", "bogie roll inertia"),
    Field("wheelset_roll_inertia", 1.0, 1e9, "kg m^2", "wheelset roll inertia"),
    Field("bolster_mass", 1.0, 1e6, "kg", "bolster mass"),
    Field("bolster_roll_inertia", 1.0, 1e9, "kg m^2", "bolster roll inertia"),
    Field("side_frame_mass", 1.0, 1e6, "kg", "side frame mass"),
    Field("contact_distance", 0.1, 10.0, "m", "distance between a wheelset's contact points"),
    Field("primary_lateral_half", 0.05, 10.0, "m", "half the lateral distance between the "
                                                   "primary springs"),
    Field("secondary_lateral_half", 0.05, 10.0, "m", "half the lateral distance between the "
                                                     "secondary springs"),
    Field("secondary_lateral_distance", 0.1, 10.0, "m", "lateral distance between the secondary "
                                                        "springs"),
    Field("bearing_lateral_distance", 0.1, 10.0, "m", "lateral distance between the axle "
                                                      "bearings"),
)
FIELDS = {field.name: field for field in FIELD_TABLE}
assert len(FIELDS) == len(FIELD_TABLE), "a field declared twice"

# [model.lateral]: the lateral track's layers (railsweep.kernels.lateral_track.LateralTrack),
# the lateral vehicle's suspension (railsweep.kernels.lateral_vehicles.MANCHESTER_BENCHMARK: per
# axle box, per bogie side) and its wheels' flange contact (railsweep.kernels.lateral_run.
# LateralVehicle, every wheel), each also an axis or Sobol parameter "lateral.<name>"
LATERAL_TRACK_TABLE = (
    Field("pad_lateral_stiffness", 1e4, 1e11, "N/m", "lateral rail fastening (pad) stiffness per "
                                                     "rail seat"),
    Field("pad_lateral_damping", 0.0, 1e8, "N s/m", "lateral rail fastening (pad) damping per rail "
                                                    "seat"),
    Field("ballast_lateral_stiffness", 1e4, 1e11, "N/m", "lateral ballast stiffness per sleeper "
                                                         "end"),
    Field("ballast_lateral_damping", 0.0, 1e8, "N s/m", "lateral ballast damping per sleeper end"),
)
LATERAL_VEHICLE_TABLE = (
    Field("primary_longitudinal_stiffness", 1e4, 1e10, "N/m", "primary longitudinal stiffness "
          "per axle box (the wheelset's yaw stiffness 2 k d^2)"),
    Field("primary_lateral_stiffness", 1e3, 1e10, "N/m", "primary lateral stiffness per axle box"),
    Field("secondary_lateral_stiffness", 1e2, 1e9, "N/m", "secondary lateral stiffness per bogie "
                                                          "side"),
    Field("secondary_longitudinal_stiffness", 1e2, 1e9, "N/m", "secondary longitudinal stiffness "
          "per bogie side (the bogie's yaw stiffness 2 k d_s^2)"),
    Field("secondary_lateral_damping", 0.0, 1e8, "N s/m", "secondary lateral damping per bogie "
                                                          "side"),
    Field("flange_clearance", 1e-4, 0.05, "m", "flangeway clearance: the lateral play of the "
          "centred wheelset relative to a rail before that wheel's flange touches it"),
    Field("flange_stiffness", 1e4, 1e11, "N/m", "lateral stiffness of a wheel's flange contact"),
    Field("flange_angle", 0.7, 1.5, "rad", "flange contact angle: the flange's normal force "
          "carries |Y_f| cot(angle) of the wheel's load, which its tread then lacks"),
    Field("yaw_damper_damping", 1e3, 1e8, "N s/m", "yaw damper damping, each of the pair "
          "between a bogie frame and the body (in series with its end stiffness); given, the "
          "lateral vehicle has yaw dampers"),
    Field("yaw_damper_stiffness", 1e4, 1e10, "N/m", "yaw damper end (series) stiffness, each "
          "of the pair; given, the lateral vehicle has yaw dampers"),
    Field("secondary_height", 0.3, 3.0, "m", "height of the secondary suspension's lateral "
          "action above the rail; with frame_height, each bogie frame's roll moment (the "
          "secondary's lateral force and the body's roll at that height, the frame's inertia) "
          "moves load between its wheels"),
    Field("frame_height", 0.3, 2.0, "m", "height of the bogie frame's centre of mass above the "
          "rail; with secondary_height, the frames' roll moments move load between the wheels"),
)
LATERAL_FIELDS = {field.name: field for field in LATERAL_TRACK_TABLE + LATERAL_VEHICLE_TABLE}
assert len(LATERAL_FIELDS) == len(LATERAL_TRACK_TABLE) + len(LATERAL_VEHICLE_TABLE)
