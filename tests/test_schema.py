"""The study-field reference (railsweep.pipeline.study.schema.schema_markdown, shipped as
docs/study-fields.md): it is current, and it names every key the parser accepts and no other.

The parser is the oracle: a key it does not know is refused with the list of the keys it
accepts there (``unknown key 'x'; accepted keys: ...``), so each table's accepted keys are read
off that message and compared with the rows of the same table in the page."""

import ast
import copy
import re
import tomllib
from pathlib import Path

import pytest

from railsweep.pipeline.study.schema import schema_markdown
from railsweep.pipeline.study import StudyError, parse_study

from conftest import TINY_STUDY

ROOT = Path(__file__).resolve().parents[1]
FIELDS_PAGE = ROOT / "docs" / "study-fields.md"
BOGUS = "not_a_key"


def base() -> dict:
    return tomllib.loads(TINY_STUDY.format(store="tiny.zarr", batch_size=8))


def page_sections() -> dict:
    """{section name: [keys of its table rows]} of the markdown page."""
    sections, name = {}, None
    for line in schema_markdown().splitlines():
        heading = re.fullmatch(r"## \[(.+)\]", line)
        if line.startswith("## "):
            name = heading.group(1) if heading else None
            if name is not None:
                sections[name] = []
        elif name is not None:
            row = re.match(r"\| `([^`]+)` \|", line)
            if row:
                sections[name].append(row.group(1))
            bullet = re.match(r"- `distribution = \"(\w+)\"`: (.*)$", line)
            if bullet:
                sections[name].append((bullet.group(1), tuple(re.findall(r"`(\w+)`",
                                                                       bullet.group(2)))))
    return sections


def accepted_by_parser(raw: dict) -> list:
    """The keys the parser lists when it refuses the study's unknown key."""
    with pytest.raises(StudyError) as info:
        parse_study(raw)
    message = str(info.value)
    assert BOGUS in message, message
    known = re.search(r"known: (\[.*\])", message)   # a preset's builder parameters
    if known:
        return list(ast.literal_eval(known.group(1)))
    listed = re.search(r"accepted(?: keys)?: (.*)$", message)
    assert listed, message
    return listed.group(1).split(", ")


def with_bogus(path: tuple, extra: dict | None = None, edit=None) -> dict:
    raw = base()
    if edit is not None:
        edit(raw)
    table = raw
    for key in path:
        table = table.setdefault(key, {})
    table.update(extra or {})
    table[BOGUS] = 1
    return raw


TABLES = {   # page section: (path of the table in the study file, keys it needs besides)
    "study": (("study",), {}),
    "model": (("model",), {}),
    "model.wheel_flat": (("model", "wheel_flat"), {"length_m": 0.05, "kind": "chord"}),
    "model.irregularity": (("model", "irregularity"), {}),
    "model.lateral": (("model", "lateral"), {}),
    "axes.stiffness_ratio": (("axes", "stiffness_ratio"), {}),
    "monte_carlo": (("monte_carlo",), {}),
    "monte_carlo.cross_level_psd": (("monte_carlo", "cross_level_psd"),
                                    {"wavelength_m": [3.0, 25.0], "density": [1e-7, 1e-5]}),
    "outputs": (("outputs",), {}),
    "execution": (("execution",), {}),
}


@pytest.mark.parametrize("section", sorted(TABLES))
def test_fields_page__lists_the_keys_the_parser_accepts(section):
    path, extra = TABLES[section]
    accepted = accepted_by_parser(with_bogus(path, extra))
    shown = page_sections()[section]
    shown += [name[len(section) + 1:] for name in page_sections()   # its sub-tables
              if name.startswith(section + ".") and "." not in name[len(section) + 1:]]
    assert sorted(set(shown)) == sorted(accepted)


def test_fields_page__lists_the_top_level_tables_the_parser_accepts():
    raw = base()
    raw[BOGUS] = {}
    accepted = accepted_by_parser(raw)
    top = [name for name in page_sections() if "." not in name]
    assert sorted(top) == sorted(accepted)


def test_fields_page__lists_every_defect_key_the_parser_accepts():
    from railsweep.pipeline.model import IRREGULARITY_FIELDS, IRREGULARITY_REQUIRED
    needed = {"amplitude_mm": 0.1, "wavelength_m": 2.0, "total_angle_mrad": 5.0,
              "length_m": 1.0, "position_m": 2.0, "height_mm": 0.5, "ratio": 2.0}
    for defect in IRREGULARITY_FIELDS:
        extra = {key: needed[key] for key in IRREGULARITY_REQUIRED[defect]}
        accepted = accepted_by_parser(with_bogus(("model", "irregularity", defect), extra))
        assert sorted(page_sections()[f"model.irregularity.{defect}"]) == sorted(accepted), \
            defect


def test_fields_page__lists_the_sensitivity_keys_and_distributions_the_parser_accepts():
    accepted = accepted_by_parser(with_bogus(("sensitivity",), {
        "n": 4, "parameters": {"track.pad_stiffness": {"distribution": "uniform",
                                                       "lower": 6e7, "upper": 2e8}}}))
    assert sorted(page_sections()["sensitivity"]) == sorted(accepted)
    from railsweep.pipeline.study.sections import DISTRIBUTIONS
    shown = dict(page_sections()['sensitivity.parameters."FIELD"'])
    assert sorted(shown) == sorted(DISTRIBUTIONS)
    values = {"lower": 6e7, "upper": 2e8, "mean": 1e8, "std": 1e7, "log_mean": 18.4,
              "log_std": 0.1}
    for name, keys in shown.items():
        parameter = {"distribution": name, **{k: values[k] for k in keys}, BOGUS: 1}
        raw = base()
        raw["sensitivity"] = {"n": 4, "parameters": {"track.pad_stiffness": parameter}}
        assert sorted(accepted_by_parser(raw)) == sorted(("distribution",) + keys), name


