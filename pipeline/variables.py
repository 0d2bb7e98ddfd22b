"""The variables of a study's store: name -> (units, long_name), defined once for the store
template, the batch writer, the plan's size estimate and the report, all made from the one
run's result registry ``railsweep.kernels.variables.RUN_VARIABLES`` (each summary's
:class:`~railsweep.kernels.variables.Stored` forms: a max / min over wheels, or the run's
value with its dims).

Per run (on the grid dims): :data:`SCALAR_SUMMARIES`; per run and wheel:
:data:`WHEEL_SUMMARIES`; on two-rail tracks per run and rail: :data:`RAIL_SUMMARIES`;
``[model.lateral]`` studies: :data:`LATERAL_SCALAR_SUMMARIES`, per wheel
:data:`LATERAL_WHEEL_SUMMARIES` and per wheelset :data:`LATERAL_WHEELSET_SUMMARIES`;
histories (grid dims, ``time``, ``wheel``): the channels of :data:`HISTORY_CHANNELS` and, in
``[model.lateral]`` studies, of :data:`LATERAL_HISTORY_CHANNELS` (on ``wheel`` or ``wheelset``:
:data:`HISTORY_DIMS`), whose units, long names and words come from the registries too. :data:`STORED_FROM`: store name ->
(run variable, ``over``), what ``railsweep.pipeline.execute.run.summarise`` iterates;
:data:`TITLES`: the report's short titles. Importable without NumPy.
"""

from __future__ import annotations

from railsweep.kernels.variables import (LATERAL_HISTORIES, LATERAL_VARIABLES,  # noqa: F401
                                          RAIL_NAMES, RAIL_SUMMARY_VARIABLES, RUN_COORDINATES,
                                          RUN_VARIABLES)

STORED_FROM = {form.name: (run_name, form.over) for run_name, variable in RUN_VARIABLES.items()
               for form in variable.store}
_FORMS = {form.name: (variable, form) for variable in RUN_VARIABLES.values()
          for form in variable.store}


def _stored_dims(name: str) -> tuple:
    variable, form = _FORMS[name]
    return () if form.over else variable.dims


def _attrs(name: str) -> tuple:
    variable, form = _FORMS[name]
    return variable.units, form.long_name


SCALAR_SUMMARIES = {name: _attrs(name) for name in _FORMS if _stored_dims(name) == ()}
WHEEL_SUMMARIES = {name: _attrs(name) for name in _FORMS if _stored_dims(name) == ("wheel",)}
# two-rail studies only (dims: grid, rail): the rail-seat maxima per rail; the store then has a
# ``rail`` dim (RAIL_NAMES) and ``wheel_rail`` on ``wheel``
RAIL_SUMMARIES = {name: _attrs(name) for name in _FORMS if _stored_dims(name) == ("rail",)}
assert len(SCALAR_SUMMARIES) + len(WHEEL_SUMMARIES) + len(RAIL_SUMMARIES) == len(_FORMS)
TITLES = {name: form.title for name, (_, form) in _FORMS.items()}
# store variables NaN by definition on a rail without a foot section modulus (reduced from a
# foot-stress history)
FOOT_STRESS_SUMMARIES = tuple(
    name for name, (variable, _) in _FORMS.items() if variable.reduce is not None
    and variable.reduce.of in RUN_VARIABLES
    and RUN_VARIABLES[variable.reduce.of].derive == "foot_stress")
# ``[model.lateral]`` studies only: the lateral run's summaries (LATERAL_VARIABLES), per run
# (max over wheels / wheelsets / bodies), per run and wheel and per run and wheelset (the store
# then has a ``wheelset`` dim, WHEELSET_COORDINATES); LATERAL_STORED_FROM as STORED_FROM
LATERAL_STORED_FROM = {form.name: (run_name, form.over)
                       for run_name, variable in LATERAL_VARIABLES.items() for form in variable.store}
_LATERAL_FORMS = {form.name: (variable, form) for variable in LATERAL_VARIABLES.values()
                  for form in variable.store}
LATERAL_SCALAR_SUMMARIES = {name: (variable.units, form.long_name)
                            for name, (variable, form) in _LATERAL_FORMS.items() if form.over}
LATERAL_WHEEL_SUMMARIES = {name: (variable.units, form.long_name)
                           for name, (variable, form) in _LATERAL_FORMS.items()
                           if not form.over and variable.dims == ("wheel",)}
LATERAL_WHEELSET_SUMMARIES = {name: (variable.units, form.long_name)
                              for name, (variable, form) in _LATERAL_FORMS.items()
                              if not form.over and variable.dims == ("wheelset",)}
