"""The variables of one run's result (``SimulationResult.to_xarray()``): name -> dims, units,
long_name and the words a report titles it by, defined once.

The pipeline's store (``railsweep.pipeline.variables``) takes the units and long names of the
histories it keeps from here, and the report its words. Importable without NumPy.
A ``long_name`` may hold ``{cutoff}``: the low-pass cut-off, filled in by :func:`attrs`.
On two rails the rail-seat and probe variables gain a trailing ``rail`` dim (left, right),
``static_rail_displacement`` too, the ``wheel`` dim the ``wheel_rail`` coordinate, and the
:data:`RAIL_SUMMARY_VARIABLES` are added.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Variable:
    """dims, units (CF / UDUNITS text), long_name and, for reports, a few words."""

    dims: tuple
    units: str
    long_name: str
    words: str = ""

    def attrs(self, **context) -> dict:
        return {"units": self.units, "long_name": self.long_name.format(**context)}


TW, TS, TP = ("time", "wheel"), ("time", "support"), ("time", "probe")

RUN_VARIABLES = {
    "contact_force": Variable(TW, "N", "wheel-rail contact force (compression positive)",
                              "contact force"),
    "wheel_displacement": Variable(TW, "m", "wheel vertical displacement (downward positive)",
                                   "wheel displacement"),
    "rail_displacement": Variable(TW, "m", "rail vertical displacement under the wheel",
                                  "rail displacement under the wheel"),
    "irregularity": Variable(TW, "m", "rail irregularity plus wheel defect seen by the wheel",
                             "irregularity seen by the wheel"),
    "pad_force": Variable(TS, "N", "rail pad force (compression positive)", "pad force"),
    "probe_displacement": Variable(TP, "m", "rail vertical displacement at the probe"),
    "static_rail_displacement": Variable(("node",), "m",
                                         "rail displacement in static equilibrium"),
    "static_wheel_load": Variable(("wheel",), "N", "nominal static wheel load"),
    "dynamic_amplification": Variable(("wheel",), "1", "max contact force / static wheel load "
                                                       "in the window"),
    "min_contact_force": Variable(("wheel",), "N", "minimum contact force in the window"),
    "contact_loss_time": Variable(("wheel",), "s", "time without contact in the window"),
    "max_pad_force": Variable((), "N", "maximum rail pad force over window supports"),
    "max_sleeper_displacement": Variable((), "m", "maximum sleeper displacement over window "
                                                  "supports"),
    "max_ballast_force": Variable((), "N", "maximum ballast force over window supports"),
    "rail_bending_moment": Variable(TW, "N m", "rail bending moment under the wheel (sagging "
                                               "positive)", "rail bending moment under the wheel"),
    "rail_foot_stress": Variable(TW, "Pa", "rail-foot bending stress under the wheel (tension "
                                           "positive)", "rail-foot stress under the wheel"),
    "probe_bending_moment": Variable(TP, "N m", "rail bending moment at the probe (sagging "
                                                "positive)"),
    "probe_foot_stress": Variable(TP, "Pa", "rail-foot bending stress at the probe (tension "
                                            "positive)"),
    "sleeper_acceleration": Variable(TS, "m/s^2", "sleeper vertical acceleration (downward "
                                                  "positive)"),
    "suspension_force": Variable(("time", "suspension"), "N", "suspension spring + damper "
                                                              "force (compression positive)"),
    "body_acceleration": Variable(("time", "body_point"), "m/s^2", "vertical acceleration of "
                                  "car body / bogie points (downward positive)"),
    "contact_force_lowpass": Variable(TW, "N", "contact force low-passed at {cutoff} (4th-order "
                                               "Butterworth, zero phase)",
                                      "low-passed (P2-type) contact force"),
    "contact_force_psd": Variable(("frequency", "wheel"), "N^2/Hz", "one-sided PSD of the "
                                  "contact force while the wheel is in the window (Welch, Hann)"),
    "max_sleeper_acceleration": Variable((), "m/s^2", "maximum |sleeper acceleration| over "
                                                      "window supports"),
    "contact_loss_episodes": Variable(("wheel",), "1", "number of separate losses of contact "
                                                       "in the window"),
    "max_contact_force_lowpass": Variable(("wheel",), "N", "maximum low-passed contact force "
                                                           "in the window"),
    "max_rail_bending_moment": Variable(("wheel",), "N m", "maximum rail bending moment under "
                                                           "the wheel in the window"),
    "max_rail_foot_stress": Variable(("wheel",), "Pa", "maximum rail-foot stress under the "
                                                       "wheel in the window"),
    "max_suspension_force": Variable(("suspension",), "N", "maximum suspension force while a "
                                                           "wheel is in the window"),
    "max_body_acceleration": Variable(("body_point",), "m/s^2", "maximum |vertical "
                                      "acceleration| while a wheel is in the window"),
    # two-rail runs only: the rail-seat maxima per rail (left, right)
    "max_pad_force_per_rail": Variable(("rail",), "N", "maximum rail pad force over the "
                                       "window's rail seats, per rail", "peak pad force"),
    "max_sleeper_displacement_per_rail": Variable(("rail",), "m", "maximum rail-seat "
                                                  "displacement of the window's sleepers "
                                                  "(downward), per rail",
                                                  "peak rail-seat displacement"),
    "max_ballast_force_per_rail": Variable(("rail",), "N", "maximum ballast force under the "
                                           "window's rail seats, per rail",
                                           "peak ballast force"),
    "max_sleeper_acceleration_per_rail": Variable(("rail",), "m/s^2", "maximum |rail-seat "
                                                  "acceleration| of the window's sleepers, per "
                                                  "rail", "peak rail-seat acceleration"),
}
RAIL_SUMMARY_VARIABLES = ("max_pad_force_per_rail", "max_sleeper_displacement_per_rail",
                          "max_ballast_force_per_rail", "max_sleeper_acceleration_per_rail")
RAIL_NAMES = ("left", "right")   # the ``rail`` dim of two-rail results: index 0, 1

RUN_COORDINATES = {
    "time": Variable(("time",), "s", "time"),
    "wheel": Variable(("wheel",), "1", "wheel index from the front"),
    "wheel_offset": Variable(("wheel",), "m", "distance behind the leading wheel"),
    "support": Variable(("support",), "1", "support index"),
    "support_x": Variable(("support",), "m", "support position"),
    "probe": Variable(("probe",), "1", "probe index"),
    "probe_x": Variable(("probe",), "m", "probe position"),
    "node_x": Variable(("node",), "m", "rail node position"),
    "suspension": Variable(("suspension",), "1", "suspension element"),
    "body_point": Variable(("body_point",), "1", "car body / bogie point"),
    "frequency": Variable(("frequency",), "Hz", "frequency"),
    "rail": Variable(("rail",), "1", "rail (left, right in the running direction)"),
    "wheel_rail": Variable(("wheel",), "1", "rail the wheel runs on"),
}