def test_fields_page__lists_every_track_field_the_parser_accepts():
    preset = accepted_by_parser(with_bogus(("model", "track")))
    custom = accepted_by_parser(with_bogus(("model", "track"), edit=lambda raw: raw["model"]
                                           .__setitem__("track", {"foundation": "discrete"})))
    assert sorted(page_sections()["model.track"]) == sorted(set(preset) | set(custom))


def test_fields_page__lists_every_vehicle_field_the_parser_accepts():
    from railsweep.kernels import names
    from railsweep.pipeline.model import VEHICLE_TYPES
    accepted = {"preset", "type"}
    for preset in names.VEHICLE_PRESETS + names.TWO_RAIL_VEHICLE_PRESETS:
        def edit(raw, preset=preset):
            raw["model"]["vehicle"] = {"preset": preset}
            if preset in names.TWO_RAIL_VEHICLE_PRESETS:
                raw["model"]["track"]["rails"] = 2
        accepted |= set(accepted_by_parser(with_bogus(("model", "vehicle"), edit=edit)))
    for kind in VEHICLE_TYPES:
        def edit(raw, kind=kind):
            raw["model"]["vehicle"] = {"type": kind}
        accepted |= set(accepted_by_parser(with_bogus(("model", "vehicle"), edit=edit)))
    assert sorted(page_sections()["model.vehicle"]) == sorted(accepted)


def test_fields_page__gives_a_unit_to_every_dimensioned_track_and_vehicle_field():
    """Every number of [model.track] / [model.vehicle] has a unit or is marked (-) / a count
    in the parser's FIELD_LIMITS, and the page shows it."""
    from railsweep.pipeline.study.model_sections import FIELD_LIMITS
    rows = {}
    for line in schema_markdown().splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if len(cells) == 6 and cells[0].startswith("`"):
            rows.setdefault(cells[0].strip("`"), cells)
    for key, (_, _, unit) in FIELD_LIMITS.items():
        assert rows[key][2] == ("" if unit == "(-)" else unit), key


def test_fields_page__is_the_shipped_docs_page():
    assert FIELDS_PAGE.read_text(encoding="utf-8") == schema_markdown(), (
        "docs/study-fields.md is stale: railsweep schema --markdown -o docs/study-fields.md")


def test_schema_cli__markdown_writes_the_page(tmp_path, capsys):
    from railsweep.pipeline.cli import main
    out = tmp_path / "fields.md"
    assert main(["schema", "--markdown", "-o", str(out)]) == 0
    assert out.read_text(encoding="utf-8") == schema_markdown()
    assert "## [model.wheel_flat]" in out.read_text()


def test_fields_page__keeps_the_defaults_the_parser_applies():
    """An omitted key's default on the page is the value the parsed study holds."""
    study = parse_study(copy.deepcopy(base()))
    rows = {}
    name = None
    for line in schema_markdown().splitlines():
        heading = re.fullmatch(r"## \[(.+)\]", line)
        if line.startswith("## "):
            name = heading.group(1) if heading else None
        cells = [c.strip() for c in line.strip("|").split("|")]
        if name and len(cells) == 6 and cells[0].startswith("`"):
            rows[(name, cells[0].strip("`"))] = cells[3]
    raw = base()
    for key in ("contact", "integrator", "hht_alpha"):
        assert key not in raw["model"]
        assert rows[("model", key)] == _toml(getattr(study.model, key))
    # omitted, the run sizes the batches from a run's cost ("-": derived, as the meaning says)
    no_execution = {key: value for key, value in base().items() if key != "execution"}
    assert parse_study(no_execution).execution.batch_size is None
    assert rows[("execution", "batch_size")] == "-"
    minimal = base()
    del minimal["model"]["evaluation_length"], minimal["model"]["run_in"]
    del minimal["model"]["boundary"]
    parsed = parse_study(minimal)
    for key in ("evaluation_length", "run_in", "boundary"):
        assert rows[("model", key)] == _toml(getattr(parsed.model.geometry, key)), key


def _toml(value) -> str:
    if isinstance(value, str):
        return f'"{value}"'
    return f"{value:g}"


def test_fields_page__describes_every_number_of_track_and_vehicle_in_words():
    """Every number [model.track] / [model.vehicle] accepts is one row of the field table
    (railsweep.kernels.fields), and the page's meaning column gives its words (#26: each field
    declared once, with unit, bounds and description)."""
    from railsweep.kernels.fields import FIELDS
    rows = {}
    for line in schema_markdown().splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if len(cells) == 6 and cells[0].startswith("`"):
            rows.setdefault(cells[0].strip("`"), cells)
    sections = page_sections()
    numbers = [key for section in ("model.track", "model.vehicle") for key in sections[section]
               if key in rows and rows[key][1] in ("number", "integer")]
    assert numbers and set(numbers) <= set(FIELDS)
    for key in numbers:
        assert rows[key][5].startswith(FIELDS[key].words), (key, rows[key])


def test_track_units__are_the_field_table_units():
    from railsweep.kernels import track
    from railsweep.kernels.fields import FIELDS
    from railsweep.pipeline.study.model_sections import FIELD_LIMITS
    assert track._UNITS == {name: FIELDS[name].unit for name in track._UNITS}
    assert FIELD_LIMITS == {name: (f.low, f.high, f.unit) for name, f in FIELDS.items()}