assert len(LATERAL_SCALAR_SUMMARIES) + len(LATERAL_WHEEL_SUMMARIES) \
    + len(LATERAL_WHEELSET_SUMMARIES) == len(_LATERAL_FORMS)
TITLES.update({name: form.title for name, (_, form) in _LATERAL_FORMS.items()})
# ``[model.lateral] stability`` studies: the lateral vehicle's linear critical speed on the
# stability track (railsweep.kernels.lateral_stability.search_critical_speeds), per run; NaN
# when none lies in the searched speeds (names.STABILITY_SEARCH_KMH)
STABILITY_SUMMARIES = {
    "critical_speed": ("m/s", "linear critical speed of the lateral vehicle (the least-damped "
                              "eigenvalue's real part crosses zero) on the track of "
                              "model.lateral.stability, searched in 10-1000 km/h (NaN: none "
                              "there, or the search did not converge)"),
    "hunting_frequency": ("Hz", "hunting frequency at the critical speed (the least-damped "
                                "eigenvalue's imaginary part / 2 pi)"),
    "speed_over_critical": ("1", "the run's speed over the lateral vehicle's linear critical "
                                 "speed (below 1: stable in the linear model)"),
}


# ``[model.lateral] coupling = "two_way"`` studies (railsweep.kernels.coupling): how many times
# each run's vertical and lateral runs were made until the load transfer settled
COUPLING_SUMMARIES = {
    "coupling_passes": ("1", "vertical and lateral runs made until the load transfer settled (two-way coupling, "
                             "model.lateral.coupling; at most railsweep.kernels.coupling.MAX_PASSES)"),
}


def lateral_scalar_summaries(study) -> dict:
    """The per-run lateral summaries of a ``[model.lateral]`` study (a StudySpec):
    LATERAL_SCALAR_SUMMARIES, with ``stability`` also STABILITY_SUMMARIES, two-way coupled also
    COUPLING_SUMMARIES; {} without."""
    lateral = study.model.lateral
    if lateral is None:
        return {}
    return {**LATERAL_SCALAR_SUMMARIES, **(STABILITY_SUMMARIES if lateral.stability else {}),
            **(COUPLING_SUMMARIES if lateral.coupling == "two_way" else {})}


# NaN by definition in an evaluation window shorter than the instability criterion's 100 m of
# track (railsweep.kernels.lateral_summaries.INSTABILITY_WINDOW)
INSTABILITY_SUMMARIES = tuple(form.name for name in ("track_shifting_force_rms", "track_shifting_force_rms_ratio")
                              for form in LATERAL_VARIABLES[name].store)
# NaN by definition for a lateral vehicle without frame or body (the single wheelset)
BODY_LATERAL_SUMMARIES = ("max_body_lateral_acceleration", "body_lateral_acceleration_p9985",
                          "body_lateral_acceleration_rms")
RAIL_COORDINATES = {name: (RUN_COORDINATES[name].units, RUN_COORDINATES[name].long_name)
                    for name in ("rail", "wheel_rail")}
WHEELSET_COORDINATES = {name: (RUN_COORDINATES[name].units, RUN_COORDINATES[name].long_name)
                        for name in ("wheelset", "wheelset_offset")}

# the per-wheel time histories a study may keep (outputs.histories), resampled on a common grid
HISTORY_CHANNELS = ("contact_force", "wheel_displacement", "rail_displacement", "irregularity",
                    "rail_bending_moment", "rail_foot_stress", "contact_force_lowpass")
# a [model.lateral] study's may add the lateral run's, per wheel or per wheelset (the store's
# ``wheelset`` dim): all of LATERAL_HISTORIES but Q (contact_force is the vertical run's) and
# the frame / body accelerations (no ``body`` dim in a store)
LATERAL_HISTORY_CHANNELS = tuple(name for name, v in LATERAL_HISTORIES.items()
                                 if v.dims[1:] in (("wheel",), ("wheelset",))
                                 and name != "vertical_force")
_HISTORIES = {**{name: RUN_VARIABLES[name] for name in HISTORY_CHANNELS},
              **{name: LATERAL_HISTORIES[name] for name in LATERAL_HISTORY_CHANNELS}}
HISTORY_ATTRS = {name: (v.units, v.attrs(cutoff="the run's cut-off")["long_name"])
                 for name, v in _HISTORIES.items()}
HISTORY_WORDS = {name: v.words for name, v in _HISTORIES.items()}
HISTORY_DIMS = {name: v.dims[1] for name, v in _HISTORIES.items()}   # "wheel" | "wheelset"
