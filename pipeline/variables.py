"""The variables of a study's store: name -> (units, long_name), defined once for the store
template, the batch writer, the plan's size estimate and the report.

Per run (on the grid dims): :data:`SCALAR_SUMMARIES`; per run and wheel:
:data:`WHEEL_SUMMARIES`; on two-rail tracks per run and rail: :data:`RAIL_SUMMARIES`; histories (grid dims, ``time``, ``wheel``): the channels of
:data:`HISTORY_CHANNELS`, whose units, long names and words come from the one run's result
registry ``railsweep.kernels.variables.RUN_VARIABLES``. Importable without NumPy.
"""

from __future__ import annotations

from railsweep.kernels.variables import (RAIL_NAMES, RAIL_SUMMARY_VARIABLES,  # noqa: F401
                                          RUN_COORDINATES, RUN_VARIABLES)

SCALAR_SUMMARIES = {
    "dynamic_amplification": ("1", "dynamic amplification factor: max over wheels of the max "
                                   "contact force / static wheel load in the window"),
    "min_contact_force": ("N", "minimum contact force over wheels in the window"),
    "unloading_ratio": ("1", "max over wheels of 1 - min contact force / static wheel load"),
    "contact_loss_time": ("s", "longest time without contact of any wheel in the window"),
    "max_pad_force": ("N", "maximum rail pad force over the window supports"),
    "max_sleeper_displacement": ("m", "maximum sleeper displacement (downward) over the "
                                      "window supports"),
    "max_ballast_force": ("N", "maximum ballast force over the window supports"),
    "max_sleeper_acceleration": ("m/s^2", "maximum |sleeper acceleration| over the window "
                                          "supports"),
    "max_rail_bending_moment": ("N m", "maximum rail bending moment under any wheel in the "
                                       "window (sagging positive)"),
    "max_rail_foot_stress": ("Pa", "maximum rail-foot stress under any wheel in the window "
                                   "(NaN for a rail without a foot section modulus)"),
    "max_contact_force_lowpass": ("N", "maximum over wheels of the low-passed (P2-type) "
                                       "contact force in the window"),
    "max_suspension_force": ("N", "maximum suspension force of the vehicle while a wheel is "
                                  "in the window"),
    "max_body_acceleration": ("m/s^2", "maximum |vertical acceleration| of the car body and "
                                       "bogie points while a wheel is in the window"),
}
WHEEL_SUMMARIES = {
    "dynamic_amplification_per_wheel": ("1", "max contact force / static wheel load in the "
                                             "window, per wheel"),
    "min_contact_force_per_wheel": ("N", "minimum contact force in the window, per wheel"),
    "unloading_ratio_per_wheel": ("1", "1 - min contact force / static wheel load, per wheel"),
    "contact_loss_time_per_wheel": ("s", "time without contact in the window, per wheel"),
    "static_wheel_load": ("N", "nominal static wheel load of the run's vehicle"),
}

# two-rail studies only (dims: grid, rail): the rail-seat maxima per rail, from the run's
# result registry; the store then has a ``rail`` dim (RAIL_NAMES) and ``wheel_rail`` on ``wheel``
RAIL_SUMMARIES = {name: (RUN_VARIABLES[name].units, RUN_VARIABLES[name].long_name)
                  for name in RAIL_SUMMARY_VARIABLES}
RAIL_WORDS = {name: RUN_VARIABLES[name].words for name in RAIL_SUMMARY_VARIABLES}
RAIL_COORDINATES = {name: (RUN_COORDINATES[name].units, RUN_COORDINATES[name].long_name)
                    for name in ("rail", "wheel_rail")}

# the per-wheel time histories a study may keep (outputs.histories), resampled on a common grid
HISTORY_CHANNELS = ("contact_force", "wheel_displacement", "rail_displacement", "irregularity",
                    "rail_bending_moment", "rail_foot_stress", "contact_force_lowpass")
HISTORY_ATTRS = {name: (RUN_VARIABLES[name].units,
                        RUN_VARIABLES[name].attrs(cutoff="the run's cut-off")["long_name"])
                 for name in HISTORY_CHANNELS}
HISTORY_WORDS = {name: RUN_VARIABLES[name].words for name in HISTORY_CHANNELS}
