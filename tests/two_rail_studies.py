"""The two-rail study head shared by the pipeline tests: freight_wagon on two-rail
freight_685, a short run (dt 1e-4 s, 2 m window unless given, 1 m run-in, 3 m boundary)."""


def two_rail_study(name: str, sections: str, evaluation_length: float = 2.0) -> str:
    """A study file's text: [study] ``name``, the shared two-rail [model] and then
    ``sections`` (the test's own TOML: flat, axes, monte_carlo, outputs, execution)."""
    return f"""
[study]
name = "{name}"
[model]
dt = 1e-4
evaluation_length = {evaluation_length!r}
run_in = 1.0
boundary = 3.0
[model.track]
preset = "freight_685"
rails = 2
[model.vehicle]
preset = "freight_wagon"
{sections.strip()}
"""
